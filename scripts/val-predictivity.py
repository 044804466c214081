#!/usr/bin/env python3
"""How well each validation world predicts the test worlds, over every archived run.

For every run under results/runs/{nav,ablations}/ that has validation (eval/val), val-cross
(eval/val-cross) and test (eval/test) evaluations, the Pearson correlation across runs between a
validation world's success and Env3's success, and the mean of Env1-3's. A validation world that
ranks recipes as the test worlds do has a high correlation; one that moves the other way under a
change (round 8's val-fast) a low one. Runs are recipes and seeds alike, so this measures ranking
power over the spread the project's experiments produced, nothing more.

    python3 scripts/val-predictivity.py [results/runs] > results/val-predictivity.md
"""
import glob
import json
import statistics
import sys


def successes(path):
    return {r["scenario"]: r["summary"]["success_rate"] for r in json.load(open(path))["results"]}


def corr(a, b):
    ma, mb = statistics.mean(a), statistics.mean(b)
    num = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    den = (sum((x - ma) ** 2 for x in a) * sum((y - mb) ** 2 for y in b)) ** 0.5
    return num / den if den > 0 else float("nan")


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "results/runs"
    rows = []
    for d in sorted(glob.glob(f"{root}/nav/*/") + glob.glob(f"{root}/ablations/*/")):
        try:
            val = successes(d + "eval/val/eval.json")
            val.update(successes(d + "eval/val-cross/eval.json"))
            test = successes(d + "eval/test/eval.json")
        except FileNotFoundError:
            continue
        rows.append((d, val, test))
    if len(rows) < 3:
        sys.exit(f"need at least 3 runs with eval/val, eval/val-cross and eval/test under {root}")
    worlds = [w for w in rows[0][1] if all(w in r[1] for r in rows)]
    env3 = [r[2]["env3"] for r in rows]
    test_mean = [statistics.mean(r[2][w] for w in ("env1", "env2", "env3")) for r in rows]
    print("# Which validation world predicts the test worlds\n")
    print(
        f"Pearson correlation across {len(rows)} archived runs (every recipe and seed with all three "
        "evaluations; fixed sets of 500 episodes per world, eval seed 1000) between a validation "
        "world's success rate and the test worlds'. Validation worlds are for choosing recipes; "
        "this says how much a choice made on each one should be trusted.\n"
    )
    tuning_mean = [statistics.mean(r[1][w] for w in worlds if w != "val-cross") for r in rows]
    # The close recipes: runs whose tuning-world mean is at least 90 %, where the choices of
    # rounds 5-9 were made; outlying weak runs dominate a correlation over all of them.
    close = [i for i, m in enumerate(tuning_mean) if m >= 0.90]
    print(
        "| validation world | mean success | spread (min-max) | r with Env3 | r with mean of Env1-3 "
        f"| r with Env3, the {len(close)} runs at >= 90 % tuning mean |"
    )
    print("|---|---|---|---|---|---|")
    cols = [(w, [r[1][w] for r in rows]) for w in worlds]
    cols.append(("mean of the six tuning worlds", tuning_mean))
    for name, xs in cols:
        print(
            f"| {name} | {100 * statistics.mean(xs):.1f} | {100 * min(xs):.1f}-{100 * max(xs):.1f} "
            f"| {corr(xs, env3):.2f} | {corr(xs, test_mean):.2f} "
            f"| {corr([xs[i] for i in close], [env3[i] for i in close]):.2f} |"
        )
    print(
        f"\nEnv3 over the same runs: mean {100 * statistics.mean(env3):.1f}, "
        f"{100 * min(env3):.1f}-{100 * max(env3):.1f}.\n"
    )
    print("Runs: " + ", ".join(r[0].removeprefix(root + "/").rstrip("/") for r in rows) + ".\n")
    print(f"Made by: `python3 scripts/val-predictivity.py {root}`")


if __name__ == "__main__":
    main()
