//! Prometheus counters and gauges, rendered in the text exposition format (0.0.4).
//!
//! A handful of atomics and one latency histogram; small enough that a metrics crate
//! would add more than it saves.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a frame was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Rejection {
    /// Not a valid protobuf `TrackFrame` (or invalid content).
    Malformed,
    /// The payload names another site than this server's.
    WrongSite,
    /// The key's site/robot differ from the payload's.
    KeyMismatch,
    /// A robot with no map->site transform.
    UnknownRobot,
    /// The ingest queue was full.
    QueueFull,
    /// Stamped before the epoch or too far ahead of the server's clock.
    BadStamp,
    /// A seq or run id that cannot be (out of range, or a jump no robot makes).
    Implausible,
    /// A value past the physical bounds (`[ingest.bounds]`).
    OutOfBounds,
    /// A newer run of a robot while its older run's liveliness token is still up (a
    /// duplicate publisher, a replay next to the live robot): the older run keeps it.
    RunConflict,
}

impl Rejection {
    /// Every reason, in order.
    pub const ALL: [Rejection; 9] = [
        Self::Malformed,
        Self::WrongSite,
        Self::KeyMismatch,
        Self::UnknownRobot,
        Self::QueueFull,
        Self::BadStamp,
        Self::Implausible,
        Self::OutOfBounds,
        Self::RunConflict,
    ];

    /// The label used in `/metrics`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::WrongSite => "wrong_site",
            Self::KeyMismatch => "key_mismatch",
            Self::UnknownRobot => "unknown_robot",
            Self::QueueFull => "queue_full",
            Self::BadStamp => "bad_stamp",
            Self::Implausible => "implausible",
            Self::OutOfBounds => "out_of_bounds",
            Self::RunConflict => "run_conflict",
        }
    }
}

/// Upper bounds of the store-latency histogram, seconds.
const LATENCY_BUCKETS_S: [f64; 12] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5];

#[derive(Debug, Default)]
struct Histogram {
    buckets: [u64; LATENCY_BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

/// Per-robot counters.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct RobotCounters {
    /// TrackFrames accepted.
    pub frames_in: u64,
    /// Of them, frames that came from a publisher's cache (a hole filled, or late).
    pub frames_recovered: u64,
    /// Of them, frames too old to fuse live (stored, backfilled into history).
    pub frames_late: u64,
    /// Frames received again and skipped.
    pub frames_duplicate: u64,
    /// Frames never received: seq holes not filled within the grace.
    pub seq_gap_frames: u64,
}

/// All of the server's metrics.
#[derive(Debug, Default)]
pub struct Metrics {
    rejected: [AtomicU64; 9],
    status_rejected: AtomicU64,
    safety_rejected: AtomicU64,
    zenoh_missed: AtomicU64,
    robots: Mutex<BTreeMap<String, RobotCounters>>,
    live_tracks: AtomicU64,
    stored_rows: AtomicU64,
    store_errors: AtomicU64,
    store_queue: AtomicU64,
    purged_rows: AtomicU64,
    stream_lagged: AtomicU64,
    store_latency: Mutex<Histogram>,
    certificates: Mutex<BTreeMap<String, i64>>,
    clock_offsets: Mutex<BTreeMap<String, i64>>,
    conflicts: Mutex<BTreeMap<String, bool>>,
    auth_refused: [AtomicU64; 2],
    http_refused: Mutex<BTreeMap<&'static str, u64>>,
}

impl Metrics {
    /// Counts a rejected frame.
    pub fn reject(&self, why: Rejection) {
        let i = Rejection::ALL.iter().position(|r| *r == why).unwrap_or(0);
        self.rejected[i].fetch_add(1, Ordering::Relaxed);
    }

    /// Frames rejected for `why`.
    pub fn rejected(&self, why: Rejection) -> u64 {
        let i = Rejection::ALL.iter().position(|r| *r == why).unwrap_or(0);
        self.rejected[i].load(Ordering::Relaxed)
    }

    /// Samples zenoh-ext's miss detection reports lost (not attributed to a robot).
    pub fn zenoh_missed(&self, n: u64) {
        self.zenoh_missed.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts a rejected status message.
    pub fn reject_status(&self) {
        self.status_rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a rejected safety state (malformed, wrong key, unknown robot, a conflicting
    /// run's, or older than the last).
    pub fn reject_safety(&self) {
        self.safety_rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// Changes one robot's counters.
    pub fn robot(&self, robot: &str, f: impl FnOnce(&mut RobotCounters)) {
        let mut map = self.robots.lock().unwrap_or_else(|p| p.into_inner());
        f(map.entry(robot.to_string()).or_default());
    }

    /// A robot's counters.
    pub fn robot_counters(&self, robot: &str) -> RobotCounters {
        let map = self.robots.lock().unwrap_or_else(|p| p.into_inner());
        map.get(robot).copied().unwrap_or_default()
    }

    /// The live site tracks now.
    pub fn set_live_tracks(&self, n: usize) {
        self.live_tracks.store(n as u64, Ordering::Relaxed);
    }

    /// Batches waiting for the writer now.
    pub fn set_store_queue(&self, n: usize) {
        self.store_queue.store(n as u64, Ordering::Relaxed);
    }

    /// A committed batch of `rows`, with each record's latency from receipt, seconds.
    pub fn stored(&self, rows: u64, latency_s: &[f64]) {
        self.stored_rows.fetch_add(rows, Ordering::Relaxed);
        let mut h = self.store_latency.lock().unwrap_or_else(|p| p.into_inner());
        for &s in latency_s {
            h.count += 1;
            h.sum_s += s;
            if let Some(i) = LATENCY_BUCKETS_S.iter().position(|b| s <= *b) {
                h.buckets[i] += 1;
            }
        }
    }

    /// Rows stored since the start.
    pub fn stored_rows(&self) -> u64 {
        self.stored_rows.load(Ordering::Relaxed)
    }

    /// Counts a failed batch.
    pub fn store_error(&self) {
        self.store_errors.fetch_add(1, Ordering::Relaxed);
    }

    /// Rows removed by retention.
    pub fn purged(&self, rows: u64) {
        self.purged_rows.fetch_add(rows, Ordering::Relaxed);
    }

    /// Counts a live-stream client that fell behind.
    pub fn stream_lagged(&self) {
        self.stream_lagged.fetch_add(1, Ordering::Relaxed);
    }

    /// The text exposition format.
    /// Records whether two runs publish as `robot`.
    pub fn set_conflict(&self, robot: &str, conflict: bool) {
        self.conflicts.lock().unwrap_or_else(|p| p.into_inner()).insert(robot.to_string(), conflict);
    }

    /// Records a robot's estimated clock offset (ns).
    pub fn set_clock_offset(&self, robot: &str, offset_ns: i64) {
        let mut m = self.clock_offsets.lock().unwrap_or_else(|p| p.into_inner());
        match m.get_mut(robot) {
            Some(v) => *v = offset_ns,
            None => {
                m.insert(robot.to_string(), offset_ns);
            }
        }
    }

    /// Records when a TLS certificate the server uses expires (`notAfter`, UNIX seconds).
    pub fn set_certificate_expiry(&self, certificate: &str, not_after_s: i64) {
        self.certificates.lock().unwrap_or_else(|p| p.into_inner()).insert(certificate.to_string(), not_after_s);
    }

    /// Counts a request refused by authentication (`forbidden` false: 401; true: 403).
    pub fn auth_refused(&self, forbidden: bool) {
        self.auth_refused[usize::from(forbidden)].fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a connection or request the HTTP limits refused, by reason.
    pub fn http_refused(&self, reason: &'static str) {
        *self.http_refused.lock().unwrap_or_else(|p| p.into_inner()).entry(reason).or_default() += 1;
    }

    /// The text exposition of every metric.
    pub fn render(&self) -> String {
        let mut out = String::with_capacity(4096);
        let name = "sitetrack_tls_certificate_expiry_timestamp_seconds";
        let _ = writeln!(out, "# HELP {name} When a certificate the server uses expires (notAfter).\n# TYPE {name} gauge");
        for (c, t) in self.certificates.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = writeln!(out, "{name}{{certificate=\"{c}\"}} {t}");
        }
        let name = "sitetrack_robot_clock_offset_seconds";
        let _ =
            writeln!(out, "# HELP {name} How far a robot's stamps lag the server's clock (transport delay included).\n# TYPE {name} gauge");
        for (r, v) in self.clock_offsets.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = writeln!(out, "{name}{{robot=\"{r}\"}} {}", *v as f64 / 1e9);
        }
        let name = "sitetrack_robot_run_conflict";
        let _ = writeln!(out, "# HELP {name} 1 while two runs publish as this robot (the older keeps it).\n# TYPE {name} gauge");
        for (r, c) in self.conflicts.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = writeln!(out, "{name}{{robot=\"{r}\"}} {}", u8::from(*c));
        }
        let name = "sitetrack_http_auth_refused_total";
        let _ = writeln!(
            out,
            "# HELP {name} Requests refused: no or unknown token (401), or a token without the scope (403).\n# TYPE {name} counter"
        );
        for (i, status) in ["401", "403"].iter().enumerate() {
            let _ = writeln!(out, "{name}{{status=\"{status}\"}} {}", self.auth_refused[i].load(Ordering::Relaxed));
        }
        let name = "sitetrack_http_refused_total";
        let _ = writeln!(out, "# HELP {name} Connections or requests refused by the HTTP limits, by reason.\n# TYPE {name} counter");
        for (reason, n) in self.http_refused.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = writeln!(out, "{name}{{reason=\"{reason}\"}} {n}");
        }
        let robots = self.robots.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let per_robot = |out: &mut String, name: &str, help: &str, get: fn(&RobotCounters) -> u64| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter");
            for (robot, c) in &robots {
                let _ = writeln!(out, "{name}{{robot=\"{robot}\"}} {}", get(c));
            }
        };
        per_robot(&mut out, "sitetrack_frames_in_total", "TrackFrames accepted.", |c| c.frames_in);
        per_robot(&mut out, "sitetrack_frames_recovered_total", "Accepted frames that came from a publisher's cache.", |c| {
            c.frames_recovered
        });
        per_robot(&mut out, "sitetrack_frames_late_total", "Accepted frames too old to fuse live (stored only).", |c| c.frames_late);
        per_robot(&mut out, "sitetrack_frames_duplicate_total", "Frames received again and skipped.", |c| c.frames_duplicate);
        per_robot(&mut out, "sitetrack_seq_gap_frames_total", "Frames never received: holes in seq numbers.", |c| c.seq_gap_frames);
        let _ = writeln!(
            out,
            "# HELP sitetrack_frames_rejected_total Frames rejected, by reason.\n# TYPE sitetrack_frames_rejected_total counter"
        );
        for r in Rejection::ALL {
            let _ = writeln!(out, "sitetrack_frames_rejected_total{{reason=\"{}\"}} {}", r.as_str(), self.rejected(r));
        }
        let simple = [
            ("sitetrack_status_rejected_total", "counter", "RobotStatus payloads rejected.", self.status_rejected.load(Ordering::Relaxed)),
            ("sitetrack_safety_rejected_total", "counter", "SafetyState payloads rejected.", self.safety_rejected.load(Ordering::Relaxed)),
            (
                "sitetrack_zenoh_samples_missed_total",
                "counter",
                "Samples zenoh's miss detection reported lost.",
                self.zenoh_missed.load(Ordering::Relaxed),
            ),
            ("sitetrack_live_tracks", "gauge", "Site tracks alive now.", self.live_tracks.load(Ordering::Relaxed)),
            ("sitetrack_stored_rows_total", "counter", "Rows committed to SQLite.", self.stored_rows.load(Ordering::Relaxed)),
            ("sitetrack_store_errors_total", "counter", "Failed SQLite transactions.", self.store_errors.load(Ordering::Relaxed)),
            ("sitetrack_store_queue_batches", "gauge", "Batches waiting for the writer.", self.store_queue.load(Ordering::Relaxed)),
            ("sitetrack_purged_rows_total", "counter", "Rows deleted by retention.", self.purged_rows.load(Ordering::Relaxed)),
            (
                "sitetrack_stream_lagged_total",
                "counter",
                "Live-stream clients that fell behind and resynced.",
                self.stream_lagged.load(Ordering::Relaxed),
            ),
        ];
        for (name, kind, help, v) in simple {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}");
        }
        let h = self.store_latency.lock().unwrap_or_else(|p| p.into_inner());
        let name = "sitetrack_store_latency_seconds";
        let _ = writeln!(out, "# HELP {name} From a frame's arrival to its commit.\n# TYPE {name} histogram");
        let mut cumulative = 0;
        for (b, n) in LATENCY_BUCKETS_S.iter().zip(h.buckets) {
            cumulative += n;
            let _ = writeln!(out, "{name}_bucket{{le=\"{b}\"}} {cumulative}");
        }
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {}\n{name}_sum {}\n{name}_count {}", h.count, h.sum_s, h.count);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rendered_text_has_every_family_and_cumulative_buckets() {
        let m = Metrics::default();
        m.reject(Rejection::WrongSite);
        m.robot("robot-1", |c| c.frames_in += 3);
        m.stored(10, &[0.0007, 0.003, 5.0]);
        let text = m.render();
        assert!(text.contains("sitetrack_frames_rejected_total{reason=\"wrong_site\"} 1"));
        assert!(text.contains("sitetrack_frames_in_total{robot=\"robot-1\"} 3"));
        assert!(text.contains("sitetrack_store_latency_seconds_bucket{le=\"0.001\"} 1"));
        assert!(text.contains("sitetrack_store_latency_seconds_bucket{le=\"0.005\"} 2"));
        assert!(text.contains("sitetrack_store_latency_seconds_bucket{le=\"+Inf\"} 3"));
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let value = line.rsplit(' ').next().unwrap();
            assert!(value.parse::<f64>().is_ok(), "{line}");
        }
    }
}
