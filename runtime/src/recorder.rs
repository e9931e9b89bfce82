//! The `Recorder` kind: writes the trace of the recorded ports ([`crate::trace`]), off the
//! critical path: CSV (with the sidecar `<trace>.meta.json`), or ASAM MDF 4 when the path
//! ends with `.mf4` (the same columns and values, see [`crate::trace_file`]).
//!
//! A row is written when the supervisor's report for its cycle arrives. In realtime the
//! recorder is never waited for: its subscribers buffer `buffer` seconds of cycle reports
//! and frames (default [`DEFAULT_BUFFER_S`], see [`crate::bus`]), so a recorder stalled
//! (a slow disk, a busy machine) that long loses nothing. Stalled longer, iceoryx2
//! overwrites the oldest samples: every cycle still gets its row, with `flags.lost` = 1 and
//! `NaN` for what was lost, and the counts go to stderr, the summary, the MDF comment and
//! the CSV sidecar. It runs at a low priority (nice 19, `SCHED_BATCH`; the default priority,
//! where permitted, while more than half its buffer is behind) and writes in batches of at
//! most [`BATCH`] rows, yielding between them, so that catching up after a stall does not
//! take the cycle path's cores. In lockstep it
//! acknowledges every row, so nothing is lost and two runs give byte-identical files.

use crate::bus::{self, Bus};
use crate::clock::now_ns;
use crate::frame::{CycleReport, Done, Frame, Tick};
use crate::kind::{CheckContext, Declared, Kind, Role, config_of};
use crate::node_loop::{NodeEnv, Reporter};
use crate::signals::Ports;
use crate::trace::TraceLayout;
use crate::trace_file::TraceFile;
use crate::wait::WaitStrategy;
use anyhow::Result;
use hil_config::ParamError;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub use crate::graph::{DEFAULT_BUFFER_S, MAX_BUFFER_CYCLES, RecorderConfig};

/// The most rows the recorder writes before it yields the CPU (while catching up).
pub const BATCH: usize = 250;

/// The `Recorder` kind.
pub struct RecorderKind;

impl Kind for RecorderKind {
    fn name(&self) -> &'static str {
        "Recorder"
    }

    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError> {
        let c: RecorderConfig = ctx.entry.parse()?;
        let cycles = c.buffer / ctx.period;
        if !c.buffer.is_finite() || c.buffer <= 0.0 || cycles > MAX_BUFFER_CYCLES {
            return Err(ctx.at_key(
                "buffer",
                format!(
                    "`buffer` is {} s, but it must be above 0 and hold at most {MAX_BUFFER_CYCLES} cycles ({} s at this rate); e.g. `buffer: 10.0`",
                    c.buffer,
                    MAX_BUFFER_CYCLES * ctx.period
                ),
            ));
        }
        // Its inputs come from the graph's `record` section.
        Ok(Declared::new(Role::Recorder, Ports::new()))
    }

    fn run(&self, env: &NodeEnv, stop: Arc<AtomicBool>) -> Result<()> {
        let result = record(env, stop);
        if let Err(e) = &result {
            env.leave_failure(&format!("{e:#}"));
        }
        result
    }
}

/// The sidecar of a CSV trace: `<trace>.meta.json`, the units and meaning of its columns
/// (computed in `hil_trace::csv`, the one place that knows it).
pub use hil_trace::csv::sidecar_path as meta_path;

struct Port {
    sub: bus::Sub<Frame>,
    queue: VecDeque<Frame>,
    /// Index of the producing node (its generation in a cycle report says whose frame
    /// counts: during a swap two generations publish on the port).
    node: usize,
}

/// Puts the calling process at a low priority: nice 19 and `SCHED_BATCH` (never preempts
/// a waking process), so that it runs on time the cycle path leaves. Not `SCHED_IDLE`:
/// that gets a process about 0.3 % of a core on a machine busy with other work, so the
/// recorder would fall more than its buffer behind within a minute. Returns what was
/// applied.
fn low_priority() -> String {
    let mut applied = Vec::new();
    // SAFETY: plain syscalls on the calling thread with valid arguments; lowering one's own
    // priority is always permitted.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        if libc::sched_setscheduler(0, libc::SCHED_BATCH, &param) == 0 {
            applied.push("SCHED_BATCH");
        }
        if libc::setpriority(libc::PRIO_PROCESS, 0, 19) == 0 {
            applied.push("nice 19");
        }
    }
    applied.join(", ")
}

/// Back to the default priority where permitted (CAP_SYS_NICE or RLIMIT_NICE), once the
/// cycles have ended: the rows still to write are then nobody's delay, and the supervisor
/// gives the processes 3 s to exit.
fn normal_priority() {
    // SAFETY: as in `low_priority`; a refusal leaves the priority as it was.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        let _ = libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        let _ = libc::setpriority(libc::PRIO_PROCESS, 0, 0);
    }
}

/// Where recorder `name` of instance `instance` leaves its counts for the supervisor's
/// summary.
fn counts_file(instance: &str, name: &str) -> std::path::PathBuf {
    crate::instance::dir_of(instance).join(format!("recorded.{name}"))
}

/// The counts recorder `name` of `instance` left when it finished: (rows, lost rows, lost
/// port samples); taken (the file is removed).
pub fn take_counts(instance: &str, name: &str) -> Option<(u64, u64, u64)> {
    let p = counts_file(instance, name);
    let text = std::fs::read_to_string(&p).ok()?;
    let _ = std::fs::remove_file(&p);
    let mut n = text.split_whitespace().map(|w| w.parse().ok());
    Some((n.next()??, n.next()??, n.next()??))
}

fn record(env: &NodeEnv, stop: Arc<AtomicBool>) -> Result<()> {
    let graph = &env.graph;
    let info = env.info();
    let config: RecorderConfig = config_of(info)?;
    let path = env
        .trace
        .clone()
        .unwrap_or_else(|| graph.path(&config.path));
    let _ = low_priority();
    let layout = TraceLayout::new(graph, info);
    let mut sink = TraceFile::create(&path, &layout, graph, &env.instance, &info.name)?;

    let bus = Bus::attach(&env.instance, &env.name)?.recording(graph);
    let mut ports = Vec::new();
    for i in &info.inputs {
        let s = i
            .source
            .as_ref()
            .expect("recorder inputs are always connected");
        let rel = format!("port/{}/{}", graph.nodes[s.node].name, s.port);
        ports.push(Port {
            sub: bus.recorder_subscriber::<Frame>(&rel)?.0,
            queue: VecDeque::new(),
            node: s.node,
        });
    }
    let (reports, buffered) = bus.recorder_subscriber::<CycleReport>("cycle")?;
    // Whether the recorder runs at the default priority: only while its buffer is more
    // than half full (a backlog of more than half its `buffer`), where that is permitted.
    let mut raised = false;
    let ticks = bus.subscriber::<Tick>("tick")?;
    let pacing = crate::pacing::of(graph);
    let reporter = Reporter::new(&bus, info.index, env.generation, pacing.as_ref())?;
    let waker = bus.waker(&env.name)?;

    reporter.send(u64::MAX, now_ns(), 0, Done::READY)?;

    // Lockstep awaits every row (each is acknowledged), realtime writes in batches.
    let in_step = pacing.waits_for_every_node();
    let mut rows = 0u64;
    let mut lost_rows = 0u64;
    let mut lost_values = 0u64;
    let mut next_cycle = 0u64;
    let mut stopping = false;
    let mut connect = false;
    let mut row: Vec<f64> = Vec::with_capacity(layout.header.len());
    let mut pending: Vec<CycleReport> = Vec::new();
    let mut frames: Vec<Option<Frame>> = vec![None; ports.len()];
    // The graph's faults injected into the recorder that have struck (a bit per fault).
    let mut struck = 0u64;
    // Rows written since the recorder last slept or yielded the CPU.
    let mut batch;
    loop {
        pending.clear();
        batch = 0;
        // Realtime: nobody wakes the recorder per cycle; it polls every 20 ms (its
        // subscribers buffer `buffer` s of cycles) and writes what came in batches.
        WaitStrategy::Block.wait(&waker, Some(now_ns() + 20_000_000), || {
            let _ = bus::drain(&reports, |r| pending.push(r));
            let _ = bus::drain(&ticks, |t| {
                stopping |= t.command == Tick::STOP;
                connect |= t.command == Tick::CONNECT;
            });
            if connect {
                connect = false;
                reporter.connect();
                let _ = reporter.send(u64::MAX, now_ns(), 0, Done::CONNECTED);
            }
            !pending.is_empty() || stopping || stop.load(Ordering::Relaxed)
        });
        if stopping {
            // Reports published before the stop tick are already queued.
            let _ = bus::drain(&reports, |r| pending.push(r));
            normal_priority();
        } else if (pending.len() > buffered / 2) != raised {
            // Losing cycles would be worse than slowing others: a recorder that the
            // machine's load (not a stall) keeps more than half its buffer behind catches up
            // at the default priority, then goes back down.
            raised = !raised;
            if raised {
                normal_priority();
            } else {
                let _ = low_priority();
            }
        }
        for p in &mut ports {
            let q = &mut p.queue;
            bus::drain(&p.sub, |f| {
                if f.flags & Frame::SAFE == 0 {
                    q.push_back(f)
                }
            })?;
        }
        let yield_now = |batch: &mut usize, sink: &mut TraceFile| -> Result<()> {
            *batch += 1;
            if *batch >= BATCH && !in_step && !stopping {
                // Catching up: hand the CPU back before the next batch.
                *batch = 0;
                sink.flush()?;
                std::thread::sleep(std::time::Duration::from_micros(500));
            }
            Ok(())
        };
        for r in &pending {
            // Cycles whose report was overwritten before the recorder read it: their rows,
            // every value NaN, flags.lost = 1. Cycles the supervisor skipped (a stall) were
            // never run: no row, and none is lost (the next row's flags.skipped says so).
            let first = r.cycle.saturating_sub(r.skipped as u64);
            while next_cycle < first {
                layout.lost_row(next_cycle, &mut row);
                sink.row(&row)?;
                lost_rows += 1;
                lost_values += ports.len() as u64;
                rows += 1;
                next_cycle += 1;
                yield_now(&mut batch, &mut sink)?;
            }
            next_cycle = next_cycle.max(r.cycle + 1);
            crate::node_loop::inject(graph, env, r.cycle, &mut struck)?;
            for (slot, p) in frames.iter_mut().zip(ports.iter_mut()) {
                while p.queue.front().is_some_and(|f| f.cycle < r.cycle) {
                    p.queue.pop_front();
                }
                // The frame of the generation active in the cycle (the one its consumers
                // used), not whichever generation's came first.
                let g = r.generations[p.node];
                *slot = p
                    .queue
                    .iter()
                    .find(|f| f.cycle == r.cycle && f.generation == g)
                    .copied();
            }
            // A value missing in a missed cycle was never produced in time; anywhere else
            // the recorder fell behind and iceoryx2 overwrote it.
            let lost = if r.miss_mask == 0 {
                frames.iter().filter(|f| f.is_none()).count() as u64
            } else {
                0
            };
            lost_values += lost;
            lost_rows += (lost > 0) as u64;
            layout.row_lost(r, &frames, lost > 0, &mut row);
            sink.row(&row)?;
            rows += 1;
            if in_step {
                reporter.send(r.cycle, now_ns(), 0, 0)?;
            }
            yield_now(&mut batch, &mut sink)?;
        }
        if stopping || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    sink.finish(rows, lost_rows, lost_values)?;
    let _ = std::fs::write(
        counts_file(&env.instance, &info.name),
        format!("{rows} {lost_rows} {lost_values}"),
    );
    if lost_rows > 0 {
        eprintln!(
            "warning: recorder `{}` fell behind by more than its buffer ({} s): {lost_rows} rows lost, written with flags.lost = 1 and NaN for the {lost_values} port samples lost",
            info.name, config.buffer
        );
    }
    eprintln!(
        "trace: {rows} cycles written to {}",
        hil_config::path::clean(&path).display()
    );
    Ok(())
}
