//! `replay-server`: serves the acrnav replay buffer over gRPC and iceoryx2 until Ctrl-C or
//! SIGTERM. See the library docs (`acrnav_replay_server`) and `replay-server --help`.

use acrnav_replay_server::Cli;
use anyhow::Context;
use clap::Parser;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let config = cli.to_config().context("configuration")?;
    if cli.print_config {
        print!("{}", config.to_toml());
        return Ok(());
    }
    let shutdown = acrnav_ops::shutdown_signal().context("installing the signal handlers")?;
    let listener = tokio::net::TcpListener::bind(&config.listen)
        .await
        .with_context(|| format!("cannot listen on {}", config.listen))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    println!("replay-server listening on {addr}");
    if let Some(path) = &cli.addr_file {
        acrnav_replay::fsio::write_atomic(path, addr.to_string().as_bytes())
            .with_context(|| format!("writing the address file {}", path.display()))?;
    }
    let ops = acrnav_ops::Ops::bind(&cli.ops)
        .await
        .context("TLS, token and side listeners")?;
    acrnav_replay_server::run_with(config, listener, ops, shutdown)
        .await
        .context("replay server failed")
}
