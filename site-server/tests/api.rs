//! The HTTP application without a socket (`tower::ServiceExt::oneshot`), over a real
//! SQLite store in a temporary directory.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

use std::sync::{Arc, RwLock};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use nalgebra::{Matrix2, Vector2};
use site_server::Alert;
use site_server::Metrics;
use site_server::SiteTrack;
use site_server::api::{AppState, LiveSnapshot, app};
use site_server::{Record, SqliteStore, Store};
use sitetrack_proto::{Id, Label, MotionState};
use tower::ServiceExt;

const T0: i64 = 1_780_300_800_000_000_000; // 2026-06-01T08:00:00Z

fn track(id: u64, stamp_ns: i64, robots: &[&str]) -> SiteTrack {
    SiteTrack {
        id,
        stamp_ns,
        first_seen_ns: T0,
        position: Vector2::new(id as f64, 1.0),
        velocity: Vector2::new(0.3, 0.4),
        covariance: Matrix2::identity() * 0.01,
        label: if id.is_multiple_of(3) { Label::Unknown } else { Label::Person },
        confidence: 0.8,
        state: MotionState::Moving,
        half_width: 0.25,
        robots: robots.iter().map(|r| Id::parse(r).unwrap()).collect(),
    }
}

fn state(dir: &std::path::Path) -> AppState {
    let store = Arc::new(SqliteStore::open(dir).unwrap());
    let mut rows = Vec::new();
    for k in 0..50u64 {
        rows.push(track(k % 5 + 1, T0 + k as i64 * 100_000_000, if k % 2 == 0 { &["robot-1"] } else { &["robot-1", "robot-2"] }));
    }
    store.append(&[Record::SiteTracks(rows)]).unwrap();
    let alert = Alert {
        kind: sitetrack_site::AlertKind::Proximity,
        track_id: 1,
        robot_id: Some(Id::parse("robot-1").unwrap()),
        zone_id: None,
        started_ns: T0,
        ended_ns: None,
        min_distance_m: Some(1.2),
        position: [1.0, 1.0],
        end_reason: None,
    };
    let ended = Alert { track_id: 2, ended_ns: Some(T0 + 5_000_000_000), started_ns: T0 + 1_000_000_000, ..alert.clone() };
    store.append(&[Record::Alert(alert.clone()), Record::Alert(ended)]).unwrap();
    let live_alert = site_server::StoredAlert { alert, acknowledged: None, resolved: None };
    let live =
        LiveSnapshot { tracks: vec![track(1, T0, &["robot-1"]), track(3, T0, &["robot-2"])], robots: Vec::new(), alerts: vec![live_alert] };
    AppState {
        site_id: Id::parse("demo").unwrap(),
        live: Arc::new(RwLock::new(live)),
        store: store.clone(),
        metrics: Arc::new(Metrics::default()),
        events: tokio::sync::broadcast::channel(16).0,
        stale_after: std::time::Duration::from_secs(2),
        clock: std::sync::Arc::new(sitetrack_common::ManualClock::new(T0 + 3_600_000_000_000)),
        shutdown: tokio::sync::watch::channel(false).1,
        health: Arc::new(site_server::health::Health::default()),
        // Tokens off (a loopback test of the handlers); tests/http_access.rs checks them.
        auth: Arc::new(site_server::auth::Auth::new(Id::parse("demo").unwrap(), false, store, std::time::Duration::from_secs(5))),
        limits: Arc::new(site_server::api::HttpLimits::new(&site_server::HttpConfig::default(), "127.0.0.1:8080".parse().unwrap())),
        control: None,
        zone_changes: Arc::default(),
        webhooks: None,
        panoramas: Arc::default(),
    }
}

async fn call_text(state: &AppState, uri: &str) -> (StatusCode, String, String) {
    let r = app(state.clone()).oneshot(Request::get(uri).header("host", "127.0.0.1:8080").body(Body::empty()).unwrap()).await.unwrap();
    let status = r.status();
    let ct = r.headers().get("content-type").map(|v| v.to_str().unwrap().to_string()).unwrap_or_default();
    let bytes = r.into_body().collect().await.unwrap().to_bytes();
    (status, ct, String::from_utf8_lossy(&bytes).to_string())
}

async fn call(state: &AppState, uri: &str) -> (StatusCode, String, serde_json::Value) {
    let (status, ct, text) = call_text(state, uri).await;
    (status, ct, serde_json::from_str(&text).unwrap_or(serde_json::Value::Null))
}

#[tokio::test]
async fn alerts_heatmap_csv_and_the_dashboard_assets() {
    let dir = tempfile::tempdir().unwrap();
    let s = state(dir.path());
    let (status, _, active) = call(&s, "/api/v1/alerts?active=true").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(active.as_array().unwrap().len(), 1);
    assert_eq!(active[0]["active"], true);
    let (_, _, stored) = call(&s, "/api/v1/alerts?from=2026-06-01T07:59:00Z&to=2026-06-01T08:00:03Z").await;
    let stored = stored.as_array().unwrap();
    assert_eq!(stored.len(), 2, "both overlap the range");
    assert_eq!(stored[0]["track_id"], 2, "newest first");
    assert_eq!(stored[0]["ended"], "2026-06-01T08:00:05Z");

    let (status, _, hm) = call(&s, "/api/v1/heatmap?from=2026-06-01T08:00:00Z&to=2026-06-01T09:00:00Z&cell_m=1").await;
    assert_eq!(status, StatusCode::OK, "{hm}");
    // Person tracks are ids 1, 2, 4, 5 at x = id, y = 1: cells 1..=5 in one row, 3 empty.
    assert_eq!((hm["cols"].as_u64(), hm["rows"].as_u64()), (Some(5), Some(1)));
    assert_eq!(hm["origin"], serde_json::json!([1.0, 1.0]));
    assert_eq!(hm["counts"], serde_json::json!([10, 10, 0, 10, 10]));
    for bad in ["cell_m=0", "cell_m=x", "label=cat", "from=now"] {
        let (status, ct, _) = call(&s, &format!("/api/v1/heatmap?{bad}")).await;
        assert_eq!((status, ct.as_str()), (StatusCode::BAD_REQUEST, "application/problem+json"), "{bad}");
    }

    let (status, ct, csv) = call_text(&s, "/api/v1/tracks.csv?from=2026-06-01T08:00:00Z&to=2026-06-01T08:00:00.95Z&label=person").await;
    assert_eq!((status, ct.as_str()), (StatusCode::OK, "text/csv; charset=utf-8"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], site_server::api::SITE_TRACK_CSV_HEADER);
    assert_eq!(lines.len(), 1 + 8, "10 updates in the range, 2 of them unknown: {csv}");
    assert!(lines[1].starts_with("2026-06-01T08:00:00Z,1780300800000000000,1,person,"), "{}", lines[1]);

    for (path, ct) in [("/", "text/html"), ("/app.js", "text/javascript"), ("/style.css", "text/css")] {
        let (status, got, body) = call_text(&s, path).await;
        assert_eq!(status, StatusCode::OK);
        assert!(got.starts_with(ct), "{path}: {got}");
        assert!(!body.is_empty());
    }
    let (_, _, html) = call_text(&s, "/").await;
    assert!(!html.contains("http://") && !html.contains("https://"), "nothing is fetched from elsewhere");
}

#[tokio::test]
async fn history_pages_cover_every_row_once_with_filters() {
    let dir = tempfile::tempdir().unwrap();
    let s = state(dir.path());
    let mut seen = 0;
    let mut cursor = String::new();
    let mut pages = 0;
    loop {
        let (status, _, page) = call(&s, &format!("/api/v1/tracks?from=2026-06-01T08:00:00Z&limit=7{cursor}")).await;
        assert_eq!(status, StatusCode::OK, "{page}");
        seen += page["items"].as_array().unwrap().len();
        pages += 1;
        match page["next_cursor"].as_str() {
            Some(c) => cursor = format!("&cursor={c}"),
            None => break,
        }
    }
    assert_eq!((seen, pages), (50, 8));
    // An offset in the range works; so do label and robot filters.
    let (_, _, page) = call(&s, "/api/v1/tracks?from=2026-06-01T10:00:02%2B02:00&to=2026-06-01T08:00:02.95Z").await;
    assert_eq!(page["items"].as_array().unwrap().len(), 10);
    let (_, _, page) = call(&s, "/api/v1/tracks?from=2026-06-01T08:00:00Z&robot=robot-2&label=person").await;
    let items = page["items"].as_array().unwrap();
    assert!(items.iter().all(|t| t["robots"].as_array().unwrap().len() == 2 && t["label"] == "person"));
    assert!(!items.is_empty());
    assert_eq!(items[0]["stamp"], "2026-06-01T08:00:00.1Z");
}

#[tokio::test]
async fn live_trajectory_health_and_openapi() {
    let dir = tempfile::tempdir().unwrap();
    let s = state(dir.path());
    let (status, _, live) = call(&s, "/api/v1/tracks/live?label=person").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(live["tracks"].as_array().unwrap().len(), 1);
    assert!((live["tracks"][0]["speed_mps"].as_f64().unwrap() - 0.5).abs() < 1e-9);
    let (status, _, t) = call(&s, "/api/v1/tracks/2").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(t["points"].as_array().unwrap().len(), 10);
    let (status, ct, _) = call(&s, "/api/v1/tracks/77").await;
    assert_eq!((status, ct.as_str()), (StatusCode::NOT_FOUND, "application/problem+json"));
    let (_, _, h) = call(&s, "/api/v1/health").await;
    assert_eq!(h["status"], "ok");
    let (status, _, doc) = call(&s, "/api/v1/openapi.json").await;
    assert_eq!(status, StatusCode::OK);
    for path in [
        "/api/v1/health",
        "/api/v1/sites",
        "/api/v1/robots",
        "/api/v1/tracks/live",
        "/api/v1/tracks",
        "/api/v1/tracks/{id}",
        "/api/v1/robots/{id}/panorama",
        "/api/v1/stream",
    ] {
        assert!(doc["paths"][path]["get"].is_object(), "{path} missing from the OpenAPI document");
    }
    let params: Vec<&str> =
        doc["paths"]["/api/v1/tracks"]["get"]["parameters"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(params, ["from", "to", "robot", "label", "limit", "cursor", "site"]);
    assert!(doc["components"]["schemas"]["ProblemBody"].is_object());
}

#[tokio::test]
async fn a_robots_latest_camera_thumbnail_is_served_and_bad_ones_are_refused() {
    use sitetrack_proto::{PanoramaThumbnail, ThumbnailBox, keys};
    let dir = tempfile::tempdir().unwrap();
    let s = state(dir.path());
    let (demo, robot) = (Id::parse("demo").unwrap(), Id::parse("robot-1").unwrap());
    let (status, ct, _) = call(&s, "/api/v1/robots/robot-1/panorama").await;
    assert_eq!((status, ct.as_str()), (StatusCode::NOT_FOUND, "application/problem+json"), "none sent yet");
    let thumb = |stamp_ns: i64, robot_id: &Id| PanoramaThumbnail {
        site_id: demo.clone(),
        robot_id: robot_id.clone(),
        stamp_ns,
        width: 480,
        height: 160,
        jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
        boxes: vec![ThumbnailBox { u_min: 100.0, u_max: 120.0, top: 30.0, bottom: 120.0, label: Label::Person, score: 0.9 }],
    };
    let key = keys::panorama(&demo, &robot);
    assert!(s.panoramas.accept(&demo, &key, &thumb(T0, &robot).encode()));
    assert!(!s.panoramas.accept(&demo, &key, &thumb(T0 - 1, &robot).encode()), "an older one does not replace it");
    let other = Id::parse("robot-2").unwrap();
    assert!(!s.panoramas.accept(&demo, &key, &thumb(T0, &other).encode()), "a key naming another robot");
    assert!(!s.panoramas.accept(&demo, &keys::panorama(&Id::parse("north").unwrap(), &robot), &thumb(T0, &robot).encode()));
    assert!(!s.panoramas.accept(&demo, &key, b"\x08\x01garbage"));
    assert_eq!(s.panoramas.rejected.load(std::sync::atomic::Ordering::Relaxed), 4);
    let (status, _, p) = call(&s, "/api/v1/robots/robot-1/panorama").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!((p["robot_id"].as_str(), p["width"].as_u64(), p["stamp_ns"].as_i64()), (Some("robot-1"), Some(480), Some(T0)));
    assert_eq!(p["jpeg_base64"], "/9j/2Q==");
    assert_eq!(p["boxes"][0]["label"], "person");
    let (status, _, _) = call(&s, "/api/v1/robots/Robot%201/panorama").await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn the_stream_starts_with_a_snapshot_and_metrics_are_prometheus_text() {
    let dir = tempfile::tempdir().unwrap();
    let s = state(dir.path());
    let r = app(s.clone()).oneshot(Request::get("/api/v1/stream").header("host", "localhost").body(Body::empty()).unwrap()).await.unwrap();
    assert_eq!(r.headers()["content-type"], "text/event-stream");
    let mut body = r.into_body();
    let first = body.frame().await.unwrap().unwrap().into_data().unwrap();
    let text = String::from_utf8(first.to_vec()).unwrap();
    assert!(text.starts_with("event: snapshot\ndata: {"), "{text}");
    let data: serde_json::Value = serde_json::from_str(text.lines().nth(1).unwrap().strip_prefix("data: ").unwrap()).unwrap();
    assert_eq!(data["tracks"].as_array().unwrap().len(), 2);
    // Messages published after the snapshot follow it.
    let message = || site_server::api::LiveMessage { event: "tracks", data: "{\"n\":2}".into(), changes: Some("{\"n\":1}".into()) };
    s.events.send(message()).unwrap();
    let next = body.frame().await.unwrap().unwrap().into_data().unwrap();
    assert_eq!(String::from_utf8(next.to_vec()).unwrap(), "event: tracks\ndata: {\"n\":2}\n\n");
    // ?tracks=changes: the changes' data instead; anything else is a bad request.
    let get = |uri: &str| Request::get(uri).header("host", "localhost").body(Body::empty()).unwrap();
    let r = app(s.clone()).oneshot(get("/api/v1/stream?tracks=changes")).await.unwrap();
    let mut body = r.into_body();
    let _snapshot = body.frame().await.unwrap().unwrap();
    s.events.send(message()).unwrap();
    let next = body.frame().await.unwrap().unwrap().into_data().unwrap();
    assert_eq!(String::from_utf8(next.to_vec()).unwrap(), "event: tracks\ndata: {\"n\":1}\n\n");
    let r = app(s.clone()).oneshot(get("/api/v1/stream?tracks=some")).await.unwrap();
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);

    let r = app(s).oneshot(Request::get("/metrics").header("host", "localhost").body(Body::empty()).unwrap()).await.unwrap();
    assert_eq!(r.headers()["content-type"], "text/plain; version=0.0.4");
    let text = String::from_utf8(r.into_body().collect().await.unwrap().to_bytes().to_vec()).unwrap();
    assert!(text.contains("# TYPE sitetrack_store_latency_seconds histogram"));
}
