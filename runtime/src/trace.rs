//! The trace's layout: which columns a recorder writes and the numbers of one cycle's row
//! (the file they go to is a `hil_trace` sink, see [`crate::trace_file`]).
//!
//! Columns: `cycle`, `t` (s of model time), one column `node.port.signal` per signal of
//! each recorded port, the named extra columns (e.g. the paper's `Vdmf`), then `flags.miss`,
//! `flags.fallback`, `flags.fallback_phase` (0 none, 1 hold, 2 ramp, 3 zero),
//! `flags.skipped` (realtime: cycles skipped right before this row after a stall of the
//! supervisor), `flags.lost`, `gen.NODE` for every node but the recorders, then
//! `flags.limit`.
//!
//! Every cycle that ran has its row, also one the recorder could not record (it fell behind
//! by more than its buffer): `flags.lost` is 1 there, and every value the recorder lost is
//! `NaN` (all but `cycle`, `t` and `flags.lost` when the whole cycle was lost, see
//! [`TraceLayout::lost_row`]).
//!
//! Rows are numbers (`f64`) from here to the file: the CSV sink writes each in the shortest
//! form that reads back to the same `f64` ([`value`]), the MDF 4 sink as the f64 itself.
//! The units and meaning of the columns and the run ([`TraceLayout::meta`]) go into the
//! CSV sidecar `<trace>.meta.json` or the MDF channels and file comment, which `hil
//! compare` and `hil plot` read.

use crate::frame::{CycleReport, Frame};
use crate::graph::{Graph, NodeInfo};

/// The columns of a trace and where each value comes from.
pub struct TraceLayout {
    /// Column names, in order.
    pub header: Vec<String>,
    /// Unit of each column (SI; empty for counts, flags and generations).
    pub units: Vec<String>,
    /// For each signal column: (index of the recorder's input, index in the producer's
    /// frame).
    cells: Vec<(usize, usize)>,
    /// Nodes whose generation is written, by index.
    gen_nodes: Vec<usize>,
    /// Index of the `flags.lost` column.
    lost_column: usize,
    /// Cycle period, ns (the `t` of a lost row).
    period_ns: u64,
}

impl TraceLayout {
    /// The layout of recorder `info` in `graph`.
    pub fn new(graph: &Graph, info: &NodeInfo) -> TraceLayout {
        let mut header = vec!["cycle".to_string(), "t".to_string()];
        let mut units = vec![String::new(), "s".to_string()];
        let mut cells: Vec<(usize, usize)> = Vec::new();
        let unit_of = |k: usize, j: usize| {
            let s = info.inputs[k].source.as_ref().expect("connected");
            graph.nodes[s.node]
                .outputs
                .iter()
                .find(|o| o.name == s.port)
                .and_then(|o| o.units.get(s.map[j]).cloned())
                .unwrap_or_default()
        };
        let frame_index = |k: usize, j: usize| {
            info.inputs[k]
                .source
                .as_ref()
                .expect("recorder inputs are always connected")
                .map[j]
        };
        for p in &graph.spec.record.ports {
            let k = info
                .inputs
                .iter()
                .position(|i| &i.name == p)
                .expect("checked");
            for (j, s) in info.inputs[k].signals.iter().enumerate() {
                header.push(format!("{p}.{s}"));
                units.push(unit_of(k, j));
                cells.push((k, frame_index(k, j)));
            }
        }
        for (alias, target) in &graph.spec.record.columns {
            let (port, signal) = target.rsplit_once('.').expect("checked");
            let k = info
                .inputs
                .iter()
                .position(|i| i.name == port)
                .expect("checked");
            let j = info.inputs[k]
                .signals
                .iter()
                .position(|s| s == signal)
                .expect("checked");
            header.push(alias.clone());
            units.push(unit_of(k, j));
            cells.push((k, frame_index(k, j)));
        }
        header.push("flags.miss".into());
        header.push("flags.fallback".into());
        header.push("flags.fallback_phase".into());
        header.push("flags.skipped".into());
        let lost_column = header.len();
        header.push("flags.lost".into());
        let gen_nodes: Vec<usize> = graph
            .nodes
            .iter()
            .filter(|n| !n.is_recorder())
            .map(|n| n.index)
            .collect();
        for &g in &gen_nodes {
            header.push(format!("gen.{}", graph.nodes[g].name));
        }
        header.push("flags.limit".into());
        units.resize(header.len(), String::new());
        TraceLayout {
            header,
            units,
            cells,
            gen_nodes,
            lost_column,
            period_ns: graph.period_ns(),
        }
    }

    /// What the trace's sink is opened with: every column with its unit and what it is,
    /// and the run that writes it (recorder `recorder` of `graph` in `instance`).
    pub fn meta(&self, graph: &Graph, instance: &str, recorder: &str) -> hil_trace::Meta {
        let what = |name: &str| -> String {
            match name {
                "cycle" => "cycle number k".into(),
                "t" => "model time k·T".into(),
                "flags.miss" => "1 when a node missed the deadline in this cycle".into(),
                "flags.fallback" => "1 when a driver applied the fallback in this cycle".into(),
                "flags.fallback_phase" => {
                    "phase of the fallback: 0 none, 1 hold the last command, 2 ramp it to zero, 3 zero".into()
                }
                "flags.skipped" => {
                    "cycles skipped right before this one (the supervisor woke more than a period late)".into()
                }
                "flags.limit" => {
                    "1 when a driver's limit tripped in this cycle (on a recorded port of the driver)"
                        .into()
                }
                "flags.lost" => {
                    "1 when the recorder fell behind and lost this cycle's values (written NaN)"
                        .into()
                }
                n if n.starts_with("gen.") => format!(
                    "active generation (process) of node `{}`: rises by one at a swap or a restart",
                    &n[4..]
                ),
                n => match graph.spec.record.columns.get(n) {
                    Some(target) => format!("named column, = {target}"),
                    None => "recorded signal node.port.signal".into(),
                },
            }
        };
        let columns = self
            .header
            .iter()
            .zip(&self.units)
            .map(|(n, u)| hil_trace::Column::new(n, u, what(n)))
            .collect();
        let spec = ron::ser::to_string_pretty(&graph.spec, ron::ser::PrettyConfig::default())
            .unwrap_or_else(|e| format!("(the graph could not be written: {e})"));
        let file = hil_config::path::clean(&graph.file).display().to_string();
        hil_trace::Meta {
            graph: Some(file.clone()),
            instance: Some(instance.to_string()),
            rate_hz: Some(graph.spec.rate_hz),
            mode: Some(format!("{:?}", graph.spec.mode).to_lowercase()),
            recorder: Some(recorder.to_string()),
            period_s: Some(graph.period()),
            text: format!(
                "hil run of {file}\n\nThe graph as run (after command-line overrides):\n{spec}"
            ),
            ..hil_trace::Meta::new(columns)
        }
    }

    /// The row of cycle `r` into `row` (cleared first): `frames[k]` is the frame of the
    /// recorder's input k for that cycle (`None`: its values NaN); `flags.lost` 0.
    pub fn row(&self, r: &CycleReport, frames: &[Option<Frame>], row: &mut Vec<f64>) {
        self.row_lost(r, frames, false, row);
    }

    /// The row of cycle `cycle`, which the recorder lost (its report was overwritten before
    /// the recorder read it): `cycle`, `t` = cycle·T and `flags.lost` = 1, every other cell
    /// NaN.
    pub fn lost_row(&self, cycle: u64, row: &mut Vec<f64>) {
        row.clear();
        row.resize(self.header.len(), f64::NAN);
        row[0] = cycle as f64;
        row[1] = (cycle * self.period_ns) as f64 * 1e-9;
        row[self.lost_column] = 1.0;
    }

    /// [`TraceLayout::row`] with `flags.lost` = `lost` (some of the values were lost).
    pub fn row_lost(
        &self,
        r: &CycleReport,
        frames: &[Option<Frame>],
        lost: bool,
        row: &mut Vec<f64>,
    ) {
        row.clear();
        row.push(r.cycle as f64);
        row.push(r.t_ns as f64 * 1e-9);
        for &(k, src) in &self.cells {
            row.push(frames[k].as_ref().map_or(f64::NAN, |f| f.values[src]));
        }
        row.push(f64::from(u8::from(r.miss_mask != 0)));
        row.push(f64::from(u8::from(r.fallback != 0)));
        row.push(f64::from(r.fallback));
        row.push(f64::from(r.skipped));
        row.push(f64::from(u8::from(lost)));
        for &g in &self.gen_nodes {
            row.push(f64::from(r.generations[g]));
        }
        let limit = frames.iter().flatten().any(|f| f.flags & Frame::LIMIT != 0);
        row.push(f64::from(u8::from(limit)));
    }
}

/// Writes `v` in the trace's CSV form (the shortest that reads back to the same `f64`).
pub use hil_trace::csv::value;
