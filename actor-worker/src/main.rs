//! `actor-worker`: see the crate docs of `acrnav-actor-worker`.
use anyhow::Context;
use clap::Parser;

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = acrnav_actor_worker::WorkerArgs::parse();
    let config = args.to_config()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let shutdown = acrnav_ops::shutdown_signal().context("installing the signal handlers")?;
        let ops = acrnav_ops::Ops::bind(&args.ops)
            .await
            .context("TLS, token and side listeners")?;
        let listener = tokio::net::TcpListener::bind(args.monitor_listen)
            .await
            .with_context(|| format!("binding the monitoring address {}", args.monitor_listen))?;
        let addr = listener.local_addr().context("reading the bound address")?;
        if let Some(f) = &args.addr_file {
            acrnav_learner::fsio::write_atomic(f, addr.to_string().as_bytes())
                .with_context(|| format!("writing the address file {}", f.display()))?;
        }
        acrnav_actor_worker::run(config, listener, ops, shutdown).await
    })
}
