// The map's view: site frame (x right, y up, metres) <-> canvas pixels, pan, zoom,
// fit and picking. The canvas rectangle is read once per frame (measure()), not per
// point.

import { state } from "./state.js";
import { alignDrag } from "./align.js";

export const canvas = document.getElementById("map");
export const ctx = canvas.getContext("2d");

let rect = { width: 1, height: 1 };

/// Reads the canvas size (once per frame) and resizes its backing store if needed.
export function measure() {
  const r = canvas.getBoundingClientRect();
  rect = { width: r.width, height: r.height };
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (canvas.width !== w || canvas.height !== h) {
    canvas.width = w;
    canvas.height = h;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }
  return rect;
}

export function toScreen(x, y) {
  const v = state.view;
  return [(x - v.cx) * v.scale + rect.width / 2, rect.height / 2 - (y - v.cy) * v.scale];
}

export function toSite(px, py) {
  const v = state.view;
  return [(px - rect.width / 2) / v.scale + v.cx, (rect.height / 2 - py) / v.scale + v.cy];
}

export function fit() {
  const pts = [];
  for (const r of state.robots) if (r.pose) pts.push([r.pose.x, r.pose.y]);
  for (const t of state.tracks.values()) pts.push([t.x, t.y]);
  if (!pts.length) return;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs) - 2, Math.max(...xs) + 2, Math.min(...ys) - 2, Math.max(...ys) + 2];
  measure();
  state.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale: Math.max(5, Math.min(rect.width / (x1 - x0), rect.height / (y1 - y0))) };
}

/// The track nearest to a pixel, within 14 px; null if none.
export function pick(px, py) {
  let best = null, bestD = 14;
  for (const t of state.tracks.values()) {
    const [sx, sy] = toScreen(t.x, t.y);
    const d = Math.hypot(sx - px, sy - py);
    if (d < bestD) { best = t; bestD = d; }
  }
  return best;
}

/// Pan by dragging (while aligning a robot: move it, shift: turn it), zoom with the wheel
/// about the pointer; a click without a drag calls onPick with the picked track's id (or
/// null).
export function bindPanZoom(onPick) {
  let drag = null;
  canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, moved: false }; canvas.style.cursor = "grabbing"; });
  window.addEventListener("mouseup", (e) => {
    if (drag && !drag.moved && e.target === canvas) {
      if (state.zoneDraft) {
        // Drawing a zone: a click adds a corner.
        state.zoneDraft.push(toSite(e.offsetX, e.offsetY));
        if (state.onDraftChange) state.onDraftChange();
      } else {
        const t = pick(e.offsetX, e.offsetY);
        onPick(t ? t.id : null);
      }
    }
    drag = null;
    canvas.style.cursor = "grab";
  });
  canvas.addEventListener("mousemove", (e) => {
    if (!drag) return;
    const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
    if (state.align) {
      alignDrag(toSite(drag.x, drag.y), toSite(e.offsetX, e.offsetY), e.shiftKey);
    } else {
      state.view.cx -= dx / state.view.scale;
      state.view.cy += dy / state.view.scale;
    }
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
}
