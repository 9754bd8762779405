//! robot-agent: sitetrack's runtime on the robot.
//!
//! A [`Source`] ([`SimSource`], [`BagSource`], [`LiveRosSource`]) gives frames; a
//! [`Runner`] runs them through the perception pipeline (`sitetrack-perception`) and
//! hands the wire messages to a [`Sink`] (Zenoh's [`Publisher`], or [`NullSink`]);
//! [`drive`] is the loop between them and [`run`] the whole live agent of an
//! [`AgentConfig`]. The algorithms live in `sitetrack-perception`, the simulator in
//! `sitetrack-sim`; this crate holds the I/O, the clock and the tasks.

pub mod camera;
mod config;
#[cfg(feature = "onnx")]
pub mod detector;
mod publish;
mod ros;
mod ros_out;
mod runner;
mod source;

pub use config::{AgentConfig, AgentConfigError, AgentIdentity, Identity, SourceConfig, ZenohConfig, pipeline_from_toml, sim_from_toml};
pub use publish::{PublishError, Publisher};
pub use ros::{Intake, IntakeCounters, MessageError, PoseType, RosConfig, Topic};
pub use ros_out::{RosOutputs, WithRos, detections as ros_detections, diagnostics as ros_diagnostics};
pub use runner::{AgentError, NullSink, Pace, RunSummary, Runner, Sink, drive, pace, pose_to_wire, run, run_from, safety_to_wire, to_wire};
pub use source::{Bag, BagError, BagSource, Compression, LiveRosSource, MessageCounters, SimSource, Source, bridge_key};
