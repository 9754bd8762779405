//! The JSON shapes of the API (documented in the OpenAPI document) and their
//! conversions from the server's types.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::params::rfc3339;
use crate::fusion::SiteTrack;
use crate::ingest::RobotView;
use crate::metrics::Metrics;
use crate::store::SafetyRecord;
use crate::store::{AlertAction, StoredAlert};
use sitetrack_proto::Id;
use sitetrack_site::{Shift, Weekday, Zone, ZoneKind};

/// A fused site-level track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SiteTrackJson {
    /// Site track id: stable while the track lives, never given to another worker (an
    /// ended track's id may live again for the same worker).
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

/// A site whose history this server serves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SiteJson {
    /// The site.
    pub site_id: String,
    /// This server's own site: its live endpoints, robots and changes are here. The others
    /// share its PostgreSQL: their history, alerts, reports and heatmap are served with
    /// `site=`, their live data by their own servers.
    pub served_here: bool,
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
    /// Its latest on-board safety state (none received yet: absent).
    pub safety: Option<SafetyJson>,
    /// Times its safety level went to `stop` since the server started.
    pub stops: u64,
    /// The online estimate of its map-to-site offset relative to its transform (absent
    /// before it has shared a worker with another robot).
    pub offset: Option<OffsetJson>,
    /// The map-to-site transform in effect: the one set for its current run, or the
    /// configured one.
    pub transform: Option<RobotTransformJson>,
}

/// Where a robot's map frame sits in the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RobotTransformJson {
    /// The map origin's site x, m.
    pub x_m: f64,
    /// Its site y, m.
    pub y_m: f64,
    /// The map's heading in the site, degrees.
    pub yaw_deg: f64,
    /// The run it was set for (`PUT /robots/{id}/transform`); absent: the configured one.
    pub run_id: Option<u64>,
}

/// `PUT /robots/{id}/transform`'s body: where the robot's map frame sits in the site for
/// its current run (FAST-LIO and most SLAM start a new map frame on every run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TransformJson {
    /// The map origin's site x, m.
    pub x_m: f64,
    /// Its site y, m.
    pub y_m: f64,
    /// The map's heading in the site, degrees.
    pub yaw_deg: f64,
}

/// A transform set for a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunTransformJson {
    /// The robot.
    pub robot_id: String,
    /// The run it applies to (the next run goes back to the configured transform).
    pub run_id: u64,
    /// The map origin's site x, m.
    pub x_m: f64,
    /// Its site y, m.
    pub y_m: f64,
    /// The map's heading in the site, degrees.
    pub yaw_deg: f64,
    /// Who set it (the token's user).
    pub set_by: String,
    /// When, RFC 3339.
    pub set_at: String,
}

/// A robot's online map-to-site offset estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OffsetJson {
    /// Enough evidence: the correction is applied to its tracks and pose.
    pub observable: bool,
    /// The correction's shift where the robot started its run, site frame, m.
    pub shift_m: [f64; 2],
    /// Its heading correction, degrees.
    pub heading_deg: f64,
    /// Where the shift is measured (the robot's first site position of the run), m.
    pub centre_m: [f64; 2],
    /// Pairs' worth of evidence (two robots' tracks of one worker at one stamp).
    pub pairs: f64,
    /// Spread of its shared positions, rms m.
    pub spread_m: f64,
    /// The robot is an anchor (`calibration.anchors`, a surveyed transform): the site
    /// frame is its own.
    #[serde(default)]
    pub anchor: bool,
}

/// A robot's on-board safety state (advisory; computed on the robot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SafetyJson {
    /// `clear`, `caution` or `stop`.
    pub level: String,
    /// What set it: `none`, `distance`, `time_to_contact`, `moving_object`,
    /// `camera_person`, `input_fault`, `warmup`, `hold`.
    pub reason: String,
    /// Since when the level holds, RFC 3339 (the robot's clock).
    pub since: String,
    /// The scan's stamp, ns since the UNIX epoch (the robot's clock).
    pub stamp_ns: i64,
    /// The nearest person's body to the robot's footprint, m.
    pub nearest_distance_m: Option<f64>,
    /// The shortest time to contact, s.
    pub time_to_contact_s: Option<f64>,
    /// The speed limit, m/s.
    pub speed_limit_mps: f64,
    /// The robot's speed, m/s.
    pub robot_speed_mps: f64,
    /// Persons within the caution distance.
    pub persons_in_caution: u32,
}

/// One stored change of a robot's safety level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SafetyChangeJson {
    /// The robot.
    pub robot_id: String,
    /// Its agent run.
    pub run_id: u64,
    /// When, RFC 3339 (the robot's clock).
    pub time: String,
    /// When, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// The new level.
    pub level: String,
    /// What set it.
    pub reason: String,
    /// The nearest person's body to the footprint, m.
    pub nearest_distance_m: Option<f64>,
}

/// Per robot over a time range: stops and time per level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SafetyRobotJson {
    /// The robot.
    pub robot_id: String,
    /// Changes into `stop` in the range.
    pub stops: u64,
    /// Seconds in `stop` within the range (from the changes; a level held until the next
    /// change of the robot or the range's end).
    pub stop_s: f64,
    /// Seconds in `caution` within the range.
    pub caution_s: f64,
}

/// `GET /safety`: the safety report of a time range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SafetyReportJson {
    /// Start of the range, RFC 3339.
    pub from: String,
    /// End of the range, RFC 3339.
    pub to: String,
    /// Per robot with a change in the range.
    pub robots: Vec<SafetyRobotJson>,
    /// The changes, oldest first.
    pub changes: Vec<SafetyChangeJson>,
    /// More changes than `limit` fell in the range (the figures cover the first `limit`).
    pub truncated: bool,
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
        safety: r.safety.map(|s| SafetyJson {
            level: s.level.as_str().into(),
            reason: s.reason.as_str().into(),
            since: rfc3339(s.since_ns),
            stamp_ns: s.stamp_ns,
            nearest_distance_m: s.nearest_distance_m,
            time_to_contact_s: s.time_to_contact_s,
            speed_limit_mps: s.speed_limit_mps,
            robot_speed_mps: s.robot_speed_mps,
            persons_in_caution: s.persons_in_caution,
        }),
        stops: r.stops,
        offset: r.offset.map(|o| OffsetJson {
            observable: o.observable,
            shift_m: [o.correction.shift.x, o.correction.shift.y],
            heading_deg: o.correction.theta_rad.to_degrees(),
            centre_m: [o.correction.centre.x, o.correction.centre.y],
            pairs: o.pairs,
            spread_m: o.spread_m,
            anchor: o.anchor,
        }),
        transform: r.transform.map(|([x, y, yaw], run_id)| RobotTransformJson { x_m: x, y_m: y, yaw_deg: yaw.to_degrees(), run_id }),
    }
}

/// The safety report of `changes` (oldest first) over `[from_ns, to_ns]`.
pub fn safety_report(changes: &[SafetyRecord], from_ns: i64, to_ns: i64, truncated: bool) -> SafetyReportJson {
    let mut per: std::collections::BTreeMap<&str, (u64, f64, f64)> = std::collections::BTreeMap::new();
    for (k, c) in changes.iter().enumerate() {
        let end = changes[k + 1..].iter().find(|n| n.robot_id == c.robot_id).map_or(to_ns, |n| n.stamp_ns);
        let held_s = (end.min(to_ns) - c.stamp_ns).max(0) as f64 * 1e-9;
        let e = per.entry(c.robot_id.as_str()).or_default();
        match c.level {
            sitetrack_proto::SafetyLevel::Stop => {
                e.0 += 1;
                e.1 += held_s;
            }
            sitetrack_proto::SafetyLevel::Caution => e.2 += held_s,
            sitetrack_proto::SafetyLevel::Clear => {}
        }
    }
    SafetyReportJson {
        from: rfc3339(from_ns),
        to: rfc3339(to_ns),
        robots: per
            .into_iter()
            .map(|(robot, (stops, stop_s, caution_s))| SafetyRobotJson { robot_id: robot.into(), stops, stop_s, caution_s })
            .collect(),
        changes: changes
            .iter()
            .map(|c| SafetyChangeJson {
                robot_id: c.robot_id.to_string(),
                run_id: c.run_id,
                time: rfc3339(c.stamp_ns),
                stamp_ns: c.stamp_ns,
                level: c.level.as_str().into(),
                reason: c.reason.as_str().into(),
                nearest_distance_m: c.nearest_distance_m,
            })
            .collect(),
        truncated,
    }
}

/// An alert: `proximity` (a worker closer to a robot than `alerts.distance_m`),
/// `intrusion` (a worker in an exclusion zone for its dwell time) or `zone_proximity` (a
/// worker in a zone closer to a robot than the zone's `robot_distance_m`), with what
/// people did about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertJson {
    /// The alert's id (for acknowledging and resolving it, and the webhooks' events).
    pub id: String,
    /// `proximity`, `intrusion`, `zone_proximity`.
    pub kind: String,
    /// Site track in the alert.
    pub track_id: u64,
    /// Robot in the alert (none for an intrusion).
    pub robot_id: Option<String>,
    /// Zone of the alert (intrusion, zone proximity).
    pub zone_id: Option<String>,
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
    /// Closest distance to the robot while the alert lasted (so far), m (none for an
    /// intrusion).
    pub min_distance_m: Option<f64>,
    /// Worker's site-frame position at the closest distance (an intrusion: when it was
    /// raised), m.
    pub x: f64,
    /// Site-frame y of that position, metres.
    pub y: f64,
    /// Why it ended when its end was not seen (`server restart`), else absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end_reason: Option<String>,
    /// `open`, `acknowledged` or `resolved`.
    pub state: String,
    /// Who acknowledged it, when, and what they wrote.
    pub acknowledged: Option<AlertActionJson>,
    /// Who resolved it, when, and what they wrote.
    pub resolved: Option<AlertActionJson>,
}

/// An acknowledgement or a resolution of an alert.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertActionJson {
    /// The token's user.
    pub by: String,
    /// When, RFC 3339.
    pub at: String,
    /// What they wrote.
    pub comment: String,
}

impl From<&AlertAction> for AlertActionJson {
    fn from(a: &AlertAction) -> Self {
        Self { by: a.user.clone(), at: rfc3339(a.at_ns), comment: a.comment.clone() }
    }
}

impl From<&StoredAlert> for AlertJson {
    fn from(s: &StoredAlert) -> Self {
        let a = &s.alert;
        let state = if s.resolved.is_some() {
            "resolved"
        } else if s.acknowledged.is_some() {
            "acknowledged"
        } else {
            "open"
        };
        Self {
            id: a.id(),
            kind: a.kind.as_str().into(),
            track_id: a.track_id,
            robot_id: a.robot_id.as_ref().map(ToString::to_string),
            zone_id: a.zone_id.as_ref().map(ToString::to_string),
            active: a.ended_ns.is_none(),
            started: rfc3339(a.started_ns),
            started_ns: a.started_ns,
            ended: a.ended_ns.map(rfc3339),
            ended_ns: a.ended_ns,
            min_distance_m: a.min_distance_m,
            x: a.position[0],
            y: a.position[1],
            end_reason: a.end_reason.clone(),
            state: state.into(),
            acknowledged: s.acknowledged.as_ref().map(AlertActionJson::from),
            resolved: s.resolved.as_ref().map(AlertActionJson::from),
        }
    }
}

/// What a user writes when acknowledging or resolving an alert.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AlertCommentJson {
    /// Up to 1,000 characters (may be empty).
    #[serde(default)]
    pub comment: String,
}

/// A shift of a zone's schedule, in the site's local time (`zones.time_zone`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ShiftJson {
    /// Days it starts on, `mon` to `sun`; empty or absent: every day.
    #[serde(default)]
    #[schema(value_type = Vec<String>)]
    pub days: Vec<Weekday>,
    /// Start, `HH:MM`.
    pub start: String,
    /// End, `HH:MM` (`24:00` allowed); at or before the start: on the next day.
    pub end: String,
}

/// A zone as a client sets it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ZoneSpecJson {
    /// For people, 1-100 characters.
    pub name: String,
    /// `exclusion` (intrusion alerts), `caution`, `work_area`.
    #[schema(value_type = String)]
    pub kind: ZoneKind,
    /// Outline in site metres, `[[x, y], ...]`: 3-1000 vertices (a closing vertex equal
    /// to the first is dropped).
    pub polygon: Vec<[f64; 2]>,
    /// An exclusion zone raises an intrusion when a person is inside this long, s.
    #[serde(default)]
    pub dwell_s: f64,
    /// A person inside closer than this to a robot raises a zone-proximity alert, m.
    #[serde(default)]
    pub robot_distance_m: Option<f64>,
    /// When the zone is active; empty or absent: always.
    #[serde(default)]
    pub schedule: Vec<ShiftJson>,
}

impl ZoneSpecJson {
    /// The zone, checked.
    pub fn to_zone(&self, id: Id) -> Result<Zone, String> {
        let schedule = self.schedule.iter().map(|s| Shift::parse(s.days.clone(), &s.start, &s.end)).collect::<Result<Vec<_>, _>>()?;
        Zone::new(id, &self.name, self.kind, self.polygon.clone(), self.dwell_s, self.robot_distance_m, schedule)
    }
}

/// A zone as served.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ZoneJson {
    /// Its id.
    pub id: String,
    /// Its definition.
    #[serde(flatten)]
    pub spec: ZoneSpecJson,
    /// Who set it.
    pub set_by: String,
    /// When, RFC 3339.
    pub set_at: String,
    /// Muted (raises no new alert) until then, RFC 3339; absent when not muted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub muted_until: Option<String>,
    /// Who muted it and why, while muted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub muted_by: Option<String>,
    /// The mute's comment, while muted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mute_comment: Option<String>,
}

/// A zone's mute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MuteJson {
    /// For how long, minutes (1-10080, a week).
    pub minutes: f64,
    /// Why (up to 1,000 characters).
    #[serde(default)]
    pub comment: String,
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
    /// How far from an online robot workers are found, metres (`http.monitored_range_m`):
    /// beyond every robot's, the dashboard shades the map "not monitored".
    #[serde(default)]
    pub monitored_range_m: f64,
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
    /// The site track it was merged into (the same worker; followed to the survivor),
    /// whose history goes on from the merge.
    pub merged_into: Option<u64>,
    /// Site tracks merged into this one.
    pub merged_from: Vec<u64>,
    /// Its updates, oldest first.
    pub points: Vec<SiteTrackJson>,
}

/// Where each robot was at an instant: its latest stored pose before it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RobotPosesJson {
    /// The instant asked for, RFC 3339.
    pub at: String,
    /// One per robot with a pose within the window, by robot id.
    pub robots: Vec<RobotPoseJson>,
}

/// A robot's stored pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RobotPoseJson {
    /// The robot.
    pub robot_id: String,
    /// The stamp of the frame it is from, RFC 3339...
    pub stamp: String,
    /// ...and in ns since the epoch.
    pub stamp_ns: i64,
    /// The pose in the site frame.
    pub pose: PoseJson,
}

/// A reference point of a plan image: a pixel and where it lies in the site.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanImagePointJson {
    /// `[u, v]`: pixels from the image's top-left corner, u right, v down.
    pub pixel: [f64; 2],
    /// `[x, y]`: site metres.
    pub site: [f64; 2],
}

/// `PUT /site/plan/image`: a PNG or JPEG of the site and two reference points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanImageUploadJson {
    /// `image/png` or `image/jpeg`.
    pub media_type: String,
    /// The file, base64 (standard alphabet, padded); the whole request at most 2 MB.
    pub data_base64: String,
    /// Exactly two reference points.
    pub points: Vec<PlanImagePointJson>,
}

/// The plan image's placement (the image itself: `GET /site/plan/image/data`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanImageJson {
    /// `image/png` or `image/jpeg`.
    pub media_type: String,
    /// Size in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The file's size, bytes.
    pub bytes: usize,
    /// The two reference points it was placed by.
    pub points: Vec<PlanImagePointJson>,
    /// `[ar, ai, bx, by]`: pixel `(u, v)` lies at site `x = ar u + ai v + bx`,
    /// `y = ai u - ar v + by`.
    pub site_from_pixel: [f64; 4],
    /// Metres per pixel.
    pub metres_per_pixel: f64,
    /// Who set it (the token's user).
    pub set_by: String,
    /// When, RFC 3339.
    pub set_at: String,
}

/// The site plan: a GeoJSON FeatureCollection in site coordinates (metres, x right, y up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SitePlanJson {
    /// The FeatureCollection as it was set (lines: walls and edges, polygons: areas; the
    /// dashboard reads `properties.kind` and `properties.name`).
    #[schema(value_type = Object)]
    pub plan: serde_json::Value,
    /// Features in it.
    pub features: usize,
    /// Positions over all its geometries.
    pub vertices: usize,
    /// Who set it (the token's user).
    pub set_by: String,
    /// When, RFC 3339.
    pub set_at: String,
}

/// A robot's latest camera thumbnail: its panorama, scaled, with the detector's boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PanoramaJson {
    /// The robot.
    pub robot_id: String,
    /// The image's stamp, RFC 3339...
    pub stamp: String,
    /// ...and in ns since the epoch.
    pub stamp_ns: i64,
    /// Width of the image, pixels.
    pub width: u32,
    /// Height of the image, pixels.
    pub height: u32,
    /// The JPEG, base64.
    pub jpeg_base64: String,
    /// The detector's boxes, in the image's pixels.
    pub boxes: Vec<PanoramaBoxJson>,
}

/// A box on a [`PanoramaJson`] image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PanoramaBoxJson {
    /// Left edge, pixels.
    pub u_min: f64,
    /// Right edge, pixels (past the width for a box over the panorama's seam).
    pub u_max: f64,
    /// Top row, pixels.
    pub top: f64,
    /// Bottom row, pixels.
    pub bottom: f64,
    /// `person`, `vehicle`, `other` or `unknown`.
    pub label: String,
    /// The detector's score.
    pub score: f32,
}
