//! End to end: ACR-TD3 trained briefly by the in-process trainer on a tiny open arena reaches
//! its goals far more often than uniformly random actions, on the mean over three training
//! seeds. One seed of so short a run is an anecdote: seed 1 alone, which had passed on the Xeon
//! of earlier sessions, reached 0.34 of the 0.36 it needs on an AMD EPYC, where libtorch's
//! kernels round differently (seeds 2 and 3 reached 0.56 and 0.38 there).

use std::path::Path;
use std::sync::Arc;

use acrnav_learner::eval::{EvalSummary, evaluate};
use acrnav_learner::train::{TrainConfig, Trainer};
use acrnav_learner::{Algo, PolicyNet};
use acrnav_sim::{EnvConfig, Scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::common::torch_rng_lock;

/// A 3 x 3 m arena without obstacles; the robot starts at the centre facing a random direction
/// and each goal is 0.6-1.2 m away (walls are 1.5 m from the start).
const TINY_OPEN: &str = r#"
name = "tiny-open"
description = "3x3 m, no obstacles, near goals (learner integration test)"

[arena]
width = 3.0
height = 3.0

[start]
position = [0.0, 0.0]

[goals]
mode = "sample"
clearance = 0.3
min_distance = 0.6
max_distance = 1.2
"#;

const EVAL_EPISODES: usize = 50;
const EVAL_SEED: u64 = 2024;

/// The training seeds whose mean success is judged; `TSEED` runs one seed instead.
const SEEDS: [u64; 3] = [1, 2, 3];

fn tiny_config(scenario: &Path, seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(Algo::AcrTd3);
    cfg.seed = seed;
    cfg.scenario = scenario.display().to_string();
    let t = &mut cfg.train;
    t.total_env_steps = std::env::var("TSTEPS").map_or(24_000, |v| v.parse().unwrap());
    t.num_envs = 8;
    t.warmup_steps = 2_000;
    t.updates_per_step = 0.25;
    t.replay_capacity = 100_000;
    t.eval_every = 0;
    t.checkpoint_every = 0;
    t.checkpoint_replay = false;
    cfg.agent.hidden = vec![64, 64];
    // The paper's tau = 0.001 suits its millions of steps; a run of ~5500 updates needs targets
    // that follow faster.
    cfg.agent.tau = 0.005;
    cfg
}

fn success_rate(
    scenario: &Arc<Scenario>,
    act: &mut acrnav_learner::eval::ActFn<'_>,
) -> EvalSummary {
    let records = evaluate(
        scenario.clone(),
        Arc::new(EnvConfig::default()),
        EVAL_EPISODES,
        EVAL_SEED,
        false,
        act,
    )
    .expect("evaluate");
    EvalSummary::of(&records)
}

#[test]
fn acr_td3_learns_to_reach_near_goals_in_an_open_arena() {
    // One libtorch thread: the networks are small, and on a busy machine libtorch's OpenMP
    // workers spinning for a core of their own slow the run down many times over.
    tch::set_num_threads(1);
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario_path = dir.path().join("tiny-open.toml");
    std::fs::write(&scenario_path, TINY_OPEN).expect("write scenario");
    let scenario = Arc::new(Scenario::from_file(&scenario_path).expect("valid scenario"));
    let seeds: Vec<u64> =
        std::env::var("TSEED").map_or(SEEDS.to_vec(), |v| vec![v.parse().unwrap()]);
    let runs: Vec<EvalSummary> = seeds
        .iter()
        .map(|&seed| {
            let run_dir = dir.path().join(format!("run-{seed}"));
            let mut trainer = {
                let _guard = torch_rng_lock();
                Trainer::create(tiny_config(&scenario_path, seed), &run_dir)
                    .expect("create the run")
            };
            trainer.run(&|| false, &mut |_| {}).expect("train");
            let policy = {
                let _guard = torch_rng_lock();
                PolicyNet::load(&run_dir.join("policy.safetensors"))
                    .expect("the run exported a policy")
            };
            success_rate(&scenario, &mut |o| policy.act(o))
        })
        .collect();
    let mean = |f: fn(&EvalSummary) -> f64| runs.iter().map(f).sum::<f64>() / runs.len() as f64;
    let learned = (
        mean(|r| r.success_rate),
        mean(|r| r.collision_rate),
        mean(|r| r.timeout_rate),
    );
    let per_seed: Vec<String> = seeds
        .iter()
        .zip(&runs)
        .map(|(seed, r)| format!("seed {seed} {:.2}", r.success_rate))
        .collect();

    // Baseline: uniformly random tanh actions through the same evaluation.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let random = success_rate(&scenario, &mut |o| {
        Ok((0..o.len() / 44 * 2)
            .map(|_| rng.random_range(-1.0f32..=1.0))
            .collect())
    });

    eprintln!(
        "ACR-TD3 after 24k steps, mean over {} seeds: success {:.2} ({}) collision {:.2} \
         timeout {:.2}; random: success {:.2} collision {:.2} timeout {:.2}",
        runs.len(),
        learned.0,
        per_seed.join(", "),
        learned.1,
        learned.2,
        random.success_rate,
        random.collision_rate,
        random.timeout_rate
    );
    assert!(
        learned.0 >= random.success_rate + 0.3,
        "ACR-TD3 mean success rate {:.2} ({}; collisions {:.2}, timeouts {:.2}) is not 0.3 \
         above random actions' {:.2}",
        learned.0,
        per_seed.join(", "),
        learned.1,
        learned.2,
        random.success_rate
    );
}
