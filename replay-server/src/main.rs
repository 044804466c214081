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
    acrnav_replay_server::run_with(config, listener, ops, shutdown_signal())
        .await
        .context("replay server failed")
}

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(error = %e, "cannot watch SIGTERM; only Ctrl-C stops the server");
            let _ = ctrl_c.await;
            return;
        }
    };
    tokio::select! {
        _ = ctrl_c => tracing::info!("Ctrl-C received"),
        _ = term.recv() => tracing::info!("SIGTERM received"),
    }
}
