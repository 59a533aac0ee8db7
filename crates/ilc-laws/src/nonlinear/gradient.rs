//! Gradient ILC on a nonlinear plant with the nominal model's gradient J(u)ᵀe.
use super::Along;
use crate::law::positive;
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use ilc_model::nonlinear::NonlinearModel;

/// Gradient ILC on a nonlinear plant with the nominal model's gradient: u⁺ = u + α J(u)ᵀ e,
/// J the nominal Jacobian at u_k, Jᵀe by the LTV adjoint recursion (O(N·n²), no dense J).
/// The model-free gradient has no counterpart here: its time-reversal trick measures Gᵀe
/// only because a linear G's adjoint is its time-reversed self.
#[derive(Debug)]
pub struct NonlinearGradient<M: NonlinearModel> {
    along: Along<M>,
    alpha: f64,
}

impl<M: NonlinearModel> NonlinearGradient<M> {
    /// The law for the nominal `model` over `n_steps` from `x0` with step α > 0.
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] for an α that is not finite and > 0,
    /// [`LawError::Model`] for an `x0` of the wrong length.
    pub fn new(model: M, x0: &[f64], n_steps: usize, alpha: f64) -> Result<Self, LawError> {
        let alpha = positive("alpha", alpha)?;
        Ok(Self {
            along: Along::new(model, x0, n_steps)?,
            alpha,
        })
    }
}

impl<M: NonlinearModel> LearningLaw for NonlinearGradient<M> {
    fn update(
        &mut self,
        trial: &TrialView<'_>,
        _plant: &mut dyn Plant,
        next: &mut [f64],
    ) -> Result<UpdateInfo, LawError> {
        use ilc_model::LiftedOperator;
        let ltv = self.along.linearize(trial, next)?;
        ltv.apply_transpose(trial.e, next)?;
        for (n, u) in next.iter_mut().zip(trial.u) {
            *n = u + self.alpha * *n;
        }
        Ok(UpdateInfo {
            step: Some(self.alpha),
            ..UpdateInfo::default()
        })
    }
}
