//! robot-agent: onboard perception of sitetrack.
//!
//! Registered LiDAR points (SLAM map frame) -> occupancy grid with discounted returns
//! ([`grid`]) -> dynamic objects ([`cluster`]) -> labels from the upward fisheye
//! camera's panorama boxes by azimuth ([`fusion`]) -> modified Kalman tracker
//! ([`tracking`]). [`Pipeline`] runs one frame through all of them. [`sim`] simulates
//! the paper's bricklaying experiment with ground truth and [`eval`] scores both modes.
//! Algorithms take data and stamps; nothing here reads the wall clock.

pub mod assign;
pub mod cluster;
pub mod config;
pub mod fusion;
pub mod grid;
pub mod kalman;
pub mod tracking;

pub use config::{Mode, PipelineConfig};
pub mod pipeline;
pub mod sim;

pub use pipeline::{Counters, Frame, FrameError, FrameOutput, Pipeline};
pub mod agent;
pub mod eval;
pub mod plot;
pub mod publish;
pub mod ros;
