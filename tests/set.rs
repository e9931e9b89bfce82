//! `hil set` and `hil get`: parameters of running nodes change at an announced cycle —
//! a load model's load fields, a stimulus's gain, a user node's declared tunables — invalid
//! names and values change nothing, and the swap log replays every change at its cycle,
//! byte for byte.

mod common;
use common::*;
use serde_json::Value;

/// `hil set TARGET VALUE --json` → the cycle it takes effect.
fn set(inst: &str, target: &str, value: &str) -> u64 {
    let o = run(&["set", target, value, "--instance", inst, "--json"]);
    assert!(o.status.success(), "set {target} {value}: {}", stderr(&o));
    let v: Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    v["cycle"].as_u64().unwrap()
}

#[test]
fn parameters_change_at_their_cycle_and_replay_byte_identical() {
    let dir = scratch("set");
    let inst = instance("set");
    let trace = dir.join("run.csv");
    let child = spawn_endless(&inst, &trace);
    wait_running(&inst);

    // What can be set, with the load spec's own names.
    let o = run(&["get", "--instance", &inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let params: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let names: Vec<String> = params
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            format!(
                "{}.{}",
                p["node"].as_str().unwrap(),
                p["param"].as_str().unwrap()
            )
        })
        .collect();
    for n in ["emulator.j", "emulator.b1", "emulator.b2", "drive.gain"] {
        assert!(names.contains(&n.to_string()), "{names:?}");
    }

    // Invalid names and values: exit 2, the valid ones named, nothing changed.
    let o = run(&["set", "emulator.zz", "1", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("its parameters are `b1`"),
        "{}",
        stderr(&o)
    );
    let o = run(&["set", "emulator.j", "-1e-6", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("is not a valid value of emulator.`j`"),
        "{}",
        stderr(&o)
    );
    let o = run(&["set", "drive.gain", "500", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("-100 to 100"), "{}", stderr(&o));
    let o = run(&["set", "rig.params", "1", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = run(&["get", "emulator.j", "--instance", &inst, "--json"]);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j[0]["value"], 3.0e-6, "unchanged");

    // Valid changes, each at its announced cycle.
    let k1 = set(&inst, "drive.gain", "0.5");
    let k2 = set(&inst, "emulator.j", "4.5e-6");
    assert!(k2 >= k1);
    let o = run(&["get", "emulator.j", "--instance", &inst, "--json"]);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j[0]["value"], 4.5e-6);
    // The run goes on past both announced cycles.
    wait_cycles(&inst, k2 + 100);
    let o = run(&["stop", "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);

    // The stimulus's output halves from k1 on: the chirp itself goes on unchanged.
    let t = Trace::read(&trace);
    let rows = t.rows.len();
    let reference = dir.join("reference.csv");
    let inst2 = instance("set-ref");
    let o = run_owned(&quickstart(
        "lockstep",
        "cycles",
        &rows.to_string(),
        &inst2,
        &reference,
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    let r = Trace::read(&reference);
    let (u, u0) = (t.values("td"), r.values("td"));
    for k in 0..rows {
        if (k as u64) < k1 {
            assert_eq!(u[k], u0[k], "cycle {k} before the change");
        } else {
            assert_eq!(u[k], 0.5 * u0[k], "cycle {k} after the change");
        }
    }

    // The replay of the log: byte-identical.
    let log = dir.join("run.csv.swaps.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(text.lines().count(), 2, "{text}");
    let replay = dir.join("replay.csv");
    let inst3 = instance("set-replay");
    let mut args = quickstart("lockstep", "cycles", &rows.to_string(), &inst3, &replay);
    args.extend(["--swaps".to_string(), log.display().to_string()]);
    let o = run_owned(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst3);
    assert!(
        std::fs::read(&trace).unwrap() == std::fs::read(&replay).unwrap(),
        "the replay differs from the run"
    );
}

#[test]
fn a_user_node_takes_its_declared_tunables() {
    let dir = scratch("set-user");
    let inst = instance("set-user");
    let trace = dir.join("run.csv");
    let child = spawn(&[
        "run".into(),
        "graphs/user_node.ron".into(),
        "--cycles".into(),
        "100000000".into(),
        "--instance".into(),
        inst.clone(),
        "--trace".into(),
        trace.display().to_string(),
    ]);
    wait_running(&inst);
    let o = run(&["set", "gain.k", "11", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("0 to 10"), "{}", stderr(&o));
    let k = set(&inst, "gain.k", "3");
    wait_cycles(&inst, k + 100);
    let o = run(&["stop", "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&trace);
    let (w, y) = (t.values("rig.sensors.omega1"), t.values("gain.out.y"));
    for c in 0..t.rows.len() {
        let gain = if (c as u64) < k { 2.0 } else { 3.0 };
        assert_eq!(y[c], gain * w[c], "cycle {c}");
    }
}

#[test]
fn set_and_swap_act_on_the_node_as_it_runs_now() {
    let dir = scratch("set-now");
    let inst = instance("set-now");
    let trace = dir.join("run.csv");
    let child = spawn_endless(&inst, &trace);
    wait_running(&inst);
    // The quickstart emulates a fan (j, b1, b2); after a swap to the Parker rotor
    // (j, b), `hil set` knows the rotor's fields and no longer the fan's.
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        "loads/parker_rotor.ron",
        "--instance",
        &inst,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    set(&inst, "emulator.b", "2e-6");
    let o = run(&["set", "emulator.b1", "1e-6", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`b`"), "{}", stderr(&o));
    // A swap of the law alone keeps the load the node runs now (the rotor), not the
    // graph's (the fan).
    let o = run(&[
        "swap",
        "emulator",
        "--law",
        "ModelFollowing()",
        "--instance",
        &inst,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["get", "emulator", "--instance", &inst, "--json"]);
    let params: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let mut names: Vec<&str> = params
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["param"].as_str().unwrap())
        .collect();
    names.sort_unstable();
    assert_eq!(names, ["b", "j"], "{params}");
    let o = run(&["stop", "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

/// A replayed log reaches the supervisor as `hil set` does: an entry that `hil set` would
/// refuse is exit 2 naming the log's file and line and what is valid, and nothing starts.
#[test]
fn a_replayed_change_is_checked_before_anything_starts() {
    let dir = scratch("set-bad-log");
    let cases = [
        (
            r#"{"type":"set","node":"drive","param":"gain","index":0,"value":500.0,"cycle":10}"#,
            "-100 to 100",
        ),
        (
            r#"{"type":"set","node":"nosuch","param":"gain","index":0,"value":1.0,"cycle":10}"#,
            "no node `nosuch`",
        ),
    ];
    for (n, (entry, want)) in cases.iter().enumerate() {
        let log = dir.join(format!("bad{n}.swaps.jsonl"));
        std::fs::write(&log, format!("{entry}\n")).unwrap();
        let inst = instance("set-bad-log");
        let trace = dir.join(format!("never{n}.csv"));
        let mut args = quickstart("lockstep", "cycles", "100", &inst, &trace);
        args.extend(["--swaps".to_string(), log.display().to_string()]);
        let o = run_owned(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains(&format!("bad{n}.swaps.jsonl:1:")), "{e}");
        assert!(e.contains(want), "{e}");
        assert!(!trace.exists(), "nothing started");
        assert_clean(&inst);
    }
}
