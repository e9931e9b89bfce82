//! The `SpeedLoop` kind: the identification speed loop of `hil_models::speed_loop` (a PI
//! on the encoder speed following a profile of constant-speed plateaus, current clamped to
//! the rig's limit) with an excitation current added from a stimulus.
//!
//! ```ron
//! "speed": SpeedLoop(rig: "../params/rig_identify_load.ron", spec: (
//!     bandwidth_hz: 5.0,
//!     profile: [(speed: 40.0, hold: 1.5), (speed: -40.0, hold: 1.5), (speed: 120.0, hold: 12.5)],
//! )),
//! ```
//!
//! Wiring: `rig.sensors → speed.sensors` (the actuator's encoder count), `drive.out →
//! speed.ff` (the stimulus's `u`, read as a current in A and added before the clamp; an
//! unconnected `ff` is zero), `speed.cmd → rig.u1` (`u`, V at the actuator amplifier's
//! input: the current command over the amplifier's gain in A/V).
//!
//! Check (`hil check`): the rig file loads, its actuator amplifier is a current amplifier,
//! the spec is valid, and the limits of `IdentificationPlan::check` that concern the loop
//! hold: the ramps' current `J·accel/Kt` within half the current limit (the other half is
//! left to friction and the excitation) and every speed within 80 % of what the supply
//! allows (`supply_v/Ke`). `hil identify --graph` checks the excitation on `ff` against the
//! other half.
//!
//! `motor: LoadMotor` (default `Actuator`) runs the loop on the load motor instead: it reads
//! the far-side count `count2` and its `cmd` goes to the rig's `i2` (the current `i`, A),
//! the plant is the load motor's (its amplifier, its Kt; the inertia that turns with it:
//! the far side, and the actuator too with the shaft on). A calibration runs one loop on
//! each motor with the shaft off (graphs/calibrate_rig.ron).

use anyhow::Result;
use hil_config::{FieldError, ParamError, Validate};
use hil_models::amplifier::AmplifierMode;
use hil_models::rig::{RigParams, Side};
use hil_models::speed_loop::{SpeedLoop, SpeedLoopInput, SpeedLoopPlant, SpeedLoopSpec};
use hil_runtime::kind::{BuiltIn, CheckContext, Declared, Role};
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use hil_runtime::signals::Ports;
use serde::{Deserialize, Serialize};

hil_runtime::signals! {
    /// Input `sensors`: what the loop needs of the rig's sensor frame.
    pub struct Sensors {
        /// Actuator encoder count.
        count1: "",
        /// Far-side (load motor) encoder count.
        count2: "",
    }
}

hil_runtime::signals! {
    /// Input `ff`: the excitation (a stimulus's `out`), added to the loop's current.
    pub struct FeedForward {
        /// Excitation current, A.
        u: "A",
    }
}

hil_runtime::signals! {
    /// Output `cmd`: the actuator command and the loop's signals.
    pub struct Command {
        /// Actuator amplifier input, V (the current command over the amplifier's gain).
        u: "V",
        /// Current command, A (clamped to the limit).
        i: "A",
        /// Reference speed of the profile, rad/s.
        omega_ref: "rad/s",
        /// Speed estimate from the encoder, rad/s.
        omega: "rad/s",
        /// PI part of the current (proportional + integral), A.
        i_pi: "A",
        /// 1 when the command was clamped to the current limit.
        saturated: "",
    }
}

/// A `SpeedLoop` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "SpeedLoop", deny_unknown_fields)]
pub struct SpeedLoopConfig {
    /// Rig parameter file, relative to the graph file: the inertia the gains are computed
    /// for (actuator + far side), Kt, the current limit, the encoder and the amplifier gain.
    pub rig: String,
    /// The loop: crossover, speed estimator, ramp acceleration and set points.
    pub spec: SpeedLoopSpec,
    /// The motor the loop drives (default the actuator).
    #[serde(default = "actuator", skip_serializing_if = "is_actuator")]
    pub motor: Side,
}

fn actuator() -> Side {
    Side::Actuator
}

fn is_actuator(s: &Side) -> bool {
    *s == Side::Actuator
}

/// Fraction of `supply_v/Ke` (rad/s) that the set points may reach, as the plan's check.
pub const SPEED_MARGIN: f64 = 0.8;

/// The loop's plant, amplifier gain (A/V) and speed ceiling (rad/s) of a rig file.
pub fn plant_of(rig: &RigParams, dt: f64) -> (SpeedLoopPlant, f64, f64) {
    let a = &rig.actuator_amp;
    (
        SpeedLoopPlant::from_rig(rig, dt),
        a.gain,
        SPEED_MARGIN * a.supply_v / rig.actuator.ke,
    )
}

/// [`plant_of`] for the loop on `motor`: with the shaft off only what turns with that
/// motor (its disc, and the far-side load for the load motor); `None` for the load motor
/// of a rig without one.
pub fn plant_of_motor(
    rig: &RigParams,
    motor: Side,
    dt: f64,
) -> Option<(SpeedLoopPlant, f64, f64, AmplifierMode)> {
    let coupled = rig.shaft.is_coupled();
    let (mut plant, gain, max) = plant_of(rig, dt);
    match motor {
        Side::Actuator => {
            if !coupled {
                plant.j = rig.actuator.j + rig.shaft.disc_on(Side::Actuator);
            }
            Some((plant, gain, max, rig.actuator_amp.mode))
        }
        Side::LoadMotor => {
            let (m, a) = (rig.load_motor.as_ref()?, rig.load_motor_amp.as_ref()?);
            if !coupled {
                plant.j = rig.far_inertia() + rig.shaft.disc_on(Side::LoadMotor);
            }
            plant.kt = m.kt;
            plant.i_limit = a.i_limit.min(m.i_max);
            Some((plant, a.gain, SPEED_MARGIN * a.supply_v / m.ke, a.mode))
        }
    }
}

/// The `SpeedLoop` kind.
pub struct SpeedLoopKind;

impl BuiltIn for SpeedLoopKind {
    const NAME: &'static str = "SpeedLoop";
    type Config = SpeedLoopConfig;
    type Node = SpeedLoopNode;

    fn declare(_: &SpeedLoopConfig) -> Declared {
        Declared::new(
            Role::Compute,
            Ports::new()
                .input::<Sensors>("sensors")
                .input::<FeedForward>("ff")
                .output::<Command>("cmd"),
        )
    }

    fn check(c: &SpeedLoopConfig, ctx: &mut CheckContext) -> Result<(), ParamError> {
        let name = ctx.name;
        let rp = RigParams::load(&ctx.file(&c.rig, "rig parameter file")?)?;
        let Some((plant, _, max_speed, mode)) = plant_of_motor(&rp, c.motor, ctx.period) else {
            return Err(ctx.at_literal(
                &c.rig,
                format!(
                    "speed loop `{name}` runs on the load motor, but rig file {:?} has no `load_motor` with a `load_motor_amp`; give a rig file with one or leave out `motor: LoadMotor`",
                    c.rig
                ),
            ));
        };
        if mode != AmplifierMode::Transconductance {
            return Err(ctx.at_literal(
                &c.rig,
                format!(
                    "rig file {:?} of speed loop `{name}` drives the actuator with a voltage amplifier; the speed loop commands a current, so give a rig file whose `actuator_amp` is a current (transconductance) amplifier",
                    c.rig
                ),
            ));
        }
        // An error of the spec at its own key (`profile`, `accel`, ...), else at `spec`.
        let at = |e: FieldError| {
            let key = e.field.split(['[', '.']).next().unwrap_or("spec");
            let msg = format!("speed loop `{name}`: {e}");
            match key {
                "" => ctx.at_key("spec", msg),
                k => ctx.at_key(k, msg),
            }
        };
        c.spec.validate().map_err(at)?;
        let half = 0.5 * plant.i_limit;
        let ramp = plant.j * c.spec.accel / plant.kt;
        if ramp > half {
            return Err(at(FieldError::new(
                "accel",
                format!(
                    "is {} rad/s², which needs {ramp:.3} A on the ramps (J·accel/Kt with J = {:.3e} kg·m² of {:?}), more than half the current limit ({half:.3} A); lower it to at most {:.0} rad/s²",
                    c.spec.accel,
                    plant.j,
                    c.rig,
                    half * plant.kt / plant.j
                ),
            )));
        }
        if let Some((k, s)) = c
            .spec
            .profile
            .iter()
            .enumerate()
            .find(|(_, s)| s.speed.abs() > max_speed)
        {
            return Err(at(FieldError::new(
                format!("profile[{k}].speed"),
                format!(
                    "is {} rad/s, above the {max_speed:.1} rad/s the supply allows ({:.0} % of supply/Ke for {:?}); lower it",
                    s.speed,
                    100.0 * SPEED_MARGIN,
                    c.rig
                ),
            )));
        }
        Ok(())
    }

    fn build(c: SpeedLoopConfig, setup: &Setup) -> Result<SpeedLoopNode> {
        let rig_path = setup.path(&c.rig);
        let rig = RigParams::load(&rig_path)?;
        let (plant, gain, _, _) = plant_of_motor(&rig, c.motor, setup.period())
            .ok_or_else(|| anyhow::anyhow!("rig file {:?} has no load motor", c.rig))?;
        Ok(SpeedLoopNode {
            motor: c.motor,
            sl: SpeedLoop::new(&c.spec, plant),
            q: plant.q,
            gain,
            sensors: setup.input("sensors")?,
            ff: setup.input("ff")?,
            cmd: setup.output("cmd")?,
        })
    }
}

/// Publishes `cmd` from the encoder count and the excitation.
pub struct SpeedLoopNode {
    motor: Side,
    sl: SpeedLoop,
    /// Encoder quantum, rad per count.
    q: f64,
    /// Actuator amplifier gain, A/V.
    gain: f64,
    sensors: Input<Sensors>,
    ff: Input<FeedForward>,
    cmd: Output<Command>,
}

impl Node for SpeedLoopNode {
    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let s = io.read(self.sensors);
        let count = match self.motor {
            Side::Actuator => s.count1,
            Side::LoadMotor => s.count2,
        };
        let ff = io.read(self.ff).u;
        let o = self.sl.step(&SpeedLoopInput {
            t: io.t(),
            theta: count * self.q,
            i_extra: ff,
        });
        io.write(
            self.cmd,
            &Command {
                u: o.i / self.gain,
                i: o.i,
                omega_ref: o.omega_ref,
                omega: o.omega,
                i_pi: o.i_pi,
                saturated: o.saturated as u8 as f64,
            },
        );
        Ok(())
    }

    fn safe_state(&mut self, io: &mut Io) {
        io.write(self.cmd, &Command::default());
    }
}
