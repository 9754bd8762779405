//! One frame through grid -> cluster -> fusion -> tracking.
//!
//! [`Pipeline::process`] takes a [`Frame`]: points registered in the map frame, the
//! LiDAR pose in the map frame (`map_from_lidar`, from SLAM), the scan stamp, and the
//! panorama boxes paired with the scan (if any). It returns the confirmed tracks.
//! Bad input never panics: non-finite points, points outside the height band or the
//! grid, and malformed boxes are counted and skipped; a frame with no usable point, a
//! non-finite pose or a stamp that does not increase is rejected with a
//! [`FrameError`] and leaves every accepted state untouched.

use nalgebra::Isometry3;
use serde::Serialize;

use crate::cluster::{self, DynamicObject};
use crate::config::{Mode, PipelineConfig};
use sitetrack_proto::Label;

use crate::camera::{self, AzimuthBox, BoundingBox, Panorama};
use crate::geometry::Wedge;
use crate::grid::{BandPoints, DynamicCell, OccupancyGrid, OwnBody};
use crate::profile::{RangeProfile, Segment};
use crate::safety::{SafetyConfig, SafetyMonitor, SafetyOutput};
use crate::tracking::{CameraCues, Observation, ScanShadow, ScanThrough, Support, TrackReport, Tracker};

/// One registered scan and what came with it.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Scan stamp, nanoseconds since the UNIX epoch.
    pub stamp_ns: i64,
    /// LiDAR pose in the SLAM map frame.
    pub map_from_lidar: &'a Isometry3<f64>,
    /// Points registered in the map frame, metres.
    pub points_in_map: &'a [[f32; 3]],
    /// Panorama boxes paired with this scan; `None` when no detection was paired.
    pub boxes: Option<&'a [BoundingBox]>,
}

/// Why a frame was rejected. The pipeline's state is unchanged by a rejected frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The stamp goes back or repeats.
    #[error("scan stamp {stamp_ns} ns does not come after the previous scan's {previous_ns} ns; frame skipped")]
    StampNotIncreasing {
        /// The previous frame's stamp, ns.
        previous_ns: i64,
        /// This frame's stamp, ns.
        stamp_ns: i64,
    },
    #[error(
        "scan has no usable point ({total} points, {non_finite} non-finite, {out_of_band} outside the height band, {out_of_grid} outside the grid); frame skipped"
    )]
    /// No point is finite, in the height band and in the grid.
    EmptyScan {
        /// Points in the scan.
        total: u64,
        /// Points with a NaN or infinite coordinate.
        non_finite: u64,
        /// Finite points outside the height band.
        out_of_band: u64,
        /// Points in the band but outside the grid.
        out_of_grid: u64,
    },
    /// The LiDAR pose holds a NaN or infinite value.
    #[error("LiDAR pose is not finite; frame skipped")]
    NonFinitePose,
}

/// Running counters of everything skipped, for status messages and summaries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Frames the pipeline processed.
    pub frames_processed: u64,
    /// Frames rejected for a stamp that did not increase.
    pub frames_rejected_stamp: u64,
    /// Frames rejected for having no usable point.
    pub frames_rejected_empty: u64,
    /// Frames rejected for a non-finite pose.
    pub frames_rejected_pose: u64,
    /// Points that reached the grid.
    pub points_used: u64,
    /// Points with a NaN or infinite coordinate.
    pub points_non_finite: u64,
    /// Points outside the height band.
    pub points_out_of_band: u64,
    /// Points outside the grid.
    pub points_out_of_grid: u64,
    /// Boxes whose rows gave a range gate (`fusion.range_gate`).
    pub boxes_range_gated: u64,
    /// Points on the robot's own body (`own_body`), dropped.
    pub points_own_body: u64,
    /// Boxes used for matching.
    pub boxes_used: u64,
    /// Malformed boxes (non-finite, inverted, wider than the panorama).
    pub boxes_invalid: u64,
    /// Boxes below `fusion.min_box_score`.
    pub boxes_low_score: u64,
    /// Boxes whose bottom lies above the camera's horizon (`fusion.drop_above_horizon`).
    pub boxes_above_horizon: u64,
    /// Dynamic objects found.
    pub objects: u64,
    /// Components larger than a person, dropped.
    pub objects_too_large: u64,
    /// Components with too few points, dropped.
    pub objects_too_few_points: u64,
    /// Pose jumps that cleared the grid's memory (`grid.reset_on_jump_m`).
    pub pose_jumps: u64,
    /// Still, person-shaped clusters that a camera box confirmed (fusion mode).
    pub still_objects: u64,
    /// Still clusters on a box dropped because the LiDAR could not see above them and
    /// no person track was near (`still.top_clearance_deg`).
    pub still_top_unseen: u64,
    /// Still clusters on a box dropped because they did not stand out in front of what
    /// lies beside them (a wall's patch, a corner; `still.background_margin_m`).
    pub still_not_clear: u64,
    /// Clusters that would have held a person track but lie on structure
    /// (`hold.clear_of_structure`).
    pub hold_on_structure: u64,
    /// Objects no box labels and no track lies near that lie on structure, dropped
    /// (`cluster.births_clear_of_structure`).
    pub births_on_structure: u64,
    /// Moving objects split into one observation per person box on them
    /// (`fusion.split_by_boxes`): people walking together whom the cells merged.
    pub objects_split_by_boxes: u64,
    /// Still workers found on the range profile's segments (`still.segments`): bodies
    /// whose cells run into a wall or a neighbour.
    pub still_segments: u64,
    /// Track-frames of person tracks fed by the still body the LiDAR sees (`hold`).
    pub tracks_held_by_lidar: u64,
    /// Person tracks held while a body in front hid them.
    pub tracks_held_by_occlusion: u64,
    /// Held tracks moved onto the body the scan sees beyond them (`tracker.held_scan_range`).
    pub tracks_held_on_scan: u64,
    /// Objects that started no track beside a person track an object fed
    /// (`tracker.birth_clearance_m`).
    pub births_beside_tracks: u64,
}

/// What the still-worker search needs of the frame's camera matching.
struct StillCues<'a> {
    camera_from_map: &'a Isometry3<f64>,
    track_z_m: f64,
    boxes: &'a [AzimuthBox],
    occluders: &'a [camera::Sighting],
    /// Map positions of the person tracks.
    people: &'a [[f64; 2]],
    /// This frame's moving objects (body centres): a still cluster beside one is the
    /// same body, already observed.
    moving: &'a [Observation],
}

/// What one processed frame produced.
#[derive(Debug, Clone, Default)]
pub struct FrameOutput {
    /// The frame's stamp, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// Dynamic objects of this frame (map frame), before tracking.
    pub objects: Vec<DynamicObject>,
    /// Objects that matched a camera box.
    pub labelled_objects: usize,
    /// Confirmed tracks after this frame.
    pub tracks: Vec<TrackReport>,
    /// The on-board safety output of this frame.
    pub safety: SafetyOutput,
}

/// The whole onboard pipeline.
#[derive(Debug, Clone)]
pub struct Pipeline {
    config: PipelineConfig,
    grid: OccupancyGrid,
    tracker: Tracker,
    panorama: Panorama,
    lidar_from_camera: Isometry3<f64>,
    last_stamp_ns: Option<i64>,
    counters: Counters,
    dynamic: Vec<DynamicCell>,
    objects: Vec<DynamicObject>,
    still_cells: Vec<DynamicCell>,
    still_objects: Vec<DynamicObject>,
    /// The profile's segments, unfiltered (made once a frame, when first needed).
    still_segments: Vec<Segment>,
    segments_frame: Option<u64>,
    /// This frame's points in the grid's band, off the robot's body.
    band: BandPoints,
    /// The scan's nearest return by bearing (`still`).
    profile: RangeProfile,
    /// The frame (`counters.frames_processed`) the profile was made in.
    profile_frame: Option<u64>,
    hold_cells: Vec<DynamicCell>,
    hold_objects: Vec<DynamicObject>,
    /// The LiDAR's map position in the last accepted frame.
    last_lidar: Option<[f64; 3]>,
    /// Tangent of the highest elevation any return has had in the LiDAR frame: the
    /// highest beam, learned from the scans (`still.top_clearance_deg`).
    lidar_max_tan: f64,
    /// Tangent of the lowest beam's elevation, learned with the highest.
    lidar_min_tan: f64,
    /// The safety output's state (its hysteresis and the robot's velocity).
    safety: SafetyMonitor,
}

/// Every `LEARN_STRIDE`-th point teaches the highest beam's elevation (a prime, so it
/// walks every beam whether scans are stored beam by beam or column by column).
const LEARN_STRIDE: usize = 7;

/// Where the body behind `o`'s points is: their centroid moved `offset_m` away from the
/// sensor at `sensor` (map frame), along the line of sight (the LiDAR sees the near side).
fn body_centre(o: &DynamicObject, sensor: [f64; 2], offset_m: f64) -> [f64; 2] {
    let (dx, dy) = (o.x - sensor[0], o.y - sensor[1]);
    let range = dx.hypot(dy);
    if offset_m <= 0.0 || !range.is_finite() || range < 1e-6 {
        return [o.x, o.y];
    }
    [o.x + dx / range * offset_m, o.y + dy / range * offset_m]
}

/// Objects within the camera's range matched to boxes by bearing, front-most first
/// (`occluders` hide what lies behind them): `(object index, box index)` pairs.
fn match_objects(
    f: &crate::config::CameraMatchConfig,
    objects: &[DynamicObject],
    camera_from_map: &nalgebra::Isometry3<f64>,
    track_z_m: f64,
    boxes: &[AzimuthBox],
    occluders: &[camera::Sighting],
) -> Vec<(usize, usize)> {
    let mut candidates = Vec::new();
    let mut sightings = Vec::new();
    for (k, o) in objects.iter().enumerate() {
        let (azimuth_rad, range_m) = camera::camera_azimuth(camera_from_map, o.x, o.y, track_z_m);
        if range_m <= f.max_range_m {
            candidates.push(k);
            sightings.push(camera::Sighting { azimuth_rad, range_m });
        }
    }
    camera::match_front_most(&sightings, occluders, boxes, f.gate_margin_rad, f.occlusion_margin_m)
        .into_iter()
        .map(|(k, b)| (candidates[k], b))
        .collect()
}

/// The range profile and the frame it was last made for, borrowed apart from the
/// pipeline (the tracker's scan shadows make it from inside its step).
struct ProfileMade<'a> {
    profile: &'a mut RangeProfile,
    frame: &'a mut Option<u64>,
}

impl ProfileMade<'_> {
    /// Makes the profile of frame `frame_no`'s band, once a frame.
    fn ensure(&mut self, frame_no: u64, band: &BandPoints, lidar: [f64; 3], depth_m: f64) {
        if *self.frame != Some(frame_no) {
            *self.frame = Some(frame_no);
            self.profile.update(band, lidar, depth_m);
        }
    }
}

impl Pipeline {
    /// Builds a pipeline; the configuration is validated first.
    pub fn new(config: PipelineConfig) -> Result<Self, crate::config::ConfigError> {
        config.validate()?;
        // Without the camera no track carries a label: every moving track is a person.
        let lidar_only = config.mode == Mode::LidarOnly;
        let safety =
            SafetyMonitor::new(SafetyConfig { moving_unknown: config.safety.moving_unknown || lidar_only, ..config.safety.clone() });
        Ok(Self {
            grid: OccupancyGrid::new(&config.grid),
            tracker: Tracker::new(&config.tracker),
            panorama: Panorama::from_config(&config.camera),
            lidar_from_camera: config.camera.lidar_from_camera.isometry(),
            config,
            last_stamp_ns: None,
            counters: Counters::default(),
            dynamic: Vec::new(),
            objects: Vec::new(),
            still_cells: Vec::new(),
            still_objects: Vec::new(),
            still_segments: Vec::new(),
            segments_frame: None,
            band: BandPoints::default(),
            profile: RangeProfile::default(),
            profile_frame: None,
            hold_cells: Vec::new(),
            hold_objects: Vec::new(),
            last_lidar: None,
            lidar_max_tan: f64::NEG_INFINITY,
            lidar_min_tan: f64::INFINITY,
            safety,
        })
    }

    /// Everything skipped so far, by reason.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The safety output of a frame [`Pipeline::process`] rejected: the configured fault
    /// level (the only state a rejected frame changes).
    pub fn safety_fault(&mut self) -> SafetyOutput {
        self.safety.fault()
    }

    /// The occupancy grid, for inspection.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// Person-shaped clusters of the frame's occupied cells matched to `boxes`
    /// by bearing, front-most first: labelled observations, and which boxes they took.
    /// A cluster whose top the LiDAR could not see over starts nothing; it may only feed
    /// a person track it lies within `tracker.gate_m` of. Boxes no cluster took are then
    /// tried on the range profile's segments (`still.segments`): a worker whose cells
    /// run into his wall or his neighbour's.
    fn still_workers(&mut self, map_from_lidar: &Isometry3<f64>, cues: &StillCues<'_>) -> (Vec<Observation>, Vec<bool>) {
        let st = self.config.still.clone();
        let floor = self.config.grid.floor_z_m;
        self.grid.occupied_cells(&mut self.still_cells);
        // Only cells on the boxes' bearings are clustered, so the cost follows the boxes,
        // not the scan: each box's span widened at the cell's range by a person's
        // footprint and the reach, so a cluster the wedge cuts is already too large to pass.
        let res = self.config.grid.resolution_m;
        let widen_m = st.max_extent_m + f64::from(st.reach_cells + 1) * res;
        let margin = self.config.fusion.gate_margin_rad;
        let wedges: Vec<Wedge> = cues.boxes.iter().map(|b| Wedge::new(b.center_rad, b.half_width_rad + margin)).collect();
        self.still_cells.retain(|c| {
            let n = f64::from(c.points.max(1));
            let p = cues.camera_from_map * nalgebra::Point3::new(c.sum_x / n, c.sum_y / n, cues.track_z_m);
            let range = (p.x * p.x + p.y * p.y).sqrt();
            // At the camera every bearing is its own: the cell is on every box's.
            range < 1e-3 || wedges.iter().any(|w| w.admits(p.x, p.y, range, widen_m))
        });
        let shape = crate::config::ClusterConfig {
            max_extent_m: st.max_extent_m,
            min_points: st.min_points,
            split_by_tracks: false,
            ..Default::default()
        };
        cluster::cluster_within(&self.still_cells, res, &shape, st.reach_cells, &[], &mut self.still_objects);
        // A person's height: walls and columns reach higher, piles stay lower.
        let (top_lo, top_hi) = (floor + st.top_min_m, floor + st.top_max_m);
        self.still_objects.retain(|o| o.top_z >= top_lo && o.top_z <= top_hi);
        let sensor = [map_from_lidar.translation.vector.x, map_from_lidar.translation.vector.y];
        let mut used = vec![false; cues.boxes.len()];
        let mut out = Vec::new();
        let pairs =
            match_objects(&self.config.fusion, &self.still_objects, cues.camera_from_map, cues.track_z_m, cues.boxes, cues.occluders);
        // The profile costs a pass over the scan: made only for a frame that needs it.
        for (k, b) in pairs {
            let o = self.still_objects[k];
            if !self.still_may_observe(map_from_lidar, &o, &cues.boxes[b], cues) {
                continue;
            }
            if st.background_margin_m > 0.0 {
                self.make_profile(map_from_lidar);
            }
            if !self.profile.stands_out(sensor, &o, res, &st) {
                self.counters.still_not_clear += 1;
                continue;
            }
            let [x, y] = body_centre(&o, sensor, self.config.cluster.surface_offset_m);
            out.push(Observation { x, y, half_width: o.half_width, label: Some((cues.boxes[b].label, cues.boxes[b].score)) });
            used[b] = true;
        }
        // Boxes left: the bodies on the profile's segments.
        let left: Vec<usize> = (0..cues.boxes.len()).filter(|&b| !used[b]).collect();
        if !st.segments || left.is_empty() {
            return (out, used);
        }
        self.make_profile(map_from_lidar);
        self.make_segments();
        // Near the robot the highest beam passes under a person's head: there a segment
        // must reach up to that beam (less a cell's worth of slack) instead.
        let lidar = map_from_lidar.translation.vector;
        let beam_tan = self.lidar_max_tan;
        let segments: Vec<Segment> = self
            .still_segments
            .iter()
            .filter(|s| {
                let beam_z = lidar.z + (s.object.x - lidar.x).hypot(s.object.y - lidar.y) * beam_tan;
                s.object.top_z >= top_lo.min(beam_z - res) && s.object.top_z <= top_hi
            })
            .copied()
            .collect();
        let objects: Vec<DynamicObject> = segments.iter().map(|s| s.object).collect();
        let boxes: Vec<AzimuthBox> = left.iter().map(|&b| cues.boxes[b]).collect();
        let pairs = match_objects(&self.config.fusion, &objects, cues.camera_from_map, cues.track_z_m, &boxes, cues.occluders);
        for (k, j) in pairs {
            let (seg, b) = (&segments[k], left[j]);
            if !self.still_may_observe(map_from_lidar, &seg.object, &cues.boxes[b], cues) {
                continue;
            }
            if !seg.stands_clear(sensor, &st) {
                self.counters.still_not_clear += 1;
                continue;
            }
            self.counters.still_segments += 1;
            let [x, y] = body_centre(&seg.object, sensor, self.config.cluster.surface_offset_m);
            out.push(Observation { x, y, half_width: seg.object.half_width, label: Some((cues.boxes[b].label, cues.boxes[b].score)) });
            used[b] = true;
        }
        (out, used)
    }

    /// Splits each moving object wider than one body (`fusion.split_min_half_width_m`)
    /// whose bearings hold person boxes no object took, besides its own box, into one
    /// observation per box: on the box's bearing at the object's range from the camera,
    /// moved to the body's centre like any object. `box_of` is the box each object took;
    /// the boxes used are marked. A whole person's box on the bearing of a person track
    /// (`behind`: their predicted positions) farther than the object by
    /// `split_behind_margin_m`, whose rows put its feet nearer that track than the object,
    /// is left to that track. Returns the objects split.
    #[allow(clippy::too_many_arguments)]
    fn split_by_boxes(
        &self,
        camera_from_map: &Isometry3<f64>,
        track_z_m: f64,
        boxes: &[AzimuthBox],
        behind: &[[f64; 2]],
        box_of: &[Option<usize>],
        box_used: &mut [bool],
        observations: &mut Vec<Observation>,
    ) -> u64 {
        let f = &self.config.fusion;
        let map_from_camera = camera_from_map.inverse();
        let sensor = map_from_camera.translation.vector;
        let offset = self.config.cluster.surface_offset_m;
        let res = self.config.grid.resolution_m;
        let mut split = 0;
        for (k, o) in self.objects.iter().enumerate() {
            if o.half_width < f.split_min_half_width_m {
                continue;
            }
            let at = camera_from_map * nalgebra::Point3::new(o.x, o.y, track_z_m);
            let (azimuth, range) = (at.y.atan2(at.x), at.x.hypot(at.y));
            if !(range > 1e-3 && range <= f.max_range_m) {
                continue;
            }
            let span = (o.half_width / range).atan();
            let person = |b: &AzimuthBox| b.label == Label::Person;
            // Whether the box is that of a person track standing behind the object, on its
            // bearing: the box's rows put its feet nearer the track than the object.
            let track_behind = |bx: &AzimuthBox| {
                let Some(feet_m) = bx.range.filter(|g| g.near_m > 0.0).map(|g| 0.5 * (g.near_m + g.far_m)) else {
                    return false;
                };
                f.split_behind_margin_m >= 0.0
                    && behind.iter().any(|p| {
                        let q = camera_from_map * nalgebra::Point3::new(p[0], p[1], track_z_m);
                        let track_m = q.x.hypot(q.y);
                        track_m > range + f.split_behind_margin_m
                            && (feet_m - track_m).abs() < (feet_m - range).abs()
                            && crate::geometry::azimuth_distance(bx.center_rad, q.y.atan2(q.x)) <= bx.half_width_rad + f.gate_margin_rad
                    })
            };
            let mut on: Vec<usize> = box_of[k].filter(|&b| person(&boxes[b])).into_iter().collect();
            on.extend((0..boxes.len()).filter(|&b| {
                let bx = &boxes[b];
                !box_used[b]
                    && person(bx)
                    && crate::geometry::azimuth_distance(bx.center_rad, azimuth) <= span
                    && bx.range.is_none_or(|g| g.admits(range))
                    && !track_behind(bx)
            }));
            if on.len() < 2 {
                continue;
            }
            let n = on.len() as f64;
            let bodies: Vec<Observation> = on
                .iter()
                .map(|&b| {
                    let bx = &boxes[b];
                    let q = map_from_camera * nalgebra::Point3::new(range * bx.center_rad.cos(), range * bx.center_rad.sin(), at.z);
                    let surface = DynamicObject { x: q.x, y: q.y, ..*o };
                    let [x, y] = body_centre(&surface, [sensor.x, sensor.y], offset);
                    Observation { x, y, half_width: (o.half_width / n).max(0.5 * res), label: Some((bx.label, bx.score)) }
                })
                .collect();
            for &b in &on {
                box_used[b] = true;
            }
            observations[k] = bodies[0];
            observations.extend_from_slice(&bodies[1..]);
            split += 1;
        }
        split
    }

    /// The profile of this frame's scan (made once a frame, when first needed).
    fn make_profile(&mut self, map_from_lidar: &Isometry3<f64>) {
        let lidar = map_from_lidar.translation.vector;
        let mut made = ProfileMade { profile: &mut self.profile, frame: &mut self.profile_frame };
        made.ensure(self.counters.frames_processed, &self.band, [lidar.x, lidar.y, lidar.z], self.config.still.segment_depth_m);
    }

    /// The profile's segments of this frame (made once a frame, after the profile).
    fn make_segments(&mut self) {
        if self.segments_frame == Some(self.counters.frames_processed) {
            return;
        }
        self.segments_frame = Some(self.counters.frames_processed);
        self.profile.segments(self.config.grid.resolution_m, &self.config.still, &mut self.still_segments);
    }

    /// The hold's clusters that a box labelled, or that are bodies standing off what lies
    /// beside them: each of the others must coincide (within `hold.gate_m`) with a
    /// segment of the range profile that stands clear (`still.line_margin_m`). A patch of
    /// a wall seen at an angle, which the cells make into a person-sized cluster, is on
    /// its wall's line.
    fn clear_of_structure(&self, held: Vec<Observation>, lidar: [f64; 3]) -> Vec<Observation> {
        let bodies = self.clear_bodies(lidar);
        held.into_iter().filter(|o| o.label.is_some() || self.on_a_body(o, &bodies)).collect()
    }

    /// The centres of this frame's profile segments that stand clear (`still.line_margin_m`).
    fn clear_bodies(&self, lidar: [f64; 3]) -> Vec<[f64; 2]> {
        let sensor = [lidar[0], lidar[1]];
        let offset = self.config.cluster.surface_offset_m;
        let st = &self.config.still;
        self.still_segments.iter().filter(|s| s.stands_clear(sensor, st)).map(|s| body_centre(&s.object, sensor, offset)).collect()
    }

    /// Whether `o` lies within `hold.gate_m` of one of `bodies`.
    fn on_a_body(&self, o: &Observation, bodies: &[[f64; 2]]) -> bool {
        bodies.iter().any(|c| (c[0] - o.x).hypot(c[1] - o.y) <= self.config.hold.gate_m)
    }

    /// Whether a still candidate `o` on box `b` may become an observation: not the body
    /// of a moving object, and either seen over by the LiDAR, under a standing person's
    /// box (`still.whole_box_births`), or beside a person track it feeds (counted when it
    /// fails the last).
    fn still_may_observe(&mut self, map_from_lidar: &Isometry3<f64>, o: &DynamicObject, b: &AzimuthBox, cues: &StillCues<'_>) -> bool {
        let st = &self.config.still;
        let on_box = |m: &Observation| {
            let at = cues.camera_from_map * nalgebra::Point3::new(m.x, m.y, cues.track_z_m);
            crate::geometry::azimuth_distance(at.y.atan2(at.x), b.center_rad) <= b.half_width_rad + self.config.fusion.gate_margin_rad
        };
        let near = |m: &Observation| (m.x - o.x).hypot(m.y - o.y) <= st.object_gate_m && (!st.object_gate_on_box || on_box(m));
        if st.object_gate_m > 0.0 && cues.moving.iter().any(near) {
            return false;
        }
        let ceiling_rad = self.lidar_max_tan.atan() - st.top_clearance_deg.to_radians();
        let top = map_from_lidar.inverse() * nalgebra::Point3::new(o.x, o.y, o.top_z);
        let top_seen = top.z.atan2(top.x.hypot(top.y)) <= ceiling_rad;
        let gate_m = self.config.tracker.gate_m;
        let feeds = cues.people.iter().any(|p| (p[0] - o.x).hypot(p[1] - o.y) <= gate_m);
        // Near the robot the top is never seen over: a box as tall as a standing person
        // whose two-sided range gate admits the cluster tells a person from a column.
        let whole = st.whole_box_births && b.range.is_some_and(|g| g.near_m > 0.0);
        if !(top_seen || whole || feeds) {
            self.counters.still_top_unseen += 1;
            return false;
        }
        true
    }

    /// Still clusters that may hold the person tracks at `people` (their hold points)
    /// that no moving object lies near: person-sized 8-connected clusters of the frame's
    /// occupied cells, as high as a bent worker or a standing one, within `hold.gate_m`
    /// of one of them. Only cells near those tracks are clustered, so the cost follows
    /// the tracks, not the scan.
    fn hold_clusters(&mut self, people: &[[f64; 2]], objects: &[Observation], lidar: [f64; 3]) -> Vec<Observation> {
        let sensor = [lidar[0], lidar[1]];
        let h = &self.config.hold;
        let gate_m = self.config.tracker.gate_m;
        let lost: Vec<[f64; 2]> =
            people.iter().filter(|p| !objects.iter().any(|o| (o.x - p[0]).hypot(o.y - p[1]) <= gate_m)).copied().collect();
        if lost.is_empty() {
            return Vec::new();
        }
        self.grid.occupied_cells(&mut self.hold_cells);
        // Wide enough that a cluster cut by the radius is already too large to pass.
        let res = self.config.grid.resolution_m;
        let radius = h.gate_m + 2.0 * h.max_extent_m + 2.0 * res;
        self.hold_cells.retain(|c| {
            let n = f64::from(c.points.max(1));
            let (x, y) = (c.sum_x / n, c.sum_y / n);
            // Squared distances: this runs for every occupied cell.
            lost.iter().any(|p| (p[0] - x).powi(2) + (p[1] - y).powi(2) <= radius * radius)
        });
        let shape = crate::config::ClusterConfig {
            max_extent_m: h.max_extent_m,
            min_points: h.min_points,
            split_by_tracks: false,
            ..Default::default()
        };
        cluster::cluster_within(&self.hold_cells, res, &shape, 1, &[], &mut self.hold_objects);
        let floor = self.config.grid.floor_z_m;
        let offset = self.config.cluster.surface_offset_m;
        // Near the robot the highest beam passes under a person's top: there the cluster
        // must reach up to that beam (less a cell's worth of slack) instead.
        let beam_tan = self.lidar_max_tan;
        let top_min = |o: &DynamicObject| {
            let beam_z = lidar[2] + (o.x - lidar[0]).hypot(o.y - lidar[1]) * beam_tan;
            (floor + h.top_min_m).min(beam_z - res)
        };
        self.hold_objects
            .iter()
            .filter(|o| o.top_z >= top_min(o) && o.top_z <= floor + h.top_max_m)
            .map(|o| {
                let [x, y] = body_centre(o, sensor, offset);
                Observation { x, y, half_width: o.half_width, label: None }
            })
            .filter(|o| lost.iter().any(|p| (p[0] - o.x).hypot(p[1] - o.y) <= h.gate_m))
            .collect()
    }

    /// Learns the highest and the lowest beam's elevation from a subsample of the scan.
    fn learn_beams(&mut self, map_from_lidar: &Isometry3<f64>, points: &[[f32; 3]]) {
        // As a matrix: three dot products a point (a quaternion's rotation costs twice that).
        let m = map_from_lidar.inverse().to_homogeneous();
        let (mut high, mut low) = (self.lidar_max_tan, self.lidar_min_tan);
        for p in points.iter().step_by(LEARN_STRIDE) {
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let row = |r: usize| m[(r, 0)] * x + m[(r, 1)] * y + m[(r, 2)] * z + m[(r, 3)];
            let q = nalgebra::Point3::new(row(0), row(1), row(2));
            let horizontal = (q.x * q.x + q.y * q.y).sqrt();
            // Skip points at the sensor (no direction) and non-finite ones (NaN fails `>`).
            if horizontal > 0.05 {
                if q.z > high * horizontal {
                    high = q.z / horizontal;
                }
                if q.z < low * horizontal {
                    low = q.z / horizontal;
                }
            }
        }
        (self.lidar_max_tan, self.lidar_min_tan) = (high, low);
    }

    /// The solid angle one point of this scan stands for: the band between the lowest
    /// and the highest beam, all round, shared by the scan's points (0 until learned).
    /// Beams that return nothing (sky) and drivers that drop points make it larger.
    fn point_solid_angle(&self, points: usize) -> f64 {
        let sin = |t: f64| t / (1.0 + t * t).sqrt();
        let band = 2.0 * std::f64::consts::PI * (sin(self.lidar_max_tan) - sin(self.lidar_min_tan));
        if points == 0 || !band.is_finite() || band <= 0.0 { 0.0 } else { band / points as f64 }
    }

    /// Runs one frame.
    pub fn process(&mut self, frame: &Frame<'_>) -> Result<FrameOutput, FrameError> {
        if let Some(previous_ns) = self.last_stamp_ns
            && frame.stamp_ns <= previous_ns
        {
            self.counters.frames_rejected_stamp += 1;
            return Err(FrameError::StampNotIncreasing { previous_ns, stamp_ns: frame.stamp_ns });
        }
        let pose = frame.map_from_lidar;
        let pose_finite = pose.translation.vector.iter().chain(pose.rotation.coords.iter()).all(|v| v.is_finite());
        if !pose_finite {
            self.counters.frames_rejected_pose += 1;
            return Err(FrameError::NonFinitePose);
        }
        // A scan with no usable point is rejected before it can touch the grid.
        let lidar = [pose.translation.vector.x, pose.translation.vector.y, pose.translation.vector.z];
        let window = self.grid.origin_after_follow(lidar);
        let usable = |p: &&[f32; 3]| {
            let g = &self.config.grid;
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            z >= g.floor_z_m + g.min_height_m && z <= g.floor_z_m + g.max_height_m && self.grid.cell_in(window, x, y).is_some()
        };
        if !frame.points_in_map.iter().any(|p| usable(&p)) {
            self.counters.frames_rejected_empty += 1;
            let total = frame.points_in_map.len() as u64;
            let non_finite = frame.points_in_map.iter().filter(|p| !p.iter().all(|v| v.is_finite())).count() as u64;
            let g = &self.config.grid;
            let out_of_band = frame
                .points_in_map
                .iter()
                .filter(|p| p.iter().all(|v| v.is_finite()))
                .filter(|p| {
                    let z = f64::from(p[2]);
                    z < g.floor_z_m + g.min_height_m || z > g.floor_z_m + g.max_height_m
                })
                .count() as u64;
            return Err(FrameError::EmptyScan { total, non_finite, out_of_band, out_of_grid: total - non_finite - out_of_band });
        }
        // A pose jump (relocalisation, loop closure) moves the map under the grid's memory.
        let (jump, speed) = (self.config.grid.reset_on_jump_m, self.config.grid.max_robot_speed_mps);
        if let (Some(prev), Some(prev_ns)) = (self.last_lidar, self.last_stamp_ns)
            && jump > 0.0
        {
            let walked = speed * (frame.stamp_ns - prev_ns) as f64 / 1e9;
            if (lidar[0] - prev[0]).hypot(lidar[1] - prev[1]) > walked + jump {
                self.grid.reset();
                self.counters.pose_jumps += 1;
            }
        }
        self.last_lidar = Some(lidar);
        let since_s = self.last_stamp_ns.map_or(0.0, |previous| (frame.stamp_ns - previous) as f64 / 1e9);
        self.last_stamp_ns = Some(frame.stamp_ns);

        let fusion_shapes = (self.config.still.enabled || self.config.hold.enabled) && self.config.mode == Mode::Fusion;
        let seen_through = self.config.grid.arrival_gamma > 0.0 && self.config.grid.arrival_seen_through_reward < 1.0;
        if fusion_shapes || seen_through {
            self.learn_beams(pose, frame.points_in_map);
            self.grid.set_point_solid_angle(self.point_solid_angle(frame.points_in_map.len()));
        }
        let body = self.config.own_body.enabled.then(|| OwnBody::new(&self.config.own_body, pose));
        // The scan's points in the band, off the body: one pass for the grid, the range
        // profile and the safety monitor.
        self.band.fill(frame.points_in_map, self.grid.band(), body.as_ref());
        let points = self.grid.update_band(&self.band, lidar, &mut self.dynamic);
        let c = &mut self.counters;
        c.frames_processed += 1;
        c.points_used += points.used;
        c.points_own_body += points.own_body;
        c.points_non_finite += points.non_finite;
        c.points_out_of_band += points.out_of_band;
        c.points_out_of_grid += points.out_of_grid;

        // The tracks before this frame: they split components and hide what is behind them.
        let boxes = match (self.config.mode, frame.boxes) {
            (Mode::Fusion, Some(b)) => b,
            _ => &[],
        };
        let split = self.config.cluster.split_by_tracks;
        let hold = self.config.hold.enabled && self.config.mode == Mode::Fusion;
        let tracks_before = if split || hold || !boxes.is_empty() { self.tracker.reports() } else { Vec::new() };
        // Where the tracks will be: a component two of them lie on is split between them.
        let seeds: Vec<[f64; 2]> =
            if split { tracks_before.iter().map(|t| [t.x + t.vx * since_s, t.y + t.vy * since_s]).collect() } else { Vec::new() };
        let gates =
            cluster::cluster_within(&self.dynamic, self.config.grid.resolution_m, &self.config.cluster, 1, &seeds, &mut self.objects);
        let c = &mut self.counters;
        c.objects += self.objects.len() as u64;
        c.objects_too_large += u64::from(gates.too_large);
        c.objects_too_few_points += u64::from(gates.too_few_points);

        let offset = self.config.cluster.surface_offset_m;
        let mut observations: Vec<Observation> = self
            .objects
            .iter()
            .map(|o| {
                let [x, y] = body_centre(o, [lidar[0], lidar[1]], offset);
                Observation { x, y, half_width: o.half_width, label: None }
            })
            .collect();

        // Fusion: objects <-> boxes by azimuth; leftover boxes go to the tracker.
        let map_from_camera = pose * self.lidar_from_camera;
        let camera_height_m = map_from_camera.translation.vector.z - self.config.grid.floor_z_m;
        let fusion = &self.config.fusion;
        let mut azimuth_boxes: Vec<AzimuthBox> = Vec::with_capacity(boxes.len());
        for b in boxes {
            match self.panorama.box_azimuth(b) {
                Ok(a)
                    if a.score >= fusion.min_box_score
                        && fusion.drop_above_horizon
                        && a.elevations.is_some_and(|([_, bottom], cut)| !cut && bottom > fusion.horizon_margin_rad) =>
                {
                    c.boxes_above_horizon += 1;
                }
                Ok(mut a) if a.score >= fusion.min_box_score => {
                    if fusion.range_gate {
                        a.range = a.range_gate(camera_height_m, fusion);
                        c.boxes_range_gated += u64::from(a.range.is_some());
                    }
                    azimuth_boxes.push(a);
                }
                Ok(_) => c.boxes_low_score += 1,
                Err(_) => c.boxes_invalid += 1,
            }
        }
        c.boxes_used += azimuth_boxes.len() as u64;
        let camera_from_map = map_from_camera.inverse();
        let track_z_m = self.config.grid.floor_z_m + 0.5 * (self.config.grid.min_height_m + self.config.grid.max_height_m);
        let mut labelled_objects = 0;
        let mut leftover: Vec<AzimuthBox> = Vec::new();
        if !azimuth_boxes.is_empty() {
            // Person tracks (a stopped worker held by the camera has no object) hide what
            // lies behind them. Other tracks may be ghosts of the grid and hide nothing.
            let people: Vec<[f64; 2]> = tracks_before.iter().filter(|t| t.label == Label::Person).map(|t| [t.x, t.y]).collect();
            let occluders: Vec<camera::Sighting> = people
                .iter()
                .map(|p| {
                    let (azimuth_rad, range_m) = camera::camera_azimuth(&camera_from_map, p[0], p[1], track_z_m);
                    camera::Sighting { azimuth_rad, range_m }
                })
                .collect();
            let pairs = match_objects(&self.config.fusion, &self.objects, &camera_from_map, track_z_m, &azimuth_boxes, &occluders);
            let mut box_used = vec![false; azimuth_boxes.len()];
            let mut box_of = vec![None; self.objects.len()];
            for (k, b) in pairs {
                let cue = azimuth_boxes[b];
                observations[k].label = Some((cue.label, cue.score));
                box_used[b] = true;
                box_of[k] = Some(b);
                labelled_objects += 1;
            }
            // Objects that hold more than one person box: people the cells merged.
            if self.config.fusion.split_by_boxes {
                let behind: Vec<[f64; 2]> = tracks_before
                    .iter()
                    .filter(|t| t.label == Label::Person)
                    .map(|t| [t.x + t.vx * since_s, t.y + t.vy * since_s])
                    .collect();
                let split =
                    self.split_by_boxes(&camera_from_map, track_z_m, &azimuth_boxes, &behind, &box_of, &mut box_used, &mut observations);
                self.counters.objects_split_by_boxes += split;
            }
            leftover = azimuth_boxes.iter().zip(&box_used).filter(|(_, used)| !**used).map(|(b, _)| *b).collect();
            // Boxes no moving object took: a worker standing still, found by his shape.
            if self.config.still.enabled && !leftover.is_empty() {
                let cues = StillCues {
                    camera_from_map: &camera_from_map,
                    track_z_m,
                    boxes: &leftover,
                    occluders: &occluders,
                    people: &people,
                    moving: &observations,
                };
                let (still, used) = self.still_workers(pose, &cues);
                self.counters.still_objects += still.len() as u64;
                observations.extend(still);
                leftover = leftover.iter().zip(&used).filter(|(_, used)| !**used).map(|(b, _)| *b).collect();
            }
        }
        // Person tracks no moving object lies near: held by the still body under them.
        let mut held = Vec::new();
        if hold {
            let people = self.tracker.hold_points(frame.stamp_ns, self.config.hold.max_ms);
            held = self.hold_clusters(&people, &observations, lidar);
            if !held.is_empty() && !leftover.is_empty() {
                // A box on a still cluster labels it (and is not used again).
                let objects: Vec<DynamicObject> = held
                    .iter()
                    .map(|o| DynamicObject { x: o.x, y: o.y, half_width: o.half_width, points: 0, cells: 0, top_z: 0.0 })
                    .collect();
                let pairs = match_objects(&self.config.fusion, &objects, &camera_from_map, track_z_m, &leftover, &[]);
                let mut used = vec![false; leftover.len()];
                for (k, b) in pairs {
                    held[k].label = Some((leftover[b].label, leftover[b].score));
                    used[b] = true;
                }
                leftover = leftover.iter().zip(&used).filter(|(_, used)| !**used).map(|(b, _)| *b).collect();
            }
            // Clusters no box confirms must be bodies off the wall's line.
            if self.config.hold.clear_of_structure && held.iter().any(|o| o.label.is_none()) {
                self.make_profile(pose);
                self.make_segments();
                let before = held.len();
                held = self.clear_of_structure(held, lidar);
                self.counters.hold_on_structure += (before - held.len()) as u64;
            }
        }
        // Objects that would start a track on nothing but the grid must be bodies.
        if self.config.cluster.births_clear_of_structure {
            let gate = self.config.tracker.gate_m;
            let near_track =
                |o: &Observation| tracks_before.iter().any(|t| (t.x + t.vx * since_s - o.x).hypot(t.y + t.vy * since_s - o.y) <= gate);
            // A person box left on its bearing (that its range gate admits) says someone is
            // there: a worker at a pile, whose cells and surface the pile's run into.
            let margin = self.config.fusion.gate_margin_rad;
            let on_a_box = |o: &Observation| {
                let (azimuth, range) = camera::camera_azimuth(&camera_from_map, o.x, o.y, track_z_m);
                leftover.iter().any(|b| {
                    b.label == Label::Person
                        && crate::geometry::azimuth_distance(b.center_rad, azimuth) <= b.half_width_rad + margin
                        && b.range.is_none_or(|g| g.admits(range))
                })
            };
            let newborn: Vec<usize> = (0..observations.len())
                .filter(|&k| observations[k].label.is_none() && !near_track(&observations[k]) && !on_a_box(&observations[k]))
                .collect();
            if !newborn.is_empty() {
                self.make_profile(pose);
                self.make_segments();
                let bodies = self.clear_bodies(lidar);
                let on_structure: Vec<usize> = newborn.into_iter().filter(|&k| !self.on_a_body(&observations[k], &bodies)).collect();
                self.counters.births_on_structure += on_structure.len() as u64;
                let mut k = 0;
                observations.retain(|_| {
                    k += 1;
                    !on_structure.contains(&(k - 1))
                });
            }
        }
        let cues = CameraCues {
            camera_from_map: &camera_from_map,
            track_z_m,
            boxes: &leftover,
            gate_margin_rad: self.config.fusion.gate_margin_rad,
            max_range_m: self.config.fusion.max_range_m,
            occlusion_margin_m: self.config.fusion.occlusion_margin_m,
        };
        // In fusion mode always: the tracks hidden behind a body are found from the camera.
        let camera = (self.config.mode == Mode::Fusion).then_some(&cues);
        // The scan's own shadows (`tracker.occlusion_by_scan`): the range profile, made
        // only if the tracker asks (a person track nothing fed this frame).
        let made = std::cell::RefCell::new(ProfileMade { profile: &mut self.profile, frame: &mut self.profile_frame });
        let (frame_no, band, depth_m) = (self.counters.frames_processed, &self.band, self.config.still.segment_depth_m);
        let (gap_m, extent_m) = (self.config.tracker.occlusion_gap_m, self.config.tracker.occlusion_max_extent_m);
        let scan_hides = |at: [f64; 2], half_width_m: f64| {
            let mut made = made.borrow_mut();
            made.ensure(frame_no, band, lidar, depth_m);
            made.profile.hides([lidar[0], lidar[1]], at, half_width_m, gap_m, extent_m)
        };
        let offset_m = self.config.cluster.surface_offset_m;
        let scan_through = |at: [f64; 2], half_width_m: f64| {
            let mut made = made.borrow_mut();
            made.ensure(frame_no, band, lidar, depth_m);
            let r = made.profile.seen_through([lidar[0], lidar[1]], at, half_width_m, gap_m)?;
            let (dx, dy) = (at[0] - lidar[0], at[1] - lidar[1]);
            let k = (r + offset_m) / dx.hypot(dy);
            Some([lidar[0] + k * dx, lidar[1] + k * dy])
        };
        let support = Support {
            clusters: &held,
            gate_m: self.config.hold.gate_m,
            max_ms: self.config.hold.max_ms,
            velocity_fade_s: self.config.hold.velocity_fade_s,
            scan: Some(ScanShadow(&scan_hides)),
            through: Some(ScanThrough(&scan_through)),
        };
        let steps = self.tracker.step_supported(frame.stamp_ns, &observations, &support, camera);
        self.counters.tracks_held_by_lidar += u64::from(steps.held_by_lidar);
        self.counters.tracks_held_by_occlusion += u64::from(steps.held_by_occlusion);
        self.counters.tracks_held_on_scan += u64::from(steps.held_on_scan);
        self.counters.births_beside_tracks += u64::from(steps.births_beside_tracks);

        let tracks = self.tracker.reports();
        let camera = self.safety.camera_person(frame.stamp_ns, pose, &camera_from_map, &self.band, &azimuth_boxes);
        let safety = self.safety.update(frame.stamp_ns, pose, &tracks, &self.objects, camera);
        Ok(FrameOutput { stamp_ns: frame.stamp_ns, objects: self.objects.clone(), labelled_objects, tracks, safety })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Panorama;
    use crate::config::StillConfig;
    use nalgebra::{Isometry3, Point3, Vector3};

    #[test]
    fn one_points_solid_angle_is_learned_from_the_scan() {
        // The paper's 16 beams over +-15 degrees, 100 samples a turn, walls 5 m away.
        let mut p = Pipeline::new(PipelineConfig::default()).unwrap();
        let pose = Isometry3::translation(1.0, 2.0, 0.5);
        assert_eq!(p.point_solid_angle(1600), 0.0, "not known before a scan");
        let mut points = Vec::new();
        for b in 0..16 {
            let el = (-15.0 + 2.0 * f64::from(b)).to_radians();
            for a in 0..100 {
                let az = f64::from(a) * std::f64::consts::TAU / 100.0;
                let q = pose * Point3::new(5.0 * el.cos() * az.cos(), 5.0 * el.cos() * az.sin(), 5.0 * el.sin());
                points.push([q.x as f32, q.y as f32, q.z as f32]);
            }
        }
        p.learn_beams(&pose, &points);
        let expected = std::f64::consts::TAU * 2.0 * 15f64.to_radians().sin() / 1600.0;
        let got = p.point_solid_angle(points.len());
        assert!((got / expected - 1.0).abs() < 0.01, "{got} vs {expected}");
        // About (3.6 degrees) x (2 degrees), the samples' spacing (16 beams share the 15
        // spacings between the lowest and the highest: 6 % less).
        assert!((got / (3.6f64.to_radians() * 2f64.to_radians()) - 1.0).abs() < 0.1);
    }

    /// A person standing at `(px, py)` (a 0.2 m column of points up to 1.7 m) and a wall
    /// along y = `wall_y` from x = 0 to 8 (points up to 2.2 m, the band's top), seen from
    /// a LiDAR at the origin 0.5 m up.
    fn scene(px: f64, py: f64, wall_y: f64) -> Vec<[f32; 3]> {
        let mut points = Vec::new();
        for k in 0..12 {
            let a = f64::from(k) * std::f64::consts::TAU / 12.0;
            for h in 0..8 {
                let z = 0.2 + 0.2 * f64::from(h);
                points.push([(px + 0.15 * a.cos()) as f32, (py + 0.15 * a.sin()) as f32, z as f32]);
            }
        }
        for i in 0..80 {
            for h in 0..11 {
                points.push([(0.1 * f64::from(i)) as f32, wall_y as f32, (0.2 + 0.2 * f64::from(h)) as f32]);
            }
        }
        points
    }

    /// A person box centred on the camera's bearing to `(x, y)`.
    fn box_on(config: &PipelineConfig, map_from_lidar: &Isometry3<f64>, x: f64, y: f64) -> BoundingBox {
        let camera_from_map = (map_from_lidar * config.camera.lidar_from_camera.isometry()).inverse();
        let c = camera_from_map * Point3::new(x, y, 1.0);
        let u = Panorama::from_config(&config.camera).column(c.y.atan2(c.x));
        BoundingBox { u_min: u - 15.0, u_max: u + 15.0, label: Label::Person, score: 0.9, rows: None }
    }

    fn run(still: bool) -> (Vec<TrackReport>, Counters) {
        let mut config = PipelineConfig {
            grid: crate::config::GridConfig { origin_x_m: -5.0, origin_y_m: -5.0, ..Default::default() },
            ..Default::default()
        };
        config.still = StillConfig { enabled: still, ..StillConfig::default() };
        let mut pipeline = Pipeline::new(config.clone()).expect("valid");
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
        let points = scene(2.5, 1.0, -1.5);
        // The person's box, and a false one on the wall (a poster).
        let boxes = [box_on(&config, &pose, 2.5, 1.0), box_on(&config, &pose, 3.0, -1.5)];
        let mut out = Vec::new();
        for k in 0..20 {
            let frame = Frame { stamp_ns: 1 + k * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            out = pipeline.process(&frame).expect("frame").tracks;
        }
        (out, *pipeline.counters())
    }

    #[test]
    fn a_worker_standing_still_from_the_first_frame_is_found_by_shape_and_box_and_the_wall_is_not() {
        let (tracks, counters) = run(true);
        assert!(counters.still_objects >= 19, "{counters:?}");
        let persons: Vec<_> = tracks.iter().filter(|t| t.label == Label::Person).collect();
        assert_eq!(persons.len(), 1, "{tracks:?}");
        assert!((persons[0].x - 2.5).abs() < 0.15 && (persons[0].y - 1.0).abs() < 0.15, "{:?}", persons[0]);
        // Without it, nothing ever moved: no object, no track.
        let (tracks, counters) = run(false);
        assert!(tracks.is_empty() && counters.still_objects == 0, "{tracks:?}");
    }

    #[test]
    fn a_person_box_wholly_above_the_cameras_horizon_is_a_picture_and_finds_no_one() {
        // The still worker of `run`, his box now with the rows of a picture hung above
        // him (from 1.2 to 2.0 m at his range): its bottom lies above the camera's horizon.
        let run_picture = |drop_above_horizon: bool| {
            let (config, mut pipeline, pose) = test_pipeline([-5.0, -5.0], |c| c.fusion.drop_above_horizon = drop_above_horizon);
            let points = scene(2.5, 1.0, -1.5);
            let camera = (pose * config.camera.lidar_from_camera.isometry()).translation.vector;
            let range = (2.5 - camera.x).hypot(1.0 - camera.y);
            let pano = Panorama::from_config(&config.camera);
            let rows = [pano.row((2.0 - camera.z).atan2(range)), pano.row((1.2 - camera.z).atan2(range))];
            let boxes = [BoundingBox { rows: Some(rows), ..box_on(&config, &pose, 2.5, 1.0) }];
            let mut out = Vec::new();
            for k in 0..20 {
                let frame = Frame { stamp_ns: 1 + k * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
                out = pipeline.process(&frame).expect("frame").tracks;
            }
            (out.into_iter().filter(|t| t.label == Label::Person).count(), *pipeline.counters())
        };
        let (persons, counters) = run_picture(true);
        assert_eq!((persons, counters.boxes_above_horizon, counters.still_objects), (0, 20, 0), "{counters:?}");
        // Off, the box labels what lies on its bearing, as a box without rows does.
        let (persons, counters) = run_picture(false);
        assert_eq!((persons, counters.boxes_above_horizon), (1, 0), "{counters:?}");
    }

    /// A pipeline on the defaults with its grid's corner at `origin` and `tweak` applied,
    /// its configuration, and a LiDAR pose at the origin 0.5 m up.
    fn test_pipeline(origin: [f64; 2], tweak: impl FnOnce(&mut PipelineConfig)) -> (PipelineConfig, Pipeline, Isometry3<f64>) {
        let mut config = PipelineConfig {
            grid: crate::config::GridConfig { origin_x_m: origin[0], origin_y_m: origin[1], ..Default::default() },
            ..Default::default()
        };
        tweak(&mut config);
        let pipeline = Pipeline::new(config.clone()).expect("valid");
        (config, pipeline, Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros()))
    }

    /// The walls of [`near_scene`] (a side wall along y = -1.5 from x = 1 to 8, seen at a
    /// grazing angle, and a far wall at x = 8), 3 m high, and a worker (a 0.2 m disc,
    /// 1.7 m tall) at `worker` when there is one, seen by 16 beams every 2 degrees up to
    /// 15 from 0.5 m, 100 points a beam (every 3.6 degrees from `azimuth_offset_deg`).
    fn grazing_wall(worker: Option<[f64; 2]>, azimuth_offset_deg: f64) -> Vec<[f32; 3]> {
        let lidar_z = 0.5;
        let mut points = Vec::new();
        for b in 0..16 {
            let e = (-15.0 + 2.0 * f64::from(b)).to_radians();
            for a in 0..100 {
                let az = (f64::from(a) * 3.6 + azimuth_offset_deg).to_radians();
                let (dx, dy) = (az.cos(), az.sin());
                // The nearest surface along this ray: the worker, the side wall, the far wall.
                let mut hits: Vec<(f64, f64)> = Vec::new();
                if let Some([px, py]) = worker {
                    let r = 0.2;
                    let t = dx * px + dy * py;
                    let d2 = (px * px + py * py) - t * t;
                    if t > 0.0 && d2 < r * r {
                        hits.push((t - (r * r - d2).sqrt(), 1.7));
                    }
                }
                if dy < -1e-6 {
                    let t = -1.5 / dy;
                    if (1.0..=8.0).contains(&(t * dx)) {
                        hits.push((t, 3.0));
                    }
                }
                if dx > 1e-6 {
                    hits.push((8.0 / dx, 3.0));
                }
                if let Some(&(t, top)) = hits.iter().min_by(|a, b| a.0.total_cmp(&b.0)) {
                    let z = lidar_z + t * e.tan();
                    if (0.0..=top).contains(&z) {
                        points.push([(t * dx) as f32, (t * dy) as f32, z as f32]);
                    }
                }
            }
        }
        points
    }

    /// A worker walks along the grazing wall 0.25 m off it with his box, then is gone (no
    /// return, no box): frames of the 30 after in which a person track stays by the wall.
    fn track_left_by_the_wall(clear_of_structure: bool) -> usize {
        let (config, mut pipeline, pose) = test_pipeline([-2.0, -8.0], |c| {
            (c.grid.cells_x, c.grid.cells_y) = (44, 60);
            c.hold.clear_of_structure = clear_of_structure;
        });
        let mut held = 0;
        for k in 0..70 {
            let x = 7.0 - 0.08 * f64::from(k.min(40));
            let walking = k < 40;
            let points = grazing_wall(walking.then_some([x, -1.25]), 0.7);
            let boxes = if walking { vec![box_on(&config, &pose, x, -1.25)] } else { Vec::new() };
            let frame =
                Frame { stamp_ns: 1 + i64::from(k) * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            let tracks = pipeline.process(&frame).expect("frame").tracks;
            if !walking {
                held += usize::from(tracks.iter().any(|t| t.label == Label::Person && (t.y + 1.5).abs() < 0.8));
            }
        }
        held
    }

    #[test]
    fn a_track_whose_worker_is_gone_is_not_held_on_a_patch_of_wall() {
        // The track fades within its life instead of living on the wall's patches.
        let held = track_left_by_the_wall(true);
        assert!(held <= 12, "{held}");
        assert!(track_left_by_the_wall(false) >= 25, "the patches held it for the whole 3 s before");
    }

    /// A wall along y = -1.5 from x = 1 that the scan sees a little farther every frame
    /// (0.15 m: the robot walking past its corner), in front of a far wall at x = 9, with
    /// no worker and no box: the confirmed tracks after 4 s.
    fn revealed_wall(births_clear_of_structure: bool) -> (usize, u64) {
        let (_, mut pipeline, pose) = test_pipeline([-2.0, -8.0], |c| {
            (c.grid.cells_x, c.grid.cells_y) = (52, 60);
            c.cluster.births_clear_of_structure = births_clear_of_structure;
        });
        let mut confirmed = 0;
        for k in 0..40 {
            let end_x = 3.0 + 0.15 * f64::from(k);
            let mut points = Vec::new();
            for b in 0..16 {
                let e = (-15.0 + 2.0 * f64::from(b)).to_radians();
                for a in 0..100 {
                    let az = (f64::from(a) * 3.6 + 0.7).to_radians();
                    let (dx, dy) = (az.cos(), az.sin());
                    let side = (dy < -1e-6).then(|| -1.5 / dy).filter(|t| (1.0..=end_x).contains(&(t * dx)));
                    let far = (dx > 1e-6).then(|| 9.0 / dx);
                    if let Some(t) = side.or(far) {
                        let z = 0.5 + t * e.tan();
                        if (0.0..=3.0).contains(&z) {
                            points.push([(t * dx) as f32, (t * dy) as f32, z as f32]);
                        }
                    }
                }
            }
            let frame = Frame { stamp_ns: 1 + i64::from(k) * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&[]) };
            confirmed = confirmed.max(pipeline.process(&frame).expect("frame").tracks.len());
        }
        (confirmed, pipeline.counters().births_on_structure)
    }

    #[test]
    fn a_wall_coming_into_view_starts_no_track() {
        let (tracks, on_structure) = revealed_wall(true);
        assert_eq!(tracks, 0, "{on_structure} births on structure dropped");
        assert!(on_structure > 0);
        let (before, _) = revealed_wall(false);
        assert!(before >= 1, "the wall's new cells walked along it as a track before");
    }

    /// Two workers walking side by side toward the LiDAR at the origin, 0.45 m apart
    /// (rings of points 0.15 m across from 0.2 m to 1.7 m), each with his box: the grid's
    /// cells merge them into one object. The person tracks after 3 s.
    fn side_by_side(split: bool) -> (Vec<TrackReport>, Counters) {
        let (config, mut pipeline, pose) = test_pipeline([-2.0, -5.0], |c| c.fusion.split_by_boxes = split);
        let mut tracks = Vec::new();
        for k in 0..30 {
            let x = 6.5 - 0.08 * f64::from(k);
            let mut points = Vec::new();
            for y in [0.0, 0.45] {
                for j in 0..12 {
                    let a = f64::from(j) * std::f64::consts::TAU / 12.0;
                    for h in 0..8 {
                        points.push([(x + 0.15 * a.cos()) as f32, (y + 0.15 * a.sin()) as f32, (0.2 + 0.2 * f64::from(h)) as f32]);
                    }
                }
            }
            let boxes = [box_on(&config, &pose, x, 0.0), box_on(&config, &pose, x, 0.45)];
            let frame =
                Frame { stamp_ns: 1 + i64::from(k) * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            tracks = pipeline.process(&frame).expect("frame").tracks;
        }
        (tracks.into_iter().filter(|t| t.label == Label::Person).collect(), *pipeline.counters())
    }

    #[test]
    fn two_workers_the_cells_merge_are_two_tracks_when_two_boxes_lie_on_their_object() {
        let (persons, counters) = side_by_side(true);
        assert!(counters.objects_split_by_boxes >= 10, "{counters:?}");
        assert_eq!(persons.len(), 2, "{persons:?}");
        let mut ys: Vec<f64> = persons.iter().map(|t| t.y).collect();
        ys.sort_by(f64::total_cmp);
        assert!(ys[0].abs() < 0.2 && (ys[1] - 0.45).abs() < 0.2, "{persons:?}");
        // One object took one box: one track between them.
        let (persons, counters) = side_by_side(false);
        assert_eq!(counters.objects_split_by_boxes, 0);
        assert_eq!(persons.len(), 1, "{persons:?}");
    }

    /// One moving object 3 m out on the camera's bearing 0, wide as two bodies, that took
    /// the box on its bearing; a second person box 0.1 rad beside it (within the object's
    /// span) whose rows put its feet 5 m out; and the person tracks at `behind`. The
    /// observations after the split, and whether the second box was used.
    fn split_with_tracks_at(margin_m: f64, behind: &[[f64; 2]]) -> (Vec<Observation>, bool) {
        let (_, mut pipeline, _) = test_pipeline([-2.0, -5.0], |c| c.fusion.split_behind_margin_m = margin_m);
        pipeline.objects = vec![DynamicObject { x: 3.0, y: 0.0, half_width: 0.4, points: 20, cells: 4, top_z: 1.7 }];
        let gate = camera::RangeGate { near_m: 2.5, far_m: 7.5 };
        let boxes = [
            AzimuthBox::new(0.0, 0.06, Label::Person, 0.9),
            AzimuthBox { range: Some(gate), ..AzimuthBox::new(0.1, 0.04, Label::Person, 0.9) },
        ];
        let camera_from_map = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros()).inverse();
        let mut observations = vec![Observation { x: 3.1, y: 0.0, half_width: 0.4, label: Some((Label::Person, 0.9)) }];
        let mut used = [true, false];
        pipeline.split_by_boxes(&camera_from_map, 1.0, &boxes, behind, &[Some(0)], &mut used, &mut observations);
        (observations, used[1])
    }

    #[test]
    fn a_box_on_a_worker_standing_behind_the_object_does_not_split_it() {
        // The worker whose box it is: tracked 5 m out on its bearing, 2 m behind the object.
        let far = [5.0 * 0.1f64.cos(), 5.0 * 0.1f64.sin()];
        let (observations, used) = split_with_tracks_at(0.5, &[far]);
        assert_eq!(observations.len(), 1, "{observations:?}");
        assert!(!used, "the box is left to his track");
        // Off, or with no track behind: two bodies side by side, the second on the box's
        // bearing at the object's range (where the hidden worker's track would be pulled).
        for (margin, behind) in [(-1.0, vec![far]), (0.5, vec![])] {
            let (observations, used) = split_with_tracks_at(margin, &behind);
            assert_eq!(observations.len(), 2, "{observations:?}");
            assert!(used && (observations[1].x.hypot(observations[1].y) - 3.1).abs() < 0.2, "{observations:?}");
        }
        // A track on the bearing but within the object's reach (a worker in it) splits it.
        let (observations, _) = split_with_tracks_at(0.5, &[[3.3 * 0.1f64.cos(), 3.3 * 0.1f64.sin()]]);
        assert_eq!(observations.len(), 2, "{observations:?}");
    }

    /// A 16-beam, +-15 degree, 100-step LiDAR at the origin 0.5 m up: the nearest hit of
    /// each ray on a 3 m wall along y = 1.45 and a worker (0.22 m radius, 1.75 m tall)
    /// standing at `(x, 1.2)`, 3 cm off it.
    fn worker_at_his_wall(x: f64) -> Vec<[f32; 3]> {
        let mut points = Vec::new();
        for b in 0..16 {
            let el = (-15.0 + 2.0 * f64::from(b)).to_radians();
            for k in 0..100 {
                let a = f64::from(k) * std::f64::consts::TAU / 100.0 + 0.013;
                let d = [a.cos(), a.sin()];
                let mut best = if d[1] > 1e-9 { 1.45 / d[1] } else { f64::INFINITY };
                let (cx, cy) = (x, 1.2);
                let along = d[0] * cx + d[1] * cy;
                let disc = along * along - (cx * cx + cy * cy - 0.22 * 0.22);
                if disc >= 0.0 {
                    let t = along - disc.sqrt();
                    if t > 0.0 && 0.5 + t * el.tan() <= 1.75 {
                        best = best.min(t);
                    }
                }
                let z = 0.5 + best * el.tan();
                if best < 20.0 && (0.0..=3.0).contains(&z) {
                    points.push([(best * d[0]) as f32, (best * d[1]) as f32, z as f32]);
                }
            }
        }
        points
    }

    #[test]
    fn a_still_worker_three_cm_off_his_wall_is_found_on_the_scans_surfaces_and_not_by_cells() {
        // At `x` with a box of a standing person's rows (`whole`) or no rows.
        let run_at = |x: f64, whole: bool, segments: bool| {
            let (config, mut pipeline, pose) = test_pipeline([-8.0, -5.0], |c| c.still.segments = segments);
            let points = worker_at_his_wall(x);
            let boxes = [if whole { whole_box_on(&config, &pose, x, 1.2) } else { box_on(&config, &pose, x, 1.2) }];
            let mut tracks = Vec::new();
            for k in 0..20 {
                let frame = Frame { stamp_ns: 1 + k * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
                tracks = pipeline.process(&frame).expect("frame").tracks;
            }
            let persons: Vec<TrackReport> = tracks.into_iter().filter(|t| t.label == Label::Person).collect();
            (persons, *pipeline.counters())
        };
        // Far enough (6.5 m) that the LiDAR sees over his head.
        let run = |segments: bool| run_at(-6.4, false, segments);
        let (tracks, counters) = run(true);
        assert!(counters.still_segments >= 15, "{counters:?}");
        let persons: Vec<_> = tracks.iter().filter(|t| t.label == Label::Person).collect();
        assert_eq!(persons.len(), 1, "{tracks:?}");
        assert!((persons[0].x + 6.4).hypot(persons[0].y - 1.2) < 0.25, "{:?}", persons[0]);
        // His cells run into the wall's: the cell clusters alone never find him.
        let (tracks, counters) = run(false);
        assert!(tracks.is_empty() && counters.still_objects == 0, "{tracks:?} {counters:?}");
        // 2.3 m away the highest beam passes his chest (1.1 m): his surface reaches up to
        // it, and a box with a standing person's rows at his range starts his track; a
        // box without rows does not (he could be a column).
        let (tracks, _) = run_at(-2.0, true, true);
        assert!(tracks.len() == 1 && (tracks[0].x + 2.0).hypot(tracks[0].y - 1.2) < 0.25, "{tracks:?}");
        let (tracks, counters) = run_at(-2.0, false, true);
        assert!(tracks.is_empty() && counters.still_top_unseen >= 15, "{tracks:?} {counters:?}");
    }

    /// A body (a 0.15 m column of points from 0.2 m up to `top`) at `(x, y)` and the wall
    /// of [`scene`] along y = -1.5.
    fn body_and_wall(x: f64, y: f64, top: f64) -> Vec<[f32; 3]> {
        let mut points: Vec<[f32; 3]> = scene(x, y, -1.5).into_iter().filter(|p| p[1] < -1.0 || f64::from(p[2]) <= top).collect();
        points.retain(|p| p[1] < -1.0 || (f64::from(p[0]) - x).hypot(f64::from(p[1]) - y) < 0.2);
        points
    }

    /// A worker walks at 0.8 m/s from (5, 1) to (2.5, 1) with his box, then bends over
    /// there (1.1 m high) for `bent_frames` frames with no box (the detector misses him).
    /// Returns, per bent frame, whether a person track stands within 0.3 m of him.
    fn bent_worker_held(hold: bool, bent_frames: i64) -> Vec<bool> {
        let mut config = PipelineConfig {
            grid: crate::config::GridConfig { origin_x_m: -5.0, origin_y_m: -5.0, ..Default::default() },
            ..Default::default()
        };
        config.hold.enabled = hold;
        let mut pipeline = Pipeline::new(config.clone()).expect("valid");
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
        let mut stamp = 0;
        let walk = 32;
        let mut held = Vec::new();
        for k in 0..walk + bent_frames {
            stamp += 100_000_000;
            let x = 5.0 - 0.08 * (k.min(walk) as f64);
            let (points, boxes) = if k < walk {
                (body_and_wall(x, 1.0, 1.7), vec![box_on(&config, &pose, x, 1.0)])
            } else {
                (body_and_wall(x, 1.0, 1.1), Vec::new())
            };
            let frame = Frame { stamp_ns: stamp, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            let tracks = pipeline.process(&frame).expect("frame").tracks;
            if k >= walk {
                held.push(tracks.iter().any(|t| t.label == Label::Person && (t.x - x).hypot(t.y - 1.0) < 0.3));
            }
        }
        held
    }

    #[test]
    fn a_worker_bent_over_where_he_stopped_stays_tracked_by_the_body_the_lidar_sees() {
        // 3 s bent over, missed by the detector: held throughout.
        let held = bent_worker_held(true, 30);
        assert!(held.iter().all(|h| *h), "{held:?}");
        // Without the hold the track has no object (he stopped) and no box: it dies.
        let held = bent_worker_held(false, 30);
        assert!(!held[held.len() - 1], "{held:?}");
        // Fed by his body alone the track lasts `hold.max_ms` (10 s) after the last box,
        // then fades: a track left on a pallet stack does not live for ever.
        let held = bent_worker_held(true, 130);
        assert!(held[..95].iter().all(|h| *h) && !held[held.len() - 1], "{held:?}");
    }

    /// A 16-beam LiDAR's view (beams every 2 degrees up to 15): a person 1.7 m tall at 7 m,
    /// a pillar 0.3 m wide and 3 m tall at 4 m, which the top beam cuts at
    /// 1.57 m, a person's height, and a far wall at 8 m.
    fn cut_scene() -> Vec<[f32; 3]> {
        let lidar_z = 0.5;
        let mut points = Vec::new();
        let beams = (0..16).map(|b| (-15.0 + 2.0 * f64::from(b)).to_radians());
        for e in beams {
            let mut hit = |x: f64, y: f64, top: f64| {
                let z = lidar_z + x.hypot(y) * e.tan();
                if z >= 0.0 && z <= top {
                    points.push([x as f32, y as f32, z as f32]);
                }
            };
            for k in -2..=2 {
                hit(4.0, 1.0 + 0.06 * f64::from(k), 3.0);
                hit(7.0, -1.0 + 0.06 * f64::from(k), 1.7);
            }
            for k in -60..=60 {
                hit(8.0, 0.1 * f64::from(k), 3.0);
            }
        }
        points
    }

    /// The person tracks after 2 s of `cut_scene`; `overhead`: returns far above (a lamp
    /// at 40 degrees, above the height band) teach a higher top beam.
    fn run_cut(overhead: bool) -> Vec<TrackReport> {
        let mut config = PipelineConfig {
            grid: crate::config::GridConfig { origin_x_m: -2.0, origin_y_m: -8.0, cells_x: 40, cells_y: 60, ..Default::default() },
            ..Default::default()
        };
        config.still = StillConfig { enabled: true, ..StillConfig::default() };
        let mut pipeline = Pipeline::new(config.clone()).expect("valid");
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
        let mut points = cut_scene();
        if overhead {
            let z = (0.5 + 3.0 * 40f64.to_radians().tan()) as f32;
            points.extend((0..20).map(|k| [3.0, -0.5 + 0.05 * k as f32, z]));
        }
        // The person's box, and a false one on the pillar.
        let boxes = [box_on(&config, &pose, 7.0, -1.0), box_on(&config, &pose, 4.0, 1.0)];
        let mut out = Vec::new();
        for k in 0..20 {
            let frame = Frame { stamp_ns: 1 + k * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            out = pipeline.process(&frame).expect("frame").tracks;
        }
        out.into_iter().filter(|t| t.label == Label::Person).collect()
    }

    #[test]
    fn a_pillar_the_top_beam_cuts_at_a_persons_height_is_never_a_still_worker() {
        let persons = run_cut(false);
        assert_eq!(persons.len(), 1, "{persons:?}");
        assert!((persons[0].x - 7.0).abs() < 0.3 && (persons[0].y + 1.0).abs() < 0.3, "{persons:?}");
        // Were the top beam higher, the pillar's top would be a real one, at a person's
        // height, and its box would make a person of it: the beam's reach is the test.
        let persons = run_cut(true);
        assert!(persons.iter().any(|t| (t.x - 4.0).abs() < 0.3 && (t.y - 1.0).abs() < 0.3), "{persons:?}");
    }

    /// A person box on `(x, y)` with the rows of a standing person there (feet on the
    /// floor, head at `fusion.person_height_m`), seen from the camera of `map_from_lidar`.
    fn whole_box_on(config: &PipelineConfig, map_from_lidar: &Isometry3<f64>, x: f64, y: f64) -> BoundingBox {
        let camera = map_from_lidar * config.camera.lidar_from_camera.isometry();
        let c = camera.translation.vector;
        let range = (x - c.x).hypot(y - c.y);
        let pano = Panorama::from_config(&config.camera);
        let rows = [pano.row((config.fusion.person_height_m - c.z).atan2(range)), pano.row((-c.z).atan2(range))];
        BoundingBox { rows: Some(rows), ..box_on(config, map_from_lidar, x, y) }
    }

    /// 16 beams every 2 degrees up to 15, from 0.5 m: a person 1.7 m tall at 3 m (the top
    /// beam passes his head at 1.3 m: his top is never seen), a wall along y = -1.5 from
    /// x = 1 to 8, and a far wall at x = 8; 100 points a beam (every 3.6 degrees), so the
    /// side wall, seen at a grazing angle, breaks into person-sized patches.
    fn near_scene() -> Vec<[f32; 3]> {
        grazing_wall(Some([3.0, 0.6]), 0.0)
    }

    /// The person tracks after 2 s of `near_scene` with a box on the person and a false
    /// one on the side wall, both with a standing person's rows when `rows`.
    fn run_near(rows: bool, background_margin_m: f64) -> (Vec<TrackReport>, Counters) {
        let mut config = PipelineConfig {
            grid: crate::config::GridConfig { origin_x_m: -2.0, origin_y_m: -8.0, cells_x: 40, cells_y: 60, ..Default::default() },
            ..Default::default()
        };
        config.still = StillConfig { enabled: true, background_margin_m, ..StillConfig::default() };
        let mut pipeline = Pipeline::new(config.clone()).expect("valid");
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
        let points = near_scene();
        let boxes: Vec<BoundingBox> = [(3.0, 0.6), (5.0, -1.5)]
            .iter()
            .map(|&(x, y)| if rows { whole_box_on(&config, &pose, x, y) } else { box_on(&config, &pose, x, y) })
            .collect();
        let mut out = Vec::new();
        for k in 0..20 {
            let frame = Frame { stamp_ns: 1 + k * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            out = pipeline.process(&frame).expect("frame").tracks;
        }
        (out.into_iter().filter(|t| t.label == Label::Person).collect(), *pipeline.counters())
    }

    #[test]
    fn a_still_worker_near_the_robot_is_found_with_a_standing_persons_box_and_a_wall_patch_is_not() {
        let margin = StillConfig::default().background_margin_m;
        let (persons, counters) = run_near(true, margin);
        assert_eq!(persons.len(), 1, "{persons:?}");
        assert!((persons[0].x - 3.0).abs() < 0.3 && (persons[0].y - 0.6).abs() < 0.3, "{persons:?}");
        // The wall's patch under the false box had the rows too: it did not stand out.
        assert!(counters.still_not_clear >= 10, "{counters:?}");
        // Without that test the patch is a person.
        let (persons, _) = run_near(true, 0.0);
        assert!(persons.iter().any(|t| (t.x - 5.0).abs() < 0.5 && (t.y + 1.5).abs() < 0.5), "{persons:?}");
        // A box with no rows says nothing of range: the LiDAR never saw over his head, so
        // he could be a column.
        let (persons, counters) = run_near(false, margin);
        assert!(persons.is_empty(), "{persons:?}");
        assert!(counters.still_top_unseen >= 10, "{counters:?}");
    }

    /// A worker standing still at (3, 0.3) with his box, while another walks at 0.8 m/s
    /// from (4, -0.9) toward the LiDAR with his, always within `object_gate_m` (2 m
    /// here) of him: the frames of 18 in which the walker is a moving object and the
    /// still one is observed too.
    fn still_beside_a_walker(on_box: bool) -> usize {
        let (config, mut pipeline, pose) = test_pipeline([-5.0, -5.0], |c| {
            c.still.object_gate_m = 2.0;
            c.still.object_gate_on_box = on_box;
        });
        let mut both = 0;
        for k in 0..18 {
            let x = 4.0 - 0.08 * f64::from(k);
            let mut points = body_and_wall(3.0, 0.3, 1.7);
            points.extend(body_and_wall(x, -0.9, 1.7).into_iter().filter(|p| p[1] > -1.0));
            let boxes = [box_on(&config, &pose, x, -0.9), box_on(&config, &pose, 3.0, 0.3)];
            let frame =
                Frame { stamp_ns: 1 + i64::from(k) * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: Some(&boxes) };
            let before = pipeline.counters().still_objects;
            let out = pipeline.process(&frame).expect("frame");
            both += usize::from(!out.objects.is_empty() && pipeline.counters().still_objects > before);
        }
        both
    }

    #[test]
    fn a_still_worker_beside_a_walker_is_found_on_his_own_box() {
        assert!(still_beside_a_walker(true) >= 4);
        // Any moving object within still.object_gate_m hid him as the walker's own body.
        assert_eq!(still_beside_a_walker(false), 0);
    }

    #[test]
    fn still_settings_that_cannot_work_are_refused_by_name() {
        let with = |still: StillConfig| Pipeline::new(PipelineConfig { still, ..PipelineConfig::default() }).err().map(|e| e.field);
        let st = StillConfig::default();
        assert_eq!(with(st.clone()), None);
        assert_eq!(with(StillConfig { background_margin_m: f64::NAN, ..st.clone() }), Some("still.background_margin_m"));
        assert_eq!(with(StillConfig { background_margin_m: -0.1, ..st.clone() }), Some("still.background_margin_m"));
        assert_eq!(with(StillConfig { side_window_deg: 0.0, ..st.clone() }), Some("still.side_window_deg"));
        assert_eq!(with(StillConfig { object_gate_m: f64::INFINITY, ..st }), Some("still.object_gate_m"));
    }

    /// Pillars (0.2 m) at 3 m around the LiDAR inside a room of walls at 6 m, all shifted
    /// by `shift_x` (the map after a SLAM relocalisation).
    fn pillars(shift_x: f64) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for (px, py) in [(3.0, 0.0), (0.0, 3.0), (-3.0, 0.0), (0.0, -3.0), (2.5, 2.5)] {
            for k in 0..8 {
                let a = f64::from(k) * std::f64::consts::TAU / 8.0;
                for z in [0.5, 1.0, 1.5] {
                    pts.push([(shift_x + px + 0.1 * a.cos()) as f32, (py + 0.1 * a.sin()) as f32, z]);
                }
            }
        }
        for k in -48..=48 {
            let t = f64::from(k) * 0.125;
            for (x, y) in [(t, -6.0), (t, 6.0), (-6.0, t), (6.0, t)] {
                pts.push([(shift_x + x) as f32, y as f32, 1.0]);
            }
        }
        pts
    }

    fn objects_after_a_jump(reset_on_jump_m: f64) -> (u64, Counters) {
        let grid = crate::config::GridConfig {
            origin_x_m: -8.0,
            origin_y_m: -8.0,
            cells_x: 60,
            cells_y: 60,
            reset_on_jump_m,
            ..Default::default()
        };
        let config = PipelineConfig { mode: Mode::LidarOnly, grid, ..Default::default() };
        let mut pipeline = Pipeline::new(config).expect("valid");
        let mut stamp = 0;
        let mut step = |pipeline: &mut Pipeline, lidar_x: f64, points: &[[f32; 3]]| {
            stamp += 100_000_000;
            let pose = Isometry3::new(Vector3::new(lidar_x, 0.0, 0.5), Vector3::zeros());
            let frame = Frame { stamp_ns: stamp, map_from_lidar: &pose, points_in_map: points, boxes: None };
            pipeline.process(&frame).expect("frame").objects.len() as u64
        };
        let before = pillars(0.0);
        for _ in 0..30 {
            step(&mut pipeline, 0.0, &before);
        }
        // The SLAM relocalises: robot and scene jump 2 m along x in the map frame.
        let after = pillars(2.0);
        let mut objects = 0;
        for _ in 0..5 {
            objects += step(&mut pipeline, 2.0, &after);
        }
        (objects, *pipeline.counters())
    }

    #[test]
    fn a_pose_jump_clears_the_grid_so_static_structure_leaves_no_ghosts() {
        let (ghosts, counters) = objects_after_a_jump(0.0);
        assert!(ghosts >= 5, "without the reset, pillars moved into free cells are dynamic: {ghosts}");
        assert_eq!(counters.pose_jumps, 0);
        let (ghosts, counters) = objects_after_a_jump(1.5);
        assert_eq!(ghosts, 0);
        assert_eq!(counters.pose_jumps, 1);
        // The default catches it too (2 m in 0.1 s is no walk).
        let (ghosts, counters) = objects_after_a_jump(crate::config::GridConfig::default().reset_on_jump_m);
        assert_eq!((ghosts, counters.pose_jumps), (0, 1));
        // A walk at the robot's top speed is no jump (100 ms frames).
        let grid = crate::config::GridConfig { origin_x_m: -8.0, origin_y_m: -8.0, cells_x: 60, cells_y: 60, ..Default::default() };
        let mut pipeline = Pipeline::new(PipelineConfig { mode: Mode::LidarOnly, grid, ..Default::default() }).expect("valid");
        let points = pillars(0.0);
        for k in 0..20 {
            let pose = Isometry3::new(Vector3::new(-3.0 + 0.15 * k as f64, 0.0, 0.5), Vector3::zeros());
            let frame = Frame { stamp_ns: (k + 1) * 100_000_000, map_from_lidar: &pose, points_in_map: &points, boxes: None };
            pipeline.process(&frame).expect("frame");
        }
        assert_eq!((pipeline.counters().frames_processed, pipeline.counters().pose_jumps), (20, 0));
    }

    #[test]
    fn points_on_the_robots_own_body_never_reach_the_grid() {
        // A "leg" just ahead of the LiDAR swinging in and out of its cell every frame, and
        // a worker-like return 2 m away that stays put.
        let dropped = |enabled: bool| {
            let mut config = PipelineConfig { mode: Mode::LidarOnly, ..PipelineConfig::default() };
            config.own_body.enabled = enabled;
            let mut p = Pipeline::new(config).expect("valid");
            let pose = Isometry3::translation(5.0, 5.0, 0.45);
            for k in 0..40 {
                let swing = if k % 2 == 0 { 0.0 } else { 0.2 };
                let points = [[5.1 + swing, 5.1, 0.2], [5.1 + swing, 5.15, 0.3], [5.15 + swing, 5.1, 0.35], [7.0, 5.0, 0.8]];
                let frame = Frame { stamp_ns: 1 + k, map_from_lidar: &pose, points_in_map: &points, boxes: None };
                p.process(&frame).expect("a frame");
            }
            p.counters().points_own_body
        };
        assert_eq!(dropped(true), 40 * 3);
        assert_eq!(dropped(false), 0);
    }
}
