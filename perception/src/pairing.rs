//! Scans paired with the pose at their stamp and the nearest detections (DESIGN.md
//! §1.5). A plain struct fed stamped messages in arrival order; it holds a scan until
//! the pose after it and the detections within the tolerance after it have been seen,
//! or until the newest stamp on any topic is `max_wait` past it (live), or the input
//! ends (`flush`). Nothing here reads a clock.

use std::collections::VecDeque;

use std::time::Duration;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;
use sitetrack_proto::Pose;

use crate::camera::BoundingBox;

/// Tolerances of the pairing and where the LiDAR sits in the pose's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PairingConfig {
    /// Detections are paired with the scan nearest in time within this.
    pub detection_tolerance: Duration,
    /// Poses further apart than this are not interpolated between.
    pub max_pose_gap: Duration,
    /// A scan just outside the poses' time range takes the nearest pose within this.
    pub pose_tolerance: Duration,
    /// Live: a scan waits at most this long (by the newest stamp on any input) for the
    /// pose and detections after it.
    pub max_wait: Duration,
    /// Pose of the LiDAR in the pose's child frame.
    pub pose_from_lidar: Isometry3<f64>,
}

impl Default for PairingConfig {
    fn default() -> Self {
        Self {
            detection_tolerance: Duration::from_millis(50),
            max_pose_gap: Duration::from_millis(500),
            pose_tolerance: Duration::from_millis(50),
            max_wait: Duration::from_millis(500),
            pose_from_lidar: Isometry3::identity(),
        }
    }
}

/// A scan ready for the pipeline, owning its data.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    /// Scan stamp, ns since the UNIX epoch.
    pub stamp_ns: i64,
    /// LiDAR pose in the map frame at the scan stamp.
    pub map_from_lidar: Isometry3<f64>,
    /// Points registered in the map frame, metres.
    pub points: Vec<[f32; 3]>,
    /// `None` when no detection array was within the tolerance.
    pub boxes: Option<Vec<BoundingBox>>,
}

impl Paired {
    /// The pipeline's view of this scan.
    pub fn frame(&self) -> crate::pipeline::Frame<'_> {
        crate::pipeline::Frame {
            stamp_ns: self.stamp_ns,
            map_from_lidar: &self.map_from_lidar,
            points_in_map: &self.points,
            boxes: self.boxes.as_deref(),
        }
    }
}

/// What the pairing did, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PairingCounters {
    /// Scans pushed.
    pub scans: u64,
    /// Scans paired and returned.
    pub paired: u64,
    /// Paired scans that had a detection array within the tolerance.
    pub with_detections: u64,
    /// Scans outside the poses' time range (beyond `pose_tolerance_ms`).
    pub dropped_no_pose: u64,
    /// Scans between two poses further apart than `max_pose_gap_ms`.
    pub dropped_pose_gap: u64,
    /// Scans stamped at or before an earlier scan.
    pub dropped_out_of_order: u64,
    /// Poses pushed.
    pub poses: u64,
    /// Poses with a non-finite value or a zero quaternion.
    pub poses_invalid: u64,
    /// Poses stamped at or before an earlier pose.
    pub poses_out_of_order: u64,
    /// Detection arrays pushed.
    pub detections: u64,
    /// Detection arrays stamped at or before an earlier one.
    pub detections_out_of_order: u64,
}

impl PairingCounters {
    /// Scans dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.dropped_no_pose + self.dropped_pose_gap + self.dropped_out_of_order
    }
}

/// Scans queued at most; past this the oldest is paired with what has been seen.
const MAX_QUEUED_SCANS: usize = 64;

/// Pairs stamped scans with the pose at their stamp and the nearest detections.
#[derive(Debug, Clone)]
pub struct Pairer {
    tolerance_ns: i64,
    max_gap_ns: i64,
    pose_tolerance_ns: i64,
    max_wait_ns: i64,
    pose_from_lidar: Isometry3<f64>,
    poses: VecDeque<(i64, Isometry3<f64>)>,
    detections: VecDeque<(i64, Vec<BoundingBox>)>,
    scans: VecDeque<(i64, Vec<[f32; 3]>)>,
    last_scan_ns: Option<i64>,
    newest_ns: i64,
    counters: PairingCounters,
}

fn ns(d: Duration) -> i64 {
    i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)
}

impl Pairer {
    /// An empty pairer.
    pub fn new(config: &PairingConfig) -> Self {
        Self {
            tolerance_ns: ns(config.detection_tolerance),
            max_gap_ns: ns(config.max_pose_gap),
            pose_tolerance_ns: ns(config.pose_tolerance),
            max_wait_ns: ns(config.max_wait),
            pose_from_lidar: config.pose_from_lidar,
            poses: VecDeque::new(),
            detections: VecDeque::new(),
            scans: VecDeque::new(),
            last_scan_ns: None,
            newest_ns: i64::MIN,
            counters: PairingCounters::default(),
        }
    }

    /// What the pairing did so far.
    pub fn counters(&self) -> &PairingCounters {
        &self.counters
    }

    fn saw(&mut self, stamp_ns: i64) {
        self.newest_ns = self.newest_ns.max(stamp_ns);
    }

    /// A pose of the pose topic's child frame in the map frame.
    pub fn push_pose(&mut self, stamp_ns: i64, pose: &Pose) {
        self.counters.poses += 1;
        let finite = pose.position.iter().chain(&pose.rotation_xyzw).all(|v| v.is_finite());
        if !finite || pose.rotation_xyzw.iter().map(|v| v * v).sum::<f64>() < 1e-18 {
            self.counters.poses_invalid += 1;
            return;
        }
        if self.poses.back().is_some_and(|(t, _)| *t >= stamp_ns) {
            self.counters.poses_out_of_order += 1;
            return;
        }
        let [x, y, z] = pose.position;
        let [qx, qy, qz, qw] = pose.rotation_xyzw;
        let map_from_child =
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz)));
        self.poses.push_back((stamp_ns, map_from_child * self.pose_from_lidar));
        self.saw(stamp_ns);
    }

    /// A detection array's boxes, stamped.
    pub fn push_detections(&mut self, stamp_ns: i64, boxes: Vec<BoundingBox>) {
        self.counters.detections += 1;
        if self.detections.back().is_some_and(|(t, _)| *t >= stamp_ns) {
            self.counters.detections_out_of_order += 1;
            return;
        }
        self.detections.push_back((stamp_ns, boxes));
        self.saw(stamp_ns);
    }

    /// A registered scan's points (map frame), stamped.
    pub fn push_scan(&mut self, stamp_ns: i64, points: Vec<[f32; 3]>) {
        self.counters.scans += 1;
        let last = self.scans.back().map(|(t, _)| *t).or(self.last_scan_ns);
        if last.is_some_and(|t| t >= stamp_ns) {
            self.counters.dropped_out_of_order += 1;
            return;
        }
        self.scans.push_back((stamp_ns, points));
        self.saw(stamp_ns);
    }

    /// The next paired scan whose pose and detections are settled (all of them when
    /// `flush`, at the end of the input). Scans that cannot be paired are counted and
    /// passed over.
    pub fn next(&mut self, flush: bool) -> Option<Paired> {
        while let Some(&(stamp, _)) = self.scans.front() {
            let pose_seen = self.poses.back().is_some_and(|(t, _)| *t >= stamp);
            let detections_seen = self.detections.back().is_some_and(|(t, _)| *t >= stamp.saturating_add(self.tolerance_ns));
            let waited = self.newest_ns >= stamp.saturating_add(self.max_wait_ns);
            if !(flush || (pose_seen && detections_seen) || waited || self.scans.len() > MAX_QUEUED_SCANS) {
                return None;
            }
            let Some((stamp, points)) = self.scans.pop_front() else { break };
            self.last_scan_ns = Some(stamp);
            let pose = self.pose_at(stamp);
            self.prune(stamp);
            match pose {
                Ok(map_from_lidar) => {
                    let boxes = self.detections_near(stamp);
                    self.counters.paired += 1;
                    self.counters.with_detections += u64::from(boxes.is_some());
                    return Some(Paired { stamp_ns: stamp, map_from_lidar, points, boxes });
                }
                Err(PoseMiss::Outside) => self.counters.dropped_no_pose += 1,
                Err(PoseMiss::Gap) => self.counters.dropped_pose_gap += 1,
            }
        }
        None
    }

    fn pose_at(&self, t: i64) -> Result<Isometry3<f64>, PoseMiss> {
        let i = self.poses.partition_point(|(s, _)| *s < t);
        let after = self.poses.get(i);
        let before = i.checked_sub(1).and_then(|j| self.poses.get(j));
        if let Some((s, p)) = after
            && *s == t
        {
            return Ok(*p);
        }
        let nearest = [before, after].into_iter().flatten().min_by_key(|(s, _)| (s - t).unsigned_abs());
        let near_enough = nearest.filter(|(s, _)| (s - t).abs() <= self.pose_tolerance_ns).map(|(_, p)| *p);
        match (before, after) {
            (Some((ta, a)), Some((tb, b))) => {
                if tb - ta > self.max_gap_ns {
                    return near_enough.ok_or(PoseMiss::Gap);
                }
                let f = (t - ta) as f64 / (tb - ta) as f64;
                let translation = a.translation.vector.lerp(&b.translation.vector, f);
                let rotation = a.rotation.try_slerp(&b.rotation, f, 1e-9).unwrap_or(if f < 0.5 { a.rotation } else { b.rotation });
                Ok(Isometry3::from_parts(Translation3::from(translation), rotation))
            }
            _ => near_enough.ok_or(PoseMiss::Outside),
        }
    }

    fn detections_near(&self, t: i64) -> Option<Vec<BoundingBox>> {
        self.detections
            .iter()
            .filter(|(s, _)| (s - t).abs() <= self.tolerance_ns)
            .min_by_key(|(s, _)| (s - t).unsigned_abs())
            .map(|(_, b)| b.clone())
    }

    /// Forgets what no later scan (stamped after `t`) can use: poses before the last one
    /// at or before `t`, detections older than `t - tolerance`.
    fn prune(&mut self, t: i64) {
        while self.poses.len() > 1 && self.poses[1].0 <= t {
            self.poses.pop_front();
        }
        while self.detections.front().is_some_and(|(s, _)| *s < t - self.tolerance_ns) {
            self.detections.pop_front();
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PoseMiss {
    Outside,
    Gap,
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_proto::Label;

    const MS: i64 = 1_000_000;

    fn pose(x: f64, yaw: f64) -> Pose {
        let (s, c) = (yaw / 2.0).sin_cos();
        Pose { position: [x, 0.0, 0.5], rotation_xyzw: [0.0, 0.0, s, c] }
    }

    fn boxes(u: f64) -> Vec<BoundingBox> {
        vec![BoundingBox { u_min: u, u_max: u + 10.0, label: Label::Person, score: 0.9, rows: None }]
    }

    #[test]
    fn the_pose_is_interpolated_at_the_scan_stamp() {
        let mut p = Pairer::new(&PairingConfig::default());
        p.push_pose(0, &pose(0.0, 0.0));
        p.push_scan(25 * MS, vec![[1.0, 0.0, 0.0]]);
        assert_eq!(p.next(false), None, "waits for the pose after it");
        p.push_pose(100 * MS, &pose(2.0, 1.0));
        p.push_detections(80 * MS, vec![]);
        let s = p.next(false).expect("paired");
        assert!((s.map_from_lidar.translation.x - 0.5).abs() < 1e-12);
        assert!((s.map_from_lidar.rotation.angle() - 0.25).abs() < 1e-9);
        assert_eq!(s.points, vec![[1.0, 0.0, 0.0]]);
        assert_eq!(s.boxes, None, "no detection within 50 ms of 25 ms");
    }

    #[test]
    fn detections_nearest_in_time_within_the_tolerance() {
        let mut p = Pairer::new(&PairingConfig::default());
        for k in 0..4 {
            p.push_pose(k * 100 * MS, &pose(k as f64, 0.0));
        }
        p.push_detections(70 * MS, boxes(1.0));
        p.push_scan(100 * MS, vec![]);
        p.push_detections(110 * MS, boxes(2.0));
        p.push_detections(160 * MS, boxes(3.0));
        let s = p.next(false).expect("paired");
        assert_eq!(s.boxes, Some(boxes(2.0)), "10 ms away beats 30 ms");
        p.push_scan(200 * MS, vec![]);
        p.push_detections(260 * MS, boxes(4.0));
        assert_eq!(p.next(false).unwrap().boxes, Some(boxes(3.0)), "40 ms before");
        p.push_scan(300 * MS, vec![]);
        p.push_detections(400 * MS, boxes(5.0));
        assert_eq!(p.next(false).unwrap().boxes, Some(boxes(4.0)), "40 ms before beats 100 ms after");
        p.push_pose(600 * MS, &pose(6.0, 0.0));
        p.push_scan(500 * MS, vec![]);
        p.push_detections(560 * MS, boxes(6.0));
        assert_eq!(p.next(false).unwrap().boxes, None, "the nearest are 60 and 100 ms away");
        assert_eq!(p.counters().with_detections, 3);
    }

    #[test]
    fn scans_without_a_usable_pose_are_dropped_by_reason() {
        let c = PairingConfig { max_pose_gap: Duration::from_millis(300), ..PairingConfig::default() };
        let mut p = Pairer::new(&c);
        p.push_scan(0, vec![]); // before any pose
        p.push_pose(200 * MS, &pose(0.0, 0.0));
        p.push_pose(1_000 * MS, &pose(1.0, 0.0)); // 800 ms gap
        p.push_scan(600 * MS, vec![]);
        p.push_scan(500 * MS, vec![]); // out of order
        p.push_scan(1_030 * MS, vec![]); // 30 ms after the last pose: nearest
        p.push_scan(2_000 * MS, vec![]); // long after
        p.push_pose(1_100 * MS, &Pose { position: [f64::NAN, 0.0, 0.0], ..pose(0.0, 0.0) });
        p.push_pose(900 * MS, &pose(0.0, 0.0));
        let mut out = Vec::new();
        while let Some(s) = p.next(true) {
            out.push(s.stamp_ns);
        }
        assert_eq!(out, vec![1_030 * MS]);
        let c = p.counters();
        assert_eq!((c.dropped_no_pose, c.dropped_pose_gap, c.dropped_out_of_order), (2, 1, 1));
        assert_eq!((c.poses_invalid, c.poses_out_of_order), (1, 1));
        assert_eq!(c.scans, 5);
        assert_eq!(c.paired + c.dropped(), c.scans);
    }

    #[test]
    fn live_scans_do_not_wait_for_a_silent_detector_longer_than_max_wait() {
        let mut p = Pairer::new(&PairingConfig::default());
        p.push_pose(0, &pose(0.0, 0.0));
        p.push_scan(0, vec![]);
        p.push_pose(100 * MS, &pose(0.1, 0.0));
        assert_eq!(p.next(false), None);
        p.push_pose(400 * MS, &pose(0.4, 0.0));
        assert_eq!(p.next(false), None);
        p.push_pose(500 * MS, &pose(0.5, 0.0));
        assert_eq!(p.next(false).map(|s| s.boxes), Some(None));
    }

    #[test]
    fn the_lidar_is_placed_in_the_pose_frame() {
        let c = PairingConfig {
            pose_from_lidar: crate::Extrinsic { translation_m: [0.1, 0.0, 0.2], rpy_rad: [0.0; 3] }.isometry(),
            ..PairingConfig::default()
        };
        let mut p = Pairer::new(&c);
        p.push_pose(0, &pose(1.0, std::f64::consts::FRAC_PI_2));
        p.push_scan(0, vec![]);
        let s = p.next(true).unwrap();
        let t = s.map_from_lidar.translation.vector;
        assert!((t.x - 1.0).abs() < 1e-12 && (t.y - 0.1).abs() < 1e-12 && (t.z - 0.7).abs() < 1e-12, "{t:?}");
    }
}
