//! `hil bench`: the runtime's deadlines against the machine's own limits — hil, a raw
//! iceoryx2 chain of the same hops and the timer alone, per wait strategy and rate. The
//! arguments are read here; the measurement, its table, JSON and plot are the crate
//! `hil-bench`'s.

use crate::bad;
use hil_bench::raw::Role;
use hil_bench::{BenchOptions, bench as measure};
use hil_runtime::graph::{Mode, RealtimeSetup};
use hil_runtime::kind::Registry;
use hil_runtime::wait::WaitStrategy;
use std::path::PathBuf;
use std::process::ExitCode;

/// `hil bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Graph file (RON; its recorder is left out). Without it: driver → model → driver.
    graph: Option<PathBuf>,
    /// Rates, Hz, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1000.0, 2000.0, 5000.0, 10000.0])]
    rate: Vec<f64>,
    /// Cycles per realtime measurement.
    #[arg(long)]
    cycles: Option<u64>,
    /// Wait strategies, comma-separated: block, spin, hybrid.
    #[arg(long, value_delimiter = ',', default_values_t = ["block".to_string(), "spin".to_string(), "hybrid".to_string()])]
    wait: Vec<String>,
    /// hil's pacings, comma-separated: realtime (the supervisor's tick), driver-clocked
    /// (the driver's own timer).
    #[arg(long, value_delimiter = ',', default_values_t = ["realtime".to_string(), "driver-clocked".to_string()])]
    pacing: Vec<String>,
    /// Pass-through nodes between the benchmark graph's driver and model.
    #[arg(long, default_value_t = 0)]
    nodes: usize,
    /// A short run (seconds): 1 kHz, block, 500 cycles.
    #[arg(long)]
    quick: bool,
    /// SCHED_FIFO priority of every process (1–99), where permitted.
    #[arg(long)]
    priority: Option<i32>,
    /// CPUs to pin every process to, comma-separated.
    #[arg(long, value_delimiter = ',')]
    cpus: Vec<usize>,
    /// CPUs of single nodes, `NODE=CPU` comma-separated (`driver=0,model=1`), in place of
    /// `--cpus` for them. The raw chain's driver and hops take those of their counterparts
    /// in the graph: `driver`, `pass1`…, `model`.
    #[arg(long, value_delimiter = ',')]
    node_cpus: Vec<String>,
    /// Lock every process's memory (mlockall).
    #[arg(long)]
    lock_memory: bool,
    /// Instance name prefix.
    #[arg(long, default_value = "hil-bench")]
    instance: String,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw latency histograms here (PNG or SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// `hil bench-raw`: one process of the raw chain.
#[derive(clap::Args)]
pub struct RawArgs {
    /// `driver` or `hopK`.
    role: String,
    #[arg(long)]
    instance: String,
    #[arg(long)]
    hops: usize,
    #[arg(long)]
    wait: String,
    #[arg(long)]
    priority: Option<i32>,
    #[arg(long, value_delimiter = ',')]
    cpus: Vec<usize>,
    #[arg(long)]
    lock_memory: bool,
}

/// Runs `hil bench`.
pub fn bench(a: &BenchArgs, registry: &Registry) -> ExitCode {
    let mut strategies = Vec::new();
    for w in if a.quick {
        vec!["block".to_string()]
    } else {
        a.wait.clone()
    } {
        match WaitStrategy::by_name(&w) {
            Some(s) => strategies.push(s),
            None => {
                return bad(format!(
                    "--wait {w:?} is not a strategy; give block, spin or hybrid"
                ));
            }
        }
    }
    let mut pacings = Vec::new();
    for p in &a.pacing {
        match Mode::by_name(p).filter(|m| *m != Mode::Lockstep) {
            Some(m) => pacings.push(m),
            None => {
                return bad(format!(
                    "--pacing {p:?} is not a pacing; give realtime or driver-clocked"
                ));
            }
        }
    }
    let rates = if a.quick {
        vec![1000.0]
    } else {
        a.rate.clone()
    };
    if let Some(r) = rates
        .iter()
        .find(|r| !(r.is_finite() && **r > 0.0 && **r <= 100_000.0))
    {
        return bad(format!(
            "--rate {r} is not a rate in Hz between 0 and 100000"
        ));
    }
    if let Some(p) = a.priority
        && !(1..=99).contains(&p)
    {
        return bad(format!(
            "--priority must be a SCHED_FIFO priority 1 to 99, got {p}"
        ));
    }
    // The graph's node names (the benchmark graph's without one), for `--node-cpus`.
    let names: Vec<String> = match &a.graph {
        Some(g) => match crate::load(g, &Default::default()) {
            Ok(g) => g.nodes.iter().map(|n| n.name.clone()).collect(),
            Err(code) => return code,
        },
        None => hil_bench::bench_graph_nodes(a.nodes),
    };
    let mut node_cpus = std::collections::BTreeMap::<String, Vec<usize>>::new();
    for e in &a.node_cpus {
        match e
            .split_once('=')
            .map(|(n, c)| (n.trim(), c.trim().parse::<usize>()))
        {
            Some((n, Ok(c))) if !n.is_empty() => {
                node_cpus.entry(n.to_string()).or_default().push(c)
            }
            _ => {
                return bad(format!(
                    "--node-cpus wants NODE=CPU entries such as driver=0,model=1, got {e:?}"
                ));
            }
        }
    }
    if let Some(n) = node_cpus.keys().find(|n| !names.contains(n)) {
        return bad(format!(
            "--node-cpus names no node `{n}`; the graph's nodes are {}",
            names.join(", ")
        ));
    }
    let realtime =
        (a.priority.is_some() || !a.cpus.is_empty() || !node_cpus.is_empty() || a.lock_memory)
            .then(|| RealtimeSetup {
                priority: a.priority,
                cpus: a.cpus.clone(),
                node_cpus,
                lock_memory: a.lock_memory,
            });
    if a.cycles == Some(0) {
        return bad("--cycles 0 measures nothing: give at least 1 cycle per measurement");
    }
    if rates.is_empty() || strategies.is_empty() || pacings.is_empty() {
        return bad("nothing to measure: give at least one --rate, --wait and --pacing");
    }
    let cycles = a.cycles.unwrap_or(if a.quick { 500 } else { 5000 });
    let opts = BenchOptions {
        graph: a.graph.clone(),
        nodes: a.nodes,
        rates,
        strategies,
        pacings,
        cycles,
        lockstep_cycles: if a.quick { 2000 } else { 20_000 },
        realtime,
        instance: a.instance.clone(),
        scratch: std::env::temp_dir().join("hil-bench"),
    };
    let program = match std::env::current_exe() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let bar = hil_runtime::progress::Progress::new(Some(1), "measurements");
    let mut progress = |label: &str, done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set(done as u64 - 1);
        bar.message(label.to_string());
    };
    let report = match measure(&opts, registry, &program, &mut progress) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(1);
        }
    };
    bar.finish();
    print!("{report}");
    if let Some(p) = &a.json
        && let Err(e) = hil_bench::write_json(&report, p)
    {
        eprintln!("error: {e:#}");
        return ExitCode::from(1);
    }
    if let Some(p) = &a.plot {
        if let Err(e) = hil_bench::plot(&report, p) {
            eprintln!("error: {e:#}");
            return ExitCode::from(1);
        }
        println!("wrote {}", p.display());
    }
    ExitCode::SUCCESS
}

/// Runs one process of the raw chain.
pub fn raw(a: &RawArgs) -> ExitCode {
    let role = match a.role.parse::<Role>() {
        Ok(r) => r,
        Err(e) => return bad(e),
    };
    let Some(w) = WaitStrategy::by_name(&a.wait) else {
        return bad(format!("--wait {:?} is not a strategy", a.wait));
    };
    let rt = (a.priority.is_some() || !a.cpus.is_empty() || a.lock_memory).then(|| RealtimeSetup {
        priority: a.priority,
        cpus: a.cpus.clone(),
        lock_memory: a.lock_memory,
        ..RealtimeSetup::default()
    });
    match hil_bench::raw::process(&a.instance, role, a.hops, w, rt.as_ref()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
