// sitetrack dashboard: plain Canvas and DOM in ES modules, no framework, no build step,
// nothing fetched from elsewhere. Data: the live stream (SSE /api/v1/stream) while
// following live; the history endpoint (/api/v1/tracks) while scrubbed back;
// /api/v1/heatmap, /api/v1/alerts, the site plan (/api/v1/site/plan) and the zones (/api/v1/zones). Site frame: x to the right, y up, metres.
//
// Modules: state (what is shown), api (REST calls), stream (SSE), view (site <-> pixels,
// pan and zoom), draw (the map), panels (DOM tables), history (time bar, heatmap),
// export (CSV), zones (draw, list, edit), align (a robot's map frame), camera (a robot's
// panorama thumbnail). This file wires them and runs the animation frame.

import { state, $, nowNs, rfc3339, shownRobots } from "./js/state.js";
import * as api from "./js/api.js";
import { connect, addAlert } from "./js/stream.js";
import { canvas, measure, toScreen, fit, bindPanZoom } from "./js/view.js";
import { drawMap } from "./js/draw.js";
import { select, renderAlerts, renderDetails, renderRobots, renderTable, bindTable } from "./js/panels.js";
import { bindTimebar } from "./js/history.js";
import { bindExport } from "./js/export.js";
import { bindAlign } from "./js/align.js";
import { bindZones } from "./js/zones.js";
import { bindAlertActions } from "./js/panels.js";
import { bindCamera } from "./js/camera.js";

window.sitetrack = state; // for tests and debugging
state.toScreen = toScreen;

let lastFrame = null;
let fitted = false;
function frame(ts) {
  if (lastFrame !== null) {
    state.frameTimes.push(ts - lastFrame);
    if (state.frameTimes.length > 2000) state.frameTimes.splice(0, 1000);
  }
  lastFrame = ts;
  const rect = measure();
  if (!fitted && state.robots.some((x) => x.pose) && state.tracks.size) { fit(); fitted = true; }
  const drawn = drawMap(rect);
  canvas.dataset.robotNames = String(drawn.named);
  canvas.dataset.planFeatures = String(drawn.planFeatures);
  canvas.dataset.planImage = drawn.planImage ? "drawn" : "none";
  canvas.dataset.monitoring = String(drawn.monitoring);
  canvas.dataset.zones = String(drawn.zones);
  canvas.dataset.robots = String(shownRobots().filter((x) => x.pose).length);
  canvas.dataset.persons = String([...state.tracks.values()].filter((t) => t.label === "person").length);
  requestAnimationFrame(frame);
}

async function loadRecentAlerts() {
  try {
    for (const a of await api.alertsSince(rfc3339(nowNs() - 15 * 60e9))) addAlert(a);
  } catch (err) {
    console.warn(`recent alerts unavailable (the stream brings new ones): ${err.message}`);
  }
}

// The site plan and its image: at start and every 30 s (an admin may replace them; the
// image is fetched again only when it changed).
async function loadPlan() {
  try {
    const p = await api.sitePlan();
    state.plan = p ? p.plan : null;
    const meta = await api.planImage();
    if (!meta) state.planImage = null;
    else if (!state.planImage || state.planImage.meta.set_at !== meta.set_at) {
      state.planImage = { meta, bitmap: await api.planImageBitmap() };
    }
  } catch (err) {
    console.warn(`site plan unavailable: ${err.message}`);
  }
}

async function start() {
  try {
    const h = await api.health();
    $("site-id").textContent = `site ${h.site_id}`;
    state.monitoredRangeM = h.monitored_range_m || 0;
  } catch (err) {
    $("site-id").textContent = `(health: ${err.message})`;
  }
  $("fit").addEventListener("click", fit);
  bindPanZoom(select);
  bindTable();
  bindTimebar();
  bindExport();
  bindAlign();
  bindZones();
  bindAlertActions();
  bindCamera();
  measure();
  connect();
  loadRecentAlerts();
  loadPlan();
  setInterval(loadPlan, 30000);
  renderAlerts();
  setInterval(() => { if (state.mode === "live") renderTable(); renderRobots(); renderDetails(); }, 500);
  requestAnimationFrame(frame);
}
start();
