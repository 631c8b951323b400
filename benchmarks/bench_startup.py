"""First tree after a fresh install, per generator, with and without the background warm-up; cached.

    .venv/bin/python benchmarks/bench_startup.py [--runs 1] [--generators space_colonization,fractal]

Every measurement is a fresh interpreter standing in for Blender, with its own numba cache:

- **old first use**: empty cache, the grow compiles its kernels itself (Blender frozen throughout);
- **with warm-up**: empty cache; at "enable" (t = 0) the child imports the package, as Blender
  does, then starts the two ``python -m tree_growth.core.warmup --steps ...`` workers as the
  add-on's register() does, asks at once for a tree of the generator, waits (as the grow's
  worker thread does, while Blender's UI runs) until that generator's kernels are in the
  cache, and grows. "first tree" is the time from enable to the finished tree; "longest
  block" is the longest stretch the process was busy in Python (the import at enable, or the
  grow itself), i.e. the most Blender's UI could be held up;
- **cached**: a new interpreter on the cache the warm-up left.

The tree is the one Blender grows by default: a 4 m UV-sphere crown voxelized at 128, the
generator's default parameters, da Vinci radii, and the chain layout the tree object is built
from (core/chains.py).
"""
import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent

CHILD = r"""
import json, os, subprocess, sys, time
t_enable = time.perf_counter()
generator, warm = sys.argv[1], sys.argv[2] == "warm"
status_path = os.path.join(os.environ["TREE_GROWTH_CACHE_DIR"], "status.json")
waited = 0.0
# enabling the add-on imports the package (numba and the kernel modules, nothing compiles) ...
import numpy as np
import tree_growth.core as core
from tree_growth.core.chains import chain_attributes, chain_layout
from tree_growth.core.pipeline import grow_request
from tree_growth.core.settings import GrowRequest
from tree_growth.core.warmup import plan
blocked = time.perf_counter() - t_enable
procs = []
if warm:  # ... then register() starts the warm-up workers (blender/warmup.py) and returns at once
    procs = [subprocess.Popen([sys.executable, "-m", "tree_growth.core.warmup", "--status", f"{status_path}.{i}",
                               "--steps", ",".join(names), "--nice", "5"], stdout=subprocess.DEVNULL)
             for i, names in enumerate(plan(int(os.environ.get("WORKERS", "2"))))]
def ready():
    for i in range(len(procs)):
        try:
            if generator in json.load(open(f"{status_path}.{i}")).get("seconds", {}):
                return True
        except (OSError, ValueError):
            pass
    return False
if warm:
    t1 = time.perf_counter()
    while any(p.poll() is None for p in procs) and not ready():  # Blender: the grow thread waits, UI runs
        time.sleep(0.05)
    waited = time.perf_counter() - t1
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
t2 = time.perf_counter()
request = GrowRequest.build(generator=generator, seed=0, voxels={"resolution": 128})
tree, info, _ = grow_request(request, mesh=(verts, tris), progress=lambda fraction: None)
chain_attributes(tree, chain_layout(tree.parents, tree.radii))
t_grow = time.perf_counter() - t2
first_tree = time.perf_counter() - t_enable
warmup_total = None
if warm:  # leave a full cache for the "cached" run
    for p in procs:
        p.wait()
    warmup_total = time.perf_counter() - t_enable
print("RESULT " + json.dumps({"first_tree": first_tree, "waited": waited, "import": blocked, "grow": t_grow,
                              "block": max(blocked, t_grow), "nodes": len(tree), "warmup_total": warmup_total}))
"""


def run_child(cache_dir, generator, mode, workers=2):
    env = {"TREE_GROWTH_CACHE_DIR": cache_dir, "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
           "PYTHONPATH": str(ROOT), "WORKERS": str(workers)}
    out = subprocess.run([sys.executable, "-c", CHILD, generator, mode], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    line = next(l for l in out.stdout.splitlines() if l.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def load():
    return "load average %.1f %.1f %.1f" % os.getloadavg()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--generators", default="space_colonization,fractal,particle_flow")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, {load()} at start", flush=True)
    rows = {}
    for generator in args.generators.split(","):
        old, warm, cached = [], [], []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                old.append(run_child(a, generator, "cold"))
                warm.append(run_child(b, generator, "warm"))
                cached.append(run_child(b, generator, "cached"))
        rows[generator] = (old, warm, cached)
        print(f"  {generator}: done ({load()})", flush=True)
    med = lambda rs, k: statistics.median(r[k] for r in rs)
    print(f"\nFirst tree after a fresh install and cached, fresh interpreter each, median of {args.runs}; "
          f"{load()} at the end\n")
    print("| generator | nodes | old first use: frozen s | with warm-up: first tree s | of it waiting (UI free) s "
          "| longest block s | warm-up all steps s | cached: import s | cached: grow s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for generator, (old, warm, cached) in rows.items():
        print(f"| {generator} | {int(med(cached, 'nodes')):,} | {med(old, 'first_tree'):.1f} | "
              f"{med(warm, 'first_tree'):.1f} | {med(warm, 'waited'):.1f} | {med(warm, 'block'):.2f} | "
              f"{med(warm, 'warmup_total'):.1f} | {med(cached, 'import'):.2f} | {med(cached, 'grow'):.2f} |")


if __name__ == "__main__":
    main()
