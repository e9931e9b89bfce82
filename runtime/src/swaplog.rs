//! The swap log: every swap and every parameter change of a run, one JSON object a line,
//! next to the trace (`<trace>.swaps.jsonl`). `hil run GRAPH --mode lockstep --swaps LOG`
//! replays them at the same cycles, so that a run with swaps and changes is as reproducible
//! as one without.

use crate::control::SwapRequest;
use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LogEntry {
    /// A swap.
    Swap(SwapEntry),
    /// A parameter change.
    Set(SetEntry),
    /// A limit that tripped ([`crate::limits`]): an outcome of the run, not replayed.
    Limit(LimitEntry),
}

/// A tripped limit as the swap log has it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitEntry {
    /// The signal, `node.port.signal`.
    pub signal: String,
    /// Its bounds, e.g. `max 300`.
    pub limit: String,
    /// The value in the trip cycle (SI units of the signal).
    pub value: f64,
    /// The trip cycle.
    pub cycle: u64,
    /// What it did: `Warn`, `Passive` or `SafeStop`.
    pub action: crate::limits::LimitAction,
}

impl From<&crate::limits::Trip> for LimitEntry {
    fn from(t: &crate::limits::Trip) -> LimitEntry {
        LimitEntry {
            signal: t.signal.clone(),
            limit: t.limit.clone(),
            value: t.value,
            cycle: t.cycle,
            action: t.action,
        }
    }
}

impl LogEntry {
    /// The cycle from which it acts (a swap: its warm-up start).
    pub fn cycle(&self) -> u64 {
        match self {
            LogEntry::Swap(s) => s.warmup_start,
            LogEntry::Set(s) => s.cycle,
            LogEntry::Limit(l) => l.cycle,
        }
    }
}

/// A parameter change as it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetEntry {
    /// Node name.
    pub node: String,
    /// Parameter name.
    pub param: String,
    /// Its index among the node's tunables.
    pub index: usize,
    /// The new value.
    pub value: f64,
    /// The first cycle with it.
    pub cycle: u64,
}

/// One swap as it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapEntry {
    /// Node name.
    pub node: String,
    /// The new spec (load file or program) as the user gave it.
    pub spec: String,
    /// The new generation.
    pub generation: u32,
    /// First cycle of the new process (its warm-up in shadow).
    pub warmup_start: u64,
    /// The cycle K from which it was active.
    pub cycle: u64,
    /// Blend length, cycles.
    pub blend: u32,
    /// The node's new entry (RON), how it was started and its parameters: what a replay
    /// needs to start the same process.
    pub config: String,
    /// How it was started.
    pub launch: crate::kind::Launch,
    /// Its numeric parameters.
    #[serde(default)]
    pub params: std::collections::BTreeMap<String, f64>,
    /// Its tunable parameters.
    #[serde(default)]
    pub tunables: Vec<crate::kind::Tunable>,
}

impl SwapEntry {
    /// The request that replays this swap.
    pub fn request(&self) -> SwapRequest {
        SwapRequest {
            node: self.node.clone(),
            config: self.config.clone(),
            launch: self.launch.clone(),
            params: self.params.clone(),
            spec: self.spec.clone(),
            warmup: self.cycle.saturating_sub(self.warmup_start),
            blend: self.blend,
            tunables: self.tunables.clone(),
        }
    }
}

/// Where the swap log of a trace goes.
pub fn path_for(trace: &Path) -> PathBuf {
    let mut s = trace.as_os_str().to_os_string();
    s.push(".swaps.jsonl");
    PathBuf::from(s)
}

/// Appends `entry` to the log at `path`.
pub fn append(path: &Path, entry: &LogEntry) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| anyhow!("cannot write the swap log {}: {e}", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(entry)?)?;
    Ok(())
}

/// Reads a swap log for a replay (its `limit` entries, outcomes of the run, are left out);
/// errors name the file and the line.
pub fn read(path: &Path) -> Result<Vec<LogEntry>, hil_config::ParamError> {
    Ok(read_numbered(path)?.into_iter().map(|(_, e)| e).collect())
}

/// Reads a swap log for a replay on `graph` and checks every entry as the supervisor
/// checks a live request ([`check_entry`]); errors name the file and the entry's line.
pub fn read_for(
    path: &Path,
    graph: &crate::graph::Graph,
    registry: &crate::kind::Registry,
) -> Result<Vec<LogEntry>, hil_config::ParamError> {
    let entries = read_numbered(path)?;
    for (line, e) in &entries {
        if let Err(why) = check_entry(e, graph, registry) {
            return Err(hil_config::ParamError::new(
                path,
                *line,
                1,
                format!(
                    "this entry cannot be replayed on {}: {why}",
                    graph.file.display()
                ),
            ));
        }
    }
    Ok(entries.into_iter().map(|(_, e)| e).collect())
}

/// Checks a logged swap or parameter change against `graph` as `hil swap` and `hil set`
/// are checked while a run goes ([`crate::swap::check_swap`], [`crate::swap::check_set`]):
/// a swap's node computes and its entry passes its kind's check with the node's ports; a
/// change names a tunable of the node, at the index the log gives, with a valid value.
/// Why not, in one sentence.
pub fn check_entry(
    e: &LogEntry,
    graph: &crate::graph::Graph,
    registry: &crate::kind::Registry,
) -> Result<(), String> {
    match e {
        LogEntry::Swap(s) => crate::swap::check_swap(
            registry,
            graph,
            &s.node,
            s.config.clone(),
            s.spec.clone(),
            0,
            s.blend,
        )
        .map(|_| ())
        .map_err(|r| r.to_string()),
        LogEntry::Set(s) => {
            let index = crate::swap::check_set(registry, graph, &s.node, &s.param, s.value)?;
            if index != s.index {
                return Err(format!(
                    "parameter `{}` of node `{}` is #{index} in this graph, the log says #{}",
                    s.param, s.node, s.index
                ));
            }
            Ok(())
        }
        LogEntry::Limit(_) => Ok(()),
    }
}

/// The entries of a swap log for a replay with their line numbers (1-based).
fn read_numbered(path: &Path) -> Result<Vec<(usize, LogEntry)>, hil_config::ParamError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        hil_config::ParamError::new(path, 1, 1, format!("cannot read the swap log ({e}); give the `.swaps.jsonl` file a run wrote next to its trace"))
    })?;
    let mut out: Vec<(usize, LogEntry)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let e: LogEntry = serde_json::from_str(line).map_err(|e| {
            hil_config::ParamError::new(
                path,
                n + 1,
                e.column().max(1),
                format!("not a swap log entry ({e}); each line is a JSON object a run wrote"),
            )
        })?;
        if matches!(e, LogEntry::Limit(_)) {
            continue;
        }
        if let Some((_, prev)) = out.last()
            && e.cycle() < prev.cycle()
        {
            return Err(hil_config::ParamError::new(
                path,
                n + 1,
                1,
                format!(
                    "log entries must be in order of their cycles: this one acts at cycle {} before the previous one at {}",
                    e.cycle(),
                    prev.cycle()
                ),
            ));
        }
        out.push((n + 1, e));
    }
    Ok(out)
}
