#!/usr/bin/env python3
"""Fails if a crate's top-level modules depend on each other in a cycle.

For every workspace crate with a `src/`, a top-level module is a file `src/<m>.rs` (with its
children under `src/<m>/`). Module `a` depends on `b` where `a`'s code, outside comments and
outside its trailing `#[cfg(test)]` module, names `crate::b` (in a path or a `use crate::{..}`
group). A strongly connected component of two or more modules is a cycle: it is printed with one
file per edge, and the exit status is 1. A child module using its parent (`super::`) is the
hierarchy, not a cycle. Run from the repository root; `scripts/test.sh` runs it.
"""

import glob
import os
import re
import sys


def edges(crate):
    """Top-level module -> {module it names: the first file that names it}."""
    mods = {}
    for path in glob.glob(f"{crate}/src/**/*.rs", recursive=True):
        top = os.path.relpath(path, f"{crate}/src")[:-3].split(os.sep)[0]
        if top not in ("lib", "main"):
            mods.setdefault(top, []).append(path)
    graph = {m: {} for m in mods}
    for m, paths in mods.items():
        for path in sorted(paths):
            text = open(path, encoding="utf-8").read()
            cut = text.find("#[cfg(test)]")
            if cut >= 0:
                text = text[:cut]
            text = "\n".join(l for l in text.split("\n") if not l.strip().startswith("//"))
            named = re.findall(r"crate::(\w+)", text)
            for group in re.findall(r"use crate::\{([^;]*)\};", text, re.S):
                named += re.findall(r"(?:^|[,{\s])(\w+)(?=::|\s*[,}]|$)", group)
            for other in named:
                if other in graph and other != m:
                    graph[m].setdefault(other, path)
    return graph


def cycles(graph):
    """Strongly connected components of two or more modules (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def main():
    crates = sorted(
        d for d in os.listdir(".") if os.path.isfile(f"{d}/Cargo.toml") and os.path.isdir(f"{d}/src")
    )
    bad = 0
    for crate in crates:
        graph = edges(crate)
        for comp in cycles(graph):
            bad += 1
            print(f"module cycle in {crate}: {' <-> '.join(comp)}")
            for a in comp:
                for b, path in sorted(graph[a].items()):
                    if b in comp:
                        print(f"  {a} -> {b} ({path})")
    if bad:
        sys.exit(1)
    print(f"no module cycles in {len(crates)} crates")


if __name__ == "__main__":
    main()
