"""`python -m tree_growth batch` on 1 vs 2 local Dask workers: 20 trees, wall clock of the whole
command (cluster start, bpy import per worker, growing, glb + npz out), median of a few rounds.

    .venv/bin/python benchmarks/bench_batch.py [--trees 20] [--rounds 3] [--out benchmarks/results_batch.md]

The machine's load average is printed with the figures: on a shared machine the second worker
competes with everything else for the second core.
"""
import argparse
import json
import os
import pathlib
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def write_spec(path, trees):
    with open(path, "w") as fh:
        for seed in range(trees):
            fh.write(json.dumps({"name": f"tree-{seed:03d}", "primitive": "monkey", "seed": seed,
                                 "params": {"resolution": 96, "attraction_points": 3000}}) + "\n")


def run(spec, out, workers):
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tree_growth", "batch", str(spec), "--out", str(out),
                           "--workers", str(workers)], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"batch failed ({done.returncode}):\n{done.stderr[-2000:]}")
    records = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    return (wall, sum(r["seconds"] for r in records), sum(r["cpu_seconds"] for r in records),
            sum(r["nodes"] for r in records))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trees", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results_batch.md"))
    args = ap.parse_args()
    work = pathlib.Path(tempfile.mkdtemp(prefix="bench_batch_"))
    spec = work / "spec.jsonl"
    write_spec(spec, args.trees)
    warm = work / "warm.jsonl"  # numba's on-disk cache and the OS file cache, as a user's second run
    write_spec(warm, 2)
    run(warm, work / "warm", 2)
    walls, cpus, loads = {1: [], 2: []}, {1: [], 2: []}, []
    nodes = None
    for round_ in range(args.rounds):
        for workers in ((1, 2) if round_ % 2 == 0 else (2, 1)):  # alternate: load drifts over time
            loads.append(os.getloadavg()[0])
            wall, tree_seconds, cpu, nodes = run(spec, work / f"w{workers}", workers)
            walls[workers].append(wall)
            cpus[workers].append(cpu)
            print(f"round {round_ + 1}, {workers} worker(s): {wall:6.1f} s wall, {tree_seconds:6.1f} s in trees "
                  f"(worker wall), {cpu:6.1f} CPU s in trees, load {loads[-1]:.1f}", flush=True)
    loads.append(os.getloadavg()[0])
    one, two = statistics.median(walls[1]), statistics.median(walls[2])
    lines = [
        f"# batch: 1 vs 2 Dask workers ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})",
        "",
        f"{args.trees} trees (monkey crown, resolution 96, 3000 attraction points, seeds 0..{args.trees - 1}, "
        f"{nodes:,} nodes in all), outputs glb + npz; wall clock of the whole `batch` command "
        f"(cluster start and bpy import per worker included), median of {args.rounds} rounds after one warm-up.",
        f"Machine: {os.cpu_count()} cores, Python {platform.python_version()}; 1-minute load average during the "
        f"runs {min(loads):.1f}-{max(loads):.1f} (shared with other work).",
        "",
        "| workers | median wall s | all rounds s | CPU s in trees (median) |",
        "|---|---|---|---|",
        f"| 1 | {one:.1f} | {', '.join(f'{w:.1f}' for w in walls[1])} | {statistics.median(cpus[1]):.1f} |",
        f"| 2 | {two:.1f} | {', '.join(f'{w:.1f}' for w in walls[2])} | {statistics.median(cpus[2]):.1f} |",
        "",
        f"Speed-up 2 vs 1 workers: **{one / two:.2f}x**.",
        "",
    ]
    pathlib.Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
