//! Checkpoints: on demand (`Checkpoint` call), periodically, on shutdown; restore on start.
//!
//! A checkpoint is [`ReplayBuffer::save`] to `<dir>/replay.bin` (durable: a uniquely named
//! temporary file, fsynced, renamed over the old one, the folder fsynced; CRC-checked on load;
//! what a crash left behind is removed at start). It runs on a blocking thread while holding the
//! buffer's lock, so inserts and samples wait for its duration (see the crate docs for measured
//! times) but no second copy of the buffer is made.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use acrnav_replay::ReplayBuffer;
use tracing::{info, warn};

use crate::config::ServerConfig;
use crate::error::ServerError;
use crate::state::{CheckpointRecord, Shared};

/// The buffer to start with: restored from `<dir>/replay.bin` when it exists and restoring is
/// on (checked against the configured dimensions and capacity), else empty.
pub(crate) async fn initial_buffer(config: &ServerConfig) -> Result<ReplayBuffer, ServerError> {
    if let Some(dir) = &config.checkpoint.dir {
        let removed =
            acrnav_replay::fsio::remove_stale_temps(dir).map_err(|e| ServerError::Replay {
                what: format!("clearing stale temporary files in {}", dir.display()),
                source: e.into(),
            })?;
        if removed > 0 {
            info!(removed, dir = %dir.display(), "removed temporary files a crash left behind");
        }
    }
    let path = match config.checkpoint.path() {
        Some(path) if config.checkpoint.restore && path.exists() => path,
        _ => {
            return ReplayBuffer::new(config.capacity, config.obs_dim, config.act_dim).map_err(
                |source| ServerError::Replay {
                    what: "creating the replay buffer".into(),
                    source,
                },
            );
        }
    };
    let start = Instant::now();
    let load_path = path.clone();
    let buffer = tokio::task::spawn_blocking(move || ReplayBuffer::load(&load_path))
        .await
        .map_err(|e| ServerError::Task {
            what: "restoring the checkpoint",
            reason: e.to_string(),
        })?
        .map_err(|source| ServerError::Replay {
            what: format!("restoring {}", path.display()),
            source,
        })?;
    for (field, expected, found) in [
        ("obs_dim", config.obs_dim, buffer.obs_dim()),
        ("act_dim", config.act_dim, buffer.act_dim()),
        ("capacity", config.capacity, buffer.capacity()),
    ] {
        if expected != found {
            return Err(ServerError::CheckpointMismatch {
                path,
                field,
                expected,
                found,
            });
        }
    }
    info!(
        path = %path.display(),
        transitions = buffer.len(),
        total_inserted = buffer.total_inserted(),
        seconds = start.elapsed().as_secs_f64(),
        "restored replay buffer from checkpoint"
    );
    Ok(buffer)
}

impl Shared {
    /// Saves the buffer to `<dir>/replay.bin`; one checkpoint at a time.
    pub(crate) async fn checkpoint(self: &Arc<Self>) -> Result<CheckpointRecord, ServerError> {
        let dir = self
            .config
            .checkpoint
            .dir
            .clone()
            .ok_or(ServerError::NoCheckpointDir)?;
        let _one_at_a_time = self.checkpoint_lock.lock().await;
        let shared = Arc::clone(self);
        let result = tokio::task::spawn_blocking(move || save(&shared, &dir))
            .await
            .map_err(|e| ServerError::Task {
                what: "checkpoint",
                reason: e.to_string(),
            })
            .and_then(|r| r);
        match &result {
            Ok(record) => {
                info!(
                    path = %record.path.display(),
                    transitions = record.transitions,
                    bytes = record.bytes,
                    seconds = record.seconds,
                    "checkpoint written"
                );
                self.record_checkpoint(record.clone());
            }
            Err(e) => {
                self.counters
                    .checkpoint_failures_total
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                warn!(error = %e, "checkpoint failed");
            }
        }
        result
    }
}

fn save(shared: &Shared, dir: &Path) -> Result<CheckpointRecord, ServerError> {
    std::fs::create_dir_all(dir).map_err(|source| ServerError::Io {
        what: format!("creating checkpoint directory {}", dir.display()),
        source,
    })?;
    let path = dir.join(crate::config::CHECKPOINT_FILE);
    let start = Instant::now();
    let (transitions, total_inserted) = {
        let core = shared.core();
        core.buffer
            .save(&path)
            .map_err(|source| ServerError::Replay {
                what: format!("saving {}", path.display()),
                source,
            })?;
        (core.buffer.len() as u64, core.buffer.total_inserted())
    };
    let seconds = start.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(CheckpointRecord {
        path,
        transitions,
        total_inserted,
        bytes,
        seconds,
        at: SystemTime::now(),
    })
}

/// Checkpoints every `checkpoint.every_s` seconds while anything new was inserted, until
/// shutdown.
pub(crate) async fn periodic(shared: Arc<Shared>) {
    let every = Duration::from_secs_f64(shared.config.checkpoint.every_s);
    let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + every, every);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // What is on disk already: a restored checkpoint (or nothing).
    let at_start = shared.core().buffer.total_inserted();
    loop {
        tokio::select! {
            _ = ticks.tick() => {}
            () = shared.shutdown.cancelled() => return,
        }
        let total = shared.core().buffer.total_inserted();
        if shared.last_checkpoint_total().unwrap_or(at_start) == total {
            continue;
        }
        // Failures are logged and counted by `checkpoint`; the next tick tries again.
        let _ = shared.checkpoint().await;
    }
}
