"""First-run compile time and cached start-up of the numba kernels the default pipeline uses.

    .venv/bin/python benchmarks/bench_startup.py [--runs 3]

Each run is a fresh interpreter: "cold" with an empty numba cache directory (every kernel
compiles), "cached" with the cache the cold run left. Both grow the default tree (voxelize
a sphere mesh at 128, space colonization with default parameters, da Vinci radii, Bézier
control points), so the difference between them is the compile time.
"""
import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent

CHILD = r"""
import json, time
t0 = time.perf_counter()
import numpy as np
import tree_growth.core as core
from tree_growth.core.branch_curves import branch_beziers
t_import = time.perf_counter() - t0
# a UV sphere as triangles
u, v = np.meshgrid(np.linspace(0, np.pi, 33)[1:-1], np.linspace(0, 2 * np.pi, 65)[:-1], indexing="ij")
verts = np.column_stack([np.sin(u).ravel() * np.cos(v).ravel(), np.sin(u).ravel() * np.sin(v).ravel(),
                         np.cos(u).ravel()]) * 2 + [0, 0, 5]
verts = np.vstack([verts, [[0, 0, 7], [0, 0, 3]]])
R, C = u.shape
idx = lambda i, j: i * C + (j % C)
tris = [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)] for i in range(R - 1) for j in range(C)]
tris += [[idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)] for i in range(R - 1) for j in range(C)]
top, bottom = len(verts) - 2, len(verts) - 1
tris += [[top, idx(0, j + 1), idx(0, j)] for j in range(C)]
tris += [[bottom, idx(R - 1, j), idx(R - 1, j + 1)] for j in range(C)]
tris = np.array(tris)
t1 = time.perf_counter()
vol = core.voxelize(verts, tris, 128)
t_vox = time.perf_counter() - t1
t2 = time.perf_counter()
tree = core.grow(vol, seed=0)
core.assign_radii(tree)
branch_beziers(tree.positions, tree.parents)
t_grow = time.perf_counter() - t2
print("RESULT " + json.dumps({"import": t_import, "voxelize": t_vox, "grow": t_grow,
                              "total": time.perf_counter() - t0, "nodes": len(tree)}))
"""


def run_child(cache_dir):
    env = {"TREE_GROWTH_CACHE_DIR": cache_dir, "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True)
    line = next(l for l in out.stdout.splitlines() if l.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cold, warm = [], []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(run_child(cache))
            warm.append(run_child(cache))
    print(f"Start-up of the default pipeline, fresh interpreter each, median of {args.runs}\n")
    print("| cache | import s | voxelize s | grow + radii + curves s | total s |")
    print("|---|---:|---:|---:|---:|")
    for name, rows in (("empty (first run: compiles)", cold), ("filled (cached load)", warm)):
        med = {k: statistics.median(r[k] for r in rows) for k in ("import", "voxelize", "grow", "total")}
        print(f"| {name} | {med['import']:.2f} | {med['voxelize']:.2f} | {med['grow']:.2f} | {med['total']:.2f} |")


if __name__ == "__main__":
    main()
