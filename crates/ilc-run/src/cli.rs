//! The `ilc` command line: `run`, `check`, `sweep`, `merge`.
//!
//! Exit codes: 0 when every run completed (not converging is a result), 2 for invalid input
//! (reported before anything is written), 1 for an internal failure.
use crate::config::{self, ConfigError, Loaded};
use crate::execute;
use crate::scenario::Scenario;
use crate::sweep;
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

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
        /// Replace an existing output folder (built beside it, then swapped in whole).
        #[arg(long, conflicts_with = "resume")]
        force: bool,
        /// Complete an existing output folder: keep its complete runs, run the others.
        #[arg(long)]
        resume: bool,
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
        /// Run only the points with point mod N = I (0-based), as `I/N`, or `env/N` to take I
        /// from `SLURM_ARRAY_TASK_ID` or `JOB_COMPLETION_INDEX`; writes `shard-I-of-N.csv`
        /// (atomically, with a completeness marker) instead of `sweep.csv`.
        #[arg(long, value_name = "I/N|env/N")]
        shard: Option<String>,
        /// No progress bar, no table.
        #[arg(long)]
        quiet: bool,
        /// Skip the figure.
        #[arg(long)]
        no_plots: bool,
    },
    /// Merge `shard-*-of-N.csv` files in DIR into `sweep.csv`, `sweep.json` and the figure
    /// (byte for byte those of the unsharded sweep); names missing or truncated shards.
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
            force,
            resume,
        } => execute::run_command(&execute::RunOptions {
            configs: &configs,
            out: out.as_deref(),
            quiet,
            no_plots,
            set: &set,
            max_iterations,
            force,
            resume,
        }),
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
