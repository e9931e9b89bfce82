//! The file a recorder writes its rows to: a `hil_trace` sink in the format its path
//! names, CSV (with the sidecar `<trace>.meta.json`) or ASAM MDF 4 when the path ends with
//! `.mf4`. Shared by the `Recorder` process ([`crate::recorder`]) and the in-process
//! executor ([`crate::inprocess`]), so both write the same files. Rows are numbers from the
//! [`TraceLayout`] to the file; the formats themselves live in the `hil-trace` crate.
//!
//! Also here: the check before a run that a trace path can be written and replaces none of
//! the graph's inputs ([`check_path`]).

use crate::graph::Graph;
use crate::trace::TraceLayout;
use anyhow::{Context, Result};
use hil_trace::TraceSink;
use std::io::Write;
use std::path::{Path, PathBuf};

pub use hil_trace::{is_mdf_path, known_extension};

/// A trace being written.
pub struct TraceFile {
    path: PathBuf,
    sink: Box<dyn TraceSink>,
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
        let meta = layout.meta(graph, instance, recorder);
        let sink = hil_trace::create(path, &meta)
            .with_context(|| format!("creating trace {}", path.display()))?;
        Ok(TraceFile {
            path: path.to_path_buf(),
            sink,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one row (filled by [`TraceLayout::row`]); an error names the file.
    pub fn row(&mut self, values: &[f64]) -> Result<()> {
        let result = self.sink.row(values);
        result.with_context(|| format!("writing trace {}", self.path.display()))
    }

    /// Flushes the rows written so far to the file; an error names the file.
    pub fn flush(&mut self) -> Result<()> {
        let result = self.sink.flush();
        result.with_context(|| format!("writing trace {}", self.path.display()))
    }

    /// Ends the trace after `rows` rows, `lost_rows` of them lost (`flags.lost` = 1) and
    /// `lost_samples` port samples missing in them: CSV flushed and these counts added to
    /// its sidecar; MDF finalized with this run summary in its comment.
    pub fn finish(self, rows: u64, lost_rows: u64, lost_samples: u64) -> Result<()> {
        let summary = hil_trace::Summary {
            rows,
            lost_rows,
            lost_samples,
        };
        let path = self.path;
        self.sink
            .finish(&summary)
            .with_context(|| format!("finishing trace {}", path.display()))
    }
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
    for w in &hil_trace::files_of(path) {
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
