//! Node kinds as plug-ins. The runtime knows only what is generic — [`crate::exec`] (a user
//! program) and [`crate::recorder`] — and the `hil` binary registers the domain kinds
//! (the simulated rig, the stimulus, the load model, ...) in a [`Registry`]. A kind is one
//! [`BuiltIn`] impl: its config type (the RON written after the kind's name in a graph
//! file), its ports, its check, and the [`Node`] it runs. Adding a kind is one new file and
//! one `.with::<MyKind>()` line.

use crate::graph::NodeInfo;
use crate::node::{Node, Setup};
use crate::node_loop::{NodeEnv, run_with};
use crate::signals::Ports;
use hil_config::{Fragment, Locator, ParamError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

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
    /// Numeric parameters the node reads at start-up ([`Setup::param`]).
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

/// What `hil swap` asks of a node's config: a new spec file (a load model's load), a new
/// law, or a new program (an `Exec` node).
#[derive(Debug, Clone, Default)]
pub struct SwapWith {
    /// The new spec file, absolute.
    pub spec: Option<PathBuf>,
    /// The new law, RON.
    pub law: Option<String>,
    /// The new program and its arguments.
    pub exec: Option<Vec<String>>,
}

/// A node kind as the registry holds it. Most kinds implement [`BuiltIn`] instead, which
/// gives this trait for free; the recorder and `Exec` implement it directly.
pub trait Kind: Send + Sync {
    /// Name in graph files, e.g. `SimRig`.
    fn name(&self) -> &'static str;
    /// Checks a node's config (everything a run would trip over: files, ranges, stability)
    /// and declares its ports. Errors are positioned in the graph file.
    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError>;
    /// Runs the node's process (in `hil node`) until the supervisor stops it.
    fn run(&self, env: &NodeEnv, stop: Arc<AtomicBool>) -> anyhow::Result<()>;
    /// Builds the node to run inside another process (the in-process lockstep executor);
    /// `None` for kinds that only run as their own process.
    fn build_node(&self, _setup: &Setup) -> Option<anyhow::Result<Box<dyn Node>>> {
        None
    }
    /// The node's entry after `hil swap` with `with` (RON), or why it cannot be.
    fn swap(&self, _entry: &str, _with: &SwapWith) -> Result<String, String> {
        Err(not_swappable(self.name()))
    }
    /// Checks `hil set NODE.name value` beyond the tunable's range (e.g. that the emulation
    /// stays stable): `Ok` or why not. The range was checked before.
    fn check_set(&self, _ctx: &mut CheckContext, _name: &str, _value: f64) -> Result<(), String> {
        Ok(())
    }
    /// The checked entry `entry` (RON) with what its node reads from files at start-up
    /// taken in (a load model's load spec), so that a process started from it later (a
    /// restart) runs what was checked whatever happens to the files meanwhile; `dir`
    /// resolves relative paths. Default: the entry as it is.
    fn freeze(&self, entry: &str, _dir: &Path) -> Result<String, String> {
        Ok(entry.to_string())
    }
}

/// A node kind with a typed config and a [`Node`]: the way to add one.
pub trait BuiltIn: Send + Sync + 'static {
    /// Name in graph files, e.g. `SimRig`.
    const NAME: &'static str;
    /// The config as written in the graph file, e.g. `SimRig(params: "rig.ron")`; a serde
    /// struct with `#[serde(rename = "SimRig", deny_unknown_fields)]`.
    type Config: DeserializeOwned + Serialize;
    /// The node it runs.
    type Node: Node;
    /// Role and ports of a node with `config`.
    fn declare(config: &Self::Config) -> Declared;
    /// Checks the config beyond its syntax (files, ranges); errors positioned with `ctx`.
    fn check(_config: &Self::Config, _ctx: &mut CheckContext) -> Result<(), ParamError> {
        Ok(())
    }
    /// Builds the node in its process; `setup` resolves port handles.
    fn build(config: Self::Config, setup: &Setup) -> anyhow::Result<Self::Node>;
    /// The parameters `hil set` may change, with their start-up values (default: none);
    /// `dir` resolves the config's relative paths.
    fn tunables(_config: &Self::Config, _dir: &Path) -> Vec<Tunable> {
        Vec::new()
    }
    /// Checks a new value of a tunable beyond its range (default: the range is enough).
    fn check_set(
        _config: &Self::Config,
        _ctx: &mut CheckContext,
        _name: &str,
        _value: f64,
    ) -> Result<(), String> {
        Ok(())
    }
    /// The config with what the node reads from files at start-up taken in ([`Kind::freeze`]),
    /// `dir` resolving relative paths; `None` (the default): nothing to take in.
    fn freeze(_config: &Self::Config, _dir: &Path) -> Option<Result<Self::Config, String>> {
        None
    }
    /// The config after `hil swap` with `with`, or why it cannot be (default: the kind is
    /// not swappable).
    fn swap(_config: Self::Config, _with: &SwapWith) -> Result<Self::Config, String> {
        Err(not_swappable(Self::NAME))
    }
}

struct Typed<K>(PhantomData<fn() -> K>);

impl<K: BuiltIn> Kind for Typed<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError> {
        let config: K::Config = ctx.entry.parse()?;
        K::check(&config, ctx)?;
        let mut d = K::declare(&config);
        d.tunables = K::tunables(&config, ctx.dir);
        Ok(d)
    }

    fn check_set(&self, ctx: &mut CheckContext, name: &str, value: f64) -> Result<(), String> {
        let config: K::Config = ctx.entry.parse().map_err(|e| e.to_string())?;
        K::check_set(&config, ctx, name, value)
    }

    fn run(&self, env: &NodeEnv, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
        let config: K::Config = config_of(env.info())?;
        run_with(env, stop, |setup| K::build(config, setup))
    }

    fn build_node(&self, setup: &Setup) -> Option<anyhow::Result<Box<dyn Node>>> {
        Some(
            config_of::<K::Config>(setup.node)
                .and_then(|c| K::build(c, setup))
                .map(|n| Box::new(n) as Box<dyn Node>),
        )
    }

    fn freeze(&self, entry: &str, dir: &Path) -> Result<String, String> {
        let config: K::Config = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| format!("the node's entry is unreadable: {e}"))?;
        match K::freeze(&config, dir) {
            None => Ok(entry.to_string()),
            Some(frozen) => ron::ser::to_string_pretty(
                &frozen?,
                ron::ser::PrettyConfig::new().struct_names(true),
            )
            .map_err(|e| format!("cannot write the entry: {e}")),
        }
    }

    fn swap(&self, entry: &str, with: &SwapWith) -> Result<String, String> {
        let config: K::Config = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| format!("the node's entry is unreadable: {e}"))?;
        let new = K::swap(config, with)?;
        ron::ser::to_string_pretty(&new, ron::ser::PrettyConfig::new().struct_names(true))
            .map_err(|e| format!("cannot write the new entry: {e}"))
    }
}

/// What a kind that cannot be swapped says when asked ([`Kind::swap`]'s default).
pub fn not_swappable(kind: &str) -> String {
    format!("nodes of kind `{kind}` cannot be swapped")
}

/// Checks `hil set` of `name` to `value` on node `info` of `graph`: the tunable exists, the
/// value is in its range, and the kind accepts it; else why not, with the valid ones.
pub fn check_set(
    registry: &Registry,
    graph: &crate::graph::Graph,
    info: &NodeInfo,
    name: &str,
    value: f64,
) -> Result<usize, String> {
    let node = &info.name;
    if info.tunables.is_empty() {
        return Err(format!(
            "node `{node}` ({}) has no parameter that can be set while it runs",
            info.kind
        ));
    }
    let list = || {
        info.tunables
            .iter()
            .map(|t| t.describe())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let Some(i) = info.tunables.iter().position(|t| t.name == name) else {
        return Err(format!(
            "node `{node}` has no parameter `{name}`; its parameters are {}",
            list()
        ));
    };
    let t = &info.tunables[i];
    if !(value.is_finite() && value >= t.min && value <= t.max) {
        return Err(format!(
            "{value} is not a valid value of {node}.{}",
            t.describe()
        ));
    }
    let kind = registry
        .get(&info.kind)
        .ok_or_else(|| format!("node `{node}` has the unknown kind `{}`", info.kind))?;
    let what = PathBuf::from(format!("<hil set {node}.{name}>"));
    let locator = Locator::new(&what, &info.config);
    let fragment = Fragment::new(&what, &info.config, &info.config, 0);
    let mut warnings = Vec::new();
    let mut ctx = CheckContext::new(
        node,
        fragment,
        &graph.dir,
        graph.period(),
        &locator,
        &mut warnings,
    );
    ctx.device_root = graph.device_root.as_deref();
    kind.check_set(&mut ctx, name, value)
        .map_err(|e| format!("{node}.{name} = {value} is refused: {e}"))?;
    Ok(i)
}

/// Checks the entry `text` of node `name` on its own (a swap's new entry): relative paths
/// resolve against `dir`, `period` is the cycle period (s); errors inside the entry are
/// positioned in a pseudo-file named `what`.
pub fn check_entry(
    registry: &Registry,
    name: &str,
    text: &str,
    dir: &Path,
    period: f64,
    what: &Path,
) -> Result<(Declared, Vec<String>), ParamError> {
    let entry = crate::graph::NodeEntry::new(text);
    let locator = Locator::new(what, &entry.text);
    let fragment = Fragment::new(what, &entry.text, &entry.text, 0);
    let kind = registry
        .get(&entry.kind)
        .ok_or_else(|| fragment.error(format!("unknown kind `{}`", entry.kind)))?;
    let mut warnings = Vec::new();
    let mut ctx = CheckContext::new(name, fragment, dir, period, &locator, &mut warnings);
    let d = kind.check(&mut ctx)?;
    Ok((d, warnings))
}

/// Parses a node's config in its process (it was checked by the supervisor).
pub fn config_of<T: DeserializeOwned>(info: &NodeInfo) -> anyhow::Result<T> {
    hil_config::ron_options()
        .from_str(&info.config)
        .map_err(|e| anyhow::anyhow!("node `{}`: config {:?}: {e}", info.name, info.config))
}

/// The node kinds a `hil` binary knows.
pub struct Registry {
    kinds: Vec<Box<dyn Kind>>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Registry({})", self.names())
    }
}

impl Default for Registry {
    fn default() -> Self {
        Registry::new()
    }
}

impl Registry {
    /// The generic kinds: `Exec` and `Recorder`.
    pub fn new() -> Registry {
        Registry { kinds: Vec::new() }
            .with_kind(crate::exec::ExecKind)
            .with_kind(crate::recorder::RecorderKind)
    }

    /// Registers a [`BuiltIn`] kind.
    pub fn with<K: BuiltIn>(self) -> Registry {
        self.with_kind(Typed::<K>(PhantomData))
    }

    /// Registers a kind that implements [`Kind`] itself.
    pub fn with_kind(mut self, kind: impl Kind + 'static) -> Registry {
        self.kinds.retain(|k| k.name() != kind.name());
        self.kinds.push(Box::new(kind));
        self
    }

    /// The kind called `name`.
    pub fn get(&self, name: &str) -> Option<&dyn Kind> {
        self.kinds
            .iter()
            .find(|k| k.name() == name)
            .map(|k| k.as_ref())
    }

    /// Names of the registered kinds, sorted, as "`A`, `B`".
    pub fn names(&self) -> String {
        let mut names: Vec<_> = self
            .kinds
            .iter()
            .map(|k| format!("`{}`", k.name()))
            .collect();
        names.sort();
        names.join(", ")
    }
}
