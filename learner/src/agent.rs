//! One agent type for the four algorithms: DDPG, TD3 and ACR-TD3 share the deterministic
//! actor-critic update (flags: twin critics, target smoothing, delay, regulariser); SAC has its own.
//!
//! All randomness (exploration, target smoothing, SAC's reparameterisation) is drawn from one
//! Rust ChaCha8 generator whose position is checkpointed, so a resumed run continues bit for bit.

use std::collections::HashMap;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::acr::{ObsLayout, acr_terms};
use crate::adam::Adam;
use crate::config::{AgentConfig, Algo};
use crate::error::LearnerError;
use crate::fsio;
use crate::net::{Actor, Critics, GaussianActor};
use crate::policy::ActorRef;

/// Action dimension: (v, omega), defined by the simulator.
pub use acrnav_sim::ACT_DIM;

/// A training batch as tensors (see `acrnav_replay::Batch`).
#[derive(Debug)]
pub struct TensorBatch {
    /// `[n, obs_dim]`.
    pub obs: Tensor,
    /// `[n, 2]`, tanh units.
    pub actions: Tensor,
    /// `[n, 1]`, unscaled rewards.
    pub rewards: Tensor,
    /// `[n, obs_dim]`.
    pub next_obs: Tensor,
    /// `[n, 1]`, 1.0 where the episode reached a terminal state (no bootstrap).
    pub terminated: Tensor,
}

impl TensorBatch {
    /// From flat row-major slices; checks lengths.
    pub fn from_slices(
        obs: &[f32],
        actions: &[f32],
        rewards: &[f32],
        next_obs: &[f32],
        terminated: &[f32],
        obs_dim: usize,
    ) -> Result<Self, LearnerError> {
        let n = rewards.len();
        if n == 0
            || obs.len() != n * obs_dim
            || next_obs.len() != n * obs_dim
            || actions.len() != n * ACT_DIM
            || terminated.len() != n
        {
            return Err(LearnerError::Input(format!(
                "batch of {n}: obs {}, next_obs {} (expected {}), actions {} (expected {}), terminated {}",
                obs.len(),
                next_obs.len(),
                n * obs_dim,
                actions.len(),
                n * ACT_DIM,
                terminated.len()
            )));
        }
        let (n, d) = (n as i64, obs_dim as i64);
        Ok(Self {
            obs: Tensor::from_slice(obs).view([n, d]),
            actions: Tensor::from_slice(actions).view([n, ACT_DIM as i64]),
            rewards: Tensor::from_slice(rewards).view([n, 1]),
            next_obs: Tensor::from_slice(next_obs).view([n, d]),
            terminated: Tensor::from_slice(terminated).view([n, 1]),
        })
    }
}

/// What one update measured. Actor fields are `None` on critic-only (delayed) updates.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct UpdateStats {
    /// Critic loss (sum over critics of the mean squared TD error).
    pub critic_loss: f64,
    /// Mean Q1 on the batch.
    pub q_mean: f64,
    /// Mean TD target.
    pub target_mean: f64,
    /// Actor loss including the regulariser.
    pub actor_loss: Option<f64>,
    /// `-E[Q1(s, pi(s))]` part of the actor loss (equation 1).
    pub actor_q_loss: Option<f64>,
    /// ACR smoothing loss `L_sm`.
    pub acr_smooth: Option<f64>,
    /// ACR obstacle loss `L_sa`.
    pub acr_obstacle: Option<f64>,
    /// ACR boundary loss `L_ac`.
    pub acr_boundary: Option<f64>,
    /// SAC temperature.
    pub alpha: Option<f64>,
    /// SAC policy entropy estimate `-E[log pi]`.
    pub entropy: Option<f64>,
    /// Mean per-sample norm of the gradient of the Q term of the actor loss with respect to the
    /// action (tanh units); measured every [`GRAD_LOG_EVERY`]-th update, so that the scale of the
    /// regulariser against Q is shown, not guessed.
    pub grad_q: Option<f64>,
    /// The same for the weighted regulariser `Loss_ACR` (ACR-TD3).
    pub grad_acr: Option<f64>,
    /// The same for `lambda_sm L_sm`.
    pub grad_smooth: Option<f64>,
    /// The same for `lambda_sa L_sa`.
    pub grad_obstacle: Option<f64>,
    /// The same for `lambda_ac L_ac`.
    pub grad_boundary: Option<f64>,
}

/// Updates between two measurements of the actor-loss gradients per term.
pub const GRAD_LOG_EVERY: u64 = 50;

/// Mean over the batch of the norm of each sample's gradient of `loss` (a batch mean) with
/// respect to the action tensor `a` (`[batch, 2]`).
fn action_grad_norm(loss: &Tensor, a: &Tensor) -> f64 {
    let n = a.size()[0] as f64;
    let g = Tensor::run_backward(&[loss], &[a], true, false);
    scalar(
        &(&g[0] * n)
            .square()
            .sum_dim_intlist(1, false, Kind::Float)
            .sqrt()
            .mean(Kind::Float),
    )
}

#[derive(Debug)]
enum Policy {
    Deterministic {
        actor: Actor,
        target: Actor,
    },
    Gaussian {
        actor: GaussianActor,
        log_alpha: Tensor,
        alpha_opt: Adam,
        target_entropy: f64,
    },
}

/// Counters and generator position, saved next to the tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct AgentState {
    algo: Algo,
    config: AgentConfig,
    layout: ObsLayout,
    updates: u64,
    actor_steps: i64,
    critic_steps: i64,
    alpha_steps: i64,
    rng_seed: [u8; 32],
    rng_stream: u64,
    rng_word_pos: String,
}

/// An agent: networks, targets, optimisers and the noise generator.
#[derive(Debug)]
pub struct Agent {
    algo: Algo,
    cfg: AgentConfig,
    layout: ObsLayout,
    policy: Policy,
    critics: Critics,
    target_critics: Critics,
    actor_opt: Adam,
    critic_opt: Adam,
    rng: ChaCha8Rng,
    updates: u64,
    /// Simulator settings that exported policies carry (set by the run that owns the agent).
    env: Option<acrnav_sim::EnvConfig>,
}

/// Standard normal noise of `shape` from a Rust generator.
pub fn randn(rng: &mut impl Rng, shape: [i64; 2]) -> Tensor {
    let n = (shape[0] * shape[1]) as usize;
    let data: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
        .collect();
    Tensor::from_slice(&data).view(shape)
}

/// The bootstrap value from the target critics' values `q` (`[members, n, 1]`):
/// `w min + (1 - w) max` over the members (`agent.target_min_weight`); `w = 1` is TD3's clipped
/// double Q, computed as the minimum alone.
fn bootstrap_value(q: &Tensor, w: f64) -> Tensor {
    debug_assert!(
        (0.0..=1.0).contains(&w),
        "target_min_weight {w} validated in [0, 1]"
    );
    let lo = q.amin(0, false);
    if w >= 1.0 {
        return lo;
    }
    lo * w + q.amax(0, false) * (1.0 - w)
}

fn scalar(t: &Tensor) -> f64 {
    t.double_value(&[])
}

impl Agent {
    /// A freshly initialised agent; `seed` seeds both libtorch's initialisation and the noise generator.
    pub fn new(
        algo: Algo,
        cfg: AgentConfig,
        layout: ObsLayout,
        seed: u64,
    ) -> Result<Self, LearnerError> {
        cfg.validate()?;
        tch::manual_seed(seed as i64);
        let obs_dim = layout.obs_dim() as i64;
        let act = ACT_DIM as i64;
        let h = cfg.hidden.clone();
        let members = algo.critics() as i64;
        let p = cfg.matmul;
        let critics = Critics::new(members, obs_dim, &h, act).with_precision(p);
        let target_critics = Critics::new(members, obs_dim, &h, act).with_precision(p);
        target_critics.copy_from(&critics);
        let critic_params = vec![("critics".to_owned(), critics.flat().shallow_clone())];
        let (policy, actor_flat) = if algo == Algo::Sac {
            let actor = GaussianActor::new(obs_dim, &h, act).with_precision(p);
            let flat = actor.mlp.flat().shallow_clone();
            let log_alpha =
                Tensor::from_slice(&[cfg.sac.init_alpha.ln() as f32]).set_requires_grad(true);
            let alpha_opt = Adam::new(
                vec![("log_alpha".into(), log_alpha.shallow_clone())],
                cfg.sac.alpha_lr,
            );
            let target_entropy = cfg.sac.target_entropy.unwrap_or(-(ACT_DIM as f64));
            (
                Policy::Gaussian {
                    actor,
                    log_alpha,
                    alpha_opt,
                    target_entropy,
                },
                flat,
            )
        } else {
            let actor = Actor::new(obs_dim, &h, act).with_precision(p);
            let target = Actor::new(obs_dim, &h, act).with_precision(p);
            target.mlp.copy_from(&actor.mlp);
            let flat = actor.mlp.flat().shallow_clone();
            (Policy::Deterministic { actor, target }, flat)
        };
        let actor_opt = Adam::new(vec![("pi".to_owned(), actor_flat)], cfg.actor_lr);
        let critic_opt = Adam::new(critic_params, cfg.critic_lr);
        Ok(Self {
            algo,
            layout,
            policy,
            critics,
            target_critics,
            actor_opt,
            critic_opt,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xA5A5_5A5A_F00D_BEEF),
            updates: 0,
            env: None,
            cfg,
        })
    }

    /// The algorithm.
    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// Hyperparameters.
    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// Observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Updates applied so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    fn actor_mlp(&self) -> &crate::net::Mlp {
        match &self.policy {
            Policy::Deterministic { actor, .. } => &actor.mlp,
            Policy::Gaussian { actor, .. } => &actor.mlp,
        }
    }

    /// The actor's flat parameter tensor (shares storage: for tests and weight publishing).
    pub fn actor_flat(&self) -> Tensor {
        self.actor_mlp().flat().shallow_clone()
    }

    /// The critics' flat parameter tensors.
    pub fn critic_flats(&self) -> Vec<Tensor> {
        (0..self.critics.members())
            .map(|k| self.critics.member_flat(k))
            .collect()
    }

    /// The target critics' flat parameter tensors.
    pub fn target_critic_flats(&self) -> Vec<Tensor> {
        (0..self.target_critics.members())
            .map(|k| self.target_critics.member_flat(k))
            .collect()
    }

    /// The target actor's flat parameters (deterministic algorithms).
    pub fn target_actor_flat(&self) -> Option<Tensor> {
        match &self.policy {
            Policy::Deterministic { target, .. } => Some(target.mlp.flat().shallow_clone()),
            Policy::Gaussian { .. } => None,
        }
    }

    /// The actor's per-layer parameters (`pi.l0.weight`, ...), detached copies: what a policy file holds.
    pub fn actor_parameters(&self) -> Vec<(String, Tensor)> {
        self.actor_mlp()
            .named_parameters()
            .into_iter()
            .map(|(n, t)| (format!("pi.{n}"), t))
            .collect()
    }

    /// Actions in [-1, 1] for `n` observations (row-major `obs`); with `explore`, Gaussian noise
    /// (deterministic algorithms) or a policy sample (SAC) drawn from the agent's own generator,
    /// else the deterministic action.
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<Vec<f32>, LearnerError> {
        let noisy = explore
            && (matches!(self.policy, Policy::Gaussian { .. }) || self.cfg.exploration_noise > 0.0);
        let d = self.layout.obs_dim();
        if !noisy || obs.is_empty() || !obs.len().is_multiple_of(d) {
            // Bad input is refused by the acting function without drawing noise.
            return self.act_with_noise(obs, None);
        }
        let rows = obs.len() / d;
        let eps: Vec<f32> = (0..rows * ACT_DIM)
            .map(|_| self.rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        self.act_with_noise(obs, Some(&eps))
    }

    /// Actions for row-major `obs`; with `eps` (standard normal, [`ACT_DIM`] per row, drawn by
    /// the caller: the rollout's generator) the exploring action at `exploration_noise`. Acts
    /// through the same function as a loaded [`crate::PolicyNet`], so the trainer and an actor
    /// holding this agent's policy take the same action from the same observation and noise.
    pub fn act_with_noise(
        &self,
        obs: &[f32],
        eps: Option<&[f32]>,
    ) -> Result<Vec<f32>, LearnerError> {
        let actor = match &self.policy {
            Policy::Deterministic { actor, .. } => ActorRef::Deterministic(actor),
            Policy::Gaussian { actor, .. } => ActorRef::Gaussian(actor),
        };
        let std = self.cfg.exploration_noise as f32;
        crate::policy::act(actor, &self.layout, obs, eps.map(|e| (e, std)))
    }

    /// One gradient update on `batch`.
    ///
    /// With `agent.flush_denormal` the update's kernels run with subnormals flushed to zero and
    /// the thread's default floating-point environment is back when it returns.
    pub fn update(&mut self, batch: &TensorBatch) -> UpdateStats {
        let _flush = crate::fpenv::FlushDenormal::enter(self.cfg.flush_denormal);
        self.updates += 1;
        match self.algo {
            Algo::Sac => self.update_sac(batch),
            _ => self.update_deterministic(batch),
        }
    }

    fn critic_step(&mut self, batch: &TensorBatch, target: &Tensor) -> UpdateStats {
        // [members, batch, 1] against a [batch, 1] target: the sum over critics of their MSE.
        let q = self.critics.forward_all(&batch.obs, &batch.actions);
        let loss = (&q - target).square().mean(Kind::Float) * self.critics.members() as f64;
        let q1 = q.select(0, 0);
        self.critic_opt.zero_grad();
        loss.backward();
        self.critic_opt.step();
        UpdateStats {
            critic_loss: scalar(&loss),
            q_mean: scalar(&q1.mean(Kind::Float)),
            target_mean: scalar(&target.mean(Kind::Float)),
            ..UpdateStats::default()
        }
    }

    /// Turns the critics' parameter gradients off (actor updates need only input gradients) or on.
    fn set_critic_grad(&self, on: bool) {
        let _ = self.critics.flat().set_requires_grad(on);
    }

    fn soft_update_critics(&self, tau: f64) {
        self.target_critics.soft_update_from(&self.critics, tau);
    }

    fn update_deterministic(&mut self, batch: &TensorBatch) -> UpdateStats {
        let cfg = &self.cfg;
        let (gamma, scale, tau) = (cfg.bootstrap_discount(), cfg.reward_scale, cfg.tau);
        let smoothing = self.algo != Algo::Ddpg;
        let delay = self.algo.actor_every(cfg.policy_delay);
        let (noise_std, noise_clip) = (cfg.target_noise, cfg.target_noise_clip);
        let n = batch.rewards.size()[0];
        let Policy::Deterministic { target, .. } = &self.policy else {
            unreachable!("deterministic policy")
        };
        let noise = (smoothing && noise_std > 0.0).then(|| {
            (randn(&mut self.rng, [n, ACT_DIM as i64]) * noise_std).clamp(-noise_clip, noise_clip)
        });
        let target_q = tch::no_grad(|| {
            let mut next_a = target.forward(&batch.next_obs);
            if let Some(noise) = &noise {
                next_a = (next_a + noise).clamp(-1.0, 1.0);
            }
            let q = bootstrap_value(
                &self.target_critics.forward_all(&batch.next_obs, &next_a),
                cfg.target_min_weight,
            );
            &batch.rewards * scale + (1.0 - &batch.terminated) * gamma * q
        });
        let mut stats = self.critic_step(batch, &target_q);
        if !self.updates.is_multiple_of(delay) {
            return stats;
        }
        let Policy::Deterministic { actor, target } = &self.policy else {
            unreachable!("deterministic policy")
        };
        self.set_critic_grad(false);
        let a = actor.forward(&batch.obs);
        let q_loss = -self
            .critics
            .forward_member(0, &batch.obs, &a)
            .mean(Kind::Float);
        let measure = self.updates.is_multiple_of(GRAD_LOG_EVERY * delay);
        if measure {
            stats.grad_q = Some(action_grad_norm(&q_loss, &a));
        }
        let loss = if self.algo == Algo::AcrTd3 {
            let terms = acr_terms(&batch.obs, &a, &self.layout, &self.cfg.acr);
            stats.acr_smooth = Some(scalar(&terms.smooth));
            stats.acr_obstacle = Some(scalar(&terms.obstacle));
            stats.acr_boundary = Some(scalar(&terms.boundary));
            if measure {
                let c = &self.cfg.acr;
                stats.grad_acr = Some(action_grad_norm(&terms.total, &a));
                stats.grad_smooth = Some(action_grad_norm(&(&terms.smooth * c.smooth_coef), &a));
                stats.grad_obstacle =
                    Some(action_grad_norm(&(&terms.obstacle * c.obstacle_coef), &a));
                stats.grad_boundary =
                    Some(action_grad_norm(&(&terms.boundary * c.boundary_coef), &a));
            }
            &q_loss + &terms.total
        } else {
            q_loss.shallow_clone()
        };
        self.actor_opt.zero_grad();
        loss.backward();
        self.actor_opt.step();
        self.set_critic_grad(true);
        stats.actor_loss = Some(scalar(&loss));
        stats.actor_q_loss = Some(scalar(&q_loss));
        target.mlp.soft_update_from(&actor.mlp, tau);
        self.soft_update_critics(tau);
        stats
    }

    fn update_sac(&mut self, batch: &TensorBatch) -> UpdateStats {
        let cfg = &self.cfg;
        let (gamma, scale, tau) = (cfg.bootstrap_discount(), cfg.reward_scale, cfg.tau);
        let n = batch.rewards.size()[0];
        let eps_next = randn(&mut self.rng, [n, ACT_DIM as i64]);
        let eps = randn(&mut self.rng, [n, ACT_DIM as i64]);
        let Policy::Gaussian {
            actor, log_alpha, ..
        } = &self.policy
        else {
            unreachable!("gaussian policy")
        };
        let alpha = log_alpha.exp().detach();
        let target_q = tch::no_grad(|| {
            let (na, nlogp) = actor.sample(&batch.next_obs, &eps_next);
            let q = bootstrap_value(
                &self.target_critics.forward_all(&batch.next_obs, &na),
                cfg.target_min_weight,
            );
            &batch.rewards * scale + (1.0 - &batch.terminated) * gamma * (q - &alpha * nlogp)
        });
        let mut stats = self.critic_step(batch, &target_q);

        self.set_critic_grad(false);
        let Policy::Gaussian {
            actor,
            log_alpha,
            alpha_opt,
            target_entropy,
        } = &mut self.policy
        else {
            unreachable!("gaussian policy")
        };
        let (a, logp) = actor.sample(&batch.obs, &eps);
        let q = self.critics.forward_all(&batch.obs, &a).amin(0, false);
        let loss = (&alpha * &logp - q).mean(Kind::Float);
        self.actor_opt.zero_grad();
        loss.backward();
        self.actor_opt.step();
        let logp = logp.detach();
        let alpha_loss = -(&*log_alpha * (&logp + *target_entropy)).mean(Kind::Float);
        alpha_opt.zero_grad();
        alpha_loss.backward();
        alpha_opt.step();
        stats.actor_loss = Some(scalar(&loss));
        stats.alpha = Some(scalar(&log_alpha.exp()));
        stats.entropy = Some(-scalar(&logp.mean(Kind::Float)));
        self.set_critic_grad(true);
        self.soft_update_critics(tau);
        stats
    }

    /// Current SAC temperature (`None` for the deterministic algorithms).
    pub fn alpha(&self) -> Option<f64> {
        match &self.policy {
            Policy::Gaussian { log_alpha, .. } => Some(scalar(&log_alpha.exp())),
            Policy::Deterministic { .. } => None,
        }
    }

    /// Adam steps taken by the actor's and the critics' optimisers (restored by [`Agent::load`]).
    pub fn optimizer_steps(&self) -> (i64, i64) {
        (self.actor_opt.steps(), self.critic_opt.steps())
    }

    /// Every tensor of the state as [`Agent::save`] names it (networks, targets, optimiser
    /// moments), with the actor's, the critics' and the temperature's Adam step counts.
    fn state_tensors(&self) -> (Vec<(String, Tensor)>, [i64; 3]) {
        let mut tensors: Vec<(String, Tensor)> = vec![("actor".into(), self.actor_flat().detach())];
        for (k, t) in self.critic_flats().into_iter().enumerate() {
            tensors.push((format!("critic.q{}", k + 1), t.detach()));
        }
        for (k, t) in self.target_critic_flats().into_iter().enumerate() {
            tensors.push((format!("target_critic.q{}", k + 1), t.detach()));
        }
        let (actor_state, actor_steps) = self.actor_opt.state("opt.actor.");
        let (critic_state, critic_steps) = self.critic_opt.state("opt.critic.");
        tensors.extend(actor_state);
        tensors.extend(critic_state);
        let mut alpha_steps = 0;
        match &self.policy {
            Policy::Deterministic { target, .. } => {
                tensors.push(("target_actor".into(), target.mlp.flat().detach()))
            }
            Policy::Gaussian {
                log_alpha,
                alpha_opt,
                ..
            } => {
                tensors.push(("log_alpha".into(), log_alpha.detach()));
                let (s, steps) = alpha_opt.state("opt.alpha.");
                tensors.extend(s);
                alpha_steps = steps;
            }
        }
        (tensors, [actor_steps, critic_steps, alpha_steps])
    }

    /// The share of the state's values ([`Agent::save`]'s tensors) that are subnormal floats:
    /// what `agent.flush_denormal` is about ([`crate::fpenv`]).
    pub fn subnormal_share(&self) -> f64 {
        let (tensors, _) = self.state_tensors();
        let (sub, all) = tensors.iter().fold((0i64, 0i64), |(s, n), (_, t)| {
            (s + crate::fpenv::subnormals(t), n + t.numel() as i64)
        });
        sub as f64 / all.max(1) as f64
    }

    /// Writes `agent.safetensors` (every network, target and optimiser moment) and `agent.json`
    /// (hyperparameters, counters, generator position) into `dir`, each through a temporary file
    /// renamed into place.
    pub fn save(&self, dir: &Path) -> Result<(), LearnerError> {
        std::fs::create_dir_all(dir).map_err(|source| LearnerError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        let (tensors, [actor_steps, critic_steps, alpha_steps]) = self.state_tensors();
        let weights = dir.join("agent.safetensors");
        // libtorch writes the file; it is flushed before the rename, like every file here.
        let tmp = fsio::temp_name(&weights);
        let written = (|| -> Result<(), LearnerError> {
            Tensor::write_safetensors(&tensors, &tmp)?;
            fsio::sync_file(&tmp)?;
            fsio::rename_durable(&tmp, &weights)?;
            Ok(())
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        let state = AgentState {
            algo: self.algo,
            config: self.cfg.clone(),
            layout: self.layout,
            updates: self.updates,
            actor_steps,
            critic_steps,
            alpha_steps,
            rng_seed: self.rng.get_seed(),
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
        };
        let json = serde_json::to_string_pretty(&state).expect("agent state serialises");
        Ok(fsio::write_atomic(
            &dir.join("agent.json"),
            json.as_bytes(),
        )?)
    }

    /// Restores an agent written by [`Agent::save`].
    pub fn load(dir: &Path) -> Result<Self, LearnerError> {
        Self::load_with(dir, |_| {})
    }

    /// [`Agent::load`] with the saved hyperparameters edited by `edit` first (a benchmark runs a
    /// trained state at another `matmul` or `flush_denormal`; the weights and moments are fp32
    /// either way). The edited config is validated as a new agent's is.
    pub fn load_with(
        dir: &Path,
        edit: impl FnOnce(&mut AgentConfig),
    ) -> Result<Self, LearnerError> {
        let json_path = dir.join("agent.json");
        let text = std::fs::read_to_string(&json_path).map_err(|source| LearnerError::Io {
            path: json_path.display().to_string(),
            source,
        })?;
        let ck = |message: String| LearnerError::Checkpoint {
            path: json_path.display().to_string(),
            message,
        };
        let mut state: AgentState = serde_json::from_str(&text).map_err(|e| ck(e.to_string()))?;
        edit(&mut state.config);
        let mut agent = Agent::new(state.algo, state.config.clone(), state.layout, 0)?;
        let weights = dir.join("agent.safetensors");
        let tensors: HashMap<String, Tensor> = Tensor::read_safetensors(&weights)
            .map_err(|e| LearnerError::Checkpoint {
                path: weights.display().to_string(),
                message: e.to_string(),
            })?
            .into_iter()
            .collect();
        let wk = |message: String| LearnerError::Checkpoint {
            path: weights.display().to_string(),
            message,
        };
        let get = |k: &str| tensors.get(k).map(Tensor::shallow_clone);
        let fill = |key: &str, dst: Tensor| -> Result<(), LearnerError> {
            let src = get(key).ok_or_else(|| wk(format!("missing tensor `{key}`")))?;
            if src.size() != dst.size() {
                return Err(wk(format!(
                    "tensor `{key}` has shape {:?}, expected {:?}",
                    src.size(),
                    dst.size()
                )));
            }
            let mut dst = dst;
            tch::no_grad(|| dst.copy_(&src));
            Ok(())
        };
        fill("actor", agent.actor_flat())?;
        for (k, t) in agent.critic_flats().into_iter().enumerate() {
            fill(&format!("critic.q{}", k + 1), t)?;
        }
        for (k, t) in agent.target_critic_flats().into_iter().enumerate() {
            fill(&format!("target_critic.q{}", k + 1), t)?;
        }
        agent
            .actor_opt
            .restore("opt.actor.", state.actor_steps, &get)
            .map_err(wk)?;
        agent
            .critic_opt
            .restore("opt.critic.", state.critic_steps, &get)
            .map_err(wk)?;
        if let Some(t) = agent.target_actor_flat() {
            fill("target_actor", t)?;
        }
        if let Policy::Gaussian {
            log_alpha,
            alpha_opt,
            ..
        } = &mut agent.policy
        {
            fill("log_alpha", log_alpha.shallow_clone())?;
            alpha_opt
                .restore("opt.alpha.", state.alpha_steps, &get)
                .map_err(wk)?;
        }
        let word_pos: u128 = state
            .rng_word_pos
            .parse()
            .map_err(|e| ck(format!("rng_word_pos: {e}")))?;
        let mut rng = ChaCha8Rng::from_seed(state.rng_seed);
        rng.set_stream(state.rng_stream);
        rng.set_word_pos(word_pos);
        agent.rng = rng;
        agent.updates = state.updates;
        Ok(agent)
    }

    /// Sets the simulator settings that exported policy files carry (see [`crate::policy`]).
    pub fn set_env_config(&mut self, env: acrnav_sim::EnvConfig) {
        self.env = Some(env);
    }

    /// The bytes of the policy file [`Agent::export_policy`] would write (what the learner
    /// service broadcasts to actors).
    pub fn policy_bytes(&self) -> Result<Vec<u8>, LearnerError> {
        crate::policy::encode_policy(
            self.algo,
            &self.cfg.hidden,
            &self.layout,
            self.env.as_ref(),
            &self.actor_parameters(),
        )
        .map_err(|message| LearnerError::Checkpoint {
            path: "<policy in memory>".into(),
            message,
        })
    }

    /// Writes the inference policy alone (actor weights plus metadata) as one safetensors file.
    pub fn export_policy(&self, path: &Path) -> Result<(), LearnerError> {
        crate::policy::write_policy(
            path,
            self.algo,
            &self.cfg.hidden,
            &self.layout,
            self.env.as_ref(),
            &self.actor_parameters(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two members' values for three transitions: the bootstrap value is the minimum at weight 1
    /// (TD3), the maximum at 0, and their blend between.
    #[test]
    fn bootstrap_value_blends_the_members_minimum_and_maximum() {
        let q = Tensor::from_slice(&[1.0f32, 5.0, -2.0, 3.0, 2.0, -4.0]).view([2, 3, 1]);
        let at = |w: f64| -> Vec<f32> {
            Vec::<f32>::try_from(bootstrap_value(&q, w).view([-1])).expect("values")
        };
        assert_eq!(at(1.0), vec![1.0, 2.0, -4.0]);
        assert_eq!(at(0.0), vec![3.0, 5.0, -2.0]);
        assert_eq!(at(0.75), vec![1.5, 2.75, -3.5]);
    }
}
