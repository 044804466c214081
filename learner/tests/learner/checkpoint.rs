//! Agent checkpoints: a save / load round trip continues bit for bit (updates, weights, targets,
//! exploration noise), and damaged checkpoints are refused with an error naming the file.

use std::path::Path;

use acrnav_learner::{Agent, Algo, LearnerError, TensorBatch, UpdateStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use super::common::{
    LAYOUT, assert_bit_identical, random_batches, random_obs, small_config, torch_rng_lock, values,
};

/// What an agent does next: exploring actions, then three updates.
#[derive(Debug, PartialEq)]
struct Continuation {
    explore: Vec<f32>,
    stats: Vec<UpdateStats>,
    actor: Vec<f32>,
    critics: Vec<Vec<f32>>,
    target_critics: Vec<Vec<f32>>,
    target_actor: Option<Vec<f32>>,
    alpha: Option<f64>,
}

fn continue_agent(a: &mut Agent, obs: &[f32], batches: &[TensorBatch]) -> Continuation {
    let explore = a.act(obs, true).expect("valid observations");
    let stats = batches.iter().map(|b| a.update(b)).collect();
    Continuation {
        explore,
        stats,
        actor: values(&a.actor_flat()),
        critics: a.critic_flats().iter().map(values).collect(),
        target_critics: a.target_critic_flats().iter().map(values).collect(),
        target_actor: a.target_actor_flat().as_ref().map(values),
        alpha: a.alpha(),
    }
}

fn assert_same_continuation(algo: Algo, a: &Continuation, b: &Continuation) {
    assert_bit_identical(
        &format!("{algo:?}: exploring actions"),
        &a.explore,
        &b.explore,
    );
    for (k, (x, y)) in a.stats.iter().zip(&b.stats).enumerate() {
        assert_eq!(x, y, "{algo:?}: stats of update {} after the save", k + 1);
    }
    assert_bit_identical(&format!("{algo:?}: actor"), &a.actor, &b.actor);
    for (k, (x, y)) in a.critics.iter().zip(&b.critics).enumerate() {
        assert_bit_identical(&format!("{algo:?}: critic q{}", k + 1), x, y);
    }
    for (k, (x, y)) in a.target_critics.iter().zip(&b.target_critics).enumerate() {
        assert_bit_identical(&format!("{algo:?}: target critic q{}", k + 1), x, y);
    }
    if let (Some(x), Some(y)) = (&a.target_actor, &b.target_actor) {
        assert_bit_identical(&format!("{algo:?}: target actor"), x, y);
    }
    assert_eq!(a.alpha, b.alpha, "{algo:?}: alpha");
    // Everything above, in one comparison (catches a field added later without a check).
    assert_eq!(a, b, "{algo:?}: continuations differ");
}

/// A trained-for-`n` agent saved into `dir`; returns the agent (still usable).
fn trained_and_saved(algo: Algo, n: usize, dir: &Path) -> Agent {
    let mut a = {
        let _guard = torch_rng_lock();
        Agent::new(algo, small_config(), LAYOUT, 21).expect("valid config")
    };
    for b in &random_batches(30, n, 64) {
        let _ = a.update(b);
    }
    a.save(dir).expect("save");
    a
}

#[test]
fn resume_continues_bit_for_bit() {
    for algo in [Algo::AcrTd3, Algo::Sac] {
        let dir = tempfile::tempdir().expect("temp dir");
        // 5 updates before the save: the three after it are an actor step, a critic-only step
        // and an actor step for ACR-TD3.
        let mut original = trained_and_saved(algo, 5, dir.path());
        let mut loaded = {
            let _guard = torch_rng_lock();
            Agent::load(dir.path()).expect("load the checkpoint just written")
        };
        assert_eq!(loaded.algo(), algo);
        assert_eq!(loaded.updates(), 5, "{algo:?}: update counter restored");
        assert_eq!(loaded.config(), original.config(), "{algo:?}: config");
        assert_eq!(loaded.layout(), original.layout(), "{algo:?}: layout");

        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let obs = random_obs(&mut rng, 4);
        let after = random_batches(32, 3, 64);
        let a = continue_agent(&mut original, &obs, &after);
        let b = continue_agent(&mut loaded, &obs, &after);
        assert_same_continuation(algo, &a, &b);
        if algo == Algo::AcrTd3 {
            let actor_steps: Vec<bool> = a.stats.iter().map(|s| s.actor_loss.is_some()).collect();
            assert_eq!(
                actor_steps,
                [true, false, true],
                "updates 6-8 alternate actor and critic-only steps"
            );
        }
    }
}

fn load_err(dir: &Path) -> String {
    let _guard = torch_rng_lock();
    match Agent::load(dir) {
        Ok(_) => panic!("a damaged checkpoint in {} loaded", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_truncated_weights_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let _ = trained_and_saved(Algo::AcrTd3, 1, dir.path());
    let weights = dir.path().join("agent.safetensors");
    let len = std::fs::metadata(&weights).expect("weights written").len();
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(&weights)
        .expect("open weights");
    f.set_len(len / 2).expect("truncate");
    drop(f);
    let msg = load_err(dir.path());
    assert!(
        msg.contains(&weights.display().to_string()),
        "error should name {}: {msg}",
        weights.display()
    );
}

#[test]
fn a_missing_tensor_is_refused_naming_file_and_tensor() {
    let dir = tempfile::tempdir().expect("temp dir");
    let _ = trained_and_saved(Algo::AcrTd3, 2, dir.path());
    let weights = dir.path().join("agent.safetensors");
    let tensors = Tensor::read_safetensors(&weights).expect("readable");
    assert!(
        tensors.iter().any(|(n, _)| n == "critic.q2"),
        "precondition: the checkpoint holds `critic.q2`; it holds {:?}",
        tensors.iter().map(|(n, _)| n).collect::<Vec<_>>()
    );
    let kept: Vec<(String, Tensor)> = tensors
        .into_iter()
        .filter(|(n, _)| n != "critic.q2")
        .collect();
    Tensor::write_safetensors(&kept, &weights).expect("rewrite");
    let msg = load_err(dir.path());
    assert!(
        msg.contains(&weights.display().to_string()) && msg.contains("critic.q2"),
        "error should name {} and `critic.q2`: {msg}",
        weights.display()
    );
}

#[test]
fn a_checkpoint_of_another_network_size_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let _ = trained_and_saved(Algo::Td3, 1, dir.path());
    let json = dir.path().join("agent.json");
    let text = std::fs::read_to_string(&json).expect("agent.json written");
    let mut state: serde_json::Value = serde_json::from_str(&text).expect("json");
    state["config"]["hidden"] = serde_json::json!([16, 16]);
    std::fs::write(&json, state.to_string()).expect("rewrite agent.json");
    let msg = load_err(dir.path());
    assert!(
        msg.contains("agent.safetensors") && msg.contains("shape"),
        "error should name the weights file and the shape mismatch: {msg}"
    );
}

#[test]
fn a_missing_or_corrupt_state_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let msg = load_err(dir.path());
    assert!(
        msg.contains("agent.json"),
        "loading an empty folder should name agent.json: {msg}"
    );

    let _ = trained_and_saved(Algo::Sac, 1, dir.path());
    let json = dir.path().join("agent.json");
    std::fs::write(&json, "{ not json").expect("overwrite");
    let _guard = torch_rng_lock();
    match Agent::load(dir.path()) {
        Err(LearnerError::Checkpoint { path, .. }) => {
            assert_eq!(path, json.display().to_string(), "error names the file");
        }
        other => panic!("expected a checkpoint error for broken JSON, got {other:?}"),
    }
}

/// A trainer's checkpoint holds its replay buffer only with `train.checkpoint_replay`. Without it
/// a resume starts at the saved step count from an empty buffer: not an exact continuation, which
/// `acrnav train --resume` warns about by this very condition.
#[test]
fn a_resume_keeps_the_replay_buffer_only_when_it_was_checkpointed() {
    use acrnav_learner::train::{TrainConfig, Trainer};
    for with_replay in [true, false] {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut cfg = TrainConfig::new(Algo::Td3);
        cfg.agent.hidden = vec![16, 16];
        let t = &mut cfg.train;
        t.total_env_steps = 400;
        t.num_envs = 4;
        t.warmup_steps = 400;
        t.updates_per_step = 0.0;
        t.replay_capacity = 1_000;
        t.eval_every = 0;
        t.checkpoint_every = 0;
        t.checkpoint_replay = with_replay;
        t.log_every = 400;
        let mut trainer = {
            let _guard = torch_rng_lock();
            Trainer::create(cfg, dir.path()).expect("create the run")
        };
        trainer.run(&|| false, &mut |_| {}).expect("train");
        let held = trainer.replay().len();
        assert!(held >= 400, "the run stored its transitions ({held})");
        let resumed = {
            let _guard = torch_rng_lock();
            Trainer::resume(dir.path()).expect("resume")
        };
        assert_eq!(resumed.env_steps(), trainer.env_steps(), "steps restored");
        let expected = if with_replay { held } else { 0 };
        assert_eq!(
            resumed.replay().len(),
            expected,
            "checkpoint_replay = {with_replay}: transitions after the resume"
        );
    }
}
