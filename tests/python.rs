//! Python peers (examples/python/) against a real `hil run`: a Python `Exec` node in the
//! cycle and a Python subscriber reading a live port. They need iceoryx2's Python bindings
//! (0.10: `pip install 'iceoryx2==0.10.*'`, docs/python.md); where python3 cannot import
//! them, every test here says so on stderr and passes without running.

mod common;
use common::*;
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// Whether python3 can import iceoryx2 0.10; says why not (and that the test is skipped).
fn python_ready(test: &str) -> bool {
    // The bindings must be of hil's iceoryx2 release (examples/python/hil_peer.py checks
    // the same at import).
    let check = "import importlib.metadata as m, iceoryx2\n\
                 v = m.version('iceoryx2')\n\
                 assert v.startswith('0.10.'), f'iceoryx2 {v} is installed, hil speaks 0.10'";
    let o = Command::new("python3")
        .args(["-c", check])
        .stdin(Stdio::null())
        .output();
    let why = match o {
        Ok(o) if o.status.success() => return true,
        Ok(o) => String::from_utf8_lossy(&o.stderr)
            .lines()
            .last()
            .unwrap_or("")
            .to_string(),
        Err(e) => format!("python3 cannot be started: {e}"),
    };
    // Under CI a missing peer is a broken CI (`.ci/run` installs it), not a green run that
    // tested nothing.
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "{test}: python3 cannot import iceoryx2 0.10 ({why}) under CI=true; .ci/run installs it"
    );
    // Straight to the process's stderr: the test harness captures `eprintln!` of tests that
    // pass, and a skip must be seen.
    let _ = writeln!(
        std::io::stderr(),
        "skipped {test}: python3 cannot import iceoryx2 0.10 ({why}); `pip install 'iceoryx2==0.10.*'` (docs/python.md) to run it"
    );
    false
}

/// `python3 examples/python/subscribe.py ARGS...`, run from the repository root.
fn subscribe(args: &[&str]) -> Command {
    let mut c = Command::new("python3");
    c.arg("examples/python/subscribe.py")
        .args(args)
        .current_dir(root())
        .stdin(Stdio::null());
    c
}

/// The subscriber's rows: (cycle, values), `#` lines left out; and its header.
fn rows(o: &Output) -> (Vec<String>, Vec<(u64, Vec<f64>)>) {
    let text = stdout(o);
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("a header line")
        .split('\t')
        .map(String::from)
        .collect();
    let rows = lines
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut cells = l.split('\t');
            let k = cells.next().unwrap().parse().expect("a cycle number");
            (k, cells.map(|v| v.parse().expect("a number")).collect())
        })
        .collect();
    (header, rows)
}

/// Every row the subscriber printed for `node.port` equals the trace's row of that cycle,
/// bit for bit; returns how many rows were compared. A run ended by a signal may have
/// published a cycle it did not close: rows after the trace's last cycle are left out.
fn check_against_trace(o: &Output, trace: &Trace, port: &str) -> usize {
    let (header, printed) = rows(o);
    assert_eq!(header[0], "cycle");
    let cycle = trace.col("cycle");
    let last: u64 = trace.rows.last().expect("a trace row")[cycle]
        .parse()
        .unwrap();
    let cols: Vec<usize> = header[1..]
        .iter()
        .map(|s| trace.col(&format!("{port}.{s}")))
        .collect();
    let mut compared = 0;
    for (k, values) in printed.iter().filter(|(k, _)| *k <= last) {
        let row = trace
            .rows
            .iter()
            .find(|r| r[cycle].parse::<u64>() == Ok(*k))
            .unwrap_or_else(|| panic!("cycle {k} printed by the subscriber is not in the trace"));
        assert_eq!(values.len(), cols.len(), "cycle {k}: one value per signal");
        for (j, (&c, v)) in cols.iter().zip(values).enumerate() {
            let want: f64 = row[c].parse().unwrap();
            assert_eq!(
                v.to_bits(),
                want.to_bits(),
                "cycle {k}, {port}.{}: subscriber {v}, trace {want}",
                header[j + 1]
            );
        }
        compared += 1;
    }
    compared
}

/// The Python gain node of graphs/python_node.ron publishes y = 2·ω₁ of the same cycle, bit
/// for bit (the product of a double by 2 is exact in both languages).
#[test]
fn python_gain_node_computes_k_omega_of_the_same_cycle() {
    if !python_ready("python_gain_node_computes_k_omega_of_the_same_cycle") {
        return;
    }
    gain_node_doubles_omega1("graphs/python_node.ron", "pynode");
}

/// A graph with a Python node on the path to the driver: drive (a step of 2 V) → Python
/// gain k = 0.5 → rig, and beside it a tap of the rig's speed through a second Python node
/// with `delay: 1` and k = −1.5.
fn python_chain(dir: &Path) -> std::path::PathBuf {
    write_graph(
        dir,
        "chain.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 600,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Step(time: 0.1, amplitude: 2.0)),
        "half": Exec(program: "@ROOT@/examples/python/gain_node.py", params: {"k": 0.5},
                     args: ["--input", "u", "--output", "u"],
                     inputs: {"in": ["u"]}, outputs: {"out": ["u"]}),
        "tap": Exec(program: "@ROOT@/examples/python/gain_node.py", params: {"k": -1.5},
                    inputs: {"in": ["omega1"]}, outputs: {"out": ["y"]}),
        "recorder": Recorder(path: "chain.csv"),
    },
    connections: [
        (from: "drive.out", to: "half.in"),
        (from: "half.out", to: "rig.u1"),
        (from: "rig.sensors", to: "tap.in", delay: 1),
    ],
    record: (ports: ["rig.sensors", "tap.out"]),
)"#,
    )
}

/// A Python node in the critical path of the driver gives the rig the same command as the
/// stimulus alone (2 V · 0.5 = 1 V exactly), so the rig's sensors are bit for bit those of
/// the Rust-only graph driven by 1 V; a delayed Python input reads the previous cycle.
#[test]
fn python_nodes_drive_the_rig_and_read_delayed_inputs() {
    if !python_ready("python_nodes_drive_the_rig_and_read_delayed_inputs") {
        return;
    }
    let dir = scratch("pychain");
    let inst = instance("pychain");
    let o = run(&[
        "run",
        python_chain(&dir).to_str().unwrap(),
        "--instance",
        &inst,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let py = Trace::read(&dir.join("chain.csv"));

    let reference = write_graph(
        &dir,
        "direct.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 600,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Step(time: 0.1, amplitude: 1.0)),
        "recorder": Recorder(path: "direct.csv"),
    },
    connections: [(from: "drive.out", to: "rig.u1")],
    record: (ports: ["rig.sensors"]),
)"#,
    );
    let inst2 = instance("pydirect");
    let o = run(&["run", reference.to_str().unwrap(), "--instance", &inst2]);
    assert!(o.status.success(), "{}", stderr(&o));
    let direct = Trace::read(&dir.join("direct.csv"));

    let w = py.values("rig.sensors.omega1");
    assert_eq!(w.len(), 600);
    assert_eq!(w, direct.values("rig.sensors.omega1"), "same rig speed");
    assert_eq!(
        py.values("rig.sensors.theta2"),
        direct.values("rig.sensors.theta2")
    );
    assert!(w.last().unwrap().abs() > 1.0, "the step moved the rig");
    let y = py.values("tap.out.y");
    assert_eq!(
        y[0], 0.0,
        "cycle 0 has no previous cycle: the input reads 0"
    );
    for k in 1..w.len() {
        assert_eq!(y[k], -1.5 * w[k - 1], "cycle {k}: k·ω of cycle {}", k - 1);
    }
}

/// A Python node and a Rust node (examples/late_node.rs, a pass-through) side by side on
/// a producer that crashes in cycle 150 and is restarted: both hold their input in the
/// cycle that got nothing and both follow the producer's new generation from the cycle
/// the supervisor announces, so their outputs agree in every cycle, bit for bit.
#[test]
fn python_node_matches_a_rust_node_through_a_restart() {
    if !python_ready("python_node_matches_a_rust_node_through_a_restart") {
        return;
    }
    let dir = scratch("pyrestart");
    let graph = write_graph(
        &dir,
        "restart.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 400,
    restart: (nodes: {"drive": OnFailure(max: 2, within: 10.0, backoff: 0.0)}),
    faults: [(node: "drive", cycle: 150, fault: Exit)],
    nodes: {
        "drive": Stimulus(signal: Chirp(f0: 1.0, f1: 20.0, duration: 0.4, amplitude: 1.0)),
        "py": Exec(program: "@ROOT@/examples/python/gain_node.py",
                   args: ["--input", "u", "--output", "u"],
                   inputs: {"in": ["u"]}, outputs: {"out": ["u"]}),
        "rs": Exec(program: "late_node", inputs: {"in": ["u"]}, outputs: {"out": ["u"]}),
        "recorder": Recorder(path: "restart.csv"),
    },
    connections: [(from: "drive.out", to: "py.in"), (from: "drive.out", to: "rs.in")],
    record: (ports: ["drive.out", "py.out", "rs.out"]),
)"#,
    );
    let inst = instance("pyrestart");
    let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&dir.join("restart.csv"));
    let (py, rs) = (t.values("py.out.u"), t.values("rs.out.u"));
    assert_eq!(py.len(), 400);
    for k in 0..py.len() {
        assert_eq!(py[k].to_bits(), rs[k].to_bits(), "cycle {k}");
    }
    // The restart happened: generation 2 from some cycle on, and the cycle of the crash
    // held the value before it.
    let gens = t.values("gen.drive");
    let switch = gens
        .iter()
        .position(|&g| g == 2.0)
        .expect("drive restarted");
    assert!(switch > 150, "generation 2 from cycle {switch}");
    assert_eq!(py[150], py[149], "the crashed cycle holds the last input");
    let u = t.values("drive.out.u");
    assert_eq!(
        py[switch..],
        u[switch..],
        "the new generation's values are passed on"
    );
}

/// A child process that is killed if the test ends before it does (a failed assertion must
/// not leave a run going).
struct Guard(Option<Child>);

impl Guard {
    /// Waits up to `limit` for the child to exit; kills it and fails when it does not.
    fn wait(&mut self, limit: Duration, what: &str) -> ExitStatus {
        let child = self.0.as_mut().expect("not waited for yet");
        let until = Instant::now() + limit;
        loop {
            if let Some(st) = child.try_wait().unwrap() {
                self.0 = None;
                return st;
            }
            if Instant::now() > until {
                panic!("{what} did not end within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Starts the subscriber with `args`, its stdout and stderr into files `out` and `out.err`
/// (a pipe nobody reads until the end would fill up and stall it).
fn subscriber(args: &[&str], out: &Path) -> Guard {
    let file = |p: &Path| std::fs::File::create(p).unwrap();
    Guard(Some(
        subscribe(args)
            .stdout(file(out))
            .stderr(file(&out.with_extension("err")))
            .spawn()
            .unwrap(),
    ))
}

/// What a subscriber started by [`subscriber`] printed, as an `Output`.
fn printed(status: ExitStatus, out: &Path) -> Output {
    Output {
        status,
        stdout: std::fs::read(out).unwrap(),
        stderr: std::fs::read(out.with_extension("err")).unwrap(),
    }
}

/// examples/python/subscribe.py reads `rig.sensors` and `emulator.cmd` of a running
/// quickstart graph: the values it prints are the trace's of the same cycles, bit for bit;
/// without `--count` it ends when the run ends; a wrong port is bad input (exit 2, naming
/// the ports there are), an instance that does not run a runtime failure (exit 1).
#[test]
fn python_subscriber_prints_the_values_of_the_trace() {
    if !python_ready("python_subscriber_prints_the_values_of_the_trace") {
        return;
    }
    let dir = scratch("pysub");
    let inst = instance("pysub");
    let trace = dir.join("t.csv");
    let mut run = Guard(Some(spawn_quiet(&quickstart(
        "lockstep",
        "cycles",
        "100000000",
        &inst,
        &trace,
    ))));
    let (out_a, out_b) = (dir.join("sensors.txt"), dir.join("cmd.txt"));
    wait_running(&inst);
    let before = files_of(&inst);
    let mut bounded = subscriber(
        &[
            "--instance",
            &inst,
            "--count",
            "300",
            "--wait",
            "60",
            "rig",
            "sensors",
        ],
        &out_a,
    );
    let mut unbounded = subscriber(
        &["--instance", &inst, "--wait", "60", "emulator", "cmd"],
        &out_b,
    );
    let bounded = printed(
        bounded.wait(Duration::from_secs(90), "the subscriber with --count"),
        &out_a,
    );
    let bad = subscribe(&["--instance", &inst, "rig", "nosuch"])
        .output()
        .unwrap();
    // The unbounded subscriber is connected (the bounded one has left) and sees cycles
    // flow, then the run ends.
    wait_attached(&inst, &before, 1);
    wait_more_cycles(&inst, 1000);
    let pid = run.0.as_ref().unwrap().id();
    // SAFETY: kill on the PID of a child we own and have not reaped.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let st = run.wait(Duration::from_secs(30), "hil run");
    assert_eq!(st.code(), Some(143), "hil run ends by the SIGTERM");
    let unbounded = printed(
        unbounded.wait(Duration::from_secs(10), "the subscriber without --count"),
        &out_b,
    );
    assert_clean(&inst);

    assert!(bounded.status.success(), "{}", stderr(&bounded));
    assert!(unbounded.status.success(), "{}", stderr(&unbounded));
    let t = Trace::read(&trace);
    assert_eq!(check_against_trace(&bounded, &t, "rig.sensors"), 300);
    let (header, _) = rows(&bounded);
    assert_eq!(
        header[1..4],
        ["theta1", "omega1", "count1"],
        "names from graph.json"
    );
    assert!(check_against_trace(&unbounded, &t, "emulator.cmd") > 0);
    assert!(
        stdout(&unbounded).contains("# safe state"),
        "the emulator's safe-state frame at the stop is shown"
    );

    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(
        stderr(&bad).contains("node `rig` has no output port `nosuch`; it has sensors, applied"),
        "{}",
        stderr(&bad)
    );
    let absent = subscribe(&[
        "--instance",
        &instance("absent"),
        "--wait",
        "0.2",
        "rig",
        "sensors",
    ])
    .output()
    .unwrap();
    assert_eq!(absent.status.code(), Some(1), "{}", stderr(&absent));
    assert!(
        stderr(&absent).contains("no run of instance"),
        "{}",
        stderr(&absent)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Starts `hil` with `args` in the background, its output discarded.
fn spawn_quiet(args: &[String]) -> Child {
    let child = hil()
        .args(args)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("hil starts");
    track(&child);
    child
}
