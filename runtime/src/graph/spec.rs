//! The graph file as written (RON): rate, deadline, mode, policies, nodes, connections and
//! what to record. [`super::Graph`] is the checked, resolved form.

use crate::wait::WaitStrategy;
use hil_models::emulation::LawSpec;
use hil_models::signal::SignalSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A graph file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Graph")]
pub struct GraphSpec {
    /// Cycle rate, Hz.
    pub rate_hz: f64,
    /// Deadline of the actuate step after the cycle start, s (≤ 1/rate; default 1/rate).
    #[serde(default)]
    pub deadline: Option<f64>,
    /// Realtime (wall clock) or lockstep (as fast as possible).
    #[serde(default)]
    pub mode: Mode,
    /// How processes wait for ticks and inputs.
    #[serde(default)]
    pub wait: WaitStrategy,
    /// Run length in model time, s (exclusive with `cycles`; neither: until stopped).
    #[serde(default)]
    pub duration: Option<f64>,
    /// Run length in cycles.
    #[serde(default)]
    pub cycles: Option<u64>,
    /// What to do when a node misses its deadline.
    #[serde(default)]
    pub overrun: Overrun,
    /// What a driver applies when a command is missing at the deadline.
    #[serde(default)]
    pub fallback: Fallback,
    /// How long every node has to attach at start-up, s.
    #[serde(default = "default_startup_timeout")]
    pub startup_timeout: f64,
    /// Drivers go to the safe state when ticks stop for this long, s.
    #[serde(default = "default_watchdog")]
    pub watchdog: f64,
    /// Real-time scheduling of the processes (opt-in).
    #[serde(default)]
    pub realtime: Option<RealtimeSetup>,
    /// The processes, by name.
    pub nodes: BTreeMap<String, NodeKind>,
    /// Wiring from output ports to input ports.
    #[serde(default)]
    pub connections: Vec<Connection>,
    /// What the recorder writes.
    #[serde(default)]
    pub record: Record,
}

fn default_startup_timeout() -> f64 {
    10.0
}

fn default_watchdog() -> f64 {
    0.2
}

/// How cycles are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Mode {
    /// Cycle k starts at t₀ + k·T on the wall clock; deadlines are watched.
    #[default]
    Realtime,
    /// The next cycle starts as soon as the last is done; no wall clock, no deadlines.
    Lockstep,
}

/// Overrun policy and start-up grace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Overrun {
    /// What a miss does.
    #[serde(default)]
    pub policy: OverrunPolicy,
    /// Cycles at the start whose misses are flagged but do not count against the policy.
    #[serde(default)]
    pub grace_cycles: u64,
}

/// What a deadline miss does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum OverrunPolicy {
    /// Count and warn.
    #[default]
    Warn,
    /// Stop the run (exit 1) when one node has missed this many deadlines.
    StopAfter(u64),
    /// Put every output into the safe state and stop at the first miss (exit 1).
    SafeStop,
}

/// What a driver applies on a missing command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Fallback {
    /// Hold the last command received.
    #[default]
    Hold,
    /// Zero the command.
    Zero,
}

/// Real-time setup of every process of the graph; a clear warning where not permitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSetup {
    /// SCHED_FIFO priority 1..=99.
    pub priority: i32,
    /// CPUs to pin to (empty: no pinning).
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// Lock all memory (mlockall).
    #[serde(default)]
    pub lock_memory: bool,
}

/// One wire from an output port to an input port, `"node.port"` on each end.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Connection {
    /// Producer, `"node.port"`.
    pub from: String,
    /// Consumer, `"node.port"`.
    pub to: String,
    /// 1: the consumer reads the frame of the previous cycle (required on loops).
    #[serde(default)]
    pub delay: u32,
}

/// What the recorder writes.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Record {
    /// Output ports to record, `"node.port"`: one column per signal, `node.port.signal`.
    #[serde(default)]
    pub ports: Vec<String>,
    /// Extra columns under a name of their own, e.g. `"Vdmf": "rig.sensors.omega2"`.
    #[serde(default)]
    pub columns: BTreeMap<String, String>,
}

/// A process of the graph: a built-in kind with its parameters, or a user executable.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum NodeKind {
    /// Driver: the simulated rig (plant physics of `models::rig`).
    SimRig {
        /// Rig parameter file, relative to the graph file.
        params: String,
    },
    /// The actuator test signal td.
    Stimulus {
        /// The signal (V at the actuator amplifier input).
        signal: SignalSpec,
    },
    /// Load model: publishes the load-motor current that emulates a load.
    LoadModel {
        /// Rig parameter file that describes the emulator motor and the actuator.
        rig: String,
        /// Load to emulate (a `LoadSpec` file), relative to the graph file.
        load: String,
        /// Emulation law.
        #[serde(default)]
        law: LawSpec,
    },
    /// Writes the CSV trace of the recorded ports, off the critical path.
    Recorder {
        /// Trace path, relative to the graph file (overridden by `hil run --trace`).
        path: String,
    },
    /// A user node: an executable written against the node API of `hil_runtime`.
    Exec {
        /// Program: a path relative to the graph file, or a name looked up next to `hil`,
        /// in its `examples/` folder, then on PATH.
        program: String,
        /// Command-line arguments.
        #[serde(default)]
        args: Vec<String>,
        /// Numeric parameters the node reads with `Setup::param`.
        #[serde(default)]
        params: BTreeMap<String, f64>,
        /// Input ports and their signal names.
        #[serde(default)]
        inputs: BTreeMap<String, Vec<String>>,
        /// Output ports and their signal names.
        #[serde(default)]
        outputs: BTreeMap<String, Vec<String>>,
        /// True for a driver: outputs are sampled at the cycle start, inputs are due by the
        /// deadline.
        #[serde(default)]
        driver: bool,
    },
}
