//! Zones and the alert workflow against a running demo (real robots over Zenoh, the real
//! HTTP side): an exclusion zone raises an intrusion after its dwell, an operator
//! acknowledges and resolves it (stored with the token's user), a muted zone raises
//! nothing new, and scopes and bad input are refused.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::auth::{Scope, create_token};
use site_server::demo::Demo;

fn token(demo: &Demo, user: &str, scopes: &[Scope]) -> String {
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    create_token(demo.server.store().as_ref(), user, &["demo".into()], scopes, now).unwrap().0
}

fn status(api: &Api, method: &str, path: &str, body: &str) -> u16 {
    let (status, content_type, text) = request(api, method, path, &[("Content-Type", "application/json")], body);
    if status >= 400 {
        assert_eq!(content_type, "application/problem+json", "{method} {path}: {text}");
    }
    status
}

fn send(api: &Api, method: &str, path: &str, body: &str) -> serde_json::Value {
    let (status, _, text) = request(api, method, path, &[("Content-Type", "application/json")], body);
    assert!((200..300).contains(&status), "{method} {path}: {status} {text}");
    serde_json::from_str(&text).unwrap_or(serde_json::Value::Null)
}

/// The active intrusions of `zone`.
fn intrusions(api: &Api, zone: &str) -> Vec<serde_json::Value> {
    get_json(api, &format!("/api/v1/alerts?active=true&kind=intrusion&zone={zone}")).as_array().unwrap().clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_exclusion_zone_raises_an_intrusion_that_an_operator_acknowledges_and_resolves() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Demo::start(&demo_options(1, dir.path())).await.unwrap();
    let admin = Api { addr: demo.server.http_addr(), token: Some(demo.admin_token.clone()) };
    let reader = Api { token: Some(token(&demo, "rita", &[Scope::Read])), ..admin.clone() };
    let operator = Api { token: Some(token(&demo, "otto", &[Scope::Read, Scope::Operate])), ..admin.clone() };

    // The whole scene is an exclusion zone with a 1 s dwell.
    let zone = r#"{"name": "slab edge", "kind": "exclusion", "polygon": [[-50, -50], [50, -50], [50, 50], [-50, 50]], "dwell_s": 1}"#;
    assert_eq!(status(&reader, "POST", "/api/v1/zones", zone), 403);
    assert_eq!(status(&operator, "POST", "/api/v1/zones", zone), 403, "operate is not admin");
    for bad in [
        r#"{"name": "x", "kind": "exclusion", "polygon": [[0, 0], [1, 0]]}"#,
        r#"{"name": "x", "kind": "pit", "polygon": [[0, 0], [1, 0], [1, 1]]}"#,
        r#"{"name": "", "kind": "exclusion", "polygon": [[0, 0], [1, 0], [1, 1]]}"#,
        r#"{"name": "x", "kind": "exclusion", "polygon": [[0, 0], [1, 0], [1, 1]], "dwell_s": -1}"#,
        r#"{"name": "x", "kind": "exclusion", "polygon": [[0, 0], [1, 0], [1, 1]], "schedule": [{"start": "7:00", "end": "17:00"}]}"#,
        r#"{"name": "x", "kind": "exclusion", "polygon": [[0, 0], [1, 0], [1, 1]], "colour": "red"}"#,
    ] {
        assert_eq!(status(&admin, "POST", "/api/v1/zones", bad), 400, "{bad}");
    }
    let created = send(&admin, "POST", "/api/v1/zones", zone);
    let id = created["id"].as_str().unwrap().to_string();
    assert!(id.starts_with("zone-") && created["set_by"] == "demo-admin" && created["dwell_s"] == 1.0, "{created}");
    assert_eq!(get_json(&reader, "/api/v1/zones").as_array().map(Vec::len), Some(1));

    // A worker inside for the dwell: an intrusion, served with its zone, and streamed.
    let alert = wait_for(Duration::from_secs(60), || intrusions(&reader, &id).into_iter().next()).await.expect("an intrusion");
    assert_eq!((alert["zone_id"].as_str(), alert["robot_id"].is_null(), alert["state"].as_str()), (Some(id.as_str()), true, Some("open")));
    let alert_id = alert["id"].as_str().unwrap().to_string();
    let path = |action: &str| format!("/api/v1/alerts/{alert_id}/{action}");

    // Acknowledge: operate needed; stored with the token's user and the comment.
    assert_eq!(status(&reader, "POST", &path("acknowledge"), r#"{"comment": "seen"}"#), 403);
    assert_eq!(status(&operator, "POST", "/api/v1/alerts/intrusion-1-nope-1/acknowledge", "{}"), 404);
    assert_eq!(status(&operator, "POST", &path("acknowledge"), r#"{"comment": 7}"#), 400);
    let acked = send(&operator, "POST", &path("acknowledge"), r#"{"comment": "going over"}"#);
    assert_eq!((acked["state"].as_str(), acked["acknowledged"]["by"].as_str()), (Some("acknowledged"), Some("otto")), "{acked}");
    assert_eq!(acked["acknowledged"]["comment"], "going over");
    assert_eq!(status(&operator, "POST", &path("acknowledge"), "{}"), 409, "once");
    let by_state = get_json(&reader, &format!("/api/v1/alerts?state=acknowledged&zone={id}"));
    assert!(by_state.as_array().unwrap().iter().any(|a| a["id"] == alert_id.as_str()), "{by_state}");
    let stored = demo.server.store().alert(&alert_id).unwrap().expect("the alert is stored");
    assert_eq!(stored.acknowledged.map(|a| (a.user, a.comment)), Some(("otto".to_string(), "going over".to_string())));
    let resolved = send(&operator, "POST", &path("resolve"), r#"{"comment": "worker moved out"}"#);
    assert_eq!((resolved["state"].as_str(), resolved["resolved"]["by"].as_str()), (Some("resolved"), Some("otto")));
    assert_eq!(status(&operator, "POST", &path("resolve"), "{}"), 409);
    assert_eq!(status(&reader, "GET", "/api/v1/alerts?state=maybe", ""), 400);
    assert_eq!(status(&reader, "GET", "/api/v1/alerts?kind=fire", ""), 400);

    // Muted (operate may), then changed: the change ends the intrusion and restarts the
    // dwell, and the muted zone raises no new one although the worker stays inside.
    assert_eq!(status(&reader, "PUT", &format!("/api/v1/zones/{id}/mute"), r#"{"minutes": 5}"#), 403);
    assert_eq!(status(&operator, "PUT", &format!("/api/v1/zones/{id}/mute"), r#"{"minutes": 0}"#), 400);
    assert_eq!(status(&operator, "PUT", "/api/v1/zones/zone-none/mute", r#"{"minutes": 5}"#), 404);
    let muted = send(&operator, "PUT", &format!("/api/v1/zones/{id}/mute"), r#"{"minutes": 5, "comment": "crane lift"}"#);
    assert_eq!((muted["muted_by"].as_str(), muted["mute_comment"].as_str()), (Some("otto"), Some("crane lift")), "{muted}");
    send(&admin, "PUT", &format!("/api/v1/zones/{id}"), &zone.replace("slab edge", "slab edge north"));
    let ended = wait_for(Duration::from_secs(10), || {
        let a = demo.server.store().alert(&alert_id).unwrap()?;
        a.alert.ended_ns.is_some().then_some(a.alert)
    })
    .await
    .expect("the change ends the intrusion");
    assert_eq!(ended.end_reason.as_deref(), Some(sitetrack_site::zones::ENDED_ZONE_CHANGED));
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(intrusions(&reader, &id).is_empty(), "muted: no new intrusion");
    // Unmuted: the worker, inside all along, raises one again.
    let unmuted = send(&operator, "DELETE", &format!("/api/v1/zones/{id}/mute"), "");
    assert!(unmuted.get("muted_until").is_none(), "{unmuted}");
    wait_for(Duration::from_secs(30), || intrusions(&reader, &id).into_iter().next()).await.expect("an intrusion after the unmute");

    // Deleting the zone ends its alerts; a second delete finds nothing.
    assert_eq!(status(&operator, "DELETE", &format!("/api/v1/zones/{id}"), ""), 403);
    assert_eq!(status(&admin, "DELETE", &format!("/api/v1/zones/{id}"), ""), 204);
    assert_eq!(status(&admin, "DELETE", &format!("/api/v1/zones/{id}"), ""), 404);
    wait_for(Duration::from_secs(10), || intrusions(&reader, &id).is_empty().then_some(())).await.expect("no intrusion left");
    demo.shutdown().await.unwrap();
}
