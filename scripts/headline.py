#!/usr/bin/env python3
"""The headline: the four algorithms at each budget of the recipe, one row each, from the tables.

    python3 scripts/headline.py [RESULTS]   # default results; prints markdown

Every figure is copied from a table that `./scripts/nav-experiments.sh tables` has just written,
so that the headline of results/navigation.md and README.md is read, not retyped:

- Env1-3 success: results/table2.md ("Table 2.", each world's own goal rule);
- Env3 with goals off every mover's path: results/test-path/table2.md;
- path efficiency: results/table3.md ("Path efficiency");
- the seven-world validation mean, val-fast and the difference to ACR-TD3 paired by seed:
  results/val-seven.md (the table of that budget, "every algorithm against ACR-TD3 ...").

The timed two hours of `acrnav run` read the same files under results/sixty/ (the archive's
`sixty` runs, written by the same `tables` step); a missing one of those shows "-".

A budget gets a table once ACR-TD3 has a row in its table2.md at it. A baseline without runs
at that budget, or without its val-seven row yet, shows "-" in the missing columns.

Layout: `section()` cuts one `## ` section of a markdown file, `rows()` reads its table into
label -> cells; `main()` prints one table per budget.
"""
import importlib.util
import os
import sys
from decimal import ROUND_HALF_UP, Decimal

# The reference label, the budgets' label suffixes and their val-seven headings, defined once in
# val-seven.py.
_spec = importlib.util.spec_from_file_location(
    "val_seven", os.path.join(os.path.dirname(os.path.abspath(__file__)), "val-seven.py"))
val_seven = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(val_seven)
RECIPE = val_seven.RECIPE
ALGORITHMS = [RECIPE, "TD3", "SAC", "DDPG"]
# (label suffix, what the budget is, the heading of its table in val-seven.md, the directory of its
# Env1-3 tables under RESULTS): the recipe's budget since round 17 first, then the timed two hours
# of `acrnav run` (item 27 on; the headline moves there once every baseline has three seeds), then
# the budget of rounds 14-16.
BUDGETS = [
    (val_seven.DOUBLED_SUFFIX, "the recipe's 2.4M steps (configs/nav.toml since round 17)",
     val_seven.DOUBLED_TITLE, ""),
    (val_seven.TWO_HOURS_SUFFIX,
     "two hours of ./scripts/main.sh (acrnav run, configs/ablations/nav-sixty-4800k.toml: 4.8M "
     "steps or 120 minutes, whichever ends first; results/sixty/)",
     val_seven.TWO_HOURS_TITLE, "sixty"),
    (val_seven.BUDGET_SUFFIX, "1.2M steps (configs/ablations/nav-1200k.toml, the recipe of rounds 14-16)",
     val_seven.BUDGET_TITLE, ""),
]


def section(path, heading, required=True):
    """The lines of the first `## ` section of `path` whose heading starts with `heading`; if the
    file or the section is missing, exit naming them, or return [] when it is not `required`."""
    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except FileNotFoundError:
        if not required:
            return []
        sys.exit(f"{path}: not found (./scripts/nav-experiments.sh tables writes it)")
    for i, line in enumerate(lines):
        if line.startswith("## " + heading):
            end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
            return lines[i + 1:end]
    if not required:
        return []
    sys.exit(f"{path}: no section starting with '## {heading}'")


def rows(lines):
    """label -> the row's cells, for the first markdown table in `lines` (header and rule skipped)."""
    table = {}
    body = [l for l in lines if l.startswith("|")][2:]
    for line in body:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        table.setdefault(cells[0], cells[1:])
    return table


def seeds_of(cell):
    """`96.0% ± 1.9 (5 seeds)` -> 5; `96.4% (1 seed)` -> 1."""
    inside = cell.rsplit("(", 1)[-1].split()[0]
    return int(inside) if inside.isdigit() else 0


def figure(cell):
    """`96.0% ± 1.9 (5 seeds)` -> `96.0 ± 1.9`; `1.063 ± 0.050 (5 seeds)` -> `1.063 ± 0.050`."""
    return cell.split(" (")[0].replace("%", "")


def two_places(number):
    """`1.015` -> `1.02`: rounded half up from the table's digits, as a reader would round them."""
    return str(Decimal(number).quantize(Decimal("0.01"), rounding=ROUND_HALF_UP))


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "results"
    print("# The headline: the four algorithms at each budget of the recipe\n")
    print(
        "Mean over training seeds ± 95 % CI over seeds; fixed sets of 500 episodes per world, eval "
        "seed 1000. Env1-3 with each world's own goal rule (results/table2.md) and Env3 with goals "
        "off every mover's path (results/test-path/table2.md); path efficiency of successful "
        "episodes, path length / start-goal distance (results/table3.md); the seven-world "
        "validation mean, val-fast, and the difference to ACR-TD3 on the seven-world mean paired "
        "by seed (results/val-seven.md); the timed runs' from the same files under results/sixty/. "
        "Paper: ACR-TD3 99.00 / 98.00 / 96.67 %."
    )
    for suffix, what, seven_heading, subdir in BUDGETS:
        reference = RECIPE + suffix
        # The timed runs' tables are written only once a timed run is archived.
        required = not subdir
        tables = os.path.join(root, subdir)
        success = rows(section(f"{tables}/table2.md", "Table 2.", required))
        if reference not in success:
            continue
        path = rows(section(f"{tables}/test-path/table2.md", "Table 2.", required))
        efficiency = rows(section(f"{tables}/table3.md", "Path efficiency", required))
        seven = rows(section(f"{root}/val-seven.md", seven_heading, required=False))
        print(f"\n## At {what}\n")
        print(
            "| algorithm | seeds | Env1 / Env2 / Env3 success | Env3, goals off mover paths "
            "| path efficiency Env1 / 2 / 3 | seven-world mean | val-fast | paired vs ACR-TD3 |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for algo in ALGORITHMS:
            label = algo + suffix
            if label not in success:
                print(f"| {algo} | 0 | - | - | - | - | - | - |")
                continue
            env = success[label]
            n = seeds_of(env[4])
            worlds = " / ".join(figure(env[i]) for i in (0, 2, 4))
            goals_off = figure(path[label][4]) if label in path else "-"
            eff = " / ".join(two_places(figure(c).split()[0]) for c in efficiency.get(label, [])[:3]) or "-"
            v = seven.get(label)
            seven_mean, fast = (v[1], v[4]) if v else ("-", "-")
            paired = "(reference)" if label == reference else (v[7] if v else "-")
            print(f"| {algo} | {n} | {worlds} | {goals_off} | {eff} | {seven_mean} | {fast} | {paired} |")
    print(f"\nMade by: `python3 scripts/headline.py {root}`")


if __name__ == "__main__":
    main()
