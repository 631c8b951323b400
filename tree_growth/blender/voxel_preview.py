"""Show a VoxelGrid in the viewport: the inside cell centres as a point cloud (thesis fig. 1).

The object is a vertex-only mesh (written with ``foreach_set``) whose Geometry Nodes
modifier turns the vertices into points of half a voxel's radius, so they are drawn in
object mode. Showing again under the same name replaces the points in place; the user
toggles the preview with the object's visibility.
"""
from __future__ import annotations

import bpy
import numpy as np

PREVIEW_KEY = "tree_growth_voxel_preview"  # marks objects this module owns
_MODIFIER = "Voxel points"


def _points_group(name: str) -> bpy.types.NodeTree:
    group = bpy.data.node_groups.get(name)
    if group is not None and group.bl_idname == "GeometryNodeTree":
        return group
    group = bpy.data.node_groups.new(name, "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    inp = group.nodes.new("NodeGroupInput")
    out = group.nodes.new("NodeGroupOutput")
    to_points = group.nodes.new("GeometryNodeMeshToPoints")
    to_points.name = "Mesh to Points"
    group.links.new(inp.outputs[0], to_points.inputs["Mesh"])
    group.links.new(to_points.outputs["Points"], out.inputs[0])
    return group


def _subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    if len(points) <= max_points:
        return points
    pick = np.random.default_rng(0).choice(len(points), size=max_points, replace=False)
    return points[np.sort(pick)]


def _preview_object(name: str, collection) -> bpy.types.Object:
    """The existing preview called ``name`` with fresh empty mesh data, or a new one."""
    mesh = bpy.data.meshes.new(name)
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.get(PREVIEW_KEY) and obj.type == "MESH":
        old = obj.data
        obj.data = mesh
        if old.users == 0:
            bpy.data.meshes.remove(old)
    else:
        if obj is not None:  # the name is taken by something that is not a preview
            name = name + " preview"
        obj = bpy.data.objects.new(name, mesh)
        obj[PREVIEW_KEY] = True
    if collection is None:
        collection = bpy.context.scene.collection
    if collection not in obj.users_collection:
        collection.objects.link(obj)
    return obj


def show_voxels(volume, name="Crown voxels", collection=None, max_points=200_000) -> bpy.types.Object:
    """A point-cloud preview of ``volume``'s inside cells (at most ``max_points`` of them)."""
    if max_points < 1:
        raise ValueError("max_points must be at least 1")
    if volume.is_empty():
        raise ValueError("the volume is empty: nothing to show")
    # a stride sample of at most 4x the points first (cell_centers of a 4 m crown at detail 512
    # peaks at 2.9 GB), then a random pick from it: the stride alone could show stripes
    centres, _ = volume.inside_sample(4 * int(max_points))
    points = _subsample(centres, int(max_points)).astype(np.float32)
    obj = _preview_object(name, collection)
    mesh = obj.data
    mesh.vertices.add(len(points))
    mesh.vertices.foreach_set("co", points.ravel())
    mesh.update()
    mod = obj.modifiers.get(_MODIFIER) or obj.modifiers.new(_MODIFIER, "NODES")
    mod.node_group = _points_group(f"{name} points")
    mod.node_group.nodes["Mesh to Points"].inputs["Radius"].default_value = 0.5 * volume.voxel_size
    obj.display_type = "SOLID"
    obj.hide_render = True  # a modelling aid, not part of the picture
    return obj
