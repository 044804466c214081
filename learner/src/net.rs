//! Networks: a ReLU MLP, the deterministic actor, the Q critic and SAC's squashed Gaussian actor.
//! Actions live in [-1, 1]^2 inside the learner and map to (v, omega) through
//! [`crate::acr::physical`].
//!
//! Every network keeps all its weights and biases in ONE contiguous leaf tensor ("flat
//! parameters"); layers are views into it, re-made at each forward pass. Gradients land in one
//! contiguous gradient, so Adam, zeroing and the soft target update are a handful of tensor ops
//! per network instead of a handful per layer: on small networks on a CPU those per-tensor ops
//! cost about as much as the matrix products.
//!
//! Each network computes its hidden layers' products in a compute kind (fp32, or bfloat16 under
//! `agent.matmul = "bf16"`, see [`MatmulPrecision`]) and its output layer in fp32; the flat
//! parameters are fp32 whatever the compute kind.

use tch::{Device, Kind, Tensor};

use crate::config::MatmulPrecision;

/// The tensor kind of a precision's products on this CPU.
fn compute_kind(p: MatmulPrecision) -> Kind {
    if p.resolved() == MatmulPrecision::Bf16 {
        Kind::BFloat16
    } else {
        Kind::Float
    }
}

/// `t` in `kind`: the tensor itself when it already is (no copy on the fp32 path), else a
/// differentiable cast.
fn as_kind(t: &Tensor, kind: Kind) -> Tensor {
    if t.kind() == kind {
        t.shallow_clone()
    } else {
        t.to_kind(kind)
    }
}

/// The kind layer `k` of `n` computes in: `compute` for hidden layers, fp32 for the output layer.
fn layer_kind(k: usize, n: usize, compute: Kind) -> Kind {
    if k + 1 == n { Kind::Float } else { compute }
}

#[derive(Debug, Clone, Copy)]
struct Layer {
    input: i64,
    output: i64,
    weight_offset: i64,
    bias_offset: i64,
}

/// A ReLU MLP `input -> hidden[0] -> ... -> output` with a linear last layer, in flat storage.
#[derive(Debug)]
pub struct Mlp {
    flat: Tensor,
    layers: Vec<Layer>,
    /// Kind of the hidden layers' products.
    compute: Kind,
}

impl Mlp {
    /// A new MLP initialised as PyTorch's `nn.Linear` (weights and biases uniform in
    /// `±1/sqrt(fan_in)`), drawn from libtorch's generator.
    pub fn new(input: i64, hidden: &[i64], output: i64) -> Self {
        let mut dims = Vec::with_capacity(hidden.len() + 2);
        dims.push(input);
        dims.extend_from_slice(hidden);
        dims.push(output);
        let mut layers = Vec::with_capacity(dims.len() - 1);
        let mut offset = 0;
        for w in dims.windows(2) {
            let (i, o) = (w[0], w[1]);
            layers.push(Layer {
                input: i,
                output: o,
                weight_offset: offset,
                bias_offset: offset + i * o,
            });
            offset += i * o + o;
        }
        let flat = Tensor::zeros([offset], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            for l in &layers {
                let bound = 1.0 / (l.input as f64).sqrt();
                let _ = flat
                    .narrow(0, l.weight_offset, l.input * l.output)
                    .uniform_(-bound, bound);
                let _ = flat
                    .narrow(0, l.bias_offset, l.output)
                    .uniform_(-bound, bound);
            }
        });
        Self {
            flat: flat.set_requires_grad(true),
            layers,
            compute: Kind::Float,
        }
    }

    /// The same network computing its hidden layers' products in `p`.
    #[must_use]
    pub fn with_precision(mut self, p: MatmulPrecision) -> Self {
        self.compute = compute_kind(p);
        self
    }

    /// The same parameters (shared storage, not copied) computing in fp32: how every actor acts
    /// ([`crate::policy`]'s `act`).
    pub fn fp32_view(&self) -> Self {
        Self {
            flat: self.flat.shallow_clone(),
            layers: self.layers.clone(),
            compute: Kind::Float,
        }
    }

    /// The flat parameter tensor (a leaf that requires grad).
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// Number of parameters.
    pub fn numel(&self) -> i64 {
        self.flat.size()[0]
    }

    fn weight(&self, l: &Layer) -> Tensor {
        self.flat
            .narrow(0, l.weight_offset, l.input * l.output)
            .view([l.output, l.input])
    }

    fn bias(&self, l: &Layer) -> Tensor {
        self.flat.narrow(0, l.bias_offset, l.output)
    }

    /// Forward pass; the output is fp32.
    pub fn forward(&self, xs: &Tensor) -> Tensor {
        let n = self.layers.len();
        let mut x = xs.shallow_clone();
        for (k, l) in self.layers.iter().enumerate() {
            if k > 0 {
                x = x.relu();
            }
            let kind = layer_kind(k, n, self.compute);
            x = as_kind(&x, kind).linear(
                &as_kind(&self.weight(l), kind),
                Some(as_kind(&self.bias(l), kind)),
            );
        }
        debug_assert_eq!(x.kind(), Kind::Float);
        x
    }

    /// Per-layer parameters as PyTorch names them (`l0.weight`, `l0.bias`, ...), detached copies.
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            out.push((format!("l{k}.weight"), self.weight(l).detach().copy()));
            out.push((format!("l{k}.bias"), self.bias(l).detach().copy()));
        }
        out
    }

    /// Loads per-layer parameters named as by [`Mlp::named_parameters`]; `get` looks one up.
    pub fn load_named(&self, get: &dyn Fn(&str) -> Option<Tensor>) -> Result<(), String> {
        for (k, l) in self.layers.iter().enumerate() {
            for (name, dst) in [
                (format!("l{k}.weight"), self.weight(l)),
                (format!("l{k}.bias"), self.bias(l)),
            ] {
                let src = get(&name).ok_or_else(|| format!("missing tensor `{name}`"))?;
                if src.size() != dst.size() {
                    return Err(format!(
                        "tensor `{name}` has shape {:?}, expected {:?}",
                        src.size(),
                        dst.size()
                    ));
                }
                let mut dst = dst;
                tch::no_grad(|| dst.copy_(&src));
            }
        }
        Ok(())
    }

    /// Copies all parameters from a network of the same shape.
    pub fn copy_from(&self, other: &Mlp) {
        debug_assert_eq!(self.flat.size(), other.flat.size());
        let mut f = self.flat.shallow_clone();
        tch::no_grad(|| f.copy_(&other.flat));
    }

    /// Polyak averaging `self <- (1 - tau) self + tau other`.
    pub fn soft_update_from(&self, other: &Mlp, tau: f64) {
        let mut f = self.flat.shallow_clone();
        tch::no_grad(|| {
            let _ = f.lerp_(&other.flat, tau);
        });
    }
}

/// Deterministic policy `a = tanh(mlp(s))`.
#[derive(Debug)]
pub struct Actor {
    /// Its MLP.
    pub mlp: Mlp,
}

impl Actor {
    /// A new actor.
    pub fn new(obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(obs_dim, hidden, act_dim),
        }
    }

    /// The same actor computing its hidden layers' products in `p`.
    #[must_use]
    pub fn with_precision(self, p: MatmulPrecision) -> Self {
        Self {
            mlp: self.mlp.with_precision(p),
        }
    }

    /// The same actor (shared parameters) computing in fp32.
    pub fn fp32_view(&self) -> Self {
        Self {
            mlp: self.mlp.fp32_view(),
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
    /// Its MLP.
    pub mlp: Mlp,
}

impl Critic {
    /// A new critic.
    pub fn new(obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(obs_dim + act_dim, hidden, 1),
        }
    }

    /// Q values, shape `[batch, 1]`.
    pub fn forward(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.mlp.forward(&Tensor::cat(&[obs, act], 1))
    }
}

/// `M` critics `Q_k(s, a)` of identical shape evaluated together with batched matrix products
/// (one `baddbmm` per layer for all members instead of one `addmm` per member). Parameters are one
/// flat tensor, member-major: member `k` owns `flat[k P .. (k + 1) P]`, its layers stored as
/// `[in, out]` weights then `[out]` biases.
#[derive(Debug)]
pub struct Critics {
    flat: Tensor,
    members: i64,
    per_member: i64,
    layers: Vec<Layer>,
    /// Kind of the hidden layers' products.
    compute: Kind,
}

impl Critics {
    /// `members` critics of `obs_dim + act_dim -> hidden -> 1`, each initialised as `nn.Linear`.
    pub fn new(members: i64, obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        let mut dims = vec![obs_dim + act_dim];
        dims.extend_from_slice(hidden);
        dims.push(1);
        let mut layers = Vec::with_capacity(dims.len() - 1);
        let mut offset = 0;
        for w in dims.windows(2) {
            let (i, o) = (w[0], w[1]);
            layers.push(Layer {
                input: i,
                output: o,
                weight_offset: offset,
                bias_offset: offset + i * o,
            });
            offset += i * o + o;
        }
        let flat = Tensor::zeros([members * offset], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            for k in 0..members {
                for l in &layers {
                    let bound = 1.0 / (l.input as f64).sqrt();
                    let base = k * offset;
                    let _ = flat
                        .narrow(0, base + l.weight_offset, l.input * l.output)
                        .uniform_(-bound, bound);
                    let _ = flat
                        .narrow(0, base + l.bias_offset, l.output)
                        .uniform_(-bound, bound);
                }
            }
        });
        Self {
            flat: flat.set_requires_grad(true),
            members,
            per_member: offset,
            layers,
            compute: Kind::Float,
        }
    }

    /// The same critics computing their hidden layers' products in `p`.
    #[must_use]
    pub fn with_precision(mut self, p: MatmulPrecision) -> Self {
        self.compute = compute_kind(p);
        self
    }

    /// Number of critics.
    pub fn members(&self) -> i64 {
        self.members
    }

    /// The flat parameter tensor of all members.
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// Member `k`'s parameters (a view sharing storage).
    pub fn member_flat(&self, k: i64) -> Tensor {
        self.flat.narrow(0, k * self.per_member, self.per_member)
    }

    fn table(&self) -> Tensor {
        self.flat.view([self.members, self.per_member])
    }

    /// Q values of every member, `[members, batch, 1]`, fp32.
    pub fn forward_all(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        let x = Tensor::cat(&[obs, act], 1);
        let b = x.size()[0];
        let table = self.table();
        let n = self.layers.len();
        let mut h = x.unsqueeze(0).expand([self.members, b, x.size()[1]], false);
        for (k, l) in self.layers.iter().enumerate() {
            if k > 0 {
                h = h.relu();
            }
            let w = table.narrow(1, l.weight_offset, l.input * l.output).view([
                self.members,
                l.input,
                l.output,
            ]);
            let bias = table.narrow(1, l.bias_offset, l.output).unsqueeze(1);
            let kind = layer_kind(k, n, self.compute);
            h = as_kind(&bias, kind).baddbmm(&as_kind(&h, kind), &as_kind(&w, kind), 1.0, 1.0);
        }
        debug_assert_eq!(h.kind(), Kind::Float);
        h
    }

    /// Q values of member `k` alone, `[batch, 1]`, fp32.
    pub fn forward_member(&self, k: i64, obs: &Tensor, act: &Tensor) -> Tensor {
        let mut h = Tensor::cat(&[obs, act], 1);
        let base = k * self.per_member;
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            if i > 0 {
                h = h.relu();
            }
            let w = self
                .flat
                .narrow(0, base + l.weight_offset, l.input * l.output)
                .view([l.input, l.output]);
            let bias = self.flat.narrow(0, base + l.bias_offset, l.output);
            let kind = layer_kind(i, n, self.compute);
            h = as_kind(&bias, kind).addmm(&as_kind(&h, kind), &as_kind(&w, kind));
        }
        debug_assert_eq!(h.kind(), Kind::Float);
        h
    }

    /// Copies all parameters from critics of the same shape.
    pub fn copy_from(&self, other: &Critics) {
        debug_assert_eq!(self.flat.size(), other.flat.size());
        let mut f = self.flat.shallow_clone();
        tch::no_grad(|| f.copy_(&other.flat));
    }

    /// Polyak averaging `self <- (1 - tau) self + tau other`.
    pub fn soft_update_from(&self, other: &Critics, tau: f64) {
        let mut f = self.flat.shallow_clone();
        tch::no_grad(|| {
            let _ = f.lerp_(&other.flat, tau);
        });
    }
}

/// SAC's tanh-squashed Gaussian policy: the MLP outputs mean and log-std per action dimension.
#[derive(Debug)]
pub struct GaussianActor {
    /// Its MLP.
    pub mlp: Mlp,
    act_dim: i64,
}

/// log-std bounds (as CleanRL's SAC).
const LOG_STD_MIN: f64 = -5.0;
const LOG_STD_MAX: f64 = 2.0;

impl GaussianActor {
    /// A new Gaussian actor.
    pub fn new(obs_dim: i64, hidden: &[i64], act_dim: i64) -> Self {
        Self {
            mlp: Mlp::new(obs_dim, hidden, 2 * act_dim),
            act_dim,
        }
    }

    /// The same actor computing its hidden layers' products in `p`.
    #[must_use]
    pub fn with_precision(self, p: MatmulPrecision) -> Self {
        Self {
            mlp: self.mlp.with_precision(p),
            act_dim: self.act_dim,
        }
    }

    /// The same actor (shared parameters) computing in fp32.
    pub fn fp32_view(&self) -> Self {
        Self {
            mlp: self.mlp.fp32_view(),
            act_dim: self.act_dim,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    /// bf16 products: fp32 outputs close to fp32's, gradients reaching the fp32 flat parameters
    /// close to fp32's, and the acting view computing exactly as an fp32 network.
    #[test]
    fn bf16_products_stay_close_to_fp32_and_train_fp32_weights() {
        // Copies, not re-seeded twins: tests on other threads draw from libtorch's one generator.
        let bf = MatmulPrecision::Bf16;
        let c32 = Critics::new(2, 44, &[256, 256], 2);
        let c16 = Critics::new(2, 44, &[256, 256], 2).with_precision(bf);
        c16.copy_from(&c32);
        let m32 = Mlp::new(44, &[256, 256], 2);
        let m16 = Mlp::new(44, &[256, 256], 2).with_precision(bf);
        m16.copy_from(&m32);
        let obs = Tensor::rand([64, 44], (Kind::Float, Device::Cpu));
        let act = Tensor::rand([64, 2], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        for (what, want, got) in [
            (
                "forward_all",
                c32.forward_all(&obs, &act),
                c16.forward_all(&obs, &act),
            ),
            (
                "forward_member",
                c32.forward_member(1, &obs, &act),
                c16.forward_member(1, &obs, &act),
            ),
            ("mlp", m32.forward(&obs), m16.forward(&obs)),
        ] {
            assert_eq!(got.kind(), Kind::Float, "{what}: output kind");
            let err = max_abs(&(&got - &want)) / max_abs(&want);
            assert!(
                err < 0.03,
                "{what}: bf16 differs from fp32 by {err} (relative)"
            );
            assert!(
                err > 0.0,
                "{what}: bf16 computed exactly as fp32; no cast happened"
            );
        }
        let grad = |c: &Critics| {
            c.forward_all(&obs, &act).sum(Kind::Float).backward();
            c.flat().grad()
        };
        let (g32, g16) = (grad(&c32), grad(&c16));
        assert_eq!(g16.kind(), Kind::Float, "gradients land on fp32 parameters");
        let cos = (&g32 * &g16).sum(Kind::Float).double_value(&[])
            / (g32.norm().double_value(&[]) * g16.norm().double_value(&[]));
        assert!(
            cos > 0.999,
            "bf16 gradient direction: cosine {cos} to fp32's"
        );
        let view = m16.fp32_view();
        let exact = max_abs(&(view.forward(&obs) - m32.forward(&obs)));
        assert!(exact == 0.0, "the fp32 view differs from fp32 by {exact}");
    }

    #[test]
    fn batched_critics_equal_each_member_alone() {
        tch::manual_seed(3);
        let c = Critics::new(2, 5, &[7, 6], 2);
        let obs = Tensor::randn([4, 5], (Kind::Float, Device::Cpu));
        let act = Tensor::randn([4, 2], (Kind::Float, Device::Cpu));
        let all = c.forward_all(&obs, &act);
        assert_eq!(all.size(), vec![2, 4, 1]);
        for k in 0..2 {
            let one = c.forward_member(k, &obs, &act);
            let diff = (all.select(0, k) - one).abs().max().double_value(&[]);
            assert!(diff < 1e-5, "member {k} differs by {diff}");
        }
        let d0 = (c.forward_member(0, &obs, &act) - c.forward_member(1, &obs, &act))
            .abs()
            .max()
            .double_value(&[]);
        assert!(d0 > 1e-3, "members must be initialised independently");
    }
}
