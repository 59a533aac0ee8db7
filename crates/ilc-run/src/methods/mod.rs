//! The run kinds: one module per method, each owning everything about it — its TOML keys (a
//! `deny_unknown_fields` struct validated into the law's parameters), its `KIND`, labels,
//! whether it needs the dense lifted G, its cost hint, its certificate, its verdict in the
//! report, and how it runs. [`REGISTRY`] is the only other place a method is named.
//!
//! Adding a law: write `methods/<law>.rs` with a type implementing [`Method`] and
//! [`MethodKind`], and add one line to [`REGISTRY`]. The compiler checks that every item of
//! the traits is there; the runner, the report, the figures and `ilc check` ask the method.
use crate::check::{lookup, ConfigError, Ctx};
use crate::record::{RunResult, RunStatus, Stage, Trace};
use crate::scenario::{Scenario, Signal};
use crate::source::KeyPath;
use ilc_laws::{LawError, LearningLaw, Nominal, Plant, StopRules, TrialLoop};
use ilc_model::Contraction;
use serde::de::DeserializeOwned;
use std::fmt;
use std::sync::Arc;
use std::time::Instant;

pub mod basis;
pub mod constrained;
pub mod filter;
pub mod gradient;
pub mod kalman;
pub mod lqr;
pub mod mpc;
pub mod newton;
pub mod norm_optimal;
pub mod points;
pub mod qp;

/// Every run kind, in the order `ilc` lists them.
pub const REGISTRY: &[Entry] = &[
    entry::<qp::Qp>(),
    entry::<norm_optimal::NormOptimal>(),
    entry::<lqr::Lqr>(),
    entry::<gradient::Gradient>(),
    entry::<filter::Filter>(),
    entry::<constrained::Constrained>(),
    entry::<mpc::MpcRun>(),
    entry::<newton::Newton>(),
    entry::<basis::BasisRun>(),
    entry::<kalman::Kalman>(),
];

/// The keys every `[[run]]` has besides its kind's own.
pub const COMMON_KEYS: &[&str] = &[
    "name",
    "kind",
    "max_iterations",
    "tolerance",
    "divergence_factor",
    "stall_window",
    "signal",
    "design",
    "gain_schedule",
];

/// `design`: the model a run's law is designed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Design {
    /// `[plant.nominal]`.
    #[default]
    Nominal,
    /// The model `[identification]`'s trials identify on the machine.
    Identified,
}

/// One validated `[[run]]`.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Unique name (folder and legend).
    pub name: String,
    /// Stopping rules (after per-run overrides).
    pub stop: StopRules,
    /// `--max-iterations` for methods that count trials instead (MPC).
    pub trial_cap: Option<usize>,
    /// The method and its parameters.
    pub method: Arc<dyn Method>,
    /// Where the learned signal enters a feedback plant.
    pub signal: Signal,
    /// The model its law is designed on.
    pub design: Design,
    /// γ_k of its updates (`gain_schedule`; constant: the law as designed).
    pub schedule: ilc_laws::GainSchedule,
}

/// Plant dimensions and sampling, for validating a method's keys.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dims {
    /// States n.
    pub states: usize,
    /// Inputs m.
    pub inputs: usize,
    /// Outputs p.
    pub outputs: usize,
    /// Trial length N.
    pub steps: usize,
    /// Sample time, seconds.
    pub dt: f64,
}

/// Reads the keys of one run kind.
pub type Parser = fn(&Ctx<'_>, &KeyPath, toml::Table, Dims) -> Result<Arc<dyn Method>, ConfigError>;

/// What the registry knows of a kind without parsing it.
#[derive(Clone, Copy)]
pub struct Kind {
    /// Reads its keys.
    pub parse: Parser,
    /// Its own keys (those of [`MethodKind::Keys`]), for listings and messages.
    pub keys: fn() -> &'static [&'static str],
    /// What it is.
    pub info: &'static Info,
}

/// A registry entry.
pub type Entry = crate::check::Entry<Kind>;

/// The entry of method `M`.
pub const fn entry<M: MethodKind>() -> Entry {
    Entry {
        kind: M::INFO.kind,
        parse: Kind {
            parse: parse_as::<M>,
            keys: serde_aux::serde_introspection::serde_introspect::<M::Keys>,
            info: &M::INFO,
        },
    }
}

/// The learning kinds, in registry order, each with its own keys: what `ilc.law` designs.
pub fn learning_kinds() -> Vec<(&'static str, &'static [&'static str])> {
    REGISTRY
        .iter()
        .filter(|e| e.parse.info.learns)
        .map(|e| (e.kind, (e.parse.keys)()))
        .collect()
}

/// Why [`law_from_keys`] designed no law: the key at fault (empty for the kind itself or
/// the model) and the message, in the words a config gets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeysError {
    /// The key path, e.g. `gain` or `q_filter`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for KeysError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            f.write_str(&self.message)
        } else {
            write!(f, "{}: {}", self.key, self.message)
        }
    }
}

impl std::error::Error for KeysError {}

/// The law of kind `kind` with the keys of its `[[run]]` table (`keys`, without `kind` and
/// the common keys), designed on `model`: the registry's own validation and design, so a law
/// built here (the Python package's `ilc.law`) is the law `ilc run` runs, and refuses the
/// same keys with the same words.
///
/// # Errors
/// A [`KeysError`]: an unknown kind or one that does not learn, an unknown key, a bad value,
/// a model the kind cannot learn on, or a design failure.
pub fn law_from_keys(
    kind: &str,
    mut keys: toml::Table,
    model: &DesignModel<'_>,
) -> Result<Designed, KeysError> {
    let located = |e: ConfigError| KeysError {
        key: e.key.clone(),
        message: e.message,
    };
    let plain = |message: String| KeysError {
        key: String::new(),
        message,
    };
    if let Some(common) = COMMON_KEYS.iter().find(|k| keys.contains_key(**k)) {
        return Err(KeysError {
            key: (*common).to_string(),
            message: "a key of the [[run]] table around the law, not of the law: the stopping rules belong to the trial loop (ilc.TrialLoop's tolerance, max_iterations, divergence_factor, stall_window)".into(),
        });
    }
    keys.insert("kind".into(), toml::Value::String(kind.to_string()));
    let text = toml::to_string(&keys).unwrap_or_default();
    let source = crate::source::Source::new(std::path::Path::new("ilc.law"), text);
    let ctx = Ctx::new(&source);
    let sys = model.nominal.model();
    let dims = Dims {
        states: sys.n_states(),
        inputs: sys.n_inputs(),
        outputs: sys.n_outputs(),
        steps: model.nominal.n_steps(),
        dt: sys.dt().unwrap_or(f64::NAN),
    };
    let method = parse(&ctx, &KeyPath::root(), keys, dims).map_err(located)?;
    let Runs::Law(learn) = method.runs() else {
        return Err(plain(format!(
            "kind `{kind}` does not learn across trials; the learning kinds: {}",
            learning_kinds()
                .iter()
                .map(|(k, _)| format!("`{k}`"))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    method
        .plant_support(model.nonlinear.is_some())
        .map_err(|message| KeysError {
            key: "kind".into(),
            message,
        })?;
    if model.nonlinear.is_none() {
        method.check_model(sys).map_err(|r| KeysError {
            key: r.key.to_string(),
            message: r.message,
        })?;
    }
    learn.law(model).map_err(|e| plain(format!("design: {e}")))
}

fn parse_as<M: MethodKind>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: toml::Table,
    dims: Dims,
) -> Result<Arc<dyn Method>, ConfigError> {
    let keys: M::Keys = ctx.kinded(path, table, M::INFO.kind, COMMON_KEYS)?;
    Ok(Arc::new(M::validate(keys, ctx, path, dims)?))
}

/// Parses the kind-specific part of a run table (`kind` and the common keys removed but
/// for `kind`).
///
/// # Errors
/// An unknown kind, a key the kind does not have, or an invalid value, located in the file.
pub fn parse(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    mut table: toml::Table,
    dims: Dims,
) -> Result<Arc<dyn Method>, ConfigError> {
    let kind = lookup(ctx, path, &mut table, REGISTRY)?;
    (kind.parse)(ctx, path, table, dims)
}

/// How a method is read from TOML.
pub trait MethodKind: Method + Sized + 'static {
    /// What it is (its `kind` is the TOML `kind`).
    const INFO: Info;
    /// The kind's own keys, as written (`deny_unknown_fields`).
    type Keys: DeserializeOwned;
    /// Validates the keys into the method.
    ///
    /// # Errors
    /// An invalid value, at its key under `path`.
    fn validate(
        keys: Self::Keys,
        ctx: &Ctx<'_>,
        path: &KeyPath,
        dims: Dims,
    ) -> Result<Self, ConfigError>;
}

/// What the Table 1 of the seed presentation said about a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Claim {
    /// Its "model" column.
    pub model: &'static str,
    /// Its "convergence" column.
    pub convergence: &'static str,
}

/// What a method is: the names the report, the tables and the figures use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Info {
    /// The TOML `kind`.
    pub kind: &'static str,
    /// The name in the report's Table 1, e.g. `ILC-QP`.
    pub label: &'static str,
    /// The short name in figure legends, e.g. `ILC-L(q)`.
    pub legend: &'static str,
    /// The report's "model required" column.
    pub model_required: &'static str,
    /// The seed presentation's claim, if the method is in its Table 1.
    pub claim: Option<Claim>,
    /// Whether it learns across trials (MPC does not).
    pub learns: bool,
}

/// A method's result before the engine adds the run's name and stopping rules.
#[derive(Debug)]
pub struct Finished {
    /// How it ended.
    pub status: RunStatus,
    /// What it recorded.
    pub trace: Trace,
    /// Design time, seconds.
    pub setup: f64,
    /// The method's own numbers for `summary.json`.
    pub extras: serde_json::Map<String, serde_json::Value>,
}

/// Why a method produced no result.
#[derive(Debug)]
pub struct Failure {
    /// Where it stopped.
    pub stage: Stage,
    /// Why, in words.
    pub reason: String,
    /// Seconds spent before it stopped.
    pub setup: f64,
}

/// Why a method cannot learn on the nominal model it was given (found when the config is
/// read, reported at the run's key `key`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelRefusal {
    /// The run's key at fault, e.g. `learning`.
    pub key: &'static str,
    /// What is wrong, with the numbers.
    pub message: String,
}

/// Progress callback: (iteration or trial, ‖e‖₂).
pub type Observe<'a> = &'a mut dyn FnMut(usize, f64);

/// What a method is; every [`MethodKind`] answers with its [`MethodKind::INFO`].
pub trait Described {
    /// The method's names and kind.
    fn info(&self) -> &'static Info;
}

impl<M: MethodKind> Described for M {
    fn info(&self) -> &'static Info {
        &M::INFO
    }
}

/// A validated run kind with its parameters.
pub trait Method: Described + fmt::Debug + Send + Sync {
    /// Whether it needs the dense lifted G (refused beyond [`crate::scenario::DENSE_MAX`]).
    fn needs_dense(&self) -> bool;
    /// Whether it needs the dense G on this scenario (a law whose path depends on the model
    /// overrides it; by default [`Method::needs_dense`]).
    fn needs_dense_for(&self, scenario: &crate::scenario::Scenario) -> bool {
        let _ = scenario;
        self.needs_dense()
    }
    /// Relative cost, for scheduling the longest runs first.
    fn cost_hint(&self, stop: &StopRules) -> usize;
    /// Trials or iterations a progress bar counts to (`trial_cap`: `--max-iterations`); a
    /// learning law's iteration cap unless the method counts otherwise.
    fn planned(&self, stop: &StopRules, trial_cap: Option<usize>) -> usize {
        let _ = trial_cap;
        stop.max_iterations
    }
    /// The `ilc check` lines for run `name` (certificates, or why there is none).
    fn certificate(
        &self,
        name: &str,
        scenario: &Scenario,
        contraction: Option<&Contraction>,
    ) -> Vec<String>;
    /// Checks the method against the discrete nominal model it will learn on (for a feedback
    /// plant: the loop seen from the run's `signal`) when the config is read. `Ok` carries
    /// warnings (printed, and kept in `summary.json`); most methods have nothing to say.
    ///
    /// # Errors
    /// A [`ModelRefusal`] when the method cannot work on this model, e.g. the exact inverse
    /// of a non-minimum-phase G.
    fn check_model(&self, model: &ilc_model::StateSpace) -> Result<Vec<String>, ModelRefusal> {
        let _ = model;
        Ok(Vec::new())
    }
    /// The names shown for these parameters: the report's label, claim and "model
    /// required", the figures' legend. The kind's [`MethodKind::INFO`] unless the parameters
    /// make it another method (the gradient with `model = "nominal"` is not model-free).
    fn shown(&self) -> &'static Info {
        self.info()
    }
    /// Whether the method runs on a nonlinear plant (`nonlinear = true`, e.g. `unicycle`) or a
    /// linear one, checked when the config is read. The default: linear plants only.
    ///
    /// # Errors
    /// Why not, for the run's `kind`.
    fn plant_support(&self, nonlinear: bool) -> Result<(), String> {
        if nonlinear {
            Err(format!(
                "`{}` needs a linear plant (the lifted G of an LTI model); on a nonlinear plant use `newton` or `norm_optimal`, which linearize along every trial",
                self.info().kind
            ))
        } else {
            Ok(())
        }
    }
    /// Whether the method learns a point-to-point task (`[reference] kind = "points"`),
    /// checked when the config is read. The default: it learns whole trajectories only.
    ///
    /// # Errors
    /// Why not, for the run's `kind`.
    fn points_support(&self) -> Result<(), String> {
        Err(format!(
            "`{}` learns a whole trajectory; a points reference prescribes a few outputs only: use `qp` (the minimum-norm update), `norm_optimal` or `constrained`",
            self.info().kind
        ))
    }
    /// A key of this run that applies to a points reference only (None: none set).
    fn needs_points(&self) -> Option<&'static str> {
        None
    }
    /// The bound per input channel the method keeps every input within (None: none, e.g.
    /// the unconstrained laws), for `ilc check`'s `input_limit` line.
    fn input_bound(&self) -> Option<Vec<f64>> {
        None
    }
    /// The report's sentence for a completed run (None: the report's generic one).
    fn verdict(&self, run: &RunResult, all: &[RunResult]) -> Option<String>;
    /// The update's linear map when the method knows it better than a probe of its law
    /// does ([`crate::robust`] probes the law otherwise), e.g. the constrained law's part with
    /// the bounds inactive (its QP solver's tolerance would fail a probe).
    fn linear_part(
        &self,
        scenario: &Scenario,
    ) -> Option<anyhow::Result<ilc_laws::operator::LinearUpdate>> {
        let _ = scenario;
        None
    }
    /// `ilc check`'s certificate when the method computes it itself instead of a probe of
    /// its law (a law over changing tasks has no single operator): (domain, interval,
    /// spectral radius). None (the default): the probe.
    fn own_certificate(
        &self,
        scenario: &Scenario,
    ) -> Option<(
        Option<ilc_laws::operator::Domain>,
        ilc_model::bound::Certificate,
        Option<f64>,
    )> {
        let _ = scenario;
        None
    }
    /// γ when the update is γ G_nominal⁻¹ e (ILC-QP): its operator I − γ G_a G_n⁻¹ is block
    /// Toeplitz, so [`crate::robust`] bounds it at any N from its first block column.
    fn model_inverse_gain(&self) -> Option<f64> {
        None
    }
    /// How it runs: a learning law that the trial loop drives, or a method that runs its
    /// trials itself.
    fn runs(&self) -> Runs<'_>;
}

/// How a method runs (every method is one of the two).
pub enum Runs<'a> {
    /// A learning law: [`Learn::law`] designs it, the trial loop ([`ilc_laws::Session`])
    /// drives it — in `ilc run` on the scenario's plant, in `ilc learn` on the machine, in
    /// Python on a callable.
    Law(&'a dyn Learn),
    /// A method that runs its own trials (MPC, which does not learn across trials).
    Itself(&'a dyn Direct),
}

/// A run kind that is a learning law: the one place where its checked keys become a law.
pub trait Learn {
    /// Designs the law on `model`.
    ///
    /// # Errors
    /// A [`LawError`] when the law cannot be designed on this model.
    fn law(&self, model: &DesignModel<'_>) -> Result<Designed, LawError>;
    /// The tasks of a law that learns over references changing from trial to trial (trial k
    /// tracks `references[k mod R]`), e.g. basis-function feedforward; None (the default):
    /// every trial tracks the config's `[reference]`.
    fn tasks(&self) -> Option<&Tasks> {
        None
    }
}

/// A list of references that the trials visit in turn.
#[derive(Debug, Clone, PartialEq)]
pub struct Tasks {
    /// Each reference's name (its file's stem), for the report and `ilc learn`'s trials.
    pub names: Vec<String>,
    /// Each lifted reference (N·p).
    pub references: Vec<Vec<f64>>,
}

/// A designed law and what its design found for `summary.json` (e.g. the path that solves
/// ILC-QP's update, the LQR design's modal picture).
pub struct Designed {
    /// The law.
    pub law: Box<dyn LearningLaw>,
    /// The design's numbers for `summary.json` (the law's own records come from
    /// [`LearningLaw::report`] after the loop).
    pub extras: serde_json::Map<String, serde_json::Value>,
}

impl Designed {
    /// A law whose design has nothing to report.
    pub fn law(law: Box<dyn LearningLaw>) -> Self {
        Self {
            law,
            extras: serde_json::Map::new(),
        }
    }
}

/// What a law is designed on: the nominal model and what a scenario adds to it. The runner
/// builds it from its [`Scenario`] ([`DesignModel::of`]); the Python package from a nominal
/// model alone ([`DesignModel::nominal`]).
#[derive(Clone, Copy)]
pub struct DesignModel<'a> {
    /// The lifted nominal model.
    pub nominal: &'a Nominal,
    /// The nonlinear nominal model with x_0 and N, for nonlinear plant kinds.
    pub nonlinear: Option<(
        &'a Arc<dyn ilc_model::nonlinear::NonlinearModel>,
        &'a [f64],
        usize,
    )>,
    /// d = G_r r of a feedback loop, part of the predicted output (None: no loop).
    pub offset: Option<&'a [f64]>,
    /// The initial input, where the law must check it (the constrained law's limits).
    pub u0: Option<&'a [f64]>,
    /// The scenario, when a runner designs (for numbers that need the actual plant).
    pub scenario: Option<&'a Scenario>,
    /// The prescribed rows of a point-to-point task (None: the whole trajectory).
    pub points: Option<&'a ilc_model::Selection>,
}

impl fmt::Debug for DesignModel<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DesignModel")
            .field("nominal", self.nominal)
            .field("nonlinear", &self.nonlinear.is_some())
            .finish_non_exhaustive()
    }
}

impl<'a> DesignModel<'a> {
    /// The model of a scenario (for its run's `signal`).
    pub fn of(s: &'a Scenario) -> Self {
        Self {
            nominal: &s.nominal,
            nonlinear: s
                .nonlinear
                .as_ref()
                .map(|pair| (&pair.nominal, s.x0.as_slice(), s.spec.steps)),
            offset: s.offsets.as_ref().map(|o| o.nominal.as_slice()),
            u0: Some(&s.initial.u0),
            scenario: Some(s),
            points: s.reference.selection(),
        }
    }
    /// A linear nominal model alone.
    pub fn nominal(nominal: &'a Nominal) -> Self {
        Self {
            nominal,
            nonlinear: None,
            offset: None,
            u0: None,
            scenario: None,
            points: None,
        }
    }
    /// Whether the dense lifted G may be built ([`crate::scenario::DENSE_MAX`]).
    ///
    /// # Errors
    /// [`LawError::Unsupported`] with the sizes when it may not.
    pub fn dense_allowed(&self) -> Result<(), LawError> {
        crate::scenario::dense_allowed(self.nominal)
            .map_err(|e| LawError::Unsupported(e.to_string()))
    }
}

/// A method that runs its own trials.
pub trait Direct {
    /// Runs it on the scenario's actual plant. `trial_cap` (from `--max-iterations`) caps
    /// the trials of methods that do not count iterations.
    ///
    /// # Errors
    /// A [`Failure`] when no result could be produced.
    fn run(
        &self,
        scenario: &Scenario,
        stop: &StopRules,
        trial_cap: Option<usize>,
        observe: Observe<'_>,
    ) -> Result<Finished, Failure>;
}

impl dyn Method {
    /// The TOML `kind`.
    pub fn kind(&self) -> &'static str {
        self.info().kind
    }
    /// Whether it learns across trials.
    pub fn learns(&self) -> bool {
        self.info().learns
    }
}

/// The most numbers (N·(m + p) per trial) kept for every-iteration snapshots (16 MB).
pub const EVERY_SNAPSHOT_MAX: usize = 2_000_000;

/// A learning law's run: design on the nominal model (timed), then the trial loop on `plant`
/// from the scenario's u_0.
///
/// # Errors
/// A design failure ([`Stage::Design`]).
pub fn learn(
    scenario: &Scenario,
    (stop, schedule): (&StopRules, ilc_laws::GainSchedule),
    (method, shared): (&dyn Learn, Option<&SharedDesign>),
    plant: &mut dyn Plant,
    observe: Observe<'_>,
) -> Result<Finished, Failure> {
    let started = Instant::now();
    let design_failed = |e: LawError| Failure {
        stage: Stage::Design,
        reason: format!("design: {e}"),
        setup: started.elapsed().as_secs_f64(),
    };
    let Designed { law, extras } = match shared.and_then(SharedDesign::copy) {
        Some(copy) => copy,
        None => method
            .law(&DesignModel::of(scenario))
            .map_err(design_failed)?,
    };
    let mut law =
        scheduled(law, schedule, scenario.reference.n_outputs()).map_err(design_failed)?;
    let setup = started.elapsed().as_secs_f64();
    let reference = scenario.reference.lifted();
    let u0 = &scenario.initial.u0;
    let outcome = match method.tasks() {
        // θ_0 = 0: trial 0 runs u = Ψ(r_0)·0.
        Some(tasks) => session(scenario, stop).run_tasks(
            law.as_mut(),
            plant,
            &tasks.references,
            &vec![0.0; u0.len()],
            observe,
        ),
        None => session(scenario, stop).run_observed(law.as_mut(), plant, reference, u0, observe),
    }
    .map_err(|e| Failure {
        stage: Stage::Trial,
        reason: e.to_string(),
        setup,
    })?;
    Ok(finished(outcome, setup, extras, law.as_ref()))
}

/// One design shared by runs of a law on plants that differ only in their noise (the Monte
/// Carlo streams): each run starts from a copy of the designed law instead of designing it
/// again (norm-optimal's Cholesky factor once instead of once per stream).
pub struct SharedDesign {
    law: std::sync::Mutex<Box<dyn LearningLaw>>,
    extras: serde_json::Map<String, serde_json::Value>,
}

impl SharedDesign {
    /// The law of `method` designed once on `scenario`'s model; None where the law cannot
    /// be copied ([`LearningLaw::clone_law`]) or its design fails (each run then designs,
    /// and reports the failure, itself).
    pub fn of(scenario: &Scenario, method: &dyn Learn) -> Option<Self> {
        let Designed { law, extras } = method.law(&DesignModel::of(scenario)).ok()?;
        law.clone_law()?;
        Some(Self {
            law: std::sync::Mutex::new(law),
            extras,
        })
    }
    /// A fresh copy of the designed law, with its design's numbers.
    fn copy(&self) -> Option<Designed> {
        let law = self.law.lock().ok()?.clone_law()?;
        Some(Designed {
            law,
            extras: self.extras.clone(),
        })
    }
}

/// `law` with its steps scaled by `schedule` (the law itself when it is constant, so that a
/// constant schedule changes nothing, bit for bit); `channels` outputs per step.
///
/// # Errors
/// A schedule out of range.
pub fn scheduled(
    law: Box<dyn LearningLaw>,
    schedule: ilc_laws::GainSchedule,
    channels: usize,
) -> Result<Box<dyn LearningLaw>, LawError> {
    if schedule.is_constant() {
        Ok(law)
    } else {
        Ok(Box::new(
            ilc_laws::Scheduled::new(law, schedule)?.channels(channels),
        ))
    }
}

/// The trial loop of a learning run on `scenario`: on a nonlinear plant every iteration's
/// trajectory is kept, where that is at most [`EVERY_SNAPSHOT_MAX`] numbers (its x-y figure
/// shows them all).
pub fn session(scenario: &Scenario, stop: &StopRules) -> TrialLoop {
    let per_trial = scenario.nominal.n_inputs() + scenario.nominal.n_outputs();
    let every = scenario.nonlinear.is_some()
        && per_trial.saturating_mul(stop.max_iterations.saturating_add(1)) <= EVERY_SNAPSHOT_MAX;
    TrialLoop::new(*stop)
        .keep_every_snapshot(every)
        .guard(scenario.guard().clone())
        .points(scenario.reference.selection().map(|s| s.rows().to_vec()))
}

/// A learning run's result from its loop's outcome: the design's numbers, then the law's
/// own records.
pub fn finished(
    outcome: ilc_laws::Outcome,
    setup: f64,
    mut extras: serde_json::Map<String, serde_json::Value>,
    law: &dyn LearningLaw,
) -> Finished {
    extras.extend(law.report());
    let (status, trace) = Trace::from_outcome(outcome);
    Finished {
        status: RunStatus::Law(status),
        trace,
        setup,
        extras,
    }
}

/// The law's own range check of its parameters ([`ilc_laws::Checked`], the one place they
/// are checked), located at the run's keys: `what` is the key; an entry of a per-channel key
/// is `key[i]` when the config wrote a list there.
///
/// # Errors
/// The law's refusal, at its key under `path`.
pub fn checked<P: ilc_laws::Checked>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    params: P,
) -> Result<P, ConfigError> {
    match params.check() {
        Ok(()) => Ok(params),
        Err(LawError::InvalidParameter {
            what,
            expected,
            value,
        }) => Err(ctx.err(&path.key(what), format!("must be {expected}, got {value}"))),
        Err(LawError::InvalidEntry {
            what,
            index,
            expected,
            value,
        }) => {
            // The entry's own span exists only where the config wrote a list.
            let (key, entry) = (path.key(what), path.key(what).index(index));
            let at = if ctx.source.span_of(&entry) != ctx.source.span_of(&key) {
                entry
            } else {
                key
            };
            Err(ctx.err(&at, format!("must be {expected}, got {value}")))
        }
        Err(other) => Err(ctx.err(path, other.to_string())),
    }
}

/// A weight that must be a multiple of I (a number; its range is the law's
/// [`ilc_laws::Checked`]), or `default` when absent.
///
/// # Errors
/// A list.
pub fn scalar_weight(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    w: Option<&ilc_mpc::Weight>,
    default: f64,
) -> Result<f64, ConfigError> {
    match w {
        None => Ok(default),
        Some(ilc_mpc::Weight::Scalar(v)) => Ok(*v),
        Some(ilc_mpc::Weight::Diagonal(_)) => {
            Err(ctx.err(path, "must be a number (a multiple of I)"))
        }
    }
}
