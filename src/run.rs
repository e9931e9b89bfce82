//! `hil run`: checks a graph with the command line's overrides, runs it, prints the summary.

use crate::bad;
use crate::load;
use hil_runtime::graph::{Deadline, Mode, Overrides};
use hil_runtime::supervisor::{RunOptions, run as supervise};
use std::path::PathBuf;
use std::process::ExitCode;

/// `hil run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Graph file (RON).
    graph: PathBuf,
    /// Override the graph's pacing: realtime (the supervisor's tick), driver-clocked (each
    /// driver's own timer; the supervisor announces and watches), or lockstep.
    #[arg(long, value_parser = ["realtime", "driver-clocked", "lockstep"])]
    mode: Option<String>,
    /// Override the graph's wait strategy: block, spin, or hybrid (50 µs of polling that
    /// yields the core, then block; the fastest lockstep on a 2-core machine).
    #[arg(long, value_parser = ["block", "spin", "hybrid"])]
    wait: Option<String>,
    /// Run this many cycles (≥ 1).
    #[arg(long, conflicts_with = "duration", allow_hyphen_values = true, value_parser = cycles)]
    cycles: Option<u64>,
    /// Run this long (s of model time).
    #[arg(long, allow_hyphen_values = true)]
    duration: Option<f64>,
    /// Override the cycle rate, Hz.
    #[arg(long, allow_hyphen_values = true)]
    rate_hz: Option<f64>,
    /// Override the deadline: `80%` of the period, or a time (`0.8ms`, `800us`, `0.0008`).
    #[arg(long, allow_hyphen_values = true)]
    deadline: Option<Deadline>,
    /// Run every process under SCHED_FIFO with this priority (1–99), where permitted.
    #[arg(long, allow_hyphen_values = true)]
    priority: Option<i32>,
    /// Lock every process's memory (mlockall) and pre-fault its stack, where permitted.
    #[arg(long)]
    lock_memory: bool,
    /// Write the trace here instead of the recorder's path (relative to this folder); a
    /// path ending in `.mf4` gives an ASAM MDF 4 file, any other CSV.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Instance name; runs with distinct names never see each other.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Write the summary as JSON here.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Replay the swaps of this log at the cycles it names (lockstep).
    #[arg(long)]
    swaps: Option<PathBuf>,
    /// Prefix every device path of hardware drivers with this folder (a fake sysfs tree).
    #[arg(long)]
    device_root: Option<PathBuf>,
    /// Lockstep only: run every node in this process (built-in kinds only; the same trace,
    /// much faster).
    #[arg(long)]
    in_process: bool,
    /// Serve the live web dashboard beside the run (`hil ui` in a process of its own).
    #[arg(long, conflicts_with = "in_process")]
    ui: bool,
}

fn cycles(s: &str) -> Result<u64, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if n >= 1 => Ok(n as u64),
        _ => Err(format!(
            "must be a whole number of cycles, at least 1, got {s}"
        )),
    }
}

/// Runs `hil run`.
pub fn run(a: RunArgs) -> ExitCode {
    if !hil_runtime::bus::valid_instance(&a.instance) {
        return bad(format!(
            "--instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
            a.instance
        ));
    }
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        return bad(format!(
            "--duration must be a positive number of seconds, got {d}"
        ));
    }
    if let Some(r) = a.rate_hz
        && !(r.is_finite() && r > 0.0 && r <= 100_000.0)
    {
        return bad(format!(
            "--rate-hz must be a rate in Hz between 0 and 100000, got {r}"
        ));
    }
    if let Some(Deadline::Fraction(f)) = a.deadline
        && f > 1.0
    {
        return bad(format!(
            "--deadline {}% is longer than the period; give at most 100%",
            f * 100.0
        ));
    }
    if let Some(p) = a.priority
        && !(1..=99).contains(&p)
    {
        return bad(format!(
            "--priority must be a SCHED_FIFO priority 1 to 99, got {p}"
        ));
    }
    let o = Overrides {
        // (clap has checked the name.)
        mode: a.mode.as_deref().and_then(Mode::by_name),
        rate_hz: a.rate_hz,
        deadline: a.deadline,
        cycles: a.cycles,
        duration: a.duration,
        priority: a.priority,
        lock_memory: a.lock_memory,
        device_root: a.device_root.clone(),
        wait: a
            .wait
            .as_deref()
            .and_then(hil_runtime::wait::WaitStrategy::by_name),
        ..Overrides::default()
    };
    let graph = match load(&a.graph, &o) {
        Ok(g) => g,
        Err(code) => return code,
    };
    // The trace is checked before any process starts: never an input, a known format,
    // a path that can be written.
    let traces: Vec<(PathBuf, &str)> = match &a.trace {
        Some(t) => vec![(t.clone(), "--trace")],
        None => graph
            .nodes
            .iter()
            .filter(|n| n.is_recorder())
            .filter_map(|n| {
                hil_runtime::kind::config_of::<hil_runtime::recorder::RecorderConfig>(n).ok()
            })
            .map(|c| (graph.path(&c.path), "the recorder's `path`"))
            .collect(),
    };
    for (t, what) in &traces {
        if let Err(e) = hil_runtime::trace_file::check_path(t, &graph, what) {
            return bad(e);
        }
    }
    if a.in_process {
        if a.swaps.is_some() {
            return bad("--in-process replays no swap log: run the graph's processes");
        }
        let stop = match hil_runtime::supervisor::signal_flag() {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: {e:#}");
                return ExitCode::from(1);
            }
        };
        return match hil_runtime::inprocess::run(
            &graph,
            &crate::kinds(),
            &a.instance,
            a.trace.as_deref(),
            &stop,
        ) {
            Ok(s) => finish(Ok(s), a.summary_json.as_deref()),
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(e.exit_code() as u8)
            }
        };
    }
    let mut opts = RunOptions::new(&a.instance);
    opts.trace = a.trace;
    opts.status = true;
    opts.kinds = Some(std::sync::Arc::new(crate::kinds()));
    if let Some(log) = &a.swaps {
        if graph.spec.mode != Mode::Lockstep {
            return bad("--swaps replays a swap log in lockstep; add `--mode lockstep`");
        }
        match hil_runtime::swaplog::read_for(log, &graph, &crate::kinds()) {
            Ok(entries) => opts.replay = entries,
            Err(e) => return bad(e.to_string()),
        }
    }
    let ui = a.ui.then(|| crate::ui::spawn(&a.instance)).flatten();
    let result = supervise(&graph, &opts);
    crate::ui::end(ui);
    finish(result, a.summary_json.as_deref())
}

/// Prints the summary (and writes its JSON), and gives the exit code of how the run ended.
fn finish(
    result: Result<hil_runtime::summary::Summary, hil_runtime::supervisor::RunFailure>,
    json: Option<&std::path::Path>,
) -> ExitCode {
    let (summary, code) = match result {
        Ok(s) => {
            // An interrupted run is not a completed one: 128 + the signal.
            let code = match s.ended.as_str() {
                "SIGINT" => ExitCode::from(130),
                "SIGTERM" => ExitCode::from(143),
                _ => ExitCode::SUCCESS,
            };
            (Some(s), code)
        }
        Err(f) => {
            eprintln!("error: {f}");
            let code = ExitCode::from(f.exit_code() as u8);
            (f.summary.map(|s| *s), code)
        }
    };
    if let Some(s) = summary {
        println!("{s}");
        if let Some(p) = json {
            let text = serde_json::to_string_pretty(&s).expect("summary serialises");
            if let Err(e) = std::fs::write(p, text) {
                eprintln!("error: cannot write {}: {e}", p.display());
                return ExitCode::from(1);
            }
        }
    }
    code
}
