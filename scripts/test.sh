#!/usr/bin/env bash
# The whole test suite, from a fresh clone: setup (idempotent), format and lint checks, all tests.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# One-off builds gain nothing from incremental data, which here costs ~24 GB of disk.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
./scripts/setup.sh
cargo fmt --all -- --check
# No crate's top-level modules may depend on each other in a cycle.
python3 scripts/module-cycles.py
cargo clippy --workspace --all-targets --locked -- -D warnings
# The multi-process tests start the workspace's binaries (replay-server, learner, actor-worker);
# `cargo test` builds only the binaries of packages with integration tests, so build them all first.
cargo build --workspace --bins --locked
cargo test --workspace --locked
# deploy/: render every kustomize overlay offline and validate it against the Kubernetes schemas.
./scripts/validate-deploy.sh
