//! The one error type of the analysis tools.

use thiserror::Error;

/// An error from an analysis tool; its `Display` is one sentence for a person.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ToolError {
    /// The input is wrong (a file, a column, a value, an option): the user can fix it.
    #[error("{0}")]
    Input(String),
    /// The input was fine but the work failed (writing a file, drawing a plot).
    #[error("{0}")]
    Runtime(String),
}

impl ToolError {
    /// Process exit code for this error: 2 for bad input, 1 for a runtime failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            ToolError::Input(_) => 2,
            ToolError::Runtime(_) => 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_and_display() {
        let e = ToolError::Input("a.csv:3:2: bad.".into());
        assert_eq!(e.exit_code(), 2);
        assert_eq!(e.to_string(), "a.csv:3:2: bad.");
        assert_eq!(ToolError::Runtime("x".into()).exit_code(), 1);
    }
}
