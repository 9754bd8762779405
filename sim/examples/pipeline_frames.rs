//! Runs the pipeline benchmark's paper-scale frames (a 35 x 35 grid of 0.3 m, the
//! simulator's 16 x 100 scan, the defaults otherwise) and prints the time a frame and a
//! digest of every output: a change meant to make the pipeline faster, not different,
//! keeps the digest. Under callgrind it counts the instructions a frame, which, unlike
//! times on a shared machine, are the same on every run:
//!
//! ```text
//! cargo build --release -p sitetrack-sim --example pipeline_frames
//! target/release/examples/pipeline_frames 3000
//! valgrind --tool=callgrind --toggle-collect='*Pipeline*process*' target/release/examples/pipeline_frames 1000
//! ```
//!
//! The digest hashes each frame's output as printed by `Debug` (every float to its last
//! bit) with the standard library's `DefaultHasher`: compare digests of builds made with
//! the same toolchain.

use std::hash::{DefaultHasher, Hash, Hasher};
use std::process::ExitCode;
use std::time::Instant;

use sitetrack_perception::{Frame, GridConfig, Pipeline, PipelineConfig};
use sitetrack_sim::{LidarConfig, SimConfig, Simulator};

fn main() -> ExitCode {
    let frames_to_run: usize = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 1000,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("usage: pipeline_frames [FRAMES > 0]");
            return ExitCode::FAILURE;
        }
    };
    // The benchmark's frames: seed 7, 20 s of the default scene.
    let config = PipelineConfig {
        grid: GridConfig { cells_x: 35, cells_y: 35, resolution_m: 0.3, ..GridConfig::default() },
        ..PipelineConfig::default()
    };
    let sim = SimConfig { duration_secs: 20.0, seed: 7, lidar: LidarConfig::default(), ..SimConfig::default() };
    let frames: Vec<_> = Simulator::new(sim, &config.camera).collect();
    if frames.is_empty() {
        eprintln!("the simulator made no frame");
        return ExitCode::FAILURE;
    }
    let mut pipeline = match Pipeline::new(config) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("pipeline: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut digest = DefaultHasher::new();
    let mut elapsed = std::time::Duration::ZERO;
    let mut stamp = 0i64;
    for k in 0..frames_to_run {
        let f = &frames[k % frames.len()];
        stamp += 100_000_000;
        let frame = Frame { stamp_ns: stamp, map_from_lidar: &f.map_from_lidar, points_in_map: &f.points_in_map, boxes: Some(&f.boxes) };
        let start = Instant::now();
        let out = pipeline.process(&frame);
        elapsed += start.elapsed();
        format!("{out:?}").hash(&mut digest);
    }
    println!(
        "{:.1} us a frame over {frames_to_run} frames; output digest {:016x}",
        elapsed.as_secs_f64() * 1e6 / frames_to_run as f64,
        digest.finish()
    );
    ExitCode::SUCCESS
}
