//! The `ilc` command line: `run`, `check`, `sweep`, `merge`.
//!
//! Exit codes: 0 when every run completed (not converging is a result), 2 for invalid input
//! (reported before anything is written), 1 for an internal failure.
use crate::config::{self, ConfigError, Loaded};
use crate::execute::{self, RunResult};
use crate::output::{self, ContractionSummary, Summary};
use crate::scenario::Scenario;
use crate::{plot, sweep};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Iterative learning control experiments from TOML configs.
#[derive(Debug, Parser)]
#[command(name = "ilc", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run every `[[run]]` of one or more configs and write results (default `results/<name>/`).
    Run {
        /// Config files.
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        /// Output folder (with several configs: one subfolder per config name).
        #[arg(long)]
        out: Option<PathBuf>,
        /// No progress bars, no table.
        #[arg(long)]
        quiet: bool,
        /// Skip the figures.
        #[arg(long)]
        no_plots: bool,
        /// Override a key before validation, e.g. `--set stop.max_iterations=10` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Cap every run's iterations (a quick smoke run of a config).
        #[arg(long, value_name = "N")]
        max_iterations: Option<usize>,
    },
    /// Validate a config and print the convergence certificates, without running.
    Check {
        /// Config file.
        config: PathBuf,
    },
    /// Run a grid of overrides (from `--set` or the `[sweep]` table) in parallel.
    Sweep {
        /// Config file.
        config: PathBuf,
        /// `KEY=from:to:step` or `KEY=v1,v2,...`; several form a grid.
        #[arg(long = "set", value_name = "KEY=VALUES")]
        set: Vec<String>,
        /// Output folder (default `results/<name>-sweep/`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run only the points with point mod N = I, as `I/N`; writes `shard-I-of-N.csv`.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// No progress bar, no table.
        #[arg(long)]
        quiet: bool,
        /// Skip the figure.
        #[arg(long)]
        no_plots: bool,
    },
    /// Merge `shard-*-of-N.csv` files in DIR into `sweep.csv`, `sweep.json` and the figure.
    Merge {
        /// Folder with the shard files.
        dir: PathBuf,
        /// Skip the figure.
        #[arg(long)]
        no_plots: bool,
    },
}

/// An error that is the user's input: exit code 2.
#[derive(Debug)]
pub struct InputError(pub String);

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

impl From<ConfigError> for InputError {
    fn from(e: ConfigError) -> Self {
        InputError(e.to_string())
    }
}

/// Parses the arguments and runs; returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            if let Some(input) = e.downcast_ref::<InputError>() {
                eprintln!("error: {input}");
                2
            } else {
                eprintln!("error: {e:#}");
                1
            }
        }
    }
}

fn dispatch(cli: Cli) -> Result<i32> {
    match cli.command {
        Command::Run {
            configs,
            out,
            quiet,
            no_plots,
            set,
            max_iterations,
        } => cmd_run(
            &configs,
            out.as_deref(),
            quiet,
            no_plots,
            &set,
            max_iterations,
        ),
        Command::Check { config } => cmd_check(&config),
        Command::Sweep {
            config,
            set,
            out,
            shard,
            quiet,
            no_plots,
        } => sweep::cmd_sweep(
            &config,
            &set,
            out.as_deref(),
            shard.as_deref(),
            quiet,
            no_plots,
        ),
        Command::Merge { dir, no_plots } => sweep::cmd_merge(&dir, no_plots),
    }
}

/// Loads a config and applies `--set KEY=VALUE` overrides; input errors are [`InputError`]s.
///
/// # Errors
/// [`InputError`] for an invalid file or override.
pub fn load_with_overrides(path: &Path, set: &[String]) -> Result<Loaded> {
    let mut loaded = config::load(path).map_err(InputError::from)?;
    if set.is_empty() {
        return Ok(loaded);
    }
    for s in set {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| InputError(format!("--set {s}: expected KEY=VALUE")))?;
        let value = sweep::parse_scalar(value.trim());
        sweep::set_key(&mut loaded.tree, key.trim(), value)
            .map_err(|m| InputError(format!("--set {s}: {m}")))?;
    }
    loaded.config = config::from_tree(&loaded.tree, &loaded.source)
        .map_err(|e| InputError(format!("{e} (after --set)")))?;
    Ok(loaded)
}

/// Builds the scenario; a failure (infeasible collocation, singular model) is an input error.
///
/// # Errors
/// [`InputError`] naming the file and the key.
pub fn build_scenario(loaded: &Loaded) -> Result<Scenario> {
    Scenario::build(loaded.config.clone()).map_err(|e| {
        let context = e.to_string();
        let key = context.split(':').next().unwrap_or("");
        let path = crate::source::KeyPath::parse(key).unwrap_or_default();
        anyhow::Error::new(InputError(format!(
            "{}: {e:#}",
            loaded.source.locate(&path)
        )))
    })
}

fn progress(quiet: bool) -> MultiProgress {
    if quiet || !std::io::stderr().is_terminal() {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    } else {
        MultiProgress::new()
    }
}

fn cmd_run(
    configs: &[PathBuf],
    out: Option<&Path>,
    quiet: bool,
    no_plots: bool,
    set: &[String],
    cap: Option<usize>,
) -> Result<i32> {
    // Validate everything first: nothing is written for invalid input.
    let mut scenarios = Vec::new();
    for path in configs {
        let mut loaded = load_with_overrides(path, set)?;
        if let Some(cap) = cap {
            for r in &mut loaded.config.runs {
                r.stop.max_iterations = r.stop.max_iterations.min(cap);
                if let config::Method::Mpc { trials, .. } = &mut r.method {
                    *trials = (*trials).min(cap.max(1));
                }
            }
        }
        let scenario = build_scenario(&loaded)?;
        scenarios.push((path.clone(), scenario));
    }
    let several = scenarios.len() > 1;
    let mut all_ok = true;
    for (path, scenario) in &scenarios {
        let dir = match out {
            Some(o) if several => o.join(&scenario.config.name),
            Some(o) => o.to_path_buf(),
            None => Path::new("results").join(&scenario.config.name),
        };
        let ok = run_scenario(path, scenario, &dir, quiet, no_plots)?;
        all_ok &= ok;
    }
    Ok(if all_ok { 0 } else { 1 })
}

/// Runs one scenario and writes its results into `dir`; returns whether every run completed.
///
/// # Errors
/// I/O failures.
pub fn run_scenario(
    path: &Path,
    scenario: &Scenario,
    dir: &Path,
    quiet: bool,
    no_plots: bool,
) -> Result<bool> {
    let started = Instant::now();
    let multi = progress(quiet);
    let bars: Vec<ProgressBar> = scenario
        .config
        .runs
        .iter()
        .map(|r| {
            let len = match r.method {
                config::Method::Mpc { trials, .. } => trials as u64,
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
    let (contraction, results): (Result<ilc_model::Contraction>, Vec<RunResult>) = rayon::join(
        || {
            faer::set_global_parallelism(faer::Par::Seq);
            scenario.contraction()
        },
        || {
            execute::run_all(scenario, |i| {
                let bar = bars[i].clone();
                Box::new(move |k, e| {
                    if k % 16 == 0 {
                        bar.set_position(k as u64);
                        bar.set_message(format!("‖e‖₂ = {e:.3e}"));
                    }
                })
            })
        },
    );
    for (bar, r) in bars.iter().zip(&results) {
        bar.set_position(r.iterations.max(r.trials.min(1)) as u64);
        bar.finish_with_message(format!("{} ‖e‖₂ = {:.3e}", r.status, r.final_error));
    }
    let _ = multi.clear();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let (contraction, contraction_error) = match contraction {
        Ok(c) => (Some(ContractionSummary::from(c)), None),
        Err(e) => (None, Some(format!("{e:#}"))),
    };
    let mut write_errors = Vec::new();
    for r in &results {
        if let Err(e) = output::write_run_files(dir, scenario, r) {
            write_errors.push(format!("{}: {e:#}", r.name));
        }
    }
    let u0 = &scenario.initial.u0;
    let m = scenario.nominal_model.n_inputs();
    output::write_atomic(
        &dir.join("u0.npy"),
        &output::npy_2d(u0, u0.len() / m.max(1), m)?,
    )?;
    let p = scenario.nominal_model.n_outputs();
    let y_ref = scenario.reference.lifted();
    output::write_atomic(
        &dir.join("y_ref.npy"),
        &output::npy_2d(y_ref, y_ref.len() / p.max(1), p)?,
    )?;
    if !no_plots {
        if let Err(e) = plot::scenario_figures(dir, scenario, &results) {
            write_errors.push(format!("figures: {e:#}"));
        }
    }
    let report = output::report_md(scenario, contraction.as_ref(), &results);
    output::write_atomic(&dir.join("report.md"), report.as_bytes())?;
    let summary = Summary {
        name: &scenario.config.name,
        config: path.display().to_string(),
        dt: scenario.config.dt,
        steps: scenario.config.steps,
        initial_input: &scenario.initial,
        contraction,
        contraction_error,
        runs: &results,
        failed_runs: results
            .iter()
            .filter(|r| !r.ok())
            .map(|r| r.name.as_str())
            .collect(),
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_vec_pretty(&summary).context("encoding summary.json")?;
    output::write_atomic(&dir.join("summary.json"), &json)?;
    if !quiet {
        print!("{}", output::table(&results));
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

fn cmd_check(path: &Path) -> Result<i32> {
    let loaded = load_with_overrides(path, &[])?;
    let scenario = build_scenario(&loaded)?;
    let c = &scenario.config;
    println!(
        "{}: valid ({} runs, N = {}, dt = {})",
        path.display(),
        c.runs.len(),
        c.steps,
        c.dt
    );
    println!(
        "initial input: {} — ‖e‖₂ {:.4} on the nominal model, {:.4} on the actual plant",
        scenario.initial.kind, scenario.initial.error_nominal, scenario.initial.error_actual
    );
    let contraction = scenario.contraction();
    match &contraction {
        Ok(k) => println!(
            "‖I − G_actual G_nominal⁻¹‖₂ = {:.6}, spectral radius {:.6} ({}); σ(G_nominal) ∈ [{:.3e}, {:.3e}]",
            k.norm,
            k.spectral_radius,
            if k.norm < 1.0 { "monotone convergence certified for qp" } else { "no certificate" },
            k.sigma_min,
            k.sigma_max
        ),
        Err(e) => println!("contraction: cannot be computed: {e:#}"),
    }
    let gain = execute::proportional_gain(&scenario);
    for r in &c.runs {
        match &r.method {
            config::Method::Qp(_) | config::Method::NormOptimal(_) => {
                if let Ok(k) = &contraction {
                    println!(
                        "  {} ({}): contraction norm {:.6}, spectral radius {:.6}",
                        r.name,
                        r.kind.as_str(),
                        k.norm,
                        k.spectral_radius
                    );
                }
            }
            config::Method::Lqr { q, r: rw, .. } => {
                if let Some(m) = execute::lqr_modes(&scenario, *q, *rw, gain) {
                    println!(
                        "  {} (lqr): slowest nominal mode factor r/(r + s²p) = {:.6}{}; {} of {} modes above 0.5",
                        r.name,
                        m.slowest_factor,
                        m.slowest_factor_actual.map(|f| format!(" ({f:.6} on the actual plant)")).unwrap_or_default(),
                        m.modes_above_half,
                        m.modes
                    );
                }
            }
            config::Method::Pd(p) => {
                match p.frequency_criterion(&scenario.actual_model, 2001) {
                    Ok(f) => println!(
                        "  {} (pd): frequency criterion sup_θ |Q(1 − L P)| = {:.6} at θ = {:.4} (at θ = 0: {:.6}){}",
                        r.name,
                        f.sup,
                        f.theta_at_sup,
                        f.at_zero,
                        if f.sup < 1.0 { "" } else { " — not < 1: no frequency-domain certificate" }
                    ),
                    Err(e) => println!("  {} (pd): frequency criterion: {e}", r.name),
                }
                if let Ok(ga) = scenario.actual_dense() {
                    match p.lifted_criterion(&ga, c.dt) {
                        Ok((a, b)) => println!(
                            "  {} (pd): lifted criterion ‖Q(I − L G)‖₂ = {a:.6}, ‖I − G L‖₂ = {b:.6}",
                            r.name
                        ),
                        Err(e) => println!("  {} (pd): lifted criterion: {e}", r.name),
                    }
                }
            }
            config::Method::Gradient(_) => println!(
                "  {} (gradient): model-free; no certificate (BB steps are not monotone)",
                r.name
            ),
            config::Method::Mpc { .. } => {
                println!("  {} (mpc): no learning; no certificate", r.name)
            }
        }
    }
    Ok(0)
}
