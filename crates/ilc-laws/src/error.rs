//! The error type of the laws, [`LawError`], and how it relates to a run's [`Status`](crate::Status).
use ilc_model::plant::PlantError;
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
    /// One entry of a per-channel parameter outside its admissible range.
    #[error("{what}[{index}] must be {expected}, got {value}")]
    InvalidEntry {
        /// Which parameter.
        what: &'static str,
        /// The entry (channel).
        index: usize,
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
    /// A QP of the law could not be set up (ilc-opt rejected the data or the settings).
    ///
    /// A QP that is set up but does not solve is not an error: the trial loop ends with
    /// [`Status::QpFailed`](crate::Status::QpFailed).
    #[cfg(feature = "qp")]
    #[error("QP: {0}")]
    Qp(#[from] ilc_opt::OptError),
    /// The QP of the law did not solve (the solver's status). The trial loop turns this into
    /// [`Status::QpFailed`](crate::Status::QpFailed) and keeps the history so far.
    #[cfg(feature = "qp")]
    #[error(
        "the QP did not solve: status {status:?} after {iterations} iterations{}",
        culprit.as_deref().map(|c| format!("; culprit: {c}")).unwrap_or_default()
    )]
    QpNotSolved {
        /// The solver's final status.
        status: ilc_opt::QpStatus,
        /// Interior-point iterations taken.
        iterations: u32,
        /// The constraint that makes it infeasible, when the law can name it.
        culprit: Option<String>,
    },
    /// An input (e.g. the initial one) outside a bound of the constrained law.
    #[error("the initial input violates {bound} at {samples}")]
    OutsideBounds {
        /// Which bound (`u_max`, `du_max`).
        bound: &'static str,
        /// The first violating samples, in words.
        samples: String,
    },
    /// The plant could not run a trial ([`PlantError::Trial`]).
    #[error(transparent)]
    Plant(PlantError),
}

/// A plant's [`PlantError::Model`] (e.g. a wrong slice length) becomes [`LawError::Model`],
/// as when the law itself finds it; any other plant error becomes [`LawError::Plant`].
impl From<PlantError> for LawError {
    fn from(err: PlantError) -> Self {
        match err {
            PlantError::Model(e) => LawError::Model(e),
            other => LawError::Plant(other),
        }
    }
}
