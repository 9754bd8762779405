//! What every request passes before its handler: the `Host` allow-list, the bearer token
//! and scope its route needs, JSON-only bodies for changes (a cross-site form post can
//! set neither the header nor the content type without a CORS preflight, which this
//! server never grants), and the request timeout.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{AppState, Problem};
use crate::auth::{Refusal, Scope};

/// What a route needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Anyone (health, the OpenAPI document, the dashboard's files).
    Open,
    /// A token with this scope.
    Needs(Scope),
}

/// The HTTP limits and host rule the guard applies (from `[http]`).
#[derive(Debug)]
pub struct HttpLimits {
    /// Requests other than the stream and exports answer within this.
    pub request_timeout: Duration,
    /// Host names allowed in `Host` (lower case, no port); empty: [`Self::bind_host`] and
    /// the loopback names.
    pub allowed_hosts: Vec<String>,
    /// The bind address's IP, allowed as a host.
    pub bind_host: std::net::IpAddr,
    /// Live-stream client slots.
    pub stream_slots: Arc<tokio::sync::Semaphore>,
    /// Rows one CSV export may hold.
    pub export_max_rows: u64,
    /// Positions a site plan may hold.
    pub plan_max_vertices: usize,
    /// The dashboard's monitored range around each online robot, metres.
    pub monitored_range_m: f64,
    /// Report settings (`[reports]`; the defaults until the server sets them).
    pub reports: crate::reports::ReportConfig,
}

impl HttpLimits {
    /// The limits of `http` for a server bound to `bind`.
    pub fn new(http: &crate::config::HttpConfig, bind: std::net::SocketAddr) -> Self {
        Self {
            request_timeout: http.request_timeout(),
            allowed_hosts: http.allowed_hosts.iter().map(|h| h.to_ascii_lowercase()).collect(),
            bind_host: bind.ip(),
            stream_slots: Arc::new(tokio::sync::Semaphore::new(http.max_stream_clients)),
            export_max_rows: http.export_max_rows,
            plan_max_vertices: http.plan_max_vertices,
            monitored_range_m: http.monitored_range_m,
            reports: crate::reports::ReportConfig::default(),
        }
    }

    /// Whether a `Host` header value names this server.
    pub fn host_allowed(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        // Strip the port: `[::1]:8080`, `127.0.0.1:8080`, `name:8080`.
        let name = match host.rsplit_once(':') {
            Some((h, p)) if p.chars().all(|c| c.is_ascii_digit()) && (!h.contains(':') || h.ends_with(']')) => h,
            _ => host.as_str(),
        };
        let name = name.trim_start_matches('[').trim_end_matches(']');
        if !self.allowed_hosts.is_empty() {
            return self.allowed_hosts.iter().any(|a| a == name);
        }
        let ip = name.parse::<std::net::IpAddr>().ok();
        name == "localhost" || ip.is_some_and(|ip| ip.is_loopback() || (ip == self.bind_host && !ip.is_unspecified()))
    }
}

/// Method -> path pattern -> what the route needs.
pub(super) type AccessTable = HashMap<Method, HashMap<&'static str, Access>>;

/// Paths whose answers stream for as long as they need (no request timeout).
const UNTIMED: [&str; 2] = ["/api/v1/stream", "/api/v1/tracks.csv"];

fn refuse(state: &AppState, r: Refusal) -> Response {
    state.metrics.auth_refused(r == Refusal::Forbidden);
    match r {
        Refusal::Unauthenticated => {
            let mut resp = Problem::new(StatusCode::UNAUTHORIZED, "a bearer token is needed: Authorization: Bearer st_...").into_response();
            resp.headers_mut().insert(header::WWW_AUTHENTICATE, header::HeaderValue::from_static("Bearer"));
            resp
        }
        Refusal::Forbidden => Problem::new(StatusCode::FORBIDDEN, "this token lacks the scope or site this needs").into_response(),
    }
}

/// The middleware (a route layer: the matched path is known).
pub(super) async fn guard(State((state, table)): State<(AppState, Arc<AccessTable>)>, mut req: Request, next: Next) -> Response {
    let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
    if !state.limits.host_allowed(host) {
        state.metrics.http_refused("host");
        return Problem::new(
            StatusCode::MISDIRECTED_REQUEST,
            format!("Host {host:?} is not one this server answers to (http.allowed_hosts)"),
        )
        .into_response();
    }
    let path = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string()).unwrap_or_default();
    // A route not in the table (none should be) needs the most.
    let access = table.get(req.method()).and_then(|paths| paths.get(path.as_str()).copied()).unwrap_or(Access::Needs(Scope::Admin));
    if let Access::Needs(scope) = access {
        let authorization = req.headers().get(header::AUTHORIZATION).and_then(|h| h.to_str().ok()).map(str::to_string);
        let auth = state.auth.clone();
        let checked = tokio::task::spawn_blocking(move || auth.check(authorization.as_deref(), scope)).await;
        match checked {
            Ok(Ok(principal)) => {
                req.extensions_mut().insert(principal);
            }
            Ok(Err(r)) => return refuse(&state, r),
            Err(e) => return Problem::internal(e).into_response(),
        }
    }
    if req.method() != Method::GET && req.method() != Method::HEAD {
        let json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|h| h.to_str().ok())
            .is_some_and(|c| c.split(';').next().is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json")));
        if !json {
            return Problem::new(StatusCode::UNSUPPORTED_MEDIA_TYPE, "send Content-Type: application/json").into_response();
        }
    }
    if UNTIMED.contains(&path.as_str()) {
        return next.run(req).await;
    }
    match tokio::time::timeout(state.limits.request_timeout, next.run(req)).await {
        Ok(r) => r,
        Err(_) => {
            state.metrics.http_refused("request_timeout");
            Problem::new(StatusCode::SERVICE_UNAVAILABLE, "the request took too long (http.request_timeout_ms)").into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_are_the_loopback_names_and_the_bind_address_unless_listed() {
        let mut l = HttpLimits::new(&crate::config::HttpConfig::default(), "10.0.0.2:8080".parse().unwrap());
        for (h, ok) in [
            ("localhost:8080", true),
            ("127.0.0.1:8080", true),
            ("[::1]:8080", true),
            ("10.0.0.2:8080", true),
            ("10.0.0.2", true),
            ("evil.example:8080", false),
            ("", false),
        ] {
            assert_eq!(l.host_allowed(h), ok, "{h}");
        }
        l.allowed_hosts = vec!["site.example".into()];
        assert!(l.host_allowed("SITE.example:443"));
        assert!(!l.host_allowed("localhost:8080"));
    }
}
