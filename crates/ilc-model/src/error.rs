//! The error type of the model layer, [`ModelError`].
use thiserror::Error;

/// A vector (or one dimension of a matrix) of the wrong length: the one dimension-error shape
/// shared by the workspace's crates (`ilc-opt` and `ilc-mpc` wrap it with `#[from]`).
///
/// Build it with [`check_len`], or directly for a matrix dimension (`what` then names the
/// dimension, e.g. `"P rows"`).
///
/// ```
/// use ilc_model::{check_len, DimensionError};
/// let err = check_len("x0", &[0.0; 3], 4).unwrap_err();
/// assert_eq!(err, DimensionError { what: "x0", expected: 4, found: 3 });
/// assert_eq!(err.to_string(), "`x0` has length 3, expected 4");
/// ```
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq, Hash)]
#[error("`{what}` has length {found}, expected {expected}")]
pub struct DimensionError {
    /// Which vector (or matrix dimension).
    pub what: &'static str,
    /// The length required.
    pub expected: usize,
    /// The length found.
    pub found: usize,
}

/// Checks that `v` has length `expected`.
///
/// The single length check of the workspace: the other crates call this one and convert the
/// [`DimensionError`] into their own error type with `?`.
///
/// # Errors
/// A [`DimensionError`] naming `what` when `v.len() != expected`.
pub fn check_len<T>(what: &'static str, v: &[T], expected: usize) -> Result<(), DimensionError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(DimensionError {
            what,
            expected,
            found: v.len(),
        })
    }
}

/// Everything that can make a model, a lifting or a contraction check meaningless.
///
/// Each variant names what was expected, so the message can be shown to a user as is.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// A matrix has the wrong shape for its role.
    #[error("dimension mismatch: {what} is {rows}×{cols}, expected {expected}")]
    Dimension {
        /// Which matrix or vector.
        what: &'static str,
        /// Its number of rows (or length).
        rows: usize,
        /// Its number of columns (1 for a vector).
        cols: usize,
        /// A description of the expected shape.
        expected: String,
    },
    /// A NaN or an infinity where a finite number is required.
    #[error("{what} has a non-finite entry at ({row}, {col}): {value}")]
    NonFinite {
        /// Which matrix or vector.
        what: &'static str,
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// The value found.
        value: f64,
    },
    /// A scalar parameter outside its admissible range.
    #[error("{what} must be {expected}, got {value}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The admissible range, in words.
        expected: &'static str,
        /// The value found.
        value: f64,
    },
    /// The operation needs a discrete-time model (or a continuous one, for discretization).
    /// The message says how to get one.
    #[error(
        "{operation} needs a {expected}-time model{}",
        time_domain_hint(expected)
    )]
    WrongTimeDomain {
        /// The operation that was asked for.
        operation: &'static str,
        /// `"discrete"` or `"continuous"`.
        expected: &'static str,
    },
    /// No Markov parameter up to the state dimension is non-zero: the input never reaches the
    /// output, and no output shift can make the lifted G invertible.
    #[error(
        "the input never reaches the output: the Markov parameters D, CB, …, CA^{checked}B are all zero, so the lifted G is singular for every output shift"
    )]
    NoInputToOutput {
        /// The highest power of A checked (the state dimension − 1, by Cayley–Hamilton).
        checked: usize,
    },
    /// The nominal lifted matrix is singular to working precision.
    #[error("the nominal lifted G is singular to working precision (σ_min / σ_max = {ratio:e})")]
    Singular {
        /// The ratio of the smallest to the largest singular value.
        ratio: f64,
    },
    /// A dense factorization failed to converge.
    #[error("{0} did not converge")]
    NoConvergence(&'static str),
    /// A transfer function whose numerator has a higher degree than its denominator: it
    /// has no state-space realization (it would differentiate its input).
    #[error(
        "improper transfer function: numerator degree {num_degree} > denominator degree {den_degree} (no state-space realization)"
    )]
    Improper {
        /// Degree of the numerator (after removing exactly-zero leading coefficients).
        num_degree: usize,
        /// Degree of the denominator.
        den_degree: usize,
    },
    /// A denominator whose leading (highest-power) coefficient is zero: its degree is
    /// ambiguous, so it is refused rather than silently trimmed.
    #[error(
        "the leading coefficient of the denominator is zero: write the denominator without leading zeros"
    )]
    ZeroLeadingDenominator,
    /// An empty or all-zero polynomial where a non-zero one is required.
    #[error("{what} must have at least one non-zero coefficient")]
    ZeroPolynomial {
        /// `numerator` or `denominator`.
        what: &'static str,
    },
    /// A single-input single-output model was required.
    #[error("{operation} needs a SISO model, got {inputs} inputs and {outputs} outputs")]
    NotSiso {
        /// The operation.
        operation: &'static str,
        /// Inputs of the model.
        inputs: usize,
        /// Outputs of the model.
        outputs: usize,
    },
    /// Two models of an interconnection disagree in time domain or sample time.
    #[error("{operation}: the two models are not in the same time domain (or sample time)")]
    DomainMismatch {
        /// The interconnection.
        operation: &'static str,
    },
    /// A feedback loop with an algebraic loop that has no solution: I + D₁D₂ is singular.
    #[error("feedback: I + D_forward·D_feedback is singular, the loop is ill-posed")]
    IllPosedLoop,
    /// A linear operation (discretization to an LTI model, lifting to a constant G) asked of
    /// a nonlinear plant, which is linearized along a trajectory instead.
    #[error("{operation} needs a linear model; this plant is nonlinear (it is linearized along each trajectory instead)")]
    Nonlinear {
        /// What was asked.
        operation: &'static str,
    },
}

/// A wrong vector length becomes [`ModelError::Dimension`] with `cols = 1` and the expected
/// length spelled out, so model errors keep one shape for vectors and matrices.
impl From<DimensionError> for ModelError {
    fn from(e: DimensionError) -> Self {
        ModelError::Dimension {
            what: e.what,
            rows: e.found,
            cols: 1,
            expected: format!("a vector of length {}", e.expected),
        }
    }
}

/// What to do about a [`ModelError::WrongTimeDomain`].
fn time_domain_hint(expected: &str) -> &'static str {
    if expected == "discrete" {
        ": the model is continuous; discretize it first: \
         `.discretize(dt, Discretization::ZeroOrderHold)`"
    } else {
        ": the model is already discrete; build the continuous model and discretize that"
    }
}
