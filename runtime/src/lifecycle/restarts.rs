//! A node's restart budget: `max` restarts within a sliding window of `within` seconds,
//! each after a backoff that doubles with every restart of the window. Pure bookkeeping on
//! the times it is given, so that the counting is tested without processes.

use crate::graph::{MAX_BACKOFF, RestartPolicy};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The delay before restart `n` (0-based) of a window: `backoff`·2ⁿ (20 ms·2ⁿ⁻¹ after the
/// first when `backoff` is 0), at most [`MAX_BACKOFF`] and `within`, s.
pub fn backoff_delay(backoff: f64, within: f64, n: u32) -> f64 {
    let cap = MAX_BACKOFF.min(within);
    if n == 0 {
        return backoff.min(cap);
    }
    let base = if backoff > 0.0 { backoff } else { 0.01 };
    (base * 2f64.powi(n.min(30) as i32)).min(cap)
}

/// What a failure of the node leads to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Verdict {
    /// `Never`: the node is not restarted.
    Never,
    /// Past the budget of `max` restarts within `within` s: the node stays down.
    PastBudget {
        /// Restarts allowed in the window.
        max: u32,
        /// The window, s.
        within: f64,
    },
    /// Restart `n` (0-based) of the window, after `delay` s.
    Restart {
        /// Which restart of the window this is (0: the first).
        n: u32,
        /// The backoff before it, s.
        delay: f64,
        /// Restarts allowed in the window.
        max: u32,
        /// The window, s.
        within: f64,
    },
}

/// The restarts of one node, within its policy.
#[derive(Debug, Clone)]
pub(crate) struct Budget {
    policy: RestartPolicy,
    /// When the restarts of the current window were granted.
    granted: VecDeque<Instant>,
    /// Restarts granted over the whole run.
    pub total: u32,
}

impl Budget {
    /// The budget of `policy`, none of it used.
    pub fn new(policy: RestartPolicy) -> Budget {
        Budget {
            policy,
            granted: VecDeque::new(),
            total: 0,
        }
    }

    /// Whether the node is ever restarted.
    pub fn restarts(&self) -> bool {
        self.policy != RestartPolicy::Never
    }

    /// A failure at `now`: grants the next restart (counting it) or says why there is none.
    pub fn on_failure(&mut self, now: Instant) -> Verdict {
        let RestartPolicy::OnFailure {
            max,
            within,
            backoff,
        } = self.policy
        else {
            return Verdict::Never;
        };
        let window = Duration::from_secs_f64(within);
        while self
            .granted
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            self.granted.pop_front();
        }
        if self.granted.len() as u32 >= max {
            return Verdict::PastBudget { max, within };
        }
        let n = self.granted.len() as u32;
        self.granted.push_back(now);
        self.total += 1;
        Verdict::Restart {
            n,
            delay: backoff_delay(backoff, within, n),
            max,
            within,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget(max: u32, within: f64, backoff: f64) -> Budget {
        Budget::new(RestartPolicy::OnFailure {
            max,
            within,
            backoff,
        })
    }

    #[test]
    fn never_restarts_nothing() {
        let mut b = Budget::new(RestartPolicy::Never);
        assert!(!b.restarts());
        assert_eq!(b.on_failure(Instant::now()), Verdict::Never);
        assert_eq!(b.total, 0);
    }

    #[test]
    fn the_budget_ends_at_max_within_the_window() {
        let mut b = budget(3, 10.0, 0.0);
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        for n in 0..3 {
            match b.on_failure(t0 + s * n) {
                Verdict::Restart { n: got, .. } => assert_eq!(got, n),
                v => panic!("failure {n}: {v:?}"),
            }
        }
        // The fourth failure within 10 s is past the budget, and stays so however often
        // the node fails again inside the window: no restart loops past the limit.
        for later in [3, 4, 9] {
            assert_eq!(
                b.on_failure(t0 + s * later),
                Verdict::PastBudget {
                    max: 3,
                    within: 10.0
                }
            );
        }
        assert_eq!(b.total, 3);
    }

    #[test]
    fn the_window_slides() {
        let mut b = budget(2, 10.0, 0.0);
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        assert!(matches!(b.on_failure(t0), Verdict::Restart { n: 0, .. }));
        assert!(matches!(
            b.on_failure(t0 + s * 5),
            Verdict::Restart { n: 1, .. }
        ));
        assert!(matches!(
            b.on_failure(t0 + s * 9),
            Verdict::PastBudget { .. }
        ));
        // 10.5 s after the first restart it has left the window: one more is granted, as
        // the second restart of the window that now holds the one at 5 s.
        assert!(matches!(
            b.on_failure(t0 + s * 10 + s / 2),
            Verdict::Restart { n: 1, .. }
        ));
        assert_eq!(b.total, 3);
    }

    #[test]
    fn the_backoff_doubles_up_to_its_caps() {
        assert_eq!(backoff_delay(0.0, 10.0, 0), 0.0);
        assert_eq!(backoff_delay(0.0, 10.0, 1), 0.02);
        assert_eq!(backoff_delay(0.0, 10.0, 2), 0.04);
        assert_eq!(backoff_delay(0.5, 10.0, 0), 0.5);
        assert_eq!(backoff_delay(0.5, 10.0, 2), 2.0);
        // Never longer than MAX_BACKOFF, nor than the window.
        assert_eq!(backoff_delay(0.5, 1e6, 30), MAX_BACKOFF);
        assert_eq!(backoff_delay(0.5, 1.5, 30), 1.5);
        let mut b = budget(5, 10.0, 0.1);
        let t0 = Instant::now();
        let delays: Vec<f64> = (0..3)
            .map(|n| match b.on_failure(t0 + Duration::from_millis(n)) {
                Verdict::Restart { delay, .. } => delay,
                v => panic!("{v:?}"),
            })
            .collect();
        assert_eq!(delays, vec![0.1, 0.2, 0.4]);
    }
}
