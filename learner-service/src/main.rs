//! `learner`: see the crate docs of `acrnav-learner-service`.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    acrnav_ops::process::init_logging();
    let args = acrnav_learner_service::LearnerArgs::parse();
    let config = args.to_config()?;
    Ok(acrnav_ops::process::serve(
        "learner",
        Some(1),
        &args.ops,
        args.listen,
        args.addr_file.as_deref(),
        |listener, ops, shutdown| acrnav_learner_service::run(config, listener, ops, shutdown),
    )?)
}
