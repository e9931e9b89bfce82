//! `hil ui` against real runs: the API needs the token (401) and the served `Origin` (403),
//! refuses bad input (400) changing nothing, a swap through it switches at its K (seen in
//! the trace), a read-only dashboard refuses every POST; a page's stream open leaves a
//! lockstep trace byte-identical; and headless Chromium drives the page (plots advance,
//! every node drawn, a swap clicked, a refused change shown, a screenshot for the docs).

mod common;
use common::*;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A running `hil ui`: its process, `host:port` and token.
struct Ui {
    child: std::process::Child,
    host: String,
    token: String,
}

impl Ui {
    /// Starts `hil ui --instance INST --listen 127.0.0.1:0 EXTRA...` and reads its URL.
    fn start(inst: &str, extra: &[&str]) -> Ui {
        let mut args: Vec<String> = ["ui", "--instance", inst, "--listen", "127.0.0.1:0"]
            .map(String::from)
            .to_vec();
        args.extend(extra.iter().map(|s| s.to_string()));
        let mut child = spawn(&args);
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        out.read_line(&mut line).unwrap();
        let url = line
            .trim()
            .strip_prefix("hil ui: http://")
            .unwrap_or_else(|| panic!("hil ui printed {line:?}"))
            .to_string();
        let (host, token) = url.split_once("/?token=").unwrap();
        assert_eq!(token.len(), 32, "a token of 32 hex digits: {token}");
        assert!(token.chars().all(|c| c.is_ascii_hexdigit()));
        Ui {
            child,
            host: host.to_string(),
            token: token.to_string(),
        }
    }

    fn origin(&self) -> String {
        format!("http://{}", self.host)
    }

    fn url(&self, query: &str) -> String {
        format!("http://{}/?token={}{query}", self.host, self.token)
    }

    /// A request with the token (as a Bearer header) and the served Origin.
    fn call(&self, method: &str, path: &str, body: &str) -> (u16, serde_json::Value) {
        let auth = format!("Bearer {}", self.token);
        let origin = self.origin();
        let (code, text) = http(
            &self.host,
            method,
            path,
            &[("Authorization", &auth), ("Origin", &origin)],
            body,
        );
        let v = serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text));
        (code, v)
    }

    /// SIGTERM, then its exit status is 0.
    fn stop(mut self) {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let st = self.child.wait().unwrap();
        assert!(st.success(), "hil ui ended with {st}");
    }
}

/// One HTTP/1.1 request over a fresh connection: the status code and the body.
fn http(
    host: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> (u16, String) {
    let mut s = TcpStream::connect(host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes()).unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP reply: {text:?}"));
    let body = text.split_once("\r\n\r\n").map_or("", |b| b.1).to_string();
    (code, body)
}

/// Opens `/api/stream?signals=...` as a WebSocket (hand-written handshake): the status code
/// and, on 101, the socket.
fn websocket(ui: &Ui, signals: &str, origin: &str) -> (u16, Option<TcpStream>) {
    let mut s = TcpStream::connect(&ui.host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let req = format!(
        "GET /api/stream?token={}&signals={signals} HTTP/1.1\r\nHost: {}\r\nOrigin: {origin}\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n",
        ui.token, ui.host
    );
    s.write_all(req.as_bytes()).unwrap();
    let mut head = Vec::new();
    let mut b = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        if s.read(&mut b).unwrap() == 0 {
            break;
        }
        head.push(b[0]);
    }
    let head = String::from_utf8_lossy(&head);
    let code: u16 = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (code, (code == 101).then_some(s))
}

/// The next text frame of a WebSocket (server frames are not masked), `None` when closed.
fn ws_text(s: &mut TcpStream) -> Option<String> {
    loop {
        let mut h = [0u8; 2];
        s.read_exact(&mut h).ok()?;
        let op = h[0] & 0x0f;
        let mut len = (h[1] & 0x7f) as u64;
        if len == 126 {
            let mut l = [0u8; 2];
            s.read_exact(&mut l).ok()?;
            len = u16::from_be_bytes(l) as u64;
        } else if len == 127 {
            let mut l = [0u8; 8];
            s.read_exact(&mut l).ok()?;
            len = u64::from_be_bytes(l);
        }
        let mut payload = vec![0u8; len as usize];
        s.read_exact(&mut payload).ok()?;
        match op {
            1 => return Some(String::from_utf8(payload).unwrap()),
            8 => return None,
            _ => continue,
        }
    }
}

/// `hil get NODE.PARAM --json` of a running instance: the value.
fn get(inst: &str, target: &str) -> f64 {
    let o = run(&["get", target, "--instance", inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    v[0]["value"].as_f64().unwrap()
}

#[test]
fn the_api_needs_token_and_origin_refuses_bad_input_and_swaps_at_k() {
    let dir = scratch("ui-api");
    let inst = instance("ui-api");
    let trace = dir.join("run.csv");
    let run_child = spawn_endless(&inst, &trace);
    let ui = Ui::start(&inst, &[]);
    wait_running(&inst);

    // The token on every request.
    let (code, _) = http(&ui.host, "GET", "/api/status", &[], "");
    assert_eq!(code, 401, "no token");
    let (code, _) = http(&ui.host, "GET", "/", &[], "");
    assert_eq!(code, 401, "no token for the page either");
    let wrong = format!("/api/status?token={}", "0".repeat(32));
    assert_eq!(
        http(&ui.host, "GET", &wrong, &[], "").0,
        401,
        "a wrong token"
    );
    let (code, page) = http(&ui.host, "GET", &format!("/?token={}", ui.token), &[], "");
    assert_eq!(code, 200);
    assert!(page.contains("uPlot") && page.contains("readOnly: false"));
    let (code, s) = ui.call("GET", "/api/status", "");
    assert_eq!(code, 200);
    assert_eq!(s["instance"], inst.as_str());
    assert_eq!(s["mode"], "lockstep");
    let (code, g) = ui.call("GET", "/api/graph", "");
    assert_eq!(code, 200);
    let names: Vec<&str> = g["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["drive", "emulator", "recorder", "rig"]);
    assert!(
        g["loads"]
            .as_array()
            .unwrap()
            .contains(&"loads/parker_rotor.ron".into())
    );

    // Origin on POSTs and on the WebSocket.
    let auth = format!("Bearer {}", ui.token);
    for origin in [Some("http://evil.example"), None] {
        let mut h = vec![("Authorization", auth.as_str())];
        if let Some(o) = origin {
            h.push(("Origin", o));
        }
        let (code, _) = http(&ui.host, "POST", "/api/stop", &h, "");
        assert_eq!(code, 403, "stop with Origin {origin:?}");
    }
    assert_eq!(websocket(&ui, "Vdmf", "http://evil.example").0, 403);
    assert!(hil_runtime::instance::is_running(&inst), "nothing stopped");

    // Bad input: 400 with one sentence, nothing changed.
    let j = get(&inst, "emulator.j");
    let (code, r) = ui.call(
        "POST",
        "/api/set",
        r#"{"node":"emulator","param":"j","value":-1}"#,
    );
    assert_eq!(code, 400, "{r}");
    assert!(
        r["error"].as_str().unwrap().contains("not a valid value"),
        "{r}"
    );
    let (code, r) = ui.call(
        "POST",
        "/api/set",
        r#"{"node":"emulator","param":"j","value":"#,
    );
    assert_eq!(code, 400, "malformed JSON: {r}");
    let (code, r) = ui.call(
        "POST",
        "/api/set",
        r#"{"node":"nobody","param":"j","value":1}"#,
    );
    assert_eq!(code, 400, "{r}");
    let (code, r) = ui.call(
        "POST",
        "/api/swap",
        r#"{"node":"emulator","spec":"loads/none.ron"}"#,
    );
    assert_eq!(code, 400, "{r}");
    assert_eq!(websocket(&ui, "rig.sensors.nothing", &ui.origin()).0, 400);
    assert_eq!(get(&inst, "emulator.j"), j, "hil get unchanged");
    assert_eq!(node(&status(&inst), "emulator")["generation"], 1);

    // A valid change and a stream open.
    let (code, r) = ui.call(
        "POST",
        "/api/set",
        r#"{"node":"drive","param":"gain","value":1.0}"#,
    );
    assert_eq!(code, 200, "{r}");
    assert!(r["set"]["cycle"].as_u64().is_some(), "{r}");
    let (code, ws) = websocket(&ui, "Vdmf,emulator.cmd.i", &ui.origin());
    assert_eq!(code, 101);
    let mut ws = ws.unwrap();
    let f: serde_json::Value = serde_json::from_str(&ws_text(&mut ws).unwrap()).unwrap();
    assert_eq!(f["signals"], serde_json::json!(["Vdmf", "emulator.cmd.i"]));
    assert_eq!(f["values"].as_array().unwrap().len(), 2);
    drop(ws);

    // A swap through the API switches at its K.
    let (code, r) = ui.call(
        "POST",
        "/api/swap",
        r#"{"node":"emulator","spec":"loads/parker_rotor.ron","warmup":20}"#,
    );
    assert_eq!(code, 200, "{r}");
    assert_eq!(r["ok"], true);
    assert_eq!(r["swap"]["generation"], 2);
    let k = r["swap"]["cycle"].as_u64().unwrap();
    assert_eq!(node(&status(&inst), "emulator")["generation"], 2);
    wait_cycles(&inst, k + 200);

    // A read-only dashboard refuses every POST and serves no controls.
    let ro = Ui::start(&inst, &["--read-only"]);
    let (code, _) = ro.call("POST", "/api/stop", "");
    assert_eq!(code, 403);
    let (code, page) = http(&ro.host, "GET", &format!("/?token={}", ro.token), &[], "");
    assert_eq!(code, 200);
    assert!(page.contains("readOnly: true"));
    assert_eq!(ro.call("GET", "/api/status", "").0, 200);
    ro.stop();

    // Stop through the API; afterwards the last status seen is served as the summary.
    let (code, before) = ui.call("GET", "/api/status", "");
    assert_eq!(code, 200);
    let (code, r) = ui.call("POST", "/api/stop", "");
    assert_eq!(code, 200, "{r}");
    let o = run_child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let (code, r) = ui.call("GET", "/api/status", "");
    assert_eq!(code, 503);
    assert_eq!(r["ended"], true);
    assert!(
        r["last"]["cycle"].as_u64().unwrap() >= before["cycle"].as_u64().unwrap(),
        "{r}"
    );
    assert!(r["last"]["cycle"].as_u64().unwrap() > k, "{r}");
    ui.stop();
    assert_clean(&inst);

    let t = Trace::read(&trace);
    let (kc, gc) = (t.col("cycle"), t.col("gen.emulator"));
    let mut seen = 0;
    for row in &t.rows {
        let c: u64 = row[kc].parse().unwrap();
        let want = if c < k { "1" } else { "2" };
        assert_eq!(row[gc], want, "cycle {c}: gen.emulator (switch at {k})");
        seen += (c >= k) as usize;
    }
    assert!(seen >= 200, "{seen} rows after the switch");
}

#[test]
fn a_page_streaming_leaves_the_lockstep_trace_byte_identical() {
    let dir = scratch("ui-det");
    let inst = instance("ui-det");
    let watched = dir.join("watched.csv");
    let run_child = spawn_endless(&inst, &watched);
    let ui = Ui::start(&inst, &[]);
    wait_running(&inst);

    // A stream of 8 signals read all along, as the page does, and the status polled.
    let signals = "Vdmf,t1,pdm,td,rig.sensors.omega2,rig.sensors.count1,emulator.cmd.i,drive.out.u";
    let (code, ws) = websocket(&ui, signals, &ui.origin());
    assert_eq!(code, 101);
    let mut ws = ws.unwrap();
    let quit = Arc::new(AtomicBool::new(false));
    let last = Arc::new(AtomicU64::new(0));
    let reader = {
        let (quit, last) = (quit.clone(), last.clone());
        std::thread::spawn(move || {
            let mut next: Option<u64> = None;
            let mut frames = 0;
            while !quit.load(Ordering::Relaxed) {
                let Some(text) = ws_text(&mut ws) else { break };
                let f: serde_json::Value = serde_json::from_str(&text).unwrap();
                if f.get("ended").is_some() {
                    break;
                }
                let c0 = f["cycle0"].as_u64().unwrap();
                let n = f["values"][0].as_array().unwrap().len() as u64;
                assert_eq!(f["values"].as_array().unwrap().len(), 8);
                if let Some(want) = next {
                    // Consecutive unless the reader fell behind (then marked).
                    assert!(
                        c0 == want || (f["gap"].as_u64().is_some() && c0 > want),
                        "frame at {c0}, wanted {want}: {f}"
                    );
                }
                next = Some(c0 + n);
                last.store(c0 + n - 1, Ordering::Relaxed);
                frames += 1;
            }
            frames
        })
    };
    let until = Instant::now() + Duration::from_secs(120);
    while last.load(Ordering::Relaxed) < 3000 {
        assert!(
            Instant::now() < until,
            "the stream did not reach cycle 3000"
        );
        assert_eq!(ui.call("GET", "/api/status", "").0, 200);
        std::thread::sleep(Duration::from_millis(250));
    }
    let o = stop(&inst, run_child);
    assert!(o.status.success(), "{}", stderr(&o));
    quit.store(true, Ordering::Relaxed);
    let frames = reader.join().unwrap();
    assert!(frames > 10, "{frames} frames");
    ui.stop();
    assert_clean(&inst);

    // The same cycles without a page.
    let n = Trace::read(&watched).rows.len();
    let inst = instance("ui-det");
    let alone = dir.join("alone.csv");
    let o = run_owned(&quickstart(
        "lockstep",
        "cycles",
        &n.to_string(),
        &inst,
        &alone,
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let (a, b) = (
        std::fs::read(&alone).unwrap(),
        std::fs::read(&watched).unwrap(),
    );
    assert_eq!(a.len(), b.len(), "trace lengths with and without the page");
    assert!(a == b, "the page changed the lockstep trace");
}

/// Chromium and chromedriver, or `None` (the test skips; under `CI=true` it fails).
fn browser() -> Option<(String, String)> {
    let find = |names: &[&str]| {
        names.iter().find_map(|n| {
            std::env::var_os("PATH").and_then(|p| {
                std::env::split_paths(&p)
                    .map(|d| d.join(n))
                    .find(|f| f.is_file())
                    .map(|f| f.to_string_lossy().into_owned())
            })
        })
    };
    let found = find(&["chromium", "chromium-browser"]).zip(find(&["chromedriver"]));
    if found.is_none() {
        let msg = "chromium and chromedriver are needed for the browser test (apt-get install chromium chromium-driver)";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        eprintln!("skipped: {msg}");
    }
    found
}

/// A free TCP port on loopback.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// chromedriver on a free port, and a WebDriver session of headless Chromium.
struct Browser {
    driver: std::process::Child,
    profile: Scratch,
    port: u16,
    chromium: String,
}

impl Browser {
    fn start(chromium: String, chromedriver: &str) -> Browser {
        let port = free_port();
        let driver = std::process::Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        track(&driver);
        let until = Instant::now() + Duration::from_secs(30);
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < until, "chromedriver did not listen");
            std::thread::sleep(Duration::from_millis(50));
        }
        Browser {
            driver,
            profile: scratch("chromium"),
            port,
            chromium,
        }
    }

    async fn session(&self) -> fantoccini::Client {
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            serde_json::json!({
                "binary": self.chromium,
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    format!("--user-data-dir={}", self.profile.display()),
                ],
            }),
        );
        let connector = hyper_util::client::legacy::connect::HttpConnector::new();
        fantoccini::ClientBuilder::new(connector)
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{}", self.port))
            .await
            .expect("a WebDriver session")
    }

    fn stop(mut self) {
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// Polls `f` every 100 ms until it gives `Some`, at most `secs` seconds.
async fn until<T, F: std::future::Future<Output = Option<T>>>(
    what: &str,
    secs: u64,
    mut f: impl FnMut() -> F,
) -> T {
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn js_f64(c: &fantoccini::Client, expr: &str) -> f64 {
    c.execute(&format!("return {expr};"), vec![])
        .await
        .unwrap()
        .as_f64()
        .unwrap_or(f64::NAN)
}

async fn text_of(c: &fantoccini::Client, css: &str) -> String {
    match c.find(fantoccini::Locator::Css(css)).await {
        Ok(e) => e.text().await.unwrap_or_default(),
        Err(_) => String::new(),
    }
}

#[test]
fn headless_chromium_drives_the_page() {
    let Some((chromium, chromedriver)) = browser() else {
        return;
    };
    let dir = scratch("ui-browser");
    let inst = instance("ui-browser");
    let trace = dir.join("run.csv");
    let shots = dir.to_path_buf();
    let run_child = spawn_endless(&inst, &trace);
    let ui = Ui::start(&inst, &[]);
    let s = wait_running(&inst);
    let nodes: Vec<String> = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap().to_string())
        .collect();
    let b = Browser::start(chromium, &chromedriver);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let url = ui.url("");
    let inst2 = inst.clone();
    let mut j = 0.0;
    rt.block_on(async {
        let c = b.session().await;
        c.set_window_size(1500, 1000).await.unwrap();
        c.goto(&url).await.unwrap();
        // The plots' data advance.
        let first = until("cycles on the page", 60, || async {
            let v = js_f64(&c, "window.hilStats.lastCycle").await;
            (v > 0.0).then_some(v)
        })
        .await;
        until("more cycles on the page", 60, || async {
            (js_f64(&c, "window.hilStats.lastCycle").await > first).then_some(())
        })
        .await;
        // Every node drawn, with its state.
        for n in &nodes {
            let t = until(&format!("node {n} drawn"), 30, || async {
                let t = text_of(&c, &format!("#node-{n}")).await;
                t.contains("gen").then_some(t)
            })
            .await;
            assert!(t.contains(n.as_str()) && t.contains("active"), "{n}: {t}");
        }
        // A swap clicked: the new generation in `hil status`.
        until("the spec typed", 30, || async {
            let e = c.find(fantoccini::Locator::Css("#swappath")).await.ok()?;
            e.clear().await.ok()?;
            e.send_keys("loads/parker_rotor.ron").await.ok()
        })
        .await;
        until("swap clicked", 30, || async {
            let e = c.find(fantoccini::Locator::Css("#swapbtn")).await.ok()?;
            e.click().await.ok()
        })
        .await;
        let r = until("the swap's reply", 90, || async {
            let t = text_of(&c, "#swapreply").await;
            (t.starts_with("ok:") || t.starts_with("refused")).then_some(t)
        })
        .await;
        assert!(
            r.starts_with("ok: emulator generation 2 active from cycle"),
            "{r}"
        );
        assert_eq!(node(&status(&inst2), "emulator")["generation"], 2);
        j = get(&inst2, "emulator.j");
        // An out-of-range change refused, the reason shown.
        until("the parameter list", 30, || async {
            let opts = text_of(&c, "#setparam").await;
            opts.contains("emulator.j").then_some(())
        })
        .await;
        // The page redraws its controls as the status changes: an element found may be gone
        // by the time it is used (stale), so each action is tried again until it takes.
        until("emulator.j chosen", 30, || async {
            let e = c.find(fantoccini::Locator::Css("#setparam")).await.ok()?;
            e.select_by_value("emulator.j").await.ok()
        })
        .await;
        until("-1 typed", 30, || async {
            let e = c.find(fantoccini::Locator::Css("#setvalue")).await.ok()?;
            e.clear().await.ok()?;
            e.send_keys("-1").await.ok()
        })
        .await;
        until("set clicked", 30, || async {
            let e = c.find(fantoccini::Locator::Css("#setbtn")).await.ok()?;
            e.click().await.ok()
        })
        .await;
        let r = until("the change's reply", 30, || async {
            let t = text_of(&c, "#setreply").await;
            (!t.is_empty()).then_some(t)
        })
        .await;
        assert!(
            r.starts_with("refused:") && r.contains("not a valid value"),
            "{r}"
        );
        assert!(
            text_of(&c, "#setrange").await.contains("valid"),
            "the range shown"
        );
        // The latency histogram: the run's cycles so far, from the status.
        let h = until("the latency histogram", 30, || async {
            let t = text_of(&c, "#histinfo").await;
            t.contains(" cycles: p50 ≤ ").then_some(t)
        })
        .await;
        let shown: u64 = h.split(' ').next().unwrap().parse().unwrap();
        assert!(shown > 0, "{h}");
        // Let the histogram and plots fill, then the screenshot: into the test's scratch
        // folder, or where `HIL_UI_SCREENSHOT` says (`docs/img/ui.png` for the docs).
        tokio::time::sleep(Duration::from_secs(3)).await;
        let png = c.screenshot().await.unwrap();
        assert!(png.starts_with(b"\x89PNG"));
        let to = std::env::var_os("HIL_UI_SCREENSHOT")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| shots.join("ui.png"));
        std::fs::write(&to, png).unwrap();
        c.close().await.unwrap();
    });
    b.stop();
    assert_eq!(
        get(&inst, "emulator.j"),
        j,
        "hil get unchanged by the refused change"
    );
    let o = stop(&inst, run_child);
    assert!(o.status.success(), "{}", stderr(&o));
    ui.stop();
    assert_clean(&inst);
}

/// Measurement (prints, asserts nothing about wall-clock figures): the rig's missed cycles
/// in a 20 s realtime quickstart at 1 kHz with a page open showing 8 signals against none,
/// in rotation (3 pairs), and the page's redraw rate. `cargo test --test ui -- --ignored
/// --nocapture measure_`.
#[test]
#[ignore]
fn measure_misses_with_a_page_open_at_1khz() {
    let Some((chromium, chromedriver)) = browser() else {
        return;
    };
    let _rt = realtime_lock();
    let dir = scratch("ui-measure");
    let signals = "Vdmf,t1,pdm,td,rig.sensors.omega2,rig.sensors.count1,emulator.cmd.i,drive.out.u";
    let mut rows = Vec::new();
    for pair in 0..3 {
        let order = if pair % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        for page in order {
            let inst = instance("ui-measure");
            let json = dir.join(format!("{inst}.json"));
            let trace = dir.join(format!("{inst}.csv"));
            let mut args = quickstart("realtime", "duration", "20", &inst, &trace);
            args.extend([
                "--summary-json".to_string(),
                json.to_str().unwrap().to_string(),
            ]);
            let mut fps = Vec::new();
            if page {
                let ui = Ui::start(&inst, &[]);
                let b = Browser::start(chromium.clone(), &chromedriver);
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .unwrap();
                // `HIL_UI_FPS=N` measures a page capped at N redraws a second.
                let cap = std::env::var("HIL_UI_FPS")
                    .map(|f| format!("&fps={f}"))
                    .unwrap_or_default();
                let url = ui.url(&format!("&signals={signals}{cap}"));
                rt.block_on(async {
                    let c = b.session().await;
                    c.set_window_size(1500, 1000).await.unwrap();
                    c.goto(&url).await.unwrap();
                    let child = spawn(&args);
                    until("cycles on the page", 60, || async {
                        (js_f64(&c, "window.hilStats.lastCycle").await > 0.0).then_some(())
                    })
                    .await;
                    while hil_runtime::instance::is_running(&inst) {
                        tokio::time::sleep(Duration::from_secs(1)).await;
                        let f = js_f64(&c, "window.hilStats.fps").await;
                        if hil_runtime::instance::is_running(&inst) && f.is_finite() {
                            fps.push(f);
                        }
                    }
                    let o = child.wait_with_output().unwrap();
                    assert!(o.status.success(), "{}", stderr(&o));
                    c.close().await.unwrap();
                });
                b.stop();
                ui.stop();
            } else {
                let o = run_owned(&args);
                assert!(o.status.success(), "{}", stderr(&o));
            }
            assert_clean(&inst);
            let s = summary(&json);
            let missed = s["missed_cycles"].as_u64().unwrap();
            let cycles = s["cycles"].as_u64().unwrap();
            let mean_fps = if fps.is_empty() {
                f64::NAN
            } else {
                fps.iter().sum::<f64>() / fps.len() as f64
            };
            let min_fps = fps.iter().copied().fold(f64::INFINITY, f64::min);
            println!(
                "pair {pair}: page {page:5}: {missed} missed of {cycles} cycles; redraws/s mean {mean_fps:.1}, min {min_fps:.0}"
            );
            rows.push((page, missed, mean_fps));
        }
    }
    let total = |p: bool| rows.iter().filter(|r| r.0 == p).map(|r| r.1).sum::<u64>();
    println!(
        "misses in 3 × 20 s: without a page {}, with a page of 8 signals {}",
        total(false),
        total(true)
    );
}
