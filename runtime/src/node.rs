//! The node API: what a process of a graph implements.
//!
//! A node implements [`Node::cycle`] (and, for a driver, [`Node::sample`] and
//! [`Node::safe_state`]). At start-up it resolves handles to its ports through [`Setup`] —
//! a wrong port or signal name fails there, naming the valid ones — and in every cycle it
//! reads and writes through them, with no name looked up. The loop around it
//! ([`crate::node_loop`]) handles ticks, the wait strategy, generations, done reports,
//! deadline fallback, the watchdog, SIGINT/SIGTERM and panics. A user node is a few lines:
//!
//! ```no_run
//! use hil_runtime::node::{InSignal, Io, Node, OutSignal, Setup};
//! use hil_runtime::node_loop::run;
//! struct Gain { k: f64, omega: InSignal, y: OutSignal }
//! impl Node for Gain {
//!     fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
//!         io.set(self.y, self.k * io.get(self.omega));
//!         Ok(())
//!     }
//! }
//! fn main() -> std::process::ExitCode {
//!     run(|s: &Setup| Ok(Gain {
//!         k: s.param("k").unwrap_or(1.0),
//!         omega: s.input_signal("in", "omega1")?,
//!         y: s.output_signal("out", "y")?,
//!     }))
//! }
//! ```

use crate::frame::MAX_SIGNALS;
use crate::graph::{Graph, NodeInfo};
use crate::process::env;
use crate::signals::Signals;
use anyhow::{Result, anyhow};
use std::marker::PhantomData;
use std::path::PathBuf;
use std::process::ExitCode;

/// The process's view of its run, from the environment the supervisor set.
pub struct NodeEnv {
    /// Instance name.
    pub instance: String,
    /// The resolved graph of the run.
    pub graph: Graph,
    /// This node's name.
    pub name: String,
    /// Generation.
    pub generation: u32,
    /// Supervisor PID.
    pub supervisor: Option<u32>,
    /// Trace path override.
    pub trace: Option<PathBuf>,
    /// When the process began to read its environment (ns, [`crate::clock::now_ns`]).
    pub entered_ns: u64,
    /// The first cycle this generation takes part in (a swap or a restart may say; 0:
    /// the next it is ticked).
    pub first_cycle: u64,
    /// A swap's new generation: in shadow until the switch ([`env::SHADOW`]).
    pub shadow: bool,
    /// The supervisor handed this generation its own entry (a restart, a swap): it takes
    /// the parameters as they stand now.
    pub own_entry: bool,
    /// Started as a standby ([`env::STANDBY`]): it waits for an order before it runs.
    pub standby: bool,
}

/// Replaces the entry of its node in `graph` by the entry file `p` (a swap's, a restart's).
fn apply_entry(graph: &mut Graph, p: &std::path::Path) -> Result<()> {
    let text = std::fs::read_to_string(p)
        .map_err(|e| anyhow!("cannot read the node entry {}: {e}", p.display()))?;
    let info: NodeInfo = hil_config::ron_options()
        .from_str(&text)
        .map_err(|e| anyhow!("the node entry {} is unreadable: {e}", p.display()))?;
    if let Some(slot) = graph.nodes.iter_mut().find(|n| n.name == info.name) {
        *slot = info;
    }
    Ok(())
}

impl NodeEnv {
    /// Reads the environment and the resolved graph.
    pub fn from_env() -> Result<NodeEnv> {
        let entered_ns = crate::clock::now_ns();
        let var = |k: &str| {
            std::env::var(k).map_err(|_| anyhow!("{k} is not set: this program is a node of a hil graph; start it with `hil run GRAPH`"))
        };
        let instance = var(env::INSTANCE)?;
        let mut graph = Graph::load_resolved(&PathBuf::from(var(env::GRAPH)?))?;
        let name = var(env::NODE)?;
        // A swap hands the new process its own entry.
        let own_entry = std::env::var_os(env::NODE_INFO);
        if let Some(p) = &own_entry {
            apply_entry(&mut graph, std::path::Path::new(p))?;
        }
        let generation = std::env::var(env::GENERATION)
            .ok()
            .and_then(|g| g.parse().ok())
            .unwrap_or(1);
        if graph.node(&name).is_none() {
            return Err(anyhow!("the graph has no node `{name}`"));
        }
        Ok(NodeEnv {
            instance,
            graph,
            name,
            generation,
            supervisor: std::env::var(env::SUPERVISOR_PID)
                .ok()
                .and_then(|p| p.parse().ok()),
            trace: std::env::var_os(env::TRACE).map(PathBuf::from),
            entered_ns,
            first_cycle: std::env::var(env::FIRST_CYCLE)
                .ok()
                .and_then(|c| c.parse().ok())
                .unwrap_or(0),
            shadow: std::env::var_os(env::SHADOW).is_some(),
            own_entry: own_entry.is_some(),
            standby: std::env::var_os(env::STANDBY).is_some(),
        })
    }

    /// What a standby process becomes on `order`: generation `order.generation` of its
    /// node, with the entry the supervisor wrote for it ([`crate::instance::node_file`]).
    pub fn ordered(&self, order: &crate::frame::Order) -> Result<NodeEnv> {
        let entered_ns = crate::clock::now_ns();
        let mut graph = self.graph.clone();
        apply_entry(
            &mut graph,
            &crate::instance::node_file(&self.instance, &self.name, order.generation),
        )?;
        Ok(NodeEnv {
            instance: self.instance.clone(),
            graph,
            name: self.name.clone(),
            generation: order.generation,
            supervisor: self.supervisor,
            trace: self.trace.clone(),
            entered_ns,
            first_cycle: if order.first_cycle == u64::MAX {
                0
            } else {
                order.first_cycle
            },
            shadow: order.shadow != 0,
            own_entry: true,
            standby: false,
        })
    }

    /// This node's entry in the graph.
    pub fn info(&self) -> &NodeInfo {
        self.graph.node(&self.name).expect("checked in from_env")
    }

    /// Leaves the cause of a failure where the supervisor reports it.
    pub fn leave_failure(&self, cause: &str) {
        let p = crate::instance::failure_file(&self.instance, &self.name, self.generation);
        let _ = std::fs::write(p, cause);
    }
}

/// A process of a graph.
pub trait Node {
    /// Driver only: called at the cycle start, before inputs are awaited; the outputs marked
    /// sampled are published right after it.
    fn sample(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }
    /// Called once per cycle with this cycle's inputs; outputs written here are published
    /// after it returns.
    fn cycle(&mut self, io: &mut Io) -> Result<()>;
    /// Puts outputs into the safe state (drivers: zero current) and writes into `io` the
    /// outputs that say so (e.g. the applied commands, now zero); they are published flagged
    /// [`crate::frame::Frame::SAFE`]. Called at start, on stop, on error or panic, on
    /// watchdog expiry and on SIGINT/SIGTERM.
    fn safe_state(&mut self, _io: &mut Io) {}
    /// Takes a new value of tunable parameter `name` (`hil set`), before the cycle it is
    /// announced for; the range was checked. An error ends the node like a failed cycle.
    fn set_param(&mut self, name: &str, _value: f64) -> Result<()> {
        Err(anyhow!("this node cannot change `{name}` while it runs"))
    }
}

/// What a node learns at start-up, and where it resolves its port handles.
pub struct Setup<'a> {
    /// The checked graph (with command-line overrides).
    pub graph: &'a Graph,
    /// This node's entry.
    pub node: &'a NodeInfo,
    /// This process's generation.
    pub generation: u32,
    /// Instance name.
    pub instance: &'a str,
}

fn names(list: impl IntoIterator<Item = impl AsRef<str>>) -> String {
    let v: Vec<String> = list
        .into_iter()
        .map(|s| format!("`{}`", s.as_ref()))
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

impl Setup<'_> {
    /// A numeric parameter of the node (`params` of an `Exec` node).
    pub fn param(&self, name: &str) -> Option<f64> {
        self.node.params.get(name).copied()
    }
    /// Cycle period, s.
    pub fn period(&self) -> f64 {
        self.graph.period()
    }
    /// A path written in the graph file, resolved against its folder.
    pub fn path(&self, rel: &str) -> PathBuf {
        self.graph.path(rel)
    }

    /// The folder hardware drivers find their devices under (`--device-root`), if any.
    pub fn device_root(&self) -> Option<&std::path::Path> {
        self.graph.device_root.as_deref()
    }

    fn input_index(&self, port: &str) -> Result<usize> {
        self.node
            .inputs
            .iter()
            .position(|p| p.name == port)
            .ok_or_else(|| {
                anyhow!(
                    "node `{}` has no input port `{port}`; its inputs are {}",
                    self.node.name,
                    names(self.node.inputs.iter().map(|p| &p.name))
                )
            })
    }

    fn output_index(&self, port: &str) -> Result<usize> {
        self.node
            .outputs
            .iter()
            .position(|p| p.name == port)
            .ok_or_else(|| {
                anyhow!(
                    "node `{}` has no output port `{port}`; its outputs are {}",
                    self.node.name,
                    names(self.node.outputs.iter().map(|p| &p.name))
                )
            })
    }

    /// The handle of input `port`, whose signals must be those of `S`.
    pub fn input<S: Signals>(&self, port: &str) -> Result<Input<S>> {
        let index = self.input_index(port)?;
        same_signals::<S>(
            &self.node.name,
            "input",
            port,
            &self.node.inputs[index].signals,
        )?;
        Ok(Input {
            port: index,
            _s: PhantomData,
        })
    }

    /// The handle of output `port`, whose signals must be those of `S`.
    pub fn output<S: Signals>(&self, port: &str) -> Result<Output<S>> {
        let index = self.output_index(port)?;
        same_signals::<S>(
            &self.node.name,
            "output",
            port,
            &self.node.outputs[index].signals,
        )?;
        Ok(Output {
            port: index,
            _s: PhantomData,
        })
    }

    /// The handle of one signal of input `port`.
    pub fn input_signal(&self, port: &str, signal: &str) -> Result<InSignal> {
        let p = self.input_index(port)?;
        let signals = &self.node.inputs[p].signals;
        let s = signals.iter().position(|x| x == signal).ok_or_else(|| {
            anyhow!(
                "input `{port}` of node `{}` has no signal `{signal}`; its signals are {}",
                self.node.name,
                names(signals)
            )
        })?;
        Ok(InSignal { port: p, signal: s })
    }

    /// The handle of one signal of output `port`.
    pub fn output_signal(&self, port: &str, signal: &str) -> Result<OutSignal> {
        let p = self.output_index(port)?;
        let signals = &self.node.outputs[p].signals;
        let s = signals.iter().position(|x| x == signal).ok_or_else(|| {
            anyhow!(
                "output `{port}` of node `{}` has no signal `{signal}`; its signals are {}",
                self.node.name,
                names(signals)
            )
        })?;
        Ok(OutSignal { port: p, signal: s })
    }
}

fn same_signals<S: Signals>(node: &str, dir: &str, port: &str, have: &[String]) -> Result<()> {
    if have.iter().map(String::as_str).eq(S::NAMES.iter().copied()) {
        Ok(())
    } else {
        Err(anyhow!(
            "{dir} `{port}` of node `{node}` carries {}, not the {} this node reads",
            names(have),
            names(S::NAMES)
        ))
    }
}

/// Handle of an input port read as a whole struct `S`.
pub struct Input<S> {
    port: usize,
    _s: PhantomData<fn() -> S>,
}
/// Handle of an output port written as a whole struct `S`.
pub struct Output<S> {
    port: usize,
    _s: PhantomData<fn() -> S>,
}
impl<S> Clone for Input<S> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<S> Copy for Input<S> {}
impl<S> Clone for Output<S> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<S> Copy for Output<S> {}

/// Handle of one signal of an input port.
#[derive(Debug, Clone, Copy)]
pub struct InSignal {
    port: usize,
    signal: usize,
}
/// Handle of one signal of an output port.
#[derive(Debug, Clone, Copy)]
pub struct OutSignal {
    port: usize,
    signal: usize,
}

/// Anything that names an input port: [`Input`] or [`InSignal`].
pub trait InputPort {
    /// Index of the port among the node's inputs.
    fn port(&self) -> usize;
}
impl<S> InputPort for Input<S> {
    fn port(&self) -> usize {
        self.port
    }
}
impl InputPort for InSignal {
    fn port(&self) -> usize {
        self.port
    }
}

/// The values of one port in one cycle.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PortValues {
    pub(crate) values: [f64; MAX_SIGNALS],
    pub(crate) len: usize,
    pub(crate) fell_back: bool,
}

impl PortValues {
    pub(crate) fn new(len: usize) -> PortValues {
        PortValues {
            values: [0.0; MAX_SIGNALS],
            len,
            fell_back: false,
        }
    }
    pub(crate) fn slice(&self) -> &[f64] {
        &self.values[..self.len]
    }
}

/// The inputs and outputs of one cycle.
pub struct Io {
    pub(crate) cycle: u64,
    pub(crate) t: f64,
    pub(crate) dt: f64,
    pub(crate) inputs: Vec<PortValues>,
    pub(crate) outputs: Vec<PortValues>,
    pub(crate) passive: bool,
}

impl Io {
    /// An `Io` for `node` with every value 0, at cycle period `dt` (s): what the node loop
    /// and the test kit ([`crate::testing`]) start a node's cycles from.
    pub fn for_node(node: &NodeInfo, dt: f64) -> Io {
        Io {
            cycle: 0,
            t: 0.0,
            dt,
            inputs: node
                .inputs
                .iter()
                .map(|p| PortValues::new(p.signals.len()))
                .collect(),
            outputs: node
                .outputs
                .iter()
                .map(|p| PortValues::new(p.signals.len()))
                .collect(),
            passive: false,
        }
    }
    /// Cycle number k.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }
    /// Model time of the cycle start k·T, s.
    pub fn t(&self) -> f64 {
        self.t
    }
    /// Cycle period T, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Input `h` of this cycle (zeros when unconnected).
    pub fn read<S: Signals>(&self, h: Input<S>) -> S {
        S::from_values(self.inputs[h.port].slice())
    }
    /// Sets output `h`.
    pub fn write<S: Signals>(&mut self, h: Output<S>, value: &S) {
        let p = &mut self.outputs[h.port];
        value.to_values(&mut p.values[..p.len]);
    }
    /// Value of input signal `h` (0 when unconnected).
    pub fn get(&self, h: InSignal) -> f64 {
        self.inputs[h.port].values[h.signal]
    }
    /// Sets output signal `h`.
    pub fn set(&mut self, h: OutSignal, value: f64) {
        self.outputs[h.port].values[h.signal] = value;
    }
    /// Drivers: whether a `Passive` limit has tripped ([`crate::limits`]): the driver
    /// forces its emulated load's command to zero from then on, until the run ends.
    pub fn passive(&self) -> bool {
        self.passive
    }
    /// Whether the input missed the deadline this cycle and holds the fallback.
    pub fn fell_back(&self, h: impl InputPort) -> bool {
        self.inputs[h.port()].fell_back
    }
}

/// Exit code of a node process: 0 after a clean stop, 1 after a failure (cause on stderr).
pub(crate) fn exit_code(result: Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
