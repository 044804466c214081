#!/usr/bin/env bash
# The reproduction of paper Tables 2 and 3 (results/table2.md, results/table3.md, results/training.md).
#  1. ACR-TD3 for 60 minutes of wall-clock training (the issue's target): runs/repro/acr-td3-60min.
#  2. The four algorithms with one equal budget of environment steps (STEPS, default 500k),
#     configs/repro.toml, two runs side by side with one libtorch thread each (2 cores).
#  3. Each policy evaluated on env1-3, 100 episodes x 3 repeats; the tables built from those.
# Every run can be interrupted (Ctrl-C checkpoints) and continued with the same command: a run
# directory that already holds a checkpoint is resumed.
#   STEPS=500000 SEED=0 ./scripts/reproduce.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
./scripts/setup.sh
cargo build --release --locked -p acrnav
bin=./target/release/acrnav
steps="${STEPS:-500000}"
seed="${SEED:-0}"
# libgomp spin-waits by default, which starves a second run on a 2-core machine.
export OMP_WAIT_POLICY=PASSIVE
mkdir -p runs/repro

train() { # dir, then train flags
  local dir="$1"; shift
  if [ -f "$dir/checkpoint/trainer.json" ]; then
    "$bin" train --resume "$dir" --threads 1 "$@"
  else
    rm -rf "$dir"
    "$bin" train --config configs/repro.toml --seed "$seed" --threads 1 --out "$dir" "$@"
  fi
}

train runs/repro/acr-td3-60min --algo acr-td3 --steps 2000000 --minutes 60 > runs/repro/acr-td3-60min.log 2>&1 &
train runs/repro/td3 --algo td3 --steps "$steps" > runs/repro/td3.log 2>&1
wait
train runs/repro/acr-td3 --algo acr-td3 --steps "$steps" > runs/repro/acr-td3.log 2>&1 &
train runs/repro/ddpg --algo ddpg --steps "$steps" > runs/repro/ddpg.log 2>&1
wait
train runs/repro/sac --algo sac --steps "$steps" > runs/repro/sac.log 2>&1

for a in acr-td3 td3 ddpg sac; do
  "$bin" eval --policy "runs/repro/$a/policy.safetensors" --out "results/eval/$a" --episodes 100 --repeats 3
done
"$bin" eval --policy runs/repro/acr-td3-60min/policy.safetensors --out results/eval/acr-td3-60min \
  --episodes 100 --repeats 3 --label "ACR-TD3 (60 min)"
"$bin" report results/eval/acr-td3 results/eval/td3 results/eval/ddpg results/eval/sac \
  results/eval/acr-td3-60min --out results
