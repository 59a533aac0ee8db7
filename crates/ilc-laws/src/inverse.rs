//! ILC-QP (seed Algorithm 2) and its norm-optimal generalization.
//!
//! ILC-QP takes Δu = argmin ΔuᵀΔu subject to G_nominal Δu = e_k. G is square and invertible
//! for a lifted plant with the relative-degree shift, so the feasible set is the single point
//! G⁻¹e_k; the law solves it exactly with a factorization built once (never an explicit
//! inverse), by the plant-inversion recursion in O(N·n²), or — faithful to the seed's
//! `quadprog` — as a QP.
//!
//! ```
//! use ilc_laws::{Design, InverseParams, InverseSolver, Nominal, SimulatedPlant, Plant, TrialView};
//! use ilc_model::{Discretization, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 20, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 20, &[0.0; 4])?;
//! let e: Vec<f64> = (0..40).map(|i| (i as f64 * 0.3).cos()).collect();
//! let (u, y) = (vec![0.0; 40], vec![0.0; 40]);
//! let view = TrialView { iteration: 0, u: &u, y: &y, e: &e, error_norm: 1.0 };
//! let mut next = vec![0.0; 40];
//! for solver in [InverseSolver::Lu, InverseSolver::Recursion] {
//!     let mut law = InverseParams { solver }.design(&nominal)?;
//!     law.update(&view, &mut plant, &mut next)?;
//!     // G Δu reproduces e: with a perfect model one update removes the error.
//!     let mut g_du = vec![0.0; 40];
//!     plant.run(&next, &mut g_du)?;
//!     assert!(g_du.iter().zip(&e).all(|(a, b)| (a - b).abs() < 1e-8));
//! }
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::{Llt, PartialPivLu};
use faer::prelude::*;
use faer::{Mat, MatRef, Side};
use serde::{Deserialize, Serialize};

/// How ILC-QP solves G_nominal Δu = e_k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InverseSolver {
    /// LU factorization of the dense G, built once; O(N²) per update.
    #[default]
    Lu,
    /// Inversion of the nominal state-space model step by step: u_j chosen so that the
    /// predicted y_{j+r} equals e_j. O(N·n²) per update, no N² memory.
    Recursion,
    /// The seed's formulation: an equality-constrained QP solved by clarabel every
    /// iteration (slow; ≈ 4e-4 relative from the exact solution on the seed's G).
    Qp,
}

/// Parameters of ILC-QP.
///
/// | key | default | range |
/// |---|---|---|
/// | `solver` | `lu` | `lu`, `recursion`, `qp` |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct InverseParams {
    /// The linear-algebra path.
    pub solver: InverseSolver,
}

/// ILC-QP designed for a nominal model.
pub struct InverseLaw {
    path: InversePath,
    delta: Vec<f64>,
}

enum InversePath {
    Lu(PartialPivLu<f64>),
    Recursion(Recursion),
    Qp(crate::qp_path::EqualityQp),
}

/// The plant-inversion recursion: with w_{j+1} = A w_j + B_r u_j and y_{j+r} = C w_{j+1}
/// (B_r = A^{r−1}B), u_j = (C B_r)⁻¹ (e_j − C A w_j).
struct Recursion {
    a: Mat<f64>,
    b_r: Mat<f64>,
    ca: Mat<f64>,
    lead: PartialPivLu<f64>,
    n_steps: usize,
}

impl Recursion {
    fn new(nominal: &Nominal) -> Result<Self, LawError> {
        let sys = nominal.model();
        let r = nominal.window().relative_degree;
        if r == 0 {
            return Err(LawError::Unsupported(
                "the recursion path needs a strictly proper model (D = 0); use solver = \"lu\""
                    .into(),
            ));
        }
        if sys.n_inputs() != sys.n_outputs() {
            return Err(LawError::Unsupported(format!(
                "ILC-QP needs as many inputs as outputs for a square G (got {} inputs, {} outputs)",
                sys.n_inputs(),
                sys.n_outputs()
            )));
        }
        let mut b_r = sys.b().to_owned();
        for _ in 1..r {
            b_r = sys.a() * &b_r;
        }
        let cb = sys.c() * &b_r;
        check_invertible(cb.as_ref(), "the first Markov parameter C·A^{r−1}·B")?;
        Ok(Self {
            a: sys.a().to_owned(),
            ca: sys.c() * sys.a(),
            lead: cb.partial_piv_lu(),
            b_r,
            n_steps: nominal.n_steps(),
        })
    }

    fn solve(&self, e: &[f64], du: &mut [f64]) {
        let (n, m) = (self.a.nrows(), self.b_r.ncols());
        let p = m;
        let mut w = Mat::<f64>::zeros(n, 1);
        for j in 0..self.n_steps {
            let ej = MatRef::from_column_major_slice(&e[j * p..(j + 1) * p], p, 1);
            let rhs = ej - &self.ca * &w;
            let uj = self.lead.solve(&rhs);
            w = &self.a * &w + &self.b_r * &uj;
            for i in 0..m {
                du[j * m + i] = uj[(i, 0)];
            }
        }
    }
}

fn check_invertible(m: MatRef<'_, f64>, what: &str) -> Result<(), LawError> {
    let sv = m
        .singular_values()
        .map_err(|_| LawError::Factorization(format!("SVD of {what} failed")))?;
    let (max, min) = (
        sv.first().copied().unwrap_or(0.0),
        sv.last().copied().unwrap_or(0.0),
    );
    if min > f64::EPSILON * m.nrows() as f64 * max {
        Ok(())
    } else {
        Err(LawError::Unsupported(format!(
            "{what} is singular (σ_min/σ_max = {:.1e}): G_nominal is not invertible",
            min / max
        )))
    }
}

impl Design for InverseParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        let path = match self.solver {
            InverseSolver::Lu => {
                let g = nominal.dense()?.matrix();
                if g.nrows() != g.ncols() {
                    return Err(LawError::Unsupported(format!(
                        "ILC-QP needs a square G, got {}×{}",
                        g.nrows(),
                        g.ncols()
                    )));
                }
                // Partial-pivoting LU does not report singularity; the Markov parameter on
                // the diagonal of the (block-triangular) G decides it.
                Recursion::new(nominal)?;
                InversePath::Lu(g.partial_piv_lu())
            }
            InverseSolver::Recursion => InversePath::Recursion(Recursion::new(nominal)?),
            InverseSolver::Qp => {
                InversePath::Qp(crate::qp_path::EqualityQp::new(nominal.dense()?.matrix())?)
            }
        };
        Ok(Box::new(InverseLaw {
            path,
            delta: vec![0.0; nominal.n_inputs()],
        }))
    }
}

impl LearningLaw for InverseLaw {
    fn name(&self) -> &'static str {
        "qp"
    }
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let mut info = UpdateInfo::default();
        match &mut self.path {
            InversePath::Lu(lu) => {
                let mut rhs = Mat::from_fn(trial.e.len(), 1, |i, _| trial.e[i]);
                lu.solve_in_place(&mut rhs);
                for (d, v) in self.delta.iter_mut().zip(rhs.col_as_slice(0)) {
                    *d = *v;
                }
            }
            InversePath::Recursion(rec) => rec.solve(trial.e, &mut self.delta),
            InversePath::Qp(qp) => {
                info.qp_iterations = Some(qp.solve(trial.e, &mut self.delta)?);
            }
        }
        for ((n, u), d) in next.iter_mut().zip(trial.u).zip(&self.delta) {
            *n = u + d;
        }
        Ok(info)
    }
}

/// Parameters of norm-optimal ILC: Δu = argmin ‖e_k − G Δu‖²_Q + ‖Δu‖²_R with Q = q·I,
/// R = r·I, i.e. Δu = (q GᵀG + r I)⁻¹ q Gᵀ e_k. Monotone for every q, r > 0 when the model
/// is exact; r → 0 recovers ILC-QP, and r > 0 keeps it robust where G is ill-conditioned.
///
/// | key | default | range |
/// |---|---|---|
/// | `q` | 1.0 | > 0 |
/// | `r` | 1e-6 | > 0 |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormOptimalParams {
    /// Error weight q.
    pub q: f64,
    /// Input-change weight r.
    pub r: f64,
}

impl Default for NormOptimalParams {
    fn default() -> Self {
        Self { q: 1.0, r: 1e-6 }
    }
}

/// Norm-optimal ILC designed for a nominal model (a Cholesky factor of qGᵀG + rI).
pub struct NormOptimalLaw {
    g: Mat<f64>,
    llt: Llt<f64>,
    q: f64,
}

pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64, LawError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(LawError::InvalidParameter {
            what,
            expected: "finite and > 0",
            value,
        })
    }
}

impl Design for NormOptimalParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        let q = positive("q", self.q)?;
        let r = positive("r", self.r)?;
        let g = nominal.dense()?.matrix().to_owned();
        let mut h = Scale(q) * (g.transpose() * &g);
        for i in 0..h.nrows() {
            h[(i, i)] += r;
        }
        let llt = h
            .llt(Side::Lower)
            .map_err(|e| LawError::Factorization(format!("qGᵀG + rI: {e:?}")))?;
        Ok(Box::new(NormOptimalLaw { g, llt, q }))
    }
}

impl LearningLaw for NormOptimalLaw {
    fn name(&self) -> &'static str {
        "norm_optimal"
    }
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        let e = MatRef::from_column_major_slice(trial.e, trial.e.len(), 1);
        let mut rhs = Scale(self.q) * (self.g.transpose() * e);
        self.llt.solve_in_place(&mut rhs);
        for ((n, u), d) in next.iter_mut().zip(trial.u).zip(rhs.col_as_slice(0)) {
            *n = u + d;
        }
        Ok(UpdateInfo::default())
    }
}
