"""Where a tree leaves its crown bare: three side views (front x-z, side y-z, top x-y) of the crown
(grey), the branches (black) and `structure.bare_parts` (the largest red, the others orange), one
row a tree, with `largest_bare_part` printed per tree. A quick look at what the measure sees, no
render needed (numpy writes the PNG):

    .venv/bin/python benchmarks/plot_bare_parts.py --crowns teapot --generators fractal --seeds 0,1,2 --out out/bare.png
    .venv/bin/python benchmarks/plot_bare_parts.py --crowns novel5 --out out/kettle.png   # every generator
    .venv/bin/python benchmarks/plot_bare_parts.py --crowns teapot --generators fractal --set fractal.children_lambda=1.5

Crowns as the gallery builds them (3 m across, 1.5 m up, detail 96 or `--detail N`; `--crowns
unseen|novel..novel5`).
"""
from __future__ import annotations

import argparse
import pathlib
import struct
import sys
import zlib

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import gallery  # noqa: E402  (also puts the repo and tests/ on sys.path)
from gallery import GENERATORS, SETS, crowns, parse_overrides  # noqa: E402
from tree_growth.core import structure  # noqa: E402
from tree_growth.core.pipeline import grow_tree  # noqa: E402

CROWN, WOOD, LARGEST, OTHER, PAPER = (200, 200, 200), (0, 0, 0), (230, 0, 0), (255, 170, 0), 255


def write_png(path, rgb):
    """An 8-bit RGB PNG from an (h, w, 3) uint8 array."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[i].tobytes() for i in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    pathlib.Path(path).write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                                   + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def views(volume, skeleton, scale):
    """(image row, largest bare part's share) of one tree."""
    labels, sizes, inside, origin = structure.bare_parts(volume, skeleton)
    wood = structure.wood_cells(skeleton, inside.shape, origin, volume.voxel_size)
    largest = labels == (int(np.argmax(sizes)) if len(sizes) else -2)
    other = (labels >= 0) & ~largest
    tiles = []
    for axis in (1, 0, 2):  # looking along y (front), x (side), z (top)
        seen = [a.any(axis) for a in (inside, other, largest, wood)]
        img = np.full(seen[0].shape + (3,), PAPER, np.uint8)
        img[seen[0]], img[seen[1]], img[seen[2]] = CROWN, OTHER, LARGEST
        img[seen[3] & ~seen[2]] = WOOD  # a bare part stays red where a branch passes in front of it
        img = np.transpose(img, (1, 0, 2))[::-1]  # rows from the top
        tiles.append(np.kron(img, np.ones((scale, scale, 1), np.uint8)))
    height = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, height - t.shape[0]), (0, 8), (0, 0)), constant_values=PAPER) for t in tiles]
    return np.concatenate(tiles, 1), (float(sizes.max() / inside.sum()) if len(sizes) else 0.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--crowns", default="teapot")
    ap.add_argument("--generators", default=",".join(GENERATORS))
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--scale", type=int, default=2, help="pixels per voxel")
    ap.add_argument("--detail", type=int, default=gallery.RESOLUTION,
                    help="voxels across a crown (the gallery's 96; 128 is the API's and the audit's default)")
    ap.add_argument("--out", default="out/bare_parts.png")
    ap.add_argument("--set", action="append", metavar="GENERATOR.NAME=VALUE",
                    help="a generator parameter, e.g. fractal.children_lambda=1.5 (as gallery.py)")
    args = ap.parse_args(argv)
    overrides = parse_overrides(args.set)
    gallery.RESOLUTION = args.detail  # the gallery's crowns read it when they are built
    rows = []
    for name, volume in crowns(SETS.get(args.crowns, args.crowns).split(",")).items():
        for generator in args.generators.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                skeleton, _ = grow_tree(volume, generator, seed, params=overrides.get(generator))
                row, share = views(volume, skeleton, args.scale)
                print(f"{name} {generator} seed {seed}: largest_bare_part {share:.4f}", flush=True)
                rows.append(row)
    if not rows:
        print("no such crown here", file=sys.stderr)
        return 1
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 8), (0, width - r.shape[1]), (0, 0)), constant_values=PAPER) for r in rows]
    write_png(args.out, np.concatenate(rows, 0))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
