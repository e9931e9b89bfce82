//! Plots: the shared drawing helpers (panels of line/point series, PNG or SVG by file
//! extension, an embedded font) and `hil plot`, time plots of trace columns.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::combinators::BindKeyPoints;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::ToolError;
use crate::trace::{self, Trace};

/// Most points drawn per series; longer series are reduced by min/max buckets.
pub const MAX_POINTS: usize = 4000;
/// Width of a plot image (pixels).
pub const WIDTH: u32 = 1400;
/// Height of one row of panels (pixels).
pub const ROW_HEIGHT: u32 = 330;

const FONT: &str = "sans-serif";
/// Colours by index: blue, red, green, orange, purple, brown, pale blue (a reference drawn
/// wide under another line).
const PALETTE: [RGBColor; 7] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(150, 195, 235),
];

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A line through the points (broken at NaN).
    Line,
    /// A dot at each point.
    Points,
}

/// One labelled series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Abscissae (unit of the panel's x axis).
    pub x: Vec<f64>,
    /// Ordinates (unit of the panel's y axis); NaN leaves a gap.
    pub y: Vec<f64>,
    /// Line or points.
    pub mark: Mark,
    /// Line width (pixels); 2 by default.
    pub width: u32,
    /// Palette index of the colour; `None`: the series' index in its panel.
    pub color: Option<usize>,
}

impl Series {
    /// A line series.
    pub fn line(label: impl Into<String>, x: &[f64], y: &[f64]) -> Series {
        Series {
            label: label.into(),
            x: x.to_vec(),
            y: y.to_vec(),
            mark: Mark::Line,
            width: 2,
            color: None,
        }
    }

    /// A point series.
    pub fn points(label: impl Into<String>, x: &[f64], y: &[f64]) -> Series {
        Series {
            mark: Mark::Points,
            ..Series::line(label, x, y)
        }
    }

    /// The same series drawn `width` pixels wide.
    pub fn width(self, width: u32) -> Series {
        Series {
            width: width.max(1),
            ..self
        }
    }

    /// The same series in palette colour `index`.
    pub fn color(self, index: usize) -> Series {
        Series {
            color: Some(index),
            ..self
        }
    }
}

/// One chart: title, axis labels, series, and log or linear axes.
///
/// Legends never sit on the data: when every panel of a figure has the same series (by
/// label), one legend goes under the figure's title; otherwise a panel with more than one
/// series gets its legend on its title line.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Label of the x axis (with unit).
    pub x_label: String,
    /// Label of the y axis (with unit).
    pub y_label: String,
    /// The series, drawn in order with the palette's colours.
    pub series: Vec<Series>,
    /// Logarithmic x axis (non-positive x are dropped).
    pub log_x: bool,
    /// Logarithmic y axis (non-positive y are dropped).
    pub log_y: bool,
    /// A smaller chart under this one with its own y scale and the same x axis (e.g. the
    /// error B − A under A and B); only its series and y label are used.
    pub residual: Option<Box<Panel>>,
}

impl Panel {
    /// Legend entries of the panel and its residual: (label, mark, palette index, width).
    fn legend_entries(&self) -> Vec<(String, Mark, usize, u32)> {
        let entries = |p: &Panel| -> Vec<(String, Mark, usize, u32)> {
            p.series
                .iter()
                .enumerate()
                .map(|(i, s)| (s.label.clone(), s.mark, s.color.unwrap_or(i), s.width))
                .collect()
        };
        let mut e = entries(self);
        if let Some(r) = &self.residual {
            e.extend(entries(r));
        }
        e
    }
}

/// Registers the embedded DejaVu Sans with plotters once (bitmap text needs it).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TTF shipped by the `dejavu` crate; failure would be a bug.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Height of a panel's title line (pixels).
const CAPTION: u32 = 26;
/// Height of the figure's legend line (pixels).
const LEGEND: u32 = 28;
/// Share of a cell's chart height given to a residual panel.
const RESIDUAL_SHARE: f64 = 0.36;

/// The image formats a plot is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PNG (`.png`).
    Png,
    /// SVG (`.svg`).
    Svg,
}

/// The format of a plot file by its extension; an input error naming the file otherwise
/// (a command that draws after a long run checks it first).
pub fn format_of(path: &Path) -> Result<Format, ToolError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("png") => Ok(Format::Png),
        Some("svg") => Ok(Format::Svg),
        _ => Err(ToolError::Input(format!(
            "{}: unknown plot format; end the output file name with .png or .svg.",
            path.display()
        ))),
    }
}

/// Draws `panels` in a grid of `columns` columns (row-major) under `title` into `path`:
/// PNG when it ends in `.png`, SVG when it ends in `.svg`.
pub fn draw_panels(
    path: &Path,
    title: &str,
    panels: &[Panel],
    columns: usize,
) -> Result<(), ToolError> {
    register_fonts();
    let format = format_of(path)?;
    let shared = shared_legend(panels);
    let layout = Layout::new(title, panels, columns, shared.as_deref());
    let size = layout.size();
    let result = match format {
        Format::Png => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            render(&root, &layout).and_then(|()| root.present().map_err(|e| e.to_string()))
        }
        Format::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            render(&root, &layout).and_then(|()| root.present().map_err(|e| e.to_string()))
        }
    };
    result
        .map_err(|e| ToolError::Runtime(format!("{}: cannot draw the plot ({e}).", path.display())))
}

impl<'a> Layout<'a> {
    /// The grid of `panels` in `columns` columns under `title`.
    fn new(
        title: &'a str,
        panels: &'a [Panel],
        columns: usize,
        shared: Option<&'a [(String, Mark, usize, u32)]>,
    ) -> Layout<'a> {
        let columns = columns.clamp(1, panels.len().max(1));
        Layout {
            title,
            panels,
            rows: panels.len().div_ceil(columns).max(1),
            columns,
            shared,
        }
    }

    /// Image size (pixels): rows of panels (taller with a residual), the title, the legend.
    fn size(&self) -> (u32, u32) {
        let row_height = if self.panels.iter().any(|p| p.residual.is_some()) {
            ROW_HEIGHT * 3 / 2
        } else {
            ROW_HEIGHT
        };
        let legend = if self.shared.is_some() { LEGEND } else { 0 };
        (WIDTH, row_height * self.rows as u32 + 50 + legend)
    }
}

/// What a figure holds.
struct Layout<'a> {
    title: &'a str,
    panels: &'a [Panel],
    rows: usize,
    columns: usize,
    /// The figure's one legend, when every panel has the same series.
    shared: Option<&'a [(String, Mark, usize, u32)]>,
}

/// The figure's legend entries when every panel has the same ones (and there is more
/// than one to tell apart).
fn shared_legend(panels: &[Panel]) -> Option<Vec<(String, Mark, usize, u32)>> {
    let first = panels.first()?.legend_entries();
    let same = panels.iter().all(|p| {
        let e = p.legend_entries();
        e.len() == first.len() && e.iter().zip(&first).all(|(a, b)| a.0 == b.0)
    });
    (same && first.len() > 1).then_some(first)
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &Layout<'_>,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let mut body = root
        .titled(layout.title, (FONT, 26).into_font().style(FontStyle::Bold))
        .map_err(e)?;
    if let Some(entries) = layout.shared {
        let (band, rest) = body.split_vertically(LEGEND);
        draw_legend(&band, entries, HPos::Center)?;
        body = rest;
    }
    let areas = body.split_evenly((layout.rows, layout.columns));
    for (area, panel) in areas.iter().zip(layout.panels) {
        draw_panel(area, panel, layout.shared.is_none())?;
    }
    Ok(())
}

/// Legend layout: the sample line's length, the gap to its label, the space between
/// entries (pixels).
const LEGEND_SAMPLE: i32 = 26;
const LEGEND_GAP: i32 = 6;
const LEGEND_SPACE: i32 = 22;

/// Width of a one-line legend whose labels are `widths` pixels wide.
fn legend_width(widths: &[i32]) -> i32 {
    widths
        .iter()
        .map(|tw| LEGEND_SAMPLE + LEGEND_GAP + tw)
        .sum::<i32>()
        + LEGEND_SPACE * (widths.len() as i32 - 1).max(0)
}

/// Draws legend `entries` in one line across `band`, centred or right-aligned.
fn draw_legend<DB: DrawingBackend>(
    band: &DrawingArea<DB, Shift>,
    entries: &[(String, Mark, usize, u32)],
    align: HPos,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let font = TextStyle::from((FONT, 14).into_font());
    let (w, h) = band.dim_in_pixel();
    let (sample, gap, space) = (LEGEND_SAMPLE, LEGEND_GAP, LEGEND_SPACE);
    let widths: Vec<i32> = entries
        .iter()
        .map(|(label, ..)| {
            band.estimate_text_size(label, &font)
                .map(|(tw, _)| tw as i32)
                .map_err(e)
        })
        .collect::<Result<_, _>>()?;
    let total = legend_width(&widths);
    let mut x = match align {
        HPos::Right => w as i32 - total - 12,
        _ => (w as i32 - total) / 2,
    }
    .max(0);
    let y = h as i32 / 2;
    for ((label, mark, color, width), tw) in entries.iter().zip(widths) {
        let c = PALETTE[color % PALETTE.len()];
        match mark {
            Mark::Line => band
                .draw(&PathElement::new(
                    [(x, y), (x + sample, y)],
                    c.stroke_width((*width).max(2)),
                ))
                .map_err(e)?,
            Mark::Points => band
                .draw(&Circle::new((x + sample / 2, y), 4, c.filled()))
                .map_err(e)?,
        }
        band.draw(&Text::new(
            label.clone(),
            (x + sample + gap, y),
            font.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
        x += sample + gap + tw + space;
    }
    Ok(())
}

/// Finite data bounds of a panel's series (respecting log axes), padded a little; x gets
/// a margin too when a series is drawn as points (so edge points are not cut).
fn bounds(panel: &Panel) -> (Range<f64>, Range<f64>) {
    let (x, y) = extent(panel);
    let points = panel.series.iter().any(|s| s.mark == Mark::Points);
    (
        pad(x.start, x.end, panel.log_x, points),
        pad(y.start, y.end, panel.log_y, true),
    )
}

/// Finite data extent of a panel's series (respecting log axes); empty when none.
fn extent(panel: &Panel) -> (Range<f64>, Range<f64>) {
    let keep = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &panel.series {
        for (&x, &y) in s.x.iter().zip(&s.y) {
            if keep(x, panel.log_x) && keep(y, panel.log_y) {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    (x0..x1, y0..y1)
}

fn pad(lo: f64, hi: f64, log: bool, margin: bool) -> Range<f64> {
    if lo > hi {
        return if log { 1.0..10.0 } else { 0.0..1.0 };
    }
    if log {
        let (lo, hi) = if hi / lo < 1.01 {
            (lo / 2.0, hi * 2.0)
        } else {
            (lo, hi)
        };
        let k = if margin { 1.25 } else { 1.0 };
        return lo / k..hi * k;
    }
    let span = hi - lo;
    let span = if span > 0.0 { span } else { lo.abs().max(1.0) };
    let m = if margin { 0.06 * span } else { 0.0 };
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - span / 2.0, hi + span / 2.0)
    };
    lo - m..hi + m
}

/// Tick label of `v` on a linear axis spanning `span` (about 8 ticks): rounded to the
/// tick spacing, never `-0`, trailing zeros trimmed; exponent form for tiny or huge values.
pub fn linear_tick(v: f64, span: f64) -> String {
    if !(v.is_finite() && span.is_finite() && span > 0.0) {
        return format!("{v}");
    }
    let step = 10f64.powf((span / 8.0).log10().floor());
    if v.abs() < 1e-9 * span {
        return "0".into();
    }
    let mag = v.abs().max(span).log10();
    if step < 1e-4 || mag >= 6.0 {
        let digits = ((v.abs().log10().floor() - step.log10()).max(0.0) as usize + 1).min(6);
        return exp_form(v, digits);
    }
    let decimals = (-step.log10().round()).max(0.0) as usize;
    let s = trim_zeros(format!("{v:.decimals$}"));
    if s == "-0" { "0".into() } else { s }
}

/// Tick label of `v` on a logarithmic axis from `lo` to `hi`: `10`, `0.5`, or, when the
/// axis reaches below 0.01 or above 1e5, exponent form throughout (`1e-4`, `2e-6`).
pub fn log_tick(v: f64, lo: f64, hi: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let mag = v.log10().floor();
    if lo >= 0.01 && hi < 1e5 {
        let decimals = (-mag + 2.0).max(0.0) as usize;
        trim_zeros(format!("{v:.decimals$}"))
    } else {
        exp_form(v, 3)
    }
}

/// `v` as `m e k` with up to `digits` significant digits, zeros trimmed (`2.5e-6`, `1e-4`).
fn exp_form(v: f64, digits: usize) -> String {
    let s = format!("{:.*e}", digits.saturating_sub(1), v);
    match s.split_once('e') {
        Some((m, e)) => format!("{}e{e}", trim_zeros(m.to_string())),
        None => s,
    }
}

fn trim_zeros(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    own_legend: bool,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let entries: Vec<_> = p.legend_entries()[..p.series.len()]
        .iter()
        .filter(|(label, ..)| !label.is_empty())
        .cloned()
        .collect();
    let legend_here = own_legend && entries.len() > 1;
    let title_font = TextStyle::from((FONT, 18).into_font());
    // The legend goes right of the title when both fit on the line, else on a line of its
    // own under the title: never over it.
    let fits = !legend_here || {
        let font = TextStyle::from((FONT, 14).into_font());
        let widths: Vec<i32> = entries
            .iter()
            .map(|(label, ..)| {
                area.estimate_text_size(label, &font)
                    .map_or(0, |s| s.0 as i32)
            })
            .collect();
        let title = area
            .estimate_text_size(&p.title, &title_font)
            .map_or(0, |s| s.0 as i32);
        78 + title + 24 + legend_width(&widths) + 12 <= area.dim_in_pixel().0 as i32
    };
    let (caption, chart) = area.split_vertically(if fits { CAPTION } else { 2 * CAPTION });
    let (title_band, legend_band) = if fits {
        (caption.clone(), caption)
    } else {
        caption.split_vertically(CAPTION)
    };
    let (w, h) = title_band.dim_in_pixel();
    let title_pos = if legend_here {
        (78, h as i32 / 2, HPos::Left)
    } else {
        (w as i32 / 2, h as i32 / 2, HPos::Center)
    };
    title_band
        .draw(&Text::new(
            p.title.clone(),
            (title_pos.0, title_pos.1),
            title_font.pos(Pos::new(title_pos.2, VPos::Center)),
        ))
        .map_err(e)?;
    if legend_here {
        draw_legend(&legend_band, &entries, HPos::Right)?;
    }
    let (xr, yr) = bounds(p);
    match &p.residual {
        None => draw_axes(&chart, p, xr, yr, true),
        Some(r) => {
            let (_, ch) = chart.dim_in_pixel();
            let split = (ch as f64 * (1.0 - RESIDUAL_SHARE)) as u32;
            let (top, bottom) = chart.split_vertically(split);
            draw_axes(&top, p, xr.clone(), yr, false)?;
            let r = Panel {
                x_label: p.x_label.clone(),
                log_x: p.log_x,
                ..(**r).clone()
            };
            let (_, ry) = bounds(&r);
            draw_axes(&bottom, &r, xr, ry, true)
        }
    }
}

fn draw_axes<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    xr: Range<f64>,
    yr: Range<f64>,
    x_labels: bool,
) -> Result<(), String> {
    let ticks = Ticks {
        x: (xr.start, xr.end, p.log_x),
        y: (yr.start, yr.end, p.log_y),
        x_labels,
    };
    let log = |r: Range<f64>| {
        let (bold, light) = log_key_points(r.start, r.end);
        r.log_scale().with_key_points(bold).with_light_points(light)
    };
    match (p.log_x, p.log_y) {
        (false, false) => draw_in(area, p, xr, yr, ticks),
        (true, false) => draw_in(area, p, log(xr), yr, ticks),
        (false, true) => draw_in(area, p, xr, log(yr), ticks),
        (true, true) => draw_in(area, p, log(xr), log(yr), ticks),
    }
}

/// How the tick labels of a chart are written: each axis as (low, high, logarithmic).
#[derive(Clone, Copy)]
struct Ticks {
    x: (f64, f64, bool),
    y: (f64, f64, bool),
    x_labels: bool,
}

/// Tick label of `v` on an axis from `lo` to `hi`, linear or logarithmic.
fn tick(v: f64, (lo, hi, log): (f64, f64, bool)) -> String {
    if log {
        log_tick(v, lo, hi)
    } else {
        linear_tick(v, hi - lo)
    }
}

/// Labelled ticks (1, 2, 5 per decade; only the decades beyond three decades) and grid
/// lines (1…9 per decade) of a logarithmic axis from `lo` to `hi` (> 0).
fn log_key_points(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let (d0, d1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let marks: &[f64] = if d1 - d0 <= 3 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    for d in d0..=d1 {
        let decade = 10f64.powi(d);
        for m in 1..10 {
            let v = m as f64 * decade;
            if v >= lo && v <= hi {
                if marks.contains(&(m as f64)) {
                    bold.push(v);
                }
                light.push(v);
            }
        }
    }
    (bold, light)
}

fn draw_in<DB, X, Y>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    xr: X,
    yr: Y,
    ticks: Ticks,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let x_labels = ticks.x_labels;
    let fx = move |v: &f64| {
        if x_labels {
            tick(*v, ticks.x)
        } else {
            String::new()
        }
    };
    let fy = move |v: &f64| tick(*v, ticks.y);
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .margin_top(2)
        .x_label_area_size(if x_labels { 38 } else { 4 })
        .y_label_area_size(78)
        .build_cartesian_2d(xr, yr)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(if x_labels { p.x_label.as_str() } else { "" })
        .y_desc(&p.y_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .x_labels(8)
        .y_labels(if x_labels { 6 } else { 5 })
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    let keep = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    for (i, s) in p.series.iter().enumerate() {
        let color = PALETTE[s.color.unwrap_or(i) % PALETTE.len()];
        let pts: Vec<(f64, f64)> = decimate(&s.x, &s.y, MAX_POINTS)
            .into_iter()
            .map(|(x, y)| {
                if keep(x, p.log_x) && keep(y, p.log_y) {
                    (x, y)
                } else {
                    (f64::NAN, f64::NAN)
                }
            })
            .collect();
        match s.mark {
            Mark::Line => {
                let style = color.stroke_width(s.width);
                for seg in pts.split(|q| q.0.is_nan()).filter(|seg| !seg.is_empty()) {
                    let px: Vec<(i32, i32)> = seg
                        .iter()
                        .map(|q| chart.as_coord_spec().translate(q))
                        .collect();
                    if s.width <= 1 || seg.len() < 2 || !turns_back(&px) {
                        chart
                            .draw_series(LineSeries::new(seg.iter().copied(), style))
                            .map_err(e)?;
                    } else {
                        // plotters fills a wide polyline as one polygon, which falls apart
                        // into dots where the line zig-zags; one quad per segment does not.
                        chart
                            .draw_series(
                                seg.windows(2)
                                    .map(|w| PathElement::new([w[0], w[1]], style)),
                            )
                            .map_err(e)?;
                    }
                }
            }
            Mark::Points => {
                chart
                    .draw_series(
                        pts.iter()
                            .filter(|q| !q.0.is_nan())
                            .map(|&q| Circle::new(q, 4, color.filled())),
                    )
                    .map_err(e)?;
            }
        }
    }
    Ok(())
}

/// True when the pixel path `px` turns by more than 90° somewhere: a wide polyline would
/// then be filled wrongly (plotters fills it as one polygon), so it is drawn segment by
/// segment.
fn turns_back(px: &[(i32, i32)]) -> bool {
    let steps: Vec<(i64, i64)> = px
        .windows(2)
        .map(|w| ((w[1].0 - w[0].0) as i64, (w[1].1 - w[0].1) as i64))
        .filter(|d| *d != (0, 0))
        .collect();
    steps
        .windows(2)
        .any(|w| w[0].0 * w[1].0 + w[0].1 * w[1].1 < 0)
}

/// Reduces a series to at most about `max` points by keeping the min and max of each
/// bucket (so peaks stay visible); a bucket with only NaN becomes a NaN gap.
pub fn decimate(x: &[f64], y: &[f64], max: usize) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n <= max || max < 4 {
        return x.iter().copied().zip(y.iter().copied()).take(n).collect();
    }
    let buckets = max / 2;
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, (b + 1) * n / buckets);
        let (mut imin, mut imax) = (None::<usize>, None::<usize>);
        for i in lo..hi {
            if !y[i].is_finite() {
                continue;
            }
            if imin.is_none_or(|j| y[i] < y[j]) {
                imin = Some(i);
            }
            if imax.is_none_or(|j| y[i] > y[j]) {
                imax = Some(i);
            }
        }
        match (imin, imax) {
            (Some(a), Some(b)) => {
                let (a, b) = (a.min(b), a.max(b));
                out.push((x[a], y[a]));
                if b != a {
                    out.push((x[b], y[b]));
                }
            }
            _ => out.push((f64::NAN, f64::NAN)),
        }
    }
    out
}

/// `hil plot`: time plots of chosen trace columns, one panel per signal.
#[derive(Debug, Clone, clap::Args)]
pub struct PlotArgs {
    /// Trace to plot (CSV written by `hil run`).
    pub trace: PathBuf,
    /// Column to plot (repeatable); default: the paper's six signals present, else every
    /// signal column.
    #[arg(long = "signal", short = 's', value_name = "NAME")]
    pub signals: Vec<String>,
    /// Output image (.png or .svg); default: the trace path with extension .png.
    #[arg(short = 'o', long = "output", value_name = "PNG|SVG")]
    pub output: Option<PathBuf>,
}

/// Columns that are bookkeeping, not signals (`cycle`, `t`, flags, generations).
pub fn is_bookkeeping(name: &str) -> bool {
    name == trace::CYCLE
        || name == trace::TIME
        || name.starts_with("flags.")
        || name.starts_with("gen.")
}

/// Runs `hil plot`: writes the image and prints its path.
pub fn run(args: &PlotArgs) -> Result<(), ToolError> {
    let tr = Trace::read(&args.trace)?;
    let signals: Vec<String> = if args.signals.is_empty() {
        let paper: Vec<String> = trace::PAPER_SIGNALS
            .iter()
            .filter(|s| tr.col(s).is_some())
            .map(|s| s.to_string())
            .collect();
        if paper.is_empty() {
            tr.names()
                .iter()
                .filter(|n| !is_bookkeeping(n))
                .cloned()
                .collect()
        } else {
            paper
        }
    } else {
        args.signals.clone()
    };
    if signals.is_empty() {
        return Err(ToolError::Input(format!(
            "{}:1:1: the trace has no signal columns to plot; record at least one `node.port.signal` column.",
            tr.path().display()
        )));
    }
    let panels = time_panels(&tr, &signals)?;
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.trace.with_extension("png"));
    let columns = if panels.len() > 3 { 2 } else { 1 };
    draw_panels(&out, &tr.path().display().to_string(), &panels, columns)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// One time panel per signal of `tr`: titled with the signal (and the signal a named column
/// copies), the y axis labelled with its unit.
pub fn time_panels(tr: &Trace, signals: &[String]) -> Result<Vec<Panel>, ToolError> {
    let (x, x_label) = match tr.col(trace::TIME) {
        Some(t) => (t.to_vec(), tr.label(trace::TIME)),
        None => match tr.cycle() {
            Some(c) => (c.to_vec(), trace::CYCLE.to_string()),
            None => ((0..tr.len()).map(|i| i as f64).collect(), "row".to_string()),
        },
    };
    signals
        .iter()
        .map(|name| {
            let y = tr.require(name)?;
            Ok(Panel {
                title: tr
                    .source(name)
                    .map_or(name.clone(), |src| format!("{name} = {src}")),
                x_label: x_label.clone(),
                y_label: tr.label(name),
                series: vec![Series::line(name.clone(), &x, y)],
                ..Panel::default()
            })
        })
        .collect()
}

/// `x` with about `digits` significant digits, trailing zeros trimmed (for display);
/// exponent form below 1e-4 and from 1e7 (`2e-6`).
pub fn sig(x: f64, digits: usize) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..=6).contains(&mag) {
        return exp_form(x, digits);
    }
    let decimals = (digits as i32 - 1 - mag).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::trace::tests::TempFile;
    use std::f64::consts::PI;

    /// Asserts that `path` is a non-empty PNG file.
    pub(crate) fn assert_png(path: &Path) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.len() > 1000, "PNG too small: {} bytes", bytes.len());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    }

    /// Renders `panels` (one column) into an RGB buffer; returns it and its size.
    fn render_rgb(panels: &[Panel]) -> (Vec<u8>, (u32, u32)) {
        register_fonts();
        let shared = shared_legend(panels);
        let layout = Layout::new("test", panels, 1, shared.as_deref());
        let (w, h) = layout.size();
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            render(&root, &layout).unwrap();
            root.present().unwrap();
        }
        (buf, (w, h))
    }

    /// Largest vertical gap (pixels) inside the pixels of colour `c`, over all columns: a
    /// continuous line covers, in each column, every row between its lowest and highest.
    fn largest_gap(buf: &[u8], (w, h): (u32, u32), c: RGBColor) -> (usize, usize) {
        let (mut gap, mut columns) = (0, 0);
        for x in 0..w as usize {
            let rows: Vec<usize> = (0..h as usize)
                .filter(|&y| {
                    let i = 3 * (y * w as usize + x);
                    buf[i..i + 3] == [c.0, c.1, c.2]
                })
                .collect();
            if rows.is_empty() {
                continue;
            }
            columns += 1;
            gap = gap.max(rows.windows(2).map(|r| r[1] - r[0] - 1).max().unwrap_or(0));
        }
        (gap, columns)
    }

    /// 20 Hz at 1 kHz over 8 s: the fast end of the paper's chirp, 50 samples per period.
    fn fast_sine() -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..8000).map(|k| k as f64 * 1e-3).collect();
        let y = t
            .iter()
            .map(|t| 0.2 * (2.0 * PI * 20.0 * t).sin())
            .collect();
        (t, y)
    }

    #[test]
    fn wide_lines_stay_continuous_on_a_fast_sine() {
        let (t, y) = fast_sine();
        // Bad: plotters' own wide polyline (one polygon) falls apart into dots.
        register_fonts();
        let size = (WIDTH, ROW_HEIGHT);
        let mut bad = vec![0u8; (size.0 * size.1 * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut bad, size).into_drawing_area();
            root.fill(&WHITE).unwrap();
            let mut chart = ChartBuilder::on(&root)
                .margin(8)
                .build_cartesian_2d(0.0..8.0, -0.25..0.25)
                .unwrap();
            let pts = decimate(&t, &y, MAX_POINTS);
            chart
                .draw_series(LineSeries::new(pts, PALETTE[0].stroke_width(2)))
                .unwrap();
            root.present().unwrap();
        }
        let (gap, _) = largest_gap(&bad, size, PALETTE[0]);
        assert!(
            gap > 3,
            "plotters' polyline was expected to break, gap {gap}"
        );
        // Good: the same data through draw_panels.
        let panel = Panel {
            series: vec![Series::line("y", &t, &y)],
            ..Panel::default()
        };
        let (good, size) = render_rgb(&[panel]);
        let (gap, columns) = largest_gap(&good, size, PALETTE[0]);
        assert!(columns > 1000, "{columns} columns drawn");
        assert_eq!(gap, 0, "the line has holes of {gap} px");
    }

    #[test]
    fn tick_labels_are_rounded_and_never_negative_zero() {
        // Bad input: tick values a rounding error off, as plotters computes them.
        assert_eq!(linear_tick(-1.3877787807814457e-17, 0.5), "0");
        assert_eq!(linear_tick(-0.09999999999999999, 0.5), "-0.1");
        assert_eq!(linear_tick(0.30000000000000004, 0.5), "0.3");
        // Good values read as written, whole numbers without ".0".
        assert_eq!(linear_tick(150.0, 730.0), "150");
        assert_eq!(linear_tick(-200.0, 730.0), "-200");
        assert_eq!(linear_tick(0.005, 0.02), "0.005");
        assert_eq!(linear_tick(2.5e-15, 5e-15), "2.5e-15");
        assert_eq!(linear_tick(6.0, 8.0), "6");
        // Logarithmic axes: plain within 0.01..1e5, exponent form throughout otherwise.
        assert_eq!(log_tick(100.0, 1.3, 600.0), "100");
        assert_eq!(log_tick(2.0, 1.3, 600.0), "2");
        assert_eq!(log_tick(0.5, 0.1, 10.0), "0.5");
        assert_eq!(log_tick(1e-4, 1.5e-5, 1e-2), "1e-4");
        assert_eq!(log_tick(0.01, 1.5e-5, 1e-2), "1e-2");
        let (bold, light) = log_key_points(1.3, 600.0);
        assert_eq!(bold, [2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0]);
        assert_eq!(light.len(), 8 + 9 + 6);
    }

    #[test]
    fn one_legend_when_panels_share_their_series_none_on_the_data() {
        let x = [0.0, 1.0];
        let pair = |title: &str| Panel {
            title: title.into(),
            series: vec![
                Series::line("real (A)", &x, &x),
                Series::line("emulated (B)", &x, &x),
            ],
            residual: Some(Box::new(Panel {
                series: vec![Series::line("error B − A", &x, &x).color(2)],
                ..Panel::default()
            })),
            ..Panel::default()
        };
        // Panels with the same series: one legend for the figure, with the residual's entry.
        let shared = shared_legend(&[pair("td"), pair("Vdmf")]).unwrap();
        let labels: Vec<&str> = shared.iter().map(|e| e.0.as_str()).collect();
        assert_eq!(labels, ["real (A)", "emulated (B)", "error B − A"]);
        assert_eq!(shared[2].2, 2);
        // One series per panel (hil plot) or different series: no figure legend.
        let single = |name: &str| Panel {
            series: vec![Series::line(name, &x, &x)],
            ..Panel::default()
        };
        assert!(shared_legend(&[single("td"), single("Vdmf")]).is_none());
        assert!(shared_legend(&[pair("td"), single("Vdmf")]).is_none());
        // The figure is taller by the legend line only when there is one.
        let (a, b) = ([pair("td")], [single("td")]);
        let with = Layout::new("t", &a, 1, Some(&shared)).size().1;
        let without = Layout::new("t", &b, 1, None).size().1;
        assert_eq!(with, ROW_HEIGHT * 3 / 2 + 50 + LEGEND);
        assert_eq!(without, ROW_HEIGHT + 50);
    }

    #[test]
    fn turns_back_finds_zig_zags() {
        assert!(turns_back(&[(0, 0), (1, 10), (2, 0)]));
        assert!(!turns_back(&[(0, 0), (1, 10), (2, 15), (3, 15), (3, 15)]));
    }

    #[test]
    fn panels_carry_units_from_the_sidecar_for_any_signal() {
        use crate::trace::tests::{meta_json, with_sidecar};
        let csv = "cycle,t,rig.sensors.omega2,rig.sensors.count1\n0,0,1,5\n1,0.001,2,6\n";
        let cols = [
            ("cycle", "", ""),
            ("t", "s", ""),
            (
                "rig.sensors.omega2",
                "rad/s",
                "recorded signal node.port.signal",
            ),
            ("rig.sensors.count1", "", "recorded signal node.port.signal"),
        ];
        let signals = [
            "rig.sensors.omega2".to_string(),
            "rig.sensors.count1".to_string(),
        ];
        // Without the sidecar a `-s` signal has no unit (only the preset names do).
        let bare = TempFile::with("bare-plot.csv", csv);
        let p = time_panels(&Trace::read(&bare.0).unwrap(), &signals).unwrap();
        assert_eq!(p[0].y_label, "rig.sensors.omega2");
        // With it, the unit follows the signal; a count stays bare.
        let (f, _side) = with_sidecar("units-plot.csv", csv, &meta_json(&cols));
        let p = time_panels(&Trace::read(&f.0).unwrap(), &signals).unwrap();
        assert_eq!(p[0].y_label, "rig.sensors.omega2 (rad/s)");
        assert_eq!(p[0].x_label, "t (s)");
        assert_eq!(p[1].y_label, "rig.sensors.count1");
    }

    #[test]
    fn sig_formats() {
        assert_eq!(sig(20.000000003313858, 6), "20");
        assert_eq!(sig(0.5, 6), "0.5");
        assert_eq!(sig(123.4567, 4), "123.5");
        assert_eq!(sig(2e-6, 3), "2e-6");
        assert_eq!(sig(-1.2345e-7, 3), "-1.23e-7");
    }

    #[test]
    fn decimate_keeps_extremes_and_gaps() {
        let x: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|v| (v / 100.0).sin()).collect();
        y[5000] = 7.0;
        for v in &mut y[8000..8100] {
            *v = f64::NAN;
        }
        let d = decimate(&x, &y, 400);
        assert!(d.len() <= 400);
        assert!(d.iter().any(|p| p.1 == 7.0));
        assert!(d.iter().any(|p| p.1.is_nan()));
    }

    #[test]
    fn plot_writes_png_and_svg() {
        let mut csv = String::from("cycle,t,td,Vdmf,flags.miss\n");
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let v = if k == 700 {
                "NaN".to_string()
            } else {
                format!("{}", (20.0 * t).cos())
            };
            csv += &format!("{k},{t},{},{v},0\n", (20.0 * t).sin());
        }
        let f = TempFile::with("plot.csv", &csv);
        let png = TempFile::new("plot.png");
        run(&PlotArgs {
            trace: f.0.clone(),
            signals: vec![],
            output: Some(png.0.clone()),
        })
        .unwrap();
        assert_png(&png.0);
        let svg = TempFile::new("plot.svg");
        let args = PlotArgs {
            trace: f.0.clone(),
            signals: vec!["td".into()],
            output: Some(svg.0.clone()),
        };
        run(&args).unwrap();
        assert!(std::fs::read_to_string(&svg.0).unwrap().contains("<svg"));
        let bad = PlotArgs {
            output: Some(TempFile::new("plot.jpg").0.clone()),
            ..args.clone()
        };
        assert_eq!(run(&bad).unwrap_err().exit_code(), 2);
        let missing = PlotArgs {
            signals: vec!["nope".into()],
            ..args
        };
        assert!(run(&missing).unwrap_err().to_string().contains("nope"));
    }
}
