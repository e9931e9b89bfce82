//! The ports of a rig driver — the simulated rig and, with the same names, the hardware
//! rig — so that a graph moves between them by changing one node.

hil_runtime::signals! {
    /// Input `u1`: the actuator amplifier's input.
    pub struct Voltage {
        /// Amplifier input, V.
        u,
    }
}

hil_runtime::signals! {
    /// Input `i2`: the load motor's current command.
    pub struct Current {
        /// Current command, A.
        i,
    }
}

hil_runtime::signals! {
    /// Output `sensors`, sampled at the cycle start.
    pub struct Sensors {
        /// Actuator angle, rad (true value in the simulation).
        theta1,
        /// Actuator speed, rad/s (true value in the simulation).
        omega1,
        /// Actuator encoder count.
        count1,
        /// Far-side angle, rad (true value in the simulation).
        theta2,
        /// Far-side speed, rad/s (true value in the simulation).
        omega2,
        /// Far-side (load motor) encoder count.
        count2,
        /// Measured actuator current, A.
        i1,
        /// Measured load-motor current, A.
        i2,
        /// Actuator torque Kt·i1, N·m.
        torque1,
        /// Load-motor torque Kt·i2, N·m.
        torque2,
        /// Torque in the coupling, N·m.
        shaft_torque,
        /// Time of the last actuator encoder edge, s.
        edge_time1,
        /// Time of the last far-side encoder edge, s.
        edge_time2,
    }
}

hil_runtime::signals! {
    /// Output `applied`: what the actuate step applied.
    pub struct Applied {
        /// Actuator amplifier input, V (clamped).
        u1,
        /// Load-motor amplifier input, V (clamped).
        u2,
        /// Load-motor current command as applied, A.
        i2_cmd,
        /// 1 when a command fell back at the deadline.
        fallback,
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
