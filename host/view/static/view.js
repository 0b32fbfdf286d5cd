// orbitrig view: the page's script. Every text that comes from the recording (names, notes,
// messages, the rig text) is written with textContent, and escaped (esc) before it goes into a
// Plotly label, which would otherwise read it as HTML-like markup.
"use strict";

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b"];
const CONFIG = { responsive: true, displaylogo: false };
const state = { meta: null, live: true, range: null, analysedAt: null,
  snapshot: null, zoomed: false };

function esc(s) {
  return String(s).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;")
    .replace(/"/g, "&quot;");
}
function $(id) { return document.getElementById(id); }
function setText(id, s) { $(id).textContent = s; }
function fmt(v, d) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }
function int(v) { return v === null || v === undefined ? "–" : Number(v).toLocaleString("en"); }
function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}
function layout(title, xt, yt, extra) {
  return Object.assign({
    title: { text: esc(title), font: { size: 14 } }, margin: { l: 60, r: 20, t: 40, b: 45 },
    xaxis: { title: { text: xt } }, yaxis: { title: { text: yt } }, uirevision: "keep",
    legend: { orientation: "h", y: -0.25 }, height: 320,
  }, extra || {});
}
function square(title, extra) {
  return layout(title, "X (µm)", "Y (µm)", Object.assign({
    yaxis: { title: { text: "Y (µm)" }, scaleanchor: "x", scaleratio: 1 }, height: 360,
    showlegend: false }, extra || {}));
}
function react(id, traces, lay) { Plotly.react($(id), traces, lay, CONFIG); }
function query() {
  const t = new URLSearchParams(window.location.search).get("token");
  return t ? "?token=" + encodeURIComponent(t) : "";
}
function api(path, params) {
  const q = new URLSearchParams(params || {});
  const t = new URLSearchParams(window.location.search).get("token");
  if (t) q.set("token", t);
  return fetch(path + "?" + q.toString(), { credentials: "same-origin" })
    .then(r => r.json());
}

// --- the recording's metadata --------------------------------------------------------------
function showMeta(m) {
  state.meta = m;
  document.title = "orbitrig view: " + m.file;
  setText("file", m.file);
  setText("source", m.source);
  setText("start", m.start_time);
  setText("note", m.note || "(none)");
  setText("calibration", m.calibration);
  setText("rig", m.rig);
  setText("rig-source", m.rig_source);
  if (m.trend) { $("trend-section").classList.remove("hidden"); setText("trend-file", m.trend); }
}

// --- the live snapshot ---------------------------------------------------------------------
function showState(s) {
  const b = $("state");
  let text = "LIVE", cls = "badge live";
  if (s.complete) { text = "complete (" + (s.stop_reason || "") + ")"; cls = "badge done"; }
  else if (!s.live) { text = "incomplete (left by a crash?)"; cls = "badge bad"; }
  b.textContent = text;
  b.className = cls;
}

function showCounters(s) {
  setText("tcap", fmt(s.t_s, 3) + " s");
  setText("words", int(s.words));
  setText("wps", s.live ? int(Math.round(s.words_per_s)) : "–");
  const f = s.fifo;
  let ftext;
  if (f.fill !== undefined) {
    ftext = (100 * f.fill).toFixed(1) + " % (" + int(f.words) + " of " + int(f.depth) +
      " words; peak " + (100 * f.max_fill).toFixed(1) + " %)" + (f.live ? "" : " — last seen");
  } else {
    ftext = "depth " + int(f.depth) + " words; fill not in the file (orbitrig acquire --view " +
      "shows it); near-full events: " + f.near_full_events;
  }
  setText("fifo", ftext);
  $("fifo").className = f.fill >= 0.8 || f.near_full_events ? "bad" : "";
  setText("overflow", int(s.overflow_events));
  $("overflow").className = s.overflow_events ? "bad" : "ok";
  setText("dropped", int(s.dropped_events));
  $("dropped").className = s.dropped_events ? "bad" : "ok";
  setText("invalid", int(s.invalid_words));
  $("invalid").className = s.invalid_words ? "bad" : "ok";
  setText("timeouts", int(s.read_timeouts));
}

function showSensors(s) {
  const tb = $("sensors").tBodies[0];
  tb.replaceChildren();
  for (const r of s.sensors) {
    const tr = document.createElement("tr");
    cell(tr, r.name + (r.silent ? " (silent)" : ""), r.silent ? "bad" : "");
    cell(tr, int(r.edges));
    cell(tr, fmt(r.edge_rate_hz, 1));
    cell(tr, fmt(r.rpm, 2));
    cell(tr, int(r.missing_edges), r.missing_edges ? "bad" : "");
    cell(tr, int(r.dropout_edges), r.dropout_edges ? "bad" : "");
    cell(tr, int(r.glitches), r.glitches ? "bad" : "");
    tb.appendChild(tr);
  }
}

function eventKey(e) { return e.wall_time + ":" + e.i; }

function showEvents(s) {
  const ol = $("events");
  const known = new Set(Array.from(ol.children).map(li => li.dataset.key));
  for (const e of s.events) {
    const key = eventKey(e);
    if (known.has(key)) continue;
    const li = document.createElement("li");
    li.dataset.key = key;
    li.dataset.wall = String(e.wall_time);
    li.className = e.fault ? "fault new" : "info";
    const t = document.createElement("span");
    t.className = "t";
    t.textContent = e.t_s === null ? "" : e.t_s.toFixed(3) + " s";
    const k = document.createElement("span");
    k.className = "kind";
    k.textContent = e.kind;
    const m = document.createElement("span");
    m.className = "msg";
    m.textContent = (e.channel && !e.message.startsWith(e.channel) ? e.channel + ": " : "") +
      e.message;
    li.append(t, k, m);
    ol.prepend(li);
    if (e.fault) setTimeout(() => li.classList.remove("new"), 4000);
  }
  while (ol.children.length > 300) ol.removeChild(ol.lastChild);
}

function seriesTraces(ts, ys, names, unit) {
  return names.map((n, i) => ({ x: ts[n] || [], y: ys[n] || [], name: esc(n), type: "scatter",
    mode: "lines", line: { width: 1.2, color: COLORS[i % COLORS.length] },
    hovertemplate: "%{x:.4f} s, %{y:.4g} " + unit }));
}

function showOrbit(s) {
  const o = s.orbit, m = state.meta;
  const label = m.calibrated ? "calibrated" : "raw: uncalibrated, nominal edge angles";
  if (o.error) {
    react("orbit", [], square("orbit, last 3 revolutions (" + label + "): " + o.error));
    return;
  }
  react("orbit", [{ x: o.x, y: o.y, type: "scatter", mode: "lines", line: { width: 1 },
    hovertemplate: "%{x:.3f}, %{y:.3f} µm" }],
  square("orbit, last 3 revolutions (" + label + ")", {
    annotations: [{ text: esc("t = " + o.t_range[0].toFixed(2) + "–" + o.t_range[1].toFixed(2) +
      " s; RMS X " + o.x_rms_um.toFixed(2) + " µm, Y " + o.y_rms_um.toFixed(2) + " µm"),
    xref: "paper", yref: "paper", x: 0, y: 1.02, showarrow: false, font: { size: 11 } }] }));
}

function showSpeed(s) {
  const names = state.meta.sensors.map(x => x.name);
  const traces = seriesTraces(s.speed.t, s.speed.rpm, names, "rpm");
  if (s.drive.present) {
    traces.push({ x: s.drive.t, y: s.drive.setpoint_rpm, name: "drive set point", type: "scatter",
      mode: "lines", line: { width: 2, dash: "dash", color: "#333" } });
    traces.push({ x: s.drive.t, y: s.drive.speed_rpm, name: "drive speed", type: "scatter",
      mode: "lines", line: { width: 1, dash: "dot", color: "#777" } });
  }
  const lay = layout("speed (mean over one revolution)", "capture time (s)", "speed (rpm)");
  react("speed", traces, lay);
  setText("speed-hint", state.live ? "" :
    "zoom or pan here: the instantaneous speed and the probes below follow the range shown, " +
    "and the analysis below can be run on it");
}

function showOmega(om, title) {
  const names = state.meta.sensors.map(x => x.name);
  react("omega", seriesTraces(om.t, om.w, names, "rad/s"),
    layout(title, "capture time (s)", "angular speed (rad/s)"));
}

function showProbes(pr, title) {
  const names = state.meta.probes.map(x => x.name);
  react("probes", seriesTraces(pr.t, pr.um, names, "µm"),
    layout(title, "capture time (s)", "displacement (µm)"));
}

// the text panels follow every snapshot; the charts at most every CHART_MS (drawing them all
// takes longer than a snapshot interval on a slow machine: the latest snapshot is drawn)
const CHART_MS = 400;
let chartTimer = null, chartAt = 0;

function drawCharts() {
  // one chart per task, so that a message arriving meanwhile (an event) is shown between them
  chartAt = Date.now();
  const s = state.snapshot;
  const steps = [() => showOrbit(s), () => showSpeed(s)];
  if (!state.zoomed) {
    steps.push(() => showOmega(s.omega, "instantaneous angular speed, last 8 revolutions"));
    steps.push(() => showProbes(s.probes, "probes' displacement (latest samples)"));
  }
  const next = () => {
    const f = steps.shift();
    if (f === undefined) { chartTimer = null; return; }
    f();
    setTimeout(next, 0);
  };
  next();
}

function onSnapshot(s) {
  if (s.orbit === undefined && state.snapshot) {
    // counters and events only: keep the curves of the last full snapshot
    for (const k of ["speed", "omega", "probes", "orbit", "drive"]) s[k] = state.snapshot[k];
  }
  if (s.orbit === undefined) { state.live = s.live; showState(s); showCounters(s); return; }
  state.snapshot = s;
  state.live = s.live;
  showState(s);
  showCounters(s);
  showSensors(s);
  showEvents(s);
  if (chartTimer === null) {
    chartTimer = setTimeout(drawCharts, Math.max(0, CHART_MS - (Date.now() - chartAt)));
  }
  if (!s.live) {
    $("analysis").classList.remove("hidden");
    if (state.analysedAt !== s.t_s) { state.analysedAt = s.t_s; analyse(0, s.t_s); }
  }
}

function onCage(c) {
  const m = state.meta;
  const label = m.calibrated ? "" : " (uncalibrated)";
  if (c.error) {
    react("cage", [], square("cage-synchronous orbit" + label + ": " + c.error));
    return;
  }
  const L = c.semi_major_axis_um;
  react("cage", [
    { x: c.cage.x, y: c.cage.y, type: "scatter", mode: "lines", line: { width: 1.5 },
      name: "cage-synchronous average" },
    { x: c.ellipse.x, y: c.ellipse.y, type: "scatter", mode: "lines",
      line: { width: 1, dash: "dash", color: "#555" }, name: "PCA ellipse" },
    { x: [0, c.arrow[0]], y: [0, c.arrow[1]], type: "scatter", mode: "lines+markers",
      marker: { size: [0, 8], symbol: "arrow", angleref: "previous" },
      line: { color: "#000" }, name: "major axis" }],
  square("cage-synchronous orbit" + label + ": L = " + L.toFixed(3) + " µm", {
    annotations: [{ text: esc(c.cage_periods + " cage periods in " + c.t0.toFixed(1) + "–" +
      c.t_end.toFixed(1) + " s; axis " + c.axis_deg.toFixed(0) + "°; I = " +
      c.indicator.toFixed(3)), xref: "paper", yref: "paper", x: 0, y: 1.02, showarrow: false,
    font: { size: 11 } }] }));
}

// --- zoom on a finished recording ----------------------------------------------------------
function onSpeedZoom(ev) {
  if (state.live) return;
  let t0 = ev["xaxis.range[0]"], t1 = ev["xaxis.range[1]"];
  if (ev["xaxis.range"]) { t0 = ev["xaxis.range"][0]; t1 = ev["xaxis.range"][1]; }
  if (ev["xaxis.autorange"]) {
    state.zoomed = false; state.range = null;
    if (state.snapshot) onSnapshot(state.snapshot);
    return;
  }
  if (t0 === undefined || t1 === undefined) return;
  state.range = [Number(t0), Number(t1)];
  state.zoomed = true;
  api("api/range", { t0: state.range[0], t1: state.range[1] }).then(r => {
    const span = r.t0.toFixed(3) + "–" + r.t1.toFixed(3) + " s";
    showOmega(r.omega, "angular speed, " + span);
    showProbes(r.probes, "probes' displacement, " + span);
  });
}

// --- the analysis of a window --------------------------------------------------------------
function analyse(t0, t1) {
  setText("an-status", "analysing " + t0.toFixed(2) + "–" + t1.toFixed(2) + " s…");
  api("api/analysis", { t0: t0, t1: t1 }).then(showAnalysis);
}

function showAnalysis(a) {
  const figs = $("an-figures");
  figs.replaceChildren();
  $("an-summary").tHead.replaceChildren();
  $("an-summary").tBodies[0].replaceChildren();
  $("an-notes").replaceChildren();
  if (a.error) { setText("an-status", "no analysis of this window: " + a.error); return; }
  const s = a.summary;
  setText("an-status", "window " + a.t0.toFixed(2) + "–" + a.t1.toFixed(2) + " s (" +
    s.n_revs + " revolutions at " + s.speed_rpm.toFixed(1) + " rpm, " + a.cage_periods +
    " cage periods; at most " + state.meta.max_window_s + " s are analysed); bearing " +
    s.bearing + ", " + s.ring + " ring; fault order " + s.fault_order_estimated.toFixed(4) +
    " (theory " + s.fault_order_theoretical.toFixed(4) + (s.fault_detected ? ", a line stands out"
      : ", no line stands out") + "); calibration: " + s.calibration);
  const hr = document.createElement("tr");
  for (const h of ["source", "L (µm)", "semi-minor (µm)", "defect axis (°)",
    "larger excursions (°)", "I", "fault order"]) {
    const th = document.createElement("th"); th.textContent = h; hr.appendChild(th);
  }
  $("an-summary").tHead.appendChild(hr);
  for (const src of a.sources) {
    const tr = document.createElement("tr");
    cell(tr, src.label);
    cell(tr, src.semi_major_axis_um.toFixed(3));
    cell(tr, src.semi_minor_axis_um.toFixed(3));
    cell(tr, src.axis_deg.toFixed(1));
    cell(tr, src.sided ? src.direction_deg.toFixed(1) : "either way");
    cell(tr, src.indicator.toFixed(3));
    cell(tr, src.fault_order_estimated.toFixed(4));
    $("an-summary").tBodies[0].appendChild(tr);
  }
  for (const n of a.notes) {
    const li = document.createElement("li"); li.textContent = n; $("an-notes").appendChild(li);
  }
  const f0 = a.fault_order_used;
  a.sources.forEach((src, i) => {
    const col = COLORS[i];
    const add = (id, traces, lay, wide) => {
      const card = document.createElement("div");
      card.className = "card" + (wide ? " wide" : "");
      const div = document.createElement("div");
      div.id = id; div.className = "plot" + (wide ? "" : " square");
      card.appendChild(div); figs.appendChild(card);
      react(id, traces, lay);
    };
    const line = (xy, extra) => Object.assign({ x: xy.x, y: xy.y, type: "scatter",
      mode: "lines", line: { width: 1, color: col } }, extra || {});
    add("an-raw-" + i, [line(src.raw)], square(src.label + ": raw orbit (3 rev)"));
    add("an-defect-" + i, [line(src.defect)],
      square(src.label + ": non-synchronous, ≤ " + a.band_harmonics + " harmonics"));
    add("an-cage-" + i, [line(src.cage, { line: { width: 1.5, color: col } }),
      line(src.ellipse, { line: { width: 1, dash: "dash", color: "#555" } }),
      { x: [0, src.arrow[0]], y: [0, src.arrow[1]], type: "scatter", mode: "lines+markers",
        marker: { size: [0, 8], symbol: "arrow", angleref: "previous" }, line: { color: "#000" } }],
    square(src.label + ": cage-synchronous average, L = " + src.semi_major_axis_um.toFixed(3) +
      " µm, axis " + src.axis_deg.toFixed(0) + "°"));
    add("an-proj-" + i, [{ x: src.projection.revs, y: src.projection.um, type: "scatter",
      mode: "lines", line: { color: col } }],
    layout(src.label + ": displacement on the principal direction (one cage period)",
      "shaft revolutions", "µm (+ towards " + src.direction_deg.toFixed(0) + "°)"), true);
    const shapes = [];
    const kmax = Math.max(...a.indicator_harmonics, 1);
    for (let k = 1; k <= kmax; k++) {
      const used = a.indicator_harmonics.includes(k);
      for (const sg of [1, -1]) {
        shapes.push({ type: "line", x0: sg * k * f0, x1: sg * k * f0, yref: "paper", y0: 0,
          y1: 1, line: { color: used ? "#e67e22" : "#999", width: 1, dash: used ? "solid" :
            "dot" }, opacity: 0.5 });
      }
    }
    add("an-spec-" + i, [
      { x: src.spectrum.cage_orders, y: src.spectrum.cage_psd, type: "scatter", mode: "lines",
        line: { width: 1, color: col }, name: "after the cage-synchronous average" },
      { x: src.spectrum.orders, y: src.spectrum.psd, type: "scatter", mode: "lines",
        line: { width: 0.8, color: "#777" }, name: "non-synchronous orbit" }],
    layout(src.label + ": order spectra, fault harmonics ±k·" + f0.toFixed(3) +
      " (orange: summed in I = " + src.indicator.toFixed(3) + ")",
    "order (negative: backward whirl)", "PSD (µm²/order)", { yaxis: { type: "log",
      title: { text: "PSD (µm²/order)" } }, shapes: shapes }), true);
    add("an-harm-" + i, [
      { x: src.harmonics.map(h => h[0]), y: src.harmonics.map(h => h[1]), type: "bar",
        name: "S⁺ (forward)" },
      { x: src.harmonics.map(h => h[0]), y: src.harmonics.map(h => h[2]), type: "bar",
        name: "S⁻ (backward)" }],
    layout(src.label + ": energy per fault harmonic", "harmonic k", "energy (µm²)",
      { barmode: "group" }), true);
  });
}

// --- the trend table -----------------------------------------------------------------------
function onTrend(t) {
  $("trend-section").classList.remove("hidden");
  setText("trend-file", t.file);
  setText("trend-status", t.error ? t.error : (t.rows + " windows"));
  const box = $("trend");
  const names = Object.keys(t.columns);
  names.forEach((name, i) => {
    let div = document.getElementById("trend-" + i);
    if (!div) {
      const card = document.createElement("div");
      card.className = "card";
      div = document.createElement("div");
      div.id = "trend-" + i; div.className = "plot";
      card.appendChild(div); box.appendChild(card);
    }
    const ys = t.columns[name];
    const ax = [], ay = [], at = [];
    t.alarm.forEach((on, j) => { if (on) { ax.push(t.t[j]); ay.push(ys[j]); at.push(t.alarms[j] || "alarm"); } });
    react(div.id, [
      { x: t.t, y: ys, type: "scatter", mode: "lines+markers", marker: { size: 4 },
        line: { width: 1 }, name: esc(name) },
      { x: ax, y: ay, text: at.map(esc), type: "scatter", mode: "markers", name: "alarm",
        marker: { size: 9, color: "#d62728", symbol: "x" } }],
    layout(name, "window start t_start_s (s)", name, { showlegend: false, height: 260 }));
  });
}

// --- wiring --------------------------------------------------------------------------------
function connect() {
  const proto = window.location.protocol === "https:" ? "wss://" : "ws://";
  const ws = new WebSocket(proto + window.location.host + window.location.pathname
    .replace(/[^/]*$/, "") + "ws" + query());
  ws.onmessage = (msg) => {
    const d = JSON.parse(msg.data);
    if (d.type === "snapshot") onSnapshot(d);
    else if (d.type === "waiting") { setText("state", d.error); $("state").className = "badge"; }
    else if (d.type === "cage") onCage(d);
    else if (d.type === "trend") onTrend(d);
    else if (d.type === "error") { setText("state", "error: " + d.error); $("state").className = "badge bad"; }
  };
  ws.onclose = () => {
    const b = $("state");
    b.textContent = (state.live ? "disconnected (the viewer stopped?)" : b.textContent);
    if (state.live) b.className = "badge bad";
    setTimeout(connect, 2000);
  };
}

function start() {
  api("api/meta").then(m => {
    if (m.waiting) {
      setText("state", m.error);
      $("state").className = "badge";
      setTimeout(start, 500);
      return;
    }
    showMeta(m);
    connect();
  }).catch(() => setTimeout(start, 1000));
}

window.addEventListener("DOMContentLoaded", () => {
  start();
  $("analyse").addEventListener("click", () => {
    const s = state.snapshot;
    if (!s) return;
    const r = state.range || [0, s.t_s];
    analyse(r[0], r[1]);
  });
  Plotly.newPlot($("speed"), [], layout("speed", "capture time (s)", "speed (rpm)"), CONFIG);
  $("speed").on("plotly_relayout", onSpeedZoom);
});
