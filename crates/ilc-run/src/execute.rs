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
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Wall times of a run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default)]
pub struct Seconds {
    /// Designing the law (factorizations, Riccati) or building the MPC.
    pub setup: f64,
    /// Mean time per iteration (ILC: update + trial; MPC: per trial).
    pub per_iteration: f64,
    /// Setup plus all iterations.
    pub total: f64,
}

/// The modal picture of ILC-LQR (from the SVD of G_nominal).
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// A `failed` result with no history (the law could not be designed, the scenario could
    /// not be built, ...).
    pub fn failed(spec: &RunSpec, message: String, setup: f64) -> Self {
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
    let dense = match method {
        Method::Qp(p) => p.solver != ilc_laws::InverseSolver::Recursion,
        Method::NormOptimal(_) | Method::Lqr { .. } => true,
        _ => false,
    };
    if dense {
        if let Err(e) = scenario.dense_allowed() {
            return Err(ilc_laws::LawError::Unsupported(e.to_string()));
        }
    }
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
    scenario.dense_allowed().ok()?;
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
    scenario.dense_allowed().ok()?;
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

/// As [`run_one`], and a panic inside the run (a bug) becomes a `failed` result too, so the
/// other runs of the batch go on.
pub fn run_guarded(
    scenario: &Scenario,
    spec: &RunSpec,
    observe: &mut dyn FnMut(usize, f64),
) -> RunResult {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_one(scenario, spec, observe)
    })) {
        Ok(r) => r,
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            RunResult::failed(spec, format!("internal error (panic): {what}"), 0.0)
        }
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
            (i, run_guarded(scenario, &runs[i], &mut *obs))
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

// ---------------------------------------------------------------------------------------------
// `ilc run`: a batch of configs, written so that nothing half-done is ever taken for a result

/// The options of `ilc run`.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions<'a> {
    /// Config files.
    pub configs: &'a [std::path::PathBuf],
    /// `--out`.
    pub out: Option<&'a Path>,
    /// `--quiet`.
    pub quiet: bool,
    /// `--no-plots`.
    pub no_plots: bool,
    /// `--set KEY=VALUE` overrides.
    pub set: &'a [String],
    /// `--max-iterations`.
    pub max_iterations: Option<usize>,
    /// `--force`: replace an existing output folder whole.
    pub force: bool,
    /// `--resume`: keep the complete runs of an existing output folder, run the others.
    pub resume: bool,
}

/// The file a run's folder gets last: the run's full record. A run folder without it is not
/// a result (it cannot exist under its final name: run folders are built under a hidden
/// temporary name and renamed).
pub const RUN_MARKER: &str = "run.json";

use crate::cli::{load_with_overrides, InputError};
use crate::config::{Config, Loaded};
use crate::output::{self, ContractionSummary, Summary};
use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// `ilc run`: validates every config (exit 2 before anything is written), checks the output
/// folders, then runs the configs one after the other. Returns the exit code: 0 when every
/// run of every config completed, 1 otherwise.
///
/// # Errors
/// [`InputError`] for invalid input (configs, overrides, output folders); I/O failures.
pub fn run_command(o: &RunOptions<'_>) -> Result<i32> {
    if o.force && o.resume {
        return Err(InputError(
            "--force and --resume exclude each other (--force replaces the folder, --resume completes it)"
                .into(),
        )
        .into());
    }
    let mut jobs: Vec<(PathBuf, Loaded, PathBuf)> = Vec::new();
    for path in o.configs {
        let mut loaded = load_with_overrides(path, o.set)?;
        if let Some(cap) = o.max_iterations {
            for r in &mut loaded.config.runs {
                r.stop.max_iterations = r.stop.max_iterations.min(cap);
                if let Method::Mpc { trials, .. } = &mut r.method {
                    *trials = (*trials).min(cap.max(1));
                }
            }
        }
        let name = loaded.config.name.clone();
        let dir = match o.out {
            Some(out) if o.configs.len() > 1 => out.join(&name),
            Some(out) => out.to_path_buf(),
            None => Path::new("results").join(&name),
        };
        if let Some((other, _, _)) = jobs.iter().find(|(_, _, d)| *d == dir) {
            return Err(InputError(format!(
                "{}: writes to {} like {} (both are named {name:?}); give them different names",
                path.display(),
                dir.display(),
                other.display()
            ))
            .into());
        }
        jobs.push((path.clone(), loaded, dir));
    }
    for (_, _, dir) in &jobs {
        check_target(dir, o)?;
    }
    let mut all_ok = true;
    for (path, loaded, dir) in &jobs {
        all_ok &= run_config(path, loaded, dir, o)?;
    }
    Ok(if all_ok { 0 } else { 1 })
}

/// Checks, before anything is written, that `dir` can be written and that the policy for an
/// existing folder allows it: refused unless `--force` (replace) or `--resume` (complete).
fn check_target(dir: &Path, o: &RunOptions<'_>) -> Result<(), InputError> {
    let shown = dir.display();
    let exists = match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => {
            return Err(InputError(format!(
                "output folder {shown}: exists and is not a folder"
            )))
        }
        Ok(_) => {
            let nonempty = std::fs::read_dir(dir)
                .map_err(|e| InputError(format!("output folder {shown}: cannot be read: {e}")))?
                .next()
                .is_some();
            if nonempty && !o.force && !o.resume {
                return Err(InputError(format!(
                    "output folder {shown}: already exists and is not empty; pass --force to replace it or --resume to keep its complete runs"
                )));
            }
            true
        }
        Err(_) => false,
    };
    // The folder itself, or (for --force, which builds a sibling, and for a new folder) the
    // nearest existing ancestor, must take a new file.
    let mut probe_dir = if exists && !o.force {
        dir.to_path_buf()
    } else {
        parent_of(dir)
    };
    loop {
        match std::fs::metadata(&probe_dir) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return Err(InputError(format!(
                    "output folder {shown}: cannot be created: {} is not a folder",
                    probe_dir.display()
                )))
            }
            Err(_) => probe_dir = parent_of(&probe_dir),
        }
    }
    let probe = probe_dir.join(format!(".ilc-write-probe-{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            std::fs::remove_file(&probe).ok();
            Ok(())
        }
        Err(e) => Err(InputError(format!(
            "output folder {shown}: cannot write in {}: {e}",
            probe_dir.display()
        ))),
    }
}

fn parent_of(p: &Path) -> PathBuf {
    match p.parent() {
        Some(q) if !q.as_os_str().is_empty() => q.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// `parent/.<name>.<tag>-<pid>`: a hidden sibling of `dir`.
fn sibling(dir: &Path, tag: &str) -> Result<PathBuf> {
    let name = dir
        .file_name()
        .with_context(|| format!("{}: cannot replace a folder without a name", dir.display()))?;
    Ok(parent_of(dir).join(format!(
        ".{}.{tag}-{}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// Whether a file name is one of ours in the making (a temporary file or folder).
fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && (name.contains(".tmp-") || name.contains(".partial-"))
}

/// Removes what a killed run left behind in `dir`: hidden temporary files and run folders.
fn remove_leftovers(dir: &Path) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if is_temporary(&name) {
            let p = e.path();
            if p.is_dir() {
                std::fs::remove_dir_all(&p).ok();
            } else {
                std::fs::remove_file(&p).ok();
            }
        }
    }
}

/// Removes the hidden staging siblings of `dir` (`--force`) of processes that are gone.
fn remove_stale_siblings(dir: &Path) {
    let Some(name) = dir.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    for e in std::fs::read_dir(parent_of(dir))
        .into_iter()
        .flatten()
        .flatten()
    {
        let f = e.file_name().to_string_lossy().into_owned();
        for tag in [".partial-", ".old-"] {
            let prefix = format!(".{name}{tag}");
            if let Some(pid) = f.strip_prefix(&prefix) {
                let gone = cfg!(target_os = "linux")
                    && pid.parse::<u32>().is_ok()
                    && !Path::new("/proc").join(pid).exists();
                if gone {
                    std::fs::remove_dir_all(e.path()).ok();
                }
            }
        }
    }
}

fn progress(quiet: bool) -> MultiProgress {
    if quiet || !std::io::stderr().is_terminal() {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    } else {
        MultiProgress::new()
    }
}

/// A finished run: its index, result, and whether its folder was written.
type Finished = (usize, RunResult, Result<()>);

/// Runs one config into `dir`; returns whether every run completed.
fn run_config(path: &Path, loaded: &Loaded, dir: &Path, o: &RunOptions<'_>) -> Result<bool> {
    let started = Instant::now();
    remove_stale_siblings(dir);
    let replacing = o.force && dir.exists();
    let work = if replacing {
        let stage = sibling(dir, "partial")?;
        if stage.exists() {
            std::fs::remove_dir_all(&stage).ok();
        }
        stage
    } else {
        dir.to_path_buf()
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    remove_leftovers(&work);
    let config = &loaded.config;
    let scenario = match crate::cli::build_scenario(loaded) {
        Ok(s) => s,
        Err(e) => {
            let reason = format!("{e:#}");
            let results: Vec<RunResult> = config
                .runs
                .iter()
                .map(|r| RunResult::failed(r, format!("scenario: {reason}"), 0.0))
                .collect();
            let summary = Summary {
                name: &config.name,
                config: path.display().to_string(),
                dt: config.dt,
                steps: config.steps,
                initial_input: None,
                scenario_error: Some(reason.clone()),
                contraction: None,
                contraction_error: None,
                runs: &results,
                failed_runs: results.iter().map(|r| r.name.as_str()).collect(),
                resumed_runs: Vec::new(),
                wall_seconds: started.elapsed().as_secs_f64(),
            };
            let json = serde_json::to_vec_pretty(&summary).context("encoding summary.json")?;
            output::write_atomic(&work.join("summary.json"), &json)?;
            if replacing {
                replace_dir(&work, dir)?;
            }
            if !o.quiet {
                println!(
                    "{}: the scenario could not be built: {reason}\nall {} runs are marked failed in {}",
                    config.name,
                    results.len(),
                    dir.join("summary.json").display()
                );
            }
            eprintln!(
                "error: {reason} (every run of {} failed; summary.json written)",
                config.name
            );
            return Ok(false);
        }
    };
    let m = scenario.nominal_model.n_inputs();
    let u0 = &scenario.initial.u0;
    output::write_atomic(
        &work.join("u0.npy"),
        &output::npy_2d(u0, u0.len() / m.max(1), m)?,
    )?;
    let p = scenario.nominal_model.n_outputs();
    let y_ref = scenario.reference.lifted();
    output::write_atomic(
        &work.join("y_ref.npy"),
        &output::npy_2d(y_ref, y_ref.len() / p.max(1), p)?,
    )?;

    let runs = &scenario.config.runs;
    let prints: Vec<String> = runs.iter().map(|r| fingerprint(config, r)).collect();
    let mut results: Vec<Option<RunResult>> = runs
        .iter()
        .zip(&prints)
        .map(|(r, fp)| {
            if o.resume {
                load_record(&work.join(&r.name), r, fp)
            } else {
                None
            }
        })
        .collect();
    let resumed: Vec<usize> = (0..runs.len()).filter(|&i| results[i].is_some()).collect();
    let mut todo: Vec<usize> = (0..runs.len()).filter(|&i| results[i].is_none()).collect();
    todo.sort_by_key(|&i| std::cmp::Reverse(cost_hint(&runs[i])));

    let multi = progress(o.quiet);
    let bars: Vec<ProgressBar> = runs
        .iter()
        .map(|r| {
            let len = match r.method {
                Method::Mpc { trials, .. } => trials as u64,
                _ => r.stop.max_iterations as u64,
            };
            let bar = multi.add(ProgressBar::new(len));
            if let Ok(style) =
                ProgressStyle::with_template("{prefix:>12} {bar:30} {pos}/{len} {msg}")
            {
                bar.set_style(style);
            }
            bar.set_prefix(r.name.clone());
            bar
        })
        .collect();
    let (contraction, fresh): (Result<ilc_model::Contraction>, Vec<Finished>) = rayon::join(
        || {
            faer::set_global_parallelism(faer::Par::Seq);
            scenario.contraction()
        },
        || {
            todo.par_iter()
                .map(|&i| {
                    faer::set_global_parallelism(faer::Par::Seq);
                    let bar = bars[i].clone();
                    let mut observe = move |k: usize, e: f64| {
                        if k % 16 == 0 {
                            bar.set_position(k as u64);
                            bar.set_message(format!("‖e‖₂ = {e:.3e}"));
                        }
                    };
                    let r = run_guarded(&scenario, &runs[i], &mut observe);
                    // Written as soon as it is done: a run finished before a kill is kept.
                    let w = write_run(&work, &scenario, &r, &prints[i]);
                    (i, r, w)
                })
                .collect()
        },
    );
    let mut write_errors = Vec::new();
    for (i, r, w) in fresh {
        if let Err(e) = w {
            write_errors.push(format!("{}: {e:#}", r.name));
        }
        results[i] = Some(r);
    }
    let results: Vec<RunResult> = results
        .into_iter()
        .zip(runs)
        .map(|(r, spec)| r.unwrap_or_else(|| RunResult::failed(spec, "not run".into(), 0.0)))
        .collect();
    for (bar, r) in bars.iter().zip(&results) {
        bar.set_position(r.iterations.max(r.trials.min(1)) as u64);
        bar.finish_with_message(format!("{} ‖e‖₂ = {:.3e}", r.status, r.final_error));
    }
    let _ = multi.clear();
    let (contraction, contraction_error) = match contraction {
        Ok(c) => (Some(ContractionSummary::from(c)), None),
        Err(e) => (None, Some(format!("{e:#}"))),
    };
    if !o.no_plots {
        if let Err(e) = crate::plot::scenario_figures(&work, &scenario, &results) {
            write_errors.push(format!("figures: {e:#}"));
        }
    }
    let report = output::report_md(&scenario, contraction.as_ref(), &results);
    output::write_atomic(&work.join("report.md"), report.as_bytes())?;
    let summary = Summary {
        name: &config.name,
        config: path.display().to_string(),
        dt: config.dt,
        steps: config.steps,
        initial_input: Some(&scenario.initial),
        scenario_error: None,
        contraction,
        contraction_error,
        runs: &results,
        failed_runs: results
            .iter()
            .filter(|r| !r.ok())
            .map(|r| r.name.as_str())
            .collect(),
        resumed_runs: resumed.iter().map(|&i| runs[i].name.as_str()).collect(),
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_vec_pretty(&summary).context("encoding summary.json")?;
    // Last: a folder with summary.json is complete.
    output::write_atomic(&work.join("summary.json"), &json)?;
    if replacing {
        replace_dir(&work, dir)?;
    }
    if !o.quiet {
        print!("{}", output::table(&results));
        for r in &results {
            if let Some(msg) = &r.message {
                println!("  {} {}: {msg}", r.name, r.status);
            }
        }
        if !resumed.is_empty() {
            println!(
                "kept from the earlier run (--resume): {}",
                summary.resumed_runs.join(", ")
            );
        }
        println!("results in {}", dir.display());
    }
    for r in results.iter().filter(|r| !r.ok()) {
        eprintln!(
            "run {} failed: {} (the other runs' results are intact)",
            r.name,
            r.message.as_deref().unwrap_or("?")
        );
    }
    for e in &write_errors {
        eprintln!("error writing {e}");
    }
    Ok(results.iter().all(RunResult::ok) && write_errors.is_empty())
}

/// Puts the finished `stage` folder in the place of `dir`: `dir` is renamed aside, `stage`
/// renamed in, the old folder removed. A kill at any point leaves `dir` either the old or the
/// new complete folder (or, between the two renames, absent, with both kept aside).
fn replace_dir(stage: &Path, dir: &Path) -> Result<()> {
    let old = sibling(dir, "old")?;
    let had_old = dir.exists();
    if had_old {
        std::fs::rename(dir, &old).with_context(|| format!("moving {} aside", dir.display()))?;
    }
    if let Err(e) = std::fs::rename(stage, dir) {
        if had_old {
            std::fs::rename(&old, dir).ok();
        }
        return Err(e)
            .with_context(|| format!("renaming {} to {}", stage.display(), dir.display()));
    }
    if had_old {
        std::fs::remove_dir_all(&old).ok();
    }
    Ok(())
}

/// Writes a run's files into `work/.<run>.partial-<pid>/`, the record [`RUN_MARKER`] last,
/// and renames the folder to `work/<run>/` (replacing an older one).
fn write_run(work: &Path, scenario: &Scenario, r: &RunResult, fingerprint: &str) -> Result<()> {
    let target = work.join(&r.name);
    let stage = work.join(format!(".{}.partial-{}", r.name, std::process::id()));
    let result = (|| -> Result<()> {
        if stage.exists() {
            std::fs::remove_dir_all(&stage)?;
        }
        output::write_run_files_in(&stage, scenario, r)?;
        let record = RunRecord::new(r, fingerprint);
        let json = serde_json::to_vec(&record).context("encoding run.json")?;
        output::write_atomic(&stage.join(RUN_MARKER), &json)?;
        if target.exists() {
            std::fs::remove_dir_all(&target)
                .with_context(|| format!("removing the old {}", target.display()))?;
        }
        std::fs::rename(&stage, &target)
            .with_context(|| format!("renaming to {}", target.display()))?;
        Ok(())
    })();
    if result.is_err() {
        std::fs::remove_dir_all(&stage).ok();
    }
    result
}

/// A stable fingerprint (FNV-1a, 64 bit) of everything a run's result depends on: the run
/// spec and the scenario's keys (not the other runs, not the name).
pub fn fingerprint(config: &Config, spec: &RunSpec) -> String {
    let text = format!(
        "{}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}",
        env!("CARGO_PKG_VERSION"),
        spec,
        config.dt,
        config.steps,
        config.nominal,
        config.actual,
        config.initial_state,
        config.reference,
        config.initial_input
    );
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn enc(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

fn dec(v: Vec<Option<f64>>) -> Vec<f64> {
    v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()
}

/// A stored snapshot (non-finite values as `null`).
#[derive(Debug, Serialize, Deserialize)]
struct StoredSnapshot {
    iteration: usize,
    u: Vec<Option<f64>>,
    y: Vec<Option<f64>>,
}

/// `<run>/run.json`: everything a [`RunResult`] holds (non-finite numbers as `null`), with the
/// fingerprint of the config it was computed for. Written last; `--resume` keeps a run whose
/// record reads back with the current fingerprint.
#[derive(Debug, Serialize, Deserialize)]
struct RunRecord {
    format: u32,
    fingerprint: String,
    name: String,
    status: String,
    iterations: usize,
    trials: usize,
    error_norms: Vec<Option<f64>>,
    error_inf: Vec<Option<f64>>,
    trials_per_iteration: Vec<usize>,
    steps: Vec<Option<f64>>,
    iteration_seconds: Vec<f64>,
    seconds: Seconds,
    message: Option<String>,
    snapshots: Vec<StoredSnapshot>,
    bound_active_steps: Option<usize>,
    lqr_modes: Option<LqrModes>,
}

impl RunRecord {
    fn new(r: &RunResult, fingerprint: &str) -> Self {
        Self {
            format: 1,
            fingerprint: fingerprint.into(),
            name: r.name.clone(),
            status: r.status.clone(),
            iterations: r.iterations,
            trials: r.trials,
            error_norms: enc(&r.error_norms),
            error_inf: enc(&r.error_inf),
            trials_per_iteration: r.trials_per_iteration.clone(),
            steps: r
                .steps
                .iter()
                .map(|s| s.filter(|x| x.is_finite()))
                .collect(),
            iteration_seconds: r.iteration_seconds.clone(),
            seconds: r.seconds,
            message: r.message.clone(),
            snapshots: r
                .snapshots
                .iter()
                .map(|s| StoredSnapshot {
                    iteration: s.iteration,
                    u: enc(&s.u),
                    y: enc(&s.y),
                })
                .collect(),
            bound_active_steps: r.bound_active_steps,
            lqr_modes: r.lqr_modes.clone(),
        }
    }
}

/// The result stored in `run_dir` if it is complete and was computed for `fingerprint`.
fn load_record(run_dir: &Path, spec: &RunSpec, fingerprint: &str) -> Option<RunResult> {
    let bytes = std::fs::read(run_dir.join(RUN_MARKER)).ok()?;
    let rec: RunRecord = serde_json::from_slice(&bytes).ok()?;
    if rec.format != 1 || rec.fingerprint != fingerprint || rec.name != spec.name {
        return None;
    }
    if !run_dir.join("history.csv").is_file() {
        return None;
    }
    let error_norms = dec(rec.error_norms);
    let error_inf = dec(rec.error_inf);
    Some(RunResult {
        name: rec.name,
        kind: spec.kind.as_str(),
        status: rec.status,
        iterations: rec.iterations,
        trials: rec.trials,
        final_error: error_norms.last().copied().unwrap_or(f64::NAN),
        max_abs_error: error_inf.last().copied().unwrap_or(f64::NAN),
        error_norms,
        seconds: rec.seconds,
        message: rec.message,
        tolerance: spec.stop.tolerance,
        max_iterations: match spec.method {
            Method::Mpc { .. } => 0,
            _ => spec.stop.max_iterations,
        },
        error_inf,
        trials_per_iteration: rec.trials_per_iteration,
        steps: rec.steps,
        iteration_seconds: rec.iteration_seconds,
        snapshots: rec
            .snapshots
            .into_iter()
            .map(|s| Snapshot {
                iteration: s.iteration,
                u: dec(s.u),
                y: dec(s.y),
            })
            .collect(),
        bound_active_steps: rec.bound_active_steps,
        lqr_modes: rec.lqr_modes,
    })
}
