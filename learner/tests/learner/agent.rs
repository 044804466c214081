//! The agents' updates: which steps update the actor, the ACR terms in the statistics, the
//! actor step leaving the critics alone, soft target updates, critic counts and SAC's temperature.

use acrnav_learner::config::SacConfig;
use acrnav_learner::{Agent, AgentConfig, Algo, UpdateStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use super::common::{
    LAYOUT, max_abs_diff, random_batch, random_batches, small_config, torch_rng_lock, values,
};

fn agent(algo: Algo, cfg: AgentConfig, seed: u64) -> Agent {
    let _guard = torch_rng_lock();
    Agent::new(algo, cfg, LAYOUT, seed).expect("valid agent config")
}

/// Copies every network and target of `from` into `to` (same algorithm and sizes).
fn copy_weights(from: &Agent, to: &Agent) {
    let mut pairs = vec![(from.actor_flat(), to.actor_flat())];
    pairs.extend(from.critic_flats().into_iter().zip(to.critic_flats()));
    pairs.extend(
        from.target_critic_flats()
            .into_iter()
            .zip(to.target_critic_flats()),
    );
    if let (Some(a), Some(b)) = (from.target_actor_flat(), to.target_actor_flat()) {
        pairs.push((a, b));
    }
    tch::no_grad(|| {
        for (src, mut dst) in pairs {
            dst.copy_(&src);
        }
    });
}

fn snapshot(ts: &[Tensor]) -> Vec<Vec<f32>> {
    ts.iter().map(values).collect()
}

fn has_actor_fields(s: &UpdateStats) -> bool {
    s.actor_loss.is_some() && s.actor_q_loss.is_some()
}

fn has_acr_fields(s: &UpdateStats) -> [bool; 3] {
    [
        s.acr_smooth.is_some(),
        s.acr_obstacle.is_some(),
        s.acr_boundary.is_some(),
    ]
}

#[test]
fn acr_td3_reports_the_regulariser_on_actor_steps_only() {
    let cfg = AgentConfig {
        acr: acrnav_learner::config::AcrConfig {
            // Distinct weights so that a misplaced coefficient shows in the sum.
            smooth_coef: 0.3,
            obstacle_coef: 0.7,
            boundary_coef: 1.9,
            ..Default::default()
        },
        ..small_config()
    };
    let (sm, ob, bd) = (
        cfg.acr.smooth_coef,
        cfg.acr.obstacle_coef,
        cfg.acr.boundary_coef,
    );
    let mut a = agent(Algo::AcrTd3, cfg, 1);
    for (k, batch) in random_batches(10, 6, 64).iter().enumerate() {
        let update = k + 1;
        let s = a.update(batch);
        assert!(
            s.critic_loss.is_finite(),
            "update {update}: critic loss {s:?}"
        );
        if update % 2 == 1 {
            assert!(
                !has_actor_fields(&s) && has_acr_fields(&s) == [false; 3],
                "update {update} is critic-only (policy_delay 2) but reports actor fields: {s:?}"
            );
            continue;
        }
        assert!(
            has_actor_fields(&s),
            "update {update} lacks actor losses: {s:?}"
        );
        assert_eq!(
            has_acr_fields(&s),
            [true; 3],
            "update {update} lacks ACR terms: {s:?}"
        );
        let (l_sm, l_sa, l_ac) = (
            s.acr_smooth.unwrap(),
            s.acr_obstacle.unwrap(),
            s.acr_boundary.unwrap(),
        );
        assert!(
            l_sm >= 0.0 && l_sa > 0.0 && l_ac >= 0.0,
            "update {update}: terms must be non-negative, got {s:?}"
        );
        let acr = s.actor_loss.unwrap() - s.actor_q_loss.unwrap();
        let expected = sm * l_sm + ob * l_sa + bd * l_ac;
        assert!(
            (acr - expected).abs() <= 1e-4,
            "update {update}: actor_loss - actor_q_loss = {acr}, weighted ACR sum = {expected}"
        );
    }
    assert_eq!(a.updates(), 6);
}

#[test]
fn td3_and_ddpg_report_no_regulariser() {
    for algo in [Algo::Td3, Algo::Ddpg] {
        let mut a = agent(algo, small_config(), 2);
        for (k, batch) in random_batches(11, 4, 64).iter().enumerate() {
            let s = a.update(batch);
            assert_eq!(
                has_acr_fields(&s),
                [false; 3],
                "{algo:?} update {}: {s:?}",
                k + 1
            );
            if let (Some(total), Some(q)) = (s.actor_loss, s.actor_q_loss) {
                assert_eq!(total, q, "{algo:?}: actor loss must be the Q loss alone");
            }
        }
    }
}

#[test]
fn the_actor_step_leaves_the_critics_alone() {
    // Two agents with the same weights and noise seed; on update 2 `with_actor` (policy_delay 2)
    // also runs an actor step while `critic_only` (policy_delay 3) does not. The critic step comes
    // first in both and sees the same target actor, so any difference in the online critics after
    // update 2 could only come from the actor step.
    let cfg = small_config();
    let mut with_actor = agent(Algo::AcrTd3, cfg.clone(), 3);
    let mut critic_only = agent(
        Algo::AcrTd3,
        AgentConfig {
            policy_delay: 3,
            ..cfg
        },
        3,
    );
    copy_weights(&with_actor, &critic_only);
    let batches = random_batches(12, 2, 64);
    let mut last = (UpdateStats::default(), UpdateStats::default());
    for b in &batches {
        last = (with_actor.update(b), critic_only.update(b));
    }
    assert!(
        has_actor_fields(&last.0),
        "precondition: update 2 of policy_delay 2 updates the actor"
    );
    assert!(
        !has_actor_fields(&last.1),
        "precondition: update 2 of policy_delay 3 does not"
    );
    assert_eq!(
        last.0.critic_loss, last.1.critic_loss,
        "the critic steps should have been identical"
    );
    let moved = max_abs_diff(
        &values(&with_actor.actor_flat()),
        &values(&critic_only.actor_flat()),
    );
    assert!(
        moved > 0.0,
        "precondition: the actor step changed the actor"
    );
    for (k, (a, b)) in with_actor
        .critic_flats()
        .iter()
        .zip(critic_only.critic_flats())
        .enumerate()
    {
        assert_eq!(
            values(a),
            values(&b),
            "critic q{} changed in the actor step (max |diff| {:e})",
            k + 1,
            max_abs_diff(&values(a), &values(&b))
        );
    }
}

/// Asserts `new == (1 - tau) old + tau online` elementwise within 1e-6, and that it moved.
fn assert_polyak(what: &str, old: &[f32], online: &[f32], new: &[f32], tau: f64) {
    let expected: Vec<f32> = old
        .iter()
        .zip(online)
        .map(|(o, a)| ((1.0 - tau) * f64::from(*o) + tau * f64::from(*a)) as f32)
        .collect();
    let err = max_abs_diff(new, &expected);
    assert!(
        err <= 1e-6,
        "{what}: not (1 - tau) target + tau online (tau {tau}): max |diff| {err:e}"
    );
    let moved = max_abs_diff(new, old);
    assert!(moved > 1e-3, "{what}: the target barely moved ({moved:e})");
}

/// Pushes every target away from its online network, so that a soft update moves it visibly.
fn perturb_targets(a: &Agent) {
    let _guard = torch_rng_lock();
    tch::manual_seed(99);
    tch::no_grad(|| {
        let mut targets = a.target_critic_flats();
        targets.extend(a.target_actor_flat());
        for t in &mut targets {
            let noise = t.randn_like() * 0.1;
            let _ = t.g_add_(&noise);
        }
    });
}

#[test]
fn targets_move_by_tau_on_actor_steps_and_stay_on_critic_only_steps() {
    let tau = 0.3;
    let cfg = AgentConfig {
        tau,
        ..small_config()
    };
    for algo in [Algo::AcrTd3, Algo::Td3] {
        let mut a = agent(algo, cfg.clone(), 4);
        perturb_targets(&a);
        let batches = random_batches(13, 2, 64);

        // Update 1: critic-only, the targets stay put (bit for bit).
        let actor_t0 = values(&a.target_actor_flat().expect("deterministic agent"));
        let critic_t0 = snapshot(&a.target_critic_flats());
        let s = a.update(&batches[0]);
        assert!(
            !has_actor_fields(&s),
            "{algo:?}: update 1 must be critic-only"
        );
        assert_eq!(
            values(&a.target_actor_flat().unwrap()),
            actor_t0,
            "{algo:?}: the target actor moved on a critic-only step"
        );
        assert_eq!(
            snapshot(&a.target_critic_flats()),
            critic_t0,
            "{algo:?}: a target critic moved on a critic-only step"
        );

        // Update 2: actor step, every target moves by tau toward its online network.
        let s = a.update(&batches[1]);
        assert!(
            has_actor_fields(&s),
            "{algo:?}: update 2 must update the actor"
        );
        assert_polyak(
            &format!("{algo:?} target actor"),
            &actor_t0,
            &values(&a.actor_flat()),
            &values(&a.target_actor_flat().unwrap()),
            tau,
        );
        let critics = snapshot(&a.critic_flats());
        let targets = snapshot(&a.target_critic_flats());
        assert_eq!(targets.len(), 2, "{algo:?}: two target critics");
        for k in 0..critics.len() {
            assert_polyak(
                &format!("{algo:?} target critic q{}", k + 1),
                &critic_t0[k],
                &critics[k],
                &targets[k],
                tau,
            );
        }
    }
}

#[test]
fn ddpg_has_one_critic_and_updates_actor_and_targets_every_step() {
    let tau = 0.3;
    let mut a = agent(
        Algo::Ddpg,
        AgentConfig {
            tau,
            ..small_config()
        },
        5,
    );
    assert_eq!(a.critic_flats().len(), 1, "DDPG has one critic");
    assert_eq!(
        a.target_critic_flats().len(),
        1,
        "DDPG has one target critic"
    );
    perturb_targets(&a);
    for (k, b) in random_batches(14, 3, 64).iter().enumerate() {
        let actor_t0 = values(&a.target_actor_flat().unwrap());
        let critic_t0 = values(&a.target_critic_flats()[0]);
        let s = a.update(b);
        assert!(
            has_actor_fields(&s),
            "DDPG update {} must update the actor (no delay): {s:?}",
            k + 1
        );
        assert_polyak(
            &format!("DDPG target actor, update {}", k + 1),
            &actor_t0,
            &values(&a.actor_flat()),
            &values(&a.target_actor_flat().unwrap()),
            tau,
        );
        assert_polyak(
            &format!("DDPG target critic, update {}", k + 1),
            &critic_t0,
            &values(&a.critic_flats()[0]),
            &values(&a.target_critic_flats()[0]),
            tau,
        );
    }
}

#[test]
fn td3_acr_td3_and_sac_have_two_critics() {
    for algo in [Algo::Td3, Algo::AcrTd3, Algo::Sac] {
        let a = agent(algo, small_config(), 6);
        assert_eq!(a.critic_flats().len(), 2, "{algo:?}: twin critics");
        assert_eq!(a.target_critic_flats().len(), 2, "{algo:?}: twin targets");
        assert_eq!(
            a.target_actor_flat().is_some(),
            algo != Algo::Sac,
            "{algo:?}: a target actor exactly for the deterministic algorithms"
        );
        assert_eq!(a.alpha().is_some(), algo == Algo::Sac, "{algo:?}: alpha");
    }
}

#[test]
fn sac_updates_the_actor_every_step() {
    let mut a = agent(Algo::Sac, small_config(), 7);
    for (k, b) in random_batches(15, 3, 64).iter().enumerate() {
        let s = a.update(b);
        assert!(
            s.actor_loss.is_some() && s.alpha.is_some() && s.entropy.is_some(),
            "SAC update {}: {s:?}",
            k + 1
        );
        assert_eq!(has_acr_fields(&s), [false; 3], "SAC has no regulariser");
    }
}

/// `updates` SAC updates on random data; returns (first entropy, alphas after each update).
fn sac_alphas(target_entropy: Option<f64>, updates: usize) -> (f64, Vec<f64>) {
    let cfg = AgentConfig {
        sac: SacConfig {
            init_alpha: 0.2,
            target_entropy,
            ..SacConfig::default()
        },
        ..small_config()
    };
    let mut a = agent(Algo::Sac, cfg, 8);
    assert!(
        (a.alpha().unwrap() - 0.2).abs() < 1e-6,
        "initial alpha {}",
        a.alpha().unwrap()
    );
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let stats: Vec<UpdateStats> = (0..updates)
        .map(|_| a.update(&random_batch(&mut rng, 64)))
        .collect();
    let alphas: Vec<f64> = stats.iter().map(|s| s.alpha.expect("SAC alpha")).collect();
    assert_eq!(
        *alphas.last().unwrap(),
        a.alpha().unwrap(),
        "UpdateStats.alpha and Agent::alpha disagree"
    );
    (stats[0].entropy.expect("SAC entropy"), alphas)
}

#[test]
fn sac_temperature_falls_while_entropy_is_above_its_target() {
    let (entropy, alphas) = sac_alphas(None, 50);
    assert!(
        entropy > -2.0,
        "precondition: initial entropy {entropy} above the default target -2"
    );
    let end = *alphas.last().unwrap();
    assert!(
        end < 0.2 * 0.99,
        "alpha should decrease from 0.2 over 50 updates, ended at {end}"
    );
    assert!(
        alphas.windows(2).all(|w| w[1] <= w[0]),
        "alpha should fall at every update: {alphas:?}"
    );
}

#[test]
fn sac_temperature_rises_when_the_target_entropy_is_out_of_reach() {
    let (entropy, alphas) = sac_alphas(Some(10.0), 50);
    assert!(
        entropy < 10.0,
        "precondition: entropy {entropy} below target 10"
    );
    let end = *alphas.last().unwrap();
    assert!(
        end > 0.2 * 1.01,
        "alpha should increase from 0.2 over 50 updates, ended at {end}"
    );
}

#[test]
fn n_step_targets_bootstrap_with_gamma_to_the_n() {
    // An n-step transition's reward is already the discounted sum (the rollout folds it), so the
    // critic target differs from one-step only in the bootstrap discount: gamma 0.5 with n_step 2
    // must learn exactly as gamma 0.25 with one-step targets, and differently from gamma 0.5.
    let cfg = small_config();
    for algo in [Algo::AcrTd3, Algo::Sac] {
        let with = |gamma: f64, n_step: usize| {
            agent(
                algo,
                AgentConfig {
                    gamma,
                    n_step,
                    ..cfg.clone()
                },
                5,
            )
        };
        let (mut two_step, mut quarter, mut half) = (with(0.5, 2), with(0.25, 1), with(0.5, 1));
        copy_weights(&two_step, &quarter);
        copy_weights(&two_step, &half);
        for b in &random_batches(21, 3, 64) {
            let (s2, s4, s1) = (two_step.update(b), quarter.update(b), half.update(b));
            assert_eq!(
                s2.critic_loss, s4.critic_loss,
                "{algo:?}: gamma 0.5, n 2 against gamma 0.25"
            );
            assert_ne!(
                s2.critic_loss, s1.critic_loss,
                "{algo:?}: the bootstrap discount must differ from one-step gamma 0.5"
            );
        }
    }
}

/// Whether `x * y` through a libtorch kernel on this thread gives a subnormal (the default
/// floating-point environment) rather than zero (subnormals flushed).
fn thread_keeps_subnormals() -> bool {
    let x = (Tensor::from_slice(&[1e-30f32]) * 1e-10).double_value(&[0]) as f32;
    x.is_subnormal()
}

/// The subnormal share of the state after one TD3 update from a state whose critic Adam moments
/// are all subnormal (1e-40) and whose critics are dead (every weight and bias -0.5: every
/// hidden pre-activation is negative on these batches, so nearly every critic gradient is
/// exactly zero and its moments decay in place), run at `flush_denormal`.
fn subnormal_share_after_an_update_on_dead_critics(flush_denormal: bool) -> (f64, f64) {
    let trained = agent(Algo::Td3, small_config(), 5);
    let dir = tempfile::tempdir().expect("temp dir");
    trained.save(dir.path()).expect("save");
    let weights = dir.path().join("agent.safetensors");
    let edited: Vec<(String, Tensor)> = Tensor::read_safetensors(&weights)
        .expect("read")
        .into_iter()
        .map(|(name, t)| {
            let value = match name.as_str() {
                "critic.q1" | "critic.q2" => Some(-0.5),
                "opt.critic.m.critics" | "opt.critic.v.critics" => Some(1e-40),
                _ => None,
            };
            let t = match value {
                Some(v) => t.full_like(v),
                None => t,
            };
            (name, t)
        })
        .collect();
    Tensor::write_safetensors(&edited, &weights).expect("write");
    let mut a = {
        let _guard = torch_rng_lock();
        Agent::load_with(dir.path(), |c| c.flush_denormal = flush_denormal).expect("load")
    };
    assert_eq!(a.config().flush_denormal, flush_denormal);
    let before = a.subnormal_share();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    a.update(&random_batch(&mut rng, 64));
    (before, a.subnormal_share())
}

/// `agent.flush_denormal`: the update reads the subnormal moments as zero and writes none, where
/// without it they stay subnormal; either way the thread's floating-point environment is the
/// default again once the update returns.
#[test]
fn flush_denormal_updates_write_no_subnormal_and_restore_the_thread() {
    assert!(thread_keeps_subnormals(), "the default environment");
    let (before, kept) = subnormal_share_after_an_update_on_dead_critics(false);
    assert!(
        before > 0.25,
        "the critics' moments are a large part of the state: {before}"
    );
    assert!(
        kept > 0.25,
        "without flushing the moments decay as subnormals: {kept}"
    );
    assert!(thread_keeps_subnormals());
    let (before, flushed) = subnormal_share_after_an_update_on_dead_critics(true);
    assert!(before > 0.25, "{before}");
    assert_eq!(flushed, 0.0, "no subnormal left after a flushed update");
    assert!(
        thread_keeps_subnormals(),
        "the update restores the default environment"
    );
}
