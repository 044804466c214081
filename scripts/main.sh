#!/usr/bin/env bash
# The main job, from a fresh clone: setup (idempotent), release build, then the distributed
# training run on this machine: replay-server, learner and 2 actor-workers as separate processes
# over iceoryx2 shared memory (configs/nav-hour.toml: the navigation recipe, ACR-TD3 on
# procedural worlds, at 0.125 updates per step, ending at 2.4M environment steps or after 60
# minutes; `--config configs/nav.toml` runs the recipe itself at 0.25 per step, 2.3-2.7 h on a
# 2-core machine; configs/repro.toml is the paper-protocol arm), one progress display, run
# directory runs/distributed (resumed if it exists), then the evaluation of the final policy on
# env1-3 (fixed set of 500 episodes each). Ctrl-C stops every process with final checkpoints.
# Extra arguments go to `acrnav run` (e.g. --actors 4 --transport grpc --minutes 30 --out DIR);
# a --config among them replaces the default.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
./scripts/setup.sh
cargo build --release --locked --workspace --bins
# libgomp spin-waits by default, which starves the other processes on a small machine.
export OMP_WAIT_POLICY=PASSIVE
config=(--config configs/nav-hour.toml)
for a in "$@"; do
  case "$a" in --config | --config=*) config=() ;; esac
done
./target/release/acrnav run ${config[@]+"${config[@]}"} "$@"
