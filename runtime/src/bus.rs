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

use crate::frame::MAX_NODES;
use anyhow::{Result, anyhow};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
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

/// The iceoryx2 configuration of an instance: its own file prefix.
fn config(instance: &str) -> Result<Config> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(format!("iox2_{instance}_").as_bytes())
        .map_err(|e| anyhow!("instance name {instance:?} is not usable as a file prefix: {e:?}"))?;
    Ok(cfg)
}

/// One process's attachment to the bus of an instance.
pub struct Bus {
    node: Node<ipc::Service>,
    instance: String,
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
        })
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
        self.pubsub_builder::<T>(rel)?
            .open_or_create()
            .map_err(|e| anyhow!("cannot open service {rel}: {e:?}"))
    }

    fn pubsub_builder<T: Debug + ZeroCopySend + 'static>(
        &self,
        rel: &str,
    ) -> Result<iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service>> {
        Ok(self
            .node
            .service_builder(&self.service_name(rel)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(MAX_NODES + 2)
            .max_subscribers(MAX_NODES + 2)
            .max_nodes(2 * MAX_NODES + 4))
    }

    /// A subscriber on service `rel`, which must exist (a run created it): observers
    /// outside a run never create services of it.
    pub fn subscriber_existing<T: Debug + ZeroCopySend + 'static>(
        &self,
        rel: &str,
    ) -> Result<Sub<T>> {
        self.pubsub_builder::<T>(rel)?
            .open()
            .map_err(|e| anyhow!("service {rel} is not open: {e:?}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rel}: {e:?}"))
    }

    /// A publisher on service `rel` (relative to `hil/<instance>/`).
    pub fn publisher<T: Debug + ZeroCopySend + 'static>(&self, rel: &str) -> Result<Pub<T>> {
        self.pubsub::<T>(rel)?
            .publisher_builder()
            .max_loaned_samples(4)
            .create()
            .map_err(|e| anyhow!("cannot publish on {rel}: {e:?}"))
    }

    /// A subscriber on service `rel`.
    pub fn subscriber<T: Debug + ZeroCopySend + 'static>(&self, rel: &str) -> Result<Sub<T>> {
        self.pubsub::<T>(rel)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("cannot subscribe to {rel}: {e:?}"))
    }

    fn event(
        &self,
        who: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        self.node
            .service_builder(&self.service_name(&format!("wake/{who}"))?)
            .event()
            .max_notifiers(MAX_NODES + 2)
            .max_listeners(4)
            .max_nodes(2 * MAX_NODES + 4)
            .open_or_create()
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
    while let Some(sample) = s.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
        f(*sample);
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
    /// Blocks until notified or `timeout` passes; drains all pending notifications.
    ///
    /// iceoryx2's own `timed_wait` sets SO_RCVTIMEO on its socket, which Linux rounds up to
    /// whole jiffies (4 ms at HZ=250): far too coarse for a deadline. The listener's file
    /// descriptor is waited on with `ppoll` instead, whose timeout is a high-resolution timer.
    pub fn wait(&self, timeout: Duration) {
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
        unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        let _ = self.listener.try_wait(|_| {});
    }
}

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
