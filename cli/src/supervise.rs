//! When `acrnav run` restarts a child that died, and when it gives up: a pure state machine per
//! child, driven by the launcher's monitor loop.
//!
//! Invariant: a child is restarted at most `max_restarts` times in a row; "in a row" ends when a
//! restarted child has stayed up `stable` since its last start. The pause before restart `k` (1,
//! 2, ... in a row) is `FIRST_BACKOFF * 2^(k-1)`, at most `MAX_BACKOFF`, so a crash loop neither
//! spins nor stalls the run for long.

use std::time::Duration;

/// Pause before the first restart in a row.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(500);
/// Longest pause between restarts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(30);

/// What to do about a death.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Start it again after `after`; this is restart `in_a_row` of the current streak.
    Restart {
        /// Pause before the restart.
        after: Duration,
        /// Restarts in a row, this one included.
        in_a_row: u32,
    },
    /// A crash loop: `max_restarts` restarts in a row did not last; end the run.
    GiveUp {
        /// Restarts in a row that were made.
        in_a_row: u32,
    },
}

/// The restart record of one child.
#[derive(Debug, Clone)]
pub struct Restarts {
    max_restarts: u32,
    stable: Duration,
    in_a_row: u32,
    total: u32,
}

impl Restarts {
    /// Up to `max_restarts` restarts in a row; `stable` of uptime ends a streak.
    pub fn new(max_restarts: u32, stable: Duration) -> Self {
        Self {
            max_restarts,
            stable,
            in_a_row: 0,
            total: 0,
        }
    }

    /// The child died after `uptime` since its last start.
    pub fn on_death(&mut self, uptime: Duration) -> Decision {
        if uptime >= self.stable {
            self.in_a_row = 0;
        }
        if self.in_a_row >= self.max_restarts {
            return Decision::GiveUp {
                in_a_row: self.in_a_row,
            };
        }
        self.in_a_row += 1;
        self.total += 1;
        debug_assert!(self.in_a_row <= self.max_restarts);
        let after = FIRST_BACKOFF
            .saturating_mul(1 << (self.in_a_row - 1).min(16))
            .min(MAX_BACKOFF);
        Decision::Restart {
            after,
            in_a_row: self.in_a_row,
        }
    }

    /// Restarts made so far, over the whole run.
    pub fn total(&self) -> u32 {
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STABLE: Duration = Duration::from_secs(60);

    #[test]
    fn a_crash_loop_gives_up_after_max_restarts_with_doubling_pauses() {
        let mut r = Restarts::new(3, STABLE);
        let quick = Duration::from_secs(1);
        let pauses: Vec<Decision> = (0..4).map(|_| r.on_death(quick)).collect();
        assert_eq!(
            pauses,
            vec![
                Decision::Restart {
                    after: FIRST_BACKOFF,
                    in_a_row: 1
                },
                Decision::Restart {
                    after: FIRST_BACKOFF * 2,
                    in_a_row: 2
                },
                Decision::Restart {
                    after: FIRST_BACKOFF * 4,
                    in_a_row: 3
                },
                Decision::GiveUp { in_a_row: 3 },
            ]
        );
        assert_eq!(r.total(), 3);
    }

    #[test]
    fn a_child_that_stayed_up_starts_a_new_streak() {
        let mut r = Restarts::new(2, STABLE);
        for _ in 0..10 {
            assert!(matches!(
                r.on_death(STABLE),
                Decision::Restart { in_a_row: 1, .. }
            ));
        }
        assert_eq!(r.total(), 10);
    }

    #[test]
    fn zero_restarts_ends_on_the_first_death_and_pauses_are_capped() {
        assert_eq!(
            Restarts::new(0, STABLE).on_death(Duration::ZERO),
            Decision::GiveUp { in_a_row: 0 }
        );
        let mut r = Restarts::new(100, STABLE);
        let last = (0..100).map(|_| r.on_death(Duration::ZERO)).last();
        assert_eq!(
            last,
            Some(Decision::Restart {
                after: MAX_BACKOFF,
                in_a_row: 100
            })
        );
    }
}
