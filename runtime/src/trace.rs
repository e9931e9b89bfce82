//! The trace's layout: which columns a recorder writes and how one cycle's row is
//! formatted.
//!
//! Columns: `cycle`, `t` (s of model time), one column `node.port.signal` per signal of
//! each recorded port, the named extra columns (e.g. the paper's `Vdmf`), then `flags.miss`,
//! `flags.fallback` and `gen.NODE` for every node but the recorders.

use crate::frame::{CycleReport, Frame};
use crate::graph::{Graph, NodeInfo};
use std::fmt::Write as _;

/// The columns of a trace and where each value comes from.
pub struct TraceLayout {
    /// Column names, in order.
    pub header: Vec<String>,
    /// For each signal column: (index of the recorder's input, index in the producer's
    /// frame).
    cells: Vec<(usize, usize)>,
    /// Nodes whose generation is written, by index.
    gen_nodes: Vec<usize>,
}

impl TraceLayout {
    /// The layout of recorder `info` in `graph`.
    pub fn new(graph: &Graph, info: &NodeInfo) -> TraceLayout {
        let mut header = vec!["cycle".to_string(), "t".to_string()];
        let mut cells: Vec<(usize, usize)> = Vec::new();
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
            cells.push((k, frame_index(k, j)));
        }
        header.push("flags.miss".into());
        header.push("flags.fallback".into());
        let gen_nodes: Vec<usize> = graph
            .nodes
            .iter()
            .filter(|n| !n.is_recorder())
            .map(|n| n.index)
            .collect();
        for &g in &gen_nodes {
            header.push(format!("gen.{}", graph.nodes[g].name));
        }
        TraceLayout {
            header,
            cells,
            gen_nodes,
        }
    }

    /// The header line (no newline).
    pub fn header_line(&self) -> String {
        self.header.join(",")
    }

    /// Formats the row of cycle `r` into `line` (cleared first, no newline); `frames[k]` is
    /// the frame of the recorder's input k for that cycle (`None`: written `NaN`).
    pub fn row(&self, r: &CycleReport, frames: &[Option<Frame>], line: &mut String) {
        line.clear();
        let _ = write!(line, "{},{:?}", r.cycle, r.t_ns as f64 * 1e-9);
        for &(k, src) in &self.cells {
            match &frames[k] {
                Some(f) => {
                    let _ = write!(line, ",{:?}", f.values[src]);
                }
                None => line.push_str(",NaN"),
            }
        }
        let _ = write!(line, ",{},{}", (r.miss_mask != 0) as u8, r.fallback);
        for &g in &self.gen_nodes {
            let _ = write!(line, ",{}", r.generations[g]);
        }
    }
}
