// Aligning a robot's map frame onto the site (an admin's task at the start of a run: a
// SLAM map frame starts wherever the robot woke up). While aligning, dragging on the map
// moves the robot with its map and shift+drag turns it about the robot; Save sends the
// new map-to-site transform for the robot's current run (PUT /robots/{id}/transform).

import { state, $ } from "./state.js";
import { putTransform } from "./api.js";

/// Starts aligning `robotId` (it needs a pose and a transform in effect).
export function startAlign(robotId) {
  const r = state.robots.find((x) => x.robot_id === robotId);
  if (!r || !r.pose || !r.transform) {
    $("align-status").textContent = `${robotId}: no pose or transform yet`;
    return;
  }
  state.align = { robot: robotId, centre: [r.pose.x, r.pose.y], dx: 0, dy: 0, dyaw: 0 };
  $("align-robot").textContent = robotId;
  $("align-status").textContent = "";
  $("align-bar").hidden = false;
  renderAlign();
}

export function stopAlign() {
  state.align = null;
  $("align-bar").hidden = true;
}

function renderAlign() {
  const a = state.align;
  if (!a) return;
  $("align-delta").textContent = `moved ${a.dx.toFixed(2)}, ${a.dy.toFixed(2)} m, turned ${(a.dyaw * 180 / Math.PI).toFixed(1)}\u00b0`;
  $("align-bar").dataset.dx = a.dx.toFixed(3);
  $("align-bar").dataset.dy = a.dy.toFixed(3);
}

/// A drag on the map while aligning: from site point `from` to `to`; `turn` turns about
/// the robot instead of moving it.
export function alignDrag(from, to, turn) {
  const a = state.align;
  if (!a) return;
  if (turn) {
    const cx = a.centre[0] + a.dx, cy = a.centre[1] + a.dy;
    a.dyaw += Math.atan2(to[1] - cy, to[0] - cx) - Math.atan2(from[1] - cy, from[0] - cx);
    a.dyaw = Math.atan2(Math.sin(a.dyaw), Math.cos(a.dyaw));
  } else {
    a.dx += to[0] - from[0];
    a.dy += to[1] - from[1];
  }
  renderAlign();
}

/// Where the robot being aligned is drawn: its pose moved by the alignment.
export function alignedPose(r) {
  const a = state.align;
  if (!a || a.robot !== r.robot_id || !r.pose) return r.pose;
  const [x, y] = moved(a, [r.pose.x, r.pose.y]);
  return { x, y, yaw_rad: r.pose.yaw_rad + a.dyaw };
}

// Turn about the robot's position when aligning began, then shift.
function moved(a, [x, y]) {
  const [cx, cy] = a.centre, c = Math.cos(a.dyaw), s = Math.sin(a.dyaw);
  return [cx + c * (x - cx) - s * (y - cy) + a.dx, cy + s * (x - cx) + c * (y - cy) + a.dy];
}

/// Sends the aligned transform: the map origin moved as the robot was.
export async function saveAlign() {
  const a = state.align;
  if (!a) return;
  const r = state.robots.find((x) => x.robot_id === a.robot);
  const t = r && r.transform;
  if (!t) return;
  const [x, y] = moved(a, [t.x_m, t.y_m]);
  const yaw = t.yaw_deg + a.dyaw * 180 / Math.PI;
  try {
    const set = await putTransform(a.robot, { x_m: x, y_m: y, yaw_deg: Math.atan2(Math.sin(yaw * Math.PI / 180), Math.cos(yaw * Math.PI / 180)) * 180 / Math.PI });
    stopAlign();
    $("align-status").textContent = `${set.robot_id}: transform set for run ${set.run_id} by ${set.set_by}`;
    $("align-status").dataset.saved = set.robot_id;
  } catch (err) {
    $("align-status").textContent = `not saved: ${err.message}`;
  }
}

export function bindAlign() {
  $("align-save").addEventListener("click", saveAlign);
  $("align-cancel").addEventListener("click", () => { stopAlign(); $("align-status").textContent = "cancelled"; });
}
