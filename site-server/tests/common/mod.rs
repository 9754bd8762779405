//! Helpers of the end-to-end tests: loopback listeners on port 0, a minimal HTTP/1.1
//! client, polling on a condition, and the simulator's ground truth in the site frame.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use robot_agent::{AgentConfig, SourceConfig};
use site_server::demo::DemoOptions;
use sitetrack_sim::Simulator;

/// Demo options on loopback port 0 (HTTP and Zenoh) and a temporary data directory; the
/// ports come back from the server ([`zenoh_endpoint`]).
pub fn demo_options(robots: usize, data_dir: &std::path::Path) -> DemoOptions {
    DemoOptions {
        robots,
        http_listen: "127.0.0.1:0".into(),
        zenoh_endpoint: "tls/127.0.0.1:0".into(),
        data_dir: data_dir.to_path_buf(),
        ..DemoOptions::default()
    }
}

/// A server configuration on loopback port 0 (HTTP, plain-TCP Zenoh: no TLS, no ACL),
/// data in `dir`, one configured robot `robot-1`.
pub fn loopback_config(dir: &std::path::Path) -> site_server::ServerConfig {
    let mut config = site_server::ServerConfig {
        http_listen: "127.0.0.1:0".into(),
        data_dir: dir.to_path_buf(),
        zenoh: site_server::ServerZenohConfig { listen: vec!["tcp/127.0.0.1:0".into()], ..Default::default() },
        ..site_server::ServerConfig::default()
    };
    config.robots.insert("robot-1".into(), site_server::RobotConfig::default());
    config
}

/// A TrackFrame of `robot` on `site`, stamped now, with one stationary person track at
/// each of `positions` (ids from 1).
pub fn track_frame(site: &str, robot: &str, run_id: u64, seq: u64, positions: &[[f64; 2]]) -> Vec<u8> {
    use sitetrack_proto as wire;
    wire::TrackFrame {
        site_id: wire::Id::parse(site).unwrap(),
        robot_id: wire::Id::parse(robot).unwrap(),
        seq,
        stamp_ns: sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock),
        robot_pose: wire::Pose { position: [0.0, 0.0, 0.4], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        map_frame_id: "map".into(),
        tracks: positions
            .iter()
            .zip(1..)
            .map(|(&position, track_id)| wire::Track {
                track_id,
                label: wire::Label::Person,
                label_confidence: 0.9,
                position,
                velocity: [0.0, 0.0],
                half_width: 0.25,
                motion_state: wire::MotionState::Stationary,
                life: 10,
                position_covariance: [0.01, 0.0, 0.01],
                lidar_support: true,
                camera_support: true,
            })
            .collect(),
        run_id,
    }
    .encode()
}

/// Starts `site-server serve --config` as a child process and reads its listening
/// lines: (child, HTTP address, Zenoh endpoint). Its stdout keeps being drained.
pub fn serve_child(config: &std::path::Path) -> (std::process::Child, SocketAddr, String) {
    use std::io::BufRead as _;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_site-server"))
        .args(["serve", "--config", config.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let (mut http, mut zenoh) = (None, None);
    let mut line = String::new();
    while (http.is_none() || zenoh.is_none()) && out.read_line(&mut line).unwrap() > 0 {
        match sitetrack_common::parse_listening_line(&line) {
            Some(("http", a)) => http = Some(a.parse().unwrap()),
            Some(("zenoh", e)) => zenoh = Some(e.to_string()),
            _ => {}
        }
        line.clear();
    }
    std::thread::spawn(move || for _ in out.lines() {});
    (child, http.expect("a listening http= line"), zenoh.expect("a listening zenoh= line"))
}

/// The robot-agent binary beside this package's: `cargo test --workspace` builds it for
/// robot-agent's own tests; `cargo test -p site-server` alone builds it here.
pub fn robot_agent_bin() -> std::path::PathBuf {
    let site_server = std::path::PathBuf::from(env!("CARGO_BIN_EXE_site-server"));
    let bin = site_server.with_file_name("robot-agent");
    if bin.exists() {
        return bin;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(cargo).args(["build", "-q", "-p", "robot-agent", "--bin", "robot-agent"]).status().unwrap();
    assert!(status.success() && bin.exists(), "robot-agent built at {}", bin.display());
    bin
}

/// A `robot-agent run` child process with `config` (written beside `dir`), stdout piped
/// (it prints its summary there when stopped).
pub fn spawn_agent(config: &AgentConfig, dir: &std::path::Path, name: &str) -> std::process::Child {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(config).unwrap()).unwrap();
    std::process::Command::new(robot_agent_bin())
        .args(["run", "--config", path.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

/// Stops an agent child with Ctrl-C (SIGINT) and returns how many frames it published
/// (the second word of its summary).
pub fn stop_agent(mut agent: std::process::Child) -> u64 {
    std::process::Command::new("kill").args(["-INT", &agent.id().to_string()]).status().unwrap();
    let mut summary = String::new();
    let _ = std::io::Read::read_to_string(agent.stdout.as_mut().unwrap(), &mut summary);
    agent.wait().unwrap();
    summary.split_whitespace().nth(1).and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("agent summary: {summary:?}"))
}

/// The TCP or TLS endpoint a running server's Zenoh session bound.
pub async fn zenoh_endpoint(server: &site_server::Server) -> String {
    server.zenoh_endpoints().await.into_iter().find(|e| e.starts_with("tcp/") || e.starts_with("tls/")).expect("the server listens")
}

/// A Zenoh session in `mode` to `endpoint` with mutual TLS `files`, multicast scouting off.
pub async fn tls_session(mode: &str, endpoint: &str, files: &sitetrack_common::TlsFiles) -> zenoh::Result<zenoh::Session> {
    let connect = vec![endpoint.to_string()];
    let c = sitetrack_common::session_config(&sitetrack_common::SessionSettings {
        mode,
        connect: &connect,
        listen: &[],
        multicast_scouting: false,
        reconnect_max: None,
        tls: Some(files),
    })
    .unwrap();
    zenoh::open(c).await
}

/// A Zenoh peer session to `endpoint`, multicast scouting off.
pub async fn peer_session(endpoint: &str) -> zenoh::Session {
    let mut zc = zenoh::Config::default();
    zc.insert_json5("mode", "\"peer\"").unwrap();
    zc.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    zc.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(zc).await.unwrap()
}

/// Waits until a subscriber (the server's) matches `key` from `session`: the route a
/// put needs exists. Panics after `timeout`.
pub async fn wait_for_subscriber(session: &zenoh::Session, key: &str, timeout: Duration) {
    let publisher = session.declare_publisher(key.to_string()).await.unwrap();
    let listener = publisher.matching_listener().await.unwrap();
    if publisher.matching_status().await.unwrap().matching() {
        return;
    }
    let matched = tokio::time::timeout(timeout, async {
        while let Ok(s) = listener.recv_async().await {
            if s.matching() {
                return;
            }
        }
    })
    .await;
    assert!(matched.is_ok(), "no subscriber on {key} after {timeout:?}");
}

/// A server's HTTP address and the bearer token requests carry.
#[derive(Debug, Clone)]
pub struct Api {
    /// Where the server listens.
    pub addr: SocketAddr,
    /// `Authorization: Bearer` of every request, if any.
    pub token: Option<String>,
}

impl Api {
    /// `server`'s API with a new `read` + `export` token made in its store.
    pub fn for_server(server: &site_server::Server) -> Self {
        let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
        let scopes = [site_server::auth::Scope::Read, site_server::auth::Scope::Export];
        let (token, _) = site_server::auth::create_token(server.store().as_ref(), "test", &["*".into()], &scopes, now).unwrap();
        Self { addr: server.http_addr(), token: Some(token) }
    }

    /// The same server without a token.
    pub fn anonymous(&self) -> Self {
        Self { addr: self.addr, token: None }
    }
}

/// GET `path`; returns (status, content type, body).
pub fn get(api: &Api, path: &str) -> (u16, String, String) {
    request(api, "GET", path, &[], "")
}

/// A request with extra `headers` and `body`; returns (status, content type, body).
pub fn request(api: &Api, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> (u16, String, String) {
    let addr = api.addr;
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut head = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        head.push_str(&format!("Host: {addr}\r\n"));
    }
    if let Some(t) = &api.token {
        head.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    write!(s, "{head}\r\n{body}").unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).expect("read");
    let text = String::from_utf8_lossy(&raw).to_string();
    let (head, body) = text.split_once("\r\n\r\n").expect("HTTP response");
    let status = head.split(' ').nth(1).and_then(|c| c.parse().ok()).expect("status");
    let content_type =
        head.lines().find_map(|l| l.to_ascii_lowercase().strip_prefix("content-type:").map(|v| v.trim().to_string())).unwrap_or_default();
    let body = if head.to_ascii_lowercase().contains("transfer-encoding: chunked") { dechunk(body) } else { body.to_string() };
    (status, content_type, body)
}

fn dechunk(mut body: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = body.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        body = rest[n..].trim_start_matches("\r\n");
    }
    out
}

/// GET a JSON document (status 200).
pub fn get_json(api: &Api, path: &str) -> serde_json::Value {
    let (status, _, body) = get(api, path);
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap_or_else(|e| panic!("{path}: {e}: {body}"))
}

/// Polls `f` every 100 ms until it returns Some or `timeout` passes.
pub async fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if start.elapsed() > timeout {
            return None;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The value of a Prometheus sample such as `sitetrack_frames_in_total{robot="robot-1"}`.
pub fn metric(text: &str, name_and_labels: &str) -> Option<f64> {
    text.lines().find_map(|l| l.strip_prefix(name_and_labels).and_then(|v| v.trim().parse().ok()))
}

/// Workers' true site-frame positions per frame index, from robot `config`'s simulator
/// (the same scene every demo robot simulates).
pub fn truth(config: &AgentConfig, frames: usize) -> Vec<Vec<[f64; 2]>> {
    truth_and_seen(config, frames).0
}

/// [`truth`], and per frame whether each worker is in LiDAR range and line of sight of
/// this robot, from one run of its simulator.
pub fn truth_and_seen(config: &AgentConfig, frames: usize) -> (Vec<Vec<[f64; 2]>>, Vec<Vec<bool>>) {
    let SourceConfig::Sim { sim, .. } = &config.source else { panic!("demo robots are simulated") };
    // Same duration as the agent: the walks are drawn for the whole run.
    let scene_from_map = sim.scene_from_map.isometry3();
    Simulator::new(sitetrack_sim::SimConfig::clone(sim), &config.pipeline.camera)
        .take(frames)
        .map(|f| {
            let at = |w: &sitetrack_sim::WorkerTruth| {
                let p = scene_from_map * nalgebra::Point3::new(w.x, w.y, 0.0);
                [p.x, p.y]
            };
            (f.workers.iter().map(at).collect::<Vec<_>>(), f.workers.iter().map(|w| w.visible).collect::<Vec<_>>())
        })
        .unzip()
}

/// Index of the frame stamped `stamp_ns` (frames every 100 ms from `start_ns`).
pub fn frame_index(start_ns: i64, stamp_ns: i64) -> usize {
    usize::try_from((stamp_ns - start_ns + 50_000_000) / 100_000_000).unwrap_or(0)
}

/// Distance from `(x, y)` to the nearest worker at `stamp_ns` (frames every 100 ms from `start_ns`).
pub fn truth_distance(truth: &[Vec<[f64; 2]>], start_ns: i64, stamp_ns: i64, x: f64, y: f64) -> Option<f64> {
    truth.get(frame_index(start_ns, stamp_ns))?.iter().map(|w| (w[0] - x).hypot(w[1] - y)).reduce(f64::min)
}

/// The store configuration of a fresh PostgreSQL database on this test binary's server
/// (one server per binary, one database per call).
pub fn postgres_store() -> site_server::StoreConfig {
    let pg = site_server::testing::shared_postgres();
    let url = pg.create_database(&site_server::testing::unique_site("test").replace('-', "_")).unwrap();
    site_server::StoreConfig { backend: site_server::StoreBackend::Postgres, postgres_url: url, ..Default::default() }
}
