//! `kind = "csv"`: samples read from a CSV file with a header row and one row per output
//! step (N rows, one column per output). For a feedback plant the file may have N + 1 rows
//! r(0)..r(N): r(0)..r(N−1) feed the loop, r(1)..r(N) are the target; with N rows, r(0) is
//! the loop's output at x_0.
//!
//! | key | default | range |
//! |---|---|---|
//! | `path` | — | required; relative to the config file |
//! | `columns` | all | header names, one per output |
use super::{ReferenceKind, ReferenceModel, Shape};
use crate::check::{ConfigError, Ctx};
use crate::source::KeyPath;
use ilc_model::{ModelError, OutputWindow, Reference};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Samples read from a CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvKind {
    /// The file read.
    pub path: PathBuf,
    /// Column names used.
    pub columns: Vec<String>,
    /// Row-major values (steps × p): the target at steps 1..N.
    pub rows: Vec<Vec<f64>>,
    /// r(0) of a feedback loop, from a file with N + 1 rows.
    pub initial: Option<Vec<f64>>,
}

/// The keys of `kind = "csv"`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keys {
    path: String,
    columns: Option<Vec<String>>,
}

impl ReferenceKind for CsvKind {
    const KIND: &'static str = "csv";
    type Keys = Keys;
    fn validate(k: Keys, ctx: &Ctx<'_>, path: &KeyPath, shape: Shape) -> Result<Self, ConfigError> {
        let key = path.key("path");
        let base = ctx.source.path().parent().unwrap_or(Path::new(""));
        let file = base.join(&k.path);
        let (columns, rows) =
            read_csv(&file, k.columns.as_deref()).map_err(|m| ctx.err(&key, m))?;
        if columns.len() != shape.outputs {
            return Err(ctx.err(
                &key,
                format!(
                    "{}: {} columns used ({}), but the plant has {} outputs",
                    file.display(),
                    columns.len(),
                    columns.join(", "),
                    shape.outputs
                ),
            ));
        }
        let mut rows = rows;
        let initial = if shape.feedback && rows.len() == shape.steps + 1 {
            Some(rows.remove(0))
        } else {
            None
        };
        if rows.len() != shape.steps {
            return Err(ctx.err(
                &key,
                format!(
                    "{}: {} data rows, expected time.steps = {}{}",
                    file.display(),
                    rows.len(),
                    shape.steps,
                    if shape.feedback {
                        " (or time.steps + 1 for a feedback loop: r(0) .. r(N))"
                    } else {
                        ""
                    }
                ),
            ));
        }
        Ok(Self {
            path: file,
            columns,
            rows,
            initial,
        })
    }
}

impl ReferenceModel for CsvKind {
    fn kind(&self) -> &'static str {
        Self::KIND
    }
    fn initial_sample(&self) -> Option<&[f64]> {
        self.initial.as_deref()
    }
    fn build(&self, _: f64, window: OutputWindow, outputs: usize) -> Result<Reference, ModelError> {
        Reference::from_samples(
            outputs,
            window,
            self.rows.iter().flatten().copied().collect(),
        )
    }
}

/// Reads a CSV reference: a header row, then one row per output step. Errors name the file,
/// the 1-based line (row) and the column.
pub(crate) fn read_csv(
    file: &Path,
    wanted: Option<&[String]>,
) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let mut reader = ::csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_path(file)
        .map_err(|e| format!("{}: cannot read: {e}", file.display()))?;
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| format!("{}: {e}", file.display()))?
        .iter()
        .map(str::to_string)
        .collect();
    let picks: Vec<usize> = match wanted {
        None => (0..headers.len()).collect(),
        Some(names) => names
            .iter()
            .map(|n| {
                headers.iter().position(|h| h == n).ok_or_else(|| {
                    format!(
                        "{}: no column `{n}` (header: {})",
                        file.display(),
                        headers.join(", ")
                    )
                })
            })
            .collect::<Result<_, _>>()?,
    };
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record = record.map_err(|e| format!("{}: row {line}: {e}", file.display()))?;
        let mut row = Vec::with_capacity(picks.len());
        for &j in &picks {
            let col = format!("column {} (`{}`)", j + 1, headers[j]);
            let cell = record
                .get(j)
                .filter(|c| !c.is_empty())
                .ok_or_else(|| format!("{}: row {line}, {col}: missing value", file.display()))?;
            let v: f64 = cell.parse().map_err(|_| {
                format!(
                    "{}: row {line}, {col}: not a number: {cell:?}",
                    file.display()
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "{}: row {line}, {col}: not finite: {cell}",
                    file.display()
                ));
            }
            row.push(v);
        }
        rows.push(row);
    }
    Ok((picks.iter().map(|&j| headers[j].clone()).collect(), rows))
}
