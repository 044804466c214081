#!/usr/bin/env bash
# The replay-server's checkpoint writer at the server's priority against 10 nice steps below it
# (`checkpoint.writer_nice`, issue 12 item 1), under the checkpoint load of
# results/load-bench-checkpoints.md: `acrnav-bench load --seconds 120 --checkpoint-every-s 15`,
# the two settings alternating, ROUNDS rounds (default 2). Each run's report and JSON go to
# results/load-bench-writer-nice/, the comparison to results/load-bench-writer-nice.md.
#
#   cargo build --release --workspace --locked && ./scripts/bench-writer-nice.sh [ROUNDS]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
rounds="${1:-2}"
out=results/load-bench-writer-nice
mkdir -p "$out"
for ((r = 1; r <= rounds; r++)); do
  for nice in 0 10; do
    ./target/release/acrnav-bench load --seconds 120 --checkpoint-every-s 15 \
      --checkpoint-writer-nice "$nice" --out "$out/nice$nice-r$r.md" --json "$out/nice$nice-r$r.json"
  done
done
python3 - "$out" "$rounds" > results/load-bench-writer-nice.md <<'PY'
import json, sys
out, rounds = sys.argv[1], int(sys.argv[2])
print("# Checkpoint writer priority under load\n")
print("`acrnav-bench load --seconds 120 --checkpoint-every-s 15 --checkpoint-writer-nice N`: the real replay-server (full 2e6 buffer, a checkpoint every 15 s) under 8 gRPC inserters and the real learner, 2 cores shared by all; N = 0 (the writer at the server's priority, the behaviour before `checkpoint.writer_nice`) and N = 10 alternating, run by run. Insert-batch latency in ms during checkpoints and outside them (p50 / p99 / max), the longest buffer-lock hold, the checkpoint's duration, throughput and the learner's wait for batches per second.\n")
print("| run | writer nice | during: p50 / p99 / max | outside: p50 / p99 / max | longest lock hold | checkpoint s (mean) | inserts/s | learner wait per s during / outside |")
print("|---|---|---|---|---|---|---|---|")
for r in range(1, rounds + 1):
    for nice in (0, 10):
        d = json.load(open(f"{out}/nice{nice}-r{r}.json"))
        c, s = d["during_checkpoints"], d["summary"]
        ms = lambda xs: " / ".join(f"{x / 1000:.1f}" for x in xs)
        cks = c["checkpoints"]
        hold = max(k["lock_hold_s"] for k in cks) * 1000 if cks else float("nan")
        dur = sum(k["to_s"] - k["from_s"] for k in cks) / len(cks) if cks else float("nan")
        print(f"| {r} | {nice} | {ms(c['during_us'])} | {ms(c['outside_us'])} | {hold:.1f} ms | {dur:.2f} | {s['insert_per_s_mean_after_warmup'] / 1e6:.2f} M | {c['learner_wait_during']:.3f} / {c['learner_wait_outside']:.3f} |")
print(f"\nMade by: `./scripts/bench-writer-nice.sh {rounds}` (per-run reports in `{out}/`).")
PY
cat results/load-bench-writer-nice.md
