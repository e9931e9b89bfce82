//! The file a recorder writes its rows to, in the format its path names: CSV (with the
//! sidecar `<trace>.meta.json`), or ASAM MDF 4 when the path ends with `.mf4`. Shared by
//! the `Recorder` process ([`crate::recorder`]) and the in-process executor
//! ([`crate::inprocess`]), so both write the same files.
//!
//! An MDF 4 trace holds the same columns and values as the CSV one: each row formatted by
//! [`TraceLayout::row`] is parsed back into f64 (the CSV text reads back to the same bits),
//! one record per cycle, `t` the master channel, every channel with its SI unit and
//! meaning, the graph as run and the run's facts in the file comment, rewritten with the
//! run summary when the trace is finished. An `.mf4` trace has no sidecar: its channels
//! carry their units.

use crate::clock::now_ns;
use crate::graph::Graph;
use crate::trace::TraceLayout;
use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The sidecar of a trace: `<trace>.meta.json`, the units and meaning of its columns.
pub fn meta_path(trace: &std::path::Path) -> std::path::PathBuf {
    let mut s = trace.as_os_str().to_os_string();
    s.push(".meta.json");
    std::path::PathBuf::from(s)
}

/// Whether `path` names an MDF 4 trace (`.mf4`, any case) rather than CSV.
pub fn is_mdf_path(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mf4"))
}

/// Wall-clock interval between flushes of an MDF trace: what a killed run can lose, ns.
const MDF_FLUSH_NS: u64 = 500_000_000;

/// Where the rows go.
enum Sink {
    /// The rows, and the sidecar's path and text (rewritten with the counts at the end).
    Csv(BufWriter<File>, PathBuf, String),
    Mdf {
        writer: hil_mdf4::Writer<BufWriter<File>>,
        values: Vec<f64>,
        comment: hil_mdf4::Comment,
        flushed: u64,
    },
}

/// A trace being written.
pub struct TraceFile {
    path: PathBuf,
    sink: Sink,
}

impl TraceFile {
    /// Creates the trace at `path` (and its folder) for the rows of `layout`, recorded by
    /// the node `recorder` of `graph` in `instance`: the CSV header and sidecar, or the MDF
    /// blocks before the records.
    pub fn create(
        path: &Path,
        layout: &TraceLayout,
        graph: &Graph,
        instance: &str,
        recorder: &str,
    ) -> Result<TraceFile> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let file =
            File::create(path).with_context(|| format!("creating trace {}", path.display()))?;
        let sink = if is_mdf_path(path) {
            mdf(file, layout, graph, instance, recorder)
                .with_context(|| format!("writing trace {}", path.display()))?
        } else {
            let mut out = BufWriter::with_capacity(1 << 16, file);
            writeln!(out, "{}", layout.header_line())
                .with_context(|| format!("writing trace {}", path.display()))?;
            let meta = meta_path(path);
            let text = layout.meta(graph, instance);
            std::fs::write(&meta, &text).with_context(|| format!("writing {}", meta.display()))?;
            Sink::Csv(out, meta, text)
        };
        Ok(TraceFile {
            path: path.to_path_buf(),
            sink,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the row `line` (formatted by [`TraceLayout::row`]); an error names the file.
    pub fn row(&mut self, line: &str) -> Result<()> {
        let result = self.write_row(line);
        result.with_context(|| format!("writing trace {}", self.path.display()))
    }

    /// Flushes the rows written so far to the file; an error names the file.
    pub fn flush(&mut self) -> Result<()> {
        match &mut self.sink {
            Sink::Csv(out, ..) => out.flush().map_err(anyhow::Error::from),
            Sink::Mdf { writer, .. } => writer.flush().map_err(anyhow::Error::from),
        }
        .with_context(|| format!("writing trace {}", self.path.display()))
    }

    fn write_row(&mut self, line: &str) -> Result<()> {
        match &mut self.sink {
            Sink::Csv(out, ..) => writeln!(out, "{line}")?,
            Sink::Mdf {
                writer,
                values,
                flushed,
                ..
            } => {
                values.clear();
                for cell in line.split(',') {
                    values.push(cell.parse().expect("the recorder writes numbers"));
                }
                writer.push(values)?;
                let now = now_ns();
                if now.saturating_sub(*flushed) > MDF_FLUSH_NS {
                    writer.flush()?;
                    *flushed = now;
                }
            }
        }
        Ok(())
    }

    /// Ends the trace after `rows` rows, `lost_rows` of them lost (`flags.lost` = 1) and
    /// `lost_samples` port samples missing in them: CSV flushed and these counts added to
    /// its sidecar; MDF finalized with this run summary in its comment.
    pub fn finish(self, rows: u64, lost_rows: u64, lost_samples: u64) -> Result<()> {
        let path = self.path;
        match self.sink {
            Sink::Csv(mut out, meta, text) => out.flush().and_then(|()| {
                let mut v: serde_json::Value = serde_json::from_str(&text).expect("meta is JSON");
                v["rows"] = rows.into();
                v["lost_rows"] = lost_rows.into();
                v["lost_samples"] = lost_samples.into();
                std::fs::write(&meta, serde_json::to_string_pretty(&v).expect("JSON"))
            }),
            Sink::Mdf {
                writer,
                mut comment,
                ..
            } => {
                comment.set("status", "finished");
                comment.set("rows", rows.to_string());
                comment.set("lost_rows", lost_rows.to_string());
                comment.set("lost_samples", lost_samples.to_string());
                writer.finish(Some(&comment)).map(drop)
            }
        }
        .with_context(|| format!("finishing trace {}", path.display()))
    }
}

/// The MDF 4 writer for `layout` on `file`: every column an f64 channel with its unit and
/// meaning, `t` the master, the graph as run and the run's facts in the file comment.
fn mdf(
    file: File,
    layout: &TraceLayout,
    graph: &Graph,
    instance: &str,
    recorder: &str,
) -> Result<Sink> {
    let meta: serde_json::Value =
        serde_json::from_str(&layout.meta(graph, instance)).expect("meta is JSON");
    let channels = layout
        .header
        .iter()
        .zip(&layout.units)
        .enumerate()
        .map(|(i, (n, u))| hil_mdf4::Channel {
            name: n.clone(),
            unit: u.clone(),
            comment: meta["columns"][i]["what"]
                .as_str()
                .unwrap_or_default()
                .to_string(),
        })
        .collect();
    let spec = ron::ser::to_string_pretty(&graph.spec, ron::ser::PrettyConfig::default())
        .unwrap_or_else(|e| format!("(the graph could not be written: {e})"));
    let file_name = hil_config::path::clean(&graph.file);
    let mut comment = hil_mdf4::Comment {
        text: format!(
            "hil run of {}\n\nThe graph as run (after command-line overrides):\n{spec}",
            file_name.display()
        ),
        properties: Vec::new(),
    };
    comment.set("format", "hil trace 1");
    comment.set("graph", file_name.display().to_string());
    comment.set("instance", instance);
    comment.set("recorder", recorder);
    comment.set("rate_hz", graph.spec.rate_hz.to_string());
    comment.set("period_s", graph.period().to_string());
    comment.set("mode", format!("{:?}", graph.spec.mode).to_lowercase());
    comment.set("status", "recording");
    let start_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mdf_layout = hil_mdf4::Layout {
        channels,
        master: layout
            .header
            .iter()
            .position(|h| h == "t")
            .expect("every trace has `t`"),
        group: "cycles".into(),
        group_comment: "one record per cycle k of the run: t = k·T".into(),
        comment: comment.clone(),
        tool: hil_mdf4::Tool {
            id: "hil".into(),
            vendor: "hil project".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            action: format!("recorded by `hil run` (recorder `{recorder}`)"),
        },
        start_ns,
    };
    let writer = hil_mdf4::Writer::new(BufWriter::with_capacity(1 << 16, file), &mdf_layout)?;
    Ok(Sink::Mdf {
        writer,
        values: Vec::with_capacity(layout.header.len()),
        comment,
        flushed: now_ns(),
    })
}

/// The extensions a trace may have: `.csv` and `.mf4` (any case).
pub fn known_extension(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("csv") || e.eq_ignore_ascii_case("mf4"))
}

/// The string literals of a RON (or any) text: the candidates for file names in it.
fn strings(src: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut chars = src.chars();
    while let Some(c) = chars.next() {
        if c != '"' {
            continue;
        }
        let mut s = String::new();
        while let Some(c) = chars.next() {
            match c {
                '\\' => {
                    if let Some(n) = chars.next() {
                        s.push(n);
                    }
                }
                '"' => break,
                c => s.push(c),
            }
        }
        if !s.is_empty() && s.len() < 4096 {
            out.push(s);
        }
    }
    out
}

/// The canonical form of `path`, also for a file that does not exist yet (its folder's
/// canonical form and its name); `None` when neither exists.
fn canonical(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let name = path.file_name()?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    dir.canonicalize().ok().map(|d| d.join(name))
}

/// Every file `graph` reads, canonical: the graph file and each existing file that a
/// string in a node's entry names (relative to the graph's folder), and so on in those
/// files (rig, load and parameter files naming others, relative to their own folder), at
/// most four levels and 256 files deep. A recorder's `path` is an output, not an input.
pub fn input_files(graph: &Graph) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = Vec::new();
    let mut queue: Vec<(PathBuf, usize)> = Vec::new();
    let add = |queue: &mut Vec<(PathBuf, usize)>, text: &str, dir: &Path, depth: usize| {
        for s in strings(text) {
            for base in [dir, graph.dir.as_path()] {
                let p = hil_config::resolve(base, Path::new(&s));
                if p.is_file()
                    && let Some(c) = canonical(&p)
                {
                    queue.push((c, depth));
                }
            }
        }
    };
    for (name, entry) in &graph.spec.nodes {
        if graph.node(name).is_none_or(|n| !n.is_recorder()) {
            add(&mut queue, &entry.text, &graph.dir, 1);
        }
    }
    if let Some(g) = canonical(&graph.file) {
        found.push(g);
    }
    while let Some((file, depth)) = queue.pop() {
        if found.contains(&file) || found.len() >= 256 {
            continue;
        }
        found.push(file.clone());
        let small = std::fs::metadata(&file).is_ok_and(|m| m.is_file() && m.len() < 1 << 20);
        if depth >= 4 || !small {
            continue;
        }
        let Ok(src) = std::fs::read_to_string(&file) else {
            continue;
        };
        let dir = file.parent().unwrap_or(Path::new("/")).to_path_buf();
        add(&mut queue, &src, &dir, depth + 1);
    }
    found
}

/// Checks, before anything starts, that a trace can be written at `path` (`what` names
/// where the path came from, e.g. `--trace`): it is none of the files the graph reads
/// (nor is its CSV sidecar), it ends with `.csv` or `.mf4`, and it can be created (its
/// folder made, the file opened for writing, not a folder). The error is one sentence.
pub fn check_path(path: &Path, graph: &Graph, what: &str) -> std::result::Result<(), String> {
    let shown = path.display();
    let inputs = input_files(graph);
    let graph_file = canonical(&graph.file);
    let mut written = vec![path.to_path_buf()];
    if !is_mdf_path(path) {
        written.push(meta_path(path));
    }
    for w in &written {
        if let Some(c) = canonical(w)
            && inputs.contains(&c)
        {
            let which = if Some(&c) == graph_file.as_ref() {
                "the graph file itself".to_string()
            } else {
                format!("{}, a file the graph reads", c.display())
            };
            return Err(format!(
                "{what} {shown} would overwrite {which}; a trace never replaces an input: give another path"
            ));
        }
    }
    if path.is_dir() {
        return Err(format!(
            "{what} {shown} is a folder: give a file name ending with `.csv` or `.mf4`"
        ));
    }
    if !known_extension(path) {
        return Err(format!(
            "{what} {shown} has an unknown extension: a trace is `.csv` (CSV) or `.mf4` (ASAM MDF 4)"
        ));
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        return Err(format!(
            "{what} {shown} cannot be created: its folder {} cannot be made ({e})",
            dir.display()
        ));
    }
    let opened = if path.exists() {
        // Opened for appending and written nothing: the check changes nothing, and a file
        // that takes no data (`/proc/version`, even for root) fails here.
        std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .and_then(|mut f| f.write(&[]).map(drop))
    } else {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map(drop)
            .and_then(|()| std::fs::remove_file(path))
    };
    opened.map_err(|e| format!("{what} {shown} cannot be written ({e})"))
}
