//! Ingest: the checks and bookkeeping between a Zenoh sample and the store, without
//! any networking (the Zenoh adapter feeds it; tests call it directly).
//!
//! A TrackFrame is taken when it decodes, names this site, its key names the same
//! site and robot as its payload, and its robot has a map->site transform (or unknown
//! robots are accepted). Rejections are counted by reason. Each robot run's `seq`
//! numbers are followed: a frame past the next expected one opens a hole; a later
//! frame that fills it is recovered; a hole still open after `gap_grace_ms` is counted
//! as gap frames; a frame seen before is a duplicate. Frames older than the fusion's
//! horizon, or older than the robot's newest fused frame, are stored but not fused live;
//! their tracks are backfilled into the site-track history under the site track their
//! robot track fed live (`ingest.backfill_history`).
//!
//! Each robot's clock offset is estimated from arrivals ([`ClockEstimator`]); past
//! `clock_tolerance_ms` its stamps are moved into server time before fusion and alerts
//! (the robot's own stamp is stored beside), so one robot's wrong clock cannot push the
//! site's time ahead of the others or keep itself behind the fusion horizon. Seqs and run
//! ids out of SQLite's range, run ids from the future and seq jumps faster than
//! `max_frame_rate_hz` are rejected as implausible; seq arithmetic saturates.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::{Isometry2, Matrix2, Point2, Vector2};
use sitetrack_proto::{self as wire, Id};

use crate::calibration::{CalibrationConfig, OffsetEstimate, SiteCalibration};
use crate::config::{IngestConfig, SiteFusionConfig};
use crate::fusion::{Contribution, FusionOutput, SiteFusion, SiteTrack};
use crate::metrics::{Metrics, Rejection};
use crate::nanos as ns;
use crate::records::{FrameRecord, ObservationRecord, ResumeState, RunTransformRecord, SafetyRecord};

/// What an [`Ingest`] is made from (the server builds it from its configuration).
#[derive(Debug, Clone, PartialEq)]
pub struct IngestSetup {
    /// This server's site.
    pub site: Id,
    /// Each configured robot's map->site transform.
    pub transforms: BTreeMap<Id, Isometry2<f64>>,
    /// Robots without a transform are taken in the site frame as they are.
    pub accept_unknown: bool,
    /// `[ingest]`.
    pub ingest: IngestConfig,
    /// `[fusion]`.
    pub fusion: SiteFusionConfig,
    /// `[calibration]`.
    pub calibration: CalibrationConfig,
}

/// What the server knows of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotView {
    /// The robot.
    pub robot_id: Id,
    /// It has a `[robots]` entry (a site-frame transform).
    pub configured: bool,
    /// Its liveliness token is up.
    pub token_alive: bool,
    /// Runs whose liveliness tokens are up (two or more: a conflict).
    pub live_runs: Vec<u64>,
    /// Wall-clock receive time of the robot's last frame or status, ns.
    pub last_seen_ns: Option<i64>,
    /// Stamp of its last frame, ns.
    pub last_stamp_ns: Option<i64>,
    /// x, y (m), yaw (rad) in the site frame.
    pub pose_site: Option<[f64; 3]>,
    /// Frames per second, from its status.
    pub frame_rate_hz: Option<f64>,
    /// Stamp-to-arrival latency, exponentially averaged, ms.
    pub latency_ms: Option<f64>,
    /// The agent's own processing time per frame (from its status), ms.
    pub pipeline_ms: Option<f64>,
    /// Agent run of the last frame.
    pub run_id: Option<u64>,
    /// Seq of the last frame.
    pub last_seq: Option<u64>,
    /// The agent's version, from its status.
    pub agent_version: Option<String>,
    /// How far the robot's stamps lag the server's clock (transport delay included),
    /// estimated from arrivals, ms; negative: the robot's clock is ahead.
    pub clock_offset_ms: Option<f64>,
    /// Its frames' stamps are moved into server time (the offset is past
    /// `ingest.clock_tolerance_ms`).
    pub clock_corrected: bool,
    /// Its latest on-board safety state.
    pub safety: Option<RobotSafety>,
    /// Times its safety level went to `stop` since this server started.
    pub stops: u64,
    /// The online estimate of its map-to-site offset (relative to its transform).
    pub offset: Option<OffsetEstimate>,
    /// The map-to-site transform in effect (x, y in m, yaw in rad), and the run it was set
    /// for (none: the configured one).
    pub transform: Option<([f64; 3], Option<u64>)>,
}

/// A robot's latest on-board safety state, as the server keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSafety {
    /// The agent run it came from.
    pub run_id: u64,
    /// The scan's stamp, ns (the robot's clock).
    pub stamp_ns: i64,
    /// When the server received it, ns.
    pub received_ns: i64,
    /// Clear, caution or stop.
    pub level: wire::SafetyLevel,
    /// What set it.
    pub reason: wire::SafetyReason,
    /// The stamp at which the level began, ns.
    pub since_ns: i64,
    /// The nearest person's body to the footprint, m.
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

/// Why a transform was not set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransformRefusal {
    /// Not finite, or absurdly far.
    Invalid,
    /// Not a robot of this site.
    UnknownRobot,
    /// The robot has sent no frame yet: there is no run to set it for.
    NoRun,
}

impl std::fmt::Display for TransformRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Invalid => "the transform must be finite, its position within 1e6 m",
            Self::UnknownRobot => "unknown robot",
            Self::NoRun => "the robot has no run yet: a transform is set for the run whose frames are coming",
        })
    }
}

/// Where a robot stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// Its liveliness token is up and it sent something recently.
    Online,
    /// Its token is up but it has been silent for `ingest.stale_after_ms`.
    Stale,
    /// No token.
    Offline,
    /// Two runs publish as this robot (a duplicate publisher, a replay beside the live
    /// robot): the older run's frames are taken, the newer one's refused.
    Conflict,
}

impl Presence {
    /// The lower-case word used in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Online => "online",
            Self::Stale => "stale",
            Self::Offline => "offline",
            Self::Conflict => "conflict",
        }
    }
}

impl RobotView {
    fn new(robot_id: Id, configured: bool) -> Self {
        Self {
            robot_id,
            configured,
            token_alive: false,
            live_runs: Vec::new(),
            last_seen_ns: None,
            last_stamp_ns: None,
            pose_site: None,
            frame_rate_hz: None,
            latency_ms: None,
            pipeline_ms: None,
            run_id: None,
            last_seq: None,
            agent_version: None,
            clock_offset_ms: None,
            clock_corrected: false,
            safety: None,
            stops: 0,
            offset: None,
            transform: None,
        }
    }

    /// Presence at `now_ns`: online, stale (token up, silent) or offline.
    pub fn presence(&self, now_ns: i64, stale_after: Duration) -> Presence {
        let recent = self.last_seen_ns.is_some_and(|t| now_ns.saturating_sub(t) <= ns(stale_after));
        if self.live_runs.len() > 1 {
            return Presence::Conflict;
        }
        match (self.token_alive, recent) {
            (false, _) => Presence::Offline,
            (true, true) => Presence::Online,
            (true, false) => Presence::Stale,
        }
    }
}

/// How a frame's seq relates to what came before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SeqOutcome {
    Next,
    FillsHole,
    Duplicate,
    /// At or below the highest seq stored before a restart: the store knows (it keeps
    /// a frame once), this process does not.
    BeforeRestart,
}

#[derive(Debug, Clone, Default)]
struct RunState {
    run_id: u64,
    highest: Option<u64>,
    /// Open holes: first missing seq -> (one past the last missing, when it opened ns).
    holes: BTreeMap<u64, (u64, i64)>,
    /// Newest stamp fused live.
    fused_stamp_ns: Option<i64>,
    /// Seqs below this were handled by an earlier process (resumed from the store).
    resumed_below: u64,
    /// Stamp of the highest seq, ns (plausibility of the next seq jump).
    highest_stamp_ns: Option<i64>,
    /// Frames missing just before the last accepted one, if it opened a hole.
    opened: u64,
}

/// The offset between a robot's clock and the server's, estimated from arrival times:
/// the third-smallest `received - stamp` of the frames received in the last `window`
/// (transport and processing only add to the offset; the third, so that one bogus stamp
/// does not move it). A frame far above the estimate (from a publisher's cache after an
/// outage) is left out; only when every frame has been that far for a whole window (the
/// robot's clock jumped back) does the estimate follow.
#[derive(Debug, Clone, Default)]
struct ClockEstimator {
    /// (received, delay), oldest first.
    samples: std::collections::VecDeque<(i64, i64)>,
    /// Since when every sample was out of band, and the least of them.
    out_of_band: Option<(i64, i64)>,
}

/// Samples below which every frame counts (no estimate to compare with yet).
const CLOCK_MIN_SAMPLES: usize = 3;

impl ClockEstimator {
    fn estimate(&self) -> Option<i64> {
        let mut d: Vec<i64> = self.samples.iter().map(|(_, d)| *d).collect();
        d.sort_unstable();
        d.get(CLOCK_MIN_SAMPLES.min(d.len()).checked_sub(1)?).copied()
    }

    /// Takes one frame's `received - stamp`; returns the estimate and how much arrival
    /// time its samples span.
    fn observe(&mut self, received_ns: i64, delay_ns: i64, window_ns: i64, band_ns: i64) -> (i64, i64) {
        // Old samples go, but a silent robot keeps its last few.
        while self.samples.len() > CLOCK_MIN_SAMPLES
            && self.samples.front().is_some_and(|(r, _)| *r < received_ns.saturating_sub(window_ns))
        {
            self.samples.pop_front();
        }
        let current = self.estimate();
        let in_band = self.samples.len() < CLOCK_MIN_SAMPLES || current.is_none_or(|e| delay_ns <= e.saturating_add(band_ns));
        if in_band {
            self.out_of_band = None;
            self.samples.push_back((received_ns, delay_ns));
        } else {
            let (since, least) = self.out_of_band.get_or_insert((received_ns, delay_ns));
            *least = (*least).min(delay_ns);
            if received_ns.saturating_sub(*since) >= window_ns {
                let (since, least) = (*since, *least);
                self.samples.clear();
                self.samples.extend([(since, least), (received_ns, least), (received_ns, delay_ns.max(least))]);
                self.out_of_band = None;
            }
        }
        let span = match (self.samples.front(), self.samples.back()) {
            (Some((a, _)), Some((b, _))) => b.saturating_sub(*a),
            _ => 0,
        };
        (self.estimate().unwrap_or(delay_ns), span)
    }
}

impl RunState {
    fn accept(&mut self, seq: u64, now_ns: i64) -> SeqOutcome {
        let next = self.highest.map_or(0, |h| h.saturating_add(1));
        self.opened = 0;
        if seq >= next {
            if seq > next {
                self.holes.insert(next, (seq, now_ns));
                self.opened = seq - next;
            }
            self.highest = Some(seq);
            return SeqOutcome::Next;
        }
        let hole = self.holes.range(..=seq).next_back().map(|(s, (e, t))| (*s, *e, *t));
        match hole {
            Some((start, end, opened)) if seq < end => {
                self.holes.remove(&start);
                if start < seq {
                    self.holes.insert(start, (seq, opened));
                }
                if seq.saturating_add(1) < end {
                    self.holes.insert(seq + 1, (end, opened));
                }
                SeqOutcome::FillsHole
            }
            _ if seq < self.resumed_below => SeqOutcome::BeforeRestart,
            _ => SeqOutcome::Duplicate,
        }
    }

    /// Closes holes older than `grace_ns`; returns the frames they held.
    fn expire(&mut self, now_ns: i64, grace_ns: i64) -> u64 {
        let old: Vec<u64> = self.holes.iter().filter(|(_, (_, t))| now_ns.saturating_sub(*t) >= grace_ns).map(|(s, _)| *s).collect();
        old.iter().filter_map(|s| self.holes.remove(s).map(|(e, _)| e - s)).sum()
    }

    fn open_hole_frames(&self) -> u64 {
        self.holes.iter().map(|(s, (e, _))| e - s).sum()
    }
}

/// A frame taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Accepted {
    /// Fused into the live site tracks and stored.
    /// A frame fused live.
    Live {
        /// What to store.
        record: FrameRecord,
        /// What it did to the site tracks.
        fusion: FusionOutput,
    },
    /// Stored only: it came too late to fuse.
    /// A frame too old to fuse live: stored only.
    Late {
        /// What to store.
        record: FrameRecord,
    },
    /// Received before: nothing to do.
    Duplicate,
}

/// The site track a robot track fed (for backfilling late frames into history).
#[derive(Debug, Clone, Copy)]
struct Binding {
    site_track_id: u64,
    first_seen_ns: i64,
    /// Wall-clock time it was last used, ns.
    used_ns: i64,
}

/// A robot track before the online correction: id, site position, site velocity.
type Uncorrected = (u64, Vector2<f64>, Vector2<f64>);

/// The ingest state of one site.
#[derive(Debug)]
pub struct Ingest {
    site: Id,
    transforms: BTreeMap<Id, Isometry2<f64>>,
    accept_unknown: bool,
    config: IngestConfig,
    fusion: SiteFusion,
    runs: HashMap<Id, RunState>,
    clocks: HashMap<Id, ClockEstimator>,
    robots: BTreeMap<Id, RobotView>,
    /// (robot, run, robot track) -> the site track it fed.
    bindings: HashMap<(Id, u64, u64), Binding>,
    calibration: SiteCalibration,
    /// Transforms set for one run of a robot: (run, site-from-map).
    run_transforms: HashMap<Id, (u64, Isometry2<f64>)>,
    /// Each robot's last fused frame: its stamp and its tracks (id, position, velocity) in
    /// the site frame of its transform, before the online correction.
    uncorrected: HashMap<Id, (i64, Vec<Uncorrected>)>,
    metrics: Arc<Metrics>,
}

fn transform_track(t: &wire::Track, site_from_map: &Isometry2<f64>) -> (Vector2<f64>, Vector2<f64>, Matrix2<f64>) {
    let p = site_from_map * Point2::new(t.position[0], t.position[1]);
    let r = site_from_map.rotation.to_rotation_matrix();
    let v = r * Vector2::new(t.velocity[0], t.velocity[1]);
    let [xx, xy, yy] = t.position_covariance;
    let c = r.matrix() * Matrix2::new(xx, xy, xy, yy) * r.matrix().transpose();
    (p.coords, v, c)
}

impl Ingest {
    /// A fresh ingest resuming after `resume` (ids and seq numbers from the store).
    pub fn new(setup: &IngestSetup, resume: &ResumeState, metrics: Arc<Metrics>) -> Self {
        let IngestSetup { site, transforms, accept_unknown, ingest, fusion, calibration } = setup.clone();
        let robots = transforms.keys().map(|id| (id.clone(), RobotView::new(id.clone(), true))).collect();
        let runs = resume
            .robots
            .iter()
            .map(|(robot, run_id, seq)| {
                (
                    robot.clone(),
                    RunState { run_id: *run_id, highest: Some(*seq), resumed_below: seq.saturating_add(1), ..RunState::default() },
                )
            })
            .collect();
        Self {
            site,
            transforms,
            accept_unknown,
            config: ingest,
            fusion: SiteFusion::new(fusion, resume.max_site_track_id.saturating_add(1)),
            runs,
            clocks: HashMap::new(),
            robots,
            bindings: HashMap::new(),
            calibration: SiteCalibration::new(calibration),
            run_transforms: resume
                .run_transforms
                .iter()
                .filter(|t| t.site_from_map.iter().all(|v| v.is_finite()))
                .map(|t| {
                    let [x, y, yaw] = t.site_from_map;
                    (t.robot_id.clone(), (t.run_id, Isometry2::new(Vector2::new(x, y), yaw)))
                })
                .collect(),
            uncorrected: HashMap::new(),
            metrics,
        }
    }

    /// The site.
    pub fn site(&self) -> &Id {
        &self.site
    }

    /// The counters.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// The id the next new site track gets.
    pub fn next_site_track_id(&self) -> u64 {
        self.fusion.next_id()
    }

    /// The live site tracks.
    pub fn tracks(&self) -> Vec<SiteTrack> {
        self.fusion.tracks()
    }

    /// Every robot known: configured ones and those that sent something.
    pub fn robots(&self) -> Vec<RobotView> {
        self.robots
            .values()
            .map(|r| {
                let run = self.runs.get(&r.robot_id).map(|s| s.run_id);
                let transform = match self.run_transforms.get(&r.robot_id) {
                    Some((for_run, t)) if Some(*for_run) == run => Some((pose3(t), Some(*for_run))),
                    _ => self.transforms.get(&r.robot_id).map(|t| (pose3(t), None)),
                };
                RobotView { offset: self.calibration.estimate(&r.robot_id), transform, ..r.clone() }
            })
            .collect()
    }

    /// Sets `robot`'s map-to-site transform for its current run (the one whose frames
    /// are coming; the next run goes back to the configured one) and starts its offset
    /// estimate over. Returns what to store.
    pub fn set_run_transform(
        &mut self,
        robot: &Id,
        site_from_map: [f64; 3],
        set_by: &str,
        now_ns: i64,
    ) -> Result<RunTransformRecord, TransformRefusal> {
        if !site_from_map.iter().all(|v| v.is_finite()) || site_from_map[0].abs() > 1e6 || site_from_map[1].abs() > 1e6 {
            return Err(TransformRefusal::Invalid);
        }
        if !(self.transforms.contains_key(robot) || self.accept_unknown && self.robots.contains_key(robot)) {
            return Err(TransformRefusal::UnknownRobot);
        }
        let Some(run) = self.runs.get(robot).map(|r| r.run_id).filter(|r| *r > 0) else { return Err(TransformRefusal::NoRun) };
        let [x, y, yaw] = site_from_map;
        self.run_transforms.insert(robot.clone(), (run, Isometry2::new(Vector2::new(x, y), yaw)));
        self.calibration.reset(robot);
        self.uncorrected.remove(robot);
        Ok(RunTransformRecord { robot_id: robot.clone(), run_id: run, site_from_map, set_by: set_by.to_string(), set_ns: now_ns })
    }

    /// Robots whose liveliness token is up and whose last frame is stamped within
    /// `horizon_ns` of `stamp_ns`, with their site-frame position (what proximity alerts
    /// are checked against).
    pub fn present_robots(&self, stamp_ns: i64, horizon_ns: i64) -> Vec<(Id, [f64; 2])> {
        self.robots
            .values()
            .filter(|r| r.token_alive && r.last_stamp_ns.is_some_and(|t| stamp_ns.saturating_sub(t).saturating_abs() <= horizon_ns))
            .filter_map(|r| r.pose_site.map(|p| (r.robot_id.clone(), [p[0], p[1]])))
            .collect()
    }

    /// How many frames are missing just before the last frame of `robot` accepted, if it
    /// opened a hole (0 if it did not): what a repair query should ask the robot's cache for.
    pub fn opened_hole(&self, robot: &Id) -> u64 {
        self.runs.get(robot).map_or(0, |r| r.opened)
    }

    /// Holes in a robot's seq numbers not yet filled nor counted.
    pub fn open_hole_frames(&self, robot: &Id) -> u64 {
        self.runs.get(robot).map_or(0, RunState::open_hole_frames)
    }

    /// Frames of `robot` are taken (it is configured, or unknown robots are).
    fn known(&self, robot: &Id) -> bool {
        self.transforms.contains_key(robot) || self.accept_unknown
    }

    fn site_from_map(&self, robot: &Id, run_id: u64) -> Option<Isometry2<f64>> {
        if let Some((run, t)) = self.run_transforms.get(robot)
            && *run == run_id
        {
            return Some(*t);
        }
        match self.transforms.get(robot) {
            Some(t) => Some(*t),
            None if self.accept_unknown => Some(Isometry2::identity()),
            None => None,
        }
    }

    fn check_key(&self, key: &str, site: &Id, robot: &Id) -> Result<(), Rejection> {
        if site != &self.site {
            return Err(Rejection::WrongSite);
        }
        match wire::keys::parse(key) {
            Some((k_site, k_robot)) if &k_site == site && &k_robot == robot => Ok(()),
            _ => Err(Rejection::KeyMismatch),
        }
    }

    /// The physical bounds of `[ingest.bounds]`, in the site frame.
    fn check_bounds(&self, frame: &wire::TrackFrame, site_from_map: &Isometry2<f64>, pose: Point2<f64>) -> Result<(), Rejection> {
        let b = &self.config.bounds;
        let ok = frame.tracks.len() <= b.max_tracks_per_frame
            && frame.map_frame_id.len() <= b.max_string_bytes
            && b.position_ok(pose.x, pose.y)
            && frame.tracks.iter().all(|t| {
                let (p, v, c) = transform_track(t, site_from_map);
                let (xx, yy, xy) = (c[(0, 0)], c[(1, 1)], c[(0, 1)]);
                b.position_ok(p.x, p.y)
                    && v.norm() <= b.max_speed_mps
                    && xx > 0.0
                    && yy > 0.0
                    && xx * yy - xy * xy > 0.0
                    && xx <= b.max_position_variance_m2
                    && yy <= b.max_position_variance_m2
                    && t.half_width >= 0.0
                    && t.half_width <= b.max_half_width_m
            });
        if ok { Ok(()) } else { Err(Rejection::OutOfBounds) }
    }

    /// Takes one TrackFrame payload received on `key` at wall-clock `received_ns`.
    pub fn frame(&mut self, key: &str, payload: &[u8], received_ns: i64) -> Result<Accepted, Rejection> {
        let result = self.frame_inner(key, payload, received_ns);
        if let Err(r) = result {
            self.metrics.reject(r);
        }
        result
    }

    fn frame_inner(&mut self, key: &str, payload: &[u8], received_ns: i64) -> Result<Accepted, Rejection> {
        let frame = wire::TrackFrame::decode(payload).map_err(|e| {
            tracing::debug!(key, "malformed TrackFrame: {e}");
            Rejection::Malformed
        })?;
        self.check_key(key, &frame.site_id, &frame.robot_id)?;
        if frame.stamp_ns <= 0 {
            return Err(Rejection::BadStamp);
        }
        // One copy of each robot's id for every map and record (equal ids then compare by
        // pointer).
        let robot = self.runs.get_key_value(&frame.robot_id).map_or_else(|| frame.robot_id.clone(), |(k, _)| k.clone());
        let Some(site_from_map) = self.site_from_map(&robot, frame.run_id) else { return Err(Rejection::UnknownRobot) };
        let robot_position = site_from_map * Point2::new(frame.robot_pose.position[0], frame.robot_pose.position[1]);
        self.check_bounds(&frame, &site_from_map, robot_position)?;
        // Seqs and run ids are stored as SQLite INTEGERs (i64); a run id is its agent's
        // start stamp, so not far in the future.
        let max_future_ns = ns(self.config.max_future());
        let skew_limit_ns = ns(self.config.max_clock_skew());
        if i64::try_from(frame.seq).is_err()
            || i64::try_from(frame.run_id).is_err()
            || i64::try_from(frame.run_id).is_ok_and(|r| r > received_ns.saturating_add(skew_limit_ns).saturating_add(max_future_ns))
        {
            return Err(Rejection::Implausible);
        }
        if let Some(run) = self.runs.get(&robot)
            && run.run_id == frame.run_id
            && let (Some(h), Some(t)) = (run.highest, run.highest_stamp_ns)
            && frame.seq > h
        {
            // No robot makes more than max_frame_rate_hz frames per second of its stamps.
            let elapsed_s = (frame.stamp_ns.saturating_sub(t)).max(0) as f64 / 1e9;
            let allowed = 100.0 + elapsed_s * self.config.max_frame_rate_hz;
            if (frame.seq - h) as f64 > allowed {
                return Err(Rejection::Implausible);
            }
        }
        // A run is owned by its publisher: while the current run's liveliness token is up,
        // a newer run (a duplicate publisher, a replay with this robot's identity) is
        // refused and the robot shows `conflict`; once the token is gone it takes over.
        // (Before the clock estimate: the other publisher's stamps must not move it.)
        if let Some(run) = self.runs.get(&robot)
            && frame.run_id > run.run_id
            && self.robots.get(&robot).is_some_and(|v| v.live_runs.contains(&run.run_id))
        {
            return Err(Rejection::RunConflict);
        }
        // Server time: a robot clock off by more than the tolerance has its stamps moved
        // by the estimated offset, so it cannot push the site's time ahead of the others
        // (nor fall behind the fusion horizon).
        let delay_ns = received_ns.saturating_sub(frame.stamp_ns);
        let window_ns = ns(self.config.clock_window());
        let (offset_ns, span_ns) =
            self.clocks.entry(robot.clone()).or_default().observe(received_ns, delay_ns, window_ns, ns(self.config.recovered_after()));
        if offset_ns.saturating_abs() > skew_limit_ns {
            return Err(Rejection::BadStamp);
        }
        // A clock ahead shows at once (no frame arrives before it is stamped); one behind
        // only once it has lasted half a window (frames from a cache arrive late too).
        let tolerance_ns = ns(self.config.clock_tolerance());
        let corrected = offset_ns < -tolerance_ns || (offset_ns > tolerance_ns && span_ns >= window_ns / 2);
        let robot_stamp_ns = frame.stamp_ns;
        let stamp_ns = if corrected { frame.stamp_ns.saturating_add(offset_ns) } else { frame.stamp_ns };
        if stamp_ns.saturating_sub(received_ns) > max_future_ns {
            return Err(Rejection::BadStamp);
        }
        let mut frame = frame;
        frame.stamp_ns = stamp_ns;

        // seq bookkeeping per run.
        let run = self.runs.entry(robot.clone()).or_default();
        // A new run restarts the seq numbers; holes of the old one are lost for good. (A
        // frame of an earlier run, recovered late, is stored if the store lacks it.)
        if frame.run_id > run.run_id {
            let lost = run.open_hole_frames();
            if lost > 0 {
                self.metrics.robot(robot.as_str(), |c| c.seq_gap_frames += lost);
            }
            *run = RunState { run_id: frame.run_id, ..RunState::default() };
            // A new run has a new map frame: what was learnt of the old one's offset is void.
            self.calibration.reset(&robot);
            self.uncorrected.remove(&robot);
            self.fusion.new_run(&robot);
        }
        let current_run = frame.run_id == run.run_id;
        let outcome = if current_run {
            run.accept(frame.seq, received_ns)
        } else {
            run.opened = 0;
            SeqOutcome::BeforeRestart
        };
        if outcome == SeqOutcome::Next {
            run.highest_stamp_ns = Some(frame.stamp_ns);
        }
        if outcome == SeqOutcome::Duplicate {
            self.metrics.robot(robot.as_str(), |c| c.frames_duplicate += 1);
            return Ok(Accepted::Duplicate);
        }
        let age_ns = received_ns.saturating_sub(frame.stamp_ns);
        // Recovered: a hole filled, or a new frame that came late (from the cache). Frames
        // from before a restart (history returns the whole cache) are not counted.
        let recovered = outcome == SeqOutcome::FillsHole || (outcome == SeqOutcome::Next && age_ns > ns(self.config.recovered_after()));
        let fresh =
            frame.run_id == run.run_id && run.fused_stamp_ns.is_none_or(|s| frame.stamp_ns > s) && !self.fusion.is_stale(frame.stamp_ns);
        if fresh {
            run.fused_stamp_ns = Some(frame.stamp_ns);
        }

        // The online offset estimate's correction (none until it is observable).
        let prior_from_map = site_from_map;
        let correction = self.calibration.correction(&robot, robot_position.coords);
        let site_from_map = correction.isometry() * prior_from_map;
        let pose = site_from_map * Point2::new(frame.robot_pose.position[0], frame.robot_pose.position[1]);
        let yaw = wrap_angle(frame.robot_pose.yaw() + site_from_map.rotation.angle());
        let range_sigma = self.fusion.config().range_sigma_per_m;
        let mut reported_covariances = Vec::with_capacity(frame.tracks.len());
        let observations: Vec<Contribution> = frame
            .tracks
            .iter()
            .map(|t| {
                let (position, velocity, reported) = transform_track(t, &site_from_map);
                reported_covariances.push(reported);
                let range_var = (range_sigma * (position - pose.coords).norm()).powi(2);
                let covariance = reported + Matrix2::identity() * range_var;
                Contribution {
                    robot: robot.clone(),
                    track_id: t.track_id,
                    stamp_ns: frame.stamp_ns,
                    position,
                    velocity,
                    covariance,
                    label: t.label,
                    confidence: t.label_confidence,
                    state: t.motion_state,
                    half_width: t.half_width,
                    lidar: t.lidar_support,
                    camera: t.camera_support,
                }
            })
            .collect();
        if fresh {
            self.fusion.robot_at(&robot, frame.stamp_ns, pose.coords);
        }
        let fusion = fresh.then(|| self.fusion.update(&robot, frame.stamp_ns, &observations));
        if let Some(f) = &fusion
            && self.calibration.enabled()
        {
            self.learn_offsets(&robot, &frame, &prior_from_map, f);
        }
        let backfill = match &fusion {
            Some(f) => {
                self.remember_bindings(&robot, frame.run_id, &observations, f, received_ns);
                Vec::new()
            }
            None if self.config.backfill_history => self.backfill(&robot, frame.run_id, &observations, received_ns),
            None => Vec::new(),
        };
        let site_track_of = |i: usize| fusion.as_ref().and_then(|f| f.assignment.get(i).copied()).or_else(|| backfill.get(i).map(|t| t.id));
        let record = FrameRecord {
            robot_id: robot.clone(),
            run_id: frame.run_id,
            seq: frame.seq,
            stamp_ns: frame.stamp_ns,
            robot_stamp_ns,
            received_ns,
            pose_site: [pose.x, pose.y, yaw],
            late: !fresh,
            observations: observations
                .iter()
                .enumerate()
                .map(|(i, o)| ObservationRecord {
                    track_id: o.track_id,
                    site_track_id: site_track_of(i),
                    label: o.label,
                    confidence: o.confidence,
                    position: [o.position.x, o.position.y],
                    velocity: [o.velocity.x, o.velocity.y],
                    half_width: o.half_width,
                    state: o.state,
                    covariance: {
                        let c = reported_covariances[i];
                        [c[(0, 0)], c[(0, 1)], c[(1, 1)]]
                    },
                    lidar: o.lidar,
                    camera: o.camera,
                })
                .collect(),
            backfill,
        };
        self.metrics.robot(robot.as_str(), |c| {
            c.frames_in += 1;
            c.frames_recovered += u64::from(recovered);
            c.frames_late += u64::from(!fresh);
        });
        self.metrics.set_clock_offset(robot.as_str(), offset_ns);
        let configured = self.transforms.contains_key(&robot);
        let view = self.robots.entry(robot.clone()).or_insert_with(|| RobotView::new(robot.clone(), configured));
        view.last_seen_ns = Some(view.last_seen_ns.map_or(received_ns, |t| t.max(received_ns)));
        view.clock_offset_ms = Some(offset_ns as f64 / 1e6);
        view.clock_corrected = corrected;
        // The robot's own state follows its newest frame, fused or not: a robot that lags
        // the others by more than the fusion horizon still has a pose and a latency.
        let newest = current_run && (view.run_id != Some(frame.run_id) || view.last_stamp_ns.is_none_or(|s| frame.stamp_ns > s));
        if newest {
            view.last_stamp_ns = Some(frame.stamp_ns);
            view.pose_site = Some([pose.x, pose.y, yaw]);
            view.run_id = Some(frame.run_id);
            view.last_seq = Some(frame.seq);
            if !recovered {
                let ms = received_ns.saturating_sub(frame.stamp_ns) as f64 / 1e6;
                // (Server time when corrected: the delay past the estimated offset.)
                view.latency_ms = Some(view.latency_ms.map_or(ms, |l| 0.9 * l + 0.1 * ms));
            }
        }
        self.metrics.set_live_tracks(self.fusion.live_count());
        Ok(match fusion {
            Some(fusion) => Accepted::Live { record, fusion },
            None => Accepted::Late { record },
        })
    }

    /// Pairs for the offset estimate: each LiDAR-supported track of this frame against the
    /// other robots' LiDAR-supported tracks its site track binds, all before correction.
    fn learn_offsets(&mut self, robot: &Id, frame: &wire::TrackFrame, prior_from_map: &Isometry2<f64>, fusion: &FusionOutput) {
        let max_dt_ns = i64::try_from(self.calibration.config().max_dt_ms).unwrap_or(i64::MAX).saturating_mul(1_000_000);
        let mine: Vec<Uncorrected> = frame
            .tracks
            .iter()
            .map(|t| {
                let (p, v, _) = transform_track(t, prior_from_map);
                (t.track_id, p, v)
            })
            .collect();
        let mut seen = Vec::new();
        for ((t, (_, p, _)), site_track) in frame.tracks.iter().zip(&mine).zip(&fusion.assignment) {
            if !t.lidar_support {
                continue;
            }
            for c in self.fusion.contributions(*site_track) {
                if &c.robot == robot || !c.lidar || (c.stamp_ns - frame.stamp_ns).abs() > max_dt_ns {
                    continue;
                }
                let Some((stamp, tracks)) = self.uncorrected.get(&c.robot) else { continue };
                let Some((_, q, v)) = tracks.iter().find(|(id, _, _)| *id == c.track_id) else { continue };
                let q = q + v * (frame.stamp_ns.saturating_sub(*stamp) as f64 * 1e-9);
                seen.push((*p, &c.robot, q));
            }
        }
        self.calibration.observe_many(robot, frame.stamp_ns, &seen);
        self.uncorrected.insert(robot.clone(), (frame.stamp_ns, mine));
        self.calibration.maybe_solve(frame.stamp_ns);
    }

    /// Remembers which site track each robot track of a live frame fed.
    fn remember_bindings(&mut self, robot: &Id, run_id: u64, observations: &[Contribution], fusion: &FusionOutput, now_ns: i64) {
        for (o, site_track_id) in observations.iter().zip(&fusion.assignment) {
            let first_seen_ns =
                fusion.updated.iter().find(|t| t.id == *site_track_id).map_or(o.stamp_ns, |t| t.first_seen_ns.min(o.stamp_ns));
            self.bindings
                .insert((robot.clone(), run_id, o.track_id), Binding { site_track_id: *site_track_id, first_seen_ns, used_ns: now_ns });
        }
    }

    /// A late frame's tracks as site-track history samples: each under the site track
    /// its robot track fed live (before or after the outage), or under a new id that
    /// the same robot track keeps. Only this robot's view: late frames are not fused
    /// with the other robots' (their moment has passed).
    fn backfill(&mut self, robot: &Id, run_id: u64, observations: &[Contribution], now_ns: i64) -> Vec<SiteTrack> {
        observations
            .iter()
            .map(|o| {
                let key = (robot.clone(), run_id, o.track_id);
                let b = match self.bindings.get_mut(&key) {
                    Some(b) => {
                        b.first_seen_ns = b.first_seen_ns.min(o.stamp_ns);
                        b.used_ns = now_ns;
                        *b
                    }
                    None => {
                        let b = Binding { site_track_id: self.fusion.allocate_id(), first_seen_ns: o.stamp_ns, used_ns: now_ns };
                        self.bindings.insert(key, b);
                        b
                    }
                };
                SiteTrack::of_one(b.site_track_id, b.first_seen_ns, o)
            })
            .collect()
    }

    /// Takes one RobotStatus payload. Returns whether it was valid.
    pub fn status(&mut self, key: &str, payload: &[u8], received_ns: i64) -> bool {
        let Ok(status) = wire::RobotStatus::decode(payload) else {
            self.metrics.reject_status();
            return false;
        };
        if self.check_key(key, &status.site_id, &status.robot_id).is_err() || !self.known(&status.robot_id) {
            self.metrics.reject_status();
            return false;
        }
        let robot = status.robot_id.clone();
        let configured = self.transforms.contains_key(&robot);
        let view = self.robots.entry(robot.clone()).or_insert_with(|| RobotView::new(robot, configured));
        view.last_seen_ns = Some(view.last_seen_ns.map_or(received_ns, |t| t.max(received_ns)));
        view.frame_rate_hz = Some(status.frame_rate_hz);
        view.pipeline_ms = status.latencies.iter().map(|l| l.mean_ms).reduce(f64::max);
        view.agent_version = Some(status.agent_version);
        true
    }

    /// A `SafetyState` sample: checked like a status (payload ids against the key, a
    /// known robot), and refused from a run other than the oldest live one (a conflict)
    /// or when older than the last of its run. Returns the record to store when the
    /// robot's level changed (the first state of a run counts as a change).
    pub fn safety(&mut self, key: &str, payload: &[u8], received_ns: i64) -> Option<SafetyRecord> {
        let Ok(s) = wire::SafetyState::decode(payload) else {
            self.metrics.reject_safety();
            return None;
        };
        if self.check_key(key, &s.site_id, &s.robot_id).is_err() || !self.known(&s.robot_id) {
            self.metrics.reject_safety();
            return None;
        }
        let robot = s.robot_id.clone();
        let configured = self.transforms.contains_key(&robot);
        let view = self.robots.entry(robot.clone()).or_insert_with(|| RobotView::new(robot, configured));
        let conflict_loser = view.live_runs.len() > 1 && view.live_runs.first() != Some(&s.run_id);
        let stale = view.safety.is_some_and(|p| p.run_id == s.run_id && s.stamp_ns <= p.stamp_ns);
        let older_run = view.safety.is_some_and(|p| s.run_id < p.run_id);
        if conflict_loser || stale || older_run {
            self.metrics.reject_safety();
            return None;
        }
        view.last_seen_ns = Some(view.last_seen_ns.map_or(received_ns, |t| t.max(received_ns)));
        let changed = view.safety.is_none_or(|p| p.run_id != s.run_id || p.level != s.level);
        if changed && s.level == wire::SafetyLevel::Stop {
            view.stops += 1;
        }
        let since_ns = match view.safety {
            Some(p) if !changed => p.since_ns,
            _ => s.stamp_ns,
        };
        view.safety = Some(RobotSafety {
            run_id: s.run_id,
            stamp_ns: s.stamp_ns,
            received_ns,
            level: s.level,
            reason: s.reason,
            since_ns,
            nearest_distance_m: s.nearest_distance_m,
            time_to_contact_s: s.time_to_contact_s,
            speed_limit_mps: s.speed_limit_mps,
            robot_speed_mps: s.robot_speed_mps,
            persons_in_caution: s.persons_in_caution,
        });
        changed.then_some(SafetyRecord {
            robot_id: s.robot_id,
            run_id: s.run_id,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            level: s.level,
            reason: s.reason,
            nearest_distance_m: s.nearest_distance_m,
            speed_limit_mps: s.speed_limit_mps,
        })
    }

    /// A robot's liveliness token appeared (`alive`) or went away. Returns the site
    /// tracks that ended because the robot left.
    pub fn liveliness(&mut self, key: &str, alive: bool) -> Vec<u64> {
        let Some((site, robot)) = wire::keys::parse(key) else { return Vec::new() };
        if site != self.site || (!self.known(&robot)) {
            return Vec::new();
        }
        let configured = self.transforms.contains_key(&robot);
        let view = self.robots.entry(robot.clone()).or_insert_with(|| RobotView::new(robot.clone(), configured));
        view.token_alive = alive;
        if alive {
            return Vec::new();
        }
        tracing::info!(robot = %robot, "robot offline");
        let ended = self.fusion.drop_robot(&robot);
        self.metrics.set_live_tracks(self.fusion.live_count());
        ended
    }

    /// A run's liveliness token (`sitetrack/{site}/robot/{robot}/run/{run_id}`) appeared
    /// or went away.
    pub fn run_liveliness(&mut self, key: &str, alive: bool) {
        let Some((site, robot, run_id)) = wire::keys::parse_run(key) else { return };
        if site != self.site || !self.known(&robot) {
            return;
        }
        let configured = self.transforms.contains_key(&robot);
        let view = self.robots.entry(robot.clone()).or_insert_with(|| RobotView::new(robot.clone(), configured));
        view.live_runs.retain(|r| *r != run_id);
        if alive {
            view.live_runs.push(run_id);
            view.live_runs.sort_unstable();
        }
        let conflict = view.live_runs.len() > 1;
        if conflict {
            tracing::warn!(robot = %robot, runs = ?view.live_runs, "two runs publish as one robot: the older keeps it");
        }
        self.metrics.set_conflict(robot.as_str(), conflict);
    }

    /// Periodic work at wall-clock `now_ns`: holes past their grace become gaps; track
    /// bindings unused for `backfill_memory_ms` are forgotten.
    pub fn tick(&mut self, now_ns: i64) {
        let memory_ns = ns(self.config.backfill_memory());
        self.bindings.retain(|_, b| now_ns.saturating_sub(b.used_ns) <= memory_ns);
        let grace_ns = ns(self.config.gap_grace());
        for (robot, run) in &mut self.runs {
            let lost = run.expire(now_ns, grace_ns);
            if lost > 0 {
                tracing::warn!(robot = %robot, frames = lost, "frames lost: seq gap not recovered");
                self.metrics.robot(robot.as_str(), |c| c.seq_gap_frames += lost);
            }
        }
    }
}

/// x, y, yaw of a transform.
fn pose3(t: &Isometry2<f64>) -> [f64; 3] {
    [t.translation.x, t.translation.y, t.rotation.angle()]
}

fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a.rem_euclid(t);
    if w > std::f64::consts::PI { w - t } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    /// Site `site-a`: r1's map is the site frame, r2's is 10 m along x, turned 90 degrees.
    fn config() -> IngestSetup {
        let transforms =
            [(id("r1"), Isometry2::identity()), (id("r2"), Isometry2::new(Vector2::new(10.0, 0.0), std::f64::consts::FRAC_PI_2))];
        IngestSetup {
            site: id("site-a"),
            transforms: transforms.into_iter().collect(),
            accept_unknown: false,
            ingest: IngestConfig::default(),
            fusion: SiteFusionConfig::default(),
            calibration: Default::default(),
        }
    }

    fn ingest() -> Ingest {
        Ingest::new(&config(), &ResumeState::default(), Arc::new(Metrics::default()))
    }

    fn payload(site: &str, robot: &str, run_id: u64, seq: u64, stamp_ns: i64, xy: [f64; 2]) -> Vec<u8> {
        wire::TrackFrame {
            site_id: id(site),
            robot_id: id(robot),
            seq,
            stamp_ns,
            robot_pose: wire::Pose { position: [0.0, 0.0, 0.4], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
            map_frame_id: "map".into(),
            tracks: vec![wire::Track {
                track_id: 1,
                label: wire::Label::Person,
                label_confidence: 0.9,
                position: xy,
                velocity: [1.0, 0.0],
                half_width: 0.3,
                motion_state: wire::MotionState::Moving,
                life: 10,
                position_covariance: [0.04, 0.0, 0.01],
                lidar_support: true,
                camera_support: true,
            }],
            run_id,
        }
        .encode()
    }

    const MS: i64 = 1_000_000;

    #[test]
    fn tracks_are_put_in_the_site_frame_and_two_robots_fuse() {
        let mut g = ingest();
        // r2's map: rotated 90 degrees and shifted 10 m; its (1, -8) is the site's (18, 1).
        let a = g.frame("sitetrack/site-a/robot/r1/tracks", &payload("site-a", "r1", 1, 0, 100 * MS, [18.0, 1.0]), 100 * MS).unwrap();
        let b = g.frame("sitetrack/site-a/robot/r2/tracks", &payload("site-a", "r2", 1, 0, 100 * MS, [1.0, -8.0]), 100 * MS).unwrap();
        let (Accepted::Live { record: ra, fusion: fa }, Accepted::Live { record: rb, fusion: fb }) = (a, b) else { panic!("live") };
        assert!((rb.observations[0].position[0] - 18.0).abs() < 1e-9 && (rb.observations[0].position[1] - 1.0).abs() < 1e-9);
        // The velocity (1, 0) in r2's map points along the site's +y; covariance rotates too.
        assert!((rb.observations[0].velocity[1] - 1.0).abs() < 1e-9);
        assert!((rb.observations[0].covariance[0] - 0.01).abs() < 1e-12 && (rb.observations[0].covariance[2] - 0.04).abs() < 1e-12);
        assert_eq!(fa.assignment, fb.assignment);
        assert_eq!(ra.observations[0].site_track_id, rb.observations[0].site_track_id);
        assert_eq!(g.tracks().len(), 1);
        assert_eq!(g.tracks()[0].robots.len(), 2);
    }

    #[test]
    fn a_robot_near_the_worker_outweighs_one_across_the_site() {
        // A worker near site (2, 0): r1 (at the site's origin, 2 m away) sees him at x 2.0,
        // r2 (at site (10, 0), 7.8 m away) at x 2.2, where its covariance is the sharper.
        let fused_x = |range_sigma_per_m: f64| {
            let mut c = config();
            c.fusion.range_sigma_per_m = range_sigma_per_m;
            c.calibration.enabled = false;
            let mut g = Ingest::new(&c, &ResumeState::default(), Arc::new(Metrics::default()));
            g.frame("sitetrack/site-a/robot/r1/tracks", &payload("site-a", "r1", 1, 0, 100 * MS, [2.0, 0.0]), 100 * MS).unwrap();
            let b = g.frame("sitetrack/site-a/robot/r2/tracks", &payload("site-a", "r2", 1, 0, 100 * MS, [0.0, 7.8]), 100 * MS).unwrap();
            let Accepted::Live { record, .. } = b else { panic!("live") };
            assert!((record.observations[0].covariance[0] - 0.01).abs() < 1e-12, "the stored covariance is the robot's");
            assert_eq!(g.tracks().len(), 1);
            g.tracks()[0].position.x
        };
        // Site-x variances 0.04 and 0.01: x = 2.16. With 0.02 per metre of range they
        // become 0.0416 and 0.0343: x = 2.11, nearer what the near robot saw.
        let (plain, ranged) = (fused_x(0.0), fused_x(0.02));
        assert!((plain - 2.16).abs() < 0.01, "{plain}");
        assert!((ranged - 2.11).abs() < 0.01, "{ranged}");
    }

    #[test]
    fn a_robot_whose_transform_is_off_is_corrected_from_the_workers_it_shares() {
        let mut c = config();
        c.transforms = ["r1", "r2", "r3"].iter().map(|r| (id(r), Isometry2::identity())).collect();
        let mut g = Ingest::new(&c, &ResumeState::default(), Arc::new(Metrics::default()));
        // A worker walks a 3 m circle; r3's map is 0.3 m off along x (its transform says
        // nothing of it).
        let mut last = None;
        for k in 0..400u64 {
            let t = k as f64 * 0.1;
            let stamp = (1_000 + k as i64 * 100) * MS;
            let w = [3.0 * (t * 0.2).cos(), 3.0 * (t * 0.2).sin()];
            let v = [-0.6 * (t * 0.2).sin(), 0.6 * (t * 0.2).cos()];
            for (r, dx) in [("r1", 0.0), ("r2", 0.0), ("r3", 0.3)] {
                let key = format!("sitetrack/site-a/robot/{r}/tracks");
                let mut frame = wire::TrackFrame::decode(&payload("site-a", r, 1, k, stamp, [w[0] + dx, w[1]])).unwrap();
                frame.tracks[0].velocity = v;
                let out = g.frame(&key, &frame.encode(), stamp).unwrap();
                if r == "r3" {
                    last = Some((out, w));
                }
            }
        }
        let views = g.robots();
        let offset = |r: &str| views.iter().find(|v| v.robot_id == id(r)).and_then(|v| v.offset).unwrap();
        let bad = offset("r3");
        assert!(bad.observable, "{bad:?}");
        assert!((bad.correction.shift - Vector2::new(-0.3, 0.0)).norm() < 0.03 && bad.correction.theta_rad.abs() < 0.01, "{bad:?}");
        for r in ["r1", "r2"] {
            assert!(offset(r).correction.shift.norm() < 0.03, "{r}: {:?}", offset(r));
        }
        // Its tracks are stored and fused where the worker is.
        let Some((Accepted::Live { record, .. }, w)) = last else { panic!("live") };
        let p = record.observations[0].position;
        assert!((p[0] - w[0]).hypot(p[1] - w[1]) < 0.05, "{p:?} vs {w:?}");
        assert_eq!(g.tracks().len(), 1);
        // A new run of r3 (a new map frame) starts its estimate over.
        g.frame("sitetrack/site-a/robot/r3/tracks", &payload("site-a", "r3", 2, 0, 41_100 * MS, [0.0, 0.0]), 41_100 * MS).unwrap();
        assert!(!g.robots().iter().find(|v| v.robot_id == id("r3")).and_then(|v| v.offset).unwrap().observable);
    }

    #[test]
    fn a_transform_set_for_a_run_applies_to_that_run_only_and_survives_a_restart() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        assert_eq!(g.set_run_transform(&id("r1"), [5.0, 0.0, 0.0], "ops", 0).unwrap_err(), TransformRefusal::NoRun);
        assert_eq!(g.set_run_transform(&id("ghost"), [5.0, 0.0, 0.0], "ops", 0).unwrap_err(), TransformRefusal::UnknownRobot);
        g.frame(key, &payload("site-a", "r1", 7, 0, 100 * MS, [1.0, 0.0]), 100 * MS).unwrap();
        assert!(g.set_run_transform(&id("r1"), [f64::NAN, 0.0, 0.0], "ops", 0).is_err());
        let rec = g.set_run_transform(&id("r1"), [5.0, 0.0, std::f64::consts::FRAC_PI_2], "ops", 150 * MS).unwrap();
        assert_eq!((rec.run_id, rec.set_by.as_str()), (7, "ops"));
        let view = |g: &Ingest| g.robots().into_iter().find(|v| v.robot_id == id("r1")).unwrap();
        assert_eq!(view(&g).transform.unwrap().1, Some(7));
        let Accepted::Live { record, .. } = g.frame(key, &payload("site-a", "r1", 7, 1, 200 * MS, [1.0, 0.0]), 200 * MS).unwrap() else {
            panic!("live")
        };
        let p = record.observations[0].position;
        assert!((p[0] - 5.0).abs() < 1e-9 && (p[1] - 1.0).abs() < 1e-9, "{p:?}");
        // After a restart the same run keeps it.
        let resume = ResumeState { robots: vec![(id("r1"), 7, 1)], run_transforms: vec![rec.clone()], ..ResumeState::default() };
        let mut h = Ingest::new(&config(), &resume, Arc::new(Metrics::default()));
        let Accepted::Live { record, .. } = h.frame(key, &payload("site-a", "r1", 7, 2, 300 * MS, [1.0, 0.0]), 300 * MS).unwrap() else {
            panic!("live")
        };
        assert!((record.observations[0].position[0] - 5.0).abs() < 1e-9);
        // A new run (a new map frame) goes back to the configured transform.
        let Accepted::Live { record, .. } = h.frame(key, &payload("site-a", "r1", 8, 0, 400 * MS, [1.0, 0.0]), 400 * MS).unwrap() else {
            panic!("live")
        };
        assert!((record.observations[0].position[0] - 1.0).abs() < 1e-9);
        assert_eq!(view(&h).transform.unwrap().1, None);
    }

    #[test]
    fn a_robot_lagging_past_the_fusion_horizon_still_has_a_pose() {
        let mut g = ingest();
        g.frame("sitetrack/site-a/robot/r1/tracks", &payload("site-a", "r1", 1, 0, 5_000 * MS, [1.0, 1.0]), 5_000 * MS).unwrap();
        // r2's frames are 3 s behind r1's (max_age 1 s): too old to fuse live, but its
        // own pose and latency follow its newest frame.
        for seq in 0..3u64 {
            let stamp = (2_000 + 100 * seq as i64) * MS;
            let a = g.frame("sitetrack/site-a/robot/r2/tracks", &payload("site-a", "r2", 1, seq, stamp, [1.0, -8.0]), 5_000 * MS).unwrap();
            assert!(matches!(a, Accepted::Late { .. }));
        }
        let r2 = g.robots().into_iter().find(|r| r.robot_id.as_str() == "r2").unwrap();
        let pose = r2.pose_site.expect("a pose");
        assert!((pose[0] - 10.0).abs() < 1e-9 && pose[1].abs() < 1e-9);
        assert_eq!(r2.last_stamp_ns, Some(2_200 * MS));
        assert_eq!(r2.last_seq, Some(2));
    }

    #[test]
    fn bad_frames_are_rejected_by_reason_and_change_nothing() {
        let mut g = ingest();
        let m = g.metrics().clone();
        let key = "sitetrack/site-a/robot/r1/tracks";
        g.frame(key, &payload("site-a", "r1", 1, 0, 100 * MS, [1.0, 1.0]), 100 * MS).unwrap();
        let before = g.tracks();
        assert_eq!(g.frame(key, b"\xff\xff\xff garbage", 0), Err(Rejection::Malformed));
        assert_eq!(g.frame(key, &[], 0), Err(Rejection::Malformed), "an empty payload lacks robot_pose");
        assert_eq!(g.frame(key, &payload("site-b", "r1", 1, 1, 200 * MS, [5.0, 5.0]), 0), Err(Rejection::WrongSite));
        assert_eq!(g.frame(key, &payload("site-a", "r2", 1, 1, 200 * MS, [5.0, 5.0]), 0), Err(Rejection::KeyMismatch));
        assert_eq!(
            g.frame("sitetrack/site-a/robot/r9/tracks", &payload("site-a", "r9", 1, 0, 200 * MS, [5.0, 5.0]), 0),
            Err(Rejection::UnknownRobot)
        );
        // A clock an hour ahead, and one before the epoch.
        assert_eq!(g.frame(key, &payload("site-a", "r1", 1, 1, 3_600_000 * MS, [5.0, 5.0]), 200 * MS), Err(Rejection::BadStamp));
        assert_eq!(g.frame(key, &payload("site-a", "r1", 1, 1, i64::MIN, [5.0, 5.0]), 200 * MS), Err(Rejection::BadStamp));
        assert_eq!(g.tracks(), before);
        for r in [Rejection::Malformed, Rejection::WrongSite, Rejection::KeyMismatch, Rejection::UnknownRobot, Rejection::BadStamp] {
            assert!(m.rejected(r) >= 1, "{r:?}");
        }
        assert_eq!(m.rejected(Rejection::Malformed), 2);
        // Still ingesting.
        assert!(matches!(g.frame(key, &payload("site-a", "r1", 1, 1, 200 * MS, [1.1, 1.0]), 200 * MS), Ok(Accepted::Live { .. })));
    }

    #[test]
    fn seq_holes_are_recovered_or_counted_and_duplicates_skipped() {
        let mut g = ingest();
        let m = g.metrics().clone();
        let key = "sitetrack/site-a/robot/r1/tracks";
        let at = |seq: u64| payload("site-a", "r1", 7, seq, (seq as i64 + 1) * 100 * MS, [1.0, 1.0]);
        let mut opened = Vec::new();
        for seq in [0, 1, 2, 6, 7] {
            g.frame(key, &at(seq), (seq as i64 + 1) * 100 * MS).unwrap();
            opened.push(g.opened_hole(&id("r1")));
        }
        assert_eq!(opened, [0, 0, 0, 3, 0], "6 opened a hole of 3 frames, and only 6 did");
        assert_eq!(g.open_hole_frames(&id("r1")), 3);
        // 3 and 4 come back from the publisher's cache: stored, not fused (older than 7).
        assert!(matches!(g.frame(key, &at(4), 800 * MS), Ok(Accepted::Late { .. })));
        assert!(matches!(g.frame(key, &at(3), 800 * MS), Ok(Accepted::Late { .. })));
        assert_eq!(g.frame(key, &at(3), 800 * MS), Ok(Accepted::Duplicate));
        assert_eq!(g.frame(key, &at(7), 800 * MS), Ok(Accepted::Duplicate));
        g.tick(10_000 * MS);
        let c = m.robot_counters("r1");
        assert_eq!((c.frames_in, c.frames_recovered, c.frames_duplicate, c.seq_gap_frames), (7, 2, 2, 1), "{c:?}");
        // A new run restarts the seq numbers.
        assert!(matches!(g.frame(key, &payload("site-a", "r1", 8, 0, 2_000 * MS, [1.0, 1.0]), 2_000 * MS), Ok(Accepted::Live { .. })));
    }

    #[test]
    fn after_a_restart_older_frames_are_stored_only_and_new_ones_continue() {
        let resume = ResumeState { max_site_track_id: 41, robots: vec![(id("r1"), 7, 10)], ..ResumeState::default() };
        let mut g = Ingest::new(&config(), &resume, Arc::new(Metrics::default()));
        let key = "sitetrack/site-a/robot/r1/tracks";
        let Ok(Accepted::Live { fusion, .. }) = g.frame(key, &payload("site-a", "r1", 7, 11, 1_100 * MS, [1.0, 1.0]), 5_000 * MS) else {
            panic!("live")
        };
        assert_eq!(fusion.assignment, vec![42], "site track ids continue after the stored ones");
        assert_eq!(g.metrics().robot_counters("r1").frames_recovered, 1, "it arrived 3.9 s after its stamp");
    }

    #[test]
    fn robots_with_clocks_ahead_or_behind_do_not_blank_the_others() {
        let mut c = config();
        c.transforms.insert(id("r3"), Isometry2::identity());
        let mut g = Ingest::new(&c, &ResumeState::default(), Arc::new(Metrics::default()));
        let key = |r: &str| format!("sitetrack/site-a/robot/{r}/tracks");
        let t0 = 1_000_000 * MS;
        let (mut r1_live, mut r3_live_after) = (0, None);
        for i in 0..80u64 {
            let now = t0 + i as i64 * 100 * MS;
            let arrive = now + 20 * MS;
            // r1 on time; r2 3 s ahead; r3 3 s behind. Positions apart (no cross-fusion).
            let a = g.frame(&key("r1"), &payload("site-a", "r1", 1, i, now, [1.0, 1.0]), arrive).unwrap();
            r1_live += usize::from(matches!(a, Accepted::Live { .. }));
            let b = g.frame(&key("r2"), &payload("site-a", "r2", 1, i, now + 3_000 * MS, [5.0, 5.0]), arrive).unwrap();
            assert!(matches!(b, Accepted::Live { .. }), "r2 (ahead) frame {i} is moved into server time and fused");
            if let Accepted::Live { record, .. } = &b {
                assert_eq!(record.robot_stamp_ns, now + 3_000 * MS, "its own stamp is kept");
                assert!((record.stamp_ns - arrive).abs() <= 100 * MS, "{}", record.stamp_ns - arrive);
            }
            let c3 = g.frame(&key("r3"), &payload("site-a", "r3", 1, i, now - 3_000 * MS, [-5.0, 5.0]), arrive).unwrap();
            if matches!(c3, Accepted::Live { .. }) && r3_live_after.is_none() {
                r3_live_after = Some(i);
            }
        }
        assert_eq!(r1_live, 80, "a robot 3 s ahead never pushed the site's time past r1");
        let after = r3_live_after.expect("r3 (3 s behind) is fused once its lag has lasted");
        assert!((40..=60).contains(&after), "after half the clock window: frame {after}");
        let view = |r: &str| g.robots().into_iter().find(|v| v.robot_id.as_str() == r).unwrap();
        assert!((view("r2").clock_offset_ms.unwrap() + 2_980.0).abs() < 1.0 && view("r2").clock_corrected);
        assert!((view("r3").clock_offset_ms.unwrap() - 3_020.0).abs() < 1.0 && view("r3").clock_corrected);
        assert!((view("r1").clock_offset_ms.unwrap() - 20.0).abs() < 1.0 && !view("r1").clock_corrected);
        let live: Vec<usize> = g.tracks().iter().map(|t| t.robots.len()).collect();
        assert_eq!(live, vec![1, 1, 1], "three robots' tracks live at once");
    }

    #[test]
    fn a_burst_from_a_cache_and_one_bogus_stamp_do_not_move_the_clock() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        let t0 = 1_000_000 * MS;
        for i in 0..60u64 {
            let now = t0 + i as i64 * 100 * MS;
            if i == 30 {
                // One frame stamped an hour ahead: rejected, the estimate holds.
                let far = payload("site-a", "r1", 1, 30, now + 3_600_000 * MS, [1.0, 1.0]);
                assert_eq!(g.frame(key, &far, now + 10 * MS), Err(Rejection::BadStamp));
            }
            if (20..40).contains(&i) {
                continue; // an outage: these come back from the cache below
            }
            assert!(
                matches!(g.frame(key, &payload("site-a", "r1", 1, i, now, [1.0, 1.0]), now + 10 * MS), Ok(Accepted::Live { .. })),
                "{i}"
            );
            if i == 40 {
                for seq in 20..40u64 {
                    let old = t0 + seq as i64 * 100 * MS;
                    let r = g.frame(key, &payload("site-a", "r1", 1, seq, old, [1.0, 1.0]), now + 20 * MS).unwrap();
                    assert!(matches!(r, Accepted::Late { .. }), "{seq}: stored, too old to fuse");
                }
            }
        }
        let v = g.robots().into_iter().find(|v| v.robot_id.as_str() == "r1").unwrap();
        assert!((v.clock_offset_ms.unwrap() - 10.0).abs() < 1.0 && !v.clock_corrected, "{:?}", v.clock_offset_ms);
        assert_eq!(g.metrics().robot_counters("r1").frames_recovered, 20);
    }

    #[test]
    fn late_frames_go_into_the_history_under_the_site_track_their_robot_track_fed() {
        let mut g = ingest();
        let key = |r: &str| format!("sitetrack/site-a/robot/{r}/tracks");
        let t0 = 1_000_000 * MS;
        let mut r1_site = Vec::new();
        for i in 0..40u64 {
            let now = t0 + i as i64 * 100 * MS;
            // r2 keeps the site's time going while r1 is cut off (frames 10..30).
            assert!(matches!(
                g.frame(&key("r2"), &payload("site-a", "r2", 1, i, now, [1.0, 1.0]), now + 10 * MS),
                Ok(Accepted::Live { .. })
            ));
            if (10..30).contains(&i) {
                continue;
            }
            let Ok(Accepted::Live { fusion, record }) = g.frame(&key("r1"), &payload("site-a", "r1", 1, i, now, [1.0, 1.0]), now + 10 * MS)
            else {
                panic!("r1 frame {i} live")
            };
            assert!(record.backfill.is_empty());
            r1_site.push(fusion.assignment[0]);
        }
        let bound = *r1_site.last().unwrap();
        // The outage's frames come back from r1's cache: too old to fuse, yet in the history
        // under the site track r1's track 1 feeds; a track seen only in them gets a new id
        // that it keeps.
        let back = t0 + 4_000 * MS;
        let next_before = g.next_site_track_id();
        for seq in 10..30u64 {
            let stamp = t0 + seq as i64 * 100 * MS;
            let mut f = wire::TrackFrame::decode(&payload("site-a", "r1", 1, seq, stamp, [1.0, 1.0])).unwrap();
            f.tracks.push(wire::Track { track_id: 9, position: [3.0, 3.0], ..f.tracks[0] });
            let Ok(Accepted::Late { record }) = g.frame(&key("r1"), &f.encode(), back) else { panic!("late {seq}") };
            let ids: Vec<u64> = record.backfill.iter().map(|t| t.id).collect();
            assert_eq!(ids, vec![bound, next_before], "{seq}");
            assert!(record.backfill.iter().all(|t| t.stamp_ns == stamp && t.robots == vec![id("r1")]));
            assert_eq!(record.observations.iter().map(|o| o.site_track_id).collect::<Vec<_>>(), vec![Some(bound), Some(next_before)]);
            assert_eq!(record.backfill[1].first_seen_ns, t0 + 1_000 * MS, "first seen at its first late frame");
        }
        assert_eq!(g.next_site_track_id(), next_before + 1, "one id for the late-only track");
        // Forgotten after backfill_memory_ms; off by config.
        g.tick(back + ns(g.config.backfill_memory()) + 1);
        assert!(g.bindings.is_empty());
        let mut c = config();
        c.ingest.backfill_history = false;
        let mut g = Ingest::new(&c, &ResumeState::default(), Arc::new(Metrics::default()));
        for i in [0u64, 20, 1] {
            let now = t0 + i as i64 * 100 * MS;
            if let Ok(Accepted::Late { record }) = g.frame(&key("r1"), &payload("site-a", "r1", 1, i, now, [1.0, 1.0]), t0 + 2_100 * MS) {
                assert!(record.backfill.is_empty() && record.observations[0].site_track_id.is_none());
            }
        }
    }

    #[test]
    fn implausible_seqs_and_run_ids_are_rejected_and_arithmetic_saturates() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        let at = |run: u64, seq: u64, stamp: i64| payload("site-a", "r1", run, seq, stamp, [1.0, 1.0]);
        assert!(g.frame(key, &at(1, 10, 1_000 * MS), 1_000 * MS).is_ok());
        // Beyond SQLite's INTEGER, a jump no robot makes in 0.1 s, a run from the future.
        assert_eq!(g.frame(key, &at(1, u64::MAX, 1_100 * MS), 1_100 * MS), Err(Rejection::Implausible));
        assert_eq!(g.frame(key, &at(1, u64::MAX / 2 - 1, 1_100 * MS), 1_100 * MS), Err(Rejection::Implausible));
        assert_eq!(g.frame(key, &at(1, 1_000_000, 1_100 * MS), 1_100 * MS), Err(Rejection::Implausible));
        assert_eq!(g.frame(key, &at(u64::MAX / 2, 0, 1_100 * MS), 1_100 * MS), Err(Rejection::Implausible));
        assert_eq!(g.metrics().rejected(Rejection::Implausible), 4);
        // The run goes on: the next frame is next, not a duplicate.
        assert!(matches!(g.frame(key, &at(1, 11, 1_100 * MS), 1_100 * MS), Ok(Accepted::Live { .. })));
        // A large jump after a long silence is plausible (10 minutes at 10 Hz).
        assert!(matches!(g.frame(key, &at(1, 6_011, 601_100 * MS), 601_100 * MS), Ok(Accepted::Live { .. })));
        // A run's seq at the i64 limit neither panics nor wraps.
        let mut r = RunState { highest: Some(u64::MAX), ..RunState::default() };
        assert_eq!(r.accept(u64::MAX, 0), SeqOutcome::Next);
    }

    #[test]
    fn frames_past_the_physical_bounds_are_rejected_and_the_others_fuse_on() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        let ok = |seq: u64| payload("site-a", "r1", 1, seq, (seq as i64 + 1) * 100 * MS, [1.0, 1.0]);
        assert!(g.frame(key, &ok(0), 100 * MS).is_ok());
        let mut bad = Vec::new();
        let base = wire::TrackFrame::decode(&ok(1)).unwrap();
        let mut many = base.clone();
        many.tracks = (0..10_000).map(|k| wire::Track { track_id: k + 1, ..base.tracks[0] }).collect();
        bad.push(many);
        for change in [
            |t: &mut wire::Track| t.velocity = [1.0e6, 0.0],
            |t: &mut wire::Track| t.position = [1.0e9, 0.0],
            |t: &mut wire::Track| t.position_covariance = [-1.0, 0.0, 0.01],
            |t: &mut wire::Track| t.position_covariance = [0.01, 1.0, 0.01],
            |t: &mut wire::Track| t.position_covariance = [1.0e6, 0.0, 1.0e6],
            |t: &mut wire::Track| t.half_width = 1.0e3,
        ] {
            let mut f = base.clone();
            change(&mut f.tracks[0]);
            bad.push(f);
        }
        let mut far_robot = base.clone();
        far_robot.robot_pose.position = [5.0e8, 0.0, 0.0];
        bad.push(far_robot);
        let n = bad.len() as u64;
        for f in bad {
            assert_eq!(g.frame(key, &f.encode(), 200 * MS), Err(Rejection::OutOfBounds));
        }
        assert_eq!(g.metrics().rejected(Rejection::OutOfBounds), n);
        // Seq 1 was never taken: the good frame 1 is next, and r2 fuses on.
        assert!(matches!(g.frame(key, &ok(1), 200 * MS), Ok(Accepted::Live { .. })));
        let r2 = payload("site-a", "r2", 1, 0, 200 * MS, [1.0, 1.0]);
        assert!(matches!(g.frame("sitetrack/site-a/robot/r2/tracks", &r2, 200 * MS), Ok(Accepted::Live { .. })));
    }

    #[test]
    fn a_newer_run_waits_while_the_older_lives_and_takes_over_after() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        let run = |r: u64| format!("sitetrack/site-a/robot/r1/run/{r}");
        g.liveliness("sitetrack/site-a/robot/r1", true);
        g.run_liveliness(&run(100), true);
        assert!(matches!(g.frame(key, &payload("site-a", "r1", 100, 0, 100 * MS, [1.0, 1.0]), 100 * MS), Ok(Accepted::Live { .. })));
        // A second publisher with the same robot id (a replay, a duplicate config).
        g.run_liveliness(&run(200), true);
        assert_eq!(g.frame(key, &payload("site-a", "r1", 200, 0, 200 * MS, [5.0, 5.0]), 200 * MS), Err(Rejection::RunConflict));
        let view = |g: &Ingest| g.robots().into_iter().find(|r| r.robot_id == id("r1")).unwrap();
        assert_eq!(view(&g).presence(200 * MS, Duration::from_secs(2)), Presence::Conflict);
        // The older run goes on, fused.
        assert!(matches!(g.frame(key, &payload("site-a", "r1", 100, 1, 300 * MS, [1.0, 1.0]), 300 * MS), Ok(Accepted::Live { .. })));
        assert!(g.metrics().render().contains("sitetrack_robot_run_conflict{robot=\"r1\"} 1"));
        // The older run ends (its agent stopped): the newer one takes over.
        g.run_liveliness(&run(100), false);
        assert_eq!(view(&g).presence(400 * MS, Duration::from_secs(2)), Presence::Online);
        assert!(matches!(g.frame(key, &payload("site-a", "r1", 200, 1, 400 * MS, [5.0, 5.0]), 400 * MS), Ok(Accepted::Live { .. })));
        assert_eq!(g.metrics().rejected(Rejection::RunConflict), 1);
    }

    #[test]
    fn presence_follows_the_token_and_silence() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/tracks";
        g.liveliness("sitetrack/site-a/robot/r1", true);
        g.frame(key, &payload("site-a", "r1", 1, 0, 1, [1.0, 1.0]), 0).unwrap();
        let view = |g: &Ingest| g.robots().into_iter().find(|r| r.robot_id == id("r1")).unwrap();
        assert_eq!(view(&g).presence(1_000 * MS, Duration::from_secs(2)), Presence::Online);
        assert_eq!(view(&g).presence(3_000 * MS, Duration::from_secs(2)), Presence::Stale);
        let ended = g.liveliness("sitetrack/site-a/robot/r1", false);
        assert_eq!(ended.len(), 1, "its site track ends with it");
        assert_eq!(view(&g).presence(1_000 * MS, Duration::from_secs(2)), Presence::Offline);
        // Tokens of other sites and garbage keys are ignored.
        assert!(g.liveliness("sitetrack/site-b/robot/r1", true).is_empty());
        assert!(g.liveliness("not/a/key", true).is_empty());
        assert!(!view(&g).token_alive);
    }

    #[test]
    fn status_updates_rates_and_bad_status_is_counted() {
        let mut g = ingest();
        let s = wire::RobotStatus {
            site_id: id("site-a"),
            robot_id: id("r2"),
            stamp_ns: 0,
            robot_pose: wire::Pose { position: [0.0; 3], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
            map_frame_id: "map".into(),
            frame_rate_hz: 9.8,
            latencies: vec![wire::StageLatency { stage: "pipeline".into(), mean_ms: 0.4, max_ms: 1.0 }],
            counters: wire::InputCounters::default(),
            agent_version: "0.1.0".into(),
            last_seq: 3,
            run_id: 1,
        };
        assert!(g.status("sitetrack/site-a/robot/r2/status", &s.encode(), 5));
        assert!(!g.status("sitetrack/site-a/robot/r2/status", b"junk", 5));
        let v = g.robots().into_iter().find(|r| r.robot_id == id("r2")).unwrap();
        assert_eq!((v.frame_rate_hz, v.pipeline_ms), (Some(9.8), Some(0.4)));
    }

    #[test]
    fn safety_states_keep_the_latest_count_stops_and_record_changes_only() {
        let mut g = ingest();
        let key = "sitetrack/site-a/robot/r1/safety";
        let state = |run_id: u64, seq: u64, level: wire::SafetyLevel| wire::SafetyState {
            site_id: id("site-a"),
            robot_id: id("r1"),
            run_id,
            seq,
            stamp_ns: 1_000 + seq as i64,
            level,
            reason: wire::SafetyReason::Distance,
            nearest_distance_m: Some(0.4),
            nearest_track_id: Some(3),
            nearest_position: [1.0, 2.0],
            time_to_contact_s: None,
            speed_limit_mps: 0.0,
            robot_speed_mps: 0.2,
            persons_in_caution: 1,
        };
        use wire::SafetyLevel::{Caution, Clear, Stop};
        let levels = [Clear, Clear, Stop, Stop, Caution, Stop, Clear];
        let records: Vec<_> = levels.iter().enumerate().filter_map(|(k, &l)| g.safety(key, &state(1, k as u64, l).encode(), 9)).collect();
        assert_eq!(
            records.iter().map(|r| (r.seq, r.level)).collect::<Vec<_>>(),
            [(0, Clear), (2, Stop), (4, Caution), (5, Stop), (6, Clear)]
        );
        let v = g.robots().into_iter().find(|r| r.robot_id == id("r1")).unwrap();
        assert_eq!(v.stops, 2);
        let s = v.safety.unwrap();
        assert_eq!((s.level, s.since_ns, s.stamp_ns), (Clear, 1_006, 1_006));
        // An older state, garbage, another robot's key, an unknown robot: refused.
        assert!(g.safety(key, &state(1, 3, Stop).encode(), 9).is_none());
        assert!(g.safety(key, b"junk", 9).is_none());
        assert!(g.safety("sitetrack/site-a/robot/r2/safety", &state(1, 7, Stop).encode(), 9).is_none());
        let mut stranger = state(1, 8, Stop);
        stranger.robot_id = id("r9");
        assert!(g.safety("sitetrack/site-a/robot/r9/safety", &stranger.encode(), 9).is_none());
        assert_eq!(g.robots().into_iter().find(|r| r.robot_id == id("r1")).unwrap().stops, 2, "nothing refused counted");
        // A new run starts with a record of its own, even at the same level.
        assert_eq!(g.safety(key, &state(2, 0, Clear).encode(), 9).map(|r| r.run_id), Some(2));
        assert!(g.safety(key, &state(1, 9, Stop).encode(), 9).is_none(), "the old run is over");
    }
}
