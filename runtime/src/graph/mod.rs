//! Graph files: parsing, checking and resolving into the wiring every process uses.
//!
//! [`Graph::load`] is what `hil check` and `hil run` do: the RON file is parsed (unknown
//! keys, duplicate keys, syntax), every node is checked by its kind from the
//! registry ([`Kinds`]: files, ranges, stability), then the wiring (ports, signal names, loops
//! without a delay, what to record). Every error names `file:line:column` and what would be
//! valid. The supervisor writes the resolved graph for its children
//! ([`Graph::write_resolved`]); they read it back ([`Graph::load_resolved`]) and trust it:
//! no child checks anything again.

mod check;
mod connect;
mod record;
mod spec;

pub use record::{DEFAULT_BUFFER_S, MAX_BUFFER_CYCLES, RecorderConfig};
pub use spec::{
    Connection, DEFAULT_HOLD_CYCLES, DEFAULT_RAMP_CYCLES, Fallback, FallbackPhase, Fault,
    FaultKind, GraphSpec, Mode, NodeEntry, Overrun, OverrunPolicy, RealtimeSetup, Record, Restart,
    RestartPolicy,
};
pub use spec::{MAX_BACKOFF, RestartThen};

use crate::types::{CheckContext, Declared, Launch, LimitSpec, Role, Tunable};
use hil_config::ParamError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The node kinds a graph is checked with, as the graph sees them: by name, each checks its
/// node's entry and declares its ports. The registry of the plug-in API
/// ([`crate::kind::Registry`]) implements it; the graph defines the lookup itself, so that it
/// reads and checks without the plug-in API.
pub trait Kinds {
    /// Checks the node of `ctx` as one of kind `kind` and declares it; `None` when no kind
    /// has that name.
    fn check(&self, kind: &str, ctx: &mut CheckContext) -> Option<Result<Declared, ParamError>>;
    /// The names of the kinds, sorted, as "`A`, `B`" (for messages).
    fn names(&self) -> String;
}

/// Where an input port gets its frames from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Input {
    /// Port name (for the recorder: `node.port` of the recorded port).
    pub name: String,
    /// Signal names the node reads, in order.
    pub signals: Vec<String>,
    /// Producer, or `None` when unconnected (reads zeros).
    pub source: Option<Source>,
}

/// A resolved output port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Output {
    /// Port name.
    pub name: String,
    /// Signal names, in frame order.
    pub signals: Vec<String>,
    /// Unit of each signal (empty when unknown, or for a count or a flag).
    #[serde(default)]
    pub units: Vec<String>,
    /// Published at the cycle start (drivers) rather than after the inputs.
    pub sampled: bool,
    /// Nodes that consume this port (they are woken on publish).
    pub consumers: Vec<usize>,
}

/// One process of the graph, resolved.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NodeInfo {
    /// Name in the graph.
    pub name: String,
    /// Index in [`Graph::nodes`] (alphabetical order of names).
    pub index: usize,
    /// Kind name, e.g. `SimRig`.
    pub kind: String,
    /// The node's entry as written (kind and config), RON.
    pub config: String,
    /// Role in the cycle.
    pub role: Role,
    /// How the supervisor starts it.
    pub launch: Launch,
    /// Numeric parameters the node reads at start-up.
    pub params: BTreeMap<String, f64>,
    /// Parameters `hil set` may change while it runs (values as the run started).
    #[serde(default)]
    pub tunables: Vec<Tunable>,
    /// Input ports.
    pub inputs: Vec<Input>,
    /// Output ports.
    pub outputs: Vec<Output>,
}

impl NodeInfo {
    /// Samples at the cycle start and actuates by the deadline.
    pub fn is_driver(&self) -> bool {
        self.role == Role::Driver
    }
    /// Off the critical path: no deadline, never waited for in realtime.
    pub fn is_recorder(&self) -> bool {
        self.role == Role::Recorder
    }
}

/// A checked graph.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Graph {
    /// The graph file, absolute.
    pub file: PathBuf,
    /// Its folder, absolute: relative paths in the file resolve against it.
    pub dir: PathBuf,
    /// The file as written (after command-line overrides).
    pub spec: GraphSpec,
    /// The processes.
    pub nodes: Vec<NodeInfo>,
    /// Folder that prefixes every device path of hardware drivers (`--device-root`, e.g. a
    /// fake sysfs tree); `None`: the real `/`.
    #[serde(default)]
    pub device_root: Option<PathBuf>,
    /// Warnings of the check (valid, but worth a look); `hil check` and `hil run` print them.
    #[serde(skip)]
    pub warnings: Vec<String>,
    /// The limits in force: the graph's `limits` and the drivers' defaults that no entry
    /// overrides ([`crate::limits`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub limits: Vec<LimitSpec>,
}

impl Graph {
    /// Parses and checks a graph file with the kinds of `registry`.
    pub fn load(path: &Path, registry: &dyn Kinds) -> Result<Graph, ParamError> {
        Graph::load_with(path, &Overrides::default(), registry)
    }

    /// Parses a graph file, applies command-line overrides, and checks the result.
    pub fn load_with(
        path: &Path,
        o: &Overrides,
        registry: &dyn Kinds,
    ) -> Result<Graph, ParamError> {
        let file = absolute(path);
        let src = hil_config::read_source(&file)?;
        let mut spec: GraphSpec = hil_config::parse_ron(&src, &file)?;
        o.apply(&mut spec);
        check::resolve(&file, &src, spec, o.device_root.as_deref(), registry)
    }

    /// Parses and checks the graph text `src` as the file `file` (which need not exist:
    /// relative paths resolve against its folder, errors name it), with overrides `o`;
    /// the test kit's graphs ([`crate::testing`]).
    pub fn from_source(
        file: &Path,
        src: &str,
        o: &Overrides,
        registry: &dyn Kinds,
    ) -> Result<Graph, ParamError> {
        let file = std::path::absolute(file).unwrap_or_else(|_| file.to_path_buf());
        let mut spec: GraphSpec = hil_config::parse_ron(src, &file)?;
        o.apply(&mut spec);
        check::resolve(&file, src, spec, o.device_root.as_deref(), registry)
    }

    /// Applies more command-line overrides and checks the result again.
    pub fn with_overrides(
        mut self,
        o: &Overrides,
        registry: &dyn Kinds,
    ) -> Result<Graph, ParamError> {
        o.apply(&mut self.spec);
        let src = hil_config::read_source(&self.file)?;
        let root = o.device_root.clone().or(self.device_root);
        check::resolve(&self.file, &src, self.spec, root.as_deref(), registry)
    }

    /// Writes the resolved graph for the children of a run.
    pub fn write_resolved(&self, path: &Path) -> std::io::Result<()> {
        let text = ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default())
            .map_err(std::io::Error::other)?;
        std::fs::write(path, text)
    }

    /// Writes the resolved graph as JSON too (`graph.json`), for peers in other languages:
    /// the nodes with their indices, roles, ports, signal names and units, and where each
    /// input comes from.
    pub fn write_json(&self, path: &Path) -> std::io::Result<()> {
        let v = serde_json::json!({
            "file": self.file,
            "rate_hz": self.spec.rate_hz,
            "period_ns": self.period_ns(),
            "deadline_ns": self.deadline_ns(),
            "mode": self.spec.mode.name(),
            "nodes": self.nodes,
        });
        std::fs::write(
            path,
            serde_json::to_string_pretty(&v).map_err(std::io::Error::other)?,
        )
    }

    /// Reads the resolved graph a supervisor wrote ([`Graph::write_resolved`]).
    pub fn load_resolved(path: &Path) -> anyhow::Result<Graph> {
        let src = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read the run's graph {}: {e}", path.display()))?;
        hil_config::ron_options()
            .from_str(&src)
            .map_err(|e| anyhow::anyhow!("the run's graph {} is unreadable: {e}", path.display()))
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
        match (self.spec.deadline, self.spec.deadline_fraction) {
            (Some(d), _) => (d * 1e9).round() as u64,
            (None, Some(f)) => (f * self.period_ns() as f64).round() as u64,
            (None, None) => self.period_ns(),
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
}

/// The graph file as an absolute path whose folder is the one relative paths in it mean:
/// a bare name `g.ron` lives in `.`, and a symbolic link is followed to the real file.
fn absolute(path: &Path) -> PathBuf {
    if path.as_os_str().is_empty() {
        return PathBuf::from(".");
    }
    std::fs::canonicalize(path)
        .or_else(|_| std::path::absolute(path))
        .unwrap_or_else(|_| path.to_path_buf())
}

/// The folder of a graph file (absolute when the file is).
fn folder(file: &Path) -> PathBuf {
    match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A deadline given on the command line: seconds, or a fraction of the period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Deadline {
    /// After the cycle start, s.
    Seconds(f64),
    /// Of the period, (0, 1].
    Fraction(f64),
}

impl std::str::FromStr for Deadline {
    type Err = String;
    /// `80%` (of the period), `0.8ms`, `800us`, `0.0008s` or `0.0008` (s).
    fn from_str(s: &str) -> Result<Deadline, String> {
        let t = s.trim();
        let num = |x: &str| {
            x.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
        };
        let bad = || {
            format!(
                "{s:?} is not a deadline: give a fraction of the period as `80%`, or a time as `0.8ms`, `800us` or `0.0008` (s)"
            )
        };
        let d = if let Some(p) = t.strip_suffix('%') {
            Deadline::Fraction(num(p).ok_or_else(bad)? / 100.0)
        } else if let Some(v) = t.strip_suffix("ms") {
            Deadline::Seconds(num(v).ok_or_else(bad)? * 1e-3)
        } else if let Some(v) = t.strip_suffix("us").or_else(|| t.strip_suffix("µs")) {
            Deadline::Seconds(num(v).ok_or_else(bad)? * 1e-6)
        } else {
            Deadline::Seconds(num(t.strip_suffix('s').unwrap_or(t)).ok_or_else(bad)?)
        };
        Ok(d)
    }
}

/// Command-line overrides of a graph's settings (`hil run` options).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--mode`.
    pub mode: Option<Mode>,
    /// `--rate-hz`.
    pub rate_hz: Option<f64>,
    /// `--deadline`.
    pub deadline: Option<Deadline>,
    /// `--cycles`.
    pub cycles: Option<u64>,
    /// `--duration`, s.
    pub duration: Option<f64>,
    /// `--priority`: SCHED_FIFO priority of every process.
    pub priority: Option<i32>,
    /// `--lock-memory`: every process locks its memory (mlockall) and pre-faults its stack.
    pub lock_memory: bool,
    /// The whole real-time setup (`hil bench`): replaces the graph's.
    pub realtime: Option<RealtimeSetup>,
    /// The wait strategy of every process.
    pub wait: Option<crate::wait::WaitStrategy>,
    /// `--device-root`: the folder hardware drivers find their devices under.
    pub device_root: Option<PathBuf>,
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
        match self.deadline {
            Some(Deadline::Seconds(d)) => {
                spec.deadline = Some(d);
                spec.deadline_fraction = None;
            }
            Some(Deadline::Fraction(f)) => {
                spec.deadline = None;
                spec.deadline_fraction = Some(f);
            }
            None => {}
        }
        if self.cycles.is_some() || self.duration.is_some() {
            spec.cycles = self.cycles;
            spec.duration = self.duration;
        }
        if let Some(w) = self.wait {
            spec.wait = w;
        }
        if let Some(rt) = &self.realtime {
            spec.realtime = Some(rt.clone());
        }
        if let Some(p) = self.priority {
            spec.realtime
                .get_or_insert_with(RealtimeSetup::default)
                .priority = Some(p);
        }
        if self.lock_memory {
            spec.realtime
                .get_or_insert_with(RealtimeSetup::default)
                .lock_memory = true;
        }
    }

    /// The flags in effect, as the user wrote them (for messages).
    pub fn flags(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(r) = self.rate_hz {
            v.push(format!("--rate-hz {r}"));
        }
        if let Some(d) = self.deadline {
            v.push(match d {
                Deadline::Seconds(s) => format!("--deadline {s}s"),
                Deadline::Fraction(f) => format!("--deadline {}%", f * 100.0),
            });
        }
        if self.lock_memory {
            v.push("--lock-memory".into());
        }
        if let Some(p) = self.priority {
            v.push(format!("--priority {p}"));
        }
        v
    }
}
