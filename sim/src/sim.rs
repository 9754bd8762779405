//! Simulator of the paper's bricklaying experiment (paper §IV-A), with ground truth.
//!
//! The scene: a cross-shaped corridor (a long arm and a short arm), two brick piles, a
//! person-like poster on a wall, two workers who fetch bricks from a pile and stop for
//! several seconds at a time to lay them at the end of the long and of the short arm, and
//! a quadruped robot walked up and down the long corridor. Each frame (10 Hz) gives:
//! - a multi-beam LiDAR scan ray-cast against walls, piles, workers and floor, with range
//!   noise, registered into the map with a noisy SLAM pose (as LOL-SAM/FAST-LIO would);
//! - the panorama person detector's boxes: azimuth noise, misses, wall occlusion, random
//!   false positives, and the poster as a persistent false positive;
//! - the true position, motion and visibility of every worker.
//!
//! Other scenes ([`SceneSpec`]: machines, bent-over workers, calibration error, SLAM
//! faults, the robot's legs) change what is simulated; the corridor is the default.
//!
//! Everything is deterministic from the seed: the trajectories, the LiDAR noise, the
//! detector, the boxes' rows, the scene's jitter and the bends use separate random
//! streams, so changing one leaves the others alone.

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::render::{RenderConfig, Surface, blob_boxes, colour, poster_colour, worker_colour};
use crate::scene::{MachineSpec, Route, SceneSpec};
use sitetrack_perception::{BoundingBox, CameraConfig, Label, Panorama, PanoramaRemap, PlanarPose};

/// LiDAR model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Beams (rings), spread evenly over the vertical field of view.
    pub beams: u32,
    /// Samples per beam and turn (the paper: 1600 samples per scan in all).
    pub samples_per_beam: u32,
    /// Lowest beam, degrees.
    pub min_elevation_deg: f64,
    /// Highest beam, degrees.
    pub max_elevation_deg: f64,
    /// Longest return, metres.
    pub max_range_m: f64,
    /// Standard deviation of the range noise, metres.
    pub range_noise_m: f64,
    /// LiDAR height above the floor on the robot, metres.
    pub mount_height_m: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: 16,
            samples_per_beam: 100,
            min_elevation_deg: -15.0,
            max_elevation_deg: 15.0,
            max_range_m: 30.0,
            range_noise_m: 0.02,
            mount_height_m: 0.45,
        }
    }
}

/// SLAM pose error: the registered cloud and the reported pose share it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamNoise {
    /// Standard deviation of the SLAM position error, metres.
    pub position_sigma_m: f64,
    /// Standard deviation of the SLAM yaw error, radians.
    pub yaw_sigma_rad: f64,
}

impl Default for SlamNoise {
    fn default() -> Self {
        Self { position_sigma_m: 0.015, yaw_sigma_rad: 0.003 }
    }
}

/// Panorama person detector (YOLOv8 on the fisheye panorama, zero-shot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Chance that a visible worker gets no box in a frame.
    pub miss_probability: f64,
    /// Standard deviation of the box centre's azimuth, radians.
    pub azimuth_sigma_rad: f64,
    /// Relative standard deviation of the box width.
    pub width_sigma: f64,
    /// Workers farther than this get no box, metres.
    pub max_range_m: f64,
    /// Mean number of random false-positive boxes per frame.
    pub false_positives_per_frame: f64,
    /// Chance per frame that the poster, when in view, is detected as a person.
    pub poster_probability: f64,
    /// Half the width a person shows the camera, metres.
    pub person_half_width_m: f64,
    /// A worker behind another worker or a machine, as the camera sees them, gets no box.
    pub people_occlude: bool,
    /// Standard deviation of a box's top and bottom rows, pixels.
    pub row_sigma_px: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            miss_probability: 0.15,
            azimuth_sigma_rad: 0.015,
            width_sigma: 0.1,
            max_range_m: 12.0,
            false_positives_per_frame: 0.05,
            poster_probability: 0.7,
            person_half_width_m: 0.3,
            people_occlude: true,
            row_sigma_px: 3.0,
        }
    }
}

/// The simulated experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Simulated seconds.
    pub duration_secs: f64,
    /// Seed of the scene, trajectories, LiDAR noise and detector.
    pub seed: u64,
    /// LiDAR and camera rate, Hz.
    pub rate_hz: f64,
    /// Stamp of the first frame, ns since the UNIX epoch.
    pub start_stamp_ns: i64,
    /// The LiDAR.
    pub lidar: LidarConfig,
    /// The SLAM's error.
    pub slam: SlamNoise,
    /// The image detector.
    pub detector: DetectorConfig,
    /// Where the robot is walked.
    pub robot_path: RobotPath,
    /// Seed of the robot's own walk (0: drawn with the workers' from `seed`). Robots of
    /// one scene share `seed`, so they see the same workers, and differ in this; an odd
    /// seed starts the walk from the other end.
    pub robot_seed: u64,
    /// Pose of the robot's SLAM map frame in the scene frame (a SLAM map starts where
    /// its robot started). Points, poses and ground truth come out in the map frame.
    pub scene_from_map: PlanarPose,
    /// What is simulated: structure, workers, machines, detector behaviour, calibration
    /// error, SLAM faults (the scenes of `robot-agent eval --scenes`; default: the paper's
    /// corridor).
    pub scene: SceneSpec,
    /// The rendered fisheye and its stand-in detector (off: boxes from `detector`).
    pub camera_render: RenderConfig,
}

/// The robot's walk through the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RobotPath {
    /// Up and down the long corridor beside worker 1 (the paper's experiment).
    #[default]
    LongCorridor,
    /// Up and down the south arm of the short corridor to the crossing. Its LiDAR sees
    /// the long corridor's walls at grazing angles past the corner: many ghosts.
    ShortCorridor,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            duration_secs: 150.0,
            seed: 7,
            rate_hz: 10.0,
            // 2026-06-01T08:00:00Z.
            start_stamp_ns: 1_780_300_800_000_000_000,
            lidar: LidarConfig::default(),
            slam: SlamNoise::default(),
            detector: DetectorConfig::default(),
            robot_path: RobotPath::LongCorridor,
            robot_seed: 0,
            scene_from_map: PlanarPose::default(),
            scene: SceneSpec::default(),
            camera_render: RenderConfig::default(),
        }
    }
}

impl SimConfig {
    /// Rejects values the simulator cannot run with.
    pub fn validate(&self) -> Result<(), String> {
        let l = &self.lidar;
        let d = &self.detector;
        let checks = [
            (self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0, "rate_hz must be in (0, 1000]"),
            (self.duration_secs.is_finite() && self.duration_secs >= 0.0, "duration_secs must be >= 0"),
            (l.beams >= 1 && l.samples_per_beam >= 1, "lidar.beams and lidar.samples_per_beam must be >= 1"),
            (u64::from(l.beams) * u64::from(l.samples_per_beam) <= 4_000_000, "lidar: at most 4 million samples per scan"),
            (
                l.min_elevation_deg <= l.max_elevation_deg && l.max_elevation_deg.abs() < 90.0 && l.min_elevation_deg.abs() < 90.0,
                "lidar elevations must be ordered and within (-90, 90) degrees",
            ),
            (
                l.max_range_m > 0.0 && l.range_noise_m >= 0.0 && l.mount_height_m > 0.0,
                "lidar ranges, noise and mount height must be positive",
            ),
            (self.scene_from_map.is_finite(), "scene_from_map must be finite"),
            (self.slam.position_sigma_m >= 0.0 && self.slam.yaw_sigma_rad >= 0.0, "slam noise must be >= 0"),
            (
                (0.0..=1.0).contains(&d.miss_probability) && (0.0..=1.0).contains(&d.poster_probability),
                "detector probabilities must be in [0, 1]",
            ),
            (
                d.azimuth_sigma_rad >= 0.0
                    && d.row_sigma_px >= 0.0
                    && d.width_sigma >= 0.0
                    && d.false_positives_per_frame >= 0.0
                    && d.max_range_m > 0.0
                    && d.person_half_width_m > 0.0,
                "detector noise and sizes must be >= 0",
            ),
        ];
        if let Some((_, reason)) = checks.iter().find(|(ok, _)| !ok) {
            return Err(format!("invalid simulator configuration: {reason}"));
        }
        self.camera_render.validate()?;
        self.scene.validate().map_err(|e| format!("invalid scene {:?}: {e}", self.scene.name))
    }
}

/// An axis-aligned box, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aabb {
    /// Lower corner, metres.
    pub min: [f64; 3],
    /// Upper corner, metres.
    pub max: [f64; 3],
}

/// The static scene, in the map frame (metres; z up from the floor at 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scene {
    /// Boundary of the walkable corridor, counter-clockwise; walls stand on its edges.
    pub corridor: Vec<[f64; 2]>,
    /// Height of the corridor's walls, metres.
    pub wall_height_m: f64,
    /// Brick piles on the floor.
    pub piles: Vec<Aabb>,
    /// The person-like poster on a wall: centre.
    pub poster: [f64; 3],
    /// Radius of a worker's body, metres.
    pub worker_radius_m: f64,
    /// Height of a worker, metres.
    pub worker_height_m: f64,
}

impl Default for Scene {
    fn default() -> Self {
        Self::bricklaying()
    }
}

impl Scene {
    /// The cross-shaped corridor of the experiment, inside the 10.5 m square the paper's
    /// 35 x 35 grid of 0.3 m covers: a 2 m wide long corridor along x (west arm 5.75 m) and
    /// a 2 m wide short corridor along y crossing it (north and south arms 3 m).
    pub fn bricklaying() -> Self {
        Self {
            corridor: vec![
                [0.5, 4.25],
                [6.25, 4.25],
                [6.25, 1.25],
                [8.25, 1.25],
                [8.25, 4.25],
                [10.0, 4.25],
                [10.0, 6.25],
                [8.25, 6.25],
                [8.25, 9.25],
                [6.25, 9.25],
                [6.25, 6.25],
                [0.5, 6.25],
            ],
            wall_height_m: 3.0,
            piles: vec![
                // Ten bricks each, stacked against a wall.
                Aabb { min: [4.4, 5.85, 0.0], max: [5.0, 6.25, 0.5] },
                Aabb { min: [7.85, 6.7, 0.0], max: [8.25, 7.3, 0.5] },
            ],
            poster: [3.2, 4.26, 1.3],
            worker_radius_m: 0.22,
            worker_height_m: 1.75,
        }
    }

    fn wall_edges(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        let n = self.corridor.len();
        (0..n).map(move |i| (self.corridor[i], self.corridor[(i + 1) % n]))
    }

    /// Whether the straight line between two floor positions crosses no wall.
    pub fn line_of_sight(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.wall_edges().all(|(p, q)| !segments_cross(a, b, p, q))
    }
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn segments_cross(a: [f64; 2], b: [f64; 2], p: [f64; 2], q: [f64; 2]) -> bool {
    let d = sub(b, a);
    let e = sub(q, p);
    let denom = cross(d, e);
    if denom.abs() < 1e-12 {
        return false;
    }
    let ap = sub(p, a);
    let t = cross(ap, e) / denom;
    let u = cross(ap, d) / denom;
    (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)
}

/// A piecewise-linear path: walks and dwells.
#[derive(Debug, Clone)]
struct Timeline {
    segments: Vec<Segment>,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    t0: f64,
    t1: f64,
    from: [f64; 2],
    to: [f64; 2],
    heading: f64,
}

/// Where a body is at one instant.
#[derive(Debug, Clone, Copy)]
struct Sample {
    position: [f64; 2],
    heading: f64,
    moving: bool,
}

/// A draw from `[lo, hi)`, or `lo` when the range is empty.
fn draw(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] { rng.random_range(r[0]..r[1]) } else { r[0] }
}

impl Timeline {
    /// Walks `path` back and forth from `t = 0` to `until` as `route` says (its speeds and
    /// dwells drawn from `rng`, leg by leg); `path` is the route's, jittered per seed.
    fn patrol(rng: &mut ChaCha8Rng, route: &Route, path: &[[f64; 2]], until: f64) -> Self {
        let n = path.len();
        let mut segments = Vec::new();
        let still = route.start_still_s > 0.0;
        let mut t = if still { 0.0 } else { -draw(rng, route.phase_s) };
        let mut heading = if n > 1 { (path[1][1] - path[0][1]).atan2(path[1][0] - path[0][0]) } else { 0.0 };
        let (mut i, mut forward) = (0usize, true);
        let dwell_of = |i: usize| route.dwell_s.get(i).or(route.dwell_s.last()).copied().unwrap_or([0.0, 0.0]);
        while t < until + 1.0 {
            let here = path[i];
            let d = if still && segments.is_empty() { route.start_still_s } else { draw(rng, dwell_of(i)) };
            let t0 = if segments.is_empty() { t.min(-1.0) } else { t };
            segments.push(Segment { t0, t1: t + d, from: here, to: here, heading });
            t += d;
            if n == 1 {
                if let Some(last) = segments.last_mut() {
                    last.t1 = last.t1.max(until + 1.0);
                }
                break;
            }
            if i + 1 == n {
                forward = false;
            } else if i == 0 {
                forward = true;
            }
            let j = if forward { i + 1 } else { i - 1 };
            let there = path[j];
            let len = sub(there, here)[0].hypot(sub(there, here)[1]);
            let v = draw(rng, route.speed_mps).max(1e-3);
            heading = (there[1] - here[1]).atan2(there[0] - here[0]);
            segments.push(Segment { t0: t, t1: t + len / v, from: here, to: there, heading });
            t += len / v;
            i = j;
        }
        Self { segments }
    }

    /// The stretches of its dwells, seconds.
    fn dwells(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.segments.iter().filter(|s| s.from == s.to).map(|s| (s.t0, s.t1))
    }

    fn at(&self, t: f64) -> Sample {
        let seg = self.segments.iter().find(|s| t < s.t1).or(self.segments.last());
        let Some(s) = seg else { return Sample { position: [0.0, 0.0], heading: 0.0, moving: false } };
        let span = (s.t1 - s.t0).max(1e-9);
        let k = ((t - s.t0) / span).clamp(0.0, 1.0);
        let moving = s.from != s.to;
        Sample { position: [s.from[0] + k * (s.to[0] - s.from[0]), s.from[1] + k * (s.to[1] - s.from[1])], heading: s.heading, moving }
    }
}

/// Ground truth of one worker in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorkerTruth {
    /// Worker number.
    pub id: u32,
    /// True x, map frame, metres.
    pub x: f64,
    /// True y, map frame, metres.
    pub y: f64,
    /// Walking (not laying bricks).
    pub moving: bool,
    /// In LiDAR range and line of sight of the robot.
    pub visible: bool,
}

/// What produced a box, known only to the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum BoxSource {
    /// A worker.
    Worker(u32),
    /// The poster (a person in a picture).
    Poster,
    /// Random clutter.
    Clutter,
    /// Read off the rendered image (`[camera_render]`): whatever looked like a person.
    Rendered,
}

/// One simulated frame.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// Frame number from 0.
    pub index: u32,
    /// The scan's stamp, ns.
    pub stamp_ns: i64,
    /// SLAM's estimate of the LiDAR pose; the cloud is registered with it.
    pub map_from_lidar: Isometry3<f64>,
    /// The true LiDAR pose.
    pub true_map_from_lidar: Isometry3<f64>,
    /// Points registered with the SLAM pose, map frame.
    pub points_in_map: Vec<[f32; 3]>,
    /// The detector's boxes on the panorama.
    pub boxes: Vec<BoundingBox>,
    /// What each box is of, in order.
    pub box_sources: Vec<BoxSource>,
    /// The workers' true positions and whether the LiDAR sees them.
    pub workers: Vec<WorkerTruth>,
    /// The machines' true footprints.
    pub machines: Vec<MachineTruth>,
    /// The rendered camera's panorama (packed RGB, the panorama's size), with
    /// `[camera_render]` only.
    pub panorama: Option<Vec<u8>>,
}

impl SimFrame {
    /// The pipeline's view of this frame: what a robot's sensors give (no ground truth).
    pub fn frame(&self) -> sitetrack_perception::Frame<'_> {
        sitetrack_perception::Frame {
            stamp_ns: self.stamp_ns,
            map_from_lidar: &self.map_from_lidar,
            points_in_map: &self.points_in_map,
            boxes: Some(&self.boxes),
        }
    }

    /// The frame as the pipeline's owned input, ground truth dropped.
    pub fn into_paired(self) -> sitetrack_perception::Paired {
        sitetrack_perception::Paired {
            stamp_ns: self.stamp_ns,
            map_from_lidar: self.map_from_lidar,
            points: self.points_in_map,
            boxes: Some(self.boxes),
        }
    }
}

/// The experiment, frame by frame.
#[derive(Debug, Clone)]
pub struct Simulator {
    config: SimConfig,
    panorama: Panorama,
    /// Where the camera really is (the configured calibration moved by the scene's error).
    lidar_from_camera: Isometry3<f64>,
    workers: Vec<Timeline>,
    /// Per worker, the stretches he is bent over (seconds).
    bends: Vec<Vec<(f64, f64)>>,
    machines: Vec<(Timeline, MachineSpec)>,
    robot: Timeline,
    map_from_scene: Isometry3<f64>,
    frames: u32,
    next: u32,
    lidar_rng: ChaCha8Rng,
    detector_rng: ChaCha8Rng,
    /// The boxes' rows (their own stream: the rest of the detector draws as before rows).
    row_rng: ChaCha8Rng,
    beam_directions: Vec<(f64, f64)>,
    /// The rendered camera (`[camera_render]`): its rays, the remap to the panorama, the
    /// stand-in detector's misses.
    render: Option<Render>,
}

/// The rendered camera's precomputed parts.
#[derive(Clone)]
struct Render {
    rays: Vec<Option<[f64; 3]>>,
    remap: PanoramaRemap,
    rng: ChaCha8Rng,
}

impl std::fmt::Debug for Render {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Render").field("rays", &self.rays.len()).finish_non_exhaustive()
    }
}

/// A machine's true footprint in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MachineTruth {
    /// Machine number from 1.
    pub id: u32,
    /// Centre x, map frame, metres.
    pub x: f64,
    /// Centre y, map frame, metres.
    pub y: f64,
    /// Heading, map frame, radians.
    pub heading_rad: f64,
    /// Half its length, metres.
    pub half_length_m: f64,
    /// Half its width, metres.
    pub half_width_m: f64,
    /// Driving (not parked).
    pub moving: bool,
}

impl MachineTruth {
    /// A floor vector (an offset from the centre when `offset`) in the machine's frame:
    /// along and across its heading.
    fn in_body_frame(&self, v: [f64; 2], offset: bool) -> [f64; 2] {
        let (s, c) = self.heading_rad.sin_cos();
        let (dx, dy) = if offset { (v[0] - self.x, v[1] - self.y) } else { (v[0], v[1]) };
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// Distance from a floor point to its footprint (0 inside), metres.
    pub fn distance_to(&self, x: f64, y: f64) -> f64 {
        let [along, across] = self.in_body_frame([x, y], true);
        let ex = (along.abs() - self.half_length_m).max(0.0);
        let ey = (across.abs() - self.half_width_m).max(0.0);
        ex.hypot(ey)
    }
}

/// What the rays can hit besides the structure, in the scene frame.
struct Bodies {
    /// Workers: floor position and height.
    workers: Vec<([f64; 2], f64)>,
    /// Machines: footprint (scene frame) and height.
    machines: Vec<(MachineTruth, f64)>,
    /// The robot's legs.
    legs: Vec<Aabb>,
}

impl Simulator {
    /// The scene of `config.scene` seen through the given camera model.
    pub fn new(config: SimConfig, camera: &CameraConfig) -> Self {
        let mut plan_rng = ChaCha8Rng::seed_from_u64(config.seed);
        plan_rng.set_stream(1);
        let mut lidar_rng = ChaCha8Rng::seed_from_u64(config.seed);
        lidar_rng.set_stream(2);
        let mut detector_rng = ChaCha8Rng::seed_from_u64(config.seed);
        detector_rng.set_stream(3);
        let mut scene_rng = ChaCha8Rng::seed_from_u64(config.seed);
        scene_rng.set_stream(5);
        let mut row_rng = ChaCha8Rng::seed_from_u64(config.seed);
        row_rng.set_stream(7);
        let until = config.duration_secs.max(0.0);
        let spec = &config.scene;
        let jitter = spec.position_jitter_m;
        let mut jittered = |route: &Route| -> Vec<[f64; 2]> {
            route
                .path
                .iter()
                .map(|p| {
                    if jitter > 0.0 {
                        [p[0] + scene_rng.random_range(-jitter..jitter), p[1] + scene_rng.random_range(-jitter..jitter)]
                    } else {
                        *p
                    }
                })
                .collect()
        };
        let paths: Vec<Vec<[f64; 2]>> = spec.workers.iter().map(&mut jittered).collect();
        let machine_paths: Vec<Vec<[f64; 2]>> = spec.machines.iter().map(|m| jittered(&m.route)).collect();
        let workers: Vec<Timeline> = spec.workers.iter().zip(&paths).map(|(r, p)| Timeline::patrol(&mut plan_rng, r, p, until)).collect();
        let mut own_rng = ChaCha8Rng::seed_from_u64(config.robot_seed);
        own_rng.set_stream(4);
        let robot_rng = if config.robot_seed == 0 { &mut plan_rng } else { &mut own_rng };
        let (mut a, mut b) = match config.robot_path {
            RobotPath::LongCorridor => ([2.4, 4.8], [6.8, 4.9]),
            RobotPath::ShortCorridor => ([7.0, 2.0], [6.9, 5.6]),
        };
        if config.robot_seed % 2 == 1 {
            std::mem::swap(&mut a, &mut b);
        }
        let robot_route = Route { path: vec![a, b], speed_mps: [0.3, 0.45], dwell_s: vec![[2.0, 4.0]], ..Route::default() };
        let robot = Timeline::patrol(robot_rng, &robot_route, &robot_route.path, until);
        let machines = spec
            .machines
            .iter()
            .zip(&machine_paths)
            .map(|(m, p)| (Timeline::patrol(&mut plan_rng, &m.route, p, until), m.clone()))
            .collect();
        // Bends while at work: a Poisson process over each dwell.
        let mut bend_rng = ChaCha8Rng::seed_from_u64(config.seed);
        bend_rng.set_stream(6);
        let bo = spec.bent_over;
        let bends = workers
            .iter()
            .map(|w| {
                let mut out = Vec::new();
                if bo.rate_hz > 0.0 {
                    for (t0, t1) in w.dwells() {
                        let mut t = t0.max(0.0);
                        loop {
                            let u: f64 = bend_rng.random_range(f64::EPSILON..1.0);
                            t += -u.ln() / bo.rate_hz;
                            if t >= t1 || t > until {
                                break;
                            }
                            let end = (t + draw(&mut bend_rng, bo.duration_s)).min(t1);
                            out.push((t, end));
                            t = end;
                        }
                    }
                }
                out
            })
            .collect();
        let l = &config.lidar;
        let beams = l.beams.max(1);
        let samples = l.samples_per_beam.max(1);
        let mut beam_directions = Vec::with_capacity((beams * samples) as usize);
        for b in 0..beams {
            let elevation = if beams == 1 {
                0.0
            } else {
                (l.min_elevation_deg + (l.max_elevation_deg - l.min_elevation_deg) * f64::from(b) / f64::from(beams - 1)).to_radians()
            };
            for s in 0..samples {
                beam_directions.push((elevation, TAU * f64::from(s) / f64::from(samples)));
            }
        }
        let frames = (config.duration_secs * config.rate_hz).floor().max(0.0) as u32;
        let ce = spec.camera_error;
        let camera_error =
            Isometry3::from_parts(Translation3::new(0.0, 0.0, ce.height_m), UnitQuaternion::from_euler_angles(0.0, 0.0, ce.yaw_rad));
        let panorama = Panorama::from_config(camera);
        let render = config.camera_render.enabled.then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
            rng.set_stream(8);
            Render { rays: config.camera_render.rays(), remap: PanoramaRemap::new(&config.camera_render.model(), &panorama), rng }
        });
        Self {
            panorama,
            render,
            lidar_from_camera: camera.lidar_from_camera.isometry() * camera_error,
            workers,
            bends,
            machines,
            robot,
            map_from_scene: config.scene_from_map.isometry3().inverse(),
            frames,
            next: 0,
            lidar_rng,
            detector_rng,
            row_rng,
            beam_directions,
            config,
        }
    }

    /// The scene's structure.
    pub fn scene(&self) -> &Scene {
        &self.config.scene.structure
    }

    /// Frames the run will produce.
    pub fn frame_count(&self) -> u32 {
        self.frames
    }

    fn lidar_pose(&self, t: f64) -> Isometry3<f64> {
        let r = self.robot.at(t);
        Isometry3::from_parts(
            Translation3::new(r.position[0], r.position[1], self.config.lidar.mount_height_m),
            UnitQuaternion::from_euler_angles(0.0, 0.0, r.heading),
        )
    }

    /// The SLAM's drift at `t` (map frame, metres): grows, and a loop closure takes it back.
    fn drift(&self, t: f64) -> [f64; 2] {
        let f = &self.config.scene.slam_faults;
        let (s, c) = f.drift_heading_deg.to_radians().sin_cos();
        if f.jump_at_s > 0.0 && t >= f.jump_at_s {
            let d = f.drift_mps * (t - f.jump_at_s);
            [f.jump_m[0] + d * c, f.jump_m[1] + d * s]
        } else {
            let d = f.drift_mps * t;
            [d * c, d * s]
        }
    }

    /// The robot's legs at `t` around the true LiDAR pose: a trot, diagonal pairs in phase.
    fn legs(&self, t: f64, pose: &Isometry3<f64>, moving: bool) -> Vec<Aabb> {
        let g = &self.config.scene.legs;
        if !g.enabled {
            return Vec::new();
        }
        let top = (self.config.lidar.mount_height_m - g.hip_below_lidar_m).max(0.0);
        let half = 0.5 * g.thickness_m;
        [(1.0, 1.0, 0.0), (1.0, -1.0, std::f64::consts::PI), (-1.0, 1.0, std::f64::consts::PI), (-1.0, -1.0, 0.0)]
            .iter()
            .map(|&(sx, sy, phase)| {
                let swing = if moving { g.swing_m * (TAU * 1.5 * t + phase).sin() } else { 0.0 };
                let c = pose * Point3::new(sx * g.half_length_m + swing, sy * g.half_width_m, 0.0);
                Aabb { min: [c.x - half, c.y - half, 0.0], max: [c.x + half, c.y + half, top] }
            })
            .collect()
    }

    /// First hit along a ray, as the distance along the unit direction `d`.
    fn cast(&self, o: [f64; 3], d: [f64; 3], bodies: &Bodies) -> Option<f64> {
        self.cast_surface(o, d, bodies).map(|(t, _)| t)
    }

    /// First hit along a ray and what it hit.
    fn cast_surface(&self, o: [f64; 3], d: [f64; 3], bodies: &Bodies) -> Option<(f64, Surface)> {
        let scene = &self.config.scene.structure;
        let mut best = self.config.lidar.max_range_m;
        let mut hit = None;
        let mut take = |t: f64, what: Surface| {
            if t > 1e-6 && t < best {
                best = t;
                hit = Some(what);
            }
        };
        if d[2] < 0.0 {
            take(-o[2] / d[2], Surface::Floor);
        }
        let (dxy, oxy) = ([d[0], d[1]], [o[0], o[1]]);
        for (p, q) in scene.wall_edges() {
            let e = sub(q, p);
            let denom = cross(dxy, e);
            if denom.abs() < 1e-12 {
                continue;
            }
            let op = sub(p, oxy);
            let t = cross(op, e) / denom;
            let u = cross(op, dxy) / denom;
            if t > 0.0 && (0.0..=1.0).contains(&u) {
                let z = o[2] + t * d[2];
                if (0.0..=scene.wall_height_m).contains(&z) {
                    take(t, Surface::Wall);
                }
            }
        }
        for b in &scene.piles {
            if let Some(t) = ray_aabb(o, d, b) {
                take(t, Surface::Pile);
            }
        }
        for b in &bodies.legs {
            if let Some(t) = ray_aabb(o, d, b) {
                take(t, Surface::Leg);
            }
        }
        for (m, h) in &bodies.machines {
            // The ray in the machine's frame, where its body is an axis-aligned box.
            let ([ox, oy], [dx, dy]) = (m.in_body_frame([o[0], o[1]], true), m.in_body_frame([d[0], d[1]], false));
            let (hl, hw) = (m.half_length_m, m.half_width_m);
            if let Some(t) = ray_aabb([ox, oy, o[2]], [dx, dy, d[2]], &Aabb { min: [-hl, -hw, 0.0], max: [hl, hw, *h] }) {
                take(t, Surface::Machine);
            }
        }
        let r = scene.worker_radius_m;
        let a = dxy[0] * dxy[0] + dxy[1] * dxy[1];
        if a > 1e-12 {
            for (w, height) in &bodies.workers {
                let oc = sub(oxy, *w);
                let bq = 2.0 * (oc[0] * dxy[0] + oc[1] * dxy[1]);
                let c = oc[0] * oc[0] + oc[1] * oc[1] - r * r;
                let disc = bq * bq - 4.0 * a * c;
                if disc < 0.0 {
                    continue;
                }
                let t = (-bq - disc.sqrt()) / (2.0 * a);
                let z = o[2] + t * d[2];
                if (0.0..=*height).contains(&z) {
                    take(t, Surface::Worker(z));
                }
            }
        }
        hit.map(|what| (best, what))
    }

    /// The fisheye image the camera at `map_from_camera` (scene frame) sees, packed RGB.
    fn render(&self, rays: &[Option<[f64; 3]>], map_from_camera: &Isometry3<f64>, bodies: &Bodies) -> Vec<u8> {
        let structure = &self.config.scene.structure;
        let o = map_from_camera.translation.vector;
        let origin = [o.x, o.y, o.z];
        let rot = map_from_camera.rotation;
        let mut img = vec![0u8; rays.len() * 3];
        for (px, ray) in img.chunks_exact_mut(3).zip(rays) {
            let Some(r) = ray else { continue };
            let d = rot * nalgebra::Vector3::new(r[0], r[1], r[2]);
            let d = [d.x, d.y, d.z];
            let c = match self.cast_surface(origin, d, bodies) {
                None => colour::SKY,
                Some((_, Surface::Floor)) => colour::FLOOR,
                Some((t, Surface::Wall)) => {
                    let (x, y, z) = (origin[0] + t * d[0], origin[1] + t * d[1], origin[2] + t * d[2]);
                    let p = structure.poster;
                    if (x - p[0]).hypot(y - p[1]) < 0.2 && (z - p[2]).abs() < 0.45 { poster_colour(z, p[2]) } else { colour::WALL }
                }
                Some((_, Surface::Pile)) => colour::BRICKS,
                Some((_, Surface::Leg)) => colour::LEGS,
                Some((_, Surface::Machine)) => colour::MACHINE,
                Some((_, Surface::Worker(z))) => worker_colour(z),
            };
            px.copy_from_slice(&c);
        }
        img
    }

    /// Whether a body nearer the camera hides the worker at `p` (`k`-th) from it: another
    /// worker covering his centre's bearing, or a machine across the line of sight.
    fn hidden_from_camera(&self, cam: [f64; 2], k: usize, bodies: &Bodies) -> bool {
        let p = bodies.workers[k].0;
        let r = self.config.scene.structure.worker_radius_m;
        let (dx, dy) = (p[0] - cam[0], p[1] - cam[1]);
        let range = dx.hypot(dy);
        let bearing = dy.atan2(dx);
        let by_worker = bodies.workers.iter().enumerate().any(|(j, (q, _))| {
            let (ex, ey) = (q[0] - cam[0], q[1] - cam[1]);
            let rj = ex.hypot(ey);
            j != k && rj < range && rj > r && sitetrack_perception::wrap_pi(ey.atan2(ex) - bearing).abs() < (r / rj).asin()
        });
        let by_machine = bodies.machines.iter().any(|(m, _)| {
            // The line of sight in the machine's frame, against its footprint's edges.
            let (a, b) = (m.in_body_frame(cam, true), m.in_body_frame(p, true));
            let (hl, hw) = (m.half_length_m, m.half_width_m);
            let corners = [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]];
            (0..4).any(|i| segments_cross(a, b, corners[i], corners[(i + 1) % 4]))
        });
        by_worker || by_machine
    }

    fn normal(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        z * sigma
    }

    fn frame(&mut self, index: u32) -> SimFrame {
        let t = f64::from(index) / self.config.rate_hz;
        let stamp_ns = self.config.start_stamp_ns + (t * 1e9).round() as i64;
        let true_pose = self.lidar_pose(t);
        let spec = &self.config.scene;
        let structure = &spec.structure;
        let truths: Vec<(Sample, [f64; 2])> = self
            .workers
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let s = w.at(t);
                // Laying bricks is not standing still: the body sways a few centimetres.
                let sway = if s.moving { [0.0, 0.0] } else { [0.03 * (t * 2.7 + k as f64).sin(), 0.03 * (t * 1.9 + k as f64).cos()] };
                (s, [s.position[0] + sway[0], s.position[1] + sway[1]])
            })
            .collect();
        let bent: Vec<bool> = self.bends.iter().map(|b| b.iter().any(|&(t0, t1)| t >= t0 && t < t1)).collect();
        let mut machine_truths: Vec<MachineTruth> = Vec::with_capacity(self.machines.len());
        let mut machine_heights = Vec::with_capacity(self.machines.len());
        for (k, (tl, m)) in self.machines.iter().enumerate() {
            let s = tl.at(t);
            machine_truths.push(MachineTruth {
                id: k as u32 + 1,
                x: s.position[0],
                y: s.position[1],
                heading_rad: s.heading,
                half_length_m: 0.5 * m.length_m,
                half_width_m: 0.5 * m.width_m,
                moving: s.moving,
            });
            machine_heights.push(m.height_m);
        }
        let bodies = Bodies {
            workers: truths
                .iter()
                .zip(&bent)
                .map(|((_, p), &b)| (*p, if b { spec.bent_over.height_m } else { structure.worker_height_m }))
                .collect(),
            machines: machine_truths.iter().copied().zip(machine_heights).collect(),
            legs: self.legs(t, &true_pose, self.robot.at(t).moving),
        };

        // SLAM estimate of the pose: the true one perturbed, and drifted.
        let slam = &self.config.slam;
        let ex = Self::normal(&mut self.lidar_rng, slam.position_sigma_m);
        let ey = Self::normal(&mut self.lidar_rng, slam.position_sigma_m);
        let eyaw = Self::normal(&mut self.lidar_rng, slam.yaw_sigma_rad);
        let error = Isometry3::from_parts(Translation3::new(ex, ey, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, eyaw));
        let drift = self.drift(t);
        let estimated_pose = Translation3::new(drift[0], drift[1], 0.0) * true_pose * error;
        let register = estimated_pose * true_pose.inverse();

        let o = true_pose.translation.vector;
        let origin = [o.x, o.y, o.z];
        let (_, _, yaw) = true_pose.rotation.euler_angles();
        let mut points = Vec::with_capacity(self.beam_directions.len());
        for k in 0..self.beam_directions.len() {
            let (elevation, azimuth) = self.beam_directions[k];
            let (ce, se) = (elevation.cos(), elevation.sin());
            let a = azimuth + yaw;
            let d = [ce * a.cos(), ce * a.sin(), se];
            let Some(range) = self.cast(origin, d, &bodies) else { continue };
            let range = range + Self::normal(&mut self.lidar_rng, self.config.lidar.range_noise_m);
            let p = register * Point3::new(origin[0] + range * d[0], origin[1] + range * d[1], origin[2] + range * d[2]);
            points.push([p.x as f32, p.y as f32, p.z as f32]);
        }

        // Detector on the true camera pose.
        let map_from_camera = true_pose * self.lidar_from_camera;
        let camera_from_map = map_from_camera.inverse();
        let cam_xy = [map_from_camera.translation.vector.x, map_from_camera.translation.vector.y];
        let det = self.config.detector.clone();
        let structure = &self.config.scene.structure;
        let mut boxes = Vec::new();
        let mut box_sources = Vec::new();
        let mut workers = Vec::with_capacity(truths.len());
        for (k, (s, p)) in truths.iter().enumerate() {
            let lidar_range = (p[0] - origin[0]).hypot(p[1] - origin[1]);
            let visible = lidar_range <= self.config.lidar.max_range_m && structure.line_of_sight([origin[0], origin[1]], *p);
            let id = k as u32 + 1;
            workers.push(WorkerTruth { id, x: p[0], y: p[1], moving: s.moving, visible });
            if self.render.is_some() {
                continue; // the boxes come from the rendered image
            }
            let (theta, range) = sitetrack_perception::camera_azimuth(&camera_from_map, p[0], p[1], 1.0);
            let hidden = det.people_occlude && self.hidden_from_camera(cam_xy, k, &bodies);
            if range > det.max_range_m
                || bent[k]
                || hidden
                || !structure.line_of_sight(cam_xy, *p)
                || self.detector_rng.random_bool(det.miss_probability.clamp(0.0, 1.0))
            {
                continue;
            }
            let rng = &mut self.detector_rng;
            let half = (det.person_half_width_m / range.max(0.3)).atan() * (1.0 + Self::normal(rng, det.width_sigma)).max(0.3);
            let center = theta + Self::normal(rng, det.azimuth_sigma_rad);
            let rows = rows_of(
                &self.panorama,
                &camera_from_map,
                (p[0], p[1]),
                (0.0, structure.worker_height_m),
                det.row_sigma_px,
                &mut self.row_rng,
            );
            boxes.push(box_at(&self.panorama, center, half, rows, rng.random_range(0.5..0.95)));
            box_sources.push(BoxSource::Worker(id));
        }
        let mut rendered_panorama = None;
        let mut found = Vec::new();
        if let Some(r) = &self.render {
            let image = self.render(&r.rays, &map_from_camera, &bodies);
            let mut pano = vec![0u8; r.remap.width * r.remap.height * 3];
            if r.remap.remap(&image, 3, &mut pano) {
                found = blob_boxes(&pano, r.remap.width, r.remap.height, &self.config.camera_render);
                rendered_panorama = Some(pano);
            }
        }
        if let Some(r) = &mut self.render {
            // The stand-in misses as the simulated detector does: a cloth vest at
            // `miss_probability`, the printed one kept at `poster_probability`; the
            // simulated clutter is kept as in the box-based run.
            let mut keep = |p: f64| r.rng.random_bool(p.clamp(0.0, 1.0));
            for f in found {
                if keep(if f.printed { det.poster_probability } else { 1.0 - det.miss_probability }) {
                    boxes.push(f.bbox);
                    box_sources.push(BoxSource::Rendered);
                }
            }
        }
        let panorama = self.panorama;
        let rng = &mut self.detector_rng;
        let row_rng = &mut self.row_rng;
        let rendered = self.render.is_some();
        // The poster: seen from anywhere it is in line of sight of (rendered: on its wall).
        let poster_xy = [structure.poster[0], structure.poster[1] + 0.02];
        let (theta, range) =
            sitetrack_perception::camera_azimuth(&camera_from_map, structure.poster[0], structure.poster[1], structure.poster[2]);
        if !rendered
            && range <= det.max_range_m
            && structure.line_of_sight(cam_xy, poster_xy)
            && rng.random_bool(det.poster_probability.clamp(0.0, 1.0))
        {
            let half = (det.person_half_width_m / range.max(0.3)).atan();
            let center = theta + Self::normal(rng, det.azimuth_sigma_rad);
            // A picture of a person 0.9 m tall.
            let z = structure.poster[2];
            let rows = rows_of(&panorama, &camera_from_map, (poster_xy[0], poster_xy[1]), (z - 0.45, z + 0.45), det.row_sigma_px, row_rng);
            boxes.push(box_at(&panorama, center, half, rows, rng.random_range(0.4..0.8)));
            box_sources.push(BoxSource::Poster);
        }
        if det.false_positives_per_frame > 0.0
            && let Ok(poisson) = Poisson::new(det.false_positives_per_frame)
        {
            let n: f64 = poisson.sample(rng);
            for _ in 0..(n as u32).min(20) {
                let center = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let half = rng.random_range(0.02..0.08);
                let top = row_rng.random_range(0.2..0.5) * panorama.height_px;
                let rows = [top, (top + row_rng.random_range(0.1..0.4) * panorama.height_px).min(panorama.height_px - 1.0)];
                boxes.push(box_at(&panorama, center, half, rows, rng.random_range(0.3..0.6)));
                box_sources.push(BoxSource::Clutter);
            }
        }
        // Everything above is in the scene frame; the robot reports in its map frame.
        let m = self.map_from_scene;
        if m != Isometry3::identity() {
            for p in &mut points {
                let q = m * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                *p = [q.x as f32, q.y as f32, q.z as f32];
            }
            for w in &mut workers {
                let q = m * Point3::new(w.x, w.y, 0.0);
                (w.x, w.y) = (q.x, q.y);
            }
            let (_, _, map_yaw) = m.rotation.euler_angles();
            for mt in &mut machine_truths {
                let q = m * Point3::new(mt.x, mt.y, 0.0);
                (mt.x, mt.y) = (q.x, q.y);
                mt.heading_rad += map_yaw;
            }
        }
        SimFrame {
            index,
            stamp_ns,
            map_from_lidar: m * estimated_pose,
            true_map_from_lidar: m * true_pose,
            points_in_map: points,
            boxes,
            box_sources,
            workers,
            machines: machine_truths,
            panorama: rendered_panorama,
        }
    }
}

/// A box centred at camera azimuth `center` with angular half-width `half`; a box over
/// the seam extends past the right edge (`u_max > W`) or the left one (`u_min < 0`).
fn box_at(panorama: &Panorama, center: f64, half: f64, rows: [f64; 2], score: f64) -> BoundingBox {
    let u = panorama.column(center);
    let half_px = half * panorama.width_px / TAU;
    BoundingBox { u_min: u - half_px, u_max: u + half_px, label: Label::Person, score: score as f32, rows: Some(rows) }
}

/// Top and bottom rows of an upright body from `z_bottom` to `z_top` standing at `(x, y)`
/// (map frame), clipped to the panorama, with `sigma_px` of noise on each edge.
fn rows_of(
    panorama: &Panorama,
    camera_from_map: &Isometry3<f64>,
    (x, y): (f64, f64),
    (z_bottom, z_top): (f64, f64),
    sigma_px: f64,
    rng: &mut ChaCha8Rng,
) -> [f64; 2] {
    let row = |z: f64| {
        let p = camera_from_map * Point3::new(x, y, z);
        panorama.row(p.z.atan2(p.x.hypot(p.y)))
    };
    let last = panorama.height_px - 1.0;
    let top = (row(z_top) + Simulator::normal(rng, sigma_px)).clamp(0.0, last);
    let bottom = (row(z_bottom) + Simulator::normal(rng, sigma_px)).clamp(0.0, last);
    [top.min(bottom), top.max(bottom)]
}

impl Iterator for Simulator {
    type Item = SimFrame;

    fn next(&mut self) -> Option<SimFrame> {
        if self.next >= self.frames {
            return None;
        }
        let f = self.frame(self.next);
        self.next += 1;
        Some(f)
    }
}

fn ray_aabb(o: [f64; 3], d: [f64; 3], b: &Aabb) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
        } else {
            let (mut ta, mut tb) = ((b.min[k] - o[k]) / d[k], (b.max[k] - o[k]) / d[k]);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim(seconds: f64, seed: u64) -> Simulator {
        Simulator::new(SimConfig { duration_secs: seconds, seed, ..SimConfig::default() }, &CameraConfig::default())
    }

    #[test]
    fn same_seed_same_frames_other_seed_other_frames() {
        let a: Vec<SimFrame> = sim(2.0, 3).collect();
        let b: Vec<SimFrame> = sim(2.0, 3).collect();
        let c: Vec<SimFrame> = sim(2.0, 4).collect();
        assert_eq!(a.len(), 20);
        assert_eq!(a[10].points_in_map, b[10].points_in_map);
        assert_eq!(a[10].boxes, b[10].boxes);
        assert_ne!(a[10].points_in_map, c[10].points_in_map);
    }

    #[test]
    fn scan_hits_walls_floor_and_workers() {
        let f = sim(1.0, 1).next().expect("a frame");
        let s = Scene::bricklaying();
        // Most of the 1600 rays return (the corridor is closed at its ends).
        assert!(f.points_in_map.len() > 1200, "{}", f.points_in_map.len());
        let floor = f.points_in_map.iter().filter(|p| p[2].abs() < 0.1).count();
        assert!(floor > 100);
        // Points near a visible worker.
        for w in f.workers.iter().filter(|w| w.visible) {
            let near = f
                .points_in_map
                .iter()
                .filter(|p| (f64::from(p[0]) - w.x).hypot(f64::from(p[1]) - w.y) < s.worker_radius_m + 0.1 && p[2] > 0.2)
                .count();
            assert!(near > 0, "worker {} visible but not hit", w.id);
        }
    }

    #[test]
    fn workers_stop_for_several_seconds_and_the_robot_walks_the_long_corridor() {
        let frames: Vec<SimFrame> = sim(60.0, 7).collect();
        for id in 1..=2 {
            let mut longest = 0;
            let mut run = 0;
            for f in &frames {
                let moving = f.workers.iter().find(|w| w.id == id).map(|w| w.moving).unwrap_or(true);
                run = if moving { 0 } else { run + 1 };
                longest = longest.max(run);
            }
            assert!(longest >= 70, "worker {id} never stops for 7 s: {longest} frames");
        }
        let xs: Vec<f64> = frames.iter().map(|f| f.true_map_from_lidar.translation.vector.x).collect();
        let span = xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 3.0, "robot moved {span} m");
    }

    #[test]
    fn poster_is_detected_and_occluded_workers_are_not() {
        let frames: Vec<SimFrame> = sim(30.0, 7).collect();
        let posters = frames.iter().flat_map(|f| f.box_sources.iter()).filter(|s| **s == BoxSource::Poster).count();
        assert!(posters > 100, "{posters}");
        let s = Scene::bricklaying();
        assert!(!s.line_of_sight([2.0, 4.7], [7.25, 8.5]), "north arm hidden from the west arm");
        assert!(s.line_of_sight([2.0, 4.7], [9.0, 5.5]));
    }

    #[test]
    fn the_rendered_camera_finds_the_workers_and_the_poster_by_their_colours_alone() {
        let camera = CameraConfig::default();
        let config = SimConfig {
            duration_secs: 20.0,
            seed: 3,
            camera_render: RenderConfig { enabled: true, ..RenderConfig::default() },
            ..SimConfig::default()
        };
        let frames: Vec<SimFrame> = Simulator::new(config.clone(), &camera).collect();
        let panorama = Panorama::from_config(&camera);
        let covers = |b: &BoundingBox, u: f64| (u - b.u_min).rem_euclid(panorama.width_px) <= b.u_max - b.u_min;
        let (mut seen, mut found, mut poster) = (0, 0, 0);
        let structure = Scene::bricklaying();
        for f in &frames {
            assert!(f.box_sources.iter().all(|s| *s == BoxSource::Rendered || *s == BoxSource::Clutter));
            let camera_from_map = (f.true_map_from_lidar * camera.lidar_from_camera.isometry()).inverse();
            let cam = camera_from_map.inverse().translation.vector;
            for w in &f.workers {
                let (theta, range) = sitetrack_perception::camera_azimuth(&camera_from_map, w.x, w.y, 1.0);
                if range < 8.0 && structure.line_of_sight([cam.x, cam.y], [w.x, w.y]) {
                    seen += 1;
                    found += usize::from(f.boxes.iter().any(|b| covers(b, panorama.column(theta))));
                }
            }
            let p = structure.poster;
            let (theta, _) = sitetrack_perception::camera_azimuth(&camera_from_map, p[0], p[1], p[2]);
            poster += usize::from(f.boxes.iter().any(|b| covers(b, panorama.column(theta))));
        }
        // Misses (15 %), workers hidden by each other, and bends take some; most remain.
        assert!(seen > 150 && found as f64 > 0.6 * seen as f64, "{found} of {seen} worker-frames have a box");
        assert!(poster > 10, "the printed worker fools the stand-in too ({poster} frames)");
        // Deterministic, and the LiDAR is the box-based run's.
        let again: Vec<SimFrame> = Simulator::new(config.clone(), &camera).collect();
        assert!(frames.iter().zip(&again).all(|(a, b)| a.boxes == b.boxes));
        let boxes_run: Vec<SimFrame> = Simulator::new(SimConfig { camera_render: RenderConfig::default(), ..config }, &camera).collect();
        assert!(frames.iter().zip(&boxes_run).all(|(a, b)| a.points_in_map == b.points_in_map));
        // Fooled about as often as the simulated detector (its `poster_probability`).
        let simulated = boxes_run.iter().filter(|f| f.box_sources.contains(&BoxSource::Poster)).count();
        assert!((poster as f64 / simulated as f64 - 1.0).abs() < 0.2, "poster in {poster} frames rendered, {simulated} simulated");
    }

    #[test]
    fn the_stand_in_keeps_the_printed_worker_at_the_poster_probability() {
        let camera = CameraConfig::default();
        let panorama = Panorama::from_config(&camera);
        let structure = Scene::bricklaying();
        // Frames with a box on the poster's azimuth, with the poster kept always or never
        // (and cloth vests missed half the time either way).
        let poster_frames = |poster_probability: f64| {
            let mut config = SimConfig {
                duration_secs: 10.0,
                seed: 11,
                camera_render: RenderConfig { enabled: true, ..RenderConfig::default() },
                ..SimConfig::default()
            };
            config.detector.poster_probability = poster_probability;
            config.detector.miss_probability = 0.5;
            Simulator::new(config, &camera)
                .filter(|f| {
                    let camera_from_map = (f.true_map_from_lidar * camera.lidar_from_camera.isometry()).inverse();
                    let p = structure.poster;
                    let u = panorama.column(sitetrack_perception::camera_azimuth(&camera_from_map, p[0], p[1], p[2]).0);
                    f.boxes.iter().any(|b| b.rows.is_some() && (u - b.u_min).rem_euclid(panorama.width_px) <= b.u_max - b.u_min)
                })
                .count()
        };
        let (always, never) = (poster_frames(1.0), poster_frames(0.0));
        assert!(always > 40 && (never as f64) < 0.15 * always as f64, "poster kept always: {always} frames, never: {never}");
    }

    #[test]
    fn a_map_frame_placed_in_the_scene_moves_every_output_by_its_inverse() {
        let base = SimConfig { duration_secs: 1.0, seed: 5, ..SimConfig::default() };
        let scene_from_map = PlanarPose { x_m: 7.25, y_m: 1.8, yaw_deg: 90.0 };
        let moved = SimConfig { scene_from_map, ..base.clone() };
        let a = Simulator::new(base, &CameraConfig::default()).nth(5).expect("frame");
        let b = Simulator::new(moved, &CameraConfig::default()).nth(5).expect("frame");
        let t = scene_from_map.isometry3();
        assert_eq!(a.points_in_map.len(), b.points_in_map.len());
        for (p, q) in a.points_in_map.iter().zip(&b.points_in_map) {
            let back = t * Point3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
            assert!((back.x - f64::from(p[0])).abs() < 1e-4 && (back.y - f64::from(p[1])).abs() < 1e-4, "{p:?} vs {back:?}");
        }
        let pose = t * b.map_from_lidar;
        assert!((pose.translation.vector - a.map_from_lidar.translation.vector).norm() < 1e-9);
        for (w, v) in a.workers.iter().zip(&b.workers) {
            let back = t * Point3::new(v.x, v.y, 0.0);
            assert!((back.x - w.x).abs() < 1e-9 && (back.y - w.y).abs() < 1e-9);
        }
        assert_eq!(a.boxes, b.boxes, "the camera sees the same scene");
    }

    #[test]
    fn the_short_corridor_robot_walks_north_south() {
        let cfg = SimConfig { duration_secs: 40.0, robot_path: RobotPath::ShortCorridor, ..SimConfig::default() };
        let ys: Vec<f64> = Simulator::new(cfg, &CameraConfig::default()).map(|f| f.true_map_from_lidar.translation.vector.y).collect();
        let span = ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 2.5, "robot moved {span} m along y");
    }

    #[test]
    fn the_standing_scene_has_worker_2_at_his_wall_from_the_first_frame() {
        let config = SimConfig { duration_secs: 50.0, scene: SceneSpec::named("standing").expect("a scene"), ..SimConfig::default() };
        let frames: Vec<SimFrame> = Simulator::new(config, &CameraConfig::default()).collect();
        for f in frames.iter().take(400) {
            let w2 = f.workers.iter().find(|w| w.id == 2).expect("worker 2");
            assert!(!w2.moving && (w2.x - 7.2).abs() < 0.1 && (w2.y - 8.6).abs() < 0.1, "frame {}: {w2:?}", f.index);
        }
        assert!(frames.iter().skip(400).any(|f| f.workers.iter().any(|w| w.id == 2 && w.moving)), "then he walks");
        let slow = SimConfig { duration_secs: 60.0, scene: SceneSpec::named("slow").expect("a scene"), ..SimConfig::default() };
        let frames: Vec<SimFrame> = Simulator::new(slow, &CameraConfig::default()).collect();
        // Over whole seconds (the sway of a worker at work averages out).
        let per_second = frames
            .windows(11)
            .flat_map(|p| p[0].workers.iter().zip(&p[10].workers).map(|(a, b)| (b.x - a.x).hypot(b.y - a.y)))
            .fold(0.0, f64::max);
        assert!(per_second < 0.5, "every worker slower than 0.5 m/s: {per_second}");
    }

    fn scene_frames(name: &str, seconds: f64, seed: u64) -> Vec<SimFrame> {
        let config = SimConfig { duration_secs: seconds, seed, scene: SceneSpec::named(name).expect("a scene"), ..SimConfig::default() };
        Simulator::new(config, &CameraConfig::default()).collect()
    }

    #[test]
    fn the_machine_is_in_the_scan_drives_and_gets_no_box() {
        let frames = scene_frames("machine", 40.0, 3);
        let moved = frames.iter().filter(|f| f.machines.first().is_some_and(|m| m.moving)).count();
        assert!(moved > 50, "the dumper drives: {moved} frames");
        let hit = frames
            .iter()
            .filter(|f| {
                f.machines
                    .iter()
                    .any(|m| f.points_in_map.iter().any(|p| p[2] > 0.3 && m.distance_to(f64::from(p[0]), f64::from(p[1])) < 0.05))
            })
            .count();
        assert!(hit > 50, "the LiDAR sees it in {hit} frames");
        assert!(frames.iter().all(|f| f.box_sources.iter().all(|s| !matches!(s, BoxSource::Worker(id) if *id > 2))));
    }

    #[test]
    fn the_legs_scene_puts_points_beside_the_lidar_and_the_corridor_does_not() {
        // Points under the LiDAR within the body's footprint (the pipeline's own_body box).
        let on_body = |frames: &[SimFrame]| {
            frames
                .iter()
                .map(|f| {
                    let lidar_from_map = f.true_map_from_lidar.inverse();
                    f.points_in_map
                        .iter()
                        .map(|p| lidar_from_map * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                        .filter(|q| q.x.abs() < 0.45 && q.y.abs() < 0.22 && q.z < 0.0)
                        .count()
                })
                .sum::<usize>()
        };
        assert!(on_body(&scene_frames("legs", 5.0, 2)) > 200);
        assert_eq!(on_body(&scene_frames("corridor", 5.0, 2)), 0);
    }

    #[test]
    fn slam_drift_grows_and_the_loop_closure_takes_it_back_in_one_frame() {
        let frames = scene_frames("drift-jump", 80.0, 4);
        let error = |f: &SimFrame| (f.map_from_lidar.translation.vector - f.true_map_from_lidar.translation.vector).xy().norm();
        let before = error(&frames[749]);
        let after = error(&frames[751]);
        assert!(before > 0.3 && after < 0.1, "error {before} m before the jump, {after} m after");
    }

    #[test]
    fn bent_workers_are_missed_for_seconds_and_calibration_error_moves_the_boxes() {
        let frames = scene_frames("bent-over", 120.0, 5);
        // Longest run of frames in which a visible, working worker got no box.
        let mut longest = 0;
        for id in 1..=2 {
            let mut run = 0;
            for f in &frames {
                let w = f.workers.iter().find(|w| w.id == id).expect("worker");
                let boxed = f.box_sources.contains(&BoxSource::Worker(id));
                run = if !w.moving && !boxed && (w.x - f.true_map_from_lidar.translation.vector.x).abs() < 6.0 { run + 1 } else { 0 };
                longest = longest.max(run);
            }
        }
        assert!(longest >= 10, "a bend hides a worker for a second or more: {longest} frames");
        let base = SimConfig { duration_secs: 1.0, seed: 9, ..SimConfig::default() };
        let off = SimConfig { scene: SceneSpec::named("calibration").expect("scene"), ..base.clone() };
        let a = Simulator::new(base, &CameraConfig::default()).nth(3).expect("frame");
        let b =
            Simulator::new(SimConfig { scene: SceneSpec { position_jitter_m: 0.0, ..off.scene.clone() }, ..off }, &CameraConfig::default())
                .nth(3)
                .expect("frame");
        assert_eq!(a.points_in_map, b.points_in_map, "the LiDAR is the same");
        assert_ne!(a.boxes, b.boxes, "the camera is not where it is calibrated");
    }

    #[test]
    fn a_worker_behind_another_gets_no_box() {
        let frames = scene_frames("occlusion", 150.0, 6);
        let hidden = frames
            .iter()
            .filter(|f| {
                let cam = f.true_map_from_lidar.translation.vector;
                let (a, b) = (f.workers[0], f.workers[1]);
                let bearing = |w: &WorkerTruth| (w.y - cam.y).atan2(w.x - cam.x);
                let (ra, rb) = ((a.x - cam.x).hypot(a.y - cam.y), (b.x - cam.x).hypot(b.y - cam.y));
                let (far, near, r) = if ra > rb { (a, b, rb) } else { (b, a, ra) };
                sitetrack_perception::wrap_pi(bearing(&far) - bearing(&near)).abs() < 0.5 * (0.22 / r).asin()
                    && f.box_sources.contains(&BoxSource::Worker(far.id))
            })
            .count();
        assert_eq!(hidden, 0, "frames with a box on a worker hidden behind another");
        let aligned = frames
            .iter()
            .filter(|f| {
                let cam = f.true_map_from_lidar.translation.vector;
                let bearing = |w: &WorkerTruth| (w.y - cam.y).atan2(w.x - cam.x);
                sitetrack_perception::wrap_pi(bearing(&f.workers[0]) - bearing(&f.workers[1])).abs() < 0.05
            })
            .count();
        assert!(aligned > 5, "the scene lines them up: {aligned} frames");
    }
}
