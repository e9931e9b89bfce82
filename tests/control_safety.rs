//! The safety of the control plane and of restarts, with real `hil` processes over real
//! shared memory: requests written straight to `control.sock` are held to the checks of
//! `hil set` and `hil swap` by the supervisor itself; bad, huge or silent requests change
//! nothing and hold nothing; a node that keeps failing at start-up spends its restart
//! budget and then stops the run (or stays down, with `then: Continue`), leaving nothing
//! behind.

mod common;

use common::*;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Sends `line` (plus a newline) straight to the control socket of `inst`; the reply.
fn raw(inst: &str, line: &str) -> Value {
    let s = UnixStream::connect(hil_runtime::control::socket_of(inst)).expect("connects");
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut w = &s;
    // A refused (too long) request may close the socket before it is all written.
    let _ = w.write_all(line.as_bytes());
    let _ = w.write_all(b"\n");
    let mut reply = String::new();
    BufReader::new(&s).read_line(&mut reply).expect("a reply");
    serde_json::from_str(&reply).unwrap_or_else(|e| panic!("reply {reply:?}: {e}"))
}

fn node<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == name)
        .unwrap_or_else(|| panic!("no node {name} in {s}"))
}

/// `hil stop`, then the run's output.
fn stop(inst: &str, child: std::process::Child) -> std::process::Output {
    let o = run(&["stop", "--instance", inst]);
    assert!(o.status.success(), "stop failed: {}", stderr(&o));
    child.wait_with_output().unwrap()
}

fn status(inst: &str) -> Value {
    let o = run(&["status", "--instance", inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&stdout(&o)).unwrap()
}

fn b1(inst: &str) -> f64 {
    let o = run(&["get", "emulator.b1", "--instance", inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    v[0]["value"].as_f64().unwrap()
}

fn refused(r: &Value) -> String {
    assert_eq!(r["ok"], false, "{r}");
    r["error"].as_str().expect("a reason").to_string()
}

/// Node files (`node.NAME.GEN.ron`) in the instance's folder.
fn node_files(inst: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(hil_runtime::instance::dir_of(inst))
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("node."))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn load_model(load: &Path) -> String {
    format!(
        r#"LoadModel(rig: "{}/params/rig_emulated_load.ron", load: "{}", law: InverseDynamics(estimator: FilteredDifference(cutoff_hz: 40.0)))"#,
        root().display(),
        load.display()
    )
}

fn swap_request(config: &str, launch: Value) -> String {
    json!({
        "cmd": "swap", "node": "emulator", "config": config, "launch": launch,
        "params": {}, "spec": "raw", "warmup": 5, "blend": 0,
    })
    .to_string()
}

#[test]
fn raw_set_requests_are_checked_by_the_supervisor() {
    let dir = scratch("rawset");
    let inst = instance("rawset");
    let child = spawn_endless(&inst, &dir.join("t.csv"));
    wait_running(&inst);
    let before = b1(&inst);

    // Out of range: refused with the sentence `hil set` prints, nothing changed.
    let why = refused(&raw(
        &inst,
        r#"{"cmd":"set","node":"emulator","param":0,"value":-1.0}"#,
    ));
    assert!(why.contains("is not a valid value of emulator"), "{why}");
    assert_eq!(b1(&inst), before);
    let o = run(&["set", "emulator.b1", "-1", "--instance", &inst]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(stderr(&o).trim(), format!("error: {why}"));

    // Not a number (JSON has none) and beyond f64: malformed, one sentence.
    for v in ["NaN", "1e999"] {
        let line = format!(r#"{{"cmd":"set","node":"emulator","param":0,"value":{v}}}"#);
        let why = refused(&raw(&inst, &line));
        assert!(why.starts_with("not a control request"), "{why}");
        assert_eq!(why.lines().count(), 1, "{why}");
    }
    let why = refused(&raw(&inst, "hello"));
    assert!(why.starts_with("not a control request"), "{why}");

    // Unknown node and parameter.
    let why = refused(&raw(
        &inst,
        r#"{"cmd":"set","node":"nope","param":0,"value":1.0}"#,
    ));
    assert!(why.contains("has no node `nope`"), "{why}");
    let why = refused(&raw(
        &inst,
        r#"{"cmd":"set","node":"emulator","param":99,"value":1.0}"#,
    ));
    assert!(why.contains("has no parameter #99"), "{why}");
    let why = refused(&raw(
        &inst,
        r#"{"cmd":"set","node":"rig","param":0,"value":1.0}"#,
    ));
    assert!(why.contains("no parameter that can be set"), "{why}");
    assert_eq!(b1(&inst), before);

    // A valid one still goes through.
    let r = raw(
        &inst,
        r#"{"cmd":"set","node":"emulator","param":0,"value":2e-6}"#,
    );
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(b1(&inst), 2e-6);

    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

#[test]
fn raw_swap_requests_are_checked_by_the_supervisor() {
    let dir = scratch("rawswap");
    let inst = instance("rawswap");
    let child = spawn_endless(&inst, &dir.join("t.csv"));
    wait_running(&inst);

    // A load with a negative inertia fails the spec's own check: refused, generation 1 on.
    let bad = dir.join("bad.ron");
    std::fs::write(&bad, "Fan(j: -3.0e-6, b1: 1.0e-6, b2: 2.0e-6)").unwrap();
    let why = refused(&raw(
        &inst,
        &swap_request(&load_model(&bad), json!("BuiltIn")),
    ));
    assert!(why.contains("bad.ron"), "{why}");
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        bad.to_str().unwrap(),
        "--instance",
        &inst,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // A swap to another kind is refused too, and of a kind that cannot be swapped.
    let why = refused(&raw(&inst, &swap_request("Pass()", json!("BuiltIn"))));
    assert!(why.contains("keeps the node's kind"), "{why}");
    let drive = json!({
        "cmd": "swap", "node": "drive", "launch": "BuiltIn", "params": {}, "spec": "raw",
        "warmup": 5, "blend": 0,
        "config": "Stimulus(signal: Constant(value: 0.5))",
    });
    let why = refused(&raw(&inst, &drive.to_string()));
    assert!(
        why.contains("nodes of kind `Stimulus` cannot be swapped"),
        "{why}"
    );
    let s = status(&inst);
    assert_eq!(node(&s, "emulator")["generation"], 1, "{s}");
    assert_eq!(node(&s, "emulator")["state"], "active", "{s}");
    assert!(node_files(&inst).is_empty(), "{:?}", node_files(&inst));

    // A valid entry with a launch of the client's own: the supervisor starts what the
    // node's kind declares for the entry, not the program the request names.
    let good = dir.join("good.ron");
    std::fs::write(&good, "Fan(j: 4.0e-6, b1: 1.0e-6, b2: 2.0e-6)").unwrap();
    let r = raw(
        &inst,
        &swap_request(
            &load_model(&good),
            json!({"Program": {"path": "/bin/false", "args": []}}),
        ),
    );
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["swap"]["generation"], 2, "{r}");
    let s = status(&inst);
    assert_eq!(node(&s, "emulator")["generation"], 2, "{s}");
    assert_eq!(node(&s, "emulator")["state"], "active", "{s}");
    // The folder holds the entry of the live generation only.
    let until = Instant::now() + Duration::from_secs(30);
    while node_files(&inst) != ["node.emulator.2.ron"] {
        assert!(Instant::now() < until, "{:?}", node_files(&inst));
        std::thread::sleep(Duration::from_millis(20));
    }

    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

#[test]
fn huge_and_silent_clients_hold_nothing() {
    let dir = scratch("rawbig");
    let inst = instance("rawbig");
    let child = spawn_endless(&inst, &dir.join("t.csv"));
    wait_running(&inst);

    // A silent client: the status is served meanwhile, and it gets its answer in time.
    let silent = UnixStream::connect(hil_runtime::control::socket_of(&inst)).unwrap();
    silent
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let s = status(&inst);
    assert_eq!(s["instance"], inst.as_str());
    let mut reply = String::new();
    BufReader::new(&silent).read_line(&mut reply).unwrap();
    let r: Value = serde_json::from_str(&reply).unwrap();
    assert!(refused(&r).contains("no request line within"), "{r}");

    // Many silent clients at once: the ones past the bound are refused at once, and the
    // status is served again as soon as they are gone.
    let many: Vec<UnixStream> = (0..40)
        .map(|_| UnixStream::connect(hil_runtime::control::socket_of(&inst)).unwrap())
        .collect();
    let last = &many[39];
    last.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut reply = String::new();
    BufReader::new(last).read_line(&mut reply).unwrap();
    let r: Value = serde_json::from_str(&reply).unwrap();
    assert!(refused(&r).contains("control connections at once"), "{r}");
    drop(many);

    // A 2 MiB line: refused unread, the supervisor answers the next request.
    let big = format!(
        r#"{{"cmd":"set","node":"emulator","param":0,"value":1.0,"x":"{}"}}"#,
        "a".repeat(2 << 20)
    );
    let why = refused(&raw(&inst, &big));
    assert_eq!(why, "request longer than 1 MiB");
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let r = raw(&inst, r#"{"cmd":"status"}"#);
        if r["ok"] == true {
            break;
        }
        assert!(Instant::now() < until, "{r}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

/// A graph whose Exec node `gain` (examples/gain_node behind a script) exits in cycle 100
/// of its first generation and fails at start-up in every later one.
fn storm_graph(dir: &Path, then: &str) -> PathBuf {
    let gain = Path::new(env!("CARGO_BIN_EXE_hil"))
        .parent()
        .unwrap()
        .join("examples/gain_node");
    assert!(
        gain.is_file(),
        "{} is built by `cargo build --examples`",
        gain.display()
    );
    let script = dir.join("gain.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nif [ \"$HIL_GENERATION\" != 1 ]; then echo \"generation $HIL_GENERATION refuses to start\" >&2; exit 7; fi\nexec {} \"$@\"\n",
            gain.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    write_graph(
        dir,
        "storm.ron",
        &format!(
            r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 100000000,
    restart: (nodes: {{"gain": OnFailure(max: 3, within: 30.0, backoff: 0.05)}}{then}),
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Step(time: 0.01, amplitude: 0.5)),
        "gain": Exec(program: "{}", inputs: {{"in": ["omega1"]}}, outputs: {{"out": ["y"]}}),
    }},
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "gain.in"),
    ],
    faults: [(node: "gain", cycle: 100, fault: Exit)],
)"#,
            script.display()
        ),
    )
}

#[test]
fn a_restart_storm_stops_the_run_after_the_allowed_restarts() {
    let dir = scratch("storm");
    let inst = instance("storm");
    let graph = storm_graph(&dir, "");
    let json = dir.join("s.json");
    let o = run_with_summary(&graph, &inst, &json);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    // Three restarts (generations 2, 3, 4), each failing at start-up; then the run stops.
    assert_eq!(err.matches("restarting it in").count(), 3, "{err}");
    for g in 2..=4 {
        assert!(
            err.contains(&format!("failed again at start-up as generation {g}")),
            "{err}"
        );
    }
    assert!(!err.contains("generation 5"), "{err}");
    let last = err
        .lines()
        .find(|l| l.starts_with("error: "))
        .expect("an error line");
    assert!(
        last.contains("node `gain`")
            && last.contains("past its restart budget (3 restarts within 30 s)")
            && last.contains("exited unexpectedly (exit status: 7)"),
        "{last}"
    );
    let s = summary(&json);
    assert_eq!(s["node_failures"], 4, "{s}");
    assert!(
        !stdout(&o).contains("this kind of machine"),
        "{}",
        stdout(&o)
    );
    assert!(!hil_runtime::instance::dir_of(&inst).exists());
    assert_clean(&inst);
}

#[test]
fn with_continue_the_run_goes_on_with_the_node_down() {
    let dir = scratch("stormc");
    let inst = instance("stormc");
    let graph = storm_graph(&dir, ", then: Continue");
    let child = spawn(&["run", graph.to_str().unwrap(), "--instance", &inst].map(String::from));
    let until = Instant::now() + Duration::from_secs(60);
    let s = loop {
        let o = run(&["status", "--instance", &inst, "--json"]);
        if o.status.success() {
            let s: Value = serde_json::from_str(&stdout(&o)).unwrap();
            if node(&s, "gain")["state"] == "down" {
                break s;
            }
        }
        assert!(Instant::now() < until, "gain never went down");
        std::thread::sleep(Duration::from_millis(50));
    };
    let g = node(&s, "gain");
    assert_eq!(g["restarts"], 3, "{s}");
    assert_eq!(g["generation"], 4, "{s}");
    assert_eq!(g["pid"], 0, "{s}");
    assert!(
        g["cause"]
            .as_str()
            .is_some_and(|c| c.contains("exited unexpectedly (exit status: 7)")),
        "{s}"
    );
    assert!(node_files(&inst).is_empty(), "{:?}", node_files(&inst));
    // The rest of the rig runs on.
    let c0 = s["cycle"].as_u64().unwrap();
    let until = Instant::now() + Duration::from_secs(30);
    while status(&inst)["cycle"].as_u64().unwrap() <= c0 + 100 {
        assert!(Instant::now() < until, "the run stalled");
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = run(&["status", "--instance", &inst]);
    assert!(stdout(&o).contains("gain: "), "{}", stdout(&o));
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("the run goes on"), "{}", stderr(&o));
    assert_clean(&inst);
}

/// Kills the active process of `name` and waits until generation `generation` is active.
fn kill_and_await(inst: &str, name: &str, generation: u64) -> Value {
    let s = status(inst);
    let pid = node(&s, name)["pid"].as_i64().unwrap() as i32;
    assert!(pid > 0, "{s}");
    // SAFETY: a signal to a process of this test's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let s = status(inst);
        let n = node(&s, name);
        if n["state"] == "active" && n["generation"] == generation {
            return s;
        }
        assert!(
            Instant::now() < until && n["state"] != "down",
            "{name} did not come back as generation {generation}: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn param(s: &Value, node_name: &str, p: &str) -> f64 {
    node(s, node_name)["params"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == p)
        .unwrap_or_else(|| panic!("no {p} in {s}"))["value"]
        .as_f64()
        .unwrap()
}

#[test]
fn a_restart_runs_the_last_checked_load_whatever_the_file_says_now() {
    let dir = scratch("frozen");
    let inst = instance("frozen");
    let fan = dir.join("fan.ron");
    std::fs::write(&fan, "Fan(j: 3.0e-6, b1: 1.0e-6, b2: 2.0e-6)").unwrap();
    let text = std::fs::read_to_string(root().join("graphs/quickstart.ron"))
        .unwrap()
        .replace("../params/", "@ROOT@/params/")
        .replace("../loads/fan.ron", fan.to_str().unwrap())
        .replace("../out/quickstart.csv", "t.csv");
    let graph = write_graph(&dir, "g.ron", &text);
    let child = spawn(
        &[
            "run",
            graph.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--cycles",
            "100000000",
            "--instance",
            &inst,
        ]
        .map(String::from),
    );
    wait_running(&inst);
    let invalid = "Fan(j: -1.0, b1: 1.0e-6, b2: 2.0e-6)";

    // The file the graph names goes bad: the restarted emulator runs the load it was
    // checked with.
    std::fs::write(&fan, invalid).unwrap();
    let s = kill_and_await(&inst, "emulator", 2);
    assert_eq!(param(&s, "emulator", "j"), 3.0e-6, "{s}");

    // A swap's load goes bad after the swap: the same.
    let other = dir.join("other.ron");
    std::fs::write(&other, "Fan(j: 4.0e-6, b1: 1.0e-6, b2: 2.0e-6)").unwrap();
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        other.to_str().unwrap(),
        "--warmup",
        "5",
        "--instance",
        &inst,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(&other, invalid).unwrap();
    let s = kill_and_await(&inst, "emulator", 4);
    assert_eq!(param(&s, "emulator", "j"), 4.0e-6, "{s}");
    assert_eq!(node(&s, "emulator")["restarts"], 2, "{s}");
    // Only the live generation's entry is left in the instance's folder.
    assert_eq!(node_files(&inst), ["node.emulator.4.ron"]);

    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("failed again"), "{}", stderr(&o));
    assert_clean(&inst);
}
