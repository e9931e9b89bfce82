//! The ports of a rig driver — the simulated rig and, with the same names, the hardware
//! rig — so that a graph moves between them by changing one node.

hil_runtime::signals! {
    /// Input `u1`: the actuator amplifier's input.
    pub struct Voltage {
        /// Amplifier input, V.
        u: "V",
    }
}

hil_runtime::signals! {
    /// Input `i2`: the load motor's current command.
    pub struct Current {
        /// Current command, A.
        i: "A",
    }
}

hil_runtime::signals! {
    /// Output `sensors`, sampled at the cycle start.
    pub struct Sensors {
        /// Actuator angle, rad (true value in the simulation).
        theta1: "rad",
        /// Actuator speed, rad/s (true value in the simulation).
        omega1: "rad/s",
        /// Actuator encoder count.
        count1: "",
        /// Far-side angle, rad (true value in the simulation).
        theta2: "rad",
        /// Far-side speed, rad/s (true value in the simulation).
        omega2: "rad/s",
        /// Far-side (load motor) encoder count.
        count2: "",
        /// Measured actuator current, A.
        i1: "A",
        /// Measured load-motor current, A.
        i2: "A",
        /// Actuator torque Kt·i1, N·m.
        torque1: "N·m",
        /// Load-motor torque Kt·i2, N·m.
        torque2: "N·m",
        /// Torque in the coupling, N·m.
        shaft_torque: "N·m",
        /// Time of the last actuator encoder edge, s.
        edge_time1: "s",
        /// Time of the last far-side encoder edge, s.
        edge_time2: "s",
    }
}

hil_runtime::signals! {
    /// Output `applied`: what the actuate step applied.
    pub struct Applied {
        /// Actuator amplifier input, V (clamped).
        u1: "V",
        /// Load-motor amplifier input, V (clamped).
        u2: "V",
        /// Load-motor current command as applied, A.
        i2_cmd: "A",
        /// 1 when a command fell back at the deadline.
        fallback: "",
    }
}

/// Port names of a rig driver.
pub mod names {
    /// Actuator amplifier input.
    pub const U1: &str = "u1";
    /// Load-motor current command.
    pub const I2: &str = "i2";
    /// Sensor frame.
    pub const SENSORS: &str = "sensors";
    /// What was applied.
    pub const APPLIED: &str = "applied";
}

/// The ports of a rig driver.
pub fn ports() -> hil_runtime::signals::Ports {
    hil_runtime::signals::Ports::new()
        .input::<Voltage>(names::U1)
        .input::<Current>(names::I2)
        .sampled::<Sensors>(names::SENSORS)
        .output::<Applied>(names::APPLIED)
}

/// A rig driver's default limit on `port.signal`: `abs_max`, tripping at once with
/// `action`; `origin` says what it is (see [`hil_runtime::limits`]).
pub fn default_limit(
    signal: &str,
    abs_max: f64,
    action: hil_runtime::limits::LimitAction,
    origin: String,
) -> hil_runtime::limits::LimitSpec {
    let mut l = hil_runtime::limits::LimitSpec::new(signal);
    l.abs_max = Some(abs_max);
    l.action = action;
    l.origin = origin;
    l
}

/// The fraction of a motor's no-load speed (supply/Ke) beyond which it overspeeds.
pub const OVERSPEED_FRACTION: f64 = 0.9;
