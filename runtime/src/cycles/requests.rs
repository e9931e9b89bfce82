//! The control requests the cycle loop serves between cycles (`hil swap`, `hil set`), the
//! parameter changes it replays, and the status it writes for the control plane.

use super::Cycles;
use crate::bus;
use crate::clock::now_ns;
use crate::control::{Reply, Request, Status};
use crate::error::RunError;
use crate::frame::ParamSet;

impl Cycles<'_> {
    /// Serves the requests that came in, before tick `k`: a swap goes to the lifecycle, a
    /// parameter change takes effect from the cycle the pacing says.
    pub(super) fn take_requests(&mut self, k: u64) {
        let Some(c) = self.control else { return };
        while let Ok((req, reply)) = c.requests.try_recv() {
            match req {
                Request::Swap(r) => self.life.request_swap(r, reply, k),
                Request::Set(r) => {
                    let at = self.pacing.set_from(k);
                    let _ = reply.send(self.set(&r.node, r.param, r.value, at));
                }
                _ => {
                    let _ = reply.send(Reply::error("not for the loop"));
                }
            }
        }
    }

    /// Replays the parameter changes of the swap log due by cycle `k`; returns the failure
    /// of one that could not be made.
    pub(super) fn replay_sets_due(&mut self, k: u64) -> Option<RunError> {
        let mut failure = None;
        while self.replay_sets.front().is_some_and(|e| e.cycle <= k) {
            let e = self.replay_sets.pop_front().expect("checked");
            let r = self.set(&e.node, e.index, e.value, e.cycle);
            if let Some(why) = r.error {
                failure = Some(RunError::NodeFailed(format!(
                    "replaying {}.{} = {}: {why}",
                    e.node, e.param, e.value
                )));
            }
        }
        failure
    }

    /// Announces that tunable `param` of node `node` takes `value` from cycle `at` on: tells
    /// the node, records the value and logs the change.
    fn set(&mut self, node: &str, param: usize, value: f64, at: u64) -> Reply {
        use crate::control::SetDone;
        let Some(i) = self.life.index(node) else {
            return Reply::error(format!("no node `{node}` in this run"));
        };
        if self.params[i].is_none() {
            match self
                .ports
                .bus
                .publisher::<ParamSet>(&format!("param/{node}"))
            {
                Ok(p) => {
                    bus::connect(&p);
                    self.params[i] = Some(p);
                }
                Err(e) => return Reply::error(format!("{e:#}")),
            }
        }
        let Some(name) = self.life.set_param(i, param, value) else {
            return Reply::error(format!("node `{node}` has no parameter #{param}"));
        };
        let msg = ParamSet {
            at_cycle: at,
            value,
            param: param as u32,
            reserved: 0,
        };
        if let Err(e) = bus::send(self.params[i].as_ref().expect("made above"), msg) {
            return Reply::error(format!("{e:#}"));
        }
        if let Some(log) = self.life.log() {
            let entry = crate::swaplog::LogEntry::Set(crate::swaplog::SetEntry {
                node: node.to_string(),
                param: name.clone(),
                index: param,
                value,
                cycle: at,
            });
            if let Err(e) = crate::swaplog::append(log, &entry) {
                eprintln!("warning: {e:#}");
            }
        }
        // `hil get` reads the status: let it see the new value at once.
        self.snapshot();
        let mut r = Reply::ok();
        r.set = Some(SetDone {
            node: node.to_string(),
            param: name,
            value,
            cycle: at,
        });
        r
    }

    /// Sends the replies of swaps that ended, after the status shows their outcome (a
    /// client that asks for the status next sees what it was told).
    pub(super) fn send_replies(&mut self) {
        let replies = self.life.replies();
        if replies.is_empty() {
            return;
        }
        self.snapshot();
        for (to, reply) in replies {
            let _ = to.send(reply);
        }
    }

    /// Writes the status the control plane serves.
    pub(super) fn snapshot(&self) {
        let Some(c) = self.control else { return };
        let s = Status {
            instance: self.summary.instance.clone(),
            graph: self.graph.file.display().to_string(),
            pid: std::process::id(),
            mode: self.summary.mode.clone(),
            rate_hz: self.graph.spec.rate_hz,
            cycle: self.last_cycle,
            missed_cycles: self.summary.missed_cycles,
            fallback_cycles: self.summary.fallback_cycles,
            uptime_s: now_ns().saturating_sub(self.t_start) as f64 * 1e-9,
            nodes: self.life.status(&self.summary.misses),
            // Filled by the control thread from the drivers' trips when it answers.
            trips: Vec::new(),
            latency: self.live.clone(),
        };
        if let Ok(mut g) = c.status.lock() {
            *g = s;
        }
    }
}
