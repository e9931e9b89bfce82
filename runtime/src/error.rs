//! The errors at the runtime's public boundary, each with the exit code `hil` ends with:
//! 2 for bad input (nothing was started), 1 for a failure of the run. A leaf: the
//! supervisor ([`crate::supervisor::run`]) and the in-process executor
//! ([`crate::inprocess::run`]) return it; the binary prints it and exits with
//! [`RunError::exit_code`], no message text decides.

/// Why a run did not complete, in one sentence, and what kind of failure it is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunError {
    /// The input is wrong — a file, a value, an argument, a trace another run is writing —
    /// and the user can fix it; nothing was started. Exit 2.
    #[error("{0}")]
    BadInput(String),
    /// The run asks for what this executor does not do (the in-process executor: realtime,
    /// injected faults, a kind that runs only as a process of its own); nothing was
    /// started. Exit 2.
    #[error("{0}")]
    Unsupported(String),
    /// A node failed: at start-up, in a cycle, past its restart budget, or a limit or the
    /// overrun policy ended the run. Exit 1.
    #[error("{0}")]
    NodeFailed(String),
    /// The runtime's own work failed: the instance folder, the bus, a trace file, a signal
    /// handler, a process it starts. Exit 1.
    #[error("{0}")]
    Io(String),
}

impl RunError {
    /// The process exit code for this error: 2 for bad input, 1 for a failure of the run.
    pub fn exit_code(&self) -> i32 {
        match self {
            RunError::BadInput(_) | RunError::Unsupported(_) => 2,
            RunError::NodeFailed(_) | RunError::Io(_) => 1,
        }
    }

    /// A failure of the runtime's own work, with the whole chain of causes of `e`.
    pub fn io(e: impl std::fmt::Display) -> RunError {
        RunError::Io(format!("{e:#}"))
    }

    /// A node's failure, with the whole chain of causes of `e`.
    pub fn node(e: impl std::fmt::Display) -> RunError {
        RunError::NodeFailed(format!("{e:#}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_and_messages() {
        assert_eq!(RunError::BadInput("a.ron:3:2: bad.".into()).exit_code(), 2);
        assert_eq!(RunError::Unsupported("no.".into()).exit_code(), 2);
        assert_eq!(RunError::NodeFailed("rig died.".into()).exit_code(), 1);
        assert_eq!(RunError::Io("disk full.".into()).exit_code(), 1);
        assert_eq!(
            RunError::BadInput("a.ron:3:2: bad.".into()).to_string(),
            "a.ron:3:2: bad."
        );
        let chained = anyhow::anyhow!("the cause").context("node `x` could not start");
        assert_eq!(
            RunError::node(&chained).to_string(),
            "node `x` could not start: the cause"
        );
    }
}
