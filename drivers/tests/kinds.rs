//! The kinds of `hil-drivers` through the kind test kit (`hil_runtime::testing`): each
//! driver built from its RON config as a graph file writes it, sampled and actuated cycle
//! by cycle with given commands, and held to a closed form or a rule.

mod common;
use common::*;
use hil_drivers::loopback::LoopbackKind;
use hil_drivers::pa228_rig::Pa228RigKind;
use hil_drivers::sim_rig::SimRigKind;
use hil_runtime::kind::Registry;
use hil_runtime::limits::LimitAction;
use hil_runtime::testing::Kit;
use std::f64::consts::PI;
use std::path::Path;

fn registry() -> Registry {
    Registry::new()
        .with::<SimRigKind>()
        .with::<Pa228RigKind>()
        .with::<LoopbackKind>()
}

/// This crate's folder: `../params/...` resolves against it, as against `graphs/`.
fn here() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

const EMULATED: &str = r#"(params: "../params/rig_emulated_load.ron")"#;

#[test]
fn loopback_samples_the_cycle_number() {
    let r = registry();
    let mut k = Kit::new(&r, "Loopback", "()").unwrap();
    for n in 0..5 {
        k.input("in", &[100.0 + n as f64]);
        assert_eq!(k.step().unwrap()["out"], [n as f64]);
    }
}

/// The actuator alone on a rigid shaft with a pure inertia (the Parker rotor's J_L, B_L), no
/// Coulomb friction: under a current step I through the PA228's first-order current loop
/// (τa = 1/(2π·2 kHz)), J·dω/dt = Kt·i − B·ω gives
/// ω(t) = (Kt·I/B)·[1 − (τm·e^(−t/τm) − τa·e^(−t/τa))/(τm − τa)], τm = J/B.
#[test]
fn the_sim_rig_follows_the_closed_form_of_a_current_step() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("kinds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (kt, j1, b1, jl, bl) = (0.0373, 3.2e-6, 2.3e-6, 2.0e-6, 1.0e-6);
    std::fs::write(
        dir.join("rig_step.ron"),
        format!(
            "RigParams(
    actuator: MotorParams(r: 3.97, l: 2.6e-3, kt: {kt:e}, ke: {kt:e}, j: {j1:e}, b: {b1:e},
                          coulomb: 0.0, coulomb_speed: 0.01, i_max: 5.9, u_max: 24.0),
    actuator_amp: AmplifierParams(mode: Transconductance, gain: 1.0, bandwidth_hz: 2000.0,
                                  supply_v: 24.0, i_limit: 5.0),
    coupling: Rigid,
    load: Inertia(j: {jl:e}, b: {bl:e}),
    encoder: EncoderParams(cpr: 500, index_angle: 0.0),
)"
        ),
    )
    .unwrap();
    let r = registry();
    let mut k = Kit::with(&r)
        .dir(&dir)
        .kind("SimRig", r#"(params: "rig_step.ron")"#)
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let i = 0.01; // A: 0.01 V at 1 A/V
    let (j, b) = (j1 + jl, b1 + bl);
    let (tm, ta) = (j / b, 1.0 / (2.0 * PI * 2000.0));
    let omega =
        |t: f64| kt * i / b * (1.0 - (tm * (-t / tm).exp() - ta * (-t / ta).exp()) / (tm - ta));
    k.input("u1", &[i]);
    let mut worst = 0.0f64;
    for n in 0..3000u64 {
        // The sample of cycle n is the state at its start, t = n·T.
        let out = k.step().unwrap();
        let t = n as f64 * 1e-3;
        worst = worst.max((out.get("sensors", "omega1") - omega(t)).abs());
        assert_eq!(out.get("applied", "u1"), i);
    }
    // Tolerance: 1e-6 of the final speed Kt·I/B at every sample.
    let end = kt * i / b;
    assert!(worst < 1e-6 * end, "worst error {worst} rad/s of {end}");
    assert_eq!(k.outputs().unit("sensors", "omega1"), "rad/s");
}

#[test]
fn the_sim_rig_clamps_its_commands_to_the_amplifiers_and_zeroes_nan() {
    let r = registry();
    let mut k = Kit::with(&r).dir(here()).kind("SimRig", EMULATED).unwrap();
    // PA228: 1 A/V, 5 A limit: at most ±5 V in, ±5 A out.
    k.input("u1", &[100.0]).input("i2", &[-100.0]);
    let out = k.step().unwrap();
    assert_eq!(out["applied"], [5.0, -5.0, -5.0, 0.0]);
    k.input("u1", &[f64::NAN]).input("i2", &[0.25]);
    let out = k.step().unwrap();
    assert_eq!(out["applied"], [0.0, 0.25, 0.25, 0.0]);
    // A command that fell back at the deadline is flagged.
    k.fall_back("i2");
    assert_eq!(k.step().unwrap().get("applied", "fallback"), 1.0);
    assert_eq!(k.step().unwrap().get("applied", "fallback"), 0.0);
    // The safe state: nothing applied.
    assert_eq!(k.safe_state()["applied"], [0.0; 4]);
}

/// The quickstart's rig with the graph's own limits, as a graph file writes them.
fn limited(limit: &str) -> String {
    format!(
        r#"Graph(rate_hz: 1000.0, nodes: {{"rig": SimRig(params: "../params/rig_emulated_load.ron")}},
            limits: [{limit}])"#
    )
}

#[test]
fn a_passive_limit_on_the_sim_rig_holds_the_load_command_at_zero() {
    let r = registry();
    let src = limited(r#"(signal: "rig.applied.i2_cmd", abs_max: 0.5, action: Passive)"#);
    let mut k = Kit::with(&r).dir(here()).graph(&src, "rig").unwrap();
    k.input("i2", &[0.4]);
    assert_eq!(k.step().unwrap().get("applied", "i2_cmd"), 0.4);
    assert!(k.trips().is_empty());
    // 1 A is applied in this cycle, trips the limit, and from the next cycle on the load
    // command is zero whatever comes in; the actuator goes on.
    k.input("i2", &[1.0]).input("u1", &[0.1]);
    assert_eq!(k.step().unwrap().get("applied", "i2_cmd"), 1.0);
    assert_eq!(k.trips().len(), 1);
    assert_eq!(k.trips()[0].action, LimitAction::Passive);
    assert_eq!(k.trips()[0].cycle, 1);
    assert!(k.passive());
    for _ in 0..3 {
        let out = k.step().unwrap();
        assert_eq!(out.get("applied", "i2_cmd"), 0.0);
        assert_eq!(out.get("applied", "u1"), 0.1);
    }
}

#[test]
fn a_safe_stop_limit_on_the_sim_rig_ends_in_the_safe_state() {
    let r = registry();
    let src = limited(r#"(signal: "rig.sensors.omega1", max: 1.0, action: SafeStop)"#);
    let mut k = Kit::with(&r).dir(here()).graph(&src, "rig").unwrap();
    k.input("u1", &[1.0]);
    let mut err = None;
    for _ in 0..100 {
        match k.step() {
            Ok(out) => assert!(out.get("sensors", "omega1") <= 1.0, "{out:?}"),
            Err(e) => {
                err = Some(e.to_string());
                break;
            }
        }
    }
    let err = err.expect("the speed passes 1 rad/s within 100 ms at 1 A");
    assert!(err.contains("limit `rig.sensors.omega1`"), "{err}");
    let trip = &k.trips()[0];
    assert_eq!(trip.action, LimitAction::SafeStop);
    assert!(trip.value > 1.0);
    // Sampled beyond the bound: the safe state instead of the actuation, and no more cycles.
    assert_eq!(k.outputs()["applied"], [0.0; 4]);
    assert!(k.step().is_err());
}

/// The PA228 rig on a fake sysfs tree: DAC codes from amps by the kernel's formula
/// code = 1000·u/scale − offset (±10 V, 16 bit), counts to angles by q = 2π/2000.
#[test]
fn the_pa228_rig_writes_dac_codes_and_reads_counts_and_zeroes_at_the_end() {
    let t = Tree::new("kinds");
    hardware_example(&t, "12345");
    // The example's configuration with a long dead-man time, so that a stalled machine
    // cannot zero a command between the cycle and its check.
    let text = example_text().replace("watchdog: 0.05", "watchdog: 10.0");
    assert!(text.contains("watchdog: 10.0"));
    t.file("pa228.ron", &text, 0o644);
    let r = registry();
    let mut k = Kit::with(&r)
        .dir(&t.root)
        .device_root(&t.root)
        .kind("Pa228Rig", r#"(config: "pa228.ron")"#)
        .unwrap();
    // Opened: zero current first.
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
    let scale = 0.305175781e-3; // V per code
    // 1 V at 1 A/V: 1 A, 3276.8 codes above the zero 32768 → 36045; 10 A is clamped to
    // the 3 A limit: 9830.4 codes → 42598 (2.99988 A, within the limit).
    // Counts since open: +20 on the actuator, −7 on the load motor (across the 32-bit
    // ceiling from 0).
    t.set(COUNT0, "20\n");
    t.set(COUNT1, "4294967289\n");
    k.input("u1", &[1.0]).input("i2", &[10.0]);
    let out = k.step().unwrap();
    assert_eq!((t.int(DAC0), t.int(DAC1)), (36045, 42598));
    assert!(
        (out.get("applied", "u1") - 3277.0 * scale).abs() < 1e-12,
        "{out:?}"
    );
    assert!(
        (out.get("applied", "i2_cmd") - 9830.0 * scale).abs() < 1e-12,
        "{out:?}"
    );
    let q = 2.0 * PI / 2000.0;
    assert_eq!(out.get("sensors", "count1"), 20.0);
    assert!(
        (out.get("sensors", "theta1") - 20.0 * q).abs() < 1e-12,
        "{out:?}"
    );
    assert_eq!(out.get("sensors", "count2"), -7.0);
    assert!(
        (out.get("sensors", "theta2") + 7.0 * q).abs() < 1e-12,
        "{out:?}"
    );
    // The end of the node (its process's way out) writes zero current.
    drop(k);
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
}
