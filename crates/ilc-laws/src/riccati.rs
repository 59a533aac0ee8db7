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
//! Two solvers are reachable here:
//!
//! * [`solve_dare`] (from [`ilc_opt::riccati`], re-exported): a general solver for any sizes, based on the structure-preserving doubling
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
use faer::{get_global_parallelism, Accum, Mat, MatRef};
use ilc_opt::riccati::{check_finite, check_positive, symmetrize};

pub use ilc_opt::riccati::{dare_residual, solve_dare, DareSettings, DareSolution, RiccatiError};

/// Entries of a candidate Kronecker block that must vanish (or be equal) are accepted up to
/// this many ulps of `max |G|`: far below the backward error of any SVD of `G`.
const KRONECKER_ULPS: f64 = 8.0;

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
pub(crate) fn kron_identity(x: MatRef<'_, f64>, p: usize) -> Mat<f64> {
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
    check_rank_of(g.shape(), s)
}

fn check_rank_of((rows, cols): (usize, usize), s: &[f64]) -> Result<(), RiccatiError> {
    let s_max = s.first().copied().unwrap_or(0.0);
    let s_min = s.last().copied().unwrap_or(0.0);
    let floor = s_max * f64::EPSILON * rows.max(cols) as f64;
    if s_min.is_nan() || s_min <= floor {
        return Err(RiccatiError::RankDeficient {
            rows,
            cols,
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
    let f = lqr_factor(g, q, r)?;
    Ok(IlcLqrGain {
        k: kron_identity(f.k_s.as_ref(), f.block_size),
        block_size: f.block_size,
        modes: f.modes,
        u_s: f.u_s,
    })
}

/// The ILC-LQR gain in factored form: K = K_s ⊗ I_p, without forming the N·p × N·p K (p = 1
/// when G has no such structure). `(K_s, p, modes)`; see [`ilc_lqr_gain`].
///
/// # Errors
/// As [`ilc_lqr_gain`].
pub fn ilc_lqr_gain_factor(
    g: MatRef<'_, f64>,
    q: f64,
    r: f64,
) -> Result<(Mat<f64>, usize, Vec<LqrMode>), RiccatiError> {
    let f = lqr_factor(g, q, r)?;
    Ok((f.k_s, f.block_size, f.modes))
}

struct LqrFactor {
    k_s: Mat<f64>,
    block_size: usize,
    modes: Vec<LqrMode>,
    u_s: Mat<f64>,
}

/// As [`ilc_lqr_gain_factor`] for a G known to be `gs ⊗ I_p` (`block_size` = p): only the
/// scalar factor is given, so the N·p × N·p G is never formed (a model whose channels are
/// identical and decoupled tells so from its Markov parameters).
///
/// # Errors
/// As [`ilc_lqr_gain`].
pub fn ilc_lqr_gain_factor_of(
    gs: MatRef<'_, f64>,
    block_size: usize,
    q: f64,
    r: f64,
) -> Result<(Mat<f64>, usize, Vec<LqrMode>), RiccatiError> {
    check_ilc_inputs(gs, q, r)?;
    let p = block_size.max(1);
    let f = factor_of(gs, p, (gs.nrows() * p, gs.ncols() * p), q, r)?;
    Ok((f.k_s, f.block_size, f.modes))
}

fn lqr_factor(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<LqrFactor, RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let kron = kronecker_identity_factor(g);
    let (gs, block_size) = match &kron {
        Some((gs, p)) => (gs.as_ref(), *p),
        None => (g, 1),
    };
    factor_of(gs, block_size, g.shape(), q, r)
}

/// The SVD closed form on the scalar factor `gs` of a G of `shape`.
fn factor_of(
    gs: MatRef<'_, f64>,
    block_size: usize,
    shape: (usize, usize),
    q: f64,
    r: f64,
) -> Result<LqrFactor, RiccatiError> {
    let svd = gs.thin_svd().map_err(|_| RiccatiError::Decomposition {
        what: "singular value decomposition of G",
    })?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    check_rank_of(shape, &s)?;
    let modes: Vec<LqrMode> = s.iter().map(|&si| lqr_mode(si, q, r)).collect();
    // K_s = −V diag(gain) Uᵀ
    let v = svd.V();
    let v_scaled = Mat::from_fn(v.nrows(), v.ncols(), |i, j| -v[(i, j)] * modes[j].gain);
    let mut k_s = Mat::zeros(v.nrows(), svd.U().nrows());
    matmul(
        k_s.as_mut(),
        Accum::Replace,
        v_scaled.as_ref(),
        svd.U().transpose(),
        1.0,
        get_global_parallelism(),
    );
    Ok(LqrFactor {
        k_s,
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
