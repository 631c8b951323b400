"""Voxelization speed: tree_growth's parity and robust modes vs trimesh, warm, same meshes.

    .venv/bin/python benchmarks/bench_voxelize.py [--runs 5] [--trimesh-runs 3] [--no-trimesh]

Meshes are lumpy UV spheres built in numpy (64k, 100k and 1M triangles). trimesh's path
is ``Trimesh(...).voxelized(pitch).fill()`` at the same pitch (it needs scipy for fill).
Targets (2 cores, warm): 100k triangles at 256^3 <= 15 ms parity and <= 50 ms robust;
1M at 256^3 <= 60 ms parity; >= 20x faster than trimesh.
"""
import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from tree_growth.core import voxelize  # noqa: E402


def lumpy_sphere(n_lon, n_lat):
    """Closed UV sphere with a smooth radial bump field; 2 * n_lon * (n_lat - 1) triangles."""
    theta = np.pi * np.arange(1, n_lat) / n_lat
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    r = 1.0 + 0.12 * np.sin(3 * th) * np.cos(4 * ph) + 0.05 * np.cos(7 * ph + 2 * th)
    ring = np.column_stack([(r * np.sin(th) * np.cos(ph)).ravel(), (r * np.sin(th) * np.sin(ph)).ravel(),
                            (r * np.cos(th)).ravel() * 1.3])
    verts = np.vstack([[0, 0, 1.3], ring, [0, 0, -1.3]])
    top, bottom = 0, len(verts) - 1
    i = np.arange(n_lon)
    j = np.arange(n_lat - 2)[:, None]
    a = 1 + j * n_lon + i
    b = 1 + (j + 1) * n_lon + i
    c = 1 + (j + 1) * n_lon + (i + 1) % n_lon
    d = 1 + j * n_lon + (i + 1) % n_lon
    bands = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    caps_top = np.column_stack([np.full(n_lon, top), 1 + i, 1 + (i + 1) % n_lon])
    last = 1 + (n_lat - 2) * n_lon
    caps_bottom = np.column_stack([np.full(n_lon, bottom), last + (i + 1) % n_lon, last + i])
    return verts, np.vstack([caps_top, bands, caps_bottom]).astype(np.int32)


MESHES = {"64k": (256, 126), "100k": (320, 157), "1M": (1000, 501)}


def median_ms(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def trimesh_ms(verts, tris, resolution, runs):
    import trimesh
    mesh = trimesh.Trimesh(verts, tris, process=False)
    pitch = float((verts.max(0) - verts.min(0)).max()) / resolution
    return median_ms(lambda: mesh.voxelized(pitch).fill(), runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--trimesh-runs", type=int, default=3, help="at 256^3; one run at 512^3 (seconds each)")
    ap.add_argument("--no-trimesh", action="store_true")
    args = ap.parse_args()
    meshes = {name: lumpy_sphere(*shape) for name, shape in MESHES.items()}
    v, t = meshes["64k"]
    for mode in ("parity", "robust"):  # compile (or load the cache) before timing
        voxelize(v, t, 64, mode=mode)
    print(f"numba threads: {__import__('numba').get_num_threads()}, python {platform.python_version()}, "
          f"median of {args.runs} warm runs (trimesh: {args.trimesh_runs} at 256^3, 1 at 512^3)\n")
    print("| triangles | grid | parity ms | robust ms | trimesh ms | trimesh / parity | trimesh / robust |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for name, (v, t) in meshes.items():
        for res in (256, 512):
            voxelize(v, t, res, mode="parity")  # first touch of this size
            par = median_ms(lambda: voxelize(v, t, res, mode="parity"), args.runs)
            rob = median_ms(lambda: voxelize(v, t, res, mode="robust"), args.runs)
            if args.no_trimesh:
                tm, r1, r2 = "-", "-", "-"
            else:
                ms = trimesh_ms(v, t, res, args.trimesh_runs if res <= 256 else 1)
                tm, r1, r2 = f"{ms:.0f}", f"{ms / par:.0f}x", f"{ms / rob:.0f}x"
            print(f"| {len(t):,} | {res}^3 | {par:.1f} | {rob:.1f} | {tm} | {r1} | {r2} |", flush=True)


if __name__ == "__main__":
    main()
