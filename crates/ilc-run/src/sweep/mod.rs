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
use crate::engine::{panic_text, run_guarded};
use crate::figures;
use crate::methods::RunSpec;
use crate::overrides::{number_value, set_key};
use crate::results::{render, write_atomic, SweepRow};
use crate::scenario::Scenario;
use crate::schema::{self, load_with_overrides, range_values, InputError, Loaded, SweepAxis};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget};
use rayon::prelude::*;
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

mod shard;

pub use shard::{cmd_merge, fingerprint, parse_shard, read_shard, Shard, ShardMarker, SHARD_ENV};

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

/// Runs one grid point: builds its config and scenario, then all runs sequentially (the
/// points are the parallel unit). A point whose config or scenario fails is an `Err` (every
/// run of it becomes a failed row).
fn run_point(
    loaded: &Loaded,
    axes: &[SweepAxis],
    point: usize,
    values: &[f64],
) -> Result<Vec<SweepRow>, String> {
    let mut tree = loaded.tree.clone();
    tree.remove("sweep");
    for (axis, v) in axes.iter().zip(values) {
        set_key(&mut tree, &axis.key, number_value(*v))?;
    }
    let cfg = schema::from_tree(&tree, &loaded.source).map_err(|e| e.to_string())?;
    let scenario = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Scenario::build(cfg.scenario.clone())
    }))
    .map_err(|p| format!("internal error (panic): {}", panic_text(p.as_ref())))?
    .map_err(|e| e.to_string())?;
    Ok(run_specs(&scenario, &cfg.runs, point, values))
}

/// The rows of one point: every run through the guarded path, so a run that panics is a
/// failed row and the others (and the other points) go on.
fn run_specs(scenario: &Scenario, runs: &[RunSpec], point: usize, values: &[f64]) -> Vec<SweepRow> {
    let contraction_norm = scenario.contraction().map_or(f64::NAN, |c| c.norm);
    runs.iter()
        .map(|spec| {
            let r = run_guarded(scenario, spec, &mut |_, _| {});
            SweepRow {
                point,
                values: values.to_vec(),
                run: r.name.clone(),
                status: r.status.as_str().into(),
                iterations: r.iterations(),
                final_error: r.final_error(),
                contraction_norm,
                true_error_ms: r
                    .extra::<crate::noise::MonteCarlo>("monte_carlo")
                    .and_then(|mc| mc.true_error_ms.last().copied())
                    .unwrap_or(f64::NAN),
            }
        })
        .collect()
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
            "true_error_ms",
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
        rec.push(format!("{:e}", r.true_error_ms));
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
    // `true_error_ms` was added after the first release: files without it still read.
    let extra = usize::from(header.last().is_some_and(|h| h == "true_error_ms"));
    let nk = header
        .len()
        .checked_sub(6 + extra)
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
            true_error_ms: if extra == 1 {
                get(6 + nk).parse().with_context(bad)?
            } else {
                f64::NAN
            },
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
            m.insert(
                "true_error_ms".into(),
                serde_json::json!(finite_or_null(r.true_error_ms)),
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
        figures::sweep_figure(dir, keys, rows)?;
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
        schema::from_tree(&tree, &loaded.source)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::check::{ConfigError, Ctx};
    use crate::methods::{DesignModel, Designed, Dims, Info, Learn, Method, MethodKind, Runs};
    use crate::record::RunResult;
    use crate::source::KeyPath;
    use ilc_laws::StopRules;
    use ilc_model::Contraction;
    use std::sync::Arc;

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

    /// A method that panics when run: a bug in one run.
    #[derive(Debug)]
    struct Panicking;

    impl MethodKind for Panicking {
        const INFO: Info = Info {
            kind: "panicking",
            label: "panicking",
            legend: "panicking",
            model_required: "none",
            claim: None,
            learns: true,
        };
        type Keys = ();
        fn validate(_: (), _: &Ctx<'_>, _: &KeyPath, _: Dims) -> Result<Self, ConfigError> {
            Ok(Self)
        }
    }

    impl Method for Panicking {
        fn needs_dense(&self) -> bool {
            false
        }
        fn cost_hint(&self, _: &StopRules) -> usize {
            1
        }
        fn certificate(&self, _: &str, _: &Scenario, _: Option<&Contraction>) -> Vec<String> {
            Vec::new()
        }
        fn verdict(&self, _: &RunResult, _: &[RunResult]) -> Option<String> {
            None
        }
        fn runs(&self) -> Runs<'_> {
            Runs::Law(self)
        }
    }

    impl Learn for Panicking {
        fn law(&self, _: &DesignModel<'_>) -> Result<Designed, ilc_laws::LawError> {
            panic!("injected failure")
        }
    }

    #[test]
    fn a_panicking_run_is_a_failed_row_and_the_point_goes_on() -> Result<(), ConfigError> {
        let text = "name = \"p\"\n[time]\ndt = 0.05\nsteps = 20\n[plant.nominal]\nkind = \"double_integrator\"\n[plant.actual]\nkind = \"double_integrator\"\nvelocity_gain = 0.8\n[reference]\nkind = \"circle\"\n[[run]]\nname = \"a\"\nkind = \"qp\"\n[[run]]\nname = \"b\"\nkind = \"qp\"\n";
        let loaded = schema::load_str(Path::new("p.toml"), text.to_string())?;
        let scenario = Scenario::build(loaded.config.scenario.clone())
            .map_err(|e| Ctx::new(&loaded.source).err(&e.key, e.message))?;
        let mut runs = loaded.config.runs.clone();
        runs[0].method = Arc::new(Panicking);
        let rows = run_specs(&scenario, &runs, 0, &[]);
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].status, "failed");
        assert_eq!(rows[1].status, "converged");
        assert!(rows[1].final_error < 0.01);
        Ok(())
    }
}
