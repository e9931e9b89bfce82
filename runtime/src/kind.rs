//! Node kinds as plug-ins. The runtime knows only what is generic — [`crate::exec`] (a user
//! program) and [`crate::recorder`] — and the `hil` binary registers the domain kinds
//! (the simulated rig, the stimulus, the load model, ...) in a [`Registry`]. A kind is one
//! [`BuiltIn`] impl: its config type (the RON written after the kind's name in a graph
//! file), its ports, its check, and the [`Node`] it runs. Adding a kind is one new file and
//! one `.with::<MyKind>()` line.
//!
//! This is the plug-in API: it sits above the graph data and the node API and below the
//! node loop ([`crate::node_loop`]), which runs a kind's node, and the supervisor. The
//! registry's constructors, which know the runtime's own kinds and the loop, are in
//! [`crate::registry`].

use crate::graph::{Graph, NodeInfo};
use crate::node::{Node, NodeEnv, Setup};
use hil_config::{Fragment, Locator, ParamError};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

pub use crate::types::{CheckContext, Declared, Launch, Role, Tunable};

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

/// What a kind that cannot be swapped says when asked ([`Kind::swap`]'s default).
pub fn not_swappable(kind: &str) -> String {
    format!("nodes of kind `{kind}` cannot be swapped")
}

/// Checks `hil set` of `name` to `value` on node `info` of `graph`: the tunable exists, the
/// value is in its range, and the kind accepts it; else why not, with the valid ones.
pub fn check_set(
    registry: &Registry,
    graph: &Graph,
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
    in_graph_context(graph, info, &what, |ctx| kind.check_set(ctx, name, value))
        .map_err(|e| format!("{node}.{name} = {value} is refused: {e}"))?;
    Ok(i)
}

/// Runs `f` in the check context of node `info` of the checked `graph` (its folder,
/// period and device root), the entry positioned in a pseudo-file named `what`: a `hil
/// set` checked by the kind, the kit's ports ([`crate::testing`]).
pub(crate) fn in_graph_context<T>(
    graph: &Graph,
    info: &NodeInfo,
    what: &Path,
    f: impl FnOnce(&mut CheckContext) -> T,
) -> T {
    let locator = Locator::new(what, &info.config);
    let fragment = Fragment::new(what, &info.config, &info.config, 0);
    let mut warnings = Vec::new();
    let mut ctx = CheckContext::new(
        &info.name,
        fragment,
        &graph.dir,
        graph.period(),
        &locator,
        &mut warnings,
    );
    ctx.device_root = graph.device_root.as_deref();
    f(&mut ctx)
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

/// The node kinds a `hil` binary knows: [`Registry::new`] (the runtime's own kinds),
/// then [`Registry::with`] for each kind of the binary's (both in [`crate::registry`]).
pub struct Registry {
    kinds: Vec<Box<dyn Kind>>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Registry({})", self.names())
    }
}

impl Registry {
    /// A registry without any kind ([`Registry::new`] has the runtime's own).
    pub(crate) fn empty() -> Registry {
        Registry { kinds: Vec::new() }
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

impl crate::graph::Kinds for Registry {
    fn check(&self, kind: &str, ctx: &mut CheckContext) -> Option<Result<Declared, ParamError>> {
        self.get(kind).map(|k| k.check(ctx))
    }

    fn names(&self) -> String {
        Registry::names(self)
    }
}
