//! The live ROS 2 source: the three topics through zenoh-bridge-ros2dds, into the same
//! [`Intake`] and pipeline as a bag.
//!
//! zenoh-bridge-ros2dds routes a ROS 2 topic `/a/b` to the Zenoh key `a/b`, under the
//! bridge's namespace when it has one (`namespace: /bot1` gives `bot1/a/b`); a sample's
//! payload is the message's CDR serialisation with its 4-byte encapsulation header.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use sitetrack_perception::Paired;
use tokio::sync::mpsc;

use super::Source;
use crate::config::ZenohConfig;
use crate::publish::{PublishError, zerr};
use crate::ros::{Intake, RosConfig, Topic};

/// The Zenoh key zenoh-bridge-ros2dds gives `topic` under `namespace`.
pub fn bridge_key(namespace: &str, topic: &str) -> String {
    let (ns, t) = (namespace.trim_matches('/'), topic.trim_start_matches('/'));
    if ns.is_empty() { t.to_string() } else { format!("{ns}/{t}") }
}

/// Every sample of the three keys into the intake; scans whose pose or detections never
/// come are paired after `max_wait_ms` of silence on all topics.
#[derive(Debug)]
pub struct LiveRosSource {
    session: zenoh::Session,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    rx: mpsc::Receiver<(Topic, Vec<u8>)>,
    overflow: Arc<AtomicU64>,
    intake: Intake,
    idle: Duration,
    closed: bool,
    /// All topics were silent for `idle`: every queued scan is paired now.
    flushing: bool,
    warned: u64,
}

impl LiveRosSource {
    /// Opens the session to the bridge and subscribes to the three topics' keys.
    pub async fn open(ros: &RosConfig, namespace: &str, bridge: &ZenohConfig, queue: usize) -> Result<Self, PublishError> {
        let session = zenoh::open(bridge.to_zenoh()?).await.map_err(zerr("open bridge session"))?;
        let (tx, rx) = mpsc::channel::<(Topic, Vec<u8>)>(queue.max(1));
        let overflow = Arc::new(AtomicU64::new(0));
        let mut subscribers = Vec::new();
        for (topic, name) in [(Topic::Cloud, &ros.cloud_topic), (Topic::Pose, &ros.pose_topic), (Topic::Detections, &ros.detections_topic)]
        {
            let key = bridge_key(namespace, name);
            let (tx, overflow) = (tx.clone(), overflow.clone());
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    // Never block Zenoh: a full queue drops the sample, counted.
                    if tx.try_send((topic, sample.payload().to_bytes().into_owned())).is_err() {
                        overflow.fetch_add(1, Ordering::Relaxed);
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

    /// Undeclares the subscribers and closes the session, logging what was received.
    pub async fn close(self) {
        let (i, p) = (self.intake.counters(), self.intake.pairing());
        tracing::info!(
            scans = p.scans,
            paired = p.paired,
            dropped = p.dropped(),
            bad_messages = i.bad(),
            queue_overflow = self.overflow.load(Ordering::Relaxed),
            "ROS 2 source stopped"
        );
        drop(self.subscribers);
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
                    Some((topic, payload)) => self.take(topic, &payload),
                    None => self.closed = true,
                },
                // All topics silent: pair what is queued with what has come.
                _ = tokio::time::sleep(self.idle) => self.flushing = true,
            }
        }
    }

    fn dropped(&self) -> u64 {
        self.intake.dropped() + self.overflow.load(Ordering::Relaxed)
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
