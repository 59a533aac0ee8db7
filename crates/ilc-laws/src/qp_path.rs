//! The seed-faithful QP path of ILC-QP: min ΔuᵀΔu s.t. G Δu = e_k, solved by clarabel
//! through `ilc-opt`, with the solver built once and only b = e_k updated per iteration.
use crate::LawError;
use faer::MatRef;
use ilc_opt::{QpMatrix, QpProblem, QpSettings, QpSolver};

pub(crate) struct EqualityQp {
    solver: QpSolver,
}

impl EqualityQp {
    pub(crate) fn new(g: MatRef<'_, f64>) -> Result<Self, LawError> {
        let n = g.ncols();
        let hessian: Vec<(usize, usize, f64)> = (0..n).map(|i| (i, i, 2.0)).collect();
        let qp_err = |e: ilc_opt::OptError| LawError::Qp(e.to_string());
        let problem = QpProblem::new(
            QpMatrix::from_triplets(n, n, &hessian).map_err(qp_err)?,
            vec![0.0; n],
        )
        .with_equalities(QpMatrix::from_dense(g), vec![0.0; g.nrows()]);
        Ok(Self {
            solver: QpSolver::new(&problem, &QpSettings::default()).map_err(qp_err)?,
        })
    }

    /// Writes Δu; returns the interior-point iterations. A solve without a solution is an
    /// error the trial loop reports as a failed run.
    pub(crate) fn solve(&mut self, e: &[f64], du: &mut [f64]) -> Result<u32, LawError> {
        self.solver
            .update_b(e)
            .map_err(|err| LawError::Qp(err.to_string()))?;
        let sol = self.solver.solve();
        if !sol.status.has_solution() {
            return Err(LawError::Qp(format!(
                "the ILC-QP step did not solve: status {:?} after {} iterations",
                sol.status, sol.iterations
            )));
        }
        du.copy_from_slice(&sol.x);
        Ok(sol.iterations)
    }
}
