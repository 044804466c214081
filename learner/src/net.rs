//! Multilayer perceptrons and the deterministic actor head.

use tch::Tensor;
use tch::nn::{self, Module};

/// A ReLU MLP: `input -> hidden[0] -> ... -> output`, linear last layer.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
}

impl Mlp {
    /// Builds the layers under `path`.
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
        self.layers
            .iter()
            .enumerate()
            .fold(xs.shallow_clone(), |x, (i, l)| {
                let y = l.forward(&x);
                if i == last { y } else { y.relu() }
            })
    }
}

/// Maps a tanh output in [-1, 1]^2 to (v, omega) in [0, v_max] x [-omega_max, omega_max].
pub fn squash_to_limits(tanh_out: &Tensor, v_max: f64, omega_max: f64) -> Tensor {
    let v = (tanh_out.narrow(1, 0, 1) + 1.0) * (0.5 * v_max);
    let w = tanh_out.narrow(1, 1, 1) * omega_max;
    Tensor::cat(&[v, w], 1)
}
