//! What ingest hands to the store: accepted frames with their tracks in the site frame,
//! and what a restarted server resumes from.

use sitetrack_proto::{Id, Label, MotionState, SafetyLevel, SafetyReason};

use crate::fusion::SiteTrack;

/// One robot track of one frame, in the site frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationRecord {
    /// The robot's track id.
    pub track_id: u64,
    /// The site track it went to, if fused.
    pub site_track_id: Option<u64>,
    /// Label.
    pub label: Label,
    /// Label confidence.
    pub confidence: f32,
    /// Site-frame position, metres.
    pub position: [f64; 2],
    /// Site-frame velocity, m/s.
    pub velocity: [f64; 2],
    /// Half-width, metres.
    pub half_width: f64,
    /// Moving or stationary.
    pub state: MotionState,
    /// xx, xy, yy, m^2.
    pub covariance: [f64; 3],
    /// A LiDAR object supported it.
    pub lidar: bool,
    /// A camera box supported it.
    pub camera: bool,
}

/// One accepted frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// The robot.
    pub robot_id: Id,
    /// Its agent run.
    pub run_id: u64,
    /// The frame's seq in the run.
    pub seq: u64,
    /// The scan's stamp in server time, ns (the robot's, moved by its clock offset when
    /// that is past the tolerance).
    pub stamp_ns: i64,
    /// The stamp the robot gave it, ns.
    pub robot_stamp_ns: i64,
    /// When the server received it, ns.
    pub received_ns: i64,
    /// Robot pose in the site frame: x, y (m), yaw (rad).
    pub pose_site: [f64; 3],
    /// Stored only, not fused live (it came too late).
    pub late: bool,
    /// The frame's tracks.
    pub observations: Vec<ObservationRecord>,
    /// For a late frame: its tracks as site-track history samples (written only when the
    /// frame itself is new, so a frame received twice adds no history twice).
    pub backfill: Vec<SiteTrack>,
}

/// What the server needs after a restart.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResumeState {
    /// Highest site-track id stored or reserved.
    pub max_site_track_id: u64,
    /// Per robot: its latest run and the highest seq stored for it.
    pub robots: Vec<(Id, u64, u64)>,
    /// Per robot: the map-to-site transform last set for one of its runs.
    pub run_transforms: Vec<RunTransformRecord>,
}

/// A map-to-site transform set for one run of a robot (its map frame changes every run),
/// replacing the configured one for that run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunTransformRecord {
    /// The robot.
    pub robot_id: Id,
    /// The run it applies to.
    pub run_id: u64,
    /// Where the map's origin sits in the site: x, y (m), yaw (rad).
    pub site_from_map: [f64; 3],
    /// Who set it (the token's user).
    pub set_by: String,
    /// When, ns.
    pub set_ns: i64,
}

/// One site track merged into another (the same worker): its history and alerts follow
/// the surviving id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MergeRecord {
    /// The id that ended.
    pub merged: u64,
    /// The id that lives on.
    pub into: u64,
    /// The site's stamp of the merge, ns.
    pub stamp_ns: i64,
}

/// A robot's on-board safety level changed (stored on changes only: the level holds
/// until the next record of the same robot).
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyRecord {
    /// The robot.
    pub robot_id: Id,
    /// Its agent run.
    pub run_id: u64,
    /// The seq of the scan it came with.
    pub seq: u64,
    /// The scan's stamp, ns (the robot's clock).
    pub stamp_ns: i64,
    /// The new level.
    pub level: SafetyLevel,
    /// What set it.
    pub reason: SafetyReason,
    /// The nearest person's body to the footprint, m.
    pub nearest_distance_m: Option<f64>,
    /// The speed limit, m/s.
    pub speed_limit_mps: f64,
}
