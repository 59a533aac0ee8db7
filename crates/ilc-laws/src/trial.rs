//! The trial loop: run the plant, measure the error, ask the law for the next input, stop.
//!
//! ```
//! use ilc_laws::{Design, InverseParams, Nominal, SimulatedPlant, Status, StopRules, TrialLoop};
//! use ilc_model::{Circle, Discretization, Reference, StateSpace};
//! let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
//! let nominal = Nominal::new(zoh(1.0)?, 100, vec![0.0; 4])?;
//! let mut plant = SimulatedPlant::new(&zoh(0.8)?, 100, &[0.0; 4])?;
//! let reference = Reference::circle(&Circle::seed(), 0.05, nominal.window())?;
//! let mut law = InverseParams::default().design(&nominal)?;
//! let outcome = TrialLoop::new(StopRules::default())
//!     .run(law.as_mut(), &mut plant, reference.lifted(), &vec![0.0; 200])?;
//! assert_eq!(outcome.status, Status::Converged);
//! // ‖I − G_a G_n⁻¹‖ = 0.2: every iteration divides the error by five.
//! let h = &outcome.history.error_2;
//! assert!((h[1] / h[0] - 0.2).abs() < 1e-6);
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::guard::{Clipped, Guard};
use crate::{LawError, LearningLaw, Plant, TrialView, UpdateInfo};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// When the loop stops, besides the law failing.
///
/// | key | default | range |
/// |---|---|---|
/// | `tolerance` | 0.01 | > 0: stop when ‖e‖₂ ≤ tolerance |
/// | `max_iterations` | 100 | input updates allowed |
/// | `divergence_factor` | 1e8 | > 1: diverged when ‖e‖₂ > factor · max(‖e₀‖₂, 1) |
/// | `stall_window` | 50 | iterations without progress before "stalled" (0 = never) |
/// | `stall_tolerance` | 1e-6 | relative progress that counts |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopRules {
    /// Stop when ‖e‖₂ ≤ tolerance.
    pub tolerance: f64,
    /// Maximum number of input updates.
    pub max_iterations: usize,
    /// Diverged when ‖e‖₂ exceeds this factor times max(‖e₀‖₂, 1), or is not finite.
    pub divergence_factor: f64,
    /// Stalled when the best ‖e‖₂ of the last `stall_window` iterations is not better, by
    /// `stall_tolerance` relative, than the best before them. 0 disables the test.
    pub stall_window: usize,
    /// Relative improvement that counts as progress.
    pub stall_tolerance: f64,
}

impl Default for StopRules {
    fn default() -> Self {
        Self {
            tolerance: 0.01,
            max_iterations: 100,
            divergence_factor: 1e8,
            stall_window: 50,
            stall_tolerance: 1e-6,
        }
    }
}

impl StopRules {
    /// Checks every rule: a finite tolerance ≥ 0, a divergence factor > 1 (finite; a factor
    /// ≤ 1 would call the first trial diverged, a NaN would switch the test off), a finite
    /// stall tolerance in [0, 1).
    ///
    /// ```
    /// use ilc_laws::StopRules;
    /// assert!(StopRules::default().validate().is_ok());
    /// let bad = StopRules { divergence_factor: 0.5, ..StopRules::default() };
    /// assert!(bad.validate().is_err());
    /// ```
    ///
    /// # Errors
    /// [`LawError::InvalidParameter`] naming the rule.
    pub fn validate(&self) -> Result<(), LawError> {
        let bad = |what, expected, value| {
            Err(LawError::InvalidParameter {
                what,
                expected,
                value,
            })
        };
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance", "finite and ≥ 0", self.tolerance);
        }
        if !(self.divergence_factor.is_finite() && self.divergence_factor > 1.0) {
            return bad(
                "divergence_factor",
                "finite and > 1 (the error may grow to that many times max(‖e₀‖₂, 1))",
                self.divergence_factor,
            );
        }
        if !(self.stall_tolerance.is_finite() && (0.0..1.0).contains(&self.stall_tolerance)) {
            return bad("stall_tolerance", "finite, in [0, 1)", self.stall_tolerance);
        }
        Ok(())
    }
}

/// How a trial loop ended.
///
/// `#[non_exhaustive]`: `Status::QpFailed` exists only with the cargo feature `qp`, so a
/// match needs a wildcard arm. [`Status::as_str`] (and `Display`) give the snake_case name
/// written to result files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Status {
    /// ‖e‖₂ reached the tolerance.
    Converged,
    /// The iteration cap was reached first.
    MaxIterations,
    /// ‖e‖₂ grew past the divergence factor or became non-finite.
    Diverged,
    /// The machine guard's rule for sustained growth fired ([`crate::guard::Divergence`]),
    /// or the stall window saw no progress while the error stood above twice its best: the
    /// loop stopped early and hands back the best input measured so far
    /// ([`Outcome::next_input`]).
    Diverging,
    /// No progress over the stall window, the error within 2× its best (further above it
    /// the loop reports [`Status::Diverging`]).
    Stalled,
    /// The law or the plant reported an error; see [`Outcome::message`].
    Failed,
    /// A QP of the law did not solve (the solver ran, but found no solution): a scientific
    /// outcome, not an error. The history up to the last completed trial is kept.
    #[cfg(feature = "qp")]
    QpFailed {
        /// The solver's final status (never `Solved` or `AlmostSolved`).
        status: ilc_opt::QpStatus,
    },
}

impl Status {
    /// The snake_case name used in result files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::MaxIterations => "max_iterations",
            Status::Diverged => "diverged",
            Status::Diverging => "diverging",
            Status::Stalled => "stalled",
            Status::Failed => "failed",
            #[cfg(feature = "qp")]
            Status::QpFailed { .. } => "qp_failed",
        }
    }
}

/// The snake_case name of [`Status::as_str`]; `qp_failed` adds the solver's status, e.g.
/// `qp_failed (MaxIterations)`.
impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            #[cfg(feature = "qp")]
            Status::QpFailed { status } => write!(f, "{} ({status:?})", self.as_str()),
            _ => f.write_str(self.as_str()),
        }
    }
}

/// Per-iteration record: entry k belongs to u_k (entry 0 to the initial input).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// ‖e_k‖₂.
    #[serde(deserialize_with = "floats")]
    pub error_2: Vec<f64>,
    /// ‖e_k‖∞.
    #[serde(deserialize_with = "floats")]
    pub error_inf: Vec<f64>,
    /// Plant trials used up to and including the trial of u_k.
    pub trials: Vec<usize>,
    /// Step size of the update that produced u_k (None for entry 0 and step-free laws).
    pub step: Vec<Option<f64>>,
    /// Wall time of the update that produced u_k plus its trial, seconds (entry 0: the trial
    /// of u_0 alone).
    #[serde(deserialize_with = "floats")]
    pub seconds: Vec<f64>,
}

/// A stored trial (input and output) for plotting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Iteration k.
    pub iteration: usize,
    /// u_k.
    #[serde(deserialize_with = "floats")]
    pub u: Vec<f64>,
    /// y_k.
    #[serde(deserialize_with = "floats")]
    pub y: Vec<f64>,
}

/// Reads numbers that JSON wrote as `null` (serde_json's encoding of a NaN or an infinity)
/// back as NaN: a stored loop that diverged still reads.
fn floats<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v: Vec<Option<f64>> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

/// The trial with the smallest ‖e‖₂ so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Its iteration k.
    pub iteration: usize,
    /// Its ‖e_k‖₂.
    pub error: f64,
    /// u_k.
    #[serde(deserialize_with = "floats")]
    pub u: Vec<f64>,
    /// y_k.
    #[serde(deserialize_with = "floats")]
    pub y: Vec<f64>,
}

/// The result of a trial loop: a status, the full history and the last trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// How the loop ended.
    pub status: Status,
    /// Input updates applied (= `history.error_2.len() − 1`).
    pub iterations: usize,
    /// Plant trials used in all.
    pub trials: usize,
    /// Why it failed or diverged, in words.
    pub message: Option<String>,
    /// The per-iteration record.
    pub history: History,
    /// Trials 0, 1 and the last one (u, y), for figures; every trial with
    /// [`TrialLoop::keep_every_snapshot`].
    pub snapshots: Vec<Snapshot>,
    /// The trial with the smallest finite ‖e‖₂ (None: no trial had a finite error).
    pub best: Option<Best>,
    /// The input the loop hands back as the next experiment when it stopped for the machine's
    /// sake ([`Status::Diverging`]): the best input measured so far.
    pub next_input: Option<Vec<f64>>,
    /// Every input the guard changed before the machine ran it ([`TrialLoop::guard`]).
    pub clipped: Vec<Clipped>,
}

impl Outcome {
    /// ‖e‖₂ of the last trial.
    pub fn final_error(&self) -> f64 {
        self.history.error_2.last().copied().unwrap_or(f64::NAN)
    }
    /// The last snapshot (the final input and output).
    pub fn last(&self) -> Option<&Snapshot> {
        self.snapshots.last()
    }
}

/// The loop that owns the stopping rules, the machine's guards and the history (argmin's
/// executor).
#[derive(Debug, Clone, Default)]
pub struct TrialLoop {
    rules: StopRules,
    every_snapshot: bool,
    unclocked: bool,
    guard: Guard,
    selected: Option<Vec<usize>>,
}

fn norms(e: &[f64]) -> (f64, f64) {
    let two = e.iter().map(|x| x * x).sum::<f64>().sqrt();
    let inf = e.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    // A NaN anywhere must not hide behind max().
    if e.iter().any(|x| !x.is_finite()) {
        (f64::NAN, f64::NAN)
    } else {
        (two, inf)
    }
}

impl TrialLoop {
    /// A loop with the given stopping rules.
    pub fn new(rules: StopRules) -> Self {
        Self {
            rules,
            every_snapshot: false,
            unclocked: false,
            guard: Guard::default(),
            selected: None,
        }
    }
    /// A point-to-point task: the error e_k = r − y_k counts at these lifted rows only (0
    /// elsewhere, so ‖e_k‖ and the stopping rules are the point errors'), e.g.
    /// [`ilc_model::Selection::rows`]. `None` (the default): every row.
    pub fn points(mut self, rows: Option<Vec<usize>>) -> Self {
        self.selected = rows.map(|mut r| {
            r.sort_unstable();
            r.dedup();
            r
        });
        self
    }
    /// Guards the machine ([`crate::guard`]): no input beyond `input_limit` or
    /// `max_input_change` is handed to it, and the loop stops at the first sustained growth
    /// of the error. `Guard::default()` (the default) guards nothing.
    pub fn guard(mut self, guard: Guard) -> Self {
        self.guard = guard;
        self
    }
    /// Keeps (u, y) of every trial instead of trials 0, 1 and the last (N·(m + p) numbers per
    /// iteration), e.g. for a figure of every iteration's trajectory.
    pub fn keep_every_snapshot(mut self, every: bool) -> Self {
        self.every_snapshot = every;
        self
    }
    /// Leaves `history.seconds` at 0 instead of timing the updates, so that a stored
    /// [`Session`] is the same file whatever the computer's speed (`ilc learn`, whose trials
    /// run on the machine, not here).
    pub fn unclocked(mut self, unclocked: bool) -> Self {
        self.unclocked = unclocked;
        self
    }
    /// The stopping rules.
    pub fn rules(&self) -> &StopRules {
        &self.rules
    }

    /// A stepped loop (ask/tell) from `u0`: it asks for experiments, the caller runs them
    /// wherever the machine is and tells the measured outputs. See [`Session`].
    ///
    /// # Errors
    /// [`LawError::Length`] when `u0` or `reference` is empty; with a [`TrialLoop::guard`],
    /// its settings' errors ([`Guard::validate`]: a limit needs one entry or one per channel,
    /// dividing the input's length) and [`LawError::OutsideBounds`] for a `u0` beyond
    /// `input_limit`.
    pub fn start(&self, reference: &[f64], u0: &[f64]) -> Result<Session, LawError> {
        self.rules.validate()?;
        for (what, v) in [("initial input", u0), ("reference", reference)] {
            if v.is_empty() {
                return Err(LawError::Length {
                    what,
                    found: 0,
                    expected: 1,
                });
            }
        }
        let channels = [&self.guard.input_limit, &self.guard.max_input_change]
            .into_iter()
            .flatten()
            .map(Vec::len)
            .find(|&l| l > 1)
            .unwrap_or(1);
        if u0.len() % channels != 0 {
            // One entry, or one per input channel (a number of them that divides the input).
            return Err(LawError::Length {
                what: "a guard's per-channel limits (one, or one per input channel)",
                found: channels,
                expected: 1,
            });
        }
        self.guard.validate(channels)?;
        self.guard.check_initial(u0, channels)?;
        if let Some(&row) = self
            .selected
            .iter()
            .flatten()
            .find(|&&r| r >= reference.len())
        {
            return Err(LawError::Length {
                what: "a point-to-point row (beyond the reference)",
                found: row,
                expected: reference.len(),
            });
        }
        Ok(Session {
            rules: self.rules,
            selected: self.selected.clone(),
            tasks: Vec::new(),
            guard: self.guard.clone(),
            clipped: Vec::new(),
            best: None,
            strikes: 0,
            above: 0,
            every_snapshot: self.every_snapshot,
            unclocked: self.unclocked,
            reference: reference.to_vec(),
            k: 0,
            u: u0.to_vec(),
            next: vec![0.0; u0.len()],
            y: vec![0.0; reference.len()],
            e: vec![0.0; reference.len()],
            history: History::default(),
            snapshots: Vec::with_capacity(3),
            message: None,
            status: None,
            info: UpdateInfo::default(),
            seconds: 0.0,
            measured: 0,
            probes: Vec::new(),
            probe_u: None,
            before_update: None,
        })
    }

    /// Runs from `u0` until a stopping rule fires. See [`TrialLoop::run_observed`].
    ///
    /// # Errors
    /// [`LawError::Length`] when `reference` or `u0` do not fit the plant.
    pub fn run(
        &self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        reference: &[f64],
        u0: &[f64],
    ) -> Result<Outcome, LawError> {
        self.run_observed(law, plant, reference, u0, &mut |_, _| {})
    }

    /// Runs from `u0`, calling `observe(k, ‖e_k‖₂)` after every trial: the [`Session`] of
    /// [`TrialLoop::start`] driven by `plant` ([`Session::drive`]).
    ///
    /// Numerical trouble ends the loop with a status; only inputs that do not fit the plant
    /// are errors.
    ///
    /// # Errors
    /// [`LawError::Length`] when `reference` or `u0` do not fit the plant.
    pub fn run_observed(
        &self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        reference: &[f64],
        u0: &[f64],
        observe: &mut dyn FnMut(usize, f64),
    ) -> Result<Outcome, LawError> {
        let (ni, no) = (plant.n_inputs(), plant.n_outputs());
        for (what, v, n) in [("initial input", u0, ni), ("reference", reference, no)] {
            if v.len() != n {
                return Err(LawError::Length {
                    what,
                    found: v.len(),
                    expected: n,
                });
            }
        }
        let mut session = self.start(reference, u0)?;
        session.drive(law, plant, observe);
        Ok(session.into_outcome())
    }

    /// A stepped loop over a list of tasks: trial k tracks `references[k % len]` (a robot
    /// that drives another path every trial, e.g. basis-function feedforward), its error
    /// measured against that reference.
    ///
    /// # Errors
    /// No reference, references of different lengths, and those of [`TrialLoop::start`].
    pub fn start_tasks(&self, references: &[Vec<f64>], u0: &[f64]) -> Result<Session, LawError> {
        let first = references.first().ok_or(LawError::Length {
            what: "task references",
            found: 0,
            expected: 1,
        })?;
        if let Some(other) = references.iter().find(|r| r.len() != first.len()) {
            return Err(LawError::Length {
                what: "a task reference",
                found: other.len(),
                expected: first.len(),
            });
        }
        let mut session = self.start(first, u0)?;
        if references.len() > 1 {
            session.tasks = references.to_vec();
        }
        Ok(session)
    }

    /// [`TrialLoop::run_observed`] over a list of tasks ([`TrialLoop::start_tasks`]).
    ///
    /// # Errors
    /// [`LawError::Length`] when a reference or `u0` does not fit the plant.
    pub fn run_tasks(
        &self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        references: &[Vec<f64>],
        u0: &[f64],
        observe: &mut dyn FnMut(usize, f64),
    ) -> Result<Outcome, LawError> {
        let (ni, no) = (plant.n_inputs(), plant.n_outputs());
        if u0.len() != ni {
            return Err(LawError::Length {
                what: "initial input",
                found: u0.len(),
                expected: ni,
            });
        }
        if let Some(r) = references.iter().find(|r| r.len() != no) {
            return Err(LawError::Length {
                what: "reference",
                found: r.len(),
                expected: no,
            });
        }
        let mut session = self.start_tasks(references, u0)?;
        session.drive(law, plant, observe);
        Ok(session.into_outcome())
    }
}

/// An experiment the loop asks for: the next trial, or an extra experiment that a law's
/// update needs before it can compute (the model-free gradient's probe).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Experiment {
    /// Trial k, with input u_k.
    Trial(usize),
    /// Extra experiment `index` (0, 1, …) of the update that follows trial `iteration`.
    Probe {
        /// The trial whose update asks for it.
        iteration: usize,
        /// Its number within that update.
        index: usize,
    },
}

/// The loop as a state machine that hands out experiments (ask/tell): [`Session::ask`] names
/// the next experiment and its input, [`Session::tell`] takes its measured output and runs
/// the law's update when a trial's error does not end the loop. The caller runs the
/// experiments wherever the machine is — a simulated [`Plant`] ([`Session::drive`], what
/// [`TrialLoop::run`] does), a Python callable, or a real machine between two processes
/// (`ilc learn`, which stores the session with serde and resumes it).
///
/// A law that runs its own experiments inside [`LearningLaw::update`] (the model-free
/// gradient) works unchanged: told outputs are served to its update, and an experiment not
/// yet measured interrupts the update, restores the law's [`LearningLaw::memory`] from
/// before it and becomes the next ask; the update runs again once that output is told.
///
/// ```
/// use ilc_laws::{Design, Experiment, GradientParams, Nominal, Plant, SimulatedPlant, StepRule, StopRules, TrialLoop};
/// use ilc_model::{Circle, Discretization, Reference, StateSpace};
/// let zoh = |m: f64| StateSpace::double_integrator_2d(m)?.discretize(0.05, Discretization::ZeroOrderHold);
/// let nominal = Nominal::new(zoh(1.0)?, 50, vec![0.0; 4])?;
/// let reference = Reference::circle(&Circle::seed(), 0.05, nominal.window())?;
/// let mut machine = SimulatedPlant::new(&zoh(0.8)?, 50, &[0.0; 4])?;
/// let mut law = GradientParams { step: StepRule::Fixed { alpha: 0.5 } }.design(&nominal)?;
/// let rules = StopRules { max_iterations: 3, ..StopRules::default() };
/// let mut session = TrialLoop::new(rules).start(reference.lifted(), &vec![0.0; 100])?;
/// let mut y = vec![0.0; 100];
/// let mut asked = Vec::new();
/// while let Some((experiment, u)) = session.ask() {
///     asked.push(experiment);
///     machine.run(u, &mut y)?;
///     session.tell(&mut law, &y)?;
/// }
/// // Every update measured one probe (τ e around u_k) before the next trial.
/// assert_eq!(asked[..3], [Experiment::Trial(0), Experiment::Probe { iteration: 0, index: 0 }, Experiment::Trial(1)]);
/// let out = session.into_outcome();
/// assert_eq!((out.iterations, out.trials), (3, 7));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    rules: StopRules,
    /// The rows where the error counts, for a point-to-point task (None: all).
    #[serde(default)]
    selected: Option<Vec<usize>>,
    /// A task schedule: trial k tracks `tasks[k % len]` (empty: `reference` always).
    #[serde(default)]
    tasks: Vec<Vec<f64>>,
    /// The machine's guards (none: a simulation).
    #[serde(default)]
    guard: Guard,
    /// The inputs the guard changed.
    #[serde(default)]
    clipped: Vec<Clipped>,
    /// The trial with the smallest ‖e‖₂ so far.
    #[serde(default)]
    best: Option<Best>,
    /// Growing trials in a row (the guard's divergence rule).
    #[serde(default)]
    strikes: usize,
    /// Trials in a row above growth × the best (the guard's divergence rule).
    #[serde(default)]
    above: usize,
    every_snapshot: bool,
    #[serde(default)]
    unclocked: bool,
    #[serde(deserialize_with = "floats")]
    reference: Vec<f64>,
    /// The iteration of the current (or next) trial.
    k: usize,
    /// u_k: the input of trial k (asked, or measured while its update runs).
    #[serde(deserialize_with = "floats")]
    u: Vec<f64>,
    /// The update's output buffer, u_{k+1}.
    #[serde(deserialize_with = "floats")]
    next: Vec<f64>,
    /// y_k and e_k of the last measured trial.
    #[serde(deserialize_with = "floats")]
    y: Vec<f64>,
    #[serde(deserialize_with = "floats")]
    e: Vec<f64>,
    history: History,
    snapshots: Vec<Snapshot>,
    message: Option<String>,
    /// How the loop ended (None while it runs).
    status: Option<Status>,
    info: UpdateInfo,
    /// The pending entry's wall time (the update that produced u_k, then its trial).
    seconds: f64,
    /// Experiments measured so far (trials and probes).
    measured: usize,
    /// The measured outputs of the current update's probes.
    probes: Vec<Vec<f64>>,
    /// The input of the probe asked for (None: trial k is asked).
    probe_u: Option<Vec<f64>>,
    /// The law's memory before the current update, to run it again from there.
    before_update: Option<serde_json::Value>,
}

/// The plant of an update inside [`Session::tell`]: it serves the probes measured so far and
/// stops the update at the first one not yet measured, keeping its input.
struct Probes<'a> {
    told: &'a [Vec<f64>],
    served: usize,
    asked: Option<Vec<f64>>,
    n_inputs: usize,
    n_outputs: usize,
}

impl Plant for Probes<'_> {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), crate::PlantError> {
        match self.told.get(self.served) {
            Some(out) if out.len() == y.len() => {
                y.copy_from_slice(out);
                self.served += 1;
                Ok(())
            }
            _ => {
                self.asked = Some(u.to_vec());
                Err(crate::PlantError::trial(
                    "awaiting the output of the update's experiment".to_string(),
                ))
            }
        }
    }
    fn trials(&self) -> usize {
        self.served
    }
}

/// The plant of an update behind the machine's guard: every extra experiment's input is made
/// to fit ([`Guard::apply`], its change measured from the trial's input) before it runs.
struct Guarded<'a> {
    inner: &'a mut dyn Plant,
    guard: &'a Guard,
    trial_u: &'a [f64],
    iteration: usize,
    index: usize,
    log: &'a mut Vec<Clipped>,
    buf: Vec<f64>,
}

impl Plant for Guarded<'_> {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), crate::PlantError> {
        if let Some(i) = u.iter().position(|x| !x.is_finite()) {
            return Err(crate::PlantError::trial(format!(
                "the law's extra experiment {} of update {} is not finite at component {i}: not handed to the machine",
                self.index, self.iteration
            )));
        }
        self.buf.clear();
        self.buf.extend_from_slice(u);
        let clip = self.guard.apply(Some(self.trial_u), &mut self.buf);
        let experiment = Experiment::Probe {
            iteration: self.iteration,
            index: self.index,
        };
        self.index += 1;
        // An update that runs again after a told probe asks for its probes again.
        if clip.changed() && !self.log.iter().any(|c| c.experiment == experiment) {
            self.log.push(Clipped {
                experiment,
                beyond_limit: clip.beyond_limit,
                beyond_change: clip.beyond_change,
                max_requested: clip.max_requested,
            });
        }
        self.inner.run(&self.buf, y)
    }
    fn trials(&self) -> usize {
        self.inner.trials()
    }
}

/// The law's update with `plant` for its own experiments, behind the guard when it guards
/// inputs (the changes measured from the trial's input `view.u`).
fn guarded_update(
    law: &mut dyn LearningLaw,
    view: &TrialView<'_>,
    plant: &mut dyn Plant,
    next: &mut [f64],
    guard: &Guard,
    log: &mut Vec<Clipped>,
) -> Result<UpdateInfo, LawError> {
    if !guard.is_active() {
        return law.update(view, plant, next);
    }
    let mut guarded = Guarded {
        inner: plant,
        guard,
        trial_u: view.u,
        iteration: view.iteration,
        index: 0,
        log,
        buf: Vec::new(),
    };
    law.update(view, &mut guarded, next)
}

impl Session {
    /// The next experiment and its input (None once the loop has ended).
    pub fn ask(&self) -> Option<(Experiment, &[f64])> {
        if self.status.is_some() {
            return None;
        }
        Some(match &self.probe_u {
            Some(u) => (
                Experiment::Probe {
                    iteration: self.k,
                    index: self.probes.len(),
                },
                u.as_slice(),
            ),
            None => (Experiment::Trial(self.k), self.u.as_slice()),
        })
    }

    /// Takes the measured output `y` of the experiment [`Session::ask`] names. After a
    /// trial the stopping rules run; when they let the loop go on, so does `law`'s update
    /// (the law the session was started for, designed again after a resume, its
    /// [`LearningLaw::restore`]d memory with it). A law that fails ends the loop with a
    /// status, as in [`TrialLoop::run`].
    ///
    /// # Errors
    /// [`LawError::Length`] when `y` does not have the reference's length, or the loop has
    /// ended already.
    pub fn tell(&mut self, law: &mut dyn LearningLaw, y: &[f64]) -> Result<(), LawError> {
        if self.status.is_some() {
            return Err(LawError::Unsupported(
                "the loop has ended: there is no experiment to tell".into(),
            ));
        }
        if y.len() != self.reference.len() {
            return Err(LawError::Length {
                what: "measured output",
                found: y.len(),
                expected: self.reference.len(),
            });
        }
        if self.probe_u.is_some() {
            // The update runs again from the law's memory before it (restored first, so that
            // a refused memory changes nothing here).
            if let Some(memory) = &self.before_update {
                law.restore(memory)?;
            }
            self.probe_u = None;
            self.measured += 1;
            self.probes.push(y.to_vec());
        } else {
            self.measured += 1;
            self.y.copy_from_slice(y);
            if self.record_trial(self.measured, &mut |_, _| {}) {
                return Ok(());
            }
            self.probes.clear();
            self.before_update = Some(law.memory());
        }
        let started = Instant::now();
        let mut served = Probes {
            told: &self.probes,
            served: 0,
            asked: None,
            n_inputs: self.u.len(),
            n_outputs: self.reference.len(),
        };
        let view = TrialView {
            iteration: self.k,
            u: &self.u,
            y: &self.y,
            e: &self.e,
            error_norm: self.history.error_2[self.k],
        };
        let result = guarded_update(
            law,
            &view,
            &mut served,
            &mut self.next,
            &self.guard,
            &mut self.clipped,
        );
        if let Some(u) = served.asked {
            self.probe_u = Some(u);
            return Ok(());
        }
        self.before_update = None;
        self.probes.clear();
        self.finish_update(result, started.elapsed().as_secs_f64());
        Ok(())
    }

    /// Runs the loop to its end on `plant`, calling `observe(k, ‖e_k‖₂)` after every trial;
    /// a law's own experiments run on `plant` inside its update.
    pub fn drive(
        &mut self,
        law: &mut dyn LearningLaw,
        plant: &mut dyn Plant,
        observe: &mut dyn FnMut(usize, f64),
    ) {
        // Experiments before this plant's first (a resumed session's) count on.
        let (base, start) = (self.measured, plant.trials());
        while self.status.is_none() {
            if let Some(u) = self.probe_u.clone() {
                // A session resumed mid-update: its probe runs, then the update again.
                let mut y = vec![0.0; self.reference.len()];
                if let Err(err) = plant.run(&u, &mut y) {
                    self.fail(err.to_string());
                    break;
                }
                if let Err(err) = self.tell(law, &y) {
                    self.fail(err.to_string());
                }
                continue;
            }
            let started = Instant::now();
            let ran = plant.run(&self.u, &mut self.y);
            self.measured = base + plant.trials().saturating_sub(start);
            if let Err(err) = ran {
                self.fail(err.to_string());
                break;
            }
            if !self.unclocked {
                self.seconds += started.elapsed().as_secs_f64();
            }
            if self.record_trial(self.measured, observe) {
                break;
            }
            let started = Instant::now();
            let view = TrialView {
                iteration: self.k,
                u: &self.u,
                y: &self.y,
                e: &self.e,
                error_norm: self.history.error_2[self.k],
            };
            let result = guarded_update(
                law,
                &view,
                &mut *plant,
                &mut self.next,
                &self.guard,
                &mut self.clipped,
            );
            self.measured = base + plant.trials().saturating_sub(start);
            self.finish_update(result, started.elapsed().as_secs_f64());
        }
    }

    /// Records the trial of u_k whose output is in `self.y`; true when a stopping rule ends
    /// the loop.
    fn record_trial(&mut self, trials: usize, observe: &mut dyn FnMut(usize, f64)) -> bool {
        let (rules, k) = (self.rules, self.k);
        let reference = if self.tasks.is_empty() {
            &self.reference
        } else {
            &self.tasks[k % self.tasks.len()]
        };
        for ((ei, ri), yi) in self.e.iter_mut().zip(reference).zip(&self.y) {
            *ei = ri - yi;
        }
        if let Some(rows) = &self.selected {
            // Only the prescribed rows are errors; rows is ascending.
            let mut next = rows.iter().peekable();
            for (i, ei) in self.e.iter_mut().enumerate() {
                if next.peek() == Some(&&i) {
                    next.next();
                } else {
                    *ei = 0.0;
                }
            }
        }
        let (two, inf) = norms(&self.e);
        let history = &mut self.history;
        history.error_2.push(two);
        history.error_inf.push(inf);
        history.trials.push(trials);
        history.step.push(self.info.step);
        history.seconds.push(self.seconds);
        observe(k, two);
        if two.is_finite() && self.best.as_ref().is_none_or(|b| two < b.error) {
            self.best = Some(Best {
                iteration: k,
                error: two,
                u: self.u.clone(),
                y: self.y.clone(),
            });
        }
        if k <= 1 || self.every_snapshot {
            self.snapshots.push(Snapshot {
                iteration: k,
                u: self.u.clone(),
                y: self.y.clone(),
            });
        }
        let first = history.error_2[0];
        // The best before this trial (this one cannot be a strike against itself).
        let best_before = history.error_2[..k]
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(f64::INFINITY, f64::min);
        let mut diverging = false;
        if let (Some(d), true) = (self.guard.divergence, k > 0) {
            let previous = history.error_2[k - 1];
            let (strikes, above, stop) = d.judge(
                two,
                previous,
                best_before,
                first,
                (self.strikes, self.above),
            );
            self.strikes = strikes;
            self.above = above;
            diverging = stop;
        }
        let (status, message) = if !two.is_finite() {
            (
                Status::Diverged,
                Some(format!("non-finite error at iteration {k}")),
            )
        } else if two <= rules.tolerance {
            (Status::Converged, None)
        } else if two > rules.divergence_factor * first.max(1.0) {
            (
                Status::Diverged,
                Some(format!(
                    "‖e‖₂ = {two:.3e} at iteration {k} exceeds {:.0e} × max(‖e₀‖₂, 1)",
                    rules.divergence_factor
                )),
            )
        } else if diverging {
            let best = self
                .best
                .as_ref()
                .map_or((0, f64::NAN), |b| (b.iteration, b.error));
            let grown: Vec<String> = self.history.error_2[k + 1 - self.strikes..]
                .iter()
                .map(|x| format!("{x:.4e}"))
                .collect();
            let d = self.guard.divergence.unwrap_or_default();
            let message = if self.strikes >= d.patience.min(2) {
                format!(
                    "sustained growth: ‖e‖₂ grew {} trials in a row ({}), each above {} × the best ({:.6} at iteration {}) or above 1.1 ‖e₀‖ = {:.6}; the best input is handed back",
                    self.strikes,
                    grown.join(", "),
                    d.growth,
                    best.1,
                    best.0,
                    crate::guard::Divergence::START_MARGIN * first
                )
            } else {
                format!(
                    "stuck far from its best: ‖e‖₂ stayed above {} × the best ({:.6} at iteration {}) for {} trials in a row (now {two:.4e}); the best input is handed back",
                    d.growth, best.1, best.0, self.above
                )
            };
            (Status::Diverging, Some(message))
        } else if let Some(best) = self.stalled() {
            // No progress *and* far above the best: that is growth, not a plateau (a filter
            // law rising from 0.054 to 254 was reported as "stalled").
            let overall = self.best.as_ref().map_or(best, |b| b.error.min(best));
            if two > Self::GROWN * overall {
                let at = self.best.as_ref().map_or(0, |b| b.iteration);
                (
                    Status::Diverging,
                    Some(format!(
                        "the error grew: ‖e‖₂ = {two:.4e} at iteration {k}, {:.1}× the best ({overall:.6} at iteration {at}), with no progress in the last {} iterations; the best input is handed back",
                        two / overall,
                        rules.stall_window
                    )),
                )
            } else {
                (
                    Status::Stalled,
                    Some(format!(
                        "no progress in the last {} iterations (best {best:.3e})",
                        rules.stall_window
                    )),
                )
            }
        } else if k >= rules.max_iterations {
            (Status::MaxIterations, None)
        } else {
            return false;
        };
        self.end(status, message);
        true
    }

    /// A stalled loop whose error is more than this many times its best is reported as
    /// [`Status::Diverging`], not [`Status::Stalled`].
    const GROWN: f64 = 2.0;

    /// The best recent ‖e‖₂ when the stall window saw no progress.
    fn stalled(&self) -> Option<f64> {
        let (rules, h) = (self.rules, &self.history.error_2);
        if rules.stall_window == 0 || self.k < 2 * rules.stall_window {
            return None;
        }
        let split = h.len() - rules.stall_window;
        let before = h[..split].iter().copied().fold(f64::INFINITY, f64::min);
        let recent = h[split..].iter().copied().fold(f64::INFINITY, f64::min);
        (recent >= before * (1.0 - rules.stall_tolerance)).then_some(recent)
    }

    fn finish_update(&mut self, result: Result<UpdateInfo, LawError>, seconds: f64) {
        match result {
            Ok(info) => self.info = info,
            #[cfg(feature = "qp")]
            Err(err @ LawError::QpNotSolved { status, .. }) => {
                return self.end(Status::QpFailed { status }, Some(err.to_string()));
            }
            Err(err) => return self.fail(err.to_string()),
        }
        self.seconds = if self.unclocked { 0.0 } else { seconds };
        std::mem::swap(&mut self.u, &mut self.next);
        self.k += 1;
        if self.guard.is_active() {
            if let Some(i) = self.u.iter().position(|x| !x.is_finite()) {
                // Nothing of it reaches the machine: u_k stays the last input it ran.
                std::mem::swap(&mut self.u, &mut self.next);
                self.k -= 1;
                return self.fail(format!(
                    "the law's input u_{} is not finite at component {i}: not handed to the machine",
                    self.k + 1
                ));
            }
            let clip = self.guard.apply(Some(&self.next), &mut self.u);
            if clip.changed() {
                self.clipped.push(Clipped {
                    experiment: Experiment::Trial(self.k),
                    beyond_limit: clip.beyond_limit,
                    beyond_change: clip.beyond_change,
                    max_requested: clip.max_requested,
                });
            }
        }
    }

    fn fail(&mut self, message: String) {
        self.end(Status::Failed, Some(message));
    }

    /// Ends the loop; the last snapshot is trial k's (u_k, y_k), measured or not.
    fn end(&mut self, status: Status, message: Option<String>) {
        self.status = Some(status);
        self.message = message;
        self.probe_u = None;
        if self.snapshots.last().map(|s| s.iteration) != Some(self.k) {
            self.snapshots.push(Snapshot {
                iteration: self.k,
                u: self.u.clone(),
                y: self.y.clone(),
            });
        }
    }

    /// Checks a session read back from storage against the loop it must continue: the
    /// reference, the input length and the stopping rules, and its own bookkeeping (the
    /// history's entries against the iteration, every buffer's length), so that a stored
    /// session edited by hand is refused instead of running on inconsistent numbers.
    ///
    /// # Errors
    /// [`LawError::Unsupported`] naming the first inconsistency.
    pub fn check_resumable(
        &self,
        reference: &[f64],
        n_inputs: usize,
        rules: &StopRules,
        guard: &Guard,
    ) -> Result<(), LawError> {
        let bad = |what: &str| Err(LawError::Unsupported(format!("the stored loop: {what}")));
        if self.guard != *guard {
            return bad(if self.guard == Guard::default() {
                "it was started without the machine guard (by an ilc before it, or with the guard off), which the config now has; start a new folder with `ilc learn init`"
            } else {
                "its machine guard is not the config's"
            });
        }
        if self.guard.is_active() {
            let mut probe = self.u.clone();
            let clip = self.guard.apply(None, &mut probe);
            if clip.beyond_limit > 0
                || self.probe_u.as_ref().is_some_and(|u| {
                    let mut u = u.clone();
                    self.guard.apply(None, &mut u).beyond_limit > 0
                })
            {
                return bad("its next input is not finite or beyond the machine's input_limit");
            }
        }
        if let Some(b) = &self.best {
            let recorded = self.history.error_2.get(b.iteration).copied();
            if b.u.len() != n_inputs
                || b.y.len() != reference.len()
                || recorded.map(f64::to_bits) != Some(b.error.to_bits())
            {
                return bad("its best trial does not match its history");
            }
        }
        if self.strikes > self.k || self.above > self.k {
            return bad("its divergence count exceeds its iterations");
        }
        let h = &self.history;
        let n = h.error_2.len();
        if self.reference.len() != reference.len()
            || self
                .reference
                .iter()
                .zip(reference)
                .any(|(a, b)| a.to_bits() != b.to_bits())
        {
            return bad("its reference is not the config's");
        }
        if self.rules != *rules {
            return bad("its stopping rules are not the config's");
        }
        if self.u.len() != n_inputs || self.next.len() != n_inputs {
            return bad("its inputs do not have the trial's length");
        }
        if self.y.len() != reference.len() || self.e.len() != reference.len() {
            return bad("its outputs do not have the reference's length");
        }
        if [
            h.error_inf.len(),
            h.trials.len(),
            h.step.len(),
            h.seconds.len(),
        ]
        .iter()
        .any(|&l| l != n)
        {
            return bad("its history's columns differ in length");
        }
        let expected = match (self.status, self.probe_u.is_some()) {
            (Some(_), _) => n == self.k + 1 || n == self.k,
            (None, true) => n == self.k + 1,
            (None, false) => n == self.k,
        };
        if !expected || self.measured < n {
            return bad("its history does not match its iteration");
        }
        if self.probe_u.as_ref().is_some_and(|u| u.len() != n_inputs)
            || self.probes.iter().any(|y| y.len() != reference.len())
        {
            return bad("a probe does not have the trial's length");
        }
        Ok(())
    }

    /// How the loop ended (None while it runs).
    pub fn status(&self) -> Option<Status> {
        self.status
    }
    /// The record of the trials measured so far (entry k: trial k).
    pub fn history(&self) -> &History {
        &self.history
    }
    /// The stored trials (0, 1 and, once ended, the last; every one with
    /// [`TrialLoop::keep_every_snapshot`]).
    pub fn snapshots(&self) -> &[Snapshot] {
        &self.snapshots
    }
    /// Why the loop failed or diverged, in words.
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }
    /// Experiments measured so far (trials and a law's extra experiments).
    pub fn measured(&self) -> usize {
        self.measured
    }
    /// The stopping rules.
    pub fn rules(&self) -> &StopRules {
        &self.rules
    }
    /// The reference the errors are measured against (of the first task, for a schedule:
    /// [`Session::task`]).
    pub fn reference(&self) -> &[f64] {
        &self.reference
    }
    /// The index of the task trial `k` tracks in a schedule of [`TrialLoop::start_tasks`]
    /// (0 without one).
    pub fn task(&self, k: usize) -> usize {
        if self.tasks.is_empty() {
            0
        } else {
            k % self.tasks.len()
        }
    }
    /// The machine's guards.
    pub fn guard(&self) -> &Guard {
        &self.guard
    }
    /// Every input the guard changed so far.
    pub fn clipped(&self) -> &[Clipped] {
        &self.clipped
    }
    /// The trial with the smallest ‖e‖₂ so far.
    pub fn best(&self) -> Option<&Best> {
        self.best.as_ref()
    }

    /// The outcome: how the loop ended, or, while it runs, `Status::MaxIterations` for the
    /// iterations so far (the caller says what a running loop is; `ilc learn` says
    /// `awaiting_output`).
    pub fn into_outcome(self) -> Outcome {
        let (iterations, trials) = match self.status {
            Some(_) => (self.k, self.measured),
            None => (
                self.history.error_2.len().saturating_sub(1),
                self.history.trials.last().copied().unwrap_or(0),
            ),
        };
        let next_input = (self.status == Some(Status::Diverging))
            .then(|| self.best.as_ref().map(|b| b.u.clone()))
            .flatten();
        Outcome {
            status: self.status.unwrap_or(Status::MaxIterations),
            iterations,
            trials,
            message: self.message,
            history: self.history,
            snapshots: self.snapshots,
            best: self.best,
            next_input,
            clipped: self.clipped,
        }
    }
}
