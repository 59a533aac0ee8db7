#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]
//!
//! # Modules and features
//!
//! Every module is public, with its own documentation: one module per linear law
//! ([`inverse`], [`norm_optimal`], [`lqr`], [`gradient`], [`filter`], `constrained`, with
//! the Riccati designs of [`lqr`] in [`riccati`]), [`nonlinear`] for the laws that
//! re-linearize a nonlinear nominal model every iteration (one file each), the [`law`]
//! interface and the [`trial`] loop (run on a plant, or stepped: [`Session`]). The linear
//! laws' items are also re-exported at the crate root, and [`prelude`] brings what the
//! example above uses in with one `use`.
//!
//! The plant abstraction lives in [`ilc_model::plant`] (so that other crates, e.g. an MPC
//! baseline, share it) and is re-exported here: [`Plant`], [`PlantError`],
//! [`SimulatedPlant`] and `NoisyPlant` (feature `noise`).
//!
//! | cargo feature | default | what it adds |
//! |---|---|---|
//! | `qp` | on | [`InverseSolver::Qp`], the constrained laws (`constrained`, `nonlinear::NonlinearConstrained`) through clarabel (`ilc-opt`), `Status::QpFailed` |
//! | `noise` | on | `NoisyPlant` (forwards `ilc-model/noise`: rand, rand_chacha, rand_distr) |
//!
//! Without `qp`, `ilc-opt` and clarabel are not built, and designing an
//! [`InverseSolver::Qp`] law is a [`LawError::Unsupported`] error.

pub mod basis;
#[cfg(feature = "qp")]
pub mod constrained;
pub mod error;
pub mod filter;
pub mod gradient;
pub mod guard;
pub mod inverse;
pub mod kalman;
pub mod law;
pub mod lqr;
pub mod noise_level;
pub mod nonlinear;
pub mod norm_optimal;
pub mod norm_optimal_sweep;
pub mod operator;
#[cfg(feature = "qp")]
pub mod points;
#[cfg(feature = "qp")]
mod qp_path;
// riccati.rs (owned elsewhere) links its public docs to the private `KRONECKER_ULPS`; allowed
// here, for that module only, until the link is fixed there.
#[allow(rustdoc::private_intra_doc_links)]
pub mod riccati;
pub mod schedule;
pub mod trial;

pub use basis::{Basis, BasisLaw, BasisSpec, Derivative, Feedforward};
#[cfg(feature = "qp")]
pub use constrained::{ConstrainedLaw, ConstrainedParams, PreviousInput, QpRecord};
pub use error::LawError;
pub use filter::{FilterLaw, FilterParams, FrequencyCheck, LearningFunction, QFilter};
pub use gradient::{
    GradientLaw, GradientParams, NominalGradientLaw, NominalGradientParams, StepRule,
};
pub use guard::Guard;
#[cfg(feature = "noise")]
pub use ilc_model::plant::NoisyPlant;
pub use ilc_model::plant::{Plant, PlantError, Saturating, SimulatedPlant};
pub use inverse::{InverseLaw, InverseParams, InverseSolver};
pub use kalman::{KalmanLaw, KalmanParams};
pub use law::{Checked, Design, LearningLaw, Nominal, TrialView, UpdateInfo};
pub use lqr::{LqrLaw, LqrMethod, LqrParams};
pub use norm_optimal::{NormOptimalLaw, NormOptimalParams};
#[cfg(feature = "qp")]
pub use points::{PointToPoint, PointUpdate};
pub use schedule::{GainSchedule, Scheduled};
pub use trial::{
    Best, Experiment, History, Outcome, Session, Snapshot, Status, StopRules, TrialLoop,
};

/// What a user needs to design a law, run it on a plant and read the outcome, plus the
/// model-side items of [`ilc_model::prelude`] (state space, discretization, references, faer):
/// `use ilc_laws::prelude::*;`.
///
/// ```
/// use ilc_laws::prelude::*;
/// let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
/// let nominal = Nominal::new(zoh(1.0)?, 100, vec![0.0; 4])?;
/// let mut plant = SimulatedPlant::new(&zoh(0.8)?, 100, &[0.0; 4])?;
/// let reference = Reference::circle(&Circle::seed(), 0.05, nominal.window())?;
/// let mut law = InverseParams::default().design(&nominal)?;
/// let outcome = TrialLoop::new(StopRules::default())
///     .run(&mut law, &mut plant, reference.lifted(), &vec![0.0; 200])?;
/// assert_eq!(outcome.status, Status::Converged);
/// # Ok::<(), LawError>(())
/// ```
pub mod prelude {
    pub use crate::{
        Design, FilterParams, GradientParams, InverseParams, InverseSolver, LawError, LearningLaw,
        LqrParams, Nominal, NormOptimalParams, Outcome, Status, StepRule, StopRules, TrialLoop,
        TrialView, UpdateInfo,
    };
    pub use ilc_model::prelude::*;
}

/// The workspace README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
struct WorkspaceReadme;
