// The live stream (SSE /api/v1/stream): snapshot, tracks, robots and alert events. Read
// with fetch, not EventSource, so that the token goes in a header and not in the URL;
// reconnects with a growing delay (1 s to 10 s) when the stream ends or fails.

import { state, nowNs, TRAIL_SECONDS } from "./state.js";
import { authFetch } from "./api.js";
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

const alertKey = (a) => a.id;

export function addAlert(a) {
  state.alerts.set(alertKey(a), a);
  if (state.alerts.size > 200) {
    const oldest = [...state.alerts.values()].filter((x) => !x.active).sort((p, q) => p.started_ns - q.started_ns)[0];
    if (oldest) state.alerts.delete(alertKey(oldest));
  }
  renderAlerts();
}

const handlers = {
  snapshot(data) {
    const s = JSON.parse(data);
    state.liveTracks.clear();
    setLiveTracks(s.tracks);
    state.robots = s.robots;
    for (const a of s.alerts) addAlert(a);
    renderRobots();
  },
  tracks(data) {
    state.events++;
    setLiveTracks(JSON.parse(data).tracks);
  },
  robots(data) { state.robots = JSON.parse(data); renderRobots(); },
  alert(data) { addAlert(JSON.parse(data)); },
};

// Feeds complete SSE messages of `buffer` to the handlers; returns what is left.
function dispatch(buffer) {
  let end;
  while ((end = buffer.indexOf("\n\n")) >= 0) {
    const message = buffer.slice(0, end);
    buffer = buffer.slice(end + 2);
    let event = "message";
    const data = [];
    for (const line of message.split("\n")) {
      if (line.startsWith(":")) continue; // keep-alive comment
      const colon = line.indexOf(":");
      const field = colon < 0 ? line : line.slice(0, colon);
      const value = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
      if (field === "event") event = value;
      else if (field === "data") data.push(value);
    }
    const h = handlers[event];
    if (h && data.length) h(data.join("\n"));
  }
  return buffer;
}

async function readStream() {
  const res = await authFetch("/api/v1/stream", { headers: { Accept: "text/event-stream" } });
  if (!res.ok || !res.body) throw new Error(`stream: ${res.status}`);
  state.connected = true;
  renderConnection();
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer = dispatch((buffer + value).replace(/\r\n/g, "\n"));
  }
}

export async function connect() {
  let delay = 1000;
  for (;;) {
    const opened = Date.now();
    try {
      await readStream();
    } catch (err) {
      console.warn(`live stream: ${err.message}`);
    }
    state.connected = false;
    renderConnection();
    // A stream that ran for a while starts the delay over.
    delay = Date.now() - opened > 30000 ? 1000 : Math.min(delay * 2, 10000);
    await new Promise((r) => setTimeout(r, delay));
  }
}
