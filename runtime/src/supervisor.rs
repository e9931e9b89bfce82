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
use crate::error::RunError;
use crate::frame::{CycleReport, Done, Generations, Tick};
use crate::graph::Graph;
use crate::instance::InstanceDir;
use crate::lifecycle::{Lifecycle, Spawner};
use crate::process::{ChildProc, stop_all};
use crate::summary::Summary;
use crate::swaplog::LogEntry;
use crate::wait::WaitStrategy;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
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
    /// Swaps and parameter changes to replay at the cycles they name (`hil run --swaps
    /// LOG`).
    pub replay: Vec<LogEntry>,
    /// Serve the control plane (`hil status`, `hil stop`, `hil swap`).
    pub control: bool,
    /// Print no warning per missed deadline and no note of the real-time setup (the
    /// summary still counts the misses).
    pub quiet: bool,
    /// The node kinds the control plane checks `hil set` and `hil swap` requests with
    /// (default: the runtime's generic kinds only).
    pub kinds: Option<Arc<crate::kind::Registry>>,
}

impl RunOptions {
    /// A run under `instance` with everything else as the graph says.
    pub fn new(instance: &str) -> RunOptions {
        RunOptions {
            instance: instance.to_string(),
            trace: None,
            status: false,
            node_program: None,
            replay: Vec::new(),
            control: true,
            quiet: false,
            kinds: None,
        }
    }
}

/// A failed run: the cause (which knows its exit code), and the summary so far when cycles
/// ran.
#[derive(Debug)]
pub struct RunFailure {
    /// What failed, in one sentence.
    pub error: RunError,
    /// What ran before the failure.
    pub summary: Option<Box<Summary>>,
}

impl RunFailure {
    /// The process exit code of this failure ([`RunError::exit_code`]).
    pub fn exit_code(&self) -> i32 {
        self.error.exit_code()
    }
}

impl std::fmt::Display for RunFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(&self.error, f)
    }
}

impl std::error::Error for RunFailure {}

impl From<RunError> for RunFailure {
    fn from(error: RunError) -> RunFailure {
        RunFailure {
            error,
            summary: None,
        }
    }
}

/// A failure of the runtime's own work (exit 1), before any cycle ran.
fn io(message: impl std::fmt::Display) -> RunFailure {
    RunError::io(message).into()
}

/// A node's failure (exit 1), with the summary of the cycles run.
fn node_failed(message: impl Into<String>, summary: Option<Summary>) -> RunFailure {
    RunFailure {
        error: RunError::NodeFailed(message.into()),
        summary: summary.map(Box::new),
    }
}

/// Registers SIGINT and SIGTERM for the supervisor: the flag holds the signal's number.
pub fn signal_flag() -> Result<Arc<AtomicUsize>> {
    let flag = Arc::new(AtomicUsize::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_usize(sig, flag.clone(), sig as usize)
            .context("registering signal handlers")?;
    }
    Ok(flag)
}

/// The trace a graph's first recorder writes (`--trace` wins), for the swap log.
fn trace_path(graph: &Graph, opts: &RunOptions) -> Option<PathBuf> {
    let clean = hil_config::path::clean;
    if let Some(t) = &opts.trace {
        return Some(clean(&std::path::absolute(t).unwrap_or_else(|_| t.clone())));
    }
    let r = graph.nodes.iter().find(|n| n.is_recorder())?;
    let c: crate::recorder::RecorderConfig = crate::kind::config_of(r).ok()?;
    Some(clean(&graph.path(&c.path)))
}

/// Runs `graph` to the end. Returns the summary, or the failure (with its exit code).
pub fn run(graph: &Graph, opts: &RunOptions) -> Result<Summary, RunFailure> {
    // A replayed log reaches the supervisor as live requests do: checked the same way,
    // before anything starts.
    let kinds = opts.kinds.clone().unwrap_or_default();
    for e in &opts.replay {
        if let Err(why) = crate::swaplog::check_entry(e, graph, &kinds) {
            return Err(RunError::BadInput(format!(
                "the replayed entry of cycle {} cannot be replayed: {why}",
                e.cycle()
            ))
            .into());
        }
    }
    let mut dir = InstanceDir::take(&opts.instance).map_err(|e| io(e.to_string()))?;
    if let Some(t) = trace_path(graph, opts)
        && let Err(e) = dir.claim_trace(&t)
    {
        return Err(RunError::BadInput(e.to_string()).into());
    }
    // A previous run under this name that was killed may have left files: nobody uses
    // them now (we hold the lock), so remove them before starting.
    bus::purge(&opts.instance);
    let stop = signal_flag().map_err(|e| io(e.to_string()))?;
    let mut procs = Vec::new();
    let result = run_inner(graph, opts, &dir, &stop, &mut procs);
    stop_all(&mut procs, Duration::from_secs(3));
    bus::purge(&opts.instance);
    drop(dir);
    result
}

/// The start-up handshakes: every node reports a flag within the start-up timeout.
struct StartUp<'a> {
    graph: &'a Graph,
    instance: &'a str,
    dones: &'a bus::Sub<Done>,
    waker: &'a bus::Waker,
    stop: &'a AtomicUsize,
}

impl StartUp<'_> {
    /// Waits until every node has reported `flag`; a failure, an exited child or the
    /// timeout is a run failure that names the nodes (`what`: what they did not do).
    fn await_all(
        &self,
        children: &mut [ChildProc],
        standbys: &[bool],
        flag: u32,
        what: &str,
    ) -> Result<(), RunFailure> {
        let n = self.graph.nodes.len();
        let mut seen = vec![false; n];
        // The standby processes' reports, by node (none awaited where none runs).
        let mut seen_standby: Vec<bool> = (0..n)
            .map(|i| !standbys.get(i).copied().unwrap_or(false))
            .collect();
        let mut failed: Option<String> = None;
        let stopped = || self.stop.load(Ordering::Relaxed) != 0;
        let until = now_ns() + (self.graph.spec.startup_timeout * 1e9) as u64;
        let all = WaitStrategy::Block.wait(self.waker, Some(until), || {
            let _ = bus::drain(self.dones, |d| {
                let i = d.node as usize;
                if i < n && d.flags & Done::FAILED != 0 {
                    failed = Some(self.graph.nodes[i].name.clone());
                }
                if i < n && d.flags & flag != 0 {
                    if d.flags & Done::STANDBY != 0 {
                        seen_standby[i] = true;
                    } else {
                        seen[i] = true;
                    }
                }
            });
            seen.iter().chain(&seen_standby).all(|&r| r)
                || failed.is_some()
                || stopped()
                || children.iter_mut().any(|c| c.poll().is_some())
        });
        // A node that failed and exited at once: its report may still be on its way when
        // the exit is seen.
        if failed.is_none() {
            let _ = bus::drain(self.dones, |d| {
                let i = d.node as usize;
                if i < n && d.flags & Done::FAILED != 0 {
                    failed = Some(self.graph.nodes[i].name.clone());
                }
            });
        }
        if let Some(name) = failed {
            let cause = crate::process::failure_cause(self.instance, &name, 1);
            return Err(node_failed(
                format!("node `{name}` failed at start-up: {cause}"),
                None,
            ));
        }
        // A node that left its cause and exited before its report was seen failed as one
        // whose report came: say so the same way.
        for c in children.iter_mut() {
            if c.poll().is_some()
                && let Some(cause) =
                    crate::instance::take_failure(&c.instance, &c.name, c.generation)
            {
                return Err(node_failed(
                    format!("node `{}` failed at start-up: {cause}", c.name),
                    None,
                ));
            }
        }
        if let Some(msg) = crate::process::first_exited(children) {
            return Err(node_failed(format!("{msg} during start-up"), None));
        }
        if !all && !stopped() {
            let missing: Vec<_> = self
                .graph
                .nodes
                .iter()
                .zip(&seen)
                .filter(|(_, r)| !**r)
                .map(|(n, _)| format!("`{}`", n.name))
                .chain(
                    self.graph
                        .nodes
                        .iter()
                        .zip(&seen_standby)
                        .filter(|(_, r)| !**r)
                        .map(|(n, _)| format!("`{}` (its standby process)", n.name)),
                )
                .collect();
            return Err(node_failed(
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
    stop: &Arc<AtomicUsize>,
    procs_out: &mut Vec<ChildProc>,
) -> Result<Summary, RunFailure> {
    let e = |e: anyhow::Error| io(&e);
    let schedule = crate::schedule::Schedule::of(graph)?;
    if let Some(rt) = &graph.spec.realtime {
        let warnings = crate::rt::apply(rt);
        for w in &warnings {
            eprintln!("warning: real-time setup not permitted here ({w}); running without it");
        }
        if warnings.is_empty() && !opts.quiet {
            eprintln!("note: real-time: {}", crate::rt::describe(rt));
        }
    }
    let bus = Bus::attach(&opts.instance, "supervisor")
        .map_err(e)?
        .recording(graph);
    let ticks = bus.publisher::<Tick>("tick").map_err(e)?;
    // Driver-clocked: the cycles' ticks go to the drivers as announcements; the drivers
    // publish each cycle's tick themselves.
    let announce = crate::pacing::of(graph)
        .driver_timer()
        .map(|_| bus.publisher::<Tick>(crate::frame::ANNOUNCE))
        .transpose()
        .map_err(e)?;
    let dones = bus.subscriber::<Done>("done").map_err(e)?;
    let reports = bus.publisher::<CycleReport>("cycle").map_err(e)?;
    let waker = bus.waker("supervisor").map_err(e)?;
    let wakes: Vec<_> = graph
        .nodes
        .iter()
        .map(|n| bus.notifier(&n.name))
        .collect::<Result<_>>()
        .map_err(e)?;
    let control = if opts.control {
        let initial = crate::control::Status {
            instance: opts.instance.clone(),
            graph: graph.file.display().to_string(),
            pid: std::process::id(),
            mode: format!("{:?}", graph.spec.mode).to_lowercase(),
            rate_hz: graph.spec.rate_hz,
            nodes: graph
                .nodes
                .iter()
                .map(|n| crate::control::NodeStatus {
                    name: n.name.clone(),
                    kind: n.kind.clone(),
                    generation: 1,
                    state: "starting".into(),
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        let kinds = opts
            .kinds
            .clone()
            .unwrap_or_else(|| Arc::new(crate::kind::Registry::new()));
        let validate: Arc<crate::control::Validate> = Arc::new(
            move |status: &crate::control::Status, request: crate::control::Request| {
                crate::swap::validate(&kinds, status, request)
            },
        );
        Some(crate::control::Server::start(&dir.dir, initial, validate).map_err(e)?)
    } else {
        None
    };
    let graph_file = dir.graph_file();
    graph.write_resolved(&graph_file).map_err(|x| e(x.into()))?;
    graph
        .write_json(&dir.dir.join("graph.json"))
        .map_err(|x| e(x.into()))?;
    let spawner = Spawner {
        hil: match &opts.node_program {
            Some(p) => p.clone(),
            None => std::env::current_exe().map_err(|x| e(x.into()))?,
        },
        instance: opts.instance.clone(),
        graph_file,
        dir: dir.dir.clone(),
        trace: opts.trace.clone(),
    };
    let swap_log = trace_path(graph, opts).map(|t| crate::swaplog::path_for(&t));
    if let Some(l) = &swap_log
        && opts.replay.is_empty()
    {
        let _ = std::fs::remove_file(l);
    }
    let (swaps, sets): (Vec<LogEntry>, Vec<LogEntry>) = opts
        .replay
        .iter()
        .cloned()
        .partition(|e| matches!(e, LogEntry::Swap(_)));
    let swaps = swaps
        .into_iter()
        .filter_map(|e| match e {
            LogEntry::Swap(s) => Some(s),
            _ => None,
        })
        .collect();
    let sets = sets
        .into_iter()
        .filter_map(|e| match e {
            LogEntry::Set(s) => Some(s),
            _ => None,
        })
        .collect();
    let mut life = Lifecycle::new(graph, spawner, swap_log.clone(), swaps);
    if let Some(kinds) = &opts.kinds {
        life.freeze(kinds, &graph.dir);
    }
    let t_spawn = now_ns();
    let started = life.open_orders(&bus).and_then(|()| life.start_all());
    // Whatever happens next, the processes are stopped by `run`.
    let result = started.map_err(e).and_then(|()| {
        // Start-up: every node attaches and reports ready; then every publisher is
        // connected before cycle 0, so that the first cycle is not slowed down by iceoryx2
        // setting up connections lazily on the first send.
        let phase = StartUp {
            graph,
            instance: &opts.instance,
            dones: &dones,
            waker: &waker,
            stop,
        };
        let standbys = life.standbys();
        phase.await_all(&mut life.procs, &standbys, Done::READY, "come up")?;
        bus::connect(&ticks);
        if let Some(a) = &announce {
            bus::connect(a);
        }
        bus::connect(&reports);
        life.connect_orders();
        let connect = Tick {
            cycle: u64::MAX,
            t_ns: 0,
            deadline_ns: 0,
            period_ns: graph.period_ns(),
            command: Tick::CONNECT,
            reserved: 0,
            generations: Generations::first(),
        };
        bus::send(&ticks, connect).map_err(e)?;
        wakes.iter().for_each(bus::wake);
        life.wake_standbys();
        phase.await_all(
            &mut life.procs,
            &standbys,
            Done::CONNECTED,
            "connect its ports",
        )?;
        Ok(())
    });
    if let Err(f) = result {
        *procs_out = std::mem::take(&mut life.procs);
        return Err(f);
    }

    // Cycles.
    let ports = crate::cycles::Ports {
        ticks: &ticks,
        announce: announce.as_ref(),
        dones: &dones,
        reports: &reports,
        waker: &waker,
        wakes: &wakes,
        bus: &bus,
    };
    let stops = crate::cycles::Stops {
        signal: stop,
        planned: control.as_ref().map(|c| c.stop.as_ref()),
    };
    let startup_s = (now_ns() - t_spawn) as f64 * 1e-9;
    let mut cycles = crate::cycles::Cycles::new(
        graph,
        schedule,
        ports,
        stops,
        control.as_ref(),
        life,
        &opts.instance,
    );
    cycles.replay_sets = sets;
    cycles.summary.startup_s = startup_s;
    cycles.quiet = opts.quiet;
    let (failure, k) = cycles.run(opts.status);
    let mut summary = cycles.summary;
    summary.trace = trace_path(graph, opts).map(|t| {
        let cwd = std::env::current_dir().unwrap_or_default();
        t.strip_prefix(&cwd).unwrap_or(&t).display().to_string()
    });
    summary.node_failures = cycles.life.failures;
    summary.swaps = cycles.life.swap_costs();
    let generations = cycles.life.gens;
    *procs_out = std::mem::take(&mut cycles.life.procs);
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
    cycles.life.wake_standbys();
    stop_all(procs_out, Duration::from_secs(3));
    // The drivers' limit trips: into the summary and the swap log.
    summary.trips = crate::limits::read(&dir.dir);
    if let Some(log) = &swap_log {
        for t in &summary.trips {
            let _ = crate::swaplog::append(log, &LogEntry::Limit(t.into()));
        }
    }
    for r in graph.nodes.iter().filter(|n| n.is_recorder()) {
        if let Some((_, rows, samples)) = crate::recorder::take_counts(&opts.instance, &r.name) {
            summary.lost_rows += rows;
            summary.lost_samples += samples;
        }
    }
    bus.cleanup_dead();
    drop(control);
    match failure {
        Some(error) => Err(RunFailure {
            error,
            summary: Some(Box::new(summary)),
        }),
        None => Ok(summary),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::swaplog::SetEntry;

    /// The library's entry point checks a replay as the command line does: a change out
    /// of its range never reaches a process.
    #[test]
    fn a_replay_is_checked_before_anything_starts() {
        let text = r#"Graph(
            rate_hz: 100.0,
            mode: Lockstep,
            duration: 0.1,
            nodes: {
                "gain": Exec(program: "true", params: {"k": 2.0},
                             tunable: {"k": (min: 0.0, max: 10.0)}, outputs: {"out": ["y"]}),
            },
        )"#;
        let file = std::env::temp_dir().join("supervisor-replay-test.ron");
        let kinds = crate::kind::Registry::new();
        let graph = Graph::from_source(&file, text, &Default::default(), &kinds)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut opts = RunOptions::new("supervisor-replay-test-never-started");
        opts.replay = vec![LogEntry::Set(SetEntry {
            node: "gain".into(),
            param: "k".into(),
            index: 0,
            value: 11.0,
            cycle: 3,
        })];
        let f = run(&graph, &opts).expect_err("refused");
        assert_eq!(f.exit_code(), 2, "{f}");
        let msg = f.to_string();
        assert!(msg.contains("cycle 3") && msg.contains("`k`"), "{msg}");
    }
}
