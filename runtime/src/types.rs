//! The plain types that the graph data and the plug-in API share: a node's role, how it is
//! launched, what its kind declares (ports, parameters, tunables), the context its check
//! sees, and the limits on a driver's signals. A leaf: it imports nothing of the runtime but
//! [`crate::signals`] (port specs), so that [`crate::graph`] reads and checks a graph file
//! without the plug-in API ([`crate::kind`] re-exports what a kind uses).

use crate::signals::Ports;
use hil_config::{Fragment, Locator, ParamError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a node does in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    /// Owns I/O: samples at the cycle start, actuates by the deadline.
    Driver,
    /// Computes outputs from the inputs of the cycle.
    Compute,
    /// Writes the trace, off the critical path (no deadline, never waited for in realtime).
    Recorder,
}

/// How the supervisor starts a node's process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Launch {
    /// `hil node NAME`: the kind runs inside the `hil` binary.
    BuiltIn,
    /// A program of the user's, with arguments.
    Program {
        /// Absolute path of the executable.
        path: PathBuf,
        /// Command-line arguments.
        args: Vec<String>,
    },
}

/// What a node of some kind is, from its config: role, ports, numeric parameters, launch.
#[derive(Debug, Clone, PartialEq)]
pub struct Declared {
    /// Role in the cycle.
    pub role: Role,
    /// Input and output ports.
    pub ports: Ports,
    /// Numeric parameters the node reads at start-up ([`crate::node::Setup::param`]).
    pub params: BTreeMap<String, f64>,
    /// How to start it.
    pub launch: Launch,
    /// Parameters `hil set` may change while it runs.
    pub tunables: Vec<Tunable>,
}

impl Declared {
    /// A built-in node with `role` and `ports`.
    pub fn new(role: Role, ports: Ports) -> Declared {
        Declared {
            role,
            ports,
            params: BTreeMap::new(),
            launch: Launch::BuiltIn,
            tunables: Vec::new(),
        }
    }
}

/// A parameter of a running node that `hil set` may change at an announced cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tunable {
    /// Name, as in `hil set NODE.NAME VALUE` (a load model: the load spec's own field).
    pub name: String,
    /// Its value at start-up (SI).
    pub value: f64,
    /// Smallest valid value.
    pub min: f64,
    /// Largest valid value.
    pub max: f64,
    /// Unit (SI), or empty.
    pub unit: String,
}

impl Tunable {
    /// `name` at `value` (unit `unit`), valid in `min..=max`.
    pub fn new(name: &str, value: f64, min: f64, max: f64, unit: &str) -> Tunable {
        Tunable {
            name: name.into(),
            value,
            min,
            max,
            unit: unit.into(),
        }
    }

    /// The valid values in words: `0 to 100`, `at least 0`, `any finite number`.
    pub fn range(&self) -> String {
        // Bounds beyond ±1e300 (f64::MAX stands for none: JSON has no infinity).
        match (self.min > -1e300, self.max < 1e300) {
            (true, true) => format!("{} to {}", self.min, self.max),
            (true, false) => format!("at least {}", self.min),
            (false, true) => format!("at most {}", self.max),
            (false, false) => "any finite number".into(),
        }
    }

    /// `name` in [min, max] with its unit, for messages.
    pub fn describe(&self) -> String {
        let range = self.range();
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        };
        format!("`{}` ({range}{unit}, now {})", self.name, self.value)
    }
}

/// What a kind's check sees of its node: the entry in the graph file (to position errors),
/// the folder paths resolve against, the cycle period, and where warnings go.
pub struct CheckContext<'a> {
    /// Node name.
    pub name: &'a str,
    /// The node's entry in the graph file.
    pub entry: Fragment<'a>,
    /// Folder that relative paths in the graph file resolve against.
    pub dir: &'a Path,
    /// Cycle period, s.
    pub period: f64,
    /// Folder that prefixes every device path (`--device-root`), for hardware drivers.
    pub device_root: Option<&'a Path>,
    locator: &'a Locator<'a>,
    warnings: &'a mut Vec<String>,
    /// The kind's default limits on its signals ([`CheckContext::default_limit`]).
    pub(crate) limits: Vec<LimitSpec>,
}

impl<'a> CheckContext<'a> {
    /// A context for node `name` whose entry is `entry`.
    pub(crate) fn new(
        name: &'a str,
        entry: Fragment<'a>,
        dir: &'a Path,
        period: f64,
        locator: &'a Locator<'a>,
        warnings: &'a mut Vec<String>,
    ) -> CheckContext<'a> {
        CheckContext {
            name,
            entry,
            dir,
            period,
            device_root: None,
            locator,
            warnings,
            limits: Vec::new(),
        }
    }

    fn end(&self) -> usize {
        self.entry.offset + self.entry.text.len()
    }

    /// An error at the node's entry.
    pub fn error(&self, msg: impl Into<String>) -> ParamError {
        self.entry.error(msg)
    }

    /// An error at the first string `"lit"` of the node's entry (else at the entry).
    pub fn at_literal(&self, lit: &str, msg: impl Into<String>) -> ParamError {
        match self
            .locator
            .literal_in(lit, self.entry.offset, self.end(), 0)
        {
            Some(o) => self.locator.at(o, msg),
            None => self.error(msg),
        }
    }

    /// An error at the key `key:` of the node's entry (else at the entry).
    pub fn at_key(&self, key: &str, msg: impl Into<String>) -> ParamError {
        match self.locator.key_in(key, self.entry.offset, self.end()) {
            Some(o) => self.locator.at(o, msg),
            None => self.error(msg),
        }
    }

    /// A path written in the graph file, resolved against its folder.
    pub fn path(&self, rel: &str) -> PathBuf {
        hil_config::resolve(self.dir, Path::new(rel))
    }

    /// The file `rel` (`what` it is, for the message) must exist; an error at its literal.
    pub fn file(&self, rel: &str, what: &str) -> Result<PathBuf, ParamError> {
        let p = self.path(rel);
        if p.is_file() {
            Ok(p)
        } else {
            Err(self.at_literal(
                rel,
                format!(
                    "{what} {rel:?} of node `{}` does not exist (looked for {}); give a path relative to the graph file",
                    self.name,
                    p.display()
                ),
            ))
        }
    }

    /// A default limit of a driver on its own signal `port.signal` (`limit.signal` is that
    /// part; the node's name is put in front), with what it is in `limit.origin` (e.g.
    /// "90 % of supply/Ke of the actuator"). A graph may tighten it, or replace it with
    /// `override: true`; see [`crate::limits`].
    pub fn default_limit(&mut self, mut limit: LimitSpec) {
        limit.signal = format!("{}.{}", self.name, limit.signal);
        self.limits.push(limit);
    }

    /// A warning for `hil check` and `hil run` to print (valid, but worth a look).
    pub fn warn(&mut self, msg: impl Into<String>) {
        let (l, c) = self.entry.position();
        self.warnings.push(format!(
            "{}:{l}:{c}: node `{}`: {}",
            self.entry.file.display(),
            self.name,
            msg.into()
        ));
    }
}

/// What a tripped limit does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum LimitAction {
    /// Logged and flagged; the run goes on.
    Warn,
    /// The emulated load's command is forced to zero until the run ends.
    Passive,
    /// Every output to the safe state; the run ends with exit 1.
    #[default]
    SafeStop,
}

/// One entry of a graph's `limits` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitSpec {
    /// The signal, `node.port.signal` (a driver's output or input).
    pub signal: String,
    /// Lower bound (SI units of the signal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Upper bound (SI units of the signal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// Bound on the magnitude (SI units of the signal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abs_max: Option<f64>,
    /// Consecutive cycles beyond a bound before the limit trips (≥ 1).
    #[serde(default = "one")]
    pub for_cycles: u32,
    /// What a trip does.
    #[serde(default)]
    pub action: LimitAction,
    /// Replaces the driver's default limits on this signal, even with looser bounds.
    #[serde(default, rename = "override")]
    pub override_defaults: bool,
    /// Where the limit comes from: empty for the graph's own, else what the default is
    /// (written by the check, not by hand).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub origin: String,
}

fn one() -> u32 {
    1
}

impl LimitSpec {
    /// A limit on `signal` with the default `for_cycles` (1) and action (`SafeStop`).
    pub fn new(signal: impl Into<String>) -> LimitSpec {
        LimitSpec {
            signal: signal.into(),
            min: None,
            max: None,
            abs_max: None,
            for_cycles: 1,
            action: LimitAction::SafeStop,
            override_defaults: false,
            origin: String::new(),
        }
    }

    /// Whether `v` is beyond a bound (NaN always is).
    pub fn beyond(&self, v: f64) -> bool {
        v.is_nan()
            || self.min.is_some_and(|m| v < m)
            || self.max.is_some_and(|m| v > m)
            || self.abs_max.is_some_and(|m| v.abs() > m)
    }

    /// The highest value within the bounds, if bounded above.
    pub fn upper(&self) -> Option<f64> {
        match (self.max, self.abs_max) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The lowest value within the bounds, if bounded below.
    pub fn lower(&self) -> Option<f64> {
        match (self.min, self.abs_max.map(|m| -m)) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// The bounds as written, e.g. `max 300` or `min -1, abs_max 2`.
    pub fn bounds(&self) -> String {
        let mut v = Vec::new();
        for (k, b) in [
            ("min", self.min),
            ("max", self.max),
            ("abs_max", self.abs_max),
        ] {
            if let Some(b) = b {
                v.push(format!("{k} {b}"));
            }
        }
        v.join(", ")
    }

    /// The limit in a message: `` `rig.sensors.omega1` max 300 ``.
    pub fn describe(&self) -> String {
        format!("`{}` {}", self.signal, self.bounds())
    }
}
