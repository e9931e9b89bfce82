//! The control plane of a running instance: `hil status`, `hil stop`, `hil swap`, `hil list`.
//!
//! A Unix socket, `control.sock`, in the instance's folder (mode 0700, the socket itself
//! 0600, see [`crate::instance`]): local and per user by the file system's own permissions,
//! with nothing to configure and no port to collide on. Another user cannot even reach the
//! folder. An iceoryx2 request-response service would have shared the instance's prefix but
//! not this per-user guarantee, and the control plane has no need for zero copy.
//!
//! One JSON request per connection, one JSON reply line. A thread of the supervisor accepts
//! connections, so the cycle loop never waits on a client: it publishes a status snapshot
//! every few cycles and polls a channel for the requests it must carry out itself (swaps,
//! parameter changes).
//!
//! **The supervisor validates.** It trusts no client: every `set` and `swap` is checked
//! here with the very checks `hil set` and `hil swap` run ([`crate::swap::validate`]:
//! the parameter exists, the value is finite and in range, the node's kind accepts it, a
//! new entry passes its kind's check and the stability guard and keeps the node's ports)
//! before the cycle loop sees it; a refused request changes nothing and is answered
//! `ok: false` with the reason. A request line is at most [`MAX_REQUEST`] bytes (a longer
//! one is refused unread), it must arrive within [`REQUEST_TIMEOUT`], and at most
//! [`MAX_CLIENTS`] connections are served at once, each on a thread of its own: a slow or
//! silent client holds nothing but its own connection.

use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The longest request line the supervisor reads, bytes (1 MiB).
pub const MAX_REQUEST: usize = 1 << 20;
/// How long a client has to send its request line.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(1);
/// Connections served at once; more are refused at once.
pub const MAX_CLIENTS: usize = 16;

/// A request to a running instance.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    /// The status of the run.
    Status,
    /// End the run as planned (trace complete, exit 0).
    Stop,
    /// Replace a node's process by a new generation.
    Swap(SwapRequest),
    /// Change a tunable parameter of a running node at an announced cycle.
    Set(SetRequest),
}

/// What `hil set` asks (checked by the client, and again by the supervisor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetRequest {
    /// Node name.
    pub node: String,
    /// Index of the parameter among the node's tunables.
    pub param: usize,
    /// The new value.
    pub value: f64,
}

/// A change made by `hil set`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetDone {
    /// Node name.
    pub node: String,
    /// Parameter name.
    pub param: String,
    /// The new value.
    pub value: f64,
    /// The first cycle with it.
    pub cycle: u64,
}

/// What `hil swap` asks: the node, its new entry (checked by the client, and again by the
/// supervisor, which takes `launch`, `params` and `tunables` from its own check of
/// `config`) and the protocol's windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapRequest {
    /// Node name.
    pub node: String,
    /// The node's new entry as RON (kind and config).
    pub config: String,
    /// How to start it.
    pub launch: crate::types::Launch,
    /// Its numeric parameters.
    pub params: std::collections::BTreeMap<String, f64>,
    /// What the swap log records as the new spec (a file or a program).
    pub spec: String,
    /// Cycles the new process must meet its deadlines in shadow before it takes over.
    pub warmup: u64,
    /// Cycles over which consumers ramp from the old output to the new (0: switch at once).
    pub blend: u32,
    /// The new entry's tunable parameters (its own start values).
    #[serde(default)]
    pub tunables: Vec<crate::types::Tunable>,
}

/// A finished swap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapDone {
    /// Node name.
    pub node: String,
    /// The new generation.
    pub generation: u32,
    /// First cycle of its warm-up in shadow.
    pub warmup_start: u64,
    /// The cycle K from which it is active.
    pub cycle: u64,
    /// From the request to the switch, s (wall clock).
    pub seconds: f64,
}

/// A reply.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Reply {
    /// Whether the request was carried out.
    pub ok: bool,
    /// Why not (one sentence), when not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The status, for [`Request::Status`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<Status>,
    /// The result, for [`Request::Swap`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swap: Option<SwapDone>,
    /// The result, for [`Request::Set`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set: Option<SetDone>,
}

impl Reply {
    /// Done, nothing to report.
    pub fn ok() -> Reply {
        Reply {
            ok: true,
            error: None,
            status: None,
            swap: None,
            set: None,
        }
    }
    /// Not done, because of `why`.
    pub fn error(why: impl Into<String>) -> Reply {
        Reply {
            ok: false,
            error: Some(why.into()),
            status: None,
            swap: None,
            set: None,
        }
    }
}

/// The status of a run, as `hil status --json` prints it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Status {
    /// Instance name.
    pub instance: String,
    /// The graph file.
    pub graph: String,
    /// PID of the supervisor.
    pub pid: u32,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Cycle rate, Hz.
    pub rate_hz: f64,
    /// The last cycle ticked.
    pub cycle: u64,
    /// Cycles that missed a deadline so far.
    pub missed_cycles: u64,
    /// Cycles in which a driver applied the fallback so far.
    pub fallback_cycles: u64,
    /// Since the cycles began, s.
    pub uptime_s: f64,
    /// The nodes.
    pub nodes: Vec<NodeStatus>,
    /// The limits that tripped so far ([`crate::limits`]).
    #[serde(default)]
    pub trips: Vec<crate::limits::Trip>,
    /// The tick-to-actuate latencies so far, in log bins.
    #[serde(default)]
    pub latency: crate::summary::LiveLatency,
}

/// One node in [`Status`].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct NodeStatus {
    /// Node name.
    pub name: String,
    /// Kind.
    pub kind: String,
    /// PID of its active process (0 when none runs).
    pub pid: u32,
    /// Its active generation.
    pub generation: u32,
    /// `starting` (also while a restart comes up), `shadow` (a swap's new process is
    /// warming up), `active` or `down` (past its restart budget; see `cause`).
    pub state: String,
    /// Restarts after crashes so far.
    pub restarts: u32,
    /// Deadline misses so far.
    pub misses: u64,
    /// Worst report time after a cycle start, µs (drivers: tick to actuate).
    pub worst_latency_us: f64,
    /// Since its active process started, s.
    pub uptime_s: f64,
    /// The last restart: from the crash to the new generation's activation, ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_restart_ms: Option<f64>,
    /// Parameters `hil set` may change, with their values now.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub params: Vec<crate::types::Tunable>,
    /// Why the node is down or restarting: its last failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<String>,
}

/// Where the control socket of `instance` is.
pub fn socket_of(instance: &str) -> PathBuf {
    crate::instance::dir_of(instance).join("control.sock")
}

/// A request the cycle loop must carry out, with where its reply goes.
pub type Pending = (Request, Sender<Reply>);

/// How the server checks a `set` or `swap` request against the run's status before the
/// cycle loop sees it: the request to carry out, or why it is refused. The supervisor
/// passes `hil_runtime::swap::validate` with the run's kinds.
pub type Validate = dyn Fn(&Status, Request) -> Result<Request, String> + Send + Sync;

/// The supervisor's end: the socket's thread, the shared status and the requests.
pub struct Server {
    /// The latest status; the cycle loop writes it.
    pub status: Arc<Mutex<Status>>,
    /// Set by `hil stop`: the run ends as planned.
    pub stop: Arc<AtomicBool>,
    /// Requests for the cycle loop (validated).
    pub requests: Receiver<Pending>,
    quit: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    path: PathBuf,
}

impl Server {
    /// Listens on the control socket of the instance whose folder is `dir`; `initial` is
    /// the status served until the cycle loop publishes one; `validate` checks the requests.
    pub fn start(dir: &Path, initial: Status, validate: Arc<Validate>) -> Result<Server> {
        let path = dir.join("control.sock");
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path)
            .map_err(|e| anyhow!("cannot open the control socket {}: {e}", path.display()))?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
        listener.set_nonblocking(true)?;
        let status = Arc::new(Mutex::new(initial));
        let stop = Arc::new(AtomicBool::new(false));
        let quit = Arc::new(AtomicBool::new(false));
        let (tx, rx) = channel::<Pending>();
        let thread = {
            let (status, stop, quit) = (status.clone(), stop.clone(), quit.clone());
            std::thread::Builder::new()
                .name("control".into())
                .spawn(move || accept(listener, status, stop, quit, tx, validate))?
        };
        Ok(Server {
            status,
            stop,
            requests: rx,
            quit,
            thread: Some(thread),
            path,
        })
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

fn accept(
    listener: UnixListener,
    status: Arc<Mutex<Status>>,
    stop: Arc<AtomicBool>,
    quit: Arc<AtomicBool>,
    tx: Sender<Pending>,
    validate: Arc<Validate>,
) {
    let clients = Arc::new(AtomicUsize::new(0));
    while !quit.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                if clients.load(Ordering::Relaxed) >= MAX_CLIENTS {
                    let _ = stream.set_nonblocking(true);
                    answer(
                        &stream,
                        &Reply::error(format!(
                            "the supervisor serves {MAX_CLIENTS} control connections at once; try again"
                        )),
                    );
                    continue;
                }
                clients.fetch_add(1, Ordering::Relaxed);
                let (status, stop, tx, validate, n) = (
                    status.clone(),
                    stop.clone(),
                    tx.clone(),
                    validate.clone(),
                    clients.clone(),
                );
                let spawned = std::thread::Builder::new()
                    .name("control-client".into())
                    .spawn(move || {
                        serve(stream, &status, &stop, &tx, &*validate);
                        n.fetch_sub(1, Ordering::Relaxed);
                    });
                if spawned.is_err() {
                    clients.fetch_sub(1, Ordering::Relaxed);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// Writes `reply` as one line (within a second, or not at all).
fn answer(stream: &UnixStream, reply: &Reply) {
    let _ = stream.set_write_timeout(Some(REQUEST_TIMEOUT));
    let mut w = stream;
    let text = serde_json::to_string(reply).unwrap_or_else(|_| "{\"ok\":false}".into());
    let _ = writeln!(w, "{text}");
}

/// Reads one request line of at most [`MAX_REQUEST`] bytes within [`REQUEST_TIMEOUT`].
fn read_request(stream: &UnixStream) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let until = Instant::now() + REQUEST_TIMEOUT;
    let mut line = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(format!(
                "no request line within {} s",
                REQUEST_TIMEOUT.as_secs_f64()
            ));
        }
        let _ = stream.set_read_timeout(Some(left));
        let room = (MAX_REQUEST + 1 - line.len()).min(buf.len());
        let mut r = stream;
        match r.read(&mut buf[..room]) {
            Ok(0) => return Ok(line),
            Ok(n) => {
                if let Some(end) = buf[..n].iter().position(|&b| b == b'\n') {
                    line.extend_from_slice(&buf[..end]);
                    if line.len() > MAX_REQUEST {
                        break;
                    }
                    return Ok(line);
                }
                line.extend_from_slice(&buf[..n]);
                if line.len() > MAX_REQUEST {
                    break;
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Err(format!(
                    "no request line within {} s",
                    REQUEST_TIMEOUT.as_secs_f64()
                ));
            }
            Err(e) => return Err(format!("cannot read the request: {e}")),
        }
    }
    Err("request longer than 1 MiB".into())
}

fn serve(
    stream: UnixStream,
    status: &Mutex<Status>,
    stop: &AtomicBool,
    tx: &Sender<Pending>,
    validate: &Validate,
) {
    let _ = stream.set_nonblocking(false);
    let line = match read_request(&stream) {
        Ok(l) => l,
        Err(why) => {
            answer(&stream, &Reply::error(why));
            let _ = stream.shutdown(std::net::Shutdown::Both);
            return;
        }
    };
    let snapshot = || status.lock().map(|s| s.clone()).unwrap_or_default();
    let reply = match serde_json::from_slice::<Request>(&line) {
        Err(e) => Reply::error(format!(
            "not a control request ({e}); send one JSON line such as {{\"cmd\":\"status\"}}"
        )),
        Ok(Request::Status) => {
            let mut r = Reply::ok();
            let mut s = snapshot();
            s.trips = crate::limits::read(&crate::instance::dir_of(&s.instance));
            r.status = Some(s);
            r
        }
        Ok(Request::Stop) => {
            stop.store(true, Ordering::Relaxed);
            Reply::ok()
        }
        Ok(req) => match validate(&snapshot(), req) {
            Err(why) => Reply::error(why),
            Ok(req) => {
                let (rtx, rrx) = channel();
                if tx.send((req, rtx)).is_err() {
                    Reply::error("the run is ending")
                } else {
                    rrx.recv().unwrap_or_else(|_| {
                        Reply::error("the run ended before the request was done")
                    })
                }
            }
        },
    };
    answer(&stream, &reply);
}

/// Sends `request` to the running instance `instance` and waits for the reply.
pub fn request(instance: &str, request: &Request) -> Result<Reply> {
    let path = socket_of(instance);
    if !crate::instance::is_running(instance) {
        return Err(anyhow!(
            "no instance `{instance}` is running (see `hil list`)"
        ));
    }
    let stream = UnixStream::connect(&path).map_err(|e| {
        anyhow!(
            "cannot reach instance `{instance}` at {}: {e}",
            path.display()
        )
    })?;
    let mut w = &stream;
    writeln!(w, "{}", serde_json::to_string(request)?)?;
    let mut line = String::new();
    BufReader::new(&stream).read_line(&mut line)?;
    serde_json::from_str(&line)
        .map_err(|e| anyhow!("instance `{instance}` sent an unreadable reply: {e}"))
}
