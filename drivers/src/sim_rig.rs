//! The simulated rig driver: the plant of `hil_models::rig` behind the driver protocol.
//!
//! Sample: publishes `sensors` (encoder counts, measured currents, true states) at t_k.
//! Actuate: reads `u1` (V at the actuator amplifier input) and `i2` (A, load-motor current
//! command), converts the current to the amplifier's input volts (gain A/V), clamps both
//! to the amplifier limits, and integrates the plant over [t_k, t_k + T) with them held.

use anyhow::Result;
use hil_models::rig::{Rig, RigInput, RigParams};
use hil_runtime::node::{Io, Node, Setup};

/// The simulated rig node.
pub struct SimRig {
    rig: Rig,
    /// Load-motor amplifier gain, A/V (1 when there is no load motor).
    gain2: f64,
    /// Input-voltage limits of the two amplifiers, V.
    u1_max: f64,
    u2_max: f64,
    applied: RigInput,
}

impl SimRig {
    /// Builds the rig from the node's `params` file.
    pub fn new(setup: &Setup) -> Result<SimRig> {
        let hil_runtime::graph::NodeKind::SimRig { params } = &setup.node.kind else {
            anyhow::bail!("node `{}` is not a SimRig", setup.node.name);
        };
        let path = setup.path(params);
        let p = RigParams::load(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
        let dir = path
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .to_path_buf();
        let rig = Rig::new(&p, &dir).map_err(|e| anyhow::anyhow!("{e}"))?;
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
        })
    }
}

impl Node for SimRig {
    fn sample(&mut self, io: &mut Io) -> Result<()> {
        let s = self.rig.sense();
        let out = io.output("sensors");
        let values = [
            s.theta1,
            s.omega1,
            s.count1 as f64,
            s.theta2,
            s.omega2,
            s.count2 as f64,
            s.i1,
            s.i2,
            s.torque1,
            s.torque2,
            s.shaft_torque,
            s.edge_time1,
            s.edge_time2,
        ];
        out.copy_from_slice(&values);
        Ok(())
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let u1 = io.get("u1", "u");
        let i2_cmd = io.get("i2", "i");
        let fell_back = io.fell_back("u1") || io.fell_back("i2");
        self.applied = RigInput {
            u1: clamp(u1, self.u1_max),
            u2: clamp(i2_cmd / self.gain2, self.u2_max),
        };
        self.rig.step(&self.applied, io.dt());
        io.output("applied").copy_from_slice(&[
            self.applied.u1,
            self.applied.u2,
            self.applied.u2 * self.gain2,
            fell_back as u8 as f64,
        ]);
        Ok(())
    }

    fn safe_state(&mut self) {
        // The simulated amplifiers get zero input; the plant itself keeps its state.
        self.applied = RigInput { u1: 0.0, u2: 0.0 };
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
