//! Batches whose values encode their position: field `j` of transition `k` is a function of
//! `(k, j)` alone, so any row that comes back from a buffer, a wire or a shared-memory sample can
//! be checked field by field. The proto and replay-server suites both use it.

use acrnav_proto::v1;

/// Observation width of the fixture batches.
pub const OD: usize = 3;
/// Action width of the fixture batches.
pub const AD: usize = 2;

/// Observation field `j` of transition `k`.
pub fn obs_of(k: usize, j: usize) -> f32 {
    (k * 100 + j) as f32
}

/// Action field `j` of transition `k`.
pub fn act_of(k: usize, j: usize) -> f32 {
    -((k * 10 + j) as f32) / 8.0
}

/// Next-observation field `j` of transition `k`.
pub fn next_obs_of(k: usize, j: usize) -> f32 {
    obs_of(k, j) + 0.5
}

/// Reward of transition `k`.
pub fn reward_of(k: usize) -> f32 {
    k as f32 - 0.25
}

/// Whether transition `k` ends its episode by termination (every fifth).
pub fn terminated_of(k: usize) -> bool {
    k % 5 == 4
}

/// Whether transition `k` is truncated (every seventh that is not terminated).
pub fn truncated_of(k: usize) -> bool {
    k % 7 == 6 && !terminated_of(k)
}

/// A valid batch of transitions `first..first + n` from `actor-7` (policy version 3, sequence
/// number `first`) with one successful episode of length `n` and return 10.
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
        seq: first as u64,
        episodes: vec![v1::EpisodeSummary {
            outcome: v1::Outcome::Success as i32,
            episode_return: 10.0,
            length: n as u32,
            spinning: false,
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_holds_its_transitions_in_order() {
        let b = batch(5, 3);
        assert_eq!((b.count, b.seq), (3, 5));
        assert_eq!(b.obs.len(), 3 * OD);
        assert_eq!(b.obs[OD], obs_of(6, 0));
        assert_eq!(b.actions[2 * AD + 1], act_of(7, 1));
        assert_eq!(b.rewards, [4.75, 5.75, 6.75]);
        assert_eq!(b.terminated, [false, false, false]);
        assert_eq!(b.truncated, [false, true, false]);
    }
}
