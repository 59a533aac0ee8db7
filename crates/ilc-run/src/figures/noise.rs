//! Figures of noisy runs: per run, the band of the true error over the Monte Carlo seeds
//! (5 %, 50 %, 95 %) beside the measured median; and all runs' true medians together.
use super::{categorical, save, series, Look, Panel, GREY};
use crate::methods::RunSpec;
use crate::noise::MonteCarlo;
use crate::record::RunResult;
use anyhow::Result;
use std::path::{Path, PathBuf};

fn label(specs: &[RunSpec], r: &RunResult) -> String {
    specs.iter().find(|s| s.name == r.name).map_or_else(
        || r.name.clone(),
        |s| format!("{} ({})", s.method.shown().legend, r.name),
    )
}

/// `noise_<run>` per run with Monte Carlo statistics, and `noise_all`.
///
/// # Errors
/// Drawing or I/O errors.
pub fn noise_figures(dir: &Path, specs: &[RunSpec], runs: &[RunResult]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let stats: Vec<(&RunResult, MonteCarlo)> = runs
        .iter()
        .filter_map(|r| Some((r, r.extra::<MonteCarlo>("monte_carlo")?)))
        .collect();
    let ks = |n: usize| -> Vec<f64> { (0..n).map(|k| k as f64).collect() };
    for (i, (r, mc)) in stats.iter().enumerate() {
        let k = ks(mc.true_error_p50.len());
        let colour = categorical(i, stats.len());
        let panel = Panel {
            title: format!("{}: true error over {} seeds", label(specs, r), mc.seeds),
            x_label: "iteration (MPC: trial)".into(),
            y_label: "‖r − y‖₂".into(),
            series: vec![
                series("true, 95 %", &k, &mc.true_error_p95, colour, Look::Dashed),
                series("true, median", &k, &mc.true_error_p50, colour, Look::Line),
                series("true, 5 %", &k, &mc.true_error_p05, colour, Look::Dashed),
                series(
                    "measured, median",
                    &k,
                    &mc.measured_error_p50,
                    GREY,
                    Look::Line,
                ),
            ],
            log_y: true,
            ..Panel::default()
        };
        files.extend(save(dir, &format!("noise_{}", r.name), 1, &[panel])?);
    }
    if !stats.is_empty() {
        let panel = Panel {
            title: "All runs: median true error over the seeds".into(),
            x_label: "iteration (MPC: trial)".into(),
            y_label: "‖r − y_true‖₂".into(),
            series: stats
                .iter()
                .enumerate()
                .map(|(i, (r, mc))| {
                    series(
                        &label(specs, r),
                        &ks(mc.true_error_p50.len()),
                        &mc.true_error_p50,
                        categorical(i, stats.len()),
                        Look::Line,
                    )
                })
                .collect(),
            log_y: true,
            ..Panel::default()
        };
        files.extend(save(dir, "noise_all", 1, &[panel])?);
    }
    Ok(files)
}
