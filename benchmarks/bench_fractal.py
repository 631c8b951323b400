"""Fractal generator speed: warm seconds (median) for 1k, 10k and 100k branches.

Target (issue 7): 100k branches in <= 0.2 s on the 2-core dev machine, the fastest of
the three generators as in the thesis. Run: .venv/bin/python benchmarks/bench_fractal.py
"""
import pathlib
import statistics
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from tree_growth.core import ellipsoid, grow
from tree_growth.core.generators.common import ground_and_root

SIZES = (1_000, 10_000, 100_000)
REPEATS = 7
TARGET_100K = 0.2
# Short branches so a 128^3 ellipsoid holds 100k of them; the cap ends every run.
GROWTH = dict(branch_length=0.04, min_length=0.01, length_decay=0.9)


def seconds(volume, branches, **params):
    times, count = [], 0
    for seed in range(REPEATS + 1):
        start = time.perf_counter()
        tree = grow(volume, "fractal", seed=seed, max_branches=branches, iterations=10 * branches,
                    **GROWTH, **params)
        elapsed = time.perf_counter() - start
        if seed:  # the first run compiles or loads the kernels
            times.append(elapsed)
        count = tree.branch_count
    return statistics.median(times), count


def timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main():
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=128)
    columns = [("stack", dict(order="stack")), ("queue", dict(order="queue")),
               ("random", dict(order="random")), ("queue, free", dict(order="queue", constrained=False))]
    print(f"Fractal generator, warm median of {REPEATS} runs, seconds "
          f"(crown: ellipsoid, 128^3 voxels; 'free' = unconstrained)\n")
    print("| branches | " + " | ".join(name for name, _ in columns) + " |")
    print("|---:|" + "---:|" * len(columns))
    worst_100k = 0.0
    for branches in SIZES:
        cells = []
        for _, params in columns:
            t, count = seconds(volume, branches, **params)
            if count != branches:
                raise RuntimeError(f"{params}: grew {count} branches, not {branches}")
            cells.append(f"{t:.4f}")
            if branches == 100_000:
                worst_100k = max(worst_100k, t)
        print(f"| {branches:,} | " + " | ".join(cells) + " |")
    ground = statistics.median(timed(lambda: ground_and_root(volume, 1.0)) for _ in range(REPEATS))
    print(f"\nof which common.ground_and_root alone (every row pays it once): {ground:.4f} s")
    verdict = "meets" if worst_100k <= TARGET_100K else "MISSES"
    print(f"slowest 100k: {worst_100k:.4f} s, {verdict} the target of {TARGET_100K} s")


if __name__ == "__main__":
    main()
