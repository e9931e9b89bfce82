//! The hardware rig (`Pa228Rig`) in the real `hil` binary, on fake sysfs trees that the
//! tests build file by file under their scratch folder (`--device-root`): `hil check` names
//! every missing or unusable device, channel and value file (exit 2, positioned at the
//! configuration); `hil run graphs/hardware_example.ron` drives the DAC files and leaves
//! every channel it owns at its zero-current code on every way out — the end of the run,
//! SIGTERM, SIGKILL and SIGSTOP of the supervisor, an injected panic, the e-stop, a count
//! jump and garbage in a counter file. The fake counters do not move by themselves: the
//! tests write counts while the run goes.

mod common;
#[path = "../drivers/tests/common/mod.rs"]
mod fake;

use common::*;
use fake::{COUNT0, COUNT1, DAC0, DAC1, Tree, hardware_example, wait_for, zero_code};
use std::path::{Path, PathBuf};
use std::process::{Child, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const EXAMPLE: &str = "graphs/hardware_example.ron";
/// Channel 1 of each DAC, which the example leaves unused.
const UNUSED: [&str; 2] = [
    "sys/bus/iio/devices/iio:device0/out_voltage1_raw",
    "sys/bus/iio/devices/iio:device1/out_voltage1_raw",
];
/// What the DAC files hold before a run: not the zero-current code.
const BEFORE: &str = "12345";
const GPIO: &str = "sys/class/gpio/gpio17/value";

/// A scratch folder and, under it, the example's devices with every DAC channel at
/// [`BEFORE`].
fn tree(tag: &str) -> (common::Scratch, Tree) {
    let dir = scratch(tag);
    let t = Tree::under(&dir, "root");
    hardware_example(&t, BEFORE);
    (dir, t)
}

/// The zero-current code of the example's DACs (zero offset 0 V), from the kernel formula.
fn zero() -> i64 {
    zero_code(0.0)
}

fn at_zero(t: &Tree) -> bool {
    t.int(DAC0) == zero() && t.int(DAC1) == zero()
}

/// The actuator is driven (the quickstart's chirp has an offset: never zero for long).
fn driving(t: &Tree) -> bool {
    t.int(DAC0) != zero() && t.int(DAC0).to_string() != BEFORE
}

fn untouched_unused_channels(t: &Tree) {
    for ch in UNUSED {
        assert_eq!(t.value(ch), BEFORE, "{ch} belongs to nobody: never written");
    }
}

/// Time until both DAC channels hold the zero-current code (at most 5 s), s; printed as a
/// measured figure with `what` happened.
fn time_to_zero(t: &Tree, what: &str) -> f64 {
    let t0 = Instant::now();
    while !at_zero(t) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_micros(200));
    }
    let s = t0.elapsed().as_secs_f64();
    eprintln!("{what}: zero current after {:.1} ms", s * 1e3);
    s
}

fn kill(child: &Child, sig: i32) {
    // SAFETY: a signal to the PID of a child this test owns.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// `(line, column)` of the first `needle` in `text`, 1-based.
fn position(text: &str, needle: &str) -> (usize, usize) {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("{needle} not in the text"));
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().unwrap().chars().count() + 1;
    (line, col)
}

/// The example configuration's text with each `(from, to)` replaced (each must occur).
fn config_text(edits: &[(&str, &str)]) -> String {
    let mut s = fake::example_text();
    for (from, to) in edits {
        assert!(s.contains(from), "`{from}` not in the configuration");
        s = s.replacen(from, to, 1);
    }
    s
}

/// The example graph written into `dir` with absolute paths, its rig on the configuration
/// `config` (text, written next to it) and `extra` appended to the graph.
fn graph(dir: &Path, config: &str, extra: &str) -> PathBuf {
    std::fs::write(dir.join("pa228.ron"), config).unwrap();
    let text = std::fs::read_to_string(root().join(EXAMPLE)).unwrap();
    let old = "\"../params/pa228_hardware.ron\"";
    assert!(text.contains(old));
    let text = text
        .replace(
            old,
            &format!("{:?}", dir.join("pa228.ron").display().to_string()),
        )
        .replace("\"../", "\"@ROOT@/");
    let end = text.rfind(')').unwrap();
    let text = format!("{}    {extra}\n{}", &text[..end], &text[end..]);
    write_graph(dir, "g.ron", &text)
}

fn check(graph: &Path, t: &Tree) -> Output {
    run(&[
        "check",
        graph.to_str().unwrap(),
        "--device-root",
        t.root.to_str().unwrap(),
    ])
}

/// `hil check` of the example on `t` fails with exit 2 at the configuration's literal in
/// the graph, naming every one of `names`.
fn check_fails_naming(t: &Tree, names: &[String]) -> String {
    let o = check(Path::new(EXAMPLE), t);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let text = std::fs::read_to_string(root().join(EXAMPLE)).unwrap();
    let (l, c) = position(&text, "\"../params/pa228_hardware.ron\"");
    let at = format!("hardware_example.ron:{l}:{c}: node `rig`: ");
    assert!(err.contains(&at), "positioned at the configuration: {err}");
    assert!(
        err.contains(&format!("under {}", t.root.display())),
        "names the device root: {err}"
    );
    for n in names {
        assert!(err.contains(n.as_str()), "names {n}: {err}");
    }
    err
}

#[test]
fn the_example_checks_on_a_complete_fake_tree() {
    let (_dir, t) = tree("check-ok");
    let o = check(Path::new(EXAMPLE), &t);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("ok (4 nodes, 1000 Hz, Realtime)"),
        "{}",
        stdout(&o)
    );
    // Nothing is written by a check.
    assert_eq!(t.value(DAC0), BEFORE);
    assert_eq!(t.value(DAC1), BEFORE);
}

#[test]
fn check_names_a_missing_device() {
    let (_dir, t) = tree("check-dev");
    std::fs::remove_dir_all(t.path("sys/bus/iio/devices/iio:device1")).unwrap();
    let err = check_fails_naming(
        &t,
        &[format!(
            "{}: no IIO device named `dac1`; found iio:device0 (dac0)",
            t.path("sys/bus/iio/devices").display()
        )],
    );
    assert!(err.contains("a problem with the PA228 devices"), "{err}");
}

#[test]
fn check_names_a_missing_channel() {
    let (_dir, t) = tree("check-ch");
    t.remove(DAC1);
    check_fails_naming(
        &t,
        &[format!(
            "cannot find {}: No such file",
            t.path(DAC1).display()
        )],
    );
}

#[test]
fn check_names_a_read_only_dac_value_file() {
    let (_dir, t) = tree("check-ro");
    t.file(DAC0, &format!("{BEFORE}\n"), 0o444);
    check_fails_naming(
        &t,
        &[format!(
            "{}: is read-only (mode 444) but must be written",
            t.path(DAC0).display()
        )],
    );
}

#[test]
fn check_names_garbage_in_value_files() {
    let (_dir, t) = tree("check-garbage");
    t.poke(COUNT1, "garbage\n");
    check_fails_naming(
        &t,
        &[format!(
            "{}: `garbage` is not a non-negative integer",
            t.path(COUNT1).display()
        )],
    );
    let (_dir, t) = tree("check-garbage-scale");
    let scale = "sys/bus/iio/devices/iio:device0/out_voltage_scale";
    t.file(scale, "0.30x\n", 0o444);
    check_fails_naming(
        &t,
        &[format!(
            "{}: `0.30x` is not a decimal number",
            t.path(scale).display()
        )],
    );
}

#[test]
fn check_names_every_problem_at_once() {
    let (_dir, t) = tree("check-all");
    t.file(DAC0, &format!("{BEFORE}\n"), 0o444);
    std::fs::remove_dir_all(t.path("sys/bus/iio/devices/iio:device1")).unwrap();
    t.poke(COUNT1, "garbage\n");
    let err = check_fails_naming(
        &t,
        &[
            t.path(DAC0).display().to_string(),
            "no IIO device named `dac1`".into(),
            t.path(COUNT1).display().to_string(),
        ],
    );
    assert!(err.contains("3 problems with the PA228 devices"), "{err}");
}

#[test]
fn check_without_a_device_root_looks_at_the_real_devices() {
    // This machine has no DAC named `dac0`.
    let o = run(&["check", EXAMPLE]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("under / (the real devices; `--device-root DIR` takes them from a fake tree)"),
        "{err}"
    );
}

#[test]
fn configuration_errors_are_positioned_in_the_configuration() {
    let (dir, t) = tree("check-config");
    let text = config_text(&[("i_limit: 3.0,", "i_limit: -3.0,")]);
    let g = graph(&dir, &text, "");
    let o = check(&g, &t);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let (l, c) = position(&text, "i_limit: -3.0");
    assert!(err.contains(&format!("pa228.ron:{l}:{c}: ")), "{err}");
    assert!(err.contains("i_limit"), "{err}");

    // A dead-man time of 1.5 cycles would zero the outputs between commands.
    let text = config_text(&[("watchdog: 0.05,", "watchdog: 0.0015,")]);
    let g = graph(&dir, &text, "");
    let o = check(&g, &t);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let (l, c) = position(&text, "watchdog: 0.0015");
    assert!(
        err.contains(&format!(
            "pa228.ron:{l}:{c}: `watchdog` 0.0015 s is not longer than two cycles"
        )),
        "{err}"
    );
}

#[test]
fn lockstep_is_refused_before_the_hardware_is_touched() {
    let (dir, t) = tree("lockstep");
    let inst = instance("hw-lockstep");
    let o = run(&[
        "run",
        EXAMPLE,
        "--device-root",
        t.root.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--cycles",
        "10",
        "--instance",
        &inst,
        "--trace",
        dir.join("t.csv").to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        start_up_failure(&err).contains(
            "node `rig` could not start: `Pa228Rig` drives hardware, which runs on the wall clock: run the graph with `mode: Realtime`"
        ),
        "{err}"
    );
    assert_eq!(t.value(DAC0), BEFORE);
    assert_clean(&inst);
}

/// The supervisor's last line on `err`, which names a node that failed at start-up: as
/// `failed at start-up: CAUSE` when its report came first, else as `exited unexpectedly
/// (exit status: 1): CAUSE during start-up` (the runtime reports whichever it sees first).
fn start_up_failure(err: &str) -> &str {
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.starts_with("error: node `rig` failed at start-up: ")
            || last.starts_with("error: node `rig` exited unexpectedly (exit status: 1): "),
        "{err}"
    );
    last
}

/// A run of `graph` on `t` in the background (realtime, the graph's own length unless
/// `extra` says otherwise).
fn start(graph: &Path, t: &Tree, inst: &str, trace: &Path, extra: &[&str]) -> Child {
    let mut args: Vec<String> = [
        "run",
        graph.to_str().unwrap(),
        "--device-root",
        t.root.to_str().unwrap(),
        "--instance",
        inst,
        "--trace",
        trace.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    args.extend(extra.iter().map(|s| s.to_string()));
    spawn(&args)
}

/// Sets the flag when dropped (also when a test panics), so that helper threads end.
struct Raise<'a>(&'a AtomicBool);
impl Drop for Raise<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Once the run drives, moves both encoders slowly until `stop`: one count every 10 ms, up
/// to 99 and back. Counts below 100 keep any read that overlaps a write within 99 counts,
/// far below what one cycle allows at `max_speed`.
fn ramp(t: &Tree, stop: &AtomicBool) {
    if !wait_for(30.0, || driving(t) || stop.load(Ordering::Relaxed)) {
        return;
    }
    let mut k: i64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let c = 99 - (k % 198 - 99).abs();
        t.poke(COUNT0, &format!("{c}\n"));
        t.poke(COUNT1, &format!("{c}\n"));
        k += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// What the DAC files showed during a run: the largest |code − zero| per channel.
fn watch(t: &Tree, child: &mut Child, until: impl Fn(&Tree) -> bool) -> [i64; 2] {
    let mut seen = [0i64; 2];
    while child.try_wait().unwrap().is_none() && !until(t) {
        for (k, f) in [DAC0, DAC1].iter().enumerate() {
            let c = t.int(f);
            if c.to_string() != BEFORE {
                seen[k] = seen[k].max((c - zero()).abs());
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    seen
}

#[test]
fn the_example_runs_2_s_and_leaves_every_channel_at_zero_current() {
    let _rt = realtime_lock();
    let (dir, t) = tree("run");
    let inst = instance("hw-run");
    let trace = dir.join("run.csv");
    let stop = AtomicBool::new(false);
    let (o, seen) = std::thread::scope(|s| {
        let _raise = Raise(&stop);
        s.spawn(|| ramp(&t, &stop));
        let mut child = start(Path::new(EXAMPLE), &t, &inst, &trace, &["--duration", "2"]);
        let seen = watch(&t, &mut child, |_| false);
        (child.wait_with_output().unwrap(), seen)
    });
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    eprintln!("largest codes off zero during the run: {seen:?}");
    assert!(
        seen[0] > 0 && seen[1] > 0,
        "both amplifiers were driven: largest codes off zero {seen:?}"
    );
    assert!(at_zero(&t), "DACs at {} and {}", t.int(DAC0), t.int(DAC1));
    untouched_unused_channels(&t);
    assert_clean(&inst);

    let tr = Trace::read(&trace);
    // One row per cycle run: a stalled supervisor skips cycles and flags the gap on the row
    // after it. A stall at the very end skips the last cycles with no row after them, so
    // only a short tail may be missing (the VM's stalls last up to ~0.2 s).
    let cycles: Vec<u64> = tr.values("cycle").iter().map(|&c| c as u64).collect();
    let flagged = tr.values("flags.skipped");
    for (w, f) in cycles.windows(2).zip(&flagged[1..]) {
        assert!(w[1] > w[0], "cycles rise: {} then {}", w[0], w[1]);
        // A row the recorder lost holds NaN but for cycle, t and flags.lost.
        if !f.is_nan() {
            assert_eq!(w[1] - w[0] - 1, *f as u64, "a gap is flagged as skipped");
        }
    }
    let last = *cycles.last().unwrap();
    assert!(last <= 1999, "2 s at 1 kHz: last cycle {last}");
    assert!(
        last >= 1500,
        "2 s at 1 kHz: the run went on to the end ({last})"
    );
    for c in ["rig.sensors.count1", "rig.sensors.count2"] {
        let v = tr.values(c);
        let max = v.iter().cloned().fold(f64::MIN, f64::max);
        assert!(max >= 50.0, "{c} follows the counts written: max {max}");
    }
    let u1 = tr.values("rig.applied.u1");
    assert!(u1.iter().any(|&u| u > 1.0), "the chirp is applied");
    // Without a current sense i1 is the current commanded in the cycle before the sample
    // (gain 1 A/V), and torque1 = kt·i1 with kt = 0.0373 N·m/A.
    let torque1 = tr.values("rig.sensors.torque1");
    for k in 1..u1.len() {
        if !(u1[k - 1].is_nan() || torque1[k].is_nan()) {
            assert!(
                (torque1[k] - 0.0373 * u1[k - 1]).abs() < 1e-12,
                "cycle {k}: torque1 {} for u1 {} before",
                torque1[k],
                u1[k - 1]
            );
        }
    }
    assert!(
        tr.values("rig.sensors.shaft_torque")
            .iter()
            .all(|v| v.is_nan()),
        "the shaft torque is not measured: NaN"
    );
}

/// A run that drives: its scratch folder, tree, instance and process.
type Running = (Scratch, Tree, String, Child);

#[test]
fn commands_beyond_the_limit_are_clamped() {
    let _rt = realtime_lock();
    let (dir, t) = tree("hw-clamp");
    let inst = instance("hw-clamp");
    let trace = dir.join("clamp.csv");
    // 10 V at the actuator amplifier's input asks for 10 A; the limit is 3 A at 1 A/V.
    let g = write_graph(
        &dir,
        "clamp.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Realtime,
    duration: 0.5,
    nodes: {
        "rig": Pa228Rig(config: "@ROOT@/params/pa228_hardware.ron"),
        "drive": Stimulus(signal: Constant(value: 10.0)),
        "recorder": Recorder(path: "@ROOT@/out/clamp.csv"),
    },
    connections: [(from: "drive.out", to: "rig.u1")],
    record: (ports: ["rig.applied"]),
)"#,
    );
    let mut child = start(&g, &t, &inst, &trace, &[]);
    let seen = watch(&t, &mut child, |_| false);
    let o = ends(child);
    assert!(o.status.success(), "{}", stderr(&o));
    // The largest code whose volts (kernel formula) do not exceed 3 V.
    let volts = |c: i64| (c - zero()) as f64 * fake::DAC_SCALE.parse::<f64>().unwrap() * 1e-3;
    let mut limit = zero_code(3.0);
    if volts(limit) > 3.0 {
        limit -= 1;
    }
    assert_eq!(seen[0], limit - zero(), "the DAC holds the 3 A code");
    let u1 = Trace::read(&trace).values("rig.applied.u1");
    let max = u1.iter().cloned().fold(f64::MIN, f64::max);
    assert!(
        (max - volts(limit)).abs() < 1e-9,
        "applied u1 reaches the clamped {} V and no more: {max}",
        volts(limit)
    );
    assert!(at_zero(&t));
    assert_clean(&inst);
}

/// Starts the example (on the configuration text `config`, else the example's) on a fresh
/// tree that `prepare` completes, the counters still, and waits until it drives.
fn running(tag: &str, config: Option<&str>, prepare: impl Fn(&Tree)) -> Running {
    let (dir, t) = tree(tag);
    prepare(&t);
    let inst = instance(tag);
    let g = match config {
        Some(c) => graph(&dir, c, ""),
        None => PathBuf::from(EXAMPLE),
    };
    let mut child = start(&g, &t, &inst, &dir.join("t.csv"), &["--duration", "30"]);
    // Whether it drove is taken from the same reading that ended the wait: the DAC passes
    // through the zero-current code now and then, so a second reading may see zero.
    let mut drove = false;
    wait_for(30.0, || {
        drove = driving(&t);
        drove || child.try_wait().unwrap().is_some()
    });
    if !drove {
        let _ = child.kill();
        let o = child.wait_with_output().unwrap();
        panic!(
            "the run does not drive the DACs ({}): stderr {}; stdout {}",
            o.status,
            stderr(&o),
            stdout(&o)
        );
    }
    (dir, t, inst, child)
}

/// Writes `text` into `file` of a run that drives (`tag`, `config`, `prepare` as for
/// [`running`]): zero current follows (the time printed), the run ends by itself with exit 1
/// and leaves nothing. Returns the tree and stderr.
fn fault_mid_run(
    tag: &str,
    config: Option<&str>,
    prepare: impl Fn(&Tree),
    file: &str,
    text: &str,
) -> (Scratch, Tree, String) {
    let (dir, t, inst, child) = running(tag, config, prepare);
    // The run goes on driving for a while before the fault.
    common::wait_more_cycles(&inst, 100);
    t.poke(file, text);
    time_to_zero(&t, &format!("{text:?} written to {file}"));
    let o = ends(child);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(at_zero(&t), "DACs at {} and {}", t.int(DAC0), t.int(DAC1));
    assert_clean(&inst);
    (dir, t, err)
}

/// Waits for the run to end by itself (at most 10 s); its output.
fn ends(mut child: Child) -> Output {
    let ended = wait_for(10.0, || child.try_wait().unwrap().is_some());
    if !ended {
        let _ = child.kill();
    }
    let o = child.wait_with_output().unwrap();
    assert!(ended, "the run did not end by itself: {}", stderr(&o));
    o
}

#[test]
fn sigterm_of_the_supervisor_zeroes_and_exits_143() {
    let _rt = realtime_lock();
    let (_dir, t, inst, child) = running("hw-term", None, |_| ());
    common::wait_more_cycles(&inst, 100);
    kill(&child, libc::SIGTERM);
    time_to_zero(&t, "SIGTERM of the supervisor");
    let o = ends(child);
    assert_eq!(o.status.code(), Some(143), "{}", stderr(&o));
    assert!(at_zero(&t), "DACs at {} and {}", t.int(DAC0), t.int(DAC1));
    assert_clean(&inst);
}

#[test]
fn sigkill_of_the_supervisor_zeroes_through_the_death_signal() {
    let _rt = realtime_lock();
    let (_dir, t, inst, mut child) = running("hw-kill", None, |_| ());
    common::wait_more_cycles(&inst, 100);
    child.kill().unwrap();
    child.wait().unwrap();
    time_to_zero(&t, "SIGKILL of the supervisor");
    assert!(at_zero(&t), "DACs at {} and {}", t.int(DAC0), t.int(DAC1));
    assert!(
        wait_for(5.0, || processes_of(&inst).is_empty()),
        "orphans of instance {inst}: {:?}",
        processes_of(&inst)
    );
    assert!(at_zero(&t));
    // SIGKILL leaves the supervisor's files; the next run would remove them.
    hil_runtime::bus::purge(&inst);
    assert_clean(&inst);
}

#[test]
fn a_frozen_supervisor_zeroes_through_the_watchdogs() {
    let _rt = realtime_lock();
    let (_dir, t, inst, child) = running("hw-stop", None, |_| ());
    common::wait_more_cycles(&inst, 100);
    kill(&child, libc::SIGSTOP);
    let frozen = Instant::now();
    let zeroed = time_to_zero(&t, "SIGSTOP of the supervisor") < 1.0;
    let after = frozen.elapsed();
    // Stopped for longer than the graph's watchdog (0.2 s): still at zero at the end.
    std::thread::sleep(Duration::from_millis(600).saturating_sub(after));
    let still = at_zero(&t);
    kill(&child, libc::SIGCONT);
    // A generous limit: on a busy machine the woken supervisor and driver may take a while.
    let again = wait_for(30.0, || driving(&t));
    kill(&child, libc::SIGTERM);
    let o = ends(child);
    let err = stderr(&o);
    assert!(zeroed, "zero within 1 s of the freeze: {err}");
    assert!(still, "still at zero after 0.6 s frozen: {err}");
    assert!(
        again,
        "the driver drives again when the ticks come back: {err}"
    );
    assert!(
        err.contains("pa228: no command for 0.05 s; outputs at zero current"),
        "the dead-man of the configuration: {err}"
    );
    assert!(
        err.contains("node `rig`: no tick for 0.2 s, outputs in the safe state"),
        "the graph's watchdog: {err}"
    );
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(at_zero(&t));
    assert_clean(&inst);
}

#[test]
fn a_panic_in_the_driver_zeroes_and_names_it() {
    let _rt = realtime_lock();
    let (dir, t) = tree("hw-panic");
    let inst = instance("hw-panic");
    // A fault strikes in the first cycle the node runs at or after 1000, so a late driver
    // that catches up by skipping cycles still panics.
    let g = graph(
        &dir,
        &fake::example_text(),
        "faults: [(node: \"rig\", cycle: 1000, fault: Panic)],",
    );
    let mut child = start(&g, &t, &inst, &dir.join("t.csv"), &["--duration", "30"]);
    let seen = watch(&t, &mut child, |_| false);
    let o = ends(child);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let k: u64 = err
        .split("node `rig` failed in cycle ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the supervisor names the node: {err}"));
    assert!((1000..1200).contains(&k), "{err}");
    assert!(
        err.contains(&format!(
            "node `rig` failed in cycle {k}: node `rig`: panicked in cycle: injected fault in cycle {k}"
        )),
        "{err}"
    );
    assert!(seen[0] > 0, "driven before the panic");
    assert!(at_zero(&t), "DACs at {} and {}", t.int(DAC0), t.int(DAC1));
    assert_clean(&inst);
}

#[test]
fn the_estop_latches_zero_until_hil_run_is_restarted() {
    let _rt = realtime_lock();
    let config = config_text(&[(
        "// estop: Gpio(path: \"/sys/class/gpio/gpio17/value\", active: Low),",
        "estop: Gpio(path: \"/sys/class/gpio/gpio17/value\", active: Low),",
    )]);
    // Released (high) at start, pressed mid-run.
    let (dir, t, err) = fault_mid_run(
        "hw-estop",
        Some(&config),
        |t| drop(t.file(GPIO, "1\n", 0o644)),
        GPIO,
        "0\n",
    );
    assert!(
        err.contains("node `rig` failed in cycle ")
            && err.contains(&format!(
                "the e-stop input {} is active: the outputs are at zero current and stay there until `hil run` is restarted",
                t.path(GPIO).display()
            )),
        "{err}"
    );

    // Still pressed: a new run refuses to start and drives nothing.
    let g = dir.join("g.ron");
    let inst2 = instance("hw-estop2");
    let o = ends(start(
        &g,
        &t,
        &inst2,
        &dir.join("t2.csv"),
        &["--duration", "1"],
    ));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        start_up_failure(&err).contains(&format!(
            "node `rig` could not start: the e-stop input {} is active at start; release it, then start `hil run` again",
            t.path(GPIO).display()
        )),
        "{err}"
    );
    assert!(at_zero(&t));
    assert_clean(&inst2);

    // Released: the next run drives again.
    t.poke(GPIO, "1\n");
    let inst3 = instance("hw-estop3");
    let mut child = start(&g, &t, &inst3, &dir.join("t3.csv"), &["--duration", "1"]);
    let seen = watch(&t, &mut child, |_| false);
    let o = ends(child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(seen[0] > 0, "driven after the restart");
    assert!(at_zero(&t));
    assert_clean(&inst3);
}

#[test]
fn a_count_jump_zeroes_and_stops_with_a_message() {
    let _rt = realtime_lock();
    let (_dir, t, err) = fault_mid_run("hw-jump", None, |_| (), COUNT0, "100000\n");
    assert!(
        err.contains("node `rig`: ")
            && err.contains(&format!(
                "{}: the actuator count jumped by 100000 counts",
                t.path(COUNT0).display()
            ))
            && err.contains("outputs at zero, stopping"),
        "{err}"
    );
}

#[test]
fn garbage_in_a_counter_file_stops_safely_with_a_clear_error() {
    let _rt = realtime_lock();
    let (_dir, t, err) = fault_mid_run("hw-garbage", None, |_| (), COUNT1, "garbage\n");
    assert!(
        err.contains(&format!(
            "node `rig`: {}: `garbage` is not a non-negative integer",
            t.path(COUNT1).display()
        )),
        "{err}"
    );
}
