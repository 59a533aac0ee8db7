//! Norm-optimal ILC: Δu = argmin ‖e_k − G Δu‖²_Q + ‖Δu‖²_R, the generalization of ILC-QP
//! ([`crate::inverse`]) that stays robust where G is ill-conditioned. On an LTI model with
//! relative degree ≥ 1 the law is the two-pass Riccati form of [`crate::norm_optimal_sweep`]
//! (O(N·n²) per update, no G); otherwise ([`NormOptimalParams::design_dense`]) it factors
//! q GᵀG + r I of the nominal dense G once (Cholesky), and an update is two triangular solves.
//!
//! ```
//! use ilc_laws::norm_optimal::NormOptimalParams;
//! use ilc_laws::{Design, Nominal, SimulatedPlant, TrialView};
//! use ilc_model::{DenseLifted, Discretization, LiftedOperator, StateSpace};
//! let sys = StateSpace::double_integrator_2d(1.0)?.discretize(0.05, Discretization::ZeroOrderHold)?;
//! let nominal = Nominal::new(sys.clone(), 20, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&sys, 20, &[0.0; 4])?;
//! let e: Vec<f64> = (0..40).map(|i| (i as f64 * 0.3).cos()).collect();
//! let (u, y) = (vec![0.0; 40], vec![0.0; 40]);
//! let view = TrialView { iteration: 0, u: &u, y: &y, e: &e, error_norm: 1.0 };
//! let (q, r) = (1.0, 1e-2);
//! let mut law = NormOptimalParams { q, r, effort: 0.0 }.design(&nominal)?;
//! let mut du = vec![0.0; 40];
//! law.update(&view, &mut plant, &mut du)?; // u = 0, so next = Δu
//! // the normal equations: q Gᵀ(e − G Δu) = r Δu
//! let g = DenseLifted::new(&sys, 20, &[0.0; 4])?;
//! let mut g_du = vec![0.0; 40];
//! g.apply(&du, &mut g_du)?;
//! let residual: Vec<f64> = e.iter().zip(&g_du).map(|(a, b)| q * (a - b)).collect();
//! let mut gt = vec![0.0; 40];
//! g.apply_transpose(&residual, &mut gt)?;
//! assert!(gt.iter().zip(&du).all(|(a, d)| (a - r * d).abs() < 1e-9));
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::law::{apply_step, positive};
use crate::{Design, LawError, LearningLaw, Nominal, Plant, TrialView, UpdateInfo};
use faer::linalg::solvers::Llt;
use faer::prelude::*;
use faer::{Mat, MatRef, Side};
use serde::{Deserialize, Serialize};

/// Parameters of norm-optimal ILC: Δu = argmin ‖e_k − G Δu‖²_Q + ‖Δu‖²_R with Q = q·I,
/// R = r·I, i.e. Δu = (q GᵀG + r I)⁻¹ q Gᵀ e_k. Monotone for every q, r > 0 when the model
/// is exact; r → 0 recovers ILC-QP, and r > 0 damps the directions with σ² ≪ r (slower
/// learning there). It does not make the law robust by itself: the error never grows only
/// while the model error keeps the iteration positive (a phase error beyond 90° at a frequency
/// the law updates makes it grow for every r); `effort` > 0 makes the *input* iteration
/// contract there instead.
///
/// | key | default | range |
/// |---|---|---|
/// | `q` | 1.0 | > 0 |
/// | `r` | 1e-6 | > 0 |
/// | `effort` | 0 | ρ ≥ 0 |
///
/// With an effort weight ρ the cost is J = q‖e_{k+1}‖² + r‖u_{k+1} − u_k‖² + ρ‖u_{k+1}‖²,
/// Δu = (q GᵀG + (r + ρ) I)⁻¹ (q Gᵀ e_k − ρ u_k): for q = 1, r = λ Norrlöf's optimization
/// ILC u⁺ = ((ρ + λ)I + GᵀG)⁻¹((λI + GᵀG)u + Gᵀe). It no longer drives e to 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormOptimalParams {
    /// Error weight q.
    pub q: f64,
    /// Input-change weight r.
    pub r: f64,
    /// Input-size (effort) weight ρ.
    #[serde(default)]
    pub effort: f64,
}

impl Default for NormOptimalParams {
    fn default() -> Self {
        Self {
            q: 1.0,
            r: 1e-6,
            effort: 0.0,
        }
    }
}

/// q GᵀG + s I: the Hessian of the norm-optimal and constrained laws (s = r, plus the
/// effort weight where there is one).
pub(crate) fn weighted_gram(g: faer::MatRef<'_, f64>, q: f64, s: f64) -> faer::Mat<f64> {
    let mut h = Scale(q) * (g.transpose() * g);
    for i in 0..h.nrows() {
        h[(i, i)] += s;
    }
    h
}

/// Norm-optimal ILC designed for a nominal model (a Cholesky factor of qGᵀG + rI).
#[derive(Clone)]
pub struct NormOptimalLaw {
    /// G of the nominal model (n_outputs × n_inputs).
    g: Mat<f64>,
    llt: Llt<f64>,
    q: f64,
    effort: f64,
}

impl Design for NormOptimalParams {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        crate::Checked::check(self)?;
        match crate::norm_optimal_sweep::SweepNormOptimal::design(
            nominal,
            self.q,
            self.r,
            self.effort,
        )? {
            Some(sweep) => Ok(Box::new(sweep)),
            None => self.design_dense(nominal),
        }
    }
}

impl NormOptimalParams {
    /// Whether [`Design::design`] on `nominal` builds the dense G (a feedthrough, or more
    /// states than the two-pass form pays for); false where it takes the two-pass form, which
    /// needs no G at any N.
    pub fn needs_dense(&self, nominal: &Nominal) -> bool {
        !crate::norm_optimal_sweep::SweepNormOptimal::applies(nominal)
    }

    /// The dense law: a Cholesky factor of q GᵀG + (r + ρ)I of the nominal G, the check of the
    /// two-pass form and the path for models with a feedthrough.
    ///
    /// # Errors
    /// Parameters out of range, a G too large to form, a failed factorization.
    pub fn design_dense(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        crate::Checked::check(self)?;
        let (q, r, effort) = (self.q, self.r, self.effort);
        let g = nominal.dense()?.matrix().to_owned();
        let llt = weighted_gram(g.as_ref(), q, r + effort)
            .llt(Side::Lower)
            .map_err(|e| LawError::Factorization(format!("qGᵀG + rI: {e:?}")))?;
        Ok(Box::new(NormOptimalLaw { g, llt, q, effort }))
    }
}

impl LearningLaw for NormOptimalLaw {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        trial.check_lengths(next, self.g.ncols(), self.g.nrows())?;
        let e = MatRef::from_column_major_slice(trial.e, trial.e.len(), 1);
        let mut rhs = Scale(self.q) * (self.g.transpose() * e);
        if self.effort > 0.0 {
            for (i, u) in trial.u.iter().enumerate() {
                rhs[(i, 0)] -= self.effort * u;
            }
        }
        self.llt.solve_in_place(&mut rhs);
        apply_step(next, trial.u, rhs.col_as_slice(0), false);
        Ok(UpdateInfo::default())
    }
    fn clone_law(&self) -> Option<Box<dyn LearningLaw>> {
        Some(Box::new(self.clone()))
    }
}

impl crate::Checked for NormOptimalParams {
    fn check(&self) -> Result<(), LawError> {
        positive("q", self.q)?;
        positive("r", self.r)?;
        crate::law::non_negative("effort", self.effort)?;
        Ok(())
    }
}
