//! `ilc check`: validates a config, builds its scenario and prints the convergence
//! certificates of every run (each method says what it can certify), without running.
use crate::batch::build_scenario;
use crate::schema::load_with_overrides;
use anyhow::Result;
use std::path::Path;

/// `ilc check CONFIG`; returns the exit code.
///
/// # Errors
/// [`crate::schema::InputError`] for an invalid config or scenario.
pub fn cmd_check(path: &Path, exact_certificates: bool) -> Result<i32> {
    let loaded = load_with_overrides(path, &[])?;
    let mut scenario = build_scenario(&loaded)?;
    scenario.exact_certificates = exact_certificates;
    let c = &loaded.config;
    println!(
        "{}: valid ({} runs, N = {}, dt = {})",
        path.display(),
        c.runs.len(),
        c.scenario.steps,
        c.scenario.dt
    );
    println!(
        "initial input: {} — ‖e‖₂ {:.4} on the nominal model, {:.4} on the actual plant",
        scenario.initial.kind, scenario.initial.error_nominal, scenario.initial.error_actual
    );
    for w in &c.warnings {
        println!("warning: {w}");
    }
    if let Some(n) = &c.scenario.noise {
        println!(
            "noise: σ_y = {}, σ_u = {}, σ_x0 = {}{}; {} seed(s) per run from seed {}{}",
            n.measurement,
            n.input,
            n.initial_state,
            n.disturbance
                .as_ref()
                .map(|d| format!(", disturbance from {}", d.path.display()))
                .unwrap_or_default(),
            n.seeds,
            n.seed,
            if n.is_random() {
                "; runs without a tolerance stop on max_iterations"
            } else {
                ""
            }
        );
    }
    let certificate = scenario.certificate();
    match &certificate {
        Ok((k, a)) => println!(
            "‖I − G_actual G_nominal⁻¹‖₂ = {:.6}, spectral radius {:.6} ({}); σ(G_nominal) ∈ [{:.3e}, {:.3e}] — {}",
            k.norm,
            k.spectral_radius,
            if k.norm < 1.0 { "monotone convergence certified for qp" } else { "no certificate" },
            k.sigma_min,
            k.sigma_max,
            match a.method {
                "lanczos" => format!(
                    "by Lanczos to a relative {:.0e} ({} steps{}; the spectral radius exact from the first Markov parameters; --exact-certificates for dense SVDs)",
                    a.relative_tolerance,
                    a.iterations,
                    if a.converged { "" } else { ", NOT converged: the values are lower bounds" }
                ),
                "proportional" => "exact: G_actual = g·G_nominal, σ by a dense SVD".to_string(),
                _ => "by dense SVDs (exact to round-off)".to_string(),
            }
        ),
        Err(e) => println!("contraction: cannot be computed: {e:#}"),
    }
    let contraction = certificate.map(|(c, _)| c);
    if let Some(limit) = scenario.input_limit() {
        println!(
            "actual plant: input_limit = {limit:?} (inputs clamped before the dynamics); u_0: max |u| = {:.4}{}",
            scenario.initial.max_abs_input,
            if scenario.initial.max_abs_input <= limit.iter().copied().fold(f64::INFINITY, f64::min) {
                " (within)"
            } else {
                " (beyond the limit)"
            }
        );
        for r in &c.runs {
            let how = match r.method.input_bound() {
                Some(b) if crate::results::report::respects(&b, &limit) => {
                    "respects it: its inputs are bounded by u_max ≤ input_limit".to_string()
                }
                Some(b) => format!("bounds its inputs by {b:?}, beyond input_limit: the machine clamps them"),
                None => "does not enforce it: its converged input may exceed the limit (the machine clamps it); see max_abs_input in summary.json".into(),
            };
            println!("  {} ({}): input_limit — {how}", r.name, r.method.kind());
        }
    }
    for r in &c.runs {
        // A run whose signal enters at a loop's reference is certified on that channel.
        let own = scenario.for_signal(r.signal)?;
        let own_contraction = own.as_ref().map(|s| s.contraction());
        let k = match &own_contraction {
            Some(c) => c.as_ref().ok(),
            None => contraction.as_ref().ok(),
        };
        for line in r
            .method
            .certificate(&r.name, own.as_ref().unwrap_or(&scenario), k)
        {
            println!("{line}");
        }
    }
    Ok(0)
}
