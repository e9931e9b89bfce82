//! The processes of a run over its life: generations, hot swaps and restarts.
//!
//! **Swap** (`hil swap NODE`): the new process is started as generation g+1 on the same
//! inputs and runs in shadow — its frames are published, tagged g+1, and no consumer takes
//! them — until it has met its deadlines for `warmup` cycles in a row. The supervisor then
//! announces in the tick that g+1 is active from cycle K ([`Generations::switch`]); every
//! consumer takes g+1's frames from exactly K (ramping over `blend` cycles if asked), and the
//! old process is stopped. In realtime the warm-up starts with the first cycle the new
//! process completes; a miss restarts the window, and when it misses too often ([`WARMUP_TRIES`]) or after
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

use crate::bus::{self, Sub, Waker};
use crate::clock::now_ns;
use crate::control::{NodeStatus, Reply, SwapDone, SwapRequest};
use crate::frame::{Done, Generations};
use crate::graph::{Graph, MAX_BACKOFF, Mode, NodeInfo, RestartPolicy, RestartThen};
use crate::kind::Launch;
use crate::process::{ChildProc, env};
use crate::swaplog::{self, LogEntry, SwapEntry};
use crate::wait::WaitStrategy;
use anyhow::{Result, anyhow};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::process::Command;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

/// A swap fails when its new process has missed in warm-up at least this many times and
/// in more than half of the (at least 3 × this many) cycles judged so far: a process that
/// cannot keep its deadlines fails within 30 cycles, while the stalls of this kind of VM
/// (up to 5 consecutive misses, rarely more) and a fresh process's slow first cycles only
/// restart the window.
pub const WARMUP_TRIES: u32 = 10;
/// Cycles the replaced generation runs on (unconsumed) after the switch, or after the end
/// of a blend, before it is stopped. The exit of a process costs this 2-vCPU VM 1–4 missed
/// cycles at 1 kHz (measured: misses at exactly the stopping cycle + 0..3, wherever it is
/// put); stopping it away from the switch keeps the switch window K−5..K+5 clean, and the
/// cost shows where it is paid.
pub const RETIRE_AFTER: u64 = 20;
/// Longest a swap may take from its request to the switch.
pub const SWAP_TIMEOUT: Duration = Duration::from_secs(20);

/// How the supervisor starts node processes.
pub(crate) struct Spawner {
    /// The program that runs built-in kinds (`hil node`).
    pub hil: PathBuf,
    /// Instance name.
    pub instance: String,
    /// The resolved graph the children read.
    pub graph_file: PathBuf,
    /// The instance's folder.
    pub dir: PathBuf,
    /// Trace override for recorders.
    pub trace: Option<PathBuf>,
}

impl Spawner {
    /// Starts generation `generation` of `info`; `first_cycle` tells it where to begin,
    /// `own_entry` hands it `info` instead of the graph's entry (a swap).
    pub fn spawn(
        &self,
        info: &NodeInfo,
        generation: u32,
        first_cycle: Option<u64>,
        own_entry: bool,
    ) -> Result<ChildProc> {
        let mut cmd = match &info.launch {
            Launch::Program { path, args } => {
                let mut c = Command::new(path);
                c.args(args);
                c
            }
            Launch::BuiltIn => {
                let mut c = Command::new(&self.hil);
                c.args(["node", "--instance", &self.instance, &info.name]);
                c
            }
        };
        cmd.env(env::INSTANCE, &self.instance)
            .env(env::GRAPH, &self.graph_file)
            .env(env::NODE, &info.name)
            .env(env::GENERATION, generation.to_string())
            .env(env::SUPERVISOR_PID, std::process::id().to_string())
            .stdin(std::process::Stdio::null());
        if let Some(c) = first_cycle {
            cmd.env(env::FIRST_CYCLE, c.to_string());
        }
        if own_entry {
            let p = self.entry_file(&info.name, generation);
            let text = ron::ser::to_string(info).map_err(|e| anyhow!("{e}"))?;
            std::fs::write(&p, text)?;
            cmd.env(env::NODE_INFO, &p);
        }
        if let Some(t) = &self.trace {
            cmd.env(env::TRACE, std::path::absolute(t)?);
        }
        ChildProc::spawn(&self.instance, &info.name, generation, cmd)
            .map_err(|e| anyhow!("cannot start node `{}`: {e}", info.name))
    }

    /// The entry file of generation `generation` of node `name`.
    fn entry_file(&self, name: &str, generation: u32) -> PathBuf {
        self.dir.join(format!("node.{name}.{generation}.ron"))
    }
}

/// The delay before restart `n` (0-based) of a window: `backoff`·2ⁿ (20 ms·2ⁿ⁻¹ after the
/// first when `backoff` is 0), at most [`MAX_BACKOFF`] and `within`, s.
pub fn backoff_delay(backoff: f64, within: f64, n: u32) -> f64 {
    let cap = MAX_BACKOFF.min(within);
    if n == 0 {
        return backoff.min(cap);
    }
    let base = if backoff > 0.0 { backoff } else { 0.01 };
    (base * 2f64.powi(n.min(30) as i32)).min(cap)
}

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
    /// First cycle of the current warm-up window.
    window_start: Option<u64>,
    /// First cycle the new process completed (the log's warm-up start).
    first: Option<u64>,
    /// Clean cycles in the current window.
    clean: u64,
    /// Missed cycles in warm-up, all windows.
    misses: u32,
    /// Cycles judged in warm-up, all windows.
    judged: u32,
    /// Reports of the new process not yet judged: (cycle, stamp).
    reports: VecDeque<(u64, u64)>,
    /// Replay: the switch cycle the log names.
    forced_switch: Option<u64>,
    /// The switch cycle, once announced.
    switched: Option<u64>,
}

/// One node's processes.
struct Slot {
    info: NodeInfo,
    policy: RestartPolicy,
    next_generation: u32,
    restarts: VecDeque<Instant>,
    restarts_total: u32,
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
    lockstep: bool,
    deadline_ns: u64,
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
                    policy: if n.is_driver() || n.is_recorder() {
                        RestartPolicy::Never
                    } else {
                        graph.spec.restart.of(&n.name)
                    },
                    next_generation: 2,
                    restarts: VecDeque::new(),
                    restarts_total: 0,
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
            lockstep: graph.spec.mode == Mode::Lockstep,
            deadline_ns: graph.deadline_ns(),
            startup_timeout: Duration::from_secs_f64(graph.spec.startup_timeout),
            then: graph.spec.restart.then,
            swap_log,
            replay: replay.into(),
            outbox: Vec::new(),
            failures: 0,
        }
    }

    /// Takes in what every node that may be restarted reads from files at start-up
    /// ([`crate::kind::Kind::freeze`]), so that a restart runs the entry that was checked
    /// and ran, whatever happens to the files meanwhile.
    pub fn freeze(&mut self, kinds: &crate::kind::Registry, dir: &std::path::Path) {
        for s in &mut self.slots {
            if s.policy == RestartPolicy::Never {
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

    /// Starts generation 1 of every node.
    pub fn start_all(&mut self) -> Result<()> {
        for s in &self.slots {
            let c = self.spawner.spawn(&s.info, 1, None, false)?;
            self.procs.push(c);
        }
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

    /// A swap's new process whose report on `cycle` lockstep must await, by node.
    pub fn awaited_shadow(&self, node: usize, cycle: u64) -> Option<u32> {
        let s = self.slots[node].swap.as_ref()?;
        (self.lockstep && s.ready && s.first.is_none_or(|f| cycle >= f) && s.switched.is_none())
            .then_some(s.generation)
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
            } else if d.flags == 0 && s.switched.is_none() {
                s.first.get_or_insert(d.cycle);
                s.window_start.get_or_insert(d.cycle);
                s.reports.push_back((d.cycle, d.stamp_ns));
            }
        }
        if d.flags & Done::FAILED != 0 && d.generation == self.gens.active(i, d.cycle) {
            // A failure of the active process: counted by the caller, which ends the run
            // or restarts the node.
            return Report::Counts;
        }
        Report::Other
    }

    /// After cycle `c` (started at `t_c`, ns) closed: judges the warm-up of swaps.
    pub fn closed(&mut self, c: u64, t_c: u64) {
        let (lockstep, deadline) = (self.lockstep, self.deadline_ns);
        for slot in &mut self.slots {
            let Some(s) = &mut slot.swap else { continue };
            let Some(start) = s.window_start else {
                continue;
            };
            if s.switched.is_some() || c < start || s.forced_switch.is_some() {
                s.reports.retain(|(rc, _)| *rc > c);
                continue;
            }
            let report = s.reports.iter().find(|(rc, _)| *rc == c).copied();
            s.reports.retain(|(rc, _)| *rc > c);
            let in_time = report.is_some_and(|(_, stamp)| lockstep || stamp <= t_c + deadline);
            s.judged += 1;
            if in_time {
                s.clean += 1;
            } else {
                s.misses += 1;
                s.clean = 0;
                s.window_start = Some(c + 1);
            }
        }
    }

    /// Takes a swap request at cycle `k` (the next to be ticked).
    pub fn request_swap(&mut self, req: SwapRequest, reply: Sender<Reply>, k: u64) {
        let Some(i) = self.slots.iter().position(|s| s.info.name == req.node) else {
            let _ = reply.send(Reply::error(format!("no node `{}` in this run", req.node)));
            return;
        };
        if let Err(why) = self.swappable(i) {
            let _ = reply.send(Reply::error(why));
            return;
        }
        if let Err(e) = self.begin_swap(i, req, Some(reply), k, None)
            && let Some(r) = self.slots[i].swap.take().and_then(|s| s.reply)
        {
            let _ = r.send(Reply::error(format!("{e:#}")));
        }
    }

    fn swappable(&self, i: usize) -> std::result::Result<(), String> {
        let s = &self.slots[i];
        let name = &s.info.name;
        if !s.info.role.eq(&crate::kind::Role::Compute) {
            return Err(format!(
                "node `{name}` is a {:?}: only nodes that compute can be swapped",
                s.info.role
            ));
        }
        if s.swap.is_some() || s.retire.is_some() {
            return Err(format!("node `{name}` is being swapped already"));
        }
        if s.down.is_some() || s.stopped {
            return Err(format!(
                "node `{name}` is down (it crashed); swap it once it runs"
            ));
        }
        Ok(())
    }

    fn begin_swap(
        &mut self,
        i: usize,
        req: SwapRequest,
        reply: Option<Sender<Reply>>,
        k: u64,
        forced: Option<&SwapEntry>,
    ) -> Result<()> {
        let slot = &mut self.slots[i];
        let generation = slot.next_generation;
        slot.next_generation += 1;
        let mut info = slot.info.clone();
        info.config = req.config.clone();
        info.launch = req.launch.clone();
        info.params = req.params.clone();
        info.tunables = req.tunables.clone();
        let first = (self.lockstep || forced.is_some()).then_some(k);
        slot.swap = Some(Swap {
            request: req,
            info: info.clone(),
            generation,
            reply,
            started: Instant::now(),
            ready: false,
            window_start: first,
            first,
            clean: 0,
            misses: 0,
            judged: 0,
            reports: VecDeque::new(),
            forced_switch: forced.map(|e| e.cycle),
            switched: None,
        });
        let c = self.spawner.spawn(&info, generation, first, true)?;
        self.procs.push(c);
        Ok(())
    }

    /// Fails the swap of node `i` with `why`; the old generation runs on.
    fn fail_swap(&mut self, i: usize, why: String) {
        let Some(s) = self.slots[i].swap.take() else {
            return;
        };
        let name = self.slots[i].info.name.clone();
        if let Some(c) = self.proc(i, s.generation) {
            c.settled = true;
            c.signal(libc::SIGTERM);
        }
        self.forget_entry(i, s.generation);
        eprintln!(
            "warning: swap of node `{name}` failed: {why}; generation {} runs on",
            self.gens.current[i]
        );
        if let Some(r) = s.reply {
            let reply = Reply::error(format!(
                "swap of node `{name}` failed: {why}; the running generation is untouched"
            ));
            self.outbox.push((r, reply));
        }
    }

    /// Before tick `k`: starts due restarts and replayed swaps, activates what is ready,
    /// switches swaps that warmed up and stops the generations they replaced. In lockstep
    /// it waits for processes it started. Returns a failure that ends the run.
    pub fn before_tick(&mut self, k: u64, dones: &Sub<Done>, waker: &Waker) -> Option<String> {
        // Replayed swaps due at this cycle.
        while self.replay.front().is_some_and(|e| e.warmup_start <= k) {
            let e = self.replay.pop_front().expect("checked");
            let Some(i) = self.slots.iter().position(|s| s.info.name == e.node) else {
                return Some(format!(
                    "the swap log names no node `{}` of this graph",
                    e.node
                ));
            };
            if let Err(err) = self.begin_swap(i, e.request(), None, k, Some(&e)) {
                return Some(format!("replaying the swap of `{}`: {err:#}", e.node));
            }
        }
        // Restarts whose backoff has passed.
        for i in 0..self.slots.len() {
            let due = self.slots[i]
                .down
                .as_ref()
                .is_some_and(|d| d.generation.is_none() && Instant::now() >= d.respawn_at);
            if due {
                let slot = &mut self.slots[i];
                let generation = slot.next_generation;
                slot.next_generation += 1;
                let first = self.lockstep.then_some(k);
                match self.spawner.spawn(&slot.info, generation, first, true) {
                    Ok(c) => {
                        self.procs.push(c);
                        if let Some(d) = &mut self.slots[i].down {
                            d.generation = Some(generation);
                            d.spawned = Some(Instant::now());
                        }
                    }
                    Err(e) => return Some(format!("{e:#}")),
                }
            }
        }
        // Realtime: a restarted generation that is not ready within the start-up timeout
        // failed at start-up (lockstep waits for it below).
        if !self.lockstep {
            for i in 0..self.slots.len() {
                let late = self.slots[i].down.as_ref().is_some_and(|d| {
                    !d.ready
                        && d.spawned
                            .is_some_and(|t| t.elapsed() > self.startup_timeout)
                });
                if late {
                    let why = format!(
                        "was not ready within the start-up timeout of {} s",
                        self.startup_timeout.as_secs_f64()
                    );
                    if let Some(f) = self.restart_failed(i, why) {
                        return Some(f);
                    }
                }
            }
        }
        // Lockstep: wait for every process just started to be ready.
        if self.lockstep
            && let Some(f) = self.await_ready(dones, waker, k)
        {
            return Some(f);
        }
        // Activate restarted generations that are ready.
        for i in 0..self.slots.len() {
            let ready = self.slots[i]
                .down
                .as_ref()
                .and_then(|d| d.ready.then_some((d.generation?, d.crashed)));
            if let Some((generation, crashed)) = ready {
                self.gens.switch(i, generation, k, 0);
                let slot = &mut self.slots[i];
                slot.down = None;
                let ms = crashed.elapsed().as_secs_f64() * 1e3;
                slot.last_restart_ms = Some(ms);
                slot.activated = Instant::now();
                eprintln!(
                    "note: node `{}` restarted as generation {generation}, active from cycle {k}, {ms:.1} ms after the crash",
                    slot.info.name
                );
            }
        }
        // Switch swaps that have warmed up; fail those that cannot.
        for i in 0..self.slots.len() {
            let Some(s) = &self.slots[i].swap else {
                continue;
            };
            if s.switched.is_some() {
                continue;
            }
            let warm = match s.forced_switch {
                Some(at) => k >= at,
                None => s.ready && s.clean >= s.request.warmup,
            };
            if warm {
                let (generation, blend) = (s.generation, s.request.blend);
                self.gens.switch(i, generation, k, blend);
                let old = self.gens.previous[i];
                let slot = &mut self.slots[i];
                slot.retire = Some((old, k + blend as u64 + 1 + RETIRE_AFTER));
                if let Some(s) = &mut slot.swap {
                    s.switched = Some(k);
                }
                continue;
            }
            if s.misses >= WARMUP_TRIES && 2 * s.misses > s.judged && s.judged >= 3 * WARMUP_TRIES {
                let why = format!(
                    "its new process missed its deadline {} times in warm-up",
                    s.misses
                );
                self.fail_swap(i, why);
            } else if s.started.elapsed() > SWAP_TIMEOUT {
                let why = if s.ready {
                    format!(
                        "no clean warm-up of {} cycles within {} s",
                        s.request.warmup,
                        SWAP_TIMEOUT.as_secs()
                    )
                } else {
                    format!(
                        "its new process did not come up within {} s",
                        SWAP_TIMEOUT.as_secs()
                    )
                };
                self.fail_swap(i, why);
            }
        }
        // Stop the generations that swaps replaced, once their last cycle has begun.
        for i in 0..self.slots.len() {
            let Some((old, at)) = self.slots[i].retire else {
                continue;
            };
            if k < at {
                continue;
            }
            if let Some(c) = self.proc(i, old) {
                c.settled = true;
                c.deprioritize();
                c.signal(libc::SIGTERM);
            }
            self.forget_entry(i, old);
            let slot = &mut self.slots[i];
            slot.retire = None;
            slot.activated = Instant::now();
            let Some(s) = slot.swap.take() else { continue };
            slot.info = s.info.clone();
            let done = SwapDone {
                node: slot.info.name.clone(),
                generation: s.generation,
                warmup_start: s.first.unwrap_or(k),
                cycle: s.switched.unwrap_or(k),
                seconds: s.started.elapsed().as_secs_f64(),
            };
            if let Some(log) = &self.swap_log {
                let entry = SwapEntry {
                    node: done.node.clone(),
                    spec: s.request.spec.clone(),
                    generation: done.generation,
                    warmup_start: done.warmup_start,
                    cycle: done.cycle,
                    blend: s.request.blend,
                    config: s.info.config.clone(),
                    launch: s.info.launch.clone(),
                    params: s.info.params.clone(),
                    tunables: s.info.tunables.clone(),
                };
                if let Err(e) = swaplog::append(log, &LogEntry::Swap(entry)) {
                    eprintln!("warning: {e:#}");
                }
            }
            if let Some(r) = s.reply {
                let mut reply = Reply::ok();
                reply.swap = Some(done);
                self.outbox.push((r, reply));
            }
        }
        None
    }

    /// Takes the replies of swaps that ended, to send once the status shows them.
    pub fn replies(&mut self) -> Vec<(Sender<Reply>, Reply)> {
        std::mem::take(&mut self.outbox)
    }

    /// Lockstep: waits until every started process of a swap or a restart is ready.
    fn await_ready(&mut self, dones: &Sub<Done>, waker: &Waker, k: u64) -> Option<String> {
        let waiting = |l: &Lifecycle| {
            l.slots.iter().any(|s| {
                s.swap.as_ref().is_some_and(|w| !w.ready)
                    || s.down
                        .as_ref()
                        .is_some_and(|d| d.generation.is_some() && !d.ready)
            })
        };
        let until = now_ns() + self.startup_timeout.as_nanos() as u64;
        while waiting(self) {
            let mut got: Vec<Done> = Vec::new();
            WaitStrategy::Block.wait(waker, Some(until.min(now_ns() + 10_000_000)), || {
                let _ = bus::drain(dones, |d| got.push(d));
                !got.is_empty()
            });
            for d in &got {
                self.report(d);
            }
            if let Some(f) = self.poll_exits(k) {
                return Some(f);
            }
            if now_ns() > until {
                for i in 0..self.slots.len() {
                    if self.slots[i].swap.as_ref().is_some_and(|w| !w.ready) {
                        self.fail_swap(
                            i,
                            "its new process did not come up within the start-up timeout".into(),
                        );
                    }
                }
                for i in 0..self.slots.len() {
                    let late = self.slots[i]
                        .down
                        .as_ref()
                        .is_some_and(|d| d.generation.is_some() && !d.ready);
                    if late {
                        let why = format!(
                            "was not ready within the start-up timeout of {} s",
                            self.startup_timeout.as_secs_f64()
                        );
                        if let Some(f) = self.restart_failed(i, why) {
                            return Some(f);
                        }
                    }
                }
            }
        }
        None
    }

    /// The active process of node `i` failed in `cycle` (`cause`): restarts it per its
    /// policy; returns the failure that ends the run when it may not.
    pub fn crashed(&mut self, i: usize, cycle: u64, cause: String) -> Option<String> {
        let generation = self.gens.current[i];
        if let Some(c) = self.proc(i, generation) {
            c.settled = true;
            c.signal(libc::SIGKILL);
        }
        self.forget_entry(i, generation);
        let slot = &self.slots[i];
        if slot.policy != RestartPolicy::Never && (slot.down.is_some() || slot.stopped) {
            return None;
        }
        // A swap in progress is void: its process belongs to the generation that died.
        if slot.swap.is_some() {
            self.fail_swap(i, "the running generation crashed".into());
        }
        self.failed(i, format!("failed in cycle {cycle}"), cause)
    }

    /// The generation started to restart node `i` failed at start-up (`why`: what it did):
    /// it is stopped and the failure counts against the node's budget; returns the failure
    /// that ends the run when the budget is spent and the graph says `SafeStop`.
    fn restart_failed(&mut self, i: usize, why: String) -> Option<String> {
        // No restarted generation: nothing failed.
        let generation = self.slots[i].down.as_ref().and_then(|d| d.generation)?;
        if let Some(c) = self.proc(i, generation) {
            c.settled = true;
            c.signal(libc::SIGKILL);
        }
        self.forget_entry(i, generation);
        if let Some(d) = &mut self.slots[i].down {
            d.generation = None;
            d.spawned = None;
            d.ready = false;
        }
        self.failed(
            i,
            format!("failed again at start-up as generation {generation}"),
            why,
        )
    }

    /// Node `i` failed (`what` it did, `cause`): schedules its next generation after the
    /// backoff, or (`Never`, budget spent) returns the failure that ends the run, or (budget
    /// spent, `Continue`) leaves it down.
    fn failed(&mut self, i: usize, what: String, cause: String) -> Option<String> {
        let then = self.then;
        self.failures += 1;
        let slot = &mut self.slots[i];
        let name = slot.info.name.clone();
        slot.cause = Some(cause.clone());
        let RestartPolicy::OnFailure {
            max,
            within,
            backoff,
        } = slot.policy
        else {
            return Some(format!("node `{name}` {what}: {cause}"));
        };
        let now = Instant::now();
        let window = Duration::from_secs_f64(within);
        while slot
            .restarts
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            slot.restarts.pop_front();
        }
        if slot.restarts.len() as u32 >= max {
            slot.stopped = true;
            slot.down = None;
            let msg = format!(
                "node `{name}` {what} ({cause}) and is past its restart budget ({max} restarts within {within} s)"
            );
            return match then {
                RestartThen::SafeStop => Some(format!(
                    "{msg}: it stays down and the run stops in the safe state"
                )),
                RestartThen::Continue => {
                    eprintln!(
                        "warning: {msg}: it stays down, its consumers fall back and the run goes on"
                    );
                    None
                }
            };
        }
        let n = slot.restarts.len() as u32;
        slot.restarts.push_back(now);
        slot.restarts_total += 1;
        let delay = backoff_delay(backoff, within, n);
        let crashed = slot.down.as_ref().map_or(now, |d| d.crashed);
        slot.down = Some(Down {
            crashed,
            respawn_at: now + Duration::from_secs_f64(delay),
            generation: None,
            spawned: None,
            ready: false,
        });
        eprintln!(
            "warning: node `{name}` {what} ({cause}); restarting it in {delay} s (restart {} of {max} within {within} s)",
            n + 1
        );
        None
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

    /// Reaps processes that exited: a crash of an active process (restart or failure), a
    /// swap's new process (the swap fails). Returns the failure that ends the run.
    pub fn poll_exits(&mut self, k: u64) -> Option<String> {
        let mut events = Vec::new();
        for c in &mut self.procs {
            if c.settled {
                let _ = c.poll();
                continue;
            }
            if let Some(st) = c.poll() {
                c.settled = true;
                events.push((
                    c.name.clone(),
                    c.generation,
                    crate::process::describe_exit(c, st),
                ));
            }
        }
        for (name, generation, cause) in events {
            let Some(i) = self.slots.iter().position(|s| s.info.name == name) else {
                continue;
            };
            if self.slots[i]
                .swap
                .as_ref()
                .is_some_and(|s| s.generation == generation)
            {
                self.fail_swap(i, format!("its new process {cause}"));
            } else if self.slots[i]
                .down
                .as_ref()
                .is_some_and(|d| d.generation == Some(generation))
            {
                // The restarted process died before it was active: a failure of its own.
                if let Some(f) = self.restart_failed(i, cause) {
                    return Some(f);
                }
            } else if generation == self.gens.current[i]
                && let Some(f) = self.crashed(i, k, cause)
            {
                return Some(f);
            }
        }
        None
    }

    /// The status of every node's processes.
    pub fn status(
        &self,
        misses: &std::collections::BTreeMap<String, u64>,
    ) -> Vec<crate::control::NodeStatus> {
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
                restarts: s.restarts_total,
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
                    misses: w.misses as u64,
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
