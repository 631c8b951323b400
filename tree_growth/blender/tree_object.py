"""Skeleton <-> tree object: a mesh object holding the skeleton in chain layout, plus the
geometry-nodes modifier that builds its bark and leaves.

The mesh's vertices and edges are the skeleton's limbs, one polyline per chain
(core/chains.py); the object's origin is the trunk base, so the vertices are in the
object's local space with the root at (0, 0, 0). Everything goes through ``foreach_set``
/ ``foreach_get`` on flat arrays. Point attributes:

* ``tg_node`` (INT): the Skeleton node a vertex stands for (a fork's copies share it);
  the evaluated mesh carries ``tg_node`` on every bark and leaf vertex too;
* ``tg_parent``, ``tg_depth`` (INT), ``tg_node_radius`` (FLOAT): that node's parent, depth
  and da Vinci radius, so a reopened .blend reads back the identical Skeleton;
* ``tg_rest`` (FLOAT_VECTOR): the rest pose the tree springs back to;
* ``tg_radius``, ``tg_length``, ``tg_v``, ``tg_base``, ``tg_keep``, ``tg_twig``, ``tg_res``,
  ``tg_slide``, ``tg_shift``, ``tg_weld``, ``tg_tube`` (INT):
  what the geometry nodes read (see core/chains.py and geometry_nodes.py).

Positions in and out of this module (``read_skeleton``, ``set_pose``...) are in the
object's local space: world = ``obj.matrix_world`` @ local. ``build_tree_object`` takes a
Skeleton in world space and puts the object's origin at its root. The JSON custom
property ``obj["tg_info"]`` keeps how the tree was made.
"""
from __future__ import annotations

import json
from contextlib import contextmanager

import bpy
import numpy as np

from ..core import chains
from ..core.errors import TreeGrowthError
from ..core.look import with_auto_leaves
from ..core.skeleton import Skeleton
from . import geometry_nodes, materials

INFO_KEY = "tg_info"        # JSON: generator, seed, parameters, source, radii settings
NODES_KEY = "tg_nodes"      # the Skeleton's node count
#: trunk rings near the ground: at most this many root radii apart (the flare's shape)
FLARE_RING_SPACING = 0.4
FLARE_ZONE = 3.0            # root radii above the ground where the flare lives


def is_tree(obj) -> bool:
    return (obj is not None and getattr(obj, "type", None) == "MESH" and INFO_KEY in obj
            and NODES_KEY in obj)


def tree_info(obj) -> dict:
    try:
        info = json.loads(obj[INFO_KEY])
    except (TypeError, ValueError) as exc:
        raise TreeGrowthError(f"{obj.name!r}: its stored settings (tg_info) are not valid JSON") from exc
    if not isinstance(info, dict):
        raise TreeGrowthError(f"{obj.name!r}: its stored settings (tg_info) are not a JSON object")
    return info


def store_info(obj, info: dict) -> None:
    obj[INFO_KEY] = json.dumps(info)


# -- attributes --------------------------------------------------------------------------
def _set_attr(mesh, name, kind, values, field="value"):
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.data_type != kind or attr.domain != "POINT"):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, kind, "POINT")
    attr.data.foreach_set(field, np.ascontiguousarray(values).ravel())


def _get_attr(mesh, name, dtype, width=1, field="value"):
    attr = mesh.attributes.get(name)
    if attr is None:
        raise TreeGrowthError(f"the tree mesh {mesh.name!r} has lost its {name!r} attribute: regrow the tree")
    out = np.empty(len(mesh.vertices) * width, dtype=dtype)
    attr.data.foreach_get(field, out)
    return out.reshape(-1, width) if width > 1 else out


def _layout_from_mesh(mesh) -> chains.ChainLayout:
    node = _get_attr(mesh, "tg_node", np.int32)
    edges = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", edges)
    edges = edges.reshape(-1, 2)
    starts = np.ones(len(node), bool)
    starts[edges[:, 1]] = False  # a chain's edges run first -> last vertex
    offsets = np.append(np.flatnonzero(starts), len(node)).astype(np.int32)
    # a tree built before the collars has no slides: every lateral starts at one copy
    slide = _get_attr(mesh, "tg_slide", np.float32) if "tg_slide" in mesh.attributes else np.zeros(len(node))
    return chains.ChainLayout(node, offsets, edges, chains.own_starts_from_slides(offsets, slide))


def _trunk_extras(attrs, layout):
    """The trunk's curve resolution (rings near the ground close enough for the
    flare's curve) and its flare zone kept at every level of detail."""
    res = np.zeros(layout.vertex_count, np.int32)
    a, b = layout.offsets[0], layout.offsets[1]
    base = attrs["base"][a:b]
    zone = np.flatnonzero(base <= FLARE_ZONE + 1e-9)
    last = min(int(zone[-1]) + 1 if len(zone) else 1, b - a - 1)
    spans = np.diff(base[:last + 1])
    res[a:b] = int(np.clip(np.ceil(spans.max() / FLARE_RING_SPACING), 1, chains.TRUNK_MAX_RESOLUTION)) if len(spans) else 1
    keep = attrs["keep"].copy()
    # the flare zone keeps about one vertex every FLARE_RING_SPACING root radii (its curve)
    bins = np.floor(base[:last + 1] / FLARE_RING_SPACING)
    first_in_bin = np.flatnonzero(np.diff(bins, prepend=-1.0) > 0)
    keep[a + first_in_bin] = chains.ALWAYS
    keep[a + last] = chains.ALWAYS
    return res, keep


def _write_geometry(mesh, skeleton: Skeleton, origin):
    """Fill an empty mesh with ``skeleton`` (positions minus ``origin``) in chain layout."""
    local = Skeleton(skeleton.positions - origin, skeleton.parents, skeleton.radii, skeleton.depth,
                     validate=False)
    layout = chains.chain_layout(local.parents, local.radii, positions=local.positions)
    attrs = chains.chain_attributes(local, layout)
    res, keep = _trunk_extras(attrs, layout)
    mesh.vertices.add(layout.vertex_count)
    mesh.edges.add(len(layout.edges))
    points = attrs["points"].astype(np.float32)
    mesh.vertices.foreach_set("co", points.ravel())
    mesh.edges.foreach_set("vertices", layout.edges.ravel())
    node = layout.node
    _set_attr(mesh, "tg_node", "INT", node)
    _set_attr(mesh, "tg_parent", "INT", local.parents[node])
    _set_attr(mesh, "tg_depth", "INT", local.depth[node])
    _set_attr(mesh, "tg_node_radius", "FLOAT", local.radii[node].astype(np.float32))
    _set_attr(mesh, "tg_rest", "FLOAT_VECTOR", points, "vector")
    _set_attr(mesh, "tg_res", "INT", res)
    _write_shape_attributes(mesh, attrs, keep)
    mesh.update()


def _write_shape_attributes(mesh, attrs, keep):
    for name, key in (("tg_radius", "radius"), ("tg_length", "length"), ("tg_v", "bark_v"),
                      ("tg_base", "base"), ("tg_twig", "twig"), ("tg_slide", "slide"),
                      ("tg_shift", "shift"), ("tg_weld", "weld")):
        _set_attr(mesh, name, "FLOAT", attrs[key].astype(np.float32))
    _set_attr(mesh, "tg_keep", "FLOAT", keep.astype(np.float32))
    _set_attr(mesh, "tg_tube", "INT", attrs["tube"].astype(np.int32))


def _check_skeleton(skeleton):
    if not isinstance(skeleton, Skeleton):
        raise TreeGrowthError("a tree object is built from a Skeleton")
    if len(skeleton) < 2:
        raise TreeGrowthError("the tree has no branches")
    if not np.all(np.isfinite(skeleton.radii)) or not np.all(skeleton.radii > 0):
        raise TreeGrowthError("set branch radii (core.assign_radii) before building the tree object")
    if not np.all(np.isfinite(skeleton.positions)):
        raise TreeGrowthError("the tree's node positions must be finite")


def _look_from(look, sides, rings, thickness):
    legacy = {k: v for k, v in (("sides", sides), ("rings", rings), ("thickness", thickness)) if v is not None}
    if look is None:
        return legacy
    if not isinstance(look, dict):
        look = {f: getattr(look, f) for f in geometry_nodes.SOCKETS if hasattr(look, f)}
    return {**look, **legacy}


def _crown_extent(skeleton, info):
    """The crown's largest side the tree was grown in (older trees: the tree's own)."""
    extent = (info or {}).get("crown_extent")
    return extent if extent else float(np.ptp(skeleton.positions, axis=0).max())


def build_tree_object(skeleton: Skeleton, name="Tree", collection=None, info=None, look=None,
                      sides=None, rings=None, thickness=None) -> bpy.types.Object:
    """A new tree object in ``collection`` (the scene's by default), its origin at the root.

    ``look`` is a ``core.look.Look`` or a dict of its fields; the old tube keywords
    ``sides`` / ``rings`` / ``thickness`` override it (``rings`` is now the rings between
    two kept nodes of a limb, see ``Look.rings``).
    """
    _check_skeleton(skeleton)
    look_values = with_auto_leaves(_look_from(look, sides, rings, thickness), _crown_extent(skeleton, info))
    geometry_nodes.check_look(look_values)  # before anything is made
    mesh = bpy.data.meshes.new(name)
    try:
        origin = skeleton.positions[0].copy()
        _write_geometry(mesh, skeleton, origin)
        obj = bpy.data.objects.new(name, mesh)
    except Exception:
        bpy.data.meshes.remove(mesh)
        raise
    # the evaluated tree's materials, also in the object's own slots: exporters that read
    # the slots (USD in 5.0) and the material panel see them
    for material in (materials.bark_material(), materials.leaf_material()):
        mesh.materials.append(material)
    obj.location = origin.tolist()
    obj[INFO_KEY] = json.dumps(info or {})
    obj[NODES_KEY] = len(skeleton)
    (collection or bpy.context.scene.collection).objects.link(obj)
    geometry_nodes.add_tree_modifier(obj, **look_values)
    from .export import apply_modifiers_on_gltf_export
    apply_modifiers_on_gltf_export(bpy.context.scene)
    return obj


def replace_skeleton(obj, skeleton: Skeleton, info=None) -> None:
    """Regrow in place: the same object and mesh datablock get the new skeleton; its
    name, transform, parent, children, custom properties, collections, other modifiers,
    materials and visibility stay as the user set them. The new root lands on the
    object's origin (the tree stays where it stands)."""
    if not is_tree(obj):
        raise TreeGrowthError(f"{getattr(obj, 'name', obj)!r} is not a tree_growth tree")
    _check_skeleton(skeleton)
    mesh = obj.data
    # clear_geometry drops every attribute but keeps the datablock, its materials and name
    mesh.clear_geometry()
    _write_geometry(mesh, skeleton, skeleton.positions[0].copy())
    obj[NODES_KEY] = len(skeleton)
    if info is not None:
        store_info(obj, info)
    if obj.modifiers.get(geometry_nodes.MODIFIER_NAME) is None:
        geometry_nodes.add_tree_modifier(obj)
    mesh.update_tag()
    obj.update_tag()


# -- reading back --------------------------------------------------------------------------
def _node_count(obj):
    if not is_tree(obj):
        raise TreeGrowthError(f"{getattr(obj, 'name', obj)!r} is not a tree_growth tree")
    return int(obj[NODES_KEY])


def _vertex_points(mesh, attribute=None):
    if attribute is None:
        out = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", out)
        return out.reshape(-1, 3).astype(np.float64)
    return _get_attr(mesh, attribute, np.float32, 3, "vector").astype(np.float64)


def _scatter(node, values, count, dtype):
    out = np.zeros(count, dtype)
    out[node] = values
    return out


def read_skeleton(obj) -> Skeleton:
    """The tree's current pose as a Skeleton, in the object's local space."""
    n = _node_count(obj)
    mesh = obj.data
    node = _get_attr(mesh, "tg_node", np.int32)
    if len(node) == 0 or node.min() < 0 or node.max() >= n:
        raise TreeGrowthError(f"{obj.name!r}: its mesh no longer matches its skeleton: regrow the tree")
    positions = chains.node_positions(_vertex_points(mesh), node, n)
    parents = _scatter(node, _get_attr(mesh, "tg_parent", np.int32), n, np.int32)
    parents[0] = -1
    depth = _scatter(node, _get_attr(mesh, "tg_depth", np.int32), n, np.int32)
    radii = _scatter(node, _get_attr(mesh, "tg_node_radius", np.float32), n, np.float64)
    try:
        return Skeleton(positions, parents, radii, depth)
    except ValueError as exc:
        raise TreeGrowthError(f"{obj.name!r}: its mesh no longer holds a valid skeleton ({exc})") from exc


def read_rest_positions(obj) -> np.ndarray:
    n = _node_count(obj)
    mesh = obj.data
    return chains.node_positions(_vertex_points(mesh, "tg_rest"), _get_attr(mesh, "tg_node", np.int32), n)


def set_pose(obj, positions, parents=None) -> None:
    """Move the skeleton's vertices to ``positions`` (local, one row a node), in place.

    ``parents`` (the tree's own, e.g. a solver's) is only checked for its length. The
    level-of-detail significance follows the new shape; the bark's v stays, so the bark
    stays put on a bent branch.
    """
    n = _node_count(obj)
    if parents is not None and len(parents) != n:
        raise TreeGrowthError(f"{obj.name!r} has {n} nodes, not {len(parents)}")
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (n, 3) or not np.all(np.isfinite(positions)):
        raise TreeGrowthError(f"a pose needs {n} finite positions")
    mesh = obj.data
    layout = _layout_from_mesh(mesh)
    points = positions[layout.node]
    mesh.vertices.foreach_set("co", points.astype(np.float32).ravel())
    keep = chains.significance(points, _get_attr(mesh, "tg_radius", np.float32), layout)
    keep[_get_attr(mesh, "tg_keep", np.float32) >= chains.ALWAYS * 0.5] = chains.ALWAYS
    _set_attr(mesh, "tg_keep", "FLOAT", keep.astype(np.float32))
    mesh.update_tag()
    obj.update_tag()


def set_rest_pose(obj, positions=None) -> None:
    """Make ``positions`` (default: the current pose) the pose the tree springs back to."""
    if positions is not None:
        set_pose(obj, positions)
    mesh = obj.data
    _set_attr(mesh, "tg_rest", "FLOAT_VECTOR", _vertex_points(mesh).astype(np.float32), "vector")
    mesh.update_tag()


def set_radii(obj, radii) -> None:
    """Replace node radii in place (thickening with other da Vinci settings)."""
    skeleton = read_skeleton(obj)
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (len(skeleton),) or not np.all(np.isfinite(radii)) or not np.all(radii > 0):
        raise TreeGrowthError(f"set_radii needs {len(skeleton)} positive finite radii")
    skeleton.radii = radii
    mesh = obj.data
    layout = _layout_from_mesh(mesh)
    attrs = chains.chain_attributes(skeleton, layout)
    _, keep = _trunk_extras(attrs, layout)
    _set_attr(mesh, "tg_node_radius", "FLOAT", radii[layout.node].astype(np.float32))
    _write_shape_attributes(mesh, attrs, keep)
    mesh.update_tag()
    obj.update_tag()


# -- the evaluated bark and leaves ---------------------------------------------------------
def evaluated_mesh_stats(obj, depsgraph=None) -> dict:
    """Vertex, face and triangle counts of the evaluated tree (bark and leaves)."""
    with tube_mesh(obj, depsgraph) as mesh:
        mesh.calc_loop_triangles()
        return {"vertices": len(mesh.vertices), "faces": len(mesh.polygons),
                "triangles": len(mesh.loop_triangles)}


@contextmanager
def tube_mesh(obj, depsgraph=None):
    """The evaluated tree mesh (bark and leaves), valid inside the ``with`` block."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh(preserve_all_data_layers=True, depsgraph=depsgraph)
    if mesh is None or len(mesh.polygons) == 0:
        evaluated.to_mesh_clear()
        raise TreeGrowthError(f"{obj.name!r} has no evaluated bark (is its modifier turned off?)")
    try:
        yield mesh
    finally:
        evaluated.to_mesh_clear()


def evaluated_tube_mesh(obj, depsgraph=None):
    """The evaluated tree mesh for reading right away (tests, scripts): valid until the
    next depsgraph update."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    return obj.evaluated_get(depsgraph).data
