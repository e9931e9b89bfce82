//! The warm-up of a swap's new process in shadow: its reports are judged cycle by cycle as
//! the cycles close; `warmup` clean cycles in a row make it ready to switch, a miss
//! restarts the window, and a process that misses too often fails the swap. Pure
//! bookkeeping on the cycles and stamps it is given, so that it is tested without
//! processes.

use std::collections::VecDeque;

/// A swap fails when its new process has missed in warm-up at least this many times and
/// in more than half of the (at least 3 × this many) cycles judged so far: a process that
/// cannot keep its deadlines fails within 30 cycles, while the stalls of this kind of VM
/// (up to 5 consecutive misses, rarely more) and a fresh process's slow first cycles only
/// restart the window.
pub const WARMUP_TRIES: u32 = 10;

/// The judged warm-up of one swap.
#[derive(Debug, Clone, Default)]
pub(crate) struct Warmup {
    /// First cycle of the current window.
    pub window_start: Option<u64>,
    /// First cycle the new process completed (the log's warm-up start).
    pub first: Option<u64>,
    /// Clean cycles in the current window.
    pub clean: u64,
    /// Missed cycles, all windows.
    pub misses: u32,
    /// Cycles judged, all windows.
    pub judged: u32,
    /// Reports not yet judged: (cycle, stamp ns).
    reports: VecDeque<(u64, u64)>,
    /// The first and the last cycle of the unbroken run of cycles reported so far (the
    /// new process starts its history again after a gap).
    run: Option<(u64, u64)>,
}

impl Warmup {
    /// A warm-up that starts at cycle `first` when it is known (lockstep and replays),
    /// else with the first cycle the new process completes.
    pub fn starting_at(first: Option<u64>) -> Warmup {
        Warmup {
            window_start: first,
            first,
            ..Warmup::default()
        }
    }

    /// The new process completed `cycle` at `stamp` (ns).
    pub fn reported(&mut self, cycle: u64, stamp: u64) {
        self.first.get_or_insert(cycle);
        self.window_start.get_or_insert(cycle);
        self.reports.push_back((cycle, stamp));
        self.run = match self.run {
            Some((start, last)) if cycle == last + 1 => Some((start, cycle)),
            _ => Some((cycle, cycle)),
        };
    }

    /// Where the new process's history starts: the first cycle of the unbroken run of
    /// cycles it reported (a replay starts it there), else where the warm-up started.
    pub fn history_start(&self) -> Option<u64> {
        self.run.map(|(start, _)| start).or(self.first)
    }

    /// Cycle `c` closed; `in_time(stamp)` says whether a report stamped so met its
    /// deadline. `judging`: false once the swap has switched or follows a replayed log
    /// (its reports are only dropped then).
    pub fn closed(&mut self, c: u64, judging: bool, in_time: impl Fn(u64) -> bool) {
        let report = self.reports.iter().find(|(rc, _)| *rc == c).copied();
        self.reports.retain(|(rc, _)| *rc > c);
        let Some(start) = self.window_start else {
            return;
        };
        if !judging || c < start {
            return;
        }
        self.judged += 1;
        if report.is_some_and(|(_, stamp)| in_time(stamp)) {
            self.clean += 1;
        } else {
            self.misses += 1;
            self.clean = 0;
            self.window_start = Some(c + 1);
        }
    }

    /// Whether `warmup` clean cycles in a row are in.
    pub fn is_warm(&self, warmup: u64) -> bool {
        self.clean >= warmup
    }

    /// Whether the new process misses too often to be worth waiting for
    /// ([`WARMUP_TRIES`]).
    pub fn is_hopeless(&self) -> bool {
        self.misses >= WARMUP_TRIES
            && 2 * self.misses > self.judged
            && self.judged >= 3 * WARMUP_TRIES
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEADLINE: u64 = 950;

    /// Cycle c starts at c·1000 ns; a report in time is stamped at +500 ns, a late one at
    /// +990 ns.
    fn run(w: &mut Warmup, cycles: std::ops::Range<u64>, late: impl Fn(u64) -> bool) {
        for c in cycles {
            w.reported(c, c * 1000 + if late(c) { 990 } else { 500 });
            w.closed(c, true, |stamp| stamp <= c * 1000 + DEADLINE);
        }
    }

    #[test]
    fn clean_cycles_in_a_row_warm_it_up() {
        let mut w = Warmup::starting_at(None);
        run(&mut w, 40..45, |_| false);
        assert_eq!((w.first, w.window_start), (Some(40), Some(40)));
        assert!(w.is_warm(5) && !w.is_warm(6));
        assert_eq!((w.judged, w.misses), (5, 0));
    }

    #[test]
    fn a_miss_restarts_the_window() {
        let mut w = Warmup::starting_at(None);
        run(&mut w, 0..10, |c| c == 6);
        assert_eq!(w.window_start, Some(7));
        assert_eq!((w.clean, w.misses, w.judged), (3, 1, 10));
        assert!(!w.is_warm(5) && !w.is_hopeless());
        // A cycle it did not report at all is a miss too.
        w.closed(10, true, |_| true);
        assert_eq!((w.clean, w.misses, w.window_start), (0, 2, Some(11)));
    }

    #[test]
    fn a_process_that_misses_most_cycles_is_hopeless_within_thirty() {
        let mut w = Warmup::starting_at(Some(0));
        let mut judged_when_hopeless = None;
        for c in 0..100 {
            run(&mut w, c..c + 1, |c| c % 3 != 0);
            if w.is_hopeless() {
                judged_when_hopeless = Some(w.judged);
                break;
            }
        }
        assert_eq!(judged_when_hopeless, Some(3 * WARMUP_TRIES));
    }

    #[test]
    fn stalls_of_a_few_cycles_are_not_hopeless() {
        // Five misses in a row every 50 cycles (a VM's stalls): never hopeless, and warm
        // between them.
        let mut w = Warmup::starting_at(Some(0));
        run(&mut w, 0..500, |c| c % 50 < 5);
        assert!(!w.is_hopeless());
        assert!(w.is_warm(45));
    }

    #[test]
    fn the_history_starts_after_the_last_gap() {
        let mut w = Warmup::starting_at(None);
        for c in [10, 11, 12, 14, 15, 16] {
            w.reported(c, 0);
        }
        assert_eq!(w.first, Some(10));
        assert_eq!(w.history_start(), Some(14));
        // Lockstep and replays: the start is known before any report.
        assert_eq!(Warmup::starting_at(Some(7)).history_start(), Some(7));
    }

    #[test]
    fn a_switched_swap_only_drops_its_reports() {
        let mut w = Warmup::starting_at(Some(3));
        w.reported(3, 0);
        w.closed(3, false, |_| false);
        assert_eq!((w.judged, w.misses, w.clean), (0, 0, 0));
        assert!(w.reports.is_empty());
        // Before the window starts nothing is judged either.
        let mut w = Warmup::starting_at(Some(10));
        w.closed(9, true, |_| false);
        assert_eq!(w.judged, 0);
    }
}
