//! A driver's own clock in a driver-clocked run ([`crate::pacing::DriverClocked`]): the
//! driver starts cycle k at t₀ + k·T with its own absolute timer, publishes the cycle's
//! tick itself (the newest announcement's generations, so that swaps switch at the cycle
//! announced) and samples at once; the supervisor's ticks are announcements that come a
//! quarter period ahead. One supervisor wake-up and one hop fewer on the tick-to-actuate
//! path. The clock runs while the supervisor is heard from: after the graph's watchdog
//! without an announcement it stops, the driver goes to the safe state and waits for the
//! next one.

use crate::bus::{self, Bus, Pub, Sub};
use crate::clock::now_ns;
use crate::frame::{ANNOUNCE, Tick};
use crate::graph::{Graph, NodeInfo};
use crate::pacing::{Pacing, Realtime};
use crate::schedule::Schedule;
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

/// The clock of one driver process.
pub(super) struct DriverClock {
    grid: Realtime,
    announcements: Sub<Tick>,
    ticks: Pub<Tick>,
    /// The nodes that the tick wakes, drivers left out (only the first driver wakes them).
    wakes: Vec<Notifier<ipc::Service>>,
    /// The run's t₀ (CLOCK_MONOTONIC ns), from the first announcement heard.
    t0: Option<u64>,
    /// The newest announcement (the highest cycle), and when it came, ns.
    newest: Option<Tick>,
    heard_ns: u64,
    nodes: usize,
}

impl DriverClock {
    /// The clock of driver `info` when `graph` is driver-clocked (`None` otherwise, or for
    /// a node that is not a driver).
    pub(super) fn open(
        bus: &Bus,
        graph: &Graph,
        info: &NodeInfo,
        schedule: &Schedule,
    ) -> Result<Option<DriverClock>> {
        let Some(grid) = crate::pacing::of(graph).driver_timer() else {
            return Ok(None);
        };
        if !info.is_driver() {
            return Ok(None);
        }
        let first_driver = graph.nodes.iter().position(|n| n.is_driver()) == Some(info.index);
        let wakes = graph
            .nodes
            .iter()
            .filter(|n| first_driver && !n.is_driver() && schedule.woken_by_tick[n.index])
            .map(|n| bus.notifier(&n.name))
            .collect::<Result<_>>()?;
        Ok(Some(DriverClock {
            grid,
            announcements: bus.subscriber::<Tick>(ANNOUNCE)?,
            ticks: bus.publisher::<Tick>("tick")?,
            wakes,
            t0: None,
            newest: None,
            heard_ns: 0,
            nodes: graph.nodes.len(),
        }))
    }

    /// Connects its tick publisher (start-up's CONNECT).
    pub(super) fn connect(&self) {
        bus::connect(&self.ticks);
    }

    /// Takes the announcements that came; the first fixes t₀.
    pub(super) fn hear(&mut self) {
        let mut newest = self.newest;
        let _ = bus::drain_ref(&self.announcements, |t| {
            if t.command == Tick::RUN && newest.is_none_or(|n| t.cycle > n.cycle) {
                newest = Some(t.used(self.nodes));
            }
        });
        if let Some(n) = newest
            && self.newest.is_none_or(|o| n.cycle > o.cycle)
        {
            self.newest = Some(n);
            self.heard_ns = now_ns();
            let t_k = n.deadline_ns.saturating_sub(self.grid.deadline_ns);
            self.t0 = Some(t_k.saturating_sub(n.cycle * self.grid.period_ns));
        }
    }

    /// Whether the clock runs: an announcement of a new cycle came within `watchdog_ns`.
    pub(super) fn running(&self, watchdog_ns: u64) -> bool {
        self.t0.is_some() && now_ns().saturating_sub(self.heard_ns) <= watchdog_ns
    }

    /// Whether the clock has ever run (an announcement has fixed t₀).
    pub(super) fn started(&self) -> bool {
        self.t0.is_some()
    }

    /// Waits for the start of the cycle after `last` (at least `first`, and at least the
    /// newest announcement's; later if the timer woke more than a period late), publishes
    /// its tick, wakes the nodes that wait for it and returns it. Needs [`Self::running`].
    pub(super) fn start(&mut self, last: Option<u64>, first: u64) -> Result<Tick> {
        let (Some(t0), Some(newest)) = (self.t0, self.newest) else {
            anyhow::bail!("the driver's clock started before an announcement");
        };
        let want = last.map_or(0, |l| l + 1).max(first).max(newest.cycle);
        let start = self.grid.next(t0, want, None, now_ns());
        self.grid.wait_start(start.t_k);
        self.hear();
        let announced = self.newest.unwrap_or(newest);
        let tick = Tick::clocked(&announced, start.k, start.t_k, self.grid.deadline_ns);
        bus::send(&self.ticks, tick)?;
        self.wakes.iter().for_each(bus::wake);
        Ok(tick)
    }
}
