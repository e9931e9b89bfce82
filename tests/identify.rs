//! `hil identify` end to end (issue 11). Offline (`--trace`): traces are generated
//! in-process by the simulated plant (`hil_models::rig::Rig` stepped at 1 kHz, encoder
//! quantisation and 10 mA rms current noise on) under the identification speed loop and
//! excitation of `hil_models::{speed_loop, identification}`, written in the recorder's CSV
//! format, and identified by the real `hil identify --trace ...` binary. On the rig
//! (`--graph`): the graphs in graphs/ run with real processes (SimRig, SpeedLoop, Stimulus,
//! Recorder) and are fitted by the same binary. Loads are our own (the brass disc of
//! loads/brass_disc.ron is used by no other test or graph). Every figure is printed
//! (`cargo test --test identify -- --nocapture`) and docs/identification.md quotes them.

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
fn simulate(
    rig_path: &Path,
    duration: f64,
    mut control: impl FnMut(f64, &RigSensors) -> Cmd,
) -> String {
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

/// A trace of the rig driven open loop by `u1(t)` (V at the actuator amplifier input).
fn open_loop(rig_path: &Path, duration: f64, mut u1: impl FnMut(f64) -> f64) -> String {
    simulate(rig_path, duration, |t, _| {
        let v = u1(t);
        Cmd {
            u1: v,
            drive: v,
            i: 0.0,
            omega_ref: 0.0,
            omega: 0.0,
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
    eprintln!(
        "--- {tag}: hil {}\n{}{}",
        args.join(" "),
        stdout(&o),
        stderr(&o)
    );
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
    assert!(
        err.abs() <= tol,
        "{what}: {name} = {x} vs {truth}: {:.2} % > {} %",
        100.0 * err,
        100.0 * tol
    );
    assert!(reliable, "{what}: {name} is marked unreliable: {}", v[name]);
}

/// J within 2 %, B and Coulomb friction within 10 % (the issue's bounds).
fn check_load(v: &serde_json::Value, (j, b, tc): (f64, f64, f64), what: &str) {
    check(v, "j", j, 0.02, what);
    check(v, "b", b, 0.10, what);
    check(v, "coulomb", tc, 0.10, what);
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
    std::fs::write(
        &trace,
        speed_loop_trace(&rig, &IdentificationPlan::standard()),
    )
    .unwrap();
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
    check_load(&v, (j, b, tc), what);
    check(&v, "ks", ks, 0.05, what);
    assert_eq!(v["reliable"], true);
    assert!(v["identified"].as_str().unwrap().contains("load alone"));
    assert!(v["method"].as_str().unwrap().contains("two-mass"));
    let loaded = hil_models::load_spec_file(&spec).unwrap();
    assert!((loaded.inertia() / j - 1.0).abs() <= 0.02, "{loaded:?}");
    assert!(
        std::fs::read_to_string(&spec)
            .unwrap()
            .contains("Flexible(ks:")
    );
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
    check_load(&v, (j, b, tc), what);
    assert!(
        v.get("ks").is_none(),
        "no shaft stiffness on a rigid shaft: {v}"
    );
    assert!(
        v["estimates"]["hf_asymptote"]["j"]["value"]
            .as_f64()
            .is_some()
    );
    // Without the rig file: the whole drivetrain, with Kt and the encoder given, and no
    // time column (the sampling from --rate-hz).
    let untimed = dir.join("untimed.csv");
    std::fs::write(
        &untimed,
        keep_columns(&full, &["rig.sensors.i1", "rig.sensors.count1"]),
    )
    .unwrap();
    let mut args = base_args(&untimed, &dir, "total");
    args.extend(
        [
            "--kt",
            "0.0373",
            "--counts-per-rev",
            "2000",
            "--rate-hz",
            "1000",
        ]
        .map(String::from),
    );
    let v = identify(&args, "rigid shaft, whole drivetrain");
    let m = hil_models::MotorParams::pittman_9232();
    let what = "closed loop, angle only, whole drivetrain";
    check_load(&v, (j + m.j, b + m.b, tc + m.coulomb), what);
    assert!(
        v["identified"]
            .as_str()
            .unwrap()
            .contains("whole drivetrain")
    );
    // A speed column instead of the angle (here the rig's true speed, integrated).
    let with_speed = dir.join("speed.csv");
    std::fs::write(&with_speed, &full).unwrap();
    let mut args = base_args(&with_speed, &dir, "speed");
    let k = args.iter().position(|a| a == "--angle").unwrap();
    args[k] = "--speed".into();
    args[k + 1] = "rig.sensors.omega1".into();
    args.extend(["--rig".to_string(), rig.display().to_string()]);
    let v = identify(&args, "rigid shaft, speed column");
    check_load(&v, (j, b, tc), "closed loop, speed column");
}

/// The excitations besides the multisine, each with a tag and what the report's
/// frequency-response method must say: a stepped sine (8 steps, 6–144 Hz, 0.1 A, 2 s each)
/// and a logarithmic chirp (2–200 Hz, 0.1 A).
fn other_excitations() -> [(&'static str, Excitation, &'static str); 2] {
    [
        (
            "stepped",
            Excitation::SteppedSine {
                freqs_hz: vec![6.0, 9.0, 14.0, 22.0, 34.0, 55.0, 89.0, 144.0],
                amplitude: 0.1,
                dwell: 2.0,
            },
            "stepped sine (8 steps)",
        ),
        (
            "chirp",
            Excitation::Chirp {
                f0: 2.0,
                f1: 200.0,
                amplitude: 0.1,
                log: true,
            },
            "Hann windows",
        ),
    ]
}

/// The rigid rig of [`closed_loop_angle_only_trace`] with a stepped sine (sine fit per step)
/// and with a logarithmic chirp (H1 per bin) instead of the multisine: the same bounds.
#[test]
fn stepped_sine_and_chirp_excitations() {
    let dir = scratch("ident-exc");
    let (j, b, tc) = (4.0e-6, 2.0e-6, 1.5e-3);
    let rig = rig_file(
        &dir,
        "rig_rigid.ron",
        "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        &format!("Sum([Inertia(j: {j:e}, b: {b:e}), Friction(coulomb: {tc:e})])"),
        "pa228.ron",
        33,
    );
    for (tag, excitation, method) in other_excitations() {
        let plan = IdentificationPlan {
            excitation,
            ..IdentificationPlan::standard()
        };
        let trace = dir.join(format!("{tag}.csv"));
        std::fs::write(&trace, speed_loop_trace(&rig, &plan)).unwrap();
        let mut args = base_args(&trace, &dir, tag);
        args.extend(["--rig".to_string(), rig.display().to_string()]);
        let v = identify(&args, tag);
        let m = v["estimates"]["frf_method"].as_str().unwrap();
        assert!(m.contains(method), "{tag}: {m}");
        check_load(&v, (j, b, tc), tag);
    }
}

/// Voltage drive (the PA228 as a voltage amplifier), open loop: ±3, ±6, ±9 V plateaus,
/// then a multisine on 6 V. The paper's route (second-order fit of speed over voltage, R,
/// L, Kt, Ke from the rig file) gives the drivetrain's J within 3σ of its uncertainty
/// (itself under 5 %); the current-based figures of the load stay within their bounds.
#[test]
fn voltage_drive_paper_route() {
    let dir = scratch("ident-volt");
    let (j, b, tc) = (6.0e-6, 2.5e-6, 1.0e-3);
    let rig = rig_file(
        &dir,
        "rig_volt.ron",
        "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        &format!("Sum([Inertia(j: {j:e}, b: {b:e}), Friction(coulomb: {tc:e})])"),
        "pa228_voltage.ron",
        34,
    );
    let mut steps = Vec::new();
    let mut t = 0.0;
    let mut last = 0.0;
    for v in [3.0, -3.0, 6.0, -6.0, 9.0, -9.0, 6.0] {
        steps.push(SignalSpec::Step {
            time: t,
            amplitude: v - last,
            offset: 0.0,
        });
        last = v;
        t += 1.5;
    }
    let lines: Vec<f64> = [
        1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 11.0, 15.0, 20.0, 27.0, 36.0, 48.0, 64.0, 85.0, 113.0, 150.0,
        200.0, 266.0, 354.0,
    ]
    .to_vec();
    steps.push(SignalSpec::Delayed {
        start: t,
        duration: None,
        signal: Box::new(SignalSpec::Multisine {
            freqs_hz: lines,
            amplitude: 0.4,
            phases: hil_models::signal::MultisinePhases::Schroeder,
            offset: 0.0,
        }),
    });
    let mut u: Signal = SignalSpec::Sum(steps).build(Path::new(".")).unwrap();
    let text = open_loop(&rig, t + 12.0, |t| u.value(t));
    let trace = dir.join("volt.csv");
    std::fs::write(&trace, text).unwrap();
    let mut args = base_args(&trace, &dir, "volt");
    args.extend(
        [
            "--rig",
            rig.to_str().unwrap(),
            "--voltage",
            "rig.applied.u1",
        ]
        .map(String::from),
    );
    let v = identify(&args, "voltage drive");
    let vr = &v["estimates"]["voltage_route"];
    let jv = vr["j"]["value"].as_f64().expect("the paper's route ran");
    let total = j + hil_models::MotorParams::pittman_9232().j;
    eprintln!(
        "voltage drive: paper's route f_n = {:.3} Hz, ζ = {:.4}, J = {jv:.5e} ± {:.2e} (truth {total:.4e}, error {:+.2} %), B = {:.3e} ± {:.1e}",
        vr["f_n_hz"]["value"].as_f64().unwrap(),
        vr["zeta"]["value"].as_f64().unwrap(),
        vr["j"]["std"].as_f64().unwrap(),
        100.0 * (jv / total - 1.0),
        vr["b"]["value"].as_f64().unwrap(),
        vr["b"]["std"].as_f64().unwrap(),
    );
    // The route's J is as good as its fit: within 3σ of the truth, and σ under 5 %.
    let sv = vr["j"]["std"].as_f64().unwrap();
    assert!(
        (jv - total).abs() <= 3.0 * sv,
        "paper's route J {jv} ± {sv} vs {total}"
    );
    assert!(sv / total < 0.05, "paper's route σ {sv}");
    let what = "voltage drive";
    check_load(&v, (j, b, tc), what);
}

/// Bad input: exit 2 and one sentence that says what is wrong.
#[test]
fn bad_input_exits_2_with_the_reason() {
    let dir = scratch("ident-bad");
    let rig = rig_file(
        &dir,
        "rig.ron",
        "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        "Inertia(j: 4.0e-6, b: 2.0e-6)",
        "pa228.ron",
        35,
    );
    // At rest (no command): the shaft never moves, only the current noise varies.
    let rest = open_loop(&rig, 3.0, |_| 0.0);
    let rest_path = dir.join("rest.csv");
    std::fs::write(&rest_path, &rest).unwrap();
    // A short record: 0.5 s.
    let short_path = dir.join("short.csv");
    let short: String = rest.lines().take(501).map(|l| format!("{l}\n")).collect();
    std::fs::write(&short_path, short).unwrap();
    // A NaN in the current (a value the realtime recorder lost).
    let mut lines: Vec<String> = rest.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[1200].split(',').map(String::from).collect();
    cells[8] = "NaN".into();
    lines[1200] = cells.join(",");
    let nan_path = dir.join("nan.csv");
    std::fs::write(&nan_path, lines.join("\n") + "\n").unwrap();
    let rig_s = rig.display().to_string();
    let run_bad = |trace: &Path, extra: &[&str], expect: &[&str]| {
        let mut a = vec![
            "identify".to_string(),
            "--trace".into(),
            trace.display().to_string(),
            "--angle".into(),
            "rig.sensors.count1".into(),
        ];
        if !extra.contains(&"--current") {
            a.extend(["--current".to_string(), "rig.sensors.i1".into()]);
        }
        a.extend(extra.iter().map(|s| s.to_string()));
        let o = run_owned(&a);
        let e = stderr(&o);
        eprintln!("hil {}\n  → {e}", a.join(" "));
        assert_eq!(o.status.code(), Some(2), "{a:?}: {e}");
        for x in expect {
            assert!(e.contains(x), "{a:?}: expected {x:?} in {e}");
        }
    };
    run_bad(&rest_path, &["--rig", &rig_s], &["no excitation"]);
    run_bad(
        &short_path,
        &["--rig", &rig_s],
        &["at least 1000 rows", "short.csv:"],
    );
    run_bad(
        &nan_path,
        &["--rig", &rig_s],
        &["nan.csv:1201:9:", "gap-free"],
    );
    run_bad(
        &rest_path,
        &["--rig", &rig_s, "--current", "rig.sensors.current"],
        &["no column `rig.sensors.current`", "rig.sensors.i1"],
    );
    run_bad(&rest_path, &[], &["--kt"]);
    // Moving (0.3 A for 2.5 s): counts without a scale are refused.
    let moving = open_loop(&rig, 2.5, |_| 0.3);
    let moving_path = dir.join("moving.csv");
    std::fs::write(&moving_path, &moving).unwrap();
    run_bad(
        &moving_path,
        &["--kt", "0.0373"],
        &["--counts-per-rev", "rig.sensors.count1"],
    );
    run_bad(
        &dir.join("missing.csv"),
        &["--kt", "0.0373"],
        &["cannot read"],
    );
    run_bad(
        &rest_path,
        &["--rig", &dir.join("none.ron").display().to_string()],
        &["none.ron"],
    );
    // Neither --angle nor --speed: clap's usage error, also exit 2.
    let o = run(&[
        "identify",
        "--trace",
        rest_path.to_str().unwrap(),
        "--current",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// Poor fits say so: (a) a noisy current sensor (0.3 A rms) with a tiny excitation — low
/// coherence and large uncertainties; (b) a fan (T = B₁ω + B₂ω|ω|), whose plateau currents
/// do not lie on B·ω + T_c. Exit 0, the figures marked unreliable with their reasons, and
/// the printed result says UNRELIABLE instead of a confident number.
#[test]
fn poor_fits_are_marked_unreliable() {
    let dir = scratch("ident-poor");
    let noisy = write_graph(
        &dir,
        "rig_noisy.ron",
        r#"RigParams(
    actuator: "@ROOT@/params/pittman_9232.ron",
    actuator_amp: "@ROOT@/params/pa228.ron",
    coupling: "@ROOT@/params/shaft_steel_8mm.ron",
    load: Sum([Inertia(j: 4.0e-6, b: 2.0e-6), Friction(coulomb: 1.5e-3)]),
    encoder: "@ROOT@/params/encoder_500cpr.ron",
    noise: (current_std: 0.3, seed: 36),
)"#,
    );
    let weak = IdentificationPlan {
        excitation: Excitation::Multisine {
            f_lo: 2.0,
            f_hi: 200.0,
            lines: 20,
            amplitude: 0.004,
            period: 1.0,
        },
        ..IdentificationPlan::standard()
    };
    let fan = rig_file(
        &dir,
        "rig_fan.ron",
        "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        "Fan(j: 4.0e-6, b1: 1.0e-6, b2: 1.0e-7)",
        "pa228.ron",
        37,
    );
    for (tag, rig, plan, unreliable) in [
        ("noisy", &noisy, &weak, &["j", "b"][..]),
        (
            "fan",
            &fan,
            &IdentificationPlan::standard(),
            &["b", "coulomb"][..],
        ),
    ] {
        let trace = dir.join(format!("{tag}.csv"));
        std::fs::write(&trace, speed_loop_trace(rig, plan)).unwrap();
        let mut args = base_args(&trace, &dir, tag);
        args.extend(["--rig".to_string(), rig.display().to_string()]);
        let o = run_owned(&args);
        let (out, err) = (stdout(&o), stderr(&o));
        eprintln!("--- {tag}\n{out}{err}");
        assert!(o.status.success(), "{tag}: {err}");
        assert!(
            out.contains("UNRELIABLE") && err.contains("unreliable"),
            "{tag}: {out}"
        );
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{tag}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(v["reliable"], false, "{tag}");
        for name in unreliable {
            assert_eq!(v[name]["reliable"], false, "{tag}: {name}: {}", v[name]);
            assert!(!v[name]["reasons"].as_array().unwrap().is_empty());
        }
    }
}

/// The true J, B and Coulomb friction of the load in a rig file, from its load model:
/// J and B as declared, Coulomb as the torque at 1 rad/s less B·1 rad/s (the tanh
/// regularisation is 1 there to 40 digits).
fn truth(rig_file: &Path) -> (f64, f64, f64) {
    let p = RigParams::load(rig_file).unwrap();
    let spec = p.load.expect("the rig file has a load");
    let (j, b) = (spec.inertia(), spec.viscous());
    let mut load = spec.build(rig_file.parent().unwrap()).unwrap();
    (j, b, load.torque(0.0, 0.0, 1.0) - b)
}

/// `hil identify --graph GRAPH --instance .. --trace-out .. --json ..` plus `extra`: runs
/// it, asserts success, that nothing of the run is left and that the trace written is the
/// one fitted; returns the report and the trace.
fn identify_graph(
    graph: &Path,
    dir: &Path,
    tag: &str,
    extra: &[String],
) -> (serde_json::Value, PathBuf) {
    let inst = instance(tag);
    let trace = dir.join(format!("{tag}.csv"));
    let mut args: Vec<String> = [
        "identify",
        "--graph",
        graph.to_str().unwrap(),
        "--instance",
        &inst,
        "--trace-out",
        trace.to_str().unwrap(),
        "--json",
        dir.join(format!("{tag}.json")).to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    args.extend(extra.iter().cloned());
    let started = std::time::Instant::now();
    let v = identify(&args, tag);
    eprintln!(
        "{tag}: hil identify --graph took {:.1} s (run and fit, test build)",
        started.elapsed().as_secs_f64()
    );
    assert_clean(&inst);
    let fitted = v["source"]["trace"].as_str().unwrap_or_default();
    assert!(fitted.ends_with(&format!("{tag}.csv")), "fitted {fitted}");
    (v, trace)
}

/// The identification graphs run exactly `IdentificationPlan::standard()` (the Parker
/// rotor's with 3 s plateaus): the speed
/// loop's reference agrees with the plan's at every cycle (1e-9 rad/s), the stimulus is the
/// plan's excitation from the plan's start (1e-9 s) for its duration, and the graph runs
/// for the plan's duration.
#[test]
fn identification_graphs_run_the_standard_plan() {
    use hil_models::speed_loop::SpeedProfile;
    use hil_nodes::speed_loop::{SpeedLoopConfig, SpeedLoopKind};
    use hil_nodes::stimulus::{StimulusConfig, StimulusKind};
    let plan = IdentificationPlan::standard();
    let registry = hil_runtime::kind::Registry::new()
        .with::<hil_drivers::sim_rig::SimRigKind>()
        .with::<SpeedLoopKind>()
        .with::<StimulusKind>();
    // The Parker rotor's graph holds its plateaus twice as long (its B is a small part of
    // the drivetrain's).
    let long = IdentificationPlan {
        hold: 3.0,
        ..IdentificationPlan::standard()
    };
    for (name, plan) in [
        ("identify_load", &plan),
        ("identify_flexible", &plan),
        ("identify_parker", &long),
    ] {
        let want = plan.speed_loop();
        let want_profile = SpeedProfile::new(&want.profile, want.accel);
        let SignalSpec::Delayed {
            start: want_start,
            duration: want_duration,
            signal: want_signal,
        } = plan.stimulus()
        else {
            panic!("the plan's stimulus is delayed")
        };
        let g =
            hil_runtime::graph::Graph::load(&root().join(format!("graphs/{name}.ron")), &registry)
                .unwrap();
        let sl: SpeedLoopConfig = hil_runtime::kind::config_of(g.node("speed").unwrap()).unwrap();
        let st: StimulusConfig = hil_runtime::kind::config_of(g.node("drive").unwrap()).unwrap();
        assert_eq!(sl.spec.bandwidth_hz, want.bandwidth_hz, "{name}");
        assert_eq!(sl.spec.estimator, want.estimator, "{name}");
        let profile = SpeedProfile::new(&sl.spec.profile, sl.spec.accel);
        let cycles = g.cycles().unwrap();
        assert_eq!(cycles, (plan.duration() / DT).round() as u64, "{name}");
        for k in 0..cycles + 1000 {
            let t = k as f64 * DT;
            let (a, b) = (profile.reference(t), want_profile.reference(t));
            assert!(
                (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9,
                "{name}: reference at {t} s: {a:?} vs {b:?}"
            );
        }
        let SignalSpec::Delayed {
            start,
            duration,
            signal,
        } = st.signal
        else {
            panic!("{name}: the stimulus is not Delayed(..)")
        };
        assert!(
            (start - want_start).abs() < 1e-9,
            "{name}: start {start} vs {want_start}"
        );
        assert_eq!(duration, want_duration, "{name}");
        assert_eq!(signal, want_signal, "{name}");
    }
}

/// `hil identify --graph graphs/identify_load.ron`: the brass disc on the steel shaft, run
/// by real processes (sim rig with quantisation and current noise, speed loop, stimulus,
/// recorder) in lockstep, fitted with the columns and rig file taken from the graph: J
/// within 2 %, B and Coulomb within 10 %. The recorded trace cut to `t`, the current and
/// the encoder count (angle only) and fitted offline with `--trace` gives the same bounds.
#[test]
fn identify_graph_finds_the_brass_disc() {
    let dir = scratch("idg-load");
    let rig = root().join("params/rig_identify_load.ron");
    let want = truth(&rig);
    let (spec, png) = (dir.join("disc.ron"), dir.join("disc.png"));
    let extra = [
        "--out",
        spec.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]
    .map(String::from);
    let (v, trace) = identify_graph(
        &root().join("graphs/identify_load.ron"),
        &dir,
        "disc",
        &extra,
    );
    let what = "identify --graph, brass disc";
    check_load(&v, want, what);
    assert_eq!(v["reliable"], true, "{v}");
    assert_eq!(
        v["source"]["current"]
            .as_str()
            .map(|s| s.starts_with("rig.sensors.i1")),
        Some(true),
        "{}",
        v["source"]
    );
    assert!(
        v["source"]["angle"]
            .as_str()
            .unwrap()
            .contains("rig.sensors.count1"),
        "{}",
        v["source"]
    );
    assert!(v["identified"].as_str().unwrap().contains("load alone"));
    let loaded = hil_models::load_spec_file(&spec).unwrap();
    assert!(
        (loaded.inertia() / want.0 - 1.0).abs() <= 0.02,
        "{loaded:?}"
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    // The recorder's trace: one row per cycle of the plan, the speed loop's signals in it.
    let tr = Trace::read(&trace);
    assert_eq!(
        tr.rows.len() as f64,
        (IdentificationPlan::standard().duration() / DT).round()
    );
    let sat = tr.values("speed.cmd.saturated");
    assert!(sat.iter().all(|&x| x == 0.0), "the loop saturated");
    // Offline, angle only, from the recorded trace.
    let text = std::fs::read_to_string(&trace).unwrap();
    let cut = dir.join("angle_only.csv");
    std::fs::write(
        &cut,
        keep_columns(&text, &["t", "rig.sensors.i1", "rig.sensors.count1"]),
    )
    .unwrap();
    let mut args = base_args(&cut, &dir, "cut");
    args.extend(["--rig".to_string(), rig.display().to_string()]);
    let v = identify(&args, "recorded trace, angle only");
    check_load(&v, want, "recorded closed-loop trace, angle only");
}

/// `hil identify --graph` with the other excitations through the same Stimulus and
/// SpeedLoop nodes: graphs/identify_load.ron with its speed loop and stimulus written from
/// `IdentificationPlan`s whose multisine is replaced by a stepped sine and by a log chirp
/// (run in the `hil` process, `--in-process`). The brass disc within the same bounds (J
/// 2 %, B and Coulomb 10 %), the frequency response by the excitation's own method.
#[test]
fn identify_graph_with_stepped_sine_and_chirp() {
    use hil_nodes::speed_loop::SpeedLoopConfig;
    use hil_nodes::stimulus::StimulusConfig;
    let dir = scratch("idg-exc");
    let rig = root().join("params/rig_identify_load.ron");
    let want = truth(&rig);
    let base = std::fs::read_to_string(root().join("graphs/identify_load.ron")).unwrap();
    let (from, to) = (
        base.find("        \"speed\": SpeedLoop(").unwrap(),
        base.find("        \"recorder\":").unwrap(),
    );
    for (tag, excitation, method) in other_excitations() {
        let plan = IdentificationPlan {
            excitation,
            ..IdentificationPlan::standard()
        };
        let speed = ron_of(&SpeedLoopConfig {
            rig: "@ROOT@/params/rig_identify_load.ron".into(),
            spec: plan.speed_loop(),
            motor: hil_models::rig::Side::Actuator,
        });
        let drive = ron_of(&StimulusConfig {
            signal: plan.stimulus(),
            gain: 1.0,
        });
        let text = format!(
            "{}        \"speed\": {speed},\n        \"drive\": {drive},\n{}",
            &base[..from],
            &base[to..]
        )
        .replace(
            "duration: 25.76,",
            &format!("duration: {},", plan.duration()),
        )
        .replace("\"../", "\"@ROOT@/");
        let graph = write_graph(&dir, &format!("{tag}.ron"), &text);
        let (v, _) = identify_graph(&graph, &dir, tag, &["--in-process".to_string()]);
        let m = v["estimates"]["frf_method"].as_str().unwrap();
        assert!(m.contains(method), "{tag}: {m}");
        check_load(&v, want, &format!("identify --graph, {tag}"));
        assert_eq!(v["reliable"], true, "{tag}: {v}");
    }
}

/// RON text of a node's configuration, with struct names (`SpeedLoop(..)`).
fn ron_of<T: serde::Serialize>(v: &T) -> String {
    ron::ser::to_string_pretty(v, ron::ser::PrettyConfig::new().struct_names(true)).unwrap()
}

/// `hil identify --graph graphs/identify_flexible.ron`: the brass disc behind a 2 N·m/rad
/// spring. J within 2 %, B and Coulomb within 10 %, K_s within 5 % of the rig file's.
#[test]
fn identify_graph_finds_the_shaft_stiffness() {
    let dir = scratch("idg-flex");
    let rig = root().join("params/rig_identify_flexible.ron");
    let want = truth(&rig);
    let ks = RigParams::load(&rig).unwrap().coupling.stiffness().unwrap();
    // In this process, as the other fits of this file but the brass disc's (which runs
    // the graph's processes): the same trace, tests/inprocess.rs.
    let (v, _) = identify_graph(
        &root().join("graphs/identify_flexible.ron"),
        &dir,
        "flex",
        &["--in-process".to_string()],
    );
    let what = "identify --graph, flexible shaft";
    check_load(&v, want, what);
    check(&v, "ks", ks, 0.05, what);
    assert!(v["method"].as_str().unwrap().contains("two-mass"));
}

/// The loop closes in three commands: the sim rig's real-load run of the Parker rotor
/// (graphs/paper_real_load.ron), `hil identify --graph graphs/identify_parker.ron --out
/// SPEC --in-process` on the same rig, and graphs/paper_emulated_identified.ron with SPEC
/// as its load.
/// The emulated run's Vdmf reproduces the real-load run's within the emulation tests'
/// bound (2 % RMS of the range, whole record and chirp part). The real-load run's own
/// trace (a chirp about zero speed, no plateaus) is also identified offline: J within
/// 2 %, B within 10 %.
#[test]
fn identified_parker_rotor_reproduces_the_real_load_run() {
    let dir = scratch("ident-loop");
    let run_graph = |graph: &Path, tag: &str| -> PathBuf {
        let inst = instance(tag);
        let trace = dir.join(format!("{tag}.csv"));
        let o = run(&[
            "run",
            graph.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--instance",
            &inst,
            "--trace",
            trace.to_str().unwrap(),
            // 37.8 s of cycles each, in this process: the same traces as the graphs'
            // processes (tests/inprocess.rs), without a process hop per node and cycle.
            "--in-process",
        ]);
        assert!(o.status.success(), "{tag}: {}", stderr(&o));
        assert_clean(&inst);
        trace
    };
    let real = run_graph(&root().join("graphs/paper_real_load.ron"), "real");
    let parker = truth(&root().join("params/rig_real_load_noisy.ron"));
    // 2. identify on the rig.
    let spec = dir.join("parker_identified.ron");
    let (v, _) = identify_graph(
        &root().join("graphs/identify_parker.ron"),
        &dir,
        "parker",
        // In this process (the same trace as the graph's processes, tests/inprocess.rs):
        // the run is 37.8 s of cycles.
        &[
            "--out".to_string(),
            spec.display().to_string(),
            "--in-process".to_string(),
        ],
    );
    check(&v, "j", parker.0, 0.02, "Parker rotor, identify --graph");
    check(&v, "b", parker.1, 0.10, "Parker rotor, identify --graph");
    let (c, cs, _) = figure(&v, "coulomb");
    eprintln!(
        "Parker rotor, identify --graph: coulomb = {c:.3e} ± {cs:.1e} (truth {:.1e})",
        parker.2
    );
    assert!(
        (c - parker.2).abs() <= 3.0 * cs.max(1e-5),
        "coulomb {c} ± {cs}"
    );
    // 3. the emulated-load graph with the identified spec.
    let src = std::fs::read_to_string(root().join("graphs/paper_emulated_identified.ron")).unwrap();
    assert!(src.contains("\"../out/parker_identified.ron\""));
    let src = src
        .replace(
            "\"../out/parker_identified.ron\"",
            &format!("{:?}", spec.display().to_string()),
        )
        .replace("\"../", "\"@ROOT@/");
    let graph = write_graph(&dir, "emulated_identified.ron", &src);
    let emu = run_graph(&graph, "emulated");
    let (ta, tb) = (Trace::read(&real), Trace::read(&emu));
    let whole = hil_tools::compare::compare_signals(&ta.values("Vdmf"), &tb.values("Vdmf"), DT);
    let t = ta.values("t");
    let pick = |v: Vec<f64>| -> Vec<f64> {
        v.into_iter()
            .zip(&t)
            .filter(|(_, t)| **t < 6.0)
            .map(|(x, _)| x)
            .collect()
    };
    let chirp =
        hil_tools::compare::compare_signals(&pick(ta.values("Vdmf")), &pick(tb.values("Vdmf")), DT);
    eprintln!(
        "Parker rotor, emulated with the identified spec: Vdmf RMS error {:.3} % of {:.1} rad/s (chirp part {:.3} % of {:.1} rad/s)",
        whole.rms_error_pct, whole.range, chirp.rms_error_pct, chirp.range
    );
    assert!(whole.range > 100.0, "{whole:?}");
    assert!(whole.rms_error_pct <= 2.0, "{whole:?}");
    assert!(chirp.rms_error_pct <= 2.0, "{chirp:?}");
    // The real-load run's own trace, offline: a chirp that reverses all the time, so the
    // response comes from the whole record with Coulomb friction taken off.
    let mut args = base_args(&real, &dir, "chirp");
    args.extend(
        [
            "--rig",
            root()
                .join("params/rig_real_load_noisy.ron")
                .to_str()
                .unwrap(),
        ]
        .map(String::from),
    );
    let v = identify(&args, "Parker rotor, real-load run");
    check(&v, "j", parker.0, 0.02, "Parker rotor, real-load run");
    check(&v, "b", parker.1, 0.10, "Parker rotor, real-load run");
}

/// Bad graphs for identification: exit 2 and one sentence naming the graph file's line and
/// column and what to add, before anything starts. Also `hil check`'s errors of the
/// `SpeedLoop` kind (ramps and speeds beyond the rig, a voltage amplifier).
#[test]
fn bad_identification_graphs_exit_2_with_the_reason() {
    let dir = scratch("idg-bad");
    let base = std::fs::read_to_string(root().join("graphs/identify_load.ron"))
        .unwrap()
        .replace("\"../", "\"@ROOT@/");
    let variant = |name: &str, from: &str, to: &str| -> PathBuf {
        assert!(base.contains(from), "{from}");
        write_graph(&dir, name, &base.replace(from, to))
    };
    let expect = |args: &[&str], want: &[&str]| {
        let o = run(args);
        let e = stderr(&o);
        eprintln!("hil {}\n  → {e}", args.join(" "));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        for w in want {
            assert!(e.contains(w), "{args:?}: expected {w:?} in {e}");
        }
        assert!(
            !stdout(&o).contains("cycles"),
            "a run started: {}",
            stdout(&o)
        );
    };
    let identify_bad = |graph: &Path, want: &[&str]| {
        let inst = instance("idg-bad");
        expect(
            &[
                "identify",
                "--graph",
                graph.to_str().unwrap(),
                "--instance",
                &inst,
            ],
            want,
        );
        assert_clean(&inst);
    };
    // No speed loop: the paper's open-loop real-load graph.
    identify_bad(
        &root().join("graphs/paper_real_load.ron"),
        &[
            "paper_real_load.ron:",
            "no `SpeedLoop` node",
            "graphs/identify_load.ron",
        ],
    );
    // The sensors are not recorded.
    let g = variant(
        "unrecorded.ron",
        "ports: [\"rig.sensors\", \"rig.applied\", \"drive.out\", \"speed.cmd\"]",
        "ports: [\"rig.applied\", \"drive.out\", \"speed.cmd\"]",
    );
    identify_bad(
        &g,
        &[
            "unrecorded.ron:",
            "`rig.sensors.i1`",
            "add \"rig.sensors\" to `record.ports`",
        ],
    );
    // Only the angle recorded under a name of its own: the current is still missing.
    let g = variant(
        "aliased.ron",
        "record: (ports: [\"rig.sensors\", \"rig.applied\", \"drive.out\", \"speed.cmd\"])",
        "record: (ports: [\"speed.cmd\"], columns: {\"angle\": \"rig.sensors.count1\"})",
    );
    identify_bad(&g, &["aliased.ron:", "`rig.sensors.i1`"]);
    // No recorder at all.
    let no_rec = base
        .replace("        \"recorder\": Recorder(path: \"@ROOT@/out/identify_load.csv\"),\n", "")
        .replace(
            "    record: (ports: [\"rig.sensors\", \"rig.applied\", \"drive.out\", \"speed.cmd\"]),\n",
            "",
        );
    assert_ne!(no_rec, base);
    let g = write_graph(&dir, "no_recorder.ron", &no_rec);
    identify_bad(&g, &["no_recorder.ron:", "no `Recorder` node"]);
    // The loop does not drive the actuator.
    let g = variant(
        "undriven.ron",
        "        (from: \"speed.cmd\", to: \"rig.u1\"),\n",
        "",
    );
    identify_bad(
        &g,
        &["undriven.ron:", "`rig.u1` is not driven", "speed.cmd"],
    );
    // An excitation beyond half the current limit (1 A per line: peaks of several A).
    let g = variant(
        "loud.ron",
        "amplitude: 0.05, // A per line",
        "amplitude: 1.0,",
    );
    identify_bad(
        &g,
        &["loud.ron:", "peaks at", "half the current limit (2.500 A)"],
    );
    // `hil check` of the speed loop itself: ramps too steep, a speed the supply cannot
    // give, a voltage amplifier.
    let g = variant("steep.ron", "accel: 2000.0,", "accel: 50000.0,");
    expect(
        &["check", g.to_str().unwrap()],
        &["steep.ron:", "`accel`", "half the current limit"],
    );
    let g = variant(
        "fast.ron",
        "(speed: -320.0, hold: 1.5)",
        "(speed: -600.0, hold: 1.5)",
    );
    expect(
        &["check", g.to_str().unwrap()],
        &["fast.ron:", "profile[7].speed", "supply allows"],
    );
    let volt = write_graph(
        &dir,
        "rig_volt.ron",
        &std::fs::read_to_string(root().join("params/rig_identify_load.ron"))
            .unwrap()
            .replace("\"pa228.ron\"", "\"@ROOT@/params/pa228_voltage.ron\"")
            .replace("\"pittman_9232.ron\"", "\"@ROOT@/params/pittman_9232.ron\"")
            .replace(
                "\"shaft_steel_8mm.ron\"",
                "\"@ROOT@/params/shaft_steel_8mm.ron\"",
            )
            .replace("\"../loads/", "\"@ROOT@/loads/")
            .replace(
                "\"encoder_500cpr.ron\"",
                "\"@ROOT@/params/encoder_500cpr.ron\"",
            ),
    );
    let g = variant(
        "volt.ron",
        "        \"speed\": SpeedLoop(\n            rig: \"@ROOT@/params/rig_identify_load.ron\",",
        &format!(
            "        \"speed\": SpeedLoop(\n            rig: {:?},",
            volt.display().to_string()
        ),
    );
    expect(
        &["check", g.to_str().unwrap()],
        &["volt.ron:", "voltage amplifier"],
    );
    // --graph and --trace together: clap's usage error.
    let o = run(&[
        "identify",
        "--graph",
        "graphs/identify_load.ron",
        "--trace",
        "x.csv",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
