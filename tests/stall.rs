//! A stalled supervisor (issue 20, item 5): stopped with SIGSTOP and continued, it does not
//! run the cycles it missed back to back. It skips to the next period boundary; the skipped
//! cycles keep their numbers (the trace's cycle column jumps, `t` stays k·T), the first row
//! after the gap says how many were skipped (`flags.skipped`), the summary counts them
//! (`skipped_cycles`), and the rig's watchdog has put its outputs into the safe state
//! meanwhile.
//!
//! Driver-clocked, the rig's own clock runs on through the stall until its watchdog: an
//! observer on the bus sees its cycles go on without a supervisor, then its safe state.
//! With the supervisor's tick it sees none.

mod common;
use common::*;
use hil_runtime::frame::Frame;
use hil_runtime::probe::Probe;
use std::time::{Duration, Instant};

/// What a stall of the supervisor gave: the run's output and summary, the trace, and the
/// frames of `rig.applied` an observer saw between 100 ms into the stall and its end.
struct Stalled {
    out: std::process::Output,
    summary: serde_json::Value,
    trace: Trace,
    /// Cycles of the rig's frames during the stall, in order (safe-state frames left out).
    cycles_in_stall: Vec<u64>,
    /// Whether a safe-state frame came during the stall after the last of them.
    safe_in_stall: bool,
}

/// Runs 600 cycles at 100 Hz paced by `pacing` (`Realtime` or `DriverClocked`), stops the
/// supervisor with SIGSTOP for a second after cycle 100, continues it.
fn stall_supervisor(pacing: &str) -> Stalled {
    let _rt = realtime_lock();
    let dir = scratch("stall");
    let graph = write_graph(
        &dir,
        "g.ron",
        &r#"Graph(
    rate_hz: 100.0,
    pacing: PACING,
    cycles: 600,
    restart: (nodes: {"emulator": OnFailure(max: 5, within: 10.0)}),
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Constant(value: 0.5)),
        "emulator": LoadModel(
            rig: "@ROOT@/params/rig_emulated_load.ron",
            load: "@ROOT@/loads/fan.ron",
            law: InverseDynamics(estimator: FilteredDifference(cutoff_hz: 10.0)),
        ),
        "recorder": Recorder(path: "trace.csv"),
    },
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["rig.applied"]),
)"#
        .replace("PACING", pacing),
    );
    let inst = instance("stall");
    let json = dir.join("s.json");
    let child = spawn(
        &[
            "run",
            graph.to_str().unwrap(),
            "--instance",
            &inst,
            "--summary-json",
            json.to_str().unwrap(),
        ]
        .map(String::from),
    );
    wait_running(&inst);
    let probe = Probe::attach(&inst, Duration::from_secs(20)).expect("the run is up");
    let applied = probe
        .port("rig", "applied", Duration::from_secs(20))
        .expect("the rig publishes `applied`");
    // Stop the supervisor well inside the run, for a second.
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let o = run(&["status", "--instance", &inst, "--json"]);
        let s: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap_or_default();
        if s["cycle"].as_u64().is_some_and(|c| c >= 100) {
            break;
        }
        assert!(Instant::now() < until, "the run never reached cycle 100");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = child.id() as i32;
    // SAFETY: signals to the run this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    // What the supervisor started before it stopped is done within 100 ms (10 periods).
    std::thread::sleep(Duration::from_millis(100));
    hil_runtime::bus::drain(&applied, |_| {}).unwrap();
    let (mut cycles_in_stall, mut safe_in_stall) = (Vec::new(), false);
    let end = Instant::now() + Duration::from_millis(900);
    while Instant::now() < end {
        hil_runtime::bus::drain(&applied, |f: Frame| {
            if f.flags & Frame::SAFE != 0 {
                safe_in_stall = true;
            } else {
                cycles_in_stall.push(f.cycle);
                safe_in_stall = false;
            }
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    unsafe { libc::kill(pid, libc::SIGCONT) };
    drop(applied);
    drop(probe);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_clean(&inst);
    Stalled {
        summary: summary(&json),
        trace: Trace::read(&dir.join("trace.csv")),
        out,
        cycles_in_stall,
        safe_in_stall,
    }
}

/// The accounting of a stall: every gap in the trace's cycle column is flagged on the row
/// after it with its length, t stays k·T, rows and skipped cycles add up to the cycles
/// run, and the stall is at least 50 cycles in one gap, not a burst of late cycles.
fn assert_skipped_and_flagged(s: &Stalled) {
    let skipped = s.summary["skipped_cycles"]
        .as_u64()
        .expect("skipped_cycles");
    assert_eq!(s.summary["cycles"], 600, "{}", s.summary);
    let t = &s.trace;
    let cycle = t.values("cycle");
    let time = t.values("t");
    let flag = t.values("flags.skipped");
    let mut prev: Option<f64> = None;
    for (r, &k) in cycle.iter().enumerate() {
        let gap = prev.map_or(k, |p| k - p - 1.0);
        assert_eq!(flag[r], gap, "row of cycle {k}");
        assert!(
            (time[r] - k * 0.01).abs() < 1e-9,
            "t of cycle {k}: {}",
            time[r]
        );
        prev = Some(k);
    }
    // A stall at the very end skips cycles with no row after them to flag them.
    let tail = 599 - *cycle.last().unwrap() as u64;
    assert_eq!(flag.iter().sum::<f64>() as u64 + tail, skipped);
    assert_eq!(t.rows.len() as u64 + skipped, 600);
    let longest = flag.iter().cloned().fold(0.0, f64::max);
    assert!(
        longest >= 50.0,
        "longest gap {longest} cycles; {skipped} skipped"
    );
    eprintln!("stall: {skipped} cycles skipped, longest gap {longest}");
}

#[test]
fn a_stopped_supervisor_skips_the_cycles_it_missed() {
    let s = stall_supervisor("Realtime");
    let err = stderr(&s.out);
    assert_eq!(s.summary["mode"], "realtime", "{}", s.summary);
    // The rig's watchdog (0.2 s) saw no tick during the stall, and no cycle ran.
    assert!(
        err.contains("warning: node `rig`: no tick for 0.2 s, outputs in the safe state"),
        "{err}"
    );
    assert!(
        s.cycles_in_stall.is_empty(),
        "cycles without a tick: {:?}",
        s.cycles_in_stall
    );
    assert!(s.safe_in_stall, "the rig's safe state during the stall");
    assert_skipped_and_flagged(&s);
}

#[test]
fn a_driver_clocked_rig_runs_on_without_its_supervisor_until_the_watchdog() {
    let s = stall_supervisor("DriverClocked");
    let err = stderr(&s.out);
    assert_eq!(s.summary["mode"], "driver-clocked", "{}", s.summary);
    // The rig's own clock ran cycles one after the other with no supervisor (the emulator
    // took its ticks from the rig), until the watchdog (0.2 s after the last announcement:
    // about 10 cycles at 100 Hz in the window watched, fewer where the machine held the rig
    // back) put it into the safe state.
    let c = &s.cycles_in_stall;
    assert!(!c.is_empty(), "the rig ran cycles in the stall");
    assert!(c.len() <= 25, "past the watchdog: {c:?}");
    assert!(c.windows(2).all(|w| w[1] > w[0]), "in order: {c:?}");
    assert!(s.safe_in_stall, "the rig's safe state after them: {c:?}");
    assert!(
        err.contains("warning: node `rig`: no announcement for 0.2 s, outputs in the safe state"),
        "{err}"
    );
    // The supervisor, once continued, accounts for the stall as with its own tick.
    assert_skipped_and_flagged(&s);
    eprintln!(
        "driver-clocked stall: the rig ran {} cycles on its own",
        c.len()
    );
}
