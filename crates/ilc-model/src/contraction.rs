//! The convergence certificate of the model-based laws: ‖I − G_actual G_nominal⁻¹‖₂ < 1.
//!
//! ```
//! use ilc_model::{contraction, DenseLifted, Discretization, StateSpace};
//! let lift = |m: f64| -> Result<DenseLifted, ilc_model::ModelError> {
//!     let p = StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//!     DenseLifted::new(&p, 50, &[0.0; 4])
//! };
//! let c = contraction(lift(0.8)?.matrix(), lift(1.0)?.matrix())?;
//! assert!((c.norm - 0.2).abs() < 1e-9);
//! # Ok::<(), ilc_model::ModelError>(())
//! ```
use crate::check;
use crate::ModelError;
use faer::prelude::*;
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// ‖I − G_a G_n⁻¹‖₂ and ρ(I − G_a G_n⁻¹), with the singular values of G_n that bound them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Contraction {
    /// The spectral norm ‖I − G_a G_n⁻¹‖₂ (the computed σ₁; [`crate::bound::dense_norm`]
    /// gives it as a proved interval): < 1 guarantees monotone convergence in ‖e‖₂.
    pub norm: f64,
    /// The spectral radius: asymptotic only. ρ < 1 means e_k → 0 as k → ∞ on this N, but
    /// says nothing about the trials before: for this block lower-triangular Toeplitz
    /// operator ρ is decided by its diagonal block I − h_a h_n⁻¹ (the first Markov
    /// parameters) alone, so ρ ≪ 1 ≤ ‖M‖₂ is common, with error growth by up to ‖M‖₂ᵏ
    /// per k trials before any decay. Computed exactly from that diagonal block when the
    /// operator is block lower-triangular (dense eigenvalues of such a non-normal matrix are
    /// scattered by round-off onto a circle: pseudo-eigenvalues, themselves a sign of
    /// transient growth).
    pub spectral_radius: f64,
    /// Smallest singular value of G_nominal.
    pub sigma_min: f64,
    /// Largest singular value of G_nominal.
    pub sigma_max: f64,
}

impl Contraction {
    /// σ_max / σ_min of G_nominal.
    pub fn condition_number(&self) -> f64 {
        self.sigma_max / self.sigma_min
    }
    /// Whether the norm certifies monotone convergence.
    pub fn is_contraction(&self) -> bool {
        self.norm < 1.0
    }
}

/// The contraction check of the seed, from the dense lifted matrices.
///
/// M = I − G_a G_n⁻¹ is formed from an LU factorization of G_n (Mᵀ = I − G_n⁻ᵀ G_aᵀ, one
/// transposed solve), never from an explicit inverse.
///
/// # Errors
/// [`ModelError::Dimension`] if the matrices are not square of one size,
/// [`ModelError::NonFinite`] for non-finite entries, [`ModelError::Singular`] when G_n is
/// singular to working precision, [`ModelError::NoConvergence`] if the SVD or the
/// eigenvalue iteration fails.
pub fn contraction(
    g_actual: MatRef<'_, f64>,
    g_nominal: MatRef<'_, f64>,
) -> Result<Contraction, ModelError> {
    let n = g_nominal.nrows();
    check::shape("G_nominal", g_nominal, n, n)?;
    check::shape("G_actual", g_actual, n, n)?;
    check::finite_mat("G_nominal", g_nominal)?;
    check::finite_mat("G_actual", g_actual)?;
    let sv = g_nominal
        .singular_values()
        .map_err(|_| ModelError::NoConvergence("SVD of G_nominal"))?;
    let sigma_max = sv.first().copied().unwrap_or(0.0);
    let sigma_min = sv.last().copied().unwrap_or(0.0);
    // σ_min must exceed n·eps·σ_max (a NaN or an empty matrix fails the comparison too).
    let threshold = f64::EPSILON * n as f64 * sigma_max;
    if sigma_min.partial_cmp(&threshold) != Some(std::cmp::Ordering::Greater) {
        return Err(ModelError::Singular {
            ratio: sigma_min / sigma_max,
        });
    }
    let mt = g_nominal
        .partial_piv_lu()
        .solve_transpose(g_actual.transpose());
    let m = Mat::from_fn(n, n, |i, j| f64::from(u8::from(i == j)) - mt[(j, i)]);
    let norm = m
        .singular_values()
        .map_err(|_| ModelError::NoConvergence("SVD of I − G_a G_n⁻¹"))?
        .first()
        .copied()
        .unwrap_or(0.0);
    // A block lower-triangular matrix has its diagonal blocks' eigenvalues.
    let block = triangular_block(m.as_ref());
    let mut spectral_radius: f64 = 0.0;
    for k in (0..n).step_by(block.max(1)) {
        let ev = m
            .as_ref()
            .submatrix(k, k, block, block)
            .eigenvalues()
            .map_err(|_| ModelError::NoConvergence("eigenvalues of I − G_a G_n⁻¹"))?;
        spectral_radius = ev.iter().map(|z| z.norm()).fold(spectral_radius, f64::max);
    }
    Ok(Contraction {
        norm,
        spectral_radius,
        sigma_min,
        sigma_max,
    })
}

/// The smallest block size p (dividing n) for which `m` is block lower-triangular to
/// round-off (every entry above the block diagonal ≤ 1e-10·max|m|); n when there is none.
/// The eigenvalues of a block lower-triangular Toeplitz matrix are its diagonal block's.
fn triangular_block(m: MatRef<'_, f64>) -> usize {
    let n = m.nrows();
    let mut largest: f64 = 0.0;
    for j in 0..n {
        for i in 0..n {
            largest = largest.max(m[(i, j)].abs());
        }
    }
    let tol = 1e-10 * largest;
    (1..=n)
        .filter(|p| n % p == 0)
        .find(|&p| (0..n).all(|j| (0..(j / p) * p).all(|i| m[(i, j)].abs() <= tol)))
        .unwrap_or(n)
}
