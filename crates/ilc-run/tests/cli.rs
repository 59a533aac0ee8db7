//! End-to-end tests of the `ilc` binary: the seed reproduced from `configs/seed.toml`, every
//! config run, sweeps, and invalid input rejected with exit code 2 before anything is written.
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ilc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ilc"))
        .args(args)
        .current_dir(workspace())
        .output()
        .expect("the ilc binary runs")
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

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

fn run_named<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["runs"]
        .as_array()
        .and_then(|runs| runs.iter().find(|r| r["name"] == name))
        .unwrap_or_else(|| panic!("run {name} in summary"))
}

fn history(run: &Value) -> Vec<f64> {
    run["error_norms"]
        .as_array()
        .map(|a| a.iter().map(num).collect())
        .unwrap_or_default()
}

#[test]
fn seed_reproduces_the_spec_figures_with_plots() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("seed");
    let o = ilc(&[
        "run",
        "configs/seed.toml",
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary.json"))
            .expect("valid JSON");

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
    assert_eq!(qp["status"], "converged");
    assert_eq!(qp["iterations"], 4);
    for (got, want) in history(qp)
        .iter()
        .zip([4.6250, 0.92499, 0.18500, 0.037000, 0.0074])
    {
        rel(*got, want, 1e-3, "QP history");
    }
    assert_eq!(history(qp).len(), 5);

    let lqr = run_named(&summary, "ilc-lqr");
    assert_eq!(lqr["status"], "converged");
    let h = history(lqr);
    for (got, want) in h.iter().zip([4.6250, 0.99176, 0.26768, 0.13404]) {
        rel(*got, want, 1e-3, "LQR history");
    }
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
    assert_eq!(pd["status"], "converged");
    assert_eq!(pd["iterations"], 4);
    for (got, want) in history(pd)
        .iter()
        .zip([4.6250, 0.92787, 0.18639, 0.037870, 0.00901])
    {
        rel(*got, want, 1e-3, "PD history");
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
    let dir = workspace().join("configs");
    let mut configs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("configs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    configs.sort();
    assert!(configs.len() >= 4, "{configs:?}");
    let tmp = tempfile::tempdir().expect("tempdir");
    for c in &configs {
        let rel = c
            .strip_prefix(workspace())
            .unwrap_or(c)
            .to_string_lossy()
            .into_owned();
        let o = ilc(&["check", &rel]);
        assert_eq!(o.status.code(), Some(0), "check {rel}: {}", text(&o));
        let out = tmp.path().join(c.file_stem().unwrap_or_default());
        let o = ilc(&[
            "run",
            &rel,
            "--out",
            out.to_str().unwrap_or(""),
            "--no-plots",
            "--quiet",
            "--max-iterations",
            "3",
        ]);
        assert_eq!(o.status.code(), Some(0), "run {rel}: {}", text(&o));
        let summary: Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap_or_default())
                .unwrap_or(Value::Null);
        assert!(
            summary["runs"].as_array().is_some_and(|r| !r.is_empty()),
            "{rel}"
        );
        assert!(
            summary["failed_runs"].as_array().is_some_and(Vec::is_empty),
            "{rel}: {summary}"
        );
    }
}

#[test]
fn lqr_fast_converges_in_under_ten_iterations() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("lqr");
    let o = ilc(&[
        "run",
        "configs/lqr-fast.toml",
        "--out",
        out.to_str().unwrap_or(""),
        "--no-plots",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let s: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap_or_default())
            .unwrap_or(Value::Null);
    let fast = run_named(&s, "ilc-lqr-fast");
    assert_eq!(fast["status"], "converged");
    assert!(fast["iterations"].as_u64().unwrap_or(99) < 10, "{fast}");
}

#[test]
fn mismatch_sweep_matches_the_spec_and_shards_merge() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("sweep");
    let o = ilc(&[
        "sweep",
        "configs/mismatch-sweep.toml",
        "--set",
        "plant.actual.velocity_gain=0.8,1.0,1.2,1.9,2.0",
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap_or_default();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("point,plant.actual.velocity_gain,run,status,iterations,final_error,contraction_norm")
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
        let o = ilc(&[
            "sweep",
            "configs/mismatch-sweep.toml",
            "--set",
            "plant.actual.velocity_gain=0.8,1.0,1.2,1.9,2.0",
            "--out",
            sharded.to_str().unwrap_or(""),
            "--shard",
            shard,
            "--quiet",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    }
    let o = ilc(&["merge", sharded.to_str().unwrap_or(""), "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let merged = std::fs::read_to_string(sharded.join("sweep.csv")).unwrap_or_default();
    assert_eq!(merged, csv);
}

const SEED: &str = include_str!("../../../configs/seed.toml");

/// Writes `text` as bad.toml, runs it, and checks exit 2, `bad.toml:LINE:` with the line of
/// `needle`, the key in the message, and that nothing was written.
fn rejects(text: &str, needle: &str, key: &str) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cfg = tmp.path().join("bad.toml");
    std::fs::write(&cfg, text).expect("write config");
    let out = tmp.path().join("out");
    let o = ilc(&[
        "run",
        cfg.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{}", text_of(&o));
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

fn text_of(o: &Output) -> String {
    text(o)
}

#[test]
fn invalid_input_exits_2_with_location_and_key() {
    // syntax error
    rejects(
        &SEED.replace("dt = 0.05", "dt = = 0.05"),
        "dt = =",
        "time.dt",
    );
    // unknown key, top level
    rejects(
        &SEED.replace("name = \"seed\"", "name = \"seed\"\nnmae = \"x\""),
        "nmae",
        "nmae",
    );
    // unknown key inside a run
    rejects(
        &SEED.replace("fallback_step = 0.01", "fallback_step = 0.01\nstpe = 2"),
        "stpe",
        "run[3].stpe",
    );
    // wrong type
    rejects(
        &SEED.replace("steps = 200", "steps = \"200\""),
        "steps = \"200\"",
        "time.steps",
    );
    // missing key
    rejects(&SEED.replace("dt = 0.05\n", ""), "[time]", "time.dt");
    // dt ≤ 0
    rejects(
        &SEED.replace("dt = 0.05", "dt = -0.05"),
        "dt = -0.05",
        "time.dt",
    );
    rejects(
        &SEED.replace("dt = 0.05", "dt = 0.0"),
        "dt = 0.0",
        "time.dt",
    );
    // steps = 0
    rejects(
        &SEED.replace("steps = 200", "steps = 0"),
        "steps = 0",
        "time.steps",
    );
    // waypoint step out of range
    rejects(
        &SEED.replace("step = 150", "step = 250"),
        "step = 250",
        "initial_input.waypoints[2].step",
    );
    // negative weight (the LQR run's q)
    rejects(
        &SEED.replace("kind = \"lqr\"\nq = 10.0", "kind = \"lqr\"\nq = -1.0"),
        "q = -1.0",
        "run[2].q",
    );
    // unknown kind
    rejects(
        &SEED.replace("kind = \"lqr\"", "kind = \"lqrr\""),
        "\"lqrr\"",
        "run[2].kind",
    );
    // a key of another kind
    rejects(
        &SEED.replace(
            "name = \"ilc-qp\"\nkind = \"qp\"",
            "name = \"ilc-qp\"\nkind = \"qp\"\nhorizon = 3",
        ),
        "horizon = 3",
        "run[1].horizon",
    );
}

#[test]
fn csv_reference_errors_name_file_row_and_column() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let general =
        std::fs::read_to_string(workspace().join("configs/general-plant.toml")).unwrap_or_default();
    let cfg = tmp.path().join("csv.toml");
    std::fs::write(&cfg, general.replace("data/figure8.csv", "ref.csv")).expect("write");
    let mut rows = String::from("x,y\n");
    for k in 0..200 {
        rows.push_str(&format!("{k}.0,{}\n", if k == 7 { "abc" } else { "1.0" }));
    }
    std::fs::write(tmp.path().join("ref.csv"), &rows).expect("write");
    let o = ilc(&["check", cfg.to_str().unwrap_or("")]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err.contains("ref.csv: row 9, column 2 (`y`): not a number"),
        "{err}"
    );
    assert!(err.contains("reference.path"), "{err}");

    std::fs::write(tmp.path().join("ref.csv"), rows.replace("abc", "")).expect("write");
    let o = ilc(&["check", cfg.to_str().unwrap_or("")]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err.contains("row 9, column 2 (`y`): missing value"),
        "{err}"
    );
}
