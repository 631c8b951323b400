"""The README's structure table: every `core/structure.py` measure, min / median / max over
crowns x seeds, one column per generator, at the defaults.

The crowns are the gallery's (3 m across, 1.5 m above the ground, voxels 96; the real meshes
only when ../shared/meshes is there). Run with the bpy venv (Suzanne and the torus are Blender
primitives):

    .venv/bin/python benchmarks/structure_table.py                       # markdown table
    .venv/bin/python benchmarks/structure_table.py --seeds 0,1 --crowns ellipsoid,cone
    .venv/bin/python benchmarks/structure_table.py --crowns unseen   # shapes nobody tuned on
    .venv/bin/python benchmarks/structure_table.py --crowns novel    # artists' kinds (tests/novel_crowns.py)
    .venv/bin/python benchmarks/structure_table.py --crowns novel2   # a second such set, made in session 6
    .venv/bin/python benchmarks/structure_table.py --crowns novel3   # a third (session 7): letters, helix, 30 m, far off
    .venv/bin/python benchmarks/structure_table.py --crowns novel4   # a fourth (session 8): bolt, bowl, cascade, tunnel
    .venv/bin/python benchmarks/structure_table.py --crowns novel5   # narrow parts (session 9): kettle, mouse, table
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from gallery import GENERATORS, SETS, crowns  # noqa: E402  (also puts the repo and tests/ on sys.path)
from tree_growth.core import structure  # noqa: E402
from tree_growth.core.pipeline import grow_tree  # noqa: E402

CROWNS = "ellipsoid,tall,flat,cone,torus,suzanne,cow,bunny,teapot"

#: measure -> (label, format); the order of the table's rows
ROWS = {
    "nodes": ("nodes", "{:.0f}"),
    "crown_fill": ("crown fill", "{:.2f}"),
    "largest_bare_part": ("largest bare part (share of the crown no branch comes near)", "{:.4f}"),
    "inside_fraction": ("crown length inside the crown", "{:.2f}"),
    "limb_through_limb": ("thick length through another limb", "{:.2f}"),
    "coil_fraction": ("branch length coiled back", "{:.2f}"),
    "limb_swing": ("thick limb's turn seen from above, degrees", "{:.0f}"),
    "trunk_taper": ("trunk taper (base / first fork)", "{:.2f}"),
    "trunk_lean": ("trunk lean, degrees", "{:.1f}"),
    "fork_angle_median": ("median lateral angle at forks, degrees", "{:.0f}"),
    "trunk_fork_children": ("limbs at the trunk's first fork", "{:.0f}"),
}


def measure_all(volumes, generators, seeds, per_tree=None):
    """{generator: {measure: [values over crowns x seeds]}} and the seconds it took; ``per_tree``
    (a list) gets one {crown, generator, seed, measures...} row a tree."""
    table = {g: {} for g in generators}
    start = time.perf_counter()
    for crown, volume in volumes.items():
        for generator in generators:
            for seed in seeds:
                skeleton, _ = grow_tree(volume, generator, seed)
                values = structure.measure(volume, skeleton)
                values["trunk_lean"] = structure.trunk_lean(skeleton)
                if per_tree is not None:
                    per_tree.append(dict(crown=crown, generator=generator, seed=seed,
                                         **{k: float(v) for k, v in values.items()}))
                for key, value in values.items():
                    table[generator].setdefault(key, []).append(float(value))
    return table, time.perf_counter() - start


def markdown(table, generators):
    keys = [k for k in ROWS if k in table[generators[0]]]
    keys += [k for k in table[generators[0]] if k not in ROWS]  # measures added later still show
    lines = ["| measure | " + " | ".join(g.replace("_", " ") for g in generators) + " |",
             "|---|" + "---|" * len(generators)]
    for key in keys:
        label, fmt = ROWS.get(key, (key.replace("_", " "), "{:.2f}"))
        cells = []
        for g in generators:
            v = np.asarray(table[g][key])
            v = v[np.isfinite(v)]
            cells.append(" / ".join(fmt.format(x) for x in (v.min(), np.median(v), v.max())) if len(v) else "-")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--crowns", default=CROWNS)
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--generators", default=",".join(GENERATORS))
    ap.add_argument("--per-tree", help="also write every tree's measures to this JSON file (before/after)")
    args = ap.parse_args(argv)
    volumes = crowns(SETS.get(args.crowns, args.crowns).split(","))
    generators = args.generators.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = [] if args.per_tree else None
    table, seconds = measure_all(volumes, generators, seeds, rows)
    if args.per_tree:
        pathlib.Path(args.per_tree).write_text(json.dumps(rows, indent=0))
    print(f"{len(volumes)} crowns ({', '.join(volumes)}) x seeds {args.seeds}; min / median / max "
          f"({seconds:.0f} s)\n")
    print(markdown(table, generators))
    return 0


if __name__ == "__main__":
    sys.exit(main())
