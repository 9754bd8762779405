//! The running server: Zenoh ingest -> [`Ingest`] -> batching SQLite writer, the live
//! snapshot and stream, and the HTTP API. Thin adapters around the plain parts.
//!
//! Tasks: Zenoh callbacks push raw samples into a bounded queue (full: counted and
//! dropped, never blocking Zenoh); one ingest task owns the fusion state, updates the
//! snapshot, broadcasts live events and hands records to the writer thread through a
//! bounded channel (full: ingest waits, back-pressure); the writer thread commits
//! batches in one transaction each and applies the retention.

use std::net::SocketAddr;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use sitetrack_proto::keys;
use tokio::sync::{broadcast, mpsc, watch};
use zenoh::sample::SampleKind;
use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

use crate::api::{self, AppState, LiveMessage, LiveSnapshot, SiteTrackJson, now_ns, robot_json};
use crate::config::{ServerConfig, ServerZenohConfig};
use crate::ingest::{Accepted, Ingest};
use crate::metrics::{Metrics, Rejection};
use crate::store::{Record, SqliteStore, Store};

/// What Zenoh hands the ingest task.
#[derive(Debug)]
enum Input {
    Frame { key: String, payload: Vec<u8>, received_ns: i64 },
    Status { key: String, payload: Vec<u8>, received_ns: i64 },
    Liveliness { key: String, alive: bool },
    Missed(u32),
}

/// Data of the live stream's `tracks` event.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct TracksEvent {
    /// The frame that caused the update.
    pub robot_id: String,
    pub seq: u64,
    pub stamp_ns: i64,
    pub received_ns: i64,
    /// All live site tracks after the update.
    pub tracks: Vec<SiteTrackJson>,
    /// Site tracks that ended.
    pub ended: Vec<u64>,
}

fn zenoh_config(z: &ServerZenohConfig) -> anyhow::Result<zenoh::Config> {
    let json = |v: &dyn erased::Json| v.text();
    let mut c = zenoh::Config::default();
    let set =
        |c: &mut zenoh::Config, key: &str, value: String| c.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh {key}: {e}"));
    set(&mut c, "mode", json(&z.mode))?;
    set(&mut c, "listen/endpoints", json(&z.listen))?;
    set(&mut c, "connect/endpoints", json(&z.connect))?;
    set(&mut c, "scouting/multicast/enabled", json(&z.multicast_scouting))?;
    set(&mut c, "timestamping/enabled", "true".into())?;
    Ok(c)
}

mod erased {
    /// JSON text of a config value.
    pub trait Json {
        fn text(&self) -> String;
    }
    impl<T: serde::Serialize> Json for T {
        fn text(&self) -> String {
            serde_json::to_string(self).unwrap_or_else(|_| "null".into())
        }
    }
}

/// A running site server.
pub struct Server {
    http_addr: SocketAddr,
    store: Arc<SqliteStore>,
    metrics: Arc<Metrics>,
    live: Arc<RwLock<LiveSnapshot>>,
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
        config.validate()?;
        let site = config.site()?;
        let store = Arc::new(SqliteStore::open(&config.data_dir).with_context(|| format!("store in {}", config.data_dir.display()))?);
        let resume = store.resume_state()?;
        let metrics = Arc::new(Metrics::default());
        let mut ingest = Ingest::new(&config, &resume, metrics.clone())?;
        let live = Arc::new(RwLock::new(LiveSnapshot { tracks: Vec::new(), robots: ingest.robots() }));
        let (events, _) = broadcast::channel::<LiveMessage>(1024);
        let (stop, stop_rx) = watch::channel(false);

        // Writer thread.
        let (to_writer, from_ingest) = mpsc::channel::<(Instant, Record)>(config.store.queue_batches);
        let writer = {
            let store: Arc<dyn Store> = store.clone();
            let metrics = metrics.clone();
            let batch_rows = config.store.batch_rows;
            let retention_ns = (config.retention_hours * 3600e9) as i64;
            std::thread::Builder::new()
                .name("sqlite-writer".into())
                .spawn(move || writer_loop(store, from_ingest, metrics, batch_rows, retention_ns))?
        };

        // Zenoh.
        let session = zenoh::open(zenoh_config(&config.zenoh)?).await.map_err(|e| anyhow::anyhow!("zenoh session: {e}"))?;
        let (to_ingest, mut inputs) = mpsc::channel::<Input>(config.ingest.queue_frames);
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
                        Input::Frame { key: s.key_expr().to_string(), payload: s.payload().to_bytes().into_owned(), received_ns: now_ns() },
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
        }
        drop(to_ingest);

        // Ingest task.
        let stale_after_ms = config.ingest.stale_after_ms;
        let ingest_task = {
            let live = live.clone();
            let events = events.clone();
            let metrics = metrics.clone();
            let mut stop_rx = stop_rx.clone();
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_millis(250));
                let mut last_robots = Instant::now();
                loop {
                    tokio::select! {
                        input = inputs.recv() => {
                            let Some(input) = input else { break };
                            handle(&mut ingest, input, &to_writer, &live, &events).await;
                        }
                        _ = tick.tick() => {
                            let now = now_ns();
                            ingest.tick(now);
                            metrics.set_store_queue(to_writer.max_capacity() - to_writer.capacity());
                            if last_robots.elapsed() >= Duration::from_secs(1) {
                                last_robots = Instant::now();
                                publish_robots(&ingest, &live, &events, now, stale_after_ms);
                            }
                        }
                        _ = stop_rx.changed() => break,
                    }
                }
                // Drain what is queued, then let the writer finish.
                while let Ok(input) = inputs.try_recv() {
                    handle(&mut ingest, input, &to_writer, &live, &events).await;
                }
                ingest.tick(i64::MIN);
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
            stale_after_ms,
            clock: now_ns,
        };
        let mut http_stop = stop_rx.clone();
        let http = tokio::spawn(async move {
            let shutdown = async move {
                let _ = http_stop.changed().await;
            };
            if let Err(e) = axum::serve(listener, api::app(state)).with_graceful_shutdown(shutdown).await {
                tracing::error!("HTTP server: {e}");
            }
        });
        tracing::info!(site = %site, http = %http_addr, zenoh = ?config.zenoh.listen, "site-server running");
        Ok(Self { http_addr, store, metrics, live, stop, session, tracks_sub, ingest: ingest_task, http, writer })
    }

    pub fn http_addr(&self) -> SocketAddr {
        self.http_addr
    }

    pub fn store(&self) -> Arc<dyn Store> {
        self.store.clone()
    }

    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    pub fn live(&self) -> LiveSnapshot {
        self.live.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Stops taking samples, stores everything taken, and closes.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        self.tracks_sub.undeclare().await.map_err(|e| anyhow::anyhow!("zenoh undeclare: {e}"))?;
        self.session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        let _ = self.stop.send(true);
        self.ingest.await.context("ingest task")?;
        let _ = self.http.await;
        tokio::task::spawn_blocking(move || self.writer.join())
            .await
            .context("writer")?
            .map_err(|_| anyhow::anyhow!("writer thread panicked"))?;
        tracing::info!("site-server stopped");
        Ok(())
    }
}

async fn handle(
    ingest: &mut Ingest,
    input: Input,
    to_writer: &mpsc::Sender<(Instant, Record)>,
    live: &RwLock<LiveSnapshot>,
    events: &broadcast::Sender<LiveMessage>,
) {
    let arrived = Instant::now();
    match input {
        Input::Frame { key, payload, received_ns } => match ingest.frame(&key, &payload, received_ns) {
            Ok(Accepted::Live { record, fusion }) => {
                let event = TracksEvent {
                    robot_id: record.robot_id.to_string(),
                    seq: record.seq,
                    stamp_ns: record.stamp_ns,
                    received_ns,
                    tracks: Vec::new(),
                    ended: fusion.ended.clone(),
                };
                let _ = to_writer.send((arrived, Record::Frame(record))).await;
                if !fusion.updated.is_empty() {
                    let _ = to_writer.send((arrived, Record::SiteTracks(fusion.updated))).await;
                }
                let tracks = ingest.tracks();
                let event = TracksEvent { tracks: tracks.iter().map(SiteTrackJson::from).collect(), ..event };
                {
                    let mut l = live.write().unwrap_or_else(|p| p.into_inner());
                    l.tracks = tracks;
                }
                if events.receiver_count() > 0
                    && let Ok(data) = serde_json::to_string(&event)
                {
                    let _ = events.send(LiveMessage { event: "tracks", data: data.into() });
                }
            }
            Ok(Accepted::Late { record }) => {
                let _ = to_writer.send((arrived, Record::Frame(record))).await;
            }
            Ok(Accepted::Duplicate) | Err(_) => {}
        },
        Input::Status { key, payload, received_ns } => {
            ingest.status(&key, &payload, received_ns);
        }
        Input::Liveliness { key, alive } => {
            let ended = ingest.liveliness(&key, alive);
            let tracks = ingest.tracks();
            live.write().unwrap_or_else(|p| p.into_inner()).tracks = tracks;
            if !ended.is_empty() {
                tracing::debug!(?ended, "site tracks ended with their robot");
            }
            publish_robots(ingest, live, events, now_ns(), ingest.ingest_config().stale_after_ms);
        }
        Input::Missed(n) => ingest.metrics().zenoh_missed(u64::from(n)),
    }
}

fn publish_robots(ingest: &Ingest, live: &RwLock<LiveSnapshot>, events: &broadcast::Sender<LiveMessage>, now: i64, stale_after_ms: u64) {
    let robots = ingest.robots();
    let json: Vec<_> = robots.iter().map(|r| robot_json(r, ingest.metrics(), now, stale_after_ms)).collect();
    live.write().unwrap_or_else(|p| p.into_inner()).robots = robots;
    if events.receiver_count() > 0
        && let Ok(data) = serde_json::to_string(&json)
    {
        let _ = events.send(LiveMessage { event: "robots", data: data.into() });
    }
}

fn writer_loop(
    store: Arc<dyn Store>,
    mut rx: mpsc::Receiver<(Instant, Record)>,
    metrics: Arc<Metrics>,
    batch_rows: usize,
    retention_ns: i64,
) {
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
        match store.append(&batch) {
            Ok(n) => {
                let latencies: Vec<f64> = arrivals.iter().map(|t| t.elapsed().as_secs_f64()).collect();
                metrics.stored(n, &latencies);
            }
            Err(e) => {
                metrics.store_error();
                tracing::error!(records = batch.len(), "store: {e}; batch lost");
            }
        }
        batch.clear();
        arrivals.clear();
        if retention_ns > 0 && last_purge.elapsed() >= Duration::from_secs(60) {
            last_purge = Instant::now();
            match store.purge_before(now_ns() - retention_ns) {
                Ok(n) => metrics.purged(n),
                Err(e) => tracing::warn!("retention: {e}"),
            }
        }
    }
}
