//! One pipeline frame (grid -> cluster -> fusion -> tracking), at two scales:
//! - `paper`: the paper's 35 x 35 grid of 0.3 m and the simulator's 16 x 100 = 1600-sample scan;
//! - `large`: a 300 x 300 grid of 0.1 m and a 128-beam x 1024-sample scan.
//!
//! Frames are simulated up front; only `Pipeline::process` is timed. Targets (reported,
//! not asserted): <= 50 us per frame at paper scale, <= 3 ms at 128 x 1024, one core.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sitetrack_perception::{Frame, GridConfig, Pipeline, PipelineConfig};
use sitetrack_sim::{LidarConfig, SimConfig, SimFrame, Simulator};

fn frames(config: &PipelineConfig, lidar: LidarConfig, seconds: f64) -> Vec<SimFrame> {
    Simulator::new(SimConfig { duration_secs: seconds, seed: 7, lidar, ..SimConfig::default() }, &config.camera).collect()
}

fn bench_scale(c: &mut Criterion, name: &str, config: PipelineConfig, frames: Vec<SimFrame>) {
    let points = frames.iter().map(|f| f.points_in_map.len()).sum::<usize>() / frames.len().max(1);
    let mut pipeline = Pipeline::new(config).expect("valid config");
    // Warm the grid and the tracker on the first frames, as in a running agent.
    let mut stamp = 0i64;
    for f in &frames {
        stamp += 100_000_000;
        let _ = pipeline.process(&Frame { stamp_ns: stamp, ..f.frame() });
    }
    let mut group = c.benchmark_group("pipeline_frame");
    group.throughput(Throughput::Elements(points as u64));
    let mut k = 0usize;
    group.bench_function(name, |b| {
        b.iter(|| {
            let f = &frames[k % frames.len()];
            k += 1;
            stamp += 100_000_000;
            let out = pipeline.process(&Frame {
                stamp_ns: stamp,
                map_from_lidar: &f.map_from_lidar,
                points_in_map: black_box(&f.points_in_map),
                boxes: Some(&f.boxes),
            });
            black_box(out.map(|o| o.tracks.len()).unwrap_or(0))
        })
    });
    group.finish();
}

fn pipeline_frame(c: &mut Criterion) {
    // The paper's scale: its 35 x 35 grid of 0.3 m, a 16 x 100 LiDAR; then the defaults'
    // 42 x 42 of 0.25 m over the same square.
    let paper = PipelineConfig {
        grid: GridConfig { cells_x: 35, cells_y: 35, resolution_m: 0.3, ..GridConfig::default() },
        ..PipelineConfig::default()
    };
    let paper_frames = frames(&paper, LidarConfig::default(), 20.0);
    bench_scale(c, "paper_35x35_1600pts", paper, paper_frames);
    let default = PipelineConfig::default();
    let default_frames = frames(&default, LidarConfig::default(), 20.0);
    bench_scale(c, "default_42x42_1600pts", default, default_frames);

    let large = PipelineConfig {
        grid: GridConfig { origin_x_m: -10.0, origin_y_m: -10.0, cells_x: 300, cells_y: 300, resolution_m: 0.1, ..GridConfig::default() },
        ..PipelineConfig::default()
    };
    let lidar =
        LidarConfig { beams: 128, samples_per_beam: 1024, min_elevation_deg: -22.5, max_elevation_deg: 22.5, ..LidarConfig::default() };
    let large_frames = frames(&large, lidar, 3.0);
    bench_scale(c, "large_300x300_128x1024", large, large_frames);
}

criterion_group!(benches, pipeline_frame);
criterion_main!(benches);
