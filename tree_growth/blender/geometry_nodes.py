"""The geometry-nodes group that turns the branch curves into a tube mesh.

Get-or-create by name, so every tree in a file shares one group, and a group a user has
edited keeps their edits (we only build it when it is missing or was made by an older
version of this module, see ``GROUP_VERSION``).

What the group does, in order:

1. ring orientation: each curve point's normal is a fixed function of its tangent (the
   X axis turned by the smallest rotation taking Z to the tangent). A branch's end and
   its child's start have the same tangent, so their profile circles coincide vertex for
   vertex, in any pose;
2. Rings segments along each branch, a Sides-gon around it, scaled by ``tg_radius`` x
   Thickness; Caps closes every branch's ends: the root's bottom and the tips show, the
   others lie hidden inside the joints (deleting them would cost more than the whole
   tube mesh: a face-domain pass over millions of faces);
3. a ``UVMap`` (u around, v = length over circumference, accumulated from the root, see
   ``core.branch_curves.branch_bark_v``), the real radius (Thickness included) in
   ``tg_radius``, ``tg_depth`` / ``tg_branch`` / ``tg_parent`` per vertex, the bark material.
"""
import bpy
import numpy as np

from ..core.branch_curves import branch_bark_v
from . import compat, materials

GROUP_NAME = "TreeGrowth Tubes"
MODIFIER_NAME = "TreeGrowth Tubes"
GROUP_VERSION = 5
VERSION_KEY = "tree_growth_version"
UV_NAME = "UVMap"
BARK_V = "tg_v"          # point attribute on the curves: bark v at Thickness 1
# curve attributes the mesh does not need; dropped before they are interpolated onto it
INTERNAL = ("tg_rest", "tg_node_radius")

# (name, socket type, default, min, max, tooltip)
INPUTS = (
    ("Sides", "NodeSocketInt", 8, 3, 64, "Vertices around each branch (the thesis used 8)"),
    ("Rings", "NodeSocketInt", 8, 1, 64, "Segments along each branch's Bézier curve (the thesis used 8)"),
    ("Thickness", "NodeSocketFloat", 1.0, 0.01, 100.0, "Multiplies every branch radius"),
    ("Caps", "NodeSocketBool", True, None, None, "Close the root's bottom and the branch tips"),
)


def _interface(group):
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    for name, socket_type, default, lo, hi, doc in INPUTS:
        sock = group.interface.new_socket(name, in_out="INPUT", socket_type=socket_type)
        sock.default_value = default
        sock.description = doc
        if lo is not None:
            sock.min_value, sock.max_value = lo, hi
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")


def _interface_matches(group):
    sockets = [(item.in_out, item.name) for item in group.interface.items_tree if hasattr(item, "in_out")]
    wanted = [("INPUT", "Geometry")] + [("INPUT", spec[0]) for spec in INPUTS] + [("OUTPUT", "Geometry")]
    return sorted(sockets) == sorted(wanted) and [s for s in sockets if s[0] == "INPUT"] == wanted[:-1]


class _Builder:
    """Terse node creation: every call adds a node, links the given inputs, returns it."""

    def __init__(self, group):
        self.nodes, self.links = group.nodes, group.links
        self.column = 0

    def node(self, kind, inputs=(), **props):
        node = self.nodes.new(kind)
        for key, value in props.items():
            setattr(node, key, value)
        for socket, value in inputs:
            target = node.inputs[socket]
            if isinstance(value, bpy.types.NodeSocket):
                self.links.new(value, target)
            else:
                target.default_value = value
        node.location = (180 * (self.column % 12), -160 * (self.column // 12))
        self.column += 1
        return node

    def math(self, op, a, b=0.0):
        return self.node("ShaderNodeMath", [(0, a), (1, b)], operation=op).outputs[0]

    def imath(self, op, a, b=0, c=0):
        return self.node("FunctionNodeIntegerMath", [(0, a), (1, b), (2, c)], operation=op).outputs[0]

    def attribute(self, name, data_type="FLOAT"):
        return self.node("GeometryNodeInputNamedAttribute", [("Name", name)], data_type=data_type).outputs[0]


def _joint_normals(b, curve):
    """Free curve normals = R(Z -> tangent) applied to X: equal tangents, equal rings."""
    tangent = b.node("GeometryNodeInputTangent").outputs[0]
    align = b.node("FunctionNodeAlignRotationToVector", [("Vector", tangent)], axis="Z", pivot_axis="AUTO")
    normal = b.node("FunctionNodeRotateVector", [("Vector", (1.0, 0.0, 0.0)), ("Rotation", align.outputs[0])])
    node = b.node("GeometryNodeSetCurveNormal", [("Curve", curve), ("Mode", "Free"), ("Normal", normal.outputs[0])])
    return node.outputs[0]


def _bark_uv(b, sides, rings, caps):
    """(u, v) per face corner, u running 0..1 around.

    Curve to Mesh lays every branch out alike: Rings x Sides quads, side fastest, each
    (ring j side s, j s+1, j+1 s+1, j+1 s), then its two caps. So u depends only on a
    corner's index within its branch: corners 1 and 2 of a quad sit on side s+1, which
    makes the wrap-round quad read u = 1 there, not 0. That per-branch pattern is worked
    out once on a few hundred points and looked up per corner: per-corner arithmetic (or a
    face-domain evaluation, or a captured profile factor) costs up to a second more on a
    100k-branch tree. Cap corners get u from the same pattern: a thin strip.
    """
    per_branch = b.imath("MULTIPLY_ADD", rings, b.imath("MULTIPLY", sides, 4),
                         b.imath("MULTIPLY", b.imath("MULTIPLY", sides, 2), caps))
    local = b.node("GeometryNodeInputIndex").outputs[0]  # on the pattern's points
    side = b.imath("MODULO", b.imath("DIVIDE_FLOOR", local, 4), sides)
    second_side = b.imath("MODULO", b.imath("DIVIDE_FLOOR", b.imath("ADD", b.imath("MODULO", local, 4), 1), 2), 2)
    pattern_u = b.math("DIVIDE", b.imath("ADD", side, second_side), sides)
    pattern = b.node("GeometryNodePoints", [("Count", per_branch)]).outputs[0]
    corner = b.imath("MODULO", b.node("GeometryNodeInputIndex").outputs[0], per_branch)
    u = b.node("GeometryNodeSampleIndex", [("Geometry", pattern), ("Value", pattern_u), ("Index", corner)],
               data_type="FLOAT", domain="POINT").outputs[0]
    return b.node("ShaderNodeCombineXYZ", [(0, u), (1, b.attribute(BARK_V))]).outputs[0]


def _store(b, geometry, name, value, data_type="FLOAT", domain="POINT"):
    return b.node("GeometryNodeStoreNamedAttribute", [("Geometry", geometry), ("Name", name), ("Value", value)],
                  data_type=data_type, domain=domain).outputs[0]


def _remove(b, geometry, pattern):
    return b.node("GeometryNodeRemoveAttribute", [("Geometry", geometry), ("Pattern Mode", "Wildcard"),
                                                  ("Name", pattern)]).outputs[0]


def _build(group):
    b = _Builder(group)
    inp = b.node("NodeGroupInput")
    out = b.node("NodeGroupOutput")
    sides, rings, thickness, caps = (inp.outputs[name] for name in ("Sides", "Rings", "Thickness", "Caps"))

    curve = _joint_normals(b, inp.outputs["Geometry"])
    # Thickness goes into the control points' attributes (2 a branch, not 64): the mesh
    # then carries the real radius, and v stays length over the real circumference.
    curve = _store(b, curve, "tg_radius", b.math("MULTIPLY", b.attribute("tg_radius"), thickness))
    curve = _store(b, curve, BARK_V, b.math("DIVIDE", b.attribute(BARK_V), thickness))
    for pattern in INTERNAL:  # not interpolated onto millions of vertices for nothing
        curve = _remove(b, curve, pattern)
    curve = b.node("GeometryNodeSetSplineResolution", [("Curve", curve), ("Resolution", rings)]).outputs[0]
    profile = b.node("GeometryNodeCurvePrimitiveCircle", [("Resolution", sides), ("Radius", 1.0)],
                     mode="RADIUS").outputs[0]
    # Scale is evaluated on the curve's points: each branch end gets its own radius.
    mesh = b.node("GeometryNodeCurveToMesh", [("Curve", curve), ("Profile Curve", profile),
                                              ("Scale", b.attribute("tg_radius")), ("Fill Caps", caps)]).outputs[0]
    mesh = _store(b, mesh, UV_NAME, _bark_uv(b, sides, rings, caps), "FLOAT2", "CORNER")
    mesh = _remove(b, mesh, BARK_V)
    mesh = b.node("GeometryNodeSetShadeSmooth", [("Mesh", mesh)]).outputs[0]
    mesh = b.node("GeometryNodeSetMaterial", [("Geometry", mesh), ("Material", materials.bark_material())])
    b.links.new(mesh.outputs[0], out.inputs["Geometry"])


def tube_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is not None and group.bl_idname == "GeometryNodeTree" and group.get(VERSION_KEY) == GROUP_VERSION:
        return group
    if group is None or group.bl_idname != "GeometryNodeTree":
        group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
        _interface(group)
    else:  # made by an older version of this module: rebuild in place, users keep the datablock
        group.nodes.clear()
        if not _interface_matches(group):  # keep matching sockets: modifiers store values by id
            group.interface.clear()
            _interface(group)
    _build(group)
    group[VERSION_KEY] = GROUP_VERSION
    return group


def _socket_id(group, name):
    return next(item.identifier for item in group.interface.items_tree
                if getattr(item, "in_out", None) == "INPUT" and item.name == name)


def write_tube_attributes(obj) -> None:
    """The curve attribute the group reads besides the skeleton's: bark ``v`` per point
    (from the current pose and radii, at Thickness 1).

    Call again after the radii change (``tree_object.set_radii``) to keep the bark's
    aspect; posing keeps ``v`` on purpose, so the bark stays put on a bent branch.
    """
    curves = obj.data
    nb, npt = len(curves.curves), len(curves.points)
    if npt != 2 * nb:
        raise ValueError(f"{obj.name!r}: a tree has two points per branch curve")
    points, left, right = (np.empty(npt * 3, np.float32) for _ in range(3))
    curves.position_data.foreach_get("vector", points)
    curves.attributes["handle_left"].data.foreach_get("vector", left)
    curves.attributes["handle_right"].data.foreach_get("vector", right)
    radii = np.empty(npt, np.float32)
    curves.attributes["tg_radius"].data.foreach_get("value", radii)
    parents = np.empty(nb + 1, np.int32)
    parents[0] = -1
    curves.attributes["tg_parent"].data.foreach_get("value", parents[1:])
    v = branch_bark_v(points.reshape(-1, 3), left.reshape(-1, 3), right.reshape(-1, 3), radii, parents)
    attr = curves.attributes.get(BARK_V) or curves.attributes.new(BARK_V, "FLOAT", "POINT")
    attr.data.foreach_set("value", v.astype(np.float32))
    curves.update_tag()


def add_tube_modifier(obj, sides=8, rings=8, thickness=1.0, caps=True):
    write_tube_attributes(obj)
    mod = obj.modifiers.get(MODIFIER_NAME) or obj.modifiers.new(MODIFIER_NAME, "NODES")
    mod.node_group = tube_group()
    set_tube_inputs(obj, sides=sides, rings=rings, thickness=thickness, caps=caps)
    return mod


def set_tube_inputs(obj, **values):
    """Change Sides / Rings / Thickness / Caps in place (lowercase keyword names)."""
    mod = obj.modifiers[MODIFIER_NAME]
    for key, value in values.items():
        if value is None:
            continue
        compat.set_modifier_input(mod, _socket_id(mod.node_group, key.capitalize()), value)
    obj.update_tag()


def get_tube_input(obj, name):
    mod = obj.modifiers[MODIFIER_NAME]
    return compat.get_modifier_input(mod, _socket_id(mod.node_group, name.capitalize()))
