//! `hil scope`: the command line; the scope itself (terminal UI, snapshots) is the
//! `hil-scope` crate.

use std::path::PathBuf;
use std::process::ExitCode;

/// `hil scope`.
#[derive(clap::Args)]
pub struct ScopeArgs {
    /// Signals to show: `node.port.signal` or a column name of the graph's `record`
    /// section (e.g. `Vdmf`).
    #[arg(required = true, value_name = "SIGNAL")]
    signals: Vec<String>,
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Width of the rolling plots, s of model time.
    #[arg(long, default_value_t = 5.0, allow_hyphen_values = true)]
    window: f64,
    /// Record this many consecutive cycles without a terminal UI, write `--out`, exit.
    #[arg(long, requires = "out", value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    snapshot: Option<u64>,
    /// The snapshot's file: `.csv` (columns cycle, t, the signals) or `.png` (plots).
    #[arg(long, requires = "snapshot", value_name = "FILE")]
    out: Option<PathBuf>,
    /// Wait up to this long for the instance to start, s (default: it must be running).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    wait: f64,
}

/// Runs `hil scope`.
pub fn scope(a: &ScopeArgs) -> ExitCode {
    hil_scope::run(&hil_scope::Options {
        signals: a.signals.clone(),
        instance: a.instance.clone(),
        window: a.window,
        snapshot: a.snapshot,
        out: a.out.clone(),
        wait: a.wait,
    })
}
