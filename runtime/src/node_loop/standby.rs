//! A standby process: its node's ports open and connected, no node built. It waits for an
//! [`Order`] to become a generation (a swap's new process), and a replaced generation that
//! is ordered back waits here again. So a swap starts no process and opens no port while
//! the loop runs, and the end of the generation it replaced closes none: on a loaded core
//! those are what cost the cycles around a swap. Between orders the process answers the
//! start-up's CONNECT and ends on STOP, a signal or its supervisor's end.

use super::outputs::Outputs;
use super::reporter::Reporter;
use crate::bus::{self, Bus, Sub, Waker};
use crate::clock::now_ns;
use crate::frame::{Done, Order, Tick};
use crate::node::NodeEnv;
use anyhow::{Result, anyhow};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The service of node `name`'s orders (relative to the instance's).
pub(crate) fn service(name: &str) -> String {
    format!("order/{name}")
}

/// The waker of node `name`'s standby process (`wake/standby/NAME`): the supervisor
/// notifies it with an order, at CONNECT and at STOP.
pub(crate) fn waker_name(name: &str) -> String {
    format!("standby/{name}")
}

/// How often a standby process looks at its supervisor and its ticks without a wake-up.
const LOOK: Duration = Duration::from_millis(100);

/// A process's orders: read as they come, kept until they are its own.
pub(super) struct Orders {
    sub: Sub<Order>,
    waker: Waker,
    pending: RefCell<VecDeque<Order>>,
}

impl Orders {
    /// The orders of node `name`.
    pub(super) fn open(bus: &Bus, name: &str) -> Result<Orders> {
        Ok(Orders {
            sub: bus.subscriber::<Order>(&service(name))?,
            waker: bus.waker(&waker_name(name))?,
            pending: RefCell::new(VecDeque::new()),
        })
    }

    fn read(&self) {
        let mut p = self.pending.borrow_mut();
        let _ = bus::drain(&self.sub, |o| p.push_back(o));
    }

    /// Whether an order has sent generation `generation` back to standby (orders for the
    /// standby that came with it are kept, in order).
    pub(super) fn retires(&self, generation: u32) -> bool {
        self.read();
        let mut p = self.pending.borrow_mut();
        match p
            .iter()
            .position(|o| o.to == generation && o.generation == 0)
        {
            Some(i) => {
                // Orders before it were for a generation this process no longer is.
                p.drain(..=i);
                true
            }
            None => false,
        }
    }

    /// The next order for the standby, if one came.
    fn next(&self) -> Option<Order> {
        self.read();
        let mut p = self.pending.borrow_mut();
        while let Some(o) = p.pop_front() {
            if o.to == 0 && o.generation != 0 {
                return Some(o);
            }
        }
        None
    }
}

/// Stands by until an order makes this process a generation (`Some`), or until the run
/// ends (`None`: a STOP tick, SIGINT or SIGTERM).
pub(super) fn stand_by(
    env: &NodeEnv,
    stop: &AtomicBool,
    orders: &Orders,
    ticks: &Sub<Tick>,
    outputs: &Outputs,
    reporter: &Reporter,
) -> Result<Option<Order>> {
    reporter.become_generation(0);
    loop {
        if let Some(o) = orders.next() {
            return Ok(Some(o));
        }
        let (mut end, mut connect) = (false, false);
        let _ = bus::drain_ref(ticks, |t: &Tick| match t.command {
            Tick::STOP => end = true,
            Tick::CONNECT => connect = true,
            _ => {}
        });
        if end || stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        if connect {
            outputs.pubs.iter().for_each(bus::connect);
            reporter.connect();
            reporter.send(u64::MAX, now_ns(), 0, Done::CONNECTED | Done::STANDBY)?;
        }
        if let Some(pid) = env.supervisor
            && !crate::process::parent_alive(pid)
        {
            return Err(anyhow!(
                "the supervisor is gone; node `{}` (standby) stops",
                env.name
            ));
        }
        orders.waker.wait(LOOK);
    }
}
