//! Observers of a running instance from outside the run: a probe subscribes to any port
//! (or to the supervisor's cycle reports) and reads frames without taking part in the
//! cycle — it is never notified and never waited for, so it cannot slow the loop.

use crate::bus::{Bus, Sub};
use crate::frame::{CycleReport, Frame};
use anyhow::{Result, anyhow};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// An observer attached to the bus of a running instance.
pub struct Probe {
    bus: Bus,
}

impl Probe {
    /// Attaches to `instance`, waiting up to `timeout` for it to run.
    pub fn attach(instance: &str, timeout: Duration) -> Result<Probe> {
        let until = Instant::now() + timeout;
        while !crate::instance::is_running(instance) {
            if Instant::now() > until {
                return Err(anyhow!("instance `{instance}` is not running"));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        static N: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "probe-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Ok(Probe {
            bus: Bus::attach(instance, &name)?,
        })
    }

    /// Subscribes to output `port` of `node`, waiting up to `timeout` for the node to open
    /// it.
    pub fn port(&self, node: &str, port: &str, timeout: Duration) -> Result<Sub<Frame>> {
        self.existing(&format!("port/{node}/{port}"), timeout)
    }

    /// Subscribes to the supervisor's cycle reports (misses, fallback, generations).
    pub fn cycles(&self, timeout: Duration) -> Result<Sub<CycleReport>> {
        self.existing("cycle", timeout)
    }

    fn existing<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
        &self,
        rel: &str,
        timeout: Duration,
    ) -> Result<Sub<T>> {
        let until = Instant::now() + timeout;
        loop {
            match self.bus.subscriber_existing::<T>(rel) {
                Ok(s) => return Ok(s),
                Err(e) if Instant::now() > until => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }
}
