//! Limit monitoring, in the driver at sample time.
//!
//! A graph's `limits` section names driver signals and their bounds:
//!
//! ```ron
//! limits: [
//!     (signal: "rig.sensors.omega1", max: 300.0, for_cycles: 1, action: SafeStop),
//!     (signal: "rig.applied.i2_cmd", abs_max: 1.5, action: Passive),
//! ],
//! ```
//!
//! A driver kind adds its own defaults at check time ([`crate::kind::CheckContext::default_limit`],
//! e.g. the rig's overspeed at 90 % of supply/Ke); a graph may add tighter limits on the same
//! signal but not looser ones unless it writes `override: true`, which replaces the
//! defaults of that signal. The checked list is [`crate::graph::Graph::limits`].
//!
//! Every driver process builds one [`LimitMonitor`] from the limits on its own ports and the
//! node loop feeds it the values where they are made: the sampled outputs right after
//! `sample`, the inputs once they are resolved, the other outputs right after `cycle`. No
//! frame makes an extra hop, no other process is waited for. A value beyond a bound (NaN is
//! beyond every bound) for `for_cycles` consecutive cycles trips the limit:
//!
//! - `Warn`: the trip is logged and flagged, the run goes on; it trips again after the
//!   value came back within the bounds, up to [`MAX_WARNINGS`] times;
//! - `Passive`: the driver forces its emulated load's command to zero from then on
//!   ([`crate::node::Io::passive`]), latched until the run ends; the actuator goes on;
//! - `SafeStop`: every output of the driver goes to the safe state in that cycle, the
//!   cycle's row is written, and the run ends with exit 1 naming the limit, the value and
//!   the cycle.
//!
//! Every trip goes to `limits.jsonl` in the instance's folder, from which the supervisor
//! puts it into `hil status`, the summary and the swap log.

pub use crate::types::{LimitAction, LimitSpec};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A tripped limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trip {
    /// The driver node.
    pub node: String,
    /// The signal, `node.port.signal`.
    pub signal: String,
    /// The bounds, as [`LimitSpec::bounds`].
    pub limit: String,
    /// The value in the trip cycle (SI units of the signal).
    pub value: f64,
    /// The trip cycle: the `for_cycles`-th consecutive one beyond the bounds.
    pub cycle: u64,
    /// What it did.
    pub action: LimitAction,
    /// Index of the limit in [`crate::graph::Graph::limits`].
    pub index: usize,
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "limit `{}` {} ({:?}) tripped in cycle {}: value {}",
            self.signal, self.limit, self.action, self.cycle, self.value
        )
    }
}

/// The most trips of one `Warn` limit in a run (it re-arms until then): a value that
/// wanders about its bound does not flood stderr and the logs.
pub const MAX_WARNINGS: u32 = 10;

impl Trip {
    /// What the trip says: `Ok` a warning for stderr (`Warn`, `Passive`: the run goes on),
    /// `Err` the cause of the failure (`SafeStop`: the run ends).
    pub fn say(&self) -> Result<String, String> {
        match self.action {
            LimitAction::Warn => Ok(format!(
                "warning: node `{}`: {self}; the run goes on",
                self.node
            )),
            LimitAction::Passive => Ok(format!(
                "warning: node `{}`: {self}; the load command is held at zero until the run ends",
                self.node
            )),
            LimitAction::SafeStop => Err(format!(
                "{self}; every output went to the safe state in that cycle"
            )),
        }
    }
}

/// Carries out `trips` where the driver runs, as every executor does: `Warn` and `Passive`
/// are said on stderr, `Passive` sets `passive` (latched: the load command stays at zero);
/// returns the cause of the first `SafeStop`, which ends the run.
pub fn carry_out(trips: &[Trip], passive: &mut bool) -> Option<String> {
    let mut stop = None;
    for t in trips {
        if t.action == LimitAction::Passive {
            *passive = true;
        }
        match t.say() {
            Ok(warning) => eprintln!("{warning}"),
            Err(cause) => {
                stop.get_or_insert(cause);
            }
        }
    }
    stop
}

/// Where in a driver's cycle a signal is made, and so checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// A sampled output, right after `sample`.
    Sampled,
    /// An input, once the cycle's commands are resolved (before `cycle`).
    Input,
    /// Another output, right after `cycle` (the actuation).
    Output,
}

#[derive(Debug, Clone)]
struct Watch {
    index: usize,
    spec: LimitSpec,
    stage: Stage,
    port: usize,
    signal: usize,
    count: u32,
    /// Trips so far.
    trips: u32,
    /// Tripped and not re-armed: a `Warn` re-arms once the value is back within the
    /// bounds, the other actions never.
    tripped: bool,
}

/// The limits on one driver's ports, resolved to port and signal indices at start-up.
/// Plain data, no IPC: the node loop calls [`LimitMonitor::check`] at each stage.
#[derive(Debug, Clone, Default)]
pub struct LimitMonitor {
    node: String,
    watches: Vec<Watch>,
}

impl LimitMonitor {
    /// The monitor of node `node` over `limits` (all of the graph's; those of other nodes
    /// are left out). `locate` finds a port and signal by name: `(stage, port, signal)`,
    /// `None` when the node has no such signal.
    pub fn new(
        node: &str,
        limits: &[LimitSpec],
        locate: impl Fn(&str, &str) -> Option<(Stage, usize, usize)>,
    ) -> anyhow::Result<LimitMonitor> {
        let mut watches = Vec::new();
        for (index, l) in limits.iter().enumerate() {
            let mut parts = l.signal.splitn(3, '.');
            let (Some(n), Some(p), Some(s)) = (parts.next(), parts.next(), parts.next()) else {
                anyhow::bail!("limit {} names no node.port.signal", l.describe());
            };
            if n != node {
                continue;
            }
            let (stage, port, signal) = locate(p, s).ok_or_else(|| {
                anyhow::anyhow!("limit {}: node `{node}` has no such signal", l.describe())
            })?;
            watches.push(Watch {
                index,
                spec: l.clone(),
                stage,
                port,
                signal,
                count: 0,
                trips: 0,
                tripped: false,
            });
        }
        Ok(LimitMonitor {
            node: node.to_string(),
            watches,
        })
    }

    /// The monitor of driver `info` in `graph`: the limits in force on its signals.
    pub fn for_node(
        graph: &crate::graph::Graph,
        info: &crate::graph::NodeInfo,
    ) -> anyhow::Result<LimitMonitor> {
        LimitMonitor::new(&info.name, &graph.limits, |port, signal| {
            if let Some((k, o)) = info
                .outputs
                .iter()
                .enumerate()
                .find(|(_, o)| o.name == port)
            {
                let stage = if o.sampled {
                    Stage::Sampled
                } else {
                    Stage::Output
                };
                return Some((stage, k, o.signals.iter().position(|s| s == signal)?));
            }
            let (k, i) = info
                .inputs
                .iter()
                .enumerate()
                .find(|(_, i)| i.name == port)?;
            Some((Stage::Input, k, i.signals.iter().position(|s| s == signal)?))
        })
    }

    /// Whether no limit concerns this node.
    pub fn is_empty(&self) -> bool {
        self.watches.is_empty()
    }

    /// Checks the limits of `stage` in `cycle`; `value(port, signal)` gives the values of
    /// that stage. Returns the limits that trip in this cycle (none, mostly: nothing is
    /// allocated then).
    pub fn check(
        &mut self,
        stage: Stage,
        value: impl Fn(usize, usize) -> f64,
        cycle: u64,
    ) -> Vec<Trip> {
        let mut trips = Vec::new();
        for w in self.watches.iter_mut().filter(|w| w.stage == stage) {
            let v = value(w.port, w.signal);
            if !w.spec.beyond(v) {
                w.count = 0;
                if w.spec.action == LimitAction::Warn && w.trips < MAX_WARNINGS {
                    w.tripped = false;
                }
                continue;
            }
            w.count = w.count.saturating_add(1);
            if w.count >= w.spec.for_cycles.max(1) && !w.tripped {
                w.tripped = true;
                w.trips += 1;
                trips.push(Trip {
                    node: self.node.clone(),
                    signal: w.spec.signal.clone(),
                    limit: w.spec.bounds(),
                    value: v,
                    cycle,
                    action: w.spec.action,
                    index: w.index,
                });
            }
        }
        trips
    }
}

/// The file of an instance's trips, in its folder `dir`.
pub fn trips_file(dir: &Path) -> PathBuf {
    dir.join("limits.jsonl")
}

/// Appends `trip` to the trips of the instance whose folder is `dir`.
pub fn record(dir: &Path, trip: &Trip) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(trips_file(dir))?;
    let line = serde_json::to_string(trip).map_err(std::io::Error::other)?;
    // One write per line: two drivers appending at once do not interleave.
    f.write_all(format!("{line}\n").as_bytes())
}

/// The trips of the instance whose folder is `dir`, in the order they were recorded.
pub fn read(dir: &Path) -> Vec<Trip> {
    std::fs::read_to_string(trips_file(dir))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn monitor(l: LimitSpec) -> LimitMonitor {
        LimitMonitor::new("rig", &[l], |p, s| match (p, s) {
            ("sensors", "omega1") => Some((Stage::Sampled, 0, 1)),
            _ => None,
        })
        .unwrap()
    }

    fn run(m: &mut LimitMonitor, values: &[f64]) -> Vec<u64> {
        let mut cycles = Vec::new();
        for (k, &v) in values.iter().enumerate() {
            for t in m.check(Stage::Sampled, |_, _| v, k as u64) {
                assert_eq!(t.value.to_bits(), v.to_bits());
                cycles.push(t.cycle);
            }
            // Another stage never trips a sampled limit.
            assert!(m.check(Stage::Output, |_, _| f64::NAN, k as u64).is_empty());
        }
        cycles
    }

    #[test]
    fn min_max_and_abs_max_bound_the_value() {
        let mut l = LimitSpec::new("rig.sensors.omega1");
        l.max = Some(3.0);
        assert!(!l.beyond(3.0) && l.beyond(3.5) && !l.beyond(-100.0));
        l.min = Some(-1.0);
        assert!(l.beyond(-1.5) && !l.beyond(-1.0));
        let mut a = LimitSpec::new("rig.sensors.omega1");
        a.abs_max = Some(2.0);
        assert!(a.beyond(-2.1) && a.beyond(2.1) && !a.beyond(-2.0) && !a.beyond(2.0));
        assert_eq!(a.upper(), Some(2.0));
        assert_eq!(a.lower(), Some(-2.0));
        assert_eq!(l.bounds(), "min -1, max 3");
    }

    #[test]
    fn nan_is_beyond_every_bound() {
        let mut l = LimitSpec::new("rig.sensors.omega1");
        l.min = Some(-1e300);
        assert!(l.beyond(f64::NAN));
        let mut m = monitor(l);
        assert_eq!(run(&mut m, &[0.0, f64::NAN]), vec![1]);
    }

    #[test]
    fn for_cycles_counts_consecutive_cycles_and_resets() {
        let mut l = LimitSpec::new("rig.sensors.omega1");
        l.max = Some(1.0);
        l.for_cycles = 3;
        let mut m = monitor(l);
        // Two beyond, one within (reset), then three beyond: trips on the third (cycle 5).
        assert_eq!(run(&mut m, &[2.0, 2.0, 0.0, 2.0, 2.0, 2.0, 2.0]), vec![5]);
    }

    #[test]
    fn a_warning_rearms_and_the_other_actions_latch() {
        let mut l = LimitSpec::new("rig.sensors.omega1");
        l.max = Some(1.0);
        l.action = LimitAction::Warn;
        let values = [2.0, 2.0, 0.0, 2.0];
        assert_eq!(run(&mut monitor(l.clone()), &values), vec![0, 3]);
        // Up to MAX_WARNINGS times.
        let wander: Vec<f64> = (0..100).map(|k| (k % 2) as f64 * 2.0).collect();
        assert_eq!(
            run(&mut monitor(l.clone()), &wander).len(),
            MAX_WARNINGS as usize
        );
        l.action = LimitAction::Passive;
        assert_eq!(run(&mut monitor(l), &values), vec![0]);
    }

    /// Measurement, not a check: the cost of one stage's check with the rig's four default
    /// limits (`cargo test -p hil-runtime --lib limits -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn cost_of_a_check() {
        let limits: Vec<LimitSpec> = (0..4)
            .map(|k| {
                let mut l = LimitSpec::new(format!("rig.sensors.s{k}"));
                l.abs_max = Some(1e9);
                l
            })
            .collect();
        let mut m = LimitMonitor::new("rig", &limits, |_, s| {
            Some((Stage::Sampled, 0, s[1..].parse().ok()?))
        })
        .unwrap();
        let values = [1.0, 2.0, 3.0, 4.0];
        let n = 1_000_000u64;
        let t0 = std::time::Instant::now();
        let mut tripped = 0;
        for k in 0..n {
            tripped += m
                .check(Stage::Sampled, |_, s| std::hint::black_box(values[s]), k)
                .len();
        }
        let ns = t0.elapsed().as_nanos() as f64 / n as f64;
        assert_eq!(tripped, 0);
        println!("one check of 4 limits: {ns:.1} ns");
    }

    #[test]
    fn limits_of_other_nodes_are_left_out() {
        let mut l = LimitSpec::new("emulator.cmd.i");
        l.max = Some(1.0);
        let m = LimitMonitor::new("rig", &[l], |_, _| None).unwrap();
        assert!(m.is_empty());
        let mut l = LimitSpec::new("rig.sensors.nothing");
        l.max = Some(1.0);
        assert!(LimitMonitor::new("rig", &[l], |_, _| None).is_err());
    }
}
