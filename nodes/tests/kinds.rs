//! The kinds of `hil-nodes` through the kind test kit (`hil_runtime::testing`): each node
//! built from its RON config as a graph file writes it, stepped with given inputs, and held
//! to a closed form or a rule.

use hil_models::rig::RigParams;
use hil_nodes::load_model::LoadModelKind;
use hil_nodes::pass::PassKind;
use hil_nodes::speed_loop::{SpeedLoopKind, plant_of};
use hil_nodes::stimulus::StimulusKind;
use hil_runtime::kind::Registry;
use hil_runtime::testing::Kit;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

fn registry() -> Registry {
    Registry::new()
        .with::<StimulusKind>()
        .with::<LoadModelKind>()
        .with::<SpeedLoopKind>()
        .with::<PassKind>()
}

/// This crate's folder: the configs' `../params/...` resolve against it, as against
/// `graphs/` in the repository's graph files.
fn here() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn repo(rel: &str) -> PathBuf {
    here().join("..").join(rel)
}

#[test]
fn pass_copies_its_input() {
    let r = registry();
    let mut k = Kit::new(&r, "Pass", "()").unwrap();
    for x in [0.0, 1.5, -2.25e-3, f64::MAX] {
        k.input("in", &[x]);
        assert_eq!(k.step().unwrap()["out"], [x]);
    }
}

#[test]
fn a_sine_stimulus_is_its_closed_form_at_every_cycle_start() {
    let r = registry();
    // 2 kHz: the cycle period is 0.5 ms and the signal is read at t = k·T.
    let mut k = Kit::with(&r)
        .rate_hz(2000.0)
        .kind(
            "Stimulus",
            "(signal: Sine(amplitude: 0.8, freq_hz: 7.0, phase_deg: 30.0, offset: 0.1))",
        )
        .unwrap();
    assert_eq!(k.dt(), 5e-4);
    for n in 0..400u64 {
        let t = n as f64 * 5e-4;
        let out = k.step().unwrap();
        let exact = 0.1 + 0.8 * (2.0 * PI * 7.0 * t + 30f64.to_radians()).sin();
        assert!(
            (out.get("out", "u") - exact).abs() < 1e-12,
            "cycle {n}: {} against {exact}",
            out.get("out", "u")
        );
    }
    assert_eq!(k.outputs().unit("out", "u"), "V");
}

#[test]
fn a_step_stimulus_steps_at_its_time_and_its_gain_is_set_as_hil_set_sets_it() {
    let r = registry();
    let mut k = Kit::new(&r, "Stimulus", "(signal: Step(time: 0.01, amplitude: 2.0))").unwrap();
    // Cycles 0..9 start before 10 ms: 0; cycle 10 starts at 10 ms: the step.
    for n in 0..10 {
        assert_eq!(k.step().unwrap()["out"][0], 0.0, "cycle {n}");
    }
    assert_eq!(k.step().unwrap()["out"][0], 2.0);
    k.set("gain", -1.5).unwrap();
    assert_eq!(k.step().unwrap()["out"][0], -3.0);
    // Beyond the range `hil get` lists: refused, and the gain stays.
    let e = k.set("gain", 1000.0).unwrap_err().to_string();
    assert!(
        e.contains("is not a valid value of node.`gain` (-100 to 100"),
        "{e}"
    );
    assert_eq!(k.step().unwrap()["out"][0], -3.0);
}

/// A load model emulating the Parker rotor (T_L = J_L·α + B_L·ω) by inverse dynamics with
/// raw differencing and no Coulomb compensation: i = ((J₂ − J_L)·α̂ + B₂·ω̂ − B_L·ω̂)/Kt₂.
const INVERSE_DYNAMICS: &str = r#"(rig: "../params/rig_emulated_load.ron", load: "../loads/parker_rotor.ron",
    law: InverseDynamics(estimator: FilteredDifference(cutoff_hz: 0.0), compensate_coulomb: false))"#;

#[test]
fn the_load_model_at_constant_speed_commands_the_damping_it_lacks() {
    let r = registry();
    let mut k = Kit::with(&r)
        .dir(here())
        .kind("LoadModel", INVERSE_DYNAMICS)
        .unwrap();
    let units: Vec<_> = k.input_units("sensors");
    assert_eq!(units[2], ("i1".to_string(), "A".to_string()));
    let rig = RigParams::load(&repo("params/rig_emulated_load.ron")).unwrap();
    let m = rig.load_motor.as_ref().unwrap();
    let q = 2.0 * PI / (4.0 * rig.encoder.cpr as f64);
    let (b_load, n) = (1.0e-6, 10.0);
    // The load motor turns 10 counts a cycle: ω = 10·q/T, α = 0.
    let omega = n * q / k.dt();
    let mut out = k.outputs();
    for c in 0..20 {
        k.input_signal("sensors", "count2", c as f64 * n);
        out = k.step().unwrap();
    }
    let exact = (m.b - b_load) * omega / m.kt;
    let rel = |a: f64, b: f64| ((a - b) / b).abs();
    assert!(rel(out.get("cmd", "omega_hat"), omega) < 1e-9, "{out:?}");
    assert!(out.get("cmd", "alpha_hat").abs() < 1e-6, "{out:?}");
    assert!(
        rel(out.get("cmd", "i"), exact) < 1e-9,
        "i {} against {exact}",
        out.get("cmd", "i")
    );
    assert!(
        rel(out.get("cmd", "torque_ref"), b_load * omega) < 1e-9,
        "{out:?}"
    );
    assert_eq!(out.unit("cmd", "i"), "A");

    // `hil set emulator.b` to the motor's own B: nothing left to add, i = 0.
    k.set("b", m.b).unwrap();
    k.input_signal("sensors", "count2", 20.0 * n);
    let out = k.step().unwrap();
    assert!(out.get("cmd", "i").abs() < 1e-9 * exact.abs(), "{out:?}");
}

#[test]
fn the_load_model_refuses_a_set_that_makes_the_emulation_unstable() {
    let r = registry();
    let mut k = Kit::with(&r)
        .dir(here())
        .kind("LoadModel", INVERSE_DYNAMICS)
        .unwrap();
    // Raw-difference inverse dynamics is stable only for −1 < k < 2, k = (J_L − J₂)/(J₁ + J₂):
    // J_L = 20e-6 kg·m² gives k = 2.6 with the two Pittmans' 3.2e-6.
    let e = k.set("j", 20e-6).unwrap_err().to_string();
    assert!(e.contains("unstable"), "{e}");
    assert_eq!(
        k.info()
            .tunables
            .iter()
            .find(|t| t.name == "j")
            .unwrap()
            .value,
        2.0e-6
    );
    k.set("j", 4.0e-6).unwrap();
}

const SPEED_LOOP: &str = r#"(rig: "../params/rig_identify_load.ron", spec: (
    bandwidth_hz: 5.0,
    profile: [(speed: 40.0, hold: 1.5), (speed: -40.0, hold: 1.5)],
))"#;

#[test]
fn the_speed_loop_clamps_its_current_to_the_rig_files_limit() {
    let r = registry();
    let mut k = Kit::with(&r)
        .dir(here())
        .kind("SpeedLoop", SPEED_LOOP)
        .unwrap();
    let rig = RigParams::load(&repo("params/rig_identify_load.ron")).unwrap();
    let (plant, gain, _) = plant_of(&rig, k.dt());
    // A small excitation is added to the loop's own current: the same loop without it
    // commands 0.01 A less; u is the current over the amplifier's gain.
    let mut bare = Kit::with(&r)
        .dir(here())
        .kind("SpeedLoop", SPEED_LOOP)
        .unwrap();
    k.input("ff", &[0.01]);
    let out = k.step().unwrap();
    let without = bare.step().unwrap();
    let i = out.get("cmd", "i");
    assert!(
        (i - without.get("cmd", "i") - 0.01).abs() < 1e-12,
        "{out:?} {without:?}"
    );
    assert_eq!(out.get("cmd", "i_pi"), without.get("cmd", "i_pi"));
    assert_eq!(out.get("cmd", "saturated"), 0.0);
    assert_eq!(out.get("cmd", "u"), i / gain);
    // 100 A either way: clamped to ±i_limit, flagged.
    for ff in [100.0, -100.0] {
        k.input("ff", &[ff]);
        let out = k.step().unwrap();
        assert_eq!(out.get("cmd", "i"), ff.signum() * plant.i_limit, "{out:?}");
        assert_eq!(out.get("cmd", "u"), ff.signum() * plant.i_limit / gain);
        assert_eq!(out.get("cmd", "saturated"), 1.0);
    }
    // The safe state is zero current.
    assert!(k.safe_state()["cmd"].iter().all(|&v| v == 0.0));
}
