//! The rate limiter as a pure state machine: minimum size, the samples-per-insert ratio with
//! its error buffer, insert-side blocking, restore.

use acrnav_replay_server::config::RateLimiterConfig;
use acrnav_replay_server::limiter::{Blocked, RateLimiter};
use rand::{Rng, SeedableRng};

fn cfg(min_size: usize, spi: f64, error_buffer: f64, block_inserts: bool) -> RateLimiterConfig {
    RateLimiterConfig {
        min_size_to_sample: min_size,
        samples_per_insert: spi,
        error_buffer,
        block_inserts,
        timeout_s: 1.0,
    }
}

#[test]
fn sampling_waits_for_the_minimum_size() {
    let mut l = RateLimiter::new(&cfg(10, 0.0, 0.0, false));
    assert_eq!(
        l.check_sample(0, 1),
        Err(Blocked::BelowMinSize {
            size: 0,
            min_size: 10
        })
    );
    l.record_insert(9);
    assert!(matches!(
        l.check_sample(9, 1),
        Err(Blocked::BelowMinSize { size: 9, .. })
    ));
    l.record_insert(1);
    assert_eq!(l.check_sample(10, 1), Ok(()));
    // Without a ratio, any amount of sampling is allowed from then on.
    for _ in 0..1000 {
        l.record_sample(256);
    }
    assert_eq!(l.check_sample(10, 256), Ok(()));
    // An empty buffer never samples, even with min_size 0.
    let l = RateLimiter::new(&cfg(0, 0.0, 0.0, false));
    assert!(l.check_sample(0, 1).is_err());
    assert_eq!(l.check_sample(1, 1), Ok(()));
}

#[test]
fn sampling_beyond_the_ratio_blocks_until_more_inserts() {
    // spi 1, min 10, error buffer 5: min_diff = 10 - 5 = 5.
    let mut l = RateLimiter::new(&cfg(10, 1.0, 5.0, false));
    l.record_insert(10);
    assert_eq!(l.check_sample(10, 5), Ok(()));
    l.record_sample(5);
    let blocked = l.check_sample(10, 1).unwrap_err();
    assert!(
        matches!(blocked, Blocked::TooFewInserts { requested: 1, .. }),
        "{blocked}"
    );
    assert!(
        blocked.to_string().contains("samples_per_insert"),
        "{blocked}"
    );
    l.record_insert(3);
    assert_eq!(l.check_sample(13, 3), Ok(()));
    assert!(l.check_sample(13, 4).is_err());
    l.record_sample(3);
    assert!(l.check_sample(13, 1).is_err());
    let s = l.state();
    assert_eq!(
        (s.diff, s.min_diff, s.max_diff, s.inserted, s.sampled),
        (5.0, 5.0, 15.0, 13, 8)
    );
}

#[test]
fn fractional_ratio() {
    // Two inserts buy one sample.
    let mut l = RateLimiter::new(&cfg(4, 0.5, 0.0, false));
    l.record_insert(4);
    assert!(
        l.check_sample(4, 1).is_err(),
        "at balance, nothing to spare"
    );
    l.record_insert(2);
    assert_eq!(l.check_sample(6, 1), Ok(()));
    assert!(l.check_sample(6, 2).is_err());
}

#[test]
fn inserts_block_only_when_asked() {
    let mut free = RateLimiter::new(&cfg(10, 1.0, 5.0, false));
    free.record_insert(1_000_000);
    assert_eq!(free.check_insert(10, 1000), Ok(()));

    // max_diff = 10 + 5 = 15.
    let mut l = RateLimiter::new(&cfg(10, 1.0, 5.0, true));
    assert_eq!(
        l.check_insert(0, 10),
        Ok(()),
        "below the minimum size inserts never wait"
    );
    l.record_insert(10);
    assert_eq!(l.check_insert(10, 5), Ok(()));
    l.record_insert(5);
    let blocked = l.check_insert(15, 1).unwrap_err();
    assert!(
        matches!(blocked, Blocked::TooFewSamples { requested: 1, .. }),
        "{blocked}"
    );
    l.record_sample(4);
    assert_eq!(l.check_insert(15, 4), Ok(()));
    assert!(l.check_insert(15, 5).is_err());
}

#[test]
fn both_sides_blocking_keeps_the_ratio_within_the_error_buffer() {
    let (min_size, spi, eb) = (100usize, 4.0, 300.0);
    let mut l = RateLimiter::new(&cfg(min_size, spi, eb, true));
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let (mut size, mut inserted, mut sampled) = (0usize, 0u64, 0u64);
    let mut blocked_both = 0;
    for _ in 0..20_000 {
        let insert_n = rng.random_range(1..=32);
        let sample_n = rng.random_range(1..=128);
        let can_insert = l.check_insert(size, insert_n).is_ok();
        let can_sample = l.check_sample(size, sample_n).is_ok();
        if !can_insert && !can_sample {
            blocked_both += 1;
        }
        if can_insert && (rng.random_bool(0.5) || !can_sample) {
            l.record_insert(insert_n);
            size += insert_n;
            inserted += insert_n as u64;
        } else if can_sample {
            l.record_sample(sample_n);
            sampled += sample_n as u64;
        }
        if size >= min_size {
            let diff = spi * inserted as f64 - sampled as f64;
            let offset = spi * min_size as f64;
            assert!(
                (diff - offset).abs() <= eb + spi * 32.0,
                "diff {diff} strays from {offset}"
            );
        }
    }
    assert_eq!(
        blocked_both, 0,
        "2 × error_buffer covers a largest insert and sample: no deadlock"
    );
    assert!(sampled > 100_000, "sampling proceeds ({sampled})");
    let ratio = sampled as f64 / (inserted - min_size as u64) as f64;
    assert!((ratio - spi).abs() < 0.1, "ratio {ratio}");
}

#[test]
fn a_restored_buffer_starts_in_balance() {
    let c = cfg(100, 2.0, 10.0, true);
    let l = RateLimiter::restored(&c, 5000);
    let s = l.state();
    assert_eq!(s.diff, 200.0, "spi × min_size: the centre of the band");
    assert_eq!(l.check_sample(5000, 10), Ok(()));
    assert!(l.check_sample(5000, 11).is_err());
    assert_eq!(l.check_insert(5000, 5), Ok(()));
    assert!(l.check_insert(5000, 6).is_err());
    let small = RateLimiter::restored(&c, 30);
    assert_eq!(small.state().diff, 60.0);
    assert!(
        small.check_sample(30, 1).is_err(),
        "still below the minimum size"
    );
}
