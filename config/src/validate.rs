//! Semantic validation of parameter sets: the [`Validate`] trait and the range checks
//! every parameter type uses, with messages that say what would be valid.

use crate::error::FieldError;

/// Semantic validation of a parameter set (physical ranges, finiteness).
pub trait Validate {
    /// `Ok(())` when every field is physically meaningful.
    fn validate(&self) -> Result<(), FieldError>;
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
