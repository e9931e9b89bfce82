//! The graph file as written (RON): rate, deadline, mode, policies, nodes, connections and
//! what to record. [`super::Graph`] is the checked, resolved form.

use crate::wait::WaitStrategy;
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
    /// The same as a fraction of the period (0 < f ≤ 1), so that it follows the rate;
    /// exclusive with `deadline`.
    #[serde(default)]
    pub deadline_fraction: Option<f64>,
    /// How cycles are paced: `Realtime` (the supervisor's timer), `DriverClocked` (each
    /// driver's own timer), or `Lockstep` (as fast as possible). `pacing:` is the same
    /// field.
    #[serde(default, alias = "pacing")]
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
    /// What happens when a node's process dies: the graph's policy and per-node overrides.
    #[serde(default)]
    pub restart: Restart,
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
    pub nodes: BTreeMap<String, NodeEntry>,
    /// Wiring from output ports to input ports.
    #[serde(default)]
    pub connections: Vec<Connection>,
    /// What the recorder writes.
    #[serde(default)]
    pub record: Record,
    /// Faults injected on purpose (tests of a safety chain, restart policies, swaps).
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// Limits on driver signals, checked by the driver at sample time
    /// ([`crate::limits`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub limits: Vec<crate::types::LimitSpec>,
}

/// A fault injected into a node's cycle: `(node: "rig", cycle: 300, fault: Panic)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Node name.
    pub node: String,
    /// Cycle in which it strikes (the first one at or after it that the process runs).
    pub cycle: u64,
    /// What happens.
    pub fault: FaultKind,
    /// Generation of the node it strikes (default 1, the first process).
    #[serde(default = "first_generation")]
    pub generation: u32,
}

fn first_generation() -> u32 {
    1
}

/// What an injected fault does inside the node's cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FaultKind {
    /// The cycle panics.
    Panic,
    /// The cycle returns an error.
    Error,
    /// The process exits with code 3 at once, as a crash would (no safe state, no report).
    Exit,
    /// The cycle sleeps this long, s (a node that misses its deadline).
    Sleep(f64),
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
    /// Cycle k starts at t₀ + k·T on each driver's own absolute timer: the driver samples
    /// and publishes the cycle's tick itself, and the supervisor, which announces the
    /// cycles a quarter period ahead, only watches (reports, misses, the overrun policy,
    /// swaps). A graph without a driver keeps the supervisor's tick (`Realtime`).
    DriverClocked,
}

impl Mode {
    /// The mode called `name` on the command line: `realtime`, `driver-clocked` or
    /// `lockstep`; `None` for any other name.
    pub fn by_name(name: &str) -> Option<Mode> {
        [Mode::Realtime, Mode::DriverClocked, Mode::Lockstep]
            .into_iter()
            .find(|m| m.name() == name)
    }

    /// Its name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::DriverClocked => "driver-clocked",
            Mode::Lockstep => "lockstep",
        }
    }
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

/// Restart policies: one for the graph, overridden per node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Restart {
    /// The graph's policy.
    #[serde(default)]
    pub policy: RestartPolicy,
    /// Per-node policies, by node name.
    #[serde(default)]
    pub nodes: BTreeMap<String, RestartPolicy>,
    /// What happens when a node is past its restart budget (default: [`RestartThen::SafeStop`];
    /// not written when it is the default, so that the resolved graph of a graph without it
    /// reads as before).
    #[serde(default, skip_serializing_if = "RestartThen::is_default")]
    pub then: RestartThen,
}

impl RestartThen {
    fn is_default(&self) -> bool {
        *self == RestartThen::default()
    }
}

/// What a node past its restart budget (`max` failures within `within`) leads to: it stays
/// down either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum RestartThen {
    /// The run ends with exit 1 naming the node and its last failure; every output goes
    /// to the safe state.
    #[default]
    SafeStop,
    /// The run goes on with the node down: its consumers apply their fallback.
    Continue,
}

impl Restart {
    /// The policy of node `name`.
    pub fn of(&self, name: &str) -> RestartPolicy {
        self.nodes.get(name).copied().unwrap_or(self.policy)
    }
}

/// What the supervisor does when a node's process dies (kill, panic, exit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub enum RestartPolicy {
    /// The run ends with exit 1 naming the node.
    #[default]
    Never,
    /// Start a new generation; a generation that fails at start-up counts as a failure as
    /// well. After `max` restarts within `within` seconds the node stays down and the
    /// restart section's `then` decides (default: the run ends, exit 1).
    OnFailure {
        /// Restarts allowed within the window.
        max: u32,
        /// The window, s.
        within: f64,
        /// Delay before the first restart, s; it doubles with each restart in the window,
        /// up to [`MAX_BACKOFF`] (and never beyond `within`); a zero backoff restarts at
        /// once the first time, then after 20 ms, 40 ms, ...
        #[serde(default)]
        backoff: f64,
    },
}

/// The longest delay between two restarts of a node, s.
pub const MAX_BACKOFF: f64 = 5.0;

/// What a driver applies on a missing command. Bounded: no fallback holds a command for
/// ever.
///
/// `Hold` (the same as `Hold(cycles: 20, ramp: 20)`): for the first `cycles` consecutive
/// cycles without a fresh command the last one received is held, over the next `ramp`
/// cycles it ramps linearly to zero (cycle j of the ramp applies last·(1 − j/ramp), the
/// last ramp cycle 0), then zero until a fresh command comes, which resets the count.
/// `Zero` applies zero at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fallback {
    /// Hold the last command received, then ramp it to zero.
    Hold {
        /// Consecutive fallback cycles that hold the last command.
        cycles: u32,
        /// Cycles of the linear ramp to zero after the hold.
        ramp: u32,
    },
    /// Zero the command.
    Zero,
}

impl Default for Fallback {
    fn default() -> Fallback {
        Fallback::Hold {
            cycles: DEFAULT_HOLD_CYCLES,
            ramp: DEFAULT_RAMP_CYCLES,
        }
    }
}

/// Cycles a plain `Hold` holds the last command.
pub const DEFAULT_HOLD_CYCLES: u32 = 20;
/// Cycles a plain `Hold` ramps the command to zero after the hold.
pub const DEFAULT_RAMP_CYCLES: u32 = 20;

/// The phase of a fallback in one cycle, as the trace's `flags.fallback_phase` writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FallbackPhase {
    /// A fresh command: no fallback (0).
    None = 0,
    /// The last command is held (1).
    Hold = 1,
    /// The last command ramps to zero (2).
    Ramp = 2,
    /// Zero is applied (3).
    Zero = 3,
}

impl Fallback {
    /// The phase and the factor on the last command in the `n`-th consecutive cycle
    /// without a fresh command (n ≥ 1; n = 0: a fresh command, phase `None`, factor 1).
    pub fn at(&self, n: u64) -> (FallbackPhase, f64) {
        if n == 0 {
            return (FallbackPhase::None, 1.0);
        }
        match *self {
            Fallback::Zero => (FallbackPhase::Zero, 0.0),
            Fallback::Hold { cycles, ramp } => {
                let (hold, ramp) = (cycles as u64, ramp as u64);
                if n <= hold {
                    (FallbackPhase::Hold, 1.0)
                } else if n <= hold + ramp {
                    let j = n - hold;
                    (FallbackPhase::Ramp, 1.0 - j as f64 / ramp as f64)
                } else {
                    (FallbackPhase::Zero, 0.0)
                }
            }
        }
    }
}

/// `Hold(cycles: N, ramp: M)` as written; both default.
#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename = "Hold")]
struct HoldSpec {
    #[serde(default = "default_hold_cycles")]
    cycles: u32,
    #[serde(default = "default_ramp_cycles")]
    ramp: u32,
}

fn default_hold_cycles() -> u32 {
    DEFAULT_HOLD_CYCLES
}

fn default_ramp_cycles() -> u32 {
    DEFAULT_RAMP_CYCLES
}

impl Serialize for Fallback {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStructVariant;
        match *self {
            Fallback::Hold { cycles, ramp } => {
                let mut v = s.serialize_struct_variant("Fallback", 0, "Hold", 2)?;
                v.serialize_field("cycles", &cycles)?;
                v.serialize_field("ramp", &ramp)?;
                v.end()
            }
            Fallback::Zero => s.serialize_unit_variant("Fallback", 1, "Zero"),
        }
    }
}

impl<'de> Deserialize<'de> for Fallback {
    /// `Zero`, `Hold` (the defaults) or `Hold(cycles: N, ramp: M)`: RON cannot say whether
    /// a variant has fields before it reads them, so the entry is read as raw RON text.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let raw = Box::<ron::value::RawValue>::deserialize(d)?;
        let text = raw.get_ron().trim();
        let valid = "valid: `Zero`, `Hold` or `Hold(cycles: N, ramp: M)` (cycles, ≥ 0)";
        match text {
            "Zero" => Ok(Fallback::Zero),
            "Hold" => Ok(Fallback::default()),
            t if t.starts_with("Hold") && t[4..].trim_start().starts_with('(') => {
                let h: HoldSpec = hil_config::ron_options().from_str(t).map_err(|e| {
                    D::Error::custom(format!("fallback `{t}`: {}; {valid}", e.code))
                })?;
                Ok(Fallback::Hold {
                    cycles: h.cycles,
                    ramp: h.ramp,
                })
            }
            t => Err(D::Error::custom(format!("unknown fallback `{t}`; {valid}"))),
        }
    }
}

/// Real-time setup of every process of the graph; a clear warning where not permitted.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSetup {
    /// SCHED_FIFO priority 1..=99 (none: the normal scheduler, e.g. memory locked only).
    #[serde(default)]
    pub priority: Option<i32>,
    /// CPUs to pin every process to (empty: no pinning).
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// CPUs of single nodes' processes, by node name, in place of `cpus` for them
    /// (`node_cpus: {"rig": [1]}`).
    #[serde(default)]
    pub node_cpus: std::collections::BTreeMap<String, Vec<usize>>,
    /// Lock all memory (mlockall).
    #[serde(default)]
    pub lock_memory: bool,
}

impl RealtimeSetup {
    /// The CPUs the process of node `node` is pinned to (`None`: the supervisor): its own
    /// under `node_cpus`, else `cpus`; empty when not pinned.
    pub fn cpus_of(&self, node: Option<&str>) -> &[usize] {
        node.and_then(|n| self.node_cpus.get(n))
            .unwrap_or(&self.cpus)
    }

    /// Whether every process of the run is pinned to one and the same CPU.
    pub fn one_cpu(&self) -> bool {
        self.cpus.len() == 1 && self.node_cpus.values().all(|c| *c == self.cpus)
    }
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

/// A node's entry as written in the graph file: a kind and its configuration, e.g.
/// `SimRig(params: "../params/rig.ron")` or `Exec(program: "gain_node", ...)`. The runtime
/// does not know the kinds: the registry of the `hil` binary checks and runs them
/// ([`crate::kind`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeEntry {
    /// Kind name: the identifier the entry starts with (empty when there is none).
    pub kind: String,
    /// The whole entry as RON text, kind name included.
    pub text: String,
}

impl NodeEntry {
    /// An entry from its RON text.
    pub fn new(text: &str) -> NodeEntry {
        let text = text.trim();
        let kind: String = text
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let kind = if kind.starts_with(|c: char| c.is_ascii_alphabetic()) {
            kind
        } else {
            String::new()
        };
        NodeEntry {
            kind,
            text: text.to_string(),
        }
    }
}

impl Serialize for NodeEntry {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let raw = ron::value::RawValue::from_ron(&self.text).map_err(serde::ser::Error::custom)?;
        raw.serialize(s)
    }
}

impl<'de> Deserialize<'de> for NodeEntry {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = Box::<ron::value::RawValue>::deserialize(d)?;
        Ok(NodeEntry::new(raw.get_ron()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Fallback, String> {
        #[derive(Deserialize)]
        struct W {
            fallback: Fallback,
        }
        hil_config::ron_options()
            .from_str::<W>(&format!("(fallback: {text})"))
            .map(|w| w.fallback)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_run_is_on_one_cpu_only_when_every_process_is_on_the_same_one() {
        let rt = |cpus: Vec<usize>, nodes: &[(&str, Vec<usize>)]| RealtimeSetup {
            cpus,
            node_cpus: nodes
                .iter()
                .map(|(n, c)| (n.to_string(), c.clone()))
                .collect(),
            ..RealtimeSetup::default()
        };
        assert!(rt(vec![1], &[]).one_cpu());
        assert!(rt(vec![1], &[("rig", vec![1])]).one_cpu());
        assert!(!rt(vec![1], &[("rig", vec![0])]).one_cpu());
        assert!(!rt(vec![0, 1], &[]).one_cpu());
        // Unpinned processes may run anywhere, whatever the nodes' own CPUs.
        assert!(!rt(vec![], &[("rig", vec![1]), ("emu", vec![1])]).one_cpu());
        let spread = rt(vec![], &[("rig", vec![0])]);
        assert_eq!(spread.cpus_of(Some("rig")), &[0]);
        assert!(spread.cpus_of(Some("emu")).is_empty() && spread.cpus_of(None).is_empty());
    }

    #[test]
    fn hold_parses_plain_and_with_fields_and_round_trips() {
        let d = Fallback::Hold {
            cycles: 20,
            ramp: 20,
        };
        assert_eq!(parse("Hold"), Ok(d));
        assert_eq!(parse("Zero"), Ok(Fallback::Zero));
        assert_eq!(
            parse("Hold(cycles: 3)"),
            Ok(Fallback::Hold {
                cycles: 3,
                ramp: 20
            })
        );
        let h = Fallback::Hold { cycles: 0, ramp: 5 };
        assert_eq!(parse("Hold ( cycles: 0, ramp: 5 )"), Ok(h));
        let text = ron::to_string(&h).unwrap();
        assert_eq!(parse(&text), Ok(h), "{text}");
        assert!(
            parse("Hold(cycle: 3)")
                .unwrap_err()
                .contains("Hold(cycles: N, ramp: M)")
        );
        assert!(
            parse("Keep")
                .unwrap_err()
                .contains("unknown fallback `Keep`")
        );
    }

    #[test]
    fn hold_then_ramp_then_zero() {
        let f = Fallback::Hold { cycles: 2, ramp: 4 };
        let at: Vec<_> = (0..=8).map(|n| f.at(n)).collect();
        use FallbackPhase::*;
        assert_eq!(
            at,
            [
                (None, 1.0),
                (Hold, 1.0),
                (Hold, 1.0),
                (Ramp, 0.75),
                (Ramp, 0.5),
                (Ramp, 0.25),
                (Ramp, 0.0),
                (Zero, 0.0),
                (Zero, 0.0)
            ]
        );
        assert_eq!(Fallback::Zero.at(1), (Zero, 0.0));
        // No ramp: from the hold straight to zero.
        let f = Fallback::Hold { cycles: 1, ramp: 0 };
        assert_eq!((f.at(1).0, f.at(2).0), (Hold, Zero));
    }
}
