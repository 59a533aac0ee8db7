//! The `ilc` command line: `run`, `check`, `sweep`, `merge`, `learn`, `identify`.
//!
//! Exit codes: 0 when every run completed (not converging is a result), 2 for invalid input
//! (reported before anything is written), 1 for an internal failure.
use crate::batch;
use crate::certify;
use crate::learn;
use crate::schema::InputError;
use crate::sweep;
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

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
        /// The contraction certificate by dense SVDs at any N (default: dense up to N·p = 400,
        /// Lanczos beyond, to a relative 1e-10).
        #[arg(long)]
        exact_certificates: bool,
    },
    /// Validate a config and print the convergence certificates, without running.
    Check {
        /// Config file.
        config: PathBuf,
        /// Override a key before validation, e.g. `--set time.steps=1000` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The certificates by dense operators at any N (default: up to N·m = 400; ILC-QP's
        /// by its block-Toeplitz bound beyond).
        #[arg(long)]
        exact_certificates: bool,
        /// Print one JSON document (per run: certificate, robust, suggestion) instead of text.
        #[arg(long)]
        json: bool,
        /// Search each tunable run (norm_optimal and lqr r, qp gain, filter gamma) for the
        /// fastest value that is robust for `[uncertainty]`'s set.
        #[arg(long)]
        suggest: bool,
    },
    /// Identify the machine's lifted model (Markov blocks, a frequency response with its band,
    /// optionally an ERA realization) from its own trials, and write it to DIR.
    Identify {
        /// An `ilc learn` folder, an `ilc run` result (the experiment or one run's folder), or
        /// input/output files in pairs: `u1.csv y1.csv u2.csv y2.csv …` (CSV with a header and
        /// an optional `t` column, or `.npy` of shape (N, channels)).
        #[arg(required = true)]
        sources: Vec<PathBuf>,
        /// Output folder (built beside it and renamed whole).
        #[arg(long)]
        out: PathBuf,
        /// The config of the files' machine (window, nominal model), or instead of the one an
        /// `ilc run` result names.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Markov blocks to estimate, L (default N: the lifted model exactly).
        #[arg(long)]
        length: Option<usize>,
        /// `auto` (exact when the data determine the blocks without noise, else the kernel
        /// estimate), `none` (least squares only), `kernel`.
        #[arg(long, default_value = "auto", value_parser = ["auto", "none", "kernel"])]
        prior: String,
        /// `zero` (x₀ = 0), `estimate` (d unknown, removed by differences of trials). Default:
        /// zero for a simulated machine whose config has x₀ = 0 and no loop or disturbance.
        #[arg(long, value_parser = ["zero", "estimate"])]
        free_response: Option<String>,
        /// The kernel's integrators: 0 (stable plants), 1, 2 (plants with integrators);
        /// default: chosen by the marginal likelihood.
        #[arg(long)]
        integrators: Option<usize>,
        /// Also realize the estimate by ERA: an order, or `gap` (the largest gap of the
        /// Hankel singular values).
        #[arg(long)]
        order: Option<String>,
        /// Sample time of a list of files without a config or a `t` column.
        #[arg(long)]
        dt: Option<f64>,
        /// First output step of a list of files without a config (default 1).
        #[arg(long)]
        first_output_step: Option<usize>,
        /// Skip the Bode figure.
        #[arg(long)]
        no_plots: bool,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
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
    /// Learn from trials run on a real machine, one file per trial (the folder is the whole
    /// state: see `ilc learn init --help`).
    Learn {
        /// What to do.
        #[command(subcommand)]
        action: LearnAction,
    },
}

/// `ilc learn` subcommands.
#[derive(Debug, Subcommand)]
pub enum LearnAction {
    /// Design the run's law on the nominal model and write the first input `DIR/u_000.csv`
    /// (and `.npy`): run it on the machine and save the measured output as `DIR/y_000.csv`.
    Init {
        /// Config file.
        config: PathBuf,
        /// The `[[run]]` to learn with (a learning law).
        #[arg(long)]
        run: String,
        /// The new folder.
        #[arg(long)]
        out: PathBuf,
        /// Skip the convergence figure.
        #[arg(long)]
        no_plots: bool,
    },
    /// Read every measured output in DIR and write the next input (`u_k.csv`, or
    /// `probe_k.csv` for a law's extra experiment), `history.csv`, `summary.json` and the
    /// convergence figure.
    Step {
        /// The folder made by `ilc learn init`.
        dir: PathBuf,
        /// Skip the convergence figure.
        #[arg(long)]
        no_plots: bool,
        /// Replay every recorded trial from u_0 instead of resuming `loop.json`, and check
        /// that the stored loop is the one the replay gives.
        #[arg(long)]
        verify: bool,
    },
    /// Print the iteration, the errors so far and the file expected next (writes nothing).
    Status {
        /// The folder made by `ilc learn init`.
        dir: PathBuf,
        /// Print the summary as JSON instead.
        #[arg(long)]
        json: bool,
    },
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
            exact_certificates,
        } => batch::run_command(&batch::RunOptions {
            configs: &configs,
            out: out.as_deref(),
            quiet,
            no_plots,
            set: &set,
            max_iterations,
            force,
            resume,
            exact_certificates,
        }),
        Command::Check {
            config,
            set,
            exact_certificates,
            json,
            suggest,
        } => certify::cmd_check(
            &config,
            &certify::CheckOptions {
                set,
                exact_certificates,
                json,
                suggest,
            },
        ),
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
        Command::Learn { action } => learn_command(action),
        Command::Identify {
            sources,
            out,
            config,
            length,
            prior,
            free_response,
            integrators,
            order,
            dt,
            first_output_step,
            no_plots,
            force,
        } => {
            let order = match order.as_deref() {
                None => None,
                Some("gap") => Some(None),
                Some(n) => Some(Some(n.parse::<usize>().map_err(|_| {
                    InputError(format!("--order {n}: expected a number ≥ 1 or `gap`"))
                })?)),
            };
            crate::identify::cmd_identify(&crate::identify::Options {
                sources,
                out,
                config,
                length,
                prior: match prior.as_str() {
                    "none" => ilc_ident::Prior::None,
                    "kernel" => ilc_ident::Prior::Kernel,
                    _ => ilc_ident::Prior::Auto,
                },
                free_response: free_response.map(|f| {
                    if f == "zero" {
                        ilc_ident::FreeResponse::Zero
                    } else {
                        ilc_ident::FreeResponse::Estimate
                    }
                }),
                integrators,
                order,
                dt,
                first_output_step,
                plots: !no_plots,
                force,
            })
        }
    }
}

fn learn_command(action: LearnAction) -> Result<i32> {
    use std::io::Write as _;
    let state = match action {
        LearnAction::Init {
            config,
            run,
            out,
            no_plots,
        } => learn::init(&config, &run, &out, !no_plots)?,
        LearnAction::Step {
            dir,
            no_plots,
            verify: false,
        } => learn::step(&dir, !no_plots)?,
        LearnAction::Step {
            dir,
            no_plots,
            verify: true,
        } => learn::step_verified(&dir, !no_plots)?,
        LearnAction::Status { dir, json } => {
            let state = learn::status(&dir)?;
            if json {
                let mut out = std::io::stdout();
                out.write_all(&state.summary_json()?)?;
                writeln!(out)?;
                return Ok(0);
            }
            state
        }
    };
    print!("{}", state.describe());
    Ok(0)
}
