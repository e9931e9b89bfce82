//! A progress bar on stderr for long work (lockstep runs, `hil bench`, identification),
//! drawn only when stderr is a terminal: pipes and CI logs get nothing of it.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// A progress bar that is there only on a terminal; every method is a no-op otherwise.
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A bar of `len` steps counted in `unit` (e.g. `cycles`), or a spinner with a count when
    /// the length is not known; nothing when stderr is not a terminal.
    pub fn new(len: Option<u64>, unit: &str) -> Progress {
        if !std::io::stderr().is_terminal() {
            return Progress::hidden();
        }
        let (bar, template) = match len {
            Some(n) => (
                ProgressBar::new(n),
                format!("{{bar:24}} {{pos}}/{{len}} {unit} {{msg}} {{eta}} left"),
            ),
            None => (
                ProgressBar::new_spinner(),
                format!("{{spinner}} {{pos}} {unit} {{msg}} {{elapsed}}"),
            ),
        };
        bar.set_style(ProgressStyle::with_template(&template).expect("a valid template"));
        Progress { bar: Some(bar) }
    }

    /// No bar at all (for runs inside other work, and for tests).
    pub fn hidden() -> Progress {
        Progress { bar: None }
    }

    /// Whether a bar is drawn.
    pub fn is_shown(&self) -> bool {
        self.bar.is_some()
    }

    /// Moves the bar to `pos` steps done.
    pub fn set(&self, pos: u64) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
    }

    /// Changes the number of steps.
    pub fn set_length(&self, len: u64) {
        if let Some(b) = &self.bar {
            b.set_length(len);
        }
    }

    /// The text after the count (e.g. what is being measured, misses so far).
    pub fn message(&self, msg: impl Into<String>) {
        if let Some(b) = &self.bar {
            b.set_message(msg.into());
        }
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}
