// The robot panel's camera view: the chosen robot's latest panorama thumbnail with the
// detector's boxes (GET /api/v1/robots/{id}/panorama: a base64 JPEG and boxes in its
// pixels), refreshed every 3 s while shown. Robots send thumbnails only when their
// [panorama_thumbnail] is on (off by default: the images show people).

import { $, ago } from "./state.js";
import * as api from "./api.js";

let robot = null;
let timer = null;

const colour = { person: "#e62020", vehicle: "#2050e6" };

/// Shows robot `id`'s camera in the panel and keeps it fresh.
export function showCamera(id) {
  robot = id;
  $("camera").hidden = false;
  $("camera-robot").textContent = id;
  refresh();
  if (!timer) timer = setInterval(refresh, 3000);
}

export function bindCamera() {
  $("camera-close").addEventListener("click", () => {
    robot = null;
    clearInterval(timer);
    timer = null;
    $("camera").hidden = true;
  });
}

async function refresh() {
  const id = robot;
  if (!id) return;
  const view = $("camera-view");
  const caption = $("camera-caption");
  let p;
  try {
    p = await api.robotPanorama(id);
  } catch (err) {
    p = { error: err.message };
  }
  if (id !== robot) return;
  if (!p || p.error) {
    view.getContext("2d").clearRect(0, 0, view.width, view.height);
    view.dataset.boxes = "0";
    view.dataset.stamp = "";
    caption.textContent = p ? p.error : "no image: its panorama_thumbnail is off, or it has no camera";
    return;
  }
  const bytes = Uint8Array.from(atob(p.jpeg_base64), (c) => c.charCodeAt(0));
  const bitmap = await createImageBitmap(new Blob([bytes], { type: "image/jpeg" }));
  view.width = p.width;
  view.height = p.height;
  const g = view.getContext("2d");
  g.drawImage(bitmap, 0, 0);
  g.lineWidth = 2;
  for (const b of p.boxes) {
    g.strokeStyle = colour[b.label] || "#f0c000";
    // A box over the panorama's seam shows at both ends.
    for (const shift of [0, -p.width]) g.strokeRect(b.u_min + shift, b.top, b.u_max - b.u_min, b.bottom - b.top);
  }
  view.dataset.boxes = String(p.boxes.length);
  view.dataset.stamp = String(p.stamp_ns);
  const persons = p.boxes.filter((b) => b.label === "person").length;
  caption.textContent = `${persons} person${persons === 1 ? "" : "s"} · ${ago(p.stamp_ns)}`;
}
