//! What `/api/v1/health/live` and `/api/v1/health/ready` report: flags and gauges the
//! server's tasks keep up to date, turned into reasons a probe (or a person) can read.
//!
//! Live: the ingest task and the store writer are running (if either is gone the process
//! cannot recover by itself). Ready: live, and the store's last batch committed, the
//! queues are not nearly full, the Zenoh session is open and the data directory's disk
//! has room.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

/// Shared health state.
#[derive(Debug)]
pub struct Health {
    ingest_gone: AtomicBool,
    writer_gone: AtomicBool,
    store_failing: AtomicBool,
    ingest_queue_permille: AtomicU64,
    store_queue_permille: AtomicU64,
    free_bytes: AtomicU64,
    zenoh: OnceLock<zenoh::Session>,
    min_free_bytes: u64,
    queue_limit_permille: u64,
}

impl Default for Health {
    fn default() -> Self {
        Self::new(0, 1.0)
    }
}

/// Sets its flag when dropped: a task holds one, so that its end (or panic) shows.
#[derive(Debug)]
pub struct GoneOnDrop {
    health: Arc<Health>,
    writer: bool,
}

impl Drop for GoneOnDrop {
    fn drop(&mut self) {
        let flag = if self.writer { &self.health.writer_gone } else { &self.health.ingest_gone };
        flag.store(true, Ordering::SeqCst);
    }
}

impl Health {
    /// Not ready below `min_free_bytes` free on the data disk or with a queue fuller than
    /// `queue_limit` (a fraction).
    pub fn new(min_free_bytes: u64, queue_limit: f64) -> Self {
        Self {
            ingest_gone: AtomicBool::new(false),
            writer_gone: AtomicBool::new(false),
            store_failing: AtomicBool::new(false),
            ingest_queue_permille: AtomicU64::new(0),
            store_queue_permille: AtomicU64::new(0),
            free_bytes: AtomicU64::new(u64::MAX),
            zenoh: OnceLock::new(),
            min_free_bytes,
            queue_limit_permille: (queue_limit.clamp(0.0, 1.0) * 1000.0) as u64,
        }
    }

    /// A guard for the ingest task (`writer` false) or the store writer.
    pub fn guard(self: &Arc<Self>, writer: bool) -> GoneOnDrop {
        GoneOnDrop { health: self.clone(), writer }
    }

    /// The Zenoh session to watch.
    pub fn watch_session(&self, session: zenoh::Session) {
        let _ = self.zenoh.set(session);
    }

    /// The store's last batch committed (`ok`) or failed.
    pub fn store_result(&self, ok: bool) {
        self.store_failing.store(!ok, Ordering::Relaxed);
    }

    /// How full the ingest and writer queues are, as fractions.
    pub fn queues(&self, ingest: f64, store: f64) {
        let permille = |f: f64| (f.clamp(0.0, 1.0) * 1000.0).round() as u64;
        self.ingest_queue_permille.store(permille(ingest), Ordering::Relaxed);
        self.store_queue_permille.store(permille(store), Ordering::Relaxed);
    }

    /// Free bytes on the data directory's disk.
    pub fn free_disk(&self, bytes: u64) {
        self.free_bytes.store(bytes, Ordering::Relaxed);
    }

    /// Why the process is not live (empty: live).
    pub fn not_live(&self) -> Vec<String> {
        let mut r = Vec::new();
        if self.ingest_gone.load(Ordering::SeqCst) {
            r.push("the ingest task is gone".to_string());
        }
        if self.writer_gone.load(Ordering::SeqCst) {
            r.push("the store writer is gone".to_string());
        }
        r
    }

    /// Why the server is not ready (empty: ready).
    pub fn not_ready(&self) -> Vec<String> {
        let mut r = self.not_live();
        if self.store_failing.load(Ordering::Relaxed) {
            r.push("the store's last batch failed".into());
        }
        for (name, q) in [("ingest", &self.ingest_queue_permille), ("store", &self.store_queue_permille)] {
            let q = q.load(Ordering::Relaxed);
            if q >= self.queue_limit_permille {
                r.push(format!("the {name} queue is {}% full", q / 10));
            }
        }
        if self.zenoh.get().is_some_and(zenoh::Session::is_closed) {
            r.push("the Zenoh session is closed".into());
        }
        let free = self.free_bytes.load(Ordering::Relaxed);
        if free < self.min_free_bytes {
            r.push(format!("{} MB free on the data disk (store.min_free_mb)", free / 1_000_000));
        }
        r
    }
}

/// Free bytes on the file system holding `path`, if it can be read.
pub fn free_bytes(path: &std::path::Path) -> Option<u64> {
    let s = rustix::fs::statvfs(path).ok()?;
    Some(s.f_bavail.saturating_mul(s.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_follow_the_flags() {
        let h = Arc::new(Health::new(1_000_000, 0.9));
        assert!(h.not_ready().is_empty());
        h.store_result(false);
        h.queues(0.95, 0.1);
        h.free_disk(10);
        let r = h.not_ready();
        assert_eq!(r.len(), 3, "{r:?}");
        assert!(h.not_live().is_empty());
        drop(h.guard(false));
        assert_eq!(h.not_live(), ["the ingest task is gone"]);
        h.store_result(true);
        h.queues(0.0, 0.0);
        h.free_disk(u64::MAX);
        assert_eq!(h.not_ready(), ["the ingest task is gone"]);
        assert!(free_bytes(std::path::Path::new("/")).is_some_and(|b| b > 0));
    }
}
