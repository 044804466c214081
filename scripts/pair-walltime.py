#!/usr/bin/env python3
"""Two `acrnav train` runs started together side by side: the wall time each took to each step
count, and their ratio, from their metrics logs.

    python3 scripts/pair-walltime.py RUN_A RUN_B [ROWS] > results/FILE.md

Reads RUN_{A,B}/metrics.jsonl (`kind = "train"` lines carry `env_steps`, `wall_s` since the
run's start, and `updates_per_s`) and prints a markdown table at ROWS step counts both runs
logged (default 10): each run's wall seconds, the ratio B/A (above 1: A got there sooner) and
the ratio over each segment since the previous row. The ratio is one of peers side by side only
while both ran: once one has finished, the other has the machine to itself, which the last
segment of the slower run then flatters.
"""
import json
import sys


def train_lines(run):
    lines = [json.loads(l) for l in open(f"{run}/metrics.jsonl")]
    return {l["env_steps"]: l for l in lines if l.get("kind") == "train" and "wall_s" in l}


def main():
    a, b = sys.argv[1], sys.argv[2]
    rows = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    la, lb = train_lines(a), train_lines(b)
    common = sorted(set(la) & set(lb))
    if not common:
        sys.exit(f"{a} and {b} logged no common step count")
    step = max(1, len(common) // rows)
    picks = common[step - 1 :: step]
    if picks[-1] != common[-1]:
        picks.append(common[-1])
    print(f"`{a}` (A) against `{b}` (B), started together "
          f"(`python3 scripts/pair-walltime.py {a} {b} {rows}`)\n")
    print("| env steps | A wall s | B wall s | B / A | segment B / A | A updates/s | B updates/s |")
    print("|---|---|---|---|---|---|---|")
    prev = (0.0, 0.0)
    for s in picks:
        wa, wb = la[s]["wall_s"], lb[s]["wall_s"]
        seg = (wb - prev[1]) / (wa - prev[0]) if wa > prev[0] else float("nan")
        print(f"| {s} | {wa:.0f} | {wb:.0f} | {wb / wa:.3f} | {seg:.3f} "
              f"| {la[s].get('updates_per_s', float('nan')):.1f} "
              f"| {lb[s].get('updates_per_s', float('nan')):.1f} |")
        prev = (wa, wb)


if __name__ == "__main__":
    main()
