//! Standby processes: per node that computes, one `hil node` process with the node's ports
//! open and connected and no node built, which a swap orders to become its new generation
//! instead of starting a process; the generation a swap replaced is ordered back to
//! standby instead of being stopped. So a swap starts no process, opens no port and ends
//! none while the loop runs: on a 2-vCPU machine those, not the warm-up or the switch,
//! cost the cycles around a swap (docs/benchmarks.md, "What a swap costs, phase by
//! phase").
//!
//! In realtime every node that computes and runs as a built-in kind gets its standby at
//! start-up, before cycle 0. In lockstep, where the wall clock costs nothing, none is
//! started ahead, but a replaced generation stands by all the same, so that both paths
//! are run by the lockstep tests. A swap to a user's program (`Exec`), or one that finds no
//! standby (it crashed, or another swap took it), starts a process as before.

use super::Lifecycle;
use crate::bus::{self, Bus, Pub};
use crate::frame::Order;
use crate::graph::NodeInfo;
use crate::kind::{Launch, Role};
use crate::node_loop::{order_service, standby_waker};
use crate::process::ChildProc;
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

/// The supervisor's end of a node's orders.
pub(crate) struct OrderPorts {
    publisher: Pub<Order>,
    notifier: Notifier<ipc::Service>,
}

impl OrderPorts {
    /// Sends `order` and wakes the standby process.
    fn send(&self, order: Order) -> Result<()> {
        bus::send(&self.publisher, order)?;
        bus::wake(&self.notifier);
        Ok(())
    }
}

impl Lifecycle {
    /// Opens the order ports of every node that computes (before any process starts).
    pub fn open_orders(&mut self, bus: &Bus) -> Result<()> {
        self.orders = self
            .slots
            .iter()
            .map(|s| {
                (s.info.role == Role::Compute)
                    .then(|| {
                        Ok::<_, anyhow::Error>(OrderPorts {
                            publisher: bus.publisher::<Order>(&order_service(&s.info.name))?,
                            notifier: bus.notifier(&standby_waker(&s.info.name))?,
                        })
                    })
                    .transpose()
            })
            .collect::<Result<_>>()?;
        Ok(())
    }

    /// Connects the order publishers to the processes' subscribers now (start-up).
    pub fn connect_orders(&self) {
        for o in self.orders.iter().flatten() {
            bus::connect(&o.publisher);
        }
    }

    /// Wakes every standby process (it looks at the ticks: CONNECT, STOP).
    pub fn wake_standbys(&self) {
        for o in self.orders.iter().flatten() {
            bus::wake(&o.notifier);
        }
    }

    /// Whether node `i` can have a standby process: it computes, runs as a built-in kind,
    /// and its orders are open.
    fn may_stand_by(&self, i: usize, info: &NodeInfo) -> bool {
        self.orders.get(i).is_some_and(Option::is_some) && matches!(info.launch, Launch::BuiltIn)
    }

    /// Starts the standby processes of a realtime run (none in lockstep).
    pub(super) fn start_standbys(&mut self) -> Result<()> {
        if self.pacing.waits_for_every_node() {
            return Ok(());
        }
        for i in 0..self.slots.len() {
            if self.may_stand_by(i, &self.slots[i].info) {
                let c = self.spawner.spawn_standby(&self.slots[i].info)?;
                self.procs.push(c);
            }
        }
        Ok(())
    }

    /// By node: whether a standby process runs for it (start-up awaits their reports).
    pub fn standbys(&mut self) -> Vec<bool> {
        (0..self.slots.len())
            .map(|i| self.standby(i).is_some())
            .collect()
    }

    /// The live standby process of node `i`.
    fn standby(&mut self, i: usize) -> Option<&mut ChildProc> {
        let name = &self.slots[i].info.name;
        self.procs
            .iter_mut()
            .filter(|c| &c.name == name && c.generation == 0)
            .find_map(|c| c.poll().is_none().then_some(c))
    }

    /// A swap of node `i` to `info` as generation `generation`, from cycle `first`: orders
    /// the standby process to become it. Returns false (nothing done) when there is no
    /// standby or `info` is not a built-in kind.
    pub(super) fn order_standby(
        &mut self,
        i: usize,
        info: &NodeInfo,
        generation: u32,
        first: Option<u64>,
    ) -> Result<bool> {
        if !self.may_stand_by(i, info) || self.standby(i).is_none() {
            return Ok(false);
        }
        self.spawner.write_entry(info, generation)?;
        let order = Order {
            first_cycle: first.unwrap_or(u64::MAX),
            to: 0,
            generation,
            shadow: 1,
            reserved: 0,
        };
        self.orders[i].as_ref().expect("checked").send(order)?;
        let c = self.standby(i).expect("checked");
        c.generation = generation;
        c.settled = false;
        c.started = std::time::Instant::now();
        Ok(true)
    }

    /// Sends the replaced generation `old` of node `i` back to standby instead of stopping
    /// it, when the node may stand by and has no standby process. Returns whether it did.
    pub(super) fn order_back(&mut self, i: usize, old: u32) -> bool {
        let info = self.slots[i].info.clone();
        if !self.may_stand_by(i, &info) || self.standby(i).is_some() {
            return false;
        }
        let Some(c) = self.proc(i, old) else {
            return false;
        };
        if c.poll().is_some() {
            return false;
        }
        let order = Order {
            first_cycle: u64::MAX,
            to: old,
            generation: 0,
            shadow: 0,
            reserved: 0,
        };
        if self.orders[i]
            .as_ref()
            .expect("checked")
            .send(order)
            .is_err()
        {
            return false;
        }
        let c = self.proc(i, old).expect("checked");
        c.generation = 0;
        c.settled = true;
        true
    }
}
