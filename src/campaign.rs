//! `hil campaign`: runs a campaign file's candidates (lockstep or on the rig), prints the
//! ranking and writes the report; `hil campaign merge` joins the shards' summaries. Thin:
//! the work is in the `hil-campaign` crate.

use crate::{bad, failed};
use hil_campaign::{Campaign, Shard, Summary, lockstep, realtime, shard};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

/// `hil campaign`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct CampaignArgs {
    #[command(subcommand)]
    merge: Option<Sub>,
    /// Campaign file (RON, see docs/campaign.md).
    campaign: Option<PathBuf>,
    /// `lockstep`: one deterministic run per candidate, in parallel; `realtime`: one run on
    /// the wall clock, the node hot-swapped to each candidate in turn.
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    mode: String,
    /// Run only the candidates k with k mod N = I (I from 0 to N-1) and write a partial
    /// summary (`hil campaign merge` joins them).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// The report's folder (default `out/campaign/NAME`, a shard's
    /// `out/campaign/NAME/shard-I-of-N`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Lockstep candidates run at once (default: the number of CPUs).
    #[arg(long)]
    jobs: Option<usize>,
    /// Lockstep: score each candidate on the cycles the campaign summary in this folder (a
    /// realtime one) scored it, running it from cycle 0 to the window's end.
    #[arg(long, value_name = "DIR")]
    windows_of: Option<PathBuf>,
    /// Realtime: cycles each new load warms up in shadow before the switch.
    #[arg(long, default_value_t = 50)]
    warmup: u64,
    /// Realtime: attempts per swap that is refused because the new process missed
    /// deadlines in its warm-up (a loaded machine); other refusals are not retried.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=20))]
    swap_attempts: u32,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// Join the partial summaries of `hil campaign --shard` into one report (ranks
    /// recomputed).
    Merge {
        /// The shards' folders (each with its summary.json).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The merged report's folder (default `out/campaign/NAME`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Runs `hil campaign`.
pub fn run(a: CampaignArgs) -> ExitCode {
    if let Some(Sub::Merge { dirs, out }) = a.merge {
        return merge(&dirs, out);
    }
    let Some(file) = a.campaign else {
        return bad(
            "give a campaign file (`hil campaign campaigns/quickstart.ron`) or `merge DIR...`",
        );
    };
    let shard = match a.shard.as_deref().map(Shard::parse).transpose() {
        Ok(s) => s.unwrap_or(Shard::ALL),
        Err(m) => return bad(m),
    };
    if a.jobs == Some(0) {
        return bad("--jobs must be at least 1");
    }
    let registry = crate::kinds();
    let campaign = match Campaign::load(&file, &registry) {
        Ok(c) => c,
        Err(e) => return bad(e),
    };
    let out = a.out.unwrap_or_else(|| {
        let base = Path::new("out").join("campaign").join(&campaign.name);
        match shard.label() {
            Some(_) => base.join(format!("shard-{}-of-{}", shard.index, shard.count)),
            None => base,
        }
    });
    let out = std::path::absolute(&out).unwrap_or(out);
    if let Err(e) = std::fs::create_dir_all(&out) {
        return failed(format!("cannot create {}: {e}", out.display()));
    }
    let mut windows = std::collections::BTreeMap::new();
    if let Some(dir) = &a.windows_of {
        if a.mode != "lockstep" {
            return bad(
                "--windows-of scores lockstep runs on a realtime campaign's windows; drop `--mode realtime`",
            );
        }
        let s = match read_summary(dir) {
            Ok(s) => s,
            Err(m) => return bad(m),
        };
        for r in s.rows {
            if let Some(w) = r.window {
                windows.insert(r.name, w);
            }
        }
    }
    let stop = match hil_runtime::supervisor::signal_flag() {
        Ok(s) => s,
        Err(e) => return failed(format!("{e:#}")),
    };
    let total = campaign
        .candidates
        .iter()
        .filter(|c| shard.takes(c.index))
        .count();
    let bar = hil_runtime::progress::Progress::new(Some(total as u64), "candidates");
    let progress = |done: usize, _total: usize| bar.set(done as u64);
    let summary = if a.mode == "realtime" {
        let exe = match std::env::current_exe() {
            Ok(e) => e,
            Err(e) => return failed(format!("cannot find the hil binary: {e}")),
        };
        match realtime::run(
            &campaign,
            &realtime::Options {
                out: out.clone(),
                exe,
                shard,
                registry: &registry,
                warmup: a.warmup,
                swap_attempts: a.swap_attempts,
                stop: &stop,
                progress: &progress,
            },
        ) {
            Ok(s) => s,
            Err(m) => return failed(m),
        }
    } else {
        let jobs = a.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        });
        lockstep::run(
            &campaign,
            &lockstep::Options {
                out: out.clone(),
                jobs,
                shard,
                windows,
                registry: &registry,
                stop: &stop,
                progress: &progress,
            },
        )
    };
    drop(bar);
    finish(summary, &out, stop.load(Ordering::Relaxed))
}

fn read_summary(dir: &Path) -> Result<Summary, String> {
    let f = dir.join("summary.json");
    let text = std::fs::read_to_string(&f).map_err(|e| {
        format!(
            "{}: cannot read ({e}); give a campaign's folder",
            f.display()
        )
    })?;
    serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a campaign summary ({e})", f.display()))
}

/// Ranks, writes the report, prints the table; the exit code: 0 when a candidate was
/// scored, 1 when every one failed or was refused, 128 + the signal when interrupted.
fn finish(mut summary: Summary, out: &Path, signal: usize) -> ExitCode {
    summary.rank();
    if let Err(e) = summary.write(out) {
        return failed(format!(
            "cannot write the report into {}: {e:#}",
            out.display()
        ));
    }
    print!("{}", summary.table());
    println!("report: {}", out.join("report.html").display());
    if signal != 0 {
        return ExitCode::from(128 + signal as u8);
    }
    if summary.all_failed() {
        eprintln!("error: no candidate could be scored (see the reasons above)");
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}

fn merge(dirs: &[PathBuf], out: Option<PathBuf>) -> ExitCode {
    let summary = match shard::merge(dirs) {
        Ok(s) => s,
        Err(m) => return bad(m),
    };
    let out = out.unwrap_or_else(|| Path::new("out").join("campaign").join(&summary.campaign));
    let out = std::path::absolute(&out).unwrap_or(out);
    finish(summary, &out, 0)
}
