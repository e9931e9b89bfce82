//! Errors positioned in a file: [`ParamError`] (`file:line:column` and one sentence) and
//! [`FieldError`] (a field path and a message, before it is positioned).

use crate::locate::locate;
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

    /// Builds an error for a semantic [`FieldError`], positioned with [`locate`](crate::locate::locate) in `src`.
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
