//! What `hil impedance` prints and draws: the table, the bandwidth line, the Bode plot.

use super::{ImpedanceFidelity, ImpedancePoint, ImpedanceReport};
use crate::error::ToolError;
use crate::plot::{self, Panel, Series, sig};
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

/// One-line bandwidth summary, e.g. `bandwidth (10 %, 10°): 50 Hz (fails at 100 Hz)`.
pub fn bandwidth_summary(f: &ImpedanceFidelity) -> String {
    let head = format!(
        "bandwidth ({} %, {}°): {} Hz",
        sig(f.max_magnitude_error_pct, 4),
        sig(f.max_phase_error_deg, 4),
        sig(f.bandwidth_hz, 6)
    );
    match f.first_failure_hz {
        Some(x) => format!("{head} (fails at {} Hz)", sig(x, 6)),
        None => format!("{head} (top of the band, no point fails)"),
    }
}

/// The human-readable table printed by `hil impedance`.
pub fn table(r: &ImpedanceReport) -> String {
    let f = &r.fidelity;
    let mut s = format!(
        "{}: {} rows; torque `{}` (N·m), speed `{}` (rad/s); target J_L = {} kg·m², B_L = {} N·m·s/rad\nfrequencies: {}\n\n",
        r.trace,
        r.rows_used,
        r.torque,
        r.speed,
        sig(f.jl, 4),
        sig(f.bl, 4),
        r.freqs_from
    );
    s += &format!(
        "{:>10} {:>12} {:>9} {:>12} {:>10} {:>11} {:>4}\n",
        "freq (Hz)", "|Z| N·m·s", "∠Z (°)", "|Z_L| N·m·s", "|Z| err %", "∠ err (°)", "ok"
    );
    let mut sorted: Vec<&ImpedancePoint> = r.points.iter().collect();
    sorted.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    for (p, q) in sorted.iter().zip(&f.points) {
        s += &format!(
            "{:>10.4} {:>12.4e} {:>9.2} {:>12.4e} {:>10.3} {:>11.3} {:>4}\n",
            p.freq_hz,
            p.magnitude,
            p.phase_deg,
            q.target_magnitude,
            q.magnitude_error_pct,
            q.phase_error_deg,
            if q.within { "yes" } else { "NO" }
        );
    }
    s += &format!(
        "\nfitted J_L = {:.5e} kg·m², B_L = {:.5e} N·m·s/rad\n{}\n",
        f.fitted_jl,
        f.fitted_bl,
        bandwidth_summary(f)
    );
    s
}

/// Bode-style plot: |Z| (log-log) and ∠Z (log frequency) of the emulated points against
/// the target line `J_L·jω + B_L`.
pub fn plot_bode(path: &std::path::Path, r: &ImpedanceReport) -> Result<(), ToolError> {
    let f = &r.fidelity;
    let fs: Vec<f64> = r.points.iter().map(|p| p.freq_hz).collect();
    let (lo, hi) = fs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let grid: Vec<f64> = (0..=200)
        .map(|i| (lo / 1.5) * ((hi * 1.5) / (lo / 1.5)).powf(i as f64 / 200.0))
        .collect();
    let target: Vec<Complex<f64>> = grid
        .iter()
        .map(|&x| Complex::new(f.bl, f.jl * 2.0 * PI * x))
        .collect();
    // Points within the limits and outside them, as two series.
    let split = |value: fn(&ImpedancePoint) -> f64, within: bool| -> (Vec<f64>, Vec<f64>) {
        r.points
            .iter()
            .filter(|p| {
                f.points
                    .iter()
                    .find(|q| q.freq_hz == p.freq_hz)
                    .is_some_and(|q| q.within == within)
            })
            .map(|p| (p.freq_hz, value(p)))
            .unzip()
    };
    let limits = format!(
        "{} %, {}°",
        sig(f.max_magnitude_error_pct, 4),
        sig(f.max_phase_error_deg, 4)
    );
    let target_label = format!(
        "target J_L·jω + B_L (J_L = {} kg·m², B_L = {} N·m·s/rad)",
        sig(f.jl, 4),
        sig(f.bl, 4)
    );
    let panel = |title: &str,
                 y_label: &str,
                 log_y: bool,
                 value: fn(&ImpedancePoint) -> f64,
                 target: Vec<f64>| {
        let (fi, vi) = split(value, true);
        let (fo, vo) = split(value, false);
        Panel {
            title: title.into(),
            x_label: "f (Hz)".into(),
            y_label: y_label.into(),
            series: vec![
                Series::line(target_label.clone(), &grid, &target),
                Series::points(format!("emulated, within {limits}"), &fi, &vi).color(2),
                Series::points(format!("emulated, outside {limits}"), &fo, &vo).color(1),
            ],
            log_x: true,
            log_y,
            residual: None,
        }
    };
    let panels = [
        panel(
            "magnitude",
            "|Z| (N·m·s/rad)",
            true,
            |p| p.magnitude,
            target.iter().map(|z| z.norm()).collect(),
        ),
        panel(
            "phase",
            "∠Z (°)",
            false,
            |p| p.phase_deg,
            target.iter().map(|z| z.arg().to_degrees()).collect(),
        ),
    ];
    let title = format!("emulated impedance, {}: {}", r.trace, bandwidth_summary(f));
    plot::draw_panels(path, &title, &panels, 1)
}
