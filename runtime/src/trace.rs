//! The trace's layout: which columns a recorder writes and how one cycle's row is
//! formatted.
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
//! Values are written in the shortest form that reads back to the same `f64`: whole
//! numbers (counts, flags, generations) without a decimal point, everything else as Rust's
//! shortest round-trip representation. The units of the columns go into a sidecar file,
//! `<trace>.meta.json` ([`TraceLayout::meta`]), which `hil compare` and `hil plot` read.

use crate::frame::{CycleReport, Frame};
use crate::graph::{Graph, NodeInfo};
use std::fmt::Write as _;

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

    /// The sidecar of the trace (`<trace>.meta.json`): every column with its unit and what
    /// it is, and the run that wrote it.
    pub fn meta(&self, graph: &Graph, instance: &str) -> String {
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
        let columns: Vec<serde_json::Value> = self
            .header
            .iter()
            .zip(&self.units)
            .map(|(n, u)| serde_json::json!({"name": n, "unit": u, "what": what(n)}))
            .collect();
        let v = serde_json::json!({
            "format": "hil trace 1",
            "graph": graph.file.display().to_string(),
            "instance": instance,
            "rate_hz": graph.spec.rate_hz,
            "mode": format!("{:?}", graph.spec.mode).to_lowercase(),
            "columns": columns,
        });
        serde_json::to_string_pretty(&v).expect("JSON")
    }

    /// The header line (no newline).
    pub fn header_line(&self) -> String {
        self.header.join(",")
    }

    /// Formats the row of cycle `r` into `line` (cleared first, no newline); `frames[k]` is
    /// the frame of the recorder's input k for that cycle (`None`: written `NaN`);
    /// `flags.lost` 0.
    pub fn row(&self, r: &CycleReport, frames: &[Option<Frame>], line: &mut String) {
        self.row_lost(r, frames, false, line);
    }

    /// Formats the row of cycle `cycle`, which the recorder lost (its report was
    /// overwritten before the recorder read it): `cycle`, `t` = cycle·T and `flags.lost` = 1,
    /// every other cell `NaN`.
    pub fn lost_row(&self, cycle: u64, line: &mut String) {
        let r = CycleReport {
            cycle,
            t_ns: cycle * self.period_ns,
            miss_mask: 0,
            fallback: 0,
            skipped: 0,
            generations: [0; crate::frame::MAX_NODES],
        };
        let frames = vec![None; self.cells.iter().map(|c| c.0 + 1).max().unwrap_or(0)];
        self.row_lost(&r, &frames, true, line);
        let cells: Vec<String> = line
            .split(',')
            .enumerate()
            .map(|(i, c)| {
                if i < 2 || i == self.lost_column {
                    c.to_string()
                } else {
                    "NaN".to_string()
                }
            })
            .collect();
        *line = cells.join(",");
    }

    /// [`TraceLayout::row`] with `flags.lost` = `lost` (some of the values were lost).
    pub fn row_lost(
        &self,
        r: &CycleReport,
        frames: &[Option<Frame>],
        lost: bool,
        line: &mut String,
    ) {
        line.clear();
        let _ = write!(line, "{},", r.cycle);
        value(line, r.t_ns as f64 * 1e-9);
        for &(k, src) in &self.cells {
            line.push(',');
            match &frames[k] {
                Some(f) => value(line, f.values[src]),
                None => line.push_str("NaN"),
            }
        }
        let _ = write!(
            line,
            ",{},{},{},{},{}",
            (r.miss_mask != 0) as u8,
            (r.fallback != 0) as u8,
            r.fallback,
            r.skipped,
            lost as u8
        );
        for &g in &self.gen_nodes {
            let _ = write!(line, ",{}", r.generations[g]);
        }
        let limit = frames.iter().flatten().any(|f| f.flags & Frame::LIMIT != 0);
        let _ = write!(line, ",{}", limit as u8);
    }
}

/// Writes `v` in the shortest form that reads back to the same `f64`: whole numbers
/// without a decimal point (`106132`, `-0`), others as the shortest round trip.
pub fn value(line: &mut String, v: f64) {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        if v == 0.0 && v.is_sign_negative() {
            line.push_str("-0");
        } else {
            let _ = write!(line, "{}", v as i64);
        }
    } else if v.is_nan() {
        line.push_str("NaN");
    } else {
        let _ = write!(line, "{v:?}");
    }
}

#[cfg(test)]
mod tests {
    use super::value;

    #[test]
    fn values_read_back_to_the_same_bits() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -106132.0,
            0.1,
            1.0 / 3.0,
            -2.5e-17,
            6.02e23,
            1e15,
            123456.75,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            let mut s = String::new();
            value(&mut s, v);
            let back: f64 = s.parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v} written as {s}");
        }
        let mut s = String::new();
        value(&mut s, 106132.0);
        assert_eq!(s, "106132");
        s.clear();
        value(&mut s, f64::NAN);
        assert_eq!(s, "NaN");
    }
}
