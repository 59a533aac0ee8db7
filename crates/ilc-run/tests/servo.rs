//! configs/servo.toml against the figures of IterativeLearningControl2.jl's test suite
//! (docs/servo.md, ../shared/spec/servo-case.md): ‖e‖₂ of the last trial on the actual loop.
mod common;
use common::in_workspace;
use std::path::PathBuf;

/// `ilc run CONFIG` into a temporary folder: (the folder's guard, the output, summary.json).
fn run(config: &str) -> (tempfile::TempDir, PathBuf, serde_json::Value) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let out_s = out.to_string_lossy().into_owned();
    let o = in_workspace(&["run", config, "--out", &out_s, "--no-plots", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{o:?}");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v = serde_json::from_str(&text).expect("json");
    (tmp, out, v)
}

#[test]
fn servo_reproduces_the_packages_figures() {
    let (_tmp, _, v) = run("configs/servo.toml");
    let runs = v["runs"].as_array().expect("runs");
    // (run, package figure, package tolerance, independent figure of this convention)
    let figures = [
        ("opt", 0.5615131022, 1e-2, 0.561513),
        ("grad", 0.8851911873, 1e-2, 0.885191),
        ("mf", 0.9347317370, 1e-2, 0.934732),
        ("h-ref", 0.6358364794, 1e-2, 0.640537),
        ("h-in", 1.4163929798, 1e-2, 1.410678),
    ];
    // The spec's per-trial figures of the two heuristic cases (4 decimals).
    let histories = [
        ("h-ref", [2.6334, 1.4956, 0.9749, 0.7450, 0.6405]),
        ("h-in", [2.6334, 1.7990, 1.5204, 1.4370, 1.4107]),
    ];
    for (name, package, tol, independent) in figures {
        let r = runs
            .iter()
            .find(|r| r["name"] == name)
            .unwrap_or_else(|| panic!("run {name}"));
        let e: Vec<f64> = r["error_norms"]
            .as_array()
            .expect("error_norms")
            .iter()
            .filter_map(serde_json::Value::as_f64)
            .collect();
        assert!(
            (e[0] - 2.633374).abs() < 1e-6,
            "{name}: feedback alone {}",
            e[0]
        );
        let last = *e.last().expect("a trial");
        assert!((last - package).abs() < tol, "{name}: {last} vs {package}");
        assert!(
            (last - independent).abs() < 1e-6,
            "{name}: {last} vs {independent}"
        );
        assert!(
            e.windows(2).all(|w| w[1] < w[0]),
            "{name}: not strictly decreasing: {e:?}"
        );
        if let Some((_, h)) = histories.iter().find(|(n, _)| *n == name) {
            assert_eq!(e.len(), h.len(), "{name}: trials");
            for (k, (got, want)) in e.iter().zip(h).enumerate() {
                assert!(
                    (got - want).abs() < 5e-5,
                    "{name}: trial {k}: {got} vs {want}"
                );
            }
        }
    }
    // G_u of the PI loop has the integrator's zero at z = 1: inverting it is warned about.
    let warnings = v["warnings"].as_array().expect("warnings");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    let w = warnings[0].as_str().unwrap_or("");
    assert!(
        w.contains("h-in") && w.contains("on the unit circle at z = 1.000000"),
        "{w}"
    );
}

/// The f64 data of a `.npy` file written by `ilc run`.
fn npy_f64(path: &std::path::Path) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    npyz::NpyFile::new(&bytes[..])
        .and_then(|f| f.into_vec::<f64>())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The package's constrained case: the model as the machine, square reference, |a| ≤ 25 and
/// |G_r r + T a| ≤ 1.1, Q = 1000, R = 0.001, α = 1, four updates.
#[test]
fn servo_constrained_case_reproduces_the_package_and_keeps_both_bounds() {
    let (_tmp, out, v) = run("configs/servo-constrained.toml");
    let con = &v["runs"][0];
    let e: Vec<f64> = con["error_norms"]
        .as_array()
        .expect("error_norms")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    // The spec's independent figures (clarabel at tight tolerances), 4 decimals per trial.
    let want = [7.2116, 4.9252, 4.5399, 4.4699, 4.4544];
    assert_eq!(e.len(), want.len(), "{e:?}");
    for (k, (got, w)) in e.iter().zip(want).enumerate() {
        assert!((got - w).abs() < 5e-5, "trial {k}: {got} vs {w}");
    }
    let last = e[4];
    assert!((last - 4.454408).abs() < 1e-6, "{last}");
    assert!((last - 4.4544077312).abs() < 1e-1, "package: {last}");
    assert!(e.windows(2).all(|w| w[1] < w[0]), "{e:?}");
    for q in con["qp_solves"].as_array().expect("qp_solves") {
        assert_eq!(q["status"], "solved", "{q}");
    }
    let a = npy_f64(&out.join("con/u_last.npy"));
    let y = npy_f64(&out.join("con/y_last.npy"));
    assert_eq!((a.len(), y.len()), (471, 471));
    let max = |v: &[f64]| v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    // The bounds hold to the solver's tolerance (the package's OSQP breaks them by ~1e-2);
    // both are active: the square's jumps need the full 25 and push y to 1.1.
    assert!(
        max(&a) <= 25.0 + 1e-6 && max(&a) > 24.9,
        "max |a| = {}",
        max(&a)
    );
    assert!(max(&y) <= 1.1 + 1e-6, "max |y| = {}", max(&y));
}
