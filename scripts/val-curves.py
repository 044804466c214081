#!/usr/bin/env python3
"""How fast each recipe learns: its in-training evaluations, by environment step, over its seeds.

Every run evaluates itself during training (train.eval_every, 50 episodes on each of
train.eval_scenarios: the generator, val-sweep and val-fast in configs/nav.toml), and logs it in
metrics.jsonl (rows with kind "eval"). For every label with at least two seeds under
results/runs/{nav,ablations}/: the mean over the three worlds per seed at each logged step, its
mean over seeds ± 95 % CI (Student t), and the unpaired difference to the recipe's ACR-TD3
(Welch), at the steps both have. Those evaluations are small (150 episodes per run and step, a
standard error of about 3 points per seed): this table shows learning speed, and the adoption
rule still reads the fixed 500-episode sets (scripts/val-seven.py).

    python3 scripts/val-curves.py [results/runs] > results/val-curves.md
"""
import glob
import importlib.util
import json
import os
import statistics
import sys

# The statistics and the reference label, defined once in val-seven.py.
_spec = importlib.util.spec_from_file_location(
    "val_seven", os.path.join(os.path.dirname(os.path.abspath(__file__)), "val-seven.py"))
val_seven = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(val_seven)
RECIPE, mean_ci, welch_ci = val_seven.RECIPE, val_seven.mean_ci, val_seven.welch_ci


def curve(path):
    """{env_steps: mean success over the evaluated worlds} of one run's metrics.jsonl."""
    by_step = {}
    for line in open(path):
        row = json.loads(line)
        if row.get("kind") == "eval":
            by_step.setdefault(row["env_steps"], []).append(row["success_rate"])
    return {k: statistics.mean(v) for k, v in by_step.items()}


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "results/runs"
    runs = {}  # label -> {seed: curve}
    for d in sorted(glob.glob(f"{root}/nav/*/") + glob.glob(f"{root}/ablations/*/")):
        try:
            meta = json.load(open(d + "eval/val/eval.json"))
            c = curve(d + "metrics.jsonl")
        except FileNotFoundError:
            continue
        if c:
            runs.setdefault(meta["label"], {})[meta["train_seed"]] = c
    if RECIPE not in runs:
        sys.exit(f"no runs labelled {RECIPE} with metrics.jsonl under {root}")
    base = runs[RECIPE]
    base_steps = sorted(set.intersection(*(set(c) for c in base.values())))
    print("# Learning speed: the in-training evaluations\n")
    print(
        "Success rate of the runs' own evaluations during training (50 episodes on each of the "
        "generator, val-sweep and val-fast, averaged), per recipe the mean over its training seeds "
        f"± 95 % CI over seeds; below it the unpaired difference to {RECIPE} (Welch, points). "
        "Small sets (150 episodes per run and step): learning speed, not the adoption figure "
        "(results/val-seven.md reads the fixed 500-episode sets).\n"
    )
    order = [RECIPE] + sorted(l for l in runs if l != RECIPE and len(runs[l]) >= 2)
    for label in order:
        seeds = sorted(runs[label])
        steps = sorted(set.intersection(*(set(runs[label][s]) for s in seeds)))
        print(f"## {label} (seeds {', '.join(str(s) for s in seeds)})\n")
        print("| env steps | " + " | ".join(f"{k // 1000}k" for k in steps) + " |")
        print("|---|" + "---|" * len(steps))
        print("| success, mean ± CI | " + " | ".join(
            mean_ci([runs[label][s][k] for s in seeds]) for k in steps) + " |")
        if label != RECIPE:
            print(f"| difference to {RECIPE} (Welch) | " + " | ".join(
                welch_ci([runs[label][s][k] for s in seeds], [base[s][k] for s in base])
                if k in base_steps else "-" for k in steps) + " |")
        print()
    print(f"Made by: `python3 scripts/val-curves.py {root}`")


if __name__ == "__main__":
    main()
