"""First tree after a fresh install, per generator, with and without the background warm-up; cached.

    .venv/bin/python benchmarks/bench_startup.py [--runs 1] [--generators space_colonization,fractal]

Every measurement is a fresh interpreter standing in for Blender, with its own numba cache:

- **old first use**: empty cache, the grow compiles its kernels itself (Blender frozen throughout);
- **with warm-up**: empty cache; at "enable" (t = 0) the child starts the two ``python -m
  tree_growth.core.warmup`` workers as the add-on's register() does before anything else (on
  Linux one process that forks the second after its imports; ``NO_FORK=1``: two processes)
  (``--first space_colonization``, the scene's default generator, ``--nice 5``), then imports
  numba and the kernel modules, as Blender's import of the sidebar does, asks at once for a
  tree of the generator (as the grow's worker thread does: it writes the workers' request
  file) and grows it stage by stage as ``core.warmup.grow_when_ready`` does in Blender: it
  voxelizes once the voxelize kernels are in the cache, grows once the generator's are, and
  finishes once the chain layout's are, loading each finished kernel while it waits (the UI
  runs meanwhile). "first tree" is the time from enable to the finished tree; "workers' CPU"
  the CPU seconds both workers had used by then; "longest block" is the longest stretch the
  process was busy in Python (the import at enable, or a stage of the grow), i.e. the most
  Blender's UI could be held up; "compiled in grow" counts kernels the grow compiled itself
  instead of loading them from the workers' cache (0 is right). ``--timeline`` prints where
  the time went (each worker's start-up and items, the preloads, each stage);
- **cached**: a new interpreter on the cache the warm-up left.

``--drag`` adds the first drag: after the default tree, the drag tool's capture as Blender's
drag does it on a tree (its mesh read in one pass, each vertex's segment, the per-segment
transforms) and a few solver steps with both propagation rules; "cold" compiles it all in
the process (Blender frozen: the old first drag), "with warm-up" waits until the warm-up's
drag step is ready (its time since enable is shown) and then loads the kernels from the cache.

The tree is the one Blender grows by default: a 4 m UV-sphere crown voxelized at 128, the
generator's default parameters, da Vinci radii, and the chain layout the tree object is built
from (core/chains.py). Load averages are printed: on a loaded machine the niced workers get
less CPU than the foreground compile, so compare the CPU columns too.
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
epoch_enable = time.time()
cpu_enable = time.process_time()
events = []  # (seconds since enable, what): the timeline's main-process half
generator, mode = sys.argv[1], sys.argv[2]
folder = os.environ["TREE_GROWTH_CACHE_DIR"]
work = os.path.join(folder, "warmup_work")
waited = 0.0
procs = []
n_workers = int(os.environ.get("WORKERS", "2"))
if mode == "warm":  # enabling the add-on: register() starts the warm-up workers first (blender/warmup.py) ...
    statuses = [os.path.join(folder, f"status_{i}.json") for i in range(n_workers)]
    fork = sys.platform.startswith("linux") and not os.environ.get("NO_FORK")  # (as blender/warmup.FORK)
    groups = [statuses] if fork else [[path] for path in statuses]
    procs = [subprocess.Popen([sys.executable, "-m", "tree_growth.core.warmup", "--work", work,
                               *[arg for path in group for arg in ("--status", path)],
                               "--first", "space_colonization", "--nice", "5"], stdout=subprocess.DEVNULL,
                              env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))  # (as blender/warmup.start)
             for group in groups]
    events.append((time.perf_counter() - t_enable, "workers started"))
# ... then imports numba and the kernel modules (the sidebar's code; nothing compiles)
import numba
import numpy as np
import tree_growth.core as core
from tree_growth.core import warmup
from tree_growth.core.chains import chain_attributes, chain_layout
from tree_growth.core.pipeline import Timings, grow_request
from tree_growth.core.settings import GrowRequest
blocked = time.perf_counter() - t_enable
events.append((blocked, "imported"))
def worker_cpu():
    total = 0.0
    for i in range(n_workers if procs else 0):
        try:
            total += json.load(open(os.path.join(folder, f"status_{i}.json"))).get("cpu_total", 0.0)
        except (OSError, ValueError):
            pass
    return total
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
request = GrowRequest.build(generator=generator, seed=0, voxels={"resolution": 128})
timings = Timings()
blocks = [blocked]  # each stretch this process is busy in Python: the most Blender's UI could be held up
ready_cpu = None
if mode == "warm":
    # the grow's worker thread asks for its generator (as blender/warmup.waiter does), then grows
    # stage by stage (core.warmup.grow_when_ready), waiting while Blender's UI runs and loading
    # the kernels already done
    warmup.request(work, generator)
    preload = warmup.Preload(work, generator)

    def wait(stage):
        global waited, ready_cpu
        t1 = time.perf_counter()
        blocks.append(t1 - t_mark[0])
        while any(p.poll() is None for p in procs) and not warmup.is_ready(work, generator) and not (
                stage < warmup.BUILD and preload.stage_ready(stage)):
            t_load = time.perf_counter()
            if preload.step():
                events.append((t_load - t_enable, f"preloaded in {time.perf_counter() - t_load:.3f} s"))
            else:
                time.sleep(0.02)  # Blender: the grow thread waits, the UI runs
        if stage >= warmup.BUILD:
            ready_cpu = worker_cpu()
            events.append((time.perf_counter() - t_enable, "ready seen"))
            while preload.step():
                pass
        else:
            events.append((time.perf_counter() - t_enable, f"stage {stage} ready seen"))
        waited += time.perf_counter() - t1
        t_mark[0] = time.perf_counter()
else:
    def wait(stage):
        pass
t2 = time.perf_counter()
t_mark = [t2]
tree, info, _ = warmup.grow_when_ready(request, (verts, tris), wait, timings=timings, progress=lambda fraction: None)
t_mark[0] = time.perf_counter()
timings.run("chains", lambda: chain_attributes(tree, chain_layout(tree.parents, tree.radii)))
blocks.append(time.perf_counter() - t_mark[0])
t_grow = time.perf_counter() - t2 - waited
events.append((time.perf_counter() - t_enable, "grown: " + ", ".join(f"{k} {v:.3f}" for k, v in timings.seconds.items())))
first_tree = time.perf_counter() - t_enable
drag = {}
if os.environ.get("DRAG"):
    from tree_growth.core.forces import ForceSolver
    from tree_growth.core.skinning import mesh_arrays, node_transforms, segment_of_vertex
    if mode == "warm":
        while any(p.poll() is None for p in procs) and not warmup.is_ready(work, "drag"):
            time.sleep(0.05)
        drag["drag_ready"] = time.perf_counter() - t_enable
    t3 = time.perf_counter()
    layout = chain_layout(tree.parents, tree.radii)  # a quad strip per chain, 8 vertices around each node
    nodes = np.repeat(np.ascontiguousarray(layout.node, np.int32), 8)
    ring = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4), np.zeros(8)], 1)
    vertices = (tree.positions[nodes] + np.tile(ring, (len(layout.node), 1)) * tree.radii[nodes, None]).astype(np.float32)
    quads = np.arange(len(vertices) - 8)[np.arange(len(vertices) - 8) % 8 != 7]
    corner_vert = np.stack([quads, quads + 1, quads + 9, quads + 8], 1).astype(np.int32).ravel()
    face_start = np.arange(0, len(corner_vert), 4, dtype=np.int32)
    tris, normals, colours, exact = mesh_arrays(vertices, face_start, corner_vert, np.zeros(len(face_start), np.int32),
                                                np.full((1, 4), 255, np.uint8), 0)
    parents = tree.parents.astype(np.int32)
    order = np.argsort(parents[1:], kind="stable")
    start = np.zeros(len(tree) + 1, np.int64)
    np.add.at(start, parents[1:] + 1, 1)
    segments = segment_of_vertex(vertices, nodes, tree.positions, parents, tree.radii, np.cumsum(start),
                                 np.arange(1, len(tree), dtype=np.int32)[order], exact=exact,
                                 own_radius=np.full(len(vertices), -1.0, np.float32))
    solver = ForceSolver(tree)
    solver.apply_force(len(tree) - 1, [0.3, 0.0, 0.0])
    out = np.zeros((len(tree), 8), np.float32)
    for propagation in ("torque", "thesis"):
        solver.propagation = propagation
        for _ in range(3):
            node_transforms(parents, tree.positions, solver.step(1.0 / 60.0), out)
    drag["drag"] = time.perf_counter() - t3
    drag["drag_vertices"] = len(vertices)
own_cpu = time.process_time() - cpu_enable
compiled = sum(sum(d.stats.cache_misses.values()) for d in warmup.dispatchers().values())
result = {**drag, "first_tree": first_tree, "waited": waited, "import": blocked, "grow": t_grow, "own_cpu": own_cpu,
          "block": max(blocks), "nodes": len(tree), "compiled": compiled, "load": os.getloadavg()[0]}
if mode == "warm":  # leave a full cache for the "cached" run
    result["ready_cpu"] = ready_cpu
    for p in procs:
        p.wait()
    result["warmup_total"] = time.perf_counter() - t_enable
    result["warmup_cpu"] = worker_cpu()
    if os.environ.get("TIMELINE"):
        result["events"], result["workers"] = events, []
        for i in range(n_workers):
            s = json.load(open(os.path.join(folder, f"status_{i}.json")))
            result["workers"].append({"t0": s["t0_epoch"] - epoch_enable, "start_cpu": s["start_cpu"],
                                      "plan_cpu": s["plan_cpu"], "log": s["log"]})
print("RESULT " + json.dumps(result))
"""


def run_child(cache_dir, generator, mode, workers=2, drag=False, timeline=False):
    env = {"TREE_GROWTH_CACHE_DIR": cache_dir, "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
           "PYTHONPATH": str(ROOT), "WORKERS": str(workers)}
    if drag:
        env["DRAG"] = "1"
    if timeline:
        env["TIMELINE"] = "1"
    out = subprocess.run([sys.executable, "-c", CHILD, generator, mode], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    line = next(l for l in out.stdout.splitlines() if l.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def print_timeline(generator, run):
    """Where a warm run's first tree went: each worker's start-up, its items (and the gaps between
    them), the main process's preloads, "ready" and the grow's stages; seconds since enable."""
    events = run["events"]
    ready = next(t for t, what in events if what == "ready seen")
    started = next(t for t, what in events if what == "workers started")
    print(f"\ntimeline, {generator}: first tree {run['first_tree']:.2f} s, ready seen {ready:.2f} s, "
          f"load {run['load']:.1f}")
    for t, what in events:
        if not what.startswith("preloaded"):
            print(f"  main {t:7.3f}  {what}")
    loads = [(t, float(what.split()[2])) for t, what in events if what.startswith("preloaded")]
    if loads:
        print(f"  main: {len(loads)} preloads, {sum(d for _, d in loads):.3f} s, the first at {loads[0][0]:.2f} s "
              f"({loads[0][1]:.3f} s), {sum(t + d > ready - 0.05 for t, d in loads)} in the last 50 ms before ready")
    for w, worker in enumerate(run["workers"]):
        log = worker["log"]
        busy = sum(e[2] for e in log if worker["t0"] + e[1] < ready)
        gaps, prev = [], worker["t0"]
        for name, began, wall, cpu in log:
            at = worker["t0"] + began
            if at >= ready:
                break
            gaps.append((at - prev, name))
            prev = at + wall
        last_end = prev
        cpu_before = sum(e[3] for e in log if worker["t0"] + e[1] + e[2] <= ready)
        print(f"  worker {w}: started {started:.2f}, working at {worker['t0']:.2f} (start-up "
              f"{worker['t0'] - started:.2f} s: {worker['start_cpu']:.2f} CPU s imports, {worker['plan_cpu']:.2f} plan), "
              f"items before ready {busy:.2f} s wall / {cpu_before:.2f} CPU s, gaps {sum(g for g, _ in gaps[1:]):.2f} s, "
              f"last item ended {last_end:.2f} (idle {ready - last_end:.2f} s before ready)")
        for name, began, wall, cpu in log:
            at = worker["t0"] + began
            if at >= ready:
                break
            print(f"      {at:7.3f} {at + wall:7.3f}  {wall:6.3f} ({cpu:6.3f} CPU)  {name}")


def load():
    return "load average %.1f %.1f %.1f" % os.getloadavg()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--generators", default="space_colonization,fractal,particle_flow")
    ap.add_argument("--drag", action="store_true", help="also the first drag (capture + solver steps)")
    ap.add_argument("--timeline", action="store_true",
                    help="print each warm run's timeline: workers' start, items, gaps, preloads, ready, grow")
    ap.add_argument("--skip-cold", action="store_true", help="leave out the old first use (compile in the process)")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, {load()} at start", flush=True)
    rows = {}
    for generator in args.generators.split(","):
        old, warm, cached = [], [], []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                if not args.skip_cold:
                    old.append(run_child(a, generator, "cold"))
                warm.append(run_child(b, generator, "warm", timeline=args.timeline))
                if args.timeline:
                    print_timeline(generator, warm[-1])
                cached.append(run_child(b, generator, "cached"))
        rows[generator] = (old, warm, cached)
        print(f"  {generator}: done ({load()})", flush=True)
    drag = None
    if args.drag:
        cold, warm, cached = [], [], []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                cold.append(run_child(a, "space_colonization", "cold", drag=True))
                warm.append(run_child(b, "space_colonization", "warm", drag=True))
                cached.append(run_child(b, "space_colonization", "cached", drag=True))
        drag = (cold, warm, cached)
        print(f"  drag: done ({load()})", flush=True)
    med = lambda rs, k: statistics.median(r[k] for r in rs) if rs else float("nan")
    print(f"\nFirst tree after a fresh install and cached, fresh interpreter each, median of {args.runs}; "
          f"{load()} at the end\n")
    print("| generator | nodes | old first use: frozen s (CPU s) | with warm-up: first tree s | of it waiting (UI free) s "
          "| workers' CPU until ready s | longest block s | compiled in grow | warm-up all s (CPU s) "
          "| cached: import s | cached: grow s | load (1 min) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for generator, (old, warm, cached) in rows.items():
        print(f"| {generator} | {int(med(cached, 'nodes')):,} | {med(old, 'first_tree'):.1f} ({med(old, 'own_cpu'):.1f}) | "
              f"{med(warm, 'first_tree'):.1f} | {med(warm, 'waited'):.1f} | {med(warm, 'ready_cpu'):.1f} | "
              f"{med(warm, 'block'):.2f} | {med(warm, 'compiled'):.0f} | "
              f"{med(warm, 'warmup_total'):.1f} ({med(warm, 'warmup_cpu'):.1f}) | {med(cached, 'import'):.2f} | "
              f"{med(cached, 'grow'):.2f} | {med(warm, 'load'):.1f} |")
    if drag:
        cold, warm, cached = drag
        print(f"\n| first drag ({int(med(cold, 'drag_vertices')):,} vertices, {int(med(cold, 'nodes')):,} nodes) "
              "| cold: compiles in the process (frozen) s | with warm-up: drag ready after enable s "
              "| with warm-up: capture + steps s | cached (restart): capture + steps s | load (1 min) |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| space_colonization tree | {med(cold, 'drag'):.2f} | {med(warm, 'drag_ready'):.1f} | "
              f"{med(warm, 'drag'):.2f} | {med(cached, 'drag'):.2f} | {med(warm, 'load'):.1f} |")
    if args.runs > 1:
        print("\nper run, with warm-up: first tree s (load) / cached: import + grow s")
        for generator, (old, warm, cached) in rows.items():
            print(f"- {generator}: " + ", ".join(f"{w['first_tree']:.1f} ({w['load']:.1f}) / {c['import']:.2f} + "
                                                 f"{c['grow']:.2f}" for w, c in zip(warm, cached)))
    print("\nold first use: the grow compiles in Blender's process (UI frozen). with warm-up: enable, ask at once, "
          "grow when ready; the UI is free while waiting.\nworkers' CPU: both warm-up workers' CPU seconds until "
          "the generator was ready (on an idle 2-core machine about twice the wait).")


if __name__ == "__main__":
    main()
