"""Tree geometry: building the tree object and evaluating its tube mesh (issue 5).

    .venv/bin/python benchmarks/bench_geometry.py [--runs 5] [--sizes 1000,10000,50000,100000]

For each branch count: seconds to build the object (``build_tree_object``: Bézier control
points, radii, bark v, all attributes in through ``foreach_set``), seconds for Blender to
evaluate its 8 x 8 tube mesh, the vertex count, and our own share of the build (the numpy
/ numba preparation plus the ``foreach_set`` / ``foreach_get`` transfers, i.e. without Blender's datablock
creation and evaluation). Side by side: the same curves through a bare Curve to Mesh
group (no ring alignment, UVs or material). Warm (one untimed run first), medians of
``--runs``.
Targets: 50k built + evaluated <= 1 s, 100k <= 2 s; our share <= 30 ms at 100k.
"""
import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import bpy  # noqa: E402

from tree_growth.core.branch_curves import branch_beziers, branch_point_radii  # noqa: E402
from tree_growth.core.radii import assign_radii  # noqa: E402
from tree_growth.core.skeleton import Skeleton  # noqa: E402
from tree_growth.blender import geometry_nodes, tree_object  # noqa: E402

TARGETS = {50_000: 1.0, 100_000: 2.0}
SHARE_TARGET = (100_000, 0.030)


def binary_tree(branches, seed=0):
    """A random binary tree with ``branches`` branches: node i's parent is (i-1)//2, each
    branch rises and leans out, shorter with depth. Built level by level (no node loop)."""
    rng = np.random.default_rng(seed)
    n = branches + 1
    parents = np.concatenate([[-1], (np.arange(1, n) - 1) // 2]).astype(np.int32)
    depth = np.floor(np.log2(np.arange(n) + 1)).astype(np.int32)
    step = rng.normal(0.0, 0.5, (n, 3))
    step[:, 2] = np.abs(step[:, 2]) + 0.7
    step *= (0.85 ** depth)[:, None] / np.linalg.norm(step, axis=1)[:, None]
    positions = np.zeros((n, 3))
    for level in range(1, int(depth.max()) + 1):  # one pass per level, vectorised inside
        nodes = np.flatnonzero(depth == level)
        positions[nodes] = positions[parents[nodes]] + step[nodes]
    return assign_radii(Skeleton(positions, parents, depth=depth), tip_radius=0.004)


def _our_share(skeleton, obj):
    """Our arrays and transfers of one build, replayed into the built object's datablock:
    what ``build_tree_object`` prepares and sends, plus the bark v it adds."""
    curves = obj.data
    t0 = time.perf_counter()
    points, left, right = branch_beziers(skeleton.positions, skeleton.parents)
    attrs = curves.attributes
    curves.position_data.foreach_set("vector", points.astype(np.float32).ravel())
    for name, values, field in (("handle_left", left, "vector"), ("handle_right", right, "vector"),
                                ("tg_rest", points, "vector"), ("tg_radius", branch_point_radii(skeleton), "value"),
                                ("tg_node_radius", skeleton.radii[1:], "value")):
        attrs[name].data.foreach_set(field, values.astype(np.float32).ravel())
    for name, values in (("tg_branch", np.arange(1, len(skeleton), dtype=np.int32)),
                         ("tg_parent", skeleton.parents[1:]), ("tg_depth", skeleton.depth[1:])):
        attrs[name].data.foreach_set("value", values)
    geometry_nodes.write_tube_attributes(obj)
    return time.perf_counter() - t0


def bare_tube_group():
    """Side-by-side baseline: only Set Spline Resolution -> Curve to Mesh (caps on), no
    ring alignment, UVs, attribute clean-up or material."""
    group = bpy.data.node_groups.new("bench bare tubes", "GeometryNodeTree")
    geometry_nodes._interface(group)
    b = geometry_nodes._Builder(group)
    inp, out = b.node("NodeGroupInput"), b.node("NodeGroupOutput")
    curve = b.node("GeometryNodeSetSplineResolution", [("Curve", inp.outputs[0]), ("Resolution", inp.outputs["Rings"])])
    profile = b.node("GeometryNodeCurvePrimitiveCircle", [("Resolution", inp.outputs["Sides"])], mode="RADIUS")
    mesh = b.node("GeometryNodeCurveToMesh", [("Curve", curve.outputs[0]), ("Profile Curve", profile.outputs[0]),
                                              ("Scale", b.attribute("tg_radius")), ("Fill Caps", True)])
    b.links.new(mesh.outputs[0], out.inputs[0])
    return group


def _evaluate(obj):
    obj.update_tag()
    t0 = time.perf_counter()
    verts = tree_object.evaluated_mesh_stats(obj)["vertices"]
    return time.perf_counter() - t0, verts


def _remove(obj):
    curves = obj.data
    bpy.data.objects.remove(obj)
    bpy.data.hair_curves.remove(curves)


def measure(skeleton, runs, bare_group):
    build, evaluate, share, bare, verts = [], [], [], [], 0
    for run in range(runs + 1):  # the first run warms up and is not counted
        t0 = time.perf_counter()
        obj = tree_object.build_tree_object(skeleton, sides=8, rings=8)
        t1 = time.perf_counter()
        s = _our_share(skeleton, obj)  # before evaluation: Blender shares nothing with us yet
        seconds, verts = _evaluate(obj)
        modifier = obj.modifiers[geometry_nodes.MODIFIER_NAME]
        modifier.node_group = bare_group
        bare_seconds, _ = _evaluate(obj)
        _remove(obj)
        if run:
            build.append(t1 - t0)
            evaluate.append(seconds)
            share.append(s)
            bare.append(bare_seconds)
    return [statistics.median(x) for x in (build, evaluate, share, bare)] + [verts]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--sizes", default="1000,10000,50000,100000")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    geometry_nodes.tube_group()
    bare = bare_tube_group()
    print("| branches | build s | evaluate 8x8 s | build + evaluate s | target s | vertices | our share ms "
          "| bare Curve to Mesh evaluate s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for size in (int(s) for s in args.sizes.split(",")):
        skeleton = binary_tree(size)
        build, evaluate, share, bare_seconds, verts = measure(skeleton, args.runs, bare)
        target = TARGETS.get(size)
        share_note = f" (target {SHARE_TARGET[1] * 1e3:.0f})" if size == SHARE_TARGET[0] else ""
        print(f"| {size:,} | {build:.3f} | {evaluate:.3f} | {build + evaluate:.3f} | "
              f"{'-' if target is None else f'{target:.1f}'} | {verts:,} | {share * 1e3:.1f}{share_note} "
              f"| {bare_seconds:.3f} |")


if __name__ == "__main__":
    main()
