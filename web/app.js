// sitetrack dashboard: plain Canvas and DOM, no framework, nothing fetched from elsewhere.
// Data: the live stream (SSE /api/v1/stream) while following live; the history
// endpoint (/api/v1/tracks) while scrubbed back; /api/v1/heatmap and /api/v1/alerts.
// Site frame: x to the right, y up, metres.
"use strict";

const TRAIL_SECONDS = 10;
const HISTORY_SECONDS = 600;

const state = {
  mode: "live",            // "live" or "history"
  historyAt: null,         // ns, the instant shown while in history
  tracks: new Map(),       // id -> site track JSON (what is shown)
  liveTracks: new Map(),   // id -> latest live track
  trails: new Map(),       // id -> [{x, y, t}] (live)
  historyTrails: new Map(),
  robots: [],
  alerts: new Map(),       // "track/robot/started" -> alert JSON
  selected: null,
  view: { cx: 5.25, cy: 5.25, scale: 40 },
  heatmap: null,
  sort: { key: "id", asc: true },
  frameTimes: [],
  events: 0,
  connected: false,
};
window.sitetrack = state; // for tests and debugging

const $ = (id) => document.getElementById(id);
const canvas = $("map");
const ctx = canvas.getContext("2d");

// ---------------------------------------------------------------- time

const nowNs = () => Date.now() * 1e6;
const fmtTime = (ns) => new Date(ns / 1e6).toLocaleTimeString([], { hour12: false });
const ago = (ns) => {
  if (ns == null) return "never";
  const s = Math.max(0, (nowNs() - ns) / 1e9);
  return s < 60 ? `${s.toFixed(1)} s ago` : `${Math.round(s / 60)} min ago`;
};
const rfc3339 = (ns) => new Date(ns / 1e6).toISOString();

// ---------------------------------------------------------------- live stream

function setLiveTracks(list) {
  const seen = new Set();
  const t = nowNs();
  for (const tr of list) {
    seen.add(tr.id);
    state.liveTracks.set(tr.id, tr);
    let trail = state.trails.get(tr.id);
    if (!trail) state.trails.set(tr.id, (trail = []));
    const last = trail[trail.length - 1];
    if (!last || Math.hypot(last.x - tr.x, last.y - tr.y) > 0.02 || tr.stamp_ns - last.t > 5e8) trail.push({ x: tr.x, y: tr.y, t: tr.stamp_ns });
  }
  for (const id of [...state.liveTracks.keys()]) if (!seen.has(id)) state.liveTracks.delete(id);
  for (const [id, trail] of state.trails) {
    while (trail.length && t - trail[0].t > TRAIL_SECONDS * 1e9) trail.shift();
    if (!trail.length && !seen.has(id)) state.trails.delete(id);
  }
  if (state.mode === "live") state.tracks = new Map(state.liveTracks);
}

function alertKey(a) { return `${a.track_id}/${a.robot_id}/${a.started_ns}`; }

function addAlert(a) {
  state.alerts.set(alertKey(a), a);
  if (state.alerts.size > 200) {
    const oldest = [...state.alerts.values()].filter((x) => !x.active).sort((p, q) => p.started_ns - q.started_ns)[0];
    if (oldest) state.alerts.delete(alertKey(oldest));
  }
  renderAlerts();
}

function connect() {
  const es = new EventSource("/api/v1/stream");
  es.onopen = () => { state.connected = true; renderConnection(); };
  es.onerror = () => { state.connected = false; renderConnection(); };
  es.addEventListener("snapshot", (e) => {
    const s = JSON.parse(e.data);
    state.liveTracks.clear();
    setLiveTracks(s.tracks);
    state.robots = s.robots;
    for (const a of s.alerts) addAlert(a);
    renderRobots();
  });
  es.addEventListener("tracks", (e) => {
    state.events++;
    setLiveTracks(JSON.parse(e.data).tracks);
  });
  es.addEventListener("robots", (e) => { state.robots = JSON.parse(e.data); renderRobots(); });
  es.addEventListener("alert", (e) => addAlert(JSON.parse(e.data)));
}

function renderConnection() {
  const c = $("connection");
  c.textContent = state.connected ? "live stream connected" : "live stream lost — retrying";
  c.className = "badge " + (state.connected ? "ok" : "bad");
}

// ---------------------------------------------------------------- history (time bar)

let historyRequest = 0;
async function showHistory(atNs) {
  const req = ++historyRequest;
  state.mode = "history";
  state.historyAt = atNs;
  $("pause").disabled = true;
  $("follow").disabled = false;
  const status = $("timebar-status");
  status.dataset.mode = "history";
  status.textContent = `loading ${fmtTime(atNs)}…`;
  const from = rfc3339(atNs - TRAIL_SECONDS * 1e9);
  const to = rfc3339(atNs);
  let items = [];
  let cursor = null;
  try {
    do {
      const url = `/api/v1/tracks?from=${encodeURIComponent(from)}&to=${encodeURIComponent(to)}&limit=5000` + (cursor ? `&cursor=${cursor}` : "");
      const page = await (await fetch(url)).json();
      items = items.concat(page.items || []);
      cursor = page.next_cursor;
    } while (cursor && items.length < 50000);
  } catch (err) {
    status.textContent = `history unavailable: ${err}`;
    return;
  }
  if (req !== historyRequest || state.mode !== "history") return;
  const latest = new Map();
  const trails = new Map();
  for (const t of items) {
    latest.set(t.id, t);
    if (!trails.has(t.id)) trails.set(t.id, []);
    trails.get(t.id).push({ x: t.x, y: t.y, t: t.stamp_ns });
  }
  // Tracks not updated in the last second before the instant had ended by then.
  for (const [id, t] of latest) if (atNs - t.stamp_ns > 1e9) latest.delete(id);
  state.tracks = latest;
  state.historyTrails = trails;
  status.textContent = `history ${fmtTime(atNs)} — ${latest.size} tracks`;
  status.dataset.loadedTracks = String(latest.size);
  status.dataset.loadedUpdates = String(items.length);
  renderTable();
}

function followLive() {
  state.mode = "live";
  state.historyAt = null;
  historyRequest++;
  $("scrub").value = 0;
  $("pause").disabled = false;
  $("follow").disabled = true;
  const status = $("timebar-status");
  status.dataset.mode = "live";
  status.textContent = "live";
  state.tracks = new Map(state.liveTracks);
  renderTable();
}

$("pause").addEventListener("click", () => showHistory(nowNs()));
$("follow").addEventListener("click", followLive);
let scrubTimer = null;
$("scrub").addEventListener("input", () => {
  const back = -Number($("scrub").value);
  if (back === 0 && state.mode === "live") return;
  clearTimeout(scrubTimer);
  scrubTimer = setTimeout(() => showHistory(nowNs() - back * 1e9), 120);
});

// ---------------------------------------------------------------- heatmap

async function loadHeatmap() {
  if (!$("heatmap-on").checked) { state.heatmap = null; $("heatmap-status").textContent = ""; return; }
  const seconds = Number($("heatmap-range").value);
  const to = state.mode === "history" ? state.historyAt : nowNs();
  const url = `/api/v1/heatmap?from=${encodeURIComponent(rfc3339(to - seconds * 1e9))}&to=${encodeURIComponent(rfc3339(to))}&cell_m=0.5&label=person`;
  try {
    state.heatmap = await (await fetch(url)).json();
    $("heatmap-status").textContent = `${state.heatmap.counts.filter((c) => c > 0).length} cells`;
  } catch (err) {
    $("heatmap-status").textContent = `heatmap unavailable: ${err}`;
  }
}
$("heatmap-on").addEventListener("change", loadHeatmap);
$("heatmap-range").addEventListener("change", loadHeatmap);
setInterval(() => { if ($("heatmap-on").checked) loadHeatmap(); }, 10000);

// ---------------------------------------------------------------- map

function resize() {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, Math.round(r.width * dpr));
  canvas.height = Math.max(1, Math.round(r.height * dpr));
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
}
window.addEventListener("resize", resize);

function toScreen(x, y) {
  const r = canvas.getBoundingClientRect();
  const v = state.view;
  return [(x - v.cx) * v.scale + r.width / 2, r.height / 2 - (y - v.cy) * v.scale];
}
state.toScreen = (x, y) => toScreen(x, y);

function toSite(px, py) {
  const r = canvas.getBoundingClientRect();
  const v = state.view;
  return [(px - r.width / 2) / v.scale + v.cx, (r.height / 2 - py) / v.scale + v.cy];
}

function fit() {
  const pts = [];
  for (const r of state.robots) if (r.pose) pts.push([r.pose.x, r.pose.y]);
  for (const t of state.tracks.values()) pts.push([t.x, t.y]);
  if (!pts.length) return;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs) - 2, Math.max(...xs) + 2, Math.min(...ys) - 2, Math.max(...ys) + 2];
  const r = canvas.getBoundingClientRect();
  state.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale: Math.max(5, Math.min(r.width / (x1 - x0), r.height / (y1 - y0))) };
}
$("fit").addEventListener("click", fit);

let drag = null;
canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, moved: false }; canvas.style.cursor = "grabbing"; });
window.addEventListener("mouseup", (e) => {
  if (drag && !drag.moved && e.target === canvas) pick(e.offsetX, e.offsetY);
  drag = null;
  canvas.style.cursor = "grab";
});
canvas.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
  if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
  state.view.cx -= dx / state.view.scale;
  state.view.cy += dy / state.view.scale;
  drag.x = e.offsetX; drag.y = e.offsetY;
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const [sx, sy] = toSite(e.offsetX, e.offsetY);
  const k = Math.exp(-e.deltaY * 0.0015);
  state.view.scale = Math.min(400, Math.max(3, state.view.scale * k));
  const [nx, ny] = toSite(e.offsetX, e.offsetY);
  state.view.cx += sx - nx;
  state.view.cy += sy - ny;
}, { passive: false });

function pick(px, py) {
  let best = null, bestD = 14;
  for (const t of state.tracks.values()) {
    const [sx, sy] = toScreen(t.x, t.y);
    const d = Math.hypot(sx - px, sy - py);
    if (d < bestD) { best = t; bestD = d; }
  }
  select(best ? best.id : null);
}

function select(id) {
  state.selected = id;
  renderDetails();
  renderTable();
}

const labelColour = (l) => (l === "person" ? getCss("--person") : getCss("--other"));
const cssCache = {};
function getCss(name) {
  return cssCache[name] || (cssCache[name] = getComputedStyle(document.documentElement).getPropertyValue(name).trim());
}

function drawGrid(w, h) {
  const v = state.view;
  const step = v.scale > 60 ? 1 : v.scale > 15 ? 5 : 10;
  const [x0, y1] = toSite(0, 0), [x1, y0] = toSite(w, h);
  ctx.strokeStyle = "#1f242c";
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (let x = Math.floor(x0 / step) * step; x <= x1; x += step) { const [sx] = toScreen(x, 0); ctx.moveTo(sx, 0); ctx.lineTo(sx, h); }
  for (let y = Math.floor(y0 / step) * step; y <= y1; y += step) { const [, sy] = toScreen(0, y); ctx.moveTo(0, sy); ctx.lineTo(w, sy); }
  ctx.stroke();
  ctx.fillStyle = "#4a525d";
  ctx.font = "10px system-ui";
  const [ox, oy] = toScreen(0, 0);
  ctx.fillText("0,0", ox + 3, oy - 3);
  ctx.fillText(`${step} m grid`, 8, 14);
}

function drawHeatmap() {
  const hm = state.heatmap;
  if (!hm || !hm.max) return;
  const s = hm.cell_m * state.view.scale;
  for (let r = 0; r < hm.rows; r++) {
    for (let c = 0; c < hm.cols; c++) {
      const n = hm.counts[r * hm.cols + c];
      if (!n) continue;
      const [sx, sy] = toScreen(hm.origin[0] + c * hm.cell_m, hm.origin[1] + (r + 1) * hm.cell_m);
      ctx.fillStyle = `rgba(255, 80, 40, ${0.12 + 0.6 * Math.sqrt(n / hm.max)})`;
      ctx.fillRect(sx, sy, s + 0.5, s + 0.5);
    }
  }
}

function drawTrails() {
  const trails = state.mode === "live" ? state.trails : state.historyTrails;
  const tNow = state.mode === "live" ? nowNs() : state.historyAt;
  ctx.lineWidth = 2;
  for (const [id, trail] of trails) {
    const track = state.tracks.get(id);
    if (!track || trail.length < 2) continue;
    const colour = labelColour(track.label);
    for (let i = 1; i < trail.length; i++) {
      const age = (tNow - trail[i].t) / 1e9;
      const alpha = Math.max(0, 1 - age / TRAIL_SECONDS) * 0.7;
      if (alpha <= 0) continue;
      const [ax, ay] = toScreen(trail[i - 1].x, trail[i - 1].y);
      const [bx, by] = toScreen(trail[i].x, trail[i].y);
      ctx.strokeStyle = colour;
      ctx.globalAlpha = alpha;
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    }
  }
  ctx.globalAlpha = 1;
}

function drawAlerts() {
  const robotAt = new Map(state.robots.filter((r) => r.pose).map((r) => [r.robot_id, r.pose]));
  ctx.strokeStyle = getCss("--alert");
  ctx.setLineDash([5, 4]);
  ctx.lineWidth = 1.5;
  for (const a of state.alerts.values()) {
    if (!a.active) continue;
    const t = state.tracks.get(a.track_id), p = robotAt.get(a.robot_id);
    if (!t || !p) continue;
    const [ax, ay] = toScreen(t.x, t.y), [bx, by] = toScreen(p.x, p.y);
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
  }
  ctx.setLineDash([]);
}

function drawRobots() {
  for (const r of state.robots) {
    if (!r.pose) continue;
    const [sx, sy] = toScreen(r.pose.x, r.pose.y);
    const c = r.state === "online" ? getCss("--online") : r.state === "stale" ? getCss("--stale") : getCss("--offline");
    ctx.save();
    ctx.translate(sx, sy);
    ctx.rotate(-r.pose.yaw_rad);
    ctx.fillStyle = c;
    ctx.globalAlpha = r.state === "online" ? 1 : 0.55;
    ctx.beginPath(); ctx.moveTo(13, 0); ctx.lineTo(-8, 8); ctx.lineTo(-4, 0); ctx.lineTo(-8, -8); ctx.closePath(); ctx.fill();
    ctx.restore();
    ctx.fillStyle = c;
    ctx.font = "11px system-ui";
    ctx.fillText(`${r.robot_id}${r.state === "online" ? "" : " (" + r.state + ")"}`, sx + 10, sy + 16);
  }
}

function drawTracks() {
  const alerted = new Set([...state.alerts.values()].filter((a) => a.active).map((a) => a.track_id));
  ctx.font = "11px system-ui";
  for (const t of state.tracks.values()) {
    const [sx, sy] = toScreen(t.x, t.y);
    const radius = Math.max(4, (t.half_width_m || 0.25) * state.view.scale);
    const c = labelColour(t.label);
    if (alerted.has(t.id)) {
      ctx.fillStyle = "rgba(255, 77, 77, 0.25)";
      ctx.beginPath(); ctx.arc(sx, sy, radius + 9, 0, 2 * Math.PI); ctx.fill();
    }
    ctx.strokeStyle = c;
    ctx.fillStyle = c;
    ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(sx, sy, radius, 0, 2 * Math.PI);
    if (t.state === "moving") ctx.fill(); else ctx.stroke();
    if (t.state === "moving" && t.speed_mps > 0.05) {
      const [ex, ey] = toScreen(t.x + t.vx, t.y + t.vy);
      ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(ex, ey); ctx.stroke();
    }
    if (t.id === state.selected) {
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.arc(sx, sy, radius + 5, 0, 2 * Math.PI); ctx.stroke();
    }
    ctx.fillStyle = c;
    ctx.fillText(`${t.label} #${t.id}${t.state === "stationary" ? " (stopped)" : ""}`, sx + radius + 4, sy - radius - 2);
  }
}

let lastFrame = null;
let fitted = false;
function frame(ts) {
  if (lastFrame !== null) {
    state.frameTimes.push(ts - lastFrame);
    if (state.frameTimes.length > 2000) state.frameTimes.splice(0, 1000);
  }
  lastFrame = ts;
  const r = canvas.getBoundingClientRect();
  if (canvas.width !== Math.round(r.width * (window.devicePixelRatio || 1))) resize();
  if (!fitted && state.robots.some((x) => x.pose) && state.tracks.size) { fit(); fitted = true; }
  ctx.clearRect(0, 0, r.width, r.height);
  drawGrid(r.width, r.height);
  drawHeatmap();
  drawTrails();
  drawAlerts();
  drawRobots();
  drawTracks();
  canvas.dataset.robots = String(state.robots.filter((x) => x.pose).length);
  canvas.dataset.persons = String([...state.tracks.values()].filter((t) => t.label === "person").length);
  requestAnimationFrame(frame);
}

// ---------------------------------------------------------------- panels

function td(text, cls) {
  const e = document.createElement("td");
  e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

const byName = new Intl.Collator(undefined, { numeric: true });

function renderRobots() {
  const body = $("robots").tBodies[0];
  const robots = [...state.robots].sort((a, b) => byName.compare(a.robot_id, b.robot_id));
  body.replaceChildren(...robots.map((r) => {
    const tr = document.createElement("tr");
    tr.dataset.robot = r.robot_id;
    tr.dataset.state = r.state;
    const latency = r.latency_ms == null ? "–" : `${r.latency_ms.toFixed(0)} ms` + (r.pipeline_ms == null ? "" : ` (+${r.pipeline_ms.toFixed(1)})`);
    tr.append(
      td(r.robot_id),
      td(r.state, `state-${r.state}`),
      td(ago(r.last_seen_ns)),
      td(r.frame_rate_hz == null ? "–" : `${r.frame_rate_hz.toFixed(1)} Hz`),
      td(latency),
    );
    return tr;
  }));
  const sel = $("filter-robot");
  const have = new Set([...sel.options].map((o) => o.value));
  for (const r of robots) if (!have.has(r.robot_id)) sel.append(new Option(r.robot_id, r.robot_id));
}

function renderAlerts() {
  const list = [...state.alerts.values()].sort((a, b) => (b.active - a.active) || (b.started_ns - a.started_ns)).slice(0, 50);
  $("alerts").replaceChildren(...list.map((a) => {
    const li = document.createElement("li");
    li.className = a.active ? "active" : "";
    li.dataset.track = a.track_id;
    li.textContent = `${a.active ? "NOW" : fmtTime(a.started_ns)} worker #${a.track_id} within ${a.min_distance_m.toFixed(1)} m of ${a.robot_id}` +
      (a.active ? ` since ${fmtTime(a.started_ns)}` : ` for ${((a.ended_ns - a.started_ns) / 1e9).toFixed(0)} s`);
    li.addEventListener("click", () => select(a.track_id));
    return li;
  }));
  if (!list.length) $("alerts").innerHTML = "<li>none</li>";
}

function renderDetails() {
  const t = state.selected != null ? state.tracks.get(state.selected) : null;
  const d = $("details");
  if (!t) { d.textContent = state.selected != null ? `#${state.selected} is no longer tracked.` : "Click a worker on the map or in the table."; return; }
  const rows = [
    ["id", `#${t.id}`], ["label", `${t.label} (${(t.confidence * 100).toFixed(0)} %)`], ["state", t.state],
    ["seen by", t.robots.join(", ")], ["speed", `${t.speed_mps.toFixed(2)} m/s`],
    ["position", `${t.x.toFixed(2)}, ${t.y.toFixed(2)} m`], ["last seen", `${fmtTime(t.stamp_ns)} (${ago(t.stamp_ns)})`],
    ["first seen", new Date(t.first_seen).toLocaleTimeString([], { hour12: false })],
  ];
  const dl = document.createElement("dl");
  for (const [k, v] of rows) {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = v; dd.dataset.field = k;
    dl.append(dt, dd);
  }
  d.replaceChildren(dl);
}

function renderTable() {
  const label = $("filter-label").value, robot = $("filter-robot").value;
  const { key, asc } = state.sort;
  const rows = [...state.tracks.values()]
    .filter((t) => (!label || t.label === label) && (!robot || t.robots.includes(robot)))
    .sort((a, b) => {
      const va = key === "robots" ? a.robots.join(",") : a[key], vb = key === "robots" ? b.robots.join(",") : b[key];
      return (va < vb ? -1 : va > vb ? 1 : 0) * (asc ? 1 : -1);
    });
  $("tracks").tBodies[0].replaceChildren(...rows.map((t) => {
    const tr = document.createElement("tr");
    tr.dataset.id = t.id;
    if (t.id === state.selected) tr.className = "selected";
    tr.append(td(t.id), td(t.label), td(t.state), td(t.x.toFixed(2)), td(t.y.toFixed(2)), td(t.speed_mps.toFixed(2)),
      td(t.robots.join(" ")), td(fmtTime(t.stamp_ns)));
    tr.addEventListener("click", () => select(t.id));
    return tr;
  }));
  for (const th of $("tracks").tHead.rows[0].cells) {
    th.className = th.dataset.key === key ? (asc ? "sorted asc" : "sorted") : "";
  }
}

for (const th of $("tracks").tHead.rows[0].cells) {
  th.addEventListener("click", () => {
    state.sort = { key: th.dataset.key, asc: state.sort.key === th.dataset.key ? !state.sort.asc : true };
    renderTable();
  });
}
$("filter-label").addEventListener("change", renderTable);
$("filter-robot").addEventListener("change", renderTable);

// CSV export of a time range (local times in the inputs).
function toLocalInput(ms) {
  const d = new Date(ms - new Date(ms).getTimezoneOffset() * 60000);
  return d.toISOString().slice(0, 19);
}
function updateExport() {
  const from = new Date($("export-from").value), to = new Date($("export-to").value);
  const q = new URLSearchParams();
  if (!isNaN(from)) q.set("from", from.toISOString());
  if (!isNaN(to)) q.set("to", to.toISOString());
  if ($("filter-label").value) q.set("label", $("filter-label").value);
  if ($("filter-robot").value) q.set("robot", $("filter-robot").value);
  $("export").href = `/api/v1/tracks.csv?${q}`;
}
$("export-from").value = toLocalInput(Date.now() - 15 * 60000);
$("export-to").value = toLocalInput(Date.now() + 60 * 60000);
for (const id of ["export-from", "export-to", "filter-label", "filter-robot"]) $(id).addEventListener("change", updateExport);
updateExport();

async function loadRecentAlerts() {
  try {
    const list = await (await fetch(`/api/v1/alerts?from=${encodeURIComponent(rfc3339(nowNs() - 15 * 60e9))}&limit=100`)).json();
    for (const a of list) addAlert(a);
  } catch (_) { /* the stream brings new ones */ }
}

async function start() {
  try {
    const h = await (await fetch("/api/v1/health")).json();
    $("site-id").textContent = `site ${h.site_id}`;
  } catch (_) { /* shown by the connection badge */ }
  resize();
  connect();
  loadRecentAlerts();
  renderAlerts();
  setInterval(() => { if (state.mode === "live") renderTable(); renderRobots(); renderDetails(); }, 500);
  requestAnimationFrame(frame);
}
start();
