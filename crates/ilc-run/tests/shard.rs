//! Sharded sweeps (`ilc sweep --shard I/N`, `--shard env/N`) merged with `ilc merge` give byte
//! for byte the unsharded `sweep.csv` and `sweep.json`, whatever N; merge names missing,
//! truncated, damaged and foreign shards and exits non-zero without writing anything.
mod common;

use common::{arg, assert_exit, ilc_env, in_workspace, read, show, stderr, workspace};
use std::path::Path;
use std::process::Output;

const CONFIG: &str = "configs/mismatch-sweep.toml";
/// The seed mismatch sweep of the issue: 21 points.
const GRID: &str = "plant.actual.velocity_gain=0.2:2.2:0.1";
/// A coarser grid (0.2, 0.7, 1.2, 1.7, 2.2) for the tests of the mechanics: the debug binary
/// takes about half a second a point.
const COARSE: &str = "plant.actual.velocity_gain=0.2:2.2:0.5";
const HEADER: &str =
    "point,plant.actual.velocity_gain,run,status,iterations,final_error,contraction_norm,true_error_ms";

/// `ilc sweep` of the seed mismatch grid into `out`, with `extra` arguments.
fn sweep(out: &Path, grid: &str, extra: &[&str], env: &[(&str, &str)]) -> Output {
    let mut args = vec![
        "sweep",
        CONFIG,
        "--set",
        grid,
        "--out",
        arg(out),
        "--quiet",
        "--no-plots",
    ];
    args.extend_from_slice(extra);
    ilc_env(&workspace(), &args, env)
}

/// The merged `sweep.csv` and `sweep.json` in `merged` are byte for byte those of the
/// unsharded sweep in `full`.
#[track_caller]
fn same_results(merged: &Path, full: &Path, what: &str) {
    for f in ["sweep.csv", "sweep.json"] {
        assert!(
            read(&merged.join(f)) == read(&full.join(f)),
            "{what}: merged {f} differs from the unsharded one"
        );
    }
}

/// Runs all N shards of `grid` with `--shard I/N` into `dir` and merges them.
fn sharded(dir: &Path, grid: &str, n: usize) {
    for i in 0..n {
        assert_exit(&sweep(dir, grid, &["--shard", &format!("{i}/{n}")], &[]), 0);
        assert!(dir.join(format!("shard-{i}-of-{n}.csv")).exists());
    }
    assert!(
        !dir.join("sweep.csv").exists(),
        "shards do not write sweep.csv"
    );
    assert_exit(&in_workspace(&["merge", arg(dir), "--no-plots"]), 0);
}

#[test]
fn three_shards_merged_equal_the_unsharded_sweep_and_qp_converges_exactly_for_0_lt_m_lt_2() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let full = tmp.path().join("full");
    assert_exit(&sweep(&full, GRID, &[], &[]), 0);
    let three = tmp.path().join("three");
    sharded(&three, GRID, 3);
    same_results(&three, &full, "3 shards");
    check_mismatch_grid(&String::from_utf8(read(&three.join("sweep.csv"))).unwrap_or_default());
}

/// The seed's mismatch study: ILC-QP converges exactly where 0 < m < 2, and
/// ‖I − G_a G_n⁻¹‖₂ = |1 − m|.
fn check_mismatch_grid(csv: &str) {
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(HEADER));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 21 * 2, "21 points × 2 runs");
    for (j, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 8, "{r:?}");
        assert_eq!(r[7], "NaN", "no noise: no true_error_ms");
        // Ordered by point, then run (in config order).
        let k = j / 2;
        assert_eq!(r[0], k.to_string());
        assert_eq!(r[2], if j % 2 == 0 { "ilc-qp" } else { "ilc-pd" });
        // The grid is start + k·step, rounded to the step's decimals: 2.0 is exactly 2.0.
        let m: f64 = r[1].parse().unwrap_or(f64::NAN);
        let want: f64 = format!("{:.1}", 0.2 + k as f64 * 0.1)
            .parse()
            .unwrap_or(f64::NAN);
        assert_eq!(
            m.to_bits(),
            want.to_bits(),
            "point {k}: m = {m}, want {want}"
        );
        let contraction: f64 = r[6].parse().unwrap_or(f64::NAN);
        assert!(
            (contraction - (1.0 - m).abs()).abs() <= 1e-6,
            "point {k}: contraction norm {contraction}, want |1 − {m}|"
        );
        if r[2] == "ilc-qp" {
            assert_eq!(
                r[3] == "converged",
                m > 0.0 && m < 2.0,
                "ilc-qp at m = {m}: status {} after {} iterations",
                r[3],
                r[4]
            );
            if m.to_bits() == 1.0f64.to_bits() {
                assert_eq!(r[4], "1", "m = 1: one iteration");
            }
        }
    }
    // m = 2.0 is a grid point and is not converged (|1 − m| = 1: no contraction).
    assert!(
        rows.iter()
            .any(|r| r[1] == "2" && r[2] == "ilc-qp" && r[3] != "converged"),
        "m = 2 present and not converged"
    );
}

#[test]
fn shard_index_from_slurm_or_kubernetes_gives_the_same_shards() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let explicit = tmp.path().join("explicit");
    let env = tmp.path().join("env");
    for (i, var) in [
        (0, "SLURM_ARRAY_TASK_ID"),
        (1, "SLURM_ARRAY_TASK_ID"),
        (2, "JOB_COMPLETION_INDEX"),
    ] {
        assert_exit(
            &sweep(&explicit, COARSE, &["--shard", &format!("{i}/3")], &[]),
            0,
        );
        let index = i.to_string();
        assert_exit(
            &sweep(&env, COARSE, &["--shard", "env/3"], &[(var, &index)]),
            0,
        );
        let name = format!("shard-{i}-of-3.csv");
        assert!(
            read(&env.join(&name)) == read(&explicit.join(&name)),
            "{name} from {var} differs from --shard {i}/3"
        );
    }
    // Slurm's variable wins when both are set.
    let both = tmp.path().join("both");
    assert_exit(
        &sweep(
            &both,
            COARSE,
            &["--shard", "env/3"],
            &[("SLURM_ARRAY_TASK_ID", "2"), ("JOB_COMPLETION_INDEX", "0")],
        ),
        0,
    );
    assert!(both.join("shard-2-of-3.csv").exists());
    // No temp files left behind by the atomic writes.
    let leftovers: Vec<String> = std::fs::read_dir(&env)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with("shard-"))
                .collect()
        })
        .unwrap_or_default();
    assert!(leftovers.is_empty(), "stray files: {leftovers:?}");
}

#[test]
fn results_do_not_depend_on_the_number_of_shards() {
    // 7 shards of a 5-point grid: two of them are empty, and still merge to the same bytes.
    let tmp = tempfile::tempdir().expect("tempdir");
    let full = tmp.path().join("full");
    assert_exit(&sweep(&full, COARSE, &[], &[]), 0);
    for n in [1, 2, 7] {
        let dir = tmp.path().join(format!("n{n}"));
        sharded(&dir, COARSE, n);
        same_results(&dir, &full, &format!("{n} shards"));
    }
    let empty =
        String::from_utf8(read(&tmp.path().join("n7/shard-6-of-7.csv"))).unwrap_or_default();
    assert!(
        empty.starts_with(HEADER) && empty.contains("complete: points=0 rows=0 grid=5"),
        "{empty}"
    );
}

fn merge_fails(dir: &Path) -> String {
    let o = in_workspace(&["merge", arg(dir), "--no-plots"]);
    assert_ne!(o.status.code(), Some(0), "{}", show(&o));
    assert!(
        !dir.join("sweep.csv").exists(),
        "nothing written on failure"
    );
    assert!(
        !dir.join("sweep.json").exists(),
        "nothing written on failure"
    );
    stderr(&o)
}

#[test]
fn merge_names_missing_and_truncated_shards() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("broken");
    for i in [0, 2] {
        assert_exit(
            &sweep(&dir, COARSE, &["--shard", &format!("{i}/3")], &[]),
            0,
        );
    }
    let two = dir.join("shard-2-of-3.csv");
    let bytes = read(&two);
    // Cut in the middle: the completeness marker is gone.
    std::fs::write(&two, &bytes[..bytes.len() / 2]).expect("truncate");
    let err = merge_fails(&dir);
    assert!(
        err.contains("missing 1 of 3 shards: shard-1-of-3.csv"),
        "{err}"
    );
    assert!(
        err.contains("shard-2-of-3.csv: truncated"),
        "truncated shard named: {err}"
    );
    assert!(
        !err.contains("shard-0-of-3.csv"),
        "the good shard is not blamed: {err}"
    );

    // Cut exactly at a line end: only part of the marker line is left.
    let at = bytes.len() - 1 - 10;
    std::fs::write(&two, &bytes[..at]).expect("truncate");
    assert!(merge_fails(&dir).contains("shard-2-of-3.csv: truncated"));

    // A row lost, the marker intact: the row count does not match.
    let text = String::from_utf8(bytes).unwrap_or_default();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.remove(1);
    std::fs::write(&two, lines.join("\n") + "\n").expect("damage");
    let err = merge_fails(&dir);
    assert!(
        err.contains("shard-2-of-3.csv") && err.contains("marker says"),
        "{err}"
    );

    // Re-running the missing and the damaged shard repairs the folder.
    for i in [1, 2] {
        assert_exit(
            &sweep(&dir, COARSE, &["--shard", &format!("{i}/3")], &[]),
            0,
        );
    }
    assert_exit(&in_workspace(&["merge", arg(&dir), "--no-plots"]), 0);
}

#[test]
fn merge_rejects_shards_of_another_sweep_or_another_n() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("mixed");
    assert_exit(&sweep(&dir, COARSE, &["--shard", "0/2"], &[]), 0);
    // Shard 1 of a different grid.
    assert_exit(
        &sweep(
            &dir,
            "plant.actual.velocity_gain=0.2:2.2:0.4",
            &["--shard", "1/2"],
            &[],
        ),
        0,
    );
    let err = merge_fails(&dir);
    assert!(
        err.contains("shard-1-of-2.csv: from another sweep"),
        "{err}"
    );
    assert_exit(&sweep(&dir, COARSE, &["--shard", "1/2"], &[]), 0);
    // A stale shard of a 3-way run in the same folder.
    assert_exit(&sweep(&dir, COARSE, &["--shard", "0/3"], &[]), 0);
    let err = merge_fails(&dir);
    assert!(err.contains("N = 2 (2 files), N = 3 (1 files)"), "{err}");
    std::fs::remove_file(dir.join("shard-0-of-3.csv")).expect("rm");
    assert_exit(&in_workspace(&["merge", arg(&dir), "--no-plots"]), 0);
}

#[test]
fn shard_from_the_environment_needs_a_valid_index() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("env");
    let o = sweep(&dir, COARSE, &["--shard", "env/3"], &[]);
    assert_exit(&o, 2);
    let err = stderr(&o);
    assert!(
        err.contains("SLURM_ARRAY_TASK_ID") && err.contains("JOB_COMPLETION_INDEX"),
        "{err}"
    );
    // A 1-based array (--array=1-3) overshoots.
    let o = sweep(
        &dir,
        COARSE,
        &["--shard", "env/3"],
        &[("SLURM_ARRAY_TASK_ID", "3")],
    );
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("--array=0-2"));
    for bad in ["3/3", "1/0", "a/3", "1"] {
        let o = sweep(&dir, COARSE, &["--shard", bad], &[]);
        assert_eq!(o.status.code(), Some(2), "--shard {bad}: {}", show(&o));
    }
    assert!(!dir.exists(), "nothing written for invalid input");
}

#[test]
fn a_failed_point_is_recorded_and_merges_like_the_unsharded_sweep() {
    // A nominal gain of 0 makes the lifted nominal model singular: that point fails to build
    // (no rows, exit 1), the others run.
    let grid = "plant.nominal.velocity_gain=0,1,2";
    let tmp = tempfile::tempdir().expect("tempdir");
    let full = tmp.path().join("full");
    assert_eq!(sweep(&full, grid, &[], &[]).status.code(), Some(1));
    let dir = tmp.path().join("sharded");
    assert_eq!(
        sweep(&dir, grid, &["--shard", "0/2"], &[]).status.code(),
        Some(1)
    );
    assert_exit(&sweep(&dir, grid, &["--shard", "1/2"], &[]), 0);
    let marker = String::from_utf8(read(&dir.join("shard-0-of-2.csv"))).unwrap_or_default();
    assert!(marker.contains("points=1 rows=2 grid=3") && marker.contains("failed=0"));
    let o = in_workspace(&["merge", arg(&dir), "--no-plots"]);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    assert!(stderr(&o).contains("[0]"), "{}", show(&o));
    same_results(&dir, &full, "2 shards, a failed point");
}
