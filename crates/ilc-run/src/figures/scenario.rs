//! The figures of `ilc run`: reference, MPC tracking, XY trajectories, convergence.
use super::{
    categorical, channel, iteration_color, save, series, Look, Panel, Series, GREY, PALETTE,
};
use crate::methods::RunSpec;
use crate::record::RunResult;
use crate::scenario::Scenario;
use anyhow::Result;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

/// A figure to draw: its file name (without extension), columns and panels.
struct Figure {
    name: String,
    cols: usize,
    panels: Vec<Panel>,
}

impl Figure {
    fn new(name: impl Into<String>, cols: usize, panels: Vec<Panel>) -> Self {
        Self {
            name: name.into(),
            cols,
            panels,
        }
    }
}

/// The legend of a run: its method's short label and its name.
fn law_label(specs: &[RunSpec], r: &RunResult) -> String {
    let k = specs
        .iter()
        .find(|s| s.name == r.name)
        .map_or(r.kind, |s| s.method.shown().legend);
    format!("{k} ({})", r.name)
}

/// Whether a run's method learns (MPC does not).
fn learns(specs: &[RunSpec], r: &RunResult) -> bool {
    specs
        .iter()
        .find(|s| s.name == r.name)
        .is_none_or(|s| s.method.learns())
}

/// The snapshots an x-y figure draws: all of up to 12 (a nonlinear run keeps every
/// iteration's), else iterations 0, 1, 2, 4, 8, … and the last, so that the plot stays legible.
fn drawn(snaps: &[ilc_laws::Snapshot]) -> Vec<&ilc_laws::Snapshot> {
    if snaps.len() <= 12 {
        return snaps.iter().collect();
    }
    let last = snaps.len() - 1;
    let mut picked: Vec<usize> = std::iter::once(0)
        .chain(std::iter::successors(Some(1_usize), |i| i.checked_mul(2)).take_while(|&i| i < last))
        .collect();
    picked.push(last);
    picked.iter().map(|&i| &snaps[i]).collect()
}

/// The reference as drawn: a line, or for a points task only its points (markers), per
/// output channel `j` of `p` against `x` (None: against channel 0, an x-y plot of channel 1).
fn reference_series(
    scenario: &Scenario,
    label: &str,
    x: &[f64],
    j: usize,
    color: RGBColor,
    look: Look,
) -> Series {
    let p = scenario.nominal_model.n_outputs();
    let y_ref = scenario.reference.lifted();
    let y = channel(y_ref, p, j);
    match scenario.reference.selection() {
        None => series(label, x, &y, color, look),
        Some(sel) => {
            let steps: Vec<usize> = sel.rows().iter().map(|r| r / p).collect();
            let mut steps = steps;
            steps.dedup();
            let xs: Vec<f64> = steps.iter().map(|&i| x[i]).collect();
            let ys: Vec<f64> = steps.iter().map(|&i| y[i]).collect();
            series(&format!("{label} points"), &xs, &ys, color, Look::Markers)
        }
    }
}

/// The marks of an x-y plane: the collocation's waypoints (rings) and the start, the output
/// of x₀ (a square).
fn plane_marks(scenario: &Scenario) -> Vec<Series> {
    let mut marks = Vec::new();
    if let crate::scenario::InitialInputSpec::Collocation { waypoints, .. } =
        &scenario.spec.initial_input
    {
        let pts: Vec<(f64, f64)> = waypoints
            .iter()
            .filter(|w| w.position.len() >= 2)
            .map(|w| (w.position[0], w.position[1]))
            .collect();
        if !pts.is_empty() {
            marks.push(Series {
                label: "waypoints".into(),
                points: pts,
                color: RGBColor(214, 39, 40),
                look: Look::Rings,
            });
        }
    }
    let sys = &scenario.nominal_model;
    if sys.n_outputs() == 2 && scenario.x0.len() == sys.n_states() {
        let c = sys.c();
        let y0: Vec<f64> = (0..2)
            .map(|i| {
                (0..sys.n_states())
                    .map(|j| c[(i, j)] * scenario.x0[j])
                    .sum()
            })
            .collect();
        marks.push(Series {
            label: "start".into(),
            points: vec![(y0[0], y0[1])],
            color: RGBColor(0, 0, 0),
            look: Look::Square,
        });
    }
    marks
}

/// All figures of a `run`.
///
/// # Errors
/// Drawing or I/O errors.
pub fn scenario_figures(
    dir: &Path,
    scenario: &Scenario,
    specs: &[RunSpec],
    runs: &[RunResult],
) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let mut jobs: Vec<Figure> = Vec::new();
    let c = &scenario.spec;
    let p = scenario.nominal_model.n_outputs();
    let window = scenario.reference.window();
    let t: Vec<f64> = (0..window.n_steps)
        .map(|i| window.step(i) as f64 * c.dt)
        .collect();
    let y_ref = scenario.reference.lifted();
    let names: Vec<String> = if p == 2 {
        vec!["x".into(), "y".into()]
    } else {
        (0..p).map(|j| format!("y{j}")).collect()
    };
    // Reference (Fig. 2).
    let mut panels = Vec::new();
    if let Some(circle) = c.reference.as_circle() {
        let period = c.steps as f64 * c.dt;
        let om: Vec<f64> = t.iter().map(|&s| circle.angular_rate(s, period)).collect();
        let th: Vec<f64> = t.iter().map(|&s| circle.angle(s, period)).collect();
        panels.push(Panel {
            title: "Reference: ω and θ".into(),
            x_label: "t [s]".into(),
            y_label: "ω [rad/s], θ [rad]".into(),
            series: vec![
                series("ω", &t, &om, PALETTE[0], Look::Line),
                series("θ", &t, &th, PALETTE[1], Look::Line),
            ],
            ..Panel::default()
        });
    }
    panels.push(Panel {
        title: "Reference: outputs vs t".into(),
        x_label: "t [s]".into(),
        y_label: "position".into(),
        series: (0..p)
            .map(|j| reference_series(scenario, &names[j], &t, j, PALETTE[j % 8], Look::Line))
            .collect(),
        ..Panel::default()
    });
    if p == 2 {
        panels.push(Panel {
            title: "Reference: X-Y plane".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: std::iter::once(reference_series(
                scenario,
                "reference",
                &channel(y_ref, 2, 0),
                1,
                PALETTE[0],
                Look::Line,
            ))
            .chain(plane_marks(scenario))
            .collect(),
            equal: true,
            ..Panel::default()
        });
    }
    let cols = panels.len();
    jobs.push(Figure::new("reference", cols, panels));

    // MPC tracking (Fig. 7) and XY trajectories.
    for r in runs.iter().filter(|r| r.ok()) {
        let Some(last) = r.trace.snapshots.last() else {
            continue;
        };
        if !learns(specs, r) {
            let mut panels: Vec<Panel> = (0..p)
                .map(|j| Panel {
                    title: format!("MPC tracking: {} vs t", names[j]),
                    x_label: "t [s]".into(),
                    y_label: names[j].clone(),
                    series: vec![
                        series("reference", &t, &channel(y_ref, p, j), GREY, Look::Dashed),
                        series(
                            "MPC on the actual plant",
                            &t,
                            &channel(&last.y, p, j),
                            PALETTE[1],
                            Look::Line,
                        ),
                    ],
                    ..Panel::default()
                })
                .collect();
            if p == 2 {
                panels.push(Panel {
                    title: "MPC tracking: X-Y plane".into(),
                    x_label: "x".into(),
                    y_label: "y".into(),
                    series: vec![
                        series(
                            "reference",
                            &channel(y_ref, 2, 0),
                            &channel(y_ref, 2, 1),
                            GREY,
                            Look::Dashed,
                        ),
                        series(
                            "MPC",
                            &channel(&last.y, 2, 0),
                            &channel(&last.y, 2, 1),
                            PALETTE[1],
                            Look::Line,
                        ),
                    ]
                    .into_iter()
                    .chain(plane_marks(scenario))
                    .collect(),
                    equal: true,
                    ..Panel::default()
                });
            }
            let cols = panels.len();
            jobs.push(Figure::new(format!("mpc_{}", r.name), cols, panels));
            continue;
        }
        if p == 2 {
            let mut s = Vec::with_capacity(r.trace.snapshots.len() + 1);
            // A law over a task list: each trial drove its own path, named in the legend.
            let tasks: Vec<String> = r.extra("references").unwrap_or_default();
            let path_of = |k: usize| match tasks.len() {
                0 | 1 => String::new(),
                n => format!(" ({})", tasks[k % n]),
            };
            let snaps = drawn(&r.trace.snapshots);
            let last_k = snaps.last().map_or(0, |x| x.iteration);
            let best = r.best().map(|b| b.0);
            for snap in snaps {
                let k = snap.iteration;
                let role = match (k == 0, Some(k) == best, k == last_k) {
                    (true, _, _) => " (first)",
                    (_, true, true) => " (best, last)",
                    (_, true, _) => " (best)",
                    (_, _, true) => " (last)",
                    _ => "",
                };
                s.push(series(
                    &format!("iteration {k}{role}{}", path_of(k)),
                    &channel(&snap.y, 2, 0),
                    &channel(&snap.y, 2, 1),
                    iteration_color(k, last_k),
                    Look::Line,
                ));
            }
            // Drawn last, so that it stays visible on top of a converged trajectory.
            s.push(reference_series(
                scenario,
                "reference",
                &channel(y_ref, 2, 0),
                1,
                RGBColor(0, 0, 0),
                Look::Dashed,
            ));
            s.extend(plane_marks(scenario));
            let panel = Panel {
                title: format!("{}: X-Y trajectories", law_label(specs, r)),
                x_label: "x".into(),
                y_label: "y".into(),
                series: s,
                equal: true,
                ..Panel::default()
            };
            jobs.push(Figure::new(format!("xy_{}", r.name), 1, vec![panel]));
        }
    }

    // Convergence (Figs. 11, 12, 14) and all together.
    let learning: Vec<&RunResult> = runs.iter().filter(|r| r.ok() && learns(specs, r)).collect();
    if !learning.is_empty() {
        jobs.push(inputs_figure(scenario, specs, &learning));
    }
    // A noisy run without a tolerance has tolerance 0: no line (and none on a log axis).
    let tol_line = |n: usize, tol: f64| {
        series(
            &format!("tolerance {tol}"),
            &[0.0, n.max(1) as f64],
            &if tol > 0.0 {
                vec![tol, tol]
            } else {
                Vec::new()
            },
            GREY,
            Look::Dashed,
        )
    };
    for (i, r) in learning.iter().enumerate() {
        let k: Vec<f64> = (0..r.error_norms().len()).map(|k| k as f64).collect();
        let panel = Panel {
            title: format!("{}: convergence", law_label(specs, r)),
            x_label: "iteration".into(),
            y_label: "‖e‖₂".into(),
            series: vec![
                series(
                    "‖e‖₂",
                    &k,
                    r.error_norms(),
                    categorical(i, learning.len()),
                    if r.error_norms().len() <= 30 {
                        Look::LinePoints
                    } else {
                        Look::Line
                    },
                ),
                tol_line(r.error_norms().len().saturating_sub(1), r.tolerance),
            ],
            log_y: true,
            ..Panel::default()
        };
        jobs.push(Figure::new(
            format!("convergence_{}", r.name),
            1,
            vec![panel],
        ));
    }
    if !learning.is_empty() {
        let longest = learning
            .iter()
            .map(|r| r.error_norms().len())
            .max()
            .unwrap_or(1);
        let mut s: Vec<Series> = learning
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let k: Vec<f64> = (0..r.error_norms().len()).map(|k| k as f64).collect();
                series(
                    &law_label(specs, r),
                    &k,
                    r.error_norms(),
                    categorical(i, learning.len()),
                    Look::Line,
                )
            })
            .collect();
        if let Some(m) = runs.iter().find(|r| r.ok() && !learns(specs, r)) {
            s.push(series(
                &format!("{} (no learning)", law_label(specs, m)),
                &[0.0, (longest - 1) as f64],
                &[m.final_error(), m.final_error()],
                PALETTE[7],
                Look::Dashed,
            ));
        }
        s.push(tol_line(longest - 1, learning[0].tolerance));
        let panel = Panel {
            title: "All laws: ‖e‖₂ per iteration".into(),
            x_label: "iteration".into(),
            y_label: "‖e‖₂".into(),
            series: s,
            log_y: true,
            ..Panel::default()
        };
        jobs.push(Figure::new("convergence_all", 1, vec![panel]));
    }
    // The figures are independent: drawn on rayon's pool (the PNGs dominate the run's time).
    use rayon::prelude::*;
    let saved = jobs
        .par_iter()
        .map(|f| save(dir, &f.name, f.cols, &f.panels))
        .collect::<Result<Vec<_>>>()?;
    files.extend(saved.into_iter().flatten());
    if scenario.spec.noise.is_some() {
        files.extend(super::noise::noise_figures(dir, specs, runs)?);
    }
    Ok(files)
}

/// The last input of every learning run per channel vs t, with the actual plant's
/// `input_limit` when it has one: the input a law converged to is a result to look at (an
/// "converged" input that chatters at many times the actuator's limit is a finding). With a
/// limit, a second row repeats the panels clipped at ±1.5·limit, where the feasible inputs
/// are readable next to the chatter.
fn inputs_figure(scenario: &Scenario, specs: &[RunSpec], learning: &[&RunResult]) -> Figure {
    let m = scenario.nominal_model.n_inputs();
    let dt = scenario.spec.dt;
    let limit = scenario.input_limit();
    let mut panels = Vec::new();
    let rows: &[Option<f64>] = if limit.is_some() {
        &[None, Some(1.5)]
    } else {
        &[None]
    };
    for clip in rows {
        for j in 0..m {
            let bound = limit.as_ref().map(|l| l[j]);
            let clip_at = clip.zip(bound).map(|(c, b)| c * b);
            let mut s: Vec<Series> = learning
                .iter()
                .enumerate()
                .filter_map(|(i, r)| {
                    let last = r.trace.snapshots.last()?;
                    let u: Vec<f64> = channel(&last.u, m, j)
                        .into_iter()
                        .map(|v| clip_at.map_or(v, |c| v.clamp(-c, c)))
                        .collect();
                    let t: Vec<f64> = (0..u.len()).map(|k| k as f64 * dt).collect();
                    let max = r
                        .max_abs_input()
                        .and_then(|v| v.get(j).copied())
                        .unwrap_or(f64::NAN);
                    Some(series(
                        &format!("{} (max |u| {})", law_label(specs, r), super::tick(max)),
                        &t,
                        &u,
                        categorical(i, learning.len()),
                        Look::Line,
                    ))
                })
                .collect();
            if let Some(b) = bound {
                let t_end = scenario.spec.steps.saturating_sub(1) as f64 * dt;
                let label = format!("input_limit ±{}", super::tick(b));
                for (v, label) in [(b, label.as_str()), (-b, "")] {
                    s.push(series(label, &[0.0, t_end], &[v, v], GREY, Look::Dashed));
                }
            }
            panels.push(Panel {
                title: match clip_at {
                    None => format!("Last input, channel {j}"),
                    Some(c) => format!("Last input, channel {j}, clipped at ±{}", super::tick(c)),
                },
                x_label: "t [s]".into(),
                y_label: format!("u{j}"),
                series: s,
                ..Panel::default()
            });
        }
    }
    Figure::new("inputs", m, panels)
}
