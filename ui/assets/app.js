// hil ui: the page. Plain JS, no framework. docs/ui.md has the API it uses.
"use strict";
(function () {
  const cfg = window.HIL;
  const auth = { Authorization: "Bearer " + cfg.token };
  const $ = (id) => document.getElementById(id);
  const el = (tag, attrs, text) => {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  };
  const svgEl = (tag, attrs, text) => {
    const e = document.createElementNS("http://www.w3.org/2000/svg", tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  };
  // What tests and measurements read.
  const stats = (window.hilStats = { lastCycle: -1, frames: 0, gaps: 0, redraws: 0, fps: 0, signals: [] });

  let graph = null;
  let status = null;
  let windowS = 5;
  let chosen = [];
  let ws = null;
  let plots = [];
  const events = []; // {t, text}

  // ---- ring buffers: the cycle times and each chosen signal's values ----
  let cap = 0, head = 0, len = 0, times = null, rings = [];
  function resetBuffers() {
    const rate = graph ? graph.rate_hz : 1000;
    cap = Math.min(Math.ceil(rate * 60) + 16, 1 << 21);
    head = 0; len = 0;
    times = new Float64Array(cap);
    rings = chosen.map(() => new Float64Array(cap));
  }
  function push(t, vals) {
    times[head] = t;
    for (let i = 0; i < rings.length; i++) rings[i][head] = vals[i];
    head = (head + 1) % cap;
    if (len < cap) len++;
  }

  // ---- requests ----
  async function getJSON(path) {
    const r = await fetch(path, { headers: auth });
    let body = null;
    try { body = await r.json(); } catch (e) { body = { error: "unreadable reply" }; }
    return { ok: r.ok, code: r.status, body };
  }
  async function post(path, obj) {
    const r = await fetch(path, {
      method: "POST",
      headers: Object.assign({ "Content-Type": "application/json" }, auth),
      body: JSON.stringify(obj || {}),
    });
    let body = null;
    try { body = await r.json(); } catch (e) { body = { ok: false, error: "unreadable reply (HTTP " + r.status + ")" }; }
    return body;
  }

  // ---- the signal tree ----
  function unitOf(name) {
    const full = (graph.columns && graph.columns[name]) || name;
    const [n, p, s] = full.split(".");
    const node = graph.nodes.find((x) => x.name === n);
    const port = node && node.outputs.find((o) => o.name === p);
    const sig = port && port.signals.find((x) => x.name === s);
    return sig ? sig.unit : "";
  }
  function buildTree() {
    const tree = $("tree");
    tree.textContent = "";
    for (const n of graph.nodes) {
      if (!n.outputs.length) continue;
      const dn = el("details", { open: "" });
      dn.appendChild(el("summary", {}, n.name + " (" + n.kind + ")"));
      for (const o of n.outputs) {
        const dp = el("details", { open: "" });
        dp.appendChild(el("summary", {}, o.name));
        for (const s of o.signals) {
          const name = n.name + "." + o.name + "." + s.name;
          const lab = el("label");
          const cb = el("input", { type: "checkbox", "data-signal": name });
          cb.checked = chosen.includes(name);
          cb.addEventListener("change", () => {
            if (cb.checked) chosen.push(name);
            else chosen = chosen.filter((x) => x !== name);
            openStream();
          });
          lab.appendChild(cb);
          lab.appendChild(document.createTextNode(" " + s.name + " "));
          lab.appendChild(el("span", { class: "unit" }, s.unit ? "[" + s.unit + "]" : ""));
          dp.appendChild(lab);
        }
        dn.appendChild(dp);
      }
      tree.appendChild(dn);
    }
  }

  // ---- the graph drawn ----
  function drawGraph() {
    const svg = $("graph");
    svg.textContent = "";
    const defs = svgEl("defs");
    const m = svgEl("marker", { id: "arrow", viewBox: "0 0 10 10", refX: "10", refY: "5", markerWidth: "6", markerHeight: "6", orient: "auto-start-reverse" });
    m.appendChild(svgEl("path", { d: "M 0 0 L 10 5 L 0 10 z", fill: "#8894b0" }));
    defs.appendChild(m);
    svg.appendChild(defs);
    // Columns by depth along the connections of the same cycle (delay 0).
    const depth = graph.nodes.map(() => 0);
    for (let it = 0; it < graph.nodes.length; it++) {
      for (const n of graph.nodes) {
        if (n.role === "Recorder") continue;
        for (const i of n.inputs) {
          if (!i.source || i.source.delay !== 0) continue;
          const src = graph.nodes.find((x) => x.name === i.source.node);
          if (src) depth[n.index] = Math.max(depth[n.index], Math.min(depth[src.index] + 1, graph.nodes.length));
        }
      }
    }
    const maxd = Math.max(0, ...depth);
    graph.nodes.forEach((n) => { if (n.role === "Recorder") depth[n.index] = maxd + 1; });
    // Levels top to bottom (the panel is narrow), the nodes of a level side by side.
    const perLevel = {};
    const pos = {};
    graph.nodes.forEach((n) => { perLevel[depth[n.index]] = (perLevel[depth[n.index]] || 0) + 1; });
    const W = 310, bh = 58, gap = 26;
    const widest = Math.max(...Object.values(perLevel));
    const bw = Math.min(150, (W - 6) / widest - 6);
    const seen = {};
    graph.nodes.forEach((n) => {
      const d = depth[n.index];
      const k = (seen[d] = (seen[d] || 0) + 1) - 1;
      const offset = (W - perLevel[d] * (bw + 6)) / 2;
      pos[n.name] = { x: offset + k * (bw + 6), y: 6 + d * (bh + gap) };
    });
    const H = 12 + (Math.max(...depth) + 1) * (bh + gap) - gap;
    svg.setAttribute("viewBox", "0 0 " + W + " " + H);
    for (const c of graph.connections) {
      const a = pos[c.from.split(".")[0]], b = pos[c.to.split(".")[0]];
      if (!a || !b) continue;
      const back = b.y <= a.y;
      svg.appendChild(svgEl("line", {
        x1: a.x + bw / 2 + (back ? 10 : 0), y1: back ? a.y : a.y + bh, x2: b.x + bw / 2 + (back ? 10 : 0), y2: back ? b.y + bh : b.y,
        class: c.delay ? "delayed" : "",
      }));
    }
    for (const n of graph.nodes) {
      const p = pos[n.name];
      const g = svgEl("g", { class: "node", id: "node-" + n.name, transform: "translate(" + p.x + "," + p.y + ")" });
      g.appendChild(svgEl("rect", { width: bw, height: bh }));
      g.appendChild(svgEl("text", { x: 5, y: 13, class: "name" }, n.name));
      g.appendChild(svgEl("text", { x: 5, y: 26, class: "kind" }, n.kind));
      g.appendChild(svgEl("text", { x: 5, y: 39, class: "st" }, "…"));
      g.appendChild(svgEl("text", { x: 5, y: 52, class: "lat" }, ""));
      svg.appendChild(g);
    }
  }
  function updateGraph(s) {
    for (const n of s.nodes) {
      if (n.state === "shadow") continue;
      const g = $("node-" + n.name);
      if (!g) continue;
      g.setAttribute("class", "node " + n.state);
      g.querySelector(".st").textContent = n.state + " · gen " + n.generation + " · misses " + n.misses;
      g.querySelector(".lat").textContent = "worst " + n.worst_latency_us.toFixed(1) + " µs · restarts " + n.restarts;
    }
  }

  // ---- plots ----
  function buildPlots() {
    const box = $("plots");
    box.textContent = "";
    plots = [];
    const width = Math.max(300, box.clientWidth - 4);
    const height = Math.max(90, Math.min(170, Math.floor(560 / Math.max(1, chosen.length))));
    chosen.forEach((name, i) => {
      const div = el("div", { class: "plot" });
      box.appendChild(div);
      const unit = unitOf(name);
      const opts = {
        width, height,
        title: name + (unit ? " [" + unit + "]" : ""),
        legend: { show: false },
        cursor: { show: false },
        scales: { x: { time: false } },
        series: [{}, { stroke: ["#5470c6", "#91cc75", "#ee6666", "#fac858", "#73c0de", "#3ba272", "#fc8452", "#9a60b4"][i % 8], width: 1 }],
        axes: [{ size: 28 }, { size: 60 }],
        hooks: { draw: [(u) => drawEvents(u)] },
      };
      plots.push({ u: new uPlot(opts, [[], []], div), width, xs: new Float64Array(2 * width), ys: new Float64Array(2 * width) });
    });
  }
  function drawEvents(u) {
    const ctx = u.ctx;
    const [x0, x1] = [u.scales.x.min, u.scales.x.max];
    ctx.save();
    for (const e of events) {
      if (e.t === undefined || e.t < x0 || e.t > x1) continue;
      const x = u.valToPos(e.t, "x", true);
      ctx.strokeStyle = e.color;
      ctx.beginPath();
      ctx.moveTo(x, u.bbox.top);
      ctx.lineTo(x, u.bbox.top + u.bbox.height);
      ctx.stroke();
    }
    ctx.restore();
  }
  // Min and max of each pixel's bucket over the window: no spike is hidden.
  function decimated(p, ring) {
    const n = len;
    if (!n) return null;
    const last = (head - 1 + cap) % cap;
    const tEnd = times[last];
    const tStart = tEnd - windowS;
    const B = p.width;
    const mins = new Float64Array(B).fill(Infinity), maxs = new Float64Array(B).fill(-Infinity);
    const scale = B / windowS;
    for (let k = 0; k < n; k++) {
      const i = (last - k + cap) % cap;
      const t = times[i];
      if (t < tStart) break;
      const v = ring[i];
      if (v !== v) continue;
      let b = Math.floor((t - tStart) * scale);
      if (b >= B) b = B - 1;
      if (v < mins[b]) mins[b] = v;
      if (v > maxs[b]) maxs[b] = v;
    }
    let m = 0;
    for (let b = 0; b < B; b++) {
      if (mins[b] === Infinity) continue;
      const t = tStart + (b + 0.5) / scale;
      p.xs[m] = t; p.ys[m] = mins[b]; m++;
      p.xs[m] = t; p.ys[m] = maxs[b]; m++;
    }
    return [Array.from(p.xs.subarray(0, m)), Array.from(p.ys.subarray(0, m)), tStart, tEnd];
  }
  let dirty = false;
  let frameTimes = [];
  // `?fps=N`: at most N redraws a second (a browser that shares its cores with the rig);
  // without it, every animation frame.
  const maxFps = Number(new URLSearchParams(location.search).get("fps")) || 0;
  let lastDraw = -Infinity;
  function redraw(now) {
    requestAnimationFrame(redraw);
    // Every animation frame while cycles come (the measure of what the page keeps up with).
    if (!dirty && (isEnded || !len)) return;
    // Half a frame of slack, so that a cap of 30 on a 60 Hz display draws every other frame.
    if (maxFps && now - lastDraw < 1000 / maxFps - 8) return;
    lastDraw = now;
    dirty = false;
    for (let i = 0; i < plots.length; i++) {
      const d = decimated(plots[i], rings[i]);
      if (!d) continue;
      plots[i].u.batch(() => {
        plots[i].u.setData([d[0], d[1]], false);
        plots[i].u.setScale("x", { min: d[2], max: d[3] });
      });
    }
    stats.redraws++;
    frameTimes.push(now);
    while (frameTimes.length && frameTimes[0] < now - 1000) frameTimes.shift();
    stats.fps = frameTimes.length;
    $("fps").textContent = stats.fps + " redraws/s · " + stats.frames + " frames · gaps " + stats.gaps;
  }

  // ---- the stream ----
  function openStream() {
    if (ws) { ws.onclose = null; ws.close(); ws = null; }
    stats.signals = chosen.slice();
    resetBuffers();
    buildPlots();
    if (!chosen.length) return;
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const url = proto + "//" + location.host + "/api/stream?token=" + cfg.token + "&signals=" + chosen.map(encodeURIComponent).join(",");
    ws = new WebSocket(url);
    ws.onmessage = (m) => {
      const f = JSON.parse(m.data);
      if (f.ended) { ended(); return; }
      if (f.error) { addEvent(undefined, "stream: " + f.error, "#b71c1c"); return; }
      stats.frames++;
      if (f.gap) { stats.gaps++; addEvent(f.t0, "gap: " + f.gap + " cycles not shown (the page fell behind)", "#999"); }
      const n = f.values.length ? f.values[0].length : 0;
      const vals = new Array(f.values.length);
      for (let k = 0; k < n; k++) {
        for (let i = 0; i < f.values.length; i++) { const v = f.values[i][k]; vals[i] = v === null ? NaN : v; }
        push(f.t0 + k * f.dt, vals);
      }
      if (n) stats.lastCycle = f.cycle0 + n - 1;
      for (const e of f.events || []) {
        const who = graph.nodes.filter((x) => (e.miss_mask / Math.pow(2, x.index)) % 2 >= 1).map((x) => x.name);
        if (e.miss_mask) addEvent(e.cycle * f.dt, "cycle " + e.cycle + ": missed (" + who.join(", ") + ")", "#ee6666", true);
        if (e.fallback) addEvent(e.cycle * f.dt, "cycle " + e.cycle + ": fallback", "#fac858", true);
      }
      dirty = true;
    };
    ws.onclose = () => { ws = null; setTimeout(() => { if (!ws && !isEnded) openStream(); }, 1000); };
  }

  // ---- events ----
  function addEvent(t, text, color, quiet) {
    events.push({ t, text, color });
    if (events.length > 2000) events.shift();
    const list = $("events");
    if (quiet && list.childElementCount > 200) return;
    const li = el("li", {}, text);
    li.style.color = color;
    list.insertBefore(li, list.firstChild);
  }

  // ---- status ----
  let isEnded = false;
  function ended() {
    isEnded = true;
    $("runstate").textContent = "the run has ended";
    $("runstate").className = "state ended";
  }
  function showSummary(s) {
    const box = $("summary");
    box.textContent = "";
    box.appendChild(el("h2", {}, "Summary"));
    box.appendChild(el("div", {}, s.cycle + " cycles at " + s.rate_hz + " Hz (" + s.mode + "), " + s.missed_cycles + " missed, " + s.fallback_cycles + " fallback, up " + s.uptime_s.toFixed(1) + " s"));
    const t = el("table");
    const h = el("tr");
    for (const c of ["node", "gen", "restarts", "misses", "worst µs"]) h.appendChild(el("th", {}, c));
    t.appendChild(h);
    for (const n of s.nodes) {
      const r = el("tr");
      for (const c of [n.name, n.generation, n.restarts, n.misses, n.worst_latency_us.toFixed(1)]) r.appendChild(el("td", {}, String(c)));
      t.appendChild(r);
    }
    box.appendChild(t);
  }
  function updateParams(s) {
    const sel = $("setparam");
    const cur = sel.value;
    const opts = [];
    for (const n of s.nodes) {
      if (n.state === "shadow") continue;
      for (const p of n.params || []) opts.push({ key: n.name + "." + p.name, n, p });
    }
    const keys = opts.map((o) => o.key).join("|");
    if (sel.dataset.keys !== keys) {
      sel.textContent = "";
      for (const o of opts) sel.appendChild(el("option", { value: o.key }, o.key));
      sel.dataset.keys = keys;
      if (cur) sel.value = cur;
    }
    const o = opts.find((x) => x.key === sel.value);
    const num = (x) => (Math.abs(x) >= 1e300 ? (x > 0 ? "∞" : "−∞") : String(x));
    $("setrange").textContent = o ? "now " + o.p.value + " " + o.p.unit + " · valid " + num(o.p.min) + " … " + num(o.p.max) + " " + o.p.unit : "";
  }
  let prev = null;
  async function poll() {
    try {
      const r = await getJSON("/api/status");
      if (r.ok) {
        const s = (status = r.body);
        $("cycle").textContent = s.cycle;
        $("time").textContent = (s.cycle / s.rate_hz).toFixed(2);
        $("missed").textContent = s.missed_cycles;
        $("fallback").textContent = s.fallback_cycles;
        $("runstate").textContent = s.mode + " · " + s.rate_hz + " Hz";
        $("runstate").className = "state running";
        if (graph) updateGraph(s);
        updateParams(s);
        if (prev) {
          for (const n of s.nodes) {
            const p = prev.nodes.find((x) => x.name === n.name && x.state !== "shadow");
            if (!p || n.state === "shadow") continue;
            const t = s.cycle / s.rate_hz;
            if (n.restarts > p.restarts) addEvent(t, "cycle ~" + s.cycle + ": " + n.name + " restarted (gen " + n.generation + ")", "#b71c1c");
            else if (n.generation > p.generation) addEvent(t, "cycle ~" + s.cycle + ": " + n.name + " now gen " + n.generation, "#3ba272");
          }
        }
        prev = s;
      } else if (r.body && r.body.ended) {
        ended();
        if (r.body.last) showSummary(r.body.last);
        return; // the run is over: nothing more to poll
      }
    } catch (e) { /* the server is gone */ }
    setTimeout(poll, 250);
  }

  // ---- controls ----
  function reply(id, r) {
    const box = $(id);
    if (r.ok && r.swap) box.textContent = "ok: " + r.swap.node + " generation " + r.swap.generation + " active from cycle " + r.swap.cycle + " (warm-up from " + r.swap.warmup_start + ", " + r.swap.seconds.toFixed(3) + " s)";
    else if (r.ok && r.set) box.textContent = "ok: " + r.set.node + "." + r.set.param + " = " + r.set.value + " from cycle " + r.set.cycle;
    else if (r.ok) box.textContent = "ok";
    else box.textContent = "refused: " + (r.error || "no reason given");
    box.className = "reply " + (r.ok ? "ok" : "err");
    if (r.ok && r.swap && graph) addEvent(r.swap.cycle / graph.rate_hz, "cycle " + r.swap.cycle + ": " + r.swap.node + " swapped to gen " + r.swap.generation, "#3ba272");
    if (r.ok && r.set && graph) addEvent(r.set.cycle / graph.rate_hz, "cycle " + r.set.cycle + ": " + r.set.node + "." + r.set.param + " = " + r.set.value, "#73c0de");
  }
  function controls() {
    if (cfg.readOnly) { $("controls").remove(); return; }
    const sn = $("swapnode");
    for (const n of graph.nodes) if (n.role !== "Recorder") sn.appendChild(el("option", { value: n.name }, n.name));
    const emu = graph.nodes.find((n) => n.kind === "LoadModel");
    if (emu) sn.value = emu.name;
    const ss = $("swapspec");
    ss.appendChild(el("option", { value: "" }, "(a load file)"));
    for (const f of graph.loads) ss.appendChild(el("option", { value: f }, f));
    $("swapform").addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const spec = $("swappath").value.trim() || ss.value;
      $("swapreply").textContent = "swapping…";
      $("swapreply").className = "reply";
      reply("swapreply", await post("/api/swap", { node: sn.value, spec: spec || null }));
    });
    $("setparam").addEventListener("change", () => status && updateParams(status));
    $("setform").addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const [node, param] = $("setparam").value.split(".");
      const text = $("setvalue").value.trim();
      const v = Number(text);
      reply("setreply", await post("/api/set", { node, param, value: text !== "" && isFinite(v) ? v : text }));
    });
    $("stopbtn").addEventListener("click", async () => reply("stopreply", await post("/api/stop")));
  }

  // ---- the histogram: the run's tick-to-actuate latencies so far (the status's log bins) ----
  function drawHist() {
    const box = $("hist");
    const l = status && status.latency;
    box.textContent = "";
    if (!l || !l.samples) {
      box.appendChild(el("div", { class: "hint" }, "no cycle closed yet"));
      return;
    }
    // From the first bin with a count to the last, so that the bars are wide enough to read.
    const used = l.counts.map((c, i) => (c ? i : -1)).filter((i) => i >= 0);
    const lo = used[0], hi = used[used.length - 1];
    const counts = l.counts.slice(lo, hi + 1);
    const edge = (i) => (i < l.edges_us.length ? l.edges_us[i] : Infinity);
    const svg = svgEl("svg", { viewBox: "0 0 300 120", preserveAspectRatio: "none" });
    const max = Math.max(1, ...counts);
    const bw = 300 / counts.length;
    counts.forEach((c, i) => {
      const h = c ? Math.max(1, (Math.log(1 + c) / Math.log(1 + max)) * 100) : 0;
      const r = svgEl("rect", { x: i * bw, y: 104 - h, width: Math.max(1, bw - 1), height: h });
      r.appendChild(svgEl("title", {}, c + " cycles ≤ " + (isFinite(edge(lo + i)) ? edge(lo + i).toFixed(1) + " µs" : "more")));
      svg.appendChild(r);
    });
    const label = (i) => (isFinite(edge(i)) ? edge(i).toFixed(edge(i) < 10 ? 1 : 0) : "> " + edge(i - 1).toFixed(0));
    svg.appendChild(svgEl("text", { x: 0, y: 117, "font-size": 9 }, label(lo) + " µs"));
    svg.appendChild(svgEl("text", { x: 240, y: 117, "font-size": 9 }, label(hi) + " µs"));
    box.appendChild(svg);
    const q = (p) => {
      let need = Math.max(1, Math.ceil(p * l.samples)), seen = 0;
      for (let i = 0; i < l.counts.length; i++) { seen += l.counts[i]; if (seen >= need) return Math.min(edge(i), l.max_us); }
      return l.max_us;
    };
    box.appendChild(el("div", { class: "hint", id: "histinfo" },
      l.samples + " cycles: p50 ≤ " + q(0.5).toFixed(0) + " µs, p99 ≤ " + q(0.99).toFixed(0) + " µs, max " + l.max_us.toFixed(1) + " µs (log count)"));
  }

  // ---- start ----
  $("window").addEventListener("input", () => { windowS = Number($("window").value); $("windowv").textContent = windowS; dirty = true; });
  window.addEventListener("resize", () => { buildPlots(); dirty = true; });
  async function start() {
    const r = await getJSON("/api/graph");
    if (!r.ok) {
      $("runstate").textContent = "waiting for the instance";
      setTimeout(start, 500);
      return;
    }
    graph = r.body;
    const fromUrl = new URLSearchParams(location.search).get("signals");
    if (fromUrl) chosen = fromUrl.split(",").filter((x) => x);
    else chosen = Object.keys(graph.columns).slice(0, 4);
    if (!chosen.length) {
      for (const n of graph.nodes) for (const o of n.outputs) for (const s of o.signals) if (chosen.length < 4) chosen.push(n.name + "." + o.name + "." + s.name);
    }
    buildTree();
    drawGraph();
    controls();
    openStream();
    poll();
    setInterval(drawHist, 1000);
    requestAnimationFrame(redraw);
  }
  start();
})();
