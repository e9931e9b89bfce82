//! `hil calibrate-rig`: the glue that runs the steps of a calibration experiment (the
//! graph, once per step, with the sim rig's `shaft` set for the step or the operator asked
//! to set the rig up) and hands the traces to `hil_tools::calibrate_rig`, which fits them
//! and writes CALIBRATED.ron. `--check` runs the first step briefly and compares.

use crate::{bad, failed};
use crate::{kinds, load};
use hil_config::{Locator, ParamError};
use hil_drivers::sim_rig::{SimRigConfig, SimRigKind};
use hil_models::rig::{RigParams, Side};
use hil_nodes::speed_loop::{SpeedLoopConfig, SpeedLoopKind};
use hil_runtime::graph::{Graph, Mode, NodeInfo, Overrides};
use hil_runtime::kind::{BuiltIn, config_of};
use hil_runtime::supervisor::{RunOptions, run as supervise};
use hil_tools::ToolError;
use hil_tools::calibrate_rig::combine::{Calibration, Step, StepFits, combine, steps};
use hil_tools::calibrate_rig::fit::{MotorFit, MotorRecord, fit_samples, motor_record};
use hil_tools::calibrate_rig::plot::Drawn;
use hil_tools::calibrate_rig::{CalibrateRigArgs, check, disc::ReferenceDisc, write};
use hil_tools::identify::estimate::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// What a calibration graph implies: the rig node and the trace columns of each motor.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// The rig driver node.
    pub rig: String,
    /// True on the simulated rig (the command sets its `shaft`); false on hardware (the
    /// operator does).
    pub simulated: bool,
    /// Trace columns (measured current, encoder count) of the actuator and the load motor.
    pub columns: [(String, String); 2],
}

fn tool_code(e: ToolError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(e.exit_code() as u8)
}

/// Reads the experiment out of a checked graph: one rig driver, a `SpeedLoop` on the
/// actuator driving its `u1` and one with `motor: LoadMotor` driving its `i2`, both reading
/// its sensors, and a recorder of those sensors. Errors are positioned in the graph file.
pub fn experiment(graph: &Graph) -> Result<Experiment, ParamError> {
    let src = hil_config::read_source(&graph.file)?;
    let loc = Locator::new(&graph.file, &src);
    let example = "see graphs/calibrate_rig.ron";
    let drivers: Vec<&NodeInfo> = graph.nodes.iter().filter(|n| n.is_driver()).collect();
    let [rig] = drivers.as_slice() else {
        return Err(loc.at_key(
            "nodes",
            format!(
                "a calibration experiment has exactly one rig driver (SimRig or Pa228Rig), this graph has {}; {example}",
                drivers.len()
            ),
        ));
    };
    let driven_by = |port: &str| -> Option<&NodeInfo> {
        let s = rig
            .inputs
            .iter()
            .find(|i| i.name == port)?
            .source
            .as_ref()?;
        Some(&graph.nodes[s.node])
    };
    let mut columns = Vec::new();
    for (side, port, what) in [
        (Side::Actuator, "u1", "the actuator"),
        (Side::LoadMotor, "i2", "the load motor"),
    ] {
        let ok = driven_by(port)
            .filter(|n| n.kind == SpeedLoopKind::NAME)
            .and_then(|n| {
                let c: SpeedLoopConfig = config_of(n).ok()?;
                let reads = n
                    .inputs
                    .iter()
                    .find(|i| i.name == "sensors")
                    .and_then(|i| i.source.as_ref())
                    .is_some_and(|s| s.node == rig.index);
                (c.motor == side && reads).then_some(n)
            });
        if ok.is_none() {
            let motor = if side == Side::LoadMotor {
                ", motor: LoadMotor"
            } else {
                ""
            };
            return Err(loc.at_key(
                "connections",
                format!(
                    "not a calibration experiment: `{r}.{port}` ({what}) must be driven by a `SpeedLoop(rig: ..., spec: ...{motor})` reading `{r}.sensors`, with `(from: \"speed.cmd\", to: \"{r}.{port}\")`; {example}",
                    r = rig.name
                ),
            ));
        }
        let n = if side == Side::Actuator { "1" } else { "2" };
        columns.push((format!("i{n}"), format!("count{n}")));
    }
    let recorded = format!("{}.sensors", rig.name);
    if !graph.nodes.iter().any(|n| n.is_recorder()) || !graph.spec.record.ports.contains(&recorded)
    {
        return Err(loc.at_key(
            "record",
            format!(
                "not a calibration experiment: the trace must hold `{recorded}` (both motors' currents and counts); add a `Recorder` node and \"{recorded}\" to `record.ports`; {example}"
            ),
        ));
    }
    let col = |s: &str| format!("{recorded}.{s}");
    Ok(Experiment {
        rig: rig.name.clone(),
        simulated: rig.kind == SimRigKind::NAME,
        columns: [
            (col(&columns[0].0), col(&columns[0].1)),
            (col(&columns[1].0), col(&columns[1].1)),
        ],
    })
}

/// The rig file the emulator is given, with both motors (exit 2 naming the field if not).
fn rig_with_motors(path: &Path) -> Result<RigParams, ParamError> {
    let p = RigParams::load(path)?;
    if p.load_motor.is_none() || p.load_motor_amp.is_none() {
        let src = hil_config::read_source(path)?;
        let loc = Locator::new(path, &src);
        return Err(loc.at(
            src.find("RigParams").unwrap_or(0),
            "field `load_motor` (with `load_motor_amp`) is missing: a calibration identifies both motors; give the rig file of the emulation rig (e.g. params/rig_emulated_load_noisy.ron)",
        ));
    }
    Ok(p)
}

/// Runs one step of the experiment, returning the trace written.
fn run_step(
    graph: &Graph,
    exp: &Experiment,
    step: &Step,
    a: &CalibrateRigArgs,
    trace: &Path,
) -> Result<PathBuf, ExitCode> {
    let mut g = graph.clone();
    if exp.simulated {
        let node = g
            .nodes
            .iter_mut()
            .find(|n| n.name == exp.rig)
            .expect("the rig node");
        let mut c: SimRigConfig = config_of(node).map_err(failed)?;
        c.shaft = Some(step.shaft);
        node.config = ron::to_string(&c).map_err(failed)?;
        println!("calibrate-rig: step `{}`: {:?}", step.name, step.shaft);
    } else {
        println!("calibrate-rig: step `{}`: {}", step.name, step.instruction);
        if !a.yes {
            println!("press Enter when done (Ctrl-C to stop)");
            let mut line = String::new();
            if std::io::stdin().lock().read_line(&mut line).is_err() {
                return Err(failed("cannot read the operator's answer from stdin"));
            }
        }
    }
    let summary = if a.in_process {
        if g.spec.mode != Mode::Lockstep {
            return Err(bad(format!(
                "--in-process runs lockstep only, and {} runs on the wall clock; leave out --in-process",
                graph.file.display()
            )));
        }
        let stop = hil_runtime::supervisor::signal_flag().map_err(failed)?;
        hil_runtime::inprocess::run(&g, &kinds(), &a.instance, Some(trace), &stop).map_err(|e| {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code() as u8)
        })?
    } else {
        let mut opts = RunOptions::new(&a.instance);
        opts.trace = Some(trace.to_path_buf());
        supervise(&g, &opts).map_err(|f| {
            eprintln!("error: {f}");
            ExitCode::from(f.exit_code() as u8)
        })?
    };
    match summary.ended.as_str() {
        "SIGINT" => return Err(ExitCode::from(130)),
        "SIGTERM" => return Err(ExitCode::from(143)),
        _ => {}
    }
    if summary.fallback_cycles > 0 {
        eprintln!(
            "warning: step `{}`: {} cycles fell back at the deadline",
            step.name, summary.fallback_cycles
        );
    }
    println!(
        "calibrate-rig: step `{}`: {} cycles, trace {}",
        step.name,
        summary.cycles,
        trace.display()
    );
    Ok(trace.to_path_buf())
}

/// A step's trace fitted: each motor's samples and fit, `[actuator, load motor]`.
struct Fitted {
    samples: [MotorRecord; 2],
    fits: [MotorFit; 2],
}

/// Fits both motors of a step's trace with the torque constants `kt` (N·m/A).
fn fit_step(
    trace: &Path,
    exp: &Experiment,
    kt: [f64; 2],
    counts_per_rev: f64,
) -> Result<Fitted, ToolError> {
    // The traces are this command's own runs: what is wrong with them is a failure of the
    // run (e.g. rows lost by a realtime run on a busy machine), exit 1.
    let run = |e: ToolError| ToolError::Runtime(e.to_string());
    let tr = hil_tools::calibrate_rig::fit::read(trace).map_err(run)?;
    let (c, n) = (&exp.columns[0], &exp.columns[1]);
    let samples = [
        motor_record(&tr, &c.0, &c.1, counts_per_rev).map_err(run)?,
        motor_record(&tr, &n.0, &n.1, counts_per_rev).map_err(run)?,
    ];
    let fits = [
        fit_samples(&samples[0], &c.0, &c.1, kt[0]).map_err(run)?,
        fit_samples(&samples[1], &n.0, &n.1, kt[1]).map_err(run)?,
    ];
    let most = |f: fn(&MotorFit) -> usize| fits.iter().map(f).max().unwrap_or(0);
    let (filled, left_out, fallback) = (
        most(|f| f.filled),
        most(|f| f.left_out),
        most(|f| f.fallback),
    );
    let mut said = Vec::new();
    if filled > 0 {
        said.push(format!(
            "{filled} samples missing (cycles skipped or rows lost) filled in and left out of the fit with the filters' start-up around them ({left_out} samples in all)"
        ));
    }
    if fallback > 0 {
        said.push(format!(
            "{fallback} cycles with a fallback fitted as they are (the current column is the current that flowed)"
        ));
    }
    if !said.is_empty() {
        println!("calibrate-rig: {}: {}", trace.display(), said.join("; "));
    }
    Ok(Fitted { samples, fits })
}

/// Draws `--plot` of the steps `names` fitted as `fitted`.
fn draw(path: &Path, names: &[&str], fitted: &[Fitted], graph: &Graph) -> Result<(), ToolError> {
    let mut drawn = Vec::new();
    for (name, f) in names.iter().zip(fitted) {
        for (k, motor) in ["actuator", "load motor"].into_iter().enumerate() {
            drawn.push(Drawn {
                step: name,
                motor,
                samples: &f.samples[k],
                fit: &f.fits[k],
            });
        }
    }
    let title = format!(
        "hil calibrate-rig {}: measured speed and the fitted model's",
        hil_config::path::clean(&graph.file).display()
    );
    hil_tools::calibrate_rig::plot::plot(path, &title, &drawn)?;
    println!("calibrate-rig: wrote {}", path.display());
    Ok(())
}

fn trace_path(dir: &Path, stem: &str, step: &str) -> PathBuf {
    dir.join(format!("{stem}.{step}.csv"))
}

/// The table of the calibrated figures.
fn table(c: &Calibration, rig: &RigParams) -> String {
    let lm = rig.load_motor.as_ref().expect("checked");
    let mut s = format!(
        "{:<12} {:<8} {:>13} {:>11} {:>8} {:>13}\n",
        "motor", "figure", "calibrated", "± σ", "σ %", "rig file"
    );
    for (name, m, f) in [
        ("actuator", &c.actuator, &rig.actuator),
        ("load motor", &c.load_motor, lm),
    ] {
        for (fig, v, was) in [
            ("Kt", m.kt, f.kt),
            ("J", m.j, f.j),
            ("B", m.b, f.b),
            ("Coulomb", m.coulomb, f.coulomb),
        ] {
            s += &format!(
                "{name:<12} {fig:<8} {:>13.5e} {:>11.2e} {:>8.3} {:>13.5e}\n",
                v.value,
                v.std,
                100.0 * v.rel_std(),
                was
            );
        }
    }
    s
}

/// Runs `hil calibrate-rig`.
pub fn run(a: CalibrateRigArgs) -> ExitCode {
    if !hil_runtime::bus::valid_instance(&a.instance) {
        return bad(format!(
            "--instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
            a.instance
        ));
    }
    let mut overrides = Overrides {
        mode: a.mode.as_deref().map(|m| {
            if m == "lockstep" {
                Mode::Lockstep
            } else {
                Mode::Realtime
            }
        }),
        ..Overrides::default()
    };
    if a.check.is_some() {
        if !(a.check_duration.is_finite() && a.check_duration > 0.0) {
            return bad(format!(
                "--check-duration {} is not valid; give a time in s, e.g. 19.76",
                a.check_duration
            ));
        }
        overrides.duration = Some(a.check_duration);
    }
    let graph = match load(&a.graph, &overrides) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let exp = match experiment(&graph) {
        Ok(e) => e,
        Err(e) => return bad(e),
    };
    if let Some(step) = a.step
        && !(1..=3).contains(&step)
    {
        return bad(format!("--step {step} is not valid; give 1, 2 or 3"));
    }
    if let Some(p) = &a.plot
        && let Err(e) = hil_tools::plot::format_of(p)
    {
        return bad(format!("--plot {e}"));
    }
    match a.check.clone() {
        Some(file) => check_run(&a, &graph, &exp, &file),
        None => calibrate(&a, &graph, &exp),
    }
}

fn calibrate(a: &CalibrateRigArgs, graph: &Graph, exp: &Experiment) -> ExitCode {
    let rig_path = a.rig.clone().expect("clap: --rig without --check");
    let out = a.out.clone().expect("clap: --out without --check");
    let rig = match rig_with_motors(&rig_path) {
        Ok(r) => r,
        Err(e) => return bad(e),
    };
    let disc_path = a
        .disc
        .clone()
        .unwrap_or_else(|| graph.dir.join("../loads/reference_disc.ron"));
    let disc = match ReferenceDisc::load(&disc_path) {
        Ok(d) => d,
        Err(e) => return tool_code(e),
    };
    let (disc_j, disc_std) = disc.inertia();
    let dir = a.trace_dir.clone().unwrap_or_else(|| {
        out.parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf()
    });
    if let Err(e) = std::fs::create_dir_all(&dir) {
        return failed(format!("cannot create {}: {e}", dir.display()));
    }
    let stem = out
        .file_stem()
        .map_or("calibrate".into(), |s| s.to_string_lossy().to_string());
    let all = steps(disc_j);
    let mut traces = Vec::new();
    for (k, step) in all.iter().enumerate() {
        let path = trace_path(&dir, &stem, step.name);
        if a.step.is_some_and(|n| n != k + 1) {
            traces.push(path);
            continue;
        }
        match run_step(graph, exp, step, a, &path) {
            Ok(p) => traces.push(p),
            Err(code) => return code,
        }
    }
    if a.step.is_some()
        && let Some(missing) = traces.iter().find(|p| !p.exists())
    {
        println!(
            "calibrate-rig: step {} done; the fit waits for {} (run the other steps with --step)",
            a.step.unwrap_or(0),
            missing.display()
        );
        return ExitCode::SUCCESS;
    }
    let lm = rig.load_motor.as_ref().expect("checked");
    let kt = [rig.actuator.kt, lm.kt];
    let cpr = 4.0 * rig.encoder.cpr as f64;
    let mut fitted = Vec::new();
    for t in &traces {
        match fit_step(t, exp, kt, cpr) {
            Ok(f) => fitted.push(f),
            Err(e) => return tool_code(e),
        }
    }
    let step_fits = StepFits {
        free: fitted[0].fits,
        disc_actuator: fitted[1].fits,
        disc_load_motor: fitted[2].fits,
    };
    let cal = match combine(step_fits, Value::new(disc_j, disc_std)) {
        Ok(c) => c,
        Err(e) => return tool_code(e),
    };
    let src = match hil_config::read_source(&rig_path) {
        Ok(s) => s,
        Err(e) => return bad(e),
    };
    let header = format!(
        "Calibrated by `hil calibrate-rig {}`\nfrom {}, reference disc {} (J = {:.4e} ± {:.1e} kg·m²):\neach motor's Kt (= Ke), J, B and Coulomb friction identified with the shaft off; the\nuncertainties (1σ) are in the comments, which `hil calibrate-rig --check` reads.",
        hil_config::path::clean(&graph.file).display(),
        rig_path.display(),
        hil_config::path::clean(&disc_path).display(),
        disc_j,
        disc_std
    );
    let text =
        match write::calibrated_text(&rig_path, &src, (&rig.actuator, lm), &cal, &out, &header) {
            Ok(t) => t,
            Err(e) => return tool_code(e),
        };
    if let Err(e) = std::fs::write(&out, &text) {
        return failed(format!("cannot write {}: {e}", out.display()));
    }
    // The file must load as a rig file (the emulator reads it).
    if let Err(e) = RigParams::load(&out) {
        return failed(format!("the calibrated rig file does not load: {e}"));
    }
    print!("{}", table(&cal, &rig));
    println!("calibrate-rig: wrote {}", out.display());
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&cal).expect("serialisable") + "\n";
        if let Err(e) = std::fs::write(p, text) {
            return failed(format!("cannot write {}: {e}", p.display()));
        }
    }
    if let Some(p) = &a.plot {
        let names: Vec<&str> = all.iter().map(|s| s.name).collect();
        if let Err(e) = draw(p, &names, &fitted, graph) {
            return tool_code(e);
        }
    }
    ExitCode::SUCCESS
}

fn check_run(a: &CalibrateRigArgs, graph: &Graph, exp: &Experiment, file: &Path) -> ExitCode {
    let rig = match rig_with_motors(file) {
        Ok(r) => r,
        Err(e) => return bad(e),
    };
    let src = match hil_config::read_source(file) {
        Ok(s) => s,
        Err(e) => return bad(e),
    };
    let figures = match write::uncertainties(file, &src) {
        Ok(f) => f,
        Err(e) => return tool_code(e),
    };
    let dir = a.trace_dir.clone().unwrap_or_else(|| {
        file.parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf()
    });
    let stem = file
        .file_stem()
        .map_or("calibrated".into(), |s| s.to_string_lossy().to_string());
    let step = &steps(1.0)[0];
    let trace = trace_path(&dir, &format!("{stem}.check"), step.name);
    let trace = match run_step(graph, exp, step, a, &trace) {
        Ok(t) => t,
        Err(code) => return code,
    };
    let lm = rig.load_motor.as_ref().expect("checked");
    let fitted = match fit_step(
        &trace,
        exp,
        [rig.actuator.kt, lm.kt],
        4.0 * rig.encoder.cpr as f64,
    ) {
        Ok(f) => f,
        Err(e) => return tool_code(e),
    };
    if let Some(p) = &a.plot
        && let Err(e) = draw(p, &[step.name], std::slice::from_ref(&fitted), graph)
    {
        return tool_code(e);
    }
    let c = check::compare(&figures, &fitted.fits);
    print!("{}", check::text(&c));
    let moved: Vec<&str> = c
        .iter()
        .filter(|x| x.moved)
        .map(|x| x.name.as_str())
        .collect();
    if moved.is_empty() {
        println!(
            "calibrate-rig: the rig matches {} (every figure within {} σ; Kt is not re-checked)",
            file.display(),
            check::LIMIT_SIGMAS
        );
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "error: the rig no longer matches {}: {} moved by more than {} σ; calibrate again",
            file.display(),
            moved.join(", "),
            check::LIMIT_SIGMAS
        );
        ExitCode::from(1)
    }
}
