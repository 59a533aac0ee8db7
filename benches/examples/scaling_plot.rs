//! Scaling figures for `docs/performance.md`: time against N on log-log axes, ours from
//! criterion's output (`target/criterion/**/new/estimates.json`, the median) and the Python
//! peer's from `bench_scaling.py`'s JSON where it ran.
//!
//! ```text
//! cargo bench -p ilc-bench --bench laws --bench riccati --bench opt
//! cargo run --release -p ilc-bench --example scaling_plot -- target/criterion target/peer-scaling.json docs/img
//! ```
//!
//! Writes `scaling_iteration.{svg,png}` (one iteration of each law) and
//! `scaling_setup.{svg,png}` (factorization, LQR gain, collocation) into the output folder.
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

type Series = Vec<(f64, f64)>;
type Res<T> = Result<T, Box<dyn Error>>;

const FONT: &str = "sans-serif";
// The same colours as the runner's figures.
use ilc_run::figures::PALETTE;

/// Criterion medians in seconds by full benchmark id (e.g. `iteration/mf/1000`).
fn criterion_medians(root: &Path) -> Res<BTreeMap<String, f64>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                if path.file_name().is_some_and(|n| n == "new") {
                    let (Ok(b), Ok(e)) = (
                        std::fs::read_to_string(path.join("benchmark.json")),
                        std::fs::read_to_string(path.join("estimates.json")),
                    ) else {
                        continue;
                    };
                    let (b, e): (Value, Value) =
                        (serde_json::from_str(&b)?, serde_json::from_str(&e)?);
                    if let (Some(id), Some(ns)) = (
                        b["full_id"].as_str(),
                        e["median"]["point_estimate"].as_f64(),
                    ) {
                        out.insert(id.to_string(), ns * 1e-9);
                    }
                } else {
                    stack.push(path);
                }
            }
        }
    }
    Ok(out)
}

/// The series `prefix/N` for every N found, sorted by N.
fn ours(medians: &BTreeMap<String, f64>, prefix: &str) -> Series {
    let mut s: Series = medians
        .iter()
        .filter_map(|(id, t)| {
            let n = id
                .strip_prefix(prefix)?
                .strip_prefix('/')?
                .parse::<f64>()
                .ok()?;
            Some((n, *t))
        })
        .collect();
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    s
}

/// The peer's `methods.<method>.<field>` for every N where `case` ran.
fn peer(doc: &Value, case: &str, method: &str, field: &[&str]) -> Series {
    let mut s: Series = doc["cases"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|c| c["case"] == case && c["status"] == "ok")
        .filter_map(|c| {
            let mut v = &c["methods"][method];
            for f in field {
                v = &v[*f];
            }
            Some((c["N"].as_f64()?, v.as_f64()?))
        })
        .collect();
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    s
}

struct Line {
    label: String,
    points: Series,
    dashed: bool,
}

fn line(label: &str, points: Series, dashed: bool) -> Line {
    Line {
        label: label.to_string(),
        points,
        dashed,
    }
}

fn draw<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, lines: &[Line]) -> Res<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE)?;
    let pts = lines.iter().flat_map(|l| l.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if x0 > x1 {
        return Err("no data to plot".into());
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (x0 / 1.5..x1 * 1.5).log_scale(),
            (y0 / 3.0..y1 * 3.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("N (time steps)")
        .y_desc("median time [s]")
        .label_style((FONT, 14))
        .x_labels(6)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(BLACK.mix(0.04))
        .draw()?;
    for (i, l) in lines.iter().enumerate() {
        if l.points.is_empty() {
            continue;
        }
        let color = PALETTE[i % PALETTE.len()];
        let style = ShapeStyle::from(&color).stroke_width(2);
        let series = if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(l.points.iter().copied(), style))?
        };
        series.label(l.label.as_str()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
        });
        if l.dashed {
            chart.draw_series(
                l.points
                    .iter()
                    .map(|p| TriangleMarker::new(*p, 5, color.filled())),
            )?;
        } else {
            chart.draw_series(l.points.iter().map(|p| Circle::new(*p, 3, color.filled())))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .draw()?;
    Ok(())
}

fn save(dir: &Path, name: &str, title: &str, lines: &[Line]) -> Res<Vec<PathBuf>> {
    let svg = dir.join(format!("{name}.svg"));
    let png = dir.join(format!("{name}.png"));
    {
        let root = SVGBackend::new(&svg, (900, 620)).into_drawing_area();
        draw(&root, title, lines)?;
        root.present()?;
    }
    {
        let root = BitMapBackend::new(&png, (900, 620)).into_drawing_area();
        draw(&root, title, lines)?;
        root.present()?;
    }
    Ok(vec![svg, png])
}

fn run() -> Res<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| PathBuf::from(args.get(i).map_or(default, String::as_str));
    let (criterion, peer_file, out) = (
        arg(0, "target/criterion"),
        arg(1, "target/peer-scaling.json"),
        arg(2, "docs/img"),
    );
    let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    let medians = criterion_medians(&criterion)?;
    if medians.is_empty() {
        return Err(format!("no criterion results under {}", criterion.display()).into());
    }
    let doc: Value = match std::fs::read_to_string(&peer_file) {
        Ok(text) => serde_json::from_str(&text)?,
        Err(e) => {
            eprintln!("{}: {e}; plotting ours only", peer_file.display());
            Value::Null
        }
    };
    let per_it = ["per_iteration_time_median_s"];
    let iteration = [
        line(
            "ILC-QP, LU reused",
            ours(&medians, "iteration/qp_lu"),
            false,
        ),
        line(
            "ILC-QP, recursion",
            ours(&medians, "iteration/qp_recursion"),
            false,
        ),
        line("ILC-LQR (dense K)", ours(&medians, "iteration/lqr"), false),
        line(
            "MF gradient (2 trials)",
            ours(&medians, "iteration/mf"),
            false,
        ),
        line("PD / D² (1 trial)", ours(&medians, "iteration/pd"), false),
        line(
            "Python ILC-QP (clarabel)",
            peer(&doc, "qp", "ilc_qp", &per_it),
            true,
        ),
        line(
            "Python ILC-LQR",
            peer(&doc, "lqr_svd", "ilc_lqr", &per_it),
            true,
        ),
        line(
            "Python MF",
            peer(&doc, "mf", "ilc_mf_as_written", &per_it),
            true,
        ),
    ];
    let setup = [
        line("LU of G", ours(&medians, "setup/lu"), false),
        line(
            "LQR gain, structured SVD",
            ours(&medians, "lqr/structured"),
            false,
        ),
        line("LQR gain, DARE", ours(&medians, "lqr/dare"), false),
        line(
            "collocation, closed form",
            ours(&medians, "collocation/solve/closed_form"),
            false,
        ),
        line(
            "collocation, clarabel",
            ours(&medians, "collocation/solve/default"),
            false,
        ),
        line(
            "Python LQR gain, SVD",
            peer(&doc, "lqr_svd", "ilc_lqr", &["setup_time_s"]),
            true,
        ),
        line(
            "Python LQR gain, scipy DARE",
            peer(&doc, "lqr_scipy", "ilc_lqr", &["setup_time_s"]),
            true,
        ),
        line(
            "Python collocation (clarabel)",
            peer(&doc, "dc", "dc", &["total_time_s"]),
            true,
        ),
    ];
    std::fs::create_dir_all(&out)?;
    let mut written = save(
        &out,
        "scaling_iteration",
        "One ILC iteration (trial + update), seed plant, dt = 0.05",
        &iteration,
    )?;
    written.extend(save(
        &out,
        "scaling_setup",
        "Setup: factorization, LQR gain, collocation",
        &setup,
    )?);
    for p in written {
        println!("{}", p.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("scaling_plot: {e}");
            ExitCode::FAILURE
        }
    }
}
