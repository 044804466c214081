//! One actor's counters ([`WorkerStats`]) and its `acrnav.v1.Monitor` service.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use acrnav_proto::PolicyId;
use acrnav_proto::lineage::{LINEAGE_LABEL, lineage_label};
use acrnav_proto::v1::monitor_server::Monitor;
use acrnav_proto::v1::{Stats, StatsRequest};
use acrnav_sim::Outcome;

/// Counters of one actor, shared between its threads and its monitoring server.
#[derive(Debug, Default)]
pub struct WorkerStats {
    /// Environment steps.
    pub env_steps: AtomicU64,
    /// Episodes finished.
    pub episodes: AtomicU64,
    /// Transitions handed to the transport.
    pub sent: AtomicU64,
    /// Batches handed to the transport.
    pub batches: AtomicU64,
    /// Transitions the replay-server acknowledged (gRPC) or that were published (shm).
    pub acked: AtomicU64,
    /// Transitions that could not be delivered.
    pub dropped: AtomicU64,
    /// Policy versions swapped in.
    pub policy_updates: AtomicU64,
    /// Policy messages refused (bad bytes or dimensions).
    pub bad_policies: AtomicU64,
    /// Current policy version (0 = random actions).
    pub policy_version: AtomicU64,
    /// The lineage of the current policy (0 = none: random actions).
    pub policy_lineage: AtomicU64,
    /// Learner updates at the current policy.
    pub learner_step: AtomicU64,
    /// Reconnections of the gRPC streams.
    pub reconnects: AtomicU64,
    /// Times the pacing made the actor wait for the learner.
    pub paced_waits: AtomicU64,
    /// Actors active in the run as the learner counts them (0 = not heard yet).
    pub active_actors: AtomicU64,
    /// Episodes ended at the goal.
    pub success: AtomicU64,
    /// Episodes ended in a collision.
    pub collision: AtomicU64,
    /// Episodes cut by the time limit.
    pub timeout: AtomicU64,
    /// Episodes flagged as spinning in place.
    pub spinning: AtomicU64,
    recent: Mutex<VecDeque<bool>>,
}

impl WorkerStats {
    /// The policy held (written by the collection thread only).
    pub(crate) fn policy_id(&self) -> PolicyId {
        PolicyId {
            lineage: self.policy_lineage.load(Ordering::Relaxed),
            version: self.policy_version.load(Ordering::Relaxed),
        }
    }

    pub(crate) fn record_episode(&self, outcome: Outcome, spinning: bool) {
        self.episodes.fetch_add(1, Ordering::Relaxed);
        match outcome {
            Outcome::Success => &self.success,
            Outcome::Collision => &self.collision,
            _ => &self.timeout,
        }
        .fetch_add(1, Ordering::Relaxed);
        if spinning {
            self.spinning.fetch_add(1, Ordering::Relaxed);
        }
        let mut r = self.recent.lock().expect("stats lock");
        r.push_back(outcome == Outcome::Success);
        if r.len() > 100 {
            r.pop_front();
        }
    }

    /// Success rate over the last 100 episodes (0 before any).
    pub fn recent_success(&self) -> f64 {
        let r = self.recent.lock().expect("stats lock");
        if r.is_empty() {
            return 0.0;
        }
        r.iter().filter(|s| **s).count() as f64 / r.len() as f64
    }
}

/// `acrnav.v1.Monitor` of an actor: its counters and gauges.
#[derive(Debug, Clone)]
pub(crate) struct MonitorService {
    pub(crate) stats: Arc<WorkerStats>,
    pub(crate) started: Instant,
    pub(crate) instance: String,
    pub(crate) transport: String,
    pub(crate) algo: String,
}

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_stats(
        &self,
        _request: tonic::Request<StatsRequest>,
    ) -> Result<tonic::Response<Stats>, tonic::Status> {
        let s = &self.stats;
        let up = self.started.elapsed().as_secs_f64();
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64;
        let counters = [
            ("env_steps_total", get(&s.env_steps)),
            ("episodes_total", get(&s.episodes)),
            ("transitions_sent_total", get(&s.sent)),
            ("batches_sent_total", get(&s.batches)),
            ("transitions_acked_total", get(&s.acked)),
            ("dropped_transitions_total", get(&s.dropped)),
            ("policy_updates_total", get(&s.policy_updates)),
            ("bad_policies_total", get(&s.bad_policies)),
            ("reconnects_total", get(&s.reconnects)),
            ("paced_waits_total", get(&s.paced_waits)),
            ("episodes_success_total", get(&s.success)),
            ("episodes_collision_total", get(&s.collision)),
            ("episodes_timeout_total", get(&s.timeout)),
            ("spinning_total", get(&s.spinning)),
        ];
        let gauges = [
            ("policy_version", get(&s.policy_version)),
            ("learner_step", get(&s.learner_step)),
            ("active_actors", get(&s.active_actors)),
            ("success_rate_recent", s.recent_success()),
            ("env_steps_per_s", get(&s.env_steps) / up.max(1e-9)),
        ];
        Ok(tonic::Response::new(Stats {
            component: "actor-worker".into(),
            instance: self.instance.clone(),
            uptime_s: up,
            counters: counters
                .iter()
                .map(|(k, v)| ((*k).to_owned(), *v))
                .collect(),
            gauges: gauges.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect(),
            labels: [
                ("transport".to_owned(), self.transport.clone()),
                ("algo".to_owned(), self.algo.clone()),
                (
                    LINEAGE_LABEL.to_owned(),
                    lineage_label(s.policy_lineage.load(Ordering::Relaxed)),
                ),
            ]
            .into_iter()
            .collect(),
            actors: Vec::new(),
        }))
    }
}
