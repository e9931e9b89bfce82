//! Reading recorded traces: CSV written by the runtime's recorder (the columns are in the
//! README), or ASAM MDF 4 (`hil run --trace X.mf4`), told apart by the file's first bytes.
//! The formats are read by their `hil_trace::TraceSource` ([`hil_trace::open`]); this
//! module holds a trace in memory, column by column, for the tools.
//!
//! CSV layout: an optional run of `#` comment lines, one header row of column names, then one
//! row per cycle. Every value is a number (whole numbers without a decimal point, others
//! as Rust's shortest round trip, `NaN` for a missing value). Usual columns: `cycle`, `t`
//! (s of model time), `node.port.signal` columns, the paper's preset (`td`, `td_tq`, `pdm`,
//! `Vdmf`, `t1`, `t1_tq`) and the per-cycle flags `flags.miss`, `flags.fallback`, `gen.NODE`.
//!
//! The units live in a sidecar next to the trace, `X.csv.meta.json` ([`TraceMeta`]), which
//! [`Trace::read`] reads when it is there; without it only the paper's preset columns and
//! `t` have a unit.
//!
//! An MDF 4 trace carries its units and the columns' meaning in its channels, and the run
//! (graph, instance, rate, mode) in its file comment: [`Trace::meta`] gives them as a sidecar
//! would. Positions in error messages about an MDF trace are those of the same trace written
//! as CSV: line 1 is the header (the channel names), record k (0-based) is line k + 2, and
//! the column is the channel's number in the record.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use hil_trace::TraceSource;

use crate::error::ToolError;

/// What the sidecar (or an MDF trace's channel) says about one column.
pub use hil_trace::Column as ColumnMeta;
/// The sidecar `X.csv.meta.json` the recorder writes next to a trace (or what an MDF
/// trace's channels and comment say): the run that wrote it and every column with its unit.
pub use hil_trace::Meta as TraceMeta;
/// The sidecar of the trace at `trace`: the same path with `.meta.json` appended.
pub use hil_trace::csv::sidecar_path;

/// Name of the time column (s of model time).
pub const TIME: &str = "t";
/// Name of the cycle-counter column (integer).
pub const CYCLE: &str = "cycle";
/// Name of the column the recorder sets to 1 in a cycle whose values it lost (fell behind
/// by more than its buffer); those values are NaN.
pub const LOST: &str = "flags.lost";
/// The paper's six Real-time Trace signals, in the order of its Figures 2 and 3
/// (row-major over a 3×2 grid: actuator on the left, load motor and velocity on the right).
pub const PAPER_SIGNALS: [&str; 6] = ["td", "t1", "td_tq", "t1_tq", "pdm", "Vdmf"];

/// The sidecar format this version reads (the `format` field of a `.meta.json`).
pub const META_FORMAT: &str = hil_trace::FORMAT;

/// Unit of a column when the trace has no sidecar: `t` and the paper's preset columns.
pub fn preset_unit(name: &str) -> Option<&'static str> {
    match name {
        TIME => Some("s"),
        "td" => Some("V"),
        "t1" => Some("A"),
        "td_tq" | "t1_tq" => Some("N·m"),
        "pdm" => Some("rad"),
        "Vdmf" => Some("rad/s"),
        _ => None,
    }
}

/// A trace held in memory, column by column.
#[derive(Debug, Clone)]
pub struct Trace {
    path: PathBuf,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    index: HashMap<String, usize>,
    header_line: u64,
    row_lines: Vec<u64>,
    meta: Option<TraceMeta>,
    skipped_lost: usize,
}

impl Trace {
    /// Fewest data rows a trace must have to be read.
    pub const MIN_ROWS: usize = 2;

    /// Reads a trace through its format's [`TraceSource`] (`hil_trace`): an MDF 4 file (see
    /// [`Trace::read_mdf`]), or a CSV file and its sidecar `X.csv.meta.json` when there is
    /// one; every problem is a [`ToolError::Input`] naming `file:line:column` (CSV) or the
    /// byte at fault (MDF).
    pub fn read(path: impl AsRef<Path>) -> Result<Trace, ToolError> {
        let path = path.as_ref();
        let mdf = hil_trace::is_mdf_file(path);
        let mut src = hil_trace::open(path).map_err(|e| ToolError::Input(e.0))?;
        Trace::from_source(src.as_mut(), mdf)
    }

    /// Reads an MDF 4 trace: its one channel group's channels as columns (units and
    /// comments from the channels, the run from the file comment). A file a killed run left
    /// unfinalized is read up to its last complete record, with a warning on stderr.
    pub fn read_mdf(path: impl AsRef<Path>) -> Result<Trace, ToolError> {
        let mut src =
            hil_trace::mdf4::MdfSource::open(path.as_ref()).map_err(|e| ToolError::Input(e.0))?;
        Trace::from_source(&mut src, true)
    }

    /// Reads every row of `src` into columns; warnings of the reader go to stderr; an
    /// input error when it has fewer than [`Trace::MIN_ROWS`] rows (`mdf`: say records).
    fn from_source(src: &mut dyn TraceSource, mdf: bool) -> Result<Trace, ToolError> {
        let names = src.names().to_vec();
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        let mut row_lines = Vec::new();
        let mut row = Vec::with_capacity(names.len());
        while src.next_row(&mut row).map_err(|e| ToolError::Input(e.0))? {
            for (c, &v) in columns.iter_mut().zip(&row) {
                c.push(v);
            }
            row_lines.push(src.line());
        }
        for w in src.warnings() {
            eprintln!("warning: {w}");
        }
        let shown = src.path().display();
        let rows = row_lines.len();
        if rows < Self::MIN_ROWS {
            return Err(ToolError::Input(if mdf {
                format!(
                    "{shown}: the trace has {rows} record(s), but at least {} are needed; record a longer run.",
                    Self::MIN_ROWS
                )
            } else {
                format!(
                    "{shown}:{}:1: the trace has {rows} data row(s), but at least {} are needed; record a longer run.",
                    src.line(),
                    Self::MIN_ROWS
                )
            }));
        }
        let index = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i))
            .collect();
        Trace {
            path: src.path().to_path_buf(),
            names,
            columns,
            index,
            header_line: src.header_line(),
            row_lines,
            meta: src.meta().cloned(),
            skipped_lost: 0,
        }
        .without_lost_rows()
    }

    /// The trace without the rows the recorder lost (`flags.lost` = 1, their values NaN),
    /// said on stderr with their number, so that no tool computes with them; the others
    /// keep their file lines. An input error when fewer than [`Trace::MIN_ROWS`] remain.
    fn without_lost_rows(mut self) -> Result<Trace, ToolError> {
        let Some(&c) = self.index.get(LOST) else {
            return Ok(self);
        };
        let keep: Vec<bool> = self.columns[c].iter().map(|&v| v != 1.0).collect();
        let n = keep.iter().filter(|k| !**k).count();
        if n == 0 {
            return Ok(self);
        }
        for col in &mut self.columns {
            let mut i = 0;
            col.retain(|_| {
                i += 1;
                keep[i - 1]
            });
        }
        let mut i = 0;
        self.row_lines.retain(|_| {
            i += 1;
            keep[i - 1]
        });
        self.skipped_lost = n;
        eprintln!(
            "note: {}: skipped {n} rows the recorder lost (`{LOST}` = 1, their values NaN); {} rows remain",
            self.path.display(),
            self.row_lines.len()
        );
        if self.row_lines.len() < Self::MIN_ROWS {
            return Err(ToolError::Input(format!(
                "{}:{}:1: the trace has {} data row(s) the recorder did not lose, but at least {} are needed; record again (a larger recorder `buffer:`).",
                self.path.display(),
                self.header_line,
                self.row_lines.len(),
                Self::MIN_ROWS
            )));
        }
        Ok(self)
    }

    /// Rows left out because the recorder lost them (`flags.lost` = 1).
    pub fn skipped_lost(&self) -> usize {
        self.skipped_lost
    }

    /// Builds a trace from named columns of equal length (for tests and synthetic data).
    pub fn from_columns(
        path: impl Into<PathBuf>,
        cols: Vec<(String, Vec<f64>)>,
    ) -> Result<Trace, ToolError> {
        let path = path.into();
        let rows = cols.first().map_or(0, |c| c.1.len());
        let mut names = Vec::new();
        let mut columns = Vec::new();
        let mut index = HashMap::new();
        for (i, (name, values)) in cols.into_iter().enumerate() {
            if values.len() != rows {
                return Err(ToolError::Input(format!(
                    "{}:1:{}: column `{name}` has {} values, but the first column has {rows}; give every column the same length.",
                    path.display(),
                    i + 1,
                    values.len()
                )));
            }
            index.insert(name.clone(), i);
            names.push(name);
            columns.push(values);
        }
        Ok(Trace {
            path,
            names,
            columns,
            index,
            header_line: 1,
            row_lines: (2..rows as u64 + 2).collect(),
            meta: None,
            skipped_lost: 0,
        })
    }

    /// This trace with units as a sidecar would give them (`(column, unit)` pairs; the
    /// other columns get no unit), for tests and synthetic data.
    pub fn with_units(mut self, units: &[(&str, &str)]) -> Trace {
        let columns = self
            .names
            .iter()
            .map(|n| ColumnMeta {
                name: n.clone(),
                unit: units
                    .iter()
                    .find(|(c, _)| c == n)
                    .map_or(String::new(), |(_, u)| u.to_string()),
                what: String::new(),
            })
            .collect();
        self.meta = Some(TraceMeta::new(columns));
        self
    }

    /// The file the trace was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The sidecar read with the trace, if there was one.
    pub fn meta(&self) -> Option<&TraceMeta> {
        self.meta.as_ref()
    }

    /// Unit of column `name`: from the sidecar when there is one (empty for counts and
    /// flags), else [`preset_unit`]; `None` when unknown.
    pub fn unit(&self, name: &str) -> Option<&str> {
        match &self.meta {
            Some(m) => m
                .columns
                .iter()
                .find(|c| c.name == name)
                .map(|c| c.unit.as_str()),
            None => preset_unit(name),
        }
    }

    /// Axis or table label of column `name`: `Vdmf (rad/s)`, or the bare name when it has
    /// no unit.
    pub fn label(&self, name: &str) -> String {
        match self.unit(name) {
            Some(u) if !u.is_empty() => format!("{name} ({u})"),
            _ => name.to_string(),
        }
    }

    /// The signal a named column copies (e.g. `rig.sensors.omega1` for `Vdmf`), from the
    /// sidecar.
    pub fn source(&self, name: &str) -> Option<&str> {
        let what = &self
            .meta
            .as_ref()?
            .columns
            .iter()
            .find(|c| c.name == name)?
            .what;
        what.strip_prefix("named column, = ")
    }

    /// Column names in file order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Number of data rows (cycles).
    pub fn len(&self) -> usize {
        self.row_lines.len()
    }

    /// True when the trace has no data rows.
    pub fn is_empty(&self) -> bool {
        self.row_lines.is_empty()
    }

    /// The values of column `name`, if present.
    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.index.get(name).map(|&i| self.columns[i].as_slice())
    }

    /// The values of column `name`, or an input error that lists the valid names.
    pub fn require(&self, name: &str) -> Result<&[f64], ToolError> {
        self.col(name).ok_or_else(|| {
            ToolError::Input(format!(
                "{}:{}:1: the trace has no column `{name}`; valid columns are: {}.",
                self.path.display(),
                self.header_line,
                self.names.join(", ")
            ))
        })
    }

    /// The time column `t` (s of model time).
    pub fn time(&self) -> Result<&[f64], ToolError> {
        self.require(TIME)
    }

    /// The cycle column, if recorded.
    pub fn cycle(&self) -> Option<&[f64]> {
        self.col(CYCLE)
    }

    /// 1-based file line of data row `row` (0-based), for error messages.
    pub fn line_of_row(&self, row: usize) -> u64 {
        self.row_lines
            .get(row)
            .copied()
            .unwrap_or(self.header_line + 1)
    }

    /// 1-based file line of the header row, for error messages.
    pub fn header_line(&self) -> u64 {
        self.header_line
    }

    /// 1-based column number of `name` in the header, for error messages.
    pub fn column_number(&self, name: &str) -> usize {
        self.index.get(name).map_or(1, |i| i + 1)
    }

    /// The sample period (s): median step of `t`; an input error if `t` is missing,
    /// holds NaN or does not increase.
    pub fn dt(&self) -> Result<f64, ToolError> {
        let t = self.time()?;
        let col = self.column_number(TIME);
        let mut steps = Vec::with_capacity(t.len());
        for i in 1..t.len() {
            let step = t[i] - t[i - 1];
            if step.is_nan() || step <= 0.0 {
                return Err(ToolError::Input(format!(
                    "{}:{}:{col}: time goes from {} to {} s, but `t` must increase strictly from row to row.",
                    self.path.display(),
                    self.line_of_row(i),
                    t[i - 1],
                    t[i]
                )));
            }
            steps.push(step);
        }
        steps.sort_by(f64::total_cmp);
        Ok(steps[steps.len() / 2])
    }

    /// An input error unless the trace has at least `min` rows; `purpose` says what for.
    pub fn require_rows(&self, min: usize, purpose: &str) -> Result<(), ToolError> {
        if self.len() < min {
            return Err(ToolError::Input(format!(
                "{}:{}:1: the trace has {} data rows, but {purpose} needs at least {min}; record a longer run.",
                self.path.display(),
                self.line_of_row(self.len().saturating_sub(1)),
                self.len()
            )));
        }
        Ok(())
    }
}

/// A trace on a uniform time grid with its gaps filled in ([`Trace::gaps_filled`]).
#[derive(Debug, Clone)]
pub struct Filled {
    /// The trace on the grid.
    pub trace: Trace,
    /// Per row of `trace`: true where the row was put in (a cycle skipped, a row lost) or
    /// a value of it was filled in (non-finite in the file).
    pub rows: Vec<bool>,
}

impl Filled {
    /// Rows filled in.
    pub fn count(&self) -> usize {
        self.rows.iter().filter(|&&f| f).count()
    }
}

impl Trace {
    /// This trace with only the columns `names` (and `cycle`, `t` when present), in file
    /// order; an input error naming the valid columns if one is missing.
    pub fn select(&self, names: &[&str]) -> Result<Trace, ToolError> {
        for n in names {
            self.require(n)?;
        }
        let keep: Vec<usize> = (0..self.names.len())
            .filter(|&i| {
                let n = self.names[i].as_str();
                n == CYCLE || n == TIME || names.contains(&n)
            })
            .collect();
        let names: Vec<String> = keep.iter().map(|&i| self.names[i].clone()).collect();
        Ok(Trace {
            path: self.path.clone(),
            index: names
                .iter()
                .enumerate()
                .map(|(i, n)| (n.clone(), i))
                .collect(),
            columns: keep.iter().map(|&i| self.columns[i].clone()).collect(),
            names,
            header_line: self.header_line,
            row_lines: self.row_lines.clone(),
            meta: self.meta.clone(),
            skipped_lost: self.skipped_lost,
        })
    }

    /// This trace on a uniform time grid, with gaps of at most `max_gap` samples filled by
    /// linear interpolation of every column between the rows on either side: cycles a
    /// realtime run skipped (no row) or whose row the recorder lost, and runs of non-finite
    /// values in a column (a port sample overwritten; at the start or the end of the trace
    /// the nearest finite value). Returns the trace and which rows were filled; a longer
    /// gap is an input error naming its line. (Interpolated values are not measurements: a
    /// fit leaves the rows filled out, see `calibrate_rig::fit`.)
    pub fn gaps_filled(&self, max_gap: usize) -> Result<Filled, ToolError> {
        let dt = self.dt()?;
        let t = self.time()?;
        let mut rows: Vec<(usize, Option<f64>)> = Vec::with_capacity(t.len());
        for k in 0..t.len() {
            if k > 0 {
                let missing = ((t[k] - t[k - 1]) / dt).round() as usize - 1;
                if missing > max_gap {
                    return Err(ToolError::Input(format!(
                        "{}:{}:{}: {missing} samples are missing before t = {} s; at most {max_gap} in a row are filled in (a realtime run that stalled longer cannot be fitted)",
                        self.path.display(),
                        self.line_of_row(k),
                        self.column_number(TIME),
                        t[k]
                    )));
                }
                for j in 1..=missing {
                    rows.push((k, Some(j as f64 / (missing + 1) as f64)));
                }
            }
            rows.push((k, None));
        }
        let mut filled: Vec<bool> = rows.iter().map(|r| r.1.is_some()).collect();
        let mut columns = Vec::with_capacity(self.columns.len());
        for (c, col) in self.columns.iter().enumerate() {
            let mut out: Vec<f64> = rows
                .iter()
                .map(|&(k, f)| match f {
                    None => col[k],
                    Some(f) => col[k - 1] + f * (col[k] - col[k - 1]),
                })
                .collect();
            // Runs of non-finite values: between finite ones, or at either end.
            let mut i = 0;
            while i < out.len() {
                if out[i].is_finite() {
                    i += 1;
                    continue;
                }
                let start = i;
                while i < out.len() && !out[i].is_finite() {
                    i += 1;
                }
                let run = i - start;
                if run > max_gap || run == out.len() {
                    let row = rows[start.min(rows.len() - 1)].0;
                    return Err(ToolError::Input(format!(
                        "{}:{}:{}: `{}` has {run} non-finite samples in a row here; at most {max_gap} are filled in",
                        self.path.display(),
                        self.line_of_row(row),
                        c + 1,
                        self.names[c]
                    )));
                }
                let (a, b) = match (start, i == out.len()) {
                    (0, _) => (out[i], out[i]),
                    (_, true) => (out[start - 1], out[start - 1]),
                    _ => (out[start - 1], out[i]),
                };
                for (j, v) in out[start..i].iter_mut().enumerate() {
                    *v = a + (j + 1) as f64 / (run + 1) as f64 * (b - a);
                }
                for f in &mut filled[start..i] {
                    *f = true;
                }
            }
            columns.push(out);
        }
        Ok(Filled {
            trace: Trace {
                path: self.path.clone(),
                names: self.names.clone(),
                columns,
                index: self.index.clone(),
                header_line: self.header_line,
                row_lines: rows.iter().map(|&(k, _)| self.row_lines[k]).collect(),
                meta: self.meta.clone(),
                skipped_lost: self.skipped_lost,
            },
            rows: filled,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A file in the temp dir that is removed on drop.
    pub(crate) struct TempFile(pub PathBuf);

    impl TempFile {
        /// A unique path with the given file name suffix (nothing is written yet).
        pub(crate) fn new(suffix: &str) -> TempFile {
            static N: AtomicUsize = AtomicUsize::new(0);
            let n = N.fetch_add(1, Ordering::Relaxed);
            let name = format!("hil-tools-{}-{n}-{suffix}", std::process::id());
            TempFile(std::env::temp_dir().join(name))
        }

        /// A unique file holding `text`.
        pub(crate) fn with(suffix: &str, text: &str) -> TempFile {
            let f = TempFile::new(suffix);
            std::fs::write(&f.0, text).unwrap();
            f
        }
    }

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    fn input_err(text: &str) -> String {
        let f = TempFile::with("bad.csv", text);
        match Trace::read(&f.0) {
            Err(ToolError::Input(m)) => {
                assert!(m.starts_with(&f.0.display().to_string()), "{m}");
                m
            }
            other => panic!("expected an input error, got {other:?}"),
        }
    }

    #[test]
    fn reads_columns_comments_and_nan() {
        let f = TempFile::with(
            "ok.csv",
            "# recorded by hil\ncycle,t,td,flags.miss\n0,0,0.5,0\n# mid comment\n1,0.001,NaN,1\n2,0.002,-1e-3,0\n",
        );
        let tr = Trace::read(&f.0).unwrap();
        assert_eq!(tr.len(), 3);
        assert_eq!(tr.names(), ["cycle", "t", "td", "flags.miss"]);
        let td = tr.col("td").unwrap();
        assert_eq!(td[0], 0.5);
        assert!(td[1].is_nan());
        assert_eq!(td[2], -1e-3);
        assert!((tr.dt().unwrap() - 0.001).abs() < 1e-12);
        assert_eq!(tr.line_of_row(1), 5);
        assert!(tr.col("nope").is_none());
    }

    #[test]
    fn rows_the_recorder_lost_are_skipped_and_the_rest_keep_their_lines() {
        let f = TempFile::with(
            "lost.csv",
            "cycle,t,td,flags.lost\n0,0,0.5,0\n1,0.001,NaN,1\n2,0.002,NaN,1\n3,0.003,0.25,0\n4,0.004,0.125,0\n",
        );
        let t = Trace::read(&f.0).unwrap();
        assert_eq!(t.skipped_lost(), 2);
        assert_eq!(t.len(), 3);
        assert_eq!(t.col("cycle").unwrap(), &[0.0, 3.0, 4.0]);
        assert_eq!(t.col("td").unwrap(), &[0.5, 0.25, 0.125]);
        assert_eq!(t.line_of_row(1), 5);
        let all = TempFile::with(
            "all-lost.csv",
            "cycle,t,flags.lost\n0,0,1\n1,0.001,1\n2,0.002,0\n",
        );
        let e = Trace::read(&all.0).unwrap_err().to_string();
        assert!(e.contains("did not lose"), "{e}");
    }

    #[test]
    fn ragged_row_names_line_and_column() {
        let m = input_err("cycle,t,td\n0,0,1\n1,0.001\n");
        assert!(m.contains(":3:3:"), "{m}");
        assert!(m.contains("one value per column"), "{m}");
    }

    #[test]
    fn non_number_names_line_and_column() {
        let m = input_err("# c\ncycle,t,td\n0,0,1\n1,0.001,abc\n");
        assert!(m.contains(":4:3:"), "{m}");
        assert!(m.contains("`abc`") && m.contains("`td`"), "{m}");
        let m = input_err("cycle,t,td\n0,0,1\n1,0.001,\n");
        assert!(m.contains(":3:3:"), "{m}");
    }

    #[test]
    fn too_few_rows_missing_file_and_column() {
        let m = input_err("cycle,t\n0,0\n");
        assert!(m.contains("at least 2"), "{m}");
        let m = input_err("# only a comment\n");
        assert!(m.contains("no header"), "{m}");
        let m = input_err("cycle,t,t\n0,0,0\n1,1,1\n");
        assert!(m.contains(":1:3:"), "{m}");
        let missing = std::env::temp_dir().join("hil-tools-no-such-file.csv");
        assert!(matches!(Trace::read(&missing), Err(ToolError::Input(_))));
        let f = TempFile::with("col.csv", "cycle,t\n0,0\n1,1\n");
        let tr = Trace::read(&f.0).unwrap();
        let e = tr.require("Vdmf").unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(":1:1:") && e.to_string().contains("cycle, t"));
    }

    #[test]
    fn time_must_increase() {
        let f = TempFile::with("time.csv", "cycle,t\n0,0\n1,0.1\n2,0.1\n");
        let tr = Trace::read(&f.0).unwrap();
        let m = tr.dt().unwrap_err().to_string();
        assert!(m.contains(":4:2:"), "{m}");
    }

    /// A trace file next to its sidecar (both removed on drop).
    pub(crate) fn with_sidecar(suffix: &str, csv: &str, meta: &str) -> (TempFile, TempFile) {
        let f = TempFile::with(suffix, csv);
        let side = TempFile(sidecar_path(&f.0));
        std::fs::write(&side.0, meta).unwrap();
        (f, side)
    }

    /// A sidecar as the recorder writes it, for columns `(name, unit, what)`.
    pub(crate) fn meta_json(cols: &[(&str, &str, &str)]) -> String {
        let columns: Vec<serde_json::Value> = cols
            .iter()
            .map(|(n, u, w)| serde_json::json!({"name": n, "unit": u, "what": w}))
            .collect();
        serde_json::to_string_pretty(&serde_json::json!({
            "format": META_FORMAT, "graph": "g.ron", "instance": "i", "rate_hz": 1000.0,
            "mode": "lockstep", "columns": columns,
        }))
        .unwrap()
    }

    #[test]
    fn binary_garbage_is_called_a_trace_and_text_reads() {
        // Bad: bytes that are not UTF-8 (a PNG header), and NUL bytes that are.
        let png = TempFile::new("garbage.csv");
        std::fs::write(&png.0, b"cycle,t\n0,0\n\x89PNG\r\n\x1a\n\x00\x00").unwrap();
        let m = Trace::read(&png.0).unwrap_err().to_string();
        let shown = png.0.display().to_string();
        assert!(m.starts_with(&format!("{shown}:3:1:")), "{m}");
        assert!(m.contains("not a trace") && m.contains("0x89"), "{m}");
        assert!(m.contains("header row of column names"), "{m}");
        assert!(!m.contains("parameter"), "{m}");
        let m = input_err("cycle,t\n0,0\n1,\u{0}0.001\n");
        assert!(
            m.contains(":3:3:") && m.contains("U+0000") && m.contains("not a trace"),
            "{m}"
        );
        // Good: the same rows as text.
        let f = TempFile::with("text.csv", "cycle,t\n0,0\n1,0.001\n");
        assert_eq!(Trace::read(&f.0).unwrap().len(), 2);
    }

    #[test]
    fn sidecar_gives_units_and_without_it_the_preset_does() {
        let csv = "cycle,t,rig.sensors.omega1,Vdmf,flags.miss\n0,0,1,1,0\n1,0.001,2,2,0\n";
        let cols = [
            ("cycle", "", "cycle number k"),
            ("t", "s", "model time k·T"),
            (
                "rig.sensors.omega1",
                "rad/s",
                "recorded signal node.port.signal",
            ),
            ("Vdmf", "rad/s", "named column, = rig.sensors.omega1"),
            ("flags.miss", "", "1 when a node missed"),
        ];
        let (f, _side) = with_sidecar("units.csv", csv, &meta_json(&cols));
        let tr = Trace::read(&f.0).unwrap();
        assert_eq!(tr.unit("rig.sensors.omega1"), Some("rad/s"));
        assert_eq!(tr.label("rig.sensors.omega1"), "rig.sensors.omega1 (rad/s)");
        assert_eq!(tr.label("flags.miss"), "flags.miss");
        assert_eq!(tr.source("Vdmf"), Some("rig.sensors.omega1"));
        assert_eq!(tr.meta().unwrap().rate_hz, Some(1000.0));
        // Without the sidecar: the preset names keep their unit, others have none.
        let bare = TempFile::with("bare.csv", csv);
        let tr = Trace::read(&bare.0).unwrap();
        assert!(tr.meta().is_none());
        assert_eq!(tr.label("Vdmf"), "Vdmf (rad/s)");
        assert_eq!(tr.unit("rig.sensors.omega1"), None);
    }

    #[test]
    fn sidecar_of_another_recording_or_not_json_is_refused() {
        let csv = "cycle,t,td\n0,0,1\n1,0.001,2\n";
        let other = meta_json(&[("cycle", "", ""), ("t", "s", ""), ("Vdmf", "rad/s", "")]);
        let (f, side) = with_sidecar("other.csv", csv, &other);
        let m = Trace::read(&f.0).unwrap_err().to_string();
        let shown = side.0.display().to_string();
        assert!(m.starts_with(&shown), "{m}");
        assert!(
            m.contains("column 3 is `Vdmf`") && m.contains("`td`"),
            "{m}"
        );
        assert!(m.contains("another recording"), "{m}");
        std::fs::write(&side.0, "{\"format\": \"hil trace 1\",\n  \"columns\": [}").unwrap();
        let m = Trace::read(&f.0).unwrap_err().to_string();
        assert!(
            m.starts_with(&format!("{shown}:2:")) && m.contains("not valid"),
            "{m}"
        );
        let nine = other.replace("hil trace 1", "hil trace 9");
        std::fs::write(&side.0, &nine).unwrap();
        let m = Trace::read(&f.0).unwrap_err().to_string();
        let line = nine.lines().position(|l| l.contains("\"format\"")).unwrap() + 1;
        assert!(m.starts_with(&format!("{shown}:{line}:3:")), "{m}");
        assert!(m.contains("`hil trace 9`"), "{m}");
        // The matching sidecar reads.
        let good = meta_json(&[("cycle", "", ""), ("t", "s", ""), ("td", "V", "")]);
        std::fs::write(&side.0, good).unwrap();
        assert_eq!(Trace::read(&f.0).unwrap().unit("td"), Some("V"));
    }

    /// An MDF 4 trace of `rows` cycles at 1 kHz written by hil-mdf4 (`cycle`, `t`, `Vdmf`
    /// = 10 t rad/s, `flags.miss`), with the run's facts in its comment; `finish`: finalized.
    fn mdf_trace(suffix: &str, rows: usize, finish: bool) -> TempFile {
        let f = TempFile::new(suffix);
        let ch = |name: &str, unit: &str, comment: &str| hil_mdf4::Channel {
            name: name.into(),
            unit: unit.into(),
            comment: comment.into(),
        };
        let mut comment = hil_mdf4::Comment {
            text: "a test run".into(),
            properties: Vec::new(),
        };
        for (k, v) in [("graph", "g.ron"), ("instance", "i"), ("rate_hz", "1000")] {
            comment.set(k, v);
        }
        comment.set("mode", "lockstep");
        let layout = hil_mdf4::Layout {
            channels: vec![
                ch("cycle", "", "cycle number"),
                ch("t", "s", "model time"),
                ch("Vdmf", "rad/s", "named column, = rig.sensors.omega1"),
                ch("flags.miss", "", "missed nodes"),
            ],
            master: 1,
            group: "cycles".into(),
            group_comment: String::new(),
            comment,
            tool: hil_mdf4::Tool {
                id: "hil".into(),
                vendor: "test".into(),
                version: "0".into(),
                action: "test".into(),
            },
            start_ns: 0,
        };
        let mut w = hil_mdf4::create(&f.0, &layout).unwrap();
        for k in 0..rows {
            let t = k as f64 * 1e-3;
            w.push(&[k as f64, t, 10.0 * t, 0.0]).unwrap();
        }
        if finish {
            w.finish(None).unwrap();
        } else {
            w.flush().unwrap();
        }
        f
    }

    #[test]
    fn mdf_traces_read_with_their_units_and_run() {
        let f = mdf_trace("ok.mf4", 50, true);
        let tr = Trace::read(&f.0).unwrap();
        assert_eq!(tr.names(), ["cycle", "t", "Vdmf", "flags.miss"]);
        assert_eq!(tr.len(), 50);
        // Written from k·1e-3 and 10·k·1e-3: read back to the same bits.
        for (k, (&t, &w)) in tr
            .time()
            .unwrap()
            .iter()
            .zip(tr.col("Vdmf").unwrap())
            .enumerate()
        {
            assert_eq!(t.to_bits(), (k as f64 * 1e-3).to_bits());
            assert_eq!(w.to_bits(), (10.0 * (k as f64 * 1e-3)).to_bits());
        }
        assert!((tr.dt().unwrap() - 1e-3).abs() < 1e-15);
        assert_eq!(tr.label("Vdmf"), "Vdmf (rad/s)");
        assert_eq!(tr.unit("flags.miss"), Some(""));
        assert_eq!(tr.source("Vdmf"), Some("rig.sensors.omega1"));
        let m = tr.meta().unwrap();
        assert_eq!(m.graph.as_deref(), Some("g.ron"));
        assert_eq!(m.rate_hz, Some(1000.0));
        assert_eq!(m.mode.as_deref(), Some("lockstep"));
        // Positions are those of the CSV form: header line 1, record k on line k + 2.
        let e = tr.require("td").unwrap_err().to_string();
        assert!(e.contains(":1:1:") && e.contains("cycle, t, Vdmf"), "{e}");
        assert_eq!(tr.line_of_row(0), 2);
        assert_eq!(tr.column_number("Vdmf"), 3);
        // Recognised by content whatever its name.
        let renamed = TempFile::new("ok.csv");
        std::fs::copy(&f.0, &renamed.0).unwrap();
        assert_eq!(Trace::read(&renamed.0).unwrap().len(), 50);
    }

    #[test]
    fn an_unfinished_mdf_trace_reads_its_flushed_rows() {
        let f = mdf_trace("unfinished.mf4", 30, false);
        assert_eq!(Trace::read(&f.0).unwrap().len(), 30);
    }

    #[test]
    fn damaged_or_mislabelled_mdf_traces_are_input_errors() {
        let f = mdf_trace("cut.mf4", 400, true);
        let bytes = std::fs::read(&f.0).unwrap();
        std::fs::write(&f.0, &bytes[..bytes.len() - 1000]).unwrap();
        let e = Trace::read(&f.0).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let m = e.to_string();
        assert!(m.starts_with(&f.0.display().to_string()), "{m}");
        assert!(m.contains("truncated") && m.ends_with('.'), "{m}");
        assert_eq!(m.lines().count(), 1, "{m}");
        let one = mdf_trace("one.mf4", 1, true);
        let m = Trace::read(&one.0).unwrap_err().to_string();
        assert!(m.contains("1 record(s)") && m.contains("at least 2"), "{m}");
        // A CSV named .mf4 is read as MDF and called what it is.
        let csv = TempFile::with("csv.mf4", "cycle,t\n0,0\n1,0.001\n");
        let m = Trace::read(&csv.0).unwrap_err().to_string();
        assert!(
            m.contains("not an MDF 4 file") && m.contains("CSV trace"),
            "{m}"
        );
    }

    #[test]
    fn short_gaps_are_filled_on_the_grid_and_long_ones_refused() {
        // Rows at t = 0, 1, 2, 5, 6, 7 ms (3 and 4 ms skipped), `y` NaN at 2 ms.
        let t = vec![0.0, 1e-3, 2e-3, 5e-3, 6e-3, 7e-3];
        let y = vec![0.0, 1.0, f64::NAN, 5.0, 6.0, 7.0];
        let tr = Trace::from_columns("gaps.csv", vec![("t".into(), t.clone()), ("y".into(), y)])
            .unwrap();
        let filled = tr.gaps_filled(3).unwrap();
        let f = &filled.trace;
        assert_eq!(f.len(), 8);
        let (ft, fy) = (f.col("t").unwrap(), f.col("y").unwrap());
        for (k, &t) in ft.iter().enumerate() {
            assert!((t - k as f64 * 1e-3).abs() < 1e-12, "t[{k}] = {t}");
        }
        // The skipped rows and the NaN are filled in: y on the grid is k (linear data).
        for (k, &v) in fy.iter().enumerate() {
            assert!((v - k as f64).abs() < 1e-9, "y[{k}] = {v}");
        }
        // Two rows put in (3, 4 ms), one NaN of a row replaced (2 ms).
        let want = [false, false, true, true, true, false, false, false];
        assert_eq!(filled.rows, want);
        assert_eq!(filled.count(), 3);
        let e = tr.gaps_filled(1).unwrap_err().to_string();
        assert!(e.contains("gaps.csv:5:1: 2 samples are missing"), "{e}");
        // NaN at either end takes the nearest finite value; a column of NaN is refused.
        let y = vec![f64::NAN, 1.0, 2.0, 3.0, f64::NAN, f64::NAN];
        let t = (0..6).map(|k| k as f64 * 1e-3).collect::<Vec<_>>();
        let ends = Trace::from_columns("ends.csv", vec![("t".into(), t.clone()), ("y".into(), y)])
            .unwrap();
        let f = ends.gaps_filled(3).unwrap();
        assert_eq!(f.trace.col("y").unwrap(), &[1.0, 1.0, 2.0, 3.0, 3.0, 3.0]);
        assert_eq!(f.rows, [true, false, false, false, true, true]);
        let none = Trace::from_columns(
            "none.csv",
            vec![("t".into(), t), ("y".into(), vec![f64::NAN; 6])],
        )
        .unwrap();
        let e = none.gaps_filled(10).unwrap_err().to_string();
        assert!(e.contains("`y` has 6 non-finite samples"), "{e}");
        // A selection keeps `t` and the columns named.
        let s = tr.select(&["y"]).unwrap();
        assert_eq!(s.names(), ["t", "y"]);
        assert!(
            tr.select(&["nope"])
                .unwrap_err()
                .to_string()
                .contains("nope")
        );
    }
}
