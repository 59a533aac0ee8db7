//! Result files: `summary.json`, per-run `history.csv` / `trajectory.csv` / `.npy`
//! ([`report`]: `report.md` with the presentation's Table 1 recomputed; [`store`]: run
//! folders that are complete or absent). Every file is written atomically (a temporary name
//! in the same folder, then a rename).
use crate::record::RunResult;
use crate::scenario::{InitialInput, Scenario};
use anyhow::{Context, Result};
use ilc_model::Contraction;
use npyz::WriterBuilder;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

pub mod report;
pub mod store;

pub use report::{render, report_md, table};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a half-written file (no fsync: results are cheap to recompute).
///
/// # Errors
/// I/O errors, with the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        std::fs::remove_file(&tmp).ok();
    }
    result.with_context(|| format!("writing {}", path.display()))
}

/// The contraction certificate as written to the summary.
#[derive(Debug, Clone, Serialize)]
pub struct ContractionSummary {
    /// ‖I − G_a G_n⁻¹‖₂.
    pub norm: f64,
    /// ρ(I − G_a G_n⁻¹).
    pub spectral_radius: f64,
    /// σ_min(G_nominal).
    pub sigma_min: f64,
    /// σ_max(G_nominal).
    pub sigma_max: f64,
    /// How the four numbers were computed (method, tolerance, Lanczos steps).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<crate::scenario::Accuracy>,
}

impl From<Contraction> for ContractionSummary {
    fn from(c: Contraction) -> Self {
        Self {
            norm: c.norm,
            spectral_radius: c.spectral_radius,
            sigma_min: c.sigma_min,
            sigma_max: c.sigma_max,
            accuracy: None,
        }
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary<'a> {
    /// Experiment name.
    pub name: &'a str,
    /// The config file.
    pub config: String,
    /// Sample time.
    pub dt: f64,
    /// Trial length.
    pub steps: usize,
    /// u_0 (None when the scenario could not be built, see `scenario_error`).
    pub initial_input: Option<&'a InitialInput>,
    /// Why the scenario (models, reference, initial input) could not be built; every run is
    /// then `failed` with this reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenario_error: Option<String>,
    /// Certificate (None if it could not be computed, see `contraction_error`).
    pub contraction: Option<ContractionSummary>,
    /// Why the certificate is missing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contraction_error: Option<String>,
    /// All runs, in config order.
    pub runs: &'a [RunResult],
    /// Names of runs that failed (their entries say why; the others are complete).
    pub failed_runs: Vec<&'a str>,
    /// Runs whose complete results were kept from an earlier, interrupted `ilc run`
    /// (`--resume`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub resumed_runs: Vec<&'a str>,
    /// What the methods found questionable about their models when the config was read
    /// (e.g. a zero of G on the unit circle under an inverse learning function).
    #[serde(skip_serializing_if = "<[String]>::is_empty")]
    pub warnings: &'a [String],
    /// Seconds for the whole command up to writing the summary.
    pub wall_seconds: f64,
}

fn fmt_f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.10e}")
    } else {
        format!("{v}")
    }
}

/// `history.csv` of a run.
pub fn history_csv(r: &RunResult) -> Vec<u8> {
    let mut s = String::from("iteration,error_2,error_inf,trials,step,seconds\n");
    let h = &r.trace.history;
    for (k, e2) in h.error_2.iter().enumerate() {
        let _ = writeln!(
            s,
            "{k},{},{},{},{},{}",
            fmt_f(*e2),
            h.error_inf.get(k).map_or(String::new(), |v| fmt_f(*v)),
            h.trials.get(k).map_or(String::new(), |v| v.to_string()),
            h.step
                .get(k)
                .copied()
                .flatten()
                .map_or(String::new(), fmt_f),
            h.seconds.get(k).map_or(String::new(), |v| fmt_f(*v)),
        );
    }
    s.into_bytes()
}

/// `trajectory.csv` of a run: t, the reference and the outputs of the first and the last
/// stored iteration, one row per output sample.
pub fn trajectory_csv(scenario: &Scenario, r: &RunResult) -> Vec<u8> {
    let p = scenario.nominal_model.n_outputs();
    let window = scenario.reference.window();
    let y_ref = scenario.reference.lifted();
    let first = r.trace.snapshots.first();
    let last = r.trace.snapshots.last();
    let mut s = String::from("step,t");
    for (tag, _) in [("ref", ()), ("first", ()), ("last", ())] {
        for j in 0..p {
            let _ = write!(s, ",{tag}_{j}");
        }
    }
    s.push('\n');
    for i in 0..window.n_steps {
        let step = window.step(i);
        let _ = write!(s, "{step},{}", fmt_f(step as f64 * scenario.spec.dt));
        for src in [
            Some(y_ref),
            first.map(|x| x.y.as_slice()),
            last.map(|x| x.y.as_slice()),
        ] {
            for j in 0..p {
                let v = src
                    .and_then(|v| v.get(i * p + j))
                    .copied()
                    .unwrap_or(f64::NAN);
                let _ = write!(s, ",{}", fmt_f(v));
            }
        }
        s.push('\n');
    }
    s.into_bytes()
}

/// A 2-D `.npy` (rows × cols, C order) of f64.
///
/// # Errors
/// Encoding errors.
pub fn npy_2d(data: &[f64], rows: usize, cols: usize) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[rows as u64, cols as u64])
            .writer(&mut buf)
            .begin_nd()?;
        w.extend(data.iter().copied())?;
        w.finish()?;
    }
    Ok(buf)
}

/// Writes the per-run files into `dir/<run>/`.
///
/// # Errors
/// I/O errors.
pub fn write_run_files(dir: &Path, scenario: &Scenario, r: &RunResult) -> Result<Vec<PathBuf>> {
    write_run_files_in(&dir.join(&r.name), scenario, r)
}

/// Writes a run's files into `run_dir` (created if needed).
///
/// # Errors
/// I/O errors.
pub fn write_run_files_in(
    run_dir: &Path,
    scenario: &Scenario,
    r: &RunResult,
) -> Result<Vec<PathBuf>> {
    let run_dir = run_dir.to_path_buf();
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let mut files = Vec::new();
    let mut put = |name: &str, bytes: Vec<u8>| -> Result<()> {
        let path = run_dir.join(name);
        write_atomic(&path, &bytes)?;
        files.push(path);
        Ok(())
    };
    put("history.csv", history_csv(r))?;
    if let Some(learned) = r.extras.get("feedforward") {
        // θ with its basis definition: `[initial_input] kind = "feedforward"` reads it.
        put(
            "feedforward.json",
            serde_json::to_vec_pretty(learned).unwrap_or_default(),
        )?;
    }
    if r.trace.snapshots.is_empty() {
        return Ok(files);
    }
    put("trajectory.csv", trajectory_csv(scenario, r))?;
    let (m, p) = (
        scenario.nominal_model.n_inputs(),
        scenario.nominal_model.n_outputs(),
    );
    let n = scenario.spec.steps;
    let snaps = &r.trace.snapshots;
    for (tag, snap) in [("first", snaps.first()), ("last", snaps.last())] {
        if let Some(s) = snap {
            if s.u.len() == n * m {
                put(&format!("u_{tag}.npy"), npy_2d(&s.u, n, m)?)?;
            }
            if s.y.len() == n * p {
                put(&format!("y_{tag}.npy"), npy_2d(&s.y, n, p)?)?;
            }
        }
    }
    put(
        "error_norms.npy",
        npy_2d(r.error_norms(), r.error_norms().len(), 1)?,
    )?;
    Ok(files)
}

/// FNV-1a, 64 bit, as 16 hex digits: a stable fingerprint (std's `DefaultHasher` may change
/// between releases).
pub fn fnv1a64_hex(text: &str) -> String {
    format!("{:016x}", crate::encoding::fnv1a64(text))
}

/// One row of `sweep.csv`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SweepRow {
    /// Grid point (0-based).
    pub point: usize,
    /// Value of each swept key, in axis order.
    pub values: Vec<f64>,
    /// Run name.
    pub run: String,
    /// Run status.
    pub status: String,
    /// Iterations.
    pub iterations: usize,
    /// Final ‖e‖₂.
    pub final_error: f64,
    /// ‖I − G_a G_n⁻¹‖₂ at this point (NaN if not computable).
    pub contraction_norm: f64,
    /// With `[noise]`: the last iteration's mean over seeds of ‖r − y_true‖²
    /// (`monte_carlo.true_error_ms`); NaN without noise.
    #[serde(default = "nan")]
    pub true_error_ms: f64,
}

fn nan() -> f64 {
    f64::NAN
}
