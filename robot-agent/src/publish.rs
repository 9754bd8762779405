//! The Zenoh sink: sitetrack wire messages out of the robot (DESIGN.md §3.1–3.2).
//!
//! - `sitetrack/{site}/robot/{robot}/tracks`: one protobuf `TrackFrame` per processed
//!   scan, through zenoh-ext's advanced publisher with a sample cache and sample-miss
//!   detection, so a site server that comes back can recover the recent frames and count
//!   what it could not;
//! - `sitetrack/{site}/robot/{robot}/status`: `RobotStatus`, at the runner's period;
//! - `sitetrack/{site}/robot/{robot}/safety`: `SafetyState`, one per scan, express and at
//!   a high priority (it is what a controller on the robot waits for);
//! - `sitetrack/{site}/robot/{robot}/panorama`: `PanoramaThumbnail`, the camera's
//!   panorama at a low rate (`[panorama_thumbnail]`, off by default), dropped rather
//!   than queued when the network is slow;
//! - a liveliness token `sitetrack/{site}/robot/{robot}` while the publisher lives.

use std::time::Duration;

use sitetrack_proto as wire;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

use crate::config::{Identity, ZenohConfig};
use crate::runner::Sink;

/// A Zenoh operation failed.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {context}: {message}")]
pub struct PublishError {
    /// What was being done.
    pub context: &'static str,
    /// What zenoh said.
    pub message: String,
}

impl From<sitetrack_common::ZenohConfigError> for PublishError {
    fn from(e: sitetrack_common::ZenohConfigError) -> Self {
        Self { context: "configuration", message: e.to_string() }
    }
}

pub(crate) fn zerr(context: &'static str) -> impl FnOnce(zenoh::Error) -> PublishError {
    move |e| PublishError { context, message: e.to_string() }
}

/// The open Zenoh session and this robot's publishers.
pub struct Publisher {
    session: zenoh::Session,
    tracks: AdvancedPublisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    safety: zenoh::pubsub::Publisher<'static>,
    token: zenoh::liveliness::LivelinessToken,
    run_token: zenoh::liveliness::LivelinessToken,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("tracks", &self.tracks.key_expr().as_str()).finish_non_exhaustive()
    }
}

impl Publisher {
    /// Opens the session and declares the publishers and the liveliness tokens (the
    /// robot's, and run `run_id`'s: the server keeps the older of two live runs).
    pub async fn open(config: &ZenohConfig, identity: &Identity, run_id: u64) -> Result<Self, PublishError> {
        let session = zenoh::open(config.to_zenoh()?).await.map_err(zerr("open session"))?;
        let tracks = session
            .declare_publisher(wire::keys::tracks(&identity.site, &identity.robot))
            .cache(CacheConfig::default().max_samples(config.cache_frames.max(1)))
            .sample_miss_detection(MissDetectionConfig::default().heartbeat(config.heartbeat()))
            .publisher_detection()
            .await
            .map_err(zerr("declare tracks publisher"))?;
        let status = session
            .declare_publisher(wire::keys::status(&identity.site, &identity.robot))
            .await
            .map_err(zerr("declare status publisher"))?;
        let safety = session
            .declare_publisher(wire::keys::safety(&identity.site, &identity.robot))
            .priority(zenoh::qos::Priority::InteractiveHigh)
            .express(true)
            .await
            .map_err(zerr("declare safety publisher"))?;
        let token = session
            .liveliness()
            .declare_token(wire::keys::liveliness(&identity.site, &identity.robot))
            .await
            .map_err(zerr("declare liveliness token"))?;
        let run_token = session
            .liveliness()
            .declare_token(wire::keys::run_liveliness(&identity.site, &identity.robot, run_id))
            .await
            .map_err(zerr("declare run liveliness token"))?;
        Ok(Self { session, tracks, status, safety, token, run_token })
    }

    /// The endpoints this session listens on, with their bound ports (none unless
    /// `zenoh.listen` names some).
    pub async fn endpoints(&self) -> Vec<String> {
        sitetrack_common::bound_endpoints(&self.session).await
    }

    /// Waits until a subscriber matches the tracks key, at most `timeout`; returns
    /// whether one did. For senders that start with a burst (a bag replay): frames sent
    /// before the route to the site server exists would reach only the cache.
    pub async fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let Ok(listener) = self.tracks.matching_listener().await else { return false };
        if self.tracks.matching_status().await.is_ok_and(|m| m.matching()) {
            return true;
        }
        let wait = async {
            while let Ok(status) = listener.recv_async().await {
                if status.matching() {
                    return true;
                }
            }
            false
        };
        tokio::time::timeout(timeout, wait).await.unwrap_or(false)
    }
}

impl Publisher {
    /// A sink for camera thumbnails (callable from the camera's thread): each is put on
    /// this robot's panorama key by a task of this runtime; while one is on its way, at
    /// most one more waits, the rest are dropped.
    pub async fn thumbnail_sink(&self, identity: &Identity) -> Result<crate::camera::ThumbnailSink, PublishError> {
        let publisher = self
            .session
            .declare_publisher(wire::keys::panorama(&identity.site, &identity.robot))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::Background)
            .await
            .map_err(zerr("declare panorama publisher"))?;
        let (tx, mut rx) = tokio::sync::mpsc::channel::<crate::camera::Thumbnail>(1);
        let (site, robot) = (identity.site.clone(), identity.robot.clone());
        tokio::spawn(async move {
            while let Some(t) = rx.recv().await {
                let message = wire::PanoramaThumbnail {
                    site_id: site.clone(),
                    robot_id: robot.clone(),
                    stamp_ns: t.stamp_ns,
                    width: t.width,
                    height: t.height,
                    jpeg: t.jpeg,
                    boxes: t
                        .boxes
                        .iter()
                        .take(wire::MAX_THUMBNAIL_BOXES)
                        .map(|b| {
                            let [top, bottom] = b.rows.unwrap_or([0.0, f64::from(t.height)]);
                            wire::ThumbnailBox { u_min: b.u_min, u_max: b.u_max, top, bottom, label: b.label, score: b.score }
                        })
                        .collect(),
                };
                if let Err(e) = publisher.put(message.encode()).await {
                    tracing::warn!("panorama thumbnail not sent: {e}");
                }
            }
        });
        Ok(Box::new(move |t| {
            let _ = tx.try_send(t);
        }))
    }
}

impl Sink for Publisher {
    async fn send_frame(&mut self, frame: &wire::TrackFrame) -> Result<(), PublishError> {
        self.tracks.put(frame.encode()).await.map_err(zerr("put tracks"))
    }

    async fn send_status(&mut self, status: &wire::RobotStatus) -> Result<(), PublishError> {
        self.status.put(status.encode()).await.map_err(zerr("put status"))
    }

    async fn send_safety(&mut self, state: &wire::SafetyState) -> Result<(), PublishError> {
        self.safety.put(state.encode()).await.map_err(zerr("put safety"))
    }

    /// Withdraws the liveliness token and closes the session.
    async fn close(self) -> Result<(), PublishError> {
        self.run_token.undeclare().await.map_err(zerr("undeclare run token"))?;
        self.token.undeclare().await.map_err(zerr("undeclare token"))?;
        drop(self.tracks);
        drop(self.status);
        drop(self.safety);
        self.session.close().await.map_err(zerr("close session"))
    }
}
