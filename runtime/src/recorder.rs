//! The `Recorder` kind: writes the trace of the recorded ports ([`crate::trace`]), off the
//! critical path: CSV (with the sidecar `<trace>.meta.json`), or ASAM MDF 4 when the path
//! ends with `.mf4` (the same columns and values, see [`Sink`]).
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
use crate::wait::WaitStrategy;
use anyhow::{Context, Result};
use hil_config::ParamError;
use serde::Deserialize;
use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A `Recorder` node as written in a graph file.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename = "Recorder", deny_unknown_fields)]
pub struct RecorderConfig {
    /// Trace path, relative to the graph file (overridden by `hil run --trace`).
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

/// Whether `path` names an MDF 4 trace (`.mf4`, any case) rather than CSV.
pub fn is_mdf_path(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mf4"))
}

/// Where the rows go.
///
/// CSV: the row as [`TraceLayout::row`] formats it. MDF 4: the same text parsed back into
/// f64 (the CSV form reads back to the same bits, so both formats hold the same values),
/// one record per cycle, the file comment rewritten with the run summary at the end. Only
/// the format the path names is written; an `.mf4` trace has no sidecar (its channels
/// carry their units and comments).
enum Sink {
    Csv(BufWriter<File>),
    Mdf {
        writer: hil_mdf4::Writer<BufWriter<File>>,
        values: Vec<f64>,
        comment: hil_mdf4::Comment,
        flushed: u64,
    },
}

/// Wall-clock interval between flushes of an MDF trace: what a killed run can lose, ns.
const MDF_FLUSH_NS: u64 = 500_000_000;

impl Sink {
    /// The MDF 4 writer for `layout` on `file`: every column an f64 channel with its unit
    /// and meaning, `t` the master, the graph as run and the run's facts in the file
    /// comment.
    fn mdf(file: File, layout: &TraceLayout, env: &NodeEnv, name: &str) -> Result<Sink> {
        let graph = &env.graph;
        let meta: serde_json::Value =
            serde_json::from_str(&layout.meta(graph, &env.instance)).expect("meta is JSON");
        let channels = layout
            .header
            .iter()
            .zip(&layout.units)
            .enumerate()
            .map(|(i, (n, u))| hil_mdf4::Channel {
                name: n.clone(),
                unit: u.clone(),
                comment: meta["columns"][i]["what"]
                    .as_str()
                    .unwrap_or_default()
                    .to_string(),
            })
            .collect();
        let spec = ron::ser::to_string_pretty(&graph.spec, ron::ser::PrettyConfig::default())
            .unwrap_or_else(|e| format!("(the graph could not be written: {e})"));
        let file_name = hil_config::path::clean(&graph.file);
        let mut comment = hil_mdf4::Comment {
            text: format!(
                "hil run of {}\n\nThe graph as run (after command-line overrides):\n{spec}",
                file_name.display()
            ),
            properties: Vec::new(),
        };
        comment.set("format", "hil trace 1");
        comment.set("graph", file_name.display().to_string());
        comment.set("instance", env.instance.clone());
        comment.set("recorder", name);
        comment.set("rate_hz", graph.spec.rate_hz.to_string());
        comment.set("period_s", graph.period().to_string());
        comment.set("mode", format!("{:?}", graph.spec.mode).to_lowercase());
        comment.set("status", "recording");
        let start_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let mdf_layout = hil_mdf4::Layout {
            channels,
            master: layout
                .header
                .iter()
                .position(|h| h == "t")
                .expect("every trace has `t`"),
            group: "cycles".into(),
            group_comment: "one record per cycle k of the run: t = k·T".into(),
            comment: comment.clone(),
            tool: hil_mdf4::Tool {
                id: "hil".into(),
                vendor: "hil project".into(),
                version: env!("CARGO_PKG_VERSION").into(),
                action: format!("recorded by `hil run` (recorder `{name}`)"),
            },
            start_ns,
        };
        let writer = hil_mdf4::Writer::new(BufWriter::with_capacity(1 << 16, file), &mdf_layout)?;
        Ok(Sink::Mdf {
            writer,
            values: Vec::with_capacity(layout.header.len()),
            comment,
            flushed: now_ns(),
        })
    }

    /// Writes the row `line` (formatted by [`TraceLayout::row`]).
    fn row(&mut self, line: &str) -> Result<()> {
        match self {
            Sink::Csv(out) => writeln!(out, "{line}")?,
            Sink::Mdf {
                writer,
                values,
                flushed,
                ..
            } => {
                values.clear();
                for cell in line.split(',') {
                    values.push(cell.parse().expect("the recorder writes numbers"));
                }
                writer.push(values)?;
                let now = now_ns();
                if now.saturating_sub(*flushed) > MDF_FLUSH_NS {
                    writer.flush()?;
                    *flushed = now;
                }
            }
        }
        Ok(())
    }

    /// Ends the trace: CSV flushed; MDF finalized with the run summary in its comment.
    fn finish(self, rows: u64, lost_rows: u64, lost_values: u64) -> Result<()> {
        match self {
            Sink::Csv(mut out) => out.flush()?,
            Sink::Mdf {
                writer,
                mut comment,
                ..
            } => {
                comment.set("status", "finished");
                comment.set("rows", rows.to_string());
                comment.set("lost_rows", lost_rows.to_string());
                comment.set("lost_samples", lost_values.to_string());
                writer.finish(Some(&comment))?;
            }
        }
        Ok(())
    }
}

struct Port {
    sub: bus::Sub<Frame>,
    queue: VecDeque<Frame>,
}

fn record(env: &NodeEnv, stop: Arc<AtomicBool>) -> Result<()> {
    let graph = &env.graph;
    let info = env.info();
    let config: RecorderConfig = config_of(info)?;
    let path = env
        .trace
        .clone()
        .unwrap_or_else(|| graph.path(&config.path));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file =
        File::create(&path).with_context(|| format!("creating trace {}", path.display()))?;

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
    let reporter = Reporter::new(
        &bus,
        info.index,
        env.generation,
        graph.spec.mode == Mode::Lockstep,
    )?;
    let waker = bus.waker(&env.name)?;

    let layout = TraceLayout::new(graph, info);
    let mut sink = if is_mdf_path(&path) {
        Sink::mdf(file, &layout, env, &info.name)
            .with_context(|| format!("writing trace {}", path.display()))?
    } else {
        let mut out = BufWriter::with_capacity(1 << 16, file);
        writeln!(out, "{}", layout.header_line())?;
        let meta = meta_path(&path);
        std::fs::write(&meta, layout.meta(graph, &env.instance))
            .with_context(|| format!("writing {}", meta.display()))?;
        Sink::Csv(out)
    };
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
            if r.cycle > next_cycle {
                lost_rows += r.cycle - next_cycle;
            }
            next_cycle = r.cycle + 1;
            for (slot, p) in frames.iter_mut().zip(ports.iter_mut()) {
                while p.queue.front().is_some_and(|f| f.cycle < r.cycle) {
                    p.queue.pop_front();
                }
                *slot = p.queue.front().filter(|f| f.cycle == r.cycle).copied();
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
    sink.finish(rows, lost_rows, lost_values)
        .with_context(|| format!("finishing trace {}", path.display()))?;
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
