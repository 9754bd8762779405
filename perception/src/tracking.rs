//! Multi-object tracking with the modified Kalman filter (DESIGN.md §1.4, paper §III-C).
//!
//! Each frame: LiDAR objects are associated with the tracks' predicted positions by a
//! gated optimal assignment (distance, optionally Mahalanobis). Associated tracks are
//! predicted and updated, and their life is reset to full. Camera boxes that matched no
//! object are then matched by azimuth to the confirmed person tracks (any confirmed
//! track with `camera_hold_unlabelled`) no object matched: a slow
//! such track is a temporarily static worker, so it skips the motion prediction, is
//! updated with its last known position and zero velocity, and has its life raised; a
//! fast one is predicted instead when the box sits nearer its predicted bearing (a walker
//! the LiDAR missed), for at most `moving_coast_frames` frames; with `camera_update` it
//! is also updated with the box's bearing (and range, from the box's rows) and may walk
//! on as long as the boxes follow its walking bearing. The camera alone holds a
//! track for at most `camera_hold_max_ms`. Every other track coasts (prediction only) and
//! loses one life; tracks at life 0 are deleted. Unmatched objects start tentative
//! tracks, confirmed after `min_hits` associations within `confirm_window_frames` frames
//! and dropped once they cannot get them. Label votes decay by `label_vote_decay`.
//! `TrackerConfig::paper()` is the paper's reading of all of this.

use nalgebra::{Isometry3, Matrix2, Point3, Vector2};
use serde::Serialize;
use sitetrack_proto::{Label, MotionState};

use crate::assign::{self, CostMatrix};
use crate::camera::{self, AzimuthBox};
use crate::config::TrackerConfig;
use crate::kalman::ConstantVelocityKf;

/// One LiDAR object handed to the tracker, with the box it matched if any.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Map-frame position, metres.
    pub x: f64,
    pub y: f64,
    pub half_width: f64,
    /// Label and score of the camera box this object matched.
    pub label: Option<(Label, f32)>,
}

/// Still clusters (person-sized, of the frame's occupied cells) that may feed a
/// confirmed person track no object matched, within `gate_m` of its predicted position,
/// for at most `max_ms` after its last moving object or box.
#[derive(Debug, Clone, Copy, Default)]
pub struct Support<'a> {
    pub clusters: &'a [Observation],
    pub gate_m: f64,
    pub max_ms: u64,
    /// Time constant of a track's velocity while still clusters feed it, s (0: kept).
    pub velocity_fade_s: f64,
    /// Whether the scan hides a body at a point (`tracker.occlusion_by_scan`).
    pub scan: Option<ScanShadow<'a>>,
    /// Where the scan sees a body beyond a point it sees through (`tracker.held_scan_range`).
    pub through: Option<ScanThrough<'a>>,
}

/// Asks the scan whether something stands in front of a body of a half-width at a
/// point (map frame, metres): `(point, half_width_m) -> hidden`.
#[derive(Clone, Copy)]
pub struct ScanShadow<'a>(pub &'a dyn Fn([f64; 2], f64) -> bool);

/// Asks the scan whether it sees through where a body of a half-width would stand at a
/// point (map frame, metres), and if so where the body it sees beyond it on that
/// bearing stands: `(point, half_width_m) -> body centre`.
#[derive(Clone, Copy)]
pub struct ScanThrough<'a>(pub &'a dyn Fn([f64; 2], f64) -> Option<[f64; 2]>);

impl std::fmt::Debug for ScanThrough<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScanThrough")
    }
}

impl std::fmt::Debug for ScanShadow<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScanShadow")
    }
}

/// Camera boxes that matched no LiDAR object, for confirming static tracks.
#[derive(Debug, Clone, Copy)]
pub struct CameraCues<'a> {
    pub camera_from_map: &'a Isometry3<f64>,
    /// Camera height above the floor is irrelevant; tracks are projected at this map z.
    pub track_z_m: f64,
    pub boxes: &'a [AzimuthBox],
    pub gate_margin_rad: f64,
    pub max_range_m: f64,
    /// See `CameraMatchConfig::occlusion_margin_m`.
    pub occlusion_margin_m: f64,
}

/// A confirmed track as reported for one frame (map frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackReport {
    /// Track id, unique within the pipeline's life.
    pub id: u64,
    /// Label carried (after enough box votes).
    pub label: Label,
    /// Share of the track's observations that voted for its label (0 for `unknown`).
    pub confidence: f32,
    /// Map-frame x, metres.
    pub x: f64,
    /// Map-frame y, metres.
    pub y: f64,
    /// Map-frame velocity along x, m/s.
    pub vx: f64,
    /// Map-frame velocity along y, m/s.
    pub vy: f64,
    /// Half-width of the body, metres (smoothed).
    pub half_width: f64,
    /// Moving or stationary.
    pub state: MotionState,
    /// Frames left before deletion.
    pub life: u32,
    /// Position covariance, row-major 2x2, m^2.
    pub covariance: [f64; 4],
    /// A LiDAR object supported the track this frame.
    pub lidar: bool,
    /// A camera box supported the track this frame.
    pub camera: bool,
}

#[derive(Debug, Clone)]
struct Track {
    id: u64,
    kf: ConstantVelocityKf,
    half_width: f64,
    life: u32,
    hits: u32,
    /// Frames since birth (for k-of-n confirmation).
    age: u32,
    confirmed: bool,
    /// Label votes and observations, each decayed by `label_vote_decay` per observation.
    votes: [f32; Label::ALL.len()],
    observations: f32,
    last_measurement: [f64; 2],
    /// Stamp of the last LiDAR association (bounds the camera-only hold).
    last_lidar_ns: i64,
    /// Stamp of the last moving object or camera box (bounds the hold by still clusters).
    last_cue_ns: i64,
    /// Consecutive frames without a LiDAR association.
    lidar_misses: u32,
    /// Since when the track has been held hidden behind another (`occlusion_hold_ms`).
    hidden_since_ns: Option<i64>,
    /// Held hidden at some frame since the LiDAR last fed it: the hold's prediction is a
    /// guess, so if it dies it is remembered where the LiDAR last put it.
    held_since_lidar: bool,
    /// The last frame's box measured this walking track in range (`camera_update`).
    ranged_on_camera: bool,
    /// A frame went by with nothing feeding this track and nothing hiding it, since it
    /// was last fed: it was lost in the open, and no longer counts as hidden.
    lost_in_open: bool,
    /// Frames left in which this track, confirmed unlabelled and given no lost id then,
    /// may still take a lost person's id once the camera calls it a person
    /// (`reacquire_label_frames`).
    reacquire_window: u32,
    lidar: bool,
    camera: bool,
}

impl Track {
    fn label(&self, min_votes: u32) -> (Label, f32) {
        let best = Label::ALL
            .iter()
            .copied()
            .filter(|&l| l != Label::Unknown)
            .max_by(|a, b| self.votes[a.index()].total_cmp(&self.votes[b.index()]));
        match best {
            // A small tolerance: decayed votes sum to a hair under a whole number.
            Some(l) if self.votes[l.index()] + 1e-3 >= min_votes.max(1) as f32 => {
                (l, (self.votes[l.index()] / self.observations.max(1e-6)).min(1.0))
            }
            _ => (Label::Unknown, 0.0),
        }
    }

    /// Where a still cluster may hold this track: where it will be, and, once the LiDAR
    /// lost it, where it was last measured (a walker who stopped while it coasted on).
    fn hold_points(&self, dt: f64) -> [Option<[f64; 2]>; 2] {
        [Some(self.kf.predicted_position(dt)), (self.lidar_misses > 0).then_some(self.last_measurement)]
    }

    /// Speed across the camera's line of sight, m/s (what a box's bearing measures).
    fn speed_across(&self, cam: &CameraCues<'_>) -> f64 {
        let eye = cam.camera_from_map.inverse().translation.vector;
        let [x, y] = self.kf.position();
        let [vx, vy] = self.kf.velocity();
        let (dx, dy) = (x - eye.x, y - eye.y);
        ((vy * dx - vx * dy) / dx.hypot(dy).max(1e-6)).abs()
    }

    fn vote(&mut self, label: Option<(Label, f32)>, decay: f32) {
        self.observations = self.observations * decay + 1.0;
        for v in &mut self.votes {
            *v *= decay;
        }
        if let Some((l, _)) = label {
            self.votes[l.index()] += 1.0;
        }
    }
}

/// The point on the box's bearing at the range of `at` from the camera (map frame).
fn on_bearing(cam: &CameraCues<'_>, cue: &AzimuthBox, at: [f64; 2]) -> Option<[f64; 2]> {
    let in_camera = cam.camera_from_map * Point3::new(at[0], at[1], cam.track_z_m);
    let range = in_camera.x.hypot(in_camera.y);
    let (sin, cos) = cue.center_rad.sin_cos();
    let z = cam.camera_from_map.inverse() * Point3::new(range * cos, range * sin, in_camera.z);
    (z.x.is_finite() && z.y.is_finite()).then_some([z.x, z.y])
}

/// A box as a position measurement of the track it confirms (map frame, with its
/// covariance): on the box's bearing, `sigma_bearing_rad` across it, and along it at the
/// range of the box's rows when the box is a whole standing person (its two-sided range
/// gate: the middle, a quarter of the gate's width as the deviation), else at the
/// track's own range with a deviation as large as that range (a bearing alone).
fn box_measurement(cam: &CameraCues<'_>, cue: &AzimuthBox, at: [f64; 2], sigma_bearing_rad: f64) -> Option<([f64; 2], Matrix2<f64>)> {
    let in_camera = cam.camera_from_map * Point3::new(at[0], at[1], cam.track_z_m);
    let own_range = in_camera.x.hypot(in_camera.y);
    let (range, sigma_range) = match cue.range {
        Some(g) if g.near_m > 0.0 && g.far_m > g.near_m => (0.5 * (g.near_m + g.far_m), 0.25 * (g.far_m - g.near_m)),
        _ => (own_range, own_range.max(1.0)),
    };
    let (sin, cos) = cue.center_rad.sin_cos();
    let map_from_camera = cam.camera_from_map.inverse();
    let z = map_from_camera * Point3::new(range * cos, range * sin, in_camera.z);
    let eye = map_from_camera.translation.vector;
    let along = Vector2::new(z.x - eye.x, z.y - eye.y).try_normalize(1e-6)?;
    let across = Vector2::new(-along.y, along.x);
    let r = along * along.transpose() * (sigma_range * sigma_range) + across * across.transpose() * (range * sigma_bearing_rad).powi(2);
    (z.x.is_finite() && z.y.is_finite()).then_some(([z.x, z.y], r))
}

/// The bearings a body hides from the camera (the LiDAR sits beside it).
struct Shadow {
    sighting: camera::Sighting,
    half_width_rad: f64,
}

impl Shadow {
    fn of(cam: &CameraCues<'_>, o: &Observation, min_half_width_m: f64) -> Self {
        let (azimuth_rad, range_m) = camera::camera_azimuth(cam.camera_from_map, o.x, o.y, cam.track_z_m);
        let half_width_rad = crate::geometry::half_angle(o.half_width.max(min_half_width_m), range_m);
        Self { sighting: camera::Sighting { azimuth_rad, range_m }, half_width_rad }
    }

    /// Whether a body of this half-width at `at` lies behind, at least `gap_m` farther,
    /// with some of its width inside the shadow.
    fn hides(&self, cam: &CameraCues<'_>, at: [f64; 2], half_width_m: f64, gap_m: f64) -> bool {
        let (azimuth_rad, range_m) = camera::camera_azimuth(cam.camera_from_map, at[0], at[1], cam.track_z_m);
        let own = crate::geometry::half_angle(half_width_m, range_m);
        range_m >= self.sighting.range_m + gap_m
            && crate::geometry::azimuth_distance(azimuth_rad, self.sighting.azimuth_rad) < self.half_width_rad + own
    }
}

/// A confirmed track that died, remembered for `reacquire_ms`.
#[derive(Debug, Clone)]
struct Lost {
    id: u64,
    position: [f64; 2],
    died_ns: i64,
    /// Labelled a person when it died (its reach grows at `reacquire_speed_mps`, else at
    /// `reacquire_unlabelled_speed_mps`).
    person: bool,
}

/// What one tracker step did, for counters and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepCounts {
    pub associated: u32,
    pub camera_confirmed: u32,
    pub coasted: u32,
    pub born: u32,
    pub deleted: u32,
    /// Person tracks fed by a still cluster.
    pub held_by_lidar: u32,
    /// Held tracks moved onto the body the scan sees beyond them (`held_scan_range`).
    pub held_on_scan: u32,
    /// Newly confirmed tracks that took back the id of one that died near them.
    pub reacquired: u32,
    /// Person tracks held while a body in front hides them (`occlusion_hold_ms`).
    pub held_by_occlusion: u32,
    /// Objects that started no track beside a person track fed this frame
    /// (`birth_clearance_m`).
    pub births_beside_tracks: u32,
}

/// The set of tracks.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    tracks: Vec<Track>,
    lost: Vec<Lost>,
    next_id: u64,
    last_stamp_ns: Option<i64>,
}

impl Tracker {
    pub fn new(config: &TrackerConfig) -> Self {
        Self { config: config.clone(), tracks: Vec::new(), lost: Vec::new(), next_id: 1, last_stamp_ns: None }
    }

    /// One frame at `stamp_ns` (the caller guarantees stamps increase).
    #[cfg(test)]
    pub fn step(&mut self, stamp_ns: i64, observations: &[Observation], camera: Option<&CameraCues<'_>>) -> StepCounts {
        self.step_supported(stamp_ns, observations, &Support::default(), camera)
    }

    /// One frame, with still clusters that may feed person tracks no object matched
    /// (never start one).
    pub fn step_supported(
        &mut self,
        stamp_ns: i64,
        observations: &[Observation],
        support: &Support<'_>,
        camera: Option<&CameraCues<'_>>,
    ) -> StepCounts {
        let cfg = self.config.clone();
        let dt = self.last_stamp_ns.map_or(0.0, |prev| (stamp_ns.saturating_sub(prev)) as f64 * 1e-9).max(0.0);
        self.last_stamp_ns = Some(stamp_ns);
        let mut counts = StepCounts::default();

        // 1. LiDAR objects <-> predicted tracks, gated optimal assignment on distance.
        let r = Matrix2::identity() * (cfg.sigma_measurement_m * cfg.sigma_measurement_m);
        // With `confirmed_first`, in two rounds: confirmed tracks, then tentative ones.
        let mut track_obs: Vec<Option<usize>> = vec![None; self.tracks.len()];
        let mut obs_used = vec![false; observations.len()];
        let rounds: &[Option<bool>] = if cfg.confirmed_first { &[Some(true), Some(false)] } else { &[None] };
        for round in rounds {
            let mut costs = CostMatrix::new(self.tracks.len(), observations.len());
            for (i, t) in self.tracks.iter().enumerate() {
                if round.is_some_and(|confirmed| confirmed != t.confirmed) {
                    continue;
                }
                let [px, py] = t.kf.predicted_position(dt);
                // A track held while hidden may have lost its worker's pace behind the other:
                // its gate widens with the time hidden (`hidden_gate_speed_mps`), so the
                // worker coming out takes it back rather than starting a track beside it.
                let gate = t.hidden_since_ns.map_or(cfg.gate_m, |since| {
                    let hidden_s = stamp_ns.saturating_sub(since) as f64 * 1e-9;
                    (cfg.gate_m + cfg.hidden_gate_speed_mps * hidden_s).min(cfg.reacquire_max_m.max(cfg.gate_m))
                });
                for (j, o) in observations.iter().enumerate() {
                    if obs_used[j] {
                        continue;
                    }
                    let d = (px - o.x).hypot(py - o.y);
                    let inside = cfg.gate_chi2 <= 0.0
                        || t.hidden_since_ns.is_some()
                        || t.kf.mahalanobis2(dt, cfg.sigma_accel_mps2, [o.x, o.y], r).is_some_and(|m2| m2 <= cfg.gate_chi2);
                    if d <= gate && inside {
                        costs.set(i, j, d);
                    }
                }
            }
            for (i, j) in assign::solve_assignment(&costs) {
                track_obs[i] = Some(j);
                obs_used[j] = true;
            }
        }
        // 1b. Still clusters <-> confirmed person tracks left over, within the hold's
        // gate and time bound.
        let mut track_support: Vec<Option<usize>> = vec![None; self.tracks.len()];
        if !support.clusters.is_empty() {
            let hold_ns = i64::try_from(support.max_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
            let mut costs = CostMatrix::new(self.tracks.len(), support.clusters.len());
            for (i, t) in self.tracks.iter().enumerate() {
                let eligible = track_obs[i].is_none()
                    && t.confirmed
                    && t.label(cfg.min_label_votes).0 == Label::Person
                    && stamp_ns.saturating_sub(t.last_cue_ns) <= hold_ns;
                if !eligible {
                    continue;
                }
                let points = t.hold_points(dt);
                for (j, o) in support.clusters.iter().enumerate() {
                    let d = points.iter().flatten().map(|p| (p[0] - o.x).hypot(p[1] - o.y)).fold(f64::INFINITY, f64::min);
                    if d <= support.gate_m {
                        costs.set(i, j, d);
                    }
                }
            }
            for (i, j) in assign::solve_assignment(&costs) {
                track_support[i] = Some(j);
            }
        }

        // 2. Leftover boxes <-> confirmed tracks that no object matched, by azimuth (a
        // track held on boxes alone for longer than the bound takes none).
        let mut track_box: Vec<Option<usize>> = vec![None; self.tracks.len()];
        // Whether a track the camera confirms is held (stopped) rather than predicted.
        let mut track_held: Vec<bool> = vec![true; self.tracks.len()];
        // Whether the box moves it onto its bearing (`camera_update`).
        let mut track_followed: Vec<bool> = vec![false; self.tracks.len()];
        let hold_ns = i64::try_from(cfg.camera_hold_max_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
        let may_hold = |t: &Track| cfg.camera_hold_max_ms == 0 || stamp_ns.saturating_sub(t.last_lidar_ns) <= hold_ns;
        if let Some(cam) = camera {
            let sight_at = |[x, y]: [f64; 2]| {
                let (azimuth_rad, range_m) = camera::camera_azimuth(cam.camera_from_map, x, y, cam.track_z_m);
                camera::Sighting { azimuth_rad, range_m }
            };
            let nearest_box = |s: &camera::Sighting| {
                cam.boxes.iter().map(|b| crate::geometry::azimuth_distance(b.center_rad, s.azimuth_rad)).fold(f64::INFINITY, f64::min)
            };
            // Two hypotheses for a fast track the LiDAR lost: still walking (where it will
            // be) or stopped (where it was last measured); the camera tells them apart.
            // A slow one, or one lost for longer than `moving_coast_frames`, is stopped.
            // The third: whether the box's bearing measures the walk (`camera_update`): a
            // walk across the line of sight (faster across it than
            // `static_hold_max_speed_mps`), or any walk the last box measured in range too
            // (a box as tall as a standing person). Such a walk may go on past
            // `moving_coast_frames`; a walk along the bearing with no range looks the same
            // as a stop.
            let across = |t: &Track| t.speed_across(cam);
            let hypothesis = |t: &Track| -> (camera::Sighting, bool, bool) {
                let [vx, vy] = t.kf.velocity();
                let crossing = cfg.camera_update && (across(t) > cfg.static_hold_max_speed_mps || t.ranged_on_camera);
                let fast = vx.hypot(vy) > cfg.static_hold_max_speed_mps && (t.lidar_misses < cfg.moving_coast_frames || crossing);
                let held = sight_at(if fast { t.last_measurement } else { t.kf.position() });
                if !fast {
                    return (held, true, false);
                }
                let walking = sight_at(t.kf.predicted_position(dt));
                if nearest_box(&held) < nearest_box(&walking) { (held, true, false) } else { (walking, false, cfg.camera_update) }
            };
            let candidates: Vec<(usize, camera::Sighting, bool, bool)> = self
                .tracks
                .iter()
                .enumerate()
                .filter(|(i, t)| {
                    track_obs[*i].is_none()
                        && track_support[*i].is_none()
                        && t.confirmed
                        && may_hold(t)
                        && (cfg.camera_hold_unlabelled || t.label(cfg.min_label_votes).0 == Label::Person)
                })
                .map(|(i, t)| {
                    let (s, held, follow) = hypothesis(t);
                    (i, s, held, follow)
                })
                .filter(|(_, s, _, _)| s.range_m <= cam.max_range_m)
                .collect();
            // Tracks that this frame's objects support hide what lies behind them too.
            let occluders: Vec<camera::Sighting> = self
                .tracks
                .iter()
                .enumerate()
                .filter(|(i, t)| {
                    (track_obs[*i].is_some() || track_support[*i].is_some())
                        && t.confirmed
                        && t.label(cfg.min_label_votes).0 == Label::Person
                })
                .map(|(_, t)| sight_at(t.kf.position()))
                .collect();
            let sightings: Vec<camera::Sighting> = candidates.iter().map(|c| c.1).collect();
            for (k, b) in camera::match_front_most(&sightings, &occluders, cam.boxes, cam.gate_margin_rad, cam.occlusion_margin_m) {
                track_box[candidates[k].0] = Some(b);
                track_held[candidates[k].0] = candidates[k].2;
                track_followed[candidates[k].0] = candidates[k].3;
            }
        }

        // 3. Apply the life rules and the filter steps.
        let was_confirmed: Vec<bool> = self.tracks.iter().map(|t| t.confirmed).collect();
        // A confirmed person track nothing fed, hidden behind a person whose track an
        // object or a still cluster of this frame fed (not behind a ghost of the grid).
        let shadows: Vec<Shadow> = match camera {
            Some(cam) if cfg.occlusion_hold_ms > 0 => self
                .tracks
                .iter()
                .enumerate()
                .filter(|(_, t)| t.confirmed && t.label(cfg.min_label_votes).0 == Label::Person)
                .filter_map(|(i, _)| track_obs[i].map(|j| &observations[j]).or(track_support[i].map(|j| &support.clusters[j])))
                .filter(|o| o.x.is_finite() && o.y.is_finite())
                .map(|o| Shadow::of(cam, o, cfg.occlusion_half_width_m))
                .collect(),
            _ => Vec::new(),
        };
        let occlusion_ns = i64::try_from(cfg.occlusion_hold_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
        let scan = support.scan.filter(|_| cfg.occlusion_by_scan && cfg.occlusion_hold_ms > 0);
        // What hides a track (`None`: nothing): the velocity's time constant while held, s.
        let occluded = |t: &Track| -> Option<f64> {
            let eligible = (!shadows.is_empty() || scan.is_some())
                && !t.lost_in_open
                && t.confirmed
                && t.label(cfg.min_label_votes).0 == Label::Person
                && stamp_ns.saturating_sub(t.last_cue_ns) <= occlusion_ns;
            let cam = camera.filter(|_| eligible)?;
            let at = t.kf.predicted_position(dt);
            if shadows.iter().any(|s| s.hides(cam, at, t.half_width, cfg.occlusion_gap_m)) {
                return Some(cfg.occlusion_velocity_s);
            }
            scan.is_some_and(|scan| (scan.0)(at, t.half_width.max(cfg.occlusion_half_width_m))).then_some(cfg.occlusion_scan_velocity_s)
        };
        for (i, t) in self.tracks.iter_mut().enumerate() {
            t.age = t.age.saturating_add(1);
            let fed = track_obs[i].map(|j| (observations[j], true)).or(track_support[i].map(|j| (support.clusters[j], false)));
            if let Some((o, moving)) = fed {
                t.kf.predict(dt, cfg.sigma_accel_mps2);
                if t.kf.update_position([o.x, o.y], r).is_err() {
                    t.kf = ConstantVelocityKf::new([o.x, o.y], [0.0, 0.0], cfg.sigma_measurement_m, cfg.sigma_initial_velocity_mps);
                }
                // A still cluster is cells the grid does not see move: its worker stands
                // (or shuffles), and the track's velocity fades rather than carry him off.
                if !moving && support.velocity_fade_s > 0.0 {
                    t.kf.fade_velocity((-dt / support.velocity_fade_s).exp());
                }
                t.life = cfg.life_max;
                t.hits += 1;
                t.confirmed |= t.hits >= cfg.min_hits;
                // A still cluster with no box says nothing of the label.
                if moving || o.label.is_some() {
                    t.vote(o.label, cfg.label_vote_decay);
                }
                t.half_width += cfg.half_width_alpha * (o.half_width - t.half_width);
                t.last_measurement = [o.x, o.y];
                t.last_lidar_ns = stamp_ns;
                if moving || o.label.is_some() {
                    t.last_cue_ns = stamp_ns;
                }
                t.lidar_misses = 0;
                t.lost_in_open = false;
                t.ranged_on_camera = false;
                t.hidden_since_ns = None;
                t.held_since_lidar = false;
                t.lidar = true;
                t.camera = o.label.is_some();
                counts.associated += 1;
                counts.held_by_lidar += u32::from(!moving);
            } else if let (Some(b), Some(cam)) = (track_box[i], camera) {
                t.lidar_misses = t.lidar_misses.saturating_add(1);
                let cue = cam.boxes[b];
                t.lost_in_open = false;
                t.ranged_on_camera = false;
                // Held hidden until this frame: where the hold predicted him is where he is
                // held now (`occlusion_hold_where_predicted`).
                if t.hidden_since_ns.take().is_some() && cfg.occlusion_hold_where_predicted && track_held[i] {
                    t.last_measurement = t.kf.position();
                }
                if !track_held[i] {
                    // Walking and missed by the LiDAR this frame: predicted, not snapped back.
                    t.kf.predict(dt, cfg.sigma_accel_mps2);
                    // ... and moved onto the box's bearing: the camera follows him. Where
                    // it measured the walk, that is his last measured position.
                    let ranged = cue.range.is_some_and(|g| g.near_m > 0.0);
                    let measured = ranged || t.speed_across(cam) > cfg.static_hold_max_speed_mps;
                    if track_followed[i]
                        && let Some((z, r)) = box_measurement(cam, &cue, t.kf.position(), cfg.camera_sigma_bearing_deg.to_radians())
                        && t.kf.update_position(z, r).is_ok()
                        && measured
                    {
                        t.last_measurement = t.kf.position();
                    }
                    t.ranged_on_camera = track_followed[i] && ranged;
                } else {
                    // Temporarily static: no motion prediction; time still adds uncertainty.
                    t.kf.p += crate::kalman::process_noise(dt, cfg.sigma_accel_mps2);
                    // Stopped and held where the scan sees through, on a box as tall as a
                    // standing person: moved onto the body the scan sees beyond on the box's
                    // bearing, where the box's rows admit it.
                    let [vx, vy] = t.kf.velocity();
                    let stopped = vx.hypot(vy) <= cfg.static_hold_max_speed_mps;
                    let whole = cue.range.is_some_and(|g| g.near_m > 0.0);
                    if let Some(through) = support.through.filter(|_| cfg.held_scan_range && stopped && whole)
                        && let Some(at) = on_bearing(cam, &cue, t.last_measurement)
                        && let Some(body) = (through.0)(at, t.half_width.max(cfg.occlusion_half_width_m))
                        && cue
                            .range
                            .is_some_and(|g| g.admits(camera::camera_azimuth(cam.camera_from_map, body[0], body[1], cam.track_z_m).1))
                    {
                        // Where it was held is refuted: the filter starts again there, still.
                        t.kf = ConstantVelocityKf::new(body, [0.0, 0.0], cfg.sigma_measurement_m, cfg.sigma_static_velocity_mps);
                        t.last_measurement = body;
                        counts.held_on_scan += 1;
                    }
                    let held = t.last_measurement;
                    if t.kf.update_static(held, cfg.sigma_static_position_m, cfg.sigma_static_velocity_mps).is_err() {
                        t.kf = ConstantVelocityKf::new(held, [0.0, 0.0], cfg.sigma_static_position_m, cfg.sigma_static_velocity_mps);
                    }
                }
                t.life = (t.life + cfg.camera_life_bonus).min(cfg.life_max);
                t.last_cue_ns = stamp_ns;
                t.vote(Some((cue.label, cue.score)), cfg.label_vote_decay);
                t.lidar = false;
                t.camera = true;
                counts.camera_confirmed += 1;
            } else if let Some(velocity_s) = occluded(t) {
                // Hidden behind a body in front: predicted without losing life, its
                // velocity fading with `occlusion_velocity_s` (a walker overtaken on the
                // robot's line of sight walks on behind the other; one who stopped there,
                // or turned, is not walked through the walls for the whole hold); behind
                // what the scan shows, with `occlusion_scan_velocity_s`.
                t.kf.predict(dt, cfg.sigma_accel_mps2);
                t.kf.fade_velocity((-dt / velocity_s.max(1e-3)).exp());
                t.lidar_misses = t.lidar_misses.saturating_add(1);
                t.lidar = false;
                t.camera = false;
                t.ranged_on_camera = false;
                t.hidden_since_ns.get_or_insert(stamp_ns);
                t.held_since_lidar = true;
                counts.held_by_occlusion += 1;
            } else {
                t.kf.predict(dt, cfg.sigma_accel_mps2);
                t.lidar_misses = t.lidar_misses.saturating_add(1);
                t.lost_in_open = true;
                t.ranged_on_camera = false;
                t.hidden_since_ns = None;
                // A tentative track survives misses while it can still reach min_hits
                // within its confirmation window.
                let can_confirm = t.age < cfg.confirm_window_frames && t.hits + (cfg.confirm_window_frames - t.age) >= cfg.min_hits;
                t.life = if t.confirmed {
                    t.life.saturating_sub(1)
                } else if can_confirm {
                    t.life
                } else {
                    0
                };
                t.lidar = false;
                t.camera = false;
                counts.coasted += 1;
            }
            if !t.confirmed && t.age >= cfg.confirm_window_frames {
                t.life = 0;
            }
        }
        // 3b. Tracks confirmed in this frame near where a remembered one died take it back.
        counts.reacquired = self.reacquire(stamp_ns, &was_confirmed);
        let before = self.tracks.len();
        if cfg.reacquire_ms > 0 {
            let min_votes = cfg.min_label_votes;
            let lost = self.tracks.iter().filter(|t| t.life == 0 && t.confirmed).map(|t| {
                let person = t.label(min_votes).0 == Label::Person;
                if t.held_since_lidar {
                    Lost { id: t.id, position: t.last_measurement, died_ns: t.last_lidar_ns, person }
                } else {
                    Lost { id: t.id, position: t.kf.position(), died_ns: stamp_ns, person }
                }
            });
            self.lost.extend(lost);
        }
        self.tracks.retain(|t| t.life > 0);
        counts.deleted = (before - self.tracks.len()) as u32;

        // 4. Births from unmatched objects, not on a person an object fed this frame
        // (`lidar`: fed by an object or a still cluster in step 3).
        let fed_people: Vec<[f64; 2]> = if cfg.birth_clearance_m > 0.0 {
            self.tracks
                .iter()
                .filter(|t| t.lidar && t.confirmed && t.label(cfg.min_label_votes).0 == Label::Person)
                .map(|t| t.kf.position())
                .collect()
        } else {
            Vec::new()
        };
        for (j, o) in observations.iter().enumerate() {
            if obs_used[j] || !(o.x.is_finite() && o.y.is_finite()) {
                continue;
            }
            if fed_people.iter().any(|p| (p[0] - o.x).hypot(p[1] - o.y) < cfg.birth_clearance_m) {
                counts.births_beside_tracks += 1;
                continue;
            }
            let mut t = Track {
                id: self.next_id,
                kf: ConstantVelocityKf::new([o.x, o.y], [0.0, 0.0], cfg.sigma_measurement_m, cfg.sigma_initial_velocity_mps),
                half_width: o.half_width,
                life: cfg.life_max,
                hits: 1,
                age: 1,
                confirmed: cfg.min_hits <= 1,
                votes: [0.0; Label::ALL.len()],
                observations: 0.0,
                last_measurement: [o.x, o.y],
                last_lidar_ns: stamp_ns,
                last_cue_ns: stamp_ns,
                lidar_misses: 0,
                lost_in_open: false,
                reacquire_window: 0,
                ranged_on_camera: false,
                hidden_since_ns: None,
                held_since_lidar: false,
                lidar: true,
                camera: o.label.is_some(),
            };
            t.vote(o.label, cfg.label_vote_decay);
            self.next_id += 1;
            self.tracks.push(t);
            counts.born += 1;
        }
        counts
    }

    /// Where still clusters may hold person tracks at `stamp_ns` (see
    /// [`Tracker::step_supported`]): the predicted and, for tracks the LiDAR lost, the
    /// last measured positions of the confirmed person tracks within `max_ms` of their
    /// last moving object or box.
    pub fn hold_points(&self, stamp_ns: i64, max_ms: u64) -> Vec<[f64; 2]> {
        let dt = self.last_stamp_ns.map_or(0.0, |prev| (stamp_ns.saturating_sub(prev)) as f64 * 1e-9).max(0.0);
        let hold_ns = i64::try_from(max_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
        self.tracks
            .iter()
            .filter(|t| {
                t.confirmed && t.label(self.config.min_label_votes).0 == Label::Person && stamp_ns.saturating_sub(t.last_cue_ns) <= hold_ns
            })
            .flat_map(|t| t.hold_points(dt).into_iter().flatten())
            .collect()
    }

    /// Gives the tracks confirmed in this step (`was_confirmed` false) the ids of
    /// remembered tracks within reach (an optimal assignment on distance); forgets what
    /// is older than `reacquire_ms`. How many took one back.
    fn reacquire(&mut self, stamp_ns: i64, was_confirmed: &[bool]) -> u32 {
        let cfg = &self.config;
        let keep_ns = i64::try_from(cfg.reacquire_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
        self.lost.retain(|l| stamp_ns.saturating_sub(l.died_ns) <= keep_ns);
        let is_person = |t: &Track| t.label(cfg.min_label_votes).0 == Label::Person;
        let mut fresh: Vec<usize> = (0..was_confirmed.len()).filter(|&i| !was_confirmed[i] && self.tracks[i].confirmed).collect();
        // Confirmed unlabelled a few frames ago and a person now: it may take a lost
        // person's id at his reach, which it could not while unlabelled.
        fresh.extend(
            (0..was_confirmed.len()).filter(|&i| was_confirmed[i] && self.tracks[i].reacquire_window > 0 && is_person(&self.tracks[i])),
        );
        for t in &mut self.tracks {
            t.reacquire_window = t.reacquire_window.saturating_sub(1);
        }
        for &i in &fresh {
            let t = &mut self.tracks[i];
            let just_confirmed = !was_confirmed[i];
            t.reacquire_window = if just_confirmed && !is_person(t) { cfg.reacquire_label_frames } else { 0 };
        }
        // Confirmed tracks lost in the open that have coasted for `reacquire_coasting_frames`:
        // dying, and remembered like the dead (`Lost`) since the LiDAR last fed them (a box
        // holds a stopped track where the LiDAR last put it, not where its worker walked).
        // So are tracks held hidden that long (`occlusion_hold_ms`): a track confirmed
        // within reach is their worker come out where the hold did not expect him.
        let n = cfg.reacquire_coasting_frames;
        let coasting: Vec<usize> = if n == 0 {
            Vec::new()
        } else {
            (0..was_confirmed.len())
                // Lost in the open is set only by this frame's coasting branch, and cleared
                // by anything that feeds a track: nothing fed these this frame.
                .filter(|&i| {
                    let t = &self.tracks[i];
                    was_confirmed[i] && (t.lost_in_open || t.hidden_since_ns.is_some()) && t.lidar_misses >= n
                })
                .collect()
        };
        if fresh.is_empty() || (self.lost.is_empty() && coasting.is_empty()) {
            return 0;
        }
        let remembered: Vec<Lost> = self
            .lost
            .iter()
            .cloned()
            .chain(coasting.iter().map(|&i| Lost {
                id: self.tracks[i].id,
                position: self.tracks[i].kf.position(),
                died_ns: self.tracks[i].last_lidar_ns,
                person: self.tracks[i].label(cfg.min_label_votes).0 == Label::Person,
            }))
            .collect();
        let mut costs = CostMatrix::new(fresh.len(), remembered.len());
        for (a, &i) in fresh.iter().enumerate() {
            let p = self.tracks[i].kf.position();
            let person = is_person(&self.tracks[i]);
            for (b, l) in remembered.iter().enumerate() {
                // A walking pace only from a person lost to a person found: an unlabelled
                // track may be the machine driving past where the worker was lost, and a
                // machine's or a ghost's lost track is no worker walking on out of sight.
                let speed = if person && l.person { cfg.reacquire_speed_mps } else { cfg.reacquire_unlabelled_speed_mps };
                let since_s = stamp_ns.saturating_sub(l.died_ns) as f64 * 1e-9;
                let reach = (cfg.reacquire_gate_m + speed * since_s).min(cfg.reacquire_max_m);
                let d = (p[0] - l.position[0]).hypot(p[1] - l.position[1]);
                if d <= reach {
                    // A person found: a lost person in reach before a machine's track nearer.
                    let mixed = person && !l.person;
                    costs.set(a, b, d + if mixed { cfg.reacquire_mixed_penalty_m } else { 0.0 });
                }
            }
        }
        let pairs = assign::solve_assignment(&costs);
        let mut taken = vec![false; self.lost.len()];
        for &(a, b) in &pairs {
            // The id only: the label is earned again (a ghost born where a worker was
            // lost must not start as a person).
            self.tracks[fresh[a]].id = remembered[b].id;
            self.tracks[fresh[a]].reacquire_window = 0;
            match b.checked_sub(self.lost.len()) {
                None => taken[b] = true,
                // The coasting track gave its id away: it goes, and is not remembered.
                Some(c) => {
                    let old = &mut self.tracks[coasting[c]];
                    old.life = 0;
                    old.confirmed = false;
                }
            }
        }
        let mut k = 0;
        self.lost.retain(|_| {
            k += 1;
            !taken[k - 1]
        });
        pairs.len() as u32
    }

    /// Confirmed tracks, in id order.
    pub fn reports(&self) -> Vec<TrackReport> {
        let mut out: Vec<TrackReport> = self
            .tracks
            .iter()
            .filter(|t| t.confirmed)
            .map(|t| {
                let [x, y] = t.kf.position();
                let [vx, vy] = t.kf.velocity();
                let (label, confidence) = t.label(self.config.min_label_votes);
                let state = if vx.hypot(vy) >= self.config.stationary_speed_mps { MotionState::Moving } else { MotionState::Stationary };
                TrackReport {
                    id: t.id,
                    label,
                    confidence,
                    x,
                    y,
                    vx,
                    vy,
                    half_width: t.half_width,
                    state,
                    life: t.life,
                    covariance: t.kf.position_covariance(),
                    lidar: t.lidar,
                    camera: t.camera,
                }
            })
            .collect();
        out.sort_by_key(|r| r.id);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const DT_NS: i64 = 100_000_000;

    fn obs(x: f64, y: f64) -> Observation {
        Observation { x, y, half_width: 0.3, label: None }
    }

    /// A camera 3 m behind the origin along -x, 1 m up, and a person box on its bearing 0
    /// (the +x axis).
    fn camera_behind_at_bearing_zero() -> (Isometry3<f64>, [AzimuthBox; 1]) {
        let camera_from_map = Isometry3::new(Vector3::new(-3.0, 0.0, 1.0), Vector3::zeros()).inverse();
        (camera_from_map, [AzimuthBox::new(0.0, 0.05, Label::Person, 0.8)])
    }

    fn cues<'a>(camera_from_map: &'a Isometry3<f64>, boxes: &'a [AzimuthBox]) -> CameraCues<'a> {
        CameraCues { camera_from_map, track_z_m: 1.0, boxes, gate_margin_rad: 0.05, max_range_m: 15.0, occlusion_margin_m: 1.5 }
    }

    /// A tracker that followed a person walking along +x at 1 m/s for 2 s from the
    /// origin, and the stamp of the next frame.
    fn walked_along_x(cfg: &TrackerConfig) -> (Tracker, i64) {
        let mut tr = Tracker::new(cfg);
        for k in 0..20 {
            tr.step(k * DT_NS, &[person(0.1 * k as f64, 0.0)], None);
        }
        (tr, 20 * DT_NS)
    }

    fn person(x: f64, y: f64) -> Observation {
        Observation { label: Some((Label::Person, 0.9)), ..obs(x, y) }
    }

    #[test]
    fn a_body_cut_in_two_starts_no_second_track_a_neighbour_does() {
        // Walking along +x; from 2 s on the grid also gives a second object `beside` m to
        // his side (his body cut in two, or a worker walking with him).
        let run = |cfg: &TrackerConfig, beside: f64| {
            let (mut tr, mut stamp) = walked_along_x(cfg);
            let mut steps = StepCounts::default();
            for k in 0..10 {
                let x = 2.0 + 0.1 * k as f64;
                let s = tr.step(stamp, &[person(x, 0.0), obs(x, beside)], None);
                steps.births_beside_tracks += s.births_beside_tracks;
                stamp += DT_NS;
            }
            (tr.reports().len(), steps.births_beside_tracks)
        };
        let cfg = TrackerConfig::default();
        assert_eq!(run(&cfg, 0.3), (1, 10), "the second piece of his body starts nothing");
        assert_eq!(run(&TrackerConfig { birth_clearance_m: 0.0, ..cfg.clone() }, 0.3), (2, 0), "off: a track on it");
        assert_eq!(run(&cfg, 0.6), (2, 0), "a worker beside him gets his own track");
    }

    /// A worker tracked for 2 s, lost for 3 s (his track dies), then seen again at
    /// `(x, y)`: the id of the track that follows him then.
    fn id_after_a_loss(cfg: &TrackerConfig, x: f64, y: f64) -> (u64, u64) {
        id_after_a_loss_of(cfg, person(0.0, 0.0), person(x, y), 0)
    }

    /// [`id_after_a_loss`] of an object labelled as `walked` (its position unused), found
    /// again as `found`, and then seen there with a person box for `boxed_after` frames.
    fn id_after_a_loss_of(cfg: &TrackerConfig, walked: Observation, found: Observation, boxed_after: u32) -> (u64, u64) {
        let mut tr = Tracker::new(cfg);
        for k in 0..20 {
            tr.step(k * DT_NS, &[Observation { x: 0.1 * k as f64, y: 0.0, ..walked }], None);
        }
        let start = 20 * DT_NS;
        let first = tr.reports()[0].id;
        let mut stamp = start;
        for _ in 0..30 {
            tr.step(stamp, &[], None);
            stamp += DT_NS;
        }
        assert!(tr.reports().is_empty(), "dead after life_max frames");
        for _ in 0..cfg.min_hits {
            tr.step(stamp, &[found], None);
            stamp += DT_NS;
        }
        for _ in 0..boxed_after {
            tr.step(stamp, &[person(found.x, found.y)], None);
            stamp += DT_NS;
        }
        let now = tr.reports();
        assert_eq!(now.len(), 1, "{now:?}");
        (first, now[0].id)
    }

    #[test]
    fn a_worker_found_between_his_lost_track_and_a_machines_takes_his_own_id() {
        // A worker (person boxes) and a dumper (none) come to a stop 1.6 m apart, and both
        // are lost. The worker is found 1 m from where his track died, 0.6 m from where
        // the dumper's did: both within reach.
        let run = |cfg: &TrackerConfig| {
            let mut tr = Tracker::new(cfg);
            let dumper = |x: f64| Observation { half_width: 0.6, ..obs(x, 1.6) };
            for k in 0..30 {
                let x = (0.1 * k as f64).min(2.0);
                tr.step(k * DT_NS, &[person(x, 0.0), dumper(x)], None);
            }
            let reps = tr.reports();
            let id_of = |y: f64| reps.iter().find(|r| (r.y - y).abs() < 0.2).map(|r| (r.id, r.label)).expect("tracked");
            let (worker, dumper_id) = (id_of(0.0), id_of(1.6));
            assert_eq!((worker.1, dumper_id.1), (Label::Person, Label::Unknown));
            let mut stamp = 30 * DT_NS;
            for _ in 0..25 {
                tr.step(stamp, &[], None);
                stamp += DT_NS;
            }
            assert!(tr.reports().is_empty(), "both lost");
            for _ in 0..cfg.min_hits {
                tr.step(stamp, &[person(2.0, 1.0)], None);
                stamp += DT_NS;
            }
            let now = tr.reports();
            assert_eq!((now.len(), now[0].label), (1, Label::Person), "{now:?}");
            (now[0].id, worker.0, dumper_id.0)
        };
        let cfg = TrackerConfig::default();
        assert!(cfg.reacquire_mixed_penalty_m >= cfg.reacquire_max_m);
        let (found, worker, _) = run(&cfg);
        assert_eq!(found, worker, "his own id, not the nearer dumper's");
        // Nearest wins without the penalty.
        let (found, _, dumper) = run(&TrackerConfig { reacquire_mixed_penalty_m: 0.0, ..cfg });
        assert_eq!(found, dumper);
    }

    #[test]
    fn a_worker_found_again_near_where_his_track_died_gets_its_id_back() {
        let cfg = TrackerConfig::default();
        // Died at about x = 2.9 (coasted on 1 m/s for life_max frames); found 0.6 m on.
        let (first, again) = id_after_a_loss(&cfg, 3.5, 0.0);
        assert_eq!(again, first);
        // Out of reach (beyond reacquire_max_m, 3 m): a new worker.
        let (first, again) = id_after_a_loss(&cfg, 6.0, 2.0);
        assert_ne!(again, first);
        // Forgetting at once (the paper): a new id.
        let (first, again) = id_after_a_loss(&TrackerConfig { reacquire_ms: 0, ..cfg.clone() }, 3.5, 0.0);
        assert_ne!(again, first);
        // Remembered only for reacquire_ms.
        let (first, again) = id_after_a_loss(&TrackerConfig { reacquire_ms: 1_000, ..cfg }, 3.5, 0.0);
        assert_ne!(again, first);
    }

    #[test]
    fn a_worker_who_walked_on_out_of_sight_is_found_within_a_walking_paces_reach() {
        // His track died at about x = 2.9; he walked on unseen and is found 2.3 m on, 2.3 s
        // after it died (when his new track is confirmed).
        let cfg = TrackerConfig::default();
        assert_eq!(cfg.reacquire_speed_mps, 1.0);
        // Reach 1 m + 1 m/s x 2.3 s, capped at 3 m: the same worker.
        let (first, again) = id_after_a_loss(&cfg, 5.2, 0.0);
        assert_eq!(again, first);
        // At 0.3 m/s the reach is 1.7 m: a new id.
        let (first, again) = id_after_a_loss(&TrackerConfig { reacquire_speed_mps: 0.3, ..cfg.clone() }, 5.2, 0.0);
        assert_ne!(again, first);
        // A track lost unlabelled (a machine, a ghost) reaches at
        // reacquire_unlabelled_speed_mps, 0.3 m/s: a new id 2.3 m on...
        let (first, again) = id_after_a_loss_of(&cfg, obs(0.0, 0.0), obs(5.2, 0.0), 0);
        assert_ne!(again, first);
        // ... though 1.5 m on it is within reach.
        let (first, again) = id_after_a_loss_of(&cfg, obs(0.0, 0.0), obs(4.4, 0.0), 0);
        assert_eq!(again, first);
        let fast = TrackerConfig { reacquire_unlabelled_speed_mps: 1.0, ..cfg.clone() };
        let (first, again) = id_after_a_loss_of(&fast, obs(0.0, 0.0), obs(5.2, 0.0), 0);
        assert_eq!(again, first);
        // So does a person lost, to a track confirmed unlabelled (a machine driving past?)...
        let (first, again) = id_after_a_loss_of(&cfg, person(0.0, 0.0), obs(5.2, 0.0), 0);
        assert_ne!(again, first);
        // ... until the camera calls it a person, within reacquire_label_frames (10): then
        // it takes his id at his reach.
        let (first, again) = id_after_a_loss_of(&cfg, person(0.0, 0.0), obs(5.2, 0.0), 3);
        assert_eq!(again, first);
        // With no window (0), only the labels at confirmation count: a new worker.
        let late = TrackerConfig { reacquire_label_frames: 0, ..cfg };
        let (first, again) = id_after_a_loss_of(&late, person(0.0, 0.0), obs(5.2, 0.0), 3);
        assert_ne!(again, first);
    }

    #[test]
    fn a_worker_found_again_beside_his_coasting_track_takes_its_id() {
        // Walked along +x for 2 s (his track at x = 1.9), missed for 3 frames, then seen
        // 0.9 m to the side of where his track coasts: out of the gate, so a new track.
        let run = |reacquire_coasting_frames: u32| {
            let cfg = TrackerConfig { reacquire_coasting_frames, ..TrackerConfig::default() };
            let (mut tr, mut stamp) = walked_along_x(&cfg);
            let first = tr.reports()[0].id;
            for _ in 0..3 {
                tr.step(stamp, &[], None);
                stamp += DT_NS;
            }
            for _ in 0..cfg.min_hits {
                tr.step(stamp, &[person(2.0, 0.9)], None);
                stamp += DT_NS;
            }
            (first, tr.reports())
        };
        let (first, now) = run(2);
        assert_eq!(now.len(), 1, "the coasting track went: {now:?}");
        assert_eq!(now[0].id, first);
        assert!((now[0].x - 2.0).hypot(now[0].y - 0.9) < 0.1, "{now:?}");
        // Off: the new track has a new id, and the old one coasts on beside it.
        let (first, now) = run(0);
        assert_eq!(now.len(), 2, "{now:?}");
        assert!(now.iter().any(|t| t.id == first) && now.iter().any(|t| t.id != first));
    }

    #[test]
    fn a_confirmed_track_is_associated_before_a_tentative_one_that_fits_better() {
        // A worker walks along +x at 1 m/s and stops at x = 2; for one frame he is two
        // objects (a tentative track is born on the second, 0.35 m off), then one again,
        // nearer the tentative track than his confirmed track's prediction.
        let run = |confirmed_first: bool| {
            // (No id handed over from a coasting track: the assignment alone.)
            let cfg = TrackerConfig { confirmed_first, reacquire_coasting_frames: 0, ..TrackerConfig::default() };
            let mut tr = Tracker::new(&cfg);
            for k in 0..10 {
                tr.step(k * DT_NS, &[obs(1.0 + 0.1 * k as f64, 2.0)], None);
            }
            let id = tr.reports()[0].id;
            tr.step(10 * DT_NS, &[obs(2.0, 2.0), obs(2.0, 2.35)], None);
            for k in 11..14 {
                tr.step(k * DT_NS, &[obs(2.0, 2.3)], None);
            }
            let near: Vec<u64> = tr.reports().iter().filter(|t| (t.x - 2.0).hypot(t.y - 2.3) < 0.3).map(|t| t.id).collect();
            (id, near)
        };
        let (id, near) = run(true);
        assert_eq!(near, vec![id], "the worker keeps his id");
        let (id, near) = run(false);
        assert!(!near.contains(&id) && near.len() == 1, "one assignment: the newcomer took him ({near:?}, was {id})");
    }

    #[test]
    fn tracks_confirm_after_min_hits_and_die_after_life() {
        let cfg = TrackerConfig::default();
        let mut tr = Tracker::new(&cfg);
        for k in 0..3 {
            tr.step(k * DT_NS, &[obs(1.0 + 0.1 * k as f64, 2.0)], None);
            assert_eq!(tr.reports().len(), usize::from(k == 2));
        }
        // Life: full on association, minus one per missed frame, deleted at zero.
        for k in 3..3 + i64::from(cfg.life_max) {
            tr.step(k * DT_NS, &[], None);
            let left = tr.reports();
            if k < 2 + i64::from(cfg.life_max) {
                assert_eq!(left.len(), 1);
                assert_eq!(left[0].life, cfg.life_max - (k - 2) as u32);
            } else {
                assert!(left.is_empty(), "deleted at life 0");
            }
        }
    }

    #[test]
    fn association_resets_life_and_tentative_misses_are_dropped() {
        let cfg = TrackerConfig::default();
        let mut tr = Tracker::new(&cfg);
        for k in 0..4 {
            tr.step(k * DT_NS, &[obs(1.0, 1.0)], None);
        }
        tr.step(4 * DT_NS, &[], None);
        tr.step(5 * DT_NS, &[], None);
        assert_eq!(tr.reports()[0].life, cfg.life_max - 2);
        tr.step(6 * DT_NS, &[obs(1.0, 1.0)], None);
        assert_eq!(tr.reports()[0].life, cfg.life_max);
        // A tentative track seen once lives while it can still get min_hits (3) within
        // confirm_window_frames (5) of its birth: two more misses, not three.
        tr.step(7 * DT_NS, &[obs(1.0, 1.0), obs(5.0, 5.0)], None);
        assert_eq!(tr.tracks.len(), 2);
        for k in 8..10 {
            tr.step(k * DT_NS, &[obs(1.0, 1.0)], None);
            assert_eq!(tr.tracks.len(), 2, "frame {k}");
        }
        tr.step(10 * DT_NS, &[obs(1.0, 1.0)], None);
        assert_eq!(tr.tracks.len(), 1);
        // With the window at min_hits (the paper's reading) it is gone at its first miss.
        let paper = TrackerConfig { confirm_window_frames: cfg.min_hits, ..cfg.clone() };
        let mut tr = Tracker::new(&paper);
        tr.step(0, &[obs(5.0, 5.0)], None);
        tr.step(DT_NS, &[], None);
        assert!(tr.tracks.is_empty());
        // Two hits and a miss within the window still confirm (k of n).
        let mut tr = Tracker::new(&cfg);
        let seen = [obs(5.0, 5.0)];
        for (k, hit) in [true, false, true, true].into_iter().enumerate() {
            tr.step(k as i64 * DT_NS, if hit { &seen[..] } else { &[] }, None);
        }
        assert_eq!(tr.reports().len(), 1);
    }

    #[test]
    fn camera_confirmed_stopped_track_keeps_life_and_velocity_converges_to_zero() {
        let cfg = TrackerConfig::default();
        // Walk along +x at 1 m/s with person labels, then stop: LiDAR loses the worker.
        let (mut tr, mut stamp) = walked_along_x(&cfg);
        let moving = tr.reports()[0];
        assert!(moving.vx > 0.8, "{moving:?}");
        assert_eq!(moving.state, MotionState::Moving);
        assert_eq!(moving.label, Label::Person);
        // The camera sits at the origin looking up; the worker is at azimuth ~0.
        let (camera_from_map, boxes) = camera_behind_at_bearing_zero();
        let cues = cues(&camera_from_map, &boxes);
        let mut speeds = Vec::new();
        for _ in 0..60 {
            let c = tr.step(stamp, &[], Some(&cues));
            stamp += DT_NS;
            assert_eq!(c.camera_confirmed, 1);
            let r = tr.reports()[0];
            assert_eq!(r.life, cfg.life_max, "life raised by the camera");
            assert!(r.camera && !r.lidar);
            speeds.push(r.vx.hypot(r.vy));
        }
        let r = tr.reports()[0];
        assert!(speeds[59] < 0.02, "velocity converges to zero: {:?}", &speeds[50..]);
        assert!(speeds.windows(2).skip(3).all(|w| w[1] <= w[0] + 1e-9), "monotone decay");
        assert!((r.x - 1.9).abs() < 0.15, "position held near the last measurement: {}", r.x);
        assert_eq!(r.state, MotionState::Stationary);
        // Without the camera the same track coasts and dies within life_max frames.
        for _ in 0..cfg.life_max {
            tr.step(stamp, &[], None);
            stamp += DT_NS;
        }
        assert!(tr.reports().is_empty());
    }

    #[test]
    fn labels_need_votes() {
        let cfg = TrackerConfig { label_vote_decay: 1.0, ..TrackerConfig::default() };
        let mut tr = Tracker::new(&cfg);
        tr.step(0, &[person(0.0, 0.0)], None);
        tr.step(DT_NS, &[obs(0.0, 0.0)], None);
        tr.step(2 * DT_NS, &[obs(0.0, 0.0)], None);
        assert_eq!(tr.reports()[0].label, Label::Unknown, "one vote is not enough");
        tr.step(3 * DT_NS, &[person(0.0, 0.0)], None);
        let r = tr.reports()[0];
        assert_eq!(r.label, Label::Person);
        assert!((r.confidence - 0.5).abs() < 1e-6);
    }

    #[test]
    fn label_votes_decay_so_the_label_follows_the_camera() {
        let cfg = TrackerConfig { label_vote_decay: 0.8, ..TrackerConfig::default() };
        let mut tr = Tracker::new(&cfg);
        let machine = |x: f64| Observation { label: Some((Label::Vehicle, 0.9)), ..obs(x, 0.0) };
        for k in 0..10 {
            tr.step(k * DT_NS, &[machine(0.0)], None);
        }
        assert_eq!(tr.reports()[0].label, Label::Vehicle);
        for k in 10..16 {
            tr.step(k * DT_NS, &[person(0.0, 0.0)], None);
        }
        let r = tr.reports()[0];
        assert_eq!(r.label, Label::Person, "six recent person votes outweigh ten old ones at decay 0.8");
        assert!(r.confidence > 0.5 && r.confidence <= 1.0, "{}", r.confidence);
    }

    #[test]
    fn a_walker_missed_by_the_lidar_is_predicted_not_pulled_back() {
        let cfg = TrackerConfig::default();
        let (mut tr, mut stamp) = walked_along_x(&cfg);
        // Camera at (-3, 0); the walker goes on along +x, on the camera's bearing 0.
        let (camera_from_map, boxes) = camera_behind_at_bearing_zero();
        let cues = cues(&camera_from_map, &boxes);
        // One LiDAR miss: the track moves on at walking speed, then takes the next object.
        tr.step(stamp, &[], Some(&cues));
        stamp += DT_NS;
        let r = tr.reports()[0];
        assert!(r.x > 1.95 && r.vx > 0.8, "predicted through the miss: {r:?}");
        tr.step(stamp, &[person(2.1, 0.0)], None);
        let r = tr.reports()[0];
        assert!(r.vx > 0.8 && (r.x - 2.1).abs() < 0.1, "{r:?}");
    }

    /// A camera at the origin, 1 m up (map z 1 = the tracks' z), looking along +x.
    fn camera_at_origin() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros()).inverse()
    }

    /// Two workers, one 2 m out on the camera's bearing 0 and one 4 m out 0.3 m beside it
    /// (about 4 degrees apart), both tracked as persons for 2 s; then the LiDAR and the
    /// camera see only the near one for `hidden` frames and both again after. The ids of
    /// the far worker's track before and after (the reported track on him then), and
    /// whether it was reported all along.
    fn far_worker_hidden(cfg: &TrackerConfig, hidden: i64, far_lost_first: bool) -> (u64, Option<u64>, bool) {
        far_worker_hidden_out_at(cfg, hidden, far_lost_first, person(4.0, 0.3))
    }

    /// [`far_worker_hidden`], the far worker coming out at `out`.
    fn far_worker_hidden_out_at(cfg: &TrackerConfig, hidden: i64, far_lost_first: bool, out: Observation) -> (u64, Option<u64>, bool) {
        let camera_from_map = camera_at_origin();
        let mut tr = Tracker::new(cfg);
        let (near, far) = (person(2.0, 0.0), person(4.0, 0.3));
        let mut stamp = 0;
        let mut step = |tr: &mut Tracker, objects: &[Observation]| {
            let c = cues(&camera_from_map, &[]);
            tr.step(stamp, objects, Some(&c));
            stamp += DT_NS;
        };
        for _ in 0..20 {
            step(&mut tr, &[near, far]);
        }
        let far_id = tr.reports().iter().find(|r| r.x > 3.0).expect("far worker tracked").id;
        let mut held = true;
        for k in 0..hidden {
            // Lost in the open: the near worker is elsewhere for the first frames.
            let front = if far_lost_first && k < 3 { person(2.0, -2.0) } else { near };
            step(&mut tr, &[front]);
            held &= tr.reports().iter().any(|r| r.id == far_id && (r.x - 4.0).abs() < 0.3 && (r.y - 0.3).abs() < 0.3);
        }
        step(&mut tr, &[near, out]);
        let after = tr.reports().iter().find(|r| (r.x - out.x).hypot(r.y - out.y) < 0.5).map(|r| r.id);
        (far_id, after, held)
    }

    #[test]
    fn a_worker_hidden_behind_another_is_held_until_he_comes_out() {
        let cfg = TrackerConfig { reacquire_ms: 0, ..TrackerConfig::default() };
        // Hidden for 5 s: held where he stood, and his track goes on when he comes out.
        let (id, after, held) = far_worker_hidden(&cfg, 50, false);
        assert!(held, "held while hidden");
        assert_eq!(after, Some(id), "the same track after");
        // Held for at most occlusion_hold_ms after his last object.
        let short = TrackerConfig { occlusion_hold_ms: 2_000, ..cfg.clone() };
        let (id, after, held) = far_worker_hidden(&short, 50, false);
        assert!(!held && after != Some(id), "his track died once the hold ran out");
        // Off: his track dies within life_max frames.
        let off = TrackerConfig { occlusion_hold_ms: 0, ..cfg.clone() };
        let (id, after, held) = far_worker_hidden(&off, 50, false);
        assert!(!held && after != Some(id));
        // Out 1.5 m on from where he was hidden (he walked on behind the other): the held
        // track's gate has widened, so he is the same track...
        let (id, after, _) = far_worker_hidden_out_at(&cfg, 50, false, person(5.5, 0.3));
        assert_eq!(after, Some(id), "the same track 1.5 m on");
        // ... which a track that was not hidden (the worker lost in the open) does not get.
        let (id, after, _) = far_worker_hidden_out_at(&cfg, 5, true, person(5.5, 0.3));
        assert_ne!(after, Some(id));
        // The gate widens at hidden_gate_speed_mps (0.3 m/s): after 5 s hidden it is 2.3 m,
        // so an object 2.6 m from the held track (another body passing) does not feed it;
        // widening at a walking pace (1 m/s, capped at reacquire_max_m, 3 m) it would.
        let beside = person(4.0, 2.9);
        let (id, after, _) = far_worker_hidden_out_at(&cfg, 50, false, beside);
        assert_ne!(after, Some(id));
        let fast = TrackerConfig { hidden_gate_speed_mps: 1.0, ..cfg.clone() };
        let (id, after, _) = far_worker_hidden_out_at(&fast, 50, false, beside);
        assert_eq!(after, Some(id));
        // A side neighbour (less than occlusion_gap_m nearer) hides nothing.
        let gap = TrackerConfig { occlusion_gap_m: 2.5, ..cfg.clone() };
        assert!(!far_worker_hidden(&gap, 50, false).2);
        // Lost in the open (nobody in front) for a few frames, then crossed: not held.
        assert!(!far_worker_hidden(&cfg, 50, true).2);
    }

    /// A worker tracked standing at (4, 0.3) for 2 s, then fed nothing for 3 s while the
    /// scan says `hidden` (something short stands in front of him): whether his track
    /// lives on.
    fn held_by_the_scan(cfg: &TrackerConfig, hidden: bool) -> bool {
        let camera_from_map = camera_at_origin();
        let mut tr = Tracker::new(cfg);
        let mut stamp = 0;
        for _ in 0..20 {
            tr.step(stamp, &[person(4.0, 0.3)], Some(&cues(&camera_from_map, &[])));
            stamp += DT_NS;
        }
        let id = tr.reports()[0].id;
        let behind = |at: [f64; 2], _half_width_m: f64| hidden && (at[0] - 4.0).hypot(at[1] - 0.3) < 1.0;
        let support = Support { scan: Some(ScanShadow(&behind)), ..Support::default() };
        for _ in 0..30 {
            tr.step_supported(stamp, &[], &support, Some(&cues(&camera_from_map, &[])));
            stamp += DT_NS;
        }
        tr.reports().iter().any(|r| r.id == id && (r.x - 4.0).abs() < 0.3)
    }

    #[test]
    fn a_worker_the_scan_shows_hidden_is_held() {
        let cfg = TrackerConfig { reacquire_ms: 0, ..TrackerConfig::default() };
        assert!(held_by_the_scan(&cfg, true), "held while the scan hides him");
        assert!(!held_by_the_scan(&cfg, false), "the scan sees through his spot: gone");
        let off = TrackerConfig { occlusion_by_scan: false, ..cfg.clone() };
        assert!(!held_by_the_scan(&off, true), "off: not held");
    }

    /// A worker tracked standing at (4, 0) for 2 s, then fed for 2 s by still clusters
    /// only, their centres creeping 2 cm a frame along +y (his cells taking some of the
    /// wall's points), then 0.5 s fed nothing: his track's speed and y at the end.
    fn fed_by_creeping_clusters(fade_s: f64) -> (f64, f64) {
        let mut tr = Tracker::new(&TrackerConfig::default());
        let mut stamp = 0;
        for _ in 0..20 {
            tr.step(stamp, &[person(4.0, 0.0)], None);
            stamp += DT_NS;
        }
        for k in 1..=20 {
            let clusters = [obs(4.0, 0.02 * f64::from(k))];
            let support = Support { clusters: &clusters, gate_m: 0.6, max_ms: 10_000, velocity_fade_s: fade_s, ..Support::default() };
            tr.step_supported(stamp, &[], &support, None);
            stamp += DT_NS;
        }
        for _ in 0..5 {
            tr.step(stamp, &[], None);
            stamp += DT_NS;
        }
        let r = tr.reports()[0];
        (r.vx.hypot(r.vy), r.y)
    }

    #[test]
    fn still_clusters_hold_a_worker_without_walking_his_track_off() {
        let (speed, y) = fed_by_creeping_clusters(0.5);
        assert!(speed < 0.1, "{speed}");
        assert!(y < 0.5, "{y}");
        // Off: the filter learns the creep as a walk, and coasts on with it.
        let (speed, y) = fed_by_creeping_clusters(0.0);
        assert!(speed > 0.15, "{speed}");
        assert!(y > 0.45, "{y}");
    }

    /// A worker tracked standing at (3, 0) on the camera's bearing 0 for 2 s; then for 1 s
    /// the LiDAR feeds nothing and a person box on that bearing (its rows' range `gate`)
    /// holds the track, while the scan sees through everything nearer than x = 4.5 and
    /// shows a body at (5, 0). The track's x at the end.
    fn held_where_the_scan_sees_through(cfg: &TrackerConfig, gate: Option<crate::camera::RangeGate>) -> f64 {
        let camera_from_map = camera_at_origin();
        let boxes = [AzimuthBox { range: gate, ..AzimuthBox::new(0.0, 0.05, Label::Person, 0.8) }];
        let mut tr = Tracker::new(cfg);
        let mut stamp = 0;
        for _ in 0..20 {
            tr.step(stamp, &[person(3.0, 0.0)], Some(&cues(&camera_from_map, &boxes)));
            stamp += DT_NS;
        }
        let through = |at: [f64; 2], _half_width_m: f64| (at[0] < 4.5).then_some([5.0, 0.0]);
        let support = Support { through: Some(ScanThrough(&through)), ..Support::default() };
        for _ in 0..10 {
            tr.step_supported(stamp, &[], &support, Some(&cues(&camera_from_map, &boxes)));
            stamp += DT_NS;
        }
        tr.reports()[0].x
    }

    #[test]
    fn a_held_track_the_scan_sees_through_moves_onto_the_body_beyond_on_its_box() {
        use crate::camera::RangeGate;
        let cfg = TrackerConfig::default();
        // A box as tall as a standing person, its feet 2.5 to 7.5 m out.
        let whole = Some(RangeGate { near_m: 2.5, far_m: 7.5 });
        let x = held_where_the_scan_sees_through(&cfg, whole);
        assert!((x - 5.0).abs() < 0.2, "{x}");
        // A box without rows, or a shorter one (bent over, cut by the image's edge; its
        // gate only farther out), says too little of range: held where last measured.
        for gate in [None, Some(RangeGate { near_m: 0.0, far_m: 7.5 })] {
            let x = held_where_the_scan_sees_through(&cfg, gate);
            assert!((x - 3.0).abs() < 0.2, "{x}");
        }
        let off = TrackerConfig { held_scan_range: false, ..cfg };
        let x = held_where_the_scan_sees_through(&off, whole);
        assert!((x - 3.0).abs() < 0.2, "{x}");
    }

    /// The scan of [`walked_into_the_scans_shadow`]: everything beyond x = 1.5 hidden.
    fn beyond_1_5(at: [f64; 2], _half_width_m: f64) -> bool {
        at[0] > 1.5
    }

    /// [`walked_along_x`] to x = 1.9, then `frames` frames with nothing fed while the scan
    /// shows everything beyond x = 1.5 hidden: the tracker, the next stamp, the walker's id.
    fn walked_into_the_scans_shadow(cfg: &TrackerConfig, frames: usize) -> (Tracker, i64, u64) {
        let camera_from_map = camera_at_origin();
        let (mut tr, mut stamp) = walked_along_x(cfg);
        let first = tr.reports()[0].id;
        let support = Support { scan: Some(ScanShadow(&beyond_1_5)), ..Support::default() };
        for _ in 0..frames {
            tr.step_supported(stamp, &[], &support, Some(&cues(&camera_from_map, &[])));
            stamp += DT_NS;
        }
        (tr, stamp, first)
    }

    #[test]
    fn a_held_track_that_dies_is_remembered_where_the_lidar_last_saw_him() {
        // Walking at 1 m/s to x = 1.9, then hidden for 2 s (the hold's bound): his held
        // track walks on, about 2 m, and dies in the open a second later. He stood right
        // behind the obstacle and steps out 4 s after he was last seen.
        let cfg = TrackerConfig { occlusion_hold_ms: 2_000, occlusion_scan_velocity_s: 2.0, ..TrackerConfig::default() };
        let camera_from_map = camera_at_origin();
        let (mut tr, mut stamp, first) = walked_into_the_scans_shadow(&cfg, 40);
        assert!(tr.reports().is_empty(), "died once the hold ran out");
        for _ in 0..3 {
            tr.step(stamp, &[person(2.0, 0.0)], Some(&cues(&camera_from_map, &[])));
            stamp += DT_NS;
        }
        let r = tr.reports();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].id, first, "his old id, from where the LiDAR last put him: {r:?}");
    }

    #[test]
    fn a_walker_the_scan_hides_is_held_about_where_he_went_out_of_sight() {
        // Walking at 1 m/s to x = 1.9 into what the scan shows short in front of him (the
        // end wall of an arm, a machine): held within half a metre of where he was last
        // seen (`occlusion_scan_velocity_s`), not walked on through it.
        let (tr, _, _) = walked_into_the_scans_shadow(&TrackerConfig::default(), 30);
        let r = tr.reports();
        assert!(r.len() == 1 && r[0].x < 2.4 && r[0].vx.abs() < 0.1, "{r:?}");
    }

    #[test]
    fn a_held_track_a_box_then_confirms_stopped_stays_where_the_hold_put_it() {
        // Walking at 1 m/s to x = 1.9, then hidden for 1.5 s: his held track walks on to
        // about x = 3. Then a box on his bearing confirms him, stopped (the held velocity
        // has faded below static_hold_max_speed_mps): held there, not pulled back to 1.9.
        let run = |occlusion_hold_where_predicted: bool| {
            let cfg = TrackerConfig { occlusion_scan_velocity_s: 2.0, occlusion_hold_where_predicted, ..TrackerConfig::default() };
            let camera_from_map = camera_at_origin();
            let (mut tr, mut stamp, first) = walked_into_the_scans_shadow(&cfg, 15);
            let boxes = [AzimuthBox::new(0.0, 0.05, Label::Person, 0.8)];
            for _ in 0..5 {
                tr.step(stamp, &[], Some(&cues(&camera_from_map, &boxes)));
                stamp += DT_NS;
            }
            let r = tr.reports();
            assert!(r.len() == 1 && r[0].id == first, "{r:?}");
            r[0].x
        };
        let (on, off) = (run(true), run(false));
        assert!(on > 2.7, "held where the hold predicted him: {on}");
        assert!(off < 2.2, "off: pulled back to where the LiDAR last saw him: {off}");
    }

    #[test]
    fn a_worker_coming_out_beside_his_held_track_takes_its_id() {
        // Walking at 1 m/s to x = 1.9, then hidden: his held track walks on (to about
        // x = 3). He had stopped at x = 1.8 and steps out 1.5 s later, beyond the held
        // track's gate (narrow here) but within a remembered track's reach: his new track,
        // once confirmed, takes the held one's id, and the held one goes.
        let run = |coasting_frames: u32| {
            let cfg = TrackerConfig {
                gate_m: 0.5,
                reacquire_gate_m: 1.5,
                reacquire_coasting_frames: coasting_frames,
                occlusion_scan_velocity_s: 2.0,
                ..Default::default()
            };
            let camera_from_map = camera_at_origin();
            let (mut tr, mut stamp, first) = walked_into_the_scans_shadow(&cfg, 15);
            let support = Support { scan: Some(ScanShadow(&beyond_1_5)), ..Support::default() };
            let held = tr.reports()[0];
            assert!(held.id == first && held.x > 2.8, "{held:?}");
            for _ in 0..3 {
                tr.step_supported(stamp, &[person(1.8, 0.0)], &support, Some(&cues(&camera_from_map, &[])));
                stamp += DT_NS;
            }
            (first, tr.reports())
        };
        let (first, r) = run(2);
        assert!(r.len() == 1 && r[0].id == first && (r[0].x - 1.8).abs() < 0.2, "{r:?}");
        let (first, r) = run(0);
        assert!(r.iter().any(|t| t.id != first && (t.x - 1.8).abs() < 0.2), "off: a new id: {r:?}");
    }

    #[test]
    fn a_hidden_walker_walks_on_with_a_fading_velocity() {
        let cfg = TrackerConfig::default();
        let camera_from_map = Isometry3::new(Vector3::new(0.1, -3.0, 1.0), Vector3::zeros()).inverse();
        let (mut tr, mut stamp) = walked_along_x(&cfg);
        // Another worker, tracked, comes between him and the camera (at a third of the
        // way, walking with him) and hides him for 5 s.
        let between = |r: &TrackReport| person(0.1 + (r.x - 0.1) / 3.0, -3.0 + (r.y + 3.0) / 3.0);
        for _ in 0..5 {
            let r = tr.reports()[0];
            tr.step(stamp, &[person(r.x + 0.1, r.y), between(&r)], None);
            stamp += DT_NS;
        }
        for _ in 0..50 {
            let r = tr.reports().into_iter().find(|r| r.y.abs() < 0.5).expect("the walker is held");
            let c = cues(&camera_from_map, &[]);
            tr.step(stamp, &[between(&r)], Some(&c));
            stamp += DT_NS;
        }
        let r = tr.reports().into_iter().find(|r| r.y.abs() < 0.5).expect("the walker is held");
        // From x = 2.4 at 1 m/s with a 2 s time constant: about 2 m on, then stopped.
        assert!(r.x > 3.5 && r.x < 4.7 && r.vx < 0.2, "{r:?}");
    }

    #[test]
    fn a_walker_the_lidar_lost_is_followed_by_his_boxes() {
        // Walking along y at x = 3, across the camera's view, at 0.8 m/s; the LiDAR loses
        // him after 2 s and only his box (its true bearing, no rows) follows him for 3 s.
        let run = |cfg: &TrackerConfig| {
            let camera_from_map = camera_at_origin();
            let mut tr = Tracker::new(cfg);
            let at = |k: i64| [3.0, -1.0 + 0.08 * k as f64];
            for k in 0..20 {
                let [x, y] = at(k);
                tr.step(k * DT_NS, &[person(x, y)], None);
            }
            for k in 20..50 {
                let [x, y] = at(k);
                let b = [AzimuthBox::new(y.atan2(x), 0.07, Label::Person, 0.8)];
                tr.step(k * DT_NS, &[], Some(&cues(&camera_from_map, &b)));
            }
            // How far off the truth its track is (infinite once it died).
            tr.reports().first().map_or(f64::INFINITY, |r| (r.y - at(49)[1]).abs())
        };
        let followed = run(&TrackerConfig::default());
        assert!(followed < 0.3, "followed by the camera: {followed:.2} m off");
        let held = run(&TrackerConfig { camera_update: false, ..TrackerConfig::default() });
        assert!(held > 1.0, "without the update held where the LiDAR lost him, or lost: {held:.2} m off");
    }

    #[test]
    fn a_box_holds_only_person_tracks_so_a_machine_stopped_before_a_worker_stays_no_person() {
        // A dumper drives along +x with no person box on it, and stops at x = 2: its cells
        // turn static and the LiDAR's objects lose it. A worker stands behind it, on its
        // bearing from the camera: his box now lies on the dumper's track.
        let run = |cfg: &TrackerConfig| {
            let mut tr = Tracker::new(cfg);
            for k in 0..20 {
                tr.step(k * DT_NS, &[obs(0.1 * k as f64, 0.0)], None);
            }
            assert_eq!(tr.reports()[0].label, Label::Unknown);
            let (camera_from_map, boxes) = camera_behind_at_bearing_zero();
            let cues = cues(&camera_from_map, &boxes);
            let (mut held, mut person) = (0, false);
            for k in 20..40 {
                held += tr.step(k * DT_NS, &[], Some(&cues)).camera_confirmed;
                person |= tr.reports().iter().any(|r| r.label == Label::Person);
            }
            (held, person, tr.reports().len())
        };
        let cfg = TrackerConfig::default();
        assert!(!cfg.camera_hold_unlabelled);
        let (held, person, left) = run(&cfg);
        assert_eq!((held, person), (0, false), "the worker's box neither holds nor labels the dumper's track");
        assert_eq!(left, 0, "it fades like any track the LiDAR lost");
        // The paper's hold: any confirmed track a box is on.
        let (held, person, left) = run(&TrackerConfig { camera_hold_unlabelled: true, ..cfg });
        assert_eq!((held, person, left), (20, true, 1), "held on the box and made a person");
        // A person track is held either way (camera_confirmed_stopped_track_...).
    }

    #[test]
    fn the_camera_alone_holds_a_track_for_a_bounded_time() {
        let cfg = TrackerConfig { camera_hold_max_ms: 2_000, ..TrackerConfig::default() };
        let mut tr = Tracker::new(&cfg);
        for k in 0..5 {
            tr.step(k * DT_NS, &[person(2.0, 0.0)], None);
        }
        let (camera_from_map, boxes) = camera_behind_at_bearing_zero();
        let cues = cues(&camera_from_map, &boxes);
        let mut last_alive = 0;
        for k in 5..60 {
            tr.step(k * DT_NS, &[], Some(&cues));
            if !tr.reports().is_empty() {
                last_alive = k;
            }
        }
        // Held 2 s after the last LiDAR hit (frame 4), then life_max frames of fading.
        assert_eq!(last_alive, 4 + 20 + i64::from(cfg.life_max) - 1);
    }

    #[test]
    fn crossing_workers_keep_their_ids() {
        let cfg = TrackerConfig::default();
        let mut tr = Tracker::new(&cfg);
        // Two workers walk towards each other along y = 0 and y = 0.5 at 1 m/s.
        let mut ids = None;
        for k in 0..40 {
            let t = k as f64 * 0.1;
            let a = obs(-2.0 + t, 0.0);
            let b = obs(2.0 - t, 0.5);
            tr.step(k * DT_NS, &[b, a], None);
            let reps = tr.reports();
            if reps.len() == 2 {
                let left = reps.iter().min_by(|p, q| p.y.total_cmp(&q.y)).map(|r| r.id);
                match ids {
                    None => ids = left,
                    Some(id) => assert_eq!(left, Some(id), "id switch at frame {k}"),
                }
            }
        }
    }
}
