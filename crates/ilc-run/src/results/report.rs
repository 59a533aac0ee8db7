//! `report.md` (the presentation's Table 1 recomputed, and a sentence per run) and the table
//! printed on stdout. Every label and verdict comes from the run's method.
use super::ContractionSummary;
use crate::methods::RunSpec;
use crate::record::{RunResult, RunStatus};
use crate::scenario::{InitialInputSpec, Scenario};
use std::fmt::Write as _;

fn iterations_text(r: &RunResult) -> String {
    match &r.status {
        RunStatus::Law(ilc_laws::Status::Converged) => r.iterations().to_string(),
        RunStatus::NoLearning(crate::record::NoLearning::Completed) => "× (no learning)".into(),
        RunStatus::Failed { .. } => "failed".into(),
        other => format!(
            "not within {} ({})",
            r.iterations(),
            other.as_str().replace('_', " ")
        ),
    }
}

/// max |u| per channel of the run's last input, e.g. `31.2, 0.808`.
fn max_input_text(r: &RunResult) -> String {
    r.max_abs_input().map_or_else(
        || "—".into(),
        |v| {
            v.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        },
    )
}

/// The runs whose last input exceeds the bound the study gave u₀ (collocation's `u_max`): an
/// input that "converges" by commanding more than the machine's actuator can give.
fn over_bound(scenario: &Scenario, runs: &[RunResult]) -> Option<String> {
    let InitialInputSpec::Collocation {
        u_max: Some(bound), ..
    } = scenario.spec.initial_input
    else {
        return None;
    };
    let over: Vec<String> = runs
        .iter()
        .filter_map(|r| {
            let peak = r.max_abs_input()?.into_iter().fold(0.0_f64, f64::max);
            (peak > bound).then(|| format!("`{}` ({peak:.3})", r.name))
        })
        .collect();
    (!over.is_empty()).then(|| {
        format!(
            "Last inputs beyond the study's actuator bound |u| ≤ {bound} (the bound of u₀'s collocation, not enforced on these laws): {}. See `configs/seed-limits.toml` for the same laws on a machine that saturates there.",
            over.join(", ")
        )
    })
}

/// The "model required" column: the kind's, or for a data-driven run the model its
/// identification trials gave ("identified from 3 trials", with the kind's own words after).
fn model_used(spec: &RunSpec, r: &RunResult) -> String {
    let kind = spec.method.shown().model_required;
    match r.extras.get("identification") {
        Some(id) => format!(
            "{} (identified from {} trials)",
            kind.replace("nominal ", ""),
            id["trials"]
        ),
        None => kind.to_string(),
    }
}

/// One sentence per row on whether it matches the presentation, and why not.
fn verdict(spec: &RunSpec, r: &RunResult, all: &[RunResult]) -> String {
    if let RunStatus::Failed { reason, .. } = &r.status {
        return format!("Failed: {reason}.");
    }
    let said = spec.method.verdict(r, all).unwrap_or_else(|| {
        format!(
            "{}: {} after {} iterations.",
            r.status.as_str().replace('_', " "),
            r.final_error(),
            r.iterations()
        )
    });
    // Which model every update used: a data-driven run's, from its identification trials.
    match r.extras.get("identification") {
        Some(id) => format!(
            "{said} Every update designed on the model identified from {} trials on the machine (u₀ and {} with {}): {}, {}{}.",
            id["trials"],
            id["trials"].as_u64().unwrap_or(1).saturating_sub(1),
            id["excitation"].as_str().unwrap_or("an excitation"),
            id["method_text"].as_str().unwrap_or(""),
            id["model"].as_str().unwrap_or(""),
            id["noise_sigma"]
                .as_f64()
                .map_or(String::new(), |s| format!(", σ̂ = {s:.3e}"))
        ),
        None => said,
    }
}

/// `report.md`.
pub fn report_md(
    name: &str,
    scenario: &Scenario,
    contraction: Option<&ContractionSummary>,
    specs: &[RunSpec],
    runs: &[RunResult],
) -> String {
    let c = &scenario.spec;
    let mut s = String::new();
    let _ = writeln!(s, "# {name}: results\n");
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
    if let Some(sel) = scenario.reference.selection() {
        let _ = writeln!(
            s,
            "A point-to-point task: ‖e‖₂ is the error at the {} prescribed points ({} lifted rows), nothing is prescribed between them; each run's certificate of the point errors' iteration e_P ← (I − S_a K) e_P is in `ilc check`.",
            sel.rows().len() / scenario.nominal_model.n_outputs().max(1),
            sel.rows().len()
        );
    } else if let Some(k) = contraction {
        let _ = writeln!(
            s,
            "Contraction certificate ‖I − G_actual G_nominal⁻¹‖₂ = {:.6} (spectral radius {:.6}; σ(G_nominal) ∈ [{:.3e}, {:.3e}]){}.",
            k.norm,
            k.spectral_radius,
            k.sigma_min,
            k.sigma_max,
            match &k.accuracy {
                Some(a) if a.method == "lanczos" => format!(
                    ", by Lanczos to a relative {:.0e} in {} steps{}",
                    a.relative_tolerance,
                    a.iterations,
                    if a.converged { "" } else { " (not converged: lower bounds)" }
                ),
                Some(a) if a.method == "proportional" => {
                    ", exact: G_actual is a multiple of G_nominal".to_string()
                }
                Some(_) => ", by dense SVDs".to_string(),
                None => String::new(),
            }
        );
    }
    let _ = writeln!(s, "\n## Table 1, recomputed\n");
    let noisy = scenario.spec.noise.is_some();
    let _ = writeln!(
        s,
        "| controller | run | model required | iterations to ‖e‖₂ ≤ tol | final ‖e‖₂ | max \\|u\\| (last input, per channel) | trials | time [s] | presentation: model | presentation: convergence |{}",
        if noisy { " true ‖e‖₂ floor (mean ± std over seeds) |" } else { "" }
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|{}",
        if noisy { "---|" } else { "" }
    );
    for (spec, r) in specs.iter().zip(runs) {
        let m = &spec.method;
        let (cm, cc) = m.shown().claim.map_or(("—", "— (not in Table 1)"), |c| {
            (c.model, c.convergence)
        });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.4e} | {} | {} | {:.4} | {} | {} |{}",
            m.shown().label,
            r.name,
            model_used(spec, r),
            iterations_text(r),
            r.final_error(),
            max_input_text(r),
            r.trials(),
            r.seconds.total,
            cm,
            cc,
            if noisy {
                r.extra::<crate::noise::MonteCarlo>("monte_carlo")
                    .map(|mc| {
                        format!(
                            " {:.4e} ± {:.2e} |",
                            mc.final_true_error_mean, mc.final_true_error_std
                        )
                    })
                    .unwrap_or_else(|| " — |".into())
            } else {
                String::new()
            }
        );
    }
    if let Some(noise) = &scenario.spec.noise {
        noise_section(&mut s, noise, runs);
    }
    if let Some(limit) = scenario.input_limit() {
        let _ = writeln!(
            s,
            "\n## Input limits\n\nThe actual plant saturates at |u| ≤ {limit:?} (`input_limit`): the machine clamps every input component before its dynamics, so an input beyond it is not what the machine applied.\n"
        );
        let _ = writeln!(
            s,
            "| run | status | max \\|u\\| of the last input (per channel) | within `input_limit` |"
        );
        let _ = writeln!(s, "|---|---|---|---|");
        for r in runs {
            let (size, within) = match r.max_abs_input() {
                Some(m) => (
                    m.iter()
                        .map(|v| format!("{v:.4}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    if respects(&m, &limit) {
                        "yes"
                    } else {
                        "**no**"
                    },
                ),
                None => ("—".into(), "—"),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {size} | {within} |",
                r.name,
                r.status.as_str()
            );
        }
    }
    if let Some(line) = over_bound(scenario, runs) {
        let _ = writeln!(s, "\n{line}");
    }
    machine_section(&mut s, scenario, runs);
    let _ = writeln!(s, "\n## Row by row\n");
    for (spec, r) in specs.iter().zip(runs) {
        let _ = writeln!(
            s,
            "- **{}** (`{}`): {}",
            spec.method.shown().label,
            r.name,
            verdict(spec, r, runs)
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

/// What each run looks like on a machine: its best trial, its last input's error between the
/// samples (linear plants in continuous time), the guard's work, and where an error grew.
fn machine_section(s: &mut String, scenario: &Scenario, runs: &[RunResult]) {
    let guarded = scenario.guard().is_active();
    let _ = writeln!(
        s,
        "\n## Best trial and between the samples\n\nThe sampled error is the error at the sample instants; between them the continuous output under the held (ZOH) input can stray further (`intersample_error`: max over the trial of ‖y(t) − r̂(t)‖₂, r̂ the reference interpolated linearly between its samples, 32 points per sample; its floor is the chord error of a curved reference, 0.12 mm for the seed's circle). The guard of a machine is {}.\n",
        if guarded {
            "on (`[guard]`): no input beyond `input_limit` reaches the plant, a run stops at its first sustained growth (status `diverging`) and hands back its best input"
        } else {
            "off (`ilc run`'s default; `--set guard.enabled=true` turns it on, `ilc learn` has it on)"
        }
    );
    let _ = writeln!(
        s,
        "| run | status | best ‖e‖₂ (iteration) | last input: sampled max ‖e(t_k)‖₂ | last input: intersample max ‖e(t)‖₂ |{}",
        if guarded { " inputs clipped by the guard |" } else { "" }
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|{}",
        if guarded { "---|" } else { "" }
    );
    for r in runs {
        let best = r
            .best()
            .map_or_else(|| "—".into(), |(k, e)| format!("{e:.6} ({k})"));
        let inter = r.extras.get("intersample");
        let num = |key: &str| {
            inter
                .and_then(|v| v[key].as_f64())
                .map_or_else(|| "—".into(), |x| format!("{x:.4e}"))
        };
        let clipped = r.extras.get("guard").map_or_else(
            || " — |".into(),
            |g| {
                format!(
                    " {} ({} samples) |",
                    g["clipped_inputs"], g["clipped_samples"]
                )
            },
        );
        let _ = writeln!(
            s,
            "| {} | {} | {best} | {} | {} |{}",
            r.name,
            r.status.as_str(),
            num("sampled_max"),
            num("max"),
            if guarded { clipped } else { String::new() }
        );
    }
    for r in runs {
        if let Some(why) = r.stop_reason().filter(|_| r.status.as_str() == "diverging") {
            let _ = writeln!(s, "\n- `{}` stopped for the machine's sake: {why}.", r.name);
        }
        if let Some(d) = r.extras.get("diagnosis") {
            let _ = writeln!(s, "\n- `{}`: {}.", r.name, crate::diagnosis::sentence(d));
        }
    }
}

/// Whether per-channel input sizes `max` respect the per-channel `limit` (to 1e-6 relative).
pub fn respects(max: &[f64], limit: &[f64]) -> bool {
    max.iter()
        .enumerate()
        .all(|(c, m)| *m <= limit[c % limit.len().max(1)] * (1.0 + 1e-6))
}

/// The table printed on stdout.
pub fn table(specs: &[RunSpec], runs: &[RunResult]) -> String {
    let mut rows = vec![[
        "method".to_string(),
        "model required".into(),
        "status".into(),
        "iterations".into(),
        "trials".into(),
        "final ‖e‖₂".into(),
        "time [s]".into(),
    ]];
    for (spec, r) in specs.iter().zip(runs) {
        rows.push([
            format!("{} ({})", r.name, r.kind),
            model_used(spec, r),
            r.status.as_str().into(),
            r.iterations().to_string(),
            r.trials().to_string(),
            format!("{:.4e}", r.final_error()),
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

/// The noise section: what the machine does, the stop rule, and each run's true-error floor
/// over the Monte Carlo seeds.
fn noise_section(s: &mut String, noise: &crate::noise::NoiseSpec, runs: &[RunResult]) {
    let _ = writeln!(
        s,
        "\n## Noise and disturbance\n\nThe actual plant is a noisy machine: σ_y = {} on every measured output sample, σ_u = {} on every applied input sample, σ_x0 = {} on the initial state{}. Every run repeats on {} independent noise streams (seed {}). The laws see the measured error; the true error is r − y_true, the noise-free output (the disturbance included).{}\n",
        noise.measurement,
        noise.input,
        noise.initial_state,
        noise
            .disturbance
            .as_ref()
            .map(|d| format!(", and a repeating output disturbance from `{}`", d.path.display()))
            .unwrap_or_default(),
        noise.seeds,
        noise.seed,
        if noise.is_random() {
            " A tolerance on a noisy measurement is a coin flip, so runs without a tolerance set stop on max_iterations."
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "| run | iterations | true ‖e‖₂ at the last iteration, mean ± std over seeds | true mean square | measured ‖e‖₂, median |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    for r in runs {
        let Some(mc) = r.extra::<crate::noise::MonteCarlo>("monte_carlo") else {
            continue;
        };
        let _ = writeln!(
            s,
            "| {} | {} | {:.4e} ± {:.2e} | {:.4e} | {:.4e} |",
            r.name,
            mc.true_error_ms.len().saturating_sub(1),
            mc.final_true_error_mean,
            mc.final_true_error_std,
            mc.true_error_ms.last().copied().unwrap_or(f64::NAN),
            mc.measured_error_p50.last().copied().unwrap_or(f64::NAN),
        );
    }
}
