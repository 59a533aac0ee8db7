//! Shards of a sweep: `--shard I/N` runs the points with point mod N = I and writes
//! `shard-I-of-N.csv` with a completeness marker; `ilc merge` puts them together.
use super::{parse_rows, write_sweep};
use crate::results::{fnv1a64_hex, SweepRow};
use crate::schema::{InputError, SweepAxis};
use anyhow::Result;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    fnv1a64_hex(&text)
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
