//! `GET /api/stream?signals=a,b,...`: a WebSocket of JSON frames of signal values by cycle.
//!
//! One thread per open stream holds a probe of the running instance ([`Probe::watch`]) and
//! batches the cycles it gets every [`BATCH`] into one frame. Frames wait in a queue of at
//! most [`QUEUE`] for the socket; when the client falls behind the oldest is dropped and the
//! next frame sent carries `gap` (the cycles dropped): memory stays bounded, the run is
//! never touched.

use crate::App;
use crate::api::{query_param, refuse};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{RawQuery, State};
use axum::http::StatusCode;
use axum::response::Response;
use hil_runtime::graph::Graph;
use hil_runtime::probe::{CycleRow, Signals};
use hil_runtime::swap::{Refused, running_graph};
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Cycles of server time one frame gathers.
const BATCH: Duration = Duration::from_millis(30);
/// Most frames waiting for a slow client; then the oldest is dropped (a gap).
const QUEUE: usize = 16;
/// Most signals one stream carries.
const MAX_SIGNALS: usize = 32;
/// Cycles a late frame is waited for (as `hil scope`).
const LAG: u64 = 20;
/// How often the subscriptions are read (their buffers hold 512 cycles).
const POLL: Duration = Duration::from_millis(5);

/// Frames waiting for the socket, bounded.
struct Outbox {
    queue: Mutex<(VecDeque<(Value, u64)>, u64)>,
    notify: tokio::sync::Notify,
}

impl Outbox {
    /// Queues `frame` of `cycles` cycles, dropping the oldest when full.
    fn push(&self, frame: Value, cycles: u64) {
        let mut q = self.queue.lock().expect("not poisoned");
        if q.0.len() >= QUEUE
            && let Some((_, n)) = q.0.pop_front()
        {
            q.1 += n;
        }
        q.0.push_back((frame, cycles));
        drop(q);
        self.notify.notify_one();
    }

    /// The oldest frame, marked with the cycles dropped before it.
    fn pop(&self) -> Option<Value> {
        let mut q = self.queue.lock().expect("not poisoned");
        let (mut v, _) = q.0.pop_front()?;
        if q.1 > 0 {
            v["gap"] = json!(q.1);
            q.1 = 0;
        }
        Some(v)
    }
}

/// The handler: checks the signals (400 for an unknown one), then upgrades.
pub(crate) async fn stream(
    State(app): State<Arc<App>>,
    RawQuery(query): RawQuery,
    ws: WebSocketUpgrade,
) -> Response {
    let names: Vec<String> = query_param(query.as_deref(), "signals")
        .unwrap_or("")
        .split(',')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    if names.is_empty() || names.len() > MAX_SIGNALS {
        return refuse(
            StatusCode::BAD_REQUEST,
            format!("name 1 to {MAX_SIGNALS} signals: /api/stream?signals=node.port.signal,..."),
        );
    }
    let inst = app.instance.clone();
    let g = tokio::task::spawn_blocking(move || running_graph(&inst))
        .await
        .expect("no panic");
    let graph = match g {
        Ok(g) => g,
        Err(Refused::Input(m) | Refused::Run(m)) => {
            return refuse(StatusCode::SERVICE_UNAVAILABLE, m);
        }
    };
    let signals = match Signals::resolve(&graph, &names) {
        Ok(s) => s,
        Err(name) => {
            return refuse(
                StatusCode::BAD_REQUEST,
                format!(
                    "unknown signal `{name}`: give `node.port.signal` of an output of the running graph (see /api/graph) or a column of its record section"
                ),
            );
        }
    };
    let outbox = Arc::new(Outbox {
        queue: Mutex::new((VecDeque::new(), 0)),
        notify: tokio::sync::Notify::new(),
    });
    let closed = Arc::new(AtomicBool::new(false));
    let thread = {
        let (app, outbox, closed) = (app.clone(), outbox.clone(), closed.clone());
        std::thread::Builder::new()
            .name("ui-stream".into())
            .spawn(move || {
                let p = Pump {
                    app: &app,
                    graph: &graph,
                    names: &names,
                    signals: &signals,
                    outbox: &outbox,
                    closed: &closed,
                };
                if let Err(e) = p.run() {
                    outbox.push(json!({"error": format!("{e:#}")}), 0);
                }
            })
    };
    match thread {
        Ok(t) => {
            let mut threads = app.streams.lock().expect("not poisoned");
            threads.retain(|t| !t.is_finished());
            threads.push(t);
        }
        Err(e) => return refuse(StatusCode::SERVICE_UNAVAILABLE, e.to_string()),
    }
    ws.on_upgrade(move |socket| send(socket, app, outbox, closed))
}

/// Sends the frames to the socket until it closes, the run ends or the server quits.
async fn send(mut socket: WebSocket, app: Arc<App>, outbox: Arc<Outbox>, closed: Arc<AtomicBool>) {
    'outer: loop {
        tokio::select! {
            _ = outbox.notify.notified() => {
                while let Some(v) = outbox.pop() {
                    let last = v.get("ended").is_some() || v.get("error").is_some();
                    if socket.send(Message::Text(v.to_string().into())).await.is_err() || last {
                        break 'outer;
                    }
                }
            }
            m = socket.recv() => {
                if matches!(m, None | Some(Err(_)) | Some(Ok(Message::Close(_)))) {
                    break;
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(200)) => {
                if app.quit.load(Ordering::Relaxed) {
                    break;
                }
            }
        }
    }
    closed.store(true, Ordering::Relaxed);
    let _ = socket.send(Message::Close(None)).await;
}

/// The probe side of one stream.
struct Pump<'a> {
    app: &'a App,
    graph: &'a Graph,
    names: &'a [String],
    signals: &'a Signals,
    outbox: &'a Outbox,
    closed: &'a AtomicBool,
}

/// Cycles gathered for the next frame.
#[derive(Default)]
struct Batch {
    cycle0: Option<u64>,
    t0: f64,
    values: Vec<Vec<Option<f64>>>,
    interval_us: Vec<f64>,
    events: Vec<Value>,
    lost: u64,
    n: u64,
}

impl Pump<'_> {
    fn run(&self) -> anyhow::Result<()> {
        let (probe, mut watch) = self.signals.watch(&self.app.instance, self.graph, LAG)?;
        let dt = 1.0 / self.graph.spec.rate_hz;
        let mut batch = Batch::default();
        let mut last_stamp: Option<(u64, u64)> = None;
        let mut sent = Instant::now();
        let mut checked = Instant::now();
        let mut take = |b: &mut Batch, r: &CycleRow| {
            let k = r.report.cycle;
            if b.cycle0.is_none() {
                b.cycle0 = Some(k);
                b.t0 = r.report.t_ns as f64 * 1e-9;
                b.values = vec![Vec::new(); self.signals.chosen.len()];
            }
            let mut lost = false;
            for (i, v) in b.values.iter_mut().enumerate() {
                let x = Some(self.signals.value(i, r)).filter(|x| x.is_finite());
                lost |= x.is_none();
                v.push(x);
            }
            b.lost += lost as u64;
            if let Some(f) = r.frames[0] {
                if let Some((pk, ps)) = last_stamp
                    && pk + 1 == k
                    && f.stamp_ns >= ps
                {
                    b.interval_us.push((f.stamp_ns - ps) as f64 * 1e-3);
                }
                last_stamp = Some((k, f.stamp_ns));
            }
            if r.report.miss_mask != 0 || r.report.fallback != 0 {
                b.events.push(json!({
                    "cycle": k,
                    "miss_mask": r.report.miss_mask,
                    "fallback": r.report.fallback,
                }));
            }
            b.n += 1;
        };
        let ended = loop {
            if self.app.quit.load(Ordering::Relaxed) || self.closed.load(Ordering::Relaxed) {
                break false;
            }
            watch.poll(|r| take(&mut batch, r))?;
            let mut ended = false;
            if checked.elapsed() > Duration::from_millis(200) {
                checked = Instant::now();
                if !hil_runtime::instance::is_running(&self.app.instance) {
                    watch.flush(|r| take(&mut batch, r))?;
                    ended = true;
                }
            }
            if batch.n > 0 && (ended || sent.elapsed() >= BATCH) {
                self.emit(std::mem::take(&mut batch), dt);
                sent = Instant::now();
            }
            if ended {
                break true;
            }
            std::thread::sleep(POLL);
        };
        drop(watch);
        drop(probe);
        if ended {
            self.outbox.push(json!({"ended": true}), 0);
        }
        Ok(())
    }

    fn emit(&self, b: Batch, dt: f64) {
        let frame = json!({
            "cycle0": b.cycle0,
            "t0": b.t0,
            "dt": dt,
            "signals": self.names,
            "values": b.values,
            "interval_us": b.interval_us,
            "events": b.events,
            "lost": b.lost,
        });
        self.outbox.push(frame, b.n);
    }
}
