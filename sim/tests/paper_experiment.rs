//! The paper's finding on a shortened simulated run (paper §IV-B): fusion keeps
//! temporarily static workers tracked, roughly doubling the person estimates, at a mean
//! robot–worker distance error of at most 0.3 m, and the poster never becomes a person.

use sitetrack_perception::{Label, PipelineConfig};
use sitetrack_sim::{self as eval, ScoreConfig, SimConfig};

#[test]
fn fusion_doubles_estimates_keeps_error_low_and_rejects_the_poster() {
    let sim = SimConfig { duration_secs: 60.0, seed: 11, ..SimConfig::default() };
    let exp = eval::run_experiment(&sim, &PipelineConfig::default()).expect("valid config");
    let cfg = ScoreConfig::default();
    let by_name = |n: &str| exp.runs.iter().find(|r| r.name == n).expect("run present");
    let lidar = eval::score(&exp, by_name("lidar_only"), &cfg);
    let fusion = eval::score(&exp, by_name("fusion"), &cfg);
    assert!(lidar.estimates > 100, "LiDAR-only sees moving workers: {lidar:?}");
    let ratio = fusion.estimates as f64 / lidar.estimates as f64;
    assert!(ratio >= 1.5, "fusion {} vs lidar-only {} estimates ({ratio:.2}x)", fusion.estimates, lidar.estimates);
    assert!(fusion.mean_distance_error_m <= 0.3, "fusion error {}", fusion.mean_distance_error_m);
    assert!(lidar.mean_distance_error_m <= 0.3, "lidar-only error {}", lidar.mean_distance_error_m);
    assert!(fusion.coverage > lidar.coverage + 0.2, "coverage {} vs {}", fusion.coverage, lidar.coverage);
    assert!(fusion.mota > lidar.mota && fusion.idf1 > lidar.idf1);

    // The poster is on the wall at a fixed place: no person track ever stands near it.
    assert_eq!(fusion.poster_person_estimates, 0);
    let fusion_run = by_name("fusion");
    for (truth, tracks) in exp.truth.iter().zip(&fusion_run.tracks) {
        for t in tracks.iter().filter(|t| t.label == Label::Person) {
            let to_poster = (t.x - exp.poster[0]).hypot(t.y - exp.poster[1]);
            let to_worker = truth.workers.iter().map(|w| (w.x - t.x).hypot(w.y - t.y)).fold(f64::INFINITY, f64::min);
            assert!(to_poster > 1.0 || to_worker < 1.0, "person track {} at the poster in frame {}", t.id, truth.index);
        }
    }
    assert_eq!(fusion.false_person_tracks, 0, "{fusion:?}");
}

#[test]
fn literal_previous_state_keying_flags_almost_nothing() {
    use sitetrack_perception::RewardKeying;
    let sim = SimConfig { duration_secs: 20.0, seed: 3, ..SimConfig::default() };
    let mut literal = PipelineConfig::default();
    literal.grid.keying = RewardKeying::Previous;
    let current = eval::run_experiment(&sim, &PipelineConfig::default()).expect("valid");
    let previous = eval::run_experiment(&sim, &literal).expect("valid");
    let objects = |e: &eval::Experiment| e.runs.iter().map(|r| r.counters.objects).sum::<u64>();
    assert!(objects(&current) > 50, "{}", objects(&current));
    assert!(objects(&previous) * 10 < objects(&current), "{} vs {}", objects(&previous), objects(&current));
}

/// The paper's tracker (`config/paper.toml`) on the whole 150 s corridor, over the
/// reporting seeds: fusion still gives at least 1.8x the LiDAR-only person estimates.
#[test]
fn the_paper_preset_keeps_the_papers_ratio_over_reporting_seeds() {
    for seed in 101..=105 {
        let sim = SimConfig { seed, ..SimConfig::default() };
        let exp = eval::run_experiment(&sim, &PipelineConfig::paper()).expect("valid config");
        let cfg = ScoreConfig::default();
        let by_name = |n: &str| exp.runs.iter().find(|r| r.name == n).expect("run present");
        let lidar = eval::score(&exp, by_name("lidar_only"), &cfg);
        let fusion = eval::score(&exp, by_name("fusion"), &cfg);
        let ratio = fusion.estimates as f64 / lidar.estimates.max(1) as f64;
        assert!(ratio >= 1.8, "seed {seed}: fusion {} vs lidar-only {} ({ratio:.2}x)", fusion.estimates, lidar.estimates);
    }
}
