//! Tasks instead of trajectories (issue 29): point-to-point ILC on the seed and on robot-lag
//! against `../shared/spec/real-machines.md` §3, and basis-function feedforward that carries
//! over to references it was never trained on.
mod common;

use common::{
    arg, assert_contains, assert_exit, ilc, in_workspace, read_json, run_named, show, workspace,
};
use serde_json::Value;
use std::path::Path;

/// The f64 payload of a little-endian `.npy` file.
fn npy(path: &Path) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.starts_with(b"\x93NUMPY"), "{}", path.display());
    let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[10 + header..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect()
}

fn errors(run: &Value) -> Vec<f64> {
    run["error_norms"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

fn run_config(config: &str, out: &Path) -> Value {
    let o = in_workspace(&["run", config, "--out", arg(out)]);
    assert_exit(&o, 0);
    read_json(&out.join("summary.json"))
}

/// Spec §3, first table: from u = 0 the minimum-norm update meets the four points with the
/// actual plant's minimum-norm input (Σuᵀu = 58.402789, max|u| = 1.0203), the point errors
/// shrinking by ρ = 0.2 per trial; the bounded law keeps |u| ≤ 0.9 and still meets them;
/// |u| ≤ 0.05 is reported infeasible.
#[test]
fn seed_points_meet_the_spec() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("seed-points");
    let summary = run_config("configs/seed-points.toml", &out);
    let min_norm = run_named(&summary, "p2p-min-norm");
    assert_eq!(min_norm["status"], "converged");
    assert_eq!(min_norm["point_update"], "minimum_norm");
    let e = errors(min_norm);
    for (k, want) in [(0, 2.828427), (1, 0.565685), (2, 0.113137)] {
        assert!((e[k] - want).abs() < 1e-6, "‖e_P‖ at {k}: {}", e[k]);
    }
    assert!(e.last().is_some_and(|e| *e < 1e-6), "{e:?}");
    let u = npy(&out.join("p2p-min-norm/u_last.npy"));
    let energy: f64 = u.iter().map(|u| u * u).sum();
    assert!((energy / 58.402789 - 1.0).abs() < 1e-6, "Σuᵀu = {energy}");
    let peak = u.iter().fold(0.0f64, |a, u| a.max(u.abs()));
    assert!((peak - 1.0203).abs() < 5e-5, "max|u| = {peak}");

    let bounded = run_named(&summary, "p2p-bounded");
    assert_eq!(bounded["status"], "converged");
    let u = npy(&out.join("p2p-bounded/u_last.npy"));
    assert!(u.iter().all(|u| u.abs() <= 0.9), "a sample beyond u_max");
    assert!(errors(bounded).last().is_some_and(|e| *e < 1e-6));
    let report = std::fs::read_to_string(out.join("report.md")).unwrap_or_default();
    assert_contains(&report, "A point-to-point task");
    // |u| ≤ 0.05: no input this small reaches (−2, 0) by step 100.
    let o = in_workspace(&[
        "run",
        "configs/seed-points.toml",
        "--out",
        arg(&tmp.path().join("tight")),
        "--set",
        "run[p2p-bounded].u_max=0.05",
    ]);
    assert_exit(&o, 1);
    assert_contains(
        &String::from_utf8_lossy(&o.stdout),
        "PrimalInfeasible after 5 iterations; culprit: no input within u_max meets the points on the nominal model",
    );
}

/// Spec §3, second table: on robot-lag (where ILC-QP on the whole circle diverges) the point
/// errors go 2.828427, 1.561485, 0.930476 to the input of S_n's row space that meets the
/// points on the actual plant, Σuᵀu = 64.297309, max|u| = 1.1203; `ilc check` proves
/// ‖I − S_a S_n⁺‖₂ < 1 and gives ρ = 0.3586.
#[test]
fn robot_lag_points_meet_the_spec() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("lag-points");
    let summary = run_config("configs/robot-lag-points.toml", &out);
    let run = run_named(&summary, "p2p-min-norm");
    assert_eq!(run["status"], "converged");
    let e = errors(run);
    for (k, want) in [(0, 2.828427), (1, 1.561485), (2, 0.930476)] {
        assert!((e[k] - want).abs() < 1e-6, "‖e_P‖ at {k}: {}", e[k]);
    }
    let u = npy(&out.join("p2p-min-norm/u_last.npy"));
    let energy: f64 = u.iter().map(|u| u * u).sum();
    assert!((energy / 64.297309 - 1.0).abs() < 1e-6, "Σuᵀu = {energy}");
    let peak = u.iter().fold(0.0f64, |a, u| a.max(u.abs()));
    assert!((peak - 1.1203).abs() < 5e-5, "max|u| = {peak}");
    let o = in_workspace(&["check", "configs/robot-lag-points.toml"]);
    assert_exit(&o, 0);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_contains(&text, "p2p-min-norm (qp): ‖M‖₂ ∈ [0.643417, 0.643417]");
    assert_contains(&text, "certified: the error contracts monotonically");
    assert_contains(&text, "spectral radius ρ(M) = 0.358612");
}

/// Points outside the trial, two points at one step, and a law that learns whole trajectories
/// on a points task: named, exit 2.
#[test]
fn bad_points_are_refused() {
    let base =
        std::fs::read_to_string(workspace().join("configs/seed-points.toml")).unwrap_or_default();
    let cases = [
        (
            "{ step = 200, position = [0.0, 0.0] }",
            "{ step = 201, position = [0.0, 0.0] }",
            "reference.points[3].step",
            "must be an output step of the trial, 1..=200",
        ),
        (
            "{ step = 150, position = [-1.0, -1.0] }",
            "{ step = 100, position = [-1.0, -1.0] }",
            "reference.points[2].step",
            "step 100 has two points (points[1] and points[2])",
        ),
        (
            "name = \"p2p-min-norm\"\nkind = \"qp\"",
            "name = \"p2p-min-norm\"\nkind = \"lqr\"",
            "run[0].kind",
            "`lqr` learns a whole trajectory",
        ),
    ];
    for (from, to, key, message) in cases {
        assert!(base.contains(from), "{from}");
        let dir = common::folder_with(&[("bad.toml", &base.replacen(from, to, 1))]);
        let o = ilc(dir.path(), &["check", "bad.toml"]);
        assert_exit(&o, 2);
        let err = common::stderr(&o);
        assert_contains(&err, "bad.toml");
        assert_contains(&err, key);
        assert_contains(&err, message);
        let _ = show(&o);
    }
}
