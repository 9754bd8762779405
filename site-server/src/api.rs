//! REST API under `/api/v1` (DESIGN.md §3.4), the live stream, `/metrics`, and the
//! OpenAPI document generated from the handlers (utoipa).
//!
//! [`app`] builds the whole `Router` from an [`AppState`], so tests drive it with
//! `tower::ServiceExt::oneshot` and no socket. Errors are RFC 9457
//! `application/problem+json`: client errors say what was wrong; internal errors are
//! logged and answered with a generic 500.

use std::convert::Infallible;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::stream::{self, Stream};
use serde::{Deserialize, Serialize};
use sitetrack_proto::{Id, Label};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;
use tokio::sync::broadcast;
use utoipa::{IntoParams, OpenApi, ToSchema};

use crate::alerts::Alert;
use crate::fusion::SiteTrack;
use crate::ingest::RobotView;
use crate::metrics::Metrics;
use crate::store::{HistoryQuery, Store, parse_label};

/// What the live parts of the API read; the ingest task writes it.
#[derive(Debug, Clone, Default)]
pub struct LiveSnapshot {
    pub tracks: Vec<SiteTrack>,
    pub robots: Vec<RobotView>,
    /// Proximity alerts active now.
    pub alerts: Vec<Alert>,
}

/// A message of the live stream: an SSE event name and its JSON data.
#[derive(Debug, Clone)]
pub struct LiveMessage {
    pub event: &'static str,
    pub data: Arc<str>,
}

/// Shared state of the HTTP side.
#[derive(Clone)]
pub struct AppState {
    pub site_id: Id,
    pub live: Arc<RwLock<LiveSnapshot>>,
    pub store: Arc<dyn Store>,
    pub metrics: Arc<Metrics>,
    pub events: broadcast::Sender<LiveMessage>,
    pub stale_after_ms: u64,
    /// Wall clock, ns since the epoch (tests may pass their own).
    pub clock: fn() -> i64,
    /// Becomes true when the server shuts down: live streams end then.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState").field("site_id", &self.site_id).finish_non_exhaustive()
    }
}

/// Wall clock in ns since the UNIX epoch.
pub fn now_ns() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

/// RFC 3339 text of a stamp.
pub fn rfc3339(stamp_ns: i64) -> String {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(stamp_ns))
        .ok()
        .and_then(|t| t.format(&Rfc3339).ok())
        .unwrap_or_else(|| stamp_ns.to_string())
}

fn parse_time(name: &str, text: &str) -> Result<i64, Problem> {
    let t = OffsetDateTime::parse(text, &Rfc3339)
        .map_err(|e| Problem::bad_request(format!("{name}={text:?} is not an RFC 3339 time such as 2026-06-01T08:00:00Z: {e}")))?;
    i64::try_from(t.unix_timestamp_nanos()).map_err(|_| Problem::bad_request(format!("{name} is out of range")))
}

// ---------------------------------------------------------------- errors

/// An RFC 9457 problem.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ProblemBody {
    /// A URI naming the problem type; `about:blank` when the status says it all.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
}

/// The one error type of the HTTP side.
#[derive(Debug)]
pub struct Problem {
    status: StatusCode,
    detail: String,
}

impl Problem {
    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self { status: StatusCode::BAD_REQUEST, detail: detail.into() }
    }

    pub fn not_found(detail: impl Into<String>) -> Self {
        Self { status: StatusCode::NOT_FOUND, detail: detail.into() }
    }

    /// Logs the cause; the client sees a generic message.
    pub fn internal(cause: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {cause}");
        Self { status: StatusCode::INTERNAL_SERVER_ERROR, detail: "internal error; see the server log".into() }
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let body = ProblemBody {
            kind: "about:blank".into(),
            title: self.status.canonical_reason().unwrap_or("Error").into(),
            status: self.status.as_u16(),
            detail: self.detail,
        };
        let mut r = (self.status, Json(body)).into_response();
        r.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/problem+json"));
        r
    }
}

impl From<QueryRejection> for Problem {
    fn from(r: QueryRejection) -> Self {
        Problem::bad_request(r.body_text())
    }
}

impl From<PathRejection> for Problem {
    fn from(r: PathRejection) -> Self {
        Problem::bad_request(r.body_text())
    }
}

// ---------------------------------------------------------------- JSON shapes

/// A fused site-level track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SiteTrackJson {
    /// Site track id: stable while the track lives, never reused.
    pub id: u64,
    /// `person`, `unknown`, `vehicle`, `other`.
    pub label: String,
    pub confidence: f32,
    /// Site-frame position, m.
    pub x: f64,
    pub y: f64,
    /// Site-frame velocity, m/s.
    pub vx: f64,
    pub vy: f64,
    pub speed_mps: f64,
    /// `moving` or `stationary`.
    pub state: String,
    pub half_width_m: f64,
    /// Position covariance xx, xy, yy, m^2.
    pub covariance: [f64; 3],
    /// Robots whose tracks are fused into this one.
    pub robots: Vec<String>,
    pub stamp: String,
    pub stamp_ns: i64,
    pub first_seen: String,
}

impl From<&SiteTrack> for SiteTrackJson {
    fn from(t: &SiteTrack) -> Self {
        Self {
            id: t.id,
            label: t.label.as_str().into(),
            confidence: t.confidence,
            x: t.position.x,
            y: t.position.y,
            vx: t.velocity.x,
            vy: t.velocity.y,
            speed_mps: t.velocity.norm(),
            state: t.state.as_str().into(),
            half_width_m: t.half_width,
            covariance: [t.covariance[(0, 0)], t.covariance[(0, 1)], t.covariance[(1, 1)]],
            robots: t.robots.iter().map(|r| r.to_string()).collect(),
            stamp: rfc3339(t.stamp_ns),
            stamp_ns: t.stamp_ns,
            first_seen: rfc3339(t.first_seen_ns),
        }
    }
}

/// A robot pose in the site frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PoseJson {
    pub x: f64,
    pub y: f64,
    pub yaw_rad: f64,
}

/// One robot of the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RobotJson {
    pub robot_id: String,
    /// `online`, `stale` (token up, silent) or `offline`.
    pub state: String,
    pub online: bool,
    /// Has a map->site transform in the configuration.
    pub configured: bool,
    pub last_seen: Option<String>,
    pub last_seen_ns: Option<i64>,
    pub pose: Option<PoseJson>,
    pub frame_rate_hz: Option<f64>,
    /// Scan stamp to arrival at the server, ms (exponential average).
    pub latency_ms: Option<f64>,
    /// The agent's processing time per frame, ms.
    pub pipeline_ms: Option<f64>,
    pub run_id: Option<u64>,
    pub last_seq: Option<u64>,
    pub agent_version: Option<String>,
    pub frames_in: u64,
    pub frames_recovered: u64,
    pub seq_gap_frames: u64,
}

/// JSON of a robot as the API shows it at `now_ns`.
pub fn robot_json(r: &RobotView, metrics: &Metrics, now_ns: i64, stale_after_ms: u64) -> RobotJson {
    let presence = r.presence(now_ns, stale_after_ms);
    let c = metrics.robot_counters(r.robot_id.as_str());
    RobotJson {
        robot_id: r.robot_id.to_string(),
        state: presence.as_str().into(),
        online: presence == crate::ingest::Presence::Online,
        configured: r.configured,
        last_seen: r.last_seen_ns.map(rfc3339),
        last_seen_ns: r.last_seen_ns,
        pose: r.pose_site.map(|[x, y, yaw_rad]| PoseJson { x, y, yaw_rad }),
        frame_rate_hz: r.frame_rate_hz,
        latency_ms: r.latency_ms,
        pipeline_ms: r.pipeline_ms,
        run_id: r.run_id,
        last_seq: r.last_seq,
        agent_version: r.agent_version.clone(),
        frames_in: c.frames_in,
        frames_recovered: c.frames_recovered,
        seq_gap_frames: c.seq_gap_frames,
    }
}

/// A proximity alert: a worker closer to a robot than the configured distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertJson {
    pub track_id: u64,
    pub robot_id: String,
    pub active: bool,
    pub started: String,
    pub started_ns: i64,
    pub ended: Option<String>,
    pub ended_ns: Option<i64>,
    /// Closest distance while the alert lasted (so far), m.
    pub min_distance_m: f64,
    /// Worker's site-frame position at the closest distance, m.
    pub x: f64,
    pub y: f64,
}

impl From<&Alert> for AlertJson {
    fn from(a: &Alert) -> Self {
        Self {
            track_id: a.track_id,
            robot_id: a.robot_id.to_string(),
            active: a.ended_ns.is_none(),
            started: rfc3339(a.started_ns),
            started_ns: a.started_ns,
            ended: a.ended_ns.map(rfc3339),
            ended_ns: a.ended_ns,
            min_distance_m: a.min_distance_m,
            x: a.position[0],
            y: a.position[1],
        }
    }
}

/// Site-track updates per cell over a time range (a presence heatmap).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct HeatmapJson {
    pub cell_m: f64,
    /// Site-frame corner of cell (0, 0): `[x, y]`, m.
    pub origin: [f64; 2],
    pub cols: usize,
    pub rows: usize,
    /// Row-major counts, `rows * cols`, row 0 at `origin.y`.
    pub counts: Vec<u64>,
    pub max: u64,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct HealthJson {
    pub status: String,
    pub site_id: String,
    pub version: String,
    pub stored_rows: u64,
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct LiveTracksJson {
    pub site_id: String,
    /// Server time of the answer.
    pub now: String,
    pub tracks: Vec<SiteTrackJson>,
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TrackPageJson {
    pub items: Vec<SiteTrackJson>,
    /// Pass as `cursor` for the next page; absent on the last page.
    pub next_cursor: Option<String>,
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TrajectoryJson {
    pub id: u64,
    pub points: Vec<SiteTrackJson>,
}

// ---------------------------------------------------------------- queries

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct LiveParams {
    /// Only tracks with this label.
    pub label: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HistoryParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Only updates a robot contributed to.
    pub robot: Option<String>,
    /// Only updates with this label.
    pub label: Option<String>,
    /// Page size, 1..=10000 (default 1000).
    pub limit: Option<String>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AlertParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// `true`: only the alerts active now.
    pub active: Option<bool>,
    /// At most this many, 1..=10000 (default 1000), newest first.
    pub limit: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HeatmapParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Only this label (default `person`).
    pub label: Option<String>,
    /// Cell edge in metres, 0.1..=10 (default 0.5).
    pub cell_m: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CsvParams {
    pub from: Option<String>,
    pub to: Option<String>,
    pub robot: Option<String>,
    pub label: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrajectoryParams {
    pub from: Option<String>,
    pub to: Option<String>,
    /// At most this many points, 1..=100000 (default 10000).
    pub limit: Option<String>,
}

const HOUR_NS: i64 = 3_600_000_000_000;

fn parse_label_param(label: Option<&str>) -> Result<Option<Label>, Problem> {
    label
        .map(|l| parse_label(l).ok_or_else(|| Problem::bad_request(format!("label={l:?} is not one of unknown, person, vehicle, other"))))
        .transpose()
}

fn parse_robot_param(robot: Option<&str>) -> Result<Option<Id>, Problem> {
    robot.map(|r| Id::parse(r).ok_or_else(|| Problem::bad_request(format!("robot={r:?} is not an id of [a-z0-9_-]{{1,64}}")))).transpose()
}

fn parse_limit(text: Option<&str>, default: usize, max: usize) -> Result<usize, Problem> {
    let Some(t) = text else { return Ok(default) };
    match t.parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(Problem::bad_request(format!("limit={t:?} must be an integer in 1..={max}"))),
    }
}

fn parse_range(from: Option<&str>, to: Option<&str>, now: i64) -> Result<(i64, i64), Problem> {
    let to_ns = to.map(|t| parse_time("to", t)).transpose()?.unwrap_or(now);
    let from_ns = from.map(|t| parse_time("from", t)).transpose()?.unwrap_or(to_ns.saturating_sub(HOUR_NS));
    if from_ns > to_ns {
        return Err(Problem::bad_request("from is after to"));
    }
    Ok((from_ns, to_ns))
}

/// Cursors are `{stamp_ns}.{row}` in hex: opaque to clients, checked on the way in.
fn encode_cursor(stamp_ns: i64, row: i64) -> String {
    format!("{:x}.{:x}", stamp_ns as u64, row as u64)
}

fn decode_cursor(text: &str) -> Result<(i64, i64), Problem> {
    let bad = || Problem::bad_request(format!("cursor={text:?} is not a cursor this server issued"));
    let (a, b) = text.split_once('.').ok_or_else(bad)?;
    let stamp = u64::from_str_radix(a, 16).map_err(|_| bad())? as i64;
    let row = u64::from_str_radix(b, 16).map_err(|_| bad())? as i64;
    Ok((stamp, row))
}

// ---------------------------------------------------------------- handlers

#[utoipa::path(get, path = "/api/v1/health", responses((status = 200, body = HealthJson)))]
async fn health(State(s): State<AppState>) -> Json<HealthJson> {
    Json(HealthJson {
        status: "ok".into(),
        site_id: s.site_id.to_string(),
        version: env!("CARGO_PKG_VERSION").into(),
        stored_rows: s.metrics.stored_rows(),
    })
}

#[utoipa::path(get, path = "/api/v1/robots", responses((status = 200, body = Vec<RobotJson>)))]
async fn robots(State(s): State<AppState>) -> Json<Vec<RobotJson>> {
    let now = (s.clock)();
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    Json(live.robots.iter().map(|r| robot_json(r, &s.metrics, now, s.stale_after_ms)).collect())
}

#[utoipa::path(get, path = "/api/v1/tracks/live", params(LiveParams),
    responses((status = 200, body = LiveTracksJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
async fn tracks_live(State(s): State<AppState>, q: Result<Query<LiveParams>, QueryRejection>) -> Result<Json<LiveTracksJson>, Problem> {
    let Query(q) = q?;
    let label = parse_label_param(q.label.as_deref())?;
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    let tracks = live.tracks.iter().filter(|t| label.is_none_or(|l| t.label == l)).map(SiteTrackJson::from).collect();
    Ok(Json(LiveTracksJson { site_id: s.site_id.to_string(), now: rfc3339((s.clock)()), tracks }))
}

#[utoipa::path(get, path = "/api/v1/tracks", params(HistoryParams),
    responses((status = 200, body = TrackPageJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
async fn tracks_history(
    State(s): State<AppState>,
    q: Result<Query<HistoryParams>, QueryRejection>,
) -> Result<Json<TrackPageJson>, Problem> {
    let Query(q) = q?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), (s.clock)())?;
    let robot = parse_robot_param(q.robot.as_deref())?;
    let label = parse_label_param(q.label.as_deref())?;
    let limit = parse_limit(q.limit.as_deref(), 1000, 10_000)?;
    let after = q.cursor.as_deref().map(decode_cursor).transpose()?;
    let query = HistoryQuery { from_ns, to_ns, robot, label, limit, after };
    let store = s.store.clone();
    let rows = tokio::task::spawn_blocking(move || store.history(&query)).await.map_err(Problem::internal)?.map_err(Problem::internal)?;
    let next_cursor = (rows.len() > limit).then(|| rows.get(limit - 1).map(|r| encode_cursor(r.track.stamp_ns, r.row))).flatten();
    Ok(Json(TrackPageJson { items: rows.iter().take(limit).map(|r| SiteTrackJson::from(&r.track)).collect(), next_cursor }))
}

#[utoipa::path(get, path = "/api/v1/tracks/{id}", params(("id" = u64, Path, description = "site track id"), TrajectoryParams),
    responses((status = 200, body = TrajectoryJson), (status = 400, body = ProblemBody, content_type = "application/problem+json"),
        (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
async fn track_by_id(
    State(s): State<AppState>,
    id: Result<Path<u64>, PathRejection>,
    q: Result<Query<TrajectoryParams>, QueryRejection>,
) -> Result<Json<TrajectoryJson>, Problem> {
    let Path(id) = id?;
    let Query(q) = q?;
    let now = (s.clock)();
    let to_ns = q.to.as_deref().map(|t| parse_time("to", t)).transpose()?.unwrap_or(now);
    let from_ns = q.from.as_deref().map(|t| parse_time("from", t)).transpose()?.unwrap_or(i64::MIN);
    if from_ns > to_ns {
        return Err(Problem::bad_request("from is after to"));
    }
    let limit = parse_limit(q.limit.as_deref(), 10_000, 100_000)?;
    let store = s.store.clone();
    let points = tokio::task::spawn_blocking(move || store.trajectory(id, from_ns, to_ns, limit))
        .await
        .map_err(Problem::internal)?
        .map_err(Problem::internal)?;
    if points.is_empty() {
        return Err(Problem::not_found(format!("no site track {id} in that time range")));
    }
    Ok(Json(TrajectoryJson { id, points: points.iter().map(SiteTrackJson::from).collect() }))
}

#[utoipa::path(get, path = "/api/v1/alerts", params(AlertParams),
    responses((status = 200, body = Vec<AlertJson>), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
async fn alerts(State(s): State<AppState>, q: Result<Query<AlertParams>, QueryRejection>) -> Result<Json<Vec<AlertJson>>, Problem> {
    let Query(q) = q?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), (s.clock)())?;
    let limit = parse_limit(q.limit.as_deref(), 1000, 10_000)?;
    if q.active == Some(true) {
        let live = s.live.read().unwrap_or_else(|p| p.into_inner());
        return Ok(Json(live.alerts.iter().take(limit).map(AlertJson::from).collect()));
    }
    let store = s.store.clone();
    let rows = tokio::task::spawn_blocking(move || store.alerts(from_ns, to_ns, limit))
        .await
        .map_err(Problem::internal)?
        .map_err(Problem::internal)?;
    Ok(Json(rows.iter().map(AlertJson::from).collect()))
}

#[utoipa::path(get, path = "/api/v1/heatmap", params(HeatmapParams),
    responses((status = 200, body = HeatmapJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
async fn heatmap(State(s): State<AppState>, q: Result<Query<HeatmapParams>, QueryRejection>) -> Result<Json<HeatmapJson>, Problem> {
    let Query(q) = q?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), (s.clock)())?;
    let label = parse_label_param(Some(q.label.as_deref().unwrap_or("person")))?;
    let cell_m = match q.cell_m.as_deref() {
        None => 0.5,
        Some(t) => match t.parse::<f64>() {
            Ok(v) if (0.1..=10.0).contains(&v) => v,
            _ => return Err(Problem::bad_request(format!("cell_m={t:?} must be a number in 0.1..=10"))),
        },
    };
    let store = s.store.clone();
    let cells = tokio::task::spawn_blocking(move || store.heatmap(from_ns, to_ns, label, cell_m))
        .await
        .map_err(Problem::internal)?
        .map_err(Problem::internal)?;
    let (Some(min_x), Some(max_x), Some(min_y), Some(max_y)) = (
        cells.iter().map(|c| c.0).min(),
        cells.iter().map(|c| c.0).max(),
        cells.iter().map(|c| c.1).min(),
        cells.iter().map(|c| c.1).max(),
    ) else {
        return Ok(Json(HeatmapJson { cell_m, origin: [0.0, 0.0], cols: 0, rows: 0, counts: Vec::new(), max: 0 }));
    };
    let cols = usize::try_from(max_x - min_x + 1).unwrap_or(0);
    let rows = usize::try_from(max_y - min_y + 1).unwrap_or(0);
    if cols.saturating_mul(rows) > 4_000_000 {
        return Err(Problem::bad_request("the heatmap would have more than 4 million cells; use a larger cell_m"));
    }
    let mut counts = vec![0u64; cols * rows];
    for (ix, iy, n) in &cells {
        let (c, r) = ((ix - min_x) as usize, (iy - min_y) as usize);
        if let Some(v) = counts.get_mut(r * cols + c) {
            *v = *n;
        }
    }
    let max = counts.iter().copied().max().unwrap_or(0);
    Ok(Json(HeatmapJson { cell_m, origin: [min_x as f64 * cell_m, min_y as f64 * cell_m], cols, rows, counts, max }))
}

/// Header of the site-track CSV export.
pub const SITE_TRACK_CSV_HEADER: &str = "stamp,stamp_ns,track_id,label,confidence,x,y,vx,vy,state,robots";

#[utoipa::path(get, path = "/api/v1/tracks.csv", params(CsvParams),
    responses((status = 200, description = "text/csv of site-track updates, oldest first", content_type = "text/csv"),
        (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
async fn tracks_csv(State(s): State<AppState>, q: Result<Query<CsvParams>, QueryRejection>) -> Result<Response, Problem> {
    let Query(q) = q?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), (s.clock)())?;
    let robot = parse_robot_param(q.robot.as_deref())?;
    let label = parse_label_param(q.label.as_deref())?;
    let store = s.store.clone();
    const MAX_ROWS: usize = 1_000_000;
    let text = tokio::task::spawn_blocking(move || -> Result<String, crate::store::StoreError> {
        use std::fmt::Write as _;
        let mut out = String::from(SITE_TRACK_CSV_HEADER);
        out.push('\n');
        let mut after = None;
        let mut written = 0;
        loop {
            let page = store.history(&HistoryQuery { from_ns, to_ns, robot: robot.clone(), label, limit: 10_000, after })?;
            for r in page.iter().take(10_000) {
                let t = &r.track;
                let robots = t.robots.iter().map(Id::as_str).collect::<Vec<_>>().join(" ");
                let _ = writeln!(
                    out,
                    "{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{},{}",
                    rfc3339(t.stamp_ns),
                    t.stamp_ns,
                    t.id,
                    t.label.as_str(),
                    t.confidence,
                    t.position.x,
                    t.position.y,
                    t.velocity.x,
                    t.velocity.y,
                    t.state.as_str(),
                    robots
                );
                written += 1;
            }
            match page.get(9_999) {
                Some(last) if page.len() > 10_000 && written < MAX_ROWS => after = Some((last.track.stamp_ns, last.row)),
                _ => break,
            }
        }
        Ok(out)
    })
    .await
    .map_err(Problem::internal)?
    .map_err(Problem::internal)?;
    Ok((
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8"), (header::CONTENT_DISPOSITION, "attachment; filename=\"site-tracks.csv\"")],
        text,
    )
        .into_response())
}

/// Live stream (Server-Sent Events): `snapshot` first (all live tracks and robots),
/// then `tracks` after every fused frame, `alert` when a proximity alert starts or ends,
/// and `robots` every second and on changes.
/// A client that falls behind gets a fresh `snapshot` instead of the messages it missed.
#[utoipa::path(get, path = "/api/v1/stream", responses((status = 200, description = "text/event-stream of snapshot, tracks and robots events")))]
async fn live_stream(State(s): State<AppState>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let rx = s.events.subscribe();
    let first = snapshot_event(&s);
    let stream = stream::unfold((Some(first), rx, s), |(pending, mut rx, mut s)| async move {
        if let Some(ev) = pending {
            return Some((Ok(ev), (None, rx, s)));
        }
        if *s.shutdown.borrow() {
            return None;
        }
        let shutdown = async {
            // A dropped sender (no server owns the state) means no shutdown will come.
            if s.shutdown.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        let received = tokio::select! {
            r = rx.recv() => r,
            _ = shutdown => return None,
        };
        match received {
            Ok(m) => Some((Ok(Event::default().event(m.event).data(&*m.data)), (None, rx, s))),
            Err(broadcast::error::RecvError::Lagged(_)) => {
                s.metrics.stream_lagged();
                let ev = snapshot_event(&s);
                Some((Ok(ev), (None, rx, s)))
            }
            Err(broadcast::error::RecvError::Closed) => None,
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
}

/// The `snapshot` event's data.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SnapshotJson {
    pub tracks: Vec<SiteTrackJson>,
    pub robots: Vec<RobotJson>,
    pub alerts: Vec<AlertJson>,
}

fn snapshot_event(s: &AppState) -> Event {
    let now = (s.clock)();
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    let snap = SnapshotJson {
        tracks: live.tracks.iter().map(SiteTrackJson::from).collect(),
        robots: live.robots.iter().map(|r| robot_json(r, &s.metrics, now, s.stale_after_ms)).collect(),
        alerts: live.alerts.iter().map(AlertJson::from).collect(),
    };
    Event::default().event("snapshot").data(serde_json::to_string(&snap).unwrap_or_default())
}

async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s.metrics.render())
}

#[derive(OpenApi)]
#[openapi(
    info(title = "sitetrack site-server", description = "Fused worker tracks of a construction site, from its robots."),
    paths(health, robots, tracks_live, tracks_history, track_by_id, live_stream),
    components(schemas(
        ProblemBody,
        SiteTrackJson,
        RobotJson,
        PoseJson,
        HealthJson,
        LiveTracksJson,
        TrackPageJson,
        TrajectoryJson,
        SnapshotJson
    ))
)]
struct ApiDoc;

/// The OpenAPI document.
pub fn openapi() -> utoipa::openapi::OpenApi {
    ApiDoc::openapi()
}

async fn openapi_json() -> impl IntoResponse {
    Json(openapi())
}

async fn not_found() -> Problem {
    Problem::not_found("no such resource")
}

/// The dashboard (`web/`), compiled into the binary.
mod web {
    pub const INDEX_HTML: &str = include_str!("../../web/index.html");
    pub const APP_JS: &str = include_str!("../../web/app.js");
    pub const STYLE_CSS: &str = include_str!("../../web/style.css");
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type), (header::CACHE_CONTROL, "no-cache")], body).into_response()
}

/// The whole HTTP application.
pub fn app(state: AppState) -> Router {
    Router::new()
        .route("/", get(|| async { asset("text/html; charset=utf-8", web::INDEX_HTML) }))
        .route("/app.js", get(|| async { asset("text/javascript; charset=utf-8", web::APP_JS) }))
        .route("/style.css", get(|| async { asset("text/css; charset=utf-8", web::STYLE_CSS) }))
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .route("/api/v1/alerts", get(alerts))
        .route("/api/v1/heatmap", get(heatmap))
        .route("/api/v1/tracks.csv", get(tracks_csv))
        .route("/api/v1/health", get(health))
        .route("/api/v1/robots", get(robots))
        .route("/api/v1/tracks/live", get(tracks_live))
        .route("/api/v1/tracks", get(tracks_history))
        .route("/api/v1/tracks/{id}", get(track_by_id))
        .route("/api/v1/stream", get(live_stream))
        .route("/api/v1/openapi.json", get(openapi_json))
        .route("/metrics", get(metrics))
        .fallback(not_found)
        .with_state(state)
}
