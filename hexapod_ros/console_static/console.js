// hexapod_ros operator console: one snapshot per update over /ws, commands as JSON POSTs.
// SI from the server; mm, µm and degrees on screen, always labelled.
"use strict";

const params = new URLSearchParams(location.search);
if (params.get("token")) sessionStorage.setItem("hexapodToken", params.get("token"));
const token = sessionStorage.getItem("hexapodToken") || "";
const DEG = 180 / Math.PI;
const AXES = ["x", "y", "z", "rx", "ry", "rz"];
const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toFixed(d);

// What tests and benchmarks read: the newest snapshot, when it was drawn, and the latencies.
const hc = window.hexapodConsole = { last: null, updates: 0, latencies: [], drawnSeq: 0, history: {} };

// ----------------------------------------------------------------------------------------- commands
async function post(command, fields = {}, statusId = null) {
  const el = statusId ? $(statusId) : null;
  try {
    const r = await fetch("/api/command", {
      method: "POST",
      headers: { "Content-Type": "application/json", "X-Hexapod-Token": token },
      body: JSON.stringify({ command, ...fields }),
    });
    const out = await r.json();
    if (el) { el.textContent = out.message || (out.ok ? "ok" : "refused"); el.classList.toggle("warn", !out.ok); }
    return out;
  } catch (e) {
    if (el) { el.textContent = `${command}: ${e}`; el.classList.add("warn"); }
    return { ok: false, message: String(e) };
  }
}

$("stop").addEventListener("click", () => { releaseJog(); post("stop", {}, "jog-status"); });
document.querySelectorAll("[data-cmd]").forEach((b) =>
  b.addEventListener("click", () => post(b.dataset.cmd, {}, "jog-status")));
document.querySelectorAll(".tab").forEach((t) => t.addEventListener("click", () => {
  document.querySelectorAll(".tab").forEach((x) => x.classList.toggle("active", x === t));
  document.querySelectorAll(".view").forEach((v) => v.classList.toggle("hidden", v.id !== `view-${t.dataset.view}`));
}));

// ----------------------------------------------------------------------------------------- jogging
let holdTimer = null;
function jogMode() { return document.querySelector("input[name=jog-mode]:checked").value; }
function releaseJog() {
  if (holdTimer !== null) { clearInterval(holdTimer); holdTimer = null; post("jog_release"); }
}
for (const axis of AXES) {
  for (const sign of [-1, 1]) {
    const b = document.createElement("button");
    b.textContent = `${sign < 0 ? "−" : "+"}${axis.toUpperCase()}`;
    b.id = `jog-${axis}-${sign < 0 ? "minus" : "plus"}`;
    b.addEventListener("pointerdown", async (ev) => {
      ev.preventDefault();
      const frame = $("jog-frame").value;
      if (jogMode() === "step") {
        const size = axis.startsWith("r") ? Number($("jog-step-deg").value) / DEG : Number($("jog-step-mm").value) / 1000;
        await post("jog_step", { frame, axis, distance: sign * size }, "jog-status");
      } else {
        const out = await post("jog_start", { frame, axis, direction: sign }, "jog-status");
        if (out.ok) holdTimer = setInterval(() => post("jog_hold"), 100);
      }
    });
    for (const e of ["pointerup", "pointerleave", "pointercancel"]) b.addEventListener(e, releaseJog);
    $("jogpad").appendChild(b);
  }
}
window.addEventListener("blur", releaseJog);

function gotoFields() {
  const n = (id) => Number($(id).value);
  return { position_m: [n("goto-x") / 1000, n("goto-y") / 1000, n("goto-z") / 1000],
           tt_rad: [n("goto-phi") / DEG, n("goto-theta") / DEG, n("goto-sigma") / DEG] };
}
$("goto-here").addEventListener("click", () => {
  const p = hc.last && hc.last.pose;
  if (!p) return;
  ["x", "y", "z"].forEach((k, i) => { $(`goto-${k}`).value = (p.position_m[i] * 1000).toFixed(2); });
  ["phi", "theta", "sigma"].forEach((k, i) => { $(`goto-${k}`).value = (p.tt_rad[i] * DEG).toFixed(3); });
});
$("goto-check").addEventListener("click", () => post("check_pose", gotoFields(), "goto-status"));
$("goto-go").addEventListener("click", () => post("goto", gotoFields(), "goto-status"));

// ----------------------------------------------------------------------------------------- calibration
// the steps' buttons, once, from the server's list (calibration.steps of the first snapshot): one list of names
let stepsDrawn = false;
function drawSteps(steps) {
  if (stepsDrawn || !Array.isArray(steps)) return;
  stepsDrawn = true;
  for (const s of steps) {
    const b = document.createElement("button");
    b.textContent = s.replace("_", " ");
    b.id = `cal-${s}`;
    b.addEventListener("click", () => post("calibrate", { step: s }, "cal-status"));
    $("cal-steps").appendChild(b);
  }
}

// ----------------------------------------------------------------------------------------- data acquisition
const SIGNAL_UNITS = { leg_lengths: ["mm", 1000], tracking_error: ["µm", 1e6], motor_force: ["N", 1],
  platform_pose: ["mm / deg", null], servo: ["Hz / ms", null] };
const LEG_TRACES = ["leg_1", "leg_2", "leg_3", "leg_4", "leg_5", "leg_6"];
// each plotted strip holds quantities of one unit, every trace labelled; the platform pose's recorded
// columns (scaled) are x, y, z (mm), phi, theta, sigma (deg); phi is the azimuth of the tilt axis and
// means nothing at zero tilt: it is drawn only where theta > 0.1 deg, and unwrapped
const PLOT_STRIPS = {
  leg_lengths: [{ label: "leg lengths", unit: "mm", cols: [0, 1, 2, 3, 4, 5], names: LEG_TRACES }],
  tracking_error: [{ label: "tracking errors", unit: "µm", cols: [0, 1, 2, 3, 4, 5], names: LEG_TRACES }],
  motor_force: [{ label: "motor forces", unit: "N", cols: [0, 1, 2, 3, 4, 5], names: LEG_TRACES }],
  platform_pose: [{ label: "platform position", unit: "mm", cols: [0, 1, 2], names: ["x", "y", "z"] },
                  { label: "platform orientation", unit: "deg", cols: [4, 5, 3],
                    names: ["θ tilt", "σ torsion", "φ azimuth (where θ > 0.1°)"] }],
  servo: [{ label: "servo rate", unit: "Hz", cols: [0], names: ["rate"] },
          { label: "servo period jitter", unit: "ms", cols: [1, 2], names: ["p99", "max"] }],
};
const PLOT_SECONDS = 30;
function selectedSignals() {
  return [...document.querySelectorAll("#daq-signals input:checked")].map((c) => c.value);
}
function updateCsvLink() {
  const sig = selectedSignals().join(",") || "leg_lengths";
  $("csv-link").href = `/api/csv?signals=${sig}&seconds=${Number($("csv-seconds").value) || 30}`;
}
$("csv-seconds").addEventListener("input", updateCsvLink);
$("rec-name").value = "console-" + new Date().toISOString().slice(0, 19).replace(/[-:T]/g, "");
$("rec-start").addEventListener("click", () =>
  post("record_start", { name: $("rec-name").value, signals: selectedSignals() }, "rec-status"));
$("rec-stop").addEventListener("click", () => post("record_stop", {}, "rec-status"));

function initSignals(names) {
  if ($("daq-signals").childElementCount) return;
  for (const n of names) {
    const l = document.createElement("label");
    l.innerHTML = `<input type="checkbox" value="${n}" ${n === "leg_lengths" ? "checked" : ""}> ${n.replace("_", " ")}`;
    l.querySelector("input").addEventListener("change", updateCsvLink);
    $("daq-signals").appendChild(l);
  }
  updateCsvLink();
}
function scaleSignal(name, v, prev) {
  if (name === "platform_pose") {
    const out = v.map((x, i) => i < 3 ? x * 1000 : x * DEG);
    if (out[4] < 0.1) out[3] = NaN;  // no tilt: no azimuth
    else if (prev && Number.isFinite(prev[3])) out[3] -= 360 * Math.round((out[3] - prev[3]) / 360);  // unwrapped
    return out;
  }
  if (name === "servo") return [v[0], v[1] * 1000, v[2] * 1000];
  return v.map((x) => x * SIGNAL_UNITS[name][1]);
}
function recordHistory(signals) {
  for (const [name, s] of Object.entries(signals || {})) {
    if (!s) continue;
    const h = hc.history[name] || (hc.history[name] = []);
    if (h.length && h[h.length - 1][0] >= s.t) continue;
    h.push([s.t, scaleSignal(name, s.v, h.length ? h[h.length - 1][1] : null)]);
    while (h.length && h[0][0] < s.t - PLOT_SECONDS) h.shift();
  }
}
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
function plotStrips() {
  return selectedSignals().flatMap((name) => PLOT_STRIPS[name].map((strip) => ({ name, ...strip })));
}
function drawPlot() {
  const c = $("plot"), g = c.getContext("2d");
  const strips = plotStrips();
  c.width = Math.max(300, c.clientWidth || 600);  // the drawing follows the page's width
  c.height = Math.max(130, 110 * strips.length);
  g.clearRect(0, 0, c.width, c.height);
  if (!strips.length) return;
  const strip = c.height / strips.length;
  strips.forEach((st, k) => {
    const h = hc.history[st.name] || [];
    const y0 = k * strip;
    g.strokeStyle = "#c5ccd4"; g.strokeRect(0.5, y0 + 0.5, c.width - 1, strip - 1);
    g.fillStyle = "#1d232b"; g.font = "11px sans-serif";
    g.fillText(`${st.label} (${st.unit}), last ${PLOT_SECONDS} s`, 6, y0 + 13);
    let lx = 6;  // the legend: each trace's name in its colour, with the strip's unit
    st.names.forEach((n, j) => {
      g.fillStyle = COLOURS[j % COLOURS.length];
      const text = `${n} [${st.unit}]`;
      g.fillText(text, lx, y0 + 26);
      lx += g.measureText(text).width + 10;
    });
    g.fillStyle = "#1d232b";
    if (h.length < 2) return;
    const t1 = h[h.length - 1][0], t0 = t1 - PLOT_SECONDS;
    let lo = Infinity, hi = -Infinity;
    for (const [, v] of h) for (const j of st.cols) { const x = v[j]; if (!Number.isFinite(x)) continue; if (x < lo) lo = x; if (x > hi) hi = x; }
    if (!Number.isFinite(lo)) return;
    if (hi - lo < 1e-9) { hi += 0.5; lo -= 0.5; }
    g.fillText(`${hi.toPrecision(6)} ${st.unit}`, c.width - 110, y0 + 13);
    g.fillText(`${lo.toPrecision(6)} ${st.unit}`, c.width - 110, y0 + strip - 4);
    st.cols.forEach((col, j) => {
      g.strokeStyle = COLOURS[j % COLOURS.length]; g.beginPath();
      let pen = false;
      for (const [t, v] of h) {
        const val = v[col];
        if (!Number.isFinite(val)) { pen = false; continue; }  // a gap (azimuth at zero tilt)
        const x = (t - t0) / PLOT_SECONDS * c.width, y = y0 + strip - 4 - (val - lo) / (hi - lo) * (strip - 34);
        if (pen) g.lineTo(x, y); else g.moveTo(x, y);
        pen = true;
      }
      g.stroke();
    });
  });
  $("plot-units").textContent = "each strip holds one unit; its traces are named in their colours";
}
window.hexapodPlotStrips = () => plotStrips().map((s) => ({ signal: s.name, label: s.label, unit: s.unit, traces: s.names }));

// ----------------------------------------------------------------------------------------- 3-D view
const cam = { az: -0.6, el: 0.35, zoom: 1.0 };
let drag = null;
$("scene").addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; });
window.addEventListener("pointerup", () => { drag = null; });
window.addEventListener("pointermove", (e) => {
  if (!drag) return;
  cam.az += (e.clientX - drag[0]) * 0.01; cam.el = Math.max(-1.4, Math.min(1.4, cam.el + (e.clientY - drag[1]) * 0.01));
  drag = [e.clientX, e.clientY]; if (hc.last) drawScene(hc.last);
});
$("scene").addEventListener("wheel", (e) => { e.preventDefault(); cam.zoom *= e.deltaY > 0 ? 0.9 : 1.1; if (hc.last) drawScene(hc.last); });

function project(p, c) {
  // orbit camera around (0, 0, 0.6 m), perspective from 4 m
  const [x, y, z] = [p[0], p[1], p[2] - 0.6];
  const ca = Math.cos(cam.az), sa = Math.sin(cam.az), ce = Math.cos(cam.el), se = Math.sin(cam.el);
  const xr = ca * x - sa * y, yr = sa * x + ca * y;
  const depth = yr * ce + z * se, up = -yr * se + z * ce;
  const f = 560 * cam.zoom / (4 - depth);
  return [c.width / 2 + f * xr, c.height / 2 - f * up];
}
function strokeColour(u) {
  const m = Math.min(1, Math.abs(2 * u - 1));  // 0 at mid-stroke, 1 at an end
  return `hsl(${(1 - m) * 120}, 80%, 40%)`;
}
function polygon(g, c, pts, fill, stroke) {
  g.beginPath();
  pts.forEach((p, i) => { const [x, y] = project(p, c); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
  g.closePath(); g.fillStyle = fill; g.fill(); g.strokeStyle = stroke; g.stroke();
}
function drawScene(s) {
  const c = $("scene"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  g.lineWidth = 1;
  // base frame axes, 300 mm
  [[1, 0, 0, "#d62728"], [0, 1, 0, "#2ca02c"], [0, 0, 1, "#1f77b4"]].forEach(([x, y, z, col]) => {
    const a = project([0, 0, 0], c), b = project([0.3 * x, 0.3 * y, 0.3 * z], c);
    g.strokeStyle = col; g.beginPath(); g.moveTo(...a); g.lineTo(...b); g.stroke();
  });
  if (!s.base_joints_m) return;
  polygon(g, c, s.base_joints_m, "rgba(90,100,112,0.25)", "#5a6470");
  if (!s.platform_joints_m) { g.fillStyle = "#8a2020"; g.fillText("no FK solution for the measured legs", 10, 20); return; }
  g.lineWidth = 5;
  s.base_joints_m.forEach((a, i) => {
    const pa = project(a, c), pb = project(s.platform_joints_m[i], c);
    g.strokeStyle = strokeColour(s.stroke_used[i]); g.beginPath(); g.moveTo(...pa); g.lineTo(...pb); g.stroke();
    g.fillStyle = "#1d232b"; g.font = "11px sans-serif"; g.fillText(`${i + 1}`, pa[0] + 4, pa[1] + 12);
  });
  g.lineWidth = 1.5;
  polygon(g, c, s.platform_joints_m, "rgba(31,119,180,0.30)", "#1f4f7a");
}

// ----------------------------------------------------------------------------------------- rendering
function legsTable(s) {
  const t = $("legs");
  while (t.rows.length < 7) {
    const r = t.insertRow(); for (let j = 0; j < 6; j++) r.insertCell();
    r.cells[0].textContent = `leg_${t.rows.length - 1}`;
  }
  const d = s.driver || {};
  for (let i = 0; i < 6; i++) {
    const r = t.rows[i + 1], u = s.stroke_used ? s.stroke_used[i] : null;
    r.cells[1].textContent = s.legs_m ? fmt(s.legs_m[i] * 1000, 3) : "-";
    r.cells[2].innerHTML = u === null ? "-" :
      `<span class="bar"><i style="width:${Math.max(0, Math.min(1, u)) * 100}%;background:${strokeColour(u)}"></i></span> ${fmt(u * 100, 1)} %`;
    r.cells[3].textContent = s.stroke_margin_m ? fmt(s.stroke_margin_m[i] * 1000, 1) : "-";
    r.cells[4].textContent = d.tracking_error_m ? fmt(d.tracking_error_m[i] * 1e6, 2) : "-";
    r.cells[5].textContent = d.motor_force_n ? fmt(d.motor_force_n[i], 0) : "-";
  }
}
function messages(list, id) {
  const ol = $(id);
  ol.innerHTML = "";
  for (const m of list.slice().reverse()) {
    const li = document.createElement("li");
    li.textContent = m.text; if (m.level && m.level !== "info") li.className = "warn";
    ol.appendChild(li);
  }
}
function render(s) {
  const p = s.pose;
  $("geometry").textContent = `${s.geometry}${s.calibrated ? " (calibrated)" : ""}`;
  $("frame-id").textContent = `(${s.base_frame})`;
  $("access").textContent = s.read_only ? "read-only" : (s.needs_token ? (token ? "token set" : "NO TOKEN: view only") : "local");
  $("pose-x").textContent = p ? fmt(p.position_m[0] * 1000, 3) : "-";
  $("pose-y").textContent = p ? fmt(p.position_m[1] * 1000, 3) : "-";
  $("pose-z").textContent = p ? fmt(p.position_m[2] * 1000, 3) : "-";
  $("pose-phi").textContent = p ? fmt(p.tt_rad[0] * DEG, 3) : "-";
  $("pose-theta").textContent = p ? fmt(p.tt_rad[1] * DEG, 3) : "-";
  $("pose-sigma").textContent = p ? fmt(p.tt_rad[2] * DEG, 3) : "-";
  legsTable(s);
  const d = s.driver;
  if (d) {
    $("drv-state").textContent = `${d.state} (${d.lifecycle})${d.moving ? ", moving" : ""}`;
    $("drv-fault").textContent = d.fault || "none";
    $("drv-rate").textContent = `${fmt(d.servo_rate_hz, 0)} Hz`;
    $("drv-jitter").textContent = `${fmt(d.jitter_p99_s * 1000, 3)} / ${fmt(d.jitter_max_s * 1000, 3)} ms`;
    $("drv-track").textContent = `${fmt(d.max_tracking_error_m * 1e6, 1)} µm since enable`;
    $("drv-traj").textContent = ["none", "queued", "running", "done", "aborted"][d.trajectory_state] +
      (d.trajectory_message ? `: ${d.trajectory_message}` : "");
  }
  const g = s.guard;
  if (g) {
    $("guard-state").textContent = g.forwarding ? "forwarding" : "STOPPED";
    $("guard-state").style.color = g.forwarding ? "#1f7a3a" : "#c8102e";
    $("guard-reason").textContent = g.reason || "-";
    $("guard-counts").textContent = `${g.forwarded} / ${g.refused}`;
  }
  if (s.jog) {
    const j = s.jog;
    const txt = j.active ? `jog ${j.label}: ${fmt(j.travelled, 2)} of at most ${fmt(j.limit, 2)} ${j.unit}` +
      (j.boundary_reason ? ` (boundary: ${j.boundary_reason})` : "") : `jog ${j.label}: ${j.outcome}`;
    $("jog-status").textContent = txt;
    $("jog-status").classList.toggle("warn", !!j.boundary_reason);
  }
  if (s.goal) $("goto-status").textContent = `go-to: ${s.goal}`;
  const cal = s.calibration || {};
  drawSteps(cal.steps);
  $("cal-status").textContent = cal.running ? `running: ${cal.running}` : "idle";
  const ev = cal.events || [];
  messages(ev.map((e) => ({ text: `${e.step} ${e.event} ${e.index}/${e.total} ${e.message}`,
    level: e.event === "failed" ? "warn" : "info" })), "cal-events");
  messages(Object.entries(cal.results || {}).map(([k, r]) => ({ text: `${k}: ${r.ok ? "" : "FAILED: "}${r.message}`,
    level: r.ok ? "info" : "warn" })), "cal-results");
  const tr = s.tracker || {};
  $("trk-station").textContent = tr.station || "-";
  // registered: by the newest of the registration step's answer and the last measurement's own flag
  const reg = (cal.results || {}).register_station;
  const lastT = tr.last ? tr.last.t : -Infinity;
  let registered = tr.registered === undefined ? "-" : (tr.registered ? "yes" : "no");
  if (reg && reg.t > lastT) registered = reg.ok ? "yes" : "no";
  $("trk-registered").textContent = registered;
  $("trk-count").textContent = tr.measurements;
  $("trk-last").textContent = tr.last ? `${tr.last.name}${tr.last.valid ? "" : " (invalid: " + tr.last.message + ")"}` : "-";
  const rec = s.recording;
  $("rec-status").textContent = !rec ? "not recording" : (rec.state === "starting"
    ? `starting the recorder for ${rec.path} ...` : `${rec.state}: ${rec.path} (${rec.published_topics.filter(t => rec.recording_topics.includes(t)).length} of ${rec.published_topics.length} topics with a publisher`
      + (rec.complete ? ", all recorded" : "") + (rec.absent_topics.length ? `; no publisher: ${rec.absent_topics.join(", ")}` : "") + ")");
  operatorPanel(s.operator_prompt);
  messages(s.messages || [], "messages");
  initSignals(Object.keys(s.signals || {}));
  recordHistory(s.signals);
  drawScene(s);
  if (!$("view-daq").classList.contains("hidden")) drawPlot();
}

// ----------------------------------------------------------------------------------------- operator source
async function importText(text) { return post("tracker_paste", { text }, "op-status"); }
$("op-file").addEventListener("change", async (e) => {
  const f = e.target.files[0]; if (!f) return;
  await importText(await f.text()); e.target.value = "";
});
$("op-drop").addEventListener("dragover", (e) => e.preventDefault());
$("op-drop").addEventListener("drop", async (e) => {
  e.preventDefault(); const f = e.dataTransfer.files[0]; if (f) await importText(await f.text());
});
$("op-paste-go").addEventListener("click", async () => {
  const out = await importText($("op-paste").value); if (out.ok) $("op-paste").value = "";
});
$("op-abort").addEventListener("click", () => post("tracker_abort", {}, "op-status"));
function operatorPanel(op) {
  const body = $("op-targets").querySelector("tbody");
  if (!op || !op.active) {
    $("op-prompt").textContent = "no request waiting"; body.innerHTML = ""; hc.prompt = op || null; return;
  }
  hc.prompt = op;
  const where = op.index ? `, pose ${op.index} of ${op.total} (${op.label})` : (op.label ? ` (${op.label})` : "");
  $("op-prompt").textContent = `${op.step || "measure"}${where}: measure ${op.targets.length} targets, ` +
    `${op.repeats} shot(s) each; expected positions in the ${op.frame} frame; waiting ${fmt(op.elapsed_s, 0)} s of ` +
    `${fmt(op.timeout_s, 0)} s`;
  const key = JSON.stringify(op.targets.map((t) => [t.name, t.status])) + op.request_id;
  if (body.dataset.key === key) return;
  body.dataset.key = key; body.innerHTML = "";
  for (const t of op.targets) {
    const tr = document.createElement("tr"); tr.dataset.target = t.name;
    const e = t.expected_tracker_mm || t.expected_base_mm || [NaN, NaN, NaN];
    for (const v of [t.name, t.status + (t.error ? `: ${t.error}` : ""), fmt(e[0], 1), fmt(e[1], 1), fmt(e[2], 1)]) {
      const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
    }
    const td = document.createElement("td");
    for (const [label, cmd] of [["skip", "tracker_skip"], ["again", "tracker_again"]]) {
      const b = document.createElement("button"); b.textContent = label; b.className = `op-${label}`;
      b.addEventListener("click", () => post(cmd, { target: t.name }, "op-status")); td.appendChild(b);
    }
    tr.appendChild(td); body.appendChild(tr);
  }
}

// ----------------------------------------------------------------------------------------- link
let pending = null;
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("link").textContent = "live"; $("link").className = "badge on"; };
  ws.onclose = () => { $("link").textContent = "disconnected"; $("link").className = "badge off"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const first = pending === null;
    pending = JSON.parse(ev.data);
    if (first) requestAnimationFrame(draw);
  };
}
function draw() {
  const s = pending; pending = null;
  if (!s) return;
  render(s);
  hc.last = s; hc.updates += 1; hc.drawnSeq = s.seq;
  if (s.stamp && s.stamp !== hc.lastStamp) {  // the latency of new data only (at rest the legs repeat)
    hc.lastStamp = s.stamp;
    const lat = Date.now() / 1000 - s.stamp;
    hc.latencies.push(lat); if (hc.latencies.length > 5000) hc.latencies.shift();
    const sorted = hc.latencies.slice(-200).sort((a, b) => a - b);
    $("latency").textContent = `${fmt(sorted[Math.floor(sorted.length / 2)] * 1000, 0)} ms (median of the last ${sorted.length})`;
  }
  $("updates").textContent = hc.updates;
}
connect();
