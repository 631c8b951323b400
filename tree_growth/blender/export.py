"""Apply the tube mesh to a real mesh object, and export through Blender's own exporters."""
from __future__ import annotations

import os

import bpy

from . import tree_object


def apply_to_mesh(obj, name=None, collection=None) -> bpy.types.Object:
    """A new mesh object holding the tree's evaluated tube mesh (the tree is kept)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(_evaluated_instance(obj, depsgraph))
    mesh.name = name or f"{obj.name} mesh"
    mesh_obj = bpy.data.objects.new(mesh.name, mesh)
    mesh_obj.matrix_world = obj.matrix_world.copy()
    (collection or bpy.context.scene.collection).objects.link(mesh_obj)
    return mesh_obj


def _evaluated_instance(obj, depsgraph):
    for inst in depsgraph.object_instances:
        if inst.is_instance and inst.parent is not None and inst.parent.original == obj \
                and inst.object.type == "MESH":
            return inst.object
    raise ValueError(f"{obj.name!r} has no evaluated tube mesh")


def _export_selected(path):
    ext = os.path.splitext(path)[1].lower()
    if ext in (".glb", ".gltf"):
        bpy.ops.export_scene.gltf(filepath=path, use_selection=True,
                                  export_format="GLB" if ext == ".glb" else "GLTF_SEPARATE")
    elif ext == ".obj":
        bpy.ops.wm.obj_export(filepath=path, export_selected_objects=True)
    elif ext == ".fbx":
        bpy.ops.export_scene.fbx(filepath=path, use_selection=True)
    elif ext in (".usd", ".usda", ".usdc", ".usdz"):
        bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True)
    else:
        raise ValueError(f"cannot export {ext!r}: use .glb, .gltf, .obj, .fbx or .usd")


def export_tree(obj, path) -> str:
    """Write the tree's tube mesh to ``path``; the format follows the file extension."""
    path = os.path.abspath(path)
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
        _export_selected(path)
    finally:
        mesh = mesh_obj.data
        bpy.data.objects.remove(mesh_obj)
        bpy.data.meshes.remove(mesh)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
    return path
