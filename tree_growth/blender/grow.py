"""Grow a tree object from a mesh object in the scene: the one call the UI and CLI share."""
from __future__ import annotations

import bpy

from ..core.pipeline import Timings, grow_tree_from_mesh
from . import tree_object
from .mesh_io import read_world_mesh


def check_crown_object(obj) -> None:
    """Raise ValueError with a message a user understands when ``obj`` cannot be a crown."""
    if obj is None:
        raise ValueError("Select a mesh object to grow the tree into")
    if obj.type != "MESH":
        raise ValueError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh: select a mesh to grow the tree into")


def grow_tree_object(crown, generator="space_colonization", seed=0, params=None, resolution=128,
                     voxel_mode="robust", tip_radius=None, exponent=2.0, sides=8, rings=8,
                     name=None, collection=None, progress=None):
    """Voxelize ``crown`` (world space, modifiers applied), grow, and build a tree object.

    Nothing is added to the scene unless every stage succeeds. Returns (object, info).
    ``progress(fraction)`` is called between stages.
    """
    check_crown_object(crown)
    step = progress or (lambda f: None)
    timings = Timings()
    vertices, triangles = timings.run("read mesh", read_world_mesh, crown)
    step(0.1)
    skeleton, info, _volume = grow_tree_from_mesh(
        vertices, triangles, resolution=resolution, mode=voxel_mode, generator=generator, seed=seed,
        params=params, tip_radius=tip_radius, exponent=exponent, timings=timings)
    step(0.8)
    info["source"] = crown.name
    obj = timings.run("build object", tree_object.build_tree_object, skeleton,
                      name=name or f"{crown.name} tree", collection=collection or crown.users_collection[0],
                      info=info, sides=sides, rings=rings)
    step(1.0)
    info["seconds"] = timings.seconds
    tree_object.store_info(obj, info)
    return obj, info
