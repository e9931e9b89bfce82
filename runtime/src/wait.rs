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
        ready: impl FnMut() -> bool,
    ) -> bool {
        self.wait_from(waker, None, until_ns, ready)
    }

    /// [`Self::wait`] for input expected from the CLOCK_MONOTONIC time `wake_ns` on (a
    /// cycle's start, less the timer's spin): a sleep before then ends at `wake_ns`, and the
    /// wait goes on from there as if it began then (under `Hybrid` it polls again). A
    /// notification that finds its process's CPU idle since the last cycle is the slowest
    /// hop of a cycle; one that finds it awake on its own timer is about half as slow
    /// (docs/benchmarks.md, "Waking for the cycle"). A `wake_ns` already past changes
    /// nothing.
    pub fn wait_from(
        &self,
        waker: &impl Sleep,
        wake_ns: Option<u64>,
        until_ns: Option<u64>,
        mut ready: impl FnMut() -> bool,
    ) -> bool {
        let mut start = crate::clock::now_ns();
        let mut wake_ns = wake_ns.filter(|&w| w > start);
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
            if let Some(w) = wake_ns
                && now >= w
            {
                start = now;
                wake_ns = None;
            }
            if now.saturating_sub(start) < spin_ns {
                self.pause();
                continue;
            }
            let mut slice = BLOCK_SLICE;
            if let Some(u) = until_ns {
                slice = slice.min(Duration::from_nanos(u - now));
            }
            if let Some(w) = wake_ns {
                slice = slice.min(Duration::from_nanos(w - now));
            }
            let _ = waker.sleep(slice);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::now_ns;
    use std::cell::RefCell;

    /// What a wait did, in order.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Event {
        Ready,
        Sleep(Duration),
    }

    /// A sleep that really sleeps its timeout (nothing notifies it) and logs it.
    struct Nap<'a>(&'a RefCell<Vec<Event>>);

    impl Sleep for Nap<'_> {
        fn sleep(&self, timeout: Duration) -> bool {
            self.0.borrow_mut().push(Event::Sleep(timeout));
            std::thread::sleep(timeout);
            false
        }
    }

    /// Waits with `w` from `wake_ns` until `until_ns`; `ready` answers true at its
    /// `true_at`-th call in a row after a sleep. Returns what happened.
    fn run(w: WaitStrategy, wake_ns: u64, until_ns: u64, true_at: usize) -> (bool, Vec<Event>) {
        let log = RefCell::new(Vec::new());
        let got = w.wait_from(&Nap(&log), Some(wake_ns), Some(until_ns), || {
            log.borrow_mut().push(Event::Ready);
            let l = log.borrow();
            let after = l.iter().rposition(|e| matches!(e, Event::Sleep(_)));
            after.is_some_and(|s| l[s..].iter().filter(|e| **e == Event::Ready).count() >= true_at)
        });
        (got, log.into_inner())
    }

    fn first_sleep(events: &[Event]) -> Duration {
        events
            .iter()
            .find_map(|e| match e {
                Event::Sleep(d) => Some(*d),
                _ => None,
            })
            .expect("the wait slept")
    }

    #[test]
    fn a_block_sleeps_until_the_wake_up_not_a_whole_slice() {
        // The wake-up is 510 ms ahead, the limit 10 s: the sleep that reaches the wake-up
        // is the rest of a 20 ms slice, and the wait turns to `ready` then. Without the
        // wake-up every sleep would be a whole slice. (However the test thread is held
        // up, the last sleep ends at the wake-up.)
        let now = now_ns();
        let wake = now + 510_000_000;
        let log = RefCell::new(Vec::new());
        let got = WaitStrategy::Block.wait_from(
            &Nap(&log),
            Some(wake),
            Some(now + 10_000_000_000),
            || {
                log.borrow_mut().push(Event::Ready);
                now_ns() >= wake
            },
        );
        assert!(got);
        let events = log.into_inner();
        let last = events
            .iter()
            .rev()
            .find_map(|e| match e {
                Event::Sleep(d) => Some(*d),
                _ => None,
            })
            .unwrap();
        assert!(last < BLOCK_SLICE, "{events:?}");
        assert_eq!(events.last(), Some(&Event::Ready));
    }

    #[test]
    fn a_wake_up_already_past_changes_nothing() {
        let now = now_ns();
        let (got, events) = run(WaitStrategy::Block, now - 1, now + 1_000_000_000, 1);
        assert!(got);
        assert_eq!(first_sleep(&events), BLOCK_SLICE);
    }

    #[test]
    fn hybrid_polls_again_from_the_wake_up() {
        // Poll 200 ms, sleep until the wake-up at 300 ms, then poll again: the two calls
        // of `ready` after the sleep come with no sleep between them. Without the new
        // poll it would sleep again at once (300 ms are past the 200 ms of polling).
        let now = now_ns();
        let w = WaitStrategy::Hybrid { spin: 0.2 };
        let (got, events) = run(w, now + 300_000_000, now + 5_000_000_000, 2);
        assert!(got);
        let s = events
            .iter()
            .rposition(|e| matches!(e, Event::Sleep(_)))
            .unwrap();
        assert_eq!(&events[s + 1..], &[Event::Ready, Event::Ready]);
        // It slept (in slices) only between the polls, not after the wake-up.
        let slept: Duration = events
            .iter()
            .filter_map(|e| match e {
                Event::Sleep(d) => Some(*d),
                _ => None,
            })
            .sum();
        assert!(slept <= Duration::from_millis(100), "{events:?}");
    }

    #[test]
    fn the_wait_ends_at_its_limit_whatever_the_wake_up() {
        let now = now_ns();
        let (got, _) = run(
            WaitStrategy::Block,
            now + 10_000_000,
            now + 20_000_000,
            usize::MAX,
        );
        assert!(!got);
        assert!(now_ns() >= now + 20_000_000);
    }
}
