//! `hil identify`: with `--trace`, the offline fit of `hil_tools::identify`; with `--graph`,
//! run the graph's excitation on the rig first, then the same fit on the trace it recorded.
//!
//! This lives in the binary, not in `hil_tools`: running a graph needs the node kinds that
//! the binary registers (and the runtime), whereas the tools crate only reads traces. What
//! is here is the glue: which columns and which rig file the graph implies, a check of the
//! excitation against the current limit, the run, and the call to the fit.

use crate::bad;
use crate::{kinds, load, tool};
use hil_config::{Locator, ParamError};
use hil_models::rig::RigParams;
use hil_nodes::speed_loop::{SpeedLoopConfig, SpeedLoopKind, plant_of};
use hil_nodes::stimulus::{StimulusConfig, StimulusKind};
use hil_runtime::graph::{Graph, Mode, NodeInfo, Overrides};
use hil_runtime::kind::{BuiltIn, config_of};
use hil_runtime::supervisor::{RunOptions, run as supervise};
use hil_tools::identify::IdentifyArgs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// What an identification graph implies for the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// The `SpeedLoop` node.
    pub speed: String,
    /// The rig node whose sensors the loop reads.
    pub rig: String,
    /// Trace column of the measured actuator current (`rig.sensors.i1`), A.
    pub current: String,
    /// Trace column of the actuator encoder count (`rig.sensors.count1`).
    pub angle: String,
    /// The speed loop's rig file: Kt, the encoder, and the known parts subtracted.
    pub rig_file: PathBuf,
}

/// An error at the node `name`'s entry in the graph file.
fn at_node(loc: &Locator, name: &str, msg: String) -> ParamError {
    loc.at_literal("nodes", name, 0, msg)
}

/// The node an input `port` of `node` is connected to, with the producer's port name.
fn source<'g>(graph: &'g Graph, node: &NodeInfo, port: &str) -> Option<(&'g NodeInfo, String)> {
    let s = node
        .inputs
        .iter()
        .find(|i| i.name == port)?
        .source
        .as_ref()?;
    Some((&graph.nodes[s.node], s.port.clone()))
}

/// Reads the study out of a checked graph: its one `SpeedLoop` node, the rig driver feeding
/// it and driven by it, the recorder and the trace columns of the current and the angle,
/// and checks the excitation on the loop's `ff` against half the current limit. Errors are
/// positioned in the graph file and say what to add.
pub fn study(graph: &Graph) -> Result<Study, ParamError> {
    let src = hil_config::read_source(&graph.file)?;
    let loc = Locator::new(&graph.file, &src);
    let example = "see graphs/identify_load.ron";
    let loops: Vec<&NodeInfo> = graph
        .nodes
        .iter()
        .filter(|n| n.kind == SpeedLoopKind::NAME)
        .collect();
    let sl = match loops.as_slice() {
        [] => {
            return Err(loc.at_key(
                "nodes",
                format!(
                    "this graph has no `SpeedLoop` node; `hil identify --graph` needs one to run the excitation (plateaus under the speed loop, a stimulus on its `ff`) and to know the rig file, {example}"
                ),
            ));
        }
        [one] => *one,
        [first, second, ..] => {
            return Err(at_node(
                &loc,
                &second.name,
                format!(
                    "this graph has more than one `SpeedLoop` node (`{}`, `{}`); an identification runs one",
                    first.name, second.name
                ),
            ));
        }
    };
    let name = &sl.name;
    let (rig, port) = source(graph, sl, "sensors").ok_or_else(|| {
        at_node(
            &loc,
            name,
            format!(
                "the `sensors` input of speed loop `{name}` is not connected; add `(from: \"rig.sensors\", to: \"{name}.sensors\")` to `connections`"
            ),
        )
    })?;
    if !rig.is_driver() {
        return Err(at_node(
            &loc,
            name,
            format!(
                "speed loop `{name}` reads its sensors from `{}` ({}), not from a rig driver; connect a rig's `sensors` (SimRig or Pa228Rig)",
                rig.name, rig.kind
            ),
        ));
    }
    let driven = rig
        .inputs
        .iter()
        .find(|i| i.name == "u1")
        .and_then(|i| i.source.as_ref())
        .is_some_and(|s| graph.nodes[s.node].name == *name && s.port == "cmd");
    if !driven {
        return Err(at_node(
            &loc,
            &rig.name,
            format!(
                "the actuator input `{r}.u1` is not driven by the speed loop; add `(from: \"{name}.cmd\", to: \"{r}.u1\")` to `connections`",
                r = rig.name
            ),
        ));
    }
    let recorded = format!("{}.{port}", rig.name);
    let has = |s: &str| {
        rig.outputs
            .iter()
            .any(|o| o.name == port && o.signals.iter().any(|x| x == s))
    };
    if !(has("i1") && has("count1")) {
        return Err(at_node(
            &loc,
            &rig.name,
            format!(
                "output `{recorded}` of `{}` has no `i1` (measured current) and `count1` (encoder count) to identify from",
                rig.name
            ),
        ));
    }
    if !graph.nodes.iter().any(|n| n.is_recorder()) {
        return Err(loc.at_key(
            "nodes",
            format!(
                "this graph has no `Recorder` node, so the run leaves no trace to fit; add `\"recorder\": Recorder(path: \"../out/identify.csv\")` and record `{recorded}`"
            ),
        ));
    }
    let column = |signal: &str, what: &str| -> Result<String, ParamError> {
        let target = format!("{recorded}.{signal}");
        if graph.spec.record.ports.contains(&recorded) {
            return Ok(target);
        }
        match graph.spec.record.columns.iter().find(|(_, t)| **t == target) {
            Some((alias, _)) => Ok(alias.clone()),
            None => Err(loc.at_key(
                "record",
                format!(
                    "the trace would not hold `{target}` ({what}, which the fit needs); add \"{recorded}\" to `record.ports`"
                ),
            )),
        }
    };
    let current = column("i1", "the measured actuator current")?;
    let angle = column("count1", "the actuator encoder count")?;
    let cfg: SpeedLoopConfig = config_of(sl).map_err(|e| at_node(&loc, name, e.to_string()))?;
    let rig_file = hil_config::path::clean(&graph.path(&cfg.rig));
    check_excitation(graph, &loc, sl, &rig_file)?;
    Ok(Study {
        speed: name.clone(),
        rig: rig.name.clone(),
        current,
        angle,
        rig_file,
    })
}

/// The excitation a `Stimulus` puts on the loop's `ff` over the run must peak within half
/// the current limit (the other half is the loop's and friction's), as
/// `IdentificationPlan::check` asks of a plan. Other producers are not known here.
fn check_excitation(
    graph: &Graph,
    loc: &Locator,
    sl: &NodeInfo,
    rig_file: &Path,
) -> Result<(), ParamError> {
    let Some((drive, _)) = source(graph, sl, "ff") else {
        return Ok(());
    };
    if drive.kind != StimulusKind::NAME {
        return Ok(());
    }
    let cfg: StimulusConfig =
        config_of(drive).map_err(|e| at_node(loc, &drive.name, e.to_string()))?;
    let mut signal = cfg.signal.build(&graph.dir)?;
    let rp = RigParams::load(rig_file)?;
    let dt = graph.period();
    let (plant, _, _) = plant_of(&rp, dt);
    let cycles = graph.cycles().unwrap_or(0);
    // The stimulus publishes signal(k·T) in cycle k: this is exactly what the loop adds.
    let (k_peak, peak) = (0..cycles)
        .map(|k| (k, signal.value(k as f64 * dt).abs()))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    let half = 0.5 * plant.i_limit;
    if peak > half {
        let at = loc
            .literal_in(&drive.name, loc.key("nodes").unwrap_or(0), loc.src.len(), 0)
            .and_then(|o| loc.key_after("signal", o))
            .unwrap_or(0);
        return Err(loc.at(
            at,
            format!(
                "the excitation of `{}` on `{}.ff` peaks at {peak:.3} A (at {:.3} s), more than half the current limit ({half:.3} A) of {}; lower its amplitude",
                drive.name,
                sl.name,
                k_peak as f64 * dt,
                rig_file.display()
            ),
        ));
    }
    Ok(())
}

/// Runs `hil identify`.
pub fn run(a: IdentifyArgs) -> ExitCode {
    let Some(graph_path) = a.graph.clone() else {
        return tool(hil_tools::identify::run(&a));
    };
    if !hil_runtime::bus::valid_instance(&a.instance) {
        return bad(format!(
            "--instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
            a.instance
        ));
    }
    let graph = match load(&graph_path, &Overrides::default()) {
        Ok(g) => g,
        Err(code) => return code,
    };
    // A simulation study runs as fast as it can; a hardware rig runs on the wall clock.
    let simulated = graph
        .nodes
        .iter()
        .filter(|n| n.is_driver())
        .all(|n| n.kind == hil_drivers::sim_rig::SimRigKind::NAME);
    let graph = if simulated && graph.spec.mode != Mode::Lockstep {
        let o = Overrides {
            mode: Some(Mode::Lockstep),
            ..Overrides::default()
        };
        match graph.with_overrides(&o, &kinds()) {
            Ok(g) => g,
            Err(e) => return bad(e),
        }
    } else {
        graph
    };
    let s = match study(&graph) {
        Ok(s) => s,
        Err(e) => return bad(e),
    };
    println!(
        "identify: running {} ({:?}, {} cycles at {} Hz): speed loop `{}` on rig `{}`",
        graph_path.display(),
        graph.spec.mode,
        graph.cycles().unwrap_or(0),
        graph.spec.rate_hz,
        s.speed,
        s.rig
    );
    let summary = if a.in_process {
        if graph.spec.mode != Mode::Lockstep {
            return bad(format!(
                "--in-process runs lockstep only, and {} drives hardware on the wall clock; leave out --in-process",
                graph_path.display()
            ));
        }
        let stop = match hil_runtime::supervisor::signal_flag() {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: {e:#}");
                return ExitCode::from(1);
            }
        };
        match hil_runtime::inprocess::run(
            &graph,
            &kinds(),
            &a.instance,
            a.trace_out.as_deref(),
            &stop,
        ) {
            Ok(summary) => summary,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(e.exit_code() as u8);
            }
        }
    } else {
        let mut opts = RunOptions::new(&a.instance);
        opts.trace = a.trace_out.clone();
        opts.status = true;
        match supervise(&graph, &opts) {
            Ok(summary) => summary,
            Err(f) => {
                if let Some(summary) = &f.summary {
                    println!("{summary}");
                }
                eprintln!("error: {f}");
                return ExitCode::from(f.exit_code() as u8);
            }
        }
    };
    println!("{summary}");
    match summary.ended.as_str() {
        "SIGINT" => return ExitCode::from(130),
        "SIGTERM" => return ExitCode::from(143),
        _ => {}
    }
    if summary.fallback_cycles > 0 {
        eprintln!(
            "warning: {} cycles fell back at the deadline; the trace records what was applied, but the excitation was not the one planned there",
            summary.fallback_cycles
        );
    }
    let Some(trace) = summary.trace.as_ref().map(PathBuf::from) else {
        eprintln!("error: the run wrote no trace");
        return ExitCode::from(1);
    };
    let mut fit = a.clone();
    fit.current.get_or_insert(s.current.clone());
    if fit.angle.is_none() && fit.speed.is_none() {
        fit.angle = Some(s.angle.clone());
    }
    fit.rig.get_or_insert(s.rig_file.clone());
    println!(
        "identify: fitting {}: current `{}`, {} `{}` (the sensors of `{}` that `{}` reads), rig file {} (of `{}`)",
        trace.display(),
        fit.current.as_deref().unwrap_or_default(),
        if fit.angle.is_some() {
            "angle"
        } else {
            "speed"
        },
        fit.angle
            .as_deref()
            .or(fit.speed.as_deref())
            .unwrap_or_default(),
        s.rig,
        s.speed,
        fit.rig.as_deref().unwrap_or(Path::new("")).display(),
        s.speed
    );
    tool(hil_tools::identify::run_on(&trace, &fit).map(|_| ()))
}
