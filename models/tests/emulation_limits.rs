//! What no emulation law can do on this rig: the load model sees the two encoders, the
//! measured actuator current and its own command, and on one (at these frequencies rigid)
//! shaft these reveal only the *totals* J₁ + J₂, B₁ + B₂, T_c1 + T_c2. Two rigs that share
//! the totals but split them differently between the motors give the emulator the same
//! data, yet their real-load runs differ (the real-load run has only the actuator's share).
//! Whatever a law does with one rig file, its error on one of the two rigs is at least half
//! that difference.

mod common;
use common::*;
use hil_models::emulation::search::{Pair, Perturbation};
use hil_models::fidelity::speed_error;
use hil_models::load::LoadSpec;
use hil_models::rig::RigParams;

/// Truth B: the actuator's J and B 18 % and its Coulomb friction 33 % above the nominal,
/// the load motor's as much below (same totals). The load model's rig file K is within
/// ±10 % (±20 % on Coulomb) of both truths: K = nominal × (J₁ 1.1, B₁ 1.1, T_c1 1.2,
/// J₂ 0.9, B₂ 0.9, T_c2 0.8). The emulated runs of the two truths under K differ by less
/// than a tenth of their real-load runs' difference, which is above 2 × (1 % RMS, 3 % max):
/// the box cannot be met by any law.
#[test]
fn the_split_between_the_motors_is_unobservable() {
    let dir = params();
    let load = LoadSpec::Inertia { j: 2e-6, b: 1e-6 };
    let real_a = RigParams::load(&dir.join("rig_real_load_noisy.ron")).unwrap();
    let emu_a = RigParams::load(&dir.join("rig_emulated_load_noisy.ron")).unwrap();
    let (x, y) = (0.18, 1.0 / 3.0);
    let shift = |m: &mut hil_models::MotorParams, s: f64, c: f64| {
        m.j *= 1.0 + s;
        m.b *= 1.0 + s;
        m.coulomb *= 1.0 + c;
    };
    let (mut real_b, mut emu_b) = (real_a.clone(), emu_a.clone());
    shift(&mut real_b.actuator, x, y);
    shift(&mut emu_b.actuator, x, y);
    shift(emu_b.load_motor.as_mut().unwrap(), -x, -y);
    let pa = Pair::new(&dir, &real_a, &emu_a, &load, &td(0.2, 0.25), 8000, 1e-3).unwrap();
    let pb = Pair::new(&dir, &real_b, &emu_b, &load, &td(0.2, 0.25), 8000, 1e-3).unwrap();
    // K relative to truth A; relative to truth B it is K·A/B, inside the box as well.
    let k = pct([10.0, 10.0, 0.0, 20.0, -10.0, -10.0, 0.0, -20.0, 0.0]);
    let rel_b = |i: usize, truth_ratio: f64| (1.0 + k.0[i]) / truth_ratio - 1.0;
    let kb = [
        rel_b(0, 1.0 + x),
        rel_b(1, 1.0 + x),
        rel_b(3, 1.0 + y),
        rel_b(4, 1.0 - x),
        rel_b(5, 1.0 - x),
        rel_b(7, 1.0 - y),
    ];
    for (v, lim) in kb.iter().zip([0.1, 0.1, 0.2, 0.1, 0.1, 0.2]) {
        assert!(
            v.abs() <= lim + 1e-9,
            "K is outside the box of truth B: {kb:?}"
        );
    }
    let real_diff = speed_error(&pa.real_speed, &pb.real_speed);
    eprintln!(
        "real-load runs of the two truths differ by {:.3} % RMS, {:.3} % max",
        real_diff.rms_pct, real_diff.max_pct
    );
    assert!(
        real_diff.rms_pct > 2.0 && real_diff.max_pct > 6.0,
        "{real_diff:?}"
    );
    let law = adaptive();
    // pa's knowledge is K; pb's is K expressed against truth B.
    let kb_full = Perturbation([kb[0], kb[1], 0.0, kb[2], kb[3], kb[4], 0.0, kb[5], 0.0]);
    let ra = pa.run(&law, &k).unwrap();
    let rb = pb.run(&law, &kb_full).unwrap();
    let same = speed_error(&ra.vdmf, &rb.vdmf);
    let (ea, eb) = (
        speed_error(&pa.real_speed, &ra.vdmf),
        speed_error(&pb.real_speed, &rb.vdmf),
    );
    eprintln!(
        "{law:?}: emulated runs differ by {:.3} % RMS; errors {:.3}/{:.3} % (A), {:.3}/{:.3} % (B)",
        same.rms_pct, ea.rms_pct, ea.max_pct, eb.rms_pct, eb.max_pct
    );
    assert!(same.rms_pct < 0.1 * real_diff.rms_pct, "{same:?}");
    assert!(
        ea.rms_pct.max(eb.rms_pct) > 1.0 && ea.max_pct.max(eb.max_pct) > 3.0,
        "a law beat the bound on both truths: {ea:?} {eb:?}"
    );
}
