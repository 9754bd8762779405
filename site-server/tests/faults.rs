//! Faults with real processes: a `site-server serve` child and `robot-agent` children over
//! mutual TLS, on loopback.
//! - One robot cut off for 30 s by a TCP proxy inside the test (its cache: 200 frames):
//!   the cache's frames come back, the rest are counted as gaps exactly, and the other
//!   robot is unaffected.
//! - Robots 3 s ahead and 3 s behind (the agent's `clock_offset_ms`): the on-time robot's
//!   tracks stay live and in server time, and its alerts go on.
//! - A duplicate publisher and a `replay --publish` with a live robot's identity: the live
//!   robot stays owner and fused.
//!
//! The tests run one after another (they share the machine's two cores with the
//! processes they start) and assert conditions, not durations.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::*;
use site_server::demo::{DemoOptions, agent_config, provision, server_config};
use site_server::{SqliteStore, Store};
use sitetrack_proto::Id;

/// One heavy test at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

fn options(robots: usize, dir: &Path) -> DemoOptions {
    let options = demo_options(robots, &dir.join("data"));
    provision(&options).unwrap();
    options
}

/// Starts the server child on `options` (alerts within `alert_m`) and returns it with its
/// API (a read token) and the options pointing at its Zenoh endpoint.
fn start_server(mut options: DemoOptions, dir: &Path, alert_m: f64) -> (std::process::Child, Api, DemoOptions) {
    let token = {
        let store = SqliteStore::open(&options.data_dir).unwrap();
        site_server::auth::create_token(&store, "faults", &["*".into()], &[site_server::auth::Scope::Read], 0).unwrap().0
    };
    let mut c = server_config(&options);
    c.alerts.distance_m = alert_m;
    let path = dir.join("server.toml");
    std::fs::write(&path, toml::to_string(&c).unwrap()).unwrap();
    let (child, http, zenoh) = serve_child(&path);
    options.zenoh_endpoint = zenoh;
    (child, Api { addr: http, token: Some(token) }, options)
}

fn robot<'a>(robots: &'a serde_json::Value, id: &str) -> Option<&'a serde_json::Value> {
    robots.as_array()?.iter().find(|r| r["robot_id"] == id)
}

fn counter(api: &Api, name: &str, robot: &str) -> u64 {
    let (_, _, m) = get(api, "/metrics");
    metric(&m, &format!("{name}{{robot=\"{robot}\"}}")).unwrap_or(0.0) as u64
}

fn rejected(api: &Api, reason: &str) -> u64 {
    let (_, _, m) = get(api, "/metrics");
    metric(&m, &format!("sitetrack_frames_rejected_total{{reason=\"{reason}\"}}")).unwrap_or(0.0) as u64
}

fn stored_seqs(options: &DemoOptions, robot: &str) -> Vec<(u64, u64)> {
    SqliteStore::open(&options.data_dir).unwrap().frame_seqs(&Id::parse(robot).unwrap()).unwrap()
}

/// A TCP proxy to `upstream` that can cut every connection and refuse new ones.
struct Proxy {
    addr: SocketAddr,
    cut: Arc<AtomicBool>,
    open: Arc<Mutex<Vec<TcpStream>>>,
}

impl Proxy {
    fn start(upstream: SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let cut = Arc::new(AtomicBool::new(false));
        let open = Arc::new(Mutex::new(Vec::new()));
        let (c, o) = (cut.clone(), open.clone());
        // Ends with the test process.
        std::thread::spawn(move || {
            for client in listener.incoming().flatten() {
                if c.load(Ordering::SeqCst) {
                    continue; // refused: dropped at once
                }
                let Ok(server) = TcpStream::connect(upstream) else { continue };
                let mut held = o.lock().unwrap();
                held.push(client.try_clone().unwrap());
                held.push(server.try_clone().unwrap());
                for (mut from, mut to) in [(client.try_clone().unwrap(), server.try_clone().unwrap()), (server, client)] {
                    std::thread::spawn(move || {
                        let mut buf = [0u8; 16 * 1024];
                        while let Ok(n) = from.read(&mut buf) {
                            if n == 0 || to.write_all(&buf[..n]).is_err() {
                                break;
                            }
                        }
                        let _ = to.shutdown(Shutdown::Both);
                        let _ = from.shutdown(Shutdown::Both);
                    });
                }
            }
        });
        Self { addr, cut, open }
    }

    /// Cuts every connection; new ones are refused until [`Self::restore`].
    fn cut(&self) {
        self.cut.store(true, Ordering::SeqCst);
        for s in self.open.lock().unwrap().drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
    }

    fn restore(&self) {
        self.cut.store(false, Ordering::SeqCst);
    }
}

#[test]
fn a_robot_cut_off_for_30_s_gets_its_cache_back_and_the_other_is_unaffected() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (mut server, api, options) = start_server(options(2, dir.path()), dir.path(), 2.0);
    let upstream: SocketAddr = options.zenoh_endpoint.strip_prefix("tls/").unwrap().parse().unwrap();
    let proxy = Proxy::start(upstream);
    let mut cut_off = agent_config(&options, 1);
    cut_off.zenoh.connect = vec![format!("tls/{}", proxy.addr)];
    cut_off.zenoh.cache_frames = 200;
    let agents = [spawn_agent(&cut_off, dir.path(), "robot-1"), spawn_agent(&agent_config(&options, 2), dir.path(), "robot-2")];
    let rt = runtime();
    let both = rt.block_on(wait_for(Duration::from_secs(60), || {
        (counter(&api, "sitetrack_frames_in_total", "robot-1") >= 30 && counter(&api, "sitetrack_frames_in_total", "robot-2") >= 30)
            .then_some(())
    }));
    assert!(both.is_some(), "both robots publish");

    let before = counter(&api, "sitetrack_frames_in_total", "robot-1");
    let robot_2_before = counter(&api, "sitetrack_frames_in_total", "robot-2");
    proxy.cut();
    std::thread::sleep(Duration::from_secs(30));
    let during = counter(&api, "sitetrack_frames_in_total", "robot-1");
    let robot_2_during = counter(&api, "sitetrack_frames_in_total", "robot-2");
    proxy.restore();
    // Back: the cache's frames recovered (the hole they fill was opened by the first frame
    // after the cut), then live frames again.
    let back = rt.block_on(wait_for(Duration::from_secs(60), || {
        let recovered = counter(&api, "sitetrack_frames_recovered_total", "robot-1");
        (recovered >= 150 && counter(&api, "sitetrack_frames_in_total", "robot-1") >= during + recovered + 30).then_some(recovered)
    }));
    assert!(back.is_some(), "robot-1 came back with its cache: recovered {}", counter(&api, "sitetrack_frames_recovered_total", "robot-1"));
    let [a1, a2] = agents;
    let (published_1, published_2) = (stop_agent(a1), stop_agent(a2));

    // Every seq stored once or counted as a gap, once the holes' grace has passed.
    let settled = rt.block_on(wait_for(Duration::from_secs(30), || {
        let gaps = counter(&api, "sitetrack_seq_gap_frames_total", "robot-1");
        (stored_seqs(&options, "robot-1").len() as u64 + gaps == published_1).then_some(gaps)
    }));
    let stored_1 = stored_seqs(&options, "robot-1").len() as u64;
    let gaps = settled.unwrap_or_else(|| panic!("robot-1: published {published_1}, stored {stored_1}"));
    let recovered = counter(&api, "sitetrack_frames_recovered_total", "robot-1");
    eprintln!(
        "robot-1: published {published_1}, stored {stored_1} (in before the cut {before}, during {}), recovered {recovered}, gap frames {gaps}",
        during - before
    );
    assert!(during - before <= 5, "nothing but what was in flight arrived while cut off");
    assert!(
        (150..=200).contains(&recovered),
        "the cache's 200 frames come back, less the live ones it took in before the recovery query: {recovered}"
    );
    assert!(gaps >= 80, "30 s at 10 Hz is 300 frames: the rest are gaps: {gaps}");
    let mut unique = stored_seqs(&options, "robot-1");
    unique.dedup();
    assert_eq!(unique.len() as u64, stored_1, "each stored once");

    // The other robot: everything stored, no gap, fused live throughout the cut.
    assert!(robot_2_during >= robot_2_before + 250, "robot-2 kept coming in: {robot_2_before} -> {robot_2_during}");
    let robot_2 =
        rt.block_on(wait_for(Duration::from_secs(10), || (stored_seqs(&options, "robot-2").len() as u64 == published_2).then_some(())));
    assert!(robot_2.is_some(), "robot-2: published {published_2}, stored {}", stored_seqs(&options, "robot-2").len());
    assert_eq!(counter(&api, "sitetrack_seq_gap_frames_total", "robot-2"), 0);
    assert_eq!(counter(&api, "sitetrack_frames_late_total", "robot-2"), 0, "robot-2's frames all fused live");
    server.kill().unwrap();
    server.wait().unwrap();
}

#[test]
fn robots_3_s_ahead_and_3_s_behind_do_not_blank_the_on_time_robot() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // Any worker within 6 m of a robot raises an alert in this scene.
    let (mut server, api, options) = start_server(options(3, dir.path()), dir.path(), 6.0);
    let mut ahead = agent_config(&options, 2);
    ahead.agent.clock_offset_ms = 3_000;
    let mut behind = agent_config(&options, 3);
    behind.agent.clock_offset_ms = -3_000;
    let agents = [
        spawn_agent(&agent_config(&options, 1), dir.path(), "robot-1"),
        spawn_agent(&ahead, dir.path(), "robot-2"),
        spawn_agent(&behind, dir.path(), "robot-3"),
    ];
    let rt = runtime();
    // The robot behind is corrected once its lag has lasted half the clock window (5 s).
    let corrected = rt.block_on(wait_for(Duration::from_secs(60), || {
        let robots = get_json(&api, "/api/v1/robots");
        let c = |id: &str| robot(&robots, id).is_some_and(|r| r["clock_corrected"] == true);
        (c("robot-2") && c("robot-3")).then_some(robots)
    }));
    let robots = corrected.expect("both skewed robots are moved into server time");
    let offset = |id: &str| robot(&robots, id).and_then(|r| r["clock_offset_ms"].as_f64()).unwrap();
    eprintln!("clock offsets ms: robot-1 {:.0}, robot-2 {:.0}, robot-3 {:.0}", offset("robot-1"), offset("robot-2"), offset("robot-3"));
    assert!((offset("robot-2") + 3_000.0).abs() < 500.0, "robot-2 is 3 s ahead: {}", offset("robot-2"));
    assert!((offset("robot-3") - 3_000.0).abs() < 500.0, "robot-3 is 3 s behind: {}", offset("robot-3"));
    assert!(offset("robot-1").abs() < 500.0 && robot(&robots, "robot-1").unwrap()["clock_corrected"] == false);

    // From now on: every robot's frames fused live, the site's tracks in server time (never
    // 3 s ahead), robot-1's tracks live, and an alert for robot-1 raised.
    let late_before: Vec<u64> = (1..=3).map(|k| counter(&api, "sitetrack_frames_late_total", &format!("robot-{k}"))).collect();
    let mut by_robot_1 = 0;
    let mut samples = 0;
    let mut alert_for_1 = false;
    for _ in 0..40 {
        std::thread::sleep(Duration::from_millis(500));
        let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
        let live = get_json(&api, "/api/v1/tracks/live");
        let tracks = live["tracks"].as_array().unwrap().clone();
        for t in &tracks {
            let stamp = t["stamp_ns"].as_i64().unwrap();
            assert!(stamp <= now + 500_000_000, "a site track stamped {} ms ahead of the server", (stamp - now) / 1_000_000);
        }
        samples += 1;
        by_robot_1 += usize::from(tracks.iter().any(|t| t["robots"].as_array().is_some_and(|r| r.iter().any(|x| x == "robot-1"))));
        let alerts = get_json(&api, "/api/v1/alerts?active=true");
        alert_for_1 |= alerts.as_array().unwrap().iter().any(|a| a["robot_id"] == "robot-1");
    }
    let late_after: Vec<u64> = (1..=3).map(|k| counter(&api, "sitetrack_frames_late_total", &format!("robot-{k}"))).collect();
    eprintln!("robot-1 in the live tracks in {by_robot_1} of {samples} samples; late frames {late_before:?} -> {late_after:?}");
    assert_eq!(late_before, late_after, "no robot's frame left unfused");
    assert!(by_robot_1 >= samples * 3 / 4, "robot-1's tracks live: {by_robot_1} of {samples}");
    assert!(alert_for_1, "robot-1's alerts go on");
    assert_eq!(rejected(&api, "bad_stamp"), 0);
    for a in agents {
        stop_agent(a);
    }
    server.kill().unwrap();
    server.wait().unwrap();
}

/// A ROS 2 bag of the simulated scene, written by Python's rosbags (tests/ros/write_bag.py;
/// `pip install -r tests/requirements.txt`).
fn write_bag(dir: &Path) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let scene = dir.join("scene");
    let out = std::process::Command::new(robot_agent_bin())
        .args(["sim", "--duration-secs", "40", "--seed", "5", "--export-scene"])
        .arg(&scene)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bag = dir.join("bag");
    let out = std::process::Command::new("python3").arg(root.join("tests/ros/write_bag.py")).arg(&scene).arg(&bag).output().unwrap();
    assert!(out.status.success(), "write_bag.py (pip install -r tests/requirements.txt): {}", String::from_utf8_lossy(&out.stderr));
    bag
}

#[test]
fn a_duplicate_publisher_and_a_replay_beside_a_live_robot_leave_it_owner_and_fused() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(dir.path());
    let (mut server, api, options) = start_server(options(1, dir.path()), dir.path(), 2.0);
    let config = agent_config(&options, 1);
    let live = spawn_agent(&config, dir.path(), "live");
    let rt = runtime();
    let started = rt.block_on(wait_for(Duration::from_secs(30), || (stored_seqs(&options, "robot-1").len() >= 20).then_some(())));
    assert!(started.is_some(), "the live robot is stored");
    let live_run = stored_seqs(&options, "robot-1")[0].0;

    // The same identity twice more: a second `run` and a `replay --publish` of a bag.
    let duplicate = spawn_agent(&config, dir.path(), "duplicate");
    let replay = std::process::Command::new(robot_agent_bin())
        .args(["replay", "--publish", "--realtime", "--bag"])
        .arg(&bag)
        .arg("--config")
        .arg(dir.path().join("live.toml"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let state = |api: &Api| robot(&get_json(api, "/api/v1/robots"), "robot-1").map(|r| r["state"].as_str().unwrap_or("").to_string());
    let conflict = rt.block_on(wait_for(Duration::from_secs(30), || {
        (state(&api).as_deref() == Some("conflict") && rejected(&api, "run_conflict") >= 50).then_some(())
    }));
    assert!(conflict.is_some(), "robot-1 in conflict, the newer runs refused: {:?}, {}", state(&api), rejected(&api, "run_conflict"));

    // Meanwhile the live run is stored and fused: its tracks are live site tracks.
    let late_before = counter(&api, "sitetrack_frames_late_total", "robot-1");
    let at_conflict = stored_seqs(&options, "robot-1").len();
    let fused = rt.block_on(wait_for(Duration::from_secs(40), || {
        let live = get_json(&api, "/api/v1/tracks/live");
        let by_1 = live["tracks"].as_array()?.iter().any(|t| t["robots"].as_array().is_some_and(|r| r.iter().any(|x| x == "robot-1")));
        (by_1 && stored_seqs(&options, "robot-1").len() >= at_conflict + 50).then_some(())
    }));
    assert!(fused.is_some(), "robot-1's live run keeps being fused while the others publish");
    assert_eq!(counter(&api, "sitetrack_frames_late_total", "robot-1"), late_before, "none of its frames left unfused");
    let runs: std::collections::BTreeSet<u64> = stored_seqs(&options, "robot-1").iter().map(|(r, _)| *r).collect();
    assert_eq!(runs.into_iter().collect::<Vec<_>>(), vec![live_run], "only the live run is stored");

    for mut p in [duplicate, replay] {
        p.kill().unwrap();
        p.wait().unwrap();
    }
    let online = rt.block_on(wait_for(Duration::from_secs(30), || (state(&api).as_deref() == Some("online")).then_some(())));
    assert!(online.is_some(), "the conflict ends with the others: {:?}", state(&api));
    stop_agent(live);
    server.kill().unwrap();
    server.wait().unwrap();
}
