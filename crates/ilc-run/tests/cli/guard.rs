//! The machine guard through the runner (issue 26): on configs/robot-lag.toml the seed's
//! ILC-QP stops at its first sustained growth (k ≤ 4, status `diverging`) and hands back u_2
//! (‖e₂‖ = 3.890902), through `ilc learn` (the guard is on by default there) and through
//! `ilc run` with the guard on; with `input_limit = 2` and `= 40` no input file that any
//! learning kind writes for the machine exceeds it; `ilc run` without the guard gives what it
//! gave before.
use crate::common::machine::{drive, Machine};
use crate::common::{
    assert_contains, assert_exit, ilc, in_workspace, read_json, run_named, stdout,
};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A run's `error_norms` (NaN where one is not a number); also robot_lag's.
pub fn errors(run: &Value) -> Vec<f64> {
    run["error_norms"]
        .as_array()
        .expect("error_norms")
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

/// summary.json of the plain `ilc run configs/robot-lag.toml --no-plots --quiet`, run once for
/// this binary: the guard's unguarded baseline here and robot_lag's spec figures (the run is
/// deterministic, and neither test reads its timings).
pub fn plain_robot_lag() -> &'static Value {
    static PLAIN: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    PLAIN.get_or_init(|| run(&[]))
}

/// `ilc run configs/robot-lag.toml` with `--set` arguments; summary.json.
fn run(set: &[&str]) -> Value {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let mut args = vec![
        "run",
        "configs/robot-lag.toml",
        "--out",
        out.to_str().expect("utf-8"),
        "--no-plots",
        "--quiet",
    ];
    for s in set {
        args.extend(["--set", s]);
    }
    let o = in_workspace(&args);
    assert_exit(&o, 0);
    read_json(&out.join("summary.json"))
}

/// robot-lag with the actual robot's `input_limit` set, in `dir`.
fn robot_lag_with_limit(dir: &Path, limit: Option<f64>) -> PathBuf {
    let text = std::fs::read_to_string(crate::common::workspace().join("configs/robot-lag.toml"))
        .expect("read");
    let text = match limit {
        Some(l) => text.replacen(
            "actuator_lag = 0.02      # τ, s",
            &format!("actuator_lag = 0.02\ninput_limit = {l:?}"),
            1,
        ),
        None => text,
    };
    let path = dir.join("robot-lag.toml");
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn ilc_run_with_the_guard_stops_ilc_qp_and_leaves_the_healthy_laws_alone() {
    let plain = plain_robot_lag();
    let guarded = run(&["guard.enabled=true"]);
    let qp = run_named(&guarded, "ilc-qp");
    assert_eq!(qp["status"], "diverging", "{qp}");
    let k = qp["iterations"].as_u64().expect("iterations");
    assert!(k <= 4, "stopped at k = {k}");
    assert_eq!(qp["best_iteration"], 2);
    assert!((qp["best_error"].as_f64().expect("best") - 3.890902).abs() < 1e-6);
    assert_eq!(qp["guard"]["next_input"]["iteration"], 2);
    assert_contains(qp["stop_reason"].as_str().expect("why"), "sustained growth");
    // Where it grew: the octave below Nyquist (6.4–10 Hz), where the lag turns the phase.
    let band = &qp["diagnosis"]["band_hz"];
    assert!((band[0].as_f64().expect("lo") - 6.4).abs() < 1e-9, "{band}");
    assert_contains(
        qp["diagnosis"]["advice"].as_str().expect("advice"),
        "Q-filter",
    );
    // Unguarded: the same first trials, then on to 10⁹.
    let raw = errors(run_named(plain, "ilc-qp"));
    let cut = errors(qp);
    assert_eq!(raw[..cut.len()], cut[..]);
    assert_eq!(run_named(plain, "ilc-qp")["status"], "diverged");
    assert!(run_named(plain, "ilc-qp").get("guard").is_none());
    // The laws that converge run as they do without the guard.
    for name in [
        "norm-opt-1e-4",
        "norm-opt-1e-3",
        "ilc-lqr",
        "ilc-mf",
        "constrained",
    ] {
        assert_eq!(
            errors(run_named(&guarded, name)),
            errors(run_named(plain, name)),
            "{name}"
        );
        assert_eq!(run_named(&guarded, name)["guard"]["clipped_inputs"], 0);
    }
}

#[test]
fn ilc_learn_guards_by_default_and_hands_back_the_best_input() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let config = robot_lag_with_limit(tmp.path(), None);
    let dir = tmp.path().join("qp");
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            config.to_str().expect("utf-8"),
            "--run",
            "ilc-qp",
            "--out",
            "qp",
        ],
    );
    assert_exit(&o, 0);
    let mut machine = Machine::new(&config);
    drive(&dir, &mut machine, false);
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["status"], "diverging", "{s}");
    assert!(s["next"].is_null());
    assert_eq!(s["best_input"], "u_002.csv");
    let k = s["result"]["iterations"].as_u64().expect("iterations");
    assert!(k <= 4, "stopped at k = {k}");
    assert!((s["result"]["best_error"].as_f64().expect("best") - 3.890902).abs() < 1e-6);
    // The machine ran u_0 … u_k and nothing after.
    assert_eq!(machine.inputs.len() as u64, k + 1, "{:?}", machine.inputs);
    let o = ilc(&dir, &["learn", "status", "."]);
    assert_exit(&o, 0);
    let text = stdout(&o);
    assert_contains(
        &text,
        "run u_002.csv (the best input measured, ‖e‖₂ = 3.890902)",
    );
    assert_contains(
        &text,
        "diagnosis: from trial 2 to 4 the error grew most in 6.40–10.00 Hz",
    );
}

#[test]
fn no_input_file_exceeds_the_machines_limit_for_any_learning_kind() {
    let tmp = tempfile::tempdir().expect("tempdir");
    for limit in [2.0, 40.0] {
        let sub = tmp.path().join(format!("limit-{limit}"));
        std::fs::create_dir_all(&sub).expect("mkdir");
        let config = robot_lag_with_limit(&sub, Some(limit));
        let loaded = ilc_run::schema::load(&config).expect("config");
        let mut clipped_somewhere = false;
        for spec in loaded.config.runs.iter().filter(|r| r.method.learns()) {
            let dir = sub.join(&spec.name);
            let o = ilc(
                &sub,
                &[
                    "learn",
                    "init",
                    "robot-lag.toml",
                    "--run",
                    &spec.name,
                    "--out",
                    &spec.name,
                ],
            );
            assert_exit(&o, 0);
            let mut machine = Machine::new(&config);
            let probes = drive(&dir, &mut machine, false);
            assert!(
                machine.max_input <= limit,
                "{}: the machine was handed |u| = {} > {limit}",
                spec.name,
                machine.max_input
            );
            // Every input file in the folder, read back.
            for entry in std::fs::read_dir(&dir).expect("folder") {
                let name = entry
                    .expect("entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned();
                if (name.starts_with("u_") || name.starts_with("probe_")) && name.ends_with(".csv")
                {
                    let text = std::fs::read_to_string(dir.join(&name)).expect("input");
                    let max = text
                        .lines()
                        .filter(|l| !l.starts_with('#'))
                        .skip(1)
                        .flat_map(|l| {
                            l.split(',')
                                .skip(1)
                                .map(|c| c.parse::<f64>().unwrap_or(f64::NAN))
                        })
                        .fold(
                            0.0_f64,
                            |m, x| if x.is_nan() { f64::NAN } else { m.max(x.abs()) },
                        );
                    assert!(max <= limit, "{}/{name}: |u| = {max}", spec.name);
                }
            }
            let s = read_json(&dir.join("summary.json"));
            let guard = &s["result"]["guard"];
            assert_eq!(guard["input_limit"][0].as_f64(), Some(limit), "{s}");
            if guard["clipped_inputs"].as_u64().unwrap_or(0) > 0 {
                clipped_somewhere = true;
                assert!(guard["max_requested_input"].as_f64().expect("asked") > limit);
            }
            let _ = probes;
        }
        // ILC-QP and the D² law ask far beyond either limit on this robot.
        assert!(clipped_somewhere, "limit {limit}: nothing was clipped");
        // ilc run with the guard: the stored last inputs are within the limit too.
        let out = sub.join("run");
        let o = ilc(
            &sub,
            &[
                "run",
                "robot-lag.toml",
                "--out",
                out.to_str().expect("utf-8"),
                "--no-plots",
                "--quiet",
                "--set",
                "guard.enabled=true",
            ],
        );
        assert_exit(&o, 0);
        let v = read_json(&out.join("summary.json"));
        for r in v["runs"].as_array().expect("runs") {
            for x in r["max_abs_input"].as_array().expect("per channel") {
                assert!(x.as_f64().expect("finite") <= limit, "{}: {x}", r["name"]);
            }
        }
    }
}

#[test]
fn an_initial_input_beyond_the_machines_limit_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // The collocation u_0 reaches max |u| = 0.808.
    let config = robot_lag_with_limit(tmp.path(), Some(0.5));
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            "robot-lag.toml",
            "--run",
            "ilc-qp",
            "--out",
            "qp",
        ],
    );
    assert_exit(&o, 2);
    let err = crate::common::stderr(&o);
    assert_contains(&err, "robot-lag.toml:");
    assert_contains(
        &err,
        "initial_input: the initial input violates the machine's input_limit",
    );
    assert!(!tmp.path().join("qp").exists(), "nothing is created");
    // ilc run with the guard: every run fails at the scenario, with the same words (a status,
    // the summary written); without the guard the machine clamps, as before.
    let o = ilc(
        tmp.path(),
        &[
            "run",
            "robot-lag.toml",
            "--out",
            "run",
            "--no-plots",
            "--quiet",
            "--set",
            "guard.enabled=true",
        ],
    );
    assert_exit(&o, 1);
    let v = read_json(&tmp.path().join("run/summary.json"));
    let failed = v["failed_runs"].as_array().map_or(0, Vec::len);
    assert_eq!(failed, v["runs"].as_array().map_or(0, Vec::len), "{v}");
    assert_contains(
        v["runs"][0]["message"].as_str().unwrap_or(""),
        "the machine's input_limit",
    );
    let _ = config;
}

#[test]
fn resume_does_not_keep_an_unguarded_run_for_a_guarded_one() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let config = robot_lag_with_limit(tmp.path(), None);
    let args = |extra: &[&'static str]| {
        let mut a = vec![
            "run",
            "robot-lag.toml",
            "--out",
            "out",
            "--no-plots",
            "--quiet",
        ];
        a.extend_from_slice(extra);
        a
    };
    assert_exit(&ilc(tmp.path(), &args(&[])), 0);
    let o = ilc(
        tmp.path(),
        &args(&["--resume", "--set", "guard.enabled=true"]),
    );
    assert_exit(&o, 0);
    let v = read_json(&tmp.path().join("out/summary.json"));
    assert_eq!(run_named(&v, "ilc-qp")["status"], "diverging");
    let _ = config;
}

#[test]
fn a_running_folder_describes_its_last_measured_trial() {
    // A healthy law after a few trials: no diagnosis, and the intersample error is the last
    // measured trial's (not trial 1's).
    let tmp = tempfile::tempdir().expect("tempdir");
    let config = crate::common::workspace().join("configs/seed.toml");
    let o = ilc(
        tmp.path(),
        &[
            "learn",
            "init",
            config.to_str().expect("utf-8"),
            "--run",
            "ilc-lqr",
            "--out",
            "lqr",
        ],
    );
    assert_exit(&o, 0);
    let dir = tmp.path().join("lqr");
    let mut machine = Machine::new(&config);
    for _ in 0..4 {
        let (input, output, _) = crate::common::machine::next(&dir).expect("running");
        machine.run(&dir, &input, &output);
        ilc_run::learn::step(&dir, false).expect("step");
    }
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["status"], "awaiting_output");
    assert!(
        s["result"].get("diagnosis").is_none(),
        "{}",
        s["result"]["diagnosis"]
    );
    assert_eq!(s["result"]["intersample"]["iteration"], 3);
    assert_eq!(s["best_input"], "u_003.csv");
}
