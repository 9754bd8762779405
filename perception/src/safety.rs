//! The on-board safety output (advisory, not a certified safety function): per frame, the
//! nearest person's distance to the robot's footprint, the time to contact from the
//! robot's and the track's velocities, a level `clear` / `caution` / `stop` with
//! hysteresis, and the speed limit that follows from it.
//!
//! Untracked hazards (moving objects, camera persons) are taken nearer by what the robot
//! walks in `lookahead_ms`.
//!
//! Who counts: confirmed tracks labelled as `[safety] labels` says (persons), moving
//! tracks the camera has not labelled yet when `moving_unknown` says so (always in
//! LiDAR-only mode), and, for the stop distance only, moving objects the tracker has not
//! confirmed yet (`moving_objects`: a worker who steps out from behind a column next to
//! the robot is a dynamic object frames before he is a track) and camera persons: LiDAR
//! points inside the stop distance that a person box covers (a worker standing at a
//! wall, whom a 16-beam LiDAR cannot tell from the wall from close by). Distances are from the body (the track's half-width) to the
//! footprint polygon, less `uncertainty_sigmas` of the track's position deviation, and
//! checked where the track is now and where it will be `lookahead_ms` later (the
//! controller's reaction).
//!
//! The level steps up at once and steps down only when the lower level has held for
//! `hold_ms` with every distance beyond its threshold by `hysteresis_m`, so a worker
//! standing at the stop distance does not make the robot judder.

use nalgebra::{Isometry3, Vector2};
use serde::{Deserialize, Serialize};
use sitetrack_proto::{Label, MotionState, SafetyLevel, SafetyReason};

use crate::cluster::DynamicObject;
use crate::tracking::TrackReport;

/// The safety output's configuration (`[safety]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// The robot's footprint as a polygon in the LiDAR frame (x forward, y left, metres,
    /// vertices in order, at least 3). Default: a 0.9 x 0.44 m quadruped centred on the
    /// LiDAR.
    pub footprint_m: Vec<[f64; 2]>,
    /// A person's body this close to the footprint means stop, metres.
    pub stop_distance_m: f64,
    /// ... this close means caution, metres.
    pub caution_distance_m: f64,
    /// A person within the caution distance whose time to contact is below this means
    /// stop, seconds.
    pub stop_ttc_s: f64,
    /// A time to contact below this means caution, seconds.
    pub caution_ttc_s: f64,
    /// A level steps down only when every distance is this far beyond its threshold,
    /// metres.
    pub hysteresis_m: f64,
    /// ... and the lower level has held for this long, ms.
    pub hold_ms: u64,
    /// Distances are shortened by this many standard deviations of the track's position.
    pub uncertainty_sigmas: f64,
    /// Tracks are also checked where they will be this much later (the controller's
    /// reaction), ms.
    pub lookahead_ms: u64,
    /// Track labels that are persons.
    pub labels: Vec<Label>,
    /// Moving tracks not labelled yet count as persons (always in LiDAR-only mode, where
    /// no track has a label).
    pub moving_unknown: bool,
    /// Moving objects without a confirmed track count inside the stop distance ...
    pub moving_objects: bool,
    /// ... when their highest point is at least this far above the LiDAR, metres (a
    /// person stands taller than a quadruped's LiDAR; its own legs swing below it).
    pub object_min_top_above_lidar_m: f64,
    /// Speed limit when clear, m/s.
    pub max_speed_mps: f64,
    /// Speed limit in caution at the stop distance; it rises linearly to `max_speed_mps`
    /// at the caution distance (and with the time to contact), m/s.
    pub caution_speed_mps: f64,
    /// Weight of the newest pose difference in the robot's velocity (1: no smoothing).
    pub velocity_smoothing: f64,
    /// The level of a frame whose scan was rejected (no usable point, bad pose or stamp):
    /// `stop` fails safe.
    pub fault_level: SafetyLevel,
    /// A person box of the camera on at least `camera_min_points` LiDAR points (at a
    /// person's heights, within the box's range gate) inside the stop distance means stop:
    /// a worker the tracker does not have, such as one standing at a wall the LiDAR
    /// cannot see over from close by.
    pub camera_person: bool,
    /// Points a camera person needs.
    pub camera_min_points: u32,
    /// Points of a scan the camera-person test looks at, at most (an even sample of a
    /// larger scan: a person beside the robot leaves far more than `camera_min_points`).
    pub camera_max_points: u32,
    /// A camera person the detector loses stays one this long while as many points
    /// remain within `camera_hold_radius_m` of where he was, ms.
    pub camera_hold_ms: u64,
    /// ... metres.
    pub camera_hold_radius_m: f64,
    /// A camera person's box must reach below the camera's horizon (a person near the
    /// robot shows his legs there; a picture on a wall above the camera does not). Boxes
    /// without rows pass.
    pub camera_below_horizon: bool,
    /// For this long after the first frame the level is at least `stop` (the grid has no
    /// memory yet and nothing is tracked), ms; 0: off.
    pub warmup_ms: u64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            footprint_m: vec![[0.45, 0.22], [-0.45, 0.22], [-0.45, -0.22], [0.45, -0.22]],
            stop_distance_m: 0.5,
            caution_distance_m: 1.5,
            stop_ttc_s: 1.0,
            caution_ttc_s: 3.0,
            hysteresis_m: 0.2,
            hold_ms: 1000,
            uncertainty_sigmas: 2.0,
            lookahead_ms: 200,
            labels: vec![Label::Person],
            moving_unknown: false,
            moving_objects: true,
            object_min_top_above_lidar_m: 0.0,
            max_speed_mps: 1.0,
            caution_speed_mps: 0.3,
            velocity_smoothing: 0.5,
            fault_level: SafetyLevel::Stop,
            camera_person: true,
            camera_min_points: 3,
            camera_max_points: 16384,
            camera_hold_ms: 1500,
            camera_hold_radius_m: 0.4,
            camera_below_horizon: true,
            warmup_ms: 3000,
        }
    }
}

impl SafetyConfig {
    /// Why the configuration cannot work, if it cannot.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let bad = |field, why: &str| Err((field, why.to_string()));
        if self.footprint_m.len() < 3 || self.footprint_m.iter().flatten().any(|v| !v.is_finite()) {
            return bad("safety.footprint_m", "must be at least 3 finite vertices");
        }
        if polygon_area(&self.footprint_m).abs() < 1e-6 {
            return bad("safety.footprint_m", "must enclose an area");
        }
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !(nonneg(self.stop_distance_m) && self.caution_distance_m.is_finite() && self.caution_distance_m > self.stop_distance_m) {
            return bad("safety.caution_distance_m", "must be finite and above stop_distance_m >= 0");
        }
        if !(nonneg(self.stop_ttc_s) && self.caution_ttc_s.is_finite() && self.caution_ttc_s >= self.stop_ttc_s) {
            return bad("safety.caution_ttc_s", "must be finite and at least stop_ttc_s >= 0");
        }
        if !nonneg(self.camera_hold_radius_m) {
            return bad("safety.camera_hold_radius_m", "must be >= 0");
        }
        if !self.object_min_top_above_lidar_m.is_finite() {
            return bad("safety.object_min_top_above_lidar_m", "must be finite");
        }
        if !nonneg(self.hysteresis_m) || !nonneg(self.uncertainty_sigmas) {
            return bad("safety.hysteresis_m", "hysteresis_m and uncertainty_sigmas must be >= 0");
        }
        if !(self.max_speed_mps.is_finite() && self.max_speed_mps > 0.0 && (0.0..=self.max_speed_mps).contains(&self.caution_speed_mps)) {
            return bad("safety.caution_speed_mps", "must be in [0, max_speed_mps] with max_speed_mps > 0");
        }
        if !(self.velocity_smoothing > 0.0 && self.velocity_smoothing <= 1.0) {
            return bad("safety.velocity_smoothing", "must be in (0, 1]");
        }
        Ok(())
    }
}

/// What came near: a track or an untracked moving object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Hazard {
    /// The track's id; `None` for a moving object without a confirmed track.
    pub track_id: Option<u64>,
    /// The track's label (`unknown` for an object).
    pub label: Label,
    /// Map-frame position, metres.
    pub x: f64,
    /// Map-frame y, metres.
    pub y: f64,
    /// Its body's distance to the footprint (0: touching or inside), metres, before the
    /// uncertainty margin.
    pub distance_m: f64,
}

/// One frame's safety output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct SafetyOutput {
    /// The level after hysteresis: what the robot should do.
    pub level: SafetyLevel,
    /// What set it.
    pub reason: SafetyReason,
    /// The nearest person (or, without one, the nearest moving object inside the stop
    /// distance).
    pub nearest: Option<Hazard>,
    /// The shortest time to contact of a person closing in within the caution distance
    /// or time, seconds.
    pub time_to_contact_s: Option<f64>,
    /// Speed the controller should not exceed, m/s.
    pub speed_limit_mps: f64,
    /// The robot's speed from its poses, m/s.
    pub robot_speed_mps: f64,
    /// Persons within the caution distance.
    pub persons_in_caution: u32,
}

/// The level of one frame before hysteresis, with the numbers it came from.
#[derive(Debug, Clone, Copy)]
struct Assessment {
    level: SafetyLevel,
    reason: SafetyReason,
    /// Shortest margin-corrected distance of a person.
    distance: f64,
    ttc: Option<f64>,
}

/// The safety state machine: fed each frame's tracks and pose, keeps the robot's
/// velocity and the hysteresis.
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    config: SafetyConfig,
    level: SafetyLevel,
    /// Since when the frames have allowed a lower level (`None`: they have not).
    calm_since_ns: Option<i64>,
    last_pose: Option<(i64, Vector2<f64>)>,
    velocity: Vector2<f64>,
    first_stamp_ns: Option<i64>,
    /// When and where (map frame) the last camera person was.
    camera_seen: Option<(i64, Vector2<f64>)>,
    /// The frame's points near the footprint (map point, LiDAR-frame xy), reused.
    near: Vec<([f64; 3], Vector2<f64>)>,
}

impl SafetyMonitor {
    /// A monitor in `clear`, the robot at rest.
    pub fn new(config: SafetyConfig) -> Self {
        Self {
            config,
            level: SafetyLevel::Clear,
            calm_since_ns: None,
            last_pose: None,
            velocity: Vector2::zeros(),
            first_stamp_ns: None,
            camera_seen: None,
            near: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The robot's velocity in the map frame, m/s.
    pub fn robot_velocity(&self) -> [f64; 2] {
        [self.velocity.x, self.velocity.y]
    }

    /// The output of a frame whose scan was rejected: `fault_level`, reached at once,
    /// and the hold starts again (the robot saw nothing it could trust).
    pub fn fault(&mut self) -> SafetyOutput {
        let level = self.config.fault_level;
        if level >= self.level {
            self.level = level;
            self.calm_since_ns = None;
        }
        SafetyOutput {
            level: self.level,
            reason: SafetyReason::InputFault,
            nearest: None,
            time_to_contact_s: None,
            speed_limit_mps: self.speed_limit(self.level, f64::INFINITY, None),
            robot_speed_mps: self.velocity.norm(),
            persons_in_caution: 0,
        }
    }

    /// One accepted frame: its stamp, the LiDAR's pose, the confirmed tracks, the
    /// frame's dynamic objects (map frame) and the camera person nearest the footprint
    /// ([`camera_person`]).
    pub fn update(
        &mut self,
        stamp_ns: i64,
        map_from_lidar: &Isometry3<f64>,
        tracks: &[TrackReport],
        objects: &[DynamicObject],
        camera: Option<Hazard>,
    ) -> SafetyOutput {
        let t = map_from_lidar.translation.vector;
        let here = Vector2::new(t.x, t.y);
        if let Some((then_ns, there)) = self.last_pose {
            let dt = (stamp_ns - then_ns) as f64 * 1e-9;
            if dt > 0.0 && dt <= 1.0 {
                let a = self.config.velocity_smoothing;
                self.velocity = self.velocity * (1.0 - a) + (here - there) / dt * a;
            } else if dt > 1.0 {
                self.velocity = Vector2::zeros();
            }
        }
        self.last_pose = Some((stamp_ns, here));
        let yaw = map_from_lidar.rotation.euler_angles().2;
        let frame = PlanarFrame { origin: here, cos: yaw.cos(), sin: yaw.sin() };
        let c = &self.config;
        let lookahead = c.lookahead_ms as f64 * 1e-3;

        let mut nearest: Option<Hazard> = None;
        let (mut persons_in_caution, mut min_ttc) = (0u32, None::<f64>);
        let mut enter = Assessment { level: SafetyLevel::Clear, reason: SafetyReason::None, distance: f64::INFINITY, ttc: None };
        // The same frame judged with every distance threshold pushed out by the hysteresis
        // (and no lookahead): the level the robot may step down to.
        let mut stay = SafetyLevel::Clear;
        for tr in tracks.iter().filter(|tr| self.is_person(tr)) {
            let p = Vector2::new(tr.x, tr.y);
            let v = Vector2::new(tr.vx, tr.vy);
            let margin = c.uncertainty_sigmas * max_eigen_sqrt(tr.covariance);
            let raw = (frame.distance_to(&c.footprint_m, p) - tr.half_width).max(0.0);
            let ahead = (frame.distance_to(&c.footprint_m, p + (v - self.velocity) * lookahead) - tr.half_width).max(0.0);
            let d = (raw.min(ahead) - margin).max(0.0);
            let ttc = frame.time_to_contact(&c.footprint_m, p, v - self.velocity, raw);
            stay = stay.max(self.assess((raw - margin).max(0.0), ttc, c.hysteresis_m).level);
            if nearest.is_none_or(|n| raw < n.distance_m) {
                nearest = Some(Hazard { track_id: Some(tr.id), label: tr.label, x: tr.x, y: tr.y, distance_m: raw });
            }
            if d < c.caution_distance_m {
                persons_in_caution += 1;
            }
            if let Some(ttc) = ttc.filter(|&s| s < c.caution_ttc_s || d < c.caution_distance_m) {
                min_ttc = Some(min_ttc.map_or(ttc, |m: f64| m.min(ttc)));
            }
            enter = worse(enter, self.assess(d, ttc, 0.0));
        }
        if c.moving_objects {
            for o in objects.iter().filter(|o| o.top_z >= t.z + c.object_min_top_above_lidar_m) {
                let p = Vector2::new(o.x, o.y);
                // Objects a confirmed track explains are that track's business.
                if tracks.iter().any(|tr| (Vector2::new(tr.x, tr.y) - p).norm() <= tr.half_width + o.half_width + 0.3) {
                    continue;
                }
                // Where the robot will be after `lookahead_ms` (the object's own motion is
                // not known without a track).
                let approach = self.velocity.norm() * lookahead;
                let d = (frame.distance_to(&c.footprint_m, p) - o.half_width - approach).max(0.0);
                if d < c.stop_distance_m {
                    if nearest.is_none() || nearest.is_some_and(|n| n.track_id.is_none() && d < n.distance_m) {
                        nearest = Some(Hazard { track_id: None, label: Label::Unknown, x: o.x, y: o.y, distance_m: d });
                    }
                    enter =
                        worse(enter, Assessment { level: SafetyLevel::Stop, reason: SafetyReason::MovingObject, distance: d, ttc: None });
                }
            }
        }
        if let Some(h) = camera.filter(|h| c.camera_person && h.distance_m < c.stop_distance_m) {
            if nearest.is_none_or(|n| h.distance_m < n.distance_m) {
                nearest = Some(h);
            }
            enter = worse(
                enter,
                Assessment { level: SafetyLevel::Stop, reason: SafetyReason::CameraPerson, distance: h.distance_m, ttc: None },
            );
        }
        let first = *self.first_stamp_ns.get_or_insert(stamp_ns);
        if stamp_ns - first < c.warmup_ms as i64 * 1_000_000 {
            enter = worse(enter, Assessment { level: SafetyLevel::Stop, reason: SafetyReason::Warmup, distance: f64::INFINITY, ttc: None });
        }
        stay = stay.max(enter.level);

        let mut reason = enter.reason;
        if enter.level >= self.level {
            self.level = enter.level;
            self.calm_since_ns = None;
        } else if stay >= self.level {
            self.calm_since_ns = None;
            reason = SafetyReason::Hold;
        } else {
            let since = *self.calm_since_ns.get_or_insert(stamp_ns);
            if stamp_ns - since >= c.hold_ms as i64 * 1_000_000 {
                self.level = stay;
                self.calm_since_ns = None;
                if stay > enter.level {
                    reason = SafetyReason::Hold;
                }
            } else {
                reason = SafetyReason::Hold;
            }
        }
        // A held level's cause is gone: its speed limit is the level's lowest.
        let speed_limit_mps = if reason == SafetyReason::Hold {
            self.speed_limit(self.level, c.stop_distance_m, None)
        } else {
            self.speed_limit(self.level, enter.distance, enter.ttc)
        };
        SafetyOutput {
            level: self.level,
            reason: if self.level == SafetyLevel::Clear { SafetyReason::None } else { reason },
            nearest,
            time_to_contact_s: min_ttc,
            speed_limit_mps,
            robot_speed_mps: self.velocity.norm(),
            persons_in_caution,
        }
    }

    /// The camera person of this frame: the nearest of the points a person box covers
    /// inside the stop distance of the footprint, when at least `camera_min_points` are.
    /// A camera person stays one for `camera_hold_ms` while as many points remain within
    /// `camera_hold_radius_m` of where it was, when the detector loses him (a worker bent
    /// over at a wall). `band` holds the scan's points (map frame) in the grid's height
    /// band and off the robot's own body; `boxes` are the frame's boxes;
    /// `camera_from_map` the camera's pose. Pass the result to [`SafetyMonitor::update`].
    ///
    /// Cost: at most `camera_max_points` of the band's points are looked at (an even
    /// sample of a larger scan), each first by cheap tests (a circle about the LiDAR, the
    /// footprint's bounding box grown by the stop distance).
    pub fn camera_person(
        &mut self,
        stamp_ns: i64,
        map_from_lidar: &Isometry3<f64>,
        camera_from_map: &Isometry3<f64>,
        band: &crate::grid::BandPoints,
        boxes: &[crate::camera::AzimuthBox],
    ) -> Option<Hazard> {
        let c = &self.config;
        if !c.camera_person {
            return None;
        }
        let low = |b: &&crate::camera::AzimuthBox| !c.camera_below_horizon || b.elevations.is_none_or(|([_, bottom], _)| bottom < 0.0);
        // Per person box: its centre's direction and the cosine of its half-width, so a
        // point is tested with a dot product instead of an arctangent.
        let cones: Vec<(f64, f64, f64, Option<crate::camera::RangeGate>)> = boxes
            .iter()
            .filter(|b| c.labels.contains(&b.label))
            .filter(low)
            .map(|b| (b.center_rad.cos(), b.center_rad.sin(), b.half_width_rad.min(std::f64::consts::PI).cos(), b.range))
            .collect();
        let held = self.camera_seen.filter(|(then, _)| stamp_ns - then <= c.camera_hold_ms as i64 * 1_000_000).map(|(_, at)| at);
        if cones.is_empty() && held.is_none() {
            return None;
        }
        let t = map_from_lidar.translation.vector;
        let yaw = map_from_lidar.rotation.euler_angles().2;
        let frame = PlanarFrame { origin: Vector2::new(t.x, t.y), cos: yaw.cos(), sin: yaw.sin() };
        // What the robot walks up to in `lookahead_ms` counts as reached already.
        let approach = self.velocity.norm() * c.lookahead_ms as f64 * 1e-3;
        let reach = c.stop_distance_m + approach;
        let (lo, hi) = c.footprint_m.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), v| {
            ([lo[0].min(v[0]), lo[1].min(v[1])], [hi[0].max(v[0]), hi[1].max(v[1])])
        });
        let (lo, hi) = ([lo[0] - reach, lo[1] - reach], [hi[0] + reach, hi[1] + reach]);
        // A circle about the LiDAR that holds the grown box: the first, cheapest test.
        let r2 = lo.iter().chain(&hi).fold(0.0f64, |m, v| m.max(v.abs())).powi(2) * 2.0;
        let (ox, oy, r2) = (frame.origin.x as f32, frame.origin.y as f32, r2 as f32);
        self.near.clear();
        let points = band.points();
        // The step a scan of this size is read in (the band holds fewer: at most as many).
        let stride = band.scan_len().div_ceil(c.camera_max_points.max(1) as usize).max(1);
        for p in points.iter().step_by(stride) {
            let (dx, dy) = (p[0] - ox, p[1] - oy);
            if dx * dx + dy * dy > r2 {
                continue;
            }
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let local = frame.to_lidar(Vector2::new(x - frame.origin.x, y - frame.origin.y));
            if !(local.x >= lo[0] && local.x <= hi[0] && local.y >= lo[1] && local.y <= hi[1]) {
                continue;
            }
            self.near.push(([x, y, z], local));
        }
        let (mut seen, mut seen_sum, mut best_seen) = (0u32, Vector2::zeros(), None::<Hazard>);
        let (mut kept, mut best_kept) = (0u32, None::<Hazard>);
        for &([x, y, z], local) in &self.near {
            // The cheap tests first: most points near the robot are structure no box covers.
            let p = Vector2::new(x, y);
            let covered = !cones.is_empty() && {
                let q = camera_from_map * nalgebra::Point3::new(x, y, z);
                let range = (q.x * q.x + q.y * q.y).sqrt(); // not hypot: once per point near the robot
                cones
                    .iter()
                    .any(|&(cx, cy, cos_half, gate)| q.x * cx + q.y * cy >= range * cos_half && gate.is_none_or(|g| g.admits(range)))
            };
            let in_held = held.is_some_and(|at| (p - at).norm_squared() <= c.camera_hold_radius_m * c.camera_hold_radius_m);
            if !covered && !in_held {
                continue;
            }
            let d = footprint_distance(&c.footprint_m, local).0;
            if d >= reach {
                continue;
            }
            let hazard = Hazard { track_id: None, label: Label::Person, x, y, distance_m: (d - approach).max(0.0) };
            if covered {
                seen += 1;
                seen_sum += p;
                if best_seen.is_none_or(|h| hazard.distance_m < h.distance_m) {
                    best_seen = Some(hazard);
                }
            }
            if in_held {
                kept += 1;
                if best_kept.is_none_or(|h| hazard.distance_m < h.distance_m) {
                    best_kept = Some(hazard);
                }
            }
        }
        if seen >= c.camera_min_points {
            self.camera_seen = Some((stamp_ns, seen_sum / f64::from(seen)));
            return best_seen;
        }
        best_kept.filter(|_| kept >= c.camera_min_points)
    }

    fn is_person(&self, t: &TrackReport) -> bool {
        self.config.labels.contains(&t.label) || (self.config.moving_unknown && t.label == Label::Unknown && t.state == MotionState::Moving)
    }

    /// The level one person at margin-corrected distance `d` with time to contact `ttc`
    /// calls for, with the distance thresholds pushed out by `extra` metres.
    fn assess(&self, d: f64, ttc: Option<f64>, extra: f64) -> Assessment {
        let c = &self.config;
        let ttc_below = |limit: f64| ttc.is_some_and(|s| s < limit);
        let (level, reason) = if d < c.stop_distance_m + extra {
            (SafetyLevel::Stop, SafetyReason::Distance)
        } else if d < c.caution_distance_m + extra && ttc_below(c.stop_ttc_s) {
            (SafetyLevel::Stop, SafetyReason::TimeToContact)
        } else if d < c.caution_distance_m + extra {
            (SafetyLevel::Caution, SafetyReason::Distance)
        } else if ttc_below(c.caution_ttc_s) {
            (SafetyLevel::Caution, SafetyReason::TimeToContact)
        } else {
            (SafetyLevel::Clear, SafetyReason::None)
        };
        Assessment { level, reason, distance: d, ttc }
    }

    /// The speed limit of `level` with the nearest person at `d` and the shortest time to
    /// contact `ttc`.
    fn speed_limit(&self, level: SafetyLevel, d: f64, ttc: Option<f64>) -> f64 {
        let c = &self.config;
        match level {
            SafetyLevel::Stop => 0.0,
            SafetyLevel::Clear => c.max_speed_mps,
            SafetyLevel::Caution => {
                let by_distance = ((d - c.stop_distance_m) / (c.caution_distance_m - c.stop_distance_m)).clamp(0.0, 1.0);
                let by_ttc = ttc.map_or(1.0, |s| ((s - c.stop_ttc_s) / (c.caution_ttc_s - c.stop_ttc_s).max(1e-9)).clamp(0.0, 1.0));
                c.caution_speed_mps + (c.max_speed_mps - c.caution_speed_mps) * by_distance.min(by_ttc)
            }
        }
    }
}

/// The more severe of two assessments (the nearer on a tie).
fn worse(a: Assessment, b: Assessment) -> Assessment {
    let pick = if b.level > a.level || (b.level == a.level && b.distance < a.distance) { b } else { a };
    Assessment { distance: a.distance.min(b.distance), ttc: min_opt(a.ttc, b.ttc), ..pick }
}

fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Square root of the larger eigenvalue of a row-major 2x2 covariance: the track's
/// position deviation along its worst axis, metres.
fn max_eigen_sqrt(c: [f64; 4]) -> f64 {
    let (a, b, d) = (c[0], 0.5 * (c[1] + c[2]), c[3]);
    let mean = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let l = mean + r;
    if l.is_finite() && l > 0.0 { l.sqrt() } else { 0.0 }
}

/// The LiDAR's planar frame in the map: map points into footprint coordinates.
#[derive(Debug, Clone, Copy)]
struct PlanarFrame {
    origin: Vector2<f64>,
    cos: f64,
    sin: f64,
}

impl PlanarFrame {
    fn to_lidar(self, v: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.cos * v.x + self.sin * v.y, -self.sin * v.x + self.cos * v.y)
    }

    /// Distance of a map point to the footprint (0 inside).
    fn distance_to(&self, footprint: &[[f64; 2]], p: Vector2<f64>) -> f64 {
        footprint_distance(footprint, self.to_lidar(p - self.origin)).0
    }

    /// Seconds until the body at `p` moving at `v_rel` (relative to the robot, map
    /// frame) covers the `gap` metres to the footprint along the line to its nearest
    /// point; `None` when it does not close in.
    fn time_to_contact(&self, footprint: &[[f64; 2]], p: Vector2<f64>, v_rel: Vector2<f64>, gap: f64) -> Option<f64> {
        let local = self.to_lidar(p - self.origin);
        let (_, nearest) = footprint_distance(footprint, local);
        let away = local - nearest;
        let n = away.norm();
        if n < 1e-9 {
            return Some(0.0);
        }
        let closing = -(away / n).dot(&self.to_lidar(v_rel));
        (closing > 0.05).then(|| gap / closing)
    }
}

/// Distance from `p` (LiDAR frame) to the polygon and the polygon's nearest point (`p`
/// itself inside).
fn footprint_distance(poly: &[[f64; 2]], p: Vector2<f64>) -> (f64, Vector2<f64>) {
    let mut inside = false;
    let mut best = (f64::INFINITY, p);
    for i in 0..poly.len() {
        let a = Vector2::new(poly[i][0], poly[i][1]);
        let b = Vector2::new(poly[(i + 1) % poly.len()][0], poly[(i + 1) % poly.len()][1]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
        let ab = b - a;
        let k = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        let q = a + ab * k;
        let d2 = (p - q).norm_squared();
        if d2 < best.0 {
            best = (d2, q);
        }
    }
    if inside { (0.0, p) } else { (best.0.sqrt(), best.1) }
}

/// Signed area (shoelace), m^2.
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        * 0.5
}

/// The distance of a map-frame body (centre and radius) to the footprint of a robot at
/// `map_from_lidar`: how the scoring measures the truth the same way the monitor does.
pub fn footprint_gap(footprint: &[[f64; 2]], map_from_lidar: &Isometry3<f64>, x: f64, y: f64, radius: f64) -> f64 {
    let t = map_from_lidar.translation.vector;
    let yaw = map_from_lidar.rotation.euler_angles().2;
    let frame = PlanarFrame { origin: Vector2::new(t.x, t.y), cos: yaw.cos(), sin: yaw.sin() };
    (frame.distance_to(footprint, Vector2::new(x, y)) - radius).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    const MS: i64 = 1_000_000;

    /// Heights of a person's body, map z.
    const BAND: (f64, f64) = (0.1, 2.0);

    /// The points of `scan` in [`BAND`], as the pipeline hands them to the monitor.
    fn band_of(scan: &[[f32; 3]]) -> crate::grid::BandPoints {
        crate::grid::BandPoints::of(scan, BAND)
    }

    /// The defaults without the start-up stop, so a test's first frame is judged alone.
    fn calm() -> SafetyConfig {
        SafetyConfig { warmup_ms: 0, ..SafetyConfig::default() }
    }

    fn pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, 0.5), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    }

    fn person(id: u64, x: f64, y: f64, vx: f64, vy: f64) -> TrackReport {
        TrackReport {
            id,
            label: Label::Person,
            confidence: 1.0,
            x,
            y,
            vx,
            vy,
            half_width: 0.2,
            state: if vx.hypot(vy) > 0.1 { MotionState::Moving } else { MotionState::Stationary },
            life: 10,
            covariance: [0.0; 4],
            lidar: true,
            camera: true,
        }
    }

    #[test]
    fn footprint_distance_is_zero_inside_and_euclidean_outside() {
        let fp = SafetyConfig::default().footprint_m;
        assert_eq!(footprint_distance(&fp, Vector2::new(0.1, 0.0)).0, 0.0);
        assert!((footprint_distance(&fp, Vector2::new(1.45, 0.0)).0 - 1.0).abs() < 1e-12, "1 m ahead of the front edge");
        assert!((footprint_distance(&fp, Vector2::new(0.0, -1.22)).0 - 1.0).abs() < 1e-12, "1 m right of the side");
        let corner = footprint_distance(&fp, Vector2::new(0.45 + 0.3, 0.22 + 0.4)).0;
        assert!((corner - 0.5).abs() < 1e-12, "off the corner: {corner}");
        // The footprint turns with the robot: the same map point beside a robot facing
        // north is in front of one facing east.
        let east = footprint_gap(&fp, &pose(0.0, 0.0, 0.0), 1.45, 0.0, 0.0);
        let north = footprint_gap(&fp, &pose(0.0, 0.0, std::f64::consts::FRAC_PI_2), 1.45, 0.0, 0.0);
        assert!((east - 1.0).abs() < 1e-9 && (north - (1.45 - 0.22)).abs() < 1e-9, "{east} {north}");
    }

    #[test]
    fn levels_follow_distance_with_hysteresis_and_hold() {
        let mut m = SafetyMonitor::new(calm());
        let p = pose(0.0, 0.0, 0.0);
        // A person standing 2.0 m ahead of the front edge (body 1.8 m): clear.
        let at = |gap: f64| [person(1, 0.45 + 0.2 + gap, 0.0, 0.0, 0.0)];
        let o = m.update(0, &p, &at(2.0), &[], None);
        assert_eq!((o.level, o.reason), (SafetyLevel::Clear, SafetyReason::None));
        assert!((o.nearest.unwrap().distance_m - 2.0).abs() < 1e-9);
        assert_eq!(o.speed_limit_mps, 1.0);
        let o = m.update(100 * MS, &p, &at(1.0), &[], None);
        assert_eq!((o.level, o.reason, o.persons_in_caution), (SafetyLevel::Caution, SafetyReason::Distance, 1));
        assert!((o.speed_limit_mps - (0.3 + 0.7 * 0.5)).abs() < 1e-9, "halfway between stop and caution: {}", o.speed_limit_mps);
        let o = m.update(200 * MS, &p, &at(0.4), &[], None);
        assert_eq!((o.level, o.speed_limit_mps), (SafetyLevel::Stop, 0.0));
        // Back out to 0.6 m: beyond the stop distance, inside its hysteresis band: stays.
        for k in 3..30 {
            let o = m.update(k * 100 * MS, &p, &at(0.6), &[], None);
            assert_eq!((o.level, o.reason, o.speed_limit_mps), (SafetyLevel::Stop, SafetyReason::Hold, 0.0), "frame {k}");
        }
        // Out to 0.8 m: stop holds for hold_ms, then caution.
        let mut first_caution = None;
        for k in 30..50 {
            if m.update(k * 100 * MS, &p, &at(0.8), &[], None).level == SafetyLevel::Caution {
                first_caution.get_or_insert(k);
            }
        }
        assert_eq!(first_caution, Some(40), "1 s after the first frame that allowed it");
        // Gone altogether: caution holds for hold_ms at caution's lowest speed, then clear.
        let o = m.update(5_000 * MS, &p, &[], &[], None);
        assert_eq!((o.level, o.reason, o.speed_limit_mps), (SafetyLevel::Caution, SafetyReason::Hold, 0.3));
        assert_eq!(m.update(6_000 * MS, &p, &[], &[], None).speed_limit_mps, 1.0);
        // A jump back in is a stop at once.
        assert_eq!(m.update(6_100 * MS, &p, &at(0.1), &[], None).level, SafetyLevel::Stop);
    }

    #[test]
    fn time_to_contact_stops_a_fast_approach_before_the_distance_does() {
        let mut m = SafetyMonitor::new(calm());
        let p = pose(0.0, 0.0, 0.0);
        // 1.2 m from the front edge, walking at 1.5 m/s straight at the robot: ttc 0.8 s.
        let o = m.update(0, &p, &[person(1, 0.45 + 0.2 + 1.2, 0.0, -1.5, 0.0)], &[], None);
        assert_eq!((o.level, o.reason), (SafetyLevel::Stop, SafetyReason::TimeToContact));
        assert!((o.time_to_contact_s.unwrap() - 0.8).abs() < 1e-9, "{:?}", o.time_to_contact_s);
        // The same person walking past (across the line of sight, not closing): caution only.
        let mut m = SafetyMonitor::new(calm());
        let o = m.update(0, &p, &[person(1, 0.45 + 0.2 + 1.2, 0.0, 0.0, 1.5)], &[], None);
        assert_eq!(o.level, SafetyLevel::Caution);
        assert!(o.time_to_contact_s.is_none());
        // Far away but closing fast: caution by time to contact.
        let mut m = SafetyMonitor::new(calm());
        let o = m.update(0, &p, &[person(1, 0.45 + 0.2 + 4.0, 0.0, -2.0, 0.0)], &[], None);
        assert_eq!((o.level, o.reason), (SafetyLevel::Caution, SafetyReason::TimeToContact));
    }

    #[test]
    fn the_robots_own_motion_counts_toward_contact() {
        let mut m = SafetyMonitor::new(calm());
        // The robot walks east at 1.5 m/s toward a person standing 1.2 m ahead.
        let person_at = [person(1, 10.0, 0.0, 0.0, 0.0)];
        let mut last = None;
        for k in 0..5 {
            let x = 10.0 - 0.45 - 0.2 - 1.2 - 0.15 * (4 - k) as f64;
            last = Some(m.update(k * 100 * MS, &pose(x, 0.0, 0.0), &person_at, &[], None));
        }
        let o = last.unwrap();
        assert!((o.robot_speed_mps - 1.5).abs() < 0.1, "{}", o.robot_speed_mps);
        assert_eq!((o.level, o.reason), (SafetyLevel::Stop, SafetyReason::TimeToContact));
    }

    #[test]
    fn who_counts_labels_objects_and_uncertainty() {
        let p = pose(0.0, 0.0, 0.0);
        let mut unknown = person(1, 0.45 + 0.2 + 0.3, 0.0, 0.0, 0.0);
        unknown.label = Label::Unknown;
        // A still, unlabelled object (a pallet) is not a person; a moving one is.
        assert_eq!(SafetyMonitor::new(calm()).update(0, &p, &[unknown], &[], None).level, SafetyLevel::Clear);
        unknown.vx = 0.5;
        unknown.state = MotionState::Moving;
        assert_eq!(SafetyMonitor::new(calm()).update(0, &p, &[unknown], &[], None).level, SafetyLevel::Clear, "off by default");
        let on = SafetyConfig { moving_unknown: true, ..calm() };
        assert_eq!(SafetyMonitor::new(on).update(0, &p, &[unknown], &[], None).level, SafetyLevel::Stop);
        // A moving object with no track inside the stop distance stops the robot.
        let object = DynamicObject { x: 0.45 + 0.3, y: 0.0, half_width: 0.2, points: 30, cells: 3, top_z: 1.7 };
        let o = SafetyMonitor::new(calm()).update(0, &p, &[], &[object], None);
        assert_eq!((o.level, o.reason, o.nearest.unwrap().track_id), (SafetyLevel::Stop, SafetyReason::MovingObject, None));
        let legs = DynamicObject { top_z: 0.3, ..object };
        assert_eq!(SafetyMonitor::new(calm()).update(0, &p, &[], &[legs], None).level, SafetyLevel::Clear, "below the LiDAR");
        let off = SafetyConfig { moving_objects: false, ..calm() };
        assert_eq!(SafetyMonitor::new(off).update(0, &p, &[], &[object], None).level, SafetyLevel::Clear);
        // An uncertain track is taken nearer: body 0.6 m away, sigma 0.1 m -> 0.4 m.
        let mut vague = person(2, 0.45 + 0.2 + 0.6, 0.0, 0.0, 0.0);
        assert_eq!(SafetyMonitor::new(calm()).update(0, &p, &[vague], &[], None).level, SafetyLevel::Caution);
        vague.covariance = [0.01, 0.0, 0.0, 0.0025];
        assert_eq!(SafetyMonitor::new(calm()).update(0, &p, &[vague], &[], None).level, SafetyLevel::Stop);
    }

    #[test]
    fn a_rejected_scan_fails_safe_and_restarts_the_hold() {
        let mut m = SafetyMonitor::new(calm());
        let p = pose(0.0, 0.0, 0.0);
        let o = m.fault();
        assert_eq!((o.level, o.reason, o.speed_limit_mps), (SafetyLevel::Stop, SafetyReason::InputFault, 0.0));
        let o = m.update(100 * MS, &p, &[], &[], None);
        assert_eq!((o.level, o.reason), (SafetyLevel::Stop, SafetyReason::Hold), "held after the fault");
        assert_eq!(m.update(1_100 * MS, &p, &[], &[], None).level, SafetyLevel::Clear);
        let lenient = SafetyConfig { fault_level: SafetyLevel::Caution, ..calm() };
        assert_eq!(SafetyMonitor::new(lenient).fault().level, SafetyLevel::Caution);
    }

    #[test]
    fn the_first_seconds_of_a_run_are_a_stop() {
        let mut m = SafetyMonitor::new(SafetyConfig::default());
        let p = pose(0.0, 0.0, 0.0);
        let o = m.update(5_000 * MS, &p, &[], &[], None);
        assert_eq!((o.level, o.reason), (SafetyLevel::Stop, SafetyReason::Warmup));
        assert_eq!(m.update(7_900 * MS, &p, &[], &[], None).level, SafetyLevel::Stop, "2.9 s in");
        // Warm-up ends at 3 s; the stop then holds for hold_ms like any other.
        assert_eq!(m.update(8_000 * MS, &p, &[], &[], None).reason, SafetyReason::Hold);
        assert_eq!(m.update(9_000 * MS, &p, &[], &[], None).level, SafetyLevel::Clear);
    }

    #[test]
    fn a_person_box_on_points_inside_the_stop_distance_is_a_stop() {
        use crate::camera::{AzimuthBox, RangeGate};
        let c = calm();
        let lidar = pose(0.0, 0.0, 0.0);
        // The camera sits on the LiDAR, axes aligned: azimuth atan2(y, x) in the map.
        let camera_from_map = lidar.inverse();
        // A worker at a wall 0.3 m in front of the robot: points at x = 0.75..0.8.
        let worker: Vec<[f32; 3]> = (0..6).map(|k| [0.75 + 0.01 * k as f32, -0.05 + 0.02 * k as f32, 1.0]).collect();
        let ahead = AzimuthBox::new(0.0, 0.2, Label::Person, 0.9);
        let h =
            SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[ahead]).expect("a camera person");
        assert!((h.distance_m - 0.3).abs() < 1e-9 && h.track_id.is_none(), "{h:?}");
        let o = SafetyMonitor::new(c.clone()).update(0, &lidar, &[], &[], Some(h));
        assert_eq!((o.level, o.reason), (SafetyLevel::Stop, SafetyReason::CameraPerson));
        // A box on another bearing, a non-person box, a range gate that puts the person
        // farther away, or too few points: nothing.
        let behind = AzimuthBox::new(3.0, 0.2, Label::Person, 0.9);
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[behind]).is_none());
        let machine = AzimuthBox::new(0.0, 0.2, Label::Vehicle, 0.9);
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[machine]).is_none());
        let far = AzimuthBox { range: Some(RangeGate { near_m: 3.0, far_m: 5.0 }), ..ahead };
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[far]).is_none());
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker[..2]), &[ahead]).is_none());
        // A box whose bottom is above the camera's horizon is a picture on the wall, not a
        // person beside the robot; reaching below it, or cut by the image's edge, it is.
        let picture = AzimuthBox { elevations: Some(([0.9, 0.2], false)), ..ahead };
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[picture]).is_none());
        let legs = AzimuthBox { elevations: Some(([0.9, -0.6], true)), ..ahead };
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[legs]).is_some());
        let any = SafetyConfig { camera_below_horizon: false, ..c.clone() };
        assert!(SafetyMonitor::new(any).camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[picture]).is_some());
        // The detector loses him (he bends over): he stays a camera person while his points
        // stay, for camera_hold_ms; points elsewhere do not keep him.
        let mut m = SafetyMonitor::new(c.clone());
        assert!(m.camera_person(0, &lidar, &camera_from_map, &band_of(&worker), &[ahead]).is_some());
        assert!(m.camera_person(1_000 * MS, &lidar, &camera_from_map, &band_of(&worker), &[]).is_some());
        let elsewhere: Vec<[f32; 3]> = worker.iter().map(|p| [p[0], p[1] + 0.6, p[2]]).collect();
        assert!(m.camera_person(1_200 * MS, &lidar, &camera_from_map, &band_of(&elsewhere), &[]).is_none());
        assert!(m.camera_person(1_600 * MS, &lidar, &camera_from_map, &band_of(&worker), &[]).is_none(), "held 1.5 s at most");
        // Points beyond the stop distance are the tracker's business.
        let beyond: Vec<[f32; 3]> = worker.iter().map(|p| [p[0] + 0.5, p[1], p[2]]).collect();
        assert!(SafetyMonitor::new(c.clone()).camera_person(0, &lidar, &camera_from_map, &band_of(&beyond), &[ahead]).is_none());
    }

    #[test]
    fn untracked_hazards_count_what_the_robot_walks_in_the_lookahead() {
        use crate::camera::AzimuthBox;
        // A worker at a wall, his nearest point 0.6 m ahead of the front edge.
        let worker: Vec<[f32; 3]> = (0..6).map(|k| [10.0 + 0.01 * k as f32, -0.05 + 0.02 * k as f32, 1.0]).collect();
        let ahead = AzimuthBox::new(0.0, 0.2, Label::Person, 0.9);
        let (standing, walking) = (pose(10.0 - 0.45 - 0.6, 0.0, 0.0), |k: i64| pose(10.0 - 0.45 - 0.6 - 0.1 * (4 - k) as f64, 0.0, 0.0));
        // The robot standing: beyond the stop distance.
        let mut m = SafetyMonitor::new(calm());
        assert!(m.camera_person(0, &standing, &standing.inverse(), &band_of(&worker), &[ahead]).is_none());
        // Walking at 1 m/s: in 200 ms it is 0.4 m away, inside.
        let mut m = SafetyMonitor::new(calm());
        for k in 0..4 {
            m.update(k * 100 * MS, &walking(k), &[], &[], None);
        }
        let h = m.camera_person(400 * MS, &walking(4), &walking(4).inverse(), &band_of(&worker), &[ahead]).expect("stop ahead of time");
        assert!(h.distance_m < 0.5, "{h:?}");
    }

    #[test]
    fn bad_configurations_are_refused() {
        assert!(SafetyConfig::default().check().is_ok());
        let line = SafetyConfig { footprint_m: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], ..SafetyConfig::default() };
        assert_eq!(line.check().unwrap_err().0, "safety.footprint_m");
        let inverted = SafetyConfig { caution_distance_m: 0.2, ..SafetyConfig::default() };
        assert_eq!(inverted.check().unwrap_err().0, "safety.caution_distance_m");
        let nan = SafetyConfig { stop_ttc_s: f64::NAN, ..SafetyConfig::default() };
        assert!(nan.check().is_err());
    }
}
