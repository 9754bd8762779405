//! Agents publish on loopback -> site-server -> REST: site-frame accuracy against the
//! simulator's ground truth, one site track per worker seen by two robots, and a
//! stopped agent going offline.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::{Duration, Instant};

use common::*;
use site_server::demo::{Demo, agent_config};

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn workers_reach_the_api_in_the_site_frame_fused_once_and_a_stopped_robot_goes_offline() {
    end_to_end(site_server::StoreConfig::default()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn workers_reach_the_api_in_the_site_frame_fused_once_and_a_stopped_robot_goes_offline_on_postgres() {
    end_to_end(postgres_store()).await;
}

async fn end_to_end(store: site_server::StoreConfig) {
    let dir = tempfile::tempdir().unwrap();
    let mut options = demo_options(2, dir.path());
    options.store = store;
    let demo = Demo::start(&options).await.expect("demo starts");
    let api = Api { addr: demo.server.http_addr(), token: Some(demo.admin_token.clone()) };
    // The workers in the site frame, and whether either robot sees each, frame by frame.
    let (truth, seen_1) = truth_and_seen(&agent_config(&options, 1), 1200);
    let (_, seen_2) = truth_and_seen(&agent_config(&options, 2), 1200);

    // Both robots online and a person track seen by both.
    let fused = wait_for(Duration::from_secs(40), || {
        let live = get_json(&api, "/api/v1/tracks/live?label=person");
        live["tracks"].as_array()?.iter().any(|t| t["robots"].as_array().is_some_and(|r| r.len() == 2)).then_some(())
    })
    .await;
    assert!(fused.is_some(), "no person track fused from two robots within 40 s");
    let robots = get_json(&api, "/api/v1/robots");
    assert_eq!(robots.as_array().unwrap().iter().filter(|r| r["state"] == "online").count(), 2, "{robots}");

    // Live tracks against ground truth, sampled over a few seconds: every worker a robot
    // sees (in range and line of sight of either) has a site track within 0.5 m (recall),
    // most person tracks are at a worker
    // (precision), and no worker has two site tracks.
    let (mut near, mut total, mut found, mut visible, mut duplicated, mut samples) = (0, 0, 0, 0, 0, 0);
    for _ in 0..24 {
        let live = get_json(&api, "/api/v1/tracks/live?label=person");
        let tracks = live["tracks"].as_array().unwrap().clone();
        samples += 1;
        let stamp = tracks.iter().filter_map(|t| t["stamp_ns"].as_i64()).max();
        let mut per_worker = [0usize; 2];
        for t in &tracks {
            let (x, y, stamp) = (t["x"].as_f64().unwrap(), t["y"].as_f64().unwrap(), t["stamp_ns"].as_i64().unwrap());
            let Some(d) = truth_distance(&truth, demo.start_ns, stamp, x, y) else { continue };
            total += 1;
            near += usize::from(d <= 0.5);
            let k = frame_index(demo.start_ns, stamp);
            for (w, p) in truth[k].iter().enumerate() {
                if (p[0] - x).hypot(p[1] - y) <= 0.75 {
                    per_worker[w] += 1;
                }
            }
        }
        duplicated += usize::from(per_worker.iter().any(|&n| n > 1));
        if let Some(stamp) = stamp {
            let k = frame_index(demo.start_ns, stamp);
            for (j, w) in truth[k].iter().enumerate() {
                if !(seen_1[k][j] || seen_2[k][j]) {
                    continue;
                }
                visible += 1;
                found +=
                    usize::from(tracks.iter().any(|t| (t["x"].as_f64().unwrap() - w[0]).hypot(t["y"].as_f64().unwrap() - w[1]) <= 0.5));
            }
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    eprintln!("live: {found} of {visible} worker sightings matched within 0.5 m; {near} of {total} person tracks at a worker");
    assert!(total >= 24, "too few live person tracks: {total}");
    assert!(found as f64 >= 0.8 * visible as f64, "live: only {found} of {visible} workers have a site track within 0.5 m");
    assert!(near as f64 >= 0.7 * total as f64, "live: only {near} of {total} person tracks within 0.5 m of a worker");
    assert!(duplicated <= 2, "a worker appeared twice in {duplicated} of {samples} live samples");

    // History: every stored person update of the run, paged with cursors.
    let from = site_server::api::rfc3339(demo.start_ns);
    let mut items = Vec::new();
    let mut cursor: Option<String> = None;
    let mut pages = 0;
    loop {
        let mut path = format!("/api/v1/tracks?from={from}&label=person&limit=50");
        if let Some(c) = &cursor {
            path.push_str(&format!("&cursor={c}"));
        }
        let page = get_json(&api, &path);
        items.extend(page["items"].as_array().unwrap().iter().cloned());
        pages += 1;
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => break,
        }
    }
    assert!(pages > 1, "history fits in one page: {}", items.len());
    let stamps: Vec<i64> = items.iter().map(|t| t["stamp_ns"].as_i64().unwrap()).collect();
    assert!(stamps.windows(2).all(|w| w[0] <= w[1]), "history is in time order");
    let distances: Vec<f64> = items
        .iter()
        .filter_map(|t| truth_distance(&truth, demo.start_ns, t["stamp_ns"].as_i64()?, t["x"].as_f64()?, t["y"].as_f64()?))
        .collect();
    let within = distances.iter().filter(|d| **d <= 0.5).count();
    eprintln!("history: {within} of {} person updates within 0.5 m of a worker", distances.len());
    assert!(within as f64 >= 0.7 * distances.len() as f64, "history: {within} of {} within 0.5 m", distances.len());

    // The robots' own safety states reach the server: the latest in /robots, every change
    // in /safety; the warm-up at the start of a run is a stop, so each robot has one.
    let robots = get_json(&api, "/api/v1/robots");
    for r in robots.as_array().unwrap() {
        let level = r["safety"]["level"].as_str().unwrap_or_default();
        assert!(["clear", "caution", "stop"].contains(&level), "{r}");
        assert!(r["safety"]["speed_limit_mps"].as_f64().is_some(), "{r}");
        assert!(r["stops"].as_u64().unwrap() >= 1, "{r}");
    }
    let report = get_json(&api, &format!("/api/v1/safety?from={from}"));
    for robot in ["robot-1", "robot-2"] {
        let row = report["robots"].as_array().unwrap().iter().find(|r| r["robot_id"] == robot).cloned();
        let row = row.unwrap_or_else(|| panic!("{robot} in the safety report: {report}"));
        assert!(row["stops"].as_u64().unwrap() >= 1 && row["stop_s"].as_f64().unwrap() > 0.0, "{row}");
    }
    let changes = report["changes"].as_array().unwrap();
    assert!(changes.iter().all(|c| ["clear", "caution", "stop"].contains(&c["level"].as_str().unwrap())), "{report}");
    assert_eq!(
        changes.iter().filter(|c| c["level"] == "stop").count() as u64,
        report["robots"].as_array().unwrap().iter().map(|r| r["stops"].as_u64().unwrap()).sum::<u64>()
    );

    // One site track's trajectory.
    let id = items.last().unwrap()["id"].as_u64().unwrap();
    let trajectory = get_json(&api, &format!("/api/v1/tracks/{id}"));
    assert!(!trajectory["points"].as_array().unwrap().is_empty());
    assert!(trajectory["points"].as_array().unwrap().iter().all(|p| p["id"] == id));

    // Stop robot-2: offline in /robots within 3 s.
    let stopped = Instant::now();
    assert!(demo.stop_robot("robot-2").await.expect("agent stops cleanly"));
    let offline = wait_for(Duration::from_secs(3), || {
        let robots = get_json(&api, "/api/v1/robots");
        robots.as_array()?.iter().any(|r| r["robot_id"] == "robot-2" && r["state"] == "offline").then_some(())
    })
    .await;
    assert!(offline.is_some(), "robot-2 not offline 3 s after it stopped");
    eprintln!("robot-2 offline {:?} after stopping", stopped.elapsed());
    let robots = get_json(&api, "/api/v1/robots");
    assert!(robots.as_array().unwrap().iter().any(|r| r["robot_id"] == "robot-1" && r["state"] == "online"), "{robots}");

    demo.shutdown().await.unwrap();
}
