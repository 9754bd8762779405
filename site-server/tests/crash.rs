//! SIGKILL of a real `site-server serve` child process during a proximity alert, with a
//! real `robot-agent run` child publishing over mutual TLS; the server restarts on the
//! same data directory. Afterwards: every seq of the run stored exactly once or counted
//! as a gap, the alert open at the kill ended (with its reason), no site-track id given
//! twice.

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;
use site_server::demo::{DemoOptions, agent_config, provision, server_config};
use site_server::{HistoryQuery, StoreConfig};
use sitetrack_proto::Id;

fn write_server_config(path: &Path, options: &DemoOptions) {
    let mut c = server_config(options);
    c.alerts.distance_m = 6.0; // any worker the robot sees is near it in this scene
    c.ingest.gap_grace_ms = 1000;
    std::fs::write(path, toml::to_string(&c).unwrap()).unwrap();
}

#[test]
fn sigkill_during_an_alert_loses_nothing_and_leaves_no_alert_open() {
    sigkill_during_an_alert(StoreConfig::default());
}

#[test]
fn sigkill_during_an_alert_loses_nothing_and_leaves_no_alert_open_on_postgres() {
    sigkill_during_an_alert(postgres_store());
}

fn sigkill_during_an_alert(store: StoreConfig) {
    let dir = tempfile::tempdir().unwrap();
    let mut options = DemoOptions {
        robots: 1,
        http_listen: "127.0.0.1:0".into(),
        zenoh_endpoint: "tls/127.0.0.1:0".into(),
        data_dir: dir.path().join("data"),
        store,
        ..DemoOptions::default()
    };
    provision(&options).unwrap();
    let token = {
        let store = options.store.open(&options.data_dir, "demo").unwrap();
        let scopes = [site_server::auth::Scope::Read];
        site_server::auth::create_token(store.as_ref(), "crash-test", &["demo".into()], &scopes, 0).unwrap().0
    };
    let server_toml = dir.path().join("server.toml");
    write_server_config(&server_toml, &options);
    let (mut server, http, zenoh) = serve_child(&server_toml);
    // The restarted server listens where this one did, so the agent finds it again.
    options.zenoh_endpoint = zenoh;
    write_server_config(&server_toml, &options);
    let agent = spawn_agent(&agent_config(&options, 1), dir.path(), "agent");

    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let api = Api { addr: http, token: Some(token.clone()) };
    // An alert the server shows live is committed by its writer thread a moment later;
    // one killed in that moment dies with the queue. The kill comes once the open alert
    // is in the store, as the restart's closing of open alerts is what is under test.
    let alert = rt.block_on(wait_for(Duration::from_secs(90), || {
        let a = get_json(&api, "/api/v1/alerts?active=true");
        let a = a.as_array()?.first().cloned()?;
        let id = a["id"].as_str()?;
        let stored = options.store.open(&options.data_dir, "demo").ok()?.alert(id).ok()??;
        stored.alert.ended_ns.is_none().then_some(a)
    }));
    let alert = alert.expect("a proximity alert, stored and open, while the robot walks beside a worker");
    let robot = Id::parse("robot-1").unwrap();
    // Every id the running server may have given out: stored or reserved.
    let given_out = options.store.open(&options.data_dir, "demo").unwrap().resume_state().unwrap().max_site_track_id;

    let killed_ns = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    server.kill().unwrap(); // SIGKILL: queued frames and open alerts die with it
    server.wait().unwrap();
    // The outage itself, not a wait for readiness.
    std::thread::sleep(Duration::from_secs(2));
    let (mut server, http, _) = serve_child(&server_toml);
    let restarted_ns = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let api = Api { addr: http, token: Some(token) };
    let stored = |api: &Api| get_json(api, "/api/v1/robots")[0]["frames_in"].as_u64().unwrap_or(0);
    assert!(rt.block_on(wait_for(Duration::from_secs(30), || (stored(&api) >= 30).then_some(()))).is_some(), "the agent came back");

    // The alert open at the kill ended, saying why.
    let from = site_server::api::rfc3339(alert["started_ns"].as_i64().unwrap());
    let alerts = get_json(&api, &format!("/api/v1/alerts?from={from}&limit=100"));
    let same = alerts.as_array().unwrap().iter().find(|a| a["started_ns"] == alert["started_ns"] && a["track_id"] == alert["track_id"]);
    let same = same.expect("the alert is still in the history");
    assert_eq!(same["active"], false, "{same}");
    assert!(same["end_reason"].as_str().unwrap_or("").contains("restart"), "{same}");

    // The outage window is in the history: the frames the agent's cache held came back
    // and were fused (or backfilled) into the site tracks.
    let window =
        format!("/api/v1/tracks?from={}&to={}&limit=1000", site_server::api::rfc3339(killed_ns), site_server::api::rfc3339(restarted_ns));
    let outage = rt.block_on(wait_for(Duration::from_secs(20), || {
        let rows = get_json(&api, &window);
        let n = rows["items"].as_array().map_or(0, Vec::len);
        (n > 0).then_some(n)
    }));
    assert!(outage.is_some(), "site-track history between the kill and the restart");

    // Stop the agent (Ctrl-C), let gaps settle, then account for every seq.
    let published = stop_agent(agent);
    let accounted = rt.block_on(wait_for(Duration::from_secs(20), || {
        let (_, _, m) = get(&api, "/metrics");
        let gaps = metric(&m, "sitetrack_seq_gap_frames_total{robot=\"robot-1\"}")? as u64;
        let store = options.store.open(&options.data_dir, "demo").ok()?;
        let seqs = store.frame_seqs(&robot).ok()?;
        (seqs.len() as u64 + gaps == published).then_some((seqs, gaps))
    }));
    let (seqs, gaps) = accounted.expect("every published seq stored or counted as a gap");
    let mut unique: Vec<(u64, u64)> = seqs.clone();
    unique.dedup();
    assert_eq!(unique.len(), seqs.len(), "each stored once");
    eprintln!("published {published}, stored {}, gap frames {gaps}", seqs.len());

    // No site-track id given twice: every site track updated by the restarted server has
    // an id past all the killed one may have given out.
    let store = options.store.open(&options.data_dir, "demo").unwrap();
    let after = HistoryQuery { from_ns: restarted_ns, to_ns: i64::MAX, robot: None, label: None, limit: 1_000_000, after: None };
    let rows = store.history(&after).unwrap();
    assert!(!rows.is_empty(), "site tracks after the restart");
    assert!(rows.iter().all(|r| r.track.id > given_out), "an id at or below {given_out} was given again");
    server.kill().unwrap();
    server.wait().unwrap();
}
