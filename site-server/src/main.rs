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
    },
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
        Command::Serve { config } => {
            let config = match config {
                Some(path) => {
                    let text = std::fs::read_to_string(&path).map_err(|e| BadInput(format!("cannot read {}: {e}", path.display())))?;
                    ServerConfig::from_toml(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())))?
                }
                None => ServerConfig::default(),
            };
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
        Command::Demo { robots, listen, zenoh, data_dir } => {
            if listen.parse::<std::net::SocketAddr>().is_err() {
                return Err(BadInput(format!("--listen {listen:?} is not an address such as 127.0.0.1:8080")).into());
            }
            let options =
                DemoOptions { robots: usize::from(robots), http_listen: listen, zenoh_endpoint: zenoh, data_dir, ..DemoOptions::default() };
            runtime.block_on(async {
                let demo = Demo::start(&options).await?;
                for line in demo.server.listening_lines().await {
                    println!("{line}");
                }
                let addr = demo.server.http_addr();
                println!("sitetrack demo: {} simulated robots", options.robots);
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
