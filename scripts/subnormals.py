#!/usr/bin/env python3
"""Subnormal floats in a learner checkpoint, and what they cost Adam's element-wise step here.

    PYTHONPATH=.deps/torch-2.13.0:.deps/pydeps:.deps/torch-cuda-libs \\
        python3 scripts/subnormals.py RUN_DIR/learner/agent.safetensors [--time]

Counts, per tensor of the checkpoint (networks and Adam's `m` and `v`), the non-zero values
below the smallest normal f32 (1.18e-38), which x86 CPUs compute on far slower than normal ones
unless flush-to-zero / denormals-are-zero are set. With `--time`: Adam's element-wise step (m, v
and the parameter update, zero gradients as at a unit that no longer fires) on the critic's own
`m` and `v` from the checkpoint against the same tensors with their subnormals zeroed, with
PyTorch's flush-denormal off and on, alternating, 3 rounds, one thread. Reads safetensors by hand
(the header is JSON), so only torch is needed: the wheel `./scripts/setup.sh` installs.
"""
import json
import struct
import sys
import time

import torch

KINDS = {"F32": torch.float32, "BF16": torch.bfloat16, "F64": torch.float64}
TINY = torch.finfo(torch.float32).tiny


def load(path):
    b = open(path, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    header, base = json.loads(b[8:8 + n]), 8 + n
    out = {}
    for k, v in header.items():
        if k == "__metadata__" or v["dtype"] not in KINDS:
            continue
        s, e = v["data_offsets"]
        out[k] = torch.frombuffer(bytearray(b[base + s:base + e]), dtype=KINDS[v["dtype"]]).float()
    return out


def subnormal(t):
    return (t != 0) & (t.abs() < TINY)


def adam_us(m, v, steps=200):
    m, v = m.clone(), v.clone()
    g, p = torch.zeros_like(m), torch.zeros_like(m)
    t = time.perf_counter()
    for _ in range(steps):
        m.mul_(0.9).add_(g, alpha=0.1)
        v.mul_(0.999).addcmul_(g, g, value=0.001)
        p.addcdiv_(m, v.sqrt().add_(1e-8), value=-1e-4)
    return (time.perf_counter() - t) / steps * 1e6


def main():
    path = sys.argv[1]
    state = load(path)
    total = sum(t.numel() for t in state.values())
    count = {k: int(subnormal(t).sum()) for k, t in state.items()}
    print(f"`{path}`: **{sum(count.values())} of {total} values subnormal "
          f"({100 * sum(count.values()) / total:.2f} %)**\n")
    print("| tensor | subnormal | of |\n|---|---|---|")
    for k in sorted(count, key=count.get, reverse=True):
        if count[k]:
            print(f"| `{k}` | {count[k]} | {state[k].numel()} |")
    if "--time" not in sys.argv:
        return
    torch.set_num_threads(1)
    m, v = state["opt.critic.m.critics"], state["opt.critic.v.critics"]
    zeroed = [t.masked_fill(subnormal(t), 0.0) for t in (m, v)]
    print(f"\nAdam's element-wise step on the critic's m and v ({m.numel()} values each), "
          "microseconds per step:\n")
    print("| round | flush-denormal | state as trained | subnormals zeroed |\n|---|---|---|---|")
    for r in range(3):
        for ftz in (False, True):
            torch.set_flush_denormal(ftz)
            print(f"| {r + 1} | {'on' if ftz else 'off'} | {adam_us(m, v):.1f} "
                  f"| {adam_us(*zeroed):.1f} |")
    torch.set_flush_denormal(False)


if __name__ == "__main__":
    main()
