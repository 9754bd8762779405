//! Webhooks against a receiver of the test's own (a loopback HTTP listener): a worker in
//! an exclusion zone raises an intrusion whose `started`, `acknowledged` and `ended`
//! events arrive signed (HMAC-SHA256 over the timestamp and body, checked here with the
//! key); the first delivery is answered 503 and retried; every event is taken once.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;
use std::io::{Read as _, Write as _};
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::*;
use site_server::auth::{Scope, create_token};
use site_server::{Server, WebhookConfig};

/// What the receiver got: headers (lower-case names), body, and the status it answered.
type Received = Arc<Mutex<Vec<(BTreeMap<String, String>, String, u16)>>>;

/// Accepts requests until `stop`; answers 503 to the first, 200 to the others.
fn receiver(listener: TcpListener, got: Received, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    listener.set_nonblocking(true).unwrap();
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Ok((mut s, _)) = listener.accept() else {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            };
            s.set_nonblocking(false).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            let mut raw = Vec::new();
            let mut buf = [0u8; 4096];
            let (head, body) = loop {
                let n = s.read(&mut buf).unwrap_or(0);
                if n == 0 {
                    break (String::new(), String::new());
                }
                raw.extend_from_slice(&buf[..n]);
                let text = String::from_utf8_lossy(&raw).to_string();
                if let Some((head, body)) = text.split_once("\r\n\r\n") {
                    let len: usize = head
                        .lines()
                        .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-length:").map(|v| v.trim().parse().unwrap()))
                        .unwrap_or(0);
                    if body.len() >= len {
                        break (head.to_string(), body.to_string());
                    }
                }
            };
            let headers: BTreeMap<String, String> = head
                .lines()
                .skip(1)
                .filter_map(|l| l.split_once(':').map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string())))
                .collect();
            let mut got = got.lock().unwrap();
            let status = if got.is_empty() { 503 } else { 200 };
            got.push((headers, body, status));
            let _ = write!(s, "HTTP/1.1 {status} X\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
        }
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn alert_events_are_signed_retried_and_taken_once() {
    let dir = tempfile::tempdir().unwrap();
    let key = "a-webhook-key-of-the-test-0123456789";
    std::fs::write(dir.path().join("hook.key"), format!("{key}\n")).unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/hook", listener.local_addr().unwrap());
    let (got, stop) = (Received::default(), Arc::new(AtomicBool::new(false)));
    let thread = receiver(listener, got.clone(), stop.clone());

    let mut config = loopback_config(&dir.path().join("data"));
    config.webhooks.hooks = vec![WebhookConfig { url: url.clone(), secret_file: dir.path().join("hook.key"), ca_file: None }];
    config.webhooks.backoff_initial_ms = 200;
    let server = Server::start(config).await.unwrap();
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let scopes = [Scope::Admin];
    let api =
        Api { addr: server.http_addr(), token: Some(create_token(server.store().as_ref(), "ana", &["*".into()], &scopes, now).unwrap().0) };
    let json = [("Content-Type", "application/json")];
    let zone = r#"{"name": "pit", "kind": "exclusion", "polygon": [[0, 0], [5, 0], [5, 5], [0, 5]], "dwell_s": 0.3}"#;
    let (status, _, text) = request(&api, "POST", "/api/v1/zones", &json, zone);
    assert_eq!(status, 201, "{text}");
    let zone_id = serde_json::from_str::<serde_json::Value>(&text).unwrap()["id"].as_str().unwrap().to_string();

    // A worker standing in the zone, 10 frames a second for 2 s.
    let session = peer_session(&zenoh_endpoint(&server).await).await;
    let tracks = "sitetrack/demo/robot/robot-1/tracks";
    wait_for_subscriber(&session, tracks, Duration::from_secs(10)).await;
    for seq in 0..20 {
        session.put(tracks, track_frame("demo", "robot-1", 1, seq, &[[2.0, 3.0]])).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let alerts = wait_for(Duration::from_secs(10), || {
        let a = get_json(&api, &format!("/api/v1/alerts?kind=intrusion&zone={zone_id}"));
        (!a.as_array()?.is_empty()).then_some(a)
    })
    .await
    .expect("an intrusion");
    let alert_id = alerts[0]["id"].as_str().unwrap().to_string();
    let (status, _, text) = request(&api, "POST", &format!("/api/v1/alerts/{alert_id}/acknowledge"), &json, r#"{"comment": "on it"}"#);
    assert_eq!(status, 200, "{text}");
    // Deleting the zone ends the intrusion.
    assert_eq!(request(&api, "DELETE", &format!("/api/v1/zones/{zone_id}"), &json, "").0, 204);

    let wanted = ["started", "acknowledged", "ended"].map(|k| format!("{alert_id}.{k}"));
    let delivered = wait_for(Duration::from_secs(20), || {
        let got = got.lock().unwrap();
        let ok: Vec<String> = got.iter().filter(|(_, _, s)| *s == 200).map(|(h, _, _)| h["x-sitetrack-event-id"].clone()).collect();
        wanted.iter().all(|w| ok.contains(w)).then_some(got.clone())
    })
    .await
    .unwrap_or_else(|| panic!("the intrusion's three events: {:?}", got.lock().unwrap()));
    stop.store(true, Ordering::Relaxed);
    thread.join().unwrap();

    // The first delivery was refused (503) and came again; each event was taken once.
    let first = &delivered[0];
    assert_eq!(first.2, 503);
    let again = delivered.iter().filter(|(h, _, _)| h["x-sitetrack-event-id"] == first.0["x-sitetrack-event-id"]).count();
    assert_eq!(again, 2, "the refused event retried once and then taken");
    let taken: Vec<&String> = delivered.iter().filter(|(_, _, s)| *s == 200).map(|(h, _, _)| &h["x-sitetrack-event-id"]).collect();
    let unique: std::collections::BTreeSet<&&String> = taken.iter().collect();
    assert_eq!(unique.len(), taken.len(), "no event delivered twice: {taken:?}");
    for (headers, body, _) in &delivered {
        // The signature, recomputed with the key: HMAC-SHA256 of "{timestamp}.{body}".
        let ts = &headers["x-sitetrack-timestamp"];
        let mac = ring::hmac::sign(&ring::hmac::Key::new(ring::hmac::HMAC_SHA256, key.as_bytes()), format!("{ts}.{body}").as_bytes());
        let hex: String = mac.as_ref().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(headers["x-sitetrack-signature"], format!("sha256={hex}"));
        assert_eq!(headers["content-type"], "application/json");
        let event: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(event["event_id"].as_str(), Some(headers["x-sitetrack-event-id"].as_str()));
        assert_eq!(event["site_id"], "demo");
        assert!(event["type"].as_str().unwrap().starts_with("alert."), "{event}");
    }
    let acked = delivered.iter().find(|(h, _, _)| h["x-sitetrack-event-id"] == wanted[1]).unwrap();
    let event: serde_json::Value = serde_json::from_str(&acked.1).unwrap();
    assert_eq!((event["type"].as_str(), event["alert"]["acknowledged"]["by"].as_str()), (Some("alert.acknowledged"), Some("ana")));
    server.shutdown().await.unwrap();
}
