//! `robot-agent run`: a live source through the pipeline, published over Zenoh.
//!
//! The agent configuration (TOML) holds the robot's identity, the source, the Zenoh
//! session and the pipeline; `config/agent.toml` is the commented default. The only
//! source for now is the simulator, paced at the sensor rate with stamps from the
//! wall clock at start (the adapter's clock, passed into the frames).

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use sitetrack_proto as wire;

use crate::config::PipelineConfig;
use crate::pipeline::{Frame, Pipeline};
use crate::publish::{Identity, Publisher, ZenohConfig, pose_to_wire};
use crate::sim::{SimConfig, Simulator};

/// Who this robot is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentIdentity {
    pub site_id: String,
    pub robot_id: String,
    pub map_frame_id: String,
    /// Period of the RobotStatus messages, milliseconds.
    pub status_period_ms: u64,
}

impl Default for AgentIdentity {
    fn default() -> Self {
        Self { site_id: "demo".into(), robot_id: "robot-1".into(), map_frame_id: "map".into(), status_period_ms: 1000 }
    }
}

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SourceConfig {
    /// The simulated bricklaying experiment.
    Sim {
        #[serde(default)]
        sim: SimConfig,
        /// Pace frames at the sensor rate (false: as fast as possible).
        #[serde(default = "yes")]
        realtime: bool,
    },
    /// ROS 2 topics (`[ros]`) through zenoh-bridge-ros2dds: each topic is the Zenoh key
    /// of its name without the leading slash, under the bridge's namespace if it has one;
    /// payloads are CDR with their 4-byte encapsulation header.
    Ros2 {
        /// The bridge's ROS namespace (`""` or e.g. `"/bot1"`): the keys' prefix.
        #[serde(default)]
        namespace: String,
        /// The Zenoh session to the bridge (on the robot; it listens on 7447 by default).
        #[serde(default)]
        zenoh: ZenohConfig,
        /// Messages buffered between Zenoh and the pipeline; past this they are dropped
        /// and counted.
        #[serde(default = "default_queue")]
        queue_messages: usize,
    },
}

fn default_queue() -> usize {
    256
}

fn yes() -> bool {
    true
}

impl Default for SourceConfig {
    fn default() -> Self {
        SourceConfig::Sim { sim: SimConfig { duration_secs: 3600.0, ..SimConfig::default() }, realtime: true }
    }
}

/// The whole agent configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    pub agent: AgentIdentity,
    pub source: SourceConfig,
    pub zenoh: ZenohConfig,
    /// ROS 2 topics, frames and pairing, for `replay` and the `ros2` source.
    pub ros: crate::ros::RosConfig,
    pub pipeline: PipelineConfig,
}

/// Why the agent configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum AgentConfigError {
    #[error("cannot parse agent configuration: {0}")]
    Parse(String),
    #[error("{field} {value:?} must match [a-z0-9_-]{{1,64}}")]
    BadId { field: &'static str, value: String },
    #[error(transparent)]
    Pipeline(#[from] crate::config::ConfigError),
    #[error("{0}")]
    Source(String),
}

impl AgentConfig {
    pub fn from_toml(text: &str) -> Result<Self, AgentConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| AgentConfigError::Parse(e.to_string()))?;
        c.identity()?;
        c.pipeline.validate()?;
        match &c.source {
            SourceConfig::Sim { sim, .. } => sim.validate().map_err(AgentConfigError::Source)?,
            SourceConfig::Ros2 { namespace, queue_messages, .. } => {
                let ns = namespace.trim_matches('/');
                let valid =
                    ns.is_empty() || ns.split('/').all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
                if !valid {
                    return Err(AgentConfigError::Source(format!(
                        "source.namespace {namespace:?} is not a ROS namespace such as \"/bot1\""
                    )));
                }
                if *queue_messages == 0 {
                    return Err(AgentConfigError::Source("source.queue_messages must be positive".into()));
                }
            }
        }
        c.ros.validate().map_err(AgentConfigError::Source)?;
        Ok(c)
    }

    /// The validated identity.
    pub fn identity(&self) -> Result<Identity, AgentConfigError> {
        let bad = |field, value: &str| AgentConfigError::BadId { field, value: value.to_string() };
        Ok(Identity {
            site: wire::Id::parse(&self.agent.site_id).ok_or_else(|| bad("agent.site_id", &self.agent.site_id))?,
            robot: wire::Id::parse(&self.agent.robot_id).ok_or_else(|| bad("agent.robot_id", &self.agent.robot_id))?,
            map_frame_id: self.agent.map_frame_id.clone(),
        })
    }
}

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Config(#[from] AgentConfigError),
    #[error(transparent)]
    Pipeline(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Zenoh(#[from] crate::publish::PublishError),
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    pub frames_published: u64,
    pub frames_rejected: u64,
    pub publish_errors: u64,
    pub status_published: u64,
    /// Frames dropped because the agent fell behind the sensor's schedule.
    pub frames_skipped: u64,
}

fn now_ns() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

/// Runs the source until it ends or `stop` resolves, publishing every frame; the first
/// frame is stamped with the wall clock at start.
pub async fn run(config: &AgentConfig, stop: impl std::future::Future<Output = ()>) -> Result<RunSummary, AgentError> {
    run_from(config, None, stop).await
}

/// [`run`] with frame `k` of the simulator due and stamped at `start_ns + k / rate`
/// (ns since the UNIX epoch; `None`: when the Zenoh session is open), which is also the
/// run's id. Robots of one simulated scene share a start so they see the same workers
/// at the same stamps; frames already due when the session opens are skipped.
pub async fn run_from(
    config: &AgentConfig,
    start_ns: Option<i64>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, AgentError> {
    let identity = config.identity()?;
    let pipeline = Pipeline::new(config.pipeline.clone())?;
    let run_id = start_ns.unwrap_or_else(now_ns).max(0) as u64;
    let publisher = Publisher::open(&config.zenoh, identity.clone(), run_id).await?;
    let mut runner = Runner::new(pipeline, publisher, config.agent.status_period_ms);
    let (sim, realtime) = match &config.source {
        SourceConfig::Sim { sim, realtime } => (sim, realtime),
        SourceConfig::Ros2 { namespace, zenoh, queue_messages } => {
            return crate::ros::live::run(runner, &config.ros, namespace, zenoh, *queue_messages, stop).await;
        }
    };
    let rate_hz = sim.rate_hz;
    let source = Simulator::new(sim.clone(), &config.pipeline.camera);
    let frames = source.frame_count();
    let start_ns = start_ns.unwrap_or_else(now_ns);
    let offset_ns = start_ns - sim.start_stamp_ns;
    let period_ns = (1e9 / rate_hz) as i64;
    // Frame k is due at wall time start + k / rate, as a sensor's would be: the frames
    // whose time passed while the session opened are never produced.
    let late_ns = (now_ns() - start_ns).max(0);
    let skipped = if *realtime { (late_ns as f64 * 1e-9 * rate_hz).floor() as usize } else { 0 };
    tracing::info!(site = %identity.site, robot = %identity.robot, frames, skipped, "agent publishing");
    tokio::pin!(stop);
    for f in source.skip(skipped) {
        let stamp_ns = f.stamp_ns + offset_ns;
        if *realtime {
            match pace(stamp_ns, now_ns(), period_ns) {
                Pace::Late => {
                    runner.summary.frames_skipped += 1;
                    // Never hold the worker thread: a source slower than its own rate
                    // would otherwise skip frames here for ever without seeing `stop`.
                    tokio::select! {
                        biased;
                        _ = &mut stop => break,
                        _ = tokio::task::yield_now() => {}
                    }
                    continue;
                }
                Pace::WaitNs(ns) => {
                    tokio::select! {
                        biased;
                        _ = &mut stop => break,
                        _ = tokio::time::sleep(Duration::from_nanos(ns)) => {}
                    }
                }
            }
        } else {
            tokio::select! {
                biased;
                _ = &mut stop => break,
                _ = tokio::task::yield_now() => {}
            }
        }
        let frame = Frame { stamp_ns, ..f.frame() };
        runner.handle(&frame).await;
    }
    runner.finish().await
}

/// What to do with a frame of a paced source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// More than one period behind its due time: dropped, so what is published stays on
    /// the sensor's schedule with true stamps.
    Late,
    /// Wait this long (0: now), then process.
    WaitNs(u64),
}

/// The frame due at `due_ns`, at wall time `now_ns`, with the sensor's `period_ns`.
/// After a stall every frame whose time has passed is dropped at once, without waiting,
/// and the next one is processed on time.
pub fn pace(due_ns: i64, now_ns: i64, period_ns: i64) -> Pace {
    if now_ns.saturating_sub(due_ns) > period_ns { Pace::Late } else { Pace::WaitNs(due_ns.saturating_sub(now_ns).max(0) as u64) }
}

/// Frames through the pipeline to the publisher, with the periodic RobotStatus: the
/// part every source shares.
#[derive(Debug)]
pub struct Runner {
    pipeline: Pipeline,
    publisher: Publisher,
    status_period: Duration,
    last_status: Instant,
    period_frames: u64,
    period_total_ms: f64,
    period_max_ms: f64,
    last_pose: nalgebra::Isometry3<f64>,
    last_stamp_ns: i64,
    /// Input the source dropped before the pipeline saw it (bad messages, unpaired
    /// scans, a full queue), as the source last reported it.
    source_dropped: u64,
    pub summary: RunSummary,
}

impl Runner {
    pub fn new(pipeline: Pipeline, publisher: Publisher, status_period_ms: u64) -> Self {
        Self {
            pipeline,
            publisher,
            status_period: Duration::from_millis(status_period_ms.max(100)),
            last_status: Instant::now(),
            period_frames: 0,
            period_total_ms: 0.0,
            period_max_ms: 0.0,
            last_pose: nalgebra::Isometry3::identity(),
            last_stamp_ns: 0,
            source_dropped: 0,
            summary: RunSummary::default(),
        }
    }

    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// Runs one frame through the pipeline, publishes its tracks, and sends a status
    /// when one is due. Rejected frames and publish errors are counted and logged.
    /// Returns the pipeline's output, `None` for a rejected frame.
    pub async fn handle(&mut self, frame: &Frame<'_>) -> Option<crate::pipeline::FrameOutput> {
        let started = Instant::now();
        let output = match self.pipeline.process(frame) {
            Ok(out) => {
                let ms = started.elapsed().as_secs_f64() * 1e3;
                self.period_frames += 1;
                self.period_total_ms += ms;
                self.period_max_ms = self.period_max_ms.max(ms);
                self.last_pose = *frame.map_from_lidar;
                self.last_stamp_ns = frame.stamp_ns;
                match self.publisher.publish_frame(frame.stamp_ns, frame.map_from_lidar, &out.tracks).await {
                    Ok(_) => self.summary.frames_published += 1,
                    Err(e) => {
                        self.summary.publish_errors += 1;
                        tracing::warn!("{e}");
                    }
                }
                Some(out)
            }
            Err(e) => {
                self.summary.frames_rejected += 1;
                tracing::warn!("frame at {} ns: {e}", frame.stamp_ns);
                None
            }
        };
        self.status_if_due().await;
        output
    }

    /// What the source has dropped so far, for the status's `frames_dropped`.
    pub fn set_source_dropped(&mut self, dropped: u64) {
        self.source_dropped = dropped;
    }

    /// Sends a RobotStatus if its period has passed.
    pub async fn status_if_due(&mut self) {
        if self.last_status.elapsed() < self.status_period {
            return;
        }
        let elapsed = self.last_status.elapsed().as_secs_f64();
        let c = self.pipeline.counters();
        let status = wire::RobotStatus {
            site_id: self.publisher.identity().site.clone(),
            robot_id: self.publisher.identity().robot.clone(),
            stamp_ns: self.last_stamp_ns,
            robot_pose: pose_to_wire(&self.last_pose),
            map_frame_id: self.publisher.identity().map_frame_id.clone(),
            frame_rate_hz: self.period_frames as f64 / elapsed,
            latencies: vec![wire::StageLatency {
                stage: "pipeline".into(),
                mean_ms: if self.period_frames > 0 { self.period_total_ms / self.period_frames as f64 } else { 0.0 },
                max_ms: self.period_max_ms,
            }],
            counters: wire::InputCounters {
                frames_processed: c.frames_processed,
                frames_rejected: c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp,
                points_non_finite: c.points_non_finite,
                points_out_of_band: c.points_out_of_band,
                points_out_of_grid: c.points_out_of_grid,
                boxes_invalid: c.boxes_invalid,
                frames_dropped: self.summary.publish_errors + self.summary.frames_skipped + self.source_dropped,
            },
            agent_version: env!("CARGO_PKG_VERSION").into(),
            last_seq: self.publisher.next_seq().saturating_sub(1),
            run_id: self.publisher.run_id(),
        };
        match self.publisher.publish_status(&status).await {
            Ok(()) => self.summary.status_published += 1,
            Err(e) => tracing::warn!("{e}"),
        }
        self.last_status = Instant::now();
        (self.period_frames, self.period_total_ms, self.period_max_ms) = (0, 0.0, 0.0);
    }

    /// Closes the publisher (the liveliness token goes away).
    pub async fn finish(self) -> Result<RunSummary, AgentError> {
        self.publisher.close().await?;
        tracing::info!(summary = ?self.summary, "agent stopped");
        Ok(self.summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pace_drops_what_a_stall_missed_and_then_keeps_the_schedule() {
        let period = 100_000_000;
        assert_eq!(pace(1_000, 0, period), Pace::WaitNs(1_000));
        assert_eq!(pace(0, 50_000_000, period), Pace::WaitNs(0), "half a period late: still processed");
        assert_eq!(pace(0, 250_000_000, period), Pace::Late);
        // A 1 s stall at frame 5 of a 10 Hz source, then frames that take 10 ms: the frames
        // due during the stall are dropped, and every later frame is processed.
        let (mut now, mut processed, mut dropped) = (0i64, Vec::new(), 0);
        for k in 0..40i64 {
            match pace(k * period, now, period) {
                Pace::Late => dropped += 1,
                Pace::WaitNs(w) => {
                    now += w as i64 + 10_000_000 + if k == 5 { 1_000_000_000 } else { 0 };
                    processed.push(k);
                }
            }
        }
        assert_eq!(dropped, 9, "frames 6..=14, due while frame 5 took 1.01 s");
        assert!(processed.ends_with(&(15..40).collect::<Vec<_>>()), "{processed:?}");
    }

    #[test]
    fn shipped_agent_config_parses() {
        let c = AgentConfig::from_toml(include_str!("../config/agent.toml")).expect("agent.toml parses");
        assert_eq!(c.agent.robot_id, "robot-1");
        assert_eq!(c.pipeline, PipelineConfig::default());
        assert_eq!(c.zenoh, ZenohConfig::default());
        assert_eq!(c.ros, crate::ros::RosConfig::default());
        let r = AgentConfig::from_toml(include_str!("../config/ros2.toml")).expect("ros2.toml parses");
        let SourceConfig::Ros2 { namespace, zenoh, .. } = &r.source else { panic!("a ros2 source") };
        assert_eq!(namespace, "/bot1");
        assert_eq!(zenoh.connect, ["tcp/127.0.0.1:7447"]);
        assert_eq!(r.pipeline.camera, crate::config::CameraConfig::default());
        assert!(AgentConfig::from_toml("[source]\nkind = \"ros2\"\nnamespace = \"/a b\"\n").is_err());
        assert!(AgentConfig::from_toml("[ros]\ncloud_topic = \"points\"\n").is_err());
    }

    #[test]
    fn bad_ids_are_rejected() {
        let err = AgentConfig::from_toml("[agent]\nrobot_id = \"Robot 1\"\n").unwrap_err();
        assert!(err.to_string().contains("agent.robot_id"), "{err}");
    }
}
