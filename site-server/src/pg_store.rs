//! PostgreSQL behind [`Store`]: the store for fleets of sites, where many site servers
//! write to one database and history is kept for months.
//!
//! - Every row carries its `site`; a store reads and writes only its own site's rows, so
//!   site servers sharing a database never see each other's rows.
//! - The time series (`frames`, `observations`, `site_tracks`, `safety`) are partitioned
//!   by site (`LIST`), then by week of their stamp (`RANGE`, weeks from Monday 00:00 UTC).
//!   A week's partition is made before the first write that needs it, under an advisory
//!   lock (two servers never race on the catalog); `store_partitions` lists them.
//! - Retention drops the site's whole weeks that are past it and deletes the rest of the
//!   boundary week; other sites' partitions are never touched. Size retention and the size
//!   cap count the site's partitions.
//! - Writes go in one transaction per batch, as binary `COPY`: frames into a staging table
//!   (a frame received twice is stored once: same robot, run and seq within a day of its
//!   stamp), then the new frames' observations and the site tracks straight into their
//!   tables.
//! - Schema versions in `schema_migrations`, applied in order under an advisory lock, in
//!   one transaction each; a database from a newer server is refused.
//! - One writer connection (the batching writer thread); reads through a pool of
//!   `pool_size` connections. A connection that broke is opened again on next use, and
//!   the writer's retry covers the outage (a lost connection is transient).
//!
//! The client is the synchronous `postgres` crate (it runs its own small runtime), so a
//! store method must not be called on an async runtime's worker thread: callers use
//! `spawn_blocking` or a thread of their own, as they do for SQLite.

use std::collections::{BTreeSet, HashSet};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use postgres::binary_copy::BinaryCopyInWriter;
use postgres::types::{ToSql, Type};
use postgres::{Client, NoTls, Row};
use sitetrack_proto::{Id, Label};

use crate::alerts::{Alert, AlertKind};
use crate::auth::{Scope, TokenRecord};
use crate::fusion::SiteTrack;
use crate::plan::{PlanImageRecord, PlanRecord};
use crate::store::{
    ActionKind, AlertAction, AlertQuery, AlertState, HistoryQuery, MuteRecord, Record, ResumeState, RunTransformRecord, SafetyRecord,
    Store, StoreError, StoredAlert, StoredPose, StoredTrack, WebhookDelivery, WebhookOutcome, ZoneRecord,
};

/// The tables partitioned by site and week.
const PARTITIONED: [&str; 4] = ["frames", "observations", "site_tracks", "safety"];
/// Advisory lock keys: schema migrations, and partition DDL.
const MIGRATION_LOCK: i64 = 0x5354_4d49_4752;
const PARTITION_LOCK: i64 = 0x5354_5041_5254;
const DAY_NS: i64 = 86_400_000_000_000;
const WEEK_NS: i64 = 7 * DAY_NS;
/// Week 0 starts Monday 1970-01-05 00:00 UTC.
const WEEK_ORIGIN_NS: i64 = 4 * DAY_NS;
/// A frame is the same frame again when its robot, run and seq match a stored one
/// within this of its stamp (its server-time stamp moves with the robot's clock offset).
const DUPLICATE_WINDOW_NS: i64 = DAY_NS;
/// The size cap is checked against the database at most this often.
const SIZE_CHECK: Duration = Duration::from_secs(5);

/// Schema migrations, in order; `schema_migrations` holds the versions applied. Append only.
const MIGRATIONS: [&str; 1] = [SCHEMA];

const SCHEMA: &str = "
CREATE TABLE sites (site TEXT PRIMARY KEY, n INTEGER NOT NULL UNIQUE);
CREATE SEQUENCE site_numbers;
CREATE TABLE store_partitions (
    tbl TEXT NOT NULL, site TEXT NOT NULL, week BIGINT NOT NULL, name TEXT NOT NULL, hi_ns BIGINT NOT NULL,
    PRIMARY KEY (tbl, site, week)
);
CREATE SEQUENCE site_track_rows;
CREATE TABLE frames (
    site TEXT NOT NULL, robot_id TEXT NOT NULL, run_id BIGINT NOT NULL, seq BIGINT NOT NULL,
    stamp_ns BIGINT NOT NULL, received_ns BIGINT NOT NULL, robot_stamp_ns BIGINT NOT NULL,
    x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, yaw DOUBLE PRECISION NOT NULL,
    tracks INTEGER NOT NULL, late BOOLEAN NOT NULL,
    PRIMARY KEY (site, robot_id, run_id, seq, stamp_ns)
) PARTITION BY LIST (site);
CREATE INDEX frames_by_stamp ON frames (site, stamp_ns);
CREATE TABLE observations (
    site TEXT NOT NULL, robot_id TEXT NOT NULL, run_id BIGINT NOT NULL, seq BIGINT NOT NULL, track_id BIGINT NOT NULL,
    stamp_ns BIGINT NOT NULL, site_track_id BIGINT, label TEXT NOT NULL, confidence DOUBLE PRECISION NOT NULL,
    x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, vx DOUBLE PRECISION NOT NULL, vy DOUBLE PRECISION NOT NULL,
    half_width DOUBLE PRECISION NOT NULL, state TEXT NOT NULL,
    cov_xx DOUBLE PRECISION NOT NULL, cov_xy DOUBLE PRECISION NOT NULL, cov_yy DOUBLE PRECISION NOT NULL,
    lidar BOOLEAN NOT NULL, camera BOOLEAN NOT NULL,
    PRIMARY KEY (site, robot_id, run_id, seq, track_id, stamp_ns)
) PARTITION BY LIST (site);
CREATE INDEX observations_by_stamp ON observations (site, stamp_ns);
CREATE TABLE site_tracks (
    site TEXT NOT NULL, row BIGINT NOT NULL DEFAULT nextval('site_track_rows'),
    track_id BIGINT NOT NULL, stamp_ns BIGINT NOT NULL, first_seen_ns BIGINT NOT NULL,
    label TEXT NOT NULL, confidence DOUBLE PRECISION NOT NULL,
    x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, vx DOUBLE PRECISION NOT NULL, vy DOUBLE PRECISION NOT NULL,
    cov_xx DOUBLE PRECISION NOT NULL, cov_xy DOUBLE PRECISION NOT NULL, cov_yy DOUBLE PRECISION NOT NULL,
    state TEXT NOT NULL, half_width DOUBLE PRECISION NOT NULL, robots TEXT[] NOT NULL,
    PRIMARY KEY (site, stamp_ns, row)
) PARTITION BY LIST (site);
CREATE INDEX site_tracks_by_track ON site_tracks (site, track_id, stamp_ns);
CREATE TABLE safety (
    site TEXT NOT NULL, robot_id TEXT NOT NULL, run_id BIGINT NOT NULL, seq BIGINT NOT NULL, stamp_ns BIGINT NOT NULL,
    level TEXT NOT NULL, reason TEXT NOT NULL, nearest_m DOUBLE PRECISION, speed_limit_mps DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (site, robot_id, run_id, seq, stamp_ns)
) PARTITION BY LIST (site);
CREATE INDEX safety_by_stamp ON safety (site, stamp_ns);
CREATE TABLE alerts (
    site TEXT NOT NULL, id TEXT NOT NULL, kind TEXT NOT NULL, track_id BIGINT NOT NULL, robot_id TEXT, zone_id TEXT,
    started_ns BIGINT NOT NULL, ended_ns BIGINT, min_distance_m DOUBLE PRECISION,
    x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, stamp_ns BIGINT NOT NULL, end_reason TEXT,
    PRIMARY KEY (site, id)
);
CREATE INDEX alerts_by_stamp ON alerts (site, stamp_ns);
CREATE INDEX alerts_open ON alerts (site) WHERE ended_ns IS NULL;
CREATE TABLE alert_actions (
    site TEXT NOT NULL, alert_id TEXT NOT NULL, action TEXT NOT NULL, user_name TEXT NOT NULL, comment TEXT NOT NULL,
    at_ns BIGINT NOT NULL,
    PRIMARY KEY (site, alert_id, action)
);
CREATE TABLE zones (site TEXT NOT NULL, id TEXT NOT NULL, spec TEXT NOT NULL, set_by TEXT NOT NULL, set_ns BIGINT NOT NULL,
    PRIMARY KEY (site, id));
CREATE TABLE zone_mutes (
    site TEXT NOT NULL, zone_id TEXT NOT NULL, from_ns BIGINT NOT NULL, until_ns BIGINT NOT NULL, user_name TEXT NOT NULL,
    comment TEXT NOT NULL,
    PRIMARY KEY (site, zone_id, from_ns)
);
CREATE TABLE webhook_outbox (
    site TEXT NOT NULL, event_id TEXT NOT NULL, url TEXT NOT NULL, body TEXT NOT NULL, created_ns BIGINT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0, next_ns BIGINT NOT NULL, delivered_ns BIGINT, given_up BOOLEAN NOT NULL DEFAULT false,
    last_error TEXT,
    PRIMARY KEY (site, event_id, url)
);
CREATE INDEX webhook_due ON webhook_outbox (site, next_ns) WHERE delivered_ns IS NULL AND NOT given_up;
CREATE TABLE site_plan (site TEXT PRIMARY KEY, geojson TEXT NOT NULL, set_by TEXT NOT NULL, set_ns BIGINT NOT NULL);
CREATE TABLE site_plan_image (
    site TEXT PRIMARY KEY, media_type TEXT NOT NULL, data BYTEA NOT NULL, width BIGINT NOT NULL, height BIGINT NOT NULL,
    points TEXT NOT NULL, set_by TEXT NOT NULL, set_ns BIGINT NOT NULL
);
CREATE TABLE run_transforms (
    site TEXT NOT NULL, robot_id TEXT NOT NULL, run_id BIGINT NOT NULL, set_ns BIGINT NOT NULL,
    x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, yaw DOUBLE PRECISION NOT NULL, set_by TEXT NOT NULL,
    PRIMARY KEY (site, robot_id, run_id, set_ns)
);
CREATE TABLE merges (site TEXT NOT NULL, merged BIGINT NOT NULL, into_id BIGINT NOT NULL, stamp_ns BIGINT NOT NULL,
    PRIMARY KEY (site, merged));
CREATE INDEX merges_by_into ON merges (site, into_id);
CREATE TABLE meta (site TEXT NOT NULL, key TEXT NOT NULL, value BIGINT NOT NULL, PRIMARY KEY (site, key));
CREATE TABLE tokens (
    site TEXT NOT NULL, id TEXT NOT NULL, user_name TEXT NOT NULL, sites TEXT NOT NULL, scopes TEXT NOT NULL,
    sha256 TEXT NOT NULL, created_ns BIGINT NOT NULL, revoked BOOLEAN NOT NULL DEFAULT false,
    PRIMARY KEY (site, id)
);
";

/// How to reach PostgreSQL (`[store]`'s `postgres_url`, `postgres_password_file`,
/// `postgres_pool`).
#[derive(Clone)]
pub struct PgOptions {
    /// The connection's parameters (URL or `key=value` string, as libpq takes them).
    pub config: postgres::Config,
    /// Read connections at most.
    pub pool_size: usize,
}

impl std::fmt::Debug for PgOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the password.
        f.debug_struct("PgOptions")
            .field("hosts", &self.config.get_hosts())
            .field("ports", &self.config.get_ports())
            .field("dbname", &self.config.get_dbname())
            .field("user", &self.config.get_user())
            .field("pool_size", &self.pool_size)
            .finish()
    }
}

impl PgOptions {
    /// Parses `url`; `password`, when given, replaces the URL's.
    pub fn parse(url: &str, password: Option<&str>, pool_size: usize) -> Result<Self, StoreError> {
        let mut config: postgres::Config = url.parse().map_err(StoreError::Postgres)?;
        if let Some(p) = password {
            config.password(p);
        }
        config.connect_timeout(Duration::from_secs(10));
        config.application_name("sitetrack site-server");
        Ok(Self { config, pool_size: pool_size.max(1) })
    }
}

/// Read connections: at most `size`, opened on demand, a broken one replaced.
struct Pool {
    options: PgOptions,
    idle: Mutex<(Vec<Client>, usize)>,
    freed: Condvar,
}

struct Pooled<'a> {
    pool: &'a Pool,
    client: Option<Client>,
}

impl Pool {
    fn get(&self) -> Result<Pooled<'_>, StoreError> {
        let mut g = self.idle.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            while let Some(c) = g.0.pop() {
                if !c.is_closed() {
                    return Ok(Pooled { pool: self, client: Some(c) });
                }
                g.1 -= 1;
            }
            if g.1 < self.options.pool_size {
                g.1 += 1;
                drop(g);
                return match connect(&self.options) {
                    Ok(c) => Ok(Pooled { pool: self, client: Some(c) }),
                    Err(e) => {
                        self.idle.lock().unwrap_or_else(|p| p.into_inner()).1 -= 1;
                        self.freed.notify_one();
                        Err(e)
                    }
                };
            }
            g = self.freed.wait(g).unwrap_or_else(|p| p.into_inner());
        }
    }
}

impl Drop for Pooled<'_> {
    fn drop(&mut self) {
        if let Some(c) = self.client.take() {
            let mut g = self.pool.idle.lock().unwrap_or_else(|p| p.into_inner());
            if c.is_closed() {
                g.1 -= 1;
            } else {
                g.0.push(c);
            }
            drop(g);
            self.pool.freed.notify_one();
        }
    }
}

impl std::ops::Deref for Pooled<'_> {
    type Target = Client;
    fn deref(&self) -> &Client {
        self.client.as_ref().expect("a pooled client is held until dropped")
    }
}

impl std::ops::DerefMut for Pooled<'_> {
    fn deref_mut(&mut self) -> &mut Client {
        self.client.as_mut().expect("a pooled client is held until dropped")
    }
}

fn connect(options: &PgOptions) -> Result<Client, StoreError> {
    let mut c = options.config.connect(NoTls)?;
    // The staging table of each batch's frames, emptied at each commit.
    c.batch_execute(
        "CREATE TEMP TABLE IF NOT EXISTS stage_frames (
            site TEXT NOT NULL, robot_id TEXT NOT NULL, run_id BIGINT NOT NULL, seq BIGINT NOT NULL,
            stamp_ns BIGINT NOT NULL, received_ns BIGINT NOT NULL, robot_stamp_ns BIGINT NOT NULL,
            x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL, yaw DOUBLE PRECISION NOT NULL,
            tracks INTEGER NOT NULL, late BOOLEAN NOT NULL
         ) ON COMMIT DELETE ROWS",
    )?;
    Ok(c)
}

/// The size cap, bytes, and when it was last checked with whether it was over.
#[derive(Debug, Default)]
struct SizeCap {
    max_bytes: Option<u64>,
    checked: Option<(Instant, bool)>,
}

/// PostgreSQL behind [`Store`], for one site.
pub struct PgStore {
    site: String,
    /// The site's number, in its partitions' names.
    site_n: i32,
    options: PgOptions,
    writer: Mutex<Option<Client>>,
    pool: std::sync::Arc<Pool>,
    /// A view of another site (reads only).
    read_only: bool,
    /// Week partitions known to exist, `(table, week)`.
    partitions: Mutex<HashSet<(&'static str, i64)>>,
    cap: Mutex<SizeCap>,
}

impl std::fmt::Debug for PgStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PgStore").field("site", &self.site).field("options", &self.options).finish_non_exhaustive()
    }
}

/// The week (index and `[lo, hi)` bounds in ns; `None`: unbounded) a stamp falls in.
fn week_of(stamp_ns: i64) -> i64 {
    stamp_ns.saturating_sub(WEEK_ORIGIN_NS).div_euclid(WEEK_NS)
}

fn week_bounds(week: i64) -> (Option<i64>, Option<i64>) {
    let lo = i128::from(week) * i128::from(WEEK_NS) + i128::from(WEEK_ORIGIN_NS);
    let hi = lo + i128::from(WEEK_NS);
    (i64::try_from(lo).ok(), i64::try_from(hi).ok())
}

fn partition_name(table: &str, site_n: i32, week: i64) -> String {
    if week < 0 { format!("{table}_s{site_n}_wm{}", week.unsigned_abs()) } else { format!("{table}_s{site_n}_w{week}") }
}

fn migrate(c: &mut Client) -> Result<(), StoreError> {
    let mut tx = c.transaction()?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, applied_at TIMESTAMPTZ NOT NULL DEFAULT now())",
    )?;
    let applied: i32 = tx.query_one("SELECT COALESCE(max(version), 0) FROM schema_migrations", &[])?.try_get(0)?;
    let applied = usize::try_from(applied).unwrap_or(0);
    if applied > MIGRATIONS.len() {
        return Err(StoreError::NewerSchema { found: applied as i64, known: MIGRATIONS.len() });
    }
    for (i, m) in MIGRATIONS.iter().enumerate().skip(applied) {
        tx.batch_execute(m)?;
        tx.execute("INSERT INTO schema_migrations (version) VALUES ($1)", &[&i32::try_from(i + 1).unwrap_or(i32::MAX)])?;
    }
    tx.commit()?;
    Ok(())
}

/// A column of a row, or a clear error (never a panic) when its type is not the expected.
fn col<'a, T: postgres::types::FromSql<'a>>(r: &'a Row, i: usize) -> Result<T, StoreError> {
    Ok(r.try_get(i)?)
}

fn id_from(s: &str, what: &'static str) -> Result<Id, StoreError> {
    Id::parse(s).ok_or(StoreError::Corrupt(what))
}

fn limit_of(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

const TRACK_COLUMNS: &str =
    "row, track_id, stamp_ns, first_seen_ns, label, confidence, x, y, vx, vy, cov_xx, cov_xy, cov_yy, state, half_width, robots";

fn track_row(r: &Row) -> Result<StoredTrack, StoreError> {
    let robots: Vec<String> = col(r, 15)?;
    Ok(StoredTrack {
        row: col(r, 0)?,
        track: SiteTrack {
            id: col::<i64>(r, 1)? as u64,
            stamp_ns: col(r, 2)?,
            first_seen_ns: col(r, 3)?,
            label: crate::store::parse_label(col(r, 4)?).ok_or(StoreError::Corrupt("site_tracks.label"))?,
            confidence: col::<f64>(r, 5)? as f32,
            position: nalgebra::Vector2::new(col(r, 6)?, col(r, 7)?),
            velocity: nalgebra::Vector2::new(col(r, 8)?, col(r, 9)?),
            covariance: nalgebra::Matrix2::new(col(r, 10)?, col(r, 11)?, col(r, 11)?, col(r, 12)?),
            state: crate::store::parse_state(col(r, 13)?).ok_or(StoreError::Corrupt("site_tracks.state"))?,
            half_width: col(r, 14)?,
            robots: robots.iter().map(|s| id_from(s, "site_tracks.robots")).collect::<Result<_, _>>()?,
        },
    })
}

const ALERT_COLUMNS: &str = "a.kind, a.track_id, a.robot_id, a.zone_id, a.started_ns, a.ended_ns, a.min_distance_m, a.x, a.y, a.end_reason,
    ack.user_name, ack.comment, ack.at_ns, res.user_name, res.comment, res.at_ns";

const ALERT_JOINS: &str = "LEFT JOIN alert_actions ack ON ack.site = a.site AND ack.alert_id = a.id AND ack.action = 'acknowledge'
    LEFT JOIN alert_actions res ON res.site = a.site AND res.alert_id = a.id AND res.action = 'resolve'";

fn alert_row(r: &Row) -> Result<StoredAlert, StoreError> {
    let opt_id = |i: usize, what| -> Result<Option<Id>, StoreError> { col::<Option<&str>>(r, i)?.map(|s| id_from(s, what)).transpose() };
    let action = |kind, i: usize| -> Result<Option<AlertAction>, StoreError> {
        Ok(match (col::<Option<String>>(r, i)?, col::<Option<String>>(r, i + 1)?, col::<Option<i64>>(r, i + 2)?) {
            (Some(user), Some(comment), Some(at_ns)) => Some(AlertAction { kind, user, comment, at_ns }),
            _ => None,
        })
    };
    Ok(StoredAlert {
        alert: Alert {
            kind: AlertKind::parse(col(r, 0)?).ok_or(StoreError::Corrupt("alerts.kind"))?,
            track_id: col::<i64>(r, 1)? as u64,
            robot_id: opt_id(2, "alerts.robot_id")?,
            zone_id: opt_id(3, "alerts.zone_id")?,
            started_ns: col(r, 4)?,
            ended_ns: col(r, 5)?,
            min_distance_m: col(r, 6)?,
            position: [col(r, 7)?, col(r, 8)?],
            end_reason: col(r, 9)?,
        },
        acknowledged: action(ActionKind::Acknowledge, 10)?,
        resolved: action(ActionKind::Resolve, 13)?,
    })
}

/// Binary COPY column types: `stage_frames`, `observations`, `site_tracks` (in the COPYs' column order).
#[rustfmt::skip]
const FRAME_TYPES: [Type; 12] = [
    Type::TEXT, Type::TEXT, Type::INT8, Type::INT8, Type::INT8, Type::INT8, Type::INT8,
    Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::INT4, Type::BOOL,
];
#[rustfmt::skip]
const OBSERVATION_TYPES: [Type; 20] = [
    Type::TEXT, Type::TEXT, Type::INT8, Type::INT8, Type::INT8, Type::INT8, Type::INT8, Type::TEXT,
    Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::TEXT,
    Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::BOOL, Type::BOOL,
];
#[rustfmt::skip]
const TRACK_TYPES: [Type; 16] = [
    Type::TEXT, Type::INT8, Type::INT8, Type::INT8, Type::TEXT, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8,
    Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::FLOAT8, Type::TEXT, Type::FLOAT8, Type::TEXT_ARRAY,
];

fn copy_track(w: &mut BinaryCopyInWriter<'_>, site: &str, t: &SiteTrack) -> Result<(), StoreError> {
    let robots: Vec<&str> = t.robots.iter().map(Id::as_str).collect();
    w.write(&[
        &site,
        &(t.id as i64),
        &t.stamp_ns,
        &t.first_seen_ns,
        &t.label.as_str(),
        &f64::from(t.confidence),
        &t.position.x,
        &t.position.y,
        &t.velocity.x,
        &t.velocity.y,
        &t.covariance[(0, 0)],
        &t.covariance[(0, 1)],
        &t.covariance[(1, 1)],
        &t.state.as_str(),
        &t.half_width,
        &robots,
    ])?;
    Ok(())
}

impl PgStore {
    /// Connects, brings the schema to the newest version and registers `site` (its
    /// partitions are made as its rows need them).
    pub fn open(options: PgOptions, site: &str) -> Result<Self, StoreError> {
        let mut writer = connect(&options)?;
        migrate(&mut writer)?;
        let site_n: i32 = {
            let mut tx = writer.transaction()?;
            tx.execute("SELECT pg_advisory_xact_lock($1)", &[&PARTITION_LOCK])?;
            tx.execute("INSERT INTO sites (site, n) VALUES ($1, nextval('site_numbers')) ON CONFLICT (site) DO NOTHING", &[&site])?;
            let n: i32 = tx.query_one("SELECT n FROM sites WHERE site = $1", &[&site])?.try_get(0)?;
            let lit = site.replace('\'', "''");
            for t in PARTITIONED {
                tx.batch_execute(&format!(
                    "CREATE TABLE IF NOT EXISTS {t}_s{n} PARTITION OF {t} FOR VALUES IN ('{lit}') PARTITION BY RANGE (stamp_ns)"
                ))?;
            }
            tx.commit()?;
            n
        };
        let known: HashSet<(&'static str, i64)> = writer
            .query("SELECT tbl, week FROM store_partitions WHERE site = $1", &[&site])?
            .iter()
            .filter_map(|r| {
                let tbl: &str = r.try_get(0).ok()?;
                Some((*PARTITIONED.iter().find(|t| **t == tbl)?, r.try_get(1).ok()?))
            })
            .collect();
        let pool = std::sync::Arc::new(Pool { options: options.clone(), idle: Mutex::new((Vec::new(), 0)), freed: Condvar::new() });
        Ok(Self {
            site: site.to_string(),
            site_n,
            options,
            writer: Mutex::new(Some(writer)),
            pool,
            read_only: false,
            partitions: Mutex::new(known),
            cap: Mutex::new(SizeCap::default()),
        })
    }

    /// The site this store reads and writes.
    pub fn site(&self) -> &str {
        &self.site
    }

    /// The writer connection, opened again if it broke.
    fn writer(&self) -> Result<WriterGuard<'_>, StoreError> {
        let mut g = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        if g.as_ref().is_none_or(Client::is_closed) {
            *g = None;
            *g = Some(connect(&self.options)?);
        }
        Ok(WriterGuard(g))
    }

    /// The week partitions `needs` that do not exist yet, made in one transaction under
    /// the partition lock (another server may be making its own).
    fn ensure_partitions(&self, c: &mut Client, needs: &BTreeSet<(&'static str, i64)>) -> Result<(), StoreError> {
        let missing: Vec<(&'static str, i64)> = {
            let known = self.partitions.lock().unwrap_or_else(|p| p.into_inner());
            needs.iter().filter(|k| !known.contains(k)).copied().collect()
        };
        if missing.is_empty() {
            return Ok(());
        }
        let mut tx = c.transaction()?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&PARTITION_LOCK])?;
        for &(table, week) in &missing {
            let name = partition_name(table, self.site_n, week);
            let (lo, hi) = week_bounds(week);
            let bound = |b: Option<i64>, unbounded: &str| b.map_or(unbounded.to_string(), |v| v.to_string());
            tx.batch_execute(&format!(
                "CREATE TABLE IF NOT EXISTS {name} PARTITION OF {table}_s{} FOR VALUES FROM ({}) TO ({})",
                self.site_n,
                bound(lo, "MINVALUE"),
                bound(hi, "MAXVALUE")
            ))?;
            tx.execute(
                "INSERT INTO store_partitions (tbl, site, week, name, hi_ns) VALUES ($1, $2, $3, $4, $5) ON CONFLICT DO NOTHING",
                &[&table, &self.site, &week, &name, &hi.unwrap_or(i64::MAX)],
            )?;
        }
        tx.commit()?;
        self.partitions.lock().unwrap_or_else(|p| p.into_inner()).extend(missing);
        Ok(())
    }

    /// Whether the size cap is set and passed (checked at most every [`SIZE_CHECK`]).
    fn over_cap(&self) -> Result<bool, StoreError> {
        let mut cap = self.cap.lock().unwrap_or_else(|p| p.into_inner());
        let Some(max) = cap.max_bytes else { return Ok(false) };
        if let Some((at, over)) = cap.checked
            && at.elapsed() < SIZE_CHECK
        {
            return Ok(over);
        }
        let over = self.used_bytes()? > max;
        cap.checked = Some((Instant::now(), over));
        Ok(over)
    }

    fn read<T: Send>(&self, f: impl FnOnce(&mut Client, &str) -> Result<T, StoreError> + Send) -> Result<T, StoreError> {
        blocking(|| {
            let mut c = self.pool.get()?;
            f(&mut c, &self.site)
        })
    }

    fn write<T: Send>(&self, f: impl FnOnce(&mut Client, &str) -> Result<T, StoreError> + Send) -> Result<T, StoreError> {
        if self.read_only {
            return Err(StoreError::ReadOnly(self.site.clone()));
        }
        blocking(|| {
            let mut w = self.writer()?;
            f(w.client(), &self.site)
        })
    }

    /// Drops this site's week partitions that end at or before `stamp_ns`; returns the
    /// rows they held (estimated from a sample for large ones).
    fn drop_weeks_before(&self, c: &mut Client, stamp_ns: i64) -> Result<u64, StoreError> {
        let old: Vec<(String, String, i64)> = c
            .query("SELECT tbl, name, week FROM store_partitions WHERE site = $1 AND hi_ns <= $2 ORDER BY week", &[&self.site, &stamp_ns])?
            .iter()
            .map(|r| Ok((col(r, 0)?, col(r, 1)?, col(r, 2)?)))
            .collect::<Result<_, StoreError>>()?;
        if old.is_empty() {
            return Ok(0);
        }
        let mut rows = 0u64;
        let mut tx = c.transaction()?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&PARTITION_LOCK])?;
        for (table, name, week) in &old {
            // Rows by the planner's count, fresh from a sample (a week can hold 10^8 rows:
            // counting them would stall the writer); exact for small partitions.
            tx.batch_execute(&format!("ANALYZE {name}"))?;
            let n: f32 = tx
                .query_opt("SELECT reltuples FROM pg_class WHERE oid = to_regclass($1)", &[name])?
                .map(|r| col(&r, 0))
                .transpose()?
                .unwrap_or(0.0);
            rows += n.max(0.0).round() as u64;
            tx.batch_execute(&format!("DROP TABLE IF EXISTS {name}"))?;
            tx.execute("DELETE FROM store_partitions WHERE tbl = $1 AND site = $2 AND week = $3", &[table, &self.site, week])?;
        }
        tx.commit()?;
        let mut known = self.partitions.lock().unwrap_or_else(|p| p.into_inner());
        known.retain(|(t, w)| !old.iter().any(|(ot, _, ow)| ot == t && ow == w));
        Ok(rows)
    }

    fn append_here(&self, records: &[Record]) -> Result<u64, StoreError> {
        if self.read_only {
            return Err(StoreError::ReadOnly(self.site.clone()));
        }
        if self.over_cap()? {
            return Err(StoreError::Full);
        }
        let site = self.site.as_str();
        let mut needs = BTreeSet::new();
        for r in records {
            match r {
                Record::Frame(f) => {
                    needs.insert(("frames", week_of(f.stamp_ns)));
                    if !f.observations.is_empty() {
                        needs.insert(("observations", week_of(f.stamp_ns)));
                    }
                    needs.extend(f.backfill.iter().map(|t| ("site_tracks", week_of(t.stamp_ns))));
                }
                Record::SiteTracks(ts) => needs.extend(ts.iter().map(|t| ("site_tracks", week_of(t.stamp_ns)))),
                Record::Safety(s) => {
                    needs.insert(("safety", week_of(s.stamp_ns)));
                }
                Record::Alert(_) | Record::RunTransform(_) | Record::Merge(_) => {}
            }
        }
        let mut w = self.writer()?;
        let c = w.client();
        self.ensure_partitions(c, &needs)?;
        let mut tx = c.transaction()?;
        let mut rows = 0u64;
        // Frames: each once (the first of the batch), staged, then only those not stored before.
        let mut seen = HashSet::new();
        let frames: Vec<_> = records
            .iter()
            .filter_map(|r| match r {
                Record::Frame(f) => Some(f),
                _ => None,
            })
            .filter(|f| seen.insert((f.robot_id.clone(), f.run_id, f.seq)))
            .collect();
        let mut fresh: HashSet<(String, i64, i64)> = HashSet::new();
        if !frames.is_empty() {
            let mut wr = BinaryCopyInWriter::new(
                tx.copy_in(
                    "COPY stage_frames (site, robot_id, run_id, seq, stamp_ns, received_ns, robot_stamp_ns, x, y, yaw, tracks, late)
                     FROM STDIN BINARY",
                )?,
                &FRAME_TYPES,
            );
            for f in &frames {
                wr.write(&[
                    &site,
                    &f.robot_id.as_str(),
                    &(f.run_id as i64),
                    &(f.seq as i64),
                    &f.stamp_ns,
                    &f.received_ns,
                    &f.robot_stamp_ns,
                    &f.pose_site[0],
                    &f.pose_site[1],
                    &f.pose_site[2],
                    &i32::try_from(f.observations.len()).unwrap_or(i32::MAX),
                    &f.late,
                ])?;
            }
            wr.finish()?;
            for r in tx.query(
                "INSERT INTO frames SELECT s.* FROM stage_frames s
                 WHERE NOT EXISTS (SELECT 1 FROM frames f WHERE f.site = s.site AND f.robot_id = s.robot_id AND f.run_id = s.run_id
                                   AND f.seq = s.seq AND f.stamp_ns BETWEEN s.stamp_ns - $1 AND s.stamp_ns + $1)
                 ON CONFLICT DO NOTHING RETURNING robot_id, run_id, seq",
                &[&DUPLICATE_WINDOW_NS],
            )? {
                fresh.insert((col(&r, 0)?, col(&r, 1)?, col(&r, 2)?));
            }
            rows += fresh.len() as u64;
        }
        let is_fresh = |f: &crate::store::FrameRecord| fresh.contains(&(f.robot_id.as_str().to_string(), f.run_id as i64, f.seq as i64));
        let new_frames: Vec<_> = frames.iter().filter(|f| is_fresh(f)).collect();
        if new_frames.iter().any(|f| !f.observations.is_empty()) {
            let mut wr = BinaryCopyInWriter::new(
                tx.copy_in(
                    "COPY observations (site, robot_id, run_id, seq, track_id, stamp_ns, site_track_id, label, confidence,
                     x, y, vx, vy, half_width, state, cov_xx, cov_xy, cov_yy, lidar, camera) FROM STDIN BINARY",
                )?,
                &OBSERVATION_TYPES,
            );
            for f in &new_frames {
                for o in &f.observations {
                    wr.write(&[
                        &site,
                        &f.robot_id.as_str(),
                        &(f.run_id as i64),
                        &(f.seq as i64),
                        &(o.track_id as i64),
                        &f.stamp_ns,
                        &o.site_track_id.map(|v| v as i64),
                        &o.label.as_str(),
                        &f64::from(o.confidence),
                        &o.position[0],
                        &o.position[1],
                        &o.velocity[0],
                        &o.velocity[1],
                        &o.half_width,
                        &o.state.as_str(),
                        &o.covariance[0],
                        &o.covariance[1],
                        &o.covariance[2],
                        &o.lidar,
                        &o.camera,
                    ])?;
                }
            }
            rows += wr.finish()?;
        }
        // Site tracks in the batch's order (a fresh frame's backfill where the frame is), with
        // row numbers taken in that order.
        // A frame twice in the batch gives its backfill once, as SQLite's does.
        let mut backfilled = HashSet::new();
        let tracks: Vec<&SiteTrack> = records
            .iter()
            .flat_map(|r| -> Box<dyn Iterator<Item = &SiteTrack> + '_> {
                match r {
                    Record::SiteTracks(ts) => Box::new(ts.iter()),
                    Record::Frame(f) if is_fresh(f) && backfilled.insert((f.robot_id.clone(), f.run_id, f.seq)) => {
                        Box::new(f.backfill.iter())
                    }
                    _ => Box::new(std::iter::empty()),
                }
            })
            .collect();
        if !tracks.is_empty() {
            // Row numbers from the column's default, taken row by row in COPY order.
            let mut wr = BinaryCopyInWriter::new(
                tx.copy_in(
                    "COPY site_tracks (site, track_id, stamp_ns, first_seen_ns, label, confidence, x, y, vx, vy,
                     cov_xx, cov_xy, cov_yy, state, half_width, robots) FROM STDIN BINARY",
                )?,
                &TRACK_TYPES,
            );
            for t in &tracks {
                copy_track(&mut wr, site, t)?;
            }
            rows += wr.finish()?;
        }
        let alert = tx.prepare(
            "INSERT INTO alerts (site, id, kind, track_id, robot_id, zone_id, started_ns, ended_ns, min_distance_m, x, y, stamp_ns, end_reason)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $7, $12)
             ON CONFLICT (site, id) DO UPDATE SET kind = excluded.kind, track_id = excluded.track_id, robot_id = excluded.robot_id,
               zone_id = excluded.zone_id, started_ns = excluded.started_ns, ended_ns = excluded.ended_ns,
               min_distance_m = excluded.min_distance_m, x = excluded.x, y = excluded.y, stamp_ns = excluded.stamp_ns,
               end_reason = excluded.end_reason",
        )?;
        for r in records {
            match r {
                Record::Alert(a) => {
                    let params: [&(dyn ToSql + Sync); 12] = [
                        &site,
                        &a.id(),
                        &a.kind.as_str(),
                        &(a.track_id as i64),
                        &a.robot_id.as_ref().map(Id::as_str),
                        &a.zone_id.as_ref().map(Id::as_str),
                        &a.started_ns,
                        &a.ended_ns,
                        &a.min_distance_m,
                        &a.position[0],
                        &a.position[1],
                        &a.end_reason,
                    ];
                    rows += tx.execute(&alert, &params)?;
                }
                Record::Safety(s) => {
                    rows += tx.execute(
                        "INSERT INTO safety (site, robot_id, run_id, seq, stamp_ns, level, reason, nearest_m, speed_limit_mps)
                         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT DO NOTHING",
                        &[
                            &site,
                            &s.robot_id.as_str(),
                            &(s.run_id as i64),
                            &(s.seq as i64),
                            &s.stamp_ns,
                            &s.level.as_str(),
                            &s.reason.as_str(),
                            &s.nearest_distance_m,
                            &s.speed_limit_mps,
                        ],
                    )?;
                }
                Record::RunTransform(t) => {
                    let [x, y, yaw] = t.site_from_map;
                    rows += tx.execute(
                        "INSERT INTO run_transforms (site, robot_id, run_id, set_ns, x, y, yaw, set_by) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
                         ON CONFLICT (site, robot_id, run_id, set_ns) DO UPDATE SET x = excluded.x, y = excluded.y, yaw = excluded.yaw,
                           set_by = excluded.set_by",
                        &[&site, &t.robot_id.as_str(), &(t.run_id as i64), &t.set_ns, &x, &y, &yaw, &t.set_by],
                    )?;
                }
                Record::Merge(m) => {
                    rows += tx.execute(
                        "INSERT INTO merges (site, merged, into_id, stamp_ns) VALUES ($1, $2, $3, $4)
                         ON CONFLICT (site, merged) DO UPDATE SET into_id = excluded.into_id, stamp_ns = excluded.stamp_ns",
                        &[&site, &(m.merged as i64), &(m.into as i64), &m.stamp_ns],
                    )?;
                }
                Record::Frame(_) | Record::SiteTracks(_) => {}
            }
        }
        tx.commit()?;
        Ok(rows)
    }
}

// A client closes through its own runtime, which cannot run on an async runtime's
// thread: the connections are closed where [`blocking`] runs them.
impl Drop for PgStore {
    fn drop(&mut self) {
        let writer = self.writer.lock().unwrap_or_else(|p| p.into_inner()).take();
        blocking(move || drop(writer));
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        let idle: Vec<Client> = std::mem::take(&mut self.idle.lock().unwrap_or_else(|p| p.into_inner()).0);
        blocking(move || drop(idle));
    }
}

struct WriterGuard<'a>(MutexGuard<'a, Option<Client>>);

impl WriterGuard<'_> {
    fn client(&mut self) -> &mut Client {
        self.0.as_mut().expect("the writer connection is opened before the guard is made")
    }
}

impl Store for PgStore {
    fn append(&self, records: &[Record]) -> Result<u64, StoreError> {
        blocking(|| self.append_here(records))
    }

    fn purge_before(&self, stamp_ns: i64) -> Result<u64, StoreError> {
        self.write(|c, site| {
            let mut n = self.drop_weeks_before(c, stamp_ns)?;
            for table in ["frames", "observations", "site_tracks", "alerts", "safety"] {
                n += c.execute(&format!("DELETE FROM {table} WHERE site = $1 AND stamp_ns < $2"), &[&site, &stamp_ns])?;
            }
            n += c.execute(
                "DELETE FROM alert_actions x WHERE site = $1 AND at_ns < $2
                 AND NOT EXISTS (SELECT 1 FROM alerts a WHERE a.site = x.site AND a.id = x.alert_id)",
                &[&site, &stamp_ns],
            )?;
            n += c.execute("DELETE FROM zone_mutes WHERE site = $1 AND until_ns < $2", &[&site, &stamp_ns])?;
            n += c.execute(
                "DELETE FROM webhook_outbox WHERE site = $1 AND created_ns < $2 AND (delivered_ns IS NOT NULL OR given_up)",
                &[&site, &stamp_ns],
            )?;
            Ok(n)
        })
    }

    fn used_bytes(&self) -> Result<u64, StoreError> {
        self.read(|c, site| {
            let n: i64 = c
                .query_one(
                    "SELECT COALESCE(sum(pg_total_relation_size(to_regclass(name)))::bigint, 0) FROM store_partitions WHERE site = $1",
                    &[&site],
                )?
                .try_get(0)?;
            Ok(u64::try_from(n).unwrap_or(0))
        })
    }

    /// PostgreSQL gives a deleted row's space back only to its own table, so size
    /// retention drops the site's oldest whole weeks (never its newest) until it fits.
    fn purge_to_size(&self, max_bytes: u64) -> Result<u64, StoreError> {
        let mut deleted = 0;
        for _ in 0..1024 {
            if self.used_bytes()? <= max_bytes {
                break;
            }
            let weeks: Vec<i64> = self.read(|c, site| {
                c.query("SELECT DISTINCT week FROM store_partitions WHERE site = $1 ORDER BY week", &[&site])?
                    .iter()
                    .map(|r| col(r, 0))
                    .collect()
            })?;
            let [oldest, _, ..] = weeks[..] else { break };
            let (_, hi) = week_bounds(oldest);
            let Some(hi) = hi else { break };
            deleted += self.purge_before(hi)?;
        }
        Ok(deleted)
    }

    fn history(&self, q: &HistoryQuery) -> Result<Vec<StoredTrack>, StoreError> {
        let (after_stamp, after_row) = q.after.unwrap_or((i64::MIN, i64::MIN));
        self.read(|c, site| {
            let rows = c.query(
                &format!(
                    "SELECT {TRACK_COLUMNS} FROM site_tracks
                     WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3 AND (stamp_ns, row) > ($4, $5)
                       AND ($6::text IS NULL OR $6 = ANY (robots)) AND ($7::text IS NULL OR label = $7)
                     ORDER BY stamp_ns, row LIMIT $8"
                ),
                &[
                    &site,
                    &q.from_ns,
                    &q.to_ns,
                    &after_stamp,
                    &after_row,
                    &q.robot.as_ref().map(Id::as_str),
                    &q.label.map(Label::as_str),
                    &limit_of(q.limit.saturating_add(1)),
                ],
            )?;
            rows.iter().map(track_row).collect()
        })
    }

    fn trajectory(&self, id: u64, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SiteTrack>, StoreError> {
        self.read(|c, site| {
            let rows = c.query(
                &format!(
                    "SELECT {TRACK_COLUMNS} FROM site_tracks WHERE site = $1 AND track_id = $2 AND stamp_ns >= $3 AND stamp_ns <= $4
                     ORDER BY stamp_ns, row LIMIT $5"
                ),
                &[&site, &(id as i64), &from_ns, &to_ns, &limit_of(limit)],
            )?;
            rows.iter().map(|r| track_row(r).map(|s| s.track)).collect()
        })
    }

    fn merges_of(&self, id: u64) -> Result<(Option<u64>, Vec<u64>), StoreError> {
        self.read(|c, site| {
            let mut into = None;
            let mut at = id;
            // Bounded, as in SQLite: a corrupt chain must not hang the reader.
            for _ in 0..64 {
                let next = c.query_opt("SELECT into_id FROM merges WHERE site = $1 AND merged = $2", &[&site, &(at as i64)])?;
                match next.map(|r| col::<i64>(&r, 0)).transpose()? {
                    Some(n) if n as u64 != at => {
                        at = n as u64;
                        into = Some(at);
                    }
                    _ => break,
                }
            }
            let from = c
                .query("SELECT merged FROM merges WHERE site = $1 AND into_id = $2 ORDER BY merged", &[&site, &(id as i64)])?
                .iter()
                .map(|r| col::<i64>(r, 0).map(|v| v as u64))
                .collect::<Result<_, _>>()?;
            Ok((into, from))
        })
    }

    fn frame_seqs(&self, robot: &Id) -> Result<Vec<(u64, u64)>, StoreError> {
        self.read(|c, site| {
            c.query("SELECT run_id, seq FROM frames WHERE site = $1 AND robot_id = $2 ORDER BY run_id, seq", &[&site, &robot.as_str()])?
                .iter()
                .map(|r| Ok((col::<i64>(r, 0)? as u64, col::<i64>(r, 1)? as u64)))
                .collect()
        })
    }

    fn resume_state(&self) -> Result<ResumeState, StoreError> {
        self.read(|c, site| {
            let max_track: Option<i64> = c.query_one("SELECT max(track_id) FROM site_tracks WHERE site = $1", &[&site])?.try_get(0)?;
            let robots = c
                .query(
                    "SELECT DISTINCT ON (robot_id) robot_id, run_id, seq FROM frames WHERE site = $1
                     ORDER BY robot_id, run_id DESC, seq DESC",
                    &[&site],
                )?
                .iter()
                .map(|r| Ok((col::<String>(r, 0)?, col::<i64>(r, 1)? as u64, col::<i64>(r, 2)? as u64)))
                .collect::<Result<Vec<_>, StoreError>>()?
                .into_iter()
                .filter_map(|(robot, run, seq)| Some((Id::parse(&robot)?, run, seq)))
                .collect();
            let reserved: Option<i64> = c
                .query_opt("SELECT value FROM meta WHERE site = $1 AND key = 'site_track_ids_reserved'", &[&site])?
                .map(|r| col(&r, 0))
                .transpose()?;
            let max_id = max_track.unwrap_or(0).max(reserved.unwrap_or(0)).max(0) as u64;
            let run_transforms = c
                .query(
                    "SELECT DISTINCT ON (robot_id) robot_id, run_id, x, y, yaw, set_by, set_ns FROM run_transforms WHERE site = $1
                     ORDER BY robot_id, set_ns DESC",
                    &[&site],
                )?
                .iter()
                .map(|r| {
                    Ok((
                        col::<String>(r, 0)?,
                        col::<i64>(r, 1)? as u64,
                        [col::<f64>(r, 2)?, col(r, 3)?, col(r, 4)?],
                        col::<String>(r, 5)?,
                        col::<i64>(r, 6)?,
                    ))
                })
                .collect::<Result<Vec<_>, StoreError>>()?
                .into_iter()
                .filter_map(|(robot, run_id, site_from_map, set_by, set_ns)| {
                    Some(RunTransformRecord { robot_id: Id::parse(&robot)?, run_id, site_from_map, set_by, set_ns })
                })
                .collect();
            Ok(ResumeState { max_site_track_id: max_id, robots, run_transforms })
        })
    }

    fn safety_changes(&self, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SafetyRecord>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT robot_id, run_id, seq, stamp_ns, level, reason, nearest_m, speed_limit_mps FROM safety
                 WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3 ORDER BY stamp_ns, robot_id LIMIT $4",
                &[&site, &from_ns, &to_ns, &limit_of(limit)],
            )?
            .iter()
            .map(|r| {
                Ok(SafetyRecord {
                    robot_id: id_from(col(r, 0)?, "safety.robot_id")?,
                    run_id: col::<i64>(r, 1)? as u64,
                    seq: col::<i64>(r, 2)? as u64,
                    stamp_ns: col(r, 3)?,
                    level: crate::store::parse_safety_level(col(r, 4)?).ok_or(StoreError::Corrupt("safety.level"))?,
                    reason: crate::store::parse_safety_reason(col(r, 5)?).ok_or(StoreError::Corrupt("safety.reason"))?,
                    nearest_distance_m: col(r, 6)?,
                    speed_limit_mps: col(r, 7)?,
                })
            })
            .collect()
        })
    }

    fn alerts(&self, q: &AlertQuery) -> Result<Vec<StoredAlert>, StoreError> {
        self.read(|c, site| {
            c.query(
                &format!(
                    "SELECT {ALERT_COLUMNS} FROM alerts a {ALERT_JOINS}
                     WHERE a.site = $1 AND a.started_ns <= $3 AND (a.ended_ns IS NULL OR a.ended_ns >= $2)
                       AND ($4::text IS NULL OR a.kind = $4) AND ($5::text IS NULL OR a.zone_id = $5)
                       AND ($6::text IS NULL OR a.robot_id = $6) AND ($7::bigint IS NULL OR a.track_id = $7)
                       AND ($8::text IS NULL OR ($8 = 'active' AND a.ended_ns IS NULL) OR ($8 = 'ended' AND a.ended_ns IS NOT NULL)
                            OR ($8 = 'open' AND ack.alert_id IS NULL AND res.alert_id IS NULL)
                            OR ($8 = 'acknowledged' AND ack.alert_id IS NOT NULL AND res.alert_id IS NULL)
                            OR ($8 = 'resolved' AND res.alert_id IS NOT NULL))
                     ORDER BY a.started_ns DESC, a.id LIMIT $9"
                ),
                &[
                    &site,
                    &q.from_ns,
                    &q.to_ns,
                    &q.kind.map(AlertKind::as_str),
                    &q.zone.as_ref().map(Id::as_str),
                    &q.robot.as_ref().map(Id::as_str),
                    &q.track.map(|t| t as i64),
                    &q.state.map(AlertState::as_str),
                    &limit_of(q.limit),
                ],
            )?
            .iter()
            .map(alert_row)
            .collect()
        })
    }

    fn alert(&self, id: &str) -> Result<Option<StoredAlert>, StoreError> {
        self.read(|c, site| {
            c.query_opt(&format!("SELECT {ALERT_COLUMNS} FROM alerts a {ALERT_JOINS} WHERE a.site = $1 AND a.id = $2"), &[&site, &id])?
                .as_ref()
                .map(alert_row)
                .transpose()
        })
    }

    fn put_alert_action(&self, alert_id: &str, a: &AlertAction) -> Result<bool, StoreError> {
        self.write(|c, site| {
            let n = c.execute(
                "INSERT INTO alert_actions (site, alert_id, action, user_name, comment, at_ns) VALUES ($1, $2, $3, $4, $5, $6)
                 ON CONFLICT DO NOTHING",
                &[&site, &alert_id, &a.kind.as_str(), &a.user, &a.comment, &a.at_ns],
            )?;
            Ok(n == 1)
        })
    }

    fn zones(&self) -> Result<Vec<ZoneRecord>, StoreError> {
        self.read(|c, site| {
            c.query("SELECT id, spec, set_by, set_ns FROM zones WHERE site = $1 ORDER BY id", &[&site])?
                .iter()
                .map(|r| Ok(ZoneRecord { id: id_from(col(r, 0)?, "zones.id")?, spec: col(r, 1)?, set_by: col(r, 2)?, set_ns: col(r, 3)? }))
                .collect()
        })
    }

    fn put_zone(&self, z: &ZoneRecord) -> Result<(), StoreError> {
        self.write(|c, site| {
            c.execute(
                "INSERT INTO zones (site, id, spec, set_by, set_ns) VALUES ($1, $2, $3, $4, $5)
                 ON CONFLICT (site, id) DO UPDATE SET spec = excluded.spec, set_by = excluded.set_by, set_ns = excluded.set_ns",
                &[&site, &z.id.as_str(), &z.spec, &z.set_by, &z.set_ns],
            )?;
            Ok(())
        })
    }

    fn delete_zone(&self, id: &Id) -> Result<bool, StoreError> {
        self.write(|c, site| Ok(c.execute("DELETE FROM zones WHERE site = $1 AND id = $2", &[&site, &id.as_str()])? == 1))
    }

    fn put_mute(&self, m: &MuteRecord) -> Result<(), StoreError> {
        self.write(|c, site| {
            c.execute(
                "INSERT INTO zone_mutes (site, zone_id, from_ns, until_ns, user_name, comment) VALUES ($1, $2, $3, $4, $5, $6)
                 ON CONFLICT (site, zone_id, from_ns) DO UPDATE SET until_ns = excluded.until_ns, user_name = excluded.user_name,
                   comment = excluded.comment",
                &[&site, &m.zone_id.as_str(), &m.from_ns, &m.until_ns, &m.user, &m.comment],
            )?;
            Ok(())
        })
    }

    fn mutes(&self) -> Result<Vec<MuteRecord>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT DISTINCT ON (zone_id) zone_id, from_ns, until_ns, user_name, comment FROM zone_mutes WHERE site = $1
                 ORDER BY zone_id, from_ns DESC",
                &[&site],
            )?
            .iter()
            .map(|r| {
                Ok(MuteRecord {
                    zone_id: id_from(col(r, 0)?, "zone_mutes.zone_id")?,
                    from_ns: col(r, 1)?,
                    until_ns: col(r, 2)?,
                    user: col(r, 3)?,
                    comment: col(r, 4)?,
                })
            })
            .collect()
        })
    }

    fn enqueue_webhooks(&self, events: &[(String, String)], urls: &[String], now_ns: i64) -> Result<u64, StoreError> {
        self.write(|c, site| {
            let mut tx = c.transaction()?;
            let add = tx.prepare(
                "INSERT INTO webhook_outbox (site, event_id, url, body, created_ns, next_ns) VALUES ($1, $2, $3, $4, $5, $5)
                 ON CONFLICT DO NOTHING",
            )?;
            let mut n = 0;
            for (id, body) in events {
                for url in urls {
                    n += tx.execute(&add, &[&site, id, url, body, &now_ns])?;
                }
            }
            tx.commit()?;
            Ok(n)
        })
    }

    fn due_webhooks(&self, now_ns: i64, limit: usize) -> Result<Vec<WebhookDelivery>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT event_id, url, body, attempts FROM webhook_outbox
                 WHERE site = $1 AND delivered_ns IS NULL AND NOT given_up AND next_ns <= $2 ORDER BY next_ns, created_ns LIMIT $3",
                &[&site, &now_ns, &limit_of(limit)],
            )?
            .iter()
            .map(|r| {
                Ok(WebhookDelivery {
                    event_id: col(r, 0)?,
                    url: col(r, 1)?,
                    body: col(r, 2)?,
                    attempts: u32::try_from(col::<i32>(r, 3)?).unwrap_or(0),
                })
            })
            .collect()
        })
    }

    fn webhook_attempt(&self, event_id: &str, url: &str, outcome: &WebhookOutcome) -> Result<(), StoreError> {
        let (sql, value, error): (&str, Option<i64>, Option<&str>) = match outcome {
            WebhookOutcome::Delivered { at_ns } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, delivered_ns = $4, last_error = $5
                 WHERE site = $1 AND event_id = $2 AND url = $3",
                Some(*at_ns),
                None,
            ),
            WebhookOutcome::Retry { next_ns, error } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, next_ns = $4, last_error = $5 WHERE site = $1 AND event_id = $2 AND url = $3",
                Some(*next_ns),
                Some(error),
            ),
            WebhookOutcome::GaveUp { error } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, given_up = true, delivered_ns = $4, last_error = $5
                 WHERE site = $1 AND event_id = $2 AND url = $3",
                None,
                Some(error),
            ),
        };
        self.write(|c, site| {
            c.execute(sql, &[&site, &event_id, &url, &value, &error])?;
            Ok(())
        })
    }

    fn person_updates(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::PersonUpdate>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT track_id, stamp_ns, x, y, vx, vy FROM site_tracks
                 WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3 AND label = 'person' ORDER BY track_id, stamp_ns, row",
                &[&site, &from_ns, &to_ns],
            )?
            .iter()
            .map(|r| {
                Ok(crate::reports::PersonUpdate {
                    track_id: col::<i64>(r, 0)? as u64,
                    stamp_ns: col(r, 1)?,
                    position: [col(r, 2)?, col(r, 3)?],
                    velocity: [col(r, 4)?, col(r, 5)?],
                })
            })
            .collect()
        })
    }

    fn robot_fixes(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::RobotFix>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT robot_id, stamp_ns, x, y FROM frames WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3
                 ORDER BY robot_id, stamp_ns, run_id, seq",
                &[&site, &from_ns, &to_ns],
            )?
            .iter()
            .map(|r| {
                Ok(crate::reports::RobotFix {
                    robot_id: id_from(col(r, 0)?, "frames.robot_id")?,
                    stamp_ns: col(r, 1)?,
                    position: [col(r, 2)?, col(r, 3)?],
                })
            })
            .collect()
        })
    }

    fn heatmap(&self, from_ns: i64, to_ns: i64, label: Option<Label>, cell_m: f64) -> Result<Vec<(i64, i64, u64)>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT floor(x / $4)::bigint AS ix, floor(y / $4)::bigint AS iy, count(*) FROM site_tracks
                 WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3 AND ($5::text IS NULL OR label = $5) GROUP BY 1, 2",
                &[&site, &from_ns, &to_ns, &cell_m, &label.map(Label::as_str)],
            )?
            .iter()
            .map(|r| Ok((col(r, 0)?, col(r, 1)?, col::<i64>(r, 2)? as u64)))
            .collect()
        })
    }

    fn history_count(&self, q: &HistoryQuery, cap: u64) -> Result<u64, StoreError> {
        self.read(|c, site| {
            let n: i64 = c
                .query_one(
                    "SELECT count(*) FROM (SELECT 1 FROM site_tracks
                     WHERE site = $1 AND stamp_ns >= $2 AND stamp_ns <= $3
                       AND ($4::text IS NULL OR $4 = ANY (robots)) AND ($5::text IS NULL OR label = $5) LIMIT $6) t",
                    &[
                        &site,
                        &q.from_ns,
                        &q.to_ns,
                        &q.robot.as_ref().map(Id::as_str),
                        &q.label.map(Label::as_str),
                        &i64::try_from(cap.saturating_add(1)).unwrap_or(i64::MAX),
                    ],
                )?
                .try_get(0)?;
            Ok(u64::try_from(n).unwrap_or(0))
        })
    }

    fn put_token(&self, t: &TokenRecord) -> Result<(), StoreError> {
        let scopes: Vec<&str> = t.scopes.iter().map(|s| s.as_str()).collect();
        self.write(|c, site| {
            c.execute(
                "INSERT INTO tokens (site, id, user_name, sites, scopes, sha256, created_ns, revoked) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
                &[&site, &t.id, &t.user, &t.sites.join(","), &scopes.join(","), &t.sha256, &t.created_ns, &t.revoked],
            )?;
            Ok(())
        })
    }

    fn tokens(&self) -> Result<Vec<TokenRecord>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT id, user_name, sites, scopes, sha256, created_ns, revoked FROM tokens WHERE site = $1 ORDER BY created_ns",
                &[&site],
            )?
            .iter()
            .map(|r| {
                let sites: &str = col(r, 2)?;
                let scopes: &str = col(r, 3)?;
                Ok(TokenRecord {
                    id: col(r, 0)?,
                    user: col(r, 1)?,
                    sites: sites.split(',').map(str::to_string).collect(),
                    scopes: scopes
                        .split(',')
                        .map(|s| Scope::parse(s).ok_or(StoreError::Corrupt("tokens.scopes")))
                        .collect::<Result<_, _>>()?,
                    sha256: col(r, 4)?,
                    created_ns: col(r, 5)?,
                    revoked: col(r, 6)?,
                })
            })
            .collect()
        })
    }

    fn revoke_token(&self, id: &str) -> Result<bool, StoreError> {
        self.write(|c, site| Ok(c.execute("UPDATE tokens SET revoked = true WHERE site = $1 AND id = $2", &[&site, &id])? > 0))
    }

    fn set_max_size_mb(&self, max_mb: Option<u64>) -> Result<(), StoreError> {
        *self.cap.lock().unwrap_or_else(|p| p.into_inner()) =
            SizeCap { max_bytes: max_mb.map(|mb| mb.saturating_mul(1_000_000)), checked: None };
        Ok(())
    }

    fn reserve_site_track_ids(&self, id: u64) -> Result<(), StoreError> {
        let id = i64::try_from(id).unwrap_or(i64::MAX);
        self.write(|c, site| {
            c.execute(
                "INSERT INTO meta (site, key, value) VALUES ($1, 'site_track_ids_reserved', $2)
                 ON CONFLICT (site, key) DO UPDATE SET value = GREATEST(meta.value, excluded.value)",
                &[&site, &id],
            )?;
            Ok(())
        })
    }

    fn close_open_alerts(&self, reason: &str) -> Result<u64, StoreError> {
        self.write(|c, site| {
            Ok(c.execute(
                "UPDATE alerts SET end_reason = $2,
                    ended_ns = GREATEST(started_ns, COALESCE((SELECT max(stamp_ns) FROM frames WHERE site = $1), started_ns))
                 WHERE site = $1 AND ended_ns IS NULL",
                &[&site, &reason],
            )?)
        })
    }

    fn robot_poses(&self, from_ns: i64, to_ns: i64) -> Result<Vec<StoredPose>, StoreError> {
        self.read(|c, site| {
            c.query(
                "SELECT DISTINCT ON (robot_id) robot_id, stamp_ns, x, y, yaw FROM frames
                 WHERE site = $1 AND stamp_ns BETWEEN $2 AND $3 ORDER BY robot_id, stamp_ns DESC",
                &[&site, &from_ns, &to_ns],
            )?
            .iter()
            .map(|r| {
                Ok(StoredPose {
                    robot_id: id_from(col(r, 0)?, "frames.robot_id")?,
                    stamp_ns: col(r, 1)?,
                    pose_site: [col(r, 2)?, col(r, 3)?, col(r, 4)?],
                })
            })
            .collect()
        })
    }

    fn plan(&self) -> Result<Option<PlanRecord>, StoreError> {
        self.read(|c, site| {
            c.query_opt("SELECT geojson, set_by, set_ns FROM site_plan WHERE site = $1", &[&site])?
                .map(|r| Ok(PlanRecord { geojson: col(&r, 0)?, set_by: col(&r, 1)?, set_ns: col(&r, 2)? }))
                .transpose()
        })
    }

    fn put_plan(&self, p: &PlanRecord) -> Result<(), StoreError> {
        self.write(|c, site| {
            c.execute(
                "INSERT INTO site_plan (site, geojson, set_by, set_ns) VALUES ($1, $2, $3, $4)
                 ON CONFLICT (site) DO UPDATE SET geojson = excluded.geojson, set_by = excluded.set_by, set_ns = excluded.set_ns",
                &[&site, &p.geojson, &p.set_by, &p.set_ns],
            )?;
            Ok(())
        })
    }

    fn plan_image(&self) -> Result<Option<PlanImageRecord>, StoreError> {
        self.read(|c, site| {
            let Some(r) = c.query_opt(
                "SELECT media_type, octet_length(data)::bigint, width, height, points, set_by, set_ns FROM site_plan_image WHERE site = $1",
                &[&site],
            )?
            else {
                return Ok(None);
            };
            let points: [[f64; 4]; 2] = serde_json::from_str(col(&r, 4)?).map_err(|_| StoreError::Corrupt("site_plan_image.points"))?;
            let size =
                |i| -> Result<u32, StoreError> { u32::try_from(col::<i64>(&r, i)?).map_err(|_| StoreError::Corrupt("site_plan_image")) };
            Ok(Some(PlanImageRecord {
                media_type: col(&r, 0)?,
                bytes: usize::try_from(col::<i64>(&r, 1)?).map_err(|_| StoreError::Corrupt("site_plan_image.data"))?,
                width: size(2)?,
                height: size(3)?,
                points,
                set_by: col(&r, 5)?,
                set_ns: col(&r, 6)?,
            }))
        })
    }

    fn plan_image_data(&self) -> Result<Option<(String, Vec<u8>)>, StoreError> {
        self.read(|c, site| {
            c.query_opt("SELECT media_type, data FROM site_plan_image WHERE site = $1", &[&site])?
                .map(|r| Ok((col(&r, 0)?, col(&r, 1)?)))
                .transpose()
        })
    }

    fn put_plan_image(&self, p: &PlanImageRecord, data: &[u8]) -> Result<(), StoreError> {
        let points = serde_json::to_string(&p.points).map_err(|_| StoreError::Corrupt("site_plan_image.points"))?;
        self.write(|c, site| {
            c.execute(
                "INSERT INTO site_plan_image (site, media_type, data, width, height, points, set_by, set_ns)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
                 ON CONFLICT (site) DO UPDATE SET media_type = excluded.media_type, data = excluded.data, width = excluded.width,
                   height = excluded.height, points = excluded.points, set_by = excluded.set_by, set_ns = excluded.set_ns",
                &[&site, &p.media_type, &data, &i64::from(p.width), &i64::from(p.height), &points, &p.set_by, &p.set_ns],
            )?;
            Ok(())
        })
    }

    fn other_sites(&self) -> Result<Vec<String>, StoreError> {
        self.read(|c, site| c.query("SELECT site FROM sites WHERE site <> $1 ORDER BY site", &[&site])?.iter().map(|r| col(r, 0)).collect())
    }

    fn site_view(&self, site: &str) -> Result<Option<std::sync::Arc<dyn Store>>, StoreError> {
        if site == self.site {
            return Ok(None);
        }
        let n: Option<i32> =
            self.read(|c, _| c.query_opt("SELECT n FROM sites WHERE site = $1", &[&site])?.map(|r| col(&r, 0)).transpose())?;
        Ok(n.map(|site_n| {
            std::sync::Arc::new(PgStore {
                site: site.to_string(),
                site_n,
                options: self.options.clone(),
                writer: Mutex::new(None),
                pool: self.pool.clone(),
                read_only: true,
                partitions: Mutex::new(HashSet::new()),
                cap: Mutex::new(SizeCap::default()),
            }) as std::sync::Arc<dyn Store>
        }))
    }
}

/// Runs `f` where the synchronous client may block: on this thread, or on a scoped
/// thread of its own when this one belongs to an async runtime (the client's own
/// runtime cannot start inside another's worker).
pub(crate) fn blocking<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    if tokio::runtime::Handle::try_current().is_err() {
        return f();
    }
    std::thread::scope(|s| match s.spawn(f).join() {
        Ok(v) => v,
        Err(panic) => std::panic::resume_unwind(panic),
    })
}

/// Whether a PostgreSQL error may pass by itself: the connection (lost, refused, timed
/// out, server shutting down), resources (disk full, out of memory, too many
/// connections), or a conflict to retry (serialization, deadlock, lock not available).
pub(crate) fn is_transient(e: &postgres::Error) -> bool {
    if e.is_closed() {
        return true;
    }
    match e.code() {
        Some(code) => {
            let c = code.code();
            c.starts_with("08") || c.starts_with("53") || c.starts_with("57P") || matches!(c, "40001" | "40P01" | "55P03")
        }
        // No SQLSTATE: the connection's I/O failed, or connecting or a reply timed out (a
        // value of the wrong type is not transient).
        None => {
            let io = std::error::Error::source(e).is_some_and(|s| s.is::<std::io::Error>());
            let text = e.to_string();
            io || text.starts_with("timeout") || text.starts_with("error connecting")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::FrameRecord;
    use sitetrack_proto::MotionState;

    fn options() -> PgOptions {
        let pg = crate::testing::shared_postgres();
        let db = crate::testing::unique_site("pgstore").replace('-', "_");
        PgOptions::parse(&pg.create_database(&db).unwrap(), None, 2).unwrap()
    }

    fn frame(robot: &str, seq: u64, stamp_ns: i64) -> Record {
        Record::Frame(FrameRecord {
            robot_id: Id::parse(robot).unwrap(),
            run_id: 1,
            seq,
            stamp_ns,
            robot_stamp_ns: stamp_ns,
            received_ns: stamp_ns,
            pose_site: [0.0; 3],
            late: false,
            observations: Vec::new(),
            backfill: Vec::new(),
        })
    }

    fn track(id: u64, stamp_ns: i64) -> SiteTrack {
        SiteTrack {
            id,
            stamp_ns,
            first_seen_ns: 0,
            position: nalgebra::Vector2::new(1.0, 2.0),
            velocity: nalgebra::Vector2::zeros(),
            covariance: nalgebra::Matrix2::identity(),
            label: Label::Person,
            confidence: 0.5,
            state: MotionState::Moving,
            half_width: 0.3,
            robots: vec![Id::parse("r1").unwrap()],
        }
    }

    fn every(s: &PgStore) -> Vec<u64> {
        let q = HistoryQuery { from_ns: i64::MIN, to_ns: i64::MAX, robot: None, label: None, limit: 1000, after: None };
        s.history(&q).unwrap().into_iter().map(|r| r.track.id).collect()
    }

    fn partitions(o: &PgOptions, site: &str) -> Vec<(String, i64)> {
        let mut c = o.config.connect(NoTls).unwrap();
        // Partitions as PostgreSQL's catalog has them, not only our list.
        c.query(
            "SELECT p.tbl, p.week FROM store_partitions p JOIN pg_inherits i ON i.inhrelid = to_regclass(p.name)
             WHERE p.site = $1 ORDER BY 1, 2",
            &[&site],
        )
        .unwrap()
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect()
    }

    #[test]
    fn two_sites_share_a_database_each_sees_its_own_rows_and_retention_drops_only_its_weeks() {
        let o = options();
        let a = PgStore::open(o.clone(), "site-a").unwrap();
        let b = PgStore::open(o.clone(), "site-b").unwrap();
        // Three weeks of each: weeks 1, 2 and 3 (each stamp a day into its week).
        let stamp = |week: i64| WEEK_ORIGIN_NS + week * WEEK_NS + DAY_NS;
        for (s, base) in [(&a, 0u64), (&b, 100)] {
            for w in 1..=3 {
                s.append(&[frame("r1", w as u64, stamp(w)), Record::SiteTracks(vec![track(base + w as u64, stamp(w))])]).unwrap();
            }
        }
        assert_eq!(every(&a), vec![1, 2, 3]);
        assert_eq!(every(&b), vec![101, 102, 103], "a site never sees another's rows");
        assert_eq!(
            partitions(&o, "site-a"),
            [("frames", 1), ("frames", 2), ("frames", 3), ("site_tracks", 1), ("site_tracks", 2), ("site_tracks", 3)]
                .map(|(t, w)| (t.to_string(), w))
        );
        // Retention into week 3: weeks 1 and 2 of site a dropped whole, week 3 kept.
        assert_eq!(a.purge_before(stamp(3)).unwrap(), 4, "two frames and two site tracks");
        assert_eq!(every(&a), vec![3]);
        assert_eq!(a.frame_seqs(&Id::parse("r1").unwrap()).unwrap(), vec![(1, 3)]);
        assert_eq!(partitions(&o, "site-a"), [("frames", 3), ("site_tracks", 3)].map(|(t, w)| (t.to_string(), w)));
        assert_eq!(every(&b), vec![101, 102, 103], "the other site's rows stay");
        assert_eq!(partitions(&o, "site-b").len(), 6, "and its partitions");
        // A dropped week written again is made again.
        a.append(&[Record::SiteTracks(vec![track(9, stamp(1))])]).unwrap();
        assert_eq!(every(&a), vec![9, 3]);
        // Reopened, a store knows its partitions and resumes from its own rows.
        drop(a);
        let a = PgStore::open(o.clone(), "site-a").unwrap();
        assert_eq!(a.resume_state().unwrap().max_site_track_id, 9);
        assert_eq!(b.resume_state().unwrap().max_site_track_id, 103);
    }

    #[test]
    fn sites_opened_and_written_at_once_make_their_partitions_without_a_race() {
        let o = options();
        let handles: Vec<_> = (0..4)
            .map(|k| {
                let o = o.clone();
                std::thread::spawn(move || {
                    let s = PgStore::open(o, &format!("site-{k}")).unwrap();
                    for w in 0..4 {
                        let stamp_ns = WEEK_ORIGIN_NS + w * WEEK_NS;
                        s.append(&[frame("r1", w as u64, stamp_ns), Record::SiteTracks(vec![track(1, stamp_ns)])]).unwrap();
                    }
                    every(&s).len()
                })
            })
            .collect();
        for h in handles {
            assert_eq!(h.join().unwrap(), 4);
        }
        for k in 0..4 {
            assert_eq!(partitions(&o, &format!("site-{k}")).len(), 8);
        }
    }

    #[test]
    fn a_lost_connection_is_transient_and_the_next_batch_reconnects() {
        let o = options();
        let s = PgStore::open(o.clone(), "site-a").unwrap();
        s.append(&[frame("r1", 0, WEEK_ORIGIN_NS)]).unwrap();
        assert_eq!(s.frame_seqs(&Id::parse("r1").unwrap()).unwrap().len(), 1);
        // Every connection of the store cut, as a server restart or a network cut would.
        let mut admin = o.config.connect(NoTls).unwrap();
        let cut: i64 = admin
            .query_one(
                "SELECT count(*) FROM (SELECT pg_terminate_backend(pid) FROM pg_stat_activity
                 WHERE application_name = 'sitetrack site-server' AND datname = current_database() AND pid <> pg_backend_pid()) t",
                &[],
            )
            .unwrap()
            .get(0);
        assert!(cut >= 2, "the writer's and a reader's connections: {cut}");
        std::thread::sleep(Duration::from_millis(200));
        match s.append(&[frame("r1", 1, WEEK_ORIGIN_NS + 1)]) {
            Ok(_) => {}
            Err(e) => {
                assert!(e.is_transient(), "{e}");
                s.append(&[frame("r1", 1, WEEK_ORIGIN_NS + 1)]).unwrap();
            }
        }
        // The readers' pool replaces its broken connections too.
        let seqs = s.frame_seqs(&Id::parse("r1").unwrap()).or_else(|e| {
            assert!(e.is_transient(), "{e}");
            s.frame_seqs(&Id::parse("r1").unwrap())
        });
        assert_eq!(seqs.unwrap(), vec![(1, 0), (1, 1)], "nothing accepted was lost");
    }

    #[test]
    fn a_database_from_a_newer_server_is_refused() {
        let o = options();
        drop(PgStore::open(o.clone(), "site-a").unwrap());
        let mut c = o.config.connect(NoTls).unwrap();
        c.execute("INSERT INTO schema_migrations (version) VALUES ($1)", &[&(MIGRATIONS.len() as i32 + 1)]).unwrap();
        let err = PgStore::open(o, "site-a").unwrap_err().to_string();
        assert!(err.contains("newer than this server"), "{err}");
    }

    #[test]
    fn a_capped_store_refuses_writes_as_full_and_stamps_at_the_ends_of_time_are_stored() {
        let o = options();
        let s = PgStore::open(o, "site-a").unwrap();
        // The first and last weeks have open bounds.
        s.append(&[Record::SiteTracks(vec![track(1, i64::MIN), track(2, i64::MAX), track(3, -5)])]).unwrap();
        assert_eq!(every(&s), vec![1, 3, 2]);
        s.set_max_size_mb(Some(0)).unwrap();
        let err = s.append(&[frame("r1", 0, 0)]).unwrap_err();
        assert!(matches!(err, StoreError::Full) && err.is_transient(), "{err}");
        s.set_max_size_mb(None).unwrap();
        s.append(&[frame("r1", 0, 0)]).unwrap();
    }
}
