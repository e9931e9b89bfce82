//! Parameter files of the rig: the RON machinery of `hil_config` (re-exported here, so
//! that every parameter type reads `crate::params::...`), plus numeric CSV tables.
//!
//! Every parameter type in this crate is a serde type with `deny_unknown_fields`; syntax
//! errors, unknown keys and missing fields are reported with the position `ron` gives.
//! Semantic checks (non-physical values, NaN/inf) go through [`Validate`]; the offending
//! field is then positioned in the source text with [`locate`].

pub use hil_config::{
    FieldError, ParamError, Validate, finite, fmt_num, from_ron_error, line_col, load_ron,
    load_validated, locate, non_negative, parse_ron, parse_validated, positive, read_source,
    resolve, ron_options,
};
use std::path::Path;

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
