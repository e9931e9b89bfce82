//! A node's done reports to the supervisor, and when they wake it.

use crate::bus::{self, Bus, Pub};
use crate::frame::Done;
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

/// A node's reports to the supervisor: the `done` publisher and the supervisor's waker.
///
/// In realtime the supervisor is not woken by a cycle's reports: it reads them when the
/// cycle's time is up, so that its bookkeeping never competes with the nodes of the cycle
/// for a core. In lockstep it is woken, since the next cycle waits for it.
pub(crate) struct Reporter {
    done: Pub<Done>,
    wake: Notifier<ipc::Service>,
    node: usize,
    /// The generation the reports are of (0 while the process stands by).
    generation: std::cell::Cell<u32>,
    wake_on_cycle: bool,
}

impl Reporter {
    /// Reports of node `node` (index) in `generation`.
    pub(crate) fn new(
        bus: &Bus,
        node: usize,
        generation: u32,
        pacing: &dyn crate::pacing::Pacing,
    ) -> Result<Reporter> {
        Ok(Reporter {
            done: bus.publisher::<Done>("done")?,
            wake: bus.notifier("supervisor")?,
            node,
            generation: std::cell::Cell::new(generation),
            wake_on_cycle: pacing.reports_wake_supervisor(),
        })
    }

    /// Sends a report on `cycle` stamped `stamp` (ns) with the inputs that fell back
    /// (`mask`) and `flags`, and wakes the supervisor.
    pub(crate) fn send(&self, cycle: u64, stamp: u64, mask: u64, flags: u32) -> Result<()> {
        let d = Done::new(self.node, self.generation.get(), cycle, stamp, flags);
        self.send_done(d, mask)
    }

    /// The READY report, stamped `stamp` (ns): `entered` (ns) when the process began to
    /// read its environment, `build` (ns) how long building its node took.
    pub(crate) fn ready(&self, stamp: u64, entered: u64, build: u64) -> Result<()> {
        let mut d = Done::new(
            self.node,
            self.generation.get(),
            u64::MAX,
            stamp,
            Done::READY,
        );
        d.woke_ns = entered;
        d.busy_ns = build;
        self.send_done(d, 0)
    }

    /// A cycle's report (no flags) with the fallback phase the node applied (0 none), when
    /// it woke (ns) and how long it was busy (ns).
    pub(crate) fn send_timed(
        &self,
        cycle: u64,
        stamp: u64,
        mask: u64,
        phase: u32,
        woke: u64,
        busy: u64,
    ) -> Result<()> {
        let mut d = Done::new(self.node, self.generation.get(), cycle, stamp, 0);
        d.fallback_phase = phase;
        d.woke_ns = woke;
        d.busy_ns = busy;
        self.send_done(d, mask)
    }

    fn send_done(&self, mut d: Done, mask: u64) -> Result<()> {
        let flags = d.flags;
        d.fallback_mask = mask;
        bus::send(&self.done, d)?;
        if flags != 0 || self.wake_on_cycle {
            bus::wake(&self.wake);
        }
        Ok(())
    }

    /// From now on the reports are of `generation` (a standby process given an order).
    pub(crate) fn become_generation(&self, generation: u32) {
        self.generation.set(generation);
    }

    /// Connects the report publisher to the supervisor now.
    pub(crate) fn connect(&self) {
        bus::connect(&self.done);
    }
}
