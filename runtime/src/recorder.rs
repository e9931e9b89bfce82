//! The `Recorder` kind: writes the trace of the recorded ports ([`crate::trace`]), off the
//! critical path: CSV (with the sidecar `<trace>.meta.json`), or ASAM MDF 4 when the path
//! ends with `.mf4` (the same columns and values, see [`crate::trace_file`]).
//!
//! A row is written when the supervisor's report for its cycle arrives. In realtime the
//! recorder is never waited for; if it falls behind, iceoryx2 overwrites the oldest samples,
//! and the recorder counts and reports what it lost (missing values are written `NaN`). In
//! lockstep it acknowledges every row, so nothing is lost and two runs give byte-identical
//! files.

use crate::bus::{self, Bus};
use crate::clock::now_ns;
use crate::frame::{CycleReport, Done, Frame, Tick};
use crate::graph::Mode;
use crate::kind::{CheckContext, Declared, Kind, Role, config_of};
use crate::node_loop::{NodeEnv, Reporter};
use crate::signals::Ports;
use crate::trace::TraceLayout;
use crate::trace_file::TraceFile;
use crate::wait::WaitStrategy;
use anyhow::Result;
use hil_config::ParamError;
use serde::Deserialize;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A `Recorder` node as written in a graph file.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename = "Recorder", deny_unknown_fields)]
pub struct RecorderConfig {
    /// Trace path, relative to the graph file (overridden by `hil run --trace`); `.mf4`:
    /// ASAM MDF 4, else CSV.
    pub path: String,
}

/// The `Recorder` kind.
pub struct RecorderKind;

impl Kind for RecorderKind {
    fn name(&self) -> &'static str {
        "Recorder"
    }

    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError> {
        let _: RecorderConfig = ctx.entry.parse()?;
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

/// The sidecar of a trace: `<trace>.meta.json`, the units and meaning of its columns.
pub fn meta_path(trace: &std::path::Path) -> std::path::PathBuf {
    let mut s = trace.as_os_str().to_os_string();
    s.push(".meta.json");
    std::path::PathBuf::from(s)
}

struct Port {
    sub: bus::Sub<Frame>,
    queue: VecDeque<Frame>,
    /// Index of the producing node (its generation in a cycle report says whose frame
    /// counts: during a swap two generations publish on the port).
    node: usize,
}

fn record(env: &NodeEnv, stop: Arc<AtomicBool>) -> Result<()> {
    let graph = &env.graph;
    let info = env.info();
    let config: RecorderConfig = config_of(info)?;
    let path = env
        .trace
        .clone()
        .unwrap_or_else(|| graph.path(&config.path));
    let layout = TraceLayout::new(graph, info);
    let mut sink = TraceFile::create(&path, &layout, graph, &env.instance, &info.name)?;

    let bus = Bus::attach(&env.instance, &env.name)?;
    let mut ports = Vec::new();
    for i in &info.inputs {
        let s = i
            .source
            .as_ref()
            .expect("recorder inputs are always connected");
        ports.push(Port {
            sub: bus
                .subscriber::<Frame>(&format!("port/{}/{}", graph.nodes[s.node].name, s.port))?,
            queue: VecDeque::new(),
            node: s.node,
        });
    }
    let reports = bus.subscriber::<CycleReport>("cycle")?;
    let ticks = bus.subscriber::<Tick>("tick")?;
    let reporter = Reporter::new(
        &bus,
        info.index,
        env.generation,
        graph.spec.mode == Mode::Lockstep,
    )?;
    let waker = bus.waker(&env.name)?;

    reporter.send(u64::MAX, now_ns(), 0, Done::READY)?;

    let lockstep = graph.spec.mode == Mode::Lockstep;
    let mut rows = 0u64;
    let mut lost_rows = 0u64;
    let mut lost_values = 0u64;
    let mut next_cycle = 0u64;
    let mut stopping = false;
    let mut connect = false;
    let mut line = String::with_capacity(1024);
    let mut pending: Vec<CycleReport> = Vec::new();
    let mut frames: Vec<Option<Frame>> = vec![None; ports.len()];
    loop {
        pending.clear();
        // Realtime: nobody wakes the recorder per cycle; it polls every 20 ms (the subscriber
        // buffers hold 512 cycles) and writes what came in a batch.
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
        }
        for p in &mut ports {
            let q = &mut p.queue;
            bus::drain(&p.sub, |f| {
                if f.flags & Frame::SAFE == 0 {
                    q.push_back(f)
                }
            })?;
        }
        for r in &pending {
            // Cycles the supervisor skipped (a stall) were never run: no row is lost.
            let first = r.cycle.saturating_sub(r.skipped as u64);
            if first > next_cycle {
                lost_rows += first - next_cycle;
            }
            next_cycle = r.cycle + 1;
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
            if r.miss_mask == 0 {
                lost_values += frames.iter().filter(|f| f.is_none()).count() as u64;
            }
            layout.row(r, &frames, &mut line);
            sink.row(&line)?;
            rows += 1;
            if lockstep {
                reporter.send(r.cycle, now_ns(), 0, 0)?;
            }
        }
        if stopping || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    sink.finish(rows, lost_rows, lost_values)?;
    if lost_rows > 0 || lost_values > 0 {
        eprintln!(
            "warning: recorder `{}` fell behind: {lost_rows} rows and {lost_values} port samples lost (written as NaN)",
            info.name
        );
    }
    eprintln!(
        "trace: {rows} cycles written to {}",
        hil_config::path::clean(&path).display()
    );
    Ok(())
}
