"""Space colonization: seconds, nodes and iterations for 1k..1M attraction points (warm),
the O(nodes x points) reference beside it, node count vs log(points), compile and cache load.

    .venv/bin/python benchmarks/bench_space_colonization.py [--quick]

The crown is Suzanne scaled to 2 m (voxelized at 128) when voxelize and the shared mesh
are available, else a Suzanne-sized ellipsoid (2.7 x 2 x 2 m).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from tree_growth.core import ellipsoid  # noqa: E402
from tree_growth.core.generators import space_colonization as sc  # noqa: E402
from tree_growth.core.generators.params import make  # noqa: E402

REFERENCE_BUDGET_S = 30.0


def crown():
    try:
        import importlib
        from support import load_obj, shared_mesh
        voxelize = importlib.import_module("tree_growth.core.voxelize").voxelize
        path = shared_mesh("suzanne.obj")
        if path is not None:
            v, f = load_obj(path)
            v = (v - v.min(0)) * (2.0 / np.ptp(v, axis=0).max())
            v[:, 2] += 1.0
            return "Suzanne (2 m, voxelized at 128)", voxelize(v, f, 128)
    except (ImportError, NotImplementedError):
        pass
    return "Suzanne-sized ellipsoid (2.7 x 2 x 2 m, 128)", ellipsoid(center=(0, 0, 2), size=(2.7, 2, 2), resolution=128)


def timed(volume, params, use_reference=False, runs=1, seed=0):
    times, result = [], None
    for _ in range(runs):
        t = time.perf_counter()
        result = sc.grow_with_stats(volume, params, np.random.default_rng(seed), use_reference=use_reference)
        times.append(time.perf_counter() - t)
    return statistics.median(times), result[0], result[1]


def first_use_times():
    """(compile s, cached load s): first grow in a fresh process with an empty, then a full cache."""
    code = ("import time, numpy as np\n"
            "t = time.perf_counter()\n"
            "from tree_growth.core import ellipsoid\n"
            "from tree_growth.core.generators import space_colonization as sc\n"
            "from tree_growth.core.generators.params import make\n"
            "v = ellipsoid(center=(0, 0, 3), size=(2, 2, 2), resolution=48)\n"
            "p = make(sc.Params, attraction_points=500)\n"
            "t0 = time.perf_counter(); sc.grow(v, p, np.random.default_rng(0)); t1 = time.perf_counter()\n"
            "sc.grow(v, p, np.random.default_rng(0)); t2 = time.perf_counter()\n"
            "print((t1 - t0) - (t2 - t1), t0 - t)\n")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TREE_GROWTH_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        env.pop("NUMBA_CACHE_DIR", None)
        runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
                for _ in range(2)]
    (compile_s, import_cold), (load_s, import_warm) = [map(float, r.stdout.split()) for r in runs]
    return compile_s, load_s, import_cold, import_warm


def main(quick=False):
    name, volume = crown()
    counts = [1_000, 10_000, 100_000] + ([] if quick else [1_000_000])
    runs = {1_000: 7, 10_000: 7, 100_000: 5, 1_000_000: 3}
    timed(volume, make(sc.Params, attraction_points=1000), runs=1)  # warm: compile / load the cache
    timed(volume, make(sc.Params, attraction_points=1000), use_reference=True, runs=1)

    print(f"Crown: {name}; defaults otherwise ({sc.Params()})\n")
    print("| attraction points | grid s (median) | nodes | iterations | reference s | speed-up |")
    print("|---:|---:|---:|---:|---:|---:|")
    ref_rate = None  # reference seconds per (points x nodes x iterations)
    for n in counts:
        params = make(sc.Params, attraction_points=n)
        seconds, skeleton, iterations = timed(volume, params, runs=runs[n])
        work = n * len(skeleton) * iterations
        if ref_rate is None or ref_rate * work <= REFERENCE_BUDGET_S:
            ref_s, ref_skeleton, _ = timed(volume, params, use_reference=True, runs=1 if n > 1000 else 3)
            assert ref_skeleton.equals(skeleton), "grid and reference trees differ"
            ref_rate = ref_s / work
            ref_cell, speedup = f"{ref_s:.3f}", f"{ref_s / seconds:.0f}x"
        else:
            ref_cell, speedup = f"skipped (~{ref_rate * work:.0f} s predicted)", "-"
        print(f"| {n:,} | {seconds:.4f} | {len(skeleton):,} | {iterations} | {ref_cell} | {speedup} |")

    print("\nNode count vs attraction points (thesis table 1 saw a logarithmic relation):\n")
    print("| attraction points | nodes | tips |")
    print("|---:|---:|---:|")
    sweep = [200, 500, 1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000] + ([] if quick else [300_000, 1_000_000])
    nodes = []
    for n in sweep:
        skeleton = sc.grow(volume, make(sc.Params, attraction_points=n), np.random.default_rng(0))
        nodes.append(len(skeleton))
        print(f"| {n:,} | {len(skeleton):,} | {len(skeleton.tips()):,} |")
    x, y = np.log(np.array(sweep, float)), np.array(nodes, float)
    slope, intercept = np.polyfit(x, y, 1)
    r2 = 1 - ((y - (slope * x + intercept)) ** 2).sum() / ((y - y.mean()) ** 2).sum()
    lin_slope, lin_icpt = np.polyfit(np.array(sweep, float), y, 1)
    lin_r2 = 1 - ((y - (lin_slope * np.array(sweep) + lin_icpt)) ** 2).sum() / ((y - y.mean()) ** 2).sum()
    print(f"\nFit nodes = {intercept:.0f} + {slope:.0f} ln(points): R^2 = {r2:.3f} "
          f"(a straight line in points gives R^2 = {lin_r2:.3f})")

    compile_s, load_s, import_cold, import_warm = first_use_times()
    print(f"\nFirst use in a fresh process, empty numba cache: compile {compile_s:.2f} s "
          f"(import {import_cold:.2f} s); cached load {load_s:.2f} s (import {import_warm:.2f} s)")
    print("Targets: 10k <= 0.05 s, 100k <= 0.5 s (stretch 0.25), 1M <= 5 s; compile <= 3 s, cached load <= 1 s")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
