//! A node's process that dies: its restart within the node's budget ([`super::restarts`]),
//! the new generation's start-up (awaited in lockstep, timed out in realtime), its
//! activation, and the end of the run when the budget or the policy says so.

use super::restarts::Verdict;
use super::{Down, Lifecycle};
use crate::bus::{self, Sub, Waker};
use crate::clock::now_ns;
use crate::error::RunError;
use crate::frame::Done;
use crate::graph::RestartThen;
use crate::wait::WaitStrategy;
use std::time::{Duration, Instant};

impl Lifecycle {
    /// Starts the new generations of crashed nodes whose backoff has passed. Where every
    /// cycle waits for every node, the cycle waits for the backoff (the node's consumers
    /// would wait for its frames), and the new process begins at cycle `k`.
    pub(super) fn start_due_restarts(&mut self, k: u64) -> Option<RunError> {
        let in_step = self.pacing.waits_for_every_node();
        if in_step {
            let due = self
                .slots
                .iter()
                .filter_map(|s| s.down.as_ref())
                .filter(|d| d.generation.is_none())
                .map(|d| d.respawn_at)
                .max();
            if let Some(at) = due {
                std::thread::sleep(at.saturating_duration_since(Instant::now()));
            }
        }
        for i in 0..self.slots.len() {
            let due = self.slots[i]
                .down
                .as_ref()
                .is_some_and(|d| d.generation.is_none() && Instant::now() >= d.respawn_at);
            if due {
                let slot = &mut self.slots[i];
                let generation = slot.next_generation;
                slot.next_generation += 1;
                let first = in_step.then_some(k);
                match self
                    .spawner
                    .spawn(&slot.info, generation, first, true, false)
                {
                    Ok(c) => {
                        self.procs.push(c);
                        if let Some(d) = &mut self.slots[i].down {
                            d.generation = Some(generation);
                            d.spawned = Some(Instant::now());
                        }
                    }
                    Err(e) => return Some(RunError::io(e)),
                }
            }
        }
        None
    }

    /// The processes started for restarts and swaps: lockstep waits until they are ready;
    /// in realtime a restarted generation that is not ready within the start-up timeout
    /// failed at start-up.
    pub(super) fn check_started(
        &mut self,
        k: u64,
        dones: &Sub<Done>,
        waker: &Waker,
    ) -> Option<RunError> {
        if self.pacing.waits_for_every_node() {
            return self.await_ready(dones, waker, k);
        }
        for i in 0..self.slots.len() {
            let late = self.slots[i].down.as_ref().is_some_and(|d| {
                !d.ready
                    && d.spawned
                        .is_some_and(|t| t.elapsed() > self.startup_timeout)
            });
            if late && let Some(f) = self.restart_failed(i, self.not_ready()) {
                return Some(f);
            }
        }
        None
    }

    /// Why a restarted generation that did not come up failed.
    pub(super) fn not_ready(&self) -> String {
        format!(
            "was not ready within the start-up timeout of {} s",
            self.startup_timeout.as_secs_f64()
        )
    }

    /// Activates from cycle `k` the restarted generations that are ready.
    pub(super) fn activate_restarted(&mut self, k: u64) {
        for i in 0..self.slots.len() {
            let ready = self.slots[i]
                .down
                .as_ref()
                .and_then(|d| d.ready.then_some((d.generation?, d.crashed)));
            if let Some((generation, crashed)) = ready {
                self.gens.switch(i, generation, k, 0);
                let slot = &mut self.slots[i];
                slot.down = None;
                let ms = crashed.elapsed().as_secs_f64() * 1e3;
                slot.last_restart_ms = Some(ms);
                slot.activated = Instant::now();
                eprintln!(
                    "note: node `{}` restarted as generation {generation}, active from cycle {k}, {ms:.1} ms after the crash",
                    slot.info.name
                );
            }
        }
    }

    /// Lockstep: waits until every started process of a swap or a restart is ready.
    pub(super) fn await_ready(
        &mut self,
        dones: &Sub<Done>,
        waker: &Waker,
        k: u64,
    ) -> Option<RunError> {
        let waiting = |l: &Lifecycle| {
            l.slots.iter().any(|s| {
                s.swap.as_ref().is_some_and(|w| !w.ready)
                    || s.down
                        .as_ref()
                        .is_some_and(|d| d.generation.is_some() && !d.ready)
            })
        };
        let until = now_ns() + self.startup_timeout.as_nanos() as u64;
        while waiting(self) {
            let mut got: Vec<Done> = Vec::new();
            WaitStrategy::Block.wait(waker, Some(until.min(now_ns() + 10_000_000)), || {
                let _ = bus::drain(dones, |d| got.push(d));
                !got.is_empty()
            });
            for d in &got {
                self.report(d);
            }
            if let Some(f) = self.poll_exits(k) {
                return Some(f);
            }
            if now_ns() > until {
                for i in 0..self.slots.len() {
                    if self.slots[i].swap.as_ref().is_some_and(|w| !w.ready) {
                        self.fail_swap(
                            i,
                            "its new process did not come up within the start-up timeout".into(),
                        );
                    }
                }
                for i in 0..self.slots.len() {
                    let late = self.slots[i]
                        .down
                        .as_ref()
                        .is_some_and(|d| d.generation.is_some() && !d.ready);
                    if late && let Some(f) = self.restart_failed(i, self.not_ready()) {
                        return Some(f);
                    }
                }
            }
        }
        None
    }

    /// The active process of node `i` failed in `cycle` (`cause`): restarts it per its
    /// policy; returns the failure that ends the run when it may not.
    pub fn crashed(&mut self, i: usize, cycle: u64, cause: String) -> Option<RunError> {
        let generation = self.gens.current[i];
        if let Some(c) = self.proc(i, generation) {
            c.settled = true;
            c.signal(libc::SIGKILL);
        }
        self.forget_entry(i, generation);
        let slot = &self.slots[i];
        if slot.budget.restarts() && (slot.down.is_some() || slot.stopped) {
            return None;
        }
        // A swap in progress is void: its process belongs to the generation that died.
        if slot.swap.is_some() {
            self.fail_swap(i, "the running generation crashed".into());
        }
        self.failed(i, format!("failed in cycle {cycle}"), cause)
    }

    /// The generation started to restart node `i` failed at start-up (`why`: what it did):
    /// it is stopped and the failure counts against the node's budget; returns the failure
    /// that ends the run when the budget is spent and the graph says `SafeStop`.
    pub(super) fn restart_failed(&mut self, i: usize, why: String) -> Option<RunError> {
        // No restarted generation: nothing failed.
        let generation = self.slots[i].down.as_ref().and_then(|d| d.generation)?;
        if let Some(c) = self.proc(i, generation) {
            c.settled = true;
            c.signal(libc::SIGKILL);
        }
        self.forget_entry(i, generation);
        if let Some(d) = &mut self.slots[i].down {
            d.generation = None;
            d.spawned = None;
            d.ready = false;
        }
        self.failed(
            i,
            format!("failed again at start-up as generation {generation}"),
            why,
        )
    }

    /// Node `i` failed (`what` it did, `cause`): schedules its next generation after the
    /// backoff, or (`Never`, budget spent) returns the failure that ends the run, or (budget
    /// spent, `Continue`) leaves it down.
    pub(super) fn failed(&mut self, i: usize, what: String, cause: String) -> Option<RunError> {
        let then = self.then;
        self.failures += 1;
        let slot = &mut self.slots[i];
        let name = slot.info.name.clone();
        slot.cause = Some(cause.clone());
        let now = Instant::now();
        match slot.budget.on_failure(now) {
            Verdict::Never => Some(RunError::NodeFailed(format!(
                "node `{name}` {what}: {cause}"
            ))),
            Verdict::PastBudget { max, within } => {
                slot.stopped = true;
                slot.down = None;
                let msg = format!(
                    "node `{name}` {what} ({cause}) and is past its restart budget ({max} restarts within {within} s)"
                );
                match then {
                    RestartThen::SafeStop => Some(RunError::NodeFailed(format!(
                        "{msg}: it stays down and the run stops in the safe state"
                    ))),
                    RestartThen::Continue => {
                        eprintln!(
                            "warning: {msg}: it stays down, its consumers fall back and the run goes on"
                        );
                        None
                    }
                }
            }
            Verdict::Restart {
                n,
                delay,
                max,
                within,
            } => {
                let crashed = slot.down.as_ref().map_or(now, |d| d.crashed);
                slot.down = Some(Down {
                    crashed,
                    respawn_at: now + Duration::from_secs_f64(delay),
                    generation: None,
                    spawned: None,
                    ready: false,
                });
                eprintln!(
                    "warning: node `{name}` {what} ({cause}); restarting it in {delay} s (restart {} of {max} within {within} s)",
                    n + 1
                );
                None
            }
        }
    }

    /// Reaps processes that exited: a crash of an active process (restart or failure), a
    /// swap's new process (the swap fails). Returns the failure that ends the run.
    pub fn poll_exits(&mut self, k: u64) -> Option<RunError> {
        let mut events = Vec::new();
        let mut reaped = Vec::new();
        for c in &mut self.procs {
            if c.settled {
                let known = c.status.is_some();
                if c.poll().is_some() && !known {
                    reaped.push((c.name.clone(), c.generation));
                }
                continue;
            }
            if let Some(st) = c.poll() {
                c.settled = true;
                events.push((
                    c.name.clone(),
                    c.generation,
                    crate::process::describe_exit(c, st),
                ));
            }
        }
        let now = now_ns();
        for (name, generation) in reaped {
            self.replaced_exited(&name, generation, now);
        }
        for (name, generation, cause) in events {
            let Some(i) = self.slots.iter().position(|s| s.info.name == name) else {
                continue;
            };
            if self.slots[i]
                .swap
                .as_ref()
                .is_some_and(|s| s.generation == generation)
            {
                self.fail_swap(i, format!("its new process {cause}"));
            } else if self.slots[i]
                .down
                .as_ref()
                .is_some_and(|d| d.generation == Some(generation))
            {
                // The restarted process died before it was active: a failure of its own.
                if let Some(f) = self.restart_failed(i, cause) {
                    return Some(f);
                }
            } else if generation == self.gens.current[i]
                && let Some(f) = self.crashed(i, k, cause)
            {
                return Some(f);
            }
        }
        None
    }
}
