//! A run is owned by its publisher: a second agent publishing as the same robot (a
//! duplicate configuration, a replay beside the live robot) is refused while the first
//! lives; the robot shows `conflict`, and the first run stays stored and fused. Real
//! agents over mutual TLS with the default-deny ACL.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::Server;
use site_server::demo::{RobotHandle, agent_config, provision, server_config};
use sitetrack_proto::Id;

fn runs(server: &Server, robot: &Id, run: u64) -> usize {
    server.store().frame_seqs(robot).unwrap_or_default().iter().filter(|(r, _)| *r == run).count()
}

fn state(api: &Api, robot: &str) -> Option<String> {
    let robots = get_json(api, "/api/v1/robots");
    robots.as_array()?.iter().find(|r| r["robot_id"] == robot).map(|r| r["state"].as_str().unwrap_or("").to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_duplicate_publisher_does_not_take_a_live_robot_over() {
    let dir = tempfile::tempdir().unwrap();
    let mut options = demo_options(1, dir.path());
    provision(&options).unwrap();
    let server = Server::start(server_config(&options)).await.unwrap();
    options.zenoh_endpoint = zenoh_endpoint(&server).await;
    let api = Api::for_server(&server);
    let robot = Id::parse("robot-1").unwrap();

    let first_run = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let first = RobotHandle::spawn(agent_config(&options, 1), first_run);
    let started = wait_for(Duration::from_secs(20), || (runs(&server, &robot, first_run as u64) >= 20).then_some(())).await;
    assert!(started.is_some(), "the first run is stored");

    // The same robot again, a later run.
    let second_run = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let second = RobotHandle::spawn(agent_config(&options, 1), second_run);
    let conflict = wait_for(Duration::from_secs(20), || {
        let (_, _, m) = get(&api, "/metrics");
        let refused = metric(&m, "sitetrack_frames_rejected_total{reason=\"run_conflict\"}")?;
        (state(&api, "robot-1").as_deref() == Some("conflict") && refused >= 5.0).then_some(())
    })
    .await;
    assert!(conflict.is_some(), "the robot shows conflict and the newer run's frames are refused: {:?}", state(&api, "robot-1"));
    // The first run goes on being stored; the second has nothing stored.
    let at_conflict = runs(&server, &robot, first_run as u64);
    let goes_on = wait_for(Duration::from_secs(20), || (runs(&server, &robot, first_run as u64) >= at_conflict + 20).then_some(())).await;
    assert!(goes_on.is_some(), "the first run keeps being stored");
    assert_eq!(runs(&server, &robot, second_run as u64), 0);
    // And fused: robot-1's tracks become live site tracks during the conflict (the scene's
    // workers are confirmed after a few seconds of scans).
    let fused = wait_for(Duration::from_secs(40), || {
        let live = get_json(&api, "/api/v1/tracks/live");
        let by_1 = live["tracks"].as_array()?.iter().any(|t| t["robots"].as_array().is_some_and(|r| r.iter().any(|x| x == "robot-1")));
        (by_1 && state(&api, "robot-1").as_deref() == Some("conflict")).then_some(())
    })
    .await;
    assert!(fused.is_some(), "robot-1's tracks are live while the duplicate runs");
    assert_eq!(runs(&server, &robot, second_run as u64), 0);

    // The duplicate stops: the conflict ends, the first run still owns the robot.
    second.stop().await.unwrap();
    let cleared = wait_for(Duration::from_secs(20), || (state(&api, "robot-1").as_deref() == Some("online")).then_some(())).await;
    assert!(cleared.is_some(), "{:?}", state(&api, "robot-1"));
    first.stop().await.unwrap();
    server.shutdown().await.unwrap();
}
