"""Particle flow: warm seconds from a crown volume to a finished Skeleton.

    .venv/bin/python benchmarks/bench_particle_flow.py [--repeats 5]

Prints a markdown table: median of several warm runs for 500, 2,000 and 10,000
particles, improved defaults beside the thesis-faithful settings, against the targets
(500 particles <= 0.1 s, 10,000 <= 3 s).
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from tree_growth.core import ellipsoid  # noqa: E402
from tree_growth.core.generators import particle_flow as pf  # noqa: E402
from tree_growth.core.generators.params import make  # noqa: E402

TARGETS = {500: 0.1, 10_000: 3.0}
COUNTS = (500, 2_000, 10_000)


def timed(volume, params, repeats):
    pf.simulate(volume, params, np.random.default_rng(0))  # warm: compile / load the cache
    times, result = [], None
    for seed in range(repeats):
        t0 = time.perf_counter()
        result = pf.simulate(volume, params, np.random.default_rng(seed))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    volume = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=128)
    print("| particles | settings | median s | target s | nodes | iterations |")
    print("|---:|---|---:|---:|---:|---:|")
    for count in COUNTS:
        for name, params in (("improved (defaults)", make(pf.Params, particle_count=count)),
                             ("thesis-faithful", pf.thesis_params(particle_count=count))):
            seconds, (skeleton, stats) = timed(volume, params, args.repeats)
            target = TARGETS.get(count) if name.startswith("improved") else None
            print(f"| {count:,} | {name} | {seconds:.3f} | {target if target else '-'} | "
                  f"{len(skeleton):,} | {stats['iterations']} |")


if __name__ == "__main__":
    main()
