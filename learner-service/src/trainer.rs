//! The update thread: batches from the sampler in, updates, policies published (a watch channel
//! for the gRPC streams, iceoryx2 for this host), metrics logged, checkpoints written.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use acrnav_learner::fsio;
use acrnav_learner::train::TrainConfig;
use acrnav_learner::{Agent, TensorBatch, UpdateStats};
use acrnav_proto::shm::{ShmLimits, ShmPolicyHeader, ShmPolicyPublisher};
use acrnav_proto::v1::{PolicyWeights, SampledBatch};
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tracing::{debug, warn};

use crate::checkpoint::{LEARNER_STATE, checkpoint_dir};
use crate::error::{LearnerServiceError, learner};
use crate::state::{ACT_DIM, LearnerState, Shared};
use crate::versions::Versions;

/// The update thread's metrics, one JSON line per log interval, in the run directory.
const METRICS_FILE: &str = "learner-metrics.jsonl";

/// Where the update thread's wall time went over one metrics line's interval (written as `*_s`
/// seconds beside `window_s`, the interval itself): waiting for the sampler's next batch, turning
/// it into tensors, the update, publishing the policy, checkpointing. What the five leave of
/// `window_s` is the loop's own upkeep (metrics, shared-memory connections). So a run's
/// updates/s is explained from its log: a learner that waits is paced by its batches, one that
/// does not is paced by its own thread. An interval without updates writes no line.
#[derive(Debug)]
struct Phases {
    started: Instant,
    waiting: Duration,
    tensors: Duration,
    update: Duration,
    publish: Duration,
    checkpoint: Duration,
}

impl Phases {
    /// An interval starting now, nothing in it yet.
    fn new() -> Self {
        Self {
            started: Instant::now(),
            waiting: Duration::ZERO,
            tensors: Duration::ZERO,
            update: Duration::ZERO,
            publish: Duration::ZERO,
            checkpoint: Duration::ZERO,
        }
    }

    /// Runs `f`, adding its wall time to the phase `pick` chooses.
    fn time<T>(&mut self, pick: fn(&mut Self) -> &mut Duration, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        *pick(self) += t.elapsed();
        out
    }

    /// The interval's fields for the metrics line; the next interval starts now.
    fn take(&mut self) -> [(&'static str, f64); 6] {
        let p = std::mem::replace(self, Self::new());
        let window = self.started - p.started;
        debug_assert!(p.waiting + p.tensors + p.update + p.publish + p.checkpoint <= window);
        [
            ("window_s", window),
            ("waiting_s", p.waiting),
            ("tensors_s", p.tensors),
            ("update_s", p.update),
            ("publish_s", p.publish),
            ("checkpoint_s", p.checkpoint),
        ]
        .map(|(k, d)| (k, d.as_secs_f64()))
    }
}

/// The update thread's state; [`TrainThread::run`] is its body, until `stop`, `max_updates` or
/// the sampler's end, always finishing with a publish and a checkpoint.
pub(crate) struct TrainThread {
    pub(crate) agent: Agent,
    pub(crate) cfg: TrainConfig,
    pub(crate) obs_dim: usize,
    pub(crate) shared: Arc<Shared>,
    pub(crate) policy_tx: watch::Sender<Option<Arc<PolicyWeights>>>,
    pub(crate) stop: CancellationToken,
    pub(crate) batches: std::sync::mpsc::Receiver<SampledBatch>,
    pub(crate) out: PathBuf,
    pub(crate) shm: Option<(String, ShmLimits)>,
    /// The policy-version counter; the only writer of `shared.version`.
    pub(crate) versions: Versions,
    pub(crate) max_updates: u64,
    pub(crate) checkpoint_every: Duration,
}

impl TrainThread {
    pub(crate) fn run(mut self) -> Result<(), LearnerServiceError> {
        let shm = match &self.shm {
            Some((run, limits)) => Some(ShmPolicyPublisher::new(run, "learner", limits)?),
            None => None,
        };
        let current = self.policy_tx.borrow().clone();
        if let Some(p) = &shm
            && let Some(w) = current
        {
            p.publish(shm_header(&w), &w.safetensors)?;
        }
        let metrics_path = self.out.join(METRICS_FILE);
        let mut metrics = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&metrics_path)
            .map_err(|source| LearnerServiceError::Io {
                what: "opening",
                path: metrics_path.clone(),
                source,
            })?;
        let mut last_ck = Instant::now();
        let mut window: Vec<UpdateStats> = Vec::new();
        let mut last_conn = Instant::now();
        let mut phases = Phases::new();
        loop {
            if self.stop.is_cancelled() {
                break;
            }
            let updates = self.shared.updates.load(Ordering::Relaxed);
            if self.max_updates > 0 && updates >= self.max_updates {
                break;
            }
            if let Some(p) = &shm
                && last_conn.elapsed() >= Duration::from_millis(200)
            {
                last_conn = Instant::now();
                let _ = p.update_connections();
            }
            let waited = Instant::now();
            let received = self.batches.recv_timeout(Duration::from_millis(100));
            // One measurement for both: a wait that timed out is waiting too (before, the
            // monitoring's `waiting_for_batches_s` left those out).
            let waited = waited.elapsed();
            phases.waiting += waited;
            self.shared
                .waiting_ns
                .fetch_add(waited.as_nanos() as u64, Ordering::Relaxed);
            let b = match received {
                Ok(b) => b,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            };
            if b.obs_dim as usize != self.obs_dim || b.act_dim != ACT_DIM {
                self.shared.bad_batches.fetch_add(1, Ordering::Relaxed);
                warn!(
                    obs_dim = b.obs_dim,
                    act_dim = b.act_dim,
                    "batch of the wrong dimensions"
                );
                continue;
            }
            let batch = phases.time(
                |p| &mut p.tensors,
                || {
                    TensorBatch::from_slices(
                        &b.obs,
                        &b.actions,
                        &b.rewards,
                        &b.next_obs,
                        &b.terminated,
                        self.obs_dim,
                    )
                },
            );
            let batch = match batch {
                Ok(t) => t,
                Err(e) => {
                    self.shared.bad_batches.fetch_add(1, Ordering::Relaxed);
                    warn!(error = %e, "refused a batch");
                    continue;
                }
            };
            self.shared.batches.fetch_add(1, Ordering::Relaxed);
            let stats = phases.time(|p| &mut p.update, || self.agent.update(&batch));
            let updates = self.shared.updates.fetch_add(1, Ordering::Relaxed) + 1;
            self.record(&stats);
            window.push(stats);
            if updates.is_multiple_of(self.cfg.distributed.publish_every) {
                match phases.time(|p| &mut p.publish, || self.publish(shm.as_ref())) {
                    // The version reservation could not be written (disk full): as with a failed
                    // checkpoint, training goes on and the actors keep the last version; the
                    // next publish tries again. Counted with the checkpoint failures.
                    Err(LearnerServiceError::Fs(e)) => {
                        self.shared
                            .checkpoint_failures
                            .fetch_add(1, Ordering::Relaxed);
                        warn!(error = %e, "reserving policy versions failed; publish skipped");
                    }
                    r => r?,
                }
            }
            // The metrics line's interval is the phases' own: one clock for both.
            if phases.started.elapsed() >= Duration::from_secs(5) {
                self.log(&mut metrics, &window, phases.take())?;
                window.clear();
            }
            if !self.checkpoint_every.is_zero() && last_ck.elapsed() >= self.checkpoint_every {
                last_ck = Instant::now();
                // Training goes on; the previous checkpoint stays in place.
                if let Err(e) = phases.time(|p| &mut p.checkpoint, || self.checkpoint()) {
                    self.shared
                        .checkpoint_failures
                        .fetch_add(1, Ordering::Relaxed);
                    warn!(
                        error = format!("{e:#}"),
                        "checkpoint failed; the previous one is kept"
                    );
                }
            }
        }
        // The last interval's line, however short, so the log covers every update.
        self.log(&mut metrics, &window, phases.take())?;
        if self.shared.updates.load(Ordering::Relaxed) > 0 {
            self.publish(shm.as_ref())?;
        }
        self.checkpoint()?;
        // The final checkpoint holds the last version: a clean restart republishes it as is.
        self.versions.store_at_clean_stop(&self.out)?;
        Ok(())
    }

    fn record(&self, s: &UpdateStats) {
        let mut l = self.shared.losses.lock().expect("losses");
        l.critic = s.critic_loss;
        l.q_mean = s.q_mean;
        l.actor = s.actor_loss.or(l.actor);
        l.actor_q = s.actor_q_loss.or(l.actor_q);
        l.smooth = s.acr_smooth.or(l.smooth);
        l.obstacle = s.acr_obstacle.or(l.obstacle);
        l.boundary = s.acr_boundary.or(l.boundary);
        l.alpha = s.alpha.or(l.alpha);
    }

    fn publish(&mut self, shm: Option<&ShmPolicyPublisher>) -> Result<(), LearnerServiceError> {
        let bytes = self
            .agent
            .policy_bytes()
            .map_err(learner("serialising the policy"))?;
        let version = self.versions.advance(&self.out)?;
        self.shared.version.store(version, Ordering::Relaxed);
        let w = PolicyWeights {
            version,
            learner_step: self.shared.updates.load(Ordering::Relaxed),
            safetensors: bytes,
            obs_dim: self.obs_dim as u32,
            act_dim: ACT_DIM,
            lineage: self.versions.lineage(),
        };
        if let Some(p) = shm
            && let Err(e) = p.publish(shm_header(&w), &w.safetensors)
        {
            warn!(error = %e, "publishing the policy over shared memory failed");
        }
        self.policy_tx.send_replace(Some(Arc::new(w)));
        Ok(())
    }

    fn log(
        &self,
        out: &mut std::fs::File,
        window: &[UpdateStats],
        phases: [(&'static str, f64); 6],
    ) -> Result<(), LearnerServiceError> {
        use std::io::Write as _;
        if window.is_empty() {
            return Ok(());
        }
        let mean = |f: &dyn Fn(&UpdateStats) -> Option<f64>| {
            let v: Vec<f64> = window.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let mut line = serde_json::json!({
            "updates": self.shared.updates.load(Ordering::Relaxed),
            "policy_version": self.shared.version.load(Ordering::Relaxed),
            "replay_inserted": self.shared.replay_inserted.load(Ordering::Relaxed),
            "critic_loss": mean(&|s| Some(s.critic_loss)),
            "q_mean": mean(&|s| Some(s.q_mean)),
            "actor_loss": mean(&|s| s.actor_loss),
            "acr_smooth": mean(&|s| s.acr_smooth),
            "acr_obstacle": mean(&|s| s.acr_obstacle),
            "acr_boundary": mean(&|s| s.acr_boundary),
            "alpha": mean(&|s| s.alpha),
        });
        for (k, v) in phases {
            line[k] = v.into();
        }
        writeln!(out, "{line}").map_err(|source| LearnerServiceError::Io {
            what: "writing",
            path: self.out.join(METRICS_FILE),
            source,
        })?;
        Ok(())
    }

    /// Writes the checkpoint as one set (agent, then `learner.json` as its marker) through
    /// `learner.new/` and `learner.old/`, each step flushed to disk before the next
    /// ([`fsio::CheckpointDir`]): a kill or a power cut at any point leaves one complete set, and
    /// a failure (disk full) leaves the previous checkpoint as it was.
    fn checkpoint(&self) -> Result<(), LearnerServiceError> {
        let state = LearnerState {
            policy_version: self.versions.held().unwrap_or(0),
            updates: self.shared.updates.load(Ordering::Relaxed),
            batches: self.shared.batches.load(Ordering::Relaxed),
        };
        let json = serde_json::to_string_pretty(&state).expect("the learner state serialises");
        let ck = checkpoint_dir(&self.out);
        ck.write(
            |dir| {
                self.agent.save(dir)?;
                Ok::<_, acrnav_learner::LearnerError>(fsio::write_atomic(
                    &dir.join(LEARNER_STATE),
                    json.as_bytes(),
                )?)
            },
            &mut fsio::no_failpoint,
        )
        .map_err(|source| LearnerServiceError::Learner {
            what: format!("writing the learner checkpoint {}", ck.path().display()),
            source,
        })?;
        self.agent
            .export_policy(&self.out.join("policy.safetensors"))
            .map_err(learner("exporting the policy"))?;
        self.shared.checkpoints.fetch_add(1, Ordering::Relaxed);
        debug!(updates = state.updates, "checkpoint written");
        Ok(())
    }
}

/// The shared-memory header of a published policy.
fn shm_header(w: &PolicyWeights) -> ShmPolicyHeader {
    ShmPolicyHeader {
        version: w.version,
        learner_step: w.learner_step,
        lineage: w.lineage,
        obs_dim: w.obs_dim,
        act_dim: w.act_dim,
    }
}
