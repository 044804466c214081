//! Batches whose values encode their position, so any row can be checked field by field.

use acrnav_proto::v1;

pub const OD: usize = 3;
pub const AD: usize = 2;

pub fn obs_of(k: usize, j: usize) -> f32 {
    (k * 100 + j) as f32
}

pub fn act_of(k: usize, j: usize) -> f32 {
    -((k * 10 + j) as f32) / 8.0
}

pub fn next_obs_of(k: usize, j: usize) -> f32 {
    obs_of(k, j) + 0.5
}

pub fn reward_of(k: usize) -> f32 {
    k as f32 - 0.25
}

pub fn terminated_of(k: usize) -> bool {
    k % 5 == 4
}

pub fn truncated_of(k: usize) -> bool {
    k % 7 == 6 && !terminated_of(k)
}

/// A valid batch of transitions `first..first + n`.
pub fn batch(first: usize, n: usize) -> v1::TransitionBatch {
    let ks = first..first + n;
    v1::TransitionBatch {
        obs_dim: OD as u32,
        act_dim: AD as u32,
        count: n as u32,
        obs: ks
            .clone()
            .flat_map(|k| (0..OD).map(move |j| obs_of(k, j)))
            .collect(),
        actions: ks
            .clone()
            .flat_map(|k| (0..AD).map(move |j| act_of(k, j)))
            .collect(),
        rewards: ks.clone().map(reward_of).collect(),
        next_obs: ks
            .clone()
            .flat_map(|k| (0..OD).map(move |j| next_obs_of(k, j)))
            .collect(),
        terminated: ks.clone().map(terminated_of).collect(),
        truncated: ks.map(truncated_of).collect(),
        actor_id: "actor-7".into(),
        policy_version: 3,
        seq: 11,
        episodes: vec![v1::EpisodeSummary {
            outcome: v1::Outcome::Success as i32,
            episode_return: 12.5,
            length: 40,
            spinning: false,
        }],
    }
}

/// An iceoryx2 run name no other test (or test process) uses.
pub fn unique_run(tag: &str) -> String {
    acrnav_test_support::unique_run("proto", tag)
}

pub use acrnav_test_support::f32_in;
