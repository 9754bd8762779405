//! The agent's configuration file (TOML): who the robot is, where frames come from, the
//! Zenoh session, the ROS 2 topics and the pipeline. `config/agent.toml` is the
//! commented default, `config/ros2.toml` a live ROS 2 robot's, `config/default.toml` the
//! pipeline's alone. Every field may be left out; unknown fields are an error so that a
//! typo does not fall back to a default silently.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use sitetrack_common::{SessionSettings, TlsFiles, ZenohConfigError, refuse_plain_tcp_off_loopback, session_config};
use sitetrack_perception::{ConfigError, PipelineConfig};
use sitetrack_proto as wire;
use sitetrack_sim::SimConfig;

use crate::camera::{DetectorConfig, ThumbnailConfig};
use crate::ros::RosConfig;

/// Who this robot is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentIdentity {
    /// Site id in the Zenoh keys, `[a-z0-9_-]{1,64}`.
    pub site_id: String,
    /// Robot id in the Zenoh keys, `[a-z0-9_-]{1,64}`.
    pub robot_id: String,
    /// Name of the SLAM map frame the tracks are given in.
    pub map_frame_id: String,
    /// Period of the RobotStatus messages, milliseconds (at least 100).
    pub status_period_ms: u64,
    /// Added to the agent's clock (the simulator's stamps, the run id, status timing),
    /// ms; 0 on a real robot. For tests and drills of a robot whose clock is wrong: the
    /// site server estimates the offset and works in its own time. (The ROS 2 source's
    /// stamps come from the messages.)
    pub clock_offset_ms: i64,
}

impl Default for AgentIdentity {
    fn default() -> Self {
        Self { site_id: "demo".into(), robot_id: "robot-1".into(), map_frame_id: "map".into(), status_period_ms: 1000, clock_offset_ms: 0 }
    }
}

impl AgentIdentity {
    /// `clock_offset_ms` in ns.
    pub fn clock_offset_ns(&self) -> i64 {
        self.clock_offset_ms.saturating_mul(1_000_000)
    }

    /// The status period as a duration (at least 100 ms).
    pub fn status_period(&self) -> Duration {
        Duration::from_millis(self.status_period_ms.max(100))
    }
}

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SourceConfig {
    /// The simulated bricklaying experiment.
    Sim {
        /// The simulation (boxed: the scene makes it the largest variant by far).
        #[serde(default)]
        sim: Box<SimConfig>,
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
        SourceConfig::Sim { sim: Box::new(SimConfig { duration_secs: 3600.0, ..SimConfig::default() }), realtime: true }
    }
}

/// The agent's Zenoh session and publishers.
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
    /// Mutual TLS (`[zenoh.tls]`: the site CA, this robot's certificate with CN = its
    /// robot id, and its key; from `site-server certs robot ID`). Needed for `tls/`
    /// endpoints; without it the endpoints must be plain TCP on loopback.
    pub tls: Option<TlsFiles>,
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
            tls: None,
        }
    }
}

impl ZenohConfig {
    /// The zenoh configuration of these settings.
    /// Plain TCP is refused off loopback (anyone on the network could read the tracks
    /// and publish as this robot), and `tls/` endpoints need `[zenoh.tls]`.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, ZenohConfigError> {
        let refuse = |key, message| Err(ZenohConfigError { key, message });
        if let Err(m) = refuse_plain_tcp_off_loopback("zenoh.connect", &self.connect) {
            return refuse("connect/endpoints", m);
        }
        if let Err(m) = refuse_plain_tcp_off_loopback("zenoh.listen", &self.listen) {
            return refuse("listen/endpoints", m);
        }
        match (&self.tls, self.connect.iter().chain(&self.listen).find(|e| e.starts_with("tls/"))) {
            (None, Some(e)) => return refuse("transport/link/tls", format!("{e:?} needs [zenoh.tls] (site-server certs robot ID)")),
            (Some(t), _) => t.check_readable().map_err(|message| ZenohConfigError { key: "transport/link/tls", message })?,
            (None, None) => {}
        }
        session_config(&SessionSettings {
            mode: &self.mode,
            connect: &self.connect,
            listen: &self.listen,
            multicast_scouting: self.multicast_scouting,
            reconnect_max: Some(Duration::from_millis(self.reconnect_max_ms)),
            tls: self.tls.as_ref(),
        })
    }

    /// The miss-detection heartbeat period (at least 10 ms).
    pub fn heartbeat(&self) -> Duration {
        Duration::from_millis(self.heartbeat_ms.max(10))
    }
}

/// The whole agent configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// Who the robot is.
    pub agent: AgentIdentity,
    /// Where frames come from.
    pub source: SourceConfig,
    /// The session to the site server.
    pub zenoh: ZenohConfig,
    /// ROS 2 topics, frames and pairing, for `replay` and the `ros2` source.
    pub ros: RosConfig,
    /// The perception pipeline.
    pub pipeline: PipelineConfig,
    /// The person detector run on the panoramas of `[ros] image_topic`.
    pub detector: DetectorConfig,
    /// The camera thumbnail sent to the site server (off by default).
    pub panorama_thumbnail: ThumbnailConfig,
}

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum AgentConfigError {
    /// Not TOML, or not these fields.
    #[error("cannot parse configuration: {0}")]
    Parse(String),
    /// An id that cannot be used in a key expression.
    #[error("{field} {value:?} must match [a-z0-9_-]{{1,64}}")]
    BadId {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
    },
    /// A pipeline value that cannot work.
    #[error(transparent)]
    Pipeline(#[from] ConfigError),
    /// A source or ROS 2 value that cannot work.
    #[error("{0}")]
    Source(String),
}

/// Who is publishing, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Identity {
    /// The site.
    pub site: wire::Id,
    /// The robot.
    pub robot: wire::Id,
    /// The SLAM map frame's name.
    pub map_frame_id: String,
}

/// Parses a pipeline configuration alone (`[grid]`, `[tracker]`, ... at the top level, as
/// `config/default.toml`); missing fields take their defaults.
pub fn pipeline_from_toml(text: &str) -> Result<PipelineConfig, AgentConfigError> {
    let config: PipelineConfig = toml::from_str(text).map_err(|e| AgentConfigError::Parse(e.to_string()))?;
    config.validate()?;
    Ok(config)
}

/// Parses a simulator configuration (`sim --sim-config`).
pub fn sim_from_toml(text: &str) -> Result<SimConfig, AgentConfigError> {
    let config: SimConfig = toml::from_str(text).map_err(|e| AgentConfigError::Parse(e.to_string()))?;
    config.validate().map_err(AgentConfigError::Source)?;
    Ok(config)
}

impl AgentConfig {
    /// Parses and validates a whole agent configuration.
    pub fn from_toml(text: &str) -> Result<Self, AgentConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| AgentConfigError::Parse(e.to_string()))?;
        c.identity()?;
        c.pipeline.validate()?;
        let mut sessions = vec![("zenoh", &c.zenoh)];
        if let SourceConfig::Ros2 { zenoh, .. } = &c.source {
            sessions.push(("source.zenoh", zenoh));
        }
        for (name, z) in sessions {
            refuse_plain_tcp_off_loopback(&format!("{name}.connect"), &z.connect).map_err(AgentConfigError::Source)?;
            refuse_plain_tcp_off_loopback(&format!("{name}.listen"), &z.listen).map_err(AgentConfigError::Source)?;
        }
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
        c.detector.validate().map_err(AgentConfigError::Source)?;
        c.panorama_thumbnail.validate().map_err(AgentConfigError::Source)?;
        // `[ros]` is read by the ros2 source and by `replay` whatever the source.
        let has_camera = !c.ros.image_topic.is_empty() || matches!(&c.source, SourceConfig::Sim { sim, .. } if sim.camera_render.enabled);
        if c.panorama_thumbnail.enabled && !has_camera {
            return Err(AgentConfigError::Source(
                "panorama_thumbnail.enabled needs a camera: [ros] image_topic (ros2 source, replay) or [source.sim.camera_render] enabled"
                    .into(),
            ));
        }
        if !c.ros.image_topic.is_empty() && (c.pipeline.camera.camera_info.is_none() || c.detector.model.is_none()) {
            return Err(AgentConfigError::Source(
                "ros.image_topic needs the fisheye's calibration (pipeline.camera.camera_info) and a model (detector.model)".into(),
            ));
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use sitetrack_perception::{CameraConfig, TrackerConfig};

    #[test]
    fn shipped_agent_configs_parse() {
        let c = AgentConfig::from_toml(include_str!("../config/agent.toml")).expect("agent.toml parses");
        assert_eq!(c.agent.robot_id, "robot-1");
        assert_eq!(c.pipeline, PipelineConfig::default());
        assert_eq!(c.zenoh, ZenohConfig::default());
        assert_eq!(c.ros, RosConfig::default());
        assert_eq!(c.detector, DetectorConfig::default());
        let with_images = "[ros]\nimage_topic = \"/fisheye/image_raw/compressed\"\n";
        let err = AgentConfig::from_toml(with_images).unwrap_err().to_string();
        assert!(err.contains("camera_info") && err.contains("detector.model"), "{err}");
        assert!(AgentConfig::from_toml("[ros]\nimage_topic = \"fisheye\"\n").is_err(), "not a topic name");
        assert!(AgentConfig::from_toml("[detector]\niou_threshold = 1.5\n").is_err());
        assert_eq!(c.panorama_thumbnail, ThumbnailConfig::default());
        let err = AgentConfig::from_toml("[panorama_thumbnail]\nenabled = true\n").unwrap_err().to_string();
        assert!(err.contains("needs a camera"), "{err}");
        let rendered = "[panorama_thumbnail]\nenabled = true\n[source]\nkind = \"sim\"\n[source.sim.camera_render]\nenabled = true\n";
        assert!(AgentConfig::from_toml(rendered).is_ok());
        let r = AgentConfig::from_toml(include_str!("../config/ros2.toml")).expect("ros2.toml parses");
        let SourceConfig::Ros2 { namespace, zenoh, .. } = &r.source else { panic!("a ros2 source") };
        assert_eq!(namespace, "/bot1");
        assert_eq!(zenoh.connect, ["tcp/127.0.0.1:7447"]);
        assert_eq!(r.pipeline.camera, CameraConfig::default());
        assert!(r.pipeline.grid.follow_robot && r.pipeline.grid.cells_x == 200, "FAST-LIO's map frame wants a following grid");
        assert!(AgentConfig::from_toml("[source]\nkind = \"ros2\"\nnamespace = \"/a b\"\n").is_err());
        assert!(AgentConfig::from_toml("[ros]\ncloud_topic = \"points\"\n").is_err());
        let err = AgentConfig::from_toml("[zenoh]\nconnect = [\"tcp/10.0.0.2:7447\"]\n").unwrap_err().to_string();
        assert!(err.contains("zenoh.connect"), "{err}");
        assert_eq!(r.zenoh.connect, ["tls/site-server.local:7447"]);
        assert!(r.zenoh.tls.is_some());
    }

    #[test]
    fn bad_ids_are_rejected() {
        let err = AgentConfig::from_toml("[agent]\nrobot_id = \"Robot 1\"\n").unwrap_err();
        assert!(err.to_string().contains("agent.robot_id"), "{err}");
    }

    #[test]
    fn shipped_default_pipeline_config_parses_to_the_defaults() {
        let parsed = pipeline_from_toml(include_str!("../config/default.toml")).expect("default.toml parses");
        assert_eq!(parsed, PipelineConfig::default());
    }

    #[test]
    fn shipped_paper_preset_parses_to_the_papers_tracker() {
        let parsed = pipeline_from_toml(include_str!("../config/paper.toml")).expect("paper.toml parses");
        assert_eq!(parsed, PipelineConfig::paper());
    }

    #[test]
    fn partial_pipeline_config_keeps_other_defaults() {
        let parsed = pipeline_from_toml("[grid]\ngamma = 0.8\n").expect("parses");
        assert_eq!(parsed.grid.gamma, 0.8);
        assert_eq!(parsed.tracker, TrackerConfig::default());
    }

    #[test]
    fn unknown_pipeline_field_and_bad_value_are_rejected() {
        assert!(matches!(pipeline_from_toml("[grid]\ngama = 0.8\n"), Err(AgentConfigError::Parse(_))));
        let err = pipeline_from_toml("[grid]\ngamma = 1.5\n").unwrap_err();
        assert!(err.to_string().contains("grid.gamma"), "{err}");
        for (bad, field) in [
            ("camera_sigma_bearing_deg = 0.0", "tracker.camera_sigma_bearing_deg"),
            ("occlusion_gap_m = -0.1", "tracker.occlusion_gap_m"),
            ("occlusion_velocity_s = 0.0", "tracker.occlusion_velocity_s"),
            ("occlusion_half_width_m = -1.0", "tracker.occlusion_half_width_m"),
            ("birth_clearance_m = -0.1", "tracker.birth_clearance_m"),
        ] {
            let err = pipeline_from_toml(&format!("[tracker]\n{bad}\n")).unwrap_err();
            assert!(err.to_string().contains(field), "{bad}: {err}");
        }
    }

    #[test]
    fn zenoh_config_is_built_from_settings() {
        let c = ZenohConfig { connect: vec!["tcp/127.0.0.1:1".into()], ..ZenohConfig::default() };
        assert!(c.to_zenoh().is_ok());
        let bad = ZenohConfig { mode: "satellite".into(), ..ZenohConfig::default() };
        assert!(bad.to_zenoh().is_err());
        let open = ZenohConfig { connect: vec!["tcp/10.0.0.2:7447".into()], ..ZenohConfig::default() };
        assert_eq!(open.to_zenoh().unwrap_err().key, "connect/endpoints");
        let no_files = ZenohConfig { connect: vec!["tls/10.0.0.2:7447".into()], ..ZenohConfig::default() };
        assert!(no_files.to_zenoh().unwrap_err().message.contains("[zenoh.tls]"));
    }
}
