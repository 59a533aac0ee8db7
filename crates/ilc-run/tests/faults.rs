//! Numerical trouble through the binary: every case ends as a clear status or error in
//! `summary.json` and on stdout, never a panic or a hang, and the other runs go on.
mod common;

use common::{
    assert_contains, assert_exit, folder_with, ilc, read_json, run_named, show, stdout, strings,
    try_read_json,
};
use serde_json::Value;
use std::path::Path;
use std::process::Output;

/// Writes `config` as `c.toml` in a temp dir, runs it into `out/` and checks the exit code
/// (0: every run completed, 1: some failed).
fn run(config: &str, code: i32) -> (tempfile::TempDir, Output, Value) {
    let tmp = folder_with(&[("c.toml", config)]);
    let o = ilc(tmp.path(), &["run", "c.toml", "--out", "out", "--no-plots"]);
    assert_exit(&o, code);
    assert!(!common::stderr(&o).contains("panicked"), "{}", show(&o));
    let summary = try_read_json(&tmp.path().join("out/summary.json")).unwrap_or(Value::Null);
    assert!(summary.is_object(), "summary.json written: {}", show(&o));
    (tmp, o, summary)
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

/// The run ended with `status` and a message containing `message`.
#[track_caller]
fn ends(run: &Value, status: &str, message: &str) {
    assert_eq!(run["status"], status, "{run}");
    assert!(
        run["message"].as_str().is_some_and(|m| m.contains(message)),
        "{run}"
    );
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
    let (tmp, o, s) = run(
        &di(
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
kind = "filter"
max_iterations = 30
"#,
        ),
        0,
    );
    for name in ["qp", "qp-clarabel"] {
        let r = run_named(&s, name);
        assert_eq!(r["status"], "max_iterations", "{r}");
        assert_eq!(r["iterations"], 30);
        history_is_whole(tmp.path(), r);
    }
    let stall = run_named(&s, "qp-stall");
    ends(stall, "stalled", "no progress in the last 5 iterations");
    history_is_whole(tmp.path(), stall);
    history_is_whole(tmp.path(), run_named(&s, "pd"));
    let stdout = stdout(&o);
    assert_contains(&stdout, "max_iterations");
    assert_contains(&stdout, "stalled");
    assert_contains(&stdout, "qp-stall stalled: no progress");
}

#[test]
fn growth_past_the_factor_is_diverged_with_history() {
    // |1 − m| = 1.5: ‖e‖₂ passes 1e8 · ‖e₀‖₂ after ~46 iterations.
    let (tmp, o, s) = run(&di("2.5", "[[run]]\nname = \"qp\"\nkind = \"qp\"\n"), 0);
    let r = run_named(&s, "qp");
    ends(r, "diverged", "exceeds");
    history_is_whole(tmp.path(), r);
    assert_contains(&stdout(&o), "qp diverged");
}

#[test]
fn non_finite_errors_are_diverged_with_history() {
    // ×1e6 per iteration and a factor too large to fire: the error overflows to inf.
    let (tmp, _, s) = run(&di(
        "1e6",
        "[[run]]\nname = \"qp\"\nkind = \"qp\"\ndivergence_factor = 1e300\nmax_iterations = 500\n\n[[run]]\nname = \"lqr\"\nkind = \"lqr\"\ndivergence_factor = 1e300\nmax_iterations = 500\n",
    ), 0);
    for name in ["qp", "lqr"] {
        let r = run_named(&s, name);
        ends(r, "diverged", "non-finite");
        history_is_whole(tmp.path(), r);
        let it = r["iterations"].as_u64().unwrap_or(0);
        assert!(it > 0 && it < 500, "{r}");
    }
}

#[test]
fn iteration_cap_is_a_status() {
    let (tmp, _, s) = run(
        &di(
            "0.8",
            "[[run]]\nname = \"lqr\"\nkind = \"lqr\"\nmax_iterations = 3\n",
        ),
        0,
    );
    let r = run_named(&s, "lqr");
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
    let (tmp, o, s) = run(
        &static_plant(
            "singular",
            "[[1.0, 0.0], [0.0, 0.0]]",
            "[[1.0, 0.0], [0.0, 1.0]]",
            ALL_LAWS,
        ),
        1,
    );
    for (name, message) in [
        ("qp-lu", "G_nominal is not invertible"),
        // The per-iteration QP of solver = "qp" has no solution: failed, with its history.
        ("qp-clarabel", "did not solve"),
        // ILC-LQR: the Riccati equation has no stabilizing solution.
        ("lqr", "no stabilizing solution"),
        ("lqr-dare", "stabilizing"),
    ] {
        ends(run_named(&s, name), "failed", message);
    }
    history_is_whole(tmp.path(), run_named(&s, "qp-clarabel"));
    // The solver's verdict is kept, not flattened into the message.
    let qp = run_named(&s, "qp-clarabel");
    assert!(
        qp["qp_status"].as_str().is_some_and(|q| !q.is_empty()) && qp["failed_stage"] == "trial",
        "{qp}"
    );
    // The other runs went on.
    assert_ne!(run_named(&s, "mf")["status"], "failed");
    assert_eq!(run_named(&s, "mpc")["status"], "no_learning");
    history_is_whole(tmp.path(), run_named(&s, "mf"));
    assert_eq!(
        strings(&s["failed_runs"]),
        ["qp-lu", "qp-clarabel", "lqr", "lqr-dare"]
    );
    assert_contains(&stdout(&o), "lqr failed: design: no stabilizing solution");
}

#[test]
fn model_free_law_on_asymmetric_markov_blocks_fails_alone() {
    let b = "[[1.0, 1.0], [0.0, 1.0]]";
    let (tmp, _, s) = run(&static_plant(
        "asymmetric",
        b,
        b,
        "\n[[run]]\nname = \"mf\"\nkind = \"gradient\"\n\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n",
    ), 1);
    let mf = run_named(&s, "mf");
    ends(mf, "failed", "symmetric Markov blocks");
    let qp = run_named(&s, "qp");
    assert_eq!(qp["status"], "converged", "{qp}");
    history_is_whole(tmp.path(), qp);
}

#[test]
fn no_input_to_output_path_fails_the_config_and_the_next_config_runs() {
    let zero = static_plant(
        "bzero",
        "[[0.0, 0.0], [0.0, 0.0]]",
        "[[1.0, 0.0], [0.0, 1.0]]",
        ALL_LAWS,
    );
    let good = di("0.8", "[[run]]\nname = \"qp\"\nkind = \"qp\"\n");
    let tmp = folder_with(&[("zero.toml", &zero), ("good.toml", &good)]);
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
    assert_exit(&o, 1);
    let s = read_json(&tmp.path().join("out/bzero/summary.json"));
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
    let good = read_json(&tmp.path().join("out/fault/summary.json"));
    assert_eq!(run_named(&good, "qp")["status"], "converged");
    assert_contains(&stdout(&o), "bzero: the scenario could not be built");
}

#[test]
fn infeasible_collocation_fails_the_whole_batch_clearly() {
    let text = format!(
        "{}\n[initial_input]\nkind = \"collocation\"\nu_max = 1e-4\nfinal_state = [0.0, 0.0, 0.0, 0.0]\nwaypoints = [{{ step = 25, position = [-1.0, 1.0] }}]\n\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n\n[[run]]\nname = \"mf\"\nkind = \"gradient\"\n",
        DI.replace("MISMATCH", "0.8")
    );
    let (_tmp, o, s) = run(&text, 1);
    let why = s["scenario_error"].as_str().unwrap_or("");
    assert!(why.contains("initial_input: direct collocation"), "{why}");
    assert!(why.contains("infeasible"), "{why}");
    for name in ["qp", "mf"] {
        let r = run_named(&s, name);
        ends(r, "failed", "infeasible");
    }
    assert_contains(&stdout(&o), "could not be built");
}

#[test]
fn dense_laws_beyond_the_dense_limit_fail_and_matrix_free_ones_run() {
    let text = DI
        .replace("MISMATCH", "0.8")
        .replace("steps = 50", "steps = 30000")
        .replace("dt = 0.05", "dt = 0.001")
        .replace("max_iterations = 100", "max_iterations = 2");
    let (tmp, _, s) = run(
        &format!(
        "{text}\n[[run]]\nname = \"qp-lu\"\nkind = \"qp\"\nsolver = \"lu\"\n\n[[run]]\nname = \"qp\"\nkind = \"qp\"\n\n[[run]]\nname = \"pd\"\nkind = \"filter\"\n"
    ),
        1,
    );
    ends(run_named(&s, "qp-lu"), "failed", "needs the dense lifted G");
    // Without `solver`, ILC-QP takes the matrix-free recursion and runs at any N.
    let qp = run_named(&s, "qp");
    assert_eq!(qp["solver"], "recursion", "{qp}");
    assert_eq!(qp["status"], "max_iterations", "{qp}");
    assert_eq!(run_named(&s, "pd")["status"], "max_iterations");
    history_is_whole(tmp.path(), run_named(&s, "pd"));
    // The certificate is matrix-free too: Lanczos on G, G⁻¹ and I − G_a G_n⁻¹.
    let c = &s["contraction"];
    assert_eq!(c["accuracy"]["method"], "lanczos", "{c}");
    assert_eq!(c["accuracy"]["converged"], true, "{c}");
    // G_a = 0.8·G_n up to the round-off of the two discretizations, which cond(G) ≈ 4e13 at
    // N = 30000 amplifies to ~5e-6 in the norm (the dense value at N = 1000 is 0.2 + 1.3e-8).
    let norm = c["norm"].as_f64().expect("norm");
    assert!((norm - 0.2).abs() < 1e-4, "{c}");
    assert!(
        (c["spectral_radius"].as_f64().expect("rho") - 0.2).abs() < 1e-9,
        "{c}"
    );
}
