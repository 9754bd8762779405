//! ROS 2 input: the topics a ROS 2 robot with a LiDAR SLAM and an image detector
//! publishes, from a bag (`replay`) or live through zenoh-bridge-ros2dds (`run`).
//!
//! Frames, as the `[ros]` configuration documents them:
//! - the cloud (`sensor_msgs/PointCloud2`, e.g. FAST-LIO's `/cloud_registered`) is
//!   already registered in the SLAM map frame;
//! - the pose topic (`nav_msgs/Odometry` or `geometry_msgs/PoseStamped`) gives the pose
//!   of its child frame in the map frame; `pose_from_lidar` places the LiDAR in that
//!   child frame (identity when the odometry is the LiDAR's own, as with FAST-LIO on a
//!   LiDAR with a built-in IMU);
//! - detections (`vision_msgs/Detection2DArray`) are boxes on the cylindrical panorama,
//!   in pixels; `[pipeline.camera]` gives the LiDAR->camera extrinsic, the panorama width
//!   and its azimuth origin and direction.
//!
//! Each scan is paired with the pose interpolated at its stamp and with the detections
//! nearest in time within a tolerance (DESIGN.md §1.5) by the perception's [`Pairer`].

use std::time::Duration;

use serde::{Deserialize, Serialize};
use sitetrack_ros::{CdrError, CloudError, Detection2DArray, Odometry, PointCloud2, PoseStamped};

use sitetrack_perception::{BoundingBox, Extrinsic, Label, Paired, Pairer, PairingConfig, PairingCounters};

use crate::camera::{CameraCounters, CameraError, ImageStage, ImageType};

/// Which message the pose topic carries (bags name it in their schema; live topics
/// through the bridge do not).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PoseType {
    /// `nav_msgs/msg/Odometry`.
    #[default]
    Odometry,
    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped,
}

/// Topics, message types, frames and pairing tolerances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosConfig {
    /// `sensor_msgs/msg/PointCloud2`, registered in the map frame.
    pub cloud_topic: String,
    /// `nav_msgs/msg/Odometry` or `geometry_msgs/msg/PoseStamped`: the pose in the map frame.
    pub pose_topic: String,
    /// Which message the pose topic carries when the source does not say (live topics).
    pub pose_type: PoseType,
    /// Pose of the LiDAR in the pose topic's child frame (`pose_from_lidar`).
    pub pose_from_lidar: Extrinsic,
    /// `vision_msgs/msg/Detection2DArray` on the panorama.
    pub detections_topic: String,
    /// The fisheye's images (`sensor_msgs/msg/Image` or `CompressedImage`), which the
    /// agent turns into panoramas and runs `[detector]` on; empty: none, the boxes come
    /// from `detections_topic`. When set, `detections_topic` is not read.
    pub image_topic: String,
    /// Which message the image topic carries when the source does not say (live topics).
    pub image_type: ImageType,
    /// Class ids (as the detector writes them: names or COCO numbers) taken as persons.
    pub person_classes: Vec<String>,
    /// Class ids taken as vehicles; any other class is "other".
    pub vehicle_classes: Vec<String>,
    /// Detections are paired with the scan nearest in time within this, ms.
    pub detection_tolerance_ms: u64,
    /// Poses further apart than this are not interpolated between, ms.
    pub max_pose_gap_ms: u64,
    /// A scan just outside the poses' time range takes the nearest pose within this, ms.
    pub pose_tolerance_ms: u64,
    /// Live: a scan waits at most this long (by the newest stamp on any topic) for the
    /// pose and detections after it, ms.
    pub max_wait_ms: u64,
    /// Live: publish the outputs below back through the bridge.
    pub publish_outputs: bool,
    /// Output: the tracks as `vision_msgs/msg/Detection3DArray` (map frame).
    pub tracks_out_topic: String,
    /// Output: the safety speed limit as `std_msgs/msg/Float32`, m/s.
    pub speed_limit_topic: String,
    /// Output: the safety state as `diagnostic_msgs/msg/DiagnosticArray`.
    pub diagnostics_topic: String,
}

impl Default for RosConfig {
    fn default() -> Self {
        Self {
            cloud_topic: "/cloud_registered".into(),
            pose_topic: "/Odometry".into(),
            pose_type: PoseType::Odometry,
            pose_from_lidar: Extrinsic { translation_m: [0.0; 3], rpy_rad: [0.0; 3] },
            detections_topic: "/detections".into(),
            image_topic: String::new(),
            image_type: ImageType::Auto,
            person_classes: vec!["person".into(), "0".into()],
            vehicle_classes: ["car", "truck", "bus", "2", "5", "7"].map(String::from).to_vec(),
            detection_tolerance_ms: 50,
            max_pose_gap_ms: 500,
            pose_tolerance_ms: 50,
            max_wait_ms: 500,
            publish_outputs: true,
            tracks_out_topic: "/sitetrack/tracks".into(),
            speed_limit_topic: "/sitetrack/speed_limit".into(),
            diagnostics_topic: "/diagnostics".into(),
        }
    }
}

impl RosConfig {
    /// Rejects topic names and tolerances that cannot work.
    pub fn validate(&self) -> Result<(), String> {
        for (name, t) in [
            ("cloud_topic", &self.cloud_topic),
            ("pose_topic", &self.pose_topic),
            ("detections_topic", &self.detections_topic),
            ("tracks_out_topic", &self.tracks_out_topic),
            ("speed_limit_topic", &self.speed_limit_topic),
            ("diagnostics_topic", &self.diagnostics_topic),
        ]
        .into_iter()
        .chain((!self.image_topic.is_empty()).then_some(("image_topic", &self.image_topic)))
        {
            if !t.starts_with('/')
                || t.len() < 2
                || t.ends_with('/')
                || t.contains("//")
                || t.chars().any(|c| !(c.is_ascii_alphanumeric() || c == '_' || c == '/'))
            {
                return Err(format!("ros.{name} {t:?} is not a ROS 2 topic name such as \"/cloud_registered\""));
            }
        }
        if self.detection_tolerance_ms == 0 || self.max_pose_gap_ms == 0 || self.max_wait_ms == 0 {
            return Err("ros tolerances must be positive".into());
        }
        if !self.pose_from_lidar.is_finite() {
            return Err("ros.pose_from_lidar must be finite".into());
        }
        Ok(())
    }

    /// The pairing's tolerances and the LiDAR's place in the pose frame.
    pub fn pairing(&self) -> PairingConfig {
        PairingConfig {
            detection_tolerance: Duration::from_millis(self.detection_tolerance_ms),
            max_pose_gap: Duration::from_millis(self.max_pose_gap_ms),
            pose_tolerance: Duration::from_millis(self.pose_tolerance_ms),
            max_wait: Duration::from_millis(self.max_wait_ms),
            pose_from_lidar: self.pose_from_lidar.isometry(),
        }
    }

    /// The label of a detector class id.
    pub fn label(&self, class_id: &str) -> Label {
        if self.person_classes.iter().any(|c| c == class_id) {
            Label::Person
        } else if self.vehicle_classes.iter().any(|c| c == class_id) {
            Label::Vehicle
        } else {
            Label::Other
        }
    }

    /// Panorama boxes of a detection array: the column interval from the box centre and
    /// width, the rows from its centre and height (none when the height is 0), the best
    /// hypothesis's class and score (no hypothesis: unknown, score 0).
    pub fn boxes(&self, d: &Detection2DArray) -> Vec<BoundingBox> {
        d.detections
            .iter()
            .map(|det| {
                let (label, score) = det.best().map_or((Label::Unknown, 0.0), |h| (self.label(&h.class_id), h.score as f32));
                let half = det.size[0] / 2.0;
                // A box of no height carries no rows (a detector that gives columns only).
                let rows = (det.size[1] != 0.0).then(|| [det.center[1] - det.size[1] / 2.0, det.center[1] + det.size[1] / 2.0]);
                BoundingBox { u_min: det.center[0] - half, u_max: det.center[0] + half, label, score, rows }
            })
            .collect()
    }
}

/// The message types of the three topics, as bags name them.
pub const POINTCLOUD2: &str = "sensor_msgs/msg/PointCloud2";
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
pub const DETECTION2D_ARRAY: &str = "vision_msgs/msg/Detection2DArray";

/// The inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// The point cloud topic.
    Cloud,
    /// The pose topic.
    Pose,
    /// The detections topic.
    Detections,
    /// The fisheye's image topic.
    Image,
}

/// Why a message was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MessageError {
    /// The payload is not valid CDR of the topic's type.
    #[error("{topic}: {source}")]
    Cdr {
        /// The topic.
        topic: String,
        /// What the decoder said.
        source: CdrError,
    },
    /// The cloud cannot be read as x, y, z points.
    #[error("{topic}: {source}")]
    Cloud {
        /// The topic.
        topic: String,
        /// What the reader said.
        source: CloudError,
    },
    /// An image that gave no boxes.
    #[error("{topic}: {source}")]
    Camera {
        /// The topic.
        topic: String,
        /// What the camera path said.
        source: CameraError,
    },
    /// The message's schema is not the topic's type.
    #[error("{topic}: carries {got}, expected {expected}")]
    WrongType {
        /// The topic.
        topic: String,
        /// The type the topic needs.
        expected: &'static str,
        /// The type it carried.
        got: String,
    },
}

/// Messages not taken, by topic and reason, and the points read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct IntakeCounters {
    /// Undecodable clouds.
    pub clouds_bad: u64,
    /// Undecodable poses.
    pub poses_bad: u64,
    /// Undecodable detection arrays.
    pub detections_bad: u64,
    /// Messages whose schema is not the topic's type.
    pub wrong_type: u64,
    /// Points read from the clouds.
    pub points: u64,
    /// NaN or infinite points (a cloud that is not dense); the pipeline skips them.
    pub points_non_finite: u64,
    /// Clouds whose frame is not the pose topic's parent frame (the map): a cloud in the
    /// LiDAR's own frame (e.g. FAST-LIO's /cloud_registered_body) is not registered.
    /// Counted and warned about once; the scans are still used.
    pub cloud_frame_mismatch: u64,
    /// The camera path (images, detector), when `image_topic` is set.
    pub camera: CameraCounters,
}

impl IntakeCounters {
    /// Messages not taken, of every topic and reason.
    pub fn bad(&self) -> u64 {
        self.clouds_bad + self.poses_bad + self.detections_bad + self.wrong_type + self.camera.images_bad
    }
}

/// Decodes the topics' CDR payloads into the [`Pairer`]: the path bags and live
/// topics share.
#[derive(Debug)]
pub struct Intake {
    config: RosConfig,
    pairer: Pairer,
    counters: IntakeCounters,
    /// The pose topic's parent frame (the map), once a pose has come.
    map_frame: Option<String>,
    /// Images to boxes, in line (bags); live topics run it in its own thread and hand
    /// the results to [`Intake::camera_result`].
    camera: Option<Box<dyn ImageStage>>,
}

impl Intake {
    /// An intake pairing as `config` says.
    pub fn new(config: &RosConfig) -> Self {
        Self {
            config: config.clone(),
            pairer: Pairer::new(&config.pairing()),
            counters: IntakeCounters::default(),
            map_frame: None,
            camera: None,
        }
    }

    /// Runs `stage` in line on the image topic's messages.
    pub fn set_camera(&mut self, stage: Box<dyn ImageStage>) {
        self.camera = Some(stage);
    }

    /// Takes what the camera path made of one image (run elsewhere): its boxes are
    /// paired as a detection array of the image's stamp.
    pub fn camera_result(&mut self, result: Result<(i64, Vec<BoundingBox>), CameraError>) {
        match result {
            Ok((stamp, boxes)) => {
                self.counters.camera.detected += 1;
                self.pairer.push_detections(stamp, boxes);
            }
            Err(CameraError::Image(_)) => self.counters.camera.images_bad += 1,
            Err(CameraError::Detector(_)) => self.counters.camera.detector_errors += 1,
        }
    }

    /// Images a live camera thread took in and replaced unseen (its own counts).
    pub fn camera_counts(&mut self, images: u64, skipped: u64) {
        self.counters.camera.images = images;
        self.counters.camera.images_skipped = skipped;
    }

    /// Which input a topic name is.
    pub fn topic(&self, name: &str) -> Option<Topic> {
        if name == self.config.cloud_topic {
            Some(Topic::Cloud)
        } else if name == self.config.pose_topic {
            Some(Topic::Pose)
        } else if !self.config.image_topic.is_empty() {
            (name == self.config.image_topic).then_some(Topic::Image)
        } else if name == self.config.detections_topic {
            Some(Topic::Detections)
        } else {
            None
        }
    }

    /// Messages not taken, by topic and reason.
    pub fn counters(&self) -> &IntakeCounters {
        &self.counters
    }

    /// Input dropped before the pipeline: messages not taken and scans not paired.
    pub fn dropped(&self) -> u64 {
        self.counters.bad() + self.pairer.counters().dropped()
    }

    /// What the pairing did.
    pub fn pairing(&self) -> &PairingCounters {
        self.pairer.counters()
    }

    /// Takes one CDR payload (with its encapsulation header) of `topic`; `schema` is the
    /// message type when the source names it. A message that cannot be used is counted
    /// and its error returned; nothing already taken is affected.
    pub fn message(&mut self, topic: Topic, schema: Option<&str>, payload: &[u8]) -> Result<(), MessageError> {
        let r = self.take(topic, schema, payload);
        if let Err(e) = &r {
            match e {
                MessageError::WrongType { .. } => self.counters.wrong_type += 1,
                _ => match topic {
                    Topic::Cloud => self.counters.clouds_bad += 1,
                    Topic::Pose => self.counters.poses_bad += 1,
                    Topic::Detections => self.counters.detections_bad += 1,
                    // Counted by camera_result.
                    Topic::Image => {}
                },
            }
        }
        r
    }

    fn take(&mut self, topic: Topic, schema: Option<&str>, payload: &[u8]) -> Result<(), MessageError> {
        let name = |t: Topic| match t {
            Topic::Cloud => self.config.cloud_topic.clone(),
            Topic::Pose => self.config.pose_topic.clone(),
            Topic::Detections => self.config.detections_topic.clone(),
            Topic::Image => self.config.image_topic.clone(),
        };
        let cdr = |source| MessageError::Cdr { topic: name(topic), source };
        let expect = |expected: &'static str| match schema {
            Some(got) if got != expected => Err(MessageError::WrongType { topic: name(topic), expected, got: got.to_string() }),
            _ => Ok(()),
        };
        match topic {
            Topic::Cloud => {
                expect(POINTCLOUD2)?;
                let cloud = PointCloud2::decode(payload).map_err(cdr)?;
                let mut points = Vec::new();
                let non_finite = cloud.read_xyz(&mut points).map_err(|source| MessageError::Cloud { topic: name(topic), source })?;
                self.counters.points += points.len() as u64;
                self.counters.points_non_finite += non_finite as u64;
                if let Some(map) = &self.map_frame
                    && !cloud.header.frame_id.is_empty()
                    && cloud.header.frame_id != *map
                {
                    if self.counters.cloud_frame_mismatch == 0 {
                        tracing::warn!(
                            "{}: the cloud is in frame {:?}, the poses in {:?}; sitetrack expects a cloud registered in the map frame",
                            self.config.cloud_topic,
                            cloud.header.frame_id,
                            map
                        );
                    }
                    self.counters.cloud_frame_mismatch += 1;
                }
                self.pairer.push_scan(cloud.header.stamp_ns, points);
            }
            Topic::Pose => {
                let kind = match schema {
                    Some(ODOMETRY) => PoseType::Odometry,
                    Some(POSE_STAMPED) => PoseType::PoseStamped,
                    Some(got) => {
                        return Err(MessageError::WrongType {
                            topic: name(topic),
                            expected: "nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped",
                            got: got.to_string(),
                        });
                    }
                    None => self.config.pose_type,
                };
                let (header, pose) = match kind {
                    PoseType::Odometry => Odometry::decode(payload).map(|o| (o.header, o.pose)),
                    PoseType::PoseStamped => PoseStamped::decode(payload).map(|p| (p.header, p.pose)),
                }
                .map_err(cdr)?;
                let stamp = header.stamp_ns;
                if self.map_frame.is_none() && !header.frame_id.is_empty() {
                    self.map_frame = Some(header.frame_id);
                }
                self.pairer.push_pose(stamp, &sitetrack_proto::Pose { position: pose.position, rotation_xyzw: pose.orientation_xyzw });
            }
            Topic::Detections => {
                expect(DETECTION2D_ARRAY)?;
                let d = Detection2DArray::decode(payload).map_err(cdr)?;
                self.pairer.push_detections(d.header.stamp_ns, self.config.boxes(&d));
            }
            Topic::Image => {
                self.counters.camera.images += 1;
                let result = match self.camera.as_mut() {
                    Some(stage) => stage.process(schema, payload),
                    None => Err(CameraError::Image("no camera stage: the agent was started without one".into())),
                };
                let error = result.as_ref().err().cloned();
                self.camera_result(result);
                if let Some(source) = error {
                    return Err(MessageError::Camera { topic: self.config.image_topic.clone(), source });
                }
            }
        }
        Ok(())
    }

    /// The next scan ready for the pipeline (all of them when `flush`).
    pub fn next(&mut self, flush: bool) -> Option<Paired> {
        self.pairer.next(flush)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_ros::{Detection2D, Header, Hypothesis, Pose};

    #[test]
    fn classes_map_to_labels_and_boxes_to_column_intervals() {
        let c = RosConfig::default();
        assert_eq!(c.label("person"), Label::Person);
        assert_eq!(c.label("0"), Label::Person);
        assert_eq!(c.label("truck"), Label::Vehicle);
        assert_eq!(c.label("dog"), Label::Other);
        let hyp = |class: &str, score| Hypothesis { class_id: class.into(), score, pose: Pose::default(), covariance: [0.0; 36] };
        let d = Detection2DArray {
            header: Header::default(),
            detections: vec![
                Detection2D {
                    header: Header::default(),
                    results: vec![hyp("dog", 0.2), hyp("0", 0.8)],
                    center: [100.0, 50.0],
                    theta: 0.0,
                    size: [40.0, 90.0],
                    id: String::new(),
                },
                Detection2D {
                    header: Header::default(),
                    results: vec![],
                    center: [1910.0, 50.0],
                    theta: 0.0,
                    size: [30.0, 0.0],
                    id: String::new(),
                },
            ],
        };
        let b = c.boxes(&d);
        assert_eq!((b[0].u_min, b[0].u_max, b[0].label, b[0].score), (80.0, 120.0, Label::Person, 0.8));
        assert_eq!((b[1].u_min, b[1].u_max, b[1].label), (1895.0, 1925.0, Label::Unknown), "a box over the seam keeps u_max > W");
        assert_eq!(b[0].rows, Some([5.0, 95.0]), "rows from the centre and height");
        assert_eq!(b[1].rows, None, "a box of no height has no rows");
    }

    fn cloud_payload(frame: &str, stamp_ns: i64) -> Vec<u8> {
        let data: Vec<u8> = [1.0f32, 2.0, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let fields = ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(i, n)| sitetrack_ros::PointField {
                name: (*n).into(),
                offset: 4 * i as u32,
                datatype: sitetrack_ros::msgs::datatype::FLOAT32,
                count: 1,
            })
            .collect();
        PointCloud2 {
            header: Header { stamp_ns, frame_id: frame.into() },
            height: 1,
            width: 1,
            fields,
            is_bigendian: false,
            point_step: 12,
            row_step: 12,
            data: &data,
            is_dense: true,
        }
        .encode(sitetrack_ros::Endianness::Little)
    }

    #[test]
    fn intake_counts_bad_messages_by_topic_and_flags_clouds_outside_the_map_frame() {
        let mut i = Intake::new(&RosConfig::default());
        let odom = Odometry { header: Header { stamp_ns: 0, frame_id: "camera_init".into() }, ..Odometry::default() };
        i.message(Topic::Pose, Some(ODOMETRY), &odom.encode(sitetrack_ros::Endianness::Little)).unwrap();
        i.message(Topic::Cloud, Some(POINTCLOUD2), &cloud_payload("camera_init", 0)).unwrap();
        i.message(Topic::Cloud, Some(POINTCLOUD2), &cloud_payload("body", 100)).unwrap();
        assert_eq!(i.counters().cloud_frame_mismatch, 1);
        assert!(matches!(i.message(Topic::Cloud, None, b"\x00\x01\x00\x00"), Err(MessageError::Cdr { .. })));
        assert!(matches!(i.message(Topic::Pose, Some("sensor_msgs/msg/Imu"), &[0, 1, 0, 0]), Err(MessageError::WrongType { .. })));
        assert!(matches!(i.message(Topic::Detections, None, &[0, 1]), Err(MessageError::Cdr { .. })));
        let c = i.counters();
        assert_eq!((c.clouds_bad, c.poses_bad, c.detections_bad, c.wrong_type), (1, 0, 1, 1));
        assert_eq!(c.points, 2);
        // What was taken is untouched: both scans pair (the second takes the only pose,
        // 100 ns before it, by the pose tolerance).
        assert_eq!(i.next(true).map(|p| p.stamp_ns), Some(0));
        assert_eq!(i.next(true).map(|p| p.stamp_ns), Some(100));
    }

    #[test]
    fn bad_topics_and_tolerances_are_refused() {
        assert!(RosConfig::default().validate().is_ok());
        for t in ["cloud", "/", "/a//b", "/a/", "/a b"] {
            assert!(RosConfig { cloud_topic: t.into(), ..RosConfig::default() }.validate().is_err(), "{t}");
        }
        assert!(RosConfig { detection_tolerance_ms: 0, ..RosConfig::default() }.validate().is_err());
    }
}
