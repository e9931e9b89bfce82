//! The wiring of a graph: each connection from an output to an input, with the signal map
//! the consumer reads through, and the check that every loop has a one-cycle delay.

use super::spec::GraphSpec;
use super::{NodeInfo, Source};
use hil_config::{Locator, ParamError};

/// "`node.a`, `node.b`", or "none".
fn port_list<'a>(node: &str, ports: impl Iterator<Item = &'a String>) -> String {
    let list: Vec<_> = ports.map(|p| format!("`{node}.{p}`")).collect();
    if list.is_empty() {
        "none".into()
    } else {
        list.join(", ")
    }
}

/// `"node.port"` → `("node", "port")`.
pub(super) fn split_port(s: &str) -> Option<(&str, &str)> {
    let (n, p) = s.split_once('.')?;
    (!n.is_empty() && !p.is_empty() && !p.contains('.')).then_some((n, p))
}

/// Resolves the connections of `spec` into the nodes' input sources and output consumers.
pub(super) fn connect(
    loc: &Locator,
    spec: &GraphSpec,
    nodes: &mut [NodeInfo],
) -> Result<(), ParamError> {
    let node_names: Vec<String> = nodes.iter().map(|n| n.name.clone()).collect();
    let find = |n: &str| node_names.iter().position(|x| x == n);
    let names = || {
        node_names
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut seen = std::collections::HashMap::<String, usize>::new();
    let mut nth = |s: &str| {
        let e = seen.entry(s.to_string()).or_insert(0);
        *e += 1;
        *e - 1
    };
    for c in &spec.connections {
        let nf = nth(&c.from);
        let nt = nth(&c.to);
        let (pn, pp) = split_port(&c.from).ok_or_else(|| {
            loc.at_literal(
                "connections",
                &c.from,
                nf,
                format!("`from: {:?}` must name an output as \"node.port\"", c.from),
            )
        })?;
        let (cn, cp) = split_port(&c.to).ok_or_else(|| {
            loc.at_literal(
                "connections",
                &c.to,
                nt,
                format!("`to: {:?}` must name an input as \"node.port\"", c.to),
            )
        })?;
        let pi = find(pn).ok_or_else(|| {
            loc.at_literal(
                "connections",
                &c.from,
                nf,
                format!("no node `{pn}` in this graph; nodes are {}", names()),
            )
        })?;
        let ci = find(cn).ok_or_else(|| {
            loc.at_literal(
                "connections",
                &c.to,
                nt,
                format!("no node `{cn}` in this graph; nodes are {}", names()),
            )
        })?;
        let out = nodes[pi]
            .outputs
            .iter()
            .position(|o| o.name == pp)
            .ok_or_else(|| {
                let valid = port_list(pn, nodes[pi].outputs.iter().map(|o| &o.name));
                loc.at_literal(
                    "connections",
                    &c.from,
                    nf,
                    format!(
                        "node `{pn}` ({}) has no output `{pp}`; its outputs are {valid}",
                        nodes[pi].kind,
                    ),
                )
            })?;
        let inp = nodes[ci]
            .inputs
            .iter()
            .position(|i| i.name == cp)
            .ok_or_else(|| {
                let valid = port_list(cn, nodes[ci].inputs.iter().map(|i| &i.name));
                loc.at_literal(
                    "connections",
                    &c.to,
                    nt,
                    format!(
                        "node `{cn}` ({}) has no input `{cp}`; its inputs are {valid}",
                        nodes[ci].kind,
                    ),
                )
            })?;
        if c.delay > 1 {
            return Err(loc.at_literal(
                "connections",
                &c.to,
                nt,
                format!("`delay` must be 0 or 1 cycle, got {}", c.delay),
            ));
        }
        if nodes[ci].inputs[inp].source.is_some() {
            return Err(loc.at_literal(
                "connections",
                &c.to,
                nt,
                format!(
                    "input `{}` is connected twice; an input takes exactly one producer",
                    c.to
                ),
            ));
        }
        let produced = &nodes[pi].outputs[out].signals;
        let mut map = Vec::new();
        for s in &nodes[ci].inputs[inp].signals {
            match produced.iter().position(|p| p == s) {
                Some(k) => map.push(k),
                None => {
                    return Err(loc.at_literal(
                        "connections",
                        &c.to,
                        nt,
                        format!(
                            "input `{}` needs signal `{s}` but output `{}` carries only {}",
                            c.to,
                            c.from,
                            produced
                                .iter()
                                .map(|p| format!("`{p}`"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
            }
        }
        nodes[ci].inputs[inp].source = Some(Source {
            node: pi,
            port: pp.to_string(),
            delay: c.delay,
            map,
        });
        nodes[pi].outputs[out].consumers.push(ci);
    }
    check_loops(loc, spec, nodes)
}

/// A loop through nodes without a one-cycle delay cannot be scheduled.
fn check_loops(loc: &Locator, spec: &GraphSpec, nodes: &[NodeInfo]) -> Result<(), ParamError> {
    // Edge p → c when c needs p's frame of the same cycle and p computes it from its inputs.
    let n = nodes.len();
    let mut adj = vec![Vec::new(); n];
    for c in nodes {
        for i in &c.inputs {
            if let Some(s) = &i.source {
                let sampled = nodes[s.node]
                    .outputs
                    .iter()
                    .any(|o| o.name == s.port && o.sampled);
                if s.delay == 0 && !sampled {
                    adj[s.node].push(c.index);
                }
            }
        }
    }
    // Depth-first search for a back edge.
    fn dfs(
        v: usize,
        adj: &[Vec<usize>],
        state: &mut [u8],
        stack: &mut Vec<usize>,
    ) -> Option<Vec<usize>> {
        state[v] = 1;
        stack.push(v);
        for &w in &adj[v] {
            if state[w] == 1 {
                let from = stack.iter().position(|&x| x == w).unwrap_or(0);
                return Some(stack[from..].to_vec());
            }
            if state[w] == 0
                && let Some(cyc) = dfs(w, adj, state, stack)
            {
                return Some(cyc);
            }
        }
        stack.pop();
        state[v] = 2;
        None
    }
    let mut state = vec![0u8; n];
    for v in 0..n {
        if state[v] == 0
            && let Some(cyc) = dfs(v, &adj, &mut state, &mut Vec::new())
        {
            let names: Vec<_> = cyc.iter().map(|&i| nodes[i].name.as_str()).collect();
            // Point at the connection that closes the loop.
            let last = nodes[*cyc.last().unwrap_or(&0)].name.as_str();
            let first = nodes[cyc[0]].name.as_str();
            let conn = spec.connections.iter().find(|c| {
                c.from.starts_with(&format!("{last}.")) && c.to.starts_with(&format!("{first}."))
            });
            let msg = format!(
                "the connections form a loop without delay ({} → {}); add `delay: 1` to one connection of the loop",
                names.join(" → "),
                first
            );
            return Err(match conn {
                Some(c) => loc.at_literal("connections", &c.to, 0, msg),
                None => loc.at_key("connections", msg),
            });
        }
    }
    Ok(())
}
