//! `--mode lockstep`: every candidate its own deterministic run of the graph with the node's
//! load replaced, in the in-process executor (the trace byte-identical to `hil run --mode
//! lockstep`'s), several at once on std threads.

use crate::report::{Row, Status, Summary, score};
use crate::shard::Shard;
use crate::spec::{Campaign, Candidate, Load};
use hil_runtime::graph::{Graph, Mode, Overrides};
use hil_runtime::kind::{Registry, SwapWith, check_entry};
use hil_tools::trace::Trace;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The load file a candidate runs with: its own file, or for a sweep's value a file
/// written into `out/loads/` (absolute).
pub fn load_file(cand: &Candidate, out: &Path) -> Result<PathBuf, String> {
    match &cand.load {
        Load::File(p) => Ok(p.clone()),
        Load::Swept { base, spec } => {
            let mut spec = spec.clone()?;
            spec.rebase(base.parent().unwrap_or(Path::new(".")));
            let dir = out.join("loads");
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let path = dir.join(format!("{}.ron", cand.file_stem()));
            let text = ron::ser::to_string_pretty(&spec, ron::ser::PrettyConfig::default())
                .map_err(|e| e.to_string())?;
            let text = format!(
                "// Candidate `{}` of a campaign: {} with one parameter changed.\n{text}\n",
                cand.name,
                base.display()
            );
            std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
            Ok(std::path::absolute(&path).unwrap_or(path))
        }
    }
}

/// `graph` with node `node`'s load replaced by `spec`, checked by the node's kind exactly
/// as `hil check` and `hil swap` would; the error (one sentence) refuses the candidate.
pub fn with_load(
    graph: &Graph,
    node: &str,
    spec: &Path,
    registry: &Registry,
) -> Result<Graph, String> {
    let mut g = graph.clone();
    let info = g
        .nodes
        .iter_mut()
        .find(|n| n.name == node)
        .ok_or_else(|| format!("the graph has no node `{node}`"))?;
    let kind = registry
        .get(&info.kind)
        .ok_or_else(|| format!("node `{node}` has the unknown kind `{}`", info.kind))?;
    let with = SwapWith {
        spec: Some(spec.to_path_buf()),
        law: None,
        exec: None,
    };
    let entry = kind.swap(&info.config, &with)?;
    let what = PathBuf::from(format!("<campaign candidate {}>", spec.display()));
    let (declared, _) = check_entry(registry, node, &entry, &graph.dir, graph.period(), &what)
        .map_err(|e| e.message)?;
    info.config = entry;
    info.params = declared.params;
    info.launch = declared.launch;
    info.tunables = declared.tunables;
    Ok(g)
}

/// What a lockstep campaign needs beyond the campaign.
pub struct Options<'a> {
    /// The campaign's folder (traces, generated loads, report).
    pub out: PathBuf,
    /// Candidates run at once.
    pub jobs: usize,
    /// Which candidates this run takes.
    pub shard: Shard,
    /// Score each named candidate on these cycles `[start, end)` (running it from cycle 0
    /// to `end`) instead of `[0, segment)`: the windows a realtime campaign scored.
    pub windows: BTreeMap<String, [u64; 2]>,
    /// The kinds the graph's nodes are built with.
    pub registry: &'a Registry,
    /// Set to a signal number to stop.
    pub stop: &'a AtomicUsize,
    /// Called after each candidate with (done, total).
    pub progress: &'a (dyn Fn(usize, usize) + Sync),
}

/// Runs the shard's candidates of `c` and gives the (unranked) summary.
pub fn run(c: &Campaign, o: &Options) -> Summary {
    let mut summary = Summary::of(c, "lockstep", o.shard.label());
    let mine: Vec<&Candidate> = c
        .candidates
        .iter()
        .filter(|k| o.shard.takes(k.index))
        .collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let rows: Mutex<Vec<Row>> = Mutex::new(Vec::new());
    let jobs = o.jobs.clamp(1, mine.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(cand) = mine.get(i) else { break };
                    let row = one(c, cand, o, &summary);
                    rows.lock().expect("no panics while held").push(row);
                    let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                    (o.progress)(d, mine.len());
                }
            });
        }
    });
    summary.rows = rows.into_inner().expect("threads joined");
    summary.rows.sort_by_key(|r| r.index);
    summary
}

/// Runs and scores one candidate.
fn one(c: &Campaign, cand: &Candidate, o: &Options, summary: &Summary) -> Row {
    let spec = match load_file(cand, &o.out) {
        Ok(p) => p,
        Err(why) => {
            let base = match &cand.load {
                Load::Swept { base, .. } | Load::File(base) => base.display().to_string(),
            };
            return Row::without_run(cand.index, &cand.name, &base, Status::Refused, why);
        }
    };
    let spec_text = spec.display().to_string();
    if o.stop.load(Ordering::Relaxed) != 0 {
        return Row::without_run(
            cand.index,
            &cand.name,
            &spec_text,
            Status::Failed,
            "interrupted before it ran".into(),
        );
    }
    let rate = c.graph.spec.rate_hz;
    let window = o
        .windows
        .get(&cand.name)
        .copied()
        .unwrap_or([0, (c.segment * rate).round().max(1.0) as u64]);
    let overrides = Overrides {
        mode: Some(Mode::Lockstep),
        cycles: Some(window[1].max(1)),
        ..Overrides::default()
    };
    let base = match c.graph.clone().with_overrides(&overrides, o.registry) {
        Ok(g) => g,
        Err(e) => {
            return Row::without_run(
                cand.index,
                &cand.name,
                &spec_text,
                Status::Failed,
                e.to_string(),
            );
        }
    };
    let graph = match with_load(&base, &c.node, &spec, o.registry) {
        Ok(g) => g,
        Err(why) => {
            return Row::without_run(cand.index, &cand.name, &spec_text, Status::Refused, why);
        }
    };
    let file = format!("{}.csv", cand.file_stem());
    let trace_path = o.out.join(&file);
    let instance = format!("campaign-{}", std::process::id());
    if let Err(e) =
        hil_runtime::inprocess::run(&graph, o.registry, &instance, Some(&trace_path), o.stop)
    {
        return Row::without_run(
            cand.index,
            &cand.name,
            &spec_text,
            Status::Failed,
            format!("{e:#}"),
        );
    }
    if o.stop.load(Ordering::Relaxed) != 0 {
        return Row::without_run(
            cand.index,
            &cand.name,
            &spec_text,
            Status::Failed,
            "interrupted while it ran".into(),
        );
    }
    let trace = match Trace::read(&trace_path) {
        Ok(t) => t,
        Err(e) => {
            return Row::without_run(
                cand.index,
                &cand.name,
                &spec_text,
                Status::Failed,
                e.to_string(),
            );
        }
    };
    scored_row(
        cand,
        &spec_text,
        summary,
        &trace,
        window,
        graph.period(),
        file,
    )
}

/// The row of a candidate whose trace was recorded.
pub fn scored_row(
    cand: &Candidate,
    spec: &str,
    summary: &Summary,
    trace: &Trace,
    window: [u64; 2],
    dt: f64,
    file: String,
) -> Row {
    let s = score(summary, trace, window, dt);
    Row {
        index: cand.index,
        name: cand.name.clone(),
        spec: spec.into(),
        status: if s.failure.is_some() {
            Status::Failed
        } else {
            Status::Ok
        },
        reason: s.failure.or(s.note),
        criteria: s.criteria,
        constraints: s.checks,
        pass: s.pass,
        rank: None,
        trace: Some(file),
        window: Some(window),
        disturbed: s.disturbed,
    }
}
