//! The ports of each built-in node kind, and their signal names (SI units).

use super::spec::NodeKind;

/// Signals of the sim rig's `sensors` port, sampled at the cycle start.
pub const RIG_SENSORS: &[&str] = &[
    "theta1",       // actuator angle, rad (true)
    "omega1",       // actuator speed, rad/s (true)
    "count1",       // actuator encoder count
    "theta2",       // far-side angle, rad (true)
    "omega2",       // far-side speed, rad/s (true)
    "count2",       // far-side (load motor) encoder count
    "i1",           // measured actuator current, A
    "i2",           // measured load-motor current, A
    "torque1",      // actuator torque Kt·i1, N·m
    "torque2",      // load-motor torque Kt·i2, N·m
    "shaft_torque", // torque in the coupling, N·m
    "edge_time1",   // time of the last actuator encoder edge, s
    "edge_time2",   // time of the last far-side encoder edge, s
];
/// Signals of the sim rig's `applied` port: what was applied in the actuate step.
pub const RIG_APPLIED: &[&str] = &["u1", "u2", "i2_cmd", "fallback"];
/// Signals of the stimulus `out` port.
pub const STIMULUS_OUT: &[&str] = &["u"];
/// Signals a load model needs on its `sensors` input.
pub const LOAD_MODEL_IN: &[&str] = &["count1", "count2", "i1", "edge_time2"];
/// Signals of the load model's `cmd` port.
pub const LOAD_MODEL_OUT: &[&str] = &[
    "i",          // load-motor current command, A
    "omega_hat",  // speed estimate of the load motor, rad/s
    "alpha_hat",  // acceleration estimate, rad/s²
    "torque_ref", // torque of the virtual load J_L·α + T_L, N·m
    "omega_ref",  // reference-model speed (model following), rad/s
    "i_ff",       // feed-forward part of i, A
    "i_fb",       // feedback (PI) part of i, A
];

/// A port of a node: name, signal names, and for outputs whether it is sampled at the
/// cycle start (driver) or computed from the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct PortDecl {
    /// Port name.
    pub name: String,
    /// Signal names, in frame order.
    pub signals: Vec<String>,
    /// Output published at the cycle start, before inputs are awaited.
    pub sampled: bool,
}

fn decl(name: &str, signals: &[&str], sampled: bool) -> PortDecl {
    PortDecl {
        name: name.to_string(),
        signals: signals.iter().map(|s| s.to_string()).collect(),
        sampled,
    }
}

impl NodeKind {
    /// The kind's name as written in graph files.
    pub fn kind_name(&self) -> &'static str {
        match self {
            NodeKind::SimRig { .. } => "SimRig",
            NodeKind::Stimulus { .. } => "Stimulus",
            NodeKind::LoadModel { .. } => "LoadModel",
            NodeKind::Recorder { .. } => "Recorder",
            NodeKind::Exec { .. } => "Exec",
        }
    }

    /// Input ports (the recorder's inputs come from the graph's `record` section).
    pub fn inputs(&self) -> Vec<PortDecl> {
        match self {
            NodeKind::SimRig { .. } => vec![decl("u1", &["u"], false), decl("i2", &["i"], false)],
            NodeKind::Stimulus { .. } | NodeKind::Recorder { .. } => vec![],
            NodeKind::LoadModel { .. } => vec![decl("sensors", LOAD_MODEL_IN, false)],
            NodeKind::Exec { inputs, .. } => inputs
                .iter()
                .map(|(n, s)| PortDecl {
                    name: n.clone(),
                    signals: s.clone(),
                    sampled: false,
                })
                .collect(),
        }
    }

    /// Output ports.
    pub fn outputs(&self) -> Vec<PortDecl> {
        match self {
            NodeKind::SimRig { .. } => vec![
                decl("sensors", RIG_SENSORS, true),
                decl("applied", RIG_APPLIED, false),
            ],
            NodeKind::Stimulus { .. } => vec![decl("out", STIMULUS_OUT, false)],
            NodeKind::LoadModel { .. } => vec![decl("cmd", LOAD_MODEL_OUT, false)],
            NodeKind::Recorder { .. } => vec![],
            NodeKind::Exec {
                outputs, driver, ..
            } => outputs
                .iter()
                .map(|(n, s)| PortDecl {
                    name: n.clone(),
                    signals: s.clone(),
                    sampled: *driver,
                })
                .collect(),
        }
    }

    /// A driver samples at the cycle start and must actuate by the deadline.
    pub fn is_driver(&self) -> bool {
        matches!(
            self,
            NodeKind::SimRig { .. } | NodeKind::Exec { driver: true, .. }
        )
    }

    /// The recorder is off the critical path: no deadline, never waited for in realtime.
    pub fn is_recorder(&self) -> bool {
        matches!(self, NodeKind::Recorder { .. })
    }
}
