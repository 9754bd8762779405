//! Reports against a running demo: the JSON report's figures are recomputed from the raw
//! rows of the SQLite file by `tests/report_check.py` (Python, independent of the server's
//! code); the CSV and the printable HTML carry the same near misses; bad parameters and
//! scopes are refused.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::auth::{Scope, create_token};
use site_server::demo::Demo;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_reports_figures_equal_a_recomputation_from_the_raw_rows() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Demo::start(&demo_options(2, dir.path())).await.unwrap();
    let admin = Api { addr: demo.server.http_addr(), token: Some(demo.admin_token.clone()) };
    let now = || sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let reader = Api {
        token: Some(create_token(demo.server.store().as_ref(), "rita", &["demo".into()], &[Scope::Read], now()).unwrap().0),
        ..admin.clone()
    };
    let json = [("Content-Type", "application/json")];
    let start = now();
    // Half the corridor is an exclusion zone (1 s dwell), the other half a work area.
    for zone in [
        r#"{"name": "west half", "kind": "exclusion", "polygon": [[-1, -1], [5.25, -1], [5.25, 11.5], [-1, 11.5]], "dwell_s": 1}"#,
        r#"{"name": "east half", "kind": "work_area", "polygon": [[5.25, -1], [11.5, -1], [11.5, 11.5], [5.25, 11.5]]}"#,
    ] {
        assert_eq!(request(&admin, "POST", "/api/v1/zones", &json, zone).0, 201);
    }
    // Run for a while; acknowledge and resolve the first alert.
    let alert =
        wait_for(Duration::from_secs(60), || get_json(&admin, "/api/v1/alerts").as_array()?.last().cloned()).await.expect("an alert");
    let id = alert["id"].as_str().unwrap();
    assert_eq!(request(&admin, "POST", &format!("/api/v1/alerts/{id}/acknowledge"), &json, "{}").0, 200);
    assert_eq!(request(&admin, "POST", &format!("/api/v1/alerts/{id}/resolve"), &json, r#"{"comment": "ok"}"#).0, 200);
    let until = start + 30_000_000_000;
    while now() < until + 3_000_000_000 {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let (from, to) = (site_server::api::rfc3339(start), site_server::api::rfc3339(until));
    let q = format!("from={from}&to={to}&near_miss_m=2");
    let (status, _, text) = request(&reader, "GET", &format!("/api/v1/reports?{q}"), &[], "");
    assert_eq!(status, 200, "{text}");
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(report["worker_hours"].as_f64().unwrap() > 0.0 && report["people"].as_u64().unwrap() >= 1, "{report}");
    let near = report["near_misses"].as_array().unwrap().len();
    assert!(near >= 1, "robots walk beside the workers: {report}");
    assert!(report["zones"].as_array().unwrap().iter().any(|z| z["exposure_s"].as_f64().unwrap() > 0.0), "{report}");
    assert!(report["coverage"]["mean_share"].as_f64().unwrap() > 0.0);
    assert!(report["alerts"]["resolved"].as_u64().unwrap() >= 1);

    // CSV (export) and the printable page carry the same near misses.
    let (status, _, _) = request(&reader, "GET", &format!("/api/v1/reports.csv?{q}"), &[], "");
    assert_eq!(status, 403, "read is not export");
    let (status, content_type, csv) = request(&admin, "GET", &format!("/api/v1/reports.csv?{q}"), &[], "");
    assert_eq!((status, content_type.as_str()), (200, "text/csv; charset=utf-8"));
    assert_eq!(csv.lines().count(), near + 1, "{csv}");
    let (_, _, zones_csv) = request(&admin, "GET", &format!("/api/v1/reports.csv?{q}&table=zones"), &[], "");
    assert!(zones_csv.starts_with("zone_id,name,kind,exposure_s,intrusions\n") && zones_csv.contains("west half"), "{zones_csv}");
    let (status, content_type, html) = request(&reader, "GET", &format!("/api/v1/reports.html?{q}"), &[], "");
    assert_eq!((status, content_type.as_str()), (200, "text/html; charset=utf-8"));
    assert_eq!(html.matches("<tr data-track=").count(), near);
    for bad in ["near_miss_m=0", "near_miss_m=x", "from=2026-01-01T00:00:00Z&to=2026-01-03T00:00:00Z", "colour=red", "table=x"] {
        let path = if bad.starts_with("table") { format!("/api/v1/reports.csv?{bad}") } else { format!("/api/v1/reports?{bad}") };
        assert_eq!(request(&admin, "GET", &path, &[], "").0, 400, "{bad}");
    }

    // Python recomputes every figure from the stored rows (after the writer drained).
    demo.shutdown().await.unwrap();
    let report_path = dir.path().join("report.json");
    std::fs::write(&report_path, &text).unwrap();
    let db = dir.path().join("sitetrack.sqlite3");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/report_check.py");
    let r = site_server::reports::ReportConfig::default();
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(&db)
        .arg(&report_path)
        .args([r.gap_s, r.coverage_step_s, r.coverage_cell_m, site_server::HttpConfig::default().monitored_range_m].map(|v| v.to_string()))
        .output()
        .expect("python3 runs");
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{said}");
    println!("{said}");
}
