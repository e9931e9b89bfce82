//! MDF 4 traces of real runs: `hil run graphs/quickstart.ron --mode lockstep --cycles 2000`
//! with `--trace X.csv`, with `--trace X.mf4`, and with `--trace Y.mf4 --in-process`
//! (lockstep runs are deterministic) give the same channels, bit for bit, with the units of
//! the CSV sidecar; the file comment holds the graph and the run summary; asammdf, where
//! installed, reads the same values; `hil compare` and `hil plot` read both formats alike
//! and refuse a damaged .mf4 with exit code 2.

#[path = "../mdf4/tests/asammdf_support/mod.rs"]
mod asammdf_support;
mod common;

use common::*;
use std::path::PathBuf;
use std::sync::OnceLock;

const CYCLES: usize = 2000;

/// The traces of the same lockstep run: CSV, MDF 4, and MDF 4 of the in-process executor
/// (made once for all tests here).
fn traces() -> &'static (PathBuf, PathBuf, PathBuf) {
    static T: OnceLock<(PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    T.get_or_init(|| {
        let dir = scratch("mdf4").keep();
        let csv = dir.join("run.csv");
        let mf4 = dir.join("run.mf4");
        let inproc = dir.join("inproc.mf4");
        for trace in [&csv, &mf4, &inproc] {
            let inst = instance("mdf4");
            let mut args = quickstart("lockstep", "cycles", &CYCLES.to_string(), &inst, trace);
            if trace == &inproc {
                args.push("--in-process".into());
            }
            let out = run_owned(&args);
            assert!(out.status.success(), "{}", stderr(&out));
            assert!(
                stderr(&out).contains(&format!("trace: {CYCLES} cycles written to")),
                "{}",
                stderr(&out)
            );
            assert_clean(&inst);
        }
        (csv, mf4, inproc)
    })
}

/// The CSV trace's columns as (name, unit, values).
fn csv_columns(csv: &std::path::Path) -> Vec<(String, String, Vec<f64>)> {
    let t = Trace::read(csv);
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(hil_runtime::recorder::meta_path(csv)).unwrap(),
    )
    .unwrap();
    t.header
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let unit = meta["columns"][i]["unit"].as_str().unwrap().to_string();
            (name.clone(), unit, t.values(name))
        })
        .collect()
}

#[test]
fn an_mf4_trace_holds_the_csv_trace_bit_for_bit() {
    let (csv, mf4, _) = traces();
    assert!(hil_mdf4::is_mdf(mf4));
    assert!(
        !hil_runtime::recorder::meta_path(mf4).exists(),
        "an .mf4 trace carries its units: no sidecar"
    );
    let expected = csv_columns(csv);
    let t = hil_mdf4::read(mf4).unwrap();
    assert_eq!(t.unfinished, None);
    assert_eq!(t.rows(), CYCLES);
    assert_eq!(t.columns.len(), expected.len());
    assert_eq!(t.master.map(|m| t.columns[m].name.as_str()), Some("t"));
    for (c, (name, unit, values)) in t.columns.iter().zip(&expected) {
        assert_eq!(&c.name, name);
        assert_eq!(&c.unit, unit, "unit of {name}");
        assert!(!c.comment.is_empty(), "{name} has a comment");
        for (k, (a, b)) in c.values.iter().zip(values).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "{name} row {k}: mf4 {a}, csv {b}");
        }
    }
    // Every physical signal of the quickstart graph has an SI unit; counts (cycle, encoder
    // counts, generations) and flags have none.
    for c in &t.columns {
        let dimensionless = c.name == "cycle"
            || c.name.starts_with("flags.")
            || c.name.starts_with("gen.")
            || c.name.starts_with("rig.sensors.count")
            || c.name == "rig.applied.fallback";
        assert_eq!(
            c.unit.is_empty(),
            dimensionless,
            "unit of {}: `{}`",
            c.name,
            c.unit
        );
    }
    let cycle = t.column("cycle").unwrap();
    assert!(cycle.values.iter().enumerate().all(|(k, &v)| v == k as f64));

    // The file comment: the graph as run and the run summary.
    let p = |k: &str| {
        t.comment
            .get(k)
            .unwrap_or_else(|| panic!("no `{k}` in {:?}", t.comment))
    };
    assert_eq!(p("status"), "finished");
    assert_eq!(p("rows"), CYCLES.to_string());
    assert_eq!(p("lost_rows"), "0");
    assert_eq!(p("lost_samples"), "0");
    assert_eq!(p("mode"), "lockstep");
    assert!(
        p("graph").ends_with("graphs/quickstart.ron"),
        "{}",
        p("graph")
    );
    assert!(
        t.comment.text.contains("quickstart.ron"),
        "{}",
        t.comment.text
    );
    assert!(
        t.comment.text.contains("rate_hz"),
        "the graph as run: {}",
        t.comment.text
    );
    let rate: f64 = p("rate_hz").parse().unwrap();
    let period: f64 = p("period_s").parse().unwrap();
    assert!(
        (rate * period - 1.0).abs() < 1e-9,
        "rate {rate} Hz, period {period} s"
    );
    // t = k·T on every row.
    let time = t.column("t").unwrap();
    for (k, &tk) in time.values.iter().enumerate() {
        assert!((tk - k as f64 * period).abs() <= 1e-9, "t[{k}] = {tk}");
    }
}

#[test]
fn asammdf_reads_the_run_as_the_csv_says() {
    let (csv, mf4, _) = traces();
    let test = "asammdf_reads_the_run_as_the_csv_says";
    let Some(d) = asammdf_support::dump(mf4, test) else {
        return;
    };
    let expected = csv_columns(csv);
    let g = &d["groups"][0];
    assert_eq!(d["groups"].as_array().unwrap().len(), 1);
    assert_eq!(g["master"], "t");
    assert_eq!(g["cycles"], CYCLES);
    assert_eq!(d["properties"]["status"], "finished");
    let channels = g["channels"].as_array().unwrap();
    assert_eq!(channels.len(), expected.len());
    for (c, (name, unit, values)) in channels.iter().zip(&expected) {
        assert_eq!(c["name"], name.as_str());
        assert_eq!(c["unit"], unit.as_str(), "unit of {name}");
        let got = asammdf_support::values(c, "hex");
        assert_eq!(got.len(), values.len(), "rows of {name}");
        for (k, (a, b)) in got.iter().zip(values).enumerate() {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "{name} row {k}: asammdf {a}, csv {b}"
            );
        }
    }
}

#[test]
fn the_in_process_executor_writes_the_same_mf4() {
    let (_, mf4, inproc) = traces();
    let a = hil_mdf4::read(mf4).unwrap();
    let b = hil_mdf4::read(inproc).unwrap();
    assert_eq!(b.unfinished, None);
    assert_eq!(b.rows(), CYCLES);
    assert_eq!(a.columns.len(), b.columns.len());
    for (x, y) in a.columns.iter().zip(&b.columns) {
        assert_eq!(
            (&x.name, &x.unit, &x.comment),
            (&y.name, &y.unit, &y.comment)
        );
        for (k, (p, q)) in x.values.iter().zip(&y.values).enumerate() {
            assert_eq!(
                p.to_bits(),
                q.to_bits(),
                "{} row {k}: processes {p}, in-process {q}",
                x.name
            );
        }
    }
    assert_eq!(b.master, a.master);
    for k in [
        "status",
        "rows",
        "lost_rows",
        "lost_samples",
        "mode",
        "graph",
        "rate_hz",
    ] {
        assert_eq!(
            a.comment.get(k),
            b.comment.get(k),
            "`{k}` of the file comment"
        );
    }
    assert!(!hil_runtime::recorder::meta_path(inproc).exists());
}

#[test]
fn compare_and_plot_read_mf4_as_they_read_csv() {
    let (csv, mf4, _) = traces();
    let dir = csv.parent().unwrap();
    let json = dir.join("compare.json");
    let o = run(&[
        "compare",
        csv.to_str().unwrap(),
        mf4.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["aligned_rows"], CYCLES);
    let signals = j["signals"].as_array().unwrap();
    assert_eq!(signals.len(), 6, "the paper's six signals");
    for s in signals {
        // The same run: no error at all, and the units of the MDF channels.
        assert_eq!(s["samples"], CYCLES, "{s}");
        assert_eq!(s["rms_error"], 0.0, "{s}");
        assert_eq!(s["max_error"], 0.0, "{s}");
        let name = s["name"].as_str().unwrap();
        let unit = hil_mdf4::read(mf4)
            .unwrap()
            .column(name)
            .unwrap()
            .unit
            .clone();
        assert_eq!(s["unit"], unit.as_str(), "{s}");
        assert!(!unit.is_empty(), "{name} has a unit");
    }
    // The plots of both files are the same drawing but for the file name in the title.
    let svg = |trace: &std::path::Path| {
        let out = dir.join(format!(
            "{}.svg",
            trace.file_name().unwrap().to_string_lossy()
        ));
        let o = run(&["plot", trace.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        let name = trace.file_name().unwrap().to_string_lossy().to_string();
        std::fs::read_to_string(&out)
            .unwrap()
            .replace(&name, "TRACE")
    };
    let (a, b) = (svg(csv), svg(mf4));
    assert!(b.contains("rad/s"), "the axis of Vdmf has its unit");
    assert!(a == b, "the plots of the CSV and the MDF trace differ");
}

#[test]
fn a_damaged_mf4_is_refused_with_exit_code_2() {
    let (csv, mf4, _) = traces();
    let dir = csv.parent().unwrap();
    let bytes = std::fs::read(mf4).unwrap();
    let cut = dir.join("cut.mf4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let not_mdf = dir.join("text.mf4");
    std::fs::write(&not_mdf, "hello\n").unwrap();
    let svg = dir.join("damaged.svg");
    for (file, says) in [(&cut, "truncated"), (&not_mdf, "not an MDF 4 file")] {
        for args in [
            vec!["compare", csv.to_str().unwrap(), file.to_str().unwrap()],
            vec!["plot", file.to_str().unwrap(), "-o", svg.to_str().unwrap()],
        ] {
            let o = run(&args);
            let e = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
            assert_eq!(e.trim_end().lines().count(), 1, "one sentence: {e}");
            assert!(
                e.contains(file.to_str().unwrap()) && e.contains(says),
                "{e}"
            );
        }
    }
}

/// The pid of instance `inst`'s process for node `node`.
fn node_pid(inst: &str, node: &str) -> Option<u32> {
    processes_of(inst).into_iter().find(|p| {
        std::fs::read(format!("/proc/{p}/cmdline"))
            .is_ok_and(|c| c.split(|&b| b == 0).any(|arg| arg == node.as_bytes()))
    })
}

/// A run stopped by SIGTERM, or whose supervisor is killed with SIGKILL (the children get
/// SIGTERM, their death signal), finalizes its .mf4; a recorder killed with SIGKILL leaves
/// a file marked unfinalized that reads up to its last flushed record, and the tools read
/// it with a warning.
#[test]
fn stopped_and_killed_runs_leave_readable_mf4_files() {
    let dir = scratch("mdf4-stop");
    for case in ["term", "kill-supervisor", "kill-recorder"] {
        let inst = instance("mdf4-stop");
        let trace = dir.join(format!("{case}.mf4"));
        let json = dir.join(format!("{case}.json"));
        let mut args = quickstart("lockstep", "cycles", "100000000", &inst, &trace);
        args.extend(["--summary-json".to_string(), json.display().to_string()]);
        let child = spawn(&args);
        // Until more than 10 records are on disk (flushed every 0.5 s of wall time).
        let started = (0..300).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(100));
            hil_mdf4::read(&trace).is_ok_and(|t| t.rows() > 10)
        });
        assert!(
            started,
            "{case}: no records in {} after 30 s",
            trace.display()
        );
        let (pid, sig) = match case {
            "term" => (child.id(), libc::SIGTERM),
            "kill-supervisor" => (child.id(), libc::SIGKILL),
            _ => (
                node_pid(&inst, "recorder").expect("the recorder runs"),
                libc::SIGKILL,
            ),
        };
        // SAFETY: kill on the PID of a process we started (the child or its child).
        unsafe { libc::kill(pid as i32, sig) };
        let o = child.wait_with_output().unwrap();
        let gone = (0..100).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(50));
            processes_of(&inst).is_empty()
        });
        assert!(
            gone,
            "{case}: processes of {inst} remain: {:?}",
            processes_of(&inst)
        );
        // A killed supervisor leaves its iceoryx2 files (the next run would remove them).
        hil_runtime::bus::purge(&inst);
        assert_clean(&inst);
        let t = hil_mdf4::read(&trace).unwrap();
        let cycle = &t.column("cycle").unwrap().values;
        assert!(t.rows() > 10, "{case}: {} rows", t.rows());
        assert!(
            cycle.iter().enumerate().all(|(k, &c)| c == k as f64),
            "{case}"
        );
        if case == "kill-recorder" {
            assert!(!o.status.success(), "{case}: {}", stderr(&o));
            let note = t.unfinished.as_deref().expect("an unfinalized file");
            assert!(note.contains("not finalized"), "{note}");
            assert_eq!(t.comment.get("status"), Some("recording"));
            let svg = dir.join("killed.svg");
            let o = run(&["plot", trace.to_str().unwrap(), "-o", svg.to_str().unwrap()]);
            assert!(o.status.success(), "{}", stderr(&o));
            let e = stderr(&o);
            assert!(e.contains("warning:") && e.contains("not finalized"), "{e}");
        } else {
            assert_eq!(t.unfinished, None, "{case}");
            assert_eq!(t.comment.get("status"), Some("finished"), "{case}");
            assert_eq!(t.comment.get("rows"), Some(t.rows().to_string().as_str()));
            if case == "term" {
                assert_eq!(o.status.code(), Some(143), "{}", stderr(&o));
                assert_eq!(
                    summary(&json)["cycles"],
                    t.rows(),
                    "every cycle run is in the file"
                );
            }
        }
    }
}
