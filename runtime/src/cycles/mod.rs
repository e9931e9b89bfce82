//! The cycle loop of the supervisor: tick, collect the done reports, close the cycle.
//!
//! When cycles start and who is woken comes from the run's [`Schedule`]; how they are
//! paced (wall clock or lockstep) from its [`Pacing`]. Who is late and what the overrun
//! policy makes of it is in [`crate::accounting`]; how processes come and go (swaps,
//! restarts) in [`crate::lifecycle`]; the control requests the loop serves between cycles
//! in `requests.rs`, the collection of reports in `collect.rs`. In realtime a cycle whose
//! reports are not all in when the next tick is due stays open for one more period, so
//! that a report stamped in time but delivered late (the process was preempted between
//! actuating and reporting) is not taken for a miss. Cycles are closed in order; each
//! close publishes the [`CycleReport`] the recorder writes.

mod collect;
mod requests;

use crate::accounting::{Open, Overruns, Rules};
use crate::bus::{self, Pub, Sub, Waker};
use crate::clock::now_ns;
use crate::control::Server;
use crate::error::RunError;
use crate::frame::{CycleReport, Done, ParamSet, Tick};
use crate::graph::Graph;
use crate::lifecycle::Lifecycle;
use crate::pacing::{Late, Pacing};
use crate::progress::Progress;
use crate::schedule::Schedule;
use crate::summary::{Latency, Summary, histogram};
use anyhow::Result;
use collect::Collected;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The supervisor's ports, as the cycle loop uses them.
pub(crate) struct Ports<'a> {
    /// Ticks to every node.
    pub ticks: &'a Pub<Tick>,
    /// Driver-clocked: the cycles' announcements to the drivers, instead of ticks.
    pub announce: Option<&'a Pub<Tick>>,
    /// Done reports from every node.
    pub dones: &'a Sub<Done>,
    /// Cycle reports to the recorders.
    pub reports: &'a Pub<CycleReport>,
    /// The supervisor's own wake-up.
    pub waker: &'a Waker,
    /// Wake-ups of the nodes, by index.
    pub wakes: &'a [Notifier<ipc::Service>],
    /// The bus, to clean up after dead processes.
    pub bus: &'a bus::Bus,
}

/// Why the loop stops early.
pub(crate) struct Stops<'a> {
    /// The signal that asked to stop (SIGINT, SIGTERM), 0 for none.
    pub signal: &'a AtomicUsize,
    /// `hil stop`: a planned end.
    pub planned: Option<&'a AtomicBool>,
}

impl Stops<'_> {
    fn requested(&self) -> bool {
        self.signal.load(Ordering::Relaxed) != 0
            || self.planned.is_some_and(|p| p.load(Ordering::Relaxed))
    }
}

/// A cycle that ends the loop: `Some` failure, or `None` for a regular end (a stop, or a
/// stall that skipped the run's last cycles).
type End = ControlFlow<Option<RunError>>;

/// The state of the cycle loop.
pub(crate) struct Cycles<'a> {
    graph: &'a Graph,
    schedule: Schedule,
    pacing: Box<dyn Pacing>,
    ports: Ports<'a>,
    stops: Stops<'a>,
    control: Option<&'a Server>,
    /// The processes of the run.
    pub life: Lifecycle,
    rules: Rules,
    overruns: Overruns,
    names: Vec<String>,
    hist: hdrhistogram::Histogram<u64>,
    /// The same latencies in the live status's bins.
    live: crate::summary::LiveLatency,
    /// Per node: wake-up after the cycle start and compute time, ns.
    node_hists: Vec<(hdrhistogram::Histogram<u64>, hdrhistogram::Histogram<u64>)>,
    warned: u32,
    t_start: u64,
    last_cycle: u64,
    /// The cycle still open (realtime: its reports get one more period).
    pending: Option<Open>,
    /// What the run has done so far.
    pub summary: Summary,
    /// No warning per missed deadline.
    pub quiet: bool,
    /// When the processes were last polled for exits, ns (every 2 ms across cycles: a
    /// killed node is found within about a cycle whatever the cycles take).
    last_exit_poll: u64,
    /// Parameter changes to replay (`--swaps`), in the order of their cycles.
    pub replay_sets: std::collections::VecDeque<crate::swaplog::SetEntry>,
    /// Publishers of parameter changes, by node index (made when first needed).
    params: Vec<Option<Pub<ParamSet>>>,
    /// Driver-clocked, per node: a driver that reported the last cycle closed, and so
    /// keeps its own clock (its announcement wakes it no more).
    clocked: Vec<bool>,
    /// Reports of cycles not yet opened (driver-clocked), with what the lifecycle made of
    /// them.
    early: Vec<(Done, Option<crate::lifecycle::Report>)>,
    /// The reports a collection is going through (kept for its capacity).
    inbox: Vec<(Done, Option<crate::lifecycle::Report>)>,
}

impl<'a> Cycles<'a> {
    /// Prepares the loop for `graph`, run on `schedule`.
    pub fn new(
        graph: &'a Graph,
        schedule: Schedule,
        ports: Ports<'a>,
        stops: Stops<'a>,
        control: Option<&'a Server>,
        life: Lifecycle,
        instance: &str,
    ) -> Cycles<'a> {
        let pacing = crate::pacing::of(graph);
        Cycles {
            graph,
            schedule,
            ports,
            stops,
            control,
            life,
            rules: Rules::new(graph),
            overruns: Overruns::new(graph),
            names: graph.nodes.iter().map(|n| n.name.clone()).collect(),
            hist: histogram(),
            live: crate::summary::LiveLatency::new(),
            node_hists: graph
                .nodes
                .iter()
                .map(|_| (histogram(), histogram()))
                .collect(),
            warned: 0,
            t_start: now_ns(),
            last_cycle: 0,
            pending: None,
            summary: Summary::starting(graph, instance, pacing.name()),
            pacing,
            quiet: false,
            last_exit_poll: 0,
            replay_sets: Default::default(),
            params: graph.nodes.iter().map(|_| None).collect(),
            clocked: vec![false; graph.nodes.len()],
            early: Vec::new(),
            inbox: Vec::new(),
        }
    }

    /// Runs the cycles until the graph's length, a stop request or a failure. Returns the
    /// failure, if any, and the number of ticks sent.
    pub fn run(&mut self, status: bool) -> (Option<RunError>, u64) {
        let bar = if status {
            Progress::new(self.schedule.cycles, "cycles")
        } else {
            Progress::hidden()
        };
        self.t_start = now_ns() + 500_000;
        let (mut last_status, mut last_snapshot) = (now_ns(), 0u64);
        let mut k = 0u64;
        self.snapshot();
        let mut failure = None;
        while !self.schedule.is_past_end(k) && !self.stops.requested() {
            if let ControlFlow::Break(f) = self.cycle(&mut k) {
                failure = f;
                break;
            }
            let now = now_ns();
            if self.control.is_some() && now - last_snapshot > 50_000_000 {
                last_snapshot = now;
                self.snapshot();
            }
            if bar.is_shown() && now - last_status > 100_000_000 {
                last_status = now;
                self.show_progress(&bar, k, now);
            }
        }
        self.send_replies();
        if let Some(mut p) = self.pending.take() {
            // The last cycle still open: its reports get one more period.
            let limit = now_ns() + self.schedule.period_ns;
            let _ = self.collect(&mut p, None, limit, false);
            failure = failure.or(self.close(p));
        }
        bar.finish();
        self.finish_summary(&failure);
        (failure, k)
    }

    /// One cycle: the control requests and replays due, the processes' comings and goings,
    /// then the tick of the next cycle (`k`, or later after a stall), the collection of its
    /// reports and the close of the cycles that are complete. Leaves `k` at the next cycle.
    fn cycle(&mut self, k: &mut u64) -> End {
        self.take_requests(*k);
        if let Some(f) = self.replay_sets_due(*k) {
            return End::Break(Some(f));
        }
        if let Some(f) = self
            .life
            .before_tick(*k, self.ports.dones, self.ports.waker)
        {
            return End::Break(Some(f));
        }
        self.send_replies();
        let start = self
            .pacing
            .next(self.t_start, *k, self.schedule.cycles, now_ns());
        if self.schedule.is_past_end(start.k) {
            // The stall ran past the run's last cycle: the skipped tail has no row after it
            // to say so, the summary counts it all the same (a run of N cycles accounts for
            // N, run or skipped).
            self.summary.skipped_cycles += start.skipped;
            self.summary.cycles = self.summary.cycles.max(start.k);
            *k = start.k;
            return End::Break(None);
        }
        *k = start.k;
        self.pacing.wait_start(start.t_k);
        if let Err(e) = self.tick(start.k, start.t_k) {
            return End::Break(Some(RunError::io(e)));
        }
        self.last_cycle = start.k;
        *k += 1;
        let mut open = Open::new(start.k, start.t_k);
        open.skipped = start.skipped.min(u32::MAX as u64) as u32;
        let limit = self.pacing.collect_until(start.t_k, now_ns());
        let mut pending = self.pending.take();
        let collected = self.collect(&mut open, pending.as_mut(), limit, false);
        if let Collected::Aborted(why) = collected {
            self.pending = pending;
            return End::Break(why);
        }
        let mut failure = pending.and_then(|p| self.close(p));
        match collected {
            Collected::Timeout if self.pacing.when_late() == Late::Hang => {
                failure = Some(RunError::NodeFailed(self.hang_message(&open)));
            }
            Collected::Timeout | Collected::Crashed => self.pending = Some(open),
            _ => {
                let cycle = open.k;
                failure = failure.or(self.close(open));
                if self.pacing.waits_for_every_node() && failure.is_none() {
                    failure = self.await_recorders(cycle);
                }
            }
        }
        match failure {
            Some(f) => End::Break(Some(f)),
            None => End::Continue(()),
        }
    }

    /// Shows the cycles done, the rate, the misses and the worst latency.
    fn show_progress(&self, bar: &Progress, k: u64, now: u64) {
        let wall = (now - self.t_start) as f64 * 1e-9;
        bar.set(k);
        bar.message(format!(
            "{:.0}/s, {} missed, worst {:.0} µs,",
            k as f64 / wall.max(1e-9),
            self.summary.missed_cycles,
            self.hist.max() as f64 / 1e3
        ));
    }

    /// Completes the summary at the end of the run (`failure`: what ended it, if any).
    fn finish_summary(&mut self, failure: &Option<RunError>) {
        let wall = now_ns().saturating_sub(self.t_start) as f64 * 1e-9;
        let s = &mut self.summary;
        s.wall_s = wall;
        s.rate_hz = s.cycles as f64 / wall.max(1e-9);
        s.latency = Latency::of(&self.hist);
        let h = crate::summary::Histograms {
            latency: self.hist.clone(),
            nodes: self
                .names
                .iter()
                .cloned()
                .zip(self.node_hists.clone())
                .collect(),
        };
        s.nodes = h.node_times();
        s.histograms = Some(h);
        let signal = self.stops.signal.load(Ordering::Relaxed) as i32;
        s.ended = match (failure, signal) {
            (Some(f), _) => f.to_string(),
            (None, libc::SIGINT) => "SIGINT".into(),
            (None, libc::SIGTERM) => "SIGTERM".into(),
            (None, _) if self.stops.requested() => "stopped".into(),
            (None, _) => "completed".into(),
        };
    }

    /// Publishes tick `k` (cycle start `t_k`) and wakes the nodes that wait for it;
    /// driver-clocked, announces it to the drivers (and wakes those waiting for one), who
    /// tick the cycle themselves.
    fn tick(&self, k: u64, t_k: u64) -> Result<()> {
        let mut generations = self.life.gens;
        if self.pacing.waits_for_every_node() {
            // With no deadline to end a wait, a node that is down is announced as
            // generation 0 (no process), so that its consumers apply the fallback at once
            // instead of waiting for frames that cannot come.
            for i in (0..self.graph.nodes.len()).filter(|&i| self.life.is_down(i)) {
                generations.current[i] = 0;
                generations.since[i] = 0;
                generations.blend[i] = 0;
            }
        }
        let tick = Tick {
            cycle: k,
            t_ns: self.schedule.t_ns(k),
            deadline_ns: self.pacing.tick_deadline(t_k),
            period_ns: self.schedule.period_ns,
            command: Tick::RUN,
            reserved: 0,
            generations,
        };
        bus::send(self.ports.announce.unwrap_or(self.ports.ticks), tick)?;
        let announced = self.ports.announce.is_some();
        for (i, w) in self.ports.wakes.iter().enumerate() {
            let woken = match announced {
                false => self.schedule.woken_by_tick[i],
                true => self.graph.nodes[i].is_driver() && !self.clocked[i],
            };
            if woken {
                bus::wake(w);
            }
        }
        Ok(())
    }

    /// Closes a cycle: misses, fallback, latency, the report for the recorder, the overrun
    /// policy. Returns the failure the policy calls for.
    fn close(&mut self, o: Open) -> Option<RunError> {
        let (k, t_k, deadline) = (o.k, o.t_k, self.schedule.deadline_ns);
        let verdict = self.rules.judge(&o);
        for l in self.rules.latencies(&o) {
            self.hist.saturating_record(l);
            self.live.record(l);
        }
        for i in 0..self.graph.nodes.len() {
            if o.done_at[i] != 0 {
                self.life.latency(i, o.done_at[i].saturating_sub(t_k));
            }
            self.clocked[i] = o.done_at[i] != 0;
        }
        self.life
            .closed(k, t_k, verdict.miss_mask != 0, verdict.fallback, o.skipped);
        let miss_mask = verdict.miss_mask;
        let report = CycleReport {
            cycle: k,
            t_ns: self.schedule.t_ns(k),
            miss_mask,
            fallback: verdict.phase,
            skipped: o.skipped,
            generations: self.life.gens.resolved(k),
        };
        if let Err(e) = bus::send(self.ports.reports, report) {
            return Some(RunError::io(e));
        }
        // Lockstep waits for the recorders row by row; in realtime they poll and write in
        // batches, off the critical path, instead of competing for a core every cycle.
        if self.pacing.waits_for_every_node() {
            for (i, w) in self.ports.wakes.iter().enumerate() {
                if self.schedule.recorder[i] {
                    bus::wake(w);
                }
            }
        }
        let s = &mut self.summary;
        s.cycles = s.cycles.max(k + 1);
        s.fallback_cycles += verdict.fallback as u64;
        // Counted with the row that says so: skipped cycles are in `cycles` and in the
        // trace's gaps together (a skipped tail at the end of the run: counted at the stop).
        s.skipped_cycles += o.skipped as u64;
        if miss_mask == 0 {
            return None;
        }
        s.missed_cycles += 1;
        let grace = self.overruns.in_grace(k);
        if grace {
            s.grace_misses += 1;
        }
        let mut counted = miss_mask;
        for i in (0..self.graph.nodes.len()).filter(|i| miss_mask & (1 << i) != 0) {
            let name = &self.names[i];
            *s.misses.entry(name.clone()).or_default() += 1;
            if o.done_at[i] != 0 {
                let late_us = o.done_at[i].saturating_sub(t_k + deadline) as f64 / 1e3;
                let w = s.worst_late_us.entry(name.clone()).or_insert(0.0);
                *w = w.max(late_us);
            }
            // A node that is restarting has no process to blame.
            if self.life.is_down(i) && !self.life.is_stopped(i) {
                counted &= !(1 << i);
                continue;
            }
            if grace || self.quiet || self.warned >= 10 {
                continue;
            }
            self.warned += 1;
            let late = if o.done_at[i] == 0 {
                "no report within a period after the next tick".to_string()
            } else {
                format!(
                    "done {:.1} µs after the cycle start",
                    (o.done_at[i] - t_k) as f64 / 1e3
                )
            };
            eprintln!(
                "warning: node `{name}` missed the deadline of cycle {k} ({late}; deadline {:.1} µs){}",
                deadline as f64 / 1e3,
                if self.warned == 10 {
                    "; further misses are counted in the summary"
                } else {
                    ""
                }
            );
        }
        self.overruns.count(k, counted, &self.names)
    }
}
