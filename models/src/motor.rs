//! Brushed DC motor (paper eq. 4–5).
//!
//! Electrical: `U = L di/dt + R i + Ke ω` (eq. 4). Mechanical: `Kt i = J dω/dt + B ω + T_c(ω) + T_L`
//! (eq. 5 with Coulomb friction added).
//!
//! Coulomb friction is regularised near zero speed as `T_c(ω) = coulomb · tanh(ω / coulomb_speed)`:
//! a smooth, odd function that equals ±`coulomb` to within 0.1 % once |ω| > 3.8·`coulomb_speed`.
//! A pure `sgn(ω)` makes a fixed-step integrator chatter around ω = 0; the tanh turns the
//! friction into a steep but finite viscous slope `coulomb / coulomb_speed` there, which the
//! rig's substep selection takes into account (so it stays stable). The price is that a
//! stuck motor creeps at a speed of order `coulomb_speed · T_applied / coulomb` instead of
//! sticking exactly.

use crate::params::{FieldError, Validate, non_negative, positive};
use serde::{Deserialize, Serialize};

fn default_coulomb_speed() -> f64 {
    0.01
}

/// Parameters of a brushed DC motor; SI units.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance R, Ω (> 0).
    pub r: f64,
    /// Armature inductance L, H (≥ 0; 0 makes the current algebraic in voltage drive).
    pub l: f64,
    /// Torque constant Kt, N·m/A (> 0).
    pub kt: f64,
    /// Back-EMF constant Ke, V·s/rad (> 0; equals Kt in SI for an ideal motor).
    pub ke: f64,
    /// Rotor inertia J, kg·m² (> 0).
    pub j: f64,
    /// Viscous friction B, N·m·s/rad (≥ 0).
    pub b: f64,
    /// Coulomb friction torque, N·m (≥ 0).
    pub coulomb: f64,
    /// Speed scale of the tanh regularisation of Coulomb friction, rad/s (> 0; default 0.01).
    #[serde(default = "default_coulomb_speed")]
    pub coulomb_speed: f64,
    /// Peak current the motor accepts, A (> 0); commands are clamped to it.
    pub i_max: f64,
    /// Maximum terminal voltage, V (> 0); the drive voltage is clamped to it.
    pub u_max: f64,
}

impl MotorParams {
    /// Priors for the Pittman 9232S001 (from the 9233S013 datasheet, docs/experiment.md).
    pub fn pittman_9232() -> Self {
        MotorParams {
            r: 3.97,
            l: 2.6e-3,
            kt: 0.0373,
            ke: 0.0373,
            j: 3.2e-6,
            b: 2.3e-6,
            coulomb: 4.2e-3,
            coulomb_speed: default_coulomb_speed(),
            i_max: 5.9,
            u_max: 24.0,
        }
    }

    /// Friction torque B·ω + regularised Coulomb, N·m (opposes positive ω when positive).
    pub fn friction(&self, omega: f64) -> f64 {
        self.b * omega + self.coulomb_friction(omega)
    }

    /// Regularised Coulomb torque `coulomb · tanh(ω / coulomb_speed)`, N·m.
    pub fn coulomb_friction(&self, omega: f64) -> f64 {
        if self.coulomb == 0.0 {
            0.0
        } else {
            self.coulomb * (omega / self.coulomb_speed).tanh()
        }
    }

    /// Largest slope of the friction curve, N·m·s/rad (B + coulomb/coulomb_speed).
    pub fn friction_slope(&self) -> f64 {
        self.b + self.coulomb / self.coulomb_speed
    }

    /// Motor torque Kt·i, N·m.
    pub fn torque(&self, i: f64) -> f64 {
        self.kt * i
    }

    /// Back-EMF Ke·ω, V.
    pub fn back_emf(&self, omega: f64) -> f64 {
        self.ke * omega
    }

    /// di/dt, A/s, of eq. 4 for terminal voltage `u` (V) at current `i` (A), speed `omega` (rad/s).
    /// Requires L > 0.
    pub fn di_dt(&self, u: f64, i: f64, omega: f64) -> f64 {
        (u - self.r * i - self.ke * omega) / self.l
    }
}

impl Validate for MotorParams {
    fn validate(&self) -> Result<(), FieldError> {
        positive("r", self.r, "resistance in Ω")?;
        non_negative("l", self.l, "inductance in H")?;
        positive("kt", self.kt, "torque constant in N·m/A")?;
        positive("ke", self.ke, "back-EMF constant in V·s/rad")?;
        positive("j", self.j, "inertia in kg·m²")?;
        non_negative("b", self.b, "viscous friction in N·m·s/rad")?;
        non_negative("coulomb", self.coulomb, "Coulomb friction torque in N·m")?;
        positive(
            "coulomb_speed",
            self.coulomb_speed,
            "regularisation speed in rad/s",
        )?;
        positive("i_max", self.i_max, "current limit in A")?;
        positive("u_max", self.u_max, "voltage limit in V")?;
        Ok(())
    }
}
