//! The Bode plot of an identification: the measured response (speed per current) as
//! points with the fitted model as a line, in magnitude and phase, and the coherence of
//! each point; with a drive-voltage column, the voltage response and the paper's
//! second-order fit as well.

use std::path::Path;

use super::analysis::model_response;
use super::frf::FrfPoint;
use super::report::Identification;
use super::voltage_route;
use crate::error::ToolError;
use crate::plot::{self, Legend, Panel, Series, sig};

fn grid(points: &[FrfPoint], dt: f64) -> Vec<f64> {
    let (lo, hi) = points.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.freq_hz), b.max(p.freq_hz))
    });
    let (lo, hi) = (lo / 1.2, (hi * 1.2).min(0.499 / dt));
    (0..=400)
        .map(|i| lo * (hi / lo).powf(i as f64 / 400.0))
        .collect()
}

fn bode_panels(
    what: &str,
    unit: &str,
    points: &[FrfPoint],
    grid: &[f64],
    model: &[rustfft::num_complex::Complex<f64>],
    label: &str,
) -> [Panel; 2] {
    let f: Vec<f64> = points.iter().map(|p| p.freq_hz).collect();
    let mag: Vec<f64> = points.iter().map(|p| p.magnitude).collect();
    let ph: Vec<f64> = points.iter().map(|p| p.phase_deg).collect();
    [
        Panel {
            title: format!("{what}: magnitude"),
            x_label: "f (Hz)".into(),
            y_label: format!("|H| ({unit})"),
            series: vec![
                Series::line(
                    label,
                    grid,
                    &model.iter().map(|h| h.norm()).collect::<Vec<_>>(),
                ),
                Series::points("measured", &f, &mag),
            ],
            log_x: true,
            log_y: true,
            legend: Legend::UpperRight,
        },
        Panel {
            title: format!("{what}: phase"),
            x_label: "f (Hz)".into(),
            y_label: "∠H (°)".into(),
            series: vec![
                Series::line(
                    label,
                    grid,
                    &model
                        .iter()
                        .map(|h| h.arg().to_degrees())
                        .collect::<Vec<_>>(),
                ),
                Series::points("measured", &f, &ph),
            ],
            log_x: true,
            log_y: false,
            legend: Legend::UpperLeft,
        },
    ]
}

/// Draws the plot of `id` (sample period `dt`, current timing shift `shift`) into `path`
/// (.png or .svg).
pub fn plot(path: &Path, id: &Identification, dt: f64, shift: f64) -> Result<(), ToolError> {
    if id.frf.is_empty() {
        return Err(ToolError::Runtime(format!(
            "{}: no frequency response was measured, so there is no Bode plot to draw.",
            path.display()
        )));
    }
    let g = grid(&id.frf, dt);
    let model: Vec<_> = g
        .iter()
        .map(|&f| model_response(id, f, dt, shift))
        .collect();
    let label = match &id.estimates.two_mass {
        Some(t) => format!(
            "two-mass fit (J₁ {}, J₂ {}, K_s {})",
            sig(t.j1.value, 4),
            sig(t.j2.value, 4),
            sig(t.ks.value, 4)
        ),
        None => format!(
            "rigid fit (J {}, B {})",
            sig(id.total.j.value, 4),
            sig(id.total.b.value, 3)
        ),
    };
    let mut panels: Vec<Panel> = bode_panels(
        "speed / current",
        "rad/s per A",
        &id.frf,
        &g,
        &model,
        &label,
    )
    .into();
    let f: Vec<f64> = id.frf.iter().map(|p| p.freq_hz).collect();
    let coh: Vec<f64> = id.frf.iter().map(|p| p.coherence).collect();
    panels.push(Panel {
        title: "coherence".into(),
        x_label: "f (Hz)".into(),
        y_label: "γ²".into(),
        series: vec![Series::points("measured", &f, &coh)],
        log_x: true,
        log_y: false,
        legend: Legend::LowerLeft,
    });
    if let (Some(v), false) = (&id.estimates.voltage_route, id.voltage_frf.is_empty()) {
        let gv = grid(&id.voltage_frf, dt);
        let wn = 2.0 * std::f64::consts::PI * v.f_n_hz.value;
        let m: Vec<_> = gv
            .iter()
            .map(|&f| voltage_route::response(v.gain.value, wn, v.zeta.value, 0.0, f, dt, 0.0))
            .collect();
        let label = format!(
            "2nd order (f_n {} Hz, ζ {})",
            sig(v.f_n_hz.value, 4),
            sig(v.zeta.value, 3)
        );
        panels.extend(bode_panels(
            "speed / voltage (paper's route)",
            "rad/s per V",
            &id.voltage_frf,
            &gv,
            &m,
            &label,
        ));
    }
    let name = Path::new(&id.source.trace)
        .file_name()
        .map_or(id.source.trace.clone(), |n| {
            n.to_string_lossy().into_owned()
        });
    let title = format!(
        "{name}: J = {} ± {} kg·m², B = {} ± {}, T_c = {} ± {} N·m{}",
        sig(id.j.value, 3),
        sig(id.j.std, 2),
        sig(id.b.value, 3),
        sig(id.b.std, 2),
        sig(id.coulomb.value, 3),
        sig(id.coulomb.std, 2),
        if id.reliable { "" } else { " (UNRELIABLE)" }
    );
    plot::draw_panels(path, &title, &panels, 2)
}
