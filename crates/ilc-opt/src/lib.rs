#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

// The QP layer and collocation need clarabel (feature `qp`, on by default); the DARE does not.
#[cfg(feature = "qp")]
mod box_qp;
#[cfg(feature = "qp")]
mod collocation;
#[cfg(feature = "qp")]
mod error;
#[cfg(feature = "qp")]
mod matrix;
#[cfg(feature = "qp")]
mod psd;
#[cfg(feature = "qp")]
mod qp;
pub mod riccati;
#[cfg(feature = "qp")]
mod settings;

#[cfg(feature = "qp")]
pub use box_qp::{BoxQp, BoxQpInfo, BoxQpSettings, BoxQpStatus};
#[cfg(feature = "qp")]
pub use collocation::{Collocation, CollocationMethod, CollocationSolution};
#[cfg(feature = "qp")]
pub use error::{Infeasibility, OptError};
#[cfg(feature = "qp")]
pub use matrix::QpMatrix;
#[cfg(feature = "qp")]
pub use qp::{ActiveBound, QpProblem, QpSolution, QpSolveInfo, QpSolver, QpStatus};
pub use riccati::{solve_dare, DareSettings, DareSolution, RiccatiError};
#[cfg(feature = "qp")]
pub use settings::{QpSettings, QpSettingsBuilder};
