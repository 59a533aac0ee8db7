//! `ilc check`: validates a config, builds its scenario and prints, per run, the interval
//! for the 2-norm of the run's own iteration operator (its upper end proved, with the method),
//! the robust verdict over `[uncertainty]`'s set, and with `--suggest` the fastest robust
//! parameter ([`crate::robust`]), without running. `--json` prints the same as one document.
use crate::batch::build_scenario;
use crate::robust::{Checker, Retune, RunCheck};
use crate::schema::load_with_overrides;
use anyhow::Result;
use ilc_model::BoundKind;
use std::path::Path;

/// The flags of `ilc check`.
#[derive(Debug, Clone, Default)]
pub struct CheckOptions {
    /// `--set KEY=VALUE` overrides.
    pub set: Vec<String>,
    /// `--exact-certificates`.
    pub exact_certificates: bool,
    /// `--json`.
    pub json: bool,
    /// `--suggest`.
    pub suggest: bool,
}

/// The per-run checks of a config (what `--json` prints under `runs`).
///
/// # Errors
/// As [`cmd_check`].
pub fn check_runs(
    path: &Path,
    options: &CheckOptions,
) -> Result<(crate::scenario::Scenario, Vec<RunCheck>)> {
    let loaded = load_with_overrides(path, &options.set)?;
    let mut scenario = build_scenario(&loaded)?;
    scenario.exact_certificates = options.exact_certificates;
    let checks = run_checks(&loaded, &scenario, options)?;
    Ok((scenario, checks))
}

fn run_checks(
    loaded: &crate::schema::Loaded,
    scenario: &crate::scenario::Scenario,
    options: &CheckOptions,
) -> Result<Vec<RunCheck>> {
    let c = &loaded.config;
    let raw_runs = loaded.tree.get("run").and_then(|v| v.as_array());
    let sys = &scenario.nominal_model;
    let dims = crate::methods::Dims {
        states: sys.n_states(),
        inputs: sys.n_inputs(),
        outputs: sys.n_outputs(),
        steps: scenario.spec.steps,
        dt: scenario.spec.dt,
    };
    let mut out = Vec::new();
    for (i, r) in c.runs.iter().enumerate() {
        // A run whose signal enters at a loop's reference is checked on that channel.
        let own = scenario.for_signal(r.signal)?;
        let s = own.as_ref().unwrap_or(scenario);
        let checker = Checker::new(s)?;
        let table = raw_runs.and_then(|a| a.get(i)).and_then(|v| v.as_table());
        let retune = table.map(|table| Retune {
            table,
            source: &loaded.source,
            dims,
        });
        out.push(checker.check(r, options.suggest, retune.as_ref()));
    }
    Ok(out)
}

/// What `ilc check CONFIG --json` prints, as a value (for the Python package's `ilc.check`).
///
/// # Errors
/// As [`cmd_check`].
pub fn check_value(path: &Path, options: &CheckOptions) -> Result<serde_json::Value> {
    let loaded = load_with_overrides(path, &options.set)?;
    let mut scenario = build_scenario(&loaded)?;
    scenario.exact_certificates = options.exact_certificates;
    check_document(path, &loaded, &scenario, options)
}

fn check_document(
    path: &Path,
    loaded: &crate::schema::Loaded,
    scenario: &crate::scenario::Scenario,
    options: &CheckOptions,
) -> Result<serde_json::Value> {
    let c = &loaded.config;
    let checks = run_checks(loaded, scenario, options)?;
    Ok(serde_json::json!({
        "config": path.display().to_string(),
        "valid": true,
        "steps": c.scenario.steps,
        "dt": c.scenario.dt,
        "uncertainty": c.scenario.uncertainty.as_ref().map(|u| serde_json::json!({
            "set": u.describe(),
            "plants": u.plants.len().max(1),
        })),
        "runs": checks,
    }))
}

/// `ilc check CONFIG`; returns the exit code.
///
/// # Errors
/// [`crate::schema::InputError`] for an invalid config or scenario.
pub fn cmd_check(path: &Path, options: &CheckOptions) -> Result<i32> {
    let loaded = load_with_overrides(path, &options.set)?;
    let mut scenario = build_scenario(&loaded)?;
    scenario.exact_certificates = options.exact_certificates;
    let c = &loaded.config;
    if options.json {
        let doc = check_document(path, &loaded, &scenario, options)?;
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(0);
    }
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
    let points = scenario.reference.selection().is_some();
    let certificate = scenario.certificate();
    match &certificate {
        _ if points => println!(
            "a point-to-point task: the laws iterate the point errors only; each run's line below certifies e_P ← (I − S_a K) e_P (S_a: the actual plant's prescribed rows of G, K: the law's gain)"
        ),
        Ok((k, a)) => println!(
            "ILC-QP's operator I − G_actual G_nominal⁻¹: ‖·‖₂ {} {:.6}, spectral radius {:.6} (asymptotic only: e_k → 0 eventually, not a bound on any trial); σ(G_nominal) ∈ [{:.3e}, {:.3e}] — {}",
            if a.method == "lanczos" { "≥" } else { "=" },
            k.norm,
            k.spectral_radius,
            k.sigma_min,
            k.sigma_max,
            match a.method {
                "lanczos" => format!(
                    "by Lanczos to a relative {:.0e} ({} steps{}: a lower end, not a certificate; the qp run's line has the proved upper bound; --exact-certificates for dense SVDs)",
                    a.relative_tolerance,
                    a.iterations,
                    if a.converged { "" } else { ", NOT converged" }
                ),
                "proportional" => "exact: G_actual = g·G_nominal, σ by a dense SVD".to_string(),
                _ => "by dense SVDs (exact to round-off)".to_string(),
            }
        ),
        Err(e) => println!("contraction: cannot be computed: {e:#}"),
    }
    if let Some(u) = &c.scenario.uncertainty {
        println!(
            "uncertainty: {} — {} plant(s)",
            u.describe(),
            u.plants.len().max(1)
        );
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
    let checks = run_checks(&loaded, &scenario, options)?;
    for (r, check) in c.runs.iter().zip(&checks) {
        for line in describe(check, r.stop.tolerance) {
            println!("{line}");
        }
        let own = scenario.for_signal(r.signal)?;
        let own_contraction = own.as_ref().map(|s| s.contraction());
        let k = match &own_contraction {
            Some(c) => c.as_ref().ok(),
            None => contraction.as_ref().ok(),
        };
        // The methods' own lines are of their whole-trajectory laws.
        if points {
            continue;
        }
        for line in r
            .method
            .certificate(&r.name, own.as_ref().unwrap_or(&scenario), k)
        {
            println!("{line}");
        }
    }
    Ok(0)
}

/// The text lines of one run's check.
pub fn describe(c: &RunCheck, tolerance: f64) -> Vec<String> {
    let mut lines = Vec::new();
    let name = format!("  {} ({})", c.name, c.kind);
    let cert = &c.certificate;
    let domain = match c.domain {
        Some(ilc_laws::operator::Domain::Error) => "error domain, e_{k+1} = M e_k",
        Some(ilc_laws::operator::Domain::Input) => "input domain, u_{k+1} − u_∞ = M (u_k − u_∞)",
        None => "",
    };
    match cert.kind {
        BoundKind::None => lines.push(format!("{name}: no certificate — {}", cert.method)),
        kind => {
            let what = if cert.kind == BoundKind::UpperBound && cert.upper < 1.0 {
                match c.domain {
                    Some(ilc_laws::operator::Domain::Input) => format!(
                        "certified: the input converges monotonically (by ≤ {:.6} per {}) to a fixed point whose error this does not bound",
                        cert.upper,
                        // A law over a task list maps θ over one cycle of its references.
                        if c.kind == "basis" { "cycle of its references" } else { "trial" }
                    ),
                    _ if cert.upper > 1.0 - 1e-6 => format!(
                        "certified: the error never grows (‖M‖₂ < 1 by only {:.1e}: the directions it barely updates barely decay)",
                        1.0 - cert.upper
                    ),
                    _ => format!(
                        "certified: the error contracts monotonically, by ≤ {:.6} per trial",
                        cert.upper
                    ),
                }
            } else if cert.lower > 1.0 {
                "not < 1: no certificate; the error grows by up to this factor in one trial"
                    .to_string()
            } else if kind == BoundKind::UpperBound {
                "not < 1: no certificate".to_string()
            } else {
                "an estimate: no certificate".to_string()
            };
            lines.push(format!(
                "{name}: ‖M‖₂ ∈ [{:.6}, {}] ({domain}; {}) — {what}",
                cert.lower,
                if cert.upper.is_finite() {
                    format!("{:.6}", cert.upper)
                } else {
                    "?".into()
                },
                cert.method
            ));
        }
    }
    if let Some(rho) = c.spectral_radius {
        lines.push(format!(
            "    spectral radius ρ(M) = {rho:.6}: asymptotic only (e_k → 0 as k → ∞ when < 1); with ‖M‖₂ > 1 the error can grow before it decays"
        ));
    }
    if let Some(r) = &c.robust {
        lines.push(format!(
            "    robust: {} — {} [{}]",
            match r.robust {
                Some(true) => "yes",
                Some(false) => "no",
                None => "unknown",
            },
            r.reason,
            r.basis
        ));
    }
    if let Some(s) = &c.suggestion {
        let reached = s.errors.iter().position(|e| *e <= tolerance);
        match (s.value, &s.robust) {
            (Some(value), Some(robust)) => lines.push(format!(
                "    suggested: {} = {} — robust: {} ({}){}; {}",
                s.key,
                if value != 0.0 && !(1e-3..1e5).contains(&value.abs()) {
                    format!("{value:e}")
                } else {
                    value.to_string()
                },
                match robust.robust {
                    Some(true) => "yes",
                    Some(false) => "no",
                    None => "unknown",
                },
                robust.reason,
                if s.errors.is_empty() {
                    String::new()
                } else {
                    format!(
                        "; on the actual plant from u_0 (simulated): ‖e₁₀‖₂ = {:.4}, ‖e_{}‖₂ = {:.4}{}",
                        s.errors.get(10).copied().unwrap_or(f64::NAN),
                        s.errors.len() - 1,
                        s.errors.last().copied().unwrap_or(f64::NAN),
                        reached
                            .map(|k| format!(", ≤ {tolerance} from k = {k}"))
                            .unwrap_or_default()
                    )
                },
                s.search
            )),
            _ => lines.push(format!("    suggested: none — {}", s.search)),
        }
    }
    lines
}
