//! A store that runs out of space (the database capped with SQLite's `max_page_count`,
//! as a full disk would be): readiness turns 503 with the reason, liveness stays, the
//! writer waits and retries, and once space is given back every accepted frame is stored.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::{RobotConfig, Server, ServerConfig};
use sitetrack_proto::{self as wire, Id};

fn frame(seq: u64) -> Vec<u8> {
    wire::TrackFrame {
        site_id: Id::parse("demo").unwrap(),
        robot_id: Id::parse("robot-1").unwrap(),
        seq,
        stamp_ns: sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock),
        robot_pose: wire::Pose { position: [0.0, 0.0, 0.4], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        map_frame_id: "map".into(),
        tracks: (0..8)
            .map(|k| wire::Track {
                track_id: k + 1,
                label: wire::Label::Person,
                label_confidence: 0.9,
                position: [k as f64 * 3.0, 1.0],
                velocity: [0.0, 0.0],
                half_width: 0.25,
                motion_state: wire::MotionState::Stationary,
                life: 10,
                position_covariance: [0.01, 0.0, 0.01],
                lidar_support: true,
                camera_support: false,
            })
            .collect(),
        run_id: 1,
    }
    .encode()
}

fn probe(api: &Api, path: &str) -> (u16, String) {
    let (status, _, body) = get(&api.anonymous(), path);
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_store_makes_the_server_unready_and_loses_nothing_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig {
        http_listen: "127.0.0.1:0".into(),
        data_dir: dir.path().to_path_buf(),
        zenoh: site_server::ServerZenohConfig { listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() },
        ..ServerConfig::default()
    };
    config.robots.insert("robot-1".into(), RobotConfig::default());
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
