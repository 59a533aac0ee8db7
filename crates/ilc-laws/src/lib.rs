#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod error;
mod filter;
mod gradient;
mod inverse;
mod law;
mod lqr;
mod plant;
mod qp_path;
pub mod riccati;
mod trial;

pub use error::LawError;
pub use filter::{FilterLaw, FilterParams, FrequencyCheck, LearningFunction, QFilter};
pub use gradient::{GradientLaw, GradientParams, StepRule};
pub use inverse::{InverseLaw, InverseParams, InverseSolver, NormOptimalLaw, NormOptimalParams};
pub use law::{Design, LearningLaw, Nominal, TrialView, UpdateInfo};
pub use lqr::{LqrLaw, LqrMethod, LqrParams};
pub use plant::{NoisyPlant, Plant, SimulatedPlant};
pub use trial::{History, Outcome, Snapshot, Status, StopRules, TrialLoop};
