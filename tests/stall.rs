//! A stalled supervisor (issue 20, item 5): stopped with SIGSTOP and continued, it does not
//! run the cycles it missed back to back. It skips to the next period boundary; the skipped
//! cycles keep their numbers (the trace's cycle column jumps, `t` stays k·T), the first row
//! after the gap says how many were skipped (`flags.skipped`), the summary counts them
//! (`skipped_cycles`), and the rig's watchdog has put its outputs into the safe state
//! meanwhile.

mod common;
use common::*;
use std::time::{Duration, Instant};

#[test]
fn a_stopped_supervisor_skips_the_cycles_it_missed() {
    let _rt = realtime_lock();
    let dir = scratch("stall");
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 100.0,
    mode: Realtime,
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
)"#,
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
    std::thread::sleep(Duration::from_secs(1));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_clean(&inst);
    // The rig's watchdog (0.2 s) saw no tick during the stall.
    assert!(
        err.contains("warning: node `rig`: no tick for 0.2 s, outputs in the safe state"),
        "{err}"
    );
    let s = summary(&json);
    let skipped = s["skipped_cycles"].as_u64().expect("skipped_cycles");
    assert_eq!(s["cycles"], 600, "{s}");
    let t = Trace::read(&dir.join("trace.csv"));
    let cycle = t.values("cycle");
    let time = t.values("t");
    let flag = t.values("flags.skipped");
    // Every gap in the cycle column is flagged on the row after it, with its length; the
    // rows and the skipped cycles add up to the cycles run; t stays k·T.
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
    // The stall itself: a second without ticks is at least 50 cycles at 100 Hz in one gap,
    // not a burst of late cycles.
    let longest = flag.iter().cloned().fold(0.0, f64::max);
    assert!(
        longest >= 50.0,
        "longest gap {longest} cycles; {skipped} skipped"
    );
    eprintln!("stall: {skipped} cycles skipped, longest gap {longest}");
}
