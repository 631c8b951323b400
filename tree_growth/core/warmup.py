"""Compile every numba kernel a first tree uses, on tiny input, so later grows load them from the cache.

numba compiles a kernel the first time it runs and, with ``cache=True``, keeps the machine code
in the cache folder (``_numba_setup``). Compiling all of ours takes 10-50 s; the kernels do not
care how big their input is, so growing a tiny tree with each generator compiles the same
code a real tree needs in a fraction of the time it would take to grow a real one.

    python -m tree_growth.core.warmup [--status FILE] [--steps space_colonization,fractal] [--nice 5]

runs the steps in order (the default generator first) and, with ``--status``, rewrites FILE as
JSON after each step: ``{"done": 2, "total": 4, "step": "fractal", "finished": false}``. The
Blender side starts it in background processes when the add-on is enabled (two, each with
part of the steps; ``tree_growth.blender.warmup``), so Blender stays responsive while it compiles.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from . import _numba_setup  # noqa: F401  (the cache folder, before any kernel module)


def _tiny_crown():
    """An octahedron 2 m across, 1 m above the ground: closed, small, quick to voxelize."""
    vertices = np.array([[1, 0, 2], [-1, 0, 2], [0, 1, 2], [0, -1, 2], [0, 0, 3], [0, 0, 1]], np.float64)
    triangles = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                          [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int64)
    return vertices, triangles


def _grow_step(generator):
    def run():
        from .chains import chain_attributes, chain_layout
        from .pipeline import grow_request
        from .settings import GrowRequest
        # the path (and argument types) of a first tree in Blender: the grow request with
        # progress reports (voxelize, grow, radii), then the chain layout the tree object is
        # built from (blender/tree_object.py)
        request = GrowRequest.build(generator=generator, voxels={"resolution": 64})
        skeleton, _info, _volume = grow_request(request, mesh=_tiny_crown(), progress=lambda fraction: None)
        chain_attributes(skeleton, chain_layout(skeleton.parents, skeleton.radii))
        return skeleton
    return run


def _drag_step():
    from .forces import ForceSolver
    skeleton = _grow_step("space_colonization")()
    solver = ForceSolver(skeleton)
    solver.apply_force(len(skeleton) - 1, np.array([0.1, 0.0, 0.0]))
    solver.step(1.0 / 30.0)


#: the default generator first; then the one whose own kernels take longest to compile (CPU s
#: measured on this project's machine: space colonization 9 with the shared kernels, particle
#: flow 14, fractal 10, drag 1), so that two workers dealt in turn finish close together
ORDER = ("space_colonization", "particle_flow", "fractal")


def step_names() -> list[str]:
    """Every step in the order they run: the generators (``ORDER`` first), the drag solver last."""
    from .generators import GENERATORS
    order = [g for g in ORDER if g in GENERATORS] + [g for g in GENERATORS if g not in ORDER]
    return order + ["drag"]


def plan(workers: int) -> list[list[str]]:
    """The steps dealt in turn to ``workers`` processes: with two, space colonization then
    fractal in one, particle flow then the drag solver in the other."""
    names = step_names()
    return [names[i::workers] for i in range(max(1, min(workers, len(names))))]


def steps(names=None):
    """(name, function) of the named steps (default: all), in ``step_names`` order."""
    wanted = step_names() if names is None else names
    unknown = sorted(set(wanted) - set(step_names()))
    if unknown:
        raise ValueError(f"unknown warm-up step(s) {', '.join(unknown)}; choose from {', '.join(step_names())}")
    return [(n, _drag_step if n == "drag" else _grow_step(n)) for n in step_names() if n in wanted]


def _write_status(path, status):
    if path:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            json.dump(status, fh)
        os.replace(tmp, path)  # a reader never sees half a file


def warm_up(status_path=None, progress=None, names=None) -> dict:
    """Run the steps (default: all); returns the final status (seconds per step, or the error)."""
    todo = steps(names)
    status = {"done": 0, "total": len(todo), "step": todo[0][0], "finished": False, "seconds": {}, "cpu_seconds": {},
              "pid": os.getpid(), "cache_dir": _numba_setup.CACHE_DIR}
    _write_status(status_path, status)
    for i, (name, run) in enumerate(todo):
        status["step"] = name
        _write_status(status_path, status)
        start, cpu = time.perf_counter(), time.process_time()
        try:
            run()
        except Exception as exc:  # report it; a grow then compiles in the foreground as before
            status.update(finished=True, error=f"{name}: {type(exc).__name__}: {exc}")
            _write_status(status_path, status)
            return status
        status["seconds"][name] = round(time.perf_counter() - start, 3)
        status["cpu_seconds"][name] = round(time.process_time() - cpu, 3)
        status["done"] = i + 1
        if progress:
            progress(status["done"], status["total"], name)
        _write_status(status_path, status)
    status.update(finished=True, step=None)
    _write_status(status_path, status)
    return status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--status", help="JSON file rewritten after every step")
    ap.add_argument("--steps", help="comma-separated steps to run (default: all): " + ", ".join(step_names()))
    ap.add_argument("--nice", type=int, default=0, help="lower this process's priority by N (POSIX)")
    args = ap.parse_args(argv)
    if args.nice and hasattr(os, "nice"):
        os.nice(args.nice)  # the artist's Blender comes first
    status = warm_up(args.status, names=args.steps.split(",") if args.steps else None)
    print(json.dumps(status), flush=True)
    return 1 if status.get("error") else 0


if __name__ == "__main__":
    sys.exit(main())
