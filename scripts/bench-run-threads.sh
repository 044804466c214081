#!/usr/bin/env bash
# The learner's libtorch pool inside the real distributed run (issue 11, item 3: "the real run
# gets the speed"): `acrnav run --config configs/nav.toml` (the recipe in ./scripts/main.sh's
# processes: replay-server, learner, 2 shm actor-workers) for a few minutes per setting of
# `--learner-threads` and `--learner-omp-wait`, the settings alternating in each round, and the
# learner's updates per second over the part of each run after its first minute (the replay's
# warm-up and the first updates) -> results/run-threads.md and .json. Complements
# ./scripts/bench-learner-threads.sh, which times the update alone: here the learner's pool
# shares the 2 cores with its own sampler and gRPC threads, the replay-server and the actors.
# The machine must be otherwise idle.
#
#   ./scripts/bench-run-threads.sh               # 1 round of 200 s per setting, ~14 min
#   ROUNDS=2 SECONDS_PER=300 ./scripts/bench-run-threads.sh
#   ROUNDS=3 SETTINGS="1:passive 2:passive" ./scripts/bench-run-threads.sh   # two settings only
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bin="${ACRNAV_BIN:-./target/release/acrnav}"
rounds="${ROUNDS:-1}" seconds="${SECONDS_PER:-200}"
# THREADS:WAIT pairs; "1:passive" (what ran before the setting existed) is the reference of every ratio.
read -r -a pairs <<<"${SETTINGS:-1:passive 2:passive 2:active 1:active}"
settings=()
for p in "${pairs[@]}"; do
  [[ "$p" =~ ^[1-9][0-9]*:(passive|active)$ ]] || { echo "SETTINGS: bad pair '$p' (want THREADS:passive|active)" >&2; exit 2; }
  settings+=("${p/:/ }")
done
[[ " ${pairs[*]} " == *" 1:passive "* ]] || { echo "SETTINGS must include 1:passive, the reference" >&2; exit 2; }
[ -x "$bin" ] || { echo "$bin not found: cargo build --release --workspace --bins" >&2; exit 2; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
export OMP_WAIT_POLICY=PASSIVE
for r in $(seq "$rounds"); do
  for s in "${settings[@]}"; do
    read -r t w <<<"$s"
    out="$tmp/$r-$t-$w"
    "$bin" run --config configs/nav.toml --seed 0 --eval-episodes 0 --out "$out" \
      --minutes "$(python3 -c "print($seconds / 60)")" --learner-threads "$t" --learner-omp-wait "$w" \
      > "$out.log" 2>&1 || { echo "acrnav run failed: see $out.log" >&2; cat "$out.log" >&2; exit 1; }
    cp "$out/metrics.jsonl" "$tmp/$r-$t-$w.metrics.jsonl"
    rm -rf "$out"
  done
done
mkdir -p results
python3 - "$tmp" "$rounds" "$seconds" "$bin" "${settings[@]}" <<'PY'
import json, os, statistics, sys
tmp, rounds, seconds, bin = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
settings = [tuple(s.split()) for s in sys.argv[5:]]
cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
FROM = 60.0  # s: after the replay's warm-up and the first updates
raw = []
for r in range(1, rounds + 1):
    for t, w in settings:
        rows = [x for x in map(json.loads, open(f"{tmp}/{r}-{t}-{w}.metrics.jsonl")) if x.get("kind") == "train"]
        a = next(x for x in rows if x["wall_s"] >= FROM)
        b = rows[-1]
        dt = b["wall_s"] - a["wall_s"]
        raw.append({"round": r, "learner_threads": int(t), "learner_omp_wait": w, "from_s": a["wall_s"], "to_s": b["wall_s"],
                    "updates_per_s": (b["updates"] - a["updates"]) / dt,
                    "env_steps_per_s": (b["env_steps"] - a["env_steps"]) / dt})
json.dump({"cpu": cpu, "cores": os.cpu_count(), "rounds": rounds, "seconds": seconds, "measurements": raw},
          open("results/run-threads.json", "w"), indent=1)
def get(r, t, w, k):
    return next(x[k] for x in raw if (x["round"], x["learner_threads"], x["learner_omp_wait"]) == (r, int(t), w))
out = open("results/run-threads.md", "w")
out.write("# The learner's thread pool in the real run\n\n")
out.write(f"Command: `./scripts/bench-run-threads.sh` ({rounds} round(s) of {seconds:.0f} s of `{bin} run --config "
          "configs/nav.toml --seed 0 --eval-episodes 0 --learner-threads T --learner-omp-wait W` per setting, the "
          "settings one after the other in each round; every other process one sleeping thread).\n\n")
out.write(f"Machine: {cpu}, {os.cpu_count()} cores, otherwise idle. Rates over each run after its first "
          f"{FROM:.0f} s (the replay's warm-up), from its metrics.jsonl.\n\n")
out.write("| learner threads | learner OMP_WAIT_POLICY | learner updates/s (median) | range over rounds | env steps/s | "
          "against 1 thread, passive (median of the per-round ratios) | per-round ratios |\n|---|---|---|---|---|---|---|\n")
for t, w in settings:
    u = [get(r, t, w, "updates_per_s") for r in range(1, rounds + 1)]
    e = [get(r, t, w, "env_steps_per_s") for r in range(1, rounds + 1)]
    q = [get(r, t, w, "updates_per_s") / get(r, "1", "passive", "updates_per_s") for r in range(1, rounds + 1)]
    out.write(f"| {t} | {w.upper()} | {statistics.median(u):.1f} | {min(u):.1f}-{max(u):.1f} | "
              f"{statistics.median(e):.0f} | **{statistics.median(q):.2f}x** | {', '.join(f'{x:.2f}' for x in q)} |\n")
out.write("\nThe update alone, timed outside the run: `results/learner-threads.md`. Raw: `results/run-threads.json`.\n")
PY
cat results/run-threads.md
