//! From a validated [`ScenarioSpec`] to the objects a run needs: the discrete nominal model
//! and actual plant, the sampled reference, the initial input u_0 and the contraction
//! certificate.
use crate::noise::{NoiseSpec, NoisyTrials, PlantAt, Stream};
use crate::plants::PlantModel;
use crate::references::ReferenceModel;
use crate::source::KeyPath;
use anyhow::Result;
use ilc_laws::{Guard, Nominal, Plant, PlantError, Saturating, SimulatedPlant};
use ilc_model::nonlinear::{NonlinearModel, NonlinearPlant};
use ilc_model::{
    contraction, Contraction, DenseLifted, ModelError, Reference, StateSpace, TimeDomain, Waypoint,
};
use ilc_opt::Collocation;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::Arc;
use std::time::Instant;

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
    /// The same input per channel at every sample.
    Constant(Vec<f64>),
    /// A learned feedforward u = Ψ(r) θ on this scenario's reference.
    Feedforward {
        /// θ and its basis definition.
        learned: ilc_laws::Feedforward,
        /// The file it was read from.
        path: std::path::PathBuf,
    },
}

/// `signal = "input" | "reference"`: where the learned signal a enters a feedback plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    /// At the process input: y = G_r r + G_u a.
    #[default]
    Input,
    /// At the loop's reference: y = G_r (r + a).
    Reference,
}

/// The fixed part d of y = G a + d of a feedback plant: the loop's response to its
/// reference r(0..N−1) from the zero state (the response to x_0 is the lifted model's own).
#[derive(Debug, Clone)]
pub struct Offsets {
    /// On the nominal loop.
    pub nominal: Vec<f64>,
    /// On the actual loop.
    pub actual: Vec<f64>,
}

/// The reference channels G_r of feedback plants (the scenario's own models are G_u).
#[derive(Debug, Clone)]
pub struct Loops {
    /// G_r of the nominal loop, discrete.
    pub nominal_r: StateSpace,
    /// G_r of the actual loop, discrete.
    pub actual_r: StateSpace,
    /// r(0..N−1), time-major: what feeds the loops.
    pub reference_input: Vec<f64>,
}

/// The discrete nonlinear models of a nonlinear plant kind (e.g. `unicycle`).
#[derive(Debug, Clone)]
pub struct NonlinearPair {
    /// The nominal model the laws linearize.
    pub nominal: Arc<dyn NonlinearModel>,
    /// The actual plant the trials run on.
    pub actual: Arc<dyn NonlinearModel>,
}

/// Everything of a config that the runs share: sampling, plants, reference, u_0.
#[derive(Debug, Clone)]
pub struct ScenarioSpec {
    /// Sample time.
    pub dt: f64,
    /// Trial length N.
    pub steps: usize,
    /// Nominal model.
    pub nominal: Arc<dyn PlantModel>,
    /// Actual plant.
    pub actual: Arc<dyn PlantModel>,
    /// x_0 (None = 0).
    pub initial_state: Option<Vec<f64>>,
    /// Reference.
    pub reference: Arc<dyn ReferenceModel>,
    /// Initial input.
    pub initial_input: InitialInputSpec,
    /// `[noise]` and `[disturbance]` on the actual plant (None: an ideal machine).
    pub noise: Option<Arc<NoiseSpec>>,
    /// `[guard]`: the machine's guards.
    pub guard: crate::guard::GuardSpec,
    /// `[uncertainty]`: the set of plants the robust verdicts of `ilc check` cover.
    pub uncertainty: Option<Arc<crate::uncertainty::UncertaintySpec>>,
    /// `[identification]`: trials before learning and the model identified from them, for
    /// the runs with `design = "identified"`.
    pub identification: Option<Arc<crate::identify::spec::IdentificationSpec>>,
}

/// Why a scenario could not be built: the config key at fault and what happened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenarioError {
    /// The key, e.g. `initial_input`.
    pub key: KeyPath,
    /// What happened, with its causes.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

impl std::error::Error for ScenarioError {}

/// An error and its sources, `a: b: c` (as anyhow's `{:#}`).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !s.ends_with(&text) {
            s.push_str(": ");
            s.push_str(&text);
        }
        cause = c.source();
    }
    s
}

fn at<E: std::error::Error>(key: &str, what: &'static str) -> impl FnOnce(E) -> ScenarioError {
    let key = KeyPath::parse(key).unwrap_or_default();
    move |e| ScenarioError {
        key,
        message: if what.is_empty() {
            chain(&e)
        } else {
            format!("{what}: {}", chain(&e))
        },
    }
}
/// The largest dense lifted G built (rows or columns): beyond it, the laws and certificates
/// that need G are refused with a message instead of allocating N² memory.
pub const DENSE_MAX: usize = 40_000;

/// Whether the dense lifted G of `nominal` may be built (at most [`DENSE_MAX`] rows and
/// columns).
///
/// # Errors
/// A message naming the size and the matrix-free alternatives.
pub fn dense_allowed(nominal: &Nominal) -> Result<()> {
    let rows = nominal.n_outputs();
    let cols = nominal.n_inputs();
    if rows.max(cols) <= DENSE_MAX {
        return Ok(());
    }
    anyhow::bail!(
        "needs the dense lifted G ({rows}×{cols}, {:.1} GB), more than {DENSE_MAX} rows or columns; at this N use a matrix-free law (gradient, filter, or qp with solver = \"recursion\")",
        (rows as f64) * (cols as f64) * 8e-9
    )
}

/// What the initial input is and how well it does before any learning.
#[derive(Debug, Clone, Serialize)]
pub struct InitialInput {
    /// `zero` or `collocation`.
    pub kind: &'static str,
    /// Σ u_kᵀ u_k (collocation: the QP's objective).
    pub objective: f64,
    /// max |u|∞.
    pub max_abs_input: f64,
    /// Largest waypoint miss on the nominal model, re-simulated (collocation only).
    pub waypoint_error: Option<f64>,
    /// |x_N − x_f|∞ on the nominal model (collocation with a final state).
    pub terminal_error: Option<f64>,
    /// QP status (collocation only).
    pub status: Option<String>,
    /// ‖y_ref − y(u_0)‖₂ on the nominal model.
    pub error_nominal: f64,
    /// ‖y_ref − y(u_0)‖₂ on the actual plant.
    pub error_actual: f64,
    /// Wall time to compute u_0, seconds.
    pub seconds: f64,
    /// u_0, time-major.
    #[serde(skip)]
    pub u0: Vec<f64>,
    /// y(u_0) on the nominal model.
    #[serde(skip)]
    pub y_nominal: Vec<f64>,
}

/// Everything built from a config that the runs share.
#[derive(Debug)]
pub struct Scenario {
    /// What it was built from.
    pub spec: ScenarioSpec,
    /// Discrete nominal model. For a nonlinear plant: its Jacobian model at (x_0, u_0's
    /// first sample), which fixes the dimensions and the output window and nothing else —
    /// the methods that accept nonlinear plants linearize [`Scenario::nonlinear`] instead.
    pub nominal_model: StateSpace,
    /// Discrete actual plant (nonlinear: as `nominal_model`).
    pub actual_model: StateSpace,
    /// The nonlinear models, for nonlinear plant kinds.
    pub nonlinear: Option<NonlinearPair>,
    /// x_0.
    pub x0: Vec<f64>,
    /// The actual plant's x_0: `x0`, or zeros of its own length when it has states the
    /// nominal model lacks (an actuator lag; the schema allows that only from rest).
    pub actual_x0: Vec<f64>,
    /// The lifted nominal model (dense G built on first use).
    pub nominal: Nominal,
    /// The guard of every learning run's loop ([`Scenario::guard`]).
    guard: Guard,
    /// The sampled reference.
    pub reference: Reference,
    /// u_0 and its errors.
    pub initial: InitialInput,
    /// d = G_r r of feedback plants (None: no loop).
    pub offsets: Option<Offsets>,
    /// The reference channels of feedback plants.
    pub loops: Option<Loops>,
    /// `--exact-certificates`: the contraction certificate by dense SVDs at any size.
    pub exact_certificates: bool,
    /// The noise stream this view's trials draw from (set per Monte Carlo seed by
    /// [`Scenario::with_stream`]; None: the noise-free plant).
    pub stream: Option<Stream>,
    /// The model identified by `[identification]`'s trials, once a run asks for it (shared
    /// by the scenario's views).
    identified: Arc<std::sync::OnceLock<Result<Arc<IdentifiedDesign>, String>>>,
}

/// What `[identification]` found.
pub type IdentifiedDesign = crate::identify::spec::IdentifiedDesign;

/// How a contraction certificate was computed (`summary.json`: `contraction.accuracy`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Accuracy {
    /// `dense_svd` (full SVDs and eigenvalues of the lifted matrices), `proportional` (G_a =
    /// g·G_n detected: the norm is |1 − g| exactly, σ by a dense SVD) or `lanczos` (matrix-free
    /// Golub–Kahan–Lanczos on G, G⁻¹ and I − G_a G_n⁻¹; the spectral radius exactly from the
    /// first Markov parameters).
    pub method: &'static str,
    /// The relative accuracy each Lanczos value was converged to (0 for the dense methods:
    /// round-off).
    pub relative_tolerance: f64,
    /// Lanczos steps over the three values (0 for the dense methods).
    pub iterations: usize,
    /// Whether every Lanczos value reached the tolerance.
    pub converged: bool,
}

/// Certificates of at most this many lifted rows are computed densely by default (the seed's
/// N·p = 400 among them); larger ones by Lanczos.
pub const EXACT_MAX: usize = 400;

/// `ilc check` probes each run's law and builds its iteration operator densely up to this
/// many lifted rows (N·m + N·p updates, one N³ product and SVD per plant of the set).
pub const PROBE_MAX: usize = 1000;

/// Splits a discrete model with `k` leading reference inputs into (G_u, G_r).
pub(crate) fn split(
    full: StateSpace,
    k: usize,
) -> Result<(StateSpace, Option<StateSpace>), ModelError> {
    if k == 0 {
        return Ok((full, None));
    }
    let m = full.n_inputs();
    Ok((full.input_columns(k..m)?, Some(full.input_columns(0..k)?)))
}

/// ‖r − y‖₂.
pub fn error_norm(reference: &[f64], y: &[f64]) -> f64 {
    reference
        .iter()
        .zip(y)
        .map(|(r, y)| (r - y) * (r - y))
        .sum::<f64>()
        .sqrt()
}

impl Scenario {
    /// Builds the models, the reference and u_0 (solving the collocation QP if asked).
    ///
    /// # Errors
    /// With context naming the config key at fault (`plant.nominal`, `reference`,
    /// `initial_input`).
    pub fn build(spec: ScenarioSpec) -> Result<Self, ScenarioError> {
        let nonlinear = nonlinear_pair(&spec)?;
        let (nominal_model, nominal_r, actual_model, actual_r, x0) = match &nonlinear {
            Some(pair) => {
                let x0 = spec
                    .initial_state
                    .clone()
                    .unwrap_or_else(|| vec![0.0; spec.nominal.dims().0]);
                let first = match &spec.initial_input {
                    InitialInputSpec::Constant(v) => v.clone(),
                    InitialInputSpec::Zero | InitialInputSpec::Feedforward { .. } => {
                        vec![0.0; spec.nominal.dims().1]
                    }
                    InitialInputSpec::Collocation { .. } => {
                        return Err(ScenarioError {
                            key: KeyPath::parse("initial_input.kind").unwrap_or_default(),
                            message: "direct collocation needs a linear nominal model".into(),
                        })
                    }
                };
                (
                    jacobian_model(pair.nominal.as_ref(), &x0, &first)
                        .map_err(at("plant.nominal", "linearizing at x_0"))?,
                    None,
                    jacobian_model(pair.actual.as_ref(), &x0, &first)
                        .map_err(at("plant.actual", "linearizing at x_0"))?,
                    None,
                    x0,
                )
            }
            None => {
                let (nominal_model, nominal_r) = spec
                    .nominal
                    .discrete(spec.dt)
                    .and_then(|m| split(m, spec.nominal.reference_inputs()))
                    .map_err(at("plant.nominal", ""))?;
                let (actual_model, actual_r) = spec
                    .actual
                    .discrete(spec.dt)
                    .and_then(|m| split(m, spec.actual.reference_inputs()))
                    .map_err(at("plant.actual", ""))?;
                let x0 = spec
                    .initial_state
                    .clone()
                    .unwrap_or_else(|| vec![0.0; nominal_model.n_states()]);
                (nominal_model, nominal_r, actual_model, actual_r, x0)
            }
        };
        let n = spec.steps;
        let nominal = Nominal::new(nominal_model.clone(), n, x0.clone())
            .map_err(at("plant.nominal", "lifting the nominal model"))?;
        let window = nominal.window();
        let reference = spec
            .reference
            .build(spec.dt, window, nominal_model.n_outputs())
            .map_err(at("reference", ""))?;
        let (loops, offsets) = match (nominal_r, actual_r) {
            (Some(nominal_r), Some(actual_r)) => {
                let (loops, offsets) =
                    loop_offsets(&spec, &nominal_model, nominal_r, actual_r, &reference, &x0)?;
                (Some(loops), Some(offsets))
            }
            _ => (None, None),
        };
        let started = Instant::now();
        let m = nominal_model.n_inputs();
        let mut initial = match &spec.initial_input {
            InitialInputSpec::Constant(value) => InitialInput {
                kind: "constant",
                objective: 0.0,
                max_abs_input: value.iter().fold(0.0, |a: f64, v| a.max(v.abs())),
                waypoint_error: None,
                terminal_error: None,
                status: None,
                error_nominal: 0.0,
                error_actual: 0.0,
                seconds: 0.0,
                u0: (0..n * m).map(|i| value[i % m]).collect(),
                y_nominal: Vec::new(),
            },
            InitialInputSpec::Feedforward { learned, path } => {
                let u0 = learned
                    .spec
                    .matrix(reference.lifted(), &[])
                    .and_then(|psi| learned.spec.input(&psi, &learned.theta))
                    .map_err(|e| ScenarioError {
                        key: KeyPath::parse("initial_input.path").unwrap_or_default(),
                        message: format!("{}: {e}", path.display()),
                    })?;
                InitialInput {
                    kind: "feedforward",
                    objective: u0.iter().map(|u| u * u).sum(),
                    max_abs_input: u0.iter().fold(0.0, |a: f64, v| a.max(v.abs())),
                    waypoint_error: None,
                    terminal_error: None,
                    status: None,
                    error_nominal: 0.0,
                    error_actual: 0.0,
                    seconds: 0.0,
                    u0,
                    y_nominal: Vec::new(),
                }
            }
            InitialInputSpec::Zero => InitialInput {
                kind: "zero",
                objective: 0.0,
                max_abs_input: 0.0,
                waypoint_error: None,
                terminal_error: None,
                status: None,
                error_nominal: 0.0,
                error_actual: 0.0,
                seconds: 0.0,
                u0: vec![0.0; n * m],
                y_nominal: Vec::new(),
            },
            InitialInputSpec::Collocation {
                u_max,
                final_state,
                waypoints,
            } => {
                let mut dc = Collocation::new(&nominal_model, n)
                    .initial_state(x0.clone())
                    .waypoints(waypoints.clone());
                if let Some(xf) = final_state {
                    dc = dc.terminal_state(xf.clone());
                }
                if let Some(u) = u_max {
                    dc = dc.input_bound(*u);
                }
                let sol = dc
                    .solve()
                    .map_err(at("initial_input", "direct collocation"))?;
                InitialInput {
                    kind: "collocation",
                    objective: sol.objective,
                    max_abs_input: sol.max_abs_input,
                    waypoint_error: Some(sol.max_waypoint_error),
                    terminal_error: sol.terminal_error,
                    status: Some(format!("{:?}", sol.status)),
                    error_nominal: 0.0,
                    error_actual: 0.0,
                    seconds: 0.0,
                    u0: sol.inputs,
                    y_nominal: Vec::new(),
                }
            }
        };
        initial.seconds = started.elapsed().as_secs_f64();
        let y_ref = reference.lifted();
        let mut y = vec![0.0; y_ref.len()];
        let simulate = |model: &StateSpace, key: &str, y: &mut [f64]| {
            let (limit, offset, nl) = if key == "plant.actual" {
                (
                    spec.actual.input_limit(),
                    offsets.as_ref().map(|o| o.actual.clone()),
                    nonlinear.as_ref().map(|p| &p.actual),
                )
            } else {
                (
                    spec.nominal.input_limit(),
                    offsets.as_ref().map(|o| o.nominal.clone()),
                    nonlinear.as_ref().map(|p| &p.nominal),
                )
            };
            let x0 = if model.n_states() == x0.len() {
                x0.clone()
            } else {
                vec![0.0; model.n_states()]
            };
            plant(model, nl, limit, offset, n, &x0)
                .map_err(PlantError::from)
                .and_then(|mut p| p.run(&initial.u0, y))
                .map_err(at(key, "simulating u_0"))
        };
        simulate(&nominal_model, "plant.nominal", &mut y)?;
        initial.error_nominal = reference.error_norm(&y);
        initial.y_nominal = y.clone();
        simulate(&actual_model, "plant.actual", &mut y)?;
        initial.error_actual = reference.error_norm(&y);
        if initial.kind == "zero" {
            initial.objective = 0.0;
            initial.max_abs_input = 0.0;
        }
        let actual_x0 = if actual_model.n_states() == x0.len() {
            x0.clone()
        } else {
            vec![0.0; actual_model.n_states()]
        };
        let mut built = Self {
            guard: Guard::default(),
            spec,
            nominal_model,
            actual_model,
            nonlinear,
            x0,
            actual_x0,
            nominal,
            reference,
            initial,
            offsets,
            loops,
            exact_certificates: false,
            stream: None,
            identified: Arc::default(),
        };
        built.guard_with(false)?;
        Ok(built)
    }

    /// The scenario of a run whose learned signal enters at `signal`: None for the input
    /// (this one, whose models are G_u), or one whose models are the loops' G_r for the
    /// reference (d = G_r r is the same for both).
    ///
    /// # Errors
    /// `signal = "reference"` without a loop (refused when the config is read), or a G_r
    /// whose relative degree differs from G_u's.
    pub fn for_signal(&self, signal: Signal) -> Result<Option<Scenario>, ScenarioError> {
        if signal == Signal::Input {
            return Ok(None);
        }
        let loops = self.loops.as_ref().ok_or_else(|| ScenarioError {
            key: KeyPath::parse("plant").unwrap_or_default(),
            message: "`signal = \"reference\"` needs a feedback plant".into(),
        })?;
        let nominal = Nominal::new(loops.nominal_r.clone(), self.spec.steps, self.x0.clone())
            .map_err(at("plant.nominal", "lifting the nominal loop's G_r"))?;
        if nominal.window() != self.nominal.window() {
            return Err(ScenarioError {
                key: KeyPath::parse("plant.nominal").unwrap_or_default(),
                message: "G_r and G_u of the loop have different relative degrees".into(),
            });
        }
        Ok(Some(Scenario {
            spec: self.spec.clone(),
            nominal_model: loops.nominal_r.clone(),
            actual_model: loops.actual_r.clone(),
            nonlinear: self.nonlinear.clone(),
            x0: self.x0.clone(),
            actual_x0: self.actual_x0.clone(),
            nominal,
            reference: self.reference.clone(),
            initial: self.initial.clone(),
            offsets: self.offsets.clone(),
            loops: self.loops.clone(),
            exact_certificates: self.exact_certificates,
            // The learned signal enters the loop's reference, not the actuator: the actuator's
            // limit does not bound it (the divergence rule still watches the error).
            guard: Guard {
                input_limit: None,
                ..self.guard.clone()
            },
            stream: self.stream.clone(),
            identified: self.identified.clone(),
        }))
    }

    /// The guard of every learning run's loop: off in `ilc run` unless `[guard] enabled =
    /// true`; [`Scenario::on_machine`] turns it on by default (`ilc learn`).
    pub fn guard(&self) -> &Guard {
        &self.guard
    }

    /// The scenario of a machine (`ilc learn`): its guard is on unless `[guard] enabled =
    /// false`.
    ///
    /// # Errors
    /// A u_0 beyond the machine's `input_limit` (at `initial_input`).
    pub fn on_machine(&mut self) -> Result<(), ScenarioError> {
        self.guard_with(true)
    }

    fn guard_with(&mut self, by_default: bool) -> Result<(), ScenarioError> {
        let guard = self.spec.guard.resolve(by_default, self.input_limit());
        let m = self.nominal_model.n_inputs().max(1);
        guard
            .check_initial(&self.initial.u0, m)
            .map_err(|e| ScenarioError {
                key: KeyPath::parse("initial_input").unwrap_or_default(),
                message: format!(
                    "{e}: with the machine's guard on, u_0 must be within [plant.actual] input_limit (lower u_max of a collocation u_0, or turn the guard off with [guard] enabled = false)"
                ),
            })?;
        self.guard = guard;
        Ok(())
    }

    /// The actual plant a trial runs on: the simulated actual model (with a loop's response to
    /// the reference added), behind its actuator's `input_limit` if it has one.
    ///
    /// # Errors
    /// If the model cannot be lifted or the limit does not fit its inputs.
    pub fn actual_plant(&self) -> Result<Box<dyn Plant>, ModelError> {
        let mut at = self.plant_at();
        let plant = at(&self.actual_x0)?;
        Ok(match &self.stream {
            None => plant,
            Some(stream) => Box::new(NoisyTrials::new(
                stream.clone(),
                plant,
                at,
                &self.actual_x0,
                self.reference.lifted(),
            )),
        })
    }

    /// The noise-free actual plant from a given initial state.
    fn plant_at(&self) -> PlantAt {
        let model = self.actual_model.clone();
        let nonlinear = self.nonlinear.as_ref().map(|p| p.actual.clone());
        let limit = self.spec.actual.input_limit().map(<[f64]>::to_vec);
        let offset = self.offsets.as_ref().map(|o| o.actual.clone());
        let n = self.spec.steps;
        Box::new(move |x0: &[f64]| {
            plant(
                &model,
                nonlinear.as_ref(),
                limit.as_deref(),
                offset.clone(),
                n,
                x0,
            )
        })
    }

    /// This scenario with its trials drawing from `stream` (one Monte Carlo seed of a run).
    /// The lifted nominal model is rebuilt lazily; the rest is shared or copied.
    ///
    /// # Errors
    /// If the nominal model cannot be lifted (it could when this scenario was built).
    pub fn with_stream(&self, stream: Stream) -> Result<Scenario, ScenarioError> {
        Ok(Scenario {
            spec: self.spec.clone(),
            nominal_model: self.nominal_model.clone(),
            actual_model: self.actual_model.clone(),
            nonlinear: self.nonlinear.clone(),
            x0: self.x0.clone(),
            actual_x0: self.actual_x0.clone(),
            nominal: Nominal::new(self.nominal_model.clone(), self.spec.steps, self.x0.clone())
                .map_err(at("plant.nominal", "lifting the nominal model"))?,
            reference: self.reference.clone(),
            initial: self.initial.clone(),
            offsets: self.offsets.clone(),
            loops: self.loops.clone(),
            exact_certificates: self.exact_certificates,
            guard: self.guard.clone(),
            stream: Some(stream),
            identified: self.identified.clone(),
        })
    }

    /// The model `[identification]`'s trials identify (run once, on first use).
    ///
    /// # Errors
    /// No `[identification]`, or why its trials determined no model.
    pub fn identified(&self) -> Result<Arc<IdentifiedDesign>, String> {
        let spec = self
            .spec
            .identification
            .as_ref()
            .ok_or("`design = \"identified\"` needs an [identification] table")?;
        self.identified
            .get_or_init(|| crate::identify::spec::identify_on(self, spec).map(Arc::new))
            .clone()
    }

    /// This scenario with `design`'s model as the nominal one: what a run with `design =
    /// "identified"` designs on (from rest: an identified model's states are not the config's;
    /// an estimated free response is not part of its lifted model).
    ///
    /// # Errors
    /// An identified model whose output window differs from the scenario's.
    pub fn with_identified(&self, design: &IdentifiedDesign) -> Result<Scenario, ScenarioError> {
        let key = || KeyPath::parse("identification").unwrap_or_default();
        let model = design.model.clone();
        let x0 = vec![0.0; model.n_states()];
        let nominal = Nominal::new(model.clone(), self.spec.steps, x0.clone())
            .map_err(at("identification", "lifting the identified model"))?;
        if nominal.window() != self.nominal.window() {
            return Err(ScenarioError {
                key: key(),
                message: format!(
                    "the identified model's first output step is {}, the window's {}: its first Markov block is (numerically) zero",
                    nominal.window().first_step(),
                    self.nominal.window().first_step()
                ),
            });
        }
        Ok(Scenario {
            spec: self.spec.clone(),
            nominal_model: model,
            actual_model: self.actual_model.clone(),
            nonlinear: None,
            x0,
            actual_x0: self.actual_x0.clone(),
            nominal,
            reference: self.reference.clone(),
            initial: self.initial.clone(),
            offsets: self.offsets.clone(),
            loops: self.loops.clone(),
            exact_certificates: self.exact_certificates,
            guard: self.guard.clone(),
            stream: self.stream.clone(),
            identified: self.identified.clone(),
        })
    }

    /// The actual plant's `input_limit` per input channel (expanded to every channel).
    pub fn input_limit(&self) -> Option<Vec<f64>> {
        let l = self.spec.actual.input_limit()?;
        let m = self.actual_model.n_inputs();
        Some((0..m).map(|c| l[c % l.len()]).collect())
    }

    /// Whether the dense lifted G (N·p × N·m) is small enough to build: at most
    /// [`DENSE_MAX`] rows and columns.
    ///
    /// # Errors
    /// A message naming the size and the matrix-free alternatives.
    pub fn dense_allowed(&self) -> Result<()> {
        dense_allowed(&self.nominal)
    }

    /// Whether `ilc check` builds the runs' dense lifted operators: up to [`PROBE_MAX`]
    /// lifted rows and columns, or at any size with `--exact-certificates`.
    pub fn certify_densely(&self) -> bool {
        self.exact_certificates
            || self.nominal.n_outputs().max(self.nominal.n_inputs()) <= PROBE_MAX
    }

    /// The lifted actual plant (dense; for certificates and figures).
    ///
    /// # Errors
    /// If lifting fails or G is too large ([`Scenario::dense_allowed`]).
    pub fn actual_dense(&self) -> Result<DenseLifted> {
        self.dense_allowed()?;
        Ok(DenseLifted::new(
            &self.actual_model,
            self.spec.steps,
            &self.actual_x0,
        )?)
    }

    /// The scalar g with G_actual = g·G_nominal, if the two lifted matrices are proportional
    /// (as for the seed's velocity-gain mismatch).
    ///
    /// Decided on the Markov parameters h_0..h_{N+r−1} (the entries of the block Toeplitz G),
    /// O(N·n²), without building either lifted matrix.
    pub fn proportional_gain(&self) -> Option<f64> {
        if self.nonlinear.is_some() {
            return None;
        }
        let count = self.spec.steps + self.nominal.window().relative_degree + 1;
        let stack = |sys: &StateSpace| -> Option<faer::Mat<f64>> {
            let h = sys.markov_parameters(count).ok()?;
            let (p, m) = (sys.n_outputs(), sys.n_inputs());
            Some(faer::Mat::from_fn(count * p, m, |i, j| {
                h[i / p][(i % p, j)]
            }))
        };
        let (ha, hn) = (stack(&self.actual_model)?, stack(&self.nominal_model)?);
        proportional(ha.as_ref(), hn.as_ref())
    }

    /// ‖I − G_actual G_nominal⁻¹‖₂ and its spectral radius.
    ///
    /// # Errors
    /// When G_nominal is singular or not square.
    ///
    /// When G_actual = g·G_nominal exactly (the seed's velocity-gain mismatch), the matrix is
    /// (1 − g)·I and both numbers are |1 − g|; only the singular values of G_nominal are
    /// computed then (of its scalar factor when G = G_s ⊗ I_p). Otherwise the general
    /// dense computation runs.
    pub fn contraction(&self) -> Result<Contraction> {
        self.certificate().map(|(c, _)| c)
    }

    /// The contraction certificate with how it was computed: densely up to [`EXACT_MAX`]
    /// lifted rows or with `--exact-certificates`, else matrix-free by Lanczos to a relative
    /// 1e-10 (O(k·N·n²) for k steps, no N² memory: it runs at N = 10⁵).
    ///
    /// # Errors
    /// As [`Scenario::contraction`].
    pub fn certificate(&self) -> Result<(Contraction, Accuracy)> {
        if self.nonlinear.is_some() {
            anyhow::bail!("the plant is nonlinear: there is no constant lifted G, so no global certificate (Newton and norm-optimal ILC linearize along every trial; their convergence is local)");
        }
        if self.exact_certificates || self.nominal.n_outputs() <= EXACT_MAX {
            return self.dense_contraction();
        }
        self.lanczos_contraction()
    }

    /// The certificate by Lanczos at any size (what [`Scenario::certificate`] does beyond
    /// [`EXACT_MAX`]), e.g. to compare it with the dense one.
    ///
    /// # Errors
    /// As [`Scenario::contraction`].
    pub fn lanczos_contraction(&self) -> Result<(Contraction, Accuracy)> {
        use ilc_model::spectral::{largest_singular_value, Lanczos};
        use ilc_model::{LiftedOperator, StateSpaceLifted};
        use std::cell::RefCell;
        let n = self.spec.steps;
        // Each model from rest in its own states (an actual plant may have more).
        let zeros = |sys: &StateSpace| vec![0.0; sys.n_states()];
        let gn = StateSpaceLifted::new(&self.nominal_model, n, &zeros(&self.nominal_model))?;
        let ga = StateSpaceLifted::new(&self.actual_model, n, &zeros(&self.actual_model))?;
        let (rows, cols) = (gn.n_outputs(), gn.n_inputs());
        if rows != cols {
            anyhow::bail!("the contraction needs a square G ({rows}×{cols})");
        }
        let inv = RefCell::new(ilc_laws::inverse::InverseOperator::new(
            &self.nominal_model,
            n,
        )?);
        let settings = Lanczos::default();
        // A product that fails (it cannot: the sizes are right by construction) poisons the
        // vector, which Lanczos reports as non-finite.
        let poison = |r: Result<(), ilc_model::ModelError>, y: &mut [f64]| {
            if r.is_err() {
                y.fill(f64::NAN);
            }
        };
        let sigma_max = largest_singular_value(
            rows,
            cols,
            &mut |x, y| poison(gn.apply(x, y), y),
            &mut |x, y| poison(gn.apply_transpose(x, y), y),
            &settings,
        )?;
        let inverse = largest_singular_value(
            rows,
            cols,
            &mut |x, y| inv.borrow_mut().solve(x, y),
            &mut |x, y| inv.borrow_mut().solve_transpose(x, y),
            &settings,
        )?;
        let tmp = RefCell::new(vec![0.0; rows]);
        let norm = largest_singular_value(
            rows,
            cols,
            &mut |x, y| {
                let mut t = tmp.borrow_mut();
                inv.borrow_mut().solve(x, &mut t);
                poison(ga.apply(&t, y), y);
                y.iter_mut().zip(x).for_each(|(y, x)| *y = x - *y);
            },
            &mut |x, y| {
                let mut t = tmp.borrow_mut();
                poison(ga.apply_transpose(x, &mut t), &mut t);
                inv.borrow_mut().solve_transpose(&t, y);
                y.iter_mut().zip(x).for_each(|(y, x)| *y = x - *y);
            },
            &settings,
        )?;
        let estimates = [sigma_max, inverse, norm];
        Ok((
            Contraction {
                norm: norm.value,
                spectral_radius: first_block_radius(&self.actual_model, &self.nominal_model)?,
                sigma_min: 1.0 / inverse.value,
                sigma_max: sigma_max.value,
            },
            Accuracy {
                method: "lanczos",
                relative_tolerance: settings.tolerance,
                iterations: estimates.iter().map(|e| e.iterations).sum(),
                converged: estimates.iter().all(|e| e.converged),
            },
        ))
    }

    /// The certificate by dense SVDs (the proportional shortcut included), where G fits.
    ///
    /// # Errors
    /// As [`Scenario::contraction`].
    pub fn dense_contraction(&self) -> Result<(Contraction, Accuracy)> {
        let dense = |method| Accuracy {
            method,
            relative_tolerance: 0.0,
            iterations: 0,
            converged: true,
        };
        self.dense_allowed()?;
        let gn = self.nominal.dense()?;
        let ga = self.actual_dense()?;
        if let Some(g) = proportional(ga.matrix(), gn.matrix()) {
            let factor = ilc_laws::riccati::kronecker_identity_factor(gn.matrix());
            let sv = match &factor {
                Some((gs, _)) => gs.singular_values(),
                None => gn.matrix().singular_values(),
            }
            .map_err(|_| anyhow::anyhow!("SVD of G_nominal did not converge"))?;
            let sigma_max = sv.first().copied().unwrap_or(0.0);
            let sigma_min = sv.last().copied().unwrap_or(0.0);
            let n = gn.matrix().nrows();
            if sigma_min > f64::EPSILON * n as f64 * sigma_max {
                return Ok((
                    Contraction {
                        norm: (1.0 - g).abs(),
                        spectral_radius: (1.0 - g).abs(),
                        sigma_min,
                        sigma_max,
                    },
                    dense("proportional"),
                ));
            }
        }
        let mut c = contraction(ga.matrix(), gn.matrix())?;
        // I − G_a G_n⁻¹ is block lower-triangular Toeplitz, far from normal: the eigenvalues of
        // the dense N·p matrix scatter by round-off onto a circle (0.225 instead of the exact
        // 0.088 for configs/general-plant.toml's pair at N = 300). Its diagonal block decides
        // them exactly.
        c.spectral_radius = first_block_radius(&self.actual_model, &self.nominal_model)?;
        Ok((c, dense("dense_svd")))
    }
}

/// ρ(I − h_a h_n⁻¹) with h the first Markov parameters C A^{r−1} B: I − G_a G_n⁻¹ is block
/// lower-triangular Toeplitz with that diagonal block, so its eigenvalues are exactly these.
fn first_block_radius(actual: &StateSpace, nominal: &StateSpace) -> Result<f64> {
    use faer::prelude::*;
    // h_r (D for r = 0, C A^{r−1} B otherwise), the last of the first r + 1 parameters.
    let lead = |sys: &StateSpace| -> Result<faer::Mat<f64>> {
        let r = sys.relative_degree()?;
        sys.markov_parameters(r + 1)?
            .pop()
            .ok_or_else(|| anyhow::anyhow!("no Markov parameter"))
    };
    let (ha, hn) = (lead(actual)?, lead(nominal)?);
    let m = hn.nrows();
    // X = h_a h_n⁻¹ ⇔ h_nᵀ Xᵀ = h_aᵀ.
    let xt = hn.transpose().partial_piv_lu().solve(ha.transpose());
    let mut block = Scale(-1.0) * xt.transpose();
    for i in 0..m {
        block[(i, i)] += 1.0;
    }
    let ev = block
        .eigenvalues()
        .map_err(|_| anyhow::anyhow!("eigenvalues of the first block of I − G_a G_n⁻¹"))?;
    Ok(ev.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// r(0..N−1) of feedback loops (r(0) from the reference kind, else y(0) = C x_0; r(1..N−1)
/// the target) and d = G_r r on both loops.
fn loop_offsets(
    spec: &ScenarioSpec,
    nominal_model: &StateSpace,
    nominal_r: StateSpace,
    actual_r: StateSpace,
    reference: &Reference,
    x0: &[f64],
) -> Result<(Loops, Offsets), ScenarioError> {
    let n = spec.steps;
    let p = nominal_model.n_outputs();
    let window = reference.window();
    if window.first_step() != 1 {
        return Err(ScenarioError {
            key: KeyPath::parse("plant.nominal").unwrap_or_default(),
            message: format!(
                "a feedback loop is supported with relative degree 1 (the reference feeds the loop at samples 0..N−1 and is the target at 1..N); this loop has {}",
                window.first_step()
            ),
        });
    }
    let r0: Vec<f64> = match spec.reference.initial_sample() {
        Some(r0) => r0.to_vec(),
        None => (0..p)
            .map(|i| {
                (0..x0.len())
                    .map(|j| nominal_model.c()[(i, j)] * x0[j])
                    .sum()
            })
            .collect(),
    };
    let target = reference.lifted();
    let mut r_in = r0;
    r_in.extend_from_slice(&target[..(n - 1) * p]);
    let zeros = vec![0.0; nominal_r.n_states()];
    let respond = |g: &StateSpace, key: &str| -> Result<Vec<f64>, ScenarioError> {
        let mut d = vec![0.0; n * p];
        SimulatedPlant::new(g, n, &zeros)
            .map_err(PlantError::from)
            .and_then(|mut plant| {
                if plant.window() != window {
                    return Err(PlantError::trial(
                        "G_r and G_u of the loop have different relative degrees",
                    ));
                }
                plant.run(&r_in, &mut d)
            })
            .map_err(at(key, "the loop's response to the reference"))?;
        Ok(d)
    };
    let offsets = Offsets {
        nominal: respond(&nominal_r, "plant.nominal")?,
        actual: respond(&actual_r, "plant.actual")?,
    };
    Ok((
        Loops {
            nominal_r,
            actual_r,
            reference_input: r_in,
        },
        offsets,
    ))
}

/// The nonlinear models of the scenario's plant kinds (both or neither nonlinear).
fn nonlinear_pair(spec: &ScenarioSpec) -> Result<Option<NonlinearPair>, ScenarioError> {
    match (
        spec.nominal.nonlinear(spec.dt),
        spec.actual.nonlinear(spec.dt),
    ) {
        (None, None) => Ok(None),
        (Some(n), Some(a)) => Ok(Some(NonlinearPair {
            nominal: n.map_err(at("plant.nominal", ""))?,
            actual: a.map_err(at("plant.actual", ""))?,
        })),
        _ => Err(ScenarioError {
            key: KeyPath::parse("plant.actual").unwrap_or_default(),
            message: "the nominal model and the actual plant must both be nonlinear, or neither"
                .into(),
        }),
    }
}

/// The LTI model of a nonlinear plant's first step from `x0` under the input `u`:
/// x⁺ = A x + B u, y = C x with A, B at (x_0, u) and C at x_1.
fn jacobian_model(
    model: &dyn NonlinearModel,
    x0: &[f64],
    u: &[f64],
) -> Result<StateSpace, ModelError> {
    let (n, m, p) = model.dims();
    ilc_model::check_len("x0", x0, n)?;
    ilc_model::check_len("the initial input per step", u, m)?;
    let (mut a, mut b, mut c, mut x1) = (
        vec![0.0; n * n],
        vec![0.0; n * m],
        vec![0.0; p * n],
        vec![0.0; n],
    );
    model.jacobians(x0, u, &mut a, &mut b);
    model.step(x0, u, &mut x1);
    model.output_jacobian(&x1, &mut c);
    let mat = |v: &[f64], r: usize, k: usize| faer::Mat::from_fn(r, k, |i, j| v[i * k + j]);
    StateSpace::new(
        mat(&a, n, n),
        mat(&b, n, m),
        mat(&c, p, n),
        None,
        TimeDomain::Discrete { dt: model.dt() },
    )
}

/// A simulated plant of `model` (or of `nonlinear`, if given), behind `limit` (per channel)
/// if given.
fn plant(
    model: &StateSpace,
    nonlinear: Option<&Arc<dyn NonlinearModel>>,
    limit: Option<&[f64]>,
    offset: Option<Vec<f64>>,
    n_steps: usize,
    x0: &[f64],
) -> Result<Box<dyn Plant>, ModelError> {
    if let Some(f) = nonlinear {
        let sim = NonlinearPlant::new(f.clone(), n_steps, x0)?;
        return Ok(match limit {
            Some(l) => Box::new(Saturating::new(sim, l)?),
            None => Box::new(sim),
        });
    }
    let mut sim = SimulatedPlant::new(model, n_steps, x0)?;
    if let Some(d) = offset {
        sim = sim.with_offset(d)?;
    }
    Ok(match limit {
        Some(l) => Box::new(Saturating::new(sim, l)?),
        None => Box::new(sim),
    })
}

/// The scalar g with `a = g·b` up to round-off (1e-12 of max |a|), if there is one.
pub fn proportional(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) -> Option<f64> {
    if a.nrows() != b.nrows() || a.ncols() != b.ncols() {
        return None;
    }
    let (mut num, mut den, mut scale) = (0.0, 0.0, 0.0_f64);
    for j in 0..b.ncols() {
        for i in 0..b.nrows() {
            num += a[(i, j)] * b[(i, j)];
            den += b[(i, j)] * b[(i, j)];
            scale = scale.max(a[(i, j)].abs()).max(b[(i, j)].abs());
        }
    }
    if !(den > 0.0 && scale.is_finite()) {
        return None;
    }
    let g = num / den;
    for j in 0..b.ncols() {
        for i in 0..b.nrows() {
            if (a[(i, j)] - g * b[(i, j)]).abs() > 1e-12 * scale {
                return None;
            }
        }
    }
    Some(g)
}
