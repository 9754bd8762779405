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
        let SourceConfig::Sim { sim, .. } = &c.source;
        sim.validate().map_err(AgentConfigError::Source)?;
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
    let mut pipeline = Pipeline::new(config.pipeline.clone())?;
    let SourceConfig::Sim { sim, realtime } = &config.source;
    let rate_hz = sim.rate_hz;
    let source = Simulator::new(sim.clone(), &config.pipeline.camera);
    let frames = source.frame_count();
    let run_id = start_ns.unwrap_or_else(now_ns).max(0) as u64;
    let mut publisher = Publisher::open(&config.zenoh, identity.clone(), run_id).await?;
    let start_ns = start_ns.unwrap_or_else(now_ns);
    let offset_ns = start_ns - sim.start_stamp_ns;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    // Frame k is due at wall time start + k / rate, as a sensor's would be: the frames
    // whose time passed while the session opened are never produced.
    let late_ns = (now_ns() - start_ns).max(0);
    let skipped = if *realtime { (late_ns as f64 * 1e-9 * rate_hz).floor() as usize } else { 0 };
    let first_due_ns = start_ns + (skipped as f64 / rate_hz * 1e9) as i64;
    let wait = Duration::from_nanos((first_due_ns - now_ns()).max(0) as u64);
    tracing::info!(site = %identity.site, robot = %identity.robot, frames, skipped, "agent publishing");
    let mut summary = RunSummary::default();
    let mut ticker = tokio::time::interval_at(tokio::time::Instant::now() + wait, period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let status_period = Duration::from_millis(config.agent.status_period_ms.max(100));
    let mut last_status = Instant::now();
    let (mut period_frames, mut period_total_ms, mut period_max_ms) = (0u64, 0.0f64, 0.0f64);
    let mut last_pose = nalgebra::Isometry3::identity();
    tokio::pin!(stop);
    for f in source.skip(skipped) {
        let pace = async {
            if *realtime {
                ticker.tick().await;
            } else {
                tokio::task::yield_now().await;
            }
        };
        tokio::select! {
            biased;
            _ = &mut stop => break,
            _ = pace => {}
        }
        // Behind schedule (a stall): frames whose time has passed are dropped, as a
        // sensor's would be, so the stamps of what is published stay true.
        if *realtime && i64::from(f.index) + 1 < ((now_ns() - start_ns) as f64 * 1e-9 * rate_hz) as i64 {
            summary.frames_skipped += 1;
            continue;
        }
        let stamp_ns = f.stamp_ns + offset_ns;
        let started = Instant::now();
        let frame = Frame { stamp_ns, map_from_lidar: &f.map_from_lidar, points_in_map: &f.points_in_map, boxes: Some(&f.boxes) };
        match pipeline.process(&frame) {
            Ok(out) => {
                let ms = started.elapsed().as_secs_f64() * 1e3;
                period_frames += 1;
                period_total_ms += ms;
                period_max_ms = period_max_ms.max(ms);
                last_pose = f.map_from_lidar;
                match publisher.publish_frame(stamp_ns, &f.map_from_lidar, &out.tracks).await {
                    Ok(_) => summary.frames_published += 1,
                    Err(e) => {
                        summary.publish_errors += 1;
                        tracing::warn!("{e}");
                    }
                }
            }
            Err(e) => {
                summary.frames_rejected += 1;
                tracing::warn!("frame {}: {e}", f.index);
            }
        }
        if last_status.elapsed() >= status_period {
            let elapsed = last_status.elapsed().as_secs_f64();
            let c = pipeline.counters();
            let status = wire::RobotStatus {
                site_id: identity.site.clone(),
                robot_id: identity.robot.clone(),
                stamp_ns,
                robot_pose: pose_to_wire(&last_pose),
                map_frame_id: identity.map_frame_id.clone(),
                frame_rate_hz: period_frames as f64 / elapsed,
                latencies: vec![wire::StageLatency {
                    stage: "pipeline".into(),
                    mean_ms: if period_frames > 0 { period_total_ms / period_frames as f64 } else { 0.0 },
                    max_ms: period_max_ms,
                }],
                counters: wire::InputCounters {
                    frames_processed: c.frames_processed,
                    frames_rejected: c.frames_rejected_empty + c.frames_rejected_pose + c.frames_rejected_stamp,
                    points_non_finite: c.points_non_finite,
                    points_out_of_band: c.points_out_of_band,
                    points_out_of_grid: c.points_out_of_grid,
                    boxes_invalid: c.boxes_invalid,
                    frames_dropped: summary.publish_errors + summary.frames_skipped,
                },
                agent_version: env!("CARGO_PKG_VERSION").into(),
                last_seq: publisher.next_seq().saturating_sub(1),
                run_id: publisher.run_id(),
            };
            match publisher.publish_status(&status).await {
                Ok(()) => summary.status_published += 1,
                Err(e) => tracing::warn!("{e}"),
            }
            last_status = Instant::now();
            (period_frames, period_total_ms, period_max_ms) = (0, 0.0, 0.0);
        }
    }
    publisher.close().await?;
    tracing::info!(?summary, "agent stopped");
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_agent_config_parses() {
        let c = AgentConfig::from_toml(include_str!("../config/agent.toml")).expect("agent.toml parses");
        assert_eq!(c.agent.robot_id, "robot-1");
        assert_eq!(c.pipeline, PipelineConfig::default());
        assert_eq!(c.zenoh, ZenohConfig::default());
    }

    #[test]
    fn bad_ids_are_rejected() {
        let err = AgentConfig::from_toml("[agent]\nrobot_id = \"Robot 1\"\n").unwrap_err();
        assert!(err.to_string().contains("agent.robot_id"), "{err}");
    }
}
