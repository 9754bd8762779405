//! Storage: every accepted frame (with its tracks in the site frame) and every site-track
//! update, behind the small [`Store`] trait; [`SqliteStore`] is the real one.
//!
//! SQLite in WAL mode (readers never block the writer), `synchronous = NORMAL` (a power
//! cut may lose the last commits, never corrupt the file). One writer connection, used
//! only by the batching writer task; one reader connection for the API. Tables:
//! - `frames(robot_id, run_id, seq)` primary key, indexed by stamp;
//! - `observations`: one row per robot track per frame, primary key
//!   `(robot_id, run_id, seq, track_id)`, so a frame received twice is stored once;
//! - `site_tracks`: one row per site-track update, indexed by `(stamp_ns)` and
//!   `(track_id, stamp_ns)` for time-range and trajectory queries.

use std::path::Path;
use std::sync::Mutex;

use rusqlite::{Connection, OptionalExtension, params};
use sitetrack_proto::{Id, Label, MotionState, SafetyLevel, SafetyReason};

use crate::alerts::{Alert, AlertKind};
use crate::auth::{Scope, TokenRecord};
use crate::fusion::SiteTrack;
use crate::plan::{PlanImageRecord, PlanRecord};
pub use sitetrack_site::records::{FrameRecord, MergeRecord, ObservationRecord, ResumeState, RunTransformRecord, SafetyRecord};

/// A storage operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite failed.
    #[error("sqlite: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// PostgreSQL failed (or could not be reached).
    #[error("postgres: {0}")]
    Postgres(#[from] postgres::Error),
    /// A write to a read-only view of another site.
    #[error("site {0} is read-only here: it is written by its own server")]
    ReadOnly(String),
    /// The store's size cap (`[store] max_db_mb`) is reached.
    #[error("the store is at its size cap (store.max_db_mb)")]
    Full,
    /// The data directory cannot be created.
    #[error("cannot create data directory {path}: {source}")]
    DataDir {
        /// The directory.
        path: String,
        /// What the system said.
        source: std::io::Error,
    },
    /// A stored value this version cannot read.
    #[error("stored row {0} is corrupt")]
    Corrupt(&'static str),
    /// The database was written by a newer version (its schema is ahead of this one's).
    #[error("database schema version {found} is newer than this server's {known}; upgrade the server")]
    NewerSchema {
        /// The database's `user_version`.
        found: i64,
        /// The newest this server knows.
        known: usize,
    },
}

/// What the writer writes.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A received frame.
    Frame(FrameRecord),
    /// Site-track updates.
    SiteTracks(Vec<SiteTrack>),
    /// An alert that started or changed (ended, or came closer): stored by
    /// `(track_id, robot_id, started_ns)`, the last write wins.
    Alert(Alert),
    /// A robot's safety level changed.
    Safety(SafetyRecord),
    /// A map-to-site transform set for one run of a robot.
    RunTransform(RunTransformRecord),
    /// A site track merged into another.
    Merge(MergeRecord),
}

impl Record {
    /// Rows this record becomes.
    pub fn rows(&self) -> usize {
        match self {
            Record::Frame(f) => 1 + f.observations.len() + f.backfill.len(),
            Record::SiteTracks(t) => t.len(),
            Record::Alert(_) | Record::Safety(_) | Record::RunTransform(_) | Record::Merge(_) => 1,
        }
    }
}

/// A history query over site-track updates; times in ns since the UNIX epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryQuery {
    /// Start, ns (inclusive).
    pub from_ns: i64,
    /// End, ns (inclusive).
    pub to_ns: i64,
    /// Only updates this robot contributed to.
    pub robot: Option<Id>,
    /// Only this label.
    pub label: Option<Label>,
    /// Page size; one more row is returned to tell whether a next page exists.
    pub limit: usize,
    /// Keyset cursor: rows strictly after `(stamp_ns, row)`.
    pub after: Option<(i64, i64)>,
}

/// A stored site-track update with its row id (for cursors).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredTrack {
    /// Keyset cursor of the row.
    pub row: i64,
    /// The site track as stored.
    pub track: SiteTrack,
}

/// Where frames and tracks are kept.
pub trait Store: Send + Sync {
    /// Writes records in one transaction; returns the rows written.
    fn append(&self, records: &[Record]) -> Result<u64, StoreError>;
    /// Deletes everything stamped before `stamp_ns`; returns the rows deleted.
    fn purge_before(&self, stamp_ns: i64) -> Result<u64, StoreError>;
    /// Bytes the stored data takes (pages in use; free pages not counted).
    fn used_bytes(&self) -> Result<u64, StoreError>;
    /// Size-based retention: deletes the oldest tenth of the history's time span (frames,
    /// observations, site tracks, alerts; never tokens) until the data takes at most
    /// `max_bytes` or nothing is left to delete. Returns the rows deleted.
    fn purge_to_size(&self, max_bytes: u64) -> Result<u64, StoreError>;
    /// Site-track updates in a time range, oldest first, at most `limit + 1` rows.
    fn history(&self, q: &HistoryQuery) -> Result<Vec<StoredTrack>, StoreError>;
    /// One site track's updates in a time range, oldest first.
    fn trajectory(&self, id: u64, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SiteTrack>, StoreError>;
    /// The site track `id` was merged into (following merges to the survivor), and the
    /// ids merged into it.
    fn merges_of(&self, id: u64) -> Result<(Option<u64>, Vec<u64>), StoreError>;
    /// Frames stored for a robot, as `(run_id, seq)`, in order (for tests and audits).
    fn frame_seqs(&self, robot: &Id) -> Result<Vec<(u64, u64)>, StoreError>;
    /// What a restart resumes from: per robot its latest run and seq, the highest site-track id.
    fn resume_state(&self) -> Result<ResumeState, StoreError>;
    /// Safety level changes stamped in `[from_ns, to_ns]`, oldest first, at most `limit`.
    fn safety_changes(&self, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SafetyRecord>, StoreError>;
    /// Alerts active at some time in `[q.from_ns, q.to_ns]` that pass `q`'s filters,
    /// with their workflow, newest first.
    fn alerts(&self, q: &AlertQuery) -> Result<Vec<StoredAlert>, StoreError>;
    /// One alert by its id, with its workflow.
    fn alert(&self, id: &str) -> Result<Option<StoredAlert>, StoreError>;
    /// Records that `action.user` acknowledged or resolved alert `alert_id` (stored or
    /// not yet: the writer may still hold it). False if it already was (the first stays).
    fn put_alert_action(&self, alert_id: &str, action: &AlertAction) -> Result<bool, StoreError>;
    /// The zones, by id.
    fn zones(&self) -> Result<Vec<ZoneRecord>, StoreError>;
    /// Creates or replaces a zone (checked before).
    fn put_zone(&self, zone: &ZoneRecord) -> Result<(), StoreError>;
    /// Deletes a zone; false if there is none with that id.
    fn delete_zone(&self, id: &Id) -> Result<bool, StoreError>;
    /// Records a zone's mute (an unmute is a mute until its own start).
    fn put_mute(&self, mute: &MuteRecord) -> Result<(), StoreError>;
    /// Each zone's latest mute, by zone id.
    fn mutes(&self) -> Result<Vec<MuteRecord>, StoreError>;
    /// Queues each `(event id, body)` for each hook `url`, due now; an event already
    /// queued for a hook is not queued again. Returns the rows added.
    fn enqueue_webhooks(&self, events: &[(String, String)], urls: &[String], now_ns: i64) -> Result<u64, StoreError>;
    /// Undelivered webhook rows due by `now_ns`, oldest first, at most `limit`.
    fn due_webhooks(&self, now_ns: i64, limit: usize) -> Result<Vec<WebhookDelivery>, StoreError>;
    /// Records an attempt's outcome.
    fn webhook_attempt(&self, event_id: &str, url: &str, outcome: &WebhookOutcome) -> Result<(), StoreError>;
    /// Person site-track updates stamped in `[from_ns, to_ns]`, by track then stamp.
    fn person_updates(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::PersonUpdate>, StoreError>;
    /// Robots' frame positions stamped in `[from_ns, to_ns]`, by robot then stamp.
    fn robot_fixes(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::RobotFix>, StoreError>;
    /// Site-track updates per cell of `cell_m` in a time range: `(ix, iy, count)` with
    /// cell `(ix, iy)` covering `[ix * cell_m, (ix + 1) * cell_m)` and likewise in y.
    fn heatmap(&self, from_ns: i64, to_ns: i64, label: Option<Label>, cell_m: f64) -> Result<Vec<(i64, i64, u64)>, StoreError>;
    /// Site-track updates `history(q)` would page through (ignoring `q.limit` and
    /// `q.after`), counted up to `cap + 1` at most.
    fn history_count(&self, q: &HistoryQuery, cap: u64) -> Result<u64, StoreError>;
    /// Stores an API token (its hash).
    fn put_token(&self, token: &TokenRecord) -> Result<(), StoreError>;
    /// Every API token, revoked ones included.
    fn tokens(&self) -> Result<Vec<TokenRecord>, StoreError>;
    /// Revokes a token; false if there is none with that id.
    fn revoke_token(&self, id: &str) -> Result<bool, StoreError>;
    /// Caps the database at `max_mb` (None: no cap); past it writes fail as a full disk
    /// would, and the writer waits and retries.
    fn set_max_size_mb(&self, max_mb: Option<u64>) -> Result<(), StoreError>;
    /// Records that site-track ids up to `id` may have been given out (never lowers it).
    fn reserve_site_track_ids(&self, id: u64) -> Result<(), StoreError>;
    /// Ends every alert still open, at the last stamp the store holds, with `reason`
    /// (at start-up: the alerts of a process that stopped without ending them). Returns
    /// how many.
    fn close_open_alerts(&self, reason: &str) -> Result<u64, StoreError>;
    /// Each robot's latest stored pose stamped in `[from_ns, to_ns]` (from its frames),
    /// by robot id.
    fn robot_poses(&self, from_ns: i64, to_ns: i64) -> Result<Vec<StoredPose>, StoreError>;
    /// The site plan, if one was set.
    fn plan(&self) -> Result<Option<PlanRecord>, StoreError>;
    /// Replaces the site plan (checked by [`crate::plan::validate`] before).
    fn put_plan(&self, plan: &PlanRecord) -> Result<(), StoreError>;
    /// The plan image's placement, if one was set (not its file).
    fn plan_image(&self) -> Result<Option<PlanImageRecord>, StoreError>;
    /// The plan image's media type and file, if one was set.
    fn plan_image_data(&self) -> Result<Option<(String, Vec<u8>)>, StoreError>;
    /// Replaces the plan image: its placement and its file `data` (checked before).
    fn put_plan_image(&self, image: &PlanImageRecord, data: &[u8]) -> Result<(), StoreError>;
    /// The other sites this store's database holds, by id (a shared PostgreSQL; SQLite
    /// holds one site: none).
    fn other_sites(&self) -> Result<Vec<String>, StoreError> {
        Ok(Vec::new())
    }
    /// A read-only view of another site of the same database (its history, alerts,
    /// reports); None if the database holds no such site.
    fn site_view(&self, _site: &str) -> Result<Option<std::sync::Arc<dyn Store>>, StoreError> {
        Ok(None)
    }
}

/// Where an alert is in its workflow, or whether it is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlertState {
    /// Still on.
    Active,
    /// Over.
    Ended,
    /// Neither acknowledged nor resolved.
    Open,
    /// Acknowledged, not resolved.
    Acknowledged,
    /// Resolved.
    Resolved,
}

impl AlertState {
    /// Every state.
    pub const ALL: [AlertState; 5] =
        [AlertState::Active, AlertState::Ended, AlertState::Open, AlertState::Acknowledged, AlertState::Resolved];

    /// The state's name, as in the API.
    pub fn as_str(self) -> &'static str {
        match self {
            AlertState::Active => "active",
            AlertState::Ended => "ended",
            AlertState::Open => "open",
            AlertState::Acknowledged => "acknowledged",
            AlertState::Resolved => "resolved",
        }
    }

    /// A name back to the state.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

/// An alert query: the alerts active at some time in `[from_ns, to_ns]`, filtered.
#[derive(Debug, Clone, PartialEq)]
pub struct AlertQuery {
    /// Start, ns (inclusive).
    pub from_ns: i64,
    /// End, ns (inclusive).
    pub to_ns: i64,
    /// Only this kind.
    pub kind: Option<AlertKind>,
    /// Only this zone's.
    pub zone: Option<Id>,
    /// Only this robot's.
    pub robot: Option<Id>,
    /// Only this site track's.
    pub track: Option<u64>,
    /// Only in this state.
    pub state: Option<AlertState>,
    /// At most this many.
    pub limit: usize,
}

impl AlertQuery {
    /// Every alert active at some time in `[from_ns, to_ns]`, at most `limit`.
    pub fn range(from_ns: i64, to_ns: i64, limit: usize) -> Self {
        Self { from_ns, to_ns, kind: None, zone: None, robot: None, track: None, state: None, limit }
    }

    /// Whether `a` passes the filters (not the time range), as the store's query does.
    pub fn admits(&self, a: &StoredAlert) -> bool {
        let state = match self.state {
            None => true,
            Some(AlertState::Active) => a.alert.ended_ns.is_none(),
            Some(AlertState::Ended) => a.alert.ended_ns.is_some(),
            Some(AlertState::Open) => a.acknowledged.is_none() && a.resolved.is_none(),
            Some(AlertState::Acknowledged) => a.acknowledged.is_some() && a.resolved.is_none(),
            Some(AlertState::Resolved) => a.resolved.is_some(),
        };
        state
            && self.kind.is_none_or(|k| k == a.alert.kind)
            && self.zone.as_ref().is_none_or(|z| a.alert.zone_id.as_ref() == Some(z))
            && self.robot.as_ref().is_none_or(|r| a.alert.robot_id.as_ref() == Some(r))
            && self.track.is_none_or(|t| t == a.alert.track_id)
    }
}

/// What was done to an alert.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionKind {
    /// Seen, being handled.
    Acknowledge,
    /// Dealt with.
    Resolve,
}

impl ActionKind {
    /// The action's name, as in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            ActionKind::Acknowledge => "acknowledge",
            ActionKind::Resolve => "resolve",
        }
    }
}

/// An acknowledgement or a resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct AlertAction {
    /// Which.
    pub kind: ActionKind,
    /// The token's user.
    pub user: String,
    /// What they wrote.
    pub comment: String,
    /// When, ns since the epoch.
    pub at_ns: i64,
}

/// An alert with its workflow.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredAlert {
    /// The alert.
    pub alert: Alert,
    /// Its acknowledgement.
    pub acknowledged: Option<AlertAction>,
    /// Its resolution.
    pub resolved: Option<AlertAction>,
}

/// A stored zone: its definition as the API took it (JSON), who set it and when.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneRecord {
    /// The zone's id.
    pub id: Id,
    /// Its definition, JSON (`ZoneSpecJson`).
    pub spec: String,
    /// The token's user.
    pub set_by: String,
    /// When, ns since the epoch.
    pub set_ns: i64,
}

/// A zone muted from `from_ns` until `until_ns`.
#[derive(Debug, Clone, PartialEq)]
pub struct MuteRecord {
    /// The zone.
    pub zone_id: Id,
    /// When the mute was set, ns.
    pub from_ns: i64,
    /// When it ends, ns (at or before `from_ns`: an unmute).
    pub until_ns: i64,
    /// The token's user.
    pub user: String,
    /// Why.
    pub comment: String,
}

/// An event waiting for a webhook.
#[derive(Debug, Clone, PartialEq)]
pub struct WebhookDelivery {
    /// The event's id.
    pub event_id: String,
    /// The hook.
    pub url: String,
    /// The JSON body.
    pub body: String,
    /// Attempts so far.
    pub attempts: u32,
}

/// How a webhook attempt went.
#[derive(Debug, Clone, PartialEq)]
pub enum WebhookOutcome {
    /// The receiver took it (2xx).
    Delivered {
        /// When, ns.
        at_ns: i64,
    },
    /// Failed; try again at `next_ns`.
    Retry {
        /// When, ns.
        next_ns: i64,
        /// Why it failed.
        error: String,
    },
    /// Failed the last allowed time.
    GaveUp {
        /// Why it failed.
        error: String,
    },
}

/// A robot's pose as its frames stored it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredPose {
    /// The robot.
    pub robot_id: Id,
    /// The frame's stamp, ns.
    pub stamp_ns: i64,
    /// Site-frame x, y (m) and heading (rad).
    pub pose_site: [f64; 3],
}

/// SQLite behind [`Store`].
#[derive(Debug)]
pub struct SqliteStore {
    writer: Mutex<Connection>,
    reader: Mutex<Connection>,
}

/// Schema migrations, in order: the database's `user_version` is how many were applied.
/// The first is the schema before versioning (`IF NOT EXISTS`, so databases made before
/// it take it as they are). Append only.
const MIGRATIONS: [&str; 8] =
    [SCHEMA, TOKENS, ROBOT_STAMPS, CRASH_CONSISTENCY, SAFETY, TRANSFORMS_AND_MERGES, SITE_PLAN, ZONES_AND_WORKFLOW];

/// Zones and their mutes; alerts of every kind under an id, what people did to them, and
/// the webhooks' outbox.
/// The alerts before it are proximity alerts and keep their (track, robot, start).
const ZONES_AND_WORKFLOW: &str = "
CREATE TABLE alerts_by_id (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, track_id INTEGER NOT NULL, robot_id TEXT, zone_id TEXT,
    started_ns INTEGER NOT NULL, ended_ns INTEGER, min_distance_m REAL, x REAL NOT NULL, y REAL NOT NULL,
    stamp_ns INTEGER NOT NULL, end_reason TEXT
) WITHOUT ROWID;
INSERT INTO alerts_by_id
    SELECT 'proximity-' || track_id || '-' || robot_id || '-' || started_ns, 'proximity', track_id, robot_id, NULL,
           started_ns, ended_ns, min_distance_m, x, y, stamp_ns, end_reason
    FROM alerts;
DROP TABLE alerts;
ALTER TABLE alerts_by_id RENAME TO alerts;
CREATE INDEX alerts_by_stamp ON alerts (stamp_ns);
CREATE INDEX alerts_open ON alerts (ended_ns) WHERE ended_ns IS NULL;
CREATE TABLE alert_actions (
    alert_id TEXT NOT NULL, action TEXT NOT NULL, user_name TEXT NOT NULL, comment TEXT NOT NULL, at_ns INTEGER NOT NULL,
    PRIMARY KEY (alert_id, action)
) WITHOUT ROWID;
CREATE TABLE zones (id TEXT PRIMARY KEY, spec TEXT NOT NULL, set_by TEXT NOT NULL, set_ns INTEGER NOT NULL) WITHOUT ROWID;
CREATE TABLE zone_mutes (
    zone_id TEXT NOT NULL, from_ns INTEGER NOT NULL, until_ns INTEGER NOT NULL, user_name TEXT NOT NULL, comment TEXT NOT NULL,
    PRIMARY KEY (zone_id, from_ns)
) WITHOUT ROWID;
CREATE TABLE webhook_outbox (
    event_id TEXT NOT NULL, url TEXT NOT NULL, body TEXT NOT NULL, created_ns INTEGER NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0, next_ns INTEGER NOT NULL, delivered_ns INTEGER, given_up INTEGER NOT NULL DEFAULT 0,
    last_error TEXT,
    PRIMARY KEY (event_id, url)
) WITHOUT ROWID;
CREATE INDEX webhook_due ON webhook_outbox (next_ns) WHERE delivered_ns IS NULL AND given_up = 0;
";

/// The site plan and its image: one row each, replaced by each PUT; retention leaves them.
const SITE_PLAN: &str = "
CREATE TABLE site_plan (
    id INTEGER PRIMARY KEY CHECK (id = 1), geojson TEXT NOT NULL, set_by TEXT NOT NULL, set_ns INTEGER NOT NULL
);
CREATE TABLE site_plan_image (
    id INTEGER PRIMARY KEY CHECK (id = 1), media_type TEXT NOT NULL, data BLOB NOT NULL,
    width INTEGER NOT NULL, height INTEGER NOT NULL, points TEXT NOT NULL, set_by TEXT NOT NULL, set_ns INTEGER NOT NULL
);
";

/// Map-to-site transforms set for one run of a robot, and site tracks merged into others.
const TRANSFORMS_AND_MERGES: &str = "
CREATE TABLE run_transforms (
    robot_id TEXT NOT NULL, run_id INTEGER NOT NULL, set_ns INTEGER NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, yaw REAL NOT NULL, set_by TEXT NOT NULL,
    PRIMARY KEY (robot_id, run_id, set_ns)
) WITHOUT ROWID;
CREATE TABLE merges (
    merged INTEGER PRIMARY KEY, into_id INTEGER NOT NULL, stamp_ns INTEGER NOT NULL
);
CREATE INDEX merges_by_into ON merges (into_id);
";

/// The robots' on-board safety levels, one row per change (the level holds until the
/// robot's next row).
const SAFETY: &str = "
CREATE TABLE safety (
    robot_id TEXT NOT NULL, run_id INTEGER NOT NULL, seq INTEGER NOT NULL, stamp_ns INTEGER NOT NULL,
    level TEXT NOT NULL, reason TEXT NOT NULL, nearest_m REAL, speed_limit_mps REAL NOT NULL,
    PRIMARY KEY (robot_id, run_id, seq)
) WITHOUT ROWID;
CREATE INDEX safety_by_stamp ON safety (stamp_ns);
";

/// Why an alert ended when its end was not seen, and the site-track ids reserved ahead
/// (so no id is given twice, whatever a crash lost).
const CRASH_CONSISTENCY: &str = "
ALTER TABLE alerts ADD COLUMN end_reason TEXT;
CREATE TABLE meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL) WITHOUT ROWID;
";

/// The robot's own stamp beside the server-time one (NULL in rows from before: the same).
const ROBOT_STAMPS: &str = "ALTER TABLE frames ADD COLUMN robot_stamp_ns INTEGER;";

const TOKENS: &str = "
CREATE TABLE tokens (
    id TEXT PRIMARY KEY, user_name TEXT NOT NULL, sites TEXT NOT NULL, scopes TEXT NOT NULL,
    sha256 TEXT NOT NULL, created_ns INTEGER NOT NULL, revoked INTEGER NOT NULL DEFAULT 0
) WITHOUT ROWID;
";

/// Brings the database to the newest schema, one transaction per migration.
fn migrate(c: &mut Connection) -> Result<(), StoreError> {
    let version: i64 = c.pragma_query_value(None, "user_version", |r| r.get(0))?;
    let applied = usize::try_from(version).unwrap_or(usize::MAX);
    if applied > MIGRATIONS.len() {
        return Err(StoreError::NewerSchema { found: version, known: MIGRATIONS.len() });
    }
    for (i, m) in MIGRATIONS.iter().enumerate().skip(applied) {
        let tx = c.transaction()?;
        tx.execute_batch(m)?;
        tx.pragma_update(None, "user_version", i64::try_from(i + 1).unwrap_or(i64::MAX))?;
        tx.commit()?;
    }
    Ok(())
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS frames (
    robot_id TEXT NOT NULL, run_id INTEGER NOT NULL, seq INTEGER NOT NULL,
    stamp_ns INTEGER NOT NULL, received_ns INTEGER NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, yaw REAL NOT NULL,
    tracks INTEGER NOT NULL, late INTEGER NOT NULL,
    PRIMARY KEY (robot_id, run_id, seq)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS frames_by_stamp ON frames (stamp_ns);
CREATE TABLE IF NOT EXISTS observations (
    robot_id TEXT NOT NULL, run_id INTEGER NOT NULL, seq INTEGER NOT NULL, track_id INTEGER NOT NULL,
    stamp_ns INTEGER NOT NULL, site_track_id INTEGER,
    label TEXT NOT NULL, confidence REAL NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, vx REAL NOT NULL, vy REAL NOT NULL,
    half_width REAL NOT NULL, state TEXT NOT NULL,
    cov_xx REAL NOT NULL, cov_xy REAL NOT NULL, cov_yy REAL NOT NULL,
    lidar INTEGER NOT NULL, camera INTEGER NOT NULL,
    PRIMARY KEY (robot_id, run_id, seq, track_id)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS observations_by_stamp ON observations (stamp_ns);
CREATE TABLE IF NOT EXISTS site_tracks (
    row INTEGER PRIMARY KEY,
    track_id INTEGER NOT NULL, stamp_ns INTEGER NOT NULL, first_seen_ns INTEGER NOT NULL,
    label TEXT NOT NULL, confidence REAL NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, vx REAL NOT NULL, vy REAL NOT NULL,
    cov_xx REAL NOT NULL, cov_xy REAL NOT NULL, cov_yy REAL NOT NULL,
    state TEXT NOT NULL, half_width REAL NOT NULL, robots TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS site_tracks_by_stamp ON site_tracks (stamp_ns, row);
CREATE INDEX IF NOT EXISTS site_tracks_by_track ON site_tracks (track_id, stamp_ns);
CREATE TABLE IF NOT EXISTS alerts (
    track_id INTEGER NOT NULL, robot_id TEXT NOT NULL, started_ns INTEGER NOT NULL,
    ended_ns INTEGER, min_distance_m REAL NOT NULL, x REAL NOT NULL, y REAL NOT NULL,
    stamp_ns INTEGER NOT NULL,
    PRIMARY KEY (track_id, robot_id, started_ns)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS alerts_by_stamp ON alerts (stamp_ns);
";

fn label_from(s: &str) -> Result<Label, StoreError> {
    parse_label(s).ok_or(StoreError::Corrupt("label"))
}

/// A label's lower-case name (as in the CSV and the API) back to the label.
pub fn parse_label(s: &str) -> Option<Label> {
    [Label::Unknown, Label::Person, Label::Vehicle, Label::Other].into_iter().find(|l| l.as_str() == s)
}

/// A safety level's name back to the level.
pub fn parse_safety_level(s: &str) -> Option<SafetyLevel> {
    [SafetyLevel::Clear, SafetyLevel::Caution, SafetyLevel::Stop].into_iter().find(|l| l.as_str() == s)
}

/// A safety reason's name back to the reason.
pub fn parse_safety_reason(s: &str) -> Option<SafetyReason> {
    use SafetyReason as R;
    [R::None, R::Distance, R::TimeToContact, R::MovingObject, R::InputFault, R::Hold, R::CameraPerson, R::Warmup]
        .into_iter()
        .find(|r| r.as_str() == s)
}

/// A motion state's name back to the state.
pub fn parse_state(s: &str) -> Option<MotionState> {
    [MotionState::Moving, MotionState::Stationary].into_iter().find(|m| m.as_str() == s)
}

/// How the SQLite connections are opened (`[store]`'s `cache_mb`, `wal_checkpoint_pages`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SqliteTuning {
    /// Page cache per connection, MB.
    pub cache_mb: u64,
    /// Write-ahead log pages at which it is checkpointed.
    pub wal_checkpoint_pages: u32,
}

impl Default for SqliteTuning {
    fn default() -> Self {
        crate::config::StoreConfig::default().sqlite_tuning()
    }
}

fn open_connection(path: &Path, tuning: &SqliteTuning) -> Result<Connection, StoreError> {
    let c = Connection::open(path)?;
    c.pragma_update(None, "journal_mode", "WAL")?;
    c.pragma_update(None, "synchronous", "NORMAL")?;
    // Negative: KiB rather than pages.
    c.pragma_update(None, "cache_size", -i64::try_from(tuning.cache_mb.saturating_mul(1024)).unwrap_or(i64::MAX))?;
    c.pragma_update(None, "wal_autocheckpoint", i64::from(tuning.wal_checkpoint_pages.max(1)))?;
    // After a checkpoint the log file is cut back to this (it is reused, not regrown).
    let page: i64 = c.pragma_query_value(None, "page_size", |r| r.get(0))?;
    c.pragma_update(None, "journal_size_limit", i64::from(tuning.wal_checkpoint_pages.max(1)).saturating_mul(page))?;
    c.busy_timeout(std::time::Duration::from_secs(5))?;
    Ok(c)
}

impl StoreError {
    /// Whether trying again later may work: the disk (or the size cap) is full, the
    /// database is busy, or I/O failed; not a constraint or a corrupt row.
    pub fn is_transient(&self) -> bool {
        use rusqlite::ErrorCode as C;
        match self {
            StoreError::Sqlite(rusqlite::Error::SqliteFailure(e, _)) => {
                matches!(e.code, C::DiskFull | C::DatabaseBusy | C::DatabaseLocked | C::SystemIoFailure | C::OutOfMemory)
            }
            StoreError::Postgres(e) => crate::pg_store::is_transient(e),
            StoreError::DataDir { .. } | StoreError::Full => true,
            _ => false,
        }
    }
}

impl SqliteStore {
    /// Opens (or creates) `dir/sitetrack.sqlite3`.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        Self::open_tuned(dir, &SqliteTuning::default())
    }

    /// [`Self::open`] with the connections' cache and checkpoint size.
    pub fn open_tuned(dir: &Path, tuning: &SqliteTuning) -> Result<Self, StoreError> {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::DataDir { path: dir.display().to_string(), source })?;
        let path = dir.join("sitetrack.sqlite3");
        let mut writer = open_connection(&path, tuning)?;
        migrate(&mut writer)?;
        let reader = open_connection(&path, tuning)?;
        Ok(Self { writer: Mutex::new(writer), reader: Mutex::new(reader) })
    }

    fn reader(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.reader.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// One site-track history row.
fn insert_site_track(stmt: &mut rusqlite::CachedStatement<'_>, t: &SiteTrack) -> Result<u64, StoreError> {
    let robots = t.robots.iter().map(Id::as_str).collect::<Vec<_>>().join(",");
    Ok(stmt.execute(params![
        t.id as i64,
        t.stamp_ns,
        t.first_seen_ns,
        t.label.as_str(),
        f64::from(t.confidence),
        t.position.x,
        t.position.y,
        t.velocity.x,
        t.velocity.y,
        t.covariance[(0, 0)],
        t.covariance[(0, 1)],
        t.covariance[(1, 1)],
        t.state.as_str(),
        t.half_width,
        robots
    ])? as u64)
}

fn row_to_track(r: &rusqlite::Row<'_>) -> rusqlite::Result<(i64, SiteTrack, String, String, String)> {
    let robots: String = r.get(15)?;
    Ok((
        r.get(0)?,
        SiteTrack {
            id: r.get::<_, i64>(1)? as u64,
            stamp_ns: r.get(2)?,
            first_seen_ns: r.get(3)?,
            label: Label::Unknown,
            confidence: r.get::<_, f64>(5)? as f32,
            position: nalgebra::Vector2::new(r.get(6)?, r.get(7)?),
            velocity: nalgebra::Vector2::new(r.get(8)?, r.get(9)?),
            covariance: nalgebra::Matrix2::new(r.get(10)?, r.get(11)?, r.get(11)?, r.get(12)?),
            state: MotionState::Moving,
            half_width: r.get(14)?,
            robots: Vec::new(),
        },
        r.get(4)?,
        r.get(13)?,
        robots,
    ))
}

fn finish_track(raw: (i64, SiteTrack, String, String, String)) -> Result<StoredTrack, StoreError> {
    let (row, mut t, label, state, robots) = raw;
    t.label = label_from(&label)?;
    t.state = parse_state(&state).ok_or(StoreError::Corrupt("state"))?;
    t.robots =
        robots.split(',').filter(|s| !s.is_empty()).map(|s| Id::parse(s).ok_or(StoreError::Corrupt("robots"))).collect::<Result<_, _>>()?;
    Ok(StoredTrack { row, track: t })
}

const ALERT_COLUMNS: &str = "a.kind, a.track_id, a.robot_id, a.zone_id, a.started_ns, a.ended_ns, a.min_distance_m, a.x, a.y, a.end_reason,
    ack.user_name, ack.comment, ack.at_ns, res.user_name, res.comment, res.at_ns";

const ALERT_JOINS: &str = "LEFT JOIN alert_actions ack ON ack.alert_id = a.id AND ack.action = 'acknowledge'
    LEFT JOIN alert_actions res ON res.alert_id = a.id AND res.action = 'resolve'";

type RawAction = (Option<String>, Option<String>, Option<i64>);
type RawAlert =
    (String, i64, Option<String>, Option<String>, i64, Option<i64>, Option<f64>, f64, f64, Option<String>, RawAction, RawAction);

fn alert_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<RawAlert> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
        r.get(6)?,
        r.get(7)?,
        r.get(8)?,
        r.get(9)?,
        (r.get(10)?, r.get(11)?, r.get(12)?),
        (r.get(13)?, r.get(14)?, r.get(15)?),
    ))
}

fn finish_alert(raw: RawAlert) -> Result<StoredAlert, StoreError> {
    let (kind, track, robot, zone, started_ns, ended_ns, min_distance_m, x, y, end_reason, ack, res) = raw;
    let id = |s: Option<String>, what| s.map(|s| Id::parse(&s).ok_or(StoreError::Corrupt(what))).transpose();
    let action = |kind, (user, comment, at): RawAction| match (user, comment, at) {
        (Some(user), Some(comment), Some(at_ns)) => Some(AlertAction { kind, user, comment, at_ns }),
        _ => None,
    };
    Ok(StoredAlert {
        alert: Alert {
            kind: AlertKind::parse(&kind).ok_or(StoreError::Corrupt("alerts.kind"))?,
            track_id: track as u64,
            robot_id: id(robot, "alerts.robot_id")?,
            zone_id: id(zone, "alerts.zone_id")?,
            started_ns,
            ended_ns,
            min_distance_m,
            position: [x, y],
            end_reason,
        },
        acknowledged: action(ActionKind::Acknowledge, ack),
        resolved: action(ActionKind::Resolve, res),
    })
}

const TRACK_COLUMNS: &str =
    "row, track_id, stamp_ns, first_seen_ns, label, confidence, x, y, vx, vy, cov_xx, cov_xy, cov_yy, state, half_width, robots";

impl Store for SqliteStore {
    fn append(&self, records: &[Record]) -> Result<u64, StoreError> {
        let mut conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let tx = conn.transaction()?;
        let mut rows = 0u64;
        {
            let mut frame = tx.prepare_cached(
                "INSERT OR IGNORE INTO frames (robot_id, run_id, seq, stamp_ns, received_ns, x, y, yaw, tracks, late, robot_stamp_ns)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            )?;
            let mut obs = tx.prepare_cached(
                "INSERT OR IGNORE INTO observations (robot_id, run_id, seq, track_id, stamp_ns, site_track_id, label, confidence,
                 x, y, vx, vy, half_width, state, cov_xx, cov_xy, cov_yy, lidar, camera)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19)",
            )?;
            let mut alert = tx.prepare_cached(
                "INSERT OR REPLACE INTO alerts (id, kind, track_id, robot_id, zone_id, started_ns, ended_ns, min_distance_m, x, y, stamp_ns, end_reason)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?6, ?11)",
            )?;
            let mut safety = tx.prepare_cached(
                "INSERT OR IGNORE INTO safety (robot_id, run_id, seq, stamp_ns, level, reason, nearest_m, speed_limit_mps)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )?;
            let mut transform = tx.prepare_cached(
                "INSERT OR REPLACE INTO run_transforms (robot_id, run_id, set_ns, x, y, yaw, set_by) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            )?;
            let mut merge = tx.prepare_cached("INSERT OR REPLACE INTO merges (merged, into_id, stamp_ns) VALUES (?1, ?2, ?3)")?;
            let mut site = tx.prepare_cached(
                "INSERT INTO site_tracks (track_id, stamp_ns, first_seen_ns, label, confidence, x, y, vx, vy,
                 cov_xx, cov_xy, cov_yy, state, half_width, robots)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
            )?;
            for r in records {
                match r {
                    Record::Frame(f) => {
                        let run = f.run_id as i64;
                        let seq = f.seq as i64;
                        let n = frame.execute(params![
                            f.robot_id.as_str(),
                            run,
                            seq,
                            f.stamp_ns,
                            f.received_ns,
                            f.pose_site[0],
                            f.pose_site[1],
                            f.pose_site[2],
                            f.observations.len() as i64,
                            f.late,
                            f.robot_stamp_ns
                        ])?;
                        if n == 0 {
                            continue; // stored before
                        }
                        rows += 1;
                        for t in &f.backfill {
                            rows += insert_site_track(&mut site, t)?;
                        }
                        for o in &f.observations {
                            rows += obs.execute(params![
                                f.robot_id.as_str(),
                                run,
                                seq,
                                o.track_id as i64,
                                f.stamp_ns,
                                o.site_track_id.map(|v| v as i64),
                                o.label.as_str(),
                                f64::from(o.confidence),
                                o.position[0],
                                o.position[1],
                                o.velocity[0],
                                o.velocity[1],
                                o.half_width,
                                o.state.as_str(),
                                o.covariance[0],
                                o.covariance[1],
                                o.covariance[2],
                                o.lidar,
                                o.camera
                            ])? as u64;
                        }
                    }
                    Record::Alert(a) => {
                        rows += alert.execute(params![
                            a.id(),
                            a.kind.as_str(),
                            a.track_id as i64,
                            a.robot_id.as_ref().map(Id::as_str),
                            a.zone_id.as_ref().map(Id::as_str),
                            a.started_ns,
                            a.ended_ns,
                            a.min_distance_m,
                            a.position[0],
                            a.position[1],
                            a.end_reason
                        ])? as u64;
                    }
                    Record::SiteTracks(tracks) => {
                        for t in tracks {
                            rows += insert_site_track(&mut site, t)?;
                        }
                    }
                    Record::Safety(c) => {
                        rows += safety.execute(params![
                            c.robot_id.as_str(),
                            c.run_id as i64,
                            c.seq as i64,
                            c.stamp_ns,
                            c.level.as_str(),
                            c.reason.as_str(),
                            c.nearest_distance_m,
                            c.speed_limit_mps
                        ])? as u64;
                    }
                    Record::RunTransform(t) => {
                        let [x, y, yaw] = t.site_from_map;
                        rows += transform.execute(params![t.robot_id.as_str(), t.run_id as i64, t.set_ns, x, y, yaw, t.set_by])? as u64;
                    }
                    Record::Merge(m) => {
                        rows += merge.execute(params![m.merged as i64, m.into as i64, m.stamp_ns])? as u64;
                    }
                }
            }
        }
        tx.commit()?;
        Ok(rows)
    }

    fn purge_before(&self, stamp_ns: i64) -> Result<u64, StoreError> {
        let conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let mut n = 0;
        for table in ["frames", "observations", "site_tracks", "alerts", "safety"] {
            n += conn.execute(&format!("DELETE FROM {table} WHERE stamp_ns < ?1"), [stamp_ns])? as u64;
        }
        // What was done to the alerts deleted, and mutes over by then (an alert's actions
        // are never older than it).
        n += conn.execute("DELETE FROM alert_actions WHERE at_ns < ?1 AND alert_id NOT IN (SELECT id FROM alerts)", [stamp_ns])? as u64;
        n += conn.execute("DELETE FROM zone_mutes WHERE until_ns < ?1", [stamp_ns])? as u64;
        n += conn.execute("DELETE FROM webhook_outbox WHERE created_ns < ?1 AND (delivered_ns IS NOT NULL OR given_up = 1)", [stamp_ns])?
            as u64;
        Ok(n)
    }

    fn used_bytes(&self) -> Result<u64, StoreError> {
        let conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let pages: i64 = conn.pragma_query_value(None, "page_count", |r| r.get(0))?;
        let free: i64 = conn.pragma_query_value(None, "freelist_count", |r| r.get(0))?;
        let size: i64 = conn.pragma_query_value(None, "page_size", |r| r.get(0))?;
        Ok(u64::try_from(pages.saturating_sub(free).saturating_mul(size)).unwrap_or(0))
    }

    fn purge_to_size(&self, max_bytes: u64) -> Result<u64, StoreError> {
        let mut deleted = 0;
        // Bounded: each pass deletes a tenth of what is left's time span.
        for _ in 0..64 {
            if self.used_bytes()? <= max_bytes {
                break;
            }
            let span: (Option<i64>, Option<i64>) = {
                let conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
                conn.query_row(
                    "SELECT min(lo), max(hi) FROM (SELECT min(stamp_ns) AS lo, max(stamp_ns) AS hi FROM frames
                     UNION ALL SELECT min(stamp_ns), max(stamp_ns) FROM site_tracks)",
                    [],
                    |r| Ok((r.get(0)?, r.get(1)?)),
                )?
            };
            let (Some(lo), Some(hi)) = span else { break };
            let cut = lo.saturating_add((hi.saturating_sub(lo) / 10).max(1));
            let n = self.purge_before(cut)?;
            deleted += n;
            if n == 0 {
                break;
            }
        }
        Ok(deleted)
    }

    fn history(&self, q: &HistoryQuery) -> Result<Vec<StoredTrack>, StoreError> {
        let conn = self.reader();
        let (after_stamp, after_row) = q.after.unwrap_or((i64::MIN, i64::MIN));
        let mut stmt = conn.prepare_cached(&format!(
            "SELECT {TRACK_COLUMNS} FROM site_tracks
             WHERE stamp_ns >= ?1 AND stamp_ns <= ?2 AND (stamp_ns, row) > (?3, ?4)
               AND (?5 IS NULL OR instr(',' || robots || ',', ',' || ?5 || ',') > 0)
               AND (?6 IS NULL OR label = ?6)
             ORDER BY stamp_ns, row LIMIT ?7"
        ))?;
        let limit = i64::try_from(q.limit.saturating_add(1)).unwrap_or(i64::MAX);
        let raw = stmt
            .query_map(
                params![q.from_ns, q.to_ns, after_stamp, after_row, q.robot.as_ref().map(Id::as_str), q.label.map(Label::as_str), limit],
                row_to_track,
            )?
            .collect::<Result<Vec<_>, _>>()?;
        raw.into_iter().map(finish_track).collect()
    }

    fn history_count(&self, q: &HistoryQuery, cap: u64) -> Result<u64, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(
            "SELECT count(*) FROM (SELECT 1 FROM site_tracks
             WHERE stamp_ns >= ?1 AND stamp_ns <= ?2
               AND (?3 IS NULL OR instr(',' || robots || ',', ',' || ?3 || ',') > 0)
               AND (?4 IS NULL OR label = ?4)
             LIMIT ?5)",
        )?;
        let limit = i64::try_from(cap.saturating_add(1)).unwrap_or(i64::MAX);
        let n: i64 =
            stmt.query_row(params![q.from_ns, q.to_ns, q.robot.as_ref().map(Id::as_str), q.label.map(Label::as_str), limit], |r| r.get(0))?;
        Ok(u64::try_from(n).unwrap_or(0))
    }

    fn trajectory(&self, id: u64, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SiteTrack>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(&format!(
            "SELECT {TRACK_COLUMNS} FROM site_tracks WHERE track_id = ?1 AND stamp_ns >= ?2 AND stamp_ns <= ?3
             ORDER BY stamp_ns, row LIMIT ?4"
        ))?;
        let raw = stmt
            .query_map(params![id as i64, from_ns, to_ns, i64::try_from(limit).unwrap_or(i64::MAX)], row_to_track)?
            .collect::<Result<Vec<_>, _>>()?;
        raw.into_iter().map(|r| finish_track(r).map(|s| s.track)).collect()
    }

    fn merges_of(&self, id: u64) -> Result<(Option<u64>, Vec<u64>), StoreError> {
        let conn = self.reader();
        let mut into = None;
        let mut at = id;
        // A chain of merges ends at the survivor (bounded: a cycle cannot be stored, but
        // a corrupt file must not hang the reader).
        for _ in 0..64 {
            let next: Option<i64> = conn.query_row("SELECT into_id FROM merges WHERE merged = ?1", [at as i64], |r| r.get(0)).optional()?;
            match next {
                Some(n) if n as u64 != at => {
                    at = n as u64;
                    into = Some(at);
                }
                _ => break,
            }
        }
        let mut stmt = conn.prepare_cached("SELECT merged FROM merges WHERE into_id = ?1 ORDER BY merged")?;
        let from = stmt.query_map([id as i64], |r| Ok(r.get::<_, i64>(0)? as u64))?.collect::<Result<Vec<_>, _>>()?;
        Ok((into, from))
    }

    fn frame_seqs(&self, robot: &Id) -> Result<Vec<(u64, u64)>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached("SELECT run_id, seq FROM frames WHERE robot_id = ?1 ORDER BY run_id, seq")?;
        let v = stmt
            .query_map([robot.as_str()], |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, i64>(1)? as u64)))?
            .collect::<Result<_, _>>()?;
        Ok(v)
    }

    fn resume_state(&self) -> Result<ResumeState, StoreError> {
        let conn = self.reader();
        let max_site_track_id: Option<i64> =
            conn.query_row("SELECT max(track_id) FROM site_tracks", [], |r| r.get(0)).optional()?.flatten();
        let mut stmt = conn.prepare(
            "SELECT robot_id, run_id, max(seq) FROM frames f
             WHERE run_id = (SELECT max(run_id) FROM frames g WHERE g.robot_id = f.robot_id) GROUP BY robot_id",
        )?;
        let robots = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)? as u64, r.get::<_, i64>(2)? as u64)))?
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .filter_map(|(robot, run, seq)| Some((Id::parse(&robot)?, run, seq)))
            .collect();
        let reserved: Option<i64> =
            conn.query_row("SELECT value FROM meta WHERE key = 'site_track_ids_reserved'", [], |r| r.get(0)).optional()?;
        let max_id = max_site_track_id.unwrap_or(0).max(reserved.unwrap_or(0)).max(0) as u64;
        // Each robot's transform set last.
        let mut stmt = conn.prepare(
            "SELECT robot_id, run_id, x, y, yaw, set_by, set_ns FROM run_transforms t
             WHERE set_ns = (SELECT max(set_ns) FROM run_transforms u WHERE u.robot_id = t.robot_id)",
        )?;
        let run_transforms = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)? as u64,
                    [r.get::<_, f64>(2)?, r.get::<_, f64>(3)?, r.get::<_, f64>(4)?],
                    r.get::<_, String>(5)?,
                    r.get::<_, i64>(6)?,
                ))
            })?
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .filter_map(|(robot, run_id, site_from_map, set_by, set_ns)| {
                Some(RunTransformRecord { robot_id: Id::parse(&robot)?, run_id, site_from_map, set_by, set_ns })
            })
            .collect();
        Ok(ResumeState { max_site_track_id: max_id, robots, run_transforms })
    }

    fn safety_changes(&self, from_ns: i64, to_ns: i64, limit: usize) -> Result<Vec<SafetyRecord>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(
            "SELECT robot_id, run_id, seq, stamp_ns, level, reason, nearest_m, speed_limit_mps FROM safety
             WHERE stamp_ns >= ?1 AND stamp_ns <= ?2 ORDER BY stamp_ns, robot_id LIMIT ?3",
        )?;
        let raw = stmt
            .query_map(params![from_ns, to_ns, i64::try_from(limit).unwrap_or(i64::MAX)], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, String>(4)?,
                    r.get::<_, String>(5)?,
                    r.get::<_, Option<f64>>(6)?,
                    r.get::<_, f64>(7)?,
                ))
            })?
            .collect::<Result<Vec<_>, _>>()?;
        raw.into_iter()
            .map(|(robot, run, seq, stamp_ns, level, reason, nearest, limit)| {
                Ok(SafetyRecord {
                    robot_id: Id::parse(&robot).ok_or(StoreError::Corrupt("safety.robot_id"))?,
                    run_id: run as u64,
                    seq: seq as u64,
                    stamp_ns,
                    level: parse_safety_level(&level).ok_or(StoreError::Corrupt("safety.level"))?,
                    reason: parse_safety_reason(&reason).ok_or(StoreError::Corrupt("safety.reason"))?,
                    nearest_distance_m: nearest,
                    speed_limit_mps: limit,
                })
            })
            .collect()
    }

    fn alerts(&self, q: &AlertQuery) -> Result<Vec<StoredAlert>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(&format!(
            "SELECT {ALERT_COLUMNS} FROM alerts a {ALERT_JOINS}
             WHERE a.started_ns <= ?2 AND (a.ended_ns IS NULL OR a.ended_ns >= ?1)
               AND (?3 IS NULL OR a.kind = ?3) AND (?4 IS NULL OR a.zone_id = ?4) AND (?5 IS NULL OR a.robot_id = ?5)
               AND (?6 IS NULL OR a.track_id = ?6)
               AND (?7 IS NULL OR (?7 = 'active' AND a.ended_ns IS NULL) OR (?7 = 'ended' AND a.ended_ns IS NOT NULL)
                    OR (?7 = 'open' AND ack.alert_id IS NULL AND res.alert_id IS NULL)
                    OR (?7 = 'acknowledged' AND ack.alert_id IS NOT NULL AND res.alert_id IS NULL)
                    OR (?7 = 'resolved' AND res.alert_id IS NOT NULL))
             ORDER BY a.started_ns DESC, a.id LIMIT ?8"
        ))?;
        let rows = stmt
            .query_map(
                params![
                    q.from_ns,
                    q.to_ns,
                    q.kind.map(AlertKind::as_str),
                    q.zone.as_ref().map(Id::as_str),
                    q.robot.as_ref().map(Id::as_str),
                    q.track.map(|t| t as i64),
                    q.state.map(AlertState::as_str),
                    i64::try_from(q.limit).unwrap_or(i64::MAX)
                ],
                alert_row,
            )?
            .collect::<Result<Vec<_>, _>>()?;
        rows.into_iter().map(finish_alert).collect()
    }

    fn alert(&self, id: &str) -> Result<Option<StoredAlert>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(&format!("SELECT {ALERT_COLUMNS} FROM alerts a {ALERT_JOINS} WHERE a.id = ?1"))?;
        stmt.query_row([id], alert_row).optional()?.map(finish_alert).transpose()
    }

    fn put_alert_action(&self, alert_id: &str, a: &AlertAction) -> Result<bool, StoreError> {
        let n = self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT OR IGNORE INTO alert_actions (alert_id, action, user_name, comment, at_ns) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![alert_id, a.kind.as_str(), a.user, a.comment, a.at_ns],
        )?;
        Ok(n == 1)
    }

    fn zones(&self) -> Result<Vec<ZoneRecord>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached("SELECT id, spec, set_by, set_ns FROM zones ORDER BY id")?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?
            .collect::<Result<Vec<(String, String, String, i64)>, _>>()?;
        rows.into_iter()
            .map(|(id, spec, set_by, set_ns)| {
                Ok(ZoneRecord { id: Id::parse(&id).ok_or(StoreError::Corrupt("zones.id"))?, spec, set_by, set_ns })
            })
            .collect()
    }

    fn put_zone(&self, z: &ZoneRecord) -> Result<(), StoreError> {
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT OR REPLACE INTO zones (id, spec, set_by, set_ns) VALUES (?1, ?2, ?3, ?4)",
            params![z.id.as_str(), z.spec, z.set_by, z.set_ns],
        )?;
        Ok(())
    }

    fn delete_zone(&self, id: &Id) -> Result<bool, StoreError> {
        let n = self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute("DELETE FROM zones WHERE id = ?1", [id.as_str()])?;
        Ok(n == 1)
    }

    fn put_mute(&self, m: &MuteRecord) -> Result<(), StoreError> {
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT OR REPLACE INTO zone_mutes (zone_id, from_ns, until_ns, user_name, comment) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![m.zone_id.as_str(), m.from_ns, m.until_ns, m.user, m.comment],
        )?;
        Ok(())
    }

    fn enqueue_webhooks(&self, events: &[(String, String)], urls: &[String], now_ns: i64) -> Result<u64, StoreError> {
        let mut conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let tx = conn.transaction()?;
        let mut n = 0;
        {
            let mut add = tx.prepare_cached(
                "INSERT OR IGNORE INTO webhook_outbox (event_id, url, body, created_ns, next_ns) VALUES (?1, ?2, ?3, ?4, ?4)",
            )?;
            for (id, body) in events {
                for url in urls {
                    n += add.execute(params![id, url, body, now_ns])? as u64;
                }
            }
        }
        tx.commit()?;
        Ok(n)
    }

    fn due_webhooks(&self, now_ns: i64, limit: usize) -> Result<Vec<WebhookDelivery>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(
            "SELECT event_id, url, body, attempts FROM webhook_outbox
             WHERE delivered_ns IS NULL AND given_up = 0 AND next_ns <= ?1 ORDER BY next_ns, created_ns LIMIT ?2",
        )?;
        let rows = stmt.query_map(params![now_ns, i64::try_from(limit).unwrap_or(i64::MAX)], |r| {
            Ok(WebhookDelivery { event_id: r.get(0)?, url: r.get(1)?, body: r.get(2)?, attempts: r.get(3)? })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    fn webhook_attempt(&self, event_id: &str, url: &str, outcome: &WebhookOutcome) -> Result<(), StoreError> {
        let conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let (sql, value, error): (&str, Option<i64>, Option<&str>) = match outcome {
            WebhookOutcome::Delivered { at_ns } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, delivered_ns = ?3, last_error = ?4 WHERE event_id = ?1 AND url = ?2",
                Some(*at_ns),
                None,
            ),
            WebhookOutcome::Retry { next_ns, error } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, next_ns = ?3, last_error = ?4 WHERE event_id = ?1 AND url = ?2",
                Some(*next_ns),
                Some(error),
            ),
            WebhookOutcome::GaveUp { error } => (
                "UPDATE webhook_outbox SET attempts = attempts + 1, given_up = 1, delivered_ns = ?3, last_error = ?4 WHERE event_id = ?1 AND url = ?2",
                None,
                Some(error),
            ),
        };
        conn.execute(sql, params![event_id, url, value, error])?;
        Ok(())
    }

    fn person_updates(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::PersonUpdate>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(
            "SELECT track_id, stamp_ns, x, y, vx, vy FROM site_tracks
             WHERE stamp_ns >= ?1 AND stamp_ns <= ?2 AND label = 'person' ORDER BY track_id, stamp_ns, row",
        )?;
        let rows = stmt.query_map(params![from_ns, to_ns], |r| {
            Ok(crate::reports::PersonUpdate {
                track_id: r.get::<_, i64>(0)? as u64,
                stamp_ns: r.get(1)?,
                position: [r.get(2)?, r.get(3)?],
                velocity: [r.get(4)?, r.get(5)?],
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    fn robot_fixes(&self, from_ns: i64, to_ns: i64) -> Result<Vec<crate::reports::RobotFix>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached(
            "SELECT robot_id, stamp_ns, x, y FROM frames WHERE stamp_ns >= ?1 AND stamp_ns <= ?2 ORDER BY robot_id, stamp_ns, run_id, seq",
        )?;
        let rows = stmt
            .query_map(params![from_ns, to_ns], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, [r.get(2)?, r.get(3)?])))?
            .collect::<Result<Vec<(String, i64, [f64; 2])>, _>>()?;
        rows.into_iter()
            .map(|(robot, stamp_ns, position)| {
                Ok(crate::reports::RobotFix {
                    robot_id: Id::parse(&robot).ok_or(StoreError::Corrupt("frames.robot_id"))?,
                    stamp_ns,
                    position,
                })
            })
            .collect()
    }

    fn mutes(&self) -> Result<Vec<MuteRecord>, StoreError> {
        let conn = self.reader();
        // SQLite takes the bare columns from the row that holds the MAX.
        let mut stmt = conn.prepare_cached(
            "SELECT zone_id, MAX(from_ns), until_ns, user_name, comment FROM zone_mutes GROUP BY zone_id ORDER BY zone_id",
        )?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)))?
            .collect::<Result<Vec<(String, i64, i64, String, String)>, _>>()?;
        rows.into_iter()
            .map(|(zone, from_ns, until_ns, user, comment)| {
                Ok(MuteRecord {
                    zone_id: Id::parse(&zone).ok_or(StoreError::Corrupt("zone_mutes.zone_id"))?,
                    from_ns,
                    until_ns,
                    user,
                    comment,
                })
            })
            .collect()
    }

    fn heatmap(&self, from_ns: i64, to_ns: i64, label: Option<Label>, cell_m: f64) -> Result<Vec<(i64, i64, u64)>, StoreError> {
        let conn = self.reader();
        // floor() by offsetting: casts truncate toward zero.
        let mut stmt = conn.prepare_cached(
            "SELECT CAST(x / ?3 + 1000000 AS INTEGER) - 1000000 AS ix, CAST(y / ?3 + 1000000 AS INTEGER) - 1000000 AS iy, count(*)
             FROM site_tracks WHERE stamp_ns >= ?1 AND stamp_ns <= ?2 AND (?4 IS NULL OR label = ?4)
             GROUP BY ix, iy",
        )?;
        let cells = stmt
            .query_map(params![from_ns, to_ns, cell_m, label.map(Label::as_str)], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get::<_, i64>(2)? as u64))
            })?
            .collect::<Result<_, _>>()?;
        Ok(cells)
    }

    fn put_token(&self, t: &TokenRecord) -> Result<(), StoreError> {
        let scopes: Vec<&str> = t.scopes.iter().map(|s| s.as_str()).collect();
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT INTO tokens (id, user_name, sites, scopes, sha256, created_ns, revoked) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![t.id, t.user, t.sites.join(","), scopes.join(","), t.sha256, t.created_ns, t.revoked],
        )?;
        Ok(())
    }

    fn tokens(&self) -> Result<Vec<TokenRecord>, StoreError> {
        let conn = self.reader();
        let mut stmt =
            conn.prepare_cached("SELECT id, user_name, sites, scopes, sha256, created_ns, revoked FROM tokens ORDER BY created_ns")?;
        let rows = stmt
            .query_map([], |r| {
                Ok((r.get::<_, String>(0)?, r.get(1)?, r.get::<_, String>(2)?, r.get::<_, String>(3)?, r.get(4)?, r.get(5)?, r.get(6)?))
            })?
            .collect::<Result<Vec<(String, String, String, String, String, i64, bool)>, _>>()?;
        rows.into_iter()
            .map(|(id, user, sites, scopes, sha256, created_ns, revoked)| {
                let scopes =
                    scopes.split(',').map(|s| Scope::parse(s).ok_or(StoreError::Corrupt("tokens.scopes"))).collect::<Result<_, _>>()?;
                Ok(TokenRecord { id, user, sites: sites.split(',').map(str::to_string).collect(), scopes, sha256, created_ns, revoked })
            })
            .collect()
    }

    fn set_max_size_mb(&self, max_mb: Option<u64>) -> Result<(), StoreError> {
        let conn = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let page: i64 = conn.pragma_query_value(None, "page_size", |r| r.get(0))?;
        // SQLite's own ceiling when uncapped.
        let pages = max_mb.map_or(0xFFFF_FFFE_i64, |mb| (i64::try_from(mb).unwrap_or(i64::MAX / 2) * 1_000_000 / page.max(512)).max(1));
        let _: i64 = conn.query_row(&format!("PRAGMA max_page_count = {pages}"), [], |r| r.get(0))?;
        Ok(())
    }

    fn reserve_site_track_ids(&self, id: u64) -> Result<(), StoreError> {
        let id = i64::try_from(id).unwrap_or(i64::MAX);
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT INTO meta (key, value) VALUES ('site_track_ids_reserved', ?1)
             ON CONFLICT (key) DO UPDATE SET value = max(value, excluded.value)",
            params![id],
        )?;
        Ok(())
    }

    fn close_open_alerts(&self, reason: &str) -> Result<u64, StoreError> {
        let n = self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "UPDATE alerts SET end_reason = ?1,
                ended_ns = max(started_ns, coalesce((SELECT max(stamp_ns) FROM frames), started_ns))
             WHERE ended_ns IS NULL",
            params![reason],
        )?;
        Ok(n as u64)
    }

    fn robot_poses(&self, from_ns: i64, to_ns: i64) -> Result<Vec<StoredPose>, StoreError> {
        let conn = self.reader();
        // SQLite takes the bare columns from the row that holds the MAX.
        let mut stmt = conn.prepare_cached(
            "SELECT robot_id, MAX(stamp_ns), x, y, yaw FROM frames WHERE stamp_ns BETWEEN ?1 AND ?2 GROUP BY robot_id ORDER BY robot_id",
        )?;
        let rows = stmt
            .query_map(params![from_ns, to_ns], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, [r.get(2)?, r.get(3)?, r.get(4)?])))?
            .collect::<Result<Vec<(String, i64, [f64; 3])>, _>>()?;
        rows.into_iter()
            .map(|(robot, stamp_ns, pose_site)| {
                Ok(StoredPose { robot_id: Id::parse(&robot).ok_or(StoreError::Corrupt("robot_id"))?, stamp_ns, pose_site })
            })
            .collect()
    }

    fn plan(&self) -> Result<Option<PlanRecord>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached("SELECT geojson, set_by, set_ns FROM site_plan WHERE id = 1")?;
        let mut rows = stmt.query_map([], |r| Ok(PlanRecord { geojson: r.get(0)?, set_by: r.get(1)?, set_ns: r.get(2)? }))?;
        Ok(rows.next().transpose()?)
    }

    fn put_plan(&self, p: &PlanRecord) -> Result<(), StoreError> {
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT OR REPLACE INTO site_plan (id, geojson, set_by, set_ns) VALUES (1, ?1, ?2, ?3)",
            params![p.geojson, p.set_by, p.set_ns],
        )?;
        Ok(())
    }

    fn plan_image(&self) -> Result<Option<PlanImageRecord>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn
            .prepare_cached("SELECT media_type, length(data), width, height, points, set_by, set_ns FROM site_plan_image WHERE id = 1")?;
        let row = stmt
            .query_row([], |r| {
                Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?, r.get(2)?, r.get(3)?, r.get::<_, String>(4)?, r.get(5)?, r.get(6)?))
            })
            .optional()?;
        let Some((media_type, bytes, width, height, points, set_by, set_ns)) = row else { return Ok(None) };
        let points: [[f64; 4]; 2] = serde_json::from_str(&points).map_err(|_| StoreError::Corrupt("site_plan_image.points"))?;
        let bytes = usize::try_from(bytes).map_err(|_| StoreError::Corrupt("site_plan_image.data"))?;
        Ok(Some(PlanImageRecord { media_type, bytes, width, height, points, set_by, set_ns }))
    }

    fn plan_image_data(&self) -> Result<Option<(String, Vec<u8>)>, StoreError> {
        let conn = self.reader();
        let mut stmt = conn.prepare_cached("SELECT media_type, data FROM site_plan_image WHERE id = 1")?;
        Ok(stmt.query_row([], |r| Ok((r.get(0)?, r.get(1)?))).optional()?)
    }

    fn put_plan_image(&self, p: &PlanImageRecord, data: &[u8]) -> Result<(), StoreError> {
        let points = serde_json::to_string(&p.points).map_err(|_| StoreError::Corrupt("site_plan_image.points"))?;
        self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute(
            "INSERT OR REPLACE INTO site_plan_image (id, media_type, data, width, height, points, set_by, set_ns)
             VALUES (1, ?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![p.media_type, data, p.width, p.height, points, p.set_by, p.set_ns],
        )?;
        Ok(())
    }

    fn revoke_token(&self, id: &str) -> Result<bool, StoreError> {
        let n =
            self.writer.lock().unwrap_or_else(|p| p.into_inner()).execute("UPDATE tokens SET revoked = 1 WHERE id = ?1", params![id])?;
        Ok(n > 0)
    }
}

/// What a store holds beside its [`Record`]s (for `site-server migrate`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoreExtras {
    /// What was done to alerts, by alert id.
    pub alert_actions: Vec<(String, AlertAction)>,
    /// The zones.
    pub zones: Vec<ZoneRecord>,
    /// Every mute (not only each zone's latest).
    pub mutes: Vec<MuteRecord>,
    /// The API tokens (hashes).
    pub tokens: Vec<TokenRecord>,
    /// The site plan.
    pub plan: Option<PlanRecord>,
    /// The plan image and its file.
    pub plan_image: Option<(PlanImageRecord, Vec<u8>)>,
    /// Site-track ids reserved (never to be given again).
    pub reserved_ids: u64,
}

impl SqliteStore {
    /// Everything this store holds, as the records that wrote it, in pages of about
    /// `page` rows handed to `sink` in an order a fresh store can take them (frames with
    /// their observations, site-track updates in stamp order, alerts, safety changes,
    /// transforms, merges), then the rest. One read transaction: a consistent copy even
    /// while a server writes.
    pub fn export(&self, page: usize, sink: &mut dyn FnMut(Vec<Record>) -> Result<(), StoreError>) -> Result<StoreExtras, StoreError> {
        let mut conn = self.reader();
        let tx = conn.transaction()?;
        let page = page.max(1);
        let mut out: Vec<Record> = Vec::new();
        let mut rows = 0usize;
        let mut flush = |out: &mut Vec<Record>, rows: &mut usize, force: bool| -> Result<(), StoreError> {
            if !out.is_empty() && (force || *rows >= page) {
                sink(std::mem::take(out))?;
                *rows = 0;
            }
            Ok(())
        };
        {
            let mut stmt = tx.prepare(
                "SELECT f.robot_id, f.run_id, f.seq, f.stamp_ns, coalesce(f.robot_stamp_ns, f.stamp_ns), f.received_ns, f.x, f.y, f.yaw, f.late,
                        o.track_id, o.site_track_id, o.label, o.confidence, o.x, o.y, o.vx, o.vy, o.half_width, o.state,
                        o.cov_xx, o.cov_xy, o.cov_yy, o.lidar, o.camera
                 FROM frames f LEFT JOIN observations o USING (robot_id, run_id, seq) ORDER BY f.robot_id, f.run_id, f.seq, o.track_id",
            )?;
            let mut q = stmt.query([])?;
            let mut current: Option<FrameRecord> = None;
            while let Some(r) = q.next()? {
                let robot: String = r.get(0)?;
                let (run_id, seq) = (r.get::<_, i64>(1)? as u64, r.get::<_, i64>(2)? as u64);
                let same = current.as_ref().is_some_and(|f| f.robot_id.as_str() == robot && f.run_id == run_id && f.seq == seq);
                if !same {
                    if let Some(f) = current.take() {
                        rows += 1 + f.observations.len();
                        out.push(Record::Frame(f));
                        flush(&mut out, &mut rows, false)?;
                    }
                    current = Some(FrameRecord {
                        robot_id: Id::parse(&robot).ok_or(StoreError::Corrupt("frames.robot_id"))?,
                        run_id,
                        seq,
                        stamp_ns: r.get(3)?,
                        robot_stamp_ns: r.get(4)?,
                        received_ns: r.get(5)?,
                        pose_site: [r.get(6)?, r.get(7)?, r.get(8)?],
                        late: r.get(9)?,
                        observations: Vec::new(),
                        backfill: Vec::new(),
                    });
                }
                if let (Some(f), Some(track_id)) = (current.as_mut(), r.get::<_, Option<i64>>(10)?) {
                    let label: String = r.get(12)?;
                    let state: String = r.get(19)?;
                    f.observations.push(ObservationRecord {
                        track_id: track_id as u64,
                        site_track_id: r.get::<_, Option<i64>>(11)?.map(|v| v as u64),
                        label: label_from(&label)?,
                        confidence: r.get::<_, f64>(13)? as f32,
                        position: [r.get(14)?, r.get(15)?],
                        velocity: [r.get(16)?, r.get(17)?],
                        half_width: r.get(18)?,
                        state: parse_state(&state).ok_or(StoreError::Corrupt("observations.state"))?,
                        covariance: [r.get(20)?, r.get(21)?, r.get(22)?],
                        lidar: r.get(23)?,
                        camera: r.get(24)?,
                    });
                }
            }
            if let Some(f) = current.take() {
                rows += 1 + f.observations.len();
                out.push(Record::Frame(f));
            }
            flush(&mut out, &mut rows, true)?;
        }
        {
            let mut stmt = tx.prepare(&format!("SELECT {TRACK_COLUMNS} FROM site_tracks ORDER BY stamp_ns, row"))?;
            let mut q = stmt.query([])?;
            let mut tracks = Vec::new();
            while let Some(r) = q.next()? {
                tracks.push(finish_track(row_to_track(r)?)?.track);
                if tracks.len() >= page {
                    sink(vec![Record::SiteTracks(std::mem::take(&mut tracks))])?;
                }
            }
            if !tracks.is_empty() {
                sink(vec![Record::SiteTracks(tracks)])?;
            }
        }
        drop(tx);
        drop(conn);
        let alerts = self.alerts(&AlertQuery::range(i64::MIN, i64::MAX, usize::MAX))?;
        let mut alert_actions = Vec::new();
        for a in &alerts {
            for action in [&a.acknowledged, &a.resolved].into_iter().flatten() {
                alert_actions.push((a.alert.id(), action.clone()));
            }
        }
        for chunk in alerts.chunks(page) {
            sink(chunk.iter().map(|a| Record::Alert(a.alert.clone())).collect())?;
        }
        for chunk in self.safety_changes(i64::MIN, i64::MAX, usize::MAX)?.chunks(page) {
            sink(chunk.iter().cloned().map(Record::Safety).collect())?;
        }
        let conn = self.reader();
        let transforms = conn
            .prepare("SELECT robot_id, run_id, x, y, yaw, set_by, set_ns FROM run_transforms ORDER BY set_ns")?
            .query_map([], |r| {
                Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?, [r.get(2)?, r.get(3)?, r.get(4)?], r.get::<_, String>(5)?, r.get(6)?))
            })?
            .collect::<Result<Vec<(String, i64, [f64; 3], String, i64)>, _>>()?;
        let merges = conn
            .prepare("SELECT merged, into_id, stamp_ns FROM merges ORDER BY stamp_ns, merged")?
            .query_map([], |r| {
                Ok(MergeRecord { merged: r.get::<_, i64>(0)? as u64, into: r.get::<_, i64>(1)? as u64, stamp_ns: r.get(2)? })
            })?
            .collect::<Result<Vec<_>, _>>()?;
        let mutes = conn
            .prepare("SELECT zone_id, from_ns, until_ns, user_name, comment FROM zone_mutes ORDER BY zone_id, from_ns")?
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)))?
            .collect::<Result<Vec<(String, i64, i64, String, String)>, _>>()?;
        let reserved: Option<i64> =
            conn.query_row("SELECT value FROM meta WHERE key = 'site_track_ids_reserved'", [], |r| r.get(0)).optional()?;
        drop(conn);
        let mut records = Vec::new();
        for (robot, run_id, site_from_map, set_by, set_ns) in transforms {
            let robot_id = Id::parse(&robot).ok_or(StoreError::Corrupt("run_transforms.robot_id"))?;
            records.push(Record::RunTransform(RunTransformRecord { robot_id, run_id: run_id as u64, site_from_map, set_by, set_ns }));
        }
        records.extend(merges.into_iter().map(Record::Merge));
        for chunk in records.chunks(page) {
            sink(chunk.to_vec())?;
        }
        let plan_image = match (self.plan_image()?, self.plan_image_data()?) {
            (Some(image), Some((_, data))) => Some((image, data)),
            _ => None,
        };
        Ok(StoreExtras {
            alert_actions,
            zones: self.zones()?,
            mutes: mutes
                .into_iter()
                .map(|(zone, from_ns, until_ns, user, comment)| {
                    Ok(MuteRecord {
                        zone_id: Id::parse(&zone).ok_or(StoreError::Corrupt("zone_mutes.zone_id"))?,
                        from_ns,
                        until_ns,
                        user,
                        comment,
                    })
                })
                .collect::<Result<_, StoreError>>()?,
            tokens: self.tokens()?,
            plan: self.plan()?,
            plan_image,
            reserved_ids: u64::try_from(reserved.unwrap_or(0)).unwrap_or(0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pg_store::{PgOptions, PgStore};
    use nalgebra::{Matrix2, Vector2};

    /// A store under test: SQLite in a directory of its own, or PostgreSQL (the test
    /// binary's server) under a site of its own.
    enum TestStore {
        Sqlite(SqliteStore, tempfile::TempDir),
        Pg(Box<PgStore>, PgOptions),
    }

    impl std::ops::Deref for TestStore {
        type Target = dyn Store;
        fn deref(&self) -> &(dyn Store + 'static) {
            match self {
                TestStore::Sqlite(s, _) => s,
                TestStore::Pg(s, _) => s.as_ref(),
            }
        }
    }

    impl TestStore {
        /// The same store closed and opened again.
        fn reopen(self) -> Self {
            match self {
                TestStore::Sqlite(s, dir) => {
                    drop(s);
                    TestStore::Sqlite(SqliteStore::open(dir.path()).unwrap(), dir)
                }
                TestStore::Pg(s, options) => {
                    let site = s.site().to_string();
                    drop(s);
                    TestStore::Pg(Box::new(PgStore::open(options.clone(), &site).unwrap()), options)
                }
            }
        }

        /// Rows of `table` of this store's site.
        fn count(&self, table: &str) -> i64 {
            match self {
                TestStore::Sqlite(s, _) => s.reader().query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0)).unwrap(),
                TestStore::Pg(s, options) => {
                    let mut c = options.config.connect(postgres::NoTls).unwrap();
                    c.query_one(&format!("SELECT count(*) FROM {table} WHERE site = $1"), &[&s.site()]).unwrap().get(0)
                }
            }
        }
    }

    fn pg_options() -> PgOptions {
        PgOptions::parse(&crate::testing::shared_postgres().url(), None, 2).unwrap()
    }

    /// Each store, fresh.
    fn stores() -> [TestStore; 2] {
        let dir = tempfile::tempdir().unwrap();
        let sqlite = SqliteStore::open(dir.path()).unwrap();
        let options = pg_options();
        let pg = PgStore::open(options.clone(), &crate::testing::unique_site("unit")).unwrap();
        [TestStore::Sqlite(sqlite, dir), TestStore::Pg(Box::new(pg), options)]
    }

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    fn track(id_: u64, stamp_ns: i64, robots: &[&str], label: Label) -> SiteTrack {
        SiteTrack {
            id: id_,
            stamp_ns,
            first_seen_ns: 0,
            position: Vector2::new(1.0, 2.0),
            velocity: Vector2::new(0.1, 0.0),
            covariance: Matrix2::new(0.1, 0.01, 0.01, 0.2),
            label,
            confidence: 0.5,
            state: MotionState::Stationary,
            half_width: 0.3,
            robots: robots.iter().map(|r| id(r)).collect(),
        }
    }

    fn open_alert() -> Alert {
        Alert {
            kind: AlertKind::Proximity,
            track_id: 3,
            robot_id: Some(id("r1")),
            zone_id: None,
            started_ns: 100,
            ended_ns: None,
            min_distance_m: Some(1.5),
            position: [1.0, 2.0],
            end_reason: None,
        }
    }

    fn bare(alerts: Vec<StoredAlert>) -> Vec<Alert> {
        alerts.into_iter().map(|a| a.alert).collect()
    }

    fn frame(robot: &str, run_id: u64, seq: u64) -> FrameRecord {
        FrameRecord {
            robot_id: id(robot),
            run_id,
            seq,
            stamp_ns: seq as i64 * 100,
            robot_stamp_ns: seq as i64 * 100,
            received_ns: seq as i64 * 100 + 5,
            pose_site: [0.0, 0.0, 0.0],
            late: false,
            observations: vec![ObservationRecord {
                track_id: 1,
                site_track_id: Some(4),
                label: Label::Person,
                confidence: 0.9,
                position: [1.0, 1.0],
                velocity: [0.0, 0.0],
                half_width: 0.3,
                state: MotionState::Moving,
                covariance: [0.1, 0.0, 0.1],
                lidar: true,
                camera: false,
            }],
            backfill: Vec::new(),
        }
    }

    #[test]
    fn rows_round_trip_and_a_frame_received_twice_is_stored_once() {
        for s in stores() {
            let n = s.append(&[Record::Frame(frame("r1", 9, 0)), Record::Frame(frame("r1", 9, 1))]).unwrap();
            assert_eq!(n, 4);
            assert_eq!(s.append(&[Record::Frame(frame("r1", 9, 1))]).unwrap(), 0);
            s.append(&[Record::SiteTracks(vec![track(4, 50, &["r1", "r2"], Label::Person)])]).unwrap();
            assert_eq!(s.frame_seqs(&id("r1")).unwrap(), vec![(9, 0), (9, 1)]);
            let t = s.trajectory(4, 0, 100, 10).unwrap();
            assert_eq!(t, vec![track(4, 50, &["r1", "r2"], Label::Person)]);
            let r = s.resume_state().unwrap();
            assert_eq!(r, ResumeState { max_site_track_id: 4, robots: vec![(id("r1"), 9, 1)], run_transforms: vec![] });
            // Transforms set per run and merges are stored; the newest transform of a robot
            // is what a restart resumes with.
            let t = |run_id, x, set_ns| RunTransformRecord {
                robot_id: id("r1"),
                run_id,
                site_from_map: [x, 2.0, 0.5],
                set_by: "ops".into(),
                set_ns,
            };
            s.append(&[Record::RunTransform(t(8, 1.0, 10)), Record::RunTransform(t(9, 3.0, 20))]).unwrap();
            s.append(&[
                Record::Merge(MergeRecord { merged: 5, into: 4, stamp_ns: 60 }),
                Record::Merge(MergeRecord { merged: 4, into: 2, stamp_ns: 70 }),
            ])
            .unwrap();
            assert_eq!(s.resume_state().unwrap().run_transforms, vec![t(9, 3.0, 20)]);
            assert_eq!(s.merges_of(5).unwrap(), (Some(2), vec![]));
            assert_eq!(s.merges_of(4).unwrap(), (Some(2), vec![5]));
            assert_eq!(s.merges_of(2).unwrap(), (None, vec![4]));
            // A late frame's backfilled history is written with the frame, once.
            let late = FrameRecord { late: true, backfill: vec![track(7, 250, &["r1"], Label::Person)], ..frame("r1", 9, 2) };
            assert_eq!(s.append(&[Record::Frame(late.clone())]).unwrap(), 3);
            assert_eq!(s.append(&[Record::Frame(late)]).unwrap(), 0);
            // The same late frame twice in one batch: stored once, its backfill once.
            let twice = FrameRecord { late: true, backfill: vec![track(8, 350, &["r1"], Label::Person)], ..frame("r1", 9, 3) };
            assert_eq!(s.append(&[Record::Frame(twice.clone()), Record::Frame(twice)]).unwrap(), 3);
            assert_eq!(s.trajectory(8, 0, 1000, 10).unwrap().len(), 1);
            assert_eq!(s.trajectory(7, 0, 1000, 10).unwrap(), vec![track(7, 250, &["r1"], Label::Person)]);
        }
    }

    #[test]
    fn history_filters_and_pages_with_a_keyset_cursor() {
        for s in stores() {
            let mut tracks = Vec::new();
            for k in 0..10 {
                let robots: &[&str] = if k % 2 == 0 { &["robot_1"] } else { &["robot-2", "robot1"] };
                tracks.push(track(k, (k as i64 / 2) * 10, robots, if k < 8 { Label::Person } else { Label::Unknown }));
            }
            s.append(&[Record::SiteTracks(tracks)]).unwrap();
            let q = HistoryQuery { from_ns: 0, to_ns: 1000, robot: None, label: None, limit: 3, after: None };
            let mut seen = Vec::new();
            let mut cursor = None;
            loop {
                let page = s.history(&HistoryQuery { after: cursor, ..q.clone() }).unwrap();
                let more = page.len() > 3;
                seen.extend(page.iter().take(3).map(|r| r.track.id));
                if !more {
                    break;
                }
                let last = &page[2];
                cursor = Some((last.track.stamp_ns, last.row));
            }
            assert_eq!(seen, (0..10).collect::<Vec<_>>(), "every row once, in order");
            // `_` is not a wildcard: robot_1 matches only robot_1.
            let r1 = s.history(&HistoryQuery { robot: Some(id("robot_1")), limit: 100, ..q.clone() }).unwrap();
            assert_eq!(r1.iter().map(|r| r.track.id).collect::<Vec<_>>(), vec![0, 2, 4, 6, 8]);
            let unknown = s.history(&HistoryQuery { label: Some(Label::Unknown), limit: 100, ..q.clone() }).unwrap();
            assert_eq!(unknown.len(), 2);
            let range = s.history(&HistoryQuery { from_ns: 10, to_ns: 20, limit: 100, ..q }).unwrap();
            assert_eq!(range.len(), 4);
        }
    }

    #[test]
    fn alerts_are_upserted_and_found_by_overlap_and_the_heatmap_counts_cells() {
        for s in stores() {
            let a = open_alert();
            s.append(&[Record::Alert(a.clone())]).unwrap();
            assert_eq!(bare(s.alerts(&AlertQuery::range(500, 600, 10)).unwrap()), vec![a.clone()], "active: overlaps any later range");
            let closed = Alert { ended_ns: Some(200), min_distance_m: Some(0.9), ..a };
            s.append(&[Record::Alert(closed.clone())]).unwrap();
            assert_eq!(bare(s.alerts(&AlertQuery::range(0, 1000, 10)).unwrap()), vec![closed]);
            assert!(s.alerts(&AlertQuery::range(300, 400, 10)).unwrap().is_empty());

            let mut t =
                vec![track(1, 10, &["r1"], Label::Person), track(1, 20, &["r1"], Label::Person), track(2, 30, &["r1"], Label::Unknown)];
            t[1].position = Vector2::new(-0.2, 2.0);
            s.append(&[Record::SiteTracks(t)]).unwrap();
            let mut cells = s.heatmap(0, 100, Some(Label::Person), 0.5).unwrap();
            cells.sort();
            assert_eq!(cells, vec![(-1, 4, 1), (2, 4, 1)]);
            assert_eq!(s.heatmap(0, 100, None, 0.5).unwrap().iter().map(|c| c.2).sum::<u64>(), 3);
        }
    }

    #[test]
    fn open_alerts_close_at_the_last_stamp_and_reserved_ids_are_not_reused() {
        for store in stores() {
            let open = open_alert();
            store.append(&[Record::Frame(frame("r1", 1, 9)), Record::Alert(open)]).unwrap();
            assert_eq!(store.close_open_alerts("restart").unwrap(), 1);
            let a = &store.alerts(&AlertQuery::range(0, i64::MAX, 10)).unwrap()[0].alert;
            assert_eq!((a.ended_ns, a.end_reason.as_deref()), (Some(900), Some("restart")), "ended at the last frame's stamp");
            assert_eq!(store.close_open_alerts("restart").unwrap(), 0);
            store.append(&[Record::SiteTracks(vec![track(7, 1, &["r1"], Label::Person)])]).unwrap();
            assert_eq!(store.resume_state().unwrap().max_site_track_id, 7);
            store.reserve_site_track_ids(500).unwrap();
            store.reserve_site_track_ids(200).unwrap();
            let store = store.reopen();
            assert_eq!(store.resume_state().unwrap().max_site_track_id, 500, "the reservation survives and never goes back");
        }
    }

    #[test]
    fn alerts_are_filtered_by_kind_zone_robot_track_and_workflow_state() {
        for s in stores() {
            let near = open_alert();
            let intrusion = Alert {
                kind: AlertKind::Intrusion,
                track_id: 4,
                robot_id: None,
                zone_id: Some(id("pit")),
                started_ns: 150,
                ended_ns: Some(300),
                min_distance_m: None,
                position: [5.0, 5.0],
                end_reason: None,
            };
            s.append(&[Record::Alert(near.clone()), Record::Alert(intrusion.clone())]).unwrap();
            let q = |f: &dyn Fn(&mut AlertQuery)| {
                let mut q = AlertQuery::range(0, 1000, 10);
                f(&mut q);
                let rows = s.alerts(&q).unwrap();
                assert!(rows.iter().all(|a| q.admits(a)), "the in-memory filter agrees");
                rows.into_iter().map(|a| a.alert.id()).collect::<Vec<_>>()
            };
            assert_eq!(q(&|_| {}), vec![intrusion.id(), near.id()], "newest first");
            assert_eq!(q(&|q| q.kind = Some(AlertKind::Intrusion)), vec![intrusion.id()]);
            assert_eq!(q(&|q| q.zone = Some(id("pit"))), vec![intrusion.id()]);
            assert_eq!(q(&|q| q.robot = Some(id("r1"))), vec![near.id()]);
            assert_eq!(q(&|q| q.track = Some(4)), vec![intrusion.id()]);
            assert_eq!(q(&|q| q.state = Some(AlertState::Active)), vec![near.id()]);
            assert_eq!(q(&|q| q.state = Some(AlertState::Ended)), vec![intrusion.id()]);
            // Acknowledged by one user once; then resolved.
            let ack = AlertAction { kind: ActionKind::Acknowledge, user: "ana".into(), comment: "on my way".into(), at_ns: 400 };
            assert!(s.put_alert_action(&intrusion.id(), &ack).unwrap());
            assert!(!s.put_alert_action(&intrusion.id(), &AlertAction { user: "bo".into(), ..ack.clone() }).unwrap(), "the first stays");
            assert_eq!(q(&|q| q.state = Some(AlertState::Open)), vec![near.id()]);
            assert_eq!(q(&|q| q.state = Some(AlertState::Acknowledged)), vec![intrusion.id()]);
            let res = AlertAction { kind: ActionKind::Resolve, user: "ana".into(), comment: "cleared".into(), at_ns: 500 };
            assert!(s.put_alert_action(&intrusion.id(), &res).unwrap());
            assert_eq!(q(&|q| q.state = Some(AlertState::Resolved)), vec![intrusion.id()]);
            assert!(q(&|q| q.state = Some(AlertState::Acknowledged)).is_empty());
            let got = s.alert(&intrusion.id()).unwrap().unwrap();
            assert_eq!((got.alert, got.acknowledged, got.resolved), (intrusion.clone(), Some(ack), Some(res)));
            assert!(s.alert("proximity-9-r1-1").unwrap().is_none());
            // Retention takes the alert and what was done to it together.
            s.purge_before(1000).unwrap();
            assert_eq!(s.count("alert_actions"), 0);
        }
    }

    #[test]
    fn zones_and_mutes_are_stored_replaced_and_deleted() {
        for s in stores() {
            let z = ZoneRecord { id: id("pit"), spec: "{}".into(), set_by: "ana".into(), set_ns: 1 };
            s.put_zone(&z).unwrap();
            s.put_zone(&ZoneRecord { spec: "{\"a\":1}".into(), ..z.clone() }).unwrap();
            s.put_zone(&ZoneRecord { id: id("bay"), ..z.clone() }).unwrap();
            let zones = s.zones().unwrap();
            assert_eq!(zones.iter().map(|z| (z.id.as_str(), z.spec.as_str())).collect::<Vec<_>>(), [("bay", "{}"), ("pit", "{\"a\":1}")]);
            assert!(s.delete_zone(&id("bay")).unwrap());
            assert!(!s.delete_zone(&id("bay")).unwrap());
            let mute = MuteRecord { zone_id: id("pit"), from_ns: 10, until_ns: 100, user: "ana".into(), comment: "crane lift".into() };
            s.put_mute(&mute).unwrap();
            s.put_mute(&MuteRecord { from_ns: 50, until_ns: 50, ..mute.clone() }).unwrap();
            assert_eq!(s.mutes().unwrap(), vec![MuteRecord { from_ns: 50, until_ns: 50, ..mute }], "the latest mute per zone");
        }
    }

    #[test]
    fn webhook_events_are_queued_once_per_hook_and_retried_until_delivered_or_given_up() {
        for s in stores() {
            let urls = ["http://127.0.0.1:1/a".to_string(), "http://127.0.0.1:1/b".to_string()];
            let events = [("e1".to_string(), "{}".to_string()), ("e2".to_string(), "{}".to_string())];
            assert_eq!(s.enqueue_webhooks(&events, &urls, 10).unwrap(), 4);
            assert_eq!(s.enqueue_webhooks(&events[..1], &urls, 20).unwrap(), 0, "an event is queued once");
            assert_eq!(s.due_webhooks(9, 10).unwrap().len(), 0);
            let due = s.due_webhooks(10, 10).unwrap();
            assert_eq!(due.len(), 4);
            s.webhook_attempt("e1", &urls[0], &WebhookOutcome::Delivered { at_ns: 11 }).unwrap();
            s.webhook_attempt("e1", &urls[1], &WebhookOutcome::Retry { next_ns: 100, error: "HTTP 503".into() }).unwrap();
            s.webhook_attempt("e2", &urls[0], &WebhookOutcome::GaveUp { error: "HTTP 500".into() }).unwrap();
            let due = s.due_webhooks(99, 10).unwrap();
            assert_eq!(due.iter().map(|d| (d.event_id.as_str(), d.url.as_str())).collect::<Vec<_>>(), [("e2", urls[1].as_str())]);
            let later = s.due_webhooks(100, 10).unwrap();
            assert_eq!(later.len(), 2);
            assert!(later.iter().any(|d| d.event_id == "e1" && d.attempts == 1));
            // Retention takes what is done (delivered, given up), never what waits.
            s.purge_before(1000).unwrap();
            assert_eq!(s.due_webhooks(i64::MAX, 10).unwrap().len(), 2);
        }
    }

    #[test]
    fn a_database_from_before_zones_is_migrated_and_a_newer_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        {
            // A database as version 7 left it, with a proximity alert in the old table.
            let mut c = open_connection(&dir.path().join("sitetrack.sqlite3"), &SqliteTuning::default()).unwrap();
            for (i, m) in MIGRATIONS.iter().enumerate().take(7) {
                let tx = c.transaction().unwrap();
                tx.execute_batch(m).unwrap();
                tx.pragma_update(None, "user_version", i as i64 + 1).unwrap();
                tx.commit().unwrap();
            }
            c.execute(
                "INSERT INTO alerts (track_id, robot_id, started_ns, ended_ns, min_distance_m, x, y, stamp_ns, end_reason)
                 VALUES (3, 'r1', 100, NULL, 1.5, 1.0, 2.0, 100, NULL)",
                [],
            )
            .unwrap();
        }
        let s = SqliteStore::open(dir.path()).unwrap();
        let version: i64 = s.reader().pragma_query_value(None, "user_version", |r| r.get(0)).unwrap();
        assert_eq!(version, MIGRATIONS.len() as i64);
        let a = s.alert("proximity-3-r1-100").unwrap().expect("the old alert under its id");
        assert_eq!(a.alert, open_alert());
        drop(s);
        let c = Connection::open(dir.path().join("sitetrack.sqlite3")).unwrap();
        c.pragma_update(None, "user_version", MIGRATIONS.len() as i64 + 1).unwrap();
        drop(c);
        let err = SqliteStore::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains("newer than this server") && err.contains("upgrade the server"), "{err}");
    }

    #[test]
    fn retention_purges_old_rows_and_the_store_reopens() {
        for s in stores() {
            s.append(&[Record::Frame(frame("r1", 1, 0)), Record::Frame(frame("r1", 1, 5))]).unwrap();
            s.append(&[Record::SiteTracks(vec![track(1, 0, &["r1"], Label::Person), track(1, 500, &["r1"], Label::Person)])]).unwrap();
            assert_eq!(s.purge_before(100).unwrap(), 3);
            let s = s.reopen();
            assert_eq!(s.frame_seqs(&id("r1")).unwrap(), vec![(1, 5)]);
            assert_eq!(s.trajectory(1, 0, 1000, 10).unwrap().len(), 1);
        }
    }

    #[test]
    fn size_based_retention_deletes_the_oldest_until_the_history_fits() {
        for s in stores() {
            let record = TokenRecord {
                id: "t1".into(),
                user: "u".into(),
                sites: vec!["*".into()],
                scopes: vec![Scope::Read],
                sha256: "00".into(),
                created_ns: 0,
                revoked: false,
            };
            s.put_token(&record).unwrap();
            // Half a week per chunk: PostgreSQL's size retention drops whole weeks.
            const HALF_WEEK_NS: i64 = 302_400_000_000_000;
            for chunk in 0..20u64 {
                let frames: Vec<Record> = (0..500)
                    .map(|k| {
                        let stamp_ns = chunk as i64 * HALF_WEEK_NS + k as i64 * 1_000_000;
                        Record::Frame(FrameRecord { stamp_ns, ..frame("r1", 1, chunk * 500 + k) })
                    })
                    .collect();
                s.append(&frames).unwrap();
            }
            let full = s.used_bytes().unwrap();
            assert_eq!(s.purge_to_size(full).unwrap(), 0, "it fits: nothing deleted");
            let deleted = s.purge_to_size(full / 2).unwrap();
            assert!(deleted > 0 && s.used_bytes().unwrap() <= full / 2, "{} > {}", s.used_bytes().unwrap(), full / 2);
            let seqs = s.frame_seqs(&id("r1")).unwrap();
            assert_eq!(seqs.last(), Some(&(1, 9_999)), "the newest stays");
            assert!(seqs.first().unwrap().1 > 2_000, "the oldest went first: {:?}", seqs.first());
            let kept = seqs.len();
            assert!(seqs.windows(2).all(|w| w[1].1 == w[0].1 + 1), "one contiguous newest part, {kept} frames");
            assert_eq!(s.tokens().unwrap().len(), 1, "tokens are not history");
        }
    }

    #[test]
    fn safety_changes_are_stored_once_queried_by_time_and_purged() {
        for store in stores() {
            let change = |robot: &str, seq: u64, level| SafetyRecord {
                robot_id: id(robot),
                run_id: 1,
                seq,
                stamp_ns: seq as i64 * 100,
                level,
                reason: SafetyReason::Distance,
                nearest_distance_m: (level != SafetyLevel::Clear).then_some(0.4),
                speed_limit_mps: 0.0,
            };
            let records = [change("r1", 1, SafetyLevel::Stop), change("r2", 2, SafetyLevel::Caution), change("r1", 3, SafetyLevel::Clear)];
            let batch: Vec<Record> = records.iter().cloned().map(Record::Safety).collect();
            assert_eq!(store.append(&batch).unwrap(), 3);
            assert_eq!(store.append(&batch[..1]).unwrap(), 0, "the same change twice is one row");
            assert_eq!(store.safety_changes(0, 1_000, 10).unwrap(), records);
            assert_eq!(store.safety_changes(150, 1_000, 10).unwrap(), records[1..]);
            assert_eq!(store.safety_changes(0, 1_000, 1).unwrap().len(), 1);
            store.purge_before(250).unwrap();
            assert_eq!(store.safety_changes(0, 1_000, 10).unwrap(), records[2..]);
        }
    }
}
