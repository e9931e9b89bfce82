//! The wire formats that travel over iceoryx2.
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
}

/// Start of a cycle, published by the supervisor to every node.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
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
    /// Active generation of each node, by node index.
    pub generations: [u32; MAX_NODES],
}

impl Tick {
    /// Run cycle `cycle`.
    pub const RUN: u32 = 0;
    /// Put outputs into the safe state and exit.
    pub const STOP: u32 = 1;
    /// Start-up: connect every publisher to its subscribers now (iceoryx2 connects lazily
    /// on the first send, which would make cycle 0 slow), then report [`Done::CONNECTED`].
    pub const CONNECT: u32 = 2;
}

/// A node's report to the supervisor.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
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
    /// Padding, always zero.
    pub reserved: u32,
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
            reserved: 0,
        }
    }

    /// The node has attached all its ports and waits for ticks.
    pub const READY: u32 = 1;
    /// The node failed; it exits after this report.
    pub const FAILED: u32 = 2;
    /// The node has connected its publishers (answer to [`Tick::CONNECT`]).
    pub const CONNECTED: u32 = 4;
}

/// The supervisor's verdict on a closed cycle, for the recorder.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct CycleReport {
    /// Cycle number k.
    pub cycle: u64,
    /// Model time k·T, ns.
    pub t_ns: u64,
    /// Bit mask of nodes (by index) that missed the deadline in this cycle.
    pub miss_mask: u64,
    /// 1 when a driver applied a fallback in this cycle.
    pub fallback: u32,
    /// Padding, always zero.
    pub reserved: u32,
    /// Active generation of each node, by node index.
    pub generations: [u32; MAX_NODES],
}
