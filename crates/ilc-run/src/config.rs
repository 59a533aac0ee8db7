//! The TOML schema: strict raw structs (every one `deny_unknown_fields`), then validation into
//! the typed [`Config`], with every error located as `file:line:col: key: message`.
//!
//! Every table is a *flat* struct with a `kind` string and optional keys, instead of an
//! internally tagged enum: serde buffers an internally tagged enum's content, which loses the
//! line and column of type errors inside it. Keys that belong to another kind are rejected by
//! validation ("`horizon` is not a key of kind `qp`").
use crate::source::{KeyPath, Source};
use ilc_laws::{
    FilterParams, GradientParams, InverseParams, InverseSolver, LearningFunction,
    NormOptimalParams, QFilter, StepRule, StopRules,
};
use ilc_model::{AngleProfile, Circle, Discretization, Waypoint};
use ilc_mpc::{MpcSettings, Weight};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The largest `time.steps`. The laws that need the dense lifted G (qp with `lu`/`qp`,
/// norm_optimal, lqr) and the contraction certificate are limited further, to N·p and N·m
/// ≤ [`crate::scenario::DENSE_MAX`]; the matrix-free ones (gradient, pd, qp `recursion`,
/// mpc) run up to this.
pub const MAX_STEPS: usize = 1_000_000;

/// An invalid config: where, which key, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// `file:line:col` (or `file` when the key has no place in the file).
    pub location: String,
    /// The key path, e.g. `run[1].q`.
    pub key: String,
    /// What is wrong, e.g. `must be > 0, got -1`.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}: {}", self.location, self.key, self.message)
    }
}

impl std::error::Error for ConfigError {}

// ---------------------------------------------------------------------------------------------
// Raw schema

/// The whole file, as deserialized.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// Experiment name; the default output folder is `results/<name>/`.
    pub name: String,
    /// Sampling.
    pub time: RawTime,
    /// Nominal model and actual plant.
    pub plant: RawPlants,
    /// The reference trajectory.
    pub reference: RawReference,
    /// The initial input u_0 of every learning law.
    #[serde(default)]
    pub initial_input: RawInitialInput,
    /// Default stopping rules.
    #[serde(default)]
    pub stop: RawStop,
    /// The methods to run.
    #[serde(default, rename = "run")]
    pub runs: Vec<RawRun>,
    /// A parameter sweep (used by `ilc sweep`).
    #[serde(default)]
    pub sweep: Option<RawSweep>,
}

/// `[time]`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawTime {
    /// Sample time in seconds, > 0.
    pub dt: f64,
    /// Trial length N in samples, ≥ 1.
    pub steps: usize,
}

/// `[plant]`: `[plant.nominal]`, `[plant.actual]` and the initial state.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlants {
    /// The design model.
    pub nominal: RawPlant,
    /// The simulated "real" plant.
    pub actual: RawPlant,
    /// x_0 (default 0).
    #[serde(default)]
    pub initial_state: Option<Vec<f64>>,
}

/// Plant kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The seed's planar double integrator with a velocity gain.
    DoubleIntegrator,
    /// General (A, B, C, D).
    StateSpace,
}

/// Continuous or discrete matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeKind {
    /// ẋ = Ax + Bu, discretized with `discretization`.
    Continuous,
    /// x⁺ = Ax + Bu with sample time `time.dt`.
    Discrete,
}

/// Discretization choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscretizationKind {
    /// Zero-order hold (exact for piecewise-constant inputs).
    Zoh,
    /// x⁺ = (I + A dt) x + B dt u.
    ForwardEuler,
}

impl From<DiscretizationKind> for Discretization {
    fn from(d: DiscretizationKind) -> Self {
        match d {
            DiscretizationKind::Zoh => Discretization::ZeroOrderHold,
            DiscretizationKind::ForwardEuler => Discretization::ForwardEuler,
        }
    }
}

/// `[plant.nominal]` / `[plant.actual]`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// `double_integrator` or `state_space`.
    pub kind: PlantKind,
    /// double_integrator: A[0,1] = A[2,3] = velocity_gain (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_gain: Option<f64>,
    /// state_space: A (rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec<Vec<f64>>>,
    /// state_space: B (rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Vec<Vec<f64>>>,
    /// state_space: C (rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<Vec<Vec<f64>>>,
    /// state_space: D (rows, default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<Vec<Vec<f64>>>,
    /// state_space: `continuous` (default) or `discrete`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<TimeKind>,
    /// Continuous models: `zoh` (default) or `forward_euler`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discretization: Option<DiscretizationKind>,
}

/// Reference kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    /// A circle traversed once in N·dt.
    Circle,
    /// Samples from a CSV file.
    Csv,
}

/// `[reference]`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawReference {
    /// `circle` or `csv`.
    pub kind: ReferenceKind,
    /// circle: centre (default (−1, 0)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<Vec<f64>>,
    /// circle: radius (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// circle: `uniform` (default) or `smooth`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<AngleProfile>,
    /// csv: file path, relative to the config file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    /// csv: the columns to use, by header name (default: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub columns: Option<Vec<String>>,
}

/// Initial-input kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InitialInputKind {
    /// u_0 = 0.
    #[default]
    Zero,
    /// Direct collocation on the nominal model.
    Collocation,
}

/// A waypoint as written in the file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawWaypoint {
    /// Output step (1..=N).
    pub step: usize,
    /// Required output there.
    pub position: Vec<f64>,
}

/// `[initial_input]`.
#[derive(Debug, Clone, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawInitialInput {
    /// `zero` (default) or `collocation`.
    pub kind: InitialInputKind,
    /// collocation: |u|∞ ≤ u_max (default unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_max: Option<f64>,
    /// collocation: required x_N (default free).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_state: Option<Vec<f64>>,
    /// collocation: output waypoints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<Vec<RawWaypoint>>,
}

/// `[stop]`; each key may be overridden per run.
#[derive(Debug, Clone, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawStop {
    /// Stop when ‖e‖₂ ≤ tolerance (default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Input updates allowed (default 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    /// Diverged when ‖e‖₂ > factor · max(‖e₀‖₂, 1) (default 1e8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub divergence_factor: Option<f64>,
    /// Stalled after this many iterations without progress (default 0 = never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_window: Option<usize>,
    /// Relative progress that counts (default 1e-6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_tolerance: Option<f64>,
}

/// Run kinds: the laws' `name()`s, plus `mpc`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    /// ILC-QP: Δu = G_nominal⁻¹ e.
    Qp,
    /// Norm-optimal ILC.
    NormOptimal,
    /// ILC-LQR.
    Lqr,
    /// Model-free gradient (ILC-MF).
    Gradient,
    /// Learning function L(q) and Q-filter.
    Pd,
    /// MPC, no learning.
    Mpc,
}

impl RunKind {
    /// The `kind` string.
    pub fn as_str(self) -> &'static str {
        match self {
            RunKind::Qp => "qp",
            RunKind::NormOptimal => "norm_optimal",
            RunKind::Lqr => "lqr",
            RunKind::Gradient => "gradient",
            RunKind::Pd => "pd",
            RunKind::Mpc => "mpc",
        }
    }
    /// "Model required", in the words of the presentation's Table 1.
    pub fn model_required(self) -> &'static str {
        match self {
            RunKind::Mpc => "most accurate (nominal, every step)",
            RunKind::Qp | RunKind::NormOptimal | RunKind::Lqr => "less accurate (nominal G)",
            RunKind::Gradient => "× (plant trials only)",
            RunKind::Pd => "× (double-integrator structure)",
        }
    }
    fn keys(self) -> &'static [&'static str] {
        match self {
            RunKind::Qp => &["solver"],
            RunKind::NormOptimal => &["q", "r"],
            RunKind::Lqr => &["q", "r", "method"],
            RunKind::Gradient => &["step", "fallback_step", "alpha"],
            RunKind::Pd => &[
                "learning",
                "gamma",
                "kp",
                "kd",
                "taps",
                "start",
                "q_filter",
                "order",
                "cutoff_hz",
            ],
            RunKind::Mpc => &["horizon", "q", "r", "u_max", "trials", "fast_path"],
        }
    }
}

/// Gradient step rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// The seed's Barzilai–Borwein rule.
    BarzilaiBorwein,
    /// Fixed α.
    Fixed,
    /// Safeguarded BB (monotone).
    Safeguarded,
}

/// LQR gain computations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LqrMethodKind {
    /// Closed form from the SVD of G.
    Structured,
    /// General DARE solver.
    Dare,
}

/// Learning functions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LearningKind {
    /// k_p.
    P,
    /// k_p + k_d(q − 1).
    Pd,
    /// γ(q − 2 + q⁻¹)/dt².
    D2,
    /// Arbitrary taps.
    Taps,
}

/// Q-filters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QFilterKind {
    /// No filter.
    None,
    /// Zero-phase Butterworth.
    Butterworth,
}

/// One `[[run]]`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawRun {
    /// Unique name (folder and legend).
    pub name: String,
    /// The method.
    pub kind: RunKind,
    /// Per-run override of `stop.max_iterations`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    /// Per-run override of `stop.tolerance`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Per-run override of `stop.divergence_factor`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub divergence_factor: Option<f64>,
    /// Per-run override of `stop.stall_window`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_window: Option<usize>,
    /// qp: `lu` (default), `recursion` or `qp`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<InverseSolver>,
    /// Error weight (norm_optimal, lqr, mpc).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Weight>,
    /// Input weight (norm_optimal, lqr, mpc).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<Weight>,
    /// lqr: `structured` (default) or `dare`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<LqrMethodKind>,
    /// gradient: `barzilai_borwein` (default), `fixed`, `safeguarded`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<StepKind>,
    /// gradient: BB fallback step (default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback_step: Option<f64>,
    /// gradient, fixed: the step α.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// pd: `d2` (default), `p`, `pd`, `taps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning: Option<LearningKind>,
    /// pd, d2: γ (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// pd, p/pd: k_p.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<f64>,
    /// pd, pd: k_d.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f64>,
    /// pd, taps: coefficients.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub taps: Option<Vec<f64>>,
    /// pd, taps: offset of the first tap.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<i64>,
    /// pd: `none` (default) or `butterworth`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_filter: Option<QFilterKind>,
    /// pd, butterworth: order 1..=8.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub order: Option<usize>,
    /// pd, butterworth: cutoff in Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cutoff_hz: Option<f64>,
    /// mpc: prediction horizon (default 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
    /// mpc: input bound (default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_max: Option<f64>,
    /// mpc: trials to run (default 2; they are all the same).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trials: Option<usize>,
    /// mpc: unconstrained fast path (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast_path: Option<bool>,
}

impl RawRun {
    fn present(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut add = |name: &'static str, on: bool| {
            if on {
                v.push(name);
            }
        };
        add("solver", self.solver.is_some());
        add("q", self.q.is_some());
        add("r", self.r.is_some());
        add("method", self.method.is_some());
        add("step", self.step.is_some());
        add("fallback_step", self.fallback_step.is_some());
        add("alpha", self.alpha.is_some());
        add("learning", self.learning.is_some());
        add("gamma", self.gamma.is_some());
        add("kp", self.kp.is_some());
        add("kd", self.kd.is_some());
        add("taps", self.taps.is_some());
        add("start", self.start.is_some());
        add("q_filter", self.q_filter.is_some());
        add("order", self.order.is_some());
        add("cutoff_hz", self.cutoff_hz.is_some());
        add("horizon", self.horizon.is_some());
        add("u_max", self.u_max.is_some());
        add("trials", self.trials.is_some());
        add("fast_path", self.fast_path.is_some());
        v
    }
}

/// `[sweep]`: axes of a grid.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawSweep {
    /// One entry per swept key; several form a grid.
    pub axis: Vec<RawAxis>,
}

/// `[[sweep.axis]]`: a key path and its values (a list, or from/to/step).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawAxis {
    /// Key path, e.g. `plant.actual.velocity_gain` or `run[2].q`.
    pub key: String,
    /// Explicit values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<f64>>,
    /// Range start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<f64>,
    /// Range end (inclusive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<f64>,
    /// Range step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
}

// ---------------------------------------------------------------------------------------------
// Typed config

/// A validated plant description.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSpec {
    /// The planar double integrator (continuous, discretized with `discretization`).
    DoubleIntegrator {
        /// A[0,1] = A[2,3].
        velocity_gain: f64,
        /// How to discretize.
        discretization: Discretization,
    },
    /// General matrices.
    StateSpace {
        /// A.
        a: Vec<Vec<f64>>,
        /// B.
        b: Vec<Vec<f64>>,
        /// C.
        c: Vec<Vec<f64>>,
        /// D (None = 0).
        d: Option<Vec<Vec<f64>>>,
        /// None for discrete matrices, else the discretization of continuous ones.
        discretization: Option<Discretization>,
    },
}

/// A validated reference.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceSpec {
    /// The circle.
    Circle(Circle),
    /// Samples read from a CSV file: `steps` rows of p values.
    Samples {
        /// The file read.
        path: PathBuf,
        /// Column names used.
        columns: Vec<String>,
        /// Row-major values (steps × p).
        rows: Vec<Vec<f64>>,
    },
}

/// A validated initial input.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialInputSpec {
    /// u_0 = 0.
    Zero,
    /// Direct collocation on the nominal model.
    Collocation {
        /// Input bound.
        u_max: Option<f64>,
        /// Terminal state.
        final_state: Option<Vec<f64>>,
        /// Waypoints.
        waypoints: Vec<Waypoint>,
    },
}

/// A validated method with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// ILC-QP.
    Qp(InverseParams),
    /// Norm-optimal ILC.
    NormOptimal(NormOptimalParams),
    /// ILC-LQR with Q = q·I, R = r·I.
    Lqr {
        /// q.
        q: f64,
        /// r.
        r: f64,
        /// Gain computation.
        method: LqrMethodKind,
    },
    /// ILC-MF.
    Gradient(GradientParams),
    /// L(q)/Q(q).
    Pd(FilterParams),
    /// MPC.
    Mpc {
        /// Controller settings.
        settings: MpcSettings,
        /// Trials to run.
        trials: usize,
    },
}

/// One validated run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: RunKind,
    /// Stopping rules (after per-run overrides).
    pub stop: StopRules,
    /// Method and parameters.
    pub method: Method,
}

/// One sweep axis.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepAxis {
    /// Key path text.
    pub key: String,
    /// Values.
    pub values: Vec<f64>,
}

/// A validated config.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Experiment name.
    pub name: String,
    /// Sample time.
    pub dt: f64,
    /// Trial length N.
    pub steps: usize,
    /// Nominal model.
    pub nominal: PlantSpec,
    /// Actual plant.
    pub actual: PlantSpec,
    /// x_0 (None = 0).
    pub initial_state: Option<Vec<f64>>,
    /// Reference.
    pub reference: ReferenceSpec,
    /// Initial input.
    pub initial_input: InitialInputSpec,
    /// Default stopping rules.
    pub stop: StopRules,
    /// Runs.
    pub runs: Vec<RunSpec>,
    /// Sweep axes from `[sweep]`.
    pub sweep: Vec<SweepAxis>,
}

// ---------------------------------------------------------------------------------------------
// Loading

/// A loaded config with its source (for locating errors found later).
#[derive(Debug)]
pub struct Loaded {
    /// The validated config.
    pub config: Config,
    /// The raw tree (for sweeps).
    pub tree: toml::Table,
    /// The file.
    pub source: Source,
}

/// Reads, parses and validates a config file.
///
/// # Errors
/// [`ConfigError`] for an unreadable file, a syntax error, a schema error or an invalid value.
pub fn load(path: &Path) -> Result<Loaded, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        location: path.display().to_string(),
        key: "(file)".into(),
        message: format!("cannot read: {e}"),
    })?;
    load_str(path, text)
}

/// As [`load`], from text already read (`path` names it in messages and anchors relative
/// paths).
///
/// # Errors
/// As [`load`].
pub fn load_str(path: &Path, text: String) -> Result<Loaded, ConfigError> {
    let source = Source::new(path, text);
    let tree: toml::Table =
        toml::from_str(source.text()).map_err(|e| toml_error(&source, &e, "syntax error"))?;
    let raw: RawConfig =
        toml::from_str(source.text()).map_err(|e| toml_error(&source, &e, "schema"))?;
    let config = validate(&raw, &source)?;
    Ok(Loaded {
        config,
        tree,
        source,
    })
}

/// Re-validates a config tree edited by overrides (`--set`, sweep points). Errors name the
/// key; a key that exists in the file is located there.
///
/// # Errors
/// [`ConfigError`] for a schema error or an invalid value.
pub fn from_tree(tree: &toml::Table, source: &Source) -> Result<Config, ConfigError> {
    let raw =
        RawConfig::deserialize(toml::Value::Table(tree.clone())).map_err(|e| ConfigError {
            location: source.path().display().to_string(),
            key: "(override)".into(),
            message: e.message().to_string(),
        })?;
    validate(&raw, source)
}

fn toml_error(source: &Source, e: &toml::de::Error, what: &str) -> ConfigError {
    // One line: toml's syntax messages put "expected ..." on a second line.
    let message = e
        .message()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ");
    let Some(span) = e.span() else {
        return ConfigError {
            location: source.path().display().to_string(),
            key: "(file)".into(),
            message: format!("{what}: {message}"),
        };
    };
    let mut path = source.path_at(span.start);
    let mut offset = span.start;
    // "missing field `x`": the span is the table's, which may start where its first key
    // does; the table is the deepest enclosing one that lacks `x` and requires it.
    if let Some(field) = backticked(&message, "missing field `") {
        let mut p = path.clone();
        loop {
            if source.table_has(&p, &field) == Some(false) && requires(&p, &field) {
                let candidate = p.key(&field);
                let location = if p.0.is_empty() {
                    source.location(0)
                } else {
                    source.locate(&p)
                };
                return ConfigError {
                    location,
                    key: candidate.to_string(),
                    message,
                };
            }
            if p.0.pop().is_none() {
                break;
            }
        }
    }
    // "unknown field `x`" / "missing field `x`": name the field itself.
    if let Some(field) =
        backticked(&message, "unknown field `").or_else(|| backticked(&message, "missing field `"))
    {
        if path
            .0
            .last()
            .map(|s| s != &crate::source::Segment::Key(field.clone()))
            != Some(false)
        {
            let candidate = path.key(&field);
            if let Some(s) = source.span_of(&candidate) {
                if source.path_at(s.start) == candidate {
                    offset = s.start;
                }
            }
            if message.starts_with("missing") {
                path = candidate;
            }
        }
    }
    ConfigError {
        location: source.location(offset),
        key: path.to_string(),
        message,
    }
}

/// Whether the table at `path` (indices ignored) has `field` as a required key.
fn requires(path: &KeyPath, field: &str) -> bool {
    use crate::source::Segment;
    let keys: Vec<&str> = path
        .0
        .iter()
        .filter_map(|s| match s {
            Segment::Key(k) => Some(k.as_str()),
            Segment::Index(_) => None,
        })
        .collect();
    let required: &[&str] = match keys.as_slice() {
        [] => &["name", "time", "plant", "reference"],
        ["time"] => &["dt", "steps"],
        ["plant"] => &["nominal", "actual"],
        ["plant", "nominal" | "actual"] | ["reference"] | ["initial_input"] => &["kind"],
        ["initial_input", "waypoints"] => &["step", "position"],
        ["run"] => &["name", "kind"],
        ["sweep"] => &["axis"],
        ["sweep", "axis"] => &["key"],
        _ => &[],
    };
    required.contains(&field)
}

fn backticked(message: &str, prefix: &str) -> Option<String> {
    let rest = message.strip_prefix(prefix)?;
    rest.find('`').map(|i| rest[..i].to_string())
}

struct Ctx<'a> {
    source: &'a Source,
}

impl Ctx<'_> {
    fn err(&self, path: &KeyPath, message: impl Into<String>) -> ConfigError {
        ConfigError {
            location: self.source.locate(path),
            key: path.to_string(),
            message: message.into(),
        }
    }
    fn positive(&self, path: &KeyPath, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else if v.is_finite() {
            Err(self.err(path, format!("must be > 0, got {v}")))
        } else {
            Err(self.err(path, format!("must be a finite number > 0, got {v}")))
        }
    }
    fn finite(&self, path: &KeyPath, v: &[f64]) -> Result<(), ConfigError> {
        match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(self.err(&path.index(i), format!("must be finite, got {}", v[i]))),
            None => Ok(()),
        }
    }
    fn len(&self, path: &KeyPath, v: &[f64], n: usize, what: &str) -> Result<(), ConfigError> {
        if v.len() == n {
            Ok(())
        } else {
            Err(self.err(
                path,
                format!("must have {n} entries ({what}), got {}", v.len()),
            ))
        }
    }
    fn weight(&self, path: &KeyPath, w: &Weight) -> Result<(), ConfigError> {
        match w {
            Weight::Scalar(v) => self.positive(path, *v).map(|_| ()),
            Weight::Diagonal(d) => {
                if d.is_empty() {
                    return Err(self.err(path, "must not be an empty list"));
                }
                for (i, v) in d.iter().enumerate() {
                    self.positive(&path.index(i), *v)?;
                }
                Ok(())
            }
        }
    }
    fn scalar_weight(
        &self,
        path: &KeyPath,
        w: Option<&Weight>,
        default: f64,
    ) -> Result<f64, ConfigError> {
        match w {
            None => Ok(default),
            Some(Weight::Scalar(v)) => self.positive(path, *v),
            Some(Weight::Diagonal(_)) => Err(self.err(path, "must be a number (a multiple of I)")),
        }
    }
}

/// Dimensions (n, m, p) of a plant spec, for consistency checks.
fn plant_dims(spec: &PlantSpec) -> (usize, usize, usize) {
    match spec {
        PlantSpec::DoubleIntegrator { .. } => (4, 2, 2),
        PlantSpec::StateSpace { a, b, c, .. } => (a.len(), b.first().map_or(0, Vec::len), c.len()),
    }
}

fn plant(ctx: &Ctx<'_>, path: &KeyPath, raw: &RawPlant) -> Result<PlantSpec, ConfigError> {
    let reject = |keys: &[(&str, bool)], kind: &str| -> Result<(), ConfigError> {
        for (k, present) in keys {
            if *present {
                return Err(ctx.err(&path.key(k), format!("not a key of kind `{kind}`")));
            }
        }
        Ok(())
    };
    match raw.kind {
        PlantKind::DoubleIntegrator => {
            reject(
                &[
                    ("a", raw.a.is_some()),
                    ("b", raw.b.is_some()),
                    ("c", raw.c.is_some()),
                    ("d", raw.d.is_some()),
                    ("time", raw.time.is_some()),
                ],
                "double_integrator",
            )?;
            let velocity_gain = raw.velocity_gain.unwrap_or(1.0);
            if !velocity_gain.is_finite() {
                return Err(ctx.err(
                    &path.key("velocity_gain"),
                    format!("must be finite, got {velocity_gain}"),
                ));
            }
            Ok(PlantSpec::DoubleIntegrator {
                velocity_gain,
                discretization: raw.discretization.unwrap_or(DiscretizationKind::Zoh).into(),
            })
        }
        PlantKind::StateSpace => {
            reject(
                &[("velocity_gain", raw.velocity_gain.is_some())],
                "state_space",
            )?;
            let get = |k: &str, m: &Option<Vec<Vec<f64>>>| -> Result<Vec<Vec<f64>>, ConfigError> {
                m.clone().ok_or_else(|| {
                    ctx.err(&path.key(k), "missing: required for kind `state_space`")
                })
            };
            let (a, b, c) = (get("a", &raw.a)?, get("b", &raw.b)?, get("c", &raw.c)?);
            let n = a.len();
            if n == 0 {
                return Err(ctx.err(&path.key("a"), "must have at least one row"));
            }
            let check = |k: &str, rows: &[Vec<f64>], nrows: Option<usize>, ncols: Option<usize>| {
                let p = path.key(k);
                if let Some(nr) = nrows {
                    if rows.len() != nr {
                        return Err(ctx.err(&p, format!("must have {nr} rows, got {}", rows.len())));
                    }
                }
                let width = ncols.unwrap_or_else(|| rows.first().map_or(0, Vec::len));
                if width == 0 {
                    return Err(ctx.err(&p, "must have at least one column"));
                }
                for (i, row) in rows.iter().enumerate() {
                    if row.len() != width {
                        return Err(ctx.err(
                            &p.index(i),
                            format!("row must have {width} entries, got {}", row.len()),
                        ));
                    }
                    ctx.finite(&p.index(i), row)?;
                }
                Ok(width)
            };
            if let Some((i, row)) = a.iter().enumerate().find(|(_, r)| r.len() != n) {
                return Err(ctx.err(
                    &path.key("a").index(i),
                    format!(
                        "A must be square: {n} rows, so {n} entries per row, got {}",
                        row.len()
                    ),
                ));
            }
            check("a", &a, Some(n), Some(n))?;
            let m = check("b", &b, Some(n), None)?;
            let p = c.len();
            if p == 0 {
                return Err(ctx.err(&path.key("c"), "must have at least one row"));
            }
            check("c", &c, None, Some(n))?;
            if let Some(d) = &raw.d {
                check("d", d, Some(p), Some(m))?;
            }
            let discretization = match raw.time.unwrap_or(TimeKind::Continuous) {
                TimeKind::Continuous => {
                    Some(raw.discretization.unwrap_or(DiscretizationKind::Zoh).into())
                }
                TimeKind::Discrete => {
                    if raw.discretization.is_some() {
                        return Err(ctx.err(
                            &path.key("discretization"),
                            "only for `time = \"continuous\"` models",
                        ));
                    }
                    None
                }
            };
            Ok(PlantSpec::StateSpace {
                a,
                b,
                c,
                d: raw.d.clone(),
                discretization,
            })
        }
    }
}

fn reference(
    ctx: &Ctx<'_>,
    raw: &RawReference,
    steps: usize,
    p: usize,
) -> Result<ReferenceSpec, ConfigError> {
    let path = KeyPath::root().key("reference");
    match raw.kind {
        ReferenceKind::Circle => {
            for (k, on) in [
                ("path", raw.path.is_some()),
                ("columns", raw.columns.is_some()),
            ] {
                if on {
                    return Err(ctx.err(&path.key(k), "not a key of kind `circle`"));
                }
            }
            if p != 2 {
                return Err(ctx.err(
                    &path.key("kind"),
                    format!("a circle needs a plant with 2 outputs, this one has {p}"),
                ));
            }
            let center = raw.center.clone().unwrap_or_else(|| vec![-1.0, 0.0]);
            ctx.len(&path.key("center"), &center, 2, "x, y")?;
            ctx.finite(&path.key("center"), &center)?;
            let radius = ctx.positive(&path.key("radius"), raw.radius.unwrap_or(1.0))?;
            Ok(ReferenceSpec::Circle(Circle {
                center: [center[0], center[1]],
                radius,
                profile: raw.profile.unwrap_or_default(),
            }))
        }
        ReferenceKind::Csv => {
            for (k, on) in [
                ("center", raw.center.is_some()),
                ("radius", raw.radius.is_some()),
                ("profile", raw.profile.is_some()),
            ] {
                if on {
                    return Err(ctx.err(&path.key(k), "not a key of kind `csv`"));
                }
            }
            let key = path.key("path");
            let rel = raw
                .path
                .as_ref()
                .ok_or_else(|| ctx.err(&key, "missing: required for kind `csv`"))?;
            let base = ctx.source.path().parent().unwrap_or(Path::new(""));
            let file = base.join(rel);
            let (columns, rows) =
                read_csv(&file, raw.columns.as_deref()).map_err(|m| ctx.err(&key, m))?;
            if columns.len() != p {
                return Err(ctx.err(
                    &key,
                    format!(
                        "{}: {} columns used ({}), but the plant has {p} outputs",
                        file.display(),
                        columns.len(),
                        columns.join(", ")
                    ),
                ));
            }
            if rows.len() != steps {
                return Err(ctx.err(
                    &key,
                    format!(
                        "{}: {} data rows, expected time.steps = {steps}",
                        file.display(),
                        rows.len()
                    ),
                ));
            }
            Ok(ReferenceSpec::Samples {
                path: file,
                columns,
                rows,
            })
        }
    }
}

/// Reads a CSV reference: a header row, then one row per output step. Errors name the file,
/// the 1-based line (row) and the column.
fn read_csv(
    file: &Path,
    wanted: Option<&[String]>,
) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_path(file)
        .map_err(|e| format!("{}: cannot read: {e}", file.display()))?;
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| format!("{}: {e}", file.display()))?
        .iter()
        .map(str::to_string)
        .collect();
    let picks: Vec<usize> = match wanted {
        None => (0..headers.len()).collect(),
        Some(names) => names
            .iter()
            .map(|n| {
                headers.iter().position(|h| h == n).ok_or_else(|| {
                    format!(
                        "{}: no column `{n}` (header: {})",
                        file.display(),
                        headers.join(", ")
                    )
                })
            })
            .collect::<Result<_, _>>()?,
    };
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record = record.map_err(|e| format!("{}: row {line}: {e}", file.display()))?;
        let mut row = Vec::with_capacity(picks.len());
        for &j in &picks {
            let col = format!("column {} (`{}`)", j + 1, headers[j]);
            let cell = record
                .get(j)
                .filter(|c| !c.is_empty())
                .ok_or_else(|| format!("{}: row {line}, {col}: missing value", file.display()))?;
            let v: f64 = cell.parse().map_err(|_| {
                format!(
                    "{}: row {line}, {col}: not a number: {cell:?}",
                    file.display()
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "{}: row {line}, {col}: not finite: {cell}",
                    file.display()
                ));
            }
            row.push(v);
        }
        rows.push(row);
    }
    Ok((picks.iter().map(|&j| headers[j].clone()).collect(), rows))
}

fn stop_rules(ctx: &Ctx<'_>, raw: &RawStop) -> Result<StopRules, ConfigError> {
    let path = KeyPath::root().key("stop");
    let mut s = StopRules {
        stall_window: 0,
        ..StopRules::default()
    };
    apply_stop(
        ctx,
        &path,
        &mut s,
        raw.tolerance,
        raw.max_iterations,
        raw.divergence_factor,
        raw.stall_window,
    )?;
    if let Some(t) = raw.stall_tolerance {
        s.stall_tolerance = ctx.positive(&path.key("stall_tolerance"), t)?;
    }
    Ok(s)
}

fn apply_stop(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    s: &mut StopRules,
    tolerance: Option<f64>,
    max_iterations: Option<usize>,
    divergence_factor: Option<f64>,
    stall_window: Option<usize>,
) -> Result<(), ConfigError> {
    if let Some(t) = tolerance {
        s.tolerance = ctx.positive(&path.key("tolerance"), t)?;
    }
    if let Some(m) = max_iterations {
        s.max_iterations = m;
    }
    if let Some(f) = divergence_factor {
        if !(f.is_finite() && f > 1.0) {
            return Err(ctx.err(
                &path.key("divergence_factor"),
                format!("must be > 1, got {f}"),
            ));
        }
        s.divergence_factor = f;
    }
    if let Some(w) = stall_window {
        s.stall_window = w;
    }
    Ok(())
}

fn run(
    ctx: &Ctx<'_>,
    i: usize,
    raw: &RawRun,
    defaults: &StopRules,
    dims: (usize, usize, usize),
) -> Result<RunSpec, ConfigError> {
    let path = KeyPath::root().key("run").index(i);
    if raw.name.trim().is_empty()
        || !raw
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(ctx.err(
            &path.key("name"),
            format!(
                "must be non-empty ASCII letters, digits, `-`, `_` or `.`, got {:?}",
                raw.name
            ),
        ));
    }
    let allowed = raw.kind.keys();
    for key in raw.present() {
        if !allowed.contains(&key) {
            return Err(ctx.err(
                &path.key(key),
                format!(
                    "not a key of kind `{}` (its keys: name, kind, max_iterations, tolerance, divergence_factor, stall_window{}{})",
                    raw.kind.as_str(),
                    if allowed.is_empty() { "" } else { ", " },
                    allowed.join(", ")
                ),
            ));
        }
    }
    let mut stop = *defaults;
    apply_stop(
        ctx,
        &path,
        &mut stop,
        raw.tolerance,
        raw.max_iterations,
        raw.divergence_factor,
        raw.stall_window,
    )?;
    let (_, m, p) = dims;
    let method = match raw.kind {
        RunKind::Qp => Method::Qp(InverseParams {
            solver: raw.solver.unwrap_or_default(),
        }),
        RunKind::NormOptimal => {
            let d = NormOptimalParams::default();
            Method::NormOptimal(NormOptimalParams {
                q: ctx.scalar_weight(&path.key("q"), raw.q.as_ref(), d.q)?,
                r: ctx.scalar_weight(&path.key("r"), raw.r.as_ref(), d.r)?,
            })
        }
        RunKind::Lqr => Method::Lqr {
            q: ctx.scalar_weight(&path.key("q"), raw.q.as_ref(), 10.0)?,
            r: ctx.scalar_weight(&path.key("r"), raw.r.as_ref(), 0.1)?,
            method: raw.method.unwrap_or(LqrMethodKind::Structured),
        },
        RunKind::Gradient => {
            let kind = raw.step.unwrap_or(StepKind::BarzilaiBorwein);
            let fallback = raw.fallback_step.unwrap_or(0.01);
            let step = match kind {
                StepKind::Fixed => {
                    if raw.fallback_step.is_some() {
                        return Err(ctx.err(
                            &path.key("fallback_step"),
                            "only for `step = \"barzilai_borwein\"` or `\"safeguarded\"`",
                        ));
                    }
                    let alpha = raw.alpha.ok_or_else(|| {
                        ctx.err(
                            &path.key("alpha"),
                            "missing: required for `step = \"fixed\"`",
                        )
                    })?;
                    StepRule::Fixed {
                        alpha: ctx.positive(&path.key("alpha"), alpha)?,
                    }
                }
                StepKind::BarzilaiBorwein | StepKind::Safeguarded => {
                    if raw.alpha.is_some() {
                        return Err(ctx.err(&path.key("alpha"), "only for `step = \"fixed\"`"));
                    }
                    let fallback = ctx.positive(&path.key("fallback_step"), fallback)?;
                    if kind == StepKind::Safeguarded {
                        StepRule::Safeguarded { fallback }
                    } else {
                        StepRule::BarzilaiBorwein { fallback }
                    }
                }
            };
            Method::Gradient(GradientParams { step })
        }
        RunKind::Pd => {
            let learning_kind = raw.learning.unwrap_or(LearningKind::D2);
            let need = |k: &str, v: Option<f64>| -> Result<f64, ConfigError> {
                let v = v.ok_or_else(|| {
                    ctx.err(
                        &path.key(k),
                        format!(
                            "missing: required for `learning = \"{}\"`",
                            learning_str(learning_kind)
                        ),
                    )
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(ctx.err(&path.key(k), format!("must be finite, got {v}")))
                }
            };
            let only = |keys: &[(&str, bool)]| -> Result<(), ConfigError> {
                for (k, on) in keys {
                    if *on {
                        return Err(ctx.err(
                            &path.key(k),
                            format!(
                                "not used by `learning = \"{}\"`",
                                learning_str(learning_kind)
                            ),
                        ));
                    }
                }
                Ok(())
            };
            let learning = match learning_kind {
                LearningKind::D2 => {
                    only(&[
                        ("kp", raw.kp.is_some()),
                        ("kd", raw.kd.is_some()),
                        ("taps", raw.taps.is_some()),
                        ("start", raw.start.is_some()),
                    ])?;
                    LearningFunction::D2 {
                        gamma: ctx.positive(&path.key("gamma"), raw.gamma.unwrap_or(1.0))?,
                    }
                }
                LearningKind::P => {
                    only(&[
                        ("gamma", raw.gamma.is_some()),
                        ("kd", raw.kd.is_some()),
                        ("taps", raw.taps.is_some()),
                        ("start", raw.start.is_some()),
                    ])?;
                    LearningFunction::P {
                        kp: need("kp", raw.kp)?,
                    }
                }
                LearningKind::Pd => {
                    only(&[
                        ("gamma", raw.gamma.is_some()),
                        ("taps", raw.taps.is_some()),
                        ("start", raw.start.is_some()),
                    ])?;
                    LearningFunction::Pd {
                        kp: need("kp", raw.kp)?,
                        kd: need("kd", raw.kd)?,
                    }
                }
                LearningKind::Taps => {
                    only(&[
                        ("gamma", raw.gamma.is_some()),
                        ("kp", raw.kp.is_some()),
                        ("kd", raw.kd.is_some()),
                    ])?;
                    let taps = raw.taps.clone().ok_or_else(|| {
                        ctx.err(
                            &path.key("taps"),
                            "missing: required for `learning = \"taps\"`",
                        )
                    })?;
                    if taps.is_empty() {
                        return Err(ctx.err(&path.key("taps"), "must not be empty"));
                    }
                    ctx.finite(&path.key("taps"), &taps)?;
                    LearningFunction::Taps {
                        taps,
                        start: raw.start.unwrap_or(0),
                    }
                }
            };
            let q_filter = match raw.q_filter.unwrap_or(QFilterKind::None) {
                QFilterKind::None => {
                    for (k, on) in [
                        ("order", raw.order.is_some()),
                        ("cutoff_hz", raw.cutoff_hz.is_some()),
                    ] {
                        if on {
                            return Err(
                                ctx.err(&path.key(k), "only for `q_filter = \"butterworth\"`")
                            );
                        }
                    }
                    QFilter::Identity
                }
                QFilterKind::Butterworth => {
                    let order = raw.order.unwrap_or(2);
                    if !(1..=8).contains(&order) {
                        return Err(
                            ctx.err(&path.key("order"), format!("must be in 1..=8, got {order}"))
                        );
                    }
                    let cutoff = raw.cutoff_hz.ok_or_else(|| {
                        ctx.err(
                            &path.key("cutoff_hz"),
                            "missing: required for `q_filter = \"butterworth\"`",
                        )
                    })?;
                    QFilter::Butterworth {
                        order,
                        cutoff_hz: ctx.positive(&path.key("cutoff_hz"), cutoff)?,
                    }
                }
            };
            Method::Pd(FilterParams { learning, q_filter })
        }
        RunKind::Mpc => {
            let d = MpcSettings::default();
            let q = raw.q.clone().unwrap_or(d.q);
            let r = raw.r.clone().unwrap_or(d.r);
            ctx.weight(&path.key("q"), &q)?;
            ctx.weight(&path.key("r"), &r)?;
            if let Weight::Diagonal(v) = &q {
                ctx.len(&path.key("q"), v, p, "one per output")?;
            }
            if let Weight::Diagonal(v) = &r {
                ctx.len(&path.key("r"), v, m, "one per input")?;
            }
            let horizon = raw.horizon.unwrap_or(d.horizon);
            if horizon == 0 {
                return Err(ctx.err(&path.key("horizon"), "must be ≥ 1, got 0"));
            }
            let u_max = raw
                .u_max
                .map(|u| ctx.positive(&path.key("u_max"), u))
                .transpose()?;
            let trials = raw.trials.unwrap_or(2);
            if trials == 0 {
                return Err(ctx.err(&path.key("trials"), "must be ≥ 1, got 0"));
            }
            Method::Mpc {
                settings: MpcSettings {
                    horizon,
                    q,
                    r,
                    u_max,
                    fast_path: raw.fast_path.unwrap_or(d.fast_path),
                    ..d
                },
                trials,
            }
        }
    };
    Ok(RunSpec {
        name: raw.name.clone(),
        kind: raw.kind,
        stop,
        method,
    })
}

fn learning_str(k: LearningKind) -> &'static str {
    match k {
        LearningKind::P => "p",
        LearningKind::Pd => "pd",
        LearningKind::D2 => "d2",
        LearningKind::Taps => "taps",
    }
}

/// Values of a range `from:to:step` (inclusive of `to` up to rounding), rounded to 12
/// decimals so that 0.1 steps print as 0.3, not 0.30000000000000004.
///
/// # Errors
/// A message for a non-positive step, a non-finite bound or more than 100 000 points.
pub fn range_values(from: f64, to: f64, step: f64) -> Result<Vec<f64>, String> {
    if !(from.is_finite() && to.is_finite()) {
        return Err("range bounds must be finite".into());
    }
    if !(step.is_finite() && step > 0.0) {
        return Err(format!("step must be > 0, got {step}"));
    }
    if to < from {
        return Err(format!("`to` ({to}) must be ≥ `from` ({from})"));
    }
    let n = ((to - from) / step + 1e-9).floor() as usize + 1;
    if n > 100_000 {
        return Err(format!("{n} points is too many (at most 100000)"));
    }
    Ok((0..n)
        .map(|i| {
            let v = from + i as f64 * step;
            (v * 1e12).round() / 1e12
        })
        .collect())
}

fn sweep(ctx: &Ctx<'_>, raw: &RawSweep) -> Result<Vec<SweepAxis>, ConfigError> {
    let base = KeyPath::root().key("sweep").key("axis");
    raw.axis
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let path = base.index(i);
            if KeyPath::parse(&a.key).is_none() {
                return Err(ctx.err(&path.key("key"), format!("not a key path: {:?}", a.key)));
            }
            let values = match (&a.values, a.from, a.to, a.step) {
                (Some(v), None, None, None) => {
                    if v.is_empty() {
                        return Err(ctx.err(&path.key("values"), "must not be empty"));
                    }
                    ctx.finite(&path.key("values"), v)?;
                    v.clone()
                }
                (None, Some(f), Some(t), Some(s)) => {
                    range_values(f, t, s).map_err(|m| ctx.err(&path.key("step"), m))?
                }
                _ => {
                    return Err(ctx.err(
                        &path,
                        "give either `values = [...]` or all of `from`, `to`, `step`",
                    ))
                }
            };
            Ok(SweepAxis {
                key: a.key.clone(),
                values,
            })
        })
        .collect()
}

/// Validates a raw config; every error is located in `source`.
///
/// # Errors
/// [`ConfigError`] for the first invalid value.
pub fn validate(raw: &RawConfig, source: &Source) -> Result<Config, ConfigError> {
    let ctx = Ctx { source };
    let root = KeyPath::root();
    if raw.name.trim().is_empty()
        || !raw
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(ctx.err(
            &root.key("name"),
            format!(
                "must be non-empty ASCII letters, digits, `-`, `_` or `.` (it names the output folder), got {:?}",
                raw.name
            ),
        ));
    }
    let time = root.key("time");
    let dt = ctx.positive(&time.key("dt"), raw.time.dt)?;
    let steps = raw.time.steps;
    if steps == 0 {
        return Err(ctx.err(&time.key("steps"), "must be ≥ 1, got 0"));
    }
    if steps > MAX_STEPS {
        return Err(ctx.err(
            &time.key("steps"),
            format!("must be ≤ {MAX_STEPS}, got {steps}"),
        ));
    }
    let plant_path = root.key("plant");
    let nominal = plant(&ctx, &plant_path.key("nominal"), &raw.plant.nominal)?;
    let actual = plant(&ctx, &plant_path.key("actual"), &raw.plant.actual)?;
    let dims = plant_dims(&nominal);
    let dims_actual = plant_dims(&actual);
    if dims != dims_actual {
        return Err(ctx.err(
            &plant_path.key("actual"),
            format!(
                "has (states, inputs, outputs) = {dims_actual:?}, the nominal model {dims:?}: they must agree"
            ),
        ));
    }
    let (n, _m, p) = dims;
    if let Some(x0) = &raw.plant.initial_state {
        let k = plant_path.key("initial_state");
        ctx.len(&k, x0, n, "one per state")?;
        ctx.finite(&k, x0)?;
    }
    let reference = reference(&ctx, &raw.reference, steps, p)?;
    let ii = root.key("initial_input");
    let initial_input = match raw.initial_input.kind {
        InitialInputKind::Zero => {
            for (k, on) in [
                ("u_max", raw.initial_input.u_max.is_some()),
                ("final_state", raw.initial_input.final_state.is_some()),
                ("waypoints", raw.initial_input.waypoints.is_some()),
            ] {
                if on {
                    return Err(ctx.err(&ii.key(k), "not a key of kind `zero`"));
                }
            }
            InitialInputSpec::Zero
        }
        InitialInputKind::Collocation => {
            let u_max = raw
                .initial_input
                .u_max
                .map(|u| ctx.positive(&ii.key("u_max"), u))
                .transpose()?;
            if let Some(xf) = &raw.initial_input.final_state {
                ctx.len(&ii.key("final_state"), xf, n, "one per state")?;
                ctx.finite(&ii.key("final_state"), xf)?;
            }
            let mut waypoints = Vec::new();
            for (i, w) in raw.initial_input.waypoints.iter().flatten().enumerate() {
                let wp = ii.key("waypoints").index(i);
                if !(1..=steps).contains(&w.step) {
                    return Err(ctx.err(
                        &wp.key("step"),
                        format!("must be in 1..={steps} (time.steps), got {}", w.step),
                    ));
                }
                if waypoints.iter().any(|o: &Waypoint| o.step == w.step) {
                    return Err(ctx.err(&wp.key("step"), format!("step {} appears twice", w.step)));
                }
                ctx.len(&wp.key("position"), &w.position, p, "one per output")?;
                ctx.finite(&wp.key("position"), &w.position)?;
                waypoints.push(Waypoint {
                    step: w.step,
                    position: w.position.clone(),
                });
            }
            InitialInputSpec::Collocation {
                u_max,
                final_state: raw.initial_input.final_state.clone(),
                waypoints,
            }
        }
    };
    let stop = stop_rules(&ctx, &raw.stop)?;
    let mut runs = Vec::with_capacity(raw.runs.len());
    for (i, r) in raw.runs.iter().enumerate() {
        let spec = run(&ctx, i, r, &stop, dims)?;
        if runs.iter().any(|o: &RunSpec| o.name == spec.name) {
            return Err(ctx.err(
                &root.key("run").index(i).key("name"),
                format!("duplicate run name {:?}", spec.name),
            ));
        }
        runs.push(spec);
    }
    if runs.is_empty() {
        return Err(ctx.err(&root, "no `[[run]]` entries: nothing to run"));
    }
    let sweep = raw
        .sweep
        .as_ref()
        .map(|s| sweep(&ctx, s))
        .transpose()?
        .unwrap_or_default();
    Ok(Config {
        name: raw.name.clone(),
        dt,
        steps,
        nominal,
        actual,
        initial_state: raw.plant.initial_state.clone(),
        reference,
        initial_input,
        stop,
        runs,
        sweep,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_inclusive_and_rounded() {
        let v = range_values(0.2, 2.2, 0.1).unwrap_or_default();
        assert_eq!(v.len(), 21);
        assert_eq!(format!("{}", v[1]), "0.3");
        assert_eq!(format!("{}", v[20]), "2.2");
        assert!(range_values(1.0, 0.0, 0.1).is_err());
        assert!(range_values(0.0, 1.0, 0.0).is_err());
    }
}
