//! Figures (SVG and PNG, plotters with an embedded DejaVu font): the reference (seed Fig. 2),
//! MPC tracking (Fig. 7), convergence of each law on a log axis (Figs. 11, 12, 14), all laws
//! together, XY trajectories at iterations 0, 1 and last, and the sweep figure.
use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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

/// matplotlib's tab20, for more series than [`PALETTE`] has colours (every run its own).
const TAB20: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(174, 199, 232),
    RGBColor(255, 127, 14),
    RGBColor(255, 187, 120),
    RGBColor(44, 160, 44),
    RGBColor(152, 223, 138),
    RGBColor(214, 39, 40),
    RGBColor(255, 152, 150),
    RGBColor(148, 103, 189),
    RGBColor(197, 176, 213),
    RGBColor(140, 86, 75),
    RGBColor(196, 156, 148),
    RGBColor(227, 119, 194),
    RGBColor(247, 182, 210),
    RGBColor(127, 127, 127),
    RGBColor(199, 199, 199),
    RGBColor(188, 189, 34),
    RGBColor(219, 219, 141),
    RGBColor(23, 190, 207),
    RGBColor(158, 218, 229),
];

/// The colour of series `i` of `n` categories (runs): [`PALETTE`] up to 8, tab20 up to 20,
/// beyond that the viridis map, so that no two runs share a colour.
pub(crate) fn categorical(i: usize, n: usize) -> RGBColor {
    match n {
        0..=8 => PALETTE[i % 8],
        9..=20 => TAB20[i % 20],
        _ => viridis(i as f64 / (n - 1) as f64),
    }
}

/// The viridis colour map at t ∈ [0, 1] (0 dark purple, 1 yellow), linear between nine of
/// its samples.
pub(crate) fn viridis(t: f64) -> RGBColor {
    const V: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (72.0, 40.0, 120.0),
        (62.0, 73.0, 137.0),
        (49.0, 104.0, 142.0),
        (38.0, 130.0, 142.0),
        (31.0, 158.0, 137.0),
        (53.0, 183.0, 121.0),
        (110.0, 206.0, 88.0),
        (253.0, 231.0, 37.0),
    ];
    let x = if t.is_finite() {
        t.clamp(0.0, 1.0) * 8.0
    } else {
        0.0
    };
    let i = (x.floor() as usize).min(7);
    let f = x - i as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f).round().clamp(0.0, 255.0) as u8;
    let (a, b) = (V[i], V[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The colour of iteration k of a run whose iterations run to `last`: light (early) to dark
/// (late) along viridis, so the order reads at a glance.
pub(crate) fn iteration_color(k: usize, last: usize) -> RGBColor {
    // Not the yellow end: it vanishes on white.
    viridis(0.85 * (1.0 - k as f64 / last.max(1) as f64))
}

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
    /// Hollow circles, larger (waypoints a path must pass).
    Rings,
    /// A filled square (the start).
    Square,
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

/// Pixel sizes of a panel, at scale 1 (a PNG is drawn at a multiple).
const MARGIN: f64 = 12.0;
const X_LABEL_AREA: f64 = 45.0;
const Y_LABEL_AREA: f64 = 75.0;
const TITLE_HEIGHT: f64 = 30.0;
/// Width of the legend column right of the plot.
const LEGEND_WIDTH: f64 = 215.0;

/// Where a panel's data go on a `width` × `height` area at `scale`: the axis ranges, the
/// plotting rectangle's size in pixels, and the legend column's width. For an `equal` panel
/// the ranges are widened so that one unit is as many pixels on both axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// x range.
    pub x: (f64, f64),
    /// y range.
    pub y: (f64, f64),
    /// The plotting rectangle, pixels (width, height).
    pub plot: (f64, f64),
    /// The legend column, pixels (0 without a legend).
    pub legend: f64,
}

impl Layout {
    /// Pixels per unit on (x, y).
    pub fn pixels_per_unit(&self) -> (f64, f64) {
        (
            self.plot.0 / (self.x.1 - self.x.0),
            self.plot.1 / (self.y.1 - self.y.0),
        )
    }
}

/// The legend column's width for `panel` on an area `width` wide.
fn legend_width(panel: &Panel, width: f64, scale: f64) -> f64 {
    if panel.series.iter().any(|s| !s.label.is_empty()) {
        (LEGEND_WIDTH * scale).min(width / 2.0).floor()
    } else {
        0.0
    }
}

/// The axis ranges of `panel` on a plotting rectangle of `plot` pixels: its data's bounds,
/// for an `equal` panel widened so that one unit is as many pixels on both axes.
fn ranges(panel: &Panel, plot: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let ((mut x0, mut x1), (mut y0, mut y1)) = bounds(panel);
    if panel.equal && !panel.log_y {
        // Widen the range of the axis with more pixels per unit.
        let (ux, uy) = (plot.0 / (x1 - x0), plot.1 / (y1 - y0));
        if ux > uy {
            let half = plot.0 / uy / 2.0;
            let c = (x0 + x1) / 2.0;
            (x0, x1) = (c - half, c + half);
        } else {
            let half = plot.1 / ux / 2.0;
            let c = (y0 + y1) / 2.0;
            (y0, y1) = (c - half, c + half);
        }
    }
    ((x0, x1), (y0, y1))
}

/// Draws `panels` as [`save`] does (the SVG, in memory) and returns where each panel's data
/// went: the axis ranges and the plotting rectangle that the drawing measured (for tests:
/// an x-y plane must have one scale on both axes).
///
/// # Errors
/// Drawing errors.
pub fn drawn_layouts(cols: usize, panels: &[Panel]) -> Result<Vec<Layout>> {
    ensure_font();
    let size = figure_size(cols, panels.len());
    let mut svg = String::new();
    let mut layouts = Vec::new();
    draw_all(
        SVGBackend::with_string(&mut svg, size).into_drawing_area(),
        cols,
        panels,
        1.0,
        Some(&mut layouts),
    )?;
    Ok(layouts)
}

macro_rules! draw_body {
    ($chart:expr, $panel:expr, $scale:expr) => {{
        let chart = &mut $chart;
        let px = |v: f64| (v * $scale).round() as u32;
        chart
            .configure_mesh()
            .x_desc($panel.x_label.as_str())
            .y_desc($panel.y_label.as_str())
            .label_style((FONT, px(15.0)))
            .axis_desc_style((FONT, px(16.0)))
            .x_labels(7)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215).stroke_width(px(1.0)))
            .axis_style(GREY.stroke_width(px(1.0)))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for s in &$panel.series {
            let color = s.color;
            let style = color.stroke_width(px(2.0));
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite() && (!$panel.log_y || *y > 0.0));
            // Segment by segment: plotters joins a thick polyline with miter joins, which
            // shoot far out of the axes at the sharp turns of a noisy history.
            let segments = |pts: Vec<(f64, f64)>| {
                (1..pts.len())
                    .map(|i| PathElement::new(vec![pts[i - 1], pts[i]], style))
                    .collect::<Vec<_>>()
            };
            match s.look {
                Look::Line => chart
                    .draw_series(segments(pts.collect()))
                    .map(|_| ())
                    .map_err(|e| anyhow!("{e}"))?,
                Look::Dashed => chart
                    .draw_series(DashedLineSeries::new(pts, px(8.0), px(5.0), style))
                    .map(|_| ())
                    .map_err(|e| anyhow!("{e}"))?,
                Look::LinePoints => {
                    let pts: Vec<(f64, f64)> = pts.collect();
                    chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, px(3.0), color.filled())))
                        .map_err(|e| anyhow!("{e}"))?;
                    chart
                        .draw_series(segments(pts))
                        .map(|_| ())
                        .map_err(|e| anyhow!("{e}"))?
                }
                Look::Markers => chart
                    .draw_series(pts.map(|p| Circle::new(p, px(6.0), color.filled())))
                    .map(|_| ())
                    .map_err(|e| anyhow!("{e}"))?,
                Look::Rings => chart
                    .draw_series(pts.map(|p| Circle::new(p, px(9.0), color.stroke_width(px(2.5)))))
                    .map(|_| ())
                    .map_err(|e| anyhow!("{e}"))?,
                Look::Square => chart
                    .draw_series(pts.map(|p| {
                        EmptyElement::at(p)
                            + Rectangle::new(
                                [
                                    (-(px(6.0) as i32), -(px(6.0) as i32)),
                                    (px(6.0) as i32, px(6.0) as i32),
                                ],
                                color.filled(),
                            )
                    }))
                    .map(|_| ())
                    .map_err(|e| anyhow!("{e}"))?,
            }
        }
    }};
}

/// The legend, outside the data: one row per labelled series, its line or marker and text.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    scale: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let px = |v: f64| (v * scale).round() as i32;
    let font = (FONT, px(14.0) as u32).into_font().color(&BLACK);
    let row = px(22.0);
    let mut y = px(TITLE_HEIGHT + MARGIN + 8.0);
    for s in panel.series.iter().filter(|s| !s.label.is_empty()) {
        let (x0, x1) = (px(6.0), px(32.0));
        let mid = (x0 + x1) / 2;
        let stroke = s.color.stroke_width(px(2.0) as u32);
        let drawn = match s.look {
            Look::Line | Look::LinePoints => {
                area.draw(&PathElement::new(vec![(x0, y), (x1, y)], stroke))
            }
            Look::Dashed => {
                let dash = (x1 - x0) / 5;
                (0..3)
                    .map(|i| {
                        let a = x0 + 2 * i * dash;
                        area.draw(&PathElement::new(vec![(a, y), (a + dash, y)], stroke))
                    })
                    .find(Result::is_err)
                    .unwrap_or(Ok(()))
            }
            Look::Markers => area.draw(&Circle::new((mid, y), px(5.0), s.color.filled())),
            Look::Rings => area.draw(&Circle::new(
                (mid, y),
                px(7.0),
                s.color.stroke_width(px(2.0) as u32),
            )),
            Look::Square => area.draw(&Rectangle::new(
                [(mid - px(5.0), y - px(5.0)), (mid + px(5.0), y + px(5.0))],
                s.color.filled(),
            )),
        };
        drawn.map_err(|e| anyhow!("{e}"))?;
        area.draw(&Text::new(
            s.label.clone(),
            (x1 + px(6.0), y - px(8.0)),
            font.clone(),
        ))
        .map_err(|e| anyhow!("{e}"))?;
        y += row;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    scale: f64,
    layouts: Option<&mut Vec<Layout>>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, _) = area.dim_in_pixel();
    let legend = legend_width(panel, f64::from(w), scale);
    let (plot_area, legend_area) = area.split_horizontally(w - legend as u32);
    let px = |v: f64| (v * scale).round() as u32;
    let (title_area, body) = plot_area.split_vertically(px(TITLE_HEIGHT));
    let (tw, th) = title_area.dim_in_pixel();
    title_area
        .draw(&Text::new(
            panel.title.clone(),
            (tw as i32 / 2, th as i32 / 2),
            (FONT, px(20.0))
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(|e| anyhow!("{e}"))?;
    let mut builder = ChartBuilder::on(&body);
    builder
        .margin(px(MARGIN))
        .x_label_area_size(px(X_LABEL_AREA))
        .y_label_area_size(px(Y_LABEL_AREA));
    // The plotting rectangle as plotters lays it out (building draws nothing), so that an
    // equal-scale panel is exact to the pixel.
    let measured = builder
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)
        .map_err(|e| anyhow!("{e}"))?
        .plotting_area()
        .dim_in_pixel();
    let plot = (f64::from(measured.0), f64::from(measured.1));
    let ((x0, x1), (y0, y1)) = ranges(panel, plot);
    if let Some(out) = layouts {
        out.push(Layout {
            x: (x0, x1),
            y: (y0, y1),
            plot,
            legend,
        });
    }
    if panel.log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| anyhow!("{e}"))?;
        draw_body!(chart, panel, scale);
    } else {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        draw_body!(chart, panel, scale);
    }
    if legend > 0.0 {
        draw_legend(&legend_area, panel, scale)?;
    }
    Ok(())
}

fn draw_all<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    cols: usize,
    panels: &[Panel],
    scale: f64,
    mut layouts: Option<&mut Vec<Layout>>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    // A bitmap is drawn at scale > 1 on a canvas that is white already (see `png`).
    if scale <= 1.0 {
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    }
    let rows = panels.len().div_ceil(cols.max(1));
    let areas = root.split_evenly((rows, cols.max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel, scale, layouts.as_deref_mut())?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// The size of a figure of `panels` in `cols` columns at scale 1, pixels.
pub fn figure_size(cols: usize, n_panels: usize) -> (u32, u32) {
    let rows = n_panels.div_ceil(cols.max(1)) as u32;
    (PANEL_WIDTH * cols.max(1) as u32, PANEL_HEIGHT * rows)
}

/// One panel's size at scale 1: 560 × 420 for the plot, plus the legend column.
const PANEL_WIDTH: u32 = 560 + LEGEND_WIDTH as u32;
const PANEL_HEIGHT: u32 = 420;
/// The PNG is the SVG's drawing at its size, anti-aliased by drawing at 2× and averaging each
/// 2 × 2 block (plotters' bitmap backend draws without anti-aliasing). At 2× output (a 4×
/// canvas) the seed's figures took 0.3–0.4 s and CI's test stage 2 minutes more.
const PNG_SCALE: u32 = 1;
const SUPERSAMPLE: u32 = 2;

/// Draws `panels` (in a grid of `cols` columns) to `<base>.svg` and `<base>.png` (the same
/// drawing, anti-aliased), each through a temporary file and a rename.
///
/// # Errors
/// Drawing or I/O errors.
pub fn save(dir: &Path, name: &str, cols: usize, panels: &[Panel]) -> Result<Vec<PathBuf>> {
    ensure_font();
    let size = figure_size(cols, panels.len());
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
                1.0,
                None,
            )
        } else {
            png(&tmp, size, cols, panels)
        };
        if let Err(e) = drawn.and_then(|_| std::fs::rename(&tmp, &path).map_err(Into::into)) {
            std::fs::remove_file(&tmp).ok();
            return Err(e.context(format!("drawing {}", path.display())));
        }
        out.push(path);
    }
    Ok(out)
}

/// The mean of each `s` × `s` block of the RGB image `big` (`w` pixels wide): an
/// `ow` × `oh` image.
fn downsample(big: &[u8], w: usize, ow: usize, oh: usize, s: usize) -> Vec<u8> {
    let mut small = vec![0u8; ow * oh * 3];
    let mut sums = vec![0u32; ow * 3];
    let (n, half) = ((s * s) as u32, (s * s / 2) as u32);
    for (oy, out_row) in small.chunks_exact_mut(ow * 3).enumerate() {
        sums.fill(0);
        for dy in 0..s {
            let row = &big[(oy * s + dy) * w * 3..][..ow * s * 3];
            for (px, sum) in row.chunks_exact(3 * s).zip(sums.chunks_exact_mut(3)) {
                for block in px.chunks_exact(3) {
                    sum[0] += u32::from(block[0]);
                    sum[1] += u32::from(block[1]);
                    sum[2] += u32::from(block[2]);
                }
            }
        }
        for (o, sum) in out_row.iter_mut().zip(&sums) {
            *o = ((sum + half) / n) as u8;
        }
    }
    small
}

/// The PNG: drawn at PNG_SCALE · SUPERSAMPLE, each SUPERSAMPLE² block averaged.
fn png(path: &Path, size: (u32, u32), cols: usize, panels: &[Panel]) -> Result<()> {
    let k = PNG_SCALE * SUPERSAMPLE;
    let (w, h) = (size.0 * k, size.1 * k);
    // White already: plotters' fill of a bitmap goes pixel by pixel, a memset does not.
    let mut big = vec![255u8; (w * h * 3) as usize];
    draw_all(
        BitMapBackend::with_buffer(&mut big, (w, h)).into_drawing_area(),
        cols,
        panels,
        f64::from(k),
        None,
    )?;
    let (ow, oh) = (size.0 * PNG_SCALE, size.1 * PNG_SCALE);
    let small = downsample(
        &big,
        w as usize,
        ow as usize,
        oh as usize,
        SUPERSAMPLE as usize,
    );
    // Fast compression: the default level took about as long as the drawing.
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, ow, oh);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&small)?;
    writer.finish()?;
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(xs: &[f64], ys: &[f64]) -> Panel {
        Panel {
            title: "x-y".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![series("path", xs, ys, PALETTE[0], Look::Line)],
            equal: true,
            ..Panel::default()
        }
    }

    /// One metre is as many pixels on both axes, measured on the drawing itself (its
    /// plotting rectangle as plotters laid it out), for wide, tall and square data, one
    /// panel and three in a row (the reference figure's shape).
    #[test]
    fn x_y_planes_have_one_scale_on_both_axes() {
        let wide = plane(&[-3.0, 3.0], &[0.0, 0.5]);
        let tall = plane(&[0.0, 0.1], &[-2.0, 2.0]);
        let circle: Vec<(f64, f64)> = (0..200)
            .map(|k| {
                let t = k as f64 / 199.0 * std::f64::consts::TAU;
                (t.cos() - 1.0, t.sin())
            })
            .collect();
        let (cx, cy): (Vec<f64>, Vec<f64>) = circle.into_iter().unzip();
        let round = plane(&cx, &cy);
        for (cols, panels) in [
            (1, vec![wide.clone()]),
            (1, vec![tall.clone()]),
            (1, vec![round.clone()]),
            (3, vec![wide, tall, round]),
        ] {
            let layouts = drawn_layouts(cols, &panels).expect("drawn");
            assert_eq!(layouts.len(), panels.len());
            for l in layouts {
                let (ux, uy) = l.pixels_per_unit();
                assert!(
                    (ux - uy).abs() <= 1e-9 * ux,
                    "{ux} vs {uy} px per unit: {l:?}"
                );
                assert!(l.plot.0 > 100.0 && l.plot.1 > 100.0, "{l:?}");
                assert!(l.legend > 0.0, "the legend has its own column");
            }
        }
    }

    #[test]
    fn iterations_go_light_to_dark() {
        let lum =
            |c: RGBColor| 0.299 * f64::from(c.0) + 0.587 * f64::from(c.1) + 0.114 * f64::from(c.2);
        let l: Vec<f64> = (0..=8).map(|k| lum(iteration_color(k, 8))).collect();
        assert!(l.windows(2).all(|w| w[0] > w[1]), "{l:?}");
        assert_ne!(categorical(0, 12), categorical(8, 12));
        let all: std::collections::HashSet<(u8, u8, u8)> = (0..12)
            .map(|i| {
                let c = categorical(i, 12);
                (c.0, c.1, c.2)
            })
            .collect();
        assert_eq!(all.len(), 12, "every run its own colour");
    }
}
