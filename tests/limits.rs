//! Limit monitoring in the drivers (`limits: [...]` in a graph): `SafeStop`, `Passive` and
//! `Warn` on the quickstart in lockstep (deterministic: the trip cycle is computed from a
//! reference trace of the same graph without the limit), `hil check`'s errors, and the
//! PA228 driver on a fake sysfs tree tripping the same kind of limit.

mod common;
#[path = "../drivers/tests/common/mod.rs"]
mod fake;

use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The quickstart with absolute paths, its recorder into `dir`, and `limits` (the text of
/// the section's list) added.
fn graph(dir: &Path, name: &str, limits: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("graphs/quickstart.ron")).unwrap();
    let text = text.replace("\"../", "\"@ROOT@/");
    let at = text.find("    record: (").expect("the quickstart records");
    let text = format!("{}    limits: {limits},\n{}", &text[..at], &text[at..]);
    write_graph(dir, name, &text)
}

/// Runs `graph` in lockstep for `cycles`, its trace and summary JSON into `dir`.
fn run_lockstep(graph: &Path, dir: &Path, inst: &str, cycles: &str) -> std::process::Output {
    run(&[
        "run",
        graph.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--cycles",
        cycles,
        "--instance",
        inst,
        "--trace",
        dir.join("t.csv").to_str().unwrap(),
        "--summary-json",
        dir.join("s.json").to_str().unwrap(),
    ])
}

/// A lockstep trace of the quickstart (1000 cycles) without limits of its own.
fn reference() -> &'static Trace {
    static T: OnceLock<Trace> = OnceLock::new();
    T.get_or_init(|| {
        let dir = scratch("lim-ref");
        let inst = instance("lim-ref");
        let g = graph(&dir, "ref.ron", "[]");
        let o = run_lockstep(&g, &dir, &inst, "1000");
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        Trace::read(&dir.join("t.csv"))
    })
}

/// The first cycle that ends a run of `n` consecutive cycles where `beyond` holds.
fn nth_consecutive(v: &[f64], n: usize, beyond: impl Fn(f64) -> bool) -> usize {
    let mut run = 0;
    for (k, &x) in v.iter().enumerate() {
        run = if beyond(x) { run + 1 } else { 0 };
        if run == n {
            return k;
        }
    }
    panic!("never {n} cycles in a row beyond the limit");
}

fn swap_log(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("t.csv.swaps.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `SafeStop` on ω1 at 100 rad/s (the chirp passes it within the first 100 ms).
fn safe_stop(for_cycles: usize) {
    let tag = format!("lim-stop{for_cycles}");
    let r = reference();
    let w = r.values("rig.sensors.omega1");
    let k = nth_consecutive(&w, for_cycles, |x| x > 100.0);
    let dir = scratch(&tag);
    let inst = instance(&tag);
    let g = graph(
        &dir,
        "g.ron",
        &format!(
            "[(signal: \"rig.sensors.omega1\", max: 100.0, for_cycles: {for_cycles}, action: SafeStop)]"
        ),
    );
    let o = run_lockstep(&g, &dir, &inst, "1000");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let named = format!(
        "limit `rig.sensors.omega1` max 100 (SafeStop) tripped in cycle {k}: value {}",
        w[k]
    );
    assert!(err.contains(&named), "stderr names {named:?}: {err}");
    assert!(
        err.lines()
            .last()
            .unwrap()
            .starts_with("error: node `rig` failed"),
        "{err}"
    );
    assert_clean(&inst);

    // The trace is complete to the trip cycle; up to it the same as the reference's.
    let t = Trace::read(&dir.join("t.csv"));
    assert_eq!(t.rows.len(), k + 1, "rows 0..={k}");
    for c in t.signal_columns() {
        let name = &t.header[c];
        if name.starts_with("rig.applied") || name == "t1" {
            continue;
        }
        for j in 0..=k {
            assert_eq!(t.rows[j][c], r.rows[j][r.col(name)], "{name} in cycle {j}");
        }
    }
    // The trip cycle's row: the value beyond the limit, the applied outputs at zero, flagged.
    assert_eq!(t.values("rig.sensors.omega1")[k].to_bits(), w[k].to_bits());
    for c in ["rig.applied.u1", "rig.applied.u2", "rig.applied.i2_cmd"] {
        assert_eq!(t.values(c)[k], 0.0, "{c} in the trip cycle");
        assert_ne!(t.values(c)[k - 1], 0.0, "{c} was driven before");
    }
    assert_eq!(t.cycles_where("flags.limit"), vec![k as u64]);

    let s = summary(&dir.join("s.json"));
    let trips = s["trips"].as_array().unwrap();
    assert_eq!(trips.len(), 1, "{s}");
    assert_eq!(trips[0]["cycle"], k as u64);
    assert_eq!(trips[0]["action"], "SafeStop");
    assert_eq!(
        trips[0]["value"].as_f64().unwrap().to_bits(),
        w[k].to_bits()
    );
    let log = swap_log(&dir);
    assert_eq!(log.len(), 1, "{log:?}");
    assert_eq!(log[0]["type"], "limit");
    assert_eq!(log[0]["signal"], "rig.sensors.omega1");
    assert_eq!(log[0]["cycle"], k as u64);
    assert_eq!(log[0]["action"], "SafeStop");
}

#[test]
fn safe_stop_trips_at_the_first_cycle_beyond_the_max() {
    safe_stop(1);
}

#[test]
fn safe_stop_with_for_cycles_trips_at_the_fifth_consecutive_cycle() {
    safe_stop(5);
}

/// `Passive` on the load current: the load command is zero from the trip to the end, the
/// actuator goes on following the stimulus. Without the load the actuator speeds up toward
/// its no-load speed, past the rig's default overspeed limit (90 % of supply/Ke, a warning):
/// the graph replaces those defaults (`override: true`) with warnings at 700 rad/s, which
/// it does not reach.
#[test]
fn passive_holds_the_load_command_at_zero_and_the_actuator_goes_on() {
    let r = reference();
    let i2 = r.values("rig.applied.i2_cmd");
    let k = nth_consecutive(&i2, 1, |x| x.abs() > 0.5);
    let dir = scratch("lim-passive");
    let inst = instance("lim-passive");
    let g = graph(
        &dir,
        "g.ron",
        "[
        (signal: \"rig.applied.i2_cmd\", abs_max: 0.5, action: Passive),
        (signal: \"rig.sensors.omega1\", abs_max: 700.0, action: Warn, override: true),
        (signal: \"rig.sensors.omega2\", abs_max: 700.0, action: Warn, override: true),
    ]",
    );
    let o = run_lockstep(&g, &dir, &inst, "1000");
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "limit `rig.applied.i2_cmd` abs_max 0.5 (Passive) tripped in cycle {k}: value {}",
            i2[k]
        )),
        "{err}"
    );
    assert_clean(&inst);
    let t = Trace::read(&dir.join("t.csv"));
    assert_eq!(t.rows.len(), 1000);
    let got = t.values("rig.applied.i2_cmd");
    assert_eq!(
        got[k].to_bits(),
        i2[k].to_bits(),
        "the trip cycle's command"
    );
    assert!(
        got[k + 1..].iter().all(|&v| v == 0.0),
        "the load command is zero after the trip"
    );
    assert_ne!(
        r.values("emulator.cmd.i")[k + 1..]
            .iter()
            .filter(|v| **v != 0.0)
            .count(),
        0,
        "the emulator still commands a current"
    );
    let (u1, u) = (t.values("rig.applied.u1"), t.values("drive.out.u"));
    assert!(
        u1.iter().zip(&u).all(|(a, b)| a == b),
        "u1 follows the stimulus"
    );
    assert_eq!(t.cycles_where("flags.limit"), vec![k as u64]);
    let s = summary(&dir.join("s.json"));
    assert_eq!(s["ended"], "completed");
    assert_eq!(s["trips"][0]["action"], "Passive");
    assert_eq!(s["trips"][0]["cycle"], k as u64);
    let log = swap_log(&dir);
    assert_eq!(log.len(), 1, "{log:?}");
    assert_eq!(log[0]["action"], "Passive");
}

/// `Warn`: the run goes on to its end; the trip is in `hil status` while it runs, then on
/// stderr, in the summary and in the swap log.
#[test]
fn warn_is_reported_and_the_run_goes_on() {
    let w = reference().values("rig.sensors.omega1");
    let k = nth_consecutive(&w, 1, |x| x > 100.0);
    let dir = scratch("lim-warn");
    let inst = instance("lim-warn");
    let g = graph(
        &dir,
        "g.ron",
        "[(signal: \"rig.sensors.omega1\", max: 100.0, action: Warn)]",
    );
    let child = spawn(&[
        "run".into(),
        g.display().to_string(),
        "--mode".into(),
        "lockstep".into(),
        "--cycles".into(),
        "100000000".into(),
        "--instance".into(),
        inst.clone(),
        "--trace".into(),
        dir.join("t.csv").display().to_string(),
        "--summary-json".into(),
        dir.join("s.json").display().to_string(),
    ]);
    wait_running(&inst);
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let status = loop {
        let o = run(&["status", "--instance", &inst, "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let s: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
        if !s["trips"].as_array().unwrap().is_empty() {
            break s;
        }
        assert!(std::time::Instant::now() < until, "no trip in status: {s}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let first = &status["trips"][0];
    assert_eq!(first["signal"], "rig.sensors.omega1");
    assert_eq!(first["cycle"], k as u64);
    assert_eq!(first["action"], "Warn");
    let o = run(&["stop", "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "warning: node `rig`: limit `rig.sensors.omega1` max 100 (Warn) tripped in cycle {k}: value {}; the run goes on",
            w[k]
        )),
        "{err}"
    );
    assert_clean(&inst);
    let s = summary(&dir.join("s.json"));
    assert_eq!(s["ended"], "stopped");
    assert_eq!(s["trips"][0]["cycle"], k as u64);
    let out = stdout(&o);
    assert!(
        out.contains(&format!(
            "  limit `rig.sensors.omega1` max 100 (Warn) tripped in cycle {k}"
        )),
        "the summary lists the trip: {out}"
    );
    let log = swap_log(&dir);
    assert!(!log.is_empty());
    assert!(
        log.iter()
            .all(|e| e["type"] == "limit" && e["action"] == "Warn")
    );
    assert_eq!(log[0]["cycle"], k as u64);
    // A warning re-arms once the value is back within the bounds: every trip begins an
    // excursion beyond 100 rad/s.
    let t = Trace::read(&dir.join("t.csv"));
    let tw = t.values("rig.sensors.omega1");
    for c in t.cycles_where("flags.limit") {
        let c = c as usize;
        assert!(tw[c] > 100.0 && (c == 0 || tw[c - 1] <= 100.0), "cycle {c}");
    }
}

/// `(line, column)` of the first `needle` in `text` at or after `from`, 1-based.
fn position(text: &str, needle: &str, from: &str) -> (usize, usize) {
    let start = text.find(from).unwrap();
    let at = start + text[start..].find(needle).unwrap();
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().unwrap().chars().count() + 1;
    (line, col)
}

/// `hil check` of the quickstart with `limits`: exit 2, one error at `needle` (after
/// `from`) naming `says`.
fn check_fails(tag: &str, limits: &str, needle: &str, from: &str, says: &str) {
    let dir = scratch(tag);
    let g = graph(&dir, "g.ron", limits);
    let o = run(&["check", g.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let text = std::fs::read_to_string(&g).unwrap();
    let (l, c) = position(&text, needle, from);
    let at = format!("{}:{l}:{c}: ", g.display());
    assert!(err.contains(&at), "error at {at}: {err}");
    assert!(err.contains(says), "{says:?} in {err}");
}

#[test]
fn check_names_an_unknown_signal() {
    check_fails(
        "lim-unknown",
        "[(signal: \"rig.sensors.omega9\", max: 1.0)]",
        "\"rig.sensors.omega9\"",
        "limits:",
        "port `rig.sensors` has no signal `omega9`; its signals are `theta1`, `omega1`",
    );
    check_fails(
        "lim-nodriver",
        "[(signal: \"emulator.cmd.i\", max: 1.0)]",
        "\"emulator.cmd.i\"",
        "limits:",
        "no driver `emulator`",
    );
}

#[test]
fn check_refuses_min_at_or_above_max_and_bad_values() {
    check_fails(
        "lim-minmax",
        "[(signal: \"rig.sensors.omega1\", min: 50.0, max: 50.0)]",
        "min:",
        "limits:",
        "the lower bound 50 must be below the upper bound 50",
    );
    check_fails(
        "lim-cycles",
        "[(signal: \"rig.sensors.omega1\", max: 50.0, for_cycles: 0)]",
        "for_cycles:",
        "limits:",
        "`for_cycles` must be at least 1",
    );
    check_fails(
        "lim-nobound",
        "[(signal: \"rig.sensors.omega1\", action: Warn)]",
        "\"rig.sensors.omega1\"",
        "limits:",
        "has no bound",
    );
}

#[test]
fn check_refuses_loosening_a_default_unless_overridden() {
    check_fails(
        "lim-loose",
        "[(signal: \"rig.sensors.omega1\", max: 300.0), (signal: \"rig.sensors.i1\", abs_max: 6.0)]",
        "abs_max:",
        "\"rig.sensors.i1\"",
        "is looser than the default limit `rig.sensors.i1` abs_max 5",
    );
    // Tightening is fine, and so is loosening with `override: true`.
    let dir = scratch("lim-override");
    for limits in [
        "[(signal: \"rig.sensors.i1\", abs_max: 4.0)]",
        "[(signal: \"rig.sensors.i1\", abs_max: 6.0, override: true)]",
    ] {
        let g = graph(&dir, "g.ron", limits);
        let o = run(&["check", g.to_str().unwrap()]);
        assert!(o.status.success(), "{limits}: {}", stderr(&o));
    }
}

/// The PA228 driver runs the same monitor: a limit on the actuator's encoder count trips
/// when the test moves the fake counter past it; zero current, exit 1, the trip cycle's row
/// written with the count, the applied outputs at zero, flagged.
#[test]
fn the_pa228_driver_trips_the_same_limit() {
    let _rt = realtime_lock();
    let dir = scratch("lim-hw");
    let t = fake::Tree::under(&dir, "root");
    fake::hardware_example(&t, "12345");
    let inst = instance("lim-hw");
    let text = std::fs::read_to_string(root().join("graphs/hardware_example.ron")).unwrap();
    let text = text.replace("\"../", "\"@ROOT@/");
    let at = text.find("    record: (").unwrap();
    let text = format!(
        "{}    limits: [(signal: \"rig.sensors.count1\", max: 50.0, action: SafeStop)],\n{}",
        &text[..at],
        &text[at..]
    );
    let g = write_graph(&dir, "g.ron", &text);
    let trace = dir.join("t.csv");
    let mut child = spawn(&[
        "run".into(),
        g.display().to_string(),
        "--device-root".into(),
        t.root.display().to_string(),
        "--duration".into(),
        "30".into(),
        "--instance".into(),
        inst.clone(),
        "--trace".into(),
        trace.display().to_string(),
    ]);
    let zero = fake::zero_code(0.0);
    let driving = || t.int(fake::DAC0) != zero && t.value(fake::DAC0) != "12345";
    assert!(
        fake::wait_for(30.0, || driving() || child.try_wait().unwrap().is_some()) && driving(),
        "the run drives the DACs"
    );
    // As the other hardware faults: well into the run (not in its first cycles).
    std::thread::sleep(std::time::Duration::from_millis(300));
    t.poke(fake::COUNT0, "60\n");
    let ended = fake::wait_for(30.0, || child.try_wait().unwrap().is_some());
    if !ended {
        let _ = child.kill();
    }
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    eprintln!("{err}");
    assert!(ended, "the run ends by itself: {err}");
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("limit `rig.sensors.count1` max 50 (SafeStop) tripped in cycle "),
        "{err}"
    );
    assert!(
        err.contains(": value 60; every output went to the safe state"),
        "{err}"
    );
    assert_eq!(t.int(fake::DAC0), zero, "zero current");
    assert_eq!(t.int(fake::DAC1), zero, "zero current");
    assert_clean(&inst);
    let k: usize = err
        .split("(SafeStop) tripped in cycle ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    // The trace holds the trip cycle's row (realtime: the cycles ticked until the
    // supervisor took the failure follow it, without the stopped driver's values).
    let tr = Trace::read(&trace);
    let row = tr
        .values("cycle")
        .iter()
        .position(|&c| c == k as f64)
        .unwrap_or_else(|| panic!("no row of cycle {k}"));
    assert_eq!(tr.values("rig.sensors.count1")[row], 60.0);
    assert_eq!(tr.values("rig.applied.u1")[row], 0.0);
    assert!(
        tr.values("rig.applied.u1")[..row].iter().any(|&u| u > 0.0),
        "driven before"
    );
    assert_eq!(tr.cycles_where("flags.limit"), vec![k as u64]);
}

/// The in-process executor runs the same monitor: the same trips, the same exit code and a
/// byte-identical trace.
#[test]
fn in_process_trips_give_the_same_trace_as_the_processes() {
    let dir = scratch("lim-inproc");
    for (name, limits, code) in [
        (
            "stop",
            "[(signal: \"rig.sensors.omega1\", max: 100.0, for_cycles: 3)]",
            1,
        ),
        (
            "passive",
            "[(signal: \"rig.applied.i2_cmd\", abs_max: 0.5, action: Passive)]",
            0,
        ),
    ] {
        let g = graph(&dir, &format!("{name}.ron"), limits);
        let mut traces = Vec::new();
        let mut said = Vec::new();
        for extra in [None, Some("--in-process")] {
            let inst = instance("lim-inproc");
            let trace = dir.join(format!("{name}-{}.csv", extra.is_some()));
            let mut args: Vec<String> = [
                "run",
                g.to_str().unwrap(),
                "--mode",
                "lockstep",
                "--cycles",
                "400",
                "--instance",
                &inst,
                "--trace",
                trace.to_str().unwrap(),
            ]
            .map(String::from)
            .to_vec();
            args.extend(extra.map(String::from));
            let o = run_owned(&args);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(code), "{name} {extra:?}: {err}");
            assert_clean(&inst);
            said.push(
                err.lines()
                    .filter(|l| l.contains("tripped in cycle") && !l.starts_with("  "))
                    .map(String::from)
                    .collect::<Vec<_>>(),
            );
            traces.push(std::fs::read(&trace).unwrap());
        }
        assert!(
            traces[0] == traces[1],
            "{name}: the in-process trace differs"
        );
        assert_eq!(said[0], said[1], "{name}: the same trips said");
        assert!(!said[0].is_empty());
    }
}
