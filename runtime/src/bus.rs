//! The bus: iceoryx2 services of one running graph.
//!
//! Every process of a graph opens its iceoryx2 node with a configuration whose file prefix
//! is `iox2_<instance>_`, and names its services `hil/<instance>/...`. Two graphs (and
//! parallel tests) under distinct instance names therefore never see each other, and
//! [`purge`] can remove every resource of one instance after its processes are gone.
//!
//! Services of an instance:
//! - `hil/I/tick` ([`Tick`](crate::frame::Tick)), supervisor → nodes;
//! - `hil/I/done` ([`Done`](crate::frame::Done)), nodes → supervisor;
//! - `hil/I/cycle` ([`CycleReport`](crate::frame::CycleReport)), supervisor → recorder;
//! - `hil/I/port/NODE/PORT` ([`Frame`](crate::frame::Frame)), one per output port;
//! - `hil/I/wake/NODE` (event), notified when something for NODE was published.
//!
//! Every subscriber buffers [`BUFFER`] samples, but a recorder's: in realtime the services a
//! recorder reads (its ports and `cycle`) let it buffer its `buffer` seconds of cycles
//! ([`Bus::recording`]), so that a recorder stalled that long loses nothing. Their
//! publishers preallocate for that one large buffer and [`BUFFER`] for every other
//! subscriber, not the large buffer for each; a full buffer overwrites its oldest sample
//! (safe overflow, never a wait of the publisher).

use crate::frame::MAX_NODES;
use anyhow::{Result, anyhow};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::collections::HashMap;
use std::fmt::Debug;
use std::path::Path;
use std::time::Duration;

/// Samples a subscriber buffers before the oldest is overwritten.
pub const BUFFER: usize = 512;

/// A publisher of `T` on the bus.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
/// A subscriber of `T` on the bus.
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;

/// Checks an instance name: 1 to 32 of `[A-Za-z0-9_-]`.
pub fn valid_instance(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 32
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// The iceoryx2 configuration of an instance: its own file prefix (also `hil bench`'s
/// raw chain, which opens iceoryx2 itself).
pub fn config(instance: &str) -> Result<Config> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(format!("iox2_{instance}_").as_bytes())
        .map_err(|e| anyhow!("instance name {instance:?} is not usable as a file prefix: {e:?}"))?;
    Ok(cfg)
}

/// One process's attachment to the bus of an instance.
pub struct Bus {
    node: Node<ipc::Service>,
    instance: String,
    /// The services recorders read (relative names) and how many recorders read each.
    recorded: HashMap<String, usize>,
    /// Samples a recorder's subscriber buffers on those services (others: [`BUFFER`]).
    record_buffer: usize,
}

impl Bus {
    /// Attaches process `name` to the bus of `instance`.
    pub fn attach(instance: &str, name: &str) -> Result<Bus> {
        if !valid_instance(instance) {
            return Err(anyhow!(
                "instance name {instance:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -"
            ));
        }
        set_log_level(LogLevel::Error);
        // Timers of this process (deadline waits) fire within 1 µs, not the default 50 µs.
        // SAFETY: prctl(PR_SET_TIMERSLACK) only changes this thread's timer slack.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1000) };
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(|e| anyhow!("node name {name:?}: {e:?}"))?)
            .config(&config(instance)?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node {name}: {e:?}"))?;
        Ok(Bus {
            node,
            instance: instance.to_string(),
            recorded: HashMap::new(),
            record_buffer: BUFFER,
        })
    }

    /// This bus with the recorders' buffers of `graph` ([`crate::graph::Graph::record_buffers`]):
    /// every process of a run attaches so, so that whichever creates a service sizes it alike.
    pub fn recording(mut self, graph: &crate::graph::Graph) -> Bus {
        let (recorded, samples) = graph.record_buffers();
        self.recorded = recorded;
        self.record_buffer = samples;
        self
    }

    /// The most samples a subscriber of service `rel` may buffer.
    fn max_buffer(&self, rel: &str) -> usize {
        if self.recorded.contains_key(rel) {
            self.record_buffer.max(BUFFER)
        } else {
            BUFFER
        }
    }

    fn service_name(&self, rel: &str) -> Result<ServiceName> {
        ServiceName::new(&format!("hil/{}/{rel}", self.instance))
            .map_err(|e| anyhow!("service name {rel:?}: {e:?}"))
    }

    fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        rel: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
    {
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeOpenError as Open, PublishSubscribeOpenOrCreateError as E,
        };
        let racing = |e: &E| {
            matches!(
                e,
                E::PublishSubscribeOpenError(Open::HangsInCreation) | E::SystemInFlux
            )
        };
        let name = self.service_name(rel)?;
        until_created(racing, || {
            self.pubsub_builder::<T>(&name, rel).open_or_create()
        })
        .map_err(|e| anyhow!("cannot open service {rel}: {e:?}"))
    }

    fn pubsub_builder<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &ServiceName,
        rel: &str,
    ) -> iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service> {
        self.node
            .service_builder(name)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(self.max_buffer(rel))
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(MAX_NODES + 2)
            .max_subscribers(MAX_NODES + 2)
            .max_nodes(2 * MAX_NODES + 4)
    }

    /// A subscriber on service `rel`, which must exist (a run created it): observers
    /// outside a run never create services of it.
    pub fn subscriber_existing<T: Debug + ZeroCopySend + 'static>(
        &self,
        rel: &str,
    ) -> Result<Sub<T>> {
        self.pubsub_builder::<T>(&self.service_name(rel)?, rel)
            .open()
            .map_err(|e| anyhow!("service {rel} is not open: {e:?}"))?
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rel}: {e:?}"))
    }

    /// A publisher on service `rel` (relative to `hil/<instance>/`). It never waits for a
    /// subscriber: a full buffer overwrites its oldest sample.
    ///
    /// On a service a recorder reads with its large buffer, the publisher preallocates
    /// samples for the recorders' buffers and [`BUFFER`] for every other subscriber (all of
    /// them buffer [`BUFFER`]: [`Bus::subscriber`], [`Bus::subscriber_existing`]), instead
    /// of iceoryx2's worst case of the large buffer for every subscriber. A process that does
    /// not know the recorders ([`Bus::recording`]) preallocates for that worst case.
    pub fn publisher<T: Debug + ZeroCopySend + 'static>(&self, rel: &str) -> Result<Pub<T>> {
        const LOANED: usize = 4;
        let factory = self.pubsub::<T>(rel)?;
        let c = factory.static_config();
        let (max, subs, borrowed) = (
            c.subscriber_max_buffer_size(),
            c.max_subscribers(),
            c.subscriber_max_borrowed_samples(),
        );
        let history = c.history_size();
        let mut builder = factory
            .publisher_builder()
            .max_loaned_samples(LOANED)
            .backpressure_strategy(BackpressureStrategy::DiscardData);
        if let Some(&k) = self.recorded.get(rel)
            && max > BUFFER
        {
            let k = k.min(subs);
            let need = k * (max + borrowed) + (subs - k) * (BUFFER + borrowed) + history + LOANED;
            builder = builder.override_sample_preallocation(move |_| need);
        }
        builder
            .create()
            .map_err(|e| anyhow!("cannot publish on {rel}: {e:?}"))
    }

    /// A subscriber on service `rel`, buffering [`BUFFER`] samples.
    pub fn subscriber<T: Debug + ZeroCopySend + 'static>(&self, rel: &str) -> Result<Sub<T>> {
        self.pubsub::<T>(rel)?
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rel}: {e:?}"))
    }

    /// A recorder's subscriber on service `rel`: it buffers the recorders' buffer of cycles
    /// ([`Bus::recording`]; [`BUFFER`] without one), at most what the service allows.
    /// Returns it and that number.
    pub fn recorder_subscriber<T: Debug + ZeroCopySend + 'static>(
        &self,
        rel: &str,
    ) -> Result<(Sub<T>, usize)> {
        let factory = self.pubsub::<T>(rel)?;
        let n = if self.recorded.contains_key(rel) {
            self.record_buffer
        } else {
            BUFFER
        }
        .min(factory.static_config().subscriber_max_buffer_size());
        let sub = factory
            .subscriber_builder()
            .buffer_size(n)
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rel}: {e:?}"))?;
        Ok((sub, n))
    }

    fn event(
        &self,
        who: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        use iceoryx2::service::builder::event::{
            EventOpenError as Open, EventOpenOrCreateError as E,
        };
        let racing = |e: &E| {
            matches!(
                e,
                E::EventOpenError(Open::HangsInCreation) | E::SystemInFlux
            )
        };
        let name = self.service_name(&format!("wake/{who}"))?;
        until_created(racing, || {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(MAX_NODES + 2)
                .max_listeners(4)
                .max_nodes(2 * MAX_NODES + 4)
                .open_or_create()
        })
        .map_err(|e| anyhow!("cannot open wake event of {who}: {e:?}"))
    }

    /// A waker for process `who`: others notify it through [`Bus::notifier`].
    pub fn waker(&self, who: &str) -> Result<Waker> {
        let listener = self
            .event(who)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("cannot listen on wake event of {who}: {e:?}"))?;
        Ok(Waker { listener })
    }

    /// A notifier that wakes process `who`.
    pub fn notifier(&self, who: &str) -> Result<Notifier<ipc::Service>> {
        self.event(who)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("cannot notify {who}: {e:?}"))
    }

    /// Removes the resources of processes of this instance that died without cleaning up.
    pub fn cleanup_dead(&self) {
        let _ = self.node.try_cleanup_dead_nodes();
    }
}

/// How long [`until_created`] keeps trying while another process is still creating a
/// service: iceoryx2's own wait is short, and a creator that a busy machine holds back can
/// take longer.
const CREATION_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// Runs `open` (an `open_or_create`) again while its error is one that `racing` says
/// another process's creation of the same service causes, for at most [`CREATION_WAIT`].
fn until_created<R, E>(
    racing: impl Fn(&E) -> bool,
    mut open: impl FnMut() -> std::result::Result<R, E>,
) -> std::result::Result<R, E> {
    let until = std::time::Instant::now() + CREATION_WAIT;
    loop {
        match open() {
            Err(e) if racing(&e) && std::time::Instant::now() < until => {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            r => return r,
        }
    }
}

/// Publishes one value.
pub fn send<T: Debug + ZeroCopySend + Copy + 'static>(p: &Pub<T>, value: T) -> Result<()> {
    let sample = p.loan_uninit().map_err(|e| anyhow!("loan: {e:?}"))?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| anyhow!("send: {e:?}"))?;
    Ok(())
}

/// Receives everything pending, calling `f` for each value in order.
pub fn drain<T: Debug + ZeroCopySend + Copy + 'static>(
    s: &Sub<T>,
    mut f: impl FnMut(T),
) -> Result<()> {
    drain_ref(s, |v| f(*v))
}

/// Receives everything pending, calling `f` with each value in place, in order: a consumer
/// that needs part of a large value copies only that part (the rest of its cache lines
/// stay with the publisher's core).
pub fn drain_ref<T: Debug + ZeroCopySend + 'static>(
    s: &Sub<T>,
    mut f: impl FnMut(&T),
) -> Result<()> {
    while let Some(sample) = s.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
        f(&sample);
    }
    Ok(())
}

/// Connects a publisher to every subscriber that exists now (iceoryx2 otherwise connects
/// on the first send).
pub fn connect<T: Debug + ZeroCopySend + 'static>(p: &Pub<T>) {
    use iceoryx2::port::update_connections::UpdateConnections;
    let _ = p.update_connections();
}

/// Wakes a process (errors are ignored: a missing listener is not a fault of the sender).
pub fn wake(n: &Notifier<ipc::Service>) {
    let _ = n.notify();
}

/// The receiving end of a process's wake-up event.
pub struct Waker {
    listener: Listener<ipc::Service>,
}

impl Waker {
    /// Blocks until notified or `timeout` passes. Returns true when a notification came (or
    /// was pending), false on the timeout.
    ///
    /// iceoryx2's own `timed_wait` sets SO_RCVTIMEO on its socket, which Linux rounds up to
    /// whole jiffies (4 ms at HZ=250): far too coarse for a deadline. The listener's file
    /// descriptor is waited on with `ppoll` instead, whose timeout is a high-resolution timer.
    ///
    /// No wake-up may be lost on the way: iceoryx2's notifier skips the socket send while
    /// the listener's state says NOTIFIED, and only the listener's own wait calls reset that
    /// state. A notification that lands while the listener drains can leave the state
    /// NOTIFIED with an empty socket, so a bare `ppoll` would sleep through every later
    /// notification. The listener is therefore drained first, which resets a stale state
    /// (and returns at once when something was pending), and only then polled. The
    /// notification that ends the poll is left in the socket: the process turns to its
    /// work at once, and the next wait drains it.
    pub fn wait(&self, timeout: Duration) -> bool {
        if self.listener.try_wait(|_| {}).unwrap_or(0) > 0 {
            return true;
        }
        self.poll(timeout)
    }

    /// Sleeps until notified, the CLOCK_MONOTONIC time `until_ns` or 20 ms from now, without
    /// draining first: for a process that is not woken on its critical path (a realtime
    /// supervisor between a tick and the collection of its reports), so that the process it
    /// has just woken gets the core at once. A stale listener state can make it miss a
    /// notification until then; the next [`Waker::wait`] resets it. Returns true when a
    /// notification came.
    pub fn sleep_until(&self, until_ns: u64) -> bool {
        let now = crate::clock::now_ns();
        until_ns > now && self.poll(Duration::from_nanos(until_ns - now).min(SLEEP_SLICE))
    }

    fn poll(&self, timeout: Duration) -> bool {
        // SAFETY: the descriptor stays owned by the listener, which outlives this call.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        n > 0
    }
}

impl crate::wait::Sleep for Waker {
    fn sleep(&self, timeout: Duration) -> bool {
        self.wait(timeout)
    }
}

/// The longest single sleep of [`Waker::sleep_until`].
const SLEEP_SLICE: Duration = Duration::from_millis(20);

/// Removes every iceoryx2 file of `instance` from `/dev/shm` and the iceoryx2 root
/// (`/tmp/iceoryx2`). Call only when no process of the instance is running. Returns the
/// number of files removed.
pub fn purge(instance: &str) -> usize {
    let prefix = format!("iox2_{instance}_");
    let mut removed = 0;
    removed += purge_dir(Path::new("/dev/shm"), &prefix, false);
    removed += purge_dir(Path::new("/tmp/iceoryx2"), &prefix, true);
    removed
}

/// Lists the iceoryx2 files of `instance` that still exist (for tests and `hil status`).
pub fn leftovers(instance: &str) -> Vec<String> {
    let prefix = format!("iox2_{instance}_");
    let mut out = Vec::new();
    list_dir(Path::new("/dev/shm"), &prefix, false, &mut out);
    list_dir(Path::new("/tmp/iceoryx2"), &prefix, true, &mut out);
    out
}

fn list_dir(dir: &Path, prefix: &str, recurse: bool, out: &mut Vec<String>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let path = e.path();
        if path.is_dir() {
            if recurse {
                list_dir(&path, prefix, true, out);
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path.display().to_string());
        }
    }
}

fn purge_dir(dir: &Path, prefix: &str, recurse: bool) -> usize {
    let mut files = Vec::new();
    list_dir(dir, prefix, recurse, &mut files);
    let mut n = 0;
    for f in &files {
        if std::fs::remove_file(f).is_ok() {
            n += 1;
        }
        // Node folders under the iceoryx2 root hold only one node's files: drop them if empty.
        if let Some(parent) = Path::new(f).parent()
            && parent != dir
        {
            let _ = std::fs::remove_dir(parent);
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// `sleep_until` keeps to its limit and to its 20 ms slice, ends on a notification, and
    /// leaves that notification for the next wait to drain.
    #[test]
    fn sleep_until_ends_on_a_notification_or_its_limit() {
        use crate::clock::now_ns;
        let inst = format!("sleep-{}", std::process::id());
        {
            let bus = Bus::attach(&inst, "sleeper").unwrap();
            let waker = bus.waker("sleeper").unwrap();
            let notifier = bus.notifier("sleeper").unwrap();
            let t = now_ns();
            assert!(!waker.sleep_until(t + 5_000_000));
            assert!(now_ns() >= t + 5_000_000, "woke before its limit");
            let t = now_ns();
            assert!(!waker.sleep_until(t + 10_000_000_000));
            let slept = now_ns() - t;
            assert!(
                (20_000_000..2_000_000_000).contains(&slept),
                "slept {slept} ns, not one 20 ms slice"
            );
            assert!(
                !waker.sleep_until(now_ns().saturating_sub(1)),
                "a limit past"
            );
            wake(&notifier);
            let t = now_ns();
            assert!(waker.sleep_until(t + 1_000_000_000));
            assert!(
                now_ns() - t < 500_000_000,
                "slept through a pending notification"
            );
            // Still pending: the next wait takes it at once, the one after sleeps.
            assert!(waker.wait(Duration::from_secs(1)));
            assert!(!waker.wait(Duration::from_millis(1)));
        }
        purge(&inst);
    }

    /// A listener woken by two partners at once, as a driver is by the tick and by the
    /// commands of its producers: each partner notifies it, waits for its answer, and
    /// notifies again, so notifications land at every point of the listener's waits and
    /// drains. Every wait that ends by its timeout although a partner's notification had
    /// been sent before that timeout was due is a lost wake-up; over a million wake-ups
    /// there must be none. (A notification sent after the timeout was due, which a loaded
    /// machine can delay that long, is not one: the partner stamps each notification once
    /// it is sent.)
    #[test]
    fn no_wake_up_is_lost() {
        let inst = format!("wake-{}", std::process::id());
        let rounds: u64 = std::env::var("HIL_WAKE_ROUNDS")
            .ok()
            .and_then(|r| r.parse().ok())
            .unwrap_or(300_000);
        let timeout = Duration::from_millis(50);
        // sent[p]: notifications partner p has sent; seen[p]: those the listener answered;
        // sent_at[p]: when the newest was sent (ns, `u64::MAX` while it is being sent).
        let sent = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
        let seen = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
        let sent_at = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
        let partner = |p: usize| {
            let (sent, seen, sent_at, inst) =
                (sent.clone(), seen.clone(), sent_at.clone(), inst.clone());
            std::thread::spawn(move || -> u64 {
                let mut woken = 0u64;
                let bus = Bus::attach(&inst, &format!("partner{p}")).unwrap();
                let waker = bus.waker(&format!("partner{p}")).unwrap();
                let listener = bus.notifier("listener").unwrap();
                std::thread::sleep(Duration::from_millis(200));
                // Two notifications a round, the second after a pause of 0 to ~3 µs, so
                // that it lands anywhere in the listener's handling of the first.
                let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ p as u64;
                let notify = |n: u64| {
                    sent_at[p].store(u64::MAX, Ordering::SeqCst);
                    sent[p].store(n, Ordering::SeqCst);
                    wake(&listener);
                    sent_at[p].store(crate::clock::now_ns(), Ordering::SeqCst);
                };
                for k in 1..=rounds {
                    notify(2 * k - 1);
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    let pause = std::time::Instant::now() + Duration::from_nanos(rng % 3000);
                    while std::time::Instant::now() < pause {
                        std::hint::spin_loop();
                    }
                    notify(2 * k);
                    while seen[p].load(Ordering::SeqCst) < 2 * k {
                        woken += waker.wait(Duration::from_millis(20)) as u64;
                    }
                }
                woken
            })
        };
        let listener = {
            let (sent, seen, sent_at, inst) =
                (sent.clone(), seen.clone(), sent_at.clone(), inst.clone());
            std::thread::spawn(move || -> (u64, u64) {
                let bus = Bus::attach(&inst, "listener").unwrap();
                let waker = bus.waker("listener").unwrap();
                let partners = [
                    bus.notifier("partner0").unwrap(),
                    bus.notifier("partner1").unwrap(),
                ];
                let (mut lost, mut woken) = (0u64, 0u64);
                while seen.iter().any(|s| s.load(Ordering::SeqCst) < 2 * rounds) {
                    let mut answered = false;
                    for p in 0..2 {
                        let s = sent[p].load(Ordering::SeqCst);
                        if s > seen[p].load(Ordering::SeqCst) {
                            seen[p].store(s, Ordering::SeqCst);
                            wake(&partners[p]);
                            answered = true;
                        }
                    }
                    if answered {
                        continue;
                    }
                    let due = crate::clock::now_ns() + timeout.as_nanos() as u64;
                    if waker.wait(timeout) {
                        woken += 1;
                    } else if (0..2).any(|p| {
                        sent[p].load(Ordering::SeqCst) > seen[p].load(Ordering::SeqCst)
                            && sent_at[p].load(Ordering::SeqCst) < due
                    }) {
                        // Slept through the whole timeout with a notification sent before
                        // it was due.
                        lost += 1;
                    }
                }
                (lost, woken)
            })
        };
        let (a, b) = (partner(0), partner(1));
        let partners_woken = a.join().unwrap() + b.join().unwrap();
        let (lost, listener_woken) = listener.join().unwrap();
        purge(&inst);
        let woken = partners_woken + listener_woken;
        eprintln!(
            "{} notifications, {woken} wake-ups ({listener_woken} of the listener), {lost} waits ended by the timeout while a notification was pending",
            4 * rounds
        );
        assert!(woken >= 1_000_000 || std::env::var("HIL_WAKE_ROUNDS").is_ok());
        assert_eq!(lost, 0, "lost wake-ups");
    }
}
