//! Checkpoints: on demand (`Checkpoint` call), periodically, on shutdown; restore on start.
//!
//! A checkpoint is [`ReplayBuffer::save`] to `<dir>/replay.bin` (durable: a uniquely named
//! temporary file, fsynced, renamed over the old one, the folder fsynced; CRC-checked on load;
//! what a crash left behind is removed at start) of a shadow copy ([`Mirror`]) kept beside the
//! buffer: on a blocking thread, the rows inserted since the last checkpoint are copied into it
//! `checkpoint.copy_kib_per_hold` per hold of the buffer's lock (4 MiB: so an insert or sample
//! waits milliseconds at most), and
//! the copy, equal to the buffer at the moment the last hold ended, is written with the lock
//! released, by a thread `checkpoint.writer_nice` steps nicer than the server, at most at
//! `checkpoint.write_mb_per_s` (written behind: [`acrnav_replay::pace`]). The price is memory: the
//! copy is as large as the occupied buffer. `Checkpoint` calls are coalesced and spaced by
//! `checkpoint.min_interval_s`.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use acrnav_replay::{Mirror, ReplayBuffer};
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
    /// The `Checkpoint` call: coalesced and spaced (see `checkpoint.min_interval_s`). Answered
    /// with the last checkpoint when nothing was inserted since, or when a checkpoint that
    /// started after this call arrived has finished meanwhile.
    pub(crate) async fn checkpoint_requested(
        self: &Arc<Self>,
    ) -> Result<CheckpointRecord, ServerError> {
        let arrived = Instant::now();
        let mut mirror = self.checkpoint_lock.lock().await;
        if let Some(last) = self.last_checkpoint() {
            let total = self.core().buffer.total_inserted();
            if last.total_inserted == total || last.started >= arrived {
                return Ok(last);
            }
            let spacing = Duration::from_secs_f64(self.config.checkpoint.min_interval_s);
            let ready = last.finished + spacing;
            if ready > Instant::now() {
                // Holding the lock: calls arriving meanwhile queue and are answered by this one.
                tokio::select! {
                    () = tokio::time::sleep_until(ready.into()) => {}
                    () = self.shutdown.cancelled() => {}
                }
            }
        }
        self.checkpoint_locked(&mut mirror).await
    }

    /// Saves the buffer to `<dir>/replay.bin` now (periodic and final checkpoints); one
    /// checkpoint at a time.
    pub(crate) async fn checkpoint(self: &Arc<Self>) -> Result<CheckpointRecord, ServerError> {
        let mut mirror = self.checkpoint_lock.lock().await;
        self.checkpoint_locked(&mut mirror).await
    }

    async fn checkpoint_locked(
        self: &Arc<Self>,
        mirror: &mut Option<Mirror>,
    ) -> Result<CheckpointRecord, ServerError> {
        let dir = self
            .config
            .checkpoint
            .dir
            .clone()
            .ok_or(ServerError::NoCheckpointDir)?;
        let shared = Arc::clone(self);
        let taken = mirror.take();
        // Copying and writing are blocking work: off the async threads.
        let (back, result) = tokio::task::spawn_blocking(move || {
            let mut m = match taken {
                Some(m) => m,
                None => match Mirror::new(&shared.core().buffer) {
                    Ok(m) => m,
                    Err(source) => {
                        let e = ServerError::Replay {
                            what: "allocating the checkpoint copy".into(),
                            source,
                        };
                        return (None, Err(e));
                    }
                },
            };
            let result = save(&shared, &mut m, &dir);
            (Some(m), result)
        })
        .await
        .map_err(|e| ServerError::Task {
            what: "checkpoint",
            reason: e.to_string(),
        })?;
        *mirror = back;
        match &result {
            Ok(record) => {
                info!(
                    path = %record.path.display(),
                    transitions = record.transitions,
                    bytes = record.bytes,
                    seconds = record.seconds,
                    longest_lock_hold_s = record.longest_lock_hold_s,
                    lock_holds = record.lock_holds,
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

/// Brings `mirror` up to date with the buffer, `checkpoint.copy_kib_per_hold` at a time under the
/// buffer's lock (between two holds letting the requests that wait for it go first, with
/// `checkpoint.copy_yields`), then writes the mirror with the lock released.
fn save(shared: &Shared, mirror: &mut Mirror, dir: &Path) -> Result<CheckpointRecord, ServerError> {
    std::fs::create_dir_all(dir).map_err(|source| ServerError::Io {
        what: format!("creating checkpoint directory {}", dir.display()),
        source,
    })?;
    let path = dir.join(crate::config::CHECKPOINT_FILE);
    let started = Instant::now();
    let per_hold = shared.config.checkpoint.copy_bytes_per_hold();
    let rows = (per_hold / mirror.buffer().bytes_per_transition().max(1)).max(1);
    let (mut longest, mut holds, mut preempted, mut last) = (Duration::ZERO, 0u64, 0u64, None);
    let yields = shared.config.checkpoint.copy_yields;
    loop {
        let core = shared.core_for_copy(last.filter(|_| yields));
        let t = Instant::now();
        let switches = involuntary_switches();
        let done = mirror.catch_up(&core.buffer, rows);
        // Read before unlocking: waking a waiter may hand it the CPU at once, which is not a
        // wait for the lock.
        let held = t.elapsed();
        preempted += u64::from(involuntary_switches() > switches);
        drop(core);
        longest = longest.max(held);
        last = Some(held);
        holds += 1;
        if done {
            break;
        }
    }
    let copy = mirror.buffer();
    let (nice, rate) = (
        shared.config.checkpoint.writer_nice,
        shared.config.checkpoint.write_bytes_per_s(),
    );
    write_niced(nice, || copy.save_paced(&path, rate)).map_err(|source| ServerError::Replay {
        what: format!("saving {}", path.display()),
        source,
    })?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(CheckpointRecord {
        path,
        transitions: copy.len() as u64,
        total_inserted: copy.total_inserted(),
        bytes,
        seconds: started.elapsed().as_secs_f64(),
        longest_lock_hold_s: longest.as_secs_f64(),
        lock_holds: holds,
        preempted_holds: preempted,
        started,
        finished: Instant::now(),
        at: SystemTime::now(),
    })
}

/// The calling thread's involuntary context switches so far (`getrusage(RUSAGE_THREAD)`): the
/// times the scheduler took its CPU away. 0 where it cannot be read.
fn involuntary_switches() -> i64 {
    // SAFETY: getrusage writes only into the zeroed struct it is given.
    unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_THREAD, &mut usage) != 0 {
            return 0;
        }
        usage.ru_nivcsw
    }
}

/// Runs `write` on a thread of its own, `nice` steps nicer than the server
/// (`checkpoint.writer_nice`; nice(2) caps the result at 19), or here when `nice` is 0. A thread
/// of its own, because an unprivileged thread cannot raise its priority back and the caller is
/// one of tokio's pooled blocking threads. If the priority cannot be lowered the write still
/// runs, at the server's priority (logged). A writer that panics panics the caller, which the
/// checkpoint's task turns into [`ServerError::Task`].
fn write_niced<T: Send>(nice: i32, write: impl FnOnce() -> T + Send) -> T {
    debug_assert!((0..=19).contains(&nice), "validated by the config");
    if nice == 0 {
        return write();
    }
    std::thread::scope(|s| {
        s.spawn(|| {
            // SAFETY: nice(2) takes and returns plain integers, and errno is this thread's. On
            // Linux the nice value is per thread, so only this writer's priority drops. -1 is
            // also a valid new nice value, hence errno is cleared first and read after.
            let failed = unsafe {
                *libc::__errno_location() = 0;
                libc::nice(nice) == -1 && *libc::__errno_location() != 0
            };
            if failed {
                warn!(
                    nice,
                    error = %std::io::Error::last_os_error(),
                    "could not lower the checkpoint writer's priority; writing at the server's"
                );
            }
            write()
        })
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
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

#[cfg(test)]
mod tests {
    use super::write_niced;

    /// The calling thread's nice value (on Linux, `PRIO_PROCESS` with 0 is this thread).
    fn own_nice() -> i32 {
        // SAFETY: getpriority takes and returns plain integers.
        unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
    }

    #[test]
    fn the_writer_runs_nicer_on_its_own_thread_and_the_caller_keeps_its_priority() {
        let before = own_nice();
        let here = std::thread::current().id();
        let (inside, on) = write_niced(5, || (own_nice(), std::thread::current().id()));
        assert_eq!(inside, (before + 5).min(19));
        assert_ne!(on, here, "a thread of its own");
        assert_eq!(own_nice(), before, "the caller's priority is untouched");
        let (same, on) = write_niced(0, || (own_nice(), std::thread::current().id()));
        assert_eq!(
            (same, on),
            (before, here),
            "0: here, at the caller's priority"
        );
    }
}
