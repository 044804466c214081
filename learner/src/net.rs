//! Networks: a ReLU MLP, the deterministic actor, the Q critic and SAC's squashed Gaussian actor.
//! Actions live in [-1, 1]^2 inside the learner and map to (v, omega) through [`squash_to_limits`].

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// A ReLU MLP: `input -> hidden[0] -> ... -> output`, linear last layer.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
}

impl Mlp {
    /// Builds the layers under `path` (named `l0`, `l1`, ...), PyTorch's default initialisation.
    pub fn new(path: &nn::Path<'_>, input: i64, hidden: &[i64], output: i64) -> Self {
        let mut dims = Vec::with_capacity(hidden.len() + 2);
        dims.push(input);
        dims.extend_from_slice(hidden);
        dims.push(output);
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| nn::linear(path / format!("l{i}"), w[0], w[1], Default::default()))
            .collect();
        Self { layers }
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> Tensor {
        let last = self.layers.len() - 1;
        let mut x = self.layers[0].forward(xs);
        for (i, l) in self.layers.iter().enumerate().skip(1) {
            x = l.forward(&x.relu());
            debug_assert!(i <= last);
        }
        x
    }
}

/// Maps a tanh output in [-1, 1]^2 to (v, omega) in [0, v_max] x [-omega_max, omega_max].
pub fn squash_to_limits(tanh_out: &Tensor, v_max: f64, omega_max: f64) -> Tensor {
    let v = (tanh_out.narrow(1, 0, 1) + 1.0) * (0.5 * v_max);
    let w = tanh_out.narrow(1, 1, 1) * omega_max;
    Tensor::cat(&[v, w], 1)
}

/// Deterministic policy `a = tanh(mlp(s))`.
#[derive(Debug)]
pub struct Actor {
    mlp: Mlp,
}

impl Actor {
    /// Under `path`.
    pub fn new(path: &nn::Path<'_>, obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(path, obs_dim, hidden, act_dim),
        }
    }

    /// Actions in [-1, 1].
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.mlp.forward(obs).tanh()
    }
}

/// `Q(s, a) = mlp([s, a])`.
#[derive(Debug)]
pub struct Critic {
    mlp: Mlp,
}

impl Critic {
    /// Under `path`.
    pub fn new(path: &nn::Path<'_>, obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(path, obs_dim + act_dim, hidden, 1),
        }
    }

    /// Q values, shape `[batch, 1]`.
    pub fn forward(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.mlp.forward(&Tensor::cat(&[obs, act], 1))
    }
}

/// SAC's tanh-squashed Gaussian policy: the MLP outputs mean and log-std per action dimension.
#[derive(Debug)]
pub struct GaussianActor {
    mlp: Mlp,
    act_dim: i64,
}

/// log-std bounds (as CleanRL's SAC).
const LOG_STD_MIN: f64 = -5.0;
const LOG_STD_MAX: f64 = 2.0;

impl GaussianActor {
    /// Under `path`.
    pub fn new(path: &nn::Path<'_>, obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(path, obs_dim, hidden, 2 * act_dim),
            act_dim,
        }
    }

    fn mean_log_std(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let out = self.mlp.forward(obs);
        let mean = out.narrow(1, 0, self.act_dim);
        let log_std = out.narrow(1, self.act_dim, self.act_dim).tanh();
        let log_std = (log_std + 1.0) * (0.5 * (LOG_STD_MAX - LOG_STD_MIN)) + LOG_STD_MIN;
        (mean, log_std)
    }

    /// Reparameterised sample with standard-normal noise `eps` (same shape as the action):
    /// returns the action in [-1, 1] and its log-probability `[batch, 1]`.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.mean_log_std(obs);
        let u = &mean + log_std.exp() * eps;
        let a = u.tanh();
        let log_prob = (eps.square() * -0.5 - &log_std - 0.5 * (2.0 * std::f64::consts::PI).ln())
            - (a.square().neg() + 1.0 + 1e-6).log();
        (a, log_prob.sum_dim_intlist(1, true, Kind::Float))
    }

    /// The deterministic action `tanh(mean)`, for evaluation.
    pub fn mode(&self, obs: &Tensor) -> Tensor {
        self.mean_log_std(obs).0.tanh()
    }
}
