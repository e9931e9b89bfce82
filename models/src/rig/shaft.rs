//! Whether the shaft joins the actuator to the far side (rig-file field `shaft`).
//!
//! `Coupled` (the default, what every rig file without the field means) is the rig of the
//! module documentation. With the shaft taken off (`Removed`) the actuator and the far side
//! (load motor and load) turn on their own: [`super::Rig`] integrates them as two
//! independent rigs, each with a rigid coupling and nothing beyond its own motor. `Disc`
//! is the same with a reference disc of known inertia fixed on one motor's free shaft end
//! (the calibration's absolute torque scale, docs/calibration.md): pure inertia, no
//! friction of its own.
//!
//! ```ron
//! shaft: Removed,
//! shaft: Disc(on: Actuator, j: 4.5e-6), // kg·m²
//! ```

use crate::load::LoadSpec;
use crate::params::{FieldError, positive};
use crate::rig::RigParams;
use serde::{Deserialize, Serialize};

/// One of the two motors of the rig.
#[derive(Deserialize, Serialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The actuator (drive under test), encoder 1, current i1.
    Actuator,
    /// The load motor on the far side, encoder 2, current i2.
    LoadMotor,
}

/// The mechanical set-up of the rig (rig-file field `shaft`, default `Coupled`).
#[derive(Deserialize, Serialize, Clone, Copy, Debug, Default, PartialEq)]
pub enum Shaft {
    /// The shaft joins the actuator to the far side (the coupling of the rig file).
    #[default]
    Coupled,
    /// The shaft is off: the actuator and the far side turn on their own.
    Removed,
    /// The shaft is off and a disc of inertia `j` (kg·m², > 0) is fixed on the motor `on`.
    Disc {
        /// The motor carrying the disc.
        on: Side,
        /// Inertia of the disc, kg·m².
        j: f64,
    },
}

impl Shaft {
    /// True for the default (`Coupled`): serialisation leaves the field out.
    pub fn is_coupled(&self) -> bool {
        *self == Shaft::Coupled
    }

    /// The disc fixed on `side`, kg·m² (0 without one).
    pub fn disc_on(&self, side: Side) -> f64 {
        match *self {
            Shaft::Disc { on, j } if on == side => j,
            _ => 0.0,
        }
    }

    /// Checks the set-up against the rig: a disc's inertia is positive, a disc on the load
    /// motor needs one.
    pub fn validate(&self, rig: &RigParams) -> Result<(), FieldError> {
        if let Shaft::Disc { on, j } = *self {
            positive("shaft.j", j, "inertia of the reference disc in kg·m²")?;
            if on == Side::LoadMotor && rig.load_motor.is_none() {
                return Err(FieldError::new(
                    "shaft.on",
                    "is `LoadMotor` but the rig has no `load_motor`; put the disc on `Actuator`",
                ));
            }
        }
        Ok(())
    }
}

/// A disc of inertia `j` as a load (pure inertia), combined with `load` if there is one.
fn with_disc(load: Option<LoadSpec>, j: f64) -> Option<LoadSpec> {
    if j <= 0.0 {
        return load;
    }
    let disc = LoadSpec::Inertia { j, b: 0.0 };
    Some(match load {
        None => disc,
        Some(l) => LoadSpec::Sum(vec![l, disc]),
    })
}

/// The two rigs a rig with the shaft off is integrated as: the actuator alone (with its
/// disc), and the load motor alone (with the far-side load and its disc) as the "actuator"
/// of a second rig, whose current noise is drawn from `seed + 1`; `None` without a load
/// motor (a far-side load without a motor stays at rest). Both have `Rigid` couplings.
pub(crate) fn free_sides(p: &RigParams) -> (RigParams, Option<RigParams>) {
    use crate::coupling::CouplingParams;
    let mut a = p.clone();
    a.shaft = Shaft::Coupled;
    a.coupling = CouplingParams::Rigid;
    a.load_motor = None;
    a.load_motor_amp = None;
    a.load = with_disc(None, p.shaft.disc_on(Side::Actuator));
    let b = match (&p.load_motor, &p.load_motor_amp) {
        (Some(m), Some(amp)) => {
            let mut b = a.clone();
            b.actuator = m.clone();
            b.actuator_amp = amp.clone();
            b.load = with_disc(p.load.clone(), p.shaft.disc_on(Side::LoadMotor));
            b.noise.seed = p.noise.seed.wrapping_add(1);
            Some(b)
        }
        _ => None,
    };
    (a, b)
}
