//! The in-process lockstep executor (`hil run --mode lockstep --in-process`): every node of
//! a graph of built-in kinds runs in one process, in data-flow order, with no IPC, for
//! simulation studies that want the cycles as fast as the computation allows.
//!
//! It runs the very same node objects as their processes would, in the same order of
//! operations — drivers sample at the cycle start, then every node's cycle in topological
//! order of the graph's connections (an input with `delay: 1` reads the producer's previous
//! cycle), drivers actuate when their commands are in — and the recorder's rows are
//! made by the same [`TraceLayout`], so the trace is byte-identical to the
//! multi-process lockstep run's (a test holds it to that). Not for graphs with `Exec`
//! nodes (they are programs of their own), swaps, parameter changes or injected faults.
//! The drivers' limits are checked as the node loop checks them ([`crate::limits`]); the
//! trips go to stderr, the summary and the trace (`flags.limit`), not to a swap log.

use crate::clock::now_ns;
use crate::error::RunError;
use crate::frame::{CycleReport, Frame, Generations};
use crate::graph::{Graph, Mode};
use crate::kind::Registry;
use crate::limits::{LimitMonitor, Stage, Trip};
use crate::node::{Io, Node, Setup};
use crate::recorder::RecorderConfig;
use crate::summary::Summary;
use crate::trace::TraceLayout;
use crate::trace_file::TraceFile;
use anyhow::{Context, Result};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Carries out the trips of one stage of a driver, as the node loop does: said on stderr
/// (`Warn`, `Passive`), `Passive` latched, the cycle's frames flagged, and a `SafeStop`'s
/// cause kept in `failure`.
fn on_trips(
    t: &[Trip],
    io: &mut Io,
    flags: &mut u32,
    failure: &mut Option<String>,
    trips: &mut Vec<Trip>,
) {
    if t.is_empty() {
        return;
    }
    *flags |= Frame::LIMIT;
    if let Some(cause) = crate::limits::carry_out(t, &mut io.passive) {
        failure.get_or_insert(cause);
    }
    trips.extend_from_slice(t);
}

/// One recorder's file.
struct Recording {
    node: usize,
    layout: TraceLayout,
    file: TraceFile,
    row: Vec<f64>,
}

/// Runs `graph` in lockstep in this process, with the kinds of `registry`; `trace`
/// overrides the recorders' path; `stop` holds the signal that asks to stop (0: none).
pub fn run(
    graph: &Graph,
    registry: &Registry,
    instance: &str,
    trace: Option<&std::path::Path>,
    stop: &AtomicUsize,
) -> Result<Summary, RunError> {
    if graph.spec.mode != Mode::Lockstep {
        return Err(RunError::Unsupported(
            "the in-process executor runs lockstep only; add `--mode lockstep`".into(),
        ));
    }
    if !graph.spec.faults.is_empty() {
        return Err(RunError::Unsupported(
            "the in-process executor injects no faults; run the graph's processes".into(),
        ));
    }
    let n = graph.nodes.len();
    let mut nodes: Vec<Option<Box<dyn Node>>> = Vec::with_capacity(n);
    let mut ios: Vec<Io> = Vec::with_capacity(n);
    let mut recordings: Vec<Recording> = Vec::new();
    for info in &graph.nodes {
        ios.push(Io::for_node(info, graph.period()));
        if info.is_recorder() {
            let config: RecorderConfig = crate::kind::config_of(info).map_err(RunError::node)?;
            let path = trace
                .map(|t| std::path::absolute(t).unwrap_or_else(|_| t.to_path_buf()))
                .unwrap_or_else(|| graph.path(&config.path));
            let layout = TraceLayout::new(graph, info);
            let file = TraceFile::create(&path, &layout, graph, instance, &info.name)
                .map_err(RunError::io)?;
            recordings.push(Recording {
                node: info.index,
                layout,
                file,
                row: Vec::with_capacity(1024),
            });
            nodes.push(None);
            continue;
        }
        let kind = registry.get(&info.kind).ok_or_else(|| {
            RunError::NodeFailed(format!(
                "node `{}` has the unknown kind `{}`",
                info.name, info.kind
            ))
        })?;
        let setup = Setup {
            graph,
            node: info,
            generation: 1,
            instance,
        };
        let node = kind
            .build_node(&setup)
            .ok_or_else(|| {
                RunError::Unsupported(format!(
                    "node `{}` ({}) runs only as a process of its own: run the graph without --in-process",
                    info.name,
                    info.kind
                ))
            })?
            .with_context(|| format!("node `{}` could not start", info.name))
            .map_err(RunError::node)?;
        nodes.push(Some(node));
    }
    for (k, node) in nodes.iter_mut().enumerate() {
        if let Some(node) = node {
            node.safe_state(&mut ios[k]);
        }
    }
    let order = crate::schedule::Schedule::of(graph)?.order;
    let drivers: Vec<usize> = graph
        .nodes
        .iter()
        .filter(|n| n.is_driver())
        .map(|n| n.index)
        .collect();
    // The outputs of the previous cycle, for inputs with `delay: 1`.
    let mut previous: Vec<Vec<[f64; crate::frame::MAX_SIGNALS]>> = graph
        .nodes
        .iter()
        .map(|n| vec![[0.0; crate::frame::MAX_SIGNALS]; n.outputs.len()])
        .collect();
    let generations = Generations::first().resolved(0);
    // The drivers' limits, checked where the node loop checks them.
    let mut monitors: Vec<LimitMonitor> = graph
        .nodes
        .iter()
        .map(|n| {
            if n.is_driver() {
                LimitMonitor::for_node(graph, n)
            } else {
                Ok(LimitMonitor::default())
            }
        })
        .collect::<Result<_>>()
        .map_err(RunError::node)?;
    let mut trips: Vec<Trip> = Vec::new();
    // Per node, this cycle: the frame flags (LIMIT) and whether a SafeStop stopped it.
    let mut flags = vec![0u32; n];
    let mut stopped = vec![false; n];
    let mut failure: Option<String> = None;
    let total = graph.cycles();
    let period = graph.period_ns();
    let t_start = now_ns();
    let mut k = 0u64;
    let bar = crate::progress::Progress::new(total, "cycles");
    let result = (|| -> Result<(), RunError> {
        while total.is_none_or(|t| k < t) && stop.load(Ordering::Relaxed) == 0 {
            for io in ios.iter_mut() {
                io.cycle = k;
                io.t = (k * period) as f64 * 1e-9;
            }
            flags.iter_mut().for_each(|f| *f = 0);
            for &d in &drivers {
                if let Some(node) = &mut nodes[d] {
                    node.sample(&mut ios[d])
                        .with_context(|| format!("node `{}` in cycle {k}", graph.nodes[d].name))
                        .map_err(RunError::node)?;
                    let io = &mut ios[d];
                    let t = monitors[d].check(Stage::Sampled, |p, s| io.outputs[p].values[s], k);
                    on_trips(&t, io, &mut flags[d], &mut failure, &mut trips);
                    if failure.is_some() && !stopped[d] {
                        stopped[d] = true;
                        node.safe_state(io);
                    }
                }
            }
            for &v in &order {
                let Some(node) = &mut nodes[v] else { continue };
                for (j, input) in graph.nodes[v].inputs.iter().enumerate() {
                    let Some(s) = &input.source else { continue };
                    let port = graph.nodes[s.node]
                        .outputs
                        .iter()
                        .position(|o| o.name == s.port)
                        .expect("resolved");
                    if s.delay == 1 && k == 0 {
                        continue;
                    }
                    let values = if s.delay == 1 {
                        previous[s.node][port]
                    } else {
                        ios[s.node].outputs[port].values
                    };
                    let dst = &mut ios[v].inputs[j];
                    for (m, &src) in s.map.iter().enumerate() {
                        dst.values[m] = values[src];
                    }
                }
                if stopped[v] {
                    continue;
                }
                let io = &mut ios[v];
                let t = monitors[v].check(Stage::Input, |p, s| io.inputs[p].values[s], k);
                on_trips(&t, io, &mut flags[v], &mut failure, &mut trips);
                if failure.is_some() && graph.nodes[v].is_driver() {
                    stopped[v] = true;
                    node.safe_state(io);
                    continue;
                }
                node.cycle(io)
                    .with_context(|| format!("node `{}` in cycle {k}", graph.nodes[v].name))
                    .map_err(RunError::node)?;
                let t = monitors[v].check(Stage::Output, |p, s| io.outputs[p].values[s], k);
                on_trips(&t, io, &mut flags[v], &mut failure, &mut trips);
                if failure.is_some() && graph.nodes[v].is_driver() {
                    stopped[v] = true;
                    node.safe_state(io);
                }
            }
            for r in recordings.iter_mut() {
                let info = &graph.nodes[r.node];
                let frames: Vec<Option<Frame>> = info
                    .inputs
                    .iter()
                    .map(|i| {
                        let s = i.source.as_ref().expect("recorder inputs are connected");
                        let port = graph.nodes[s.node]
                            .outputs
                            .iter()
                            .position(|o| o.name == s.port)
                            .expect("resolved");
                        let mut f = Frame::header(k, 0, 1, flags[s.node]);
                        f.values = ios[s.node].outputs[port].values;
                        Some(f)
                    })
                    .collect();
                let report = CycleReport {
                    cycle: k,
                    t_ns: k * period,
                    miss_mask: 0,
                    fallback: 0,
                    skipped: 0,
                    generations,
                };
                r.layout.row(&report, &frames, &mut r.row);
                r.file.row(&r.row).map_err(RunError::io)?;
            }
            if let Some(f) = &failure {
                // The trip cycle's row is written; the run ends as the processes' does.
                let node = trips.last().map(|t| t.node.clone()).unwrap_or_default();
                return Err(RunError::NodeFailed(format!(
                    "node `{node}` failed in cycle {k}: node `{node}`: {f}"
                )));
            }
            for (v, p) in previous.iter_mut().enumerate() {
                for (port, out) in p.iter_mut().enumerate() {
                    *out = ios[v].outputs[port].values;
                }
            }
            k += 1;
            if k.is_multiple_of(4096) {
                bar.set(k);
            }
        }
        Ok(())
    })();
    for (v, node) in nodes.iter_mut().enumerate() {
        if let Some(node) = node {
            node.safe_state(&mut ios[v]);
        }
    }
    let first_trace = recordings
        .first()
        .map(|r| hil_config::path::clean(r.file.path()).display().to_string());
    for r in recordings {
        let path = hil_config::path::clean(r.file.path());
        r.file.finish(k, 0, 0).map_err(RunError::io)?;
        eprintln!("trace: {k} cycles written to {}", path.display());
    }
    result?;
    let wall = now_ns().saturating_sub(t_start) as f64 * 1e-9;
    Ok(Summary {
        cycles: k,
        wall_s: wall,
        rate_hz: k as f64 / wall.max(1e-9),
        ended: match stop.load(Ordering::Relaxed) as i32 {
            libc::SIGINT => "SIGINT".into(),
            libc::SIGTERM => "SIGTERM".into(),
            _ => "completed".into(),
        },
        trace: first_trace,
        trips,
        ..Summary::starting(graph, instance, "lockstep (in-process)")
    })
}
