//! Shared set-up of the emulation tests: the graph pairs as in-process [`Pair`]s (the same
//! rig files, loads and stimuli as graphs/paper_*.ron and graphs/fan_*.ron).
#![allow(dead_code)]

use hil_models::emulation::LawSpec;
use hil_models::emulation::search::{Pair, Perturbation};
use hil_models::load::LoadSpec;
use hil_models::rig::RigParams;
use hil_models::signal::SignalSpec;
use std::path::{Path, PathBuf};

/// The repository's params/ folder.
pub fn params() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

/// The td of graphs/paper_*.ron (a = chirp amplitude, s = step) for `duration` s of chirp.
pub fn td(a: f64, s: f64) -> SignalSpec {
    ron::from_str(&format!(
        "Sum([Chirp(f0: 0.5, f1: 20.0, duration: 6.0, amplitude: {a}), \
         Step(time: 6.0, amplitude: {s}), Step(time: 6.5, amplitude: -{}), \
         Step(time: 7.0, amplitude: {s})])",
        2.0 * s
    ))
    .unwrap()
}

fn rig(name: &str) -> RigParams {
    RigParams::load(&params().join(name)).unwrap()
}

/// The paper's pair: Parker rotor real (rig_real_load_noisy) vs emulated
/// (rig_emulated_load_noisy), 8 s at 1 kHz.
pub fn paper() -> Pair {
    Pair::new(
        &params(),
        &rig("rig_real_load_noisy.ron"),
        &rig("rig_emulated_load_noisy.ron"),
        &LoadSpec::Inertia { j: 2e-6, b: 1e-6 },
        &td(0.2, 0.25),
        8000,
        1e-3,
    )
    .unwrap()
}

/// The fan pair (rig_fan_real_load_noisy vs rig_emulated_load_noisy), 8 s at 1 kHz.
pub fn fan() -> Pair {
    Pair::new(
        &params(),
        &rig("rig_fan_real_load_noisy.ron"),
        &rig("rig_emulated_load_noisy.ron"),
        &LoadSpec::Fan {
            j: 3e-6,
            b1: 1e-6,
            b2: 2e-6,
        },
        &td(0.5, 0.6),
        8000,
        1e-3,
    )
    .unwrap()
}

/// A pure inertia of `factor`×J₂ (B_L = 1e-6) as in the inertia sweep of tests/emulation.rs
/// and graphs/inertia_*: 3 s, chirp 0.5–20 Hz for 2 s then a step pair, td scaled with
/// √(J₁ + J_L) (to 4 decimals, as the graph files write it).
pub fn inertia(factor: f64) -> Pair {
    let j = factor * 3.2e-6;
    let a = 0.15 * ((j + 3.2e-6) / 5.2e-6f64).sqrt();
    let td: SignalSpec = ron::from_str(&format!(
        "Sum([Chirp(f0: 0.5, f1: 20.0, duration: 2.0, amplitude: {a:.4}), \
         Step(time: 2.0, amplitude: {a:.4}), Step(time: 2.5, amplitude: -{a:.4})])"
    ))
    .unwrap();
    let mut real = rig("rig_real_load_noisy.ron");
    real.load = Some(LoadSpec::Inertia { j, b: 1e-6 });
    real.noise.seed = 21;
    Pair::new(
        &params(),
        &real,
        &rig("rig_emulated_load_noisy.ron"),
        &LoadSpec::Inertia { j, b: 1e-6 },
        &td,
        3000,
        1e-3,
    )
    .unwrap()
}

/// The laws of the graphs before this work.
pub fn model_following() -> LawSpec {
    LawSpec::model_following(40.0)
}

/// The paper's inverse dynamics with the observer (graphs/paper_emulated_load_inverse.ron).
pub fn inverse_dynamics() -> LawSpec {
    ron::from_str("InverseDynamics(estimator: Observer(bandwidth_hz: 40.0))").unwrap()
}

/// Inverse dynamics with the stick–slip friction observer.
pub fn inverse_dynamics_stick_slip() -> LawSpec {
    ron::from_str(
        "InverseDynamics(estimator: Observer(bandwidth_hz: 40.0), coulomb_sign: StickSlip)",
    )
    .unwrap()
}

/// Adaptive model following with its defaults.
pub fn adaptive() -> LawSpec {
    LawSpec::adaptive()
}

/// Adaptive model following told that the rig file's Kt are known to ±2 % (Kt = Ke
/// measured from the back-EMF).
pub fn adaptive_measured_kt() -> LawSpec {
    ron::from_str("AdaptiveModelFollowing(kt_spread: 0.02)").unwrap()
}

/// A perturbation from percentages in [`Perturbation::NAMES`] order.
pub fn pct(p: [f64; 9]) -> Perturbation {
    Perturbation(p.map(|x| x / 100.0))
}
