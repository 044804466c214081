//! Training configuration from TOML: unknown keys and out-of-range values are refused with the
//! key named, and the defaults are the paper's Table 1.

use acrnav_learner::config::MatmulPrecision;
use acrnav_learner::train::TrainConfig;
use acrnav_learner::{Algo, LearnerError};

fn parse(text: &str) -> Result<TrainConfig, LearnerError> {
    TrainConfig::from_toml_str(text, "test.toml")
}

#[test]
fn unknown_keys_are_refused_with_the_key_named() {
    for (section, key) in [
        ("agent", "learning_rate"),
        ("agent.acr", "smoothness"),
        ("agent.sac", "alpha0"),
        ("train", "total_steps"),
        ("env.lidar", "rays"),
        ("env.robot", "vmax"),
    ] {
        let text = format!("algo = \"acr-td3\"\n[{section}]\n{key} = 1\n");
        match parse(&text) {
            Ok(_) => panic!("[{section}] {key} was accepted"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(key) && msg.contains("test.toml"),
                    "[{section}] {key}: error should name the key and the document: {msg}"
                );
            }
        }
    }
    let msg = parse("algo = \"acr-td3\"\nepochs = 3\n")
        .expect_err("top-level unknown key")
        .to_string();
    assert!(msg.contains("epochs"), "{msg}");
}

#[test]
fn out_of_range_values_name_their_field() {
    for (text, field) in [
        ("[agent]\ngamma = 1.5", "agent.gamma"),
        ("[agent]\ntau = 0.0", "agent.tau"),
        ("[agent]\nn_step = 0", "agent.n_step"),
        ("[agent]\nn_step = 11", "agent.n_step"),
        (
            "[agent]\ntarget_min_weight = 1.5",
            "agent.target_min_weight",
        ),
        (
            "[agent]\ntarget_min_weight = -0.1",
            "agent.target_min_weight",
        ),
        ("[agent]\nhidden = []", "agent.hidden"),
        ("[agent.acr]\nsmooth_coef = -1.0", "agent.acr.smooth_coef"),
        ("[agent.sac]\ninit_alpha = 0.0", "agent.sac.init_alpha"),
        ("[train]\nnum_envs = 0", "train.num_envs"),
    ] {
        match parse(&format!("algo = \"acr-td3\"\n{text}\n")) {
            Err(LearnerError::Config {
                field: got,
                message,
            }) => {
                assert_eq!(got, field, "`{text}`: {message}");
            }
            other => panic!("`{text}`: expected a config error on {field}, got {other:?}"),
        }
        let msg = parse(&format!("algo = \"acr-td3\"\n{text}\n"))
            .expect_err("refused")
            .to_string();
        assert!(msg.contains(field), "the message names {field}: {msg}");
    }
}

#[test]
fn matmul_precision_reads_f32_and_bf16_and_refuses_others() {
    let default = parse("algo = \"acr-td3\"\n").expect("defaults");
    assert_eq!(
        default.agent.matmul,
        MatmulPrecision::F32,
        "fp32 by default"
    );
    let bf = parse("algo = \"acr-td3\"\n[agent]\nmatmul = \"bf16\"\n").expect("bf16");
    assert_eq!(bf.agent.matmul, MatmulPrecision::Bf16);
    let msg = parse("algo = \"acr-td3\"\n[agent]\nmatmul = \"fp16\"\n")
        .expect_err("fp16 is not a precision")
        .to_string();
    assert!(
        msg.contains("fp16") && msg.contains("matmul") && msg.contains("bf16"),
        "the error names the value, the key and the choices: {msg}"
    );
}

/// `agent.flush_denormal`: off by default, a boolean, anything else refused with the key named.
#[test]
fn flush_denormal_is_off_by_default_and_a_boolean() {
    let default = parse("algo = \"acr-td3\"\n").expect("defaults");
    assert!(!default.agent.flush_denormal, "off by default");
    let on = parse("algo = \"td3\"\n[agent]\nflush_denormal = true\n").expect("on");
    assert!(on.agent.flush_denormal);
    let msg = parse("algo = \"td3\"\n[agent]\nflush_denormal = \"yes\"\n")
        .expect_err("a string is not a boolean")
        .to_string();
    assert!(
        msg.contains("flush_denormal") && msg.contains("boolean"),
        "the error says what is wrong: {msg}"
    );
}

/// A document that does not parse is named as the document, not as a field of it.
#[test]
fn a_parse_error_names_the_document() {
    match parse("algo = \"td3\"\n[agent]\nbatch_size = \"many\"\n") {
        Err(LearnerError::Parse { origin, message }) => {
            assert_eq!(origin, "test.toml");
            assert!(
                message.contains("batch_size"),
                "the key is named: {message}"
            );
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let msg = parse("algo = \"td3\"\n[agent\n")
        .expect_err("syntax")
        .to_string();
    assert!(
        msg.starts_with("test.toml: ") && !msg.contains("config field"),
        "{msg}"
    );
}

/// `auto` resolves to this CPU's precision: bf16 where the kernel lists `avx512_bf16` among the
/// CPU's flags, fp32 where it does not; `f32` and `bf16` are themselves on every CPU.
#[test]
fn matmul_auto_resolves_to_what_this_cpu_has() {
    let auto = parse("algo = \"acr-td3\"\n[agent]\nmatmul = \"auto\"\n").expect("auto");
    assert_eq!(auto.agent.matmul, MatmulPrecision::Auto);
    assert_eq!("auto".parse::<MatmulPrecision>(), Ok(MatmulPrecision::Auto));
    for p in [MatmulPrecision::F32, MatmulPrecision::Bf16] {
        assert_eq!(p.resolved(), p);
    }
    let Ok(cpuinfo) = std::fs::read_to_string("/proc/cpuinfo") else {
        // Not Linux: nothing to check the detection against.
        return;
    };
    let has_bf16 = cpuinfo
        .lines()
        .filter(|l| l.starts_with("flags"))
        .any(|l| l.split_whitespace().any(|f| f == "avx512_bf16"));
    let expected = if has_bf16 {
        MatmulPrecision::Bf16
    } else {
        MatmulPrecision::F32
    };
    assert_eq!(
        MatmulPrecision::Auto.resolved(),
        expected,
        "auto against /proc/cpuinfo's flags (avx512_bf16 listed: {has_bf16})"
    );
}

#[test]
fn an_unknown_algorithm_is_refused() {
    let msg = parse("algo = \"ppo\"\n").expect_err("ppo").to_string();
    assert!(msg.contains("ppo"), "{msg}");
}

#[test]
fn defaults_are_the_papers_table_1() {
    let cfg = parse("algo = \"acr-td3\"\n").expect("minimal config");
    assert_eq!(cfg.algo, Algo::AcrTd3);
    let a = &cfg.agent;
    assert_eq!(a.actor_lr, 5e-4, "actor learning rate");
    assert_eq!(a.critic_lr, 5e-4, "critic learning rate");
    assert_eq!(a.gamma, 0.97, "discount");
    assert_eq!(a.n_step, 1, "one-step TD targets");
    assert_eq!(a.bootstrap_discount(), 0.97, "one-step bootstrap discount");
    assert_eq!(a.tau, 0.001, "soft update rate");
    assert_eq!(a.batch_size, 256, "batch size");
    assert_eq!(cfg.train.replay_capacity, 2_000_000, "replay capacity");
    let layout = cfg.layout();
    assert_eq!(
        (
            layout.sectors,
            layout.range_max,
            layout.v_max,
            layout.omega_max
        ),
        (40, 3.5, 0.5, 2.0),
        "observation layout of the default simulator"
    );
    assert!((layout.dt - 0.1).abs() < 1e-6, "control step {}", layout.dt);
    assert_eq!(
        cfg,
        TrainConfig::new(Algo::AcrTd3),
        "TOML and code defaults agree"
    );
}

#[test]
fn a_written_config_reads_back_equal() {
    // Trainer::create writes config.toml this way and Trainer::resume reads it back.
    let mut cfg = TrainConfig::new(Algo::Sac);
    cfg.agent.sac.target_entropy = Some(-1.5);
    cfg.agent.hidden = vec![64, 32];
    cfg.train.eval_scenarios = vec!["env1".into()];
    let text = toml::to_string_pretty(&cfg).expect("serialise");
    let back = parse(&text).expect("parse what was written");
    assert_eq!(back, cfg, "round trip through:\n{text}");
}

/// `--transport` and `distributed.transport` spell the transports the same way: every name
/// parses from a flag and from the config to the same value, and anything else is refused with
/// the choices named.
#[test]
fn transport_names_agree_between_flags_and_config() {
    use acrnav_learner::train::Transport;
    for transport in Transport::ALL {
        let name = transport.name();
        assert_eq!(name.parse::<Transport>(), Ok(transport), "flag `{name}`");
        assert_eq!(transport.to_string(), name);
        let cfg = parse(&format!(
            "algo = \"td3\"\n[distributed]\ntransport = \"{name}\"\n"
        ))
        .expect(name);
        assert_eq!(cfg.distributed.transport, transport, "config `{name}`");
    }
    let err = "tcp".parse::<Transport>().expect_err("tcp is no transport");
    assert!(err.contains("shm, grpc or auto"), "{err}");
}

/// Every training config committed under `configs/` (the recipe, the hour's recipe, the paper
/// protocol, each ablation) parses and validates, and names training and evaluation scenarios
/// that load: a typo in an ablation shows here, not an hour into a session's runs.
#[test]
fn every_committed_training_config_loads_with_its_scenario() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut paths = vec![
        root.join("configs/nav.toml"),
        root.join("configs/nav-hour.toml"),
        root.join("configs/repro.toml"),
    ];
    let ablations = std::fs::read_dir(root.join("configs/ablations")).expect("configs/ablations");
    paths.extend(
        ablations
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml")),
    );
    assert!(paths.len() > 3, "no ablation configs found");
    for path in paths {
        let cfg = TrainConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // Scenario paths are relative to the repository root, where the scripts run.
        for name in std::iter::once(&cfg.scenario).chain(&cfg.train.eval_scenarios) {
            let file = root.join(name);
            let arg = if file.exists() {
                file.display().to_string()
            } else {
                name.clone()
            };
            acrnav_sim::scenario::Scenario::load(&arg)
                .unwrap_or_else(|e| panic!("{}: scenario {name}: {e}", path.display()));
        }
    }
}

/// The recipe (`configs/nav.toml`) and the config at `path` (relative to the repository root),
/// for the tests below that say how a committed copy of the recipe may differ from it.
fn the_recipe_and(path: &str) -> (TrainConfig, TrainConfig) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let recipe = TrainConfig::load(&root.join("configs/nav.toml")).expect("the recipe");
    let other = TrainConfig::load(&root.join(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    (recipe, other)
}

/// The gradient updates a config's run makes, nominally: its steps times its update ratio.
fn updates(c: &TrainConfig) -> f64 {
    c.train.total_env_steps as f64 * c.train.updates_per_step
}

/// A 4.8M-step arm at `path`: twice `base`'s steps at the 2.4M runs' update count (the recipe's
/// 600K updates on twice its data), returned with its steps set back to `base`'s so that the
/// caller compares the rest.
fn at_twice_the_steps_with_the_2400k_updates(base: &TrainConfig, path: &str) -> TrainConfig {
    let (_, long) = the_recipe_and("configs/ablations/nav-budget-2400k.toml");
    let (_, mut arm) = the_recipe_and(path);
    assert_eq!(updates(&arm), updates(&long), "{path}");
    assert_eq!(
        arm.train.total_env_steps,
        2 * base.train.total_env_steps,
        "{path}"
    );
    arm.train.total_env_steps = base.train.total_env_steps;
    arm
}

/// The recipe at 600k (`configs/ablations/nav-600k.toml`: what `results/runs/nav/` trained with
/// and every 600k ablation is judged against) and at 1.2M (`configs/ablations/nav-1200k.toml`:
/// what the `budget-1200k` runs, the headline of rounds 14-16, trained with) are the recipe
/// (`configs/nav.toml`, 2.4M steps since round 17's last arm) with only the budget changed: an
/// edit to one of them alone fails here.
#[test]
fn the_600k_and_1200k_recipes_are_the_recipe_at_a_quarter_and_half_its_budget() {
    for (path, steps) in [
        ("configs/ablations/nav-600k.toml", 600_000),
        ("configs/ablations/nav-1200k.toml", 1_200_000),
    ] {
        let (recipe, mut base) = the_recipe_and(path);
        assert_eq!(recipe.train.total_env_steps, 2_400_000);
        assert_eq!(base.train.total_env_steps, steps, "{path}");
        base.train.total_env_steps = recipe.train.total_env_steps;
        assert_eq!(
            base, recipe,
            "{path} differs from nav.toml beyond the budget"
        );
    }
}

/// The 2.4M runs' config (`configs/ablations/nav-budget-2400k.toml`, round 15's ablation, the
/// recipe since round 17) is the recipe with the replay buffer checkpointed (so that its runs,
/// longer than a session, resume with their buffer), nothing else: an edit to the recipe alone
/// fails here.
#[test]
fn the_2400k_runs_config_is_the_recipe_with_its_replay_checkpointed() {
    let (recipe, mut long) = the_recipe_and("configs/ablations/nav-budget-2400k.toml");
    assert_eq!(long.train.total_env_steps, recipe.train.total_env_steps);
    assert!(long.train.checkpoint_replay && !recipe.train.checkpoint_replay);
    long.train.checkpoint_replay = recipe.train.checkpoint_replay;
    assert_eq!(
        long, recipe,
        "nav-budget-2400k.toml differs from nav.toml beyond checkpoint_replay"
    );
}

/// The hour's one-field arms are the hour's recipe (`configs/nav-hour.toml`) with that field
/// changed, nothing else: three-step returns (`configs/ablations/nav-sixty-nstep3.toml`,
/// `agent.n_step` 3) and bf16 matrix products (`configs/ablations/nav-sixty-bf16.toml`,
/// `agent.matmul` bf16). An edit to the hour's recipe alone fails here.
#[test]
fn the_hours_one_field_arms_are_the_hours_recipe_with_that_field_changed() {
    // Each case checks the hour's and the arm's value of its field and puts the hour's back.
    type PutBack = fn(&TrainConfig, &mut TrainConfig) -> bool;
    let cases: [(&str, &str, PutBack); 2] = [
        ("nav-sixty-nstep3.toml", "agent.n_step", |hour, arm| {
            let as_stated = (hour.agent.n_step, arm.agent.n_step) == (1, 3);
            arm.agent.n_step = hour.agent.n_step;
            as_stated
        }),
        ("nav-sixty-bf16.toml", "agent.matmul", |hour, arm| {
            let as_stated = (hour.agent.matmul, arm.agent.matmul)
                == (MatmulPrecision::F32, MatmulPrecision::Bf16);
            arm.agent.matmul = hour.agent.matmul;
            as_stated
        }),
    ];
    let (_, hour) = the_recipe_and("configs/nav-hour.toml");
    for (file, field, put_back) in cases {
        let (_, mut arm) = the_recipe_and(&format!("configs/ablations/{file}"));
        assert!(
            put_back(&hour, &mut arm),
            "{file}: {field} is not as stated"
        );
        assert_eq!(
            arm, hour,
            "{file} differs from nav-hour.toml beyond {field}"
        );
    }
}

/// Two hours of the hour's recipe (`configs/ablations/nav-sixty-4800k.toml`) are
/// `configs/nav-hour.toml` with twice its steps and twice its clock, nothing else: the 2.4M
/// recipe's update count on twice its data.
#[test]
fn the_two_hour_arm_is_the_hours_recipe_at_twice_its_steps_and_clock() {
    let (_, hour) = the_recipe_and("configs/nav-hour.toml");
    let mut two =
        at_twice_the_steps_with_the_2400k_updates(&hour, "configs/ablations/nav-sixty-4800k.toml");
    assert_eq!(two.train.max_minutes, 2.0 * hour.train.max_minutes);
    two.train.max_minutes = hour.train.max_minutes;
    assert_eq!(
        two, hour,
        "nav-sixty-4800k.toml differs from nav-hour.toml beyond total_env_steps and max_minutes"
    );
}

/// `./scripts/main.sh`'s default (`configs/nav-hour.toml`, the 60-minute target's third arm) is
/// the recipe at half its update ratio (round 18's recipe) with a 60-minute clock, nothing else:
/// an edit to the recipe alone fails here.
#[test]
fn the_hours_recipe_is_the_recipe_at_half_its_update_ratio_with_a_60_minute_clock() {
    let (recipe, mut hour) = the_recipe_and("configs/nav-hour.toml");
    let (_, round_18) = the_recipe_and("configs/ablations/nav-budget-2400k-utd0125.toml");
    assert_eq!(hour.train.updates_per_step, round_18.train.updates_per_step);
    assert_eq!(
        hour.train.updates_per_step * 2.0,
        recipe.train.updates_per_step
    );
    assert_eq!(
        (recipe.train.max_minutes, hour.train.max_minutes),
        (0.0, 60.0)
    );
    hour.train.updates_per_step = recipe.train.updates_per_step;
    hour.train.max_minutes = recipe.train.max_minutes;
    assert_eq!(
        hour, recipe,
        "nav-hour.toml differs from nav.toml beyond updates_per_step and max_minutes"
    );
}

/// Data at the recipe's updates (`configs/ablations/nav-budget-4800k-utd0125.toml`) is round 18's
/// config at twice its steps: the 2.4M runs' update count on twice their data, nothing else.
#[test]
fn the_4800k_ablation_is_round_18_at_twice_its_steps_with_the_2400k_update_count() {
    let (_, half) = the_recipe_and("configs/ablations/nav-budget-2400k-utd0125.toml");
    let more = at_twice_the_steps_with_the_2400k_updates(
        &half,
        "configs/ablations/nav-budget-4800k-utd0125.toml",
    );
    assert_eq!(
        more, half,
        "nav-budget-4800k-utd0125.toml differs from nav-budget-2400k-utd0125.toml beyond total_env_steps"
    );
}

/// Round 18's half updates (`configs/ablations/nav-budget-2400k-utd0125.toml`) are the 2.4M
/// ablation with half its update ratio, the 1.2M recipe's update count, nothing else.
#[test]
fn the_2400k_half_updates_ablation_is_the_2400k_one_at_half_its_update_ratio() {
    let (_, long) = the_recipe_and("configs/ablations/nav-budget-2400k.toml");
    let (_, mut half) = the_recipe_and("configs/ablations/nav-budget-2400k-utd0125.toml");
    let (_, at_1200k) = the_recipe_and("configs/ablations/nav-1200k.toml");
    assert_eq!(updates(&half), updates(&at_1200k));
    assert_eq!(
        half.train.updates_per_step * 2.0,
        long.train.updates_per_step
    );
    half.train.updates_per_step = long.train.updates_per_step;
    assert_eq!(
        half, long,
        "nav-budget-2400k-utd0125.toml differs from nav-budget-2400k.toml beyond updates_per_step"
    );
}

/// One field of the training config: its name, how to read it, how to set it.
type Field = (
    &'static str,
    fn(&TrainConfig) -> f64,
    fn(&mut TrainConfig, f64),
);

/// The one-field ablations are their base config with that field changed, nothing else: rounds 19
/// and 20 (`configs/ablations/nav-budget-2400k-utd0125-target075.toml`, `-tnoise01`) are round
/// 18's half-updates ablation with `agent.target_min_weight` 1 -> 0.75 and `agent.target_noise`
/// 0.2 -> 0.1; items 35 and 38 (`nav-bf16-no-obstacle.toml`, `-no-smooth`) are the bf16 recipe
/// at 600k with the obstacle-distance term (eq. 5) and the smoothing term (eq. 4) off. An edit to
/// one file alone fails here.
#[test]
fn the_one_field_ablations_are_their_base_with_that_field_changed() {
    let round_18 = "nav-budget-2400k-utd0125.toml";
    let cases: [(&str, &str, Field, f64, f64); 4] = [
        (
            round_18,
            "nav-budget-2400k-utd0125-target075.toml",
            (
                "agent.target_min_weight",
                |c| c.agent.target_min_weight,
                |c, v| c.agent.target_min_weight = v,
            ),
            1.0,
            0.75,
        ),
        (
            round_18,
            "nav-budget-2400k-utd0125-tnoise01.toml",
            (
                "agent.target_noise",
                |c| c.agent.target_noise,
                |c, v| c.agent.target_noise = v,
            ),
            0.2,
            0.1,
        ),
        (
            "nav-bf16.toml",
            "nav-bf16-no-obstacle.toml",
            (
                "agent.acr.obstacle_coef",
                |c| c.agent.acr.obstacle_coef,
                |c, v| c.agent.acr.obstacle_coef = v,
            ),
            1.0,
            0.0,
        ),
        (
            "nav-bf16.toml",
            "nav-bf16-no-smooth.toml",
            (
                "agent.acr.smooth_coef",
                |c| c.agent.acr.smooth_coef,
                |c, v| c.agent.acr.smooth_coef = v,
            ),
            0.03,
            0.0,
        ),
    ];
    for (base_file, ablation, (field, get, put), base, value) in cases {
        let (_, reference) = the_recipe_and(&format!("configs/ablations/{base_file}"));
        let (_, mut other) = the_recipe_and(&format!("configs/ablations/{ablation}"));
        assert_eq!(get(&reference), base, "{field} in {base_file}");
        assert_eq!(get(&other), value, "{field} in {ablation}");
        put(&mut other, base);
        assert_eq!(
            other, reference,
            "{ablation} differs from {base_file} beyond {field}"
        );
    }
}
