//! `hil`: the command line of the hil runtime. Thin: every subcommand calls a crate.

use clap::{Parser, Subcommand};
use hil_runtime::graph::{Graph, Mode, NodeKind, Overrides};
use hil_runtime::node::{NodeEnv, run_with, stop_flag};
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
    },
    /// Benchmark a graph: lockstep cycles per second and realtime tick-to-actuate latency.
    Bench(BenchArgs),
    /// Compare a real (reference) and an emulated trace: RMS/max error, correlation, delay.
    Compare(hil_tools::compare::CompareArgs),
    /// The impedance an emulated load presents to the actuator, from a multisine trace.
    Impedance(hil_tools::impedance::ImpedanceArgs),
    /// Plot signals of a trace to PNG or SVG.
    Plot(hil_tools::plot::PlotArgs),
    /// Identify J, B, Coulomb friction (and shaft stiffness) of a load from a trace.
    Identify(hil_tools::identify::IdentifyArgs),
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

fn load(path: &std::path::Path, o: &Overrides) -> Result<Graph, ExitCode> {
    let graph = Graph::load_with(path, o).map_err(|e| {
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
        Cmd::Check { graph } => match load(&graph, &Overrides::default()) {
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
            };
            let graph = match load(&a.graph, &o) {
                Ok(g) => g,
                Err(code) => return code,
            };
            let opts = RunOptions {
                instance: a.instance,
                trace: a.trace,
                status: true,
                node_program: None,
            };
            let (summary, code) = match run(&graph, &opts) {
                Ok(s) => (Some(s), ExitCode::SUCCESS),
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
        Cmd::Compare(a) => tool(hil_tools::compare::run(&a)),
        Cmd::Impedance(a) => tool(hil_tools::impedance::run(&a)),
        Cmd::Plot(a) => tool(hil_tools::plot::run(&a)),
        Cmd::Identify(a) => tool(hil_tools::identify::run(&a)),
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
        match &env.info().kind {
            NodeKind::SimRig { .. } => run_with(&env, stop, hil_drivers::sim_rig::SimRig::new),
            NodeKind::Stimulus { .. } => run_with(&env, stop, hil_nodes::stimulus::Stimulus::new),
            NodeKind::LoadModel { .. } => {
                run_with(&env, stop, hil_nodes::load_model::LoadModel::new)
            }
            NodeKind::Recorder { .. } => hil_nodes::recorder::run(&env, stop),
            NodeKind::Exec { .. } => {
                anyhow::bail!("node `{name}` is an Exec node: it runs its own program")
            }
        }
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
    match hil_runtime::bench::bench(&graph, a.cycles, a.rate_hz, &a.instance) {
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
