//! The seed-faithful QP path of ILC-QP: min ΔuᵀΔu s.t. G Δu = e_k, solved by clarabel
//! through `ilc-opt`, with the solver built once and only b = e_k updated per iteration.
//! Needs the cargo feature `qp` (on by default).
use crate::LawError;
use faer::MatRef;
use ilc_opt::{QpMatrix, QpProblem, QpSettings, QpSolver};

pub(crate) struct EqualityQp {
    solver: QpSolver,
}

impl EqualityQp {
    pub(crate) fn new(g: MatRef<'_, f64>, settings: &QpSettings) -> Result<Self, LawError> {
        let n = g.ncols();
        let hessian: Vec<(usize, usize, f64)> = (0..n).map(|i| (i, i, 2.0)).collect();
        let problem = QpProblem::new(QpMatrix::from_triplets(n, n, &hessian)?, vec![0.0; n])
            .with_equalities(QpMatrix::from_dense(g), vec![0.0; g.nrows()]);
        Ok(Self {
            solver: QpSolver::new(&problem, settings)?,
        })
    }

    /// Writes Δu; returns the interior-point iterations. A solve without a solution is
    /// [`LawError::QpNotSolved`] with the solver's status, which the trial loop reports as
    /// [`Status::QpFailed`](crate::Status::QpFailed).
    pub(crate) fn solve(&mut self, e: &[f64], du: &mut [f64]) -> Result<u32, LawError> {
        self.solver.update_b(e)?;
        let sol = self.solver.solve();
        if !sol.status.has_solution() {
            return Err(LawError::QpNotSolved {
                status: sol.status,
                iterations: sol.iterations,
                culprit: None,
            });
        }
        du.copy_from_slice(&sol.x);
        Ok(sol.iterations)
    }
}
