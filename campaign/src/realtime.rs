//! `--mode realtime`: one `hil run` of the graph on the wall clock (a child process with an
//! instance of its own), the node hot-swapped to each candidate in turn with the swap
//! protocol (shadow warm-up, switch at an announced cycle K), each candidate scored on the
//! cycles `[K + settle, K + settle + segment)` of the run's trace. A refused swap or a limit
//! trip is that candidate's result; the campaign goes on. The run is stopped at the end.

use crate::lockstep::{load_file, scored_row};
use crate::report::{Row, Status, Summary};
use crate::shard::Shard;
use crate::spec::{Campaign, Candidate, Load};
use hil_runtime::control::{self, Request};
use hil_runtime::kind::{Registry, SwapWith};
use hil_runtime::swap::{Refused, prepare, running_graph};
use hil_tools::trace::Trace;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// What a realtime campaign needs beyond the campaign.
pub struct Options<'a> {
    /// The campaign's folder.
    pub out: PathBuf,
    /// The `hil` binary that runs the graph.
    pub exe: PathBuf,
    /// Which candidates this run takes.
    pub shard: Shard,
    /// The kinds (to check each swap as `hil swap` does).
    pub registry: &'a Registry,
    /// Cycles each new load must meet its deadlines in shadow before it takes over.
    pub warmup: u64,
    /// Attempts per swap refused for deadline misses in its warm-up (≥ 1).
    pub swap_attempts: u32,
    /// Set to a signal number to stop.
    pub stop: &'a AtomicUsize,
    /// Called after each candidate with (done, total).
    pub progress: &'a (dyn Fn(usize, usize) + Sync),
}

/// The run's trace in the campaign folder.
pub const TRACE: &str = "realtime.csv";

/// Stops the child run however this function is left.
struct Run {
    instance: String,
    child: Child,
}

impl Drop for Run {
    fn drop(&mut self) {
        if hil_runtime::instance::is_running(&self.instance) {
            let _ = control::request(&self.instance, &Request::Stop);
        }
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() > until => {
                    // Bounded: SIGTERM makes the supervisor end the run in the safe state.
                    term(self.child.id());
                    let _ = self.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

/// Sends SIGTERM to the child run (its own process, by its id).
fn term(pid: u32) {
    // SAFETY: kill(2) with the pid of our own child process and a valid signal.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

fn status(instance: &str) -> Option<control::Status> {
    control::request(instance, &Request::Status)
        .ok()
        .and_then(|r| r.status)
}

/// Waits until the run's cycle reaches `cycle`; `Err` when the run ended or stalled.
fn wait_cycle(run: &mut Run, cycle: u64, rate: f64, stop: &AtomicUsize) -> Result<(), String> {
    let mut last = (0u64, Instant::now());
    loop {
        if stop.load(Ordering::Relaxed) != 0 {
            return Err("interrupted".into());
        }
        if let Ok(Some(e)) = run.child.try_wait() {
            return Err(format!("the run ended ({e}) before cycle {cycle}"));
        }
        if let Some(s) = status(&run.instance) {
            if s.cycle >= cycle {
                return Ok(());
            }
            if s.cycle != last.0 {
                last = (s.cycle, Instant::now());
            }
        }
        // Bounded: a run whose cycles stop advancing for 30 s is a failure.
        if last.1.elapsed() > Duration::from_secs(30) {
            return Err(format!("the run's cycles stalled at {}", last.0));
        }
        let left = cycle.saturating_sub(last.0) as f64 / rate;
        std::thread::sleep(Duration::from_secs_f64(left.clamp(0.005, 0.1)));
    }
}

/// The load file a LoadModel entry names (absolute against `dir`).
fn current_load(config: &str, dir: &Path) -> Option<PathBuf> {
    // The entry is `LoadModel(rig: "..", load: "..", ..)`; read `load`.
    let at = config.find("load:")?;
    let rest = config[at + 5..].trim_start().strip_prefix('"')?;
    let end = rest.find('"')?;
    Some(hil_config::resolve(dir, Path::new(&rest[..end])))
}

/// Runs the shard's candidates of `c` on the rig; `Err` (one sentence) when the run
/// cannot start (exit 1).
pub fn run(c: &Campaign, o: &Options) -> Result<Summary, String> {
    let mut summary = Summary::of(c, "realtime", o.shard.label());
    let mine: Vec<&Candidate> = c
        .candidates
        .iter()
        .filter(|k| o.shard.takes(k.index))
        .collect();
    let rate = c.graph.spec.rate_hz;
    let settle = (c.settle * rate).round() as u64;
    let segment = (c.segment * rate).round().max(1.0) as u64;
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let trace_path = o.out.join(TRACE);
    let instance = format!("campaign-{}", std::process::id());
    // Long enough for every candidate with generous room for the swaps; stopped at the end.
    let duration = mine.len() as f64 * (c.settle + c.segment + 10.0) + 30.0;
    let log = std::fs::File::create(o.out.join("realtime.log")).map_err(|e| e.to_string())?;
    let child = Command::new(&o.exe)
        .arg("run")
        .arg(&c.graph_file)
        .args(["--mode", "realtime", "--instance", &instance, "--duration"])
        .arg(format!("{duration}"))
        .arg("--trace")
        .arg(&trace_path)
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| e.to_string())?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", o.exe.display()))?;
    eprintln!(
        "realtime run: instance {instance}, trace {}",
        trace_path.display()
    );
    let mut run = Run { instance, child };
    // Up: every node active.
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(Some(e)) = run.child.try_wait() {
            return Err(format!(
                "the run ended ({e}) before it came up; see {}",
                o.out.join("realtime.log").display()
            ));
        }
        if let Some(s) = status(&run.instance)
            && s.nodes.iter().all(|n| n.state == "active")
        {
            break;
        }
        if Instant::now() > until {
            return Err("the run did not come up within 60 s".into());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let graph = running_graph(&run.instance).map_err(|e| e.to_string())?;
    let info = graph
        .node(&c.node)
        .ok_or_else(|| format!("the running graph has no node `{}`", c.node))?;
    let mut loaded =
        current_load(&info.config, &graph.dir).and_then(|p| std::fs::canonicalize(p).ok());
    let mut pending: Vec<(&Candidate, String, [u64; 2])> = Vec::new();
    let mut rows: Vec<Row> = Vec::new();
    for (done, cand) in mine.iter().enumerate() {
        let spec = match load_file(cand, &o.out) {
            Ok(p) => p,
            Err(why) => {
                let base = match &cand.load {
                    Load::Swept { base, .. } | Load::File(base) => base.display().to_string(),
                };
                rows.push(Row::without_run(
                    cand.index,
                    &cand.name,
                    &base,
                    Status::Refused,
                    why,
                ));
                (o.progress)(done + 1, mine.len());
                continue;
            }
        };
        let spec_text = spec.display().to_string();
        let canon = std::fs::canonicalize(&spec).ok();
        let k = if done == 0 && canon.is_some() && canon == loaded {
            // The graph runs this load from cycle 0.
            0
        } else {
            let with = SwapWith {
                spec: Some(spec.clone()),
                law: None,
                exec: None,
            };
            let req = match prepare(o.registry, &graph, &c.node, with, o.warmup, 0) {
                Ok(r) => r,
                Err(Refused::Input(m)) => {
                    rows.push(Row::without_run(
                        cand.index,
                        &cand.name,
                        &spec_text,
                        Status::Refused,
                        m,
                    ));
                    (o.progress)(done + 1, mine.len());
                    continue;
                }
                Err(Refused::Run(m)) => return Err(m),
            };
            // A new process that misses deadlines in its warm-up is a matter of the
            // machine's load, not of the candidate: try again, a bounded number of times.
            let mut attempt = 1;
            let reply = loop {
                match control::request(&run.instance, &Request::Swap(req.clone())) {
                    Ok(r)
                        if !r.ok
                            && attempt < o.swap_attempts
                            && r.error.as_deref().is_some_and(|e| e.contains("warm-up")) =>
                    {
                        attempt += 1;
                    }
                    other => break other,
                }
            };
            match reply {
                Ok(r) if r.ok && r.swap.is_some() => {
                    loaded = canon;
                    r.swap.map(|d| d.cycle).unwrap_or(0)
                }
                Ok(r) => {
                    rows.push(Row::without_run(
                        cand.index,
                        &cand.name,
                        &spec_text,
                        Status::Refused,
                        format!(
                            "the swap was refused ({attempt} attempts): {}",
                            r.error.unwrap_or_else(|| "no reason given".into())
                        ),
                    ));
                    (o.progress)(done + 1, mine.len());
                    continue;
                }
                Err(e) => return Err(format!("{e:#}")),
            }
        };
        let window = [k + settle, k + settle + segment];
        if let Err(why) = wait_cycle(&mut run, window[1], rate, o.stop) {
            rows.push(Row::without_run(
                cand.index,
                &cand.name,
                &spec_text,
                Status::Failed,
                why,
            ));
            (o.progress)(done + 1, mine.len());
            break;
        }
        pending.push((cand, spec_text, window));
        (o.progress)(done + 1, mine.len());
    }
    drop(run);
    let trace = Trace::read(&trace_path).map_err(|e| e.to_string())?;
    for (cand, spec, window) in pending {
        rows.push(scored_row(
            cand,
            &spec,
            &summary,
            &trace,
            window,
            c.graph.period(),
            TRACE.into(),
        ));
    }
    for cand in &mine {
        if !rows.iter().any(|r| r.index == cand.index) {
            rows.push(Row::without_run(
                cand.index,
                &cand.name,
                "",
                Status::Failed,
                "not run: the run ended before its turn".into(),
            ));
        }
    }
    rows.sort_by_key(|r| r.index);
    summary.rows = rows;
    Ok(summary)
}
