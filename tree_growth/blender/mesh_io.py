"""Blender mesh -> (vertices, triangles) arrays for the core voxelizer.

The evaluated mesh is read (modifiers applied) and moved to world space in numpy;
everything crosses the bpy boundary with ``foreach_get``, never a Python loop per vertex.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..core.errors import TreeGrowthError


def _article(word: str) -> str:
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word.replace('_', ' ')}"


def read_world_mesh(obj, depsgraph=None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float64 (n, 3) in world space, triangles int32 (m, 3)) of ``obj``.

    ``depsgraph`` defaults to the context's evaluated one. The temporary evaluated mesh
    is freed before returning, also when reading fails.
    """
    if obj is None or getattr(obj, "type", None) != "MESH":
        kind = "nothing" if obj is None else f"{obj.name!r} is {_article(obj.type.lower())}"
        raise TreeGrowthError(f"select a mesh object to use as the crown shape ({kind})")
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        n_tris = len(mesh.loop_triangles)
        if n_tris == 0:
            raise TreeGrowthError(f"the mesh {obj.name!r} has no faces: nothing encloses a volume")
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tris = np.empty(n_tris * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
        matrix = np.array(evaluated.matrix_world, dtype=np.float64)
    finally:
        evaluated.to_mesh_clear()
    local = co.reshape(-1, 3).astype(np.float64)
    world = local @ matrix[:3, :3].T + matrix[:3, 3]
    return world, tris.reshape(-1, 3)
