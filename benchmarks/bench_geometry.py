"""Tree geometry: build the tree object and evaluate its bark and leaves (issue 13).

    .venv/bin/python benchmarks/bench_geometry.py [--runs 5] [--sizes 1000,10000,50000,100000]

Two kinds of synthetic tree per branch count: "limbs", limbs of about 8 nodes forking off
each other (the shape the generators grow: a 6k-node space-colonization tree has about
8.5 nodes per tip), and "binary", every node forks in two (half the nodes are tips, so
one chain per two nodes: the worst case for the chain layout). For each: seconds to build
the object (chain layout, per-vertex attributes, ``foreach_set``, the modifier), seconds
for Blender to evaluate bark + leaves at the default look, bark triangles per skeleton
node at each level of detail, the leaves, and mesh pieces (chains) per tree. "ours" is
the numba chain layout + attributes + the transfers, replayed on the built object's mesh.
Warm (one untimed run first), medians of ``--runs``.
Target: 50k branches built + evaluated with leaves <= 1.5 s.

``--own`` measures the generators' own trees instead: bark triangles per node at the default
detail, leaves off, on six crowns x three generators at seed 0 plus the teapot's fractal (the
README's figure; the real meshes' trees are left out when the meshes are absent).
"""
import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import bpy  # noqa: E402

from tree_growth.core import chains  # noqa: E402
from tree_growth.core.radii import assign_radii  # noqa: E402
from tree_growth.core.skeleton import Skeleton  # noqa: E402
from tree_growth.blender import geometry_nodes, materials, tree_object  # noqa: E402

TARGET = (50_000, 1.5)


#: the leaves a 3 m crown gets automatically, fixed: these random trees were grown in no crown,
#: and the figures stay comparable with the earlier runs
FIXED_LEAVES = {"leaf_size": 0.12, "leaf_density": 40.0}

def _grow_positions(parents, rng, spread):
    """Positions for a parents-first tree: each node one step from its parent, the step
    turned a little from the parent's direction (more where a new limb starts)."""
    n = len(parents)
    positions = np.zeros((n, 3))
    direction = np.zeros((n, 3))
    direction[0] = (0, 0, 1)
    depth = np.zeros(n, np.int32)
    starts = np.zeros(n, bool)
    first_child = np.full(n, -1)
    for i in range(1, n):  # benchmark data only: a plain loop is fine here
        p = parents[i]
        starts[i] = first_child[p] >= 0
        if first_child[p] < 0:
            first_child[p] = i
        depth[i] = depth[p] + int(starts[i])
        turn = rng.normal(0.0, spread if starts[i] else 0.15, 3)
        d = direction[p] + turn + (0, 0, 0.15)
        direction[i] = d / np.linalg.norm(d)
        positions[i] = positions[p] + direction[i] * 0.12 * 0.9 ** depth[i]
    return positions


def limb_tree(branches, seed=0, limb=8):
    """Limbs of about ``limb`` nodes, each starting at a random node of the tree so far."""
    rng = np.random.default_rng(seed)
    n = branches + 1
    parents = np.empty(n, np.int32)
    parents[0] = -1
    i = 1
    while i < n:
        length = min(int(rng.integers(limb // 2, limb * 3 // 2 + 1)), n - i)
        parents[i] = rng.integers(0, i) if i > 1 else 0
        parents[i + 1:i + length] = np.arange(i, i + length - 1)
        i += length
    return assign_radii(Skeleton(_grow_positions(parents, rng, 0.9), parents), tip_radius=0.004)


def binary_tree(branches, seed=0):
    """Node i's parent is (i - 1) // 2: every inner node forks in two."""
    rng = np.random.default_rng(seed)
    n = branches + 1
    parents = np.concatenate([[-1], (np.arange(1, n) - 1) // 2]).astype(np.int32)
    return assign_radii(Skeleton(_grow_positions(parents, rng, 0.7), parents), tip_radius=0.004)


def _our_share(skeleton, obj):
    """The numba work and the transfers of one build, replayed into the built mesh."""
    mesh = obj.data
    t0 = time.perf_counter()
    local = Skeleton(skeleton.positions - skeleton.positions[0], skeleton.parents, skeleton.radii,
                     skeleton.depth, validate=False)
    layout = chains.chain_layout(local.parents, local.radii, positions=local.positions)
    attrs = chains.chain_attributes(local, layout)
    mesh.vertices.foreach_set("co", attrs["points"].astype(np.float32).ravel())
    mesh.edges.foreach_set("vertices", layout.edges.ravel())
    for name in ("tg_node", "tg_parent", "tg_depth"):
        mesh.attributes[name].data.foreach_set("value", layout.node)
    for name, key in (("tg_radius", "radius"), ("tg_length", "length"), ("tg_v", "bark_v"),
                      ("tg_base", "base"), ("tg_twig", "twig"), ("tg_keep", "keep"), ("tg_node_radius", "radius")):
        mesh.attributes[name].data.foreach_set("value", attrs[key].astype(np.float32))
    mesh.attributes["tg_rest"].data.foreach_set("vector", attrs["points"].astype(np.float32).ravel())
    return time.perf_counter() - t0


def _counts(obj):
    """(bark triangles, leaves) of the evaluated tree."""
    mesh = tree_object.evaluated_tube_mesh(obj)
    mesh.calc_loop_triangles()
    index = np.empty(len(mesh.loop_triangles), np.int32)
    mesh.loop_triangles.foreach_get("material_index", index)
    names = [m.name if m else "" for m in mesh.materials]
    leaf = names.index(materials.LEAF_NAME) if materials.LEAF_NAME in names else -1
    leaf_triangles = int((index == leaf).sum())
    return len(index) - leaf_triangles, leaf_triangles // 8  # the built-in leaf has 8 triangles


def _remove(obj):
    mesh = obj.data
    bpy.data.objects.remove(obj)
    bpy.data.meshes.remove(mesh)


def measure(skeleton, runs):
    build, evaluate, share = [], [], []
    for run in range(runs + 1):  # the first run warms up and is not counted
        t0 = time.perf_counter()
        obj = tree_object.build_tree_object(skeleton, look=FIXED_LEAVES)
        t1 = time.perf_counter()
        bpy.context.view_layer.update()  # Blender evaluates bark and leaves here
        t2 = time.perf_counter()
        if run:
            build.append(t1 - t0)
            evaluate.append(t2 - t1)
            share.append(_our_share(skeleton, obj))
        if run < runs:
            _remove(obj)
    bark, leaves = _counts(obj)
    lod = {}
    geometry_nodes.set_look(obj, leaves=False)
    for level in ("high", "medium", "low"):
        geometry_nodes.set_look(obj, detail=level)
        lod[level] = _counts(obj)[0]
    chain_count = chains.chain_layout(skeleton.parents, skeleton.radii).chain_count
    _remove(obj)
    return [statistics.median(x) for x in (build, evaluate, share)] + [bark, leaves, lod, chain_count]


#: the trees of ``--own``: (crown, generator), seed 0
OWN_CROWNS = ("ellipsoid", "cone", "flat", "funnel", "cross", "suzanne")
OWN_EXTRA = (("teapot", "fractal"),)


def own_trees():
    """Bark triangles per node of the generators' own trees (default detail, leaves off)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import gallery
    from tree_growth.core.pipeline import grow_tree
    pairs = [(c, g) for c in OWN_CROWNS for g in gallery.GENERATORS] + list(OWN_EXTRA)
    volumes = gallery.crowns(sorted({c for c, _ in pairs}))
    print("| crown | generator | nodes | bark tris / node |")
    print("|---|---|---:|---:|")
    rates, triangles, nodes = [], 0, 0
    for crown, generator in pairs:
        if crown not in volumes:
            continue
        skeleton, _ = grow_tree(volumes[crown], generator, 0)
        obj = tree_object.build_tree_object(skeleton)
        geometry_nodes.set_look(obj, leaves=False)
        bark = _counts(obj)[0]
        rates.append(bark / len(skeleton))
        triangles, nodes = triangles + bark, nodes + len(skeleton)
        print(f"| {crown} | {generator} | {len(skeleton):,} | {rates[-1]:.1f} |")
        _remove(obj)
    print(f"\n{len(rates)} trees: {triangles / nodes:.1f} bark triangles a node over all their nodes "
          f"(per tree: median {statistics.median(rates):.1f}, {min(rates):.1f} - {max(rates):.1f})")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--sizes", default="1000,10000,50000,100000")
    parser.add_argument("--kinds", default="limbs,binary")
    parser.add_argument("--own", action="store_true", help="the generators' own trees' triangles instead")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if args.own:
        return own_trees()
    print("| tree | branches | build s | evaluate s | build + evaluate s | ours ms | bark tris / node "
          "(high / medium / low) | leaves | mesh pieces (chains) |")
    print("|---|---:|---:|---:|---:|---:|---|---:|---:|")
    makers = {"limbs": limb_tree, "binary": binary_tree}
    for kind in args.kinds.split(","):
        for size in (int(s) for s in args.sizes.split(",")):
            skeleton = makers[kind](size)
            build, evaluate, share, bark, leaves, lod, pieces = measure(skeleton, args.runs)
            n = len(skeleton)
            target = f" (target {TARGET[1]})" if size == TARGET[0] else ""
            print(f"| {kind} | {size:,} | {build:.3f} | {evaluate:.3f} | {build + evaluate:.3f}{target} | "
                  f"{share * 1e3:.1f} | {lod['high'] / n:.1f} / {lod['medium'] / n:.1f} / {lod['low'] / n:.1f} | "
                  f"{leaves:,} | {pieces:,} |")


if __name__ == "__main__":
    main()
