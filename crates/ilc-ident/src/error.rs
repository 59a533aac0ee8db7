//! The error type of identification, [`IdentError`].
use thiserror::Error;

/// Why no model was identified. Every variant says what was expected and, where the data
/// are at fault, what would fix them.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum IdentError {
    /// A trial's signal has the wrong number of values.
    #[error("trial {trial}: `{what}` has {found} values, expected {expected} ({shape})")]
    Length {
        /// The trial (0-based, in the order given).
        trial: usize,
        /// `u` or `y`.
        what: &'static str,
        /// Values found.
        found: usize,
        /// Values expected.
        expected: usize,
        /// The expected shape in words, e.g. "N = 200 steps × m = 2 inputs".
        shape: String,
    },
    /// A NaN or an infinity in a trial.
    #[error(
        "trial {trial}: `{what}` has a non-finite value at step {step}, channel {channel}: {value}"
    )]
    NotFinite {
        /// The trial (0-based).
        trial: usize,
        /// `u` or `y`.
        what: &'static str,
        /// The step (row).
        step: usize,
        /// The channel (column).
        channel: usize,
        /// The value found.
        value: f64,
    },
    /// Fewer trials than unknowns can be determined from.
    #[error("{have} trial(s) cannot determine the model: {need}")]
    TooFewTrials {
        /// Trials given.
        have: usize,
        /// How many are needed, and why.
        need: String,
    },
    /// The trials' inputs do not excite every Markov block.
    #[error("the trials do not determine the model (a rank-deficient problem): {why}; {fix}")]
    RankDeficient {
        /// What is deficient, with the numbers.
        why: String,
        /// What would fix it.
        fix: String,
    },
    /// A setting out of its range.
    #[error("`{what}` must be {expected}")]
    Setting {
        /// The setting.
        what: &'static str,
        /// Its range, and the value given.
        expected: String,
    },
    /// A factorization failed or produced non-finite numbers.
    #[error("numerical failure: {0}")]
    Numerical(String),
}
