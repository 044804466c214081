#!/usr/bin/env python3
"""The learner inside a real run against the learner benchmark, interleaved on one machine.

    python3 scripts/bench-interleaved.py --bin DIR --config CONFIG --replay REPLAY.bin \
        --out results/learner-phases/interleaved-NAME.md [--algo A] [--seed S] [--rounds 6] ...

Issue 11 asks that the distributed learner deliver within 10 % of the benchmark's updates/s during
a real run. Measured minutes apart, the two differ by less than this machine's own drift (item 33
of results/navigation.md: the benchmark alone moved from 93.8 to 70.4 updates/s in three minutes),
so this script alternates them: it starts `acrnav run` (./scripts/main.sh's distributed run:
replay-server, learner, actor-workers over shared memory, one libtorch thread each) in its own
process group, lets it warm up, then per round

1. reads the learner's own updates/s over `--window-s` seconds of the run from its
   learner-metrics.jsonl (updates made / wall time of the windows, and the time inside updates),
2. stops the whole run (SIGSTOP to its process group: nothing of it runs, no clock of it moves
   forward that matters to the learner's windows, which are read only between resumes),
3. runs `acrnav-bench learner` for `--bench-seconds` on the run's latest learner checkpoint (its
   weights and Adam moments, so the same state) with batches from REPLAY,
4. resumes the run (SIGCONT) and waits `--settle-s` before the next window, so no window spans
   a stop.

Each round's ratio (run / benchmark) has both sides within about a minute of each other; the
rounds give a median, a range and a mean ± 95 % CI (Student t). The run is then stopped with
SIGINT (a clean stop, its final checkpoint written) and its directory left for inspection.

Layout: `Run` starts, stops, resumes and ends the process group and reads its learner's windows;
`bench()` runs one benchmark measurement; `main()` alternates them and writes the .md and .json.
"""
import argparse
import importlib.util
import json
import os
import signal
import statistics
import subprocess
import sys
import time

# The Student t quantiles, defined once in val-seven.py.
_spec = importlib.util.spec_from_file_location(
    "val_seven", os.path.join(os.path.dirname(os.path.abspath(__file__)), "val-seven.py"))
val_seven = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(val_seven)
T95 = val_seven.T95
# Issue 11's target: the run within 10 % of the benchmark.
TARGET = 0.90


class Run:
    """`acrnav run` in its own process group, and its learner's metrics windows."""

    def __init__(self, args):
        self.dir = args.run_dir
        self.metrics = os.path.join(self.dir, "learner-metrics.jsonl")
        cmd = [os.path.join(args.bin, "acrnav"), "run", "--config", args.config,
               "--minutes", str(args.minutes), "--eval-episodes", "0", "--threads", "1",
               "--out", self.dir]
        if args.algo:
            cmd += ["--algo", args.algo]
        if args.seed is not None:
            cmd += ["--seed", str(args.seed)]
        self.command = cmd
        self.log = open(args.run_dir + ".log", "w")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def alive(self):
        return self.proc.poll() is None

    def signal(self, sig):
        os.killpg(self.proc.pid, sig)

    def lines(self):
        """The learner's windows written so far."""
        try:
            with open(self.metrics) as f:
                return [json.loads(l) for l in f if l.strip()]
        except FileNotFoundError:
            return []

    def window(self, seconds):
        """The learner's rate over the next `seconds` of the run: updates/s over whole windows,
        ms inside an update, the share of time waiting for batches, the windows read."""
        start = len(self.lines())
        if start == 0:
            sys.exit(f"{self.metrics}: no learner window yet")
        time.sleep(seconds)
        lines = self.lines()
        windows = lines[start:]
        if not windows:
            sys.exit(f"{self.metrics}: no learner window in {seconds} s")
        updates = windows[-1]["updates"] - lines[start - 1]["updates"]
        wall = sum(w["window_s"] for w in windows)
        inside = sum(w["update_s"] for w in windows)
        waiting = sum(w["waiting_s"] for w in windows)
        return {
            "updates": updates, "wall_s": wall, "windows": len(windows),
            "updates_per_s": updates / wall,
            "ms_per_update": 1000 * inside / updates if updates else None,
            "waiting_share": waiting / wall,
            "replay_inserted": windows[-1]["replay_inserted"],
        }

    def end(self):
        """A clean stop (SIGINT to the group after a resume); killed after a minute."""
        try:
            if not self.alive():
                return self.proc.returncode
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGINT)
            try:
                return self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                return self.proc.wait()
        finally:
            self.log.close()


def bench(args, k):
    """One `acrnav-bench learner` measurement on the run's latest learner checkpoint."""
    out = os.path.join(args.scratch, f"round-{k}.md")
    cmd = [os.path.join(args.bin, "acrnav-bench"), "learner",
           "--config", os.path.join(args.run_dir, "config.toml"),
           "--checkpoint", os.path.join(args.run_dir, "learner"),
           "--replay", args.replay, "--precisions", args.precisions, "--rounds", "1",
           "--seconds", str(args.bench_seconds), "--threads", "1", "--out", out]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"acrnav-bench failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    report = json.load(open(out.removesuffix(".md") + ".json"))
    m = report["measurements"][0]
    return {
        "updates_per_s": m["updates_per_s"], "ms_per_update": 1000 / m["updates_per_s"],
        "subnormal_share": m.get("subnormal_share"), "matmul_gflops": report.get("matmul_gflops"),
        "command": cmd,
    }


def mean_ci(xs):
    m = statistics.mean(xs)
    if len(xs) < 2:
        return m, None
    return m, T95.get(len(xs) - 1, 1.96) * statistics.stdev(xs) / len(xs) ** 0.5


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bin", required=True, help="directory of acrnav, acrnav-bench and the services")
    p.add_argument("--config", required=True, help="training config of the run")
    p.add_argument("--algo", help="algorithm (overrides the config)")
    p.add_argument("--seed", type=int)
    p.add_argument("--replay", required=True, help="replay checkpoint the benchmark samples from")
    p.add_argument("--run-dir", default="runs/interleaved", help="the run's directory (must not exist)")
    p.add_argument("--precisions", default="f32", help="the benchmark's --precisions (the run's)")
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--warmup-s", type=float, default=240, help="run time before the first window")
    p.add_argument("--window-s", type=float, default=60)
    # A learner window open at the stop closes soon after the resume, its wall time spanning the
    # stop; the settle keeps it out of the next window (the learner's windows are 5 s).
    p.add_argument("--settle-s", type=float, default=8)
    p.add_argument("--bench-seconds", type=float, default=10)
    p.add_argument("--minutes", type=float, default=60, help="the run's own clock, a safety net")
    p.add_argument("--out", required=True, help="report .md (a .json beside it)")
    args = p.parse_args()
    if os.path.exists(args.run_dir):
        sys.exit(f"{args.run_dir} exists: this measures a fresh run; move it away first")
    if not os.path.isfile(args.replay):
        sys.exit(f"{args.replay}: no such replay checkpoint")
    if args.rounds < 2:
        sys.exit(f"--rounds must be at least 2 for an interval, not {args.rounds}")
    args.scratch = args.run_dir + "-bench"
    os.makedirs(args.scratch, exist_ok=True)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)

    run = Run(args)
    rounds = []
    try:
        deadline = time.time() + args.warmup_s
        while time.time() < deadline:
            if not run.alive():
                sys.exit(f"acrnav run exited ({run.proc.returncode}) during warm-up; see {run.log.name}")
            time.sleep(2)
        if not os.path.isfile(os.path.join(args.run_dir, "learner", "agent.safetensors")):
            sys.exit(f"{args.run_dir}/learner: no learner checkpoint after {args.warmup_s} s of warm-up")
        for k in range(1, args.rounds + 1):
            if not run.alive():
                sys.exit(f"acrnav run exited ({run.proc.returncode}) in round {k}; see {run.log.name}")
            inrun = run.window(args.window_s)
            load = os.getloadavg()
            run.signal(signal.SIGSTOP)
            time.sleep(1)
            b = bench(args, k)
            run.signal(signal.SIGCONT)
            ratio = inrun["updates_per_s"] / b["updates_per_s"]
            rounds.append({"round": k, "run": inrun, "bench": b, "ratio": ratio,
                           "loadavg_before_stop": load})
            print(f"round {k}: run {inrun['updates_per_s']:.1f} updates/s "
                  f"({inrun['ms_per_update']:.2f} ms inside an update), benchmark "
                  f"{b['updates_per_s']:.1f} ({b['ms_per_update']:.2f} ms): {ratio:.3f}x", flush=True)
            time.sleep(args.settle_s)
    finally:
        rc = run.end()
    write(args, run, rounds, rc)


def write(args, run, rounds, rc):
    ratios = [r["ratio"] for r in rounds]
    inside = [r["bench"]["ms_per_update"] / r["run"]["ms_per_update"] for r in rounds]
    m, ci = mean_ci(ratios)
    mi, cii = mean_ci(inside)
    verdict = ("met" if m - ci >= TARGET else "missed" if m + ci < TARGET else "unsettled (the CI spans it)")
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    command = "python3 " + " ".join(sys.argv)
    report = {"command": command, "run_command": run.command, "commit": commit, "cpu": cpu,
              "cores": os.cpu_count(), "run_exit": rc, "target": TARGET, "rounds": rounds,
              "ratio_mean": m, "ratio_ci": ci, "inside_ratio_mean": mi, "inside_ratio_ci": cii}
    json.dump(report, open(args.out.removesuffix(".md") + ".json", "w"), indent=2)
    with open(args.out, "w") as f:
        f.write("# The learner in a real run against the benchmark, interleaved\n\n")
        f.write(f"Command: `{command}` (commit {commit}; {cpu}, {os.cpu_count()} cores).\n\n")
        f.write(f"The run: `{' '.join(run.command)}` (OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}), "
                f"warmed up {args.warmup_s:.0f} s; per round its learner over {args.window_s:.0f} s "
                "(learner-metrics.jsonl: updates made over the windows' wall time; ms inside an update "
                f"from the windows' update time), then the whole run stopped (SIGSTOP) for one "
                f"`acrnav-bench learner` measurement of {args.bench_seconds:.0f} s on the run's latest "
                f"learner checkpoint with batches from `{args.replay}` (`--precisions {args.precisions}`), "
                f"then resumed (SIGCONT) and left {args.settle_s:.0f} s before the next window.\n\n")
        f.write("| round | run updates/s | run ms inside an update | run waiting for batches | benchmark updates/s | benchmark ms/update | run / benchmark | benchmark ms / run ms inside | state subnormal | matmul GFLOP/s |\n")
        f.write("|---|---|---|---|---|---|---|---|---|---|\n")
        for r in rounds:
            sub = r["bench"]["subnormal_share"]
            sub = f"{100 * sub[0]:.2f} %" if sub else "-"
            gf = r["bench"]["matmul_gflops"]
            gf = f"{gf:.1f}" if gf else "-"
            f.write(f"| {r['round']} | {r['run']['updates_per_s']:.1f} | {r['run']['ms_per_update']:.2f} "
                    f"| {100 * r['run']['waiting_share']:.2f} % | {r['bench']['updates_per_s']:.1f} "
                    f"| {r['bench']['ms_per_update']:.2f} | {r['ratio']:.3f} "
                    f"| {r['bench']['ms_per_update'] / r['run']['ms_per_update']:.3f} | {sub} | {gf} |\n")
        f.write(f"\n**Run / benchmark (updates/s): mean {m:.3f} ± {ci:.3f} (95 % CI over {len(rounds)} "
                f"rounds), median {statistics.median(ratios):.3f}, range {min(ratios):.3f}-{max(ratios):.3f}.** "
                f"Issue 11's target, within 10 % ({TARGET:.2f} or more): **{verdict}**. "
                f"The update alone (benchmark ms / the run's ms inside an update): {mi:.3f} ± {cii:.3f}; "
                "the rest of the gap is the learner's time outside its updates (waiting for batches, "
                "publishing, checkpoints).\n")
    print(f"wrote {args.out}: run / benchmark {m:.3f} ± {ci:.3f} ({verdict})")


if __name__ == "__main__":
    main()
