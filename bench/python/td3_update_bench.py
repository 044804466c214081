#!/usr/bin/env python3
"""PyTorch TD3 / ACR-TD3 learner-update throughput benchmark (CPU).

Measures learner updates per second for the update step of CleanRL's
td3_continuous_action.py, so it can be compared with the Rust/libtorch (tch) learner in
this repo. Both sides run on the same libtorch 2.13.0 CPU kernels (.deps/torch-2.13.0).

One "update" = one pass of CleanRL's inner training step:
  * sample a batch uniformly from a preallocated replay (torch.randint + indexing),
  * TD3 critic loss (clipped target-policy noise, min of the two target critics,
    (1 - terminated) mask), backward, one Adam step over both critics' parameters;
  * every --policy-delay-th update: actor loss -Q1(s, pi(s)).mean() (plus, with --acr, the
    ACR-TD3 regularizer), backward, Adam step, then CleanRL-style soft updates of the
    target actor and both target critics.
Sampling time is inside the measured loop. A second, optional phase measures critic-only
updates (sampling + critic step, no actor/target updates).

Departures from CleanRL, all no-ops for this setting: the action space is [-1, 1], so the
actor's action_scale (1) and action_bias (0) buffers are left out; the replay holds random
transitions instead of environment data.

Setup (once; installs torch's missing Python deps and the CUDA runtime libraries that the
PyPI torch wheel's torch._C links against into .deps/, never into site-packages):
    bash scripts/setup.sh && bash bench/python/setup.sh
Run from the repo root:
    PYTHONPATH=.deps/torch-2.13.0:.deps/pydeps:.deps/torch-cuda-libs \\
        python3 bench/python/td3_update_bench.py --seconds 20 --json results/python-td3-bench.json
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings

# torch warns once at import when numpy is absent; numpy is not needed here.
warnings.filterwarnings("ignore", message=".*Failed to initialize NumPy.*")

try:
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
    import torch.optim as optim
except ImportError as exc:  # pragma: no cover - environment problem, not a code path
    sys.stderr.write(
        f"importing torch failed: {exc}\n"
        "run `bash scripts/setup.sh && bash bench/python/setup.sh` from the repo root and put\n"
        "PYTHONPATH=.deps/torch-2.13.0:.deps/pydeps:.deps/torch-cuda-libs in the environment\n"
    )
    sys.exit(2)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    g = p.add_argument_group("benchmark")
    g.add_argument("--seconds", type=float, default=20.0, help="measured duration of the full-update phase")
    g.add_argument("--critic-seconds", type=float, default=None,
                   help="measured duration of the critic-only phase (default: seconds/4; 0 disables)")
    g.add_argument("--warmup", type=int, default=50, help="untimed updates before each phase")
    g.add_argument("--window", type=float, default=1.0, help="seconds per window for the spread of rates")
    g.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's default)")
    g.add_argument("--interop-threads", type=int, default=None, help="torch.set_num_interop_threads")
    g.add_argument("--seed", type=int, default=1)
    g.add_argument("--json", type=str, default=None, help="write results to this JSON file")
    g.add_argument("--adam-impl", choices=["default", "foreach", "for-loop", "fused"], default="default",
                   help="torch.optim.Adam implementation (default = what CleanRL gets on CPU)")
    g.add_argument("--mode", choices=["eager", "bf16", "compile"], default="eager",
                   help="eager fp32; bf16 = forward passes under torch.autocast('cpu', bfloat16) with fp32 "
                        "weights and Adam state; compile = torch.compile of the actor and critics")

    g = p.add_argument_group("model / TD3")
    g.add_argument("--obs-dim", type=int, default=44)
    g.add_argument("--act-dim", type=int, default=2)
    g.add_argument("--hidden", type=int, default=256)
    g.add_argument("--buffer-size", type=int, default=100_000)
    g.add_argument("--batch-size", type=int, default=256)
    g.add_argument("--actor-lr", type=float, default=5e-4)
    g.add_argument("--critic-lr", type=float, default=5e-4)
    g.add_argument("--gamma", type=float, default=0.97)
    g.add_argument("--reward-scale", type=float, default=1.0, help="rewards are multiplied by this in the target")
    g.add_argument("--tau", type=float, default=0.001)
    g.add_argument("--policy-noise", type=float, default=0.2)
    g.add_argument("--noise-clip", type=float, default=0.5)
    g.add_argument("--policy-delay", type=int, default=2)
    g.add_argument("--terminated-prob", type=float, default=0.01, help="fraction of terminal transitions in the replay")

    g = p.add_argument_group("ACR-TD3 regularizer")
    g.add_argument("--acr", action="store_true", help="add the ACR-TD3 actor regularizer")
    g.add_argument("--acr-smooth-coef", type=float, default=0.1)
    g.add_argument("--acr-obstacle-coef", type=float, default=0.1)
    g.add_argument("--acr-boundary-coef", type=float, default=0.1)
    g.add_argument("--acr-w-smooth-weight", type=float, default=2.0, help="weight of the w term in the smoothing term")
    g.add_argument("--acr-form", choices=["literal", "predictive"], default="literal",
                   help="eq. 5's d_t: read from the state (no action gradient), or predicted one step ahead "
                        "under the proposed action (acrnav's default, learner/src/acr.rs)")
    g.add_argument("--dt", type=float, default=0.1, help="control step in s (predictive eq. 5)")
    g.add_argument("--v-max", type=float, default=0.5, help="v = (a0 + 1) / 2 * v_max, in [0, v_max]")
    g.add_argument("--w-max", type=float, default=2.0, help="w = a1 * w_max, in [-w_max, w_max]")
    g.add_argument("--prev-v-index", type=int, default=42, help="obs column of previous v / v_max")
    g.add_argument("--prev-w-index", type=int, default=43, help="obs column of previous w / w_max")
    g.add_argument("--lidar-beams", type=int, default=40, help="obs[:, :lidar_beams] are normalized lidar ranges")
    g.add_argument("--lidar-range", type=float, default=3.5, help="d = min(lidar) * lidar_range")
    g.add_argument("--safe-dist", type=float, default=0.35, help="D in psi(d)")
    g.add_argument("--obstacle-gain", type=float, default=10.0, help="psi(d) = gain * (D - d) for d < D")
    g.add_argument("--obstacle-decay", type=float, default=2.0, help="psi(d) = exp(-decay * d) for d >= D")
    g.add_argument("--v-boundary", type=float, default=0.3,
                   help="eq. 6: v * |w| where v > v_boundary, else 0 (learner/src/acr.rs)")
    args = p.parse_args(argv)
    if args.critic_seconds is None:
        args.critic_seconds = args.seconds / 4.0
    return args


# --- networks (CleanRL td3_continuous_action.py) ----------------------------------------

class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc3 = nn.Linear(hidden, 1)

    def forward(self, x, a):
        x = torch.cat([x, a], 1)
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        return self.fc3(x)


class Actor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc_mu = nn.Linear(hidden, act_dim)

    def forward(self, x):
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        return torch.tanh(self.fc_mu(x))  # action_scale = 1, action_bias = 0 for a [-1, 1] space


# --- replay ------------------------------------------------------------------------------

class Replay:
    """Preallocated replay of random transitions, sampled like a typical torch buffer."""

    def __init__(self, args):
        n, od, ad = args.buffer_size, args.obs_dim, args.act_dim

        def make_obs():
            o = torch.rand(n, od)  # lidar ranges / rest in [0, 1]
            if args.prev_w_index < od:
                o[:, args.prev_w_index] = o[:, args.prev_w_index] * 2.0 - 1.0  # previous w / w_max in [-1, 1]
            return o

        self.obs = make_obs()
        self.next_obs = make_obs()
        self.actions = torch.rand(n, ad) * 2.0 - 1.0
        self.rewards = torch.randn(n)
        self.terminated = (torch.rand(n) < args.terminated_prob).float()
        self.n = n

    def sample(self, batch_size: int):
        idx = torch.randint(0, self.n, (batch_size,))
        return (self.obs[idx], self.actions[idx], self.next_obs[idx],
                self.rewards[idx], self.terminated[idx])


# --- learner -----------------------------------------------------------------------------

class TD3Learner:
    def __init__(self, args):
        self.args = args
        od, ad, h = args.obs_dim, args.act_dim, args.hidden
        self.actor = Actor(od, ad, h)
        self.qf1 = QNetwork(od, ad, h)
        self.qf2 = QNetwork(od, ad, h)
        self.target_actor = Actor(od, ad, h)
        self.qf1_target = QNetwork(od, ad, h)
        self.qf2_target = QNetwork(od, ad, h)
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.qf1_target.load_state_dict(self.qf1.state_dict())
        self.qf2_target.load_state_dict(self.qf2.state_dict())
        kw = {
            "default": {},
            "foreach": {"foreach": True},
            "for-loop": {"foreach": False},
            "fused": {"fused": True},
        }[args.adam_impl]
        self.q_optimizer = optim.Adam(list(self.qf1.parameters()) + list(self.qf2.parameters()),
                                      lr=args.critic_lr, **kw)
        self.actor_optimizer = optim.Adam(list(self.actor.parameters()), lr=args.actor_lr, **kw)
        if args.mode == "compile":
            self.actor, self.target_actor = torch.compile(self.actor), torch.compile(self.target_actor)
            self.qf1, self.qf2 = torch.compile(self.qf1), torch.compile(self.qf2)
            self.qf1_target, self.qf2_target = torch.compile(self.qf1_target), torch.compile(self.qf2_target)
        self.global_step = 0
        self.last_qf_loss = float("nan")
        self.last_actor_loss = float("nan")

    def nets(self):
        """Context of every forward pass: bf16 autocast in --mode bf16 (weights, gradients, Adam
        state and the loss arithmetic stay fp32), nothing otherwise."""
        if self.args.mode == "bf16":
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def critic_step(self, obs, actions, next_obs, rewards, terminated):
        a = self.args
        with torch.no_grad():
            clipped_noise = (torch.randn_like(actions) * a.policy_noise).clamp(-a.noise_clip, a.noise_clip)
            with self.nets():
                next_state_actions = (self.target_actor(next_obs).float() + clipped_noise).clamp(-1.0, 1.0)
                qf1_next_target = self.qf1_target(next_obs, next_state_actions).float()
                qf2_next_target = self.qf2_target(next_obs, next_state_actions).float()
            min_qf_next_target = torch.min(qf1_next_target, qf2_next_target)
            next_q_value = (rewards.flatten() * a.reward_scale
                            + (1 - terminated.flatten()) * a.gamma * min_qf_next_target.view(-1))

        with self.nets():
            qf1_a_values = self.qf1(obs, actions).float().view(-1)
            qf2_a_values = self.qf2(obs, actions).float().view(-1)
        qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
        qf2_loss = F.mse_loss(qf2_a_values, next_q_value)
        qf_loss = qf1_loss + qf2_loss

        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        return qf_loss

    def acr_regularizer(self, obs, act):
        """Equations 3-6 in the form of learner/src/acr.rs (`acr_terms`)."""
        a = self.args
        v = (act[:, 0] + 1.0) * (0.5 * a.v_max)
        w = act[:, 1] * a.w_max
        v_prev = obs[:, a.prev_v_index] * a.v_max
        w_prev = obs[:, a.prev_w_index] * a.w_max
        smooth = ((v - v_prev) ** 2).mean() + a.acr_w_smooth_weight * ((w - w_prev) ** 2).mean()
        mins = obs[:, : a.lidar_beams].min(dim=1)
        d = mins.values * a.lidar_range
        if a.acr_form == "predictive":
            # The nearest LiDAR point stays put while the robot moves v dt along the arc's
            # mid-heading w dt / 2; eq. 5 is evaluated at the predicted clearance.
            bearing = mins.indices.float() * (2.0 * math.pi / a.lidar_beams)
            step = v * a.dt
            mid = w * (0.5 * a.dt)
            dx = d * torch.cos(bearing) - step * torch.cos(mid)
            dy = d * torch.sin(bearing) - step * torch.sin(mid)
            d = torch.sqrt(dx * dx + dy * dy + 1e-12)
        psi = torch.where(d < a.safe_dist, a.obstacle_gain * (a.safe_dist - d), torch.exp(-a.obstacle_decay * d))
        obstacle = psi.mean()
        boundary = torch.where(v > a.v_boundary, v * w.abs(), torch.zeros_like(v)).mean()
        return (a.acr_smooth_coef * smooth + a.acr_obstacle_coef * obstacle
                + a.acr_boundary_coef * boundary)

    def actor_step(self, obs):
        with self.nets():
            act = self.actor(obs).float()
            actor_loss = -self.qf1(obs, act).float().mean()
        if self.args.acr:
            actor_loss = actor_loss + self.acr_regularizer(obs, act)
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()
        return actor_loss

    def soft_update(self):
        tau = self.args.tau
        for net, target in ((self.actor, self.target_actor), (self.qf1, self.qf1_target),
                            (self.qf2, self.qf2_target)):
            for param, target_param in zip(net.parameters(), target.parameters()):
                target_param.data.copy_(tau * param.data + (1 - tau) * target_param.data)

    def update(self, replay: Replay, critic_only: bool = False):
        """One learner update; returns True when the actor + targets were updated."""
        self.global_step += 1
        obs, actions, next_obs, rewards, terminated = replay.sample(self.args.batch_size)
        self.last_qf_loss = self.critic_step(obs, actions, next_obs, rewards, terminated).detach()
        if not critic_only and self.global_step % self.args.policy_delay == 0:
            self.last_actor_loss = self.actor_step(obs).detach()
            self.soft_update()
            return True
        return False


# --- measurement -------------------------------------------------------------------------

def run_phase(learner, replay, seconds, warmup, window, critic_only):
    for _ in range(warmup):
        learner.update(replay, critic_only)
    updates = actor_updates = 0
    windows = []
    clock = time.perf_counter
    t0 = w0 = clock()
    w_updates = 0
    deadline = t0 + seconds
    while True:
        if learner.update(replay, critic_only):
            actor_updates += 1
        updates += 1
        w_updates += 1
        now = clock()
        if now - w0 >= window:
            windows.append(w_updates / (now - w0))
            w0, w_updates = now, 0
        if now >= deadline:
            break
    elapsed = clock() - t0
    rate = updates / elapsed
    out = {
        "updates": updates,
        "actor_updates": actor_updates,
        "elapsed_s": elapsed,
        "updates_per_s": rate,
        "ms_per_update": 1000.0 / rate,
    }
    if windows:
        out["window_s"] = window
        out["window_updates_per_s"] = {
            "n": len(windows),
            "min": min(windows),
            "median": statistics.median(windows),
            "max": max(windows),
        }
    return out


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.interop_threads is not None:
        torch.set_num_interop_threads(args.interop_threads)
    torch.manual_seed(args.seed)

    env = {
        "torch_version": torch.__version__,
        "torch_path": os.path.dirname(torch.__file__),
        "torch_cuda_build": torch.version.cuda,
        "python": platform.python_version(),
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "loadavg_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "mkl": torch.backends.mkl.is_available(),
        "hostname": platform.node(),
    }
    variant = "ACR-TD3" if args.acr else "TD3"
    env["mode"] = args.mode
    print(f"torch {env['torch_version']} ({env['torch_path']})")
    print(f"threads: {env['threads']} intra-op, {env['interop_threads']} inter-op; cpu_count {env['cpu_count']}")
    print(f"cpu: {env['cpu_model']}")
    if env["loadavg_at_start"] is not None:
        print("loadavg: " + " ".join(f"{x:.2f}" for x in env["loadavg_at_start"]))
    print(f"variant: {variant}  obs {args.obs_dim} act {args.act_dim} hidden {args.hidden} "
          f"batch {args.batch_size} buffer {args.buffer_size} policy_delay {args.policy_delay} "
          f"adam {args.adam_impl} mode {args.mode}")

    replay = Replay(args)
    learner = TD3Learner(args)

    full = run_phase(learner, replay, args.seconds, args.warmup, args.window, critic_only=False)
    print(f"full {variant} updates: {full['updates']} in {full['elapsed_s']:.2f}s -> "
          f"{full['updates_per_s']:.1f} updates/s ({full['ms_per_update']:.3f} ms/update, "
          f"{full['actor_updates']} actor updates)")
    if "window_updates_per_s" in full:
        w = full["window_updates_per_s"]
        print(f"  per-{args.window:g}s windows: min {w['min']:.1f} median {w['median']:.1f} max {w['max']:.1f}")

    critic = None
    if args.critic_seconds > 0:
        critic = run_phase(learner, replay, args.critic_seconds, args.warmup, args.window, critic_only=True)
        print(f"critic-only updates: {critic['updates']} in {critic['elapsed_s']:.2f}s -> "
              f"{critic['updates_per_s']:.1f} updates/s ({critic['ms_per_update']:.3f} ms/update)")
        # Each full update = one critic step, plus an actor step + soft updates every policy_delay-th.
        actor_ms = (full["ms_per_update"] - critic["ms_per_update"]) * args.policy_delay
        critic["derived_ms_per_actor_and_target_update"] = actor_ms
        print(f"  derived: {actor_ms:.3f} ms per actor step + soft updates")

    qf_loss = float(learner.last_qf_loss)
    actor_loss = float(learner.last_actor_loss)
    if not (math.isfinite(qf_loss) and math.isfinite(actor_loss)):
        print(f"warning: non-finite losses (qf {qf_loss}, actor {actor_loss})", file=sys.stderr)

    result = {
        "benchmark": "td3_update_bench",
        "implementation": "python-pytorch",
        "variant": variant,
        "timestamp": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": [sys.executable] + sys.argv,
        "settings": vars(args),
        "environment": env,
        "updates_per_s": full["updates_per_s"],
        "critic_only_updates_per_s": critic["updates_per_s"] if critic else None,
        "full": full,
        "critic_only": critic,
        "final_losses": {"qf_loss": qf_loss, "actor_loss": actor_loss},
    }
    if args.json:
        d = os.path.dirname(args.json)
        if d:
            os.makedirs(d, exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
            f.write("\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
