//! The HTTP API under the page: token and `Origin` checks, status, graph, swap, set, stop.

use crate::App;
use axum::Router;
use axum::body::Bytes;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use hil_runtime::control::{self, Reply, Request as Ctl, SetRequest};
use hil_runtime::graph::Graph;
use hil_runtime::kind::SwapWith;
use hil_runtime::swap::{Refused, prepare, running_graph, running_now};
use serde::Deserialize;
use serde_json::{Value, json};
use std::sync::Arc;

/// The routes, behind the token and `Origin` checks.
pub(crate) fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/api/status", get(status))
        .route("/api/graph", get(graph))
        .route("/api/swap", post(swap))
        .route("/api/set", post(set))
        .route("/api/stop", post(stop))
        .route("/api/stream", get(crate::stream::stream))
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

/// A reply of one sentence with `code`, as JSON `{"ok": false, "error": ...}`.
pub(crate) fn refuse(code: StatusCode, why: impl Into<String>) -> Response {
    (code, axum::Json(json!({"ok": false, "error": why.into()}))).into_response()
}

/// Equal without an early exit (the token is compared in constant time).
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// The value of `key` in the query string of `query`.
pub(crate) fn query_param<'a>(query: Option<&'a str>, key: &str) -> Option<&'a str> {
    query?
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == key)
        .map(|(_, v)| v)
}

/// Every request needs the session token (`?token=` or `Authorization: Bearer`), else 401;
/// POSTs and the WebSocket need an `Origin` equal to the origin served, else 403; POSTs of
/// a `--read-only` dashboard are 403.
async fn guard(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let headers = req.headers();
    let bearer = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    let given = bearer.or_else(|| query_param(req.uri().query(), "token"));
    if !given.is_some_and(|t| same(t.as_bytes(), app.token.as_bytes())) {
        return refuse(
            StatusCode::UNAUTHORIZED,
            "a session token is required: open the URL `hil ui` printed (…/?token=…) or send `Authorization: Bearer TOKEN`",
        );
    }
    let post = req.method() == Method::POST;
    let ws = req.uri().path() == "/api/stream";
    if (post || ws) && !origin_ok(headers) {
        return refuse(
            StatusCode::FORBIDDEN,
            "the request's Origin is not the origin this dashboard is served from",
        );
    }
    if post && app.read_only {
        return refuse(
            StatusCode::FORBIDDEN,
            "this dashboard is read-only (hil ui --read-only): it changes nothing",
        );
    }
    next.run(req).await
}

/// Whether `Origin` is the origin served: `http://` and the `Host` the request was sent to.
fn origin_ok(headers: &HeaderMap) -> bool {
    let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
    let origin = headers.get(header::ORIGIN).and_then(|v| v.to_str().ok());
    match (host, origin) {
        (Some(h), Some(o)) => o == format!("http://{h}"),
        _ => false,
    }
}

async fn index(State(app): State<Arc<App>>) -> Html<String> {
    Html(crate::page::html(&app.token, app.read_only, &app.instance))
}

/// Runs blocking work (the control socket, files) off the async workers.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    tokio::task::spawn_blocking(f).await.expect("no panic")
}

/// The reply of the control socket as the HTTP reply: `ok` → 200, refused → 409.
fn reply(r: anyhow::Result<Reply>) -> Response {
    match r {
        Ok(r) => {
            let code = if r.ok {
                StatusCode::OK
            } else {
                StatusCode::CONFLICT
            };
            (code, axum::Json(r)).into_response()
        }
        Err(e) => refuse(StatusCode::SERVICE_UNAVAILABLE, format!("{e:#}")),
    }
}

/// `GET /api/status`: the JSON of `hil status --json`; 503 with the last status seen when
/// the instance is not running (`{"ok": false, "error", "ended": true, "last"}`).
async fn status(State(app): State<Arc<App>>) -> Response {
    let inst = app.instance.clone();
    let r = blocking(move || control::request(&inst, &Ctl::Status)).await;
    let last = || app.last_status.lock().expect("not poisoned").clone();
    match r {
        Ok(Reply {
            status: Some(s), ..
        }) => {
            let v = serde_json::to_value(&s).expect("status serialises");
            *app.last_status.lock().expect("not poisoned") = Some(v.clone());
            axum::Json(v).into_response()
        }
        Ok(r) => (
            StatusCode::SERVICE_UNAVAILABLE,
            axum::Json(json!({"ok": false, "error": r.error, "ended": false, "last": last()})),
        )
            .into_response(),
        Err(e) => (
            StatusCode::SERVICE_UNAVAILABLE,
            axum::Json(
                json!({"ok": false, "error": format!("{e:#}"), "ended": true, "last": last()}),
            ),
        )
            .into_response(),
    }
}

/// The graph as the page draws it: nodes, ports, signals with units, connections, the
/// record section's column names and the load files offered for swaps.
pub(crate) fn graph_json(g: &Graph, loads: Vec<String>) -> Value {
    let mut connections = Vec::new();
    let nodes: Vec<Value> = g
        .nodes
        .iter()
        .map(|n| {
            let inputs: Vec<Value> = n
                .inputs
                .iter()
                .map(|i| {
                    let source = i.source.as_ref().map(|s| {
                        let from = g.nodes.get(s.node).map_or("?", |p| p.name.as_str());
                        connections.push(json!({
                            "from": format!("{from}.{}", s.port),
                            "to": format!("{}.{}", n.name, i.name),
                            "delay": s.delay,
                        }));
                        json!({"node": from, "port": s.port, "delay": s.delay})
                    });
                    json!({"name": i.name, "signals": i.signals, "source": source})
                })
                .collect();
            let outputs: Vec<Value> = n
                .outputs
                .iter()
                .map(|o| {
                    let signals: Vec<Value> = o
                        .signals
                        .iter()
                        .enumerate()
                        .map(|(k, s)| {
                            json!({"name": s, "unit": o.units.get(k).cloned().unwrap_or_default()})
                        })
                        .collect();
                    json!({"name": o.name, "signals": signals})
                })
                .collect();
            json!({
                "name": n.name,
                "index": n.index,
                "kind": n.kind,
                "role": n.role,
                "inputs": inputs,
                "outputs": outputs,
            })
        })
        .collect();
    json!({
        "file": g.file,
        "mode": g.spec.mode,
        "rate_hz": g.spec.rate_hz,
        "nodes": nodes,
        "connections": connections,
        "columns": g.spec.record.columns,
        "loads": loads,
    })
}

/// The `.ron` files under `root/loads/`, as `loads/NAME.ron`.
fn loads(root: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(root.join("loads"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            name.ends_with(".ron").then(|| format!("loads/{name}"))
        })
        .collect();
    v.sort();
    v
}

/// `GET /api/graph`.
async fn graph(State(app): State<Arc<App>>) -> Response {
    let (inst, root) = (app.instance.clone(), app.root.clone());
    blocking(move || match running_graph(&inst) {
        Ok(g) => axum::Json(graph_json(&g, loads(&root))).into_response(),
        Err(Refused::Input(m) | Refused::Run(m)) => refuse(StatusCode::SERVICE_UNAVAILABLE, m),
    })
    .await
}

/// The body as JSON of `T`, or a 400 of one sentence.
fn body<T: for<'de> Deserialize<'de>>(b: &Bytes, example: &str) -> Result<T, Response> {
    serde_json::from_slice(b).map_err(|e| {
        refuse(
            StatusCode::BAD_REQUEST,
            format!("the body is not valid JSON of this request ({e}); send e.g. {example}"),
        )
    })
}

/// The graph running now and its status, or a 503.
fn now(inst: &str) -> Result<Graph, Response> {
    let unavailable = |m: String| refuse(StatusCode::SERVICE_UNAVAILABLE, m);
    let r = control::request(inst, &Ctl::Status).map_err(|e| unavailable(format!("{e:#}")))?;
    let s = r
        .status
        .ok_or_else(|| unavailable(r.error.unwrap_or_else(|| "no status in the reply".into())))?;
    running_now(inst, &s).map_err(|e| match e {
        Refused::Input(m) | Refused::Run(m) => unavailable(m),
    })
}

/// `POST /api/swap` body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SwapBody {
    node: String,
    #[serde(default)]
    spec: Option<std::path::PathBuf>,
    #[serde(default)]
    law: Option<String>,
    #[serde(default)]
    exec: Option<Vec<String>>,
    #[serde(default = "warmup")]
    warmup: u64,
    #[serde(default)]
    blend: u32,
}

fn warmup() -> u64 {
    50
}

/// `POST /api/swap`: the checks of `hil swap`, then the control plane's swap; its reply.
async fn swap(State(app): State<Arc<App>>, b: Bytes) -> Response {
    let a: SwapBody = match body(&b, r#"{"node": "emulator", "spec": "loads/fan.ron"}"#) {
        Ok(a) => a,
        Err(r) => return r,
    };
    blocking(move || {
        let graph = match now(&app.instance) {
            Ok(g) => g,
            Err(r) => return r,
        };
        let spec = a
            .spec
            .map(|s| if s.is_relative() { app.root.join(s) } else { s });
        let with = SwapWith {
            spec,
            law: a.law,
            exec: a.exec,
        };
        match prepare(&(app.registry)(), &graph, &a.node, with, a.warmup, a.blend) {
            Ok(req) => reply(control::request(&app.instance, &Ctl::Swap(req))),
            Err(Refused::Input(m)) => refuse(StatusCode::BAD_REQUEST, m),
            Err(Refused::Run(m)) => refuse(StatusCode::CONFLICT, m),
        }
    })
    .await
}

/// `POST /api/set` body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SetBody {
    node: String,
    param: String,
    value: f64,
}

/// `POST /api/set`: the checks of `hil set`, then the control plane's change; its reply.
async fn set(State(app): State<Arc<App>>, b: Bytes) -> Response {
    let a: SetBody = match body(&b, r#"{"node": "emulator", "param": "j", "value": 4.5e-6}"#) {
        Ok(a) => a,
        Err(r) => return r,
    };
    blocking(move || {
        let graph = match now(&app.instance) {
            Ok(g) => g,
            Err(r) => return r,
        };
        let Some(info) = graph.node(&a.node).cloned() else {
            let names: Vec<_> = graph
                .nodes
                .iter()
                .map(|n| format!("`{}`", n.name))
                .collect();
            return refuse(
                StatusCode::BAD_REQUEST,
                format!(
                    "the running graph has no node `{}`; its nodes are {}",
                    a.node,
                    names.join(", ")
                ),
            );
        };
        let registry = (app.registry)();
        let index = match hil_runtime::kind::check_set(&registry, &graph, &info, &a.param, a.value)
        {
            Ok(i) => i,
            Err(m) => return refuse(StatusCode::BAD_REQUEST, m),
        };
        let req = SetRequest {
            node: a.node,
            param: index,
            value: a.value,
        };
        reply(control::request(&app.instance, &Ctl::Set(req)))
    })
    .await
}

/// `POST /api/stop`: ends the run as planned; the control plane's reply.
async fn stop(State(app): State<Arc<App>>) -> Response {
    let inst = app.instance.clone();
    reply(blocking(move || control::request(&inst, &Ctl::Stop)).await)
}
