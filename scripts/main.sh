#!/usr/bin/env bash
# The main job, from a fresh clone: setup (idempotent), release build, then the demo: an env3
# episode batch with the goal-seeking policy, rendered to runs/demo/episodes.png plus JSON lines.
# Extra arguments go to `acrnav demo` (e.g. --seed 3 --out runs/other).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
./scripts/setup.sh
cargo build --release --locked -p acrnav
./target/release/acrnav demo "$@"
