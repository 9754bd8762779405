//! A store that runs out of space (the database capped with SQLite's `max_page_count`,
//! as a full disk would be): readiness turns 503 with the reason, liveness stays, the
//! writer waits and retries, and once space is given back every accepted frame is stored.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::Server;
use sitetrack_proto::Id;

fn frame(seq: u64) -> Vec<u8> {
    let positions: Vec<[f64; 2]> = (0..8).map(|k| [f64::from(k) * 3.0, 1.0]).collect();
    track_frame("demo", "robot-1", 1, seq, &positions)
}

fn probe(api: &Api, path: &str) -> (u16, String) {
    let (status, _, body) = get(&api.anonymous(), path);
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_store_makes_the_server_unready_and_loses_nothing_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = loopback_config(dir.path());
    config.store.max_db_mb = 1;
    let server = Server::start(config).await.unwrap();
    let api = Api::for_server(&server);
    assert_eq!(probe(&api, "/api/v1/health/ready").0, 200);

    let session = peer_session(&zenoh_endpoint(&server).await).await;
    let key = "sitetrack/demo/robot/robot-1/tracks";
    wait_for_subscriber(&session, key, Duration::from_secs(10)).await;
    // Publish until the store is full (bounded: a 1 MB cap fills long before).
    let mut seq = 0;
    let mut full = None;
    while seq < 20_000 && full.is_none() {
        session.put(key, frame(seq)).await.unwrap();
        seq += 1;
        if seq % 50 == 0 {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let (status, body) = probe(&api, "/api/v1/health/ready");
            if status == 503 {
                full = Some(body);
            }
        }
    }
    let body = full.expect("the capped store filled up");
    assert!(body.contains("store's last batch failed"), "{body}");
    assert_eq!(probe(&api, "/api/v1/health/live").0, 200, "not ready, but live");

    // Space comes back: the writer's retry stores what it held, and ingest goes on.
    server.store().set_max_size_mb(None).unwrap();
    for _ in 0..20 {
        session.put(key, frame(seq)).await.unwrap();
        seq += 1;
    }
    let robot = Id::parse("robot-1").unwrap();
    let settled = wait_for(Duration::from_secs(60), || {
        let accepted = server.metrics().robot_counters("robot-1").frames_in;
        let stored = server.store().frame_seqs(&robot).ok()?.len() as u64;
        (probe(&api, "/api/v1/health/ready").0 == 200 && stored == accepted && accepted > 0).then_some((accepted, stored))
    })
    .await;
    let (accepted, _) = settled.expect("ready again with every accepted frame stored");
    eprintln!("published {seq}, accepted {accepted}, all stored after space came back");
    let seqs = server.store().frame_seqs(&robot).unwrap();
    let mut unique: Vec<u64> = seqs.iter().map(|(_, s)| *s).collect();
    unique.dedup();
    assert_eq!(unique.len(), seqs.len(), "each stored once");
    session.close().await.unwrap();
    server.shutdown().await.unwrap();
}
