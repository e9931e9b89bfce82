//! The cycle loop of the supervisor: tick, collect the done reports, close the cycle.
//!
//! Who is late and what the overrun policy makes of it is in [`crate::accounting`]; how
//! processes come and go (swaps, restarts) in [`crate::lifecycle`]. In realtime a cycle
//! whose reports are not all in when the next tick is due stays open for one more period,
//! so that a report stamped in time but delivered late (the process was preempted between
//! actuating and reporting) is not taken for a miss. Cycles are closed in order; each close
//! publishes the [`CycleReport`] the recorder writes.

use crate::accounting::{Open, Overruns, Rules};
use crate::bus::{self, Pub, Sub, Waker};
use crate::clock::{now_ns, wait_until_ns};
use crate::control::{Request, Server, Status};
use crate::frame::{CycleReport, Done, ParamSet, Tick};
use crate::graph::{Graph, Mode};
use crate::lifecycle::{Lifecycle, Report};
use crate::summary::{Latency, Summary, histogram};
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The supervisor's ports, as the cycle loop uses them.
pub(crate) struct Ports<'a> {
    /// Ticks to every node.
    pub ticks: &'a Pub<Tick>,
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

/// How a collection ended.
enum Collected {
    /// Every awaited report is in.
    Complete,
    /// The time limit passed first.
    Timeout,
    /// Lockstep: a node died in this cycle, which cannot complete; the loop goes on with
    /// the next one once the node is back.
    Crashed,
    /// A node failed for good, or a stop was requested.
    Aborted(Option<String>),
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

/// The state of the cycle loop.
pub(crate) struct Cycles<'a> {
    graph: &'a Graph,
    ports: Ports<'a>,
    stops: Stops<'a>,
    control: Option<&'a Server>,
    /// The processes of the run.
    pub life: Lifecycle,
    recorder: Vec<bool>,
    wake_on_tick: Vec<bool>,
    lockstep: bool,
    period: u64,
    deadline: u64,
    hang_ns: u64,
    rules: Rules,
    overruns: Overruns,
    names: Vec<String>,
    hist: hdrhistogram::Histogram<u64>,
    /// Per node: wake-up after the cycle start and compute time, ns.
    node_hists: Vec<(hdrhistogram::Histogram<u64>, hdrhistogram::Histogram<u64>)>,
    warned: u32,
    t_start: u64,
    last_cycle: u64,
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
}

impl<'a> Cycles<'a> {
    /// Prepares the loop for `graph`.
    pub fn new(
        graph: &'a Graph,
        ports: Ports<'a>,
        stops: Stops<'a>,
        control: Option<&'a Server>,
        life: Lifecycle,
        instance: &str,
    ) -> Cycles<'a> {
        let lockstep = graph.spec.mode == Mode::Lockstep;
        Cycles {
            graph,
            ports,
            stops,
            control,
            life,
            recorder: graph.nodes.iter().map(|n| n.is_recorder()).collect(),
            // A node that needs a frame of this cycle is woken by its producer (and then
            // finds the tick too): waking it with the tick as well only costs a switch.
            wake_on_tick: graph
                .nodes
                .iter()
                .map(|n| {
                    !n.is_recorder()
                        && (n.is_driver()
                            || n.inputs
                                .iter()
                                .all(|i| i.source.as_ref().is_none_or(|s| s.delay > 0)))
                })
                .collect(),
            lockstep,
            period: graph.period_ns(),
            deadline: graph.deadline_ns(),
            hang_ns: (graph.spec.startup_timeout * 1e9) as u64,
            rules: Rules::new(graph),
            overruns: Overruns::new(graph),
            names: graph.nodes.iter().map(|n| n.name.clone()).collect(),
            hist: histogram(),
            node_hists: graph
                .nodes
                .iter()
                .map(|_| (histogram(), histogram()))
                .collect(),
            warned: 0,
            t_start: now_ns(),
            last_cycle: 0,
            summary: Summary {
                instance: instance.to_string(),
                mode: if lockstep { "lockstep" } else { "realtime" }.into(),
                misses: graph
                    .nodes
                    .iter()
                    .filter(|n| !n.is_recorder())
                    .map(|n| (n.name.clone(), 0))
                    .collect(),
                ..Summary::default()
            },
            quiet: false,
            last_exit_poll: 0,
            replay_sets: Default::default(),
            params: graph.nodes.iter().map(|_| None).collect(),
        }
    }

    /// Runs the cycles until the graph's length, a stop request or a failure. Returns the
    /// failure, if any, and the number of ticks sent.
    pub fn run(&mut self, status: bool) -> (Option<String>, u64) {
        let total = self.graph.cycles();
        let spin_ns = self.graph.spec.wait.timer_spin_ns();
        let bar = if status {
            crate::progress::Progress::new(total, "cycles")
        } else {
            crate::progress::Progress::hidden()
        };
        self.t_start = now_ns() + 500_000;
        let mut last_status = now_ns();
        let mut last_snapshot = 0u64;
        let mut pending: Option<Open> = None;
        let mut failure: Option<String> = None;
        let mut k = 0u64;
        self.snapshot();
        while total.is_none_or(|t| k < t) && !self.stops.requested() {
            if let Some(c) = self.control {
                while let Ok((req, reply)) = c.requests.try_recv() {
                    match req {
                        Request::Swap(r) => self.life.request_swap(r, reply, k),
                        Request::Set(r) => {
                            // The change takes effect in a cycle every node sees it before:
                            // lockstep publishes it before the next tick; realtime leaves a
                            // period on top of the one under way.
                            let at = if self.lockstep { k } else { k + 2 };
                            let _ = reply.send(self.set(&r.node, r.param, r.value, at));
                        }
                        _ => {
                            let _ = reply.send(crate::control::Reply::error("not for the loop"));
                        }
                    }
                }
            }
            while self.replay_sets.front().is_some_and(|e| e.cycle <= k) {
                let e = self.replay_sets.pop_front().expect("checked");
                let r = self.set(&e.node, e.index, e.value, e.cycle);
                if let Some(why) = r.error {
                    failure = Some(format!(
                        "replaying {}.{} = {}: {why}",
                        e.node, e.param, e.value
                    ));
                }
            }
            if failure.is_some() {
                break;
            }
            if let Some(f) = self.life.before_tick(k, self.ports.dones, self.ports.waker) {
                failure = Some(f);
                break;
            }
            self.send_replies();
            // Realtime: a supervisor that wakes more than a period late (stopped, starved)
            // does not run the cycles it missed back to back: it skips to the next period
            // boundary, and the skipped cycles keep their numbers (model time k·T follows
            // the wall clock).
            let mut skipped = 0u64;
            if !self.lockstep {
                let now = now_ns();
                let due = self.t_start + k * self.period;
                if now > due + self.period {
                    let next = (now - self.t_start) / self.period + 1;
                    let next = total.map_or(next, |t| next.min(t));
                    skipped = next - k;
                    k = next;
                    if let Some(t) = total
                        && k >= t
                    {
                        // The stall ran past the run's last cycle: the skipped tail has no
                        // row after it to say so, the summary counts it all the same (a
                        // run of N cycles accounts for N, run or skipped).
                        self.summary.skipped_cycles += skipped;
                        self.summary.cycles = self.summary.cycles.max(t);
                        break;
                    }
                }
            }
            let t_k = if self.lockstep {
                now_ns()
            } else {
                self.t_start + k * self.period
            };
            if !self.lockstep {
                wait_until_ns(t_k, spin_ns);
            }
            if let Err(e) = self.tick(k, t_k) {
                failure = Some(format!("{e:#}"));
                break;
            }
            self.last_cycle = k;
            k += 1;
            let mut open = Open::new(k - 1, t_k);
            open.skipped = skipped.min(u32::MAX as u64) as u32;
            // Realtime: stop collecting a quarter period before the next tick, so that the
            // bookkeeping (closing the cycle, control requests, swaps) is done by then and
            // the next tick leaves at its time, as the timer alone would send it. Reports
            // that come later are collected with the next cycle's.
            let limit = if self.lockstep {
                now_ns() + self.hang_ns
            } else {
                t_k + self.period - self.period / 4
            };
            let collected = self.collect(&mut open, pending.as_mut(), limit, false);
            if let Collected::Aborted(why) = collected {
                failure = why;
                break;
            }
            if let Some(p) = pending.take() {
                failure = self.close(p);
            }
            match collected {
                Collected::Timeout if self.lockstep => {
                    failure = Some(self.hang_message(&open));
                }
                Collected::Timeout | Collected::Crashed => pending = Some(open),
                _ => {
                    let cycle = open.k;
                    failure = failure.or(self.close(open));
                    if self.lockstep && failure.is_none() {
                        failure = self.await_recorders(cycle);
                    }
                }
            }
            if failure.is_some() {
                break;
            }
            let now = now_ns();
            if self.control.is_some() && now - last_snapshot > 50_000_000 {
                last_snapshot = now;
                self.snapshot();
            }
            if bar.is_shown() && now - last_status > 100_000_000 {
                last_status = now;
                let wall = (now - self.t_start) as f64 * 1e-9;
                bar.set(k);
                bar.message(format!(
                    "{:.0}/s, {} missed, worst {:.0} µs,",
                    k as f64 / wall.max(1e-9),
                    self.summary.missed_cycles,
                    self.hist.max() as f64 / 1e3
                ));
            }
        }
        self.send_replies();
        if let Some(mut p) = pending.take() {
            // The last cycle still open: its reports get one more period.
            let limit = now_ns() + self.period;
            let _ = self.collect(&mut p, None, limit, false);
            failure = failure.or(self.close(p));
        }
        bar.finish();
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
        s.ended = match (&failure, signal) {
            (Some(f), _) => f.clone(),
            (None, libc::SIGINT) => "SIGINT".into(),
            (None, libc::SIGTERM) => "SIGTERM".into(),
            (None, _) if self.stops.requested() => "stopped".into(),
            (None, _) => "completed".into(),
        };
        (failure, k)
    }

    /// Announces that tunable `param` of node `node` takes `value` from cycle `at` on: tells
    /// the node, records the value and logs the change.
    fn set(&mut self, node: &str, param: usize, value: f64, at: u64) -> crate::control::Reply {
        use crate::control::{Reply, SetDone};
        let Some(i) = self.life.index(node) else {
            return Reply::error(format!("no node `{node}` in this run"));
        };
        if self.params[i].is_none() {
            match self
                .ports
                .bus
                .publisher::<ParamSet>(&format!("param/{node}"))
            {
                Ok(p) => {
                    bus::connect(&p);
                    self.params[i] = Some(p);
                }
                Err(e) => return Reply::error(format!("{e:#}")),
            }
        }
        let Some(name) = self.life.set_param(i, param, value) else {
            return Reply::error(format!("node `{node}` has no parameter #{param}"));
        };
        let msg = ParamSet {
            at_cycle: at,
            value,
            param: param as u32,
            reserved: 0,
        };
        if let Err(e) = bus::send(self.params[i].as_ref().expect("made above"), msg) {
            return Reply::error(format!("{e:#}"));
        }
        if let Some(log) = self.life.log() {
            let entry = crate::swaplog::LogEntry::Set(crate::swaplog::SetEntry {
                node: node.to_string(),
                param: name.clone(),
                index: param,
                value,
                cycle: at,
            });
            if let Err(e) = crate::swaplog::append(log, &entry) {
                eprintln!("warning: {e:#}");
            }
        }
        // `hil get` reads the status: let it see the new value at once.
        self.snapshot();
        let mut r = Reply::ok();
        r.set = Some(SetDone {
            node: node.to_string(),
            param: name,
            value,
            cycle: at,
        });
        r
    }

    /// Sends the replies of swaps that ended, after the status shows their outcome (a
    /// client that asks for the status next sees what it was told).
    fn send_replies(&mut self) {
        let replies = self.life.replies();
        if replies.is_empty() {
            return;
        }
        self.snapshot();
        for (to, reply) in replies {
            let _ = to.send(reply);
        }
    }

    /// Writes the status the control plane serves.
    fn snapshot(&self) {
        let Some(c) = self.control else { return };
        let s = Status {
            instance: self.summary.instance.clone(),
            graph: self.graph.file.display().to_string(),
            pid: std::process::id(),
            mode: self.summary.mode.clone(),
            rate_hz: self.graph.spec.rate_hz,
            cycle: self.last_cycle,
            missed_cycles: self.summary.missed_cycles,
            fallback_cycles: self.summary.fallback_cycles,
            uptime_s: now_ns().saturating_sub(self.t_start) as f64 * 1e-9,
            nodes: self.life.status(&self.summary.misses),
            // Filled by the control thread from the drivers' trips when it answers.
            trips: Vec::new(),
        };
        if let Ok(mut g) = c.status.lock() {
            *g = s;
        }
    }

    /// Publishes tick `k` (cycle start `t_k`) and wakes the nodes that wait for it.
    fn tick(&self, k: u64, t_k: u64) -> Result<()> {
        let mut generations = self.life.gens;
        if self.lockstep {
            // Lockstep has no deadline to end a wait: a node that is down is announced as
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
            t_ns: k * self.period,
            deadline_ns: if self.lockstep {
                0
            } else {
                t_k + self.deadline
            },
            period_ns: self.period,
            command: Tick::RUN,
            reserved: 0,
            generations,
        };
        bus::send(self.ports.ticks, tick)?;
        for (w, _) in self
            .ports
            .wakes
            .iter()
            .zip(&self.wake_on_tick)
            .filter(|(_, on)| **on)
        {
            bus::wake(w);
        }
        Ok(())
    }

    /// Collects reports into `open` (and the still open previous cycle) until every node
    /// has reported on `open` (the recorders only with `recorders`), or `limit` passes.
    fn collect(
        &mut self,
        open: &mut Open,
        mut previous: Option<&mut Open>,
        limit: u64,
        recorders: bool,
    ) -> Collected {
        if !self.lockstep {
            // In realtime nothing the nodes send needs the supervisor before `limit` (a
            // failure report wakes it): it sleeps at once, and the driver it has just woken,
            // queued on its core, runs at once. The reports are drained afterwards.
            self.ports.waker.sleep_until(limit);
        }
        let n = self.graph.nodes.len();
        let mut failed: Option<(usize, u64)> = None;
        let mut exited: Option<String> = None;
        let mut crashed = false;
        let mut last_poll = self.last_exit_poll;
        let instance = self.summary.instance.clone();
        let life = &mut self.life;
        let (dones, waker) = (self.ports.dones, self.ports.waker);
        let (recorder, stops, lockstep) = (&self.recorder, &self.stops, self.lockstep);
        let node_hists = &mut self.node_hists;
        // In realtime the nodes do not wake the supervisor: its wait for reports is a
        // sleep until `limit`, and spinning there would take a core from the nodes.
        let wait = if lockstep {
            self.graph.spec.wait
        } else {
            crate::wait::WaitStrategy::Block
        };
        let complete = wait.wait(waker, Some(limit), || {
            let _ = bus::drain(dones, |d| {
                let i = d.node as usize;
                if i >= n {
                    return;
                }
                if life.report(&d) == Report::Other {
                    if d.flags == 0
                        && d.cycle == open.k
                        && life.awaited_shadow(i, d.cycle) == Some(d.generation)
                    {
                        open.shadow[i] = true;
                    }
                    return;
                }
                if d.flags & Done::FAILED != 0 {
                    failed = Some((i, d.cycle));
                    return;
                }
                let target = if d.cycle == open.k {
                    Some(&mut *open)
                } else {
                    previous.as_deref_mut().filter(|p| p.k == d.cycle)
                };
                if let Some(o) = target {
                    o.done_at[i] = d.stamp_ns.max(1);
                    o.mask[i] = d.fallback_mask;
                    o.phase[i] = d.fallback_phase;
                    if d.woke_ns != 0 {
                        let (wake, busy) = &mut node_hists[i];
                        wake.saturating_record(d.woke_ns.saturating_sub(o.t_k).max(1));
                        busy.saturating_record(d.busy_ns.max(1));
                    }
                }
            });
            if let Some((i, cycle)) = failed.take() {
                let cause = crate::process::failure_cause(
                    &instance,
                    &life_name(life, i),
                    life.gens.active(i, cycle),
                );
                match life.crashed(i, cycle, cause) {
                    Some(f) => exited = Some(f),
                    None => crashed = true,
                }
            }
            let now = now_ns();
            if now.saturating_sub(last_poll) > 2_000_000 {
                last_poll = now;
                let down_before: Vec<bool> = (0..n).map(|i| life.is_down(i)).collect();
                if let Some(f) = life.poll_exits(open.k) {
                    exited = Some(f);
                }
                crashed |= (0..n).any(|i| life.is_down(i) && !down_before[i]);
            }
            let all = (0..n).all(|i| {
                (open.done_at[i] != 0 || (recorder[i] && !recorders) || life.is_down(i))
                    && (recorders || life.awaited_shadow(i, open.k).is_none() || open.shadow[i])
            });
            all || exited.is_some() || (crashed && lockstep) || stops.requested()
        });
        self.last_exit_poll = last_poll;
        if let Some(f) = exited {
            return Collected::Aborted(Some(f));
        }
        if crashed {
            self.ports.bus.cleanup_dead();
            if self.lockstep {
                return Collected::Crashed;
            }
        }
        if self.stops.requested() {
            return Collected::Aborted(None);
        }
        if complete {
            Collected::Complete
        } else {
            Collected::Timeout
        }
    }

    fn hang_message(&self, open: &Open) -> String {
        let late: Vec<_> = (0..self.graph.nodes.len())
            .filter(|&i| open.done_at[i] == 0 && !self.recorder[i])
            .map(|i| format!("`{}`", self.graph.nodes[i].name))
            .collect();
        format!(
            "node {} did not finish cycle {} within {} s",
            late.join(", "),
            open.k,
            self.graph.spec.startup_timeout
        )
    }

    /// Closes a cycle: misses, fallback, latency, the report for the recorder, the overrun
    /// policy. Returns the failure the policy calls for.
    fn close(&mut self, o: Open) -> Option<String> {
        let (k, t_k, deadline) = (o.k, o.t_k, self.deadline);
        let verdict = self.rules.judge(&o);
        for l in self.rules.latencies(&o) {
            self.hist.saturating_record(l);
        }
        for i in 0..self.graph.nodes.len() {
            if o.done_at[i] != 0 {
                self.life.latency(i, o.done_at[i].saturating_sub(t_k));
            }
        }
        self.life.closed(k, t_k);
        let miss_mask = verdict.miss_mask;
        let report = CycleReport {
            cycle: k,
            t_ns: k * self.period,
            miss_mask,
            fallback: verdict.phase,
            skipped: o.skipped,
            generations: self.life.gens.resolved(k),
        };
        if let Err(e) = bus::send(self.ports.reports, report) {
            return Some(format!("{e:#}"));
        }
        // Lockstep waits for the recorders row by row; in realtime they poll and write in
        // batches, off the critical path, instead of competing for a core every cycle.
        if self.lockstep {
            for (i, w) in self.ports.wakes.iter().enumerate() {
                if self.recorder[i] {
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

    /// Lockstep: waits until every recorder has written row `k`.
    fn await_recorders(&mut self, k: u64) -> Option<String> {
        if !self.recorder.iter().any(|&r| r) {
            return None;
        }
        let n = self.graph.nodes.len();
        let mut open = Open::new(k, 0);
        // Only the recorders are awaited: mark everyone else as in.
        for i in (0..n).filter(|&i| !self.recorder[i]) {
            open.done_at[i] = 1;
        }
        let limit = now_ns() + self.hang_ns;
        match self.collect(&mut open, None, limit, true) {
            Collected::Complete | Collected::Crashed => None,
            Collected::Aborted(why) => why,
            Collected::Timeout => Some(format!(
                "the recorder did not write cycle {k} within {} s",
                self.graph.spec.startup_timeout
            )),
        }
    }
}

fn life_name(life: &Lifecycle, i: usize) -> String {
    life.name(i).to_string()
}
