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

/// The issue's box: ±10 % J, ±20 % B and Coulomb, ±5 % Kt, per motor.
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

/// Runs `hil calibrate-rig GRAPH --rig (the datasheet file of dir) --out dir/out/NAME.ron
/// --json dir/out/NAME.json --instance (of tag) ARGS`; asserts that it succeeds and leaves
/// nothing behind, returns the calibrated rig file.
fn calibrate_as(dir: &Path, graph: &Path, name: &str, args: &[&str], tag: &str) -> PathBuf {
    let out = dir.join(format!("out/{name}.ron"));
    let inst = instance(tag);
    // `HIL_BIN` runs another build of `hil` (a copy, for a long measurement while the
    // tree is rebuilt).
    let mut cmd = match std::env::var_os("HIL_BIN") {
        Some(b) => std::process::Command::new(b),
        None => hil(),
    };
    let o = cmd
        .arg("calibrate-rig")
        .arg(graph)
        .arg("--rig")
        .arg(dir.join("params/rig_emulated_load_noisy.ron"))
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .arg(out.with_extension("json"))
        .args(["--instance", &inst])
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert_clean(&inst);
    out
}

/// Runs `hil calibrate-rig --in-process` on the truth `t`; returns the calibrated rig file.
fn calibrate(dir: &Path, t: &Truth, tag: &str) -> PathBuf {
    let graph = setup(dir, t);
    calibrate_as(dir, &graph, "calibrated", &["--in-process"], tag)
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
fn calibrate_rig<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> (i32, String, String) {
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
/// without its inertia, a `--check` file that was never calibrated, a `--plot` that is
/// neither PNG nor SVG.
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
    // `hil calibrate-rig G --rig R --out OUT EXTRA...`
    let args = |g: &Path, r: &Path, extra: &[&str]| -> Vec<std::ffi::OsString> {
        let mut v = vec![
            g.into(),
            "--rig".into(),
            r.into(),
            "--out".into(),
            (&out).into(),
        ];
        v.extend(extra.iter().map(|&e| e.into()));
        v
    };
    let cases: Vec<(Vec<std::ffi::OsString>, &str, &str)> = vec![
        (
            args(&not_exp, &rig, &[]),
            "identify_load.ron:",
            "not a calibration experiment: `rig.i2`",
        ),
        (
            args(&graph, &real_rig, &[]),
            "rig_real_load_noisy.ron:",
            "`load_motor`",
        ),
        (
            args(&graph, &rig, &["--disc", disc.to_str().unwrap()]),
            "disc.ron:",
            "`mass` is missing",
        ),
        (
            vec![graph.clone().into(), "--check".into(), rig.clone().into()],
            "rig_emulated_load_noisy.ron:",
            "`actuator` is not calibrated",
        ),
        (
            args(&graph, &rig, &["--plot", "fits.jpg"]),
            "--plot fits.jpg",
            "end the output file name with .png or .svg",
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

/// Each motor's J, B, Coulomb friction and Kt (in the order of [`NAMES`]) of a
/// calibration's `--json`: (value, σ).
fn figures(json: &Path) -> [(f64, f64); 8] {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let mut out = [(0.0, 0.0); 8];
    for (k, (m, f)) in ["actuator", "load_motor"]
        .iter()
        .flat_map(|m| ["j", "b", "coulomb", "kt"].map(|f| (m, f)))
        .enumerate()
    {
        let x = &v[m][f];
        out[k] = (x["value"].as_f64().unwrap(), x["std"].as_f64().unwrap());
    }
    out
}

/// The true J, B, Coulomb friction and Kt of both motors of `r` (order of [`NAMES`]).
fn true_figures(r: &RigParams) -> [f64; 8] {
    let (a, l) = (&r.actuator, r.load_motor.as_ref().unwrap());
    [a.j, a.b, a.coulomb, a.kt, l.j, l.b, l.coulomb, l.kt]
}

/// What the fit of step `step` (`free`, ...) of motor `k` says in a calibration's `--json`.
fn step_fit(json: &Path, step: &str, k: usize, what: &str) -> u64 {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    v["fits"][step.replace('-', "_")][k][what].as_u64().unwrap()
}

/// `graph` with fallbacks on both motors in every step: the actuator's speed loop crashes
/// in cycle 5000 (the −80 rad/s plateau) and its restart comes back in the next cycle, the
/// load motor's crashes in cycle 25000 (the multisine) and stays down, so that the rig holds
/// its last current 20 cycles, ramps it to zero over 20 and applies zero to the end (760
/// cycles). The trace records the rig's ports only: in lockstep the row of a cycle that
/// lacks a recorded port's sample is lost (`flags.lost`), and these rows are to be fitted.
fn with_crashes(graph: &Path) -> PathBuf {
    let mut text = std::fs::read_to_string(graph).unwrap();
    let record = r#"record: (ports: ["rig.sensors", "rig.applied", "drive.out", "speed1.cmd", "speed2.cmd"]),"#;
    assert!(text.contains(record));
    text = text.replace(
        record,
        r#"record: (ports: ["rig.sensors", "rig.applied", "drive.out"]),"#,
    );
    let end = text.rfind(')').unwrap();
    let faults = r#"    faults: [
        (node: "speed1", cycle: 5000, fault: Exit),
        (node: "speed2", cycle: 25000, fault: Exit),
        (node: "speed2", cycle: 25000, fault: Exit, generation: 2),
    ],
    restart: (
        nodes: {
            "speed1": OnFailure(max: 1, within: 100.0, backoff: 0.01),
            "speed2": OnFailure(max: 1, within: 100.0, backoff: 0.01),
        },
        then: Continue,
    ),
"#;
    let out = graph.with_file_name("calibrate_rig_crashes.ron");
    std::fs::write(&out, format!("{}{faults}{}", &text[..end], &text[end..])).unwrap();
    out
}

/// Makes a lockstep trace look like a realtime run that stalled: before every `every`-th
/// row, 1 to 15 cycles skipped (`flags.skipped`; `cycle` and `t` jump, and the angle does
/// not, as on the sim rig, which does not integrate the cycles a stall skips), and the
/// rig's sensors of every 997th row lost (NaN). Returns the cycles skipped and the rows lost.
fn stall(trace: &Path, every: usize) -> (u64, usize) {
    let text = std::fs::read_to_string(trace).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let names: Vec<&str> = header.split(',').collect();
    let col = |n: &str| names.iter().position(|c| *c == n).unwrap();
    let (cycle, t, skipped) = (col("cycle"), col("t"), col("flags.skipped"));
    let sensors: Vec<usize> = (0..names.len())
        .filter(|&i| names[i].starts_with("rig.sensors."))
        .collect();
    let (mut shift, mut lost) = (0u64, 0);
    let mut out = format!("{header}\n");
    for (r, line) in lines.enumerate() {
        let mut v: Vec<String> = line.split(',').map(String::from).collect();
        if r > 0 && r % every == 0 {
            let s = 1 + (r / every) as u64 % 15;
            shift += s;
            v[skipped] = s.to_string();
        }
        let c: u64 = v[cycle].parse::<u64>().unwrap() + shift;
        v[cycle] = c.to_string();
        v[t] = format!("{}", c as f64 * 1e-3);
        if r % 997 == 500 {
            for &i in &sensors {
                v[i] = "NaN".into();
            }
            lost += 1;
        }
        out += &v.join(",");
        out.push('\n');
    }
    std::fs::write(trace, out).unwrap();
    (shift, lost)
}

/// The sharp test of the realtime fit, deterministic (lockstep): fallbacks and stalls do
/// not spoil it. The same truth calibrated (1) clean; (2) with 761 fallback cycles in every
/// step (a crash of each speed loop, [`with_crashes`]; over processes), fitted as they are;
/// (3) with the traces of steps 1 and 2 of (2) turned into those of a stalling realtime run
/// (about 100 stalls of 1–15 cycles and 26 rows lost each, [`stall`]) and step 3 run
/// again. Every figure of (2) and (3) is within 1 σ of (1); the fits say what they saw.
/// `--plot` draws (2) as PNG and (3) as SVG, a panel per step and motor.
#[test]
fn fallbacks_and_stalls_do_not_spoil_the_fit() {
    let dir = scratch("calfb");
    let t = [-0.06, 0.15, -0.1, 0.03, 0.08, -0.12, 0.14, -0.04];
    let graph = setup(&dir, &t);
    let clean = calibrate_as(&dir, &graph, "clean", &["--in-process"], "calfc");
    let png = dir.join("out/crashes.png");
    let crashes = calibrate_as(
        &dir,
        &with_crashes(&graph),
        "crashes",
        &["--plot", png.to_str().unwrap()],
        "calfx",
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
    let json = crashes.with_extension("json");
    let with_crashes = figures(&json);
    for step in ["free", "disc-actuator", "disc-load-motor"] {
        for k in 0..2 {
            assert_eq!(step_fit(&json, step, k, "fallback"), 761, "{step}");
            assert_eq!(step_fit(&json, step, k, "filled"), 0, "{step}");
            assert_eq!(step_fit(&json, step, k, "left_out"), 0, "{step}");
        }
    }
    let mut missing = Vec::new();
    for step in ["free", "disc-actuator"] {
        let (skipped, lost) = stall(&dir.join(format!("out/crashes.{step}.csv")), 250);
        assert!(skipped > 500 && lost > 20, "{skipped} {lost}");
        missing.push(skipped + lost as u64);
    }
    // Step 3 again (clean, in process); the fit reads the stalled traces of steps 1 and 2.
    let svg = dir.join("out/crashes.svg");
    calibrate_as(
        &dir,
        &graph,
        "crashes",
        &[
            "--step",
            "3",
            "--in-process",
            "--plot",
            svg.to_str().unwrap(),
        ],
        "calfs",
    );
    for k in 0..2 {
        for (step, &m) in ["free", "disc-actuator"].iter().zip(&missing) {
            assert_eq!(step_fit(&json, step, k, "filled"), m, "{step}");
            assert!(step_fit(&json, step, k, "left_out") > 5000, "{step}");
        }
        assert_eq!(step_fit(&json, "disc-load-motor", k, "filled"), 0);
    }
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") || text.contains("<svg"),
        "not an SVG"
    );
    for step in ["free", "disc-actuator", "disc-load-motor"] {
        for motor in ["actuator", "load motor"] {
            assert!(
                text.contains(&format!("{step}, {motor}: J′")),
                "{step}, {motor}"
            );
        }
    }
    let want = figures(&clean.with_extension("json"));
    let truth = true_figures(&truth_rig(&t));
    for (run, got) in [("crashes", with_crashes), ("stalled", figures(&json))] {
        for (i, ((g, _), (w, s))) in got.iter().zip(&want).enumerate() {
            eprintln!(
                "{run} {}: {g:.5e} against {w:.5e} ± {s:.1e} clean ({:+.2} σ; truth {:.5e})",
                NAMES[i],
                (g - w) / s,
                truth[i]
            );
            assert!(
                (g - w).abs() <= *s,
                "{run} {}: {g} against {w} ± {s}",
                NAMES[i]
            );
        }
    }
}

/// `--mode realtime` over processes: the three steps at 1 kHz on the wall clock. However
/// loaded the machine (cycles missed, fallen back, skipped, rows lost), the calibration
/// succeeds and finds every figure near the truth: Kt, J and Coulomb friction within 3 %,
/// B within 15 % (lockstep: 0.3 % and 2 %). Its figures are `measure_realtime_beside_lockstep`'s.
#[test]
fn realtime_calibration_finds_the_truth() {
    let _rt = realtime_lock();
    let dir = scratch("calrt");
    let t = [0.07, -0.15, 0.12, 0.04, -0.08, 0.17, -0.14, -0.03];
    let graph = setup(&dir, &t);
    let out = calibrate_as(&dir, &graph, "realtime", &["--mode", "realtime"], "calrt");
    RigParams::load(&out).unwrap();
    let got = figures(&out.with_extension("json"));
    for (i, ((g, _), truth)) in got.iter().zip(true_figures(&truth_rig(&t))).enumerate() {
        let bound = if NAMES[i].starts_with('B') {
            0.15
        } else {
            0.03
        };
        assert!(
            (g / truth - 1.0).abs() < bound,
            "{}: {g} against the truth {truth}",
            NAMES[i]
        );
    }
}

/// A scratch copy of the committed experiment and its emulation graphs (the truth
/// params/rig_calibrate_sim.ron as committed), with the fan pair as the Parker one is
/// (graphs/calibrated_rig_fan_*.ron there: fan_real_load.ron on the true actuator,
/// fan_emulated_load.ron on the true motors with the calibrated or the datasheet file).
fn committed(dir: &Path) -> PathBuf {
    let r = root();
    copy_dir(&r.join("params"), &dir.join("params"));
    copy_dir(&r.join("loads"), &dir.join("loads"));
    copy_dir(&r.join("graphs"), &dir.join("graphs"));
    std::fs::create_dir_all(dir.join("out")).unwrap();
    let sub = |from: &str, to: &str, pairs: &[(&str, &str)]| {
        let mut text = std::fs::read_to_string(r.join(from)).unwrap();
        for (a, b) in pairs {
            assert!(text.contains(a), "{from}: {a}");
            text = text.replace(a, b);
        }
        std::fs::write(dir.join(to), text).unwrap();
    };
    sub(
        "params/rig_calibrate_sim_real_load.ron",
        "params/rig_calibrate_sim_fan_real_load.ron",
        &[("parker_rotor.ron", "fan.ron"), ("seed: 11", "seed: 13")],
    );
    sub(
        "graphs/fan_real_load.ron",
        "graphs/calibrated_rig_fan_real_load.ron",
        &[(
            "rig_fan_real_load_noisy.ron",
            "rig_calibrate_sim_fan_real_load.ron",
        )],
    );
    let sim = (
        r#"SimRig(params: "../params/rig_emulated_load_noisy.ron")"#,
        r#"SimRig(params: "../params/rig_calibrate_sim.ron")"#,
    );
    sub(
        "graphs/fan_emulated_load.ron",
        "graphs/calibrated_rig_fan_emulated.ron",
        &[
            sim,
            (
                r#"rig: "../params/rig_emulated_load_noisy.ron""#,
                r#"rig: "../out/rig_calibrated.ron""#,
            ),
        ],
    );
    sub(
        "graphs/fan_emulated_load.ron",
        "graphs/calibrated_rig_fan_emulated_datasheet.ron",
        &[sim],
    );
    dir.join("graphs/calibrate_rig.ron")
}

/// `hil run GRAPH --mode MODE` in `dir`; returns the trace and the summary.
fn run_in(dir: &Path, graph: &str, mode: &str) -> (hil_tools::trace::Trace, serde_json::Value) {
    let g = dir.join(format!("graphs/{graph}.ron"));
    let trace = dir.join(format!("out/{graph}.{mode}.csv"));
    let json = dir.join(format!("out/{graph}.{mode}.json"));
    let inst = instance("calm");
    let o = hil()
        .arg("run")
        .arg(&g)
        .args(["--mode", mode, "--instance", &inst])
        .arg("--trace")
        .arg(&trace)
        .arg("--summary-json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{graph} {mode}: {}", stderr(&o));
    assert_clean(&inst);
    (
        hil_tools::trace::Trace::read(&trace).unwrap(),
        summary(&json),
    )
}

/// The measurement of docs/calibration.md's realtime section, realtime beside lockstep: the
/// committed experiment (graphs/calibrate_rig.ron on the truth params/rig_calibrate_sim.ron)
/// calibrated in lockstep (`--in-process`) and on the wall clock (`--mode realtime`), each
/// figure against the truth, with what the realtime fits saw; then, in each mode with that
/// mode's CALIBRATED.ron, the Parker rotor (graphs/calibrated_rig_*.ron) and the fan
/// emulated and compared with the real-load run (Vdmf, % of its range), the datasheet file
/// beside. Wall-clock figures mean something only on a quiet machine and a release build:
/// `cargo test --release --test calibrate_rig -- --ignored --nocapture measure_realtime`.
#[test]
#[ignore]
fn measure_realtime_beside_lockstep() {
    let _rt = realtime_lock();
    let dir = scratch("calmeasure");
    let graph = committed(&dir);
    let truth = true_figures(&RigParams::load(&dir.join("params/rig_calibrate_sim.ron")).unwrap());
    let mut cal = Vec::new();
    let mut emu = Vec::new();
    let pairs = [
        (
            "Parker",
            "calibrated_rig_real_load",
            "calibrated_rig_emulated",
            "calibrated_rig_emulated_datasheet",
        ),
        (
            "fan",
            "calibrated_rig_fan_real_load",
            "calibrated_rig_fan_emulated",
            "calibrated_rig_fan_emulated_datasheet",
        ),
    ];
    for (mode, args) in [
        ("lockstep", ["--in-process"]),
        ("realtime", ["--mode=realtime"]),
    ] {
        let start = std::time::Instant::now();
        let out = calibrate_as(&dir, &graph, "rig_calibrated", &args, "calms");
        let took = start.elapsed().as_secs_f64();
        let json = out.with_extension("json");
        let seen: Vec<String> = ["free", "disc-actuator", "disc-load-motor"]
            .iter()
            .map(|s| {
                let f = |w| step_fit(&json, s, 0, w).max(step_fit(&json, s, 1, w));
                format!(
                    "{s}: {} filled, {} left out, {} fallback",
                    f("filled"),
                    f("left_out"),
                    f("fallback")
                )
            })
            .collect();
        cal.push((mode, figures(&json), took, seen.join("; ")));
        for (load, real, calibrated, datasheet) in pairs {
            let (a, _) = run_in(&dir, real, mode);
            for (file, g) in [("CALIBRATED.ron", calibrated), ("datasheet", datasheet)] {
                let (b, s) = run_in(&dir, g, mode);
                let c = hil_tools::compare::compare_traces(&a, &b, &["Vdmf".into()], None).unwrap();
                let v = &c.signals[0].comparison;
                emu.push(format!(
                    "| {load} | {file} | {mode} | {:.3} / {:.3} | {} / {} |",
                    v.rms_error_pct, v.max_error_pct, s["missed_cycles"], s["fallback_cycles"]
                ));
            }
        }
    }
    eprintln!("| figure | true | lockstep: error % (σ %) | realtime: error % (σ %) |");
    eprintln!("|---|---|---|---|");
    for i in 0..8 {
        let col = |k: usize| {
            let (v, s) = cal[k].1[i];
            format!(
                "{:+.2} ({:.2})",
                100.0 * (v / truth[i] - 1.0),
                100.0 * s / v
            )
        };
        eprintln!(
            "| {} | {:.4e} | {} | {} |",
            NAMES[i],
            truth[i],
            col(0),
            col(1)
        );
    }
    for (mode, _, took, seen) in &cal {
        eprintln!("{mode}: {took:.1} s; {seen}");
    }
    eprintln!(
        "| load | load model given | mode | Vdmf RMS / max % | missed / fallback cycles (emulated run) |"
    );
    eprintln!("|---|---|---|---|---|");
    for l in &emu {
        eprintln!("{l}");
    }
}
