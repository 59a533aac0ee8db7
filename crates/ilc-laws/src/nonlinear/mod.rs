//! ILC on a nonlinear plant: every law here re-linearizes the *nominal* nonlinear model's
//! lifted map y(u) every iteration, along the nominal model simulated with the current input
//! u_k, and works with the Jacobian J(u_k) of that linear time-varying trial through its
//! recursions and products — no dense J.
//!
//! | law | update δu = u⁺ − u | per iteration |
//! |---|---|---|
//! | [`NewtonParams`] → [`NewtonLaw`] | γ J⁻¹e | O(N·n²) |
//! | [`NonlinearNormOptimal`] | (q JᵀJ + r I)⁻¹ q Jᵀe, by [`lq_tracking_step`] | O(N·(n + m)³) |
//! | [`NonlinearGradient`] | α Jᵀe | O(N·n²) |
//! | `NonlinearConstrained` (cargo feature `qp`) | the QP of [`crate::ConstrainedParams`] with J(u_k) in place of G | one clarabel solve |
//!
//! Newton ILC computes J⁻¹e by the plant-inversion recursion of the linearized trial.
//! With w_0 = 0, per step t: δu_t = (C_{t+1} B_t)⁻¹ (γ e_t − C_{t+1} A_t w_t), then
//! w_{t+1} = A_t w_t + B_t δu_t, so that C_{t+1} w_{t+1} = γ e_t (relative degree 1, as the
//! unicycle's lifted map has while v ≠ 0). A singular C_{t+1} B_t — v = 0 makes ω invisible in
//! the position — is an error naming the step, never a NaN.
//!
//! ```
//! use ilc_laws::nonlinear::NewtonParams;
//! use ilc_laws::{StopRules, TrialLoop, Status};
//! use ilc_model::nonlinear::{NonlinearPlant, Unicycle};
//! use ilc_model::{Circle, OutputWindow, Reference};
//! let n = 200;
//! let x0 = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
//! let nominal = Unicycle::new(0.05, 1.0, 1.0)?;
//! let mut robot = NonlinearPlant::new(Unicycle::new(0.05, 0.8, 0.9)?, n, &x0)?;
//! let window = OutputWindow { n_steps: n, relative_degree: 1 };
//! let reference = Reference::circle(&Circle::seed(), 0.05, window)?;
//! let mut law = NewtonParams::default().design(nominal, &x0, n)?;
//! let rules = StopRules { tolerance: 0.01, max_iterations: 30, ..StopRules::default() };
//! let out = TrialLoop::new(rules).run(&mut law, &mut robot, reference.lifted(), &vec![0.6; 2 * n])?;
//! assert_eq!((out.status, out.history.error_2.len() - 1), (Status::Converged, 10));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::{LawError, TrialView};
use ilc_model::nonlinear::{linearize, NonlinearModel};

#[cfg(feature = "qp")]
mod constrained;
mod gradient;
mod lq_sweep;
mod newton;
mod norm_optimal;

#[cfg(feature = "qp")]
pub use constrained::NonlinearConstrained;
pub use gradient::NonlinearGradient;
pub use newton::{NewtonLaw, NewtonParams};
pub use norm_optimal::{lq_tracking_step, NonlinearNormOptimal};

/// The nominal model with its trial: what every law here linearizes along.
#[derive(Debug)]
struct Along<M: NonlinearModel> {
    model: M,
    x0: Vec<f64>,
    n_steps: usize,
}

impl<M: NonlinearModel> Along<M> {
    fn new(model: M, x0: &[f64], n_steps: usize) -> Result<Self, LawError> {
        ilc_model::check_len("x0", x0, model.dims().0).map_err(ilc_model::ModelError::from)?;
        Ok(Self {
            model,
            x0: x0.to_vec(),
            n_steps,
        })
    }
    /// Checks the trial's lengths and linearizes the nominal model along `trial.u`.
    fn linearize(
        &self,
        trial: &TrialView<'_>,
        next: &[f64],
    ) -> Result<ilc_model::nonlinear::LtvLifted, LawError> {
        let (_, m, p) = self.model.dims();
        trial.check_lengths(next, self.n_steps * m, self.n_steps * p)?;
        Ok(linearize(&self.model, &self.x0, trial.u)?.0)
    }
}
