//! The `SimRig` kind: the plant of `hil_models::rig` behind the driver protocol.
//!
//! ```ron
//! "rig": SimRig(params: "../params/rig_emulated_load.ron"),
//! "rig": SimRig(params: "../params/rig_emulated_load.ron", shaft: Removed),
//! ```
//!
//! `shaft` (optional) replaces the rig file's `shaft` (`Coupled`, `Removed`, `Disc(on, j)`;
//! `hil_models::rig::Shaft`): what an operator does to the real rig between the steps of a
//! calibration (`hil calibrate-rig` sets it for each step).
//!
//! Sample: publishes `sensors` (encoder counts, measured currents, true states) at t_k.
//! Actuate: reads `u1` (V at the actuator amplifier input) and `i2` (A, load-motor current
//! command), converts the current to the amplifier's input volts (gain A/V), clamps both
//! to the amplifier limits, and integrates the plant over [t_k, t_k + T) with them held.
//!
//! Default limits ([`hil_runtime::limits`], `Warn`): `sensors.omega1` (and `omega2`
//! with a load motor) at 90 % of supply/Ke, `sensors.i1` (and `i2`) at the amplifier's
//! `i_limit`. A `Passive` trip holds the load-motor command `i2` at zero.

use crate::rig_ports::{self, Applied, Current, Sensors, Voltage, names};
use anyhow::Result;
use hil_config::ParamError;
use hil_config::Validate;
use hil_models::rig::{Rig, RigInput, RigParams, Shaft};
use hil_runtime::kind::{BuiltIn, CheckContext, Declared, Role};
use hil_runtime::limits::LimitAction;
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use serde::{Deserialize, Serialize};

/// A `SimRig` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "SimRig", deny_unknown_fields)]
pub struct SimRigConfig {
    /// Rig parameter file, relative to the graph file.
    pub params: String,
    /// Replaces the rig file's `shaft` (the shaft taken off, a disc put on) when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shaft: Option<Shaft>,
}

impl SimRigConfig {
    /// The rig file at `path` with this node's `shaft`.
    pub fn load(&self, path: &std::path::Path) -> Result<RigParams, ParamError> {
        let mut p = RigParams::load(path)?;
        if let Some(s) = self.shaft {
            p.shaft = s;
            p.validate()
                .map_err(|e| ParamError::new(path, 1, 1, format!("with `shaft: {s:?}`: {e}")))?;
        }
        Ok(p)
    }
}

/// The `SimRig` kind.
pub struct SimRigKind;

impl BuiltIn for SimRigKind {
    const NAME: &'static str = "SimRig";
    type Config = SimRigConfig;
    type Node = SimRig;

    fn declare(_: &SimRigConfig) -> Declared {
        Declared::new(Role::Driver, rig_ports::ports())
    }

    fn check(c: &SimRigConfig, ctx: &mut CheckContext) -> Result<(), ParamError> {
        let p = c.load(&ctx.file(&c.params, "rig parameter file")?)?;
        // Default limits (a graph may tighten them, see `hil_runtime::limits`): each motor's
        // speed at 90 % of its no-load speed supply/Ke, each amplifier's current limit on
        // the measured current. `Warn` on the simulated rig, which nothing can break: a
        // simulation study may run the motors near their no-load speed (a graph makes them
        // `SafeStop` with a limit of its own at the same bound); `SafeStop` on hardware.
        let f = rig_ports::OVERSPEED_FRACTION;
        let a = &p.actuator_amp;
        let speed = |v: f64, ke: f64, which: &str| {
            format!(
                "{:.0} % of supply/Ke = {v} V / {ke} V·s/rad of the {which} in {}",
                f * 100.0,
                c.params
            )
        };
        ctx.default_limit(rig_ports::default_limit(
            "sensors.omega1",
            f * a.supply_v / p.actuator.ke,
            LimitAction::Warn,
            speed(a.supply_v, p.actuator.ke, "actuator"),
        ));
        ctx.default_limit(rig_ports::default_limit(
            "sensors.i1",
            a.i_limit,
            LimitAction::Warn,
            format!("i_limit of the actuator's amplifier in {}", c.params),
        ));
        if let (Some(m), Some(a2)) = (&p.load_motor, &p.load_motor_amp) {
            ctx.default_limit(rig_ports::default_limit(
                "sensors.omega2",
                f * a2.supply_v / m.ke,
                LimitAction::Warn,
                speed(a2.supply_v, m.ke, "load motor"),
            ));
            ctx.default_limit(rig_ports::default_limit(
                "sensors.i2",
                a2.i_limit,
                LimitAction::Warn,
                format!("i_limit of the load motor's amplifier in {}", c.params),
            ));
        }
        Ok(())
    }

    fn build(c: SimRigConfig, setup: &Setup) -> Result<SimRig> {
        let path = setup.path(&c.params);
        SimRig::with_params(&c.load(&path)?, &path, setup)
    }
}

/// The simulated rig node.
pub struct SimRig {
    rig: Rig,
    /// Load-motor amplifier gain, A/V (1 when there is no load motor).
    gain2: f64,
    /// Input-voltage limits of the two amplifiers, V.
    u1_max: f64,
    u2_max: f64,
    applied: RigInput,
    u1: Input<Voltage>,
    i2: Input<Current>,
    sensors: Output<Sensors>,
    applied_out: Output<Applied>,
}

impl SimRig {
    /// Builds the rig from the rig file at `path`, its ports from `setup`.
    pub fn new(path: &std::path::Path, setup: &Setup) -> Result<SimRig> {
        SimRig::with_params(&RigParams::load(path)?, path, setup)
    }

    /// Builds the rig from the parameters `p` of the rig file at `path`, its ports from
    /// `setup`.
    pub fn with_params(p: &RigParams, path: &std::path::Path, setup: &Setup) -> Result<SimRig> {
        let p = p.clone();
        let dir = path
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .to_path_buf();
        let mut rig = Rig::new(&p, &dir)?;
        // The propagators of the integrator, computed now rather than in the first cycles
        // (which would miss their deadlines).
        rig.prepare(setup.period());
        let a1 = &p.actuator_amp;
        let (gain2, u2_max) = match &p.load_motor_amp {
            Some(a2) => (a2.gain, a2.i_limit / a2.gain),
            None => (1.0, 0.0),
        };
        Ok(SimRig {
            rig,
            gain2,
            u1_max: a1.i_limit / a1.gain,
            u2_max,
            applied: RigInput { u1: 0.0, u2: 0.0 },
            u1: setup.input(names::U1)?,
            i2: setup.input(names::I2)?,
            sensors: setup.output(names::SENSORS)?,
            applied_out: setup.output(names::APPLIED)?,
        })
    }
}

impl Node for SimRig {
    fn sample(&mut self, io: &mut Io) -> Result<()> {
        let s = self.rig.sense();
        io.write(
            self.sensors,
            &Sensors {
                theta1: s.theta1,
                omega1: s.omega1,
                count1: s.count1 as f64,
                theta2: s.theta2,
                omega2: s.omega2,
                count2: s.count2 as f64,
                i1: s.i1,
                i2: s.i2,
                torque1: s.torque1,
                torque2: s.torque2,
                shaft_torque: s.shaft_torque,
                edge_time1: s.edge_time1,
                edge_time2: s.edge_time2,
            },
        );
        Ok(())
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let u1 = io.read(self.u1).u;
        // A `Passive` limit holds the emulated load's command at zero.
        let i2_cmd = if io.passive() {
            0.0
        } else {
            io.read(self.i2).i
        };
        let fell_back = io.fell_back(self.u1) || io.fell_back(self.i2);
        self.applied = RigInput {
            u1: clamp(u1, self.u1_max),
            u2: clamp(i2_cmd / self.gain2, self.u2_max),
        };
        self.rig.step(&self.applied, io.dt());
        io.write(
            self.applied_out,
            &Applied {
                u1: self.applied.u1,
                u2: self.applied.u2,
                i2_cmd: self.applied.u2 * self.gain2,
                fallback: fell_back as u8 as f64,
            },
        );
        Ok(())
    }

    fn safe_state(&mut self, io: &mut Io) {
        // The simulated amplifiers get zero input; the plant itself keeps its state.
        self.applied = RigInput { u1: 0.0, u2: 0.0 };
        io.write(self.applied_out, &Applied::default());
    }
}

/// Clamps `v` to ±`max`; a NaN command becomes 0 (safe).
fn clamp(v: f64, max: f64) -> f64 {
    if v.is_nan() { 0.0 } else { v.clamp(-max, max) }
}

#[cfg(test)]
mod tests {
    #[test]
    fn clamp_limits_and_nan() {
        assert_eq!(super::clamp(5.0, 2.0), 2.0);
        assert_eq!(super::clamp(-5.0, 2.0), -2.0);
        assert_eq!(super::clamp(f64::NAN, 2.0), 0.0);
        assert_eq!(super::clamp(1.5, 2.0), 1.5);
    }
}
