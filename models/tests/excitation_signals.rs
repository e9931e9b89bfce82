//! The identification excitations: the stepped sine and the delayed signal of
//! `SignalSpec`, read from RON as graph files write them, and the identification plan.

use hil_models::identification::IdentificationPlan;
use hil_models::params::{Validate, parse_validated};
use hil_models::signal::SignalSpec;
use std::f64::consts::PI;
use std::path::Path;

fn parse(src: &str) -> SignalSpec {
    parse_validated(src, Path::new("x.ron")).unwrap()
}

#[test]
fn stepped_sine_plays_each_frequency_from_phase_zero() {
    let spec = parse("SteppedSine(freqs_hz: [2.0, 5.0], amplitude: 0.5, dwell: 1.5, offset: 0.1)");
    let mut s = spec.build(Path::new(".")).unwrap();
    for t in [0.0, 0.3, 1.2, 1.5, 2.0, 2.99] {
        let (f, t0) = if t < 1.5 { (2.0, 0.0) } else { (5.0, 1.5) };
        let expect = 0.1 + 0.5 * (2.0 * PI * f * (t - t0)).sin();
        assert!((s.value(t) - expect).abs() < 1e-12, "t = {t}");
    }
    assert_eq!(s.value(3.0), 0.1);
    assert_eq!(s.value(-1.0), 0.1);
    let e = parse_validated::<SignalSpec>(
        "SteppedSine(freqs_hz: [2.0, 0.0], amplitude: 0.5, dwell: 1.0)",
        Path::new("x.ron"),
    )
    .unwrap_err();
    assert!(e.message.contains("freqs_hz[1]"), "{e}");
    let e = parse_validated::<SignalSpec>(
        "SteppedSine(freqs_hz: [], amplitude: 0.5, dwell: 1.0)",
        Path::new("x.ron"),
    )
    .unwrap_err();
    assert!(e.message.contains("freqs_hz"), "{e}");
}

#[test]
fn delayed_signal_is_zero_outside_its_window() {
    let spec = parse("Delayed(start: 2.0, duration: 1.0, signal: Ramp(slope: 3.0, offset: 1.0))");
    let mut s = spec.build(Path::new(".")).unwrap();
    assert_eq!(s.value(1.999), 0.0);
    assert_eq!(s.value(2.0), 1.0);
    assert!((s.value(2.5) - 2.5).abs() < 1e-12);
    assert_eq!(s.value(3.0), 0.0);
    let open = parse("Delayed(start: 1.0, signal: Constant(value: 4.0))");
    let mut o = open.build(Path::new(".")).unwrap();
    assert_eq!((o.value(0.5), o.value(100.0)), (0.0, 4.0));
    let e = parse_validated::<SignalSpec>(
        "Delayed(start: 1.0, signal: Square(amplitude: 1.0, freq_hz: 2.0, duty: 1.5))",
        Path::new("x.ron"),
    )
    .unwrap_err();
    assert!(e.message.contains("signal.duty"), "{e}");
}

#[test]
fn identification_plan_reads_back_from_ron() {
    let plan = IdentificationPlan::standard();
    let text = ron::to_string(&plan).unwrap();
    let back: IdentificationPlan = parse_validated(&text, Path::new("plan.ron")).unwrap();
    assert_eq!(back, plan);
    // The stimulus the plan gives validates as any graph's stimulus does.
    plan.stimulus().validate().unwrap();
    plan.speed_loop().validate().unwrap();
}
