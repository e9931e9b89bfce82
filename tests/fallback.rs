//! The bounded fallback (issue 20, item 3): with the emulator down, the rig holds its last
//! load current for `cycles` cycles, ramps it linearly to zero over `ramp` cycles, then
//! applies zero until a fresh command comes; the trace flags every phase.
//!
//! Lockstep, with a crash injected into the emulator (`faults: [... Exit]`): an emulator
//! allowed no restart (`then: Continue`) stays down, the supervisor announces it as
//! generation 0, so the rig falls back at once in every cycle from the crash on; one allowed
//! restarts comes back in the next cycle (lockstep waits out the backoff). Either way the
//! trace is the same on every run.

mod common;
use common::*;

/// A quickstart-like lockstep graph whose emulator exits in cycle 300 (and its restart
/// too under [`STAYS_DOWN`]), with the graph's
/// `fallback`, `restart` section and `cycles`.
fn graph(dir: &std::path::Path, fallback: &str, restart: &str, cycles: u64) -> std::path::PathBuf {
    // Under STAYS_DOWN generation 2 fails as well; otherwise the fault names no generation.
    let second = if restart == STAYS_DOWN { 2 } else { 99 };
    write_graph(
        dir,
        "g.ron",
        &format!(
            r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: {cycles},
    fallback: {fallback},
    restart: {restart},
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Chirp(f0: 0.5, f1: 20.0, duration: 10.0, amplitude: 1.0, offset: 0.5)),
        "emulator": LoadModel(
            rig: "@ROOT@/params/rig_emulated_load.ron",
            load: "@ROOT@/loads/fan.ron",
            law: InverseDynamics(estimator: FilteredDifference(cutoff_hz: 40.0)),
        ),
        "recorder": Recorder(path: "trace.csv"),
    }},
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["rig.applied", "emulator.cmd"]),
    faults: [
        (node: "emulator", cycle: 300, fault: Exit),
        (node: "emulator", cycle: 300, fault: Exit, generation: {second}),
    ],
)"#
        ),
    )
}

/// A restart section under which the crashed emulator stays down and the run goes on.
/// (Its one restart fails too: the graph's faults strike generation 2 as well.)
const STAYS_DOWN: &str =
    r#"(nodes: {"emulator": OnFailure(max: 1, within: 100.0)}, then: Continue)"#;

/// Runs `graph` and returns its trace.
fn run_graph(graph: &std::path::Path, tag: &str) -> Trace {
    let inst = instance(tag);
    let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    Trace::read(&graph.parent().unwrap().join("trace.csv"))
}

/// The applied load current expected in the `n`-th consecutive fallback cycle after the
/// last fresh command `last`, and the phase flagged: hold, ramp, zero.
fn expected(last: f64, n: u64, hold: u64, ramp: u64) -> (f64, f64) {
    if n <= hold {
        (last, 1.0)
    } else if n <= hold + ramp {
        (last * (1.0 - (n - hold) as f64 / ramp as f64), 2.0)
    } else {
        (0.0, 3.0)
    }
}

#[test]
fn a_plain_hold_holds_20_cycles_ramps_over_20_then_applies_zero() {
    let dir = scratch("fb-hold");
    // No restart allowed, and the run goes on: the emulator stays down from cycle 300.
    let t = run_graph(&graph(&dir, "Hold", STAYS_DOWN, 500), "fb-hold");
    assert_eq!(t.rows.len(), 500);
    // The first cycle after the crash with a fresh command (none: the emulator stays down).
    let cmd = t.values("emulator.cmd.i");
    let back = (300..500).find(|&k| !cmd[k].is_nan()).unwrap_or(500);
    assert!(
        back > 360,
        "the emulator was down for the hold and the ramp: {back}"
    );
    let i2 = t.values("rig.applied.i2_cmd");
    let fb = t.values("flags.fallback");
    let phase = t.values("flags.fallback_phase");
    let rig_fb = t.values("rig.applied.fallback");
    // Before the crash: fresh commands, applied as they came (no clamping here).
    for k in 0..300 {
        assert_eq!((fb[k], phase[k], rig_fb[k]), (0.0, 0.0, 0.0), "cycle {k}");
        assert!((i2[k] - cmd[k]).abs() < 1e-12, "cycle {k}");
    }
    let last = cmd[299];
    assert!(last.abs() > 0.1, "a load current to hold: {last}");
    for k in 300..back {
        let n = (k - 299) as u64;
        let (want, p) = expected(last, n, 20, 20);
        assert!(cmd[k].is_nan(), "cycle {k}: the emulator is down");
        assert_eq!((fb[k], rig_fb[k]), (1.0, 1.0), "cycle {k}");
        assert_eq!(phase[k], p, "cycle {k} (fallback cycle {n})");
        assert!(
            (i2[k] - want).abs() < 1e-12,
            "cycle {k} (fallback cycle {n}): applied {} A, expected {want} A",
            i2[k]
        );
    }
    // Hold exactly 20 cycles, the ramp's last cycle is 0 (not −0), then zero.
    assert_eq!(i2[319], last);
    assert_ne!(i2[320], last);
    assert_eq!(t.rows[339][t.col("rig.applied.i2_cmd")], "0");
    assert!(i2[340..back].iter().all(|&v| v == 0.0));
}

#[test]
fn a_fresh_command_after_the_restart_resets_the_fallback() {
    let dir = scratch("fb-reset");
    // A short hold and ramp; the emulator comes back as generation 2.
    let t = run_graph(
        &graph(
            &dir,
            "Hold(cycles: 5, ramp: 4)",
            r#"(nodes: {"emulator": OnFailure(max: 5, within: 100.0, backoff: 0.05)})"#,
            4000,
        ),
        "fb-reset",
    );
    let i2 = t.values("rig.applied.i2_cmd");
    let cmd = t.values("emulator.cmd.i");
    let phase = t.values("flags.fallback_phase");
    let generation = t.values("gen.emulator");
    let back = generation
        .iter()
        .position(|&g| g == 2.0)
        .expect("the emulator was restarted within the run");
    assert!(back > 300, "{back}");
    let last = cmd[299];
    for k in 300..back {
        let (want, p) = expected(last, (k - 299) as u64, 5, 4);
        assert_eq!(phase[k], p, "cycle {k}");
        assert!((i2[k] - want).abs() < 1e-12, "cycle {k}");
    }
    // From the first fresh command on, no fallback: the rig applies what comes.
    for k in back..t.rows.len() {
        assert_eq!(phase[k], 0.0, "cycle {k}");
        assert!((i2[k] - cmd[k]).abs() < 1e-12, "cycle {k}");
    }
}

#[test]
fn hold_with_fields_is_checked() {
    let dir = scratch("fb-check");
    let g = graph(&dir, "Hold(cycles: 3)", STAYS_DOWN, 10);
    let o = run(&["check", g.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let g = graph(&dir, "Hold(cyles: 3)", STAYS_DOWN, 10);
    let o = run(&["check", g.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("g.ron:5:") && err.contains("Hold(cycles: N, ramp: M)"),
        "{err}"
    );
    let g = graph(&dir, "Keep", STAYS_DOWN, 10);
    let o = run(&["check", g.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("unknown fallback `Keep`"), "{err}");
}
