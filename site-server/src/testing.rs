//! A throwaway PostgreSQL server for tests and benchmarks: Debian's `postgresql` package,
//! `initdb` into a temporary directory, password (SCRAM) authentication with a password
//! made here, listening on 127.0.0.1 at a free port only.
//!
//! The server is started through a small shell that holds a pipe from this process: when
//! this process ends, however it ends (a test binary's statics are never dropped), the
//! pipe closes and the shell stops the server (fast shutdown) and removes its directory.
//! As root the server runs as the `postgres` user (`runuser`): PostgreSQL refuses root.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running PostgreSQL, stopped when dropped (or when this process ends).
#[derive(Debug)]
pub struct TempPostgres {
    port: u16,
    password: String,
    guard: Option<Child>,
    _dir: tempfile::TempDir,
}

/// Where Debian's PostgreSQL binaries are: `$SITETRACK_PG_BIN`, else the newest
/// `/usr/lib/postgresql/<version>/bin` that has `initdb`.
pub fn postgres_bin_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("SITETRACK_PG_BIN") {
        return Some(PathBuf::from(dir));
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|e| {
            let e = e.ok()?;
            let version = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((version, bin))
        })
        .collect();
    versions.sort();
    versions.pop().map(|(_, bin)| bin)
}

fn is_root() -> bool {
    rustix::process::geteuid().is_root()
}

/// `cmd args…`, as the `postgres` user when this process is root.
fn as_server_user(bin: &Path, args: &[&str]) -> Command {
    if is_root() {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(bin).args(args);
        c
    } else {
        let mut c = Command::new(bin);
        c.args(args);
        c
    }
}

fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

impl TempPostgres {
    /// Initialises and starts a server for tests (no fsync: a test's data need not survive
    /// a power cut); waits (at most 60 s) until it takes connections. Not on an async
    /// runtime's thread (it blocks; [`shared_postgres`] takes care of it).
    pub fn start() -> anyhow::Result<Self> {
        Self::start_with("-c fsync=off -c synchronous_commit=off -c full_page_writes=off")
    }

    /// As durable as SQLite's `synchronous = NORMAL` (benchmarks compare the two): fsync at
    /// checkpoints and on WAL flushes, full-page writes, commits not waiting for the WAL
    /// flush (a power cut may lose the last commits, never corrupt).
    pub fn start_durable() -> anyhow::Result<Self> {
        Self::start_with("-c synchronous_commit=off -c shared_buffers=256MB -c max_wal_size=4GB")
    }

    /// [`Self::start`] with these `postgres` options (`-c name=value ...`).
    pub fn start_with(settings: &str) -> anyhow::Result<Self> {
        let bin = postgres_bin_dir().ok_or_else(|| {
            anyhow::anyhow!(
                "PostgreSQL is not installed: tests of the PostgreSQL store need Debian's `postgresql` package \
                 (apt-get install -y postgresql) or SITETRACK_PG_BIN set to its bin directory"
            )
        })?;
        // Under root the server runs as `postgres`, which must reach the directory: /tmp,
        // not a TMPDIR that may sit under root's home.
        let mut builder = tempfile::Builder::new();
        builder.prefix("sitetrack-pg-");
        let dir = if is_root() { builder.tempdir_in("/tmp")? } else { builder.tempdir()? };
        let data = dir.path().join("data");
        let pwfile = dir.path().join("pw");
        let mut secret = [0u8; 16];
        ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut secret)
            .map_err(|_| anyhow::anyhow!("no system randomness"))?;
        let password = crate::auth::hex(&secret);
        std::fs::write(&pwfile, &password)?;
        if is_root() {
            let status = Command::new("chown").args(["-R", "postgres:postgres"]).arg(dir.path()).status()?;
            anyhow::ensure!(status.success(), "chown of {} to postgres failed", dir.path().display());
        }
        let (data_s, pw_s, sock_s) =
            (data.to_string_lossy().into_owned(), pwfile.to_string_lossy().into_owned(), dir.path().to_string_lossy().into_owned());
        let out = as_server_user(
            &bin.join("initdb"),
            &["-D", &data_s, "-U", "postgres", "--auth=scram-sha-256", "--pwfile", &pw_s, "-E", "UTF8", "--locale=C", "--no-sync"],
        )
        .output()?;
        anyhow::ensure!(out.status.success(), "initdb failed: {}", String::from_utf8_lossy(&out.stderr));
        std::fs::remove_file(&pwfile)?;
        let port = free_port()?;
        // The shell starts the server, then waits on its standard input (our pipe); at its
        // end it stops the server and removes the data.
        let script = format!(
            "\"$0\" -D '{data_s}' -p {port} -k '{sock_s}' -c listen_addresses=127.0.0.1 -c max_connections=300 \
             {settings} > '{sock_s}/log' 2>&1 & pid=$!; \
             read -r _; kill -INT $pid; wait $pid; rm -rf '{sock_s}'"
        );
        let guard = as_server_user(Path::new("sh"), &["-c", &script, &bin.join("postgres").to_string_lossy()])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()?;
        // Dropped on failure: that stops the server.
        let pg = Self { port, password, guard: Some(guard), _dir: dir };
        let started = Instant::now();
        loop {
            match postgres::Client::connect(&pg.url(), postgres::NoTls) {
                Ok(_) => break,
                Err(e) if started.elapsed() > Duration::from_secs(60) => {
                    let log = std::fs::read_to_string(pg._dir.path().join("log")).unwrap_or_default();
                    anyhow::bail!("PostgreSQL did not start: {e}\n{log}");
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
        Ok(pg)
    }

    /// A connection URL with the password, for database `postgres`.
    pub fn url(&self) -> String {
        format!("postgres://postgres:{}@127.0.0.1:{}/postgres", self.password, self.port)
    }

    /// The port it listens on (127.0.0.1).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The superuser's password.
    pub fn password(&self) -> &str {
        &self.password
    }

    /// A new database on this server, and its URL.
    pub fn create_database(&self, name: &str) -> anyhow::Result<String> {
        let url = self.url();
        crate::pg_store::blocking(|| -> anyhow::Result<()> {
            let mut c = postgres::Client::connect(&url, postgres::NoTls)?;
            c.batch_execute(&format!("CREATE DATABASE \"{}\"", name.replace('"', "")))?;
            Ok(())
        })?;
        Ok(format!("postgres://postgres:{}@127.0.0.1:{}/{}", self.password, self.port, name.replace('"', "")))
    }
}

impl Drop for TempPostgres {
    fn drop(&mut self) {
        if let Some(mut guard) = self.guard.take() {
            // A line (or the pipe's end) tells the shell to stop the server.
            if let Some(mut stdin) = guard.stdin.take() {
                let _ = stdin.write_all(b"\n");
            }
            let _ = guard.wait();
        }
    }
}

/// One PostgreSQL for the whole test binary, started on first use (tests give each store a
/// site of its own, so they share it without meeting). It stops when the binary ends.
pub fn shared_postgres() -> &'static TempPostgres {
    static PG: std::sync::OnceLock<TempPostgres> = std::sync::OnceLock::new();
    PG.get_or_init(|| crate::pg_store::blocking(TempPostgres::start).unwrap_or_else(|e| panic!("{e:#}")))
}

/// A site id no other store of this test binary uses.
pub fn unique_site(prefix: &str) -> String {
    static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    format!("{prefix}-{}", N.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
}
