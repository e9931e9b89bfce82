//! ASAM MDF 4 traces (`.mf4`), on the `hil-mdf4` crate: one record of f64 per row, `t` the
//! master (time) channel, every channel with its unit and meaning, the run's facts in the
//! file comment (`format`, `graph`, `instance`, `recorder`, `rate_hz`, `period_s`, `mode`,
//! `status`; the [`Summary`] counts once finished) and [`Meta::text`] as its text. An MDF
//! trace has no sidecar.
//!
//! Written: the rows are flushed to the file every [`FLUSH`] of wall-clock time, so a
//! killed run loses at most that much; the file stays marked unfinished (`status:
//! recording`) until [`TraceSink::finish`]. Read: an unfinished file up to its last
//! complete record, with a warning ([`TraceSource::warnings`]); positions in errors are
//! those of the same trace written as CSV (line 1 the header, record k on line k + 2, the
//! column the channel's number).

use crate::{FORMAT, Meta, ReadError, Summary, TraceSink, TraceSource};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Wall-clock interval between flushes of an MDF trace: what a killed run can lose.
pub const FLUSH: Duration = Duration::from_millis(500);

/// An MDF 4 trace being written.
pub struct MdfSink {
    writer: hil_mdf4::Writer<BufWriter<File>>,
    comment: hil_mdf4::Comment,
    flushed: Instant,
}

impl MdfSink {
    /// Creates the trace at `path` (replacing it) with the blocks before the records: every
    /// column an f64 channel with its unit and meaning, `t` the master (else the first
    /// column), the run in the file comment.
    pub fn create(path: &Path, meta: &Meta) -> std::io::Result<MdfSink> {
        let channels = meta
            .columns
            .iter()
            .map(|c| hil_mdf4::Channel {
                name: c.name.clone(),
                unit: c.unit.clone(),
                comment: c.what.clone(),
            })
            .collect();
        let mut comment = hil_mdf4::Comment {
            text: meta.text.clone(),
            properties: Vec::new(),
        };
        comment.set("format", meta.format.as_str());
        let facts = [
            ("graph", meta.graph.clone()),
            ("instance", meta.instance.clone()),
            ("recorder", meta.recorder.clone()),
            ("rate_hz", meta.rate_hz.map(|r| r.to_string())),
            ("period_s", meta.period_s.map(|p| p.to_string())),
            ("mode", meta.mode.clone()),
        ];
        for (k, v) in facts {
            if let Some(v) = v {
                comment.set(k, v);
            }
        }
        comment.set("status", "recording");
        let start_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let action = match &meta.recorder {
            Some(r) => format!("recorded by `hil run` (recorder `{r}`)"),
            None => "recorded by hil".to_string(),
        };
        let layout = hil_mdf4::Layout {
            channels,
            master: meta.columns.iter().position(|c| c.name == "t").unwrap_or(0),
            group: "cycles".into(),
            group_comment: "one record per cycle k of the run: t = k·T".into(),
            comment: comment.clone(),
            tool: hil_mdf4::Tool {
                id: "hil".into(),
                vendor: "hil project".into(),
                version: env!("CARGO_PKG_VERSION").into(),
                action,
            },
            start_ns,
        };
        let writer = hil_mdf4::create(path, &layout)?;
        Ok(MdfSink {
            writer,
            comment,
            flushed: Instant::now(),
        })
    }
}

impl TraceSink for MdfSink {
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        self.writer.push(values)?;
        if self.flushed.elapsed() > FLUSH {
            self.writer.flush()?;
            self.flushed = Instant::now();
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.writer.flush()
    }

    fn finish(self: Box<Self>, summary: &Summary) -> std::io::Result<()> {
        let MdfSink {
            writer,
            mut comment,
            ..
        } = *self;
        comment.set("status", "finished");
        comment.set("rows", summary.rows.to_string());
        comment.set("lost_rows", summary.lost_rows.to_string());
        comment.set("lost_samples", summary.lost_samples.to_string());
        writer.finish(Some(&comment)).map(drop)
    }
}

/// An MDF 4 trace read from disk (its first channel group).
pub struct MdfSource {
    path: PathBuf,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    meta: Meta,
    next: usize,
    warnings: Vec<String>,
}

impl MdfSource {
    /// Reads the trace at `path`; a file a killed run left unfinalized is read up to its
    /// last complete record (with a warning).
    pub fn open(path: &Path) -> Result<MdfSource, ReadError> {
        let table = hil_mdf4::read(path).map_err(|e| {
            let sentence = e.to_string();
            let end = if sentence.ends_with('.') { "" } else { "." };
            ReadError(format!("{sentence}{end}"))
        })?;
        let shown = path.display();
        let mut warnings = Vec::new();
        if let Some(what) = &table.unfinished {
            warnings.push(format!("{shown}: {what}"));
        }
        for why in &table.skipped {
            warnings.push(format!("{shown}: {why}"));
        }
        let mut names: Vec<String> = Vec::new();
        for (i, c) in table.columns.iter().enumerate() {
            if names.contains(&c.name) {
                return Err(ReadError(format!(
                    "{shown}:1:{}: the channel name `{}` appears twice in the trace; every channel name must be unique.",
                    i + 1,
                    c.name
                )));
            }
            names.push(c.name.clone());
        }
        let p = |k: &str| table.comment.get(k).map(str::to_string);
        let meta = Meta {
            format: p("format").unwrap_or_else(|| FORMAT.into()),
            graph: p("graph"),
            instance: p("instance"),
            rate_hz: p("rate_hz").and_then(|r| r.parse().ok()),
            mode: p("mode"),
            columns: table
                .columns
                .iter()
                .map(|c| crate::Column::new(&c.name, &c.unit, &c.comment))
                .collect(),
            recorder: p("recorder"),
            period_s: p("period_s").and_then(|r| r.parse().ok()),
            text: table.comment.text.clone(),
        };
        Ok(MdfSource {
            path: path.to_path_buf(),
            names,
            columns: table.columns.into_iter().map(|c| c.values).collect(),
            meta,
            next: 0,
            warnings,
        })
    }

    /// The number of complete records read from the file.
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }
}

impl TraceSource for MdfSource {
    fn path(&self) -> &Path {
        &self.path
    }

    fn names(&self) -> &[String] {
        &self.names
    }

    fn meta(&self) -> Option<&Meta> {
        Some(&self.meta)
    }

    fn next_row(&mut self, row: &mut Vec<f64>) -> Result<bool, ReadError> {
        row.clear();
        if self.next >= self.rows() {
            return Ok(false);
        }
        row.extend(self.columns.iter().map(|c| c[self.next]));
        self.next += 1;
        Ok(true)
    }

    fn header_line(&self) -> u64 {
        1
    }

    fn line(&self) -> u64 {
        self.next as u64 + 1
    }

    fn warnings(&self) -> &[String] {
        &self.warnings
    }
}
