//! The live stream: Server-Sent Events fed by the ingest task's broadcast.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::State;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;
use utoipa::ToSchema;

use axum::http::StatusCode;

use super::json::{AlertJson, RobotJson, SiteTrackJson, robot_json};
use super::params::{ApiQuery, StreamParams};
use super::{AppState, Problem};

/// Live stream (Server-Sent Events): `snapshot` first (all live tracks and robots),
/// then `tracks` after every fused frame, `alert` when a proximity alert starts or ends,
/// and `robots` every second and on changes. With `?tracks=changes` a `tracks` event holds
/// only the site tracks changed since the previous one and the ids ended since.
/// A client that falls behind gets a fresh `snapshot` instead of the messages it missed.
#[utoipa::path(get, path = "/api/v1/stream", params(StreamParams), responses((status = 200, description = "text/event-stream of snapshot, tracks and robots events"),
    (status = 503, body = super::ProblemBody, content_type = "application/problem+json")))]
pub(super) async fn live_stream(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<StreamParams>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, Problem> {
    let changes = match q.tracks.as_deref() {
        None | Some("all") => false,
        Some("changes") => true,
        Some(other) => return Err(Problem::bad_request(format!("tracks={other:?}: expected all or changes"))),
    };
    // The slot goes with the stream: it is freed when the client goes.
    let Ok(slot) = s.limits.stream_slots.clone().try_acquire_owned() else {
        s.metrics.http_refused("stream_clients");
        return Err(Problem::new(StatusCode::SERVICE_UNAVAILABLE, "too many live-stream clients (http.max_stream_clients)"));
    };
    let rx = s.events.subscribe();
    let first = snapshot_event(&s);
    let stream = stream::unfold((Some(first), rx, s, slot), move |(pending, mut rx, mut s, slot)| async move {
        if let Some(ev) = pending {
            return Some((Ok(ev), (None, rx, s, slot)));
        }
        if *s.shutdown.borrow() {
            return None;
        }
        let shutdown = async {
            // A dropped sender (no server owns the state) means no shutdown will come.
            if s.shutdown.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        let received = tokio::select! {
            r = rx.recv() => r,
            _ = shutdown => return None,
        };
        match received {
            Ok(m) => {
                let data = match (&m.changes, changes) {
                    (Some(c), true) => c,
                    _ => &m.data,
                };
                Some((Ok(Event::default().event(m.event).data(&**data)), (None, rx, s, slot)))
            }
            Err(broadcast::error::RecvError::Lagged(_)) => {
                s.metrics.stream_lagged();
                let ev = snapshot_event(&s);
                Some((Ok(ev), (None, rx, s, slot)))
            }
            Err(broadcast::error::RecvError::Closed) => None,
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10))))
}

/// The `snapshot` event's data.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SnapshotJson {
    /// Every live site track.
    pub tracks: Vec<SiteTrackJson>,
    /// Every robot known.
    pub robots: Vec<RobotJson>,
    /// The proximity alerts active now.
    pub alerts: Vec<AlertJson>,
}

fn snapshot_event(s: &AppState) -> Event {
    let now = s.clock.now_ns();
    let live = s.live.read().unwrap_or_else(|p| p.into_inner());
    let snap = SnapshotJson {
        tracks: live.tracks.iter().map(SiteTrackJson::from).collect(),
        robots: live.robots.iter().map(|r| robot_json(r, &s.metrics, now, s.stale_after)).collect(),
        alerts: live.alerts.iter().map(AlertJson::from).collect(),
    };
    Event::default().event("snapshot").data(serde_json::to_string(&snap).unwrap_or_default())
}
