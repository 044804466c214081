#!/usr/bin/env bash
# The learner's libtorch thread pool on this machine (issue 11, item 3: per-process thread counts
# and wait policy for `acrnav run` chosen from measurements). ACR-TD3's fp32 update with the
# recipe's shapes (configs/nav.toml) at 1 and 2 intra-op threads, each with OMP_WAIT_POLICY
# PASSIVE (threads sleep when idle, what every child of `acrnav run` got) and ACTIVE (they spin,
# libgomp's default), the four settings alternating in each round, one process per measurement
# (libgomp reads the wait policy once per process) -> results/learner-threads.md and .json.
# The machine must be otherwise idle: two threads need both cores.
#
#   ./scripts/bench-learner-threads.sh            # 3 rounds of 10 s per setting, ~3 min
#   ROUNDS=5 SECONDS_PER=20 ./scripts/bench-learner-threads.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bin="${ACRNAV_BENCH_BIN:-./target/release/acrnav-bench}"
rounds="${ROUNDS:-3}" seconds="${SECONDS_PER:-10}"
[ -x "$bin" ] || { echo "$bin not found: cargo build --release --workspace --bins" >&2; exit 2; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for r in $(seq "$rounds"); do
  for t in 1 2; do
    for w in PASSIVE ACTIVE; do
      OMP_WAIT_POLICY="$w" "$bin" learner --config configs/nav.toml --algos acr-td3 --precisions f32 \
        --rounds 1 --seconds "$seconds" --threads "$t" --out "$tmp/$r-$t-$w.md" > /dev/null
    done
  done
done
mkdir -p results
python3 - "$tmp" "$rounds" "$seconds" "$bin" <<'PY'
import json, os, statistics, sys
tmp, rounds, seconds, bin = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
settings = [(t, w) for t in (1, 2) for w in ("PASSIVE", "ACTIVE")]
raw, cpu, libtorch = [], None, None
for r in range(1, rounds + 1):
    for t, w in settings:
        d = json.load(open(f"{tmp}/{r}-{t}-{w}.json"))
        cpu, libtorch = d["cpu"], d["libtorch"]
        (m,) = d["measurements"]
        raw.append({"round": r, "threads": t, "omp_wait_policy": w, "updates_per_s": m["updates_per_s"],
                    "loadavg_before": m["loadavg_before"]})
def rate(r, t, w):
    return next(x["updates_per_s"] for x in raw if (x["round"], x["threads"], x["omp_wait_policy"]) == (r, t, w))
json.dump({"cpu": cpu, "cores": os.cpu_count(), "libtorch": libtorch, "rounds": rounds, "seconds": float(seconds),
           "measurements": raw}, open("results/learner-threads.json", "w"), indent=1)
out = open("results/learner-threads.md", "w")
out.write("# The learner's thread pool: threads and wait policy\n\n")
out.write(f"Command: `./scripts/bench-learner-threads.sh` ({rounds} rounds of {seconds} s per setting, the four "
          "settings one after the other in each round, a process each).\n\n")
out.write(f"Machine: {cpu}, {os.cpu_count()} cores, otherwise idle. libtorch {libtorch} (tch), release build "
          f"(`{bin} learner --config configs/nav.toml --algos acr-td3 --precisions f32`). Update: ACR-TD3, "
          "fp32, batch 256, shapes of `configs/nav.toml` (as `results/learner-bench.md`).\n\n")
out.write("| libtorch threads | OMP_WAIT_POLICY | updates/s (median) | range over rounds | "
          "against 1 thread, PASSIVE (median of the per-round ratios) | per-round range |\n")
out.write("|---|---|---|---|---|---|\n")
for t, w in settings:
    rates = [rate(r, t, w) for r in range(1, rounds + 1)]
    ratios = [rate(r, t, w) / rate(r, 1, "PASSIVE") for r in range(1, rounds + 1)]
    out.write(f"| {t} | {w} | {statistics.median(rates):.1f} | {min(rates):.1f}-{max(rates):.1f} | "
              f"**{statistics.median(ratios):.2f}x** | {min(ratios):.2f}-{max(ratios):.2f}x |\n")
out.write("\nThe raw measurements, with the load average before each, are in `results/learner-threads.json`. "
          "In `acrnav run` the learner's pool is `--learner-threads` and `--learner-omp-wait`; every other "
          "process keeps `--threads` sleeping threads.\n")
PY
cat results/learner-threads.md
