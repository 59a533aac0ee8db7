//! Result files: `summary.json`, per-run `history.csv` / `trajectory.csv` / `.npy`, and
//! `report.md` with the presentation's Table 1 recomputed. Every file is written atomically
//! (a temporary name in the same folder, then a rename).
use crate::execute::RunResult;
use crate::scenario::{InitialInput, Scenario};
use anyhow::{Context, Result};
use ilc_model::Contraction;
use npyz::WriterBuilder;
use serde::Serialize;
use std::fmt::Write as _;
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
}

impl From<Contraction> for ContractionSummary {
    fn from(c: Contraction) -> Self {
        Self {
            norm: c.norm,
            spectral_radius: c.spectral_radius,
            sigma_min: c.sigma_min,
            sigma_max: c.sigma_max,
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
    for k in 0..r.error_norms.len() {
        let _ = writeln!(
            s,
            "{k},{},{},{},{},{}",
            fmt_f(r.error_norms[k]),
            r.error_inf.get(k).map_or(String::new(), |v| fmt_f(*v)),
            r.trials_per_iteration
                .get(k)
                .map_or(String::new(), |v| v.to_string()),
            r.steps
                .get(k)
                .copied()
                .flatten()
                .map_or(String::new(), fmt_f),
            r.iteration_seconds
                .get(k)
                .map_or(String::new(), |v| fmt_f(*v)),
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
    let first = r.snapshots.first();
    let last = r.snapshots.last();
    let mut s = String::from("step,t");
    for (tag, _) in [("ref", ()), ("first", ()), ("last", ())] {
        for j in 0..p {
            let _ = write!(s, ",{tag}_{j}");
        }
    }
    s.push('\n');
    for i in 0..window.n_steps {
        let step = window.step(i);
        let _ = write!(s, "{step},{}", fmt_f(step as f64 * scenario.config.dt));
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
    if r.snapshots.is_empty() {
        return Ok(files);
    }
    put("trajectory.csv", trajectory_csv(scenario, r))?;
    let (m, p) = (
        scenario.nominal_model.n_inputs(),
        scenario.nominal_model.n_outputs(),
    );
    let n = scenario.config.steps;
    for (tag, snap) in [("first", r.snapshots.first()), ("last", r.snapshots.last())] {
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
        npy_2d(&r.error_norms, r.error_norms.len(), 1)?,
    )?;
    Ok(files)
}

/// The presentation's claim for a method, from its Table 1.
fn claim(kind: &str) -> (&'static str, &'static str) {
    match kind {
        "mpc" => ("Most accurate", "×"),
        "qp" => ("Less accurate", "< 10"),
        "lqr" => ("Less accurate", "< 10"),
        "gradient" => ("×", "> 200"),
        _ => ("—", "— (not in Table 1)"),
    }
}

fn label(kind: &str) -> &'static str {
    match kind {
        "mpc" => "MPC",
        "qp" => "ILC-QP",
        "lqr" => "ILC-LQR",
        "gradient" => "ILC-MF",
        "pd" => "ILC with L(q), Q(q)",
        "norm_optimal" => "ILC norm-optimal",
        _ => "?",
    }
}

fn model_required(kind: &str) -> &'static str {
    match kind {
        "mpc" => "nominal model, every step",
        "qp" | "lqr" | "norm_optimal" => "nominal lifted G",
        "gradient" => "none (one extra trial)",
        "pd" => "none (double-integrator structure)",
        _ => "?",
    }
}

fn iterations_text(r: &RunResult) -> String {
    match r.status.as_str() {
        "converged" => r.iterations.to_string(),
        "no_learning" => "× (no learning)".into(),
        "failed" => "failed".into(),
        other => format!("not within {} ({})", r.iterations, other.replace('_', " ")),
    }
}

/// One sentence per row on whether it matches the presentation, and why not.
fn verdict(r: &RunResult, other: &[RunResult]) -> String {
    match (r.kind, r.status.as_str()) {
        (_, "failed") => format!(
            "Failed: {}.",
            r.message.as_deref().unwrap_or("unknown error")
        ),
        ("mpc", _) => {
            let same = r
                .error_norms
                .windows(2)
                .all(|w| (w[0] - w[1]).abs() <= 1e-9 * w[0].abs().max(1.0));
            format!(
                "Agrees: no error convergence — ‖e‖₂ = {:.4} in each of {} trials{}, max |e| = {:.4}; it has no memory of past trials.",
                r.final_error,
                r.trials,
                if same { " (identical)" } else { "" },
                r.max_abs_error
            )
        }
        ("qp", "converged") if r.iterations < 10 => format!(
            "Agrees: {} iterations; the error shrinks by ‖I − G_a G_n⁻¹‖ = |1 − m| each iteration.",
            r.iterations
        ),
        ("lqr", "converged") if r.iterations < 10 => {
            format!("Agrees: {} iterations.", r.iterations)
        }
        ("lqr", _) => {
            let mut s = format!(
                "Differs: {} iterations, not < 10. ",
                if r.status == "converged" {
                    r.iterations.to_string()
                } else {
                    format!("no convergence within {}", r.iterations)
                }
            );
            if let Some(m) = &r.lqr_modes {
                let _ = write!(
                    s,
                    "Per iteration the LQR law multiplies the error along the i-th singular direction of G by r/(r + s_i²p_i) (nominal); for the small singular values (σ_min = {:.2e}, σ_max = {:.2e}) that factor is ≈ 1 − s_i·√(q/r): the slowest of the {} modes contracts by {:.6} per iteration{}, and {} modes by more than 0.5. Those directions carry enough of the DC input's error to hold ‖e‖₂ above the tolerance for many iterations. ",
                    m.sigma_min,
                    m.sigma_max,
                    m.modes,
                    m.slowest_factor,
                    m.slowest_factor_actual
                        .map(|f| format!(" ({f:.6} on the actual plant)"))
                        .unwrap_or_default(),
                    m.modes_above_half
                );
            }
            s.push_str("Weights with r ≪ q (configs/lqr-fast.toml) make every mode fast and reproduce the presentation's < 10.");
            s
        }
        ("gradient", st) => {
            let after200 = r.error_norms.get(200).copied();
            let reached = r.error_norms.iter().any(|&e| e <= r.tolerance);
            let monotone = r.error_norms.windows(2).all(|w| w[1] <= w[0]);
            format!(
                "{}: {}{}; the error is {}monotone. The BB step uses only measured gradients (one extra trial per iteration), and the slow directions of Gᵀ G (condition number ≈ (σ_max/σ_min)²) dominate.",
                if st == "converged" && r.iterations <= 200 { "Differs" } else { "Agrees (> 200)" },
                if reached {
                    format!("reaches {} after {} iterations", r.tolerance, r.iterations)
                } else {
                    format!("never reaches {} within {} iterations (final ‖e‖₂ = {:.4})", r.tolerance, r.iterations, r.final_error)
                },
                after200.map(|e| format!(", ‖e‖₂ = {e:.4} after 200")).unwrap_or_default(),
                if monotone { "" } else { "not " }
            )
        }
        ("pd", "converged") => {
            let qp = other
                .iter()
                .find(|o| o.kind == "qp" && o.status == "converged");
            format!(
                "Not in Table 1 (the presentation's future work): {} iterations, {}model-free apart from the double-integrator structure of L(q), at O(N) per update.",
                r.iterations,
                qp.map(|q| format!("like ILC-QP's {} but ", q.iterations)).unwrap_or_default()
            )
        }
        (_, st) => format!(
            "{}: {} after {} iterations.",
            st.replace('_', " "),
            r.final_error,
            r.iterations
        ),
    }
}

/// `report.md`.
pub fn report_md(
    scenario: &Scenario,
    contraction: Option<&ContractionSummary>,
    runs: &[RunResult],
) -> String {
    let c = &scenario.config;
    let mut s = String::new();
    let _ = writeln!(s, "# {}: results\n", c.name);
    let _ = writeln!(
        s,
        "N = {} steps, dt = {} s. Initial input: {} (Σuᵀu = {:.3}, max |u| = {:.3}); ‖e‖₂ of u₀ on the nominal model {:.4}, on the actual plant {:.4}.",
        c.steps,
        c.dt,
        scenario.initial.kind,
        scenario.initial.objective,
        scenario.initial.max_abs_input,
        scenario.initial.error_nominal,
        scenario.initial.error_actual
    );
    if let Some(k) = contraction {
        let _ = writeln!(
            s,
            "Contraction certificate ‖I − G_actual G_nominal⁻¹‖₂ = {:.6} (spectral radius {:.6}; σ(G_nominal) ∈ [{:.3e}, {:.3e}]).",
            k.norm, k.spectral_radius, k.sigma_min, k.sigma_max
        );
    }
    let _ = writeln!(s, "\n## Table 1, recomputed\n");
    let _ = writeln!(
        s,
        "| controller | run | model required | iterations to ‖e‖₂ ≤ tol | final ‖e‖₂ | trials | time [s] | presentation: model | presentation: convergence |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for r in runs {
        let (cm, cc) = claim(r.kind);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.4e} | {} | {:.4} | {} | {} |",
            label(r.kind),
            r.name,
            model_required(r.kind),
            iterations_text(r),
            r.final_error,
            r.trials,
            r.seconds.total,
            cm,
            cc
        );
    }
    let _ = writeln!(s, "\n## Row by row\n");
    for r in runs {
        let _ = writeln!(
            s,
            "- **{}** (`{}`): {}",
            label(r.kind),
            r.name,
            verdict(r, runs)
        );
    }
    let failed: Vec<&str> = runs
        .iter()
        .filter(|r| !r.ok())
        .map(|r| r.name.as_str())
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(
            s,
            "\nFailed runs: {} — the other runs' results are complete.",
            failed.join(", ")
        );
    }
    s
}

/// The table printed on stdout.
pub fn table(runs: &[RunResult]) -> String {
    let mut rows = vec![[
        "method".to_string(),
        "model required".into(),
        "status".into(),
        "iterations".into(),
        "trials".into(),
        "final ‖e‖₂".into(),
        "time [s]".into(),
    ]];
    for r in runs {
        rows.push([
            format!("{} ({})", r.name, r.kind),
            model_required(r.kind).into(),
            r.status.clone(),
            r.iterations.to_string(),
            r.trials.to_string(),
            format!("{:.4e}", r.final_error),
            format!("{:.4}", r.seconds.total),
        ]);
    }
    render(&rows)
}

/// Renders rows as an aligned text table (first row = header).
pub fn render<const K: usize>(rows: &[[String; K]]) -> String {
    let mut width = [0usize; K];
    for row in rows {
        for (w, cell) in width.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let mut s = String::new();
    for (i, row) in rows.iter().enumerate() {
        for (j, cell) in row.iter().enumerate() {
            let pad = width[j] - cell.chars().count();
            s.push_str(cell);
            if j + 1 < K {
                s.push_str(&" ".repeat(pad + 2));
            }
        }
        s.push('\n');
        if i == 0 {
            let total: usize = width.iter().sum::<usize>() + 2 * (K - 1);
            s.push_str(&"─".repeat(total));
            s.push('\n');
        }
    }
    s
}
