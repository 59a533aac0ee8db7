#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]
//!
//! # Modules and features
//!
//! Every module is public, with its own documentation; the items a user needs are also
//! re-exported at the crate root, and [`prelude`] brings the common ones in with one `use`.
//! [`faer`] is re-exported, so a model can be built without depending on faer directly
//! (`ilc_model::faer::mat![..]`).
//!
//! | cargo feature | default | what it adds |
//! |---|---|---|
//! | `noise` | on | `plant::NoisyPlant` (pulls in `rand`, `rand_chacha`, `rand_distr`) |

pub mod bound;
mod check;
pub mod contraction;
pub mod discretize;
pub mod error;
pub mod interconnect;
pub mod intersample;
pub mod kernel;
pub mod lift;
pub mod nonlinear;
pub mod plant;
pub mod reference;
pub mod spectral;
pub mod system;
pub mod tf;

pub use faer;

pub use bound::{BoundKind, Certificate};
pub use contraction::{contraction, Contraction};
pub use discretize::{expm, Discretization};
pub use error::{check_len, DimensionError, ModelError};
pub use intersample::{
    intersample_error, intersample_trace, IntersampleDeviation, IntersampleSettings,
    IntersampleTrace,
};
pub use lift::{markov_toeplitz, DenseLifted, LiftedOperator, OutputWindow, StateSpaceLifted};
#[cfg(feature = "noise")]
pub use plant::NoisyPlant;
pub use plant::{Plant, PlantError, Saturating, SimulatedPlant};
pub use reference::{AngleProfile, Circle, Reference, Selection, Waypoint};
pub use system::{mat_from_rows, Simulation, StateSpace, TimeDomain};
pub use tf::{pid, TransferFunction};

/// The items most programs need: `use ilc_model::prelude::*;`.
///
/// ```
/// use ilc_model::prelude::*;
/// let a = faer::mat![[1.0, 0.1], [0.0, 1.0]];
/// let b = faer::mat![[0.005], [0.1]];
/// let c = faer::mat![[1.0, 0.0]];
/// let sys = StateSpace::new(a, b, c, None, TimeDomain::Discrete { dt: 0.1 })?;
/// let mut plant = SimulatedPlant::new(&sys, 10, &[0.0; 2])?;
/// let mut y = vec![0.0; plant.n_outputs()];
/// plant.run(&[1.0; 10], &mut y)?;
/// # Ok::<(), PlantError>(())
/// ```
pub mod prelude {
    pub use crate::faer;
    #[cfg(feature = "noise")]
    pub use crate::plant::NoisyPlant;
    pub use crate::plant::{Plant, PlantError, Saturating, SimulatedPlant};
    pub use crate::{
        Circle, DenseLifted, Discretization, LiftedOperator, ModelError, OutputWindow, Reference,
        StateSpace, StateSpaceLifted, TimeDomain,
    };
}
