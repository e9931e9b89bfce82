//! The supervisor (`hil run`): starts the graph's processes, owns the clock, runs the
//! cycles, watches deadlines, applies the overrun policy and shuts everything down.
//!
//! Cycle k: the supervisor publishes tick k at t₀ + k·T (realtime) or as soon as cycle k−1
//! is closed (lockstep). Nodes run in data-flow order (each waits for the frames of cycle k
//! on its inputs), drivers sample first and actuate by t_k + D with the fallback on any
//! missing command. A node that reports done after t_k + D, or not before the next tick,
//! missed cycle k. The supervisor then closes the cycle with a [`CycleReport`] for the
//! recorder. In lockstep the recorder's acknowledgement is awaited too, so no sample is
//! ever dropped; in realtime the recorder is off the critical path.

use crate::bus::{self, Bus};
use crate::clock::{now_ns, wait_until_ns};
use crate::frame::{CycleReport, Done, MAX_NODES, Tick};
use crate::graph::{Graph, Mode, OverrunPolicy};
use crate::process::{ChildProc, env, find_program, stop_all};
use crate::summary::{Latency, Summary};
use crate::wait::WaitStrategy;
use anyhow::{Result, anyhow};
use std::io::{IsTerminal, Write};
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

/// Holds an exclusive lock on the instance name for the duration of a run; the lock file
/// is removed when the run ends.
struct InstanceLock {
    _file: std::fs::File,
    path: PathBuf,
}

impl Drop for InstanceLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

impl InstanceLock {
    fn take(instance: &str) -> Result<InstanceLock> {
        use std::os::fd::AsRawFd;
        let dir = std::env::temp_dir().join("hil");
        std::fs::create_dir_all(&dir)?;
        let path = dir.join(format!("{instance}.lock"));
        let file = std::fs::File::create(&path)?;
        // SAFETY: flock on a file descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(anyhow!(
                "instance `{instance}` is already running; choose another name with --instance"
            ));
        }
        Ok(InstanceLock { _file: file, path })
    }
}

/// Runs `graph` to the end. Returns the summary, or the failure (exit code 1).
pub fn run(graph: &Graph, opts: &RunOptions) -> Result<Summary, RunFailure> {
    let _lock = InstanceLock::take(&opts.instance).map_err(|e| fail(e.to_string(), None))?;
    // A previous run under this name that was killed may have left files: nobody uses
    // them now (we hold the lock), so remove them before starting.
    bus::purge(&opts.instance);
    let stop = crate::node::stop_flag().map_err(|e| fail(e.to_string(), None))?;
    let mut children = Vec::new();
    let result = run_inner(graph, opts, &stop, &mut children);
    stop_all(&mut children, Duration::from_secs(3));
    bus::purge(&opts.instance);
    let _ = std::fs::remove_file(effective_graph_path(&opts.instance));
    result
}

/// Where the supervisor writes the effective graph for its children.
fn effective_graph_path(instance: &str) -> PathBuf {
    std::env::temp_dir()
        .join("hil")
        .join(format!("{instance}.graph.ron"))
}

fn spawn(graph: &Graph, opts: &RunOptions, children: &mut Vec<ChildProc>) -> Result<()> {
    let effective = effective_graph_path(&opts.instance);
    std::fs::write(&effective, graph.effective_source())?;
    let dir = std::path::absolute(&graph.dir)?;
    let hil = match &opts.node_program {
        Some(p) => p.clone(),
        None => std::env::current_exe()?,
    };
    for n in &graph.nodes {
        let mut cmd = match &n.kind {
            crate::graph::NodeKind::Exec { program, args, .. } => {
                let p = find_program(program, &graph.dir)
                    .ok_or_else(|| anyhow!("program {program:?} of node `{}` not found", n.name))?;
                let mut c = Command::new(p);
                c.args(args);
                c
            }
            _ => {
                let mut c = Command::new(&hil);
                c.args(["node", "--instance", &opts.instance, &n.name]);
                c
            }
        };
        cmd.env(env::INSTANCE, &opts.instance)
            .env(env::GRAPH, &effective)
            .env(env::GRAPH_DIR, &dir)
            .env(env::NODE, &n.name)
            .env(env::GENERATION, "1")
            .env(env::SUPERVISOR_PID, std::process::id().to_string())
            .stdin(std::process::Stdio::null());
        if let Some(t) = &opts.trace {
            cmd.env(env::TRACE, std::path::absolute(t)?);
        }
        children.push(
            ChildProc::spawn(&n.name, cmd)
                .map_err(|e| anyhow!("cannot start node `{}`: {e}", n.name))?,
        );
    }
    Ok(())
}

fn exited(children: &mut [ChildProc]) -> Option<String> {
    for c in children.iter_mut() {
        if let Some(st) = c.poll() {
            return Some(format!("node `{}` exited unexpectedly ({st})", c.name));
        }
    }
    None
}

/// The start-up handshakes: every node reports a flag within the start-up timeout.
struct StartUp<'a> {
    graph: &'a Graph,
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
            return Err(fail(format!("node `{name}` failed at start-up"), None));
        }
        if let Some(msg) = exited(children) {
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
    spawn(graph, opts, children).map_err(e)?;

    let n = graph.nodes.len();
    let mut generations = [0u32; MAX_NODES];
    for g in generations.iter_mut().take(n) {
        *g = 1;
    }
    let recorder: Vec<bool> = graph.nodes.iter().map(|n| n.kind.is_recorder()).collect();
    let driver: Vec<bool> = graph.nodes.iter().map(|n| n.kind.is_driver()).collect();
    let wait = graph.spec.wait;
    // A node that needs a frame of this cycle is woken by its producer (and then finds the
    // tick too): waking it with the tick as well would only cost a context switch.
    let wake_on_tick: Vec<bool> = graph
        .nodes
        .iter()
        .map(|n| {
            !n.kind.is_recorder()
                && (n.kind.is_driver()
                    || n.inputs
                        .iter()
                        .all(|i| i.source.as_ref().is_none_or(|s| s.delay > 0)))
        })
        .collect();

    // Start-up: every node attaches and reports ready; then every publisher is connected
    // before cycle 0, so that the first cycle is not slowed down by iceoryx2 setting up
    // connections lazily on the first send.
    let phase = StartUp {
        graph,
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
    let period = graph.period_ns();
    let deadline = graph.deadline_ns();
    let lockstep = graph.spec.mode == Mode::Lockstep;
    let total = graph.cycles();
    let policy = graph.spec.overrun.policy;
    let grace = graph.spec.overrun.grace_cycles;
    let spin_ns = match wait {
        WaitStrategy::Block => 0,
        WaitStrategy::Spin => 200_000,
        WaitStrategy::Hybrid { spin } => (spin * 1e9) as u64,
    };
    let hang_ns = (graph.spec.startup_timeout * 1e9) as u64;
    let mut summary = Summary {
        instance: opts.instance.clone(),
        mode: if lockstep { "lockstep" } else { "realtime" }.into(),
        misses: graph
            .nodes
            .iter()
            .filter(|n| !n.kind.is_recorder())
            .map(|n| (n.name.clone(), 0))
            .collect(),
        ..Summary::default()
    };
    let mut counted = vec![0u64; n];
    let mut hist = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .expect("valid histogram bounds");
    let status = opts.status && std::io::stderr().is_terminal();
    let mut last_status = now_ns();
    let mut warned = 0u32;
    let t_start = now_ns() + 5_000_000;
    let mut failure: Option<String> = None;
    let mut k: u64 = 0;
    let mut done_at = vec![0u64; n];
    let mut done_mask = vec![0u64; n];

    while total.is_none_or(|t| k < t) && !stop.load(Ordering::Relaxed) {
        let t_k = if lockstep {
            now_ns()
        } else {
            t_start + k * period
        };
        if !lockstep {
            wait_until_ns(t_k, spin_ns);
        }
        let tick = Tick {
            cycle: k,
            t_ns: k * period,
            deadline_ns: if lockstep { 0 } else { t_k + deadline },
            period_ns: period,
            command: Tick::RUN,
            reserved: 0,
            generations,
        };
        bus::send(&ticks, tick).map_err(e)?;
        for (w, _) in wakes.iter().zip(&wake_on_tick).filter(|(_, on)| **on) {
            bus::wake(w);
        }

        // Collect done reports for cycle k.
        done_at.iter_mut().for_each(|d| *d = 0);
        done_mask.iter_mut().for_each(|d| *d = 0);
        let mut failed_node: Option<usize> = None;
        let limit = if lockstep {
            now_ns() + hang_ns
        } else {
            t_k + period
        };
        let mut checks = 0u32;
        let complete = wait.wait(&waker, Some(limit), || {
            let _ = bus::drain(&dones, |d| {
                let i = d.node as usize;
                if i < n && d.flags & Done::FAILED != 0 {
                    failed_node = Some(i);
                }
                if i < n && d.cycle == k && d.flags == 0 {
                    done_at[i] = d.stamp_ns.max(1);
                    done_mask[i] = d.fallback_mask;
                }
            });
            checks += 1;
            let all = (0..n).all(|i| done_at[i] != 0 || (recorder[i] && !lockstep));
            // Lockstep: the recorder is awaited after the report; everything else now.
            let others = (0..n).all(|i| done_at[i] != 0 || recorder[i]);
            (if lockstep { others } else { all })
                || failed_node.is_some()
                || stop.load(Ordering::Relaxed)
                || (checks.is_multiple_of(64) && children.iter_mut().any(|c| c.poll().is_some()))
        });
        if let Some(i) = failed_node {
            failure = Some(format!(
                "node `{}` failed in cycle {k} (see its error above)",
                graph.nodes[i].name
            ));
            break;
        }
        if let Some(msg) = exited(children) {
            failure = Some(format!("{msg} in cycle {k}"));
            break;
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if lockstep && !complete {
            let late: Vec<_> = (0..n)
                .filter(|&i| done_at[i] == 0 && !recorder[i])
                .map(|i| format!("`{}`", graph.nodes[i].name))
                .collect();
            failure = Some(format!(
                "node {} did not finish cycle {k} within {} s",
                late.join(", "),
                graph.spec.startup_timeout
            ));
            break;
        }

        // Close cycle k.
        let mut miss_mask = 0u64;
        let mut fallback = false;
        for i in 0..n {
            if recorder[i] {
                continue;
            }
            if driver[i] && done_at[i] != 0 {
                hist.saturating_record(done_at[i].saturating_sub(t_k));
                fallback |= done_mask[i] != 0;
            }
            // A driver that applied the fallback acted at its deadline: the miss belongs to
            // the producers of the commands it lacked.
            let fell_back = driver[i] && done_mask[i] != 0;
            if !lockstep && !fell_back && (done_at[i] == 0 || done_at[i] > t_k + deadline) {
                miss_mask |= 1 << i;
            }
        }
        let report = CycleReport {
            cycle: k,
            t_ns: k * period,
            miss_mask,
            fallback: fallback as u32,
            reserved: 0,
            generations,
        };
        bus::send(&reports, report).map_err(e)?;
        for (i, w) in wakes.iter().enumerate() {
            if recorder[i] {
                bus::wake(w);
            }
        }
        summary.cycles = k + 1;
        summary.fallback_cycles += fallback as u64;
        if miss_mask != 0 {
            summary.missed_cycles += 1;
            if k < grace {
                summary.grace_misses += 1;
            }
            for i in (0..n).filter(|i| miss_mask & (1 << i) != 0) {
                let name = &graph.nodes[i].name;
                *summary.misses.entry(name.clone()).or_default() += 1;
                if k < grace {
                    continue;
                }
                counted[i] += 1;
                if warned < 10 {
                    warned += 1;
                    let late = if done_at[i] == 0 {
                        "no report before the next tick".to_string()
                    } else {
                        format!(
                            "done {:.1} µs after the cycle start",
                            (done_at[i] - t_k) as f64 / 1e3
                        )
                    };
                    eprintln!(
                        "warning: node `{name}` missed the deadline of cycle {k} ({late}; deadline {:.1} µs){}",
                        deadline as f64 / 1e3,
                        if warned == 10 {
                            "; further misses are counted in the summary"
                        } else {
                            ""
                        }
                    );
                }
                match policy {
                    OverrunPolicy::Warn => {}
                    OverrunPolicy::StopAfter(limit) if counted[i] >= limit => {
                        failure = Some(format!(
                            "node `{name}` missed {} deadlines (overrun policy StopAfter({limit})); stopped at cycle {k}",
                            counted[i]
                        ));
                    }
                    OverrunPolicy::StopAfter(_) => {}
                    OverrunPolicy::SafeStop => {
                        failure = Some(format!(
                            "node `{name}` missed the deadline of cycle {k} (overrun policy SafeStop); outputs set to the safe state and stopped"
                        ));
                    }
                }
            }
        }
        if lockstep && recorder.iter().any(|&r| r) {
            // Wait for the recorder(s) to write row k before the next tick.
            let until = now_ns() + hang_ns;
            let ok = wait.wait(&waker, Some(until), || {
                let _ = bus::drain(&dones, |d| {
                    let i = d.node as usize;
                    if i < n && d.cycle == k && d.flags == 0 {
                        done_at[i] = d.stamp_ns.max(1);
                    }
                    if i < n && d.flags & Done::FAILED != 0 {
                        failed_node = Some(i);
                    }
                });
                (0..n).all(|i| !recorder[i] || done_at[i] != 0)
                    || failed_node.is_some()
                    || stop.load(Ordering::Relaxed)
            });
            if let Some(i) = failed_node {
                failure = Some(format!(
                    "node `{}` failed in cycle {k} (see its error above)",
                    graph.nodes[i].name
                ));
            } else if !ok && !stop.load(Ordering::Relaxed) {
                failure = Some(format!(
                    "the recorder did not write cycle {k} within {} s",
                    graph.spec.startup_timeout
                ));
            }
        }
        if failure.is_some() {
            break;
        }
        if status && now_ns() - last_status > 250_000_000 {
            last_status = now_ns();
            let wall = (now_ns() - t_start) as f64 * 1e-9;
            let _ = write!(
                std::io::stderr(),
                "\rcycle {k}  {:.0} cycles/s  misses {}  worst latency {:.1} µs   ",
                (k + 1) as f64 / wall.max(1e-9),
                summary.missed_cycles,
                hist.max() as f64 / 1e3
            );
        }
        k += 1;
    }
    if status {
        eprintln!();
    }
    let wall = now_ns().saturating_sub(t_start) as f64 * 1e-9;
    summary.wall_s = wall;
    summary.rate_hz = summary.cycles as f64 / wall.max(1e-9);
    summary.latency = Latency::of(&hist);
    summary.ended = match (&failure, stop.load(Ordering::Relaxed)) {
        (Some(f), _) => f.clone(),
        (None, true) => "signal".into(),
        (None, false) => "completed".into(),
    };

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
