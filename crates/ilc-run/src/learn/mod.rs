//! `ilc learn init | step | status`: learning from trials measured on a real machine, one
//! file per trial.
//!
//! The folder is the whole state: `config.toml` (a copy of the config), `learn.json` (the run
//! and the fingerprint), the inputs `ilc learn` wrote (`u_k.csv`, `probe_k.csv`, and `.npy`
//! copies), the outputs the user measured (`y_k.csv`, `y_probe_k.csv`), and `loop.json`, the
//! stepped trial loop ([`ilc_laws::Session`]) and the law's memory after the last output
//! read. `step` designs the run's law on the nominal model again, restores the loop and the
//! memory, reads the output of the experiment the loop asks for and does that one update:
//! the recorded trials are not replayed, so a step costs the same at trial 100 as at trial 1.
//! Without `loop.json` (or with `--verify`), the loop starts from u_0 and reads every
//! recorded output in order — the laws are deterministic, so it asks for the recorded inputs
//! again, and `--verify` checks that the result is the stored loop. `history.csv`,
//! `summary.json` and the convergence figure are derived files, rewritten by every `step`.
//!
//! Every output file is checked before anything is written: its shape (a header, one row per
//! output step, one column per output), finite numbers, and, when it carries the input's
//! `# ilc learn:` line, the folder's fingerprint and the input it measured; the input file of
//! an experiment the loop reads must be the input the law computes. A bad file is refused
//! (exit 2) and nothing in the folder changes.
use crate::engine;
use crate::figures::{self, Look, Panel, Series, PALETTE};
use crate::methods::{self, DesignModel, Designed, RunSpec, Runs};
use crate::record::RunResult;
use crate::results::{self, fnv1a64_hex, write_atomic};
use crate::scenario::Scenario;
use crate::schema::{from_tree, load_str, InputError, Loaded};
use crate::source::Source;
use anyhow::{Context, Result};
use ilc_laws::{LearningLaw, Session, Snapshot};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod files;
pub mod names;

pub use names::Label;

/// `learn.json`: what the folder learns.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Meta {
    /// Format version (1).
    pub format: u32,
    /// The config file `init` read (for information; the copy `config.toml` is used).
    pub config: String,
    /// The `[[run]]` learned.
    pub run: String,
    /// FNV-1a of the run name and the config text: every file written carries it.
    pub fingerprint: String,
    /// Where relative paths in the config are resolved (None: the folder itself). Set when
    /// the config names files beside it (e.g. a CSV reference) that the folder does not have.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<String>,
}

const FORMAT: u32 = 1;
const META: &str = "learn.json";
const CONFIG: &str = "config.toml";
const LOOP: &str = "loop.json";

/// `loop.json`: the trial loop and the law's memory after the last output read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stored {
    /// Format version (1).
    format: u32,
    /// The folder's fingerprint (a loop of another config is refused).
    fingerprint: String,
    /// The stepped loop.
    session: Session,
    /// The law's memory ([`LearningLaw::memory`]).
    memory: serde_json::Value,
}

/// The next experiment to run on the machine.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Next {
    /// What it is.
    #[serde(skip)]
    pub label: Label,
    /// The input file to run (in the folder).
    pub input: String,
    /// The output file to save (in the folder).
    pub output: String,
    /// Whether it is a law's extra experiment (a probe) rather than the next trial.
    pub probe: bool,
    /// Whether the input file is written already (false: `status` saw new outputs that
    /// `step` has not yet used).
    pub written: bool,
    /// Whether it is an identification trial (`[identification]`, before the law is
    /// designed on the model identified from them).
    pub identification: bool,
    /// The reference this trial must track, for a law over a task list (`kind = "basis"`:
    /// the robot drives that path); None: the config's `[reference]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Box<str>>,
}

/// The state of a folder after replaying everything measured.
#[derive(Debug, Clone)]
pub struct State {
    /// The folder.
    pub dir: PathBuf,
    /// `learn.json`.
    pub meta: Meta,
    /// The experiment's name.
    pub name: String,
    /// The run's kind.
    pub kind: &'static str,
    /// The run so far, as `ilc run` reports it (the error of every measured trial).
    pub result: RunResult,
    /// What to run next (None: the run has ended, see `result.status`).
    pub next: Option<Next>,
    /// The pending input (lifted), to write.
    pub next_u: Option<Vec<f64>>,
    /// Measured trials and probes.
    pub measured: (usize, usize),
    /// Outputs read (and updates run) by this evaluation: 1 per new measurement when
    /// `loop.json` was current, every recorded one on a replay.
    pub read: usize,
    /// What `loop.json` gets (None: the law could not be designed).
    stored: Option<Stored>,
    /// Inputs channels m, input rows N, output channels p, output rows, first output step.
    shape: Shape,
    dt: f64,
}

#[derive(Debug, Clone, Copy)]
struct Shape {
    m: usize,
    rows_in: usize,
    p: usize,
    rows_out: usize,
    first_step: usize,
}

impl State {
    /// `awaiting_output` (a trial is next), `awaiting_probe` (a law's extra experiment is
    /// next), or how the run ended: `converged`, `max_iterations`, `diverged`, `diverging`
    /// (the machine guard stopped it), `stalled`, `failed`.
    pub fn status(&self) -> &'static str {
        match &self.next {
            Some(n) if n.probe => "awaiting_probe",
            Some(_) => "awaiting_output",
            None => self.result.status.as_str(),
        }
    }

    /// The last measured trial's input (the learned input once the run has ended).
    pub fn last_input(&self) -> Option<String> {
        let k = self.result.trace.history.error_2.len().checked_sub(1)?;
        Some(format!("{}.csv", Label::Trial(k).input_stem()))
    }

    /// The best measured trial's input file and its ‖e‖₂ (the input a run stopped for
    /// sustained growth hands back).
    pub fn best_input(&self) -> Option<(String, f64)> {
        let (k, e) = self.result.best()?;
        Some((format!("{}.csv", Label::Trial(k).input_stem()), e))
    }

    /// `summary.json`.
    pub fn summary_json(&self) -> Result<Vec<u8>> {
        #[derive(Serialize)]
        struct Summary<'a> {
            tool: &'static str,
            format: u32,
            name: &'a str,
            config: &'static str,
            run: &'a str,
            kind: &'static str,
            fingerprint: &'a str,
            status: &'static str,
            measured_trials: usize,
            measured_probes: usize,
            next: Option<&'a Next>,
            last_input: Option<String>,
            best_input: Option<String>,
            result: serde_json::Value,
        }
        // The replay stops the loop at the pending experiment, which is no outcome: the run's
        // status is the folder's.
        let mut result = serde_json::to_value(&self.result).context("encoding the run")?;
        if let Some(obj) = result.as_object_mut() {
            obj.insert("status".into(), self.status().into());
            if self.next.is_some() {
                obj.remove("failed_stage");
            }
        }
        serde_json::to_vec_pretty(&Summary {
            tool: "ilc learn",
            format: FORMAT,
            name: &self.name,
            config: CONFIG,
            run: &self.meta.run,
            kind: self.kind,
            fingerprint: &self.meta.fingerprint,
            status: self.status(),
            measured_trials: self.measured.0,
            measured_probes: self.measured.1,
            next: self.next.as_ref(),
            last_input: self.last_input(),
            best_input: self.best_input().map(|b| b.0),
            result,
        })
        .context("encoding summary.json")
    }

    /// The lines `ilc learn status` prints.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{} / {} ({}), fingerprint {}\n",
            self.name, self.meta.run, self.kind, self.meta.fingerprint
        );
        let e = self.result.error_norms();
        s.push_str(&format!(
            "measured: {} trial{}, {} probe{}\n",
            self.measured.0,
            if self.measured.0 == 1 { "" } else { "s" },
            self.measured.1,
            if self.measured.1 == 1 { "" } else { "s" }
        ));
        if !e.is_empty() {
            let from = e.len().saturating_sub(10);
            s.push_str(&format!(
                "‖e‖₂ by iteration{}:\n",
                if from > 0 { " (the last 10)" } else { "" }
            ));
            for (k, v) in e.iter().enumerate().skip(from) {
                s.push_str(&format!("  {k:>4}  {v:.6e}\n"));
            }
        }
        s.push_str(&format!("status: {}", self.status()));
        if let Some(m) = self.result.message() {
            s.push_str(&format!(" ({m})"));
        }
        s.push('\n');
        match &self.next {
            Some(n) if !n.written => s.push_str(&format!(
                "new measurements: run `ilc learn step {}` to compute {}\n",
                self.dir.display(),
                n.input
            )),
            Some(n) => s.push_str(&format!(
                "next: run {} on the machine{}{}, save the output as {}, then `ilc learn step {}`\n",
                n.input,
                n.reference
                    .as_ref()
                    .map(|r| format!(" along the path {r}"))
                    .unwrap_or_default(),
                if n.probe {
                    " (the law's extra experiment)"
                } else {
                    ""
                },
                n.output,
                self.dir.display()
            )),
            None if self.status() == "diverging" => {
                if let Some((u, e)) = self.best_input() {
                    s.push_str(&format!(
                        "stopped for the machine's sake: run {u} (the best input measured, ‖e‖₂ = {e:.6}) rather than the last one\n"
                    ));
                }
            }
            None => {
                if let Some(u) = self.last_input() {
                    s.push_str(&format!("learned input: {u} (the last trial's)\n"));
                }
            }
        }
        if let Some((u, e)) = self.best_input() {
            if self.status() != "diverging" {
                s.push_str(&format!("best so far: {u} (‖e‖₂ = {e:.6})\n"));
            }
        }
        if let Some(g) = self.result.extras.get("guard") {
            let n = g["clipped_inputs"].as_u64().unwrap_or(0);
            if n > 0 {
                s.push_str(&format!(
                    "guard: {n} input{} clipped before the machine ran {} ({} samples beyond input_limit {}, {} beyond max_input_change; the largest |u| a law asked for: {})\n",
                    if n == 1 { "" } else { "s" },
                    if n == 1 { "it" } else { "them" },
                    g["clipped_samples"],
                    g["input_limit"],
                    g["change_limited_samples"],
                    g["max_requested_input"]
                ));
            }
        }
        if let Some(d) = self.result.extras.get("diagnosis") {
            s.push_str(&format!("diagnosis: {}\n", crate::diagnosis::sentence(d)));
        }
        s
    }
}

/// Tables that describe only the simulated actual plant's randomness (measurement, input and
/// initial-state noise, a repeating disturbance): on a machine the measurements carry their
/// own, so `ilc learn` reads a config without them (and the runner does not draw Monte Carlo
/// streams of a trial that the machine runs once).
pub const SIMULATION_ONLY: &[&str] = &["noise", "disturbance"];

/// Reads a config for `ilc learn`: as `ilc run` does, less [`SIMULATION_ONLY`].
fn load_config(path: &Path, text: String) -> Result<Loaded, InputError> {
    let tree: Option<toml::Table> = toml::from_str(&text).ok();
    match tree {
        Some(mut tree) if SIMULATION_ONLY.iter().any(|k| tree.contains_key(*k)) => {
            for k in SIMULATION_ONLY {
                tree.remove(*k);
            }
            let source = Source::new(path, text);
            let config = from_tree(&tree, &source)?;
            Ok(Loaded {
                config,
                tree,
                source,
            })
        }
        _ => Ok(load_str(path, text)?),
    }
}

fn input_err(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

fn fingerprint(run: &str, text: &str) -> String {
    fnv1a64_hex(&format!("ilc learn\n{run}\n{text}"))
}

/// The run's spec in a loaded config; a learning law's only.
fn find_run<'a>(loaded: &'a Loaded, run: &str, where_: &str) -> Result<&'a RunSpec> {
    let runs = &loaded.config.runs;
    let spec = runs.iter().find(|r| r.name == run).ok_or_else(|| {
        input_err(format!(
            "{where_}: no [[run]] named {run:?} (the config has: {})",
            runs.iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    if !spec.method.learns() {
        return Err(input_err(format!(
            "{where_}: run {run:?} is kind = {:?}, which does not learn across trials; `ilc learn` runs a learning law",
            spec.method.kind()
        )));
    }
    Ok(spec)
}

/// `ilc learn init CONFIG --run NAME --out DIR`: validates the config and the run, then
/// creates DIR (built beside it and renamed into place) with the config's copy and `u_000`.
///
/// # Errors
/// [`InputError`] for an invalid config, an unknown or non-learning run, or a DIR that
/// exists and is not empty; I/O errors.
pub fn init(config: &Path, run: &str, out: &Path, plots: bool) -> Result<State> {
    let text = std::fs::read_to_string(config)
        .map_err(|e| input_err(format!("{}: cannot read: {e}", config.display())))?;
    let loaded = load_config(config, text.clone())?;
    find_run(&loaded, run, &config.display().to_string())?;
    // The machine's u_0, checked against its guard here, so that a refusal names this file.
    crate::batch::build_scenario(&loaded)?
        .on_machine()
        .map_err(|e| InputError(format!("{}: {e}", loaded.source.locate(&e.key))))?;
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(input_err(format!(
                    "{}: already exists and is not empty; `ilc learn init` starts a new folder (continue an existing one with `ilc learn step`)",
                    out.display()
                )));
            }
        }
        Err(_) if out.exists() => {
            return Err(input_err(format!(
                "{}: exists and is not a folder",
                out.display()
            )))
        }
        Err(_) => {}
    }
    // Relative paths in the config resolve beside the copy when the files are there (or
    // none are named), else beside the original.
    let anchor = if load_config(&out.join(CONFIG), text.clone()).is_ok() {
        None
    } else {
        Some(
            std::fs::canonicalize(config)
                .unwrap_or_else(|_| config.to_path_buf())
                .display()
                .to_string(),
        )
    };
    let meta = Meta {
        format: FORMAT,
        config: config.display().to_string(),
        run: run.to_string(),
        fingerprint: fingerprint(run, &text),
        anchor,
    };
    let parent = results::store::parent_of(out);
    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let base = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "learn".into());
    let stage = parent.join(format!(".{base}.init-{}", std::process::id()));
    let built = (|| -> Result<()> {
        if stage.exists() {
            std::fs::remove_dir_all(&stage)?;
        }
        std::fs::create_dir_all(&stage)?;
        write_atomic(&stage.join(CONFIG), text.as_bytes())?;
        let json = serde_json::to_vec_pretty(&meta).context("encoding learn.json")?;
        write_atomic(&stage.join(META), &json)?;
        let state = written(evaluate(&stage, false)?);
        write_state(&stage, &state, plots)?;
        if out.exists() {
            std::fs::remove_dir(out).with_context(|| format!("replacing {}", out.display()))?;
        }
        std::fs::rename(&stage, out).with_context(|| format!("renaming to {}", out.display()))
    })();
    if let Err(e) = built {
        std::fs::remove_dir_all(&stage).ok();
        return Err(e);
    }
    evaluate(out, false)
}

/// `ilc learn step DIR`: restores the loop of DIR, reads the measurement it waits for (one
/// update per new measurement), and writes the next input (if the run goes on),
/// `loop.json`, `history.csv`, `summary.json` and the convergence figure.
///
/// # Errors
/// [`InputError`] for a bad or foreign measurement, an edited config or input (nothing is
/// written then); I/O errors.
pub fn step(dir: &Path, plots: bool) -> Result<State> {
    step_with(dir, plots, false)
}

/// `ilc learn step --verify DIR`: as [`step`], but the loop starts from u_0 and reads every
/// recorded output again, and the stored `loop.json` must be the loop this replay gives.
///
/// # Errors
/// As [`step`], and an [`InputError`] when `loop.json` differs from the replay.
pub fn step_verified(dir: &Path, plots: bool) -> Result<State> {
    step_with(dir, plots, true)
}

fn step_with(dir: &Path, plots: bool, verify: bool) -> Result<State> {
    let state = written(evaluate(dir, verify)?);
    remove_leftovers(dir);
    write_state(dir, &state, plots)?;
    Ok(state)
}

/// The state once its pending input is written (what the summary describes).
fn written(state: State) -> State {
    State {
        next: state.next.clone().map(|n| Next { written: true, ..n }),
        ..state
    }
}

/// `ilc learn status DIR`: the state, computed from the files, writing nothing.
///
/// # Errors
/// As [`step`].
pub fn status(dir: &Path) -> Result<State> {
    evaluate(dir, false)
}

/// Temporary files of a writer that was killed (`.<name>.tmp-<pid>…`).
fn remove_leftovers(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(".tmp-") {
            std::fs::remove_file(e.path()).ok();
        }
    }
}

fn write_state(dir: &Path, state: &State, plots: bool) -> Result<()> {
    let sh = state.shape;
    // The loop first: an input written without it is computed again, and equal, next time.
    if let Some(stored) = &state.stored {
        let json = serde_json::to_vec(stored).context("encoding loop.json")?;
        if std::fs::read(dir.join(LOOP)).ok().as_deref() != Some(json.as_slice()) {
            write_atomic(&dir.join(LOOP), &json)?;
        }
    }
    if let (Some(next), Some(u)) = (&state.next, &state.next_u) {
        let stem = next.label.input_stem();
        write_atomic(
            &dir.join(format!("{stem}.npy")),
            &results::npy_2d(u, sh.rows_in, sh.m)?,
        )?;
        // The CSV last: its presence is what the replay checks.
        let csv = files::input_csv(
            &files::tag_line(&state.meta.fingerprint, &state.meta.run, &stem),
            &next.output,
            u,
            sh.m,
            state.dt,
            sh.rows_out,
            sh.p,
            sh.first_step,
        );
        let path = dir.join(&next.input);
        if std::fs::read(&path).ok().as_deref() != Some(csv.as_slice()) {
            write_atomic(&path, &csv)?;
        }
    }
    write_atomic(
        &dir.join("history.csv"),
        &results::history_csv(&state.result),
    )?;
    if plots {
        let e = state.result.error_norms();
        let points: Vec<(f64, f64)> = e.iter().enumerate().map(|(k, v)| (k as f64, *v)).collect();
        let panel = Panel {
            title: format!("{}: ‖e_k‖₂ measured on the machine", state.meta.run),
            x_label: "iteration k".into(),
            y_label: "‖e_k‖₂".into(),
            series: vec![
                Series {
                    label: state.meta.run.clone(),
                    points,
                    color: PALETTE[0],
                    look: Look::LinePoints,
                },
                Series {
                    label: "tolerance".into(),
                    points: vec![
                        (0.0, state.result.tolerance),
                        ((e.len().max(2) - 1) as f64, state.result.tolerance),
                    ],
                    color: figures::PALETTE[1],
                    look: Look::Dashed,
                },
            ],
            log_y: true,
            equal: false,
        };
        figures::save(dir, "convergence", 1, &[panel])?;
    }
    // Last: a summary names files that exist.
    write_atomic(&dir.join("summary.json"), &state.summary_json()?)?;
    Ok(())
}

/// The folder's experiment files, by label (names checked, contents read on demand).
struct Index {
    inputs: BTreeMap<Label, PathBuf>,
    outputs: BTreeMap<Label, PathBuf>,
}

fn index(dir: &Path) -> Result<Index> {
    let shown = dir.display();
    let entries =
        std::fs::read_dir(dir).map_err(|e| input_err(format!("{shown}: cannot be read: {e}")))?;
    let mut inputs: BTreeMap<Label, PathBuf> = BTreeMap::new();
    let mut outputs: BTreeMap<Label, PathBuf> = BTreeMap::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let stem = match (name.strip_suffix(".csv"), name.strip_suffix(".npy")) {
            (Some(stem), _) => stem,
            // Outputs may be saved by numpy; the inputs' .npy are copies of their CSV.
            (None, Some(stem)) if stem.starts_with("y_") => stem,
            _ => continue,
        };
        if let Some(rest) = stem.strip_prefix("y_") {
            let as_input = if rest.starts_with("probe_") || rest.starts_with("ident_") {
                rest.to_string()
            } else {
                format!("u_{rest}")
            };
            match Label::from_input_stem(&as_input) {
                Some(l) => {
                    if let Some(other) = outputs.insert(l, e.path()) {
                        return Err(input_err(format!(
                            "{shown}: both {} and {name} are the output of {}.csv; keep one",
                            other.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                            l.input_stem()
                        )));
                    }
                }
                None => {
                    return Err(input_err(format!(
                        "{shown}/{name}: not an output name `ilc learn` asks for (y_000.csv, y_001.csv, …, y_probe_000.csv, …, y_ident_001.csv, …, or .npy); rename or remove it"
                    )))
                }
            };
        } else if let Some(l) = Label::from_input_stem(stem) {
            inputs.insert(l, e.path());
        }
    }
    for (label, path) in &outputs {
        if !inputs.contains_key(label) {
            return Err(input_err(format!(
                "{}: there is no {}.csv it could be the output of; `ilc learn status {shown}` says which output is expected",
                path.display(),
                label.input_stem()
            )));
        }
    }
    for (expected, (label, path)) in inputs
        .iter()
        .filter(|(l, _)| matches!(l, Label::Trial(_)))
        .enumerate()
    {
        if *label != Label::Trial(expected) {
            return Err(input_err(format!(
                "{}: {}.csv is missing before it; the inputs must be u_000.csv, u_001.csv, … without gaps",
                path.display(),
                Label::Trial(expected).input_stem()
            )));
        }
    }
    Ok(Index { inputs, outputs })
}

impl Index {
    /// The lifted numbers of `label`'s input file (`output` false) or output file.
    fn read(
        &self,
        dir: &Path,
        meta: &Meta,
        sh: Shape,
        label: Label,
        output: bool,
    ) -> Result<Option<Vec<f64>>> {
        let shown = dir.display();
        let files = if output { &self.outputs } else { &self.inputs };
        let Some(path) = files.get(&label) else {
            return Ok(None);
        };
        let (rows, cols, what) = if output {
            (sh.rows_out, sh.p, "output step")
        } else {
            (sh.rows_in, sh.m, "input step")
        };
        if output && path.extension().is_some_and(|x| x == "npy") {
            return files::read_npy(path, rows, cols)
                .map(Some)
                .map_err(|m| input_err(format!("{shown}/{m}")));
        }
        let s = files::read_signal(path, rows, cols, what)
            .map_err(|m| input_err(format!("{shown}/{m}")))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        files::check_tag(&name, &s, &meta.fingerprint, &label.input_stem())
            .map_err(|m| input_err(format!("{shown}/{m}")))?;
        Ok(Some(s.values))
    }
}

/// max |a − b| / max(1, max |b|).
fn relative_gap(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// Relative tolerance of the comparison of a recorded input with the law's (the folder may
/// have been copied to a computer whose floating point rounds differently).
const INPUT_TOLERANCE: f64 = 1e-9;

/// Reads the folder, restores its loop and reads the outputs it asks for: the state, nothing
/// written. `verify`: start from u_0 and read every recorded output instead of `loop.json`,
/// then check that the stored loop is the one the replay gives.
/// A folder opened: its meta, config, run, scenario (the run's own, for its signal), and
/// the signals' shape.
struct Opened {
    meta: Meta,
    loaded: Loaded,
    spec: RunSpec,
    scenario: Scenario,
    config_path: PathBuf,
    shape: Shape,
}

fn open(dir: &Path) -> Result<Opened> {
    let shown = dir.display();
    let meta_path = dir.join(META);
    let meta_text = std::fs::read(&meta_path).map_err(|e| {
        input_err(format!(
            "{shown}: not an `ilc learn` folder ({META}: {e}); start one with `ilc learn init CONFIG --run NAME --out {shown}`"
        ))
    })?;
    let meta: Meta = serde_json::from_slice(&meta_text)
        .map_err(|e| input_err(format!("{}: {e}", meta_path.display())))?;
    if meta.format != FORMAT {
        return Err(input_err(format!(
            "{}: format {} (this ilc reads format {FORMAT})",
            meta_path.display(),
            meta.format
        )));
    }
    let config_path = dir.join(CONFIG);
    let text = std::fs::read_to_string(&config_path)
        .map_err(|e| input_err(format!("{}: cannot read: {e}", config_path.display())))?;
    let fp = fingerprint(&meta.run, &text);
    if fp != meta.fingerprint {
        return Err(input_err(format!(
            "{}: edited after `ilc learn init` (fingerprint {fp}, the folder's is {}); the measured trials belong to the original config: restore it, or start a new folder",
            config_path.display(),
            meta.fingerprint
        )));
    }
    let anchor = meta
        .anchor
        .as_ref()
        .map_or_else(|| config_path.clone(), PathBuf::from);
    let loaded = load_config(&anchor, text).map_err(|e| {
        input_err(format!(
            "{} (the copy of {} in {shown}): {e}",
            CONFIG, meta.config
        ))
    })?;
    let spec = find_run(&loaded, &meta.run, &config_path.display().to_string())?.clone();
    let mut scenario = crate::batch::build_scenario(&loaded)?;
    // The folder's plant is a machine: its guard is on unless the config turns it off.
    scenario
        .on_machine()
        .map_err(|e| InputError(format!("{}: {e}", loaded.source.locate(&e.key))))?;
    let own = scenario
        .for_signal(spec.signal)
        .map_err(|e| input_err(format!("{}: {e}", config_path.display())))?;
    let scenario = own.unwrap_or(scenario);
    let s = &scenario;
    let m = s.nominal_model.n_inputs();
    let p = s.nominal_model.n_outputs();
    let reference = s.reference.lifted();
    let n_inputs = s.nominal.n_inputs();
    let shape = Shape {
        m,
        rows_in: n_inputs / m.max(1),
        p,
        rows_out: reference.len() / p.max(1),
        first_step: s.reference.window().step(0),
    };
    Ok(Opened {
        meta,
        loaded,
        spec,
        scenario,
        config_path,
        shape,
    })
}

/// A measured experiment: its input file's stem, u, y.
pub type Recorded = (String, Vec<f64>, Vec<f64>);

/// Every experiment of folder `dir` whose input and output are both there, in order (trials,
/// then probes per update), each checked as `step` checks it, with the folder's scenario
/// (for the run's signal): the measured pairs `ilc identify` identifies a model from.
///
/// # Errors
/// As `ilc learn step`: not a folder, an edited config, a malformed file.
pub fn recorded(dir: &Path) -> Result<(Scenario, Vec<Recorded>)> {
    let o = open(dir)?;
    let files = index(dir)?;
    let mut pairs = Vec::new();
    for label in files.outputs.keys() {
        let (Some(u), Some(y)) = (
            files.read(dir, &o.meta, o.shape, *label, false)?,
            files.read(dir, &o.meta, o.shape, *label, true)?,
        ) else {
            continue;
        };
        pairs.push((label.input_stem(), u, y));
    }
    Ok((o.scenario, pairs))
}

fn evaluate(dir: &Path, verify: bool) -> Result<State> {
    let shown = dir.display();
    let Opened {
        meta,
        loaded,
        spec,
        scenario,
        config_path,
        shape,
    } = open(dir)?;
    let s = &scenario;
    let reference = s.reference.lifted();
    let n_inputs = s.nominal.n_inputs();
    let files = index(dir)?;
    let count = |probe: bool| {
        files
            .outputs
            .keys()
            .filter(|l| {
                if probe {
                    matches!(l, Label::Probe(..))
                } else {
                    matches!(l, Label::Trial(..))
                }
            })
            .count()
    };
    let measured = (count(false), count(true));
    let mut state = State {
        dir: dir.to_path_buf(),
        name: loaded.config.name.clone(),
        kind: spec.method.kind(),
        meta,
        result: engine::failed(&spec, crate::record::Stage::Design, String::new()),
        next: None,
        next_u: None,
        measured,
        read: 0,
        stored: None,
        shape,
        dt: loaded.config.scenario.dt,
    };
    let Runs::Law(learn) = spec.method.runs() else {
        return Err(input_err(format!(
            "{}: run {:?} does not learn across trials",
            config_path.display(),
            spec.name
        )));
    };
    // `design = "identified"`: identification trials, then u_000, then the law is designed
    // on the model identified from them (every step identifies again from the files).
    let identified_scenario;
    let mut identification = None;
    let s: &Scenario = if spec.design == methods::Design::Identified {
        match identification_phase(dir, &state.meta, shape, &files, s)? {
            Err((next, u)) => {
                state.next = Some(next);
                state.next_u = Some(u);
                return Ok(state);
            }
            Ok(design) => {
                identified_scenario = match engine::on_identified(s, &spec, &design) {
                    Ok(view) => view,
                    Err((stage, reason)) => {
                        state.result = engine::failed(&spec, stage, reason);
                        return Ok(state);
                    }
                };
                identification = Some(design.summary());
                &identified_scenario
            }
        }
    } else {
        s
    };
    let Designed {
        mut law,
        mut extras,
    } = match learn.law(&DesignModel::of(s)).and_then(|d| {
        Ok(Designed {
            law: methods::scheduled(d.law, spec.schedule, s.reference.n_outputs())?,
            extras: d.extras,
        })
    }) {
        Ok(d) => d,
        Err(e) => {
            state.result =
                engine::failed(&spec, crate::record::Stage::Design, format!("design: {e}"));
            return Ok(state);
        }
    };
    if let Some(summary) = identification {
        extras.insert("identification".into(), summary);
    }
    // A law over a task list (basis feedforward): trial k tracks tasks[k mod R], from θ = 0.
    let tasks = learn.tasks();
    let reference = tasks.map_or(reference, |t| t.references[0].as_slice());
    let on_file = read_stored(dir, &state.meta)?;
    if let Some(st) = &on_file {
        st.session
            .check_resumable(reference, n_inputs, &spec.stop, s.guard())
            .map_err(|e| {
                input_err(format!(
                    "{shown}/{LOOP}: {e}; remove it to replay the recorded trials"
                ))
            })?;
    }
    // The stored loop is resumed unless --verify asks for the replay, or an output it has
    // read is gone (deleted to measure again): then the replay honours the files.
    let resumable = on_file
        .as_ref()
        .filter(|st| !verify && has_read(&files, &st.session));
    let (mut session, memory) = match resumable.cloned() {
        Some(st) => (st.session, st.memory),
        None => {
            let looped = methods::session(s, &spec.stop).unclocked(true);
            let fresh = match tasks {
                Some(t) => looped.start_tasks(&t.references, &vec![0.0; n_inputs]),
                None => looped.start(reference, &s.initial.u0),
            }
            .map_err(|e| input_err(format!("{shown}: {e}")))?;
            (fresh, serde_json::Value::Null)
        }
    };
    law.restore(&memory)
        .map_err(|e| input_err(format!("{shown}/{LOOP}: {e}")))?;
    // --verify: the replay must pass through the stored loop (compared as the file it is, so
    // that a non-finite number written as null compares equal to itself).
    let mut check_at = on_file.as_ref().filter(|_| verify).map(|st| {
        let bytes = serde_json::to_vec(st).unwrap_or_default();
        (st.session.measured(), bytes)
    });
    let matches_stored = |session: &Session, law: &dyn LearningLaw, bytes: &[u8]| {
        let now = Stored {
            format: FORMAT,
            fingerprint: state.meta.fingerprint.clone(),
            session: session.clone(),
            memory: law.memory(),
        };
        serde_json::to_vec(&now).unwrap_or_default() == bytes
    };
    let mismatch = || {
        input_err(format!(
            "{shown}/{LOOP}: is not the loop that replaying the recorded trials gives (the folder was edited, or this ilc computes differently); remove it to continue from the replay"
        ))
    };
    let mut read = 0;
    let mut next = None;
    loop {
        if let Some((at, bytes)) = &check_at {
            if session.measured() == *at {
                if !matches_stored(&session, law.as_ref(), bytes) {
                    return Err(mismatch());
                }
                check_at = None;
            }
        }
        let Some((experiment, u)) = session.ask() else {
            break;
        };
        let label = Label::of(experiment);
        let recorded = files.read(dir, &state.meta, shape, label, false)?;
        if let Some(rec) = &recorded {
            let gap = relative_gap(u, rec);
            if gap > INPUT_TOLERANCE || u.len() != rec.len() {
                return Err(input_err(format!(
                    "{shown}/{}.csv is not the input the law computes now (relative difference {gap:.1e}): the folder was edited, or this ilc computes differently; start a new folder with `ilc learn init`",
                    label.input_stem()
                )));
            }
        }
        let Some(y) = files.read(dir, &state.meta, shape, label, true)? else {
            next = Some((
                Next {
                    label,
                    input: format!("{}.csv", label.input_stem()),
                    output: format!("{}.csv", label.output_stem()),
                    probe: matches!(label, Label::Probe(..)),
                    written: recorded.is_some(),
                    identification: false,
                    reference: match (tasks, label) {
                        (Some(t), Label::Trial(k)) => {
                            Some(t.names[k % t.names.len()].as_str().into())
                        }
                        _ => None,
                    },
                },
                u.to_vec(),
            ));
            break;
        };
        session
            .tell(law.as_mut(), &y)
            .map_err(|e| input_err(format!("{shown}/{}.csv: {e}", label.output_stem())))?;
        read += 1;
    }
    if check_at.is_some() {
        // The replay ended before the stored loop's count: the stored one read outputs that
        // are not in the folder.
        return Err(mismatch());
    }
    if let Some((n, u)) = next {
        state.next = Some(n);
        state.next_u = Some(u);
    }
    let now = Stored {
        format: FORMAT,
        fingerprint: state.meta.fingerprint.clone(),
        session,
        memory: law.memory(),
    };
    state.read = read;
    state.result = result_of(
        &now.session,
        s,
        &spec,
        extras,
        law.as_ref(),
        &files,
        dir,
        &state.meta,
        shape,
    )?;
    state.stored = Some(now);
    Ok(state)
}

/// The identification phase of a `design = "identified"` run: the model, once every
/// `ident_j`'s output and then u_000's are measured, else the experiment to run next.
#[allow(clippy::type_complexity)]
fn identification_phase(
    dir: &Path,
    meta: &Meta,
    shape: Shape,
    files: &Index,
    s: &Scenario,
) -> Result<std::result::Result<crate::scenario::IdentifiedDesign, (Next, Vec<f64>)>> {
    let shown = dir.display();
    let spec = s.spec.identification.as_ref().ok_or_else(|| {
        input_err(format!(
            "{shown}: `design = \"identified\"` needs [identification]"
        ))
    })?;
    let excited =
        crate::identify::spec::inputs(s, spec).map_err(|e| input_err(format!("{shown}: {e}")))?;
    let next = |label: Label, u: &[f64], written: bool| {
        Err((
            Next {
                label,
                input: format!("{}.csv", label.input_stem()),
                output: format!("{}.csv", label.output_stem()),
                probe: false,
                written,
                identification: true,
                reference: None,
            },
            u.to_vec(),
        ))
    };
    // The identification trials first, u_000 (u₀) last: then every step between two inputs the
    // machine runs is one the guard bounds (two excitations differ by ≤ 2a ≤ max_input_change,
    // the last one returns to u₀ by ≤ a, and u_001 is guarded against u_000).
    let mut pairs = Vec::with_capacity(excited.len() + 1);
    for (j, u) in excited.iter().enumerate() {
        let label = Label::Ident(j + 1);
        if let Some(rec) = files.read(dir, meta, shape, label, false)? {
            let gap = relative_gap(u, &rec);
            if gap > INPUT_TOLERANCE || u.len() != rec.len() {
                return Err(input_err(format!(
                    "{shown}/{}.csv is not the identification input [identification] gives now (relative difference {gap:.1e}): the folder was edited; start a new folder with `ilc learn init`",
                    label.input_stem()
                )));
            }
        }
        match files.read(dir, meta, shape, label, true)? {
            Some(y) => pairs.push((u.clone(), y)),
            None => return Ok(next(label, u, files.inputs.contains_key(&label))),
        }
    }
    let Some(y0) = files.read(dir, meta, shape, Label::Trial(0), true)? else {
        let written = files.inputs.contains_key(&Label::Trial(0));
        return Ok(next(Label::Trial(0), &s.initial.u0, written));
    };
    pairs.insert(0, (s.initial.u0.clone(), y0));
    crate::identify::spec::design_from(s, spec, &pairs)
        .map(Ok)
        .map_err(|e| input_err(format!("{shown}: the identification trials: {e}")))
}

/// Whether every output the stored loop has read is still in the folder (its trials by
/// name, its probes by count).
fn has_read(files: &Index, session: &Session) -> bool {
    let trials = session.history().error_2.len();
    let probes = session.measured().saturating_sub(trials);
    let probe_files = files
        .outputs
        .keys()
        .filter(|l| matches!(l, Label::Probe(..)))
        .count();
    (0..trials).all(|k| files.outputs.contains_key(&Label::Trial(k))) && probe_files >= probes
}

/// `loop.json`, if the folder has one (one of another fingerprint is refused).
fn read_stored(dir: &Path, meta: &Meta) -> Result<Option<Stored>> {
    let path = dir.join(LOOP);
    let Ok(bytes) = std::fs::read(&path) else {
        return Ok(None);
    };
    let stored: Stored = serde_json::from_slice(&bytes).map_err(|e| {
        input_err(format!(
            "{}: {e}; remove it to replay the recorded trials",
            path.display()
        ))
    })?;
    if stored.format != FORMAT || stored.fingerprint != meta.fingerprint {
        return Err(input_err(format!(
            "{}: not this folder's loop (format {}, fingerprint {}); remove it to replay the recorded trials",
            path.display(),
            stored.format,
            stored.fingerprint
        )));
    }
    Ok(Some(stored))
}

/// The run so far, as `ilc run` reports it: the measured trials, the law's records; wall
/// times are not the machine's, so they are dropped.
#[allow(clippy::too_many_arguments)]
fn result_of(
    session: &Session,
    s: &Scenario,
    spec: &RunSpec,
    extras: serde_json::Map<String, serde_json::Value>,
    law: &dyn LearningLaw,
    files: &Index,
    dir: &Path,
    meta: &Meta,
    shape: Shape,
) -> Result<RunResult> {
    let running = session.status().is_none();
    let mut done = methods::finished(session.clone().into_outcome(), 0.0, extras, law);
    if running {
        // The last snapshot is the last measured trial's (before the records that read it:
        // the diagnosis and the intersample error are of that trial).
        if let Some(k) = done.trace.history.error_2.len().checked_sub(1) {
            if done.trace.snapshots.last().map(|s| s.iteration) != Some(k) {
                let label = Label::Trial(k);
                if let (Some(u), Some(y)) = (
                    files.read(dir, meta, shape, label, false)?,
                    files.read(dir, meta, shape, label, true)?,
                ) {
                    done.trace.snapshots.push(Snapshot { iteration: k, u, y });
                }
            }
        }
    }
    let mut r = engine::completed(s, spec, done, 0.0);
    if running {
        // The loop waits for a measurement: not an outcome (the folder's status says so).
        r.trace.message = None;
    }
    r.trace.history.seconds.clear();
    r.seconds = crate::record::Seconds::default();
    for v in r.extras.values_mut() {
        drop_seconds(v);
    }
    Ok(r)
}

/// Removes the `seconds` of a method's numbers (e.g. each QP solve's time): they time the
/// replay, not the machine, and would make every `step` write a different summary.
fn drop_seconds(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            map.remove("seconds");
            map.values_mut().for_each(drop_seconds);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(drop_seconds),
        _ => {}
    }
}
