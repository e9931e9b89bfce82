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
    let cases = [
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
    ];
    for (tag, excitation, method) in cases {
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

/// The loop closes: the sim rig's real-load run of the Parker rotor (graphs/
/// paper_real_load.ron) is identified, the emulated-load graph runs with the identified
/// spec instead of loads/parker_rotor.ron, and its speed reproduces the real-load run
/// within the emulation tests' bound (2 % RMS of the range, whole record and chirp part).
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
        ]);
        assert!(o.status.success(), "{tag}: {}", stderr(&o));
        assert_clean(&inst);
        trace
    };
    let real = run_graph(&root().join("graphs/paper_real_load.ron"), "real");
    let spec = dir.join("parker_identified.ron");
    let mut args = base_args(&real, &dir, "parker");
    args.extend(
        [
            "--rig",
            root()
                .join("params/rig_real_load_noisy.ron")
                .to_str()
                .unwrap(),
            "--out",
            spec.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let png = dir.join("parker.png");
    args.extend(["--plot".to_string(), png.display().to_string()]);
    let v = identify(&args, "Parker rotor");
    // The chirp about zero speed reverses the shaft all the time: the response comes from
    // the whole record with Coulomb friction taken off, and the Bode plot is drawn.
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    check(&v, "j", 2.0e-6, 0.02, "Parker rotor");
    check(&v, "b", 1.0e-6, 0.10, "Parker rotor");
    let (c, cs, _) = figure(&v, "coulomb");
    eprintln!("Parker rotor: coulomb = {c:.3e} ± {cs:.1e} (loads/parker_rotor.ron: none)");
    let src = std::fs::read_to_string(root().join("graphs/paper_emulated_load.ron"))
        .unwrap()
        .replace(
            "\"../loads/parker_rotor.ron\"",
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
}
