//! Classical fourth-order Runge–Kutta on `n` equal substeps: the reference integrator of the
//! rig plant (`integrator: (method: Rk4)`); see the module documentation of `rig` for how
//! `n` is chosen and the error it leaves.

use super::{Plant, X};
use crate::amplifier::{AmplifierMode, AmplifierParams};
use crate::encoder::Encoder;
use crate::motor::MotorParams;

/// Largest substep (s) allowed by the linear and friction rates of the parameters.
pub(super) fn static_step(plant: &Plant) -> f64 {
    let p = &plant.params;
    let ig = &p.integrator;
    let (mut osc, mut dec) = (0.0f64, 0.0f64);
    let rigid = plant.ks.is_none();
    let j_side1 = if rigid {
        plant.j1 + plant.j_far
    } else {
        plant.j1
    };
    let j_side2 = if rigid {
        plant.j1 + plant.j_far
    } else {
        plant.j_far
    };
    let mut motor = |m: &MotorParams, a: &AmplifierParams, j: f64| {
        if m.l > 0.0 {
            dec = dec.max(m.r / m.l);
            osc = osc.max((m.kt * m.ke / (m.l * j)).sqrt());
        } else {
            dec = dec.max(m.kt * m.ke / (m.r * j));
        }
        if a.mode == AmplifierMode::Transconductance {
            dec = dec.max(a.omega_c());
        }
        dec = dec.max(m.friction_slope() / j);
    };
    motor(&p.actuator, &p.actuator_amp, j_side1);
    if let (Some(m), Some(a)) = (&p.load_motor, &p.load_motor_amp) {
        motor(m, a, j_side2);
    }
    if let Some(ks) = plant.ks {
        let inv = 1.0 / plant.j1 + 1.0 / plant.j_far;
        osc = osc.max((ks * inv).sqrt());
        dec = dec.max(plant.c * inv);
    }
    let mut h = f64::INFINITY;
    if osc > 0.0 {
        h = h.min(ig.h_omega / osc);
    }
    if dec > 0.0 {
        h = h.min(ig.h_decay / dec);
    }
    h
}

/// Number of substeps for a step of `dt` (s) from state `x`.
pub(super) fn substeps(plant: &Plant, h_static: f64, x: &X, dt: f64) -> u32 {
    if let Some(n) = plant.params.integrator.substeps {
        return n;
    }
    let mut h = h_static;
    if let Some(l) = &plant.load {
        let jl = if plant.ks.is_none() {
            plant.j1 + plant.j_far
        } else {
            plant.j_far
        };
        let rate = l.damping(x[3]) / jl;
        if rate > 0.0 {
            h = h.min(plant.params.integrator.h_decay / rate);
        }
    }
    if !h.is_finite() {
        return 1;
    }
    ((dt / h).ceil() as u32).clamp(1, 1_000_000)
}

/// Integrates `x` from `t0` over `dt` on `n` substeps, recording encoder edge times.
pub(super) fn step(
    plant: &mut Plant,
    encoder: &Encoder,
    x_state: &mut X,
    t0: f64,
    dt: f64,
    n: u32,
    edge_time: &mut [f64; 2],
) {
    let h = dt / n as f64;
    for k in 0..n {
        let t = t0 + k as f64 * h;
        let x = *x_state;
        let add = |a: &X, b: &X, s: f64| -> X {
            let mut o = *a;
            for q in 0..6 {
                o[q] += s * b[q];
            }
            o
        };
        let (k1, _) = plant.deriv(t, &x);
        let (k2, _) = plant.deriv(t + 0.5 * h, &add(&x, &k1, 0.5 * h));
        let (k3, _) = plant.deriv(t + 0.5 * h, &add(&x, &k2, 0.5 * h));
        let (k4, _) = plant.deriv(t + h, &add(&x, &k3, h));
        let mut nx = x;
        for q in 0..6 {
            nx[q] += h / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q]);
        }
        let t_next = t0 + (k + 1) as f64 * h;
        if let Some(te) = encoder.edge_time(x[0], t, nx[0], t_next) {
            edge_time[0] = te;
        }
        if let Some(te) = encoder.edge_time(x[2], t, nx[2], t_next) {
            edge_time[1] = te;
        }
        *x_state = nx;
    }
}
