//! The wire formats that travel over iceoryx2. Their layout (offsets, types) and their
//! iceoryx2 type names (`hil::Frame`, ...) are stable: foreign readers (Python, C) rely on
//! them, and the tests below pin them (docs/architecture.md lists them).
//!
//! Every data port carries one universal [`Frame`]: a header (cycle, time stamp, generation,
//! flags) and a fixed array of `f64` signals whose names come from the port's schema in the
//! graph. Recorder, CLI and foreign clients (iceoryx2 has C and Python bindings) can read any
//! port without knowing Rust types. The control plane uses [`Tick`] (supervisor → nodes),
//! [`Done`] (nodes → supervisor) and [`CycleReport`] (supervisor → recorder).

use iceoryx2::prelude::ZeroCopySend;

/// Most signals one port can carry.
pub const MAX_SIGNALS: usize = 32;
/// Most nodes one graph can hold.
pub const MAX_NODES: usize = 32;
/// Most input (and output) ports one node can have: the width of [`Done::fallback_mask`].
pub const MAX_PORTS: usize = 64;

/// One sample of one port for one cycle.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Frame")]
pub struct Frame {
    /// Cycle number k this frame belongs to.
    pub cycle: u64,
    /// CLOCK_MONOTONIC time at which the frame was published, ns.
    pub stamp_ns: u64,
    /// Generation of the producing process (1 for the first).
    pub generation: u32,
    /// Bit flags, see [`Frame::FALLBACK`] and [`Frame::SAFE`].
    pub flags: u32,
    /// Number of valid entries in `values`.
    pub len: u32,
    /// Padding, always zero.
    pub reserved: u32,
    /// Signal values in the order of the port's schema (SI units).
    pub values: [f64; MAX_SIGNALS],
}

impl Frame {
    /// Flag: the producer applied the fallback on at least one input in this cycle (the
    /// outputs it computed after that carry the flag).
    pub const FALLBACK: u32 = 1;
    /// Flag: the producer's outputs in its safe state, published when it entered it
    /// (cycle `u64::MAX`); no consumer of a cycle takes it, observers (probes, tests) do.
    pub const SAFE: u32 = 2;
    /// Flag: a driver's limit tripped in this cycle ([`crate::limits`]); the trace's
    /// `flags.limit` column.
    pub const LIMIT: u32 = 4;

    /// A frame of `cycle` stamped `stamp_ns` (CLOCK_MONOTONIC, ns), no signals yet.
    pub fn header(cycle: u64, stamp_ns: u64, generation: u32, flags: u32) -> Self {
        Frame {
            cycle,
            stamp_ns,
            generation,
            flags,
            len: 0,
            reserved: 0,
            values: [0.0; MAX_SIGNALS],
        }
    }

    /// A copy of the header and the `len` valid values (the rest zero), reading no more of
    /// `self` than that.
    pub fn used(&self) -> Frame {
        let mut f = Frame::header(self.cycle, self.stamp_ns, self.generation, self.flags);
        let n = (self.len as usize).min(MAX_SIGNALS);
        f.len = n as u32;
        f.values[..n].copy_from_slice(&self.values[..n]);
        f
    }
}

/// Start of a cycle, published by the supervisor to every node.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Tick")]
pub struct Tick {
    /// Cycle number k.
    pub cycle: u64,
    /// Model time of the cycle start, k·T, ns.
    pub t_ns: u64,
    /// Absolute CLOCK_MONOTONIC deadline of the actuate step, ns; 0 = none (lockstep).
    pub deadline_ns: u64,
    /// Cycle period T, ns.
    pub period_ns: u64,
    /// What to do: [`Tick::RUN`] or [`Tick::STOP`].
    pub command: u32,
    /// Padding, always zero.
    pub reserved: u32,
    /// Which process of each node is active, and since when.
    pub generations: Generations,
}

/// The generations of the nodes of a graph as a tick announces them: node i runs
/// generation `current[i]` from cycle `since[i]` on and `previous[i]` before it, so a swap
/// or a restart is announced before it takes effect and every consumer switches at the same
/// cycle. With `blend[i] = N > 0` consumers ramp from the previous generation's output to
/// the current one's over cycles `since..since + N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Generations")]
pub struct Generations {
    /// Generation active from `since` on, by node index.
    pub current: [u32; MAX_NODES],
    /// Generation active before `since`.
    pub previous: [u32; MAX_NODES],
    /// First cycle of `current`.
    pub since: [u64; MAX_NODES],
    /// Blend length in cycles (0: switch at once).
    pub blend: [u32; MAX_NODES],
}

impl Generations {
    /// Every node in generation 1 from cycle 0.
    pub fn first() -> Generations {
        Generations {
            current: [1; MAX_NODES],
            previous: [1; MAX_NODES],
            since: [0; MAX_NODES],
            blend: [0; MAX_NODES],
        }
    }

    /// The generation of `node` whose frames count in `cycle`.
    pub fn active(&self, node: usize, cycle: u64) -> u32 {
        if cycle >= self.since[node] {
            self.current[node]
        } else {
            self.previous[node]
        }
    }

    /// During a blend, the weight of the current generation's output in `cycle`, in (0, 1);
    /// `None` outside a blend.
    pub fn blend_weight(&self, node: usize, cycle: u64) -> Option<f64> {
        let n = self.blend[node] as u64;
        let since = self.since[node];
        (n > 0 && cycle >= since && cycle < since + n)
            .then(|| (cycle - since + 1) as f64 / (n + 1) as f64)
    }

    /// Announces `generation` for `node` from cycle `since`, blended over `blend` cycles.
    pub fn switch(&mut self, node: usize, generation: u32, since: u64, blend: u32) {
        self.previous[node] = self.current[node];
        self.current[node] = generation;
        self.since[node] = since;
        self.blend[node] = blend;
    }

    /// The active generation of every node in `cycle`.
    pub fn resolved(&self, cycle: u64) -> [u32; MAX_NODES] {
        std::array::from_fn(|i| self.active(i, cycle))
    }
}

impl Tick {
    /// A copy that holds the generations of the first `nodes` nodes only (the rest as
    /// [`Generations::first`]), reading no more of `self` than that.
    pub fn used(&self, nodes: usize) -> Tick {
        let n = nodes.min(MAX_NODES);
        let g = &self.generations;
        let mut generations = Generations::first();
        generations.current[..n].copy_from_slice(&g.current[..n]);
        generations.previous[..n].copy_from_slice(&g.previous[..n]);
        generations.since[..n].copy_from_slice(&g.since[..n]);
        generations.blend[..n].copy_from_slice(&g.blend[..n]);
        Tick {
            cycle: self.cycle,
            t_ns: self.t_ns,
            deadline_ns: self.deadline_ns,
            period_ns: self.period_ns,
            command: self.command,
            reserved: 0,
            generations,
        }
    }

    /// Run cycle `cycle`.
    pub const RUN: u32 = 0;
    /// Put outputs into the safe state and exit.
    pub const STOP: u32 = 1;
    /// Start-up: connect every publisher to its subscribers now (iceoryx2 connects lazily
    /// on the first send, which would make cycle 0 slow), then report [`Done::CONNECTED`].
    pub const CONNECT: u32 = 2;

    /// Tick `cycle` of a driver-clocked run, as the driver that starts it at `t_k` (ns)
    /// publishes it: the newest announcement's generations and period (`announced`, of
    /// this cycle or an earlier one), this cycle's model time and deadline.
    pub fn clocked(announced: &Tick, cycle: u64, t_k: u64, deadline_after_ns: u64) -> Tick {
        Tick {
            cycle,
            t_ns: cycle * announced.period_ns,
            deadline_ns: t_k + deadline_after_ns,
            command: Tick::RUN,
            ..*announced
        }
    }
}

/// The service on which the supervisor of a driver-clocked run announces each cycle's
/// tick to the drivers, a quarter period ahead (the drivers tick the cycle on `tick`).
pub const ANNOUNCE: &str = "announce";

/// A node's report to the supervisor.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Done")]
pub struct Done {
    /// Index of the node in the graph.
    pub node: u32,
    /// Generation of the reporting process.
    pub generation: u32,
    /// Cycle that was finished (or `u64::MAX` with [`Done::READY`]).
    pub cycle: u64,
    /// CLOCK_MONOTONIC time just before the node published its last output (drivers: when
    /// the commands were applied), ns.
    pub stamp_ns: u64,
    /// Bit mask of the input ports that fell back at the deadline (drivers).
    pub fallback_mask: u64,
    /// Bit flags, see [`Done::READY`].
    pub flags: u32,
    /// Phase of the fallback the node applied in this cycle (drivers): 0 none, 1 hold,
    /// 2 ramp, 3 zero ([`crate::graph::FallbackPhase`]); the highest of its inputs'.
    pub fallback_phase: u32,
    /// CLOCK_MONOTONIC time at which the node woke for this cycle's tick, ns (0: unknown);
    /// with [`Done::READY`], when the process began to read its environment.
    pub woke_ns: u64,
    /// Time the node spent in its own code this cycle (sample and cycle), ns; with
    /// [`Done::READY`], how long building its node took.
    pub busy_ns: u64,
}

impl Done {
    /// A report of `node` (index) in `generation` on `cycle`, stamped `stamp_ns`.
    pub fn new(node: usize, generation: u32, cycle: u64, stamp_ns: u64, flags: u32) -> Done {
        Done {
            node: node as u32,
            generation,
            cycle,
            stamp_ns,
            fallback_mask: 0,
            flags,
            fallback_phase: 0,
            woke_ns: 0,
            busy_ns: 0,
        }
    }

    /// The node has attached all its ports and waits for ticks.
    pub const READY: u32 = 1;
    /// The node failed; it exits after this report.
    pub const FAILED: u32 = 2;
    /// The node has connected its publishers (answer to [`Tick::CONNECT`]).
    pub const CONNECTED: u32 = 4;
    /// With [`Done::READY`] or [`Done::CONNECTED`]: from a standby process (generation 0),
    /// which has opened its ports and waits for an [`Order`].
    pub const STANDBY: u32 = 8;
}

/// An order to a node's processes (`hil/I/order/NODE`), supervisor → node: the process of
/// generation `to` (0: the standby) becomes generation `generation` (0: the standby).
/// A standby process has every port of its node open and connected, so that a swap that
/// takes it starts no process and opens no port while the loop runs; a replaced
/// generation ordered back to standby keeps its ports, so that its end closes none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Order")]
pub struct Order {
    /// First cycle the new generation takes part in (`u64::MAX`: the next it is ticked).
    pub first_cycle: u64,
    /// The generation of the process the order is for (0: the standby).
    pub to: u32,
    /// The generation it becomes (0: back to standby).
    pub generation: u32,
    /// 1: the new generation runs in shadow until the switch ([`crate::process::env::SHADOW`]).
    pub shadow: u32,
    /// Padding, always zero.
    pub reserved: u32,
}

/// A change of a node's tunable parameter (`hil set`), supervisor → the node: parameter
/// `param` (its index among the node's tunables) takes `value` from cycle `at_cycle` on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::ParamSet")]
pub struct ParamSet {
    /// First cycle with the new value.
    pub at_cycle: u64,
    /// The new value (SI).
    pub value: f64,
    /// Index of the parameter among the node's tunables.
    pub param: u32,
    /// Padding, always zero.
    pub reserved: u32,
}

/// The supervisor's verdict on a closed cycle, for the recorder.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::CycleReport")]
pub struct CycleReport {
    /// Cycle number k.
    pub cycle: u64,
    /// Model time k·T, ns.
    pub t_ns: u64,
    /// Bit mask of nodes (by index) that missed the deadline in this cycle.
    pub miss_mask: u64,
    /// 0 when no driver applied a fallback in this cycle, else the phase of the fallback
    /// (the highest among the drivers): 1 hold, 2 ramp, 3 zero
    /// ([`crate::graph::FallbackPhase`]).
    pub fallback: u32,
    /// Realtime: cycles skipped right before this one after the supervisor woke more than
    /// a period late (their numbers are not run; 0 otherwise, always 0 in lockstep).
    pub skipped: u32,
    /// Active generation of each node, by node index.
    pub generations: [u32; MAX_NODES],
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn the_wire_layout_is_what_the_docs_say() {
        assert_eq!(size_of::<Frame>(), 288);
        assert_eq!(
            [
                offset_of!(Frame, cycle),
                offset_of!(Frame, stamp_ns),
                offset_of!(Frame, generation),
                offset_of!(Frame, flags),
                offset_of!(Frame, len),
                offset_of!(Frame, values)
            ],
            [0, 8, 16, 20, 24, 32]
        );
        assert_eq!(size_of::<Generations>(), 640);
        assert_eq!(size_of::<Tick>(), 680);
        assert_eq!(
            [
                offset_of!(Tick, cycle),
                offset_of!(Tick, t_ns),
                offset_of!(Tick, deadline_ns),
                offset_of!(Tick, period_ns),
                offset_of!(Tick, command),
                offset_of!(Tick, generations)
            ],
            [0, 8, 16, 24, 32, 40]
        );
        assert_eq!(
            [
                offset_of!(Generations, current),
                offset_of!(Generations, previous),
                offset_of!(Generations, since),
                offset_of!(Generations, blend)
            ],
            [0, 128, 256, 512]
        );
        assert_eq!(size_of::<Done>(), 56);
        assert_eq!(
            [
                offset_of!(Done, node),
                offset_of!(Done, generation),
                offset_of!(Done, cycle),
                offset_of!(Done, stamp_ns),
                offset_of!(Done, fallback_mask),
                offset_of!(Done, flags),
                offset_of!(Done, fallback_phase),
                offset_of!(Done, woke_ns),
                offset_of!(Done, busy_ns)
            ],
            [0, 4, 8, 16, 24, 32, 36, 40, 48]
        );
        assert_eq!(size_of::<Order>(), 24);
        assert_eq!(
            [
                offset_of!(Order, first_cycle),
                offset_of!(Order, to),
                offset_of!(Order, generation),
                offset_of!(Order, shadow)
            ],
            [0, 8, 12, 16]
        );
        assert_eq!(size_of::<CycleReport>(), 160);
        assert_eq!(
            [
                offset_of!(CycleReport, fallback),
                offset_of!(CycleReport, skipped),
                offset_of!(CycleReport, generations)
            ],
            [24, 28, 32]
        );
        // SAFETY: type_name only returns the name given with the derive.
        unsafe {
            use iceoryx2::prelude::ZeroCopySend;
            assert_eq!(Frame::type_name(), "hil::Frame");
            assert_eq!(Tick::type_name(), "hil::Tick");
        }
    }

    #[test]
    fn partial_copies_keep_what_is_used() {
        let mut f = Frame::header(7, 9, 2, Frame::FALLBACK);
        f.len = 3;
        f.values[..5].copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        let u = f.used();
        assert_eq!((u.cycle, u.stamp_ns, u.generation, u.flags), (7, 9, 2, 1));
        assert_eq!((u.len, &u.values[..4]), (3, &[1.0, 2.0, 3.0, 0.0][..]));
        let mut g = Generations::first();
        g.switch(1, 4, 50, 3);
        g.switch(5, 6, 60, 0);
        let t = Tick {
            cycle: 3,
            t_ns: 30,
            deadline_ns: 31,
            period_ns: 10,
            command: Tick::RUN,
            reserved: 0,
            generations: g,
        };
        let u = t.used(2);
        assert_eq!(
            (u.cycle, u.t_ns, u.deadline_ns, u.period_ns),
            (3, 30, 31, 10)
        );
        assert_eq!(u.generations.active(1, 49), 1);
        assert_eq!(u.generations.active(1, 50), 4);
        assert_eq!(u.generations.blend_weight(1, 50), Some(0.25));
        // Node 5 is beyond the two the copy holds.
        assert_eq!(u.generations.active(5, 60), 1);
        assert_eq!(t.used(MAX_NODES).generations, g);
    }

    #[test]
    fn generations_switch_at_the_announced_cycle() {
        let mut g = Generations::first();
        assert_eq!(g.active(2, 0), 1);
        g.switch(2, 5, 100, 4);
        assert_eq!((g.active(2, 99), g.active(2, 100)), (1, 5));
        assert_eq!(g.blend_weight(2, 99), None);
        assert_eq!(g.blend_weight(2, 100), Some(0.2));
        assert_eq!(g.blend_weight(2, 103), Some(0.8));
        assert_eq!(g.blend_weight(2, 104), None);
        assert_eq!(g.resolved(99)[2], 1);
        assert_eq!(g.resolved(100)[2], 5);
        assert_eq!(g.active(3, 100), 1, "other nodes keep theirs");
    }
}
