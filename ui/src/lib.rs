//! `hil ui`: a live web dashboard of a running hil instance, served over HTTP by axum on
//! tokio in a process of its own (`hil ui`, or started by `hil run --ui`), so that no
//! process on the cycle path ever runs the HTTP stack.
//!
//! It attaches to the instance like `hil scope` does: as one more iceoryx2 subscriber of the
//! ports it shows and of the cycle reports ([`hil_runtime::probe::Watch`]), never notified
//! and never waited for, so a page open cannot change a lockstep trace or delay a cycle.
//! Status, swaps, changes and stop go through the instance's control socket with the same
//! checks as `hil status`, `hil swap`, `hil set` and `hil stop`. docs/ui.md has the API.

mod api;
mod page;
mod stream;

use anyhow::{Context, Result, anyhow};
use hil_runtime::kind::Registry;
use std::io::{Read, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How `hil ui` serves.
pub struct Options {
    /// The instance to attach to.
    pub instance: String,
    /// Where to listen (port 0: a free one).
    pub listen: SocketAddr,
    /// Serve plots and status only: every POST is refused (403), the page has no controls.
    pub read_only: bool,
    /// The node kinds of this binary, for the checks of swaps and changes.
    pub registry: fn() -> Registry,
    /// The folder whose `loads/` the page offers for swaps (and against which relative
    /// spec paths resolve): the current folder.
    pub root: PathBuf,
}

/// A session token: 32 hex digits from the kernel's random source.
pub fn token() -> Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("reading /dev/urandom for the session token")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// What every handler shares.
pub(crate) struct App {
    pub instance: String,
    pub token: String,
    pub read_only: bool,
    pub registry: fn() -> Registry,
    pub root: PathBuf,
    /// Set on SIGINT/SIGTERM: streams end and let go of the bus.
    pub quit: Arc<AtomicBool>,
    /// The threads of open streams (each holds a probe), joined before exit.
    pub streams: std::sync::Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// The last status the instance gave (shown as the summary after the run).
    pub last_status: std::sync::Mutex<Option<serde_json::Value>>,
}

/// Serves the dashboard of `o.instance` until SIGINT or SIGTERM. Prints the URL (with the
/// session token) on stdout once listening. Returns an error when it cannot listen.
pub fn serve(o: Options) -> Result<()> {
    let quit = hil_runtime::node_loop::stop_flag()?;
    let listener = std::net::TcpListener::bind(o.listen)
        .map_err(|e| anyhow!("cannot listen on {}: {e}", o.listen))?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let token = token()?;
    if !addr.ip().is_loopback() {
        eprintln!(
            "warning: listening on {addr}: anyone who can reach this address and has the token can drive the rig; keep the token secret or listen on 127.0.0.1"
        );
    }
    let shown = if addr.ip().is_unspecified() {
        SocketAddr::new(std::net::Ipv4Addr::LOCALHOST.into(), addr.port())
    } else {
        addr
    };
    let app = Arc::new(App {
        instance: o.instance,
        token: token.clone(),
        read_only: o.read_only,
        registry: o.registry,
        root: o.root,
        quit: quit.clone(),
        streams: std::sync::Mutex::new(Vec::new()),
        last_status: std::sync::Mutex::new(None),
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .thread_name("hil-ui")
        .build()?;
    let served = rt.block_on(async {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        println!("hil ui: http://{shown}/?token={token}");
        let _ = std::io::stdout().flush();
        let router = api::router(app.clone());
        let q = quit.clone();
        let server = axum::serve(listener, router).with_graceful_shutdown(async move {
            while !q.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        });
        // Open WebSockets are not waited for: their streams see `quit` and end by themselves.
        let q = quit.clone();
        tokio::select! {
            r = server => r.map_err(anyhow::Error::from),
            _ = async move {
                while !q.load(Ordering::Relaxed) {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                tokio::time::sleep(Duration::from_secs(3)).await;
            } => Ok(()),
        }
    });
    quit.store(true, Ordering::Relaxed);
    // Every probe is dropped before the process ends: the instance's iceoryx2 files stay
    // exactly as they were before the page attached.
    let threads = std::mem::take(&mut *app.streams.lock().expect("not poisoned"));
    for t in threads {
        let _ = t.join();
    }
    rt.shutdown_timeout(Duration::from_secs(1));
    served
}
