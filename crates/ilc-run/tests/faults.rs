//! Numerical trouble through the binary: every case ends as a clear status or error in
//! `summary.json` and on stdout, never a panic or a hang, and the other runs go on.
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn ilc(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ilc"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the ilc binary runs")
}

fn show(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Writes `config` as `c.toml` in a temp dir and runs it into `out/`.
fn run(config: &str) -> (tempfile::TempDir, Output, Value) {
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("c.toml"), config).expect("write config");
    let o = ilc(tmp.path(), &["run", "c.toml", "--out", "out", "--no-plots"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{}", show(&o));
    let summary = std::fs::read(tmp.path().join("out/summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null);
    assert!(summary.is_object(), "summary.json written: {}", show(&o));
    (tmp, o, summary)
}

fn entry<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["runs"]
        .as_array()
        .and_then(|r| r.iter().find(|r| r["name"] == name))
        .unwrap_or_else(|| panic!("run {name} in {s}"))
}

/// history.csv has a header and one row per iteration 0..=iterations.
fn history_is_whole(dir: &Path, run: &Value) {
    let name = run["name"].as_str().unwrap_or("");
    let text = std::fs::read_to_string(dir.join("out").join(name).join("history.csv"))
        .unwrap_or_else(|e| panic!("{name}/history.csv: {e}"));
    let iterations = run["iterations"].as_u64().unwrap_or(u64::MAX) as usize;
    assert_eq!(
        text.lines().count(),
        iterations + 2,
        "{name}: header + iterations + 1 rows"
    );
    assert_eq!(
        run["error_norms"].as_array().map(Vec::len),
        Some(iterations + 1),
        "{name}"
    );
    assert!(dir.join("out").join(name).join("run.json").is_file());
}

const DI: &str = r#"name = "fault"

[time]
dt = 0.05
steps = 50

[plant.nominal]
kind = "double_integrator"

[plant.actual]
kind = "double_integrator"
velocity_gain = MISMATCH

[reference]
kind = "circle"

[stop]
max_iterations = 100
"#;

fn di(m: &str, runs: &str) -> String {
    format!("{}\n{runs}", DI.replace("MISMATCH", m))
}

#[test]
fn m_two_qp_does_not_converge_and_keeps_its_history() {
    let (tmp, o, s) = run(&di(
        "2.0",
        r#"
[[run]]
name = "qp"
kind = "qp"
max_iterations = 30

[[run]]
name = "qp-clarabel"
kind = "qp"
solver = "qp"
max_iterations = 30

[[run]]
name = "qp-stall"
kind = "qp"
stall_window = 5

[[run]]
name = "pd"
kind = "pd"
max_iterations = 30
"#,
    ));
    assert_eq!(
        o.status.code(),
        Some(0),
        "not converging is a result: {}",
        show(&o)
    );
    for name in ["qp", "qp-clarabel"] {
        let r = entry(&s, name);
        assert_eq!(r["status"], "max_iterations", "{r}");
        assert_eq!(r["iterations"], 30);
        history_is_whole(tmp.path(), r);
    }
    let stall = entry(&s, "qp-stall");
    assert_eq!(stall["status"], "stalled", "{stall}");
    assert!(stall["message"]
        .as_str()
        .is_some_and(|m| m.contains("no progress in the last 5 iterations")));
    history_is_whole(tmp.path(), stall);
    history_is_whole(tmp.path(), entry(&s, "pd"));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("max_iterations") && stdout.contains("stalled"),
        "{stdout}"
    );
    assert!(stdout.contains("qp-stall stalled: no progress"), "{stdout}");
}

#[test]
fn growth_past_the_factor_is_diverged_with_history() {
    // |1 − m| = 1.5: ‖e‖₂ passes 1e8 · ‖e₀‖₂ after ~46 iterations.
    let (tmp, o, s) = run(&di("2.5", "[[run]]\nname = \"qp\"\nkind = \"qp\"\n"));
    assert_eq!(o.status.code(), Some(0), "{}", show(&o));
    let r = entry(&s, "qp");
    assert_eq!(r["status"], "diverged", "{r}");
    assert!(
        r["message"].as_str().is_some_and(|m| m.contains("exceeds")),
        "{r}"
    );
    history_is_whole(tmp.path(), r);
    assert!(String::from_utf8_lossy(&o.stdout).contains("qp diverged"));
}

#[test]
fn non_finite_errors_are_diverged_with_history() {
    // ×1e6 per iteration and a factor too large to fire: the error overflows to inf.
    let (tmp, o, s) = run(&di(
        "1e6",
        "[[run]]\nname = \"qp\"\nkind = \"qp\"\ndivergence_factor = 1e300\nmax_iterations = 500\n\n[[run]]\nname = \"lqr\"\nkind = \"lqr\"\ndivergence_factor = 1e300\nmax_iterations = 500\n",
    ));
    assert_eq!(o.status.code(), Some(0), "{}", show(&o));
    for name in ["qp", "lqr"] {
        let r = entry(&s, name);
        assert_eq!(r["status"], "diverged", "{r}");
        assert!(
            r["message"]
                .as_str()
                .is_some_and(|m| m.contains("non-finite")),
            "{r}"
        );
        history_is_whole(tmp.path(), r);
        let it = r["iterations"].as_u64().unwrap_or(0);
        assert!(it > 0 && it < 500, "{r}");
    }
}

#[test]
fn iteration_cap_is_a_status() {
    let (tmp, o, s) = run(&di(
        "0.8",
        "[[run]]\nname = \"lqr\"\nkind = \"lqr\"\nmax_iterations = 3\n",
    ));
    assert_eq!(o.status.code(), Some(0), "{}", show(&o));
    let r = entry(&s, "lqr");
    assert_eq!(r["status"], "max_iterations");
    assert_eq!(r["iterations"], 3);
    history_is_whole(tmp.path(), r);
}

/// A 2-input, 2-output discrete plant x⁺ = Bu, y = x; the nominal B is `b`.
fn static_plant(name: &str, b_nominal: &str, b_actual: &str, runs: &str) -> String {
    format!(
        r#"name = "{name}"

[time]
dt = 0.05
steps = 30

[plant.nominal]
kind = "state_space"
time = "discrete"
a = [[0.0, 0.0], [0.0, 0.0]]
b = {b_nominal}
c = [[1.0, 0.0], [0.0, 1.0]]

[plant.actual]
kind = "state_space"
time = "discrete"
a = [[0.0, 0.0], [0.0, 0.0]]
b = {b_actual}
c = [[1.0, 0.0], [0.0, 1.0]]

[reference]
kind = "circle"

[stop]
max_iterations = 20
{runs}"#
    )
}

const ALL_LAWS: &str = r#"
[[run]]
name = "qp-lu"
kind = "qp"

[[run]]
name = "qp-clarabel"
kind = "qp"
solver = "qp"

[[run]]
name = "lqr"
kind = "lqr"

[[run]]
name = "lqr-dare"
kind = "lqr"
method = "dare"

[[run]]
name = "mf"
kind = "gradient"

[[run]]
name = "mpc"
kind = "mpc"
trials = 1
"#;

#[test]
fn singular_nominal_model_failed_qp_and_no_stabilizing_riccati_solution() {
    // One input channel of the nominal model is dead: G_nominal is singular.
    let (tmp, o, s) = run(&static_plant(
        "singular",
        "[[1.0, 0.0], [0.0, 0.0]]",
        "[[1.0, 0.0], [0.0, 1.0]]",
        ALL_LAWS,
    ));
    assert_eq!(
        o.status.code(),
        Some(1),
        "failed runs: exit 1: {}",
        show(&o)
    );
    let msg = |n: &str| entry(&s, n)["message"].as_str().unwrap_or("").to_string();
    let status = |n: &str| entry(&s, n)["status"].as_str().unwrap_or("").to_string();
    assert_eq!(status("qp-lu"), "failed");
    assert!(
        msg("qp-lu").contains("G_nominal is not invertible"),
        "{}",
        msg("qp-lu")
    );
    // The per-iteration QP of solver = "qp" has no solution: failed, with its history.
    assert_eq!(status("qp-clarabel"), "failed");
    assert!(
        msg("qp-clarabel").contains("did not solve"),
        "{}",
        msg("qp-clarabel")
    );
    history_is_whole(tmp.path(), entry(&s, "qp-clarabel"));
    // ILC-LQR: the Riccati equation has no stabilizing solution.
    assert_eq!(status("lqr"), "failed");
    assert!(
        msg("lqr").contains("no stabilizing solution"),
        "{}",
        msg("lqr")
    );
    assert_eq!(status("lqr-dare"), "failed");
    assert!(
        msg("lqr-dare").contains("stabilizing"),
        "{}",
        msg("lqr-dare")
    );
    // The other runs went on.
    assert_ne!(status("mf"), "failed");
    assert_eq!(status("mpc"), "no_learning");
    history_is_whole(tmp.path(), entry(&s, "mf"));
    let failed: Vec<&str> = s["failed_runs"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    assert_eq!(failed, ["qp-lu", "qp-clarabel", "lqr", "lqr-dare"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("lqr failed: design: no stabilizing solution"),
        "{stdout}"
    );
}

#[test]
fn model_free_law_on_asymmetric_markov_blocks_fails_alone() {
    let b = "[[1.0, 1.0], [0.0, 1.0]]";
    let (tmp, o, s) = run(&static_plant(
        "asymmetric",
        b,
        b,
        "\n[[run]]\nname = \"mf\"\nkind = \"gradient\"\n\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n",
    ));
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let mf = entry(&s, "mf");
    assert_eq!(mf["status"], "failed");
    assert!(
        mf["message"]
            .as_str()
            .is_some_and(|m| m.contains("symmetric Markov blocks")),
        "{mf}"
    );
    let qp = entry(&s, "qp");
    assert_eq!(qp["status"], "converged", "{qp}");
    history_is_whole(tmp.path(), qp);
}

#[test]
fn no_input_to_output_path_fails_the_config_and_the_next_config_runs() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let zero = static_plant(
        "bzero",
        "[[0.0, 0.0], [0.0, 0.0]]",
        "[[1.0, 0.0], [0.0, 1.0]]",
        ALL_LAWS,
    );
    std::fs::write(tmp.path().join("zero.toml"), zero).expect("write");
    std::fs::write(
        tmp.path().join("good.toml"),
        di("0.8", "[[run]]\nname = \"qp\"\nkind = \"qp\"\n"),
    )
    .expect("write");
    let o = ilc(
        tmp.path(),
        &[
            "run",
            "zero.toml",
            "good.toml",
            "--out",
            "out",
            "--no-plots",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let s: Value = serde_json::from_slice(
        &std::fs::read(tmp.path().join("out/bzero/summary.json")).expect("summary of bzero"),
    )
    .expect("json");
    let why = s["scenario_error"].as_str().unwrap_or("");
    assert!(
        why.contains("zero.toml:") && why.contains("plant.nominal"),
        "{why}"
    );
    assert!(why.contains("the input never reaches the output"), "{why}");
    assert_eq!(s["failed_runs"].as_array().map(Vec::len), Some(6));
    assert!(s["runs"]
        .as_array()
        .is_some_and(|r| r.iter().all(|r| r["status"] == "failed")));
    let good: Value = serde_json::from_slice(
        &std::fs::read(tmp.path().join("out/fault/summary.json")).expect("summary of good"),
    )
    .expect("json");
    assert_eq!(entry(&good, "qp")["status"], "converged");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("bzero: the scenario could not be built"),
        "{stdout}"
    );
}

#[test]
fn infeasible_collocation_fails_the_whole_batch_clearly() {
    let text = format!(
        "{}\n[initial_input]\nkind = \"collocation\"\nu_max = 1e-4\nfinal_state = [0.0, 0.0, 0.0, 0.0]\nwaypoints = [{{ step = 25, position = [-1.0, 1.0] }}]\n\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n\n[[run]]\nname = \"mf\"\nkind = \"gradient\"\n",
        DI.replace("MISMATCH", "0.8")
    );
    let (_tmp, o, s) = run(&text);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let why = s["scenario_error"].as_str().unwrap_or("");
    assert!(why.contains("initial_input: direct collocation"), "{why}");
    assert!(why.contains("infeasible"), "{why}");
    for name in ["qp", "mf"] {
        let r = entry(&s, name);
        assert_eq!(r["status"], "failed");
        assert!(r["message"]
            .as_str()
            .is_some_and(|m| m.contains("infeasible")));
    }
    assert!(String::from_utf8_lossy(&o.stdout).contains("could not be built"));
}

#[test]
fn dense_laws_beyond_the_dense_limit_fail_and_matrix_free_ones_run() {
    let text = DI
        .replace("MISMATCH", "0.8")
        .replace("steps = 50", "steps = 30000")
        .replace("dt = 0.05", "dt = 0.001")
        .replace("max_iterations = 100", "max_iterations = 2");
    let (tmp, o, s) = run(&format!(
        "{text}\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n\n[[run]]\nname = \"pd\"\nkind = \"pd\"\n"
    ));
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let qp = entry(&s, "qp");
    assert_eq!(qp["status"], "failed");
    assert!(
        qp["message"]
            .as_str()
            .is_some_and(|m| m.contains("needs the dense lifted G")),
        "{qp}"
    );
    assert_eq!(entry(&s, "pd")["status"], "max_iterations");
    history_is_whole(tmp.path(), entry(&s, "pd"));
    assert!(s["contraction_error"]
        .as_str()
        .is_some_and(|m| m.contains("dense")));
}
