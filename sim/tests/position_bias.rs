//! Where the person tracks sit against the workers' true centres: the LiDAR sees the near
//! side of a body, so a track placed at its points' centroid lies short of the worker
//! along the line of sight. `cluster.surface_offset_m` moves it back.

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

use sitetrack_perception::{Mode, PipelineConfig};
use sitetrack_sim::{SimConfig, is_person_estimate, run_experiment};

/// The mean error of the person tracks along the robot->worker line (+: beyond the
/// worker), and the mean error, over visible workers with a track within 0.5 m.
fn radial_bias(pipeline: &PipelineConfig) -> (f64, f64) {
    let sim = SimConfig { duration_secs: 40.0, seed: 9, ..SimConfig::default() };
    let exp = run_experiment(&sim, pipeline).unwrap();
    let run = exp.runs.iter().find(|r| r.mode == Mode::Fusion).unwrap();
    let (mut n, mut radial, mut error) = (0.0, 0.0, 0.0);
    for (frame, tracks) in exp.truth.iter().zip(&run.tracks) {
        for w in frame.workers.iter().filter(|w| w.visible) {
            let nearest = tracks
                .iter()
                .filter(|t| is_person_estimate(Mode::Fusion, t) && t.lidar)
                .map(|t| (t, (t.x - w.x).hypot(t.y - w.y)))
                .filter(|(_, d)| *d < 0.5)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((t, d)) = nearest else { continue };
            let (rx, ry) = (w.x - frame.robot_true[0], w.y - frame.robot_true[1]);
            let r = rx.hypot(ry).max(1e-6);
            n += 1.0;
            radial += ((t.x - w.x) * rx + (t.y - w.y) * ry) / r;
            error += d;
        }
    }
    assert!(n > 100.0, "too few matched worker-frames: {n}");
    (radial / n, error / n)
}

#[test]
fn person_tracks_sit_on_the_body_not_on_its_near_side() {
    let centroid = PipelineConfig {
        cluster: sitetrack_perception::ClusterConfig { surface_offset_m: 0.0, ..Default::default() },
        ..Default::default()
    };
    let (bias_centroid, error_centroid) = radial_bias(&centroid);
    let (bias, error) = radial_bias(&PipelineConfig::default());
    eprintln!("radial bias: centroid {bias_centroid:.3} m, moved {bias:.3} m; mean error {error_centroid:.3} -> {error:.3} m");
    // The simulator's workers are 0.22-m cylinders: the centroid lies ~0.17 m short.
    assert!(bias_centroid < -0.1, "the centroid lies short of the body: {bias_centroid}");
    assert!(bias.abs() < 0.08, "moved onto the body: {bias}");
    assert!(error < error_centroid, "{error} vs {error_centroid}");
}
