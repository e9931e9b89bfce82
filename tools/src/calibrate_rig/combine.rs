//! The steps of a calibration and how their fits combine into each motor's Kt, J, B and
//! Coulomb friction.
//!
//! Each step runs both motors at once, each under its own speed loop:
//!
//! 1. `free`: shaft off; both motors alone.
//! 2. `disc-actuator`: shaft off, the reference disc on the actuator.
//! 3. `disc-load-motor`: shaft off, the disc on the load motor.
//!
//! With the torque constant assumed to be `Kt₀` (the rig file's), a fit gives
//! `J' = J·Kt₀/Kt` and likewise B', T_c'. A motor's alone figures are the weighted mean of
//! the two steps in which it runs alone; the step with the disc on it gives
//! `J'_d = (J + J_disc)·Kt₀/Kt`, hence
//!
//! `Kt = Kt₀ · J_disc / (J'_d − J')`,  `J = J'·Kt/Kt₀`,  `B = B'·Kt/Kt₀`,  `T_c = T_c'·Kt/Kt₀`,
//!
//! with `σ(Kt)/Kt = √((σ(J'_d)² + σ(J')²)/(J'_d − J')² + (σ(J_disc)/J_disc)²)` and the
//! relative uncertainties of J, B, T_c those of J', B', T_c' and of Kt in quadrature.
//! Ke is set equal to Kt (SI units, an ideal brushed motor).

use super::fit::MotorFit;
use crate::error::ToolError;
use crate::identify::estimate::Value;
use hil_models::rig::{Shaft, Side};
use serde::Serialize;

/// One step of the experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// Short name (trace file suffix, `--step`).
    pub name: &'static str,
    /// The set-up: what the sim rig is told, what an operator does on hardware.
    #[serde(skip)]
    pub shaft: Shaft,
    /// What the operator does before the step.
    pub instruction: &'static str,
}

/// The three steps for a disc of inertia `disc_j` (kg·m²), in order.
pub fn steps(disc_j: f64) -> Vec<Step> {
    vec![
        Step {
            name: "free",
            shaft: Shaft::Removed,
            instruction: "take the shaft off (both motors free, nothing on their shaft ends)",
        },
        Step {
            name: "disc-actuator",
            shaft: Shaft::Disc {
                on: Side::Actuator,
                j: disc_j,
            },
            instruction: "fix the reference disc on the actuator's shaft end (shaft still off)",
        },
        Step {
            name: "disc-load-motor",
            shaft: Shaft::Disc {
                on: Side::LoadMotor,
                j: disc_j,
            },
            instruction: "move the reference disc to the load motor's shaft end (shaft still off)",
        },
    ]
}

/// One motor's calibrated figures, each with its standard uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Calibrated {
    /// Torque constant, N·m/A (Ke is set equal).
    pub kt: Value,
    /// Rotor inertia, kg·m².
    pub j: Value,
    /// Viscous friction, N·m·s/rad.
    pub b: Value,
    /// Coulomb friction, N·m.
    pub coulomb: Value,
}

/// The fits of both motors in each step, `[actuator, load motor]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepFits {
    /// Step `free`.
    pub free: [MotorFit; 2],
    /// Step `disc-actuator`.
    pub disc_actuator: [MotorFit; 2],
    /// Step `disc-load-motor`.
    pub disc_load_motor: [MotorFit; 2],
}

/// The result of a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Calibration {
    /// The actuator.
    pub actuator: Calibrated,
    /// The load motor.
    pub load_motor: Calibrated,
    /// The reference disc's inertia, kg·m².
    pub disc_j: Value,
    /// What each step gave.
    pub fits: StepFits,
}

/// Weighted mean of estimates of one quantity (weights 1/σ²; plain mean if a σ is 0).
fn mean(v: &[Value]) -> Value {
    if v.iter().any(|x| x.std <= 0.0) {
        let m = v.iter().map(|x| x.value).sum::<f64>() / v.len() as f64;
        return Value::new(m, 0.0);
    }
    let w: f64 = v.iter().map(|x| 1.0 / (x.std * x.std)).sum();
    let m = v.iter().map(|x| x.value / (x.std * x.std)).sum::<f64>() / w;
    Value::new(m, 1.0 / w.sqrt())
}

/// `v` scaled by `s` with the relative uncertainty `rel_s` of `s` added in quadrature.
fn scaled(v: Value, s: f64, rel_s: f64) -> Value {
    let x = v.value * s;
    let rel = if v.value != 0.0 {
        v.std / v.value.abs()
    } else {
        0.0
    };
    Value::new(x, x.abs() * (rel * rel + rel_s * rel_s).sqrt())
}

/// One motor from its two alone fits and its fit with the disc.
fn motor(
    alone: [MotorFit; 2],
    with_disc: MotorFit,
    disc: Value,
    which: &str,
) -> Result<Calibrated, ToolError> {
    let kt0 = alone[0].kt_assumed;
    let j = mean(&[alone[0].j, alone[1].j]);
    let b = mean(&[alone[0].b, alone[1].b]);
    let c = mean(&[alone[0].coulomb, alone[1].coulomb]);
    let dj = with_disc.j.value - j.value;
    let dj_std = (with_disc.j.std.powi(2) + j.std.powi(2)).sqrt();
    if !(dj.is_finite() && dj > 3.0 * dj_std && dj > 0.0) {
        return Err(ToolError::Runtime(format!(
            "the {which} turned no heavier with the disc on (J/Kt {:.4e} alone, {:.4e} with the disc, not 3 σ apart); was the disc fixed on the {which}?",
            j.value / kt0,
            with_disc.j.value / kt0
        )));
    }
    let s = disc.value / dj;
    let rel_s = ((with_disc.j.std.powi(2) + j.std.powi(2)) / (dj * dj)
        + (disc.std / disc.value).powi(2))
    .sqrt();
    Ok(Calibrated {
        kt: Value::new(kt0 * s, kt0 * s * rel_s),
        j: scaled(j, s, rel_s),
        b: scaled(b, s, rel_s),
        coulomb: scaled(c, s, rel_s),
    })
}

/// Combines the three steps' fits (each motor fitted with its rig-file Kt) with the disc's
/// inertia `disc` (kg·m²).
pub fn combine(fits: StepFits, disc: Value) -> Result<Calibration, ToolError> {
    let a = motor(
        [fits.free[0], fits.disc_load_motor[0]],
        fits.disc_actuator[0],
        disc,
        "actuator",
    )?;
    let l = motor(
        [fits.free[1], fits.disc_actuator[1]],
        fits.disc_load_motor[1],
        disc,
        "load motor",
    )?;
    Ok(Calibration {
        actuator: a,
        load_motor: l,
        disc_j: disc,
        fits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit(kt0: f64, kt: f64, j: f64, b: f64, c: f64, rel: f64) -> MotorFit {
        let s = kt0 / kt;
        let v = |x: f64| Value::new(x * s, x * s * rel);
        MotorFit {
            kt_assumed: kt0,
            j: v(j),
            b: v(b),
            coulomb: v(c),
            filled: 0,
            fallback: 0,
            left_out: 0,
        }
    }

    /// Exact fits give back the true Kt, J, B, T_c; the uncertainty of Kt follows the
    /// formula of the module documentation.
    #[test]
    fn the_disc_fixes_the_scale() {
        let (kt0, disc) = (0.0373, 4.5e-6);
        let (kt1, j1, b1, c1) = (0.039, 3.4e-6, 2.0e-6, 4.5e-3);
        let (kt2, j2, b2, c2) = (0.036, 3.0e-6, 2.6e-6, 3.9e-3);
        let rel = 0.001;
        let a = fit(kt0, kt1, j1, b1, c1, rel);
        let ad = fit(kt0, kt1, j1 + disc, b1, c1, rel);
        let l = fit(kt0, kt2, j2, b2, c2, rel);
        let ld = fit(kt0, kt2, j2 + disc, b2, c2, rel);
        let fits = StepFits {
            free: [a, l],
            disc_actuator: [ad, l],
            disc_load_motor: [a, ld],
        };
        let c = combine(fits, Value::new(disc, 0.0)).unwrap();
        for (got, want) in [
            (c.actuator.kt.value, kt1),
            (c.actuator.j.value, j1),
            (c.actuator.b.value, b1),
            (c.actuator.coulomb.value, c1),
            (c.load_motor.kt.value, kt2),
            (c.load_motor.j.value, j2),
            (c.load_motor.b.value, b2),
            (c.load_motor.coulomb.value, c2),
        ] {
            assert!((got / want - 1.0).abs() < 1e-12, "{got} vs {want}");
        }
        let jp = j1 * kt0 / kt1;
        let jd = (j1 + disc) * kt0 / kt1;
        let want = ((jd * rel).powi(2) + (jp * rel).powi(2) / 2.0).sqrt() / (jd - jp);
        assert!((c.actuator.kt.rel_std() / want - 1.0).abs() < 1e-9);
        let bad = StepFits {
            disc_actuator: [a, l],
            ..fits
        };
        assert!(combine(bad, Value::new(disc, 0.0)).is_err());
    }
}
