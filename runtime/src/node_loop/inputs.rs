//! A node's inputs: the last frames of each producer (up to two generations during a
//! swap), the frame chosen for a cycle, and the blend between generations.

use crate::bus::Sub;
use crate::frame::{Frame, Generations};

/// The last frames of one input: four cycles of up to two generations of the producer
/// (during a swap the old and the new process both publish).
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Recent {
    frames: [Option<Frame>; 8],
    next: usize,
}

impl Recent {
    /// Keeps `f` unless it is a safe-state frame, which belongs to no cycle.
    pub(crate) fn put(&mut self, f: Frame) {
        if f.flags & Frame::SAFE == 0 {
            self.frames[self.next] = Some(f);
            self.next = (self.next + 1) % self.frames.len();
        }
    }
    /// The frame of `generation` for cycle `cycle` itself, if it has come.
    pub(crate) fn exact(&self, cycle: u64, generation: u32) -> Option<&Frame> {
        self.find(cycle, generation)
    }
    fn find(&self, cycle: u64, generation: u32) -> Option<&Frame> {
        self.frames
            .iter()
            .flatten()
            .find(|f| f.cycle == cycle && f.generation == generation)
    }
    fn newest(&self, generation: u32) -> Option<&Frame> {
        self.frames
            .iter()
            .flatten()
            .filter(|f| f.generation == generation)
            .max_by_key(|f| f.cycle)
    }
    /// Whether waiting longer can still bring the frame of cycle `need` from `generation`.
    pub(crate) fn lacks(&self, need: u64, generation: u32) -> bool {
        self.find(need, generation).is_none()
            && self.newest(generation).is_none_or(|f| f.cycle < need)
    }
    /// The frame of `generation` to use for cycle `need`: its own, else (a producer that
    /// ran ahead of a late consumer) the newest one after it; `None` when neither has come.
    pub(crate) fn choose(&self, need: u64, generation: u32) -> Option<&Frame> {
        self.find(need, generation)
            .or_else(|| self.newest(generation).filter(|f| f.cycle > need))
    }
}

/// Reads input values for cycle `need` of a producer whose generations are `gens` (node
/// index `producer`): the active generation's frame, mixed with the previous one's during
/// a blend; only the frames of cycle `need` itself when `exact` (a process in shadow).
/// Writes the values through `map` into `out`; false when the frame is missing.
pub(super) fn read_input(
    recent: &Recent,
    gens: &Generations,
    producer: usize,
    need: u64,
    map: &[usize],
    exact: bool,
    out: &mut [f64],
) -> bool {
    let choose = |g: u32| {
        if exact {
            recent.exact(need, g)
        } else {
            recent.choose(need, g)
        }
    };
    let Some(f) = choose(gens.active(producer, need)) else {
        return false;
    };
    let old = gens
        .blend_weight(producer, need)
        .and_then(|w| Some((w, choose(gens.previous[producer])?)));
    for (j, &src) in map.iter().enumerate() {
        out[j] = match old {
            Some((w, o)) => (1.0 - w) * o.values[src] + w * f.values[src],
            None => f.values[src],
        };
    }
    true
}

/// One input's subscription.
pub(super) struct InState {
    pub(super) sub: Option<Sub<Frame>>,
    pub(super) recent: Recent,
    /// Index of the producing node.
    pub(super) producer: usize,
    pub(super) map: Vec<usize>,
    pub(super) delay: u64,
    /// Consecutive cycles without a fresh frame (0: the last cycle had one).
    pub(super) fallen: u64,
    /// The values of the last fresh frame, which the fallback holds and ramps down.
    pub(super) last: [f64; crate::frame::MAX_SIGNALS],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(cycle: u64, v: f64) -> Frame {
        let mut f = Frame::header(cycle, 0, 1, 0);
        f.values[0] = v;
        f
    }

    #[test]
    fn the_frame_of_the_cycle_is_chosen() {
        let mut r = Recent::default();
        assert!(r.lacks(0, 1));
        assert!(r.choose(0, 1).is_none());
        r.put(frame(0, 1.0));
        r.put(frame(1, 2.0));
        assert!(!r.lacks(1, 1));
        assert_eq!(r.choose(1, 1).unwrap().values[0], 2.0);
        assert_eq!(r.choose(0, 1).unwrap().values[0], 1.0);
        // Cycle 2 has not come: wait for it, nothing to use yet.
        assert!(r.lacks(2, 1));
        assert!(r.choose(2, 1).is_none());
    }

    #[test]
    fn a_late_consumer_takes_the_newest_frame_after_its_cycle() {
        let mut r = Recent::default();
        for k in 0..11 {
            r.put(frame(k, k as f64));
        }
        // Cycle 1 is long gone: the newest frame (10) stands in.
        assert!(!r.lacks(1, 1));
        assert_eq!(r.choose(1, 1).unwrap().cycle, 10);
        assert_eq!(r.choose(5, 1).unwrap().cycle, 5);
        // A process in shadow takes only the cycle's own frame: none for cycle 1.
        assert!(r.exact(1, 1).is_none());
        assert_eq!(r.exact(5, 1).unwrap().cycle, 5);
        let (g, mut out) = (Generations::first(), [0.0]);
        assert!(!read_input(&r, &g, 0, 1, &[0], true, &mut out));
        assert!(read_input(&r, &g, 0, 1, &[0], false, &mut out) && out[0] == 10.0);
        // A frame older than the cycle never stands in for it.
        assert!(r.choose(11, 1).is_none());
        // A safe-state frame is no cycle's frame.
        let mut safe = frame(11, 0.0);
        safe.flags = Frame::SAFE;
        r.put(safe);
        assert!(r.choose(11, 1).is_none());
    }

    fn gen_frame(cycle: u64, generation: u32, v: f64) -> Frame {
        let mut f = Frame::header(cycle, 0, generation, 0);
        f.values[0] = v;
        f
    }

    #[test]
    fn consumers_switch_generation_at_the_announced_cycle() {
        let mut r = Recent::default();
        for k in 8..12 {
            r.put(gen_frame(k, 1, 1.0));
            r.put(gen_frame(k, 2, 2.0));
        }
        let mut g = Generations::first();
        g.switch(3, 2, 10, 0);
        let mut out = [0.0];
        for (k, want) in [(8, 1.0), (9, 1.0), (10, 2.0), (11, 2.0)] {
            assert!(read_input(&r, &g, 3, k, &[0], false, &mut out));
            assert_eq!(out[0], want, "cycle {k}");
        }
        // The new generation's frame of cycle 12 has not come: waiting can still bring it.
        assert!(r.lacks(12, g.active(3, 12)));
    }

    #[test]
    fn a_blend_ramps_from_the_old_output_to_the_new() {
        let mut r = Recent::default();
        for k in 10..14 {
            r.put(gen_frame(k, 1, 0.0));
            r.put(gen_frame(k, 2, 4.0));
        }
        let mut g = Generations::first();
        g.switch(0, 2, 10, 3);
        let mut out = [0.0];
        for (k, want) in [(10, 1.0), (11, 2.0), (12, 3.0), (13, 4.0)] {
            assert!(read_input(&r, &g, 0, k, &[0], false, &mut out));
            assert!((out[0] - want).abs() < 1e-12, "cycle {k}: {}", out[0]);
        }
    }
}
