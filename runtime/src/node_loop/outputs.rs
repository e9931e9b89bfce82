//! A node's outputs: publishing a cycle's frames and waking their consumers, the safe
//! state published as such, and what a limit trip does to them.

use super::guarded;
use super::reporter::Reporter;
use crate::bus::{self, Pub};
use crate::clock::now_ns;
use crate::frame::Frame;
use crate::graph::NodeInfo;
use crate::limits::Trip;
use crate::node::{Io, Node, NodeEnv};
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

/// Carries out the trips of one stage: each is recorded in the instance's folder (for the
/// supervisor's status, summary and swap log); `Warn` and `Passive` are said on stderr,
/// `Passive` latches [`Io::passive`]. Returns the cause of a `SafeStop`, if one tripped.
pub(super) fn on_trips(env: &NodeEnv, io: &mut Io, trips: &[Trip]) -> Option<String> {
    let dir = crate::instance::dir_of(&env.instance);
    for t in trips {
        let _ = crate::limits::record(&dir, t);
    }
    crate::limits::carry_out(trips, &mut io.passive)
}

/// A `SafeStop` trip before the actuation: the node's safe state instead of its cycle, its
/// outputs (now safe) published as this cycle's, flagged [`Frame::LIMIT`], and the cycle
/// reported done, so that its row is written before the run ends.
#[allow(clippy::too_many_arguments)]
pub(super) fn safe_stop_cycle<N: Node>(
    node: &mut N,
    io: &mut Io,
    info: &NodeInfo,
    outputs: &Outputs,
    reporter: &Reporter,
    cycle: u64,
    woke: u64,
    busy: u64,
) -> Result<()> {
    guarded("safe_state", || {
        node.safe_state(io);
        Ok(())
    })?;
    let stamp = now_ns();
    outputs.publish(io, info, false, cycle, stamp, Frame::LIMIT)?;
    reporter.send_timed(cycle, stamp, 0, 0, woke, busy)
}

/// A node's output ports and the consumers to wake when they are published.
pub(super) struct Outputs {
    pub(super) pubs: Vec<Pub<Frame>>,
    pub(super) wake: Vec<Notifier<ipc::Service>>,
    pub(super) generation: u32,
}

impl Outputs {
    /// Publishes the outputs that are (`sampled`) or are not sampled, each as a frame of
    /// `cycle` stamped `stamp` with `flags`, and wakes the consumers when any was.
    pub(super) fn publish(
        &self,
        io: &Io,
        info: &NodeInfo,
        sampled: bool,
        cycle: u64,
        stamp: u64,
        flags: u32,
    ) -> Result<()> {
        let header = Frame::header(cycle, stamp, self.generation, flags);
        let mut any = false;
        for (k, o) in info.outputs.iter().enumerate() {
            if o.sampled == sampled {
                let values = io.outputs[k].slice();
                let mut f = header;
                f.len = values.len() as u32;
                f.values[..values.len()].copy_from_slice(values);
                bus::send(&self.pubs[k], f)?;
                any = true;
            }
        }
        if any {
            self.wake.iter().for_each(bus::wake);
        }
        Ok(())
    }

    /// Puts the node into the safe state and publishes every output as it then stands,
    /// flagged [`Frame::SAFE`] (cycle `u64::MAX`): consumers of the cycle ignore such
    /// frames, observers outside the run see what the driver applies now.
    pub(super) fn safe<N: Node>(&self, node: &mut N, io: &mut Io, info: &NodeInfo) -> Result<()> {
        guarded("safe_state", || {
            node.safe_state(io);
            Ok(())
        })?;
        let header = Frame::header(u64::MAX, now_ns(), self.generation, Frame::SAFE);
        for (k, _) in info.outputs.iter().enumerate() {
            let values = io.outputs[k].slice();
            let mut f = header;
            f.len = values.len() as u32;
            f.values[..values.len()].copy_from_slice(values);
            bus::send(&self.pubs[k], f)?;
        }
        Ok(())
    }
}
