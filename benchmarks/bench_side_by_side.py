"""The three generators side by side at their 100k-class runs (warm medians), for BENCHMARKS.md.

    .venv/bin/python benchmarks/bench_side_by_side.py [--runs 5]

Each row is its own benchmark's largest everyday run, grown the same way: the fractal's 100k
branches (queue order, bench_fractal.py), space colonization's 100k attraction points on Suzanne
(bench_space_colonization.py) and particle flow's 10k particles (bench_particle_flow.py).
"""
import argparse
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import bench_fractal  # noqa: E402
import bench_particle_flow  # noqa: E402
import bench_space_colonization  # noqa: E402
from tree_growth.core import ellipsoid  # noqa: E402
from tree_growth.core.generators import particle_flow as pf  # noqa: E402
from tree_growth.core.generators import space_colonization as sc  # noqa: E402
from tree_growth.core.generators.params import make  # noqa: E402


def fractal_row(runs):
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=128)
    bench_fractal.REPEATS = runs
    seconds, count = bench_fractal.seconds(volume, 100_000, order="queue")
    return "fractal", f"100k branches, queue ({count:,} branches)", seconds


def space_colonization_row(runs):
    name, volume = bench_space_colonization.crown()
    params = make(sc.Params, attraction_points=100_000)
    bench_space_colonization.timed(volume, params)  # warm: compile / load the cache
    seconds, skeleton, _ = bench_space_colonization.timed(volume, params, runs=runs)
    return "space colonization", f"100k attraction points ({len(skeleton):,} nodes; {name})", seconds


def particle_flow_row(runs):
    volume = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=128)
    seconds, (skeleton, _) = bench_particle_flow.timed(volume, make(pf.Params, particle_count=10_000), runs)
    return "particle flow", f"10k particles ({len(skeleton):,} nodes)", seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    print(f"warm medians of {args.runs} runs, numpy {np.__version__}\n")
    print("| generator | run | seconds |\n|---|---|---:|")
    for row in (fractal_row, space_colonization_row, particle_flow_row):
        start = time.perf_counter()
        generator, run, seconds = row(args.runs)
        print(f"| {generator} | {run} | {seconds:.3f} |", flush=True)
        print(f"  ({time.perf_counter() - start:.0f} s for the row)", file=sys.stderr)


if __name__ == "__main__":
    main()
