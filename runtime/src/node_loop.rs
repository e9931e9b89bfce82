//! The loop of one node process: attach to the bus, wait for ticks, sample (drivers), await
//! this cycle's input frames (drivers only until the deadline, then the fallback), run the
//! node's cycle, publish, report done. A panic or an error anywhere in the node puts its
//! outputs into the safe state, leaves the cause for the supervisor, sends the FAILED report
//! and ends the process with exit code 1.

use crate::bus::{self, Bus, Pub, Sub};
use crate::clock::now_ns;
use crate::frame::{Done, Frame, Generations, ParamSet, Tick};
use crate::graph::{FallbackPhase, FaultKind, Graph, NodeInfo};
use crate::limits::{LimitAction, LimitMonitor, Stage, Trip};
pub use crate::node::NodeEnv;
use crate::node::{Io, Node, Setup, exit_code};
use crate::process::env;
use anyhow::{Context, Result, anyhow};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Registers SIGINT and SIGTERM; the flag turns true when one arrives.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, flag.clone()).context("registering signal handlers")?;
    }
    Ok(flag)
}

/// Runs a user node process built by `make` until the supervisor stops it. Returns exit
/// code 0 after a clean stop, 1 after a failure (the cause on stderr).
pub fn run<N: Node, F: FnOnce(&Setup) -> Result<N>>(make: F) -> ExitCode {
    exit_code(stop_flag().and_then(|stop| run_with(&NodeEnv::from_env()?, stop, make)))
}

/// The message of a panic payload.
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".into()
    }
}

/// Runs `f`, turning a panic into an error.
fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => Err(anyhow!("panicked in {what}: {}", panic_message(p.as_ref()))),
    }
}

/// Strikes the faults the graph injects into this node in `cycle`.
///
/// A fault strikes once, in the first cycle at or after the one it names that this process
/// runs (a late process may skip cycles to catch up; the fault is not lost with them).
/// `struck` holds a bit per fault of the graph.
pub(crate) fn inject(graph: &Graph, env: &NodeEnv, cycle: u64, struck: &mut u64) -> Result<()> {
    for (n, f) in graph.spec.faults.iter().enumerate().take(64) {
        if f.node != env.name
            || cycle < f.cycle
            || f.generation != env.generation
            || *struck & (1 << n) != 0
        {
            continue;
        }
        *struck |= 1 << n;
        match f.fault {
            FaultKind::Panic => panic!("injected fault in cycle {cycle}"),
            FaultKind::Error => return Err(anyhow!("injected fault in cycle {cycle}")),
            FaultKind::Exit => std::process::exit(3),
            FaultKind::Sleep(s) => std::thread::sleep(std::time::Duration::from_secs_f64(s)),
        }
    }
    Ok(())
}

/// The last frames of one input: four cycles of up to two generations of the producer
/// (during a swap the old and the new process both publish).
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Recent {
    frames: [Option<Frame>; 8],
    next: usize,
}

impl Recent {
    /// Keeps `f` unless it is a safe-state frame, which belongs to no cycle.
    pub(crate) fn put(&mut self, f: Frame) {
        if f.flags & Frame::SAFE == 0 {
            self.frames[self.next] = Some(f);
            self.next = (self.next + 1) % self.frames.len();
        }
    }
    fn find(&self, cycle: u64, generation: u32) -> Option<&Frame> {
        self.frames
            .iter()
            .flatten()
            .find(|f| f.cycle == cycle && f.generation == generation)
    }
    fn newest(&self, generation: u32) -> Option<&Frame> {
        self.frames
            .iter()
            .flatten()
            .filter(|f| f.generation == generation)
            .max_by_key(|f| f.cycle)
    }
    /// Whether waiting longer can still bring the frame of cycle `need` from `generation`.
    pub(crate) fn lacks(&self, need: u64, generation: u32) -> bool {
        self.find(need, generation).is_none()
            && self.newest(generation).is_none_or(|f| f.cycle < need)
    }
    /// The frame of `generation` to use for cycle `need`: its own, else (a producer that
    /// ran ahead of a late consumer) the newest one after it; `None` when neither has come.
    pub(crate) fn choose(&self, need: u64, generation: u32) -> Option<&Frame> {
        self.find(need, generation)
            .or_else(|| self.newest(generation).filter(|f| f.cycle > need))
    }
}

/// Reads input values for cycle `need` of a producer whose generations are `gens` (node
/// index `producer`): the active generation's frame, mixed with the previous one's during
/// a blend. Writes the values through `map` into `out`; false when the frame is missing.
fn read_input(
    recent: &Recent,
    gens: &Generations,
    producer: usize,
    need: u64,
    map: &[usize],
    out: &mut [f64],
) -> bool {
    let Some(f) = recent.choose(need, gens.active(producer, need)) else {
        return false;
    };
    let old = gens
        .blend_weight(producer, need)
        .and_then(|w| Some((w, recent.choose(need, gens.previous[producer])?)));
    for (j, &src) in map.iter().enumerate() {
        out[j] = match old {
            Some((w, o)) => (1.0 - w) * o.values[src] + w * f.values[src],
            None => f.values[src],
        };
    }
    true
}

/// A node's reports to the supervisor: the `done` publisher and the supervisor's waker.
///
/// In realtime the supervisor is not woken by a cycle's reports: it reads them when the
/// cycle's time is up, so that its bookkeeping never competes with the nodes of the cycle
/// for a core. In lockstep it is woken, since the next cycle waits for it.
pub(crate) struct Reporter {
    done: Pub<Done>,
    wake: Notifier<ipc::Service>,
    node: usize,
    generation: u32,
    wake_on_cycle: bool,
}

impl Reporter {
    /// Reports of node `node` (index) in `generation`.
    pub(crate) fn new(
        bus: &Bus,
        node: usize,
        generation: u32,
        pacing: &dyn crate::pacing::Pacing,
    ) -> Result<Reporter> {
        Ok(Reporter {
            done: bus.publisher::<Done>("done")?,
            wake: bus.notifier("supervisor")?,
            node,
            generation,
            wake_on_cycle: pacing.reports_wake_supervisor(),
        })
    }

    /// Sends a report on `cycle` stamped `stamp` (ns) with the inputs that fell back
    /// (`mask`) and `flags`, and wakes the supervisor.
    pub(crate) fn send(&self, cycle: u64, stamp: u64, mask: u64, flags: u32) -> Result<()> {
        let d = Done::new(self.node, self.generation, cycle, stamp, flags);
        self.send_done(d, mask)
    }

    /// A cycle's report (no flags) with the fallback phase the node applied (0 none), when
    /// it woke (ns) and how long it was busy (ns).
    pub(crate) fn send_timed(
        &self,
        cycle: u64,
        stamp: u64,
        mask: u64,
        phase: u32,
        woke: u64,
        busy: u64,
    ) -> Result<()> {
        let mut d = Done::new(self.node, self.generation, cycle, stamp, 0);
        d.fallback_phase = phase;
        d.woke_ns = woke;
        d.busy_ns = busy;
        self.send_done(d, mask)
    }

    fn send_done(&self, mut d: Done, mask: u64) -> Result<()> {
        let flags = d.flags;
        d.fallback_mask = mask;
        bus::send(&self.done, d)?;
        if flags != 0 || self.wake_on_cycle {
            bus::wake(&self.wake);
        }
        Ok(())
    }

    /// Connects the report publisher to the supervisor now.
    pub(crate) fn connect(&self) {
        bus::connect(&self.done);
    }
}

/// One input's subscription.
struct InState {
    sub: Option<Sub<Frame>>,
    recent: Recent,
    /// Index of the producing node.
    producer: usize,
    map: Vec<usize>,
    delay: u64,
    /// Consecutive cycles without a fresh frame (0: the last cycle had one).
    fallen: u64,
    /// The values of the last fresh frame, which the fallback holds and ramps down.
    last: [f64; crate::frame::MAX_SIGNALS],
}

/// The loop of one node process, with an explicit environment and stop flag.
pub fn run_with<N: Node, F: FnOnce(&Setup) -> Result<N>>(
    env: &NodeEnv,
    stop: Arc<AtomicBool>,
    make: F,
) -> Result<()> {
    run_inner(env, stop, make)
}

fn run_inner<N: Node, F: FnOnce(&Setup) -> Result<N>>(
    env: &NodeEnv,
    stop: Arc<AtomicBool>,
    make: F,
) -> Result<()> {
    if let Some(pid) = env.supervisor
        && !crate::process::die_with_parent(Some(pid))
    {
        return Err(anyhow!(
            "the supervisor exited before node `{}` started",
            env.name
        ));
    }
    let graph = &env.graph;
    let info = env.info();
    if let Some(rt) = &graph.spec.realtime {
        // The supervisor applies the same setup first and warns once where it is not
        // permitted; the nodes follow silently.
        let _ = crate::rt::apply(rt);
    }
    let bus = Bus::attach(&env.instance, &env.name)?.recording(graph);
    let mut ins: Vec<InState> = Vec::new();
    for i in &info.inputs {
        let (sub, producer, map, delay) = match &i.source {
            Some(s) => (
                Some(bus.subscriber::<Frame>(&format!(
                    "port/{}/{}",
                    graph.nodes[s.node].name, s.port
                ))?),
                s.node,
                s.map.clone(),
                s.delay as u64,
            ),
            None => (None, 0, vec![], 0),
        };
        ins.push(InState {
            sub,
            recent: Recent::default(),
            producer,
            map,
            delay,
            fallen: 0,
            last: [0.0; crate::frame::MAX_SIGNALS],
        });
    }
    let pubs: Vec<Pub<Frame>> = info
        .outputs
        .iter()
        .map(|o| bus.publisher::<Frame>(&format!("port/{}/{}", env.name, o.name)))
        .collect::<Result<_>>()?;
    // Recorders are not woken by data: the supervisor's cycle report (lockstep) or their
    // own polling (realtime) drives them, off the critical path.
    let mut consumers: Vec<usize> = info
        .outputs
        .iter()
        .flat_map(|o| o.consumers.iter().copied())
        .filter(|&c| !graph.nodes[c].is_recorder())
        .collect();
    consumers.sort_unstable();
    consumers.dedup();
    let outputs = Outputs {
        pubs,
        wake: consumers
            .iter()
            .map(|&c| bus.notifier(&graph.nodes[c].name))
            .collect::<Result<_>>()?,
        generation: env.generation,
    };
    let ticks = bus.subscriber::<Tick>("tick")?;
    let params = bus.subscriber::<ParamSet>(&format!("param/{}", env.name))?;
    let waker = bus.waker(&env.name)?;
    let reporter = Reporter::new(
        &bus,
        info.index,
        env.generation,
        crate::pacing::of(graph).as_ref(),
    )?;
    let report =
        |cycle: u64, stamp: u64, mask: u64, flags: u32| reporter.send(cycle, stamp, mask, flags);

    let setup = Setup {
        graph,
        node: info,
        generation: env.generation,
        instance: &env.instance,
    };
    let made = guarded("start-up", || make(&setup))
        .with_context(|| format!("node `{}` could not start", env.name));
    // A process started for a restart or a swap takes the parameters as they stand now.
    let made = made.and_then(|mut n| {
        if std::env::var_os(env::NODE_INFO).is_some() {
            for t in &info.tunables {
                guarded("set_param", || n.set_param(&t.name, t.value))?;
            }
        }
        Ok(n)
    });
    let mut node = match made {
        Ok(n) => n,
        Err(e) => {
            env.leave_failure(&format!("{e:#}"));
            let _ = report(u64::MAX, now_ns(), 0, Done::FAILED);
            return Err(e);
        }
    };
    let mut io = Io::for_node(info, graph.period());
    // The cycle in progress (the last one begun), for the FAILED report.
    let mut last_cycle: Option<u64> = None;
    let result = outputs.safe(&mut node, &mut io, info).and_then(|()| {
        report(u64::MAX, now_ns(), 0, Done::READY)?;
        cycles(
            env,
            &stop,
            &mut node,
            &mut io,
            &mut ins,
            &outputs,
            &ticks,
            &params,
            &waker,
            &reporter,
            &mut last_cycle,
        )
    });
    let safe = outputs.safe(&mut node, &mut io, info);
    let result = result.and(safe);
    if let Err(e) = result {
        let e = anyhow!("node `{}`: {e:#}", env.name);
        // The cause first: the supervisor reads it when the report arrives.
        env.leave_failure(&format!("{e:#}"));
        let _ = report(last_cycle.unwrap_or(0), now_ns(), 0, Done::FAILED);
        return Err(e);
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn cycles<N: Node>(
    env: &NodeEnv,
    stop: &AtomicBool,
    node: &mut N,
    io: &mut Io,
    ins: &mut [InState],
    outputs: &Outputs,
    ticks: &Sub<Tick>,
    params: &Sub<ParamSet>,
    waker: &bus::Waker,
    reporter: &Reporter,
    last_cycle: &mut Option<u64>,
) -> Result<()> {
    let graph = &env.graph;
    let info = env.info();
    let wait = graph.spec.wait;
    let is_driver = info.is_driver();
    let watchdog_ns = (graph.spec.watchdog * 1e9) as u64;
    let fallback = graph.spec.fallback;
    // Lockstep: a newer tick is a driver's deadline (see below).
    let in_step = crate::pacing::of(graph).waits_for_every_node();
    // A process started for a swap or a restart may be told where to begin (lockstep and
    // replays: the cycle the swap log names).
    let first_cycle: u64 = std::env::var(env::FIRST_CYCLE)
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let mut pending: Option<Tick> = None;
    let nodes = graph.nodes.len();
    let mut struck = 0u64;
    let mut changes: Vec<ParamSet> = Vec::new();
    let mut last_tick_ns = now_ns();
    let mut safe = true;
    // Limits on this driver's signals, checked where each is made (no extra hop).
    let mut limits = if is_driver {
        LimitMonitor::for_node(graph, info)?
    } else {
        LimitMonitor::default()
    };
    // A `SafeStop` trip: the cause, returned as a failure at the next tick (once the trip
    // cycle's row is closed and written).
    let mut tripped: Option<String> = None;
    loop {
        // Wait for the next tick (keep only the newest: a late node catches up).
        let got = wait.wait(waker, Some(now_ns() + watchdog_ns), || {
            let _ = bus::drain_ref(ticks, |t| {
                let fresh = last_cycle.is_none_or(|c| t.cycle > c) && t.cycle >= first_cycle;
                if fresh || t.command != Tick::RUN {
                    pending = Some(t.used(nodes))
                }
            });
            pending.is_some() || stop.load(Ordering::Relaxed)
        });
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        if !got {
            if let Some(pid) = env.supervisor
                && !crate::process::parent_alive(pid)
            {
                return Err(anyhow!("the supervisor is gone; node `{}` stops", env.name));
            }
            if !safe && now_ns() - last_tick_ns > watchdog_ns {
                outputs.safe(node, io, info)?;
                safe = true;
                // Only a driver has outputs whose safe state matters to say.
                if is_driver {
                    eprintln!(
                        "warning: node `{}`: no tick for {} s, outputs in the safe state",
                        env.name, graph.spec.watchdog
                    );
                }
            }
            continue;
        }
        let tick = pending.take().expect("ready implies a tick");
        if let Some(cause) = &tripped
            && tick.command != Tick::CONNECT
        {
            return Err(anyhow!("{cause}"));
        }
        if tick.command == Tick::STOP {
            return Ok(());
        }
        if tick.command == Tick::CONNECT {
            outputs.pubs.iter().for_each(bus::connect);
            reporter.connect();
            reporter.send(u64::MAX, now_ns(), 0, Done::CONNECTED)?;
            continue;
        }
        last_tick_ns = now_ns();
        let woke = last_tick_ns;
        safe = false;
        *last_cycle = Some(tick.cycle);
        io.cycle = tick.cycle;
        io.t = tick.t_ns as f64 * 1e-9;
        for p in &mut io.inputs {
            p.fell_back = false;
        }
        // Parameter changes announced for this cycle, in the order they were made.
        let _ = bus::drain(params, |p| changes.push(p));
        if !changes.is_empty() {
            for c in changes.iter().filter(|c| c.at_cycle <= tick.cycle) {
                let name = info
                    .tunables
                    .get(c.param as usize)
                    .map(|t| t.name.as_str())
                    .ok_or_else(|| anyhow!("no tunable parameter #{}", c.param))?;
                guarded("set_param", || node.set_param(name, c.value))?;
            }
            changes.retain(|c| c.at_cycle > tick.cycle);
        }
        // Sample (drivers), publish the sampled outputs at once.
        let t0 = now_ns();
        guarded("sample", || node.sample(io))?;
        let mut busy = now_ns() - t0;
        let mut limit_flag = 0u32;
        if !limits.is_empty() {
            let trips = limits.check(Stage::Sampled, |p, s| io.outputs[p].values[s], tick.cycle);
            if !trips.is_empty() {
                limit_flag = Frame::LIMIT;
                tripped = on_trips(env, io, &trips);
            }
        }
        outputs.publish(io, info, true, tick.cycle, now_ns(), limit_flag)?;
        if tripped.is_some() {
            // SafeStop at sample time: no actuation this cycle, the safe state instead.
            safe_stop_cycle(node, io, info, outputs, reporter, tick.cycle, woke, busy)?;
            continue;
        }
        // Await the inputs of this cycle; drivers only until the deadline.
        let until = (is_driver && tick.deadline_ns != 0).then_some(tick.deadline_ns);
        let mut newer = false;
        let ready = wait.wait(waker, until, || {
            let mut all = true;
            for s in ins.iter_mut() {
                if let Some(sub) = &s.sub {
                    let recent = &mut s.recent;
                    let _ = bus::drain_ref(sub, |f: &Frame| recent.put(f.used()));
                    // Generation 0: the producer is down (lockstep), nothing will come.
                    if let Some(need) = tick.cycle.checked_sub(s.delay)
                        && let g = tick.generations.active(s.producer, need)
                        && g != 0
                        && s.recent.lacks(need, g)
                    {
                        all = false;
                    }
                }
            }
            if !all {
                // A stop ends the wait for every node. A newer cycle means this one is
                // lost: a node catches up; a driver keeps to its deadline, and in lockstep
                // (no deadline) the newer tick is its deadline.
                let _ = bus::drain_ref(ticks, |t| {
                    if t.cycle > tick.cycle || t.command == Tick::STOP {
                        pending = Some(t.used(nodes))
                    }
                });
                newer = pending.is_some_and(|p| p.command == Tick::STOP || !is_driver || in_step);
            }
            all || newer || stop.load(Ordering::Relaxed)
        });
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        // A lockstep driver whose producer died in this cycle: the newer tick is its
        // deadline, it applies the fallback in this cycle and goes on with the next.
        let passed = is_driver && in_step && pending.is_some_and(|p| p.command == Tick::RUN);
        if newer && !ready && !passed {
            continue;
        }
        let mut mask = 0u64;
        let mut phase = FallbackPhase::None;
        for (k, s) in ins.iter_mut().enumerate() {
            if s.sub.is_none() {
                continue;
            }
            let port = &mut io.inputs[k];
            let Some(need) = tick.cycle.checked_sub(s.delay) else {
                continue;
            };
            if !read_input(
                &s.recent,
                &tick.generations,
                s.producer,
                need,
                &s.map,
                &mut port.values,
            ) {
                // The bounded fallback: hold the last fresh values, ramp them to zero,
                // then zero (`Fallback::at`), counted in consecutive cycles.
                port.fell_back = true;
                mask |= 1 << k;
                s.fallen += 1;
                let (p, factor) = fallback.at(s.fallen);
                phase = phase.max(p);
                for (v, &l) in port.values.iter_mut().zip(&s.last) {
                    *v = match p {
                        FallbackPhase::Hold => l,
                        // (+ 0.0: the ramp's last cycle is 0, not −0.)
                        FallbackPhase::Ramp => l * factor + 0.0,
                        _ => 0.0,
                    };
                }
            } else {
                s.fallen = 0;
                let n = port.values.len().min(s.last.len());
                s.last[..n].copy_from_slice(&port.values[..n]);
            }
        }
        if !limits.is_empty() {
            let trips = limits.check(Stage::Input, |p, s| io.inputs[p].values[s], tick.cycle);
            if !trips.is_empty() {
                limit_flag = Frame::LIMIT;
                tripped = on_trips(env, io, &trips);
                if tripped.is_some() {
                    safe_stop_cycle(node, io, info, outputs, reporter, tick.cycle, woke, busy)?;
                    continue;
                }
            }
        }
        // A driver actuates now (its commands are resolved); anything else is done when
        // its outputs are computed.
        let actuated = now_ns();
        guarded("cycle", || {
            inject(graph, env, tick.cycle, &mut struck)?;
            node.cycle(io)
        })?;
        busy += now_ns() - actuated;
        let stamp = if is_driver { actuated } else { now_ns() };
        if !limits.is_empty() {
            let trips = limits.check(Stage::Output, |p, s| io.outputs[p].values[s], tick.cycle);
            if !trips.is_empty() {
                limit_flag = Frame::LIMIT;
                tripped = on_trips(env, io, &trips);
                if tripped.is_some() {
                    // Checked after the actuation: the safe state at once, in this cycle.
                    guarded("safe_state", || {
                        node.safe_state(io);
                        Ok(())
                    })?;
                }
            }
        }
        let flags = if mask != 0 { Frame::FALLBACK } else { 0 } | limit_flag;
        outputs.publish(io, info, false, tick.cycle, stamp, flags)?;
        reporter.send_timed(tick.cycle, stamp, mask, phase as u32, woke, busy)?;
    }
}

/// Carries out the trips of one stage: each is recorded in the instance's folder (for the
/// supervisor's status, summary and swap log); `Warn` and `Passive` are said on stderr,
/// `Passive` latches [`Io::passive`]. Returns the cause of a `SafeStop`, if one tripped.
fn on_trips(env: &NodeEnv, io: &mut Io, trips: &[Trip]) -> Option<String> {
    let dir = crate::instance::dir_of(&env.instance);
    let mut stop = None;
    for t in trips {
        let _ = crate::limits::record(&dir, t);
        if t.action == LimitAction::Passive {
            io.passive = true;
        }
        match t.say() {
            Ok(warning) => eprintln!("{warning}"),
            Err(cause) => {
                stop.get_or_insert(cause);
            }
        }
    }
    stop
}

/// A `SafeStop` trip before the actuation: the node's safe state instead of its cycle, its
/// outputs (now safe) published as this cycle's, flagged [`Frame::LIMIT`], and the cycle
/// reported done, so that its row is written before the run ends.
#[allow(clippy::too_many_arguments)]
fn safe_stop_cycle<N: Node>(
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
struct Outputs {
    pubs: Vec<Pub<Frame>>,
    wake: Vec<Notifier<ipc::Service>>,
    generation: u32,
}

impl Outputs {
    /// Publishes the outputs that are (`sampled`) or are not sampled, each as a frame of
    /// `cycle` stamped `stamp` with `flags`, and wakes the consumers when any was.
    fn publish(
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
    fn safe<N: Node>(&self, node: &mut N, io: &mut Io, info: &NodeInfo) -> Result<()> {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(cycle: u64, v: f64) -> Frame {
        let mut f = Frame::header(cycle, 0, 1, 0);
        f.values[0] = v;
        f
    }

    #[test]
    fn the_frame_of_the_cycle_is_chosen() {
        let mut r = Recent::default();
        assert!(r.lacks(0, 1));
        assert!(r.choose(0, 1).is_none());
        r.put(frame(0, 1.0));
        r.put(frame(1, 2.0));
        assert!(!r.lacks(1, 1));
        assert_eq!(r.choose(1, 1).unwrap().values[0], 2.0);
        assert_eq!(r.choose(0, 1).unwrap().values[0], 1.0);
        // Cycle 2 has not come: wait for it, nothing to use yet.
        assert!(r.lacks(2, 1));
        assert!(r.choose(2, 1).is_none());
    }

    #[test]
    fn a_late_consumer_takes_the_newest_frame_after_its_cycle() {
        let mut r = Recent::default();
        for k in 0..11 {
            r.put(frame(k, k as f64));
        }
        // Cycle 1 is long gone: the newest frame (10) stands in.
        assert!(!r.lacks(1, 1));
        assert_eq!(r.choose(1, 1).unwrap().cycle, 10);
        assert_eq!(r.choose(5, 1).unwrap().cycle, 5);
        // A frame older than the cycle never stands in for it.
        assert!(r.choose(11, 1).is_none());
        // A safe-state frame is no cycle's frame.
        let mut safe = frame(11, 0.0);
        safe.flags = Frame::SAFE;
        r.put(safe);
        assert!(r.choose(11, 1).is_none());
    }

    fn gen_frame(cycle: u64, generation: u32, v: f64) -> Frame {
        let mut f = Frame::header(cycle, 0, generation, 0);
        f.values[0] = v;
        f
    }

    #[test]
    fn consumers_switch_generation_at_the_announced_cycle() {
        let mut r = Recent::default();
        for k in 8..12 {
            r.put(gen_frame(k, 1, 1.0));
            r.put(gen_frame(k, 2, 2.0));
        }
        let mut g = Generations::first();
        g.switch(3, 2, 10, 0);
        let mut out = [0.0];
        for (k, want) in [(8, 1.0), (9, 1.0), (10, 2.0), (11, 2.0)] {
            assert!(read_input(&r, &g, 3, k, &[0], &mut out));
            assert_eq!(out[0], want, "cycle {k}");
        }
        // The new generation's frame of cycle 12 has not come: waiting can still bring it.
        assert!(r.lacks(12, g.active(3, 12)));
    }

    #[test]
    fn a_blend_ramps_from_the_old_output_to_the_new() {
        let mut r = Recent::default();
        for k in 10..14 {
            r.put(gen_frame(k, 1, 0.0));
            r.put(gen_frame(k, 2, 4.0));
        }
        let mut g = Generations::first();
        g.switch(0, 2, 10, 3);
        let mut out = [0.0];
        for (k, want) in [(10, 1.0), (11, 2.0), (12, 3.0), (13, 4.0)] {
            assert!(read_input(&r, &g, 0, k, &[0], &mut out));
            assert!((out[0] - want).abs() < 1e-12, "cycle {k}: {}", out[0]);
        }
    }
}
