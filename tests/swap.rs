//! Hot swap, the control plane and crash restart, with real processes over real shared
//! memory: `hil swap` switches a load model at the cycle it announces, the swap log replays
//! byte for byte, a killed emulator comes back as a new generation, failed swaps leave the
//! running generation untouched, and `hil status`/`hil stop`/`hil list` see one instance
//! and never the other.

mod common;
use common::*;
use hil_runtime::frame::Frame;
use hil_runtime::probe::Probe;
use serde_json::Value;
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

/// `hil swap NODE --spec SPEC --json` on `inst`; returns (generation, warmup_start, K).
fn swap(inst: &str, node: &str, spec: &str, warmup: &str) -> (u64, u64, u64) {
    let o = run(&[
        "swap",
        node,
        "--spec",
        spec,
        "--instance",
        inst,
        "--warmup",
        warmup,
        "--json",
    ]);
    assert!(
        o.status.success(),
        "swap of {node} to {spec} failed: {}",
        stderr(&o)
    );
    let v: Value = serde_json::from_str(stdout(&o).trim()).expect("swap prints JSON");
    (
        v["generation"].as_u64().unwrap(),
        v["warmup_start"].as_u64().unwrap(),
        v["cycle"].as_u64().unwrap(),
    )
}

/// Cycles where column `col` changes value, with the new value.
fn changes(t: &Trace, col: &str) -> Vec<(u64, f64)> {
    spans(t, col).into_iter().map(|(_, k, v)| (k, v)).collect()
}

/// Each change of column `col`: the cycle of the last row before it that holds a value,
/// the cycle of the first row with the new value, and the value. Rows the recorder lost
/// (NaN) hold no value and are passed over.
fn spans(t: &Trace, col: &str) -> Vec<(u64, u64, f64)> {
    let v = t.values(col);
    let k = t.values("cycle");
    let mut out = Vec::new();
    let mut last: Option<usize> = None;
    for i in 0..v.len() {
        if v[i].is_nan() {
            continue;
        }
        if let Some(p) = last
            && v[i] != v[p]
        {
            out.push((k[p] as u64, k[i] as u64, v[i]));
        }
        last = Some(i);
    }
    out
}

/// Each announced switch `(K, generation)` is in the realtime trace `t` at K: the rows
/// before K hold the old generation, those from K on the new one. Where a stall skipped
/// cycles around K (or the recorder lost the rows), the first row with the new generation
/// comes later than K, the last row with the old one earlier.
fn assert_switched_at(t: &Trace, announced: &[(u64, f64)]) {
    let seen = spans(t, "gen.emulator");
    assert_eq!(
        seen.len(),
        announced.len(),
        "{seen:?} against {announced:?}"
    );
    for (&(before, at, g), &(k, want)) in seen.iter().zip(announced) {
        assert_eq!(g, want, "generation of the switch at {k}");
        assert!(
            before < k && k <= at,
            "switch announced at {k}: last row of the old generation {before}, first of the new {at}"
        );
    }
}

fn lockstep_quickstart(inst: &str, trace: &Path, cycles: &str) -> Child {
    spawn(&quickstart("lockstep", "cycles", cycles, inst, trace))
}

#[test]
fn lockstep_swaps_switch_at_their_cycle_and_replay_byte_identical() {
    let dir = scratch("swap-lock");
    let inst = instance("swap-lock");
    let trace = dir.join("run.csv");
    let child = lockstep_quickstart(&inst, &trace, "100000000");
    wait_running(&inst);
    let mut switches = Vec::new();
    for (n, spec) in ["parker_rotor", "fan", "parker_rotor", "fan", "parker_rotor"]
        .iter()
        .enumerate()
    {
        let (g, w, k) = swap(&inst, "emulator", &format!("loads/{spec}.ron"), "50");
        assert_eq!(g, n as u64 + 2, "generations rise by one");
        assert_eq!(k, w + 50, "lockstep: K = warm-up start + warm-up");
        switches.push((k, g as f64));
    }
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ended: stopped"), "{}", stdout(&o));
    assert_clean(&inst);
    let t = Trace::read(&trace);
    assert_eq!(
        changes(&t, "gen.emulator"),
        switches,
        "gen.emulator rises at exactly the K each swap printed"
    );
    let log = std::fs::read_to_string(dir.join("run.csv.swaps.jsonl")).unwrap();
    // The log holds the swaps (and any limit trips of the run, which a replay skips).
    let swaps = log
        .lines()
        .filter(|l| l.contains("\"type\":\"swap\""))
        .count();
    assert_eq!(swaps, 5, "{log}");

    // The replay of the log: byte-identical.
    let replay = dir.join("replay.csv");
    let inst2 = instance("swap-replay");
    let rows = t.rows.len().to_string();
    let mut args = quickstart("lockstep", "cycles", &rows, &inst2, &replay);
    args.extend([
        "--swaps".to_string(),
        dir.join("run.csv.swaps.jsonl").display().to_string(),
    ]);
    let o = run_owned(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst2);
    assert!(
        std::fs::read(&trace).unwrap() == std::fs::read(&replay).unwrap(),
        "the replay differs from the run"
    );
}

/// `hil swap NODE --spec SPEC --warmup N --json` on `inst`, tried again (up to 5 times)
/// where the machine made the new process miss its warm-up: such a refusal must leave the
/// running generation as it was. Returns what [`swap`] returns.
fn swap_on_the_wall_clock(
    inst: &str,
    node_name: &str,
    spec: &str,
    warmup: &str,
) -> (u64, u64, u64) {
    for _ in 0..10 {
        let before = node(&status(inst), node_name)["generation"].clone();
        let o = run(&[
            "swap",
            node_name,
            "--spec",
            spec,
            "--instance",
            inst,
            "--warmup",
            warmup,
            "--json",
        ]);
        if o.status.success() {
            let v: Value = serde_json::from_str(stdout(&o).trim()).expect("swap prints JSON");
            return (
                v["generation"].as_u64().unwrap(),
                v["warmup_start"].as_u64().unwrap(),
                v["cycle"].as_u64().unwrap(),
            );
        }
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        // Refused for the warm-up's misses: one missed deadline, or (a busy machine) no
        // clean warm-up in the time the supervisor allows, or a new process that fell so
        // far behind in shadow that the frames of a cycle it had to compute were gone.
        let err = stderr(&o);
        assert!(
            err.contains("missed its deadline")
                || err.contains("no clean warm-up")
                || err.contains("fell behind in shadow"),
            "{err}"
        );
        assert_eq!(
            node(&status(inst), node_name)["generation"],
            before,
            "a refused swap leaves the running generation"
        );
        eprintln!("swap to {spec} refused for warm-up misses; trying again");
    }
    panic!("10 swaps to {spec} in a row refused for warm-up misses");
}

/// Ten swaps on the quickstart at 1 kHz on the wall clock, each with a warm-up of `warmup`
/// cycles: the switches (K, generation), the seconds from command to reply, the trace and
/// the summary.
fn ten_swaps_at_1khz(
    tag: &str,
    warmup: &str,
    pacing: &str,
) -> (Vec<(u64, f64)>, Vec<f64>, Trace, Value) {
    let dir = scratch(tag);
    let inst = instance(tag);
    let trace = dir.join("run.csv");
    let json = dir.join("summary.json");
    let mut args = quickstart(pacing, "duration", "600", &inst, &trace);
    args.extend(["--summary-json".to_string(), json.display().to_string()]);
    let child = spawn(&args);
    wait_running(&inst);
    let mut switches = Vec::new();
    let mut seconds = Vec::new();
    for n in 0..10 {
        let spec = if n % 2 == 0 { "parker_rotor" } else { "fan" };
        let t0 = Instant::now();
        let (g, _, k) =
            swap_on_the_wall_clock(&inst, "emulator", &format!("loads/{spec}.ron"), warmup);
        seconds.push(t0.elapsed().as_secs_f64());
        switches.push((k, g as f64));
    }
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    (switches, seconds, Trace::read(&trace), summary(&json))
}

/// At 1 kHz on the wall clock every swap switches at the cycle it announced, and the trace
/// holds every cycle; a warm-up of 20 cycles, so that a busy machine lets one through now
/// and then. (How clean the switch windows are is a measurement, with the default-like
/// warm-up of 100:
/// `measure_swaps_at_1khz`.)
#[test]
fn realtime_1khz_swaps_switch_at_their_cycle() {
    let _rt = realtime_lock();
    let (switches, _, t, s) = ten_swaps_at_1khz("swap-rt", "20", "realtime");
    assert_switched_at(&t, &switches);
    rows_by_cycle(&t, &s);
    assert_swap_costs(&s, &switches);
}

/// The same driver-clocked: the rig's own clock ticks the cycles with the generations the
/// supervisor announced, so each swap still switches at its cycle.
#[test]
fn driver_clocked_1khz_swaps_switch_at_their_cycle() {
    let _rt = realtime_lock();
    let (switches, _, t, s) = ten_swaps_at_1khz("swap-dc", "20", "driver-clocked");
    assert_eq!(s["mode"], "driver-clocked");
    assert_switched_at(&t, &switches);
    rows_by_cycle(&t, &s);
    assert_swap_costs(&s, &switches);
}

/// The environment variable `var` of process `pid` (None when it has none or is gone).
fn env_of(pid: u32, var: &str) -> Option<String> {
    let env = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    let prefix = format!("{var}=");
    env.split(|&b| b == 0)
        .find_map(|v| v.strip_prefix(prefix.as_bytes()))
        .map(|v| String::from_utf8_lossy(v).into_owned())
}

/// A realtime swap starts no process and ends none: the standby process started with the
/// run becomes the new generation, and the generation it replaced stands by for the next
/// swap, so that the run's processes stay the same through any number of swaps (and the
/// replaced one comes back as a later generation).
#[test]
fn realtime_swaps_start_no_process_and_end_none() {
    let _rt = realtime_lock();
    let dir = scratch("swap-standby");
    let inst = instance("swap-standby");
    let child = spawn(&quickstart(
        "realtime",
        "duration",
        "600",
        &inst,
        &dir.join("run.csv"),
    ));
    wait_running(&inst);
    let mut before = processes_of(&inst);
    before.sort();
    // Four nodes and the standby processes of the two that compute.
    assert_eq!(before.len(), 6, "{before:?}");
    let standby: Vec<u32> = before
        .iter()
        .copied()
        .filter(|&p| {
            env_of(p, "HIL_STANDBY").is_some()
                && env_of(p, "HIL_NODE").as_deref() == Some("emulator")
        })
        .collect();
    assert_eq!(standby.len(), 1, "{before:?}");
    let first = node(&status(&inst), "emulator")["pid"].as_u64().unwrap() as u32;
    let mut pids = Vec::new();
    for n in 0..4 {
        let spec = if n % 2 == 0 { "parker_rotor" } else { "fan" };
        let (g, _, _) =
            swap_on_the_wall_clock(&inst, "emulator", &format!("loads/{spec}.ron"), "20");
        let s = wait_for(
            "the swapped generation in the status",
            Duration::from_secs(30),
            || {
                let s = status(&inst);
                (node(&s, "emulator")["generation"].as_u64() == Some(g)).then_some(s)
            },
        );
        pids.push(node(&s, "emulator")["pid"].as_u64().unwrap() as u32);
        let mut now = processes_of(&inst);
        now.sort();
        assert_eq!(now, before, "after swap {}", n + 1);
    }
    // The standby, the first process, and so on in turn.
    assert_eq!(pids, [standby[0], first, standby[0], first]);
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

/// The summary's cost of each swap: one per switch, at its K, its phases in order with
/// times that add up, the phases up to the replaced generation's stop always there, and no
/// more bad cycles in them than the run had.
fn assert_swap_costs(s: &Value, switches: &[(u64, f64)]) {
    const PHASES: [&str; 8] = [
        "spawn", "exec", "attach", "build", "warm-up", "overlap", "stop", "after",
    ];
    let costs = s["swaps"]
        .as_array()
        .expect("the summary has the swaps' costs");
    assert_eq!(costs.len(), switches.len(), "{s}");
    let (mut missed, mut fallback) = (0, 0);
    for (c, (k, g)) in costs.iter().zip(switches) {
        assert_eq!(c["cycle"].as_u64(), Some(*k), "{c}");
        assert_eq!(c["generation"].as_f64(), Some(*g), "{c}");
        let phases = c["phases"].as_array().unwrap();
        let names: Vec<&str> = phases.iter().map(|p| p["name"].as_str().unwrap()).collect();
        assert_eq!(names[..6], PHASES[..6], "{c}");
        assert!(PHASES.starts_with(&names), "{c}");
        for p in phases {
            assert!(p["seconds"].as_f64().unwrap() >= 0.0, "{c}");
            missed += p["missed"].as_u64().unwrap();
            fallback += p["fallback"].as_u64().unwrap();
        }
    }
    assert!(missed <= s["missed_cycles"].as_u64().unwrap(), "{s}");
    assert!(fallback <= s["fallback_cycles"].as_u64().unwrap(), "{s}");
}

/// Measurement: ten swaps at 1 kHz, command to reply (p50, max) and how many switch windows
/// (K±5) went without a miss or a fallback. docs/benchmarks.md cites it:
/// `cargo test --release --test swap measure_swaps_at_1khz -- --ignored --nocapture`.
#[test]
#[ignore = "measurement: prints figures of the machine"]
fn measure_swaps_at_1khz() {
    let _rt = realtime_lock();
    let (switches, mut seconds, t, s) = ten_swaps_at_1khz("swap-rt-m", "100", "realtime");
    let row = rows_by_cycle(&t, &s);
    let (miss, fb) = (t.values("flags.miss"), t.values("flags.fallback"));
    let clean = switches
        .iter()
        .filter(|(k, _)| {
            (k - 5..=k + 5).all(|c| row.get(&c).is_some_and(|&i| miss[i] == 0.0 && fb[i] == 0.0))
        })
        .count();
    seconds.sort_by(f64::total_cmp);
    println!(
        "10 swaps at 1 kHz: command to switch p50 {:.3} s, max {:.3} s; {clean} of 10 switch windows (K±5) clean; {} missed cycles in {} rows",
        seconds[5],
        seconds[9],
        s["missed_cycles"],
        t.rows.len()
    );
}

/// Measurement: what swaps cost the rig at 1 kHz, in rotation. Three pairs of 30 s
/// quickstart runs, one without swaps and one with 15 (every 2 s, between the fan and the
/// Parker rotor, warm-up 100), alternating; per pair the missed and fallback cycles and
/// what each swap added, then per phase (the summary's `swaps`) the median time and the
/// missed and fallback cycles per swap. docs/benchmarks.md cites it:
/// `cargo test --release --test swap measure_swap_cost_at_1khz -- --ignored --nocapture`.
#[test]
#[ignore = "measurement: prints figures of the machine"]
fn measure_swap_cost_at_1khz() {
    let _rt = realtime_lock();
    let one = |tag: &str, swaps: usize| -> Value {
        let dir = scratch(tag);
        let inst = instance(tag);
        let json = dir.join("summary.json");
        let mut args = quickstart("realtime", "duration", "30", &inst, &dir.join("run.csv"));
        args.extend(["--summary-json".to_string(), json.display().to_string()]);
        let child = spawn(&args);
        wait_running(&inst);
        let t0 = Instant::now();
        for n in 0..swaps {
            let spec = if n % 2 == 0 { "parker_rotor" } else { "fan" };
            swap_on_the_wall_clock(&inst, "emulator", &format!("loads/{spec}.ron"), "100");
            // The next swap 2 s after the first's start: pacing, not synchronisation.
            let next = Duration::from_secs(2 * (n as u64 + 1));
            std::thread::sleep(next.saturating_sub(t0.elapsed()));
        }
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        summary(&json)
    };
    let count = |s: &Value, k: &str| s[k].as_f64().unwrap();
    let mut added = Vec::new();
    let mut with_swaps = Vec::new();
    for pair in 0..3 {
        let without = one(&format!("swap-cost-0-{pair}"), 0);
        let with = one(&format!("swap-cost-15-{pair}"), 15);
        let n = with["swaps"].as_array().map_or(0, |a| a.len()) as f64;
        let per = |k: &str| (count(&with, k) - count(&without, k)) / n.max(1.0);
        println!(
            "pair {}: without swaps {} missed, {} fallback; with {n} swaps {} missed, {} fallback: {:+.2} missed and {:+.2} fallback cycles per swap",
            pair + 1,
            without["missed_cycles"],
            without["fallback_cycles"],
            with["missed_cycles"],
            with["fallback_cycles"],
            per("missed_cycles"),
            per("fallback_cycles"),
        );
        added.push((per("missed_cycles"), per("fallback_cycles")));
        with_swaps.push(with);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    println!(
        "median over the pairs: {:+.2} missed, {:+.2} fallback cycles per swap",
        median(added.iter().map(|a| a.0).collect()),
        median(added.iter().map(|a| a.1).collect()),
    );
    let costs: Vec<&Value> = with_swaps
        .iter()
        .flat_map(|s| s["swaps"].as_array().unwrap())
        .collect();
    println!(
        "phase     median ms   missed/swap   fallback/swap   ({} swaps)",
        costs.len()
    );
    for name in [
        "spawn", "exec", "attach", "build", "warm-up", "overlap", "stop", "after",
    ] {
        let ps: Vec<&Value> = costs
            .iter()
            .flat_map(|c| c["phases"].as_array().unwrap())
            .filter(|p| p["name"] == name)
            .collect();
        let n = costs.len().max(1) as f64;
        let sum = |k: &str| ps.iter().map(|p| p[k].as_f64().unwrap()).sum::<f64>();
        let ms = median(
            ps.iter()
                .map(|p| p["seconds"].as_f64().unwrap() * 1e3)
                .collect(),
        );
        println!(
            "{name:<9} {ms:>9.2}   {:>11.2}   {:>13.2}",
            sum("missed") / n,
            sum("fallback") / n
        );
    }
}

/// A graph that holds its deadlines at 100 Hz with margin: the fan emulated by model
/// following with a 10 Hz observer.
const SLOW: &str = r#"Graph(
    rate_hz: 100.0,
    mode: Realtime,
    duration: 600.0,
    overrun: (policy: Warn, grace_cycles: 20),
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Sine(amplitude: 1.0, freq_hz: 0.5, offset: 0.5)),
        "emulator": LoadModel(
            rig: "@ROOT@/params/rig_emulated_load.ron",
            load: "@ROOT@/loads/fan.ron",
            law: ModelFollowing(estimator: Observer(bandwidth_hz: 10.0), bandwidth_hz: 10.0),
        ),
        "recorder": Recorder(path: "run.csv"),
    },
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["drive.out", "rig.sensors", "rig.applied", "emulator.cmd"]),
)"#;

/// Replays in lockstep, from its swap log, a realtime run of `graph` that wrote `run.csv`
/// and the summary `json` in `dir`, and compares: the generations on every cycle, every
/// signal on every cycle up to the first one where the wall clock changed what the rig
/// applied (a fallback, a missed deadline — a consumer may take a frame of another cycle —
/// or the row after a gap). Returns that first cycle (`u64::MAX`: none) and the switches.
fn compare_with_replay(dir: &Path, graph: &Path, json: &Path) -> (u64, Vec<(u64, f64)>) {
    let t = Trace::read(&dir.join("run.csv"));
    let row = rows_by_cycle(&t, &summary(json));
    let switches = changes(&t, "gen.emulator");
    // Replay in lockstep, as many cycles as the run had.
    let last = *row.keys().last().unwrap();
    let replay = dir.join("replay.csv");
    let inst2 = instance("swap-replay");
    let o = run(&[
        "run",
        graph.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--cycles",
        &(last + 1).to_string(),
        "--trace",
        replay.to_str().unwrap(),
        "--swaps",
        dir.join("run.csv.swaps.jsonl").to_str().unwrap(),
        "--instance",
        &inst2,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst2);
    let r = Trace::read(&replay);
    assert_eq!(r.header, t.header);
    assert_eq!(r.rows.len() as u64, last + 1);
    let (fb, miss) = (t.values("flags.fallback"), t.values("flags.miss"));
    let cycles = t.values("cycle");
    let first_changed = (0..t.rows.len())
        .find(|&i| fb[i] != 0.0 || miss[i] != 0.0 || (i > 0 && cycles[i] != cycles[i - 1] + 1.0))
        .map_or(u64::MAX, |i| cycles[i] as u64);
    let gens: Vec<usize> = (0..t.header.len())
        .filter(|&i| t.header[i].starts_with("gen."))
        .collect();
    let signals = t.signal_columns();
    for (&k, &i) in &row {
        let (a, b) = (&t.rows[i], &r.rows[k as usize]);
        // A row the recorder lost (NaN) holds no generation to compare.
        for &c in gens.iter().filter(|&&c| a[c] != "NaN") {
            assert_eq!(a[c], b[c], "column {} of cycle {k}", t.header[c]);
        }
        if k < first_changed {
            // A value the recorder lost (NaN) is not a value of the run.
            for &c in signals.iter().filter(|&&c| a[c] != "NaN") {
                assert_eq!(a[c], b[c], "column {} of cycle {k}", t.header[c]);
            }
        }
    }
    (first_changed, switches)
}

/// Starts `graph` on the wall clock under a new instance that writes its summary to `json`.
fn spawn_realtime(graph: &Path, json: &Path) -> (String, std::process::Child) {
    let inst = instance("swap-100");
    let child = spawn_run(graph, &inst, json);
    wait_running(&inst);
    (inst, child)
}

/// Five swaps at 100 Hz on the wall clock, replayed from their log in lockstep: the
/// generations are the same on every cycle, and every signal is the same on every cycle up
/// to the first one where the wall clock changed what the rig applied (a fallback or a
/// skipped stall; the trace says where). A run whose first such cycle comes before the last
/// switch is tried again (up to 3 times), so that the comparison covers the switches.
#[test]
fn realtime_100hz_swaps_give_the_lockstep_replay_signals() {
    swaps_at_100hz_give_the_lockstep_replay_signals("Realtime");
}

/// The same driver-clocked.
#[test]
fn driver_clocked_100hz_swaps_give_the_lockstep_replay_signals() {
    swaps_at_100hz_give_the_lockstep_replay_signals("DriverClocked");
}

fn swaps_at_100hz_give_the_lockstep_replay_signals(pacing: &str) {
    let _rt = realtime_lock();
    for attempt in 0..3 {
        let dir = scratch("swap-100");
        let text = SLOW.replace("mode: Realtime", &format!("mode: {pacing}"));
        let graph = write_graph(&dir, "slow.ron", &text);
        let json = dir.join("summary.json");
        let (inst, child) = spawn_realtime(&graph, &json);
        for n in 0..5 {
            let spec = if n % 2 == 0 { "parker_rotor" } else { "fan" };
            swap_on_the_wall_clock(&inst, "emulator", &format!("loads/{spec}.ron"), "20");
        }
        let o = stop(&inst, child);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let (first_changed, switches) = compare_with_replay(&dir, &graph, &json);
        assert_eq!(switches.len(), 5);
        let last_switch = switches.last().unwrap().0;
        eprintln!(
            "attempt {attempt}: signals equal to the replay up to cycle {first_changed}, last switch at {last_switch}"
        );
        if first_changed > last_switch {
            return;
        }
    }
    eprintln!("every run had a fallback before its last switch: compared up to it only");
}

/// A swap's new process that falls behind in shadow (a 50 ms stall injected into its first
/// cycle: five cycles at 100 Hz) starts its history again after the gap, the swap log names
/// where, and the lockstep replay gives the run's signals on every cycle after the switch
/// too. (Were the process to go on with the state of the cycles before the gap, the replay,
/// which runs every cycle from the logged start, would differ from the switch on.)
#[test]
fn a_shadow_that_fell_behind_is_replayed_exactly() {
    let _rt = realtime_lock();
    // The stall strikes the swap's new process whatever generation it gets (an earlier
    // attempt may have been refused).
    let faults: Vec<String> = (2..=6)
        .map(|g| format!("(node: \"emulator\", cycle: 0, generation: {g}, fault: Sleep(0.05))"))
        .collect();
    let src = SLOW.replace(
        "    overrun:",
        &format!("    faults: [{}],\n    overrun:", faults.join(", ")),
    );
    for attempt in 0..3 {
        let dir = scratch("swap-gap");
        let graph = write_graph(&dir, "gap.ron", &src);
        let json = dir.join("summary.json");
        let (inst, child) = spawn_realtime(&graph, &json);
        let (generation, start, switch) =
            swap_on_the_wall_clock(&inst, "emulator", "loads/parker_rotor.ron", "20");
        assert!((2..=6).contains(&generation), "generation {generation}");
        // The stall of its first cycle broke the warm-up: the clean window came after it.
        assert!(
            switch >= start + 20,
            "warm-up from {start}, switch at {switch}"
        );
        wait_cycles(&inst, switch + 50);
        let o = stop(&inst, child);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let (first_changed, switches) = compare_with_replay(&dir, &graph, &json);
        assert_eq!(switches.len(), 1);
        eprintln!(
            "attempt {attempt}: history from {start}, switch at {switch}, signals equal to the replay up to cycle {first_changed}"
        );
        if first_changed > switch + 50 {
            return;
        }
    }
    eprintln!("every run had a fallback before the switch: compared up to it only");
}

/// Kills the quickstart's emulator (SIGKILL) at 1 kHz on the wall clock and checks the
/// restart: generation 2 active, the rig on its fallback from the crash to the activation,
/// every row present. Returns (the restart time the status reported in ms, fallback cycles
/// from the crash to the activation).
fn kill_the_emulator(tag: &str) -> (f64, u64) {
    let dir = scratch(tag);
    let inst = instance(tag);
    let trace = dir.join("run.csv");
    let json = dir.join("summary.json");
    let mut args = quickstart("realtime", "duration", "600", &inst, &trace);
    args.extend(["--summary-json".to_string(), json.display().to_string()]);
    let child = spawn(&args);
    wait_running(&inst);
    // Past the start-up grace of 50 cycles.
    let s = wait_cycles(&inst, 200);
    let pid = node(&s, "emulator")["pid"].as_i64().unwrap() as i32;
    let before_kill = s["cycle"].as_u64().unwrap();
    // SAFETY: a signal to a process of this test's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    // The first status that shows the crash was taken after it: the crash is in its cycle
    // or before. (A status is a snapshot of the supervisor's, some cycles old.)
    let after_kill = wait_for("the crash seen", Duration::from_secs(60), || {
        let s = status(&inst);
        let e = node(&s, "emulator");
        (e["state"] != "active" || e["generation"] != 1).then(|| s["cycle"].as_u64().unwrap())
    });
    let after = wait_for(
        "the emulator coming back as generation 2",
        Duration::from_secs(60),
        || {
            let s = status(&inst);
            let e = node(&s, "emulator");
            // Generation 2, or a later one where a busy machine kept a restarted process
            // from being ready within the start-up timeout (a failure, retried).
            (e["state"] == "active" && e["generation"].as_u64() >= Some(2)).then(|| s.clone())
        },
    );
    let e = node(&after, "emulator");
    assert!(e["restarts"].as_u64() >= Some(1), "{e}");
    let restart_ms = e["last_restart_ms"]
        .as_f64()
        .expect("restart time reported");
    let back = after["cycle"].as_u64().unwrap();
    wait_cycles(&inst, back + 100);
    let o = stop(&inst, child);
    assert!(o.status.success(), "the loop never stopped: {}", stderr(&o));
    assert!(
        stderr(&o).contains("node `emulator` restarted as generation "),
        "{}",
        stderr(&o)
    );
    assert_clean(&inst);
    let t = Trace::read(&trace);
    let row = rows_by_cycle(&t, &summary(&json));
    let gens = changes(&t, "gen.emulator");
    assert_eq!(gens.len(), 1, "{gens:?}");
    let k = gens[0].0;
    // After the kill; the first status that saw the crash may already show generation 2
    // (a fast restart between two polls), so the bound is the status before the kill.
    assert!(k > before_kill, "generation 2 after the crash");
    let (fb, miss) = (t.values("flags.fallback"), t.values("flags.miss"));
    // A cycle the rig ran without the emulator's command: flagged fallback, or (the machine
    // stalled) flagged missed, the rig's own report too late to say so. Stalls skipped
    // count as held too.
    let held = |c: u64| row.get(&c).is_none_or(|&i| fb[i] == 1.0 || miss[i] == 1.0);
    let mut first = k;
    while first > before_kill && held(first - 1) {
        first -= 1;
    }
    assert!(
        first <= after_kill + 1,
        "the rig fell back on every cycle from the crash (in cycle {after_kill} or before) to the activation ({k}): from {first} only"
    );
    // After the activation the new generation's commands are used: a fallback there only
    // where the machine stalled (the cycle missed too).
    for (&c, &i) in row.range(k..=k + 10) {
        assert!(
            fb[i] == 0.0 || miss[i] == 1.0,
            "fallback at cycle {c}, right after the activation at {k}"
        );
    }
    (restart_ms, k - first)
}

/// A killed emulator comes back as a new generation while the rig falls back.
#[test]
fn a_killed_emulator_comes_back_as_a_new_generation() {
    let _rt = realtime_lock();
    kill_the_emulator("kill");
}

/// Measurement: how long a restart after kill -9 takes at 1 kHz and how many cycles the rig
/// fell back. docs/benchmarks.md cites it:
/// `cargo test --release --test swap measure_restart_after_kill -- --ignored --nocapture`.
#[test]
#[ignore = "measurement: prints figures of the machine"]
fn measure_restart_after_kill() {
    let _rt = realtime_lock();
    for _ in 0..3 {
        let (ms, cycles) = kill_the_emulator("kill-m");
        println!(
            "kill -9 of the emulator at 1 kHz: active again {ms:.1} ms after the crash, {cycles} fallback cycles"
        );
    }
}

/// A 100 Hz graph with a pass-through user node (`late`) and a load model, for swaps that
/// must fail.
const PASS: &str = r#"Graph(
    rate_hz: 100.0,
    deadline: 0.008,
    mode: Realtime,
    duration: 600.0,
    overrun: (policy: Warn, grace_cycles: 20),
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Constant(value: 0.5)),
        "late": Exec(program: "late_node", inputs: {"in": ["u"]}, outputs: {"out": ["u"]}),
        "emulator": LoadModel(
            rig: "@ROOT@/params/rig_emulated_load.ron",
            load: "@ROOT@/loads/fan.ron",
            law: ModelFollowing(estimator: Observer(bandwidth_hz: 10.0), bandwidth_hz: 10.0),
        ),
        "recorder": Recorder(path: "run.csv"),
    },
    connections: [
        (from: "drive.out", to: "late.in"),
        (from: "late.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["rig.applied"]),
)"#;

#[test]
fn failed_swaps_leave_the_running_generation_untouched() {
    let _rt = realtime_lock();
    let dir = scratch("swap-fail");
    let graph = write_graph(&dir, "pass.ron", PASS);
    let bad = dir.join("bad_load.ron");
    std::fs::write(&bad, "Inertia(\n    j: -2.0e-6,\n    b: 1.0e-6,\n)\n").unwrap();
    let inst = instance("swap-fail");
    let child = spawn(&[
        "run".into(),
        graph.display().to_string(),
        "--instance".into(),
        inst.clone(),
    ]);
    wait_running(&inst);
    let gens = |s: &Value| {
        (
            node(s, "late")["generation"].as_u64().unwrap(),
            node(s, "emulator")["generation"].as_u64().unwrap(),
            node(s, "late")["pid"].as_u64().unwrap(),
        )
    };
    let before = gens(&status(&inst));

    // Invalid specs: exit 2, nothing started.
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        "loads/no_such.ron",
        "--instance",
        &inst,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("does not exist"), "{}", stderr(&o));
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        bad.to_str().unwrap(),
        "--instance",
        &inst,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{}:2:5", bad.display())),
        "positioned in the load file: {}",
        stderr(&o)
    );
    let o = run(&[
        "swap",
        "late",
        "--instance",
        &inst,
        "--exec",
        "no_such_program_x",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));

    // A program that exits at once: exit 1, the old generation runs on.
    let o = run(&["swap", "late", "--instance", &inst, "--exec", "/bin/false"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("exited unexpectedly"), "{}", stderr(&o));

    // A program that sleeps past its deadlines: exit 1 after its warm-up misses.
    let o = run(&[
        "swap",
        "late",
        "--instance",
        &inst,
        "--warmup",
        "20",
        "--exec",
        "late_node",
        "--late",
        "all",
        "--sleep-us",
        "15000",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("missed its deadline"), "{}", stderr(&o));

    let s = status(&inst);
    assert_eq!(
        gens(&s),
        before,
        "the running generations and processes are untouched"
    );
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&dir.join("run.csv"));
    assert!(changes(&t, "gen.late").is_empty() && changes(&t, "gen.emulator").is_empty());
}

#[test]
fn status_stop_and_two_instances_side_by_side() {
    let _rt = realtime_lock();
    let dir = scratch("ctl");
    let graph = write_graph(&dir, "slow.ron", SLOW);
    let (a, b) = (instance("ctl-a"), instance("ctl-b"));
    let start = |inst: &str, trace: &str| {
        spawn(&[
            "run".into(),
            graph.display().to_string(),
            "--instance".into(),
            inst.to_string(),
            "--trace".into(),
            dir.join(trace).display().to_string(),
        ])
    };
    let (ca, cb) = (start(&a, "a.csv"), start(&b, "b.csv"));
    let (sa, sb) = (wait_running(&a), wait_running(&b));
    assert_eq!(sa["instance"], a.as_str());
    assert_eq!(sb["instance"], b.as_str());
    for s in [&sa, &sb] {
        for n in s["nodes"].as_array().unwrap() {
            assert!(n["pid"].as_u64().unwrap() > 0, "{n}");
            assert_eq!(n["generation"], 1);
            assert_eq!(n["state"], "active");
        }
    }
    let pa = node(&sa, "rig")["pid"].as_u64().unwrap();
    let pb = node(&sb, "rig")["pid"].as_u64().unwrap();
    assert_ne!(pa, pb);
    // The control plane is this user's alone.
    use std::os::unix::fs::PermissionsExt;
    let folder = hil_runtime::instance::dir_of(&a);
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&folder), 0o700, "{}", folder.display());
    assert_eq!(mode(&folder.join("control.sock")), 0o600);
    assert_eq!(mode(&hil_runtime::instance::base_dir()), 0o700);
    let o = run(&["list"]);
    assert!(
        stdout(&o).contains(&a) && stdout(&o).contains(&b),
        "{}",
        stdout(&o)
    );

    // The status carries the run's tick-to-actuate latencies so far, every closed cycle
    // of a driver in one of its bins (this graph's one driver reports every cycle).
    let s = wait_for("cycles closed", Duration::from_secs(30), || {
        let s = status(&a);
        (s["latency"]["samples"].as_u64() > Some(10)).then_some(s)
    });
    let l = &s["latency"];
    let counts: Vec<u64> = l["counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .collect();
    assert_eq!(
        counts.len(),
        l["edges_us"].as_array().unwrap().len() + 1,
        "{l}"
    );
    assert_eq!(
        counts.iter().sum::<u64>(),
        l["samples"].as_u64().unwrap(),
        "{l}"
    );
    assert!(l["max_us"].as_f64().unwrap() > 0.0, "{l}");
    let text = stdout(&run(&["status", "--instance", &a]));
    assert!(
        text.contains("tick-to-actuate latency so far: p50 ≤"),
        "{text}"
    );

    // A swap on one never touches the other.
    swap_on_the_wall_clock(&a, "emulator", "loads/parker_rotor.ron", "20");
    assert_eq!(node(&status(&a), "emulator")["generation"], 2);
    assert_eq!(node(&status(&b), "emulator")["generation"], 1);

    // `hil stop` ends one as planned: exit 0, trace complete; the other runs on.
    let oa = stop(&a, ca);
    assert!(oa.status.success(), "{}", stderr(&oa));
    let out = stdout(&oa);
    assert!(out.contains("ended: stopped"), "{out}");
    let cycles: usize = out
        .split("summary: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("summary line");
    // A row per cycle run: cycles skipped after a stall of the machine have none.
    let skipped: usize = out
        .split("skipped cycles: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert_eq!(Trace::read(&dir.join("a.csv")).rows.len() + skipped, cycles);
    assert_clean(&a);
    assert!(status(&b)["cycle"].as_u64().unwrap() > 0);
    let ob = stop(&b, cb);
    assert!(ob.status.success(), "{}", stderr(&ob));
    assert_clean(&b);
    let o = run(&["status", "--instance", &a]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("is running"), "{}", stderr(&o));
}

#[test]
fn a_killed_supervisor_zeroes_the_driver_and_the_next_run_starts() {
    let _rt = realtime_lock();
    let dir = scratch("supkill");
    let inst = instance("supkill");
    let trace = dir.join("run.csv");
    let child = spawn(&quickstart("realtime", "duration", "600", &inst, &trace));
    let probe = Probe::attach(&inst, Duration::from_secs(30)).unwrap();
    let applied = probe
        .port("rig", "applied", Duration::from_secs(30))
        .unwrap();
    wait_running(&inst);
    wait_cycles(&inst, 200);
    let mut last: Option<Frame> = None;
    hil_runtime::bus::drain(&applied, |f| last = Some(f)).unwrap();
    let before = last.expect("the rig publishes what it applies");
    assert!(before.values[0] != 0.0, "the actuator is driven before");
    let pid = child.id() as i32;
    let killed = Instant::now();
    // SAFETY: a signal to the supervisor this test started.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let mut child = child;
    let _ = child.wait();
    let mut safe: Option<Frame> = None;
    // The watchdog (0.2 s) puts the rig into its safe state; a limit that only a hang
    // reaches (how soon it comes is the watchdog's business, not a figure to test here).
    while safe.is_none() && killed.elapsed() < Duration::from_secs(30) {
        hil_runtime::bus::drain(&applied, |f| {
            if f.flags & Frame::SAFE != 0 {
                safe = Some(f)
            }
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let safe = safe.expect("the rig published its safe state");
    assert_eq!(
        &safe.values[..3],
        &[0.0, 0.0, 0.0],
        "zero applied: u1, u2, i2_cmd"
    );
    wait_for(
        "the nodes of a killed supervisor ending",
        Duration::from_secs(30),
        || processes_of(&inst).is_empty().then_some(()),
    );
    drop(applied);
    drop(probe);
    // The next run of the instance starts cleanly.
    let o = run_owned(&quickstart("lockstep", "cycles", "200", &inst, &trace));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(Trace::read(&trace).rows.len(), 200);
    assert_clean(&inst);
}
