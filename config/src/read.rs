//! Reading RON files: `implicit_some` on, `ron`'s errors turned into [`ParamError`]s with
//! the same position and a sentence that lists what would be valid.

use crate::error::ParamError;
use crate::locate::{duplicate_key, line_col};
use crate::validate::Validate;
use serde::de::DeserializeOwned;
use std::path::Path;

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
    no_duplicate_keys(src, file)?;
    ron_options()
        .from_str(src)
        .map_err(|e| from_ron_error(&e, file))
}

/// A key written twice in one scope is an error at the second one (serde's maps would keep
/// the last value without a word).
pub fn no_duplicate_keys(src: &str, file: &Path) -> Result<(), ParamError> {
    match duplicate_key(src) {
        None => Ok(()),
        Some((name, first, second)) => {
            let (l1, c1) = line_col(src, first);
            let (l, c) = line_col(src, second);
            Err(ParamError::new(
                file,
                l,
                c,
                format!(
                    "duplicate key `{name}` (first written at line {l1}, column {c1}); each key may appear once in its section: rename or remove one"
                ),
            ))
        }
    }
}

/// Reads the file to a string; a missing or unreadable file is a [`ParamError`] at 1:1.
pub fn read_source(path: &Path) -> Result<String, ParamError> {
    std::fs::read_to_string(path).map_err(|e| {
        let msg = if e.kind() == std::io::ErrorKind::InvalidData {
            "this file is not text (it holds bytes that are not UTF-8); give a RON file".into()
        } else {
            format!("cannot read this file ({e}); give an existing RON file")
        };
        ParamError::new(path, 1, 1, msg)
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
