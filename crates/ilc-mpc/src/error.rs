//! The error type of the crate: inputs that make an MPC run meaningless.
//!
//! Scientific outcomes (a QP that fails, a state that blows up) are *not* errors; they are
//! reported as [`MpcStatus`](crate::MpcStatus) and [`StepPath`](crate::StepPath) values.
//!
//! ```
//! use ilc_mpc::{Mpc, MpcError, MpcSettings};
//! use ilc_model::StateSpace;
//! // A continuous model cannot be used for a sampled-data MPC.
//! let continuous = StateSpace::double_integrator_2d(1.0)?;
//! let err = Mpc::new(&continuous, MpcSettings::default()).unwrap_err();
//! assert!(matches!(err, MpcError::ContinuousModel));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use ilc_model::{DimensionError, ModelError};
use ilc_opt::OptError;
use thiserror::Error;

/// Everything that makes an MPC design or a trial meaningless.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum MpcError {
    /// The MPC needs a sampled (discrete-time) model.
    #[error("the MPC needs a discrete-time model; discretize the continuous model first")]
    ContinuousModel,
    /// A vector, a weight diagonal or a model dimension has the wrong size for its role (the
    /// workspace's one dimension-error shape).
    #[error(transparent)]
    Dimension(#[from] DimensionError),
    /// A setting outside its admissible range.
    #[error("{what} must be {expected}, got {value}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
        /// The admissible range, in words.
        expected: &'static str,
        /// The value found.
        value: f64,
    },
    /// A NaN or an infinity in an input vector.
    #[error("{what} has a non-finite entry at index {index}: {value}")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Index of the offending entry.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The MPC predicts y = C x; a model with a direct feedthrough D ≠ 0 is not supported.
    #[error("the {which} model has a non-zero feedthrough D; the MPC assumes y = C x")]
    Feedthrough {
        /// `"nominal"` or `"actual"`.
        which: &'static str,
    },
    /// The actual plant is sampled with a different period than the nominal model.
    #[error("sample times differ: nominal model {nominal} s, actual plant {actual} s")]
    SampleTime {
        /// The nominal model's sample time.
        nominal: f64,
        /// The actual plant's sample time (`NaN` for a continuous plant).
        actual: f64,
    },
    /// The reference must be sampled at the output steps 1..N.
    #[error("the reference must start at output step 1, its window starts at step {first_step}")]
    ReferenceWindow {
        /// The first output step of the reference's window.
        first_step: usize,
    },
    /// The condensed Hessian ΓᵀQΓ + R is not positive definite to working precision.
    #[error("the condensed Hessian is not positive definite (Cholesky failed)")]
    Hessian,
    /// The QP layer rejected the problem data at setup.
    #[error("the QP layer rejected the MPC's QP: {0}")]
    Qp(#[from] OptError),
    /// An error from the model crate.
    #[error(transparent)]
    Model(#[from] ModelError),
}
