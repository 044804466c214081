#!/usr/bin/env bash
# One setting of the replay-server's checkpoint writer against another (issue 12 item 1), under
# the checkpoint load of results/load-bench-checkpoints.md (`acrnav-bench load --seconds 120
# --checkpoint-every-s 15`, a full 2e6 buffer, 8 gRPC inserters and the real learner on the
# machine's cores), the values alternating run by run, ROUNDS rounds:
#
#   ./scripts/bench-checkpoint-writer.sh writer-nice "0 10" 2         (checkpoint.writer_nice)
#   ./scripts/bench-checkpoint-writer.sh write-mb-per-s "0 100" 2     (checkpoint.write_mb_per_s)
#   ./scripts/bench-checkpoint-writer.sh copy-yields "false true" 2   (checkpoint.copy_yields)
#   ./scripts/bench-checkpoint-writer.sh copy-kib-per-hold "4096 1024" 3 (checkpoint.copy_kib_per_hold)
#
# SETTING is the `acrnav-bench load` flag without `--checkpoint-`. Each run's report and JSON go
# to results/load-bench-SETTING/ (`nice10-r1.md`, `rate100-r1.md`, ...), the comparison to
# results/load-bench-SETTING.md. A run whose JSON is there already is kept, so a benchmark cut off
# part way goes on where it stopped (delete a run's files to measure it again). Build first:
# `cargo build --release --workspace --locked`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
setting="$1" values="$2" rounds="${3:-2}"
case "$setting" in
  writer-nice) what="writer nice" tag=nice ;;
  write-mb-per-s) what="write limit (MB/s, 0 = none)" tag=rate ;;
  copy-yields) what="copy yields the lock" tag=yields ;;
  copy-kib-per-hold) what="KiB copied per lock hold" tag=kib ;;
  *) echo "bench-checkpoint-writer.sh: SETTING must be writer-nice, write-mb-per-s, copy-yields or copy-kib-per-hold, got '$setting'" >&2; exit 2 ;;
esac
out="results/load-bench-$setting"
mkdir -p "$out"
for ((r = 1; r <= rounds; r++)); do
  for v in $values; do
    if [ -f "$out/$tag$v-r$r.json" ]; then
      echo "kept $out/$tag$v-r$r.json (measured before)" >&2
      continue
    fi
    ./target/release/acrnav-bench load --seconds 120 --checkpoint-every-s 15 \
      "--checkpoint-$setting" "$v" --out "$out/$tag$v-r$r.md" --json "$out/$tag$v-r$r.json"
  done
done
python3 - "$out" "$rounds" "$setting" "$what" "$tag" $values > "results/load-bench-$setting.md" <<'PY'
import json, sys
out, rounds, setting, what, tag, values = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], sys.argv[6:]
print(f"# Checkpoint writer under load: {what}\n")
print(f"`acrnav-bench load --seconds 120 --checkpoint-every-s 15 --checkpoint-{setting} V`: the real replay-server (full 2e6 buffer, a checkpoint every 15 s) under 8 gRPC inserters and the real learner, the machine's cores shared by all; V = {' and '.join(values)} alternating, run by run. Insert-batch latency in ms during checkpoints and outside them (p50 / p99 / max), the longest buffer-lock hold, the checkpoint's duration, throughput and the learner's wait for batches per second.\n")
print(f"| run | {what} | during: p50 / p99 / max | outside: p50 / p99 / max | longest lock hold | holds the copier was descheduled in, of all | checkpoint s (mean) | inserts/s | learner wait per s during / outside |")
print("|---|---|---|---|---|---|---|---|---|")
for r in range(1, rounds + 1):
    for v in values:
        d = json.load(open(f"{out}/{tag}{v}-r{r}.json"))
        c, s = d["during_checkpoints"], d["summary"]
        ms = lambda xs: " / ".join(f"{x / 1000:.1f}" for x in xs)
        cks = c["checkpoints"]
        hold = max(k["lock_hold_s"] for k in cks) * 1000 if cks else float("nan")
        dur = sum(k["to_s"] - k["from_s"] for k in cks) / len(cks) if cks else float("nan")
        counted = [k for k in cks if k.get("preempted_holds") is not None and k.get("lock_holds") is not None]
        pre = f"{sum(k['preempted_holds'] for k in counted):.0f} of {sum(k['lock_holds'] for k in counted):.0f}" if counted else "- (not counted then)"
        print(f"| {r} | {v} | {ms(c['during_us'])} | {ms(c['outside_us'])} | {hold:.1f} ms | {pre} | {dur:.2f} | {s['insert_per_s_mean_after_warmup'] / 1e6:.2f} M | {c['learner_wait_during']:.3f} / {c['learner_wait_outside']:.3f} |")
cpus = sorted({json.load(open(f"{out}/{tag}{v}-r{r}.json"))["cpu_model"] for r in range(1, rounds + 1) for v in values})
print(f"\nMachine: {' and '.join(cpus)}" + (" (the runs come from different machines, so they do not compare: delete them and measure again)" if len(cpus) > 1 else "") + ".")
print(f"\nMade by: `./scripts/bench-checkpoint-writer.sh {setting} \"{' '.join(values)}\" {rounds}` (per-run reports in `{out}/`).")
PY
cat "results/load-bench-$setting.md"
