//! A test kit for node kinds: a kind's node built from its RON config, stepped cycle by
//! cycle with given inputs, without a bus, a supervisor or a process.
//!
//! The kit checks the node as `hil check` does (the kind's check, its ports, its default
//! limits), builds it as its process does (the kind's `build` with a [`Setup`], then
//! [`Node::safe_state`] before the first cycle) and runs each cycle as the node loop does:
//! the cycle number and model time k·T written into the node's [`Io`], the parameter
//! changes announced for the cycle ([`Node::set_param`]), [`Node::sample`] (drivers), the
//! cycle's inputs, [`Node::cycle`], and a driver's limits checked at the same three stages.
//! Nothing is copied from the node: it is the same object, with the same `Io`.
//!
//! Inputs and outputs go by port name, their values in the units of the port's signals
//! (SI, [`Kit::input_units`], [`Outputs::unit`]). A tunable is set with [`Kit::set`], which
//! runs the same checks as `hil set` (range, and the kind's own, e.g. a load model's
//! stability) and applies the value before the next cycle, as `hil set` does at the cycle
//! it announces.
//!
//! ```
//! use hil_runtime::kind::Registry;
//! use hil_runtime::testing::Kit;
//! # fn main() -> anyhow::Result<()> {
//! // A user node's entry as in a graph file (its program is not looked for: the node is
//! // built by the closure, in this process).
//! let entry = r#"Exec(program: "echo", inputs: {"in": ["x"]}, outputs: {"out": ["y"]})"#;
//! # use hil_runtime::node::{InSignal, Io, Node, OutSignal};
//! # struct Twice { x: InSignal, y: OutSignal }
//! # impl Node for Twice {
//! #     fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
//! #         io.set(self.y, 2.0 * io.get(self.x));
//! #         Ok(())
//! #     }
//! # }
//! let registry = Registry::new();
//! let mut kit = Kit::with(&registry).rate_hz(500.0).exec(entry, |s| {
//!     Ok(Twice { x: s.input_signal("in", "x")?, y: s.output_signal("out", "y")? })
//! })?;
//! kit.input("in", &[1.5]);
//! let out = kit.step()?;
//! assert_eq!(out["out"][0], 3.0);
//! assert_eq!(kit.dt(), 2e-3);
//! # Ok(())
//! # }
//! ```

use crate::exec::ExecConfig;
use crate::frame::MAX_SIGNALS;
use crate::graph::{Graph, NodeInfo, Overrides};
use crate::kind::Registry;
use crate::limits::{LimitAction, LimitMonitor, Stage, Trip};
use crate::node::{Io, Node, Setup};
use crate::signals::Ports;
use anyhow::{Context, Result, anyhow, bail};
use std::path::{Path, PathBuf};

/// The name of the node under test in the graph the kit makes around a kind's config.
pub const NODE: &str = "node";

/// How the kit makes its graph: the cycle rate, the folder relative paths resolve
/// against, the device root of hardware drivers. Made by [`Kit::with`].
#[derive(Debug, Clone)]
pub struct KitBuilder<'r> {
    registry: &'r Registry,
    rate_hz: f64,
    dir: PathBuf,
    device_root: Option<PathBuf>,
}

impl<'r> KitBuilder<'r> {
    /// The cycle rate, Hz (default 1000): the node's period T = 1/rate, `Io::dt`. Ignored by
    /// [`KitBuilder::graph`], whose graph gives its own.
    pub fn rate_hz(mut self, rate_hz: f64) -> Self {
        self.rate_hz = rate_hz;
        self
    }

    /// The folder that relative paths in the config resolve against, as the graph file's
    /// folder does (default: the current folder; `cargo test` runs in the crate's folder).
    pub fn dir(mut self, dir: impl AsRef<Path>) -> Self {
        self.dir = dir.as_ref().to_path_buf();
        self
    }

    /// The folder hardware drivers find their devices under (`--device-root`, e.g. a fake
    /// sysfs tree).
    pub fn device_root(mut self, root: impl AsRef<Path>) -> Self {
        self.device_root = Some(root.as_ref().to_path_buf());
        self
    }

    /// The node of kind `kind` with `config`, what follows the kind's name in a graph file
    /// (`(params: "rig.ron")`; empty is `()`), alone in a graph at the builder's rate.
    pub fn kind(self, kind: &str, config: &str) -> Result<Kit<'r>> {
        let config = if config.trim().is_empty() {
            "()"
        } else {
            config
        };
        let src = self.graph_around(&format!("{kind}{config}"));
        self.graph(&src, NODE)
    }

    /// The node `node` of the whole graph `src` (RON, as a graph file; its relative paths
    /// resolve against the builder's folder). The node's inputs read what [`Kit::input`]
    /// gives, whatever the graph connects to them.
    pub fn graph(self, src: &str, node: &str) -> Result<Kit<'r>> {
        let graph = self.load(src)?;
        let info = graph
            .node(node)
            .ok_or_else(|| anyhow!("the graph has no node `{node}`"))?;
        let kind = self
            .registry
            .get(&info.kind)
            .ok_or_else(|| anyhow!("node `{node}` has the unknown kind `{}`", info.kind))?;
        let setup = Setup {
            graph: &graph,
            node: info,
            generation: 1,
            instance: "kit",
        };
        let made = kind.build_node(&setup).ok_or_else(|| {
            anyhow!(
                "kind `{}` runs only as a process of its own; test a user node with `KitBuilder::exec`",
                info.kind
            )
        })?;
        let built = made.with_context(|| format!("node `{node}` could not start"))?;
        Kit::start(self.registry, graph, node, built)
    }

    /// A user node (an `Exec` entry as in a graph file, e.g. `Exec(program: "gain_node",
    /// params: {"k": 2.0}, inputs: {"in": ["omega1"]}, outputs: {"out": ["y"]})`) built by
    /// `make`, the closure its program passes to [`crate::node::run`]. The entry is checked
    /// as `hil check` does, except that its program is not looked for.
    pub fn exec<N: Node + 'static>(
        self,
        entry: &str,
        make: impl FnOnce(&Setup) -> Result<N>,
    ) -> Result<Kit<'r>> {
        let mut c: ExecConfig = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| anyhow!("the Exec entry {entry:?} is not valid: {e}"))?;
        // The node runs in this process: its program is this one (it exists, and it is
        // never started).
        c.program = std::env::current_exe()
            .context("the test's own program")?
            .display()
            .to_string();
        let entry = ron::ser::to_string(&c).map_err(|e| anyhow!("{e}"))?;
        let graph = self.load(&self.graph_around(&format!("Exec{entry}")))?;
        let info = graph.node(NODE).expect("the kit's node");
        let setup = Setup {
            graph: &graph,
            node: info,
            generation: 1,
            instance: "kit",
        };
        let node = make(&setup).with_context(|| format!("node `{NODE}` could not start"))?;
        Kit::start(self.registry, graph, NODE, Box::new(node))
    }

    fn graph_around(&self, entry: &str) -> String {
        format!(
            "Graph(rate_hz: {:?}, nodes: {{\"{NODE}\": {entry}}})",
            self.rate_hz
        )
    }

    fn load(&self, src: &str) -> Result<Graph> {
        let dir = std::path::absolute(&self.dir).unwrap_or_else(|_| self.dir.clone());
        let o = Overrides {
            device_root: self.device_root.clone(),
            ..Overrides::default()
        };
        Graph::from_source(&dir.join("<kit graph>"), src, &o, self.registry)
            .map_err(|e| anyhow!("{e}"))
    }
}

/// The outputs of a node after a cycle, by port name, in the units of their signals.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    ports: Vec<(crate::graph::Output, Vec<f64>)>,
}

impl Outputs {
    fn port(&self, port: &str) -> &(crate::graph::Output, Vec<f64>) {
        self.ports
            .iter()
            .find(|(p, _)| p.name == port)
            .unwrap_or_else(|| {
                let names: Vec<_> = self.ports.iter().map(|(p, _)| p.name.as_str()).collect();
                panic!("no output port `{port}`; the outputs are {names:?}")
            })
    }

    fn position(&self, port: &str, signal: &str) -> usize {
        let (p, _) = self.port(port);
        p.signals
            .iter()
            .position(|s| s == signal)
            .unwrap_or_else(|| {
                panic!(
                    "output `{port}` has no signal `{signal}`; its signals are {:?}",
                    p.signals
                )
            })
    }

    /// The value of `port.signal` (panics naming the valid ones when there is none).
    pub fn get(&self, port: &str, signal: &str) -> f64 {
        let i = self.position(port, signal);
        self.port(port).1[i]
    }

    /// The unit of `port.signal` (SI; empty for a count, a flag or a user node's signal).
    pub fn unit(&self, port: &str, signal: &str) -> &str {
        let i = self.position(port, signal);
        self.port(port).0.units.get(i).map_or("", String::as_str)
    }

    /// The signal names of `port`, in frame order.
    pub fn signals(&self, port: &str) -> &[String] {
        &self.port(port).0.signals
    }
}

impl std::ops::Index<&str> for Outputs {
    type Output = [f64];
    /// The values of output `port`, in the order of its signals.
    fn index(&self, port: &str) -> &[f64] {
        &self.port(port).1
    }
}

/// A node under test: its graph, the node built by its kind, its [`Io`], the inputs of the
/// next cycle. Made by [`Kit::new`] or [`Kit::with`].
pub struct Kit<'r> {
    registry: &'r Registry,
    graph: Graph,
    index: usize,
    /// The node's ports as its kind declares them (for the inputs' units).
    ports: Ports,
    node: Box<dyn Node>,
    io: Io,
    /// The inputs of the next cycles, per input port (kept until set again).
    given: Vec<[f64; MAX_SIGNALS]>,
    /// Which inputs the next cycle marks as fallen back.
    fallen: Vec<bool>,
    /// Parameter changes for the next cycle, in order.
    changes: Vec<(String, f64)>,
    limits: LimitMonitor,
    trips: Vec<Trip>,
    /// A `SafeStop` trip's cause: the node is in the safe state, no cycle runs any more.
    stopped: Option<String>,
    next: u64,
}

impl<'r> Kit<'r> {
    /// The node of kind `kind` with `config` (what follows the kind's name in a graph file,
    /// e.g. `(params: "../params/rig.ron")`) at 1 kHz, paths relative to the current
    /// folder: `Kit::with(registry).kind(kind, config)`.
    pub fn new(registry: &'r Registry, kind: &str, config: &str) -> Result<Kit<'r>> {
        Kit::with(registry).kind(kind, config)
    }

    /// A builder: rate, folder, device root, then the node ([`KitBuilder::kind`],
    /// [`KitBuilder::graph`] or [`KitBuilder::exec`]).
    pub fn with(registry: &'r Registry) -> KitBuilder<'r> {
        KitBuilder {
            registry,
            rate_hz: 1000.0,
            dir: PathBuf::from("."),
            device_root: None,
        }
    }

    fn start(
        registry: &'r Registry,
        graph: Graph,
        name: &str,
        mut node: Box<dyn Node>,
    ) -> Result<Kit<'r>> {
        let info = graph.node(name).expect("the node exists");
        let index = info.index;
        // The ports as the kind declares them (the resolved graph keeps no input units):
        // the kind's check once more, in the graph's context.
        let kind = registry.get(&info.kind).expect("a checked kind");
        let declared =
            crate::kind::in_graph_context(&graph, info, &graph.file, |ctx| kind.check(ctx))
                .map_err(|e| anyhow!("{e}"))?;
        let limits = if info.is_driver() {
            LimitMonitor::for_node(&graph, info)?
        } else {
            LimitMonitor::default()
        };
        let mut io = Io::for_node(info, graph.period());
        // As the process does before it reports ready.
        node.safe_state(&mut io);
        Ok(Kit {
            registry,
            index,
            ports: declared.ports,
            node,
            given: vec![[0.0; MAX_SIGNALS]; info.inputs.len()],
            fallen: vec![false; info.inputs.len()],
            io,
            changes: Vec::new(),
            limits,
            trips: Vec::new(),
            stopped: None,
            next: 0,
            graph,
        })
    }

    /// The node's resolved entry: kind, role, ports, tunables.
    pub fn info(&self) -> &NodeInfo {
        &self.graph.nodes[self.index]
    }

    /// The graph around the node.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The cycle period T, s.
    pub fn dt(&self) -> f64 {
        self.graph.period()
    }

    /// The number k of the next cycle [`Kit::step`] runs (0 first).
    pub fn cycle(&self) -> u64 {
        self.next
    }

    /// The model time of the start of the next cycle, k·T, s.
    pub fn t(&self) -> f64 {
        (self.next * self.graph.period_ns()) as f64 * 1e-9
    }

    fn input_index(&self, port: &str) -> usize {
        let info = self.info();
        info.inputs
            .iter()
            .position(|p| p.name == port)
            .unwrap_or_else(|| {
                let names: Vec<_> = info.inputs.iter().map(|p| p.name.as_str()).collect();
                panic!(
                    "node `{}` has no input port `{port}`; its inputs are {names:?}",
                    info.name
                )
            })
    }

    /// Gives input `port` the values `values` (in the order and units of its signals,
    /// [`Kit::input_units`]) from the next cycle on, until it is given again; signals left
    /// out are 0. Panics when there is no such port or too many values.
    pub fn input(&mut self, port: &str, values: &[f64]) -> &mut Self {
        let k = self.input_index(port);
        let n = self.info().inputs[k].signals.len();
        assert!(
            values.len() <= n,
            "input `{port}` has {n} signals, got {} values",
            values.len()
        );
        self.given[k] = [0.0; MAX_SIGNALS];
        self.given[k][..values.len()].copy_from_slice(values);
        self
    }

    /// Gives the one signal `signal` of input `port` the value `value` from the next cycle
    /// on (the port's other signals keep theirs).
    pub fn input_signal(&mut self, port: &str, signal: &str, value: f64) -> &mut Self {
        let k = self.input_index(port);
        let signals = &self.info().inputs[k].signals;
        let s = signals.iter().position(|x| x == signal).unwrap_or_else(|| {
            panic!("input `{port}` has no signal `{signal}`; its signals are {signals:?}")
        });
        self.given[k][s] = value;
        self
    }

    /// The next cycle's input `port` holds the fallback, as when its producer missed the
    /// deadline ([`Io::fell_back`]); its values are those given.
    pub fn fall_back(&mut self, port: &str) -> &mut Self {
        let k = self.input_index(port);
        self.fallen[k] = true;
        self
    }

    /// The signal names of input `port` and their units (SI; empty for a count, a flag or
    /// a user node's signal), as the kind declares them.
    pub fn input_units(&self, port: &str) -> Vec<(String, String)> {
        let k = self.input_index(port);
        let signals = &self.info().inputs[k].signals;
        let units = self
            .ports
            .inputs
            .iter()
            .find(|p| p.name == port)
            .map(|p| p.units.clone())
            .unwrap_or_default();
        signals
            .iter()
            .enumerate()
            .map(|(i, s)| (s.clone(), units.get(i).cloned().unwrap_or_default()))
            .collect()
    }

    /// Sets tunable `name` to `value` from the next cycle on, after the same checks as `hil
    /// set NODE.name value` (the tunable exists, the value is in its range, the kind
    /// accepts it); else the sentence `hil set` would print.
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        let node = self.info().name.clone();
        let i = crate::swap::check_set(self.registry, &self.graph, &node, name, value)
            .map_err(|e| anyhow!("{e}"))?;
        self.graph.nodes[self.index].tunables[i].value = value;
        self.changes.push((name.to_string(), value));
        Ok(())
    }

    /// The limits that tripped so far, in order (a driver's; see [`crate::limits`]).
    pub fn trips(&self) -> &[Trip] {
        &self.trips
    }

    /// Whether a `Passive` limit has tripped ([`Io::passive`]).
    pub fn passive(&self) -> bool {
        self.io.passive()
    }

    /// The outputs as they stand (after the last cycle, or the safe state).
    pub fn outputs(&self) -> Outputs {
        Outputs {
            ports: self
                .info()
                .outputs
                .iter()
                .zip(&self.io.outputs)
                .map(|(o, v)| (o.clone(), v.slice().to_vec()))
                .collect(),
        }
    }

    /// Puts the node into its safe state ([`Node::safe_state`], as on stop, error or
    /// watchdog expiry) and returns the outputs it wrote.
    pub fn safe_state(&mut self) -> Outputs {
        self.node.safe_state(&mut self.io);
        self.outputs()
    }

    /// Carries out the trips of one stage as the node loop does; `true` when a `SafeStop`
    /// tripped (the node is then put into its safe state).
    fn on_trips(&mut self, trips: Vec<Trip>) -> bool {
        for t in trips {
            if t.action == LimitAction::Passive {
                self.io.passive = true;
            }
            if let Err(cause) = t.say() {
                self.stopped
                    .get_or_insert(format!("node `{}`: {cause}", t.node));
            }
            self.trips.push(t);
        }
        if self.stopped.is_some() {
            self.node.safe_state(&mut self.io);
        }
        self.stopped.is_some()
    }

    /// Runs the next cycle k as the node's process does and returns its outputs: k and k·T
    /// into the `Io`, the parameter changes for k, `sample` (drivers) and the sampled
    /// outputs' limits, the given inputs and their limits, `cycle`, the other outputs'
    /// limits. A failed cycle is the node's error; a `SafeStop` limit puts the node into
    /// its safe state and is an error naming the limit (this cycle and every later one).
    pub fn step(&mut self) -> Result<Outputs> {
        if let Some(cause) = &self.stopped {
            bail!("{cause}");
        }
        let k = self.next;
        self.next += 1;
        self.io.cycle = k;
        self.io.t = (k * self.graph.period_ns()) as f64 * 1e-9;
        for (p, fallen) in self.io.inputs.iter_mut().zip(&mut self.fallen) {
            p.fell_back = std::mem::take(fallen);
        }
        for (name, value) in std::mem::take(&mut self.changes) {
            self.node
                .set_param(&name, value)
                .with_context(|| format!("set_param({name}, {value}) in cycle {k}"))?;
        }
        self.node
            .sample(&mut self.io)
            .with_context(|| format!("sample in cycle {k}"))?;
        if !self.limits.is_empty() {
            let io = &self.io;
            let t = self
                .limits
                .check(Stage::Sampled, |p, s| io.outputs[p].values[s], k);
            if self.on_trips(t) {
                bail!("{}", self.stopped.as_deref().unwrap_or_default());
            }
        }
        for (p, given) in self.io.inputs.iter_mut().zip(&self.given) {
            let n = p.len;
            p.values[..n].copy_from_slice(&given[..n]);
        }
        if !self.limits.is_empty() {
            let io = &self.io;
            let t = self
                .limits
                .check(Stage::Input, |p, s| io.inputs[p].values[s], k);
            if self.on_trips(t) {
                bail!("{}", self.stopped.as_deref().unwrap_or_default());
            }
        }
        self.node
            .cycle(&mut self.io)
            .with_context(|| format!("cycle {k}"))?;
        if !self.limits.is_empty() {
            let io = &self.io;
            let t = self
                .limits
                .check(Stage::Output, |p, s| io.outputs[p].values[s], k);
            if self.on_trips(t) {
                bail!("{}", self.stopped.as_deref().unwrap_or_default());
            }
        }
        Ok(self.outputs())
    }

    /// Runs `n` cycles ([`Kit::step`]) with the inputs as given and returns the last
    /// cycle's outputs (the outputs as they stand when `n` is 0).
    pub fn steps(&mut self, n: u64) -> Result<Outputs> {
        let mut out = self.outputs();
        for _ in 0..n {
            out = self.step()?;
        }
        Ok(out)
    }
}

impl Drop for Kit<'_> {
    /// The node ends in its safe state, as its process does on the way out.
    fn drop(&mut self) {
        self.node.safe_state(&mut self.io);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{InSignal, OutSignal};

    struct Gain {
        k: f64,
        x: InSignal,
        y: OutSignal,
    }

    impl Node for Gain {
        fn cycle(&mut self, io: &mut Io) -> Result<()> {
            io.set(self.y, self.k * io.get(self.x) + io.t());
            Ok(())
        }
        fn set_param(&mut self, _: &str, value: f64) -> Result<()> {
            self.k = value;
            Ok(())
        }
        fn safe_state(&mut self, io: &mut Io) {
            io.set(self.y, -1.0);
        }
    }

    const ENTRY: &str = r#"Exec(program: "gain", params: {"k": 2.0}, tunable: {"k": (min: 0.0, max: 10.0)},
        inputs: {"in": ["x"]}, outputs: {"out": ["y"]})"#;

    fn gain(registry: &Registry) -> Kit<'_> {
        Kit::with(registry)
            .rate_hz(100.0)
            .exec(ENTRY, |s| {
                Ok(Gain {
                    k: s.param("k").unwrap_or(1.0),
                    x: s.input_signal("in", "x")?,
                    y: s.output_signal("out", "y")?,
                })
            })
            .expect("the kit")
    }

    #[test]
    fn a_user_node_steps_with_its_time_inputs_and_tunables() {
        let r = Registry::new();
        let mut kit = gain(&r);
        // The safe state is written before the first cycle, as in the process.
        assert_eq!(kit.outputs()["out"], [-1.0]);
        assert_eq!(kit.dt(), 0.01);
        kit.input("in", &[3.0]);
        assert_eq!(kit.step().unwrap().get("out", "y"), 6.0);
        // Cycle 1 starts at t = 0.01 s; the input stays as given.
        assert_eq!(kit.step().unwrap()["out"][0], 6.0 + 0.01);
        kit.set("k", 4.0).unwrap();
        kit.input_signal("in", "x", 0.5);
        assert_eq!(kit.step().unwrap()["out"][0], 2.0 + 0.02);
        assert_eq!(kit.info().tunables[0].value, 4.0);
        assert_eq!(kit.cycle(), 3);
        assert_eq!(kit.safe_state()["out"], [-1.0]);
    }

    #[test]
    fn a_set_goes_through_the_checks_of_hil_set() {
        let r = Registry::new();
        let mut kit = gain(&r);
        let e = kit.set("k", 11.0).unwrap_err().to_string();
        assert!(
            e.contains("11 is not a valid value of node.`k` (0 to 10"),
            "{e}"
        );
        let e = kit.set("g", 1.0).unwrap_err().to_string();
        assert!(e.contains("has no parameter `g`"), "{e}");
        kit.input("in", &[1.0]);
        assert_eq!(kit.step().unwrap()["out"][0], 2.0, "nothing was set");
    }

    #[test]
    fn a_bad_config_is_refused_as_hil_check_refuses_it() {
        let r = Registry::new();
        let e = Kit::new(&r, "Nope", "()")
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("unknown kind `Nope`"), "{e}");
        let e = Kit::with(&r)
            .exec(
                "Exec(program: \"x\", tunable: {\"k\": (min: 0.0, max: 1.0)})",
                |_| -> Result<Gain> { bail!("never built: the check refuses the entry first") },
            )
            .err()
            .expect("refused")
            .to_string();
        assert!(
            e.contains("tunable `k` of node `node` is not one of its `params`"),
            "{e}"
        );
    }
}
