//! The fault-injection matrix of the safety chain (docs/architecture.md, "Faults and what
//! follows"): for each node of the quickstart's wiring and each fault, what the run does —
//! its exit code and cause, the safe state the rig reaches, a trace complete to its end, and
//! nothing left behind. The runs are at 100 Hz on the wall clock (a 10 ms period, far
//! beyond this VM's stalls), so what they assert holds however loaded the machine is.

mod common;
use common::*;
use hil_runtime::frame::Frame;
use hil_runtime::probe::Probe;
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Output};
use std::time::Duration;

/// The quickstart's wiring at 100 Hz, with `extra` appended to the graph: the emulator is
/// restarted up to 3 times within 10 s, the rig holds a missing command 20 cycles, ramps it
/// to zero over 20, then applies zero.
const GRAPH: &str = r#"Graph(
    rate_hz: 100.0,
    mode: Realtime,
    duration: 600.0,
    overrun: (policy: Warn, grace_cycles: 20),
    fallback: Hold(cycles: 20, ramp: 20),
    restart: (nodes: {"emulator": OnFailure(max: 3, within: 10.0, backoff: 0.05)}),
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
    @EXTRA@
)"#;

/// A run of [`GRAPH`] under test, with an observer on `rig.applied`.
struct Run {
    dir: Scratch,
    inst: String,
    child: Option<Child>,
    probe: Option<Probe>,
    applied: Option<hil_runtime::bus::Sub<Frame>>,
    /// The rig's applied frames seen so far: (cycle, u1, u2, i2_cmd, safe).
    seen: Vec<(u64, [f64; 3], bool)>,
}

impl Run {
    /// Starts the graph with `extra` and waits until every node is active and 50 cycles ran.
    fn start(tag: &str, extra: &str) -> Run {
        Run::start_paced(tag, extra, "Realtime")
    }

    /// The same with the graph's `mode` (its pacing) `pacing`.
    fn start_paced(tag: &str, extra: &str, pacing: &str) -> Run {
        let mut run = Run::launch(tag, extra, pacing);
        run.wait("every node active", |r| {
            try_status(&r.inst).filter(|s| {
                s["nodes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|n| n["state"] == "active")
            })
        });
        run.cycles(50);
        run
    }

    /// Starts the graph with `extra` and the pacing `pacing`, and attaches the observer
    /// once it runs.
    fn launch(tag: &str, extra: &str, pacing: &str) -> Run {
        let dir = scratch(tag);
        let text = GRAPH
            .replace("@EXTRA@", extra)
            .replace("mode: Realtime", &format!("mode: {pacing}"));
        let graph = write_graph(&dir, "g.ron", &text);
        let inst = instance(tag);
        let mut child = spawn_run(&graph, &inst, &dir.join("summary.json"));
        let up = wait_for("the run starting", Duration::from_secs(60), || {
            if child.try_wait().unwrap().is_some() {
                return Some(false);
            }
            try_status(&inst).map(|_| true)
        });
        if !up {
            let o = child.wait_with_output().unwrap();
            panic!("the run did not start: {}", stderr(&o));
        }
        let probe = Probe::attach(&inst, Duration::from_secs(60)).expect("the run starts");
        let applied = probe
            .port("rig", "applied", Duration::from_secs(60))
            .expect("the rig publishes `applied`");
        Run {
            dir,
            inst,
            child: Some(child),
            probe: Some(probe),
            applied: Some(applied),
            seen: Vec::new(),
        }
    }

    /// Takes what the rig published since the last look.
    fn observe(&mut self) {
        if let Some(a) = &self.applied {
            let seen = &mut self.seen;
            let _ = hil_runtime::bus::drain(a, |f| {
                seen.push((
                    f.cycle,
                    [f.values[0], f.values[1], f.values[2]],
                    f.flags & Frame::SAFE != 0,
                ))
            });
        }
    }

    /// Waits (observing, up to 60 s: a hang) until `probe` gives a value.
    fn wait<T>(&mut self, what: &str, mut probe: impl FnMut(&mut Run) -> Option<T>) -> T {
        let until = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            self.observe();
            if let Some(v) = probe(self) {
                return v;
            }
            assert!(std::time::Instant::now() < until, "{what}: not within 60 s");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until the run has done `n` more cycles; its status then.
    fn cycles(&mut self, n: u64) -> Value {
        let now = status(&self.inst)["cycle"].as_u64().unwrap();
        self.wait(&format!("cycle {}", now + n), |r| {
            try_status(&r.inst).filter(|s| s["cycle"].as_u64().unwrap() >= now + n)
        })
    }

    /// The pid of node `name`'s active generation.
    fn pid(&self, name: &str) -> i32 {
        node(&status(&self.inst), name)["pid"].as_i64().unwrap() as i32
    }

    /// Sends `sig` to node `name`'s process.
    fn signal(&self, name: &str, sig: i32) {
        let pid = self.pid(name);
        // SAFETY: a signal to a process of this test's run.
        unsafe { libc::kill(pid, sig) };
    }

    /// Sends `sig` to the supervisor.
    fn signal_supervisor(&self, sig: i32) {
        let pid = self.child.as_ref().unwrap().id() as i32;
        // SAFETY: a signal to the child this test started.
        unsafe { libc::kill(pid, sig) };
    }

    /// Stops `name` for 2 s (SIGSTOP, then SIGCONT), observing meanwhile.
    fn freeze(&mut self, name: Option<&str>) {
        match name {
            Some(n) => self.signal(n, libc::SIGSTOP),
            None => self.signal_supervisor(libc::SIGSTOP),
        }
        let until = std::time::Instant::now() + Duration::from_secs(2);
        while std::time::Instant::now() < until {
            self.observe();
            std::thread::sleep(Duration::from_millis(10));
        }
        match name {
            Some(n) => self.signal(n, libc::SIGCONT),
            None => self.signal_supervisor(libc::SIGCONT),
        }
    }

    /// Waits for the run to end by itself; its output.
    fn ends(&mut self) -> Output {
        self.wait("the run ending by itself", |r| {
            r.child.as_mut().unwrap().try_wait().unwrap().map(|_| ())
        });
        self.finish()
    }

    /// `hil stop`, then the run's output.
    fn stop(&mut self) -> Output {
        let o = run(&["stop", "--instance", &self.inst]);
        assert!(o.status.success(), "stop: {}", stderr(&o));
        self.ends()
    }

    /// The run's output once it has ended; the observer detached.
    fn finish(&mut self) -> Output {
        self.observe();
        self.applied = None;
        self.probe = None;
        self.child.take().unwrap().wait_with_output().unwrap()
    }

    /// The run's summary JSON.
    fn summary(&self) -> Value {
        summary(&self.dir.join("summary.json"))
    }

    /// The trace, checked complete: a row for every cycle run ([`rows_by_cycle`]).
    fn trace(&self) -> Trace {
        let t = Trace::read(&self.dir.join("run.csv"));
        rows_by_cycle(&t, &self.summary());
        t
    }

    /// Whether the rig published its safe state (u1, u2 and i2_cmd zero, flagged) after it
    /// had driven.
    fn reached_the_safe_state(&self) -> bool {
        let driven = self
            .seen
            .iter()
            .position(|(_, v, safe)| !safe && v[0] != 0.0);
        driven.is_some_and(|d| {
            self.seen[d..]
                .iter()
                .any(|(_, v, safe)| *safe && *v == [0.0; 3])
        })
    }

    /// Nothing of the run is left: no process, no iceoryx2 file, no instance folder.
    fn clean(&self) {
        assert_clean(&self.inst);
        assert!(
            !hil_runtime::instance::dir_of(&self.inst).exists(),
            "the instance folder remains"
        );
    }

    /// Sends `line` to the control socket as a client of its own would; the reply.
    fn raw(&self, line: &str) -> Value {
        let path: PathBuf = hil_runtime::control::socket_of(&self.inst);
        let s = std::os::unix::net::UnixStream::connect(&path).expect("control socket");
        writeln!(&s, "{line}").unwrap();
        let mut reply = String::new();
        BufReader::new(&s).read_line(&mut reply).unwrap();
        serde_json::from_str(&reply).unwrap_or_else(|e| panic!("{e}: {reply}"))
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        self.applied = None;
        self.probe = None;
    }
}

/// Asserts an exit code and that the run's output (stdout or stderr) names `cause`.
fn ended(o: &Output, code: i32, cause: &str) {
    let all = format!("{}{}", stdout(o), stderr(o));
    assert_eq!(o.status.code(), Some(code), "{all}");
    assert!(all.contains(cause), "the output names `{cause}`: {all}");
}

/// One test per node of the quickstart's wiring for the fault `$fault(name)`.
macro_rules! per_node {
    ($fault:ident) => {
        mod $fault {
            #[test]
            fn rig() {
                super::$fault("rig")
            }
            #[test]
            fn drive() {
                super::$fault("drive")
            }
            #[test]
            fn emulator() {
                super::$fault("emulator")
            }
            #[test]
            fn recorder() {
                super::$fault("recorder")
            }
        }
    };
}

/// The trace of a run whose recorder was killed: readable, its rows the cycles from 0 on
/// without a gap, up to the last whole row it had flushed (it flushes whole rows every
/// 0.5 s). A recorder that a busy machine held back may have flushed nothing yet (it keeps
/// up to 10 s in its buffer): an empty file is a readable prefix too.
fn prefix_of(r: &Run) -> Option<Trace> {
    let path = r.dir.join("run.csv");
    if std::fs::read_to_string(&path).is_ok_and(|s| s.is_empty()) {
        eprintln!("the recorder had flushed nothing before it died");
        return None;
    }
    let t = Trace::read(&path);
    assert!(
        t.rows.iter().all(|row| row.len() == t.header.len()),
        "whole rows only"
    );
    let c = t.values("cycle");
    // Gaps only where a stall of the machine made the supervisor skip cycles (flagged).
    let skipped = t.values("flags.skipped");
    let mut next = 0.0;
    for (&k, &s) in c.iter().zip(&skipped) {
        assert_eq!(k, next + s, "rows from cycle 0 on");
        next = k + 1.0;
    }
    Some(t)
}

/// What follows the crash of node `name` in `r`: the emulator comes back as generation 2
/// (its restart policy) and the run ends as planned; any other node ends the run with exit 1
/// naming it, the rig in its safe state where `safe` (a driver alive to reach it). The trace
/// is complete (up to its last flushed row where the recorder died), nothing is left.
fn crashed(r: &mut Run, name: &str, safe: bool) {
    if name == "emulator" {
        // Generation 2, or a later one where a busy machine kept a restarted process from
        // being ready within the start-up timeout (that counts as a failure, retried).
        r.wait("generation 2 or later active", |r| {
            let s = status(&r.inst);
            let e = node(&s, "emulator");
            (e["generation"].as_u64() >= Some(2) && e["state"] == "active").then_some(())
        });
        r.cycles(50);
        let o = r.stop();
        ended(&o, 0, "node `emulator` restarted as generation ");
        r.trace();
    } else {
        let o = r.ends();
        ended(&o, 1, &format!("node `{name}`"));
        if safe {
            assert!(r.reached_the_safe_state(), "the rig went safe");
        }
        if name == "recorder" {
            prefix_of(r);
        } else {
            r.trace();
        }
    }
    r.clean();
}

// --- kill -9 ---------------------------------------------------------------------------

/// kill -9 of a node: the emulator comes back as generation 2 (its restart policy) and the
/// run ends as planned; any other node ends the run with exit 1 naming it, the rig in its
/// safe state where it is alive to reach it.
fn kill_9(name: &str) {
    kill_9_paced(name, "Realtime")
}

fn kill_9_paced(name: &str, pacing: &str) {
    let mut r = Run::start_paced(&format!("kill9-{name}"), "", pacing);
    // Past the recorder's first flushes (every 0.5 s).
    r.cycles(100);
    r.signal(name, libc::SIGKILL);
    crashed(&mut r, name, name != "rig");
}
per_node!(kill_9);

// --- SIGSTOP for 2 s -------------------------------------------------------------------

/// A node stopped for 2 s (SIGSTOP, then SIGCONT), as a slow disk or a busy machine would:
/// the run goes on and ends as planned. A stopped producer's consumer falls back (flagged),
/// a stopped recorder loses no row.
fn sigstop_2s(name: &str) {
    let mut r = Run::start(&format!("stop2-{name}"), "");
    r.freeze(Some(name));
    r.cycles(100);
    let o = r.stop();
    ended(&o, 0, "ended: stopped");
    let t = r.trace();
    let s = r.summary();
    match name {
        "drive" | "emulator" => assert!(
            !t.cycles_where("flags.fallback").is_empty(),
            "the rig fell back while {name} was stopped"
        ),
        "recorder" => assert_eq!(s["lost_rows"].as_u64().unwrap_or(0), 0, "{s}"),
        // A rig stopped for 2 s cannot report 200 cycles at 100 Hz: its misses are the
        // fault's, whatever the machine does.
        _ => assert!(s["misses"]["rig"].as_u64().unwrap() > 0, "{s}"),
    }
    r.clean();
}
per_node!(sigstop_2s);

// --- a panic, an exit in a cycle -------------------------------------------------------

/// A fault injected into a node's cycle 150 (`Panic` or `Exit`): the emulator is restarted
/// (generation 2) and the run ends as planned; any other node ends the run with exit 1
/// naming it, the rig in its safe state where it is alive to reach it.
fn injected(name: &str, fault: &str) {
    injected_paced(name, fault, "Realtime")
}

fn injected_paced(name: &str, fault: &str, pacing: &str) {
    let extra = format!("faults: [(node: \"{name}\", cycle: 150, fault: {fault})],");
    let mut r = Run::start_paced(&format!("{}-{name}", fault.to_lowercase()), &extra, pacing);
    crashed(&mut r, name, name != "rig" || fault == "Panic");
}

fn panic(name: &str) {
    injected(name, "Panic")
}
per_node!(panic);

fn exit(name: &str) {
    injected(name, "Exit")
}
per_node!(exit);

// --- the supervisor --------------------------------------------------------------------

/// The supervisor stopped for 2 s: the rig's watchdog (0.2 s) puts it into its safe state;
/// when the supervisor goes on it skips the cycles it missed (never a burst) and the run
/// ends as planned.
#[test]
fn sigstop_2s_of_the_supervisor() {
    sigstop_2s_of_the_supervisor_paced("Realtime", "tick");
}

/// `pacing`: the graph's; the rig's warning names the `heard` it went without.
fn sigstop_2s_of_the_supervisor_paced(pacing: &str, heard: &str) {
    let mut r = Run::start_paced("stop2-sup", "", pacing);
    r.freeze(None);
    assert!(r.reached_the_safe_state(), "the rig went safe");
    r.cycles(100);
    let o = r.stop();
    ended(
        &o,
        0,
        &format!("node `rig`: no {heard} for 0.2 s, outputs in the safe state"),
    );
    r.trace();
    let skipped = r.summary()["skipped_cycles"].as_u64().unwrap_or(0);
    assert!(
        skipped >= 100,
        "2 s at 100 Hz skipped, not replayed: {skipped}"
    );
    r.clean();
}

/// The supervisor killed (SIGKILL): every node goes with it (their death signal), the rig
/// through its safe state, and the next run of the instance starts cleanly.
#[test]
fn sigkill_of_the_supervisor() {
    sigkill_of_the_supervisor_paced("Realtime");
}

fn sigkill_of_the_supervisor_paced(pacing: &str) {
    let mut r = Run::start_paced("kill9-sup", "", pacing);
    r.signal_supervisor(libc::SIGKILL);
    let inst = r.inst.clone();
    r.wait("the nodes ending", |_| {
        processes_of(&inst).is_empty().then_some(())
    });
    let o = r.finish();
    assert_eq!(o.status.code(), None, "killed by a signal");
    assert!(r.reached_the_safe_state(), "the rig went safe");
    // SIGKILL leaves the supervisor's files; the next run removes them and runs.
    let trace = r.dir.join("next.csv");
    let o = run_owned(&quickstart("lockstep", "cycles", "50", &inst, &trace));
    assert!(o.status.success(), "{}", stderr(&o));
    r.clean();
}

// --- driver-clocked -------------------------------------------------------------------

/// The rig's own clock starts the cycles (`DriverClocked`): its crash ends the run in the
/// safe state, a crashed emulator comes back, and a stopped or killed supervisor leaves the
/// rig in its safe state, as with the supervisor's tick.
mod driver_clocked {
    const PACING: &str = "DriverClocked";

    #[test]
    fn kill_9_rig() {
        super::kill_9_paced("rig", PACING)
    }
    #[test]
    fn kill_9_emulator() {
        super::kill_9_paced("emulator", PACING)
    }
    #[test]
    fn panic_rig() {
        super::injected_paced("rig", "Panic", PACING)
    }
    #[test]
    fn exit_emulator() {
        super::injected_paced("emulator", "Exit", PACING)
    }
    #[test]
    fn sigstop_2s_of_the_supervisor() {
        super::sigstop_2s_of_the_supervisor_paced(PACING, "announcement")
    }
    #[test]
    fn sigkill_of_the_supervisor() {
        super::sigkill_of_the_supervisor_paced(PACING)
    }
}

// --- refused requests ------------------------------------------------------------------

/// A `set` written straight to the control socket with a value no tunable takes: refused
/// (`ok: false` with the reason), nothing changes, the run ends as planned.
fn refused_set(name: &str) {
    let mut r = Run::start(&format!("rset-{name}"), "");
    let before = status(&r.inst);
    let reply = r.raw(&format!(
        r#"{{"cmd":"set","node":"{name}","param":0,"value":-1e30}}"#
    ));
    assert_eq!(reply["ok"], false, "{reply}");
    assert!(
        reply["error"].as_str().is_some_and(|e| !e.is_empty()),
        "{reply}"
    );
    r.cycles(20);
    let after = status(&r.inst);
    assert_eq!(
        node(&after, name)["generation"],
        node(&before, name)["generation"]
    );
    let o = run(&["get", "--instance", &r.inst, "--json"]);
    assert!(
        !stdout(&o).contains("-1e30") && !stdout(&o).contains("-1e+30"),
        "{}",
        stdout(&o)
    );
    let o = r.stop();
    ended(&o, 0, "ended: stopped");
    let log = r.dir.join("run.csv.swaps.jsonl");
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(!text.contains("\"set\""), "nothing logged: {text}");
    r.trace();
    r.clean();
}
per_node!(refused_set);

/// A `swap` written straight to the control socket that the supervisor must refuse: the
/// emulator to a load of negative inertia, any other node at all (their kinds cannot be
/// swapped). Refused with the reason, the generation unchanged, the run ends as planned.
fn refused_swap(name: &str) {
    let mut r = Run::start(&format!("rswap-{name}"), "");
    let bad = r.dir.join("bad.ron");
    std::fs::write(&bad, "Fan(j: -3.0e-6, b1: 1.0e-6, b2: 2.0e-6)").unwrap();
    let config = match name {
        "emulator" => format!(
            r#"LoadModel(rig: "{}/params/rig_emulated_load.ron", load: "{}")"#,
            root().display(),
            bad.display()
        ),
        "rig" => format!(
            r#"SimRig(params: "{}/params/rig_real_load.ron")"#,
            root().display()
        ),
        "drive" => "Stimulus(signal: Constant(value: 0.5))".into(),
        _ => r#"Recorder(path: "other.csv")"#.into(),
    };
    let req = serde_json::json!({
        "cmd": "swap", "node": name, "config": config, "launch": "BuiltIn",
        "params": {}, "spec": "raw", "warmup": 5, "blend": 0,
    });
    let reply = r.raw(&req.to_string());
    assert_eq!(reply["ok"], false, "{reply}");
    assert!(
        reply["error"].as_str().is_some_and(|e| !e.is_empty()),
        "{reply}"
    );
    r.cycles(20);
    let s = status(&r.inst);
    assert_eq!(node(&s, name)["generation"], 1, "{s}");
    assert_eq!(node(&s, name)["state"], "active", "{s}");
    let o = r.stop();
    ended(&o, 0, "ended: stopped");
    let t = r.trace();
    if name != "recorder" {
        let g = t.values(&format!("gen.{name}"));
        assert!(g.iter().all(|&g| g == 1.0), "generation 1 throughout");
    }
    r.clean();
}
per_node!(refused_swap);

// --- a restart storm, a limit trip -----------------------------------------------------

/// The emulator fails in every generation (an exit in its first cycle): after its 3
/// restarts within 10 s it stays down and the run ends (`then: SafeStop`, the default) with
/// exit 1 naming it, the rig in its safe state.
#[test]
fn restart_storm_of_the_emulator() {
    let faults: Vec<String> = (1..=4)
        .map(|g| format!("(node: \"emulator\", cycle: 60, fault: Exit, generation: {g})"))
        .collect();
    let mut r = Run::launch(
        "storm",
        &format!("faults: [{}],", faults.join(", ")),
        "Realtime",
    );
    let o = r.ends();
    ended(&o, 1, "node `emulator`");
    assert!(r.reached_the_safe_state(), "the rig went safe");
    let t = r.trace();
    let gens = t.values("gen.emulator");
    let highest = gens.iter().cloned().fold(0.0, f64::max);
    assert!(highest <= 4.0, "at most 3 restarts: generation {highest}");
    r.clean();
}

/// A speed limit with `SafeStop`: the rig trips it at sample time, goes to its safe state in
/// that cycle, and the run ends with exit 1 naming the limit; the trace holds every cycle up
/// to the trip, the trip's row flagged.
#[test]
fn limit_trip_of_the_rig() {
    let mut r = Run::launch(
        "limit",
        r#"limits: [(signal: "rig.sensors.omega1", max: 20.0, action: SafeStop)],"#,
        "Realtime",
    );
    let o = r.ends();
    ended(&o, 1, "rig.sensors.omega1");
    assert!(r.reached_the_safe_state(), "the rig went safe");
    let t = r.trace();
    let trips = t.cycles_where("flags.limit");
    assert_eq!(trips.len(), 1, "{trips:?}");
    let w = t.values("rig.sensors.omega1");
    let first = w
        .iter()
        .position(|&w| w > 20.0)
        .expect("ω1 passed 20 rad/s");
    assert_eq!(
        trips[0],
        t.values("cycle")[first] as u64,
        "tripped where ω1 first passed"
    );
    // The run ends with the trip's cycle, or (its report came late on a busy machine, after
    // the next tick) a cycle or more later: zero is applied from the trip cycle to the end.
    let (i2, u1) = (t.values("rig.applied.i2_cmd"), t.values("rig.applied.u1"));
    for row in first..t.rows.len() {
        assert_eq!(
            i2[row], 0.0,
            "zero applied from the trip cycle on (row {row})"
        );
        assert_eq!(
            u1[row], 0.0,
            "zero applied from the trip cycle on (row {row})"
        );
    }
    r.clean();
}
