//! In-process lockstep runs of the simulated rig, cycle for cycle as a graph runs them, so
//! that a law can be judged on a real-load / emulated-load pair in a fraction of a second.
//!
//! The order of one cycle k is the simulated-rig driver's: the sensors are sampled at
//! t_k = k·T (one [`Rig::sense`], which draws the current noise), the stimulus gives
//! td(t_k), the emulator (if any) turns the sensors into the load-motor current, and the
//! rig integrates [t_k, t_k + T) with both commands held, each clamped to its amplifier's
//! input range (current limit / gain, a NaN command becoming 0) as the driver clamps them.
//! The recorded columns are the trace's: `td`, `td_tq`, `pdm`, `Vdmf`, `t1`, `t1_tq`.

use super::{EmulationInput, EmulationOutput, Emulator};
use crate::params::ParamError;
use crate::rig::{Rig, RigInput, RigParams};
use crate::signal::Signal;
use std::path::Path;

/// The columns of one lockstep run, one entry per cycle.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Cycle start k·T, s.
    pub t: Vec<f64>,
    /// Stimulus td (V at the actuator amplifier; A at the PA228's 1 A/V).
    pub td: Vec<f64>,
    /// True actuator torque Kt₁·i₁ at t_k, N·m.
    pub td_tq: Vec<f64>,
    /// True actuator angle θ₁ at t_k, rad.
    pub pdm: Vec<f64>,
    /// True actuator speed ω₁ at t_k, rad/s (the quantity judged).
    pub vdmf: Vec<f64>,
    /// Load-motor current command applied over the cycle (after the clamp), A.
    pub t1: Vec<f64>,
    /// True load-motor torque Kt₂·i₂ at t_k, N·m.
    pub t1_tq: Vec<f64>,
    /// True far-side speed ω₂ at t_k, rad/s.
    pub omega2: Vec<f64>,
    /// Shaft torque passed to the far side at t_k, N·m.
    pub shaft_torque: Vec<f64>,
    /// What the emulator returned each cycle (empty without an emulator).
    pub emulator: Vec<EmulationOutput>,
}

/// Clamps `v` to ±`max`; NaN becomes 0 (the driver's rule).
fn clamp(v: f64, max: f64) -> f64 {
    if v.is_nan() { 0.0 } else { v.clamp(-max, max) }
}

/// Runs `cycles` cycles of period `dt` (s) of the rig `params` (CSV paths of its load
/// relative to `base_dir`) under the stimulus `td`, with `emulator` commanding the load
/// motor (none: the load-motor command is 0, as with no connection).
pub fn run_lockstep(
    params: &RigParams,
    base_dir: &Path,
    td: &mut Signal,
    mut emulator: Option<&mut Emulator>,
    cycles: usize,
    dt: f64,
) -> Result<Recording, ParamError> {
    let mut rig = Rig::new(params, base_dir)?;
    let a1 = &params.actuator_amp;
    let u1_max = a1.i_limit / a1.gain;
    let (gain2, u2_max) = match &params.load_motor_amp {
        Some(a2) => (a2.gain, a2.i_limit / a2.gain),
        None => (1.0, 0.0),
    };
    let mut r = Recording::default();
    for k in 0..cycles {
        let t = k as f64 * dt;
        let s = rig.sense();
        let u = td.value(t);
        let i2 = match emulator.as_deref_mut() {
            Some(e) => {
                let out = e.step(&EmulationInput {
                    t,
                    count1: s.count1,
                    count2: s.count2,
                    i1: s.i1,
                    edge_time2: s.edge_time2,
                });
                r.emulator.push(out);
                out.i
            }
            None => 0.0,
        };
        let input = RigInput {
            u1: clamp(u, u1_max),
            u2: clamp(i2 / gain2, u2_max),
        };
        rig.step(&input, dt);
        r.t.push(t);
        r.td.push(u);
        r.td_tq.push(s.torque1);
        r.pdm.push(s.theta1);
        r.vdmf.push(s.omega1);
        r.t1.push(input.u2 * gain2);
        r.t1_tq.push(s.torque2);
        r.omega2.push(s.omega2);
        r.shaft_torque.push(s.shaft_torque);
    }
    Ok(r)
}
