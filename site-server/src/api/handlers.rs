//! The REST handlers (DESIGN.md §3.4): live state from the snapshot, history from the
//! store through [`blocking`].

use crate::api::ProbeJson;
use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use sitetrack_proto::Id;

use super::json::{
    AlertJson, HealthJson, HeatmapJson, LiveTracksJson, PanoramaBoxJson, PanoramaJson, PlanImageJson, PlanImagePointJson,
    PlanImageUploadJson, PoseJson, RobotJson, RobotPoseJson, RobotPosesJson, RunTransformJson, SafetyReportJson, SiteJson, SitePlanJson,
    SiteTrackJson, TrackPageJson, TrajectoryJson, TransformJson, robot_json, safety_report,
};
use super::params::{
    AlertParams, ApiPath, ApiQuery, CsvParams, HeatmapParams, HistoryParams, LiveParams, PosesParams, SafetyParams, TrajectoryParams,
    decode_cursor, encode_cursor, parse_label_param, parse_limit, parse_range, parse_robot_param, parse_time, rfc3339,
};
use super::{AppState, Problem, ProblemBody};
use crate::store::{HistoryQuery, Store, StoreError};

/// Runs a store call on the blocking pool (the store is synchronous); a failure, or a
/// panic of the call, is a logged 500.
pub(super) async fn blocking<T: Send + 'static>(
    s: &AppState,
    call: impl FnOnce(&dyn Store) -> Result<T, StoreError> + Send + 'static,
) -> Result<T, Problem> {
    let store = s.store.clone();
    tokio::task::spawn_blocking(move || call(store.as_ref())).await.map_err(Problem::internal)?.map_err(Problem::internal)
}

#[utoipa::path(get, path = "/api/v1/health", responses((status = 200, body = HealthJson)))]
pub(super) async fn health(State(s): State<AppState>) -> Json<HealthJson> {
    let reasons = s.health.not_ready();
    Json(HealthJson {
        status: if reasons.is_empty() { "ok" } else { "degraded" }.into(),
        site_id: s.site_id.to_string(),
        version: env!("CARGO_PKG_VERSION").into(),
        stored_rows: s.metrics.stored_rows(),
        reasons,
        monitored_range_m: s.limits.monitored_range_m,
    })
}

fn probe(ok: &str, reasons: Vec<String>) -> Response {
    let status = if reasons.is_empty() { axum::http::StatusCode::OK } else { axum::http::StatusCode::SERVICE_UNAVAILABLE };
    let word = if reasons.is_empty() { ok.to_string() } else { format!("not {ok}") };
    (status, Json(ProbeJson { status: word, reasons })).into_response()
}

/// Liveness: 503 when the ingest task or the store writer is gone (restart the process).
#[utoipa::path(get, path = "/api/v1/health/live", responses((status = 200, body = ProbeJson), (status = 503, body = ProbeJson)))]
pub(super) async fn health_live(State(s): State<AppState>) -> Response {
    probe("live", s.health.not_live())
}

/// Readiness: 503 with the reasons (store failing, a queue nearly full, Zenoh closed,
/// disk low, a task gone).
#[utoipa::path(get, path = "/api/v1/health/ready", responses((status = 200, body = ProbeJson), (status = 503, body = ProbeJson)))]
pub(super) async fn health_ready(State(s): State<AppState>) -> Response {
    probe("ready", s.health.not_ready())
}

/// The sites the token may see: this server's, and the others of its PostgreSQL.
#[utoipa::path(get, path = "/api/v1/sites", responses((status = 200, body = Vec<SiteJson>)))]
pub(super) async fn sites(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
) -> Result<Json<Vec<SiteJson>>, Problem> {
    let others = blocking(&s, |store| store.other_sites()).await?;
    let own = SiteJson { site_id: s.site_id.to_string(), served_here: true };
    let others = others.into_iter().filter(|o| principal.may_see(o)).map(|site_id| SiteJson { site_id, served_here: false });
    Ok(Json(std::iter::once(own).chain(others).collect()))
}

#[utoipa::path(get, path = "/api/v1/robots", responses((status = 200, body = Vec<RobotJson>)))]
pub(super) async fn robots(State(s): State<AppState>) -> Json<Vec<RobotJson>> {
    let now = s.clock.now_ns();
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    Json(live.robots.iter().map(|r| robot_json(r, &s.metrics, now, s.stale_after)).collect())
}

#[utoipa::path(get, path = "/api/v1/tracks/live", params(LiveParams),
    responses((status = 200, body = LiveTracksJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn tracks_live(State(s): State<AppState>, ApiQuery(q): ApiQuery<LiveParams>) -> Result<Json<LiveTracksJson>, Problem> {
    let label = parse_label_param(q.label.as_deref())?;
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    let tracks = live.tracks.iter().filter(|t| label.is_none_or(|l| t.label == l)).map(SiteTrackJson::from).collect();
    Ok(Json(LiveTracksJson { site_id: s.site_id.to_string(), now: rfc3339(s.clock.now_ns()), tracks }))
}

#[utoipa::path(get, path = "/api/v1/tracks", params(HistoryParams),
    responses((status = 200, body = TrackPageJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn tracks_history(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<HistoryParams>,
) -> Result<Json<TrackPageJson>, Problem> {
    let s = s.for_site(&principal, q.site.as_deref()).await?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let robot = parse_robot_param(q.robot.as_deref())?;
    let label = parse_label_param(q.label.as_deref())?;
    let limit = parse_limit(q.limit.as_deref(), 1000, 10_000)?;
    let after = q.cursor.as_deref().map(decode_cursor).transpose()?;
    let query = HistoryQuery { from_ns, to_ns, robot, label, limit, after };
    let rows = blocking(&s, move |store| store.history(&query)).await?;
    let next_cursor = (rows.len() > limit).then(|| rows.get(limit - 1).map(|r| encode_cursor(r.track.stamp_ns, r.row))).flatten();
    Ok(Json(TrackPageJson { items: rows.iter().take(limit).map(|r| SiteTrackJson::from(&r.track)).collect(), next_cursor }))
}

#[utoipa::path(get, path = "/api/v1/tracks/{id}", params(("id" = u64, Path, description = "site track id"), TrajectoryParams),
    responses((status = 200, body = TrajectoryJson), (status = 400, body = ProblemBody, content_type = "application/problem+json"),
        (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn track_by_id(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiPath(id): ApiPath<u64>,
    ApiQuery(q): ApiQuery<TrajectoryParams>,
) -> Result<Json<TrajectoryJson>, Problem> {
    let s = s.for_site(&principal, q.site.as_deref()).await?;
    let now = s.clock.now_ns();
    let to_ns = q.to.as_deref().map(|t| parse_time("to", t)).transpose()?.unwrap_or(now);
    let from_ns = q.from.as_deref().map(|t| parse_time("from", t)).transpose()?.unwrap_or(i64::MIN);
    if from_ns > to_ns {
        return Err(Problem::bad_request("from is after to"));
    }
    let limit = parse_limit(q.limit.as_deref(), 10_000, 100_000)?;
    let (points, (merged_into, merged_from)) =
        blocking(&s, move |store| Ok((store.trajectory(id, from_ns, to_ns, limit)?, store.merges_of(id)?))).await?;
    if points.is_empty() {
        return Err(Problem::not_found(format!("no site track {id} in that time range")));
    }
    Ok(Json(TrajectoryJson { id, merged_into, merged_from, points: points.iter().map(SiteTrackJson::from).collect() }))
}

#[utoipa::path(put, path = "/api/v1/robots/{id}/transform", params(("id" = String, Path, description = "robot id")),
    request_body = TransformJson,
    responses((status = 200, body = RunTransformJson), (status = 400, body = ProblemBody, content_type = "application/problem+json"),
        (status = 404, body = ProblemBody, content_type = "application/problem+json"),
        (status = 409, body = ProblemBody, content_type = "application/problem+json"),
        (status = 503, body = ProblemBody, content_type = "application/problem+json")))]
/// Sets where a robot's map frame sits in the site for its current run (`admin`).
pub(super) async fn put_robot_transform(
    State(s): State<AppState>,
    principal: Option<axum::Extension<crate::auth::Principal>>,
    ApiPath(robot): ApiPath<String>,
    body: Result<Json<TransformJson>, axum::extract::rejection::JsonRejection>,
) -> Result<Json<RunTransformJson>, Problem> {
    let Json(t) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    let robot = Id::parse(&robot).ok_or_else(|| Problem::bad_request(format!("{robot:?} is not a robot id")))?;
    if !(t.yaw_deg.is_finite() && t.yaw_deg.abs() <= 360.0) {
        return Err(Problem::bad_request("yaw_deg must be finite, within +-360"));
    }
    let set_by = principal.map_or_else(|| "local".to_string(), |p| p.0.user);
    let control =
        s.control.clone().ok_or_else(|| Problem::new(axum::http::StatusCode::SERVICE_UNAVAILABLE, "this server takes no changes"))?;
    let (reply, answer) = tokio::sync::oneshot::channel();
    let request = super::Control::SetTransform { robot, site_from_map: [t.x_m, t.y_m, t.yaw_deg.to_radians()], set_by, reply };
    control.send(request).await.map_err(|_| Problem::new(axum::http::StatusCode::SERVICE_UNAVAILABLE, "the ingest task is gone"))?;
    let done = answer.await.map_err(|_| Problem::new(axum::http::StatusCode::SERVICE_UNAVAILABLE, "the ingest task is gone"))?;
    match done {
        Ok(r) => Ok(Json(RunTransformJson {
            robot_id: r.robot_id.to_string(),
            run_id: r.run_id,
            x_m: r.site_from_map[0],
            y_m: r.site_from_map[1],
            yaw_deg: r.site_from_map[2].to_degrees(),
            set_by: r.set_by,
            set_at: rfc3339(r.set_ns),
        })),
        Err(e @ sitetrack_site::TransformRefusal::UnknownRobot) => Err(Problem::not_found(e.to_string())),
        Err(e @ sitetrack_site::TransformRefusal::NoRun) => Err(Problem::new(axum::http::StatusCode::CONFLICT, e.to_string())),
        Err(e) => Err(Problem::bad_request(e.to_string())),
    }
}

#[utoipa::path(get, path = "/api/v1/robots/{id}/panorama", params(("id" = String, Path, description = "the robot")),
    responses((status = 200, body = PanoramaJson), (status = 400, body = ProblemBody, content_type = "application/problem+json"),
        (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// The robot's latest camera thumbnail (its panorama, scaled, with the detector's boxes),
/// if it sends them (`[panorama_thumbnail]` on the robot; off by default).
pub(super) async fn robot_panorama(State(s): State<AppState>, ApiPath(id): ApiPath<String>) -> Result<Json<PanoramaJson>, Problem> {
    let robot = Id::parse(&id).ok_or_else(|| Problem::bad_request(format!("{id:?} is not a robot id")))?;
    let t = s.panoramas.get(&robot).ok_or_else(|| {
        Problem::not_found(format!("no camera thumbnail from {robot} (its [panorama_thumbnail] is off, or it has no camera)"))
    })?;
    use base64::Engine as _;
    Ok(Json(PanoramaJson {
        robot_id: t.robot_id.to_string(),
        stamp: rfc3339(t.stamp_ns),
        stamp_ns: t.stamp_ns,
        width: t.width,
        height: t.height,
        jpeg_base64: base64::engine::general_purpose::STANDARD.encode(&t.jpeg),
        boxes: t
            .boxes
            .iter()
            .map(|b| PanoramaBoxJson {
                u_min: b.u_min,
                u_max: b.u_max,
                top: b.top,
                bottom: b.bottom,
                label: b.label.as_str().into(),
                score: b.score,
            })
            .collect(),
    }))
}

#[utoipa::path(get, path = "/api/v1/robots/poses", params(PosesParams),
    responses((status = 200, body = RobotPosesJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// Where each robot was at an instant (its latest stored pose before it, within
/// `within_s`): what the dashboard's time bar draws for the robots.
pub(super) async fn robot_poses(State(s): State<AppState>, ApiQuery(q): ApiQuery<PosesParams>) -> Result<Json<RobotPosesJson>, Problem> {
    let at_ns = q.at.as_deref().map(|t| parse_time("at", t)).transpose()?.unwrap_or_else(|| s.clock.now_ns());
    let within_s = match q.within_s.as_deref() {
        None => 600,
        Some(t) => t
            .parse::<i64>()
            .ok()
            .filter(|n| (1..=86_400).contains(n))
            .ok_or_else(|| Problem::bad_request(format!("within_s={t:?} must be an integer in 1..=86400")))?,
    };
    let from_ns = at_ns.saturating_sub(within_s * 1_000_000_000);
    let rows = blocking(&s, move |store| store.robot_poses(from_ns, at_ns)).await?;
    let robots = rows
        .into_iter()
        .map(|p| RobotPoseJson {
            robot_id: p.robot_id.to_string(),
            stamp: rfc3339(p.stamp_ns),
            stamp_ns: p.stamp_ns,
            pose: PoseJson { x: p.pose_site[0], y: p.pose_site[1], yaw_rad: p.pose_site[2] },
        })
        .collect();
    Ok(Json(RobotPosesJson { at: rfc3339(at_ns), robots }))
}

#[utoipa::path(get, path = "/api/v1/site/plan",
    responses((status = 200, body = SitePlanJson), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// The site plan an admin set (GeoJSON in site coordinates), drawn under the map.
pub(super) async fn site_plan(State(s): State<AppState>) -> Result<Json<SitePlanJson>, Problem> {
    let stored = blocking(&s, |store| store.plan()).await?;
    let p = stored.ok_or_else(|| Problem::not_found("no site plan was set (PUT /api/v1/site/plan)"))?;
    let plan: serde_json::Value = serde_json::from_str(&p.geojson).map_err(Problem::internal)?;
    let size = crate::plan::validate(&plan, usize::MAX).map_err(Problem::internal)?;
    Ok(Json(SitePlanJson { plan, features: size.features, vertices: size.vertices, set_by: p.set_by, set_at: rfc3339(p.set_ns) }))
}

#[utoipa::path(put, path = "/api/v1/site/plan",
    request_body(content = Object, description = "a GeoJSON FeatureCollection in site coordinates (metres)"),
    responses((status = 200, body = SitePlanJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// Replaces the site plan (`admin`): a GeoJSON FeatureCollection of Point, LineString,
/// Polygon (and Multi-) geometries in site coordinates, metres.
pub(super) async fn put_site_plan(
    State(s): State<AppState>,
    principal: Option<axum::Extension<crate::auth::Principal>>,
    body: Result<Json<serde_json::Value>, axum::extract::rejection::JsonRejection>,
) -> Result<Json<SitePlanJson>, Problem> {
    let Json(plan) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    let size = crate::plan::validate(&plan, s.limits.plan_max_vertices).map_err(Problem::bad_request)?;
    let set_by = principal.map_or_else(|| "local".to_string(), |p| p.0.user);
    let record = crate::plan::PlanRecord { geojson: plan.to_string(), set_by: set_by.clone(), set_ns: s.clock.now_ns() };
    let set_ns = record.set_ns;
    blocking(&s, move |store| store.put_plan(&record)).await?;
    Ok(Json(SitePlanJson { plan, features: size.features, vertices: size.vertices, set_by, set_at: rfc3339(set_ns) }))
}

/// The placement JSON of a stored, checked plan image.
fn plan_image_json(p: &crate::plan::PlanImageRecord) -> Result<PlanImageJson, Problem> {
    let m = crate::plan::site_from_pixel(&p.points, p.width, p.height).map_err(Problem::internal)?;
    Ok(PlanImageJson {
        media_type: p.media_type.clone(),
        width: p.width,
        height: p.height,
        bytes: p.bytes,
        points: p.points.iter().map(|[u, v, x, y]| PlanImagePointJson { pixel: [*u, *v], site: [*x, *y] }).collect(),
        site_from_pixel: m,
        metres_per_pixel: m[0].hypot(m[1]),
        set_by: p.set_by.clone(),
        set_at: rfc3339(p.set_ns),
    })
}

#[utoipa::path(put, path = "/api/v1/site/plan/image", request_body = PlanImageUploadJson,
    responses((status = 200, body = PlanImageJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// Replaces the plan image (`admin`): a PNG or JPEG of the site placed by two reference
/// points (pixel -> site metres), drawn under the map.
pub(super) async fn put_plan_image(
    State(s): State<AppState>,
    principal: Option<axum::Extension<crate::auth::Principal>>,
    body: Result<Json<PlanImageUploadJson>, axum::extract::rejection::JsonRejection>,
) -> Result<Json<PlanImageJson>, Problem> {
    use base64::Engine as _;
    let Json(up) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    let data = base64::engine::general_purpose::STANDARD
        .decode(up.data_base64.as_bytes())
        .map_err(|e| Problem::bad_request(format!("data_base64: {e}")))?;
    let (width, height) = crate::plan::image_size(&up.media_type, &data).map_err(Problem::bad_request)?;
    let [a, b] = up.points.as_slice() else {
        return Err(Problem::bad_request(format!("points: exactly 2 reference points, not {}", up.points.len())));
    };
    let points = [[a.pixel[0], a.pixel[1], a.site[0], a.site[1]], [b.pixel[0], b.pixel[1], b.site[0], b.site[1]]];
    crate::plan::site_from_pixel(&points, width, height).map_err(Problem::bad_request)?;
    let set_by = principal.map_or_else(|| "local".to_string(), |p| p.0.user);
    let record = crate::plan::PlanImageRecord {
        media_type: up.media_type,
        bytes: data.len(),
        width,
        height,
        points,
        set_by,
        set_ns: s.clock.now_ns(),
    };
    let reply = plan_image_json(&record)?;
    blocking(&s, move |store| store.put_plan_image(&record, &data)).await?;
    Ok(Json(reply))
}

#[utoipa::path(get, path = "/api/v1/site/plan/image",
    responses((status = 200, body = PlanImageJson), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// Where the plan image lies in the site (the image: `/site/plan/image/data`).
pub(super) async fn plan_image(State(s): State<AppState>) -> Result<Json<PlanImageJson>, Problem> {
    let stored = blocking(&s, |store| store.plan_image()).await?;
    let p = stored.ok_or_else(|| Problem::not_found("no plan image was set (PUT /api/v1/site/plan/image)"))?;
    Ok(Json(plan_image_json(&p)?))
}

#[utoipa::path(get, path = "/api/v1/site/plan/image/data",
    responses((status = 200, description = "the PNG or JPEG as uploaded"), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// The plan image's file, as uploaded.
pub(super) async fn plan_image_data(State(s): State<AppState>) -> Result<Response, Problem> {
    let stored = blocking(&s, |store| store.plan_image_data()).await?;
    let (media_type, data) = stored.ok_or_else(|| Problem::not_found("no plan image was set (PUT /api/v1/site/plan/image)"))?;
    Ok(([(header::CONTENT_TYPE, media_type), (header::CACHE_CONTROL, "no-store".to_string())], data).into_response())
}

#[utoipa::path(get, path = "/api/v1/alerts", params(AlertParams),
    responses((status = 200, body = Vec<AlertJson>), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn alerts(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<AlertParams>,
) -> Result<Json<Vec<AlertJson>>, Problem> {
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let query = q.query(from_ns, to_ns)?;
    let own = s.site_id.clone();
    let s = s.for_site(&principal, q.site.as_deref()).await?;
    if q.active == Some(true) && s.site_id != own {
        return Err(Problem::bad_request(format!("active=true: site {}'s live alerts are served by its own server", s.site_id)));
    }
    if q.active == Some(true) {
        let live = s.live.read().unwrap_or_else(|p| p.into_inner());
        return Ok(Json(live.alerts.iter().filter(|a| query.admits(a)).take(query.limit).map(AlertJson::from).collect()));
    }
    let rows = blocking(&s, move |store| store.alerts(&query)).await?;
    Ok(Json(rows.iter().map(AlertJson::from).collect()))
}

#[utoipa::path(get, path = "/api/v1/safety", params(SafetyParams),
    responses((status = 200, body = SafetyReportJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn safety(State(s): State<AppState>, ApiQuery(q): ApiQuery<SafetyParams>) -> Result<Json<SafetyReportJson>, Problem> {
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let limit = parse_limit(q.limit.as_deref(), 10_000, 100_000)?;
    let mut rows = blocking(&s, move |store| store.safety_changes(from_ns, to_ns, limit + 1)).await?;
    let truncated = rows.len() > limit;
    rows.truncate(limit);
    Ok(Json(safety_report(&rows, from_ns, to_ns, truncated)))
}

#[utoipa::path(get, path = "/api/v1/heatmap", params(HeatmapParams),
    responses((status = 200, body = HeatmapJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn heatmap(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<HeatmapParams>,
) -> Result<Json<HeatmapJson>, Problem> {
    let s = s.for_site(&principal, q.site.as_deref()).await?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let label = parse_label_param(Some(q.label.as_deref().unwrap_or("person")))?;
    let cell_m = match q.cell_m.as_deref() {
        None => 0.5,
        Some(t) => match t.parse::<f64>() {
            Ok(v) if (0.1..=10.0).contains(&v) => v,
            _ => return Err(Problem::bad_request(format!("cell_m={t:?} must be a number in 0.1..=10"))),
        },
    };
    let cells = blocking(&s, move |store| store.heatmap(from_ns, to_ns, label, cell_m)).await?;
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
pub(super) async fn tracks_csv(
    State(s): State<AppState>,
    axum::Extension(principal): axum::Extension<crate::auth::Principal>,
    ApiQuery(q): ApiQuery<CsvParams>,
) -> Result<Response, Problem> {
    let s = s.for_site(&principal, q.site.as_deref()).await?;
    let (from_ns, to_ns) = parse_range(q.from.as_deref(), q.to.as_deref(), s.clock.now_ns())?;
    let robot = parse_robot_param(q.robot.as_deref())?;
    let label = parse_label_param(q.label.as_deref())?;
    let query = HistoryQuery { from_ns, to_ns, robot, label, limit: CSV_PAGE_ROWS, after: None };
    let cap = s.limits.export_max_rows;
    let count = blocking(&s, {
        let query = query.clone();
        move |store| store.history_count(&query, cap)
    })
    .await?;
    if count > cap {
        return Err(Problem::bad_request(format!("the range holds more than {cap} rows (http.export_max_rows); narrow from/to")));
    }
    // Streamed page by page from a blocking task: memory stays one page per export
    // whatever the range. A store error mid-way ends the body without its last chunk,
    // which the client sees as a broken transfer, not as a short file.
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<axum::body::Bytes, std::io::Error>>(2);
    let store = s.store.clone();
    tokio::task::spawn_blocking(move || csv_pages(store.as_ref(), query, &tx));
    let body = axum::body::Body::from_stream(futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|c| (c, rx)) }));
    Ok((
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8"), (header::CONTENT_DISPOSITION, "attachment; filename=\"site-tracks.csv\"")],
        body,
    )
        .into_response())
}

/// Rows per page (and per chunk) of a CSV export.
const CSV_PAGE_ROWS: usize = 2_000;

/// Sends the CSV of `query` to `tx`, one chunk per page, until done or the client goes.
fn csv_pages(store: &dyn Store, mut query: HistoryQuery, tx: &tokio::sync::mpsc::Sender<Result<axum::body::Bytes, std::io::Error>>) {
    use std::fmt::Write as _;
    let mut out = String::from(SITE_TRACK_CSV_HEADER);
    out.push('\n');
    loop {
        let page = match store.history(&query) {
            Ok(p) => p,
            Err(e) => {
                tracing::error!("CSV export: {e}");
                let _ = tx.blocking_send(Err(std::io::Error::other(e.to_string())));
                return;
            }
        };
        for r in page.iter().take(CSV_PAGE_ROWS) {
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
        }
        if tx.blocking_send(Ok(std::mem::take(&mut out).into())).is_err() {
            return; // the client went away
        }
        match page.get(CSV_PAGE_ROWS - 1) {
            Some(last) if page.len() > CSV_PAGE_ROWS => query.after = Some((last.track.stamp_ns, last.row)),
            _ => return,
        }
    }
}

/// `GET /metrics`: Prometheus text format.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "Prometheus text exposition format", content_type = "text/plain")))]
pub(super) async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s.metrics.render())
}

/// `GET /api/v1/openapi.json`: this document.
#[utoipa::path(get, path = "/api/v1/openapi.json", responses((status = 200, description = "the OpenAPI 3.1 document of this API")))]
pub(super) async fn openapi_json() -> impl IntoResponse {
    Json(super::openapi())
}

/// Any path no route serves.
pub(super) async fn not_found() -> Problem {
    Problem::not_found("no such resource")
}
