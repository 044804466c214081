//! The server's configuration: a TOML file (unknown keys are errors, every key optional) and
//! the binary's command-line overrides.
//!
//! The defaults are the [`Default`] impls below, written once; `replay-server --print-config`
//! prints them. [`ServerConfig::validate`] names the offending key, e.g.
//! `rate_limiter.timeout_s`.
//!
//! ```toml
//! listen = "127.0.0.1:50051"
//! obs_dim = 44
//! act_dim = 2
//! capacity = 2000000
//!
//! [rate_limiter]
//! min_size_to_sample = 1000
//! samples_per_insert = 0.0     # 0 = off
//!
//! [shm]
//! run = "acrnav"
//! max_actors = 32
//!
//! [checkpoint]
//! dir = "runs/x/replay"
//! every_s = 600.0
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The longest duration a seconds setting may name (~31 years): beyond it `Duration` and
/// `Instant` arithmetic would overflow.
pub const MAX_SECONDS: f64 = 1e9;

/// The largest `checkpoint.copy_kib_per_hold` (1 GiB per hold; beyond it a hold is seconds).
pub const MAX_COPY_KIB_PER_HOLD: usize = 1 << 20;

/// The checkpoint file inside [`CheckpointConfig::dir`].
pub const CHECKPOINT_FILE: &str = "replay.bin";

/// Everything the replay server needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// Address the binary binds (`host:port`; port 0 picks a free one). [`run`](crate::run)
    /// serves on the listener it is given instead.
    pub listen: String,
    /// Name reported in `Stats.instance`.
    pub instance: String,
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action.
    pub act_dim: usize,
    /// Transitions stored (FIFO beyond).
    pub capacity: usize,
    /// Largest accepted insert batch (transitions), gRPC and shared memory alike. 8192: 32 times
    /// a learner batch of 256, and small enough that a full batch of the largest observation the
    /// simulator makes (16 history frames of 40 sectors, 684 floats) fits `max_message_bytes`.
    pub max_insert_batch: usize,
    /// Largest sample batch a client may ask for (8192, for the same reason).
    pub max_sample_batch: usize,
    /// Batches in flight on a `SampleStream` whose request says `prefetch = 0`.
    pub default_prefetch: usize,
    /// Largest `prefetch` a client may ask for.
    pub max_prefetch: usize,
    /// Largest gRPC message received or sent, in bytes.
    pub max_message_bytes: usize,
    /// Seed of the samplers' random generators (each request gets its own stream); none = from
    /// the OS.
    pub seed: Option<u64>,
    /// Seconds the server waits for open streams to finish after a shutdown request.
    pub shutdown_grace_s: f64,
    /// The rate limiter.
    pub rate_limiter: RateLimiterConfig,
    /// Shared-memory ingest.
    pub shm: ShmConfig,
    /// Checkpoints.
    pub checkpoint: CheckpointConfig,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:50051".into(),
            instance: "replay-server".into(),
            obs_dim: 44,
            act_dim: 2,
            capacity: acrnav_replay::DEFAULT_CAPACITY,
            max_insert_batch: 8_192,
            max_sample_batch: 8_192,
            default_prefetch: 4,
            max_prefetch: 64,
            max_message_bytes: acrnav_proto::MAX_MESSAGE_BYTES,
            seed: None,
            shutdown_grace_s: 10.0,
            rate_limiter: RateLimiterConfig::default(),
            shm: ShmConfig::default(),
            checkpoint: CheckpointConfig::default(),
        }
    }
}

/// A Reverb-style `SampleToInsertRatio` rate limiter (see [`RateLimiter`](crate::RateLimiter)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RateLimiterConfig {
    /// Sampling waits until the buffer holds this many transitions.
    pub min_size_to_sample: usize,
    /// Transitions sampled per transition inserted; 0 turns the ratio off (only the minimum
    /// size applies).
    pub samples_per_insert: f64,
    /// Allowed deviation, in sampled transitions, from `samples_per_insert × inserted` (counted
    /// from the minimum size on).
    pub error_buffer: f64,
    /// Make gRPC inserts wait too when they run too far ahead of sampling (shared-memory ingest
    /// never waits: it would only make actors drop batches).
    pub block_inserts: bool,
    /// Longest wait of a `Sample` call without a deadline of its own (then
    /// `RESOURCE_EXHAUSTED`); a shorter gRPC deadline gives `DEADLINE_EXCEEDED`.
    pub timeout_s: f64,
}

impl Default for RateLimiterConfig {
    fn default() -> Self {
        Self {
            min_size_to_sample: 1_000,
            samples_per_insert: 0.0,
            error_buffer: 65_536.0,
            block_inserts: false,
            timeout_s: 30.0,
        }
    }
}

/// The iceoryx2 ingest of `acrnav/{run}/transitions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShmConfig {
    /// Subscribe to the run's transitions service.
    pub enabled: bool,
    /// The run name shared with the actors (and learner).
    pub run: String,
    /// Actor processes the service must fit (see `acrnav_proto::shm::ShmLimits`).
    pub max_actors: usize,
    /// Extra ports on the service beyond the actors.
    pub spare_ports: usize,
    /// Batches buffered per publisher before the oldest is dropped.
    pub transitions_buffer: usize,
    /// Sleep of the ingest thread when nothing arrived, in microseconds.
    pub poll_interval_us: u64,
}

impl Default for ShmConfig {
    fn default() -> Self {
        let limits = acrnav_proto::shm::ShmLimits::default();
        Self {
            enabled: true,
            run: "acrnav".into(),
            max_actors: limits.max_actors,
            spare_ports: limits.spare_ports,
            transitions_buffer: limits.transitions_buffer,
            poll_interval_us: 500,
        }
    }
}

impl ShmConfig {
    /// The iceoryx2 limits these settings describe.
    pub fn limits(&self) -> acrnav_proto::shm::ShmLimits {
        acrnav_proto::shm::ShmLimits {
            max_actors: self.max_actors,
            spare_ports: self.spare_ports,
            transitions_buffer: self.transitions_buffer,
            ..acrnav_proto::shm::ShmLimits::default()
        }
    }
}

/// Checkpoints of the buffer to `<dir>/replay.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckpointConfig {
    /// Where checkpoints go; none = no checkpoints (the `Checkpoint` call fails).
    pub dir: Option<PathBuf>,
    /// Seconds between periodic checkpoints (skipped when nothing was inserted); 0 = off.
    pub every_s: f64,
    /// Checkpoint when shutting down; unset = yes when `dir` is set.
    pub on_exit: Option<bool>,
    /// Restore `<dir>/replay.bin` on start when it exists.
    pub restore: bool,
    /// The `Checkpoint` call starts a new checkpoint at most once per this many seconds after
    /// the last one finished; calls in between wait, and calls that arrive while one waits or
    /// runs are all answered by the next one to start (coalesced). A call when nothing was
    /// inserted since the last checkpoint is answered with it at once. So no client can keep the
    /// disk writing back to back. 0 = no spacing (coalescing still applies).
    pub min_interval_s: f64,
    /// How much nicer (0-19 steps, a nice(2) increment) than the server the thread runs that
    /// writes a checkpoint's copy to disk, once the
    /// copy is complete and the buffer's lock released: on a machine whose cores the inserts,
    /// the samples and the learner already share, the 730 MB write of a full 2e6 buffer then
    /// yields to them instead of competing as an equal. The copy under the lock keeps the
    /// server's priority (a lowered priority there would lengthen every lock hold). 0 = the
    /// server's own priority (the behaviour before the setting).
    pub writer_nice: i32,
    /// Between two holds of the buffer's lock, the checkpoint's copy lets every request that is
    /// waiting for the lock take it first (waiting at most as long as its last hold), instead of
    /// locking again at once, which with a `std` mutex usually wins the lock back before the
    /// woken request runs, so that a request could wait out many holds in a row. false = lock
    /// again at once (the behaviour before the setting).
    pub copy_yields: bool,
    /// KiB of the buffer the checkpoint's copy takes per hold of the buffer's lock (rounded to
    /// whole transitions, at least one); smaller holds mean more of them (each one a lock and,
    /// with `copy_yields`, a yield). Measured on a 2-core machine, 1024 against 4096 moved
    /// neither the holds nor the latency maxima (`results/load-bench-copy-kib-per-hold.md`).
    /// 1 to [`MAX_COPY_KIB_PER_HOLD`]; 4096 (4 MiB) is the value before the setting.
    pub copy_kib_per_hold: usize,
    /// The most MB (10^6 bytes) per second the writer puts to disk, written behind in 8 MiB
    /// chunks (`acrnav_replay::pace`): each chunk's writeback starts as soon as it is written
    /// and the one before it is waited for and dropped from the page cache, so the kernel's
    /// writeback of a 730 MB checkpoint, which runs at normal priority whatever `writer_nice`
    /// says, comes as a steady trickle instead of bursts. 0 = no limit and no write-behind (the
    /// behaviour before the setting).
    pub write_mb_per_s: f64,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        Self {
            dir: None,
            every_s: 0.0,
            on_exit: None,
            restore: true,
            min_interval_s: 2.0,
            writer_nice: 10,
            copy_yields: true,
            copy_kib_per_hold: 4096,
            write_mb_per_s: 0.0,
        }
    }
}

impl CheckpointConfig {
    /// `<dir>/replay.bin`, when a directory is set.
    pub fn path(&self) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(CHECKPOINT_FILE))
    }

    /// The writer's rate in bytes per second, `None` for no limit.
    pub fn write_bytes_per_s(&self) -> Option<f64> {
        (self.write_mb_per_s > 0.0).then_some(self.write_mb_per_s * 1e6)
    }

    /// Bytes the checkpoint's copy takes per hold of the buffer's lock.
    pub fn copy_bytes_per_hold(&self) -> usize {
        self.copy_kib_per_hold << 10
    }

    /// Whether to checkpoint on shutdown.
    pub fn on_exit(&self) -> bool {
        self.on_exit.unwrap_or(self.dir.is_some())
    }
}

/// A configuration that cannot be read or used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for [`ServerConfig`] (syntax, unknown key, wrong type).
    #[error("invalid config file {path}: {source}")]
    Parse {
        /// The file (`<string>` when parsed from a string).
        path: PathBuf,
        /// The parser's error, naming the key.
        source: Box<toml::de::Error>,
    },
    /// A value out of range.
    #[error("invalid config: `{field}` {reason}")]
    Invalid {
        /// The key, dotted (`rate_limiter.timeout_s`).
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

impl ServerConfig {
    /// Parses TOML (unknown keys are errors; missing keys take their defaults). Does not
    /// [`validate`](Self::validate).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::from("<string>"),
            source: Box::new(e),
        })
    }

    /// Reads and parses a TOML file. Does not [`validate`](Self::validate).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"))
    }

    /// Floats of one transition on the wire (observation, action, reward, next observation, two
    /// flags).
    fn wire_floats(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 3
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("obs_dim", self.obs_dim),
            ("act_dim", self.act_dim),
            ("capacity", self.capacity),
            ("max_insert_batch", self.max_insert_batch),
            ("max_sample_batch", self.max_sample_batch),
            ("default_prefetch", self.default_prefetch),
            ("max_prefetch", self.max_prefetch),
        ] {
            if value == 0 {
                return Err(invalid(field, "must be greater than zero"));
            }
        }
        if self.obs_dim > u32::MAX as usize || self.act_dim > u32::MAX as usize {
            return Err(invalid("obs_dim", "dimensions must fit in 32 bits"));
        }
        if self.default_prefetch > self.max_prefetch {
            return Err(invalid(
                "default_prefetch",
                format!(
                    "is {}, more than max_prefetch = {}",
                    self.default_prefetch, self.max_prefetch
                ),
            ));
        }
        if self.max_message_bytes < 1 << 16 {
            return Err(invalid("max_message_bytes", "must be at least 65536"));
        }
        // A full batch must fit in one message (4 bytes per float plus framing).
        for (field, batch) in [
            ("max_insert_batch", self.max_insert_batch),
            ("max_sample_batch", self.max_sample_batch),
        ] {
            let bytes = batch.saturating_mul(self.wire_floats() * 4 + 16);
            if bytes > self.max_message_bytes {
                return Err(invalid(
                    field,
                    format!(
                        "is {batch}: such a batch takes about {bytes} bytes, more than \
                         max_message_bytes = {}",
                        self.max_message_bytes
                    ),
                ));
            }
        }
        if !(self.shutdown_grace_s.is_finite()
            && (0.0..=MAX_SECONDS).contains(&self.shutdown_grace_s))
        {
            return Err(invalid(
                "shutdown_grace_s",
                "must be a number of seconds from 0 to 1e9",
            ));
        }
        self.validate_rate_limiter()?;
        self.validate_shm()?;
        self.validate_checkpoint()
    }

    fn validate_rate_limiter(&self) -> Result<(), ConfigError> {
        let r = &self.rate_limiter;
        if r.min_size_to_sample > self.capacity {
            return Err(invalid(
                "rate_limiter.min_size_to_sample",
                format!(
                    "is {}, more than capacity = {}: sampling would never start",
                    r.min_size_to_sample, self.capacity
                ),
            ));
        }
        if !(r.samples_per_insert.is_finite() && r.samples_per_insert >= 0.0) {
            return Err(invalid(
                "rate_limiter.samples_per_insert",
                "must be a finite number >= 0",
            ));
        }
        if !(r.error_buffer.is_finite() && r.error_buffer >= 0.0) {
            return Err(invalid(
                "rate_limiter.error_buffer",
                "must be a finite number >= 0",
            ));
        }
        if !(r.timeout_s.is_finite() && r.timeout_s > 0.0 && r.timeout_s <= MAX_SECONDS) {
            return Err(invalid(
                "rate_limiter.timeout_s",
                "must be a number of seconds > 0 and at most 1e9",
            ));
        }
        if r.block_inserts && r.samples_per_insert > 0.0 {
            // Both sides waiting at once is a deadlock unless the band fits a largest sample
            // plus a largest insert.
            let needed =
                self.max_sample_batch as f64 + self.max_insert_batch as f64 * r.samples_per_insert;
            if 2.0 * r.error_buffer < needed {
                return Err(invalid(
                    "rate_limiter.error_buffer",
                    format!(
                        "is {}: with block_inserts it must be at least (max_sample_batch + \
                         max_insert_batch × samples_per_insert) / 2 = {}, or sampling and \
                         inserting can wait on each other forever",
                        r.error_buffer,
                        needed / 2.0
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_shm(&self) -> Result<(), ConfigError> {
        let s = &self.shm;
        if !s.enabled {
            return Ok(());
        }
        if s.run.is_empty() || s.run.len() > 64 {
            return Err(invalid("shm.run", "must be 1 to 64 characters"));
        }
        if !s
            .run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(invalid(
                "shm.run",
                format!(
                    "`{}` may only hold ASCII letters, digits, `-`, `_` and `.`",
                    s.run
                ),
            ));
        }
        if s.poll_interval_us == 0 || s.poll_interval_us > 1_000_000 {
            return Err(invalid(
                "shm.poll_interval_us",
                "must be between 1 and 1000000",
            ));
        }
        s.limits().validate().map_err(|e| match e {
            acrnav_proto::shm::ShmError::Limits { field, reason } => ConfigError::Invalid {
                field: match field {
                    "transitions_buffer" => "shm.transitions_buffer",
                    _ => "shm.max_actors",
                },
                reason,
            },
            other => invalid("shm", other.to_string()),
        })
    }

    fn validate_checkpoint(&self) -> Result<(), ConfigError> {
        let c = &self.checkpoint;
        if !(c.every_s.is_finite() && (0.0..=MAX_SECONDS).contains(&c.every_s)) {
            return Err(invalid(
                "checkpoint.every_s",
                "must be a number of seconds from 0 to 1e9",
            ));
        }
        if !(c.min_interval_s.is_finite() && (0.0..=MAX_SECONDS).contains(&c.min_interval_s)) {
            return Err(invalid(
                "checkpoint.min_interval_s",
                "must be a number of seconds from 0 to 1e9",
            ));
        }
        if !(0..=19).contains(&c.writer_nice) {
            return Err(invalid(
                "checkpoint.writer_nice",
                "must be a nice value from 0 (the server's priority) to 19",
            ));
        }
        if !(1..=MAX_COPY_KIB_PER_HOLD).contains(&c.copy_kib_per_hold) {
            return Err(invalid(
                "checkpoint.copy_kib_per_hold",
                format!("must be from 1 to {MAX_COPY_KIB_PER_HOLD} KiB"),
            ));
        }
        if !(c.write_mb_per_s.is_finite() && c.write_mb_per_s >= 0.0) {
            return Err(invalid(
                "checkpoint.write_mb_per_s",
                "must be a rate in MB/s, 0 (no limit) or more",
            ));
        }
        if c.dir.is_none() {
            if c.every_s > 0.0 {
                return Err(invalid("checkpoint.every_s", "needs checkpoint.dir"));
            }
            if c.on_exit == Some(true) {
                return Err(invalid("checkpoint.on_exit", "needs checkpoint.dir"));
            }
        }
        Ok(())
    }
}
