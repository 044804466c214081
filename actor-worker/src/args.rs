//! The actor's flags ([`WorkerArgs`]) and what [`crate::worker::run`] takes, resolved from them
//! ([`WorkerConfig`]).

use std::net::SocketAddr;
use std::path::PathBuf;

use acrnav_learner::train::{TrainConfig, Transport};

use crate::error::{ActorError, learner};

/// The actor-worker's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "actor-worker",
    about = "acrnav actor: simulators + policy inference, transitions to the replay-server"
)]
pub struct WorkerArgs {
    /// The run's training config (TOML: scenario, `[env]`, `[agent]`, `[train]`, `[distributed]`).
    #[arg(long)]
    pub config: PathBuf,
    /// This actor's index in the run (0-based; names its iceoryx2 node and seeds its
    /// environments), or `auto`: derived from the host name (for the replicas of a Kubernetes
    /// Deployment, which have no ordinal).
    #[arg(long, default_value = "0", value_parser = parse_actor_index)]
    pub actor_index: u32,
    /// The replay-server's gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub replay: String,
    /// The learner's gRPC address (policy watch and reports).
    #[arg(long, default_value = "http://127.0.0.1:50052")]
    pub learner: String,
    /// The iceoryx2 run name (must match the replay-server's and the learner's).
    #[arg(long, default_value = "acrnav")]
    pub run: String,
    /// shm, grpc or auto (overrides `distributed.transport`).
    #[arg(long)]
    pub transport: Option<Transport>,
    /// Seed of the environments and of the exploration noise (default: config seed + 7919 * (index + 1)).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Monitoring gRPC address (`acrnav.v1.Monitor`, health).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub monitor_listen: SocketAddr,
    /// Write the bound monitoring address to this file.
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
    /// Stop after this many environment steps (0 = run until stopped).
    #[arg(long, default_value_t = 0)]
    pub max_env_steps: u64,
    /// Shared-memory limits: the number of actors the services are sized for (default: `distributed.actors`).
    #[arg(long)]
    pub max_actors: Option<usize>,
    /// TLS, token, metrics and probe listeners.
    #[command(flatten)]
    pub ops: acrnav_ops::OpsArgs,
}

impl WorkerArgs {
    /// Reads the training config and resolves what defaults to it: the transport (`auto`:
    /// shared memory when the replay-server is on this host), the seed, the shm sizing.
    pub fn to_config(&self) -> Result<WorkerConfig, ActorError> {
        let train = TrainConfig::load(&self.config).map_err(learner("the training config"))?;
        let transport = match self.transport.unwrap_or(train.distributed.transport) {
            Transport::Auto if is_local(&self.replay) => Transport::Shm,
            Transport::Auto => Transport::Grpc,
            t => t,
        };
        let seed = self.seed.unwrap_or_else(|| {
            train
                .seed
                .wrapping_add(7919u64.wrapping_mul(u64::from(self.actor_index) + 1))
        });
        Ok(WorkerConfig {
            actor_index: self.actor_index,
            replay: self.replay.clone(),
            learner: self.learner.clone(),
            run: self.run.clone(),
            transport,
            seed,
            max_env_steps: self.max_env_steps,
            max_actors: self.max_actors.unwrap_or(train.distributed.actors).max(1),
            train,
        })
    }
}

/// What one actor runs with: the training config and the resolved flags.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The run's training config.
    pub train: TrainConfig,
    /// This actor's index (its id is `actor-<index>`).
    pub actor_index: u32,
    /// The replay-server's gRPC address.
    pub replay: String,
    /// The learner's gRPC address.
    pub learner: String,
    /// The iceoryx2 run name.
    pub run: String,
    /// `Shm` or `Grpc` (never `Auto`).
    pub transport: Transport,
    /// Seed of the environments and the exploration noise.
    pub seed: u64,
    /// Stop after this many environment steps (0 = until stopped).
    pub max_env_steps: u64,
    /// The number of actors the shared-memory services are sized for (>= 1).
    pub max_actors: usize,
}

/// `--actor-index`: a number, or `auto` = a stable hash (FNV-1a) of the host name into
/// `0..2^20`, so each pod of a Deployment gets its own seed and id.
pub fn parse_actor_index(s: &str) -> Result<u32, String> {
    if s != "auto" {
        return s
            .parse()
            .map_err(|_| format!("`{s}` is neither an index (0, 1, ...) nor `auto`"));
    }
    let host = std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| {
            std::fs::read_to_string("/etc/hostname")
                .ok()
                .map(|h| h.trim().to_owned())
        })
        .filter(|h| !h.is_empty())
        .ok_or("`auto` needs a host name (HOSTNAME or /etc/hostname)")?;
    Ok(host_index(&host))
}

/// FNV-1a of `host`, folded into `0..2^20`.
pub fn host_index(host: &str) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for b in host.bytes() {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    h & 0xF_FFFF
}

/// Whether `addr` (a URI or host:port) names this host.
pub fn is_local(addr: &str) -> bool {
    let rest = addr.split("://").nth(1).unwrap_or(addr);
    let host = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    matches!(host, "localhost" | "127.0.0.1" | "::1" | "0.0.0.0") || host.starts_with("127.")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_addresses_are_recognised() {
        assert!(is_local("http://127.0.0.1:50051"));
        assert!(is_local("http://localhost:1"));
        assert!(is_local("[::1]:5"));
        assert!(!is_local("http://10.0.0.2:50051"));
        assert!(!is_local("http://replay-0.replay:50051"));
    }
}
