//! What the recorder writes: every recorder subscribes to the recorded ports and to the
//! ports of the named columns.

use super::connect::split_port;
use super::spec::GraphSpec;
use super::{Input, NodeInfo, Source};
use hil_config::{Locator, ParamError};

/// Adds the recorded ports as inputs of every recorder node.
pub(super) fn record(
    loc: &Locator,
    spec: &GraphSpec,
    nodes: &mut [NodeInfo],
) -> Result<(), ParamError> {
    let node_names: Vec<String> = nodes.iter().map(|n| n.name.clone()).collect();
    let find = |n: &str| node_names.iter().position(|x| x == n);
    let recorders: Vec<usize> = nodes
        .iter()
        .filter(|n| n.is_recorder())
        .map(|n| n.index)
        .collect();
    let mut recorded: Vec<(String, usize)> = Vec::new(); // ("node.port", nth occurrence)
    let mut counts = std::collections::HashMap::<String, usize>::new();
    for p in &spec.record.ports {
        let n = counts.entry(p.clone()).or_insert(0);
        recorded.push((p.clone(), *n));
        *n += 1;
    }
    for (alias, target) in &spec.record.columns {
        let (port, signal) =
            target.rsplit_once('.').ok_or_else(|| {
                loc.at_literal("columns", target, 0, format!(
            "column `{alias}` must name a signal as \"node.port.signal\", got {target:?}"))
            })?;
        let (n, p) =
            split_port(port).ok_or_else(|| {
                loc.at_literal("columns", target, 0, format!(
            "column `{alias}` must name a signal as \"node.port.signal\", got {target:?}"))
            })?;
        let ok = find(n)
            .and_then(|i| nodes[i].outputs.iter().find(|o| o.name == p))
            .map(|o| o.signals.iter().any(|s| s == signal));
        match ok {
            Some(true) => {}
            Some(false) | None => return Err(loc.at_literal("columns", target, 0, format!(
                "column `{alias}` refers to {target:?}, which is not a signal of any output; write \"node.port.signal\" with an existing output"))),
        }
        if !recorded.iter().any(|(r, _)| r == port) {
            recorded.push((port.to_string(), usize::MAX));
        }
    }
    if !recorded.is_empty() && recorders.is_empty() {
        return Err(loc.at_key(
            "record",
            "`record` lists ports but the graph has no `Recorder` node to write them",
        ));
    }
    for (port, n) in &recorded {
        let n = if *n == usize::MAX { 0 } else { *n };
        let bad = || {
            loc.at_literal("ports", port, n, format!(
            "recorded port {port:?} is not an output of this graph; write \"node.port\" of an existing output"))
        };
        let (pn, pp) = split_port(port).ok_or_else(bad)?;
        let pi = find(pn).ok_or_else(bad)?;
        let out = nodes[pi]
            .outputs
            .iter()
            .position(|o| o.name == pp)
            .ok_or_else(bad)?;
        for &r in &recorders {
            if nodes[r].inputs.iter().any(|i| &i.name == port) {
                continue;
            }
            let signals = nodes[pi].outputs[out].signals.clone();
            let map = (0..signals.len()).collect();
            nodes[r].inputs.push(Input {
                name: port.clone(),
                signals,
                source: Some(Source {
                    node: pi,
                    port: pp.to_string(),
                    delay: 0,
                    map,
                }),
            });
            nodes[pi].outputs[out].consumers.push(r);
        }
    }

    Ok(())
}
