//! Checks a parsed graph and resolves its wiring. Every error is positioned in the graph
//! file (or in the parameter file it references) and says what would be valid.

use super::spec::{GraphSpec, NodeKind};
use super::{Graph, Input, NodeInfo, Output, Source};
use crate::frame::{MAX_NODES, MAX_SIGNALS};
use hil_config::{ParamError, Validate, line_col, resolve as resolve_path};
use std::path::Path;

/// Positions errors in the graph source.
struct Locator<'a> {
    file: &'a Path,
    src: &'a str,
}

impl Locator<'_> {
    /// Offset of the `n`-th (0-based) occurrence of the quoted literal `"lit"` after the
    /// key `section:`, or of the key itself.
    fn literal(&self, section: &str, lit: &str, n: usize) -> (usize, usize) {
        let start = self.key(section).unwrap_or(0);
        let quoted = format!("\"{lit}\"");
        let mut from = start;
        for i in 0..=n {
            match self.src[from..].find(&quoted) {
                Some(o) if i == n => return line_col(self.src, from + o),
                Some(o) => from += o + quoted.len(),
                None => break,
            }
        }
        line_col(self.src, start)
    }

    /// Offset of the top-level key `name:`.
    fn key(&self, name: &str) -> Option<usize> {
        self.key_after(name, 0)
    }

    /// Offset of the first key `name:` at or after `from`, outside comments.
    fn key_after(&self, name: &str, mut from: usize) -> Option<usize> {
        while let Some(o) = self.src[from..].find(name) {
            let at = from + o;
            let line_start = self.src[..at].rfind('\n').map_or(0, |x| x + 1);
            let in_comment = self.src[line_start..at].contains("//");
            let before_ok = at == 0
                || !self.src[..at]
                    .chars()
                    .next_back()
                    .is_some_and(|c| c.is_alphanumeric() || c == '_');
            let after = self.src[at + name.len()..].trim_start();
            if !in_comment && before_ok && after.starts_with(':') {
                return Some(at);
            }
            from = at + name.len();
        }
        None
    }

    fn at_key(&self, key: &str, msg: String) -> ParamError {
        let (l, c) = self.key(key).map_or((1, 1), |o| line_col(self.src, o));
        ParamError::new(self.file, l, c, msg)
    }

    fn at_literal(&self, section: &str, lit: &str, n: usize, msg: String) -> ParamError {
        let (l, c) = self.literal(section, lit, n);
        ParamError::new(self.file, l, c, msg)
    }
}

fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && name.len() <= 24
}

/// "`node.a`, `node.b`", or "none".
fn port_list<'a>(node: &str, ports: impl Iterator<Item = &'a String>) -> String {
    let list: Vec<_> = ports.map(|p| format!("`{node}.{p}`")).collect();
    if list.is_empty() {
        "none".into()
    } else {
        list.join(", ")
    }
}

fn split_port(s: &str) -> Option<(&str, &str)> {
    let (n, p) = s.split_once('.')?;
    (!n.is_empty() && !p.is_empty() && !p.contains('.')).then_some((n, p))
}

/// Checks `spec` (parsed from `src` at `file`) and resolves it into a [`Graph`].
/// Relative paths in the file resolve against `dir`.
pub(super) fn resolve(
    file: &Path,
    dir: &Path,
    src: &str,
    spec: GraphSpec,
) -> Result<Graph, ParamError> {
    let loc = Locator { file, src };
    let dir = dir.to_path_buf();

    // Timing.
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

    // Nodes.
    let mut warnings = Vec::new();
    if spec.nodes.is_empty() {
        return Err(loc.at_key("nodes", "`nodes` is empty; a graph needs at least one node, e.g. `\"rig\": SimRig(params: \"rig.ron\")`".into()));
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
    let mut nodes: Vec<NodeInfo> = Vec::new();
    for (index, (name, kind)) in spec.nodes.iter().enumerate() {
        if !valid_name(name) {
            return Err(loc.at_literal("nodes", name, 0, format!(
                "node name {name:?} is invalid: use a lowercase letter then up to 23 of a-z 0-9 _"
            )));
        }
        check_kind(&loc, &dir, name, kind, period, &mut warnings)?;
        let inputs = kind
            .inputs()
            .into_iter()
            .map(|p| Input {
                name: p.name,
                signals: p.signals,
                source: None,
            })
            .collect();
        let outputs: Vec<Output> = kind
            .outputs()
            .into_iter()
            .map(|p| Output {
                name: p.name,
                signals: p.signals,
                sampled: p.sampled,
                consumers: vec![],
            })
            .collect();
        for o in &outputs {
            if o.signals.len() > MAX_SIGNALS || o.signals.is_empty() {
                return Err(loc.at_literal("nodes", name, 0, format!(
                    "output `{}` of node `{name}` must have 1 to {MAX_SIGNALS} signals, it has {}", o.name, o.signals.len()
                )));
            }
        }
        nodes.push(NodeInfo {
            name: name.clone(),
            index,
            kind: kind.clone(),
            inputs,
            outputs,
        });
    }
    let node_names: Vec<String> = nodes.iter().map(|n| n.name.clone()).collect();
    let find = |n: &str| node_names.iter().position(|x| x == n);
    let names = || {
        node_names
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };

    // Connections.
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
                        nodes[pi].kind.kind_name(),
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
                        nodes[ci].kind.kind_name(),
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
    check_loops(&loc, &spec, &nodes)?;

    // Recording: every recorder subscribes to the recorded ports and the ports of columns.
    let recorders: Vec<usize> = nodes
        .iter()
        .filter(|n| n.kind.is_recorder())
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
            "`record` lists ports but the graph has no `Recorder` node to write them".into(),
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

    Ok(Graph {
        file: file.to_path_buf(),
        dir,
        spec,
        nodes,
        warnings,
    })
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

/// Checks a node's parameters, including the files it references.
fn check_kind(
    loc: &Locator,
    dir: &Path,
    name: &str,
    kind: &NodeKind,
    dt: f64,
    warnings: &mut Vec<String>,
) -> Result<(), ParamError> {
    let exists = |rel: &str, what: &str| -> Result<std::path::PathBuf, ParamError> {
        let p = resolve_path(dir, Path::new(rel));
        if p.is_file() {
            Ok(p)
        } else {
            Err(loc.at_literal("nodes", rel, 0, format!(
                "{what} {rel:?} of node `{name}` does not exist (looked for {}); give a path relative to the graph file", p.display())))
        }
    };
    match kind {
        NodeKind::SimRig { params } => {
            hil_models::rig::RigParams::load(&exists(params, "rig parameter file")?)?;
        }
        NodeKind::Stimulus { signal } => {
            signal.validate().map_err(|e| {
                loc.at_literal("nodes", name, 0, format!("signal of node `{name}`: {e}"))
            })?;
            signal.build(dir)?;
        }
        NodeKind::LoadModel { rig, load, law } => {
            let rig_path = exists(rig, "rig parameter file")?;
            let rp = hil_models::rig::RigParams::load(&rig_path)?;
            if rp.load_motor.is_none() {
                return Err(loc.at_literal("nodes", rig, 0, format!(
                    "rig file {rig:?} of load model `{name}` has no `load_motor`; a load model needs the emulator motor's parameters")));
            }
            let load_path = exists(load, "load file")?;
            let mut spec = hil_models::load::load_spec_file(&load_path)?;
            spec.rebase(load_path.parent().unwrap_or(Path::new(".")));
            // Stability guard: the law and estimator must give a stable loop on this rig.
            // Errors point at the `law:` key of this node (else at its name).
            let at_law = |msg: String| {
                let node_at = loc.src[loc.key("nodes").unwrap_or(0)..]
                    .find(&format!("\"{name}\""))
                    .map(|o| o + loc.key("nodes").unwrap_or(0));
                match node_at.and_then(|n| loc.key_after("law", n)) {
                    Some(k) => {
                        let (l, c) = line_col(loc.src, k);
                        ParamError::new(loc.file, l, c, msg)
                    }
                    None => loc.at_literal("nodes", name, 0, msg),
                }
            };
            law.validate(dt)
                .map_err(|e| at_law(format!("law of load model `{name}`: {e}")))?;
            let er = hil_models::emulation::EmulatorRig::from_rig(&rp, dt)
                .expect("validated: a load motor has an amplifier");
            let s = hil_models::emulation::stability(law, &spec, &er)
                .map_err(|e| at_law(format!("law of load model `{name}`: {e}")))?;
            let raw_id = law.estimator().is_raw_difference()
                && matches!(law, hil_models::emulation::LawSpec::InverseDynamics { .. });
            if s.stable && raw_id && s.k.abs() >= 1.0 {
                warnings.push(format!(
                    "{}: load model `{name}`: inverse dynamics with raw differencing at k = (J_L − J₂)/(J₁ + J₂) = {:.3}: outside the |k| < 1 rule; with this timing the loop is stable only for −1 < k < 2, so the margin is small",
                    loc.file.display(),
                    s.k
                ));
            }
            if !s.stable {
                let why = if raw_id {
                    format!(
                        "inverse dynamics with raw differencing is stable only for −1 < k < 2 (rule of thumb |k| < 1), k = (J_L − J₂)/(J₁ + J₂); here k = {:.3}",
                        s.k
                    )
                } else {
                    format!(
                        "the closed loop of this law and estimator on the linearised rig diverges (k = (J_L − J₂)/(J₁ + J₂) = {:.3})",
                        s.k
                    )
                };
                return Err(at_law(format!(
                    "law of load model `{name}` is unstable: {why}; use ModelFollowing, a filtered estimator (e.g. `Observer(bandwidth_hz: 40.0)`), or a load closer to the load motor's own inertia"
                )));
            }
        }
        NodeKind::Recorder { .. } => {}
        NodeKind::Exec { program, .. } => {
            if crate::process::find_program(program, dir).is_none() {
                return Err(loc.at_literal("nodes", program, 0, format!(
                    "program {program:?} of node `{name}` was not found relative to the graph file, next to `hil`, in its examples/ folder or on PATH")));
            }
        }
    }
    Ok(())
}
