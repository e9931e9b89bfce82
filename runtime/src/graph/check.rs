//! Checks a parsed graph and resolves it: the settings, every node by its kind, then the
//! wiring ([`super::connect`]) and what to record ([`super::record`]). Every error is
//! positioned in the graph file (or in the parameter file it references) and says what
//! would be valid.

use super::spec::GraphSpec;
use super::{Graph, Input, NodeInfo, Output, folder};
use crate::frame::{MAX_NODES, MAX_PORTS, MAX_SIGNALS};
use crate::kind::{CheckContext, Registry};
use hil_config::{Fragment, Locator, ParamError};
use std::path::Path;

fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && name.len() <= 24
}

/// Checks `spec` (parsed from `src`, the text of the absolute path `file`) and resolves it
/// into a [`Graph`]. Relative paths in the file resolve against its folder.
pub(super) fn resolve(
    file: &Path,
    src: &str,
    spec: GraphSpec,
    device_root: Option<&Path>,
    registry: &Registry,
) -> Result<Graph, ParamError> {
    let loc = Locator::new(file, src);
    let dir = folder(file);
    settings(&loc, &spec)?;
    let mut warnings = Vec::new();
    let device_root =
        device_root.map(|r| std::path::absolute(r).unwrap_or_else(|_| r.to_path_buf()));
    let mut nodes = self::nodes(
        &loc,
        &dir,
        &spec,
        device_root.as_deref(),
        registry,
        &mut warnings,
    )?;
    faults(&loc, &spec)?;
    restarts(&loc, &spec, &nodes)?;
    super::connect::connect(&loc, &spec, &mut nodes)?;
    super::record::record(&loc, &spec, &mut nodes)?;
    Ok(Graph {
        file: file.to_path_buf(),
        dir,
        spec,
        nodes,
        device_root,
        warnings,
    })
}

/// Rate, deadline, length, timeouts, wait strategy, real-time setup.
fn settings(loc: &Locator, spec: &GraphSpec) -> Result<(), ParamError> {
    if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= 100_000.0) {
        return Err(loc.at_key(
            "rate_hz",
            format!(
                "`rate_hz` must be a rate in Hz between 0 and 100000, got {}",
                spec.rate_hz
            ),
        ));
    }
    let period = 1.0 / spec.rate_hz;
    if spec.deadline.is_some() && spec.deadline_fraction.is_some() {
        return Err(loc.at_key(
            "deadline_fraction",
            "give either `deadline` (s) or `deadline_fraction` (of the period), not both",
        ));
    }
    if let Some(f) = spec.deadline_fraction
        && !(f.is_finite() && f > 0.0 && f <= 1.0)
    {
        return Err(loc.at_key(
            "deadline_fraction",
            format!("`deadline_fraction` must be a fraction of the period in (0, 1], got {f}"),
        ));
    }
    if let Some(d) = spec.deadline
        && !(d.is_finite() && d > 0.0 && d <= period * (1.0 + 1e-9))
    {
        return Err(loc.at_key(
            "deadline",
            format!(
                "`deadline` must be in seconds, above 0 and not longer than the period 1/rate_hz = {period} s, got {d}"
            ),
        ));
    }
    if spec.duration.is_some() && spec.cycles.is_some() {
        return Err(loc.at_key(
            "cycles",
            "give either `duration` or `cycles`, not both".to_string(),
        ));
    }
    if let Some(d) = spec.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(loc.at_key(
            "duration",
            format!("`duration` must be a positive number of seconds, got {d}"),
        ));
    }
    // An empty run is no run: at least one cycle.
    if spec.cycles == Some(0) {
        return Err(loc.at_key(
            "cycles",
            "`cycles` must be a whole number of cycles, at least 1, got 0".to_string(),
        ));
    }
    if let Some(d) = spec.duration
        && (d * spec.rate_hz).round() < 1.0
    {
        return Err(loc.at_key(
            "duration",
            format!(
                "`duration` {d} s is no cycle at {} Hz: give at least one period, 1/rate_hz = {period} s",
                spec.rate_hz
            ),
        ));
    }
    for (key, v) in [
        ("startup_timeout", spec.startup_timeout),
        ("watchdog", spec.watchdog),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(loc.at_key(
                key,
                format!("`{key}` must be a positive number of seconds, got {v}"),
            ));
        }
    }
    if let crate::wait::WaitStrategy::Hybrid { spin } = spec.wait
        && !(spin.is_finite() && (0.0..=period).contains(&spin))
    {
        return Err(loc.at_key(
            "wait",
            format!("`Hybrid(spin)` must be between 0 and the period {period} s, got {spin}"),
        ));
    }
    if let Some(rt) = &spec.realtime
        && !(1..=99).contains(&rt.priority)
    {
        return Err(loc.at_key(
            "priority",
            format!(
                "`priority` must be a SCHED_FIFO priority 1 to 99, got {}",
                rt.priority
            ),
        ));
    }

    Ok(())
}

/// Restart policies name nodes of the graph (never a driver: it owns hardware) and
/// sensible numbers.
fn restarts(loc: &Locator, spec: &GraphSpec, nodes: &[NodeInfo]) -> Result<(), ParamError> {
    let check = |p: &super::RestartPolicy, at: &dyn Fn(String) -> ParamError| {
        if let super::RestartPolicy::OnFailure {
            max,
            within,
            backoff,
        } = *p
            && !(max >= 1
                && within.is_finite()
                && within > 0.0
                && backoff.is_finite()
                && (0.0..=60.0).contains(&backoff))
        {
            return Err(at(format!(
                "`OnFailure` needs max ≥ 1, a positive window `within` (s) and a backoff of 0 to 60 s; got max {max}, within {within}, backoff {backoff}"
            )));
        }
        Ok(())
    };
    check(&spec.restart.policy, &|m| loc.at_key("restart", m))?;
    for (name, p) in &spec.restart.nodes {
        let at = |m: String| loc.at_literal("restart", name, 0, m);
        match nodes.iter().find(|n| &n.name == name) {
            None => {
                let names: Vec<_> = nodes.iter().map(|n| format!("`{}`", n.name)).collect();
                return Err(at(format!(
                    "restart policy for no node `{name}`; nodes are {}",
                    names.join(", ")
                )));
            }
            Some(n) if n.is_driver() && *p != super::RestartPolicy::Never => {
                return Err(at(format!(
                    "node `{name}` is a driver: it owns the rig's I/O and is never restarted behind the rig's back; remove its restart policy"
                )));
            }
            _ => {}
        }
        check(p, &at)?;
    }
    Ok(())
}

/// Every injected fault names a node of the graph and a sensible duration.
fn faults(loc: &Locator, spec: &GraphSpec) -> Result<(), ParamError> {
    if spec.faults.len() > 64 {
        return Err(loc.at_key(
            "faults",
            format!("at most 64 faults, got {}", spec.faults.len()),
        ));
    }
    for (n, f) in spec.faults.iter().enumerate() {
        if !spec.nodes.contains_key(&f.node) {
            let names: Vec<_> = spec.nodes.keys().map(|k| format!("`{k}`")).collect();
            return Err(loc.at_literal(
                "faults",
                &f.node,
                spec.faults[..n].iter().filter(|g| g.node == f.node).count(),
                format!(
                    "fault names no node `{}`; nodes are {}",
                    f.node,
                    names.join(", ")
                ),
            ));
        }
        if let super::FaultKind::Sleep(s) = f.fault
            && !(s.is_finite() && s > 0.0 && s <= 60.0)
        {
            return Err(loc.at_key(
                "Sleep",
                format!("`Sleep` must be a number of seconds in (0, 60], got {s}"),
            ));
        }
    }
    Ok(())
}

/// Checks every node with its kind and declares its ports.
fn nodes(
    loc: &Locator,
    dir: &Path,
    spec: &GraphSpec,
    device_root: Option<&Path>,
    registry: &Registry,
    warnings: &mut Vec<String>,
) -> Result<Vec<NodeInfo>, ParamError> {
    if spec.nodes.is_empty() {
        return Err(loc.at_key("nodes", "`nodes` is empty; a graph needs at least one node, e.g. `\"rig\": SimRig(params: \"rig.ron\")`"));
    }
    if spec.nodes.len() > MAX_NODES {
        return Err(loc.at_key(
            "nodes",
            format!(
                "a graph holds at most {MAX_NODES} nodes, this one has {}",
                spec.nodes.len()
            ),
        ));
    }
    let period = 1.0 / spec.rate_hz;
    let nodes_at = loc.key("nodes").unwrap_or(0);
    let mut nodes: Vec<NodeInfo> = Vec::new();
    for (index, (name, entry)) in spec.nodes.iter().enumerate() {
        let name_at = loc
            .literal_in(name, nodes_at, loc.src.len(), 0)
            .unwrap_or(nodes_at);
        if !valid_name(name) {
            return Err(loc.at(name_at, format!(
                "node name {name:?} is invalid: use a lowercase letter then up to 23 of a-z 0-9 _"
            )));
        }
        let fragment = Fragment::new(loc.file, loc.src, &entry.text, name_at);
        let Some(kind) = registry.get(&entry.kind) else {
            let what = if entry.kind.is_empty() {
                "has no kind".to_string()
            } else {
                format!("has the unknown kind `{}`", entry.kind)
            };
            return Err(fragment.error(format!(
                "node `{name}` {what}; write `Kind(...)` with one of the kinds {}",
                registry.names()
            )));
        };
        let mut ctx = CheckContext::new(name, fragment, dir, period, loc, warnings);
        ctx.device_root = device_root;
        let declared = kind.check(&mut ctx)?;
        let too_many = |what: &str, n: usize| {
            fragment.error(format!(
                "node `{name}` has {n} {what} ports; a node holds at most {MAX_PORTS}"
            ))
        };
        if declared.ports.inputs.len() > MAX_PORTS {
            return Err(too_many("input", declared.ports.inputs.len()));
        }
        if declared.ports.outputs.len() > MAX_PORTS {
            return Err(too_many("output", declared.ports.outputs.len()));
        }
        for (dir, ports) in [
            ("input", &declared.ports.inputs),
            ("output", &declared.ports.outputs),
        ] {
            for p in ports {
                let empty_ok = dir == "input";
                if p.signals.len() > MAX_SIGNALS || (p.signals.is_empty() && !empty_ok) {
                    return Err(fragment.error(format!(
                        "{dir} `{}` of node `{name}` must have 1 to {MAX_SIGNALS} signals, it has {}",
                        p.name,
                        p.signals.len()
                    )));
                }
            }
        }
        nodes.push(NodeInfo {
            name: name.clone(),
            index,
            kind: entry.kind.clone(),
            config: entry.text.clone(),
            role: declared.role,
            launch: declared.launch,
            params: declared.params,
            tunables: declared.tunables,
            inputs: declared
                .ports
                .inputs
                .into_iter()
                .map(|p| Input {
                    name: p.name,
                    signals: p.signals,
                    source: None,
                })
                .collect(),
            outputs: declared
                .ports
                .outputs
                .into_iter()
                .map(|p| Output {
                    name: p.name,
                    signals: p.signals,
                    units: p.units,
                    sampled: p.sampled,
                    consumers: vec![],
                })
                .collect(),
        });
    }
    Ok(nodes)
}
