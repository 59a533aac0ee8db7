//! Solver settings, Clarabel style: a flat struct with defaults and a builder.
//!
//! ```
//! use ilc_opt::QpSettings;
//! let s = QpSettings::builder().max_iter(50).tol_gap_rel(1e-10).build()?;
//! assert_eq!(s.max_iter, 50);
//! assert!(!s.verbose); // quiet by default
//! assert!(QpSettings::builder().tol_feas(-1.0).build().is_err());
//! # Ok::<(), ilc_opt::OptError>(())
//! ```
use crate::OptError;
use serde::{Deserialize, Serialize};

/// Settings of [`crate::QpSolver`], passed on to clarabel.
///
/// | Name | Default | Range | Meaning |
/// |---|---|---|---|
/// | `max_iter` | 200 | ≥ 1 | interior-point iteration limit |
/// | `time_limit` | ∞ | > 0 (s) | wall-time limit of one solve |
/// | `verbose` | `false` | | print clarabel's iteration log |
/// | `tol_gap_abs` | 1e-8 | > 0 | absolute duality-gap tolerance |
/// | `tol_gap_rel` | 1e-8 | > 0 | relative duality-gap tolerance |
/// | `tol_feas` | 1e-8 | > 0 | primal and dual feasibility tolerance |
/// | `tol_infeas_abs` | 1e-8 | > 0 | absolute infeasibility-certificate tolerance |
/// | `tol_infeas_rel` | 1e-8 | > 0 | relative infeasibility-certificate tolerance |
/// | `equilibrate_enable` | `true` | | Ruiz equilibration of the data |
/// | `static_regularization_constant` | 1e-8 | ≥ 0 | static KKT regularization ε |
/// | `iterative_refinement_enable` | `true` | | refine each KKT solve |
/// | `iterative_refinement_reltol` | 1e-13 | > 0 | relative residual that stops the refinement |
/// | `iterative_refinement_max_iter` | 10 | | refinement steps per KKT solve |
/// | `psd_check_max_block` | 1000 | ≥ 0 | largest block of P checked exactly for PSD |
///
/// Presolve and structural-zero dropping are always off, so that the data can be updated
/// ([`crate::QpSolver::update_q`] and friends).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpSettings {
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Wall-time limit of one solve, in seconds (`f64::INFINITY` for none).
    pub time_limit: f64,
    /// Print clarabel's iteration log to stdout.
    pub verbose: bool,
    /// Absolute duality-gap tolerance.
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance.
    pub tol_feas: f64,
    /// Absolute infeasibility-certificate tolerance.
    pub tol_infeas_abs: f64,
    /// Relative infeasibility-certificate tolerance.
    pub tol_infeas_rel: f64,
    /// Ruiz equilibration of the problem data.
    pub equilibrate_enable: bool,
    /// Static regularization ε added to the KKT matrix.
    pub static_regularization_constant: f64,
    /// Iterative refinement of each KKT solve.
    pub iterative_refinement_enable: bool,
    /// Relative KKT residual at which the refinement stops.
    pub iterative_refinement_reltol: f64,
    /// Maximum refinement steps per KKT solve.
    pub iterative_refinement_max_iter: u32,
    /// Connected blocks of P up to this size are checked for positive semidefiniteness by a
    /// dense eigenvalue decomposition; larger blocks only by necessary conditions (see
    /// [`crate::QpSolver::new`]).
    pub psd_check_max_block: usize,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            max_iter: 200,
            time_limit: f64::INFINITY,
            verbose: false,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            equilibrate_enable: true,
            static_regularization_constant: 1e-8,
            iterative_refinement_enable: true,
            iterative_refinement_reltol: 1e-13,
            iterative_refinement_max_iter: 10,
            psd_check_max_block: 1000,
        }
    }
}

impl QpSettings {
    /// A builder starting from the defaults.
    pub fn builder() -> QpSettingsBuilder {
        QpSettingsBuilder::default()
    }

    /// Checks every field against the range in the table above.
    ///
    /// # Errors
    /// [`OptError::InvalidParameter`] naming the first field out of range.
    pub fn validate(&self) -> Result<(), OptError> {
        if self.max_iter == 0 {
            return Err(OptError::InvalidParameter {
                what: "max_iter",
                expected: "≥ 1",
                value: 0.0,
            });
        }
        if self.time_limit.is_nan() || self.time_limit <= 0.0 {
            return Err(OptError::InvalidParameter {
                what: "time_limit",
                expected: "> 0 seconds (∞ for none)",
                value: self.time_limit,
            });
        }
        for (what, v) in [
            ("tol_gap_abs", self.tol_gap_abs),
            ("tol_gap_rel", self.tol_gap_rel),
            ("tol_feas", self.tol_feas),
            ("tol_infeas_abs", self.tol_infeas_abs),
            ("tol_infeas_rel", self.tol_infeas_rel),
            (
                "iterative_refinement_reltol",
                self.iterative_refinement_reltol,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(OptError::InvalidParameter {
                    what,
                    expected: "finite and > 0",
                    value: v,
                });
            }
        }
        let eps = self.static_regularization_constant;
        if !(eps.is_finite() && eps >= 0.0) {
            return Err(OptError::InvalidParameter {
                what: "static_regularization_constant",
                expected: "finite and ≥ 0",
                value: eps,
            });
        }
        Ok(())
    }

    pub(crate) fn to_clarabel(&self) -> Result<clarabel::solver::DefaultSettings<f64>, OptError> {
        self.validate()?;
        clarabel::solver::DefaultSettingsBuilder::default()
            .max_iter(self.max_iter)
            .time_limit(self.time_limit)
            .verbose(self.verbose)
            .tol_gap_abs(self.tol_gap_abs)
            .tol_gap_rel(self.tol_gap_rel)
            .tol_feas(self.tol_feas)
            .tol_infeas_abs(self.tol_infeas_abs)
            .tol_infeas_rel(self.tol_infeas_rel)
            .equilibrate_enable(self.equilibrate_enable)
            .static_regularization_enable(self.static_regularization_constant > 0.0)
            .static_regularization_constant(self.static_regularization_constant)
            .iterative_refinement_enable(self.iterative_refinement_enable)
            .iterative_refinement_reltol(self.iterative_refinement_reltol)
            .iterative_refinement_max_iter(self.iterative_refinement_max_iter)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .build()
            .map_err(|e| OptError::Backend(e.to_string()))
    }
}

/// Builder of [`QpSettings`]: every setter takes the value of the field of the same name.
#[derive(Debug, Clone, Default)]
pub struct QpSettingsBuilder {
    settings: QpSettings,
}

macro_rules! setters {
    ($($field:ident: $ty:ty),* $(,)?) => {
        $(
            #[doc = concat!("Sets `", stringify!($field), "` (see [`QpSettings`]).")]
            pub fn $field(mut self, value: $ty) -> Self {
                self.settings.$field = value;
                self
            }
        )*
    };
}

impl QpSettingsBuilder {
    setters!(
        max_iter: u32,
        time_limit: f64,
        verbose: bool,
        tol_gap_abs: f64,
        tol_gap_rel: f64,
        tol_feas: f64,
        tol_infeas_abs: f64,
        tol_infeas_rel: f64,
        equilibrate_enable: bool,
        static_regularization_constant: f64,
        iterative_refinement_enable: bool,
        iterative_refinement_reltol: f64,
        iterative_refinement_max_iter: u32,
        psd_check_max_block: usize,
    );

    /// The validated settings.
    ///
    /// # Errors
    /// [`OptError::InvalidParameter`] for a field out of range (see [`QpSettings::validate`]).
    pub fn build(self) -> Result<QpSettings, OptError> {
        self.settings.validate()?;
        Ok(self.settings)
    }
}
