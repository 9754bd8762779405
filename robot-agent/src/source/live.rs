//! The live ROS 2 source: the three topics through zenoh-bridge-ros2dds, into the same
//! [`Intake`] and pipeline as a bag.
//!
//! zenoh-bridge-ros2dds routes a ROS 2 topic `/a/b` to the Zenoh key `a/b`, under the
//! bridge's namespace when it has one (`namespace: /bot1` gives `bot1/a/b`); a sample's
//! payload is the message's CDR serialisation with its 4-byte encapsulation header.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use sitetrack_perception::{BoundingBox, Paired};
use tokio::sync::mpsc;

use super::Source;
use crate::camera::{CameraError, CameraWorker, ImageStage};
use crate::config::ZenohConfig;
use crate::publish::{PublishError, zerr};
use crate::ros::{Intake, RosConfig, Topic};

/// The Zenoh key zenoh-bridge-ros2dds gives `topic` under `namespace`.
pub fn bridge_key(namespace: &str, topic: &str) -> String {
    let (ns, t) = (namespace.trim_matches('/'), topic.trim_start_matches('/'));
    if ns.is_empty() { t.to_string() } else { format!("{ns}/{t}") }
}

/// What reaches the source's task: a topic's sample, or the camera thread's boxes.
#[derive(Debug)]
enum Incoming {
    Message(Topic, Vec<u8>),
    Camera(Result<(i64, Vec<BoundingBox>), CameraError>),
}

/// Every sample of the topics' keys into the intake; scans whose pose or detections never
/// come are paired after `max_wait_ms` of silence on all topics. Images go to the camera
/// thread, whose boxes come back through the same queue.
#[derive(Debug)]
pub struct LiveRosSource {
    session: zenoh::Session,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    rx: mpsc::Receiver<Incoming>,
    camera: Option<CameraWorker>,
    overflow: Arc<AtomicU64>,
    intake: Intake,
    idle: Duration,
    closed: bool,
    /// All topics were silent for `idle`: every queued scan is paired now.
    flushing: bool,
    warned: u64,
}

impl LiveRosSource {
    /// Opens the session to the bridge and subscribes to the topics' keys; with a
    /// camera stage (`[ros] image_topic`), starts its thread.
    pub async fn open(
        ros: &RosConfig,
        namespace: &str,
        bridge: &ZenohConfig,
        queue: usize,
        camera: Option<Box<dyn ImageStage>>,
    ) -> Result<Self, PublishError> {
        let session = zenoh::open(bridge.to_zenoh()?).await.map_err(zerr("open bridge session"))?;
        let (tx, rx) = mpsc::channel::<Incoming>(queue.max(1));
        let overflow = Arc::new(AtomicU64::new(0));
        let camera = match camera {
            Some(stage) => {
                let (tx, overflow) = (tx.clone(), overflow.clone());
                let worker = CameraWorker::spawn(stage, move |result| {
                    if tx.try_send(Incoming::Camera(result)).is_err() {
                        overflow.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .map_err(|e| PublishError { context: "start the camera thread", message: e.to_string() })?;
                Some(worker)
            }
            None => None,
        };
        let mut topics = vec![(Topic::Cloud, &ros.cloud_topic), (Topic::Pose, &ros.pose_topic)];
        topics.push(if camera.is_some() { (Topic::Image, &ros.image_topic) } else { (Topic::Detections, &ros.detections_topic) });
        let mut subscribers = Vec::new();
        for (topic, name) in topics {
            let key = bridge_key(namespace, name);
            let (tx, overflow) = (tx.clone(), overflow.clone());
            let images = camera.as_ref().map(CameraWorker::submitter);
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let payload = sample.payload().to_bytes().into_owned();
                    match (&images, topic) {
                        // Images go straight to the camera thread, the newest replacing
                        // one still waiting.
                        (Some(images), Topic::Image) => images.submit(None, payload),
                        // Never block Zenoh: a full queue drops the sample, counted.
                        _ => {
                            if tx.try_send(Incoming::Message(topic, payload)).is_err() {
                                overflow.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                })
                .await
                .map_err(|e| PublishError { context: "declare ROS 2 subscriber", message: format!("{key}: {e}") })?;
            tracing::info!(%key, "subscribed to the ROS 2 topic {name}");
            subscribers.push(sub);
        }
        Ok(Self {
            session,
            subscribers,
            rx,
            camera,
            overflow,
            intake: Intake::new(ros),
            idle: Duration::from_millis(ros.max_wait_ms),
            closed: false,
            flushing: false,
            warned: 0,
        })
    }

    fn take(&mut self, topic: Topic, payload: &[u8]) {
        if let Err(e) = self.intake.message(topic, None, payload) {
            self.warned += 1;
            if self.warned <= 10 || self.warned.is_power_of_two() {
                tracing::warn!("ROS 2 message skipped ({} so far): {e}", self.warned);
            }
        }
    }

    /// The session to the bridge (the ROS 2 outputs publish on it).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// What the intake took and dropped (with the camera thread's counts).
    pub fn intake(&mut self) -> &crate::ros::IntakeCounters {
        if let Some(w) = &self.camera {
            let (images, skipped, _) = w.counts();
            self.intake.camera_counts(images, skipped);
        }
        self.intake.counters()
    }

    /// Undeclares the subscribers and closes the session, logging what was received.
    pub async fn close(mut self) {
        let camera_busy_ms = self.camera.as_ref().map_or(0, |w| w.counts().2);
        let i = *self.intake();
        let p = self.intake.pairing();
        tracing::info!(
            scans = p.scans,
            paired = p.paired,
            dropped = p.dropped(),
            bad_messages = i.bad(),
            images = i.camera.images,
            images_skipped = i.camera.images_skipped,
            images_detected = i.camera.detected,
            camera_busy_ms,
            queue_overflow = self.overflow.load(Ordering::Relaxed),
            "ROS 2 source stopped"
        );
        drop(self.subscribers);
        // The camera thread ends after the image it is on.
        if let Some(w) = self.camera.take() {
            let _ = tokio::task::spawn_blocking(move || drop(w)).await;
        }
        let _ = self.session.close().await;
    }
}

impl Source for LiveRosSource {
    async fn next(&mut self) -> Option<Paired> {
        loop {
            if let Some(p) = self.intake.next(self.closed || self.flushing) {
                return Some(p);
            }
            self.flushing = false;
            if self.closed {
                return None;
            }
            // Both branches are cancel-safe: a message is taken only once received.
            tokio::select! {
                m = self.rx.recv() => match m {
                    Some(Incoming::Message(topic, payload)) => self.take(topic, &payload),
                    Some(Incoming::Camera(result)) => {
                        if let Err(e) = &result {
                            self.warned += 1;
                            if self.warned <= 10 || self.warned.is_power_of_two() {
                                tracing::warn!("image skipped ({} so far): {e}", self.warned);
                            }
                        }
                        self.intake.camera_result(result);
                    }
                    None => self.closed = true,
                },
                // All topics silent: pair what is queued with what has come.
                _ = tokio::time::sleep(self.idle) => self.flushing = true,
            }
        }
    }

    fn dropped(&self) -> u64 {
        let skipped = self.camera.as_ref().map_or(0, |w| w.counts().1);
        self.intake.dropped() + self.overflow.load(Ordering::Relaxed) + skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bridge_keys_drop_the_leading_slash_under_the_namespace() {
        assert_eq!(bridge_key("", "/cloud_registered"), "cloud_registered");
        assert_eq!(bridge_key("/", "/Odometry"), "Odometry");
        assert_eq!(bridge_key("/bot1", "/detections"), "bot1/detections");
        assert_eq!(bridge_key("bot1/", "/a/b"), "bot1/a/b");
    }
}
