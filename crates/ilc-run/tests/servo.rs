//! configs/servo.toml against the figures of IterativeLearningControl2.jl's test suite
//! (docs/servo.md, ../shared/spec/servo-case.md): ‖e‖₂ of the last trial on the actual loop.
mod common;
use common::in_workspace;

#[test]
fn servo_reproduces_the_packages_figures() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("servo");
    let out_s = out.to_string_lossy().into_owned();
    let o = in_workspace(&[
        "run",
        "configs/servo.toml",
        "--out",
        &out_s,
        "--no-plots",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{o:?}");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let runs = v["runs"].as_array().expect("runs");
    // (run, package figure, package tolerance, independent figure of this convention)
    let figures = [
        ("opt", 0.5615131022, 1e-2, 0.561513),
        ("grad", 0.8851911873, 1e-2, 0.885191),
        ("mf", 0.9347317370, 1e-2, 0.934732),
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
    }
}
