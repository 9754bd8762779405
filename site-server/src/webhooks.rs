//! Outgoing webhooks for alert events.
//!
//! Each alert event (`alert.started`, `alert.ended`, `alert.acknowledged`,
//! `alert.resolved`) has an id, `{alert id}.{started|ended|acknowledged|resolved}`. The
//! [`Outbox`] hands events to the delivery task, which stores one row per event and hook
//! (`webhook_outbox`; a row already there is not added again, so an event is queued once)
//! and POSTs each due row: JSON, `X-Sitetrack-Event-Id`, `X-Sitetrack-Timestamp` (UNIX
//! seconds) and `X-Sitetrack-Signature: sha256=` the hex HMAC-SHA256 of
//! `{timestamp}.{body}` with the hook's key. A 2xx answer delivers it; anything else (or no
//! answer within `timeout_ms`) is retried after `backoff_initial_ms`, doubling up to
//! `backoff_max_ms`, until `max_attempts`. Rows survive a restart; retention removes
//! delivered and given-up ones with the rest of the history.
//!
//! The client is a plain HTTP/1.1 request over TCP (TLS with rustls and ring, as the rest
//! of the server), `Connection: close`, that reads only the status line.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use rustls::pki_types::pem::PemObject as _;
use rustls::pki_types::{CertificateDer, ServerName};
use tokio::io::{AsyncRead, AsyncReadExt as _, AsyncWrite, AsyncWriteExt as _};
use tokio::sync::{mpsc, watch};

use crate::api::AlertJson;
use crate::config::WebhooksConfig;
use crate::store::{Store, WebhookDelivery, WebhookOutcome};

/// Where a hook's events go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Target {
    /// https (else plain http, loopback only).
    pub tls: bool,
    /// Host name or address.
    pub host: String,
    /// Port.
    pub port: u16,
    /// Path and query, from `/`.
    pub path: String,
}

impl Target {
    /// `https://host[:port][/path]`, or `http://` to a loopback address (127.0.0.0/8,
    /// `[::1]`, `localhost`).
    pub fn parse(url: &str) -> Result<Self, String> {
        let (tls, rest) = if let Some(r) = url.strip_prefix("https://") {
            (true, r)
        } else if let Some(r) = url.strip_prefix("http://") {
            (false, r)
        } else {
            return Err("must start with https:// (or http:// to a loopback address)".into());
        };
        let (authority, path) = rest.find('/').map_or((rest, "/"), |i| rest.split_at(i));
        if authority.is_empty() || authority.contains('@') || path.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err("needs a host, no user info, no spaces".into());
        }
        let default_port = if tls { 443 } else { 80 };
        let port_of = |p: &str| p.parse::<u16>().map_err(|_| format!("port {p:?} is not a number"));
        let (host, port) = if let Some(v6) = authority.strip_prefix('[') {
            // [v6 address] or [v6 address]:port
            let (h, rest) = v6.split_once(']').ok_or("an IPv6 address needs its closing ]")?;
            let port = match rest.strip_prefix(':') {
                Some(p) => port_of(p)?,
                None if rest.is_empty() => default_port,
                None => return Err("after ] only :port".into()),
            };
            (h.to_string(), port)
        } else {
            match authority.rsplit_once(':') {
                Some((h, p)) => (h.to_string(), port_of(p)?),
                None => (authority.to_string(), default_port),
            }
        };
        if host.is_empty() {
            return Err("needs a host".into());
        }
        let loopback = host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|a| a.is_loopback());
        if !tls && !loopback {
            return Err("plain http only to a loopback address; use https".into());
        }
        Ok(Self { tls, host, port, path: path.to_string() })
    }
}

/// `sha256=` and the hex HMAC-SHA256 of `{timestamp}.{body}` under `key`.
pub fn signature(key: &[u8], timestamp: i64, body: &str) -> String {
    let key = ring::hmac::Key::new(ring::hmac::HMAC_SHA256, key);
    let tag = ring::hmac::sign(&key, format!("{timestamp}.{body}").as_bytes());
    format!("sha256={}", crate::auth::hex(tag.as_ref()))
}

/// An event's id and JSON body.
fn event(kind: &str, site: &str, alert: &AlertJson, at: &str) -> (String, String) {
    let id = format!("{}.{kind}", alert.id);
    let body = serde_json::json!({ "event_id": id, "type": format!("alert.{kind}"), "site_id": site, "time": at, "alert": alert });
    (id, body.to_string())
}

/// Hands alert events to the delivery task (cheap to clone; never blocks the caller).
#[derive(Debug, Clone)]
pub struct Outbox {
    site: String,
    tx: mpsc::Sender<(String, String)>,
}

impl Outbox {
    /// Queues the event `alert.{kind}` of `alert` (`kind`: started, ended, acknowledged,
    /// resolved). A full queue drops it with an error in the log (the alert itself is
    /// stored).
    pub fn send(&self, kind: &str, alert: &AlertJson, at: &str) {
        if let Err(e) = self.tx.try_send(event(kind, &self.site, alert, at)) {
            tracing::error!(alert = %alert.id, "webhook event not queued: {e}");
        }
    }
}

struct Hook {
    url: String,
    target: Target,
    key: Vec<u8>,
    tls: Option<tokio_rustls::TlsConnector>,
}

fn tls_connector(ca_file: &Path) -> anyhow::Result<tokio_rustls::TlsConnector> {
    let mut roots = rustls::RootCertStore::empty();
    for cert in CertificateDer::pem_file_iter(ca_file).with_context(|| format!("webhook ca_file {}", ca_file.display()))? {
        roots.add(cert.with_context(|| format!("webhook ca_file {}", ca_file.display()))?)?;
    }
    // ring, the one provider (see http.rs).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(tokio_rustls::TlsConnector::from(Arc::new(config)))
}

/// Starts the delivery task (none without hooks); it ends when `stop` turns true.
pub fn start(
    config: &WebhooksConfig,
    site: &str,
    store: Arc<dyn Store>,
    clock: Arc<dyn sitetrack_common::Clock>,
    stop: watch::Receiver<bool>,
) -> anyhow::Result<Option<(Outbox, tokio::task::JoinHandle<()>)>> {
    if config.hooks.is_empty() {
        return Ok(None);
    }
    let mut hooks = Vec::new();
    for h in &config.hooks {
        let target = Target::parse(&h.url).map_err(|e| anyhow::anyhow!("webhook {}: {e}", h.url))?;
        let key = std::fs::read(&h.secret_file).with_context(|| format!("webhook secret_file {}", h.secret_file.display()))?;
        let key = key.trim_ascii_end().to_vec();
        anyhow::ensure!(key.len() >= 16, "webhook secret_file {}: a key of at least 16 bytes", h.secret_file.display());
        let tls = if target.tls {
            Some(tls_connector(h.ca_file.as_deref().unwrap_or(Path::new("/etc/ssl/certs/ca-certificates.crt")))?)
        } else {
            None
        };
        hooks.push(Hook { url: h.url.clone(), target, key, tls });
    }
    let (tx, rx) = mpsc::channel(4096);
    let task = tokio::spawn(deliver(Arc::new(hooks), config.clone(), store, clock, rx, stop));
    Ok(Some((Outbox { site: site.to_string(), tx }, task)))
}

async fn blocking<T: Send + 'static>(
    store: &Arc<dyn Store>,
    f: impl FnOnce(&dyn Store) -> anyhow::Result<T> + Send + 'static,
) -> anyhow::Result<T> {
    let store = store.clone();
    tokio::task::spawn_blocking(move || f(store.as_ref())).await?
}

async fn deliver(
    hooks: Arc<Vec<Hook>>,
    config: WebhooksConfig,
    store: Arc<dyn Store>,
    clock: Arc<dyn sitetrack_common::Clock>,
    mut rx: mpsc::Receiver<(String, String)>,
    mut stop: watch::Receiver<bool>,
) {
    let urls: Vec<String> = hooks.iter().map(|h| h.url.clone()).collect();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    loop {
        tokio::select! {
            first = rx.recv() => {
                let Some(first) = first else { break };
                let mut events = vec![first];
                while let Ok(e) = rx.try_recv() {
                    events.push(e);
                }
                let (urls, now) = (urls.clone(), clock.now_ns());
                if let Err(e) = blocking(&store, move |s| Ok(s.enqueue_webhooks(&events, &urls, now)?)).await {
                    tracing::error!("webhook events not stored: {e:#}");
                }
            }
            _ = tick.tick() => {}
            _ = stop.changed() => break,
        }
        let now = clock.now_ns();
        let due = match blocking(&store, move |s| Ok(s.due_webhooks(now, 32)?)).await {
            Ok(d) => d,
            Err(e) => {
                tracing::error!("webhook outbox: {e:#}");
                continue;
            }
        };
        for d in due {
            let Some(hook) = hooks.iter().find(|h| h.url == d.url) else {
                // A hook since removed from the config.
                let outcome = WebhookOutcome::GaveUp { error: "the hook is no longer configured".into() };
                let _ = blocking(&store, move |s| Ok(s.webhook_attempt(&d.event_id, &d.url, &outcome)?)).await;
                continue;
            };
            let outcome = attempt(hook, &d, &config, clock.as_ref()).await;
            if let WebhookOutcome::Retry { error, .. } | WebhookOutcome::GaveUp { error } = &outcome {
                tracing::warn!(event = %d.event_id, url = %d.url, attempt = d.attempts + 1, "webhook delivery failed: {error}");
            }
            if let Err(e) = blocking(&store, move |s| Ok(s.webhook_attempt(&d.event_id, &d.url, &outcome)?)).await {
                tracing::error!("webhook outbox: {e:#}");
            }
        }
    }
}

async fn attempt(hook: &Hook, d: &WebhookDelivery, config: &WebhooksConfig, clock: &dyn sitetrack_common::Clock) -> WebhookOutcome {
    let timestamp = clock.now_ns().div_euclid(1_000_000_000);
    let result = tokio::time::timeout(Duration::from_millis(config.timeout_ms), post(hook, d, timestamp)).await;
    let error = match result {
        Ok(Ok(status)) if (200..300).contains(&status) => return WebhookOutcome::Delivered { at_ns: clock.now_ns() },
        Ok(Ok(status)) => format!("HTTP {status}"),
        Ok(Err(e)) => format!("{e:#}"),
        Err(_) => format!("no answer within {} ms", config.timeout_ms),
    };
    let attempts = d.attempts + 1;
    if attempts >= config.max_attempts {
        return WebhookOutcome::GaveUp { error };
    }
    let wait_ms = config.backoff_initial_ms.saturating_mul(1u64 << (attempts - 1).min(30)).min(config.backoff_max_ms);
    WebhookOutcome::Retry {
        next_ns: clock.now_ns().saturating_add(i64::try_from(wait_ms).unwrap_or(i64::MAX).saturating_mul(1_000_000)),
        error,
    }
}

async fn post(hook: &Hook, d: &WebhookDelivery, timestamp: i64) -> anyhow::Result<u16> {
    let t = &hook.target;
    let host_header = if t.host.contains(':') { format!("[{}]:{}", t.host, t.port) } else { format!("{}:{}", t.host, t.port) };
    let request = format!(
        "POST {path} HTTP/1.1\r\nHost: {host_header}\r\nUser-Agent: sitetrack-site-server/{version}\r\nContent-Type: application/json\r\n\
         Content-Length: {len}\r\nConnection: close\r\nX-Sitetrack-Event-Id: {id}\r\nX-Sitetrack-Timestamp: {timestamp}\r\n\
         X-Sitetrack-Signature: {signature}\r\n\r\n{body}",
        path = t.path,
        version = env!("CARGO_PKG_VERSION"),
        len = d.body.len(),
        id = d.event_id,
        signature = signature(&hook.key, timestamp, &d.body),
        body = d.body,
    );
    let tcp = tokio::net::TcpStream::connect((t.host.as_str(), t.port)).await.context("connect")?;
    match &hook.tls {
        Some(tls) => {
            let name = ServerName::try_from(t.host.clone()).context("server name")?;
            exchange(tls.connect(name, tcp).await.context("TLS")?, &request).await
        }
        None => exchange(tcp, &request).await,
    }
}

/// Writes the request and reads the status code off the response's first line.
async fn exchange<S: AsyncRead + AsyncWrite + Unpin>(mut stream: S, request: &str) -> anyhow::Result<u16> {
    stream.write_all(request.as_bytes()).await.context("send")?;
    stream.flush().await.context("send")?;
    let mut head = Vec::new();
    let mut buf = [0u8; 256];
    while !head.windows(2).any(|w| w == b"\r\n") {
        let n = stream.read(&mut buf).await.context("read")?;
        anyhow::ensure!(n > 0 && head.len() < 4096, "no status line");
        head.extend_from_slice(&buf[..n]);
    }
    let line = String::from_utf8_lossy(&head);
    let status = line.split_whitespace().nth(1).and_then(|s| s.parse().ok());
    anyhow::ensure!(line.starts_with("HTTP/1."), "not an HTTP/1 answer");
    status.context("no status code")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_https_or_loopback_http() {
        let t = Target::parse("https://hooks.example.com/site/a?x=1").unwrap();
        assert_eq!((t.tls, t.host.as_str(), t.port, t.path.as_str()), (true, "hooks.example.com", 443, "/site/a?x=1"));
        let t = Target::parse("http://127.0.0.1:8099").unwrap();
        assert_eq!((t.tls, t.port, t.path.as_str()), (false, 8099, "/"));
        assert_eq!(Target::parse("http://[::1]:9/h").unwrap().host, "::1");
        let t = Target::parse("http://[::1]/h").unwrap();
        assert_eq!((t.host.as_str(), t.port), ("::1", 80));
        assert_eq!(Target::parse("https://localhost:8443").unwrap().port, 8443);
        assert!(Target::parse("http://hooks.example.com/").unwrap_err().contains("loopback"));
        assert!(
            Target::parse("ftp://x/").is_err() && Target::parse("https://u:p@x/").is_err() && Target::parse("https://x:99999/").is_err()
        );
    }

    #[test]
    fn the_signature_is_rfc_4231s_hmac_sha256() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?" (here the
        // timestamp and the dot are part of the signed text).
        let sig = signature(b"Jefe", 0, "what do ya want for nothing?");
        let direct = ring::hmac::sign(&ring::hmac::Key::new(ring::hmac::HMAC_SHA256, b"Jefe"), b"0.what do ya want for nothing?");
        assert_eq!(sig, format!("sha256={}", direct.as_ref().iter().map(|b| format!("{b:02x}")).collect::<String>()));
        let plain = ring::hmac::sign(&ring::hmac::Key::new(ring::hmac::HMAC_SHA256, b"Jefe"), b"what do ya want for nothing?");
        let hex: String = plain.as_ref().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
    }
}
