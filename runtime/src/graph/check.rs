//! Checks a parsed graph and resolves it: the settings, every node by its kind, then the
//! wiring ([`super::connect`]) and what to record ([`super::record`]). Every error is
//! positioned in the graph file (or in the parameter file it references) and says what
//! would be valid.

use super::Kinds;
use super::spec::GraphSpec;
use super::{Graph, Input, NodeInfo, Output, folder};
use crate::frame::{MAX_NODES, MAX_PORTS, MAX_SIGNALS};
use crate::types::{CheckContext, LimitSpec};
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
    registry: &dyn Kinds,
) -> Result<Graph, ParamError> {
    let loc = Locator::new(file, src);
    let dir = folder(file);
    settings(&loc, &spec)?;
    let mut warnings = Vec::new();
    let mut defaults = Vec::new();
    let device_root =
        device_root.map(|r| std::path::absolute(r).unwrap_or_else(|_| r.to_path_buf()));
    let mut nodes = self::nodes(
        &loc,
        &dir,
        &spec,
        device_root.as_deref(),
        registry,
        &mut warnings,
        &mut defaults,
    )?;
    faults(&loc, &spec)?;
    pacing(&loc, &spec, &nodes)?;
    let limits = self::limits(&loc, &spec, &nodes, defaults)?;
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
        limits,
    })
}

/// A driver-clocked graph's drivers run hil's node loop, which keeps the driver's clock: a
/// program of the user's as a driver would wait for a tick that only the drivers publish.
fn pacing(loc: &Locator, spec: &GraphSpec, nodes: &[NodeInfo]) -> Result<(), ParamError> {
    if spec.mode != super::spec::Mode::DriverClocked {
        return Ok(());
    }
    match nodes
        .iter()
        .find(|n| n.is_driver() && n.launch != crate::types::Launch::BuiltIn)
    {
        Some(n) => {
            let key = if loc.key("pacing").is_some() {
                "pacing"
            } else {
                "mode"
            };
            Err(loc.at_key(
                key,
                format!(
                    "`DriverClocked` needs drivers of built-in kinds, which keep the cycle's clock, but driver `{}` is a program of its own (`{}`), which waits for the supervisor's tick; use `Realtime`",
                    n.name, n.kind
                ),
            ))
        }
        None => Ok(()),
    }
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
    if let Some(rt) = &spec.realtime {
        // SAFETY: sysconf has no preconditions.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) }.max(1) as usize;
        for (node, cpus) in
            std::iter::once((None, &rt.cpus)).chain(rt.node_cpus.iter().map(|(n, c)| (Some(n), c)))
        {
            if let Some(n) = node
                && !spec.nodes.contains_key(n)
            {
                let names: Vec<&str> = spec.nodes.keys().map(String::as_str).collect();
                return Err(loc.at_key(
                    "node_cpus",
                    format!(
                        "`node_cpus` names no node `{n}` of this graph; its nodes are {}",
                        names.join(", ")
                    ),
                ));
            }
            if let Some(c) = cpus.iter().find(|&&c| c >= online) {
                return Err(loc.at_key(
                    if node.is_some() { "node_cpus" } else { "cpus" },
                    format!(
                        "CPU {c} does not exist: this machine has CPUs 0 to {}",
                        online - 1
                    ),
                ));
            }
        }
    }
    if let Some(p) = spec.realtime.as_ref().and_then(|rt| rt.priority)
        && !(1..=99).contains(&p)
    {
        return Err(loc.at_key(
            "priority",
            format!("`priority` must be a SCHED_FIFO priority 1 to 99, got {p}"),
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
    registry: &dyn Kinds,
    warnings: &mut Vec<String>,
    defaults: &mut Vec<LimitSpec>,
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
        let mut ctx = CheckContext::new(name, fragment, dir, period, loc, warnings);
        ctx.device_root = device_root;
        let Some(declared) = registry.check(&entry.kind, &mut ctx) else {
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
        let declared = declared?;
        defaults.append(&mut ctx.limits);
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

/// The `limits` section: every entry names a driver's signal (`node.port.signal`, an
/// output or an input of the driver) and sensible bounds, and none loosens a default of
/// the driver on the same signal unless it says `override: true`. Returns the limits in
/// force: the graph's, then the defaults not overridden.
fn limits(
    loc: &Locator,
    spec: &GraphSpec,
    nodes: &[NodeInfo],
    defaults: Vec<LimitSpec>,
) -> Result<Vec<LimitSpec>, ParamError> {
    let section = loc.key("limits").unwrap_or(0);
    let list = |v: &mut dyn Iterator<Item = &String>| {
        v.map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")
    };
    for (n, l) in spec.limits.iter().enumerate() {
        let same = spec.limits[..n]
            .iter()
            .filter(|m| m.signal == l.signal)
            .count();
        let at_signal = loc
            .literal_in(&l.signal, section, loc.src.len(), same)
            .unwrap_or(section);
        // The next entry's start bounds the search for this one's keys.
        let end = spec.limits[n + 1..]
            .first()
            .and_then(|m| loc.literal_in(&m.signal, at_signal + 1, loc.src.len(), 0))
            .unwrap_or(loc.src.len());
        let at_key = |k: &str| loc.key_in(k, at_signal, end).unwrap_or(at_signal);
        let err = |offset: usize, m: String| loc.at(offset, m);
        let mut parts = l.signal.splitn(3, '.');
        let (Some(node), Some(port), Some(signal)) = (parts.next(), parts.next(), parts.next())
        else {
            return Err(err(
                at_signal,
                format!(
                    "limit signal {:?} must be `node.port.signal`, e.g. \"rig.sensors.omega1\"",
                    l.signal
                ),
            ));
        };
        let drivers: Vec<&NodeInfo> = nodes.iter().filter(|n| n.is_driver()).collect();
        let Some(info) = drivers.iter().find(|n| n.name == node) else {
            return Err(err(
                at_signal,
                format!(
                    "limit on {:?}: no driver `{node}` in this graph; limits are checked by drivers, which are {}",
                    l.signal,
                    if drivers.is_empty() {
                        "none here".to_string()
                    } else {
                        list(&mut drivers.iter().map(|n| &n.name))
                    }
                ),
            ));
        };
        let signals = info
            .outputs
            .iter()
            .find(|o| o.name == port)
            .map(|o| &o.signals)
            .or_else(|| {
                info.inputs
                    .iter()
                    .find(|i| i.name == port)
                    .map(|i| &i.signals)
            });
        let Some(signals) = signals else {
            return Err(err(
                at_signal,
                format!(
                    "limit on {:?}: driver `{node}` has no port `{port}`; its ports are {}",
                    l.signal,
                    list(
                        &mut info
                            .outputs
                            .iter()
                            .map(|o| &o.name)
                            .chain(info.inputs.iter().map(|i| &i.name))
                    )
                ),
            ));
        };
        if !signals.iter().any(|s| s == signal) {
            return Err(err(
                at_signal,
                format!(
                    "limit on {:?}: port `{node}.{port}` has no signal `{signal}`; its signals are {}",
                    l.signal,
                    list(&mut signals.iter())
                ),
            ));
        }
        if l.min.is_none() && l.max.is_none() && l.abs_max.is_none() {
            return Err(err(
                at_signal,
                format!(
                    "limit on {:?} has no bound; give `min`, `max` or `abs_max` (SI units)",
                    l.signal
                ),
            ));
        }
        for (k, v) in [("min", l.min), ("max", l.max), ("abs_max", l.abs_max)] {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(err(
                    at_key(k),
                    format!(
                        "limit on {:?}: `{k}` must be a finite number, got {v}",
                        l.signal
                    ),
                ));
            }
        }
        if let Some(a) = l.abs_max
            && a <= 0.0
        {
            return Err(err(
                at_key("abs_max"),
                format!(
                    "limit on {:?}: `abs_max` must be above 0, got {a}",
                    l.signal
                ),
            ));
        }
        if let (Some(lo), Some(hi)) = (l.lower(), l.upper())
            && lo >= hi
        {
            return Err(err(
                at_key(if l.min.is_some() { "min" } else { "max" }),
                format!(
                    "limit on {:?}: the lower bound {lo} must be below the upper bound {hi}; no value could be within them",
                    l.signal
                ),
            ));
        }
        if l.for_cycles < 1 {
            return Err(err(
                at_key("for_cycles"),
                format!(
                    "limit on {:?}: `for_cycles` must be at least 1 (consecutive cycles beyond the bounds before it trips), got 0",
                    l.signal
                ),
            ));
        }
        if !l.origin.is_empty() {
            return Err(err(
                at_key("origin"),
                "`origin` is written by the check for a driver's default limits; leave it out"
                    .to_string(),
            ));
        }
        if l.override_defaults {
            continue;
        }
        for d in defaults.iter().filter(|d| d.signal == l.signal) {
            let looser_up = matches!((l.upper(), d.upper()), (Some(g), Some(d)) if g > d);
            let looser_down = matches!((l.lower(), d.lower()), (Some(g), Some(d)) if g < d);
            // Waiting longer is looser unless a bound is tighter (which trips earlier).
            let tighter_up = matches!((l.upper(), d.upper()), (Some(g), Some(d)) if g < d);
            let tighter_down = matches!((l.lower(), d.lower()), (Some(g), Some(d)) if g > d);
            let looser_wait = l.for_cycles > d.for_cycles && !tighter_up && !tighter_down;
            if looser_up || looser_down || looser_wait {
                let key = if looser_wait {
                    "for_cycles"
                } else if looser_up && l.max.is_some() {
                    "max"
                } else if looser_down && l.min.is_some() {
                    "min"
                } else {
                    "abs_max"
                };
                return Err(err(
                    at_key(key),
                    format!(
                        "limit {} for_cycles {} is looser than the default limit {} for_cycles {} of driver `{node}` ({}); tighten it, or write `override: true` to replace the default",
                        l.describe(),
                        l.for_cycles,
                        d.describe(),
                        d.for_cycles,
                        d.origin
                    ),
                ));
            }
        }
    }
    let mut out = spec.limits.clone();
    out.extend(defaults.into_iter().filter(|d| {
        !spec
            .limits
            .iter()
            .any(|l| l.override_defaults && l.signal == d.signal)
    }));
    Ok(out)
}
