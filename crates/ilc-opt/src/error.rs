//! The error type of the crate.
//!
//! An [`OptError`] means the problem as posed cannot mean anything (bad dimensions, non-finite
//! data, an indefinite P, an invalid parameter), or — for the direct collocation only — that it
//! has no solution, with the culprit named. A QP that the solver fails on is *not* an error:
//! [`crate::QpSolver::solve`] reports it as a [`crate::QpStatus`].
//!
//! ```
//! use ilc_opt::{OptError, QpMatrix, QpProblem, QpSettings, QpSolver};
//! // P = diag(1, −1) is indefinite: rejected before clarabel (which would accept it) sees it.
//! let p = QpMatrix::from_triplets(2, 2, &[(0, 0, 1.0), (1, 1, -1.0)])?;
//! let err = QpSolver::new(&QpProblem::new(p, vec![0.0; 2]), &QpSettings::default()).unwrap_err();
//! assert!(matches!(err, OptError::NotPositiveSemidefinite { .. }));
//! # Ok::<(), OptError>(())
//! ```
use crate::QpStatus;
use ilc_model::{DimensionError, ModelError};
use thiserror::Error;

/// Everything that makes a QP or a collocation problem meaningless, or (collocation only)
/// unsolvable.
///
/// Each variant says what was expected, so the message can be shown to a user as is.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum OptError {
    /// An error of the underlying model (wrong time domain, bad dimensions of x_0, …).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A vector, or one dimension of a matrix, has the wrong length for its role (the
    /// workspace's one dimension-error shape; `what` names e.g. `"q"` or `"rows of P"`).
    #[error(transparent)]
    Dimension(#[from] DimensionError),
    /// [`crate::QpSolver::update_bounds`] was given a bound that is infinite where the
    /// solver's bound was finite (or the reverse): an infinite bound has no constraint row.
    #[error(
        "the bound on variable {variable} changed between finite and infinite; the pattern of infinite bounds must stay as when the solver was built"
    )]
    BoundPattern {
        /// The first variable whose bound changed pattern.
        variable: usize,
    },
    /// A NaN (or an infinity where only finite numbers make sense).
    #[error("{what} has a non-finite entry at ({row}, {col}): {value}")]
    NonFinite {
        /// Which matrix or vector.
        what: &'static str,
        /// Row (or index) of the offending entry.
        row: usize,
        /// Column of the offending entry (0 for a vector).
        col: usize,
        /// The value found.
        value: f64,
    },
    /// A matrix that must be symmetric is not.
    #[error(
        "{what} is not symmetric: entry ({row}, {col}) differs from ({col}, {row}) by {difference:e}"
    )]
    NotSymmetric {
        /// Which matrix.
        what: &'static str,
        /// Row of the worst pair.
        row: usize,
        /// Column of the worst pair.
        col: usize,
        /// |M_ij − M_ji|.
        difference: f64,
    },
    /// The Hessian P has a negative eigenvalue (clarabel itself does not check this).
    #[error(
        "P is not positive semidefinite: eigenvalue {min_eigenvalue:e} < −{tolerance:e} (in a connected block of {block_size} variables)"
    )]
    NotPositiveSemidefinite {
        /// The most negative eigenvalue found (or a certificate value, see [`crate::QpSolver`]).
        min_eigenvalue: f64,
        /// The tolerance it was compared with (relative to the block's largest |eigenvalue|).
        tolerance: f64,
        /// Size of the block of P (connected component of its sparsity graph) it belongs to.
        block_size: usize,
    },
    /// A matrix that must be positive definite is not (its Cholesky factorization failed).
    #[error("{what} must be positive definite: its Cholesky factorization failed")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// The input weight W of the collocation is not symmetric positive definite.
    #[error("the input weight W must be symmetric positive definite: {reason}")]
    WeightNotPositiveDefinite {
        /// What failed.
        reason: String,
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
    /// A waypoint of the collocation is malformed.
    #[error("waypoint at step {step}: {reason}")]
    InvalidWaypoint {
        /// The waypoint's step.
        step: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The collocation problem has no solution; `culprit` names the constraint set.
    #[error("the collocation problem is infeasible: {culprit}")]
    Infeasible {
        /// Which constraint set makes it infeasible.
        culprit: Infeasibility,
    },
    /// The collocation QP ended without a solution for a reason other than infeasibility.
    #[error("the collocation QP ended with status {status:?} after {iterations} iterations")]
    SolveFailed {
        /// The solver's final status.
        status: QpStatus,
        /// Interior-point iterations taken.
        iterations: u32,
    },
    /// clarabel refused the data or the settings (should not happen after our checks).
    #[error("clarabel: {0}")]
    Backend(String),
}

/// Which constraint set makes a collocation problem infeasible, found by re-solving without it.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Infeasibility {
    /// The input bound is the culprit: without it the problem is feasible.
    InputBound {
        /// The bound u_max of |u_k|∞ ≤ u_max.
        u_max: f64,
        /// max |u| of the minimum-cost solution without the bound.
        max_abs_input_without_bound: f64,
    },
    /// The waypoints can be met, but not together with the terminal state.
    TerminalState,
    /// The waypoints cannot be met by any input sequence (the initial state and the dynamics
    /// do not reach them).
    Waypoints,
}

impl std::fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::InputBound {
                u_max,
                max_abs_input_without_bound,
            } => write!(
                f,
                "the input bound |u| ≤ {u_max} together with the waypoints/terminal state is \
                 infeasible; without the bound the problem is feasible with max |u| = \
                 {max_abs_input_without_bound:.4}"
            ),
            Self::TerminalState => write!(
                f,
                "the terminal state cannot be reached together with the waypoints (even \
                 without an input bound); without the terminal state the problem is feasible"
            ),
            Self::Waypoints => write!(
                f,
                "the waypoints cannot be reached from the initial state by any input \
                 sequence, even without the input bound and the terminal state"
            ),
        }
    }
}

/// The first entry of `v` that fails `ok`, as [`OptError::NonFinite`] (row = index, col = 0).
pub(crate) fn check_entries(
    what: &'static str,
    v: &[f64],
    ok: impl Fn(f64) -> bool,
) -> Result<(), OptError> {
    match v.iter().position(|&x| !ok(x)) {
        Some(row) => Err(OptError::NonFinite {
            what,
            row,
            col: 0,
            value: v[row],
        }),
        None => Ok(()),
    }
}

/// Every entry of `v` finite.
pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), OptError> {
    check_entries(what, v, f64::is_finite)
}

/// No entry of `v` NaN (±∞ allowed, as for bounds).
pub(crate) fn check_no_nan(what: &'static str, v: &[f64]) -> Result<(), OptError> {
    check_entries(what, v, |x| !x.is_nan())
}
