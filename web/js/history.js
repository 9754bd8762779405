// The time bar: pause, scrub back through the stored history, follow live again; and
// the heatmap, which follows the instant shown.

import { state, $, nowNs, fmtTime, rfc3339, TRAIL_SECONDS } from "./state.js";
import * as api from "./api.js";
import { renderTable } from "./panels.js";

let historyRequest = 0;

export async function showHistory(atNs) {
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
  let poses = null;
  let alerts = null;
  try {
    // Asked beside the tracks; robots whose poses are unavailable are simply not drawn.
    poses = api.robotPoses(to).catch((err) => { console.warn(`robot poses unavailable: ${err.message}`); return null; });
    alerts = api.alertsAt(to).catch((err) => { console.warn(`alerts unavailable: ${err.message}`); return null; });
    do {
      const page = await api.historyPage(from, to, cursor);
      items = items.concat(page.items || []);
      cursor = page.next_cursor;
    } while (cursor && items.length < 50000);
    poses = await poses;
    alerts = await alerts;
  } catch (err) {
    if (req === historyRequest) status.textContent = `history unavailable: ${err.message}`;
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
  state.historyRobots = (poses ? poses.robots : []).map((r) => ({ robot_id: r.robot_id, pose: r.pose, stamp_ns: r.stamp_ns, state: "history" }));
  status.textContent = `history ${fmtTime(atNs)} — ${latest.size} tracks`;
  status.dataset.loadedTracks = String(latest.size);
  status.dataset.loadedUpdates = String(items.length);
  status.dataset.loadedRobots = String(state.historyRobots.length);
  state.historyAlerts = alerts || [];
  status.dataset.loadedAlerts = String(state.historyAlerts.length);
  renderTable();
}

export function followLive() {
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

export async function loadHeatmap() {
  if (!$("heatmap-on").checked) { state.heatmap = null; $("heatmap-status").textContent = ""; return; }
  const seconds = Number($("heatmap-range").value);
  const to = state.mode === "history" ? state.historyAt : nowNs();
  try {
    state.heatmap = await api.heatmap(rfc3339(to - seconds * 1e9), rfc3339(to));
    $("heatmap-status").textContent = `${state.heatmap.counts.filter((c) => c > 0).length} cells`;
  } catch (err) {
    $("heatmap-status").textContent = `heatmap unavailable: ${err.message}`;
  }
}

export function bindTimebar() {
  $("pause").addEventListener("click", () => showHistory(nowNs()));
  $("follow").addEventListener("click", followLive);
  let scrubTimer = null;
  $("scrub").addEventListener("input", () => {
    const back = -Number($("scrub").value);
    if (back === 0 && state.mode === "live") return;
    clearTimeout(scrubTimer);
    scrubTimer = setTimeout(() => showHistory(nowNs() - back * 1e9), 120);
  });
  $("heatmap-on").addEventListener("change", loadHeatmap);
  $("heatmap-range").addEventListener("change", loadHeatmap);
  setInterval(() => { if ($("heatmap-on").checked) loadHeatmap(); }, 10000);
}
