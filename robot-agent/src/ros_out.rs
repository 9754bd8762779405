//! ROS 2 outputs through zenoh-bridge-ros2dds: what a ROS 2 robot's planner and
//! controller take from sitetrack, on the same bridge session the live source reads from.
//!
//! - `[ros] tracks_out_topic` (`/sitetrack/tracks`): `vision_msgs/Detection3DArray` in the
//!   map frame, one detection per confirmed track (id = track id, hypothesis = label and
//!   its confidence, pose = position with its covariance, box = body width x width x
//!   `fusion.person_height_m`);
//! - `[ros] speed_limit_topic` (`/sitetrack/speed_limit`): `std_msgs/Float32`, m/s;
//! - `[ros] diagnostics_topic` (`/diagnostics`): `diagnostic_msgs/DiagnosticArray` with one
//!   status `sitetrack: safety` (OK clear, WARN caution, ERROR stop) and its figures.
//!
//! The bridge routes a Zenoh key `ns/a/b` to the ROS 2 topic `/a/b` of a node in `ns`,
//! for ROS 2 subscribers it has discovered; payloads are CDR, little endian.

use sitetrack_proto as wire;
use sitetrack_ros::{
    Detection3D, Detection3DArray, DiagnosticArray, DiagnosticLevel, DiagnosticStatus, Endianness, Float32, Header, Hypothesis, Pose,
};

use crate::publish::{PublishError, zerr};
use crate::ros::RosConfig;
use crate::runner::Sink;
use crate::source::bridge_key;

/// The three output publishers on the bridge session.
pub struct RosOutputs {
    tracks: zenoh::pubsub::Publisher<'static>,
    speed_limit: zenoh::pubsub::Publisher<'static>,
    diagnostics: zenoh::pubsub::Publisher<'static>,
    body_height_m: f64,
}

impl std::fmt::Debug for RosOutputs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RosOutputs").field("tracks", &self.tracks.key_expr().as_str()).finish_non_exhaustive()
    }
}

impl RosOutputs {
    /// Declares the publishers on `session` under the bridge's `namespace`.
    pub async fn open(session: &zenoh::Session, ros: &RosConfig, namespace: &str, body_height_m: f64) -> Result<Self, PublishError> {
        let declare = |topic: &str| {
            let key = bridge_key(namespace, topic);
            tracing::info!(%key, "publishing the ROS 2 topic {topic}");
            session.declare_publisher(key)
        };
        Ok(Self {
            tracks: declare(&ros.tracks_out_topic).await.map_err(zerr("declare ROS 2 tracks publisher"))?,
            speed_limit: declare(&ros.speed_limit_topic)
                .priority(zenoh::qos::Priority::InteractiveHigh)
                .express(true)
                .await
                .map_err(zerr("declare ROS 2 speed limit publisher"))?,
            diagnostics: declare(&ros.diagnostics_topic).await.map_err(zerr("declare ROS 2 diagnostics publisher"))?,
            body_height_m,
        })
    }
}

/// A frame's tracks as `vision_msgs/Detection3DArray` (map frame).
pub fn detections(frame: &wire::TrackFrame, body_height_m: f64) -> Detection3DArray {
    let header = Header { stamp_ns: frame.stamp_ns, frame_id: frame.map_frame_id.clone() };
    let z = body_height_m / 2.0;
    let detections = frame
        .tracks
        .iter()
        .map(|t| {
            let pose = Pose { position: [t.position[0], t.position[1], z], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] };
            let [xx, xy, yy] = t.position_covariance;
            let mut covariance = [0.0; 36];
            (covariance[0], covariance[1], covariance[6], covariance[7]) = (xx, xy, xy, yy);
            Detection3D {
                header: header.clone(),
                results: vec![Hypothesis { class_id: t.label.as_str().into(), score: f64::from(t.label_confidence), pose, covariance }],
                center: pose,
                size: [2.0 * t.half_width, 2.0 * t.half_width, body_height_m],
                id: t.track_id.to_string(),
            }
        })
        .collect();
    Detection3DArray { header, detections }
}

/// A safety state as `diagnostic_msgs/DiagnosticArray` (map frame, the scan's stamp).
pub fn diagnostics(state: &wire::SafetyState, map_frame_id: &str) -> DiagnosticArray {
    let level = match state.level {
        wire::SafetyLevel::Clear => DiagnosticLevel::Ok,
        wire::SafetyLevel::Caution => DiagnosticLevel::Warn,
        wire::SafetyLevel::Stop => DiagnosticLevel::Error,
    };
    let opt = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.3}"));
    let values = vec![
        ("level".to_string(), state.level.as_str().to_string()),
        ("reason".into(), state.reason.as_str().into()),
        ("nearest_distance_m".into(), opt(state.nearest_distance_m)),
        ("nearest_track_id".into(), state.nearest_track_id.map_or_else(String::new, |t| t.to_string())),
        ("time_to_contact_s".into(), opt(state.time_to_contact_s)),
        ("speed_limit_mps".into(), format!("{:.3}", state.speed_limit_mps)),
        ("robot_speed_mps".into(), format!("{:.3}", state.robot_speed_mps)),
        ("persons_in_caution".into(), state.persons_in_caution.to_string()),
    ];
    let message = match state.nearest_distance_m {
        Some(d) => format!("{} ({}): nearest person {d:.2} m", state.level.as_str(), state.reason.as_str()),
        None => format!("{} ({})", state.level.as_str(), state.reason.as_str()),
    };
    DiagnosticArray {
        header: Header { stamp_ns: state.stamp_ns, frame_id: map_frame_id.into() },
        status: vec![DiagnosticStatus {
            level,
            name: "sitetrack: safety".into(),
            message,
            hardware_id: state.robot_id.as_str().into(),
            values,
        }],
    }
}

/// A sink that also publishes to ROS 2: what `inner` sends, plus the outputs above.
#[derive(Debug)]
pub struct WithRos<S> {
    /// The sink to the site server.
    pub inner: S,
    /// The ROS 2 publishers.
    pub ros: RosOutputs,
    map_frame_id: String,
}

impl<S> WithRos<S> {
    /// `inner` and the ROS 2 outputs; tracks are given in `map_frame_id`.
    pub fn new(inner: S, ros: RosOutputs, map_frame_id: &str) -> Self {
        Self { inner, ros, map_frame_id: map_frame_id.into() }
    }
}

impl<S: Sink + Send> Sink for WithRos<S> {
    /// The ROS 2 side failing is logged, not the frame's failure: the site server's copy
    /// is what the runner counts.
    async fn send_frame(&mut self, frame: &wire::TrackFrame) -> Result<(), PublishError> {
        if let Err(e) = self.ros.tracks.put(detections(frame, self.ros.body_height_m).encode(Endianness::Little)).await {
            tracing::warn!("ROS 2 tracks not sent: {e}");
        }
        self.inner.send_frame(frame).await
    }

    async fn send_status(&mut self, status: &wire::RobotStatus) -> Result<(), PublishError> {
        self.inner.send_status(status).await
    }

    async fn send_safety(&mut self, state: &wire::SafetyState) -> Result<(), PublishError> {
        let limit = Float32 { data: state.speed_limit_mps as f32 }.encode(Endianness::Little);
        if let Err(e) = self.ros.speed_limit.put(limit).await {
            tracing::warn!("ROS 2 speed limit not sent: {e}");
        }
        if let Err(e) = self.ros.diagnostics.put(diagnostics(state, &self.map_frame_id).encode(Endianness::Little)).await {
            tracing::warn!("ROS 2 diagnostics not sent: {e}");
        }
        self.inner.send_safety(state).await
    }

    async fn close(self) -> Result<(), PublishError> {
        drop(self.ros);
        self.inner.close().await
    }
}
