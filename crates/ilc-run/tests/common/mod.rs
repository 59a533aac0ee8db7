//! Helpers shared by the integration tests of the `ilc` binary: running it, temporary folders
//! holding a config, reading the files it writes, and picking runs out of `summary.json`.
//!
//! Every test file declares `mod common;` and uses the subset it needs.
#![allow(dead_code)]

pub mod machine;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The environment variables `--shard env/N` reads; cleared for every run of the binary so
/// that a test run inside a Slurm array or a Kubernetes indexed job is not affected.
const SHARD_VARS: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// The workspace root (where `configs/` is).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The sorted `configs/*.toml` of the workspace (at least four).
pub fn config_files() -> Vec<PathBuf> {
    let dir = workspace().join("configs");
    let mut configs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("configs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    configs.sort();
    assert!(configs.len() >= 4, "{configs:?}");
    configs
}

/// The `ilc` binary with `args`, run in `dir`, with the shard variables cleared.
pub fn command(dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ilc"));
    c.args(args).current_dir(dir);
    for v in SHARD_VARS {
        c.env_remove(v);
    }
    c
}

/// Runs `ilc args` in `dir` to the end.
pub fn ilc(dir: &Path, args: &[&str]) -> Output {
    ilc_env(dir, args, &[])
}

/// Runs `ilc args` in the workspace to the end.
pub fn in_workspace(args: &[&str]) -> Output {
    ilc(&workspace(), args)
}

/// Runs `ilc args` in `dir` to the end with the variables `env` set.
pub fn ilc_env(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = command(dir, args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("the ilc binary runs")
}

/// Starts `ilc args` in `dir` in the background, its output discarded.
pub fn spawn(dir: &Path, args: &[&str]) -> Child {
    command(dir, args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn ilc")
}

/// Exit status, stdout and stderr of a finished run, for assertion messages.
pub fn show(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Asserts that the run exited with `code`, showing its output otherwise.
#[track_caller]
pub fn assert_exit(o: &Output, code: i32) {
    assert_eq!(o.status.code(), Some(code), "{}", show(o));
}

/// The stderr of a finished run as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The stdout of a finished run as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Asserts that `text` (a run's stdout or stderr) contains `needle`, showing it otherwise.
#[track_caller]
pub fn assert_contains(text: &str, needle: &str) {
    assert!(text.contains(needle), "{needle:?} not in:\n{text}");
}

/// `path` as a command-line argument.
pub fn arg(path: &Path) -> &str {
    path.to_str().unwrap_or("")
}

/// A temporary folder holding `files` (name, contents).
pub fn folder_with(files: &[(&str, &str)]) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().expect("tempdir");
    for (name, text) in files {
        std::fs::write(tmp.path().join(name), text).unwrap_or_else(|e| panic!("write {name}: {e}"));
    }
    tmp
}

/// The bytes of `path`; a missing file fails the test.
#[track_caller]
pub fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The JSON document in `path`, if it is there and whole.
pub fn try_read_json(path: &Path) -> Option<Value> {
    let bytes = std::fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// The JSON document in `path`; a missing or damaged file fails the test.
#[track_caller]
pub fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&read(path))
        .unwrap_or_else(|e| panic!("{} is whole JSON: {e}", path.display()))
}

/// The entry of run `name` in a `summary.json`.
#[track_caller]
pub fn run_named<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["runs"]
        .as_array()
        .and_then(|runs| runs.iter().find(|r| r["name"] == name))
        .unwrap_or_else(|| panic!("run {name} in {summary}"))
}

/// The strings of a JSON array such as `failed_runs` (none if it is not an array).
pub fn strings(v: &Value) -> Vec<&str> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default()
}
