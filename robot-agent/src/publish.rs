//! Zenoh adapter: publishes the pipeline's output as sitetrack wire messages
//! (DESIGN.md §3.1–3.2).
//!
//! - `sitetrack/{site}/robot/{robot}/tracks`: one protobuf `TrackFrame` per processed
//!   scan, through zenoh-ext's advanced publisher with a sample cache and sample-miss
//!   detection, so a site server that comes back can recover the recent frames and count
//!   what it could not;
//! - `sitetrack/{site}/robot/{robot}/status`: `RobotStatus`, at 1 Hz (the caller's pace);
//! - a liveliness token `sitetrack/{site}/robot/{robot}` while the publisher lives.
//!
//! [`to_wire`] is the pure conversion and is tested without a network.

use std::time::Duration;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use sitetrack_proto as wire;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

use crate::fusion::Label;
use crate::tracking::{MotionState, TrackReport};

/// Zenoh session settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohConfig {
    /// `peer` (keeps retrying when the other side is down) or `client` (fails at once).
    pub mode: String,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (the site server's default).
    pub connect: Vec<String>,
    /// Endpoints to listen on (none by default).
    pub listen: Vec<String>,
    /// Multicast scouting; off by default so that only the endpoints above are used.
    pub multicast_scouting: bool,
    /// TrackFrames kept for recovery by subscribers that missed them.
    pub cache_frames: usize,
    /// Period of the miss-detection heartbeat, milliseconds.
    pub heartbeat_ms: u64,
    /// Longest wait between attempts to reconnect to a peer that went away (the site
    /// server restarting, say), milliseconds; attempts start 4 times more often.
    pub reconnect_max_ms: u64,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: Vec::new(),
            multicast_scouting: false,
            cache_frames: 600,
            heartbeat_ms: 500,
            reconnect_max_ms: 1000,
        }
    }
}

/// A Zenoh operation failed.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {context}: {message}")]
pub struct PublishError {
    pub context: &'static str,
    pub message: String,
}

pub(crate) fn zerr(context: &'static str) -> impl FnOnce(zenoh::Error) -> PublishError {
    move |e| PublishError { context, message: e.to_string() }
}

impl ZenohConfig {
    /// The zenoh configuration: mode, endpoints, scouting, timestamps (needed by the
    /// advanced publisher's cache).
    pub fn to_zenoh(&self) -> Result<zenoh::Config, PublishError> {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", &json(&self.mode)).map_err(zerr("mode"))?;
        c.insert_json5("connect/endpoints", &json(&self.connect)).map_err(zerr("connect/endpoints"))?;
        c.insert_json5("listen/endpoints", &json(&self.listen)).map_err(zerr("listen/endpoints"))?;
        c.insert_json5("scouting/multicast/enabled", &json(&self.multicast_scouting)).map_err(zerr("scouting"))?;
        c.insert_json5("timestamping/enabled", "true").map_err(zerr("timestamping"))?;
        let max_ms = self.reconnect_max_ms.clamp(10, 3_600_000);
        let retry = format!("{{ period_init_ms: {}, period_max_ms: {max_ms}, period_increase_factor: 2 }}", (max_ms / 4).max(10));
        c.insert_json5("connect/retry", &retry).map_err(zerr("connect/retry"))?;
        Ok(c)
    }
}

/// JSON text of a config value (plain strings, string lists and booleans always serialise).
fn json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_else(|_| "null".into())
}

/// Who is publishing.
#[derive(Debug, Clone, PartialEq)]
pub struct Identity {
    pub site: wire::Id,
    pub robot: wire::Id,
    pub map_frame_id: String,
}

fn label_to_wire(l: Label) -> wire::Label {
    match l {
        Label::Unknown => wire::Label::Unknown,
        Label::Person => wire::Label::Person,
        Label::Vehicle => wire::Label::Vehicle,
        Label::Other => wire::Label::Other,
    }
}

/// A pose as sent on the wire.
pub fn pose_to_wire(p: &Isometry3<f64>) -> wire::Pose {
    let t = p.translation.vector;
    let q = p.rotation.coords; // [x, y, z, w]
    wire::Pose { position: [t.x, t.y, t.z], rotation_xyzw: [q[0], q[1], q[2], q[3]] }
}

/// One frame's tracks as a wire `TrackFrame`.
pub fn to_wire(
    id: &Identity,
    run_id: u64,
    seq: u64,
    stamp_ns: i64,
    map_from_lidar: &Isometry3<f64>,
    tracks: &[TrackReport],
) -> wire::TrackFrame {
    wire::TrackFrame {
        run_id,
        site_id: id.site.clone(),
        robot_id: id.robot.clone(),
        seq,
        stamp_ns,
        robot_pose: pose_to_wire(map_from_lidar),
        map_frame_id: id.map_frame_id.clone(),
        tracks: tracks
            .iter()
            .map(|t| wire::Track {
                track_id: t.id,
                label: label_to_wire(t.label),
                label_confidence: t.confidence,
                position: [t.x, t.y],
                velocity: [t.vx, t.vy],
                half_width: t.half_width,
                motion_state: match t.state {
                    MotionState::Moving => wire::MotionState::Moving,
                    MotionState::Stationary => wire::MotionState::Stationary,
                },
                life: t.life,
                position_covariance: [t.covariance[0], t.covariance[1], t.covariance[3]],
                lidar_support: t.lidar,
                camera_support: t.camera,
            })
            .collect(),
    }
}

/// The open Zenoh session and this robot's publishers.
pub struct Publisher {
    session: zenoh::Session,
    identity: Identity,
    tracks: AdvancedPublisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    token: zenoh::liveliness::LivelinessToken,
    run_id: u64,
    next_seq: u64,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("identity", &self.identity).field("next_seq", &self.next_seq).finish_non_exhaustive()
    }
}

impl Publisher {
    /// Opens the session and declares the publishers and the liveliness token. `run_id`
    /// names this run (its seq numbers start at 0); use the run's start, ns since the epoch.
    pub async fn open(config: &ZenohConfig, identity: Identity, run_id: u64) -> Result<Self, PublishError> {
        let session = zenoh::open(config.to_zenoh()?).await.map_err(zerr("open session"))?;
        let tracks = session
            .declare_publisher(wire::keys::tracks(&identity.site, &identity.robot))
            .cache(CacheConfig::default().max_samples(config.cache_frames.max(1)))
            .sample_miss_detection(MissDetectionConfig::default().heartbeat(Duration::from_millis(config.heartbeat_ms.max(10))))
            .publisher_detection()
            .await
            .map_err(zerr("declare tracks publisher"))?;
        let status = session
            .declare_publisher(wire::keys::status(&identity.site, &identity.robot))
            .await
            .map_err(zerr("declare status publisher"))?;
        let token = session
            .liveliness()
            .declare_token(wire::keys::liveliness(&identity.site, &identity.robot))
            .await
            .map_err(zerr("declare liveliness token"))?;
        Ok(Self { session, identity, tracks, status, token, run_id, next_seq: 0 })
    }

    pub fn identity(&self) -> &Identity {
        &self.identity
    }

    /// Waits until a subscriber matches the tracks key, at most `timeout`; returns
    /// whether one did. For senders that start with a burst (a bag replay): frames sent
    /// before the route to the site server exists would reach only the cache.
    pub async fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if self.tracks.matching_status().await.is_ok_and(|m| m.matching()) {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// The run the seq numbers belong to.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// seq the next frame will carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Publishes one frame; returns its `seq`.
    pub async fn publish_frame(
        &mut self,
        stamp_ns: i64,
        map_from_lidar: &Isometry3<f64>,
        tracks: &[TrackReport],
    ) -> Result<u64, PublishError> {
        let seq = self.next_seq;
        let bytes = to_wire(&self.identity, self.run_id, seq, stamp_ns, map_from_lidar, tracks).encode();
        // The seq is used even if the put fails: it is never reused.
        self.next_seq += 1;
        self.tracks.put(bytes).await.map_err(zerr("put tracks"))?;
        Ok(seq)
    }

    /// Publishes a status message.
    pub async fn publish_status(&self, status: &wire::RobotStatus) -> Result<(), PublishError> {
        self.status.put(status.encode()).await.map_err(zerr("put status"))
    }

    /// Withdraws the liveliness token and closes the session.
    pub async fn close(self) -> Result<(), PublishError> {
        self.token.undeclare().await.map_err(zerr("undeclare token"))?;
        drop(self.tracks);
        drop(self.status);
        self.session.close().await.map_err(zerr("close session"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn wire_frame_carries_the_report() {
        let id = Identity { site: wire::Id::parse("s").unwrap(), robot: wire::Id::parse("r1").unwrap(), map_frame_id: "map".into() };
        let pose = Isometry3::new(Vector3::new(1.0, 2.0, 0.5), Vector3::new(0.0, 0.0, 0.3));
        let t = TrackReport {
            id: 4,
            label: Label::Person,
            confidence: 0.8,
            x: 3.0,
            y: 4.0,
            vx: 0.5,
            vy: -0.1,
            half_width: 0.3,
            state: MotionState::Moving,
            life: 9,
            covariance: [0.1, 0.01, 0.01, 0.2],
            lidar: true,
            camera: true,
        };
        let f = to_wire(&id, 5, 12, 99, &pose, &[t]);
        let back = wire::TrackFrame::decode(&f.encode()).unwrap();
        assert_eq!((back.run_id, back.seq), (5, 12));
        assert!((back.robot_pose.yaw() - 0.3).abs() < 1e-9);
        let w = back.tracks[0];
        assert_eq!((w.track_id, w.label, w.motion_state), (4, wire::Label::Person, wire::MotionState::Moving));
        assert_eq!(w.position_covariance, [0.1, 0.01, 0.2]);
    }

    #[test]
    fn zenoh_config_is_built_from_settings() {
        let c = ZenohConfig { connect: vec!["tcp/127.0.0.1:1".into()], ..ZenohConfig::default() };
        assert!(c.to_zenoh().is_ok());
        let bad = ZenohConfig { mode: "satellite".into(), ..ZenohConfig::default() };
        assert!(bad.to_zenoh().is_err());
    }
}
