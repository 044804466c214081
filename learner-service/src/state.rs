//! What the learner's threads and services share: counters, the last losses, the actors seen,
//! and what the learner resumed from.

use std::collections::{HashMap, HashSet};
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// Action dimension (v, omega) as the wire formats carry it; defined by the simulator.
pub(crate) const ACT_DIM: u32 = acrnav_learner::agent::ACT_DIM as u32;
/// An actor that reported within this is active: the count is what actors pace by, so a
/// Deployment scaled up or down re-divides the learner's budget within seconds.
pub(crate) const ACTIVE_ACTOR_WINDOW: Duration = Duration::from_secs(10);

/// What `learner.json` holds next to the agent checkpoint.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct LearnerState {
    /// Last published policy version.
    pub policy_version: u64,
    /// Updates done.
    pub updates: u64,
    /// Batches received.
    pub batches: u64,
}

#[derive(Debug, Clone)]
pub(crate) struct ActorSeen {
    pub(crate) policy_version: u64,
    pub(crate) env_steps: u64,
    pub(crate) episodes: u64,
    pub(crate) seen: Instant,
}

/// What a restarted learner found in its checkpoint (reported in monitoring).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Resumed {
    pub(crate) updates: u64,
    pub(crate) policy_version: u64,
    pub(crate) actor_opt_steps: i64,
    pub(crate) critic_opt_steps: i64,
}

#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Losses {
    pub(crate) critic: f64,
    pub(crate) q_mean: f64,
    pub(crate) actor: Option<f64>,
    pub(crate) actor_q: Option<f64>,
    pub(crate) smooth: Option<f64>,
    pub(crate) obstacle: Option<f64>,
    pub(crate) boundary: Option<f64>,
    pub(crate) alpha: Option<f64>,
}

#[derive(Debug, Default)]
pub(crate) struct Shared {
    pub(crate) updates: AtomicU64,
    pub(crate) batches: AtomicU64,
    pub(crate) version: AtomicU64,
    pub(crate) checkpoints: AtomicU64,
    pub(crate) checkpoint_failures: AtomicU64,
    pub(crate) resumed: Mutex<Option<Resumed>>,
    pub(crate) sample_errors: AtomicU64,
    pub(crate) bad_batches: AtomicU64,
    pub(crate) replay_inserted: AtomicU64,
    pub(crate) waiting_ns: AtomicU64,
    pub(crate) losses: Mutex<Losses>,
    pub(crate) rate: Mutex<RateMeter>,
    pub(crate) actors: Mutex<HashMap<String, ActorSeen>>,
    pub(crate) inserters: Mutex<Option<Inserters>>,
}

/// The actor ids the replay-server saw inserting within [`ACTIVE_ACTOR_WINDOW`], as of a poll.
#[derive(Debug)]
pub(crate) struct Inserters {
    pub(crate) at: Instant,
    pub(crate) ids: HashSet<String>,
}

/// The actors the others pace by: those that reported within [`ACTIVE_ACTOR_WINDOW`] and, while
/// the replay-server's view is fresh (polled within the window), that it saw inserting in it
/// too, so that a client reporting made-up ids (with the token) cannot divide the honest
/// actors' budget. Without a fresh view (the replay-server unreachable) the reports alone count.
pub(crate) fn count_active(
    actors: &HashMap<String, ActorSeen>,
    inserters: Option<&Inserters>,
    now: Instant,
) -> usize {
    let fresh = inserters.filter(|i| now.saturating_duration_since(i.at) <= ACTIVE_ACTOR_WINDOW);
    actors
        .iter()
        .filter(|(_, a)| now.saturating_duration_since(a.seen) <= ACTIVE_ACTOR_WINDOW)
        .filter(|(id, _)| fresh.is_none_or(|i| i.ids.contains(*id)))
        .count()
}

/// A rate (updates per second) from a monotone counter, over windows of at least
/// [`RateMeter::WINDOW`]. Invariant: the stamped count never decreases, and a count below the
/// stamp (a reader that loaded it before another reader stamped) reads as no progress, never as
/// an underflow.
#[derive(Debug, Default)]
pub(crate) struct RateMeter {
    rate: f64,
    stamp: Option<(Instant, u64)>,
}

impl RateMeter {
    const WINDOW: Duration = Duration::from_millis(500);

    /// The rate after seeing `count` at `now`.
    pub(crate) fn observe(&mut self, now: Instant, count: u64) -> f64 {
        let Some((t, u)) = self.stamp else {
            self.stamp = Some((now, count));
            return self.rate;
        };
        let dt = now.saturating_duration_since(t);
        if dt >= Self::WINDOW {
            self.rate = count.saturating_sub(u) as f64 / dt.as_secs_f64();
            self.stamp = Some((now, count.max(u)));
        }
        self.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_actors_the_replay_server_saw_inserting_count_while_its_view_is_fresh() {
        let now = Instant::now();
        let seen = |ago: u64| ActorSeen {
            policy_version: 0,
            env_steps: 0,
            episodes: 0,
            seen: now - Duration::from_secs(ago),
        };
        let mut actors = HashMap::new();
        actors.insert("actor-0".to_owned(), seen(1));
        actors.insert("actor-1".to_owned(), seen(2));
        actors.insert("actor-9".to_owned(), seen(30)); // went quiet
        for i in 0..100 {
            actors.insert(format!("made-up-{i}"), seen(0)); // reports, never inserts
        }
        assert_eq!(count_active(&actors, None, now), 102, "reports alone");
        let view = |ago: u64| Inserters {
            at: now - Duration::from_secs(ago),
            ids: ["actor-0", "actor-1", "actor-9"]
                .map(str::to_owned)
                .into_iter()
                .collect(),
        };
        assert_eq!(count_active(&actors, Some(&view(1)), now), 2);
        // A stale view (the replay-server unreachable for longer than the window) is ignored.
        assert_eq!(count_active(&actors, Some(&view(60)), now), 102);
    }

    #[test]
    fn rate_meter_never_underflows_when_readers_race() {
        let t0 = Instant::now();
        let mut m = RateMeter::default();
        assert_eq!(m.observe(t0, 100), 0.0);
        // Within the window: no new rate.
        assert_eq!(m.observe(t0 + Duration::from_millis(100), 150), 0.0);
        let r = m.observe(t0 + Duration::from_secs(1), 200);
        assert!((r - 100.0).abs() < 1e-9, "{r}");
        // A reader that loaded the count before the last stamp: no progress, not 2^64.
        let r = m.observe(t0 + Duration::from_secs(2), 150);
        assert_eq!(r, 0.0);
        // The stamp kept the larger count.
        let r = m.observe(t0 + Duration::from_secs(3), 260);
        assert!((r - 60.0).abs() < 1e-9, "{r}");
        // A clock reading before the stamp is a zero window, not a panic.
        assert!((m.observe(t0, 300) - 60.0).abs() < 1e-9);
    }
}
