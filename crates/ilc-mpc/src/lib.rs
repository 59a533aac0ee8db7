#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod controller;
mod error;
mod settings;
mod trial;

pub use controller::{Mpc, QpStatus, StepInfo, StepPath, SATURATION_MARGIN};
pub use error::MpcError;
pub use ilc_opt::BoxQpStatus;
pub use settings::{MpcSettings, QpSolverChoice, Weight};
pub use trial::{Environment, Ideal, MpcStatus, MpcTrial, StatusCounts};
