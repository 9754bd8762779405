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
use crate::grid::{DynamicCell, OccupancyGrid};
use crate::tracking::{CameraCues, Observation, TrackReport, Tracker};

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
    /// Boxes used for matching.
    pub boxes_used: u64,
    /// Malformed boxes (non-finite, inverted, wider than the panorama).
    pub boxes_invalid: u64,
    /// Boxes below `fusion.min_box_score`.
    pub boxes_low_score: u64,
    /// Dynamic objects found.
    pub objects: u64,
    /// Components larger than a person, dropped.
    pub objects_too_large: u64,
    /// Components with too few points, dropped.
    pub objects_too_few_points: u64,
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
}

impl Pipeline {
    /// Builds a pipeline; the configuration is validated first.
    pub fn new(config: PipelineConfig) -> Result<Self, crate::config::ConfigError> {
        config.validate()?;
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
        })
    }

    /// Everything skipped so far, by reason.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The occupancy grid, for inspection.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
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
        let usable = |p: &&[f32; 3]| {
            let g = &self.config.grid;
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            z >= g.floor_z_m + g.min_height_m && z <= g.floor_z_m + g.max_height_m && self.grid.cell_of(x, y).is_some()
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
        self.last_stamp_ns = Some(frame.stamp_ns);

        let origin = pose.translation.vector;
        let points = self.grid.update(frame.points_in_map, [origin.x, origin.y, origin.z], &mut self.dynamic);
        let c = &mut self.counters;
        c.frames_processed += 1;
        c.points_used += points.used;
        c.points_non_finite += points.non_finite;
        c.points_out_of_band += points.out_of_band;
        c.points_out_of_grid += points.out_of_grid;

        let gates = cluster::cluster(&self.dynamic, self.config.grid.resolution_m, &self.config.cluster, &mut self.objects);
        c.objects += self.objects.len() as u64;
        c.objects_too_large += u64::from(gates.too_large);
        c.objects_too_few_points += u64::from(gates.too_few_points);

        let mut observations: Vec<Observation> =
            self.objects.iter().map(|o| Observation { x: o.x, y: o.y, half_width: o.half_width, label: None }).collect();

        // Fusion: objects <-> boxes by azimuth; leftover boxes go to the tracker.
        let boxes = match (self.config.mode, frame.boxes) {
            (Mode::Fusion, Some(b)) => b,
            _ => &[],
        };
        let mut azimuth_boxes: Vec<AzimuthBox> = Vec::with_capacity(boxes.len());
        for b in boxes {
            match self.panorama.box_azimuth(b) {
                Ok(a) if a.score >= self.config.fusion.min_box_score => azimuth_boxes.push(a),
                Ok(_) => c.boxes_low_score += 1,
                Err(_) => c.boxes_invalid += 1,
            }
        }
        c.boxes_used += azimuth_boxes.len() as u64;
        let camera_from_map = (pose * self.lidar_from_camera).inverse();
        let track_z_m = self.config.grid.floor_z_m + 0.5 * (self.config.grid.min_height_m + self.config.grid.max_height_m);
        let mut labelled_objects = 0;
        let mut leftover: Vec<AzimuthBox> = Vec::new();
        if !azimuth_boxes.is_empty() {
            let mut candidates = Vec::new();
            let mut sightings = Vec::new();
            for (k, o) in self.objects.iter().enumerate() {
                let (azimuth_rad, range_m) = camera::camera_azimuth(&camera_from_map, o.x, o.y, track_z_m);
                if range_m <= self.config.fusion.max_range_m {
                    candidates.push(k);
                    sightings.push(camera::Sighting { azimuth_rad, range_m });
                }
            }
            // Person tracks (a stopped worker held by the camera has no object) hide what
            // lies behind them. Other tracks may be ghosts of the grid and hide nothing.
            let occluders: Vec<camera::Sighting> = self
                .tracker
                .reports()
                .iter()
                .filter(|t| t.label == Label::Person)
                .map(|t| {
                    let (azimuth_rad, range_m) = camera::camera_azimuth(&camera_from_map, t.x, t.y, track_z_m);
                    camera::Sighting { azimuth_rad, range_m }
                })
                .collect();
            let f = &self.config.fusion;
            let pairs = camera::match_front_most(&sightings, &occluders, &azimuth_boxes, f.gate_margin_rad, f.occlusion_margin_m);
            let mut box_used = vec![false; azimuth_boxes.len()];
            for (k, b) in pairs {
                let cue = azimuth_boxes[b];
                observations[candidates[k]].label = Some((cue.label, cue.score));
                box_used[b] = true;
                labelled_objects += 1;
            }
            leftover = azimuth_boxes.iter().zip(&box_used).filter(|(_, used)| !**used).map(|(b, _)| *b).collect();
        }
        let cues = CameraCues {
            camera_from_map: &camera_from_map,
            track_z_m,
            boxes: &leftover,
            gate_margin_rad: self.config.fusion.gate_margin_rad,
            max_range_m: self.config.fusion.max_range_m,
            occlusion_margin_m: self.config.fusion.occlusion_margin_m,
        };
        let camera = (!leftover.is_empty()).then_some(&cues);
        self.tracker.step(frame.stamp_ns, &observations, camera);

        Ok(FrameOutput { stamp_ns: frame.stamp_ns, objects: self.objects.clone(), labelled_objects, tracks: self.tracker.reports() })
    }
}
