//! Hot swaps: the new generation starts in shadow, warms up ([`super::warmup`]), is
//! switched to at the cycle the tick announces, and the generation it replaced is stopped
//! [`RETIRE_AFTER`] cycles later; a swap that fails leaves the running generation as it was.

use super::cost::{Mark, Tally};
use super::{Lifecycle, RETIRE_AFTER, SWAP_TIMEOUT, Swap, Warmup};
use crate::clock::now_ns;
use crate::control::{Reply, SwapDone, SwapRequest};
use crate::error::RunError;
use crate::swaplog::{self, LogEntry, SwapEntry};
use anyhow::Result;
use std::sync::mpsc::Sender;
use std::time::Instant;

impl Lifecycle {
    /// A swap's new process whose report on `cycle` lockstep must await, by node.
    pub fn awaited_shadow(&self, node: usize, cycle: u64) -> Option<u32> {
        let s = self.slots[node].swap.as_ref()?;
        let awaited = self.pacing.waits_for_every_node()
            && s.ready
            && s.warmup.first.is_none_or(|f| cycle >= f)
            && s.switched.is_none();
        awaited.then_some(s.generation)
    }

    /// After cycle `c` (started at `t_c`, ns) closed, which `missed`, fell back
    /// (`fallback`) or came after `skipped` cycles: judges the warm-up of swaps and counts
    /// the cycle against the swaps in progress.
    pub fn closed(&mut self, c: u64, t_c: u64, missed: bool, fallback: bool, skipped: u32) {
        let pacing = &self.pacing;
        for slot in &mut self.slots {
            let Some(s) = &mut slot.swap else { continue };
            let judging = s.switched.is_none() && s.forced_switch.is_none();
            s.warmup
                .closed(c, judging, |stamp| pacing.in_time(stamp, t_c));
            s.cost.closed(c, t_c, missed, fallback, skipped);
        }
        let mut i = 0;
        while i < self.retiring.len() {
            if self.retiring[i].closed(c, t_c, missed, fallback, skipped) {
                let done = self.retiring.remove(i);
                self.costs.push(done.cost());
            } else {
                i += 1;
            }
        }
    }

    /// The replaced generation `generation` of node `name` was reaped at `t_ns`.
    pub(super) fn replaced_exited(&mut self, name: &str, generation: u32, t_ns: u64) {
        let period = self.period_ns;
        if let Some(t) = self
            .retiring
            .iter_mut()
            .find(|t| t.replaces(name, generation))
        {
            t.exited(t_ns, period);
        }
    }

    /// Takes a swap request at cycle `k` (the next to be ticked).
    pub fn request_swap(&mut self, req: SwapRequest, reply: Sender<Reply>, k: u64) {
        let Some(i) = self.slots.iter().position(|s| s.info.name == req.node) else {
            let _ = reply.send(Reply::error(format!("no node `{}` in this run", req.node)));
            return;
        };
        if let Err(why) = self.swappable(i) {
            let _ = reply.send(Reply::error(why));
            return;
        }
        if let Err(e) = self.begin_swap(i, req, Some(reply), k, None)
            && let Some(r) = self.slots[i].swap.take().and_then(|s| s.reply)
        {
            let _ = r.send(Reply::error(format!("{e:#}")));
        }
    }

    pub(super) fn swappable(&self, i: usize) -> std::result::Result<(), String> {
        let s = &self.slots[i];
        let name = &s.info.name;
        if !s.info.role.eq(&crate::kind::Role::Compute) {
            return Err(format!(
                "node `{name}` is a {:?}: only nodes that compute can be swapped",
                s.info.role
            ));
        }
        if s.swap.is_some() || s.retire.is_some() {
            return Err(format!("node `{name}` is being swapped already"));
        }
        if s.down.is_some() || s.stopped {
            return Err(format!(
                "node `{name}` is down (it crashed); swap it once it runs"
            ));
        }
        Ok(())
    }

    pub(super) fn begin_swap(
        &mut self,
        i: usize,
        req: SwapRequest,
        reply: Option<Sender<Reply>>,
        k: u64,
        forced: Option<&SwapEntry>,
    ) -> Result<()> {
        let slot = &mut self.slots[i];
        // A replay numbers the generation as the log does (a refused swap of the logged
        // run took a number too), so that the traces' generation columns agree.
        let generation = forced.map_or(slot.next_generation, |e| {
            e.generation.max(slot.next_generation)
        });
        slot.next_generation = generation + 1;
        let mut info = slot.info.clone();
        info.config = req.config.clone();
        info.launch = req.launch.clone();
        info.params = req.params.clone();
        info.tunables = req.tunables.clone();
        let first = (self.pacing.waits_for_every_node() || forced.is_some()).then_some(k);
        let cost = Tally::new(&slot.info.name, generation, now_ns());
        slot.swap = Some(Swap {
            request: req,
            info: info.clone(),
            generation,
            reply,
            started: Instant::now(),
            ready: false,
            warmup: Warmup::starting_at(first),
            forced_switch: forced.map(|e| e.cycle),
            switched: None,
            cost,
        });
        if !self.order_standby(i, &info, generation, first)? {
            let c = self.spawner.spawn(&info, generation, first, true, true)?;
            self.procs.push(c);
        }
        if let Some(s) = &mut self.slots[i].swap {
            s.cost.mark(Mark::Spawned, now_ns());
        }
        Ok(())
    }

    /// Fails the swap of node `i` with `why`; the old generation runs on.
    pub(super) fn fail_swap(&mut self, i: usize, why: String) {
        let Some(s) = self.slots[i].swap.take() else {
            return;
        };
        let name = self.slots[i].info.name.clone();
        if let Some(c) = self.proc(i, s.generation) {
            c.settled = true;
            c.signal(libc::SIGTERM);
        }
        self.forget_entry(i, s.generation);
        eprintln!(
            "warning: swap of node `{name}` failed: {why}; generation {} runs on",
            self.gens.current[i]
        );
        if let Some(r) = s.reply {
            let reply = Reply::error(format!(
                "swap of node `{name}` failed: {why}; the running generation is untouched"
            ));
            self.outbox.push((r, reply));
        }
    }

    /// Starts the replayed swaps whose warm-up starts by cycle `k`.
    pub(super) fn start_replayed_swaps(&mut self, k: u64) -> Option<RunError> {
        while self.replay.front().is_some_and(|e| e.warmup_start <= k) {
            let e = self.replay.pop_front().expect("checked");
            let Some(i) = self.slots.iter().position(|s| s.info.name == e.node) else {
                return Some(RunError::NodeFailed(format!(
                    "the swap log names no node `{}` of this graph",
                    e.node
                )));
            };
            if let Err(err) = self.begin_swap(i, e.request(), None, k, Some(&e)) {
                return Some(RunError::NodeFailed(format!(
                    "replaying the swap of `{}`: {err:#}",
                    e.node
                )));
            }
        }
        None
    }

    /// Switches at cycle `k` the swaps that have warmed up (or that the replayed log
    /// switches there); fails those that cannot warm up.
    pub(super) fn advance_swaps(&mut self, k: u64) {
        for i in 0..self.slots.len() {
            let Some(s) = &self.slots[i].swap else {
                continue;
            };
            if s.switched.is_some() {
                continue;
            }
            let warm = match s.forced_switch {
                Some(at) => k >= at,
                None => s.ready && s.warmup.is_warm(s.request.warmup),
            };
            if warm {
                let (generation, blend) = (s.generation, s.request.blend);
                self.gens.switch(i, generation, k, blend);
                let old = self.gens.previous[i];
                let slot = &mut self.slots[i];
                slot.retire = Some((old, k + blend as u64 + 1 + RETIRE_AFTER));
                if let Some(s) = &mut slot.swap {
                    s.switched = Some(k);
                    s.cost.cycle = Some(k);
                    s.cost.old = Some(old);
                }
                continue;
            }
            if s.warmup.is_hopeless() {
                let why = format!(
                    "its new process missed its deadline {} times in warm-up",
                    s.warmup.misses
                );
                self.fail_swap(i, why);
            } else if s.started.elapsed() > SWAP_TIMEOUT {
                let why = if s.ready {
                    format!(
                        "no clean warm-up of {} cycles within {} s",
                        s.request.warmup,
                        SWAP_TIMEOUT.as_secs()
                    )
                } else {
                    format!(
                        "its new process did not come up within {} s",
                        SWAP_TIMEOUT.as_secs()
                    )
                };
                self.fail_swap(i, why);
            }
        }
    }

    /// Stops the generations that swaps replaced once their last cycle has begun (by
    /// cycle `k`), logs the swaps and holds their replies.
    pub(super) fn retire_replaced(&mut self, k: u64) {
        for i in 0..self.slots.len() {
            let Some((old, at)) = self.slots[i].retire else {
                continue;
            };
            if k < at {
                continue;
            }
            let stopped_at = now_ns();
            // Back to standby (it keeps its ports: no exit, nothing to wait for), or stopped.
            let mut gone = self.order_back(i, old);
            if !gone && let Some(c) = self.proc(i, old) {
                c.settled = true;
                c.deprioritize();
                c.signal(libc::SIGTERM);
                gone = c.status.is_some();
            } else if !gone {
                gone = true;
            }
            self.forget_entry(i, old);
            let slot = &mut self.slots[i];
            slot.retire = None;
            slot.activated = Instant::now();
            let Some(s) = slot.swap.take() else { continue };
            let mut cost = s.cost;
            cost.mark(Mark::Retired, stopped_at);
            if gone {
                cost.exited(stopped_at, self.period_ns);
            }
            self.retiring.push(cost);
            slot.info = s.info.clone();
            let done = SwapDone {
                node: slot.info.name.clone(),
                generation: s.generation,
                warmup_start: s.warmup.history_start().unwrap_or(k),
                cycle: s.switched.unwrap_or(k),
                seconds: s.started.elapsed().as_secs_f64(),
            };
            if let Some(log) = &self.swap_log {
                let entry = SwapEntry {
                    node: done.node.clone(),
                    spec: s.request.spec.clone(),
                    generation: done.generation,
                    warmup_start: done.warmup_start,
                    cycle: done.cycle,
                    blend: s.request.blend,
                    config: s.info.config.clone(),
                    launch: s.info.launch.clone(),
                    params: s.info.params.clone(),
                    tunables: s.info.tunables.clone(),
                };
                if let Err(e) = swaplog::append(log, &LogEntry::Swap(entry)) {
                    eprintln!("warning: {e:#}");
                }
            }
            if let Some(r) = s.reply {
                let mut reply = Reply::ok();
                reply.swap = Some(done);
                self.outbox.push((r, reply));
            }
        }
    }
}
