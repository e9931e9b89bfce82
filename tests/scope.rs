//! `hil scope` against real runs: a snapshot holds the same values as the run's own trace
//! for the same cycles (across a hot swap too), a scope attached leaves a lockstep trace
//! byte-identical, a PNG snapshot is written, the live view draws cycles in a terminal and
//! quits on Ctrl-C, an interrupted scope leaves none of its iceoryx2 files behind, and bad
//! input is refused (exit 2) while a missing instance is a runtime failure (exit 1).

mod common;
use common::*;
use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// `hil scope --instance INST --wait 30 ARGS...`.
fn scope(inst: &str, args: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = ["scope", "--instance", inst, "--wait", "30"]
        .map(String::from)
        .to_vec();
    v.extend(args.iter().map(|s| s.to_string()));
    v
}

/// Compares a lockstep run's snapshot `s` with its trace `t` cell by cell: the cycles
/// follow each other, and every cycle the scope got (no `NaN`: it did not fall behind) has
/// the trace's text in every column. Gives the cycles compared and the emulator
/// generations seen in them.
fn compare_with_trace(s: &Trace, t: &Trace) -> (usize, std::collections::BTreeSet<String>) {
    let (kc, miss, gen_col) = (t.col("cycle"), t.col("flags.miss"), t.col("gen.emulator"));
    let first: u64 = t.rows[0][kc].parse().unwrap();
    let c0: u64 = s.rows[0][0].parse().unwrap();
    let mut compared = 0;
    let mut generations = std::collections::BTreeSet::new();
    for (i, row) in s.rows.iter().enumerate() {
        let c: u64 = row[0].parse().unwrap();
        assert_eq!(c, c0 + i as u64, "consecutive cycles");
        let tr = &t.rows[(c - first) as usize];
        assert_eq!(tr[kc], row[0], "the trace has one row per cycle");
        assert_eq!(tr[miss], "0", "lockstep misses no cycle");
        if row.iter().any(|v| v == "NaN") {
            continue;
        }
        generations.insert(tr[gen_col].clone());
        for (j, name) in s.header.iter().enumerate().skip(1) {
            assert_eq!(
                row[j],
                tr[t.col(name)],
                "cycle {c}, {name}: snapshot vs trace"
            );
        }
        compared += 1;
    }
    (compared, generations)
}

#[test]
fn a_scope_attached_leaves_the_lockstep_trace_byte_identical() {
    let dir = scratch("scope-det");
    // Without a scope.
    let inst = instance("scope-det");
    let alone = dir.join("alone.csv");
    let o = run_owned(&quickstart("lockstep", "duration", "3", &inst, &alone));
    assert!(o.status.success(), "run alone: {}", stderr(&o));
    assert_clean(&inst);

    // With a scope waiting for the instance, attached from its start-up on.
    let inst = instance("scope-det");
    let watched = dir.join("watched.csv");
    let snap = dir.join("snap.csv");
    let signals = ["Vdmf", "rig.sensors.count1", "emulator.cmd.i", "t1"];
    let mut args = vec!["--snapshot", "1000", "--out", snap.to_str().unwrap()];
    args.extend(signals);
    let scope_child = spawn(&scope(&inst, &args));
    let o = run_owned(&quickstart("lockstep", "duration", "3", &inst, &watched));
    assert!(o.status.success(), "run watched: {}", stderr(&o));
    let so = scope_child.wait_with_output().unwrap();
    assert!(so.status.success(), "scope: {}", stderr(&so));
    assert_clean(&inst);

    let (a, b) = (
        std::fs::read(&alone).unwrap(),
        std::fs::read(&watched).unwrap(),
    );
    assert_eq!(a.len(), b.len(), "trace lengths with and without the scope");
    assert!(a == b, "the scope changed the lockstep trace");

    // And the scope saw the run's values: consecutive cycles, each as in the trace.
    let (s, t) = (Trace::read(&snap), Trace::read(&watched));
    assert_eq!(s.rows.len(), 1000);
    let (compared, _) = compare_with_trace(&s, &t);
    assert!(compared > 900, "only {compared} of 1000 cycles compared");
}

#[test]
fn a_snapshot_holds_the_traces_values_for_the_same_cycles_across_a_hot_swap() {
    let dir = scratch("scope-csv");
    let inst = instance("scope-csv");
    let trace = dir.join("run.csv");
    let snap = dir.join("snap.csv");
    let run_child = spawn_endless(&inst, &trace);
    // Named columns and node.port.signal names; the emulator is swapped during the snapshot.
    let signals = [
        "Vdmf",
        "t1",
        "rig.sensors.omega2",
        "rig.sensors.count1",
        "emulator.cmd.i",
        "drive.out.u",
    ];
    let mut args = vec!["--snapshot", "20000", "--out", snap.to_str().unwrap()];
    args.extend(signals);
    let scope_child = spawn(&scope(&inst, &args));
    wait_cycles(&inst, 1000);
    let o = run(&[
        "swap",
        "emulator",
        "--spec",
        "loads/parker_rotor.ron",
        "--instance",
        &inst,
        "--warmup",
        "100",
        "--json",
    ]);
    assert!(o.status.success(), "swap: {}", stderr(&o));
    let swap: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let k = swap["cycle"].as_u64().unwrap();
    let so = scope_child.wait_with_output().unwrap();
    assert!(so.status.success(), "scope: {}", stderr(&so));
    let ro = stop(&inst, run_child);
    assert!(ro.status.success(), "run: {}", stderr(&ro));
    assert_clean(&inst);

    let s = Trace::read(&snap);
    let mut header = vec!["cycle", "t"];
    header.extend(signals);
    assert_eq!(s.header, header);
    assert_eq!(s.rows.len(), 20000);
    let cycles: Vec<u64> = s.rows.iter().map(|r| r[0].parse().unwrap()).collect();
    assert!(
        cycles.windows(2).all(|w| w[1] == w[0] + 1),
        "consecutive cycles"
    );
    assert!(
        cycles[0] < k && k < cycles[19999],
        "the swap at cycle {k} falls inside the snapshot {}..={}",
        cycles[0],
        cycles[19999]
    );

    let (compared, generations) = compare_with_trace(&s, &Trace::read(&trace));
    assert!(
        compared > 18_000,
        "only {compared} of 20000 cycles compared"
    );
    assert_eq!(
        generations.into_iter().collect::<Vec<_>>(),
        ["1", "2"],
        "both generations of the emulator were compared"
    );
}

#[test]
fn against_a_lockstep_run_a_png_is_written_and_bad_names_are_refused() {
    let dir = scratch("scope-png");
    let inst = instance("scope-png");
    let trace = dir.join("run.csv");
    let png = dir.join("snap.png");
    let child = spawn_endless(&inst, &trace);
    let o = run_owned(&scope(
        &inst,
        &[
            "--snapshot",
            "2000",
            "--out",
            png.to_str().unwrap(),
            "Vdmf",
            "rig.applied.u1",
        ],
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("cycles"), "{}", stdout(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.len() > 10_000, "PNG of {} bytes", bytes.len());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

    // Unknown names: exit 2, naming the name and listing the valid ones.
    for bad in ["rig.sensors.omega9", "Vdmff", "nosuch.port.x", "rig"] {
        let o = run_owned(&scope(
            &inst,
            &["--snapshot", "10", "--out", "x.csv", "Vdmf", bad],
        ));
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(&format!("`{bad}`")), "{e}");
        assert!(
            e.contains("rig.sensors.omega1") && e.contains("Vdmf") && e.contains("drive.out.u"),
            "the valid names are listed: {e}"
        );
    }

    // Interrupted (SIGINT) in the middle of a long snapshot: exit 130, the cycles so far
    // written, and the run's iceoryx2 files exactly as before the scope attached.
    let before = files_of(&inst);
    let part = dir.join("part.csv");
    let long = spawn(&scope(
        &inst,
        &[
            "--snapshot",
            "100000000",
            "--out",
            part.to_str().unwrap(),
            "Vdmf",
        ],
    ));
    // The cycle reports and rig.sensors (Vdmf).
    wait_attached(&inst, &before, 2);
    // Cycles flow past the attached scope before it is interrupted.
    wait_more_cycles(&inst, 2000);
    // SAFETY: kill(2) on the pid of a child we started and have not yet waited for.
    assert_eq!(unsafe { libc::kill(long.id() as i32, libc::SIGINT) }, 0);
    let lo = long.wait_with_output().unwrap();
    assert_eq!(lo.status.code(), Some(130), "{}", stderr(&lo));
    assert!(
        Trace::read(&part).rows.len() > 10,
        "the cycles so far are written: {}",
        stderr(&lo)
    );
    wait_files_back(&inst, &before, "the scope");

    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}

#[test]
fn no_such_instance_is_exit_1_and_bad_arguments_exit_2() {
    let dir = scratch("scope-bad");
    let out = dir.join("x.csv");
    let out = out.to_str().unwrap();
    let inst = instance("scope-none");
    let o = run(&[
        "scope",
        "--instance",
        &inst,
        "--snapshot",
        "5",
        "--out",
        out,
        "Vdmf",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("no instance `{inst}` is running")),
        "{}",
        stderr(&o)
    );
    assert!(!Path::new(out).exists());
    for (args, says) in [
        (vec!["--snapshot", "5", "--out", "x.txt"], ".csv or .png"),
        (
            vec!["--snapshot", "5", "--out", out, "--window", "0"],
            "--window",
        ),
        (vec!["--snapshot", "0", "--out", out], "--snapshot"),
        (vec!["--snapshot", "5"], "--out"),
        (vec![], "terminal"),
        (
            vec!["--snapshot", "5", "--out", out, "--instance", "a/b"],
            "--instance",
        ),
    ] {
        let mut a = vec!["scope", "Vdmf"];
        a.extend(args.iter());
        let o = run(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{a:?}: {}", stderr(&o));
    }
}

/// A pseudo-terminal of `cols` × `rows`: (master, slave).
fn pty(cols: u16, rows: u16) -> (std::fs::File, OwnedFd) {
    let (mut master, mut slave) = (0, 0);
    let ws = libc::winsize {
        ws_row: rows,
        ws_col: cols,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two descriptors we then own; the name pointer may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &ws,
        )
    };
    assert_eq!(rc, 0, "openpty");
    // Not inherited by the processes the test starts: a scope holding the master itself
    // would block writing to a terminal nobody reads once the test is gone.
    for fd in [master, slave] {
        // SAFETY: fcntl on descriptors openpty has just given us.
        assert_eq!(
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) },
            0
        );
    }
    // SAFETY: both descriptors are fresh and owned by nobody else.
    unsafe {
        (
            std::fs::File::from_raw_fd(master),
            OwnedFd::from_raw_fd(slave),
        )
    }
}

#[test]
fn the_live_view_draws_cycles_in_a_terminal_and_quits_on_ctrl_c_leaving_nothing() {
    let dir = scratch("scope-tui");
    let inst = instance("scope-tui");
    let trace = dir.join("run.csv");
    let child = spawn_endless(&inst, &trace);
    wait_cycles(&inst, 100);
    let before = files_of(&inst);
    let (mut master, slave) = pty(120, 40);
    let mut view = hil()
        .args(scope(
            &inst,
            &["Vdmf", "rig.sensors.omega2", "--window", "2"],
        ))
        .current_dir(root())
        .stdin(Stdio::from(slave.try_clone().unwrap()))
        .stdout(Stdio::from(slave.try_clone().unwrap()))
        .stderr(Stdio::from(slave))
        .spawn()
        .unwrap();
    track(&view);
    let mut reader = master.try_clone().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let mut screen = String::new();
    let until = Instant::now() + Duration::from_secs(30);
    // The header names the instance and a cycle; the table the signals with their unit.
    // (ratatui moves the cursor over blanks, so words are looked for one by one; `misses`
    // is drawn only once cycles have come.)
    while !(screen.contains(&inst) && screen.contains("misses") && screen.contains("rad/s")) {
        assert!(
            Instant::now() < until,
            "the view never showed cycles: {screen:?}"
        );
        if let Ok(b) = rx.recv_timeout(Duration::from_millis(100)) {
            screen.push_str(&String::from_utf8_lossy(&b));
        }
    }
    // Ctrl-C as the terminal sends it in raw mode.
    master.write_all(b"\x03").unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = view.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < until, "Ctrl-C did not quit the view");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
    wait_files_back(&inst, &before, "the scope");
    // The run went on without the scope.
    let o = run(&["status", "--instance", &inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = stop(&inst, child);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
}
