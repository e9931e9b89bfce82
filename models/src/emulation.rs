//! Emulation laws: the load-motor current that makes the far side of the rig behave like a
//! load that is not there.
//!
//! Inverse dynamics (the paper): the emulator motor (own inertia J₂, viscous B₂, Coulomb
//! T_c2) must add the torque that turns itself into the virtual load,
//! `i = −((J_L − J₂)·α̂ + T_L(ω̂) − B₂·ω̂ − T_c2·sgn(ω̂)) / Kt₂`, where `T_L` is the load's
//! torque without its inertial term. α̂ and ω̂ come from an estimator on the emulator
//! motor's encoder.

use crate::estimate::{Estimate, EstimatorSpec, FilteredDifference};
use crate::load::Load;
use crate::motor::MotorParams;
use serde::{Deserialize, Serialize};

/// An emulation law, as written in graph files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LawSpec {
    /// The paper's inverse dynamics with the emulator motor's own J and B compensated.
    InverseDynamics {
        /// Source of ω̂ and α̂.
        #[serde(default)]
        estimator: EstimatorSpec,
    },
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec::InverseDynamics {
            estimator: EstimatorSpec::default(),
        }
    }
}

/// Inputs of one emulation step, from the rig's sensors.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulationInput {
    /// Model time, s.
    pub t: f64,
    /// Actuator encoder count.
    pub count1: i64,
    /// Emulator-motor encoder count.
    pub count2: i64,
    /// Measured actuator current, A.
    pub i1: f64,
}

/// Output of one emulation step.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulationOutput {
    /// Load-motor current command, A.
    pub i: f64,
    /// The estimate used, rad, rad/s, rad/s².
    pub estimate: Estimate,
    /// Torque the virtual load exerts (resisting), N·m.
    pub torque_ref: f64,
}

/// A running emulation law.
pub struct Emulator {
    load: Box<dyn Load + Send>,
    motor: MotorParams,
    estimator: FilteredDifference,
}

impl Emulator {
    /// `load`: the virtual load; `motor`: the emulator motor's identified parameters;
    /// `q`: encoder resolution, rad/count; `dt`: cycle period, s.
    pub fn new(
        law: &LawSpec,
        load: Box<dyn Load + Send>,
        motor: MotorParams,
        q: f64,
        dt: f64,
    ) -> Self {
        let LawSpec::InverseDynamics { estimator } = law;
        let EstimatorSpec::FilteredDifference { cutoff_hz } = *estimator;
        Emulator {
            load,
            motor,
            estimator: FilteredDifference::new(q, dt, cutoff_hz),
        }
    }

    /// One step: the current command for the inputs of this cycle, clamped to the motor's
    /// current limit.
    pub fn step(&mut self, input: &EmulationInput) -> EmulationOutput {
        let est = self.estimator.update(input.count2);
        let m = &self.motor;
        let t_load = self.load.torque(input.t, est.theta, est.omega);
        let own = m.b * est.omega + m.coulomb * (est.omega / 0.05).tanh();
        let torque_ref = self.load.inertia() * est.alpha + t_load;
        let i = -((self.load.inertia() - m.j) * est.alpha + t_load - own) / m.kt;
        EmulationOutput {
            i: i.clamp(-m.i_max, m.i_max),
            estimate: est,
            torque_ref,
        }
    }
}
