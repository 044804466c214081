#!/usr/bin/env bash
# The reproduction of paper Tables 2 and 3 (results/table2.md, results/table3.md, results/training.md).
#  1. ACR-TD3 for 60 minutes of wall-clock training (the issue's target): runs/repro/acr-td3-60min.
#  2. The four algorithms with one equal budget of environment steps (STEPS, default 500k),
#     configs/repro.toml, two runs side by side with one libtorch thread each (2 cores).
#  3. Each policy evaluated on the fixed evaluation sets (scripts/nav-experiments.sh), archived
#     under results/runs/paper/, and the tables rebuilt with the recipe's runs.
# Every run can be interrupted (Ctrl-C checkpoints) and continued with the same command: a run
# directory that already holds a checkpoint is resumed.
#   STEPS=500000 SEED=0 ./scripts/reproduce.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
./scripts/setup.sh
cargo build --release --locked --workspace --bins
bin=./target/release/acrnav
steps="${STEPS:-500000}"
seed="${SEED:-0}"
# libgomp spin-waits by default, which starves a second run on a 2-core machine.
export OMP_WAIT_POLICY=PASSIVE
mkdir -p runs/repro

train() { # dir, then train flags
  local dir="$1"; shift
  if [ -f "$dir/checkpoint/trainer.json" ] || [ -f "$dir/checkpoint.old/trainer.json" ]; then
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

# Evaluate on the fixed sets and archive as the paper-protocol arm of the tables
# (results/runs/paper/<algo>); then every table, with the navigation recipe's runs
# (scripts/nav-experiments.sh all trains those).
for a in acr-td3:ACR-TD3 td3:TD3 ddpg:DDPG sac:SAC; do
  d=${a%%:*} label=${a##*:}
  dst="results/runs/paper/$d"
  [ "$d" = acr-td3 ] && dst=results/runs/paper/acr-td3-500k
  ./scripts/nav-experiments.sh eval "runs/repro/$d" "$label (paper protocol)"
  ./scripts/nav-experiments.sh archive "runs/repro/$d" "$dst"
done
./scripts/nav-experiments.sh tables
