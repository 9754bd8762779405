//! The JSON shapes of the API (documented in the OpenAPI document) and their
//! conversions from the server's types.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::params::rfc3339;
use crate::alerts::Alert;
use crate::fusion::SiteTrack;
use crate::ingest::RobotView;
use crate::metrics::Metrics;

/// A fused site-level track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SiteTrackJson {
    /// Site track id: stable while the track lives, never reused.
    pub id: u64,
    /// `person`, `unknown`, `vehicle`, `other`.
    pub label: String,
    /// Share of the label's votes.
    pub confidence: f32,
    /// Site-frame position, m.
    pub x: f64,
    /// Site-frame y, metres.
    pub y: f64,
    /// Site-frame velocity, m/s.
    pub vx: f64,
    /// Site-frame velocity along y, m/s.
    pub vy: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// `moving` or `stationary`.
    pub state: String,
    /// Half-width of the body, metres.
    pub half_width_m: f64,
    /// Position covariance xx, xy, yy, m^2.
    pub covariance: [f64; 3],
    /// Robots whose tracks are fused into this one.
    pub robots: Vec<String>,
    /// Stamp of the estimate, RFC 3339.
    pub stamp: String,
    /// Stamp of the estimate, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// When the track started, RFC 3339.
    pub first_seen: String,
}

impl From<&SiteTrack> for SiteTrackJson {
    fn from(t: &SiteTrack) -> Self {
        Self {
            id: t.id,
            label: t.label.as_str().into(),
            confidence: t.confidence,
            x: t.position.x,
            y: t.position.y,
            vx: t.velocity.x,
            vy: t.velocity.y,
            speed_mps: t.velocity.norm(),
            state: t.state.as_str().into(),
            half_width_m: t.half_width,
            covariance: [t.covariance[(0, 0)], t.covariance[(0, 1)], t.covariance[(1, 1)]],
            robots: t.robots.iter().map(|r| r.to_string()).collect(),
            stamp: rfc3339(t.stamp_ns),
            stamp_ns: t.stamp_ns,
            first_seen: rfc3339(t.first_seen_ns),
        }
    }
}

/// A robot pose in the site frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PoseJson {
    /// Site-frame x, metres.
    pub x: f64,
    /// Site-frame y, metres.
    pub y: f64,
    /// Heading, radians, counter-clockwise from x.
    pub yaw_rad: f64,
}

/// One robot of the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RobotJson {
    /// The robot.
    pub robot_id: String,
    /// `online`, `stale` (token up, silent) or `offline`.
    pub state: String,
    /// Its liveliness token is up and it sent frames recently.
    pub online: bool,
    /// Has a map->site transform in the configuration.
    pub configured: bool,
    /// Last frame received, RFC 3339.
    pub last_seen: Option<String>,
    /// Last frame received, ns since the UNIX epoch.
    pub last_seen_ns: Option<i64>,
    /// Last pose in the site frame.
    pub pose: Option<PoseJson>,
    /// Frames per second the agent reported.
    pub frame_rate_hz: Option<f64>,
    /// Scan stamp to arrival at the server, ms (exponential average).
    pub latency_ms: Option<f64>,
    /// The agent's processing time per frame, ms.
    pub pipeline_ms: Option<f64>,
    /// Agent run of the last frame.
    pub run_id: Option<u64>,
    /// Seq of the last frame.
    pub last_seq: Option<u64>,
    /// The agent's version.
    pub agent_version: Option<String>,
    /// Frames received.
    pub frames_in: u64,
    /// Frames recovered from the robot's cache.
    pub frames_recovered: u64,
    /// Frames lost (seq holes not filled).
    pub seq_gap_frames: u64,
    /// How far the robot's stamps lag the server's clock (transport delay included), ms;
    /// negative: its clock is ahead.
    pub clock_offset_ms: Option<f64>,
    /// Its stamps are moved into server time (its clock is off past the tolerance).
    pub clock_corrected: bool,
}

/// JSON of a robot as the API shows it at `now_ns`.
pub fn robot_json(r: &RobotView, metrics: &Metrics, now_ns: i64, stale_after: std::time::Duration) -> RobotJson {
    let presence = r.presence(now_ns, stale_after);
    let c = metrics.robot_counters(r.robot_id.as_str());
    RobotJson {
        robot_id: r.robot_id.to_string(),
        state: presence.as_str().into(),
        online: presence == crate::ingest::Presence::Online,
        configured: r.configured,
        last_seen: r.last_seen_ns.map(rfc3339),
        last_seen_ns: r.last_seen_ns,
        pose: r.pose_site.map(|[x, y, yaw_rad]| PoseJson { x, y, yaw_rad }),
        frame_rate_hz: r.frame_rate_hz,
        latency_ms: r.latency_ms,
        pipeline_ms: r.pipeline_ms,
        run_id: r.run_id,
        last_seq: r.last_seq,
        agent_version: r.agent_version.clone(),
        frames_in: c.frames_in,
        frames_recovered: c.frames_recovered,
        seq_gap_frames: c.seq_gap_frames,
        clock_offset_ms: r.clock_offset_ms,
        clock_corrected: r.clock_corrected,
    }
}

/// A proximity alert: a worker closer to a robot than the configured distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertJson {
    /// Site track in the alert.
    pub track_id: u64,
    /// Robot in the alert.
    pub robot_id: String,
    /// Whether the alert is still on.
    pub active: bool,
    /// When it started, RFC 3339.
    pub started: String,
    /// When it started, ns since the UNIX epoch.
    pub started_ns: i64,
    /// When it ended, RFC 3339.
    pub ended: Option<String>,
    /// When it ended, ns since the UNIX epoch.
    pub ended_ns: Option<i64>,
    /// Closest distance while the alert lasted (so far), m.
    pub min_distance_m: f64,
    /// Worker's site-frame position at the closest distance, m.
    pub x: f64,
    /// Site-frame y of the closest approach, metres.
    pub y: f64,
    /// Why it ended when its end was not seen (`server restart`), else absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end_reason: Option<String>,
}

impl From<&Alert> for AlertJson {
    fn from(a: &Alert) -> Self {
        Self {
            track_id: a.track_id,
            robot_id: a.robot_id.to_string(),
            active: a.ended_ns.is_none(),
            started: rfc3339(a.started_ns),
            started_ns: a.started_ns,
            ended: a.ended_ns.map(rfc3339),
            ended_ns: a.ended_ns,
            min_distance_m: a.min_distance_m,
            x: a.position[0],
            y: a.position[1],
            end_reason: a.end_reason.clone(),
        }
    }
}

/// Site-track updates per cell over a time range (a presence heatmap).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct HeatmapJson {
    /// Cell edge, metres.
    pub cell_m: f64,
    /// Site-frame corner of cell (0, 0): `[x, y]`, m.
    pub origin: [f64; 2],
    /// Cells along x.
    pub cols: usize,
    /// Cells along y.
    pub rows: usize,
    /// Row-major counts, `rows * cols`, row 0 at `origin.y`.
    pub counts: Vec<u64>,
    /// The largest count.
    pub max: u64,
}

/// `GET /health`.
#[derive(Debug, Serialize, ToSchema)]
pub struct HealthJson {
    /// `ok`, or `degraded` when not ready (the reasons say why).
    pub status: String,
    /// The site served.
    pub site_id: String,
    /// The server's version.
    pub version: String,
    /// Rows stored since the start.
    pub stored_rows: u64,
    /// Why the server is not ready (as `/health/ready`); empty when it is.
    #[serde(default)]
    pub reasons: Vec<String>,
}

/// `GET /health/live` and `/health/ready`.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ProbeJson {
    /// `live` / `ready`, or `not live` / `not ready`.
    pub status: String,
    /// What is wrong; empty when nothing is.
    pub reasons: Vec<String>,
}

/// `GET /tracks/live`.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct LiveTracksJson {
    /// The site served.
    pub site_id: String,
    /// Server time of the answer.
    pub now: String,
    /// The live site tracks.
    pub tracks: Vec<SiteTrackJson>,
}

/// `GET /tracks`: one page.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TrackPageJson {
    /// Site-track updates, oldest first.
    pub items: Vec<SiteTrackJson>,
    /// Pass as `cursor` for the next page; absent on the last page.
    pub next_cursor: Option<String>,
}

/// `GET /tracks/{id}`.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TrajectoryJson {
    /// The site track.
    pub id: u64,
    /// Its updates, oldest first.
    pub points: Vec<SiteTrackJson>,
}
