//! Who missed a cycle, and what the overrun policy makes of it: the supervisor's rules,
//! kept apart from the loop so that they are tested without a clock.
//!
//! A node missed cycle k when its report is stamped after t_k + D, or when no report for k
//! came at all. A driver that applied the fallback acted at its deadline and is not late:
//! the miss belongs to the producers of the commands it lacked. Lockstep has no deadline.
//! Misses in the first `grace_cycles` are flagged but do not count against the policy.

use crate::error::RunError;
use crate::frame::MAX_NODES;
use crate::graph::{Graph, Mode, OverrunPolicy};

/// A cycle whose reports are being collected.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Open {
    /// Cycle number.
    pub k: u64,
    /// Its start, CLOCK_MONOTONIC ns.
    pub t_k: u64,
    /// Stamp of each node's report (0: none yet).
    pub done_at: [u64; MAX_NODES],
    /// Fallback mask of each node's report.
    pub mask: [u64; MAX_NODES],
    /// Fallback phase of each node's report (0 none, 1 hold, 2 ramp, 3 zero).
    pub phase: [u32; MAX_NODES],
    /// Realtime: cycles skipped right before this one (a stalled supervisor).
    pub skipped: u32,
    /// Whether a swap's new process (lockstep awaits it) has reported, by node.
    pub shadow: [bool; MAX_NODES],
}

impl Open {
    /// Cycle `k` started at `t_k`, no report yet.
    pub fn new(k: u64, t_k: u64) -> Open {
        Open {
            k,
            t_k,
            done_at: [0; MAX_NODES],
            mask: [0; MAX_NODES],
            phase: [0; MAX_NODES],
            skipped: 0,
            shadow: [false; MAX_NODES],
        }
    }
}

/// The verdict on one closed cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Verdict {
    /// Nodes (by index) that missed the deadline.
    pub miss_mask: u64,
    /// Whether a driver applied the fallback.
    pub fallback: bool,
    /// The highest fallback phase of the drivers that applied one (1 hold, 2 ramp,
    /// 3 zero; 1 for a driver that does not say), 0 without a fallback.
    pub phase: u32,
}

/// Who is late: the deadline and the role of every node.
pub(crate) struct Rules {
    lockstep: bool,
    /// Deadline after the cycle start, ns.
    deadline: u64,
    driver: Vec<bool>,
    recorder: Vec<bool>,
}

impl Rules {
    /// The rules of `graph`.
    pub fn new(graph: &Graph) -> Rules {
        Rules {
            lockstep: graph.spec.mode == Mode::Lockstep,
            deadline: graph.deadline_ns(),
            driver: graph.nodes.iter().map(|n| n.is_driver()).collect(),
            recorder: graph.nodes.iter().map(|n| n.is_recorder()).collect(),
        }
    }

    /// Judges a closed cycle.
    pub fn judge(&self, o: &Open) -> Verdict {
        let mut miss_mask = 0u64;
        let mut fallback = false;
        let mut phase = 0u32;
        for i in 0..self.driver.len() {
            if self.recorder[i] {
                continue;
            }
            let fell_back = self.driver[i] && o.mask[i] != 0;
            if self.driver[i] && o.done_at[i] != 0 {
                fallback |= fell_back;
                if fell_back {
                    phase = phase.max(o.phase[i].max(1));
                }
            }
            let late = o.done_at[i] == 0 || o.done_at[i] > o.t_k + self.deadline;
            if !self.lockstep && !fell_back && late {
                miss_mask |= 1 << i;
            }
        }
        Verdict {
            miss_mask,
            fallback,
            phase,
        }
    }

    /// Tick-to-actuate latency of each driver that reported, ns.
    pub fn latencies<'a>(&'a self, o: &'a Open) -> impl Iterator<Item = u64> + 'a {
        (0..self.driver.len())
            .filter(|&i| self.driver[i] && o.done_at[i] != 0)
            .map(|i| o.done_at[i].saturating_sub(o.t_k))
    }
}

/// The overrun policy with its per-node counts.
pub(crate) struct Overruns {
    policy: OverrunPolicy,
    grace: u64,
    /// Counted misses per node (outside the grace period).
    counted: [u64; MAX_NODES],
}

impl Overruns {
    /// The policy of `graph`.
    pub fn new(graph: &Graph) -> Overruns {
        Overruns {
            policy: graph.spec.overrun.policy,
            grace: graph.spec.overrun.grace_cycles,
            counted: [0; MAX_NODES],
        }
    }

    /// Whether cycle `k` is in the start-up grace period.
    pub fn in_grace(&self, k: u64) -> bool {
        k < self.grace
    }

    /// Counts the misses of cycle `k`; returns the failure the policy calls for, naming the
    /// node (`names` by index).
    pub fn count(&mut self, k: u64, miss_mask: u64, names: &[String]) -> Option<RunError> {
        if self.in_grace(k) {
            return None;
        }
        let mut failure = None;
        for i in (0..names.len()).filter(|i| miss_mask & (1 << i) != 0) {
            self.counted[i] += 1;
            let name = &names[i];
            match self.policy {
                OverrunPolicy::Warn => {}
                OverrunPolicy::StopAfter(limit) if self.counted[i] >= limit => {
                    failure = Some(RunError::NodeFailed(format!(
                        "node `{name}` missed {} deadlines (overrun policy StopAfter({limit})); stopped at cycle {k}",
                        self.counted[i]
                    )));
                }
                OverrunPolicy::StopAfter(_) => {}
                OverrunPolicy::SafeStop => {
                    failure = Some(RunError::NodeFailed(format!(
                        "node `{name}` missed the deadline of cycle {k} (overrun policy SafeStop); outputs set to the safe state and stopped"
                    )));
                }
            }
        }
        failure
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rules for nodes 0: driver, 1: compute, 2: recorder; deadline 800 ns.
    fn rules(lockstep: bool) -> Rules {
        Rules {
            lockstep,
            deadline: 800,
            driver: vec![true, false, false],
            recorder: vec![false, false, true],
        }
    }

    fn open(done: [u64; 3], mask0: u64) -> Open {
        let mut o = Open::new(7, 1000);
        o.done_at[..3].copy_from_slice(&done);
        o.mask[0] = mask0;
        o
    }

    #[test]
    fn a_report_after_the_deadline_or_none_is_a_miss() {
        let r = rules(false);
        assert_eq!(r.judge(&open([1500, 1700, 0], 0)).miss_mask, 0);
        assert_eq!(r.judge(&open([1500, 1801, 0], 0)).miss_mask, 0b10);
        assert_eq!(r.judge(&open([1801, 1200, 0], 0)).miss_mask, 0b01);
        assert_eq!(r.judge(&open([1500, 0, 0], 0)).miss_mask, 0b10);
        // The recorder is never late.
        assert_eq!(r.judge(&open([1500, 1500, 99_999], 0)).miss_mask, 0);
    }

    #[test]
    fn a_driver_that_fell_back_is_not_late_but_flags_the_cycle() {
        let r = rules(false);
        let v = r.judge(&open([1800, 0, 0], 0b1));
        assert_eq!(
            v.miss_mask, 0b10,
            "the producer that was late gets the miss"
        );
        assert!(v.fallback);
        assert!(!r.judge(&open([1500, 1500, 0], 0)).fallback);
    }

    #[test]
    fn lockstep_has_no_deadline() {
        let r = rules(true);
        assert_eq!(r.judge(&open([1_000_000, 2_000_000, 0], 0)).miss_mask, 0);
        assert_eq!(
            r.latencies(&open([1500, 1600, 0], 0)).collect::<Vec<_>>(),
            vec![500]
        );
    }

    fn names() -> Vec<String> {
        vec!["rig".into(), "emulator".into(), "recorder".into()]
    }

    #[test]
    fn grace_cycles_do_not_count() {
        let mut o = Overruns {
            policy: OverrunPolicy::SafeStop,
            grace: 5,
            counted: [0; MAX_NODES],
        };
        assert!(o.in_grace(4));
        assert_eq!(o.count(4, 0b10, &names()), None);
        assert_eq!(o.counted[1], 0);
        let f = o.count(5, 0b10, &names()).unwrap();
        assert_eq!(f.exit_code(), 1);
        let f = f.to_string();
        assert!(
            f.contains("`emulator`") && f.contains("SafeStop") && f.contains("cycle 5"),
            "{f}"
        );
    }

    #[test]
    fn stop_after_n_counts_per_node() {
        let mut o = Overruns {
            policy: OverrunPolicy::StopAfter(3),
            grace: 0,
            counted: [0; MAX_NODES],
        };
        assert_eq!(o.count(1, 0b10, &names()), None);
        assert_eq!(o.count(2, 0b01, &names()), None);
        assert_eq!(o.count(3, 0b10, &names()), None);
        let f = o.count(4, 0b10, &names()).unwrap().to_string();
        assert!(f.contains("node `emulator` missed 3 deadlines"), "{f}");
        let mut w = Overruns {
            policy: OverrunPolicy::Warn,
            grace: 0,
            counted: [0; MAX_NODES],
        };
        for k in 0..100 {
            assert_eq!(w.count(k, 0b11, &names()), None);
        }
        assert_eq!(w.counted[..2], [100, 100]);
    }
}
