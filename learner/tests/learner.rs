//! Integration tests of the learner crate, one binary: libtorch and the networks here, then the
//! regulariser, the agents' updates, checkpoints, the policy file, configuration, n-step
//! returns and a short end-to-end learning run in the modules below.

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
#[path = "learner/rollout.rs"]
mod rollout;

use acrnav_learner::adam::Adam;
use acrnav_learner::net::Mlp;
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
fn the_learners_action_mapping_is_the_simulators() {
    // The tensor form (`acr::physical`, what the ACR terms see) and the simulator's
    // `RobotConfig::to_physical` (what the robot does) are one affine map, with and without a
    // reverse limit.
    let tanh = [-1.0f32, -1.0, 1.0, 1.0, 0.0, 0.5, -0.4, -0.3];
    for v_min in [0.0f32, -0.25] {
        let robot = acrnav_sim::RobotConfig {
            v_min,
            ..Default::default()
        };
        let mut want = vec![0.0f32; tanh.len()];
        robot.to_physical(&tanh, &mut want);
        let layout = acrnav_learner::acr::ObsLayout {
            v_min: f64::from(v_min),
            ..common::LAYOUT
        };
        let (v, w) =
            acrnav_learner::acr::physical(&Tensor::from_slice(&tanh).reshape([4, 2]), &layout);
        let v: Vec<f32> = Vec::try_from(v).expect("f32 tensor");
        let w: Vec<f32> = Vec::try_from(w).expect("f32 tensor");
        for i in 0..4 {
            assert!(
                (v[i] - want[2 * i]).abs() < 1e-6,
                "v_min {v_min}: v {} vs {}",
                v[i],
                want[2 * i]
            );
            assert!(
                (w[i] - want[2 * i + 1]).abs() < 1e-6,
                "w {} vs {}",
                w[i],
                want[2 * i + 1]
            );
        }
        assert_eq!(v[0], v_min, "tanh -1 is the reverse limit");
        assert_eq!(v[1], robot.v_max, "tanh 1 is v_max");
    }
}
