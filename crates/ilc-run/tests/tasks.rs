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

fn theta(path: &Path) -> Vec<f64> {
    read_json(path)["theta"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// Basis feedforward on robot-lag, trained on the three training paths: θ beside the
/// continuous-time inverse u = c v + (M + τc) a + τM j (0.2, 1.254, 0.025), the jerk term
/// shifted by the ZOH's half-sample delay M·dt/2 = 0.03125; the committed
/// `configs/data/robot-lag-feedforward.json` is what training gives.
#[test]
fn basis_feedforward_learns_the_physical_inverse() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("basis");
    let summary = run_config("configs/robot-lag-basis.toml", &out);
    let run = run_named(&summary, "basis");
    assert_eq!(run["references"][2], "train-line");
    let learned = theta(&out.join("basis/feedforward.json"));
    assert_eq!(learned.len(), 6, "velocity, acceleration, jerk per axis");
    let (m, c, tau, dt) = (1.25, 0.2, 0.02, 0.05);
    for axis in 0..2 {
        let (v, a, j) = (learned[axis], learned[2 + axis], learned[4 + axis]);
        assert!((v - c).abs() < 1e-3, "velocity[{axis}] = {v}");
        assert!(
            (a - (m + tau * c)).abs() < 0.01,
            "acceleration[{axis}] = {a}"
        );
        assert!(
            (j - (tau * m + m * dt / 2.0)).abs() < 2e-3,
            "jerk[{axis}] = {j}"
        );
    }
    let committed = theta(&workspace().join("configs/data/robot-lag-feedforward.json"));
    for (a, b) in learned.iter().zip(&committed) {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "{learned:?} vs {committed:?}"
        );
    }
}

/// On each test path (never trained on), the learned feedforward's ‖e‖₂ with zero learning
/// iterations is ≥ 100× below the nominal model's feedforward u = a, and per-task ILC on the
/// path starts from there.
#[test]
fn feedforward_carries_over_to_unseen_paths() {
    let tmp = tempfile::tempdir().expect("tempdir");
    for path in ["test-ellipse", "test-sbend", "test-rose"] {
        let error = |feedforward: &str| -> f64 {
            let out = tmp.path().join(format!("{path}-{feedforward}"));
            let o = in_workspace(&[
                "run",
                "configs/robot-lag-feedforward.toml",
                "--out",
                arg(&out),
                "--set",
                &format!("reference.path=data/{path}.csv"),
                "--set",
                &format!("initial_input.path=data/{feedforward}.json"),
            ]);
            assert_exit(&o, 0);
            let summary = read_json(&out.join("summary.json"));
            assert_eq!(summary["initial_input"]["kind"], "feedforward");
            let run = run_named(&summary, "feedforward");
            assert_eq!(run["iterations"], 0);
            errors(run)[0]
        };
        let (learned, nominal) = (error("robot-lag-feedforward"), error("nominal-feedforward"));
        assert!(
            learned * 100.0 <= nominal,
            "{path}: ‖e‖ {learned} vs u = a {nominal}"
        );
    }
}

/// A basis that is zero on every training path (an axis that never moves), a feedforward of
/// another plant's channels or sample time: named, exit 2.
#[test]
fn bad_bases_and_feedforward_files_are_refused() {
    let flat: String = std::iter::once("x,y\n".to_string())
        .chain((1..=200).map(|k| format!("{},0.0\n", (k as f64 / 200.0).powi(3))))
        .collect();
    let train = std::fs::read_to_string(workspace().join("configs/robot-lag-basis.toml"))
        .unwrap_or_default()
        .replace(
            "references = [\"data/train-circle.csv\", \"data/train-eight.csv\", \"data/train-line.csv\"]",
            "references = [\"flat.csv\"]",
        )
        .replace("data/train-circle.csv", "flat.csv");
    let dir = common::folder_with(&[("train.toml", &train), ("flat.csv", &flat)]);
    let o = ilc(dir.path(), &["check", "train.toml"]);
    assert_exit(&o, 2);
    let err = common::stderr(&o);
    assert_contains(&err, "train.toml");
    assert_contains(&err, "run[0].bases");
    assert_contains(
        &err,
        "the basis velocity[1] is zero on every training reference",
    );

    let ff = std::fs::read_to_string(workspace().join("configs/data/nominal-feedforward.json"))
        .unwrap_or_default();
    let test = std::fs::read_to_string(workspace().join("configs/robot-lag-feedforward.toml"))
        .unwrap_or_default()
        .replace("data/robot-lag-feedforward.json", "ff.json")
        .replace("data/test-ellipse.csv", "ellipse.csv");
    let ellipse = std::fs::read_to_string(workspace().join("configs/data/test-ellipse.csv"))
        .unwrap_or_default();
    for (edit, message) in [
        (
            ff.replace("\"inputs\": 2", "\"inputs\": 1")
                .replace("\"outputs\": 2", "\"outputs\": 1")
                .replace("[1.0, 1.0]", "[1.0]"),
            "learned for a plant with 1 inputs and 1 outputs; this plant has 2 and 2",
        ),
        (
            ff.replace("0.05", "0.01"),
            "learned with dt = 0.01, this config has dt = 0.05",
        ),
        (ff.replace("[1.0, 1.0]", "[1.0]"), "θ has 1 entries"),
    ] {
        let dir = common::folder_with(&[
            ("test.toml", &test),
            ("ff.json", &edit),
            ("ellipse.csv", &ellipse),
        ]);
        let o = ilc(dir.path(), &["check", "test.toml"]);
        assert_exit(&o, 2);
        let err = common::stderr(&o);
        assert_contains(&err, "test.toml");
        assert_contains(&err, "initial_input.path");
        assert_contains(&err, "ff.json");
        assert_contains(&err, message);
    }
}

/// `ilc learn` with the basis law: each trial names the path the robot must drive (the
/// training list in turn), and the folder learns the θ that `ilc run` learns.
#[test]
fn learn_folder_names_the_path_of_every_trial() {
    let config = workspace().join("configs/robot-lag-basis.toml");
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("bf");
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            arg(&config),
            "--run",
            "basis",
            "--out",
            arg(&dir),
        ],
    );
    assert_exit(&o, 0);
    assert_contains(&common::stdout(&o), "along the path train-circle");
    let mut machine = common::machine::Machine::new(&config);
    let names = ["train-circle", "train-eight", "train-line"];
    let mut k = 0;
    while let Some((input, output, _)) = common::machine::next(&dir) {
        let summary = read_json(&dir.join("summary.json"));
        assert_eq!(summary["next"]["reference"], names[k % 3], "trial {k}");
        machine.run(&dir, &input, &output);
        let state = ilc_run::learn::step(&dir, false).expect("step");
        assert_eq!(state.read, 1);
        k += 1;
    }
    assert_eq!(k, 31, "u_000 … u_030");
    let summary = read_json(&dir.join("summary.json"));
    let learned: Vec<f64> = summary["result"]["feedforward"]["theta"]
        .as_array()
        .or_else(|| summary["feedforward"]["theta"].as_array())
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    let committed = theta(&workspace().join("configs/data/robot-lag-feedforward.json"));
    assert_eq!(learned.len(), 6, "{summary}");
    for (a, b) in learned.iter().zip(&committed) {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "{learned:?} vs {committed:?}"
        );
    }
}
