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
use crate::plot::{self, Panel, Series, sig};

fn grid(points: &[FrfPoint], dt: f64) -> Vec<f64> {
    let (lo, hi) = points.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.freq_hz), b.max(p.freq_hz))
    });
    let (lo, hi) = (lo / 1.2, (hi * 1.2).min(0.499 / dt));
    (0..=400)
        .map(|i| lo * (hi / lo).powf(i as f64 / 400.0))
        .collect()
}

/// The measured points as two series: coherent (γ² ≥ `min_coherence`) and the rest.
fn measured(
    points: &[FrfPoint],
    min_coherence: f64,
    value: impl Fn(&FrfPoint) -> f64,
) -> [Series; 2] {
    let split = |good: bool| -> (Vec<f64>, Vec<f64>) {
        points
            .iter()
            .filter(|p| (p.coherence >= min_coherence) == good)
            .map(|p| (p.freq_hz, value(p)))
            .unzip()
    };
    let ((fg, vg), (fb, vb)) = (split(true), split(false));
    [
        Series::points(format!("measured, γ² ≥ {min_coherence}"), &fg, &vg),
        Series::points(format!("measured, γ² < {min_coherence}"), &fb, &vb),
    ]
}

fn bode_panels(
    what: &str,
    unit: &str,
    points: &[FrfPoint],
    grid: &[f64],
    model: &[rustfft::num_complex::Complex<f64>],
    label: &str,
    min_coherence: f64,
) -> [Panel; 2] {
    let line = |v: &dyn Fn(&rustfft::num_complex::Complex<f64>) -> f64| {
        Series::line(label, grid, &model.iter().map(v).collect::<Vec<_>>())
    };
    let mut mag = vec![line(&|h| h.norm())];
    mag.extend(measured(points, min_coherence, |p| p.magnitude));
    let mut ph = vec![line(&|h| h.arg().to_degrees())];
    ph.extend(measured(points, min_coherence, |p| p.phase_deg));
    [
        Panel {
            title: format!("{what}: magnitude"),
            x_label: "f (Hz)".into(),
            y_label: format!("|H| ({unit})"),
            series: mag,
            log_x: true,
            log_y: true,
            residual: None,
        },
        Panel {
            title: format!("{what}: phase"),
            x_label: "f (Hz)".into(),
            y_label: "∠H (°)".into(),
            series: ph,
            log_x: true,
            log_y: false,
            residual: None,
        },
    ]
}

/// Draws the plot of `id` (sample period `dt`, current timing shift `shift`) into `path`
/// (.png or .svg); points below `min_coherence` are drawn apart.
pub fn plot(
    path: &Path,
    id: &Identification,
    dt: f64,
    shift: f64,
    min_coherence: f64,
) -> Result<(), ToolError> {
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
        min_coherence,
    )
    .into();
    panels.push(Panel {
        title: "coherence".into(),
        x_label: "f (Hz)".into(),
        y_label: "γ²".into(),
        // An empty first series keeps the points' colours those of the Bode panels.
        series: std::iter::once(Series::line("", &[], &[]))
            .chain(measured(&id.frf, min_coherence, |p| p.coherence))
            .collect(),
        log_x: true,
        log_y: false,
        residual: None,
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
            min_coherence,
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
