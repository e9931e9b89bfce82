//! `hil run` on the wall clock: cycle accounting, deadlines, fallback and overrun policy.
//! They assert what holds however loaded the machine is (its figures are `hil bench`'s);
//! they take a lock and run one at a time, so that they do not load each other.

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
    let s = summary(&json);
    assert_eq!(s["cycles"], 10_000);
    let rows = rows_by_cycle(&t, &s);
    assert_eq!(rows.keys().next(), Some(&0), "cycles from 0");
    let flagged = t.cycles_where("flags.miss").len() as u64;
    assert_eq!(
        s["missed_cycles"].as_u64().unwrap(),
        flagged,
        "summary misses = trace flags"
    );
    let fallbacks = t.cycles_where("flags.fallback").len() as u64;
    assert_eq!(s["fallback_cycles"].as_u64().unwrap(), fallbacks);
}

/// A realtime run without misses gives the same signal columns as lockstep.
///
/// This VM stalls for a few ms about once a second (host side; the timer alone sees it, see
/// docs/benchmarks.md). A late report alone changes nothing in the trace, but a fallback (the
/// rig lacked a command at its deadline) or a skipped stall changes what the rig applies and
/// so everything after it. The test therefore runs the quickstart at 100 Hz (a 9.5 ms
/// deadline, far beyond such stalls) for 2 s and compares every cycle before the first
/// fallback or gap, in runs repeated until one has 100 such cycles (at most 10 runs).
#[test]
fn realtime_without_misses_equals_lockstep() {
    let _rt = realtime_lock();
    let dir = scratch("rtls");
    let lock = dir.join("lockstep.csv");
    let inst = instance("ls");
    let at_100hz = |mode: &str, inst: &str, trace: &std::path::Path| {
        let mut args = quickstart(mode, "duration", "2", inst, trace);
        args.extend(["--rate-hz".to_string(), "100".to_string()]);
        args
    };
    let o = run_owned(&at_100hz("lockstep", &inst, &lock));
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = Trace::read(&lock);
    let mut firsts = Vec::new();
    for attempt in 0..10 {
        let inst = instance("rt");
        let trace = dir.join(format!("realtime{attempt}.csv"));
        let o = run_owned(&at_100hz("realtime", &inst, &trace));
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let rt = Trace::read(&trace);
        assert_eq!(rt.header, reference.header);
        // The wall clock changes what the rig applies at a fallback, after a gap, and where
        // a node missed its deadline (its consumers may take a frame of another cycle).
        let (fb, cycle) = (rt.values("flags.fallback"), rt.values("cycle"));
        let miss = rt.values("flags.miss");
        let clean = (0..rt.rows.len())
            .find(|&i| fb[i] != 0.0 || miss[i] != 0.0 || cycle[i] != i as f64)
            .unwrap_or(rt.rows.len());
        // A value the recorder lost is NaN in its row (and the row flagged `flags.lost`):
        // not a value of the run, so not compared.
        let mut lost = 0;
        for c in reference.signal_columns() {
            for k in 0..clean {
                if rt.rows[k][c] == "NaN" {
                    lost += 1;
                    continue;
                }
                assert_eq!(
                    reference.rows[k][c], rt.rows[k][c],
                    "column {} differs at cycle {k} (first fallback at {clean})",
                    reference.header[c]
                );
            }
        }
        if lost > 0 {
            eprintln!("attempt {attempt}: {lost} values lost by the recorder, not compared");
        }
        eprintln!("attempt {attempt}: realtime = lockstep up to cycle {clean} of 200");
        firsts.push(clean);
        if clean >= 100 {
            return;
        }
    }
    panic!("no run had 100 cycles before its first fallback (first fallbacks: {firsts:?})");
}

/// A graph whose node `late` sleeps 50 ms in the cycles `late` (a list for `--late`), with
/// the overrun `policy`, run for `cycles` cycles.
///
/// 10 Hz, deadline 30 ms: the late node's report comes 20 ms after the deadline, and the
/// supervisor collects a cycle's reports until a quarter period before the next tick (75 ms),
/// 25 ms after it. A miss of its own would take a stall of 30 ms or more, a miss judged a
/// cycle late one of 25 ms: this VM's stalls are a few ms.
fn late_graph(dir: &std::path::Path, policy: &str, late: &str, cycles: u64) -> std::path::PathBuf {
    write_graph(
        dir,
        "late.ron",
        &format!(
            r#"
Graph(
    rate_hz: 10.0,
    deadline: 0.03,
    mode: Realtime,
    cycles: {cycles},
    overrun: (policy: {policy}, grace_cycles: 0),
    fallback: Zero,
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
        "late": Exec(
            program: "late_node",
            args: ["--late", "{late}", "--sleep-us", "50000"],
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
/// What must hold in every run: each chosen cycle is flagged missed and fallen back, with
/// zero applied; every cycle not flagged missed had its command; the summary counts what
/// the trace flags. That nothing else missed depends on the machine (a stall of 30 ms would
/// add a miss): the exact sets are checked in the first of up to three runs that had no
/// other miss.
#[test]
fn late_node_is_caught_on_exactly_its_cycles() {
    let _rt = realtime_lock();
    let expected = vec![5, 12, 13, 25];
    for attempt in 0..3 {
        let dir = scratch("late");
        let graph = late_graph(&dir, "Warn", "5,12,13,25", 30);
        let inst = instance("late");
        let json = dir.join("summary.json");
        let o = run_with_summary(&graph, &inst, &json);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let t = Trace::read(&dir.join("late.csv"));
        let s = summary(&json);
        let row = rows_by_cycle(&t, &s);
        let missed = t.cycles_where("flags.miss");
        let fallback = t.cycles_where("flags.fallback");
        let own = t.cycles_where("rig.applied.fallback");
        let u = t.values("rig.applied.u1");
        for c in &expected {
            let Some(&i) = row.get(c) else {
                // A stall of the machine skipped the cycle: nobody ran it.
                continue;
            };
            assert!(missed.contains(c), "late cycle {c} not caught: {missed:?}");
            // The rig falls back unless it was late itself (a stall of the machine) and
            // found the late command by the time it looked.
            if fallback.contains(c) {
                assert!(
                    own.contains(c),
                    "the driver's own flag in cycle {c}: {own:?}"
                );
                assert_eq!(u[i], 0.0, "Fallback Zero: 0 V applied in cycle {c}");
            }
        }
        for (&c, &i) in &row {
            if !missed.contains(&c) {
                assert_eq!(u[i], 1.0, "cycle {c} had its command");
                assert!(
                    !fallback.contains(&c),
                    "fallback without a miss in cycle {c}"
                );
            }
        }
        assert_eq!(s["missed_cycles"], missed.len() as u64, "summary = trace");
        let ran = expected.iter().filter(|c| row.contains_key(c)).count() as u64;
        assert!(
            s["misses"]["late"].as_u64().unwrap() >= ran,
            "{}",
            s["misses"]
        );
        if missed != expected || s["misses"]["rig"] != 0 {
            eprintln!("attempt {attempt}: the machine added misses: {missed:?}");
            continue;
        }
        assert_eq!(fallback, expected, "fallback cycles");
        assert_eq!(own, expected, "the driver's own flag");
        assert_eq!(
            s["misses"]["late"], 4,
            "misses counted for the late node: {}",
            s["misses"]
        );
        assert_eq!(
            s["misses"]["rig"], 0,
            "the rig fell back at its deadline: not late"
        );
        return;
    }
    eprintln!("every run had misses of the machine besides the chosen cycles");
}

/// `StopAfter(N)` ends the run with exit 1 and a message naming the node, right after the
/// cycle of its N-th miss.
#[test]
fn stop_after_n_misses_exits_1_naming_the_node() {
    let _rt = realtime_lock();
    let dir = scratch("stop");
    let graph = late_graph(&dir, "StopAfter(2)", "6,7,8", 100);
    let inst = instance("stop");
    let json = dir.join("summary.json");
    let o = run_with_summary(&graph, &inst, &json);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("missed 2 deadlines") && err.contains("StopAfter(2)"),
        "{err}"
    );
    assert_clean(&inst);
    let s = summary(&json);
    let t = Trace::read(&dir.join("late.csv"));
    let missed = t.cycles_where("flags.miss");
    let cycles = s["cycles"].as_u64().unwrap();
    // A cycle whose report is still out when the collection ends is judged with the next
    // cycle's reports: the stop comes in the cycle of the miss or in the one after it.
    let last = *missed.last().expect("misses flagged");
    assert!(
        cycles == last + 1 || cycles == last + 2,
        "stopped right after a miss: {missed:?}, {cycles} cycles"
    );
    if err.contains("node `late` missed 2 deadlines") && missed.starts_with(&[6, 7]) {
        assert!(
            cycles == 8 || cycles == 9,
            "stopped right after the second miss, at cycle 7: {cycles} cycles"
        );
    } else {
        // The machine made a node miss besides the chosen cycles: the stop came at that
        // node's second miss.
        eprintln!("the machine added misses: {missed:?}; {err}");
        assert!(
            cycles <= 9,
            "the late node's second miss (cycle 7) stops it at the latest"
        );
    }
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
    assert_eq!(kinds, ["hil", "hil", "raw_iceoryx2", "timer"], "{b}");
    let pacings: Vec<&str> = results
        .iter()
        .map(|r| r["pacing"].as_str().unwrap())
        .collect();
    assert_eq!(
        pacings,
        ["realtime", "driver-clocked", "realtime", "timer"],
        "{b}"
    );
    assert!(out.contains("driver-clocked"), "the pacing column: {out}");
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
    // The overhead is hil's latency over the raw chain's, at p50 and p99, for each pacing.
    let raw = &results[2];
    for hil in &results[..2] {
        let ratio = hil["p50_us"].as_f64().unwrap() / raw["p50_us"].as_f64().unwrap();
        assert!(
            (hil["overhead_p50"].as_f64().unwrap() - ratio).abs() < 1e-9 * ratio,
            "{b}"
        );
        assert!(hil["overhead_p99"].as_f64().unwrap() > 0.0, "{b}");
    }
    let lockstep = b["lockstep"].as_array().expect("lockstep throughput");
    assert!(
        lockstep
            .iter()
            .all(|l| l["cycles_per_s"].as_f64().unwrap() > 100.0),
        "{b}"
    );
    // hil's lockstep rate as a ratio to the raw chain's, measured in turns with it.
    let (hil, raw) = (&lockstep[0], &lockstep[1]);
    assert_eq!(
        (&hil["kind"], &raw["kind"]),
        (&"hil".into(), &"raw_iceoryx2".into())
    );
    let ratio = hil["cycles_per_s"].as_f64().unwrap() / raw["cycles_per_s"].as_f64().unwrap();
    assert!(
        (hil["of_raw"].as_f64().unwrap() - ratio).abs() < 1e-9 * ratio,
        "{b}"
    );
    let highest = b["highest_rate"].as_object().expect("highest rates");
    assert!(
        highest.contains_key("block/realtime") && highest.contains_key("block/driver-clocked"),
        "{b}"
    );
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

/// `hil bench --node-cpus driver=0,model=1` pins hil's driver and model and the raw chain's
/// driver and hop to those CPUs, and says so: every such process seen while it ran was
/// allowed only its CPU.
#[test]
fn bench_pins_single_nodes_and_their_raw_chain_counterparts() {
    let _rt = realtime_lock();
    let dir = scratch("bench-cpus");
    let json = dir.join("bench.json");
    let inst = instance("bench-cpus");
    let args: Vec<String> = [
        "bench",
        "--rate",
        "1000",
        "--wait",
        "block",
        "--cycles",
        "1500",
        "--pacing",
        "driver-clocked",
        "--node-cpus",
        "driver=0,model=1",
        "--instance",
        &inst,
        "--json",
        json.to_str().unwrap(),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let mut child = spawn(&args);
    // Each process seen, by its role (`driver`, `model` or the raw chain's `hop1`), with
    // the CPUs it may run on.
    let mut seen: Vec<(String, String)> = Vec::new();
    while child.try_wait().unwrap().is_none() {
        for e in std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()) {
            let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            let cmd: Vec<String> = cmd
                .split(|&b| b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            if !cmd.iter().any(|a| a.starts_with(inst.as_str())) {
                continue;
            }
            let roles = ["driver", "model", "hop1"];
            let Some(role) = cmd.iter().find(|a| roles.contains(&a.as_str())).cloned() else {
                continue;
            };
            let status = std::fs::read_to_string(e.path().join("status")).unwrap_or_default();
            if let Some(cpus) = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            {
                seen.push((role, cpus.trim().to_string()));
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let b = summary(&json);
    let setup = b["realtime"].as_str().unwrap();
    assert!(
        setup.contains("`driver` on CPUs [0]") && setup.contains("`model` on CPUs [1]"),
        "{setup}"
    );
    for role in ["driver", "model", "hop1"] {
        assert!(
            seen.iter().any(|(r, _)| r == role),
            "no {role} seen: {seen:?}"
        );
    }
    for (role, cpus) in &seen {
        let want = if role == "driver" { "0" } else { "1" };
        // A process is pinned as it starts: seen before that, it may still have them all.
        assert!(
            cpus == want || cpus.contains('-') || cpus.contains(','),
            "{role} on {cpus}"
        );
    }
    assert!(
        seen.iter().any(|(r, c)| r == "driver" && c == "0")
            && seen.iter().any(|(r, c)| r == "model" && c == "1")
            && seen.iter().any(|(r, c)| r == "hop1" && c == "1"),
        "{seen:?}"
    );
    assert_clean(&inst);
}

/// `SafeStop` stops at the first miss with exit 1, naming the node and the cycle.
#[test]
fn safe_stop_stops_at_the_first_miss() {
    let _rt = realtime_lock();
    let dir = scratch("safe");
    let graph = late_graph(&dir, "SafeStop", "4", 100);
    let inst = instance("safe");
    let json = dir.join("summary.json");
    let o = run_with_summary(&graph, &inst, &json);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert_clean(&inst);
    let cycles = summary(&json)["cycles"].as_u64().unwrap();
    // A cycle whose report is still out when the collection ends (a quarter period before
    // the next tick) is judged with the next cycle's reports: the run stops in the cycle of
    // the miss, or in the one ticked while the late report was awaited.
    let stopped_after = |at: u64| cycles == at + 1 || cycles == at + 2;
    if err.contains("node `late` missed the deadline of cycle 4 (overrun policy SafeStop)") {
        assert!(
            stopped_after(4),
            "stopped in the cycle of the miss: {cycles} cycles"
        );
    } else {
        // The machine made a node miss before the chosen cycle: that miss stopped it.
        let at: u64 = err
            .split("missed the deadline of cycle ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no miss named: {err}"));
        assert!(err.contains("(overrun policy SafeStop)"), "{err}");
        assert!(
            at < 4,
            "the chosen miss at cycle 4 stops it at the latest: {err}"
        );
        assert!(
            stopped_after(at),
            "stopped in the cycle of the miss: {cycles} cycles"
        );
    }
}
