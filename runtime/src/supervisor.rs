//! The supervisor (`hil run`): takes the instance, starts the graph's processes, waits
//! until each has attached and connected, runs the cycles ([`crate::cycles`]: ticks,
//! deadlines, overrun policy, reports for the recorder), then stops every process and
//! removes every iceoryx2 resource of the instance.
//!
//! Cycle k: the supervisor publishes tick k at t₀ + k·T (realtime) or as soon as cycle k−1
//! is closed (lockstep). Nodes run in data-flow order (each waits for the frames of cycle k
//! on its inputs), drivers sample first and actuate by t_k + D with the fallback on any
//! missing command. In lockstep the recorder's acknowledgement is awaited too, so no
//! sample is ever dropped; in realtime the recorder is off the critical path.

use crate::bus::{self, Bus};
use crate::clock::now_ns;
use crate::frame::{CycleReport, Done, MAX_NODES, Tick};
use crate::graph::Graph;
use crate::instance::InstanceDir;
use crate::kind::Launch;
use crate::process::{ChildProc, env, stop_all};
use crate::summary::Summary;
use crate::wait::WaitStrategy;
use anyhow::{Result, anyhow};
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How to run a graph.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Instance name (distinct per concurrent run).
    pub instance: String,
    /// Trace path for the recorder(s), overriding the graph.
    pub trace: Option<PathBuf>,
    /// Show a live status line on a terminal.
    pub status: bool,
    /// The program that runs built-in nodes (`hil node`); default: the current executable.
    pub node_program: Option<PathBuf>,
}

/// A failed run: the cause, and the summary so far when cycles ran.
#[derive(Debug)]
pub struct RunFailure {
    /// One sentence.
    pub message: String,
    /// What ran before the failure.
    pub summary: Option<Box<Summary>>,
}

impl std::fmt::Display for RunFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

fn fail(message: impl Into<String>, summary: Option<Summary>) -> RunFailure {
    RunFailure {
        message: message.into(),
        summary: summary.map(Box::new),
    }
}

/// Runs `graph` to the end. Returns the summary, or the failure (exit code 1).
pub fn run(graph: &Graph, opts: &RunOptions) -> Result<Summary, RunFailure> {
    let dir = InstanceDir::take(&opts.instance).map_err(|e| fail(e.to_string(), None))?;
    // A previous run under this name that was killed may have left files: nobody uses
    // them now (we hold the lock), so remove them before starting.
    bus::purge(&opts.instance);
    let stop = crate::node_loop::stop_flag().map_err(|e| fail(e.to_string(), None))?;
    let mut children = Vec::new();
    let result = run_inner(graph, opts, &dir, &stop, &mut children);
    stop_all(&mut children, Duration::from_secs(3));
    bus::purge(&opts.instance);
    drop(dir);
    result
}

fn spawn(
    graph: &Graph,
    opts: &RunOptions,
    dir: &InstanceDir,
    children: &mut Vec<ChildProc>,
) -> Result<()> {
    let resolved = dir.graph_file();
    graph.write_resolved(&resolved)?;
    let hil = match &opts.node_program {
        Some(p) => p.clone(),
        None => std::env::current_exe()?,
    };
    for n in &graph.nodes {
        let mut cmd = match &n.launch {
            Launch::Program { path, args } => {
                let mut c = Command::new(path);
                c.args(args);
                c
            }
            Launch::BuiltIn => {
                let mut c = Command::new(&hil);
                c.args(["node", "--instance", &opts.instance, &n.name]);
                c
            }
        };
        cmd.env(env::INSTANCE, &opts.instance)
            .env(env::GRAPH, &resolved)
            .env(env::NODE, &n.name)
            .env(env::GENERATION, "1")
            .env(env::SUPERVISOR_PID, std::process::id().to_string())
            .stdin(std::process::Stdio::null());
        if let Some(t) = &opts.trace {
            cmd.env(env::TRACE, std::path::absolute(t)?);
        }
        children.push(
            ChildProc::spawn(&opts.instance, &n.name, 1, cmd)
                .map_err(|e| anyhow!("cannot start node `{}`: {e}", n.name))?,
        );
    }
    Ok(())
}

/// The start-up handshakes: every node reports a flag within the start-up timeout.
struct StartUp<'a> {
    graph: &'a Graph,
    instance: &'a str,
    dones: &'a bus::Sub<Done>,
    waker: &'a bus::Waker,
    stop: &'a Arc<AtomicBool>,
}

impl StartUp<'_> {
    /// Waits until every node has reported `flag`; a failure, an exited child or the
    /// timeout is a run failure that names the nodes (`what`: what they did not do).
    fn await_all(
        &self,
        children: &mut [ChildProc],
        flag: u32,
        what: &str,
    ) -> Result<(), RunFailure> {
        let n = self.graph.nodes.len();
        let mut seen = vec![false; n];
        let mut failed: Option<String> = None;
        let until = now_ns() + (self.graph.spec.startup_timeout * 1e9) as u64;
        let all = WaitStrategy::Block.wait(self.waker, Some(until), || {
            let _ = bus::drain(self.dones, |d| {
                let i = d.node as usize;
                if i < n && d.flags & Done::FAILED != 0 {
                    failed = Some(self.graph.nodes[i].name.clone());
                }
                if i < n && d.flags & flag != 0 {
                    seen[i] = true;
                }
            });
            seen.iter().all(|&r| r)
                || failed.is_some()
                || self.stop.load(Ordering::Relaxed)
                || children.iter_mut().any(|c| c.poll().is_some())
        });
        if let Some(name) = failed {
            let cause = crate::process::failure_cause(self.instance, &name, 1);
            return Err(fail(
                format!("node `{name}` failed at start-up: {cause}"),
                None,
            ));
        }
        if let Some(msg) = crate::process::first_exited(children) {
            return Err(fail(format!("{msg} during start-up"), None));
        }
        if !all && !self.stop.load(Ordering::Relaxed) {
            let missing: Vec<_> = self
                .graph
                .nodes
                .iter()
                .zip(&seen)
                .filter(|(_, r)| !**r)
                .map(|(n, _)| format!("`{}`", n.name))
                .collect();
            return Err(fail(
                format!(
                    "node {} did not {what} within the start-up timeout of {} s",
                    missing.join(", "),
                    self.graph.spec.startup_timeout
                ),
                None,
            ));
        }
        Ok(())
    }
}

fn run_inner(
    graph: &Graph,
    opts: &RunOptions,
    dir: &InstanceDir,
    stop: &Arc<AtomicBool>,
    children: &mut Vec<ChildProc>,
) -> Result<Summary, RunFailure> {
    let e = |e: anyhow::Error| fail(format!("{e:#}"), None);
    if let Some(rt) = &graph.spec.realtime {
        for w in crate::rt::apply(rt) {
            eprintln!("warning: real-time setup not permitted here ({w}); running without it");
        }
    }
    let bus = Bus::attach(&opts.instance, "supervisor").map_err(e)?;
    let ticks = bus.publisher::<Tick>("tick").map_err(e)?;
    let dones = bus.subscriber::<Done>("done").map_err(e)?;
    let reports = bus.publisher::<CycleReport>("cycle").map_err(e)?;
    let waker = bus.waker("supervisor").map_err(e)?;
    let wakes: Vec<_> = graph
        .nodes
        .iter()
        .map(|n| bus.notifier(&n.name))
        .collect::<Result<_>>()
        .map_err(e)?;
    let t_spawn = now_ns();
    spawn(graph, opts, dir, children).map_err(e)?;

    let n = graph.nodes.len();
    let mut generations = [0u32; MAX_NODES];
    for g in generations.iter_mut().take(n) {
        *g = 1;
    }
    // Start-up: every node attaches and reports ready; then every publisher is connected
    // before cycle 0, so that the first cycle is not slowed down by iceoryx2 setting up
    // connections lazily on the first send.
    let phase = StartUp {
        graph,
        instance: &opts.instance,
        dones: &dones,
        waker: &waker,
        stop,
    };
    phase.await_all(children, Done::READY, "come up")?;
    bus::connect(&ticks);
    bus::connect(&reports);
    let connect = Tick {
        cycle: u64::MAX,
        t_ns: 0,
        deadline_ns: 0,
        period_ns: graph.period_ns(),
        command: Tick::CONNECT,
        reserved: 0,
        generations,
    };
    bus::send(&ticks, connect).map_err(e)?;
    wakes.iter().for_each(bus::wake);
    phase.await_all(children, Done::CONNECTED, "connect its ports")?;

    // Cycles.
    let ports = crate::cycles::Ports {
        ticks: &ticks,
        dones: &dones,
        reports: &reports,
        waker: &waker,
        wakes: &wakes,
    };
    let startup_s = (now_ns() - t_spawn) as f64 * 1e-9;
    let mut cycles = crate::cycles::Cycles::new(graph, ports, stop, generations, &opts.instance);
    cycles.summary.startup_s = startup_s;
    let (failure, k) = cycles.run(children, opts.status);
    let summary = cycles.summary;
    let period = graph.period_ns();

    // Stop: every node puts its outputs into the safe state and exits.
    let stop_tick = Tick {
        cycle: k,
        t_ns: k * period,
        deadline_ns: 0,
        period_ns: period,
        command: Tick::STOP,
        reserved: 0,
        generations,
    };
    let _ = bus::send(&ticks, stop_tick);
    wakes.iter().for_each(bus::wake);
    stop_all(children, Duration::from_secs(3));
    bus.cleanup_dead();
    match failure {
        Some(f) => Err(fail(f, Some(summary))),
        None => Ok(summary),
    }
}
