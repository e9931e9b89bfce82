//! `hil calibrate-rig --plot`: one panel per step and motor, the measured speed against the
//! speed of the model the step's fit gives, driven by the measured current, and the
//! current under it. PNG or SVG by the file's extension (the drawing of [`crate::plot`]).
//!
//! The model is the fit's own: `J′·dω/dt = Kt₀·i − B′·ω − T_c′·sgn ω` with the figures
//! of that step for the rig file's Kt₀ (before the disc fixes the scale, which moves all
//! three together and so leaves the speed as it is). It starts from the measured speed and
//! runs open loop over the whole step, each current sample held over the period before it
//! (a measured current, [`crate::identify::timing`]), the Coulomb friction implicit (a
//! motor at rest stays at rest until the drive exceeds it). Where the fit is right the two
//! speeds lie on each other; a friction figure off by δ shows as a speed off by δ/B′ on
//! the plateaus, an inertia off as a wrong swing in the multisine.

use std::path::Path;

use super::fit::{BAND_HZ, MotorFit, MotorRecord};
use crate::error::ToolError;
use crate::identify::smoother::kinematics;
use crate::plot::{Panel, Series, draw_panels, sig};

/// One panel: a motor of a step, its samples and its fit.
#[derive(Debug, Clone, Copy)]
pub struct Drawn<'a> {
    /// The step's name (`free`, `disc-actuator`, ...).
    pub step: &'a str,
    /// The motor (`actuator`, `load motor`).
    pub motor: &'a str,
    /// Its samples, as the fit saw them.
    pub samples: &'a MotorRecord,
    /// Its fit.
    pub fit: &'a MotorFit,
}

/// The speed (rad/s) of the fitted model of `f` driven by `current` (A, measured: sample k
/// flowed over the period before it), every `dt` s from `omega0`.
pub fn model_speed(current: &[f64], omega0: f64, dt: f64, f: &MotorFit) -> Vec<f64> {
    let (j, b, tc, kt) = (f.j.value, f.b.value, f.coulomb.value, f.kt_assumed);
    let stick = dt / j * tc;
    let mut w = omega0;
    let mut out = Vec::with_capacity(current.len());
    for (k, &i) in current.iter().enumerate() {
        if k > 0 {
            let free = w + dt / j * (kt * i - b * w);
            w = if free > stick {
                free - stick
            } else if free < -stick {
                free + stick
            } else {
                0.0
            };
        }
        out.push(w);
    }
    out
}

/// The panel of `d`: measured speed (at the fit's band, gaps left blank) and the model's,
/// the current under them.
pub fn panel(d: &Drawn) -> Panel {
    let rec = &d.samples.record;
    let dt = rec.dt;
    let t: Vec<f64> = (0..rec.len()).map(|k| rec.t0 + k as f64 * dt).collect();
    let mut measured = kinematics(&rec.theta, dt, BAND_HZ).omega;
    let model = model_speed(
        &rec.current,
        measured.first().copied().unwrap_or(0.0),
        dt,
        d.fit,
    );
    let mut current = rec.current.clone();
    for (k, _) in d.samples.gaps.iter().enumerate().filter(|(_, g)| **g) {
        measured[k] = f64::NAN;
        current[k] = f64::NAN;
    }
    let f = d.fit;
    Panel {
        title: format!(
            "{}, {}: J′ {} kg·m², B′ {} N·m·s/rad, T_c′ {} N·m",
            d.step,
            d.motor,
            sig(f.j.value, 4),
            sig(f.b.value, 3),
            sig(f.coulomb.value, 4)
        ),
        x_label: "t (s)".into(),
        y_label: "ω (rad/s)".into(),
        series: vec![
            Series::line("measured speed", &t, &measured)
                .width(3)
                .color(6),
            Series::line("fitted model, driven by the measured current", &t, &model)
                .width(1)
                .color(1),
        ],
        residual: Some(Box::new(Panel {
            y_label: "i (A)".into(),
            series: vec![
                Series::line("measured current", &t, &current)
                    .width(1)
                    .color(0),
            ],
            ..Panel::default()
        })),
        ..Panel::default()
    }
}

/// Draws the panels of `drawn` (two columns: one row per step) into `path` (.png or .svg)
/// under `title`.
pub fn plot(path: &Path, title: &str, drawn: &[Drawn]) -> Result<(), ToolError> {
    let panels: Vec<Panel> = drawn.iter().map(panel).collect();
    draw_panels(path, title, &panels, 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::estimate::Value;

    fn fit(j: f64, b: f64, tc: f64) -> MotorFit {
        MotorFit {
            kt_assumed: 0.04,
            j: Value::new(j, 0.0),
            b: Value::new(b, 0.0),
            coulomb: Value::new(tc, 0.0),
            filled: 0,
            fallback: 0,
            left_out: 0,
        }
    }

    /// A constant current settles at (Kt·i − T_c)/B; below the Coulomb friction a motor at
    /// rest stays at rest, and one that turns comes to rest without chatter.
    #[test]
    fn the_model_settles_sticks_and_stops() {
        let f = fit(3e-6, 2e-6, 4e-3);
        let dt = 1e-3;
        let w = model_speed(&vec![0.2; 20_000], 0.0, dt, &f);
        let end = (0.04 * 0.2 - 4e-3) / 2e-6;
        assert!(
            (w[w.len() - 1] / end - 1.0).abs() < 1e-5,
            "{} vs {end}",
            w[w.len() - 1]
        );
        assert!(
            model_speed(&vec![0.09; 100], 0.0, dt, &f)
                .iter()
                .all(|&w| w == 0.0)
        );
        let coast = model_speed(&vec![0.0; 2000], 50.0, dt, &f);
        assert!(coast[1000..].iter().all(|&w| w == 0.0), "{:?}", &coast[..5]);
        assert!(coast.windows(2).all(|p| p[1] <= p[0]));
    }
}
