"""Skeleton <-> tree object: a Curves object (one 2-point Bézier a branch) + tube modifier.

Everything goes through ``foreach_set`` / ``foreach_get`` on flat arrays. The object keeps
the skeleton (current and rest pose, parents, depth, radii) as geometry attributes and
the parameters that made it as a JSON custom property, so a reopened .blend can be read
back into an identical Skeleton, regrown, thickened or dragged.
"""
from __future__ import annotations

import json
from contextlib import contextmanager

import bpy
import numpy as np

from ..core.branch_curves import branch_beziers, branch_point_radii
from ..core.skeleton import Skeleton
from . import geometry_nodes

INFO_KEY = "tg_info"            # JSON: how the tree was made (obj.tree_growth holds its settings)
ROOT_KEY = "tg_root"              # current root position (the root has no branch curve)
ROOT_REST_KEY = "tg_root_rest"
ROOT_RADIUS_KEY = "tg_root_radius"


def is_tree(obj) -> bool:
    return obj is not None and obj.type == "CURVES" and INFO_KEY in obj and ROOT_KEY in obj


def tree_info(obj) -> dict:
    return json.loads(obj[INFO_KEY])


def _set_attr(data, name, kind, domain, values, field="value"):
    attr = data.attributes.get(name) or data.attributes.new(name, kind, domain)
    attr.data.foreach_set(field, values.ravel())


def _get_attr(data, name, dtype, count, width=1, field="value"):
    out = np.empty(count * width, dtype=dtype)
    data.attributes[name].data.foreach_get(field, out)
    return out.reshape(-1, width) if width > 1 else out


def _write_curves(curves, positions, parents):
    points, left, right = branch_beziers(positions, parents)
    curves.position_data.foreach_set("vector", points.astype(np.float32).ravel())
    _set_attr(curves, "handle_left", "FLOAT_VECTOR", "POINT", left.astype(np.float32), "vector")
    _set_attr(curves, "handle_right", "FLOAT_VECTOR", "POINT", right.astype(np.float32), "vector")
    return points


def build_tree_object(skeleton: Skeleton, name="Tree", collection=None, info=None,
                      sides=8, rings=8, thickness=1.0) -> bpy.types.Object:
    """A new tree object in ``collection`` (the scene's by default)."""
    if len(skeleton) < 2:
        raise ValueError("the tree has no branches")
    if not np.all(skeleton.radii > 0):
        raise ValueError("set branch radii (core.assign_radii) before building the tree object")
    nb = len(skeleton) - 1
    curves = bpy.data.hair_curves.new(name)
    curves.add_curves([2] * nb)
    curves.set_types(type="BEZIER")
    points = _write_curves(curves, skeleton.positions, skeleton.parents)
    _set_attr(curves, "tg_rest", "FLOAT_VECTOR", "POINT", points.astype(np.float32), "vector")
    _set_attr(curves, "tg_radius", "FLOAT", "POINT", branch_point_radii(skeleton).astype(np.float32))
    _set_attr(curves, "tg_node_radius", "FLOAT", "CURVE", skeleton.radii[1:].astype(np.float32))
    _set_attr(curves, "tg_branch", "INT", "CURVE", np.arange(1, nb + 1, dtype=np.int32))
    _set_attr(curves, "tg_parent", "INT", "CURVE", skeleton.parents[1:])
    _set_attr(curves, "tg_depth", "INT", "CURVE", skeleton.depth[1:])

    obj = bpy.data.objects.new(name, curves)
    obj[INFO_KEY] = json.dumps(info or {})
    obj[ROOT_KEY] = skeleton.positions[0].tolist()
    obj[ROOT_REST_KEY] = skeleton.positions[0].tolist()
    obj[ROOT_RADIUS_KEY] = float(skeleton.radii[0])
    (collection or bpy.context.scene.collection).objects.link(obj)
    geometry_nodes.add_tube_modifier(obj, sides=sides, rings=rings, thickness=thickness)
    return obj


def _node_positions(obj, attribute):
    """(n, 3) node positions from a 2-points-a-branch point attribute plus the root."""
    curves = obj.data
    pts = np.empty(len(curves.points) * 3, np.float32)
    if attribute == "position":
        curves.position_data.foreach_get("vector", pts)
        root = obj[ROOT_KEY]
    else:
        curves.attributes[attribute].data.foreach_get("vector", pts)
        root = obj[ROOT_REST_KEY]
    pts = pts.reshape(-1, 3)
    return np.vstack([np.asarray(root, np.float64)[None], pts[1::2].astype(np.float64)])


def read_skeleton(obj) -> Skeleton:
    """The tree's current pose as a Skeleton."""
    if not is_tree(obj):
        raise ValueError(f"{getattr(obj, 'name', obj)!r} is not a tree_growth tree")
    curves = obj.data
    nb = len(curves.curves)
    parents = np.concatenate([[-1], _get_attr(curves, "tg_parent", np.int32, nb)])
    depth = np.concatenate([[0], _get_attr(curves, "tg_depth", np.int32, nb)])
    radii = np.concatenate([[obj[ROOT_RADIUS_KEY]], _get_attr(curves, "tg_node_radius", np.float32, nb)])
    return Skeleton(_node_positions(obj, "position"), parents, radii, depth)


def read_rest_positions(obj) -> np.ndarray:
    return _node_positions(obj, "tg_rest")


def set_pose(obj, positions, parents=None) -> None:
    """Push new node positions into the curve points and their Bézier handles, in place.

    ``parents`` (the tree's own, e.g. a solver's) saves reading them back every frame.
    """
    curves = obj.data
    nb = len(curves.curves)
    if parents is None:
        parents = np.concatenate([[-1], _get_attr(curves, "tg_parent", np.int32, nb)])
    elif len(parents) != nb + 1:
        raise ValueError(f"{obj.name!r} has {nb + 1} nodes, not {len(parents)}")
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (nb + 1, 3) or not np.all(np.isfinite(positions)):
        raise ValueError(f"a pose needs {nb + 1} finite positions")
    _write_curves(curves, positions, parents)
    obj[ROOT_KEY] = positions[0].tolist()
    curves.update_tag()
    obj.update_tag()


def set_rest_pose(obj, positions=None) -> None:
    """Make ``positions`` (default: the current pose) the pose the tree springs back to."""
    if positions is None:
        positions = read_skeleton(obj).positions
    else:
        set_pose(obj, positions)
    pts = np.empty(len(obj.data.points) * 3, np.float32)
    obj.data.position_data.foreach_get("vector", pts)
    obj.data.attributes["tg_rest"].data.foreach_set("vector", pts)
    obj[ROOT_REST_KEY] = list(obj[ROOT_KEY])


def set_radii(obj, radii) -> None:
    """Replace node radii in place (thickening with other da Vinci settings)."""
    skel = read_skeleton(obj)
    skel.radii = np.asarray(radii, dtype=np.float64)
    curves = obj.data
    curves.attributes["tg_radius"].data.foreach_set("value", branch_point_radii(skel).astype(np.float32))
    curves.attributes["tg_node_radius"].data.foreach_set("value", skel.radii[1:].astype(np.float32))
    obj[ROOT_RADIUS_KEY] = float(skel.radii[0])
    geometry_nodes.write_tube_attributes(obj)  # bark v follows the new circumferences
    curves.update_tag()
    obj.update_tag()


def evaluated_mesh_stats(obj, depsgraph=None) -> dict:
    """Vertex and face counts of the evaluated tube mesh."""
    with tube_mesh(obj, depsgraph) as mesh:
        return {"vertices": len(mesh.vertices), "faces": len(mesh.polygons)}


@contextmanager
def tube_mesh(obj, depsgraph=None):
    """The evaluated tube mesh, valid inside the ``with`` block.

    Geometry nodes turn the Curves object into a mesh that ``evaluated_get().to_mesh()`` does
    not give; Blender 4.3+ hands it out through ``evaluated_geometry()``, 4.2 only as a
    depsgraph instance, which is valid only while the instances are being iterated.
    """
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    if hasattr(evaluated, "evaluated_geometry"):
        geometry = evaluated.evaluated_geometry()  # keeps the mesh alive while we hold it
        if geometry.mesh is None:
            raise ValueError(f"{obj.name!r} has no evaluated tube mesh")
        yield geometry.mesh
        return
    for inst in depsgraph.object_instances:
        if inst.is_instance and inst.parent is not None and inst.parent.original == obj \
                and inst.object.type == "MESH":
            yield inst.object.data
            return
    raise ValueError(f"{obj.name!r} has no evaluated tube mesh")


_held_geometry = None


def evaluated_tube_mesh(obj, depsgraph=None):
    """The evaluated tube mesh for reading right away (tests, scripts; Blender 4.3+).

    It stays valid until the next call or the next depsgraph update; library code uses
    ``tube_mesh`` instead.
    """
    global _held_geometry
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    _held_geometry = obj.evaluated_get(depsgraph).evaluated_geometry()
    if _held_geometry.mesh is None:
        raise ValueError(f"{obj.name!r} has no evaluated tube mesh")
    return _held_geometry.mesh


def store_info(obj, info: dict) -> None:
    obj[INFO_KEY] = json.dumps(info)
