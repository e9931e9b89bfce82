//! `hil bench`: the figures that matter for a graph on this machine — lockstep cycles per
//! second, and realtime tick-to-actuate latency (scheduled cycle start → driver actuated).
//! The recorder is left out so that disk writes do not colour the figures.

use crate::graph::{Graph, Mode, Overrides};
use crate::kind::Registry;
use crate::summary::{Latency, Summary};
use crate::supervisor::{RunOptions, run};
use serde::Serialize;

/// Figures of one `hil bench`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Graph file.
    pub graph: String,
    /// Cycles per measurement.
    pub cycles: u64,
    /// Lockstep throughput, cycles/s.
    pub lockstep_cycles_per_s: f64,
    /// Realtime rate, Hz.
    pub realtime_rate_hz: f64,
    /// Realtime tick-to-actuate latency.
    pub realtime_latency: Latency,
    /// Realtime cycles that missed the deadline.
    pub realtime_missed_cycles: u64,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "bench {}: lockstep {:.0} cycles/s over {} cycles; realtime {} Hz: tick-to-actuate p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs, {} missed cycles",
            self.graph,
            self.lockstep_cycles_per_s,
            self.cycles,
            self.realtime_rate_hz,
            self.realtime_latency.p50_us,
            self.realtime_latency.p99_us,
            self.realtime_latency.max_us,
            self.realtime_missed_cycles
        )
    }
}

fn without_recorder(graph: &Graph) -> Graph {
    let mut g = graph.clone();
    let recorders: Vec<String> = g
        .nodes
        .iter()
        .filter(|n| n.is_recorder())
        .map(|n| n.name.clone())
        .collect();
    g.spec.nodes.retain(|name, _| !recorders.contains(name));
    g.spec.record = Default::default();
    g
}

/// Runs `graph` (without its recorder) for `cycles` in lockstep, then in realtime at
/// `rate_hz`, under `instance`.
pub fn bench(
    graph: &Graph,
    registry: &Registry,
    cycles: u64,
    rate_hz: f64,
    instance: &str,
) -> anyhow::Result<BenchReport> {
    let base = without_recorder(graph);
    let once = |mode: Mode, rate: Option<f64>| -> anyhow::Result<Summary> {
        let g = base
            .clone()
            .with_overrides(
                &Overrides {
                    mode: Some(mode),
                    rate_hz: rate,
                    cycles: Some(cycles),
                    ..Overrides::default()
                },
                registry,
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let opts = RunOptions::new(instance);
        run(&g, &opts).map_err(|f| anyhow::anyhow!("{f}"))
    };
    let lock = once(Mode::Lockstep, None)?;
    let rt = once(Mode::Realtime, Some(rate_hz))?;
    Ok(BenchReport {
        graph: graph.file.display().to_string(),
        cycles,
        lockstep_cycles_per_s: lock.rate_hz,
        realtime_rate_hz: rate_hz,
        realtime_latency: rt.latency,
        realtime_missed_cycles: rt.missed_cycles,
    })
}
