//! The baseline chain: the same hops as a hil graph — a ticker, a driver, the models between,
//! back to the driver — built on plain iceoryx2 publish/subscribe and events, the processes
//! doing nothing else: no runtime, no deadline bookkeeping, no reports beyond the one the
//! latency is read from. `hil bench` runs it beside hil under the same wait strategy and
//! rate, so that hil's overhead is a ratio to what shared memory itself costs here.
//!
//! Processes (each `hil bench-raw ROLE ...`): the driver waits for the tick, publishes its
//! sample to hop 1, waits for the command of the last hop, stamps the actuation and
//! publishes it to the ticker; hop k waits for hop k−1 and publishes to hop k+1. The ticker
//! (the bench process) ticks at t₀ + k·T (sleeping, and spinning the last stretch as hil's
//! supervisor does under the same strategy), or as soon as the last actuation came in lockstep.

use anyhow::{Result, anyhow};
use hil_runtime::clock::{now_ns, wait_until_ns};
use hil_runtime::frame::Frame;
use hil_runtime::wait::WaitStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;

/// The cycle number of the message that ends a chain.
const STOP: u64 = u64::MAX;
/// The cycle number of the ticks that wait for the chain to come up.
const WARM_UP: u64 = u64::MAX - 1;

/// One process's iceoryx2 node and services.
struct Raw {
    node: Node<ipc::Service>,
    instance: String,
}

impl Raw {
    fn attach(instance: &str, name: &str) -> Result<Raw> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(|e| anyhow!("{e:?}"))?)
            .config(&hil_runtime::bus::config(instance)?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("iceoryx2 node {name}: {e:?}"))?;
        Ok(Raw {
            node,
            instance: instance.to_string(),
        })
    }

    fn name(&self, rel: &str) -> Result<ServiceName> {
        ServiceName::new(&format!("raw/{}/{rel}", self.instance)).map_err(|e| anyhow!("{e:?}"))
    }

    fn topic(
        &self,
        rel: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Frame, ()>,
    > {
        self.node
            .service_builder(&self.name(rel)?)
            .publish_subscribe::<Frame>()
            .subscriber_max_buffer_size(64)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| anyhow!("service {rel}: {e:?}"))
    }

    fn publisher(&self, rel: &str) -> Result<Publisher<ipc::Service, Frame, ()>> {
        self.topic(rel)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("publisher {rel}: {e:?}"))
    }

    fn subscriber(&self, rel: &str) -> Result<Subscriber<ipc::Service, Frame, ()>> {
        self.topic(rel)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("subscriber {rel}: {e:?}"))
    }

    fn event(
        &self,
        who: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        self.node
            .service_builder(&self.name(&format!("wake/{who}"))?)
            .event()
            .open_or_create()
            .map_err(|e| anyhow!("event {who}: {e:?}"))
    }

    fn listener(&self, who: &str) -> Result<Listener<ipc::Service>> {
        self.event(who)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("listener {who}: {e:?}"))
    }

    fn notifier(&self, who: &str) -> Result<Notifier<ipc::Service>> {
        self.event(who)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("notifier {who}: {e:?}"))
    }
}

fn send(p: &Publisher<ipc::Service, Frame, ()>, cycle: u64, stamp_ns: u64) -> Result<()> {
    let s = p.loan_uninit().map_err(|e| anyhow!("loan: {e:?}"))?;
    s.write_payload(Frame::header(cycle, stamp_ns, 1, 0))
        .send()
        .map_err(|e| anyhow!("send: {e:?}"))?;
    Ok(())
}

/// Waits for the next message on `sub` with `strategy`: plain iceoryx2 (`timed_wait` on
/// the listener to block, `receive` in a loop to spin).
fn next(
    sub: &Subscriber<ipc::Service, Frame, ()>,
    listener: &Listener<ipc::Service>,
    strategy: WaitStrategy,
) -> Result<Frame> {
    Ok(next_until(sub, listener, strategy, u64::MAX)?.expect("no time limit: a frame"))
}

/// [`next`] until the CLOCK_MONOTONIC time `until_ns` at the latest (`None` after it).
fn next_until(
    sub: &Subscriber<ipc::Service, Frame, ()>,
    listener: &Listener<ipc::Service>,
    strategy: WaitStrategy,
    until_ns: u64,
) -> Result<Option<Frame>> {
    let spin_ns = strategy.poll_ns();
    let start = now_ns();
    loop {
        if let Some(s) = sub.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
            return Ok(Some(*s));
        }
        let now = now_ns();
        if now >= until_ns {
            return Ok(None);
        }
        if now - start < spin_ns {
            strategy.pause();
            continue;
        }
        listener
            .timed_wait(|_| {}, Duration::from_millis(100))
            .map_err(|e| anyhow!("wait: {e:?}"))?;
    }
}

/// The roles of the processes of a chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Waits for the tick, samples, waits for the command, actuates.
    Driver,
    /// Hop `k` (1-based) of `hops`: passes the frame on.
    Hop(usize),
}

impl std::str::FromStr for Role {
    type Err = String;
    /// `driver` or `hopK` (K from 1), as `hil bench-raw ROLE` names the role.
    fn from_str(s: &str) -> Result<Role, String> {
        match s {
            "driver" => Ok(Role::Driver),
            r => r
                .strip_prefix("hop")
                .and_then(|k| k.parse().ok())
                .map(Role::Hop)
                .ok_or_else(|| format!("role {r:?} is not `driver` or `hopK`")),
        }
    }
}

/// One process of the chain as `hil bench-raw` runs it: it dies with the bench that
/// started it, applies the real-time setup `rt` where permitted, and [`serve`]s `role`.
pub fn process(
    instance: &str,
    role: Role,
    hops: usize,
    strategy: WaitStrategy,
    rt: Option<&hil_runtime::graph::RealtimeSetup>,
) -> Result<()> {
    // SAFETY: prctl with PR_SET_PDEATHSIG has no memory effects.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    if let Some(rt) = rt {
        let _ = hil_runtime::rt::apply(rt);
    }
    serve(instance, role, hops, strategy)
}

/// Runs one process of the chain `instance` with `hops` models until the stop message.
pub fn serve(instance: &str, role: Role, hops: usize, strategy: WaitStrategy) -> Result<()> {
    let name = match role {
        Role::Driver => "driver".to_string(),
        Role::Hop(k) => format!("hop{k}"),
    };
    let raw = Raw::attach(instance, &name)?;
    let listener = raw.listener(&name)?;
    match role {
        Role::Driver => {
            let tick = raw.subscriber("tick")?;
            let cmd = raw.subscriber(&format!("s{hops}"))?;
            let sample = raw.publisher("s0")?;
            let done = raw.publisher("done")?;
            let wake_hop = raw.notifier("hop1")?;
            let wake_ticker = raw.notifier("ticker")?;
            loop {
                let t = next(&tick, &listener, strategy)?;
                send(&sample, t.cycle, now_ns())?;
                let _ = wake_hop.notify();
                if t.cycle == STOP {
                    return Ok(());
                }
                let c = if t.cycle == WARM_UP {
                    // A hop that was not up yet lost the sample: the ticker sends another.
                    match next_until(&cmd, &listener, strategy, now_ns() + 100_000_000)? {
                        Some(c) => c,
                        None => continue,
                    }
                } else {
                    // (Replies to warm-up ticks that came late are left behind.)
                    loop {
                        let c = next(&cmd, &listener, strategy)?;
                        if c.cycle == t.cycle {
                            break c;
                        }
                    }
                };
                send(&done, c.cycle, now_ns())?;
                let _ = wake_ticker.notify();
            }
        }
        Role::Hop(k) => {
            let input = raw.subscriber(&format!("s{}", k - 1))?;
            let output = raw.publisher(&format!("s{k}"))?;
            let next_name = if k == hops {
                "driver".to_string()
            } else {
                format!("hop{}", k + 1)
            };
            let wake_next = raw.notifier(&next_name)?;
            loop {
                let f = next(&input, &listener, strategy)?;
                send(&output, f.cycle, now_ns())?;
                let _ = wake_next.notify();
                if f.cycle == STOP {
                    return Ok(());
                }
            }
        }
    }
}

/// What a run of the chain measured.
pub struct RawRun {
    /// Tick-to-actuate latency from the scheduled cycle start, ns.
    pub latency: hdrhistogram::Histogram<u64>,
    /// Cycles whose actuation came after the deadline (or not at all).
    pub misses: u64,
    /// Cycles per second achieved.
    pub rate: f64,
}

/// The ticker's side: starts the chain's processes with `spawn(role)`, ticks `cycles`
/// times at `rate_hz` (0: lockstep), counts actuations later than `deadline_ns` after the
/// cycle start as misses, and stops the chain.
pub fn run(
    instance: &str,
    hops: usize,
    strategy: WaitStrategy,
    rate_hz: f64,
    cycles: u64,
    deadline_ns: u64,
    mut spawn: impl FnMut(Role) -> Result<std::process::Child>,
) -> Result<RawRun> {
    let raw = Raw::attach(instance, "ticker")?;
    let listener = raw.listener("ticker")?;
    let tick = raw.publisher("tick")?;
    let done = raw.subscriber("done")?;
    let wake_driver = raw.notifier("driver")?;
    let mut children = Vec::new();
    let result = (|| -> Result<RawRun> {
        children.push(spawn(Role::Driver)?);
        for k in 1..=hops {
            children.push(spawn(Role::Hop(k))?);
        }
        // Every process is up when the driver's subscriber to the tick exists and the last
        // hop's publisher is there: wait until the chain carries a frame end to end.
        let up_until = now_ns() + 10_000_000_000;
        loop {
            use iceoryx2::port::update_connections::UpdateConnections;
            let _ = tick.update_connections();
            send(&tick, WARM_UP, now_ns())?;
            let _ = wake_driver.notify();
            let got = (0..100).any(|_| {
                std::thread::sleep(Duration::from_millis(1));
                matches!(done.receive(), Ok(Some(_)))
            });
            if got {
                break;
            }
            if now_ns() > up_until {
                return Err(anyhow!("the raw chain did not come up"));
            }
        }
        while done.receive().ok().flatten().is_some() {}
        let mut hist = hil_runtime::summary::histogram();
        let period = if rate_hz > 0.0 {
            (1e9 / rate_hz).round() as u64
        } else {
            0
        };
        let t0 = now_ns() + 1_000_000;
        let mut actuated = 0u64;
        let mut starts: Vec<u64> = vec![0; cycles as usize];
        let record = |f: Frame, starts: &[u64], hist: &mut hdrhistogram::Histogram<u64>| {
            if let Some(&t) = starts.get(f.cycle as usize)
                && t != 0
            {
                let l = f.stamp_ns.saturating_sub(t);
                hist.saturating_record(l.max(1));
                l
            } else {
                0
            }
        };
        let mut misses = 0u64;
        for k in 0..cycles {
            let t_k = if period > 0 {
                t0 + k * period
            } else {
                now_ns()
            };
            if period > 0 {
                wait_until_ns(t_k, strategy.timer_spin_ns());
            }
            starts[k as usize] = t_k;
            send(&tick, k, t_k)?;
            let _ = wake_driver.notify();
            if period == 0 {
                let f = next(&done, &listener, strategy)?;
                record(f, &starts, &mut hist);
                actuated += 1;
            } else {
                while let Some(s) = done.receive().map_err(|e| anyhow!("{e:?}"))? {
                    if record(*s, &starts, &mut hist) > deadline_ns {
                        misses += 1;
                    }
                    actuated += 1;
                }
            }
        }
        let wall = (now_ns() - t0) as f64 * 1e-9;
        // The last actuations.
        let until = now_ns() + 50_000_000;
        while actuated < cycles && now_ns() < until {
            while let Some(s) = done.receive().map_err(|e| anyhow!("{e:?}"))? {
                if record(*s, &starts, &mut hist) > deadline_ns && period > 0 {
                    misses += 1;
                }
                actuated += 1;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        if period > 0 {
            misses += cycles.saturating_sub(actuated);
        }
        Ok(RawRun {
            latency: hist,
            misses,
            rate: cycles as f64 / wall.max(1e-9),
        })
    })();
    let _ = send(&tick, STOP, now_ns());
    let _ = wake_driver.notify();
    hil_runtime::process::reap(&mut children, Duration::from_secs(3));
    result
}
