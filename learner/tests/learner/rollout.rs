//! n-step returns in the one rollout path: from the same seed and the same (uniform random)
//! actions, the `n = 3` transitions are exactly what the one-step transitions fold into, with
//! terminal flushes and truncated windows dropped as [`NStep`] documents.

use std::sync::Arc;

use acrnav_learner::rollout::{Acting, NStep, Rollout};
use acrnav_sim::{ACT_DIM, EnvConfig, Scenario};

const ENVS: usize = 3;
const STEPS: usize = 400;
const N: usize = 3;
const GAMMA: f32 = 0.97;

/// A step's transitions, one per row.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    obs: Vec<u32>,
    action: Vec<u32>,
    reward: u32,
    next_obs: Vec<u32>,
    terminated: bool,
    truncated: bool,
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Per vector step, the rows the rollout completed; `returns` None = one-step.
fn run(returns: Option<NStep>) -> Vec<Vec<Row>> {
    let scenario = Arc::new(Scenario::builtin("train").expect("built-in arena"));
    let mut config = EnvConfig::default();
    // 3 s episodes: random driving ends some by collision and some by the time limit.
    config.episode.timeout = 3.0;
    let mut rollout = Rollout::new(scenario, Arc::new(config), ENVS, 11).expect("rollout");
    if let Some(r) = returns {
        rollout = rollout.with_returns(r);
    }
    let d = rollout.obs_dim();
    (0..STEPS)
        .map(|_| {
            rollout.step(Acting::Random).expect("step");
            let t = rollout.transitions();
            (0..t.len())
                .map(|k| Row {
                    obs: bits(&t.obs[k * d..(k + 1) * d]),
                    action: bits(&t.actions[k * ACT_DIM..(k + 1) * ACT_DIM]),
                    reward: t.rewards[k].to_bits(),
                    next_obs: bits(&t.next_obs[k * d..(k + 1) * d]),
                    terminated: t.terminated[k],
                    truncated: t.truncated[k],
                })
                .collect()
        })
        .collect()
}

/// The n-step rows of one vector step, folded from the one-step history by the documented
/// rule (each environment's oldest first, environments in order).
fn fold(one: &[Vec<Row>], step: usize, windows: &mut [Vec<Row>]) -> Vec<Row> {
    let mut out = Vec::new();
    for (env, window) in windows.iter_mut().enumerate() {
        let now = one[step][env].clone();
        window.push(now.clone());
        let emit = |w: &[Row]| {
            let (mut ret, mut discount) = (0.0f32, 1.0f32);
            for r in w {
                ret += discount * f32::from_bits(r.reward);
                discount *= GAMMA;
            }
            Row {
                obs: w[0].obs.clone(),
                action: w[0].action.clone(),
                reward: ret.to_bits(),
                next_obs: now.next_obs.clone(),
                terminated: now.terminated,
                truncated: now.truncated,
            }
        };
        if window.len() == N {
            out.push(emit(window));
            window.remove(0);
        }
        if now.terminated {
            while !window.is_empty() {
                out.push(emit(window));
                window.remove(0);
            }
        }
        if now.terminated || now.truncated {
            window.clear();
        }
    }
    out
}

#[test]
fn n_step_transitions_fold_the_one_step_ones() {
    let one = run(None);
    assert!(
        one.iter().all(|rows| rows.len() == ENVS),
        "one-step returns give one transition per environment and step"
    );
    let same = run(Some(NStep::ONE));
    assert_eq!(one, same, "NStep::ONE must keep one-step transitions");

    let many = run(Some(NStep { n: N, gamma: GAMMA }));
    let mut windows = vec![Vec::new(); ENVS];
    let (mut terminal_flushes, mut truncations) = (0, 0);
    for (step, got) in many.iter().enumerate() {
        let want = fold(&one, step, &mut windows);
        assert_eq!(got, &want, "vector step {step}");
        terminal_flushes += got.iter().filter(|r| r.terminated).count();
        truncations += one[step].iter().filter(|r| r.truncated).count();
    }
    assert!(
        many[0].is_empty() && many[1].is_empty(),
        "the first n - 1 steps complete nothing"
    );
    // The run must cover both kinds of episode end for the comparison to mean anything.
    assert!(terminal_flushes > 0, "some episode terminated");
    assert!(truncations > 0, "some episode hit the time limit");
    let total_one: usize = one.iter().map(Vec::len).sum();
    let total_many: usize = many.iter().map(Vec::len).sum();
    let unfinished: usize = windows.iter().map(Vec::len).sum();
    assert_eq!(
        total_one,
        total_many + (N - 1) * truncations + unfinished,
        "only the n - 1 short windows of each truncated episode and the unfinished last ones are \
         missing"
    );
}
