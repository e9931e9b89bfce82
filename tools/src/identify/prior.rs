//! What a rig file says of the known parts around the unknown load. On the rig the
//! actuator, the shaft and the far side turn together, so an identification measures them
//! together; the actuator (and a load motor on the far side, when the rig has one) are
//! known from the rig file and subtracted to give the load alone. The file's own `load`
//! entry is what is being identified and is ignored.

use std::f64::consts::PI;
use std::path::Path;

use hil_models::amplifier::AmplifierMode;
use hil_models::rig::RigParams;
use serde::Serialize;

use super::voltage_route::MotorConstants;
use crate::error::ToolError;

/// Inertia, viscous and Coulomb friction of a known part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Part {
    /// Inertia, kg·m².
    pub j: f64,
    /// Viscous friction, N·m·s/rad.
    pub b: f64,
    /// Coulomb friction, N·m.
    pub coulomb: f64,
}

/// The known parts of a rig.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigPrior {
    /// The rig file.
    pub path: String,
    /// The actuator motor.
    pub actuator: Part,
    /// A load motor on the far side, if the rig has one (it turns with the load).
    pub load_motor: Option<Part>,
    /// Actuator torque constant, N·m/A.
    pub kt: f64,
    /// Encoder counts per revolution (4 × lines).
    pub counts_per_rev: f64,
    /// Actuator constants for the paper's voltage route.
    pub motor: MotorConstants,
    /// Gain from the voltage column to the motor terminals, V/V (the actuator amplifier's
    /// gain in voltage mode, 1 otherwise).
    pub voltage_gain: f64,
    /// Shaft stiffness the file assumes, N·m/rad (none for a rigid coupling).
    pub shaft_ks: Option<f64>,
}

impl RigPrior {
    /// Reads a rig file (`params/*.ron`, `RigParams`); errors name the file, line and column.
    pub fn load(path: &Path) -> Result<RigPrior, ToolError> {
        let p = RigParams::load(path).map_err(|e| ToolError::Input(e.to_string()))?;
        Ok(RigPrior::from_params(&p, &path.display().to_string()))
    }

    /// The known parts of `p`, read from `path`.
    pub fn from_params(p: &RigParams, path: &str) -> RigPrior {
        let a = &p.actuator;
        RigPrior {
            path: path.to_string(),
            actuator: Part {
                j: a.j,
                b: a.b,
                coulomb: a.coulomb,
            },
            load_motor: p.load_motor.as_ref().map(|m| Part {
                j: m.j,
                b: m.b,
                coulomb: m.coulomb,
            }),
            kt: a.kt,
            counts_per_rev: 4.0 * p.encoder.cpr as f64,
            motor: MotorConstants {
                r: a.r,
                l: a.l,
                kt: a.kt,
                ke: a.ke,
            },
            voltage_gain: if p.actuator_amp.mode == AmplifierMode::Voltage {
                p.actuator_amp.gain
            } else {
                1.0
            },
            shaft_ks: p.coupling.stiffness(),
        }
    }

    /// Everything known that turns with the shaft: actuator + load motor.
    pub fn known(&self) -> Part {
        let m = self.load_motor.unwrap_or(Part {
            j: 0.0,
            b: 0.0,
            coulomb: 0.0,
        });
        Part {
            j: self.actuator.j + m.j,
            b: self.actuator.b + m.b,
            coulomb: self.actuator.coulomb + m.coulomb,
        }
    }

    /// Encoder quantum, rad.
    pub fn quantum(&self) -> f64 {
        2.0 * PI / self.counts_per_rev
    }

    /// One sentence saying what is subtracted.
    pub fn describe(&self) -> String {
        let a = &self.actuator;
        let mut s = format!(
            "the load alone: the actuator of {} (J = {:.4e} kg·m², B = {:.4e} N·m·s/rad, Coulomb {:.4e} N·m)",
            self.path, a.j, a.b, a.coulomb
        );
        if let Some(m) = &self.load_motor {
            s += &format!(
                " and its load motor (J = {:.4e}, B = {:.4e}, Coulomb {:.4e})",
                m.j, m.b, m.coulomb
            );
        }
        s + " subtracted from what the shaft carries"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_paper_rig_files() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("params");
        let p = RigPrior::load(&root.join("rig_real_load.ron")).unwrap();
        assert_eq!(p.actuator.j, 3.2e-6);
        assert_eq!(p.kt, 0.0373);
        assert_eq!(p.counts_per_rev, 2000.0);
        assert!(p.load_motor.is_none());
        assert_eq!(p.voltage_gain, 1.0);
        let e = RigPrior::load(&root.join("rig_emulated_load.ron")).unwrap();
        assert!((e.known().j - 6.4e-6).abs() < 1e-18);
        assert!(e.describe().contains("load motor"));
        let bad = RigPrior::load(&root.join("no_such_rig.ron")).unwrap_err();
        assert_eq!(bad.exit_code(), 2);
    }
}
