//! site-server: collects the worker tracks of every robot of a site over Zenoh, puts
//! them in the site frame, fuses the same worker seen by several robots, stores the
//! history in SQLite and serves it (REST, live stream, Prometheus metrics).
//!
//! Plain parts (from the `sitetrack-site` crate, which links no networking nor database):
//! [`SiteFusion`] (cross-robot association and covariance-weighted
//! fusion), [`Ingest`] (validation, site frame, seq/gap bookkeeping), [`Store`] (the
//! trait, and [`SqliteStore`]), [`ProximityMonitor`] and the zones' monitor. Adapters: [`api`] (axum),
//! [`Server`] (Zenoh, tasks) and, with the `demo` feature, [`demo`]. Identity: [`certs`]
//! (the site's PKI) and the Zenoh access control generated from the configuration.

mod acl;
pub mod api;
pub mod auth;
pub mod certs;
mod config;
#[cfg(feature = "demo")]
pub mod demo;
pub mod health;
mod http;
pub mod migrate;
mod pg_store;
pub mod plan;
pub mod reports;
mod server;
#[cfg(feature = "demo")]
pub mod site_eval;
mod store;
pub mod testing;
pub mod webhooks;

pub use config::{
    ConfigError, HttpConfig, HttpTlsConfig, IngestConfig, RobotConfig, ServerConfig, ServerZenohConfig, SiteFusionConfig, StoreBackend,
    StoreConfig, WebhookConfig, WebhooksConfig,
};
pub use pg_store::{PgOptions, PgStore};
pub use server::{Server, TracksEvent};
pub use sitetrack_site::{
    Accepted, Contribution, FusionOutput, Ingest, IngestSetup, Metrics, Presence, Rejection, RobotView, SiteFusion, SiteTrack,
};
pub use sitetrack_site::{Alert, AlertChange, AlertConfig, ProximityMonitor};
pub use sitetrack_site::{CalibrationConfig, OffsetEstimate};
pub use sitetrack_site::{alerts, calibration, fusion, ingest, metrics, zones};
pub use store::{
    ActionKind, AlertAction, AlertQuery, AlertState, FrameRecord, HistoryQuery, MuteRecord, ObservationRecord, Record, ResumeState,
    SqliteStore, SqliteTuning, Store, StoreError, StoreExtras, StoredAlert, StoredTrack, WebhookDelivery, WebhookOutcome, ZoneRecord,
};
