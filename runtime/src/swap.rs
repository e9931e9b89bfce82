//! `hil swap` and `hil set`, the checks: builds the node's new entry from what the user
//! gives (`--spec`, `--law`, `--exec`), checks it with the node's kind exactly as `hil
//! check` would, and makes sure it keeps the node's ports; checks a new parameter value
//! against its range and the kind (e.g. the stability guard). The client runs them before
//! the running instance is asked anything, so that an invalid spec starts nothing and
//! touches nothing; the supervisor runs the same ones again on every request it gets
//! ([`validate`]), so that a request written straight to `control.sock` is held to them
//! too.

use crate::control::{Request, Status, SwapRequest};
use crate::graph::Graph;
use crate::kind::{Registry, SwapWith, check_entry};
use std::path::{Path, PathBuf};

/// Why a swap was refused before it was sent: bad input (exit 2) or a run that cannot be
/// reached (exit 1).
#[derive(Debug)]
pub enum Refused {
    /// Bad input: a spec, a law or a program that is not valid for the node.
    Input(String),
    /// The instance is not running or its graph is unreadable.
    Run(String),
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refused::Input(m) | Refused::Run(m) => f.write_str(m),
        }
    }
}

/// The resolved graph a running instance works from.
pub fn running_graph(instance: &str) -> Result<Graph, Refused> {
    if !crate::instance::is_running(instance) {
        return Err(Refused::Run(format!(
            "no instance `{instance}` is running (see `hil list`)"
        )));
    }
    Graph::load_resolved(&crate::instance::dir_of(instance).join("graph.ron"))
        .map_err(|e| Refused::Run(format!("{e:#}")))
}

/// The graph of a running `instance` as it runs now: a node whose active generation (in
/// `status`) was started by a swap or a restart has the entry it was started with (the
/// `node.NAME.GEN.ron` the supervisor handed it), with the values `hil set` gave since.
pub fn running_now(instance: &str, status: &crate::control::Status) -> Result<Graph, Refused> {
    let mut graph = running_graph(instance)?;
    for info in graph.nodes.iter_mut() {
        // The first entry of a node is its active generation (a shadow one follows it).
        let Some(now) = status.nodes.iter().find(|n| n.name == info.name) else {
            continue;
        };
        let own = crate::instance::node_file(instance, &info.name, now.generation);
        if now.generation > 1
            && let Ok(text) = std::fs::read_to_string(&own)
        {
            let entry: crate::graph::NodeInfo = ron::from_str(&text)
                .map_err(|e| Refused::Run(format!("{}: {e}", own.display())))?;
            *info = crate::graph::NodeInfo {
                index: info.index,
                ..entry
            };
        }
        if !now.params.is_empty() {
            info.tunables = now.params.clone();
        }
    }
    Ok(graph)
}

/// Builds and checks the swap of `node` in the running `graph`: `spec` is made absolute
/// against the current folder; `warmup` and `blend` are cycles.
pub fn prepare(
    registry: &Registry,
    graph: &Graph,
    node: &str,
    mut with: SwapWith,
    warmup: u64,
    blend: u32,
) -> Result<SwapRequest, Refused> {
    let info = node_of(graph, node).map_err(Refused::Input)?;
    let kind = registry.get(&info.kind).ok_or_else(|| {
        Refused::Input(format!(
            "node `{node}` has the unknown kind `{}`",
            info.kind
        ))
    })?;
    if let Some(s) = &with.spec {
        let abs = std::path::absolute(s).unwrap_or_else(|_| s.clone());
        if !abs.is_file() {
            return Err(Refused::Input(format!(
                "--spec {} does not exist; give the new spec file (e.g. a load file of loads/)",
                s.display()
            )));
        }
        with.spec = Some(abs);
    }
    if let Some(cmd) = &mut with.exec
        && let Some(p) = cmd.first_mut()
        && p.contains('/')
    {
        *p = std::path::absolute(Path::new(p.as_str()))
            .unwrap_or_else(|_| PathBuf::from(p.as_str()))
            .display()
            .to_string();
    }
    let entry = kind
        .swap(&info.config, &with)
        .map_err(|e| Refused::Input(format!("cannot swap node `{node}`: {e}")))?;
    let spec = match (&with.spec, &with.exec) {
        (Some(s), _) => s.display().to_string(),
        (None, Some(cmd)) => cmd.join(" "),
        (None, None) => with.law.clone().unwrap_or_default(),
    };
    check_swap(registry, graph, node, entry, spec, warmup, blend)
}

/// The node `node` of the running `graph`, or why there is none (naming those there are).
fn node_of<'g>(graph: &'g Graph, node: &str) -> Result<&'g crate::graph::NodeInfo, String> {
    graph.node(node).ok_or_else(|| {
        let names: Vec<_> = graph
            .nodes
            .iter()
            .map(|n| format!("`{}`", n.name))
            .collect();
        format!(
            "the running graph has no node `{node}`; its nodes are {}",
            names.join(", ")
        )
    })
}

/// Checks the new entry `entry` (RON) of node `node` of the running `graph`: a node that
/// computes, an entry of the node's own kind that passes the kind's check (files, ranges,
/// the stability guard) and keeps the node's ports and role. The request to send, with
/// what the kind declares (launch, parameters, tunables); `spec` is what the swap log
/// records, `warmup` and `blend` are cycles.
pub fn check_swap(
    registry: &Registry,
    graph: &Graph,
    node: &str,
    entry: String,
    spec: String,
    warmup: u64,
    blend: u32,
) -> Result<SwapRequest, Refused> {
    let info = node_of(graph, node).map_err(Refused::Input)?;
    if info.role != crate::kind::Role::Compute {
        return Err(Refused::Input(format!(
            "node `{node}` is a {:?}: only nodes that compute can be swapped",
            info.role
        )));
    }
    let kind = crate::graph::NodeEntry::new(&entry).kind;
    if kind != info.kind {
        return Err(Refused::Input(format!(
            "the new entry of node `{node}` is of kind `{kind}`; a swap keeps the node's kind `{}`",
            info.kind
        )));
    }
    // A kind that cannot be swapped says so whatever it is asked.
    if let Some(k) = registry.get(&info.kind)
        && let Err(e) = k.swap(&info.config, &SwapWith::default())
        && e == crate::kind::not_swappable(&info.kind)
    {
        return Err(Refused::Input(format!("cannot swap node `{node}`: {e}")));
    }
    let what = PathBuf::from(format!("<hil swap {node}>"));
    let (declared, _warnings) =
        check_entry(registry, node, &entry, &graph.dir, graph.period(), &what)
            .map_err(|e| Refused::Input(e.to_string()))?;
    // The new process takes the old one's place: same ports, same role.
    let inputs = declared.ports.inputs.iter().map(|p| (&p.name, &p.signals));
    let outputs = declared
        .ports
        .outputs
        .iter()
        .map(|p| (&p.name, &p.signals, p.sampled));
    let same = declared.role == info.role
        && inputs.eq(info.inputs.iter().map(|i| (&i.name, &i.signals)))
        && outputs.eq(info
            .outputs
            .iter()
            .map(|o| (&o.name, &o.signals, o.sampled)));
    if !same {
        return Err(Refused::Input(format!(
            "the new spec changes the ports or the role of node `{node}`; a swapped process must take the same inputs and publish the same outputs"
        )));
    }
    Ok(SwapRequest {
        node: node.to_string(),
        config: entry,
        launch: declared.launch,
        params: declared.params,
        spec,
        warmup,
        blend,
        tunables: declared.tunables,
    })
}

/// Checks `hil set NODE.PARAM VALUE` on the running `graph`: the node exists, the
/// parameter is one of its tunables, the value is finite and in its range, and the node's
/// kind accepts it. The parameter's index, or why not (one sentence).
pub fn check_set(
    registry: &Registry,
    graph: &Graph,
    node: &str,
    param: &str,
    value: f64,
) -> Result<usize, String> {
    let info = node_of(graph, node)?;
    crate::kind::check_set(registry, graph, info, param, value)
}

/// The supervisor's check of a request that changes the run (`set`, `swap`), against the
/// graph of `status`'s instance as it runs now: the same checks as `hil set` and `hil
/// swap` ([`check_set`], [`check_swap`]). The request to carry out (a swap with what the
/// node's kind declares for its entry, not what the client said, and the entry frozen
/// with [`crate::kind::Kind::freeze`]), or why it is refused.
pub fn validate(registry: &Registry, status: &Status, request: Request) -> Result<Request, String> {
    let graph = || {
        running_now(&status.instance, status).map_err(|e| match e {
            Refused::Input(m) | Refused::Run(m) => m,
        })
    };
    match request {
        Request::Set(r) => {
            let graph = graph()?;
            let info = node_of(&graph, &r.node)?;
            let name = match info.tunables.get(r.param) {
                Some(t) => t.name.clone(),
                None if info.tunables.is_empty() => String::new(),
                None => {
                    let list: Vec<_> = info.tunables.iter().map(|t| t.describe()).collect();
                    return Err(format!(
                        "node `{}` has no parameter #{}; its parameters are {}",
                        r.node,
                        r.param,
                        list.join(", ")
                    ));
                }
            };
            let index = check_set(registry, &graph, &r.node, &name, r.value)?;
            Ok(Request::Set(crate::control::SetRequest {
                param: index,
                ..r
            }))
        }
        Request::Swap(r) => {
            let graph = graph()?;
            let mut r = check_swap(
                registry, &graph, &r.node, r.config, r.spec, r.warmup, r.blend,
            )
            .map_err(|e| e.to_string())?;
            // The new generation (and any restart of it) runs what was checked now.
            if let Some(kind) = graph.node(&r.node).and_then(|n| registry.get(&n.kind)) {
                r.config = kind
                    .freeze(&r.config, &graph.dir)
                    .map_err(|e| format!("cannot swap node `{}`: {e}", r.node))?;
            }
            Ok(Request::Swap(r))
        }
        other => Ok(other),
    }
}
