//! hil traces: what a run records, in one place.
//!
//! A trace is a table of numbers: named columns, each with its SI unit and meaning, one row
//! of `f64` per cycle, and the facts of the run that wrote it ([`Meta`]). A format is one
//! file of this crate implementing the two traits:
//!
//! - [`TraceSink`]: opened with the columns, units and run ([`Meta`]), fed rows of numbers,
//!   finished with the run's counts ([`Summary`]);
//! - [`TraceSource`]: the columns, units, run and rows of numbers of a trace on disk.
//!
//! Formats: [`csv`] (text, with the sidecar `<trace>.meta.json` for units and run) and
//! [`mdf4`] (ASAM MDF 4 on the `hil-mdf4` crate: units and run inside the file). [`create`]
//! and [`open`] choose the format from the path (and, reading, from the file's first
//! bytes). Adding a format: a file with a sink and a source, a branch in [`create`] and
//! [`open`], and its name in the conformance test (`tests/conformance.rs`), which every
//! format must pass: the same columns, units, values bit for bit and run read back, and a
//! killed run's partial file readable.
//!
//! **A killed run.** A sink that is dropped without [`TraceSink::finish`] (the process was
//! killed) leaves a file that its source still reads: every complete row up to the cut.
//! CSV: the last line without its newline is a row cut mid-number and is dropped (a
//! warning says so); MDF 4: the records after the last complete one are dropped (the file
//! is marked unfinished). Only the counts of [`Summary`] are missing from such a file.

pub mod csv;
pub mod mdf4;

use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag of a hil trace (the sidecar's `format`, the MDF comment's `format`).
pub const FORMAT: &str = "hil trace 1";

/// One column of a trace.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Column {
    /// Column name (`cycle`, `t`, `node.port.signal`, a named column, `flags.miss`, ...).
    pub name: String,
    /// SI unit (`rad/s`, `N·m`, ...); empty for counts, flags and generations.
    #[serde(default)]
    pub unit: String,
    /// What the column is, for a person (e.g. `named column, = rig.sensors.omega1`).
    #[serde(default)]
    pub what: String,
}

impl Column {
    /// A column `name` with `unit` and meaning `what`.
    pub fn new(
        name: impl Into<String>,
        unit: impl Into<String>,
        what: impl Into<String>,
    ) -> Column {
        Column {
            name: name.into(),
            unit: unit.into(),
            what: what.into(),
        }
    }
}

/// The columns of a trace and the run that wrote it: what a sink is opened with and what a
/// source gives back. `recorder`, `period_s` and `text` are kept by MDF 4 only (its file
/// comment); the CSV sidecar holds the rest.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Meta {
    /// Format tag, [`FORMAT`].
    pub format: String,
    /// Graph file of the run.
    #[serde(default)]
    pub graph: Option<String>,
    /// Instance name of the run.
    #[serde(default)]
    pub instance: Option<String>,
    /// Cycle rate of the run, Hz.
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// `realtime` or `lockstep`.
    #[serde(default)]
    pub mode: Option<String>,
    /// The columns, in the trace's order.
    pub columns: Vec<Column>,
    /// The recorder node that wrote the trace (MDF 4 only).
    #[serde(skip)]
    pub recorder: Option<String>,
    /// Cycle period of the run, s (MDF 4 only).
    #[serde(skip)]
    pub period_s: Option<f64>,
    /// Free text about the run, e.g. the graph as run (MDF 4 only: the file comment).
    #[serde(skip)]
    pub text: String,
}

impl Meta {
    /// A trace of `columns` with no run facts (set the fields that are known).
    pub fn new(columns: Vec<Column>) -> Meta {
        Meta {
            format: FORMAT.into(),
            graph: None,
            instance: None,
            rate_hz: None,
            mode: None,
            columns,
            recorder: None,
            period_s: None,
            text: String::new(),
        }
    }

    /// The column names, in order.
    pub fn names(&self) -> Vec<String> {
        self.columns.iter().map(|c| c.name.clone()).collect()
    }
}

/// What a finished trace says of its run: the rows written and what of them was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Rows written.
    pub rows: u64,
    /// Rows the recorder lost (`flags.lost` = 1, their values NaN).
    pub lost_rows: u64,
    /// Port samples missing in those rows.
    pub lost_samples: u64,
}

/// Where the rows of a run go, in one format.
pub trait TraceSink {
    /// Writes one row: one number per column of the [`Meta`] the sink was opened with.
    fn row(&mut self, values: &[f64]) -> std::io::Result<()>;
    /// Writes the rows so far to the file (what a killed run then keeps).
    fn flush(&mut self) -> std::io::Result<()>;
    /// Ends the trace with the run's counts.
    fn finish(self: Box<Self>, summary: &Summary) -> std::io::Result<()>;
}

/// A trace on disk, read row by row.
pub trait TraceSource {
    /// The file read.
    fn path(&self) -> &Path;
    /// The column names, in order.
    fn names(&self) -> &[String];
    /// The columns' units and meaning and the run: from the sidecar (CSV; `None` without
    /// one) or the file itself (MDF 4).
    fn meta(&self) -> Option<&Meta>;
    /// Reads the next row into `row` (cleared first, one number per column); `false` at
    /// the end. An error is one sentence naming `file:line:column`.
    fn next_row(&mut self, row: &mut Vec<f64>) -> Result<bool, ReadError>;
    /// The 1-based line of the header in the trace's CSV form.
    fn header_line(&self) -> u64;
    /// The 1-based line of the row last read, in the trace's CSV form (MDF 4: record k,
    /// 0-based, is line k + 2).
    fn line(&self) -> u64;
    /// What the reader accepted but a person should know (a row cut by a killed run, an
    /// unfinished MDF file, channels skipped), one sentence each.
    fn warnings(&self) -> &[String];
    /// The unit of column `i`: from [`TraceSource::meta`], `None` when unknown.
    fn unit(&self, i: usize) -> Option<&str> {
        self.meta()?.columns.get(i).map(|c| c.unit.as_str())
    }
}

/// A trace that cannot be read: one sentence, naming `file:line:column` (CSV) or the byte
/// at fault (MDF 4), and what a trace should be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadError(pub String);

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ReadError {}

/// Whether `path` names an MDF 4 trace (`.mf4`, any case) rather than CSV, for writing.
pub fn is_mdf_path(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mf4"))
}

/// Whether `path` is named like an MDF 4 file (`.mf4`, `.mdf`, any case), for reading: read
/// as MDF even when its content is not, so that the error says what an MDF file should be.
pub fn is_mdf_name(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mf4") || e.eq_ignore_ascii_case("mdf"))
}

/// The extensions a written trace may have: `.csv` and `.mf4` (any case).
pub fn known_extension(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("csv") || e.eq_ignore_ascii_case("mf4"))
}

/// The files a trace at `path` consists of: the trace and, for CSV, its sidecar.
pub fn files_of(path: &Path) -> Vec<std::path::PathBuf> {
    let mut files = vec![path.to_path_buf()];
    if !is_mdf_path(path) {
        files.push(csv::sidecar_path(path));
    }
    files
}

/// Creates the trace at `path` (and its folder) in the format its name says: MDF 4 for
/// `.mf4`, else CSV.
pub fn create(path: &Path, meta: &Meta) -> std::io::Result<Box<dyn TraceSink>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let sink: Box<dyn TraceSink> = if is_mdf_path(path) {
        Box::new(mdf4::MdfSink::create(path, meta)?)
    } else {
        Box::new(csv::CsvSink::create(path, meta)?)
    };
    Ok(sink)
}

/// Whether the trace at `path` is read as MDF 4: its first bytes or its name say so.
pub fn is_mdf_file(path: &Path) -> bool {
    hil_mdf4::is_mdf(path) || is_mdf_name(path)
}

/// Opens the trace at `path`: MDF 4 when its first bytes or its name say so
/// ([`is_mdf_file`]), else CSV (with its sidecar when there is one).
pub fn open(path: &Path) -> Result<Box<dyn TraceSource>, ReadError> {
    let source: Box<dyn TraceSource> = if is_mdf_file(path) {
        Box::new(mdf4::MdfSource::open(path)?)
    } else {
        Box::new(csv::CsvSource::open(path)?)
    };
    Ok(source)
}
