//! `hil run` end to end in lockstep: real processes over real shared memory.

mod common;
use common::*;

/// Two lockstep runs of the quickstart graph give byte-identical traces.
#[test]
fn lockstep_quickstart_is_deterministic() {
    let dir = scratch("det");
    let mut traces = Vec::new();
    for n in 0..2 {
        let inst = instance("det");
        let trace = dir.join(format!("run{n}.csv"));
        let o = run_owned(&quickstart("lockstep", "duration", "3", &inst, &trace));
        assert!(o.status.success(), "run {n} failed: {}", stderr(&o));
        assert_clean(&inst);
        traces.push(std::fs::read(&trace).unwrap());
    }
    assert_eq!(traces[0].len(), traces[1].len());
    assert!(traces[0] == traces[1], "lockstep traces differ");
    let t = Trace::read(&dir.join("run0.csv"));
    assert_eq!(t.rows.len(), 3000);
    // The paper's Real-time Trace names are present, and the fan was driven.
    for c in [
        "td",
        "td_tq",
        "pdm",
        "Vdmf",
        "t1",
        "t1_tq",
        "flags.miss",
        "flags.fallback",
        "gen.emulator",
    ] {
        t.col(c);
    }
    let vmax = t.values("Vdmf").iter().fold(0.0f64, |a, &b| a.max(b.abs()));
    assert!(
        vmax > 10.0,
        "the chirp moved the rig (max |Vdmf| = {vmax} rad/s)"
    );
}

/// Two instances of the same graph run side by side and give the same trace as alone.
#[test]
fn two_instances_side_by_side() {
    let dir = scratch("pair");
    let names = [instance("pairA"), instance("pairB")];
    let handles: Vec<_> = names
        .iter()
        .map(|inst| {
            let trace = dir.join(format!("{inst}.csv"));
            spawn(&quickstart("lockstep", "duration", "2", inst, &trace))
        })
        .collect();
    for h in handles {
        let o = h.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let a = std::fs::read(dir.join(format!("{}.csv", names[0]))).unwrap();
    let b = std::fs::read(dir.join(format!("{}.csv", names[1]))).unwrap();
    assert!(a == b, "side-by-side runs interfered: traces differ");
    assert_eq!(
        Trace::read(&dir.join(format!("{}.csv", names[0])))
            .rows
            .len(),
        2000
    );
    for n in &names {
        assert_clean(n);
    }
}

/// A user node written against the node API runs as an `Exec` node.
#[test]
fn user_node_runs_as_exec() {
    gain_node_doubles_omega1("graphs/user_node.ron", "user");
}

/// A run stopped by SIGTERM or SIGINT shuts down cleanly — summary, complete trace,
/// nothing left — with exit code 143 or 130, so that a script can tell it from a run that
/// ended as planned.
#[test]
fn signals_stop_cleanly_with_their_exit_codes() {
    for (sig, code, name) in [
        (libc::SIGTERM, 143, "SIGTERM"),
        (libc::SIGINT, 130, "SIGINT"),
    ] {
        let dir = scratch("term");
        let inst = instance("term");
        let trace = dir.join("t.csv");
        let json = dir.join("s.json");
        let mut args = quickstart("lockstep", "cycles", "100000000", &inst, &trace);
        args.extend(["--summary-json".to_string(), json.display().to_string()]);
        let child = spawn(&args);
        wait_cycles(&inst, 1000);
        // SAFETY: kill on the PID of a child we own.
        unsafe { libc::kill(child.id() as i32, sig) };
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "{}", stderr(&o));
        assert!(
            stdout(&o).contains(&format!("ended: {name}")),
            "{}",
            stdout(&o)
        );
        assert_clean(&inst);
        let rows = Trace::read(&trace).rows.len() as u64;
        assert!(rows > 10);
        assert_eq!(
            summary(&json)["cycles"],
            rows,
            "the trace holds every cycle run"
        );
    }
}

/// A supervisor killed with SIGKILL takes its children with it, and the next run under the
/// same instance name starts cleanly.
#[test]
fn killed_supervisor_leaves_nothing_that_blocks_the_next_run() {
    let inst = instance("kill");
    let dir = scratch("kill");
    let trace = dir.join("k.csv");
    let mut child = spawn_endless(&inst, &trace);
    wait_cycles(&inst, 1000);
    child.kill().unwrap();
    child.wait().unwrap();
    // The children die with their parent (PR_SET_PDEATHSIG).
    wait_for(
        &format!("the nodes of instance {inst} ending"),
        std::time::Duration::from_secs(30),
        || processes_of(&inst).is_empty().then_some(()),
    );
    // Stale files may remain after SIGKILL; the next run removes them and works.
    let o = run_owned(&quickstart("lockstep", "cycles", "200", &inst, &trace));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

/// A node that fails mid-run ends the run with exit 1 naming it; nothing is left.
#[test]
fn failing_node_ends_the_run_with_exit_1() {
    let dir = scratch("fail");
    let graph = write_graph(
        &dir,
        "fail.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 1000,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
        "late": Exec(program: "late_node", args: ["--fail-at", "123"],
                     inputs: {"in": ["u"]}, outputs: {"out": ["u"]}),
    },
    connections: [
        (from: "drive.out", to: "late.in"),
        (from: "late.out", to: "rig.u1"),
    ],
)"#,
    );
    let inst = instance("fail");
    let json = dir.join("summary.json");
    let o = run_with_summary(&graph, &inst, &json);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("failing on purpose in cycle 123"),
        "the node's own cause: {err}"
    );
    assert!(
        err.contains("node `late` failed in cycle 123"),
        "the supervisor names it: {err}"
    );
    assert_eq!(summary(&json)["cycles"], 123, "cycles 0..=122 completed");
    assert_clean(&inst);
}

/// A node that never attaches is named after the start-up timeout; nothing is left.
#[test]
fn startup_timeout_names_the_node() {
    let dir = scratch("startup");
    // `sleep` is a program that never attaches to the bus.
    let graph = write_graph(
        &dir,
        "startup.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 10,
    startup_timeout: 1.0,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "mute": Exec(program: "sleep", args: ["30"]),
    },
)"#,
    );
    let inst = instance("startup");
    let t0 = std::time::Instant::now();
    let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("node `mute` did not come up within the start-up timeout of 1 s"),
        "{err}"
    );
    assert!(
        t0.elapsed() < std::time::Duration::from_secs(30),
        "gave up after the timeout, not at the end of `sleep 30`"
    );
    assert_clean(&inst);
}

/// When ticks stop (the supervisor is frozen), the driver's watchdog puts its outputs into
/// the safe state; the run goes on when the supervisor does.
#[test]
fn watchdog_puts_the_driver_in_the_safe_state() {
    let dir = scratch("wd");
    let inst = instance("wd");
    let trace = dir.join("wd.csv");
    let child = spawn_endless(&inst, &trace);
    wait_cycles(&inst, 1000);
    let pid = child.id() as i32;
    // SAFETY: signals to the PID of a child we own.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    // The fault: frozen for three times the watchdog time (0.2 s).
    std::thread::sleep(std::time::Duration::from_millis(600));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    // The run goes on when the supervisor does.
    wait_more_cycles(&inst, 100);
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(143), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("node `rig`: no tick for 0.2 s, outputs in the safe state"),
        "{err}"
    );
    assert_clean(&inst);
}

/// Kibibytes of memory process `pid` has locked (`VmLck`), 0 when it has none or is gone.
fn locked_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmLck:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// `--lock-memory` without `--priority`: every node process locks its memory (here, as root,
/// where mlockall is permitted) and the run keeps the normal scheduler; a graph may ask for
/// the same with `realtime: (lock_memory: true)` and no priority.
#[test]
fn lock_memory_locks_every_node_process_without_a_priority() {
    let dir = scratch("lock-mem");
    let inst = instance("lock-mem");
    let mut args = quickstart("realtime", "duration", "600", &inst, &dir.join("run.csv"));
    args.push("--lock-memory".into());
    let child = spawn(&args);
    wait_running(&inst);
    let procs = processes_of(&inst);
    assert!(!procs.is_empty());
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    for &p in &procs {
        let is_recorder = std::fs::read(format!("/proc/{p}/environ"))
            .is_ok_and(|e| e.split(|&b| b == 0).any(|v| v == b"HIL_NODE=recorder"));
        if is_recorder {
            // Off the cycle path, with a scheduling of its own (SCHED_BATCH).
            continue;
        }
        if root {
            // At least the pre-faulted stack.
            assert!(
                locked_kib(p) >= (hil_runtime::rt::PREFAULT_STACK / 1024) as u64,
                "process {p} locked {} kB",
                locked_kib(p)
            );
        }
        // SAFETY: sched_getscheduler on a process of this test's run.
        let policy = unsafe { libc::sched_getscheduler(p as i32) };
        assert_eq!(policy, libc::SCHED_OTHER, "process {p}");
    }
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("real-time: the normal scheduler") || err.contains("not permitted"),
        "{err}"
    );
    assert_clean(&inst);

    let graph = dir.join("locked.ron");
    let text = std::fs::read_to_string("graphs/quickstart.ron")
        .unwrap()
        .replacen("Graph(", "Graph(\n    realtime: (lock_memory: true),", 1)
        .replace("../", &format!("{}/", env!("CARGO_MANIFEST_DIR")));
    std::fs::write(&graph, text).unwrap();
    let o = run(&["check", graph.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `realtime: (node_cpus: {...})` pins one node's processes to its CPUs and leaves the
/// others as they were; a node the graph lacks, or a CPU the machine lacks, is exit 2.
#[test]
fn node_cpus_pin_one_node_and_are_checked() {
    let dir = scratch("node-cpus");
    let root = format!("{}/", env!("CARGO_MANIFEST_DIR"));
    let quickstart = std::fs::read_to_string("graphs/quickstart.ron")
        .unwrap()
        .replace("../", &root);
    let with = |realtime: &str, name: &str| {
        let g = dir.join(name);
        let text = quickstart.replacen("Graph(", &format!("Graph(\n    realtime: {realtime},"), 1);
        std::fs::write(&g, text).unwrap();
        g
    };
    let graph = with("(node_cpus: {\"rig\": [0]})", "pinned.ron");
    let inst = instance("node-cpus");
    let child = spawn(&[
        "run".into(),
        graph.display().to_string(),
        "--duration".into(),
        "600".into(),
        "--instance".into(),
        inst.clone(),
        "--trace".into(),
        dir.join("run.csv").display().to_string(),
    ]);
    wait_running(&inst);
    let allowed = |p: u32| {
        std::fs::read_to_string(format!("/proc/{p}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                    .map(|v| v.trim().to_string())
            })
            .unwrap_or_default()
    };
    let all = allowed(std::process::id());
    for p in processes_of(&inst) {
        let rig = std::fs::read(format!("/proc/{p}/environ"))
            .is_ok_and(|e| e.split(|&b| b == 0).any(|v| v == b"HIL_NODE=rig"));
        assert_eq!(
            allowed(p),
            if rig { "0".to_string() } else { all.clone() },
            "process {p}"
        );
    }
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);

    for (realtime, says) in [
        ("(node_cpus: {\"nope\": [0]})", "names no node `nope`"),
        ("(node_cpus: {\"rig\": [4096]})", "CPU 4096 does not exist"),
        ("(cpus: [4096])", "CPU 4096 does not exist"),
    ] {
        let g = with(realtime, "bad.ron");
        let o = run(&["check", g.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{realtime}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{realtime}: {}", stderr(&o));
        assert!(stderr(&o).contains("bad.ron:"), "{}", stderr(&o));
    }
}
