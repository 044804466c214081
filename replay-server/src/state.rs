//! The state shared by the gRPC handlers, the shared-memory ingest thread and the background
//! tasks: the buffer and rate limiter behind one mutex, counters, per-actor monitoring.

use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime};

use acrnav_proto::shm::ShmBatchHeader;
use acrnav_proto::{ValidationError, v1, validate};
use acrnav_replay::{Batch, ReplayBuffer, TransitionsRef};
use rand::SeedableRng;
use rand::rngs::StdRng;
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;
use tonic::{Code, Status};
use tracing::{debug, warn};

use crate::config::ServerConfig;
use crate::limiter::{Blocked, RateLimiter};

/// Episodes in the `success_rate_recent` window.
pub const RECENT_EPISODES: usize = 100;
// Actors kept in the monitoring (any client can make up actor ids); a new one beyond this
// replaces the one seen least recently. One definition, shared with the learner.
use acrnav_ops::limits::MAX_TRACKED_ACTORS;
/// Seconds of history behind `insert_rate_per_s` and `sample_rate_per_s`.
const RATE_WINDOW: Duration = Duration::from_secs(10);

/// The buffer and its rate limiter, changed together.
pub(crate) struct Core {
    pub(crate) buffer: ReplayBuffer,
    pub(crate) limiter: RateLimiter,
}

/// Monotonic counters, reported by `GetStats` under their field names.
#[derive(Default)]
pub(crate) struct Counters {
    pub(crate) inserted_grpc_total: AtomicU64,
    pub(crate) inserted_shm_total: AtomicU64,
    pub(crate) insert_batches_grpc_total: AtomicU64,
    pub(crate) insert_batches_shm_total: AtomicU64,
    pub(crate) sampled_total: AtomicU64,
    pub(crate) sample_batches_total: AtomicU64,
    pub(crate) rejected_grpc_batches_total: AtomicU64,
    pub(crate) rejected_shm_batches_total: AtomicU64,
    pub(crate) shm_dropped_batches_total: AtomicU64,
    pub(crate) rate_limiter_blocked_total: AtomicU64,
    pub(crate) rate_limiter_insert_blocked_total: AtomicU64,
    pub(crate) rate_limiter_timeouts_total: AtomicU64,
    pub(crate) checkpoints_total: AtomicU64,
    pub(crate) checkpoint_failures_total: AtomicU64,
    pub(crate) episodes_total: AtomicU64,
    pub(crate) episodes_success_total: AtomicU64,
    pub(crate) episodes_collision_total: AtomicU64,
    pub(crate) episodes_timeout_total: AtomicU64,
    pub(crate) spinning_total: AtomicU64,
}

fn add(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

/// One actor as seen by the server.
struct ActorEntry {
    transitions: u64,
    episodes: u64,
    policy_version: u64,
    last_seen: Instant,
    /// Last shared-memory batch number, to count dropped batches.
    last_shm_seq: Option<u64>,
}

/// A finished checkpoint.
#[derive(Debug, Clone)]
pub(crate) struct CheckpointRecord {
    pub(crate) path: PathBuf,
    pub(crate) transitions: u64,
    pub(crate) total_inserted: u64,
    pub(crate) bytes: u64,
    pub(crate) seconds: f64,
    /// The longest single hold of the buffer lock while copying (seconds).
    pub(crate) longest_lock_hold_s: f64,
    /// How many times the copy took the lock.
    pub(crate) lock_holds: u64,
    /// How many of those holds the copying thread was descheduled in (its involuntary context
    /// switches rose during the hold): the holds that last longer than their copy, since a
    /// waiting request then waits for the CPU to come back to the copier, not for the memcpy.
    pub(crate) preempted_holds: u64,
    /// When it started and finished (for coalescing and spacing `Checkpoint` calls).
    pub(crate) started: Instant,
    pub(crate) finished: Instant,
    pub(crate) at: SystemTime,
}

#[derive(Default)]
struct Monitor {
    actors: HashMap<String, ActorEntry>,
    /// Success (true) or not of the last [`RECENT_EPISODES`] episodes, oldest first.
    recent: VecDeque<bool>,
    newest_policy: u64,
    episode_return_sum: f64,
    /// (time, inserted_total, sampled_total) once a second over the rate window.
    rates: VecDeque<(Instant, u64, u64)>,
    last_checkpoint: Option<CheckpointRecord>,
}

/// How long a sampler may wait, and what to answer when it gives up.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wait {
    pub(crate) until: Option<tokio::time::Instant>,
    pub(crate) code: Code,
}

impl Wait {
    /// No limit (streams wait until the client leaves or the server stops).
    pub(crate) const FOREVER: Self = Self {
        until: None,
        code: Code::ResourceExhausted,
    };
}

/// Counts a waiter for as long as it lives.
struct Waiting<'a>(&'a AtomicU64);

impl<'a> Waiting<'a> {
    fn new(c: &'a AtomicU64) -> Self {
        c.fetch_add(1, Ordering::Relaxed);
        Self(c)
    }
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Everything the server's parts share.
pub(crate) struct Shared {
    pub(crate) config: ServerConfig,
    core: Mutex<Core>,
    /// Notified after every insert (wakes blocked samplers).
    inserted: Notify,
    /// Notified after every sample (wakes blocked inserters).
    sampled: Notify,
    pub(crate) counters: Counters,
    monitor: Mutex<Monitor>,
    started: Instant,
    pub(crate) shutdown: CancellationToken,
    /// One checkpoint at a time; holds the shadow copy the checkpoints write from (see
    /// [`acrnav_replay::mirror`]), created by the first one.
    pub(crate) checkpoint_lock: tokio::sync::Mutex<Option<acrnav_replay::Mirror>>,
    rng_streams: AtomicU64,
    /// Threads waiting for `core` (every caller of [`Shared::core`]); the checkpoint's copy lets
    /// them have it between two of its holds ([`Shared::core_for_copy`]).
    waiting_for_core: AtomicU64,
    waiting_samplers: AtomicU64,
    waiting_inserters: AtomicU64,
    pub(crate) local_addr: SocketAddr,
    /// Transitions restored from the checkpoint at start (0 when none).
    pub(crate) restored: u64,
}

impl Shared {
    pub(crate) fn new(config: ServerConfig, buffer: ReplayBuffer, local_addr: SocketAddr) -> Self {
        let limiter = RateLimiter::restored(&config.rate_limiter, buffer.len());
        let restored = buffer.len() as u64;
        Self {
            restored,
            config,
            core: Mutex::new(Core { buffer, limiter }),
            inserted: Notify::new(),
            sampled: Notify::new(),
            counters: Counters::default(),
            monitor: Mutex::new(Monitor::default()),
            started: Instant::now(),
            shutdown: CancellationToken::new(),
            checkpoint_lock: tokio::sync::Mutex::new(None),
            rng_streams: AtomicU64::new(0),
            waiting_for_core: AtomicU64::new(0),
            waiting_samplers: AtomicU64::new(0),
            waiting_inserters: AtomicU64::new(0),
            local_addr,
        }
    }

    /// The buffer and limiter (a poisoned lock is taken over: every mutation is validated
    /// before it starts, so the state is consistent).
    pub(crate) fn core(&self) -> MutexGuard<'_, Core> {
        let _waiting = Waiting::new(&self.waiting_for_core);
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The buffer and limiter for the checkpoint's copy, which takes them in many short holds.
    /// A `std` mutex hands itself to whichever thread locks it first, and the thread that has
    /// just unlocked it is usually that thread, so a request could wait out many holds in a
    /// row. With `yield_to` (the last hold's length), every request that was already waiting
    /// takes the lock first: the copier waits, yielding its core, until none is left or as long
    /// as it last held the lock (a waiter that cannot run does not stall the copy for longer),
    /// so the copy holds the lock half the time at most. `None`: lock at once (the behaviour
    /// before `checkpoint.copy_yields`).
    pub(crate) fn core_for_copy(&self, yield_to: Option<Duration>) -> MutexGuard<'_, Core> {
        if let Some(longest) = yield_to {
            let until = Instant::now() + longest;
            while self.waiting_for_core.load(Ordering::Relaxed) > 0 && Instant::now() < until {
                std::thread::yield_now();
            }
        }
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn monitor(&self) -> MutexGuard<'_, Monitor> {
        self.monitor.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A random generator for one request or stream.
    pub(crate) fn rng(&self) -> StdRng {
        match self.config.seed {
            Some(seed) => {
                let stream = self.rng_streams.fetch_add(1, Ordering::Relaxed);
                StdRng::seed_from_u64(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            }
            None => StdRng::from_rng(&mut rand::rng()),
        }
    }

    /// Samples `n` transitions now, or says why not.
    fn try_sample(
        &self,
        n: usize,
        rng: &mut StdRng,
    ) -> Result<Result<v1::SampledBatch, Blocked>, Status> {
        let mut core = self.core();
        let size = core.buffer.len();
        if let Err(blocked) = core.limiter.check_sample(size, n) {
            return Ok(Err(blocked));
        }
        let batch: Batch = core
            .buffer
            .sample(n, rng)
            .map_err(|e| Status::internal(format!("sampling failed: {e}")))?;
        core.limiter.record_sample(n);
        let total = core.buffer.total_inserted();
        drop(core);
        add(&self.counters.sampled_total, n as u64);
        add(&self.counters.sample_batches_total, 1);
        self.sampled.notify_waiters();
        Ok(Ok(acrnav_proto::convert::sampled_from_batch(batch, total)))
    }

    /// Samples `n` transitions, waiting while the rate limiter blocks: until `wait.until` (then
    /// `wait.code`), the server's shutdown (`UNAVAILABLE`) or forever.
    pub(crate) async fn sample(
        &self,
        n: usize,
        rng: &mut StdRng,
        wait: Wait,
    ) -> Result<v1::SampledBatch, Status> {
        let mut waiting = None;
        loop {
            let notified = self.inserted.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let blocked = match self.try_sample(n, rng)? {
                Ok(batch) => return Ok(batch),
                Err(blocked) => blocked,
            };
            if waiting.is_none() {
                add(&self.counters.rate_limiter_blocked_total, 1);
                debug!(%blocked, "sample waits for the rate limiter");
                waiting = Some(Waiting::new(&self.waiting_samplers));
            }
            let expired = async {
                match wait.until {
                    Some(at) => tokio::time::sleep_until(at).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                () = &mut notified => {}
                () = expired => {
                    add(&self.counters.rate_limiter_timeouts_total, 1);
                    return Err(Status::new(wait.code, format!("rate limiter: {blocked}")));
                }
                () = self.shutdown.cancelled() => {
                    return Err(Status::unavailable("replay server is shutting down"));
                }
            }
        }
    }

    /// Validates and stores a gRPC batch; rejected batches are counted and change nothing.
    pub(crate) async fn insert_grpc(
        &self,
        b: &v1::TransitionBatch,
    ) -> Result<v1::InsertAck, Status> {
        let cfg = &self.config;
        let t = match validate::transitions_ref(b, cfg.obs_dim, cfg.act_dim, cfg.max_insert_batch) {
            Ok(t) => t,
            Err(e) => {
                add(&self.counters.rejected_grpc_batches_total, 1);
                warn!(actor_id = %b.actor_id, seq = b.seq, error = %e, "rejected gRPC batch");
                return Err(validate::to_status(&e));
            }
        };
        let n = t.len();
        let mut waiting = None;
        let (total_inserted, size) = loop {
            let notified = self.sampled.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            {
                let mut core = self.core();
                let size = core.buffer.len();
                match core.limiter.check_insert(size, n) {
                    Ok(()) => break self.push_locked(&mut core, t)?,
                    Err(blocked) if waiting.is_none() => {
                        add(&self.counters.rate_limiter_insert_blocked_total, 1);
                        debug!(%blocked, actor_id = %b.actor_id, "insert waits for the rate limiter");
                        waiting = Some(Waiting::new(&self.waiting_inserters));
                    }
                    Err(_) => {}
                }
            }
            tokio::select! {
                () = &mut notified => {}
                () = self.shutdown.cancelled() => {
                    return Err(Status::unavailable("replay server is shutting down"));
                }
            }
        };
        self.inserted.notify_waiters();
        add(&self.counters.inserted_grpc_total, n as u64);
        add(&self.counters.insert_batches_grpc_total, 1);
        self.record_grpc_episodes(&b.episodes);
        self.record_actor(
            &b.actor_id,
            n as u64,
            b.episodes.len() as u64,
            Some(b.policy_version),
            None,
        );
        Ok(v1::InsertAck {
            seq: b.seq,
            accepted: n as u32,
            total_inserted,
            size: size as u64,
        })
    }

    fn push_locked(&self, core: &mut Core, t: TransitionsRef<'_>) -> Result<(u64, usize), Status> {
        let n = core
            .buffer
            .push_batch(t)
            .map_err(|e| Status::internal(format!("insert failed after validation: {e}")))?;
        core.limiter.record_insert(n);
        Ok((core.buffer.total_inserted(), core.buffer.len()))
    }

    /// Stores a validated shared-memory batch (never waits).
    pub(crate) fn insert_shm(&self, h: &ShmBatchHeader, t: TransitionsRef<'_>) {
        let n = t.len();
        let pushed = {
            let mut core = self.core();
            self.push_locked(&mut core, t)
        };
        if let Err(e) = pushed {
            add(&self.counters.rejected_shm_batches_total, 1);
            warn!(actor_index = h.actor_index, seq = h.seq, error = %e.message(), "shared-memory batch not stored");
            return;
        }
        self.inserted.notify_waiters();
        add(&self.counters.inserted_shm_total, n as u64);
        add(&self.counters.insert_batches_shm_total, 1);
        let c = &self.counters;
        add(&c.episodes_success_total, u64::from(h.episodes_success));
        add(&c.episodes_collision_total, u64::from(h.episodes_collision));
        add(&c.episodes_timeout_total, u64::from(h.episodes_timeout));
        add(&c.spinning_total, u64::from(h.episodes_spinning));
        add(&c.episodes_total, h.episodes());
        {
            let mut m = self.monitor();
            if h.episode_return_sum.is_finite() {
                m.episode_return_sum += h.episode_return_sum;
            }
            // Only the last RECENT_EPISODES outcomes (successes first, then the others) can
            // stay in the window; the header's counts are whatever the publisher wrote (u32
            // each), so neither add them in u32 nor loop over all of them.
            let window = RECENT_EPISODES as u64;
            let others =
                (u64::from(h.episodes_collision) + u64::from(h.episodes_timeout)).min(window);
            let successes = u64::from(h.episodes_success).min(window - others);
            let outcomes = std::iter::repeat_n(true, successes as usize)
                .chain(std::iter::repeat_n(false, others as usize));
            for success in outcomes {
                push_recent(&mut m.recent, success);
            }
        }
        let gap = self.record_actor(
            &shm_actor_id(h.actor_index),
            n as u64,
            h.episodes(),
            Some(h.policy_version),
            Some(h.seq),
        );
        self.count_shm_gap(h, gap);
    }

    /// Counts and logs a shared-memory batch that failed validation (its batch number still
    /// counts as seen).
    pub(crate) fn reject_shm(&self, h: &ShmBatchHeader, e: &ValidationError) {
        add(&self.counters.rejected_shm_batches_total, 1);
        warn!(actor_index = h.actor_index, seq = h.seq, error = %e, "rejected shared-memory batch");
        let gap = self.record_actor(&shm_actor_id(h.actor_index), 0, 0, None, Some(h.seq));
        self.count_shm_gap(h, gap);
    }

    fn count_shm_gap(&self, h: &ShmBatchHeader, gap: u64) {
        if gap > 0 {
            add(&self.counters.shm_dropped_batches_total, gap);
            warn!(
                actor_index = h.actor_index,
                seq = h.seq,
                dropped = gap,
                "shared-memory batches were dropped before the ingest took them"
            );
        }
    }

    fn record_grpc_episodes(&self, episodes: &[v1::EpisodeSummary]) {
        if episodes.is_empty() {
            return;
        }
        let c = &self.counters;
        let mut m = self.monitor();
        for e in episodes {
            let outcome = v1::Outcome::try_from(e.outcome).unwrap_or(v1::Outcome::Unspecified);
            match outcome {
                v1::Outcome::Success => add(&c.episodes_success_total, 1),
                v1::Outcome::Collision => add(&c.episodes_collision_total, 1),
                v1::Outcome::Timeout => add(&c.episodes_timeout_total, 1),
                v1::Outcome::Unspecified => {}
            }
            if e.spinning {
                add(&c.spinning_total, 1);
            }
            add(&c.episodes_total, 1);
            m.episode_return_sum += f64::from(e.episode_return);
            push_recent(&mut m.recent, outcome == v1::Outcome::Success);
        }
    }

    /// Updates an actor's entry; returns the number of shared-memory batches missing before
    /// `shm_seq`.
    fn record_actor(
        &self,
        id: &str,
        transitions: u64,
        episodes: u64,
        policy_version: Option<u64>,
        shm_seq: Option<u64>,
    ) -> u64 {
        let mut m = self.monitor();
        if let Some(v) = policy_version {
            m.newest_policy = m.newest_policy.max(v);
        }
        acrnav_ops::limits::make_room(&mut m.actors, MAX_TRACKED_ACTORS, &id.to_owned(), |a| {
            a.last_seen
        });
        let entry = m.actors.entry(id.to_owned()).or_insert(ActorEntry {
            transitions: 0,
            episodes: 0,
            policy_version: 0,
            last_seen: Instant::now(),
            last_shm_seq: None,
        });
        entry.transitions += transitions;
        entry.episodes += episodes;
        if let Some(v) = policy_version {
            entry.policy_version = v;
        }
        entry.last_seen = Instant::now();
        let mut gap = 0;
        if let Some(seq) = shm_seq {
            if let Some(last) = entry.last_shm_seq {
                // A smaller number means the actor restarted: no gap.
                gap = seq.saturating_sub(last.saturating_add(1));
            }
            entry.last_shm_seq = Some(seq);
        }
        gap
    }

    /// Records the insert and sample totals for the rates (called once a second).
    pub(crate) fn tick_rates(&self) {
        let now = Instant::now();
        let inserted = self.inserted_total();
        let sampled = get(&self.counters.sampled_total);
        let mut m = self.monitor();
        m.rates.push_back((now, inserted, sampled));
        while m
            .rates
            .front()
            .is_some_and(|&(t, _, _)| now.duration_since(t) > RATE_WINDOW)
        {
            m.rates.pop_front();
        }
    }

    fn inserted_total(&self) -> u64 {
        get(&self.counters.inserted_grpc_total) + get(&self.counters.inserted_shm_total)
    }

    pub(crate) fn record_checkpoint(&self, record: CheckpointRecord) {
        add(&self.counters.checkpoints_total, 1);
        self.monitor().last_checkpoint = Some(record);
    }

    /// The last checkpoint, if any.
    pub(crate) fn last_checkpoint(&self) -> Option<CheckpointRecord> {
        self.monitor().last_checkpoint.clone()
    }

    /// The last checkpoint's total-inserted count, if any.
    pub(crate) fn last_checkpoint_total(&self) -> Option<u64> {
        self.monitor()
            .last_checkpoint
            .as_ref()
            .map(|c| c.total_inserted)
    }

    pub(crate) fn info(&self) -> v1::ReplayInfo {
        let core = self.core();
        let r = &self.config.rate_limiter;
        v1::ReplayInfo {
            obs_dim: self.config.obs_dim as u32,
            act_dim: self.config.act_dim as u32,
            capacity: core.buffer.capacity() as u64,
            size: core.buffer.len() as u64,
            total_inserted: core.buffer.total_inserted(),
            total_sampled: get(&self.counters.sampled_total),
            bytes_per_transition: core.buffer.bytes_per_transition() as u64,
            samples_per_insert: r.samples_per_insert,
            min_size_to_sample: r.min_size_to_sample as u64,
        }
    }

    /// The `Monitor.GetStats` reply.
    pub(crate) fn stats(&self) -> v1::Stats {
        let (size, capacity, bytes_per_transition, limiter) = {
            let core = self.core();
            (
                core.buffer.len(),
                core.buffer.capacity(),
                core.buffer.bytes_per_transition(),
                core.limiter.clone(),
            )
        };
        let c = &self.counters;
        let mut counters: HashMap<String, f64> = [
            ("inserted_total", self.inserted_total()),
            ("inserted_grpc_total", get(&c.inserted_grpc_total)),
            ("inserted_shm_total", get(&c.inserted_shm_total)),
            (
                "insert_batches_grpc_total",
                get(&c.insert_batches_grpc_total),
            ),
            ("insert_batches_shm_total", get(&c.insert_batches_shm_total)),
            ("sampled_total", get(&c.sampled_total)),
            ("sample_batches_total", get(&c.sample_batches_total)),
            (
                "rejected_batches_total",
                get(&c.rejected_grpc_batches_total) + get(&c.rejected_shm_batches_total),
            ),
            (
                "rejected_grpc_batches_total",
                get(&c.rejected_grpc_batches_total),
            ),
            (
                "rejected_shm_batches_total",
                get(&c.rejected_shm_batches_total),
            ),
            (
                "shm_dropped_batches_total",
                get(&c.shm_dropped_batches_total),
            ),
            (
                "rate_limiter_blocked_total",
                get(&c.rate_limiter_blocked_total),
            ),
            (
                "rate_limiter_insert_blocked_total",
                get(&c.rate_limiter_insert_blocked_total),
            ),
            (
                "rate_limiter_timeouts_total",
                get(&c.rate_limiter_timeouts_total),
            ),
            ("checkpoints_total", get(&c.checkpoints_total)),
            (
                "checkpoint_failures_total",
                get(&c.checkpoint_failures_total),
            ),
            ("episodes_total", get(&c.episodes_total)),
            ("episodes_success_total", get(&c.episodes_success_total)),
            ("episodes_collision_total", get(&c.episodes_collision_total)),
            ("episodes_timeout_total", get(&c.episodes_timeout_total)),
            ("spinning_total", get(&c.spinning_total)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v as f64))
        .collect();

        let state = limiter.state();
        let limiter_label = if limiter.check_sample(size, 1).is_ok() {
            "open"
        } else if size < state.min_size_to_sample || size == 0 {
            "below_min_size"
        } else {
            "waiting_for_inserts"
        };
        let mut gauges: HashMap<String, f64> = [
            ("buffer_size", size as f64),
            ("buffer_capacity", capacity as f64),
            ("restored_transitions", self.restored as f64),
            ("buffer_fill_ratio", size as f64 / capacity as f64),
            ("bytes_per_transition", bytes_per_transition as f64),
            ("rate_limiter_samples_per_insert", state.samples_per_insert),
            (
                "rate_limiter_min_size_to_sample",
                state.min_size_to_sample as f64,
            ),
            ("rate_limiter_diff", state.diff),
            ("rate_limiter_min_diff", state.min_diff),
            ("rate_limiter_max_diff", state.max_diff),
            (
                "rate_limiter_waiting_samplers",
                get(&self.waiting_samplers) as f64,
            ),
            (
                "rate_limiter_waiting_inserters",
                get(&self.waiting_inserters) as f64,
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        let mut labels: HashMap<String, String> = [
            ("listen", self.local_addr.to_string()),
            ("rate_limiter_state", limiter_label.to_owned()),
            (
                "shm",
                if self.config.shm.enabled {
                    self.config.shm.run.clone()
                } else {
                    "off".to_owned()
                },
            ),
            (
                "checkpoint_dir",
                self.config
                    .checkpoint
                    .dir
                    .as_ref()
                    .map_or_else(|| "off".to_owned(), |d| d.display().to_string()),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();

        let m = self.monitor();
        let now = Instant::now();
        let (insert_rate, sample_rate) = match m.rates.front() {
            Some(&(t, inserted, sampled)) if now.duration_since(t) > Duration::from_millis(100) => {
                let dt = now.duration_since(t).as_secs_f64();
                (
                    (self.inserted_total().saturating_sub(inserted)) as f64 / dt,
                    (get(&c.sampled_total).saturating_sub(sampled)) as f64 / dt,
                )
            }
            _ => (0.0, 0.0),
        };
        gauges.insert("insert_rate_per_s".into(), insert_rate);
        gauges.insert("sample_rate_per_s".into(), sample_rate);
        let successes = m.recent.iter().filter(|&&s| s).count();
        gauges.insert(
            "success_rate_recent".into(),
            if m.recent.is_empty() {
                0.0
            } else {
                successes as f64 / m.recent.len() as f64
            },
        );
        gauges.insert("episodes_recent".into(), m.recent.len() as f64);
        let episodes = get(&c.episodes_total);
        gauges.insert(
            "episode_return_mean".into(),
            if episodes == 0 {
                0.0
            } else {
                m.episode_return_sum / episodes as f64
            },
        );
        gauges.insert("actors".into(), m.actors.len() as f64);
        gauges.insert("newest_policy_version".into(), m.newest_policy as f64);
        counters.insert("episode_return_sum_total".into(), m.episode_return_sum);
        if let Some(cp) = &m.last_checkpoint {
            let unix = cp
                .at
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            let age = SystemTime::now()
                .duration_since(cp.at)
                .map_or(0.0, |d| d.as_secs_f64());
            gauges.insert("last_checkpoint_unix_s".into(), unix);
            gauges.insert("last_checkpoint_age_s".into(), age);
            gauges.insert("last_checkpoint_transitions".into(), cp.transitions as f64);
            gauges.insert("last_checkpoint_bytes".into(), cp.bytes as f64);
            gauges.insert("last_checkpoint_seconds".into(), cp.seconds);
            gauges.insert(
                "last_checkpoint_longest_lock_hold_s".into(),
                cp.longest_lock_hold_s,
            );
            gauges.insert("last_checkpoint_lock_holds".into(), cp.lock_holds as f64);
            gauges.insert(
                "last_checkpoint_preempted_holds".into(),
                cp.preempted_holds as f64,
            );
            labels.insert("last_checkpoint_path".into(), cp.path.display().to_string());
        }
        let mut actors: Vec<v1::ActorStatus> = m
            .actors
            .iter()
            .map(|(id, a)| v1::ActorStatus {
                actor_id: id.clone(),
                policy_version: a.policy_version,
                policy_lag: m.newest_policy.saturating_sub(a.policy_version),
                transitions: a.transitions,
                episodes: a.episodes,
                seconds_since_seen: now.duration_since(a.last_seen).as_secs_f64(),
            })
            .collect();
        actors.sort_by(|a, b| a.actor_id.cmp(&b.actor_id));
        v1::Stats {
            component: "replay-server".into(),
            instance: self.config.instance.clone(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            counters,
            gauges,
            labels,
            actors,
        }
    }
}

/// The actor id under which shared-memory batches of actor `index` are counted.
pub fn shm_actor_id(index: u32) -> String {
    format!("actor-{index}")
}

fn push_recent(recent: &mut VecDeque<bool>, success: bool) {
    if recent.len() == RECENT_EPISODES {
        recent.pop_front();
    }
    recent.push_back(success);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The copy's pattern: unlock, then lock again at once. With `yield_to`, a request that
    /// was waiting meanwhile gets the lock first, whatever the scheduling; locking again at
    /// once (`None`) nearly always wins it back before the woken request runs.
    #[test]
    fn the_copy_lets_a_waiting_request_have_the_lock_before_its_next_hold() {
        let config = ServerConfig::default();
        let buffer = ReplayBuffer::new(8, config.obs_dim, config.act_dim).expect("buffer");
        let shared = Shared::new(config, buffer, "127.0.0.1:0".parse().expect("addr"));
        let order = Mutex::new(Vec::new());
        let first_hold = shared.core_for_copy(None);
        std::thread::scope(|s| {
            s.spawn(|| {
                let _core = shared.core();
                order.lock().expect("order").push("request");
            });
            while shared.waiting_for_core.load(Ordering::Relaxed) == 0 {
                std::thread::yield_now();
            }
            drop(first_hold);
            let _next_hold = shared.core_for_copy(Some(Duration::from_secs(60)));
            order.lock().expect("order").push("copy");
        });
        assert_eq!(*order.lock().expect("order"), ["request", "copy"]);
    }
}
