#!/usr/bin/env python3
"""Records in an archived run's run.json how many sittings trained it.

    python3 scripts/record-sittings.py RUN_DIR ARCHIVE_DIR

A run that outlives a session is resumed from its checkpoint (`acrnav train --resume`), and every
sitting seeds its environments anew (`sitting_seed` in learner/src/train.rs), so a resumed run is
another draw of its seed, not the uninterrupted run's replay (results/navigation.md, round 17).
The count comes from RUN_DIR/checkpoint/trainer.json (`sittings`); a run without a checkpoint
there is left as it is. `./scripts/nav-experiments.sh` calls this when it archives a run.
"""
import json
import sys


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    run_dir, archive = sys.argv[1:]
    try:
        sittings = json.load(open(f"{run_dir}/checkpoint/trainer.json"))["sittings"]
    except FileNotFoundError:
        return
    except (KeyError, ValueError) as e:
        sys.exit(f"{run_dir}/checkpoint/trainer.json: no readable `sittings` ({e})")
    path = f"{archive}/run.json"
    try:
        run = json.load(open(path))
    except FileNotFoundError:
        sys.exit(f"{path}: not found (archive the run first)")
    run["sittings"] = sittings
    with open(path, "w") as f:
        f.write(json.dumps(run, separators=(",", ":")) + "\n")


if __name__ == "__main__":
    main()
