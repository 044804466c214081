//! `learner`: see the crate docs of `acrnav-learner-service`.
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
    let args = acrnav_learner_service::LearnerArgs::parse();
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
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .with_context(|| format!("binding {}", args.listen))?;
        let addr = listener.local_addr().context("reading the bound address")?;
        if let Some(f) = &args.addr_file {
            acrnav_learner::fsio::write_atomic(f, addr.to_string().as_bytes())
                .with_context(|| format!("writing the address file {}", f.display()))?;
        }
        acrnav_learner_service::run(config, listener, ops, shutdown).await
    })
}
