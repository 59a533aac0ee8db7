//! Sweeps: a grid of overrides applied to the parsed `toml::Value` tree before validation,
//! so any numeric key can be swept. Points run in parallel; rows are ordered by point, then
//! run. A point belongs to shard I of N when point mod N = I, so `--shard I/N` runs can be
//! spread over machines (e.g. a Slurm array) and put together with `ilc merge`.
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

fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let (i, n) = text
        .split_once('/')
        .ok_or_else(|| format!("--shard {text}: expected I/N"))?;
    let (i, n): (usize, usize) = (
        i.trim()
            .parse()
            .map_err(|_| format!("--shard {text}: bad I"))?,
        n.trim()
            .parse()
            .map_err(|_| format!("--shard {text}: bad N"))?,
    );
    if n == 0 || i >= n {
        return Err(format!("--shard {text}: need 0 ≤ I < N"));
    }
    Ok((i, n))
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

/// Reads a `sweep.csv` / shard file back.
///
/// # Errors
/// Malformed files.
pub fn read_rows(path: &Path) -> Result<(Vec<String>, Vec<SweepRow>)> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header: Vec<String> = r.headers()?.iter().map(str::to_string).collect();
    let nk = header.len().checked_sub(6).context("too few columns")?;
    let keys = header[1..1 + nk].to_vec();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec?;
        let get = |j: usize| rec.get(j).unwrap_or("").to_string();
        let bad = || format!("{}: row {}: malformed", path.display(), i + 2);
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
    let shard = shard.map(parse_shard).transpose().map_err(InputError)?;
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
    let mut failures = Vec::new();
    for ((i, values), r) in selected.iter().zip(results) {
        match r {
            Ok(mut v) => rows.append(&mut v),
            Err(e) => failures.push(format!("point {i} ({values:?}): {e}")),
        }
    }
    let keys: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    let dir: PathBuf = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new("results").join(format!("{}-sweep", loaded.config.name)));
    match shard {
        Some((k, n)) => {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            write_atomic(
                &dir.join(format!("shard-{k}-of-{n}.csv")),
                &rows_csv(&keys, &rows)?,
            )?;
        }
        None => write_sweep(&dir, &keys, &rows, no_plots)?,
    }
    if !quiet {
        print!("{}", table(&keys, &rows));
        println!("results in {}", dir.display());
    }
    for f in &failures {
        eprintln!("sweep {f}");
    }
    Ok(if failures.is_empty() { 0 } else { 1 })
}

/// `ilc merge DIR`: puts `shard-*-of-N.csv` together (all N shards must be there).
///
/// # Errors
/// [`InputError`] for missing or inconsistent shards.
pub fn cmd_merge(dir: &Path, no_plots: bool) -> Result<i32> {
    let mut shards = Vec::new();
    let entries =
        std::fs::read_dir(dir).map_err(|e| InputError(format!("{}: {e}", dir.display())))?;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(rest) = name
            .strip_prefix("shard-")
            .and_then(|r| r.strip_suffix(".csv"))
        {
            if let Some((k, n)) = rest.split_once("-of-") {
                if let (Ok(k), Ok(n)) = (k.parse::<usize>(), n.parse::<usize>()) {
                    shards.push((k, n, entry.path()));
                }
            }
        }
    }
    if shards.is_empty() {
        return Err(InputError(format!("{}: no shard-I-of-N.csv files", dir.display())).into());
    }
    let n = shards[0].1;
    let mut have: Vec<usize> = shards.iter().filter(|s| s.1 == n).map(|s| s.0).collect();
    have.sort_unstable();
    have.dedup();
    if shards.iter().any(|s| s.1 != n) || have != (0..n).collect::<Vec<_>>() {
        return Err(InputError(format!(
            "{}: need shards 0..{n} of {n} exactly once, found {:?}",
            dir.display(),
            shards
                .iter()
                .map(|s| format!("{}/{}", s.0, s.1))
                .collect::<Vec<_>>()
        ))
        .into());
    }
    let mut keys: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    for (_, _, p) in &shards {
        let (k, mut r) = read_rows(p).map_err(|e| InputError(format!("{e:#}")))?;
        if keys.as_ref().is_some_and(|old| old != &k) {
            return Err(
                InputError(format!("{}: swept keys differ between shards", p.display())).into(),
            );
        }
        keys = Some(k);
        rows.append(&mut r);
    }
    // Stable sort by point keeps the run order within a point.
    rows.sort_by_key(|r| r.point);
    let keys = keys.unwrap_or_default();
    write_sweep(dir, &keys, &rows, no_plots)?;
    println!(
        "merged {} shards, {} rows into {}",
        n,
        rows.len(),
        dir.join("sweep.csv").display()
    );
    Ok(0)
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
        assert_eq!(parse_shard("1/3"), Ok((1, 3)));
        assert!(parse_shard("3/3").is_err());
    }
}
