// The REST API: every request carries the token and checks its status; a problem+json
// error becomes an Error with the server's detail; a 401 asks for a token and retries.

import { authHeaders, ensureToken, rejected } from "./auth.js";

async function problem(res) {
  let detail = res.statusText;
  try {
    const p = await res.json();
    if (p && p.detail) detail = p.detail;
  } catch (_) { /* not JSON: keep the status text */ }
  return new Error(`${res.status} ${detail}`);
}

// fetch with the token; one retry after a 401 and a new token.
export async function authFetch(url, init = {}) {
  await ensureToken();
  let res = await fetch(url, { ...init, headers: { ...(init.headers || {}), ...authHeaders() } });
  if (res.status === 401) {
    await rejected(401);
    res = await fetch(url, { ...init, headers: { ...(init.headers || {}), ...authHeaders() } });
  }
  return res;
}

export async function getJson(url, { open = false } = {}) {
  const res = open ? await fetch(url) : await authFetch(url);
  if (!res.ok) throw await problem(res);
  return res.json();
}

const q = encodeURIComponent;

export const health = () => getJson("/api/v1/health", { open: true });
export const historyPage = (from, to, cursor) =>
  getJson(`/api/v1/tracks?from=${q(from)}&to=${q(to)}&limit=5000` + (cursor ? `&cursor=${q(cursor)}` : ""));
export const heatmap = (from, to) => getJson(`/api/v1/heatmap?from=${q(from)}&to=${q(to)}&cell_m=0.5&label=person`);
export const robotPoses = (at) => getJson(`/api/v1/robots/poses?at=${q(at)}`);
/// The alerts active at the instant `at` (RFC 3339).
export const alertsAt = (at) => getJson(`/api/v1/alerts?from=${q(at)}&to=${q(at)}&limit=1000`);
export const alertsSince = (from) => getJson(`/api/v1/alerts?from=${q(from)}&limit=100`);
export const csvUrl = (params) => `/api/v1/tracks.csv?${params}`;

/// The plan image's placement, or null when none was set (404).
export async function planImage() {
  const res = await authFetch("/api/v1/site/plan/image");
  if (res.status === 404) return null;
  if (!res.ok) throw await problem(res);
  return res.json();
}

/// The plan image's file, decoded for drawing.
export async function planImageBitmap() {
  const res = await authFetch("/api/v1/site/plan/image/data");
  if (!res.ok) throw await problem(res);
  return createImageBitmap(await res.blob());
}

/// A robot's latest camera thumbnail, or null when it sends none (404).
export async function robotPanorama(id) {
  const res = await authFetch(`/api/v1/robots/${encodeURIComponent(id)}/panorama`);
  if (res.status === 404) return null;
  if (!res.ok) throw await problem(res);
  return res.json();
}

/// The site plan (GeoJSON in site coordinates), or null when none was set (404).
export async function sitePlan() {
  const res = await authFetch("/api/v1/site/plan");
  if (res.status === 404) return null;
  if (!res.ok) throw await problem(res);
  return res.json();
}

/// Sends `body` as JSON with `method`; the answer's JSON (null for 204).
async function sendJson(method, url, body) {
  const init = { method, headers: { "Content-Type": "application/json" } };
  if (body !== undefined) init.body = JSON.stringify(body);
  const res = await authFetch(url, init);
  if (!res.ok) throw await problem(res);
  return res.status === 204 ? null : res.json();
}

/// Sets a robot's map-to-site transform for its current run (admin).
export const putTransform = (robot, body) => sendJson("PUT", `/api/v1/robots/${q(robot)}/transform`, body);

/// The site's zones.
export const zones = () => getJson("/api/v1/zones");
/// Creates a zone (admin): {name, kind, polygon, dwell_s, robot_distance_m, schedule}.
export const createZone = (spec) => sendJson("POST", "/api/v1/zones", spec);
/// Replaces zone `id` (admin).
export const putZone = (id, spec) => sendJson("PUT", `/api/v1/zones/${q(id)}`, spec);
/// Deletes a zone (admin).
export const deleteZone = (id) => sendJson("DELETE", `/api/v1/zones/${q(id)}`);
/// Mutes a zone for `minutes` (operate), or unmutes it (minutes null).
export const muteZone = (id, minutes, comment) =>
  minutes == null ? sendJson("DELETE", `/api/v1/zones/${q(id)}/mute`) : sendJson("PUT", `/api/v1/zones/${q(id)}/mute`, { minutes, comment });
/// Acknowledges or resolves an alert (operate): `action` is "acknowledge" or "resolve".
export const alertAction = (id, action, comment) => sendJson("POST", `/api/v1/alerts/${q(id)}/${action}`, { comment });

// Downloads `url` (with the token, which a plain link cannot carry) as `filename`.
export async function download(url, filename) {
  const res = await authFetch(url);
  if (!res.ok) throw await problem(res);
  const blob = await res.blob();
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = filename;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}
