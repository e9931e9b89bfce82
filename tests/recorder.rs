//! The recorder rides out a stall of its buffer's length without losing a row, marks every
//! cycle it could not record (`flags.lost` = 1, NaN values, the cycle column contiguous),
//! counts them in the summary, its JSON, the CSV sidecar and the MDF comment; the tools skip
//! those rows and say so; a full disk ends the run naming the recorder and the trace file.

mod common;
use common::*;
use std::path::Path;
use std::time::Duration;

/// The pid of node `node` of the running instance `inst`, from `hil status --json`.
fn pid_of(inst: &str, node: &str) -> i32 {
    let s = wait_running(inst);
    s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == node)
        .and_then(|n| n["pid"].as_u64())
        .unwrap_or_else(|| panic!("no pid of `{node}` in the status: {s}")) as i32
}

/// Runs `args` in the background, stops its recorder with SIGSTOP for 2 s once every node is
/// active, continues it, and returns the run's output.
fn run_with_stalled_recorder(args: &[String], inst: &str) -> std::process::Output {
    let child = spawn(args);
    let pid = pid_of(inst, "recorder");
    // SAFETY: signals to the recorder process of the run this test started.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs(2));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let o = child.wait_with_output().unwrap();
    assert_clean(inst);
    o
}

/// The rig, a chirp and the fan emulator at `rate` Hz for `duration` s, recorded with a
/// `buffer` of that many seconds.
fn graph(dir: &Path, rate: f64, duration: f64, buffer: f64) -> std::path::PathBuf {
    write_graph(
        dir,
        "stall.ron",
        &format!(
            r#"Graph(
    rate_hz: {rate:?},
    mode: Realtime,
    duration: {duration:?},
    overrun: (policy: Warn, grace_cycles: 50),
    nodes: {{
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Chirp(f0: 0.5, f1: 20.0, duration: 10.0, amplitude: 1.0, offset: 0.5)),
        "emulator": LoadModel(
            rig: "@ROOT@/params/rig_emulated_load.ron",
            load: "@ROOT@/loads/fan.ron",
            law: InverseDynamics(estimator: FilteredDifference(cutoff_hz: 40.0)),
        ),
        "recorder": Recorder(path: "stall.csv", buffer: {buffer:?}),
    }},
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["drive.out", "rig.sensors", "emulator.cmd"], columns: {{"Vdmf": "rig.sensors.omega1"}}),
)"#
        ),
    )
}

/// The values of column `name` of an MDF trace.
fn mdf_column(t: &hil_mdf4::Table, name: &str) -> Vec<f64> {
    t.column(name)
        .unwrap_or_else(|| panic!("no channel {name}"))
        .values
        .clone()
}

/// A recorder stopped for 2 s at 1 kHz (its default buffer holds 10 s) loses no row: every
/// cycle is in the trace, none is flagged lost, and the counts say 0.
#[test]
fn a_recorder_stopped_for_2_s_at_1_khz_loses_no_row() {
    let _rt = realtime_lock();
    let dir = scratch("rec-stall");
    let inst = instance("rec-stall");
    let trace = dir.join("stall.csv");
    let json = dir.join("summary.json");
    let mut args = quickstart("realtime", "duration", "6", &inst, &trace);
    args.extend(["--summary-json".into(), json.display().to_string()]);
    let o = run_with_stalled_recorder(&args, &inst);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&json);
    let t = Trace::read(&trace);
    // A row for every cycle run: no gap but the cycles a stall of the machine skipped.
    rows_by_cycle(&t, &s);
    assert_eq!(t.cycles_where("flags.lost"), Vec::<u64>::new());
    assert_eq!(s["lost_rows"], 0, "{s}");
    assert_eq!(s["lost_samples"], 0, "{s}");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(hil_runtime::recorder::meta_path(&trace)).unwrap(),
    )
    .unwrap();
    assert_eq!(meta["lost_rows"], 0);
    assert_eq!(meta["rows"], t.rows.len() as u64);
    assert!(!stderr(&o).contains("fell behind"), "{}", stderr(&o));
}

/// A recorder stopped for 2 s with a buffer of 0.5 s (200 Hz) marks the cycles it lost: the
/// rows stay contiguous, the rows with `flags.lost` = 1 are as many as the summary's (JSON
/// and text), the sidecar's and the MDF comment's `lost_rows`, they hold NaN, and the tools
/// read the traces and say how many rows they skipped.
#[test]
fn a_recorder_stopped_longer_than_its_buffer_marks_the_lost_cycles() {
    let _rt = realtime_lock();
    let dir = scratch("rec-lost");
    let g = graph(&dir, 200.0, 6.0, 0.5);
    for ext in ["csv", "mf4"] {
        let inst = instance("rec-lost");
        let trace = dir.join(format!("lost.{ext}"));
        let json = dir.join(format!("lost-{ext}.json"));
        let args: Vec<String> = [
            "run",
            g.to_str().unwrap(),
            "--instance",
            &inst,
            "--trace",
            trace.to_str().unwrap(),
            "--summary-json",
            json.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec();
        let o = run_with_stalled_recorder(&args, &inst);
        let err = stderr(&o);
        assert!(o.status.success(), "{err}");
        let s = summary(&json);
        let lost_rows = s["lost_rows"].as_u64().unwrap();
        // 2 s at 200 Hz is 400 cycles, of which the buffer holds 100.
        assert!(lost_rows > 0, "{ext}: nothing lost: {s}");
        assert!(s["lost_samples"].as_u64().unwrap() >= lost_rows, "{s}");
        assert!(
            stdout(&o).contains(&format!("lost by the recorder: {lost_rows} rows")),
            "{}",
            stdout(&o)
        );
        assert!(
            err.contains(&format!(
                "{lost_rows} rows lost, written with flags.lost = 1"
            )),
            "{err}"
        );
        let (cycle, lost, signals): (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) = if ext == "csv" {
            let t = Trace::read(&trace);
            let cols: Vec<usize> = t
                .signal_columns()
                .into_iter()
                .filter(|&c| t.header[c] != "cycle" && t.header[c] != "t")
                .collect();
            let rows = t
                .rows
                .iter()
                .map(|r| cols.iter().map(|&c| r[c].parse().unwrap()).collect())
                .collect();
            let meta: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(hil_runtime::recorder::meta_path(&trace)).unwrap(),
            )
            .unwrap();
            assert_eq!(meta["lost_rows"], lost_rows, "{meta}");
            assert_eq!(meta["lost_samples"], s["lost_samples"], "{meta}");
            (t.values("cycle"), t.values("flags.lost"), rows)
        } else {
            let t = hil_mdf4::read(&trace).unwrap();
            assert_eq!(
                t.comment.get("lost_rows"),
                Some(lost_rows.to_string().as_str())
            );
            let names: Vec<String> = t
                .columns
                .iter()
                .map(|c| c.name.clone())
                .filter(|n| {
                    !n.starts_with("flags.") && !n.starts_with("gen.") && n != "cycle" && n != "t"
                })
                .collect();
            let cols: Vec<Vec<f64>> = names.iter().map(|n| mdf_column(&t, n)).collect();
            let rows = (0..t.rows())
                .map(|k| cols.iter().map(|c| c[k]).collect())
                .collect();
            (mdf_column(&t, "cycle"), mdf_column(&t, "flags.lost"), rows)
        };
        // A row for every cycle run, lost or not: the only gaps are cycles a stall of the
        // machine made the supervisor skip (never run). A skip whose report the recorder
        // lost too cannot be told from lost cycles: those have lost rows instead of a gap.
        let skipped = s["skipped_cycles"].as_u64().unwrap_or(0);
        let gaps = cycle.windows(2).map(|w| w[1] - w[0] - 1.0).sum::<f64>() as u64;
        assert!(
            gaps <= skipped,
            "{ext}: a gap of {gaps} cycles, {skipped} skipped"
        );
        // A stall at the very end skips cycles with no row after them (counted all the
        // same): they are skipped, not lost.
        let tail = s["cycles"].as_u64().unwrap() - 1 - *cycle.last().unwrap() as u64;
        assert!(
            gaps + tail <= skipped,
            "{ext}: a tail of {tail} cycles, {skipped} skipped"
        );
        assert_eq!(
            cycle.len() as u64 + gaps + tail,
            s["cycles"].as_u64().unwrap(),
            "{ext}: a row for every cycle run"
        );
        let flagged: Vec<usize> = (0..lost.len()).filter(|&k| lost[k] == 1.0).collect();
        assert_eq!(flagged.len() as u64, lost_rows, "{ext}");
        assert!(
            flagged
                .iter()
                .all(|&k| signals[k].iter().any(|v| v.is_nan())),
            "{ext}: a row flagged lost holds all its values"
        );
        assert!(
            flagged
                .iter()
                .any(|&k| signals[k].iter().all(|v| v.is_nan())),
            "{ext}: no wholly lost row"
        );
        // The tools skip the lost rows and say how many.
        let svg = dir.join(format!("lost-{ext}.svg"));
        let p = trace.to_str().unwrap();
        for args in [
            vec!["plot", p, "-o", svg.to_str().unwrap()],
            vec!["compare", p, p, "--signal", "Vdmf"],
        ] {
            let o = run(&args);
            assert!(o.status.success(), "{args:?}: {}", stderr(&o));
            assert!(
                stderr(&o).contains(&format!("skipped {lost_rows} rows the recorder lost")),
                "{args:?}: {}",
                stderr(&o)
            );
        }
    }
}

/// Every tool reads a trace with lost rows (a lockstep trace with 100 rows marked lost as
/// the recorder marks them, at its start), says that it skipped them, and computes without
/// them; `hil identify`, which needs uniform samples, names the gap of lost rows in the
/// middle of a trace (exit 2).
#[test]
fn the_tools_skip_lost_rows_and_say_how_many() {
    let dir = scratch("rec-tools");
    let inst = instance("rec-tools");
    let full = dir.join("full.csv");
    let o = run_owned(&quickstart("lockstep", "cycles", "4000", &inst, &full));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let lost = dir.join("lost.csv");
    let gap = dir.join("gap.csv");
    mark_lost(&full, &lost, 1..101);
    mark_lost(&full, &gap, 1001..1101);
    let (f, l) = (full.to_str().unwrap(), lost.to_str().unwrap());
    let svg = dir.join("lost.svg");
    let rig = root().join("params/rig_emulated_load.ron");
    let rig = rig.to_str().unwrap();
    let identify = |trace: &str| -> std::process::Output {
        run(&[
            "identify",
            "--trace",
            trace,
            "--current",
            "rig.sensors.i1",
            "--angle",
            "rig.sensors.theta1",
            "--rig",
            rig,
        ])
    };
    let outputs = [
        run(&["compare", f, l]),
        run(&["plot", l, "-o", svg.to_str().unwrap()]),
        identify(l),
        run(&[
            "impedance",
            l,
            "--j1",
            "3.2e-6",
            "--jl",
            "5e-6",
            "--freqs",
            "2,5",
        ]),
    ];
    for o in &outputs {
        let err = stderr(o);
        assert!(o.status.success(), "{err}");
        assert!(err.contains("skipped 100 rows the recorder lost"), "{err}");
        assert!(!stdout(o).contains("NaN"), "{}", stdout(o));
    }
    let o = identify(gap.to_str().unwrap());
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("skipped 100 rows the recorder lost"), "{err}");
    assert!(err.contains("gap.csv:1102:"), "{err}");
}

/// Copies the CSV trace `from` (and its sidecar) to `to` with the data rows `rows` (0-based
/// file lines) marked as the recorder marks a lost cycle.
fn mark_lost(from: &Path, to: &Path, rows: std::ops::Range<usize>) {
    let text = std::fs::read_to_string(from).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let lost_col = header.iter().position(|h| *h == "flags.lost").unwrap();
    let width = header.len();
    for line in &mut lines[rows] {
        let cells: Vec<String> = line
            .split(',')
            .enumerate()
            .map(|(i, c)| match i {
                0 | 1 => c.to_string(),
                i if i == lost_col => "1".into(),
                _ => "NaN".into(),
            })
            .collect();
        assert_eq!(cells.len(), width);
        *line = cells.join(",");
    }
    std::fs::write(to, lines.join("\n") + "\n").unwrap();
    std::fs::copy(
        hil_runtime::recorder::meta_path(from),
        hil_runtime::recorder::meta_path(to),
    )
    .unwrap();
}

/// A tmpfs of 256 KiB mounted on a folder, unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    /// Mounts it on `dir`; `None` (saying why) where mounting is not permitted.
    fn mount(dir: &std::path::Path) -> Option<SmallDisk> {
        let o = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
            .arg(dir)
            .output()
            .ok()?;
        if !o.status.success() {
            let why = String::from_utf8_lossy(&o.stderr).trim().to_string();
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "a full disk needs a small tmpfs, which CI (root) mounts: {why}"
            );
            eprintln!("skipped the full-disk test: cannot mount a small tmpfs ({why})");
            return None;
        }
        Some(SmallDisk(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// A full disk ends the run: exit 1, naming the recorder, the error and the trace file. The
/// trace goes to a 256 KiB tmpfs: empty at the start (the start-up check passes), full after
/// a few hundred rows.
#[test]
fn a_full_disk_ends_the_run_naming_the_recorder_and_the_trace() {
    let dir = scratch("rec-full");
    let inst = instance("rec-full");
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let Some(_disk) = SmallDisk::mount(&small) else {
        return;
    };
    let trace = small.join("full.csv");
    let o = run_owned(&quickstart("lockstep", "cycles", "20000", &inst, &trace));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("recorder"), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    assert!(err.contains(trace.to_str().unwrap()), "{err}");
    assert_clean(&inst);
}

/// Misses per node of `inst` (its `hil status --json`).
fn misses(inst: &str) -> std::collections::BTreeMap<String, u64> {
    let o = run(&["status", "--instance", inst, "--json"]);
    let s: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("status is JSON");
    s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| n["name"] != "recorder")
        .map(|n| {
            (
                n["name"].as_str().unwrap().to_string(),
                n["misses"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// Measurement, not a check (`--ignored`, prints): the misses of the other nodes of the
/// quickstart (realtime, 1 kHz) in the 3 s after its recorder was stopped for 2 s, with the
/// `hil` of `HIL_BEFORE` (e.g. main's build) and this one in rotation, 3 pairs:
/// `HIL_BEFORE=/path/to/main/target/debug/hil cargo test --test recorder -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_misses_after_a_recorder_stall() {
    let _rt = realtime_lock();
    let dir = scratch("rec-measure");
    let this = env!("CARGO_BIN_EXE_hil").to_string();
    let before = std::env::var("HIL_BEFORE").ok();
    let builds: Vec<(&str, String)> = match &before {
        Some(b) => vec![("before", b.clone()), ("after", this)],
        None => vec![("after", this)],
    };
    let mut totals: std::collections::BTreeMap<&str, Vec<u64>> = Default::default();
    for round in 0..3 {
        for (label, bin) in &builds {
            let inst = instance("rec-measure");
            let trace = dir.join(format!("{label}-{round}.csv"));
            let child = std::process::Command::new(bin)
                .args(quickstart("realtime", "duration", "10", &inst, &trace))
                .current_dir(root())
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap();
            track(&child);
            let pid = pid_of(&inst, "recorder");
            std::thread::sleep(Duration::from_secs(2));
            let m0 = misses(&inst);
            // SAFETY: signals to the recorder process of the run this test started.
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            std::thread::sleep(Duration::from_secs(2));
            let m1 = misses(&inst);
            unsafe { libc::kill(pid, libc::SIGCONT) };
            std::thread::sleep(Duration::from_secs(3));
            let m2 = misses(&inst);
            let mut child = child;
            child.wait().unwrap();
            assert_clean(&inst);
            let during: u64 = m1.iter().map(|(n, v)| v - m0[n]).sum();
            let after: u64 = m2.iter().map(|(n, v)| v - m1[n]).sum();
            let per: Vec<String> = m2
                .iter()
                .map(|(n, v)| format!("{n} {}", v - m1[n]))
                .collect();
            println!(
                "round {round} {label:6}: misses in the 2 s stall {during}, in the 3 s after {after} ({})",
                per.join(", ")
            );
            totals.entry(label).or_default().push(after);
        }
    }
    for (label, v) in &totals {
        println!("{label}: misses in the 3 s after the stall, per round: {v:?}");
    }
}

/// A recorder `buffer` that holds nothing, or more than 200 000 cycles, is refused (exit 2)
/// at its place in the graph file, saying what is valid.
#[test]
fn a_bad_buffer_is_refused_at_its_place() {
    let dir = scratch("rec-bad");
    for bad in ["0.0", "-1.0", "1000.0"] {
        let g = graph(&dir, 1000.0, 1.0, 0.0);
        let text = std::fs::read_to_string(&g)
            .unwrap()
            .replace("buffer: 0.0", &format!("buffer: {bad}"));
        std::fs::write(&g, &text).unwrap();
        let o = run(&["check", g.to_str().unwrap()]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{bad}: {err}");
        let line = text.lines().position(|l| l.contains("buffer:")).unwrap() + 1;
        assert!(err.contains(&format!("stall.ron:{line}:")), "{bad}: {err}");
        assert!(
            err.contains("must be above 0 and hold at most 200000 cycles"),
            "{err}"
        );
    }
}
