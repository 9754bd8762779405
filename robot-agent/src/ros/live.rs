//! The live ROS 2 source: the three topics through zenoh-bridge-ros2dds, into the same
//! [`Intake`] and pipeline as a bag, published like any other source.
//!
//! zenoh-bridge-ros2dds routes a ROS 2 topic `/a/b` to the Zenoh key `a/b`, under the
//! bridge's namespace when it has one (`namespace: /bot1` gives `bot1/a/b`); a sample's
//! payload is the message's CDR serialisation with its 4-byte encapsulation header.

use std::time::Duration;

use tokio::sync::mpsc;

use super::{Intake, RosConfig, Topic};
use crate::agent::{AgentError, RunSummary, Runner};
use crate::publish::{PublishError, ZenohConfig, zerr};

/// The Zenoh key zenoh-bridge-ros2dds gives `topic` under `namespace`.
pub fn bridge_key(namespace: &str, topic: &str) -> String {
    let (ns, t) = (namespace.trim_matches('/'), topic.trim_start_matches('/'));
    if ns.is_empty() { t.to_string() } else { format!("{ns}/{t}") }
}

/// Runs until `stop` resolves: every sample of the three keys into the intake, every
/// paired scan through the runner. Scans whose pose or detections never come are paired
/// after `max_wait_ms` of silence on all topics.
pub async fn run(
    mut runner: Runner,
    ros: &RosConfig,
    namespace: &str,
    bridge: &ZenohConfig,
    queue: usize,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, AgentError> {
    let session = zenoh::open(bridge.to_zenoh()?).await.map_err(zerr("open bridge session"))?;
    let (tx, mut rx) = mpsc::channel::<(Topic, Vec<u8>)>(queue.max(1));
    let overflow = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for (topic, name) in [(Topic::Cloud, &ros.cloud_topic), (Topic::Pose, &ros.pose_topic), (Topic::Detections, &ros.detections_topic)] {
        let key = bridge_key(namespace, name);
        let (tx, overflow) = (tx.clone(), overflow.clone());
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                // Never block Zenoh: a full queue drops the sample, counted.
                if tx.try_send((topic, sample.payload().to_bytes().into_owned())).is_err() {
                    overflow.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| PublishError { context: "declare ROS 2 subscriber", message: format!("{key}: {e}") })?;
        tracing::info!(%key, "subscribed to the ROS 2 topic {name}");
        subscribers.push(sub);
    }
    drop(tx);
    let mut intake = Intake::new(ros);
    let idle = Duration::from_millis(ros.max_wait_ms);
    let mut warned = 0u64;
    tokio::pin!(stop);
    loop {
        let flush = tokio::select! {
            biased;
            _ = &mut stop => break,
            m = rx.recv() => match m {
                Some((topic, payload)) => {
                    if let Err(e) = intake.message(topic, None, &payload) {
                        warned += 1;
                        if warned <= 10 || warned.is_power_of_two() {
                            tracing::warn!("ROS 2 message skipped ({warned} so far): {e}");
                        }
                    }
                    false
                }
                None => break,
            },
            // All topics silent: pair what is queued with what has come.
            _ = tokio::time::sleep(idle) => true,
        };
        runner
            .set_source_dropped(intake.counters().bad() + intake.pairing().dropped() + overflow.load(std::sync::atomic::Ordering::Relaxed));
        while let Some(p) = intake.next(flush) {
            let frame = p.frame();
            runner.handle(&frame).await;
        }
        runner.status_if_due().await;
    }
    while let Some(p) = intake.next(true) {
        let frame = p.frame();
        runner.handle(&frame).await;
    }
    let (i, p) = (intake.counters(), intake.pairing());
    tracing::info!(
        scans = p.scans,
        paired = p.paired,
        dropped = p.dropped(),
        bad_messages = i.bad(),
        queue_overflow = overflow.load(std::sync::atomic::Ordering::Relaxed),
        "ROS 2 source stopped"
    );
    drop(subscribers);
    let _ = session.close().await;
    runner.finish().await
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
