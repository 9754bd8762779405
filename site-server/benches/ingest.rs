//! `cargo bench -p site-server --bench ingest`: prints
//! 1. stored track updates per second through ingest (decode, site frame, fusion) and
//!    SQLite (batched transactions), with N simulated robots' real TrackFrames: on one
//!    thread (the two costs summed), and with the writer on a thread of its own behind a
//!    bounded queue, as the server runs them;
//! 2. publish -> live-stream latency (p50, p99) with 20 robots publishing at 10 Hz
//!    through Zenoh on loopback to a running server, measured by an SSE client: over
//!    mutual TLS with the ACL (as deployed) and over plain TCP, in the same run.
//!
//! Figures are medians of repeated runs where it matters; the machine is shared.

// A benchmark's setup failing is a bug to see at once.
#![allow(clippy::unwrap_used)]

use std::io::Write as _;
use std::sync::Arc;
use std::time::{Duration, Instant};

use robot_agent::{Identity, Publisher, Sink, SourceConfig, to_wire};
use site_server::Metrics;
use site_server::demo::{DemoOptions, agent_config, server_config};
use site_server::{Accepted, Ingest};
use site_server::{Record, ResumeState, SqliteStore, Store};
use site_server::{Server, ServerConfig};
use sitetrack_perception::{Frame, Label, MotionState, Pipeline, TrackReport};
use sitetrack_proto::Id;
use sitetrack_sim::{SimConfig, Simulator};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};

/// Each robot's frames from the simulator and its pipeline, encoded as on the wire.
fn simulated_frames(robots: usize, frames: usize, start_ns: i64) -> Vec<Vec<(String, Vec<u8>, i64)>> {
    let options = DemoOptions { robots, ..DemoOptions::default() };
    (1..=robots)
        .map(|k| {
            let config = agent_config(&options, k);
            let identity = config.identity().unwrap();
            let SourceConfig::Sim { sim, .. } = &config.source else { panic!("demo robots are simulated") };
            let mut pipeline = Pipeline::new(config.pipeline.clone()).unwrap();
            let key = sitetrack_proto::keys::tracks(&identity.site, &identity.robot);
            let offset = start_ns - sim.start_stamp_ns;
            Simulator::new(SimConfig::clone(sim), &config.pipeline.camera)
                .take(frames)
                .enumerate()
                .filter_map(|(seq, f)| {
                    let stamp_ns = f.stamp_ns + offset;
                    let out = pipeline.process(&Frame { stamp_ns, ..f.frame() }).ok()?;
                    let bytes = to_wire(&identity, start_ns as u64, seq as u64, stamp_ns, &f.map_from_lidar, &out.tracks).encode();
                    Some((key.clone(), bytes, stamp_ns))
                })
                .collect()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    v[v.len() / 2]
}

/// One pass of all frames, interleaved by stamp as they would arrive; returns (robot-track
/// rows, site-track rows, seconds in all, seconds in the store's appends).
fn store_pass(robots: usize, per_robot: &[Vec<(String, Vec<u8>, i64)>]) -> (u64, u64, f64, f64) {
    let (_dir, config, store, mut ingest) = fresh(robots);
    let mut batch: Vec<Record> = Vec::new();
    let mut rows = 0;
    let mut in_store = 0.0;
    let started = Instant::now();
    let (observations, site_updates) = ingest_all(&mut ingest, per_robot, |frame, site| {
        rows += frame.rows() + site.rows();
        batch.push(frame);
        batch.push(site);
        if rows >= config.store.batch_rows {
            let t = Instant::now();
            store.append(&batch).unwrap();
            in_store += t.elapsed().as_secs_f64();
            batch.clear();
            rows = 0;
        }
    });
    let t = Instant::now();
    store.append(&batch).unwrap();
    in_store += t.elapsed().as_secs_f64();
    (observations, site_updates, started.elapsed().as_secs_f64(), in_store)
}

/// A server's store (in a temporary directory) and ingest for `robots` demo robots.
fn fresh(robots: usize) -> (tempfile::TempDir, ServerConfig, SqliteStore, Ingest) {
    let dir = tempfile::tempdir().unwrap();
    let options = DemoOptions { robots, data_dir: dir.path().to_path_buf(), ..DemoOptions::default() };
    let config = server_config(&options);
    let store = SqliteStore::open_tuned(&config.data_dir, &config.store.sqlite_tuning()).unwrap();
    let ingest = Ingest::new(&config.ingest_setup().unwrap(), &ResumeState::default(), Arc::new(Metrics::default()));
    (dir, config, store, ingest)
}

/// Every frame through `ingest`, interleaved by stamp as they would arrive; each live
/// one's records to `sink`. Returns (robot-track rows, site-track rows).
fn ingest_all(ingest: &mut Ingest, per_robot: &[Vec<(String, Vec<u8>, i64)>], mut sink: impl FnMut(Record, Record)) -> (u64, u64) {
    let frames = per_robot.iter().map(Vec::len).max().unwrap_or(0);
    let (mut observations, mut site_updates) = (0u64, 0u64);
    for i in 0..frames {
        for robot in per_robot {
            let Some((key, bytes, stamp)) = robot.get(i) else { continue };
            if let Ok(Accepted::Live { record, fusion }) = ingest.frame(key, bytes, stamp + 10_000_000) {
                observations += record.observations.len() as u64;
                site_updates += fusion.updated.len() as u64;
                sink(Record::Frame(record), Record::SiteTracks(fusion.updated));
            }
        }
    }
    (observations, site_updates)
}

/// One pass as the server runs it: ingest on this thread, the store on a writer thread
/// fed through a bounded queue that commits whatever is queued (up to `batch_rows`) at a
/// time. Returns (robot-track rows, site-track rows, seconds until the last commit).
fn pipelined_pass(robots: usize, per_robot: &[Vec<(String, Vec<u8>, i64)>]) -> (u64, u64, f64) {
    let (_dir, config, store, mut ingest) = fresh(robots);
    let batch_rows = config.store.batch_rows;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Record>(config.store.queue_batches);
    let started = Instant::now();
    let writer = std::thread::spawn(move || {
        let mut batch = Vec::new();
        while let Ok(r) = rx.recv() {
            // As the server's writer: whatever is queued, up to batch_rows.
            let mut rows = r.rows();
            batch.push(r);
            while rows < batch_rows {
                let Ok(r) = rx.try_recv() else { break };
                rows += r.rows();
                batch.push(r);
            }
            store.append(&batch).unwrap();
            batch.clear();
        }
        // Handed back, so closing it (SQLite's checkpoint of the log on close) falls
        // outside the measurement, as in `store_pass`.
        store
    });
    let (observations, site_updates) = ingest_all(&mut ingest, per_robot, |frame, site| {
        tx.send(frame).unwrap();
        tx.send(site).unwrap();
    });
    drop(tx);
    let store = writer.join().unwrap();
    let secs = started.elapsed().as_secs_f64();
    drop(store);
    (observations, site_updates, secs)
}

fn throughput() {
    println!("stored track updates per second (ingest + SQLite on one thread; robot tracks + fused site tracks):");
    let start_ns = 1_800_000_000_000_000_000;
    // SITETRACK_THROUGHPUT_ONLY=N: only N robots' throughput (to profile it).
    let only = std::env::var("SITETRACK_THROUGHPUT_ONLY").ok().and_then(|v| v.parse::<usize>().ok());
    for robots in only.map_or(vec![1usize, 5, 20], |n| vec![n]) {
        let frames = 600; // 60 s at 10 Hz per robot
        let per_robot = simulated_frames(robots, frames, start_ns);
        let (mut rates, mut shares) = (Vec::new(), Vec::new());
        let mut last = (0, 0);
        for _ in 0..5 {
            let (obs, site, secs, in_store) = store_pass(robots, &per_robot);
            rates.push((obs + site) as f64 / secs);
            shares.push(in_store / secs);
            last = (obs, site);
        }
        let piped: Vec<f64> = (0..5)
            .map(|_| {
                let (obs, site, secs) = pipelined_pass(robots, &per_robot);
                (obs + site) as f64 / secs
            })
            .collect();
        let frames_total: usize = per_robot.iter().map(Vec::len).sum();
        println!(
            "  {robots:>2} robots: {:>9.0} track updates/s on one thread (median of 5; {:.0} % of the time in SQLite), {:>9.0}/s with the writer on its own thread as in the server; {} frames, {} robot-track rows + {} site-track rows per pass",
            median(rates),
            median(shares) * 100.0,
            median(piped),
            frames_total,
            last.0,
            last.1
        );
        let _ = std::io::stdout().flush();
    }
}

fn synthetic_tracks(k: usize, t: f64) -> Vec<TrackReport> {
    (0..3)
        .map(|j| TrackReport {
            id: j as u64 + 1,
            label: Label::Person,
            confidence: 0.9,
            x: 2.0 + j as f64 * 2.5 + 0.5 * (t + k as f64).sin(),
            y: 5.0 + 0.3 * (t * 0.7).cos(),
            vx: 0.5,
            vy: 0.0,
            half_width: 0.25,
            state: MotionState::Moving,
            life: 10,
            covariance: [0.02, 0.0, 0.0, 0.02],
            lidar: true,
            camera: true,
        })
        .collect()
}

/// `tls`: mutual TLS and the default-deny ACL, as the demo and production run; else
/// plain TCP on loopback without either.
async fn latency(tls: bool, robots: usize, seconds: u64) {
    let dir = tempfile::tempdir().unwrap();
    let mut options = DemoOptions {
        robots,
        http_listen: "127.0.0.1:0".into(),
        zenoh_endpoint: if tls { "tls/127.0.0.1:0" } else { "tcp/127.0.0.1:0" }.into(),
        data_dir: dir.path().to_path_buf(),
        ..DemoOptions::default()
    };
    site_server::demo::provision(&options).unwrap();
    let mut config: ServerConfig = server_config(&options);
    if !tls {
        config.zenoh.tls = None;
    }
    let server = Server::start(config).await.unwrap();
    let addr = server.http_addr();
    options.zenoh_endpoint = server.zenoh_endpoints().await.into_iter().next().expect("a zenoh listener");
    let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
    let scopes = [site_server::auth::Scope::Read];
    let (token, _) = site_server::auth::create_token(server.store().as_ref(), "bench", &["demo".into()], &scopes, now).unwrap();

    // SSE client.
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    // SITETRACK_STREAM_TRACKS=all: every event carries every live track (as the dashboard
    // takes them); the default, changes, only what changed (as a client of many robots).
    let mode = std::env::var("SITETRACK_STREAM_TRACKS").unwrap_or_else(|_| "changes".into());
    let head = format!("GET /api/v1/stream?tracks={mode} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\n\r\n");
    stream.write_all(head.as_bytes()).await.unwrap();
    let reader = tokio::spawn(async move {
        let mut lines = BufReader::new(stream).lines();
        let mut latencies_ms = Vec::new();
        let mut event = String::new();
        let deadline = Instant::now() + Duration::from_secs(seconds + 15);
        while Instant::now() < deadline {
            let Ok(Ok(Some(line))) = tokio::time::timeout(Duration::from_secs(3), lines.next_line()).await else { break };
            // Chunked transfer encoding: size lines are not SSE fields.
            if let Some(e) = line.strip_prefix("event: ") {
                event = e.to_string();
            } else if let Some(data) = line.strip_prefix("data: ")
                && event == "tracks"
            {
                let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
                // The event's own stamp comes before its tracks: read just that, so the
                // client (in this process) does not parse every track of every event.
                let stamp = data.split_once("\"stamp_ns\":").and_then(|(_, rest)| {
                    let end = rest.find(|c: char| !c.is_ascii_digit() && c != '-').unwrap_or(rest.len());
                    rest[..end].parse::<i64>().ok()
                });
                if let Some(stamp) = stamp {
                    latencies_ms.push((now - stamp) as f64 / 1e6);
                }
            }
        }
        latencies_ms
    });

    // Robots: the real advanced publishers, one Zenoh session each, 10 Hz.
    let mut publishers = Vec::new();
    for k in 1..=robots {
        let mut a = agent_config(&options, k);
        if !tls {
            a.zenoh.tls = None;
        }
        let identity =
            Identity { site: Id::parse("demo").unwrap(), robot: Id::parse(&a.agent.robot_id).unwrap(), map_frame_id: "map".into() };
        publishers.push((Publisher::open(&a.zenoh, &identity, 1).await.unwrap(), identity));
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut tasks = Vec::new();
    for (k, (mut p, identity)) in publishers.into_iter().enumerate() {
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            tokio::time::sleep(Duration::from_millis(5 * k as u64)).await;
            let pose = nalgebra::Isometry3::identity();
            for i in 0..seconds * 10 {
                tick.tick().await;
                let tracks = synthetic_tracks(k, i as f64 * 0.1);
                let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
                let _ = p.send_frame(&to_wire(&identity, 1, i, now, &pose, &tracks)).await;
            }
            p.close().await.ok();
        }));
    }
    // Resident memory of this process (server and publishers) each minute.
    let rss = tokio::spawn(async move {
        let mut samples = Vec::new();
        for minute in 1..=seconds / 60 {
            tokio::time::sleep(Duration::from_secs(60)).await;
            samples.push((minute, rss_mb()));
        }
        samples
    });
    for t in tasks {
        t.await.unwrap();
    }
    let rss = if seconds >= 60 { rss.await.unwrap_or_default() } else { Vec::new() };
    let mut latencies = reader.await.unwrap();
    let queue_full = server.metrics().rejected(site_server::Rejection::QueueFull);
    let rendered = server.metrics().render();
    let lagged = rendered.lines().find_map(|l| l.strip_prefix("sitetrack_stream_lagged_total ")).unwrap_or("?").to_string();
    let frames_in: f64 = (1..=robots).map(|k| server.metrics().robot_counters(&format!("robot-{k}")).frames_in as f64).sum();
    server.shutdown().await.unwrap();
    latencies.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let transport = if tls { "mutual TLS + ACL" } else { "plain TCP" };
    if latencies.is_empty() {
        println!("publish -> live stream over {transport}: no events received");
        return;
    }
    let pct = |p: f64| latencies[((latencies.len() - 1) as f64 * p).round() as usize];
    println!(
        "publish -> live stream over {transport:<16} ({robots} robots x 10 Hz, {} s, {} events of {} frames ingested): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        seconds,
        latencies.len(),
        frames_in,
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    println!(
        "  stream tracks={mode}, client fell behind (fresh snapshot) {lagged} times; queue-full drops {queue_full}; process RSS by minute (MB): {rss:?}, at the end {:.0}",
        rss_mb()
    );
}

/// This process's resident set, MB.
fn rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(0.0)
        / 1024.0
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing: run tiny then.
    if !std::env::args().any(|a| a == "--bench") {
        println!("run with `cargo bench -p site-server --bench ingest`");
        return;
    }
    // SITETRACK_LOAD_ROBOTS / SITETRACK_LOAD_SECONDS: a load run instead (mutual TLS only),
    // e.g. 100 robots for 600 s.
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    if let Some(robots) = env("SITETRACK_LOAD_ROBOTS") {
        let seconds = env("SITETRACK_LOAD_SECONDS").unwrap_or(600);
        runtime.block_on(latency(true, robots as usize, seconds));
        return;
    }
    throughput();
    if std::env::var_os("SITETRACK_THROUGHPUT_ONLY").is_some() {
        return;
    }
    runtime.block_on(latency(true, 20, 20));
    runtime.block_on(latency(false, 20, 20));
}
