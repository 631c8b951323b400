"""ForceSolver step time and pose push time per frame.

    .venv/bin/python benchmarks/bench_forces.py [--quick]

Random trees (each node's parent uniform among the earlier nodes, da Vinci radii), five
tips pulled so every branch on their paths moves. Warm (kernels compiled first), median of
several runs. Targets (issue 6, 2 cores): step <= 0.5 ms at 10k and <= 5 ms at 100k
branches; set_pose <= 5 ms at 10k and <= 30 ms at 100k.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tree_growth.core import ForceSolver, Skeleton, davinci_radii  # noqa: E402
from tree_growth.core.skeleton import _depth_from_parents  # noqa: E402

STEP_TARGETS = {10_000: 0.5, 100_000: 5.0}
PUSH_TARGETS = {10_000: 5.0, 100_000: 30.0}


#: the leaves a 3 m crown gets automatically, fixed: these random trees were grown in no crown,
#: and the figures stay comparable with the earlier runs
FIXED_LEAVES = {"leaf_size": 0.12, "leaf_density": 40.0}

def random_tree(branches, seed=0):
    rng = np.random.default_rng(seed)
    n = branches + 1
    parents = np.empty(n, np.int32)
    parents[0] = -1
    parents[1:] = (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)
    depth = _depth_from_parents(parents)
    steps = rng.normal(size=(n, 3)) * 0.3 + [0.0, 0.0, 1.0]
    positions = np.zeros((n, 3))
    for level in range(1, int(depth.max()) + 1):  # one numpy pass per depth level
        idx = np.flatnonzero(depth == level)
        positions[idx] = positions[parents[idx]] + steps[idx]
    skel = Skeleton(positions, parents, depth=depth)
    skel.radii = davinci_radii(skel)
    return skel


@numba.njit(cache=True)
def _depth_first_order(start, index):
    n = start.shape[0] - 1
    order = np.empty(n, np.int32)
    stack = np.empty(n, np.int32)
    top, count = 1, 0
    stack[0] = 0
    while top:
        top -= 1
        node = stack[top]
        order[count] = node
        count += 1
        for k in range(start[node + 1] - 1, start[node] - 1, -1):
            stack[top] = index[k]
            top += 1
    return order


def depth_first(skel):
    """The same tree relabelled depth first: a child usually sits right after its parent."""
    order = _depth_first_order(*skel.children())
    new_label = np.empty_like(order)
    new_label[order] = np.arange(len(order), dtype=np.int32)
    old_parents = skel.parents[order]
    parents = np.where(old_parents >= 0, new_label[np.maximum(old_parents, 0)], -1)
    return Skeleton(skel.positions[order], parents, skel.radii[order], skel.depth[order])


def median_ms(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def pulled_solver(skel, mode):
    solver = ForceSolver(skel, mode=mode)
    for k, tip in enumerate(skel.tips()[:: max(len(skel.tips()) // 5, 1)][:5]):
        solver.apply_force(tip, [1.0 + k, -0.5 * k, 0.2])
    for _ in range(3):  # warm and moving
        solver.step(1 / 60)
    return solver


def bench_steps(sizes, runs):
    rows = []
    for n in sizes:
        random_order = random_tree(n)
        row = [n]
        for skel in (random_order, depth_first(random_order)):
            for mode in ("modelling", "physical"):
                solver = pulled_solver(skel, mode)
                row.append(median_ms(lambda: solver.step(1 / 60), runs))
        rows.append(row)
    return rows


def bench_push(sizes, runs):
    try:
        import bpy
        from tree_growth.blender import tree_object
    except ImportError as error:
        print(f"(set_pose not measured: {error})")
        return []
    rows = []
    for n in sizes:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        skel = random_tree(n)
        obj = tree_object.build_tree_object(skel, name="bench", look=FIXED_LEAVES)
        solver = pulled_solver(skel, "physical")
        positions = solver.positions
        push = median_ms(lambda: tree_object.set_pose(obj, positions), runs)
        depsgraph = bpy.context.evaluated_depsgraph_get()

        def push_and_evaluate():
            tree_object.set_pose(obj, positions)
            depsgraph.update()
        full = median_ms(push_and_evaluate, max(runs // 2, 3))
        rows.append([n, push, full])
    return rows


def verdict(value, target):
    return "" if target is None else ("ok" if value <= target else "MISS")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the 1M tree")
    args = parser.parse_args()
    sizes = [1_000, 10_000, 100_000] + ([] if args.quick else [1_000_000])
    steps = bench_steps(sizes, runs=15)
    pushes = bench_push([10_000, 100_000], runs=9)

    print("Solver step, ms (random node order = parents anywhere before; depth-first = child after parent)")
    print()
    print("| branches | modelling, random order | physical, random order | modelling, depth-first | "
          "physical, depth-first | target | worst |")
    print("|---:|---:|---:|---:|---:|---:|:--|")
    for n, *times in steps:
        target = STEP_TARGETS.get(n)
        cells = " | ".join(f"{t:.3f}" for t in times)
        print(f"| {n:,} | {cells} | {'-' if target is None else target} | {verdict(max(times), target)} |")
    if pushes:
        print()
        print("| branches | set_pose (ms) | set_pose + depsgraph update, tube mesh rebuilt (ms) | target set_pose (ms) | |")
        print("|---:|---:|---:|---:|:--|")
        for n, push, full in pushes:
            target = PUSH_TARGETS.get(n)
            print(f"| {n:,} | {push:.2f} | {full:.1f} | {target} | {verdict(push, target)} |")


if __name__ == "__main__":
    main()
