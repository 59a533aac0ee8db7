//! Sweeps: a grid of overrides applied to the parsed `toml::Value` tree before validation,
//! so any numeric key can be swept. Points run in parallel; rows are ordered by point, then
//! run. A point belongs to shard I of N when point mod N = I, so `--shard I/N` runs can be
//! spread over machines (e.g. a Slurm array) and put together with `ilc merge`.
//!
//! A point's result depends only on the config and the point's values (nothing is random,
//! and each point runs sequentially), never on N or on which machine ran it; numbers are
//! written with Rust's shortest round-trip formatting. So the merged `sweep.csv` and
//! `sweep.json` are byte for byte those of the unsharded sweep.
//!
//! A shard file is `sweep.csv`'s rows for its points followed by one completeness marker
//! line (`# ilc-shard I/N complete: points=… rows=… grid=… fingerprint=…`), written
//! atomically; `ilc merge` rejects missing, truncated, foreign (other fingerprint) and mixed-N
//! shards, naming each.
use crate::cli::{load_with_overrides, InputError};
use crate::config::{self, range_values, SweepAxis};
use crate::execute::{run_one, RunResult};
use crate::output::{render, write_atomic};
use crate::scenario::Scenario;
use crate::source::{KeyPath, Segment};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// A `--set` value: an integer, a float, a boolean or a string.
pub fn parse_scalar(text: &str) -> toml::Value {
    if let Ok(i) = text.parse::<i64>() {
        return toml::Value::Integer(i);
    }
    if let Ok(f) = text.parse::<f64>() {
        return toml::Value::Float(f);
    }
    match text {
        "true" => toml::Value::Boolean(true),
        "false" => toml::Value::Boolean(false),
        _ => toml::Value::String(text.trim_matches('"').to_string()),
    }
}

/// A swept number as a TOML value (integral values become integers, so integer keys such as
/// `time.steps` can be swept too).
pub fn number_value(v: f64) -> toml::Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 {
        toml::Value::Integer(v as i64)
    } else {
        toml::Value::Float(v)
    }
}

/// Sets `key` (e.g. `plant.actual.velocity_gain`, `run[1].q`, `run[ilc-lqr].q`) in the tree.
/// The parent must exist; the key itself may be new (validation rejects unknown keys).
///
/// # Errors
/// A message when the path does not lead to a table.
pub fn set_key(tree: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let path = parse_path(key, tree)?;
    let (last, parents) = path.0.split_last().ok_or_else(|| "empty key".to_string())?;
    let mut root = toml::Value::Table(std::mem::take(tree));
    let result = set_in(&mut root, parents, last, value, key);
    if let toml::Value::Table(t) = root {
        *tree = t;
    }
    result
}

fn set_in(
    root: &mut toml::Value,
    parents: &[Segment],
    last: &Segment,
    value: toml::Value,
    key: &str,
) -> Result<(), String> {
    let mut node = root;
    for seg in parents {
        node = match seg {
            Segment::Key(k) => node
                .as_table_mut()
                .and_then(|t| t.get_mut(k))
                .ok_or_else(|| format!("no table `{k}` in the config"))?,
            Segment::Index(i) => node
                .as_array_mut()
                .and_then(|a| a.get_mut(*i))
                .ok_or_else(|| format!("no entry [{i}]"))?,
        };
    }
    match last {
        Segment::Key(k) => {
            let t = node
                .as_table_mut()
                .ok_or_else(|| format!("`{key}`: parent is not a table"))?;
            t.insert(k.clone(), value);
        }
        Segment::Index(i) => {
            let a = node
                .as_array_mut()
                .ok_or_else(|| format!("`{key}`: parent is not an array"))?;
            let slot = a.get_mut(*i).ok_or_else(|| format!("no entry [{i}]"))?;
            *slot = value;
        }
    }
    Ok(())
}

/// Parses a key path, resolving `run[NAME]` to the index of the run with that name.
fn parse_path(key: &str, tree: &toml::Table) -> Result<KeyPath, String> {
    // `run[ilc-lqr]` → `run[2]`
    let mut text = key.to_string();
    if let (Some(open), Some(close)) = (text.find('['), text.find(']')) {
        let inner = &text[open + 1..close];
        if inner.parse::<usize>().is_err() {
            let table = &text[..open];
            let idx = tree
                .get(table)
                .and_then(|v| v.as_array())
                .and_then(|a| {
                    a.iter()
                        .position(|r| r.get("name").and_then(|n| n.as_str()) == Some(inner))
                })
                .ok_or_else(|| format!("no `[[{table}]]` named {inner:?}"))?;
            text = format!("{table}[{idx}]{}", &text[close + 1..]);
        }
    }
    KeyPath::parse(&text).ok_or_else(|| format!("not a key path: {key:?}"))
}

/// Values of `from:to:step` or `v1,v2,...`.
///
/// # Errors
/// A message for malformed numbers or ranges.
pub fn parse_values(text: &str) -> Result<Vec<f64>, String> {
    let num = |s: &str| -> Result<f64, String> {
        s.trim()
            .parse::<f64>()
            .map_err(|_| format!("not a number: {s:?}"))
    };
    if text.contains(':') {
        let parts: Vec<&str> = text.split(':').collect();
        if parts.len() != 3 {
            return Err(format!("expected from:to:step, got {text:?}"));
        }
        return range_values(num(parts[0])?, num(parts[1])?, num(parts[2])?);
    }
    let values: Vec<f64> = text.split(',').map(num).collect::<Result<_, _>>()?;
    if values.iter().any(|v| !v.is_finite()) {
        return Err("values must be finite".into());
    }
    Ok(values)
}

/// One row of `sweep.csv`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SweepRow {
    /// Grid point (0-based).
    pub point: usize,
    /// Value of each swept key, in axis order.
    pub values: Vec<f64>,
    /// Run name.
    pub run: String,
    /// Run status.
    pub status: String,
    /// Iterations.
    pub iterations: usize,
    /// Final ‖e‖₂.
    pub final_error: f64,
    /// ‖I − G_a G_n⁻¹‖₂ at this point (NaN if not computable).
    pub contraction_norm: f64,
}

/// The grid: all combinations of the axes, the last axis varying fastest.
pub fn grid(axes: &[SweepAxis]) -> Vec<Vec<f64>> {
    let mut points: Vec<Vec<f64>> = vec![Vec::new()];
    for axis in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(*v);
                    q
                })
            })
            .collect();
    }
    points
}

/// The variables `--shard env/N` reads the shard index from, in order: Slurm job arrays,
/// then Kubernetes indexed jobs.
pub const SHARD_ENV: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// Parses `--shard I/N` (0-based I) or `--shard env/N` (I from the first of [`SHARD_ENV`]
/// that `env` knows).
///
/// # Errors
/// A message for a malformed spec, an unset variable, or I ≥ N.
pub fn parse_shard(
    text: &str,
    env: impl Fn(&str) -> Option<String>,
) -> Result<(usize, usize), String> {
    let (i, n) = text
        .split_once('/')
        .ok_or_else(|| format!("--shard {text}: expected I/N or env/N"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("--shard {text}: N must be a positive integer"))?;
    if n == 0 {
        return Err(format!("--shard {text}: N must be at least 1"));
    }
    let (i, what) = if i.trim() == "env" {
        let (var, value) = SHARD_ENV
            .iter()
            .find_map(|v| env(v).filter(|s| !s.trim().is_empty()).map(|s| (*v, s)))
            .ok_or_else(|| {
                format!(
                    "--shard {text}: neither {} is set (use --shard I/{n} outside a job array)",
                    SHARD_ENV.join(" nor ")
                )
            })?;
        let i = value
            .trim()
            .parse::<usize>()
            .map_err(|_| format!("--shard {text}: {var}={value:?} is not a shard index"))?;
        (i, format!("{var}={i}"))
    } else {
        let i = i
            .trim()
            .parse::<usize>()
            .map_err(|_| format!("--shard {text}: I must be an integer ≥ 0"))?;
        (i, format!("I = {i}"))
    };
    if i >= n {
        return Err(format!(
            "--shard {text}: {what} is not below N = {n} (shards are 0-based: 0..={}; \
             a Slurm array for N = {n} is --array=0-{})",
            n - 1,
            n - 1
        ));
    }
    Ok((i, n))
}

/// The completeness marker: the last line of a shard file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardMarker {
    /// I.
    pub shard: usize,
    /// N.
    pub shards: usize,
    /// Points whose rows are in the file.
    pub points: usize,
    /// Data rows in the file.
    pub rows: usize,
    /// Points in the whole grid.
    pub grid: usize,
    /// Hash of the config tree and the axes: shards of different sweeps do not merge.
    pub fingerprint: String,
    /// Points of this shard that failed (no rows; `ilc sweep` reported them).
    pub failed: Vec<usize>,
}

const MARKER: &str = "# ilc-shard ";

impl ShardMarker {
    /// The marker line, with its newline.
    pub fn line(&self) -> String {
        let mut s = format!(
            "{MARKER}{}/{} complete: points={} rows={} grid={} fingerprint={}",
            self.shard, self.shards, self.points, self.rows, self.grid, self.fingerprint
        );
        if !self.failed.is_empty() {
            let failed: Vec<String> = self.failed.iter().map(usize::to_string).collect();
            s.push_str(&format!(" failed={}", failed.join(",")));
        }
        s.push('\n');
        s
    }

    /// Parses a marker line (without its newline).
    pub fn parse(line: &str) -> Option<Self> {
        let rest = line.strip_prefix(MARKER)?;
        let mut words = rest.split_whitespace();
        let (i, n) = words.next()?.split_once('/')?;
        if words.next()? != "complete:" {
            return None;
        }
        let mut fields = BTreeMap::new();
        for w in words {
            let (k, v) = w.split_once('=')?;
            fields.insert(k, v);
        }
        let num = |k: &str| fields.get(k).and_then(|v| v.parse::<usize>().ok());
        let failed = match fields.get("failed") {
            Some(v) => v
                .split(',')
                .map(|x| x.parse::<usize>().ok())
                .collect::<Option<Vec<_>>>()?,
            None => Vec::new(),
        };
        Some(Self {
            shard: i.parse().ok()?,
            shards: n.parse().ok()?,
            points: num("points")?,
            rows: num("rows")?,
            grid: num("grid")?,
            fingerprint: (*fields.get("fingerprint")?).to_string(),
            failed,
        })
    }
}

/// FNV-1a, 64 bit: a stable hash (std's `DefaultHasher` may change between releases).
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Fingerprint of a sweep: the config tree (without `[sweep]`) and the axes.
pub fn fingerprint(tree: &toml::Table, axes: &[SweepAxis]) -> String {
    let mut t = tree.clone();
    t.remove("sweep");
    let mut text = toml::to_string(&t).unwrap_or_default();
    for a in axes {
        text.push_str(&a.key);
        for v in &a.values {
            text.push_str(&format!(" {v}"));
        }
        text.push('\n');
    }
    format!("{:016x}", fnv1a64(text.as_bytes()))
}

/// A shard file read back: its marker, swept keys and rows.
#[derive(Debug)]
pub struct Shard {
    /// The completeness marker.
    pub marker: ShardMarker,
    /// Swept keys.
    pub keys: Vec<String>,
    /// Rows.
    pub rows: Vec<SweepRow>,
}

/// Reads a shard file and checks it is whole (marker present, row count as marked).
///
/// # Errors
/// A message starting with the file name.
pub fn read_shard(path: &Path) -> Result<Shard, String> {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let bytes = std::fs::read(path).map_err(|e| format!("{name}: {e}"))?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{name}: not UTF-8 text"))?;
    let truncated = || {
        format!("{name}: truncated or incomplete (no completeness marker at its end); run that shard again")
    };
    let body = text.strip_suffix('\n').ok_or_else(truncated)?;
    let (body, last) = match body.rfind('\n') {
        Some(at) => (&text[..=at], &body[at + 1..]),
        None => ("", body),
    };
    let marker = ShardMarker::parse(last).ok_or_else(truncated)?;
    let (keys, rows) = parse_rows(body.as_bytes(), &name).map_err(|e| format!("{e:#}"))?;
    if rows.len() != marker.rows {
        return Err(format!(
            "{name}: {} rows, but its marker says {} (damaged); run that shard again",
            rows.len(),
            marker.rows
        ));
    }
    Ok(Shard { marker, keys, rows })
}

/// Runs one grid point: all runs sequentially (the points are the parallel unit).
fn run_point(
    loaded: &config::Loaded,
    axes: &[SweepAxis],
    point: usize,
    values: &[f64],
) -> Result<Vec<SweepRow>, String> {
    let mut tree = loaded.tree.clone();
    tree.remove("sweep");
    for (axis, v) in axes.iter().zip(values) {
        set_key(&mut tree, &axis.key, number_value(*v))?;
    }
    let cfg = config::from_tree(&tree, &loaded.source).map_err(|e| e.to_string())?;
    let scenario = Scenario::build(cfg).map_err(|e| format!("{e:#}"))?;
    let contraction_norm = scenario.contraction().map_or(f64::NAN, |c| c.norm);
    Ok(scenario
        .config
        .runs
        .iter()
        .map(|spec| {
            let r: RunResult = run_one(&scenario, spec, &mut |_, _| {});
            SweepRow {
                point,
                values: values.to_vec(),
                run: r.name,
                status: r.status,
                iterations: r.iterations,
                final_error: r.final_error,
                contraction_norm,
            }
        })
        .collect())
}

/// `sweep.csv` text.
pub fn rows_csv(keys: &[String], rows: &[SweepRow]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["point".to_string()];
    header.extend(keys.iter().cloned());
    header.extend(
        [
            "run",
            "status",
            "iterations",
            "final_error",
            "contraction_norm",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    w.write_record(&header)?;
    for r in rows {
        let mut rec = vec![r.point.to_string()];
        rec.extend(r.values.iter().map(|v| v.to_string()));
        rec.push(r.run.clone());
        rec.push(r.status.clone());
        rec.push(r.iterations.to_string());
        rec.push(format!("{:e}", r.final_error));
        rec.push(format!("{}", r.contraction_norm));
        w.write_record(&rec)?;
    }
    w.into_inner().context("csv")
}

/// Reads a `sweep.csv` back.
///
/// # Errors
/// Malformed files.
pub fn read_rows(path: &Path) -> Result<(Vec<String>, Vec<SweepRow>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_rows(&bytes, &path.display().to_string())
}

/// Parses `sweep.csv` rows; `label` names the file in errors.
///
/// # Errors
/// Malformed text.
pub fn parse_rows(bytes: &[u8], label: &str) -> Result<(Vec<String>, Vec<SweepRow>)> {
    let mut r = csv::Reader::from_reader(bytes);
    let header: Vec<String> = r
        .headers()
        .with_context(|| format!("{label}: no header"))?
        .iter()
        .map(str::to_string)
        .collect();
    let nk = header
        .len()
        .checked_sub(6)
        .with_context(|| format!("{label}: too few columns"))?;
    let keys = header[1..1 + nk].to_vec();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let bad = || format!("{label}: row {}: malformed", i + 2);
        let rec = rec.with_context(bad)?;
        let get = |j: usize| rec.get(j).unwrap_or("").to_string();
        rows.push(SweepRow {
            point: get(0).parse().with_context(bad)?,
            values: (0..nk)
                .map(|j| get(1 + j).parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(bad)?,
            run: get(1 + nk),
            status: get(2 + nk),
            iterations: get(3 + nk).parse().with_context(bad)?,
            final_error: get(4 + nk).parse().with_context(bad)?,
            contraction_norm: get(5 + nk).parse().with_context(bad)?,
        });
    }
    Ok((keys, rows))
}

#[derive(Serialize)]
struct SweepJson<'a> {
    keys: &'a [String],
    rows: Vec<serde_json::Value>,
}

fn rows_json(keys: &[String], rows: &[SweepRow]) -> Result<Vec<u8>> {
    let rows = rows
        .iter()
        .map(|r| {
            let mut m = serde_json::Map::new();
            m.insert("point".into(), r.point.into());
            for (k, v) in keys.iter().zip(&r.values) {
                m.insert(k.clone(), serde_json::json!(v));
            }
            m.insert("run".into(), r.run.clone().into());
            m.insert("status".into(), r.status.clone().into());
            m.insert("iterations".into(), r.iterations.into());
            m.insert(
                "final_error".into(),
                serde_json::json!(finite_or_null(r.final_error)),
            );
            m.insert(
                "contraction_norm".into(),
                serde_json::json!(finite_or_null(r.contraction_norm)),
            );
            serde_json::Value::Object(m)
        })
        .collect();
    Ok(serde_json::to_vec_pretty(&SweepJson { keys, rows })?)
}

fn finite_or_null(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn table(keys: &[String], rows: &[SweepRow]) -> String {
    let mut out: Vec<[String; 6]> = vec![[
        "point".into(),
        keys.join(", "),
        "run".into(),
        "status".into(),
        "iterations".into(),
        "final ‖e‖₂ / contraction".into(),
    ]];
    for r in rows {
        out.push([
            r.point.to_string(),
            r.values
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            r.run.clone(),
            r.status.clone(),
            r.iterations.to_string(),
            format!("{:.3e} / {:.4}", r.final_error, r.contraction_norm),
        ]);
    }
    render(&out)
}

/// Writes `sweep.csv`, `sweep.json` and the figure.
///
/// # Errors
/// I/O errors.
pub fn write_sweep(dir: &Path, keys: &[String], rows: &[SweepRow], no_plots: bool) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(&dir.join("sweep.csv"), &rows_csv(keys, rows)?)?;
    write_atomic(&dir.join("sweep.json"), &rows_json(keys, rows)?)?;
    if !no_plots {
        crate::plot::sweep_figure(dir, keys, rows)?;
    }
    Ok(())
}

/// `ilc sweep`.
///
/// # Errors
/// [`InputError`] for invalid input, others for I/O.
pub fn cmd_sweep(
    path: &Path,
    set: &[String],
    out: Option<&Path>,
    shard: Option<&str>,
    quiet: bool,
    no_plots: bool,
) -> Result<i32> {
    let loaded = load_with_overrides(path, &[])?;
    let mut axes = Vec::new();
    for s in set {
        let (key, values) = s
            .split_once('=')
            .ok_or_else(|| InputError(format!("--set {s}: expected KEY=VALUES")))?;
        let values = parse_values(values).map_err(|m| InputError(format!("--set {s}: {m}")))?;
        axes.push(SweepAxis {
            key: key.trim().to_string(),
            values,
        });
    }
    if axes.is_empty() {
        axes = loaded.config.sweep.clone();
    }
    if axes.is_empty() {
        return Err(InputError(format!(
            "{}: nothing to sweep: give --set KEY=from:to:step or a [[sweep.axis]] table",
            path.display()
        ))
        .into());
    }
    let shard = shard
        .map(|s| parse_shard(s, |v| std::env::var(v).ok()))
        .transpose()
        .map_err(InputError)?;
    let points = grid(&axes);
    // Validate every point before running anything (exit 2, nothing written).
    for (i, values) in points.iter().enumerate() {
        let mut tree = loaded.tree.clone();
        tree.remove("sweep");
        for (axis, v) in axes.iter().zip(values) {
            set_key(&mut tree, &axis.key, number_value(*v)).map_err(|m| {
                InputError(format!("{}: sweep `{}`: {m}", path.display(), axis.key))
            })?;
        }
        config::from_tree(&tree, &loaded.source)
            .map_err(|e| InputError(format!("sweep point {i} ({values:?}): {e}")))?;
    }
    let selected: Vec<(usize, &Vec<f64>)> = points
        .iter()
        .enumerate()
        .filter(|(i, _)| shard.is_none_or(|(k, n)| i % n == k))
        .collect();
    let bar = if quiet || !std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(selected.len() as u64), ProgressDrawTarget::hidden())
    } else {
        ProgressBar::new(selected.len() as u64)
    };
    let results: Vec<Result<Vec<SweepRow>, String>> = selected
        .par_iter()
        .map(|(i, values)| {
            faer::set_global_parallelism(faer::Par::Seq);
            let r = run_point(&loaded, &axes, *i, values);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut rows = Vec::new();
    let mut failures: Vec<(usize, String)> = Vec::new();
    for ((i, values), r) in selected.iter().zip(results) {
        match r {
            Ok(mut v) => rows.append(&mut v),
            Err(e) => failures.push((*i, format!("point {i} ({values:?}): {e}"))),
        }
    }
    let keys: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    let dir: PathBuf = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new("results").join(format!("{}-sweep", loaded.config.name)));
    let written = match shard {
        Some((k, n)) => {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let marker = ShardMarker {
                shard: k,
                shards: n,
                points: selected.len() - failures.len(),
                rows: rows.len(),
                grid: points.len(),
                fingerprint: fingerprint(&loaded.tree, &axes),
                failed: failures.iter().map(|f| f.0).collect(),
            };
            let mut bytes = rows_csv(&keys, &rows)?;
            bytes.extend_from_slice(marker.line().as_bytes());
            let file = dir.join(format!("shard-{k}-of-{n}.csv"));
            write_atomic(&file, &bytes)?;
            format!(
                "shard {k}/{n}: {} of {} points in {}",
                selected.len(),
                points.len(),
                file.display()
            )
        }
        None => {
            write_sweep(&dir, &keys, &rows, no_plots)?;
            format!("results in {}", dir.display())
        }
    };
    if !quiet {
        print!("{}", table(&keys, &rows));
        println!("{written}");
    }
    for (_, f) in &failures {
        eprintln!("sweep {f}");
    }
    Ok(if failures.is_empty() { 0 } else { 1 })
}

/// `ilc merge DIR`: puts `shard-*-of-N.csv` together into `sweep.csv`, `sweep.json` and the
/// figure — the same bytes as the unsharded sweep. Every one of the N shards must be there
/// and whole, all from the same sweep; otherwise nothing is written and each problem is
/// named. Exit 1 (after writing) when some points failed in their shard, like `ilc sweep`.
///
/// # Errors
/// [`InputError`] for missing, truncated or inconsistent shards; others for I/O.
pub fn cmd_merge(dir: &Path, no_plots: bool) -> Result<i32> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| InputError(format!("{}: {e}", dir.display())))?;
    // N → (I → file)
    let mut found: BTreeMap<usize, BTreeMap<usize, PathBuf>> = BTreeMap::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let parsed = name
            .strip_prefix("shard-")
            .and_then(|r| r.strip_suffix(".csv"))
            .and_then(|r| r.split_once("-of-"))
            .and_then(|(k, n)| Some((k.parse::<usize>().ok()?, n.parse::<usize>().ok()?)));
        if let Some((k, n)) = parsed {
            found.entry(n).or_default().insert(k, entry.path());
        }
    }
    let n = match found.len() {
        0 => {
            return Err(InputError(format!(
                "{}: no shard-I-of-N.csv files (from `ilc sweep --shard I/N --out {}`)",
                dir.display(),
                dir.display()
            ))
            .into())
        }
        1 => found.keys().next().copied().unwrap_or(0),
        _ => {
            let kinds: Vec<String> = found
                .iter()
                .map(|(n, f)| format!("N = {n} ({} files)", f.len()))
                .collect();
            return Err(InputError(format!(
                "{}: shards of different sweeps: {}; remove the stale ones",
                dir.display(),
                kinds.join(", ")
            ))
            .into());
        }
    };
    let files = found.remove(&n).unwrap_or_default();
    let mut problems = Vec::new();
    let missing: Vec<String> = (0..n)
        .filter(|i| !files.contains_key(i))
        .map(|i| format!("shard-{i}-of-{n}.csv"))
        .collect();
    if !missing.is_empty() {
        problems.push(format!(
            "missing {} of {n} shards: {}",
            missing.len(),
            missing.join(", ")
        ));
    }
    let mut shards = Vec::new();
    for (i, p) in &files {
        if *i >= n {
            problems.push(format!("shard-{i}-of-{n}.csv: I is not below N"));
            continue;
        }
        match read_shard(p) {
            Ok(s) if (s.marker.shard, s.marker.shards) != (*i, n) => problems.push(format!(
                "shard-{i}-of-{n}.csv: its marker says shard {}/{} (renamed?)",
                s.marker.shard, s.marker.shards
            )),
            Ok(s) => shards.push(s),
            Err(m) => problems.push(m),
        }
    }
    if let Some(first) = shards.first() {
        let (keys, fp, grid) = (&first.keys, &first.marker.fingerprint, first.marker.grid);
        for s in &shards[1..] {
            let name = format!("shard-{}-of-{n}.csv", s.marker.shard);
            if &s.keys != keys || &s.marker.fingerprint != fp || s.marker.grid != grid {
                problems.push(format!(
                    "{name}: from another sweep than shard-{}-of-{n}.csv (config, grid or keys differ); \
                     rerun it or remove the stale files",
                    first.marker.shard
                ));
            }
        }
        for s in &shards {
            let k = s.marker.shard;
            let expected: Vec<usize> = (k..s.marker.grid)
                .step_by(n)
                .filter(|p| !s.marker.failed.contains(p))
                .collect();
            let mut present: Vec<usize> = s.rows.iter().map(|r| r.point).collect();
            present.dedup();
            if present != expected || s.marker.points != expected.len() {
                problems.push(format!(
                    "shard-{k}-of-{n}.csv: holds points {present:?}, expected {expected:?}"
                ));
            }
        }
    }
    if !problems.is_empty() {
        return Err(InputError(format!(
            "{}: cannot merge:\n  {}",
            dir.display(),
            problems.join("\n  ")
        ))
        .into());
    }
    let keys = shards.first().map(|s| s.keys.clone()).unwrap_or_default();
    let mut failed: Vec<usize> = shards
        .iter()
        .flat_map(|s| s.marker.failed.iter().copied())
        .collect();
    failed.sort_unstable();
    let mut rows: Vec<SweepRow> = shards.into_iter().flat_map(|s| s.rows).collect();
    // Stable sort by point keeps the run order within a point.
    rows.sort_by_key(|r| r.point);
    write_sweep(dir, &keys, &rows, no_plots)?;
    println!(
        "merged {n} shards, {} rows into {}",
        rows.len(),
        dir.join("sweep.csv").display()
    );
    if failed.is_empty() {
        Ok(0)
    } else {
        eprintln!("points that failed in their shard (no rows): {failed:?}");
        Ok(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_key_edits_nested_and_indexed() {
        let mut t: toml::Table = toml::from_str(
            "[plant.actual]\nvelocity_gain = 0.8\n[[run]]\nname = \"a\"\n[[run]]\nname = \"b\"\nq = 1.0\n",
        )
        .unwrap_or_default();
        assert!(set_key(&mut t, "plant.actual.velocity_gain", number_value(1.5)).is_ok());
        assert!(set_key(&mut t, "run[b].q", number_value(2.5)).is_ok());
        assert!(set_key(&mut t, "nothere.x", number_value(1.0)).is_err());
        assert_eq!(t["plant"]["actual"]["velocity_gain"].as_float(), Some(1.5));
        assert_eq!(t["run"][1]["q"].as_float(), Some(2.5));
    }

    #[test]
    fn values_and_grid() {
        assert_eq!(
            parse_values("1,2,3").unwrap_or_default(),
            vec![1.0, 2.0, 3.0]
        );
        assert_eq!(parse_values("0.2:2.2:0.1").unwrap_or_default().len(), 21);
        assert!(parse_values("1:2").is_err());
        let axes = vec![
            SweepAxis {
                key: "a".into(),
                values: vec![1.0, 2.0],
            },
            SweepAxis {
                key: "b".into(),
                values: vec![3.0, 4.0, 5.0],
            },
        ];
        let g = grid(&axes);
        assert_eq!(g.len(), 6);
        assert_eq!(g[1], vec![1.0, 4.0]);
        let none = |_: &str| None;
        assert_eq!(parse_shard("1/3", none), Ok((1, 3)));
        assert!(parse_shard("3/3", none).is_err());
        assert!(parse_shard("0/0", none).is_err());
        assert!(parse_shard("env/3", none).is_err());
    }

    #[test]
    fn shard_from_the_environment() {
        let slurm = |v: &str| (v == "SLURM_ARRAY_TASK_ID").then(|| "2".to_string());
        let k8s = |v: &str| (v == "JOB_COMPLETION_INDEX").then(|| "1".to_string());
        let both = |v: &str| Some(if v == "SLURM_ARRAY_TASK_ID" { "0" } else { "1" }.into());
        let empty_slurm = |v: &str| Some(if v == "SLURM_ARRAY_TASK_ID" { "" } else { "1" }.into());
        assert_eq!(parse_shard("env/3", slurm), Ok((2, 3)));
        assert_eq!(parse_shard("env/3", k8s), Ok((1, 3)));
        assert_eq!(parse_shard("env/3", both), Ok((0, 3)));
        assert_eq!(parse_shard("env/3", empty_slurm), Ok((1, 3)));
        let e = parse_shard("env/2", slurm).err().unwrap_or_default();
        assert!(
            e.contains("SLURM_ARRAY_TASK_ID=2") && e.contains("--array=0-1"),
            "{e}"
        );
        let e = parse_shard("env/2", |_| None).err().unwrap_or_default();
        assert!(e.contains("JOB_COMPLETION_INDEX"), "{e}");
        let bad = |_: &str| Some("x".to_string());
        assert!(parse_shard("env/2", bad).is_err());
    }

    #[test]
    fn marker_round_trips() {
        let m = ShardMarker {
            shard: 1,
            shards: 3,
            points: 7,
            rows: 14,
            grid: 21,
            fingerprint: "00ff".into(),
            failed: vec![],
        };
        let line = m.line();
        assert!(line.ends_with('\n'));
        assert_eq!(ShardMarker::parse(line.trim_end()), Some(m.clone()));
        let f = ShardMarker {
            failed: vec![4, 10],
            ..m
        };
        assert_eq!(ShardMarker::parse(f.line().trim_end()), Some(f));
        assert_eq!(
            ShardMarker::parse("# ilc-shard 1/3 complete: points=7 rows="),
            None
        );
        assert_eq!(ShardMarker::parse("0,0.2,ilc-qp,converged"), None);
    }
}
