"""Grow a tree object from a ``GrowRequest``: the one call the operators, the CLI and batch share.

The work is split so a modal operator can run the heavy middle off Blender's main thread:
``read_crown`` (bpy, main thread) -> ``core.pipeline.grow_request`` (no bpy, any thread) ->
``build_tree`` (bpy, main thread). ``grow_tree_object`` runs the three in a row.
"""
from __future__ import annotations

import dataclasses

import bpy

from ..core.errors import TreeGrowthError
from ..core.pipeline import Timings, check_mesh_budget, grow_request, look_for_crown
from ..core.settings import GrowRequest
from . import geometry_nodes, tree_object
from .mesh_io import read_world_mesh


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


def check_crown_object(obj) -> None:
    """Raise TreeGrowthError with a message a user understands when ``obj`` cannot be a crown."""
    if obj is None:
        raise TreeGrowthError("Select a mesh object to grow the tree into (or pick a mesh-free crown shape)")
    if obj.type != "MESH":
        kind = obj.type.lower()
        raise TreeGrowthError(f"'{obj.name}' is {_article(kind)} {kind}, not a mesh: select a mesh to grow "
                              f"the tree into")
    if tree_object.is_tree(obj):
        raise TreeGrowthError(f"'{obj.name}' is a tree: select the crown mesh to grow another tree into it")


def read_crown(request: GrowRequest, crown=None):
    """The crown's world-space (vertices, triangles) for a mesh crown; None for a mesh-free one."""
    if request.crown.shape != "mesh":
        return None
    check_crown_object(crown)
    try:
        return read_world_mesh(crown)
    except TreeGrowthError:
        raise
    except ValueError as exc:  # mesh_io's own refusals (no faces, ...) are the user's mesh, not a bug
        raise TreeGrowthError(str(exc)) from None


def _custom_leaf_counts(tree):
    """The per-leaf (vertices, triangles, corners) bound of ``tree``'s own Leaf Object or
    Leaf Collection, for the mesh budget; {} when it uses the built-in leaf."""
    if tree is None:
        return {}
    sources = [geometry_nodes.get_look(tree, "leaf_object")]
    collection = geometry_nodes.get_look(tree, "leaf_collection")
    if collection is not None:
        sources += list(collection.all_objects)
    meshes = [o.data for o in sources if o is not None and o.type == "MESH"]
    if not meshes:
        return {}
    return {"leaf_vertices": max(len(m.vertices) for m in meshes),
            "leaf_triangles": max(len(m.loops) - 2 * len(m.polygons) for m in meshes),
            "leaf_corners": max(len(m.loops) for m in meshes)}


def build_tree(skeleton, info, request: GrowRequest, crown=None, name=None, collection=None, replace=None):
    """The tree object for a grown skeleton (a new one, or ``replace``'s geometry swapped in place)."""
    extent = (info or {}).get("crown_extent")
    check_mesh_budget(request, skeleton, crown_extent=extent, **_custom_leaf_counts(replace))
    if replace is not None:
        tree_object.replace_skeleton(replace, skeleton, info=info)
        look = look_for_crown(request.look, extent)  # a new tree object works its leaves out itself
        geometry_nodes.set_look(replace, **dataclasses.asdict(look))  # the look may have changed too
        return replace
    if collection is None:
        collection = crown.users_collection[0] if crown is not None and crown.users_collection \
            else bpy.context.scene.collection
    name = name or (f"{crown.name} tree" if crown is not None else "Tree")
    return tree_object.build_tree_object(skeleton, name=name, collection=collection, info=info,
                                         look=request.look)


def grow_tree_object(request=None, crown=None, name=None, collection=None, progress=None, replace=None,
                     **legacy):
    """Grow ``request`` (into ``crown``, a mesh object, when its crown shape is "mesh") and build a
    tree object. Nothing is added to the scene unless every stage succeeds. Returns (object, info).

    The keyword form of before (``grow_tree_object(crown, generator=..., resolution=...)``) still works.
    """
    if not isinstance(request, GrowRequest):
        crown, request = request if crown is None else crown, _legacy_request(**legacy)
    elif legacy:
        raise TreeGrowthError(f"unknown setting(s) {', '.join(sorted(legacy))}: put them in the GrowRequest")
    timings = Timings()
    mesh = timings.run("read mesh", read_crown, request, crown)
    skeleton, info, _volume = grow_request(request, mesh=mesh, timings=timings, progress=progress)
    info["source"] = crown.name if crown is not None and mesh is not None else ""
    obj = timings.run("build object", build_tree, skeleton, info, request, crown if mesh is not None else None,
                      name, collection, replace)
    info["seconds"] = timings.seconds
    tree_object.store_info(obj, info)
    return obj, info


def _legacy_request(generator="space_colonization", seed=0, params=None, resolution=128, voxel_mode="robust",
                    tip_radius=None, exponent=2.0, sides=8, rings=8):
    return GrowRequest.build(generator=generator, seed=seed, params=params,
                             voxels={"resolution": resolution, "mode": voxel_mode},
                             radii={"tip_radius": float(tip_radius or 0.0), "exponent": exponent},
                             look={"sides": sides, "rings": rings})
