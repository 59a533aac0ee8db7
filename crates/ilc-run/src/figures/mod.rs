//! Figures (SVG and PNG, plotters with an embedded DejaVu font): the reference (seed Fig. 2),
//! MPC tracking (Fig. 7), convergence of each law on a log axis (Figs. 11, 12, 14), all laws
//! together, XY trajectories at iterations 0, 1 and last, and the sweep figure.
use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

mod noise;
mod scenario;
mod sweep;

pub use scenario::scenario_figures;
pub use sweep::sweep_figure;

const FONT: &str = "sans-serif";
/// The colours of the series, in order (matplotlib's tab10 colours).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
pub(crate) const GREY: RGBColor = RGBColor(90, 90, 90);

fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Look {
    /// Solid line.
    Line,
    /// Dashed line.
    Dashed,
    /// Line with dots.
    LinePoints,
    /// Filled circles only (the points of a point-to-point task).
    Markers,
}

/// One curve.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Style.
    pub look: Look,
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Same scale on both axes (XY plane).
    pub equal: bool,
}

/// A short tick label: up to 4 significant digits, no trailing zeros, exponent when tiny.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".into();
    }
    if !v.is_finite() {
        return format!("{v}");
    }
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let s = format!(
        "{:.*}",
        (3 - a.log10().floor() as i32).clamp(0, 6) as usize,
        v
    );
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0));
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    if !y0.is_finite() {
        (y0, y1) = if panel.log_y { (0.1, 1.0) } else { (0.0, 1.0) };
    }
    if panel.log_y {
        let (l0, l1) = (y0.log10(), y1.log10());
        let pad = ((l1 - l0) * 0.05).max(0.1);
        return (
            (x0, x1.max(x0 + 1.0)),
            (10f64.powf(l0 - pad), 10f64.powf(l1 + pad)),
        );
    }
    if panel.equal {
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let half = ((x1 - x0).max(y1 - y0) / 2.0).max(1e-9) * 1.1;
        return ((cx - half, cx + half), (cy - half, cy + half));
    }
    let px = ((x1 - x0) * 0.03).max(1e-9);
    let py = ((y1 - y0) * 0.08).max(1e-9);
    ((x0 - px, x1 + px), (y0 - py, y1 + py))
}

macro_rules! draw_body {
    ($chart:expr, $panel:expr) => {{
        let chart = &mut $chart;
        chart
            .configure_mesh()
            .x_desc($panel.x_label.as_str())
            .y_desc($panel.y_label.as_str())
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 16))
            .x_labels(7)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for s in &$panel.series {
            let color = s.color;
            let style = color.stroke_width(2);
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite() && (!$panel.log_y || *y > 0.0));
            let anno = match s.look {
                Look::Line => chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(|e| anyhow!("{e}"))?,
                Look::Dashed => chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, style))
                    .map_err(|e| anyhow!("{e}"))?,
                Look::LinePoints => chart
                    .draw_series(LineSeries::new(pts, style).point_size(3))
                    .map_err(|e| anyhow!("{e}"))?,
                Look::Markers => chart
                    .draw_series(pts.map(|p| Circle::new(p, 6, color.filled())))
                    .map_err(|e| anyhow!("{e}"))?,
            };
            // An empty label keeps a curve out of the legend (e.g. a bound's mirror line).
            if !s.label.is_empty() {
                anno.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
                });
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(GREY)
            .label_font((FONT, 15))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }};
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let ((x0, x1), (y0, y1)) = bounds(panel);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(panel.title.as_str(), (FONT, 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75);
    if panel.log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| anyhow!("{e}"))?;
        draw_body!(chart, panel);
    } else {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        draw_body!(chart, panel);
    }
    Ok(())
}

fn draw_all<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    cols: usize,
    panels: &[Panel],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let rows = panels.len().div_ceil(cols.max(1));
    let areas = root.split_evenly((rows, cols.max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel)?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Draws `panels` (in a grid of `cols` columns) to `<base>.svg` and `<base>.png`, each
/// through a temporary file and a rename.
///
/// # Errors
/// Drawing or I/O errors.
pub fn save(dir: &Path, name: &str, cols: usize, panels: &[Panel]) -> Result<Vec<PathBuf>> {
    ensure_font();
    let rows = panels.len().div_ceil(cols.max(1)) as u32;
    let size = (560 * cols as u32, 420 * rows);
    let pid = std::process::id();
    let mut out = Vec::new();
    for ext in ["svg", "png"] {
        let tmp = dir.join(format!(".{name}.tmp-{pid}.{ext}"));
        let path = dir.join(format!("{name}.{ext}"));
        let drawn = if ext == "svg" {
            draw_all(
                SVGBackend::new(&tmp, size).into_drawing_area(),
                cols,
                panels,
            )
        } else {
            draw_all(
                BitMapBackend::new(&tmp, size).into_drawing_area(),
                cols,
                panels,
            )
        };
        if let Err(e) = drawn.and_then(|_| std::fs::rename(&tmp, &path).map_err(Into::into)) {
            std::fs::remove_file(&tmp).ok();
            return Err(e.context(format!("drawing {}", path.display())));
        }
        out.push(path);
    }
    Ok(out)
}

pub(crate) fn channel(y: &[f64], p: usize, j: usize) -> Vec<f64> {
    y.iter().skip(j).step_by(p.max(1)).copied().collect()
}

pub(crate) fn series(label: &str, xs: &[f64], ys: &[f64], color: RGBColor, look: Look) -> Series {
    Series {
        label: label.into(),
        points: xs.iter().copied().zip(ys.iter().copied()).collect(),
        color,
        look,
    }
}
