//! Identity and access over real Zenoh sessions with the demo's PKI: the server's ACL
//! lets each robot certificate publish only its own keys, lets a viewer subscribe and
//! never publish, and the TLS listener refuses sessions without a site certificate.
//!
//! Denied traffic shows as absence, so each check sends a sentinel after the traffic
//! that must be dropped: a liveliness query on the same session (answered by the server
//! after it handled everything sent before it), then a frame of the real robot, which
//! the ingest task stores after anything queued before it.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::Server;
use site_server::certs::Holder;
use site_server::demo::{VIEWER, provision, server_config};
use sitetrack_proto::{self as wire, Id};

fn frame(robot: &str, run_id: u64, seq: u64) -> Vec<u8> {
    track_frame("demo", robot, run_id, seq, &[[2.0, 3.0]])
}

/// Waits until the server has handled everything `session` sent before: a liveliness
/// query under `prefix` is answered only after the earlier messages of the link.
async fn flush(session: &zenoh::Session, prefix: &str) {
    let replies = session.liveliness().get(prefix).timeout(Duration::from_secs(10)).await.unwrap();
    while replies.recv_async().await.is_ok() {}
}

async fn stored(server: &Server, robot: &Id) -> Vec<(u64, u64)> {
    server.store().frame_seqs(robot).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_certificate_publishes_only_its_own_keys_and_a_viewer_only_listens() {
    let dir = tempfile::tempdir().unwrap();
    let options = demo_options(2, dir.path());
    let pki = provision(&options).unwrap();
    let server = Server::start(server_config(&options)).await.unwrap();
    let endpoint = zenoh_endpoint(&server).await;
    assert!(endpoint.starts_with("tls/"), "{endpoint}");
    let api = Api::for_server(&server);
    let (r1, r2) = (Id::parse("robot-1").unwrap(), Id::parse("robot-2").unwrap());
    let tracks1 = "sitetrack/demo/robot/robot-1/tracks";

    let robot1 = tls_session("peer", &endpoint, &pki.files(Holder::Robot, &r1)).await.unwrap();
    let robot2 = tls_session("peer", &endpoint, &pki.files(Holder::Robot, &r2)).await.unwrap();
    let viewer_id = Id::parse(VIEWER).unwrap();
    let viewer = tls_session("client", &endpoint, &pki.files(Holder::Viewer, &viewer_id)).await.unwrap();
    let (seen_tx, seen_rx) = std::sync::mpsc::channel::<u64>();
    let _viewer_sub = viewer
        .declare_subscriber("sitetrack/demo/robot/*/tracks")
        // Not its own puts, which a session delivers to itself.
        .allowed_origin(zenoh::sample::Locality::Remote)
        .callback(move |s| {
            if let Ok(f) = wire::TrackFrame::decode(&s.payload().to_bytes()) {
                let _ = seen_tx.send(f.seq);
            }
        })
        .await
        .unwrap();

    wait_for_subscriber(&robot1, tracks1, Duration::from_secs(10)).await;
    for seq in 0..3 {
        robot1.put(tracks1, frame("robot-1", 1, seq)).await.unwrap();
    }
    assert!(wait_for(Duration::from_secs(10), || (stored_now(&server, &r1).len() == 3).then_some(())).await.is_some());

    // Robot-2 forges robot-1: a frame from "a later run" (the attack that silenced
    // robot-1 before), a status, and robot-1's liveliness token.
    robot2.put(tracks1, frame("robot-1", u64::MAX / 2, 100)).await.unwrap();
    robot2.put("sitetrack/demo/robot/robot-1/status", b"forged".to_vec()).await.unwrap();
    let forged_token = robot2.liveliness().declare_token("sitetrack/demo/robot/robot-1").await.unwrap();
    let own_token = robot2.liveliness().declare_token("sitetrack/demo/robot/robot-2").await.unwrap();
    // The viewer tries too, with a frame and robot-1's token.
    viewer.put(tracks1, frame("robot-1", u64::MAX / 2, 200)).await.unwrap();
    let viewer_token = viewer.liveliness().declare_token("sitetrack/demo/robot/robot-1").await.unwrap();
    flush(&robot2, "sitetrack/demo/robot/robot-2").await;
    flush(&viewer, "sitetrack/demo/robot/*").await;

    // Robot-1 goes on; its frames are still live (a later run would have made them
    // "from before a restart") and everything stored is what robot-1 sent.
    robot1.put(tracks1, frame("robot-1", 1, 3)).await.unwrap();
    assert!(wait_for(Duration::from_secs(10), || (stored_now(&server, &r1).len() == 4).then_some(())).await.is_some());
    assert_eq!(stored(&server, &r1).await, vec![(1, 0), (1, 1), (1, 2), (1, 3)]);
    let (_, _, metrics) = get(&api, "/metrics");
    assert_eq!(metric(&metrics, "sitetrack_frames_in_total{robot=\"robot-1\"}"), Some(4.0), "{metrics}");
    // Robot-2's own token, declared after the forged one, is up: the forged one was not.
    // (A token counts once it is up, whatever the frames: robot-2 is stale, not offline.)
    let online = |id: &str| {
        let robots = get_json(&api, "/api/v1/robots");
        robots.as_array().unwrap().iter().find(|r| r["robot_id"] == id).is_some_and(|r| r["state"] != "offline")
    };
    assert!(wait_for(Duration::from_secs(10), || online("robot-2").then_some(())).await.is_some(), "robot-2's own token");
    assert!(!online("robot-1"), "a forged token (robot-2's or the viewer's) made robot-1 online");

    // The viewer receives robot-1's frames through the server: at least seq 3, put after
    // the server had the viewer's subscription (declared before its flush); the first
    // ones may have gone before the subscription reached the server.
    let mut seen = Vec::new();
    while seen.last() != Some(&3) {
        seen.push(seen_rx.recv_timeout(Duration::from_secs(10)).unwrap_or_else(|_| panic!("the viewer saw only {seen:?}")));
    }
    assert!(seen.iter().all(|&s| s <= 3), "the viewer saw forged frames: {seen:?}");

    // No certificate, no session: plain TCP to the TLS port, and TLS without a client
    // certificate (client mode fails at once when it cannot connect).
    let port = endpoint.rsplit(':').next().unwrap();
    let plain = peer_config("client", &format!("tcp/127.0.0.1:{port}"));
    assert!(zenoh::open(plain).await.is_err(), "plain TCP reached the TLS listener");
    let mut anonymous = peer_config("client", &endpoint);
    anonymous.insert_json5("transport/link/tls/root_ca_certificate", &format!("{:?}", pki.ca_certificate().display().to_string())).unwrap();
    assert!(zenoh::open(anonymous).await.is_err(), "TLS without a client certificate was accepted");

    forged_token.undeclare().await.unwrap();
    viewer_token.undeclare().await.unwrap();
    own_token.undeclare().await.unwrap();
    for s in [robot1, robot2, viewer] {
        s.close().await.unwrap();
    }
    server.shutdown().await.unwrap();
}

fn stored_now(server: &Server, robot: &Id) -> Vec<(u64, u64)> {
    server.store().frame_seqs(robot).unwrap_or_default()
}

fn peer_config(mode: &str, endpoint: &str) -> zenoh::Config {
    let mut zc = zenoh::Config::default();
    zc.insert_json5("mode", &format!("{mode:?}")).unwrap();
    zc.insert_json5("connect/endpoints", &format!("[{endpoint:?}]")).unwrap();
    zc.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zc
}
