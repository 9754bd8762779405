// The live stream (SSE /api/v1/stream): snapshot, tracks, robots and alert events.

import { state, nowNs, TRAIL_SECONDS } from "./state.js";
import { renderAlerts, renderConnection, renderRobots } from "./panels.js";

export function setLiveTracks(list) {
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

const alertKey = (a) => `${a.track_id}/${a.robot_id}/${a.started_ns}`;

export function addAlert(a) {
  state.alerts.set(alertKey(a), a);
  if (state.alerts.size > 200) {
    const oldest = [...state.alerts.values()].filter((x) => !x.active).sort((p, q) => p.started_ns - q.started_ns)[0];
    if (oldest) state.alerts.delete(alertKey(oldest));
  }
  renderAlerts();
}

export function connect() {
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
