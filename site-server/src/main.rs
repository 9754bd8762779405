//! `site-server`: command line of sitetrack's site server.
//!
//! Thin: parses arguments, runs `serve` or `demo` from the library, prints errors with
//! their causes and maps them to exit codes (0 ok, 2 bad usage or input, 1 otherwise).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use site_server::ServerConfig;
#[cfg(feature = "demo")]
use site_server::demo::{Demo, DemoOptions};

/// Input that cannot be used: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

#[derive(Debug, Parser)]
#[command(name = "site-server", version, about = "sitetrack site server: robots' worker tracks fused in the site frame, stored and served")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve a site: ingest its robots over Zenoh, store, and serve the API until Ctrl-C.
    Serve {
        /// Server configuration (TOML; see site-server/config/server.toml).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The site's certificates: a CA and the server's, then one per robot and viewer.
    Certs {
        #[command(subcommand)]
        action: CertsAction,
    },
    /// API tokens: create, list, revoke (in the store of the server's configuration).
    Token {
        #[command(subcommand)]
        action: TokenAction,
    },
    /// Copies a site's history from a SQLite store into an empty site of a PostgreSQL one.
    Migrate {
        /// `sqlite:PATH`: a data directory (holding sitetrack.sqlite3) or the file itself.
        #[arg(long)]
        from: String,
        /// `postgres:URL` (`postgres://user@127.0.0.1:5432/db`; loopback or a socket directory).
        #[arg(long)]
        to: String,
        /// The site the history belongs to (the old server's `site_id`).
        #[arg(long)]
        site: String,
        /// A file holding the PostgreSQL password (else the URL's).
        #[arg(long)]
        password_file: Option<PathBuf>,
    },
    /// The server plus simulated robots whose views overlap, on loopback, until Ctrl-C.
    #[cfg(feature = "demo")]
    Demo {
        /// Simulated robots (1..=32).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=32))]
        robots: u16,
        /// HTTP listen address.
        #[arg(long, default_value = "127.0.0.1:8080")]
        listen: String,
        /// Zenoh endpoint the server listens on and the robots connect to (mutual TLS).
        #[arg(long, default_value = "tls/127.0.0.1:7447")]
        zenoh: String,
        /// SQLite data directory.
        #[arg(long, default_value = "sitetrack-data/demo")]
        data_dir: PathBuf,
        /// What the robots see: a named scene (corridor, machine, crossing, ...: the files
        /// of sim/scenes/) or a scene file of the corridor's structure.
        #[arg(long, default_value = "corridor")]
        scene: String,
        /// The robots render their fisheye cameras and take their boxes from it, and send
        /// panorama thumbnails, shown in the dashboard's robot panel.
        #[arg(long)]
        rendered_camera: bool,
    },
    /// The site's fusion against ground truth: N simulated robots offline through the
    /// server's ingest and fusion, scored in the site frame beside each robot alone.
    #[cfg(feature = "demo")]
    Eval(EvalArgs),
}

/// `site-server eval`'s arguments.
#[cfg(feature = "demo")]
#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// Robots: one count or several (`1,2,4,8,16,32`), each 1..=32.
    #[arg(long, default_value = "2")]
    robots: String,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 60.0)]
    duration_secs: f64,
    /// Scene seeds: one, a list (`1,4,9`) or a range (`1-3`); mean, spread, min and
    /// max are reported over them.
    #[arg(long, default_value = "1")]
    seeds: String,
    /// What the robots see (a named scene or a scene file of the corridor's structure).
    #[arg(long, default_value = "corridor")]
    scene: String,
    /// Robot 1's map-to-site transform off by `METRES,DEGREES` (the others by at most
    /// 0.05 m and 0.5 degrees).
    #[arg(long)]
    bad_robot: Option<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Directory for MOTChallenge files (site tracks and ground truth) and metrics.json,
    /// one folder per robot count and seed.
    #[arg(long)]
    out: Option<PathBuf>,
    /// A server configuration (TOML) whose `[fusion]` and `[calibration]` the site uses
    /// (default: the built-in ones).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The robots' pipeline configuration (TOML, as robot-agent's `--config` of `eval`;
    /// default: robot-agent's defaults).
    #[arg(long)]
    pipeline_config: Option<PathBuf>,
}

/// `1,4,9`, `1-3` or a mix (as `robot-agent eval --seeds`), for `--{what}`.
#[cfg(feature = "demo")]
fn parse_list(text: &str, what: &str) -> Result<Vec<u64>, BadInput> {
    sitetrack_sim::parse_seeds(text).map_err(|e| BadInput(format!("--{what} {text:?}: {e}")))
}

#[cfg(feature = "demo")]
fn site_eval(args: &EvalArgs) -> anyhow::Result<()> {
    use site_server::site_eval::{self, SiteEvalOptions};
    let EvalArgs { robots, duration_secs, seeds, scene, bad_robot, json, out, config, pipeline_config } = args;
    let (duration_secs, json, out) = (*duration_secs, *json, out.as_deref());
    let base = match config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("--config {}: {e}", path.display())))?;
            let c = ServerConfig::from_toml(&text).map_err(|e| BadInput(format!("--config {}: {e}", path.display())))?;
            c.calibration.validate().map_err(|e| BadInput(format!("--config {}: {e}", path.display())))?;
            SiteEvalOptions { fusion: c.fusion, calibration: c.calibration, ..SiteEvalOptions::default() }
        }
        None => SiteEvalOptions::default(),
    };
    let pipeline = match pipeline_config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("--pipeline-config {}: {e}", path.display())))?;
            Some(robot_agent::pipeline_from_toml(&text).map_err(|e| BadInput(format!("--pipeline-config {}: {e}", path.display())))?)
        }
        None => None,
    };
    let base = SiteEvalOptions { pipeline, ..base };
    let counts = parse_list(robots, "robots")?;
    if let Some(n) = counts.iter().find(|n| !(1..=32).contains(*n)) {
        return Err(BadInput(format!("--robots {n}: each count must be 1..=32")).into());
    }
    let seeds = parse_list(seeds, "seeds")?;
    if !(duration_secs.is_finite() && duration_secs > 0.0 && duration_secs <= 86_400.0) {
        return Err(BadInput(format!("--duration-secs {duration_secs}: must be in (0, 86400]")).into());
    }
    let scene = sitetrack_sim::SceneSpec::load(scene).map_err(BadInput)?;
    let bad_robot = match bad_robot.as_deref() {
        None => None,
        Some(text) => {
            let bad = || BadInput(format!("--bad-robot {text:?}: METRES,DEGREES such as 0.3,3"));
            let (m, d) = text.split_once(',').ok_or_else(bad)?;
            let (m, d) = (m.trim().parse::<f64>().map_err(|_| bad())?, d.trim().parse::<f64>().map_err(|_| bad())?);
            if !(m.is_finite() && d.is_finite() && m.abs() <= 5.0 && d.abs() <= 45.0) {
                return Err(bad().into());
            }
            Some((m, d))
        }
    };
    let mut all = serde_json::Map::new();
    for &n in &counts {
        let mut reports = Vec::new();
        for &seed in &seeds {
            let options = SiteEvalOptions { robots: n as usize, duration_secs, seed, scene: scene.clone(), bad_robot, ..base.clone() };
            let run = site_eval::run(&options)?;
            if let Some(dir) = out {
                let dir = dir.join(format!("robots-{n}")).join(format!("seed-{seed}"));
                std::fs::create_dir_all(dir.join("mot"))?;
                let mut gt = std::io::BufWriter::new(std::fs::File::create(dir.join("mot/gt.txt"))?);
                sitetrack_sim::write_mot_ground_truth(&mut gt, &run.site_truth)?;
                let mut site = std::io::BufWriter::new(std::fs::File::create(dir.join("mot/site.txt"))?);
                sitetrack_sim::write_mot_tracks(&mut site, &run.site_truth, &run.site)?;
                for (k, robot) in run.robots_on_site.iter().enumerate() {
                    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(format!("mot/robot-{}.txt", k + 1)))?);
                    sitetrack_sim::write_mot_tracks(&mut f, &run.site_truth, robot)?;
                }
                std::fs::write(dir.join("metrics.json"), serde_json::to_string_pretty(&run.report)?)?;
            }
            reports.push(run.report);
        }
        let summary = site_eval::summarise(&reports);
        if !json {
            println!("sitetrack site eval: {n} robots, {duration_secs} s, seeds {seeds:?}; mean ± sd (min..max)");
            for (name, [mean, sd, min, max]) in &summary {
                println!("  {name:<30} {mean:>8.3} ± {sd:.3} ({min:.3}..{max:.3})");
            }
        }
        let summary_json: serde_json::Map<String, serde_json::Value> = summary
            .iter()
            .map(|(k, [mean, sd, min, max])| (k.clone(), serde_json::json!({ "mean": mean, "sd": sd, "min": min, "max": max })))
            .collect();
        all.insert(
            n.to_string(),
            serde_json::json!({ "seeds": seeds, "duration_secs": duration_secs, "summary": summary_json, "runs": reports }),
        );
    }
    if json {
        println!("{}", serde_json::Value::Object(all));
    }
    Ok(())
}

#[derive(Debug, Subcommand)]
enum CertsAction {
    /// Makes the site CA and the server's certificate in an empty directory.
    Init {
        /// A name or address robots dial to reach the server (repeat for several).
        #[arg(long = "san", required = true)]
        sans: Vec<String>,
        /// The PKI directory.
        #[arg(long)]
        dir: PathBuf,
        /// Days the server certificate is valid (the CA: ten times as long).
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
    /// Issues (or re-issues, to rotate) a robot's certificate, common name = its id.
    Robot {
        /// The robot id, as in the server's [robots].
        name: String,
        /// The PKI directory.
        #[arg(long)]
        dir: PathBuf,
        /// Days the certificate is valid.
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
    /// Issues (or re-issues) a viewer's certificate: it may subscribe, never publish.
    Viewer {
        /// The viewer's name, as in the server's zenoh.viewers.
        name: String,
        /// The PKI directory.
        #[arg(long)]
        dir: PathBuf,
        /// Days the certificate is valid.
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
}

#[derive(Debug, Subcommand)]
enum TokenAction {
    /// Makes a token and prints it (once; only its hash is stored).
    Create {
        /// Who holds it; stored actions record this name.
        #[arg(long)]
        user: String,
        /// read, export, operate or admin (repeat for several).
        #[arg(long = "scope", required = true)]
        scopes: Vec<String>,
        /// Sites it may see (repeat; `*` for all); default: the configuration's site.
        #[arg(long = "site")]
        sites: Vec<String>,
        /// Server configuration (its data_dir holds the store).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Lists tokens (id, user, sites, scopes, revoked).
    List {
        /// Server configuration.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Revokes a token by id; a running server refuses it within http.tokens_reload_ms.
    Revoke {
        /// The token's id (the 16 hex digits after `st_`).
        id: String,
        /// Server configuration.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<ServerConfig> {
    Ok(match path {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
            ServerConfig::from_toml(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())))?
        }
        None => ServerConfig::default(),
    })
}

fn migrate(from: &str, to: &str, site: &str, password_file: Option<PathBuf>) -> anyhow::Result<()> {
    let path = from.strip_prefix("sqlite:").ok_or_else(|| BadInput(format!("--from {from:?}: give sqlite:PATH")))?;
    let url = to.strip_prefix("postgres:").ok_or_else(|| BadInput(format!("--to {to:?}: give postgres:URL")))?;
    if sitetrack_proto::Id::parse(site).is_none() {
        return Err(BadInput(format!("--site {site:?} must match [a-z0-9_-]{{1,64}}")).into());
    }
    let mut dir = PathBuf::from(path);
    if dir.is_file() {
        dir = dir.parent().map(PathBuf::from).unwrap_or_default();
    }
    if !dir.join("sitetrack.sqlite3").is_file() {
        return Err(BadInput(format!("--from {from:?}: no sitetrack.sqlite3 there")).into());
    }
    let source = site_server::SqliteStore::open(&dir)?;
    let store = site_server::StoreConfig {
        backend: site_server::StoreBackend::Postgres,
        postgres_url: url.to_string(),
        postgres_password_file: password_file,
        ..site_server::StoreConfig::default()
    };
    // The same checks as a server's (a loopback host, a pool).
    site_server::ServerConfig { site_id: site.to_string(), store: store.clone(), ..site_server::ServerConfig::default() }.validate()?;
    let target = store.open(&dir, site)?;
    let started = std::time::Instant::now();
    let m = site_server::migrate::migrate(&source, target.as_ref(), 20_000)?;
    println!(
        "migrated site {site}: {} records ({} rows) and {} tokens, zones, mutes, actions and plan items in {:.1} s",
        m.records,
        m.rows,
        m.other,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn token(action: TokenAction) -> anyhow::Result<()> {
    use site_server::auth::{Scope, create_token};
    let (TokenAction::Create { config, .. } | TokenAction::List { config } | TokenAction::Revoke { config, .. }) = &action;
    let config = load_config(config.as_deref())?;
    let store = config.store.open(&config.data_dir, &config.site_id)?;
    let store = store.as_ref();
    match action {
        TokenAction::Create { user, scopes, sites, .. } => {
            let scopes = scopes
                .iter()
                .map(|s| Scope::parse(s).ok_or_else(|| BadInput(format!("--scope {s:?}: one of read, export, operate, admin"))))
                .collect::<Result<Vec<_>, _>>()?;
            let sites = if sites.is_empty() { vec![config.site_id.clone()] } else { sites };
            let now = sitetrack_common::Clock::now_ns(&sitetrack_common::WallClock);
            let (token, record) = create_token(store, &user, &sites, &scopes, now).map_err(|e| match e {
                site_server::auth::TokenError::Invalid(m) => anyhow::Error::from(BadInput(m)),
                other => other.into(),
            })?;
            eprintln!("token {} for {} (sites {}): shown once, keep it", record.id, record.user, record.sites.join(","));
            println!("{token}");
        }
        TokenAction::List { .. } => {
            for t in store.tokens()? {
                let scopes: Vec<&str> = t.scopes.iter().map(|s| s.as_str()).collect();
                let state = if t.revoked { "revoked" } else { "active" };
                println!("{}\t{}\t{}\t{}\t{state}", t.id, t.user, t.sites.join(","), scopes.join(","));
            }
        }
        TokenAction::Revoke { id, .. } => {
            if !store.revoke_token(&id)? {
                return Err(BadInput(format!("no token {id:?}")).into());
            }
            println!("revoked {id}");
        }
    }
    Ok(())
}

fn certs(action: CertsAction) -> anyhow::Result<()> {
    use site_server::certs::{Holder, Pki, not_after};
    let name_id = |name: &str| sitetrack_proto::Id::parse(name).ok_or_else(|| BadInput(format!("{name:?} must match [a-z0-9_-]{{1,64}}")));
    let (pki, files) = match action {
        CertsAction::Init { sans, dir, days } => {
            let pki = Pki::new(dir);
            pki.init(&sans, days.saturating_mul(10), days).map_err(|e| BadInput(e.to_string()))?;
            let files = pki.server_files();
            (pki, files)
        }
        CertsAction::Robot { name, dir, days } => {
            let pki = Pki::new(dir);
            let files = pki.issue(Holder::Robot, &name_id(&name)?, days).map_err(|e| BadInput(e.to_string()))?;
            (pki, files)
        }
        CertsAction::Viewer { name, dir, days } => {
            let pki = Pki::new(dir);
            let files = pki.issue(Holder::Viewer, &name_id(&name)?, days).map_err(|e| BadInput(e.to_string()))?;
            (pki, files)
        }
    };
    let expires = not_after(&files.certificate).map(|s| site_server::api::rfc3339(s.saturating_mul(1_000_000_000)))?;
    // A [zenoh.tls] section for the configuration of whoever holds the certificate.
    println!("[zenoh.tls]");
    println!("root_ca_certificate = {:?}", pki.ca_certificate().display().to_string());
    println!("certificate = {:?}", files.certificate.display().to_string());
    println!("private_key = {:?}", files.private_key.display().to_string());
    println!("# expires {expires}");
    Ok(())
}

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2));
        }
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn,zenoh_ext=warn"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() { ExitCode::from(2) } else { ExitCode::from(1) }
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    match args.command {
        Command::Certs { action } => certs(action),
        Command::Token { action } => token(action),
        Command::Migrate { from, to, site, password_file } => migrate(&from, &to, &site, password_file),
        Command::Serve { config } => {
            let config = load_config(config.as_deref())?;
            runtime.block_on(async {
                let server = site_server::Server::start(config).await?;
                for line in server.listening_lines().await {
                    println!("{line}");
                }
                println!("site-server: http://{}/api/v1/health", server.http_addr());
                let _ = tokio::signal::ctrl_c().await;
                server.shutdown().await
            })
        }
        #[cfg(feature = "demo")]
        Command::Eval(args) => site_eval(&args),
        #[cfg(feature = "demo")]
        Command::Demo { robots, listen, zenoh, data_dir, scene, rendered_camera } => {
            if listen.parse::<std::net::SocketAddr>().is_err() {
                return Err(BadInput(format!("--listen {listen:?} is not an address such as 127.0.0.1:8080")).into());
            }
            let scene = sitetrack_sim::SceneSpec::load(&scene).map_err(BadInput)?;
            let options = DemoOptions {
                robots: usize::from(robots),
                http_listen: listen,
                zenoh_endpoint: zenoh,
                data_dir,
                scene,
                rendered_camera,
                ..DemoOptions::default()
            };
            runtime.block_on(async {
                let demo = Demo::start(&options).await?;
                for line in demo.server.listening_lines().await {
                    println!("{line}");
                }
                let addr = demo.server.http_addr();
                println!("sitetrack demo: {} simulated robots, mutual TLS and tokens as in production", options.robots);
                println!("  admin token      {} (paste it into the dashboard)", demo.admin_token_path.display());
                println!(
                    "  viewer TLS files {}, {}, CA {}",
                    demo.viewer.certificate.display(),
                    demo.viewer.private_key.display(),
                    demo.viewer.root_ca_certificate.display()
                );
                println!("  dashboard  http://{addr}/");
                println!("  live API   http://{addr}/api/v1/tracks/live");
                println!("  robots     http://{addr}/api/v1/robots");
                println!("  metrics    http://{addr}/metrics");
                println!("Ctrl-C stops.");
                let _ = tokio::signal::ctrl_c().await;
                demo.shutdown().await
            })
        }
    }
}
