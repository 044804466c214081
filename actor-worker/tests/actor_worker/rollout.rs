//! One rollout path: the in-process trainer (`acrnav train`) and an actor-worker's collector,
//! given the same seed and the same policy, produce identical transitions, bit for bit: warm-up
//! actions, exploring actions, rewards, next observations and episode ends, with one-step and
//! with n-step returns (`agent.n_step`).

use std::path::Path;
use std::sync::Arc;

use acrnav_actor_worker::collector::Collector;
use acrnav_learner::train::{TrainConfig, Trainer, sitting_seed};
use acrnav_learner::{Algo, PolicyNet};
use acrnav_sim::Scenario;

const ENVS: usize = 4;
/// Vector steps: 10 of uniform warm-up, then 140 with the policy and exploration noise.
const WARMUP: u64 = 10 * ENVS as u64;
const STEPS: u64 = 150 * ENVS as u64;

fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path)
        .display()
        .to_string()
}

/// The navigation recipe (generated worlds, LiDAR history), shrunk to a short run without
/// updates, so the trainer's policy stays the one handed to the collector.
fn config(algo: Algo) -> TrainConfig {
    let path = repo("configs/nav.toml");
    let text = std::fs::read_to_string(&path).expect("configs/nav.toml");
    let mut cfg = TrainConfig::from_toml_str(&text, &path).expect("the recipe parses");
    cfg.algo = algo;
    cfg.seed = 7;
    cfg.scenario = repo("scenarios/gen-train.toml");
    cfg.agent.hidden = vec![32, 32];
    cfg.train.num_envs = ENVS;
    cfg.train.warmup_steps = WARMUP;
    cfg.train.total_env_steps = STEPS;
    cfg.train.updates_per_step = 0.0;
    cfg.train.eval_every = 0;
    cfg.train.checkpoint_every = 0;
    cfg.train.log_every = STEPS;
    cfg.validate().expect("valid test config");
    cfg
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn trainer_and_collector_produce_identical_transitions() {
    for (algo, n_step) in [(Algo::AcrTd3, 1), (Algo::Sac, 1), (Algo::AcrTd3, 3)] {
        let mut cfg = config(algo);
        cfg.agent.n_step = n_step;
        cfg.validate().expect("valid n-step config");
        let algo = format!("{algo:?}, n_step {n_step}");
        let dir = tempfile::tempdir().expect("temp dir");
        let mut trainer = Trainer::create(cfg.clone(), dir.path()).expect("trainer");
        trainer.run(&|| false, &mut |_| {}).expect("trainer runs");
        assert_eq!(
            trainer.agent().updates(),
            0,
            "{algo}: no update may change the policy"
        );
        let bytes = trainer.agent().policy_bytes().expect("policy bytes");
        let policy = PolicyNet::from_bytes(&bytes, "the trainer's policy").expect("policy");

        let scenario = Arc::new(Scenario::load(&cfg.scenario).expect("scenario"));
        let mut collector = Collector::new(
            scenario,
            Arc::new(cfg.env.clone()),
            ENVS,
            sitting_seed(cfg.seed, 1),
            cfg.agent.exploration_noise as f32,
            cfg.agent.returns(),
        )
        .expect("collector");
        while collector.env_steps() < STEPS {
            let warm = collector.env_steps() < WARMUP;
            collector
                .step((!warm).then_some(&policy))
                .expect("collector steps");
        }

        let replay = trainer.replay();
        let got = &collector.pending.transitions;
        // n-step returns hold back each environment's last n - 1 steps (and drop truncated
        // windows), so only one-step returns give exactly one transition per step.
        assert_eq!(
            got.len(),
            replay.len(),
            "{algo}: collector and trainer transitions"
        );
        if n_step == 1 {
            assert_eq!(replay.len(), STEPS as usize, "{algo}: trainer transitions");
        } else {
            assert!(
                replay.len() < STEPS as usize && replay.len() + ENVS * n_step >= STEPS as usize,
                "{algo}: {} transitions from {STEPS} steps",
                replay.len()
            );
        }
        let d = collector.obs_dim();
        for (k, t) in replay.iter().enumerate() {
            let row = |v: &[f32], w: usize| bits(&v[k * w..(k + 1) * w]);
            let at = format!("{algo}: transition {k} (vector step {})", k / ENVS);
            assert_eq!(bits(t.obs), row(&got.obs, d), "{at}: observation");
            assert_eq!(bits(t.action), row(&got.actions, 2), "{at}: action");
            assert_eq!(t.reward.to_bits(), got.rewards[k].to_bits(), "{at}: reward");
            assert_eq!(
                bits(t.next_obs),
                row(&got.next_obs, d),
                "{at}: next observation"
            );
            assert_eq!(t.terminated, got.terminated[k], "{at}: terminated");
            assert_eq!(t.truncated, got.truncated[k], "{at}: truncated");
        }
        // The run is long enough for the policy's actions to differ from the warm-up's and for
        // episodes to end, so the comparison covers both kinds of step and an environment reset.
        assert!(
            got.terminated.iter().any(|&t| t),
            "{algo}: some episode ended"
        );
        let warm_rows = WARMUP as usize * 2;
        assert!(
            got.actions[warm_rows..].iter().any(|a| a.abs() < 0.999),
            "{algo}: policy actions present"
        );
    }
}
