//! Reading recorded traces (CSV written by the runtime's recorder; the columns are in the README).
//!
//! Layout: an optional run of `#` comment lines, one header row of column names, then one
//! row per cycle. Every value is a number as Rust formats an `f64` (`NaN` for a missing
//! value). Usual columns: `cycle`, `t` (s of model time), `node.port.signal` columns,
//! the paper's preset (`td`, `td_tq`, `pdm`, `Vdmf`, `t1`, `t1_tq`) and the per-cycle
//! flags `flags.miss`, `flags.fallback`, `gen.NODE`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::ToolError;

/// Name of the time column (s of model time).
pub const TIME: &str = "t";
/// Name of the cycle-counter column (integer).
pub const CYCLE: &str = "cycle";
/// The paper's six Real-time Trace signals, in the order of its Figures 2 and 3
/// (row-major over a 3×2 grid: actuator on the left, load motor and velocity on the right).
pub const PAPER_SIGNALS: [&str; 6] = ["td", "t1", "td_tq", "t1_tq", "pdm", "Vdmf"];

/// A trace held in memory, column by column.
#[derive(Debug, Clone)]
pub struct Trace {
    path: PathBuf,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    index: HashMap<String, usize>,
    header_line: u64,
    row_lines: Vec<u64>,
}

impl Trace {
    /// Fewest data rows a trace must have to be read.
    pub const MIN_ROWS: usize = 2;

    /// Reads a trace from a CSV file; every problem is a [`ToolError::Input`] naming
    /// `file:line:column`.
    pub fn read(path: impl AsRef<Path>) -> Result<Trace, ToolError> {
        let path = path.as_ref();
        let shown = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ToolError::Input(format!(
                "{shown}:1:1: cannot read the trace ({e}); give the path of a UTF-8 CSV trace written by `hil run`."
            ))
        })?;

        let mut names: Vec<String> = Vec::new();
        let mut index = HashMap::new();
        let mut columns: Vec<Vec<f64>> = Vec::new();
        let mut header_line = 0;
        let mut row_lines = Vec::new();
        let mut last_line = 1;
        for (i, raw) in text.lines().enumerate() {
            let line = i as u64 + 1;
            last_line = line;
            let content = raw.trim();
            if content.is_empty() || content.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = content.split(',').map(str::trim).collect();
            if names.is_empty() {
                header_line = line;
                for (i, field) in fields.iter().enumerate() {
                    let col = i + 1;
                    let name = field.trim_matches('"');
                    if name.is_empty() {
                        return Err(ToolError::Input(format!(
                            "{shown}:{line}:{col}: the header has an empty column name; name every column (e.g. `cycle`, `t`, `node.port.signal`)."
                        )));
                    }
                    if index.insert(name.to_string(), i).is_some() {
                        return Err(ToolError::Input(format!(
                            "{shown}:{line}:{col}: the column name `{name}` appears twice in the header; every column name must be unique."
                        )));
                    }
                    names.push(name.to_string());
                }
                columns = vec![Vec::new(); names.len()];
                continue;
            }
            if fields.len() != names.len() {
                let col = fields.len().min(names.len()) + 1;
                return Err(ToolError::Input(format!(
                    "{shown}:{line}:{col}: the row has {} values, but the header names {} columns; write one value per column (NaN where missing).",
                    fields.len(),
                    names.len()
                )));
            }
            for (i, field) in fields.iter().enumerate() {
                let value: f64 = field.parse().map_err(|_| {
                    ToolError::Input(format!(
                        "{shown}:{line}:{}: `{field}` in column `{}` is not a number; write a decimal number such as 0.25 or 1e-3, or NaN for a missing value.",
                        i + 1,
                        names[i]
                    ))
                })?;
                columns[i].push(value);
            }
            row_lines.push(line);
        }
        if names.is_empty() {
            return Err(ToolError::Input(format!(
                "{shown}:{last_line}:1: the trace has no header row; its first line that is not a `#` comment must name the columns (e.g. `cycle,t,td`)."
            )));
        }
        if row_lines.len() < Self::MIN_ROWS {
            return Err(ToolError::Input(format!(
                "{shown}:{last_line}:1: the trace has {} data row(s), but at least {} are needed; record a longer run.",
                row_lines.len(),
                Self::MIN_ROWS
            )));
        }
        Ok(Trace {
            path: path.to_path_buf(),
            names,
            columns,
            index,
            header_line,
            row_lines,
        })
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
        })
    }

    /// The file the trace was read from.
    pub fn path(&self) -> &Path {
        &self.path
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
}
