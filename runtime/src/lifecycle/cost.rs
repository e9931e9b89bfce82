//! What a swap costs the run: the boundaries of its phases ([`SwapCost::PHASES`]) on the
//! clock every process shares, and the cycles that missed, fell back or were skipped, each
//! counted in the phase its scheduled start falls in. The supervisor marks what it does
//! (the request, the spawn, the switch cycle's start, the stop of the replaced generation,
//! its reaped exit); the new process's READY report says when it began, attached and had
//! built its node.

use crate::summary::{SwapCost, SwapPhase};

/// The boundaries of a swap's phases, in order: phase `i` of [`SwapCost::PHASES`] ends at
/// mark `i + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mark {
    /// The loop took the request (the control plane had validated it).
    Requested,
    /// `spawn` returned in the supervisor.
    Spawned,
    /// The new process began to read its environment.
    Entered,
    /// It had opened its bus ports.
    Attached,
    /// It had built its node and reported READY.
    Ready,
    /// The switch cycle K began.
    Switched,
    /// The replaced generation was told to stop.
    Retired,
    /// The replaced generation's exit was reaped.
    Exited,
    /// [`AFTER`] cycles after the exit.
    End,
}

/// Marks in all: one more than phases.
const MARKS: usize = SwapCost::PHASES.len() + 1;

/// Cycles after the replaced generation's exit that still count against the swap.
pub(super) const AFTER: u64 = 20;

/// A cycle of a swap that missed, fell back or was skipped.
#[derive(Debug, Clone, Copy)]
struct Bad {
    t_ns: u64,
    missed: bool,
    fallback: bool,
    skipped: u32,
}

/// The phases of one swap as they pass, and its bad cycles.
#[derive(Debug, Clone)]
pub(super) struct Tally {
    node: String,
    generation: u32,
    /// The replaced generation, once the switch is announced.
    pub old: Option<u32>,
    /// The switch cycle K, once announced.
    pub cycle: Option<u64>,
    marks: [Option<u64>; MARKS],
    bad: Vec<Bad>,
}

impl Tally {
    /// A swap of `node` to `generation` requested at `now` (ns).
    pub fn new(node: &str, generation: u32, now: u64) -> Tally {
        let mut marks = [None; MARKS];
        marks[Mark::Requested as usize] = Some(now);
        Tally {
            node: node.to_string(),
            generation,
            old: None,
            cycle: None,
            marks,
            bad: Vec::new(),
        }
    }

    /// Sets mark `m` at `t_ns` (the first time only; 0 is no time).
    pub fn mark(&mut self, m: Mark, t_ns: u64) {
        if t_ns != 0 {
            self.marks[m as usize].get_or_insert(t_ns);
        }
    }

    /// Whether this is the swap that replaced generation `generation` of node `node`.
    pub fn replaces(&self, node: &str, generation: u32) -> bool {
        self.node == node && self.old == Some(generation)
    }

    /// Cycle `c` started (scheduled) at `t_ns` closed: counts it if it missed, fell back
    /// or followed skipped cycles. Returns whether the tally is complete: the cycle began
    /// after its end.
    pub fn closed(
        &mut self,
        c: u64,
        t_ns: u64,
        missed: bool,
        fallback: bool,
        skipped: u32,
    ) -> bool {
        if self.cycle == Some(c) {
            self.mark(Mark::Switched, t_ns);
        }
        if self.marks[Mark::End as usize].is_some_and(|end| t_ns >= end) {
            return true;
        }
        if missed || fallback || skipped > 0 {
            self.bad.push(Bad {
                t_ns,
                missed,
                fallback,
                skipped,
            });
        }
        false
    }

    /// The replaced generation exited at `t_ns`: the tally ends [`AFTER`] periods later.
    pub fn exited(&mut self, t_ns: u64, period_ns: u64) {
        self.mark(Mark::Exited, t_ns);
        self.mark(Mark::End, t_ns + AFTER * period_ns);
    }

    /// The cost: a phase for every mark that was seen after the first, each with its bad
    /// cycles (the cycles after the last mark seen go to the last phase).
    pub fn cost(&self) -> SwapCost {
        let seen: Vec<(usize, u64)> = self
            .marks
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.map(|t| (i, t)))
            .collect();
        let mut phases = Vec::new();
        for (n, w) in seen.windows(2).enumerate() {
            let ((_, from), (i, to)) = (w[0], w[1]);
            let last = n + 2 == seen.len();
            let mut p = SwapPhase {
                name: SwapCost::PHASES[i - 1],
                seconds: to.saturating_sub(from) as f64 * 1e-9,
                missed: 0,
                fallback: 0,
                skipped: 0,
            };
            for b in self
                .bad
                .iter()
                .filter(|b| b.t_ns >= from && (b.t_ns < to || last))
            {
                p.missed += b.missed as u32;
                p.fallback += b.fallback as u32;
                p.skipped += b.skipped;
            }
            phases.push(p);
        }
        SwapCost {
            node: self.node.clone(),
            generation: self.generation,
            cycle: self.cycle.unwrap_or(0),
            phases,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A swap at 1 kHz, every mark seen: each bad cycle lands in the phase its start
    /// falls in, and the tally ends 20 periods after the exit.
    #[test]
    fn bad_cycles_go_to_the_phase_they_started_in() {
        let mut t = Tally::new("emulator", 2, 100 * MS);
        t.mark(Mark::Spawned, 102 * MS);
        t.mark(Mark::Entered, 110 * MS);
        t.mark(Mark::Attached, 115 * MS);
        t.mark(Mark::Ready, 120 * MS);
        t.cycle = Some(200);
        t.old = Some(1);
        // Cycle k starts at k ms.
        let closed = |t: &mut Tally, k: u64, missed: bool, fallback: bool| {
            t.closed(k, k * MS, missed, fallback, 0)
        };
        assert!(!closed(&mut t, 101, true, false)); // spawn
        assert!(!closed(&mut t, 111, true, true)); // attach
        assert!(!closed(&mut t, 150, false, false)); // warm-up, clean
        assert!(!closed(&mut t, 200, false, false)); // K: the switch mark
        t.mark(Mark::Retired, 221 * MS);
        assert!(!closed(&mut t, 221, true, false)); // stop
        t.exited(224 * MS, MS);
        assert!(!closed(&mut t, 230, false, true)); // after
        assert!(
            closed(&mut t, 244, true, false),
            "ends 20 periods after the exit"
        );
        let c = t.cost();
        let names: Vec<_> = c.phases.iter().map(|p| p.name).collect();
        assert_eq!(names, SwapCost::PHASES);
        let of = |n: &str| c.phases.iter().find(|p| p.name == n).unwrap().clone();
        assert_eq!((of("spawn").missed, of("spawn").fallback), (1, 0));
        assert!((of("spawn").seconds - 0.002).abs() < 1e-12);
        assert_eq!((of("attach").missed, of("attach").fallback), (1, 1));
        assert_eq!(
            of("warm-up").missed + of("exec").missed + of("build").missed,
            0
        );
        assert!((of("warm-up").seconds - 0.080).abs() < 1e-12);
        assert_eq!(of("stop").missed, 1);
        assert_eq!(of("after").fallback, 1);
        assert_eq!(
            (c.node.as_str(), c.generation, c.cycle),
            ("emulator", 2, 200)
        );
    }

    /// A mark not seen (a process that does not say when it began) merges its phase
    /// into the next; a run that ended before the exit leaves the rest out.
    #[test]
    fn missing_marks_merge_phases() {
        let mut t = Tally::new("emulator", 3, 0);
        t.mark(Mark::Spawned, MS);
        t.mark(Mark::Entered, 0); // not known: no mark
        t.mark(Mark::Ready, 5 * MS);
        t.closed(3, 3 * MS, true, false, 2);
        let c = t.cost();
        let names: Vec<_> = c.phases.iter().map(|p| p.name).collect();
        assert_eq!(names, ["spawn", "build"]);
        assert_eq!((c.phases[1].missed, c.phases[1].skipped), (1, 2));
    }
}
