//! Shaft coupling between the actuator and the far side (paper eq. 3).
//!
//! `K_s = G·I_p / L` with the polar moment `I_p = π d⁴ / 32` (the paper's "J" in eq. 3).
//! The shaft torque on the far side is `T_s = K_s (θ1 − θ2) + c (ω1 − ω2)`.

use crate::params::{FieldError, Validate, non_negative, positive};
use serde::{Deserialize, Serialize};

/// Coupling model; SI units.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum CouplingParams {
    /// Infinitely stiff: both sides share one angle.
    Rigid,
    /// A torsion spring given directly.
    Flexible {
        /// Stiffness K_s, N·m/rad (> 0).
        ks: f64,
        /// Damping c, N·m·s/rad (≥ 0).
        damping: f64,
    },
    /// A round solid shaft, K_s = G·π d⁴/32 / L (eq. 3).
    Shaft {
        /// Shear modulus G, Pa (steel: 79.3e9).
        g: f64,
        /// Diameter d, m.
        d: f64,
        /// Free length L, m.
        length: f64,
        /// Damping c, N·m·s/rad (≥ 0).
        damping: f64,
    },
}

impl CouplingParams {
    /// Torsional stiffness K_s, N·m/rad; `None` for a rigid coupling.
    pub fn stiffness(&self) -> Option<f64> {
        match *self {
            CouplingParams::Rigid => None,
            CouplingParams::Flexible { ks, .. } => Some(ks),
            CouplingParams::Shaft { g, d, length, .. } => {
                Some(g * std::f64::consts::PI * d.powi(4) / 32.0 / length)
            }
        }
    }

    /// Torsional damping c, N·m·s/rad (0 for rigid).
    pub fn damping(&self) -> f64 {
        match *self {
            CouplingParams::Rigid => 0.0,
            CouplingParams::Flexible { damping, .. } | CouplingParams::Shaft { damping, .. } => {
                damping
            }
        }
    }

    /// The paper's 8 mm steel shaft with a free length of 75 mm (K_s ≈ 425 N·m/rad).
    pub fn steel_8mm() -> Self {
        CouplingParams::Shaft {
            g: 79.3e9,
            d: 8.0e-3,
            length: 0.075,
            damping: 2.0e-4,
        }
    }
}

impl Validate for CouplingParams {
    fn validate(&self) -> Result<(), FieldError> {
        match *self {
            CouplingParams::Rigid => Ok(()),
            CouplingParams::Flexible { ks, damping } => {
                positive("ks", ks, "stiffness in N·m/rad")?;
                non_negative("damping", damping, "damping in N·m·s/rad")
            }
            CouplingParams::Shaft {
                g,
                d,
                length,
                damping,
            } => {
                positive("g", g, "shear modulus in Pa")?;
                positive("d", d, "diameter in m")?;
                positive("length", length, "length in m")?;
                non_negative("damping", damping, "damping in N·m·s/rad")
            }
        }
    }
}
