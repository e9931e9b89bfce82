//! The PA228 I/O object on fake sysfs trees: zero first, amps → DAC codes, counts → angles,
//! speeds, current sense, e-stop latch, count-jump fault, bad trees at open.

mod common;
use common::*;
use hil_drivers::pa228::config::{
    CurrentSenseConfig, DeviceSpec, Direction, EStopConfig, Level, Polarity,
};
use hil_drivers::pa228::{Pa228Config, Pa228Error, Pa228Io};
use hil_models::estimate::EstimatorSpec;
use std::f64::consts::PI;

const DT: f64 = 1e-3;
/// rad per count of a 500-line encoder in x4.
const Q: f64 = 2.0 * PI / 2000.0;

/// The example with a long dead-man time, so that a stalled test machine cannot zero the
/// outputs between a command and its check (the dead-man has its own test).
fn cfg() -> Pa228Config {
    let mut c = example();
    c.watchdog = 10.0;
    c
}

fn open(c: &Pa228Config, t: &Tree) -> Pa228Io {
    Pa228Io::open(c, &t.root, DT).unwrap()
}

fn open_err(c: &Pa228Config, t: &Tree) -> String {
    Pa228Io::open(c, &t.root, DT).unwrap_err().to_string()
}

#[test]
fn open_writes_zero_first_and_powers_the_dac_up() {
    let t = Tree::new("zero-first");
    hardware_example(&t, "12345");
    let pd = "sys/bus/iio/devices/iio:device0/out_voltage0_powerdown";
    t.file(pd, "1\n", 0o644);
    let io = open(&cfg(), &t);
    // Zero offset 0 V on a ±10 V DAC with offset −32768: code 32768.
    assert_eq!(t.int(DAC0), 32768);
    assert_eq!(t.int(DAC1), 32768);
    assert_eq!(io.zero_codes(), [32768, 32768]);
    assert_eq!(t.value(pd), "0");
    // Channel 1 is not used and not touched.
    assert_eq!(
        t.int("sys/bus/iio/devices/iio:device0/out_voltage1_raw"),
        12345
    );
}

#[test]
fn amps_become_dac_codes_with_gain_polarity_offset_scale_and_clamp() {
    let t = Tree::new("codes");
    hardware_example(&t, "0");
    let mut c = cfg();
    c.load_motor.amplifier.gain = 0.5;
    let mut io = open(&c, &t);
    // 1 A at 0.5 A/V = 2 V: 2000 mV / 0.305175781 mV = 6553.6 codes above 32768 → 39322.
    let a = io.actuate(0.0, 1.0).unwrap();
    assert_eq!(t.int(DAC1), 39322);
    assert_eq!(a.load_motor.code, 39322);
    // What is applied is computed back from the code: (39322 − 32768)·0.305175781 mV.
    let v = (39322.0 - 32768.0) * 0.305175781e-3;
    assert!((a.load_motor.u - v).abs() < 1e-12 && (a.load_motor.i - 0.5 * v).abs() < 1e-12);
    // 10 A is clamped to the 3 A limit: 6 V → 52428.8 → 52429 would give 3.00003 A, above
    // the limit, so the code steps back to 52428.
    let a = io.actuate(0.0, 10.0).unwrap();
    assert_eq!(t.int(DAC1), 52428);
    assert!(a.load_motor.i <= 3.0 && a.load_motor.i > 3.0 - 0.5 * 0.305175781e-3);
    assert_eq!(
        io.actuate(0.0, -10.0).unwrap().load_motor.code,
        32768 - (52428 - 32768)
    );
    // NaN is no command: zero current.
    io.actuate(f64::NAN, f64::NAN).unwrap();
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
    drop(io);

    // Inverted polarity and a zero offset of 12.3 mV: −0.5 A → +1 V + 12.3 mV at the DAC.
    let mut c = cfg();
    c.load_motor.amplifier.gain = 0.5;
    c.load_motor.amplifier.polarity = Polarity::Inverted;
    c.load_motor.amplifier.zero_offset_v = 0.0123;
    let mut io = open(&c, &t);
    // Zero: 12.3 / 0.305175781 = 40.305 → 32808.
    assert_eq!(t.int(DAC1), 32808);
    io.actuate(0.0, -0.5).unwrap();
    // (1000 + 12.3) / 0.305175781 = 3317.14 → 36085.
    assert_eq!(t.int(DAC1), 36085);
    drop(io);

    // The DAC range clamps too: u1 = 5 V → 3 A → 3 V would be 42598, the range ends at 35000.
    let mut c = cfg();
    c.actuator.dac.codes = (30000, 35000);
    let mut io = open(&c, &t);
    let a = io.actuate(5.0, 0.0).unwrap();
    assert_eq!(t.int(DAC0), 35000);
    assert!((a.actuator.u - 2232.0 * 0.305175781e-3).abs() < 1e-12);
    io.actuate(-5.0, 0.0).unwrap();
    assert_eq!(t.int(DAC0), 30000);
}

#[test]
fn a_per_channel_scale_wins_over_the_shared_one() {
    let t = Tree::new("scale");
    hardware_example(&t, "0");
    t.file(
        "sys/bus/iio/devices/iio:device1/out_voltage0_scale",
        "0.5\n",
        0o444,
    );
    let mut io = open(&cfg(), &t);
    io.actuate(0.0, 1.0).unwrap();
    // 1 A at 1 A/V = 1000 mV / 0.5 mV = 2000 codes (the shared scale would give 3277).
    assert_eq!(t.int(DAC1), 34768);
}

#[test]
fn counts_become_angles_across_the_ceiling_in_both_directions() {
    let t = Tree::new("wrap");
    hardware_example(&t, "0");
    // The actuator counter starts in the wrong function, disabled, with a 32-bit ceiling.
    counter(
        &t,
        "counter0",
        "counter0",
        "1990",
        "4294967295",
        "increase",
        "0",
    );
    t.set(COUNT1, "4294967290\n");
    let mut c = cfg();
    c.actuator.encoder.ceiling = Some(1999);
    c.actuator.encoder.direction = Direction::Reversed;
    let mut io = open(&c, &t);
    let cnt = "sys/bus/counter/devices/counter0/count0";
    assert_eq!(t.value(&format!("{cnt}/ceiling")), "1999");
    assert_eq!(t.value(&format!("{cnt}/function")), "quadrature x4");
    assert_eq!(t.value(&format!("{cnt}/enable")), "1");
    // Raw counts and the unwrapped change since open: 0..=1999 wraps to 0, 0..=2³²−1 too.
    let act = [(1990u64, 0i64), (1999, 9), (5, 15), (1995, 5), (1990, 0)];
    let load = [
        (4294967290u64, 0i64),
        (4294967295, 5),
        (3, 9),
        (4294967292, 2),
        (0, 6),
    ];
    for (k, ((r1, u1), (r2, u2))) in act.iter().zip(load.iter()).enumerate() {
        t.set(COUNT0, &format!("{r1}\n"));
        t.set(COUNT1, &format!("{r2}\n"));
        let s = io.sample(k as f64 * DT).unwrap();
        assert_eq!(s.actuator.count, -u1, "sample {k}");
        assert!(
            (s.actuator.theta - (-*u1 as f64) * Q).abs() < 1e-12,
            "sample {k}"
        );
        assert_eq!(s.load_motor.count, *u2, "sample {k}");
        assert!(
            (s.load_motor.theta - *u2 as f64 * Q).abs() < 1e-12,
            "sample {k}"
        );
    }
}

#[test]
fn a_ceiling_too_small_for_the_speed_is_refused() {
    let t = Tree::new("small-ceiling");
    hardware_example(&t, "12345");
    let mut c = cfg();
    // 800 rad/s at 1 kHz is up to 256 counts per sample: 301 values cannot tell ±256 apart.
    c.actuator.encoder.ceiling = Some(300);
    let e = open_err(&c, &t);
    assert!(
        e.contains("counter0/count0/ceiling") && e.contains("larger `ceiling`"),
        "{e}"
    );
    assert_eq!(
        (t.int(DAC0), t.int(DAC1)),
        (32768, 32768),
        "zero written before the error"
    );
}

#[test]
fn speed_comes_from_the_estimator_and_edge_times_from_the_samples() {
    let t = Tree::new("speed");
    hardware_example(&t, "0");
    let mut c = cfg();
    c.estimator = EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 };
    c.load_motor.encoder.direction = Direction::Reversed;
    let mut io = open(&c, &t);
    // 7 counts per 1 ms sample: ω = 7·q/T = 21.99 rad/s exactly (raw differencing).
    for k in 0..5u64 {
        t.set(COUNT0, &format!("{}\n", 7 * k));
        t.set(COUNT1, &format!("{}\n", 7 * k));
        let s = io.sample(k as f64 * DT).unwrap();
        if k > 0 {
            assert!(
                (s.actuator.omega - 7.0 * Q / DT).abs() < 1e-9,
                "{}",
                s.actuator.omega
            );
            assert!((s.load_motor.omega + 7.0 * Q / DT).abs() < 1e-9);
            assert_eq!(s.actuator.edge_time, k as f64 * DT);
        }
    }
    // The count stands still: the edge time stays at the last change.
    let s = io.sample(5.0 * DT).unwrap();
    assert_eq!(s.actuator.edge_time, 4.0 * DT);
    assert_eq!(s.actuator.omega, 0.0);
}

#[test]
fn a_count_jump_is_a_fault_that_zeroes_and_stops() {
    let t = Tree::new("jump");
    hardware_example(&t, "0");
    let mut io = open(&cfg(), &t);
    io.sample(0.0).unwrap();
    io.actuate(1.0, 1.0).unwrap();
    assert_ne!(t.int(DAC0), 32768);
    // 1000 counts in one sample is 3.1 rad in 1 ms: far above 800 rad/s (≤ 256 counts).
    t.set(COUNT0, "1000\n");
    let e = io.sample(DT).unwrap_err();
    assert!(
        matches!(e, Pa228Error::CountJump { delta: 1000, .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("counter0/count0/count") && msg.contains("jumped by 1000"),
        "{msg}"
    );
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
    // Stopped: commands are refused and zero is written.
    t.set(DAC0, "1\n");
    assert!(matches!(io.actuate(1.0, 1.0), Err(Pa228Error::Stopped(_))));
    assert_eq!(t.int(DAC0), 32768);
    assert!(matches!(io.sample(2.0 * DT), Err(Pa228Error::Stopped(_))));
    assert!(io.fault().unwrap().contains("jumped"));
}

#[test]
fn garbage_in_a_value_file_is_a_safe_stop_naming_the_file() {
    let t = Tree::new("garbage");
    hardware_example(&t, "0");
    let mut io = open(&cfg(), &t);
    io.actuate(1.0, 1.0).unwrap();
    t.set(COUNT1, "12abc\n");
    let e = io.sample(0.0).unwrap_err().to_string();
    assert!(
        e.contains("counter1/count0/count") && e.contains("`12abc` is not"),
        "{e}"
    );
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
    drop(io);

    // A count above the ceiling cannot come from the counter either.
    t.set(COUNT1, "0\n");
    let mut c = cfg();
    c.actuator.encoder.ceiling = Some(1999);
    let mut io = open(&c, &t);
    t.set(COUNT0, "2500\n");
    let e = io.sample(0.0).unwrap_err().to_string();
    assert!(e.contains("within 0..=1999"), "{e}");
    drop(io);

    // Garbage in a scale at open.
    t.set(
        "sys/bus/iio/devices/iio:device1/out_voltage_scale",
        "fast\n",
    );
    let e = open_err(&cfg(), &t);
    assert!(
        e.contains("iio:device1/out_voltage_scale") && e.contains("`fast`"),
        "{e}"
    );
}

#[test]
fn a_missing_device_channel_or_writable_file_fails_open_after_zeroing() {
    let t = Tree::new("missing");
    hardware_example(&t, "12345");
    std::fs::remove_dir_all(t.path("sys/bus/iio/devices/iio:device1")).unwrap();
    let e = open_err(&cfg(), &t);
    assert!(
        e.contains("no IIO device named `dac1`") && e.contains("iio:device0 (dac0)"),
        "{e}"
    );
    assert_eq!(t.int(DAC0), 32768, "the DAC that was found got zero first");

    iio_dac(&t, "iio:device1", "dac1", 2, "0");
    t.remove(DAC1);
    let e = open_err(&cfg(), &t);
    assert!(e.contains("iio:device1/out_voltage0_raw"), "{e}");

    t.file(DAC1, "0\n", 0o444);
    let e = open_err(&cfg(), &t);
    assert!(
        e.contains("out_voltage0_raw") && e.contains("read-only"),
        "{e}"
    );

    t.file(DAC1, "0\n", 0o644);
    std::fs::remove_dir_all(t.path("sys/bus/counter/devices/counter1")).unwrap();
    t.set(DAC0, "12345\n");
    let e = open_err(&cfg(), &t);
    assert!(e.contains("no counter device named `counter1`"), "{e}");
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
}

#[test]
fn devices_by_path_and_ambiguous_names() {
    let t = Tree::new("names");
    hardware_example(&t, "0");
    let mut c = cfg();
    c.actuator.dac.device = DeviceSpec::Path("/sys/bus/iio/devices/iio:device0".into());
    drop(open(&c, &t));
    iio_dac(&t, "iio:device2", "dac1", 1, "0");
    let e = open_err(&cfg(), &t);
    assert!(
        e.contains("2 IIO devices are named `dac1`") && e.contains("Path("),
        "{e}"
    );
}

#[test]
fn current_sense_reads_amps_from_the_adc() {
    let t = Tree::new("sense");
    hardware_example(&t, "0");
    iio_adc(&t, "iio:device2", "adc0", 2, "2048");
    let mut c = cfg();
    c.actuator.current_sense = Some(CurrentSenseConfig {
        device: DeviceSpec::Name("adc0".into()),
        channel: 1,
        amps_per_volt: 2.0,
        offset_v: 1.5,
    });
    let mut io = open(&c, &t);
    let amps = |raw: f64| (raw * 0.805664062e-3 - 1.5) * 2.0;
    let s = io.sample(0.0).unwrap();
    assert!((s.actuator.current.unwrap() - amps(2048.0)).abs() < 1e-12);
    assert_eq!(s.load_motor.current, None);
    t.set("sys/bus/iio/devices/iio:device2/in_voltage1_raw", "1000\n");
    let s = io.sample(DT).unwrap();
    assert!((s.actuator.current.unwrap() - amps(1000.0)).abs() < 1e-12);
    // The sensors frame: the measured i1, the commanded i2 (no sense), torques kt·i.
    let a = io.actuate(0.0, 0.5).unwrap();
    let f = io.sensor_frame();
    assert!((f.i1 - amps(1000.0)).abs() < 1e-12);
    assert_eq!(f.i2, a.load_motor.i);
    assert!((f.torque1 - 0.0373 * f.i1).abs() < 1e-15);
    assert!((f.torque2 - 0.0373 * a.load_motor.i).abs() < 1e-15);
    assert!(f.shaft_torque.is_nan(), "no shaft torque sensor");
    assert_eq!(
        (f.count1, f.theta1),
        (s.actuator.count as f64, s.actuator.theta)
    );
    let applied = a.frame(true);
    assert_eq!(
        (applied.u2, applied.i2_cmd, applied.fallback),
        (a.load_motor.u, a.load_motor.i, 1.0)
    );
}

#[test]
fn a_gpio_estop_latches_zero_until_reopened() {
    let t = Tree::new("estop-gpio");
    hardware_example(&t, "0");
    let gpio = "sys/class/gpio/gpio17/value";
    t.file(gpio, "1\n", 0o644);
    let mut c = cfg();
    c.estop = Some(EStopConfig::Gpio {
        path: "/sys/class/gpio/gpio17/value".into(),
        active: Level::Low,
    });
    let mut io = open(&c, &t);
    io.sample(0.0).unwrap();
    assert!(!io.actuate(1.0, 1.0).unwrap().zeroed);
    assert_ne!(t.int(DAC0), 32768);
    t.set(gpio, "0\n");
    assert!(io.sample(DT).unwrap().estop);
    assert_eq!(
        (t.int(DAC0), t.int(DAC1)),
        (32768, 32768),
        "zero at the sample"
    );
    t.set(gpio, "1\n");
    assert!(
        io.sample(2.0 * DT).unwrap().estop,
        "released: still latched"
    );
    let a = io.actuate(1.0, 1.0).unwrap();
    assert!(a.zeroed && a.actuator.code == 32768 && a.load_motor.code == 32768);
    assert_eq!(t.int(DAC0), 32768);
    drop(io);
    let mut io = open(&c, &t);
    assert!(!io.sample(0.0).unwrap().estop);
    assert!(!io.actuate(1.0, 1.0).unwrap().zeroed);

    // Pressed at open: latched from the start; garbage in it is an error at open.
    drop(io);
    t.set(gpio, "0\n");
    let mut io = open(&c, &t);
    assert!(io.actuate(1.0, 1.0).unwrap().zeroed);
    drop(io);
    t.set(gpio, "2\n");
    assert!(open_err(&c, &t).contains("gpio17/value: `2` is not a GPIO level"));
}

#[test]
fn an_iio_estop_compares_with_its_threshold() {
    let t = Tree::new("estop-iio");
    hardware_example(&t, "0");
    iio_adc(&t, "iio:device2", "adc0", 3, "100");
    let mut c = cfg();
    c.estop = Some(EStopConfig::Iio {
        device: DeviceSpec::Name("adc0".into()),
        channel: 2,
        threshold_v: 2.5,
        active: Level::High,
    });
    let mut io = open(&c, &t);
    // 100 codes = 0.081 V: released. 3200 codes = 2.578 V ≥ 2.5 V: pressed.
    assert!(!io.sample(0.0).unwrap().estop);
    io.actuate(1.0, 0.0).unwrap();
    t.set("sys/bus/iio/devices/iio:device2/in_voltage2_raw", "3200\n");
    assert!(io.sample(DT).unwrap().estop);
    assert_eq!(t.int(DAC0), 32768);
}

#[test]
fn zero_and_drop_write_zero_and_zero_does_not_latch() {
    let t = Tree::new("zero-drop");
    hardware_example(&t, "0");
    let mut io = open(&cfg(), &t);
    io.actuate(0.5, 0.5).unwrap();
    io.zero().unwrap();
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
    assert!(!io.actuate(0.5, 0.5).unwrap().zeroed);
    assert_ne!(t.int(DAC0), 32768);
    drop(io);
    assert_eq!((t.int(DAC0), t.int(DAC1)), (32768, 32768));
}

#[test]
fn the_deadman_zeroes_when_commands_stop_and_lets_the_next_one_drive() {
    let t = Tree::new("deadman");
    hardware_example(&t, "0");
    let c = example(); // watchdog 0.05 s
    let mut io = open(&c, &t);
    io.actuate(0.5, 0.5).unwrap();
    assert_ne!(t.int(DAC0), 32768);
    // No command for longer than the dead-man time: zero follows (how soon is the
    // dead-man thread's and the machine's; 30 s is a hang).
    assert!(
        common::wait_for(30.0, || (t.int(DAC0), t.int(DAC1)) == (32768, 32768)),
        "the dead-man did not zero"
    );
    io.actuate(0.5, 0.5).unwrap();
    assert_ne!(t.int(DAC0), 32768);
}
