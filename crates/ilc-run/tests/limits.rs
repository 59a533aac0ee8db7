//! `configs/seed-limits.toml`: the seed on a machine saturating at |u| ≤ 2
//! (`beyond-the-seed.md` §1), end to end through the `ilc` binary.
mod common;

use common::{arg, assert_exit, in_workspace, read_json, run_named};
use serde_json::Value;

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn rel(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol * want.abs(),
        "{what}: got {got}, want {want} (rel. {tol})"
    );
}

#[test]
fn seed_limits_constrained_reaches_the_feasible_optimum_and_ilc_qp_does_not() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    assert_exit(
        &in_workspace(&[
            "run",
            "configs/seed-limits.toml",
            "--no-plots",
            "--out",
            arg(&out),
        ]),
        0,
    );
    let s = read_json(&out.join("summary.json"));

    let con = run_named(&s, "constrained");
    let h = nums(&con["error_norms"]);
    for (got, want) in h.iter().zip([4.6250, 0.9774, 0.3907, 0.3473, 0.3455]) {
        rel(*got, want, 1e-3, "constrained history");
    }
    rel(
        *h.last().unwrap_or(&f64::NAN),
        0.34537,
        1e-3,
        "constrained final ‖e‖",
    );
    assert_ne!(con["status"], "converged", "{con}");
    let max_u = nums(&con["max_abs_input"]);
    assert_eq!(max_u.len(), 2, "per channel");
    assert!(max_u.iter().all(|m| *m <= 2.0 + 1e-6), "{max_u:?}");
    assert!(
        max_u.iter().any(|m| *m > 1.99),
        "the limit is active: {max_u:?}"
    );
    let solves = con["qp_solves"].as_array().cloned().unwrap_or_default();
    assert_eq!(solves.len() + 1, h.len(), "one QP per update");
    assert!(solves
        .iter()
        .all(|q| q["status"] == "solved" && q["iterations"].as_u64() > Some(0)));

    let qp = run_named(&s, "ilc-qp");
    let h = nums(&qp["error_norms"]);
    rel(h[0], 4.6250, 1e-4, "ILC-QP ‖e₀‖");
    rel(h[1], 11.692, 1e-3, "ILC-QP ‖e₁‖");
    rel(
        *h.last().unwrap_or(&f64::NAN),
        11.671,
        1e-3,
        "ILC-QP stalls at",
    );
    // 2.5× above its best and no progress: growth, reported as diverging (issue 32), the
    // best input (u₀) handed back.
    assert!(
        ["diverging", "max_iterations"].contains(&qp["status"].as_str().unwrap_or("")),
        "{qp}"
    );
    if qp["status"] == "diverging" {
        assert_eq!(qp["best_iteration"], 0, "{qp}");
        assert!(qp["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("the error grew")));
    }
    let max_u = nums(&qp["max_abs_input"]);
    assert!(
        max_u.iter().any(|m| *m > 100.0),
        "ILC-QP's input grows: {max_u:?}"
    );

    for name in ["ilc-qp-gain", "ilc-pd"] {
        let r = run_named(&s, name);
        assert_ne!(r["status"], "converged", "{r}");
        assert!(!nums(&r["max_abs_input"]).is_empty(), "{r}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap_or_default();
    assert!(report.contains("## Input limits"), "{report}");
    assert!(
        report.contains("| constrained | max_iterations |")
            || report.contains("| constrained | stalled |"),
        "{report}"
    );
}

#[test]
fn check_says_which_runs_respect_the_input_limit() {
    let o = in_workspace(&["check", "configs/seed-limits.toml"]);
    assert_exit(&o, 0);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(text.contains("input_limit = [2.0, 2.0]"), "{text}");
    assert!(
        text.contains("constrained (constrained): input_limit — respects it"),
        "{text}"
    );
    assert!(
        text.contains("ilc-qp (qp): input_limit — does not enforce it"),
        "{text}"
    );
}

/// A u_0 outside the constrained law's `u_max` is refused at design, naming the samples; the
/// other runs complete.
#[test]
fn a_start_outside_u_max_fails_the_run_naming_the_samples() {
    let text = std::fs::read_to_string(common::workspace().join("configs/seed-limits.toml"))
        .unwrap_or_default()
        .replace("u_max = 2.0\n", "u_max = 0.5\n")
        .replace("max_iterations = 30", "max_iterations = 2");
    // The collocation u_0 keeps its own `u_max = 2.0` (the first occurrence).
    let text = text.replacen("u_max = 0.5\n", "u_max = 2.0\n", 1);
    let dir = common::folder_with(&[("limits.toml", &text)]);
    let out = dir.path().join("out");
    let o = common::ilc(
        dir.path(),
        &["run", "limits.toml", "--no-plots", "--out", arg(&out)],
    );
    assert_exit(&o, 1);
    let s = read_json(&out.join("summary.json"));
    let con = run_named(&s, "constrained");
    assert_eq!(con["status"], "failed");
    assert_eq!(con["failed_stage"], "design");
    let msg = con["message"].as_str().unwrap_or("");
    assert!(msg.contains("violates u_max at t = "), "{msg}");
    assert_eq!(run_named(&s, "ilc-qp")["status"], "max_iterations");
}
