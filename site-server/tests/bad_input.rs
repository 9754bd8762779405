//! Bad input over the real transports: malformed payloads, frames of another site,
//! unknown robots and mismatched keys on Zenoh, and bad query parameters over HTTP, are
//! rejected (counted, or a 4xx problem+json) and leave everything else alone.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use prost::Message as _;
use site_server::{Server, ServerConfig};
use sitetrack_proto as wire;

fn frame(site: &str, robot: &str, seq: u64, x: f64, y: f64) -> Vec<u8> {
    track_frame(site, robot, 1, seq, &[[x, y]])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_payloads_and_parameters_are_rejected_and_change_nothing() {
    bad_payloads_and_parameters(site_server::StoreConfig::default()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_payloads_and_parameters_are_rejected_and_change_nothing_on_postgres() {
    bad_payloads_and_parameters(postgres_store()).await;
}

async fn bad_payloads_and_parameters(store: site_server::StoreConfig) {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(site_server::ServerConfig { store, ..loopback_config(dir.path()) }).await.unwrap();
    let api = Api::for_server(&server);

    let session = peer_session(&zenoh_endpoint(&server).await).await;
    let tracks = "sitetrack/demo/robot/robot-1/tracks";
    wait_for_subscriber(&session, tracks, Duration::from_secs(10)).await;
    // One good frame first: what is accepted must survive what follows.
    session.put(tracks, frame("demo", "robot-1", 0, 2.0, 3.0)).await.unwrap();
    let live = wait_for(Duration::from_secs(10), || {
        let v = get_json(&api, "/api/v1/tracks/live");
        (v["tracks"].as_array()?.len() == 1).then_some(v)
    })
    .await
    .expect("the good frame arrives");
    let before = live["tracks"][0].clone();

    session.put(tracks, b"\x0a\xff\xff\xff\xff garbage".to_vec()).await.unwrap();
    session.put(tracks, Vec::<u8>::new()).await.unwrap();
    session.put(tracks, frame("other-site", "robot-1", 1, 9.0, 9.0)).await.unwrap();
    session.put(tracks, frame("demo", "robot-2", 1, 9.0, 9.0)).await.unwrap();
    session.put("sitetrack/demo/robot/robot-9/tracks", frame("demo", "robot-9", 0, 9.0, 9.0)).await.unwrap();
    session.put("sitetrack/other-site/robot/robot-1/tracks", frame("other-site", "robot-1", 0, 9.0, 9.0)).await.unwrap();
    session.put("sitetrack/demo/robot/robot-1/status", b"not a status".to_vec()).await.unwrap();
    // A NaN position is malformed too.
    let mut nan = wire::pb::TrackFrame::decode(frame("demo", "robot-1", 1, 0.0, 0.0).as_slice()).unwrap();
    if let Some(p) = nan.tracks[0].position.as_mut() {
        p.x = f64::NAN;
    }
    session.put(tracks, nan.encode_to_vec()).await.unwrap();

    let expected = [("malformed", 3.0), ("wrong_site", 1.0), ("key_mismatch", 1.0), ("unknown_robot", 1.0)];
    let counted = wait_for(Duration::from_secs(10), || {
        let (_, _, m) = get(&api, "/metrics");
        expected
            .iter()
            .all(|(reason, n)| metric(&m, &format!("sitetrack_frames_rejected_total{{reason=\"{reason}\"}}")) == Some(*n))
            .then_some(m)
    })
    .await;
    let Some(m) = counted else {
        let (_, _, m) = get(&api, "/metrics");
        panic!("rejections not counted as expected {expected:?}: {m}");
    };
    assert_eq!(metric(&m, "sitetrack_status_rejected_total"), Some(1.0));
    assert_eq!(metric(&m, "sitetrack_frames_in_total{robot=\"robot-1\"}"), Some(1.0), "only the good frame was taken");

    // The accepted track is untouched, and the next good frame still goes through.
    let live = get_json(&api, "/api/v1/tracks/live");
    assert_eq!(live["tracks"].as_array().unwrap().len(), 1);
    assert_eq!(live["tracks"][0]["x"], before["x"]);
    session.put(tracks, frame("demo", "robot-1", 1, 2.1, 3.0)).await.unwrap();
    let moved = wait_for(Duration::from_secs(10), || {
        let v = get_json(&api, "/api/v1/tracks/live");
        (v["tracks"][0]["x"].as_f64()? > 2.0).then_some(())
    })
    .await;
    assert!(moved.is_some(), "a good frame after the bad ones is taken");
    let robots = get_json(&api, "/api/v1/robots");
    assert!(robots.as_array().unwrap().iter().all(|r| r["robot_id"] != "robot-9"), "unknown robots are not listed: {robots}");

    // Bad query parameters: 400 with a problem document.
    for path in [
        "/api/v1/tracks?from=yesterday",
        "/api/v1/tracks?from=2026-06-01T09:00:00Z&to=2026-06-01T08:00:00Z",
        "/api/v1/tracks?limit=0",
        "/api/v1/tracks?limit=lots",
        "/api/v1/tracks?cursor=zz",
        "/api/v1/tracks?label=cat",
        "/api/v1/tracks?robot=Robot%201",
        "/api/v1/tracks?colour=red",
        "/api/v1/tracks/live?label=cat",
        "/api/v1/tracks/abc",
    ] {
        let (status, content_type, body) = get(&api, path);
        assert_eq!(status, 400, "{path}: {body}");
        assert_eq!(content_type, "application/problem+json", "{path}");
        let p: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(p["status"], 400);
        assert!(!p["detail"].as_str().unwrap().is_empty());
    }
    let (status, content_type, _) = get(&api, "/api/v1/tracks/999999");
    assert_eq!((status, content_type.as_str()), (404, "application/problem+json"));
    let (status, _, _) = get(&api, "/api/v1/nothing-here");
    assert_eq!(status, 404);
    let (status, _, _) = get(&api, "/api/v1/health");
    assert_eq!(status, 200, "the server still answers");

    // A dashboard keeping its live stream open does not hold the shutdown up.
    let (addr, token) = (api.addr, api.token.clone().unwrap());
    let mut sse = std::net::TcpStream::connect(addr).unwrap();
    let head = format!("GET /api/v1/stream HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\n\r\n");
    std::io::Write::write_all(&mut sse, head.as_bytes()).unwrap();
    let mut first = [0u8; 64];
    let n = std::io::Read::read(&mut sse, &mut first).unwrap();
    assert!(String::from_utf8_lossy(&first[..n]).starts_with("HTTP/1.1 200"));
    session.close().await.unwrap();
    tokio::time::timeout(Duration::from_secs(30), server.shutdown()).await.expect("shutdown with a stream open").unwrap();
    let mut rest = Vec::new();
    let _ = std::io::Read::read_to_end(&mut sse, &mut rest);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn listeners_on_port_0_report_the_ports_they_bound() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServerConfig {
        http_listen: "127.0.0.1:0".into(),
        data_dir: dir.path().to_path_buf(),
        zenoh: site_server::ServerZenohConfig { listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() },
        ..ServerConfig::default()
    };
    let server = Server::start(config).await.unwrap();
    let lines = server.listening_lines().await;
    let parsed: Vec<(&str, &str)> = lines.iter().filter_map(|l| sitetrack_common::parse_listening_line(l)).collect();
    assert_eq!(parsed.len(), 2, "{lines:?}");
    assert_eq!(parsed[0], ("http", server.http_addr().to_string().as_str()));
    let (kind, endpoint) = parsed[1];
    assert_eq!(kind, "zenoh");
    let port: u16 = endpoint.strip_prefix("tcp/127.0.0.1:").and_then(|p| p.parse().ok()).expect("a tcp endpoint with its port");
    assert_ne!(port, 0);
    // The reported endpoint is the one robots can dial.
    let session = peer_session(endpoint).await;
    wait_for_subscriber(&session, "sitetrack/demo/robot/robot-1/tracks", Duration::from_secs(10)).await;
    session.close().await.unwrap();
    server.shutdown().await.unwrap();
}
