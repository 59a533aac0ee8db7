#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod collocation;
mod error;
mod matrix;
mod psd;
mod qp;
pub mod riccati;
mod settings;

pub use collocation::{Collocation, CollocationMethod, CollocationSolution};
pub use error::{Infeasibility, OptError};
pub use matrix::QpMatrix;
pub use qp::{ActiveBound, QpProblem, QpSolution, QpSolveInfo, QpSolver, QpStatus};
pub use riccati::{solve_dare, DareSettings, DareSolution, RiccatiError};
pub use settings::{QpSettings, QpSettingsBuilder};
