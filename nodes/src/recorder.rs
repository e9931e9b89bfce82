//! The recorder: writes the CSV trace of DESIGN.md §7, off the critical path.
//!
//! Columns: `cycle`, `t` (s of model time), one column `node.port.signal` per signal of
//! each recorded port, the named extra columns (e.g. the paper's `Vdmf`), then `flags.miss`,
//! `flags.fallback` and `gen.NODE` for every node. A row is written when the supervisor's
//! report for its cycle arrives. In realtime the recorder is never waited for; if it falls
//! behind, iceoryx2 overwrites the oldest samples, and the recorder counts and reports what
//! it lost (missing values are written `NaN`). In lockstep it acknowledges every row, so
//! nothing is lost and two runs give byte-identical files.

use anyhow::{Context, Result, anyhow};
use hil_runtime::bus::{self, Bus};
use hil_runtime::clock::now_ns;
use hil_runtime::frame::{CycleReport, Done, Frame, Tick};
use hil_runtime::graph::{Mode, NodeKind};
use hil_runtime::node::NodeEnv;
use hil_runtime::wait::WaitStrategy;
use std::collections::VecDeque;
use std::io::{BufWriter, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

struct Port {
    sub: bus::Sub<Frame>,
    queue: VecDeque<Frame>,
}

/// Runs the recorder process until the supervisor stops it.
pub fn run(env: &NodeEnv, stop: Arc<AtomicBool>) -> Result<()> {
    let graph = &env.graph;
    let info = env.info();
    let NodeKind::Recorder { path } = &info.kind else {
        return Err(anyhow!("node `{}` is not a Recorder", info.name));
    };
    let path = env.trace.clone().unwrap_or_else(|| graph.path(path));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = std::fs::File::create(&path)
        .with_context(|| format!("creating trace {}", path.display()))?;
    let mut out = BufWriter::with_capacity(1 << 16, file);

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
        });
    }
    let reports = bus.subscriber::<CycleReport>("cycle")?;
    let ticks = bus.subscriber::<Tick>("tick")?;
    let done = bus.publisher::<Done>("done")?;
    let wake_sup = bus.notifier("supervisor")?;
    let waker = bus.waker(&env.name)?;

    // Header.
    let mut header = vec!["cycle".to_string(), "t".to_string()];
    let mut cells: Vec<(usize, usize)> = Vec::new(); // (port, signal index)
    for p in &graph.spec.record.ports {
        let k = info
            .inputs
            .iter()
            .position(|i| &i.name == p)
            .expect("checked");
        for (j, s) in info.inputs[k].signals.iter().enumerate() {
            header.push(format!("{p}.{s}"));
            cells.push((k, j));
        }
    }
    for (alias, target) in &graph.spec.record.columns {
        let (port, signal) = target.rsplit_once('.').expect("checked");
        let k = info
            .inputs
            .iter()
            .position(|i| i.name == port)
            .expect("checked");
        let j = info.inputs[k]
            .signals
            .iter()
            .position(|s| s == signal)
            .expect("checked");
        header.push(alias.clone());
        cells.push((k, j));
    }
    header.push("flags.miss".into());
    header.push("flags.fallback".into());
    let gen_nodes: Vec<usize> = graph
        .nodes
        .iter()
        .filter(|n| !n.kind.is_recorder())
        .map(|n| n.index)
        .collect();
    for &g in &gen_nodes {
        header.push(format!("gen.{}", graph.nodes[g].name));
    }
    writeln!(out, "{}", header.join(","))?;

    bus::send(
        &done,
        Done::new(info.index, env.generation, u64::MAX, now_ns(), Done::READY),
    )?;
    bus::wake(&wake_sup);

    let lockstep = graph.spec.mode == Mode::Lockstep;
    let mut rows = 0u64;
    let mut lost_rows = 0u64;
    let mut lost_values = 0u64;
    let mut next_cycle = 0u64;
    let mut stopping = false;
    let mut connect = false;
    let mut line = String::with_capacity(1024);
    loop {
        let mut pending: Vec<CycleReport> = Vec::new();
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
                bus::connect(&done);
                let _ = bus::send(
                    &done,
                    Done::new(
                        info.index,
                        env.generation,
                        u64::MAX,
                        now_ns(),
                        Done::CONNECTED,
                    ),
                );
                bus::wake(&wake_sup);
            }
            !pending.is_empty() || stopping || stop.load(Ordering::Relaxed)
        });
        if stopping {
            // Reports published before the stop tick are already queued.
            let _ = bus::drain(&reports, |r| pending.push(r));
        }
        for p in &mut ports {
            let q = &mut p.queue;
            bus::drain(&p.sub, |f| q.push_back(f))?;
        }
        for r in &pending {
            if r.cycle > next_cycle {
                lost_rows += r.cycle - next_cycle;
            }
            next_cycle = r.cycle + 1;
            line.clear();
            use std::fmt::Write as _;
            let _ = write!(line, "{},{:?}", r.cycle, r.t_ns as f64 * 1e-9);
            let frames: Vec<Option<Frame>> = ports
                .iter_mut()
                .map(|p| {
                    while p.queue.front().is_some_and(|f| f.cycle < r.cycle) {
                        p.queue.pop_front();
                    }
                    p.queue.front().filter(|f| f.cycle == r.cycle).copied()
                })
                .collect();
            // A value missing in a missed cycle was never produced in time; anywhere else
            // the recorder fell behind and iceoryx2 overwrote it.
            if r.miss_mask == 0 {
                lost_values += frames.iter().filter(|f| f.is_none()).count() as u64;
            }
            for &(k, j) in &cells {
                match &frames[k] {
                    Some(f) => {
                        let src = info.inputs[k].source.as_ref().expect("connected").map[j];
                        let _ = write!(line, ",{:?}", f.values[src]);
                    }
                    None => line.push_str(",NaN"),
                }
            }
            let _ = write!(line, ",{},{}", (r.miss_mask != 0) as u8, r.fallback);
            for &g in &gen_nodes {
                let _ = write!(line, ",{}", r.generations[g]);
            }
            writeln!(out, "{line}")?;
            rows += 1;
            if lockstep {
                bus::send(
                    &done,
                    Done::new(info.index, env.generation, r.cycle, now_ns(), 0),
                )?;
                bus::wake(&wake_sup);
            }
        }
        if stopping || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    out.flush()?;
    if lost_rows > 0 || lost_values > 0 {
        eprintln!(
            "warning: recorder `{}` fell behind: {lost_rows} rows and {lost_values} port samples lost (written as NaN)",
            info.name
        );
    }
    eprintln!("trace: {rows} cycles written to {}", path.display());
    Ok(())
}
