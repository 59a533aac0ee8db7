//! The typed result of one run: its status, the per-iteration history and the figures'
//! snapshots, composed from a law's [`Outcome`] (or MPC's trials), plus the few numbers a
//! method adds of its own (`extras`, written into `summary.json` beside the common fields).
use ilc_laws::guard::Clipped;
use ilc_laws::{Best, History, Outcome, Snapshot, Status};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Wall times of a run: `total = setup + per_iteration · steps + other`, where the steps are
/// the loop's clocked steps: a law's iterations or MPC's trials (one fewer when a plant
/// fails at the start of an iteration, whose update then counts in `other`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default, PartialEq)]
pub struct Seconds {
    /// Designing the law (factorizations, Riccati) or building the MPC.
    pub setup: f64,
    /// Mean time per iteration as the trial loop clocks it (ILC: the update plus the trial it
    /// produced; MPC: one closed-loop trial), 0 when the run took no step.
    pub per_iteration: f64,
    /// The whole run, from the scenario to its records.
    pub total: f64,
    /// What `total` holds besides the design and the steps: the trial of u_0 (ILC), building
    /// the plant, the records and snapshots, a method's own analysis after the loop (e.g.
    /// `lqr` with `method = "dare"` computes its modes), with `[noise]` the other noise
    /// streams, and for a failed run everything after the design.
    #[serde(default)]
    pub other: f64,
}

impl Seconds {
    /// The times of a run whose steps the loop clocked one by one (`per_step`, seconds each).
    pub fn from_steps(setup: f64, per_step: &[f64], total: f64) -> Self {
        let steps: f64 = per_step.iter().sum();
        let per_iteration = if per_step.is_empty() {
            0.0
        } else {
            steps / per_step.len() as f64
        };
        Seconds {
            setup,
            per_iteration,
            total,
            other: (total - setup - steps).max(0.0),
        }
    }
}

/// Where a failed run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The scenario (models, reference, u_0) could not be built.
    Scenario,
    /// The law (or the MPC) could not be designed.
    Design,
    /// The plant or the trial loop failed.
    Trial,
    /// A bug: the run panicked.
    Panic,
    /// The run was never started.
    NotRun,
}

impl Stage {
    /// The snake_case name written to `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Scenario => "scenario",
            Stage::Design => "design",
            Stage::Trial => "trial",
            Stage::Panic => "panic",
            Stage::NotRun => "not_run",
        }
    }
}

/// How a run without learning (MPC) ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoLearning {
    /// Every trial ran to its end.
    Completed,
    /// The state became non-finite.
    Diverged,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// A learning law's trial loop ended with this status.
    Law(Status),
    /// A method without learning (MPC) ran its trials.
    NoLearning(NoLearning),
    /// No result: the run failed at `stage`.
    Failed {
        /// Where.
        stage: Stage,
        /// Why, in words.
        reason: String,
    },
}

impl RunStatus {
    /// The status string of `summary.json` and `history.csv` readers: `converged`,
    /// `max_iterations`, `diverged`, `stalled`, `failed`, `no_learning`, …
    pub fn as_str(&self) -> &'static str {
        match self {
            // A QP that did not solve ends the run as `failed`, as before the status carried the
            // solver's verdict (written beside it as `qp_status`).
            RunStatus::Law(Status::QpFailed { .. }) => "failed",
            RunStatus::Law(s) => s.as_str(),
            RunStatus::NoLearning(NoLearning::Completed) => "no_learning",
            RunStatus::NoLearning(NoLearning::Diverged) => "diverged",
            RunStatus::Failed { .. } => "failed",
        }
    }
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The history of a run: what the trial loop (or MPC's trials) recorded.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Input updates applied (0 for MPC).
    pub iterations: usize,
    /// Plant trials used.
    pub trials: usize,
    /// Why it diverged or stalled, or what went wrong in a trial.
    pub message: Option<String>,
    /// Per-iteration (MPC: per-trial) record.
    #[serde(with = "history_nan")]
    pub history: History,
    /// (u, y) at iterations 0, 1 and the last.
    #[serde(with = "snapshots_nan")]
    pub snapshots: Vec<Snapshot>,
    /// Input channels m of the lifted inputs (0: unknown), for per-channel input sizes.
    #[serde(default)]
    pub input_channels: usize,
    /// The trial with the smallest ‖e‖₂ (a law's loop; None for MPC).
    #[serde(default)]
    pub best: Option<Best>,
    /// The inputs the machine guard changed before the plant ran them.
    #[serde(default)]
    pub clipped: Vec<Clipped>,
}

impl Trace {
    /// The trace of a law's trial loop, and its status.
    pub fn from_outcome(outcome: Outcome) -> (Status, Self) {
        let Outcome {
            status,
            iterations,
            trials,
            message,
            history,
            snapshots,
            best,
            next_input: _,
            clipped,
        } = outcome;
        (
            status,
            Self {
                iterations,
                trials,
                message,
                history,
                snapshots,
                input_channels: 0,
                best,
                clipped,
            },
        )
    }
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Run name.
    pub name: String,
    /// Run kind (the method's `KIND`).
    pub kind: &'static str,
    /// How it ended.
    pub status: RunStatus,
    /// What it recorded.
    pub trace: Trace,
    /// Wall times.
    pub seconds: Seconds,
    /// Tolerance used.
    pub tolerance: f64,
    /// Iteration cap used (0 for methods without learning).
    pub max_iterations: usize,
    /// Numbers of the method's own (e.g. `lqr_modes`, `bound_active_steps`), written into
    /// `summary.json` beside the common fields.
    pub extras: serde_json::Map<String, serde_json::Value>,
}

impl RunResult {
    /// A failed result with no history.
    pub fn failed(
        name: &str,
        kind: &'static str,
        stage: Stage,
        reason: String,
        setup: f64,
        (tolerance, max_iterations): (f64, usize),
    ) -> Self {
        Self {
            name: name.to_string(),
            kind,
            status: RunStatus::Failed { stage, reason },
            trace: Trace::default(),
            seconds: Seconds {
                setup,
                total: setup,
                ..Seconds::default()
            },
            tolerance,
            max_iterations,
            extras: serde_json::Map::new(),
        }
    }
    /// Whether the run completed: not failed, neither before its trials nor inside them (a
    /// law whose update failed keeps its history, but is a failed run).
    pub fn ok(&self) -> bool {
        self.status.as_str() != "failed"
    }
    /// ‖e‖₂ per iteration (MPC: per trial).
    pub fn error_norms(&self) -> &[f64] {
        &self.trace.history.error_2
    }
    /// ‖e‖₂ at the end (NaN without history).
    pub fn final_error(&self) -> f64 {
        self.error_norms().last().copied().unwrap_or(f64::NAN)
    }
    /// ‖e‖∞ at the end (NaN without history).
    pub fn max_abs_error(&self) -> f64 {
        self.trace
            .history
            .error_inf
            .last()
            .copied()
            .unwrap_or(f64::NAN)
    }
    /// Input updates applied.
    pub fn iterations(&self) -> usize {
        self.trace.iterations
    }
    /// Plant trials used.
    pub fn trials(&self) -> usize {
        self.trace.trials
    }
    /// Why it failed, diverged or stalled.
    pub fn message(&self) -> Option<&str> {
        match &self.status {
            RunStatus::Failed { reason, .. } => Some(reason),
            _ => self.trace.message.as_deref(),
        }
    }
    /// max |u| per input channel of the last input (None without a stored input).
    pub fn max_abs_input(&self) -> Option<Vec<f64>> {
        let u = &self.trace.snapshots.last()?.u;
        let m = self.trace.input_channels;
        if m == 0 || u.is_empty() || u.len() % m != 0 {
            return None;
        }
        let mut max = vec![0.0_f64; m];
        for (i, v) in u.iter().enumerate() {
            // NaN shows as NaN (written as null).
            max[i % m] = if v.is_nan() || max[i % m].is_nan() {
                f64::NAN
            } else {
                max[i % m].max(v.abs())
            };
        }
        Some(max)
    }
    /// The iteration and ‖e‖₂ of the best trial: the smallest finite ‖e‖₂ of the history
    /// (the first of equals).
    pub fn best(&self) -> Option<(usize, f64)> {
        self.error_norms()
            .iter()
            .enumerate()
            .filter(|(_, e)| e.is_finite())
            .fold(None, |b: Option<(usize, f64)>, (k, &e)| match b {
                Some((_, be)) if be <= e => b,
                _ => Some((k, e)),
            })
    }
    /// Why a run that did not converge or run out of iterations stopped (diverging,
    /// diverged, stalled, failed), in words.
    pub fn stop_reason(&self) -> Option<&str> {
        match self.status.as_str() {
            "converged" | "max_iterations" | "no_learning" => None,
            _ => self.message(),
        }
    }
    /// One of the method's extras, decoded.
    pub fn extra<T: serde::de::DeserializeOwned>(&self, key: &str) -> Option<T> {
        serde_json::from_value(self.extras.get(key)?.clone()).ok()
    }
}

/// `summary.json`'s entry of a run (non-finite numbers as `null`).
#[derive(Serialize)]
struct Entry<'a> {
    name: &'a str,
    kind: &'a str,
    status: &'static str,
    iterations: usize,
    trials: usize,
    error_norms: &'a [f64],
    final_error: f64,
    max_abs_error: f64,
    #[serde(serialize_with = "nan_vec_opt")]
    max_abs_input: Option<Vec<f64>>,
    seconds: Seconds,
    best_iteration: Option<usize>,
    best_error: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    stop_reason: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    message: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    failed_stage: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    qp_status: Option<String>,
    tolerance: f64,
    max_iterations: usize,
    #[serde(flatten)]
    extras: &'a serde_json::Map<String, serde_json::Value>,
}

impl Serialize for RunResult {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        Entry {
            name: &self.name,
            kind: self.kind,
            status: self.status.as_str(),
            iterations: self.iterations(),
            trials: self.trials(),
            error_norms: self.error_norms(),
            final_error: self.final_error(),
            max_abs_error: self.max_abs_error(),
            max_abs_input: self.max_abs_input(),
            seconds: self.seconds,
            best_iteration: self.best().map(|b| b.0),
            best_error: self.best().map(|b| b.1),
            stop_reason: self.stop_reason(),
            message: self.message(),
            failed_stage: match &self.status {
                RunStatus::Failed { stage, .. } => Some(stage.as_str()),
                RunStatus::Law(Status::QpFailed { .. }) => Some(Stage::Trial.as_str()),
                _ => None,
            },
            qp_status: match &self.status {
                RunStatus::Law(Status::QpFailed { status }) => Some(format!("{status:?}")),
                _ => None,
            },
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
            extras: &self.extras,
        }
        .serialize(s)
    }
}

/// An optional vector with NaN/∞ entries as `null`.
fn nan_vec_opt<S: serde::Serializer>(v: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) => crate::encoding::nan_vec::serialize(v, s),
        None => s.serialize_none(),
    }
}

mod history_nan {
    use ilc_laws::History;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Stored {
        #[serde(with = "crate::encoding::nan_vec")]
        error_2: Vec<f64>,
        #[serde(with = "crate::encoding::nan_vec")]
        error_inf: Vec<f64>,
        trials: Vec<usize>,
        step: Vec<Option<f64>>,
        seconds: Vec<f64>,
    }

    pub fn serialize<S: Serializer>(h: &History, s: S) -> Result<S::Ok, S::Error> {
        Stored {
            error_2: h.error_2.clone(),
            error_inf: h.error_inf.clone(),
            trials: h.trials.clone(),
            step: h.step.iter().map(|x| x.filter(|v| v.is_finite())).collect(),
            seconds: h.seconds.clone(),
        }
        .serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<History, D::Error> {
        let s = Stored::deserialize(d)?;
        Ok(History {
            error_2: s.error_2,
            error_inf: s.error_inf,
            trials: s.trials,
            step: s.step,
            seconds: s.seconds,
        })
    }
}

mod snapshots_nan {
    use ilc_laws::Snapshot;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Stored {
        iteration: usize,
        #[serde(with = "crate::encoding::nan_vec")]
        u: Vec<f64>,
        #[serde(with = "crate::encoding::nan_vec")]
        y: Vec<f64>,
    }

    pub fn serialize<S: Serializer>(v: &[Snapshot], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| Stored {
            iteration: x.iteration,
            u: x.u.clone(),
            y: x.y.clone(),
        }))
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Snapshot>, D::Error> {
        let v: Vec<Stored> = Vec::deserialize(d)?;
        Ok(v.into_iter()
            .map(|s| Snapshot {
                iteration: s.iteration,
                u: s.u,
                y: s.y,
            })
            .collect())
    }
}
