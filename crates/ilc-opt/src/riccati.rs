//! The discrete algebraic Riccati equation (DARE): a general solver for any sizes.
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
//! [`solve_dare`] is based on the structure-preserving doubling algorithm (SDA, Chu, Fan, Lin
//! and Wang 2004). With `A₀ = A`, `G₀ = BR⁻¹Bᵀ`, `H₀ = Q` and `W = I + G_k H_k` it iterates
//! `A_{k+1} = A_k W⁻¹ A_k`, `G_{k+1} = G_k + A_k W⁻¹ G_k A_kᵀ`,
//! `H_{k+1} = H_k + A_kᵀ H_k W⁻¹ A_k` and `H_k → P` quadratically (the error after `k` steps
//! is of the order of `ρ(A − BK)^(2^k)`). Every `W⁻¹` is applied with one LU factorization,
//! never as an explicit inverse. Afterwards `K`, the relative residual of the equation and
//! the closed-loop eigenvalues are computed, and a solution whose closed-loop spectral radius
//! is not below 1 is reported as [`RiccatiError::NotStabilizing`].
//!
//! The ILC-LQR closed form (`A = I`, `B = −G`, via the SVD of the lifted `G`) lives in
//! `ilc-laws` (`ilc_laws::riccati::ilc_lqr_gain`), which re-exports these items.
//!
//! # Example
//!
//! ```
//! use faer::mat;
//! use ilc_opt::riccati::{solve_dare, DareSettings};
//!
//! // Scalar DARE with a = b = q = r = 1: P is the golden ratio, K = P/(1 + P) = 1/φ.
//! let one = mat![[1.0]];
//! let sol = solve_dare(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), &DareSettings::default())?;
//! let phi = (1.0 + 5.0_f64.sqrt()) / 2.0;
//! assert!((sol.p[(0, 0)] - phi).abs() < 1e-12);
//! assert!((sol.k[(0, 0)] - 1.0 / phi).abs() < 1e-12);
//! assert!(sol.spectral_radius < 1.0);
//! # Ok::<(), ilc_opt::riccati::RiccatiError>(())
//! ```
#![allow(non_snake_case)]

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{c64, Accum, Mat, MatMut, MatRef, Par, Side};

/// Relative tolerance (max-norm) for the symmetry of `Q` and `R`.
const SYMMETRY_TOL: f64 = 1e-10;
/// Relative tolerance for the smallest eigenvalue of `Q` (relative to its largest magnitude).
const PSD_TOL: f64 = 1e-12;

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
    /// The lifted `G` of the ILC-LQR closed form (`ilc_laws::riccati::ilc_lqr_gain`) does not have full row rank, so some error directions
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

/// The first non-finite entry of `m` as [`RiccatiError::NonFinite`] (shared with the ILC-LQR
/// closed form of `ilc-laws`).
///
/// # Errors
/// [`RiccatiError::NonFinite`] naming `what` and the entry.
pub fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<(), RiccatiError> {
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

/// `value` finite and > 0, else [`RiccatiError::InvalidParameter`] (shared with the ILC-LQR
/// closed form of `ilc-laws`).
///
/// # Errors
/// [`RiccatiError::InvalidParameter`] naming `what`.
pub fn check_positive(what: &'static str, value: f64) -> Result<(), RiccatiError> {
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

/// `dst = lhs·rhs` (or `dst += lhs·rhs`), then [`symmetrize`]d.
fn matmul_symmetrized(
    mut dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    par: faer::Par,
) {
    matmul(dst.as_mut(), accum, lhs, rhs, 1.0, par);
    symmetrize(dst);
}

/// Replaces the square `m` by `(m + mᵀ)/2` in place (shared with the ILC-LQR closed form of
/// `ilc-laws`).
pub fn symmetrize(mut m: MatMut<'_, f64>) {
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

/// Product `a · b` into a new matrix (sequential, as every faer call of the workspace).
fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.nrows(), b.ncols());
    matmul(out.as_mut(), Accum::Replace, a, b, 1.0, Par::Seq);
    out
}

/// Shapes (A n×n, B n×m, Q n×n, R m×m) and finiteness of the DARE data; returns (n, m).
fn check_dare_data(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<(usize, usize), RiccatiError> {
    let (n, m) = (a.nrows(), b.ncols());
    for (what, x, rows, cols) in [
        ("A", a, n, n),
        ("B", b, n, m),
        ("Q", q, n, n),
        ("R", r, m, m),
    ] {
        check_shape(what, x, rows, cols)?;
    }
    for (what, x) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        check_finite(what, x)?;
    }
    Ok((n, m))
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
    let (n, m) = check_dare_data(a, b, q, r)?;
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
    let par = Par::Seq;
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
        matmul_symmetrized(
            dh.as_mut(),
            Accum::Replace,
            ak.transpose(),
            tmp.as_ref(),
            par,
        );
        // G_{k+1} = G_k + A_k X₂ A_kᵀ
        matmul(tmp.as_mut(), Accum::Replace, ak.as_ref(), x2, 1.0, par);
        matmul_symmetrized(g.as_mut(), Accum::Add, tmp.as_ref(), ak.transpose(), par);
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
    matmul(acl.as_mut(), Accum::Add, b, k, -1.0, Par::Seq);
    acl
}

/// Solves the Stein equation `X = A_cᵀ X A_c + C` by Smith's doubling
/// (`X ← X + A_kᵀ X A_k`, `A_k ← A_k²`); `None` if it does not converge (unstable `A_c`).
fn stein(acl: MatRef<'_, f64>, c: MatRef<'_, f64>, settings: &DareSettings) -> Option<Mat<f64>> {
    let n = acl.nrows();
    let par = Par::Seq;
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
        Par::Seq,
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
    let (n, _) = check_dare_data(a, b, q, r)?;
    check_shape("P", p, n, n)?;
    evaluate(a, b, q, r, p).map(|ev| ev.relative_residual)
}
