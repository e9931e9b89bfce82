//! Panic safety: a panic or an error in a node's cycle puts its outputs into the safe
//! state, the supervisor names the node and the cause, and a driver's applied commands are
//! seen to go to zero by an observer on the bus. Port handles resolve at start-up: a wrong
//! signal name stops the run before cycle 0, naming the valid ones.

mod common;
use common::*;
use hil_runtime::frame::Frame;
use hil_runtime::probe::Probe;
use std::time::Duration;

/// The quickstart's wiring in realtime at 1 kHz, with `extra` appended to the graph.
fn graph_with(dir: &std::path::Path, name: &str, extra: &str) -> std::path::PathBuf {
    write_graph(
        dir,
        name,
        &format!(
            r#"Graph(
    rate_hz: 1000.0,
    mode: Realtime,
    cycles: 20000,
    overrun: (policy: Warn, grace_cycles: 50),
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Sine(amplitude: 1.0, freq_hz: 2.0, offset: 0.5)),
        "emulator": LoadModel(rig: "@ROOT@/params/rig_emulated_load.ron", load: "@ROOT@/loads/fan.ron"),
    }},
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    {extra}
)"#
        ),
    )
}

/// What an observer saw of `rig.applied`: the last frame of a cycle, and the safe-state
/// frame that came after it.
struct Seen {
    last_cycle: Option<Frame>,
    safe_after: Option<Frame>,
}

/// Runs `graph` under `inst`, watching `rig.applied` from outside the run until it ends.
fn run_watching(graph: &std::path::Path, inst: &str) -> (std::process::Output, Seen) {
    let child = spawn(&[
        "run".to_string(),
        graph.to_str().unwrap().to_string(),
        "--instance".to_string(),
        inst.to_string(),
    ]);
    let probe = Probe::attach(inst, Duration::from_secs(20)).expect("the run starts");
    let applied = probe
        .port("rig", "applied", Duration::from_secs(20))
        .expect("the rig publishes `applied`");
    let mut seen = Seen {
        last_cycle: None,
        safe_after: None,
    };
    let mut child = child;
    loop {
        let exited = child.try_wait().unwrap().is_some();
        hil_runtime::bus::drain(&applied, |f| {
            if f.flags & Frame::SAFE != 0 {
                if seen.last_cycle.is_some() {
                    seen.safe_after = Some(f);
                }
            } else {
                seen.last_cycle = Some(f);
                seen.safe_after = None;
            }
        })
        .unwrap();
        if exited {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(applied);
    drop(probe);
    (child.wait_with_output().unwrap(), seen)
}

fn assert_zero_after_nonzero(seen: &Seen) {
    let last = seen.last_cycle.expect("cycles were observed");
    // (i2_cmd may be 0 already when the rig was on its fallback, values[3] = 1: the bounded
    // fallback ramps it to zero within 40 cycles of the emulator's failure.)
    assert!(
        last.values[0] != 0.0 && (last.values[2] != 0.0 || last.values[3] == 1.0),
        "u1 and i2_cmd were applied before: {:?}",
        &last.values[..4]
    );
    let safe = seen
        .safe_after
        .expect("the driver published its safe state after the last cycle");
    assert_eq!(
        &safe.values[..3],
        &[0.0, 0.0, 0.0],
        "u1, u2 and i2_cmd are zero in the safe state"
    );
    assert!(safe.stamp_ns >= last.stamp_ns);
}

#[test]
fn a_driver_that_panics_goes_to_the_safe_state() {
    let _rt = realtime_lock();
    let dir = scratch("panic-rig");
    let graph = graph_with(
        &dir,
        "g.ron",
        "faults: [(node: \"rig\", cycle: 1500, fault: Panic)],",
    );
    let inst = instance("panic-rig");
    let (o, seen) = run_watching(&graph, &inst);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("node `rig` failed in cycle 15")
            && err.contains(": node `rig`: panicked in cycle: injected fault in cycle 15"),
        "the supervisor names the node and the panic: {err}"
    );
    assert_zero_after_nonzero(&seen);
    assert_clean(&inst);
}

#[test]
fn a_model_node_that_panics_is_named_and_the_driver_goes_safe() {
    let _rt = realtime_lock();
    let dir = scratch("panic-model");
    let graph = graph_with(
        &dir,
        "g.ron",
        "faults: [(node: \"emulator\", cycle: 1500, fault: Panic)],",
    );
    let inst = instance("panic-model");
    let (o, seen) = run_watching(&graph, &inst);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("node `emulator` failed in cycle 15")
            && err.contains(": node `emulator`: panicked in cycle: injected fault in cycle 15"),
        "{err}"
    );
    assert_zero_after_nonzero(&seen);
    assert_clean(&inst);
}

#[test]
fn an_error_in_a_cycle_is_reported_with_its_cause() {
    let dir = scratch("error-model");
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 1000,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
    },
    connections: [(from: "drive.out", to: "rig.u1")],
    faults: [(node: "drive", cycle: 77, fault: Error)],
)"#,
    );
    let inst = instance("error-model");
    let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("node `drive` failed in cycle 77: node `drive`: injected fault in cycle 77"),
        "{err}"
    );
    assert_clean(&inst);
}

#[test]
fn a_wrong_signal_name_in_a_user_node_fails_at_start_up() {
    let dir = scratch("badsig");
    // gain_node reads `in.omega1`; this graph gives its input only `omega2`.
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 100,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "gain": Exec(program: "gain_node", inputs: {"in": ["omega2"]}, outputs: {"out": ["y"]}),
    },
    connections: [(from: "rig.sensors", to: "gain.in")],
)"#,
    );
    let inst = instance("badsig");
    let json = dir.join("s.json");
    let o = run_with_summary(&graph, &inst, &json);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("node `gain` failed at start-up: node `gain` could not start: input `in` of node `gain` has no signal `omega1`; its signals are `omega2`"),
        "{err}"
    );
    assert!(!json.exists(), "no cycle ran");
    assert_clean(&inst);
}

#[test]
fn more_inputs_than_the_fallback_mask_holds_is_a_check_error() {
    let dir = scratch("ports");
    let inputs: Vec<String> = (0..65).map(|k| format!("\"p{k}\": [\"u\"]")).collect();
    let graph = write_graph(
        &dir,
        "g.ron",
        &format!(
            r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 10,
    nodes: {{
        "wide": Exec(program: "gain_node", inputs: {{{}}}, outputs: {{"out": ["y"]}}),
    }},
)"#,
            inputs.join(", ")
        ),
    );
    let o = run(&["check", graph.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(":6:17: node `wide` has 65 input ports; a node holds at most 64"),
        "{err}"
    );
}
