// The DOM panels: connection badge, robots, alerts (acknowledge, resolve), the selected
// track, the track table.

import { state, $, ago, fmtTime } from "./state.js";
import { startAlign } from "./align.js";
import { showCamera } from "./camera.js";
import * as api from "./api.js";

function td(text, cls) {
  const e = document.createElement("td");
  e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

const byName = new Intl.Collator(undefined, { numeric: true });

/// A button of class `text` labelled `text`.
function button(text, title, onClick) {
  const b = document.createElement("button");
  b.type = "button";
  b.textContent = text;
  b.className = text;
  b.title = title;
  b.addEventListener("click", onClick);
  return b;
}

export function select(id) {
  state.selected = id;
  renderDetails();
  renderTable();
}

export function renderConnection() {
  const c = $("connection");
  c.textContent = state.connected ? "live stream connected" : "live stream lost — retrying";
  c.className = "badge " + (state.connected ? "ok" : "bad");
}

export function renderRobots() {
  const body = $("robots").tBodies[0];
  const robots = [...state.robots].sort((a, b) => byName.compare(a.robot_id, b.robot_id));
  body.replaceChildren(...robots.map((r) => {
    const tr = document.createElement("tr");
    tr.dataset.robot = r.robot_id;
    tr.dataset.state = r.state;
    const s = r.safety;
    tr.dataset.safety = s ? s.level : "none";
    const near = s && s.nearest_distance_m != null ? ` ${s.nearest_distance_m.toFixed(1)} m` : "";
    const safety = s ? `${s.level}${near} \u2264${s.speed_limit_mps.toFixed(1)} m/s \u00b7 ${r.stops} stops` : "–";
    const latency = r.latency_ms == null ? "–" : `${r.latency_ms.toFixed(0)} ms` + (r.pipeline_ms == null ? "" : ` (+${r.pipeline_ms.toFixed(1)})`);
    // The map-to-site transform in effect (set for this run, or configured) and the
    // online offset estimate once observable.
    const t = r.transform, o = r.offset;
    tr.dataset.offset = o ? (o.observable ? "observable" : "learning") : "none";
    const frame = (t ? (t.run_id != null ? "run" : "config") : "–") + (o && o.anchor ? " · anchor" : "") +
      (o && o.observable ? ` · offset ${Math.hypot(...o.shift_m).toFixed(2)} m ${o.heading_deg.toFixed(1)}°` : o ? " · learning" : "");
    const map = td(frame, "map-frame");
    map.append(" ", button("align", "move and turn the robot onto the plan (admin): sets its map frame for this run", () => startAlign(r.robot_id)));
    const name = td(r.robot_id);
    name.append(" ", button("camera", "what the robot's camera sees (when the robot sends thumbnails)", () => showCamera(r.robot_id)));
    tr.append(
      name,
      td(r.state, `state-${r.state}`),
      td(safety, s ? `safety-${s.level}` : ""),
      td(ago(r.last_seen_ns)),
      td(r.frame_rate_hz == null ? "–" : `${r.frame_rate_hz.toFixed(1)} Hz`),
      td(latency),
      map,
    );
    return tr;
  }));
  const sel = $("filter-robot");
  const have = new Set([...sel.options].map((o) => o.value));
  for (const r of robots) if (!have.has(r.robot_id)) sel.append(new Option(r.robot_id, r.robot_id));
}

const zoneName = (id) => (state.zones.find((z) => z.id === id) || { name: id }).name;

/// An alert in words: who, what, where.
export function alertText(a) {
  const d = a.min_distance_m != null ? a.min_distance_m.toFixed(1) : "?";
  switch (a.kind) {
    case "intrusion": return `worker #${a.track_id} in exclusion zone ${zoneName(a.zone_id)}`;
    case "zone_proximity": return `worker #${a.track_id} within ${d} m of ${a.robot_id} in ${zoneName(a.zone_id)}`;
    default: return `worker #${a.track_id} within ${d} m of ${a.robot_id}`;
  }
}

const actionButton = (a, action, label) => {
  const b = document.createElement("button");
  b.type = "button";
  b.className = action;
  b.textContent = label;
  b.addEventListener("click", (e) => { e.stopPropagation(); openAlertAction(a, action); });
  return b;
};

/// Whether alert `a` passes the list's kind and state filters.
function shown(a) {
  const kind = $("alert-kind").value, want = $("alert-state").value;
  return (!kind || a.kind === kind) && (!want || (want === "active" ? a.active : a.state === want));
}

export function renderAlerts() {
  const list = [...state.alerts.values()].filter(shown).sort((a, b) => (b.active - a.active) || (b.started_ns - a.started_ns)).slice(0, 50);
  $("alerts").replaceChildren(...list.map((a) => {
    const li = document.createElement("li");
    li.className = a.active ? "active" : "";
    li.dataset.track = a.track_id;
    li.dataset.id = a.id;
    li.dataset.kind = a.kind;
    li.dataset.state = a.state;
    const by = a.resolved ? ` \u00b7 resolved by ${a.resolved.by}` : a.acknowledged ? ` \u00b7 acknowledged by ${a.acknowledged.by}` : "";
    const text = document.createElement("span");
    text.textContent = `${a.active ? "NOW" : fmtTime(a.started_ns)} ${alertText(a)}` +
      (a.active ? ` since ${fmtTime(a.started_ns)}` : ` for ${((a.ended_ns - a.started_ns) / 1e9).toFixed(0)} s`) + by;
    li.append(text);
    if (a.state === "open") li.append(" ", actionButton(a, "acknowledge", "ack"));
    if (a.state !== "resolved") li.append(" ", actionButton(a, "resolve", "resolve"));
    li.addEventListener("click", () => select(a.track_id));
    return li;
  }));
  if (!list.length) {
    const li = document.createElement("li");
    li.textContent = "none";
    $("alerts").replaceChildren(li);
  }
}

let pending = null;

function openAlertAction(a, action) {
  pending = { id: a.id, action };
  $("alert-action-title").textContent = `${action === "acknowledge" ? "Acknowledge" : "Resolve"}: ${alertText(a)}`;
  $("alert-action-comment").value = "";
  $("alert-action-status").textContent = "";
  $("alert-action").showModal();
}

/// The acknowledge/resolve dialog: a comment, then the call with the page's token (the
/// server records the token's user); the answer replaces the alert in the list.
export function bindAlertActions() {
  for (const id of ["alert-kind", "alert-state"]) $(id).addEventListener("change", renderAlerts);
  $("alert-action-cancel").addEventListener("click", () => $("alert-action").close());
  $("alert-action-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    if (!pending) return;
    try {
      const a = await api.alertAction(pending.id, pending.action, $("alert-action-comment").value);
      state.alerts.set(a.id, a);
      renderAlerts();
      $("alert-action").close();
    } catch (err) {
      $("alert-action-status").textContent = err.message;
    }
  });
}

export function renderDetails() {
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

export function renderTable() {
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

/// Sorting by a column header, filtering by label and robot.
export function bindTable() {
  for (const th of $("tracks").tHead.rows[0].cells) {
    th.addEventListener("click", () => {
      state.sort = { key: th.dataset.key, asc: state.sort.key === th.dataset.key ? !state.sort.asc : true };
      renderTable();
    });
  }
  $("filter-label").addEventListener("change", renderTable);
  $("filter-robot").addEventListener("change", renderTable);
}
