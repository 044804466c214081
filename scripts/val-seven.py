#!/usr/bin/env python3
"""The seven-world validation mean of every recipe, with its seeds and its paired differences.

Round 9 added val-cross (the test worlds' failure kind) to the six tuning worlds, and the choices
from round 10 on are made on the mean over all seven. For every label (one recipe, its runs the
seeds) under results/runs/{nav,ablations}/ with eval/val and eval/val-cross: the seven-world mean
per seed, its mean over seeds with a 95 % CI over seeds (Student t), the six-world mean beside it,
and the difference to the 600k recipe's ACR-TD3 (label `ACR-TD3`, configs/ablations/nav-600k.toml,
the base of every 600k ablation) paired by training seed, per seed and as a mean over the shared
seeds ± 95 % CI (Student t, n - 1 degrees of freedom): the figure the adoption rule of a change
reads (its CI above zero). A second table compares every algorithm at the recipe's budget of rounds
14-16 (1.2M steps, configs/ablations/nav-1200k.toml; labels `<algorithm> budget-1200k`) with
ACR-TD3 there: the headline's comparison of those rounds. A third compares the budget ablations (AGAINST_BUDGET: that budget's
update count on 600k steps, twice the budget, and twice the budget's data at the 1.2M budget's
update count) with the same reference, and AGAINST_DOUBLED with ACR-TD3 at 2.4M. Once an algorithm
other than ACR-TD3 has runs at twice the budget (labels `<algorithm> budget-2400k`, round 17), a
fourth compares every algorithm there with ACR-TD3 there (the headline's comparison since the
recipe moved to 2.4M, configs/nav.toml), and a fifth each algorithm at 2.4M
with itself at 1.2M. A sixth judges AGAINST_ROUND_18 (round 19: a less pessimistic target) against
round 18's runs, on success and on path efficiency (the seven-world mean of each world's mean
over its successful episodes; lower is more direct), paired by seed. Last, the timed runs of
`acrnav run` (results/runs/sixty/, `./scripts/nav-experiments.sh sixty`): every algorithm at two
hours against ACR-TD3 at two hours (the verdict of items 29-34), and ACR-TD3's timed arms against
the hour of `./scripts/main.sh` (item 27: two hours against one).

    python3 scripts/val-seven.py [results/runs] > results/val-seven.md
"""
import glob
import json
import statistics
import sys

# Two-sided 95 % Student t quantiles by degrees of freedom (n - 1 seeds).
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}
RECIPE = "ACR-TD3"
# Labels of the runs at the budget of rounds 14-16, 1.2M steps, end in this (`TD3 budget-1200k`, ...).
BUDGET_SUFFIX = " budget-1200k"
# Labels of the runs at twice that budget, 2.4M steps (rounds 16 and 17; the recipe since round 17).
DOUBLED_SUFFIX = " budget-2400k"
# The headings of the per-budget tables (scripts/headline.py finds them by these).
BUDGET_TITLE = "At 1.2M steps (the recipe of rounds 14-16)"
DOUBLED_TITLE = "At 2.4M steps (the recipe since round 17)"
# Item 35: the ACR terms one at a time off, at 600k in bf16, against the bf16 recipe retrained at
# the same commit beside them.
BF16_REF = "ACR-TD3 bf16-ref"
AGAINST_BF16_REF = ["ACR-TD3 bf16-no-obstacle", "ACR-TD3 bf16-no-smooth"]
# The timed runs' labels (`acrnav run`, results/runs/sixty/): the hour of `./scripts/main.sh`
# (configs/nav-hour.toml) and two hours of it (configs/ablations/nav-sixty-4800k.toml), and the
# heading of the two hours' table.
HOUR_SUFFIX = " main.sh-60min-updates-0.125"
TWO_HOURS_SUFFIX = " main.sh-120min-updates-0.125"
TWO_HOURS_TITLE = "The timed runs at two hours (acrnav run, 4.8M steps or 120 minutes)"
# Recipes judged against the recipe at its 1.2M budget, not against 600k (results/navigation.md):
# the 1.2M budget's update count on 600k steps (round 15: updates or data), and twice the budget.
AGAINST_BUDGET = ["ACR-TD3 updates-0.5", "ACR-TD3 budget-2400k", "ACR-TD3 2400k-updates-0.125"]
# Recipes judged against ACR-TD3 at twice the budget too (round 18: its data at half the updates).
AGAINST_DOUBLED = ["ACR-TD3 2400k-updates-0.125"]
# Recipes judged against round 18's runs, on path efficiency as well as success (rounds 19-20).
ROUND_18 = "ACR-TD3 2400k-updates-0.125"
AGAINST_ROUND_18 = [
    "ACR-TD3 2400k-updates-0.125-target-0.75",
    "ACR-TD3 2400k-updates-0.125-target-noise-0.1",
]


def load(path):
    """Label, training seed, and per scenario its success rate and mean path efficiency."""
    d = json.load(open(path))
    summaries = {r["scenario"]: r["summary"] for r in d["results"]}
    success = {w: s["success_rate"] for w, s in summaries.items()}
    path = {w: s["mean_path_efficiency"] for w, s in summaries.items()}
    return d["label"], d["train_seed"], success, path


def mean_ci(xs, scale=100, digits=1, sign=""):
    """`mean ± CI` of `xs` times `scale` (percent by default; `sign="+"` for differences); a
    single seed has no interval."""
    m = scale * statistics.mean(xs)
    if len(xs) < 2:
        return f"{m:{sign}.{digits}f} (1 seed)"
    ci = scale * T95.get(len(xs) - 1, 1.96) * statistics.stdev(xs) / len(xs) ** 0.5
    return f"{m:{sign}.{digits}f} ± {ci:.{digits}f}"


def welch_ci(xs, ys):
    """`mean(xs) - mean(ys) ± CI` in points, unpaired (Welch: Satterthwaite degrees of freedom,
    rounded down, so the interval errs wide)."""
    if len(xs) < 2 or len(ys) < 2:
        return "-"
    vx, vy = statistics.variance(xs) / len(xs), statistics.variance(ys) / len(ys)
    m = 100 * (statistics.mean(xs) - statistics.mean(ys))
    if vx + vy == 0:
        return f"{m:+.1f} ± 0.0"
    df = (vx + vy) ** 2 / (vx**2 / (len(xs) - 1) + vy**2 / (len(ys) - 1))
    t = T95.get(max(1, int(df)), 1.96)
    return f"{m:+.1f} ± {100 * t * (vx + vy) ** 0.5:.1f}"


def paired(runs, reference, label, field, scale=100, digits=1):
    """`label`'s per-seed differences in `field` (an index into a seed's tuple) to `reference`,
    as text, and their mean ± CI (Student t)."""
    if label == reference:
        return "(the reference)", "-"
    base, by_seed = runs[reference], runs[label]
    diffs = [(s, by_seed[s][field] - base[s][field]) for s in sorted(by_seed) if s in base]
    if not diffs:
        return "", "-"
    text = ", ".join(f"s{s} {scale * d:+.{digits}f}" for s, d in diffs)
    return text, mean_ci([d for _, d in diffs], scale, digits, "+")


def table(runs, reference, order):
    """One Markdown table: each label of `order` against `reference`, paired by seed and Welch."""
    base = runs[reference]
    print(f"| recipe | seeds | seven-world mean | six-world mean | val-cross | val-fast | generator | paired difference to {reference}, by seed | paired difference, mean ± CI | unpaired difference to all {reference} seeds (Welch) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label in order:
        by_seed = runs[label]
        seeds = sorted(by_seed)
        seven = [by_seed[s][0] for s in seeds]
        six = [by_seed[s][1] for s in seeds]

        def world(name):
            return statistics.mean(by_seed[s][2][name] for s in seeds)

        paired_txt, paired_ci = paired(runs, reference, label, 0)
        base_seven = [v[0] for v in base.values()]
        unpaired = welch_ci(seven, base_seven) if label != reference else "-"
        print(
            f"| {label} | {', '.join(str(s) for s in seeds)} | {mean_ci(seven)} "
            f"| {mean_ci(six)} | {100 * world('val-cross'):.1f} "
            f"| {100 * world('val-fast'):.1f} | {100 * world('gen-train'):.1f} | {paired_txt} | {paired_ci} | {unpaired} |"
        )


def path_table(runs, reference, order):
    """Seven-world path efficiency of each label of `order`, paired by seed with `reference`."""
    print(f"| recipe | seeds | seven-world path efficiency | paired difference to {reference}, by seed | paired difference, mean ± CI |")
    print("|---|---|---|---|---|")
    for label in order:
        by_seed = runs[label]
        seeds = sorted(by_seed)
        paired_txt, paired_ci = paired(runs, reference, label, 4, 1, 3)
        print(
            f"| {label} | {', '.join(str(s) for s in seeds)} "
            f"| {mean_ci([by_seed[s][4] for s in seeds], 1, 3)} | {paired_txt} | {paired_ci} |"
        )


def budget_table(runs, order, suffix, title, reference_text):
    """Every algorithm whose label ends in `suffix` against ACR-TD3 at that budget, success and
    path efficiency, once the reference and at least one other algorithm have runs there."""
    labels = [l for l in order if l.endswith(suffix)]
    reference = RECIPE + suffix
    if reference not in labels or len(labels) < 2:
        return
    print(
        f"\n## {title}: every algorithm against {reference}\n\n"
        f"The same figures, the reference being {reference_text}; a label with fewer than 3 "
        "seeds is still in progress.\n"
    )
    rows = [reference] + [l for l in labels if l != reference]
    table(runs, reference, rows)
    print()
    path_table(runs, reference, rows)


def ablation_table(runs, reference, labels, heading, text, paths=False):
    """The labels of `labels` that have runs against `reference`, under `heading` and `text`;
    with `paths`, their path efficiency too."""
    against = [l for l in labels if l in runs]
    if reference not in runs or not against:
        return
    print(f"\n## {heading}: against {reference}\n\n{text}\n")
    table(runs, reference, [reference] + against)
    if paths:
        print()
        path_table(runs, reference, [reference] + against)


def collect(root, dirs):
    """label -> {seed: (seven, six, worlds, run, seven-world path efficiency)} of the run
    directories `dirs` under `root` that have eval/val and eval/val-cross with all seven worlds."""
    runs = {}
    for d in sorted(dirs):
        try:
            label, seed, val, val_path = load(d + "eval/val/eval.json")
            _, _, cross, cross_path = load(d + "eval/val-cross/eval.json")
        except FileNotFoundError:
            continue
        worlds = dict(val, **cross)
        if len(worlds) != 7:
            continue
        six = statistics.mean(val.values())
        seven = statistics.mean(worlds.values())
        path = statistics.mean(dict(val_path, **cross_path).values())
        run = d.removeprefix(root + "/").rstrip("/")
        runs.setdefault(label, {})[seed] = (seven, six, worlds, run, path)
    return runs


def runs_line(runs, order):
    """The archived run directories of each label of `order`, as one line."""
    return "Runs: " + "; ".join(
        f"{label}: " + ", ".join(runs[label][s][3] for s in sorted(runs[label])) for label in order
    ) + "."


def timed_tables(root):
    """The timed runs of `acrnav run` (results/runs/sixty/, `./scripts/nav-experiments.sh sixty`):
    every algorithm at two hours against ACR-TD3 at two hours, and the hour's one-field arms
    (two hours, three-step returns, bf16) against the hour, success and path efficiency."""
    timed = collect(root, glob.glob(f"{root}/sixty/*/"))
    hour, two_hours = RECIPE + HOUR_SUFFIX, RECIPE + TWO_HOURS_SUFFIX
    if hour not in timed and two_hours not in timed:
        return
    order = [l for l in (hour, two_hours) if l in timed] + sorted(
        l for l in timed if l not in (hour, two_hours))
    budget_table(timed, order, TWO_HOURS_SUFFIX, TWO_HOURS_TITLE,
                 "ACR-TD3's two hours of `./scripts/main.sh --config "
                 "configs/ablations/nav-sixty-4800k.toml --minutes 120` (4.8M steps or the clock, "
                 "whichever ends first; results/sixty/budget.md says which)")
    ablation_table(
        timed, hour, [l for l in order if l != hour and l.startswith(RECIPE + " ")],
        "The hour's arms",
        "ACR-TD3 timed runs judged against the hour (`./scripts/main.sh`, configs/nav-hour.toml): "
        "`main.sh-120min-updates-0.125` two hours of the same recipe (item 27: adopted for the "
        "two-hour arm if the paired CI lies above zero), `main.sh-60min` the hour at 0.25 updates "
        "per step (item 19, the default before item 21), `-n-step-3` three-step returns (item "
        "22), `-bf16` bf16 products (item 26); one seed is no verdict.",
        paths=True,
    )
    print("\n" + runs_line(timed, order))


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "results/runs"
    runs = collect(root, glob.glob(f"{root}/nav/*/") + glob.glob(f"{root}/ablations/*/"))
    if RECIPE not in runs:
        sys.exit(f"no runs labelled {RECIPE} with eval/val and eval/val-cross under {root}")
    print("# The seven-world validation mean\n")
    print(
        "The six tuning worlds and val-cross (scenarios/validation/, the generator), fixed sets of "
        "500 episodes each, eval seed 1000; per recipe the mean over its training seeds ± 95 % CI "
        f"over seeds (Student t), and the difference to the recipe's {RECIPE} paired by training "
        "seed (points). Tuning only: the test worlds are not in it.\n\n"
        "A seed pairs a seed number, not the same episodes: runs trained at different commits "
        "draw other episodes from the first step on (the archived runs span several commits, each "
        "in its run.json), so the last column also gives the unpaired difference to all of "
        f"{RECIPE}'s seeds (Welch), which does not lean on the pairing.\n"
    )
    order = [RECIPE] + sorted(l for l in runs if l != RECIPE)
    table(runs, RECIPE, order)
    # The recipe's budget of rounds 14-16 (adopted in round 13): every algorithm at 1.2M against
    # ACR-TD3 at 1.2M.
    budget_table(runs, order, BUDGET_SUFFIX, BUDGET_TITLE,
                 "the recipe at 1.2M steps (configs/ablations/nav-1200k.toml), the headline's budget "
                 "of rounds 14-16")
    ablation_table(
        runs, RECIPE + BUDGET_SUFFIX, AGAINST_BUDGET, "Budget ablations",
        "Recipes judged against the recipe at 1.2M steps. `updates-0.5`: 600k steps at 0.5 "
            "updates per step, the 1.2M recipe's update count on half its data (level by Welch "
            "says the updates made the budget's gain, lower says the data did). `budget-2400k`: "
            "2.4M steps at 0.25 (adopted if the paired CI lies above zero). "
            "`2400k-updates-0.125`: 2.4M steps at 0.125, the 1.2M recipe's update count on twice "
            "its data (round 18: data alone helps if the paired CI lies above zero).",
    )
    # Round 17: every algorithm at twice the budget against ACR-TD3 there (the headline's
    # comparison since the recipe moved to 2.4M), and each algorithm at 2.4M against itself at 1.2M.
    budget_table(runs, order, DOUBLED_SUFFIX, DOUBLED_TITLE,
                 "ACR-TD3 at 2.4M steps (configs/ablations/nav-budget-2400k.toml; the recipe, "
                 "configs/nav.toml, since round 17)")
    doubled = [l for l in order if l.endswith(DOUBLED_SUFFIX)]
    doubled_ref = RECIPE + DOUBLED_SUFFIX
    ablation_table(
        runs, doubled_ref, AGAINST_DOUBLED, "Update ablations at 2.4M steps",
        "`2400k-updates-0.125`: the same 2.4M steps at half the updates (round 18: equivalent "
        "if the paired CI contains zero and its lower end lies above -1.5 points).",
        paths=True,
    )
    ablation_table(
        runs, ROUND_18, AGAINST_ROUND_18, "Target ablations at 2.4M steps and 0.125 updates per step",
        "`2400k-updates-0.125-target-0.75`: round 18's runs with the target critics' "
        "0.75 min + 0.25 max in place of their minimum (round 19: adopted if the seven-world path "
        "efficiency's paired CI lies below zero and the success's paired CI has its lower end "
        "above -1.5 points). `2400k-updates-0.125-target-noise-0.1`: round 18's runs with "
        "TD3's target smoothing at 0.1 instead of 0.2 (round 20, the same rule).",
        paths=True,
    )
    ablation_table(
        runs, BF16_REF, AGAINST_BF16_REF, "The ACR terms one at a time, at 600k in bf16",
        "`bf16-no-obstacle`: configs/ablations/nav-bf16.toml with the obstacle-distance term "
        "(eq. 5) off, trained side by side with its reference per seed (item 35: eq. 5 helps "
        "success if the paired CI lies below zero, costs path length if the path efficiency's "
        "lies below zero). `bf16-no-smooth`: the smoothing term (eq. 4) off, by the same rule "
        "against the same reference (item 38).",
        paths=True,
    )
    # ACR-TD3's own is the budget ablations' table above.
    gains = [
        l for l in doubled
        if l != doubled_ref and l.removesuffix(DOUBLED_SUFFIX) + BUDGET_SUFFIX in runs
    ]
    if gains:
        print(
            "\n## What twice the budget gives each algorithm: 2.4M against 1.2M steps\n\n"
            "Each algorithm at 2.4M steps against the same algorithm at 1.2M "
            "(configs/ablations/nav-1200k.toml), "
            "paired by seed.\n"
        )
        for i, label in enumerate(gains):
            base = label.removesuffix(DOUBLED_SUFFIX) + BUDGET_SUFFIX
            if i:
                print()
            table(runs, base, [base, label])
    print("\n" + runs_line(runs, order))
    timed_tables(root)
    print(f"\nMade by: `python3 scripts/val-seven.py {root}`")


if __name__ == "__main__":
    main()
