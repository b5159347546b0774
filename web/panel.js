// linelander pilot panel: no framework, no remote asset. One WebSocket (reconnecting),
// a few fetches. Everything shown comes from the companion's Snapshot.
"use strict";

const STALE_MS = 600;          // no message for this long: the data is shown as stale
const TRACK_S = 15;            // seconds of drone track drawn
const $ = (id) => document.getElementById(id);

let strategy = "TSLS";
let state = null;
let lastRx = 0;
let ws = null;
let backoffMs = 250;
let geometry = null;
let successGrid = null;
let gridFetchedAt = 0;
const track = [];

// ---- HTTP ---------------------------------------------------------------------------------
async function api(method, path, body) {
  // the custom header is the CSRF guard: a cross-site page cannot send it
  const opts = { method, headers: { "X-Linelander-Panel": "1" }, credentials: "same-origin" };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  if (r.status === 401 && path !== "/api/login") { showLogin(); }
  return r;
}

// ---- login --------------------------------------------------------------------------------
function showLogin(msg) {
  if (ws) { ws.onclose = null; ws.close(); ws = null; }
  $("panel").hidden = true;
  $("login").hidden = false;
  $("login-error").textContent = msg || "";
  $("token").focus();
}

async function showPanel() {
  $("login").hidden = true;
  $("panel").hidden = false;
  const g = await api("GET", "/api/geometry");
  if (g.ok) { geometry = await g.json(); }
  connect();
}

$("login-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const r = await api("POST", "/api/login", { token: $("token").value });
  if (r.ok) { $("token").value = ""; showPanel(); return; }
  if (r.status === 429) {
    const wait = r.headers.get("Retry-After") || "?";
    $("login-error").textContent = `Too many wrong tokens: wait ${wait} s`;
  } else {
    $("login-error").textContent = "Wrong token";
  }
});

// ---- the state stream ---------------------------------------------------------------------
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${proto}//${location.host}/ws/state`);
  ws.onopen = () => { backoffMs = 250; };
  ws.onmessage = (ev) => {
    lastRx = performance.now();
    state = JSON.parse(ev.data);
    render();
  };
  ws.onclose = async (ev) => {
    ws = null;
    const r = await fetch("/api/session", { credentials: "same-origin" }).catch(() => null);
    if (r && r.status === 401) { showLogin("Session ended: log in again"); return; }
    setTimeout(connect, backoffMs);
    backoffMs = Math.min(backoffMs * 2, 4000);
  };
}

// A beep when the data goes stale (the page's own timer: the server cannot tell us).
let audio = null;
let wasStale = false;
document.addEventListener("pointerdown", () => {
  if (!audio && window.AudioContext) { audio = new AudioContext(); }
}, { once: true });
function beep() {
  if (!audio) { return; }
  const o = audio.createOscillator(), g = audio.createGain();
  o.frequency.value = 880; g.gain.value = 0.3;
  o.connect(g); g.connect(audio.destination);
  o.start(); o.stop(audio.currentTime + 0.4);
}

setInterval(() => {
  const stale = !state || performance.now() - lastRx > STALE_MS;
  if (stale && !wasStale && state && !$("panel").hidden) { beep(); }
  wasStale = stale;
  $("stale").hidden = !stale || $("panel").hidden;
  if (stale && state) {
    const age = ((performance.now() - lastRx) / 1000).toFixed(1);
    $("stale").textContent = `NO LIVE DATA (${age} s) — reconnecting`;
  }
  document.body.classList.toggle("is-stale", stale);
}, 200);

// ---- rendering ----------------------------------------------------------------------------
const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
const fmtVal = (v) => (typeof v === "number" ? fmt(v, 2) : v === null ? "—" : String(v));

function setBad(id, bad) { $(id).classList.toggle("bad", bad); }

function renderList(el, items, line) {
  el.replaceChildren(...items.map((it) => {
    const li = document.createElement("li");
    li.className = it.passed ? "pass" : "fail";
    const mark = document.createElement("span");
    mark.className = "mark";
    mark.textContent = it.passed ? "✔" : "✖";
    const text = document.createElement("span");
    text.textContent = line(it);
    li.append(mark, text);
    return li;
  }));
}

function render() {
  const s = state;
  $("phase").textContent = s.phase;
  $("activity").textContent = s.activity + (s.strategy ? ` · ${s.strategy}` : "");
  $("reason").textContent = s.alert ? `⚠ ${s.alert}` : (s.reason_text || s.reason);
  renderList($("checklist"), s.checklist,
    (i) => `${i.text} (${fmtVal(i.value)} / ${fmtVal(i.limit)})`);
  // during a landing the live gate matters, not the start checklist
  const idleNow = s.activity === "idle";
  $("checklist-title").hidden = !idleNow;
  $("checklist").hidden = !idleNow;
  $("gate-title").hidden = s.gate.length === 0;
  $("decision").textContent = s.last_decision || "—";
  renderList($("gate"), s.gate,
    (g) => `${g.label}: ${fmt(g.value, 3)} ≤ ${fmt(g.limit, 3)} ${g.unit}, held ${fmt(g.held_s, 1)} s`);

  const w = s.wind;
  $("wind").textContent = w.used_m_s === null ? "no estimate" :
    `${fmt(w.used_m_s * 3.6, 1)} km/h (max ${fmt(w.limit_m_s * 3.6, 0)})`;
  setBad("ro-wind", w.used_m_s === null || w.used_m_s > w.limit_m_s);
  const l = s.links;
  const hbOk = l.mavlink_connected && l.heartbeat_age_s !== null && l.heartbeat_age_s < 1.5;
  $("mav").textContent = `${l.mode} ${l.armed ? "armed" : "disarmed"} · hb ${fmt(l.heartbeat_age_s, 1)} s`;
  setBad("ro-mav", !hbOk);
  $("mqtt").textContent = l.mqtt_connected ? (l.publisher_online === false ? "LiDAR offline" : "OK") : "DOWN";
  setBad("ro-mqtt", !l.mqtt_connected || l.publisher_online === false);
  const cableOk = l.cable_age_s !== null && l.cable_age_s < 0.5 && s.pose.valid;
  $("cable").textContent = l.cable_age_s === null ? "none" : `${Math.round(l.cable_age_s * 1000)} ms`;
  setBad("ro-cable", !cableOk);
  const p = s.pose;
  $("pose").textContent = p.y_m === null ? "no cable pose" :
    `y ${fmt(p.y_m)} m  h ${fmt(p.h_m)} m  yaw err ${fmt(p.yaw_err_rad * 57.2958, 1)}°` +
    (p.conductor_id === null ? "" : `  conductor ${p.conductor_id}`) + (p.contact ? "  CONTACT" : "");
  const sp = s.setpoint;
  $("sp").textContent = sp.streaming ? sp.vel_body_m_s.map((v) => fmt(v, 2)).join(" ") : "not streaming";

  const est = s.success.find((e) => e.strategy === strategy);
  const box = $("gonogo-box");
  box.classList.remove("go", "nogo", "maybe");
  if (!est || est.probability === null) {
    $("gonogo").textContent = "—";
    $("gonogo-ci").textContent = "no data for this state / wind";
  } else {
    $("gonogo").textContent = `${Math.round(est.probability * 100)} %`;
    $("gonogo-ci").textContent = `95 % CI ${Math.round(est.low * 100)}–${Math.round(est.high * 100)} %` +
      (est.extrapolated ? " · extrapolated" : "") + (est.placeholder ? " · PLACEHOLDER MAP" : "");
    box.classList.add(est.low >= 0.8 ? "go" : est.probability < 0.5 ? "nogo" : "maybe");
  }

  const idle = s.activity === "idle";
  $("slider").classList.toggle("disabled", !idle);

  const now = s.t_s;
  if (s.pose.y_m !== null && s.pose.h_m !== null) { track.push([now, s.pose.y_m, s.pose.h_m]); }
  while (track.length && track[0][0] < now - TRACK_S) { track.shift(); }
  const wind = w.used_m_s;
  if (performance.now() - gridFetchedAt > 2000) { gridFetchedAt = performance.now(); fetchGrid(wind); }
  draw();
}

async function fetchGrid(wind) {
  const q = wind === null ? "" : `&wind_m_s=${Math.max(0, wind).toFixed(3)}`;
  const r = await api("GET", `/api/success-map?strategy=${strategy}${q}`);
  if (r.ok) { successGrid = await r.json(); }
}

// ---- the y–z view -------------------------------------------------------------------------
function draw() {
  const c = $("yz");
  const dpr = window.devicePixelRatio || 1;
  const W = Math.max(100, c.clientWidth), H = Math.max(100, c.clientHeight);
  if (c.width !== Math.round(W * dpr) || c.height !== Math.round(H * dpr)) {
    c.width = Math.round(W * dpr); c.height = Math.round(H * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, W, H);
  const Y0 = -2.3, Y1 = 2.3, H0 = -0.4, H1 = 3.2;
  const k = Math.min(W / (Y1 - Y0), H / (H1 - H0));
  const ox = W / 2, oy = H - (0 - H0) * k - (H - (H1 - H0) * k) / 2;
  const px = (y) => ox + y * k, py = (h) => oy - h * k;

  if (successGrid && successGrid.probability.length) {
    const ys = successGrid.y0_m, zs = successGrid.z0_m;
    const dy = ys.length > 1 ? ys[1] - ys[0] : 0.25, dz = zs.length > 1 ? zs[1] - zs[0] : 0.25;
    successGrid.probability.forEach((row, iz) => row.forEach((p, iy) => {
      if (p === null) { return; }
      g.fillStyle = `hsla(${Math.round(120 * p)}, 85%, 45%, 0.45)`;
      g.fillRect(px(ys[iy] - dy / 2), py(zs[iz] + dz / 2), dy * k + 0.5, dz * k + 0.5);
    }));
  }
  g.strokeStyle = "#888"; g.lineWidth = 1; g.font = "14px sans-serif"; g.fillStyle = "#000";
  for (let y = -2; y <= 2; y += 1) { g.beginPath(); g.moveTo(px(y), py(H0)); g.lineTo(px(y), py(H1)); g.stroke(); g.fillText(`${y} m`, px(y) + 2, py(H0) - 4); }
  for (let h = 0; h <= 3; h += 1) { g.beginPath(); g.moveTo(px(Y0), py(h)); g.lineTo(px(Y1), py(h)); g.stroke(); g.fillText(`${h} m`, px(Y0) + 2, py(h) - 3); }
  if (geometry) {
    const G = geometry;
    g.setLineDash([8, 6]); g.lineWidth = 2; g.strokeStyle = "#003d99";
    g.strokeRect(px(G.ready_y_min_m), py(G.ready_h_max_m), (G.ready_y_max_m - G.ready_y_min_m) * k, (G.ready_h_max_m - G.ready_h_min_m) * k);
    g.setLineDash([]); g.lineWidth = 3; g.strokeStyle = "#7a00a8";
    g.strokeRect(px(G.zone_y_min_m), py(G.zone_h_max_m), (G.zone_y_max_m - G.zone_y_min_m) * k, (G.zone_h_max_m - G.zone_h_min_m) * k);
    g.fillStyle = "#7a00a8"; g.fillText("target zone", px(G.zone_y_max_m) + 4, py(G.zone_h_max_m) + 12);
    g.strokeStyle = "#005c12";
    g.strokeRect(px(-G.legs_half_width_m), py(G.legs_mouth_h_m), 2 * G.legs_half_width_m * k, (G.legs_mouth_h_m - G.legs_top_h_m) * k);
    g.fillStyle = "#005c12"; g.fillText("legs zone", px(G.legs_half_width_m) + 4, py(G.legs_mouth_h_m) + 12);
  }
  g.fillStyle = "#000"; g.beginPath(); g.arc(px(0), py(0), Math.max(5, (geometry ? geometry.cable_radius_m : 0.015) * k), 0, 2 * Math.PI); g.fill();
  g.fillText("conductor", px(0) + 10, py(0) + 16);
  if (track.length > 1) {
    g.strokeStyle = "#333"; g.lineWidth = 2; g.beginPath();
    track.forEach(([, y, h], i) => (i ? g.lineTo(px(y), py(h)) : g.moveTo(px(y), py(h))));
    g.stroke();
  }
  const last = track[track.length - 1];
  if (last && state && state.pose.valid) {
    const [, y, h] = last;
    g.fillStyle = "#ff6a00"; g.strokeStyle = "#000"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(px(y), py(h) - 14); g.lineTo(px(y) + 14, py(h) + 10); g.lineTo(px(y) - 14, py(h) + 10); g.closePath(); g.fill(); g.stroke();
  }
}
window.addEventListener("resize", () => state && draw());

// ---- strategy, slide to confirm, abort ----------------------------------------------------
document.querySelectorAll(".strat").forEach((b) => b.addEventListener("click", () => {
  strategy = b.dataset.strategy;
  document.querySelectorAll(".strat").forEach((o) => {
    o.classList.toggle("selected", o === b); o.setAttribute("aria-pressed", String(o === b));
  });
  gridFetchedAt = 0;
}));

(function slider() {
  const track = $("slider"), thumb = $("thumb");
  let startX = null, x = 0;
  const max = () => track.clientWidth - thumb.offsetWidth - 6;
  const place = (v) => { x = Math.max(0, Math.min(max(), v)); thumb.style.left = `${x}px`; };
  thumb.addEventListener("pointerdown", (ev) => {
    if (!state || state.activity !== "idle") { return; }
    startX = ev.clientX - x; thumb.setPointerCapture(ev.pointerId);
  });
  thumb.addEventListener("pointermove", (ev) => { if (startX !== null) { place(ev.clientX - startX); } });
  const release = async () => {
    if (startX === null) { return; }
    startX = null;
    const done = x >= max() - 4;
    place(0);
    if (!done) { return; }
    $("start-msg").textContent = `starting ${strategy} …`;
    const r = await api("POST", "/api/landing/start", { strategy });
    const body = r.ok ? await r.json() : null;
    $("start-msg").textContent = !body ? `start failed (${r.status})` :
      body.accepted ? `${body.strategy} started` : `refused: ${body.reasons.join("; ")}`;
  };
  thumb.addEventListener("pointerup", release);
  thumb.addEventListener("pointercancel", () => { startX = null; place(0); });
})();

async function abort() {
  const r = await api("POST", "/api/landing/abort");
  const body = r.ok ? await r.json() : null;
  $("start-msg").textContent = body ? `ABORT: ${body.text}` : `abort failed (${r.status})`;
}
$("abort").addEventListener("pointerdown", (ev) => { ev.preventDefault(); abort(); });
$("abort").addEventListener("click", (ev) => { if (ev.detail === 0) { abort(); } });

// ---- start --------------------------------------------------------------------------------
fetch("/api/session", { credentials: "same-origin" })
  .then((r) => (r.ok ? showPanel() : showLogin()))
  .catch(() => showLogin("companion unreachable"));
