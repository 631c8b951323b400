"""Apply the tree to a real mesh object, and export through Blender's own exporters.

The tree object is a mesh whose geometry-nodes modifier builds the bark and leaves, so
Blender's stock File > Export sees it: FBX, OBJ and USD apply modifiers by default. glTF
does not ("Apply Modifiers" is off), but its File > Export dialog starts from the settings
remembered in the scene (``scene["glTF2ExportSettings"]``, the dialog's "Remember Export
Settings"); building a tree turns "Apply Modifiers" on there, so exporting a tree from
the menu writes its bark and leaves with no extra step.
"""
from __future__ import annotations

import os

import bpy
import numpy as np

from ..core.errors import TreeGrowthError
from . import compat, tree_object

GLTF_SETTINGS_KEY = "glTF2ExportSettings"  # the glTF exporter's own remembered settings

#: per-vertex attributes exporters should carry; glTF wants custom ones named "_..."
VERTEX_ATTRIBUTES = ("tg_depth", "tg_radius", "tg_node")


def apply_modifiers_on_gltf_export(scene) -> None:
    """Make File > Export > glTF start with "Apply Modifiers" on in this scene (the user's
    other remembered glTF settings are kept)."""
    settings = scene.get(GLTF_SETTINGS_KEY)
    if settings is None:
        scene[GLTF_SETTINGS_KEY] = {"export_apply": True}
    elif not settings.get("export_apply", False):
        settings["export_apply"] = True


def apply_to_mesh(obj, name=None, collection=None) -> bpy.types.Object:
    """A new mesh object holding the tree's evaluated bark and leaves (the tree is kept)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    with tree_object.tube_mesh(obj, depsgraph):
        pass  # raises a clear message when there is nothing to apply
    # a real mesh in the file, with UVs, attributes and materials
    mesh = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph), preserve_all_data_layers=True,
                                           depsgraph=depsgraph)
    compat.make_first_uv_map_active(mesh)
    mesh.name = name or f"{obj.name} mesh"
    mesh_obj = bpy.data.objects.new(mesh.name, mesh)
    mesh_obj.matrix_world = obj.matrix_world.copy()
    (collection or bpy.context.scene.collection).objects.link(mesh_obj)
    return mesh_obj


def _gltf_attributes(mesh):
    """Float copies of our vertex attributes under glTF's application-specific names
    (``_TG_DEPTH``...): the exporter only writes attributes starting with "_"."""
    count = len(mesh.vertices)
    for name in VERTEX_ATTRIBUTES:
        source = mesh.attributes.get(name)
        if source is None or source.domain != "POINT":
            continue
        values = np.empty(count, np.float32 if source.data_type == "FLOAT" else np.int32)
        source.data.foreach_get("value", values)
        target = mesh.attributes.new("_" + name, "FLOAT", "POINT")
        target.data.foreach_set("value", values.astype(np.float32))


def _export_selected(path, mesh):
    ext = os.path.splitext(path)[1].lower()
    if ext in (".glb", ".gltf"):
        _gltf_attributes(mesh)
        bpy.ops.export_scene.gltf(filepath=path, use_selection=True, export_attributes=True,
                                  export_format="GLB" if ext == ".glb" else "GLTF_SEPARATE")
    elif ext == ".obj":
        bpy.ops.wm.obj_export(filepath=path, export_selected_objects=True)
    elif ext == ".fbx":
        bpy.ops.export_scene.fbx(filepath=path, use_selection=True)
    elif ext in (".usd", ".usda", ".usdc", ".usdz"):
        bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True)
    else:
        raise TreeGrowthError(f"cannot export {ext!r}: use .glb, .gltf, .obj, .fbx or .usd")


def export_tree(obj, path) -> str:
    """Write the tree's tube mesh to ``path``; the format follows the file extension
    (.glb / .gltf, .obj, .fbx, .usd / .usda / .usdc / .usdz). The UV map, the bark
    material and (glTF: as ``_TG_DEPTH``, ``_TG_RADIUS``, ``_TG_NODE``) the per-vertex
    attributes go along."""
    path = os.path.abspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".glb", ".gltf", ".obj", ".fbx", ".usd", ".usda", ".usdc", ".usdz"):
        raise TreeGrowthError(f"cannot export {ext!r}: use .glb, .gltf, .obj, .fbx or .usd")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    view_layer = bpy.context.view_layer
    selected = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    mesh_obj = apply_to_mesh(obj)
    try:
        for o in selected:
            o.select_set(False)
        mesh_obj.select_set(True)
        view_layer.objects.active = mesh_obj
        _export_selected(path, mesh_obj.data)
    finally:
        mesh = mesh_obj.data
        bpy.data.objects.remove(mesh_obj)
        bpy.data.meshes.remove(mesh)
        view_layer.update()  # else the view layer still lists the removed object (as None)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
    return path
