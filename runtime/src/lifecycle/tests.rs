//! The lifecycle's state machine without processes: crashes within and past the restart
//! budget, what `hil status` says of each state, and the swaps it refuses.

use super::*;
use crate::error::RunError;
use crate::kind::Registry;

/// A driver and a compute node with its restart policy `policy` and `then`.
fn lifecycle(policy: &str, then: &str) -> Lifecycle {
    let text = format!(
        r#"Graph(
        rate_hz: 1000.0,
        mode: Lockstep,
        duration: 1.0,
        restart: (nodes: {{"model": {policy}}}, then: {then}),
        nodes: {{
            "rig": Exec(program: "true", driver: true, outputs: {{"out": ["x"]}}, inputs: {{"in": ["y"]}}),
            "model": Exec(program: "true", inputs: {{"in": ["x"]}}, outputs: {{"out": ["y"]}}),
        }},
        connections: [(from: "rig.out", to: "model.in"), (from: "model.out", to: "rig.in")],
    )"#
    );
    let file = std::env::temp_dir().join("lifecycle-test.ron");
    let graph = Graph::from_source(&file, &text, &Default::default(), &Registry::new())
        .unwrap_or_else(|e| panic!("{e}"));
    let spawner = Spawner {
        hil: "/nonexistent/hil".into(),
        instance: "lifecycle-test".into(),
        graph_file: file.clone(),
        dir: std::env::temp_dir().join("lifecycle-test-nonexistent"),
        trace: None,
    };
    Lifecycle::new(&graph, spawner, None, Vec::new())
}

fn state(l: &Lifecycle, node: &str) -> (String, u32) {
    let s = l.status(&Default::default());
    let n = s.iter().find(|n| n.name == node).expect("in the status");
    (n.state.clone(), n.restarts)
}

/// What follows the READY report of a restarted generation: it is active from cycle `k`.
fn comes_up(l: &mut Lifecycle, i: usize, generation: u32, k: u64) {
    l.slots[i].down.as_mut().expect("down").generation = Some(generation);
    let ready = Done::new(i, generation, u64::MAX, 0, Done::READY);
    assert_eq!(l.report(&ready), Report::Other);
    l.activate_restarted(k);
}

#[test]
fn crashes_within_the_budget_restart_and_past_it_the_run_stops_safe() {
    let mut l = lifecycle("OnFailure(max: 2, within: 10.0, backoff: 0.0)", "SafeStop");
    let i = l.index("model").unwrap();
    assert_eq!(state(&l, "model"), ("active".into(), 0));
    assert_eq!(l.crashed(i, 5, "killed by signal 9".into()), None);
    assert!(l.is_down(i) && !l.is_stopped(i));
    assert_eq!(state(&l, "model"), ("starting".into(), 1));
    // A second crash while it is down is the same failure, not another one.
    assert_eq!(l.crashed(i, 6, "again".into()), None);
    assert_eq!(state(&l, "model").1, 1);
    comes_up(&mut l, i, 2, 7);
    assert!(!l.is_down(i));
    assert_eq!(l.gens.active(i, 7), 2);
    assert_eq!(state(&l, "model"), ("active".into(), 1));
    assert_eq!(l.crashed(i, 20, "panicked".into()), None);
    comes_up(&mut l, i, 3, 21);
    // The third failure within 10 s is past the budget of 2: the run stops in the safe
    // state, naming the node and its cause.
    let f = l
        .crashed(i, 30, "exited with code 3".into())
        .expect("the run ends");
    assert_eq!(f.exit_code(), 1, "a node's failure");
    let f = f.to_string();
    assert!(f.contains("node `model`"), "{f}");
    assert!(f.contains("exited with code 3"), "{f}");
    assert!(
        f.contains("past its restart budget (2 restarts within 10 s)"),
        "{f}"
    );
    assert!(f.contains("safe state"), "{f}");
    assert!(l.is_down(i) && l.is_stopped(i));
    assert_eq!(state(&l, "model"), ("down".into(), 2));
    assert_eq!(l.failures, 3);
}

#[test]
fn past_the_budget_with_continue_the_node_stays_down() {
    let mut l = lifecycle("OnFailure(max: 1, within: 10.0, backoff: 0.0)", "Continue");
    let i = l.index("model").unwrap();
    assert_eq!(l.crashed(i, 1, "killed".into()), None);
    comes_up(&mut l, i, 2, 2);
    assert_eq!(l.crashed(i, 3, "killed".into()), None, "the run goes on");
    assert!(l.is_stopped(i));
    assert_eq!(state(&l, "model"), ("down".into(), 1));
    // Down for good: no restart is ever started for it again.
    assert!(l.slots[i].down.is_none());
}

#[test]
fn never_ends_the_run_at_the_first_failure() {
    let mut l = lifecycle("Never", "SafeStop");
    let i = l.index("model").unwrap();
    let f = l
        .crashed(i, 4, "panicked in cycle".into())
        .expect("the run ends");
    assert_eq!(
        f,
        RunError::NodeFailed("node `model` failed in cycle 4: panicked in cycle".into())
    );
    // A driver is never restarted, whatever the graph says.
    let mut l = lifecycle("OnFailure(max: 5, within: 10.0, backoff: 0.0)", "SafeStop");
    let rig = l.index("rig").unwrap();
    assert!(l.crashed(rig, 4, "killed".into()).is_some());
}

#[test]
fn a_restart_waits_out_its_backoff() {
    let mut l = lifecycle("OnFailure(max: 3, within: 10.0, backoff: 0.25)", "SafeStop");
    let i = l.index("model").unwrap();
    let before = Instant::now();
    assert_eq!(l.crashed(i, 1, "killed".into()), None);
    let after = Instant::now();
    let d = l.slots[i].down.as_ref().unwrap();
    // 0.25 s after the failure was taken, which was between `before` and `after`.
    let backoff = Duration::from_millis(250);
    assert!(d.respawn_at >= before + backoff && d.respawn_at <= after + backoff);
    assert_eq!(d.generation, None, "nothing started before the backoff");
}

#[test]
fn swaps_are_refused_where_they_cannot_be_made() {
    let mut l = lifecycle("OnFailure(max: 3, within: 10.0, backoff: 0.0)", "SafeStop");
    let (rig, model) = (l.index("rig").unwrap(), l.index("model").unwrap());
    let e = l.swappable(rig).unwrap_err();
    assert!(e.contains("only nodes that compute can be swapped"), "{e}");
    assert_eq!(l.swappable(model), Ok(()));
    l.crashed(model, 1, "killed".into());
    let e = l.swappable(model).unwrap_err();
    assert!(e.contains("is down"), "{e}");
}
