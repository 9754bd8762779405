// Zones: drawn on the map (exclusion red, caution amber, work areas blue; dashed while
// muted), listed in their panel with mute, edit and delete, and drawn (or edited) by
// clicking their corners on the map or typing them, with a name, kind, dwell, robot
// distance and shifts. Read every 30 s and after each change.

import { state, $ } from "./state.js";
import * as api from "./api.js";
import { ctx, toScreen } from "./view.js";

const COLOURS = { exclusion: [255, 77, 77], caution: [230, 195, 74], work_area: [90, 150, 230] };

export async function loadZones() {
  try {
    state.zones = await api.zones();
  } catch (err) {
    console.warn(`zones unavailable: ${err.message}`);
  }
  renderZones();
}

const polygonPath = (points) => {
  ctx.beginPath();
  points.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
  ctx.closePath();
};

/// Draws the zones and the one being drawn; returns how many zones it drew.
export function drawZones() {
  let drawn = 0;
  ctx.font = "11px system-ui";
  for (const z of state.zones) {
    if (!Array.isArray(z.polygon) || z.polygon.length < 3) continue;
    const [r, g, b] = COLOURS[z.kind] || COLOURS.caution;
    polygonPath(z.polygon);
    ctx.fillStyle = `rgba(${r}, ${g}, ${b}, 0.12)`;
    ctx.fill("evenodd");
    ctx.setLineDash(z.muted_until ? [6, 4] : []);
    ctx.strokeStyle = `rgb(${r}, ${g}, ${b})`;
    ctx.lineWidth = 1.5;
    ctx.stroke();
    ctx.setLineDash([]);
    const [sx, sy] = toScreen(Math.min(...z.polygon.map((p) => p[0])), Math.max(...z.polygon.map((p) => p[1])));
    ctx.fillStyle = `rgb(${r}, ${g}, ${b})`;
    ctx.fillText(`${z.name}${z.muted_until ? " (muted)" : ""}`, sx + 3, sy + 12);
    drawn++;
  }
  const d = state.zoneDraft;
  if (d && d.length) {
    ctx.strokeStyle = "#fff";
    ctx.setLineDash([3, 3]);
    polygonPath(d);
    ctx.stroke();
    ctx.setLineDash([]);
    for (const [x, y] of d) { const [sx, sy] = toScreen(x, y); ctx.fillStyle = "#fff"; ctx.fillRect(sx - 3, sy - 3, 6, 6); }
  }
  return drawn;
}

/// The draft's corners as text, one "x, y" per line.
const draftText = (d) => d.map(([x, y]) => `${x.toFixed(2)}, ${y.toFixed(2)}`).join("\n");

function parseCorners(text) {
  const pts = text.split("\n").map((l) => l.trim()).filter(Boolean).map((l) => l.split(/[,\s]+/).map(Number));
  if (pts.some((p) => p.length !== 2 || !p.every(Number.isFinite))) throw new Error("each line: x, y (metres)");
  return pts;
}

/// "mon,tue 07:00-17:00; 22:00-06:00" -> shifts (days optional); "" -> always.
export function parseSchedule(text) {
  return text.split(";").map((s) => s.trim()).filter(Boolean).map((s) => {
    const m = s.match(/^(?:([a-z,]+)\s+)?(\d\d:\d\d)-(\d\d:\d\d)$/);
    if (!m) throw new Error(`shift "${s}": [days] HH:MM-HH:MM`);
    return { days: m[1] ? m[1].split(",").filter(Boolean) : [], start: m[2], end: m[3] };
  });
}

const scheduleText = (schedule) => (schedule || []).map((s) => `${s.days.length ? s.days.join(",") + " " : ""}${s.start}-${s.end}`).join("; ");

/// Opens the form on zone `z` (null: a new one).
function openForm(z) {
  state.editingZone = z ? z.id : null;
  state.zoneDraft = z ? z.polygon.map((p) => [...p]) : [];
  $("zone-name").value = z ? z.name : "";
  $("zone-kind").value = z ? z.kind : "exclusion";
  $("zone-dwell").value = z ? String(z.dwell_s) : "5";
  $("zone-robot-distance").value = z && z.robot_distance_m ? String(z.robot_distance_m) : "";
  $("zone-schedule").value = z ? scheduleText(z.schedule) : "";
  $("zone-corners").value = draftText(state.zoneDraft);
  $("zone-form").hidden = false;
  $("zone-status").textContent = z ? `editing ${z.name}: click the map to add corners, or edit them` : "click the zone's corners on the map";
}

function renderZones() {
  const list = $("zones");
  if (!list) return;
  if (!state.zones.length) {
    const li = document.createElement("li");
    li.textContent = "none";
    list.replaceChildren(li);
    return;
  }
  list.replaceChildren(...state.zones.map((z) => {
    const li = document.createElement("li");
    li.dataset.zone = z.id;
    li.dataset.kind = z.kind;
    li.dataset.muted = z.muted_until ? "yes" : "no";
    const text = document.createElement("span");
    const dwell = z.kind === "exclusion" ? `, dwell ${z.dwell_s} s` : "";
    const near = z.robot_distance_m ? `, robots ${z.robot_distance_m} m` : "";
    const muted = z.muted_until ? `, muted until ${new Date(z.muted_until).toLocaleTimeString([], { hour12: false })} by ${z.muted_by}` : "";
    text.textContent = `${z.name} (${z.kind.replace("_", " ")}${dwell}${near}${muted}) `;
    const mute = document.createElement("button");
    mute.type = "button";
    mute.className = "mute";
    mute.textContent = z.muted_until ? "unmute" : "mute 1 h";
    mute.addEventListener("click", () => change(() => api.muteZone(z.id, z.muted_until ? null : 60, "muted from the dashboard")));
    const edit = document.createElement("button");
    edit.type = "button";
    edit.className = "edit";
    edit.textContent = "edit";
    edit.addEventListener("click", () => openForm(z));
    const del = document.createElement("button");
    del.type = "button";
    del.className = "delete";
    del.textContent = "delete";
    del.addEventListener("click", () => { if (confirm(`Delete zone ${z.name}?`)) change(() => api.deleteZone(z.id)); });
    li.append(text, mute, edit, del);
    return li;
  }));
}

async function change(call) {
  const status = $("zone-status");
  try {
    await call();
    status.textContent = "";
  } catch (err) {
    status.textContent = err.message;
  }
  await loadZones();
}

/// The zone panel: Draw starts a draft (clicks on the map add corners, the corners
/// field takes typed ones), Save creates the zone, Cancel drops the draft.
export function bindZones() {
  const form = $("zone-form"), corners = $("zone-corners");
  state.onDraftChange = () => { corners.value = draftText(state.zoneDraft || []); };
  $("zone-draw").addEventListener("click", () => openForm(null));
  corners.addEventListener("input", () => {
    try { state.zoneDraft = parseCorners(corners.value); } catch (_) { /* shown on save */ }
  });
  $("zone-cancel").addEventListener("click", () => {
    state.zoneDraft = null;
    state.editingZone = null;
    form.hidden = true;
    $("zone-status").textContent = "";
  });
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const status = $("zone-status");
    try {
      const spec = {
        name: $("zone-name").value,
        kind: $("zone-kind").value,
        polygon: parseCorners(corners.value),
        dwell_s: Number($("zone-dwell").value || 0),
        schedule: parseSchedule($("zone-schedule").value),
      };
      const near = Number($("zone-robot-distance").value || 0);
      if (near > 0) spec.robot_distance_m = near;
      const z = state.editingZone ? await api.putZone(state.editingZone, spec) : await api.createZone(spec);
      state.zoneDraft = null;
      state.editingZone = null;
      form.hidden = true;
      status.textContent = `zone ${z.name} saved`;
      status.dataset.saved = z.id;
      await loadZones();
    } catch (err) {
      status.textContent = err.message;
    }
  });
  loadZones();
  setInterval(loadZones, 30000);
}
