//! Graph files: parsing, checking and resolving into the wiring every process uses.
//!
//! [`Graph::load`] is what `hil check` runs and what every process of a run repeats at
//! start-up: the RON file is parsed (unknown keys, unknown node kinds, syntax), then checked
//! (ports, signal names, loops without a delay, deadline, referenced parameter files), and
//! every error names `file:line:column` and what would be valid.

mod check;
mod ports;
mod spec;

pub use ports::{LOAD_MODEL_IN, LOAD_MODEL_OUT, PortDecl, RIG_APPLIED, RIG_SENSORS, STIMULUS_OUT};
pub use spec::{
    Connection, Fallback, GraphSpec, Mode, NodeKind, Overrun, OverrunPolicy, RealtimeSetup, Record,
};

use hil_config::ParamError;
use std::path::{Path, PathBuf};

/// Where an input port gets its frames from.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// Index of the producing node.
    pub node: usize,
    /// Name of the producing port.
    pub port: String,
    /// 0: frame of this cycle; 1: frame of the previous cycle.
    pub delay: u32,
    /// For each signal of the input, its index in the producer's frame.
    pub map: Vec<usize>,
}

/// A resolved input port.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    /// Port name (for the recorder: `node.port` of the recorded port).
    pub name: String,
    /// Signal names the node reads, in order.
    pub signals: Vec<String>,
    /// Producer, or `None` when unconnected (reads zeros).
    pub source: Option<Source>,
}

/// A resolved output port.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Port name.
    pub name: String,
    /// Signal names, in frame order.
    pub signals: Vec<String>,
    /// Published at the cycle start (drivers) rather than after the inputs.
    pub sampled: bool,
    /// Nodes that consume this port (they are woken on publish).
    pub consumers: Vec<usize>,
}

/// One process of the graph, resolved.
#[derive(Debug, Clone)]
pub struct NodeInfo {
    /// Name in the graph.
    pub name: String,
    /// Index in [`Graph::nodes`] (alphabetical order of names).
    pub index: usize,
    /// Kind and parameters.
    pub kind: NodeKind,
    /// Input ports.
    pub inputs: Vec<Input>,
    /// Output ports.
    pub outputs: Vec<Output>,
}

/// A checked graph.
#[derive(Debug, Clone)]
pub struct Graph {
    /// The graph file.
    pub file: PathBuf,
    /// Its folder: relative paths in the file resolve against it.
    pub dir: PathBuf,
    /// The file as written (after command-line overrides).
    pub spec: GraphSpec,
    /// The processes.
    pub nodes: Vec<NodeInfo>,
    /// Warnings of the check (valid, but worth a look); `hil check` and `hil run` print them.
    pub warnings: Vec<String>,
}

impl Graph {
    /// Parses and checks a graph file.
    pub fn load(path: &Path) -> Result<Graph, ParamError> {
        Graph::load_with(path, &Overrides::default())
    }

    /// Parses a graph file, applies command-line overrides, and checks the result.
    pub fn load_with(path: &Path, o: &Overrides) -> Result<Graph, ParamError> {
        let src = hil_config::read_source(path)?;
        let mut spec: GraphSpec = hil_config::parse_ron(&src, path)?;
        o.apply(&mut spec);
        check::resolve(path, &folder(path), &src, spec)
    }

    /// Loads the effective graph a supervisor wrote for its children
    /// ([`Graph::effective_source`]), resolving relative paths against `dir`, the folder of
    /// the original graph file.
    pub fn load_effective(path: &Path, dir: &Path) -> Result<Graph, ParamError> {
        let src = hil_config::read_source(path)?;
        let spec: GraphSpec = hil_config::parse_ron(&src, path)?;
        let mut g = check::resolve(path, dir, &src, spec)?;
        g.warnings.clear();
        Ok(g)
    }

    /// The graph as run (overrides applied), as RON: what the supervisor hands its children,
    /// so that every process works from the same graph.
    pub fn effective_source(&self) -> String {
        ron::ser::to_string_pretty(&self.spec, ron::ser::PrettyConfig::default())
            .expect("a graph spec serialises")
    }

    /// Cycle period T, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.spec.rate_hz).round() as u64
    }

    /// Cycle period T, s.
    pub fn period(&self) -> f64 {
        self.period_ns() as f64 * 1e-9
    }

    /// Deadline D after the cycle start, ns.
    pub fn deadline_ns(&self) -> u64 {
        match self.spec.deadline {
            Some(d) => (d * 1e9).round() as u64,
            None => self.period_ns(),
        }
    }

    /// Run length in cycles (`None`: until stopped).
    pub fn cycles(&self) -> Option<u64> {
        self.spec.cycles.or_else(|| {
            self.spec
                .duration
                .map(|d| (d * self.spec.rate_hz).round() as u64)
        })
    }

    /// The node called `name`.
    pub fn node(&self, name: &str) -> Option<&NodeInfo> {
        self.nodes.iter().find(|n| n.name == name)
    }

    /// Resolves a path written in the graph file.
    pub fn path(&self, rel: &str) -> PathBuf {
        hil_config::resolve(&self.dir, Path::new(rel))
    }

    /// Applies command-line overrides and checks the result again.
    pub fn with_overrides(mut self, o: &Overrides) -> Result<Graph, ParamError> {
        o.apply(&mut self.spec);
        let src = hil_config::read_source(&self.file)?;
        check::resolve(&self.file, &self.dir, &src, self.spec)
    }
}

fn folder(path: &Path) -> PathBuf {
    path.parent().unwrap_or(Path::new(".")).to_path_buf()
}

/// Command-line overrides of a graph's settings (`hil run` options).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--mode`.
    pub mode: Option<Mode>,
    /// `--rate-hz`.
    pub rate_hz: Option<f64>,
    /// `--cycles`.
    pub cycles: Option<u64>,
    /// `--duration`, s.
    pub duration: Option<f64>,
}

impl Overrides {
    /// Writes the overrides into a graph spec.
    pub fn apply(&self, spec: &mut GraphSpec) {
        if let Some(m) = self.mode {
            spec.mode = m;
        }
        if let Some(r) = self.rate_hz {
            spec.rate_hz = r;
        }
        if self.cycles.is_some() || self.duration.is_some() {
            spec.cycles = self.cycles;
            spec.duration = self.duration;
        }
    }
}
