//! `hil calibrate` in the real binary against a fake sysfs tree with the simulated rig
//! behind it, stepped on the wall clock by a thread of the test: the amplifiers have hidden
//! input offsets, the actuator encoder counts backwards and the load amplifier is wired
//! inverted; the command must find all three, write them into the file in place, and leave
//! the DACs at the calibrated zero-current codes. Bad input is exit 2 before anything
//! moves; a procedure that fails is exit 1 with the outputs at zero.

mod common;
#[path = "../drivers/tests/common/mod.rs"]
mod fake;

use common::*;
use fake::fake_rig::{HIDDEN_ZERO_V, MID_V, rig_at_rest};
use fake::{DAC0, DAC1, Tree, zero_code};
use hil_drivers::pa228::Pa228Config;
use hil_drivers::pa228::config::{Direction, Polarity};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The example configuration with the current senses on `adc0` channels 0 and 1 (1 A/V
/// around [`MID_V`]), written into `dir`.
fn config_with_sense(dir: &Path) -> PathBuf {
    let mut s = fake::example_text();
    for ch in 0..2 {
        let from = format!(
            "// current_sense: (device: Name(\"adc0\"), channel: {ch}, amps_per_volt: 1.0, offset_v: 0.0),"
        );
        let to = format!(
            "current_sense: (device: Name(\"adc0\"), channel: {ch}, amps_per_volt: 1.0, offset_v: {MID_V}),"
        );
        assert!(s.contains(&from), "{from}");
        s = s.replacen(&from, &to, 1);
    }
    let p = dir.join("pa228.ron");
    std::fs::write(&p, s).unwrap();
    p
}

fn calibrate(config: &Path, t: &Tree, extra: &[&str]) -> Output {
    let mut args = vec![
        "calibrate",
        config.to_str().unwrap(),
        "--device-root",
        t.root.to_str().unwrap(),
    ];
    args.extend(extra);
    run(&args)
}

/// Runs `hil calibrate` while a thread steps the rig behind `t` on the wall clock.
///
/// The plant must not fall behind the command: a plant thread held back through a 50 ms
/// push catches up with the DAC already back at zero and sees too little of the push (a
/// busy machine once let a push move 8 counts where 113 are usual). So the thread asks for
/// a high scheduling weight, nice −15 (not a real-time class; without the privilege it keeps
/// nice 0), which keeps it within a few ms of the wall clock beside two busy loops.
fn calibrate_live(config: &Path, t: &Tree, extra: &[&str]) -> Output {
    let stop = AtomicBool::new(false);
    let mut rig = rig_at_rest(t, [1 << 32, 1 << 32]);
    std::thread::scope(|s| {
        s.spawn(|| {
            // SAFETY: plain system calls on this thread's own id.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                libc::setpriority(libc::PRIO_PROCESS, tid, -15);
            }
            let mut last = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_micros(200));
                let now = Instant::now();
                // The plant keeps the wall clock's time, also when a busy machine held this
                // thread back: it catches up in steps of at most 1 ms, never in big ones.
                let mut dt = (now - last).as_secs_f64().min(1.0);
                while dt > 0.0 {
                    let h = dt.min(0.001);
                    rig.step(h);
                    dt -= h;
                }
                last = now;
            }
        });
        let o = calibrate(config, t, extra);
        stop.store(true, Ordering::Relaxed);
        o
    })
}

#[test]
fn calibrate_finds_the_offsets_directions_and_polarity_and_writes_them() {
    let _rt = realtime_lock();
    let dir = scratch("calibrate");
    let t = Tree::under(&dir, "root");
    let file = config_with_sense(&dir);
    let before = std::fs::read_to_string(&file).unwrap();

    let o = calibrate_live(&file, &t, &["--dry-run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("--dry-run:"), "{}", stdout(&o));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), before, "unchanged");

    let o = calibrate_live(&file, &t, &[]);
    let out = stdout(&o);
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!("{out}");
    assert!(out.contains("wrote the calibrated values into"), "{out}");
    let after = std::fs::read_to_string(&file).unwrap();
    assert_eq!(
        after.lines().count(),
        before.lines().count(),
        "edited in place"
    );
    let cal = Pa228Config::load(&file).unwrap();
    // A line through three currents read with 0.8 mA steps at 1 A/V: within 1 mV, as the
    // library's own test against simulated time.
    let z = [
        cal.actuator.amplifier.zero_offset_v,
        cal.load_motor.amplifier.zero_offset_v,
    ];
    for k in 0..2 {
        assert!(
            (z[k] - HIDDEN_ZERO_V[k]).abs() < 1e-3,
            "motor {k}: {} V, true {} V",
            z[k],
            HIDDEN_ZERO_V[k]
        );
    }
    assert_eq!(cal.actuator.encoder.direction, Direction::Reversed);
    assert_eq!(cal.load_motor.encoder.direction, Direction::Forward);
    assert_eq!(cal.load_motor.amplifier.polarity, Polarity::Inverted);
    assert_eq!(cal.actuator.amplifier.polarity, Polarity::Normal);
    // Left at the calibrated zero-current codes, not at those of the old offsets.
    assert_eq!(t.int(DAC0), zero_code(z[0]));
    assert_eq!(t.int(DAC1), zero_code(z[1]));
    assert_ne!(zero_code(z[0]), zero_code(0.0));
}

#[test]
fn calibrate_refuses_bad_input_before_anything_moves() {
    let dir = scratch("calibrate-bad");
    let t = Tree::under(&dir, "root");
    fake::hardware_example(&t, "0");
    // The current senses name `adc0`, which this tree does not have.
    let file = config_with_sense(&dir);
    let o = calibrate(&file, &t, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "{}: a problem with the PA228 devices under {}",
            file.display(),
            t.root.display()
        )) && err.contains("no IIO device named `adc0`"),
        "{err}"
    );
    assert_eq!(t.int(DAC0), 0, "nothing written");

    let text = fake::example_text().replacen("cpr: 500,", "cpr: 0,", 1);
    std::fs::write(&file, &text).unwrap();
    let o = calibrate(&file, &t, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let at = text.find("cpr: 0").unwrap();
    let line = text[..at].matches('\n').count() + 1;
    assert!(
        err.contains(&format!("pa228.ron:{line}:")) && err.contains("cpr"),
        "{err}"
    );

    std::fs::write(&file, fake::example_text()).unwrap();
    let o = calibrate(&file, &t, &["--push-current", "5"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--push-current must be"), "{err}");
    assert_eq!(t.int(DAC0), 0, "nothing written");
}

#[test]
fn a_shaft_that_does_not_turn_fails_with_the_outputs_at_zero() {
    let _rt = realtime_lock();
    let dir = scratch("calibrate-stuck");
    let t = Tree::under(&dir, "root");
    fake::hardware_example(&t, "0");
    // No plant behind the files: the counts never move.
    let file = dir.join("pa228.ron");
    std::fs::write(&file, fake::example_text()).unwrap();
    let before = std::fs::read_to_string(&file).unwrap();
    let o = calibrate(&file, &t, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("calibration failed, outputs at zero current")
            && err.contains("free the shaft"),
        "{err}"
    );
    assert_eq!(t.int(DAC0), zero_code(0.0));
    assert_eq!(t.int(DAC1), zero_code(0.0));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), before, "unchanged");
}
