//! Sanity check of the demo driver: the goal seeker beats random commands by a wide margin.

use acrnav_sim::policy::{GoalSeeker, Policy, RandomPolicy};
use acrnav_sim::{NavEnv, Outcome};

use crate::common::{builtin, default_config, env};

/// Runs `episodes` episodes and returns how many ended in success.
fn successes(env: &mut NavEnv, policy: &mut impl Policy, episodes: usize) -> usize {
    let mut count = 0;
    for ep in 0..episodes {
        if ep > 0 {
            env.reset().expect("reset");
        }
        loop {
            let action = policy.act(env);
            let s = env.step(action).expect("step");
            if s.terminated || s.truncated {
                if s.info.outcome == Outcome::Success {
                    count += 1;
                }
                break;
            }
        }
    }
    count
}

#[test]
fn goal_seeker_beats_random_policy_in_env1() {
    let scn = builtin("env1");
    let cfg = default_config();
    let episodes = 20;
    let seeker = successes(
        &mut env(&scn, &cfg, 2024),
        &mut GoalSeeker::default(),
        episodes,
    );
    let random = successes(
        &mut env(&scn, &cfg, 2024),
        &mut RandomPolicy::new(2024),
        episodes,
    );
    assert!(
        seeker >= 10 && random <= 2,
        "over {episodes} episodes of env1 the goal seeker reached {seeker} goals (want >= 10), \
         random commands {random} (want <= 2)"
    );
}
