//! Errors of the reader: the file, where in it (byte offset), and what is wrong.

use std::fmt;
use std::path::PathBuf;

/// A file that cannot be read as an MDF 4 trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Error {
    /// The file.
    pub path: PathBuf,
    /// Byte offset in the file of the block or field at fault, when there is one.
    pub offset: Option<u64>,
    /// What is wrong and what would be valid.
    pub message: String,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.offset {
            Some(at) => write!(f, "{}: byte {at}: {}", self.path.display(), self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for Error {}
