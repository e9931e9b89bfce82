//! The result of a run: cycles, misses per node, latency figures. Printed at the end of
//! `hil run` and written as JSON with `--summary-json`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// An empty histogram of nanoseconds, 1 ns to 60 s, 3 significant digits.
pub fn histogram() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// Figures of a distribution of times, µs.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Latency {
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
    /// Standard deviation (jitter), µs.
    pub stddev_us: f64,
    /// Number of samples.
    pub samples: u64,
}

impl Latency {
    /// Figures of a histogram of nanoseconds.
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Latency {
        if h.is_empty() {
            return Latency::default();
        }
        let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
        Latency {
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: h.max() as f64 / 1e3,
            mean_us: h.mean() / 1e3,
            stddev_us: h.stdev() / 1e3,
            samples: h.len(),
        }
    }
}

/// The tick-to-actuate latencies of a run so far, in fixed log bins: what the live status
/// carries (`hil status --json`: `latency`; the dashboard draws it). Recording is one
/// logarithm and one increment per sample, a snapshot copies [`LiveLatency::BINS`] counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveLatency {
    /// Samples recorded.
    pub samples: u64,
    /// The largest, µs.
    pub max_us: f64,
    /// Upper edge of each bin but the last, µs: 1 µs · 1.25ⁱ.
    pub edges_us: Vec<f64>,
    /// Samples per bin: `counts[i]` in (`edges_us[i-1]`, `edges_us[i]`], the last one
    /// everything above the last edge.
    pub counts: Vec<u64>,
}

impl LiveLatency {
    /// Bins: 1 µs to 1.25⁴⁶ µs ≈ 28 ms, and one above.
    pub const BINS: usize = 48;
    /// Ratio of one bin's edge to the one before.
    pub const RATIO: f64 = 1.25;

    /// No samples yet.
    pub fn new() -> LiveLatency {
        LiveLatency {
            samples: 0,
            max_us: 0.0,
            edges_us: (0..Self::BINS - 1)
                .map(|i| Self::RATIO.powi(i as i32))
                .collect(),
            counts: vec![0; Self::BINS],
        }
    }

    /// Records a latency of `ns`.
    pub fn record(&mut self, ns: u64) {
        if self.counts.len() != Self::BINS {
            *self = LiveLatency::new();
        }
        let us = ns as f64 * 1e-3;
        let i = if us <= 1.0 {
            0
        } else {
            ((us.ln() / Self::RATIO.ln()).ceil() as usize).min(Self::BINS - 1)
        };
        self.counts[i] += 1;
        self.samples += 1;
        self.max_us = self.max_us.max(us);
    }

    /// The upper edge of the bin that holds quantile `q` (0–1), µs (the maximum for the
    /// last bin; 0 without samples).
    pub fn quantile_us(&self, q: f64) -> f64 {
        let need = (q * self.samples as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= need && self.samples > 0 {
                return self
                    .edges_us
                    .get(i)
                    .map_or(self.max_us, |&e| e.min(self.max_us));
            }
        }
        0.0
    }
}

/// The log bins of a histogram of nanoseconds: (upper edge, µs; count), empty bins left out.
pub fn bins(h: &hdrhistogram::Histogram<u64>) -> Vec<(f64, u64)> {
    if h.is_empty() {
        return Vec::new();
    }
    h.iter_log(1000, 1.25)
        .map(|v| {
            (
                v.value_iterated_to() as f64 / 1e3,
                v.count_since_last_iteration(),
            )
        })
        .filter(|(_, c)| *c > 0)
        .collect()
}

/// Where a node's time went in a run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct NodeTimes {
    /// From the cycle start to the node waking for its tick.
    pub wake: Latency,
    /// In the node's own code per cycle (sample and cycle).
    pub compute: Latency,
}

/// Histograms of a run, ns.
#[derive(Debug, Clone)]
pub struct Histograms {
    /// Tick-to-actuate latency.
    pub latency: hdrhistogram::Histogram<u64>,
    /// Per node: wake-up after the cycle start, compute time.
    pub nodes: BTreeMap<String, (hdrhistogram::Histogram<u64>, hdrhistogram::Histogram<u64>)>,
}

impl Histograms {
    /// Adds the samples of `other` (a later run of the same graph).
    pub fn add(&mut self, other: &Histograms) {
        let _ = self.latency.add(&other.latency);
        for (name, (w, b)) in &other.nodes {
            let (sw, sb) = self
                .nodes
                .entry(name.clone())
                .or_insert_with(|| (histogram(), histogram()));
            let _ = sw.add(w);
            let _ = sb.add(b);
        }
    }

    /// The per-node figures.
    pub fn node_times(&self) -> BTreeMap<String, NodeTimes> {
        self.nodes
            .iter()
            .filter(|(_, (w, _))| !w.is_empty())
            .map(|(n, (w, b))| {
                (
                    n.clone(),
                    NodeTimes {
                        wake: Latency::of(w),
                        compute: Latency::of(b),
                    },
                )
            })
            .collect()
    }
}

/// Summary of a run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    /// Instance name.
    pub instance: String,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles flagged as missed (any node late), grace period included.
    pub missed_cycles: u64,
    /// Of those, in the start-up grace period.
    pub grace_misses: u64,
    /// Cycles in which a driver applied the fallback.
    pub fallback_cycles: u64,
    /// Realtime: cycles skipped (not run) because the supervisor woke more than a period
    /// late; they count in `cycles`, and the trace has no row for them.
    pub skipped_cycles: u64,
    /// Deadline misses per node.
    pub misses: BTreeMap<String, u64>,
    /// Per node, the latest a missed report came after the deadline, µs (misses without a
    /// report in time are not in it).
    pub worst_late_us: BTreeMap<String, f64>,
    /// Wall time of the cycle loop, s.
    pub wall_s: f64,
    /// Achieved cycle rate, Hz.
    pub rate_hz: f64,
    /// Tick-to-actuate latency of the drivers (realtime: from the scheduled cycle start).
    pub latency: Latency,
    /// Wake-up and compute times of each node.
    pub nodes: BTreeMap<String, NodeTimes>,
    /// The histograms behind the figures, for adding runs up (`hil bench`); realtime and
    /// lockstep runs of processes fill them.
    #[serde(skip)]
    pub histograms: Option<Histograms>,
    /// How the run ended: `completed`, `signal`, or the failure.
    pub ended: String,
    /// Start-up: from spawning the processes until every node had attached and connected, s.
    pub startup_s: f64,
    /// The trace the run wrote, if any.
    pub trace: Option<String>,
    /// Rows the recorders lost (fell behind by more than their buffer): written with
    /// `flags.lost` = 1 and NaN values.
    pub lost_rows: u64,
    /// Port samples missing in those rows.
    pub lost_samples: u64,
    /// Failures of node processes in the run (crashes, restarted generations that failed
    /// at start-up): misses around them are theirs, not the machine's.
    pub node_failures: u32,
    /// The limits that tripped, in order ([`crate::limits`]).
    pub trips: Vec<crate::limits::Trip>,
    /// What each hot swap that switched cost the run, phase by phase.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub swaps: Vec<SwapCost>,
}

/// What one hot swap cost the run: its phases from the request to a few cycles after the
/// replaced generation exited, each with the cycles in it (by their scheduled start) that
/// missed a deadline, fell back or were skipped.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SwapCost {
    /// The node swapped.
    pub node: String,
    /// Its new generation.
    pub generation: u32,
    /// The cycle K from which the new generation is active.
    pub cycle: u64,
    /// The phases, in order ([`SwapCost::PHASES`]; a phase whose end was not seen is left
    /// out and its time goes to the next).
    pub phases: Vec<SwapPhase>,
}

impl SwapCost {
    /// The phases of a swap, in order: `spawn` (the supervisor forks and execs the new
    /// process), `exec` (until the process reads its environment: loading, start of main,
    /// the resolved graph), `attach` (its bus ports), `build` (its node: the load model and
    /// what it reads), `warm-up` (in shadow, until the switch cycle K begins), `overlap`
    /// (the replaced generation runs on unconsumed), `stop` (from the replaced
    /// generation's stop request to its exit), `after` (20 cycles after that exit).
    pub const PHASES: [&'static str; 8] = [
        "spawn", "exec", "attach", "build", "warm-up", "overlap", "stop", "after",
    ];
}

/// One phase of a swap.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SwapPhase {
    /// Its name, one of [`SwapCost::PHASES`].
    pub name: &'static str,
    /// How long it took, s.
    pub seconds: f64,
    /// Cycles in it that missed a deadline.
    pub missed: u32,
    /// Cycles in it in which a driver applied the fallback.
    pub fallback: u32,
    /// Cycles in it that were skipped (a stall of the supervisor).
    pub skipped: u32,
}

impl Summary {
    /// The summary of a run of `graph` under `instance` paced as `mode`, before its first
    /// cycle: no misses yet for any node that can miss (all but the recorders).
    pub fn starting(graph: &crate::graph::Graph, instance: &str, mode: &str) -> Summary {
        Summary {
            instance: instance.to_string(),
            mode: mode.to_string(),
            misses: graph
                .nodes
                .iter()
                .filter(|n| !n.is_recorder())
                .map(|n| (n.name.clone(), 0))
                .collect(),
            ..Summary::default()
        }
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "summary: {} cycles in {:.3} s ({:.0} cycles/s, {}), ended: {}",
            self.cycles, self.wall_s, self.rate_hz, self.mode, self.ended
        )?;
        writeln!(
            f,
            "  missed cycles: {} ({} in start-up grace), fallback cycles: {}",
            self.missed_cycles, self.grace_misses, self.fallback_cycles
        )?;
        if self.skipped_cycles > 0 {
            writeln!(
                f,
                "  skipped cycles: {} (the supervisor woke more than a period late; not run, no rows)",
                self.skipped_cycles
            )?;
        }
        let per: Vec<String> = self
            .misses
            .iter()
            .map(|(n, m)| match self.worst_late_us.get(n) {
                Some(l) if *m > 0 => format!("{n} {m} (worst {} late)", duration(*l)),
                _ => format!("{n} {m}"),
            })
            .collect();
        writeln!(f, "  misses per node: {}", per.join(", "))?;
        write!(
            f,
            "  tick-to-actuate latency: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs ({} samples)",
            self.latency.p50_us, self.latency.p99_us, self.latency.max_us, self.latency.samples
        )?;
        if self.node_failures > 0 {
            write!(
                f,
                "\n  note: {} node failure(s) in this run (crashes, restarts): misses around them are theirs",
                self.node_failures
            )?;
        } else if self.mode == "realtime" && self.missed_cycles > self.grace_misses {
            write!(
                f,
                "\n  note: misses of a few ms about once a second are this kind of machine, not the graph: `hil bench` runs a plain timer beside the same deadline for comparison"
            )?;
        }
        if !self.swaps.is_empty() {
            let phases: Vec<String> = SwapCost::PHASES
                .iter()
                .map(|name| {
                    let of = |p: &&SwapPhase| p.name == *name;
                    let all = || self.swaps.iter().flat_map(|s| s.phases.iter().filter(of));
                    let missed: u32 = all().map(|p| p.missed).sum();
                    let fallback: u32 = all().map(|p| p.fallback).sum();
                    let mut t: Vec<f64> = all().map(|p| p.seconds).collect();
                    t.sort_by(f64::total_cmp);
                    let median = t.get(t.len() / 2).copied().unwrap_or(0.0);
                    format!("{name} {} {missed}/{fallback}", duration(median * 1e6))
                })
                .collect();
            write!(
                f,
                "\n  {} swaps, per phase the median time and the missed/fallback cycles of all: {}",
                self.swaps.len(),
                phases.join(", ")
            )?;
        }
        for t in &self.trips {
            write!(f, "\n  {t}")?;
        }
        if let Some(t) = &self.trace {
            write!(f, "\n  trace: {t}")?;
        }
        if self.lost_rows > 0 {
            write!(
                f,
                "\n  lost by the recorder: {} rows ({} port samples), written with flags.lost = 1 and NaN values",
                self.lost_rows, self.lost_samples
            )?;
        }
        Ok(())
    }
}

/// `850 µs`, `1.9 ms`.
fn duration(us: f64) -> String {
    if us < 1000.0 {
        format!("{us:.0} µs")
    } else {
        format!("{:.1} ms", us / 1000.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_latency_bins_hold_each_sample_below_its_edge() {
        let mut l = LiveLatency::new();
        for ns in [500, 1_000, 1_001, 125_000, 150_000, 5_000_000, 900_000_000] {
            l.record(ns);
        }
        assert_eq!(l.samples, 7);
        assert_eq!(l.counts.iter().sum::<u64>(), 7);
        // 0.5 µs and 1 µs in the first bin (edge 1 µs), 1.001 µs in the second (1.25 µs).
        assert_eq!((l.counts[0], l.counts[1]), (2, 1));
        // Every sample lies in (edge before, edge]: 125 µs is 1.25^21.64, in bin 22.
        assert_eq!(l.counts[22], 1);
        assert!(125.0 <= l.edges_us[22] && 125.0 > l.edges_us[21]);
        // 900 ms is past the last finite edge: the last bin.
        assert_eq!(l.counts[LiveLatency::BINS - 1], 1);
        assert_eq!(l.max_us, 900_000.0);
        // The median is the 4th of 7: 125 µs, reported as its bin's edge.
        assert_eq!(l.quantile_us(0.5), l.edges_us[22]);
        assert_eq!(l.quantile_us(1.0), 900_000.0);
        assert_eq!(LiveLatency::new().quantile_us(0.5), 0.0);
    }

    #[test]
    fn histograms_add_up_by_node() {
        let one = |v: u64| {
            let mut h = histogram();
            h.record(v).unwrap();
            h
        };
        let mut a = Histograms {
            latency: one(10_000),
            nodes: [("driver".to_string(), (one(1_000), one(100)))].into(),
        };
        let b = Histograms {
            latency: one(30_000),
            nodes: [
                ("driver".to_string(), (one(3_000), one(300))),
                ("model".to_string(), (one(5_000), one(500))),
            ]
            .into(),
        };
        a.add(&b);
        assert_eq!(a.latency.len(), 2);
        // 3 significant digits: 30 µs reads back as 30.0 to 30.015.
        assert!((Latency::of(&a.latency).max_us - 30.0).abs() < 0.02);
        let t = a.node_times();
        assert_eq!(t["driver"].wake.samples, 2);
        assert_eq!(t["model"].compute.samples, 1);
    }
}
