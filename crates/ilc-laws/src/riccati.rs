//! Discrete algebraic Riccati equations (DARE) and the ILC-LQR gain.
//!
//! The DARE of the pair `(A, B)` with weights `Q = Qᵀ ⪰ 0` and `R = Rᵀ ≻ 0` is
//!
//! ```text
//! P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q,      K = (R + BᵀPB)⁻¹ BᵀPA,
//! ```
//!
//! and its *stabilizing* solution is the one for which every eigenvalue of `A − BK` lies
//! strictly inside the unit circle.
//!
//! Two solvers live here:
//!
//! * [`solve_dare`]: a general solver for any sizes, based on the structure-preserving doubling
//!   algorithm (SDA, Chu, Fan, Lin and Wang 2004). With `A₀ = A`, `G₀ = BR⁻¹Bᵀ`, `H₀ = Q` and
//!   `W = I + G_k H_k` it iterates
//!   `A_{k+1} = A_k W⁻¹ A_k`, `G_{k+1} = G_k + A_k W⁻¹ G_k A_kᵀ`,
//!   `H_{k+1} = H_k + A_kᵀ H_k W⁻¹ A_k` and `H_k → P` quadratically (the error after `k` steps
//!   is of the order of `ρ(A − BK)^(2^k)`). Every `W⁻¹` is applied with one LU factorization,
//!   never as an explicit inverse. Afterwards `K`, the relative residual of the equation and
//!   the closed-loop eigenvalues are computed, and a solution whose closed-loop spectral radius
//!   is not below 1 is reported as [`RiccatiError::NotStabilizing`].
//! * [`ilc_lqr_gain`]: the exact closed form for the iteration-domain ILC system
//!   `e_{k+1} = e_k − G Δu_k` (so `A = I`, `B = −G`) with `Q = q·I`, `R = r·I`. With the thin
//!   SVD `G = U S Vᵀ`, the modes decouple into scalar DAREs `s²p² − q s² p − q r = 0`, so
//!
//!   ```text
//!   p_i = q/2 + sqrt(q²/4 + q r / s_i²),   P = U diag(p_i) Uᵀ,
//!   K   = (rI + GᵀPG)⁻¹ (−Gᵀ) P = −V diag(s_i p_i / (r + s_i² p_i)) Uᵀ,
//!   ```
//!
//!   and the law `Δu = −K e = V diag(s_i p_i / (r + s_i² p_i)) Uᵀ e` multiplies the error
//!   component along `u_i` by the *modal contraction factor* `r / (r + s_i² p_i)` per trial
//!   (on the nominal model). When `G`, in the time-major interleave, is a Kronecker product
//!   `G_s ⊗ I_p` (every `p×p` Markov block a multiple of the identity, as for the seed's planar
//!   double integrator), only the SVD of the small `G_s` is computed and `K = K_s ⊗ I_p`.
//!
//! The modal factors explain the slow convergence of ILC-LQR on the seed: for the small
//! singular values `s_i ≪ sqrt(r/q)`, `s_i² p_i ≈ sqrt(q r)·s_i` and the factor is
//! `≈ 1 − s_i·sqrt(q/r)`, i.e. those error directions barely move (see
//! [`ilc_lqr_modal_factors`]).
//!
//! # Example
//!
//! ```
//! use faer::mat;
//! use ilc_laws::riccati::{ilc_lqr_gain, solve_dare, DareSettings};
//!
//! // Scalar DARE with a = b = q = r = 1: P is the golden ratio, K = P/(1 + P) = 1/φ.
//! let one = mat![[1.0]];
//! let sol = solve_dare(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), &DareSettings::default())?;
//! let phi = (1.0 + 5.0_f64.sqrt()) / 2.0;
//! assert!((sol.p[(0, 0)] - phi).abs() < 1e-12);
//! assert!((sol.k[(0, 0)] - 1.0 / phi).abs() < 1e-12);
//! assert!(sol.spectral_radius < 1.0);
//!
//! // ILC-LQR gain of a small lifted system e_{k+1} = e_k − G Δu_k.
//! let g = mat![[1.0, 0.0], [1.0, 1.0]];
//! let lqr = ilc_lqr_gain(g.as_ref(), 10.0, 0.1)?;
//! assert_eq!(lqr.k().shape(), (2, 2));
//! // every error direction contracts, the weakest one the least
//! assert!(lqr.modal_factors().iter().all(|&f| f > 0.0 && f < 1.0));
//! # Ok::<(), ilc_laws::riccati::RiccatiError>(())
//! ```
#![allow(non_snake_case)]

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{c64, get_global_parallelism, Accum, Mat, MatMut, MatRef, Side};

/// Relative tolerance (max-norm) for the symmetry of `Q` and `R`.
const SYMMETRY_TOL: f64 = 1e-10;
/// Relative tolerance for the smallest eigenvalue of `Q` (relative to its largest magnitude).
const PSD_TOL: f64 = 1e-12;
/// Entries of a candidate Kronecker block that must vanish (or be equal) are accepted up to
/// this many ulps of `max |G|`: far below the backward error of any SVD of `G`.
const KRONECKER_ULPS: f64 = 8.0;

/// Errors of the Riccati solvers. Every invalid input or failed solve ends up here; the
/// solvers never panic on user data.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum RiccatiError {
    /// A matrix has the wrong shape.
    #[error(
        "dimension mismatch: {what} is {rows}×{cols}, expected {expected_rows}×{expected_cols}"
    )]
    Dimension {
        /// Which matrix.
        what: &'static str,
        /// Its number of rows.
        rows: usize,
        /// Its number of columns.
        cols: usize,
        /// The expected number of rows.
        expected_rows: usize,
        /// The expected number of columns.
        expected_cols: usize,
    },
    /// A matrix has a NaN or infinite entry.
    #[error("{what} has a non-finite entry at ({row}, {col})")]
    NonFinite {
        /// Which matrix.
        what: &'static str,
        /// Row of the first offending entry.
        row: usize,
        /// Column of the first offending entry.
        col: usize,
    },
    /// A scalar parameter (weight or setting) is out of range.
    #[error("invalid {what} = {value}: must be finite and > 0")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// `R` is not symmetric positive definite.
    #[error("R is not symmetric positive definite: {reason}")]
    RNotPositiveDefinite {
        /// Why.
        reason: &'static str,
    },
    /// `Q` is not symmetric.
    #[error("Q is not symmetric: max |Q − Qᵀ| = {asymmetry:e} · max |Q|")]
    QNotSymmetric {
        /// `max |Q − Qᵀ| / max |Q|`.
        asymmetry: f64,
    },
    /// `Q` has a negative eigenvalue.
    #[error("Q is not positive semidefinite: smallest eigenvalue {min_eigenvalue:e}")]
    QNotPositiveSemidefinite {
        /// The smallest eigenvalue of `Q`.
        min_eigenvalue: f64,
    },
    /// The doubling iteration hit the iteration cap.
    #[error(
        "the doubling iteration did not converge in {iterations} iterations \
         (last relative change {relative_change:e}); the DARE may have no stabilizing solution"
    )]
    NoConvergence {
        /// Iterations performed.
        iterations: usize,
        /// `‖H_{k+1} − H_k‖_F / ‖H_{k+1}‖_F` of the last iteration.
        relative_change: f64,
    },
    /// The doubling iterates overflowed.
    #[error(
        "no stabilizing solution: the doubling iterates became non-finite after {iterations} \
         iterations (typically (A, B) is not stabilizable)"
    )]
    Diverged {
        /// Iterations performed.
        iterations: usize,
    },
    /// The computed solution does not stabilize the closed loop.
    #[error(
        "no stabilizing solution: the closed loop A − BK has spectral radius {spectral_radius} ≥ 1 \
         ((A, B) not stabilizable or (A, Q) not detectable)"
    )]
    NotStabilizing {
        /// Largest modulus of the eigenvalues of `A − BK`.
        spectral_radius: f64,
    },
    /// The lifted `G` of [`ilc_lqr_gain`] does not have full row rank, so some error directions
    /// cannot be steered at all (`A = I` is not stabilizable by `B = −G`).
    #[error(
        "no stabilizing solution: G ({rows}×{cols}) does not have full row rank (smallest \
         singular value {smallest_singular_value:e}); error directions outside range(G) cannot \
         be reduced"
    )]
    RankDeficient {
        /// Rows of `G`.
        rows: usize,
        /// Columns of `G`.
        cols: usize,
        /// Its smallest singular value (0 when `rows > cols`).
        smallest_singular_value: f64,
    },
    /// A dense decomposition (SVD or eigenvalues) did not converge.
    #[error("the {what} did not converge")]
    Decomposition {
        /// Which decomposition.
        what: &'static str,
    },
}

/// Settings of the doubling iteration of [`solve_dare`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DareSettings {
    /// Stop when `‖H_{k+1} − H_k‖_F ≤ tolerance · ‖H_{k+1}‖_F`. The convergence is quadratic,
    /// so the iterate after the one that meets a tolerance of 1e-12 is already at round-off.
    pub tolerance: f64,
    /// Iteration cap (each doubling step squares the closed-loop contraction; 64 steps cover
    /// spectral radii up to `1 − 1e-18`).
    pub max_iterations: usize,
    /// Newton (Hewer) refinement steps after the doubling iteration, each solving one Stein
    /// equation by Smith's doubling (about 40 % of the cost of the doubling iteration). The
    /// doubling iteration alone loses accuracy when `I + G_k H_k` becomes ill-conditioned
    /// (e.g. the seed's ILC problem, relative residual ≈ 5e-9); one or two steps bring the
    /// residual to round-off. A step is only accepted if it lowers the residual.
    pub max_refinement_steps: usize,
}

impl Default for DareSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-13,
            max_iterations: 64,
            max_refinement_steps: 3,
        }
    }
}

/// The stabilizing solution of a DARE, see [`solve_dare`].
#[derive(Debug, Clone)]
pub struct DareSolution {
    /// The stabilizing solution `P = Pᵀ ⪰ 0` (n×n).
    pub p: Mat<f64>,
    /// The LQR gain `K = (R + BᵀPB)⁻¹ BᵀPA` (m×n); the law is `u = −K x`.
    pub k: Mat<f64>,
    /// `‖AᵀPA − P − AᵀPB K + Q‖_F / (‖AᵀPA‖_F + ‖P‖_F + ‖AᵀPB K‖_F + ‖Q‖_F)`.
    pub relative_residual: f64,
    /// The eigenvalues of the closed loop `A − BK` (unordered).
    pub closed_loop_eigenvalues: Vec<c64>,
    /// Their largest modulus (< 1).
    pub spectral_radius: f64,
    /// Doubling iterations performed.
    pub iterations: usize,
    /// Newton refinement steps accepted after the doubling iteration.
    pub refinement_steps: usize,
}

/// One mode of the ILC-LQR closed form (a singular triple of the lifted `G`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrMode {
    /// The singular value `s_i` of `G`.
    pub singular_value: f64,
    /// The Riccati eigenvalue `p_i = q/2 + sqrt(q²/4 + q r / s_i²)` (`+∞` for `s_i = 0`).
    pub riccati_value: f64,
    /// The modal gain `s_i p_i / (r + s_i² p_i)`: `K = −V diag(gain) Uᵀ`.
    pub gain: f64,
    /// The per-trial contraction factor `r / (r + s_i² p_i)` of the error along `u_i` (on the
    /// nominal model); in `(0, 1)` for `s_i > 0`, 1 for `s_i = 0`.
    pub contraction: f64,
}

/// The mode of the ILC-LQR closed form for one singular value `s ≥ 0` and weights `q, r > 0`.
///
/// Computed without cancellation or overflow: with `sp = s·p = s q/2 + sqrt(s² q²/4 + q r)`,
/// `gain = sp / (r + s·sp)` and `contraction = r / (r + s·sp)`. For `s → 0` the gain tends to
/// `sqrt(q/r)` and the contraction to `1 − s·sqrt(q/r)`.
pub fn lqr_mode(singular_value: f64, q: f64, r: f64) -> LqrMode {
    let s = singular_value;
    let sp = 0.5 * s * q + (0.25 * s * s * q * q + q * r).sqrt();
    let denom = r + s * sp;
    let riccati_value = if s > 0.0 {
        0.5 * q + (0.25 * q * q + q * r / (s * s)).sqrt()
    } else {
        f64::INFINITY
    };
    LqrMode {
        singular_value: s,
        riccati_value,
        gain: if s > 0.0 { sp / denom } else { 0.0 },
        contraction: r / denom,
    }
}

/// The ILC-LQR gain computed by the SVD closed form, see [`ilc_lqr_gain`].
#[derive(Debug, Clone)]
pub struct IlcLqrGain {
    k: Mat<f64>,
    block_size: usize,
    modes: Vec<LqrMode>,
    u_s: Mat<f64>,
}

impl IlcLqrGain {
    /// The gain `K` (`ncols(G) × nrows(G)`); the law is `Δu = −K e`.
    pub fn k(&self) -> MatRef<'_, f64> {
        self.k.as_ref()
    }

    /// Consumes `self`, returning `K`.
    pub fn into_k(self) -> Mat<f64> {
        self.k
    }

    /// The size `p` of the detected Kronecker structure `G = G_s ⊗ I_p` (1 if none).
    pub fn block_size(&self) -> usize {
        self.block_size
    }

    /// The modes of `G_s` (of `G` itself when [`block_size`](Self::block_size) is 1), by
    /// nonincreasing singular value; each one occurs `block_size` times in `G`.
    pub fn modes(&self) -> &[LqrMode] {
        &self.modes
    }

    /// The singular values of `G`, with multiplicity, nonincreasing (`nrows(G)` values).
    pub fn singular_values(&self) -> Vec<f64> {
        expand(self.modes.iter().map(|m| m.singular_value), self.block_size)
    }

    /// The modal contraction factors `r / (r + s_i² p_i)` of `G`'s singular values, with
    /// multiplicity, nondecreasing (`nrows(G)` values). They are the eigenvalues of the
    /// nominal closed loop `I + G K`.
    pub fn modal_factors(&self) -> Vec<f64> {
        let mut f = expand(self.modes.iter().map(|m| m.contraction), self.block_size);
        f.sort_by(f64::total_cmp);
        f
    }

    /// The spectral radius of the nominal closed loop `I + G K`: the largest modal factor,
    /// the one of the smallest singular value.
    pub fn spectral_radius(&self) -> f64 {
        self.modes.iter().map(|m| m.contraction).fold(0.0, f64::max)
    }

    /// Assembles the Riccati solution `P = U diag(p_i) Uᵀ` (`nrows(G)` square; costs one
    /// matrix product of the size of `G_s`).
    pub fn riccati_solution(&self) -> Mat<f64> {
        let u = self.u_s.as_ref();
        let scaled = Mat::from_fn(u.nrows(), u.ncols(), |i, j| {
            u[(i, j)] * self.modes[j].riccati_value
        });
        let mut p_s = Mat::zeros(u.nrows(), u.nrows());
        matmul(
            p_s.as_mut(),
            Accum::Replace,
            scaled.as_ref(),
            u.transpose(),
            1.0,
            get_global_parallelism(),
        );
        symmetrize(p_s.as_mut());
        kron_identity(p_s.as_ref(), self.block_size)
    }
}

fn expand(values: impl Iterator<Item = f64>, times: usize) -> Vec<f64> {
    values.flat_map(|v| std::iter::repeat_n(v, times)).collect()
}

/// `X ⊗ I_p` (the time-major interleave of `p` identical channels).
fn kron_identity(x: MatRef<'_, f64>, p: usize) -> Mat<f64> {
    if p == 1 {
        return x.to_owned();
    }
    let mut out = Mat::zeros(x.nrows() * p, x.ncols() * p);
    for j in 0..x.ncols() {
        for i in 0..x.nrows() {
            let v = x[(i, j)];
            for a in 0..p {
                out[(i * p + a, j * p + a)] = v;
            }
        }
    }
    out
}

/// Detects `G = G_s ⊗ I_p` (every `p×p` block of `G` a multiple of the identity) for the
/// largest such `p ≥ 2` dividing both dimensions, and returns `(G_s, p)`.
///
/// The test is exact up to [`KRONECKER_ULPS`] ulps of `max |G|` (the entries that must vanish
/// are dropped and the diagonal of each block is averaged), i.e. far below the backward error
/// of an SVD. It costs at most one pass over `G` per candidate `p`, and a candidate usually
/// fails at its first block. Returns `None` for a zero or non-finite `G`.
pub fn kronecker_identity_factor(g: MatRef<'_, f64>) -> Option<(Mat<f64>, usize)> {
    let (m, n) = g.shape();
    if m == 0 || n == 0 || !g.is_all_finite() {
        return None;
    }
    let scale = g.norm_max();
    if scale <= 0.0 {
        return None;
    }
    let tol = KRONECKER_ULPS * f64::EPSILON * scale;
    let d = gcd(m, n);
    let mut candidates: Vec<usize> = (2..=d).filter(|p| d % p == 0).collect();
    candidates.reverse();
    candidates
        .into_iter()
        .find_map(|p| try_kronecker(g, p, tol).map(|gs| (gs, p)))
}

fn try_kronecker(g: MatRef<'_, f64>, p: usize, tol: f64) -> Option<Mat<f64>> {
    let (mb, nb) = (g.nrows() / p, g.ncols() / p);
    let mut gs = Mat::zeros(mb, nb);
    for jb in 0..nb {
        for ib in 0..mb {
            let mut sum = 0.0;
            for b in 0..p {
                for a in 0..p {
                    let x = g[(ib * p + a, jb * p + b)];
                    if a == b {
                        sum += x;
                    } else if x.abs() > tol {
                        return None;
                    }
                }
            }
            let c = sum / p as f64;
            for a in 0..p {
                if (g[(ib * p + a, jb * p + a)] - c).abs() > tol {
                    return None;
                }
            }
            gs[(ib, jb)] = c;
        }
    }
    Some(gs)
}

fn gcd(mut a: usize, mut b: usize) -> usize {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

fn check_shape(
    what: &'static str,
    m: MatRef<'_, f64>,
    rows: usize,
    cols: usize,
) -> Result<(), RiccatiError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(RiccatiError::Dimension {
            what,
            rows: m.nrows(),
            cols: m.ncols(),
            expected_rows: rows,
            expected_cols: cols,
        });
    }
    Ok(())
}

fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<(), RiccatiError> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(RiccatiError::NonFinite {
                    what,
                    row: i,
                    col: j,
                });
            }
        }
    }
    Ok(())
}

fn check_positive(what: &'static str, value: f64) -> Result<(), RiccatiError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(RiccatiError::InvalidParameter { what, value })
    }
}

/// `max |M − Mᵀ| / max |M|` (0 for a zero matrix).
fn asymmetry(m: MatRef<'_, f64>) -> f64 {
    let n = m.nrows();
    let mut worst = 0.0_f64;
    for j in 0..n {
        for i in (j + 1)..n {
            worst = worst.max((m[(i, j)] - m[(j, i)]).abs());
        }
    }
    let scale = m.norm_max();
    if scale > 0.0 {
        worst / scale
    } else {
        0.0
    }
}

fn symmetrize(mut m: MatMut<'_, f64>) {
    let n = m.nrows();
    for j in 0..n {
        for i in (j + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

fn is_diagonal(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| i == j || m[(i, j)] == 0.0))
}

/// Checks `Q = Qᵀ ⪰ 0` (up to [`SYMMETRY_TOL`] and [`PSD_TOL`]); returns the symmetrized `Q`.
fn checked_q(q: MatRef<'_, f64>) -> Result<Mat<f64>, RiccatiError> {
    let asym = asymmetry(q);
    if asym > SYMMETRY_TOL {
        return Err(RiccatiError::QNotSymmetric { asymmetry: asym });
    }
    let mut qs = q.to_owned();
    symmetrize(qs.as_mut());
    let min_eig = if is_diagonal(qs.as_ref()) {
        // cheap path, e.g. Q = q·I of the ILC problem
        let d = qs.diagonal().column_vector();
        let lo = d.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = d.iter().copied().fold(0.0_f64, |a, x| a.max(x.abs()));
        (lo, hi)
    } else {
        let eig =
            qs.self_adjoint_eigenvalues(Side::Lower)
                .map_err(|_| RiccatiError::Decomposition {
                    what: "symmetric eigenvalue decomposition of Q",
                })?;
        let lo = eig.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = eig.iter().copied().fold(0.0_f64, |a, x| a.max(x.abs()));
        (lo, hi)
    };
    let (lo, hi) = min_eig;
    if qs.nrows() > 0 && lo < -PSD_TOL * hi {
        return Err(RiccatiError::QNotPositiveSemidefinite { min_eigenvalue: lo });
    }
    Ok(qs)
}

/// `R⁻¹ X` for a symmetric positive definite `R` (Cholesky), after checking `R`.
fn checked_r_solve(r: MatRef<'_, f64>, x: MatRef<'_, f64>) -> Result<Mat<f64>, RiccatiError> {
    if asymmetry(r) > SYMMETRY_TOL {
        return Err(RiccatiError::RNotPositiveDefinite {
            reason: "R is not symmetric",
        });
    }
    let mut rs = r.to_owned();
    symmetrize(rs.as_mut());
    let llt = rs
        .llt(Side::Lower)
        .map_err(|_| RiccatiError::RNotPositiveDefinite {
            reason: "the Cholesky factorization failed (R has an eigenvalue ≤ 0)",
        })?;
    Ok(llt.solve(x))
}

/// Product `a · b` into a new matrix, with the global parallelism.
fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.nrows(), b.ncols());
    matmul(
        out.as_mut(),
        Accum::Replace,
        a,
        b,
        1.0,
        get_global_parallelism(),
    );
    out
}

/// Solves the DARE `P = AᵀPA − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q` for its stabilizing solution with
/// the structure-preserving doubling algorithm (see the [module docs](self)).
///
/// `a` is n×n, `b` n×m, `q` n×n symmetric positive semidefinite, `r` m×m symmetric positive
/// definite. The cost is about `15 n³` flops per doubling step plus one nonsymmetric
/// eigenvalue decomposition of `A − BK` for the stability check; the number of steps grows
/// like `log₂(1 / (1 − ρ(A − BK)))`.
///
/// # Errors
/// [`RiccatiError::Dimension`], [`RiccatiError::NonFinite`], [`RiccatiError::InvalidParameter`]
/// (settings), [`RiccatiError::RNotPositiveDefinite`], [`RiccatiError::QNotSymmetric`],
/// [`RiccatiError::QNotPositiveSemidefinite`] for bad data; [`RiccatiError::Diverged`],
/// [`RiccatiError::NoConvergence`] or [`RiccatiError::NotStabilizing`] when there is no
/// stabilizing solution (e.g. an unstabilizable pair); [`RiccatiError::Decomposition`] if the
/// closed-loop eigenvalues cannot be computed.
pub fn solve_dare(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    settings: &DareSettings,
) -> Result<DareSolution, RiccatiError> {
    let n = a.nrows();
    let m = b.ncols();
    check_shape("A", a, n, n)?;
    check_shape("B", b, n, m)?;
    check_shape("Q", q, n, n)?;
    check_shape("R", r, m, m)?;
    check_finite("A", a)?;
    check_finite("B", b)?;
    check_finite("Q", q)?;
    check_finite("R", r)?;
    check_positive("tolerance", settings.tolerance)?;
    if settings.max_iterations == 0 {
        return Err(RiccatiError::InvalidParameter {
            what: "max_iterations",
            value: 0.0,
        });
    }
    let q = checked_q(q)?;
    if n == 0 {
        return Ok(DareSolution {
            p: Mat::zeros(0, 0),
            k: Mat::zeros(m, 0),
            relative_residual: 0.0,
            closed_loop_eigenvalues: Vec::new(),
            spectral_radius: 0.0,
            iterations: 0,
            refinement_steps: 0,
        });
    }
    // G₀ = B R⁻¹ Bᵀ
    let rinv_bt = checked_r_solve(r, b.transpose())?;
    let mut g0 = mul(b, rinv_bt.as_ref());
    symmetrize(g0.as_mut());

    let (p, iterations) = doubling(a, g0, q.clone(), settings)?;
    finish(a, b, q.as_ref(), r, p, iterations, settings)
}

/// The SDA loop; returns `(P, iterations)`.
fn doubling(
    a: MatRef<'_, f64>,
    mut g: Mat<f64>,
    mut h: Mat<f64>,
    settings: &DareSettings,
) -> Result<(Mat<f64>, usize), RiccatiError> {
    let n = a.nrows();
    let par = get_global_parallelism();
    let mut ak = a.to_owned();
    let mut w = Mat::<f64>::zeros(n, n);
    let mut rhs = Mat::<f64>::zeros(n, 2 * n);
    let mut tmp = Mat::<f64>::zeros(n, n);
    let mut dh = Mat::<f64>::zeros(n, n);
    let mut relative_change = f64::INFINITY;
    for it in 1..=settings.max_iterations {
        // W = I + G H
        matmul(w.as_mut(), Accum::Replace, g.as_ref(), h.as_ref(), 1.0, par);
        for i in 0..n {
            w[(i, i)] += 1.0;
        }
        let lu = w.partial_piv_lu();
        // [X₁ X₂] = W⁻¹ [A_k G_k]
        rhs.as_mut().subcols_mut(0, n).copy_from(ak.as_ref());
        rhs.as_mut().subcols_mut(n, n).copy_from(g.as_ref());
        lu.solve_in_place(rhs.as_mut());
        let (x1, x2) = rhs.as_ref().split_at_col(n);
        // ΔH = A_kᵀ H_k X₁
        matmul(tmp.as_mut(), Accum::Replace, h.as_ref(), x1, 1.0, par);
        matmul(
            dh.as_mut(),
            Accum::Replace,
            ak.transpose(),
            tmp.as_ref(),
            1.0,
            par,
        );
        symmetrize(dh.as_mut());
        // G_{k+1} = G_k + A_k X₂ A_kᵀ
        matmul(tmp.as_mut(), Accum::Replace, ak.as_ref(), x2, 1.0, par);
        matmul(
            g.as_mut(),
            Accum::Add,
            tmp.as_ref(),
            ak.transpose(),
            1.0,
            par,
        );
        symmetrize(g.as_mut());
        // A_{k+1} = A_k X₁
        matmul(tmp.as_mut(), Accum::Replace, ak.as_ref(), x1, 1.0, par);
        std::mem::swap(&mut ak, &mut tmp);
        // H_{k+1} = H_k + ΔH
        h += &dh;
        let change = dh.norm_l2();
        let size = h.norm_l2();
        if !change.is_finite() || !size.is_finite() || !g.norm_l2().is_finite() {
            return Err(RiccatiError::Diverged { iterations: it });
        }
        relative_change = if size > 0.0 { change / size } else { 0.0 };
        if change <= settings.tolerance * size {
            return Ok((h, it));
        }
    }
    Err(RiccatiError::NoConvergence {
        iterations: settings.max_iterations,
        relative_change,
    })
}

/// Gain, Newton refinement, residual and closed-loop check for a candidate `P`.
fn finish(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    p: Mat<f64>,
    iterations: usize,
    settings: &DareSettings,
) -> Result<DareSolution, RiccatiError> {
    let mut p = p;
    let mut ev = evaluate(a, b, q, r, p.as_ref())?;
    let mut refinement_steps = 0;
    // Newton (Hewer) steps in defect-correction form: with K = K(P) and A_c = A − BK, the
    // correction E solves the Stein equation A_cᵀ E A_c − E + Res(P) = 0.
    while refinement_steps < settings.max_refinement_steps
        && ev.relative_residual > 4.0 * f64::EPSILON
    {
        let acl = closed_loop(a, b, ev.k.as_ref());
        let Some(e) = stein(acl.as_ref(), ev.residual.as_ref(), settings) else {
            break;
        };
        let mut p_new = &p + &e;
        symmetrize(p_new.as_mut());
        let Ok(ev_new) = evaluate(a, b, q, r, p_new.as_ref()) else {
            break;
        };
        // accept only an improvement (the refinement stops at round-off)
        if ev_new.relative_residual.is_nan() || ev_new.relative_residual >= ev.relative_residual {
            break;
        }
        p = p_new;
        ev = ev_new;
        refinement_steps += 1;
    }
    if !ev.k.is_all_finite() || !ev.relative_residual.is_finite() {
        return Err(RiccatiError::Diverged { iterations });
    }
    let acl = closed_loop(a, b, ev.k.as_ref());
    let closed_loop_eigenvalues = acl.eigenvalues().map_err(|_| RiccatiError::Decomposition {
        what: "eigenvalue decomposition of the closed loop A − BK",
    })?;
    let spectral_radius = closed_loop_eigenvalues
        .iter()
        .map(|z| z.re.hypot(z.im))
        .fold(0.0, f64::max);
    if !spectral_radius.is_finite() || spectral_radius >= 1.0 {
        return Err(RiccatiError::NotStabilizing { spectral_radius });
    }
    Ok(DareSolution {
        p,
        k: ev.k,
        relative_residual: ev.relative_residual,
        closed_loop_eigenvalues,
        spectral_radius,
        iterations,
        refinement_steps,
    })
}

/// `A − BK`.
fn closed_loop(a: MatRef<'_, f64>, b: MatRef<'_, f64>, k: MatRef<'_, f64>) -> Mat<f64> {
    let mut acl = a.to_owned();
    matmul(
        acl.as_mut(),
        Accum::Add,
        b,
        k,
        -1.0,
        get_global_parallelism(),
    );
    acl
}

/// Solves the Stein equation `X = A_cᵀ X A_c + C` by Smith's doubling
/// (`X ← X + A_kᵀ X A_k`, `A_k ← A_k²`); `None` if it does not converge (unstable `A_c`).
fn stein(acl: MatRef<'_, f64>, c: MatRef<'_, f64>, settings: &DareSettings) -> Option<Mat<f64>> {
    let n = acl.nrows();
    let par = get_global_parallelism();
    let mut x = c.to_owned();
    symmetrize(x.as_mut());
    let mut ak = acl.to_owned();
    let mut tmp = Mat::<f64>::zeros(n, n);
    let mut dx = Mat::<f64>::zeros(n, n);
    for _ in 0..settings.max_iterations {
        matmul(
            tmp.as_mut(),
            Accum::Replace,
            x.as_ref(),
            ak.as_ref(),
            1.0,
            par,
        );
        matmul(
            dx.as_mut(),
            Accum::Replace,
            ak.transpose(),
            tmp.as_ref(),
            1.0,
            par,
        );
        symmetrize(dx.as_mut());
        x += &dx;
        matmul(
            tmp.as_mut(),
            Accum::Replace,
            ak.as_ref(),
            ak.as_ref(),
            1.0,
            par,
        );
        std::mem::swap(&mut ak, &mut tmp);
        let change = dx.norm_l2();
        let size = x.norm_l2();
        if !change.is_finite() || !size.is_finite() {
            return None;
        }
        if change <= settings.tolerance * size {
            return Some(x);
        }
    }
    None
}

/// The gain and the residual of the DARE at some `P`.
struct Evaluation {
    k: Mat<f64>,
    residual: Mat<f64>,
    relative_residual: f64,
}

/// `K = (R + BᵀPB)⁻¹ BᵀPA` and the residual `AᵀPA − P − (BᵀPA)ᵀK + Q` of the DARE at `P`.
fn evaluate(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    p: MatRef<'_, f64>,
) -> Result<Evaluation, RiccatiError> {
    if !p.is_all_finite() {
        return Err(RiccatiError::Diverged { iterations: 0 });
    }
    let pa = mul(p, a);
    let pb = mul(p, b);
    let mut s = r.to_owned();
    matmul(
        s.as_mut(),
        Accum::Add,
        b.transpose(),
        pb.as_ref(),
        1.0,
        get_global_parallelism(),
    );
    symmetrize(s.as_mut());
    let bt_pa = mul(b.transpose(), pa.as_ref());
    let k = match s.llt(Side::Lower) {
        Ok(llt) => llt.solve(bt_pa.as_ref()),
        // R + BᵀPB is SPD for P ⪰ 0; fall back to LU if round-off says otherwise
        Err(_) => s.partial_piv_lu().solve(bt_pa.as_ref()),
    };
    let at_pa = mul(a.transpose(), pa.as_ref());
    let cross = mul(bt_pa.transpose(), k.as_ref());
    let mut res = at_pa.clone();
    res -= p;
    res -= &cross;
    res += q;
    symmetrize(res.as_mut());
    let denom = at_pa.norm_l2() + p.norm_l2() + cross.norm_l2() + q.norm_l2();
    let relative_residual = if denom > 0.0 {
        res.norm_l2() / denom
    } else {
        res.norm_l2()
    };
    Ok(Evaluation {
        k,
        residual: res,
        relative_residual,
    })
}

/// The relative residual
/// `‖AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q‖_F / (‖AᵀPA‖_F + ‖P‖_F + ‖AᵀPB K‖_F + ‖Q‖_F)`
/// of a given `P` (the measure reported by [`solve_dare`]).
///
/// # Errors
/// [`RiccatiError::Dimension`] or [`RiccatiError::NonFinite`] for bad data,
/// [`RiccatiError::Diverged`] for a non-finite `P`.
pub fn dare_residual(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    p: MatRef<'_, f64>,
) -> Result<f64, RiccatiError> {
    let n = a.nrows();
    let m = b.ncols();
    check_shape("A", a, n, n)?;
    check_shape("B", b, n, m)?;
    check_shape("Q", q, n, n)?;
    check_shape("R", r, m, m)?;
    check_shape("P", p, n, n)?;
    for (what, x) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        check_finite(what, x)?;
    }
    evaluate(a, b, q, r, p).map(|ev| ev.relative_residual)
}

fn check_ilc_inputs(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<(), RiccatiError> {
    check_positive("q", q)?;
    check_positive("r", r)?;
    check_finite("G", g)?;
    if g.nrows() == 0 {
        return Err(RiccatiError::Dimension {
            what: "G",
            rows: g.nrows(),
            cols: g.ncols(),
            expected_rows: 1,
            expected_cols: g.ncols().max(1),
        });
    }
    if g.nrows() > g.ncols() {
        return Err(RiccatiError::RankDeficient {
            rows: g.nrows(),
            cols: g.ncols(),
            smallest_singular_value: 0.0,
        });
    }
    Ok(())
}

/// Checks the numerical full row rank of `G` from its singular values (nonincreasing).
fn check_rank(g: MatRef<'_, f64>, s: &[f64]) -> Result<(), RiccatiError> {
    let s_max = s.first().copied().unwrap_or(0.0);
    let s_min = s.last().copied().unwrap_or(0.0);
    let floor = s_max * f64::EPSILON * g.nrows().max(g.ncols()) as f64;
    if s_min.is_nan() || s_min <= floor {
        return Err(RiccatiError::RankDeficient {
            rows: g.nrows(),
            cols: g.ncols(),
            smallest_singular_value: s_min,
        });
    }
    Ok(())
}

/// The ILC-LQR gain of `e_{k+1} = e_k − G Δu_k` (`A = I`, `B = −G`) with `Q = q·I`,
/// `R = r·I`, by the exact SVD closed form (see the [module docs](self)).
///
/// `G` is the lifted `nrows × ncols` matrix (`nrows ≤ ncols`, full row rank). When `G` is
/// `G_s ⊗ I_p` in the time-major interleave ([`kronecker_identity_factor`]), only the SVD of
/// `G_s` is computed (`p³` times fewer flops) and `K = K_s ⊗ I_p`. The returned
/// [`IlcLqrGain`] holds `K` (`ncols × nrows`, law `Δu = −K e`), the modes and the modal
/// contraction factors; `P` is assembled on demand by [`IlcLqrGain::riccati_solution`].
///
/// # Errors
/// [`RiccatiError::InvalidParameter`] for `q` or `r` not finite and positive,
/// [`RiccatiError::NonFinite`], [`RiccatiError::Dimension`] for an empty `G`,
/// [`RiccatiError::RankDeficient`] when `G` has more rows than columns or is numerically
/// rank deficient (no stabilizing solution), [`RiccatiError::Decomposition`] if the SVD fails.
pub fn ilc_lqr_gain(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<IlcLqrGain, RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let kron = kronecker_identity_factor(g);
    let (gs, block_size) = match &kron {
        Some((gs, p)) => (gs.as_ref(), *p),
        None => (g, 1),
    };
    let svd = gs.thin_svd().map_err(|_| RiccatiError::Decomposition {
        what: "singular value decomposition of G",
    })?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    check_rank(g, &s)?;
    let modes: Vec<LqrMode> = s.iter().map(|&si| lqr_mode(si, q, r)).collect();
    // K_s = −V diag(gain) Uᵀ
    let v = svd.V();
    let v_scaled = Mat::from_fn(v.nrows(), v.ncols(), |i, j| -v[(i, j)] * modes[j].gain);
    let k_s = mul(v_scaled.as_ref(), svd.U().transpose());
    let k = kron_identity(k_s.as_ref(), block_size);
    Ok(IlcLqrGain {
        k,
        block_size,
        modes,
        u_s: svd.U().to_owned(),
    })
}

/// The modal contraction factors `r / (r + s_i² p_i)` of the ILC-LQR law for the singular
/// values `s_i` of `G` (with multiplicity), sorted nondecreasing; the last one, of the
/// smallest singular value, is the spectral radius of the nominal closed loop `I + G K`.
///
/// Only singular values are computed (of `G_s` when `G = G_s ⊗ I_p`).
///
/// # Errors
/// As [`ilc_lqr_gain`].
pub fn ilc_lqr_modal_factors(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<Vec<f64>, RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let kron = kronecker_identity_factor(g);
    let (gs, block_size) = match &kron {
        Some((gs, p)) => (gs.as_ref(), *p),
        None => (g, 1),
    };
    let mut s = gs
        .singular_values()
        .map_err(|_| RiccatiError::Decomposition {
            what: "singular value decomposition of G",
        })?;
    s.sort_by(|x, y| y.total_cmp(x));
    check_rank(g, &s)?;
    let mut f = expand(
        s.iter().map(|&si| lqr_mode(si, q, r).contraction),
        block_size,
    );
    f.sort_by(f64::total_cmp);
    Ok(f)
}

/// The ILC-LQR gain by the general DARE solver: builds `A = I`, `B = −G`, `Q = q·I`,
/// `R = r·I` and calls [`solve_dare`] (a cross-check of [`ilc_lqr_gain`]; about
/// `15 nrows³` flops per doubling step, so use the closed form for large trials).
///
/// # Errors
/// As [`solve_dare`], plus [`RiccatiError::InvalidParameter`] for `q` or `r`.
pub fn ilc_lqr_gain_dare(
    g: MatRef<'_, f64>,
    q: f64,
    r: f64,
    settings: &DareSettings,
) -> Result<DareSolution, RiccatiError> {
    check_positive("q", q)?;
    check_positive("r", r)?;
    check_finite("G", g)?;
    let (ne, nu) = g.shape();
    let a = Mat::<f64>::identity(ne, ne);
    let b = Mat::from_fn(ne, nu, |i, j| -g[(i, j)]);
    let qm = Mat::from_fn(ne, ne, |i, j| if i == j { q } else { 0.0 });
    let rm = Mat::from_fn(nu, nu, |i, j| if i == j { r } else { 0.0 });
    solve_dare(a.as_ref(), b.as_ref(), qm.as_ref(), rm.as_ref(), settings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kronecker_detection() {
        let gs = faer::mat![[1.0, 0.0, 0.0], [2.0, 1.0, 0.0], [3.0, 2.0, 1.0]];
        let g = kron_identity(gs.as_ref(), 2);
        let (f, p) = kronecker_identity_factor(g.as_ref()).unwrap();
        assert_eq!(p, 2);
        assert!((&f - &gs).norm_max() < 1e-15);
        let mut g2 = g.clone();
        g2[(1, 0)] = 1e-3;
        assert!(kronecker_identity_factor(g2.as_ref()).is_none());
        assert!(kronecker_identity_factor(gs.as_ref()).is_none());
    }

    #[test]
    fn mode_limits() {
        let m = lqr_mode(0.0, 10.0, 0.1);
        assert!((m.contraction - 1.0).abs() < 1e-15);
        let m = lqr_mode(1e-8, 10.0, 0.1);
        assert!((m.contraction - (1.0 - 1e-8 * 10.0)).abs() < 1e-12);
        assert!((m.gain - 10.0).abs() < 1e-5);
    }

    #[test]
    fn gcd_works() {
        assert_eq!(gcd(400, 400), 400);
        assert_eq!(gcd(12, 18), 6);
        assert_eq!(gcd(7, 3), 1);
    }
}
