//! End-to-end tests of the `ilc` binary: the seed reproduced from `configs/seed.toml`, every
//! config run, sweeps, and invalid input rejected with exit code 2 before anything is written.
//!
//! The `ilc learn` loop, the machine guard and robot-lag's spec figures are folded into this
//! binary as modules (one link instead of four, and their tests run beside
//! `every_config_checks_and_runs`, whose `ilc check configs/smooth-zero.toml` keeps one core
//! busy for most of the binary's time).
mod common;
#[path = "cli/guard.rs"]
mod guard;
#[path = "cli/identify.rs"]
mod identify;
#[path = "cli/learn.rs"]
mod learn;
#[path = "cli/robot_lag.rs"]
mod robot_lag;

use common::{
    arg, assert_contains, assert_exit, config_files, folder_with, in_workspace, read_json,
    run_named, show, stderr, workspace,
};
use serde_json::Value;
use std::path::PathBuf;

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} ± {tol}"
    );
}

fn rel(got: f64, want: f64, tol: f64, what: &str) {
    close(got, want, tol * want.abs(), what);
}

fn history(run: &Value) -> Vec<f64> {
    run["error_norms"]
        .as_array()
        .map(|a| a.iter().map(num).collect())
        .unwrap_or_default()
}

/// A run's `seconds` in summary.json: `per_iteration` is the mean of the loop's clocked steps
/// in history.csv (a law's entry 0 is the trial of u_0, not an iteration; MPC's entries are
/// its trials), and total = setup + per_iteration · steps + other with every part ≥ 0.
#[track_caller]
fn seconds_add_up(out: &std::path::Path, run: &Value) {
    let name = run["name"].as_str().unwrap_or("");
    let t = &run["seconds"];
    let (setup, per, total, other) = (
        num(&t["setup"]),
        num(&t["per_iteration"]),
        num(&t["total"]),
        num(&t["other"]),
    );
    let csv = std::fs::read_to_string(out.join(name).join("history.csv")).unwrap_or_default();
    let clocked: Vec<f64> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.rsplit(',').next()?.parse().ok())
        .collect();
    let mpc = run["kind"] == "mpc";
    let steps = if mpc {
        &clocked[..]
    } else {
        clocked.get(1..).unwrap_or_default()
    };
    if steps.is_empty() {
        assert!(
            per.abs() < f64::MIN_POSITIVE,
            "{name}: no step, so no per_iteration: {per}"
        );
        rel(
            setup + other,
            total,
            1e-9,
            &format!("{name}: setup + other"),
        );
        return;
    }
    if !mpc {
        // the trial of u_0 is not an iteration: it is in `other`
        assert!(
            other >= clocked[0],
            "{name}: other {other} < the u_0 trial {}",
            clocked[0]
        );
    }
    let mean = steps.iter().sum::<f64>() / steps.len() as f64;
    rel(
        per,
        mean,
        1e-9,
        &format!("{name}: per_iteration is the clocked mean"),
    );
    assert!(per > 0.0 && setup >= 0.0, "{name}: {t}");
    rel(
        setup + per * steps.len() as f64 + other,
        total,
        1e-9,
        &format!("{name}: the parts of seconds.total"),
    );
}

/// Runs `ilc args --out <a new temporary folder>/out` in the workspace and checks it exits 0.
fn succeeds_into(args: &[&str]) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let mut args = args.to_vec();
    args.extend(["--out", arg(&out)]);
    assert_exit(&in_workspace(&args), 0);
    (tmp, out)
}

/// Checks the run's status and the start of its error history against `want` (to 0.1 %);
/// returns the whole history.
#[track_caller]
fn history_starts(run: &Value, status: &str, want: &[f64]) -> Vec<f64> {
    let name = run["name"].as_str().unwrap_or("");
    assert_eq!(run["status"], status, "{name}");
    let h = history(run);
    for (got, want) in h.iter().zip(want) {
        rel(*got, *want, 1e-3, &format!("{name} history"));
    }
    h
}

#[test]
fn seed_reproduces_the_spec_figures_with_plots() {
    let (_tmp, out) = succeeds_into(&["run", "configs/seed.toml"]);
    let summary = read_json(&out.join("summary.json"));

    let dc = &summary["initial_input"];
    close(num(&dc["objective"]), 50.479, 1e-3, "DC objective");
    close(num(&dc["max_abs_input"]), 0.808, 1e-3, "DC max |u|");
    assert!(num(&dc["waypoint_error"]) < 1e-9, "waypoints met");
    close(num(&dc["error_nominal"]), 1.9969, 1e-3, "‖e(u0)‖ nominal");
    close(num(&dc["error_actual"]), 4.6250, 1e-3, "‖e(u0)‖ actual");
    close(
        num(&summary["contraction"]["norm"]),
        0.2,
        1e-6,
        "contraction norm",
    );
    close(
        num(&summary["contraction"]["spectral_radius"]),
        0.2,
        1e-6,
        "spectral radius",
    );

    let mpc = run_named(&summary, "mpc");
    assert_eq!(mpc["status"], "no_learning");
    assert_eq!(mpc["iterations"], 0);
    for e in history(mpc) {
        close(e, 1.2426, 1e-3, "MPC ‖e‖₂ every trial");
    }
    close(
        num(&mpc["max_abs_error"]),
        0.1394,
        1e-3,
        "MPC max abs error",
    );

    let qp = run_named(&summary, "ilc-qp");
    let h = history_starts(
        qp,
        "converged",
        &[4.6250, 0.92499, 0.18500, 0.037000, 0.0074],
    );
    assert_eq!(qp["iterations"], 4);
    assert_eq!(h.len(), 5);

    let lqr = run_named(&summary, "ilc-lqr");
    history_starts(lqr, "converged", &[4.6250, 0.99176, 0.26768, 0.13404]);
    let it = lqr["iterations"].as_u64().unwrap_or(0);
    assert!((99..=101).contains(&it), "LQR iterations {it}");
    assert!(
        num(&lqr["lqr_modes"]["slowest_factor"]) > 0.999,
        "a slow LQR mode"
    );

    let mf = run_named(&summary, "ilc-mf");
    assert_eq!(mf["status"], "max_iterations");
    let h = history(mf);
    assert_eq!(h.len(), 2001);
    assert!((0.10..=0.25).contains(&h[200]), "MF after 200: {}", h[200]);
    assert!(h.iter().all(|&e| e > 0.01), "MF never reaches 0.01 in 2000");
    assert!(h.windows(2).any(|w| w[1] > w[0]), "MF is not monotone");

    let pd = run_named(&summary, "ilc-pd");
    history_starts(
        pd,
        "converged",
        &[4.6250, 0.92787, 0.18639, 0.037870, 0.00901],
    );
    assert_eq!(pd["iterations"], 4);

    for run in summary["runs"].as_array().into_iter().flatten() {
        seconds_add_up(&out, run);
    }

    // Results and figures.
    for f in [
        "report.md",
        "u0.npy",
        "y_ref.npy",
        "ilc-qp/history.csv",
        "ilc-qp/trajectory.csv",
        "ilc-qp/u_last.npy",
        "ilc-qp/y_last.npy",
        "mpc/history.csv",
        "reference.png",
        "reference.svg",
        "mpc_mpc.png",
        "convergence_ilc-qp.png",
        "convergence_ilc-lqr.png",
        "convergence_ilc-mf.png",
        "convergence_all.png",
        "convergence_all.svg",
        "xy_ilc-qp.png",
    ] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 100, "{f} written ({len} bytes)");
    }
    let hist = std::fs::read_to_string(out.join("ilc-qp/history.csv")).unwrap_or_default();
    assert_eq!(hist.lines().count(), 6, "header + 5 iterations");
    let traj = std::fs::read_to_string(out.join("ilc-qp/trajectory.csv")).unwrap_or_default();
    assert_eq!(traj.lines().count(), 201, "header + 200 samples");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap_or_default();
    assert!(report.contains("Differs: 100 iterations"), "{report}");
    let npy = std::fs::read(out.join("ilc-qp/u_last.npy")).unwrap_or_default();
    assert!(npy.starts_with(b"\x93NUMPY"));
    assert!(
        std::fs::read_dir(&out)
            .map(|d| d
                .flatten()
                .all(|e| !e.file_name().to_string_lossy().contains(".tmp-")))
            .unwrap_or(false),
        "no temporary files left"
    );
}

#[test]
fn every_config_checks_and_runs() {
    let configs = config_files();
    let tmp = tempfile::tempdir().expect("tempdir");
    for c in &configs {
        let rel = c
            .strip_prefix(workspace())
            .unwrap_or(c)
            .to_string_lossy()
            .into_owned();
        let o = in_workspace(&["check", &rel]);
        assert_eq!(o.status.code(), Some(0), "check {rel}: {}", show(&o));
        let out = tmp.path().join(c.file_stem().unwrap_or_default());
        let o = in_workspace(&[
            "run",
            &rel,
            "--out",
            arg(&out),
            "--no-plots",
            "--quiet",
            "--max-iterations",
            "3",
        ]);
        assert_eq!(o.status.code(), Some(0), "run {rel}: {}", show(&o));
        let summary = read_json(&out.join("summary.json"));
        assert!(
            summary["runs"].as_array().is_some_and(|r| !r.is_empty()),
            "{rel}"
        );
        assert!(
            summary["failed_runs"].as_array().is_some_and(Vec::is_empty),
            "{rel}: {summary}"
        );
        for run in summary["runs"].as_array().into_iter().flatten() {
            seconds_add_up(&out, run);
        }
    }
}

#[test]
fn lqr_fast_converges_in_under_ten_iterations() {
    let (_tmp, out) = succeeds_into(&["run", "configs/lqr-fast.toml", "--no-plots"]);
    let s = read_json(&out.join("summary.json"));
    let fast = run_named(&s, "ilc-lqr-fast");
    assert_eq!(fast["status"], "converged");
    assert!(fast["iterations"].as_u64().unwrap_or(99) < 10, "{fast}");
}

#[test]
fn mismatch_sweep_matches_the_spec_and_shards_merge() {
    let (tmp, out) = succeeds_into(&[
        "sweep",
        "configs/mismatch-sweep.toml",
        "--set",
        "plant.actual.velocity_gain=0.8,1.0,1.2,1.9,2.0",
    ]);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap_or_default();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("point,plant.actual.velocity_gain,run,status,iterations,final_error,contraction_norm,true_error_ms")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(rows.len(), 10, "5 points × 2 runs");
    let qp: Vec<&Vec<String>> = rows.iter().filter(|r| r[2] == "ilc-qp").collect();
    let iters: Vec<&str> = qp.iter().map(|r| r[4].as_str()).collect();
    // The spec says "70 at 1.9"; with its own definition (updates until ‖e‖₂ ≤ 0.01) it is 71:
    // ‖e₀‖₂ = 17.5517 at m = 1.9 and the error shrinks by exactly |1 − m| = 0.9 per iteration,
    // so ‖e₇₀‖₂ = 17.5517 · 0.9⁷⁰ = 0.010998 > 0.01 and ‖e₇₁‖₂ = 0.009898.
    assert_eq!(&iters[..4], &["4", "1", "4", "71"]);
    assert_ne!(qp[4][3], "converged", "no convergence at m = 2");
    for (r, m) in qp.iter().zip([0.8, 1.0, 1.2, 1.9, 2.0]) {
        let c: f64 = r[6].parse().unwrap_or(f64::NAN);
        close(c, (1.0_f64 - m).abs(), 1e-6, "contraction |1 − m|");
    }
    // ordered by point, then run
    let points: Vec<usize> = rows.iter().map(|r| r[0].parse().unwrap_or(99)).collect();
    assert_eq!(points, vec![0, 0, 1, 1, 2, 2, 3, 3, 4, 4]);
    assert!(out.join("sweep.json").exists() && out.join("sweep.png").exists());

    // The same grid in two shards, merged, gives the same rows.
    let sharded = tmp.path().join("sharded");
    for shard in ["0/2", "1/2"] {
        let o = in_workspace(&[
            "sweep",
            "configs/mismatch-sweep.toml",
            "--set",
            "plant.actual.velocity_gain=0.8,1.0,1.2,1.9,2.0",
            "--out",
            arg(&sharded),
            "--shard",
            shard,
            "--quiet",
        ]);
        assert_exit(&o, 0);
    }
    let o = in_workspace(&["merge", arg(&sharded), "--no-plots"]);
    assert_exit(&o, 0);
    let merged = std::fs::read_to_string(sharded.join("sweep.csv")).unwrap_or_default();
    assert_eq!(merged, csv);
}

const SEED: &str = include_str!("../../../configs/seed.toml");

/// Writes `text` as bad.toml, runs it, and checks exit 2, `bad.toml:LINE:` with the line of
/// `needle`, the key in the message, and that nothing was written.
fn rejects(text: &str, needle: &str, key: &str) {
    let tmp = folder_with(&[("bad.toml", text)]);
    let cfg = tmp.path().join("bad.toml");
    let out = tmp.path().join("out");
    let o = in_workspace(&["run", arg(&cfg), "--out", arg(&out)]);
    let err = stderr(&o);
    assert_exit(&o, 2);
    let line = text
        .find(needle)
        .map(|i| text[..i].matches('\n').count() + 1)
        .unwrap_or(0);
    assert!(
        err.contains(&format!("bad.toml:{line}:")),
        "expected line {line} for {needle:?}: {err}"
    );
    assert!(err.contains(key), "expected key {key:?}: {err}");
    assert!(!out.exists(), "nothing written for invalid input");
    assert!(!err.contains("panicked"), "{err}");
}

/// Edits of the seed config: (what, replaced by, the text of the line to report, the key).
const SEED_EDITS: &[(&str, &str, &str, &str)] = &[
    // syntax error
    ("dt = 0.05", "dt = = 0.05", "dt = =", "time.dt"),
    // unknown key, top level
    (
        "name = \"seed\"",
        "name = \"seed\"\nnmae = \"x\"",
        "nmae",
        "nmae",
    ),
    // unknown key inside a run
    (
        "fallback_step = 0.01",
        "fallback_step = 0.01\nstpe = 2",
        "stpe",
        "run[3].stpe",
    ),
    // wrong type
    (
        "steps = 200",
        "steps = \"200\"",
        "steps = \"200\"",
        "time.steps",
    ),
    // missing key
    ("dt = 0.05\n", "", "[time]", "time.dt"),
    // dt ≤ 0
    ("dt = 0.05", "dt = -0.05", "dt = -0.05", "time.dt"),
    ("dt = 0.05", "dt = 0.0", "dt = 0.0", "time.dt"),
    // steps = 0
    ("steps = 200", "steps = 0", "steps = 0", "time.steps"),
    // waypoint step out of range
    (
        "step = 150",
        "step = 250",
        "step = 250",
        "initial_input.waypoints[2].step",
    ),
    // negative weight (the LQR run's q)
    (
        "kind = \"lqr\"\nq = 10.0",
        "kind = \"lqr\"\nq = -1.0",
        "q = -1.0",
        "run[2].q",
    ),
    // unknown kind
    (
        "kind = \"lqr\"",
        "kind = \"lqrr\"",
        "\"lqrr\"",
        "run[2].kind",
    ),
    // a key of another kind
    (
        "name = \"ilc-qp\"\nkind = \"qp\"",
        "name = \"ilc-qp\"\nkind = \"qp\"\nhorizon = 3",
        "horizon = 3",
        "run[1].horizon",
    ),
];

#[test]
fn invalid_input_exits_2_with_location_and_key() {
    for (from, to, needle, key) in SEED_EDITS {
        rejects(&SEED.replace(from, to), needle, key);
    }
}

#[test]
fn csv_reference_errors_name_file_row_and_column() {
    let general =
        std::fs::read_to_string(workspace().join("configs/general-plant.toml")).unwrap_or_default();
    let tmp = folder_with(&[("csv.toml", &general.replace("data/figure8.csv", "ref.csv"))]);
    let cfg = tmp.path().join("csv.toml");
    let mut rows = String::from("x,y\n");
    for k in 0..200 {
        rows.push_str(&format!("{k}.0,{}\n", if k == 7 { "abc" } else { "1.0" }));
    }
    // `ilc check` with `csv` as ref.csv: exit 2 and the message on stderr.
    let check = |csv: &str| {
        std::fs::write(tmp.path().join("ref.csv"), csv).expect("write");
        let o = in_workspace(&["check", arg(&cfg)]);
        assert_exit(&o, 2);
        stderr(&o)
    };
    let err = check(&rows);
    assert_contains(&err, "ref.csv: row 9, column 2 (`y`): not a number");
    assert_contains(&err, "reference.path");
    let err = check(&rows.replace("abc", ""));
    assert_contains(&err, "row 9, column 2 (`y`): missing value");
}
