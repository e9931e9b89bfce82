//! CSV traces: a header row of column names, then one row of numbers per cycle, and next to
//! the trace its sidecar `<trace>.meta.json` ([`sidecar_path`]) with the units, the
//! columns' meaning and the run.
//!
//! Written: every value in the shortest form that reads back to the same `f64`
//! ([`value`]): whole numbers (counts, flags, generations, `-0`) without a decimal point,
//! `NaN`, `inf`, `-inf`, everything else as Rust's shortest round-trip representation;
//! every row ends with a newline. The sidecar is written when the trace is opened and
//! rewritten with the [`Summary`] counts (`rows`, `lost_rows`, `lost_samples`) when it is
//! finished.
//!
//! Read: an optional run of `#` comment lines (and blank lines anywhere), the header, the
//! rows; cells are trimmed. A last line without its newline is a row that a killed run cut
//! (perhaps mid-number): it is dropped, and [`TraceSource::warnings`] says so. A sidecar
//! that is not JSON, not [`FORMAT`], or lists other columns than the header is an error
//! naming the sidecar; without a sidecar the trace has no [`Meta`].

use crate::{FORMAT, Meta, ReadError, Summary, TraceSink, TraceSource};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The sidecar of the CSV trace at `trace`: the same path with `.meta.json` appended.
pub fn sidecar_path(trace: &Path) -> PathBuf {
    let mut s = trace.as_os_str().to_os_string();
    s.push(".meta.json");
    PathBuf::from(s)
}

/// Writes `v` in the shortest form that reads back to the same `f64`: whole numbers
/// without a decimal point (`106132`, `-0`), others as the shortest round trip.
pub fn value(line: &mut String, v: f64) {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        if v == 0.0 && v.is_sign_negative() {
            line.push_str("-0");
        } else {
            let _ = write!(line, "{}", v as i64);
        }
    } else if v.is_nan() {
        line.push_str("NaN");
    } else {
        let _ = write!(line, "{v:?}");
    }
}

/// The sidecar's text for `meta` (without the counts of a finished trace).
pub fn sidecar(meta: &Meta) -> String {
    let columns: Vec<serde_json::Value> = meta
        .columns
        .iter()
        .map(|c| serde_json::json!({"name": c.name, "unit": c.unit, "what": c.what}))
        .collect();
    let v = serde_json::json!({
        "format": meta.format,
        "graph": meta.graph,
        "instance": meta.instance,
        "rate_hz": meta.rate_hz,
        "mode": meta.mode,
        "columns": columns,
    });
    serde_json::to_string_pretty(&v).expect("JSON")
}

/// A CSV trace being written.
pub struct CsvSink {
    out: BufWriter<File>,
    line: String,
    /// The sidecar's path and text (rewritten with the counts at the end).
    sidecar: (PathBuf, String),
}

impl CsvSink {
    /// Creates the trace at `path` (replacing it) and its sidecar: the header and the
    /// sidecar are written at once.
    pub fn create(path: &Path, meta: &Meta) -> std::io::Result<CsvSink> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(path)?);
        writeln!(out, "{}", meta.names().join(","))?;
        let side = sidecar_path(path);
        let text = sidecar(meta);
        std::fs::write(&side, &text)?;
        Ok(CsvSink {
            out,
            line: String::with_capacity(1024),
            sidecar: (side, text),
        })
    }
}

impl TraceSink for CsvSink {
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        self.line.clear();
        for (i, &v) in values.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            value(&mut self.line, v);
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    fn finish(mut self: Box<Self>, summary: &Summary) -> std::io::Result<()> {
        self.out.flush()?;
        let (path, text) = &self.sidecar;
        let mut v: serde_json::Value = serde_json::from_str(text).expect("the sidecar is JSON");
        v["rows"] = summary.rows.into();
        v["lost_rows"] = summary.lost_rows.into();
        v["lost_samples"] = summary.lost_samples.into();
        std::fs::write(path, serde_json::to_string_pretty(&v).expect("JSON"))
    }
}

/// What a trace is, for error messages about files that are not one.
pub const TRACE_IS: &str = "a trace is the CSV text `hil run` writes: a header row of column names (e.g. `cycle,t,td`), then one row of numbers per cycle (or an MDF 4 file, `hil run --trace X.mf4`)";

/// 1-based line and column of byte `offset` in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..offset.min(text.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let col = String::from_utf8_lossy(&before[start..]).chars().count() + 1;
    (line, col)
}

/// A CSV trace read from disk.
pub struct CsvSource {
    path: PathBuf,
    text: String,
    /// Byte offset of the next line to read.
    pos: usize,
    /// 1-based number of the next line to read.
    next_line: u64,
    names: Vec<String>,
    header_line: u64,
    line: u64,
    rows: usize,
    meta: Option<Meta>,
    warnings: Vec<String>,
}

impl CsvSource {
    /// Opens the trace at `path`: checks that it is text, reads its header and its sidecar
    /// (when there is one).
    pub fn open(path: &Path) -> Result<CsvSource, ReadError> {
        let shown = path.display();
        let bytes = std::fs::read(path).map_err(|e| {
            ReadError(format!(
                "{shown}:1:1: cannot read the trace ({e}); give the path of a CSV trace written by `hil run`."
            ))
        })?;
        let text = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => {
                let at = e.utf8_error().valid_up_to();
                let bytes = e.into_bytes();
                let (line, col) = line_col(&String::from_utf8_lossy(&bytes[..at]), at);
                return Err(ReadError(format!(
                    "{shown}:{line}:{col}: this file is not a trace: byte 0x{:02x} is not text (UTF-8); {TRACE_IS}.",
                    bytes[at]
                )));
            }
        };
        if let Some(at) = text.find(|c: char| c.is_control() && !matches!(c, '\n' | '\r' | '\t')) {
            let (line, col) = line_col(&text, at);
            return Err(ReadError(format!(
                "{shown}:{line}:{col}: this file is not a trace: it holds the control character U+{:04X}, so it is binary, not text; {TRACE_IS}.",
                text[at..].chars().next().map_or(0, |c| c as u32)
            )));
        }
        let mut src = CsvSource {
            path: path.to_path_buf(),
            text,
            pos: 0,
            next_line: 1,
            names: Vec::new(),
            header_line: 0,
            line: 0,
            rows: 0,
            meta: None,
            warnings: Vec::new(),
        };
        let mut last_line = 1;
        while let Some((line, range, _)) = src.next_content() {
            last_line = line;
            let content = &src.text[range];
            if content.is_empty() || content.starts_with('#') {
                continue;
            }
            let mut names = Vec::new();
            for (i, field) in content.split(',').map(str::trim).enumerate() {
                let col = i + 1;
                let name = field.trim_matches('"');
                if name.is_empty() {
                    return Err(ReadError(format!(
                        "{shown}:{line}:{col}: the trace's header has an empty column name; name every column (e.g. `cycle`, `t`, `node.port.signal`)."
                    )));
                }
                if names.iter().any(|n| n == name) {
                    return Err(ReadError(format!(
                        "{shown}:{line}:{col}: the column name `{name}` appears twice in the trace's header; every column name must be unique."
                    )));
                }
                names.push(name.to_string());
            }
            src.header_line = line;
            src.names = names;
            break;
        }
        if src.names.is_empty() {
            return Err(ReadError(format!(
                "{shown}:{last_line}:1: the trace has no header row; its first line that is not a `#` comment must name the columns (e.g. `cycle,t,td`)."
            )));
        }
        src.line = src.header_line;
        src.meta = read_sidecar(path, &src.names, src.header_line)?;
        Ok(src)
    }

    /// The next line: its number, the byte range of its content (trimmed) and whether it
    /// ended with a newline.
    fn next_content(&mut self) -> Option<(u64, std::ops::Range<usize>, bool)> {
        if self.pos >= self.text.len() {
            return None;
        }
        let rest = &self.text[self.pos..];
        let (raw, complete, len) = match rest.find('\n') {
            Some(i) => (&rest[..i], true, i + 1),
            None => (rest, false, rest.len()),
        };
        let lead = raw.len() - raw.trim_start().len();
        let start = self.pos + lead;
        let end = self.pos + raw.trim_end().len().max(lead);
        self.pos += len;
        let line = self.next_line;
        self.next_line += 1;
        Some((line, start..end, complete))
    }
}

impl TraceSource for CsvSource {
    fn path(&self) -> &Path {
        &self.path
    }

    fn names(&self) -> &[String] {
        &self.names
    }

    fn meta(&self) -> Option<&Meta> {
        self.meta.as_ref()
    }

    fn next_row(&mut self, row: &mut Vec<f64>) -> Result<bool, ReadError> {
        row.clear();
        while let Some((line, range, complete)) = self.next_content() {
            let content = &self.text[range];
            if content.is_empty() || content.starts_with('#') {
                continue;
            }
            if !complete {
                self.warnings.push(format!(
                    "{}:{line}:1: the last row has no newline: a killed run cut it, so it is left out",
                    self.path.display()
                ));
                return Ok(false);
            }
            let shown = self.path.display();
            let fields: Vec<&str> = content.split(',').map(str::trim).collect();
            if fields.len() != self.names.len() {
                let col = fields.len().min(self.names.len()) + 1;
                return Err(ReadError(format!(
                    "{shown}:{line}:{col}: the trace's row has {} values, but its header names {} columns; write one value per column (NaN where missing).",
                    fields.len(),
                    self.names.len()
                )));
            }
            for (i, field) in fields.iter().enumerate() {
                let value: f64 = field.parse().map_err(|_| {
                    let hint = if self.rows == 0 {
                        format!(" ({TRACE_IS})")
                    } else {
                        String::new()
                    };
                    ReadError(format!(
                        "{shown}:{line}:{}: `{field}` in column `{}` of the trace is not a number; write a decimal number such as 0.25 or 1e-3, or NaN for a missing value{hint}.",
                        i + 1,
                        self.names[i]
                    ))
                })?;
                row.push(value);
            }
            self.line = line;
            self.rows += 1;
            return Ok(true);
        }
        Ok(false)
    }

    fn header_line(&self) -> u64 {
        self.header_line
    }

    fn line(&self) -> u64 {
        self.line
    }

    fn warnings(&self) -> &[String] {
        &self.warnings
    }
}

/// Reads the sidecar of the trace at `trace` (header `names` on line `header_line`), if
/// there is one; an error naming the sidecar when it is unreadable, not the known format,
/// or describes other columns than the trace has.
fn read_sidecar(
    trace: &Path,
    names: &[String],
    header_line: u64,
) -> Result<Option<Meta>, ReadError> {
    let side = sidecar_path(trace);
    let shown = side.display();
    let fix = "it should be the JSON `hil run` writes next to the trace; re-record, or delete it to read the trace without units";
    let text = match std::fs::read(&side) {
        Ok(b) => String::from_utf8(b).map_err(|e| {
            ReadError(format!(
                "{shown}:1:1: the trace's sidecar is not text ({e}); {fix}."
            ))
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(ReadError(format!(
                "{shown}:1:1: cannot read the trace's sidecar ({e}); {fix}."
            )));
        }
    };
    let meta: Meta = serde_json::from_str(&text).map_err(|e| {
        ReadError(format!(
            "{shown}:{}:{}: the trace's sidecar is not valid ({e}); {fix}.",
            e.line().max(1),
            e.column().max(1)
        ))
    })?;
    let at = |needle: &str| {
        let (l, c) = line_col(&text, text.find(needle).unwrap_or(0));
        format!("{shown}:{l}:{c}")
    };
    if meta.format != FORMAT {
        return Err(ReadError(format!(
            "{}: the trace's sidecar has format `{}`, but this hil reads `{FORMAT}`; {fix}.",
            at("\"format\""),
            meta.format
        )));
    }
    let listed: Vec<&str> = meta.columns.iter().map(|c| c.name.as_str()).collect();
    if listed != names {
        let i = (0..names.len().max(listed.len()))
            .find(|&i| names.get(i).map(String::as_str) != listed.get(i).copied())
            .unwrap_or(0);
        let (place, said) = match listed.get(i) {
            Some(n) => (at(&format!("\"{n}\"")), format!("`{n}`")),
            None => (at("\"columns\""), "nothing".to_string()),
        };
        let has = names
            .get(i)
            .map_or("nothing".to_string(), |n| format!("`{n}`"));
        return Err(ReadError(format!(
            "{place}: the sidecar says column {} is {said}, but the trace {} has {has} there (header on line {header_line}); the sidecar belongs to another recording: re-record, or delete it to read the trace without units.",
            i + 1,
            trace.display()
        )));
    }
    Ok(Some(meta))
}

#[cfg(test)]
mod tests {
    use super::value;

    #[test]
    fn values_read_back_to_the_same_bits() {
        for v in [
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
            f64::MIN_POSITIVE / 4.0,
            f64::MAX,
        ] {
            let mut s = String::new();
            value(&mut s, v);
            let back: f64 = s.parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v} written as {s}");
        }
        let mut s = String::new();
        value(&mut s, 106132.0);
        assert_eq!(s, "106132");
        s.clear();
        value(&mut s, f64::NAN);
        assert_eq!(s, "NaN");
    }
}
