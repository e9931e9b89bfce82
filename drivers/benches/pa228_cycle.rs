//! One PA228 cycle on a fake sysfs tree on tmpfs: `sample` (two counter reads, the
//! estimators) + `actuate` (two DAC writes), with value files opened once and read/written
//! with `pread`/`pwrite`; the same with two current-sense ADC reads and a GPIO e-stop; and,
//! for comparison, the four files of the first opened and closed on every access.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use criterion::{Criterion, criterion_group, criterion_main};
use hil_drivers::pa228::config::{CurrentSenseConfig, DeviceSpec, EStopConfig, Level};
use hil_drivers::pa228::{Pa228Config, Pa228Io};
use std::hint::black_box;
use std::path::Path;

/// One `sample` + `actuate` per iteration on the rig of `cfg`.
fn cycle(c: &mut Criterion, name: &str, cfg: &Pa228Config, t: &Tree) {
    let mut io = Pa228Io::open(cfg, &t.root, 1e-3).unwrap();
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            let s = io.sample(k as f64 * 1e-3).unwrap();
            let a = io.actuate(black_box(0.5), black_box(-0.2)).unwrap();
            black_box((s, a))
        })
    });
}

fn bench(c: &mut Criterion) {
    let t = Tree::under(Path::new("/dev/shm"), "bench");
    hardware_example(&t, "0");
    iio_adc(&t, "iio:device2", "adc0", 2, "2048");
    t.file("sys/class/gpio/gpio17/value", "1\n", 0o644);
    let mut cfg = example();
    cfg.watchdog = 10.0;

    cycle(c, "pa228_cycle/sample+actuate (2 counts, 2 DACs)", &cfg, &t);

    for (axis, ch) in [(&mut cfg.actuator, 0), (&mut cfg.load_motor, 1)] {
        axis.current_sense = Some(CurrentSenseConfig {
            device: DeviceSpec::Name("adc0".into()),
            channel: ch,
            amps_per_volt: 1.0,
            offset_v: 1.65,
        });
    }
    cfg.estop = Some(EStopConfig::Gpio {
        path: "/sys/class/gpio/gpio17/value".into(),
        active: Level::Low,
    });
    cycle(
        c,
        "pa228_cycle/sample+actuate (2 counts, 2 ADCs, e-stop, 2 DACs)",
        &cfg,
        &t,
    );

    // The naive way: open, read or write, close, for each of the four files per cycle.
    let (c0, c1, d0, d1) = (t.path(COUNT0), t.path(COUNT1), t.path(DAC0), t.path(DAC1));
    c.bench_function(
        "pa228_cycle/open+close per access (2 reads, 2 writes)",
        |b| {
            b.iter(|| {
                let a: u64 = std::fs::read_to_string(&c0)
                    .unwrap()
                    .trim()
                    .parse()
                    .unwrap();
                let b2: u64 = std::fs::read_to_string(&c1)
                    .unwrap()
                    .trim()
                    .parse()
                    .unwrap();
                std::fs::write(&d0, "34406\n").unwrap();
                std::fs::write(&d1, "32113\n").unwrap();
                black_box((a, b2))
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
