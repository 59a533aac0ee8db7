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
use crate::psd::{check_psd, symmetric_upper};
use crate::{OptError, QpMatrix, QpSettings};
use clarabel::solver::{
    DefaultSolver, IPSolver, SolverStatus,
    SupportedConeT::{NonnegativeConeT, ZeroConeT},
};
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

/// How a solve ended: clarabel's `SolverStatus`, passed through faithfully.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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
/// Presolve is always off so that the update methods work.
pub struct QpSolver {
    inner: DefaultSolver<f64>,
    n: usize,
    m_eq: usize,
    m_ineq: usize,
    upper_idx: Vec<usize>,
    lower_idx: Vec<usize>,
    b: Vec<f64>,
}

impl std::fmt::Debug for QpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpSolver")
            .field("n", &self.n)
            .field("m_eq", &self.m_eq)
            .field("m_ineq", &self.m_ineq)
            .field("n_upper_bounds", &self.upper_idx.len())
            .field("n_lower_bounds", &self.lower_idx.len())
            .finish_non_exhaustive()
    }
}

fn check_len(what: &'static str, v: &[f64], n: usize, expected: &str) -> Result<(), OptError> {
    if v.len() == n {
        Ok(())
    } else {
        Err(OptError::Dimension {
            what,
            rows: v.len(),
            cols: 1,
            expected: format!("length {n} ({expected})"),
        })
    }
}

fn check_finite(what: &'static str, v: &[f64]) -> Result<(), OptError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(row) => Err(OptError::NonFinite {
            what,
            row,
            col: 0,
            value: v[row],
        }),
        None => Ok(()),
    }
}

fn check_no_nan(what: &'static str, v: &[f64]) -> Result<(), OptError> {
    match v.iter().position(|x| x.is_nan()) {
        Some(row) => Err(OptError::NonFinite {
            what,
            row,
            col: 0,
            value: v[row],
        }),
        None => Ok(()),
    }
}

fn check_matrix(
    what: &'static str,
    a: &QpMatrix,
    rhs_what: &'static str,
    rhs: &[f64],
    n: usize,
) -> Result<(), OptError> {
    if a.ncols() != n || a.nrows() != rhs.len() {
        return Err(OptError::Dimension {
            what,
            rows: a.nrows(),
            cols: a.ncols(),
            expected: format!("{}×{n} (rows = length of {rhs_what})", rhs.len()),
        });
    }
    a.check_finite(what)?;
    check_finite(rhs_what, rhs)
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
        if problem.p.nrows() != n || problem.p.ncols() != n {
            return Err(OptError::Dimension {
                what: "P",
                rows: problem.p.nrows(),
                cols: problem.p.ncols(),
                expected: format!("{n}×{n} (n = length of q)"),
            });
        }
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
        let mut m_eq = 0;
        if let Some((a, rhs)) = &problem.a_eq {
            check_matrix("A_eq", a, "b", rhs, n)?;
            add_rows(a, rhs, &mut triplets, &mut b);
            m_eq = rhs.len();
        }
        let mut m_ineq = 0;
        if let Some((a, rhs)) = &problem.a_ineq {
            check_matrix("A_ineq", a, "h", rhs, n)?;
            add_rows(a, rhs, &mut triplets, &mut b);
            m_ineq = rhs.len();
        }
        let (mut upper_idx, mut lower_idx) = (Vec::new(), Vec::new());
        if let Some((lower, upper)) = &problem.bounds {
            check_len("lower", lower, n, "one bound per variable")?;
            check_len("upper", upper, n, "one bound per variable")?;
            check_no_nan("lower", lower)?;
            check_no_nan("upper", upper)?;
            upper_idx = (0..n).filter(|&i| upper[i] < f64::INFINITY).collect();
            lower_idx = (0..n).filter(|&i| lower[i] > f64::NEG_INFINITY).collect();
            for &i in &upper_idx {
                triplets.push((row0, i, 1.0));
                b.push(upper[i]);
                row0 += 1;
            }
            for &i in &lower_idx {
                triplets.push((row0, i, -1.0));
                b.push(-lower[i]);
                row0 += 1;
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
            upper_idx,
            lower_idx,
            b,
        })
    }

    /// Runs the interior-point method on the current data. Never panics on a failed solve:
    /// the outcome is in [`QpSolution::status`].
    pub fn solve(&mut self) -> QpSolution {
        self.inner.solve();
        let s = &self.inner.solution;
        QpSolution {
            status: QpStatus::from_clarabel(s.status),
            x: s.x.clone(),
            objective: s.obj_val,
            iterations: s.iterations,
            solve_time: s.solve_time,
        }
    }

    /// Replaces the linear cost q (length n).
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_q(&mut self, q: &[f64]) -> Result<(), OptError> {
        check_len("q", q, self.n, "one entry per variable")?;
        check_finite("q", q)?;
        self.inner
            .update_q(&q.to_vec())
            .map_err(|e| OptError::Backend(e.to_string()))
    }

    /// Replaces the right-hand side b of the equalities A_eq x = b.
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_b(&mut self, b: &[f64]) -> Result<(), OptError> {
        check_len("b", b, self.m_eq, "one entry per equality")?;
        check_finite("b", b)?;
        self.b[..self.m_eq].copy_from_slice(b);
        self.push_b()
    }

    /// Replaces the right-hand side h of the inequalities A_ineq x ≤ h.
    ///
    /// # Errors
    /// [`OptError::Dimension`] or [`OptError::NonFinite`]; the data are then unchanged.
    pub fn update_h(&mut self, h: &[f64]) -> Result<(), OptError> {
        check_len("h", h, self.m_ineq, "one entry per inequality")?;
        check_finite("h", h)?;
        self.b[self.m_eq..self.m_eq + self.m_ineq].copy_from_slice(h);
        self.push_b()
    }

    /// Replaces the bounds. The pattern of infinite entries must stay that of the problem the
    /// solver was built with (an infinite bound has no constraint row to update).
    ///
    /// # Errors
    /// [`OptError::Dimension`] for a wrong length or a changed pattern of infinite bounds,
    /// [`OptError::NonFinite`] for NaN.
    pub fn update_bounds(&mut self, lower: &[f64], upper: &[f64]) -> Result<(), OptError> {
        check_len("lower", lower, self.n, "one bound per variable")?;
        check_len("upper", upper, self.n, "one bound per variable")?;
        check_no_nan("lower", lower)?;
        check_no_nan("upper", upper)?;
        let upper_idx: Vec<usize> = (0..self.n).filter(|&i| upper[i] < f64::INFINITY).collect();
        let lower_idx: Vec<usize> = (0..self.n)
            .filter(|&i| lower[i] > f64::NEG_INFINITY)
            .collect();
        if upper_idx != self.upper_idx || lower_idx != self.lower_idx {
            return Err(OptError::Dimension {
                what: "bounds",
                rows: self.n,
                cols: 2,
                expected: "the same pattern of infinite bounds as when the solver was built".into(),
            });
        }
        let off = self.m_eq + self.m_ineq;
        for (k, &i) in self.upper_idx.iter().enumerate() {
            self.b[off + k] = upper[i];
        }
        let off = off + self.upper_idx.len();
        for (k, &i) in self.lower_idx.iter().enumerate() {
            self.b[off + k] = -lower[i];
        }
        self.push_b()
    }

    fn push_b(&mut self) -> Result<(), OptError> {
        self.inner
            .update_b(&self.b)
            .map_err(|e| OptError::Backend(e.to_string()))
    }

    /// Number of variables n.
    pub fn n_variables(&self) -> usize {
        self.n
    }
}
