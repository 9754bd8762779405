//! Typed server configuration (TOML), with the defaults of `config/server.toml`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::Isometry2;
use serde::{Deserialize, Serialize};
use sitetrack_common::TlsFiles;
use sitetrack_perception::PlanarPose;
use sitetrack_proto::Id;
pub use sitetrack_site::config::{IngestConfig, SiteFusionConfig};

/// The whole configuration of `site-server serve`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerConfig {
    /// The site this server aggregates: `[a-z0-9_-]{1,64}`.
    pub site_id: String,
    /// HTTP listen address of the REST API, live stream and dashboard.
    pub http_listen: String,
    /// Where the SQLite database lives (created if missing).
    pub data_dir: PathBuf,
    /// Stored frames and tracks older than this are deleted, hours (0: keep for ever).
    pub retention_hours: f64,
    /// Frames of robots missing from `[robots]` are rejected (false) or taken with an
    /// identity map->site transform (true).
    pub accept_unknown_robots: bool,
    /// Who may use the HTTP side, and its limits.
    pub http: HttpConfig,
    /// The Zenoh session.
    pub zenoh: ServerZenohConfig,
    /// Cross-robot fusion.
    pub fusion: SiteFusionConfig,
    /// The online estimate of the robots' map-to-site offsets.
    pub calibration: sitetrack_site::CalibrationConfig,
    /// Ingest bookkeeping.
    pub ingest: IngestConfig,
    /// The SQLite writer.
    pub store: StoreConfig,
    /// Proximity alerts.
    pub alerts: crate::alerts::AlertConfig,
    /// Zones (exclusion, caution, work areas; set over the API) and their schedules.
    pub zones: sitetrack_site::ZoneConfig,
    /// Outgoing webhooks for alert events.
    pub webhooks: WebhooksConfig,
    /// Shift and day reports (`/api/v1/reports`).
    pub reports: crate::reports::ReportConfig,
    /// Per robot: where its SLAM map frame sits in the site frame.
    pub robots: BTreeMap<String, RobotConfig>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            site_id: "demo".into(),
            http_listen: "127.0.0.1:8080".into(),
            data_dir: PathBuf::from("sitetrack-data"),
            retention_hours: 72.0,
            accept_unknown_robots: false,
            http: HttpConfig::default(),
            zenoh: ServerZenohConfig::default(),
            fusion: SiteFusionConfig::default(),
            calibration: sitetrack_site::CalibrationConfig::default(),
            ingest: IngestConfig::default(),
            store: StoreConfig::default(),
            alerts: crate::alerts::AlertConfig::default(),
            zones: sitetrack_site::ZoneConfig::default(),
            webhooks: WebhooksConfig::default(),
            reports: crate::reports::ReportConfig::default(),
            robots: BTreeMap::new(),
        }
    }
}

/// Access to, and limits of, the HTTP side (REST, live stream, dashboard, metrics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HttpConfig {
    /// Every route but `/api/v1/health`, `/api/v1/openapi.json` and the dashboard's files
    /// needs a bearer token (`site-server token create`). Off is allowed on a loopback
    /// bind only.
    pub require_tokens: bool,
    /// HTTPS with this certificate and key (PEM). A non-loopback bind needs it, unless
    /// `behind_proxy` says a TLS-terminating proxy sits in front.
    pub tls: Option<HttpTlsConfig>,
    /// A TLS-terminating reverse proxy forwards to this server (plain HTTP on its bind).
    pub behind_proxy: bool,
    /// Host names (without port) requests may name in their `Host` header; empty: the
    /// loopback names and the bind address only. A guard against DNS rebinding.
    pub allowed_hosts: Vec<String>,
    /// A connection that has not sent a request's headers within this is closed, ms.
    pub header_read_timeout_ms: u64,
    /// A request (other than the live stream and CSV export) answered within this or 503, ms.
    pub request_timeout_ms: u64,
    /// Open connections at most; more wait to be accepted.
    pub max_connections: usize,
    /// Live-stream clients at most; more get 503.
    pub max_stream_clients: usize,
    /// Rows one CSV export may hold; a range with more gets 400 (narrow it).
    pub export_max_rows: u64,
    /// Tokens are re-read from the store this often (a revoked token stops working
    /// within it), ms.
    pub tokens_reload_ms: u64,
    /// Positions a site plan (`PUT /api/v1/site/plan`) may hold over all its geometries
    /// (a JSON request body is at most 2 MB, about 50,000 positions anyway).
    pub plan_max_vertices: usize,
    /// How far from an online robot its LiDAR reliably finds a standing worker, metres:
    /// the dashboard shades the rest of the map "not monitored" (`/api/v1/health` says it).
    pub monitored_range_m: f64,
}

impl Default for HttpConfig {
    fn default() -> Self {
        Self {
            require_tokens: true,
            tls: None,
            behind_proxy: false,
            allowed_hosts: Vec::new(),
            header_read_timeout_ms: 10_000,
            request_timeout_ms: 30_000,
            max_connections: 1024,
            max_stream_clients: 64,
            export_max_rows: 5_000_000,
            tokens_reload_ms: 5_000,
            plan_max_vertices: 50_000,
            monitored_range_m: 8.0,
        }
    }
}

/// HTTPS material.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HttpTlsConfig {
    /// Certificate chain, PEM.
    pub certificate: PathBuf,
    /// Private key, PEM.
    pub private_key: PathBuf,
}

impl HttpConfig {
    /// `header_read_timeout_ms` as a duration.
    pub fn header_read_timeout(&self) -> Duration {
        Duration::from_millis(self.header_read_timeout_ms)
    }

    /// `request_timeout_ms` as a duration.
    pub fn request_timeout(&self) -> Duration {
        Duration::from_millis(self.request_timeout_ms)
    }

    /// `tokens_reload_ms` as a duration.
    pub fn tokens_reload(&self) -> Duration {
        Duration::from_millis(self.tokens_reload_ms)
    }

    /// Off loopback: tokens, and TLS or a proxy that terminates it.
    fn validate(&self, listen: &std::net::SocketAddr) -> Result<(), ConfigError> {
        let invalid = |m: &str| Err(ConfigError::Invalid(m.into()));
        if self.header_read_timeout_ms == 0 || self.request_timeout_ms == 0 || self.max_connections == 0 || self.max_stream_clients == 0 {
            return invalid("http timeouts and caps must be > 0");
        }
        if !(self.monitored_range_m.is_finite() && self.monitored_range_m > 0.0) || self.plan_max_vertices == 0 {
            return invalid("http.monitored_range_m and http.plan_max_vertices must be > 0");
        }
        if !listen.ip().is_loopback() {
            if !self.require_tokens {
                return invalid("http.require_tokens = false is allowed on a loopback http_listen only");
            }
            if self.tls.is_none() && !self.behind_proxy {
                return invalid("http_listen off loopback needs [http.tls] (or http.behind_proxy = true behind a TLS proxy)");
            }
            if listen.ip().is_unspecified() && self.allowed_hosts.is_empty() {
                return invalid("http_listen on every interface needs http.allowed_hosts: the names clients use to reach the server");
            }
        }
        Ok(())
    }
}

/// The server's Zenoh session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerZenohConfig {
    /// `peer` or `router` (robots connect to the server) or `client`.
    pub mode: String,
    /// Endpoints to listen on; robots connect here.
    pub listen: Vec<String>,
    /// Endpoints to connect to (a site router, say).
    pub connect: Vec<String>,
    /// Multicast scouting; off so only the endpoints above are used.
    pub multicast_scouting: bool,
    /// Zenoh drops messages larger than this, bytes (its own default is 1 GiB).
    pub max_message_bytes: u64,
    /// Mutual TLS (`site-server certs`): with it, `tls/` endpoints, and the access control
    /// generated from `[robots]` and `viewers` (default deny). Without it, plain TCP on
    /// loopback only.
    pub tls: Option<TlsFiles>,
    /// Certificate common names of viewers: sessions that may subscribe to the site's
    /// keys and publish nothing.
    pub viewers: Vec<String>,
}

impl Default for ServerZenohConfig {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: Vec::new(),
            multicast_scouting: false,
            max_message_bytes: 4 * 1024 * 1024,
            tls: None,
            viewers: Vec::new(),
        }
    }
}

impl ServerZenohConfig {
    /// The viewers' names, checked.
    pub fn viewer_ids(&self) -> Result<Vec<Id>, ConfigError> {
        self.viewers
            .iter()
            .map(|v| Id::parse(v).ok_or_else(|| ConfigError::BadId { field: "zenoh.viewers".into(), value: v.clone() }))
            .collect()
    }

    /// Plain TCP stays on loopback, `tls/` needs the TLS files, a viewer is not a robot.
    fn validate(&self, robots: &BTreeMap<String, RobotConfig>) -> Result<(), ConfigError> {
        sitetrack_common::refuse_plain_tcp_off_loopback("zenoh.listen", &self.listen).map_err(ConfigError::Invalid)?;
        sitetrack_common::refuse_plain_tcp_off_loopback("zenoh.connect", &self.connect).map_err(ConfigError::Invalid)?;
        let tls_endpoint = self.listen.iter().chain(&self.connect).find(|e| e.starts_with("tls/"));
        if let (Some(e), None) = (tls_endpoint, &self.tls) {
            return Err(ConfigError::Invalid(format!("zenoh: {e:?} needs [zenoh.tls] (site-server certs init)")));
        }
        for v in self.viewer_ids()? {
            if robots.contains_key(v.as_str()) {
                return Err(ConfigError::Invalid(format!("zenoh.viewers: {v} is also a robot")));
            }
        }
        Ok(())
    }
}

/// Outgoing webhooks: every alert event (`alert.started`, `alert.ended`,
/// `alert.acknowledged`, `alert.resolved`) is POSTed as JSON to each hook, signed, kept in
/// the store until delivered, retried with exponential back-off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WebhooksConfig {
    /// The receivers (none by default).
    pub hooks: Vec<WebhookConfig>,
    /// Attempts per event and hook before it is given up (logged, and marked so in the
    /// outbox).
    pub max_attempts: u32,
    /// The first retry waits this long; each next one twice as long, ms.
    pub backoff_initial_ms: u64,
    /// No wait between attempts is longer than this, ms.
    pub backoff_max_ms: u64,
    /// A delivery (connect, TLS, request, status line) taking longer fails, ms.
    pub timeout_ms: u64,
}

impl Default for WebhooksConfig {
    fn default() -> Self {
        Self { hooks: Vec::new(), max_attempts: 10, backoff_initial_ms: 1000, backoff_max_ms: 300_000, timeout_ms: 5000 }
    }
}

/// One webhook receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebhookConfig {
    /// Where events are POSTed: `https://host[:port]/path`, or `http://` to a loopback
    /// address only (an event names workers and places).
    pub url: String,
    /// A file holding the HMAC-SHA256 key (its bytes, trailing whitespace dropped): the
    /// `X-Sitetrack-Signature` header is `sha256=` and the hex HMAC of
    /// `{X-Sitetrack-Timestamp}.{body}`.
    pub secret_file: PathBuf,
    /// CA certificates (PEM) that https receivers are checked against; default the
    /// system's bundle (`/etc/ssl/certs/ca-certificates.crt`).
    #[serde(default)]
    pub ca_file: Option<PathBuf>,
}

impl WebhooksConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        if self.max_attempts == 0 || self.backoff_initial_ms == 0 || self.backoff_max_ms < self.backoff_initial_ms || self.timeout_ms == 0 {
            return Err(ConfigError::Invalid(
                "webhooks: max_attempts, backoff_initial_ms and timeout_ms must be > 0, backoff_max_ms >= backoff_initial_ms".into(),
            ));
        }
        for h in &self.hooks {
            crate::webhooks::Target::parse(&h.url).map_err(|e| ConfigError::Invalid(format!("webhooks.hooks url {:?}: {e}", h.url)))?;
        }
        Ok(())
    }
}

/// The SQLite writer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StoreConfig {
    /// Rows per transaction at most.
    pub batch_rows: usize,
    /// Batches waiting for the writer before ingest waits (back-pressure).
    pub queue_batches: usize,
    /// Below this much free space on the data directory's disk the server is not ready
    /// (`/api/v1/health/ready` 503), MB.
    pub min_free_mb: u64,
    /// A queue (ingest or writer) fuller than this fraction makes the server not ready.
    pub ready_queue_fraction: f64,
    /// The database is capped at this size, MB (0: no cap); past it writes wait as on a
    /// full disk.
    pub max_db_mb: u64,
    /// Size-based retention beside `retention_hours`: while the history takes more than
    /// this, MB, its oldest tenth is deleted (0: none). Below `max_db_mb` when both are
    /// set, so the cap is never reached by history alone.
    pub retention_max_mb: u64,
    /// How often retention (time and size) runs, ms.
    pub retention_check_ms: u64,
    /// A batch that fails for a transient reason (full, busy, I/O) is retried for this
    /// long before it is dropped and counted, ms.
    pub retry_ms: u64,
    /// SQLite's page cache per connection, MB.
    pub cache_mb: u64,
    /// The write-ahead log is checkpointed into the database once it holds this many
    /// pages (SQLite's `wal_autocheckpoint`, there 1000); fewer, larger checkpoints write
    /// a page the writer changed many times once.
    pub wal_checkpoint_pages: u32,
    /// Where the history is kept: `sqlite` (a file in `data_dir`) or `postgres`
    /// (`postgres_url`; many site servers may share one database).
    pub backend: StoreBackend,
    /// PostgreSQL's connection URL (`postgres://user@host:port/database`); its host must be
    /// loopback or a socket directory (the client speaks no TLS: reach a remote server
    /// through a local tunnel).
    pub postgres_url: String,
    /// A file holding the PostgreSQL password (better than in the URL); none: the URL's.
    pub postgres_password_file: Option<PathBuf>,
    /// PostgreSQL connections for reads (API, reports) at most, beside the writer's one.
    pub postgres_pool: usize,
}

/// Which store keeps the history.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StoreBackend {
    /// SQLite, one file per site server.
    Sqlite,
    /// PostgreSQL, partitioned by site and week.
    Postgres,
}

impl Default for StoreConfig {
    fn default() -> Self {
        Self {
            batch_rows: 20_000,
            queue_batches: 1024,
            min_free_mb: 256,
            ready_queue_fraction: 0.9,
            max_db_mb: 0,
            retention_max_mb: 0,
            retention_check_ms: 60_000,
            retry_ms: 600_000,
            cache_mb: 64,
            wal_checkpoint_pages: 10_000,
            backend: StoreBackend::Sqlite,
            postgres_url: String::new(),
            postgres_password_file: None,
            postgres_pool: 4,
        }
    }
}

impl StoreConfig {
    /// What the SQLite connections are opened with.
    pub fn sqlite_tuning(&self) -> crate::store::SqliteTuning {
        crate::store::SqliteTuning { cache_mb: self.cache_mb, wal_checkpoint_pages: self.wal_checkpoint_pages }
    }

    /// PostgreSQL's connection options (the password read from its file).
    pub fn postgres_options(&self) -> anyhow::Result<crate::pg_store::PgOptions> {
        let password = match &self.postgres_password_file {
            Some(f) => Some(
                std::fs::read_to_string(f)
                    .map_err(|e| anyhow::anyhow!("store.postgres_password_file {}: {e}", f.display()))?
                    .trim_end_matches(['\r', '\n'])
                    .to_string(),
            ),
            None => None,
        };
        Ok(crate::pg_store::PgOptions::parse(&self.postgres_url, password.as_deref(), self.postgres_pool)?)
    }

    /// Opens the configured store for `site` (SQLite in `data_dir`).
    pub fn open(&self, data_dir: &std::path::Path, site: &str) -> anyhow::Result<std::sync::Arc<dyn crate::store::Store>> {
        use anyhow::Context;
        Ok(match self.backend {
            StoreBackend::Sqlite => std::sync::Arc::new(
                crate::store::SqliteStore::open_tuned(data_dir, &self.sqlite_tuning())
                    .with_context(|| format!("store in {}", data_dir.display()))?,
            ),
            StoreBackend::Postgres => {
                let options = self.postgres_options()?;
                let store = crate::pg_store::blocking(|| crate::pg_store::PgStore::open(options, site))
                    .context("PostgreSQL store (store.postgres_url)")?;
                std::sync::Arc::new(store)
            }
        })
    }

    fn validate_backend(&self) -> Result<(), ConfigError> {
        if self.backend != StoreBackend::Postgres {
            return Ok(());
        }
        let invalid = |m: String| Err(ConfigError::Invalid(m));
        if self.postgres_pool == 0 {
            return invalid("store.postgres_pool must be > 0".into());
        }
        let config: postgres::Config = match self.postgres_url.parse() {
            Ok(c) => c,
            Err(e) => return invalid(format!("store.postgres_url: {e}")),
        };
        for host in config.get_hosts() {
            let ok = match host {
                postgres::config::Host::Tcp(h) => h == "localhost" || h.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback()),
                postgres::config::Host::Unix(_) => true,
            };
            if !ok {
                return invalid(format!(
                    "store.postgres_url host {host:?} is not loopback: the PostgreSQL client speaks no TLS, so reach a remote \
                     server through a local tunnel or socket"
                ));
            }
        }
        if config.get_hosts().is_empty() {
            return invalid("store.postgres_url names no host".into());
        }
        Ok(())
    }

    /// `retry_ms` as a duration.
    pub fn retry_for(&self) -> Duration {
        Duration::from_millis(self.retry_ms)
    }

    /// `retention_check_ms` as a duration (at least 10 ms).
    pub fn retention_check(&self) -> Duration {
        Duration::from_millis(self.retention_check_ms.max(10))
    }
}

/// One robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Pose of the robot's map frame in the site frame.
    pub site_from_map: PlanarPose,
}

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML, or not these fields.
    #[error("cannot parse server configuration: {0}")]
    Parse(String),
    /// An id that cannot be used in a key expression.
    #[error("{field} {value:?} must match [a-z0-9_-]{{1,64}}")]
    BadId {
        /// The field.
        field: String,
        /// Its value.
        value: String,
    },
    /// A value that cannot work.
    #[error("invalid server configuration: {0}")]
    Invalid(String),
}

impl ServerConfig {
    /// Parses and validates a configuration; missing fields take their defaults.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// The site id, checked.
    pub fn site(&self) -> Result<Id, ConfigError> {
        Id::parse(&self.site_id).ok_or_else(|| ConfigError::BadId { field: "site_id".into(), value: self.site_id.clone() })
    }

    /// Configured robots with their map->site transforms.
    pub fn robot_transforms(&self) -> Result<BTreeMap<Id, Isometry2<f64>>, ConfigError> {
        self.robots
            .iter()
            .map(|(name, r)| {
                let id = Id::parse(name).ok_or_else(|| ConfigError::BadId { field: format!("robots.{name}"), value: name.clone() })?;
                Ok((id, r.site_from_map.isometry2()))
            })
            .collect()
    }

    /// What the ingest of this configuration is made from.
    pub fn ingest_setup(&self) -> Result<sitetrack_site::IngestSetup, ConfigError> {
        Ok(sitetrack_site::IngestSetup {
            site: self.site()?,
            transforms: self.robot_transforms()?,
            accept_unknown: self.accept_unknown_robots,
            ingest: self.ingest.clone(),
            fusion: self.fusion.clone(),
            calibration: self.calibration.clone(),
        })
    }

    /// Rejects values the server cannot run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.site()?;
        self.robot_transforms()?;
        self.zenoh.validate(&self.robots)?;
        self.store.validate_backend()?;
        let finite_transforms = self.robots.values().all(|r| r.site_from_map.is_finite());
        let f = &self.fusion;
        let checks = [
            (finite_transforms, "robot transforms must be finite"),
            (self.retention_hours.is_finite() && self.retention_hours >= 0.0, "retention_hours must be >= 0"),
            (f.gate_m.is_finite() && f.gate_m > 0.0, "fusion.gate_m must be > 0"),
            (f.split_m.is_finite() && f.split_m >= f.gate_m, "fusion.split_m must be >= fusion.gate_m"),
            (f.rebind_m.is_finite() && (0.0..=f.split_m).contains(&f.rebind_m), "fusion.rebind_m must be in [0, fusion.split_m]"),
            (f.rebind_new_ms <= 60_000, "fusion.rebind_new_ms must be at most 60000"),
            (f.sensed_hold_ms <= 10_000, "fusion.sensed_hold_ms must be at most 10000"),
            (f.max_age_ms > 0, "fusion.max_age_ms must be > 0"),
            (f.person_min_share.is_finite() && (0.0..=1.0).contains(&f.person_min_share), "fusion.person_min_share must be in [0, 1]"),
            (f.merge_m.is_finite() && f.merge_m >= 0.0 && f.merge_m <= f.gate_m, "fusion.merge_m must be in [0, fusion.gate_m]"),
            (f.merge_outlier_m.is_finite() && (0.0..=10.0).contains(&f.merge_outlier_m), "fusion.merge_outlier_m must be in [0, 10]"),
            (f.regroup_m.is_finite() && (0.0..=10.0).contains(&f.regroup_m), "fusion.regroup_m must be in [0, 10]"),
            (f.regroup_min_robots >= 1, "fusion.regroup_min_robots must be >= 1"),
            (f.regroup_seen_twice <= 64, "fusion.regroup_seen_twice must be at most 64"),
            (f.regroup_motion_margin_mps.is_finite(), "fusion.regroup_motion_margin_mps must be finite"),
            (f.regroup_view_bias_m.is_finite() && f.regroup_view_bias_m.abs() <= 1.0, "fusion.regroup_view_bias_m must be in [-1, 1]"),
            (f.regroup_share.is_finite() && (0.0..=1.0).contains(&f.regroup_share), "fusion.regroup_share must be in [0, 1]"),
            (f.regroup_sep_m.is_finite() && f.regroup_sep_m >= 0.0, "fusion.regroup_sep_m must be >= 0"),
            (f.regroup_gain.is_finite() && (0.0..=1.0).contains(&f.regroup_gain), "fusion.regroup_gain must be in [0, 1]"),
            (f.release_m.is_finite() && (0.0..=10.0).contains(&f.release_m), "fusion.release_m must be in [0, 10]"),
            (f.coast_ms <= 60_000, "fusion.coast_ms must be at most 60000"),
            (f.resume_ms <= 600_000, "fusion.resume_ms must be at most 600000"),
            (f.unsupported_ms <= 60_000, "fusion.unsupported_ms must be at most 60000"),
            (
                f.contradict_range_m.is_finite()
                    && f.contradict_range_m >= 0.0
                    && f.contradict_clear_m.is_finite()
                    && f.contradict_clear_m >= 0.0
                    && f.contradict_robots <= 64,
                "fusion.contradict_range_m and fusion.contradict_clear_m must be >= 0, fusion.contradict_robots at most 64",
            ),
            (f.contradict_feeders <= 16, "fusion.contradict_feeders must be at most 16"),
            (f.apart_robots <= 64, "fusion.apart_robots must be at most 64"),
            (
                f.contradict_shadow_m.is_finite() && (0.0..=5.0).contains(&f.contradict_shadow_m),
                "fusion.contradict_shadow_m must be in [0, 5]",
            ),
            (f.gate_sigmas.is_finite() && f.gate_sigmas >= 0.0, "fusion.gate_sigmas must be >= 0"),
            (f.gate_floor_m.is_finite() && f.gate_floor_m > 0.0, "fusion.gate_floor_m must be > 0"),
            (
                self.ingest.max_frame_rate_hz.is_finite() && self.ingest.max_frame_rate_hz > 0.0 && self.ingest.clock_window_ms > 0,
                "ingest.max_frame_rate_hz and ingest.clock_window_ms must be > 0",
            ),
            (
                self.alerts.distance_m.is_finite() && self.alerts.distance_m > 0.0 && self.alerts.clear_margin_m >= 0.0,
                "alerts.distance_m must be > 0 and alerts.clear_margin_m >= 0",
            ),
            (
                self.ingest.queue_frames > 0 && self.store.queue_batches > 0 && self.store.batch_rows > 0,
                "queue and batch sizes must be > 0",
            ),
            (self.store.cache_mb > 0 && self.store.wal_checkpoint_pages > 0, "store.cache_mb and store.wal_checkpoint_pages must be > 0"),
            (
                self.store.max_db_mb == 0 || self.store.retention_max_mb < self.store.max_db_mb,
                "store.retention_max_mb must be below store.max_db_mb (else the cap stops writes first)",
            ),
            (self.http_listen.parse::<std::net::SocketAddr>().is_ok(), "http_listen must be an address such as 127.0.0.1:8080"),
            (self.zones.clear_margin_m.is_finite() && self.zones.clear_margin_m >= 0.0, "zones.clear_margin_m must be >= 0"),
            (
                [
                    self.reports.near_miss_m,
                    self.reports.gap_s,
                    self.reports.coverage_step_s,
                    self.reports.coverage_cell_m,
                    self.reports.max_range_hours,
                ]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0),
                "reports: near_miss_m, gap_s, coverage_step_s, coverage_cell_m and max_range_hours must be > 0",
            ),
        ];
        if let Some((_, reason)) = checks.iter().find(|(ok, _)| !ok) {
            return Err(ConfigError::Invalid((*reason).into()));
        }
        self.calibration.validate().map_err(ConfigError::Invalid)?;
        if let Some(a) = self.calibration.anchors.iter().find(|a| !self.robots.contains_key(*a)) {
            return Err(ConfigError::Invalid(format!("calibration.anchors: {a} is not a robot of [robots]")));
        }
        self.time_zone()?;
        self.webhooks.validate()?;
        let listen = self.http_listen.parse().map_err(|_| ConfigError::Invalid("http_listen".into()))?;
        self.http.validate(&listen)
    }

    /// The site's time zone (`zones.time_zone`), from the system's tz database or the
    /// bundled one.
    pub fn time_zone(&self) -> Result<jiff::tz::TimeZone, ConfigError> {
        jiff::tz::TimeZone::get(&self.zones.time_zone)
            .map_err(|e| ConfigError::Invalid(format!("zones.time_zone {:?} is not an IANA time zone: {e}", self.zones.time_zone)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_server_config_parses_to_the_defaults_plus_its_robots() {
        let c = ServerConfig::from_toml(include_str!("../config/server.toml")).expect("server.toml parses");
        let defaults = ServerConfig { robots: c.robots.clone(), ..ServerConfig::default() };
        assert_eq!(c, defaults);
        assert_eq!(c.robots.len(), 2);
        let t = c.robot_transforms().unwrap();
        let r2 = t[&Id::parse("robot-2").unwrap()];
        let p = r2 * nalgebra::Point2::new(1.0, 0.0);
        assert!((p.x - 7.0).abs() < 1e-9 && (p.y - 3.0).abs() < 1e-9, "{p}");
    }

    #[test]
    fn bad_values_are_rejected_with_their_name() {
        for (text, needle) in [
            ("site_id = \"Site A\"", "site_id"),
            ("[robots.\"Robot 1\"]", "robots.Robot 1"),
            ("[fusion]\ngate_m = -1.0", "gate_m"),
            ("[fusion]\ncontradict_range_m = -1.0", "contradict_range_m"),
            ("[fusion]\ncontradict_clear_m = nan", "contradict_clear_m"),
            ("[fusion]\ncontradict_shadow_m = -0.1", "contradict_shadow_m"),
            ("[fusion]\nrebind_m = 5.0", "rebind_m"),
            ("[fusion]\nrebind_new_ms = 100000", "rebind_new_ms"),
            ("[fusion]\nsensed_hold_ms = 20000", "sensed_hold_ms"),
            ("[fusion]\nrelease_m = -1.0", "release_m"),
            ("[fusion]\ncontradict_feeders = 100", "contradict_feeders"),
            ("[fusion]\napart_robots = 100", "apart_robots"),
            ("[fusion]\nperson_min_share = 1.5", "person_min_share"),
            ("[calibration]\nanchors = [\"Robot 1\"]", "anchors"),
            ("[calibration]\nanchors = [\"robot-9\"]", "not a robot of [robots]"),
            ("http_listen = \"localhost\"", "http_listen"),
            ("colour = 3", "unknown field"),
            ("[zenoh]\nlisten = [\"tcp/0.0.0.0:7447\"]", "zenoh.listen"),
            ("[zenoh]\nlisten = [\"tls/0.0.0.0:7447\"]", "[zenoh.tls]"),
            ("[zenoh]\nviewers = [\"robot-1\"]\n[robots.robot-1]", "also a robot"),
            ("http_listen = \"0.0.0.0:8080\"", "[http.tls]"),
            ("http_listen = \"0.0.0.0:8080\"\n[http]\nbehind_proxy = true", "allowed_hosts"),
            ("http_listen = \"0.0.0.0:8080\"\n[http]\nbehind_proxy = true\nrequire_tokens = false", "require_tokens"),
            ("[store]\nbackend = \"mysql\"", "unknown variant"),
            ("[store]\nbackend = \"postgres\"\npostgres_url = \"postgres://u@db.example.com/st\"", "not loopback"),
            ("[store]\nbackend = \"postgres\"\npostgres_url = \"postgres://u@10.0.0.5/st\"", "not loopback"),
            ("[store]\nbackend = \"postgres\"\npostgres_url = \"not a url ://\"", "store.postgres_url"),
            ("[store]\nbackend = \"postgres\"\npostgres_url = \"postgres://u@127.0.0.1/st\"\npostgres_pool = 0", "postgres_pool"),
        ] {
            let err = ServerConfig::from_toml(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }
}
