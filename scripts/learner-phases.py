#!/usr/bin/env python3
"""Where a distributed run's learner spent its update thread's time, from its metrics log.

    python3 scripts/learner-phases.py RUN_DIR [LINES_PER_ROW] > results/FILE.md

Reads RUN_DIR/learner-metrics.jsonl (one line per 5 s: `window_s` and its phases `waiting_s`,
`tensors_s`, `update_s`, `publish_s`, `checkpoint_s`) and prints a markdown table, one row per
LINES_PER_ROW lines (default 24, two minutes): updates/s, milliseconds per update spent in the
update itself, and each phase's share of the interval. A learner whose `waiting` share is small
is paced by its own thread; a rising ms/update with a flat `waiting` share is the update slowing.
"""
import json
import sys

PHASES = ["waiting_s", "tensors_s", "update_s", "publish_s", "checkpoint_s"]


def main():
    run = sys.argv[1]
    per_row = int(sys.argv[2]) if len(sys.argv) > 2 else 24
    lines = [json.loads(l) for l in open(f"{run}/learner-metrics.jsonl")]
    lines = [l for l in lines if "window_s" in l]
    if not lines:
        sys.exit(f"{run}/learner-metrics.jsonl has no phase fields (a learner older than 3ee114d)")
    print(f"Learner phases of `{run}` (`python3 scripts/learner-phases.py {run} {per_row}`)\n")
    print("| minutes | updates | updates/s | ms/update in the update | waiting % | tensors % "
          "| publish % | checkpoint % | rest % | replay inserted |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    t, before = 0.0, 0
    for i in range(0, len(lines), per_row):
        rows = lines[i:i + per_row]
        window = sum(r["window_s"] for r in rows)
        n = rows[-1]["updates"] - before
        before = rows[-1]["updates"]
        t += window
        s = {k: sum(r[k] for r in rows) for k in PHASES}
        rest = window - sum(s.values())
        share = lambda v: 100 * v / window  # noqa: E731
        ms = 1000 * s["update_s"] / n if n else float("nan")
        print(f"| {t / 60:.1f} | {rows[-1]['updates']} | {n / window:.1f} | {ms:.2f} "
              f"| {share(s['waiting_s']):.1f} | {share(s['tensors_s']):.1f} "
              f"| {share(s['publish_s']):.2f} | {share(s['checkpoint_s']):.2f} "
              f"| {share(rest):.2f} | {rows[-1]['replay_inserted']} |")


if __name__ == "__main__":
    main()
