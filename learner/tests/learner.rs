//! Integration tests of the learner crate, one binary: libtorch and the networks here, then the
//! regulariser, the agents' updates, checkpoints, the policy file, configuration and a short
//! end-to-end learning run in the modules below.

#[path = "learner/common.rs"]
mod common;

#[path = "learner/acr.rs"]
mod acr;
#[path = "learner/agent.rs"]
mod agent;
#[path = "learner/checkpoint.rs"]
mod checkpoint;
#[path = "learner/config.rs"]
mod config;
#[path = "learner/learning.rs"]
mod learning;
#[path = "learner/policy.rs"]
mod policy;

use acrnav_learner::adam::Adam;
use acrnav_learner::net::{Mlp, squash_to_limits};
use tch::{Device, Kind, Tensor};

#[test]
fn libtorch_computes_a_matrix_product() {
    let a = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).reshape([2, 2]);
    let b = a.matmul(&a);
    let got: Vec<f32> = Vec::try_from(b.flatten(0, -1)).expect("f32 tensor");
    assert_eq!(got, vec![7.0, 10.0, 15.0, 22.0]);
}

#[test]
fn an_mlp_fits_a_line_with_adam() {
    tch::manual_seed(0);
    let net = Mlp::new(1, &[32, 32], 1);
    let mut opt = Adam::new(vec![("flat".into(), net.flat().shallow_clone())], 1e-2);
    let x = Tensor::linspace(-1.0, 1.0, 64, (Kind::Float, Device::Cpu)).unsqueeze(1);
    let y = &x * 3.0 - 0.5;
    let loss_of = |net: &Mlp| {
        (net.forward(&x) - &y)
            .square()
            .mean(Kind::Float)
            .double_value(&[])
    };
    let before = loss_of(&net);
    for _ in 0..300 {
        let loss = (net.forward(&x) - &y).square().mean(Kind::Float);
        opt.zero_grad();
        loss.backward();
        opt.step();
    }
    let after = loss_of(&net);
    assert!(after < before * 0.01, "loss went from {before} to {after}");
}

#[test]
fn squashing_maps_tanh_range_onto_the_velocity_limits() {
    let t = Tensor::from_slice(&[-1.0f32, -1.0, 1.0, 1.0, 0.0, 0.5]).reshape([3, 2]);
    let a = squash_to_limits(&t, 0.5, 2.0);
    let got: Vec<f32> = Vec::try_from(a.flatten(0, -1)).expect("f32 tensor");
    assert_eq!(got, vec![0.0, -2.0, 0.5, 2.0, 0.25, 1.0]);
}
