//! What one sample and one actuation give, and their frames on the ports of every rig
//! driver ([`rig_ports`]), so that a graph moves from `SimRig` to `Pa228Rig` unchanged.
//!
//! `sensors` — what a real rig gives in place of each `SimRig` signal:
//!
//! | signal | SimRig | Pa228Rig |
//! |---|---|---|
//! | `theta1`, `theta2` | true angle | quantised angle `direction·count·q` (rad) |
//! | `omega1`, `omega2` | true speed | the configured estimator on the counts (rad/s) |
//! | `count1`, `count2` | `floor(θ/q)` | unwrapped count since start, with direction |
//! | `i1`, `i2` | current with noise | ADC current sense, or the commanded current without one (A) |
//! | `torque1`, `torque2` | Kt·i | `kt·i` with the configured `kt`, else NaN (N·m) |
//! | `shaft_torque` | shaft torque | NaN: no torque sensor |
//! | `edge_time1`, `edge_time2` | time of the last count edge | time of the first sample that saw the count change (s): the counter gives no edge times |
//!
//! `applied` — `u1`, `u2` (V at the amplifier inputs, as the DAC codes give them), `i2_cmd`
//! (A) and `fallback` (set by the caller).

use super::drive::DriveOut;
use crate::rig_ports;

/// One motor at one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AxisSample {
    /// Unwrapped count since open, with the configured direction.
    pub count: i64,
    /// Angle `count·q`, rad.
    pub theta: f64,
    /// Estimated speed, rad/s.
    pub omega: f64,
    /// Estimated acceleration, rad/s².
    pub alpha: f64,
    /// Measured current, A (`None` without a current-sense channel).
    pub current: Option<f64>,
    /// Time of the first sample that saw the current count, s.
    pub edge_time: f64,
    /// Index signal level, if configured.
    pub index: Option<bool>,
}

/// Both motors at one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Sample time given by the caller, s.
    pub t: f64,
    /// The actuator.
    pub actuator: AxisSample,
    /// The load motor.
    pub load_motor: AxisSample,
    /// True when the e-stop is latched (the outputs are at zero).
    pub estop: bool,
}

/// What one actuation applied.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Applied {
    /// The actuator drive.
    pub actuator: DriveOut,
    /// The load-motor drive.
    pub load_motor: DriveOut,
    /// True when the commands were replaced by zero current (e-stop, signal, panic).
    pub zeroed: bool,
}

impl Applied {
    /// The `applied` frame of the rig ports (`fallback` is the caller's).
    pub fn frame(&self, fallback: bool) -> rig_ports::Applied {
        rig_ports::Applied {
            u1: self.actuator.u,
            u2: self.load_motor.u,
            i2_cmd: self.load_motor.i,
            fallback: fallback as u8 as f64,
        }
    }
}

/// The `sensors` frame of `s`, with `applied` for the currents when there is no current
/// sense and `kt` (N·m/A per motor) for the torques.
pub fn sensor_frame(s: &Sample, applied: &Applied, kt: [Option<f64>; 2]) -> rig_ports::Sensors {
    let i1 = s.actuator.current.unwrap_or(applied.actuator.i);
    let i2 = s.load_motor.current.unwrap_or(applied.load_motor.i);
    let torque = |kt: Option<f64>, i: f64| kt.map_or(f64::NAN, |k| k * i);
    rig_ports::Sensors {
        theta1: s.actuator.theta,
        omega1: s.actuator.omega,
        count1: s.actuator.count as f64,
        theta2: s.load_motor.theta,
        omega2: s.load_motor.omega,
        count2: s.load_motor.count as f64,
        i1,
        i2,
        torque1: torque(kt[0], i1),
        torque2: torque(kt[1], i2),
        shaft_torque: f64::NAN,
        edge_time1: s.actuator.edge_time,
        edge_time2: s.load_motor.edge_time,
    }
}
