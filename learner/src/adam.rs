//! Adam (Kingma & Ba 2015) written over tch tensors so that its state (first and second moments,
//! step count) can be checkpointed and restored exactly; libtorch's own optimizer hides its state.
//! The arithmetic follows `torch.optim.Adam` (no weight decay, no amsgrad).

use tch::Tensor;

/// Adam over a fixed, named list of parameters.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: i64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Adam with PyTorch's defaults (betas 0.9, 0.999; eps 1e-8) over `params` (name, tensor).
    pub fn new(params: Vec<(String, Tensor)>, lr: f64) -> Self {
        let m = params.iter().map(|(_, p)| p.zeros_like()).collect();
        let v = params.iter().map(|(_, p)| p.zeros_like()).collect();
        Self {
            params,
            m,
            v,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    /// Clears the gradients of its parameters.
    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// One update from the current gradients (parameters without a gradient are skipped).
    pub fn step(&mut self) {
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2_sqrt = (1.0 - self.beta2.powi(self.step as i32)).sqrt();
        let step_size = self.lr / bc1;
        tch::no_grad(|| {
            for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let _ = m.lerp_(&g, 1.0 - self.beta1);
                let _ = v.g_mul_scalar_(self.beta2);
                let _ = v.addcmul_(&(&g * (1.0 - self.beta2)), &g);
                let denom = v.sqrt() / bc2_sqrt + self.eps;
                let _ = p.g_sub_(&(&*m / denom * step_size));
            }
        });
    }

    /// Update count so far.
    pub fn steps(&self) -> i64 {
        self.step
    }

    /// The state as named tensors (`<prefix>m.<param>`, `<prefix>v.<param>`); the step count is
    /// returned apart.
    pub fn state(&self, prefix: &str) -> (Vec<(String, Tensor)>, i64) {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (((name, _), m), v) in self.params.iter().zip(&self.m).zip(&self.v) {
            out.push((format!("{prefix}m.{name}"), m.shallow_clone()));
            out.push((format!("{prefix}v.{name}"), v.shallow_clone()));
        }
        (out, self.step)
    }

    /// Restores the state written by [`Adam::state`]; `get` looks a tensor up by name.
    pub fn restore(
        &mut self,
        prefix: &str,
        step: i64,
        get: &dyn Fn(&str) -> Option<Tensor>,
    ) -> Result<(), String> {
        for (((name, p), m), v) in self.params.iter().zip(&mut self.m).zip(&mut self.v) {
            for (kind, slot) in [("m", m), ("v", v)] {
                let key = format!("{prefix}{kind}.{name}");
                let t = get(&key).ok_or_else(|| format!("missing tensor `{key}`"))?;
                if t.size() != p.size() {
                    return Err(format!(
                        "tensor `{key}` has shape {:?}, expected {:?}",
                        t.size(),
                        p.size()
                    ));
                }
                tch::no_grad(|| slot.copy_(&t));
            }
        }
        self.step = step;
        Ok(())
    }
}
