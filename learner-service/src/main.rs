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
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let shutdown = acrnav_ops::shutdown_signal().context("installing the signal handlers")?;
        acrnav_learner_service::run(args, shutdown).await
    })
}
