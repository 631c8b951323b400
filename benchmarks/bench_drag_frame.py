"""One drag frame: the GPU frame path against Blender rebuilding the tube mesh.

    .venv/bin/python benchmarks/bench_drag_frame.py [--sizes 1000 10000 100000] [--frames 30] [--json]

Random trees (as bench_forces.py: each node's parent uniform among the earlier nodes, da
Vinci radii, relabelled depth first), built as tree objects at full detail (8 sides x 8
rings), five tips pulled so every branch on their paths moves.

- ``frame_ms``: the new frame's CPU cost: solver step + per-branch transform kernel +
  transform texture upload (the draw submission is inside ``draw_ms``: see below).
- ``draw_ms``: drawing the skinned batch into a 1280 x 720 offscreen target and waiting
  for it (reading one pixel back). This machine's GPU is Mesa llvmpipe, which rasterizes
  on the CPU, so this is reported, not judged.
- ``rebuild_ms``: what the tool did before: solver step + ``tree_object.set_pose`` +
  depsgraph update (Blender re-evaluates the geometry nodes and rebuilds the mesh).
- ``capture_ms``: once per drag start (and after X / C / R): reading the evaluated mesh
  (``drag_draw.evaluated_mesh`` + ``read_mesh``: positions, corners, faces, materials,
  ``tg_node``, ``tg_radius``; triangles and normals by numba kernels), each vertex's
  segment (``segment_of_vertex``) and the GPU batch upload, on an evaluated tree; once
  when the tool starts and again after a thickness change (in brackets). One sample each.
- ``eval_ms``: what Blender itself spends re-evaluating the tree's geometry nodes after a
  thickness change (X / C), before a capture can read it; the viewport pays it anyway.

Medians over ``--frames`` frames after two warm-up frames. Targets (issue 15): frame
<= 16.7 ms at 10k branches and >= 10x faster than the rebuild; <= 33 ms at 100k.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))

import bpy  # noqa: E402

from bench_forces import depth_first, random_tree  # noqa: E402
from tree_growth.blender import drag_draw, geometry_nodes, tree_object  # noqa: E402
from tree_growth.blender.picking import ViewProjection  # noqa: E402
from tree_growth.core import ForceSolver  # noqa: E402

DT = 1.0 / 60.0
WIDTH, HEIGHT = 1280, 720
TARGETS = {10_000: 16.7, 100_000: 33.0}


#: the leaves a 3 m crown gets automatically, fixed: these random trees were grown in no crown,
#: and the figures stay comparable with the earlier runs
FIXED_LEAVES = {"leaf_size": 0.12, "leaf_density": 40.0}

def gpu_warm_up():
    """Blender creates its headless GPU context on the first render (see NOTES.md)."""
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = 4
    cam = bpy.data.objects.new("warmup", bpy.data.cameras.new("warmup"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.ops.render.render()
    bpy.data.objects.remove(cam)


def pulled_solver(skel):
    solver = ForceSolver(skel)
    leaves = np.flatnonzero(np.bincount(skel.parents[1:], minlength=len(skel)) == 0)
    extent = float(np.ptp(skel.positions, axis=0).max())
    for k, tip in enumerate(leaves[:: max(1, len(leaves) // 5)][:5]):
        solver.apply_force(tip, extent * 0.3 * np.array([np.cos(k), np.sin(k), 0.2]))
    return solver


def framing_view(positions):
    low, high = positions.min(0), positions.max(0)
    centre, size = 0.5 * (low + high), float(np.linalg.norm(high - low))
    return ViewProjection.look_at(eye=centre + np.array([0.0, -1.6 * size, 0.2 * size]), target=centre,
                                  fov=0.7, width=WIDTH, height=HEIGHT, near=0.01 * size, far=10 * size)


def capture_batch(obj, skel, radii):
    """The tool's capture (TreeDragTool._capture without the cursor): (SkinnedTree, seconds)."""
    t0 = time.perf_counter()
    with drag_draw.evaluated_mesh(obj) as mesh:
        arrays = drag_draw.read_mesh(mesh)
    skinned = drag_draw.SkinnedTree(arrays, skel.positions, skel.parents, radii)
    seconds = time.perf_counter() - t0
    skinned.arrays = arrays
    return skinned, seconds


def median_ms(samples):
    return 1e3 * float(np.median(samples))


def measure(branches, frames, seed=0):
    import gpu
    skel = depth_first(random_tree(branches, seed))
    obj = tree_object.build_tree_object(skel, name=f"Tree{branches}", sides=8, rings=8, look=FIXED_LEAVES)
    bpy.context.view_layer.update()

    radii = ForceSolver(skel).radii * geometry_nodes.get_tube_input(obj, "Thickness")
    skinned, capture = capture_batch(obj, skel, radii)
    arrays = skinned.arrays
    # X / C: the thickness changes, Blender re-evaluates the tree, the tool captures again
    geometry_nodes.set_tube_inputs(obj, thickness=geometry_nodes.get_tube_input(obj, "Thickness") * 1.25)
    t0 = time.perf_counter()
    bpy.context.view_layer.update()
    evaluate = time.perf_counter() - t0
    skinned.free()
    skinned, recapture = capture_batch(obj, skel, radii * 1.25)

    view = framing_view(skel.positions)
    offscreen = gpu.types.GPUOffScreen(WIDTH, HEIGHT)
    pixel = gpu.types.Buffer("UBYTE", 4)
    light = drag_draw.view_light(view)

    solver = pulled_solver(skel)
    frame, step, draw = [], [], []
    for i in range(frames + 2):
        t0 = time.perf_counter()
        solver.step(DT)
        t1 = time.perf_counter()
        skinned.update(solver.positions)
        t2 = time.perf_counter()
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            skinned.draw(view.matrix, light)
            fb.read_color(WIDTH // 2, HEIGHT // 2, 1, 1, 4, 0, "UBYTE", data=pixel)
        t3 = time.perf_counter()
        if i >= 2:
            frame.append(t2 - t0)
            step.append(t1 - t0)
            draw.append(t3 - t2)
    offscreen.free()
    skinned.free()

    solver = pulled_solver(skel)
    rebuild = []
    for i in range(max(3, frames // 3) + 2):
        t0 = time.perf_counter()
        solver.step(DT)
        tree_object.set_pose(obj, solver.positions, solver.parents)
        bpy.context.view_layer.update()
        if i >= 2:
            rebuild.append(time.perf_counter() - t0)
    bpy.data.objects.remove(obj)
    return {"branches": branches, "frame_ms": round(median_ms(frame), 3), "draw_ms": round(median_ms(draw), 2),
            "rebuild_ms": round(median_ms(rebuild), 2), "step_ms": round(median_ms(step), 3),
            "capture_ms": round(1e3 * capture, 1), "recapture_ms": round(1e3 * recapture, 1),
            "eval_ms": round(1e3 * evaluate, 1),
            "vertices": arrays.vertices.shape[0],
            "triangles": arrays.triangles.shape[0]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--json", action="store_true", help="one JSON object per size")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    gpu_warm_up()
    t0 = time.perf_counter()
    measure(200, 3)  # load the kernels (numba's cache) and build the shaders
    first = time.perf_counter() - t0
    if not args.json:
        print(f"warm-up (200 branches, kernels loaded from numba's cache or compiled): {first:.1f} s")
        print("| branches | vertices | frame ms (step) | draw ms | rebuild ms | speed-up | capture ms (after X) "
              "| eval ms | target |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for branches in args.sizes:
        row = measure(branches, args.frames)
        if args.json:
            print(json.dumps({k: row[k] for k in ("branches", "frame_ms", "draw_ms", "rebuild_ms", "capture_ms")}),
                  flush=True)
            continue
        target = TARGETS.get(branches)
        verdict = "-" if target is None else f"<= {target} ms: {'met' if row['frame_ms'] <= target else 'MISSED'}"
        print(f"| {branches:,} | {row['vertices']:,} | {row['frame_ms']:.2f} ({row['step_ms']:.2f}) | "
              f"{row['draw_ms']:.1f} | {row['rebuild_ms']:.1f} | {row['rebuild_ms'] / row['frame_ms']:.0f}x | "
              f"{row['capture_ms']:.0f} ({row['recapture_ms']:.0f}) | {row['eval_ms']:.0f} | {verdict} |", flush=True)


if __name__ == "__main__":
    main()
