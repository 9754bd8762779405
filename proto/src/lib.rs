//! sitetrack's wire messages (DESIGN.md §3.2) and their checked domain types.
//!
//! [`pb`] is the prost code generated from `sitetrack/v1/*.proto` and is used as is for
//! encoding. Decoding goes through [`TrackFrame::decode`] and [`RobotStatus::decode`],
//! which turn the wire form into domain types that cannot be invalid: ids match
//! `[a-z0-9_-]+`, every number is finite, quaternions are normalised, and a missing
//! message field is a typed [`WireError::MissingField`], never a silent zero.

/// Generated protobuf types, package `sitetrack.v1`.
#[allow(missing_docs, missing_debug_implementations, clippy::all)]
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/sitetrack.v1.rs"));
}

use prost::Message;

mod domain;
pub use domain::{Id, Label, MotionState, SafetyLevel, SafetyReason};

/// Why a payload could not be turned into a domain message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The bytes are not protobuf of this message.
    #[error("malformed protobuf: {0}")]
    Decode(#[from] prost::DecodeError),
    /// A required message field is absent.
    #[error("missing field {0}")]
    MissingField(&'static str),
    /// A site or robot id that cannot be used in a key expression.
    #[error("field {field} holds {value:?}, not an id of [a-z0-9_-]{{1,64}}")]
    InvalidId {
        /// The field.
        field: &'static str,
        /// Its value (at most 80 characters).
        value: String,
    },
    /// A number is NaN or infinite.
    #[error("field {0} is not a finite number")]
    NonFinite(&'static str),
    /// An enum holds a value this version does not know.
    #[error("field {field} holds unknown enum value {value}")]
    UnknownEnum {
        /// The field.
        field: &'static str,
        /// The raw value.
        value: i32,
    },
    /// A quaternion of length zero.
    #[error("field {0} holds a zero quaternion")]
    ZeroQuaternion(&'static str),
    /// A value out of its allowed range.
    #[error("{0}")]
    Invalid(&'static str),
}

fn id(field: &'static str, value: &str) -> Result<Id, WireError> {
    Id::parse(value).ok_or_else(|| WireError::InvalidId { field, value: value.chars().take(80).collect() })
}

fn finite(field: &'static str, v: f64) -> Result<f64, WireError> {
    if v.is_finite() { Ok(v) } else { Err(WireError::NonFinite(field)) }
}

/// A wire label (unspecified reads as unknown).
fn label(field: &'static str, raw: i32) -> Result<Label, WireError> {
    match pb::Label::try_from(raw) {
        Ok(pb::Label::Unspecified | pb::Label::Unknown) => Ok(Label::Unknown),
        Ok(pb::Label::Person) => Ok(Label::Person),
        Ok(pb::Label::Vehicle) => Ok(Label::Vehicle),
        Ok(pb::Label::Other) => Ok(Label::Other),
        Err(_) => Err(WireError::UnknownEnum { field, value: raw }),
    }
}

impl From<Label> for pb::Label {
    fn from(l: Label) -> Self {
        match l {
            Label::Unknown => pb::Label::Unknown,
            Label::Person => pb::Label::Person,
            Label::Vehicle => pb::Label::Vehicle,
            Label::Other => pb::Label::Other,
        }
    }
}

/// A rigid pose: position (m) and a unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

impl Pose {
    /// Heading about z, radians.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.rotation_xyzw;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

impl TryFrom<&pb::Pose> for Pose {
    type Error = WireError;
    fn try_from(p: &pb::Pose) -> Result<Self, WireError> {
        let position = [finite("pose.x", p.x)?, finite("pose.y", p.y)?, finite("pose.z", p.z)?];
        let q = [finite("pose.qx", p.qx)?, finite("pose.qy", p.qy)?, finite("pose.qz", p.qz)?, finite("pose.qw", p.qw)?];
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(WireError::ZeroQuaternion("pose"));
        }
        Ok(Self { position, rotation_xyzw: q.map(|v| v / norm) })
    }
}

impl From<&Pose> for pb::Pose {
    fn from(p: &Pose) -> Self {
        let [x, y, z] = p.position;
        let [qx, qy, qz, qw] = p.rotation_xyzw;
        Self { x, y, z, qx, qy, qz, qw }
    }
}

/// One robot's track in its map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// The robot's own track id.
    pub track_id: u64,
    /// Label of the track.
    pub label: Label,
    /// Share of the track's observations that voted for the label.
    pub label_confidence: f32,
    /// m, map frame.
    pub position: [f64; 2],
    /// m/s, map frame.
    pub velocity: [f64; 2],
    /// Half-width of the body, metres.
    pub half_width: f64,
    /// Moving or stationary.
    pub motion_state: MotionState,
    /// Frames the track has left before the robot drops it.
    pub life: u32,
    /// `[xx, xy, yy]`, m^2.
    pub position_covariance: [f64; 3],
    /// A LiDAR object supported the track this frame.
    pub lidar_support: bool,
    /// A camera box supported the track this frame.
    pub camera_support: bool,
}

impl TryFrom<&pb::Track> for Track {
    type Error = WireError;
    fn try_from(t: &pb::Track) -> Result<Self, WireError> {
        let p = t.position.as_ref().ok_or(WireError::MissingField("track.position"))?;
        let v = t.velocity.as_ref().ok_or(WireError::MissingField("track.velocity"))?;
        let c = t.position_covariance.as_ref().ok_or(WireError::MissingField("track.position_covariance"))?;
        let label = label("track.label", t.label)?;
        let motion_state = match pb::MotionState::try_from(t.motion_state) {
            Ok(pb::MotionState::Moving) => MotionState::Moving,
            Ok(pb::MotionState::Stationary) => MotionState::Stationary,
            Ok(pb::MotionState::Unspecified) => return Err(WireError::MissingField("track.motion_state")),
            Err(_) => return Err(WireError::UnknownEnum { field: "track.motion_state", value: t.motion_state }),
        };
        let confidence = f64::from(t.label_confidence);
        if !confidence.is_finite() {
            return Err(WireError::NonFinite("track.label_confidence"));
        }
        Ok(Self {
            track_id: t.track_id,
            label,
            label_confidence: t.label_confidence.clamp(0.0, 1.0),
            position: [finite("track.position.x", p.x)?, finite("track.position.y", p.y)?],
            velocity: [finite("track.velocity.x", v.x)?, finite("track.velocity.y", v.y)?],
            half_width: finite("track.half_width", t.half_width)?,
            motion_state,
            life: t.life,
            position_covariance: [
                finite("track.position_covariance.xx", c.xx)?,
                finite("track.position_covariance.xy", c.xy)?,
                finite("track.position_covariance.yy", c.yy)?,
            ],
            lidar_support: t.lidar_support,
            camera_support: t.camera_support,
        })
    }
}

impl From<&Track> for pb::Track {
    fn from(t: &Track) -> Self {
        let [xx, xy, yy] = t.position_covariance;
        Self {
            track_id: t.track_id,
            label: pb::Label::from(t.label) as i32,
            label_confidence: t.label_confidence,
            position: Some(pb::Vec2 { x: t.position[0], y: t.position[1] }),
            velocity: Some(pb::Vec2 { x: t.velocity[0], y: t.velocity[1] }),
            half_width: t.half_width,
            motion_state: match t.motion_state {
                MotionState::Moving => pb::MotionState::Moving,
                MotionState::Stationary => pb::MotionState::Stationary,
            } as i32,
            life: t.life,
            position_covariance: Some(pb::Covariance2 { xx, xy, yy }),
            lidar_support: t.lidar_support,
            camera_support: t.camera_support,
        }
    }
}

/// One processed scan's tracks from one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackFrame {
    /// The site.
    pub site_id: Id,
    /// The robot.
    pub robot_id: Id,
    /// Frame number of the run: +1 per frame, never reused.
    pub seq: u64,
    /// The scan's stamp, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// The robot's pose in its map frame.
    pub robot_pose: Pose,
    /// Name of the robot's SLAM map frame.
    pub map_frame_id: String,
    /// The confirmed tracks.
    pub tracks: Vec<Track>,
    /// The agent run `seq` belongs to.
    pub run_id: u64,
}

impl TryFrom<&pb::TrackFrame> for TrackFrame {
    type Error = WireError;
    fn try_from(f: &pb::TrackFrame) -> Result<Self, WireError> {
        let pose = f.robot_pose.as_ref().ok_or(WireError::MissingField("track_frame.robot_pose"))?;
        Ok(Self {
            site_id: id("track_frame.site_id", &f.site_id)?,
            robot_id: id("track_frame.robot_id", &f.robot_id)?,
            seq: f.seq,
            stamp_ns: f.stamp_ns,
            robot_pose: Pose::try_from(pose)?,
            map_frame_id: f.map_frame_id.clone(),
            tracks: f.tracks.iter().map(Track::try_from).collect::<Result<_, _>>()?,
            run_id: f.run_id,
        })
    }
}

impl From<&TrackFrame> for pb::TrackFrame {
    fn from(f: &TrackFrame) -> Self {
        Self {
            site_id: f.site_id.as_str().to_string(),
            robot_id: f.robot_id.as_str().to_string(),
            seq: f.seq,
            stamp_ns: f.stamp_ns,
            robot_pose: Some(pb::Pose::from(&f.robot_pose)),
            map_frame_id: f.map_frame_id.clone(),
            tracks: f.tracks.iter().map(pb::Track::from).collect(),
            run_id: f.run_id,
        }
    }
}

impl TrackFrame {
    /// Decodes and validates a `TrackFrame` payload.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::try_from(&pb::TrackFrame::decode(bytes)?)
    }

    /// Encodes to protobuf.
    pub fn encode(&self) -> Vec<u8> {
        pb::TrackFrame::from(self).encode_to_vec()
    }
}

/// Latency of one pipeline stage.
#[derive(Debug, Clone, PartialEq)]
pub struct StageLatency {
    /// Stage name, e.g. `pipeline`.
    pub stage: String,
    /// Mean time per frame over the status period, ms.
    pub mean_ms: f64,
    /// Longest time over the status period, ms.
    pub max_ms: f64,
}

/// Input dropped or found invalid since the agent started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputCounters {
    /// Frames processed since the start.
    pub frames_processed: u64,
    /// Frames the pipeline rejected.
    pub frames_rejected: u64,
    /// Points with a NaN or infinite coordinate.
    pub points_non_finite: u64,
    /// Points outside the height band.
    pub points_out_of_band: u64,
    /// Points outside the grid.
    pub points_out_of_grid: u64,
    /// Malformed boxes.
    pub boxes_invalid: u64,
    /// Frames dropped before or after the pipeline (late, unpaired, not sent).
    pub frames_dropped: u64,
}

/// A robot's health report.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotStatus {
    /// The site.
    pub site_id: Id,
    /// The robot.
    pub robot_id: Id,
    /// Stamp of the last processed scan, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// The robot's last pose in its map frame.
    pub robot_pose: Pose,
    /// Name of the robot's SLAM map frame.
    pub map_frame_id: String,
    /// Frames processed per second over the status period.
    pub frame_rate_hz: f64,
    /// Time per stage.
    pub latencies: Vec<StageLatency>,
    /// Counters of input skipped or dropped.
    pub counters: InputCounters,
    /// The agent's version.
    pub agent_version: String,
    /// Seq of the last frame sent.
    pub last_seq: u64,
    /// The run the seq numbers belong to.
    pub run_id: u64,
}

impl TryFrom<&pb::RobotStatus> for RobotStatus {
    type Error = WireError;
    fn try_from(s: &pb::RobotStatus) -> Result<Self, WireError> {
        let pose = s.robot_pose.as_ref().ok_or(WireError::MissingField("robot_status.robot_pose"))?;
        let c = s.counters.as_ref().ok_or(WireError::MissingField("robot_status.counters"))?;
        let latencies = s
            .latencies
            .iter()
            .map(|l| {
                Ok(StageLatency {
                    stage: l.stage.clone(),
                    mean_ms: finite("robot_status.latencies.mean_ms", l.mean_ms)?,
                    max_ms: finite("robot_status.latencies.max_ms", l.max_ms)?,
                })
            })
            .collect::<Result<_, WireError>>()?;
        Ok(Self {
            site_id: id("robot_status.site_id", &s.site_id)?,
            robot_id: id("robot_status.robot_id", &s.robot_id)?,
            stamp_ns: s.stamp_ns,
            robot_pose: Pose::try_from(pose)?,
            map_frame_id: s.map_frame_id.clone(),
            frame_rate_hz: finite("robot_status.frame_rate_hz", s.frame_rate_hz)?,
            latencies,
            counters: InputCounters {
                frames_processed: c.frames_processed,
                frames_rejected: c.frames_rejected,
                points_non_finite: c.points_non_finite,
                points_out_of_band: c.points_out_of_band,
                points_out_of_grid: c.points_out_of_grid,
                boxes_invalid: c.boxes_invalid,
                frames_dropped: c.frames_dropped,
            },
            agent_version: s.agent_version.clone(),
            last_seq: s.last_seq,
            run_id: s.run_id,
        })
    }
}

impl From<&RobotStatus> for pb::RobotStatus {
    fn from(s: &RobotStatus) -> Self {
        let c = s.counters;
        Self {
            site_id: s.site_id.as_str().to_string(),
            robot_id: s.robot_id.as_str().to_string(),
            stamp_ns: s.stamp_ns,
            robot_pose: Some(pb::Pose::from(&s.robot_pose)),
            map_frame_id: s.map_frame_id.clone(),
            frame_rate_hz: s.frame_rate_hz,
            latencies: s
                .latencies
                .iter()
                .map(|l| pb::StageLatency { stage: l.stage.clone(), mean_ms: l.mean_ms, max_ms: l.max_ms })
                .collect(),
            counters: Some(pb::InputCounters {
                frames_processed: c.frames_processed,
                frames_rejected: c.frames_rejected,
                points_non_finite: c.points_non_finite,
                points_out_of_band: c.points_out_of_band,
                points_out_of_grid: c.points_out_of_grid,
                boxes_invalid: c.boxes_invalid,
                frames_dropped: c.frames_dropped,
            }),
            agent_version: s.agent_version.clone(),
            last_seq: s.last_seq,
            run_id: s.run_id,
        }
    }
}

impl RobotStatus {
    /// Decodes and validates a `RobotStatus` payload.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::try_from(&pb::RobotStatus::decode(bytes)?)
    }

    /// The protobuf bytes.
    pub fn encode(&self) -> Vec<u8> {
        pb::RobotStatus::from(self).encode_to_vec()
    }
}

/// One scan's on-board safety output.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyState {
    /// The site.
    pub site_id: Id,
    /// The robot.
    pub robot_id: Id,
    /// The agent run.
    pub run_id: u64,
    /// Seq of the TrackFrame of the same scan (of the next one for a rejected scan).
    pub seq: u64,
    /// The scan's stamp, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// Clear, caution or stop.
    pub level: SafetyLevel,
    /// What set the level.
    pub reason: SafetyReason,
    /// The nearest person's (or moving object's) body to the footprint, m.
    pub nearest_distance_m: Option<f64>,
    /// Its track id (none for an untracked moving object).
    pub nearest_track_id: Option<u64>,
    /// Its map-frame position, m (zero when there is none).
    pub nearest_position: [f64; 2],
    /// The shortest time to contact of anyone closing in, s.
    pub time_to_contact_s: Option<f64>,
    /// The speed limit, m/s (0 in stop).
    pub speed_limit_mps: f64,
    /// The robot's own speed, m/s.
    pub robot_speed_mps: f64,
    /// Persons within the caution distance.
    pub persons_in_caution: u32,
}

impl TryFrom<&pb::SafetyState> for SafetyState {
    type Error = WireError;
    fn try_from(s: &pb::SafetyState) -> Result<Self, WireError> {
        let level = match pb::SafetyLevel::try_from(s.level) {
            Ok(pb::SafetyLevel::Clear) => SafetyLevel::Clear,
            Ok(pb::SafetyLevel::Caution) => SafetyLevel::Caution,
            Ok(pb::SafetyLevel::Stop) => SafetyLevel::Stop,
            Ok(pb::SafetyLevel::Unspecified) => return Err(WireError::MissingField("safety_state.level")),
            Err(_) => return Err(WireError::UnknownEnum { field: "safety_state.level", value: s.level }),
        };
        let reason = match pb::SafetyReason::try_from(s.reason) {
            Ok(pb::SafetyReason::Unspecified | pb::SafetyReason::None) => SafetyReason::None,
            Ok(pb::SafetyReason::Distance) => SafetyReason::Distance,
            Ok(pb::SafetyReason::TimeToContact) => SafetyReason::TimeToContact,
            Ok(pb::SafetyReason::MovingObject) => SafetyReason::MovingObject,
            Ok(pb::SafetyReason::InputFault) => SafetyReason::InputFault,
            Ok(pb::SafetyReason::Hold) => SafetyReason::Hold,
            Ok(pb::SafetyReason::CameraPerson) => SafetyReason::CameraPerson,
            Ok(pb::SafetyReason::Warmup) => SafetyReason::Warmup,
            Err(_) => return Err(WireError::UnknownEnum { field: "safety_state.reason", value: s.reason }),
        };
        let p = s.nearest_position.unwrap_or_default();
        Ok(Self {
            site_id: id("safety_state.site_id", &s.site_id)?,
            robot_id: id("safety_state.robot_id", &s.robot_id)?,
            run_id: s.run_id,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            level,
            reason,
            nearest_distance_m: s.nearest_distance_m.map(|d| finite("safety_state.nearest_distance_m", d)).transpose()?,
            nearest_track_id: s.nearest_track_id,
            nearest_position: [finite("safety_state.nearest_position.x", p.x)?, finite("safety_state.nearest_position.y", p.y)?],
            time_to_contact_s: s.time_to_contact_s.map(|t| finite("safety_state.time_to_contact_s", t)).transpose()?,
            speed_limit_mps: finite("safety_state.speed_limit_mps", s.speed_limit_mps)?,
            robot_speed_mps: finite("safety_state.robot_speed_mps", s.robot_speed_mps)?,
            persons_in_caution: s.persons_in_caution,
        })
    }
}

impl From<&SafetyState> for pb::SafetyState {
    fn from(s: &SafetyState) -> Self {
        Self {
            site_id: s.site_id.as_str().to_string(),
            robot_id: s.robot_id.as_str().to_string(),
            run_id: s.run_id,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            level: match s.level {
                SafetyLevel::Clear => pb::SafetyLevel::Clear,
                SafetyLevel::Caution => pb::SafetyLevel::Caution,
                SafetyLevel::Stop => pb::SafetyLevel::Stop,
            } as i32,
            reason: match s.reason {
                SafetyReason::None => pb::SafetyReason::None,
                SafetyReason::Distance => pb::SafetyReason::Distance,
                SafetyReason::TimeToContact => pb::SafetyReason::TimeToContact,
                SafetyReason::MovingObject => pb::SafetyReason::MovingObject,
                SafetyReason::InputFault => pb::SafetyReason::InputFault,
                SafetyReason::Hold => pb::SafetyReason::Hold,
                SafetyReason::CameraPerson => pb::SafetyReason::CameraPerson,
                SafetyReason::Warmup => pb::SafetyReason::Warmup,
            } as i32,
            nearest_distance_m: s.nearest_distance_m,
            nearest_track_id: s.nearest_track_id,
            nearest_position: Some(pb::Vec2 { x: s.nearest_position[0], y: s.nearest_position[1] }),
            time_to_contact_s: s.time_to_contact_s,
            speed_limit_mps: s.speed_limit_mps,
            robot_speed_mps: s.robot_speed_mps,
            persons_in_caution: s.persons_in_caution,
        }
    }
}

impl SafetyState {
    /// Decodes and validates a `SafetyState` payload.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::try_from(&pb::SafetyState::decode(bytes)?)
    }

    /// The protobuf bytes.
    pub fn encode(&self) -> Vec<u8> {
        pb::SafetyState::from(self).encode_to_vec()
    }
}

/// A box of a [`PanoramaThumbnail`], in the thumbnail's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThumbnailBox {
    /// Left edge, pixels.
    pub u_min: f64,
    /// Right edge, pixels (past the width for a box over the seam).
    pub u_max: f64,
    /// Top row, pixels.
    pub top: f64,
    /// Bottom row, pixels.
    pub bottom: f64,
    /// The detector's class.
    pub label: Label,
    /// The detector's score in [0, 1].
    pub score: f32,
}

/// A robot's camera panorama at a low rate, scaled and JPEG-encoded, with the detector's
/// boxes (DESIGN.md §3.1's robot keys: `sitetrack/{site}/robot/{robot}/panorama`).
#[derive(Debug, Clone, PartialEq)]
pub struct PanoramaThumbnail {
    /// The site.
    pub site_id: Id,
    /// The robot.
    pub robot_id: Id,
    /// The image's stamp, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// Width of the JPEG, pixels.
    pub width: u32,
    /// Height of the JPEG, pixels.
    pub height: u32,
    /// The JPEG.
    pub jpeg: Vec<u8>,
    /// The boxes.
    pub boxes: Vec<ThumbnailBox>,
}

/// The largest thumbnail accepted, bytes of JPEG.
pub const MAX_THUMBNAIL_JPEG_BYTES: usize = 1 << 20;
/// The most boxes a thumbnail may carry.
pub const MAX_THUMBNAIL_BOXES: usize = 256;

impl TryFrom<&pb::PanoramaThumbnail> for PanoramaThumbnail {
    type Error = WireError;
    fn try_from(t: &pb::PanoramaThumbnail) -> Result<Self, WireError> {
        if !(1..=4096).contains(&t.width) || !(1..=4096).contains(&t.height) {
            return Err(WireError::Invalid("panorama_thumbnail: width and height must be 1..=4096"));
        }
        if t.jpeg.len() > MAX_THUMBNAIL_JPEG_BYTES || !t.jpeg.starts_with(&[0xff, 0xd8]) {
            return Err(WireError::Invalid("panorama_thumbnail.jpeg: not a JPEG of at most 1 MiB"));
        }
        if t.boxes.len() > MAX_THUMBNAIL_BOXES {
            return Err(WireError::Invalid("panorama_thumbnail.boxes: more than 256"));
        }
        let boxes = t
            .boxes
            .iter()
            .map(|b| {
                let label = label("panorama_box.label", b.label)?;
                if !f64::from(b.score).is_finite() {
                    return Err(WireError::NonFinite("panorama_box.score"));
                }
                Ok(ThumbnailBox {
                    u_min: finite("panorama_box.u_min", b.u_min)?,
                    u_max: finite("panorama_box.u_max", b.u_max)?,
                    top: finite("panorama_box.top", b.top)?,
                    bottom: finite("panorama_box.bottom", b.bottom)?,
                    label,
                    score: b.score.clamp(0.0, 1.0),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            site_id: id("panorama_thumbnail.site_id", &t.site_id)?,
            robot_id: id("panorama_thumbnail.robot_id", &t.robot_id)?,
            stamp_ns: t.stamp_ns,
            width: t.width,
            height: t.height,
            jpeg: t.jpeg.clone(),
            boxes,
        })
    }
}

impl From<&PanoramaThumbnail> for pb::PanoramaThumbnail {
    fn from(t: &PanoramaThumbnail) -> Self {
        Self {
            site_id: t.site_id.as_str().to_string(),
            robot_id: t.robot_id.as_str().to_string(),
            stamp_ns: t.stamp_ns,
            width: t.width,
            height: t.height,
            jpeg: t.jpeg.clone(),
            boxes: t
                .boxes
                .iter()
                .map(|b| pb::PanoramaBox {
                    u_min: b.u_min,
                    u_max: b.u_max,
                    top: b.top,
                    bottom: b.bottom,
                    label: pb::Label::from(b.label) as i32,
                    score: b.score,
                })
                .collect(),
        }
    }
}

impl PanoramaThumbnail {
    /// Decodes and validates a `PanoramaThumbnail` payload.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::try_from(&pb::PanoramaThumbnail::decode(bytes)?)
    }

    /// The protobuf bytes.
    pub fn encode(&self) -> Vec<u8> {
        pb::PanoramaThumbnail::from(self).encode_to_vec()
    }
}

/// Zenoh key expressions of DESIGN.md §3.1.
pub mod keys {
    use super::Id;

    /// `sitetrack/{site}/robot/{robot}/tracks`
    pub fn tracks(site: &Id, robot: &Id) -> String {
        format!("sitetrack/{site}/robot/{robot}/tracks")
    }

    /// `sitetrack/{site}/robot/{robot}/status`
    pub fn status(site: &Id, robot: &Id) -> String {
        format!("sitetrack/{site}/robot/{robot}/status")
    }

    /// `sitetrack/{site}/robot/{robot}/safety`
    pub fn safety(site: &Id, robot: &Id) -> String {
        format!("sitetrack/{site}/robot/{robot}/safety")
    }

    /// `sitetrack/{site}/robot/{robot}/panorama`: the camera thumbnail.
    pub fn panorama(site: &Id, robot: &Id) -> String {
        format!("sitetrack/{site}/robot/{robot}/panorama")
    }

    /// All robots' camera thumbnails of a site.
    pub fn all_panoramas(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*/panorama")
    }

    /// All robots' safety states of a site.
    pub fn all_safety(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*/safety")
    }

    /// Liveliness token `sitetrack/{site}/robot/{robot}`.
    pub fn liveliness(site: &Id, robot: &Id) -> String {
        format!("sitetrack/{site}/robot/{robot}")
    }

    /// What a site server subscribes to for all robots' tracks of its site.
    pub fn all_tracks(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*/tracks")
    }

    /// All robots' status of a site.
    pub fn all_status(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*/status")
    }

    /// All robots' liveliness tokens of a site.
    pub fn all_liveliness(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*")
    }

    /// Liveliness token of one agent run, `sitetrack/{site}/robot/{robot}/run/{run_id}`,
    /// beside the robot's: the server tells which of two runs still lives.
    pub fn run_liveliness(site: &Id, robot: &Id, run_id: u64) -> String {
        format!("sitetrack/{site}/robot/{robot}/run/{run_id}")
    }

    /// All runs' liveliness tokens of a site.
    pub fn all_run_liveliness(site: &Id) -> String {
        format!("sitetrack/{site}/robot/*/run/*")
    }

    /// `(site, robot, run_id)` of a [`run_liveliness`] key.
    pub fn parse_run(key: &str) -> Option<(Id, Id, u64)> {
        let (site, robot) = parse(key)?;
        let rest = key.splitn(5, '/').nth(4)?;
        let run = rest.strip_prefix("run/")?;
        Some((site, robot, run.parse().ok()?))
    }

    /// `(site, robot)` of a `sitetrack/{site}/robot/{robot}[/...]` key.
    pub fn parse(key: &str) -> Option<(Id, Id)> {
        let mut parts = key.split('/');
        if parts.next()? != "sitetrack" {
            return None;
        }
        let site = Id::parse(parts.next()?)?;
        if parts.next()? != "robot" {
            return None;
        }
        let robot = Id::parse(parts.next()?)?;
        Some((site, robot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_liveliness_keys_round_trip() {
        let (s, r) = (Id::parse("site-a").unwrap(), Id::parse("bot1").unwrap());
        let k = keys::run_liveliness(&s, &r, 42);
        assert_eq!(k, "sitetrack/site-a/robot/bot1/run/42");
        assert_eq!(keys::parse_run(&k), Some((s.clone(), r.clone(), 42)));
        assert_eq!(keys::parse_run("sitetrack/site-a/robot/bot1"), None);
        assert_eq!(keys::parse_run("sitetrack/site-a/robot/bot1/run/x"), None);
    }

    #[test]
    fn panorama_thumbnails_round_trip_and_bad_ones_are_refused() {
        let (s, r) = (Id::parse("site-a").unwrap(), Id::parse("bot1").unwrap());
        assert_eq!(keys::panorama(&s, &r), "sitetrack/site-a/robot/bot1/panorama");
        assert_eq!(keys::parse(&keys::panorama(&s, &r)), Some((s.clone(), r.clone())));
        let t = PanoramaThumbnail {
            site_id: s,
            robot_id: r,
            stamp_ns: 7,
            width: 480,
            height: 160,
            jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
            boxes: vec![ThumbnailBox { u_min: 470.0, u_max: 490.0, top: 20.0, bottom: 90.0, label: Label::Person, score: 0.8 }],
        };
        assert_eq!(PanoramaThumbnail::decode(&t.encode()).unwrap(), t);
        let bad = |f: &dyn Fn(&mut pb::PanoramaThumbnail)| {
            let mut p = pb::PanoramaThumbnail::from(&t);
            f(&mut p);
            PanoramaThumbnail::decode(&p.encode_to_vec())
        };
        assert!(matches!(bad(&|p| p.width = 0), Err(WireError::Invalid(_))));
        assert!(matches!(bad(&|p| p.jpeg = b"GIF89a".to_vec()), Err(WireError::Invalid(_))));
        assert!(matches!(bad(&|p| p.jpeg = vec![0xff; MAX_THUMBNAIL_JPEG_BYTES + 1]), Err(WireError::Invalid(_))));
        assert!(matches!(bad(&|p| p.boxes[0].top = f64::NAN), Err(WireError::NonFinite(_))));
        assert!(matches!(bad(&|p| p.boxes[0].label = 99), Err(WireError::UnknownEnum { .. })));
        assert!(matches!(bad(&|p| p.robot_id = "Bot 1".into()), Err(WireError::InvalidId { .. })));
        assert!(PanoramaThumbnail::decode(b"\xff\xff\xff").is_err());
    }

    fn frame() -> TrackFrame {
        TrackFrame {
            site_id: Id::parse("site-a").unwrap(),
            robot_id: Id::parse("spot_1").unwrap(),
            seq: 42,
            stamp_ns: 1_780_300_800_123_000_000,
            robot_pose: Pose { position: [1.0, 2.0, 0.45], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
            map_frame_id: "map".into(),
            tracks: vec![Track {
                track_id: 7,
                label: Label::Person,
                label_confidence: 0.75,
                position: [3.5, -1.25],
                velocity: [0.5, 0.0],
                half_width: 0.3,
                motion_state: MotionState::Moving,
                life: 10,
                position_covariance: [0.02, 0.001, 0.03],
                lidar_support: true,
                camera_support: false,
            }],
            run_id: 1_780_300_700_000_000_000,
        }
    }

    fn status() -> RobotStatus {
        RobotStatus {
            site_id: Id::parse("site-a").unwrap(),
            robot_id: Id::parse("spot_1").unwrap(),
            stamp_ns: 5,
            robot_pose: Pose {
                position: [0.0, 0.0, 0.0],
                rotation_xyzw: [0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2],
            },
            map_frame_id: "map".into(),
            frame_rate_hz: 9.9,
            latencies: vec![StageLatency { stage: "total".into(), mean_ms: 0.03, max_ms: 0.1 }],
            counters: InputCounters { frames_processed: 100, points_non_finite: 3, ..InputCounters::default() },
            agent_version: "0.1.0".into(),
            last_seq: 99,
            run_id: 3,
        }
    }

    #[test]
    fn track_frame_round_trips() {
        let f = frame();
        assert_eq!(TrackFrame::decode(&f.encode()), Ok(f));
    }

    #[test]
    fn robot_status_round_trips() {
        let s = status();
        let back = RobotStatus::decode(&s.encode()).unwrap();
        assert_eq!(back, s);
        assert!((back.robot_pose.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn truncated_and_garbage_payloads_are_errors() {
        let bytes = frame().encode();
        for cut in 1..bytes.len() {
            // Every strict prefix either fails to decode or fails validation, never panics.
            if let Ok(f) = TrackFrame::decode(&bytes[..cut]) {
                assert_ne!(f, frame(), "prefix of {cut} bytes decoded to the whole frame");
            }
        }
        assert!(matches!(TrackFrame::decode(&[0xff, 0xff, 0xff, 0xff, 0x0f]), Err(WireError::Decode(_))));
        assert!(matches!(RobotStatus::decode(b"\x0a\x05hello-world"), Err(WireError::Decode(_))));
        // A stream of pseudo-random bytes never panics.
        let mut x = 0x2545f4914f6cdd1du64;
        for _ in 0..2000 {
            let len = (x % 64) as usize;
            let buf: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            let _ = TrackFrame::decode(&buf);
            let _ = RobotStatus::decode(&buf);
        }
    }

    #[test]
    fn missing_fields_and_bad_values_are_typed_errors() {
        let mut p = pb::TrackFrame::from(&frame());
        p.robot_pose = None;
        assert_eq!(TrackFrame::try_from(&p), Err(WireError::MissingField("track_frame.robot_pose")));
        let mut p = pb::TrackFrame::from(&frame());
        p.tracks[0].position = None;
        assert_eq!(TrackFrame::try_from(&p), Err(WireError::MissingField("track.position")));
        let mut p = pb::TrackFrame::from(&frame());
        p.robot_id = "Spot 1".into();
        assert!(matches!(TrackFrame::try_from(&p), Err(WireError::InvalidId { field: "track_frame.robot_id", .. })));
        let mut p = pb::TrackFrame::from(&frame());
        p.tracks[0].half_width = f64::NAN;
        assert_eq!(TrackFrame::try_from(&p), Err(WireError::NonFinite("track.half_width")));
        let mut p = pb::TrackFrame::from(&frame());
        p.tracks[0].label = 99;
        assert_eq!(TrackFrame::try_from(&p), Err(WireError::UnknownEnum { field: "track.label", value: 99 }));
        let mut p = pb::TrackFrame::from(&frame());
        p.robot_pose = Some(pb::Pose::default());
        assert_eq!(TrackFrame::try_from(&p), Err(WireError::ZeroQuaternion("pose")));
        let mut s = pb::RobotStatus::from(&status());
        s.counters = None;
        assert_eq!(RobotStatus::try_from(&s), Err(WireError::MissingField("robot_status.counters")));
    }

    fn safety() -> SafetyState {
        SafetyState {
            site_id: Id::parse("site-a").unwrap(),
            robot_id: Id::parse("spot_1").unwrap(),
            run_id: 9,
            seq: 41,
            stamp_ns: 1_700_000_000_000_000_000,
            level: SafetyLevel::Caution,
            reason: SafetyReason::TimeToContact,
            nearest_distance_m: Some(1.2),
            nearest_track_id: Some(7),
            nearest_position: [3.0, -1.5],
            time_to_contact_s: Some(2.5),
            speed_limit_mps: 0.4,
            robot_speed_mps: 0.3,
            persons_in_caution: 1,
        }
    }

    #[test]
    fn safety_state_round_trips_and_checks_its_fields() {
        let s = safety();
        assert_eq!(SafetyState::decode(&s.encode()), Ok(s.clone()));
        let none = SafetyState { nearest_distance_m: None, nearest_track_id: None, time_to_contact_s: None, ..s.clone() };
        assert_eq!(SafetyState::decode(&none.encode()), Ok(none), "absent stays absent, not zero");
        let mut p = pb::SafetyState::from(&s);
        p.level = 0;
        assert_eq!(SafetyState::try_from(&p), Err(WireError::MissingField("safety_state.level")));
        let mut p = pb::SafetyState::from(&s);
        p.reason = 42;
        assert_eq!(SafetyState::try_from(&p), Err(WireError::UnknownEnum { field: "safety_state.reason", value: 42 }));
        let mut p = pb::SafetyState::from(&s);
        p.time_to_contact_s = Some(f64::INFINITY);
        assert_eq!(SafetyState::try_from(&p), Err(WireError::NonFinite("safety_state.time_to_contact_s")));
        let bytes = s.encode();
        for cut in 1..bytes.len() {
            if let Ok(d) = SafetyState::decode(&bytes[..cut]) {
                assert_ne!(d, s, "prefix of {cut} bytes decoded to the whole state");
            }
        }
        assert!(SafetyLevel::Stop > SafetyLevel::Caution && SafetyLevel::Caution > SafetyLevel::Clear);
    }

    #[test]
    fn keys_follow_the_contract() {
        let (s, r) = (Id::parse("site-a").unwrap(), Id::parse("spot_1").unwrap());
        assert_eq!(keys::tracks(&s, &r), "sitetrack/site-a/robot/spot_1/tracks");
        assert_eq!(keys::safety(&s, &r), "sitetrack/site-a/robot/spot_1/safety");
        assert_eq!(keys::parse(&keys::safety(&s, &r)), Some((s.clone(), r.clone())));
        assert_eq!(keys::parse("sitetrack/site-a/robot/spot_1/tracks"), Some((s.clone(), r.clone())));
        assert_eq!(keys::parse("sitetrack/site-a/robot/spot_1"), Some((s, r)));
        assert_eq!(keys::parse("sitetrack/Site/robot/x/tracks"), None);
        assert_eq!(keys::parse("other/site-a/robot/x"), None);
        assert!(Id::parse(&"a".repeat(65)).is_none());
        assert!(Id::parse("").is_none());
    }
}
