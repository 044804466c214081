#!/usr/bin/env bash
# The reproduction of paper Tables 2 and 3: train the four algorithms with one equal budget of
# environment steps, evaluate each policy on env1-3 (100 episodes x 3 repeats), build the tables.
# Two runs go side by side with one libtorch thread each (the best use of 2 cores).
# Each run can be interrupted (Ctrl-C checkpoints) and continued with the same command: a run
# directory that already holds a checkpoint is resumed.
#   STEPS=1000000 SEED=0 ./scripts/reproduce.sh [algo ...]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
./scripts/setup.sh
cargo build --release --locked -p acrnav
bin=./target/release/acrnav
steps="${STEPS:-1000000}"
seed="${SEED:-0}"
algos=("$@")
[ ${#algos[@]} -gt 0 ] || algos=(acr-td3 td3 ddpg sac)

train_one() {
  local algo="$1" dir="runs/repro/$1-seed$seed"
  if [ -f "$dir/checkpoint/trainer.json" ]; then
    "$bin" train --resume "$dir" --steps "$steps" --threads 1
  else
    rm -rf "$dir"
    "$bin" train --algo "$algo" --seed "$seed" --steps "$steps" --threads 1 --out "$dir"
  fi
  "$bin" eval --policy "$dir/policy.safetensors" --out "results/eval/$algo" --episodes 100 --repeats 3
}

i=0
while [ $i -lt ${#algos[@]} ]; do
  train_one "${algos[$i]}" > "runs/repro-${algos[$i]}.log" 2>&1 &
  pids=($!)
  if [ $((i + 1)) -lt ${#algos[@]} ]; then
    train_one "${algos[$((i + 1))]}" > "runs/repro-${algos[$((i + 1))]}.log" 2>&1 &
    pids+=($!)
  fi
  for p in "${pids[@]}"; do wait "$p"; done
  i=$((i + 2))
done
evals=()
for a in acr-td3 td3 ddpg sac; do [ -f "results/eval/$a/eval.json" ] && evals+=("results/eval/$a"); done
"$bin" report "${evals[@]}" --out results
