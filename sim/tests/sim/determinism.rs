//! Seeded determinism of `NavEnv` and `VecEnv`, and the `VecEnv` batch contract.

use acrnav_sim::{Action, NavEnv, SimError, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{bits, builtin, default_config, env};

/// A reproducible action sequence with a bias toward moving, so episodes end by collision,
/// success and (rarely) timeout.
fn actions(seed: u64, n: usize) -> Vec<Action> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| Action {
            v: rng.random_range(-0.1..0.6),
            omega: rng.random_range(-2.5..2.5),
        })
        .collect()
}

/// Everything observable after a step or reset, as bits.
fn snapshot(e: &NavEnv) -> (Vec<u32>, Vec<u32>, String) {
    let info = serde_json::to_string(e.info()).expect("info serialises");
    (bits(&e.observation()), bits(e.ranges()), info)
}

#[test]
fn same_seed_same_trajectory() {
    for name in ["env3", "train"] {
        let scn = builtin(name);
        let cfg = default_config();
        let (mut a, mut b) = (env(&scn, &cfg, 77), env(&scn, &cfg, 77));
        assert_eq!(snapshot(&a), snapshot(&b), "{name}: first observation");
        let mut resets = 0;
        for (k, act) in actions(5, 800).into_iter().enumerate() {
            let (sa, sb) = (a.step(act).expect("step a"), b.step(act).expect("step b"));
            assert_eq!(
                sa.reward.to_bits(),
                sb.reward.to_bits(),
                "{name}: reward at step {k}"
            );
            assert_eq!(sa, sb, "{name}: Step at step {k}");
            assert_eq!(snapshot(&a), snapshot(&b), "{name}: state after step {k}");
            if sa.terminated || sa.truncated {
                a.reset().expect("reset a");
                b.reset().expect("reset b");
                resets += 1;
                assert_eq!(
                    snapshot(&a),
                    snapshot(&b),
                    "{name}: state after reset {resets}"
                );
            }
        }
        assert!(
            resets >= 3,
            "{name}: the sequence should span several episodes, got {resets}"
        );
    }
}

#[test]
fn different_seeds_differ() {
    let scn = builtin("env3");
    let cfg = default_config();
    let mut goals = Vec::new();
    for seed in 0..4u64 {
        let e = env(&scn, &cfg, seed);
        goals.push((e.goal().x.to_bits(), e.goal().y.to_bits()));
    }
    goals.sort_unstable();
    goals.dedup();
    assert_eq!(
        goals.len(),
        4,
        "four seeds should give four different goals"
    );

    let (mut a, mut b) = (env(&scn, &cfg, 1), env(&scn, &cfg, 2));
    let mut differ = snapshot(&a) != snapshot(&b);
    for act in actions(9, 20) {
        if a.is_done() || b.is_done() {
            break;
        }
        a.step(act).expect("step");
        b.step(act).expect("step");
        differ |= snapshot(&a) != snapshot(&b);
    }
    assert!(differ, "seeds 1 and 2 gave identical trajectories");
}

/// The full state of a batch after a step, as bits.
#[derive(PartialEq)]
struct BatchState {
    observations: Vec<u32>,
    final_observations: Vec<u32>,
    rewards: Vec<u32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: String,
}

impl BatchState {
    fn of(v: &VecEnv) -> Self {
        // Rows of unfinished environments in final_observations are documented as stale, so
        // compare only the rows that were just written.
        let dim = v.obs_dim();
        let mut fin = Vec::new();
        for i in 0..v.len() {
            if v.terminated[i] || v.truncated[i] {
                fin.extend(bits(&v.final_observations[i * dim..(i + 1) * dim]));
            }
        }
        Self {
            observations: bits(&v.observations),
            final_observations: fin,
            rewards: bits(&v.rewards),
            terminated: v.terminated.clone(),
            truncated: v.truncated.clone(),
            infos: serde_json::to_string(&v.infos).expect("infos serialise"),
        }
    }

    /// Names of the fields that differ.
    fn differing(&self, other: &Self) -> Vec<&'static str> {
        [
            ("observations", self.observations == other.observations),
            (
                "final_observations",
                self.final_observations == other.final_observations,
            ),
            ("rewards", self.rewards == other.rewards),
            ("terminated", self.terminated == other.terminated),
            ("truncated", self.truncated == other.truncated),
            ("infos", self.infos == other.infos),
        ]
        .into_iter()
        .filter_map(|(name, same)| (!same).then_some(name))
        .collect()
    }
}

#[test]
fn vec_env_parallel_equals_serial() {
    let scn = builtin("env3");
    let cfg = default_config();
    let n = 8;
    let mut par = VecEnv::new(scn.clone(), cfg.clone(), n, 1234, true).expect("parallel VecEnv");
    let mut ser = VecEnv::new(scn, cfg, n, 1234, false).expect("serial VecEnv");
    assert_eq!(
        bits(&par.observations),
        bits(&ser.observations),
        "initial observations"
    );
    let acts = actions(77, 300 * n);
    let mut ended = 0;
    for (k, chunk) in acts.chunks(n).enumerate() {
        let flat: Vec<f32> = chunk.iter().flat_map(|a| [a.v, a.omega]).collect();
        par.step(&flat).expect("parallel step");
        ser.step(&flat).expect("serial step");
        let (a, b) = (BatchState::of(&par), BatchState::of(&ser));
        assert!(
            a == b,
            "parallel and serial batches differ at step {k} in {:?}",
            a.differing(&b)
        );
        ended += par
            .terminated
            .iter()
            .zip(&par.truncated)
            .filter(|(a, b)| **a || **b)
            .count();
    }
    assert!(ended >= 10, "too few auto-resets to be meaningful: {ended}");
    // The batch's environments differ from each other (distinct seeds per index).
    let dim = par.obs_dim();
    assert_ne!(
        bits(&par.observations[..dim]),
        bits(&par.observations[dim..2 * dim]),
        "environments 0 and 1 of a batch are identical"
    );
}

#[test]
fn vec_env_final_observations_are_pre_reset() {
    let scn = builtin("env1");
    let n = 4;
    let mut v = VecEnv::new(scn, default_config(), n, 99, false).expect("VecEnv");
    // Shadows: clones of the batch's environments stepped alongside by hand.
    let mut shadows: Vec<NavEnv> = v.envs().to_vec();
    let acts = actions(3, 200 * n);
    let mut finished = 0;
    for (k, chunk) in acts.chunks(n).enumerate() {
        let flat: Vec<f32> = chunk.iter().flat_map(|a| [a.v, a.omega]).collect();
        v.step(&flat).expect("step");
        let dim = v.obs_dim();
        for (i, (shadow, act)) in shadows.iter_mut().zip(chunk).enumerate() {
            let s = shadow.step(*act).expect("shadow step");
            assert_eq!(
                v.rewards[i].to_bits(),
                s.reward.to_bits(),
                "reward env {i} step {k}"
            );
            assert_eq!(v.terminated[i], s.terminated, "terminated env {i} step {k}");
            assert_eq!(v.truncated[i], s.truncated, "truncated env {i} step {k}");
            assert_eq!(
                v.infos[i], s.info,
                "info env {i} step {k}: the final step's info"
            );
            if s.terminated || s.truncated {
                finished += 1;
                assert_eq!(
                    bits(&v.final_observations[i * dim..(i + 1) * dim]),
                    bits(&shadow.observation()),
                    "final observation of env {i} at step {k} is the pre-reset one"
                );
                shadow.reset().expect("shadow reset");
            }
            assert_eq!(
                bits(&v.observations[i * dim..(i + 1) * dim]),
                bits(&shadow.observation()),
                "observation of env {i} after step {k}"
            );
        }
    }
    assert!(finished >= 4, "too few finished episodes: {finished}");
}

#[test]
fn vec_env_rejects_bad_batches() {
    let scn = builtin("env1");
    let mut v = VecEnv::new(scn.clone(), default_config(), 3, 0, true).expect("VecEnv");
    assert_eq!(v.len(), 3);
    assert_eq!(v.obs_dim(), 44, "40 sectors + 4");
    assert_eq!(v.observations.len(), 3 * 44);
    for len in [0usize, 2, 5, 7] {
        match v.step(&vec![0.1; len]) {
            Err(SimError::InvalidAction(msg)) => {
                assert!(
                    msg.contains('6'),
                    "message should say 6 values are expected: {msg}"
                );
            }
            other => panic!("{len} action values for 3 envs should fail, got {other:?}"),
        }
    }
    v.step(&[0.1; 6])
        .expect("a batch of the right length works");
    assert!(
        VecEnv::new(scn, default_config(), 0, 0, false).is_err(),
        "an empty VecEnv is an error"
    );
}
