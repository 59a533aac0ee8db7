//! Killing `ilc run` (SIGKILL or SIGINT) at any moment leaves every run folder either complete
//! or absent; re-running refuses, `--force` replaces, `--resume` completes and keeps what was
//! complete.
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

const CONFIG: &str = r#"name = "kill"

[time]
dt = 0.02
steps = 500

[plant.nominal]
kind = "double_integrator"

[plant.actual]
kind = "double_integrator"
velocity_gain = 0.8

[reference]
kind = "circle"

[stop]
tolerance = 1e-12

[[run]]
name = "pd"
kind = "pd"
max_iterations = 50

[[run]]
name = "mf-short"
kind = "gradient"
max_iterations = 2000

[[run]]
name = "mf-mid"
kind = "gradient"
max_iterations = 10000

[[run]]
name = "mf-long"
kind = "gradient"
max_iterations = 40000
"#;

const RUNS: [&str; 4] = ["pd", "mf-short", "mf-mid", "mf-long"];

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

/// A small pseudo-random delay in [lo, hi) ms (no RNG crate needed).
fn delay(i: u64, lo: u64, hi: u64) -> Duration {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.subsec_nanos() as u64)
        .unwrap_or(0);
    let x = (nanos ^ (i.wrapping_mul(0x9e37_79b9_7f4a_7c15))).wrapping_mul(0x2545_f491_4f6c_dd1d);
    Duration::from_millis(lo + (x >> 11) % (hi - lo))
}

/// Every visible entry of `out` is a complete result; hidden ones are only temporary names.
/// Returns the runs that are complete.
fn check_whole(out: &Path) -> Vec<String> {
    let mut complete = Vec::new();
    let Ok(entries) = std::fs::read_dir(out) else {
        return complete;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if name.starts_with('.') {
            assert!(
                name.contains(".partial-") || name.contains(".tmp-"),
                "only temporary names are hidden: {name}"
            );
            continue;
        }
        if path.is_dir() {
            assert!(RUNS.contains(&name.as_str()), "unexpected folder {name}");
            let rec: Value = serde_json::from_slice(
                &std::fs::read(path.join("run.json"))
                    .unwrap_or_else(|e| panic!("{name}/run.json: {e}")),
            )
            .unwrap_or_else(|e| panic!("{name}/run.json is whole JSON: {e}"));
            let iterations = rec["iterations"].as_u64().unwrap_or(u64::MAX) as usize;
            let hist = std::fs::read_to_string(path.join("history.csv")).unwrap_or_default();
            assert_eq!(
                hist.lines().count(),
                iterations + 2,
                "{name}/history.csv whole"
            );
            for f in [
                "trajectory.csv",
                "u_last.npy",
                "y_last.npy",
                "error_norms.npy",
            ] {
                assert!(path.join(f).is_file(), "{name}/{f}");
            }
            for f in std::fs::read_dir(&path).into_iter().flatten().flatten() {
                let f = f.file_name().to_string_lossy().into_owned();
                assert!(
                    !f.starts_with('.'),
                    "no temporary file in a run folder: {name}/{f}"
                );
            }
            complete.push(name);
        } else {
            assert!(
                ["summary.json", "report.md", "u0.npy", "y_ref.npy"].contains(&name.as_str()),
                "unexpected file {name}"
            );
            if name == "summary.json" {
                let s: Value = serde_json::from_slice(&std::fs::read(&path).unwrap_or_default())
                    .expect("summary.json is whole JSON");
                let n = s["runs"].as_array().map_or(0, Vec::len);
                assert_eq!(n, RUNS.len(), "summary.json lists every run");
                for r in RUNS {
                    assert!(
                        out.join(r).join("run.json").is_file(),
                        "summary ⇒ {r} complete"
                    );
                }
            }
        }
    }
    complete.sort();
    complete
}

#[test]
fn killed_runs_leave_complete_or_absent_folders_and_resume_completes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("kill.toml"), CONFIG).expect("write");
    let out = tmp.path().join("out");
    let bin = env!("CARGO_BIN_EXE_ilc");
    let mut seen_partial = false;
    for (i, signal) in ["KILL", "INT", "KILL", "INT", "KILL"].iter().enumerate() {
        let args: &[&str] = if i == 0 {
            &["run", "kill.toml", "--out", "out", "--no-plots", "--quiet"]
        } else {
            &[
                "run",
                "kill.toml",
                "--out",
                "out",
                "--no-plots",
                "--quiet",
                "--force",
            ]
        };
        let mut child = Command::new(bin)
            .args(args)
            .current_dir(tmp.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn ilc");
        std::thread::sleep(delay(i as u64, 30, 2500));
        if *signal == "KILL" {
            child.kill().ok();
        } else {
            Command::new("kill")
                .args(["-INT", &child.id().to_string()])
                .status()
                .expect("kill -INT");
        }
        child.wait().expect("wait");
        let complete = check_whole(&out);
        seen_partial |= !complete.is_empty() && complete.len() < RUNS.len();
    }
    let _ = seen_partial; // depends on timing; the invariant above is what matters

    // A kill after the first run finished: some runs complete, no summary.
    std::fs::remove_dir_all(&out).ok();
    let mut child = Command::new(bin)
        .args(["run", "kill.toml", "--out", "out", "--no-plots", "--quiet"])
        .current_dir(tmp.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn ilc");
    let started = std::time::Instant::now();
    while !out.join("mf-short").join("run.json").exists()
        && started.elapsed() < Duration::from_secs(120)
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().ok();
    child.wait().expect("wait");
    let before = check_whole(&out);
    assert!(before.contains(&"mf-short".to_string()), "{before:?}");
    let kept = std::fs::read(out.join("mf-short/run.json")).expect("run.json");

    // Re-running into the folder is refused before anything is written.
    let o = ilc(
        tmp.path(),
        &["run", "kill.toml", "--out", "out", "--no-plots"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("pass --force to replace it or --resume"),
        "{}",
        show(&o)
    );
    assert_eq!(
        check_whole(&out),
        before,
        "nothing changed by the refused run"
    );

    // --resume keeps the complete runs and runs the others.
    let o = ilc(
        tmp.path(),
        &["run", "kill.toml", "--out", "out", "--no-plots", "--resume"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", show(&o));
    assert_eq!(check_whole(&out), {
        let mut v: Vec<String> = RUNS.iter().map(|s| s.to_string()).collect();
        v.sort();
        v
    });
    assert_eq!(
        std::fs::read(out.join("mf-short/run.json")).expect("run.json"),
        kept,
        "a complete run is not recomputed"
    );
    let s: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary"))
            .expect("json");
    let resumed: Vec<&str> = s["resumed_runs"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    assert!(resumed.contains(&"mf-short"), "{s}");
    assert!(
        std::fs::read_dir(&out)
            .expect("out")
            .flatten()
            .all(|e| !e.file_name().to_string_lossy().starts_with('.')),
        "no temporary names left after a complete run"
    );
    let history: Vec<Value> = s["runs"]
        .as_array()
        .map(|r| r.iter().map(|r| r["error_norms"].clone()).collect())
        .unwrap_or_default();
    assert_eq!(history.len(), 4);

    // --force replaces the folder whole; nothing is left beside it.
    let o = ilc(
        tmp.path(),
        &[
            "run",
            "kill.toml",
            "--out",
            "out",
            "--no-plots",
            "--force",
            "--quiet",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", show(&o));
    assert_eq!(check_whole(&out).len(), 4);
    let s2: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert!(s2.get("resumed_runs").is_none(), "a fresh folder");
    // The staging folders of the killed --force runs are removed once their process is gone
    // (checked through /proc on Linux), and the replaced folder is not kept.
    let siblings: Vec<String> = std::fs::read_dir(tmp.path())
        .expect("tmp")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".out.") && cfg!(target_os = "linux"))
        .collect();
    assert!(siblings.is_empty(), "{siblings:?}");
}
