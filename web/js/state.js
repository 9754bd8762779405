// What the dashboard shows, in one object; every module reads and writes it here.
// Exposed as window.sitetrack for tests and debugging.

export const TRAIL_SECONDS = 10;

export const state = {
  mode: "live",            // "live" or "history"
  historyAt: null,         // ns, the instant shown while in history
  tracks: new Map(),       // id -> site track JSON (what is shown)
  liveTracks: new Map(),   // id -> latest live track
  trails: new Map(),       // id -> [{x, y, t}] (live)
  historyTrails: new Map(),
  robots: [],
  historyRobots: [],       // in history: each robot's stored pose at the instant shown
  historyAlerts: [],       // in history: the alerts active at the instant shown
  alerts: new Map(),       // alert id -> alert JSON
  zones: [],               // the site's zones (GET /api/v1/zones)
  zoneDraft: null,         // [[x, y], ...] while a zone is being drawn
  editingZone: null,       // the id of the zone the form edits (null: a new zone)
  selected: null,
  align: null,             // {robot, centre, dx, dy, dyaw} while aligning a robot's map
  view: { cx: 5.25, cy: 5.25, scale: 40 },
  heatmap: null,
  plan: null,              // the site plan's FeatureCollection (GeoJSON, site metres)
  planImage: null,         // {meta, bitmap}: the plan image and where it lies (site_from_pixel)
  monitoredRangeM: 0,      // from /health: beyond this from every online robot, "not monitored"
  sort: { key: "id", asc: true },
  frameTimes: [],
  events: 0,
  connected: false,
};

export const $ = (id) => document.getElementById(id);

/// The robots the map shows: live ones, or where they were at the instant of the history.
export const shownRobots = () => (state.mode === "history" ? state.historyRobots : state.robots);
/// The alerts the map shows as active: live ones, or those active at the history's instant.
export const shownActiveAlerts = () =>
  state.mode === "history" ? state.historyAlerts : [...state.alerts.values()].filter((a) => a.active);

export const nowNs = () => Date.now() * 1e6;
export const fmtTime = (ns) => new Date(ns / 1e6).toLocaleTimeString([], { hour12: false });
export const ago = (ns) => {
  if (ns == null) return "never";
  const s = Math.max(0, (nowNs() - ns) / 1e9);
  return s < 60 ? `${s.toFixed(1)} s ago` : `${Math.round(s / 60)} min ago`;
};
export const rfc3339 = (ns) => new Date(ns / 1e6).toISOString();
