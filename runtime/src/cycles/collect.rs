//! The collection of a cycle's reports: every node's done report (and, in lockstep, the
//! recorders' acknowledgements), the failures and exits found on the way.

use super::Cycles;
use crate::accounting::Open;
use crate::bus;
use crate::clock::now_ns;
use crate::error::RunError;
use crate::frame::Done;
use crate::lifecycle::{Lifecycle, Report};

/// The most reports kept for cycles not yet opened (a few cycles of every node).
const MAX_EARLY: usize = 4 * crate::frame::MAX_NODES;

/// How a collection ended.
pub(super) enum Collected {
    /// Every awaited report is in.
    Complete,
    /// The time limit passed first.
    Timeout,
    /// Lockstep: a node died in this cycle, which cannot complete; the loop goes on with
    /// the next one once the node is back.
    Crashed,
    /// A node failed for good, or a stop was requested.
    Aborted(Option<RunError>),
}

impl Cycles<'_> {
    /// Collects reports into `open` (and the still open previous cycle) until every node
    /// has reported on `open` (the recorders only with `recorders`), or `limit` passes.
    pub(super) fn collect(
        &mut self,
        open: &mut Open,
        mut previous: Option<&mut Open>,
        limit: u64,
        recorders: bool,
    ) -> Collected {
        if !self.pacing.reports_wake_supervisor() {
            // Nothing the nodes send needs the supervisor before `limit` (a failure report
            // wakes it): it sleeps at once, and the driver it has just woken, queued on its
            // core, runs at once. The reports are drained afterwards.
            self.ports.waker.sleep_until(limit);
        }
        let n = self.graph.nodes.len();
        let mut failed: Option<(usize, u64)> = None;
        let mut exited: Option<RunError> = None;
        let mut crashed = false;
        let mut last_poll = self.last_exit_poll;
        let instance = self.summary.instance.clone();
        let life = &mut self.life;
        let (dones, waker) = (self.ports.dones, self.ports.waker);
        let (recorder, stops) = (&self.schedule.recorder, &self.stops);
        // Lockstep: a cycle in which a node crashed cannot complete.
        let gives_up = self.pacing.waits_for_every_node();
        let node_hists = &mut self.node_hists;
        // Where the nodes do not wake the supervisor, its wait for reports is a sleep until
        // `limit`: spinning there would take a core from the nodes.
        let wait = self.pacing.report_wait(self.graph.spec.wait);
        // Driver-clocked, a driver starts a cycle on its own clock: its reports (and its
        // consumers') may come before the supervisor, running late, has opened the cycle.
        // They wait in `early`, already told to the lifecycle, for the cycle's collection.
        // (`inbox` keeps its capacity from poll to poll: no allocation on the cycle path.)
        let (early, inbox) = (&mut self.early, &mut self.inbox);
        let complete = wait.wait(waker, Some(limit), || {
            inbox.append(early);
            let _ = bus::drain(dones, |d| inbox.push((d, None)));
            for (d, told) in inbox.drain(..) {
                let i = d.node as usize;
                if i >= n {
                    continue;
                }
                let report = match told {
                    Some(r) => r,
                    None => life.report(&d),
                };
                if d.flags == 0 && d.cycle > open.k {
                    if early.len() < MAX_EARLY {
                        early.push((d, Some(report)));
                    }
                    continue;
                }
                if report == Report::Other {
                    if d.flags == 0
                        && d.cycle == open.k
                        && life.awaited_shadow(i, d.cycle) == Some(d.generation)
                    {
                        open.shadow[i] = true;
                    }
                    continue;
                }
                if d.flags & Done::FAILED != 0 {
                    failed = Some((i, d.cycle));
                    continue;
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
            }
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
            all || exited.is_some() || (crashed && gives_up) || stops.requested()
        });
        self.last_exit_poll = last_poll;
        if let Some(f) = exited {
            return Collected::Aborted(Some(f));
        }
        if crashed {
            self.ports.bus.cleanup_dead();
            if gives_up {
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

    pub(super) fn hang_message(&self, open: &Open) -> String {
        let late: Vec<_> = (0..self.graph.nodes.len())
            .filter(|&i| open.done_at[i] == 0 && !self.schedule.recorder[i])
            .map(|i| format!("`{}`", self.graph.nodes[i].name))
            .collect();
        format!(
            "node {} did not finish cycle {} within {} s",
            late.join(", "),
            open.k,
            self.graph.spec.startup_timeout
        )
    }

    /// Lockstep: waits until every recorder has written row `k`.
    pub(super) fn await_recorders(&mut self, k: u64) -> Option<RunError> {
        if !self.schedule.has_recorders() {
            return None;
        }
        let n = self.graph.nodes.len();
        let mut open = Open::new(k, 0);
        // Only the recorders are awaited: mark everyone else as in.
        for i in (0..n).filter(|&i| !self.schedule.recorder[i]) {
            open.done_at[i] = 1;
        }
        let limit = self.pacing.collect_until(0, now_ns());
        match self.collect(&mut open, None, limit, true) {
            Collected::Complete | Collected::Crashed => None,
            Collected::Aborted(why) => why,
            Collected::Timeout => Some(RunError::NodeFailed(format!(
                "the recorder did not write cycle {k} within {} s",
                self.graph.spec.startup_timeout
            ))),
        }
    }
}

fn life_name(life: &Lifecycle, i: usize) -> String {
    life.name(i).to_string()
}
