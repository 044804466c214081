//! `actor-worker`: see the crate docs of `acrnav-actor-worker`.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    acrnav_ops::process::init_logging();
    let args = acrnav_actor_worker::WorkerArgs::parse();
    let config = args.to_config()?;
    Ok(acrnav_ops::process::serve(
        "actor-worker",
        Some(1),
        &args.ops,
        args.monitor_listen,
        args.addr_file.as_deref(),
        |listener, ops, shutdown| acrnav_actor_worker::run(config, listener, ops, shutdown),
    )?)
}
