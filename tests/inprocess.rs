//! The in-process lockstep executor gives byte for byte the trace of the graph's processes
//! (over 600 cycles) for every graph of built-in kinds in graphs/, and so do the processes
//! under `--wait hybrid` (three graphs); it refuses what it cannot run. The long lockstep
//! runs of other tests (emulation fidelity, identification) run in-process on the strength
//! of this.

mod common;
use common::*;

/// Cycles compared per graph: every step of a cycle, the start-up and the estimators'
/// first samples are in them; a multi-process lockstep run costs a process hop per node
/// and cycle, which a loaded machine makes milliseconds.
const CYCLES: &str = "600";

/// The graphs whose processes also run under `--wait hybrid`.
const HYBRID: [&str; 3] = ["quickstart", "paper_emulated_load", "fan_emulated_load"];

#[test]
fn in_process_traces_are_byte_identical_to_the_processes() {
    let dir = scratch("inproc");
    let (mut compared, mut hybrids) = (0, 0);
    let mut names: Vec<_> = std::fs::read_dir(root().join("graphs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    names.sort();
    for g in names {
        let text = std::fs::read_to_string(&g).unwrap();
        // Programs of their own and hardware: not for this executor (see the test below).
        if text.contains("Exec(")
            || text.contains("Pa228Rig(")
            || text.contains("../out/parker_identified")
            || text.contains("../out/rig_calibrated")
        {
            continue;
        }
        let stem = g.file_stem().unwrap().to_string_lossy().to_string();
        let (a, b, c) = (
            dir.join(format!("{stem}.proc.csv")),
            dir.join(format!("{stem}.inproc.csv")),
            dir.join(format!("{stem}.hybrid.csv")),
        );
        // The processes under the graph's own waits and in one process; for three graphs
        // also the processes under `--wait hybrid` (how a process waits must not change
        // what it computes).
        let hybrid = HYBRID.contains(&stem.as_str());
        let mut runs: Vec<(&std::path::PathBuf, &[&str])> =
            vec![(&a, &[]), (&b, &["--in-process"])];
        if hybrid {
            runs.push((&c, &["--wait", "hybrid"]));
        }
        for (trace, extra) in runs {
            let inst = instance("inproc");
            let mut args = vec![
                "run".to_string(),
                g.display().to_string(),
                "--mode".into(),
                "lockstep".into(),
                "--cycles".into(),
                CYCLES.into(),
                "--instance".into(),
                inst.clone(),
                "--trace".into(),
                trace.display().to_string(),
            ];
            args.extend(extra.iter().map(|x| x.to_string()));
            let o = run_owned(&args);
            assert!(o.status.success(), "{stem} {extra:?}: {}", stderr(&o));
            assert_clean(&inst);
        }
        assert!(
            std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
            "{stem}: the in-process trace differs"
        );
        assert!(
            !hybrid || std::fs::read(&a).unwrap() == std::fs::read(&c).unwrap(),
            "{stem}: the trace under --wait hybrid differs"
        );
        compared += 1;
        hybrids += hybrid as usize;
    }
    assert!(compared >= 20, "only {compared} graphs compared");
    assert_eq!(hybrids, HYBRID.len(), "a graph of HYBRID is not in graphs/");
}

#[test]
fn what_the_in_process_executor_cannot_run_is_refused() {
    let inst = instance("inproc-no");
    let o = run(&[
        "run",
        "graphs/user_node.ron",
        "--in-process",
        "--instance",
        &inst,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("runs only as a process of its own"),
        "{}",
        stderr(&o)
    );
    let o = run(&[
        "run",
        "graphs/quickstart.ron",
        "--mode",
        "realtime",
        "--in-process",
        "--instance",
        &inst,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("lockstep only"), "{}", stderr(&o));
    assert_clean(&inst);
}
