//! `hil run` on the wall clock: cycle accounting, deadlines, fallback and overrun policy.
//! These tests measure time, so they take a lock and run one at a time.

mod common;
use common::*;

/// A realtime run at 1 kHz for 10 s records 10 000 consecutive cycles, and the misses in
/// the summary equal the `flags.miss` column of the trace.
#[test]
fn realtime_10s_records_every_cycle_and_counts_misses() {
    let _rt = realtime_lock();
    let dir = scratch("rt10");
    let inst = instance("rt10");
    let trace = dir.join("rt.csv");
    let json = dir.join("summary.json");
    let o = run(&[
        "run",
        "graphs/quickstart.ron",
        "--duration",
        "10",
        "--rate-hz",
        "1000",
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&trace);
    assert_eq!(t.rows.len(), 10_000, "one row per cycle");
    let cycles: Vec<u64> = t.values("cycle").iter().map(|&c| c as u64).collect();
    assert!(
        cycles.iter().copied().eq(0..10_000),
        "cycles are consecutive from 0"
    );
    let s = summary(&json);
    assert_eq!(s["cycles"], 10_000);
    let flagged = t.cycles_where("flags.miss").len() as u64;
    assert_eq!(
        s["missed_cycles"].as_u64().unwrap(),
        flagged,
        "summary misses = trace flags"
    );
    let fallbacks = t.cycles_where("flags.fallback").len() as u64;
    assert_eq!(s["fallback_cycles"].as_u64().unwrap(), fallbacks);
    eprintln!(
        "10 s at 1 kHz: {flagged} missed cycles, latency {}",
        s["latency"]
    );
}

/// A realtime run at 1 kHz without misses gives the same signal columns as lockstep.
///
/// This VM stalls for 2–4 ms about once a second (host side; measured with a plain sleep
/// loop, see docs/benchmarks.md), so a 1 kHz run is rarely free of misses from end to end.
/// A late report alone changes nothing in the trace, but a fallback (the rig lacked a command
/// at its deadline) changes what the rig applies and so everything after it. The test
/// therefore compares every cycle before the first fallback in 1 s runs, repeated until one
/// has 500 such cycles (at most 25 runs), and requires at least 200.
#[test]
fn realtime_without_misses_equals_lockstep() {
    let _rt = realtime_lock();
    let dir = scratch("rtls");
    let lock = dir.join("lockstep.csv");
    let inst = instance("ls");
    let o = run_owned(&quickstart("lockstep", "duration", "1", &inst, &lock));
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = Trace::read(&lock);
    let mut best = 0;
    let mut firsts = Vec::new();
    for attempt in 0..25 {
        let inst = instance("rt");
        let trace = dir.join(format!("realtime{attempt}.csv"));
        let o = run_owned(&quickstart("realtime", "duration", "1", &inst, &trace));
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let rt = Trace::read(&trace);
        assert_eq!(rt.header, reference.header);
        assert_eq!(rt.rows.len(), reference.rows.len());
        let clean = rt
            .cycles_where("flags.miss")
            .first()
            .map_or(rt.rows.len(), |&c| c as usize);
        for c in reference.signal_columns() {
            for k in 0..clean {
                assert_eq!(
                    reference.rows[k][c], rt.rows[k][c],
                    "column {} differs at cycle {k} (first fallback at {clean})",
                    reference.header[c]
                );
            }
        }
        eprintln!("attempt {attempt}: first fallback at cycle {clean}");
        firsts.push(clean);
        best = best.max(clean);
        if clean >= 500 {
            break;
        }
    }
    eprintln!("realtime = lockstep on the first {best} of 1000 cycles (best of up to 25 runs)");
    assert!(
        best >= 200,
        "no run had 200 cycles before its first fallback (first fallbacks: {firsts:?})"
    );
}

fn late_graph(dir: &std::path::Path, policy: &str, late: &str) -> std::path::PathBuf {
    write_graph(
        dir,
        "late.ron",
        &format!(
            r#"
// 50 Hz, deadline 5 ms: the late node sleeps 7 ms (past the deadline, within the period).
// The supervisor collects a cycle's reports until a quarter period before the next tick
// (15 ms): the late report comes 8 ms before that, more than the 2–4 ms stalls this VM has
// about once a second, so a miss is judged before the next tick.
Graph(
    rate_hz: 50.0,
    deadline: 0.005,
    mode: Realtime,
    cycles: 300,
    overrun: (policy: {policy}, grace_cycles: 0),
    fallback: Zero,
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
        "late": Exec(
            program: "late_node",
            args: ["--late", "{late}", "--sleep-us", "7000"],
            inputs: {{"in": ["u"]}},
            outputs: {{"out": ["u"]}},
        ),
        "recorder": Recorder(path: "late.csv"),
    }},
    connections: [
        (from: "drive.out", to: "late.in"),
        (from: "late.out", to: "rig.u1"),
    ],
    record: (ports: ["rig.applied", "late.out"]),
)
"#
        ),
    )
}

/// A node that sleeps past the deadline on chosen cycles is caught on exactly those cycles,
/// and the driver applies the fallback (here: zero) on exactly those cycles.
///
/// A loaded 2-core machine can add a miss of its own; such a run is repeated (up to three
/// tries), but the chosen cycles must be caught in every run.
#[test]
fn late_node_is_caught_on_exactly_its_cycles() {
    let _rt = realtime_lock();
    let expected = vec![50, 120, 121, 250];
    let mut extra = Vec::new();
    for attempt in 0..3 {
        let dir = scratch("late");
        let graph = late_graph(&dir, "Warn", "50,120,121,250");
        let inst = instance("late");
        let json = dir.join("summary.json");
        let o = run_with_summary(&graph, &inst, &json);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let t = Trace::read(&dir.join("late.csv"));
        assert_eq!(t.rows.len(), 300);
        let missed = t.cycles_where("flags.miss");
        for c in &expected {
            assert!(
                missed.contains(c),
                "attempt {attempt}: late cycle {c} not caught: {missed:?}"
            );
        }
        if missed != expected {
            extra.push(missed);
            continue;
        }
        assert_eq!(
            t.cycles_where("flags.fallback"),
            expected,
            "fallback cycles"
        );
        assert_eq!(
            t.cycles_where("rig.applied.fallback"),
            expected,
            "the driver's own flag"
        );
        // Fallback Zero: the actuator got 0 V on exactly those cycles, 1 V elsewhere.
        let u = t.values("rig.applied.u1");
        for (k, u) in u.iter().enumerate() {
            let want = if expected.contains(&(k as u64)) {
                0.0
            } else {
                1.0
            };
            assert_eq!(*u, want, "applied u1 at cycle {k}");
        }
        let s = summary(&json);
        assert_eq!(
            s["misses"]["late"], 4,
            "misses counted for the late node: {}",
            s["misses"]
        );
        assert_eq!(
            s["misses"]["rig"], 0,
            "the rig fell back at its deadline: not late"
        );
        assert_eq!(s["missed_cycles"], 4);
        return;
    }
    panic!("every try had misses besides the chosen cycles: {extra:?}");
}

/// `StopAfter(N)` ends the run with exit 1 and a message naming the node.
#[test]
fn stop_after_n_misses_exits_1_naming_the_node() {
    let _rt = realtime_lock();
    let dir = scratch("stop");
    let graph = late_graph(&dir, "StopAfter(2)", "60,70,80");
    let inst = instance("stop");
    let json = dir.join("summary.json");
    let o = run_with_summary(&graph, &inst, &json);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("node `late` missed 2 deadlines") && err.contains("StopAfter(2)"),
        "{err}"
    );
    assert_clean(&inst);
    let s = summary(&json);
    assert_eq!(
        s["cycles"], 71,
        "stopped right after the second miss, at cycle 70"
    );
    let t = Trace::read(&dir.join("late.csv"));
    let missed = t.cycles_where("flags.miss");
    assert!(missed.contains(&60) && missed.contains(&70), "{missed:?}");
}

/// `hil bench --quick` runs hil, the raw iceoryx2 chain and the timer alone at 1 kHz and
/// writes the documented JSON (the figures are the machine's; only their sense is checked).
#[test]
fn bench_quick_reports_hil_the_raw_chain_and_the_timer() {
    let _rt = realtime_lock();
    let dir = scratch("bench");
    let json = dir.join("bench.json");
    let inst = instance("bench");
    let o = run(&[
        "bench",
        "graphs/quickstart.ron",
        "--quick",
        "--instance",
        &inst,
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("raw_iceoryx2") && out.contains("timer"),
        "{out}"
    );
    let b = summary(&json);
    let results = b["results"].as_array().expect("a results list");
    let kinds: Vec<&str> = results
        .iter()
        .map(|r| r["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["hil", "raw_iceoryx2", "timer"], "{b}");
    for r in results {
        assert_eq!(r["strategy"], "block", "{r}");
        assert_eq!(r["rate_hz"], 1000.0, "{r}");
        assert_eq!(r["cycles"], 500, "{r}");
        assert!(r["misses"].as_u64().is_some(), "{r}");
        let p = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
        assert!(
            0.0 < p("p50_us") && p("p50_us") <= p("p99_us") && p("p99_us") <= p("p999_us"),
            "{r}"
        );
        assert!(p("p999_us") <= p("max_us"), "{r}");
    }
    // The overhead is hil's latency over the raw chain's, at p50 and p99.
    let (hil, raw) = (&results[0], &results[1]);
    let ratio = hil["p50_us"].as_f64().unwrap() / raw["p50_us"].as_f64().unwrap();
    assert!(
        (hil["overhead_p50"].as_f64().unwrap() - ratio).abs() < 1e-9 * ratio,
        "{b}"
    );
    assert!(hil["overhead_p99"].as_f64().unwrap() > 0.0, "{b}");
    let lockstep = b["lockstep"].as_array().expect("lockstep throughput");
    assert!(
        lockstep
            .iter()
            .all(|l| l["cycles_per_s"].as_f64().unwrap() > 100.0),
        "{b}"
    );
    assert!(b["highest_rate"].is_object(), "{b}");
    assert_clean(&inst);
    // The raw chain's and the bench's instances are gone too.
    assert!(
        !std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter_map(|e| e.ok())
            .any(|e| e.file_name().to_string_lossy().contains(inst.as_str())),
        "iceoryx2 files of {inst} remain"
    );
}

/// `SafeStop` stops at the first miss with exit 1, naming the node and the cycle.
#[test]
fn safe_stop_stops_at_the_first_miss() {
    let _rt = realtime_lock();
    let dir = scratch("safe");
    let graph = late_graph(&dir, "SafeStop", "40");
    let inst = instance("safe");
    let json = dir.join("summary.json");
    let o = run_with_summary(&graph, &inst, &json);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("node `late` missed the deadline of cycle 40 (overrun policy SafeStop)"),
        "{err}"
    );
    assert_eq!(summary(&json)["cycles"], 41);
    assert_clean(&inst);
}
