//! The collection thread: policy swaps (iceoryx2 or the gRPC slot), pacing by the learner's
//! update count ([`Pace`]), stepping the [`Collector`], and handing full batches to the sink
//! (the iceoryx2 publisher, or the gRPC insert stream's channel).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use acrnav_learner::PolicyNet;
use acrnav_learner::rollout::NStep;
use acrnav_learner::train::Transport;
use acrnav_proto::lineage::lineage_label;
use acrnav_proto::shm::{BatchInfo, ShmLimits, ShmPolicySubscriber, ShmTransitionPublisher};
use acrnav_proto::v1::{EpisodeSummary, Outcome as PbOutcome, TransitionBatch};
use acrnav_sim::{EnvConfig, Outcome, Scenario};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tracing::warn;

use crate::collector::{ACT_DIM, Collector, PendingBatch};
use crate::error::{ActorError, learner};
use crate::grpc::{Incoming, PolicySlot};
use crate::stats::WorkerStats;

/// The update-to-data ratio enforced at the actor.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pace {
    pub(crate) warmup: u64,
    pub(crate) updates_per_step: f64,
    pub(crate) actors: u64,
    pub(crate) max_ahead: u64,
}

impl Pace {
    /// Environment steps this actor may have taken once the learner has done `learner_step`
    /// updates, with `active` actors sharing the budget (0 = unknown: `distributed.actors`).
    pub(crate) fn allowed(&self, learner_step: u64, active: u64) -> u64 {
        if self.updates_per_step <= 0.0 {
            return u64::MAX;
        }
        let actors = if active > 0 { active } else { self.actors };
        let paid = (learner_step as f64 / (self.updates_per_step * actors as f64)) as u64;
        self.warmup / actors + paid + self.max_ahead
    }

    /// The environment steps to leave out of the pacing from a swap to a policy of a new
    /// lineage on: a learner that started without its run folder counts its updates from 0, so
    /// the steps taken for the lost one would keep this actor waiting until the new learner had
    /// done as many updates, on old transitions only (for good, with the replay-server's rate
    /// limiter on). All steps but those the new learner's `learner_step` updates paid for are
    /// left out: the actor may again run `max_ahead` steps ahead, as at any time.
    pub(crate) fn rebased(&self, env_steps: u64, learner_step: u64, active: u64) -> u64 {
        let paid = self
            .allowed(learner_step, active)
            .saturating_sub(self.max_ahead);
        env_steps.saturating_sub(paid)
    }
}

/// Everything the collection thread runs with.
pub(crate) struct LoopArgs {
    pub(crate) run: String,
    pub(crate) actor_index: u32,
    pub(crate) actor_id: String,
    pub(crate) transport: Transport,
    pub(crate) limits: ShmLimits,
    pub(crate) scenario: Arc<Scenario>,
    pub(crate) env_cfg: Arc<EnvConfig>,
    pub(crate) envs: usize,
    pub(crate) seed: u64,
    pub(crate) noise: f32,
    pub(crate) returns: NStep,
    pub(crate) batch_transitions: usize,
    pub(crate) obs_dim: usize,
    pub(crate) pace: Pace,
    pub(crate) max_env_steps: u64,
    pub(crate) stats: Arc<WorkerStats>,
    pub(crate) stop: CancellationToken,
    pub(crate) slot: Arc<PolicySlot>,
    pub(crate) batch_tx: Option<mpsc::Sender<TransitionBatch>>,
}

enum Sink {
    Shm(ShmTransitionPublisher),
    Grpc(mpsc::Sender<TransitionBatch>),
}

/// The collection thread's body: until `stop` or `max_env_steps`, then the last partial batch.
pub(crate) fn collection_loop(a: &LoopArgs) -> Result<(), ActorError> {
    let mut collector = Collector::new(
        a.scenario.clone(),
        a.env_cfg.clone(),
        a.envs,
        a.seed,
        a.noise,
        a.returns,
    )
    .map_err(learner("creating the environments"))?;
    if collector.obs_dim() != a.obs_dim {
        return Err(ActorError::Config(format!(
            "the scenario gives {}-float observations, the config {}",
            collector.obs_dim(),
            a.obs_dim
        )));
    }
    // Room for one vector step beyond the batch size.
    let max_batch = a.batch_transitions + collector.max_transitions_per_step();
    let (mut sink, shm_policy) = match a.transport {
        Transport::Grpc => (Sink::Grpc(a.batch_tx.clone().expect("gRPC sender")), None),
        _ => {
            let publisher = ShmTransitionPublisher::new(
                &a.run,
                a.actor_index,
                max_batch,
                a.obs_dim,
                ACT_DIM,
                &a.limits,
            )
            .map_err(|source| ActorError::Shm {
                what: "transitions",
                source,
            })?;
            let policy =
                ShmPolicySubscriber::new(&a.run, &format!("{}-policy", a.actor_id), &a.limits)
                    .map_err(|source| ActorError::Shm {
                        what: "policy",
                        source,
                    })?;
            (Sink::Shm(publisher), Some(policy))
        }
    };
    let mut policy: Option<PolicyNet> = None;
    // Steps taken for an earlier lineage, left out of the pacing (`Pace::rebased`).
    let mut paced_from = 0u64;
    let mut seq = 0u64;
    let mut last_policy_poll = Instant::now() - Duration::from_secs(1);
    while !a.stop.is_cancelled() {
        // New policy?
        let incoming = match &shm_policy {
            Some(sub) if last_policy_poll.elapsed() >= Duration::from_millis(5) => {
                last_policy_poll = Instant::now();
                match sub.latest() {
                    Ok(p) => p.map(|(h, bytes)| Incoming {
                        id: h.id(),
                        learner_step: h.learner_step,
                        bytes,
                    }),
                    Err(e) => {
                        warn!(error = %e, "reading the policy service failed");
                        None
                    }
                }
            }
            Some(_) => None,
            None => a.slot.latest.lock().expect("slot").take(),
        };
        let held = a.stats.policy_id();
        if let Some(Incoming {
            id,
            learner_step: step,
            bytes,
        }) = incoming
            && id.supersedes(&held)
        {
            let version = id.version;
            {
                match PolicyNet::from_bytes(&bytes, &format!("policy v{version}")).and_then(|p| {
                    if p.layout().obs_dim() == a.obs_dim {
                        Ok(p)
                    } else {
                        Err(acrnav_learner::LearnerError::Input(format!(
                            "policy v{version} expects {}-float observations, this actor has {}",
                            p.layout().obs_dim(),
                            a.obs_dim
                        )))
                    }
                }) {
                    Ok(p) => {
                        policy = Some(p);
                        if held.lineage != 0 && id.lineage != held.lineage {
                            paced_from = a.pace.rebased(
                                collector.env_steps(),
                                step,
                                a.stats.active_actors.load(Ordering::Relaxed),
                            );
                            warn!(
                                held = %lineage_label(held.lineage),
                                new = %lineage_label(id.lineage),
                                version,
                                "the learner started a new lineage (its run folder was lost or replaced): following it"
                            );
                        }
                        a.stats.policy_lineage.store(id.lineage, Ordering::Relaxed);
                        a.stats.policy_version.store(version, Ordering::Relaxed);
                        a.stats.learner_step.store(step, Ordering::Relaxed);
                        a.stats.policy_updates.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        a.stats.bad_policies.fetch_add(1, Ordering::Relaxed);
                        warn!(error = %e, "refused a policy");
                    }
                }
            }
        }
        // Pacing.
        let learner_step = a.stats.learner_step.load(Ordering::Relaxed);
        let active = a.stats.active_actors.load(Ordering::Relaxed);
        if collector.env_steps() - paced_from >= a.pace.allowed(learner_step, active) {
            a.stats.paced_waits.fetch_add(1, Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        if a.max_env_steps > 0 && collector.env_steps() >= a.max_env_steps {
            break;
        }
        collector
            .step(policy.as_ref())
            .map_err(learner("stepping the environments"))?;
        a.stats
            .env_steps
            .store(collector.env_steps(), Ordering::Relaxed);
        if collector.pending.len() >= a.batch_transitions {
            send(&mut sink, &mut collector.pending, a, &mut seq)?;
        }
    }
    if !collector.pending.is_empty() {
        send(&mut sink, &mut collector.pending, a, &mut seq)?;
    }
    Ok(())
}

fn send(
    sink: &mut Sink,
    b: &mut PendingBatch,
    a: &LoopArgs,
    seq: &mut u64,
) -> Result<(), ActorError> {
    let count = b.len() as u64;
    let version = a.stats.policy_version.load(Ordering::Relaxed);
    for e in &b.episodes {
        a.stats.record_episode(e.outcome, e.spinning);
    }
    a.stats.sent.fetch_add(count, Ordering::Relaxed);
    a.stats.batches.fetch_add(1, Ordering::Relaxed);
    match sink {
        Sink::Shm(p) => {
            let mut info = BatchInfo {
                policy_version: version,
                ..BatchInfo::default()
            };
            for e in &b.episodes {
                match e.outcome {
                    Outcome::Success => info.episodes_success += 1,
                    Outcome::Collision => info.episodes_collision += 1,
                    _ => info.episodes_timeout += 1,
                }
                info.episodes_spinning += u32::from(e.spinning);
                info.episode_return_sum += f64::from(e.episode_return);
            }
            match p.publish_transitions(&b.transitions.view(), &info) {
                Ok(_) => {
                    a.stats.acked.fetch_add(count, Ordering::Relaxed);
                }
                Err(e) => {
                    a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                    warn!(error = %e, "publishing a batch failed");
                }
            }
        }
        Sink::Grpc(tx) => {
            let msg = TransitionBatch {
                obs_dim: a.obs_dim as u32,
                act_dim: ACT_DIM as u32,
                count: count as u32,
                obs: std::mem::take(&mut b.transitions.obs),
                actions: std::mem::take(&mut b.transitions.actions),
                rewards: std::mem::take(&mut b.transitions.rewards),
                next_obs: std::mem::take(&mut b.transitions.next_obs),
                terminated: std::mem::take(&mut b.transitions.terminated),
                truncated: std::mem::take(&mut b.transitions.truncated),
                actor_id: a.actor_id.clone(),
                policy_version: version,
                seq: *seq,
                episodes: b
                    .episodes
                    .iter()
                    .map(|e| EpisodeSummary {
                        outcome: match e.outcome {
                            Outcome::Success => PbOutcome::Success,
                            Outcome::Collision => PbOutcome::Collision,
                            _ => PbOutcome::Timeout,
                        } as i32,
                        episode_return: e.episode_return,
                        length: e.length,
                        spinning: e.spinning,
                    })
                    .collect(),
            };
            // Backpressure: wait while the stream is full, but give up when stopping.
            let mut msg = Some(msg);
            while let Some(m) = msg.take() {
                match tx.try_send(m) {
                    Ok(()) => {}
                    Err(mpsc::error::TrySendError::Full(m)) => {
                        if a.stop.is_cancelled() {
                            a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(1));
                        msg = Some(m);
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => {
                        a.stats.dropped.fetch_add(count, Ordering::Relaxed);
                        return Err(ActorError::Task {
                            what: "the gRPC insert stream",
                            reason: "it stopped before the collection".into(),
                        });
                    }
                }
            }
        }
    }
    *seq += 1;
    b.clear();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pace_allows_warmup_then_follows_the_learner() {
        let p = Pace {
            warmup: 10_000,
            updates_per_step: 0.5,
            actors: 2,
            max_ahead: 100,
        };
        assert_eq!(p.allowed(0, 0), 5_100);
        // 1000 updates pay for 2000 env steps, 1000 per actor.
        assert_eq!(p.allowed(1_000, 0), 6_100);
        // Four actors reported active (a Deployment scaled up): the budget is re-divided.
        assert_eq!(p.allowed(1_000, 4), 2_500 + 500 + 100);
        let off = Pace {
            updates_per_step: 0.0,
            ..p
        };
        assert_eq!(off.allowed(0, 0), u64::MAX);
        assert_eq!(off.rebased(50_000, 0, 0), 0);
    }

    #[test]
    fn a_new_lineage_lets_the_actor_run_ahead_of_the_new_learner_again() {
        let p = Pace {
            warmup: 10_000,
            updates_per_step: 0.5,
            actors: 2,
            max_ahead: 100,
        };
        // The lost learner had paid for 50 000 steps of this actor; the new one has done 100
        // updates (100 steps' worth). Counted as before, the actor would wait for 44 900.
        let env_steps = 50_000;
        assert!(env_steps >= p.allowed(100, 0));
        let from = p.rebased(env_steps, 100, 0);
        assert_eq!(env_steps - from, p.allowed(100, 0) - p.max_ahead);
        assert!(env_steps - from < p.allowed(100, 0), "the actor may step");
        // It waits again once it is max_ahead steps ahead of the new learner.
        assert_eq!(env_steps + p.max_ahead - from, p.allowed(100, 0));
        // An actor behind the new learner loses nothing.
        assert_eq!(p.rebased(10, 100, 0), 0);
    }
}
