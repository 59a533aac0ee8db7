//! The TOML schema: the file-level tables (strict `deny_unknown_fields` structs), the
//! kinded tables handed to their registries ([`crate::plants`], [`crate::references`],
//! [`crate::methods`]), and validation into the typed [`Config`], every error located as
//! `file:line:col: key: message`.
use crate::check::{toml_error, ConfigError, Ctx};
use crate::methods::{self, Dims, RunSpec, COMMON_KEYS};
use crate::overrides;
use crate::plants::{self, PlantModel};
use crate::references::{self, Shape};
use crate::scenario::{InitialInputSpec, ScenarioSpec, Signal};
use crate::source::{KeyPath, Source};
use ilc_laws::StopRules;
use ilc_model::Waypoint;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The largest `time.steps`. The laws that need the dense lifted G and the contraction
/// certificate are limited further, to N·p and N·m ≤ [`crate::scenario::DENSE_MAX`]; the
/// matrix-free ones (gradient, filter, qp `recursion`, mpc) run up to this.
pub const MAX_STEPS: usize = 1_000_000;

/// The whole file, as deserialized; kinded tables stay TOML until their registry reads them.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// Experiment name; the default output folder is `results/<name>/`.
    pub name: String,
    /// Sampling.
    pub time: RawTime,
    /// Nominal model and actual plant.
    pub plant: RawPlants,
    /// The reference trajectory (a kinded table).
    pub reference: toml::Table,
    /// The initial input u_0 of every learning law.
    #[serde(default)]
    pub initial_input: RawInitialInput,
    /// Default stopping rules.
    #[serde(default)]
    pub stop: RawStop,
    /// The methods to run (kinded tables).
    #[serde(default, rename = "run")]
    pub runs: Vec<toml::Table>,
    /// A parameter sweep (used by `ilc sweep`).
    #[serde(default)]
    pub sweep: Option<RawSweep>,
    /// Noise on the actual plant and Monte Carlo seeds (`crate::noise`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<toml::Table>,
    /// A repeating output disturbance (`crate::noise`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<toml::Table>,
    /// The machine's guards (`crate::guard`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guard: Option<toml::Table>,
    /// What the model may lack: a set of plants for robust verdicts (`crate::uncertainty`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<toml::Table>,
    /// Identification trials before learning (`crate::identify::spec`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification: Option<toml::Table>,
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

/// `[plant]`: `[plant.nominal]`, `[plant.actual]` (kinded tables) and the initial state.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlants {
    /// The design model.
    pub nominal: toml::Table,
    /// The simulated "real" plant.
    pub actual: toml::Table,
    /// x_0 (default 0).
    #[serde(default)]
    pub initial_state: Option<Vec<f64>>,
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
    /// The same input at every sample: `value`, one per input channel (or one for all).
    Constant,
    /// A learned basis-function feedforward u = Ψ(r) θ applied to this config's reference:
    /// `path`, the `feedforward.json` of a `kind = "basis"` run.
    Feedforward,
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
    /// constant: the input per channel (one number for every channel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<Vec<f64>>,
    /// feedforward: the learned `feedforward.json`, relative to the config.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
}

/// `[stop]`; each key but `stall_tolerance` may be overridden per run.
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

/// The keys every `[[run]]` has, whatever its kind.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunCommon {
    name: String,
    max_iterations: Option<usize>,
    tolerance: Option<f64>,
    divergence_factor: Option<f64>,
    stall_window: Option<usize>,
    signal: Option<Signal>,
    design: Option<methods::Design>,
    gain_schedule: Option<ilc_laws::GainSchedule>,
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

/// One sweep axis.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepAxis {
    /// Key path text.
    pub key: String,
    /// Values.
    pub values: Vec<f64>,
}

/// A validated config.
#[derive(Debug, Clone)]
pub struct Config {
    /// Experiment name.
    pub name: String,
    /// What the runs share.
    pub scenario: ScenarioSpec,
    /// Default stopping rules.
    pub stop: StopRules,
    /// Runs.
    pub runs: Vec<RunSpec>,
    /// Sweep axes from `[sweep]`.
    pub sweep: Vec<SweepAxis>,
    /// What the methods found questionable about their models (located; not errors).
    pub warnings: Vec<String>,
}

/// A loaded config with its source (for locating errors found later).
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The validated config.
    pub config: Config,
    /// The raw tree (for sweeps).
    pub tree: toml::Table,
    /// The file.
    pub source: Source,
}

/// An error that is the user's input (exit code 2): an invalid config, override, or output
/// folder.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

impl From<ConfigError> for InputError {
    fn from(e: ConfigError) -> Self {
        InputError(e.to_string())
    }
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

/// Loads a config and applies `--set KEY=VALUE` overrides.
///
/// # Errors
/// [`InputError`] for an invalid file or override.
pub fn load_with_overrides(path: &Path, set: &[String]) -> Result<Loaded, InputError> {
    let mut loaded = load(path)?;
    if set.is_empty() {
        return Ok(loaded);
    }
    for s in set {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| InputError(format!("--set {s}: expected KEY=VALUE")))?;
        let value = overrides::parse_scalar(value.trim());
        overrides::set_key(&mut loaded.tree, key.trim(), value)
            .map_err(|m| InputError(format!("--set {s}: {m}")))?;
    }
    loaded.config = from_tree(&loaded.tree, &loaded.source)
        .map_err(|e| InputError(format!("{e} (after --set {})", set.join(" --set "))))?;
    Ok(loaded)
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

/// The stop keys of `[stop]` or of one run, applied over `s`.
struct StopKeys {
    tolerance: Option<f64>,
    max_iterations: Option<usize>,
    divergence_factor: Option<f64>,
    stall_window: Option<usize>,
}

fn apply_stop(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    s: &mut StopRules,
    k: StopKeys,
) -> Result<(), ConfigError> {
    if let Some(t) = k.tolerance {
        s.tolerance = ctx.positive(&path.key("tolerance"), t)?;
    }
    if let Some(m) = k.max_iterations {
        s.max_iterations = m;
    }
    if let Some(f) = k.divergence_factor {
        if !(f.is_finite() && f > 1.0) {
            return Err(ctx.err(
                &path.key("divergence_factor"),
                format!("must be > 1, got {f}"),
            ));
        }
        s.divergence_factor = f;
    }
    if let Some(w) = k.stall_window {
        s.stall_window = w;
    }
    Ok(())
}

fn stop_rules(ctx: &Ctx<'_>, raw: &RawStop) -> Result<StopRules, ConfigError> {
    let path = KeyPath::root().key("stop");
    let mut s = StopRules {
        stall_window: 0,
        ..StopRules::default()
    };
    let keys = StopKeys {
        tolerance: raw.tolerance,
        max_iterations: raw.max_iterations,
        divergence_factor: raw.divergence_factor,
        stall_window: raw.stall_window,
    };
    apply_stop(ctx, &path, &mut s, keys)?;
    if let Some(t) = raw.stall_tolerance {
        s.stall_tolerance = ctx.positive(&path.key("stall_tolerance"), t)?;
    }
    Ok(s)
}

fn run(
    ctx: &Ctx<'_>,
    i: usize,
    raw: &toml::Table,
    defaults: &StopRules,
    dims: Dims,
    feedback: bool,
) -> Result<RunSpec, ConfigError> {
    let path = KeyPath::root().key("run").index(i);
    let mut rest = raw.clone();
    let mut common = toml::Table::new();
    for k in COMMON_KEYS.iter().filter(|k| **k != "kind") {
        if let Some(v) = rest.remove(*k) {
            common.insert((*k).to_string(), v);
        }
    }
    let c: RunCommon = ctx.plain(&path, common)?;
    ctx.folder_name(&path.key("name"), &c.name, "")?;
    let method = methods::parse(ctx, &path, rest, dims)?;
    let mut stop = *defaults;
    let keys = StopKeys {
        tolerance: c.tolerance,
        max_iterations: c.max_iterations,
        divergence_factor: c.divergence_factor,
        stall_window: c.stall_window,
    };
    apply_stop(ctx, &path, &mut stop, keys)?;
    let signal = c.signal.unwrap_or_default();
    if signal == Signal::Reference && !feedback {
        return Err(ctx.err(
            &path.key("signal"),
            "`signal = \"reference\"` needs a feedback plant (`kind = \"feedback\"`): this plant has no loop whose reference the learned signal could enter",
        ));
    }
    if signal == Signal::Reference && !method.learns() {
        return Err(ctx.err(&path.key("signal"), "only for learning laws"));
    }
    let design = c.design.unwrap_or_default();
    if design == methods::Design::Identified {
        if !method.learns() {
            return Err(ctx.err(&path.key("design"), "only for learning laws"));
        }
        if signal == Signal::Reference {
            return Err(ctx.err(
                &path.key("design"),
                "the identification trials identify the plant from the learned input, not from a loop's reference: use `signal = \"input\"` with `design = \"identified\"`",
            ));
        }
    }
    let schedule = c.gain_schedule.unwrap_or_default();
    if !schedule.is_constant() && !method.learns() {
        return Err(ctx.err(&path.key("gain_schedule"), "only for learning laws"));
    }
    let schedule = methods::checked(ctx, &path.key("gain_schedule"), schedule)?;
    Ok(RunSpec {
        name: c.name,
        stop,
        trial_cap: None,
        method,
        signal,
        design,
        schedule,
    })
}

fn initial_input(
    ctx: &Ctx<'_>,
    raw: &RawInitialInput,
    (steps, dt): (usize, f64),
    (n, p, m): (usize, usize, usize),
) -> Result<InitialInputSpec, ConfigError> {
    let ii = KeyPath::root().key("initial_input");
    let keys = [
        ("u_max", raw.u_max.is_some()),
        ("final_state", raw.final_state.is_some()),
        ("waypoints", raw.waypoints.is_some()),
    ];
    let value = [("value", raw.value.is_some())];
    let path = [("path", raw.path.is_some())];
    if raw.kind != InitialInputKind::Feedforward {
        ctx.reject(&ii, &path, "a key of kind `feedforward` only")?;
    }
    match raw.kind {
        InitialInputKind::Feedforward => {
            ctx.reject(&ii, &keys, "not a key of kind `feedforward`")?;
            ctx.reject(&ii, &value, "not a key of kind `feedforward`")?;
            return crate::feedforward::parse(
                ctx,
                &ii.key("path"),
                raw.path.as_deref(),
                dt,
                (p, m),
            );
        }
        InitialInputKind::Zero => {
            ctx.reject(&ii, &keys, "not a key of kind `zero`")?;
            ctx.reject(&ii, &value, "not a key of kind `zero`")?;
            return Ok(InitialInputSpec::Zero);
        }
        InitialInputKind::Constant => {
            ctx.reject(&ii, &keys, "not a key of kind `constant`")?;
            let key = ii.key("value");
            let v = raw.value.clone().ok_or_else(|| {
                ctx.err(
                    &key,
                    "missing: required for `kind = \"constant\"` (the input per channel)",
                )
            })?;
            if v.len() != 1 && v.len() != m {
                return Err(ctx.err(
                    &key,
                    format!(
                        "has {} entries: expected one per input channel ({m}) or one for all",
                        v.len()
                    ),
                ));
            }
            ctx.finite(&key, &v)?;
            return Ok(InitialInputSpec::Constant(
                (0..m).map(|c| v[c % v.len()]).collect(),
            ));
        }
        InitialInputKind::Collocation => {
            ctx.reject(
                &ii,
                &value,
                "not a key of kind `collocation` (only of `constant`)",
            )?;
        }
    }
    let u_max = raw
        .u_max
        .map(|u| ctx.positive(&ii.key("u_max"), u))
        .transpose()?;
    if let Some(xf) = &raw.final_state {
        ctx.len(&ii.key("final_state"), xf, n, "one per state")?;
        ctx.finite(&ii.key("final_state"), xf)?;
    }
    let mut waypoints = Vec::new();
    for (i, w) in raw.waypoints.iter().flatten().enumerate() {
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
    Ok(InitialInputSpec::Collocation {
        u_max,
        final_state: raw.final_state.clone(),
        waypoints,
    })
}

/// Validates a raw config; every error is located in `source`.
///
/// # Errors
/// [`ConfigError`] for the first invalid value.
pub fn validate(raw: &RawConfig, source: &Source) -> Result<Config, ConfigError> {
    let ctx = Ctx::new(source);
    let root = KeyPath::root();
    ctx.folder_name(
        &root.key("name"),
        &raw.name,
        " (it names the output folder)",
    )?;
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
    let nominal = plants::parse(&ctx, &plant_path.key("nominal"), raw.plant.nominal.clone())?;
    let actual = plants::parse(&ctx, &plant_path.key("actual"), raw.plant.actual.clone())?;
    let dims = nominal.dims();
    let dims_actual = actual.dims();
    // A linear actual plant may have states the nominal model lacks (an actuator's lag: the
    // dynamics nobody modelled); they then start at rest, so a shared x_0 must be zero.
    let linear_pair = nominal.nonlinear(dt).is_none()
        && actual.nonlinear(dt).is_none()
        && nominal.reference_inputs() == 0
        && actual.reference_inputs() == 0;
    let states_may_differ = linear_pair && (dims.1, dims.2) == (dims_actual.1, dims_actual.2);
    if dims != dims_actual && !states_may_differ {
        return Err(ctx.err(
            &plant_path.key("actual"),
            format!(
                "has (states, inputs, outputs) = {dims_actual:?}, the nominal model {dims:?}: they must agree (a linear actual plant may differ in its states only)"
            ),
        ));
    }
    let (n, m, p) = dims;
    if let Some(x0) = &raw.plant.initial_state {
        let k = plant_path.key("initial_state");
        ctx.len(&k, x0, n, "one per state")?;
        ctx.finite(&k, x0)?;
        if dims_actual.0 != n && x0.iter().any(|x| *x != 0.0) {
            return Err(ctx.err(
                &k,
                format!(
                    "the actual plant has {} states, the nominal model {n}: the initial state they share must be zero (or left out)",
                    dims_actual.0
                ),
            ));
        }
    }
    let feedback = nominal.reference_inputs() > 0;
    if feedback != (actual.reference_inputs() > 0) {
        return Err(ctx.err(
            &plant_path.key("actual"),
            "the nominal model and the actual plant must both be feedback loops, or neither",
        ));
    }
    let shape = Shape {
        steps,
        outputs: p,
        feedback,
    };
    let reference = references::parse(&ctx, &root.key("reference"), raw.reference.clone(), shape)?;
    let initial_input = initial_input(&ctx, &raw.initial_input, (steps, dt), (n, p, m))?;
    if matches!(initial_input, InitialInputSpec::Feedforward { .. }) && reference.is_points() {
        return Err(ctx.err(
            &root.key("initial_input").key("kind"),
            "a feedforward u = Ψ(r) θ needs a whole reference (its derivatives); a points reference prescribes a few outputs only",
        ));
    }
    let stop = stop_rules(&ctx, &raw.stop)?;
    let dims = Dims {
        states: n,
        inputs: m,
        outputs: p,
        steps,
        dt,
    };
    let mut runs: Vec<RunSpec> = Vec::with_capacity(raw.runs.len());
    for (i, r) in raw.runs.iter().enumerate() {
        let spec = run(&ctx, i, r, &stop, dims, feedback)?;
        if runs.iter().any(|o| o.name == spec.name) {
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
    let nonlinear = nominal.nonlinear(dt).is_some();
    if nonlinear != actual.nonlinear(dt).is_some() {
        return Err(ctx.err(
            &plant_path.key("actual"),
            "the nominal model and the actual plant must both be nonlinear (e.g. `unicycle`), or neither",
        ));
    }
    if nonlinear && matches!(initial_input, InitialInputSpec::Feedforward { .. }) {
        return Err(ctx.err(
            &root.key("initial_input").key("kind"),
            "a basis-function feedforward is learned on linear plants only",
        ));
    }
    if nonlinear && matches!(initial_input, InitialInputSpec::Collocation { .. }) {
        return Err(ctx.err(
            &root.key("initial_input").key("kind"),
            "direct collocation needs a linear nominal model; on a nonlinear plant use `kind = \"constant\"` (e.g. `value = [0.6, 0.6]` for the unicycle)",
        ));
    }
    for (i, r) in runs.iter().enumerate() {
        if let Err(why) = r.method.plant_support(nonlinear) {
            return Err(ctx.err(&root.key("run").index(i).key("kind"), why));
        }
        let at = root.key("run").index(i);
        if reference.is_points() {
            if let Err(why) = r.method.points_support() {
                return Err(ctx.err(&at.key("kind"), why));
            }
        } else if let Some(key) = r.method.needs_points() {
            return Err(ctx.err(
                &at.key(key),
                "applies to a points reference (`[reference] kind = \"points\"`) only",
            ));
        }
    }
    if reference.is_points() && nonlinear {
        return Err(ctx.err(
            &root.key("reference").key("kind"),
            "a points reference needs a linear plant (the prescribed rows of a lifted G)",
        ));
    }
    let noise = crate::noise::parse(&ctx, raw.noise.as_ref(), raw.disturbance.as_ref(), steps, p)?;
    let guard = crate::guard::parse(&ctx, raw.guard.as_ref(), m)?;
    let uncertainty = crate::uncertainty::parse(
        &ctx,
        raw.uncertainty.as_ref(),
        &raw.plant.actual,
        linear_pair,
        crate::uncertainty::Shape {
            inputs: m,
            outputs: p,
            dt,
        },
    )?;
    let identification =
        crate::identify::spec::parse(&ctx, raw.identification.as_ref(), m, steps, !nonlinear)?;
    if identification.is_none() {
        if let Some(i) = runs
            .iter()
            .position(|r| r.design == methods::Design::Identified)
        {
            return Err(ctx.err(
                &root.key("run").index(i).key("design"),
                "`design = \"identified\"` needs an [identification] table (the trials the model is identified from)",
            ));
        }
    }
    if noise.as_ref().is_some_and(|n| n.is_random()) && raw.stop.tolerance.is_none() {
        // A tolerance on a noisy measurement is a coin flip: stop on max_iterations unless
        // the user set one (in [stop] or in the run).
        for (spec, raw_run) in runs.iter_mut().zip(&raw.runs) {
            if !raw_run.contains_key("tolerance") {
                spec.stop.tolerance = 0.0;
            }
        }
    }
    // The whole-trajectory laws' model checks (e.g. ILC-QP's inverse of a non-minimum-phase
    // G) do not concern a points task's laws, which invert only the prescribed rows.
    let warnings = if reference.is_points() {
        Vec::new()
    } else {
        check_models(&ctx, &runs, nominal.as_ref(), dt)?
    };
    let sweep = raw
        .sweep
        .as_ref()
        .map(|s| sweep(&ctx, s))
        .transpose()?
        .unwrap_or_default();
    Ok(Config {
        name: raw.name.clone(),
        scenario: ScenarioSpec {
            dt,
            steps,
            nominal,
            actual,
            initial_state: raw.plant.initial_state.clone(),
            reference,
            initial_input,
            noise: noise.map(std::sync::Arc::new),
            guard,
            uncertainty: uncertainty.map(std::sync::Arc::new),
            identification: identification.map(std::sync::Arc::new),
        },
        stop,
        runs,
        sweep,
        warnings,
    })
}

/// Each run's [`methods::Method::check_model`] on the discrete nominal model seen from its
/// signal. A model that cannot be discretized is left to the scenario, which reports it.
fn check_models(
    ctx: &Ctx<'_>,
    runs: &[RunSpec],
    nominal: &dyn PlantModel,
    dt: f64,
) -> Result<Vec<String>, ConfigError> {
    let Ok((g_u, g_r)) = nominal
        .discrete(dt)
        .and_then(|m| crate::scenario::split(m, nominal.reference_inputs()))
    else {
        return Ok(Vec::new());
    };
    let mut warnings = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let model = match r.signal {
            Signal::Input => &g_u,
            Signal::Reference => match &g_r {
                Some(g) => g,
                None => continue,
            },
        };
        let path = KeyPath::root().key("run").index(i);
        match r.method.check_model(model) {
            Ok(found) => warnings.extend(
                found
                    .into_iter()
                    .map(|w| ctx.err(&path, format!("(`{}`) {w}", r.name)).to_string()),
            ),
            Err(refusal) => return Err(ctx.err(&path.key(refusal.key), refusal.message)),
        }
    }
    Ok(warnings)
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
