//! The site server's core, plain data in and out: [`Ingest`] (a TrackFrame's checks, the
//! site frame, seq/run/clock bookkeeping), [`SiteFusion`] (cross-robot association and
//! fusion), [`ProximityMonitor`] and [`ZoneMonitor`] (worker-robot and zone alerts) and [`Metrics`] (the counters).
//!
//! It links no Zenoh, async runtime, HTTP server or database (a test of the workspace
//! checks), so that it can be fuzzed and tested as it is; `site-server` adapts it to
//! Zenoh, SQLite and HTTP.

pub mod alerts;
pub mod calibration;
pub mod config;
pub mod fusion;
pub mod ingest;
pub mod metrics;
pub mod records;
pub mod zones;

pub use alerts::{Alert, AlertChange, AlertConfig, AlertKind, ProximityMonitor};
pub use calibration::{CalibrationConfig, Correction, OffsetEstimate, SiteCalibration};
pub use config::{BoundsConfig, Combine, IngestConfig, SiteFusionConfig};
pub use fusion::{Contribution, FusionOutput, SiteFusion, SiteTrack};
pub use ingest::{Accepted, Ingest, IngestSetup, Presence, RobotSafety, RobotView, TransformRefusal};
pub use metrics::{Metrics, Rejection};
pub use records::{FrameRecord, MergeRecord, ObservationRecord, ResumeState, RunTransformRecord, SafetyRecord};
pub use zones::{LocalTime, Shift, Weekday, Zone, ZoneConfig, ZoneKind, ZoneMonitor};

/// `d` in nanoseconds, as stamps are counted, saturating at `i64::MAX`.
pub fn nanos(d: std::time::Duration) -> i64 {
    i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)
}
