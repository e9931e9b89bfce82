//! How cycles are paced: [`Realtime`] starts cycle k at t₀ + k·T on the wall clock and
//! judges every report against its deadline; [`Lockstep`] starts each cycle as soon as the
//! one before it is complete, has no deadlines, and waits for every node (a hang is the
//! only way to be late). The supervisor's cycle loop, the lifecycle of its processes and
//! the node loop ask the [`Pacing`] of the run wherever the two differ; a clock of another
//! kind is one more implementation: [`DriverClocked`] keeps the wall-clock grid, but each
//! driver starts the cycles with its own timer and the supervisor only announces and
//! watches them.
//!
//! Pacing is stateless: where the run started is the caller's (`t_start`), so that the
//! supervisor and the node processes can hold the same pacing.

use crate::clock::wait_until_ns;
use crate::graph::{Graph, Mode};
use crate::wait::WaitStrategy;

/// The pacing of `graph`: [`Lockstep`] (a node that keeps a cycle waiting for the graph's
/// start-up timeout hangs), [`Realtime`] with the timer spin of its wait strategy, or
/// [`DriverClocked`] on that grid where the graph asks for it and has a driver.
pub fn of(graph: &Graph) -> Box<dyn Pacing> {
    let grid = || {
        Realtime::new(
            graph.period_ns(),
            graph.deadline_ns(),
            graph.spec.wait.timer_spin_ns(),
        )
    };
    match graph.spec.mode {
        Mode::Lockstep => Box::new(Lockstep {
            hang_ns: (graph.spec.startup_timeout * 1e9) as u64,
        }),
        Mode::DriverClocked if graph.nodes.iter().any(|n| n.is_driver()) => {
            Box::new(DriverClocked { grid: grid() })
        }
        Mode::Realtime | Mode::DriverClocked => Box::new(grid()),
    }
}

/// Where a cycle starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Start {
    /// The cycle's number (the one asked for, or later when cycles were skipped).
    pub k: u64,
    /// Its start time, CLOCK_MONOTONIC ns.
    pub t_k: u64,
    /// Cycles skipped to get there (they keep their numbers; model time follows the
    /// wall clock).
    pub skipped: u64,
}

/// What a collection of reports that reached its time limit means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Late {
    /// The cycle stays open and its reports are collected with the next cycle's (a report
    /// stamped in time may be delivered late).
    CarryOver,
    /// A node hangs: the run ends.
    Hang,
}

/// The pacing of a run's cycles.
pub trait Pacing: Send + Sync {
    /// `realtime` or `lockstep`, as the summary says.
    fn name(&self) -> &'static str;

    /// Where the next cycle starts, asked at `now` for cycle `k` of a run that started at
    /// `t_start` and lasts `total` cycles (`None`: until stopped), ns. A `k` at or past
    /// `total` in the answer means that the run's remaining cycles were skipped.
    fn next(&self, t_start: u64, k: u64, total: Option<u64>, now: u64) -> Start;

    /// Waits until the cycle start `t_k` (returns at once where cycles start when ready).
    fn wait_start(&self, t_k: u64);

    /// The deadline the tick of a cycle started at `t_k` announces, ns (0: none).
    fn tick_deadline(&self, t_k: u64) -> u64;

    /// Until when the supervisor collects the reports of a cycle started at `t_k`, asked
    /// at `now` (after the tick), ns.
    fn collect_until(&self, t_k: u64, now: u64) -> u64;

    /// What it means when the reports are not all in by then.
    fn when_late(&self) -> Late;

    /// Whether a report stamped `stamp` meets the deadline of the cycle started at `t_k`.
    fn in_time(&self, stamp: u64, t_k: u64) -> bool;

    /// The first cycle in which a parameter change asked for before tick `k` takes
    /// effect, so that every node sees it before its cycle.
    fn set_from(&self, k: u64) -> u64;

    /// Whether a node's reports wake the supervisor, which then waits for them with the
    /// graph's `wait` strategy. Otherwise it sleeps until the collection's limit and reads
    /// them then, so that its bookkeeping never competes with the cycle's nodes for a core.
    fn reports_wake_supervisor(&self) -> bool;

    /// How the supervisor waits for reports under the graph's strategy `graph`.
    fn report_wait(&self, graph: WaitStrategy) -> WaitStrategy {
        if self.reports_wake_supervisor() {
            graph
        } else {
            WaitStrategy::Block
        }
    }

    /// Whether every cycle waits for all of its nodes: processes that a restart or a swap
    /// starts are waited for before the next tick (and begin at it), a node that is down
    /// is announced as absent so that its consumers fall back at once, a cycle in which a
    /// node crashed is given up, the recorders' rows are awaited one by one, and a driver
    /// takes a newer tick as its deadline.
    fn waits_for_every_node(&self) -> bool;

    /// The grid on which each driver starts the cycles with its own timer, having taken
    /// the supervisor's tick as an announcement (`None`: the supervisor's tick starts
    /// them).
    fn driver_timer(&self) -> Option<Realtime> {
        None
    }

    /// When a node that has done the cycle whose tick announced the deadline `deadline_ns`
    /// wakes for the next cycle, CLOCK_MONOTONIC ns: the next start less the timer's spin,
    /// so that it waits for its input as the timer waits for the start (`None`: cycles
    /// start when ready, nothing to wake for). See [`WaitStrategy::wait_from`].
    fn next_wake(&self, _deadline_ns: u64) -> Option<u64> {
        None
    }
}

/// Cycles on the wall clock: cycle k starts at t₀ + k·T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Realtime {
    /// Period T, ns.
    pub period_ns: u64,
    /// Deadline after the cycle start, ns.
    pub deadline_ns: u64,
    /// How long before a cycle start the timer spins instead of sleeping, ns.
    pub spin_ns: u64,
}

impl Realtime {
    /// Realtime pacing at period `period_ns` with deadline `deadline_ns` after each start;
    /// the timer spins the last `spin_ns` before a start.
    pub fn new(period_ns: u64, deadline_ns: u64, spin_ns: u64) -> Realtime {
        Realtime {
            period_ns,
            deadline_ns,
            spin_ns,
        }
    }
}

impl Pacing for Realtime {
    fn name(&self) -> &'static str {
        "realtime"
    }

    /// A supervisor that is ready more than a period after cycle `k` was due (it was
    /// stopped, or starved) does not run the cycles it missed back to back: it skips to
    /// the next period boundary (at most to `total`).
    fn next(&self, t_start: u64, k: u64, total: Option<u64>, now: u64) -> Start {
        let due = t_start + k * self.period_ns;
        let mut next = k;
        if now > due + self.period_ns {
            next = (now - t_start) / self.period_ns + 1;
            next = total.map_or(next, |t| next.min(t));
        }
        Start {
            k: next,
            t_k: t_start + next * self.period_ns,
            skipped: next - k,
        }
    }

    fn wait_start(&self, t_k: u64) {
        wait_until_ns(t_k, self.spin_ns);
    }

    fn tick_deadline(&self, t_k: u64) -> u64 {
        t_k + self.deadline_ns
    }

    /// A quarter period before the next tick, so that the bookkeeping (closing the cycle,
    /// control requests, swaps) is done by then and the next tick leaves at its time.
    fn collect_until(&self, t_k: u64, _now: u64) -> u64 {
        t_k + self.period_ns - self.period_ns / 4
    }

    fn when_late(&self) -> Late {
        Late::CarryOver
    }

    fn in_time(&self, stamp: u64, t_k: u64) -> bool {
        stamp <= t_k + self.deadline_ns
    }

    /// A period on top of the one under way.
    fn set_from(&self, k: u64) -> u64 {
        k + 2
    }

    fn reports_wake_supervisor(&self) -> bool {
        false
    }

    fn waits_for_every_node(&self) -> bool {
        false
    }

    fn next_wake(&self, deadline_ns: u64) -> Option<u64> {
        let t_k = deadline_ns.checked_sub(self.deadline_ns)?;
        Some((t_k + self.period_ns).saturating_sub(self.spin_ns))
    }
}

/// Cycles on the wall-clock grid of [`Realtime`], each started by the drivers' own timers.
/// The supervisor announces cycle k a quarter period before t_k (the tick carries the
/// generations, so that swaps still switch at the announced cycle) and collects, judges
/// and records as in realtime; it is off the tick-to-actuate path, which loses one
/// wake-up. A driver that has not heard from the supervisor for the graph's watchdog goes
/// to the safe state and waits for the next announcement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverClocked {
    /// The grid, deadline and timer spin of the drivers' cycles.
    pub grid: Realtime,
}

impl DriverClocked {
    /// How long before a cycle start the supervisor announces it, ns: a quarter period,
    /// when the collection of the cycle before ends.
    pub fn lead_ns(&self) -> u64 {
        self.grid.period_ns / 4
    }
}

impl Pacing for DriverClocked {
    fn name(&self) -> &'static str {
        "driver-clocked"
    }

    fn next(&self, t_start: u64, k: u64, total: Option<u64>, now: u64) -> Start {
        self.grid.next(t_start, k, total, now)
    }

    /// The announcement leaves a quarter period ahead; no spin, nothing waits for it then.
    fn wait_start(&self, t_k: u64) {
        wait_until_ns(t_k.saturating_sub(self.lead_ns()), 0);
    }

    fn tick_deadline(&self, t_k: u64) -> u64 {
        self.grid.tick_deadline(t_k)
    }

    fn collect_until(&self, t_k: u64, now: u64) -> u64 {
        self.grid.collect_until(t_k, now)
    }

    fn when_late(&self) -> Late {
        self.grid.when_late()
    }

    fn in_time(&self, stamp: u64, t_k: u64) -> bool {
        self.grid.in_time(stamp, t_k)
    }

    fn set_from(&self, k: u64) -> u64 {
        self.grid.set_from(k)
    }

    fn reports_wake_supervisor(&self) -> bool {
        false
    }

    fn waits_for_every_node(&self) -> bool {
        false
    }

    fn driver_timer(&self) -> Option<Realtime> {
        Some(self.grid)
    }

    fn next_wake(&self, deadline_ns: u64) -> Option<u64> {
        self.grid.next_wake(deadline_ns)
    }
}

/// Cycles as fast as the nodes finish them, each after the one before is complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lockstep {
    /// How long a cycle may wait for a node before the run ends as a hang, ns.
    pub hang_ns: u64,
}

impl Pacing for Lockstep {
    fn name(&self) -> &'static str {
        "lockstep"
    }

    /// The cycle asked for, at once: nothing is ever skipped.
    fn next(&self, _t_start: u64, k: u64, _total: Option<u64>, now: u64) -> Start {
        Start {
            k,
            t_k: now,
            skipped: 0,
        }
    }

    fn wait_start(&self, _t_k: u64) {}

    fn tick_deadline(&self, _t_k: u64) -> u64 {
        0
    }

    fn collect_until(&self, _t_k: u64, now: u64) -> u64 {
        now + self.hang_ns
    }

    fn when_late(&self) -> Late {
        Late::Hang
    }

    /// Every report is in time: there are no deadlines.
    fn in_time(&self, _stamp: u64, _t_k: u64) -> bool {
        true
    }

    /// The change is published before the next tick.
    fn set_from(&self, k: u64) -> u64 {
        k
    }

    fn reports_wake_supervisor(&self) -> bool {
        true
    }

    fn waits_for_every_node(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn rt() -> Realtime {
        Realtime::new(MS, 950_000, 0)
    }

    #[test]
    fn realtime_cycles_start_on_the_period_grid() {
        let p = rt();
        let t0 = 5 * MS;
        // Ready before the start, or late by up to a period: the cycle asked for.
        for now in [t0, t0 + 3 * MS - 10, t0 + 4 * MS] {
            let s = p.next(t0, 3, Some(10), now);
            assert_eq!((s.k, s.t_k, s.skipped), (3, t0 + 3 * MS, 0), "now {now}");
        }
        assert_eq!(p.tick_deadline(t0), t0 + 950_000);
        assert_eq!(p.collect_until(t0, t0 + 1), t0 + 750_000);
        assert!(p.in_time(t0 + 950_000, t0) && !p.in_time(t0 + 950_001, t0));
        assert_eq!(p.set_from(7), 9);
        assert_eq!(p.when_late(), Late::CarryOver);
    }

    #[test]
    fn a_realtime_stall_skips_to_the_next_boundary() {
        let p = rt();
        let t0 = 5 * MS;
        // Cycle 3 was due at t0+3 ms; the supervisor is back at t0+7.4 ms: cycles 3..7
        // are skipped and cycle 8 starts at the next boundary.
        let s = p.next(t0, 3, None, t0 + 7 * MS + 400_000);
        assert_eq!((s.k, s.t_k, s.skipped), (8, t0 + 8 * MS, 5));
        // A stall past the run's end: the tail is skipped, k reaches the end.
        let s = p.next(t0, 3, Some(6), t0 + 20 * MS);
        assert_eq!((s.k, s.skipped), (6, 3));
    }

    #[test]
    fn lockstep_starts_at_once_and_never_skips() {
        let p = Lockstep {
            hang_ns: 2_000 * MS,
        };
        let s = p.next(0, 3, Some(4), 123 * MS);
        assert_eq!((s.k, s.t_k, s.skipped), (3, 123 * MS, 0));
        assert_eq!(p.tick_deadline(5), 0);
        assert_eq!(p.collect_until(5, 10), 10 + 2_000 * MS);
        assert!(p.in_time(u64::MAX, 0));
        assert_eq!(p.set_from(7), 7);
        assert_eq!(p.when_late(), Late::Hang);
        assert!(p.waits_for_every_node() && p.reports_wake_supervisor());
        assert_eq!(p.report_wait(WaitStrategy::Spin), WaitStrategy::Spin);
        assert_eq!(rt().report_wait(WaitStrategy::Spin), WaitStrategy::Block);
        assert!(p.driver_timer().is_none() && rt().driver_timer().is_none());
    }

    #[test]
    fn driver_clocked_keeps_the_grid_and_announces_a_quarter_period_ahead() {
        let p = DriverClocked { grid: rt() };
        let t0 = 5 * MS;
        assert_eq!(p.name(), "driver-clocked");
        assert_eq!(p.lead_ns(), MS / 4);
        // The same grid, skips, deadlines and collection as realtime.
        for now in [t0, t0 + 4 * MS, t0 + 7 * MS + 400_000] {
            assert_eq!(
                p.next(t0, 3, Some(10), now),
                rt().next(t0, 3, Some(10), now)
            );
        }
        assert_eq!(p.tick_deadline(t0), t0 + 950_000);
        // The collection of cycle k ends when cycle k+1 is announced.
        assert_eq!(p.collect_until(t0, t0), t0 + MS - p.lead_ns());
        assert!(p.in_time(t0 + 950_000, t0) && !p.in_time(t0 + 950_001, t0));
        assert_eq!(p.when_late(), Late::CarryOver);
        assert!(!p.waits_for_every_node() && !p.reports_wake_supervisor());
        assert_eq!(p.driver_timer(), Some(rt()));
        // The announcement leaves at t_k − T/4.
        let t = crate::clock::now_ns() + 3 * MS;
        p.wait_start(t);
        let now = crate::clock::now_ns();
        assert!(
            now >= t - p.lead_ns(),
            "left {} ns early",
            t - p.lead_ns() - now
        );
    }

    /// A graph of `mode` at 500 Hz, with `src` a driver or not. (Its drivers are programs,
    /// which a driver-clocked graph file may not have: the mode is set after the check.)
    fn graph(mode: Mode, driver: bool) -> Graph {
        let text = format!(
            r#"Graph(
            rate_hz: 500.0,
            pacing: Realtime,
            duration: 0.1,
            nodes: {{
                "src": Exec(program: "true", driver: {driver}, outputs: {{"out": ["x"]}}, inputs: {{"in": ["y"]}}),
                "mid": Exec(program: "true", inputs: {{"in": ["x"]}}, outputs: {{"out": ["y"]}}),
            }},
            connections: [(from: "src.out", to: "mid.in"), (from: "mid.out", to: "src.in", delay: 1)],
        )"#
        );
        let file = std::env::temp_dir().join("pacing-test.ron");
        let mut g = Graph::from_source(
            &file,
            &text,
            &Default::default(),
            &crate::kind::Registry::new(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        g.spec.mode = mode;
        g
    }

    #[test]
    fn nodes_wake_for_the_next_start_less_the_timer_spin() {
        let t_k = 7 * MS;
        // From the tick's deadline (t_k + 0.95 ms) to t_k + T, less the spin.
        let spun = Realtime::new(MS, 950_000, 50_000);
        assert_eq!(spun.next_wake(t_k + 950_000), Some(t_k + MS - 50_000));
        assert_eq!(rt().next_wake(t_k + 950_000), Some(t_k + MS));
        assert_eq!(
            DriverClocked { grid: spun }.next_wake(t_k + 950_000),
            Some(t_k + MS - 50_000)
        );
        // No deadline to start from, or cycles that start when ready: nothing to wake for.
        assert_eq!(rt().next_wake(0), None);
        assert_eq!(Lockstep { hang_ns: MS }.next_wake(t_k + 950_000), None);
    }

    #[test]
    fn a_graph_is_driver_clocked_only_with_a_driver() {
        assert_eq!(
            of(&graph(Mode::DriverClocked, true)).name(),
            "driver-clocked"
        );
        let p = of(&graph(Mode::DriverClocked, true))
            .driver_timer()
            .unwrap();
        assert_eq!((p.period_ns, p.deadline_ns), (2 * MS, 2 * MS));
        // Without a driver the supervisor's tick starts the cycles.
        assert_eq!(of(&graph(Mode::DriverClocked, false)).name(), "realtime");
        assert_eq!(of(&graph(Mode::Realtime, true)).name(), "realtime");
        assert_eq!(of(&graph(Mode::Lockstep, true)).name(), "lockstep");
    }
}
