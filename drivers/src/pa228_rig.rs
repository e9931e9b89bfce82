//! The `Pa228Rig` kind: the rig on hardware (PA228 amplifiers behind IIO DAC channels,
//! encoders on Linux counters, see [`crate::pa228`]) with the ports of `SimRig`, so that a
//! graph moves from the simulation to hardware by changing that one node.
//!
//! ```ron
//! "rig": Pa228Rig(config: "../params/pa228_hardware.ron"),
//! ```
//!
//! Check (`hil check`, and `hil run` before anything starts): the configuration loads
//! (errors at `file:line:column` in it), its `watchdog` is longer than two cycles, and every
//! device and channel it names exists under the device root (`--device-root`, else `/`) and
//! can be read or written as needed; every problem is named, exit 2.
//!
//! Run: build opens the hardware and writes zero current first; an e-stop already active is
//! a start-up failure. Sample: counters, current senses and the e-stop at the cycle start,
//! published as `sensors`. Actuate: `u1` (V at the actuator amplifier input) and `i2` (A for
//! the load motor), clamped to the current limits, written to the DACs; `applied` says what
//! the codes give. A read or write error, garbage in a value file, a count jump beyond
//! `max_speed` or the e-stop ends the run: zero current, the cause on stderr, exit 1 naming
//! the node. Safe state (start, stop, error, panic, no ticks for the graph's `watchdog`,
//! SIGINT/SIGTERM): zero current, and `applied` published as zero.
//!
//! Signals a real rig does not measure: `shaft_torque` is NaN (no torque sensor), and so
//! are `torque1`/`torque2` when the configuration gives no `kt`. NaN is the project's mark
//! of a missing value — the recorder writes it for lost samples, `hil plot` leaves a gap,
//! `hil compare` skips the pair — whereas 0 would plot and compare as a measured zero
//! torque. The emulation laws do not read these signals, and a NaN command is applied as
//! zero current. See the table in [`crate::pa228::frame`].
//!
//! Limits: the node loop's limit monitor ([`hil_runtime::limits`]), the same as the
//! simulated rig's, checks the sampled signals right after `sample` and `applied` right
//! after the actuation. Defaults (`SafeStop`): the speeds at 90 % of `max_speed`, and each amplifier's
//! `i_limit` on a wired current sense. A `Passive` trip holds `i2` at zero current.
//!
//! Lockstep is refused at start-up: the hardware runs on the wall clock.

use crate::pa228::{self, Pa228Config, Pa228Io};
use crate::rig_ports::{self, Applied, Current, Sensors, Voltage, names};
use anyhow::{Result, bail};
use hil_config::ParamError;
use hil_runtime::graph::Mode;
use hil_runtime::kind::{BuiltIn, CheckContext, Declared, Role};
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A `Pa228Rig` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "Pa228Rig", deny_unknown_fields)]
pub struct Pa228RigConfig {
    /// PA228 configuration file (`Pa228Config`), relative to the graph file.
    pub config: String,
}

/// The `Pa228Rig` kind.
pub struct Pa228RigKind;

/// The device root: `--device-root`, else the real `/`.
fn root(device_root: Option<&Path>) -> &Path {
    device_root.unwrap_or(Path::new("/"))
}

impl BuiltIn for Pa228RigKind {
    const NAME: &'static str = "Pa228Rig";
    type Config = Pa228RigConfig;
    type Node = Pa228Rig;

    fn declare(_: &Pa228RigConfig) -> Declared {
        Declared::new(Role::Driver, rig_ports::ports())
    }

    fn check(c: &Pa228RigConfig, ctx: &mut CheckContext) -> Result<(), ParamError> {
        let path = ctx.file(&c.config, "PA228 configuration file")?;
        let cfg = Pa228Config::load(&path)?;
        if cfg.watchdog <= 2.0 * ctx.period {
            let src = hil_config::read_source(&path)?;
            let (l, col) = hil_config::locate(&src, "watchdog");
            return Err(ParamError::new(
                &path,
                l,
                col,
                format!(
                    "`watchdog` {} s is not longer than two cycles ({} s at this graph's rate): the dead-man would zero the outputs between commands; give at least {} s",
                    cfg.watchdog,
                    2.0 * ctx.period,
                    3.0 * ctx.period
                ),
            ));
        }
        // Default limits, as the simulated rig's: the speeds at 90 % of `max_speed` (the
        // count-jump fault's bound) and, where a current sense is wired, each amplifier's
        // `i_limit` on the measured current.
        for (k, (which, axis)) in cfg.axes().into_iter().enumerate() {
            let n = k + 1;
            ctx.default_limit(rig_ports::default_limit(
                &format!("sensors.omega{n}"),
                rig_ports::OVERSPEED_FRACTION * cfg.max_speed,
                hil_runtime::limits::LimitAction::SafeStop,
                format!(
                    "{:.0} % of `max_speed` {} rad/s in {}",
                    rig_ports::OVERSPEED_FRACTION * 100.0,
                    cfg.max_speed,
                    c.config
                ),
            ));
            if axis.current_sense.is_some() {
                ctx.default_limit(rig_ports::default_limit(
                    &format!("sensors.i{n}"),
                    axis.amplifier.i_limit,
                    hil_runtime::limits::LimitAction::SafeStop,
                    format!("`i_limit` of the {which} in {}", c.config),
                ));
            }
        }
        let root = root(ctx.device_root);
        let problems = pa228::check(&cfg, root, ctx.period);
        if !problems.is_empty() {
            return Err(ctx.at_literal(
                &c.config,
                format!("node `{}`: {}", ctx.name, pa228::describe(&problems, root)),
            ));
        }
        Ok(())
    }

    fn build(c: Pa228RigConfig, setup: &Setup) -> Result<Pa228Rig> {
        Pa228Rig::new(&setup.path(&c.config), setup)
    }
}

/// The hardware rig node.
pub struct Pa228Rig {
    hw: Pa228Io,
    u1: Input<Voltage>,
    i2: Input<Current>,
    sensors: Output<Sensors>,
    applied: Output<Applied>,
}

impl Pa228Rig {
    /// Opens the rig of the configuration at `path` under the run's device root (writes
    /// zero current first), its ports from `setup`.
    pub fn new(path: &Path, setup: &Setup) -> Result<Pa228Rig> {
        if setup.graph.spec.mode == Mode::Lockstep {
            bail!(
                "`Pa228Rig` drives hardware, which runs on the wall clock: run the graph with `mode: Realtime` (or `--mode realtime`)"
            );
        }
        let cfg = Pa228Config::load(path)?;
        let hw = Pa228Io::open(&cfg, root(setup.device_root()), setup.period())?;
        if hw.estop_latched() {
            bail!(
                "the e-stop input {} is active at start; release it, then start `hil run` again",
                hw.estop_input().unwrap_or("?")
            );
        }
        Ok(Pa228Rig {
            hw,
            u1: setup.input(names::U1)?,
            i2: setup.input(names::I2)?,
            sensors: setup.output(names::SENSORS)?,
            applied: setup.output(names::APPLIED)?,
        })
    }
}

impl Node for Pa228Rig {
    fn sample(&mut self, io: &mut Io) -> Result<()> {
        let s = self.hw.sample(io.t())?;
        io.write(self.sensors, &self.hw.sensor_frame());
        if s.estop {
            bail!(
                "the e-stop input {} is active: the outputs are at zero current and stay there until `hil run` is restarted",
                self.hw.estop_input().unwrap_or("?")
            );
        }
        Ok(())
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let u1 = io.read(self.u1).u;
        // A `Passive` limit holds the emulated load's command at zero.
        let i2 = if io.passive() {
            0.0
        } else {
            io.read(self.i2).i
        };
        let fell_back = io.fell_back(self.u1) || io.fell_back(self.i2);
        let a = self.hw.actuate(u1, i2)?;
        io.write(self.applied, &a.frame(fell_back));
        Ok(())
    }

    fn safe_state(&mut self, io: &mut Io) {
        // On a write error the safety net has written the zero codes through its own
        // descriptors already; what is published is what the DACs were asked for.
        let _ = self.hw.zero();
        io.write(self.applied, &self.hw.last_applied().frame(false));
    }
}
