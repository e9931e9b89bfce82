//! Errors of the PA228 hardware layer; each names the file it is about.

use std::path::{Path, PathBuf};

/// An error of the hardware layer. The outputs have been written to zero current (as far
/// as the DAC files could be written) before any of these is returned.
#[derive(Debug, thiserror::Error)]
pub enum Pa228Error {
    /// A device, channel or attribute file is not there.
    #[error("{}: {message}", path.display())]
    NotFound {
        /// The file or folder looked for.
        path: PathBuf,
        /// What was expected there.
        message: String,
    },
    /// A file exists but cannot be read or written as needed.
    #[error("{}: {message}", path.display())]
    Access {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A system call on a value file failed.
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operation (`open`, `read`, `write`).
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// A value file holds something that is not a value of the expected kind.
    #[error("{}: `{text}` is not {expected}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The text read (at most 40 characters).
        text: String,
        /// What was expected, e.g. "an integer".
        expected: String,
    },
    /// A device is not set up as the configuration needs (function, ceiling, range).
    #[error("{}: {message}", path.display())]
    Setup {
        /// The attribute concerned.
        path: PathBuf,
        /// What is wrong and what would be valid.
        message: String,
    },
    /// A count moved more in one sample than the configured maximum speed allows: a lost
    /// encoder signal, electrical noise or a counter reset. The outputs are at zero.
    #[error(
        "{}: the {axis} count jumped by {delta} counts in {interval_ms:.3} ms, more than the {max} counts `max_speed` allows; outputs at zero, stopping",
        path.display()
    )]
    CountJump {
        /// The counter's `count` file.
        path: PathBuf,
        /// `actuator` or `load motor`.
        axis: &'static str,
        /// The count change seen, counts.
        delta: i128,
        /// The largest change allowed in that interval, counts.
        max: u64,
        /// The interval since the previous sample, ms.
        interval_ms: f64,
    },
    /// The configuration is not usable (after validation: the rate, the estimator).
    #[error("PA228 configuration: {0}")]
    Config(String),
    /// The hardware layer stopped after a fault (or a termination signal); it writes only
    /// zero from now on.
    #[error("the PA228 outputs are stopped at zero: {0}")]
    Stopped(String),
}

impl Pa228Error {
    /// An [`Io`](Pa228Error::Io) error.
    pub fn io(path: &Path, op: &'static str, source: std::io::Error) -> Pa228Error {
        Pa228Error::Io {
            path: path.to_path_buf(),
            op,
            source,
        }
    }

    /// The file the error is about.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Pa228Error::NotFound { path, .. }
            | Pa228Error::Access { path, .. }
            | Pa228Error::Io { path, .. }
            | Pa228Error::Parse { path, .. }
            | Pa228Error::Setup { path, .. }
            | Pa228Error::CountJump { path, .. } => Some(path),
            Pa228Error::Stopped(_) | Pa228Error::Config(_) => None,
        }
    }
}
