//! Agent hyperparameters, from TOML (`[agent]`, `[agent.acr]`, `[agent.sac]`), defaults written once.
//!
//! Paper Table 1 gives the learning rate (5e-4), discount (0.97), soft-update rate (0.001), batch
//! (256) and buffer (2e6); everything else is documented on its field.

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

/// Which algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// TD3 with the action-constrained regularisation of the paper (equation 2).
    AcrTd3,
    /// Twin Delayed DDPG (Fujimoto et al. 2018).
    Td3,
    /// Deep Deterministic Policy Gradient (Lillicrap et al. 2016): one critic, no target smoothing, no delay.
    Ddpg,
    /// Soft Actor-Critic with automatic entropy tuning (Haarnoja et al. 2018).
    Sac,
}

impl Algo {
    /// All four, in the paper's table order.
    pub const ALL: [Algo; 4] = [Algo::Ddpg, Algo::Td3, Algo::Sac, Algo::AcrTd3];

    /// Critic networks trained side by side (and as many targets): one for DDPG, twin for the
    /// others.
    pub fn critics(self) -> usize {
        if self == Algo::Ddpg { 1 } else { 2 }
    }

    /// Updates per actor step: `policy_delay` for TD3 and ACR-TD3, every update for DDPG and
    /// SAC.
    pub fn actor_every(self, policy_delay: u32) -> u64 {
        match self {
            Algo::AcrTd3 | Algo::Td3 => u64::from(policy_delay),
            Algo::Ddpg | Algo::Sac => 1,
        }
    }

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Algo::AcrTd3 => "acr-td3",
            Algo::Td3 => "td3",
            Algo::Ddpg => "ddpg",
            Algo::Sac => "sac",
        }
    }

    /// The name as the paper prints it.
    pub fn display(self) -> &'static str {
        match self {
            Algo::AcrTd3 => "ACR-TD3",
            Algo::Td3 => "TD3",
            Algo::Ddpg => "DDPG",
            Algo::Sac => "SAC",
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Algo::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| format!("unknown algorithm `{s}`; expected acr-td3, td3, ddpg or sac"))
    }
}

/// How the obstacle-distance loss of equation 5 sees `d_t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleForm {
    /// Literally: `d_t` read from the state. It does not depend on the action, so the term adds a
    /// constant to the actor loss and no gradient (kept for ablation and fidelity).
    Literal,
    /// `d_t` replaced by a differentiable one-step prediction of the clearance under the proposed
    /// action: the nearest LiDAR point (distance and bearing from the state) stays put while the
    /// robot moves `v dt` along the arc's mid-heading `omega dt / 2`.
    Predictive,
}

/// Element type of the learner's matrix products (`agent.matmul`).
///
/// Weights, gradients and Adam's state stay fp32 either way ("master weights"); `bf16` casts the
/// inputs and weights of every hidden layer's product to bfloat16 and back, as
/// `torch.autocast("cpu", bfloat16)` does for linear layers. The output layer of every network
/// stays fp32: a bf16 Q value carries 8 significant bits (steps of 0.125 at Q = 20 under reward
/// scale 0.01), as coarse as one step's reward, which would put quantisation noise into every TD
/// target. Acting and evaluation always run fp32. On CPUs without bf16 instructions (AVX512-BF16
/// or AMX) libtorch emulates bf16 and it is slower than fp32, hence the fp32 default; `auto`
/// picks bf16 where the CPU has them and fp32 elsewhere ([`MatmulPrecision::resolved`]), for a
/// config that runs on both kinds of machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MatmulPrecision {
    /// fp32 products (the default).
    F32,
    /// bfloat16 products in the hidden layers, fp32 master weights and output layers.
    Bf16,
    /// `bf16` on a CPU with AVX512-BF16, `f32` elsewhere.
    Auto,
}

impl MatmulPrecision {
    /// The name in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            MatmulPrecision::F32 => "f32",
            MatmulPrecision::Bf16 => "bf16",
            MatmulPrecision::Auto => "auto",
        }
    }

    /// The precision the products run at on this CPU: `auto` is `bf16` where the CPU has
    /// AVX512-BF16 (every CPU with AMX-BF16 has it too, and oneDNN uses either), `f32` elsewhere;
    /// the other two are themselves. Never `Auto`.
    pub fn resolved(self) -> Self {
        match self {
            MatmulPrecision::Auto if cpu_has_bf16() => MatmulPrecision::Bf16,
            MatmulPrecision::Auto => MatmulPrecision::F32,
            p => p,
        }
    }
}

/// Whether this CPU has bf16 dot-product instructions (AVX512-BF16).
fn cpu_has_bf16() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

impl std::str::FromStr for MatmulPrecision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [
            MatmulPrecision::F32,
            MatmulPrecision::Bf16,
            MatmulPrecision::Auto,
        ]
        .into_iter()
        .find(|p| p.name() == s)
        .ok_or_else(|| format!("unknown matmul precision `{s}`; expected f32, bf16 or auto"))
    }
}

/// The action-constrained regularisation (paper equations 3-6). A coefficient of 0 switches its term off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcrConfig {
    /// `lambda_sm`, smoothing loss (eq. 4) weight. The paper gives none: 0.1 puts a full-range
    /// angular jump (2 * 4^2 = 32 rad^2/s^2) at about the scale of Q differences under reward scale 0.01.
    pub smooth_coef: f64,
    /// `lambda_sa`, obstacle-distance loss (eq. 5) weight. 1.0: the term is at most 10 * D = 3.5.
    pub obstacle_coef: f64,
    /// `lambda_ac`, action-boundary loss (eq. 6) weight. 1.0: v |omega| is at most 1.
    pub boundary_coef: f64,
    /// Literal or predictive `d_t` in eq. 5 (see [`ObstacleForm`]).
    pub obstacle_form: ObstacleForm,
    /// `D` of eq. 5 in m; the same as the reward's threshold (0.35) by default.
    pub obstacle_threshold: f64,
    /// Eq. 5 slope below `D` (paper: 10).
    pub obstacle_near_coef: f64,
    /// Eq. 5 decay above `D` (paper: 2).
    pub obstacle_far_decay: f64,
    /// Eq. 6 fires when `v` exceeds this, in m/s. The paper's 0.5 equals v_max, so the term could
    /// never fire; 0.3 (the reward's desired speed) penalises turning hard while faster than cruising.
    pub boundary_speed: f64,
}

impl Default for AcrConfig {
    fn default() -> Self {
        Self {
            smooth_coef: 0.1,
            obstacle_coef: 1.0,
            boundary_coef: 1.0,
            obstacle_form: ObstacleForm::Predictive,
            obstacle_threshold: 0.35,
            obstacle_near_coef: 10.0,
            obstacle_far_decay: 2.0,
            boundary_speed: 0.3,
        }
    }
}

/// SAC-only settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Initial temperature.
    pub init_alpha: f64,
    /// Temperature learning rate.
    pub alpha_lr: f64,
    /// Target entropy; `None` = -(action dimension), the usual choice.
    pub target_entropy: Option<f64>,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            init_alpha: 0.2,
            alpha_lr: 5e-4,
            target_entropy: None,
        }
    }
}

/// Hyperparameters shared by all four algorithms (each uses those that apply to it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// Hidden layer widths of actor and critics. The paper gives none: 256-256, CleanRL's and
    /// the TD3 paper's size for low-dimensional control, enough for a 44-dimensional state.
    pub hidden: Vec<i64>,
    /// Actor learning rate (Table 1: 5e-4).
    pub actor_lr: f64,
    /// Critic learning rate (Table 1: 5e-4).
    pub critic_lr: f64,
    /// Discount factor (Table 1: 0.97).
    pub gamma: f64,
    /// Steps per return (1 = the paper's one-step TD target). With `n > 1` every transition
    /// carries `sum_{k<n} gamma^k r_{t+k}` and the observation `n` steps on, and the critics
    /// bootstrap with `gamma^n` ([`Self::bootstrap_discount`]); see [`crate::rollout::NStep`]
    /// for episode ends. The actors and the learner read it from the same `[agent]` table.
    pub n_step: usize,
    /// Soft target update rate (Table 1: 0.001).
    pub tau: f64,
    /// Batch size (Table 1: 256).
    pub batch_size: usize,
    /// Rewards are multiplied by this before learning. The paper's reward (success 2500) gives
    /// Q values in the thousands; 0.01 keeps them near 1-30, where Adam at 5e-4 is well behaved.
    /// Logged returns are always unscaled.
    pub reward_scale: f64,
    /// TD3: critic updates per actor and target update (2, as TD3). DDPG uses 1.
    pub policy_delay: u32,
    /// TD3: std of target policy smoothing noise, in tanh units (0.2, as TD3).
    pub target_noise: f64,
    /// TD3: clip of that noise (0.5, as TD3).
    pub target_noise_clip: f64,
    /// Twin critics (TD3, ACR-TD3, SAC): the bootstrap value is `w min + (1 - w) max` of the two
    /// target critics. 1 is TD3's clipped double Q, the paper's (its eq. 1-2) and the default;
    /// below 1 the target is less pessimistic. Kept reachable for the path-length question of
    /// `results/navigation.md` (the twin-critic algorithms detour where DDPG, with one critic,
    /// does not). DDPG has one critic, so it reads the same either way.
    pub target_min_weight: f64,
    /// Deterministic algorithms: std of Gaussian exploration noise, in tanh units (0.1, as TD3).
    pub exploration_noise: f64,
    /// Element type of the learner's matrix products (see [`MatmulPrecision`]; fp32 by default).
    pub matmul: MatmulPrecision,
    /// Subnormal floats flushed to zero during each update (flush-to-zero and
    /// denormals-are-zero on the updating thread, libtorch's `setFlushDenormal`; see
    /// [`crate::fpenv`]). Off by default until measured (`results/navigation.md`, Next 4).
    pub flush_denormal: bool,
    /// ACR-TD3's regularisation.
    pub acr: AcrConfig,
    /// SAC's temperature.
    pub sac: SacConfig,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            actor_lr: 5e-4,
            critic_lr: 5e-4,
            gamma: 0.97,
            n_step: 1,
            tau: 0.001,
            batch_size: 256,
            reward_scale: 0.01,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            target_min_weight: 1.0,
            exploration_noise: 0.1,
            matmul: MatmulPrecision::F32,
            flush_denormal: false,
            acr: AcrConfig::default(),
            sac: SacConfig::default(),
        }
    }
}

/// Largest `agent.n_step`: beyond ~1 s of control (10 steps at dt = 0.1 s) the uncorrected
/// off-policy bias of an n-step return outweighs what it buys.
pub const MAX_N_STEP: usize = 10;

impl AgentConfig {
    /// The discount of the bootstrapped value in the critic target: `gamma^n_step`.
    pub fn bootstrap_discount(&self) -> f64 {
        self.gamma.powi(self.n_step as i32)
    }

    /// How the rollout folds rewards into transitions (`n_step` and `gamma`).
    pub fn returns(&self) -> crate::rollout::NStep {
        crate::rollout::NStep {
            n: self.n_step,
            gamma: self.gamma as f32,
        }
    }

    /// Range checks; the error names the field.
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |field: &str, msg: String| {
            Err(LearnerError::Config {
                field: format!("agent.{field}"),
                message: msg,
            })
        };
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h <= 0 || h > 65_536) {
            return bad(
                "hidden",
                format!(
                    "must be a non-empty list of positive widths, got {:?}",
                    self.hidden
                ),
            );
        }
        for (field, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("sac.alpha_lr", self.sac.alpha_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be positive, got {v}"));
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", format!("must be in [0, 1), got {}", self.gamma));
        }
        if !(1..=MAX_N_STEP).contains(&self.n_step) {
            return bad(
                "n_step",
                format!("must be in 1..={MAX_N_STEP}, got {}", self.n_step),
            );
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", format!("must be in (0, 1], got {}", self.tau));
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad(
                "reward_scale",
                format!("must be positive, got {}", self.reward_scale),
            );
        }
        if self.policy_delay == 0 {
            return bad("policy_delay", "must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.target_min_weight) {
            return bad(
                "target_min_weight",
                format!("must be in [0, 1], got {}", self.target_min_weight),
            );
        }
        for (field, v) in [
            ("target_noise", self.target_noise),
            ("target_noise_clip", self.target_noise_clip),
            ("exploration_noise", self.exploration_noise),
            ("acr.smooth_coef", self.acr.smooth_coef),
            ("acr.obstacle_coef", self.acr.obstacle_coef),
            ("acr.boundary_coef", self.acr.boundary_coef),
            ("acr.obstacle_near_coef", self.acr.obstacle_near_coef),
            ("acr.obstacle_far_decay", self.acr.obstacle_far_decay),
            ("acr.boundary_speed", self.acr.boundary_speed),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be >= 0, got {v}"));
            }
        }
        if !(self.acr.obstacle_threshold.is_finite() && self.acr.obstacle_threshold > 0.0) {
            return bad("acr.obstacle_threshold", "must be positive".into());
        }
        if !(self.sac.init_alpha.is_finite() && self.sac.init_alpha > 0.0) {
            return bad("sac.init_alpha", "must be positive".into());
        }
        if self.flush_denormal && !crate::fpenv::supported() {
            return bad(
                "flush_denormal",
                "is set, but this CPU cannot flush subnormals to zero (no DAZ)".into(),
            );
        }
        Ok(())
    }
}
