//! `hil calibrate-rig` (docs/calibration.md): the calibration runs the experiment of
//! graphs/calibrate_rig.ron on a sim rig whose true motors are off the rig file, writes
//! CALIBRATED.ron, and the emulator given that file reproduces the real-load runs; the
//! drift check; bad input.
//!
//! Each case copies graphs/calibrate_rig.ron, params/ and loads/reference_disc.ron into a
//! scratch folder and writes the sim rig's truth (params/rig_calibrate_sim.ron there) from
//! the datasheet rig file params/rig_emulated_load_noisy.ron with per-motor errors. The
//! calibration reads the traces only; the emulation is judged on the in-process lockstep
//! harness (`hil_models::emulation::search::Pair`, cycle for cycle what `hil run` does:
//! models/tests/emulation_goals.rs) with the Parker rotor and the fan, quantisation and
//! current noise on, the law of graphs/paper_emulated_load.ron and fan_emulated_load.ron.

mod common;
use common::*;
use hil_models::MotorParams;
use hil_models::emulation::search::Pair;
use hil_models::emulation::{EmulatorRig, LawSpec};
use hil_models::fidelity::SpeedError;
use hil_models::load::LoadSpec;
use hil_models::random::hash_uniform;
use hil_models::rig::RigParams;
use hil_models::signal::SignalSpec;
use std::path::{Path, PathBuf};

/// Relative errors of the true motors against the rig file, in the order of [`NAMES`].
type Truth = [f64; 8];

const NAMES: [&str; 8] = ["J1", "B1", "Tc1", "Kt1", "J2", "B2", "Tc2", "Kt2"];

/// The box: ±10 % J, ±20 % B and Coulomb, ±5 % Kt, per motor.
const BOX: Truth = [0.10, 0.20, 0.20, 0.05, 0.10, 0.20, 0.20, 0.05];

/// The goal, % of Vdmf's range.
const GOAL_RMS: f64 = 1.0;
const GOAL_MAX: f64 = 3.0;

fn show(t: &Truth) -> String {
    NAMES
        .iter()
        .zip(t)
        .map(|(n, v)| format!("{n} {:+.0}%", 100.0 * v))
        .collect::<Vec<_>>()
        .join(" ")
}

fn perturbed(m: &MotorParams, e: &[f64]) -> MotorParams {
    let mut m = m.clone();
    m.j *= 1.0 + e[0];
    m.b *= 1.0 + e[1];
    m.coulomb *= 1.0 + e[2];
    m.kt *= 1.0 + e[3];
    m.ke *= 1.0 + e[3];
    m
}

fn rig(name: &str) -> RigParams {
    RigParams::load(&root().join("params").join(name)).unwrap()
}

/// The true rig: the datasheet rig file with each motor off by `t`.
fn truth_rig(t: &Truth) -> RigParams {
    let mut p = rig("rig_emulated_load_noisy.ron");
    p.actuator = perturbed(&p.actuator, &t[0..4]);
    p.load_motor = Some(perturbed(p.load_motor.as_ref().unwrap(), &t[4..8]));
    p.noise.seed = 31;
    p
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// A scratch copy of the experiment with the sim rig's truth `t`; returns the graph.
fn setup(dir: &Path, t: &Truth) -> PathBuf {
    let r = root();
    copy_dir(&r.join("params"), &dir.join("params"));
    std::fs::create_dir_all(dir.join("graphs")).unwrap();
    std::fs::create_dir_all(dir.join("loads")).unwrap();
    std::fs::create_dir_all(dir.join("out")).unwrap();
    std::fs::copy(
        r.join("loads/reference_disc.ron"),
        dir.join("loads/reference_disc.ron"),
    )
    .unwrap();
    let graph = dir.join("graphs/calibrate_rig.ron");
    std::fs::copy(r.join("graphs/calibrate_rig.ron"), &graph).unwrap();
    let text = ron::ser::to_string_pretty(
        &truth_rig(t),
        ron::ser::PrettyConfig::default().struct_names(true),
    )
    .unwrap();
    std::fs::write(dir.join("params/rig_calibrate_sim.ron"), text).unwrap();
    graph
}

/// Runs `hil calibrate-rig --in-process` on the truth `t`; returns the calibrated rig file.
fn calibrate(dir: &Path, t: &Truth, tag: &str) -> PathBuf {
    let graph = setup(dir, t);
    let out = dir.join("out/calibrated.ron");
    // `HIL_BIN` runs another build of `hil` (a copy, for a long measurement while the
    // tree is rebuilt).
    let mut cmd = match std::env::var_os("HIL_BIN") {
        Some(b) => std::process::Command::new(b),
        None => hil(),
    };
    let o = cmd
        .arg("calibrate-rig")
        .arg(&graph)
        .arg("--rig")
        .arg(dir.join("params/rig_emulated_load_noisy.ron"))
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .arg(dir.join("out/calibrated.json"))
        .args(["--in-process", "--instance", &instance(tag)])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn td(a: f64, s: f64) -> SignalSpec {
    ron::from_str(&format!(
        "Sum([Chirp(f0: 0.5, f1: 20.0, duration: 6.0, amplitude: {a}), \
         Step(time: 6.0, amplitude: {s}), Step(time: 6.5, amplitude: -{}), \
         Step(time: 7.0, amplitude: {s})])",
        2.0 * s
    ))
    .unwrap()
}

/// The Parker-rotor and fan pairs of the truth `t` (graphs/paper_*.ron, fan_*.ron: 8 s at
/// 1 kHz, the real-load rig with the true actuator, the emulation rig with both true motors).
fn pairs(t: &Truth) -> [Pair; 2] {
    let truth = truth_rig(t);
    let dir = root().join("params");
    let real = |name: &str| {
        let mut r = rig(name);
        r.actuator = truth.actuator.clone();
        r
    };
    let mut emulated = truth.clone();
    emulated.noise = rig("rig_emulated_load_noisy.ron").noise;
    [
        Pair::new(
            &dir,
            &real("rig_real_load_noisy.ron"),
            &emulated,
            &LoadSpec::Inertia { j: 2e-6, b: 1e-6 },
            &td(0.2, 0.25),
            8000,
            1e-3,
        )
        .unwrap(),
        Pair::new(
            &dir,
            &real("rig_fan_real_load_noisy.ron"),
            &emulated,
            &LoadSpec::Fan {
                j: 3e-6,
                b1: 1e-6,
                b2: 2e-6,
            },
            &td(0.5, 0.6),
            8000,
            1e-3,
        )
        .unwrap(),
    ]
}

fn law() -> LawSpec {
    LawSpec::model_following(40.0)
}

/// One case: the errors (Parker, fan) with the datasheet rig file and with CALIBRATED.ron.
struct Case {
    truth: Truth,
    uncalibrated: [SpeedError; 2],
    calibrated: [SpeedError; 2],
}

fn case(t: &Truth, tag: &str) -> Case {
    let dir = scratch(tag);
    let cal = RigParams::load(&calibrate(&dir, t, tag)).unwrap();
    let nominal = rig("rig_emulated_load_noisy.ron");
    let know = |r: &RigParams| EmulatorRig::from_rig(r, 1e-3).unwrap();
    let p = pairs(t);
    let e = |pair: &Pair, r: &RigParams| pair.evaluate_known(&law(), &know(r)).unwrap();
    Case {
        truth: *t,
        uncalibrated: [e(&p[0], &nominal), e(&p[1], &nominal)],
        calibrated: [e(&p[0], &cal), e(&p[1], &cal)],
    }
}

fn line(c: &Case) -> String {
    let f = |e: &SpeedError| format!("{:.3} / {:.3}", e.rms_pct, e.max_pct);
    format!(
        "| {} | {} | {} | {} | {} |",
        show(&c.truth),
        f(&c.uncalibrated[0]),
        f(&c.calibrated[0]),
        f(&c.uncalibrated[1]),
        f(&c.calibrated[1])
    )
}

fn meets(e: &SpeedError) -> bool {
    e.rms_pct <= GOAL_RMS && e.max_pct <= GOAL_MAX
}

/// The corners of the box (2⁸ = 256), in binary order (bit i set: error i at +bound).
fn corners() -> Vec<Truth> {
    (0..256u32)
        .map(|m| {
            let mut t = [0.0; 8];
            for (i, v) in t.iter_mut().enumerate() {
                *v = if m >> i & 1 == 1 { BOX[i] } else { -BOX[i] };
            }
            t
        })
        .collect()
}

/// `n` points uniform in the box, deterministic (seed 24).
fn random_points(n: usize) -> Vec<Truth> {
    (0..n)
        .map(|k| {
            let mut t = [0.0; 8];
            for (i, v) in t.iter_mut().enumerate() {
                *v = (2.0 * hash_uniform(24, (k * 8 + i) as u64) - 1.0) * BOX[i];
            }
            t
        })
        .collect()
}

/// The cases of `truths` on two threads, in order; each printed as it is done.
fn run_cases(truths: &[Truth], tag: &str) -> Vec<Case> {
    let half = truths.len().div_ceil(2);
    let (a, b) = truths.split_at(half);
    let one = |t: &Truth| {
        let c = case(t, tag);
        eprintln!("done: {}", line(&c));
        c
    };
    std::thread::scope(|s| {
        let h = s.spawn(|| b.iter().map(one).collect::<Vec<_>>());
        let mut out: Vec<Case> = a.iter().map(one).collect();
        out.extend(h.join().unwrap());
        out
    })
}

fn report(cases: &[Case]) {
    eprintln!(
        "| truth (error of the true motors against the rig file) | Parker, rig file: RMS / max % | Parker, calibrated | fan, rig file | fan, calibrated |"
    );
    eprintln!("|---|---|---|---|---|");
    for c in cases {
        eprintln!("{}", line(c));
    }
    let worst = |f: &dyn Fn(&Case) -> [SpeedError; 2]| {
        cases
            .iter()
            .flat_map(f)
            .fold((0.0f64, 0.0f64), |(r, m), e| {
                (r.max(e.rms_pct), m.max(e.max_pct))
            })
    };
    let (ur, um) = worst(&|c| c.uncalibrated);
    let (cr, cm) = worst(&|c| c.calibrated);
    eprintln!(
        "worst of {} cases: rig file {ur:.3} % RMS / {um:.3} % max; calibrated {cr:.3} % RMS / {cm:.3} % max",
        cases.len()
    );
}

/// The suite's subset of the box: the two corners where the motors are off in opposite
/// directions in everything (the split `emulation_limits` shows unobservable on the coupled
/// shaft), and two random points. The calibrated emulation meets 1 % RMS and 3 % max on
/// both loads; the datasheet rig file does not (so the check can fail).
#[test]
fn calibrated_emulation_meets_the_goal_on_a_subset_of_the_box() {
    let mut truths = vec![
        [0.10, 0.20, 0.20, 0.05, -0.10, -0.20, -0.20, -0.05],
        [-0.10, -0.20, -0.20, -0.05, 0.10, 0.20, 0.20, 0.05],
    ];
    truths.extend(random_points(2));
    let cases = run_cases(&truths, "cal");
    report(&cases);
    for c in &cases {
        for (k, e) in c.calibrated.iter().enumerate() {
            assert!(meets(e), "{} load {k}: {e:?}", show(&c.truth));
        }
    }
    assert!(
        cases
            .iter()
            .any(|c| c.uncalibrated.iter().any(|e| !meets(e))),
        "the datasheet rig file already meets the goal: the subset tests nothing"
    );
}

/// The measurement: all 256 corners of the box and 20 random points (about 12 s each in a
/// debug build, on two threads); prints the table of docs/emulation.md and the worst case.
/// `cargo test --release --test calibrate_rig -- --ignored --nocapture measure_the_box`.
#[test]
#[ignore]
fn measure_the_box() {
    let mut truths = corners();
    truths.extend(random_points(20));
    let cases = run_cases(&truths, "box");
    report(&cases);
    let failing: Vec<String> = cases
        .iter()
        .filter(|c| !c.calibrated.iter().all(meets))
        .map(line)
        .collect();
    eprintln!(
        "{} of {} cases miss the goal calibrated",
        failing.len(),
        cases.len()
    );
    for f in &failing {
        eprintln!("{f}");
    }
}

/// Runs `hil calibrate-rig` with `args`; returns (exit code, stdout, stderr).
fn calibrate_rig(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let o = hil().arg("calibrate-rig").args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// `--check`: the rig the file was calibrated on (another noise seed) matches it, both in
/// process and over shared memory with the same table; the same rig with the load motor's
/// Coulomb friction 8 % up (≈ 15 σ) does not, exit 1 naming `load_motor.coulomb`.
#[test]
fn the_drift_check_names_the_figure_that_moved() {
    let dir = scratch("drift");
    let t = [0.05, -0.1, 0.1, 0.02, -0.05, 0.1, -0.1, -0.02];
    let cal = calibrate(&dir, &t, "drift");
    let graph = dir.join("graphs/calibrate_rig.ron");
    let write_truth = |p: &RigParams| {
        let text =
            ron::ser::to_string_pretty(p, ron::ser::PrettyConfig::default().struct_names(true))
                .unwrap();
        std::fs::write(dir.join("params/rig_calibrate_sim.ron"), text).unwrap();
    };
    let mut same = truth_rig(&t);
    same.noise.seed = 32;
    write_truth(&same);
    let check = |in_process: bool, tag: &str| {
        let inst = instance(tag);
        let mut args: Vec<&std::ffi::OsStr> = vec![
            graph.as_os_str(),
            "--check".as_ref(),
            cal.as_os_str(),
            "--instance".as_ref(),
            inst.as_ref(),
        ];
        if in_process {
            args.push("--in-process".as_ref());
        }
        calibrate_rig(&args)
    };
    let (code, out, err) = check(true, "dri");
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("the rig matches"), "{out}");
    let (code_p, out_p, err_p) = check(false, "drp");
    assert_eq!(code_p, 0, "{out_p}\n{err_p}");
    let table = |s: &str| {
        s.lines()
            .filter(|l| l.starts_with("actuator.") || l.starts_with("load_motor."))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(table(&out), table(&out_p));
    assert_eq!(table(&out).lines().count(), 6, "{out}");
    let mut moved = same.clone();
    moved.load_motor.as_mut().unwrap().coulomb *= 1.08;
    write_truth(&moved);
    let (code, out, err) = check(true, "drm");
    assert_eq!(code, 1, "{out}\n{err}");
    assert!(
        err.contains("load_motor.coulomb") && !err.contains("actuator."),
        "{out}\n{err}"
    );
}

/// Bad input is exit 2 before anything runs, one sentence naming the file and the field: a
/// graph that is not a calibration experiment, a rig file without the load motor, a disc
/// without its inertia, a `--check` file that was never calibrated.
#[test]
fn bad_input_names_the_file_and_the_field() {
    let r = root();
    let dir = scratch("calbad");
    let graph = r.join("graphs/calibrate_rig.ron");
    let rig = r.join("params/rig_emulated_load_noisy.ron");
    let out = dir.join("cal.ron");
    let disc = dir.join("disc.ron");
    std::fs::write(&disc, "ReferenceDisc(\n    diameter: 0.04, // m\n)\n").unwrap();
    let not_exp = r.join("graphs/identify_load.ron");
    let real_rig = r.join("params/rig_real_load_noisy.ron");
    let cases: Vec<(Vec<&std::ffi::OsStr>, &str, &str)> = vec![
        (
            vec![
                not_exp.as_os_str(),
                "--rig".as_ref(),
                rig.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            "identify_load.ron:",
            "not a calibration experiment: `rig.i2`",
        ),
        (
            vec![
                graph.as_os_str(),
                "--rig".as_ref(),
                real_rig.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            "rig_real_load_noisy.ron:",
            "`load_motor`",
        ),
        (
            vec![
                graph.as_os_str(),
                "--rig".as_ref(),
                rig.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
                "--disc".as_ref(),
                disc.as_os_str(),
            ],
            "disc.ron:",
            "`mass` is missing",
        ),
        (
            vec![graph.as_os_str(), "--check".as_ref(), rig.as_os_str()],
            "rig_emulated_load_noisy.ron:",
            "`actuator` is not calibrated",
        ),
    ];
    for (args, file, field) in cases {
        let (code, stdout, err) = calibrate_rig(&args);
        assert_eq!(code, 2, "{args:?}: {stdout}\n{err}");
        assert!(err.contains(file) && err.contains(field), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!stdout.contains("step"), "something ran: {stdout}");
    }
    assert!(!out.exists());
}
