#!/usr/bin/env bash
# The experiments of the issue "Navigation that works" and the tables made from them.
#
#   ./scripts/nav-experiments.sh train NAME CONFIG ALGO SEED   # one run -> runs/NAME, archived
#   ./scripts/nav-experiments.sh run NAME                      # one entry of RUNS (e.g. nav/sac-s0)
#   ./scripts/nav-experiments.sh eval DIR LABEL                # evaluate the policy in DIR
#   ./scripts/nav-experiments.sh tables                        # results/*.md from results/runs
#                                   (results/headline.md: the four algorithms at each budget)
#   ./scripts/nav-experiments.sh tables --skip-goalscale       # the same, without re-evaluating the
#                                   paper-protocol policies for results/test-goalscale/ (their
#                                   evaluations move by up to a point across CPUs, round 16)
#   ./scripts/nav-experiments.sh reeval                        # re-evaluate every archived run
#   ./scripts/nav-experiments.sh crosseval                     # val-cross for every archived run
#   ./scripts/nav-experiments.sh all                           # every run of the tables, then tables
#   ./scripts/nav-experiments.sh sixty NAME CONFIG LABEL [SEED] # the 60-minute target: `acrnav run`
#                                   (what ./scripts/main.sh runs; more flags in ACRNAV_RUN_FLAGS)
#                                   for 60 minutes of wall clock on the idle machine ->
#                                   results/runs/sixty/NAME, then tables
# (`all` is ~35 min per pair of runs on the 2-core machine; a finished run, one with run.json, is
# not redone.)
#
# A run trains with one libtorch thread (two side by side on 2 cores), is evaluated on the fixed
# evaluation sets (500 episodes per world, eval seed 1000): the validation worlds
# (scenarios/validation/*.toml) and the generator for tuning; env1-3 twice, with each world's own
# goal rule (as the worlds stand) and with goals clear of every mover's path (`--mover-clearance
# path`). Then config, seed, commit, metrics, curves, policy and evals are copied to
# results/runs/NAME (the replay checkpoint is not: it is regenerable and large).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# ACRNAV_BIN: a frozen copy of the binary, so rebuilding during a session's runs cannot change
# them; ACRNAV_COMMIT: the commit that binary was built from (default: HEAD).
bin="${ACRNAV_BIN:-./target/release/acrnav}"
export OMP_WAIT_POLICY=PASSIVE
# val-cross (the test worlds' failure kind, added in round 9) is evaluated on its own set, so
# that adding it did not mean re-evaluating every archived run on all six tuning worlds.
CROSS="scenarios/validation/val-cross.toml"
VAL="scenarios/validation/val-corridor.toml,scenarios/validation/val-crowd.toml,scenarios/validation/val-fast.toml,scenarios/validation/val-clutter.toml,scenarios/validation/val-sweep.toml,scenarios/gen-train.toml"

evaluate_cross() { # run dir, label
  "$bin" eval --policy "$1/policy.safetensors" --scenarios "$CROSS" --label "$2" --out "$1/eval/val-cross"
}

evaluate() { # run dir, label
  local dir="$1" label="$2"
  "$bin" eval --policy "$dir/policy.safetensors" --scenarios "$VAL" --label "$label" --out "$dir/eval/val"
  evaluate_cross "$dir" "$label"
  # The test rows go to files only (eval.md in each folder), not into the run's log, so that
  # whoever watches a run's log while tuning does not see them.
  "$bin" eval --policy "$dir/policy.safetensors" --scenarios env1,env2,env3 --label "$label" \
    --out "$dir/eval/test" > "$dir/eval/test.log" 2>&1 \
    || { echo "the test evaluation failed: $dir/eval/test.log" >&2; return 1; }
  "$bin" eval --policy "$dir/policy.safetensors" --scenarios env1,env2,env3 --label "$label" \
    --mover-clearance path --out "$dir/eval/test-path" > "$dir/eval/test-path.log" 2>&1 \
    || { echo "the test evaluation failed: $dir/eval/test-path.log" >&2; return 1; }
  echo "test worlds evaluated into $dir/eval/test and $dir/eval/test-path (not shown here)"
}

archive() { # run dir, archive dir
  local dir="$1" dst="$2"
  mkdir -p "$dst"
  cp "$dir/config.toml" "$dir/metrics.jsonl" "$dir/policy.safetensors" "$dst/"
  [ -f "$dir/curves.png" ] && cp "$dir/curves.png" "$dst/"
  [ -f "$dir/run.json" ] && cp "$dir/run.json" "$dst/"
  # How many sittings trained it: a resumed run is another draw of its seed (round 17).
  [ -f "$dst/run.json" ] && python3 scripts/record-sittings.py "$dir" "$dst"
  rm -rf "$dst/eval"
  # eval.json and eval.md of every set; the trajectory pictures of the test worlds only (size).
  for set in val val-cross test test-path; do
    mkdir -p "$dst/eval/$set"
    cp "$dir/eval/$set/eval.json" "$dir/eval/$set/eval.md" "$dst/eval/$set/"
    # The evaluated policy is the archived copy (runs/ is not kept).
    sed -i "s#$dir/policy.safetensors#$dst/policy.safetensors#" "$dst/eval/$set/eval.json" "$dst/eval/$set/eval.md"
  done
  cp "$dir"/eval/test/*.png "$dst/eval/test/"
}

# Every run behind the tables: archive NAME, config, algorithm, seed, label.
# The recipe's ACR-TD3 (nav/acr-td3-s*) was trained as configs/ablations/nav-acr-light.toml, which
# became configs/nav.toml after its validation numbers; the ACR-TD3 runs at the paper's weights
# moved to ablations/acr-paper-coef-s* (their archived config.toml is the resolved config).
# Round 14 moved the recipe to 1.2M steps: configs/nav.toml became what was
# configs/ablations/nav-budget-1200k.toml, whose runs (ablations/budget-1200k-*, labels
# `<algorithm> budget-1200k`) were the headline of rounds 14-16; the 600k recipe that nav/* trained with, and that
# every 600k ablation is judged against, is configs/ablations/nav-600k.toml. The runs' run.json
# keep the path they were launched with.
# Round 17's last arm (SAC's third seed at 2.4M) moved the recipe to 2.4M steps: configs/nav.toml
# is now configs/ablations/nav-budget-2400k.toml without the replay checkpoint (a config test holds
# the two one field apart), whose runs (ablations/budget-2400k-*, labels `<algorithm>
# budget-2400k`) are the headline; the 1.2M recipe that budget-1200k-* trained with, and that the
# budget ablations of rounds 15-18 are judged against, is configs/ablations/nav-1200k.toml.
RUNS=(
  "nav/acr-td3-s0 configs/ablations/nav-600k.toml acr-td3 0 ACR-TD3"
  "nav/acr-td3-s1 configs/ablations/nav-600k.toml acr-td3 1 ACR-TD3"
  "nav/acr-td3-s2 configs/ablations/nav-600k.toml acr-td3 2 ACR-TD3"
  "nav/td3-s0 configs/ablations/nav-600k.toml td3 0 TD3"
  "nav/td3-s1 configs/ablations/nav-600k.toml td3 1 TD3"
  "nav/td3-s2 configs/ablations/nav-600k.toml td3 2 TD3"
  "nav/sac-s0 configs/ablations/nav-600k.toml sac 0 SAC"
  "nav/sac-s1 configs/ablations/nav-600k.toml sac 1 SAC"
  "nav/sac-s2 configs/ablations/nav-600k.toml sac 2 SAC"
  "nav/ddpg-s0 configs/ablations/nav-600k.toml ddpg 0 DDPG"
  "nav/ddpg-s1 configs/ablations/nav-600k.toml ddpg 1 DDPG"
  "nav/ddpg-s2 configs/ablations/nav-600k.toml ddpg 2 DDPG"
  "ablations/acr-paper-coef-s0 configs/ablations/nav-acr-paper-coef.toml acr-td3 0 ACR-TD3 paper-weights"
  "ablations/acr-paper-coef-s1 configs/ablations/nav-acr-paper-coef.toml acr-td3 1 ACR-TD3 paper-weights"
  "ablations/gdis-acr-td3-s0 configs/ablations/nav-gdis.toml acr-td3 0 ACR-TD3 eq.10-reward"
  "ablations/mild-slow-s0 configs/ablations/nav-mild-slow.toml acr-td3 0 ACR-TD3 mild-slow-penalty"
  "ablations/mild-slow-s1 configs/ablations/nav-mild-slow.toml acr-td3 1 ACR-TD3 mild-slow-penalty"
  "ablations/mild-slow-s2 configs/ablations/nav-mild-slow.toml acr-td3 2 ACR-TD3 mild-slow-penalty"
  "ablations/history4-s0 configs/ablations/nav-history4.toml acr-td3 0 ACR-TD3 history-4"
  "ablations/history4-s1 configs/ablations/nav-history4.toml acr-td3 1 ACR-TD3 history-4"
  "ablations/history4-s2 configs/ablations/nav-history4.toml acr-td3 2 ACR-TD3 history-4"
  "ablations/mover-s0 configs/ablations/nav-mover.toml acr-td3 0 ACR-TD3 mover-approach"
  "ablations/mover-s1 configs/ablations/nav-mover.toml acr-td3 1 ACR-TD3 mover-approach"
  "ablations/mover-s2 configs/ablations/nav-mover.toml acr-td3 2 ACR-TD3 mover-approach"
  "ablations/fast-movers-s0 configs/ablations/nav-fast-movers.toml acr-td3 0 ACR-TD3 fast-movers"
  "ablations/fast-movers-s1 configs/ablations/nav-fast-movers.toml acr-td3 1 ACR-TD3 fast-movers"
  "ablations/fast-movers-s2 configs/ablations/nav-fast-movers.toml acr-td3 2 ACR-TD3 fast-movers"
  "ablations/fast-drive-s0 configs/ablations/nav-fast-drive.toml acr-td3 0 ACR-TD3 fast-drive"
  "ablations/fast-drive-s1 configs/ablations/nav-fast-drive.toml acr-td3 1 ACR-TD3 fast-drive"
  "ablations/fast-drive-s2 configs/ablations/nav-fast-drive.toml acr-td3 2 ACR-TD3 fast-drive"
  "ablations/reverse-s0 configs/ablations/nav-reverse.toml acr-td3 0 ACR-TD3 reverse"
  "ablations/reverse-s1 configs/ablations/nav-reverse.toml acr-td3 1 ACR-TD3 reverse"
  "ablations/reverse-s2 configs/ablations/nav-reverse.toml acr-td3 2 ACR-TD3 reverse"
  "ablations/reverse-priced-s0 configs/ablations/nav-reverse-priced.toml acr-td3 0 ACR-TD3 reverse-priced"
  "ablations/reverse-priced-s1 configs/ablations/nav-reverse-priced.toml acr-td3 1 ACR-TD3 reverse-priced"
  "ablations/reverse-priced-s2 configs/ablations/nav-reverse-priced.toml acr-td3 2 ACR-TD3 reverse-priced"
  # Round 11 (results/navigation.md, Next 1): seeds 3 and 4 of the recipe and of the priced
  # reverse, judged paired over five seeds on the seven-world mean; stated before their runs.
  "nav/acr-td3-s3 configs/ablations/nav-600k.toml acr-td3 3 ACR-TD3"
  "nav/acr-td3-s4 configs/ablations/nav-600k.toml acr-td3 4 ACR-TD3"
  "ablations/reverse-priced-s3 configs/ablations/nav-reverse-priced.toml acr-td3 3 ACR-TD3 reverse-priced"
  "ablations/reverse-priced-s4 configs/ablations/nav-reverse-priced.toml acr-td3 4 ACR-TD3 reverse-priced"
  # Round 11 (Next 2): the stack of the changes not negative on the seven-world mean (priced
  # reverse, mover-approach term, faster movers in training), 3 seeds; stated before its runs.
  "ablations/stack-s0 configs/ablations/nav-stack.toml acr-td3 0 ACR-TD3 stack"
  "ablations/stack-s1 configs/ablations/nav-stack.toml acr-td3 1 ACR-TD3 stack"
  "ablations/stack-s2 configs/ablations/nav-stack.toml acr-td3 2 ACR-TD3 stack"
  # Round 12 (Next 1): the recipe at twice the budget, 1.2M environment steps, 3 seeds; stated
  # before its runs.
  "ablations/budget-1200k-s0 configs/ablations/nav-1200k.toml acr-td3 0 ACR-TD3 budget-1200k"
  "ablations/budget-1200k-s1 configs/ablations/nav-1200k.toml acr-td3 1 ACR-TD3 budget-1200k"
  "ablations/budget-1200k-s2 configs/ablations/nav-1200k.toml acr-td3 2 ACR-TD3 budget-1200k"
  # Round 13 (Next 1): seeds 3 and 4 of the budget; stated before their runs.
  "ablations/budget-1200k-s3 configs/ablations/nav-1200k.toml acr-td3 3 ACR-TD3 budget-1200k"
  "ablations/budget-1200k-s4 configs/ablations/nav-1200k.toml acr-td3 4 ACR-TD3 budget-1200k"
  # Round 12 (Next 2): the discount, agent.gamma 0.99 instead of 0.97, 3 seeds at 600k; stated
  # before its runs.
  "ablations/gamma99-s0 configs/ablations/nav-gamma99.toml acr-td3 0 ACR-TD3 gamma-0.99"
  "ablations/gamma99-s1 configs/ablations/nav-gamma99.toml acr-td3 1 ACR-TD3 gamma-0.99"
  "ablations/gamma99-s2 configs/ablations/nav-gamma99.toml acr-td3 2 ACR-TD3 gamma-0.99"
  # Round 13 (Next 2): three-step returns, agent.n_step 3, 3 seeds at 600k; stated before its runs.
  "ablations/nstep3-s0 configs/ablations/nav-nstep3.toml acr-td3 0 ACR-TD3 n-step-3"
  "ablations/nstep3-s1 configs/ablations/nav-nstep3.toml acr-td3 1 ACR-TD3 n-step-3"
  "ablations/nstep3-s2 configs/ablations/nav-nstep3.toml acr-td3 2 ACR-TD3 n-step-3"
  # Round 14 (results/navigation.md, Next 1): the baselines at the budget round 13 adopted,
  # 1.2M environment steps, 3 seeds each, before the headline moves; stated before their runs.
  "ablations/budget-1200k-td3-s0 configs/ablations/nav-1200k.toml td3 0 TD3 budget-1200k"
  "ablations/budget-1200k-td3-s1 configs/ablations/nav-1200k.toml td3 1 TD3 budget-1200k"
  "ablations/budget-1200k-td3-s2 configs/ablations/nav-1200k.toml td3 2 TD3 budget-1200k"
  "ablations/budget-1200k-sac-s0 configs/ablations/nav-1200k.toml sac 0 SAC budget-1200k"
  "ablations/budget-1200k-sac-s1 configs/ablations/nav-1200k.toml sac 1 SAC budget-1200k"
  "ablations/budget-1200k-sac-s2 configs/ablations/nav-1200k.toml sac 2 SAC budget-1200k"
  "ablations/budget-1200k-ddpg-s0 configs/ablations/nav-1200k.toml ddpg 0 DDPG budget-1200k"
  "ablations/budget-1200k-ddpg-s1 configs/ablations/nav-1200k.toml ddpg 1 DDPG budget-1200k"
  "ablations/budget-1200k-ddpg-s2 configs/ablations/nav-1200k.toml ddpg 2 DDPG budget-1200k"
  # Round 15 (Next 1 of round 14): updates or data, updates_per_step 0.5 at 600k, 3 seeds;
  # stated before their runs.
  "ablations/utd05-s0 configs/ablations/nav-utd05.toml acr-td3 0 ACR-TD3 updates-0.5"
  "ablations/utd05-s1 configs/ablations/nav-utd05.toml acr-td3 1 ACR-TD3 updates-0.5"
  "ablations/utd05-s2 configs/ablations/nav-utd05.toml acr-td3 2 ACR-TD3 updates-0.5"
  # Round 15 (Next 3 of round 14, issue 11): bf16 matrix products in the learner, 600k,
  # 3 seeds, on a CPU with AVX512-BF16 or AMX; stated before their runs.
  "ablations/bf16-s0 configs/ablations/nav-bf16.toml acr-td3 0 ACR-TD3 bf16"
  "ablations/bf16-s1 configs/ablations/nav-bf16.toml acr-td3 1 ACR-TD3 bf16"
  "ablations/bf16-s2 configs/ablations/nav-bf16.toml acr-td3 2 ACR-TD3 bf16"
  # Round 15 (Next 1): the 1.2M budget's gain came from data, so twice the budget, 2.4M steps,
  # 3 seeds, judged paired against the recipe at 1.2M; stated before their runs. Each run takes
  # about two sessions' CPU beside another; its checkpoints carry the replay buffer.
  "ablations/budget-2400k-s0 configs/ablations/nav-budget-2400k.toml acr-td3 0 ACR-TD3 budget-2400k"
  "ablations/budget-2400k-s1 configs/ablations/nav-budget-2400k.toml acr-td3 1 ACR-TD3 budget-2400k"
  "ablations/budget-2400k-s2 configs/ablations/nav-budget-2400k.toml acr-td3 2 ACR-TD3 budget-2400k"
  # Round 17 (Next 1 of round 16): the baselines at 2.4M steps, 3 seeds each, so that ACR-TD3's
  # lead is judged at equal budget before the headline moves, as round 14 did at 1.2M; stated
  # before their runs. TD3 seed 0 started beside ACR-TD3's seed 2, before that decision.
  "ablations/budget-2400k-td3-s0 configs/ablations/nav-budget-2400k.toml td3 0 TD3 budget-2400k"
  "ablations/budget-2400k-td3-s1 configs/ablations/nav-budget-2400k.toml td3 1 TD3 budget-2400k"
  "ablations/budget-2400k-td3-s2 configs/ablations/nav-budget-2400k.toml td3 2 TD3 budget-2400k"
  "ablations/budget-2400k-sac-s0 configs/ablations/nav-budget-2400k.toml sac 0 SAC budget-2400k"
  "ablations/budget-2400k-sac-s1 configs/ablations/nav-budget-2400k.toml sac 1 SAC budget-2400k"
  "ablations/budget-2400k-sac-s2 configs/ablations/nav-budget-2400k.toml sac 2 SAC budget-2400k"
  "ablations/budget-2400k-ddpg-s0 configs/ablations/nav-budget-2400k.toml ddpg 0 DDPG budget-2400k"
  "ablations/budget-2400k-ddpg-s1 configs/ablations/nav-budget-2400k.toml ddpg 1 DDPG budget-2400k"
  "ablations/budget-2400k-ddpg-s2 configs/ablations/nav-budget-2400k.toml ddpg 2 DDPG budget-2400k"
  # Round 18 (results/navigation.md, Next): the 2.4M steps at half the updates, 0.125 per step
  # (the 1.2M recipe's 297 504 updates on twice its data), 3 seeds, judged paired against ACR-TD3
  # at 2.4M and at 1.2M; stated before its runs.
  "ablations/budget-2400k-utd0125-s0 configs/ablations/nav-budget-2400k-utd0125.toml acr-td3 0 ACR-TD3 2400k-updates-0.125"
  "ablations/budget-2400k-utd0125-s1 configs/ablations/nav-budget-2400k-utd0125.toml acr-td3 1 ACR-TD3 2400k-updates-0.125"
  "ablations/budget-2400k-utd0125-s2 configs/ablations/nav-budget-2400k-utd0125.toml acr-td3 2 ACR-TD3 2400k-updates-0.125"
  # Round 19 (results/navigation.md, Next): a less pessimistic target for the twin critics,
  # agent.target_min_weight 0.75 on round 18's 2.4M steps at 0.125 updates per step, 3 seeds,
  # judged paired against round 18 on path efficiency and success; stated before its runs.
  "ablations/target075-s0 configs/ablations/nav-budget-2400k-utd0125-target075.toml acr-td3 0 ACR-TD3 2400k-updates-0.125-target-0.75"
  "ablations/target075-s1 configs/ablations/nav-budget-2400k-utd0125-target075.toml acr-td3 1 ACR-TD3 2400k-updates-0.125-target-0.75"
  "ablations/target075-s2 configs/ablations/nav-budget-2400k-utd0125-target075.toml acr-td3 2 ACR-TD3 2400k-updates-0.125-target-0.75"
  # Round 20 (results/navigation.md, Next 4): TD3's target smoothing at 0.1 instead of 0.2 on
  # round 18's runs, three seeds, judged paired against round 18 by round 19's rule.
  "ablations/tnoise01-s0 configs/ablations/nav-budget-2400k-utd0125-tnoise01.toml acr-td3 0 ACR-TD3 2400k-updates-0.125-target-noise-0.1"
  "ablations/tnoise01-s1 configs/ablations/nav-budget-2400k-utd0125-tnoise01.toml acr-td3 1 ACR-TD3 2400k-updates-0.125-target-noise-0.1"
  "ablations/tnoise01-s2 configs/ablations/nav-budget-2400k-utd0125-tnoise01.toml acr-td3 2 ACR-TD3 2400k-updates-0.125-target-noise-0.1"
  # Next 1 after item 22 (results/navigation.md): the 2.4M recipe's updates on twice its data,
  # 4.8M steps at 0.125 per step, 3 seeds, judged paired against ACR-TD3 at 2.4M; its rule is
  # stated in the Rounds before its runs.
  "ablations/budget-4800k-utd0125-s0 configs/ablations/nav-budget-4800k-utd0125.toml acr-td3 0 ACR-TD3 4800k-updates-0.125"
  "ablations/budget-4800k-utd0125-s1 configs/ablations/nav-budget-4800k-utd0125.toml acr-td3 1 ACR-TD3 4800k-updates-0.125"
  "ablations/budget-4800k-utd0125-s2 configs/ablations/nav-budget-4800k-utd0125.toml acr-td3 2 ACR-TD3 4800k-updates-0.125"
  # Item 35 (results/navigation.md, stated before its runs): the paper's obstacle-distance term
  # (eq. 5) off, at 600k in bf16, its reference nav-bf16.toml retrained at the same commit; one
  # pair per seed side by side, judged paired by seed on success and path efficiency.
  "ablations/bf16ref-s0 configs/ablations/nav-bf16.toml acr-td3 0 ACR-TD3 bf16-ref"
  "ablations/bf16-no-obstacle-s0 configs/ablations/nav-bf16-no-obstacle.toml acr-td3 0 ACR-TD3 bf16-no-obstacle"
  "ablations/bf16ref-s1 configs/ablations/nav-bf16.toml acr-td3 1 ACR-TD3 bf16-ref"
  "ablations/bf16-no-obstacle-s1 configs/ablations/nav-bf16-no-obstacle.toml acr-td3 1 ACR-TD3 bf16-no-obstacle"
  "ablations/bf16ref-s2 configs/ablations/nav-bf16.toml acr-td3 2 ACR-TD3 bf16-ref"
  "ablations/bf16-no-obstacle-s2 configs/ablations/nav-bf16-no-obstacle.toml acr-td3 2 ACR-TD3 bf16-no-obstacle"
  # Item 38: the smoothing term (eq. 4) off the same way, judged against item 35's reference.
  "ablations/bf16-no-smooth-s0 configs/ablations/nav-bf16-no-smooth.toml acr-td3 0 ACR-TD3 bf16-no-smooth"
  "ablations/bf16-no-smooth-s1 configs/ablations/nav-bf16-no-smooth.toml acr-td3 1 ACR-TD3 bf16-no-smooth"
  "ablations/bf16-no-smooth-s2 configs/ablations/nav-bf16-no-smooth.toml acr-td3 2 ACR-TD3 bf16-no-smooth"
)

one() { # archive name, config, algo, seed, label...
  local name="$1" config="$2" algo="$3" seed="$4"; shift 4
  local label="$*" dir="runs/${name//\//-}"
  "$0" train "${name//\//-}" "$config" "$algo" "$seed"
  evaluate "$dir" "$label"
  archive "$dir" "results/runs/$name"
}

case "${1:-}" in
  all)
    # Two runs side by side (one libtorch thread each), then the tables.
    for ((i = 0; i < ${#RUNS[@]}; i += 2)); do
      one ${RUNS[i]} > "runs/log-$i.txt" 2>&1 &
      if [ $((i + 1)) -lt ${#RUNS[@]} ]; then one ${RUNS[i+1]} > "runs/log-$((i+1)).txt" 2>&1; fi
      wait
    done
    "$0" tables
    ;;
  train)
    name="$2" config="$3" algo="$4" seed="$5"
    dir="runs/$name"
    mkdir -p runs
    if [ -f "$dir/run.json" ]; then
      echo "$dir is finished (run.json); not retrained"
      exit 0
    fi
    rc=0
    if [ -f "$dir/checkpoint/trainer.json" ] || [ -f "$dir/checkpoint.old/trainer.json" ]; then
      "$bin" train --resume "$dir" --threads 1 || rc=$?
    else
      rm -rf "$dir"
      mkdir -p "$dir"
      echo "${ACRNAV_COMMIT:-$(git rev-parse HEAD)}" > "$dir/commit-at-launch"
      "$bin" train --config "$config" --algo "$algo" --seed "$seed" --threads 1 --out "$dir" || rc=$?
    fi
    # 130: `acrnav train` stopped by Ctrl-C after its final checkpoint (binaries before that exit
    # status exited 0). Any other failure stops here.
    if [ "$rc" -ne 0 ] && [ "$rc" -ne 130 ]; then exit "$rc"; fi
    # A stop before the budget (Ctrl-C, or a session's end) leaves a final checkpoint. Such a run
    # is not finished: it gets no run.json, so it is neither evaluated nor archived, and the next
    # `run` resumes it. The checkpoint against the budget is the one test of "finished".
    if ! python3 - "$dir" <<'PY'
import json, sys, tomllib
d = sys.argv[1]
done = json.load(open(f"{d}/checkpoint/trainer.json"))
want = tomllib.load(open(f"{d}/config.toml", "rb"))["train"]
minutes = want.get("max_minutes", 0.0)
if done["env_steps"] >= want["total_env_steps"] or 0 < minutes * 60 <= done["wall_seconds"]:
    sys.exit(0)
sys.exit(f"{d}: stopped at {done['env_steps']} of {want['total_env_steps']} environment steps, "
         "so it is not finished; the same command resumes it")
PY
    then
      exit 3
    fi
    printf '{"name":"%s","config":"%s","algo":"%s","seed":%s,"commit":"%s"}\n' \
      "$name" "$config" "$algo" "$seed" "$(cat "$dir/commit-at-launch" 2>/dev/null || git rev-parse HEAD)" > "$dir/run.json"
    ;;
  sixty)
    # Issue 9's target "the default ./scripts/main.sh run reaches >= 95 % on Env3 within 60
    # minutes": `acrnav run` as ./scripts/main.sh calls it (replay-server, learner and 2
    # actor-workers over shared memory, one libtorch thread each) with CONFIG, stopped by its
    # clock after ACRNAV_MINUTES (default 60) minutes, then the fixed sets as for every run and the
    # archive under results/runs/sixty/NAME. The machine must be otherwise idle: the figure is
    # wall-clock. A timed run is not resumed (its clock would start again), so an existing
    # runs/sixty-NAME is refused. ACRNAV_BIN's directory must hold the sibling binaries
    # (replay-server, learner, actor-worker) that `acrnav run` starts.
    [ $# -ge 4 ] || { echo "usage: $0 sixty NAME CONFIG LABEL [SEED]" >&2; exit 2; }
    name="$2" config="$3" label="$4" seed="${5:-0}" minutes="${ACRNAV_MINUTES:-60}"
    dir="runs/sixty-$name"
    if [ -e "$dir" ]; then
      echo "$dir exists: a timed run is not resumed (its clock would start again); move it away first" >&2
      exit 2
    fi
    mkdir -p "$dir"
    echo "${ACRNAV_COMMIT:-$(git rev-parse HEAD)}" > "$dir/commit-at-launch"
    # Its own evaluation is skipped (--eval-episodes 0): `evaluate` runs the fixed sets, and
    # keeps the test worlds out of this log.
    # ACRNAV_RUN_FLAGS: more flags of `acrnav run` (e.g. "--learner-threads 2"), recorded in
    # run.json; none means main.sh's defaults.
    read -r -a flags <<<"${ACRNAV_RUN_FLAGS:-}"
    "$bin" run --config "$config" --seed "$seed" --minutes "$minutes" --eval-episodes 0 \
      ${flags[@]+"${flags[@]}"} --out "$dir"
    # The machine's cores (nproc --all), not this process's affinity; the CPU's family and model,
    # since one model string ("AMD EPYC") has named two generations here (navigation.md, item 23).
    printf '{"name":"sixty/%s","config":"%s","algo":"%s","seed":%s,"minutes":%s,"run_flags":"%s","commit":"%s","cpu":"%s"}\n' \
      "$name" "$config" "$(sed -n 's/^algo = "\(.*\)"$/\1/p' "$dir/config.toml")" "$seed" "$minutes" \
      "${flags[*]+"${flags[*]}"}" "$(cat "$dir/commit-at-launch")" \
      "$(awk -F': *' '/^model name/ && !n {n=$2} /^cpu family/ && !f {f=$2} /^model[ \t]*:/ && !m {m=$2} END {printf "%s (family %s, model %s)", n, f, m}' /proc/cpuinfo), $(nproc --all) cores" > "$dir/run.json"
    evaluate "$dir" "$label"
    archive "$dir" "results/runs/sixty/$name"
    "$0" tables --skip-goalscale
    ;;
  run)
    # One entry of RUNS by its archive name: train (or resume), evaluate, archive.
    for entry in "${RUNS[@]}"; do
      if [ "${entry%% *}" = "$2" ]; then one $entry; exit 0; fi
    done
    echo "no run named $2 in RUNS" >&2
    exit 2
    ;;
  reeval)
    # Re-evaluate every archived run of RUNS under its label with this binary (the fixed sets are
    # deterministic, so the same numbers; what the evaluation newly records, e.g. how mover
    # collisions came about, is added). Then `tables`.
    for entry in "${RUNS[@]}"; do
      read -r name _ _ _ label <<<"$entry"
      [ -f "results/runs/$name/run.json" ] || continue
      echo "re-evaluating results/runs/$name ($label)"
      "$0" relabel "results/runs/$name" "$label" > /dev/null
    done
    ;;
  crosseval)
    # val-cross for every archived run of RUNS that lacks it (the other sets are left as they are).
    for entry in "${RUNS[@]}"; do
      read -r name _ _ _ label <<<"$entry"
      d="results/runs/$name"
      [ -f "$d/run.json" ] || continue
      [ -f "$d/eval/val-cross/eval.json" ] && continue
      evaluate_cross "$d" "$label"
      rm -f "$d"/eval/val-cross/*.png
    done
    ;;
  relabel)
    # Re-evaluate an archived run under a new label (same fixed sets, so the same numbers).
    evaluate "$2" "$3"
    rm -f "$2"/eval/val/*.png "$2"/eval/val-cross/*.png "$2"/eval/test-path/*.png
    ;;
  eval)
    evaluate "$2" "$3"
    ;;
  archive)
    archive "$2" "$3"
    ;;
  tables)
    goalscale=1
    case "${2:-}" in
      "") ;;
      --skip-goalscale) goalscale=0 ;;
      *) echo "tables: unknown option '$2' (the one option is --skip-goalscale)" >&2; exit 2 ;;
    esac
    r=results/runs
    label_of() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['label'])" "$1"; }
    # Headline: the recipe, every algorithm with its seeds.
    "$bin" report --kind test --out results \
      --note "Recipe configs/nav.toml (2.4M environment steps per run since round 17: the rows labelled <algorithm> budget-2400k are the headline; those labelled <algorithm> budget-1200k are the recipe at 1.2M, configs/ablations/nav-1200k.toml, the headline of rounds 14-16; the unlabelled ACR-TD3, TD3, SAC and DDPG rows are the recipe at 600k, configs/ablations/nav-600k.toml, that every 600k ablation is judged against). Fixed evaluation set of 500 episodes per world, eval seed 1000, each world's own goal rule. Paper-protocol arm (configs/repro.toml, 6 x 6 m arena, 500k steps, 1 seed): the rows marked (paper protocol)." \
      $r/nav/*/eval/test $r/ablations/*/eval/test $r/paper/*/eval/test
    "$bin" report --kind validation --out results \
      --note "Validation worlds (scenarios/validation/) and the training generator: tuning only, never trained on." \
      $r/nav/*/eval/val $r/ablations/budget-1200k-*/eval/val \
      $r/ablations/budget-2400k-s[0-9]*/eval/val $r/ablations/budget-2400k-{td3,sac,ddpg}-s*/eval/val \
      $r/paper/*/eval/val
    "$bin" report --kind ablations --out results \
      --note "Each label is one recipe, at equal budget (600k environment steps) unless its label says otherwise. ACR-TD3 = configs/ablations/nav-600k.toml, the recipe at 600k (eq. 4 x0.03, eq. 5 x1, eq. 6 x0.1); paper-weights = configs/ablations/nav-acr-paper-coef.toml (x0.1, x1, x1); eq.10-reward = configs/ablations/nav-gdis.toml (paper weights, eq. 10 instead of the progress term); mild-slow-penalty = configs/ablations/nav-mild-slow.toml (eq. 12's r_v -2 instead of -10); history-4 = configs/ablations/nav-history4.toml (four LiDAR deltas instead of two); mover-approach = configs/ablations/nav-mover.toml (reward term mover_coef 10); fast-movers = configs/ablations/nav-fast-movers.toml (generator movers 0.1-0.5 m/s); fast-drive = configs/ablations/nav-fast-drive.toml (eq. 12's V 0.5 m/s instead of 0.3, r_v -25 instead of -10); reverse = configs/ablations/nav-reverse.toml (robot.v_min -0.25 m/s: the robot may reverse); reverse-priced = configs/ablations/nav-reverse-priced.toml (reverse, and eq. 12 charges it the deviation penalty, not r_v); stack = configs/ablations/nav-stack.toml (reverse-priced, mover-approach and fast-movers together); budget-1200k = configs/ablations/nav-1200k.toml (1.2M environment steps; adopted in round 13, the recipe of rounds 14-16, trained as configs/ablations/nav-budget-1200k.toml, then configs/nav.toml; TD3/SAC/DDPG budget-1200k the baselines at it); gamma-0.99 = configs/ablations/nav-gamma99.toml (discount 0.99 instead of 0.97); n-step-3 = configs/ablations/nav-nstep3.toml (three-step returns); updates-0.5 = configs/ablations/nav-utd05.toml (0.5 updates per environment step instead of 0.25); bf16 = configs/ablations/nav-bf16.toml (bf16 matrix products in the learner); budget-2400k = configs/ablations/nav-budget-2400k.toml (2.4M environment steps; adopted in round 16, configs/nav.toml since round 17 with the replay checkpoint off); 2400k-updates-0.125 = configs/ablations/nav-budget-2400k-utd0125.toml (2.4M steps at 0.125 updates per step, round 18); 2400k-updates-0.125-target-0.75 = configs/ablations/nav-budget-2400k-utd0125-target075.toml (round 18's with agent.target_min_weight 0.75, round 19); 2400k-updates-0.125-target-noise-0.1 = configs/ablations/nav-budget-2400k-utd0125-tnoise01.toml (round 18's with agent.target_noise 0.1, round 20); bf16-ref = configs/ablations/nav-bf16.toml retrained at one commit beside bf16-no-obstacle = configs/ablations/nav-bf16-no-obstacle.toml (eq. 5 off: agent.acr.obstacle_coef 0; item 35); bf16-no-smooth = configs/ablations/nav-bf16-no-smooth.toml (eq. 4 off: agent.acr.smooth_coef 0; item 38); TD3 = all three ACR terms off. See results/navigation.md." \
      $r/nav/*acr-td3*/eval/val $r/nav/td3-*/eval/val $r/ablations/*/eval/val
    "$bin" report --kind validation --out results/val-cross \
      --note "val-cross (scenarios/validation/val-cross.toml, round 9): the test worlds' failure kind in its own layout, goals by the test worlds' rule; tuning only. Every archived recipe, each label its seeds." \
      $r/nav/*/eval/val-cross $r/ablations/*/eval/val-cross
    python3 scripts/val-predictivity.py "$r" > results/val-predictivity.md
    python3 scripts/val-seven.py "$r" > results/val-seven.md
    python3 scripts/val-curves.py "$r" > results/val-curves.md
    "$bin" report --kind test --out results/test-path \
      --note "Env1-3 with goals clear of every mover's whole path (--mover-clearance path)." \
      $r/nav/*/eval/test-path $r/ablations/*/eval/test-path $r/paper/*/eval/test-path
    # The 60-minute target (`sixty`): Env1-3 of the timed distributed runs, and what each reached.
    if compgen -G "$r/sixty/*/eval/test/eval.json" > /dev/null; then
      "$bin" report --kind test --out results/sixty \
        --note "The 60-minute target: acrnav run (./scripts/main.sh's distributed run, 2 shm actors) stopped after 60 minutes of wall clock (a label's main.sh-120min: 120 minutes) on the otherwise idle 2-core machine (results/runs/sixty/*/run.json: config, seed, minutes, commit, CPU; results/sixty/budget.md). Fixed sets of 500 episodes, eval seed 1000." \
        $r/sixty/*/eval/test
      "$bin" report --kind test --out results/sixty/test-path \
        --note "The timed runs (results/sixty/) on Env1-3 with goals clear of every mover's whole path (--mover-clearance path)." \
        $r/sixty/*/eval/test-path
      python3 - $r/sixty/*/ > results/sixty/budget.md <<'PY'
import json, sys
print("# The timed runs: what each reached\n")
print("| run | label | minutes | `acrnav run` flags | CPU | env steps | updates | env steps/s | updates/s |")
print("|---|---|---|---|---|---|---|---|---|")
for d in sys.argv[1:]:
    run = json.load(open(f"{d}/run.json"))
    label = json.load(open(f"{d}/eval/test/eval.json"))["label"]
    last = [r for r in map(json.loads, open(f"{d}/metrics.jsonl")) if r.get("kind") == "train"][-1]
    wall = last["wall_s"]
    flags = run.get("run_flags") or "(main.sh's defaults)"
    print(f"| {run['name']} | {label} | {run['minutes']} | {flags} | {run['cpu']} | {last['env_steps']:.0f} | {last['updates']:.0f} "
          f"| {last['env_steps'] / wall:.0f} | {last['updates'] / wall:.1f} |")
print("\nFrom each run's last progress line (metrics.jsonl). Made by: `./scripts/nav-experiments.sh tables`")
PY
    fi
    # The headline of results/navigation.md and README.md, read from the tables just written.
    python3 scripts/headline.py results > results/headline.md
    # The shipped policy: ACR-TD3 at the headline's budget (2.4M steps, adopted in round 16, the
    # headline since round 17; before that the recipe's 1.2M seeds, `budget-1200k-s*`), the seed
    # with the best mean validation success (chosen on the validation worlds, never on env1-3),
    # with its evals.
    best="$(python3 - "$r"/ablations/budget-2400k-s[0-9]*/eval/val/eval.json <<'PY'
import json, sys
def mean(p):
    res = json.load(open(p))["results"]
    return sum(x["summary"]["success_rate"] for x in res) / len(res)
print(max(sys.argv[1:], key=mean).split("/eval/")[0])
PY
)"
    rm -rf results/policies/acr-td3-nav
    mkdir -p results/policies/acr-td3-nav
    cp "$best/policy.safetensors" "$best/config.toml" "$best/run.json" results/policies/acr-td3-nav/
    cp -r "$best/eval" results/policies/acr-td3-nav/
    printf '%s\n' "ACR-TD3 at 2.4M steps (configs/ablations/nav-budget-2400k.toml: the recipe, configs/nav.toml, with its replay buffer checkpointed; the headline since round 17): the seed with the best mean validation success, from $best." \
      "Evaluate it anywhere: acrnav eval --policy results/policies/acr-td3-nav/policy.safetensors --scenarios env3" \
      > results/policies/acr-td3-nav/README.md
    # The goal-normalisation fix on the paper-protocol policies, without retraining. Skipped with
    # --skip-goalscale: the policies do not change, and their evaluations are not bit-identical
    # across CPUs (results/navigation.md, round 16), so a run's tables need not move those files.
    if [ "$goalscale" = 1 ]; then
      for d in $r/paper/*/; do
        [ -f "$d/eval/test/eval.json" ] || continue
        label="$(label_of "$d/eval/test/eval.json"), goals at training scale"
        "$bin" eval --policy "$d/policy.safetensors" --scenarios env1,env2,env3 --label "$label" \
          --config configs/eval/goal-scale-train-diagonal.toml --allow-observation-change \
          --out "$d/eval/test-goalscale" > /dev/null
        rm -f "$d"/eval/test-goalscale/*.png
      done
      "$bin" report --kind test --out results/test-goalscale \
        --note "Paper-protocol policies on Env1-3 with test goals read at the training arena's scale (configs/eval/goal-scale-train-diagonal.toml): the goal-normalisation fix without retraining. Compare with the (paper protocol) rows of results/table2.md." \
        $r/paper/*/eval/test-goalscale
    fi
    ;;
  *)
    echo "usage: $0 train NAME CONFIG ALGO SEED | run NAME | eval DIR LABEL | relabel DIR LABEL | archive DIR DST | tables [--skip-goalscale] | all" >&2
    exit 2
    ;;
esac
