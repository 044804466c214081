//! A Reverb-style `SampleToInsertRatio` rate limiter, as a pure state machine (no clock, no
//! locks): the server asks it before every sample and (with `block_inserts`) every insert, and
//! waits when it says no.
//!
//! With `spi = samples_per_insert` (transitions sampled per transition inserted),
//! `offset = spi × min_size_to_sample` and the running `diff = spi × inserted − sampled`:
//! - sampling `n` is allowed when the buffer holds at least `min_size_to_sample` transitions and
//!   (`spi = 0` or) `diff − n ≥ offset − error_buffer`;
//! - inserting `n` (checked only with `block_inserts`) is allowed while the buffer is below the
//!   minimum size, or when `diff + spi × n ≤ offset + error_buffer`.
//!
//! So once the minimum size is reached, sampling proceeds at `spi` sampled per inserted
//! transition, give or take `error_buffer`, exactly as Reverb's `SampleToInsertRatio(spi,
//! min_size_to_sample, error_buffer)`.

use crate::config::RateLimiterConfig;

/// Why a sample or insert has to wait.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Blocked {
    /// The buffer holds fewer than `min_size_to_sample` transitions.
    BelowMinSize {
        /// Transitions stored.
        size: usize,
        /// The configured minimum.
        min_size: usize,
    },
    /// Sampling would fall below the ratio band: more inserts are needed.
    TooFewInserts {
        /// `diff` now.
        diff: f64,
        /// The lowest `diff` allowed after the sample.
        min_diff: f64,
        /// The sample's size.
        requested: usize,
    },
    /// Inserting would rise above the ratio band: more samples are needed.
    TooFewSamples {
        /// `diff` now.
        diff: f64,
        /// The highest `diff` allowed after the insert.
        max_diff: f64,
        /// The insert's size.
        requested: usize,
    },
}

impl std::fmt::Display for Blocked {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::BelowMinSize { size, min_size } => write!(
                f,
                "the buffer holds {size} transitions, fewer than min_size_to_sample = {min_size}"
            ),
            Self::TooFewInserts {
                diff,
                min_diff,
                requested,
            } => write!(
                f,
                "sampling {requested} would exceed samples_per_insert (diff {diff:.1} - \
                 {requested} < min_diff {min_diff:.1}); waiting for inserts"
            ),
            Self::TooFewSamples {
                diff,
                max_diff,
                requested,
            } => write!(
                f,
                "inserting {requested} would run too far ahead of sampling (diff {diff:.1} > \
                 max_diff {max_diff:.1}); waiting for samples"
            ),
        }
    }
}

/// The limiter's numbers, for monitoring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimiterState {
    /// `spi × inserted − sampled`, counted since start (or restore).
    pub diff: f64,
    /// Lowest `diff` sampling may leave.
    pub min_diff: f64,
    /// Highest `diff` inserting may leave (with `block_inserts`).
    pub max_diff: f64,
    /// Configured ratio (0 = off).
    pub samples_per_insert: f64,
    /// Configured minimum size.
    pub min_size_to_sample: usize,
    /// Transitions inserted through the limiter.
    pub inserted: u64,
    /// Transitions sampled through the limiter.
    pub sampled: u64,
}

/// The rate limiter; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct RateLimiter {
    min_size: usize,
    spi: f64,
    min_diff: f64,
    max_diff: f64,
    block_inserts: bool,
    diff: f64,
    inserted: u64,
    sampled: u64,
}

impl RateLimiter {
    /// A limiter for an empty buffer.
    pub fn new(cfg: &RateLimiterConfig) -> Self {
        let spi = cfg.samples_per_insert;
        let offset = spi * cfg.min_size_to_sample as f64;
        Self {
            min_size: cfg.min_size_to_sample,
            spi,
            min_diff: offset - cfg.error_buffer,
            max_diff: offset + cfg.error_buffer,
            block_inserts: cfg.block_inserts,
            diff: 0.0,
            inserted: 0,
            sampled: 0,
        }
    }

    /// A limiter for a buffer restored with `size` transitions: as if those had just been
    /// inserted and sampled in balance (`diff = spi × min(size, min_size_to_sample)`), so a
    /// restart neither stalls sampling nor lets it run ahead.
    pub fn restored(cfg: &RateLimiterConfig, size: usize) -> Self {
        let mut limiter = Self::new(cfg);
        limiter.diff = limiter.spi * size.min(limiter.min_size) as f64;
        limiter
    }

    /// Whether the ratio is on (`samples_per_insert > 0`).
    pub fn ratio_enabled(&self) -> bool {
        self.spi > 0.0
    }

    /// Whether sampling `n` transitions from a buffer of `size` is allowed now.
    pub fn check_sample(&self, size: usize, n: usize) -> Result<(), Blocked> {
        if size < self.min_size || size == 0 {
            return Err(Blocked::BelowMinSize {
                size,
                min_size: self.min_size,
            });
        }
        if self.ratio_enabled() && self.diff - (n as f64) < self.min_diff {
            return Err(Blocked::TooFewInserts {
                diff: self.diff,
                min_diff: self.min_diff,
                requested: n,
            });
        }
        Ok(())
    }

    /// Whether inserting `n` transitions into a buffer of `size` is allowed now (always, unless
    /// `block_inserts` and the ratio are on).
    pub fn check_insert(&self, size: usize, n: usize) -> Result<(), Blocked> {
        if !self.block_inserts || !self.ratio_enabled() || size < self.min_size {
            return Ok(());
        }
        if self.diff + self.spi * n as f64 > self.max_diff {
            return Err(Blocked::TooFewSamples {
                diff: self.diff,
                max_diff: self.max_diff,
                requested: n,
            });
        }
        Ok(())
    }

    /// Accounts for `n` inserted transitions.
    pub fn record_insert(&mut self, n: usize) {
        self.inserted += n as u64;
        self.diff += self.spi * n as f64;
    }

    /// Accounts for `n` sampled transitions.
    pub fn record_sample(&mut self, n: usize) {
        self.sampled += n as u64;
        if self.ratio_enabled() {
            self.diff -= n as f64;
        }
    }

    /// The numbers, for monitoring.
    pub fn state(&self) -> LimiterState {
        LimiterState {
            diff: self.diff,
            min_diff: self.min_diff,
            max_diff: self.max_diff,
            samples_per_insert: self.spi,
            min_size_to_sample: self.min_size,
            inserted: self.inserted,
            sampled: self.sampled,
        }
    }
}
