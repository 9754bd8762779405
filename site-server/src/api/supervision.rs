//! Zones (`admin`), their mutes and the alert workflow (`operate`): acknowledge and
//! resolve with the token's user and a comment.
//!
//! A zone change is stored first, then the whole set goes to the ingest task, which
//! raises the zones' alerts; changes are serialised (`AppState::zone_changes`) so the
//! ingest task always ends with the set the store holds.

use axum::Json;
use axum::extract::State;
use axum::extract::rejection::JsonRejection;
use axum::http::StatusCode;
use sitetrack_proto::Id;

use super::handlers::blocking;
use super::json::{AlertCommentJson, AlertJson, MuteJson, ZoneJson, ZoneSpecJson};
use super::params::{ApiPath, rfc3339};
use super::{AppState, Control, LiveMessage, Problem, ProblemBody};
use crate::auth::Principal;
use crate::store::{ActionKind, AlertAction, MuteRecord, Store, StoreError, ZoneRecord};

type Who = Option<axum::Extension<Principal>>;

fn user(principal: Who) -> String {
    principal.map_or_else(|| "local".to_string(), |p| p.0.user)
}

fn zone_id(text: &str) -> Result<Id, Problem> {
    Id::parse(text).ok_or_else(|| Problem::bad_request(format!("{text:?} is not a zone id of [a-z0-9_-]{{1,64}}")))
}

fn comment(text: &str) -> Result<String, Problem> {
    if text.chars().count() > 1000 || text.chars().any(|c| c.is_control() && c != '\n') {
        return Err(Problem::bad_request("comment: at most 1000 characters, no control characters but newlines"));
    }
    Ok(text.trim().to_string())
}

fn zone_json(record: &ZoneRecord, mutes: &[MuteRecord], now_ns: i64) -> Result<ZoneJson, StoreError> {
    let spec: ZoneSpecJson = serde_json::from_str(&record.spec).map_err(|_| StoreError::Corrupt("zones.spec"))?;
    let mute = mutes.iter().find(|m| m.zone_id == record.id && m.until_ns > now_ns);
    Ok(ZoneJson {
        id: record.id.to_string(),
        spec,
        set_by: record.set_by.clone(),
        set_at: rfc3339(record.set_ns),
        muted_until: mute.map(|m| rfc3339(m.until_ns)),
        muted_by: mute.map(|m| m.user.clone()),
        mute_comment: mute.map(|m| m.comment.clone()),
    })
}

/// The zones the store holds, checked, as the monitor takes them.
pub fn load_zones(store: &dyn Store) -> Result<Vec<sitetrack_site::Zone>, StoreError> {
    Ok(zones_of(&store.zones()?))
}

/// Stored zones, checked; one this version cannot read is left out with a warning.
pub(super) fn zones_of(records: &[ZoneRecord]) -> Vec<sitetrack_site::Zone> {
    records
        .iter()
        .filter_map(|r| {
            let zone = serde_json::from_str::<ZoneSpecJson>(&r.spec).map_err(|e| e.to_string()).and_then(|s| s.to_zone(r.id.clone()));
            zone.map_err(|e| tracing::warn!(zone = %r.id, "stored zone left out: {e}")).ok()
        })
        .collect()
}

async fn tell(s: &AppState, request: Control) -> Result<(), Problem> {
    let gone = || Problem::new(StatusCode::SERVICE_UNAVAILABLE, "the ingest task is gone");
    let control = s.control.clone().ok_or_else(|| Problem::new(StatusCode::SERVICE_UNAVAILABLE, "this server takes no changes"))?;
    control.send(request).await.map_err(|_| gone())
}

/// Stores `change`, then hands the ingest task the zones as stored; answers `id`'s zone.
async fn change_zones(
    s: &AppState,
    id: Id,
    change: impl FnOnce(&dyn Store) -> Result<bool, StoreError> + Send + 'static,
) -> Result<(bool, Option<ZoneJson>), Problem> {
    let _one_at_a_time = s.zone_changes.lock().await;
    let now = s.clock.now_ns();
    let (changed, zones, record, mutes) = blocking(s, move |store| {
        let changed = change(store)?;
        let records = store.zones()?;
        let record = records.iter().find(|z| z.id == id).cloned();
        Ok((changed, zones_of(&records), record, store.mutes()?))
    })
    .await?;
    if changed {
        tell(s, Control::SetZones { zones }).await?;
    }
    let zone = record.map(|r| zone_json(&r, &mutes, now)).transpose().map_err(Problem::internal)?;
    Ok((changed, zone))
}

#[utoipa::path(get, path = "/api/v1/zones", responses((status = 200, body = Vec<ZoneJson>)))]
/// The site's zones.
pub(super) async fn zones(State(s): State<AppState>) -> Result<Json<Vec<ZoneJson>>, Problem> {
    let now = s.clock.now_ns();
    let (records, mutes) = blocking(&s, |store| Ok((store.zones()?, store.mutes()?))).await?;
    let zones = records.iter().map(|r| zone_json(r, &mutes, now)).collect::<Result<Vec<_>, _>>().map_err(Problem::internal)?;
    Ok(Json(zones))
}

fn checked(body: Result<Json<ZoneSpecJson>, JsonRejection>, id: &Id) -> Result<ZoneSpecJson, Problem> {
    let Json(spec) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    spec.to_zone(id.clone()).map_err(Problem::bad_request)?;
    Ok(spec)
}

async fn put(s: &AppState, id: Id, spec: ZoneSpecJson, principal: Who) -> Result<ZoneJson, Problem> {
    let record = ZoneRecord {
        id: id.clone(),
        spec: serde_json::to_string(&spec).map_err(Problem::internal)?,
        set_by: user(principal),
        set_ns: s.clock.now_ns(),
    };
    let (_, zone) = change_zones(s, id, move |store| store.put_zone(&record).map(|()| true)).await?;
    zone.ok_or_else(|| Problem::internal("the zone just stored is not there"))
}

#[utoipa::path(post, path = "/api/v1/zones", request_body = ZoneSpecJson,
    responses((status = 201, body = ZoneJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// Creates a zone (`admin`) under a new id.
pub(super) async fn create_zone(
    State(s): State<AppState>,
    principal: Who,
    body: Result<Json<ZoneSpecJson>, JsonRejection>,
) -> Result<(StatusCode, Json<ZoneJson>), Problem> {
    let mut bytes = [0u8; 5];
    ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut bytes).map_err(|_| Problem::internal("no randomness"))?;
    let id = zone_id(&format!("zone-{}", crate::auth::hex(&bytes)))?;
    let spec = checked(body, &id)?;
    Ok((StatusCode::CREATED, Json(put(&s, id, spec, principal).await?)))
}

#[utoipa::path(put, path = "/api/v1/zones/{id}", request_body = ZoneSpecJson, params(("id" = String, Path, description = "zone id")),
    responses((status = 200, body = ZoneJson), (status = 400, body = ProblemBody, content_type = "application/problem+json")))]
/// Creates or replaces zone `id` (`admin`); its alerts end and its dwell clocks start again.
pub(super) async fn put_zone(
    State(s): State<AppState>,
    principal: Who,
    ApiPath(id): ApiPath<String>,
    body: Result<Json<ZoneSpecJson>, JsonRejection>,
) -> Result<Json<ZoneJson>, Problem> {
    let id = zone_id(&id)?;
    let spec = checked(body, &id)?;
    Ok(Json(put(&s, id, spec, principal).await?))
}

#[utoipa::path(delete, path = "/api/v1/zones/{id}", params(("id" = String, Path, description = "zone id")),
    responses((status = 204), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// Deletes zone `id` (`admin`); its active alerts end.
pub(super) async fn delete_zone(State(s): State<AppState>, ApiPath(id): ApiPath<String>) -> Result<StatusCode, Problem> {
    let id = zone_id(&id)?;
    let gone = id.clone();
    match change_zones(&s, id.clone(), move |store| store.delete_zone(&gone)).await? {
        (true, _) => Ok(StatusCode::NO_CONTENT),
        (false, _) => Err(Problem::not_found(format!("no zone {id}"))),
    }
}

async fn mute(s: &AppState, id: &str, principal: Who, minutes: f64, comment: String) -> Result<Json<ZoneJson>, Problem> {
    let id = zone_id(id)?;
    let now = s.clock.now_ns();
    let until_ns = now.saturating_add((minutes * 60e9) as i64);
    let record = MuteRecord { zone_id: id.clone(), from_ns: now, until_ns, user: user(principal), comment };
    let zone = id.clone();
    let (found, mutes) = blocking(s, move |store| {
        let found = store.zones()?.into_iter().find(|z| z.id == zone);
        if found.is_some() {
            store.put_mute(&record)?;
        }
        Ok((found, store.mutes()?))
    })
    .await?;
    let found = found.ok_or_else(|| Problem::not_found(format!("no zone {id}")))?;
    tell(s, Control::Mute { zone: id, until_ns: (until_ns > now).then_some(until_ns) }).await?;
    Ok(Json(zone_json(&found, &mutes, now).map_err(Problem::internal)?))
}

#[utoipa::path(put, path = "/api/v1/zones/{id}/mute", request_body = MuteJson, params(("id" = String, Path, description = "zone id")),
    responses((status = 200, body = ZoneJson), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// Mutes zone `id` for `minutes` (`operate`): it raises no new alert until then; alerts
/// already on go on to their end.
pub(super) async fn mute_zone(
    State(s): State<AppState>,
    principal: Who,
    ApiPath(id): ApiPath<String>,
    body: Result<Json<MuteJson>, JsonRejection>,
) -> Result<Json<ZoneJson>, Problem> {
    let Json(m) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    if !(m.minutes.is_finite() && (1.0..=10_080.0).contains(&m.minutes)) {
        return Err(Problem::bad_request("minutes must be 1-10080"));
    }
    mute(&s, &id, principal, m.minutes, comment(&m.comment)?).await
}

#[utoipa::path(delete, path = "/api/v1/zones/{id}/mute", params(("id" = String, Path, description = "zone id")),
    responses((status = 200, body = ZoneJson), (status = 404, body = ProblemBody, content_type = "application/problem+json")))]
/// Ends zone `id`'s mute (`operate`).
pub(super) async fn unmute_zone(
    State(s): State<AppState>,
    principal: Who,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<ZoneJson>, Problem> {
    mute(&s, &id, principal, 0.0, "unmuted".into()).await
}

async fn act(
    s: &AppState,
    principal: Who,
    id: String,
    body: Result<Json<AlertCommentJson>, JsonRejection>,
    kind: ActionKind,
) -> Result<Json<AlertJson>, Problem> {
    let Json(c) = body.map_err(|e| Problem::bad_request(format!("body: {}", e.body_text())))?;
    let action = AlertAction { kind, user: user(principal), comment: comment(&c.comment)?, at_ns: s.clock.now_ns() };
    let live = s.live.read().unwrap_or_else(|p| p.into_inner()).alerts.iter().find(|a| a.alert.id() == id).cloned();
    let current = match live {
        Some(a) => Some(a),
        None => {
            let key = id.clone();
            blocking(s, move |store| store.alert(&key)).await?
        }
    };
    let mut current = current.ok_or_else(|| Problem::not_found(format!("no alert {id}")))?;
    let done = match kind {
        ActionKind::Acknowledge => current.acknowledged.is_some() || current.resolved.is_some(),
        ActionKind::Resolve => current.resolved.is_some(),
    };
    let stored = {
        let (key, action) = (id.clone(), action.clone());
        !done && blocking(s, move |store| store.put_alert_action(&key, &action)).await?
    };
    if !stored {
        return Err(Problem::new(StatusCode::CONFLICT, format!("alert {id} was already {}d", kind.as_str())));
    }
    let slot = |a: &mut crate::store::StoredAlert| match kind {
        ActionKind::Acknowledge => a.acknowledged = Some(action.clone()),
        ActionKind::Resolve => a.resolved = Some(action.clone()),
    };
    slot(&mut current);
    if let Some(a) = s.live.write().unwrap_or_else(|p| p.into_inner()).alerts.iter_mut().find(|a| a.alert.id() == id) {
        slot(a);
    }
    let json = AlertJson::from(&current);
    if let Some(hooks) = &s.webhooks {
        hooks.send(if kind == ActionKind::Acknowledge { "acknowledged" } else { "resolved" }, &json, &rfc3339(action.at_ns));
    }
    if let Ok(data) = serde_json::to_string(&json) {
        let _ = s.events.send(LiveMessage { event: "alert", data: data.into(), changes: None });
    }
    Ok(Json(json))
}

#[utoipa::path(post, path = "/api/v1/alerts/{id}/acknowledge", request_body = AlertCommentJson, params(("id" = String, Path, description = "alert id")),
    responses((status = 200, body = AlertJson), (status = 404, body = ProblemBody, content_type = "application/problem+json"),
        (status = 409, body = ProblemBody, content_type = "application/problem+json")))]
/// Acknowledges alert `id` (`operate`) with the token's user and a comment; 409 if it was
/// acknowledged or resolved before.
pub(super) async fn acknowledge_alert(
    State(s): State<AppState>,
    principal: Who,
    ApiPath(id): ApiPath<String>,
    body: Result<Json<AlertCommentJson>, JsonRejection>,
) -> Result<Json<AlertJson>, Problem> {
    act(&s, principal, id, body, ActionKind::Acknowledge).await
}

#[utoipa::path(post, path = "/api/v1/alerts/{id}/resolve", request_body = AlertCommentJson, params(("id" = String, Path, description = "alert id")),
    responses((status = 200, body = AlertJson), (status = 404, body = ProblemBody, content_type = "application/problem+json"),
        (status = 409, body = ProblemBody, content_type = "application/problem+json")))]
/// Resolves alert `id` (`operate`) with the token's user and a comment; 409 if it was
/// resolved before.
pub(super) async fn resolve_alert(
    State(s): State<AppState>,
    principal: Who,
    ApiPath(id): ApiPath<String>,
    body: Result<Json<AlertCommentJson>, JsonRejection>,
) -> Result<Json<AlertJson>, Problem> {
    act(&s, principal, id, body, ActionKind::Resolve).await
}
