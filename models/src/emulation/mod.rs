//! Emulation laws: the load-motor current that makes the far side of the rig behave like a
//! load that is not there.
//!
//! Notation: actuator J₁, B₁, T_c1 (Coulomb), Kt₁; emulator (load) motor J₂, B₂, T_c2, Kt₂;
//! virtual load J_L and `T_L(t, θ, ω)` (its torque without the inertial term, any
//! [`Load`]: inertia, fan, friction, active, wheel, sums). `f₂(ω) = B₂ω + T_c2·σ` is the
//! emulator motor's own friction as the load model compensates it, σ ∈ [−1, 1] the
//! Coulomb fraction the law believes in.
//!
//! * **Inverse dynamics** (the paper, [`LawSpec::InverseDynamics`]):
//!   `i₂ = ((J₂ − J_L)·α̂ + f₂(ω̂) − T_L(ω̂))/Kt₂` with α̂, ω̂ from an estimator on the
//!   emulator motor's encoder. With raw differencing (ω̂, α̂ both backward differences, the
//!   command held over the next cycle) the rigid loop is `a_k = −(k/2)(a_{k−1} + a_{k−2})`,
//!   `k = (J_L − J₂)/(J₁ + J₂)`: stable only for −1 < k < 2 (the rule of thumb |k| < 1 is
//!   the conservative half), with torque noise of order (J_L − J₂)·q/T² from quantisation.
//!   σ is `tanh(ω̂/coulomb_speed)` (`coulomb_sign: Smooth`, the paper's) or the stick–slip
//!   friction observer of [`friction`] (`coulomb_sign: StickSlip`).
//! * **Model following** (Akpolat, Asher & Clare 1999, [`LawSpec::ModelFollowing`]): a
//!   reference model of actuator + virtual load,
//!   `(J₁ + J_L)·dω_ref/dt = Kt₁·i₁ − B₁ω_ref − T_c1(ω_ref) − T_L(ω_ref)`, driven by the
//!   measured actuator current i₁, gives ω_ref; the load current is the feed-forward
//!   `((J₂ − J_L)·α_ref + f₂(ω_ref) − T_L(ω_ref))/Kt₂` plus a PI on `ω_ref − ω̂₂` (gain for a
//!   crossover `bandwidth_hz` on the rig inertia J₁ + J₂, integral zero at a quarter of it,
//!   conditional-integration anti-windup), clamped to the current limit.
//! * **Adaptive model following** ([`LawSpec::AdaptiveModelFollowing`], see
//!   [`model_following`]): the same structure with (a) the Coulomb compensation taken from
//!   the reference model's own friction state, so that the load motor breaks away and
//!   sticks when the real rig would, (b) the feed-forward computed for the coming cycle and
//!   the torque the last cycle missed (the actuator current is known only at the end of a
//!   cycle) repaid in the next, with a slow speed loop on the measured speed for the rest,
//!   (c) the observer told the friction the reference predicts, and (d) online
//!   identification ([`adaptation`]) of what the emulated rig reveals of itself — its total
//!   inertia, viscous and Coulomb friction in the emulator's torque scale — so that errors
//!   common to both motors' parameters cancel. What no sensor of the rig reveals (how the
//!   totals split between the two motors, and the absolute torque scale) stays the rig
//!   file's.
//!
//! Timing: the sensors of cycle k carry i₁(t_k), the actuator current over the cycle that
//! has just ended; the reference model and the observer integrate that interval with it.

pub mod adaptation;
pub mod friction;
pub mod harness;
mod inverse_dynamics;
pub mod model_following;
pub mod search;
mod stability;

pub use stability::{Stability, stability};

use crate::estimate::{Estimate, Estimator, EstimatorSpec, ObserverPlant};
use crate::load::Load;
use crate::motor::MotorParams;
use serde::{Deserialize, Serialize};

fn default_true() -> bool {
    true
}
fn default_comp_speed() -> f64 {
    0.5
}
fn default_mf_estimator() -> EstimatorSpec {
    EstimatorSpec::Observer { bandwidth_hz: 40.0 }
}
fn default_mf_bandwidth() -> f64 {
    40.0
}
fn default_amf_bandwidth() -> f64 {
    10.0
}
fn default_substeps() -> u32 {
    10
}
fn default_id_hz() -> f64 {
    20.0
}
fn default_kt_spread() -> f64 {
    0.1
}

/// How inverse dynamics chooses the sign (fraction σ) of its Coulomb compensation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub enum CoulombSign {
    /// `σ = tanh(ω̂/coulomb_speed)` from the speed estimate (the paper's).
    #[default]
    Smooth,
    /// Stick–slip friction observer ([`friction::StickSlip`]): σ follows the sign of the
    /// speed predicted for the coming cycle while sliding; at rest the load motor pushes the
    /// fraction of its friction that the actuator's static friction would be holding.
    StickSlip,
}

/// An emulation law, as written in graph files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LawSpec {
    /// The paper's inverse dynamics with the emulator motor's own J and B (and Coulomb
    /// friction) compensated.
    InverseDynamics {
        /// Source of ω̂ and α̂.
        #[serde(default)]
        estimator: EstimatorSpec,
        /// Compensate the emulator motor's Coulomb friction (default true).
        #[serde(default = "default_true")]
        compensate_coulomb: bool,
        /// Speed scale of the sign function used for that compensation, rad/s (default 0.5).
        #[serde(default = "default_comp_speed")]
        coulomb_speed: f64,
        /// How the sign of the compensation is chosen (default `Smooth`).
        #[serde(default)]
        coulomb_sign: CoulombSign,
    },
    /// Model following: reference model of actuator + virtual load driven by the measured
    /// actuator current; feed-forward plus PI on the speed error.
    ModelFollowing {
        /// Source of ω̂₂ for the PI (default `Observer(bandwidth_hz: 40)`).
        #[serde(default = "default_mf_estimator")]
        estimator: EstimatorSpec,
        /// Crossover of the speed loop, Hz (default 40).
        #[serde(default = "default_mf_bandwidth")]
        bandwidth_hz: f64,
        /// Use the feed-forward (default true; false = PI only).
        #[serde(default = "default_true")]
        feedforward: bool,
        /// Speed scale of the sign function of the Coulomb compensation, rad/s (default 0.5).
        #[serde(default = "default_comp_speed")]
        coulomb_speed: f64,
        /// Integration substeps of the reference model per cycle (default 10).
        #[serde(default = "default_substeps")]
        substeps: u32,
    },
    /// Model following with stick–slip-consistent friction compensation, a one-step
    /// predicted feed-forward and online identification of the rig (module doc).
    AdaptiveModelFollowing {
        /// Source of ω̂₂ for the PI (default `Observer(bandwidth_hz: 40)`).
        #[serde(default = "default_mf_estimator")]
        estimator: EstimatorSpec,
        /// Crossover of the speed loop on the measured speed, Hz (default 10: the
        /// feed-forward carries the fast part).
        #[serde(default = "default_amf_bandwidth")]
        bandwidth_hz: f64,
        /// Identify the rig's totals online (default true; false = the rig file's values).
        #[serde(default = "default_true")]
        adapt: bool,
        /// Low-pass of the identification's regression filter, Hz (default 20).
        #[serde(default = "default_id_hz")]
        identification_hz: f64,
        /// How well the rig file's torque constants are known, relative (default 0.1, a
        /// datasheet's; ≈ 0.02 when Kt = Ke was measured from the back-EMF): weighs them
        /// against the identified totals in the estimate of the torque scale.
        #[serde(default = "default_kt_spread")]
        kt_spread: f64,
        /// Integration substeps of the reference model per cycle (default 10).
        #[serde(default = "default_substeps")]
        substeps: u32,
    },
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec::InverseDynamics {
            estimator: EstimatorSpec::default(),
            compensate_coulomb: true,
            coulomb_speed: default_comp_speed(),
            coulomb_sign: CoulombSign::Smooth,
        }
    }
}

impl LawSpec {
    /// The paper's inverse dynamics with an estimator and the default compensation.
    pub fn inverse_dynamics(estimator: EstimatorSpec) -> Self {
        LawSpec::InverseDynamics {
            estimator,
            compensate_coulomb: true,
            coulomb_speed: default_comp_speed(),
            coulomb_sign: CoulombSign::Smooth,
        }
    }

    /// Model following with an observer of `bandwidth_hz` and a speed loop of the same
    /// crossover, the other settings at their defaults.
    pub fn model_following(bandwidth_hz: f64) -> Self {
        LawSpec::ModelFollowing {
            estimator: EstimatorSpec::Observer { bandwidth_hz },
            bandwidth_hz,
            feedforward: true,
            coulomb_speed: default_comp_speed(),
            substeps: default_substeps(),
        }
    }

    /// Adaptive model following with every setting at its default.
    pub fn adaptive() -> Self {
        LawSpec::AdaptiveModelFollowing {
            estimator: default_mf_estimator(),
            bandwidth_hz: default_amf_bandwidth(),
            adapt: true,
            identification_hz: default_id_hz(),
            kt_spread: default_kt_spread(),
            substeps: default_substeps(),
        }
    }

    /// The estimator the law uses.
    pub fn estimator(&self) -> &EstimatorSpec {
        match self {
            LawSpec::InverseDynamics { estimator, .. }
            | LawSpec::ModelFollowing { estimator, .. }
            | LawSpec::AdaptiveModelFollowing { estimator, .. } => estimator,
        }
    }

    /// True for the laws meant for a rig known only to a few percent (adaptive model
    /// following, inverse dynamics with the stick–slip observer): [`stability`] checks them
    /// against a true rig ±10 % off as well.
    pub fn is_for_uncertain_rig(&self) -> bool {
        matches!(
            self,
            LawSpec::AdaptiveModelFollowing { .. }
                | LawSpec::InverseDynamics {
                    coulomb_sign: CoulombSign::StickSlip,
                    ..
                }
        )
    }

    /// True for the laws built on a reference model (model following, adaptive or not).
    pub fn is_model_following(&self) -> bool {
        !matches!(self, LawSpec::InverseDynamics { .. })
    }

    /// Checks the settings; the message says what would be valid.
    pub fn validate(&self, dt: f64) -> Result<(), String> {
        self.estimator().validate(dt)?;
        let loop_and_substeps = |bandwidth_hz: f64, substeps: u32| {
            if !(bandwidth_hz.is_finite() && bandwidth_hz > 0.0 && bandwidth_hz * dt <= 0.15) {
                return Err(format!(
                    "`bandwidth_hz` of the speed loop must be above 0 and at most {} Hz (0.15/T) at this rate, got {bandwidth_hz}",
                    0.15 / dt
                ));
            }
            if !(1..=1000).contains(&substeps) {
                return Err(format!("`substeps` must be 1 to 1000, got {substeps}"));
            }
            Ok(())
        };
        let cs = match *self {
            LawSpec::InverseDynamics { coulomb_speed, .. } => coulomb_speed,
            LawSpec::ModelFollowing {
                coulomb_speed,
                bandwidth_hz,
                substeps,
                ..
            } => {
                loop_and_substeps(bandwidth_hz, substeps)?;
                coulomb_speed
            }
            LawSpec::AdaptiveModelFollowing {
                bandwidth_hz,
                substeps,
                identification_hz,
                kt_spread,
                ..
            } => {
                loop_and_substeps(bandwidth_hz, substeps)?;
                if !(kt_spread.is_finite() && kt_spread > 0.0 && kt_spread <= 1.0) {
                    return Err(format!(
                        "`kt_spread` must be a relative spread above 0 and at most 1 (e.g. 0.1), got {kt_spread}"
                    ));
                }
                if !(identification_hz.is_finite()
                    && identification_hz > 0.0
                    && identification_hz * dt <= 0.1)
                {
                    return Err(format!(
                        "`identification_hz` must be above 0 and at most {} Hz (0.1/T) at this rate, got {identification_hz}",
                        0.1 / dt
                    ));
                }
                1.0
            }
        };
        if !(cs.is_finite() && cs > 0.0) {
            return Err(format!(
                "`coulomb_speed` must be a positive speed in rad/s (e.g. 0.5), got {cs}"
            ));
        }
        Ok(())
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
    /// Time of the last emulator-motor encoder edge, s.
    pub edge_time2: f64,
}

/// Output of one emulation step.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulationOutput {
    /// Load-motor current command, A.
    pub i: f64,
    /// The estimate used, rad, rad/s, rad/s².
    pub estimate: Estimate,
    /// Torque the virtual load exerts (resisting), J_L·α + T_L, N·m.
    pub torque_ref: f64,
    /// Reference speed (model following; the estimate for inverse dynamics), rad/s.
    pub omega_ref: f64,
    /// Feed-forward part of the current, A.
    pub i_ff: f64,
    /// Feedback (PI) part of the current, A.
    pub i_fb: f64,
}

/// What the emulator knows of the rig.
#[derive(Debug, Clone)]
pub struct EmulatorRig {
    /// The actuator's identified parameters.
    pub actuator: MotorParams,
    /// The emulator motor's identified parameters.
    pub motor: MotorParams,
    /// Current limit of the emulator motor (its amplifier's and its own), A.
    pub i_limit: f64,
    /// Encoder resolution, rad/count.
    pub q: f64,
    /// Cycle period, s.
    pub dt: f64,
    /// Torsional stiffness of the shaft, N·m/rad (none: rigid). No law uses it: at
    /// 2000 counts/rev one count of twist is ≈ 1.3 N·m on the paper's shaft, far above the
    /// torques emulated.
    pub shaft_stiffness: Option<f64>,
}

impl EmulatorRig {
    /// Test fixture: two Pittman 9232 motors on a rigid shaft, 5 A, 2000-count encoders,
    /// 1 kHz.
    #[cfg(test)]
    pub(crate) fn pittman_pair() -> EmulatorRig {
        EmulatorRig {
            actuator: crate::motor::MotorParams::pittman_9232(),
            motor: crate::motor::MotorParams::pittman_9232(),
            i_limit: 5.0,
            q: 2.0 * std::f64::consts::PI / 2000.0,
            dt: 1e-3,
            shaft_stiffness: None,
        }
    }

    /// What a load model knows of the rig from its rig file, at cycle period `dt` (s):
    /// `None` when the file has no load motor with its amplifier.
    pub fn from_rig(rig: &crate::rig::RigParams, dt: f64) -> Option<EmulatorRig> {
        let motor = rig.load_motor.clone()?;
        let amp = rig.load_motor_amp.as_ref()?;
        Some(EmulatorRig {
            i_limit: motor.i_max.min(amp.i_limit),
            actuator: rig.actuator.clone(),
            motor,
            q: crate::encoder::Encoder::new(&rig.encoder).q(),
            dt,
            shaft_stiffness: rig.coupling.stiffness(),
        })
    }

    /// Total inertia on the shaft, J₁ + J₂, kg·m².
    pub fn inertia(&self) -> f64 {
        self.actuator.j + self.motor.j
    }
}

/// The running state of one law.
enum Law {
    Inverse(inverse_dynamics::InverseDynamics),
    Following(Box<model_following::ModelFollowing>),
}

/// A running emulation law.
pub struct Emulator {
    load: Box<dyn Load + Send>,
    rig: EmulatorRig,
    estimator: Estimator,
    law: Law,
}

fn smooth_sign(omega: f64, speed: f64) -> f64 {
    (omega / speed).tanh()
}

impl Emulator {
    /// `law`: the law; `load`: the virtual load; `rig`: what the emulator knows of the rig.
    pub fn new(law: &LawSpec, load: Box<dyn Load + Send>, rig: EmulatorRig) -> Self {
        let estimator = law
            .estimator()
            .build(rig.dt, rig.q, ObserverPlant { j: rig.inertia() });
        let state = match *law {
            LawSpec::InverseDynamics {
                compensate_coulomb,
                coulomb_speed,
                coulomb_sign,
                ..
            } => Law::Inverse(inverse_dynamics::InverseDynamics::new(
                compensate_coulomb,
                coulomb_speed,
                coulomb_sign,
                rig.dt,
            )),
            _ => Law::Following(Box::new(model_following::ModelFollowing::new(
                law,
                load.as_ref(),
                &rig,
            ))),
        };
        Emulator {
            load,
            rig,
            estimator,
            law: state,
        }
    }

    /// Emulates `load` from the next step on (a parameter changed while running); the
    /// estimator, the speed loop and the reference model keep their state (the reference's
    /// inertia is read from the load each cycle).
    pub fn set_load(&mut self, load: Box<dyn Load + Send>) {
        self.load = load;
    }

    /// One step: the current command for the inputs of this cycle, clamped to the limit.
    pub fn step(&mut self, input: &EmulationInput) -> EmulationOutput {
        match &mut self.law {
            Law::Inverse(l) => l.step(input, &self.rig, &mut self.estimator, self.load.as_mut()),
            Law::Following(l) => l.step(input, &self.rig, &mut self.estimator, self.load.as_mut()),
        }
    }

    /// What the law currently believes of the rig (the rig file's values unless it adapts),
    /// in the emulator's torque scale.
    pub fn belief(&self) -> adaptation::RigBelief {
        match &self.law {
            Law::Inverse(_) => adaptation::RigBelief::from_rig(&self.rig),
            Law::Following(l) => l.belief(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Graph files written before the new options still parse to the same laws.
    #[test]
    fn existing_law_syntax_still_parses() {
        let id: LawSpec =
            ron::from_str("InverseDynamics(estimator: Observer(bandwidth_hz: 40.0))").unwrap();
        assert_eq!(
            id,
            LawSpec::inverse_dynamics(EstimatorSpec::Observer { bandwidth_hz: 40.0 })
        );
        let mf: LawSpec = ron::from_str(
            "ModelFollowing(estimator: Observer(bandwidth_hz: 40.0), bandwidth_hz: 40.0)",
        )
        .unwrap();
        assert_eq!(mf, LawSpec::model_following(40.0));
        let ss: LawSpec = ron::from_str(
            "InverseDynamics(estimator: Observer(bandwidth_hz: 40.0), coulomb_sign: StickSlip)",
        )
        .unwrap();
        assert!(matches!(
            ss,
            LawSpec::InverseDynamics {
                coulomb_sign: CoulombSign::StickSlip,
                ..
            }
        ));
        let a: LawSpec = ron::from_str("AdaptiveModelFollowing()").unwrap();
        assert_eq!(a, LawSpec::adaptive());
        assert!(a.validate(1e-3).is_ok());
        let bad: LawSpec =
            ron::from_str("AdaptiveModelFollowing(identification_hz: 400.0)").unwrap();
        assert!(
            bad.validate(1e-3)
                .unwrap_err()
                .contains("identification_hz")
        );
    }
}
