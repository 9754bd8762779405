//! sitetrack's onboard perception (paper §III, DESIGN.md §1), as plain structs fed
//! with data and stamps: nothing here does I/O, reads a clock or spawns a task.
//!
//! Registered LiDAR points (SLAM map frame) -> occupancy grid with discounted returns
//! ([`OccupancyGrid`]) -> dynamic objects (8-connected clusters) -> labels from the
//! upward fisheye camera's panorama boxes, matched by azimuth ([`Panorama`],
//! [`match_front_most`]) -> modified Kalman tracker ([`Tracker`]). [`Pipeline`] runs
//! one [`Frame`] through all of them; [`Pairer`] pairs stamped scans, poses and
//! detections into frames. [`solve_assignment`] is the gated optimal assignment the
//! camera matching, the tracker, the scoring and the site server's fusion share.

mod assign;
mod camera;
mod cluster;
mod config;
mod detect;
mod fisheye;
mod geometry;
mod grid;
mod kalman;
mod pairing;
mod pipeline;
mod profile;
mod safety;
mod tracking;

pub use assign::{CostMatrix, solve_assignment};
pub use camera::{AzimuthBox, BoundingBox, BoxError, Panorama, Sighting, camera_azimuth, match_front_most};
pub use cluster::DynamicObject;
pub use config::{
    CameraConfig, CameraMatchConfig, ClusterConfig, ConfigError, GridConfig, HoldConfig, Mode, OwnBodyConfig, PanoramaDirection,
    PipelineConfig, RewardKeying, RewardTable, StillConfig, TrackerConfig,
};
pub use detect::{DecodeConfig, DecodeError, Detection, Letterbox, decode_yolov8};
pub use fisheye::{CameraInfo, FisheyeError, FisheyeModel, PanoramaRemap, YamlMatrix};
pub use geometry::{Extrinsic, PlanarPose, azimuth_distance, wrap_pi};
pub use grid::{BandPoints, CellState, OccupancyGrid};
pub use pairing::{Paired, Pairer, PairingConfig, PairingCounters};
pub use pipeline::{Counters, Frame, FrameError, FrameOutput, Pipeline};
pub use safety::{Hazard, SafetyConfig, SafetyMonitor, SafetyOutput, footprint_gap};
pub use sitetrack_proto::{Label, MotionState, SafetyLevel, SafetyReason};
pub use tracking::TrackReport;
