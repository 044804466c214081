//! The learner's gRPC services: `acrnav.v1.Policy` (latest weights, the watch stream, actor
//! reports) and `acrnav.v1.Monitor`.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use acrnav_proto::PolicyId;
use acrnav_proto::lineage::{LINEAGE_LABEL, lineage_label};
use acrnav_proto::v1::monitor_server::Monitor;
use acrnav_proto::v1::policy_server::Policy;
use acrnav_proto::v1::{
    ActorReport, ActorReportAck, ActorStatus, GetPolicyRequest, PolicyWeights, Stats, StatsRequest,
    WatchPolicyRequest,
};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::state::{ActorSeen, Shared, count_active};

/// `acrnav.v1.Policy`: serves what the update thread publishes on `latest`.
#[derive(Debug)]
pub(crate) struct PolicyService {
    pub(crate) latest: watch::Receiver<Option<Arc<PolicyWeights>>>,
    pub(crate) shared: Arc<Shared>,
}

#[tonic::async_trait]
impl Policy for PolicyService {
    async fn get_latest(
        &self,
        _request: Request<GetPolicyRequest>,
    ) -> Result<Response<PolicyWeights>, Status> {
        match self.latest.borrow().clone() {
            Some(w) => Ok(Response::new((*w).clone())),
            None => Err(Status::unavailable("no policy published yet")),
        }
    }

    type WatchStream = ReceiverStream<Result<PolicyWeights, Status>>;

    async fn watch(
        &self,
        request: Request<WatchPolicyRequest>,
    ) -> Result<Response<Self::WatchStream>, Status> {
        let req = request.into_inner();
        let mut rx = self.latest.clone();
        let (tx, out) = mpsc::channel(2);
        tokio::spawn(async move {
            // An actor of another lineage (or of none) gets the latest at once.
            let mut sent = PolicyId {
                lineage: req.lineage,
                version: req.after_version,
            };
            loop {
                let w = rx.borrow_and_update().clone();
                if let Some(w) = w
                    && w.id().supersedes(&sent)
                {
                    sent = w.id();
                    if tx.send(Ok((*w).clone())).await.is_err() {
                        return;
                    }
                }
                if rx.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(out)))
    }

    async fn report(
        &self,
        request: Request<ActorReport>,
    ) -> Result<Response<ActorReportAck>, Status> {
        let r = request.into_inner();
        if r.actor_id.is_empty() || r.actor_id.len() > 128 {
            return Err(Status::invalid_argument(
                "actor_id must be 1 to 128 bytes long",
            ));
        }
        let active = {
            let mut actors = self
                .shared
                .actors
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            // Capped like the replay-server's table: made-up ids cannot grow it without bound.
            acrnav_ops::limits::make_room(
                &mut actors,
                acrnav_ops::limits::MAX_TRACKED_ACTORS,
                &r.actor_id,
                |a| a.seen,
            );
            actors.insert(
                r.actor_id,
                ActorSeen {
                    policy_version: r.policy_version,
                    env_steps: r.env_steps,
                    episodes: r.episodes,
                    seen: Instant::now(),
                },
            );
            let inserters = self
                .shared
                .inserters
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            count_active(&actors, inserters.as_ref(), Instant::now())
        };
        Ok(Response::new(ActorReportAck {
            latest_version: self.shared.version.load(Ordering::Relaxed),
            active_actors: u32::try_from(active).unwrap_or(u32::MAX),
        }))
    }
}

/// `acrnav.v1.Monitor`: the learner's counters, gauges and the actors it heard from.
#[derive(Debug, Clone)]
pub(crate) struct MonitorService {
    pub(crate) shared: Arc<Shared>,
    pub(crate) started: Instant,
    pub(crate) algo: String,
    /// The run folder's lineage, which every policy of this learner carries.
    pub(crate) lineage: u64,
}

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_stats(&self, _request: Request<StatsRequest>) -> Result<Response<Stats>, Status> {
        let s = &self.shared;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64;
        let up = self.started.elapsed().as_secs_f64();
        // The count is read under the meter's lock, so concurrent callers stamp in order.
        let (updates, rate) = {
            let mut meter = s
                .rate
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let updates = s.updates.load(Ordering::Relaxed);
            (updates, meter.observe(Instant::now(), updates))
        };
        let version = s.version.load(Ordering::Relaxed);
        let l = *s.losses.lock().expect("losses");
        let mut gauges: HashMap<String, f64> = [
            ("learner_step", updates as f64),
            ("policy_version", version as f64),
            ("updates_per_s", rate),
            ("loss_critic", l.critic),
            ("q_mean", l.q_mean),
            ("replay_inserted", get(&s.replay_inserted)),
            ("waiting_for_batches_s", get(&s.waiting_ns) * 1e-9),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        if let Some(r) = *s.resumed.lock().expect("resumed") {
            gauges.insert("resumed_updates".into(), r.updates as f64);
            gauges.insert("resumed_policy_version".into(), r.policy_version as f64);
            gauges.insert("resumed_actor_opt_steps".into(), r.actor_opt_steps as f64);
            gauges.insert("resumed_critic_opt_steps".into(), r.critic_opt_steps as f64);
        }
        for (k, v) in [
            ("loss_actor", l.actor),
            ("loss_actor_q", l.actor_q),
            ("loss_acr_smooth", l.smooth),
            ("loss_acr_obstacle", l.obstacle),
            ("loss_acr_boundary", l.boundary),
            ("sac_alpha", l.alpha),
        ] {
            if let Some(v) = v {
                gauges.insert(k.to_owned(), v);
            }
        }
        let counters = [
            ("updates_total", updates as f64),
            ("batches_total", get(&s.batches)),
            ("policy_versions_total", version as f64),
            ("checkpoints_total", get(&s.checkpoints)),
            ("checkpoint_failures_total", get(&s.checkpoint_failures)),
            ("sample_errors_total", get(&s.sample_errors)),
            ("bad_batches_total", get(&s.bad_batches)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        let actors = s
            .actors
            .lock()
            .expect("actors")
            .iter()
            .map(|(id, a)| ActorStatus {
                actor_id: id.clone(),
                policy_version: a.policy_version,
                policy_lag: version.saturating_sub(a.policy_version),
                transitions: a.env_steps,
                episodes: a.episodes,
                seconds_since_seen: a.seen.elapsed().as_secs_f64(),
            })
            .collect();
        Ok(Response::new(Stats {
            component: "learner".into(),
            instance: "learner".into(),
            uptime_s: up,
            counters,
            gauges,
            labels: [
                ("algo".to_owned(), self.algo.clone()),
                (LINEAGE_LABEL.to_owned(), lineage_label(self.lineage)),
            ]
            .into_iter()
            .collect(),
            actors,
        }))
    }
}
