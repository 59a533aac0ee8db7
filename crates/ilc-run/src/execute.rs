//! Running the `[[run]]` entries of a scenario: design each law, run the trial loop (or the
//! MPC trials), and collect what the result files need.
use crate::config::{LqrMethodKind, Method, RunKind, RunSpec};
use crate::scenario::{error_norm, Scenario};
use ilc_laws::riccati::ilc_lqr_gain;
use ilc_laws::{
    Design, LearningLaw, LqrMethod, LqrParams, Outcome, SimulatedPlant, Snapshot, TrialLoop,
};
use ilc_mpc::{Mpc, MpcStatus};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Wall times of a run.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Seconds {
    /// Designing the law (factorizations, Riccati) or building the MPC.
    pub setup: f64,
    /// Mean time per iteration (ILC: update + trial; MPC: per trial).
    pub per_iteration: f64,
    /// Setup plus all iterations.
    pub total: f64,
}

/// The modal picture of ILC-LQR (from the SVD of G_nominal).
#[derive(Debug, Clone, Serialize)]
pub struct LqrModes {
    /// Smallest singular value of the (scalar factor of) G_nominal.
    pub sigma_min: f64,
    /// Largest singular value.
    pub sigma_max: f64,
    /// The largest nominal per-iteration factor r / (r + s²p) (the slowest mode).
    pub slowest_factor: f64,
    /// The slowest mode's factor on the actual plant, 1 − g (1 − f) with g = ‖G_a G_n⁻¹‖
    /// along that mode (exact for G_actual = g·G_nominal).
    pub slowest_factor_actual: Option<f64>,
    /// Modes whose nominal factor exceeds 0.5.
    pub modes_above_half: usize,
    /// Number of modes.
    pub modes: usize,
}

/// The result of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// Run name.
    pub name: String,
    /// Run kind.
    pub kind: &'static str,
    /// converged, max_iterations, diverged, stalled, failed or no_learning.
    pub status: String,
    /// Input updates applied (0 for MPC).
    pub iterations: usize,
    /// Plant trials used.
    pub trials: usize,
    /// ‖e‖₂ per iteration (MPC: per trial).
    pub error_norms: Vec<f64>,
    /// ‖e‖₂ at the end.
    pub final_error: f64,
    /// ‖e‖∞ at the end.
    pub max_abs_error: f64,
    /// Wall times.
    pub seconds: Seconds,
    /// Why it failed, diverged or stalled.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// Tolerance used.
    pub tolerance: f64,
    /// Iteration cap used.
    pub max_iterations: usize,
    /// ‖e‖∞ per iteration.
    #[serde(skip)]
    pub error_inf: Vec<f64>,
    /// Cumulative trials per iteration.
    #[serde(skip)]
    pub trials_per_iteration: Vec<usize>,
    /// Step size per iteration (gradient laws).
    #[serde(skip)]
    pub steps: Vec<Option<f64>>,
    /// Wall time per iteration.
    #[serde(skip)]
    pub iteration_seconds: Vec<f64>,
    /// (u, y) at iterations 0, 1 and the last.
    #[serde(skip)]
    pub snapshots: Vec<Snapshot>,
    /// MPC: steps with an active bound somewhere in the horizon.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bound_active_steps: Option<usize>,
    /// ILC-LQR: modal analysis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lqr_modes: Option<LqrModes>,
}

impl RunResult {
    fn failed(spec: &RunSpec, message: String, setup: f64) -> Self {
        Self {
            name: spec.name.clone(),
            kind: spec.kind.as_str(),
            status: "failed".into(),
            iterations: 0,
            trials: 0,
            error_norms: Vec::new(),
            final_error: f64::NAN,
            max_abs_error: f64::NAN,
            seconds: Seconds {
                setup,
                per_iteration: 0.0,
                total: setup,
            },
            message: Some(message),
            tolerance: spec.stop.tolerance,
            max_iterations: spec.stop.max_iterations,
            error_inf: Vec::new(),
            trials_per_iteration: Vec::new(),
            steps: Vec::new(),
            iteration_seconds: Vec::new(),
            snapshots: Vec::new(),
            bound_active_steps: None,
            lqr_modes: None,
        }
    }
    /// Whether the run produced a result (not `failed`).
    pub fn ok(&self) -> bool {
        self.status != "failed"
    }
}

/// Designs a law for a learning run (None for MPC).
///
/// # Errors
/// The law's design error.
pub fn design(
    method: &Method,
    scenario: &Scenario,
) -> Result<Option<Box<dyn LearningLaw>>, ilc_laws::LawError> {
    let nominal = &scenario.nominal;
    Ok(Some(match method {
        Method::Qp(p) => p.design(nominal)?,
        Method::NormOptimal(p) => p.design(nominal)?,
        Method::Lqr { q, r, method } => lqr_params(*q, *r, *method).design(nominal)?,
        Method::Gradient(p) => p.design(nominal)?,
        Method::Pd(p) => p.design(nominal)?,
        Method::Mpc { .. } => return Ok(None),
    }))
}

/// The laws' LQR parameters for config values.
pub fn lqr_params(q: f64, r: f64, method: LqrMethodKind) -> LqrParams {
    LqrParams {
        q,
        r,
        method: match method {
            LqrMethodKind::Structured => LqrMethod::Structured,
            LqrMethodKind::Dare => LqrMethod::Dare,
        },
    }
}

/// The modal analysis of ILC-LQR for weights (q, r) on the scenario's nominal G; `gain` is
/// the scalar mismatch factor when G_actual = gain·G_nominal.
pub fn lqr_modes(scenario: &Scenario, q: f64, r: f64, gain: Option<f64>) -> Option<LqrModes> {
    let g = scenario.nominal.dense().ok()?;
    let lqr = ilc_lqr_gain(g.matrix(), q, r).ok()?;
    let modes = lqr.modes();
    let sv: Vec<f64> = modes.iter().map(|m| m.singular_value).collect();
    let factors: Vec<f64> = modes.iter().map(|m| m.contraction).collect();
    let slowest = factors.iter().copied().fold(0.0, f64::max);
    Some(LqrModes {
        sigma_min: sv.iter().copied().fold(f64::INFINITY, f64::min),
        sigma_max: sv.iter().copied().fold(0.0, f64::max),
        slowest_factor: slowest,
        slowest_factor_actual: gain.map(|g| 1.0 - g * (1.0 - slowest)),
        modes_above_half: factors.iter().filter(|&&f| f > 0.5).count(),
        modes: factors.len(),
    })
}

/// The scalar g with G_actual = g·G_nominal, if the two lifted matrices are proportional
/// (as for the seed's velocity-gain mismatch).
pub fn proportional_gain(scenario: &Scenario) -> Option<f64> {
    let gn = scenario.nominal.dense().ok()?;
    let ga = scenario.actual_dense().ok()?;
    crate::scenario::proportional(ga.matrix(), gn.matrix())
}

fn from_outcome(spec: &RunSpec, outcome: Outcome, setup: f64, loop_seconds: f64) -> RunResult {
    let iterations = outcome.iterations;
    let h = outcome.history;
    RunResult {
        name: spec.name.clone(),
        kind: spec.kind.as_str(),
        status: outcome.status.as_str().into(),
        iterations,
        trials: outcome.trials,
        final_error: h.error_2.last().copied().unwrap_or(f64::NAN),
        max_abs_error: h.error_inf.last().copied().unwrap_or(f64::NAN),
        error_norms: h.error_2,
        seconds: Seconds {
            setup,
            per_iteration: loop_seconds / iterations.max(1) as f64,
            total: setup + loop_seconds,
        },
        message: outcome.message,
        tolerance: spec.stop.tolerance,
        max_iterations: spec.stop.max_iterations,
        error_inf: h.error_inf,
        trials_per_iteration: h.trials,
        steps: h.step,
        iteration_seconds: h.seconds,
        snapshots: outcome.snapshots,
        bound_active_steps: None,
        lqr_modes: None,
    }
}

/// Runs one entry. Never panics on a failing law: a failure is a `failed` result.
pub fn run_one(
    scenario: &Scenario,
    spec: &RunSpec,
    observe: &mut dyn FnMut(usize, f64),
) -> RunResult {
    let started = Instant::now();
    if let Method::Mpc { settings, trials } = &spec.method {
        let mut mpc = match Mpc::new(&scenario.nominal_model, settings.clone()) {
            Ok(m) => m,
            Err(e) => {
                return RunResult::failed(spec, e.to_string(), started.elapsed().as_secs_f64())
            }
        };
        let setup = started.elapsed().as_secs_f64();
        let y_ref = scenario.reference.lifted();
        let mut norms = Vec::new();
        let mut infs = Vec::new();
        let mut snapshots = Vec::new();
        let mut message = None;
        let mut status = "no_learning";
        let mut bound = 0;
        let mut per = Vec::new();
        for k in 0..*trials {
            let t0 = Instant::now();
            let trial =
                match mpc.run_trial(&scenario.actual_model, &scenario.x0, &scenario.reference) {
                    Ok(t) => t,
                    Err(e) => {
                        return RunResult::failed(spec, e.to_string(), setup);
                    }
                };
            per.push(t0.elapsed().as_secs_f64());
            match trial.status {
                MpcStatus::Completed => {}
                MpcStatus::QpFailed {
                    first_step,
                    count,
                    status: qs,
                } => {
                    message = Some(format!(
                        "{count} steps had no QP solution (first at step {first_step}: {qs:?}); the clipped unconstrained input was applied"
                    ));
                }
                MpcStatus::NonFiniteState { step } => {
                    message = Some(format!("the actual state became non-finite at step {step}"));
                    status = "diverged";
                }
            }
            let e2 = if trial.outputs.len() == y_ref.len() {
                error_norm(y_ref, &trial.outputs)
            } else {
                trial.error_norm_2
            };
            norms.push(e2);
            infs.push(trial.error_norm_inf);
            bound = trial.bound_active_steps;
            observe(k, e2);
            if k == 0 || k + 1 == *trials {
                snapshots.push(Snapshot {
                    iteration: k,
                    u: trial.inputs.clone(),
                    y: trial.outputs.clone(),
                });
            }
            if status == "diverged" {
                break;
            }
        }
        let total = started.elapsed().as_secs_f64();
        let ntr = norms.len();
        return RunResult {
            name: spec.name.clone(),
            kind: spec.kind.as_str(),
            status: status.into(),
            iterations: 0,
            trials: ntr,
            final_error: norms.last().copied().unwrap_or(f64::NAN),
            max_abs_error: infs.last().copied().unwrap_or(f64::NAN),
            error_norms: norms,
            seconds: Seconds {
                setup,
                per_iteration: (total - setup) / ntr.max(1) as f64,
                total,
            },
            message,
            tolerance: spec.stop.tolerance,
            max_iterations: 0,
            error_inf: infs,
            trials_per_iteration: (1..=ntr).collect(),
            steps: vec![None; ntr],
            iteration_seconds: per,
            snapshots,
            bound_active_steps: Some(bound),
            lqr_modes: None,
        };
    }
    let mut law = match design(&spec.method, scenario) {
        Ok(Some(l)) => l,
        Ok(None) => return RunResult::failed(spec, "no law".into(), 0.0),
        Err(e) => {
            return RunResult::failed(
                spec,
                format!("design: {e}"),
                started.elapsed().as_secs_f64(),
            )
        }
    };
    let setup = started.elapsed().as_secs_f64();
    let mut plant =
        match SimulatedPlant::new(&scenario.actual_model, scenario.config.steps, &scenario.x0) {
            Ok(p) => p,
            Err(e) => return RunResult::failed(spec, e.to_string(), setup),
        };
    let t0 = Instant::now();
    let outcome = TrialLoop::new(spec.stop).run_observed(
        law.as_mut(),
        &mut plant,
        scenario.reference.lifted(),
        &scenario.initial.u0,
        observe,
    );
    let loop_seconds = t0.elapsed().as_secs_f64();
    match outcome {
        Ok(o) => {
            let mut r = from_outcome(spec, o, setup, loop_seconds);
            if let Method::Lqr { q, r: rw, .. } = spec.method {
                r.lqr_modes = lqr_modes(scenario, q, rw, proportional_gain(scenario));
            }
            r
        }
        Err(e) => RunResult::failed(spec, e.to_string(), setup),
    }
}

/// Runs all entries, in parallel (rayon; faer kept sequential inside the workers).
/// `observer(i)` gives the progress callback of run `i`.
pub fn run_all<F>(scenario: &Scenario, observer: F) -> Vec<RunResult>
where
    F: Fn(usize) -> Box<dyn FnMut(usize, f64) + Send> + Sync,
{
    let runs = &scenario.config.runs;
    // The longest runs first, so that two cores finish together.
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(cost_hint(&runs[i])));
    let mut results: Vec<(usize, RunResult)> = order
        .par_iter()
        .map(|&i| {
            faer::set_global_parallelism(faer::Par::Seq);
            let mut obs = observer(i);
            (i, run_one(scenario, &runs[i], &mut *obs))
        })
        .collect();
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

fn cost_hint(spec: &RunSpec) -> usize {
    match spec.kind {
        RunKind::Gradient => 2 * spec.stop.max_iterations,
        RunKind::Lqr | RunKind::NormOptimal => spec.stop.max_iterations + 200,
        RunKind::Mpc => 300,
        RunKind::Qp | RunKind::Pd => spec.stop.max_iterations.min(50),
    }
}
