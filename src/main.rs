//! `hil`: the command line of the hil runtime. Thin: every subcommand calls a crate.

mod calibrate;
mod live;

use clap::{Parser, Subcommand};
use hil_runtime::graph::{Graph, Mode, Overrides};
use hil_runtime::kind::Registry;
use hil_runtime::node_loop::{NodeEnv, stop_flag};
use hil_runtime::supervisor::{RunOptions, run};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "hil",
    version,
    about = "Hardware-in-the-loop runtime for mechanical load emulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a graph: start its processes, run the cycles, print a summary.
    Run(RunArgs),
    /// Check a graph file (and the files it references) without starting anything.
    Check {
        /// Graph file (RON).
        graph: PathBuf,
        /// Prefix every device path of hardware drivers with this folder.
        #[arg(long)]
        device_root: Option<PathBuf>,
    },
    /// Benchmark a graph: lockstep cycles per second and realtime tick-to-actuate latency.
    Bench(BenchArgs),
    /// The nodes of a running instance: generation, state, restarts, misses, latency.
    Status(live::StatusArgs),
    /// End a running instance as planned (exit 0, trace complete).
    Stop(live::StopArgs),
    /// The running instances of this user.
    List,
    /// Replace a node's process on a running rig: shadow, warm-up, switch at one cycle.
    Swap(live::SwapArgs),
    /// Compare a real (reference) and an emulated trace: RMS/max error, correlation, delay.
    Compare(hil_tools::compare::CompareArgs),
    /// The impedance an emulated load presents to the actuator, from a multisine trace.
    Impedance(hil_tools::impedance::ImpedanceArgs),
    /// Plot signals of a trace to PNG or SVG.
    Plot(hil_tools::plot::PlotArgs),
    /// Calibrate a PA228 rig: zero-current DAC offsets, encoder directions, polarity.
    Calibrate(calibrate::CalibrateArgs),
    /// Run one built-in node (started by `hil run`, not by hand).
    #[command(hide = true)]
    Node {
        /// Instance name (for `ps`; the environment carries the rest).
        #[arg(long)]
        instance: String,
        /// Node name.
        name: String,
    },
}

#[derive(clap::Args)]
struct RunArgs {
    /// Graph file (RON).
    graph: PathBuf,
    /// Override the graph's mode.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    mode: Option<String>,
    /// Run this many cycles.
    #[arg(long, conflicts_with = "duration")]
    cycles: Option<u64>,
    /// Run this long (s of model time).
    #[arg(long)]
    duration: Option<f64>,
    /// Override the cycle rate, Hz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Write the trace here instead of the recorder's path.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Instance name; runs with distinct names never see each other.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Write the summary as JSON here.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Replay the swaps of this log at the cycles it names (lockstep).
    #[arg(long)]
    swaps: Option<PathBuf>,
    /// Prefix every device path of hardware drivers with this folder (a fake sysfs tree).
    #[arg(long)]
    device_root: Option<PathBuf>,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Graph file (RON); its recorder is left out.
    graph: PathBuf,
    /// Cycles per measurement.
    #[arg(long, default_value_t = 10_000)]
    cycles: u64,
    /// Rate of the realtime measurement, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Instance name.
    #[arg(long, default_value = "hil-bench")]
    instance: String,
    /// Write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The node kinds this binary runs: the generic ones of the runtime and the domain ones.
fn kinds() -> Registry {
    Registry::new()
        .with::<hil_drivers::sim_rig::SimRigKind>()
        .with::<hil_drivers::pa228_rig::Pa228RigKind>()
        .with::<hil_nodes::stimulus::StimulusKind>()
        .with::<hil_nodes::load_model::LoadModelKind>()
}

fn load(path: &std::path::Path, o: &Overrides) -> Result<Graph, ExitCode> {
    let graph = Graph::load_with(path, o, &kinds()).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    for w in &graph.warnings {
        eprintln!("warning: {w}");
    }
    Ok(graph)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Check { graph, device_root } => match load(
            &graph,
            &Overrides {
                device_root,
                ..Overrides::default()
            },
        ) {
            Ok(g) => {
                println!(
                    "{}: ok ({} nodes, {} Hz, {:?})",
                    graph.display(),
                    g.nodes.len(),
                    g.spec.rate_hz,
                    g.spec.mode
                );
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
        Cmd::Run(a) => {
            if !hil_runtime::bus::valid_instance(&a.instance) {
                eprintln!(
                    "error: --instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
                    a.instance
                );
                return ExitCode::from(2);
            }
            if let Some(d) = a.duration
                && !(d.is_finite() && d > 0.0)
            {
                eprintln!("error: --duration must be a positive number of seconds, got {d}");
                return ExitCode::from(2);
            }
            let o = Overrides {
                mode: a.mode.as_deref().map(|m| {
                    if m == "lockstep" {
                        Mode::Lockstep
                    } else {
                        Mode::Realtime
                    }
                }),
                rate_hz: a.rate_hz,
                cycles: a.cycles,
                duration: a.duration,
                device_root: a.device_root.clone(),
            };
            let graph = match load(&a.graph, &o) {
                Ok(g) => g,
                Err(code) => return code,
            };
            let mut opts = RunOptions::new(&a.instance);
            opts.trace = a.trace;
            opts.status = true;
            if let Some(log) = &a.swaps {
                if graph.spec.mode != Mode::Lockstep {
                    eprintln!(
                        "error: --swaps replays a swap log in lockstep; add `--mode lockstep`"
                    );
                    return ExitCode::from(2);
                }
                match hil_runtime::swaplog::read(log) {
                    Ok(entries) => opts.replay = entries,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(2);
                    }
                }
            }
            let (summary, code) = match run(&graph, &opts) {
                Ok(s) => {
                    // An interrupted run is not a completed one: 128 + the signal.
                    let code = match s.ended.as_str() {
                        "SIGINT" => ExitCode::from(130),
                        "SIGTERM" => ExitCode::from(143),
                        _ => ExitCode::SUCCESS,
                    };
                    (Some(s), code)
                }
                Err(f) => {
                    eprintln!("error: {f}");
                    (f.summary.map(|s| *s), ExitCode::from(1))
                }
            };
            if let Some(s) = summary {
                println!("{s}");
                if let Some(p) = a.summary_json {
                    let json = serde_json::to_string_pretty(&s).expect("summary serialises");
                    if let Err(e) = std::fs::write(&p, json) {
                        eprintln!("error: cannot write {}: {e}", p.display());
                        return ExitCode::from(1);
                    }
                }
            }
            code
        }
        Cmd::Bench(a) => bench(&a),
        Cmd::Status(a) => live::status(&a),
        Cmd::Stop(a) => live::stop(&a),
        Cmd::List => live::list(),
        Cmd::Swap(a) => live::swap(&a, &kinds()),
        Cmd::Compare(a) => tool(hil_tools::compare::run(&a)),
        Cmd::Impedance(a) => tool(hil_tools::impedance::run(&a)),
        Cmd::Plot(a) => tool(hil_tools::plot::run(&a)),
        Cmd::Calibrate(a) => calibrate::run(&a),
        Cmd::Node { name, .. } => run_node(&name),
    }
}

/// Runs the built-in node `name` of the graph in the environment.
fn run_node(name: &str) -> ExitCode {
    let result = stop_flag().and_then(|stop| {
        let env = NodeEnv::from_env()?;
        anyhow::ensure!(
            env.name == name,
            "node name {name} does not match HIL_NODE {}",
            env.name
        );
        let registry = kinds();
        let kind_name = &env.info().kind;
        let kind = registry
            .get(kind_name)
            .ok_or_else(|| anyhow::anyhow!("node `{name}` has the unknown kind `{kind_name}`"))?;
        kind.run(&env, stop)
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// `hil bench`: lockstep throughput and realtime latency of a graph.
fn bench(a: &BenchArgs) -> ExitCode {
    let graph = match load(&a.graph, &Overrides::default()) {
        Ok(g) => g,
        Err(code) => return code,
    };
    match hil_runtime::bench::bench(&graph, &kinds(), a.cycles, a.rate_hz, &a.instance) {
        Ok(report) => {
            println!("{report}");
            if let Some(p) = &a.json {
                let json = serde_json::to_string_pretty(&report).expect("report serialises");
                if let Err(e) = std::fs::write(p, json) {
                    eprintln!("error: cannot write {}: {e}", p.display());
                    return ExitCode::from(1);
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Exit code of an offline tool: 2 for bad input, 1 for a failure.
fn tool(result: Result<(), hil_tools::ToolError>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
