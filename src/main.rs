//! `hil`: the command line of the hil runtime. Thin: every subcommand calls a crate.

mod bench;
mod calibrate;
mod calibrate_rig;
mod campaign;
mod identify;
mod live;
mod run;
mod scope;
mod ui;

use clap::{Parser, Subcommand};
use hil_runtime::graph::{Graph, Overrides};
use hil_runtime::kind::Registry;
use hil_runtime::node_loop::{NodeEnv, stop_flag};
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
    Run(run::RunArgs),
    /// Check a graph file (and the files it references) without starting anything.
    Check {
        /// Graph file (RON).
        graph: PathBuf,
        /// Prefix every device path of hardware drivers with this folder.
        #[arg(long)]
        device_root: Option<PathBuf>,
    },
    /// Benchmark a graph: lockstep cycles per second and realtime tick-to-actuate latency.
    Bench(bench::BenchArgs),
    /// One process of the raw iceoryx2 chain of `hil bench` (started by it, not by hand).
    #[command(hide = true)]
    BenchRaw(bench::RawArgs),
    /// The nodes of a running instance: generation, state, restarts, misses, latency.
    Status(live::StatusArgs),
    /// End a running instance as planned (exit 0, trace complete).
    Stop(live::StopArgs),
    /// The running instances of this user.
    List,
    /// Replace a node's process on a running rig: shadow, warm-up, switch at one cycle.
    Swap(live::SwapArgs),
    /// Change a parameter of a running node at an announced cycle (`hil set emulator.j 4.5e-6`).
    Set(live::SetArgs),
    /// The parameters of a running instance that `hil set` may change.
    Get(live::GetArgs),
    /// A live terminal scope of a running instance's signals, or a snapshot to CSV/PNG.
    Scope(scope::ScopeArgs),
    /// A live web dashboard of a running instance: plots, graph, swap/set/stop (docs/ui.md).
    Ui(ui::UiArgs),
    /// Compare a real (reference) and an emulated trace: RMS/max error, correlation, delay.
    Compare(hil_tools::compare::CompareArgs),
    /// The impedance an emulated load presents to the actuator, from a multisine trace.
    Impedance(hil_tools::impedance::ImpedanceArgs),
    /// Plot signals of a trace to PNG or SVG.
    Plot(hil_tools::plot::PlotArgs),
    /// Identify J, B, Coulomb friction (and shaft stiffness) of a load from a trace, or run
    /// an identification graph first (`--graph`).
    Identify(hil_tools::identify::IdentifyArgs),
    /// Run a test campaign: candidate loads scored, ranked and reported (docs/campaign.md).
    Campaign(campaign::CampaignArgs),
    /// Calibrate a PA228 rig: zero-current DAC offsets, encoder directions, polarity.
    Calibrate(calibrate::CalibrateArgs),
    /// Calibrate the rig's motors: each alone (shaft off) and with a reference disc; write
    /// the rig file with the identified Kt, J, B, Coulomb (docs/calibration.md).
    CalibrateRig(hil_tools::calibrate_rig::CalibrateRigArgs),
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

/// The node kinds this binary runs: the generic ones of the runtime and the domain ones.
pub(crate) fn kinds() -> Registry {
    Registry::new()
        .with::<hil_drivers::sim_rig::SimRigKind>()
        .with::<hil_drivers::pa228_rig::Pa228RigKind>()
        .with::<hil_nodes::stimulus::StimulusKind>()
        .with::<hil_nodes::load_model::LoadModelKind>()
        .with::<hil_nodes::speed_loop::SpeedLoopKind>()
        .with::<hil_nodes::pass::PassKind>()
        .with::<hil_drivers::loopback::LoopbackKind>()
}

/// Loads and checks a graph with the command line's overrides; a bad graph is exit 2 with
/// one sentence naming `file:line:column` (and the flags it was checked with).
fn load(path: &std::path::Path, o: &Overrides) -> Result<Graph, ExitCode> {
    let graph = Graph::load_with(path, o, &kinds()).map_err(|e| {
        let flags = o.flags();
        if flags.is_empty() {
            eprintln!("error: {e}");
        } else {
            eprintln!(
                "error: {e} (the graph was checked with {} from the command line)",
                flags.join(" ")
            );
        }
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
        Cmd::Run(a) => run::run(a),
        Cmd::Bench(a) => bench::bench(&a, &kinds()),
        Cmd::BenchRaw(a) => bench::raw(&a),
        Cmd::Status(a) => live::status(&a),
        Cmd::Stop(a) => live::stop(&a),
        Cmd::List => live::list(),
        Cmd::Swap(a) => live::swap(&a, &kinds()),
        Cmd::Set(a) => live::set(&a, &kinds()),
        Cmd::Get(a) => live::get(&a),
        Cmd::Scope(a) => scope::scope(&a),
        Cmd::Ui(a) => ui::ui(&a),
        Cmd::Compare(a) => tool(hil_tools::compare::run(&a)),
        Cmd::Impedance(a) => tool(hil_tools::impedance::run(&a)),
        Cmd::Plot(a) => tool(hil_tools::plot::run(&a)),
        Cmd::Identify(a) => identify::run(a),
        Cmd::Calibrate(a) => calibrate::run(&a),
        Cmd::CalibrateRig(a) => calibrate_rig::run(a),
        Cmd::Campaign(a) => campaign::run(a),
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
        // The supervisor starts `hil node` without a pre-exec hook (posix_spawn): the
        // parent-death signal is asked for here, for every built-in kind.
        if let Some(pid) = env.supervisor {
            anyhow::ensure!(
                hil_runtime::process::die_with_parent(Some(pid)),
                "the supervisor exited before node `{name}` started"
            );
        }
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

/// Bad input (a file, an argument): `error: MSG` and exit code 2; nothing was started.
pub(crate) fn bad(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

/// A failure at runtime: `error: MSG` and exit code 1.
pub(crate) fn failed(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(1)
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
