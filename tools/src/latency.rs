//! Latency histograms in the manner of LinuxCNC's latency-histogram: count (log) against
//! latency for each kind of measurement, one panel per wait strategy and rate (`hil bench
//! --plot`).

use crate::error::ToolError;
use crate::plot::{Panel, Series, draw_panels};
use std::path::Path;

/// One histogram: a label and its log bins (upper edge µs, count).
pub struct Histogram {
    /// Legend text, e.g. `hil`.
    pub label: String,
    /// (upper edge of the bin, µs; samples in it).
    pub bins: Vec<(f64, u64)>,
}

/// Draws one panel per `(title, histograms)` into `path` (PNG or SVG).
pub fn plot(
    path: &Path,
    title: &str,
    panels: &[(String, Vec<Histogram>)],
) -> Result<(), ToolError> {
    let panels: Vec<Panel> = panels
        .iter()
        .map(|(t, hs)| Panel {
            title: t.clone(),
            x_label: "latency (µs)".into(),
            y_label: "cycles".into(),
            series: hs
                .iter()
                .filter(|h| !h.bins.is_empty())
                .map(|h| {
                    let x: Vec<f64> = h.bins.iter().map(|b| b.0).collect();
                    let y: Vec<f64> = h.bins.iter().map(|b| b.1 as f64).collect();
                    Series::line(h.label.clone(), &x, &y)
                })
                .collect(),
            log_x: true,
            log_y: true,
            residual: None,
        })
        .collect();
    let columns = if panels.len() > 1 { 2 } else { 1 };
    draw_panels(path, title, &panels, columns)
}
