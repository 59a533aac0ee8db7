//! The QP layer: min ½xᵀPx + qᵀx subject to A_eq x = b, A_ineq x ≤ h and lower ≤ x ≤ upper.
//!
//! ```
//! use ilc_opt::{QpMatrix, QpProblem, QpSettings, QpSolver, QpStatus};
//! // min ½‖x‖² s.t. x_0 + x_1 = 2: the least-norm point (1, 1).
//! let problem = QpProblem::new(QpMatrix::from_dense(faer::Mat::<f64>::identity(2, 2).as_ref()), vec![0.0; 2])
//!     .with_equalities(QpMatrix::from_triplets(1, 2, &[(0, 0, 1.0), (0, 1, 1.0)])?, vec![2.0]);
//! let mut solver = QpSolver::new(&problem, &QpSettings::default())?;
//! let sol = solver.solve();
//! assert_eq!(sol.status, QpStatus::Solved);
//! assert!((sol.x[0] - 1.0).abs() < 1e-7 && (sol.x[1] - 1.0).abs() < 1e-7);
//! // Same solver, new right-hand side: x_0 + x_1 = 4.
//! solver.update_b(&[4.0])?;
//! assert!((solver.solve().x[0] - 2.0).abs() < 1e-7);
//! # Ok::<(), ilc_opt::OptError>(())
//! ```
use crate::error::{check_finite, check_no_nan};
use crate::psd::{check_psd, symmetric_upper};
use crate::{OptError, QpMatrix, QpSettings};
use clarabel::solver::{
    DefaultSolver, IPSolver, SolverStatus,
    SupportedConeT::{NonnegativeConeT, ZeroConeT},
};
use ilc_model::{check_len, DimensionError};
use serde::{Deserialize, Serialize};

/// The data of a convex QP: min ½xᵀPx + qᵀx s.t. A_eq x = b, A_ineq x ≤ h, lower ≤ x ≤ upper.
///
/// P is given in full (both triangles) and must be symmetric and positive semidefinite;
/// [`QpSolver::new`] checks it. Bounds may be ±∞ (then no constraint row is made for them).
#[derive(Debug, Clone)]
pub struct QpProblem {
    p: QpMatrix,
    q: Vec<f64>,
    a_eq: Option<(QpMatrix, Vec<f64>)>,
    a_ineq: Option<(QpMatrix, Vec<f64>)>,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
}

impl QpProblem {
    /// min ½xᵀPx + qᵀx without constraints (add them with the `with_*` methods).
    pub fn new(p: QpMatrix, q: Vec<f64>) -> Self {
        Self {
            p,
            q,
            a_eq: None,
            a_ineq: None,
            bounds: None,
        }
    }

    /// Adds the equalities A_eq x = b (replacing earlier ones).
    pub fn with_equalities(mut self, a_eq: QpMatrix, b: Vec<f64>) -> Self {
        self.a_eq = Some((a_eq, b));
        self
    }

    /// Adds the inequalities A_ineq x ≤ h (replacing earlier ones).
    pub fn with_inequalities(mut self, a_ineq: QpMatrix, h: Vec<f64>) -> Self {
        self.a_ineq = Some((a_ineq, h));
        self
    }

    /// Adds the bounds lower ≤ x ≤ upper (replacing earlier ones); entries may be ±∞.
    pub fn with_bounds(mut self, lower: Vec<f64>, upper: Vec<f64>) -> Self {
        self.bounds = Some((lower, upper));
        self
    }

    /// Number of variables n (= the length of q).
    pub fn n_variables(&self) -> usize {
        self.q.len()
    }

    /// Builds a solver and solves once; see [`QpSolver::new`] and [`QpSolver::solve`].
    ///
    /// # Errors
    /// As [`QpSolver::new`].
    pub fn solve(&self, settings: &QpSettings) -> Result<QpSolution, OptError> {
        Ok(QpSolver::new(self, settings)?.solve())
    }
}

/// How a solve ended: clarabel's `SolverStatus`, passed through faithfully, plus two outcomes
/// of this layer ([`QpStatus::NonFiniteSolution`], [`QpStatus::UpdateRejected`]).
///
/// The one QP status of the workspace (`ilc-mpc` re-exports it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum QpStatus {
    /// Not solved yet.
    Unsolved,
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to the reduced ("almost") tolerances.
    AlmostSolved,
    /// Primal infeasible: no x satisfies the constraints (x is a certificate, not a solution).
    PrimalInfeasible,
    /// Primal infeasible to reduced tolerances.
    AlmostPrimalInfeasible,
    /// Dual infeasible: the objective is unbounded below on the feasible set.
    DualInfeasible,
    /// Dual infeasible to reduced tolerances.
    AlmostDualInfeasible,
    /// The iteration limit was reached.
    MaxIterations,
    /// The time limit was reached.
    MaxTime,
    /// clarabel hit a numerical error (e.g. NaN in the data).
    NumericalError,
    /// clarabel stopped for lack of progress.
    InsufficientProgress,
    /// Stopped by a user callback.
    CallbackTerminated,
    /// clarabel reported `Solved`/`AlmostSolved`, but the point has a non-finite entry
    /// (reported by [`QpSolver::solve`] instead of the solved status).
    NonFiniteSolution,
    /// A data update before the solve was refused (e.g. [`QpSolver::update_q`] returned an
    /// error), so the solve was not run. Never produced by [`QpSolver::solve`] itself: a
    /// caller that goes on without the update reports it.
    UpdateRejected,
}

impl QpStatus {
    /// `Solved` or `AlmostSolved`: x is a (possibly reduced-accuracy) solution.
    pub fn has_solution(self) -> bool {
        matches!(self, Self::Solved | Self::AlmostSolved)
    }

    /// Any of the four (almost) primal/dual infeasible statuses.
    pub fn is_infeasible(self) -> bool {
        matches!(
            self,
            Self::PrimalInfeasible
                | Self::AlmostPrimalInfeasible
                | Self::DualInfeasible
                | Self::AlmostDualInfeasible
        )
    }

    fn from_clarabel(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Unsolved => Self::Unsolved,
            SolverStatus::Solved => Self::Solved,
            SolverStatus::AlmostSolved => Self::AlmostSolved,
            SolverStatus::PrimalInfeasible => Self::PrimalInfeasible,
            SolverStatus::AlmostPrimalInfeasible => Self::AlmostPrimalInfeasible,
            SolverStatus::DualInfeasible => Self::DualInfeasible,
            SolverStatus::AlmostDualInfeasible => Self::AlmostDualInfeasible,
            SolverStatus::MaxIterations => Self::MaxIterations,
            SolverStatus::MaxTime => Self::MaxTime,
            SolverStatus::NumericalError => Self::NumericalError,
            SolverStatus::InsufficientProgress => Self::InsufficientProgress,
            SolverStatus::CallbackTerminated => Self::CallbackTerminated,
        }
    }
}

/// Which bound of a variable is active at a solution (see [`QpSolver::active_bound`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActiveBound {
    /// Neither bound is active (or the variable has no finite bound).
    Free,
    /// x_i = lower_i is active.
    Lower,
    /// x_i = upper_i is active.
    Upper,
}

/// Status and counters of one solve, without the solution vectors (see
/// [`QpSolver::solve_in_place`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSolveInfo {
    /// How the solve ended.
    pub status: QpStatus,
    /// ½xᵀPx + qᵀx at the primal point (NaN when infeasible).
    pub objective: f64,
    /// Interior-point iterations taken.
    pub iterations: u32,
    /// clarabel's solve time in seconds.
    pub solve_time: f64,
}

/// The result of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// How the solve ended.
    pub status: QpStatus,
    /// The primal point: the solution if `status.has_solution()`, else the last iterate or an
    /// infeasibility certificate.
    pub x: Vec<f64>,
    /// ½xᵀPx + qᵀx at `x` (NaN when infeasible).
    pub objective: f64,
    /// Interior-point iterations taken.
    pub iterations: u32,
    /// clarabel's solve time in seconds.
    pub solve_time: f64,
    /// The constraint duals z ≥ 0 (Lagrange multipliers), one per constraint row in the
    /// order: the equalities A_eq x = b, the inequalities A_ineq x ≤ h, the finite upper
    /// bounds (by variable index), the finite lower bounds (by variable index). See
    /// [`QpSolver::duals`].
    pub duals: Vec<f64>,
    /// Per variable, the active bound by the rule of [`QpSolver::active_bound`] (all
    /// [`ActiveBound::Free`] without bounds).
    pub active_bounds: Vec<ActiveBound>,
}

/// A clarabel solver built once for a [`QpProblem`], reusable with new q, b, h or bounds.
///
/// [`QpSolver::new`] checks what clarabel does not:
/// - consistent dimensions of all data;
/// - finite P, q, A_eq, b, A_ineq, h (bounds may be ±∞, never NaN);
/// - P symmetric: |P_ij − P_ji| ≤ 1e-10 · max |P| (the averaged upper triangle is used);
/// - P positive semidefinite: P is split into the connected components of its sparsity graph
///   (P is PSD iff every such block is). Blocks of 1 or 2 variables are checked exactly in
///   closed form, blocks of up to `psd_check_max_block` variables (default 1000) exactly by
///   a dense eigenvalue decomposition, both with
///   λ_min ≥ −1e-10 · max |λ|; larger blocks only by the necessary conditions P_ii ≥ 0 and
///   P_ij² ≤ P_ii P_jj, which miss some indefinite matrices. Set `psd_check_max_block` higher
///   for an exact check at O(k³) cost.
///
/// Presolve is always off so that the update methods work. After a solve, the primal point,
/// the duals and the active bounds can be read without copying ([`QpSolver::x`],
/// [`QpSolver::duals`], [`QpSolver::active_bound`]).
pub struct QpSolver {
    inner: DefaultSolver<f64>,
    n: usize,
    m_eq: usize,
    m_ineq: usize,
    /// Row of the upper (lower) bound constraint of each variable, if it has a finite one.
    upper_row: Vec<Option<usize>>,
    lower_row: Vec<Option<usize>>,
    b: Vec<f64>,
    /// Buffer for q, so that `update_q` does not allocate.
    q: Vec<f64>,
}

impl std::fmt::Debug for QpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpSolver")
            .field("n", &self.n)
            .field("m_eq", &self.m_eq)
            .field("m_ineq", &self.m_ineq)
            .field("n_upper_bounds", &self.upper_row.iter().flatten().count())
            .field("n_lower_bounds", &self.lower_row.iter().flatten().count())
            .finish_non_exhaustive()
    }
}

/// A right-hand side of length `n` with finite entries.
fn check_rhs(what: &'static str, v: &[f64], n: usize) -> Result<(), OptError> {
    check_len(what, v, n)?;
    check_finite(what, v)
}

/// Bounds of length `n` without NaN.
fn check_bounds(lower: &[f64], upper: &[f64], n: usize) -> Result<(), OptError> {
    check_len("lower", lower, n)?;
    check_len("upper", upper, n)?;
    check_no_nan("lower", lower)?;
    check_no_nan("upper", upper)
}

/// The constraint row of every finite bound: upper bounds first (from row `row0`), then lower.
fn bound_rows(
    lower: &[f64],
    upper: &[f64],
    row0: usize,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let mut row = row0;
    let mut rows_of = |finite: &dyn Fn(usize) -> bool| -> Vec<Option<usize>> {
        (0..upper.len())
            .map(|i| {
                finite(i).then(|| {
                    row += 1;
                    row - 1
                })
            })
            .collect()
    };
    let upper_row = rows_of(&|i| upper[i] < f64::INFINITY);
    let lower_row = rows_of(&|i| lower[i] > f64::NEG_INFINITY);
    (upper_row, lower_row)
}

/// `a` (named `name`, its rows and columns named by `what`) fits `rhs` and n, all finite.
fn check_matrix(
    name: &'static str,
    what: [&'static str; 2],
    a: &QpMatrix,
    rhs_what: &'static str,
    rhs: &[f64],
    n: usize,
) -> Result<(), OptError> {
    check_dims(what, a, rhs.len(), n)?;
    a.check_finite(name)?;
    check_finite(rhs_what, rhs)
}

/// `a` is `rows`×`cols`; `what` names its rows and its columns.
fn check_dims(
    what: [&'static str; 2],
    a: &QpMatrix,
    rows: usize,
    cols: usize,
) -> Result<(), DimensionError> {
    for (what, expected, found) in [(what[0], rows, a.nrows()), (what[1], cols, a.ncols())] {
        if found != expected {
            return Err(DimensionError {
                what,
                expected,
                found,
            });
        }
    }
    Ok(())
}

impl QpSolver {
    /// Checks the data (see the type's documentation) and sets clarabel up.
    ///
    /// # Errors
    /// [`OptError::Dimension`], [`OptError::NonFinite`], [`OptError::NotSymmetric`],
    /// [`OptError::NotPositiveSemidefinite`], [`OptError::InvalidParameter`] for bad settings,
    /// [`OptError::Backend`] if clarabel still refuses the data.
    pub fn new(problem: &QpProblem, settings: &QpSettings) -> Result<Self, OptError> {
        let clarabel_settings = settings.to_clarabel()?;
        let n = problem.q.len();
        check_dims(
            ["rows of P (= length of q)", "columns of P (= length of q)"],
            &problem.p,
            n,
            n,
        )?;
        problem.p.check_finite("P")?;
        check_finite("q", &problem.q)?;
        let p_upper = symmetric_upper(&problem.p, "P")?;
        check_psd(&p_upper, settings.psd_check_max_block)?;

        let mut triplets: Vec<(usize, usize, f64)> = Vec::new();
        let mut b = Vec::new();
        let mut row0 = 0;
        let mut add_rows = |a: &QpMatrix, rhs: &[f64], triplets: &mut Vec<_>, b: &mut Vec<f64>| {
            triplets.extend(a.entries().map(|(i, j, v)| (row0 + i, j, v)));
            b.extend_from_slice(rhs);
            row0 += a.nrows();
        };
        let blocks = [
            (
                &problem.a_eq,
                "A_eq",
                "b",
                "rows of A_eq (= length of b)",
                "columns of A_eq (= number of variables)",
            ),
            (
                &problem.a_ineq,
                "A_ineq",
                "h",
                "rows of A_ineq (= length of h)",
                "columns of A_ineq (= number of variables)",
            ),
        ];
        let mut n_rows = [0; 2];
        for ((block, name, rhs_what, rows, cols), count) in blocks.into_iter().zip(&mut n_rows) {
            if let Some((a, rhs)) = block {
                check_matrix(name, [rows, cols], a, rhs_what, rhs, n)?;
                add_rows(a, rhs, &mut triplets, &mut b);
                *count = rhs.len();
            }
        }
        let [m_eq, m_ineq] = n_rows;
        let (mut upper_row, mut lower_row) = (vec![None; n], vec![None; n]);
        if let Some((lower, upper)) = &problem.bounds {
            check_bounds(lower, upper, n)?;
            (upper_row, lower_row) = bound_rows(lower, upper, b.len());
            for (i, &u) in upper
                .iter()
                .enumerate()
                .filter(|(_, u)| **u < f64::INFINITY)
            {
                triplets.push((b.len(), i, 1.0));
                b.push(u);
            }
            for (i, &l) in lower
                .iter()
                .enumerate()
                .filter(|(_, l)| **l > f64::NEG_INFINITY)
            {
                triplets.push((b.len(), i, -1.0));
                b.push(-l);
            }
        }
        let m = b.len();
        let a = QpMatrix::from_triplets(m, n, &triplets)?;
        let mut cones = Vec::new();
        if m_eq > 0 {
            cones.push(ZeroConeT(m_eq));
        }
        if m > m_eq {
            cones.push(NonnegativeConeT(m - m_eq));
        }
        let inner = DefaultSolver::new(
            &p_upper.csc,
            &problem.q,
            &a.csc,
            &b,
            &cones,
            clarabel_settings,
        )
        .map_err(|e| OptError::Backend(e.to_string()))?;
        Ok(Self {
            inner,
            n,
            m_eq,
            m_ineq,
            upper_row,
            lower_row,
            b,
            q: problem.q.clone(),
        })
    }

    /// Runs the interior-point method on the current data. Never panics on a failed solve:
    /// the outcome is in [`QpSolution::status`]. A `Solved`/`AlmostSolved` point with a
    /// non-finite entry is reported as [`QpStatus::NonFiniteSolution`].
    pub fn solve(&mut self) -> QpSolution {
        let info = self.solve_in_place();
        QpSolution {
            status: info.status,
            x: self.x().to_vec(),
            objective: info.objective,
            iterations: info.iterations,
            solve_time: info.solve_time,
            duals: self.duals().to_vec(),
            active_bounds: (0..self.n).map(|i| self.active_bound(i)).collect(),
        }
    }

    /// As [`QpSolver::solve`], but without copying the solution out (no allocation): read it
    /// with [`QpSolver::x`], [`QpSolver::duals`] and [`QpSolver::active_bound`].
    pub fn solve_in_place(&mut self) -> QpSolveInfo {
        self.inner.solve();
        let s = &self.inner.solution;
        let mut status = QpStatus::from_clarabel(s.status);
        if status.has_solution() && s.x.iter().any(|v| !v.is_finite()) {
            status = QpStatus::NonFiniteSolution;
        }
        QpSolveInfo {
            status,
            objective: s.obj_val,
            iterations: s.iterations,
            solve_time: s.solve_time,
        }
    }

    /// The primal point of the last solve (length n; zeros before the first solve).
    pub fn x(&self) -> &[f64] {
        &self.inner.solution.x
    }

    /// The constraint duals z of the last solve, in the row order of [`QpSolution::duals`].
    pub fn duals(&self) -> &[f64] {
        &self.inner.solution.z
    }

    /// Which bound of variable `i` is active at the last solve: a bound counts as active when
    /// its dual exceeds its slack (z > s, the test of OSQP's polish), the upper bound being
    /// tested first. [`ActiveBound::Free`] for a variable without finite bounds or `i ≥ n`.
    pub fn active_bound(&self, i: usize) -> ActiveBound {
        let sol = &self.inner.solution;
        let active = |row: Option<&Option<usize>>| {
            row.copied().flatten().is_some_and(
                |r| matches!((sol.z.get(r), sol.s.get(r)), (Some(z), Some(s)) if z > s),
            )
        };
        if active(self.upper_row.get(i)) {
            ActiveBound::Upper
        } else if active(self.lower_row.get(i)) {
            ActiveBound::Lower
        } else {
            ActiveBound::Free
        }
    }

    /// Replaces the linear cost q (length n).
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_q(&mut self, q: &[f64]) -> Result<(), OptError> {
        check_rhs("q", q, self.n)?;
        self.q.copy_from_slice(q);
        self.inner
            .update_q(&self.q)
            .map_err(|e| OptError::Backend(e.to_string()))
    }

    /// Replaces the right-hand side b of the equalities A_eq x = b.
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_b(&mut self, b: &[f64]) -> Result<(), OptError> {
        check_rhs("b", b, self.m_eq)?;
        self.push_b(0, b)
    }

    /// Replaces the right-hand side h of the inequalities A_ineq x ≤ h.
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_h(&mut self, h: &[f64]) -> Result<(), OptError> {
        check_rhs("h", h, self.m_ineq)?;
        self.push_b(self.m_eq, h)
    }

    /// Replaces the bounds. The pattern of infinite entries must stay that of the problem the
    /// solver was built with (an infinite bound has no constraint row to update).
    ///
    /// # Errors
    /// [`OptError::Dimension`] for a wrong length, [`OptError::BoundPattern`] for a changed
    /// pattern of infinite bounds, [`OptError::NonFinite`] for NaN; the data are then
    /// unchanged.
    pub fn update_bounds(&mut self, lower: &[f64], upper: &[f64]) -> Result<(), OptError> {
        check_bounds(lower, upper, self.n)?;
        let changed = |rows: &[Option<usize>], finite: &dyn Fn(usize) -> bool| {
            (0..self.n).find(|&i| rows[i].is_some() != finite(i))
        };
        let variable = changed(&self.upper_row, &|i| upper[i] < f64::INFINITY)
            .or_else(|| changed(&self.lower_row, &|i| lower[i] > f64::NEG_INFINITY));
        if let Some(variable) = variable {
            return Err(OptError::BoundPattern { variable });
        }
        for i in 0..self.n {
            if let Some(r) = self.upper_row[i] {
                self.b[r] = upper[i];
            }
            if let Some(r) = self.lower_row[i] {
                self.b[r] = -lower[i];
            }
        }
        self.push_b(0, &[])
    }

    /// Copies `part` into the right-hand side from row `offset` and hands it to clarabel.
    fn push_b(&mut self, offset: usize, part: &[f64]) -> Result<(), OptError> {
        self.b[offset..offset + part.len()].copy_from_slice(part);
        self.inner
            .update_b(&self.b)
            .map_err(|e| OptError::Backend(e.to_string()))
    }

    /// Number of variables n.
    pub fn n_variables(&self) -> usize {
        self.n
    }
}
