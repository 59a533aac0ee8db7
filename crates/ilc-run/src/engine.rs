//! Running `[[run]]` entries on a built scenario: one run, one run guarded against panics (a
//! bug in one run is that run's failure, never the batch's), and all runs in parallel.
use crate::methods::{learn, Failure, Finished, RunSpec, Runs, SharedDesign};
use crate::noise::{MonteCarlo, NoiseSpec, Stream, TrialRecord};
use crate::record::{RunResult, Seconds, Stage};
use crate::scenario::Scenario;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// The result of a run that never started (the scenario could not be built, a resume left
/// it out, …).
pub fn failed(spec: &RunSpec, stage: Stage, reason: String) -> RunResult {
    RunResult::failed(
        &spec.name,
        spec.method.kind(),
        stage,
        reason,
        0.0,
        limits(spec),
    )
}

/// (tolerance, iteration cap) as reported for a run.
fn limits(spec: &RunSpec) -> (f64, usize) {
    let cap = if spec.method.learns() {
        spec.stop.max_iterations
    } else {
        0
    };
    (spec.stop.tolerance, cap)
}

/// The scenario a `design = "identified"` run designs on, with the method's model check on
/// the identified model (e.g. ILC-QP's refusal of a non-minimum-phase G): the config's check
/// could not see it, as it exists only after the identification trials. `ilc run` and `ilc
/// learn` both come here.
///
/// # Errors
/// The stage and the reason, for a failed run.
pub fn on_identified(
    scenario: &Scenario,
    spec: &RunSpec,
    design: &crate::scenario::IdentifiedDesign,
) -> Result<Scenario, (Stage, String)> {
    let s = scenario
        .with_identified(design)
        .map_err(|e| (Stage::Scenario, e.to_string()))?;
    spec.method.check_model(&s.nominal_model).map_err(|r| {
        (
            Stage::Design,
            format!("on the identified model: {}: {}", r.key, r.message),
        )
    })?;
    Ok(s)
}

/// Runs one entry. A method that cannot produce a result gives a failed [`RunResult`].
pub fn run_one(
    scenario: &Scenario,
    spec: &RunSpec,
    observe: &mut dyn FnMut(usize, f64),
) -> RunResult {
    let started = Instant::now();
    let method = &spec.method;
    let kind = method.kind();
    let fail = |stage: Stage, reason: String| {
        RunResult::failed(&spec.name, kind, stage, reason, 0.0, limits(spec))
    };
    let own = match scenario.for_signal(spec.signal) {
        Ok(s) => s,
        Err(e) => return fail(Stage::Scenario, e.to_string()),
    };
    let scenario: &Scenario = own.as_ref().unwrap_or(scenario);
    let identified = match spec.design {
        crate::methods::Design::Nominal => None,
        crate::methods::Design::Identified => {
            match scenario
                .identified()
                .map_err(|e| (Stage::Scenario, format!("identification: {e}")))
                .and_then(|design| on_identified(scenario, spec, &design))
            {
                Ok(s) => Some(s),
                Err((stage, reason)) => return fail(stage, reason),
            }
        }
    };
    let scenario: &Scenario = identified.as_ref().unwrap_or(scenario);
    if method.needs_dense_for(scenario) {
        if let Err(e) = scenario.dense_allowed() {
            return fail(Stage::Design, format!("design: {e}"));
        }
    }
    let mut result = match &scenario.spec.noise {
        Some(noise) if scenario.stream.is_none() => monte_carlo(scenario, spec, noise, observe),
        _ => single(scenario, (spec, None), observe, started),
    };
    if identified.is_some() {
        if let Ok(design) = scenario.identified() {
            result
                .extras
                .insert("identification".into(), design.summary());
        }
    }
    result
}

/// One run on one plant (the noise-free one, or one Monte Carlo stream's).
fn single(
    scenario: &Scenario,
    (spec, shared): (&RunSpec, Option<&SharedDesign>),
    observe: &mut dyn FnMut(usize, f64),
    started: Instant,
) -> RunResult {
    let method = &spec.method;
    let kind = method.kind();
    let ran = match method.runs() {
        Runs::Law(law) => match scenario.actual_plant() {
            Ok(mut plant) => learn(
                scenario,
                (&spec.stop, spec.schedule),
                (law, shared),
                plant.as_mut(),
                observe,
            ),
            Err(e) => Err(Failure {
                stage: Stage::Trial,
                reason: e.to_string(),
                setup: 0.0,
            }),
        },
        Runs::Itself(direct) => direct.run(scenario, &spec.stop, spec.trial_cap, observe),
    };
    match ran {
        Ok(done) => completed(scenario, spec, done, started.elapsed().as_secs_f64()),
        Err(f) => {
            let mut r =
                RunResult::failed(&spec.name, kind, f.stage, f.reason, f.setup, limits(spec));
            // the trials and updates before the failure are part of the run's time
            r.seconds.total = started.elapsed().as_secs_f64();
            r.seconds.other = (r.seconds.total - f.setup).max(0.0);
            r
        }
    }
}

/// The result of a method that finished in `total` seconds.
pub fn completed(scenario: &Scenario, spec: &RunSpec, mut done: Finished, total: f64) -> RunResult {
    done.trace.input_channels = scenario.nominal_model.n_inputs();
    // history.seconds[k] is iteration k's update plus its trial (a law's entry 0 is the trial
    // of u_0, not an iteration) or MPC's trial k.
    let clocked = &done.trace.history.seconds;
    let per_step = if spec.method.learns() {
        clocked.get(1..).unwrap_or_default()
    } else {
        clocked.as_slice()
    };
    let (tolerance, max_iterations) = limits(spec);
    let seconds = Seconds::from_steps(done.setup, per_step, total);
    let mut r = RunResult {
        name: spec.name.clone(),
        kind: spec.method.kind(),
        status: done.status,
        trace: done.trace,
        seconds,
        tolerance,
        max_iterations,
        extras: done.extras,
    };
    if spec.method.learns() && scenario.guard().is_active() {
        r.extras
            .insert("guard".into(), crate::guard::summary(scenario.guard(), &r));
    }
    crate::diagnosis::annotate(scenario, &mut r);
    r
}

/// The run repeated on S independent noise streams, in parallel; the result is stream 0's
/// with `monte_carlo` (the statistics over all S) among its extras. Streams are collected in
/// index order, so the statistics do not depend on the thread count.
fn monte_carlo(
    scenario: &Scenario,
    spec: &RunSpec,
    noise: &Arc<NoiseSpec>,
    observe: &mut dyn FnMut(usize, f64),
) -> RunResult {
    let started = Instant::now();
    // Only stream 0's result is kept whole (it is the run's representative); the others keep
    // their main trials' records, so memory does not grow with S times a trace.
    // The streams differ in their noise only: one design serves them all.
    let shared = match spec.method.runs() {
        Runs::Law(law) => SharedDesign::of(scenario, law),
        Runs::Itself(_) => None,
    };
    let shared = shared.as_ref();
    let (results, streams): (Vec<Option<RunResult>>, Vec<Vec<TrialRecord>>) = (0..noise.seeds)
        .into_par_iter()
        .map(|i| {
            let stream = Stream::new(Arc::clone(noise), &spec.name, i);
            let log = Arc::clone(&stream.log);
            let r = match scenario.with_stream(stream) {
                Ok(view) => single(&view, (spec, shared), &mut |_, _| {}, Instant::now()),
                Err(e) => failed(spec, Stage::Scenario, e.to_string()),
            };
            let main = log.lock().map(|l| main_trials(&r, &l)).unwrap_or_default();
            ((i == 0).then_some(r), main)
        })
        .unzip();
    let mc = MonteCarlo::from_streams(&streams);
    let Some(mut first) = results.into_iter().next().flatten() else {
        return failed(spec, Stage::Scenario, "no Monte Carlo seeds".into());
    };
    for (k, e) in first.error_norms().iter().enumerate() {
        observe(k, *e);
    }
    if let Ok(v) = serde_json::to_value(&mc) {
        first.extras.insert("monte_carlo".into(), v);
    }
    let total = started.elapsed().as_secs_f64();
    first.seconds.other += total - first.seconds.total;
    first.seconds.total = total;
    first
}

/// The records of a run's main trials (the ones its history counts), without a law's extra
/// trials: main trial k is trial number `history.trials[k]` of the stream.
fn main_trials(r: &RunResult, log: &[TrialRecord]) -> Vec<TrialRecord> {
    r.trace
        .history
        .trials
        .iter()
        .filter_map(|&t| t.checked_sub(1).and_then(|i| log.get(i).copied()))
        .collect()
}

/// As [`run_one`], and a panic inside the run (a bug) becomes a failed result too, so the
/// other runs of the batch (or the other points of a sweep) go on.
pub fn run_guarded(
    scenario: &Scenario,
    spec: &RunSpec,
    observe: &mut dyn FnMut(usize, f64),
) -> RunResult {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_one(scenario, spec, observe)
    })) {
        Ok(r) => r,
        Err(p) => failed(
            spec,
            Stage::Panic,
            format!("internal error (panic): {}", panic_text(p.as_ref())),
        ),
    }
}

/// The message of a caught panic.
pub fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The order to start runs in: the longest first, so that two cores finish together.
pub fn schedule(runs: &[RunSpec], which: impl IntoIterator<Item = usize>) -> Vec<usize> {
    let mut order: Vec<usize> = which.into_iter().collect();
    order.sort_by_key(|&i| std::cmp::Reverse(runs[i].method.cost_hint(&runs[i].stop)));
    order
}

/// Runs all entries, in parallel (rayon). faer itself runs sequentially (the workspace builds
/// it without its `rayon` feature), so the results do not depend on the thread count.
/// `observer(i)` gives the progress callback of run `i`.
pub fn run_all<F>(scenario: &Scenario, runs: &[RunSpec], observer: F) -> Vec<RunResult>
where
    F: Fn(usize) -> Box<dyn FnMut(usize, f64) + Send> + Sync,
{
    let order = schedule(runs, 0..runs.len());
    let mut results: Vec<(usize, RunResult)> = order
        .par_iter()
        .map(|&i| {
            let mut obs = observer(i);
            (i, run_guarded(scenario, &runs[i], &mut *obs))
        })
        .collect();
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}
