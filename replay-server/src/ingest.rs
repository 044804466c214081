//! The shared-memory ingest: a thread that drains `acrnav/{run}/transitions` into the buffer.
//!
//! Each batch is validated and unpacked into reused columns ([`ShmScratch`]), then inserted
//! under the buffer's lock: no allocation per batch or transition once the columns have grown.
//! Invalid batches are counted and dropped. The thread polls (sleeping
//! `shm.poll_interval_us` when nothing arrived) until stopped; dropping its subscriber removes
//! the server's iceoryx2 node.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use acrnav_proto::shm::{ShmScratch, ShmTransitionSubscriber, cleanup_stale};
use tracing::{info, warn};

use crate::error::ServerError;
use crate::state::Shared;

/// Batches taken per wake-up before checking the stop flag again.
const BURST: usize = 256;

/// The running ingest thread.
pub(crate) struct Ingest {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

impl Ingest {
    /// Cleans up stale nodes of the run, subscribes, and starts the thread.
    pub(crate) fn start(shared: Arc<Shared>) -> Result<Self, ServerError> {
        let cfg = &shared.config.shm;
        match cleanup_stale(&cfg.run) {
            Ok(report) if report.removed + report.failed > 0 => info!(
                run = %cfg.run,
                removed = report.removed,
                failed = report.failed,
                "removed stale iceoryx2 nodes of crashed processes"
            ),
            Ok(_) => {}
            Err(e) => warn!(run = %cfg.run, error = %e, "could not look for stale iceoryx2 nodes"),
        }
        let subscriber = ShmTransitionSubscriber::new(&cfg.run, "replay-server", &cfg.limits())?;
        info!(
            service = %acrnav_proto::shm::transitions_service_name(&cfg.run),
            max_actors = cfg.max_actors,
            "shared-memory ingest subscribed"
        );
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("shm-ingest".into())
            .spawn(move || ingest_loop(&shared, &subscriber, &thread_stop))
            .map_err(|source| ServerError::Io {
                what: "starting the shared-memory ingest thread".into(),
                source,
            })?;
        Ok(Self { stop, thread })
    }

    /// Stops the thread and waits for it (its node is removed when it ends).
    pub(crate) fn stop(self) -> Result<(), ServerError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().map_err(|panic| ServerError::Task {
            what: "shared-memory ingest thread",
            reason: panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panicked".into()),
        })
    }
}

fn ingest_loop(shared: &Shared, subscriber: &ShmTransitionSubscriber, stop: &AtomicBool) {
    let cfg = &shared.config;
    let mut scratch = ShmScratch::new(cfg.obs_dim, cfg.act_dim, cfg.max_insert_batch);
    let idle = Duration::from_micros(cfg.shm.poll_interval_us);
    let mut receive_errors = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let mut taken = 0;
        while taken < BURST {
            let received = subscriber.receive(|header, rows| match scratch.unpack(header, rows) {
                Ok(t) => shared.insert_shm(header, t),
                Err(e) => shared.reject_shm(header, &e),
            });
            match received {
                Ok(Some(())) => taken += 1,
                Ok(None) => break,
                Err(e) => {
                    receive_errors += 1;
                    if receive_errors.is_power_of_two() {
                        warn!(error = %e, errors = receive_errors, "shared-memory receive failed");
                    }
                    break;
                }
            }
        }
        if taken == 0 {
            std::thread::sleep(idle);
        }
    }
}
