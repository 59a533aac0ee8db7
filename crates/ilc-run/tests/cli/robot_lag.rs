//! configs/robot-lag.toml against the independent figures of ../shared/spec/real-machines.md §1
//! (numpy/scipy): the actual robot's Markov parameters, ‖e₀‖, the seed's ILC-QP diverging after
//! a good start, and norm-optimal ILC's errors and input.
use super::guard::{errors, plain_robot_lag};
use crate::common::{in_workspace, run_named, workspace};
use ilc_run::batch::build_scenario;

fn close(what: &str, found: f64, expected: f64, tol: f64) {
    assert!(
        (found - expected).abs() <= tol,
        "{what}: {found} vs the spec's {expected} (tolerance {tol})"
    );
}

#[test]
fn the_actual_robots_markov_parameters_are_the_specs() {
    let loaded =
        ilc_run::schema::load(&workspace().join("configs/robot-lag.toml")).expect("config");
    let scenario = build_scenario(&loaded).expect("scenario");
    assert_eq!(scenario.actual_model.n_states(), 6, "p, v, f per axis");
    assert_eq!(scenario.nominal_model.n_states(), 4);
    let spec = [
        4.926479319673e-4,
        2.212604460308e-3,
        4.164985316059e-3,
        6.122012940690e-3,
        8.065105207288e-3,
        9.992850879377e-3,
    ];
    // h_0 = D = 0, then h_k = C Aᵈ^(k−1) Bᵈ.
    let h = scenario.actual_model.markov_parameters(7).expect("markov");
    assert!(h[0].norm_max() < 1e-300, "D = 0");
    for (k, (h, s)) in h[1..].iter().zip(spec).enumerate() {
        for axis in 0..2 {
            let v = h[(axis, axis)];
            assert!(
                ((v - s) / s).abs() < 1e-10,
                "H_{} axis {axis}: {v:e} vs {s:e}",
                k + 1
            );
            assert!(h[(axis, 1 - axis)].abs() < 1e-300, "the axes are decoupled");
        }
    }
}

#[test]
fn robot_lag_reproduces_the_specs_figures() {
    // `ilc run configs/robot-lag.toml --no-plots --quiet` (exit 0), shared with the guard's tests.
    let v = plain_robot_lag();
    close(
        "‖e₀‖",
        v["initial_input"]["error_actual"]
            .as_f64()
            .unwrap_or(f64::NAN),
        10.982385,
        1e-6,
    );

    let qp = errors(run_named(v, "ilc-qp"));
    for (k, s) in [10.982385, 6.032246, 3.890902, 73.27883, 1774.029, 34047.76]
        .into_iter()
        .enumerate()
    {
        close(&format!("ILC-QP ‖e_{k}‖"), qp[k], s, 1e-6 * s.max(1.0));
    }
    assert_eq!(run_named(v, "ilc-qp")["status"], "diverged");

    // u_50 is the input of the 50th update's trial; the spec's "max|u₅₀|" (25.64, 15.98) is
    // the input that update 51 computes from e_50: max|u₅₁| = 25.638812, 15.978242 in numpy.
    for (name, e1, e10, e50, u50) in [
        (
            "norm-opt-1e-4",
            Some(6.031183),
            0.032832,
            0.021457,
            25.541600,
        ),
        ("norm-opt-1e-3", None, 0.063489, 0.038415, 15.907247),
    ] {
        let run = run_named(v, name);
        let e = errors(run);
        assert_eq!(e.len(), 51, "{name}: 50 updates");
        if let Some(e1) = e1 {
            close(&format!("{name} ‖e₁‖"), e[1], e1, 1e-6);
        }
        close(&format!("{name} ‖e₁₀‖"), e[10], e10, 1e-6);
        close(&format!("{name} ‖e₅₀‖"), e[50], e50, 1e-6);
        let max_u = run["max_abs_input"]
            .as_array()
            .expect("per channel")
            .iter()
            .filter_map(serde_json::Value::as_f64)
            .fold(0.0, f64::max);
        close(&format!("{name} max|u₅₀|"), max_u, u50, 1e-5);
    }
}

/// Beyond the dense size the certificate is matrix-free (Lanczos), each model lifted from rest
/// in its own states (the actual robot has 6, the nominal model 4): no certificate either.
#[test]
fn robot_lag_is_not_certified_at_any_size() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(workspace().join("configs/robot-lag.toml")).expect("read");
    // Without the set: its verdicts are tested in tests/certificates.rs.
    let text = text
        .split("[uncertainty]")
        .next()
        .unwrap_or_default()
        .to_string();
    for steps in ["200", "400"] {
        let path = tmp.path().join(format!("robot-lag-{steps}.toml"));
        std::fs::write(
            &path,
            text.replace("steps = 200", &format!("steps = {steps}")),
        )
        .expect("write");
        let o = in_workspace(&["check", &path.to_string_lossy()]);
        assert_eq!(o.status.code(), Some(0), "{o:?}");
        let text = String::from_utf8_lossy(&o.stdout);
        let qp = text
            .lines()
            .find(|l| l.starts_with("  ilc-qp (qp): ‖M‖₂ ∈ ["))
            .unwrap_or_else(|| panic!("N = {steps}: no qp line in {text}"));
        assert!(qp.contains("not < 1: no certificate"), "N = {steps}: {qp}");
        assert!(!text.contains("certified for qp"), "N = {steps}: {text}");
    }
}
