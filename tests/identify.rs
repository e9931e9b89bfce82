//! `hil identify` end to end (issue 11, offline part): traces are generated in-process by
//! the simulated plant (`hil_models::rig::Rig` stepped at 1 kHz, encoder quantisation and
//! 10 mA rms current noise on) under the identification speed loop and excitation of
//! `hil_models::{speed_loop, identification}`, written in the recorder's CSV format, and
//! identified by the real `hil identify --trace ...` binary. Loads are our own (not the
//! ones in loads/). Every figure is printed (`cargo test --test identify -- --nocapture`)
//! and docs/identification.md quotes them.

mod common;
use common::*;
use hil_models::identification::{Excitation, IdentificationPlan};
use hil_models::rig::{Rig, RigInput, RigParams, RigSensors};
use hil_models::signal::{Signal, SignalSpec};
use hil_models::speed_loop::{SpeedLoop, SpeedLoopInput, SpeedLoopPlant};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const DT: f64 = 1e-3;

/// A rig file in `dir` with the paper's actuator, amplifier and encoder, the given
/// coupling, load and amplifier (RON text), 10 mA current noise.
fn rig_file(dir: &Path, name: &str, coupling: &str, load: &str, amp: &str, seed: u64) -> PathBuf {
    let text = format!(
        r#"RigParams(
    actuator: "@ROOT@/params/pittman_9232.ron",
    actuator_amp: "@ROOT@/params/{amp}",
    coupling: {coupling},
    load: {load},
    encoder: "@ROOT@/params/encoder_500cpr.ron",
    noise: (current_std: 0.01, seed: {seed}),
)"#
    );
    write_graph(dir, name, &text)
}

/// The recorder's columns for the sim rig, a stimulus `drive` and a speed loop `speed`.
const HEADER: &str = "cycle,t,rig.sensors.theta1,rig.sensors.omega1,rig.sensors.count1,rig.sensors.theta2,rig.sensors.omega2,rig.sensors.count2,rig.sensors.i1,rig.sensors.i2,rig.sensors.torque1,rig.sensors.torque2,rig.sensors.shaft_torque,rig.sensors.edge_time1,rig.sensors.edge_time2,rig.applied.u1,rig.applied.u2,rig.applied.i2_cmd,rig.applied.fallback,drive.out.u,speed.cmd.i,speed.cmd.omega_ref,speed.cmd.omega,flags.miss,flags.fallback,gen.rig,gen.drive,gen.speed";

/// What a controller returns for one cycle: the actuator amplifier input (V) and the
/// stimulus, speed-loop current, reference and estimate columns.
struct Cmd {
    u1: f64,
    drive: f64,
    i: f64,
    omega_ref: f64,
    omega: f64,
}

/// Steps the rig for `duration` s as the driver does (sample at t_k, command, integrate
/// over the cycle with the command held) and returns the trace text.
fn simulate(rig_path: &Path, duration: f64, mut control: impl FnMut(f64, &RigSensors) -> Cmd) -> String {
    let p = RigParams::load(rig_path).unwrap();
    let mut rig = Rig::new(&p, rig_path.parent().unwrap()).unwrap();
    let u1_max = p.actuator_amp.i_limit / p.actuator_amp.gain;
    let n = (duration / DT).round() as usize;
    let mut out = String::with_capacity(n * 400);
    out += HEADER;
    out.push('\n');
    for k in 0..n {
        let s = rig.sense();
        let c = control(k as f64 * DT, &s);
        let u1 = if p.actuator_amp.mode == hil_models::AmplifierMode::Voltage {
            c.u1.clamp(-p.actuator_amp.supply_v, p.actuator_amp.supply_v)
        } else {
            c.u1.clamp(-u1_max, u1_max)
        };
        writeln!(
            out,
            "{k},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{u1},0,0,0,{},{},{},{},0,0,{k},{k},{k}",
            k as f64 * DT,
            s.theta1,
            s.omega1,
            s.count1 as f64,
            s.theta2,
            s.omega2,
            s.count2 as f64,
            s.i1,
            s.i2,
            s.torque1,
            s.torque2,
            s.shaft_torque,
            s.edge_time1,
            s.edge_time2,
            c.drive,
            c.i,
            c.omega_ref,
            c.omega,
        )
        .unwrap();
        rig.step(&RigInput { u1, u2: 0.0 }, DT);
    }
    out
}

/// A trace of `plan` run by the speed loop on the rig of `rig_path`.
fn speed_loop_trace(rig_path: &Path, plan: &IdentificationPlan) -> String {
    let p = RigParams::load(rig_path).unwrap();
    let plant = SpeedLoopPlant::from_rig(&p, DT);
    plan.check(&plant, 0.8 * p.actuator_amp.supply_v / p.actuator.ke)
        .unwrap();
    let mut sl = SpeedLoop::new(&plan.speed_loop(), plant);
    let mut stim: Signal = plan.stimulus().build(Path::new(".")).unwrap();
    let q = 2.0 * PI / (4.0 * p.encoder.cpr as f64);
    let gain = p.actuator_amp.gain;
    simulate(rig_path, plan.duration(), |t, s| {
        let drive = stim.value(t);
        let o = sl.step(&SpeedLoopInput {
            t,
            theta: s.count1 as f64 * q,
            i_extra: drive,
        });
        Cmd {
            u1: o.i / gain,
            drive,
            i: o.i,
            omega_ref: o.omega_ref,
            omega: o.omega,
        }
    })
}

/// Keeps only the named columns of a trace text.
fn keep_columns(text: &str, names: &[&str]) -> String {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).unwrap())
        .collect();
    let mut out = names.join(",") + "\n";
    for l in lines {
        let cells: Vec<&str> = l.split(',').collect();
        out += &idx.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",");
        out.push('\n');
    }
    out
}

/// Runs `hil identify` with `args`, asserts success, returns the JSON report.
fn identify(args: &[String], tag: &str) -> serde_json::Value {
    let o = run_owned(args);
    eprintln!("--- {tag}: hil {}\n{}{}", args.join(" "), stdout(&o), stderr(&o));
    assert!(o.status.success(), "{tag}: {}", stderr(&o));
    let json = args
        .iter()
        .position(|a| a == "--json")
        .map(|i| PathBuf::from(&args[i + 1]))
        .expect("--json given");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

fn figure(v: &serde_json::Value, name: &str) -> (f64, f64, bool) {
    let f = &v[name];
    (
        f["value"].as_f64().unwrap_or_else(|| panic!("{name}: {v}")),
        f["std"].as_f64().unwrap(),
        f["reliable"].as_bool().unwrap(),
    )
}

/// Asserts `name` within `tol` (relative) of `truth`, and prints it.
fn check(v: &serde_json::Value, name: &str, truth: f64, tol: f64, what: &str) {
    let (x, s, reliable) = figure(v, name);
    let err = x / truth - 1.0;
    eprintln!(
        "{what}: {name} = {x:.5e} ± {s:.2e} (truth {truth:.4e}, error {:+.2} %, σ {:.2} %)",
        100.0 * err,
        100.0 * s / truth.abs()
    );
    assert!(err.abs() <= tol, "{what}: {name} = {x} vs {truth}: {:.2} % > {} %", 100.0 * err, 100.0 * tol);
    assert!(reliable, "{what}: {name} is marked unreliable: {}", v[name]);
}

fn base_args(trace: &Path, dir: &Path, tag: &str) -> Vec<String> {
    [
        "identify",
        "--trace",
        trace.to_str().unwrap(),
        "--current",
        "rig.sensors.i1",
        "--angle",
        "rig.sensors.count1",
        "--json",
        dir.join(format!("{tag}.json")).to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

/// Our own load on a flexible shaft (K_s = 2 N·m/rad: antiresonance ≈ 101 Hz, resonance
/// ≈ 161 Hz with the Pittman rotor), plateaus then a multisine under the speed loop:
/// J within 2 %, B and Coulomb within 10 %, K_s within 5 %, the load spec reads back as a
/// `LoadSpec`, and the Bode plot is written.
#[test]
fn flexible_shaft_load_within_bounds() {
    let dir = scratch("ident-flex");
    let (j, b, tc, ks) = (5.0e-6, 3.0e-6, 2.5e-3, 2.0);
    let rig = rig_file(
        &dir,
        "rig_flex.ron",
        &format!("Flexible(ks: {ks}, damping: 1.0e-4)"),
        &format!("Sum([Inertia(j: {j:e}, b: {b:e}), Friction(coulomb: {tc:e})])"),
        "pa228.ron",
        31,
    );
    let trace = dir.join("flex.csv");
    std::fs::write(&trace, speed_loop_trace(&rig, &IdentificationPlan::standard())).unwrap();
    let mut args = base_args(&trace, &dir, "flex");
    let (spec, png) = (dir.join("flex_load.ron"), dir.join("flex.png"));
    args.extend(
        [
            "--rig",
            rig.to_str().unwrap(),
            "--out",
            spec.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let v = identify(&args, "flexible shaft");
    let what = "flexible shaft";
    check(&v, "j", j, 0.02, what);
    check(&v, "b", b, 0.10, what);
    check(&v, "coulomb", tc, 0.10, what);
    check(&v, "ks", ks, 0.05, what);
    assert_eq!(v["reliable"], true);
    assert!(v["identified"].as_str().unwrap().contains("load alone"));
    assert!(v["method"].as_str().unwrap().contains("two-mass"));
    let loaded = hil_models::load_spec_file(&spec).unwrap();
    assert!((loaded.inertia() / j - 1.0).abs() <= 0.02, "{loaded:?}");
    assert!(std::fs::read_to_string(&spec).unwrap().contains("Flexible(ks:"));
    let png = std::fs::read(&png).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

/// The paper's steel shaft (torsional mode ≈ 3 kHz, rigid at 1 kHz), our own load, the
/// standard plateaus + multisine under the closed speed loop; the trace holds only `t`,
/// the measured current and the encoder count (angle only). J, B, Coulomb of the load
/// alone within the same bounds; without --rig the whole drivetrain within them too.
#[test]
fn closed_loop_angle_only_trace() {
    let dir = scratch("ident-rigid");
    let (j, b, tc) = (4.0e-6, 2.0e-6, 1.5e-3);
    let rig = rig_file(
        &dir,
        "rig_rigid.ron",
        "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        &format!("Sum([Inertia(j: {j:e}, b: {b:e}), Friction(coulomb: {tc:e})])"),
        "pa228.ron",
        32,
    );
    let full = speed_loop_trace(&rig, &IdentificationPlan::standard());
    let trace = dir.join("angle_only.csv");
    std::fs::write(
        &trace,
        keep_columns(&full, &["t", "rig.sensors.i1", "rig.sensors.count1"]),
    )
    .unwrap();
    let mut args = base_args(&trace, &dir, "load");
    args.extend(["--rig".to_string(), rig.display().to_string()]);
    let v = identify(&args, "rigid shaft, load alone");
    let what = "closed loop, angle only";
    check(&v, "j", j, 0.02, what);
    check(&v, "b", b, 0.10, what);
    check(&v, "coulomb", tc, 0.10, what);
    assert!(v.get("ks").is_none(), "no shaft stiffness on a rigid shaft: {v}");
    assert!(v["estimates"]["hf_asymptote"]["j"]["value"].as_f64().is_some());
    // Without the rig file: the whole drivetrain, with Kt and the encoder given.
    let mut args = base_args(&trace, &dir, "total");
    args.extend(["--kt", "0.0373", "--counts-per-rev", "2000"].map(String::from));
    let v = identify(&args, "rigid shaft, whole drivetrain");
    let m = hil_models::MotorParams::pittman_9232();
    let what = "closed loop, angle only, whole drivetrain";
    check(&v, "j", j + m.j, 0.02, what);
    check(&v, "b", b + m.b, 0.10, what);
    check(&v, "coulomb", tc + m.coulomb, 0.10, what);
    assert!(v["identified"].as_str().unwrap().contains("whole drivetrain"));
}
