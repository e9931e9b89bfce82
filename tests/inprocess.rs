//! The in-process lockstep executor gives byte for byte the trace of the graph's processes
//! (over 1000 cycles) for every graph of built-in kinds in graphs/, and so do the processes
//! under `--wait hybrid`; it refuses what it cannot run. The long lockstep runs of other
//! tests (emulation fidelity, identification) run in-process on the strength of this.

mod common;
use common::*;

#[test]
fn in_process_traces_are_byte_identical_to_the_processes() {
    let dir = scratch("inproc");
    let mut compared = 0;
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
        {
            continue;
        }
        let stem = g.file_stem().unwrap().to_string_lossy().to_string();
        let (a, b, c) = (
            dir.join(format!("{stem}.proc.csv")),
            dir.join(format!("{stem}.inproc.csv")),
            dir.join(format!("{stem}.hybrid.csv")),
        );
        // The processes under the graph's own waits, in one process, and under `--wait
        // hybrid` (how a process waits must not change what it computes).
        let runs: [(&std::path::PathBuf, &[&str]); 3] = [
            (&a, &[]),
            (&b, &["--in-process"]),
            (&c, &["--wait", "hybrid"]),
        ];
        for (trace, extra) in runs {
            let inst = instance("inproc");
            let mut args = vec![
                "run".to_string(),
                g.display().to_string(),
                "--mode".into(),
                "lockstep".into(),
                "--cycles".into(),
                "1000".into(),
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
            std::fs::read(&a).unwrap() == std::fs::read(&c).unwrap(),
            "{stem}: the trace under --wait hybrid differs"
        );
        compared += 1;
    }
    assert!(compared >= 6, "only {compared} graphs compared");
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
