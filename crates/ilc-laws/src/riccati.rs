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
//!   The SVD itself is not computed when a lifted LTI `G_s` allows a cheaper exact route: it
//!   is lower-triangular Toeplitz, so the row reversal `J G_s` is a *symmetric* Hankel matrix
//!   `Q Λ Qᵀ`, and `G_s = (J Q sign Λ) |Λ| Qᵀ` is an SVD. The symmetric eigenproblem costs
//!   less than half the SVD's flops and is as backward stable (see [`exchange_block`]); the
//!   SVD remains for any `G` without that structure ([`ilc_lqr_gain_factor_svd`] forces it).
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
use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, Mat, MatRef, Par, Side};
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

/// The ILC-LQR gain computed by the closed form over the singular triples of `G` (by the SVD,
/// or by the eigenproblem of the exchanged `G` where that is one), see [`ilc_lqr_gain`].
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
            Par::Seq,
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
    // a NaN anywhere (a decomposition that returned one without failing) is refused too
    if s.iter().any(|v| v.is_nan()) || s_min <= floor {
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
/// rank deficient (no stabilizing solution), [`RiccatiError::Decomposition`] if the SVD (or
/// the symmetric eigendecomposition) fails.
pub fn ilc_lqr_gain(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<IlcLqrGain, RiccatiError> {
    let f = lqr_factor(g, q, r, true)?;
    Ok(IlcLqrGain {
        k: kron_identity(f.k_s.as_ref(), f.block_size),
        block_size: f.block_size,
        modes: f.modes,
        u_s: f.u_s,
    })
}

/// The ILC-LQR gain of `G = G_s ⊗ I_p` (or of `G` itself when it has no such structure, as
/// [`ilc_lqr_gain_factor`]) by the thin SVD of `G_s` always, never by the eigenproblem of the
/// exchanged `G_s`: the reference that path is tested against, and the cost it saves.
///
/// # Errors
/// As [`ilc_lqr_gain`].
pub fn ilc_lqr_gain_factor_svd(
    g: MatRef<'_, f64>,
    q: f64,
    r: f64,
) -> Result<(Mat<f64>, usize, Vec<LqrMode>), RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let (own, block_size) = split_kronecker(g);
    let gs = own.as_ref().map_or(g, Mat::as_ref);
    let f = svd_factor(gs, block_size, g.shape(), q, r, false)?;
    Ok((f.k_s, f.block_size, f.modes))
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
    let f = lqr_factor(g, q, r, false)?;
    Ok((f.k_s, f.block_size, f.modes))
}

struct LqrFactor {
    k_s: Mat<f64>,
    block_size: usize,
    modes: Vec<LqrMode>,
    /// The left singular vectors of `G_s` (for `P`), 0 × 0 when not asked for (`left`).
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
    let f = factor_of(gs, p, (gs.nrows() * p, gs.ncols() * p), q, r, false)?;
    Ok((f.k_s, f.block_size, f.modes))
}

/// As [`ilc_lqr_gain_factor_of`] for the G of a lifted LTI model whose Markov parameters are
/// multiples of `I_p`: `markov[k]` is the scalar of `H_k` (the first one in the output
/// window first), so G is `T(h) ⊗ I_p` with `T(h)` the lower-triangular Toeplitz matrix of
/// `h` (`N = markov.len()`). The symmetric eigenproblem of the Hankel matrix `J T(h)` gives
/// its SVD directly, without building `T(h)` or testing its structure.
///
/// # Errors
/// As [`ilc_lqr_gain`], for an empty or non-finite `markov` too.
///
/// # Example
/// ```
/// use ilc_laws::riccati::{ilc_lqr_gain_factor_of_markov, ilc_lqr_gain_factor_svd};
/// // a first-order lag: h_k = 0.5·0.9^k, one channel
/// let h: Vec<f64> = (0..50).map(|k| 0.5 * 0.9f64.powi(k)).collect();
/// let (k_s, p, modes) = ilc_lqr_gain_factor_of_markov(&h, 1, 10.0, 0.1)?;
/// // the same gain by the SVD of the Toeplitz G
/// let g = faer::Mat::from_fn(50, 50, |i, j| if i >= j { h[i - j] } else { 0.0 });
/// let (k_svd, _, _) = ilc_lqr_gain_factor_svd(g.as_ref(), 10.0, 0.1)?;
/// assert_eq!((p, modes.len()), (1, 50));
/// assert!((&k_s - &k_svd).norm_max() < 1e-10 * k_svd.norm_max());
/// # Ok::<(), ilc_laws::riccati::RiccatiError>(())
/// ```
pub fn ilc_lqr_gain_factor_of_markov(
    markov: &[f64],
    block_size: usize,
    q: f64,
    r: f64,
) -> Result<(Mat<f64>, usize, Vec<LqrMode>), RiccatiError> {
    let n = markov.len();
    check_positive("q", q)?;
    check_positive("r", r)?;
    if n == 0 {
        return Err(RiccatiError::Dimension {
            what: "the Markov parameters",
            rows: 0,
            cols: 1,
            expected_rows: 1,
            expected_cols: 1,
        });
    }
    check_finite(
        "the Markov parameters",
        MatRef::from_column_major_slice(markov, n, 1),
    )?;
    let p = block_size.max(1);
    // (J T(h))[i, j] = h[N − 1 − i − j] on and above the anti-diagonal, 0 below it
    let h = Mat::from_fn(n, n, |i, j| {
        if i + j < n {
            markov[n - 1 - i - j]
        } else {
            0.0
        }
    });
    let f = exchanged_factor(h, 1, p, (n * p, n * p), q, r, false)?;
    Ok((f.k_s, f.block_size, f.modes))
}

fn lqr_factor(g: MatRef<'_, f64>, q: f64, r: f64, left: bool) -> Result<LqrFactor, RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let (own, block_size) = split_kronecker(g);
    let gs = own.as_ref().map_or(g, Mat::as_ref);
    factor_of(gs, block_size, g.shape(), q, r, left)
}

/// The SVD closed form on the scalar factor `gs` of a G of `shape`: by the symmetric
/// eigenproblem of `P gs` when a block exchange `P` makes `gs` symmetric (every lifted LTI
/// model whose Markov blocks are symmetric, see [`exchange_block`]), else by the SVD.
fn factor_of(
    gs: MatRef<'_, f64>,
    block_size: usize,
    shape: (usize, usize),
    q: f64,
    r: f64,
    left: bool,
) -> Result<LqrFactor, RiccatiError> {
    match exchange_block(gs) {
        Some(b) => exchanged_factor(exchanged(gs, b), b, block_size, shape, q, r, left),
        None => svd_factor(gs, block_size, shape, q, r, left),
    }
}

/// The size `b` of the row blocks whose reversal `P_b` makes the square `g` symmetric
/// (`P_b g = (P_b g)ᵀ`), trying `b = 1` first, then the other divisors of the size up to
/// 16; `None` if none does.
///
/// A lifted LTI model is lower block-triangular Toeplitz, `G[i, j] = H_{i−j}`, so `P_b G` is
/// block Hankel, `H_{N−1−i−j}`, and symmetric exactly when every Markov block `H_k` is: always
/// for one channel (`b = 1`) and for the scalar factor of `G_s ⊗ I_p`. The test allows
/// 8 ulps of `max |g|` (as the Kronecker test), and fails at the first pair that differs.
pub fn exchange_block(g: MatRef<'_, f64>) -> Option<usize> {
    let n = g.nrows();
    if n == 0 || n != g.ncols() || !g.is_all_finite() {
        return None;
    }
    let scale = g.norm_max();
    if scale <= 0.0 {
        return None;
    }
    let tol = KRONECKER_ULPS * f64::EPSILON * scale;
    (1..=MAX_EXCHANGE_BLOCK.min(n))
        .filter(|b| n % b == 0)
        .find(|&b| exchange_symmetric(g, b, tol))
}

/// Channel counts beyond this are not tried by [`exchange_block`].
const MAX_EXCHANGE_BLOCK: usize = 16;

/// The row that the reversal of `b`-row blocks of an `n`-row matrix moves to row `i` (an
/// involution).
fn exchanged_row(i: usize, b: usize, n: usize) -> usize {
    n - b - (i / b) * b + i % b
}

/// `P_b g`: the rows of the square `g` with their `b`-row blocks in reverse order.
fn exchanged(g: MatRef<'_, f64>, b: usize) -> Mat<f64> {
    let n = g.nrows();
    Mat::from_fn(n, n, |i, j| g[(exchanged_row(i, b, n), j)])
}

/// `G = G_s ⊗ I_p` as `(Some(G_s), p)` ([`kronecker_identity_factor`]), or `(None, 1)` when `G`
/// has no such structure and is its own factor.
fn split_kronecker(g: MatRef<'_, f64>) -> (Option<Mat<f64>>, usize) {
    match kronecker_identity_factor(g) {
        Some((gs, p)) => (Some(gs), p),
        None => (None, 1),
    }
}

fn exchange_symmetric(g: MatRef<'_, f64>, b: usize, tol: f64) -> bool {
    let n = g.nrows();
    (0..n).all(|j| {
        ((j + 1)..n)
            .all(|i| (g[(exchanged_row(i, b, n), j)] - g[(exchanged_row(j, b, n), i)]).abs() <= tol)
    })
}

/// The closed form through `P gs = Q Λ Qᵀ` (symmetric, [`exchange_block`]): then
/// `gs = (P Q sign Λ) |Λ| Qᵀ` is an SVD, so `K_s = −Q diag(sign(λ) gain(|λ|)) Qᵀ P`.
///
/// Why: the symmetric eigenproblem costs less than half the SVD's flops (one tridiagonal
/// reduction instead of a bidiagonal one, one set of vectors instead of two), and it is as
/// backward stable (the `Λ` are exact for `P gs + δ` with `‖δ‖ = O(ε ‖gs‖)`, as the
/// singular values of an SVD are), so the small singular values that the gain depends on most
/// are as accurate as the SVD's: an eigendecomposition of `gsᵀ gs` would square their error.
fn exchanged_factor(
    h: Mat<f64>,
    b: usize,
    block_size: usize,
    shape: (usize, usize),
    q: f64,
    r: f64,
    left: bool,
) -> Result<LqrFactor, RiccatiError> {
    let n = h.nrows();
    let row = |i: usize| exchanged_row(i, b, n);
    let eig = h
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| RiccatiError::Decomposition {
            what: "symmetric eigenvalue decomposition of the exchanged G",
        })?;
    drop(h);
    let lambda: Vec<f64> = eig.S().column_vector().iter().copied().collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&x, &y| lambda[y].abs().total_cmp(&lambda[x].abs()));
    let s: Vec<f64> = order.iter().map(|&k| lambda[k].abs()).collect();
    check_rank_of(shape, &s)?;
    let modes: Vec<LqrMode> = s.iter().map(|&si| lqr_mode(si, q, r)).collect();
    let qv = eig.U();
    let signed_gain: Vec<f64> = lambda
        .iter()
        .map(|&l| l.signum() * lqr_mode(l.abs(), q, r).gain)
        .collect();
    let scaled = Mat::from_fn(n, n, |i, k| -qv[(i, k)] * signed_gain[k]);
    // M = Q D Qᵀ is symmetric: only its lower triangle is computed (half the flops)
    let mut k_s = Mat::zeros(n, n);
    tri_matmul(
        k_s.as_mut(),
        BlockStructure::TriangularLower,
        Accum::Replace,
        scaled.as_ref(),
        BlockStructure::Rectangular,
        qv.transpose(),
        BlockStructure::Rectangular,
        1.0,
        Par::Seq,
    );
    drop(scaled);
    // K_s = M P, in place: M's upper triangle from its lower one, then column j ↔ column P(j)
    symmetrize_from_lower(k_s.as_mut());
    for j in 0..n {
        let c = row(j);
        if j < c {
            faer::perm::swap_cols_idx(k_s.as_mut(), j, c);
        }
    }
    let u_s = if left {
        Mat::from_fn(n, n, |i, c| {
            let k = order[c];
            qv[(row(i), k)] * lambda[k].signum()
        })
    } else {
        Mat::zeros(0, 0)
    };
    Ok(LqrFactor {
        k_s,
        block_size,
        modes,
        u_s,
    })
}

/// Copies the strictly lower triangle of the square `m` onto its upper one.
fn symmetrize_from_lower(mut m: faer::MatMut<'_, f64>) {
    for j in 1..m.ncols() {
        for i in 0..j {
            m[(i, j)] = m[(j, i)];
        }
    }
}

/// The closed form by the thin SVD of `gs`.
fn svd_factor(
    gs: MatRef<'_, f64>,
    block_size: usize,
    shape: (usize, usize),
    q: f64,
    r: f64,
    left: bool,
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
        Par::Seq,
    );
    Ok(LqrFactor {
        k_s,
        block_size,
        modes,
        u_s: if left {
            svd.U().to_owned()
        } else {
            Mat::zeros(0, 0)
        },
    })
}

/// The modal contraction factors `r / (r + s_i² p_i)` of the ILC-LQR law for the singular
/// values `s_i` of `G` (with multiplicity), sorted nondecreasing; the last one, of the
/// smallest singular value, is the spectral radius of the nominal closed loop `I + G K`.
///
/// Only singular values are computed (of `G_s` when `G = G_s ⊗ I_p`; as the eigenvalues of the
/// exchanged `G_s` where [`exchange_block`] finds it symmetric).
///
/// # Errors
/// As [`ilc_lqr_gain`].
pub fn ilc_lqr_modal_factors(g: MatRef<'_, f64>, q: f64, r: f64) -> Result<Vec<f64>, RiccatiError> {
    check_ilc_inputs(g, q, r)?;
    let (own, block_size) = split_kronecker(g);
    let gs = own.as_ref().map_or(g, Mat::as_ref);
    let mut s = match exchange_block(gs) {
        Some(b) => exchanged(gs, b)
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|_| RiccatiError::Decomposition {
                what: "symmetric eigenvalue decomposition of the exchanged G",
            })?
            .into_iter()
            .map(f64::abs)
            .collect(),
        None => gs
            .singular_values()
            .map_err(|_| RiccatiError::Decomposition {
                what: "singular value decomposition of G",
            })?,
    };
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

    /// The lower-triangular Toeplitz matrix of the impulse response `h`.
    fn toeplitz(h: &[f64]) -> Mat<f64> {
        let n = h.len();
        Mat::from_fn(n, n, |i, j| if i >= j { h[i - j] } else { 0.0 })
    }

    /// The lower block-triangular Toeplitz matrix of the `b × b` Markov blocks `h`.
    fn block_toeplitz(h: &[Mat<f64>]) -> Mat<f64> {
        let b = h[0].nrows();
        let n = h.len() * b;
        Mat::from_fn(n, n, |i, j| {
            let (bi, bj) = (i / b, j / b);
            if bi >= bj {
                h[bi - bj][(i % b, j % b)]
            } else {
                0.0
            }
        })
    }

    fn rel(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        (a - b).norm_l2() / b.norm_l2()
    }

    /// The eigen path against the SVD path (a second algorithm) on the same G: the same K_s,
    /// singular values and Riccati solution.
    fn assert_paths_agree(g: MatRef<'_, f64>, b: usize, q: f64, r: f64, tol: f64) {
        assert_eq!(exchange_block(g), Some(b));
        let fast = factor_of(g, 1, g.shape(), q, r, true);
        let svd = match svd_factor(g, 1, g.shape(), q, r, true) {
            Ok(svd) => svd,
            Err(e) => {
                // numerically singular: both paths must refuse it
                assert!(matches!(e, RiccatiError::RankDeficient { .. }), "{e}");
                assert!(matches!(fast, Err(RiccatiError::RankDeficient { .. })));
                return;
            }
        };
        let fast = fast.unwrap();
        let dk = rel(fast.k_s.as_ref(), svd.k_s.as_ref());
        let s_max = svd.modes[0].singular_value;
        let ds = fast
            .modes
            .iter()
            .zip(&svd.modes)
            .map(|(x, y)| (x.singular_value - y.singular_value).abs())
            .fold(0.0, f64::max)
            / s_max;
        let riccati = |f: LqrFactor| {
            IlcLqrGain {
                k: f.k_s,
                block_size: 1,
                modes: f.modes,
                u_s: f.u_s,
            }
            .riccati_solution()
        };
        // How far the SVD path itself moves when G moves by its own backward error (a few
        // ulps of ‖G‖): a difference below a small multiple of that is all any backward-stable
        // algorithm can promise. The seed's G stays far below `tol` either way.
        let scale = 4.0 * f64::EPSILON * g.norm_max();
        let nudged = Mat::from_fn(g.nrows(), g.ncols(), |i, j| {
            g[(i, j)] + scale * ((i * 31 + j * 17) as f64).sin()
        });
        let moved = svd_factor(nudged.as_ref(), 1, g.shape(), q, r, true).unwrap();
        let spread_k = rel(moved.k_s.as_ref(), svd.k_s.as_ref());
        let p_svd = riccati(svd);
        let spread_p = rel(riccati(moved).as_ref(), p_svd.as_ref());
        let dp = rel(riccati(fast).as_ref(), p_svd.as_ref());
        eprintln!("ΔK {dk:.1e} (spread {spread_k:.1e}), ΔP {dp:.1e} (spread {spread_p:.1e})");
        assert!(
            dk < tol.max(30.0 * spread_k) && ds < 1e-13 && dp < tol.max(30.0 * spread_p),
            "‖ΔK‖/‖K‖ = {dk:e} (SVD's own spread {spread_k:e}), max Δs/s_max = {ds:e}, \
             ‖ΔP‖/‖P‖ = {dp:e} (spread {spread_p:e})"
        );
    }

    #[test]
    fn seed_double_integrator_eigen_path_equals_the_svd() {
        // the seed's per-axis G_s (ZOH double integrator, dt = 10/N, Markov dt²(k + ½)):
        // singular values down to 1e-8, the sampling zero near −1
        let n = 300;
        let dt = 10.0 / n as f64;
        let h: Vec<f64> = (0..n).map(|k| dt * dt * (k as f64 + 0.5)).collect();
        assert_paths_agree(toeplitz(&h).as_ref(), 1, 10.0, 0.1, 1e-9);
    }

    /// The claim of the bench (`lqr/structured/1000`): on the seed's G_s at N = 1000
    /// (dt = 0.05, as the bench) the eigen path gives the SVD path's K to 1e-9 relative.
    #[test]
    fn seed_n1000_eigen_path_gives_the_svd_gain_to_1e9() {
        let (n, dt) = (1000, 0.05);
        let h: Vec<f64> = (0..n).map(|k| dt * dt * (k as f64 + 0.5)).collect();
        let g = toeplitz(&h);
        let fast = ilc_lqr_gain_factor_of_markov(&h, 2, 10.0, 0.1).unwrap();
        let svd = svd_factor(g.as_ref(), 2, (2 * n, 2 * n), 10.0, 0.1, false).unwrap();
        let dk = rel(fast.0.as_ref(), svd.k_s.as_ref());
        eprintln!(
            "N = 1000: ‖ΔK‖_F/‖K‖_F = {dk:e}, max |Δs| = {:e}",
            {
                fast.2
                    .iter()
                    .zip(&svd.modes)
                    .map(|(x, y)| (x.singular_value - y.singular_value).abs())
                    .fold(0.0, f64::max)
            }
        );
        assert!(dk < 1e-9, "{dk:e}");
        assert_eq!((fast.1, fast.2.len()), (2, n));
    }

    #[test]
    fn symmetric_markov_blocks_take_the_block_exchange() {
        // two coupled channels with symmetric, not persymmetric, blocks: b = 2
        let n = 60;
        let h: Vec<Mat<f64>> = (0..n)
            .map(|k| {
                let t = k as f64 * 0.1;
                let (a, c, d) = (0.9f64.powi(k), 0.3 * (-t).exp(), 0.5 * t.cos());
                faer::mat![[a + d, c], [c, a]]
            })
            .collect();
        assert_paths_agree(block_toeplitz(&h).as_ref(), 2, 1.0, 0.01, 1e-9);
        // a non-symmetric block leaves only the SVD
        let mut h2 = h.clone();
        h2[3][(0, 1)] += 1e-3;
        assert_eq!(exchange_block(block_toeplitz(&h2).as_ref()), None);
    }

    #[test]
    fn exchange_detection() {
        let g = toeplitz(&[1.0, 2.0, 3.0]);
        assert_eq!(exchange_block(g.as_ref()), Some(1));
        let mut g2 = g.clone();
        g2[(2, 1)] += 1e-9;
        assert_eq!(exchange_block(g2.as_ref()), None);
        assert_eq!(exchange_block(Mat::<f64>::zeros(3, 3).as_ref()), None);
        assert_eq!(exchange_block(Mat::<f64>::zeros(2, 3).as_ref()), None);
        for i in 0..12 {
            for b in [1, 2, 3, 4, 6] {
                assert_eq!(exchanged_row(exchanged_row(i, b, 12), b, 12), i);
            }
        }
        assert_eq!(exchanged_row(0, 2, 6), 4);
        assert_eq!(exchanged_row(1, 2, 6), 5);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Random stable second-order SISO plants (poles inside the unit circle, one zero from
        /// well inside to just outside it: the seed's sampling zero is at −1), any weights: both
        /// paths agree.
        #[test]
        fn random_stable_plants_eigen_path_equals_the_svd(
            rho in 0.3f64..0.995, theta in 0.0f64..3.1, zero in -1.1f64..0.95,
            n in 20usize..160, log_r in -4.0f64..1.0,
        ) {
            // the Markov parameters h_1, h_2, … of (z − zero) / ((z − ρe^{iθ})(z − ρe^{−iθ}))
            let (a1, a2) = (2.0 * rho * theta.cos(), -rho * rho);
            let mut x = [0.0f64; 2];
            let mut h = Vec::with_capacity(n + 1);
            for k in 0..=n {
                let u = if k == 0 { 1.0 } else { 0.0 };
                h.push(x[0] - zero * x[1]);
                x = [a1 * x[0] + a2 * x[1] + u, x[0]];
            }
            assert_paths_agree(toeplitz(&h[1..]).as_ref(), 1, 1.0, 10f64.powf(log_r), 1e-9);
        }
    }

    #[test]
    fn gcd_works() {
        assert_eq!(gcd(400, 400), 400);
        assert_eq!(gcd(12, 18), 6);
        assert_eq!(gcd(7, 3), 1);
    }
}
