//! The conformance test every trace format must pass: what a [`TraceSink`] is given, its
//! [`TraceSource`] gives back — the same columns, units and meaning, the same values bit
//! for bit (NaN rows of lost data, ±inf, -0.0, subnormals, the largest and smallest
//! numbers), the same run — and the file of a killed run (rows flushed, then the process
//! gone, the last row cut mid-way) reads as every complete row up to the cut.
//!
//! A new format adds its extension to [`FORMATS`] (and what its file keeps of [`Meta`] to
//! [`keeps_all_meta`]).

use hil_trace::{Column, Meta, Summary, TraceSource};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The formats, by the extension that chooses them.
const FORMATS: [&str; 2] = ["csv", "mf4"];

/// Whether the format keeps the fields of [`Meta`] that only MDF 4 holds (`recorder`,
/// `period_s`, `text`); every format keeps the others.
fn keeps_all_meta(ext: &str) -> bool {
    ext == "mf4"
}

/// A fresh folder for one test (removed on drop).
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "hil-trace-conformance-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A run's metadata with units that are not ASCII and a named column.
fn meta() -> Meta {
    Meta {
        graph: Some("graphs/quickstart.ron".into()),
        instance: Some("conformance".into()),
        rate_hz: Some(1000.0),
        mode: Some("lockstep".into()),
        recorder: Some("recorder".into()),
        period_s: Some(0.001),
        text: "hil run of graphs/quickstart.ron\n\nThe graph as run: (rate_hz: 1000.0)".into(),
        ..Meta::new(vec![
            Column::new("cycle", "", "cycle number k"),
            Column::new("t", "s", "model time k·T"),
            Column::new(
                "rig.sensors.omega1",
                "rad/s",
                "recorded signal node.port.signal",
            ),
            Column::new("td_tq", "N·m", "named column, = rig.applied.tq"),
            Column::new("x", "m", "a value of every kind"),
            Column::new("flags.lost", "", "1 when the recorder lost this cycle"),
        ])
    }
}

/// Values that a format must keep bit for bit.
const SPECIAL: [f64; 20] = [
    0.0,
    -0.0,
    1.0,
    -106132.0,
    0.1,
    1.0 / 3.0,
    -2.5e-17,
    6.02e23,
    1e15,
    123456.75,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MIN_POSITIVE,
    f64::MIN_POSITIVE / 4.0,
    5e-324,
    -5e-324,
    f64::MAX,
    f64::MIN,
    f64::EPSILON,
    9007199254740993.0,
];

/// `n` rows over the columns of [`meta`]: every third a row of lost data (NaN but `cycle`,
/// `t` and `flags.lost`), the others carrying the special values in turn.
fn rows(n: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            if k % 3 == 2 {
                vec![k as f64, t, f64::NAN, f64::NAN, f64::NAN, 1.0]
            } else {
                let s = |i: usize| SPECIAL[(k + i) % SPECIAL.len()];
                vec![k as f64, t, s(0), s(7), s(13), 0.0]
            }
        })
        .collect()
}

/// Every row of `src`.
fn read_all(src: &mut dyn TraceSource) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    let mut row = Vec::new();
    while src.next_row(&mut row).unwrap() {
        out.push(row.clone());
    }
    out
}

/// The rows as bits, so that NaN compares and -0.0 differs from 0.0.
fn bits(rows: &[Vec<f64>]) -> Vec<Vec<u64>> {
    rows.iter()
        .map(|r| r.iter().map(|v| v.to_bits()).collect())
        .collect()
}

/// What a source's [`Meta`] must equal for a trace written with `m` in format `ext`.
fn expected_meta(m: &Meta, ext: &str) -> Meta {
    if keeps_all_meta(ext) {
        m.clone()
    } else {
        Meta {
            recorder: None,
            period_s: None,
            text: String::new(),
            ..m.clone()
        }
    }
}

#[test]
fn every_format_gives_back_its_columns_units_values_and_run_bit_for_bit() {
    for ext in FORMATS {
        let dir = Scratch::new(ext);
        let path = dir.0.join(format!("trace.{ext}"));
        let m = meta();
        let written = rows(600);
        let mut sink = hil_trace::create(&path, &m).unwrap();
        for r in &written {
            sink.row(r).unwrap();
        }
        let summary = Summary {
            rows: written.len() as u64,
            lost_rows: 200,
            lost_samples: 600,
        };
        sink.finish(&summary).unwrap();

        let mut src = hil_trace::open(&path).unwrap();
        assert_eq!(src.names(), m.names().as_slice(), "{ext}: columns");
        assert_eq!(src.meta(), Some(&expected_meta(&m, ext)), "{ext}: meta");
        for (i, c) in m.columns.iter().enumerate() {
            assert_eq!(
                src.unit(i),
                Some(c.unit.as_str()),
                "{ext}: unit of {}",
                c.name
            );
        }
        let back = read_all(src.as_mut());
        assert_eq!(back.len(), written.len(), "{ext}: rows");
        assert_eq!(bits(&back), bits(&written), "{ext}: values bit for bit");
        assert!(src.warnings().is_empty(), "{ext}: {:?}", src.warnings());
        // Positions are those of the CSV form: header line 1, row k on line k + 2.
        assert_eq!(src.header_line(), 1, "{ext}");
        assert_eq!(src.line(), written.len() as u64 + 1, "{ext}");
    }
}

#[test]
fn a_trace_of_no_rows_reads_as_its_columns() {
    for ext in FORMATS {
        let dir = Scratch::new(ext);
        let path = dir.0.join(format!("empty.{ext}"));
        let m = meta();
        hil_trace::create(&path, &m)
            .unwrap()
            .finish(&Summary::default())
            .unwrap();
        let mut src = hil_trace::open(&path).unwrap();
        assert_eq!(src.names(), m.names().as_slice(), "{ext}");
        assert!(read_all(src.as_mut()).is_empty(), "{ext}");
    }
}

#[test]
fn a_sink_dropped_without_finish_leaves_every_row_readable() {
    for ext in FORMATS {
        let dir = Scratch::new(ext);
        let path = dir.0.join(format!("dropped.{ext}"));
        let m = meta();
        let written = rows(300);
        let mut sink = hil_trace::create(&path, &m).unwrap();
        for r in &written {
            sink.row(r).unwrap();
        }
        // A node body that returned early or panicked: the sink is dropped, not finished.
        drop(sink);
        let mut src = hil_trace::open(&path).unwrap();
        assert_eq!(src.names(), m.names().as_slice(), "{ext}");
        assert_eq!(src.meta(), Some(&expected_meta(&m, ext)), "{ext}: meta");
        assert_eq!(bits(&read_all(src.as_mut())), bits(&written), "{ext}");
    }
}

#[test]
fn a_killed_runs_file_reads_every_complete_row_up_to_the_cut() {
    for ext in FORMATS {
        let dir = Scratch::new(ext);
        let path = dir.0.join(format!("killed.{ext}"));
        let m = meta();
        let written = rows(1000);
        let flushed = 700;
        let mut sink = hil_trace::create(&path, &m).unwrap();
        for r in &written[..flushed] {
            sink.row(r).unwrap();
        }
        sink.flush().unwrap();
        for r in &written[flushed..] {
            sink.row(r).unwrap();
        }
        // Killed: what was not flushed never reaches the file, nothing is finished.
        std::mem::forget(sink);
        let mut src = hil_trace::open(&path).unwrap();
        let back = read_all(src.as_mut());
        assert_eq!(back.len(), flushed, "{ext}: the flushed rows");
        assert_eq!(bits(&back), bits(&written[..flushed]), "{ext}");
        assert_eq!(src.meta(), Some(&expected_meta(&m, ext)), "{ext}: meta");

        // The file cut in the middle of its last row (the kernel wrote part of a buffer):
        // every row before it reads, bit for bit, the cut one is left out with a warning.
        let len = std::fs::metadata(&path).unwrap().len();
        for cut in [1, 3, 6] {
            let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
            f.set_len(len - cut).unwrap();
            drop(f);
            let mut src = hil_trace::open(&path).unwrap();
            let back = read_all(src.as_mut());
            assert_eq!(back.len(), flushed - 1, "{ext}: cut by {cut} bytes");
            assert_eq!(bits(&back), bits(&written[..flushed - 1]), "{ext}");
            assert!(!src.warnings().is_empty(), "{ext}: the cut is said");
        }
    }
}

#[test]
fn csv_keeps_its_text_form_and_its_sidecar_next_to_it() {
    let dir = Scratch::new("csv-text");
    let path = dir.0.join("t.csv");
    let m = Meta::new(vec![
        Column::new("cycle", "", ""),
        Column::new("t", "s", ""),
        Column::new("v", "V", ""),
    ]);
    let mut sink = hil_trace::create(&path, &m).unwrap();
    for r in [
        [0.0, 0.0, -0.0],
        [1.0, 0.001, f64::NAN],
        [2.0, 0.002, f64::INFINITY],
        [106132.0, 106.132, 0.1],
    ] {
        sink.row(&r).unwrap();
    }
    sink.finish(&Summary {
        rows: 4,
        lost_rows: 1,
        lost_samples: 1,
    })
    .unwrap();
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "cycle,t,v\n0,0,-0\n1,0.001,NaN\n2,0.002,inf\n106132,106.132,0.1\n"
    );
    let side = hil_trace::csv::sidecar_path(&path);
    assert_eq!(side, dir.0.join("t.csv.meta.json"));
    assert_eq!(hil_trace::files_of(&path), [path.clone(), side.clone()]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    assert_eq!(v["rows"], 4);
    assert_eq!(v["lost_rows"], 1);
    assert_eq!(v["columns"][2]["unit"], "V");
    // An MDF trace has no sidecar.
    assert_eq!(hil_trace::files_of(&dir.0.join("t.mf4")).len(), 1);
}
