//! Calibration against the simulated rig of `hil_models` behind a fake sysfs tree: the
//! amplifiers have hidden input offsets, one encoder counts backwards and the load
//! amplifier is wired inverted; calibration must find all three, and the calibrated file
//! must make positive current turn the shaft forward.

mod common;
use common::fake_rig::{APV, FakeRig, MID_V};
use common::*;
use hil_drivers::pa228::config::{CurrentSenseConfig, DeviceSpec, Direction, Polarity};
use hil_drivers::pa228::{CalibrationPlan, Pa228Config, Pa228Io, Wait, calibrate, write_back};

const DT: f64 = 1e-3;

/// The example with current senses on `adc0` channels 0 and 1 and a one-revolution ceiling
/// on the actuator counter.
fn config() -> Pa228Config {
    let mut c = example();
    c.watchdog = 10.0; // the plant runs on simulated time
    c.actuator.encoder.ceiling = Some(1999);
    for (axis, ch) in [(&mut c.actuator, 0), (&mut c.load_motor, 1)] {
        axis.current_sense = Some(CurrentSenseConfig {
            device: DeviceSpec::Name("adc0".into()),
            channel: ch,
            amps_per_volt: APV,
            offset_v: MID_V,
        });
    }
    c
}

/// The rig of [`common::fake_rig::rig_at_rest`] with the actuator count wrapping at the
/// configured ceiling 1999.
fn rig_at_rest(t: &Tree) -> FakeRig<'_> {
    common::fake_rig::rig_at_rest(t, [2000, 1 << 32])
}

#[test]
fn calibration_finds_the_offsets_directions_and_polarity() {
    let t = Tree::new("calibrate");
    let mut hw = rig_at_rest(&t);
    let cfg = config();
    let mut io = Pa228Io::open(&cfg, &t.root, DT).unwrap();
    let cal = calibrate(&mut io, &cfg, &CalibrationPlan::default(), &mut hw).unwrap();
    eprintln!("{cal}");
    // The zero offset comes from a line through three currents read with 0.8 mA steps:
    // within half a step over the 1 A/V gain (0.4 mV) plus margin, 1 mV.
    for k in 0..2 {
        let z = cal.zero_offset_v[k].unwrap();
        assert!(
            (z - hw.z[k]).abs() < 1e-3,
            "motor {k}: {z} V, true {} V",
            hw.z[k]
        );
        let g = cal.measured_gain[k].unwrap();
        assert!((g - 1.0).abs() < 0.05, "motor {k}: gain {g} A/V");
    }
    assert_eq!(cal.direction, [Direction::Reversed, Direction::Forward]);
    assert_eq!(cal.load_polarity, Polarity::Inverted);
    assert_eq!(
        io.last_applied().actuator.code,
        io.zero_codes()[0],
        "left at zero"
    );
    drop(io);

    // With the calibrated values: zero code → no current; +current → forward on both.
    let cfg = cal.apply(&cfg);
    let mut io = Pa228Io::open(&cfg, &t.root, DT).unwrap();
    hw.wait(&mut io, 0.02).unwrap();
    let [u1, u2] = hw.inputs();
    assert!(
        u1.abs() < 1e-3 && u2.abs() < 1e-3,
        "zero code gives {u1} V and {u2} V"
    );
    let mut time = 0.0;
    for (u1, i2) in [(0.3, 0.0), (0.0, 0.3)] {
        let before = io.sample(time).unwrap();
        for _ in 0..50 {
            io.actuate(u1, i2).unwrap();
            hw.wait(&mut io, DT).unwrap();
            time += DT;
            io.sample(time).unwrap();
        }
        let after = *io.last_sample();
        assert!(
            after.actuator.theta > before.actuator.theta + 0.05,
            "{u1} V, {i2} A: {after:?}"
        );
        assert!(after.load_motor.theta > before.load_motor.theta + 0.05);
        assert!(after.actuator.omega > 0.0 && after.load_motor.omega > 0.0);
        io.zero().unwrap();
        for _ in 0..300 {
            hw.wait(&mut io, DT).unwrap();
            time += DT;
            io.sample(time).unwrap();
        }
    }
}

#[test]
fn calibration_refuses_a_shaft_that_does_not_turn() {
    let t = Tree::new("calibrate-stuck");
    let mut hw = rig_at_rest(&t);
    let cfg = config();
    let mut io = Pa228Io::open(&cfg, &t.root, DT).unwrap();
    // 0.05 A pushes cannot break away from the motors' Coulomb friction.
    let plan = CalibrationPlan {
        push_current: 0.05,
        probe_current: 0.02,
        ..CalibrationPlan::default()
    };
    let e = calibrate(&mut io, &cfg, &plan, &mut hw)
        .unwrap_err()
        .to_string();
    assert!(e.contains("free the shaft"), "{e}");
    assert_eq!(t.int(DAC0), io.zero_codes()[0]);
}

#[test]
fn write_back_edits_the_values_in_place() {
    let t = Tree::new("write-back");
    let mut hw = rig_at_rest(&t);
    let cfg = config();
    let mut io = Pa228Io::open(&cfg, &t.root, DT).unwrap();
    let cal = calibrate(&mut io, &cfg, &CalibrationPlan::default(), &mut hw).unwrap();
    let file = t.path("pa228.ron");
    let before = example_text();
    std::fs::write(&file, &before).unwrap();
    write_back(&file, &cal).unwrap();
    let after = std::fs::read_to_string(&file).unwrap();
    let back = Pa228Config::load(&file).unwrap();
    assert_eq!(back, cal.apply(&example()));
    // Same lines, comments kept; only the lines of the edited fields differ.
    assert_eq!(before.lines().count(), after.lines().count());
    let mut changed = 0;
    for (b, a) in before.lines().zip(after.lines()) {
        if a != b {
            changed += 1;
            let key = ["zero_offset_v:", "direction:", "polarity:"];
            assert!(key.iter().any(|k| b.contains(k)), "changed: {b} → {a}");
            assert_eq!(b.find("//").is_some(), a.find("//").is_some(), "{b} → {a}");
        }
    }
    // Two offsets, the actuator's direction (Reversed) and the load polarity (Inverted).
    assert_eq!(changed, 4, "{after}");
}
