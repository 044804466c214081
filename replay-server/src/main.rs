//! `replay-server`: serves the acrnav replay buffer over gRPC and iceoryx2 until Ctrl-C or
//! SIGTERM. See the library docs (`acrnav_replay_server`) and `replay-server --help`.

use acrnav_replay_server::Cli;
use anyhow::Context;
use clap::Parser;

fn main() -> anyhow::Result<()> {
    acrnav_ops::process::init_logging();
    let cli = Cli::parse();
    let config = cli.to_config().context("configuration")?;
    if cli.print_config {
        print!("{}", config.to_toml());
        return Ok(());
    }
    let listen = config.listen.clone();
    acrnav_ops::process::serve(
        "replay-server",
        None,
        &cli.ops,
        listen.as_str(),
        cli.addr_file.as_deref(),
        |listener, ops, shutdown| async move {
            acrnav_replay_server::run_with(config, listener, ops, shutdown)
                .await
                .context("replay server failed")
        },
    )
}
