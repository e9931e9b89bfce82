//! RON parameter-file loading with `file:line:column` errors.
//!
//! Every parameter type in this crate is a serde type with `deny_unknown_fields`; syntax
//! errors, unknown keys and missing fields are reported with the position `ron` gives.
//! Semantic checks (non-physical values, NaN/inf) go through [`Validate`]; the offending
//! field is then positioned in the source text with [`locate`]. The `ron` extension
//! `implicit_some` is on, so an `Option` field may be written without `Some(..)`.

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::{Path, PathBuf};

/// An error in a parameter or graph file, positioned at `file:line:column` (1-based).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamError {
    /// The file the error is in.
    pub file: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (characters).
    pub column: usize,
    /// One sentence: what is wrong and what would be valid.
    pub message: String,
}

impl ParamError {
    /// Builds an error at an explicit position.
    pub fn new(file: &Path, line: usize, column: usize, message: impl Into<String>) -> Self {
        ParamError {
            file: file.to_path_buf(),
            line,
            column,
            message: message.into(),
        }
    }

    /// Builds an error for a semantic [`FieldError`], positioned with [`locate`] in `src`.
    pub fn from_field(file: &Path, src: &str, err: &FieldError) -> Self {
        let (line, column) = locate(src, &err.field);
        ParamError::new(file, line, column, err.to_string())
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}",
            self.file.display(),
            self.line,
            self.column,
            self.message
        )
    }
}

impl std::error::Error for ParamError {}

/// A semantic error in one field, before it is positioned in a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `actuator.j`.
    pub field: String,
    /// What is wrong and what would be valid, e.g. "must be a positive inertia in kg·m², got -1e-6".
    pub message: String,
}

impl FieldError {
    /// A new error for `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            message: message.into(),
        }
    }

    /// Prefixes the field path with `parent.` (for nested validation).
    pub fn within(mut self, parent: &str) -> Self {
        if !parent.is_empty() {
            self.field = if self.field.is_empty() {
                parent.to_string()
            } else if self.field.starts_with('[') {
                format!("{parent}{}", self.field)
            } else {
                format!("{parent}.{}", self.field)
            };
        }
        self
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "field `{}` {}", self.field, self.message)
    }
}

impl std::error::Error for FieldError {}

/// Semantic validation of a parameter set (physical ranges, finiteness).
pub trait Validate {
    /// `Ok(())` when every field is physically meaningful.
    fn validate(&self) -> Result<(), FieldError>;
}

/// The `ron` options used for every file: `implicit_some` enabled.
pub fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

/// Turns a `ron` error into a [`ParamError`] with the same position.
pub fn from_ron_error(err: &ron::error::SpannedError, file: &Path) -> ParamError {
    use ron::error::Error as E;
    let message = match &err.code {
        E::NoSuchStructField {
            expected,
            found,
            outer,
        } => format!(
            "unknown field `{found}`{}; valid fields are {}",
            outer
                .as_ref()
                .map(|o| format!(" in `{o}`"))
                .unwrap_or_default(),
            list(expected)
        ),
        E::MissingStructField { field, outer } => format!(
            "missing field `{field}`{}; add `{field}: <value>`",
            outer
                .as_ref()
                .map(|o| format!(" in `{o}`"))
                .unwrap_or_default()
        ),
        E::NoSuchEnumVariant {
            expected,
            found,
            outer,
        } => format!(
            "unknown variant `{found}`{}; valid variants are {}",
            outer
                .as_ref()
                .map(|o| format!(" of `{o}`"))
                .unwrap_or_default(),
            list(expected)
        ),
        other => format!("invalid RON: {other}"),
    };
    ParamError::new(file, err.span.start.line, err.span.start.col, message)
}

fn list(items: &[&str]) -> String {
    if items.is_empty() {
        return "none".into();
    }
    items
        .iter()
        .map(|s| format!("`{s}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Parses RON source text; syntax errors, unknown keys and missing fields come back with
/// `ron`'s position in `file`.
pub fn parse_ron<T: DeserializeOwned>(src: &str, file: &Path) -> Result<T, ParamError> {
    ron_options()
        .from_str(src)
        .map_err(|e| from_ron_error(&e, file))
}

/// Reads the file to a string; a missing or unreadable file is a [`ParamError`] at 1:1.
pub fn read_source(path: &Path) -> Result<String, ParamError> {
    std::fs::read_to_string(path).map_err(|e| {
        ParamError::new(
            path,
            1,
            1,
            format!("cannot read the parameter file ({e}); give an existing RON file"),
        )
    })
}

/// Reads and parses a RON file (no semantic validation).
pub fn load_ron<T: DeserializeOwned>(path: &Path) -> Result<T, ParamError> {
    let src = read_source(path)?;
    parse_ron(&src, path)
}

/// Parses RON source and validates it; a [`FieldError`] is positioned with [`locate`].
pub fn parse_validated<T: DeserializeOwned + Validate>(
    src: &str,
    file: &Path,
) -> Result<T, ParamError> {
    let value: T = parse_ron(src, file)?;
    value
        .validate()
        .map_err(|e| ParamError::from_field(file, src, &e))?;
    Ok(value)
}

/// Reads, parses and validates a RON file.
pub fn load_validated<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ParamError> {
    let src = read_source(path)?;
    parse_validated(&src, path)
}

/// Line and column (1-based) of byte offset `offset` in `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = 1 + before.matches('\n').count();
    let col = 1 + before.rsplit('\n').next().map_or(0, |l| l.chars().count());
    (line, col)
}

/// A key (`name:`) found in RON text, with its byte offset and paren/bracket depth.
struct Key<'a> {
    name: &'a str,
    offset: usize,
    depth: usize,
}

/// Scans RON text for `identifier :` keys and for scope closings, skipping strings and
/// comments. Returns the keys and, for each key, the offset where its enclosing scope ends.
fn scan_keys(src: &str) -> (Vec<Key<'_>>, Vec<(usize, usize)>) {
    let b = src.as_bytes();
    let mut keys = Vec::new();
    let mut closes = Vec::new(); // (offset, depth after close)
    let mut depth = 0usize;
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
            b'/' if i + 1 < b.len() && b[i + 1] == b'/' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if i + 1 < b.len() && b[i + 1] == b'*' => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
            }
            b'"' => {
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i += 1;
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                i += 1;
            }
            b')' | b']' | b'}' => {
                depth = depth.saturating_sub(1);
                closes.push((i, depth));
                i += 1;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                let mut j = i;
                while j < b.len()
                    && (b[j] == b' ' || b[j] == b'\t' || b[j] == b'\r' || b[j] == b'\n')
                {
                    j += 1;
                }
                if j < b.len() && b[j] == b':' && !(j + 1 < b.len() && b[j + 1] == b':') {
                    keys.push(Key {
                        name: &src[start..i],
                        offset: start,
                        depth,
                    });
                }
            }
            _ => i += 1,
        }
    }
    (keys, closes)
}

/// Best-effort 1-based (line, column) of a dotted field path such as `actuator.j` or
/// `nodes.rig` in RON text: each component is searched as a `name:` key inside the scope of
/// the previous one. Index suffixes (`items[2]`) and components that are not keys (enum
/// variant names) are skipped. Falls back to the deepest component found, then to (1, 1).
pub fn locate(src: &str, field_path: &str) -> (usize, usize) {
    let (keys, closes) = scan_keys(src);
    let mut pos = 0usize; // search from this offset
    let mut scope_depth = 0usize; // keys must be deeper than this
    let mut scope_end = src.len();
    let mut found: Option<usize> = None;
    for comp in field_path.split('.') {
        let name = comp.split('[').next().unwrap_or(comp);
        if name.is_empty() {
            continue;
        }
        let hit = keys.iter().find(|k| {
            k.offset >= pos && k.offset < scope_end && k.depth > scope_depth && k.name == name
        });
        if let Some(k) = hit {
            found = Some(k.offset);
            pos = k.offset + k.name.len();
            scope_depth = k.depth;
            scope_end = closes
                .iter()
                .find(|(o, d)| *o > k.offset && *d < k.depth)
                .map_or(src.len(), |(o, _)| *o);
        }
    }
    found.map_or((1, 1), |o| line_col(src, o))
}

/// Formats a number for messages: plain for ordinary magnitudes, exponent form otherwise
/// (`-1e-6`, not `-0.000001`).
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Checks that `v` is finite and > 0.
pub fn positive(field: &str, v: f64, what: &str) -> Result<(), FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be a positive {what}, got {}", fmt_num(v)),
        ))
    }
}

/// Checks that `v` is finite and ≥ 0.
pub fn non_negative(field: &str, v: f64, what: &str) -> Result<(), FieldError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be a non-negative {what}, got {}", fmt_num(v)),
        ))
    }
}

/// Checks that `v` is finite.
pub fn finite(field: &str, v: f64, what: &str) -> Result<(), FieldError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be a finite {what}, got {}", fmt_num(v)),
        ))
    }
}

/// Resolves `path` against `base_dir` unless it is absolute.
pub fn resolve(base_dir: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base_dir.join(path)
    }
}

/// Reads a CSV file of numeric rows (comma, semicolon or whitespace separated; lines that
/// start with `#` or do not parse as numbers in the first row are treated as a header).
/// Returns the rows; every row must have at least `min_cols` columns.
pub fn read_csv(path: &Path, min_cols: usize) -> Result<Vec<Vec<f64>>, ParamError> {
    let src = read_source(path)?;
    let mut rows = Vec::new();
    for (n, line) in src.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = t
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let parsed: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        match parsed {
            Ok(v) if v.len() >= min_cols && v.iter().all(|x| x.is_finite()) => rows.push(v),
            Ok(_) => {
                return Err(ParamError::new(
                    path,
                    n + 1,
                    1,
                    format!("each row must hold at least {min_cols} finite numbers"),
                ));
            }
            Err(_) if rows.is_empty() => continue, // header
            Err(_) => {
                return Err(ParamError::new(
                    path,
                    n + 1,
                    1,
                    format!("row is not numeric; expected {min_cols} numbers per row"),
                ));
            }
        }
    }
    if rows.is_empty() {
        return Err(ParamError::new(
            path,
            1,
            1,
            format!("the table is empty; expected rows of {min_cols} numbers"),
        ));
    }
    Ok(rows)
}
