"""Side views of particle-flow trees, thesis-faithful vs improved, as PNGs in out/.

    .venv/bin/python benchmarks/plot_particle_flow.py [--seed 0]

numpy only: segments are stamped into a pixel array (width from da Vinci radii) and the
PNG is written with zlib, so no plotting package is needed.
"""
from __future__ import annotations

import argparse
import pathlib
import struct
import sys
import zlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tree_growth.core import assign_radii, ellipsoid, cone  # noqa: E402
from tree_growth.core.generators import particle_flow as pf  # noqa: E402
from tree_growth.core.generators.params import make  # noqa: E402

OUT = ROOT / "out"
PANEL = 360  # pixels a side


def write_png(path, rgb: np.ndarray) -> None:
    """Minimal 8-bit RGB PNG writer."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(tag, data):
        body = tag + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    pathlib.Path(path).write_bytes(png)


def render(skeleton, volume, size=PANEL) -> np.ndarray:
    """Side view (x right, z up) of the crown silhouette and the branches."""
    img = np.full((size, size, 3), 255, np.uint8)
    lo, hi = volume.occupied_bounds()
    pts = skeleton.positions
    x0 = min(lo[0], pts[:, 0].min())
    x1 = max(hi[0], pts[:, 0].max())
    z0 = min(0.0, pts[:, 2].min())
    z1 = max(hi[2], pts[:, 2].max())
    span = max(x1 - x0, z1 - z0) * 1.05
    cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
    scale = size / span

    def to_px(x, z):
        return ((x - cx) * scale + size / 2).astype(int), (size / 2 - (z - cz) * scale).astype(int)

    # crown silhouette in light green
    cells = volume.cell_centers()
    u, v = to_px(cells[:, 0], cells[:, 2])
    ok = (u >= 0) & (u < size) & (v >= 0) & (v < size)
    img[v[ok], u[ok]] = (215, 240, 210)
    # ground line
    _, g = to_px(np.zeros(1), np.zeros(1))
    if 0 <= g[0] < size:
        img[g[0]:, :] = (235, 225, 210)
    # branches: samples every half pixel, stamped as squares of the branch's radius
    a = pts[skeleton.parents[1:]]
    b = pts[1:]
    radius_px = np.clip(skeleton.radii[1:] * scale, 0.5, 6.0)
    steps = np.maximum(2, (np.linalg.norm((b - a)[:, [0, 2]], axis=1) * scale * 2).astype(int))
    seg = np.repeat(np.arange(len(b)), steps)
    t = (np.arange(len(seg)) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps - 1, steps)
    p = a[seg] + (b[seg] - a[seg]) * t[:, None]
    u, v = to_px(p[:, 0], p[:, 2])
    r = np.round(radius_px[seg] - 0.5).astype(int)
    for dx in range(-6, 7):
        for dz in range(-6, 7):
            sel = (abs(dx) <= r) & (abs(dz) <= r)
            uu, vv = u[sel] + dx, v[sel] + dz
            ok = (uu >= 0) & (uu < size) & (vv >= 0) & (vv < size)
            img[vv[ok], uu[ok]] = (90, 60, 30)
    return img


def grow(volume, params, seed):
    skeleton, stats = pf.simulate(volume, params, np.random.default_rng(seed))
    lo, hi = volume.occupied_bounds()
    assign_radii(skeleton, tip_radius=0.002 * float(max(hi - lo)))
    return skeleton, stats


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    OUT.mkdir(exist_ok=True)
    crown3 = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=64)
    crown20 = ellipsoid(center=(0, 0, 18), size=(16, 16, 20), resolution=64)
    crown2 = cone(center=(0, 0, 1.5), size=(1.6, 1.6, 2), resolution=64)
    rows = {
        "thesis": [(crown3, pf.thesis_params()), (crown3, pf.thesis_params(gravity=0.0)),
                   (crown20, pf.thesis_params()), (crown2, pf.thesis_params())],
        "improved": [(crown3, make(pf.Params)), (crown3, make(pf.Params, gravity=0.0)),
                     (crown20, make(pf.Params)), (crown2, make(pf.Params))],
    }
    for name, panels in rows.items():
        images = []
        for volume, params in panels:
            skeleton, stats = grow(volume, params, args.seed)
            print(f"{name}: {skeleton}, {stats['iterations']} iterations, trunk top z "
                  f"{stats['trunk_top'][2]:.2f}")
            images.append(render(skeleton, volume))
        gap = np.full((PANEL, 4, 3), 128, np.uint8)
        row = np.concatenate(sum(([im, gap] for im in images), [])[:-1], axis=1)
        path = OUT / f"particle_flow_{name}.png"
        write_png(path, row)
        print("wrote", path)


if __name__ == "__main__":
    main()
