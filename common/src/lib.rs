//! What sitetrack's agent and server share at run time, and nothing else: the one
//! builder of Zenoh session configurations (with its TLS settings and the rule that
//! plain TCP stays on loopback) and the one wall clock.

use std::path::{Path, PathBuf};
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
    /// Mutual TLS material for `tls/` endpoints; `None`: no TLS settings.
    pub tls: Option<&'a TlsFiles>,
}

/// The PEM files of a session's mutual TLS: the site CA every side trusts, and this
/// process's own certificate and key (used both when it listens and when it connects).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The site CA's certificate (`ca.pem` of `site-server certs init`).
    pub root_ca_certificate: PathBuf,
    /// This process's certificate; its common name is its identity (robot id, viewer name).
    pub certificate: PathBuf,
    /// Its private key (PKCS#8 PEM, mode 0600).
    pub private_key: PathBuf,
}

impl TlsFiles {
    /// The three files under `dir` named `ca.pem`, `{name}.pem` and `{name}.key`.
    pub fn in_dir(dir: &Path, ca: &Path, name: &str) -> Self {
        Self {
            root_ca_certificate: ca.to_path_buf(),
            certificate: dir.join(format!("{name}.pem")),
            private_key: dir.join(format!("{name}.key")),
        }
    }

    /// The first file that cannot be read, with why.
    pub fn check_readable(&self) -> Result<(), String> {
        for (what, path) in
            [("root_ca_certificate", &self.root_ca_certificate), ("certificate", &self.certificate), ("private_key", &self.private_key)]
        {
            std::fs::File::open(path).map_err(|e| format!("tls.{what} {}: {e}", path.display()))?;
        }
        Ok(())
    }
}

/// Whether an endpoint's host is this machine (`127.0.0.0/8`, `::1`, `localhost`).
/// Endpoints look like `tcp/127.0.0.1:7447` or `tls/[::1]:7447#iface=lo`.
pub fn endpoint_is_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let address = address.split(['#', '?']).next().unwrap_or(address);
    let host = match address.rsplit_once(':') {
        Some((h, port)) if port.chars().all(|c| c.is_ascii_digit()) => h,
        _ => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost") || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Refuses a plain-TCP endpoint off loopback: anyone on the network could then read and
/// publish tracks without a certificate. `setting` names the configuration key.
pub fn refuse_plain_tcp_off_loopback(setting: &str, endpoints: &[String]) -> Result<(), String> {
    match endpoints.iter().find(|e| e.starts_with("tcp/") && !endpoint_is_loopback(e)) {
        Some(e) => Err(format!(
            "{setting}: {e:?} is plain TCP off loopback; use a tls/ endpoint with certificates (site-server certs), \
             or bind plain TCP to 127.0.0.1"
        )),
        None => Ok(()),
    }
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
    if let Some(t) = s.tls {
        let path = |p: &Path| json(&p.display().to_string());
        set("transport/link/tls/root_ca_certificate", path(&t.root_ca_certificate))?;
        set("transport/link/tls/listen_certificate", path(&t.certificate))?;
        set("transport/link/tls/listen_private_key", path(&t.private_key))?;
        set("transport/link/tls/connect_certificate", path(&t.certificate))?;
        set("transport/link/tls/connect_private_key", path(&t.private_key))?;
        set("transport/link/tls/enable_mtls", "true".into())?;
        set("transport/link/tls/verify_name_on_connect", "true".into())?;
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

/// Another clock moved by a fixed offset: a robot whose clock is wrong (for tests and
/// drills of the server's clock estimation).
#[derive(Debug, Clone, Copy, Default)]
pub struct OffsetClock<C> {
    inner: C,
    offset_ns: i64,
}

impl<C> OffsetClock<C> {
    /// `inner` read `offset_ns` later (negative: earlier).
    pub fn new(inner: C, offset_ns: i64) -> Self {
        Self { inner, offset_ns }
    }
}

impl<C: Clock> Clock for OffsetClock<C> {
    fn now_ns(&self) -> i64 {
        self.inner.now_ns().saturating_add(self.offset_ns)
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
            tls: None,
        };
        assert!(session_config(&s).is_ok());
        let err = session_config(&SessionSettings { mode: "satellite", ..s }).unwrap_err();
        assert_eq!(err.key, "mode");
    }

    #[test]
    fn plain_tcp_is_refused_off_loopback_only() {
        for (e, lo) in [
            ("tcp/127.0.0.1:7447", true),
            ("tcp/127.8.9.1:0", true),
            ("tcp/localhost:7447", true),
            ("tcp/[::1]:7447", true),
            ("tcp/[::1]:7447#iface=lo", true),
            ("tcp/0.0.0.0:7447", false),
            ("tcp/10.0.0.5:7447", false),
            ("tcp/[::]:7447", false),
            ("tcp/site-server.local:7447", false),
        ] {
            assert_eq!(endpoint_is_loopback(e), lo, "{e}");
        }
        let ok = ["tcp/127.0.0.1:7447".to_string(), "tls/0.0.0.0:7447".to_string()];
        assert!(refuse_plain_tcp_off_loopback("listen", &ok).is_ok());
        let err = refuse_plain_tcp_off_loopback("zenoh.listen", &["tcp/0.0.0.0:7447".to_string()]).unwrap_err();
        assert!(err.contains("zenoh.listen") && err.contains("0.0.0.0"), "{err}");
    }

    #[test]
    fn tls_files_set_mutual_tls() {
        let t = TlsFiles::in_dir(Path::new("/pki/robots"), Path::new("/pki/ca.pem"), "robot-1");
        assert_eq!(t.certificate, Path::new("/pki/robots/robot-1.pem"));
        let s = SessionSettings { mode: "peer", connect: &[], listen: &[], multicast_scouting: false, reconnect_max: None, tls: Some(&t) };
        let c = session_config(&s).unwrap();
        let v = |k: &str| c.get_json(k).unwrap();
        assert_eq!(v("transport/link/tls/enable_mtls"), "true");
        assert_eq!(v("transport/link/tls/connect_private_key"), "\"/pki/robots/robot-1.key\"");
        assert!(t.check_readable().unwrap_err().contains("root_ca_certificate"));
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
