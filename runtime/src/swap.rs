//! `hil swap`, the client's part: builds the node's new entry from what the user gives
//! (`--spec`, `--law`, `--exec`), checks it with the node's kind exactly as `hil check`
//! would, and makes sure it keeps the node's ports — all before the running instance is
//! asked anything, so that an invalid spec starts nothing and touches nothing.

use crate::control::SwapRequest;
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
    let dir = crate::instance::dir_of(instance);
    for info in graph.nodes.iter_mut() {
        // The first entry of a node is its active generation (a shadow one follows it).
        let Some(now) = status.nodes.iter().find(|n| n.name == info.name) else {
            continue;
        };
        let own = dir.join(format!("node.{}.{}.ron", info.name, now.generation));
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
    let info = graph.node(node).ok_or_else(|| {
        let names: Vec<_> = graph
            .nodes
            .iter()
            .map(|n| format!("`{}`", n.name))
            .collect();
        Refused::Input(format!(
            "the running graph has no node `{node}`; its nodes are {}",
            names.join(", ")
        ))
    })?;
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
    let spec = match (&with.spec, &with.exec) {
        (Some(s), _) => s.display().to_string(),
        (None, Some(cmd)) => cmd.join(" "),
        (None, None) => with.law.clone().unwrap_or_default(),
    };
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
