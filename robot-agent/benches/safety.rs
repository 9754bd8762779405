//! Scan to `SafetyState` received: how long after a scan is handed to the agent an
//! on-board subscriber has its safety state, through the real runner, pipeline and Zenoh
//! publisher on loopback (the subscriber is another Zenoh session, as a controller
//! process on the robot would be). Scans of the simulated corridor at 10 Hz, paced in
//! real time; per scale the median, p99 and maximum, and the pipeline's own share.
//!
//! Target (reported, not asserted): median and p99 <= 5 ms on one core. Run pinned:
//!
//! ```sh
//! cargo bench -p robot-agent --bench safety --no-run
//! taskset -c 0 cargo bench -p robot-agent --bench safety
//! ```
//!
//! `SAFETY_BENCH_SECS` sets the simulated seconds per scale (default 30).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use robot_agent::{Identity, Publisher, Runner, ZenohConfig};
use sitetrack_common::WallClock;
use sitetrack_perception::{GridConfig, Pipeline, PipelineConfig};
use sitetrack_proto as wire;
use sitetrack_sim::{LidarConfig, SimConfig, Simulator};

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

async fn scale(name: &str, config: PipelineConfig, lidar: LidarConfig, seconds: f64) {
    // The on-board subscriber, listening on a port of its own.
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("listen/endpoints", "[\"tcp/127.0.0.1:0\"]").expect("listen");
    c.insert_json5("connect/endpoints", "[]").expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false").expect("scouting");
    let listener = zenoh::open(c).await.expect("listener session");
    let endpoint = listener.info().locators().await.first().map(ToString::to_string).expect("a bound endpoint");
    let identity =
        Identity { site: wire::Id::parse("bench").expect("id"), robot: wire::Id::parse("r1").expect("id"), map_frame_id: "map".into() };
    let received: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
    let sink = received.clone();
    let _sub = listener
        .declare_subscriber(wire::keys::safety(&identity.site, &identity.robot))
        .callback(move |s| {
            let at = Instant::now();
            if let Ok(state) = wire::SafetyState::decode(&s.payload().to_bytes()) {
                sink.lock().unwrap_or_else(|p| p.into_inner()).push((state.seq, at));
            }
        })
        .await
        .expect("subscriber");

    let zenoh = ZenohConfig { connect: vec![endpoint], ..ZenohConfig::default() };
    let publisher = Publisher::open(&zenoh, &identity, 1).await.expect("publisher");
    let frames: Vec<_> =
        Simulator::new(SimConfig { duration_secs: seconds, seed: 7, lidar, ..SimConfig::default() }, &config.camera).collect();
    let mut runner = Runner::new(Pipeline::new(config).expect("config"), publisher, WallClock, identity, 1, Duration::from_secs(1));
    // Let the route to the subscriber settle before timing.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut handed = Vec::with_capacity(frames.len());
    let mut pipeline_ms = Vec::with_capacity(frames.len());
    let mut next = Instant::now();
    for f in &frames {
        next += Duration::from_millis(100);
        let t0 = Instant::now();
        let out = runner.handle(&f.frame()).await;
        let done = t0.elapsed().as_secs_f64() * 1e3;
        if out.is_some() {
            handed.push(t0);
            pipeline_ms.push(done);
        }
        tokio::time::sleep_until(next.into()).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let got = received.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let mut latencies: Vec<f64> = got
        .iter()
        .filter_map(|&(seq, at)| handed.get(usize::try_from(seq).ok()?).map(|t0| at.duration_since(*t0).as_secs_f64() * 1e3))
        .collect();
    latencies.sort_by(f64::total_cmp);
    pipeline_ms.sort_by(f64::total_cmp);
    println!(
        "safety_latency/{name}: {} of {} states received; scan -> SafetyState received: median {:.3} ms, p99 {:.3} ms, max {:.3} ms; \
         runner.handle (pipeline + both puts): median {:.3} ms, p99 {:.3} ms",
        latencies.len(),
        handed.len(),
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        latencies.last().copied().unwrap_or(f64::NAN),
        percentile(&pipeline_ms, 0.5),
        percentile(&pipeline_ms, 0.99),
    );
    let _ = runner.finish().await;
    let _ = listener.close().await;
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument picks one scale.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let seconds: f64 = std::env::var("SAFETY_BENCH_SECS").ok().and_then(|s| s.parse().ok()).unwrap_or(30.0);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().expect("runtime");
    rt.block_on(async {
        if filter.as_deref().is_none_or(|f| "paper".contains(f)) {
            scale("paper_35x35_1600pts", PipelineConfig::default(), LidarConfig::default(), seconds).await;
        }
        if filter.as_deref().is_none_or(|f| "large".contains(f)) {
            let large = PipelineConfig {
                grid: GridConfig {
                    origin_x_m: -10.0,
                    origin_y_m: -10.0,
                    cells_x: 300,
                    cells_y: 300,
                    resolution_m: 0.1,
                    ..GridConfig::default()
                },
                ..PipelineConfig::default()
            };
            let lidar = LidarConfig {
                beams: 128,
                samples_per_beam: 1024,
                min_elevation_deg: -22.5,
                max_elevation_deg: 22.5,
                ..LidarConfig::default()
            };
            scale("large_300x300_128x1024", large, lidar, seconds / 3.0).await;
        }
    });
}
