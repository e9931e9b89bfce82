//! What a new user trips over, each with the bad case and the good one next to it: paths of
//! every shape, flags that change the rate and the deadline, which flag a bad value came
//! from, traces two runs would share, missing files named at the right node, programs of
//! `Exec` nodes, the trace's number format and units, the summary.

mod common;
use common::*;
use std::path::Path;

/// `hil run GRAPH --mode lockstep --cycles 20 ...extra`, from `cwd`.
fn run_in(cwd: &Path, graph: &str, inst: &str, extra: &[&str]) -> std::process::Output {
    hil()
        .current_dir(cwd)
        .args([
            "run",
            graph,
            "--mode",
            "lockstep",
            "--cycles",
            "20",
            "--instance",
            inst,
        ])
        .args(extra)
        .output()
        .expect("hil runs")
}

#[test]
fn every_path_a_shell_accepts_works() {
    let dir = scratch("paths");
    let root = root();
    let graphs = root.join("graphs");
    let t = |name: &str| dir.join(name).display().to_string();
    // A bare name, ./ and ../ forms, an absolute path.
    for (cwd, graph, trace) in [
        (graphs.clone(), "quickstart.ron".to_string(), t("bare.csv")),
        (graphs.clone(), "./quickstart.ron".to_string(), t("dot.csv")),
        (
            root.join("params"),
            "../graphs/quickstart.ron".to_string(),
            t("up.csv"),
        ),
        (
            dir.to_path_buf(),
            graphs.join("quickstart.ron").display().to_string(),
            t("abs.csv"),
        ),
    ] {
        let inst = instance("paths");
        let o = run_in(&cwd, &graph, &inst, &["--trace", &trace]);
        assert!(
            o.status.success(),
            "{graph} from {}: {}",
            cwd.display(),
            stderr(&o)
        );
        assert_eq!(Trace::read(Path::new(&trace)).rows.len(), 20);
        assert_clean(&inst);
    }
    // A symbolic link: relative paths inside mean the real file's folder.
    let link = dir.join("linked.ron");
    std::os::unix::fs::symlink(graphs.join("quickstart.ron"), &link).unwrap();
    let inst = instance("paths");
    let o = run_in(&dir, "linked.ron", &inst, &["--trace", &t("link.csv")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    // Spaces in folder and file names; `--trace` relative to the current folder.
    let spaced = dir.join("with spaces");
    std::fs::create_dir_all(&spaced).unwrap();
    let text = std::fs::read_to_string(graphs.join("quickstart.ron"))
        .unwrap()
        .replace("../", "@ROOT@/");
    write_graph(&spaced, "my graph.ron", &text);
    let inst = instance("paths");
    let o = run_in(
        &spaced,
        "my graph.ron",
        &inst,
        &["--trace", "out/relative trace.csv"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        Trace::read(&spaced.join("out/relative trace.csv"))
            .rows
            .len(),
        20,
        "--trace is relative to the current folder"
    );
    assert_clean(&inst);
    // The bad case: a graph that is not there.
    let o = run_in(&dir, "no such graph.ron", &instance("paths"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no such graph.ron:1:1: cannot read this file"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn the_quickstart_runs_at_100_hz_to_5_khz_by_flags_alone() {
    for rate in ["100", "500", "2000", "5000"] {
        let dir = scratch("rate");
        let inst = instance("rate");
        let trace = dir.join("t.csv");
        let o = run(&[
            "run",
            "graphs/quickstart.ron",
            "--mode",
            "lockstep",
            "--rate-hz",
            rate,
            "--duration",
            "0.2",
            "--instance",
            &inst,
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "--rate-hz {rate}: {}", stderr(&o));
        let want = (0.2 * rate.parse::<f64>().unwrap()) as usize;
        assert_eq!(Trace::read(&trace).rows.len(), want);
        assert_clean(&inst);
    }
    // A deadline as a fraction of the period, or as a time.
    for d in ["50%", "0.4ms", "400us"] {
        let inst = instance("rate");
        let dir = scratch("deadline");
        let trace = dir.join("t.csv");
        let o = run(&[
            "run",
            "graphs/quickstart.ron",
            "--mode",
            "lockstep",
            "--cycles",
            "10",
            "--deadline",
            d,
            "--rate-hz",
            "2000",
            "--instance",
            &inst,
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "--deadline {d}: {}", stderr(&o));
        assert_clean(&inst);
    }
}

#[test]
fn a_bad_flag_value_is_named_by_its_flag() {
    let cases: &[(&[&str], &str)] = &[
        (&["--rate-hz", "0"], "--rate-hz must be a rate in Hz"),
        (&["--rate-hz", "-5"], "--rate-hz must be a rate in Hz"),
        (
            &["--deadline", "150%"],
            "--deadline 150% is longer than the period",
        ),
        (
            &["--deadline", "soon"],
            "is not a deadline: give a fraction of the period",
        ),
        (
            &["--deadline", "2ms"],
            "(the graph was checked with --deadline 0.002s from the command line)",
        ),
        (
            &["--cycles", "0"],
            "must be a whole number of cycles, at least 1, got 0",
        ),
        (
            &["--cycles", "-5"],
            "must be a whole number of cycles, at least 1, got -5",
        ),
        (
            &["--priority", "0"],
            "--priority must be a SCHED_FIFO priority 1 to 99",
        ),
        (
            &["--rate-hz", "50"],
            "(the graph was checked with --rate-hz 50 from the command line)",
        ),
    ];
    for (args, says) in cases {
        let inst = instance("flags");
        let mut all = vec!["run", "graphs/quickstart.ron", "--instance", &inst];
        all.extend_from_slice(args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
        assert_clean(&inst);
    }
}

#[test]
fn a_trace_another_run_is_writing_is_refused() {
    let _rt = realtime_lock();
    let dir = scratch("shared");
    let trace = dir.join("shared.csv");
    let a = instance("share-a");
    let first = spawn(&quickstart("realtime", "duration", "30", &a, &trace));
    // Every node up: the recorder has the trace open.
    wait_running(&a);
    let b = instance("share-b");
    let o = run_owned(&quickstart("lockstep", "cycles", "20", &b, &trace));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!(
            "is being written by instance `{a}`; give this run another path with --trace"
        )),
        "{}",
        stderr(&o)
    );
    assert_clean(&b);
    // With a trace of its own it runs beside the first.
    let own = dir.join("own.csv");
    let o = run_owned(&quickstart("lockstep", "cycles", "20", &b, &own));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&b);
    let o = run(&["stop", "--instance", &a]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = first.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&a);
}

#[test]
fn a_missing_file_is_named_at_the_node_that_needs_it() {
    let dir = scratch("missing");
    // Both nodes name the same missing file; the load model is checked first (nodes are
    // checked in the order of their names) and the error points into its own entry.
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 10,
    nodes: {
        "rig": SimRig(params: "no_such_rig.ron"),
        "emulator": LoadModel(rig: "no_such_rig.ron", load: "@ROOT@/loads/fan.ron"),
    },
)"#,
    );
    let o = run(&["check", graph.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains(
            "g.ron:7:36: rig parameter file \"no_such_rig.ron\" of node `emulator` does not exist"
        ),
        "{err}"
    );
    // The good case: the same graph with the file there.
    let text = std::fs::read_to_string(&graph)
        .unwrap()
        .replace("no_such_rig.ron", "@ROOT@/params/rig_emulated_load.ron");
    let good = write_graph(&dir, "good.ron", &text);
    let o = run(&["check", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn binary_garbage_is_called_what_it_is() {
    let dir = scratch("garbage");
    let g = dir.join("garbage.ron");
    std::fs::write(&g, [0xffu8, 0xfe, 0x00, 0x81, 0x13]).unwrap();
    let o = run(&["check", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("garbage.ron:1:1: this file is not text"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("parameter file"), "{}", stderr(&o));
}

#[test]
fn exec_programs_are_found_next_to_the_graph_and_must_be_executable() {
    let dir = scratch("exec");
    let graph = |program: &str| {
        write_graph(
            &dir,
            "g.ron",
            &format!(
                r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 10,
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
        "pass": Exec(program: "{program}", inputs: {{"in": ["u"]}}, outputs: {{"out": ["u"]}}),
    }},
    connections: [(from: "drive.out", to: "pass.in"), (from: "pass.out", to: "rig.u1")],
)"#
            ),
        )
    };
    // A program next to the graph, named without `./`.
    let exe = std::env::current_exe().unwrap();
    let late = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples/late_node");
    std::fs::copy(&late, dir.join("my_node")).unwrap();
    let g = graph("my_node");
    let inst = instance("exec");
    let o = run(&["run", g.to_str().unwrap(), "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    // Not executable: a check error, not a run-time "Permission denied".
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir.join("my_node"), std::fs::Permissions::from_mode(0o644)).unwrap();
    let o = run(&["check", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("is not executable; make it so with `chmod +x`"),
        "{}",
        stderr(&o)
    );
    // Not found: the message says where it looked and how hil's examples are built.
    let g = graph("no_such_node");
    let o = run(&["check", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not found in the graph's folder")
            && stderr(&o).contains("cargo build --release --examples"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn traces_write_whole_numbers_as_such_with_units_beside() {
    let dir = scratch("format");
    let inst = instance("format");
    let trace = dir.join("t.csv");
    let o = run_owned(&quickstart("lockstep", "cycles", "500", &inst, &trace));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&trace);
    let c = t.col("rig.sensors.count1");
    assert!(
        t.rows.iter().all(|r| !r[c].contains('.')),
        "counts are integers"
    );
    assert!(t.rows.iter().any(|r| r[c] != "0"), "the actuator moves");
    for r in &t.rows {
        for v in r {
            let x: f64 = v.parse().unwrap();
            let mut back = String::new();
            hil_runtime::trace::value(&mut back, x);
            assert_eq!(&back, v, "shortest form");
        }
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("t.csv.meta.json")).unwrap())
            .unwrap();
    let unit = |name: &str| {
        meta["columns"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == name)
            .unwrap()["unit"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert_eq!(unit("Vdmf"), "rad/s");
    assert_eq!(unit("rig.sensors.theta1"), "rad");
    assert_eq!(unit("td"), "V");
    assert_eq!(unit("t1"), "A");
    assert_eq!(unit("t"), "s");
    assert_eq!(unit("gen.emulator"), "");
    let names: Vec<String> = meta["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, t.header, "one entry per column, in order");
    // The summary names the trace without `..`.
    assert!(
        stdout(&o).contains(&format!("trace: {}", trace.display())),
        "{}",
        stdout(&o)
    );
}

#[test]
fn priority_is_a_flag_and_is_reported() {
    let inst = instance("prio");
    let dir = scratch("prio");
    let trace = dir.join("t.csv");
    let o = run(&[
        "run",
        "graphs/quickstart.ron",
        "--mode",
        "lockstep",
        "--cycles",
        "20",
        "--priority",
        "10",
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("real-time: SCHED_FIFO priority 10"),
        "the run says what it applied: {err}"
    );
    assert_clean(&inst);
}
