//! Query parameters: their shapes (documented in the OpenAPI document), the one
//! extractor whose rejection is a [`Problem`], and the checks every handler shares.

use axum::extract::{FromRequestParts, Path, Query};
use axum::http::request::Parts;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use sitetrack_proto::{Id, Label};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;
use utoipa::IntoParams;

use super::Problem;
use crate::store::parse_label;

/// `Query<T>` whose rejection (an unknown or malformed parameter) is a 400 problem.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Problem> {
        let Query(value) = Query::<T>::from_request_parts(parts, state).await?;
        Ok(Self(value))
    }
}

/// `Path<T>` whose rejection is a 400 problem.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiPath<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for ApiPath<T> {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Problem> {
        let Path(value) = Path::<T>::from_request_parts(parts, state).await?;
        Ok(Self(value))
    }
}

/// RFC 3339 text of a stamp.
pub fn rfc3339(stamp_ns: i64) -> String {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(stamp_ns))
        .ok()
        .and_then(|t| t.format(&Rfc3339).ok())
        .unwrap_or_else(|| stamp_ns.to_string())
}

pub(super) fn parse_time(name: &str, text: &str) -> Result<i64, Problem> {
    let t = OffsetDateTime::parse(text, &Rfc3339)
        .map_err(|e| Problem::bad_request(format!("{name}={text:?} is not an RFC 3339 time such as 2026-06-01T08:00:00Z: {e}")))?;
    i64::try_from(t.unix_timestamp_nanos()).map_err(|_| Problem::bad_request(format!("{name} is out of range")))
}

/// `GET /stream`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StreamParams {
    /// What a `tracks` event holds: `all` (default) every live site track; `changes` only
    /// the tracks that changed since the previous `tracks` event, and in `ended` the ids
    /// gone since (apply them in order to the `snapshot`; a client that falls behind gets
    /// a fresh `snapshot`). For clients following many robots.
    pub tracks: Option<String>,
}

/// `GET /tracks/live`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct LiveParams {
    /// Only tracks with this label.
    pub label: Option<String>,
}

/// `GET /tracks`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HistoryParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Only updates a robot contributed to.
    pub robot: Option<String>,
    /// Only updates with this label.
    pub label: Option<String>,
    /// Page size, 1..=10000 (default 1000).
    pub limit: Option<String>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

/// `GET /alerts`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AlertParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// `true`: only the alerts active now (from the live state; the filters below apply).
    pub active: Option<bool>,
    /// Only this kind: `proximity`, `intrusion`, `zone_proximity`.
    pub kind: Option<String>,
    /// Only this zone's.
    pub zone: Option<String>,
    /// Only this robot's.
    pub robot: Option<String>,
    /// Only this site track's (a worker).
    pub track: Option<String>,
    /// Only in this state: `active`, `ended`, `open` (neither acknowledged nor resolved),
    /// `acknowledged` (not resolved), `resolved`.
    pub state: Option<String>,
    /// At most this many, 1..=10000 (default 1000), newest first.
    pub limit: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

impl AlertParams {
    /// The store's query of these parameters, over `[from_ns, to_ns]`.
    pub(super) fn query(&self, from_ns: i64, to_ns: i64) -> Result<crate::store::AlertQuery, Problem> {
        use crate::store::{AlertQuery, AlertState};
        let kind = self
            .kind
            .as_deref()
            .map(|k| {
                sitetrack_site::AlertKind::parse(k)
                    .ok_or_else(|| Problem::bad_request(format!("kind={k:?} is not one of proximity, intrusion, zone_proximity")))
            })
            .transpose()?;
        let state = self
            .state
            .as_deref()
            .map(|k| {
                AlertState::parse(k)
                    .ok_or_else(|| Problem::bad_request(format!("state={k:?} is not one of active, ended, open, acknowledged, resolved")))
            })
            .transpose()?;
        let zone = self
            .zone
            .as_deref()
            .map(|z| Id::parse(z).ok_or_else(|| Problem::bad_request(format!("zone={z:?} is not an id of [a-z0-9_-]{{1,64}}"))))
            .transpose()?;
        let track = self
            .track
            .as_deref()
            .map(|t| t.parse::<u64>().map_err(|_| Problem::bad_request(format!("track={t:?} is not a site-track id"))))
            .transpose()?;
        Ok(AlertQuery {
            from_ns,
            to_ns,
            kind,
            zone,
            robot: parse_robot_param(self.robot.as_deref())?,
            track,
            state,
            limit: parse_limit(self.limit.as_deref(), 1000, 10_000)?,
        })
    }
}

/// `GET /safety`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SafetyParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// At most this many changes, 1..=100000 (default 10000), oldest first.
    pub limit: Option<String>,
}

/// `GET /robots/poses`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PosesParams {
    /// The instant, RFC 3339 (default: now).
    pub at: Option<String>,
    /// Only poses at most this many seconds before `at`, 1..=86400 (default 600): a robot
    /// silent longer is not shown.
    pub within_s: Option<String>,
}

/// `GET /heatmap`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HeatmapParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Only this label (default `person`).
    pub label: Option<String>,
    /// Cell edge in metres, 0.1..=10 (default 0.5).
    pub cell_m: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

/// `GET /tracks.csv`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CsvParams {
    /// Start, RFC 3339 (default: one hour before `to`).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// Only updates a robot contributed to.
    pub robot: Option<String>,
    /// Only updates with this label.
    pub label: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

/// `GET /tracks/{id}`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrajectoryParams {
    /// Start, RFC 3339 (default: the track's beginning).
    pub from: Option<String>,
    /// End, RFC 3339 (default: now).
    pub to: Option<String>,
    /// At most this many points, 1..=100000 (default 10000).
    pub limit: Option<String>,
    /// Another site of this server's PostgreSQL (the token must name it; default: this
    /// server's site).
    pub site: Option<String>,
}

pub(super) const HOUR_NS: i64 = 3_600_000_000_000;

pub(super) fn parse_label_param(label: Option<&str>) -> Result<Option<Label>, Problem> {
    label
        .map(|l| parse_label(l).ok_or_else(|| Problem::bad_request(format!("label={l:?} is not one of unknown, person, vehicle, other"))))
        .transpose()
}

pub(super) fn parse_robot_param(robot: Option<&str>) -> Result<Option<Id>, Problem> {
    robot.map(|r| Id::parse(r).ok_or_else(|| Problem::bad_request(format!("robot={r:?} is not an id of [a-z0-9_-]{{1,64}}")))).transpose()
}

pub(super) fn parse_limit(text: Option<&str>, default: usize, max: usize) -> Result<usize, Problem> {
    let Some(t) = text else { return Ok(default) };
    match t.parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(Problem::bad_request(format!("limit={t:?} must be an integer in 1..={max}"))),
    }
}

pub(super) fn parse_range(from: Option<&str>, to: Option<&str>, now: i64) -> Result<(i64, i64), Problem> {
    let to_ns = to.map(|t| parse_time("to", t)).transpose()?.unwrap_or(now);
    let from_ns = from.map(|t| parse_time("from", t)).transpose()?.unwrap_or(to_ns.saturating_sub(HOUR_NS));
    if from_ns > to_ns {
        return Err(Problem::bad_request("from is after to"));
    }
    Ok((from_ns, to_ns))
}

/// Cursors are `{stamp_ns}.{row}` in hex: opaque to clients, checked on the way in.
pub(super) fn encode_cursor(stamp_ns: i64, row: i64) -> String {
    format!("{:x}.{:x}", stamp_ns as u64, row as u64)
}

pub(super) fn decode_cursor(text: &str) -> Result<(i64, i64), Problem> {
    let bad = || Problem::bad_request(format!("cursor={text:?} is not a cursor this server issued"));
    let (a, b) = text.split_once('.').ok_or_else(bad)?;
    let stamp = u64::from_str_radix(a, 16).map_err(|_| bad())? as i64;
    let row = u64::from_str_radix(b, 16).map_err(|_| bad())? as i64;
    Ok((stamp, row))
}
