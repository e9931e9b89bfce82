//! The node API: what a process of a graph implements, and the loop that runs it.
//!
//! A node declares nothing in code: its ports come from the graph file. It implements
//! [`Node::cycle`] (and, for a driver, [`Node::sample`] and [`Node::safe_state`]); the
//! library handles ticks, the wait strategy, generations, done reports, deadline fallback,
//! the watchdog and SIGINT/SIGTERM. A user node is a few lines:
//!
//! ```no_run
//! use hil_runtime::node::{Io, Node, Setup, run};
//! struct Gain(f64);
//! impl Node for Gain {
//!     fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
//!         let w = io.get("in", "omega1");
//!         io.set("out", "y", self.0 * w);
//!         Ok(())
//!     }
//! }
//! fn main() -> std::process::ExitCode {
//!     run(|setup: &Setup| Ok(Gain(setup.param("k").unwrap_or(1.0))))
//! }
//! ```

use crate::bus::{self, Bus, Pub, Sub};
use crate::clock::now_ns;
use crate::frame::{Done, Frame, Tick};
use crate::graph::{Fallback, Graph, NodeInfo, NodeKind};
use crate::process::env;
use anyhow::{Context, Result, anyhow};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A process of a graph.
pub trait Node {
    /// Driver only: called at the cycle start, before inputs are awaited; the outputs marked
    /// sampled are published right after it.
    fn sample(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }
    /// Called once per cycle with this cycle's inputs; outputs written here are published
    /// after it returns.
    fn cycle(&mut self, io: &mut Io) -> Result<()>;
    /// Puts outputs into the safe state (drivers: zero current). Called on stop, on error,
    /// on watchdog expiry and on SIGINT/SIGTERM.
    fn safe_state(&mut self) {}
}

/// What a node learns at start-up.
pub struct Setup<'a> {
    /// The checked graph (with command-line overrides).
    pub graph: &'a Graph,
    /// This node's entry.
    pub node: &'a NodeInfo,
    /// This process's generation.
    pub generation: u32,
    /// Instance name.
    pub instance: &'a str,
}

impl Setup<'_> {
    /// A numeric parameter of an `Exec` node.
    pub fn param(&self, name: &str) -> Option<f64> {
        match &self.node.kind {
            NodeKind::Exec { params, .. } => params.get(name).copied(),
            _ => None,
        }
    }
    /// Cycle period, s.
    pub fn period(&self) -> f64 {
        self.graph.period()
    }
    /// A path written in the graph file, resolved against its folder.
    pub fn path(&self, rel: &str) -> PathBuf {
        self.graph.path(rel)
    }
}

struct InPort {
    name: String,
    signals: Vec<String>,
    values: Vec<f64>,
    fell_back: bool,
}

struct OutPort {
    name: String,
    signals: Vec<String>,
    values: Vec<f64>,
}

/// The inputs and outputs of one cycle.
pub struct Io {
    cycle: u64,
    t: f64,
    dt: f64,
    inputs: Vec<InPort>,
    outputs: Vec<OutPort>,
}

impl Io {
    /// Cycle number k.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }
    /// Model time of the cycle start k·T, s.
    pub fn t(&self) -> f64 {
        self.t
    }
    /// Cycle period T, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    fn in_port(&self, port: &str) -> &InPort {
        self.inputs
            .iter()
            .find(|p| p.name == port)
            .unwrap_or_else(|| panic!("this node has no input port `{port}`"))
    }
    /// All values of input `port`, in the order of its signals.
    pub fn input(&self, port: &str) -> &[f64] {
        &self.in_port(port).values
    }
    /// Value of `signal` on input `port` (0 when unconnected).
    pub fn get(&self, port: &str, signal: &str) -> f64 {
        let p = self.in_port(port);
        let i = p
            .signals
            .iter()
            .position(|s| s == signal)
            .unwrap_or_else(|| panic!("input `{port}` has no signal `{signal}`"));
        p.values[i]
    }
    /// Whether input `port` missed the deadline this cycle and holds the fallback.
    pub fn fell_back(&self, port: &str) -> bool {
        self.in_port(port).fell_back
    }
    /// All values of output `port`, to write.
    pub fn output(&mut self, port: &str) -> &mut [f64] {
        &mut self
            .outputs
            .iter_mut()
            .find(|p| p.name == port)
            .unwrap_or_else(|| panic!("this node has no output port `{port}`"))
            .values
    }
    /// Sets `signal` of output `port`.
    pub fn set(&mut self, port: &str, signal: &str, value: f64) {
        let p = self
            .outputs
            .iter_mut()
            .find(|p| p.name == port)
            .unwrap_or_else(|| panic!("this node has no output port `{port}`"));
        let i = p
            .signals
            .iter()
            .position(|s| s == signal)
            .unwrap_or_else(|| panic!("output `{port}` has no signal `{signal}`"));
        p.values[i] = value;
    }
}

/// The process's view of its run, from the environment the supervisor set.
pub struct NodeEnv {
    /// Instance name.
    pub instance: String,
    /// The checked graph with overrides.
    pub graph: Graph,
    /// This node's name.
    pub name: String,
    /// Generation.
    pub generation: u32,
    /// Supervisor PID.
    pub supervisor: Option<u32>,
    /// Trace path override.
    pub trace: Option<PathBuf>,
}

impl NodeEnv {
    /// Reads the environment and loads the graph.
    pub fn from_env() -> Result<NodeEnv> {
        let var = |k: &str| {
            std::env::var(k).map_err(|_| anyhow!("{k} is not set: this program is a node of a hil graph; start it with `hil run GRAPH`"))
        };
        let instance = var(env::INSTANCE)?;
        let graph_path = PathBuf::from(var(env::GRAPH)?);
        let name = var(env::NODE)?;
        let generation = std::env::var(env::GENERATION)
            .ok()
            .and_then(|g| g.parse().ok())
            .unwrap_or(1);
        let dir = PathBuf::from(var(env::GRAPH_DIR)?);
        let graph = Graph::load_effective(&graph_path, &dir).map_err(|e| anyhow!("{e}"))?;
        if graph.node(&name).is_none() {
            return Err(anyhow!("the graph has no node `{name}`"));
        }
        Ok(NodeEnv {
            instance,
            graph,
            name,
            generation,
            supervisor: std::env::var(env::SUPERVISOR_PID)
                .ok()
                .and_then(|p| p.parse().ok()),
            trace: std::env::var_os(env::TRACE).map(PathBuf::from),
        })
    }

    /// This node's entry in the graph.
    pub fn info(&self) -> &NodeInfo {
        self.graph.node(&self.name).expect("checked in from_env")
    }
}

/// Registers SIGINT and SIGTERM; the flag turns true when one arrives.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, flag.clone()).context("registering signal handlers")?;
    }
    Ok(flag)
}

/// Runs a node process built by `make` until the supervisor stops it. Returns exit code 0
/// after a clean stop, 1 after a failure (the cause on stderr).
pub fn run<N: Node, F: FnOnce(&Setup) -> Result<N>>(make: F) -> ExitCode {
    let stop = match stop_flag() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(1);
        }
    };
    match NodeEnv::from_env().and_then(|env| run_with(&env, stop, make)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// A latest-frames buffer for one input: the frames of the last four cycles, by cycle % 4.
struct InState {
    sub: Option<Sub<Frame>>,
    recent: [Option<Frame>; 4],
    map: Vec<usize>,
    delay: u64,
}

impl InState {
    fn frame_for(&self, cycle: u64) -> Option<&Frame> {
        self.recent[(cycle % 4) as usize]
            .as_ref()
            .filter(|f| f.cycle == cycle)
    }
    fn newest(&self) -> Option<u64> {
        self.recent.iter().flatten().map(|f| f.cycle).max()
    }
}

/// The loop of one node process, with an explicit environment and stop flag.
pub fn run_with<N: Node, F: FnOnce(&Setup) -> Result<N>>(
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
    let bus = Bus::attach(&env.instance, &env.name)?;
    let mut ins: Vec<InState> = Vec::new();
    for i in &info.inputs {
        let (sub, map, delay) = match &i.source {
            Some(s) => (
                Some(bus.subscriber::<Frame>(&format!(
                    "port/{}/{}",
                    graph.nodes[s.node].name, s.port
                ))?),
                s.map.clone(),
                s.delay as u64,
            ),
            None => (None, vec![], 0),
        };
        ins.push(InState {
            sub,
            recent: [None; 4],
            map,
            delay,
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
        .filter(|&c| !graph.nodes[c].kind.is_recorder())
        .collect();
    consumers.sort_unstable();
    consumers.dedup();
    let wake_consumers: Vec<Notifier<ipc::Service>> = consumers
        .iter()
        .map(|&c| bus.notifier(&graph.nodes[c].name))
        .collect::<Result<_>>()?;
    let ticks = bus.subscriber::<Tick>("tick")?;
    let done = bus.publisher::<Done>("done")?;
    let wake_sup = bus.notifier("supervisor")?;
    let waker = bus.waker(&env.name)?;

    let setup = Setup {
        graph,
        node: info,
        generation: env.generation,
        instance: &env.instance,
    };
    let mut node = make(&setup).with_context(|| format!("node `{}` could not start", env.name))?;
    node.safe_state();

    let mut io = Io {
        cycle: 0,
        t: 0.0,
        dt: graph.period(),
        inputs: info
            .inputs
            .iter()
            .map(|i| InPort {
                name: i.name.clone(),
                signals: i.signals.clone(),
                values: vec![0.0; i.signals.len()],
                fell_back: false,
            })
            .collect(),
        outputs: info
            .outputs
            .iter()
            .map(|o| OutPort {
                name: o.name.clone(),
                signals: o.signals.clone(),
                values: vec![0.0; o.signals.len()],
            })
            .collect(),
    };
    let report = |cycle: u64, stamp: u64, mask: u64, flags: u32| -> Result<()> {
        let mut d = Done::new(info.index, env.generation, cycle, stamp, flags);
        d.fallback_mask = mask;
        bus::send(&done, d)?;
        bus::wake(&wake_sup);
        Ok(())
    };
    report(u64::MAX, now_ns(), 0, Done::READY)?;

    let wait = graph.spec.wait;
    let is_driver = info.kind.is_driver();
    let watchdog_ns = (graph.spec.watchdog * 1e9) as u64;
    let fallback = graph.spec.fallback;
    let mut pending: Option<Tick> = None;
    let mut last_tick_ns = now_ns();
    let mut safe = true;
    let mut last_cycle: Option<u64> = None;

    let result = (|| -> Result<()> {
        loop {
            // Wait for the next tick (keep only the newest: a late node catches up).
            let got = wait.wait(&waker, Some(now_ns() + watchdog_ns), || {
                let _ = bus::drain(&ticks, |t| {
                    if last_cycle.is_none_or(|c| t.cycle > c || t.command != Tick::RUN) {
                        pending = Some(t)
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
                    node.safe_state();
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
            if tick.command == Tick::STOP {
                return Ok(());
            }
            if tick.command == Tick::CONNECT {
                pubs.iter().for_each(bus::connect);
                bus::connect(&done);
                report(u64::MAX, now_ns(), 0, Done::CONNECTED)?;
                continue;
            }
            last_tick_ns = now_ns();
            safe = false;
            io.cycle = tick.cycle;
            io.t = tick.t_ns as f64 * 1e-9;
            for p in &mut io.inputs {
                p.fell_back = false;
            }
            // Sample (drivers), publish the sampled outputs at once.
            node.sample(&mut io)?;
            let stamp = now_ns();
            let header = Frame::header(tick.cycle, stamp, env.generation, 0);
            if publish_outputs(&pubs, &io, info, true, header)? {
                wake_consumers.iter().for_each(bus::wake);
            }
            // Await the inputs of this cycle; drivers only until the deadline.
            let until = (is_driver && tick.deadline_ns != 0).then_some(tick.deadline_ns);
            let mut newer = false;
            let ready = wait.wait(&waker, until, || {
                let mut all = true;
                for s in ins.iter_mut() {
                    if let Some(sub) = &s.sub {
                        let recent = &mut s.recent;
                        let _ = bus::drain(sub, |f| recent[(f.cycle % 4) as usize] = Some(f));
                        let need = tick.cycle.checked_sub(s.delay);
                        if let Some(need) = need
                            && s.frame_for(need).is_none()
                            && s.newest().is_none_or(|n| n < need)
                        {
                            all = false;
                        }
                    }
                }
                if !all {
                    // A stop ends the wait for every node. A newer cycle means this one is
                    // lost: a node catches up, a driver keeps to its deadline.
                    let _ = bus::drain(&ticks, |t| {
                        if t.cycle > tick.cycle || t.command == Tick::STOP {
                            pending = Some(t)
                        }
                    });
                    newer = pending.is_some_and(|p| p.command == Tick::STOP || !is_driver);
                }
                all || newer || stop.load(Ordering::Relaxed)
            });
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if newer && !ready {
                continue;
            }
            let mut mask = 0u64;
            for (k, s) in ins.iter().enumerate() {
                if s.sub.is_none() {
                    continue;
                }
                let port = &mut io.inputs[k];
                let Some(need) = tick.cycle.checked_sub(s.delay) else {
                    continue;
                };
                let frame = s.frame_for(need).or_else(|| {
                    // Behind: take the newest frame we have.
                    let n = s.newest()?;
                    (n > need).then(|| s.frame_for(n)).flatten()
                });
                match frame {
                    Some(f) => {
                        for (j, &src) in s.map.iter().enumerate() {
                            port.values[j] = f.values[src];
                        }
                    }
                    None => {
                        port.fell_back = true;
                        mask |= 1 << k;
                        if fallback == Fallback::Zero {
                            port.values.iter_mut().for_each(|v| *v = 0.0);
                        }
                    }
                }
            }
            // A driver actuates now (its commands are resolved); anything else is done when
            // its outputs are computed.
            let actuated = now_ns();
            node.cycle(&mut io)?;
            let stamp = if is_driver { actuated } else { now_ns() };
            let flags = if mask != 0 { Frame::FALLBACK } else { 0 };
            let header = Frame::header(tick.cycle, stamp, env.generation, flags);
            if publish_outputs(&pubs, &io, info, false, header)? {
                wake_consumers.iter().for_each(bus::wake);
            }
            report(tick.cycle, stamp, mask, 0)?;
            last_cycle = Some(tick.cycle);
        }
    })();
    node.safe_state();
    if let Err(e) = &result {
        let _ = report(last_cycle.unwrap_or(0), now_ns(), 0, Done::FAILED);
        return Err(anyhow!("node `{}`: {e:#}", env.name));
    }
    Ok(())
}

/// Publishes the outputs that are (`sampled`) or are not sampled, each as a frame with the
/// header of `header`; true when any was.
fn publish_outputs(
    pubs: &[Pub<Frame>],
    io: &Io,
    info: &NodeInfo,
    sampled: bool,
    header: Frame,
) -> Result<bool> {
    let mut any = false;
    for (k, o) in info.outputs.iter().enumerate() {
        if o.sampled == sampled {
            let values = &io.outputs[k].values;
            let mut f = header;
            f.len = values.len() as u32;
            f.values[..values.len()].copy_from_slice(values);
            bus::send(&pubs[k], f)?;
            any = true;
        }
    }
    Ok(any)
}
