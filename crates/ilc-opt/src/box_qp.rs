//! A dense convex QP with bounds only: min ½xᵀHx + qᵀx s.t. lower ≤ x ≤ upper, H symmetric
//! positive definite, by the primal–dual active-set method (Hintermüller, Ito & Kunisch 2002),
//! warm-started from the last solve's active set, its answer checked against the KKT conditions.
//!
//! Why a second QP solver next to clarabel: an MPC solves this QP at every step with the same
//! H and a new q. An interior-point method builds and factors a KKT system per iteration and
//! cannot use the previous step's answer, while the active set of step k + 1 is nearly that of
//! step k shifted by one input. With H⁻¹ kept from the design, one iteration with a active
//! bounds is an a×a Cholesky factorization of (H⁻¹)_AA and an n×a product (or, when more than
//! half the bounds are active, the same on H_FF of the free set): microseconds for n = 40.
//!
//! The method can cycle on unlucky problems (it is globally convergent for M-matrices, not
//! for every positive definite H). After half its iteration budget it therefore continues
//! with the primal active-set method (one bound in or out per iteration, the cost decreasing
//! monotonically) from its last iterate clipped to the box. It reports
//! [`BoxQpStatus::MaxIterations`] or [`BoxQpStatus::NotCertified`] rather than an answer it
//! cannot vouch for, and a caller falls back to an interior-point solver
//! ([`crate::QpSolver`]).
//!
//! ```
//! use ilc_opt::{BoxQp, BoxQpStatus};
//! // min ½‖x‖² − 2x₀ − 0.5x₁ on |x|∞ ≤ 1: x = (1, 0.5), the first bound active.
//! let h = faer::Mat::<f64>::identity(2, 2);
//! let mut qp = BoxQp::new(h.as_ref(), &[-1.0; 2], &[1.0; 2], Default::default())?;
//! let info = qp.solve(&[-2.0, -0.5])?;
//! assert_eq!(info.status, BoxQpStatus::Solved);
//! assert_eq!(info.active, 1);
//! assert!((qp.x()[0] - 1.0).abs() < 1e-15 && (qp.x()[1] - 0.5).abs() < 1e-15);
//! # Ok::<(), ilc_opt::OptError>(())
//! ```
use crate::error::{check_finite, check_no_nan};
use crate::{ActiveBound, OptError};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use ilc_model::check_len;
use serde::{Deserialize, Serialize};

/// Settings of [`BoxQp`].
///
/// | Name | Default | Meaning |
/// |---|---|---|
/// | `max_iter` | 100 | equality-constrained solves before giving up ([`BoxQpStatus::MaxIterations`]): half for the primal–dual phase, the rest for the primal phase if it cycled |
/// | `kkt_tolerance` | 1e-9 | the KKT check's tolerance, relative to max(1, ‖q‖∞) for the gradient and to max(1, bound) for feasibility |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoxQpSettings {
    /// Iteration limit: each iteration solves one equality-constrained QP on a guessed active
    /// set.
    pub max_iter: u32,
    /// Relative tolerance of the final KKT check.
    pub kkt_tolerance: f64,
}

impl Default for BoxQpSettings {
    fn default() -> Self {
        Self {
            max_iter: 100,
            kkt_tolerance: 1e-9,
        }
    }
}

/// How a [`BoxQp::solve`] ended. Only [`BoxQpStatus::Solved`] leaves a solution in
/// [`BoxQp::x`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum BoxQpStatus {
    /// The active set stopped changing and the point passed the KKT check: feasible, zero
    /// gradient on the free variables, a gradient of the right sign on the active bounds. For
    /// a convex QP that is the minimiser.
    Solved,
    /// The active set was still changing after `max_iter` iterations (the method cycled).
    MaxIterations,
    /// The active set settled but the point failed the KKT check (round-off on an
    /// ill-conditioned H).
    NotCertified,
    /// A reduced system lost positive definiteness in floating point.
    Singular,
}

/// What one solve did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BoxQpInfo {
    /// How it ended.
    pub status: BoxQpStatus,
    /// Equality-constrained solves (one per active-set guess).
    pub iterations: u32,
    /// Number of active bounds at the end.
    pub active: usize,
}

/// The box-constrained QP solver: H, H⁻¹ and the bounds fixed at construction, q per solve,
/// no allocation per solve.
pub struct BoxQp {
    settings: BoxQpSettings,
    n: usize,
    /// H, column-major.
    h: Vec<f64>,
    /// H⁻¹, column-major.
    w: Vec<f64>,
    /// 1/H_ii, the scaling of the active-set rule.
    inv_diag: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Tolerance of the feasibility check per variable.
    feasibility: Vec<f64>,
    /// The current guess, then the answer: +1 upper, −1 lower, 0 free.
    active: Vec<i8>,
    x: Vec<f64>,
    /// The gradient Hx + q on the active set (0 on the free set by construction).
    g: Vec<f64>,
    q: Vec<f64>,
    unconstrained: Vec<f64>,
    index: Vec<usize>,
    reduced: Vec<f64>,
    rhs: Vec<f64>,
    /// The feasible iterate of the primal phase.
    rhs_point: Vec<f64>,
    scratch: MemBuffer,
}

impl std::fmt::Debug for BoxQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BoxQp")
            .field("settings", &self.settings)
            .field("n_variables", &self.n)
            .field("active", &self.active)
            .finish_non_exhaustive()
    }
}

impl BoxQp {
    /// Builds the solver: checks H (square, finite, symmetric to 1e-12 relative, positive
    /// definite) and the bounds (no NaN, lower ≤ upper; ±∞ allowed), and computes H⁻¹.
    ///
    /// # Errors
    /// [`OptError::Dimension`], [`OptError::NonFinite`], [`OptError::NotSymmetric`],
    /// [`OptError::NotPositiveDefinite`], or [`OptError::InvalidParameter`] for a lower bound
    /// above its upper bound or a setting out of range.
    pub fn new(
        h: MatRef<'_, f64>,
        lower: &[f64],
        upper: &[f64],
        settings: BoxQpSettings,
    ) -> Result<Self, OptError> {
        let n = h.nrows();
        if h.ncols() != n {
            return Err(ilc_model::DimensionError {
                what: "H columns (H must be square)",
                expected: n,
                found: h.ncols(),
            }
            .into());
        }
        check_len("lower", lower, n)?;
        check_len("upper", upper, n)?;
        check_no_nan("lower", lower)?;
        check_no_nan("upper", upper)?;
        if let Some(i) = (0..n).find(|&i| lower[i] > upper[i]) {
            return Err(OptError::InvalidParameter {
                what: "a lower bound",
                expected: "≤ its upper bound",
                value: lower[i],
            });
        }
        if settings.max_iter == 0 {
            return Err(OptError::InvalidParameter {
                what: "max_iter",
                expected: "at least 1",
                value: 0.0,
            });
        }
        if !(settings.kkt_tolerance.is_finite() && settings.kkt_tolerance > 0.0) {
            return Err(OptError::InvalidParameter {
                what: "kkt_tolerance",
                expected: "finite and > 0",
                value: settings.kkt_tolerance,
            });
        }
        let mut scale = 0.0_f64;
        for j in 0..n {
            for i in 0..n {
                let v = h[(i, j)];
                if !v.is_finite() {
                    return Err(OptError::NonFinite {
                        what: "H",
                        row: i,
                        col: j,
                        value: v,
                    });
                }
                scale = scale.max(v.abs());
            }
        }
        let mut worst = (0, 0, 0.0_f64);
        for j in 0..n {
            for i in 0..j {
                let d = (h[(i, j)] - h[(j, i)]).abs();
                if d > worst.2 {
                    worst = (i, j, d);
                }
            }
        }
        if worst.2 > 1e-12 * scale {
            return Err(OptError::NotSymmetric {
                what: "H",
                row: worst.0,
                col: worst.1,
                difference: worst.2,
            });
        }
        let sym = Mat::from_fn(n, n, |i, j| 0.5 * (h[(i, j)] + h[(j, i)]));
        let not_pd = OptError::NotPositiveDefinite { what: "H" };
        let inverse = sym
            .llt(Side::Lower)
            .map_err(|_| not_pd.clone())?
            .solve(Mat::<f64>::identity(n, n));
        let mut w = Vec::with_capacity(n * n);
        let mut hv = Vec::with_capacity(n * n);
        for j in 0..n {
            // Symmetrise H⁻¹ too: the reduced systems must be symmetric to be factored.
            w.extend((0..n).map(|i| 0.5 * (inverse[(i, j)] + inverse[(j, i)])));
            hv.extend((0..n).map(|i| sym[(i, j)]));
        }
        if w.iter().any(|v| !v.is_finite()) {
            return Err(not_pd);
        }
        let inv_diag: Vec<f64> = (0..n).map(|i| 1.0 / sym[(i, i)]).collect();
        let feasibility = (0..n)
            .map(|i| {
                let b = [lower[i], upper[i]]
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold(1.0_f64, |a, v| a.max(v.abs()));
                settings.kkt_tolerance * b
            })
            .collect();
        let scratch = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ));
        Ok(Self {
            settings,
            n,
            h: hv,
            w,
            inv_diag,
            lower: lower.to_vec(),
            upper: upper.to_vec(),
            feasibility,
            active: vec![0; n],
            x: vec![0.0; n],
            g: vec![0.0; n],
            q: vec![0.0; n],
            unconstrained: vec![0.0; n],
            index: Vec::with_capacity(n),
            reduced: vec![0.0; n * n],
            rhs: vec![0.0; n],
            rhs_point: vec![0.0; n],
            scratch,
        })
    }

    /// Number of variables n.
    pub fn n_variables(&self) -> usize {
        self.n
    }

    /// The solution of the last solve (meaningful only after [`BoxQpStatus::Solved`]).
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Which bound of variable `i` is active in the last solve's answer (or the warm start).
    /// [`ActiveBound::Free`] for `i ≥ n`.
    pub fn active_bound(&self, i: usize) -> ActiveBound {
        match self.active.get(i) {
            Some(1) => ActiveBound::Upper,
            Some(-1) => ActiveBound::Lower,
            _ => ActiveBound::Free,
        }
    }

    /// Shifts the warm start by `by` variables, for a receding horizon: the guess for
    /// variable i becomes the last answer's for i + by, and the last `by` variables repeat
    /// the last answer's final `by` (the plan held beyond its horizon).
    pub fn shift_warm_start(&mut self, by: usize) {
        let n = self.n;
        if by == 0 || by >= n {
            return;
        }
        self.active.copy_within(by.., 0);
        let tail = n - by;
        for i in tail..n {
            self.active[i] = self.active[i - by];
        }
        self.clear_infinite_guesses();
    }

    /// Forgets the warm start: the next solve starts from the unconstrained minimiser.
    pub fn reset_warm_start(&mut self) {
        self.active.fill(0);
    }

    /// A guess must not fix a variable at an infinite bound.
    fn clear_infinite_guesses(&mut self) {
        for i in 0..self.n {
            let bad = match self.active[i] {
                1 => !self.upper[i].is_finite(),
                -1 => !self.lower[i].is_finite(),
                _ => false,
            };
            if bad {
                self.active[i] = 0;
            }
        }
    }

    /// Solves min ½xᵀHx + qᵀx on the box, starting from the last solve's active set.
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`] for a bad q (nothing is solved).
    pub fn solve(&mut self, q: &[f64]) -> Result<BoxQpInfo, OptError> {
        check_len("q", q, self.n)?;
        check_finite("q", q)?;
        self.q.copy_from_slice(q);
        let n = self.n;
        matmul(
            MatMut::from_column_major_slice_mut(&mut self.unconstrained, n, 1),
            Accum::Replace,
            MatRef::from_column_major_slice(&self.w, n, n),
            MatRef::from_column_major_slice(&self.q, n, 1),
            -1.0,
            Par::Seq,
        );
        Ok(self.iterate())
    }

    /// As [`BoxQp::solve`], with the caller's unconstrained minimiser −H⁻¹q (an MPC has it
    /// from its precomputed gain). A wrong one cannot give a wrong answer: the KKT check uses
    /// H and q only, so the solve ends [`BoxQpStatus::NotCertified`] instead.
    ///
    /// # Errors
    /// As [`BoxQp::solve`], also for a bad `unconstrained`.
    pub fn solve_with_unconstrained(
        &mut self,
        q: &[f64],
        unconstrained: &[f64],
    ) -> Result<BoxQpInfo, OptError> {
        check_len("q", q, self.n)?;
        check_finite("q", q)?;
        check_len("unconstrained minimiser", unconstrained, self.n)?;
        check_finite("unconstrained minimiser", unconstrained)?;
        self.q.copy_from_slice(q);
        self.unconstrained.copy_from_slice(unconstrained);
        Ok(self.iterate())
    }

    fn info(&self, status: BoxQpStatus, iterations: u32) -> BoxQpInfo {
        BoxQpInfo {
            status,
            iterations,
            active: self.active.iter().filter(|a| **a != 0).count(),
        }
    }

    fn iterate(&mut self) -> BoxQpInfo {
        let n = self.n;
        // The fast phase: primal–dual active set, half the budget.
        let pdas_budget = self.settings.max_iter.div_ceil(2);
        for iteration in 1..=pdas_budget {
            if !self.solve_on_active_set() {
                break;
            }
            // The complementarity x = P(x − g/diag(H)) decides the next guess.
            let mut changed = false;
            for i in 0..n {
                let v = self.x[i] - self.g[i] * self.inv_diag[i];
                let a = if v > self.upper[i] {
                    1
                } else if v < self.lower[i] {
                    -1
                } else {
                    0
                };
                if a != self.active[i] {
                    changed = true;
                    self.active[i] = a;
                }
            }
            if !changed {
                return self.finish(iteration);
            }
        }
        // The safe phase: it cycled (possible unless H is an M-matrix). A primal active-set
        // method from the last iterate clipped to the box decreases the cost monotonically
        // and cannot cycle without degeneracy.
        self.primal_phase(pdas_budget)
    }

    /// Verifies the point and reports; a failed check forgets the warm start.
    fn finish(&mut self, iterations: u32) -> BoxQpInfo {
        let status = if self.kkt_holds() {
            BoxQpStatus::Solved
        } else {
            BoxQpStatus::NotCertified
        };
        let info = self.info(status, iterations);
        if status != BoxQpStatus::Solved {
            self.reset_warm_start();
        }
        info
    }

    /// The primal active-set method (Nocedal & Wright, Algorithm 16.3, for bounds), from the
    /// current `x` clipped to the box, with the iterations left after `used`.
    fn primal_phase(&mut self, used: u32) -> BoxQpInfo {
        let n = self.n;
        let mut xf = std::mem::take(&mut self.rhs_point);
        for (i, xi) in xf.iter_mut().enumerate() {
            let v = if self.x[i].is_finite() {
                self.x[i]
            } else {
                0.0
            };
            *xi = v.clamp(self.lower[i], self.upper[i]);
            self.active[i] = if *xi >= self.upper[i] {
                1
            } else if *xi <= self.lower[i] {
                -1
            } else {
                0
            };
        }
        let mut outcome = None;
        for iteration in used + 1..=self.settings.max_iter {
            if !self.solve_on_active_set() {
                outcome = Some(self.info(BoxQpStatus::Singular, iteration));
                break;
            }
            // The longest step toward the working set's minimiser that stays in the box.
            let (mut alpha, mut blocking) = (1.0_f64, None);
            for (i, &xi) in xf.iter().enumerate() {
                if self.active[i] != 0 {
                    continue;
                }
                let d = self.x[i] - xi;
                let room = if d > 0.0 {
                    self.upper[i] - xi
                } else if d < 0.0 {
                    self.lower[i] - xi
                } else {
                    continue;
                };
                let a = room / d;
                if a < alpha {
                    alpha = a.max(0.0);
                    blocking = Some((i, if d > 0.0 { 1 } else { -1 }));
                }
            }
            if let Some((i, side)) = blocking {
                for (xj, target) in xf.iter_mut().zip(&self.x) {
                    *xj += alpha * (target - *xj);
                }
                self.active[i] = side;
                xf[i] = self.bound_of(i);
                continue;
            }
            xf.copy_from_slice(&self.x);
            // The working set's minimiser is feasible: release the bound whose multiplier
            // has the wrong sign most (scaled as the dual rule above), or stop.
            let worst = (0..n)
                .filter(|&i| self.active[i] != 0)
                .map(|i| (i, f64::from(self.active[i]) * self.g[i] * self.inv_diag[i]))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match worst {
                Some((i, v)) if v > 0.0 => self.active[i] = 0,
                _ => {
                    outcome = Some(self.finish(iteration));
                    break;
                }
            }
        }
        self.rhs_point = xf;
        outcome.unwrap_or_else(|| {
            let info = self.info(BoxQpStatus::MaxIterations, self.settings.max_iter);
            self.reset_warm_start();
            info
        })
    }

    /// The minimiser with the current active set held at its bounds, into `x`, and the
    /// gradient on the active set into `g`. False if a reduced factorization failed.
    fn solve_on_active_set(&mut self) -> bool {
        let n = self.n;
        let n_active = self.active.iter().filter(|a| **a != 0).count();
        self.index.clear();
        if n_active <= n - n_active {
            // x = x_u − W E_A λ with W_AA λ = x_u,A − c_A; then g_A = −λ, g_F = 0.
            self.index.extend((0..n).filter(|&i| self.active[i] != 0));
            let na = self.index.len();
            for (k, &i) in self.index.iter().enumerate() {
                self.rhs[k] = self.unconstrained[i] - self.bound_of(i);
                for (l, &j) in self.index.iter().enumerate() {
                    self.reduced[l * na + k] = self.w[j * n + i];
                }
            }
            if !factor_and_solve(&mut self.reduced, &mut self.rhs, na, &mut self.scratch) {
                return false;
            }
            self.x.copy_from_slice(&self.unconstrained);
            self.g.fill(0.0);
            for (k, &j) in self.index.iter().enumerate() {
                let lambda = self.rhs[k];
                self.g[j] = -lambda;
                for (xi, wij) in self.x.iter_mut().zip(&self.w[j * n..(j + 1) * n]) {
                    *xi -= wij * lambda;
                }
            }
            for &i in &self.index {
                // Exactly on the bound, not a rounding away from it.
                self.x[i] = self.bound_of(i);
            }
        } else {
            // H_FF x_F = −q_F − H_FA c_A; then g_A = (Hx + q)_A.
            self.index.extend((0..n).filter(|&i| self.active[i] == 0));
            let nf = self.index.len();
            for i in 0..n {
                if self.active[i] != 0 {
                    self.x[i] = self.bound_of(i);
                }
            }
            for (k, &i) in self.index.iter().enumerate() {
                let mut r = -self.q[i];
                for j in 0..n {
                    if self.active[j] != 0 {
                        r -= self.h[j * n + i] * self.x[j];
                    }
                }
                self.rhs[k] = r;
                for (l, &j) in self.index.iter().enumerate() {
                    self.reduced[l * nf + k] = self.h[j * n + i];
                }
            }
            if !factor_and_solve(&mut self.reduced, &mut self.rhs, nf, &mut self.scratch) {
                return false;
            }
            for (k, &i) in self.index.iter().enumerate() {
                self.x[i] = self.rhs[k];
            }
            self.g.fill(0.0);
            for i in 0..n {
                if self.active[i] != 0 {
                    self.g[i] =
                        self.q[i] + (0..n).map(|j| self.h[j * n + i] * self.x[j]).sum::<f64>();
                }
            }
        }
        self.x.iter().all(|v| v.is_finite())
    }

    fn bound_of(&self, i: usize) -> f64 {
        if self.active[i] > 0 {
            self.upper[i]
        } else {
            self.lower[i]
        }
    }

    /// The KKT conditions at x, with the gradient recomputed in full from H and q.
    fn kkt_holds(&mut self) -> bool {
        let n = self.n;
        self.g.copy_from_slice(&self.q);
        matmul(
            MatMut::from_column_major_slice_mut(&mut self.g, n, 1),
            Accum::Add,
            MatRef::from_column_major_slice(&self.h, n, n),
            MatRef::from_column_major_slice(&self.x, n, 1),
            1.0,
            Par::Seq,
        );
        let q_scale = self.q.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        let tol = self.settings.kkt_tolerance * q_scale;
        (0..n).all(|i| {
            let (x, g) = (self.x[i], self.g[i]);
            let feasible = x >= self.lower[i] - self.feasibility[i]
                && x <= self.upper[i] + self.feasibility[i];
            // At an upper bound the cost must not decrease inwards (g ≤ 0), at a lower g ≥ 0.
            let stationary = match self.active[i] {
                1 => g <= tol,
                -1 => g >= -tol,
                _ => g.abs() <= tol,
            };
            feasible && stationary
        })
    }
}

/// Cholesky-factors the leading k×k of `a` (column-major, k rows) in place and solves
/// into `b[..k]`. False if the factorization fails.
fn factor_and_solve(a: &mut [f64], b: &mut [f64], k: usize, scratch: &mut MemBuffer) -> bool {
    if k == 0 {
        return true;
    }
    let mut m = MatMut::from_column_major_slice_mut(&mut a[..k * k], k, k);
    let stack = MemStack::new(scratch);
    if llt::factor::cholesky_in_place(
        m.as_mut(),
        Default::default(),
        Par::Seq,
        stack,
        Default::default(),
    )
    .is_err()
    {
        return false;
    }
    llt::solve::solve_in_place(
        m.as_ref(),
        MatMut::from_column_major_slice_mut(&mut b[..k], k, 1),
        Par::Seq,
        stack,
    );
    b[..k].iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{QpMatrix, QpProblem, QpSettings, QpSolver, QpStatus};
    use proptest::prelude::*;

    /// A random SPD matrix B Bᵀ + δI from entries in [−1, 1].
    fn spd(n: usize, entries: &[f64], delta: f64) -> Mat<f64> {
        let b = Mat::from_fn(n, n, |i, j| entries[(i * n + j) % entries.len()]);
        let mut h = &b * b.transpose();
        for i in 0..n {
            h[(i, i)] += delta;
        }
        h
    }

    fn clarabel(h: &Mat<f64>, q: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
        let problem = QpProblem::new(QpMatrix::from_dense(h.as_ref()), q.to_vec())
            .with_bounds(lo.to_vec(), hi.to_vec());
        let settings = QpSettings::builder()
            .tol_gap_abs(1e-11)
            .tol_gap_rel(1e-11)
            .tol_feas(1e-11)
            .build()
            .expect("settings");
        let sol = QpSolver::new(&problem, &settings).expect("qp").solve();
        assert_eq!(sol.status, QpStatus::Solved);
        sol.x
    }

    /// x is optimal by its own KKT conditions (the gradient computed here by faer), no worse
    /// than the interior-point answer in cost, and near it. The distance bound is loose on
    /// purpose: clarabel's duality gap 1e-11 with λ_min(H) = 0.01 leaves its x up to ≈ 3e-5
    /// off, so the cost is the sharp comparison.
    fn agrees_with(
        h: &Mat<f64>,
        q: &[f64],
        bound: f64,
        x: &[f64],
        reference: &[f64],
    ) -> Result<(), TestCaseError> {
        let n = q.len();
        let col = |v: &[f64]| Mat::from_fn(n, 1, |i, _| v[i]);
        let cost = |v: &[f64]| {
            let c = col(v);
            0.5 * (c.transpose() * h * &c)[(0, 0)] + (0..n).map(|i| q[i] * v[i]).sum::<f64>()
        };
        let g = h * col(x);
        let scale = q.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        for i in 0..n {
            let gi = g[(i, 0)] + q[i];
            prop_assert!(x[i].abs() <= bound * (1.0 + 1e-12));
            if x[i] >= bound {
                prop_assert!(gi <= 1e-8 * scale, "upper {i}: g = {gi}");
            } else if x[i] <= -bound {
                prop_assert!(gi >= -1e-8 * scale, "lower {i}: g = {gi}");
            } else {
                prop_assert!(gi.abs() <= 1e-8 * scale, "free {i}: g = {gi}");
            }
        }
        let (ours, theirs) = (cost(x), cost(reference));
        prop_assert!(
            ours <= theirs + 1e-10 * (1.0 + theirs.abs()),
            "{ours} vs {theirs}"
        );
        for (a, b) in x.iter().zip(reference) {
            prop_assert!((a - b).abs() <= 1e-4 * bound.max(1.0), "{a} vs {b}");
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Against clarabel (an interior-point method: a second algorithm) on random SPD
        /// problems with a random number of active bounds.
        #[test]
        fn equals_the_interior_point_solution(
            n in 1usize..12,
            entries in proptest::collection::vec(-1.0f64..1.0, 16..160),
            q in proptest::collection::vec(-5.0f64..5.0, 12),
            bound in 0.05f64..2.0,
            delta in 0.01f64..1.0,
        ) {
            let h = spd(n, &entries, delta);
            let (lo, hi) = (vec![-bound; n], vec![bound; n]);
            let mut qp = BoxQp::new(h.as_ref(), &lo, &hi, BoxQpSettings::default()).expect("qp");
            let info = qp.solve(&q[..n]).expect("solve");
            let reference = clarabel(&h, &q[..n], &lo, &hi);
            prop_assert_eq!(info.status, BoxQpStatus::Solved, "{:?}", info);
            agrees_with(&h, &q[..n], bound, qp.x(), &reference)?;
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The safe phase alone, from x = 0 with no bound active, against clarabel.
        #[test]
        fn the_primal_phase_alone_equals_the_interior_point_solution(
            n in 1usize..12,
            entries in proptest::collection::vec(-1.0f64..1.0, 16..160),
            q in proptest::collection::vec(-5.0f64..5.0, 12),
            bound in 0.05f64..2.0,
            delta in 0.01f64..1.0,
        ) {
            let h = spd(n, &entries, delta);
            let (lo, hi) = (vec![-bound; n], vec![bound; n]);
            let mut qp = BoxQp::new(h.as_ref(), &lo, &hi, BoxQpSettings::default()).expect("qp");
            qp.q.copy_from_slice(&q[..n]);
            let q_col = faer::MatRef::from_column_major_slice(&q[..n], n, 1);
            let u0 = -(qp.w_matrix() * q_col);
            qp.unconstrained.copy_from_slice(u0.col_as_slice(0));
            qp.x.fill(0.0);
            let info = qp.primal_phase(0);
            prop_assert_eq!(info.status, BoxQpStatus::Solved, "{:?}", info);
            let reference = clarabel(&h, &q[..n], &lo, &hi);
            agrees_with(&h, &q[..n], bound, qp.x(), &reference)?;
        }
    }

    impl BoxQp {
        fn w_matrix(&self) -> Mat<f64> {
            Mat::from_fn(self.n, self.n, |i, j| self.w[j * self.n + i])
        }
    }

    #[test]
    fn a_warm_start_from_the_answer_takes_one_iteration() {
        let entries: Vec<f64> = (0..64)
            .map(|k| ((k * 37 % 23) as f64 / 11.0) - 1.0)
            .collect();
        let h = spd(8, &entries, 0.3);
        let q: Vec<f64> = (0..8).map(|k| 3.0 * ((k as f64) - 3.5)).collect();
        let mut qp = BoxQp::new(h.as_ref(), &[-1.0; 8], &[1.0; 8], Default::default()).expect("qp");
        let cold = qp.solve(&q).expect("solve");
        assert_eq!(cold.status, BoxQpStatus::Solved);
        assert!(cold.active > 0);
        let x = qp.x().to_vec();
        let warm = qp.solve(&q).expect("solve");
        assert_eq!(warm.status, BoxQpStatus::Solved);
        assert_eq!(warm.iterations, 1);
        assert_eq!(qp.x(), &x[..]);
    }

    #[test]
    fn the_many_active_branch_equals_the_few_active_branch() {
        // All but one variable pushed to a bound: the free-set route; then the same problem
        // with a weak push: the Schur route. Both against clarabel.
        let entries: Vec<f64> = (0..36)
            .map(|k| ((k * 13 % 17) as f64 / 8.0) - 1.0)
            .collect();
        let h = spd(6, &entries, 0.5);
        for scale in [0.1, 100.0] {
            let q: Vec<f64> = (0..6).map(|k| scale * (1.0 - 0.3 * k as f64)).collect();
            let mut qp =
                BoxQp::new(h.as_ref(), &[-1.0; 6], &[1.0; 6], Default::default()).expect("qp");
            let info = qp.solve(&q).expect("solve");
            assert_eq!(info.status, BoxQpStatus::Solved);
            let reference = clarabel(&h, &q, &[-1.0; 6], &[1.0; 6]);
            for (a, b) in qp.x().iter().zip(&reference) {
                assert!((a - b).abs() < 1e-7, "scale {scale}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn bad_data_is_an_error_not_an_answer() {
        let h = Mat::<f64>::identity(2, 2);
        let not_pd = Mat::from_fn(2, 2, |i, j| if i == j { -1.0 } else { 0.0 });
        assert!(matches!(
            BoxQp::new(not_pd.as_ref(), &[-1.0; 2], &[1.0; 2], Default::default()),
            Err(OptError::NotPositiveDefinite { .. })
        ));
        assert!(matches!(
            BoxQp::new(h.as_ref(), &[1.0, -1.0], &[0.0, 1.0], Default::default()),
            Err(OptError::InvalidParameter { .. })
        ));
        let mut qp = BoxQp::new(h.as_ref(), &[-1.0; 2], &[1.0; 2], Default::default()).expect("qp");
        assert!(matches!(
            qp.solve(&[f64::NAN, 0.0]),
            Err(OptError::NonFinite { .. })
        ));
        // A wrong "unconstrained minimiser" is caught by the KKT check.
        let info = qp
            .solve_with_unconstrained(&[-0.5, 0.0], &[0.9, 0.0])
            .expect("solve");
        assert_eq!(info.status, BoxQpStatus::NotCertified);
    }

    #[test]
    fn infinite_bounds_are_never_active() {
        let h = Mat::<f64>::identity(2, 2);
        let mut qp = BoxQp::new(
            h.as_ref(),
            &[f64::NEG_INFINITY, -1.0],
            &[f64::INFINITY, 1.0],
            Default::default(),
        )
        .expect("qp");
        let info = qp.solve(&[-50.0, -50.0]).expect("solve");
        assert_eq!(info.status, BoxQpStatus::Solved);
        assert_eq!(qp.x(), &[50.0, 1.0]);
        assert_eq!(qp.active_bound(0), ActiveBound::Free);
        assert_eq!(qp.active_bound(1), ActiveBound::Upper);
    }
}
