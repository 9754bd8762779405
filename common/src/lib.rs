//! What sitetrack's agent and server share at run time, and nothing else: the one
//! builder of Zenoh session configurations and the one wall clock.

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;

/// A Zenoh setting was refused.
#[derive(Debug, thiserror::Error)]
#[error("zenoh configuration {key}: {message}")]
pub struct ZenohConfigError {
    /// The configuration key, e.g. `connect/endpoints`.
    pub key: &'static str,
    /// What zenoh said.
    pub message: String,
}

/// The settings of a Zenoh session every sitetrack process chooses.
#[derive(Debug, Clone, Copy)]
pub struct SessionSettings<'a> {
    /// `peer`, `client` or `router`.
    pub mode: &'a str,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447`.
    pub connect: &'a [String],
    /// Endpoints to listen on.
    pub listen: &'a [String],
    /// Multicast scouting (sitetrack keeps it off: only the endpoints above are used).
    pub multicast_scouting: bool,
    /// Longest wait between attempts to reach a `connect` endpoint that went away; the
    /// first retry comes 4 times sooner, doubling. `None`: zenoh's default.
    pub reconnect_max: Option<Duration>,
}

/// JSON text of a configuration value (plain strings, string lists and booleans always
/// serialise).
fn json<T: serde::Serialize + ?Sized>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_else(|_| "null".into())
}

/// The zenoh configuration of `s`, with timestamps on (the advanced publisher's cache
/// and subscriber's recovery need them).
pub fn session_config(s: &SessionSettings<'_>) -> Result<zenoh::Config, ZenohConfigError> {
    let mut c = zenoh::Config::default();
    let mut set =
        |key: &'static str, value: String| c.insert_json5(key, &value).map_err(|e| ZenohConfigError { key, message: e.to_string() });
    set("mode", json(s.mode))?;
    set("connect/endpoints", json(s.connect))?;
    set("listen/endpoints", json(s.listen))?;
    set("scouting/multicast/enabled", json(&s.multicast_scouting))?;
    set("timestamping/enabled", "true".into())?;
    if let Some(max) = s.reconnect_max {
        let max_ms = u64::try_from(max.as_millis()).unwrap_or(u64::MAX).clamp(10, 3_600_000);
        let retry = format!("{{ period_init_ms: {}, period_max_ms: {max_ms}, period_increase_factor: 2 }}", (max_ms / 4).max(10));
        set("connect/retry", retry)?;
    }
    Ok(c)
}

/// `d` in nanoseconds, as stamps are counted, saturating at `i64::MAX`.
pub fn nanos(d: Duration) -> i64 {
    i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)
}

/// The endpoints a Zenoh session listens on, with the ports it really bound (a
/// configured `tcp/127.0.0.1:0` comes back with its port).
pub async fn bound_endpoints(session: &zenoh::Session) -> Vec<String> {
    session.info().locators().await.iter().map(ToString::to_string).collect()
}

/// Wall time as sitetrack stamps it: nanoseconds since the UNIX epoch.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Now, ns since the UNIX epoch.
    fn now_ns(&self) -> i64;
}

/// The system's wall clock, the only place sitetrack reads it.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallClock;

impl Clock for WallClock {
    fn now_ns(&self) -> i64 {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
    }
}

/// A clock that moves only when told to: for tests and simulated time. Clones share
/// the same time.
#[derive(Debug, Clone, Default)]
pub struct ManualClock(Arc<AtomicI64>);

impl ManualClock {
    /// A clock reading `now_ns`.
    pub fn new(now_ns: i64) -> Self {
        Self(Arc::new(AtomicI64::new(now_ns)))
    }

    /// Moves the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.0.fetch_add(nanos(d), Ordering::SeqCst);
    }

    /// Sets the clock.
    pub fn set(&self, now_ns: i64) {
        self.0.store(now_ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

/// The line a process prints on stdout for each listener it opened, so that scripts and
/// tests can start it on port 0 and read where it listens (DESIGN.md §4), e.g.
/// `listening http=127.0.0.1:18080` or `listening zenoh=tcp/127.0.0.1:17447`.
pub fn listening_line(kind: &str, address: &str) -> String {
    format!("listening {kind}={address}")
}

/// Parses a [`listening_line`]: `(kind, address)`.
pub fn parse_listening_line(line: &str) -> Option<(&str, &str)> {
    line.trim().strip_prefix("listening ")?.split_once('=')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_become_a_zenoh_config() {
        let connect = vec!["tcp/127.0.0.1:7447".to_string()];
        let s = SessionSettings {
            mode: "peer",
            connect: &connect,
            listen: &[],
            multicast_scouting: false,
            reconnect_max: Some(Duration::from_secs(1)),
        };
        assert!(session_config(&s).is_ok());
        let err = session_config(&SessionSettings { mode: "satellite", ..s }).unwrap_err();
        assert_eq!(err.key, "mode");
    }

    #[test]
    fn a_manual_clock_moves_when_told_and_clones_share_it() {
        let c = ManualClock::new(5);
        let d = c.clone();
        c.advance(Duration::from_nanos(10));
        assert_eq!(d.now_ns(), 15);
        d.set(1);
        assert_eq!(c.now_ns(), 1);
        assert!(WallClock.now_ns() > 1_700_000_000_000_000_000);
    }

    #[test]
    fn listening_lines_round_trip() {
        let line = listening_line("zenoh", "tcp/127.0.0.1:17447");
        assert_eq!(line, "listening zenoh=tcp/127.0.0.1:17447");
        assert_eq!(parse_listening_line(&line), Some(("zenoh", "tcp/127.0.0.1:17447")));
        assert_eq!(parse_listening_line("listening nothing"), None);
    }
}
