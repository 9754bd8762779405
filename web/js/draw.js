// The map, drawn on Canvas each animation frame: grid, site plan, heatmap, trails, alert
// lines, robots and tracks.

import { state, nowNs, TRAIL_SECONDS, shownRobots, shownActiveAlerts, ago, fmtTime } from "./state.js";
import { ctx, toScreen, toSite } from "./view.js";
import { alignedPose } from "./align.js";
import { drawZones } from "./zones.js";

const cssCache = {};
export function css(name) {
  return cssCache[name] || (cssCache[name] = getComputedStyle(document.documentElement).getPropertyValue(name).trim());
}

/// The colour of a label: persons, vehicles, other classes and unlabelled tracks apart.
export function labelColour(label) {
  switch (label) {
    case "person": return css("--person");
    case "vehicle": return css("--vehicle");
    case "other": return css("--other");
    default: return css("--unknown");
  }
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

/// The plan image under everything, placed by its reference points: pixel (u, v) lies at
/// site (ar u + ai v + bx, ai u - ar v + by). Returns whether it drew one.
function drawPlanImage() {
  const p = state.planImage;
  if (!p || !p.bitmap) return false;
  const [ar, ai, bx, by] = p.meta.site_from_pixel;
  const at = (u, v) => toScreen(ar * u + ai * v + bx, ai * u - ar * v + by);
  const [ex, ey] = at(0, 0), [ux, uy] = at(1, 0), [vx, vy] = at(0, 1);
  const dpr = window.devicePixelRatio || 1;
  ctx.save();
  ctx.setTransform(dpr * (ux - ex), dpr * (uy - ey), dpr * (vx - ex), dpr * (vy - ey), dpr * ex, dpr * ey);
  ctx.globalAlpha = 0.5;
  ctx.drawImage(p.bitmap, 0, 0);
  ctx.restore();
  return true;
}

/// The site plan under everything else: areas filled faintly and named, walls and edges
/// as lines, points as small marks. Returns how many features it drew.
function drawPlan() {
  const features = state.plan && Array.isArray(state.plan.features) ? state.plan.features : [];
  const path = (ring) => ring.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
  let drawn = 0;
  for (const f of features) {
    const g = f && f.geometry;
    if (!g || !Array.isArray(g.coordinates)) continue;
    const kind = (f.properties && f.properties.kind) || "";
    const name = f.properties && f.properties.name;
    const c = g.coordinates;
    ctx.beginPath();
    switch (g.type) {
      case "Polygon": c.forEach(path); break;
      case "MultiPolygon": c.forEach((p) => p.forEach(path)); break;
      case "LineString": path(c); break;
      case "MultiLineString": c.forEach(path); break;
      case "Point": case "MultiPoint":
        for (const [x, y] of g.type === "Point" ? [c] : c) { const [sx, sy] = toScreen(x, y); ctx.rect(sx - 2, sy - 2, 4, 4); }
        break;
      default: continue;
    }
    const area = g.type.endsWith("Polygon");
    if (area) {
      ctx.fillStyle = kind === "wall" ? "rgba(150, 160, 175, 0.35)" : "rgba(120, 150, 200, 0.10)";
      ctx.fill("evenodd");
    }
    ctx.strokeStyle = kind === "wall" || !area ? "#8a94a3" : "#4f6a8f";
    ctx.lineWidth = kind === "wall" ? 3 : 1.5;
    ctx.stroke();
    if (name && area) {
      const ring = g.type === "Polygon" ? c[0] : c[0][0];
      const n = ring.length || 1;
      const [sx, sy] = toScreen(ring.reduce((a, p) => a + p[0], 0) / n, ring.reduce((a, p) => a + p[1], 0) / n);
      ctx.fillStyle = "#7d8da3";
      ctx.font = "11px system-ui";
      ctx.fillText(String(name), sx - ctx.measureText(String(name)).width / 2, sy);
    }
    drawn++;
  }
  return drawn;
}

/// Shades what no robot watches: everything farther than the monitored range from every
/// online robot (or, in history, every robot with a pose then), so no dots never reads as
/// no workers. Returns how many robots' ranges it cut out (-1: nothing shaded).
let shade = null;
function drawUnmonitored(w, h) {
  if (!(state.monitoredRangeM > 0)) return -1;
  const watching = shownRobots().filter((r) => r.pose && (r.state === "online" || r.state === "history"));
  const dpr = window.devicePixelRatio || 1;
  if (!shade) shade = document.createElement("canvas");
  if (shade.width !== Math.round(w * dpr) || shade.height !== Math.round(h * dpr)) {
    shade.width = Math.round(w * dpr);
    shade.height = Math.round(h * dpr);
  }
  const s = shade.getContext("2d");
  s.setTransform(dpr, 0, 0, dpr, 0, 0);
  s.globalCompositeOperation = "source-over";
  s.clearRect(0, 0, w, h);
  s.fillStyle = "rgba(0, 0, 0, 0.45)";
  s.fillRect(0, 0, w, h);
  s.globalCompositeOperation = "destination-out";
  const radius = state.monitoredRangeM * state.view.scale;
  for (const r of watching) {
    const [sx, sy] = toScreen(r.pose.x, r.pose.y);
    s.beginPath(); s.arc(sx, sy, radius, 0, 2 * Math.PI); s.fill();
  }
  ctx.drawImage(shade, 0, 0, w, h);
  ctx.fillStyle = "#6b7380";
  ctx.font = "10px system-ui";
  ctx.fillText(`shaded: not monitored (beyond ${state.monitoredRangeM} m of every robot)`, 8, 28);
  return watching.length;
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
  const robotAt = new Map(shownRobots().filter((r) => r.pose).map((r) => [r.robot_id, r.pose]));
  ctx.strokeStyle = css("--alert");
  ctx.setLineDash([5, 4]);
  ctx.lineWidth = 1.5;
  for (const a of shownActiveAlerts()) {
    const t = state.tracks.get(a.track_id), p = robotAt.get(a.robot_id);
    if (!t || !p) continue;
    const [ax, ay] = toScreen(t.x, t.y), [bx, by] = toScreen(p.x, p.y);
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
  }
  ctx.setLineDash([]);
}

/// Of boxes `{x, y, w, h}` in order, which may be drawn: each one that covers none drawn
/// before it (robots gathered in one place would pile their names up).
export function keepApart(boxes) {
  const taken = [];
  return boxes.map((box) => {
    const covers = (b) => box.x < b.x + b.w && b.x < box.x + box.w && box.y < b.y + b.h && b.y < box.y + box.h;
    if (taken.some(covers)) return false;
    taken.push(box);
    return true;
  });
}

/// Draws the robots, a halo around those whose own safety level is caution or stop
/// (counted in the canvas's `data-halo-*`), and their names where they do not cover one
/// another (`keepApart`). Returns the names drawn.
function drawRobots() {
  const names = [];
  const halos = { caution: 0, stop: 0 };
  ctx.font = "11px system-ui";
  for (const r of shownRobots()) {
    if (!r.pose) continue;
    const pose = alignedPose(r);
    const [sx, sy] = toScreen(pose.x, pose.y);
    const c = r.state === "online" || r.state === "history" ? css("--online") : r.state === "stale" ? css("--stale") : css("--offline");
    // A halo in the colour of the robot's own safety level (caution, stop), while online.
    const level = r.state === "online" && r.safety ? r.safety.level : "clear";
    if (level !== "clear") {
      ctx.save();
      ctx.strokeStyle = css(level === "stop" ? "--alert" : "--stale");
      ctx.lineWidth = level === "stop" ? 4 : 2;
      ctx.globalAlpha = 0.8;
      ctx.beginPath(); ctx.arc(sx, sy, 17, 0, 2 * Math.PI); ctx.stroke();
      ctx.restore();
      halos[level] += 1;
    }
    ctx.save();
    ctx.translate(sx, sy);
    ctx.rotate(-pose.yaw_rad);
    ctx.fillStyle = c;
    ctx.globalAlpha = r.state === "online" || r.state === "history" ? 1 : 0.55;
    ctx.beginPath(); ctx.moveTo(13, 0); ctx.lineTo(-8, 8); ctx.lineTo(-4, 0); ctx.lineTo(-8, -8); ctx.closePath(); ctx.fill();
    ctx.restore();
    const aligning = state.align && state.align.robot === r.robot_id;
    if (aligning) {
      ctx.save();
      ctx.strokeStyle = "#fff"; ctx.setLineDash([3, 3]);
      ctx.beginPath(); ctx.arc(sx, sy, 22, 0, 2 * Math.PI); ctx.stroke();
      ctx.restore();
    }
    // Offline: where it was last, and when. In history: when its pose is from, if it was
    // silent for a while before the instant shown.
    let status = "";
    if (r.state === "history") status = state.historyAt - r.stamp_ns > 2e9 ? ` (at ${fmtTime(r.stamp_ns)})` : "";
    else if (r.state !== "online") status = ` (${r.state}${r.last_seen_ns ? ", " + ago(r.last_seen_ns) : ""})`;
    const text = `${r.robot_id}${status}${aligning ? " (aligning)" : ""}`;
    names.push({ x: sx + 10, y: sy + 5, w: ctx.measureText(text).width, h: 13, text, colour: c });
  }
  const keep = keepApart(names);
  names.forEach((n, k) => {
    if (!keep[k]) return;
    ctx.fillStyle = n.colour;
    ctx.fillText(n.text, n.x, n.y + 11);
  });
  ctx.canvas.dataset.haloStop = String(halos.stop);
  ctx.canvas.dataset.haloCaution = String(halos.caution);
  return keep.filter(Boolean).length;
}

function drawTracks() {
  const alerted = new Set(shownActiveAlerts().map((a) => a.track_id));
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
    // How many robots see it, when more than one does.
    const seen = t.robots && t.robots.length > 1 ? ` \u00b7 ${t.robots.length} robots` : "";
    ctx.fillText(`${t.label} #${t.id}${t.state === "stationary" ? " (stopped)" : ""}${seen}`, sx + radius + 4, sy - radius - 2);
  }
}

/// Draws everything on a canvas of `rect`'s size; returns how many robot names, plan
/// features and zones it drew, whether it drew the plan image, how many robots' ranges
/// it cut out of the "not monitored" shade.
export function drawMap(rect) {
  ctx.clearRect(0, 0, rect.width, rect.height);
  drawGrid(rect.width, rect.height);
  const planImage = drawPlanImage();
  const planFeatures = drawPlan();
  const zones = drawZones();
  drawHeatmap();
  const monitoring = drawUnmonitored(rect.width, rect.height);
  drawTrails();
  drawAlerts();
  const named = drawRobots();
  drawTracks();
  return { named, planFeatures, planImage, monitoring, zones };
}
