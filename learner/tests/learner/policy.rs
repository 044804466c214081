//! The inference policy file: export, load, identical actions, refusal of other files and of bad
//! observations, and evaluation of a fixed policy being reproducible.

use std::path::Path;
use std::sync::Arc;

use acrnav_learner::config::MatmulPrecision;
use acrnav_learner::eval::{EpisodeRecord, evaluate};
use acrnav_learner::{Agent, AgentConfig, Algo, LearnerError, PolicyNet};
use acrnav_sim::{EnvConfig, Scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use super::common::{LAYOUT, OBS_DIM, random_batches, random_obs, small_config, torch_rng_lock};

fn trained(algo: Algo, seed: u64) -> Agent {
    trained_at(algo, seed, MatmulPrecision::F32)
}

fn trained_at(algo: Algo, seed: u64, matmul: MatmulPrecision) -> Agent {
    let cfg = AgentConfig {
        matmul,
        ..small_config()
    };
    let mut a = {
        let _guard = torch_rng_lock();
        Agent::new(algo, cfg, LAYOUT, seed).expect("valid config")
    };
    for b in &random_batches(seed + 100, 4, 64) {
        let _ = a.update(b);
    }
    a
}

fn load(path: &Path) -> Result<PolicyNet, LearnerError> {
    let _guard = torch_rng_lock();
    PolicyNet::load(path)
}

/// Also under `agent.matmul = "bf16"`: the agent learns with bf16 products but acts in fp32, as
/// the exported policy does.
#[test]
fn an_exported_policy_acts_exactly_as_the_agent() {
    let cases = [Algo::AcrTd3, Algo::Ddpg, Algo::Sac]
        .into_iter()
        .flat_map(|a| [(a, MatmulPrecision::F32), (a, MatmulPrecision::Bf16)]);
    for (algo, matmul) in cases {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("policy.safetensors");
        let mut agent = trained_at(algo, 40, matmul);
        agent.export_policy(&path).expect("export");
        let policy = load(&path).expect("load the exported policy");
        assert_eq!(policy.algo(), algo, "algorithm in the metadata");
        assert_eq!(policy.layout(), &LAYOUT, "layout in the metadata");
        assert_eq!(policy.hidden(), &[32, 32], "hidden widths in the metadata");

        let mut rng = ChaCha8Rng::seed_from_u64(41);
        for n in [1, 7] {
            let obs = random_obs(&mut rng, n);
            let want = agent.act(&obs, false).expect("agent acts");
            let got = policy.act(&obs).expect("policy acts");
            assert_eq!(got.len(), 2 * n);
            assert!(
                got.iter().all(|a| (-1.0..=1.0).contains(a)),
                "{algo:?}: actions outside [-1, 1]: {got:?}"
            );
            assert_eq!(
                got, want,
                "{algo:?} ({matmul:?}): policy file and agent disagree on {n} observations"
            );
        }
    }
}

/// `agent.matmul = "auto"` learns exactly as the precision it resolves to on this CPU (bf16 with
/// AVX512-BF16, fp32 without), the same four updates from the same seed.
#[test]
fn auto_precision_learns_as_the_precision_it_resolves_to() {
    let resolved = MatmulPrecision::Auto.resolved();
    let mut auto = trained_at(Algo::AcrTd3, 42, MatmulPrecision::Auto);
    let mut same = trained_at(Algo::AcrTd3, 42, resolved);
    let obs = random_obs(&mut ChaCha8Rng::seed_from_u64(43), 7);
    assert_eq!(
        auto.act(&obs, false).expect("auto acts"),
        same.act(&obs, false).expect("resolved acts"),
        "auto and {} trained apart",
        resolved.name()
    );
}

fn assert_refused(path: &Path, expect: &str) {
    match load(path) {
        Ok(_) => panic!("{} loaded as a policy", path.display()),
        Err(e @ LearnerError::Checkpoint { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&path.display().to_string()) && msg.contains(expect),
                "error should name {} and say `{expect}`: {msg}",
                path.display()
            );
        }
        Err(e) => panic!(
            "expected a checkpoint error for {}, got {e}",
            path.display()
        ),
    }
}

#[test]
fn files_that_are_not_policies_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");

    let random = dir.path().join("random.bin");
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let bytes: Vec<u8> = (0..4096).map(|_| rng.random()).collect();
    std::fs::write(&random, bytes).expect("write");
    assert_refused(&random, "not a safetensors file");

    let plain = dir.path().join("plain.safetensors");
    let t = Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
    Tensor::write_safetensors(&[("pi.l0.weight", &t)], &plain).expect("write");
    assert_refused(&plain, "no metadata");

    // An agent checkpoint is a safetensors file too, but not a policy.
    let agent = trained(Algo::Td3, 43);
    let ck = dir.path().join("checkpoint");
    agent.save(&ck).expect("save");
    assert_refused(&ck.join("agent.safetensors"), "no metadata");

    match load(&dir.path().join("absent.safetensors")) {
        Err(LearnerError::Io { path, .. }) => assert!(path.ends_with("absent.safetensors")),
        other => panic!("expected an I/O error for a missing file, got {other:?}"),
    }
}

#[test]
fn bad_observations_are_rejected_as_input_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("policy.safetensors");
    let mut agent = trained(Algo::AcrTd3, 44);
    agent.export_policy(&path).expect("export");
    let policy = load(&path).expect("load");
    let mut rng = ChaCha8Rng::seed_from_u64(45);
    let good = random_obs(&mut rng, 2);

    let cases: [(&str, Vec<f32>); 5] = [
        ("one value short", good[..OBS_DIM - 1].to_vec()),
        (
            "one and a half rows",
            good[..OBS_DIM + OBS_DIM / 2].to_vec(),
        ),
        ("empty", Vec::new()),
        ("NaN", {
            let mut o = good.clone();
            o[OBS_DIM + 3] = f32::NAN;
            o
        }),
        ("infinity", {
            let mut o = good.clone();
            o[OBS_DIM - 1] = f32::INFINITY;
            o
        }),
    ];
    for (what, obs) in &cases {
        match policy.act(obs) {
            Err(LearnerError::Input(msg)) => assert!(!msg.is_empty()),
            other => panic!("{what}: expected LearnerError::Input, got {other:?}"),
        }
    }
    for (what, obs) in &cases[..3] {
        assert!(
            matches!(agent.act(obs, false), Err(LearnerError::Input(_))),
            "{what}: Agent::act should reject the length too"
        );
    }
    assert!(policy.act(&good).is_ok(), "the unmodified rows are fine");
}

/// The fields of a record that must reproduce.
fn key(r: &EpisodeRecord) -> impl PartialEq + std::fmt::Debug {
    (
        r.outcome,
        r.steps,
        r.time.to_bits(),
        r.path_length.to_bits(),
        r.episode_return.to_bits(),
        r.spun,
        r.goal.map(f32::to_bits),
    )
}

#[test]
fn evaluating_a_fixed_policy_twice_gives_identical_records() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("policy.safetensors");
    trained(Algo::AcrTd3, 46)
        .export_policy(&path)
        .expect("export");
    let scenario = Arc::new(Scenario::builtin("train").expect("built-in scenario"));
    let config = Arc::new(EnvConfig::default());
    let run = |seed: u64| {
        // A fresh load each time: the file alone fixes the behaviour.
        let policy = load(&path).expect("load");
        evaluate(scenario.clone(), config.clone(), 6, seed, false, &mut |o| {
            policy.act(o)
        })
        .expect("evaluate")
    };
    let (a, b) = (run(7), run(7));
    assert_eq!(a.len(), 6);
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(
            key(x),
            key(y),
            "episode {k} differs between two evaluations"
        );
    }
    // The seed matters (the goals are drawn from it), so the comparison above is not vacuous.
    let c = run(8);
    assert!(
        a.iter().zip(&c).any(|(x, y)| x.goal != y.goal),
        "another seed should draw other goals"
    );
}

#[test]
fn policy_bytes_equal_the_file_and_load_from_memory() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("policy.safetensors");
    let mut agent = trained(Algo::Td3, 44);
    agent.export_policy(&path).expect("export");
    let bytes = agent.policy_bytes().expect("bytes");
    // Same content as the file (the metadata's key order may differ, so compare by meaning).
    assert_eq!(bytes.len(), std::fs::read(&path).expect("read").len());
    let policy = {
        let _guard = torch_rng_lock();
        PolicyNet::from_bytes(&bytes, "policy v1").expect("parse")
    };
    let from_file = load(&path).expect("load");
    let mut rng = ChaCha8Rng::seed_from_u64(45);
    let obs = random_obs(&mut rng, 3);
    let want = agent.act(&obs, false).expect("agent acts");
    assert_eq!(policy.act(&obs).expect("act"), want);
    assert_eq!(from_file.act(&obs).expect("act"), want);
    let err = PolicyNet::from_bytes(&bytes[..bytes.len() / 2], "policy v2").expect_err("truncated");
    assert!(
        err.to_string().contains("policy v2"),
        "error does not name the source: {err}"
    );
}

#[test]
fn a_policy_carries_its_env_config_and_refuses_another_observation() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("policy.safetensors");
    let mut env = EnvConfig::default();
    env.observation.goal_norm = acrnav_sim::GoalNorm::Constant;
    env.reward.goal_progress_coef = 50.0;
    let mut agent = trained(Algo::Td3, 7);
    agent.set_env_config(env.clone());
    agent.export_policy(&path).expect("export");
    let policy = load(&path).expect("load");
    assert_eq!(policy.env_config(), Some(&env));
    policy.check_env(&env).expect("its own settings fit");
    // Another reward fits (it does not change what the policy reads) ...
    let mut other_reward = env;
    other_reward.reward.goal_progress_coef = 0.0;
    policy
        .check_env(&other_reward)
        .expect("reward is not observed");
    // ... another observation does not, and the error says what differs.
    let err = policy
        .check_env(&EnvConfig::default())
        .expect_err("diagonal normalisation is another observation");
    assert!(err.to_string().contains("env.observation"), "{err}");
    // A file written without settings stands for the defaults.
    let bare = dir.path().join("bare.safetensors");
    trained(Algo::Td3, 8).export_policy(&bare).expect("export");
    let bare = load(&bare).expect("load");
    assert_eq!(bare.env_config(), None);
    assert_eq!(bare.trained_env_config(), EnvConfig::default());
}

#[test]
fn the_evaluation_counts_the_steps_driven_in_reverse() {
    // A policy that always commands full reverse: every step reverses with a reverse limit,
    // none without one (the command clamps to 0).
    let scenario = Arc::new(Scenario::builtin("train").expect("built-in scenario"));
    for (v_min, want) in [(-0.25f32, 1.0), (0.0, 0.0)] {
        let mut config = EnvConfig::default();
        config.robot.v_min = v_min;
        let mut act = |obs: &[f32]| Ok(vec![-1.0f32; obs.len() / OBS_DIM * 2]);
        let records =
            evaluate(scenario.clone(), Arc::new(config), 4, 7, false, &mut act).expect("evaluate");
        let s = acrnav_learner::eval::EvalSummary::of(&records);
        assert_eq!(s.reverse_step_share, Some(want), "v_min {v_min}");
        let steps: u32 = records.iter().map(|r| r.steps).sum();
        let reversed: u32 = records.iter().map(|r| r.reverse_steps).sum();
        assert_eq!(reversed, if v_min < 0.0 { steps } else { 0 });
    }
}

/// A set in which no episode succeeds (a policy that only turns in place) has no mean path or
/// time; its summary says NaN, JSON holds that as `null`, and the summary read back from its
/// JSON says NaN again instead of refusing the file (as `acrnav report` did on such an eval.json).
#[test]
fn a_summary_without_successes_survives_its_json() {
    let scenario = Arc::new(Scenario::builtin("train").expect("built-in scenario"));
    let mut act = |obs: &[f32]| {
        Ok((0..obs.len() / OBS_DIM)
            .flat_map(|_| [-1.0f32, 1.0])
            .collect())
    };
    let records = evaluate(
        scenario,
        Arc::new(EnvConfig::default()),
        4,
        7,
        false,
        &mut act,
    )
    .expect("evaluate");
    let s = acrnav_learner::eval::EvalSummary::of(&records);
    assert_eq!(s.success_rate, 0.0, "turning in place reached a goal");
    let json = serde_json::to_string(&s).expect("serialise");
    assert!(json.contains("\"mean_path_efficiency\":null"), "{json}");
    let back: acrnav_learner::eval::EvalSummary = serde_json::from_str(&json).expect("read back");
    for (name, x) in [
        ("mean_success_path", back.mean_success_path),
        ("mean_path_efficiency", back.mean_path_efficiency),
        ("mean_time_to_goal", back.mean_time_to_goal),
    ] {
        assert!(x.is_nan(), "{name}: {x}");
    }
    assert_eq!(
        (back.episodes, back.timeout_rate),
        (s.episodes, s.timeout_rate)
    );
}
