//! Restarting site-server mid-run: the history from before stays, frames published
//! while it was down come back from the publishers' caches, and what the caches no
//! longer hold is counted as a gap. The tests count `seq` numbers.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::demo::{RobotHandle, agent_config, server_config};
use site_server::{Server, ServerConfig};
use sitetrack_proto::Id;

/// The demo's server configuration (mutual TLS, default-deny ACL), its PKI made.
fn config(options: &site_server::demo::DemoOptions) -> ServerConfig {
    site_server::demo::provision(options).unwrap();
    let mut c = server_config(options);
    c.ingest.gap_grace_ms = 1000;
    c
}

async fn stored_frames(server: &Server, robot: &Id) -> usize {
    server.store().frame_seqs(robot).map(|v| v.len()).unwrap_or(0)
}

async fn wait_stored(server: &Server, robot: &Id, n: usize, timeout: Duration) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        if stored_frames(server, robot).await >= n {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restart_keeps_the_history_and_recovers_what_was_published_while_down() {
    restart_keeps_the_history(site_server::StoreConfig::default()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restart_keeps_the_history_and_recovers_what_was_published_while_down_on_postgres() {
    restart_keeps_the_history(postgres_store()).await;
}

async fn restart_keeps_the_history(store: site_server::StoreConfig) {
    let dir = tempfile::tempdir().unwrap();
    let mut options = demo_options(1, dir.path());
    options.store = store;
    let robot = Id::parse("robot-1").unwrap();
    let first = Server::start(config(&options)).await.unwrap();
    // The second server listens where the first really did, so the agent finds it again.
    options.zenoh_endpoint = zenoh_endpoint(&first).await;
    let start_ns = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let agent = RobotHandle::spawn(agent_config(&options, 1), start_ns);
    assert!(wait_stored(&first, &robot, 30, Duration::from_secs(20)).await, "first server stored no frames");
    let everything = site_server::HistoryQuery { from_ns: start_ns, to_ns: i64::MAX, robot: None, label: None, limit: 10, after: None };
    let tracked = wait_for(Duration::from_secs(20), || first.store().history(&everything).ok().filter(|h| !h.is_empty())).await;
    assert!(tracked.is_some(), "first server stored no site track");
    let before = stored_frames(&first, &robot).await;
    first.shutdown().await.unwrap();
    let down_ns = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);

    // The outage itself (not a wait for readiness): down for 2 s, about 20 frames go to
    // the publisher's cache only.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let second = Server::start(config(&options)).await.unwrap();
    let api = Api::for_server(&second);
    // Ready again when the outage's frames came back and live ones follow them.
    assert!(wait_stored(&second, &robot, before + 30, Duration::from_secs(30)).await, "the agent never reached the second server");
    let summary = agent.stop().await.unwrap();
    let published = summary.frames_published as usize;
    if !wait_stored(&second, &robot, published, Duration::from_secs(15)).await {
        let stored: std::collections::BTreeSet<u64> = second.store().frame_seqs(&robot).unwrap().into_iter().map(|(_, s)| s).collect();
        let missing: Vec<u64> = (0..published as u64).filter(|s| !stored.contains(s)).collect();
        let (_, _, metrics) = get(&api, "/metrics");
        let metrics: Vec<&str> = metrics.lines().filter(|l| l.contains("robot-1") || l.contains("reject")).collect();
        panic!("not every frame stored: {published} published, missing seqs {missing:?}\n{}", metrics.join("\n"));
    }

    let seqs = second.store().frame_seqs(&robot).unwrap();
    let expected: Vec<(u64, u64)> = (0..published as u64).map(|s| (start_ns as u64, s)).collect();
    assert_eq!(seqs, expected, "every seq of the run exactly once");
    let (_, _, metrics) = get(&api, "/metrics");
    let recovered = metric(&metrics, "sitetrack_frames_recovered_total{robot=\"robot-1\"}").unwrap();
    let gaps = metric(&metrics, "sitetrack_seq_gap_frames_total{robot=\"robot-1\"}").unwrap();
    eprintln!("published {published}, recovered after the restart {recovered}, gap frames {gaps}");
    assert!(recovered >= 10.0, "frames of the outage came back from the cache: {recovered}");
    assert_eq!(gaps, 0.0);

    // History from before the restart is still served.
    let from = site_server::api::rfc3339(start_ns);
    let to = site_server::api::rfc3339(down_ns);
    let page = get_json(&api, &format!("/api/v1/tracks?from={from}&to={to}&limit=10"));
    assert!(!page["items"].as_array().unwrap().is_empty(), "no history from before the restart: {page}");
    second.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn frames_the_cache_no_longer_holds_are_counted_as_a_gap() {
    let dir = tempfile::tempdir().unwrap();
    let mut options = demo_options(1, dir.path());
    let robot = Id::parse("robot-1").unwrap();
    let first = Server::start(config(&options)).await.unwrap();
    options.zenoh_endpoint = zenoh_endpoint(&first).await;
    let mut agent_cfg = agent_config(&options, 1);
    agent_cfg.zenoh.cache_frames = 5;
    let agent = RobotHandle::spawn(agent_cfg, sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock));
    assert!(wait_stored(&first, &robot, 20, Duration::from_secs(20)).await);
    let before = stored_frames(&first, &robot).await;
    first.shutdown().await.unwrap();
    // The outage: down for 3 s, about 30 frames, of which the cache keeps 5.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let second = Server::start(config(&options)).await.unwrap();
    let api = Api::for_server(&second);
    // Live frames after the outage reach the second server.
    assert!(wait_stored(&second, &robot, before + 20, Duration::from_secs(30)).await, "the agent never reached the second server");
    let published = agent.stop().await.unwrap().frames_published;

    let counted = wait_for(Duration::from_secs(10), || {
        let stored = second.store().frame_seqs(&robot).ok()?;
        let missing = published - stored.len() as u64;
        let (_, _, metrics) = get(&api, "/metrics");
        let gaps = metric(&metrics, "sitetrack_seq_gap_frames_total{robot=\"robot-1\"}")? as u64;
        (missing > 0 && gaps == missing).then_some((missing, stored))
    })
    .await;
    let Some((missing, stored)) = counted else {
        let (_, _, metrics) = get(&api, "/metrics");
        panic!("gap frames never matched the missing seqs ({published} published): {metrics}");
    };
    eprintln!("published {published}, stored {}, missing {missing}: all counted as gap frames", stored.len());
    // The missing seqs are one run of the outage, and the store has no duplicates.
    let mut seen: Vec<u64> = stored.iter().map(|(_, s)| *s).collect();
    seen.dedup();
    assert_eq!(seen.len(), stored.len());
    assert!(missing >= 10, "an outage of 3 s with a cache of 5 frames loses more: {missing}");
    second.shutdown().await.unwrap();
}
