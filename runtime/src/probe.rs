//! Observers of a running instance from outside the run: a probe subscribes to any port
//! (or to the supervisor's cycle reports) and reads frames without taking part in the
//! cycle — it is never notified and never waited for, so it cannot slow the loop.
//! [`Probe::watch`] puts the frames of several ports together cycle by cycle, as the
//! recorder does ([`Aligner`]), for `hil scope`; [`Signals`] chooses the ports to watch
//! from signal names, for `hil scope` and `hil ui`.

use crate::bus::{Bus, Sub};
use crate::frame::{CycleReport, Frame};
use crate::graph::Graph;
use anyhow::{Result, anyhow};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// An observer attached to the bus of a running instance.
pub struct Probe {
    bus: Bus,
}

impl Probe {
    /// Attaches to `instance`, waiting up to `timeout` for it to run.
    pub fn attach(instance: &str, timeout: Duration) -> Result<Probe> {
        let until = Instant::now() + timeout;
        while !crate::instance::is_running(instance) {
            if Instant::now() > until {
                return Err(anyhow!("instance `{instance}` is not running"));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        static N: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "probe-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Ok(Probe {
            bus: Bus::attach(instance, &name)?,
        })
    }

    /// Subscribes to output `port` of `node`, waiting up to `timeout` for the node to open
    /// it.
    pub fn port(&self, node: &str, port: &str, timeout: Duration) -> Result<Sub<Frame>> {
        self.existing(&format!("port/{node}/{port}"), timeout)
    }

    /// Subscribes to the supervisor's cycle reports (misses, fallback, generations).
    pub fn cycles(&self, timeout: Duration) -> Result<Sub<CycleReport>> {
        self.existing("cycle", timeout)
    }

    /// Watches output ports `(node, port)` of the running `graph` cycle by cycle: waits
    /// up to `timeout` for each to open, and at most `lag` cycles for a late frame.
    pub fn watch(
        &self,
        graph: &Graph,
        ports: &[(&str, &str)],
        lag: u64,
        timeout: Duration,
    ) -> Result<Watch> {
        let mut subs = Vec::new();
        let mut nodes = Vec::new();
        for &(node, port) in ports {
            let info = graph
                .node(node)
                .ok_or_else(|| anyhow!("the graph has no node `{node}`"))?;
            nodes.push(info.index);
            subs.push(self.port(node, port, timeout)?);
        }
        Ok(Watch {
            reports: self.cycles(timeout)?,
            ports: subs,
            aligner: Aligner::new(nodes, graph.period_ns(), lag),
        })
    }

    fn existing<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
        &self,
        rel: &str,
        timeout: Duration,
    ) -> Result<Sub<T>> {
        let until = Instant::now() + timeout;
        loop {
            match self.bus.subscriber_existing::<T>(rel) {
                Ok(s) => return Ok(s),
                Err(e) if Instant::now() > until => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }
}

/// One closed cycle as an observer sees it: the supervisor's report and, for each watched
/// port, the frame of the generation that was active in that cycle.
#[derive(Debug, Clone)]
pub struct CycleRow {
    /// The supervisor's report of the cycle (cycle, model time, misses, generations).
    pub report: CycleReport,
    /// The report itself was lost (the observer fell more than [`crate::bus::BUFFER`]
    /// cycles behind): `report` is made up from the previous one, with no misses and no
    /// fallback, and the frames are still taken by cycle number.
    pub report_lost: bool,
    /// The active frame of each watched port, in the order they were given; `None` when it
    /// was lost (the observer lagged) or never produced (a node missed its deadline or was
    /// down).
    pub frames: Vec<Option<Frame>>,
}

/// Frames of several ports put together cycle by cycle, the way the recorder does it: by
/// cycle number, taking the frame of the generation the cycle report names (during a hot
/// swap two generations publish on the same port). Pure bookkeeping, no IPC: [`Watch`]
/// feeds it from the bus.
///
/// A cycle is given out when every port has its frame, or when the reports have gone `lag`
/// cycles past it (a frame that late is taken as lost). Rows start at the first cycle whose
/// frames can all have been seen (the newest of the first report and every port's first
/// frame), and follow each other without a gap.
pub struct Aligner {
    nodes: Vec<usize>,
    queues: Vec<VecDeque<Frame>>,
    first_frame: Vec<Option<u64>>,
    pending: VecDeque<(CycleReport, bool)>,
    first_report: Option<u64>,
    last: Option<CycleReport>,
    start: Option<u64>,
    period_ns: u64,
    lag: u64,
}

/// Most frames an [`Aligner`] keeps per port before it drops the oldest.
const QUEUE: usize = 4 * crate::bus::BUFFER;

impl Aligner {
    /// An aligner of ports produced by `nodes` (node index of each port, in order) in a
    /// graph of cycle period `period_ns`, waiting at most `lag` cycles for a late frame.
    pub fn new(nodes: Vec<usize>, period_ns: u64, lag: u64) -> Aligner {
        let n = nodes.len();
        Aligner {
            nodes,
            queues: vec![VecDeque::new(); n],
            first_frame: vec![None; n],
            pending: VecDeque::new(),
            first_report: None,
            last: None,
            start: None,
            period_ns,
            lag,
        }
    }

    /// Takes a cycle report; reports missing before it (lost by the observer) are made up.
    pub fn report(&mut self, r: CycleReport) {
        if let Some(last) = self.last {
            if r.cycle <= last.cycle {
                return;
            }
            for k in last.cycle + 1..r.cycle {
                let made_up = CycleReport {
                    cycle: k,
                    t_ns: k * self.period_ns,
                    miss_mask: 0,
                    fallback: 0,
                    ..last
                };
                self.pending.push_back((made_up, true));
            }
        }
        self.first_report.get_or_insert(r.cycle);
        self.pending.push_back((r, false));
        self.last = Some(r);
    }

    /// Takes a frame of port `port` (index in the order given); safe-state frames are
    /// ignored.
    pub fn frame(&mut self, port: usize, f: Frame) {
        if f.flags & Frame::SAFE != 0 {
            return;
        }
        self.first_frame[port].get_or_insert(f.cycle);
        let q = &mut self.queues[port];
        if q.len() == QUEUE {
            q.pop_front();
        }
        q.push_back(f);
    }

    /// The first cycle rows are given from, once it is known.
    pub fn start(&self) -> Option<u64> {
        self.start
    }

    /// Gives out every cycle that is complete (or waited for long enough), in order.
    pub fn ready(&mut self, out: impl FnMut(&CycleRow)) {
        self.give(false, out);
    }

    /// Gives out every pending cycle with what has come (the run has ended).
    pub fn flush(&mut self, out: impl FnMut(&CycleRow)) {
        self.give(true, out);
    }

    fn give(&mut self, all: bool, mut out: impl FnMut(&CycleRow)) {
        let Some(newest) = self.last.map(|r| r.cycle) else {
            return;
        };
        if self.start.is_none() {
            let first = self.first_report.expect("a report came");
            let waited = newest >= first + self.lag;
            if !(all || waited || self.first_frame.iter().all(Option::is_some)) {
                return;
            }
            let start = self
                .first_frame
                .iter()
                .flatten()
                .fold(first, |a, &b| a.max(b));
            self.start = Some(start);
        }
        let start = self.start.expect("set above");
        while let Some(&(r, lost)) = self.pending.front() {
            if r.cycle < start {
                self.pending.pop_front();
                continue;
            }
            let late = newest >= r.cycle + self.lag;
            let have = |i: usize, q: &VecDeque<Frame>| {
                let g = r.generations[self.nodes[i]];
                q.iter().any(|f| f.generation == g && f.cycle >= r.cycle)
            };
            if !(all || late || self.queues.iter().enumerate().all(|(i, q)| have(i, q))) {
                break;
            }
            self.pending.pop_front();
            let mut frames = Vec::with_capacity(self.queues.len());
            for (i, q) in self.queues.iter_mut().enumerate() {
                while q.front().is_some_and(|f| f.cycle < r.cycle) {
                    q.pop_front();
                }
                let g = r.generations[self.nodes[i]];
                frames.push(
                    q.iter()
                        .find(|f| f.cycle == r.cycle && f.generation == g)
                        .copied(),
                );
            }
            out(&CycleRow {
                report: r,
                report_lost: lost,
                frames,
            });
        }
    }
}

/// Subscriptions to chosen ports and to the cycle reports of a running instance, put
/// together cycle by cycle ([`Aligner`]). Polling it never blocks and never touches the
/// run: a watch that polls too seldom loses the oldest samples (the subscriber buffers
/// hold [`crate::bus::BUFFER`]), never delays a publisher.
pub struct Watch {
    reports: Sub<CycleReport>,
    ports: Vec<Sub<Frame>>,
    aligner: Aligner,
}

impl Watch {
    /// Receives everything pending and gives out the cycles that are complete, in order.
    pub fn poll(&mut self, out: impl FnMut(&CycleRow)) -> Result<()> {
        self.receive()?;
        self.aligner.ready(out);
        Ok(())
    }

    /// Receives everything pending and gives out every cycle reported so far (call it when
    /// the run has ended).
    pub fn flush(&mut self, out: impl FnMut(&CycleRow)) -> Result<()> {
        self.receive()?;
        self.aligner.flush(out);
        Ok(())
    }

    fn receive(&mut self) -> Result<()> {
        for (i, p) in self.ports.iter().enumerate() {
            let a = &mut self.aligner;
            crate::bus::drain(p, |f| a.frame(i, f))?;
        }
        let a = &mut self.aligner;
        crate::bus::drain(&self.reports, |r| a.report(r))
    }
}

/// A signal an observer follows: its name and where its value is in the watched ports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signal {
    /// Its name as asked for: `node.port.signal` or a column of the graph's `record`
    /// section (e.g. `Vdmf`).
    pub name: String,
    /// The `node.port.signal` it is.
    pub target: String,
    /// Index of its port among the watched ones ([`Signals::ports`]).
    pub port: usize,
    /// Index in the port's frame.
    pub index: usize,
    /// Unit (SI; empty for counts and flags).
    pub unit: String,
}

/// Signals of a running graph chosen by name, and the output ports to watch for them:
/// the set-up that `hil scope` and `hil ui`'s stream share.
#[derive(Debug, Clone)]
pub struct Signals {
    /// The output ports `(node, port)` to watch, each once.
    pub ports: Vec<(String, String)>,
    /// The signals, in the order asked for.
    pub chosen: Vec<Signal>,
}

impl Signals {
    /// Finds `names` in `graph`: each a `node.port.signal` of an output or a column of the
    /// `record` section. `Err` holds the first name that is neither.
    pub fn resolve(graph: &Graph, names: &[String]) -> std::result::Result<Signals, String> {
        let mut ports: Vec<(String, String)> = Vec::new();
        let mut chosen = Vec::new();
        for name in names {
            let target = graph.spec.record.columns.get(name).unwrap_or(name);
            let found = target.rsplit_once('.').and_then(|(port, signal)| {
                let (node, port) = port.split_once('.')?;
                let out = graph.node(node)?.outputs.iter().find(|o| o.name == port)?;
                let index = out.signals.iter().position(|s| s == signal)?;
                let unit = out.units.get(index).cloned().unwrap_or_default();
                Some((node, port, index, unit))
            });
            let Some((node, port, index, unit)) = found else {
                return Err(name.clone());
            };
            let key = (node.to_string(), port.to_string());
            let port = ports.iter().position(|p| *p == key).unwrap_or_else(|| {
                ports.push(key);
                ports.len() - 1
            });
            chosen.push(Signal {
                name: name.clone(),
                target: target.clone(),
                port,
                index,
                unit,
            });
        }
        Ok(Signals { ports, chosen })
    }

    /// Every name [`Signals::resolve`] takes in `graph`: the record columns, then every
    /// `node.port.signal` of an output.
    pub fn valid(graph: &Graph) -> Vec<String> {
        let mut valid: Vec<String> = graph.spec.record.columns.keys().cloned().collect();
        for n in &graph.nodes {
            for o in &n.outputs {
                valid.extend(
                    o.signals
                        .iter()
                        .map(|s| format!("{}.{}.{s}", n.name, o.name)),
                );
            }
        }
        valid
    }

    /// The value of signal `i` in `row`: NaN when its frame was lost or never produced.
    pub fn value(&self, i: usize, row: &CycleRow) -> f64 {
        let c = &self.chosen[i];
        row.frames[c.port].map_or(f64::NAN, |f| f.values[c.index])
    }

    /// Attaches a probe to `instance` and watches the ports of these signals in its running
    /// `graph` (a late frame waited for `lag` cycles), waiting for the instance and each
    /// port up to the graph's `startup_timeout` + 5 s.
    pub fn watch(&self, instance: &str, graph: &Graph, lag: u64) -> Result<(Probe, Watch)> {
        let timeout = Duration::from_secs_f64(graph.spec.startup_timeout + 5.0);
        let probe = Probe::attach(instance, timeout)?;
        let ports: Vec<(&str, &str)> = self
            .ports
            .iter()
            .map(|(n, p)| (n.as_str(), p.as_str()))
            .collect();
        let watch = probe.watch(graph, &ports, lag, timeout)?;
        Ok((probe, watch))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::MAX_NODES;

    const T: u64 = 1_000_000;

    fn report(k: u64, gens: &[u32]) -> CycleReport {
        let mut generations = [1; MAX_NODES];
        generations[..gens.len()].copy_from_slice(gens);
        CycleReport {
            cycle: k,
            t_ns: k * T,
            miss_mask: 0,
            fallback: 0,
            skipped: 0,
            generations,
        }
    }

    /// A frame of `cycle` from `generation` whose first value encodes both.
    fn frame(cycle: u64, generation: u32) -> Frame {
        let mut f = Frame::header(cycle, 0, generation, 0);
        f.len = 1;
        f.values[0] = cycle as f64 + generation as f64 / 10.0;
        f
    }

    fn rows(a: &mut Aligner) -> Vec<CycleRow> {
        let mut v = Vec::new();
        a.ready(|r| v.push(r.clone()));
        v
    }

    fn value(r: &CycleRow, port: usize) -> Option<f64> {
        r.frames[port].map(|f| f.values[0])
    }

    #[test]
    fn rows_start_where_every_port_has_been_seen_and_follow_without_gaps() {
        // Port 0 of node 0, port 1 of node 2.
        let mut a = Aligner::new(vec![0, 2], T, 20);
        a.frame(0, frame(3, 1));
        a.report(report(2, &[1, 1, 1]));
        a.frame(0, frame(4, 1));
        a.report(report(3, &[1, 1, 1]));
        assert!(rows(&mut a).is_empty(), "port 1 not seen yet");
        a.frame(1, frame(4, 1));
        a.report(report(4, &[1, 1, 1]));
        let r = rows(&mut a);
        assert_eq!(a.start(), Some(4), "the newest of report 2, frames 3 and 4");
        assert_eq!(r.len(), 1);
        assert_eq!(
            (r[0].report.cycle, value(&r[0], 0), value(&r[0], 1)),
            (4, Some(4.1), Some(4.1))
        );
        for k in 5..10 {
            a.frame(1, frame(k, 1));
            a.frame(0, frame(k, 1));
            a.report(report(k, &[1, 1, 1]));
        }
        let cycles: Vec<u64> = rows(&mut a).iter().map(|r| r.report.cycle).collect();
        assert_eq!(cycles, [5, 6, 7, 8, 9]);
    }

    #[test]
    fn during_a_swap_the_active_generation_is_taken() {
        let mut a = Aligner::new(vec![1], T, 20);
        let mut got = Vec::new();
        for k in 0..10 {
            // Generation 2 warms up in shadow from cycle 3 and takes over at cycle 6.
            if k >= 3 {
                a.frame(0, frame(k, 2));
            }
            a.frame(0, frame(k, 1));
            a.report(report(k, &[1, if k >= 6 { 2 } else { 1 }]));
            got.extend(rows(&mut a).iter().map(|r| value(r, 0).unwrap()));
        }
        let want: Vec<f64> = (0..10)
            .map(|k| k as f64 + if k >= 6 { 0.2 } else { 0.1 })
            .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn a_late_frame_is_waited_for_lag_cycles_then_taken_as_lost() {
        let mut a = Aligner::new(vec![0], T, 3);
        let mut got = Vec::new();
        for k in 0..8 {
            if k != 2 {
                a.frame(0, frame(k, 1));
            }
            a.report(report(k, &[1]));
            got.extend(rows(&mut a).iter().map(|r| (r.report.cycle, value(r, 0))));
        }
        // Cycle 2 never came: given out as lost once frame 3 of the same generation is in.
        assert_eq!(got.len(), 8);
        assert_eq!(got[2], (2, None));
        assert_eq!(got[3], (3, Some(3.1)));

        // A node that publishes nothing: each cycle waits until the reports are `lag` past.
        let mut a = Aligner::new(vec![0, 1], T, 3);
        let mut got = Vec::new();
        for k in 0..8 {
            a.frame(0, frame(k, 1));
            a.report(report(k, &[1, 1]));
            got.extend(rows(&mut a).iter().map(|r| r.report.cycle));
        }
        assert_eq!(got, [0, 1, 2, 3, 4], "cycle k waits for report k + 3");
        let mut rest = Vec::new();
        a.flush(|r| rest.push((r.report.cycle, r.frames[1].is_none())));
        assert_eq!(rest, [(5, true), (6, true), (7, true)]);
    }

    #[test]
    fn lost_reports_are_made_up_and_filled_from_the_ports() {
        let mut a = Aligner::new(vec![0], T, 20);
        for k in 0..6 {
            a.frame(0, frame(k, 1));
        }
        a.report(report(0, &[1]));
        a.report(report(4, &[1]));
        a.report(report(5, &[1]));
        let r = rows(&mut a);
        let got: Vec<_> = r
            .iter()
            .map(|r| (r.report.cycle, r.report.t_ns, r.report_lost, value(r, 0)))
            .collect();
        assert_eq!(
            got,
            (0..6)
                .map(|k| (k, k * T, (1..4).contains(&k), Some(k as f64 + 0.1)))
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn safe_state_frames_are_not_taken() {
        let mut a = Aligner::new(vec![0], T, 2);
        a.frame(0, frame(0, 1));
        let mut safe = frame(u64::MAX, 1);
        safe.flags = Frame::SAFE;
        a.frame(0, safe);
        a.report(report(0, &[1]));
        a.report(report(1, &[1]));
        let mut got = Vec::new();
        a.flush(|r| got.push((r.report.cycle, value(r, 0))));
        assert_eq!(got, [(0, Some(0.1)), (1, None)]);
    }
}
