//! The processes of a run over its life: generations, hot swaps and restarts.
//!
//! **Swap** (`hil swap NODE`): the new process is started as generation g+1 on the same
//! inputs and runs in shadow — its frames are published, tagged g+1, and no consumer takes
//! them — until it has met its deadlines for `warmup` cycles in a row. The supervisor then
//! announces in the tick that g+1 is active from cycle K ([`Generations::switch`]); every
//! consumer takes g+1's frames from exactly K (ramping over `blend` cycles if asked), and the
//! old process leaves: back to standby ([`standby`]), or stopped. In realtime the warm-up starts with the first cycle the new
//! process completes; a miss restarts the window, and when it misses too often ([`warmup::WARMUP_TRIES`]) or after
//! [`SWAP_TIMEOUT`] the swap fails and g runs on. In lockstep the loop waits for the new
//! process before the next cycle, so the warm-up starts there and K = start + warmup: a
//! replay of the swap log is byte-identical.
//!
//! **Restart**: when the active process of a node dies (kill, panic, exit), its consumers
//! get no frames and drivers apply the fallback from the next cycle. With `OnFailure` the
//! supervisor starts a new generation after the backoff and activates it at the first
//! cycle after it is ready. A restarted generation that fails at start-up (exits, fails
//! its config, is not ready within the start-up timeout) is a failure too: every failure
//! takes one restart of the budget of `max` within `within` seconds, and the backoff
//! doubles with each (up to [`MAX_BACKOFF`]). With `Never` the run ends at the first
//! failure; past the budget the node stays down and the restart section's `then` decides:
//! `SafeStop` ends the run (exit 1, naming the node and its last failure), `Continue` goes
//! on with the node down (its consumers fall back). A restart starts from the entry the
//! dead generation ran with (kept in memory, with the values `hil set` gave since), never
//! from files re-read. Drivers are never restarted: a driver's crash ends the run.
//!
//! Each generation started by a restart or a swap reads its entry from
//! `node.NAME.GEN.ron` in the instance's folder; the file is removed when that generation
//! ends, so the folder holds at most one per live generation.

mod cost;
mod crashes;
mod restarts;
mod spawner;
mod standby;
mod status;
mod swaps;
#[cfg(test)]
mod tests;
mod warmup;

pub(crate) use spawner::Spawner;

use crate::bus::{Sub, Waker};
use crate::control::{Reply, SwapRequest};
use crate::frame::{Done, Generations};
use crate::graph::{Graph, NodeInfo, RestartThen};
use crate::pacing::Pacing;
use crate::process::ChildProc;
use crate::swaplog::SwapEntry;
use anyhow::Result;
use restarts::Budget;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};
use warmup::Warmup;
/// Cycles the replaced generation runs on (unconsumed) after the switch, or after the end
/// of a blend, before it leaves (to standby, or stopped). The exit of a process costs this
/// 2-vCPU VM 1–4 missed cycles at 1 kHz (measured: misses at exactly the stopping cycle +
/// 0..3, wherever it is put); leaving away from the switch keeps the switch window
/// K−5..K+5 clean, and the cost shows where it is paid.
pub const RETIRE_AFTER: u64 = 20;
/// Longest a swap may take from its request to the switch.
pub const SWAP_TIMEOUT: Duration = Duration::from_secs(20);

/// A crashed node waiting for its new generation.
struct Down {
    crashed: Instant,
    respawn_at: Instant,
    generation: Option<u32>,
    /// When that generation was started (its start-up timeout runs from here).
    spawned: Option<Instant>,
    ready: bool,
}

/// A swap in progress.
struct Swap {
    request: SwapRequest,
    info: NodeInfo,
    generation: u32,
    reply: Option<Sender<Reply>>,
    started: Instant,
    ready: bool,
    /// Its warm-up in shadow.
    warmup: Warmup,
    /// Replay: the switch cycle the log names.
    forced_switch: Option<u64>,
    /// The switch cycle, once announced.
    switched: Option<u64>,
    /// What it costs the run, phase by phase.
    cost: cost::Tally,
}

/// One node's processes.
struct Slot {
    info: NodeInfo,
    /// Its restarts, within the graph's policy for it.
    budget: Budget,
    next_generation: u32,
    last_restart_ms: Option<f64>,
    down: Option<Down>,
    /// Past its restart budget: stays down.
    stopped: bool,
    /// The last failure of the node, for `hil status`.
    cause: Option<String>,
    swap: Option<Swap>,
    /// The previous generation to stop once this cycle has begun.
    retire: Option<(u32, u64)>,
    worst_latency_ns: u64,
    activated: Instant,
}

/// What a report is, for the cycle accounting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Report {
    /// From the generation active in its cycle: it counts.
    Counts,
    /// From another generation (a shadow, a retired process, a new one starting): handled
    /// here, not counted.
    Other,
}

/// The processes of a run, by node, over their generations.
pub(crate) struct Lifecycle {
    /// Every process started, of every generation.
    pub procs: Vec<ChildProc>,
    /// What the ticks announce.
    pub gens: Generations,
    slots: Vec<Slot>,
    spawner: Spawner,
    pacing: Box<dyn Pacing>,
    startup_timeout: Duration,
    /// What a node past its restart budget leads to.
    then: RestartThen,
    swap_log: Option<PathBuf>,
    replay: VecDeque<SwapEntry>,
    /// Replies to swaps that ended in the last [`Lifecycle::before_tick`], held back until
    /// the status the control plane serves shows their outcome ([`Lifecycle::replies`]).
    outbox: Vec<(Sender<Reply>, Reply)>,
    /// Failures of node processes so far (crashes and failed restarts).
    pub failures: u32,
    /// The cycle period, ns.
    period_ns: u64,
    /// The costs of swaps that switched, whose replaced generation has not ended yet.
    retiring: Vec<cost::Tally>,
    /// The costs of swaps that are complete.
    costs: Vec<crate::summary::SwapCost>,
    /// By node: the supervisor's end of its orders (nodes that compute, once opened).
    orders: Vec<Option<standby::OrderPorts>>,
}

impl Lifecycle {
    /// The processes of `graph`, none started yet; `swap_log`: where swaps are logged;
    /// `replay`: swaps to carry out at the cycles they name.
    pub fn new(
        graph: &Graph,
        spawner: Spawner,
        swap_log: Option<PathBuf>,
        replay: Vec<SwapEntry>,
    ) -> Lifecycle {
        Lifecycle {
            procs: Vec::new(),
            gens: Generations::first(),
            slots: graph
                .nodes
                .iter()
                .map(|n| Slot {
                    info: n.clone(),
                    budget: Budget::new(if n.is_driver() || n.is_recorder() {
                        crate::graph::RestartPolicy::Never
                    } else {
                        graph.spec.restart.of(&n.name)
                    }),
                    next_generation: 2,
                    last_restart_ms: None,
                    down: None,
                    stopped: false,
                    cause: None,
                    swap: None,
                    retire: None,
                    worst_latency_ns: 0,
                    activated: Instant::now(),
                })
                .collect(),
            spawner,
            pacing: crate::pacing::of(graph),
            startup_timeout: Duration::from_secs_f64(graph.spec.startup_timeout),
            then: graph.spec.restart.then,
            swap_log,
            replay: replay.into(),
            outbox: Vec::new(),
            failures: 0,
            period_ns: graph.period_ns(),
            retiring: Vec::new(),
            costs: Vec::new(),
            orders: Vec::new(),
        }
    }

    /// Takes in what every node that may be restarted reads from files at start-up
    /// ([`crate::kind::Kind::freeze`]), so that a restart runs the entry that was checked
    /// and ran, whatever happens to the files meanwhile.
    pub fn freeze(&mut self, kinds: &crate::kind::Registry, dir: &std::path::Path) {
        for s in &mut self.slots {
            if !s.budget.restarts() {
                continue;
            }
            let Some(kind) = kinds.get(&s.info.kind) else {
                continue;
            };
            match kind.freeze(&s.info.config, dir) {
                Ok(entry) => s.info.config = entry,
                Err(e) => eprintln!(
                    "warning: node `{}`: {e}; a restart reads its files again",
                    s.info.name
                ),
            }
        }
    }

    /// Starts generation 1 of every node, and the standby processes ([`standby`]).
    pub fn start_all(&mut self) -> Result<()> {
        for s in &self.slots {
            let c = self.spawner.spawn(&s.info, 1, None, false, false)?;
            self.procs.push(c);
        }
        self.start_standbys()?;
        for s in &mut self.slots {
            s.activated = Instant::now();
        }
        Ok(())
    }

    /// The swap log (swaps and parameter changes), if the run writes one.
    pub fn log(&self) -> Option<&std::path::Path> {
        self.swap_log.as_deref()
    }

    /// Records `value` as the value of tunable `param` of node `i` (a `hil set`): what
    /// `hil get` reports and what a restarted process starts from. Returns its name.
    pub fn set_param(&mut self, i: usize, param: usize, value: f64) -> Option<String> {
        let t = self.slots[i].info.tunables.get_mut(param)?;
        t.value = value;
        Some(t.name.clone())
    }

    /// The index of node `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.slots.iter().position(|s| s.info.name == name)
    }

    /// Name of node `i`.
    pub fn name(&self, i: usize) -> &str {
        &self.slots[i].info.name
    }

    fn proc(&mut self, node: usize, generation: u32) -> Option<&mut ChildProc> {
        let name = &self.slots[node].info.name;
        self.procs
            .iter_mut()
            .find(|c| &c.name == name && c.generation == generation)
    }

    /// Whether `node` is down (crashed, restarting or past its budget): its reports are
    /// not awaited and its misses do not count against the overrun policy while it
    /// restarts.
    pub fn is_down(&self, node: usize) -> bool {
        self.slots[node].down.is_some() || self.slots[node].stopped
    }

    /// Whether `node` is past its restart budget.
    pub fn is_stopped(&self, node: usize) -> bool {
        self.slots[node].stopped
    }

    /// Records the report time of the active generation (worst latency per node).
    pub fn latency(&mut self, node: usize, ns: u64) {
        let s = &mut self.slots[node];
        s.worst_latency_ns = s.worst_latency_ns.max(ns);
    }

    /// Classifies a report on open cycle reports; a report of another generation is taken
    /// care of here.
    pub fn report(&mut self, d: &Done) -> Report {
        let i = d.node as usize;
        if d.flags == 0 && d.generation == self.gens.active(i, d.cycle) {
            return Report::Counts;
        }
        let slot = &mut self.slots[i];
        if let Some(down) = &mut slot.down
            && down.generation == Some(d.generation)
            && d.flags & Done::READY != 0
        {
            down.ready = true;
        }
        if let Some(s) = &mut slot.swap
            && s.generation == d.generation
        {
            if d.flags & Done::READY != 0 {
                s.ready = true;
                s.cost.mark(cost::Mark::Entered, d.woke_ns);
                if d.woke_ns != 0 {
                    s.cost
                        .mark(cost::Mark::Attached, d.stamp_ns.saturating_sub(d.busy_ns));
                }
                s.cost.mark(cost::Mark::Ready, d.stamp_ns);
            } else if d.flags == 0 && s.switched.is_none() {
                s.warmup.reported(d.cycle, d.stamp_ns);
            }
        }
        if d.flags & Done::FAILED != 0 && d.generation == self.gens.active(i, d.cycle) {
            // A failure of the active process: counted by the caller, which ends the run
            // or restarts the node.
            return Report::Counts;
        }
        Report::Other
    }

    /// Before tick `k`: starts due restarts and replayed swaps, activates what is ready,
    /// switches swaps that warmed up and stops the generations they replaced. In lockstep
    /// it waits for processes it started. Returns a failure that ends the run.
    pub fn before_tick(
        &mut self,
        k: u64,
        dones: &Sub<Done>,
        waker: &Waker,
    ) -> Option<crate::error::RunError> {
        if let Some(f) = self.start_replayed_swaps(k) {
            return Some(f);
        }
        if let Some(f) = self.start_due_restarts(k) {
            return Some(f);
        }
        if let Some(f) = self.check_started(k, dones, waker) {
            return Some(f);
        }
        self.activate_restarted(k);
        self.advance_swaps(k);
        self.retire_replaced(k);
        None
    }

    /// What the swaps that switched cost the run, those whose replaced generation is still
    /// ending included (with the phases seen so far).
    pub fn swap_costs(&self) -> Vec<crate::summary::SwapCost> {
        let ending = self.retiring.iter().map(cost::Tally::cost);
        self.costs.iter().cloned().chain(ending).collect()
    }

    /// Takes the replies of swaps that ended, to send once the status shows them.
    pub fn replies(&mut self) -> Vec<(Sender<Reply>, Reply)> {
        std::mem::take(&mut self.outbox)
    }

    /// Removes the entry file of generation `generation` of node `i` (it ended).
    fn forget_entry(&self, i: usize, generation: u32) {
        if generation > 1 {
            let _ = std::fs::remove_file(
                self.spawner
                    .entry_file(&self.slots[i].info.name, generation),
            );
        }
    }
}
