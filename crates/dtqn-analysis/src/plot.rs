//! Figures: learning curves with standard-error bands (one panel per domain), heatmaps and
//! attention bars, each written as PNG and SVG with plotters. Text uses the embedded DejaVu
//! Sans, so nothing depends on the fonts of the machine.

use crate::aggregate::AggPoint;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// What can go wrong while drawing.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The backend failed (file not writable, …).
    #[error("drawing {path}: {message}")]
    Draw {
        /// The file.
        path: String,
        /// The backend's message.
        message: String,
    },
    /// Nothing to draw.
    #[error("{0}: no data to plot")]
    Empty(String),
}

/// Registers the embedded DejaVu Sans as `sans-serif` (once); every drawing function here calls
/// it, other code drawing text with plotters calls it first.
pub fn register_fonts() {
    fonts();
}

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Registering a valid embedded font cannot fail; a failure would only lose the labels.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

/// The colour of the attention bars (DTQN's blue in the paper's figures).
const BAR_COLOR: RGBColor = RGBColor(31, 119, 180);

/// One curve.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Aggregated points.
    pub points: Vec<AggPoint>,
}

/// One panel (a domain).
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Horizontal axis.
    pub x: XAxis,
}

/// The horizontal axis of a learning curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum XAxis {
    /// Environment steps.
    Steps,
    /// Wall-clock hours.
    Hours,
}

/// A figure of learning curves.
#[derive(Clone, Debug)]
pub struct LineFigure {
    /// Panels, laid out in rows of up to four.
    pub panels: Vec<Panel>,
    /// Vertical axis label.
    pub y_label: String,
    /// Vertical range.
    pub y_range: (f64, f64),
}

const PANEL_W: u32 = 440;
const PANEL_H: u32 = 330;
/// What a panel needs beside its longest legend label: the vertical axis's labels, the margins,
/// the legend's line sample and padding.
const LEGEND_ROOM: u32 = 130;
/// The legend's font: the one it is drawn in and the one [`panel_width`] measures with.
const LEGEND_FONT: (&str, u32) = ("sans-serif", 12);

/// The width of each panel: [`PANEL_W`], or more where a legend label would not fit in it (a
/// run told apart by several settings has a long one), so that no label is cut off.
fn panel_width(fig: &LineFigure) -> u32 {
    let font = LEGEND_FONT.into_font();
    let longest = fig
        .panels
        .iter()
        .flat_map(|p| &p.series)
        .filter_map(|s| font.box_size(&legend_label(s)).ok())
        .map(|(w, _)| w)
        .max()
        .unwrap_or(0);
    PANEL_W.max(longest + LEGEND_ROOM)
}

/// A series' legend entry: its label and how many seeds its curve is the mean of ("DTQN (5
/// seeds)"), so that a figure says what it averages; a label that already names its seed (one
/// curve per run, `dtqn plot --per-seed`) is left as it is.
pub fn legend_label(s: &Series) -> String {
    let n = s.points.iter().map(|p| p.n).max().unwrap_or(0);
    if s.label.contains("(seed ") {
        return s.label.clone();
    }
    match n {
        1 => format!("{} (1 seed)", s.label),
        n => format!("{} ({n} seeds)", s.label),
    }
}

fn grid(n: usize) -> (usize, usize) {
    let cols = n.clamp(1, 4);
    (cols, n.div_ceil(cols).max(1))
}

fn err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw { path: path.display().to_string(), message: format!("{e:?}") }
}

fn x_of(p: &AggPoint, x: XAxis) -> f64 {
    match x {
        XAxis::Steps => p.step as f64,
        XAxis::Hours => p.hours,
    }
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &LineFigure,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (cols, rows) = grid(fig.panels.len());
    let areas = root.split_evenly((rows, cols));
    for (panel, area) in fig.panels.iter().zip(areas) {
        let xa = panel.x;
        let x_max = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| x_of(p, xa)))
            .fold(0.0f64, f64::max)
            .max(1e-9);
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(38)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..x_max, fig.y_range.0..fig.y_range.1)?;
        let x_desc = match xa {
            XAxis::Steps => "environment steps",
            XAxis::Hours => "wall-clock hours",
        };
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(&fig.y_label)
            .x_labels(5)
            .y_labels(6)
            .x_label_formatter(&|v| match xa {
                XAxis::Steps if x_max >= 1e6 => format!("{:.1}M", v / 1e6),
                XAxis::Steps if x_max >= 1e4 => format!("{:.0}k", v / 1e3),
                XAxis::Steps if x_max >= 1e3 => format!("{:.1}k", v / 1e3),
                XAxis::Steps => format!("{v:.0}"),
                XAxis::Hours => {
                    let decimals = (2.0 - x_max.log10().floor()).clamp(0.0, 6.0) as usize;
                    format!("{v:.decimals$}")
                }
            })
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 13))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for s in &panel.series {
            let upper = s.points.iter().map(|p| (x_of(p, xa), p.mean + p.stderr));
            let lower = s.points.iter().rev().map(|p| (x_of(p, xa), p.mean - p.stderr));
            let band: Vec<(f64, f64)> = upper.chain(lower).collect();
            if band.len() > 2 {
                chart.draw_series(std::iter::once(Polygon::new(band, s.color.mix(0.2))))?;
            }
            let color = s.color;
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().map(|p| (x_of(p, xa), p.mean)),
                    color.stroke_width(2),
                ))?
                .label(legend_label(s))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font(LEGEND_FONT)
            .draw()?;
    }
    root.present()
}

/// Writes `fig` as `stem.png` and `stem.svg`.
pub fn write_line_figure(fig: &LineFigure, stem: &Path) -> Result<(), PlotError> {
    if fig.panels.iter().all(|p| p.series.iter().all(|s| s.points.is_empty())) {
        return Err(PlotError::Empty(stem.display().to_string()));
    }
    fonts();
    let (cols, rows) = grid(fig.panels.len());
    let size = (panel_width(fig) * cols as u32, PANEL_H * rows as u32);
    let png = crate::stem::file(stem, "png");
    draw_lines(&BitMapBackend::new(&png, size).into_drawing_area(), fig).map_err(err(&png))?;
    let svg = crate::stem::file(stem, "svg");
    draw_lines(&SVGBackend::new(&svg, size).into_drawing_area(), fig).map_err(err(&svg))?;
    Ok(())
}

/// A square matrix shown as a heatmap, with its title.
#[derive(Clone, Debug)]
pub struct Heatmap {
    /// Title.
    pub title: String,
    /// Row-major values, `n × n`.
    pub values: Vec<f64>,
    /// Side.
    pub n: usize,
}

fn color_of(v: f64, lo: f64, hi: f64) -> RGBColor {
    let t = ((v - lo) / (hi - lo).max(1e-12)).clamp(0.0, 1.0);
    // A blue → white → red diverging scale.
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t) as u8;
    if t < 0.5 {
        let u = t * 2.0;
        RGBColor(lerp(33.0, 247.0, u), lerp(102.0, 247.0, u), lerp(172.0, 247.0, u))
    } else {
        let u = (t - 0.5) * 2.0;
        RGBColor(lerp(247.0, 178.0, u), lerp(247.0, 24.0, u), lerp(247.0, 43.0, u))
    }
}

fn draw_heatmaps<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    maps: &[Heatmap],
    range: (f64, f64),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (w, h) = root.dim_in_pixel();
    let (body, legend) = root.split_vertically(h - 34);
    // The colour scale: a bar from the low to the high end of `range`, labelled at both ends
    // and in the middle.
    let (x0, x1, y) = (w as i32 / 2 - 150, w as i32 / 2 + 150, 6);
    for i in 0..(x1 - x0) {
        let v = range.0 + (range.1 - range.0) * f64::from(i) / f64::from(x1 - x0);
        legend.draw(&Rectangle::new(
            [(x0 + i, y), (x0 + i + 1, y + 12)],
            color_of(v, range.0, range.1).filled(),
        ))?;
    }
    let style = ("sans-serif", 12);
    legend.draw(&Text::new(format!("{}", range.0), (x0 - 28, y), style))?;
    legend.draw(&Text::new(format!("{}", range.1), (x1 + 6, y), style))?;
    legend.draw(&Text::new(
        format!("{}", (range.0 + range.1) / 2.0),
        (w as i32 / 2 - 4, y + 14),
        style,
    ))?;
    let areas = body.split_evenly((1, maps.len()));
    for (m, area) in maps.iter().zip(areas) {
        let n = m.n as i32;
        let mut chart = ChartBuilder::on(&area)
            .caption(&m.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(36)
            .build_cartesian_2d(0..n, 0..n)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("position")
            .y_desc("position")
            .label_style(("sans-serif", 11))
            .draw()?;
        chart.draw_series((0..n).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| {
            let v = m.values[(i as usize) * m.n + j as usize];
            Rectangle::new([(j, i), (j + 1, i + 1)], color_of(v, range.0, range.1).filled())
        }))?;
    }
    root.present()
}

/// Writes heatmaps side by side (colour range `range`) as `stem.png` and `stem.svg`.
pub fn write_heatmaps(maps: &[Heatmap], range: (f64, f64), stem: &Path) -> Result<(), PlotError> {
    if maps.is_empty() {
        return Err(PlotError::Empty(stem.display().to_string()));
    }
    fonts();
    let size = (360 * maps.len() as u32, 414);
    let png = crate::stem::file(stem, "png");
    draw_heatmaps(&BitMapBackend::new(&png, size).into_drawing_area(), maps, range)
        .map_err(err(&png))?;
    let svg = crate::stem::file(stem, "svg");
    draw_heatmaps(&SVGBackend::new(&svg, size).into_drawing_area(), maps, range)
        .map_err(err(&svg))?;
    Ok(())
}

/// The attention of one episode: for each step `t` (a row), the head-averaged weights on the
/// observations `0..=t` of its window, with a small picture of each observation.
#[derive(Clone, Debug)]
pub struct AttentionBars {
    /// Title.
    pub title: String,
    /// `weights[t][j]`: weight of step `t` on observation `j ≤ t`.
    pub weights: Vec<Vec<f64>>,
    /// Weights below this are not drawn (the paper hides those below 0.2).
    pub threshold: f64,
    /// A thumbnail per observation: a small grid of colours (rows of cells).
    pub thumbnails: Vec<Vec<Vec<RGBColor>>>,
}

fn draw_attention<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    a: &AttentionBars,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let n = a.weights.len() as i32;
    let (title, body) = root.split_vertically(30);
    title.titled(&a.title, ("sans-serif", 16))?;
    let (thumbs, bars) = body.split_horizontally(70);
    let (tw, th) = thumbs.dim_in_pixel();
    let row_h = th as i32 / n.max(1);
    for (t, thumb) in a.thumbnails.iter().enumerate().take(n as usize) {
        let rows = thumb.len() as i32;
        let cols = thumb.first().map_or(1, Vec::len) as i32;
        let cell = ((row_h - 4) / rows.max(1)).min((tw as i32 - 30) / cols.max(1)).max(1);
        let y0 = t as i32 * row_h + 2;
        thumbs.draw(&Text::new(format!("{t}"), (2, y0 + row_h / 3), ("sans-serif", 11)))?;
        for (r, row) in thumb.iter().enumerate() {
            for (c, color) in row.iter().enumerate() {
                let (x, y) = (26 + c as i32 * cell, y0 + r as i32 * cell);
                thumbs.draw(&Rectangle::new([(x, y), (x + cell, y + cell)], color.filled()))?;
                thumbs.draw(&Rectangle::new([(x, y), (x + cell, y + cell)], BLACK.mix(0.3)))?;
            }
        }
    }
    let (bw, _) = bars.dim_in_pixel();
    let col_w = (bw as i32 - 10) / n.max(1);
    for (t, row) in a.weights.iter().enumerate() {
        let y_base = (t as i32 + 1) * row_h - 2;
        bars.draw(&PathElement::new(vec![(0, y_base), (bw as i32, y_base)], BLACK.mix(0.15)))?;
        for (j, &w) in row.iter().enumerate() {
            if w < a.threshold {
                continue;
            }
            let x = j as i32 * col_w + 2;
            let h = ((row_h - 4) as f64 * w.clamp(0.0, 1.0)) as i32;
            bars.draw(&Rectangle::new(
                [(x, y_base - h), (x + col_w - 2, y_base)],
                BAR_COLOR.filled(),
            ))?;
        }
    }
    root.present()
}

/// Writes attention bars as `stem.png` and `stem.svg`.
pub fn write_attention_bars(a: &AttentionBars, stem: &Path) -> Result<(), PlotError> {
    if a.weights.is_empty() {
        return Err(PlotError::Empty(stem.display().to_string()));
    }
    fonts();
    let n = a.weights.len() as u32;
    let size = (90 + 34 * n.max(8), 40 + 34 * n);
    let png = crate::stem::file(stem, "png");
    draw_attention(&BitMapBackend::new(&png, size).into_drawing_area(), a).map_err(err(&png))?;
    let svg = crate::stem::file(stem, "svg");
    draw_attention(&SVGBackend::new(&svg, size).into_drawing_area(), a).map_err(err(&svg))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20)) // IHDR's width and height
    }

    fn figure(labels: &[&str]) -> LineFigure {
        let point = |step| AggPoint { step, hours: 0.0, mean: 0.5, stderr: 0.1, n: 2 };
        let series = labels
            .iter()
            .map(|l| Series {
                label: l.to_string(),
                color: BLUE,
                points: vec![point(0), point(1000)],
            })
            .collect();
        LineFigure {
            panels: vec![Panel { title: "t".into(), series, x: XAxis::Steps }],
            y_label: "success".into(),
            y_range: (0.0, 1.0),
        }
    }

    #[test]
    fn the_legend_says_how_many_seeds_a_curve_averages() {
        let fig = figure(&["DTQN", "DTQN (seed 3)"]);
        let labels: Vec<String> = fig.panels[0].series.iter().map(legend_label).collect();
        assert_eq!(labels, ["DTQN (2 seeds)", "DTQN (seed 3)"]);
        let mut one = fig.panels[0].series[0].clone();
        one.points.iter_mut().for_each(|p| p.n = 1);
        assert_eq!(legend_label(&one), "DTQN (1 seed)");
    }

    /// A panel is as wide as its longest legend label needs, and no wider than the usual panel
    /// when the labels are short.
    #[test]
    fn a_long_legend_label_widens_the_panel_instead_of_being_cut_off() {
        let dir = tempfile::tempdir().unwrap();
        let short = dir.path().join("short");
        write_line_figure(&figure(&["DTQN", "DRQN"]), &short).unwrap();
        assert_eq!(png_size(&crate::stem::file(&short, "png")), (PANEL_W, PANEL_H));
        let label = "DTQN [buffer_capacity = 500000; lr = 0.0001; target_update_period = 10000]";
        let long = dir.path().join("long");
        write_line_figure(&figure(&["DTQN", label]), &long).unwrap();
        let (w, h) = png_size(&crate::stem::file(&long, "png"));
        fonts();
        let text_w = LEGEND_FONT.into_font().box_size(label).unwrap().0;
        assert!(
            w >= text_w + 100 && w > PANEL_W && h == PANEL_H,
            "{w}x{h} for a {text_w}-px label"
        );
    }
}
