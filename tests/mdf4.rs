//! MDF 4 traces of real runs: `hil run graphs/quickstart.ron --mode lockstep --cycles 2000`
//! once with `--trace X.csv` and once with `--trace X.mf4` (lockstep runs are
//! deterministic) give the same channels, bit for bit, with the units of the CSV sidecar; the
//! file comment holds the graph and the run summary; asammdf, where installed, reads the
//! same values.

mod common;
#[path = "../mdf4/tests/asammdf_support/mod.rs"]
mod asammdf_support;

use common::*;
use std::path::PathBuf;
use std::sync::OnceLock;

const CYCLES: usize = 2000;

/// The two traces of the same lockstep run, CSV and MDF 4 (made once for all tests here).
fn traces() -> &'static (PathBuf, PathBuf) {
    static T: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    T.get_or_init(|| {
        let dir = scratch("mdf4");
        let csv = dir.join("run.csv");
        let mf4 = dir.join("run.mf4");
        for trace in [&csv, &mf4] {
            let inst = instance("mdf4");
            let out = run_owned(&quickstart("lockstep", "cycles", &CYCLES.to_string(), &inst, trace));
            assert!(out.status.success(), "{}", stderr(&out));
            assert!(
                stderr(&out).contains(&format!("trace: {CYCLES} cycles written to")),
                "{}",
                stderr(&out)
            );
            assert_clean(&inst);
        }
        (csv, mf4)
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
    let (csv, mf4) = traces();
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
    // Every recorded signal of the quickstart graph has an SI unit.
    for c in &t.columns {
        let dimensionless =
            c.name == "cycle" || c.name.starts_with("flags.") || c.name.starts_with("gen.");
        assert_eq!(c.unit.is_empty(), dimensionless, "unit of {}: `{}`", c.name, c.unit);
    }
    let cycle = t.column("cycle").unwrap();
    assert!(cycle.values.iter().enumerate().all(|(k, &v)| v == k as f64));

    // The file comment: the graph as run and the run summary.
    let p = |k: &str| t.comment.get(k).unwrap_or_else(|| panic!("no `{k}` in {:?}", t.comment));
    assert_eq!(p("status"), "finished");
    assert_eq!(p("rows"), CYCLES.to_string());
    assert_eq!(p("lost_rows"), "0");
    assert_eq!(p("lost_samples"), "0");
    assert_eq!(p("mode"), "lockstep");
    assert!(p("graph").ends_with("graphs/quickstart.ron"), "{}", p("graph"));
    assert!(t.comment.text.contains("quickstart.ron"), "{}", t.comment.text);
    assert!(t.comment.text.contains("rate_hz"), "the graph as run: {}", t.comment.text);
    let rate: f64 = p("rate_hz").parse().unwrap();
    let period: f64 = p("period_s").parse().unwrap();
    assert!((rate * period - 1.0).abs() < 1e-9, "rate {rate} Hz, period {period} s");
    // t = k·T on every row.
    let time = t.column("t").unwrap();
    for (k, &tk) in time.values.iter().enumerate() {
        assert!((tk - k as f64 * period).abs() <= 1e-9, "t[{k}] = {tk}");
    }
}

#[test]
fn asammdf_reads_the_run_as_the_csv_says() {
    let (csv, mf4) = traces();
    let test = "asammdf_reads_the_run_as_the_csv_says";
    let Some(d) = asammdf_support::dump(mf4, test) else { return };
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
            assert_eq!(a.to_bits(), b.to_bits(), "{name} row {k}: asammdf {a}, csv {b}");
        }
    }
}
