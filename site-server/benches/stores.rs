//! `cargo bench -p site-server --bench stores`: SQLite against PostgreSQL, in one run, with
//! the same history written the way the server's writer writes it (batches of
//! `[store] batch_rows` rows: each 100 ms of site time, 20 robots' frames with 3
//! observations each and 6 site-track updates). Prints per store
//! 1. stored rows per second while the history grows to `STORE_BENCH_ROWS` rows (default
//!    10 million);
//! 2. the p50 and p99 latency of a 10-minute history query (its first page of 1000, as
//!    `GET /api/v1/tracks` asks) at 200 random places in the finished history, and of the
//!    same window counted whole (`history_count`, as the CSV export does first).
//!
//! PostgreSQL is Debian's, started by the bench (`TempPostgres::start_durable`: fsync on,
//! commits not waiting for the flush, as SQLite's `synchronous = NORMAL`). Not in CI: it
//! takes minutes.

// A benchmark's setup failing is a bug to see at once.
#![allow(clippy::unwrap_used)]

use std::time::Instant;

use nalgebra::{Matrix2, Vector2};
use site_server::{FrameRecord, HistoryQuery, ObservationRecord, Record, SiteTrack, SqliteStore, Store};
use sitetrack_proto::{Id, Label, MotionState};

const ROBOTS: usize = 20;
const STEP_NS: i64 = 100_000_000;
const ROWS_PER_STEP: usize = ROBOTS * 4 + 6;
const WINDOW_NS: i64 = 600_000_000_000;

/// Step `k`'s records (the start of history is 2026-01-05, a Monday).
fn step(k: usize, robots: &[Id]) -> Vec<Record> {
    let stamp_ns = 1_767_571_200_000_000_000 + k as i64 * STEP_NS;
    let mut out: Vec<Record> = robots
        .iter()
        .map(|r| {
            Record::Frame(FrameRecord {
                robot_id: r.clone(),
                run_id: 1,
                seq: k as u64,
                stamp_ns,
                robot_stamp_ns: stamp_ns,
                received_ns: stamp_ns + 2_000_000,
                pose_site: [k as f64 * 0.01, 2.0, 0.3],
                late: false,
                observations: (0..3)
                    .map(|t| ObservationRecord {
                        track_id: t,
                        site_track_id: Some(t + 1),
                        label: Label::Person,
                        confidence: 0.8,
                        position: [t as f64, 1.0],
                        velocity: [0.3, 0.0],
                        half_width: 0.3,
                        state: MotionState::Moving,
                        covariance: [0.05, 0.0, 0.05],
                        lidar: true,
                        camera: true,
                    })
                    .collect(),
                backfill: Vec::new(),
            })
        })
        .collect();
    out.push(Record::SiteTracks(
        (0..6u64)
            .map(|t| SiteTrack {
                id: t + 1,
                stamp_ns,
                first_seen_ns: 0,
                position: Vector2::new(t as f64 * 3.0 + (k % 100) as f64 * 0.05, 4.0),
                velocity: Vector2::new(0.5, 0.0),
                covariance: Matrix2::new(0.04, 0.0, 0.0, 0.04),
                label: Label::Person,
                confidence: 0.9,
                state: MotionState::Moving,
                half_width: 0.3,
                robots: robots[..2].to_vec(),
            })
            .collect(),
    ));
    out
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn bench(name: &str, store: &dyn Store, total_rows: usize) {
    let robots: Vec<Id> = (1..=ROBOTS).map(|k| Id::parse(&format!("robot-{k}")).unwrap()).collect();
    let steps = total_rows / ROWS_PER_STEP;
    let per_batch = (site_server::StoreConfig::default().batch_rows / ROWS_PER_STEP).max(1);
    let started = Instant::now();
    let mut rows = 0u64;
    let mut k = 0;
    while k < steps {
        let batch: Vec<Record> = (k..(k + per_batch).min(steps)).flat_map(|k| step(k, &robots)).collect();
        rows += store.append(&batch).unwrap();
        k += per_batch;
    }
    let secs = started.elapsed().as_secs_f64();
    println!("{name}: {rows} rows stored in {secs:.1} s: {:.0} rows/s", rows as f64 / secs);
    let span_ns = steps as i64 * STEP_NS;
    let first = 1_767_571_200_000_000_000;
    // Deterministic places: a fixed linear congruential sequence.
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let (mut page, mut count) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let from_ns = first + ((x >> 11) as i64).rem_euclid((span_ns - WINDOW_NS).max(1));
        let q = HistoryQuery { from_ns, to_ns: from_ns + WINDOW_NS, robot: None, label: None, limit: 1000, after: None };
        let t = Instant::now();
        let got = store.history(&q).unwrap();
        page.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(!got.is_empty(), "a window inside the history has rows");
        let t = Instant::now();
        let n = store.history_count(&q, 5_000_000).unwrap();
        count.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(n > 0);
    }
    println!(
        "{name}: 10-minute history query, first page of 1000: p50 {:.2} ms, p99 {:.2} ms; the window counted whole: p50 {:.2} ms, p99 {:.2} ms",
        percentile(&mut page, 0.5),
        percentile(&mut page, 0.99),
        percentile(&mut count, 0.5),
        percentile(&mut count, 0.99)
    );
    println!("{name}: {:.0} MB on disk", store.used_bytes().unwrap() as f64 / 1e6);
}

fn main() {
    // `cargo bench` passes --bench; nothing else is taken.
    let total_rows: usize = std::env::var("STORE_BENCH_ROWS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000_000);
    println!("{total_rows} rows of history, {ROBOTS} robots, batches of {} rows", site_server::StoreConfig::default().batch_rows);
    let dir = tempfile::tempdir().unwrap();
    let config = site_server::StoreConfig::default();
    let sqlite = SqliteStore::open_tuned(dir.path(), &config.sqlite_tuning()).unwrap();
    bench("sqlite", &sqlite, total_rows);
    drop(sqlite);
    let pg = site_server::testing::TempPostgres::start_durable().unwrap();
    let options = site_server::PgOptions::parse(&pg.url(), None, config.postgres_pool).unwrap();
    let store = site_server::PgStore::open(options, "bench").unwrap();
    bench("postgres", &store, total_rows);
}
