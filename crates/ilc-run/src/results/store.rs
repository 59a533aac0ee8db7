//! Run folders that are complete or absent: each run's files are written under a hidden
//! temporary name with its record [`RUN_MARKER`] last, then renamed; `--force` builds the
//! whole folder beside the old one and swaps it in; `--resume` keeps the runs whose record
//! reads back with the current fingerprint.
use crate::methods::RunSpec;
use crate::record::{RunResult, RunStatus, Seconds, Trace};
use crate::scenario::Scenario;
use crate::schema::Config;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file a run's folder gets last: the run's full record. A run folder without it is not
/// a result (it cannot exist under its final name: run folders are built under a hidden
/// temporary name and renamed).
pub const RUN_MARKER: &str = "run.json";

/// The parent folder of `p` (`.` for a bare name).
pub fn parent_of(p: &Path) -> PathBuf {
    match p.parent() {
        Some(q) if !q.as_os_str().is_empty() => q.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// `parent/.<name>.<tag>-<pid>`: a hidden sibling of `dir`.
pub fn sibling(dir: &Path, tag: &str) -> Result<PathBuf> {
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
pub fn remove_leftovers(dir: &Path) {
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
pub fn remove_stale_siblings(dir: &Path) {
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

/// Puts the finished `stage` folder in the place of `dir`: `dir` is renamed aside, `stage`
/// renamed in, the old folder removed. A kill at any point leaves `dir` either the old or the
/// new complete folder (or, between the two renames, absent, with both kept aside).
pub fn replace_dir(stage: &Path, dir: &Path) -> Result<()> {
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
pub fn write_run(work: &Path, scenario: &Scenario, r: &RunResult, fingerprint: &str) -> Result<()> {
    let target = work.join(&r.name);
    let stage = work.join(format!(".{}.partial-{}", r.name, std::process::id()));
    let result = (|| -> Result<()> {
        if stage.exists() {
            std::fs::remove_dir_all(&stage)?;
        }
        super::write_run_files_in(&stage, scenario, r)?;
        let json = record_json(r, fingerprint)?;
        super::write_atomic(&stage.join(RUN_MARKER), &json)?;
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

/// A stable fingerprint of everything a run's result depends on: the run spec and the
/// scenario's keys (not the other runs, not the experiment's name).
pub fn fingerprint(config: &Config, spec: &RunSpec) -> String {
    let c = &config.scenario;
    super::fnv1a64_hex(&format!(
        "{}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}",
        env!("CARGO_PKG_VERSION"),
        spec,
        c.dt,
        c.steps,
        c.nominal,
        c.actual,
        c.initial_state,
        c.reference,
        c.initial_input,
        // A guarded run is another run: --resume must not keep an unguarded one.
        c.guard
    ))
}

/// `<run>/run.json`: everything a [`RunResult`] holds, with the fingerprint of the config it
/// was computed for.
#[derive(Debug, Serialize, Deserialize)]
struct RunRecord {
    format: u32,
    fingerprint: String,
    name: String,
    status: RunStatus,
    #[serde(flatten)]
    trace: Trace,
    seconds: Seconds,
    extras: serde_json::Map<String, serde_json::Value>,
}

// 3: `seconds.per_iteration` is the loop's clock and `seconds.other` exists; a record of an
// older format is run again rather than mixed into a summary with the other definition.
const FORMAT: u32 = 3;

fn record_json(r: &RunResult, fingerprint: &str) -> Result<Vec<u8>> {
    let record = RunRecord {
        format: FORMAT,
        fingerprint: fingerprint.into(),
        name: r.name.clone(),
        status: r.status.clone(),
        trace: r.trace.clone(),
        seconds: r.seconds,
        extras: r.extras.clone(),
    };
    serde_json::to_vec(&record).context("encoding run.json")
}

/// The result stored in `run_dir` if it is complete and was computed for `fingerprint`.
pub fn load_record(run_dir: &Path, spec: &RunSpec, fingerprint: &str) -> Option<RunResult> {
    let bytes = std::fs::read(run_dir.join(RUN_MARKER)).ok()?;
    let rec: RunRecord = serde_json::from_slice(&bytes).ok()?;
    if rec.format != FORMAT || rec.fingerprint != fingerprint || rec.name != spec.name {
        return None;
    }
    if !run_dir.join("history.csv").is_file() {
        return None;
    }
    let learns = spec.method.learns();
    Some(RunResult {
        name: rec.name,
        kind: spec.method.kind(),
        status: rec.status,
        trace: rec.trace,
        seconds: rec.seconds,
        tolerance: spec.stop.tolerance,
        max_iterations: if learns { spec.stop.max_iterations } else { 0 },
        extras: rec.extras,
    })
}
