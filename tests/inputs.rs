//! Inputs are never overwritten, empty runs are refused (issue 20, item 6): a trace path
//! that is the graph or a file the graph reads, an unknown trace extension, a trace path
//! that cannot be created, `--cycles 0` and other empty runs are bad input — exit 2, one
//! sentence naming the file, nothing started, the inputs unchanged byte for byte.

mod common;
use common::*;
use std::path::Path;

/// The files of the quickstart graph that a run reads, with their bytes now.
fn snapshot() -> Vec<(String, Vec<u8>)> {
    [
        "graphs/quickstart.ron",
        "params/rig_emulated_load.ron",
        "loads/fan.ron",
    ]
    .iter()
    .map(|p| (p.to_string(), std::fs::read(root().join(p)).unwrap()))
    .collect()
}

/// Runs the quickstart in lockstep for 10 cycles with `--trace trace`; asserts exit 2 with
/// one line naming `names` (and containing `says`), nothing left behind, the inputs
/// unchanged.
fn refused(tag: &str, trace: &str, names: &str, says: &str) {
    let before = snapshot();
    let inst = instance(tag);
    let o = run(&[
        "run",
        "graphs/quickstart.ron",
        "--mode",
        "lockstep",
        "--cycles",
        "10",
        "--instance",
        &inst,
        "--trace",
        trace,
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
    assert!(err.contains(names) && err.contains(says), "{err}");
    assert!(!err.contains("summary"), "nothing ran: {err}");
    assert_eq!(snapshot(), before, "the inputs are unchanged");
    assert_clean(&inst);
}

#[test]
fn a_trace_over_the_graph_file_is_refused() {
    refused(
        "in-graph",
        "graphs/quickstart.ron",
        "graphs/quickstart.ron",
        "the graph file itself",
    );
    // The same file under another name.
    let root = root().display().to_string();
    refused(
        "in-graph2",
        &format!("{root}/graphs/../graphs/./quickstart.ron"),
        "quickstart.ron",
        "the graph file itself",
    );
}

#[test]
fn a_trace_over_a_file_the_graph_reads_is_refused() {
    refused(
        "in-params",
        "params/rig_emulated_load.ron",
        "params/rig_emulated_load.ron",
        "a file the graph reads",
    );
    refused(
        "in-load",
        "loads/fan.ron",
        "loads/fan.ron",
        "a file the graph reads",
    );
}

/// Copies the folder `name` of the repository into `dir`.
fn copy_folder(name: &str, dir: &Path) {
    std::fs::create_dir_all(dir.join(name)).unwrap();
    for e in std::fs::read_dir(root().join(name)).unwrap().flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), dir.join(name).join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn a_recorder_path_over_an_input_is_refused() {
    let dir = scratch("in-rec");
    // A copy of the rig's files: the rig file names its parts, and one of them names a
    // load file in another folder (read two files deep).
    copy_folder("params", &dir);
    copy_folder("loads", &dir);
    let text = |recorder: &str| {
        format!(
            r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 10,
    nodes: {{
        "rig": SimRig(params: "params/rig_real_load.ron"),
        "drive": Stimulus(signal: Constant(value: 1.0)),
        "recorder": Recorder(path: "{recorder}"),
    }},
    connections: [(from: "drive.out", to: "rig.u1")],
    record: (ports: ["rig.sensors"]),
)"#
        )
    };
    let graph = write_graph(&dir, "g.ron", &text("out/ok.csv"));
    let inst = instance("in-rec");
    // The graph runs as it is.
    let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let load = dir.join("loads/parker_rotor.ron");
    let before = std::fs::read(&load).unwrap();
    for (recorder, says) in [
        (
            "loads/parker_rotor.ron",
            "parker_rotor.ron, a file the graph reads",
        ),
        (
            "params/rig_real_load.ron",
            "rig_real_load.ron, a file the graph reads",
        ),
        ("g.ron", "g.ron would overwrite the graph file itself"),
    ] {
        let written = text(recorder);
        std::fs::write(&graph, &written).unwrap();
        let o = run(&["run", graph.to_str().unwrap(), "--instance", &inst]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{recorder}: {err}");
        assert!(
            err.contains("the recorder's `path`") && err.contains(says),
            "{recorder}: {err}"
        );
        assert_eq!(std::fs::read_to_string(&graph).unwrap(), written);
        assert_eq!(std::fs::read(&load).unwrap(), before);
        assert_clean(&inst);
    }
}

#[test]
fn an_unknown_trace_extension_is_refused() {
    let dir = scratch("in-ext");
    let t = dir.join("x.parquet");
    refused("in-ext", t.to_str().unwrap(), "x.parquet", "`.csv`");
    refused("in-ext2", t.to_str().unwrap(), "x.parquet", "`.mf4`");
    assert!(!t.exists(), "nothing written");
}

#[test]
fn a_trace_that_cannot_be_created_is_refused() {
    let dir = scratch("in-create");
    refused(
        "in-proc",
        "/proc/version",
        "/proc/version",
        "unknown extension",
    );
    refused(
        "in-proc2",
        "/proc/hil-nothing/x.csv",
        "/proc/hil-nothing",
        "cannot be made",
    );
    refused(
        "in-proc3",
        "/proc/version.csv",
        "/proc/version.csv",
        "cannot be written",
    );
    let folder = dir.join("t.csv");
    std::fs::create_dir(&folder).unwrap();
    refused("in-dir", folder.to_str().unwrap(), "t.csv", "is a folder");
    // A folder that cannot be made: its parent is a file.
    let file = dir.join("plain");
    std::fs::write(&file, "x").unwrap();
    let under = file.join("t.csv");
    refused(
        "in-file",
        under.to_str().unwrap(),
        "plain",
        "cannot be made",
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}

#[test]
fn empty_runs_are_refused() {
    let inst = instance("in-empty");
    for args in [
        &["run", "graphs/quickstart.ron", "--cycles", "0"][..],
        &["run", "graphs/quickstart.ron", "--duration", "0"],
        &["run", "graphs/quickstart.ron", "--duration", "0.0001"],
        &["bench", "--cycles", "0", "--quick"],
        &["bench", "graphs/quickstart.ron", "--cycles", "0"],
    ] {
        let mut a = args.to_vec();
        a.extend(["--instance", &inst]);
        let o = run(&a);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("cycle") || err.contains("duration"),
            "{args:?}: {err}"
        );
        assert!(!stdout(&o).contains("Hz"), "{args:?}: nothing measured");
    }
    // In a graph file: `cycles: 0` names its place.
    let dir = scratch("in-empty");
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 1000.0,
    mode: Lockstep,
    cycles: 0,
    nodes: {"drive": Stimulus(signal: Constant(value: 1.0))},
)"#,
    );
    let o = run(&["check", graph.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("g.ron:4:5: `cycles` must be"), "{err}");
    assert_clean(&inst);
    assert!(!Path::new(&format!("/dev/shm/iox2_{inst}_")).exists());
}

/// A pacing `hil bench` cannot measure, and a graph's pacing that does not exist, are
/// refused with exit 2 naming what would be valid, before anything runs.
#[test]
fn unknown_pacings_are_refused() {
    let inst = instance("in-pacing");
    for (args, valid) in [
        (
            &["bench", "--quick", "--pacing", "lockstep"][..],
            "give realtime or driver-clocked",
        ),
        (
            &["run", "graphs/quickstart.ron", "--mode", "clocked"],
            "driver-clocked",
        ),
        (
            &["bench", "--quick", "--node-cpus", "drivr=0"],
            "the graph's nodes are driver, model",
        ),
        (
            &["bench", "--quick", "--node-cpus", "driver:0"],
            "NODE=CPU entries such as driver=0,model=1",
        ),
    ] {
        let mut a = args.to_vec();
        a.extend(["--instance", &inst]);
        let o = run(&a);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(valid), "{args:?}: {err}");
        assert!(!stdout(&o).contains("Hz"), "{args:?}: nothing measured");
    }
    let dir = scratch("in-pacing");
    let graph = write_graph(
        &dir,
        "g.ron",
        r#"Graph(
    rate_hz: 1000.0,
    pacing: DriverClock,
    nodes: {"drive": Stimulus(signal: Constant(value: 1.0))},
)"#,
    );
    let o = run(&["check", graph.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("g.ron:3:13: unknown variant `DriverClock`")
            && err.contains("`DriverClocked`"),
        "{err}"
    );
    // A driver that is a program of the user's cannot keep the cycle's clock.
    let graph = write_graph(
        &dir,
        "p.ron",
        r#"Graph(
    rate_hz: 1000.0,
    pacing: DriverClocked,
    nodes: {"io": Exec(program: "true", driver: true, outputs: {"out": ["x"]})},
)"#,
    );
    let o = run(&["check", graph.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("p.ron:3:5: `DriverClocked` needs drivers of built-in kinds")
            && err.contains("driver `io`")
            && err.contains("use `Realtime`"),
        "{err}"
    );
    assert_clean(&inst);
}
