//! Wait strategies: how a process waits for the next tick or for its inputs.
//!
//! - `Block`: sleep on an iceoryx2 event until another process notifies (6–30 µs wake-up
//!   on a 2-core VM, no CPU burnt);
//! - `Spin`: poll the subscribers in a tight loop (~0.3 µs per hop, one core burnt);
//! - `Hybrid`: spin for a while, then block.

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What a wait sleeps on once it stops polling: a process's wake-up event
/// ([`crate::bus::Waker`] implements it). Defined here so that the strategy, which a graph
/// names, is plain data below the bus.
pub trait Sleep {
    /// Blocks until notified or `timeout` passes; true when a notification came.
    fn sleep(&self, timeout: Duration) -> bool;
}

/// How a process waits; chosen per graph.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub enum WaitStrategy {
    /// Sleep on an event until notified.
    #[default]
    Block,
    /// Poll without sleeping.
    Spin,
    /// Poll for `spin` seconds, then sleep on the event.
    Hybrid {
        /// How long to poll before blocking, s.
        spin: f64,
    },
}

/// Longest single block, so that stop requests and watchdogs are seen promptly.
const BLOCK_SLICE: Duration = Duration::from_millis(20);

impl WaitStrategy {
    /// The strategy called `name` on the command line: `block`, `spin`, or `hybrid` (50 µs
    /// of polling before it blocks); `None` for any other name.
    pub fn by_name(name: &str) -> Option<WaitStrategy> {
        match name {
            "block" => Some(WaitStrategy::Block),
            "spin" => Some(WaitStrategy::Spin),
            "hybrid" => Some(WaitStrategy::Hybrid { spin: 50e-6 }),
            _ => None,
        }
    }

    /// Its name on the command line: `block`, `spin` or `hybrid`.
    pub fn name(&self) -> &'static str {
        match self {
            WaitStrategy::Block => "block",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid { .. } => "hybrid",
        }
    }

    /// How long before a cycle start a timer under this strategy spins instead of sleeping,
    /// ns: none for `Block`, 200 µs for `Spin`, the graph's `spin` for `Hybrid`.
    pub fn timer_spin_ns(&self) -> u64 {
        match *self {
            WaitStrategy::Block => 0,
            WaitStrategy::Spin => 200_000,
            WaitStrategy::Hybrid { spin } => (spin * 1e9) as u64,
        }
    }

    /// How long a wait under this strategy polls before it blocks, ns: none for `Block`,
    /// forever for `Spin`, the graph's `spin` for `Hybrid`.
    pub fn poll_ns(&self) -> u64 {
        match *self {
            WaitStrategy::Block => 0,
            WaitStrategy::Spin => u64::MAX,
            WaitStrategy::Hybrid { spin } => (spin * 1e9) as u64,
        }
    }

    /// One turn of a polling loop: `Spin` keeps the core; `Hybrid` gives it to whatever
    /// else is runnable there (on a 2-core machine the process it just woke is often queued
    /// behind it, and would otherwise wait out the whole spin).
    pub fn pause(&self) {
        match self {
            WaitStrategy::Hybrid { .. } => std::thread::yield_now(),
            _ => std::hint::spin_loop(),
        }
    }

    /// Waits until `ready()` is true or the CLOCK_MONOTONIC time `until_ns` passes
    /// (`None`: no limit). Returns whether `ready()` became true. `ready` is polled after
    /// every wake-up; the waker is drained so that old events do not cause busy loops.
    pub fn wait(
        &self,
        waker: &impl Sleep,
        until_ns: Option<u64>,
        mut ready: impl FnMut() -> bool,
    ) -> bool {
        let start = crate::clock::now_ns();
        let spin_ns = self.poll_ns();
        loop {
            if ready() {
                return true;
            }
            let now = crate::clock::now_ns();
            if let Some(u) = until_ns
                && now >= u
            {
                return false;
            }
            if now.saturating_sub(start) < spin_ns {
                self.pause();
                continue;
            }
            let mut slice = BLOCK_SLICE;
            if let Some(u) = until_ns {
                slice = slice.min(Duration::from_nanos(u - now));
            }
            let _ = waker.sleep(slice);
        }
    }
}
