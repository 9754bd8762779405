//! Two site servers on one PostgreSQL: each site's history is served (its own and, with
//! `site=`, the other's when the token names it), neither sees the other's rows without
//! the token's site, and retention on one site leaves the other's rows alone.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use site_server::auth::Scope;
use site_server::{HistoryQuery, Server, ServerConfig, StoreConfig};

async fn start(site: &str, store: &StoreConfig, dir: &std::path::Path) -> Server {
    Server::start(ServerConfig { site_id: site.into(), store: store.clone(), ..loopback_config(dir) }).await.unwrap()
}

/// Publishes frames of `robot-1` on `site` with one worker at `at` until `server` stored
/// some site-track history.
async fn feed(server: &Server, site: &str, at: [f64; 2]) {
    let session = peer_session(&zenoh_endpoint(server).await).await;
    let key = format!("sitetrack/{site}/robot/robot-1/tracks");
    wait_for_subscriber(&session, &key, Duration::from_secs(10)).await;
    let all = HistoryQuery { from_ns: 0, to_ns: i64::MAX, robot: None, label: None, limit: 10, after: None };
    let mut seq = 0;
    let stored = wait_for(Duration::from_secs(20), || {
        let payload = track_frame(site, "robot-1", 1, seq, &[at]);
        seq += 1;
        futures_put(&session, &key, payload);
        server.store().history(&all).ok().filter(|h| !h.is_empty())
    })
    .await;
    assert!(stored.is_some(), "{site}: no site track stored");
    session.close().await.unwrap();
}

fn futures_put(session: &zenoh::Session, key: &str, payload: Vec<u8>) {
    let (session, key) = (session.clone(), key.to_string());
    tokio::spawn(async move { session.put(key, payload).await });
}

fn token(server: &Server, sites: &[&str]) -> Api {
    let sites: Vec<String> = sites.iter().map(|s| s.to_string()).collect();
    let (token, _) = site_server::auth::create_token(server.store().as_ref(), "ana", &sites, &[Scope::Read, Scope::Export], 1).unwrap();
    Api { addr: server.http_addr(), token: Some(token) }
}

fn xs(api: &Api, path: &str) -> (u16, Vec<f64>) {
    let (status, _, body) = get(api, path);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
    let xs = v["items"].as_array().map(|a| a.iter().filter_map(|t| t["x"].as_f64()).collect()).unwrap_or_default();
    (status, xs)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_site_servers_share_one_postgres_and_see_each_other_only_with_the_tokens_site() {
    let store = postgres_store();
    let (dir_a, dir_b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = start("demo", &store, dir_a.path()).await;
    let b = start("north", &store, dir_b.path()).await;
    feed(&a, "demo", [2.0, 3.0]).await;
    feed(&b, "north", [7.0, 1.0]).await;
    let range = "from=2000-01-01T00:00:00Z&limit=100";

    // Each server's own history holds only its own site's worker.
    let own_a = token(&a, &["demo"]);
    let (status, x) = xs(&own_a, &format!("/api/v1/tracks?{range}"));
    assert!(status == 200 && !x.is_empty() && x.iter().all(|x| (x - 2.0).abs() < 0.5), "{status} {x:?}");
    let own_b = token(&b, &["north"]);
    let (_, x) = xs(&own_b, &format!("/api/v1/tracks?{range}"));
    assert!(!x.is_empty() && x.iter().all(|x| (x - 7.0).abs() < 0.5), "{x:?}");

    // The other site only with a token that names it.
    assert_eq!(xs(&own_a, &format!("/api/v1/tracks?{range}&site=north")).0, 403);
    assert_eq!(get(&own_a, &format!("/api/v1/alerts?{range}&site=north")).0, 403);
    assert_eq!(get(&own_a, "/api/v1/heatmap?site=north").0, 403);
    let sites = get_json(&own_a, "/api/v1/sites");
    assert_eq!(sites, serde_json::json!([{"site_id": "demo", "served_here": true}]));
    let both = token(&a, &["demo", "north"]);
    let sites = get_json(&both, "/api/v1/sites");
    assert_eq!(sites, serde_json::json!([{"site_id": "demo", "served_here": true}, {"site_id": "north", "served_here": false}]));
    let (status, x) = xs(&both, &format!("/api/v1/tracks?{range}&site=north"));
    assert!(status == 200 && !x.is_empty() && x.iter().all(|x| (x - 7.0).abs() < 0.5), "north's history through demo's server: {x:?}");
    let (status, _, csv) = get(&both, "/api/v1/tracks.csv?from=2000-01-01T00:00:00Z&site=north");
    assert!(status == 200 && csv.lines().count() > 1, "{status} {csv}");
    assert_eq!(get(&both, "/api/v1/reports?site=north").0, 200);
    assert_eq!(get(&both, &format!("/api/v1/alerts?{range}&site=north")).0, 200);
    assert_eq!(get(&both, "/api/v1/alerts?active=true&site=north").0, 400, "live alerts stay with the owning server");
    assert_eq!(get(&both, "/api/v1/tracks?site=south").0, 403, "a site the token lacks, whether or not it exists");
    assert_eq!(get(&both, "/api/v1/tracks?site=No%20Site").0, 400);
    // A token for every site sees every site.
    let every = token(&b, &["*"]);
    assert_eq!(get_json(&every, "/api/v1/sites").as_array().unwrap().len(), 2);
    assert!(!xs(&every, &format!("/api/v1/tracks?{range}&site=demo")).1.is_empty());
    assert_eq!(get(&every, "/api/v1/tracks?site=south").0, 404, "no such site in the store");

    // Retention on north deletes north's rows only.
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    assert!(b.store().purge_before(now + 1).unwrap() > 0);
    assert!(xs(&own_b, &format!("/api/v1/tracks?{range}")).1.is_empty(), "north's history purged");
    let (_, x) = xs(&own_a, &format!("/api/v1/tracks?{range}"));
    assert!(!x.is_empty(), "demo's history stays");
    a.shutdown().await.unwrap();
    b.shutdown().await.unwrap();
}
