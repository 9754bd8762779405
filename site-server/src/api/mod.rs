//! REST API under `/api/v1` (DESIGN.md §3.4), the live stream, `/metrics`, the
//! dashboard's files, and the OpenAPI document generated from the handlers (utoipa).
//!
//! [`app`] builds the whole `Router` from an [`AppState`], so tests drive it with
//! `tower::ServiceExt::oneshot` and no socket. Every route is registered through a
//! [`Routes`] table that records its method and path; a test checks that table against
//! the OpenAPI document both ways. Errors are RFC 9457 `application/problem+json`
//! ([`Problem`]).

mod assets;
mod guard;
mod handlers;
mod json;
mod params;
mod problem;
mod reports;
mod stream;
mod supervision;

use std::sync::{Arc, RwLock};

use axum::Router;
use axum::http::{Method, StatusCode};
use axum::routing::{MethodRouter, delete, get, post, put};
use sitetrack_common::Clock;
use sitetrack_proto::Id;
use tokio::sync::broadcast;
use utoipa::OpenApi;

pub use guard::{Access, HttpLimits};
pub use handlers::SITE_TRACK_CSV_HEADER;
pub use json::{
    AlertActionJson, AlertCommentJson, AlertJson, HealthJson, HeatmapJson, LiveTracksJson, MuteJson, OffsetJson, PanoramaBoxJson,
    PanoramaJson, PlanImageJson, PlanImagePointJson, PlanImageUploadJson, PoseJson, ProbeJson, RobotJson, RobotPoseJson, RobotPosesJson,
    RobotTransformJson, RunTransformJson, SafetyChangeJson, SafetyJson, SafetyReportJson, SafetyRobotJson, ShiftJson, SiteJson,
    SitePlanJson, SiteTrackJson, TrackPageJson, TrajectoryJson, TransformJson, ZoneJson, ZoneSpecJson, robot_json, safety_report,
};
pub use params::rfc3339;
pub use problem::{Problem, ProblemBody};
pub use reports::ReportJson;
pub use stream::SnapshotJson;
pub use supervision::load_zones;

use crate::auth::Scope;
use crate::fusion::SiteTrack;
use crate::ingest::RobotView;
use crate::metrics::Metrics;
use crate::store::Store;

/// What the live parts of the API read; the ingest task writes it.
#[derive(Debug, Clone, Default)]
pub struct LiveSnapshot {
    /// The live site tracks.
    pub tracks: Vec<SiteTrack>,
    /// Every robot known, with its presence.
    pub robots: Vec<RobotView>,
    /// Alerts active now, with what people did about them.
    pub alerts: Vec<crate::store::StoredAlert>,
}

/// A message of the live stream: an SSE event name and its JSON data.
#[derive(Debug, Clone)]
pub struct LiveMessage {
    /// The SSE event name: `tracks`, `robots`, `alert`.
    pub event: &'static str,
    /// Its JSON data.
    pub data: Arc<str>,
    /// For `tracks` events: the data with only what changed since the previous `tracks`
    /// event (the stream's `?tracks=changes`).
    pub changes: Option<Arc<str>>,
}

/// Shared state of the HTTP side.
#[derive(Clone)]
pub struct AppState {
    /// The site this server serves.
    pub site_id: Id,
    /// What the ingest task last published.
    pub live: Arc<RwLock<LiveSnapshot>>,
    /// The history.
    pub store: Arc<dyn Store>,
    /// Counters and latencies.
    pub metrics: Arc<Metrics>,
    /// The live stream's broadcast.
    pub events: broadcast::Sender<LiveMessage>,
    /// A robot silent this long is `stale`.
    pub stale_after: std::time::Duration,
    /// Wall clock (tests pass a [`sitetrack_common::ManualClock`]).
    pub clock: Arc<dyn Clock>,
    /// Becomes true when the server shuts down: live streams end then.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
    /// The API tokens.
    pub auth: Arc<crate::auth::Auth>,
    /// What the health probes report.
    pub health: Arc<crate::health::Health>,
    /// Host rule, timeouts and caps.
    pub limits: Arc<HttpLimits>,
    /// Requests to the ingest task (none: changes answer 503).
    pub control: Option<tokio::sync::mpsc::Sender<Control>>,
    /// Held while zones change, so the ingest task gets the sets in the order stored.
    pub zone_changes: Arc<tokio::sync::Mutex<()>>,
    /// Alert events to the webhooks (none configured: None).
    pub webhooks: Option<crate::webhooks::Outbox>,
    /// The robots' latest camera thumbnails.
    pub panoramas: Arc<Panoramas>,
}

/// The robots' latest camera thumbnails (`sitetrack/{site}/robot/{robot}/panorama`), in
/// memory only: a picture of the site now, not history.
#[derive(Debug, Default)]
pub struct Panoramas {
    latest: std::sync::Mutex<std::collections::BTreeMap<Id, Arc<sitetrack_proto::PanoramaThumbnail>>>,
    /// Thumbnails taken.
    pub accepted: std::sync::atomic::AtomicU64,
    /// Thumbnails refused: malformed, of another site, or from a key naming another robot.
    pub rejected: std::sync::atomic::AtomicU64,
}

/// Robots whose thumbnails are kept at most (a flood of made-up robot ids stops here).
const MAX_PANORAMA_ROBOTS: usize = 256;

impl Panoramas {
    /// Takes a thumbnail sample of `key` for `site`; returns whether it was kept.
    pub fn accept(&self, site: &Id, key: &str, payload: &[u8]) -> bool {
        use std::sync::atomic::Ordering::Relaxed;
        let ok = sitetrack_proto::keys::parse(key).and_then(|(key_site, key_robot)| {
            let t = sitetrack_proto::PanoramaThumbnail::decode(payload).ok()?;
            (key_site == *site && t.site_id == *site && t.robot_id == key_robot).then_some(t)
        });
        let Some(t) = ok else {
            self.rejected.fetch_add(1, Relaxed);
            return false;
        };
        let mut latest = self.latest.lock().unwrap_or_else(|p| p.into_inner());
        let newer = latest.get(&t.robot_id).is_none_or(|old| t.stamp_ns >= old.stamp_ns);
        if !newer || (!latest.contains_key(&t.robot_id) && latest.len() >= MAX_PANORAMA_ROBOTS) {
            self.rejected.fetch_add(1, Relaxed);
            return false;
        }
        latest.insert(t.robot_id.clone(), Arc::new(t));
        self.accepted.fetch_add(1, Relaxed);
        true
    }

    /// The robot's latest thumbnail.
    pub fn get(&self, robot: &Id) -> Option<Arc<sitetrack_proto::PanoramaThumbnail>> {
        self.latest.lock().unwrap_or_else(|p| p.into_inner()).get(robot).cloned()
    }
}

impl AppState {
    /// This state for `site`: itself for none or its own site; else a read-only view of
    /// another site of its PostgreSQL, if the token may see that site (403) and the store
    /// holds it (404).
    pub(super) async fn for_site(&self, principal: &crate::auth::Principal, site: Option<&str>) -> Result<AppState, Problem> {
        let Some(site) = site.filter(|x| *x != self.site_id.as_str()) else { return Ok(self.clone()) };
        let id = Id::parse(site).ok_or_else(|| Problem::bad_request(format!("site={site:?} is not a site id")))?;
        if !principal.may_see(site) {
            return Err(Problem::new(StatusCode::FORBIDDEN, format!("this token lacks site {site}")));
        }
        let name = site.to_string();
        let view = handlers::blocking(self, move |store| store.site_view(&name))
            .await?
            .ok_or_else(|| Problem::new(StatusCode::NOT_FOUND, format!("this server's store holds no site {site}")))?;
        Ok(AppState { site_id: id, store: view, ..self.clone() })
    }
}

/// What the API asks of the ingest task.
#[derive(Debug)]
pub enum Control {
    /// Set a robot's map-to-site transform for its current run.
    SetTransform {
        /// The robot.
        robot: Id,
        /// x, y (m), yaw (rad).
        site_from_map: [f64; 3],
        /// The token's user.
        set_by: String,
        /// The answer.
        reply: tokio::sync::oneshot::Sender<Result<sitetrack_site::RunTransformRecord, sitetrack_site::TransformRefusal>>,
    },
    /// The zones are now these (as stored).
    SetZones {
        /// Every zone.
        zones: Vec<sitetrack_site::Zone>,
    },
    /// A zone is muted until then (None: unmuted).
    Mute {
        /// The zone.
        zone: Id,
        /// ns since the epoch.
        until_ns: Option<i64>,
    },
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState").field("site_id", &self.site_id).finish_non_exhaustive()
    }
}

/// Routes as they are registered: the router, and the method, path and access of each,
/// so that what is served and what is documented can be compared and every route has a
/// stated access.
#[derive(Debug)]
pub struct Routes<S = AppState> {
    router: Router<S>,
    table: Vec<(Method, &'static str)>,
    access: Vec<((Method, &'static str), Access)>,
}

impl<S: Clone + Send + Sync + 'static> Default for Routes<S> {
    fn default() -> Self {
        Self { router: Router::new(), table: Vec::new(), access: Vec::new() }
    }
}

impl<S: Clone + Send + Sync + 'static> Routes<S> {
    /// Serves `handler` (one method's) at `path` to requests with `access`.
    pub fn route(mut self, method: Method, path: &'static str, access: Access, handler: MethodRouter<S>) -> Self {
        self.router = self.router.route(path, handler);
        self.access.push(((method.clone(), path), access));
        self.table.push((method, path));
        self
    }

    /// Method and path of every route, in registration order.
    pub fn table(&self) -> &[(Method, &'static str)] {
        &self.table
    }

    /// The routes with their state given.
    pub fn with_state<T>(self, state: S) -> Routes<T> {
        Routes { router: self.router.with_state(state), table: self.table, access: self.access }
    }
}

impl Routes<()> {
    /// Adds another table's routes (the demo's controls).
    pub fn merge(mut self, other: Routes<()>) -> Self {
        self.router = self.router.merge(other.router);
        self.table.extend(other.table);
        self.access.extend(other.access);
        self
    }

    /// The router, for serving, behind the guard (host, token and scope, JSON bodies,
    /// request timeout) of `state`.
    pub fn into_router(self, state: AppState) -> Router {
        let mut table = guard::AccessTable::new();
        for ((method, path), access) in self.access {
            table.entry(method).or_default().insert(path, access);
        }
        self.router.route_layer(axum::middleware::from_fn_with_state((state, Arc::new(table)), guard::guard))
    }
}

/// The API's own routes (the dashboard's files excluded).
fn api_routes() -> Routes {
    Routes::default()
        .route(Method::GET, "/api/v1/health", Access::Open, get(handlers::health))
        .route(Method::GET, "/api/v1/health/live", Access::Open, get(handlers::health_live))
        .route(Method::GET, "/api/v1/health/ready", Access::Open, get(handlers::health_ready))
        .route(Method::GET, "/api/v1/sites", Access::Needs(Scope::Read), get(handlers::sites))
        .route(Method::GET, "/api/v1/robots", Access::Needs(Scope::Read), get(handlers::robots))
        .route(Method::PUT, "/api/v1/robots/{id}/transform", Access::Needs(Scope::Admin), axum::routing::put(handlers::put_robot_transform))
        .route(Method::GET, "/api/v1/robots/poses", Access::Needs(Scope::Read), get(handlers::robot_poses))
        .route(Method::GET, "/api/v1/robots/{id}/panorama", Access::Needs(Scope::Read), get(handlers::robot_panorama))
        .route(Method::GET, "/api/v1/site/plan", Access::Needs(Scope::Read), get(handlers::site_plan))
        .route(Method::PUT, "/api/v1/site/plan", Access::Needs(Scope::Admin), axum::routing::put(handlers::put_site_plan))
        .route(Method::GET, "/api/v1/site/plan/image", Access::Needs(Scope::Read), get(handlers::plan_image))
        .route(Method::PUT, "/api/v1/site/plan/image", Access::Needs(Scope::Admin), axum::routing::put(handlers::put_plan_image))
        .route(Method::GET, "/api/v1/site/plan/image/data", Access::Needs(Scope::Read), get(handlers::plan_image_data))
        .route(Method::GET, "/api/v1/tracks/live", Access::Needs(Scope::Read), get(handlers::tracks_live))
        .route(Method::GET, "/api/v1/tracks", Access::Needs(Scope::Read), get(handlers::tracks_history))
        .route(Method::GET, "/api/v1/tracks/{id}", Access::Needs(Scope::Read), get(handlers::track_by_id))
        .route(Method::GET, "/api/v1/tracks.csv", Access::Needs(Scope::Export), get(handlers::tracks_csv))
        .route(Method::GET, "/api/v1/alerts", Access::Needs(Scope::Read), get(handlers::alerts))
        .route(Method::POST, "/api/v1/alerts/{id}/acknowledge", Access::Needs(Scope::Operate), post(supervision::acknowledge_alert))
        .route(Method::POST, "/api/v1/alerts/{id}/resolve", Access::Needs(Scope::Operate), post(supervision::resolve_alert))
        .route(Method::GET, "/api/v1/reports", Access::Needs(Scope::Read), get(reports::report_json))
        .route(Method::GET, "/api/v1/reports.csv", Access::Needs(Scope::Export), get(reports::report_csv))
        .route(Method::GET, "/api/v1/reports.html", Access::Needs(Scope::Read), get(reports::report_html))
        .route(Method::GET, "/api/v1/zones", Access::Needs(Scope::Read), get(supervision::zones))
        .route(Method::POST, "/api/v1/zones", Access::Needs(Scope::Admin), post(supervision::create_zone))
        .route(Method::PUT, "/api/v1/zones/{id}", Access::Needs(Scope::Admin), put(supervision::put_zone))
        .route(Method::DELETE, "/api/v1/zones/{id}", Access::Needs(Scope::Admin), delete(supervision::delete_zone))
        .route(Method::PUT, "/api/v1/zones/{id}/mute", Access::Needs(Scope::Operate), put(supervision::mute_zone))
        .route(Method::DELETE, "/api/v1/zones/{id}/mute", Access::Needs(Scope::Operate), delete(supervision::unmute_zone))
        .route(Method::GET, "/api/v1/heatmap", Access::Needs(Scope::Read), get(handlers::heatmap))
        .route(Method::GET, "/api/v1/safety", Access::Needs(Scope::Read), get(handlers::safety))
        .route(Method::GET, "/api/v1/stream", Access::Needs(Scope::Read), get(stream::live_stream))
        .route(Method::GET, "/api/v1/openapi.json", Access::Open, get(handlers::openapi_json))
        .route(Method::GET, "/metrics", Access::Needs(Scope::Read), get(handlers::metrics))
}

#[derive(OpenApi)]
#[openapi(
    info(title = "sitetrack site-server", description = "Fused worker tracks of a construction site, from its robots."),
    paths(
        handlers::health,
        handlers::health_live,
        handlers::health_ready,
        handlers::sites,
        handlers::robots,
        handlers::put_robot_transform,
        handlers::robot_poses,
        handlers::robot_panorama,
        handlers::site_plan,
        handlers::put_site_plan,
        handlers::plan_image,
        handlers::put_plan_image,
        handlers::plan_image_data,
        handlers::tracks_live,
        handlers::tracks_history,
        handlers::track_by_id,
        handlers::tracks_csv,
        handlers::alerts,
        supervision::acknowledge_alert,
        supervision::resolve_alert,
        supervision::zones,
        reports::report_json,
        reports::report_csv,
        reports::report_html,
        supervision::create_zone,
        supervision::put_zone,
        supervision::delete_zone,
        supervision::mute_zone,
        supervision::unmute_zone,
        handlers::heatmap,
        handlers::safety,
        stream::live_stream,
        handlers::openapi_json,
        handlers::metrics
    ),
    components(schemas(
        ProblemBody,
        SiteTrackJson,
        RobotJson,
        SiteJson,
        PoseJson,
        HealthJson,
        ProbeJson,
        LiveTracksJson,
        TrackPageJson,
        TrajectoryJson,
        AlertJson,
        AlertActionJson,
        AlertCommentJson,
        ZoneJson,
        ZoneSpecJson,
        ShiftJson,
        MuteJson,
        reports::ReportJson,
        reports::ZoneExposureJson,
        reports::CoverageJson,
        reports::AlertCountsJson,
        HeatmapJson,
        SnapshotJson,
        SafetyJson,
        SafetyReportJson,
        SafetyRobotJson,
        SafetyChangeJson,
        OffsetJson,
        RobotTransformJson,
        TransformJson,
        RunTransformJson,
        RobotPosesJson,
        RobotPoseJson,
        PanoramaJson,
        PanoramaBoxJson,
        SitePlanJson,
        PlanImageJson,
        PlanImagePointJson,
        PlanImageUploadJson
    ))
)]
struct ApiDoc;

/// The OpenAPI document: the API's routes, and the demo's controls when built with them.
pub fn openapi() -> utoipa::openapi::OpenApi {
    #[allow(unused_mut)]
    let mut doc = ApiDoc::openapi();
    #[cfg(feature = "demo")]
    doc.merge(crate::demo::openapi());
    doc
}

/// The API's routes with `state`, and the dashboard's files.
pub fn routes(state: AppState) -> Routes<()> {
    let mut web = Routes::<()>::default();
    // The dashboard's files are open: the page asks for a token before it reads data.
    for a in assets::ASSETS {
        web.router = web.router.route(a.path, get(move || async move { assets::response(a) }));
        web.access.push(((Method::GET, a.path), Access::Open));
    }
    web.router = web.router.route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }));
    web.access.push(((Method::GET, "/favicon.ico"), Access::Open));
    api_routes().with_state(state).merge(web)
}

/// The whole HTTP application.
pub fn app(state: AppState) -> Router {
    with_fallback(routes(state.clone()), state)
}

/// `routes` behind the guard, as a router whose unknown paths are 404 problems.
pub fn with_fallback(routes: Routes<()>, state: AppState) -> Router {
    routes.into_router(state).fallback(handlers::not_found)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    /// Method and path of every operation in the document.
    fn documented() -> BTreeSet<(String, String)> {
        let doc = serde_json::to_value(openapi()).expect("the document serialises");
        let mut out = BTreeSet::new();
        for (path, item) in doc["paths"].as_object().expect("paths") {
            for method in item.as_object().expect("a path item").keys() {
                out.insert((method.to_uppercase(), path.clone()));
            }
        }
        out
    }

    fn served(table: &[(Method, &'static str)]) -> BTreeSet<(String, String)> {
        table.iter().map(|(m, p)| (m.to_string(), (*p).to_string())).collect()
    }

    #[test]
    fn the_openapi_document_lists_every_route_and_only_those() {
        #[allow(unused_mut)]
        let mut table = api_routes().table().to_vec();
        #[cfg(feature = "demo")]
        table.extend(crate::demo::routes().table().iter().cloned());
        let (served, documented) = (served(&table), documented());
        assert_eq!(served.difference(&documented).collect::<Vec<_>>(), Vec::<&(String, String)>::new(), "served, not documented");
        assert_eq!(documented.difference(&served).collect::<Vec<_>>(), Vec::<&(String, String)>::new(), "documented, not served");
        assert!(served.len() >= 11, "{served:?}");
    }

    #[test]
    fn the_comparison_fails_on_an_undocumented_route() {
        let table =
            api_routes().route(Method::POST, "/api/v1/undocumented", Access::Open, axum::routing::post(|| async {})).table().to_vec();
        assert!(served(&table).difference(&documented()).any(|(_, p)| p == "/api/v1/undocumented"));
    }
}
