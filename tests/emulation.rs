//! Load emulation end to end (issue 4): the paper's experiment and the fan on the sim rig
//! with encoder quantisation and current-sensor noise on, in lockstep (in-process), judged by the speed
//! error against a run with the real load under the same td. Every figure is printed
//! (`cargo test --test emulation -- --nocapture`) and docs/emulation.md quotes them.

mod common;
use common::*;
use hil_tools::compare::{SignalComparison, compare_signals};
use std::path::{Path, PathBuf};

/// Runs `graph` in lockstep under its own instance, in the `hil` process (`--in-process`:
/// byte for byte the trace of the graph's processes, tests/inprocess.rs holds it to that,
/// without a process hop per node and cycle); returns the trace path.
fn run_graph(graph: &Path, dir: &Path, tag: &str, duration: Option<&str>) -> PathBuf {
    let inst = instance(tag);
    let trace = dir.join(format!("{tag}.csv"));
    let mut args = vec![
        "run".to_string(),
        graph.display().to_string(),
        "--mode".into(),
        "lockstep".into(),
        "--instance".into(),
        inst.clone(),
        "--trace".into(),
        trace.display().to_string(),
        "--in-process".into(),
    ];
    if let Some(d) = duration {
        args.extend(["--duration".into(), d.into()]);
    }
    let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let o = run(&args);
    assert!(o.status.success(), "{tag}: hil run failed: {}", stderr(&o));
    assert_clean(&inst);
    trace
}

/// Runs several graphs in parallel threads: (graph, tag) → trace paths, in order.
fn run_all(jobs: Vec<(PathBuf, String)>, dir: &Path, duration: Option<&str>) -> Vec<PathBuf> {
    std::thread::scope(|s| {
        let hs: Vec<_> = jobs
            .iter()
            .map(|(g, tag)| s.spawn(move || run_graph(g, dir, tag, duration)))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

fn vdmf(a: &Path, b: &Path) -> SignalComparison {
    let (ta, tb) = (Trace::read(a), Trace::read(b));
    compare_signals(&ta.values("Vdmf"), &tb.values("Vdmf"), 1e-3)
}

/// Vdmf compared over the rows with t in [t0, t1) only (range of that window).
fn vdmf_window(a: &Path, b: &Path, t0: f64, t1: f64) -> SignalComparison {
    let (ta, tb) = (Trace::read(a), Trace::read(b));
    let t = ta.values("t");
    let pick = |v: Vec<f64>| -> Vec<f64> {
        v.into_iter()
            .zip(&t)
            .filter(|(_, t)| (t0..t1).contains(*t))
            .map(|(x, _)| x)
            .collect()
    };
    compare_signals(&pick(ta.values("Vdmf")), &pick(tb.values("Vdmf")), 1e-3)
}

fn report(what: &str, c: &SignalComparison) {
    eprintln!(
        "{what}: Vdmf range {:.1} rad/s, RMS error {:.3} % ({:.3} rad/s), max error {:.3} %, corr {:.5}",
        c.range, c.rms_error_pct, c.rms_error, c.max_error_pct, c.correlation
    );
}

/// The six Real-time Trace names are present; in a real-load run t1/t1_tq are zero.
fn check_columns(trace: &Path, real: bool) {
    let t = Trace::read(trace);
    for c in ["td", "td_tq", "pdm", "Vdmf", "t1", "t1_tq"] {
        t.col(c);
    }
    if real {
        assert!(t.values("t1").iter().all(|&v| v == 0.0));
        assert!(t.values("t1_tq").iter().all(|&v| v == 0.0));
    }
}

/// The paper's experiment: emulated vs real Parker rotor under the same td (chirp 0.5–20 Hz
/// then steps). Model following within 2 % RMS of the speed range; inverse dynamics
/// (observer and raw differencing) measured and reported.
#[test]
fn paper_parker_rotor_emulation_fidelity() {
    let dir = scratch("paper");
    let g = |n: &str| root().join("graphs").join(n);
    // Raw-differencing inverse dynamics: the same graph with the estimator swapped.
    let raw_src = std::fs::read_to_string(g("paper_emulated_load_inverse.ron"))
        .unwrap()
        .replace(
            "InverseDynamics(estimator: Observer(bandwidth_hz: 40.0))",
            "InverseDynamics(estimator: FilteredDifference(cutoff_hz: 0.0))",
        )
        .replace("\"../", "\"@ROOT@/");
    let raw = write_graph(&dir, "raw.ron", &raw_src);
    let traces = run_all(
        vec![
            (g("paper_real_load.ron"), "real".into()),
            (g("paper_emulated_load.ron"), "mf".into()),
            (g("paper_emulated_load_inverse.ron"), "id".into()),
            (raw, "idraw".into()),
        ],
        &dir,
        None,
    );
    check_columns(&traces[0], true);
    check_columns(&traces[1], false);
    let mf = vdmf(&traces[0], &traces[1]);
    let id = vdmf(&traces[0], &traces[2]);
    let raw = vdmf(&traces[0], &traces[3]);
    report("Parker, model following (observer 40 Hz, PI 40 Hz)", &mf);
    report("Parker, inverse dynamics (observer 40 Hz)", &id);
    report("Parker, inverse dynamics (raw differencing)", &raw);
    // The steps dominate the range; judge the chirp part (0–6 s) on its own range too.
    let mf_chirp = vdmf_window(&traces[0], &traces[1], 0.0, 6.0);
    let id_chirp = vdmf_window(&traces[0], &traces[2], 0.0, 6.0);
    report("Parker, model following, chirp part only", &mf_chirp);
    report(
        "Parker, inverse dynamics (observer), chirp part only",
        &id_chirp,
    );
    assert!(
        mf_chirp.rms_error_pct <= 2.0,
        "model following, chirp: {mf_chirp:?}"
    );
    assert!(mf.range > 100.0, "the td moved the rig: {mf:?}");
    assert!(mf.rms_error_pct <= 2.0, "model following: {mf:?}");
    // Measured 0.67 % / 2.2 % RMS; bound them at twice that so a regression shows.
    assert!(
        id.rms_error_pct <= 1.5,
        "inverse dynamics (observer): {id:?}"
    );
    assert!(raw.rms_error_pct <= 5.0, "inverse dynamics (raw): {raw:?}");
}

/// The fan (eq. 2) emulated by model following within 3 % RMS of the speed range.
#[test]
fn fan_emulation_within_3_percent() {
    let dir = scratch("fan");
    let g = |n: &str| root().join("graphs").join(n);
    let traces = run_all(
        vec![
            (g("fan_real_load.ron"), "real".into()),
            (g("fan_emulated_load.ron"), "mf".into()),
        ],
        &dir,
        None,
    );
    check_columns(&traces[0], true);
    let c = vdmf(&traces[0], &traces[1]);
    report("fan, model following", &c);
    assert!(c.range > 50.0, "the td moved the fan: {c:?}");
    assert!(c.rms_error_pct <= 3.0, "fan: {c:?}");
}

const SWEEP_RIG_REAL: &str = r#"RigParams(
    actuator: "@ROOT@/params/pittman_9232.ron",
    actuator_amp: "@ROOT@/params/pa228.ron",
    coupling: "@ROOT@/params/shaft_steel_8mm.ron",
    load: Inertia(j: @J@, b: 1.0e-6),
    encoder: "@ROOT@/params/encoder_500cpr.ron",
    noise: (current_std: 0.01, seed: 21),
)"#;

const SWEEP_GRAPH: &str = r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    duration: 3.0,
    nodes: {
        "rig": SimRig(params: "@RIG@"),
        "drive": Stimulus(signal: Sum([
            Chirp(f0: 0.5, f1: 20.0, duration: 2.0, amplitude: @A@),
            Step(time: 2.0, amplitude: @A@),
            Step(time: 2.5, amplitude: -@A@),
        ])),
        @EMU@
        "recorder": Recorder(path: "x.csv"),
    },
    connections: [
        (from: "drive.out", to: "rig.u1"),
        @CONN@
    ],
    record: (ports: [], columns: { "td": "drive.out.u", "Vdmf": "rig.sensors.omega1" }),
)"#;

/// Emulated inertia from 0.5× to 10× the load motor's own J₂ under model following: every
/// point runs stable, and its fidelity against a real inertia of that size is reported.
#[test]
fn inertia_sweep_model_following_is_stable() {
    let dir = scratch("sweep");
    let j2: f64 = 3.2e-6;
    let factors = [0.5, 1.0, 2.0, 5.0, 10.0];
    let mut jobs = Vec::new();
    for (n, f) in factors.into_iter().enumerate() {
        let j = f * j2;
        // Drive harder for heavier loads so that the speed range stays comparable.
        let a = format!("{:.3}", 0.15 * ((j + 3.2e-6) / 5.2e-6_f64).sqrt());
        let rig = write_graph(
            &dir,
            &format!("rig_{f}.ron"),
            &SWEEP_RIG_REAL.replace("@J@", &format!("{j:e}")),
        );
        let load = dir.join(format!("load_{f}.ron"));
        std::fs::write(&load, format!("Inertia(j: {j:e}, b: 1.0e-6)")).unwrap();
        let real = SWEEP_GRAPH
            .replace("@RIG@", &rig.display().to_string())
            .replace("@A@", &a)
            .replace("@EMU@", "")
            .replace("@CONN@", "");
        let emu = SWEEP_GRAPH
            .replace("@RIG@", "@ROOT@/params/rig_emulated_load_noisy.ron")
            .replace("@A@", &a)
            .replace(
                "@EMU@",
                &format!(
                    r#""emulator": LoadModel(rig: "@ROOT@/params/rig_emulated_load_noisy.ron", load: "{}",
            law: ModelFollowing(estimator: Observer(bandwidth_hz: 40.0), bandwidth_hz: 40.0)),"#,
                    load.display()
                ),
            )
            .replace(
                "@CONN@",
                r#"(from: "rig.sensors", to: "emulator.sensors"), (from: "emulator.cmd", to: "rig.i2"),"#,
            );
        jobs.push((
            write_graph(&dir, &format!("real_{f}.ron"), &real),
            format!("real{n}"),
        ));
        jobs.push((
            write_graph(&dir, &format!("emu_{f}.ron"), &emu),
            format!("emu{n}"),
        ));
    }
    let traces = run_all(jobs, &dir, None);
    eprintln!("inertia sweep, model following (J₂ = 3.2e-6 kg·m²):");
    eprintln!("  J_L/J₂   J_L (kg·m²)   k       range (rad/s)  RMS %   max %");
    for (n, f) in factors.iter().enumerate() {
        let c = vdmf(&traces[2 * n], &traces[2 * n + 1]);
        let k = (f * j2 - j2) / (3.2e-6 + j2);
        eprintln!(
            "  {f:5.1}   {:.2e}     {k:6.3}   {:8.1}      {:.3}   {:.3}",
            f * j2,
            c.range,
            c.rms_error_pct,
            c.max_error_pct
        );
        let emu = Trace::read(&traces[2 * n + 1]).values("Vdmf");
        assert!(
            emu.iter().all(|v| v.is_finite() && v.abs() < 700.0),
            "{f}×: diverged"
        );
        assert!(c.rms_error_pct <= 2.0, "{f}×: {c:?}");
    }
}

/// Emulated impedance of the Parker rotor from the multisine run: within 10 % / 10° up to
/// at least 20 Hz.
#[test]
fn emulated_impedance_bandwidth() {
    let dir = scratch("imp");
    let trace = run_graph(
        &root().join("graphs/paper_impedance.ron"),
        &dir,
        "imp",
        None,
    );
    let args = hil_tools::impedance::ImpedanceArgs {
        trace,
        j1: 3.2e-6,
        b1: 2.3e-6,
        jl: 2.0e-6,
        bl: 1.0e-6,
        torque: "td_tq".into(),
        speed: "Vdmf".into(),
        freqs: vec![2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 400.0],
        skip: 1.0,
        max_mag_error: 10.0,
        max_phase_error: 10.0,
        plot: None,
        json: None,
    };
    let r = hil_tools::impedance::analyse(&args).unwrap();
    eprint!("{}", hil_tools::impedance::table(&r));
    assert!(
        r.fidelity.bandwidth_hz >= 20.0,
        "bandwidth {} Hz",
        r.fidelity.bandwidth_hz
    );
}

/// `hil compare` with the fidelity flags (the actuator's rotor and the Parker rotor).
fn compare_fidelity(
    a: &Path,
    b: &Path,
    json: &Path,
    extra: &[&str],
) -> (String, serde_json::Value) {
    let (a, b, j) = (
        a.display().to_string(),
        b.display().to_string(),
        json.display().to_string(),
    );
    let mut args = vec![
        "compare", &a, &b, "--signal", "Vdmf", "--json", &j, "--j1", "3.2e-6", "--b1", "2.3e-6",
        "--tc1", "4.2e-3", "--jl", "2e-6", "--bl", "1e-6",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "hil compare: {}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let v = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (text, v)
}

/// Issue 14 end to end, Parker pair: adaptive model following (rig file exact, and at the
/// corner of errors common to both motors) and inverse dynamics with the stick–slip friction
/// observer against the real rotor; `hil compare`'s fidelity section warns of the worst
/// corner of the ±10/±20 % box (the load motor's friction over-compensated) as active and
/// of none of the others; under the multisine the adaptive law's impedance is within 10 %
/// and 10° of the real rotor's and of J_L·jω + B_L up to 50 Hz (torque samples advanced by
/// 0.42 ms, the last 4 s). Bounds: about 1.5× what the lockstep harness
/// measures (docs/emulation.md, "For the end-to-end tests").
#[test]
fn fidelity_on_a_rig_known_to_a_few_percent() {
    let dir = scratch("fidelity");
    let g = |n: &str| root().join("graphs").join(n);
    let tr = run_all(
        vec![
            (g("paper_real_load.ron"), "real".into()),
            (g("paper_emulated_load_adaptive.ron"), "adaptive".into()),
            (
                g("paper_emulated_load_adaptive_common.ron"),
                "common".into(),
            ),
            (g("paper_emulated_load_adaptive_worst.ron"), "worst".into()),
            (
                g("paper_emulated_load_inverse_stick_slip.ron"),
                "idss".into(),
            ),
            (g("paper_impedance_real.ron"), "zreal".into()),
            (g("paper_impedance_adaptive.ron"), "zadaptive".into()),
        ],
        &dir,
        None,
    );
    let json = dir.join("cmp.json");
    let vd = |v: &serde_json::Value, k: &str| v["signals"][0][k].as_f64().unwrap();
    let (text, v) = compare_fidelity(&tr[0], &tr[1], &json, &[]);
    eprint!("adaptive:\n{text}");
    assert!(
        vd(&v, "rms_error_pct") <= 0.2 && vd(&v, "max_error_pct") <= 0.6,
        "{text}"
    );
    assert!(
        v["fidelity"]["warnings"].as_array().unwrap().is_empty(),
        "{text}"
    );
    let (text, v) = compare_fidelity(&tr[0], &tr[2], &json, &[]);
    eprint!("common-mode corner:\n{text}");
    assert!(
        vd(&v, "rms_error_pct") <= 1.0 && vd(&v, "max_error_pct") <= 3.0,
        "{text}"
    );
    assert!(
        v["fidelity"]["warnings"].as_array().unwrap().is_empty(),
        "{text}"
    );
    let (text, v) = compare_fidelity(&tr[0], &tr[3], &json, &[]);
    eprint!("worst corner of the box:\n{text}");
    assert!(vd(&v, "rms_error_pct") > 2.0, "{text}");
    assert!(
        text.contains("warning: the emulated load was active"),
        "{text}"
    );
    assert!(
        v["fidelity"]["emulated"]["margin_pct"].as_f64().unwrap() < -5.0,
        "{text}"
    );
    let (text, v) = compare_fidelity(&tr[0], &tr[4], &json, &[]);
    eprint!("inverse dynamics, stick–slip:\n{text}");
    assert!(
        v["fidelity"]["warnings"].as_array().unwrap().is_empty(),
        "{text}"
    );
    let chirp = vdmf_window(&tr[0], &tr[4], 0.0, 6.0);
    report(
        "Parker, inverse dynamics + stick–slip, chirp part only",
        &chirp,
    );
    assert!(chirp.rms_error_pct <= 0.3, "{chirp:?}");
    let skew = ["--skip", "4", "--torque-delay", "0.42e-3"];
    let (text, v) = compare_fidelity(&tr[5], &tr[6], &json, &skew);
    eprint!("impedance:\n{text}");
    let z = &v["fidelity"]["impedance"];
    // The line search finds 50 Hz to within 1e-12 relative, not exactly.
    assert!(
        z["bandwidth_vs_real_hz"].as_f64().unwrap() >= 49.99,
        "{text}"
    );
    assert!(
        z["bandwidth_vs_target_hz"].as_f64().unwrap() >= 49.99,
        "{text}"
    );
}

/// `hil check` rejects inverse dynamics with raw differencing beyond its stability bound,
/// positioned at the law, and accepts it within.
#[test]
fn check_rejects_unstable_inverse_dynamics() {
    let dir = scratch("guard");
    let src = std::fs::read_to_string(root().join("graphs/paper_emulated_load_inverse.ron"))
        .unwrap()
        .replace(
            "InverseDynamics(estimator: Observer(bandwidth_hz: 40.0))",
            "InverseDynamics(estimator: FilteredDifference(cutoff_hz: 0.0))",
        )
        .replace("\"../params/", "\"@ROOT@/params/");
    let line = src
        .lines()
        .position(|l| l.trim_start().starts_with("law:"))
        .unwrap()
        + 1;
    std::fs::write(dir.join("heavy.ron"), "Inertia(j: 2.0e-5, b: 1.0e-6)").unwrap();
    let bad = write_graph(
        &dir,
        "bad.ron",
        &src.replace("\"../loads/parker_rotor.ron\"", "\"heavy.ron\""),
    );
    let o = run(&["check", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("unstable") && err.contains("k = 2.625"),
        "{err}"
    );
    assert!(err.contains(&format!("bad.ron:{line}:")), "{err}");
    let good = write_graph(
        &dir,
        "good.ron",
        &src.replace(
            "\"../loads/parker_rotor.ron\"",
            "\"@ROOT@/loads/parker_rotor.ron\"",
        ),
    );
    let o = run(&["check", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}
