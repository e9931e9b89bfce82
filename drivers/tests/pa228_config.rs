//! The PA228 configuration file: the example loads, and bad values are reported at their
//! `file:line:column` with what would be valid.

mod common;
use common::*;
use hil_drivers::pa228::Pa228Config;
use hil_drivers::pa228::config::{DeviceSpec, Direction, Polarity};
use std::path::Path;

fn err(from: &str, to: &str) -> String {
    let src = example_text();
    assert!(src.contains(from), "`{from}` not in the example");
    let src = src.replacen(from, to, 1);
    Pa228Config::parse(&src, Path::new("cfg.ron"))
        .unwrap_err()
        .to_string()
}

/// 1-based line of the first occurrence of `text` in the example.
fn line_of(text: &str) -> usize {
    let src = example_text();
    src[..src.find(text).unwrap()].matches('\n').count() + 1
}

#[test]
fn the_example_names_the_devices_of_the_hardware_graph() {
    let c = example();
    assert_eq!(c.actuator.dac.device, DeviceSpec::Name("dac0".into()));
    assert_eq!(c.load_motor.dac.device, DeviceSpec::Name("dac1".into()));
    assert_eq!((c.actuator.dac.channel, c.load_motor.dac.channel), (0, 0));
    assert_eq!(
        c.actuator.encoder.device,
        DeviceSpec::Name("counter0".into())
    );
    assert_eq!(
        c.load_motor.encoder.device,
        DeviceSpec::Name("counter1".into())
    );
    assert_eq!(
        (c.actuator.encoder.count, c.load_motor.encoder.count),
        (0, 0)
    );
    assert_eq!(c.actuator.encoder.cpr, 500);
    assert_eq!(c.actuator.encoder.direction, Direction::Forward);
    assert_eq!(c.load_motor.amplifier.polarity, Polarity::Normal);
}

#[test]
fn bad_values_are_positioned() {
    let l = line_of("gain: 1.0,            // A/V");
    let e = err(
        "gain: 1.0,            // A/V",
        "gain: -1.0,            // A/V",
    );
    assert!(
        e.starts_with(&format!(
            "cfg.ron:{l}:13: field `actuator.amplifier.gain` must be a positive transconductance"
        )),
        "{e}"
    );

    let e = err("cpr: 500,", "cpr: 500, speed: 3,");
    assert!(
        e.contains("unknown field `speed`") && e.contains("valid fields are"),
        "{e}"
    );

    let e = err("polarity: Normal,", "polarity: Backwards,");
    assert!(
        e.contains("unknown variant `Backwards`") && e.contains("`Inverted`"),
        "{e}"
    );

    let l = line_of("dac: (device: Name(\"dac1\")");
    let e = err("Name(\"dac1\")", "Name(\"dac0\")");
    assert!(
        e.starts_with(&format!("cfg.ron:{l}:")) && e.contains("which the actuator uses already"),
        "{e}"
    );

    let e = err("codes: (0, 65535)", "codes: (65535, 0)");
    assert!(
        e.contains("actuator.dac.codes") && e.contains("lowest < highest"),
        "{e}"
    );

    let e = err(
        "FilteredDifference(cutoff_hz: 100.0)",
        "Observer(bandwidth_hz: 30.0)",
    );
    assert!(e.contains("field `estimator` cannot be `Observer`"), "{e}");

    let l = line_of("watchdog: 0.05");
    let e = err("watchdog: 0.05", "watchdog: 0.0");
    assert_eq!(
        e,
        format!("cfg.ron:{l}:5: field `watchdog` must be a positive time in s, got 0")
    );
}
