//! The HTTP listener: hyper's HTTP/1.1 connections over TCP or TLS (rustls with ring),
//! with a cap on open connections (more wait in the kernel's backlog until one closes),
//! a header-read timeout (a client that never finishes its headers is closed, and so is
//! an idle keep-alive connection), and a graceful stop. axum's `serve` offers neither the
//! cap nor the timeout.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use rustls::pki_types::pem::PemObject as _;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};

use crate::metrics::Metrics;

/// How connections are served.
#[derive(Debug, Clone)]
pub(crate) struct ConnectionLimits {
    /// Open connections at most.
    pub max_connections: usize,
    /// Headers of a request must arrive within this (also closes idle keep-alives).
    pub header_read_timeout: Duration,
}

/// A rustls acceptor for the certificate chain and key in `certificate` and `key` (PEM),
/// with the ring provider (the only one linked).
pub(crate) fn tls_acceptor(certificate: &Path, key: &Path) -> anyhow::Result<tokio_rustls::TlsAcceptor> {
    let chain = CertificateDer::pem_file_iter(certificate)
        .with_context(|| format!("http.tls.certificate {}", certificate.display()))?
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("http.tls.certificate {}", certificate.display()))?;
    let key = PrivateKeyDer::from_pem_file(key).with_context(|| format!("http.tls.private_key {}", key.display()))?;
    // ring is the one provider (aws-lc needs CMake); rustls deprecates it for lacking
    // post-quantum key exchange, which a site dashboard can live without for now.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    let config = rustls::ServerConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()?
        .with_no_client_auth()
        .with_single_cert(chain, key)
        .context("http.tls")?;
    Ok(tokio_rustls::TlsAcceptor::from(Arc::new(config)))
}

/// Serves `app` on `listener` until `stop` turns true, then lets open connections finish
/// their requests (at most `drain` long).
pub(crate) async fn serve(
    listener: TcpListener,
    app: Router,
    limits: ConnectionLimits,
    tls: Option<tokio_rustls::TlsAcceptor>,
    metrics: Arc<Metrics>,
    mut stop: watch::Receiver<bool>,
    drain: Duration,
) {
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    loop {
        // Wait for a free slot before accepting: past the cap, clients queue in the
        // backlog instead of being refused.
        let permit = tokio::select! {
            p = slots.clone().acquire_owned() => match p { Ok(p) => p, Err(_) => break },
            _ = stop.changed() => break,
        };
        let (tcp, _peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of descriptors, say: back off instead of spinning.
                    tracing::warn!("HTTP accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = stop.changed() => break,
        };
        let _ = tcp.set_nodelay(true);
        let (app, limits, tls, metrics, stop) = (app.clone(), limits.clone(), tls.clone(), metrics.clone(), stop.clone());
        tokio::spawn(async move {
            let _permit = permit;
            match tls {
                None => connection(TokioIo::new(tcp), app, &limits, stop).await,
                Some(acceptor) => match tokio::time::timeout(limits.header_read_timeout, acceptor.accept(tcp)).await {
                    Ok(Ok(stream)) => connection(TokioIo::new(stream), app, &limits, stop).await,
                    Ok(Err(e)) => {
                        metrics.http_refused("tls_handshake");
                        tracing::debug!("HTTPS handshake: {e}");
                    }
                    Err(_) => metrics.http_refused("tls_handshake_timeout"),
                },
            }
        });
    }
    // Every slot back: every connection closed.
    let max = u32::try_from(limits.max_connections).unwrap_or(u32::MAX);
    if tokio::time::timeout(drain, slots.acquire_many(max)).await.is_err() {
        tracing::warn!("HTTP connections still open after {drain:?}; closing them");
    }
}

async fn connection<I>(io: TokioIo<I>, app: Router, limits: &ConnectionLimits, mut stop: watch::Receiver<bool>)
where
    I: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let service = TowerToHyperService::new(app);
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout);
    let conn = builder.serve_connection(io, service).with_upgrades();
    tokio::pin!(conn);
    tokio::select! {
        r = conn.as_mut() => {
            if let Err(e) = r {
                tracing::debug!("HTTP connection: {e}");
            }
            return;
        }
        _ = stop.changed() => {}
    }
    conn.as_mut().graceful_shutdown();
    if let Err(e) = conn.await {
        tracing::debug!("HTTP connection: {e}");
    }
}
