//! What `hil status` shows of a run's processes: per node its active generation, state,
//! restarts, misses and parameters, and a swap's new process in shadow.

use super::Lifecycle;
use crate::control::NodeStatus;

impl Lifecycle {
    /// The status of every node's processes.
    pub fn status(&self, misses: &std::collections::BTreeMap<String, u64>) -> Vec<NodeStatus> {
        let mut out = Vec::new();
        for (i, s) in self.slots.iter().enumerate() {
            let generation = self.gens.current[i];
            let pid = |g: u32| {
                self.procs
                    .iter()
                    .find(|c| c.name == s.info.name && c.generation == g && c.status.is_none())
                    .map_or(0, |c| c.child.id())
            };
            let state = if s.stopped {
                "down"
            } else if s.down.is_some() {
                "starting"
            } else {
                "active"
            };
            // A node that is down or restarting: the last generation started for it.
            let generation = if s.stopped || s.down.is_some() {
                generation.max(s.next_generation - 1)
            } else {
                generation
            };
            out.push(NodeStatus {
                name: s.info.name.clone(),
                kind: s.info.kind.clone(),
                pid: if s.down.is_some() || s.stopped {
                    0
                } else {
                    pid(generation)
                },
                generation,
                state: state.into(),
                restarts: s.budget.total,
                misses: misses.get(&s.info.name).copied().unwrap_or(0),
                worst_latency_us: s.worst_latency_ns as f64 / 1e3,
                uptime_s: s.activated.elapsed().as_secs_f64(),
                last_restart_ms: s.last_restart_ms,
                params: s.info.tunables.clone(),
                cause: if s.stopped || s.down.is_some() {
                    s.cause.clone()
                } else {
                    None
                },
            });
            if let Some(w) = &s.swap
                && w.switched.is_none()
            {
                out.push(NodeStatus {
                    name: s.info.name.clone(),
                    kind: s.info.kind.clone(),
                    pid: pid(w.generation),
                    generation: w.generation,
                    state: if w.ready { "shadow" } else { "starting" }.into(),
                    restarts: 0,
                    misses: w.warmup.misses as u64,
                    worst_latency_us: 0.0,
                    uptime_s: w.started.elapsed().as_secs_f64(),
                    last_restart_ms: None,
                    params: w.info.tunables.clone(),
                    cause: None,
                });
            }
        }
        out
    }
}
