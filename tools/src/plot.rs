//! Plots: the shared drawing helpers (panels of line/point series, PNG or SVG by file
//! extension, an embedded font) and `hil plot`, time plots of trace columns.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use crate::error::ToolError;
use crate::trace::{self, Trace};

/// Most points drawn per series; longer series are reduced by min/max buckets.
pub const MAX_POINTS: usize = 4000;
/// Width of a plot image (pixels).
pub const WIDTH: u32 = 1400;
/// Height of one row of panels (pixels).
pub const ROW_HEIGHT: u32 = 330;

const FONT: &str = "sans-serif";
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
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
}

impl Series {
    /// A line series.
    pub fn line(label: impl Into<String>, x: &[f64], y: &[f64]) -> Series {
        Series {
            label: label.into(),
            x: x.to_vec(),
            y: y.to_vec(),
            mark: Mark::Line,
        }
    }

    /// A point series.
    pub fn points(label: impl Into<String>, x: &[f64], y: &[f64]) -> Series {
        Series {
            mark: Mark::Points,
            ..Series::line(label, x, y)
        }
    }
}

/// Corner of a panel where the legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Legend {
    /// Upper right corner.
    #[default]
    UpperRight,
    /// Upper left corner.
    UpperLeft,
    /// Lower right corner.
    LowerRight,
    /// Lower left corner.
    LowerLeft,
}

/// One chart: title, axis labels, series, and log or linear axes.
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
    /// Legend corner (a legend is drawn when the panel has more than one series).
    pub legend: Legend,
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

/// Draws `panels` in a grid of `columns` columns (row-major) under `title` into `path`:
/// PNG when it ends in `.png`, SVG when it ends in `.svg`.
pub fn draw_panels(
    path: &Path,
    title: &str,
    panels: &[Panel],
    columns: usize,
) -> Result<(), ToolError> {
    register_fonts();
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let size = (WIDTH, ROW_HEIGHT * rows as u32 + 50);
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let result = match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            render(&root, title, panels, rows, columns)
                .and_then(|()| root.present().map_err(|e| e.to_string()))
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            render(&root, title, panels, rows, columns)
                .and_then(|()| root.present().map_err(|e| e.to_string()))
        }
        _ => {
            return Err(ToolError::Input(format!(
                "{}: unknown plot format; end the output file name with .png or .svg.",
                path.display()
            )));
        }
    };
    result
        .map_err(|e| ToolError::Runtime(format!("{}: cannot draw the plot ({e}).", path.display())))
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    rows: usize,
    columns: usize,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let body = root
        .titled(title, (FONT, 26).into_font().style(FontStyle::Bold))
        .map_err(|e| e.to_string())?;
    let areas = body.split_evenly((rows, columns));
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel)?;
    }
    Ok(())
}

/// Finite data bounds of a panel's series (respecting log axes), padded a little.
fn bounds(panel: &Panel) -> (Range<f64>, Range<f64>) {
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
    (
        pad(x0, x1, panel.log_x, false),
        pad(y0, y1, panel.log_y, true),
    )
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

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String> {
    let (xr, yr) = bounds(p);
    match (p.log_x, p.log_y) {
        (false, false) => draw_in(area, p, xr, yr),
        (true, false) => draw_in(area, p, xr.log_scale(), yr),
        (false, true) => draw_in(area, p, xr, yr.log_scale()),
        (true, true) => draw_in(area, p, xr.log_scale(), yr.log_scale()),
    }
}

fn draw_in<DB, X, Y>(area: &DrawingArea<DB, Shift>, p: &Panel, xr: X, yr: Y) -> Result<(), String>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 18))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(70)
        .build_cartesian_2d(xr, yr)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .x_labels(8)
        .y_labels(6)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    let keep = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    for (i, s) in p.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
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
                let mut labelled = false;
                for seg in pts.split(|q| q.0.is_nan()).filter(|seg| !seg.is_empty()) {
                    let drawn = chart
                        .draw_series(LineSeries::new(seg.iter().copied(), color.stroke_width(2)))
                        .map_err(e)?;
                    if !labelled {
                        drawn.label(s.label.clone()).legend(move |(x, y)| {
                            PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                        });
                        labelled = true;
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
                    .map_err(e)?
                    .label(s.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
            }
        }
    }
    if p.series.len() > 1 {
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(match p.legend {
                Legend::UpperRight => SeriesLabelPosition::UpperRight,
                Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
                Legend::LowerRight => SeriesLabelPosition::LowerRight,
                Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
            })
            .draw()
            .map_err(e)?;
    }
    Ok(())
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
    let (x, x_label) = match tr.col(trace::TIME) {
        Some(t) => (t.to_vec(), "t (s)"),
        None => match tr.cycle() {
            Some(c) => (c.to_vec(), "cycle"),
            None => ((0..tr.len()).map(|i| i as f64).collect(), "row"),
        },
    };
    let mut panels = Vec::new();
    for name in &signals {
        let y = tr.require(name)?;
        panels.push(Panel {
            title: name.clone(),
            x_label: x_label.into(),
            y_label: format!("{name}{}", unit_suffix(name)),
            series: vec![Series::line(name.clone(), &x, y)],
            ..Panel::default()
        });
    }
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.trace.with_extension("png"));
    let columns = if panels.len() > 3 { 2 } else { 1 };
    draw_panels(&out, &tr.path().display().to_string(), &panels, columns)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// `x` with about `digits` significant digits, trailing zeros trimmed (for display).
pub fn sig(x: f64, digits: usize) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..=6).contains(&mag) {
        return format!("{:.*e}", digits.saturating_sub(1), x);
    }
    let decimals = (digits as i32 - 1 - mag).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Axis unit of a paper preset signal, e.g. ` (rad/s)` for `Vdmf`; empty otherwise.
pub fn unit_suffix(name: &str) -> &'static str {
    match name {
        "td" => " (V)",
        "t1" => " (A)",
        "td_tq" | "t1_tq" => " (N·m)",
        "pdm" => " (rad)",
        "Vdmf" => " (rad/s)",
        _ => "",
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::trace::tests::TempFile;

    /// Asserts that `path` is a non-empty PNG file.
    pub(crate) fn assert_png(path: &Path) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.len() > 1000, "PNG too small: {} bytes", bytes.len());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn sig_formats() {
        assert_eq!(sig(20.000000003313858, 6), "20");
        assert_eq!(sig(0.5, 6), "0.5");
        assert_eq!(sig(123.4567, 4), "123.5");
        assert_eq!(sig(2e-6, 3), "2.00e-6");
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
