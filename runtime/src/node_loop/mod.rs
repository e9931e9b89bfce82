//! The loop of one node process: attach to the bus, wait for ticks, sample (drivers), await
//! this cycle's input frames (drivers only until the deadline, then the fallback), run the
//! node's cycle, publish, report done. A panic or an error anywhere in the node puts its
//! outputs into the safe state, leaves the cause for the supervisor, sends the FAILED report
//! and ends the process with exit code 1.

mod clock;
mod faults;
mod inputs;
mod outputs;
mod reporter;
mod standby;

pub(crate) use faults::inject;
pub(crate) use inputs::Recent;
pub(crate) use reporter::Reporter;
pub(crate) use standby::{service as order_service, waker_name as standby_waker};

use crate::bus::{self, Bus, Pub, Sub};
use crate::clock::now_ns;
use crate::frame::{Done, Frame, ParamSet, Tick};
use crate::graph::FallbackPhase;
use crate::limits::{LimitMonitor, Stage};
pub use crate::node::NodeEnv;
use crate::node::{Io, Node, Setup, exit_code};
use anyhow::{Context, Result, anyhow};
use clock::DriverClock;
use inputs::{InState, read_input};
use outputs::{Outputs, on_trips, safe_stop_cycle};
use standby::{Orders, stand_by};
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
/// code 0 after a clean stop, 1 after a failure (the cause on stderr). `make` may be called
/// again: a swap's new process that falls behind in shadow starts afresh.
pub fn run<N: Node, F: Fn(&Setup) -> Result<N>>(make: F) -> ExitCode {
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

/// The loop of one node process, with an explicit environment and stop flag.
pub fn run_with<N: Node, F: Fn(&Setup) -> Result<N>>(
    env: &NodeEnv,
    stop: Arc<AtomicBool>,
    make: F,
) -> Result<()> {
    run_inner(env, stop, make)
}

fn run_inner<N: Node, F: Fn(&Setup) -> Result<N>>(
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
    // The ports are the node's, whichever generation the process runs: a swap keeps them.
    let info = env.info();
    if let Some(rt) = &graph.spec.realtime {
        // The supervisor applies the same setup first and warns once where it is not
        // permitted; the nodes follow silently.
        let _ = crate::rt::apply_for(rt, Some(&env.name));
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
    let schedule = crate::schedule::Schedule::of(graph)?;
    let mut outputs = Outputs {
        pubs,
        wake: schedule.wakes[info.index]
            .iter()
            .map(|&c| bus.notifier(&graph.nodes[c].name))
            .collect::<Result<_>>()?,
        generation: env.generation,
    };
    let ticks = bus.subscriber::<Tick>("tick")?;
    let mut clock = DriverClock::open(&bus, graph, info, &schedule)?;
    let params = bus.subscriber::<ParamSet>(&format!("param/{}", env.name))?;
    let waker = bus.waker(&env.name)?;
    let reporter = Reporter::new(
        &bus,
        info.index,
        env.generation,
        crate::pacing::of(graph).as_ref(),
    )?;
    // A node that computes may stand by between generations (a swap takes it, a replaced
    // generation returns to it).
    let orders = (info.role == crate::types::Role::Compute)
        .then(|| Orders::open(&bus, &env.name))
        .transpose()?;
    let await_order = |outputs: &Outputs| -> Result<Option<NodeEnv>> {
        let Some(orders) = &orders else {
            return Err(anyhow!(
                "node `{}` cannot stand by: only nodes that compute can",
                env.name
            ));
        };
        let Some(order) = stand_by(env, &stop, orders, &ticks, outputs, &reporter)? else {
            return Ok(None);
        };
        match env.ordered(&order) {
            Ok(e) => Ok(Some(e)),
            Err(e) => {
                let e = anyhow!("node `{}`: {e:#}", env.name);
                reporter.become_generation(order.generation);
                let p = crate::instance::failure_file(&env.instance, &env.name, order.generation);
                let _ = std::fs::write(p, format!("{e:#}"));
                let _ = reporter.send(u64::MAX, now_ns(), 0, Done::FAILED);
                Err(e)
            }
        }
    };
    let mut ordered: Option<NodeEnv> = None;
    if env.standby {
        reporter.send(u64::MAX, now_ns(), 0, Done::READY | Done::STANDBY)?;
        match await_order(&outputs)? {
            Some(e) => ordered = Some(e),
            None => return Ok(()),
        }
    }
    loop {
        let genv = ordered.as_ref().unwrap_or(env);
        outputs.generation = genv.generation;
        reporter.become_generation(genv.generation);
        if ordered.is_some() {
            // As a process started now would: nothing of what came before the order.
            let _ = bus::drain(&ticks, |_| {});
            let _ = bus::drain(&params, |_| {});
            for s in &mut ins {
                if let Some(sub) = &s.sub {
                    let _ = bus::drain_ref(sub, |_: &Frame| {});
                }
                s.recent = Recent::default();
                s.fallen = 0;
                s.last = [0.0; crate::frame::MAX_SIGNALS];
            }
        }
        let ports = Ports {
            ins: &mut ins,
            outputs: &outputs,
            ticks: &ticks,
            params: &params,
            waker: &waker,
            reporter: &reporter,
            orders: orders.as_ref(),
            clock: clock.as_mut(),
        };
        match generation(genv, &stop, &make, ports)? {
            Ended::Stopped => return Ok(()),
            Ended::Retired => {}
        }
        match await_order(&outputs)? {
            Some(e) => ordered = Some(e),
            None => return Ok(()),
        }
    }
}

/// How a generation's cycles ended.
enum Ended {
    /// A stop tick or signal: the process ends.
    Stopped,
    /// An order sent it back to standby (a swap replaced it).
    Retired,
}

/// One generation of the node in this process: builds the node, reports READY, runs its
/// cycles and puts its outputs into the safe state. A failure leaves its cause, sends the
/// FAILED report and is returned.
fn generation<N: Node, F: Fn(&Setup) -> Result<N>>(
    env: &NodeEnv,
    stop: &AtomicBool,
    make: &F,
    ports: Ports,
) -> Result<Ended> {
    let info = env.info();
    let graph = &env.graph;
    let reporter = ports.reporter;
    let outputs = ports.outputs;
    let report =
        |cycle: u64, stamp: u64, mask: u64, flags: u32| reporter.send(cycle, stamp, mask, flags);
    let setup = Setup {
        graph,
        node: info,
        generation: env.generation,
        instance: &env.instance,
    };
    // The node as the process starts it (and as a process in shadow starts it again).
    let build = || {
        let made = guarded("start-up", || make(&setup))
            .with_context(|| format!("node `{}` could not start", env.name));
        // A generation started for a restart or a swap takes the parameters as they stand
        // now.
        made.and_then(|mut n| {
            if env.own_entry {
                for t in &info.tunables {
                    guarded("set_param", || n.set_param(&t.name, t.value))?;
                }
            }
            Ok(n)
        })
    };
    let build_start = now_ns();
    let mut node = match build() {
        Ok(n) => n,
        Err(e) => {
            env.leave_failure(&format!("{e:#}"));
            let _ = report(u64::MAX, now_ns(), 0, Done::FAILED);
            return Err(e);
        }
    };
    let build_ns = now_ns().saturating_sub(build_start);
    let mut io = Io::for_node(info, graph.period());
    // The cycle in progress (the last one begun), for the FAILED report.
    let mut last_cycle: Option<u64> = None;
    let result = outputs.safe(&mut node, &mut io, info).and_then(|()| {
        reporter.ready(now_ns(), env.entered_ns, build_ns)?;
        cycles(
            env,
            stop,
            &mut node,
            &build,
            &mut io,
            ports,
            &mut last_cycle,
        )
    });
    let safe = outputs.safe(&mut node, &mut io, info);
    let result = result.and_then(|ended| safe.map(|()| ended));
    match result {
        Ok(ended) => Ok(ended),
        Err(e) => {
            let e = anyhow!("node `{}`: {e:#}", env.name);
            // The cause first: the supervisor reads it when the report arrives.
            env.leave_failure(&format!("{e:#}"));
            let _ = report(last_cycle.unwrap_or(0), now_ns(), 0, Done::FAILED);
            Err(e)
        }
    }
}

/// What the loop of a node reads and writes: its inputs, its outputs, the ticks, its
/// parameter changes, its wake-up and its reports.
struct Ports<'a> {
    ins: &'a mut [InState],
    outputs: &'a Outputs,
    ticks: &'a Sub<Tick>,
    params: &'a Sub<ParamSet>,
    waker: &'a bus::Waker,
    reporter: &'a Reporter,
    /// The node's orders (nodes that compute): one may send this generation to standby.
    orders: Option<&'a Orders>,
    /// A driver's own clock (driver-clocked runs).
    clock: Option<&'a mut DriverClock>,
}

/// The cycles of a node until a stop tick, a stop signal or a failure; `build` makes the
/// node anew (a process in shadow starting again); `last_cycle`: the cycle in progress,
/// for the failure report.
fn cycles<N: Node>(
    env: &NodeEnv,
    stop: &AtomicBool,
    node: &mut N,
    build: &dyn Fn() -> Result<N>,
    io: &mut Io,
    ports: Ports,
    last_cycle: &mut Option<u64>,
) -> Result<Ended> {
    let Ports {
        ins,
        outputs,
        ticks,
        params,
        waker,
        reporter,
        orders,
        mut clock,
    } = ports;
    let graph = &env.graph;
    let info = env.info();
    let wait = graph.spec.wait;
    let is_driver = info.is_driver();
    let watchdog_ns = (graph.spec.watchdog * 1e9) as u64;
    let fallback = graph.spec.fallback;
    // Lockstep: a newer tick is a driver's deadline (see below).
    let pacing = crate::pacing::of(graph);
    let in_step = pacing.waits_for_every_node();
    // When to be awake for the next cycle (from the last tick's deadline): a node that
    // waits for a tick or a driver's data wakes as the timer does (`WaitStrategy::wait_from`),
    // so that the notification does not find its CPU idle. Not when the whole run is on one
    // CPU: the timer that starts the cycle wakes that CPU, and a wake-up of this process
    // too would only take turns with it.
    let wakes_for_cycle = !graph.spec.realtime.as_ref().is_some_and(|rt| rt.one_cpu());
    let mut wake_for_next: Option<u64> = None;
    // A process started for a swap or a restart may be told where to begin (lockstep and
    // replays: the cycle the swap log names).
    let first_cycle = env.first_cycle;
    // A swap's new process in shadow has a history the replay of the swap log can run
    // again: every cycle from its start, in order, each with that cycle's own input
    // frames. A process in shadow takes no other cycle's frame, and after a gap (a cycle
    // it skipped, late or without its frames) it starts again as a new process would, from
    // the cycle it computes next; the supervisor logs the start of the unbroken run of
    // cycles it reported before the switch, where the replay starts it.
    let shadow_process = env.shadow;
    // The first cycle of the shadow's current history, and the last cycle computed.
    let mut shadow_since: Option<u64> = None;
    let mut last_done: Option<u64> = None;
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
    let mut retired = false;
    loop {
        // A driver-clocked driver's own timer starts the cycle while the supervisor is heard
        // from (the ticks bring only CONNECT and STOP then); otherwise wait for the next tick
        // or announcement (keep only the newest: a late node catches up).
        let timed = clock.as_ref().is_some_and(|c| c.running(watchdog_ns));
        if !timed && !safe && clock.as_ref().is_some_and(|c| c.started()) {
            // The supervisor fell silent for the watchdog: the safe state at once.
            outputs.safe(node, io, info)?;
            safe = true;
            eprintln!(
                "warning: node `{}`: no announcement for {} s, outputs in the safe state",
                env.name, graph.spec.watchdog
            );
        }
        let wake_ns = wake_for_next.filter(|_| clock.is_none());
        let got = timed
            || wait.wait_from(waker, wake_ns, Some(now_ns() + watchdog_ns), || {
                let _ = bus::drain_ref(ticks, |t| {
                    let fresh = clock.is_none()
                        && last_cycle.is_none_or(|c| t.cycle > c)
                        && t.cycle >= first_cycle;
                    if fresh || t.command != Tick::RUN {
                        pending = Some(t.used(nodes))
                    }
                });
                if let Some(c) = clock.as_deref_mut() {
                    c.hear();
                }
                retired = orders.is_some_and(|o| o.retires(env.generation));
                pending.is_some()
                    || clock.as_ref().is_some_and(|c| c.running(watchdog_ns))
                    || stop.load(Ordering::Relaxed)
                    || retired
            });
        if timed {
            let _ = bus::drain_ref(ticks, |t| {
                if t.command != Tick::RUN {
                    pending = Some(t.used(nodes))
                }
            });
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(Ended::Stopped);
        }
        if retired {
            return Ok(Ended::Retired);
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
        let tick = match (pending.take(), clock.as_deref_mut()) {
            (Some(t), _) => t,
            (None, Some(c)) => c.start(*last_cycle, first_cycle)?,
            (None, None) => unreachable!("ready implies a tick"),
        };
        let shadow = shadow_process
            && tick.command == Tick::RUN
            && tick.generations.active(info.index, tick.cycle) != env.generation;
        if shadow && shadow_since.is_some() && last_done.is_some_and(|d| tick.cycle != d + 1) {
            // A gap in the shadow's history: start again, as a new process would.
            *node = build()?;
            *io = Io::for_node(info, graph.period());
            outputs.safe(node, io, info)?;
            for s in ins.iter_mut() {
                s.fallen = 0;
                s.last = [0.0; crate::frame::MAX_SIGNALS];
            }
            shadow_since = None;
        }
        if let Some(cause) = &tripped
            && tick.command != Tick::CONNECT
        {
            return Err(anyhow!("{cause}"));
        }
        if tick.command == Tick::STOP {
            return Ok(Ended::Stopped);
        }
        if tick.command == Tick::CONNECT {
            outputs.pubs.iter().for_each(bus::connect);
            if let Some(c) = &clock {
                c.connect();
            }
            reporter.connect();
            reporter.send(u64::MAX, now_ns(), 0, Done::CONNECTED)?;
            continue;
        }
        last_tick_ns = now_ns();
        let woke = last_tick_ns;
        wake_for_next = (wakes_for_cycle && tick.deadline_ns != 0)
            .then(|| pacing.next_wake(tick.deadline_ns))
            .flatten();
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
        // In shadow: an input frame of this cycle that can no longer come (its producer
        // has published a later one).
        let mut gone = false;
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
                    {
                        if shadow && s.recent.exact(need, g).is_none() {
                            all = false;
                            gone |= !s.recent.lacks(need, g);
                        } else if s.recent.lacks(need, g) {
                            all = false;
                        }
                    }
                }
            }
            if gone {
                return true;
            }
            if !all {
                // A stop ends the wait for every node. A newer cycle means this one is
                // lost: a node catches up; a driver keeps to its deadline, and in lockstep
                // (no deadline) the newer tick is its deadline.
                // (A driver-clocked driver's ticks are its own.)
                let _ = bus::drain_ref(ticks, |t| {
                    if (t.cycle > tick.cycle && clock.is_none()) || t.command == Tick::STOP {
                        pending = Some(t.used(nodes))
                    }
                });
                newer = pending.is_some_and(|p| p.command == Tick::STOP || !is_driver || in_step);
            }
            all || newer || stop.load(Ordering::Relaxed)
        });
        if stop.load(Ordering::Relaxed) {
            return Ok(Ended::Stopped);
        }
        if gone {
            // A frame of this cycle that cannot come: a process in shadow skips the cycle.
            continue;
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
                shadow,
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
        last_done = Some(tick.cycle);
        if shadow {
            shadow_since.get_or_insert(tick.cycle);
        }
    }
}
