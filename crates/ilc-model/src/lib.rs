#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod check;
mod contraction;
mod discretize;
mod error;
mod lift;
mod reference;
mod system;

pub use contraction::{contraction, Contraction};
pub use discretize::{expm, Discretization};
pub use error::{check_len, DimensionError, ModelError};
pub use lift::{markov_toeplitz, DenseLifted, LiftedOperator, OutputWindow, StateSpaceLifted};
pub use reference::{AngleProfile, Circle, Reference, Waypoint};
pub use system::{mat_from_rows, Simulation, StateSpace, TimeDomain};
