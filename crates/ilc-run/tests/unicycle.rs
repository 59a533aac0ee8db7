//! configs/unicycle.toml through the CLI against ../shared/spec/beyond-the-seed.md §3: the
//! seed's circle on a unicycle whose actual wheels drive 0.8× and turn 0.9× the nominal.
mod common;
use common::in_workspace;
use std::path::PathBuf;

fn run(config: &str, plots: bool) -> (tempfile::TempDir, PathBuf, serde_json::Value) {
    run_exit(config, plots, 0)
}

/// As [`run`], expecting exit code `code` (1: a run failed, the others' results written).
fn run_exit(
    config: &str,
    plots: bool,
    code: i32,
) -> (tempfile::TempDir, PathBuf, serde_json::Value) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let out_s = out.to_string_lossy().into_owned();
    let mut args = vec!["run", config, "--out", &out_s, "--quiet"];
    if !plots {
        args.push("--no-plots");
    }
    let o = in_workspace(&args);
    assert_eq!(o.status.code(), Some(code), "{o:?}");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    (tmp, out, serde_json::from_str(&text).expect("json"))
}

fn errors(v: &serde_json::Value, name: &str) -> Vec<f64> {
    let r = v["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("run {name}"));
    r["error_norms"]
        .as_array()
        .expect("error_norms")
        .iter()
        .map(|x| x.as_f64().expect("a finite error"))
        .collect()
}

fn run_field<'a>(v: &'a serde_json::Value, name: &str, key: &str) -> &'a serde_json::Value {
    &v["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("run {name}"))[key]
}

#[test]
fn newton_and_norm_optimal_reproduce_the_spec_from_the_config() {
    let (_tmp, out, v) = run("configs/unicycle.toml", true);
    let spec_newton = [
        6.63535, 1.44830, 0.71192, 0.34127, 0.16408, 0.09548, 0.05754, 0.03064, 0.01645, 0.01018,
        0.00606,
    ];
    let e = errors(&v, "newton");
    assert_eq!(e.len(), spec_newton.len(), "{e:?}");
    for (k, (a, b)) in e.iter().zip(spec_newton).enumerate() {
        // The spec prints 5 decimals: 1e-4 relative, or half its last digit.
        assert!(
            (a - b).abs() <= (1e-4 * b).max(5e-6),
            "newton iteration {k}: {a} vs {b}"
        );
    }
    assert_eq!(run_field(&v, "newton", "status"), "converged");
    assert_eq!(run_field(&v, "newton", "iterations"), 10);
    let e = errors(&v, "norm-optimal");
    for (k, (a, b)) in e
        .iter()
        .zip([6.63535, 1.44861, 0.71195, 0.34148, 0.16437])
        .enumerate()
    {
        assert!(
            (a - b).abs() <= 1e-4 * b,
            "norm-optimal iteration {k}: {a} vs {b}"
        );
    }
    assert_eq!(run_field(&v, "norm-optimal", "iterations"), 10);
    let last = *e.last().expect("a trial");
    assert!((last - 0.00612).abs() < 1e-3 * 0.00612 * 10.0, "{last}");
    // Both decrease strictly; no global certificate is claimed for a nonlinear plant.
    for name in ["newton", "norm-optimal"] {
        let e = errors(&v, name);
        assert!(e.windows(2).all(|w| w[1] < w[0]), "{name}: {e:?}");
    }
    // The constrained law keeps every input within u_max = 0.75 although the unconstrained
    // solution needs v = 0.79: it settles at the best it can do with that, near 0.68.
    let e = errors(&v, "constrained");
    let max_u: Vec<f64> = run_field(&v, "constrained", "max_abs_input")
        .as_array()
        .expect("max_abs_input")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    assert!(max_u.iter().all(|&x| x <= 0.75), "{max_u:?}");
    let last = *e.last().expect("a trial");
    assert!(last < 0.70 && last > 0.5, "constrained ends at {last}");
    assert!(e[..5].windows(2).all(|w| w[1] < w[0]), "{e:?}");
    assert!(v["contraction"].is_null(), "{}", v["contraction"]);
    let why = v["contraction_error"].as_str().expect("contraction_error");
    assert!(why.contains("nonlinear"), "{why}");
    // The x-y figure shows every iteration of the Newton run.
    assert!(out.join("xy_newton.png").exists());
    let svg = std::fs::read_to_string(out.join("xy_newton.svg")).expect("svg");
    for k in 0..=10 {
        // "iteration 0 (first)", "iteration 10 (best, last)" name their roles.
        let label = format!("iteration {k}");
        let named = |l: &str| l == label || l.starts_with(&format!("{label} ("));
        assert!(svg.lines().any(|l| named(l.trim())), "{label} not drawn");
    }
    assert!(svg.contains("iteration 0 (first)") && svg.contains("iteration 10 (best, last)"));
}

/// v = 0 makes ω invisible in the position: Newton's C·B is singular at step 0, which must be
/// a failed status with the reason (not a NaN); the regularized norm-optimal law still learns.
#[test]
fn a_zero_initial_input_is_a_reported_failure_not_a_nan() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(common::workspace().join("configs/unicycle.toml"))
        .expect("config")
        .replace("value = [0.6, 0.6]", "value = [0.0, 0.0]");
    let config = tmp.path().join("zero.toml");
    std::fs::write(&config, text).expect("write");
    let (_t, _, v) = run_exit(&config.to_string_lossy(), false, 1);
    assert_eq!(run_field(&v, "newton", "status"), "failed");
    let why = run_field(&v, "newton", "message")
        .as_str()
        .expect("message");
    assert!(why.contains("singular") && why.contains("step 0"), "{why}");
    let e = errors(&v, "norm-optimal");
    assert!(e.iter().all(|x| x.is_finite()));
    assert!(*e.last().expect("trial") < 0.1 * e[0], "{e:?}");
}

/// configs/unicycle-noise.toml: σ_y = 0.001 on 40 streams. Newton's exact inverse amplifies
/// the noise and diverges on every stream; the damped step (Levenberg–Marquardt, μ = 1e-4)
/// survives on all 40 with a median true ‖e₃₀‖₂ within 2× of the norm-optimal law's, and
/// backtracking to the best input brings it closer.
#[test]
fn damped_newton_survives_measurement_noise() {
    let (_tmp, _, v) = run("configs/unicycle-noise.toml", false);
    let mc = |name: &str, key: &str| -> Vec<f64> {
        run_field(&v, name, "monte_carlo")[key]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: monte_carlo.{key}"))
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::NAN))
            .collect()
    };
    let counts = |name: &str, key: &str| -> Vec<u64> {
        run_field(&v, name, "monte_carlo")[key]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: monte_carlo.{key}"))
            .iter()
            .map(|x| x.as_u64().unwrap_or(u64::MAX))
            .collect()
    };
    // Exact Newton: no stream reaches iteration 30.
    let reached = counts("newton", "seeds_reached");
    assert_eq!(reached[0], 40);
    assert!(reached.len() < 31, "exact Newton reached {:?}", reached);
    assert_eq!(run_field(&v, "newton", "status"), "diverged");
    let norm_optimal = mc("norm-optimal", "true_error_p50")[30];
    for name in ["newton-lm", "newton-damped"] {
        let reached = counts(name, "seeds_reached");
        assert_eq!(reached.len(), 31, "{name}");
        assert!(reached.iter().all(|&r| r == 40), "{name}: {reached:?}");
        assert!(counts(name, "non_finite").iter().all(|&n| n == 0), "{name}");
        let median = mc(name, "true_error_p50")[30];
        eprintln!(
            "{name}: median true ‖e₃₀‖₂ = {median:.5}, norm-optimal {norm_optimal:.5} ({:.2}×), p95 {:.5}",
            median / norm_optimal,
            mc(name, "true_error_p95")[30]
        );
        assert!(
            median <= 2.0 * norm_optimal,
            "{name}: {median} vs {norm_optimal}"
        );
        // The input stays in the robot's range (u₀ = 0.6; the diverging Newton's is 1e14).
        let peak = run_field(&v, name, "max_abs_input")
            .as_array()
            .expect("max_abs_input")
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::INFINITY))
            .fold(0.0, f64::max);
        assert!(peak < 1.5, "{name}: max|u| {peak}");
    }
    assert!(
        mc("newton-damped", "true_error_p50")[30] < mc("newton-lm", "true_error_p50")[30],
        "backtracking"
    );
    assert!(run_field(&v, "newton-damped", "rejected_trials").as_u64() > Some(0));
}
