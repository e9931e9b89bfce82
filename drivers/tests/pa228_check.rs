//! `hil check` for a PA228 rig: every problem of a fake tree is found, each naming its file,
//! and nothing is written.

mod common;
use common::*;
use hil_drivers::pa228::check;
use hil_drivers::pa228::config::{CurrentSenseConfig, DeviceSpec, EStopConfig, Level};

fn problems(t: &Tree, c: &hil_drivers::pa228::Pa228Config) -> Vec<String> {
    check(c, &t.root, 1e-3)
        .iter()
        .map(|p| p.to_string())
        .collect()
}

#[test]
fn a_complete_tree_has_no_problems_and_is_not_written() {
    let t = Tree::new("check-ok");
    hardware_example(&t, "12345");
    counter(
        &t,
        "counter1",
        "counter1",
        "7",
        "4294967295",
        "increase",
        "0",
    );
    assert_eq!(problems(&t, &example()), Vec::<String>::new());
    assert_eq!(t.int(DAC0), 12345);
    let cnt = "sys/bus/counter/devices/counter1/count0";
    assert_eq!(t.value(&format!("{cnt}/function")), "increase");
    assert_eq!(t.value(&format!("{cnt}/enable")), "0");
}

#[test]
fn each_problem_names_its_file() {
    let t = Tree::new("check-bad");
    hardware_example(&t, "0");
    let c = example();
    // A missing device.
    std::fs::remove_dir_all(t.path("sys/bus/iio/devices/iio:device1")).unwrap();
    let p = problems(&t, &c);
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(
        p[0].contains("sys/bus/iio/devices: no IIO device named `dac1`"),
        "{p:?}"
    );
    // A missing channel.
    iio_dac(&t, "iio:device1", "dac1", 2, "0");
    t.remove(DAC1);
    let p = problems(&t, &c);
    assert!(
        p.len() == 1 && p[0].contains("iio:device1/out_voltage0_raw"),
        "{p:?}"
    );
    // A read-only value file.
    t.file(DAC1, "0\n", 0o444);
    let p = problems(&t, &c);
    assert!(
        p.len() == 1 && p[0].contains("out_voltage0_raw: is read-only"),
        "{p:?}"
    );
    t.file(DAC1, "0\n", 0o644);
    // Garbage in a value file, and a missing scale.
    t.set(COUNT0, "-3\n");
    t.remove("sys/bus/iio/devices/iio:device0/out_voltage_scale");
    let p = problems(&t, &c);
    assert_eq!(p.len(), 2, "{p:?}");
    assert!(
        p.iter()
            .any(|m| m.contains("iio:device0/out_voltage0_scale: missing")),
        "{p:?}"
    );
    assert!(
        p.iter()
            .any(|m| m.contains("counter0/count0/count: `-3` is not a non-negative integer")),
        "{p:?}"
    );
}

#[test]
fn counters_without_quadrature_and_other_inputs_are_checked() {
    let t = Tree::new("check-more");
    hardware_example(&t, "0");
    counter(
        &t,
        "counter1",
        "counter1",
        "0",
        "4294967295",
        "increase",
        "1",
    );
    t.file(
        "sys/bus/counter/devices/counter1/count0/function_available",
        "increase\ndecrease\n",
        0o444,
    );
    t.file(
        "sys/bus/counter/devices/counter0/count0/enable",
        "1\n",
        0o444,
    );
    let mut c = example();
    c.actuator.encoder.ceiling = Some(1999);
    c.actuator.encoder.index_signal = Some(5);
    c.load_motor.current_sense = Some(CurrentSenseConfig {
        device: DeviceSpec::Name("adc0".into()),
        channel: 0,
        amps_per_volt: 1.0,
        offset_v: 0.0,
    });
    c.estop = Some(EStopConfig::Gpio {
        path: "/sys/class/gpio/gpio17/value".into(),
        active: Level::Low,
    });
    let p = problems(&t, &c);
    let has = |s: &str| p.iter().any(|m| m.contains(s));
    assert!(
        has("counter1/count0/function_available: this count cannot decode `quadrature x4`"),
        "{p:?}"
    );
    assert!(has("counter0/count0/enable: is read-only"), "{p:?}");
    assert!(has("counter0/signal5/signal"), "{p:?}");
    assert!(has("no IIO device named `adc0`"), "{p:?}");
    assert!(has("gpio17/value"), "{p:?}");
    assert_eq!(p.len(), 5, "{p:?}");
}

#[test]
fn a_ceiling_too_small_for_the_rate_is_a_problem() {
    let t = Tree::new("check-ceiling");
    hardware_example(&t, "0");
    // 800 rad/s at 1 kHz: up to 256 counts per sample; a ceiling of 300 cannot tell ±256.
    t.set("sys/bus/counter/devices/counter1/count0/ceiling", "300\n");
    let p = problems(&t, &example());
    assert!(
        p.len() == 1
            && p[0].contains("counter1/count0/ceiling")
            && p[0].contains("larger `ceiling`"),
        "{p:?}"
    );
    // At 10 kHz 26 counts per sample: fine.
    let p: Vec<String> = check(&example(), &t.root, 1e-4)
        .iter()
        .map(|p| p.to_string())
        .collect();
    assert!(p.is_empty(), "{p:?}");
}
