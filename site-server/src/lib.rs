//! site-server: collects the worker tracks of every robot of a site over Zenoh, puts
//! them in the site frame, fuses the same worker seen by several robots, stores the
//! history in SQLite and serves it (REST, live stream, Prometheus metrics).
//!
//! Plain parts: [`fusion`] (cross-robot association and covariance-weighted fusion),
//! [`ingest`] (validation, site frame, seq/gap bookkeeping), [`store`] (the [`Store`]
//! trait and SQLite). Adapters: [`api`] (axum), [`server`] (Zenoh, tasks), [`demo`].

pub mod alerts;
pub mod api;
pub mod config;
pub mod demo;
pub mod fusion;
pub mod ingest;
pub mod metrics;
pub mod server;
pub mod store;

pub use config::ServerConfig;
pub use server::Server;
pub use store::{SqliteStore, Store};
