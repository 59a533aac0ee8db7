use ilc_model::ModelError;
use thiserror::Error;

/// Why a law could not be designed or an update could not be computed.
///
/// Scientific outcomes (divergence, stalling, a QP that did not solve) are not errors: they
/// end the trial loop with a [`Status`](crate::Status).
#[derive(Debug, Error, Clone)]
#[non_exhaustive]
pub enum LawError {
    /// The model layer rejected something (dimensions, non-finite data, singular model).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A parameter outside its admissible range.
    #[error("{what} must be {expected}, got {value}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The admissible range, in words.
        expected: &'static str,
        /// The value found.
        value: f64,
    },
    /// A vector of the wrong length reached the law or the loop.
    #[error("{what} has length {found}, expected {expected}")]
    Length {
        /// Which vector.
        what: &'static str,
        /// Its length.
        found: usize,
        /// The expected length.
        expected: usize,
    },
    /// A factorization failed (e.g. a weight that is not positive definite).
    #[error("factorization failed: {0}")]
    Factorization(String),
    /// The law's assumptions do not hold for this plant.
    #[error("{0}")]
    Unsupported(String),
    /// The Riccati equation has no usable solution.
    #[error(transparent)]
    Riccati(#[from] crate::riccati::RiccatiError),
    /// A QP of the law could not be set up or did not solve.
    #[error("QP: {0}")]
    Qp(String),
    /// The plant could not run a trial.
    #[error("plant trial failed: {0}")]
    Plant(String),
}
