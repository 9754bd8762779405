//! Concurrent full CSV exports stream: the server's memory stays bounded by pages, not by
//! the range. A real `site-server serve` child process over a store of N rows, 20
//! clients each exporting all of it at once, the child's peak RSS read from /proc.
//!
//! N is `SITETRACK_EXPORT_ROWS` (default 100 000 so the workspace tests stay short;
//! the figure is with 1 000 000:
//! `SITETRACK_EXPORT_ROWS=1000000 cargo test --release -p site-server --test export_memory -- --nocapture`).

// Setup failures in tests panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{BufRead as _, BufReader, Read as _, Write as _};

use common::serve_child;

use site_server::auth::{Scope, create_token};
use site_server::{Record, SiteTrack, SqliteStore, Store};
use sitetrack_proto::{Id, Label, MotionState};

const CLIENTS: usize = 20;
const RSS_LIMIT_KB: u64 = 300 * 1024;

fn proc_status_kb(pid: u32, field: &str) -> u64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    text.lines().find_map(|l| l.strip_prefix(field)).and_then(|v| v.split_whitespace().next()).and_then(|v| v.parse().ok()).unwrap()
}

/// Reads a chunked HTTP/1.1 response to its end; returns (status, body lines).
fn export_lines(addr: &str, token: &str) -> (u16, u64) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    let path = "/api/v1/tracks.csv?from=1970-01-01T00:00:00Z&to=2100-01-01T00:00:00Z";
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n").unwrap();
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    let status: u16 = line.split(' ').nth(1).unwrap().parse().unwrap();
    loop {
        line.clear();
        r.read_line(&mut line).unwrap();
        if line == "\r\n" {
            break;
        }
    }
    let mut lines = 0u64;
    let mut chunk = Vec::new();
    loop {
        line.clear();
        r.read_line(&mut line).unwrap();
        let size = usize::from_str_radix(line.trim(), 16).unwrap();
        if size == 0 {
            return (status, lines);
        }
        chunk.resize(size + 2, 0);
        r.read_exact(&mut chunk).unwrap();
        lines += chunk[..size].iter().filter(|&&b| b == b'\n').count() as u64;
    }
}

#[test]
fn twenty_full_exports_at_once_keep_the_server_small() {
    let rows: u64 = std::env::var("SITETRACK_EXPORT_ROWS").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let token = {
        let store = SqliteStore::open(&data).unwrap();
        let robots = vec![Id::parse("robot-1").unwrap(), Id::parse("robot-2").unwrap()];
        let t0 = 1_800_000_000_000_000_000i64;
        let mut k = 0u64;
        while k < rows {
            let batch: Vec<SiteTrack> = (k..(k + 20_000).min(rows))
                .map(|i| SiteTrack {
                    id: i % 50 + 1,
                    stamp_ns: t0 + i as i64 * 10_000_000,
                    first_seen_ns: t0,
                    position: nalgebra::Vector2::new(i as f64 % 10.0, 3.0),
                    velocity: nalgebra::Vector2::new(0.5, 0.0),
                    covariance: nalgebra::Matrix2::identity() * 0.01,
                    label: Label::Person,
                    confidence: 0.9,
                    state: MotionState::Moving,
                    half_width: 0.25,
                    robots: robots.clone(),
                })
                .collect();
            k += batch.len() as u64;
            store.append(&[Record::SiteTracks(batch)]).unwrap();
        }
        create_token(&store, "exporter", &["demo".into()], &[Scope::Export], 0).unwrap().0
    };
    let config = dir.path().join("server.toml");
    let toml = format!(
        "http_listen = \"127.0.0.1:0\"\ndata_dir = {:?}\nretention_hours = 0.0\n[zenoh]\nlisten = [\"tcp/127.0.0.1:0\"]\n",
        data.display().to_string()
    );
    std::fs::write(&config, toml).unwrap();
    let (mut child, addr, _) = serve_child(&config);
    let addr = addr.to_string();
    let pid = child.id();
    let idle_kb = proc_status_kb(pid, "VmRSS:");

    let handles: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let (addr, token) = (addr.clone(), token.clone());
            std::thread::spawn(move || export_lines(&addr, &token))
        })
        .collect();
    let results: Vec<(u16, u64)> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    let peak_kb = proc_status_kb(pid, "VmHWM:");
    let _ = child.kill();
    let _ = child.wait();
    eprintln!("{rows} rows x {CLIENTS} concurrent exports: server RSS idle {} MB, peak {} MB", idle_kb / 1024, peak_kb / 1024);
    for (status, lines) in results {
        assert_eq!((status, lines), (200, rows + 1), "every export is whole: the header and every row");
    }
    assert!(peak_kb < RSS_LIMIT_KB, "peak RSS {peak_kb} kB");
}
