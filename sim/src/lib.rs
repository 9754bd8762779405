//! The simulated bricklaying experiment of the paper (§IV) and its scoring.
//!
//! [`Simulator`] yields [`SimFrame`]s of a scene with walls, a poster, workers who walk
//! and stop to work, a robot walking its corridor: ray-cast LiDAR points registered by a
//! noisy SLAM, panorama boxes from a detector with misses, false positives and the
//! occlusion rule, and ground truth. [`run_variants`] feeds the same frames to pipelines
//! of several configurations and [`score`] compares each with the truth (estimates,
//! distance error, coverage, MOTA, IDF1, ID switches); the writers export CSV and
//! MOTChallenge files for py-motmetrics, [`SceneExport`] the sensor data for a ROS 2
//! bag, and with the `figures` feature the paper's Figs. 7-8 are drawn as PNG.

mod eval;
mod export;
#[cfg(feature = "figures")]
mod plot;
mod render;
mod scene;
mod sim;

pub use eval::{
    Experiment, ModeRun, SAFETY_CSV_HEADER, ScoreConfig, Scores, TRACK_CSV_HEADER, TruthFrame, is_person_estimate, parse_seeds,
    run_experiment, run_variants, score, write_mot_ground_truth, write_mot_tracks, write_safety_csv, write_track_csv_rows,
};
pub use export::SceneExport;
#[cfg(feature = "figures")]
pub use plot::{PlotError, distance_error_figure, positions_figure};
pub use render::{RenderConfig, blob_boxes};
pub use scene::{BentOverSpec, CameraErrorSpec, LegsSpec, MachineSpec, Route, SceneSpec, SlamFaultSpec};
pub use sim::{
    Aabb, BoxSource, DetectorConfig, LidarConfig, MachineTruth, RobotPath, Scene, SimConfig, SimFrame, Simulator, SlamNoise, WorkerTruth,
};
