#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod collocation;
mod error;
mod matrix;
mod psd;
mod qp;
mod settings;

pub use collocation::{Collocation, CollocationMethod, CollocationSolution};
pub use error::{Infeasibility, OptError};
pub use matrix::QpMatrix;
pub use qp::{ActiveBound, QpProblem, QpSolution, QpSolveInfo, QpSolver, QpStatus};
pub use settings::{QpSettings, QpSettingsBuilder};
