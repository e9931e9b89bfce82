//! `hil bench` (the crate `hil-bench`, apart from the runtime library): how fast a graph
//! can cycle on this PC without missing deadlines, and what the runtime costs over raw
//! shared memory. The `hil` binary only reads the arguments and calls [`bench`].
//!
//! For every wait strategy and rate, in rotation so that the machine's state is shared:
//! - **hil**: the graph (without its recorder) in realtime, once per pacing asked (the
//!   supervisor's tick, `realtime`; each driver's own timer, `driver-clocked`) —
//!   tick-to-actuate latency from the scheduled cycle start, misses, and per node the
//!   wake-up and compute times;
//! - **raw_iceoryx2**: a chain of the same hops on plain iceoryx2 ([`raw`]);
//! - **timer**: the timer alone ([`timer`]): a miss there is the machine's, not ours.
//!
//! Then lockstep throughput of hil and of the raw chain per strategy, in turns, and their
//! ratio. Without a graph the benchmark graph is a driver → model → driver loop
//! ([`bench_graph`]) with `nodes` extra pass-through nodes. Real-time setup (SCHED_FIFO, CPU affinity, locked memory) is applied
//! where permitted to every process, and reported either way.

pub mod raw;
pub mod timer;

use anyhow::{Result, anyhow};
use hil_runtime::graph::{Graph, Mode, Overrides, RealtimeSetup};
use hil_runtime::kind::Registry;
use hil_runtime::summary::{Latency, NodeTimes, histogram};
use hil_runtime::supervisor::{RunOptions, run};
use hil_runtime::wait::WaitStrategy;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The graph; `None`: the benchmark graph ([`bench_graph`]).
    pub graph: Option<PathBuf>,
    /// Extra pass-through nodes of the benchmark graph.
    pub nodes: usize,
    /// Rates, Hz.
    pub rates: Vec<f64>,
    /// Wait strategies.
    pub strategies: Vec<WaitStrategy>,
    /// The pacings hil runs in (`Realtime`, `DriverClocked`), each in every round.
    pub pacings: Vec<Mode>,
    /// Cycles per realtime measurement.
    pub cycles: u64,
    /// Cycles per lockstep measurement.
    pub lockstep_cycles: u64,
    /// Real-time setup of every process, if asked.
    pub realtime: Option<RealtimeSetup>,
    /// Instance name prefix (each measurement runs under its own).
    pub instance: String,
    /// Where the graph of a run without one is written.
    pub scratch: PathBuf,
}

/// One row of results.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// `hil`, `raw_iceoryx2` or `timer`.
    pub kind: String,
    /// `block`, `spin` or `hybrid`.
    pub strategy: String,
    /// What starts each cycle: `realtime` (hil's supervisor; the raw chain's ticker, which
    /// does the same), `driver-clocked` (hil's driver's own timer), `timer` (the timer
    /// alone).
    pub pacing: String,
    /// Rate, Hz.
    pub rate_hz: f64,
    /// Cycles measured.
    pub cycles: u64,
    /// Cycles not actuated by their deadline (timer: wake-ups later than the deadline). For
    /// hil, its missed cycles and the cycles it skipped after a stall: the raw chain and
    /// the timer run those late, one after the other, and count each.
    pub misses: u64,
    /// hil only: of `misses`, the cycles skipped after a stall (never started).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<u64>,
    /// Median latency, µs (hil and raw: tick to actuate; timer: wake-up).
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// Standard deviation, µs.
    pub jitter_us: f64,
    /// hil only: p50 over the raw chain's p50 (same strategy and rate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overhead_p50: Option<f64>,
    /// hil only: p99 over the raw chain's p99.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overhead_p99: Option<f64>,
    /// hil only: per node, wake-up after the cycle start and compute time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nodes: Option<BTreeMap<String, NodeTimes>>,
    /// The latency histogram: (upper edge of a log bin, µs; count).
    pub histogram: Vec<(f64, u64)>,
}

/// Lockstep throughput.
#[derive(Debug, Clone, Serialize)]
pub struct LockstepResult {
    /// `hil` or `raw_iceoryx2`.
    pub kind: String,
    /// Wait strategy.
    pub strategy: String,
    /// Cycles measured.
    pub cycles: u64,
    /// Cycles per second.
    pub cycles_per_s: f64,
    /// hil only: its cycles per second over the raw chain's, measured in turns with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub of_raw: Option<f64>,
}

/// The whole report, as `--json` writes it.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// What ran: the graph file, or `benchmark graph (N pass-through nodes)`.
    pub graph: String,
    /// The machine: CPU model, cores, kernel.
    pub machine: String,
    /// Deadline after the cycle start, as a fraction of the period.
    pub deadline_fraction: f64,
    /// The real-time setup asked for and what came of it.
    pub realtime: String,
    /// Realtime results, one per (kind, strategy, rate).
    pub results: Vec<BenchResult>,
    /// Lockstep throughput, one per (kind, strategy).
    pub lockstep: Vec<LockstepResult>,
    /// Per strategy and hil's pacing (`hybrid/driver-clocked`), the highest rate at which
    /// hil missed no more than twice as often as the timer alone (`null`: none of the
    /// rates).
    pub highest_rate: BTreeMap<String, Option<f64>>,
    /// Measurements left out, each with the reason.
    pub skipped: Vec<String>,
}

/// The benchmark graph: a driver, `nodes` pass-through nodes and a model in a loop back to
/// the driver, at 1 kHz with the deadline at 95 % of the period.
pub fn bench_graph(nodes: usize) -> String {
    let mut n = String::from("        \"driver\": Loopback(),\n        \"model\": Pass(),\n");
    let mut c = String::new();
    let mut from = "driver.out".to_string();
    for k in 1..=nodes {
        n += &format!("        \"pass{k}\": Pass(),\n");
        c += &format!("        (from: \"{from}\", to: \"pass{k}.in\"),\n");
        from = format!("pass{k}.out");
    }
    c += &format!("        (from: \"{from}\", to: \"model.in\"),\n");
    c += "        (from: \"model.out\", to: \"driver.in\"),\n";
    format!(
        "// The benchmark graph of `hil bench`: driver → {nodes} pass-through node(s) → model → driver.\nGraph(\n    rate_hz: 1000.0,\n    deadline_fraction: 0.95,\n    mode: Realtime,\n    overrun: (policy: Warn, grace_cycles: 0),\n    nodes: {{\n{n}    }},\n    connections: [\n{c}    ],\n)\n"
    )
}

/// The node of the benchmark graph that raw chain process `role` (of `hops` hops) stands
/// for: `driver`, `pass1`…, and `model` for the last hop.
pub fn counterpart(role: raw::Role, hops: usize) -> String {
    match role {
        raw::Role::Driver => "driver".to_string(),
        raw::Role::Hop(k) if k == hops => "model".to_string(),
        raw::Role::Hop(k) => format!("pass{k}"),
    }
}

/// The node names of the benchmark graph with `nodes` pass-through nodes.
pub fn bench_graph_nodes(nodes: usize) -> Vec<String> {
    std::iter::once(raw::Role::Driver)
        .chain((1..=nodes + 1).map(raw::Role::Hop))
        .map(|r| counterpart(r, nodes + 1))
        .collect()
}

/// Rounds a measurement of `cycles` is split into: one per 2000 cycles, at most 20 (at
/// 1 kHz a quiet or a noisy spell of this VM lasts seconds: shorter turns spread it over
/// the three kinds more evenly).
fn rounds(cycles: u64) -> u64 {
    (cycles / 2000).clamp(1, 20)
}

/// The cycles of round `round` (0-based) of `rounds`: equal shares, the rest in the last.
fn round_cycles(cycles: u64, rounds: u64, round: u64) -> u64 {
    let share = cycles / rounds;
    if round + 1 == rounds {
        cycles - share * (rounds - 1)
    } else {
        share
    }
}

fn result(
    kind: &str,
    pacing: &str,
    strategy: &WaitStrategy,
    rate: f64,
    cycles: u64,
    misses: u64,
    h: &hdrhistogram::Histogram<u64>,
) -> BenchResult {
    let l = Latency::of(h);
    BenchResult {
        kind: kind.into(),
        strategy: strategy.name().into(),
        pacing: pacing.into(),
        rate_hz: rate,
        cycles,
        misses,
        p50_us: l.p50_us,
        p90_us: l.p90_us,
        p99_us: l.p99_us,
        p999_us: l.p999_us,
        max_us: l.max_us,
        jitter_us: l.stddev_us,
        skipped: None,
        overhead_p50: None,
        overhead_p99: None,
        nodes: None,
        histogram: hil_runtime::summary::bins(h),
    }
}

fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    format!("{model}, {cores} CPUs, Linux {kernel}")
}

/// Runs the benchmark; `progress(label, done, total)` is called before each measurement;
/// `raw_program` runs the raw chain's processes (`hil bench-raw ...`).
pub fn bench(
    opts: &BenchOptions,
    registry: &Registry,
    raw_program: &Path,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<BenchReport> {
    let (file, what) = match &opts.graph {
        Some(g) => (g.clone(), g.display().to_string()),
        None => {
            std::fs::create_dir_all(&opts.scratch)?;
            let p = opts.scratch.join(format!("{}-graph.ron", opts.instance));
            std::fs::write(&p, bench_graph(opts.nodes))?;
            (
                p,
                format!("benchmark graph ({} pass-through nodes)", opts.nodes),
            )
        }
    };
    let base = Graph::load(&file, registry).map_err(|e| anyhow!("{e}"))?;
    let base = without_recorder(&base);
    let hops = base
        .nodes
        .iter()
        .filter(|n| !n.is_driver() && !n.is_recorder())
        .count()
        .max(1);
    let deadline_fraction = base.deadline_ns() as f64 / base.period_ns() as f64;
    // The setup asked for, else the graph's own: hil's processes run under it, and so do
    // the raw chain's counterparts.
    let setup = opts.realtime.clone().or_else(|| base.spec.realtime.clone());
    let realtime = match &setup {
        None => "none asked (SCHED_OTHER, no pinning, memory not locked)".to_string(),
        Some(rt) => {
            let w = hil_runtime::rt::apply(rt);
            if w.is_empty() {
                format!("{}: applied", hil_runtime::rt::describe(rt))
            } else {
                format!(
                    "{}: not permitted here ({})",
                    hil_runtime::rt::describe(rt),
                    w.join("; ")
                )
            }
        }
    };
    let rounds = rounds(opts.cycles);
    let kinds = opts.pacings.len() + 2;
    let total = opts.strategies.len() * (opts.rates.len() * kinds * rounds as usize + 2);
    let cpus = setup
        .as_ref()
        .map(|r| r.cpus.len())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    // The graph's processes and the supervisor.
    let processes = base.nodes.len() + 1;
    let mut skipped = Vec::new();
    let mut step = 0usize;
    let mut results = Vec::new();
    let mut lockstep = Vec::new();
    let mut highest = BTreeMap::new();
    let mut n = 0u32;
    let mut inst = || {
        n += 1;
        format!("{}-{n}", opts.instance)
    };
    // hil on the graph with `o` (and the real-time setup asked), quietly, no control plane.
    let run_hil = |o: Overrides, instance: &str| -> Result<hil_runtime::summary::Summary> {
        let o = Overrides {
            realtime: opts.realtime.clone(),
            ..o
        };
        let g = base
            .clone()
            .with_overrides(&o, registry)
            .map_err(|e| anyhow!("{e}"))?;
        let mut ro = RunOptions::new(instance);
        ro.control = false;
        ro.quiet = true;
        run(&g, &ro).map_err(|f| anyhow!("{f}"))
    };
    // The raw chain of the same hops under `instance` (rate 0: lockstep), its files
    // removed after it.
    let run_raw = |instance: &str, w: &WaitStrategy, rate: f64, cycles: u64, deadline_ns: u64| {
        let r = raw::run(instance, hops, *w, rate, cycles, deadline_ns, |role| {
            spawn_raw(raw_program, instance, role, hops, w, setup.as_ref())
        });
        hil_runtime::bus::purge(instance);
        r
    };
    for w in &opts.strategies {
        let sname = w.name();
        let mut best: Vec<Option<f64>> = vec![None; opts.pacings.len()];
        for &rate in &opts.rates {
            let period_ns = (1e9 / rate).round() as u64;
            let deadline_ns = (deadline_fraction * period_ns as f64).round() as u64;
            // hil, the raw chain and the timer take turns in rounds, so that the machine's
            // slower and quieter spells (on a VM they last seconds) fall on all three alike.
            // Per pacing: the histograms, cycles, missed and skipped cycles.
            let mut hil_runs: Vec<(Option<hil_runtime::summary::Histograms>, u64, u64, u64)> =
                vec![(None, 0, 0, 0); opts.pacings.len()];
            let (mut raw_h, mut raw_misses) = (histogram(), 0);
            let (mut timer_h, mut timer_misses) = (histogram(), 0);
            for round in 0..rounds {
                let cycles = round_cycles(opts.cycles, rounds, round);
                let of = if rounds > 1 {
                    format!(", round {}/{rounds}", round + 1)
                } else {
                    String::new()
                };
                for (pacing, acc) in opts.pacings.iter().zip(&mut hil_runs) {
                    step += 1;
                    let pname = pacing.name();
                    progress(&format!("hil {pname}, {sname}, {rate} Hz{of}"), step, total);
                    let s = run_hil(
                        Overrides {
                            mode: Some(*pacing),
                            rate_hz: Some(rate),
                            cycles: Some(cycles),
                            wait: Some(*w),
                            ..Overrides::default()
                        },
                        &inst(),
                    )?;
                    acc.1 += s.cycles;
                    acc.2 += s.missed_cycles;
                    acc.3 += s.skipped_cycles;
                    let h = s
                        .histograms
                        .ok_or_else(|| anyhow!("the run kept no histograms"))?;
                    match &mut acc.0 {
                        Some(all) => all.add(&h),
                        None => acc.0 = Some(h),
                    }
                }
                // The raw chain, same hops.
                step += 1;
                progress(
                    &format!("raw iceoryx2, {sname}, {rate} Hz{of}"),
                    step,
                    total,
                );
                let r = run_raw(&inst(), w, rate, cycles, deadline_ns)?;
                let _ = raw_h.add(&r.latency);
                raw_misses += r.misses;
                // The timer alone.
                step += 1;
                progress(&format!("timer, {sname}, {rate} Hz{of}"), step, total);
                let t = timer::run(rate, cycles, deadline_ns, w.timer_spin_ns());
                let _ = timer_h.add(&t.latency);
                timer_misses += t.misses;
            }
            let raw = result(
                "raw_iceoryx2",
                "realtime",
                w,
                rate,
                opts.cycles,
                raw_misses,
                &raw_h,
            );
            let timer = result(
                "timer",
                "timer",
                w,
                rate,
                opts.cycles,
                timer_misses,
                &timer_h,
            );
            for ((pacing, (h, cycles, missed, skipped)), best) in
                opts.pacings.iter().zip(hil_runs).zip(&mut best)
            {
                let h = h.ok_or_else(|| anyhow!("no rounds"))?;
                let mut hil = result(
                    "hil",
                    pacing.name(),
                    w,
                    rate,
                    cycles,
                    missed + skipped,
                    &h.latency,
                );
                hil.skipped = Some(skipped);
                hil.nodes = Some(h.node_times());
                if raw.p50_us > 0.0 {
                    hil.overhead_p50 = Some(hil.p50_us / raw.p50_us);
                    hil.overhead_p99 = Some(hil.p99_us / raw.p99_us);
                }
                if hil.misses <= 2 * timer.misses {
                    *best = Some(best.map_or(rate, |b: f64| b.max(rate)));
                }
                results.push(hil);
            }
            results.extend([raw, timer]);
        }
        for (pacing, best) in opts.pacings.iter().zip(best) {
            highest.insert(format!("{sname}/{}", pacing.name()), best);
        }
        // Lockstep throughput. Spinning processes hand the cycle on only when the scheduler
        // preempts one (every few ms) once there are more of them than CPUs.
        if *w == WaitStrategy::Spin && processes > cpus {
            skipped.push(format!(
                "lockstep, spin: {processes} spinning processes on {cpus} CPUs hand the cycle \
                 on only at the scheduler's preemptions"
            ));
            step += 2;
            continue;
        }
        // hil and the raw chain take turns in three rounds, as in realtime; each figure is
        // its rounds' cycles over their wall time.
        const LOCKSTEP_ROUNDS: u64 = 3;
        let (mut hil_s, mut raw_s) = (0.0, 0.0);
        let (mut hil_n, mut raw_n) = (0u64, 0u64);
        step += 1;
        progress(
            &format!("hil and raw iceoryx2 lockstep, {sname}"),
            step,
            total,
        );
        for round in 0..LOCKSTEP_ROUNDS {
            let cycles = round_cycles(opts.lockstep_cycles, LOCKSTEP_ROUNDS, round);
            let s = run_hil(
                Overrides {
                    mode: Some(Mode::Lockstep),
                    cycles: Some(cycles),
                    wait: Some(*w),
                    ..Overrides::default()
                },
                &inst(),
            )?;
            hil_n += s.cycles;
            hil_s += s.cycles as f64 / s.rate_hz.max(1e-9);
            let r = run_raw(&inst(), w, 0.0, cycles, 0)?;
            raw_n += cycles;
            raw_s += cycles as f64 / r.rate.max(1e-9);
        }
        step += 1;
        let (hil_rate, raw_rate) = (hil_n as f64 / hil_s, raw_n as f64 / raw_s);
        lockstep.push(LockstepResult {
            kind: "hil".into(),
            strategy: sname.into(),
            cycles: hil_n,
            cycles_per_s: hil_rate,
            of_raw: Some(hil_rate / raw_rate),
        });
        lockstep.push(LockstepResult {
            kind: "raw_iceoryx2".into(),
            strategy: sname.into(),
            cycles: raw_n,
            cycles_per_s: raw_rate,
            of_raw: None,
        });
    }
    Ok(BenchReport {
        graph: what,
        machine: machine(),
        deadline_fraction,
        realtime,
        results,
        lockstep,
        highest_rate: highest,
        skipped,
    })
}

fn spawn_raw(
    program: &Path,
    instance: &str,
    role: raw::Role,
    hops: usize,
    w: &WaitStrategy,
    rt: Option<&RealtimeSetup>,
) -> Result<std::process::Child> {
    use std::os::unix::process::CommandExt;
    let mut c = std::process::Command::new(program);
    c.arg("bench-raw")
        .arg("--instance")
        .arg(instance)
        .arg("--hops")
        .arg(hops.to_string())
        .arg("--wait")
        .arg(w.name());
    match role {
        raw::Role::Driver => c.arg("driver"),
        raw::Role::Hop(k) => c.arg(format!("hop{k}")),
    };
    if let Some(rt) = rt {
        if let Some(p) = rt.priority {
            c.arg("--priority").arg(p.to_string());
        }
        // The CPUs of the role's counterpart in the benchmark graph, else every process's.
        let cpus = rt.cpus_of(Some(&counterpart(role, hops)));
        if !cpus.is_empty() {
            let cpus: Vec<String> = cpus.iter().map(|c| c.to_string()).collect();
            c.arg("--cpus").arg(cpus.join(","));
        }
        if rt.lock_memory {
            c.arg("--lock-memory");
        }
    }
    // SAFETY: the pre-exec hook only calls async-signal-safe prctl.
    unsafe {
        c.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    c.stdin(std::process::Stdio::null())
        .spawn()
        .map_err(|e| anyhow!("cannot start the raw chain: {e}"))
}

fn without_recorder(graph: &Graph) -> Graph {
    let mut g = graph.clone();
    let recorders: Vec<String> = g
        .nodes
        .iter()
        .filter(|n| n.is_recorder())
        .map(|n| n.name.clone())
        .collect();
    g.spec.nodes.retain(|name, _| !recorders.contains(name));
    g.spec.record = Default::default();
    g
}

/// Writes `report` as JSON (`hil bench --json`) to `path`.
pub fn write_json(report: &BenchReport, path: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(report).expect("the report serialises");
    std::fs::write(path, json).map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

/// Draws the latency histograms of `report` (`hil bench --plot`) to `path`, PNG or SVG:
/// one panel per wait strategy and rate, one histogram per kind with its misses.
pub fn plot(report: &BenchReport, path: &Path) -> Result<()> {
    use hil_tools::latency::{Histogram, plot};
    let mut panels: Vec<(String, Vec<Histogram>)> = Vec::new();
    for r in &report.results {
        let title = format!("{}, {} Hz", r.strategy, r.rate_hz);
        if panels.last().is_none_or(|(t, _)| *t != title) {
            panels.push((title.clone(), Vec::new()));
        }
        let label = match r.kind.as_str() {
            "hil" => format!("hil {} ({} misses)", r.pacing, r.misses),
            _ => format!("{} ({} misses)", r.kind, r.misses),
        };
        panels.last_mut().expect("pushed").1.push(Histogram {
            label,
            bins: r.histogram.clone(),
        });
    }
    plot(path, &format!("hil bench: {}", report.graph), &panels).map_err(|e| anyhow!("{e}"))
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "bench of {} on {}", self.graph, self.machine)?;
        writeln!(
            f,
            "deadline {:.0} % of the period; real-time setup: {}",
            self.deadline_fraction * 100.0,
            self.realtime
        )?;
        let mut strategy = "";
        for r in &self.results {
            if r.strategy != strategy {
                strategy = &r.strategy;
                writeln!(
                    f,
                    "\nwait strategy {strategy}, {} cycles a measurement",
                    r.cycles
                )?;
                writeln!(
                    f,
                    "  {:>8} {:<13} {:<14} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}  overhead p50/p99",
                    "rate",
                    "kind",
                    "pacing",
                    "p50 µs",
                    "p90 µs",
                    "p99 µs",
                    "p99.9",
                    "max µs",
                    "jitter",
                    "misses"
                )?;
            }
            let first_of_rate = self
                .results
                .iter()
                .find(|q| q.strategy == r.strategy && q.rate_hz == r.rate_hz)
                .is_some_and(|q| std::ptr::eq(q, r));
            let rate = if first_of_rate {
                format!("{} Hz", r.rate_hz)
            } else {
                String::new()
            };
            let mut over = match (r.overhead_p50, r.overhead_p99) {
                (Some(a), Some(b)) => format!("  {a:.2} / {b:.2}"),
                _ => String::new(),
            };
            if let Some(n) = r.skipped.filter(|&n| n > 0) {
                over += &format!("  ({n} of the misses skipped after a stall)");
            }
            writeln!(
                f,
                "  {:>8} {:<13} {:<14} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>7.1} {:>7}{over}",
                rate,
                r.kind,
                r.pacing,
                r.p50_us,
                r.p90_us,
                r.p99_us,
                r.p999_us,
                r.max_us,
                r.jitter_us,
                r.misses
            )?;
        }
        writeln!(
            f,
            "\nlockstep throughput (hil and the raw chain in turns, 3 rounds)"
        )?;
        for l in &self.lockstep {
            let of = l
                .of_raw
                .map_or(String::new(), |r| format!(", {r:.2} of the raw chain's"));
            writeln!(
                f,
                "  {:<6} {:<13} {:>10.0} cycles/s ({} cycles{of})",
                l.strategy, l.kind, l.cycles_per_s, l.cycles
            )?;
        }
        for s in &self.skipped {
            writeln!(f, "  skipped: {s}")?;
        }
        for (s, r) in &self.highest_rate {
            match r {
                Some(r) => writeln!(
                    f,
                    "highest rate with no more than twice the timer's misses, {s}: {r} Hz"
                )?,
                None => writeln!(
                    f,
                    "highest rate with no more than twice the timer's misses, {s}: none of these"
                )?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_share_the_cycles() {
        assert_eq!(rounds(500), 1);
        assert_eq!(rounds(5000), 2);
        assert_eq!(rounds(20_000), 10);
        assert_eq!(rounds(100_000), 20);
        for cycles in [500, 5001, 100_003] {
            let r = rounds(cycles);
            let all: u64 = (0..r).map(|k| round_cycles(cycles, r, k)).sum();
            assert_eq!(all, cycles);
        }
        assert_eq!(round_cycles(5001, 2, 0), 2500);
        assert_eq!(round_cycles(5001, 2, 1), 2501);
    }
}
