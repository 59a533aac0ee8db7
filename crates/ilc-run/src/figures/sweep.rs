//! The figure of `ilc sweep` / `ilc merge`.
use super::{save, series, Look, Panel, Series, GREY, PALETTE};
use crate::results::SweepRow;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// The sweep figure: iterations to tolerance and the contraction norm vs the first swept key.
///
/// # Errors
/// Drawing or I/O errors.
pub fn sweep_figure(dir: &Path, keys: &[String], rows: &[SweepRow]) -> Result<Vec<PathBuf>> {
    let key = keys.first().cloned().unwrap_or_default();
    let mut runs: Vec<String> = Vec::new();
    for r in rows {
        if !runs.contains(&r.run) {
            runs.push(r.run.clone());
        }
    }
    let iter_series: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(i, name)| Series {
            label: format!("{name} (converged points)"),
            points: rows
                .iter()
                .filter(|r| &r.run == name && r.status == "converged")
                .map(|r| {
                    (
                        r.values.first().copied().unwrap_or(f64::NAN),
                        r.iterations.max(1) as f64,
                    )
                })
                .collect(),
            color: PALETTE[i % 8],
            look: Look::LinePoints,
        })
        .collect();
    let mut seen = Vec::new();
    let contraction: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| {
            let fresh = !seen.contains(&r.point);
            seen.push(r.point);
            fresh
        })
        .map(|r| {
            (
                r.values.first().copied().unwrap_or(f64::NAN),
                r.contraction_norm,
            )
        })
        .collect();
    let xs: Vec<f64> = contraction.iter().map(|p| p.0).collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let panels = [
        Panel {
            title: format!("Iterations to tolerance vs {key}"),
            x_label: key.clone(),
            y_label: "iterations".into(),
            series: iter_series,
            log_y: true,
            ..Panel::default()
        },
        Panel {
            title: format!("‖I − G_a G_n⁻¹‖₂ vs {key}"),
            x_label: key.clone(),
            y_label: "contraction norm".into(),
            series: vec![
                Series {
                    label: "‖I − G_a G_n⁻¹‖₂".into(),
                    points: contraction,
                    color: PALETTE[0],
                    look: Look::LinePoints,
                },
                series("1 (limit)", &[lo, hi], &[1.0, 1.0], GREY, Look::Dashed),
            ],
            ..Panel::default()
        },
    ];
    save(dir, "sweep", 2, &panels)
}
