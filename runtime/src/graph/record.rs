//! What the recorder writes: every recorder subscribes to the recorded ports and to the
//! ports of the named columns.

use super::connect::split_port;
use super::spec::GraphSpec;
use super::{Graph, Input, Mode, NodeInfo, Source};
use hil_config::{Locator, ParamError};
use serde::Deserialize;
use std::collections::HashMap;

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

/// A `Recorder` node as written in a graph file. The `Recorder` kind ([`crate::recorder`])
/// runs it; it is read here because every process of a run sizes the recorded services
/// from it ([`Graph::record_buffers`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(rename = "Recorder", deny_unknown_fields)]
pub struct RecorderConfig {
    /// Trace path, relative to the graph file (overridden by `hil run --trace`); `.mf4`:
    /// ASAM MDF 4, else CSV.
    pub path: String,
    /// How long the recorder may stall in realtime without losing a cycle, s of cycles at
    /// the graph's rate (its input buffers hold that many cycle reports and frames).
    #[serde(default = "default_buffer")]
    pub buffer: f64,
}

/// The recorder's buffer when its entry names none, s.
pub const DEFAULT_BUFFER_S: f64 = 10.0;

/// The most cycles a recorder's buffer may hold (each recorded port costs about 300 bytes
/// of shared memory per cycle buffered).
pub const MAX_BUFFER_CYCLES: f64 = 200_000.0;

fn default_buffer() -> f64 {
    DEFAULT_BUFFER_S
}

impl Graph {
    /// The services the recorders of the graph read, with the number of recorder subscribers
    /// on each, and the cycles each of them buffers (the largest `buffer` of the recorders, at
    /// least 1). Nothing in lockstep: there the supervisor waits for the recorder.
    pub fn record_buffers(&self) -> (HashMap<String, usize>, usize) {
        let graph = self;
        let mut recorded = HashMap::new();
        let mut cycles = 1usize;
        if graph.spec.mode == Mode::Lockstep {
            return (recorded, cycles);
        }
        for n in graph.nodes.iter().filter(|n| n.is_recorder()) {
            let secs = hil_config::ron_options()
                .from_str::<RecorderConfig>(&n.config)
                .map_or(DEFAULT_BUFFER_S, |c| c.buffer);
            cycles = cycles.max(
                (secs * graph.spec.rate_hz)
                    .ceil()
                    .clamp(1.0, MAX_BUFFER_CYCLES) as usize,
            );
            *recorded.entry("cycle".to_string()).or_insert(0) += 1;
            for i in &n.inputs {
                if let Some(s) = &i.source {
                    let rel = format!("port/{}/{}", graph.nodes[s.node].name, s.port);
                    *recorded.entry(rel).or_insert(0) += 1;
                }
            }
        }
        (recorded, cycles)
    }
}
