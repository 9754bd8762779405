//! The running server: Zenoh ingest -> [`Ingest`] -> batching SQLite writer, the live
//! snapshot and stream, and the HTTP API. Thin adapters around the plain parts.
//!
//! Tasks: Zenoh callbacks push raw samples into a bounded queue (full: counted and
//! dropped, never blocking Zenoh); one ingest task owns the fusion state, updates the
//! snapshot, broadcasts live events and hands records to the writer thread through a
//! bounded channel (full: ingest waits, back-pressure); the writer thread commits
//! batches in one transaction each and applies the retention.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use sitetrack_proto::keys;
use tokio::sync::{broadcast, mpsc, watch};
use zenoh::sample::SampleKind;
use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

use crate::alerts::{Alert, AlertChange, ProximityMonitor};
use crate::store::StoredAlert;
use sitetrack_common::{Clock, WallClock};
use sitetrack_site::{LocalTime, Weekday, ZoneMonitor};

use crate::api::{self, AlertJson, AppState, LiveMessage, LiveSnapshot, SiteTrackJson, robot_json};

fn now_ns() -> i64 {
    WallClock.now_ns()
}
use crate::config::ServerConfig;
use crate::fusion::SiteTrack;
use crate::ingest::{Accepted, Ingest};
use crate::metrics::{Metrics, Rejection};
use crate::store::{MergeRecord, Record, Store};

/// The `end_reason` of alerts a previous process left open.
pub const ALERT_CLOSED_AT_START: &str = "server restart: the alert's end was not observed";

/// Site-track ids reserved in the store ahead of the ones given out.
const SITE_TRACK_ID_RESERVE: u64 = 10_000;

/// What Zenoh hands the ingest task.
#[derive(Debug)]
enum Input {
    /// `source`: the advanced publisher that sent it and its sample number there (what a
    /// repair query asks that publisher's cache by); none for a repair's replies.
    Frame {
        key: String,
        payload: Vec<u8>,
        received_ns: i64,
        source: Option<(zenoh::session::EntityGlobalId, u32)>,
    },
    Status {
        key: String,
        payload: Vec<u8>,
        received_ns: i64,
    },
    Safety {
        key: String,
        payload: Vec<u8>,
        received_ns: i64,
    },
    Liveliness {
        key: String,
        alive: bool,
    },
    RunLiveliness {
        key: String,
        alive: bool,
    },
    Missed(u32),
}

/// Data of the live stream's `tracks` event.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct TracksEvent {
    /// The frame that caused the update.
    pub robot_id: String,
    /// Its seq.
    pub seq: u64,
    /// Its stamp, ns.
    pub stamp_ns: i64,
    /// When the server received it, ns.
    pub received_ns: i64,
    /// All live site tracks after the update.
    pub tracks: Vec<SiteTrackJson>,
    /// Site tracks that ended.
    pub ended: Vec<u64>,
}

/// The server's Zenoh session: with TLS, mutual TLS and the access control of
/// [`crate::acl`]; without, plain TCP on loopback (checked by the configuration).
fn zenoh_config(config: &ServerConfig) -> anyhow::Result<zenoh::Config> {
    let z = &config.zenoh;
    if let Some(tls) = &z.tls {
        tls.check_readable().map_err(|e| anyhow::anyhow!("zenoh.{e}"))?;
    }
    let mut c = sitetrack_common::session_config(&sitetrack_common::SessionSettings {
        mode: &z.mode,
        connect: &z.connect,
        listen: &z.listen,
        multicast_scouting: z.multicast_scouting,
        reconnect_max: None,
        tls: z.tls.as_ref(),
    })?;
    c.insert_json5("transport/link/rx/max_message_size", &z.max_message_bytes.max(65_536).to_string())
        .map_err(|e| anyhow::anyhow!("zenoh max_message_bytes: {e}"))?;
    if z.tls.is_some() {
        let robots = config.robot_transforms()?;
        let acl = crate::acl::access_control(&config.site()?, robots.keys(), &z.viewer_ids()?);
        c.insert_json5("access_control", &acl.to_string()).map_err(|e| anyhow::anyhow!("zenoh access_control: {e}"))?;
    } else {
        tracing::warn!("zenoh without TLS: loopback only, and any local process may publish as any robot");
    }
    Ok(c)
}

/// A running site server.
pub struct Server {
    http_addr: SocketAddr,
    store: Arc<dyn Store>,
    metrics: Arc<Metrics>,
    stop: watch::Sender<bool>,
    session: zenoh::Session,
    tracks_sub: zenoh_ext::AdvancedSubscriber<()>,
    ingest: tokio::task::JoinHandle<()>,
    http: tokio::task::JoinHandle<()>,
    writer: std::thread::JoinHandle<()>,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server").field("http_addr", &self.http_addr).finish_non_exhaustive()
    }
}

impl Server {
    /// Opens the store, the Zenoh session and the HTTP listener, and starts the tasks.
    pub async fn start(config: ServerConfig) -> anyhow::Result<Self> {
        Self::start_with_routes(config, api::Routes::default()).await
    }

    /// [`Server::start`], serving `extra` routes beside the API (the demo's controls).
    pub async fn start_with_routes(config: ServerConfig, extra: api::Routes<()>) -> anyhow::Result<Self> {
        config.validate()?;
        let site = config.site()?;
        let store = config.store.open(&config.data_dir, site.as_str())?;
        if config.store.max_db_mb > 0 {
            store.set_max_size_mb(Some(config.store.max_db_mb))?;
        }
        // A process that stopped without ending its alerts (a crash, a kill) left them
        // open: they end at the last stamp stored, saying why.
        let closed = store.close_open_alerts(ALERT_CLOSED_AT_START)?;
        if closed > 0 {
            tracing::warn!(alerts = closed, "alerts left open by the previous run closed");
        }
        let resume = store.resume_state()?;
        // The zones and their mutes, as stored.
        let mut zones = ZoneMonitor::new(&config.zones, config.alerts.clear_margin_m);
        zones.set_zones(api::load_zones(store.as_ref())?, now_ns());
        for m in store.mutes()? {
            zones.mute(&m.zone_id, Some(m.until_ns));
        }
        // Ids are reserved ahead of use, so a crash that loses queued tracks never lets
        // an id be given twice.
        store.reserve_site_track_ids(resume.max_site_track_id + SITE_TRACK_ID_RESERVE)?;
        let metrics = Arc::new(Metrics::default());
        let health =
            Arc::new(crate::health::Health::new(config.store.min_free_mb.saturating_mul(1_000_000), config.store.ready_queue_fraction));
        if let Some(tls) = &config.zenoh.tls {
            for (name, path) in [("zenoh_server", &tls.certificate), ("site_ca", &tls.root_ca_certificate)] {
                match crate::certs::not_after(path) {
                    Ok(t) => metrics.set_certificate_expiry(name, t),
                    Err(e) => tracing::warn!("certificate expiry of {name}: {e}"),
                }
            }
        }
        let ingest = Ingest::new(&config.ingest_setup()?, &resume, metrics.clone());
        let live = Arc::new(RwLock::new(LiveSnapshot { robots: ingest.robots(), ..LiveSnapshot::default() }));
        let (events, _) = broadcast::channel::<LiveMessage>(1024);
        let (stop, stop_rx) = watch::channel(false);

        // Writer thread.
        let (to_writer, from_ingest) = mpsc::channel::<(Instant, Record)>(config.store.queue_batches);
        let writer = {
            let store = store.clone();
            let metrics = metrics.clone();
            let retention_ns = (config.retention_hours * 3600e9) as i64;
            let settings = config.store.clone();
            let health = health.clone();
            std::thread::Builder::new().name("store-writer".into()).spawn(move || {
                let _alive = health.guard(true);
                writer_loop(store, from_ingest, metrics, &health, &settings, retention_ns)
            })?
        };

        // Zenoh.
        let session = zenoh::open(zenoh_config(&config)?).await.map_err(|e| anyhow::anyhow!("zenoh session: {e}"))?;
        health.watch_session(session.clone());
        let (to_ingest, mut inputs) = mpsc::channel::<Input>(config.ingest.queue_frames);
        let panoramas = Arc::new(api::Panoramas::default());
        let push = {
            let metrics = metrics.clone();
            move |tx: &mpsc::Sender<Input>, input: Input| {
                if tx.try_send(input).is_err() {
                    metrics.reject(Rejection::QueueFull);
                }
            }
        };
        let tracks_sub = {
            let tx = to_ingest.clone();
            let push = push.clone();
            let sub = session
                .declare_subscriber(keys::all_tracks(&site))
                .history(HistoryConfig::default().detect_late_publishers())
                .recovery(RecoveryConfig::default().heartbeat())
                .subscriber_detection()
                .callback(move |s| {
                    push(
                        &tx,
                        Input::Frame {
                            key: s.key_expr().to_string(),
                            payload: s.payload().to_bytes().into_owned(),
                            received_ns: now_ns(),
                            source: s.source_info().map(|i| (*i.source_id(), i.source_sn())),
                        },
                    )
                })
                .await
                .map_err(|e| anyhow::anyhow!("tracks subscriber: {e}"))?;
            let tx = to_ingest.clone();
            sub.sample_miss_listener()
                .callback(move |m| {
                    let _ = tx.try_send(Input::Missed(m.nb()));
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("miss listener: {e}"))?;
            sub
        };
        {
            let tx = to_ingest.clone();
            let push_safety = push.clone();
            let push = push.clone();
            session
                .declare_subscriber(keys::all_status(&site))
                .callback(move |s| {
                    push(
                        &tx,
                        Input::Status {
                            key: s.key_expr().to_string(),
                            payload: s.payload().to_bytes().into_owned(),
                            received_ns: now_ns(),
                        },
                    )
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("status subscriber: {e}"))?;
            let tx = to_ingest.clone();
            session
                .declare_subscriber(keys::all_safety(&site))
                .callback(move |s| {
                    push_safety(
                        &tx,
                        Input::Safety {
                            key: s.key_expr().to_string(),
                            payload: s.payload().to_bytes().into_owned(),
                            received_ns: now_ns(),
                        },
                    )
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("safety subscriber: {e}"))?;
            // Camera thumbnails: kept in memory for the robot panel, never stored.
            let (panoramas, own_site) = (panoramas.clone(), site.clone());
            session
                .declare_subscriber(keys::all_panoramas(&site))
                .callback(move |s| {
                    panoramas.accept(&own_site, s.key_expr().as_str(), &s.payload().to_bytes());
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("panorama subscriber: {e}"))?;
            let tx = to_ingest.clone();
            session
                .liveliness()
                .declare_subscriber(keys::all_liveliness(&site))
                .history(true)
                .callback(move |s| {
                    // Liveliness changes are few and must not be lost: wait for room.
                    let input = Input::Liveliness { key: s.key_expr().to_string(), alive: s.kind() == SampleKind::Put };
                    if let Err(mpsc::error::TrySendError::Full(input)) = tx.try_send(input) {
                        let tx = tx.clone();
                        tokio::spawn(async move { tx.send(input).await.ok() });
                    }
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("liveliness subscriber: {e}"))?;
            let tx = to_ingest.clone();
            session
                .liveliness()
                .declare_subscriber(keys::all_run_liveliness(&site))
                .history(true)
                .callback(move |s| {
                    let input = Input::RunLiveliness { key: s.key_expr().to_string(), alive: s.kind() == SampleKind::Put };
                    if let Err(mpsc::error::TrySendError::Full(input)) = tx.try_send(input) {
                        let tx = tx.clone();
                        tokio::spawn(async move { tx.send(input).await.ok() });
                    }
                })
                .background()
                .await
                .map_err(|e| anyhow::anyhow!("run liveliness subscriber: {e}"))?;
        }
        let repair = config.ingest.repair_holes.then(|| HoleRepair {
            session: session.clone(),
            to_ingest: to_ingest.downgrade(),
            timeout: config.ingest.gap_grace(),
        });
        drop(to_ingest);

        // Ingest task.
        let (control_tx, mut control_rx) = mpsc::channel::<api::Control>(16);
        let webhooks = crate::webhooks::start(&config.webhooks, site.as_str(), store.clone(), Arc::new(WallClock), stop_rx.clone())?
            .map(|(outbox, _task)| outbox);
        let stale_after = config.ingest.stale_after();
        let ingest_task = {
            let metrics = metrics.clone();
            let reserved = resume.max_site_track_id + SITE_TRACK_ID_RESERVE;
            let mut task = IngestTask {
                reserved_ids: reserved,
                store: store.clone(),
                ingest,
                monitor: ProximityMonitor::new(config.alerts.clone()),
                zones,
                webhooks: webhooks.clone(),
                time_zone: config.time_zone()?,
                to_writer,
                live: live.clone(),
                events: events.clone(),
                stale_after,
                track_json: TrackJsonCache::default(),
                repair,
            };
            let mut stop_rx = stop_rx.clone();
            let health = health.clone();
            let data_dir = config.data_dir.clone();
            tokio::spawn(async move {
                let _alive = health.guard(false);
                let mut tick = tokio::time::interval(Duration::from_millis(250));
                let mut last_robots = Instant::now();
                loop {
                    tokio::select! {
                        input = inputs.recv() => {
                            let Some(input) = input else { break };
                            task.handle(input).await;
                        }
                        Some(request) = control_rx.recv() => task.control(request).await,
                        _ = tick.tick() => {
                            let now = now_ns();
                            task.ingest.tick(now);
                            task.reserve_ids();
                            let store_queue = task.to_writer.max_capacity() - task.to_writer.capacity();
                            metrics.set_store_queue(store_queue);
                            let fraction = |n: usize, of: usize| n as f64 / of.max(1) as f64;
                            health.queues(fraction(inputs.len(), inputs.max_capacity()), fraction(store_queue, task.to_writer.max_capacity()));
                            if last_robots.elapsed() >= Duration::from_secs(1) {
                                last_robots = Instant::now();
                                if let Some(free) = crate::health::free_bytes(&data_dir) {
                                    health.free_disk(free);
                                }
                                task.publish_robots(now);
                            }
                        }
                        _ = stop_rx.changed() => break,
                    }
                }
                // Drain what is queued; dropping the task then lets the writer finish.
                while let Ok(input) = inputs.try_recv() {
                    task.handle(input).await;
                }
            })
        };

        // HTTP.
        let addr: SocketAddr = config.http_listen.parse().context("http_listen")?;
        let listener = tokio::net::TcpListener::bind(addr).await.with_context(|| format!("HTTP listen on {addr}"))?;
        let http_addr = listener.local_addr()?;
        let state = AppState {
            site_id: site.clone(),
            live: live.clone(),
            store: store.clone(),
            metrics: metrics.clone(),
            events: events.clone(),
            stale_after,
            clock: Arc::new(WallClock),
            shutdown: stop_rx.clone(),
            health: health.clone(),
            auth: Arc::new(crate::auth::Auth::new(site.clone(), config.http.require_tokens, store.clone(), config.http.tokens_reload())),
            limits: Arc::new(api::HttpLimits { reports: config.reports.clone(), ..api::HttpLimits::new(&config.http, http_addr) }),
            control: Some(control_tx),
            zone_changes: Arc::default(),
            webhooks,
            panoramas: panoramas.clone(),
        };
        let http = {
            let app = api::with_fallback(api::routes(state.clone()).merge(extra), state);
            let limits = crate::http::ConnectionLimits {
                max_connections: config.http.max_connections,
                header_read_timeout: config.http.header_read_timeout(),
            };
            let tls = match &config.http.tls {
                Some(t) => Some(crate::http::tls_acceptor(&t.certificate, &t.private_key)?),
                None => None,
            };
            let (metrics, stop) = (metrics.clone(), stop_rx.clone());
            tokio::spawn(crate::http::serve(listener, app, limits, tls, metrics, stop, Duration::from_secs(4)))
        };
        tracing::info!(site = %site, http = %http_addr, zenoh = ?config.zenoh.listen, "site-server running");
        Ok(Self { http_addr, store, metrics, stop, session, tracks_sub, ingest: ingest_task, http, writer })
    }

    /// Where the HTTP API listens (the real port when configured with port 0).
    pub fn http_addr(&self) -> SocketAddr {
        self.http_addr
    }

    /// The endpoints the Zenoh session listens on, with the ports it really bound (a
    /// configured `tcp/127.0.0.1:0` comes back with its port).
    pub async fn zenoh_endpoints(&self) -> Vec<String> {
        sitetrack_common::bound_endpoints(&self.session).await
    }

    /// One [`sitetrack_common::listening_line`] per listener, HTTP first.
    pub async fn listening_lines(&self) -> Vec<String> {
        let mut lines = vec![sitetrack_common::listening_line("http", &self.http_addr.to_string())];
        lines.extend(self.zenoh_endpoints().await.iter().map(|e| sitetrack_common::listening_line("zenoh", e)));
        lines
    }

    /// The store.
    pub fn store(&self) -> Arc<dyn Store> {
        self.store.clone()
    }

    /// The counters.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// Stops taking samples, stores everything taken, and closes.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        self.tracks_sub.undeclare().await.map_err(|e| anyhow::anyhow!("zenoh undeclare: {e}"))?;
        self.session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        let _ = self.stop.send(true);
        self.ingest.await.context("ingest task")?;
        // Graceful: answers in flight finish; a client that keeps a connection open
        // does not hold the shutdown up for more than a few seconds.
        let mut http = self.http;
        if tokio::time::timeout(Duration::from_secs(5), &mut http).await.is_err() {
            tracing::warn!("HTTP connections still open after 5 s; closing them");
            http.abort();
        }
        tokio::task::spawn_blocking(move || self.writer.join())
            .await
            .context("writer")?
            .map_err(|_| anyhow::anyhow!("writer thread panicked"))?;
        tracing::info!("site-server stopped");
        Ok(())
    }
}

/// The ingest task's state.
struct IngestTask {
    /// Site-track ids up to this are reserved in the store.
    reserved_ids: u64,
    store: Arc<dyn Store>,
    ingest: Ingest,
    monitor: ProximityMonitor,
    zones: ZoneMonitor,
    /// Alert events to the webhooks.
    webhooks: Option<crate::webhooks::Outbox>,
    /// The site's time zone, for the zones' schedules.
    time_zone: jiff::tz::TimeZone,
    to_writer: mpsc::Sender<(Instant, Record)>,
    live: Arc<RwLock<LiveSnapshot>>,
    events: broadcast::Sender<LiveMessage>,
    stale_after: Duration,
    track_json: TrackJsonCache,
    repair: Option<HoleRepair>,
}

/// Asks a robot's publisher cache for the frames of a seq hole as soon as it opens.
///
/// zenoh-ext's advanced subscriber queries a publisher's cache when the publisher appears
/// (after a server restart) or misses a heartbeat, but delivers each publisher's samples in
/// order: a history reply older than a live sample already delivered is dropped. On a
/// loaded machine the live sample often wins that race, and the outage's frames would
/// be lost although the cache holds them. The repair query's replies come back as
/// ordinary frames; the ingest fills the hole with them (or skips them as duplicates).
#[derive(Debug)]
struct HoleRepair {
    session: zenoh::Session,
    /// Weak, so the repairs never keep the ingest queue open after the subscribers close.
    to_ingest: mpsc::WeakSender<Input>,
    timeout: Duration,
}

impl HoleRepair {
    /// Queries the `missing` samples that publisher `source` sent before sample `sn`.
    fn request(&self, key: &str, source: zenoh::session::EntityGlobalId, sn: u32, missing: u64) {
        let (Some(last), Ok(max)) = (sn.checked_sub(1), u32::try_from(missing)) else { return };
        let Ok(cache) = zenoh::key_expr::KeyExpr::try_from(format!("{key}/@adv/pub/{}/{}/**", source.zid().into_keyexpr(), source.eid()))
        else {
            return;
        };
        let mut parameters = zenoh::query::Parameters::empty();
        parameters.insert("_sn", format!("..{last}"));
        parameters.insert("_max", max.to_string());
        tracing::debug!(key, missing, "seq hole: asking the publisher's cache");
        let (session, to_ingest, timeout, key) = (self.session.clone(), self.to_ingest.clone(), self.timeout, key.to_string());
        tokio::spawn(async move {
            let replies = session
                .get(zenoh::query::Selector::from((cache, parameters)))
                // Every reply has the tracks key: none may be consolidated away.
                .consolidation(zenoh::query::ConsolidationMode::None)
                .accept_replies(zenoh::query::ReplyKeyExpr::Any)
                .timeout(timeout)
                .await;
            let replies = match replies {
                Ok(r) => r,
                Err(e) => return tracing::warn!("repair query: {e}"),
            };
            while let Ok(reply) = replies.recv_async().await {
                let (Ok(sample), Some(tx)) = (reply.into_result(), to_ingest.upgrade()) else { continue };
                // Only the robot's own frames answer (the ingest checks the payload too).
                if sample.key_expr().as_str() != key {
                    continue;
                }
                let input = Input::Frame {
                    key: sample.key_expr().to_string(),
                    payload: sample.payload().to_bytes().into_owned(),
                    received_ns: now_ns(),
                    source: None,
                };
                if tx.send(input).await.is_err() {
                    return;
                }
            }
        });
    }
}

/// The JSON of each live site track, kept while the track does not change: a frame
/// changes a few tracks, and the `tracks` event carries them all (at 100 robots x 10 Hz,
/// serialising every track for every frame was most of the ingest task's time).
#[derive(Debug, Default)]
struct TrackJsonCache {
    tracks: BTreeMap<u64, (SiteTrack, String)>,
}

impl TrackJsonCache {
    /// The `tracks` event's data ([`TracksEvent`] as JSON) for `tracks`, reusing the JSON
    /// of tracks unchanged since the last event; and the same with only the tracks that
    /// changed since the last event, `ended` then holding every id gone since.
    fn event(
        &mut self,
        robot_id: &str,
        seq: u64,
        stamp_ns: i64,
        received_ns: i64,
        tracks: &[SiteTrack],
        ended: &[u64],
    ) -> (String, String) {
        let mut gone: Vec<u64> = Vec::new();
        self.tracks.retain(|id, _| {
            let keep = tracks.binary_search_by_key(id, |t| t.id).is_ok();
            if !keep {
                gone.push(*id);
            }
            keep
        });
        let head = format!(
            "{{\"robot_id\":{},\"seq\":{seq},\"stamp_ns\":{stamp_ns},\"received_ns\":{received_ns},\"tracks\":[",
            serde_json::Value::from(robot_id)
        );
        let (mut all, mut changed) = (head.clone(), head);
        let (mut first_all, mut first_changed) = (true, true);
        for t in tracks {
            let entry = self.tracks.entry(t.id).or_insert_with(|| (t.clone(), String::new()));
            if entry.1.is_empty() || entry.0 != *t {
                entry.0 = t.clone();
                entry.1 = serde_json::to_string(&SiteTrackJson::from(t)).unwrap_or_default();
                if !std::mem::take(&mut first_changed) {
                    changed.push(',');
                }
                changed.push_str(&entry.1);
            }
            if !std::mem::take(&mut first_all) {
                all.push(',');
            }
            all.push_str(&entry.1);
        }
        let json = |ids: &[u64]| serde_json::to_string(ids).unwrap_or_else(|_| "[]".into());
        all.push_str("],\"ended\":");
        all.push_str(&json(ended));
        all.push('}');
        for id in ended {
            if !gone.contains(id) {
                gone.push(*id);
            }
        }
        gone.sort_unstable();
        changed.push_str("],\"ended\":");
        changed.push_str(&json(&gone));
        changed.push('}');
        (all, changed)
    }
}

impl IngestTask {
    /// Moves the reservation ahead when half of it is used.
    fn reserve_ids(&mut self) {
        let next = self.ingest.next_site_track_id();
        if next + SITE_TRACK_ID_RESERVE / 2 > self.reserved_ids {
            let target = next + SITE_TRACK_ID_RESERVE;
            match self.store.reserve_site_track_ids(target) {
                Ok(()) => self.reserved_ids = target,
                Err(e) => tracing::error!("reserving site-track ids: {e}"),
            }
        }
    }

    fn broadcast<T: serde::Serialize>(&self, event: &'static str, data: &T) {
        if self.events.receiver_count() > 0
            && let Ok(data) = serde_json::to_string(data)
        {
            let _ = self.events.send(LiveMessage { event, data: data.into(), changes: None });
        }
    }

    async fn store(&self, arrived: Instant, record: Record) {
        if self.to_writer.send((arrived, record)).await.is_err() {
            tracing::error!("store writer gone; record lost");
        }
    }

    /// If the frame just accepted from `robot` opened a seq hole, asks its publisher for
    /// the missing frames.
    fn repair_hole(&self, key: &str, robot: &sitetrack_proto::Id, source: Option<(zenoh::session::EntityGlobalId, u32)>) {
        let missing = self.ingest.opened_hole(robot);
        if let (Some(repair), Some((id, sn)), true) = (&self.repair, source, missing > 0) {
            repair.request(key, id, sn, missing);
        }
    }

    async fn handle(&mut self, input: Input) {
        let arrived = Instant::now();
        match input {
            Input::Frame { key, payload, received_ns, source } => match self.ingest.frame(&key, &payload, received_ns) {
                Ok(Accepted::Live { record, fusion }) => {
                    self.repair_hole(&key, &record.robot_id, source);
                    let (robot_id, seq, stamp_ns) = (record.robot_id.to_string(), record.seq, record.stamp_ns);
                    self.store(arrived, Record::Frame(record)).await;
                    // A merged site track's history and alerts follow the surviving id.
                    for &(merged, into) in &fusion.merged {
                        self.store(arrived, Record::Merge(MergeRecord { merged, into, stamp_ns })).await;
                        let mut changes = self.monitor.merged(merged, into, stamp_ns);
                        changes.extend(self.zones.merged(merged, into, stamp_ns));
                        self.alert_changes(arrived, changes).await;
                    }
                    if !fusion.updated.is_empty() {
                        self.store(arrived, Record::SiteTracks(fusion.updated)).await;
                    }
                    let tracks = self.ingest.tracks();
                    if self.events.receiver_count() > 0 {
                        let (data, changes) = self.track_json.event(&robot_id, seq, stamp_ns, received_ns, &tracks, &fusion.ended);
                        let _ = self.events.send(LiveMessage { event: "tracks", data: data.into(), changes: Some(changes.into()) });
                    }
                    self.check_alerts(stamp_ns, arrived, &tracks).await;
                    self.live.write().unwrap_or_else(|p| p.into_inner()).tracks = tracks;
                }
                Ok(Accepted::Late { record }) => {
                    self.repair_hole(&key, &record.robot_id, source);
                    self.store(arrived, Record::Frame(record)).await;
                }
                Ok(Accepted::Duplicate) | Err(_) => {}
            },
            Input::Status { key, payload, received_ns } => {
                self.ingest.status(&key, &payload, received_ns);
            }
            Input::Safety { key, payload, received_ns } => {
                // A change of level is stored and pushed to the dashboard at once; the
                // latest figures reach /robots with the periodic robots update.
                if let Some(change) = self.ingest.safety(&key, &payload, received_ns) {
                    self.store(arrived, Record::Safety(change)).await;
                    self.publish_robots(now_ns());
                }
            }
            Input::Liveliness { key, alive } => {
                let ended = self.ingest.liveliness(&key, alive);
                if !ended.is_empty() {
                    tracing::debug!(?ended, "site tracks ended with their robot");
                }
                let tracks = self.ingest.tracks();
                let now = now_ns();
                self.check_alerts(now, arrived, &tracks).await;
                self.live.write().unwrap_or_else(|p| p.into_inner()).tracks = tracks;
                self.publish_robots(now);
            }
            Input::RunLiveliness { key, alive } => {
                self.ingest.run_liveliness(&key, alive);
                self.publish_robots(now_ns());
            }
            Input::Missed(n) => self.ingest.metrics().zenoh_missed(u64::from(n)),
        }
    }

    /// A request of the API.
    async fn control(&mut self, request: api::Control) {
        match request {
            api::Control::SetTransform { robot, site_from_map, set_by, reply } => {
                let now = now_ns();
                let result = self.ingest.set_run_transform(&robot, site_from_map, &set_by, now);
                if let Ok(r) = &result {
                    tracing::info!(robot = %robot, run = r.run_id, ?site_from_map, set_by, "map-to-site transform set for the run");
                    self.store(Instant::now(), Record::RunTransform(r.clone())).await;
                    self.publish_robots(now);
                }
                let _ = reply.send(result);
            }
            api::Control::SetZones { zones } => {
                tracing::info!(zones = zones.len(), "zones set");
                let changes = self.zones.set_zones(zones, now_ns());
                self.alert_changes(Instant::now(), changes).await;
            }
            api::Control::Mute { zone, until_ns } => self.zones.mute(&zone, until_ns),
        }
    }

    /// Proximity of the live person tracks to the robots present at `stamp_ns`.
    async fn check_alerts(&mut self, stamp_ns: i64, arrived: Instant, tracks: &[SiteTrack]) {
        let robots = self.ingest.present_robots(stamp_ns, 1_000_000_000);
        let mut changes = self.monitor.update(stamp_ns, tracks, &robots);
        if !self.zones.zones().is_empty() {
            let local = local_time(&self.time_zone, stamp_ns);
            changes.extend(self.zones.update(stamp_ns, local, tracks, &robots));
        }
        self.alert_changes(arrived, changes).await;
    }

    /// Stores and broadcasts alert changes.
    async fn alert_changes(&mut self, arrived: Instant, changes: Vec<AlertChange>) {
        if changes.is_empty() {
            return;
        }
        // What people did about an alert stays with it (the API writes it into the live
        // alerts; both under the one lock).
        let changed: Vec<StoredAlert> = {
            let mut live = self.live.write().unwrap_or_else(|p| p.into_inner());
            let before = std::mem::take(&mut live.alerts);
            let with_workflow = |a: Alert| {
                let id = a.id();
                let was = before.iter().find(|b| b.alert.id() == id);
                StoredAlert {
                    alert: a,
                    acknowledged: was.and_then(|b| b.acknowledged.clone()),
                    resolved: was.and_then(|b| b.resolved.clone()),
                }
            };
            live.alerts = self.monitor.active().into_iter().chain(self.zones.active()).map(with_workflow).collect();
            changes
                .into_iter()
                .map(|c| match c {
                    AlertChange::Started(a) => StoredAlert { alert: a, acknowledged: None, resolved: None },
                    AlertChange::Ended(a) => with_workflow(a),
                })
                .collect()
        };
        for a in changed {
            let json = AlertJson::from(&a);
            if let Some(hooks) = &self.webhooks {
                let (kind, at) = match a.alert.ended_ns {
                    Some(t) => ("ended", t),
                    None => ("started", a.alert.started_ns),
                };
                hooks.send(kind, &json, &api::rfc3339(at));
            }
            self.store(arrived, Record::Alert(a.alert)).await;
            self.broadcast("alert", &json);
        }
    }

    fn publish_robots(&self, now: i64) {
        let robots = self.ingest.robots();
        let json: Vec<_> = robots.iter().map(|r| robot_json(r, self.ingest.metrics(), now, self.stale_after)).collect();
        self.live.write().unwrap_or_else(|p| p.into_inner()).robots = robots;
        self.broadcast("robots", &json);
    }
}

/// The site's local time at `stamp_ns`.
fn local_time(tz: &jiff::tz::TimeZone, stamp_ns: i64) -> LocalTime {
    let t = jiff::Timestamp::from_nanosecond(i128::from(stamp_ns)).unwrap_or(jiff::Timestamp::UNIX_EPOCH).to_zoned_datetime(tz.clone());
    let minute = u16::try_from(i16::from(t.hour()) * 60 + i16::from(t.minute())).unwrap_or(0);
    LocalTime { weekday: Weekday::from_monday(usize::try_from(t.weekday().to_monday_zero_offset()).unwrap_or(0)), minute }
}

fn writer_loop(
    store: Arc<dyn Store>,
    mut rx: mpsc::Receiver<(Instant, Record)>,
    metrics: Arc<Metrics>,
    health: &crate::health::Health,
    settings: &crate::config::StoreConfig,
    retention_ns: i64,
) {
    let (batch_rows, retry_for) = (settings.batch_rows, settings.retry_for());
    let mut last_purge = Instant::now();
    let mut batch: Vec<Record> = Vec::new();
    let mut arrivals: Vec<Instant> = Vec::new();
    while let Some((t, r)) = rx.blocking_recv() {
        let mut rows = r.rows();
        batch.push(r);
        arrivals.push(t);
        while rows < batch_rows {
            match rx.try_recv() {
                Ok((t, r)) => {
                    rows += r.rows();
                    batch.push(r);
                    arrivals.push(t);
                }
                Err(_) => break,
            }
        }
        match append_with_retry(store.as_ref(), &batch, &metrics, health, retry_for) {
            Ok(n) => {
                let latencies: Vec<f64> = arrivals.iter().map(|t| t.elapsed().as_secs_f64()).collect();
                metrics.stored(n, &latencies);
                health.store_result(true);
            }
            Err(e) => {
                health.store_result(false);
                tracing::error!(records = batch.len(), "store: {e}; batch lost");
            }
        }
        batch.clear();
        arrivals.clear();
        if last_purge.elapsed() >= settings.retention_check() {
            last_purge = Instant::now();
            if retention_ns > 0 {
                match store.purge_before(now_ns() - retention_ns) {
                    Ok(n) => metrics.purged(n),
                    Err(e) => tracing::warn!("retention: {e}"),
                }
            }
            if settings.retention_max_mb > 0 {
                match store.purge_to_size(settings.retention_max_mb.saturating_mul(1 << 20)) {
                    Ok(0) => {}
                    Ok(n) => {
                        tracing::info!(rows = n, max_mb = settings.retention_max_mb, "size retention deleted the oldest history");
                        metrics.purged(n);
                    }
                    Err(e) => tracing::warn!("size retention: {e}"),
                }
            }
        }
    }
}

/// Appends `batch`. A transient failure (disk or size cap full, busy, I/O) is retried
/// with a growing pause (0.1 s to 5 s) for up to `retry_for`, the server not ready
/// meanwhile (ingest waits on the full queue: nothing accepted is dropped); any other
/// failure is a bad record, isolated by writing the records one by one, so only it is
/// lost (and counted).
fn append_with_retry(
    store: &dyn Store,
    batch: &[Record],
    metrics: &Metrics,
    health: &crate::health::Health,
    retry_for: Duration,
) -> Result<u64, crate::store::StoreError> {
    let started = Instant::now();
    let mut pause = Duration::from_millis(100);
    loop {
        match store.append(batch) {
            Ok(n) => return Ok(n),
            Err(e) if e.is_transient() && started.elapsed() < retry_for => {
                metrics.store_error();
                health.store_result(false);
                tracing::warn!("store: {e}; retrying in {pause:?}");
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_secs(5));
            }
            Err(e) if e.is_transient() => {
                metrics.store_error();
                return Err(e);
            }
            Err(e) if batch.len() > 1 => {
                metrics.store_error();
                tracing::warn!("store: {e}; writing the batch's {} records one by one", batch.len());
                let mut rows = 0;
                for r in batch {
                    match append_with_retry(store, std::slice::from_ref(r), metrics, health, retry_for) {
                        Ok(n) => rows += n,
                        Err(e) => tracing::error!("store: {e}; one record lost"),
                    }
                }
                return Ok(rows);
            }
            Err(e) => {
                metrics.store_error();
                return Err(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};
    use sitetrack_proto::{Id, Label, MotionState};

    fn track(id: u64, x: f64) -> SiteTrack {
        SiteTrack {
            id,
            stamp_ns: 5,
            first_seen_ns: 1,
            position: Vector2::new(x, 2.0),
            velocity: Vector2::new(0.1, 0.0),
            covariance: Matrix2::new(0.1, 0.0, 0.0, 0.1),
            label: Label::Person,
            confidence: 0.8,
            state: MotionState::Moving,
            half_width: 0.3,
            robots: vec![Id::parse("r1").unwrap()],
        }
    }

    fn serde_event(robot_id: &str, tracks: &[SiteTrack], ended: &[u64]) -> serde_json::Value {
        let e = TracksEvent {
            robot_id: robot_id.into(),
            seq: 3,
            stamp_ns: 4,
            received_ns: 6,
            tracks: tracks.iter().map(SiteTrackJson::from).collect(),
            ended: ended.to_vec(),
        };
        serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap()
    }

    #[test]
    fn the_cached_tracks_event_is_the_serialised_one_and_changes_replay_to_it() {
        let mut cache = TrackJsonCache::default();
        let steps: [(Vec<SiteTrack>, Vec<u64>); 5] = [
            (vec![track(1, 1.0), track(2, 2.0)], vec![]),
            (vec![track(1, 1.5), track(2, 2.0)], vec![]),
            // Track 1 ended without being reported (its robot went offline meanwhile).
            (vec![track(2, 2.0), track(3, 3.0)], vec![]),
            (vec![track(2, 2.5), track(3, 3.0)], vec![]),
            (vec![], vec![2, 3]),
        ];
        let mut replayed: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
        let mut changed_counts = Vec::new();
        for (tracks, ended) in steps {
            let (data, changes) = cache.event("robot-\"1\"", 3, 4, 6, &tracks, &ended);
            let full = serde_event("robot-\"1\"", &tracks, &ended);
            assert_eq!(serde_json::from_str::<serde_json::Value>(&data).unwrap(), full);
            assert_eq!(cache.tracks.len(), tracks.len(), "ended tracks leave the cache");
            // A client applying the changes in order holds the full list.
            let c: serde_json::Value = serde_json::from_str(&changes).unwrap();
            for t in c["tracks"].as_array().unwrap() {
                replayed.insert(t["id"].as_u64().unwrap(), t.clone());
            }
            for id in c["ended"].as_array().unwrap() {
                replayed.remove(&id.as_u64().unwrap());
            }
            assert_eq!(replayed.values().cloned().collect::<Vec<_>>(), full["tracks"].as_array().unwrap().clone());
            changed_counts.push(c["tracks"].as_array().unwrap().len());
        }
        assert_eq!(changed_counts, vec![2, 1, 1, 1, 0], "only what changed is sent");
    }

    /// Two loopback peers, multicast scouting off: one listening, one connected to it.
    async fn peers() -> (zenoh::Session, zenoh::Session) {
        let settings = |connect: &[String], listen: &[String]| {
            sitetrack_common::session_config(&sitetrack_common::SessionSettings {
                mode: "peer",
                connect,
                listen,
                multicast_scouting: false,
                reconnect_max: None,
                tls: None,
            })
            .unwrap()
        };
        let a = zenoh::open(settings(&[], &["tcp/127.0.0.1:0".into()])).await.unwrap();
        let endpoint = sitetrack_common::bound_endpoints(&a).await.into_iter().next().unwrap();
        let b = zenoh::open(settings(&[endpoint], &[])).await.unwrap();
        (a, b)
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_hole_repair_gets_exactly_the_missing_samples_from_the_publishers_cache() {
        use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};
        let (robot, server) = peers().await;
        let key = "sitetrack/site-a/robot/r1/tracks";
        let publisher = robot
            .declare_publisher(key)
            .cache(CacheConfig::default().max_samples(50))
            .sample_miss_detection(MissDetectionConfig::default())
            .await
            .unwrap();
        // The server would have seen none of these: they reach the cache only.
        for i in 0..10u8 {
            publisher.put(vec![i]).await.unwrap();
        }
        // Ready when the server's session routes queries to the cache (declarations travel).
        let mut reachable = false;
        for _ in 0..100 {
            let probe = server.get(format!("{key}/@adv/**")).accept_replies(zenoh::query::ReplyKeyExpr::Any).await.unwrap();
            if probe.recv_async().await.is_ok() {
                reachable = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert!(reachable, "the cache never answered");
        let (tx, mut rx) = mpsc::channel(64);
        let repair = HoleRepair { session: server, to_ingest: tx.downgrade(), timeout: Duration::from_secs(5) };
        // Sample 7 arrived and opened a hole of 4: samples 3..=6 are asked for.
        repair.request(key, publisher.id(), 7, 4);
        let mut got = Vec::new();
        while let Ok(Some(input)) = tokio::time::timeout(Duration::from_secs(10), rx.recv()).await {
            let Input::Frame { key: k, payload, source, .. } = input else { panic!("not a frame") };
            assert_eq!((k.as_str(), source), (key, None), "replies come back as frames of the tracks key");
            got.extend(payload);
            if got.len() == 4 {
                break;
            }
        }
        assert_eq!(got, [3, 4, 5, 6]);
        // A sample with nothing before it asks for nothing (and does not underflow).
        repair.request(key, publisher.id(), 0, 3);
    }
}
