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
   Thickness; Caps closes the root's bottom and the tips (the caps inside joints are
   removed again: nobody sees them and exporters would carry them);
3. a ``UVMap`` (u around, v = length over circumference, accumulated from the root, see
   ``core.branch_curves.branch_bark_v``), the real radius in ``tg_radius`` and the bark
   material.
"""
import bpy
import numpy as np

from ..core.branch_curves import branch_bark_v
from . import materials

GROUP_NAME = "TreeGrowth Tubes"
MODIFIER_NAME = "TreeGrowth Tubes"
GROUP_VERSION = 2
VERSION_KEY = "tree_growth_version"
UV_NAME = "UVMap"
BARK_V = "tg_v"          # point attribute on the curves: bark v at Thickness 1
TIP = "tg_tip"           # curve attribute: the branch ends in a tip (its end cap stays)
# curve attributes that only feed the group; dropped from the mesh it makes
INTERNAL = ("tg_rest", "tg_v", "tg_tip", "tg_node_radius", "handle_*")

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

    def compare(self, op, a, b):
        return self.node("FunctionNodeCompare", [(0, a), (1, b)], data_type="FLOAT", operation=op).outputs[0]

    def boolean(self, op, a, b=False):
        return self.node("FunctionNodeBooleanMath", [(0, a), (1, b)], operation=op).outputs[0]

    def attribute(self, name, data_type="FLOAT"):
        return self.node("GeometryNodeInputNamedAttribute", [("Name", name)], data_type=data_type).outputs[0]

    def on_faces(self, value):
        """A point field averaged over each face."""
        return self.node("GeometryNodeFieldOnDomain", [(0, value)], domain="FACE", data_type="FLOAT").outputs[0]

    def capture(self, geometry, name, value):
        node = self.node("GeometryNodeCaptureAttribute", domain="POINT")
        node.capture_items.new("FLOAT", name)
        self.links.new(geometry, node.inputs[0])
        self.links.new(value, node.inputs[1])
        return node.outputs[0], node.outputs[1]


def _joint_normals(b, curve):
    """Free curve normals = R(Z -> tangent) applied to X: equal tangents, equal rings."""
    tangent = b.node("GeometryNodeInputTangent").outputs[0]
    align = b.node("FunctionNodeAlignRotationToVector", [("Vector", tangent)], axis="Z", pivot_axis="AUTO")
    normal = b.node("FunctionNodeRotateVector", [("Vector", (1.0, 0.0, 0.0)), ("Rotation", align.outputs[0])])
    node = b.node("GeometryNodeSetCurveNormal", [("Curve", curve), ("Mode", "Free"), ("Normal", normal.outputs[0])])
    return node.outputs[0]


def _interior_caps(b, along, caps_on):
    """Cap faces inside joints: a branch's start cap unless it grows from the root, its end
    cap unless it is a tip. A cap's corners all sit at along = 0 (start) or 1 (end)."""
    along_face = b.on_faces(along)
    at_start = b.compare("LESS_THAN", along_face, 1e-6)
    at_end = b.compare("GREATER_THAN", along_face, 1.0 - 1e-6)
    from_root = b.compare("LESS_THAN", b.attribute("tg_parent"), 0.5)
    is_tip = b.compare("GREATER_THAN", b.attribute(TIP), 0.5)
    inner_start = b.boolean("AND", at_start, b.boolean("NOT", from_root))
    inner_end = b.boolean("AND", at_end, b.boolean("NOT", is_tip))
    return b.boolean("AND", caps_on, b.boolean("OR", inner_start, inner_end)), b.boolean("OR", at_start, at_end)


def _bark_uv(b, around, is_cap, sides, thickness):
    """(u, v) per face corner. Around the tube u runs 0..1 with the last face's wrap-round
    corner moved from 0 to 1 (its face mean lies far above it); a cap gets a unit disk."""
    wrap_gap = b.math("SUBTRACT", b.on_faces(around), around)
    wraps = b.compare("GREATER_THAN", wrap_gap, b.math("DIVIDE", 0.75, sides))
    u = b.math("ADD", around, wraps)
    v = b.math("DIVIDE", b.attribute(BARK_V), thickness)
    tube = b.node("ShaderNodeCombineXYZ", [(0, u), (1, v)]).outputs[0]
    angle = b.math("MULTIPLY", around, 2.0 * np.pi)
    disk_u = b.node("ShaderNodeMath", [(0, b.math("COSINE", angle)), (1, 0.5), (2, 0.5)],
                    operation="MULTIPLY_ADD").outputs[0]
    disk_v = b.math("ADD", v, b.math("MULTIPLY", b.math("SINE", angle), 0.5))
    disk = b.node("ShaderNodeCombineXYZ", [(0, disk_u), (1, disk_v)]).outputs[0]
    return b.node("GeometryNodeSwitch", [("Switch", is_cap), ("False", tube), ("True", disk)],
                  input_type="VECTOR").outputs[0]


def _build(group):
    b = _Builder(group)
    inp = b.node("NodeGroupInput")
    out = b.node("NodeGroupOutput")
    sides, rings, thickness, caps = (inp.outputs[name] for name in ("Sides", "Rings", "Thickness", "Caps"))

    curve = _joint_normals(b, inp.outputs["Geometry"])
    curve = b.node("GeometryNodeSetSplineResolution", [("Curve", curve), ("Resolution", rings)]).outputs[0]
    curve, along = b.capture(curve, "along", b.node("GeometryNodeSplineParameter").outputs["Factor"])
    profile = b.node("GeometryNodeCurvePrimitiveCircle", [("Resolution", sides), ("Radius", 1.0)], mode="RADIUS")
    profile, around = b.capture(profile.outputs[0], "around", b.node("GeometryNodeSplineParameter").outputs["Factor"])
    # Scale is evaluated on the curve's points: each branch end gets its own radius.
    radius = b.math("MULTIPLY", b.attribute("tg_radius"), thickness)
    mesh = b.node("GeometryNodeCurveToMesh", [("Curve", curve), ("Profile Curve", profile), ("Scale", radius),
                                              ("Fill Caps", caps)]).outputs[0]

    inner_caps, is_cap = _interior_caps(b, along, caps)
    mesh = b.node("GeometryNodeDeleteGeometry", [("Geometry", mesh), ("Selection", inner_caps)],
                  domain="FACE", mode="ONLY_FACE").outputs[0]
    uv = _bark_uv(b, around, is_cap, sides, thickness)
    mesh = b.node("GeometryNodeStoreNamedAttribute", [("Geometry", mesh), ("Name", UV_NAME), ("Value", uv)],
                  data_type="FLOAT2", domain="CORNER").outputs[0]
    # the radius a material or an exporter reads is the real one, Thickness included
    mesh = b.node("GeometryNodeStoreNamedAttribute", [("Geometry", mesh), ("Name", "tg_radius"),
                                                      ("Value", radius)],
                  data_type="FLOAT", domain="POINT").outputs[0]
    for pattern in INTERNAL:
        mesh = b.node("GeometryNodeRemoveAttribute", [("Geometry", mesh), ("Pattern Mode", "Wildcard"),
                                                      ("Name", pattern)]).outputs[0]
    mesh = b.node("GeometryNodeSetShadeSmooth", [("Mesh", mesh)]).outputs[0]
    mesh = b.node("GeometryNodeSetMaterial", [("Geometry", mesh), ("Material", materials.bark_material())])
    b.links.new(mesh.outputs[0], out.inputs["Geometry"])


def tube_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is not None and group.bl_idname == "GeometryNodeTree" and group.get(VERSION_KEY) == GROUP_VERSION:
        return group
    if group is None or group.bl_idname != "GeometryNodeTree":
        group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    else:  # made by an older version of this module: rebuild in place, users keep the datablock
        group.nodes.clear()
        group.interface.clear()
    _interface(group)
    _build(group)
    group[VERSION_KEY] = GROUP_VERSION
    return group


def _socket_id(group, name):
    return next(item.identifier for item in group.interface.items_tree
                if getattr(item, "in_out", None) == "INPUT" and item.name == name)


def write_tube_attributes(obj) -> None:
    """The curve attributes the group reads besides the skeleton's: bark ``v`` per point
    (from the current pose and radii, Thickness 1) and which branches end in a tip.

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
    is_tip = np.bincount(parents[1:], minlength=nb + 1)[1:] == 0
    _store(curves, BARK_V, "FLOAT", "POINT", v.astype(np.float32))
    _store(curves, TIP, "BOOLEAN", "CURVE", is_tip)
    curves.update_tag()


def _store(curves, name, kind, domain, values):
    attr = curves.attributes.get(name) or curves.attributes.new(name, kind, domain)
    attr.data.foreach_set("value", values)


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
        mod[_socket_id(mod.node_group, key.capitalize())] = value
    obj.update_tag()


def get_tube_input(obj, name):
    mod = obj.modifiers[MODIFIER_NAME]
    return mod[_socket_id(mod.node_group, name.capitalize())]
