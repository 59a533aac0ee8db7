//! `ilc run`: a batch of configs, each run into its folder so that nothing half-done is ever
//! taken for a result (see [`crate::results::store`]).
use crate::engine::{self, run_guarded};
use crate::figures;
use crate::record::{RunResult, Stage};
use crate::results::store::{
    fingerprint, load_record, parent_of, remove_leftovers, remove_stale_siblings, replace_dir,
    sibling, write_run,
};
use crate::results::{self, ContractionSummary, Summary};
use crate::scenario::Scenario;
use crate::schema::{load_with_overrides, InputError, Loaded};
use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// `--exact-certificates`: dense SVDs for the contraction certificate at any size.
    pub exact_certificates: bool,
}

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
                r.trial_cap = Some(cap);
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
    for w in &config.warnings {
        eprintln!("warning: {w}");
    }
    let scenario = match build_scenario(loaded) {
        Ok(mut s) => {
            s.exact_certificates = o.exact_certificates;
            s
        }
        Err(e) => {
            let reason = e.to_string();
            let results: Vec<RunResult> = config
                .runs
                .iter()
                .map(|r| engine::failed(r, Stage::Scenario, format!("scenario: {reason}")))
                .collect();
            let summary = Summary {
                name: &config.name,
                config: path.display().to_string(),
                dt: config.scenario.dt,
                steps: config.scenario.steps,
                initial_input: None,
                scenario_error: Some(reason.clone()),
                contraction: None,
                contraction_error: None,
                runs: &results,
                failed_runs: results.iter().map(|r| r.name.as_str()).collect(),
                resumed_runs: Vec::new(),
                warnings: &config.warnings,
                wall_seconds: started.elapsed().as_secs_f64(),
            };
            finish(&work, dir, replacing, &summary)?;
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
    results::write_atomic(
        &work.join("u0.npy"),
        &results::npy_2d(u0, u0.len() / m.max(1), m)?,
    )?;
    let p = scenario.nominal_model.n_outputs();
    let y_ref = scenario.reference.lifted();
    results::write_atomic(
        &work.join("y_ref.npy"),
        &results::npy_2d(y_ref, y_ref.len() / p.max(1), p)?,
    )?;

    let runs = &config.runs;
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
    let todo = engine::schedule(runs, (0..runs.len()).filter(|&i| results[i].is_none()));

    let multi = progress(o.quiet);
    let bars: Vec<ProgressBar> = runs
        .iter()
        .map(|r| {
            let len = r.method.planned(&r.stop, r.trial_cap) as u64;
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
    let (contraction, fresh): (Result<_>, Vec<Finished>) = rayon::join(
        || scenario.certificate(),
        || {
            todo.par_iter()
                .map(|&i| {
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
        .map(|(r, spec)| r.unwrap_or_else(|| engine::failed(spec, Stage::NotRun, "not run".into())))
        .collect();
    for (bar, r) in bars.iter().zip(&results) {
        bar.set_position(r.iterations().max(r.trials().min(1)) as u64);
        bar.finish_with_message(format!("{} ‖e‖₂ = {:.3e}", r.status, r.final_error()));
    }
    let _ = multi.clear();
    let (contraction, contraction_error) = certificate_fields(contraction);
    if !o.no_plots {
        if let Err(e) = figures::scenario_figures(&work, &scenario, runs, &results) {
            write_errors.push(format!("figures: {e:#}"));
        }
    }
    let report = results::report_md(
        &config.name,
        &scenario,
        contraction.as_ref(),
        runs,
        &results,
    );
    results::write_atomic(&work.join("report.md"), report.as_bytes())?;
    let summary = Summary {
        resumed_runs: resumed.iter().map(|&i| runs[i].name.as_str()).collect(),
        ..summary_of(
            config,
            path,
            &scenario,
            (contraction, contraction_error),
            &results,
            started,
        )
    };
    finish(&work, dir, replacing, &summary)?;
    if !o.quiet {
        print!("{}", results::table(runs, &results));
        for r in &results {
            if let Some(msg) = r.message() {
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
            r.message().unwrap_or("?")
        );
    }
    for e in &write_errors {
        eprintln!("error writing {e}");
    }
    Ok(results.iter().all(RunResult::ok) && write_errors.is_empty())
}

/// Writes `summary.json` — last: a folder with it is complete — and, for `--force`, swaps
/// the finished folder `work` in for `dir`.
fn finish(work: &Path, dir: &Path, replacing: bool, summary: &Summary<'_>) -> Result<()> {
    let json = serde_json::to_vec_pretty(summary).context("encoding summary.json")?;
    results::write_atomic(&work.join("summary.json"), &json)?;
    if replacing {
        replace_dir(work, dir)?;
    }
    Ok(())
}

/// Builds the scenario of a loaded config; a failure (infeasible collocation, singular
/// model) is an input error located at the key at fault.
///
/// # Errors
/// [`InputError`] naming the file, the line and the key.
pub fn build_scenario(loaded: &Loaded) -> Result<Scenario, InputError> {
    Scenario::build(loaded.config.scenario.clone())
        .map_err(|e| InputError(format!("{}: {e}", loaded.source.locate(&e.key))))
}

/// `ilc.run` of the Python package (and any library caller): the summary of a config as
/// JSON. Without `out` nothing is written (the runs, the certificate and `summary.json`'s
/// content computed in memory); with `out` it is `ilc run CONFIG --out OUT --quiet` and the
/// summary written there.
///
/// # Errors
/// [`InputError`] for an invalid config or output folder; I/O errors.
pub fn summary_value(config: &Path, out: Option<&Path>) -> Result<serde_json::Value> {
    if let Some(out) = out {
        let configs = [config.to_path_buf()];
        run_command(&RunOptions {
            configs: &configs,
            out: Some(out),
            quiet: true,
            no_plots: false,
            set: &[],
            max_iterations: None,
            force: false,
            resume: false,
            exact_certificates: false,
        })?;
        let path = out.join("summary.json");
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        return serde_json::from_slice(&bytes)
            .with_context(|| format!("reading {}", path.display()));
    }
    let started = Instant::now();
    let loaded = load_with_overrides(config, &[])?;
    let cfg = &loaded.config;
    let scenario = build_scenario(&loaded)?;
    let (contraction, results) = rayon::join(
        || scenario.certificate(),
        || engine::run_all(&scenario, &cfg.runs, |_| Box::new(|_, _| {})),
    );
    let (contraction, contraction_error) = certificate_fields(contraction);
    let summary = summary_of(
        cfg,
        config,
        &scenario,
        (contraction, contraction_error),
        &results,
        started,
    );
    serde_json::to_value(&summary).context("encoding the summary")
}

/// The certificate as `summary.json` has it: the values with their accuracy, or why not.
fn certificate_fields(
    c: Result<(ilc_model::Contraction, crate::scenario::Accuracy)>,
) -> (Option<ContractionSummary>, Option<String>) {
    match c {
        Ok((c, accuracy)) => (
            Some(ContractionSummary {
                accuracy: Some(accuracy),
                ..ContractionSummary::from(c)
            }),
            None,
        ),
        Err(e) => (None, Some(format!("{e:#}"))),
    }
}

/// `summary.json` of a completed batch (no resumed runs; the caller adds them).
fn summary_of<'a>(
    config: &'a crate::schema::Config,
    path: &Path,
    scenario: &'a Scenario,
    (contraction, contraction_error): (Option<ContractionSummary>, Option<String>),
    results: &'a [RunResult],
    started: Instant,
) -> Summary<'a> {
    Summary {
        name: &config.name,
        config: path.display().to_string(),
        dt: config.scenario.dt,
        steps: config.scenario.steps,
        initial_input: Some(&scenario.initial),
        scenario_error: None,
        contraction,
        contraction_error,
        runs: results,
        failed_runs: results
            .iter()
            .filter(|r| !r.ok())
            .map(|r| r.name.as_str())
            .collect(),
        resumed_runs: Vec::new(),
        warnings: &config.warnings,
        wall_seconds: started.elapsed().as_secs_f64(),
    }
}
