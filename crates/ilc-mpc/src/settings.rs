//! MPC settings: horizon, weights, input bound and solver options.
//!
//! ```
//! use ilc_mpc::{MpcSettings, Weight};
//! // The seed's MPC: N_p = 20, Q = 10·I, R = 0.1·I, |u|∞ ≤ 2 (the defaults).
//! let seed = MpcSettings::default();
//! assert_eq!(seed.horizon, 20);
//! // A longer horizon with per-output weights.
//! let custom = MpcSettings::default()
//!     .with_horizon(50)
//!     .with_q(Weight::Diagonal(vec![10.0, 20.0]))
//!     .with_u_max(None);
//! assert!(custom.validate().is_ok());
//! assert!(MpcSettings::default().with_horizon(0).validate().is_err());
//! ```
use crate::MpcError;
use ilc_model::check_len;
use serde::{Deserialize, Serialize};

/// A diagonal weight matrix: a scalar times the identity, or one entry per channel.
///
/// In TOML, `q = 10.0` is a scalar and `q = [10.0, 20.0]` a diagonal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Weight {
    /// w·I.
    Scalar(f64),
    /// diag(w_1, …, w_k), one entry per output (for Q) or per input (for R).
    Diagonal(Vec<f64>),
}

impl From<f64> for Weight {
    fn from(w: f64) -> Self {
        Weight::Scalar(w)
    }
}

impl From<Vec<f64>> for Weight {
    fn from(w: Vec<f64>) -> Self {
        Weight::Diagonal(w)
    }
}

impl Weight {
    /// The diagonal for `dim` channels, checked to be finite and > 0.
    ///
    /// # Errors
    /// [`MpcError::Dimension`] for a diagonal of the wrong length and
    /// [`MpcError::InvalidSetting`] for an entry that is not finite and positive.
    pub fn diagonal(&self, what: &'static str, dim: usize) -> Result<Vec<f64>, MpcError> {
        let diag = match self {
            Weight::Scalar(w) => vec![*w; dim],
            Weight::Diagonal(d) => {
                check_len(what, d, dim)?;
                d.clone()
            }
        };
        if let Some(&bad) = diag.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            return Err(MpcError::InvalidSetting {
                what,
                expected: "finite and > 0",
                value: bad,
            });
        }
        Ok(diag)
    }

    fn check_values(&self, what: &'static str) -> Result<(), MpcError> {
        match self {
            Weight::Scalar(_) => self.diagonal(what, 1).map(|_| ()),
            Weight::Diagonal(d) => self.diagonal(what, d.len()).map(|_| ()),
        }
    }
}

/// The method for the QP of a step with an active bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpSolverChoice {
    /// The primal–dual active-set method on the condensed Hessian ([`ilc_opt::BoxQp`]),
    /// warm-started from the previous step's active set shifted by one input; when it cannot
    /// vouch for its answer (KKT check, iteration limit) the step falls back to clarabel and
    /// says so ([`crate::StepPath::Qp`]'s `fallback`).
    ActiveSet,
    /// clarabel's interior-point method on every such step.
    Clarabel,
}

/// Settings of the linear MPC baseline.
///
/// | Name | Default | Range | Meaning |
/// |---|---|---|---|
/// | `horizon` | 20 | ≥ 1 | prediction horizon N_p (steps) |
/// | `q` | 10 | > 0 (scalar or one per output) | output-error weight Q |
/// | `r` | 0.1 | > 0 (scalar or one per input) | input weight R |
/// | `u_max` | `Some(2.0)` | > 0, or `None` | box bound \|u\|∞ ≤ u_max on every predicted input |
/// | `fast_path` | `true` | | take the unconstrained solution when it satisfies the bound |
/// | `qp_solver` | `ActiveSet` | | the QP of a step with an active bound: [`QpSolverChoice`] |
/// | `qp_max_iter` | 200 | ≥ 1 | clarabel's interior-point iteration limit |
/// | `polish` | `true` | | re-solve clarabel's answer exactly on its active set (KKT-checked) |
///
/// With `fast_path = false` every step is solved as a QP (the forced-QP path); the result
/// is the same to solver tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSettings {
    /// Prediction horizon N_p in steps.
    pub horizon: usize,
    /// Output-error weight Q.
    pub q: Weight,
    /// Input weight R.
    pub r: Weight,
    /// Bound on every input channel, |u|∞ ≤ u_max; `None` for an unbounded input.
    pub u_max: Option<f64>,
    /// Use the precomputed unconstrained solution on steps where it respects the bound.
    pub fast_path: bool,
    /// Which method solves the QP of a step whose unconstrained minimiser breaks the bound.
    pub qp_solver: QpSolverChoice,
    /// Iteration limit of clarabel's interior-point method.
    pub qp_max_iter: u32,
    /// Polish clarabel's interior-point solution: re-solve the free inputs exactly on its
    /// active set and keep the result if it passes the KKT checks (else clarabel's answer).
    pub polish: bool,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon: 20,
            q: Weight::Scalar(10.0),
            r: Weight::Scalar(0.1),
            u_max: Some(2.0),
            fast_path: true,
            qp_solver: QpSolverChoice::ActiveSet,
            qp_max_iter: 200,
            polish: true,
        }
    }
}

impl MpcSettings {
    /// Sets the prediction horizon N_p.
    #[must_use]
    pub fn with_horizon(mut self, horizon: usize) -> Self {
        self.horizon = horizon;
        self
    }
    /// Sets the output-error weight Q (a scalar, or a `Vec` with one entry per output).
    #[must_use]
    pub fn with_q(mut self, q: impl Into<Weight>) -> Self {
        self.q = q.into();
        self
    }
    /// Sets the input weight R (a scalar, or a `Vec` with one entry per input).
    #[must_use]
    pub fn with_r(mut self, r: impl Into<Weight>) -> Self {
        self.r = r.into();
        self
    }
    /// Sets the input bound (`None` for no bound).
    #[must_use]
    pub fn with_u_max(mut self, u_max: Option<f64>) -> Self {
        self.u_max = u_max;
        self
    }
    /// Enables or disables the unconstrained fast path.
    #[must_use]
    pub fn with_fast_path(mut self, fast_path: bool) -> Self {
        self.fast_path = fast_path;
        self
    }
    /// Chooses the method for the QP of a step with an active bound.
    #[must_use]
    pub fn with_qp_solver(mut self, qp_solver: QpSolverChoice) -> Self {
        self.qp_solver = qp_solver;
        self
    }
    /// Sets clarabel's iteration limit.
    #[must_use]
    pub fn with_qp_max_iter(mut self, qp_max_iter: u32) -> Self {
        self.qp_max_iter = qp_max_iter;
        self
    }

    /// Enables or disables the active-set polish of clarabel's solution.
    #[must_use]
    pub fn with_polish(mut self, polish: bool) -> Self {
        self.polish = polish;
        self
    }

    /// Checks every setting that does not depend on the model's dimensions (the lengths of
    /// diagonal weights are checked by [`Mpc::new`](crate::Mpc::new)).
    ///
    /// # Errors
    /// [`MpcError::InvalidSetting`] for a zero horizon, a weight that is not finite and
    /// positive, a bound that is not finite and positive, or a zero iteration limit.
    pub fn validate(&self) -> Result<(), MpcError> {
        if self.horizon == 0 {
            return Err(MpcError::InvalidSetting {
                what: "horizon",
                expected: "at least 1",
                value: 0.0,
            });
        }
        self.q.check_values("q")?;
        self.r.check_values("r")?;
        if let Some(u_max) = self.u_max {
            if !(u_max.is_finite() && u_max > 0.0) {
                return Err(MpcError::InvalidSetting {
                    what: "u_max",
                    expected: "finite and > 0",
                    value: u_max,
                });
            }
        }
        if self.qp_max_iter == 0 {
            return Err(MpcError::InvalidSetting {
                what: "qp_max_iter",
                expected: "at least 1",
                value: 0.0,
            });
        }
        Ok(())
    }
}
