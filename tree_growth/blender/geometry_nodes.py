"""The geometry-nodes group that turns a tree's skeleton mesh into bark and leaves.

The tree object's mesh holds the skeleton in chain layout (core/chains.py): one polyline
per limb. Get-or-create by name, so every tree in a file shares one group, and a group a
user has edited keeps their edits (rebuilt only when an older version of this module made
it, see ``GROUP_VERSION``). Its parts (the bark, its collars, one tube sweep used three times,
the leaves, the leaf and its rotation) are nested groups of their own (``nested_group``): Blender
re-evaluates a whole node tree after each node a script adds, so one big group is slow to make.

Bark, in order:

0. a thick lateral's collar copies slide to their places (``tg_slide``, core/chains.py):
   its lead a little back along the parent, its collar's end just past the parent's surface;
   at an even fork every child's first vertex shifts out until its side is flush with the
   parent's (``tg_shift``), so the parent's bark runs on into each child with no waist;
   a collared side limb's lead and fork copy move across the parent toward it (``tg_weld``),
   so its base swells out of the parent's side and runs down it to a point;
1. each polyline becomes one curve (Mesh to Curve); vertices whose Douglas-Peucker
   significance (``tg_keep``, in radii) is below the level of detail's tolerance are left
   out, so straight spans get few rings;
2. the curves turn Bézier with automatic handles (tangent-continuous through the kept
   nodes, no overshoot where a short span meets a long one), with
   Smoothness segments per span (the trunk more, see ``tg_res``), resampled to their
   evaluated points;
3. the radius (``tg_radius`` x Thickness, widened near the ground by the trunk flare)
   scales a circle of Sides (fewer at lower detail) swept along each curve, caps closed
   (a twig's tip cap is a dot: the radius ends at a point); one mesh piece per chain;
4. ``UVMap`` (u around, v along in circumferences), ``tg_bark`` (the point on a
   cylinder of the real radius, for a seamless bark shader whose furrows keep their size
   in metres), ``tg_radius``, ``tg_node`` (the Skeleton node each vertex follows, for
   skinning) and the bark material.

Leaves, on edges whose limb is at most Leaf Reach times the thinnest twig: Leaf Density a
metre (of rest length, so dragging does not add or drop leaves), a random spot along the
edge, a size with variation, an orientation; the built-in leaf, the Leaf Object or a
random child of the Leaf Collection is instanced there and realized, so every exporter
and Apply to Mesh sees real faces. The leaves are made from the skeleton mesh, so they
follow their twigs in any pose, and carry ``tg_node`` too.
"""
from __future__ import annotations

import math

import bpy

from ..core import chains
from ..core.errors import TreeGrowthError
from ..core.look import DETAIL_LEVELS, LEAF_ORIENTATIONS, Look, make_look
from ..core.generators.params import describe
from . import compat, materials
from .compat import node_socket as socket
from .node_builder import NodeBuilder

GROUP_NAME = "TreeGrowth Tree"
MODIFIER_NAME = "TreeGrowth Tree"
GROUP_VERSION = 10
VERSION_KEY = "tree_growth_version"
UV_NAME = "UVMap"
#: Douglas-Peucker tolerance (in radii) at full detail; lower detail: tolerance / detail^1.5
KEEP_TOLERANCE = 0.08
#: a twig's chain (``tg_tube``, core/chains.py): this many times the rings, this many times fewer sides;
#: a bough's (the trunk and its thickest limbs): this many times the sides
TWIG_RINGS = 2
BOUGH_SIDES = chains.BOUGH_SIDES
#: skeleton attributes the bark mesh does not need; dropped before the sweep
INTERNAL = ("tg_keep", "tg_rest", "tg_node_radius", "tg_parent", "tg_twig", "tg_base", "tg_res", "tg_param",
            "tg_slide", "tg_shift", "tg_weld")

# modifier socket name for each Look field, and how a Look value becomes a socket value
SOCKETS = {
    "sides": "Sides", "rings": "Smoothness", "detail": "Detail", "thickness": "Thickness",
    "flare": "Flare", "leaves": "Leaves", "leaf_density": "Leaf Density", "leaf_size": "Leaf Size",
    "leaf_size_variation": "Size Variation", "leaf_orientation": "Leaf Orientation",
    "leaf_reach": "Leaf Reach", "leaf_seed": "Leaf Seed",
}
POINTERS = {"leaf_object": ("Leaf Object", "NodeSocketObject"),
            "leaf_collection": ("Leaf Collection", "NodeSocketCollection")}
LEGACY = {"smoothness": "rings"}  # the socket's name works too


def _socket_value(field, value):
    if field == "detail":
        return DETAIL_LEVELS[value] if isinstance(value, str) else float(value)
    if field == "leaf_orientation":
        return LEAF_ORIENTATIONS.index(value) if isinstance(value, str) else int(value)
    return value


def _input_specs():
    """(name, socket type, default, min, max, tooltip) per modifier input, from Look."""
    specs = []
    for field, default, meta in describe(Look):
        name = SOCKETS[field]
        doc = meta["doc"]
        if field == "detail":
            specs.append((name, "NodeSocketFloat", 1.0, 0.02, 1.0, doc + " (or any share in between)"))
        elif field == "leaf_orientation":
            specs.append((name, "NodeSocketInt", 0, 0, len(LEAF_ORIENTATIONS) - 1,
                          doc + ": " + ", ".join(f"{i} {o}" for i, o in enumerate(LEAF_ORIENTATIONS))))
        elif isinstance(default, bool):
            specs.append((name, "NodeSocketBool", default, None, None, doc))
        elif isinstance(default, int):
            specs.append((name, "NodeSocketInt", default, meta["min"], meta["max"], doc))
        else:
            specs.append((name, "NodeSocketFloat", default, meta["min"], meta["max"], doc))
    specs.append(("Leaf Object", "NodeSocketObject", None, None, None,
                  "Your own leaf (its origin at the stalk, pointing along +X); empty: the built-in leaf"))
    specs.append(("Leaf Collection", "NodeSocketCollection", None, None, None,
                  "Leaves picked at random from this collection's objects (wins over Leaf Object)"))
    return specs


INPUTS = _input_specs()


def _interface(group):
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    for name, socket_type, default, lo, hi, doc in INPUTS:
        sock = group.interface.new_socket(name, in_out="INPUT", socket_type=socket_type)
        if default is not None:
            sock.default_value = default
        sock.description = doc
        if lo is not None:
            sock.min_value, sock.max_value = lo, hi
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")


def _interface_matches(group):
    sockets = [(item.in_out, item.name) for item in group.interface.items_tree if hasattr(item, "in_out")]
    wanted = [("INPUT", "Geometry")] + [("INPUT", spec[0]) for spec in INPUTS] + [("OUTPUT", "Geometry")]
    return sockets == wanted


class _Builder(NodeBuilder):
    """The geometry-node calls on top of the shared builder, laid out 16 nodes to a row."""

    def __init__(self, group):
        super().__init__(group, lambda i: (180 * (i % 16), -170 * (i // 16)))

    def imath(self, op, a, b=0, c=0):
        return self.out("FunctionNodeIntegerMath", [(0, a), (1, b), (2, c)], operation=op)

    def vmath(self, op, a, b=(0.0, 0.0, 0.0), scale=None):
        node = self.node("ShaderNodeVectorMath", [(0, a), (1, b)], operation=op)
        if scale is not None:
            self.links.new(scale, node.inputs["Scale"]) if isinstance(scale, bpy.types.NodeSocket) \
                else setattr(node.inputs["Scale"], "default_value", scale)
        return node.outputs["Value" if op in ("DOT_PRODUCT", "LENGTH", "DISTANCE") else "Vector"]

    def compare(self, op, a, b, data_type="FLOAT"):
        return self.out("FunctionNodeCompare", [("A", a), ("B", b)], data_type=data_type, operation=op)

    def attribute(self, name, data_type="FLOAT"):
        return self.out("GeometryNodeInputNamedAttribute", [("Name", name)], data_type=data_type)

    def on_domain(self, value, domain, data_type="FLOAT"):
        return self.out("GeometryNodeFieldOnDomain", [(0, value)], domain=domain, data_type=data_type)

    def store(self, geometry, name, value, data_type="FLOAT", domain="POINT"):
        return self.out("GeometryNodeStoreNamedAttribute",
                        [("Geometry", geometry), ("Name", name), ("Value", value)],
                        data_type=data_type, domain=domain)

    def remove(self, geometry, names):
        node = self.node("GeometryNodeRemoveAttribute", [("Geometry", geometry), ("Pattern Mode", "Exact")])
        node.inputs["Name"].default_value = names[0]
        out = node.outputs[0]
        for name in names[1:]:
            out = self.out("GeometryNodeRemoveAttribute", [("Geometry", out), ("Name", name)])
        return out

    def random(self, data_type, lo, hi, seed, id_=None):
        inputs = [("Min", lo), ("Max", hi), ("Seed", seed)] + ([("ID", id_)] if id_ is not None else [])
        node = self.node("FunctionNodeRandomValue", inputs, data_type=data_type)
        return socket(node.outputs, "Value")

    def switch(self, input_type, condition, false, true):
        return self.out("GeometryNodeSwitch", [("Switch", condition), ("False", false), ("True", true)],
                        input_type=input_type)

    def group(self, group, inputs):
        """A node running the nested node group ``group`` (``nested_group``) on ``inputs`` (in its
        input sockets' order); returns the node."""
        return self.node("GeometryNodeGroup", list(enumerate(inputs)), node_tree=group)


def nested_group(name, inputs, outputs, build):
    """The nested node group ``name``, made anew: its input sockets ``inputs`` and output sockets
    ``outputs`` ((name, socket type) pairs), its nodes what ``build(builder, *input sockets)``
    makes, linked from what it returns (one output socket or a tuple). Why nested: Blender updates
    a whole node tree after every node, link and value a script sets, so one 400-node group took
    a second to make (quadratic); parts of at most about a hundred nodes take a fraction of it.
    Named with a leading dot, so the editor's Add menu does not list them."""
    group = bpy.data.node_groups.get(name)
    if group is None or group.bl_idname != "GeometryNodeTree":
        group = bpy.data.node_groups.new(name, "GeometryNodeTree")
    group.nodes.clear()
    group.interface.clear()
    for in_out, sockets in (("INPUT", inputs), ("OUTPUT", outputs)):
        for socket_name, socket_type in sockets:
            group.interface.new_socket(socket_name, in_out=in_out, socket_type=socket_type)
    b = _Builder(group)
    given, wanted = b.node("NodeGroupInput"), b.node("NodeGroupOutput")
    made = build(b, *given.outputs[:len(inputs)])
    for k, value in enumerate(made if isinstance(made, tuple) else (made,)):
        b.links.new(value, wanted.inputs[k])
    return group


# -- bark ------------------------------------------------------------------------------
def _profile(b, sides):
    circle = b.out("GeometryNodeCurvePrimitiveCircle", [("Resolution", sides), ("Radius", 1.0)], mode="RADIUS")
    u = b.math("DIVIDE", b.out("GeometryNodeInputIndex"), sides)
    return b.store(circle, "tg_u", u)


def _bark_uv(b, sides):
    """(u, v) per face corner: u = side / Sides from the profile; on the one quad that
    closes the circle, the corners on side 0 read u = 1 instead of 0 (no wrapped strip)."""
    u = b.attribute("tg_u")
    last_side = b.compare("GREATER_THAN", u, b.math("DIVIDE", b.math("SUBTRACT", sides, 1.5), sides))
    # compared per point first, then "any point of the face" (a face's mean of 0 / 1)
    face_closes = b.compare("GREATER_THAN", b.on_domain(b.on_domain(last_side, "POINT"), "FACE"), 0.0)
    at_zero = b.compare("LESS_THAN", u, b.math("DIVIDE", 0.5, sides))
    wrap = b.out("FunctionNodeBooleanMath", [(0, face_closes), (1, at_zero)], operation="AND")
    u_corner = b.math("ADD", u, wrap)
    return b.out("ShaderNodeCombineXYZ", [(0, u_corner), (1, b.attribute("tg_v"))])


def _place_collars(b, skeleton, thickness):
    """A thick lateral's lead and collar end (core/chains.py ``_slide_kernel``): copies of
    nodes on its parent, slid along their span (``tg_slide``, x Thickness) from the current
    pose, so the collar follows a dragged limb."""
    slide = b.attribute("tg_slide")
    pos = b.out("GeometryNodeInputPosition")
    following = b.node("GeometryNodeSampleIndex", [("Geometry", skeleton), ("Value", pos),
                                                   ("Index", b.imath("ADD", b.out("GeometryNodeInputIndex"), 1))],
                       data_type="FLOAT_VECTOR", domain="POINT", clamp=True).outputs[0]
    step = b.vmath("SUBTRACT", following, pos)
    span = b.vmath("LENGTH", step)
    along = b.vmath("NORMALIZE", step)
    far = b.math("MULTIPLY", b.math("ABSOLUTE", slide), thickness)
    lead = b.vmath("SUBTRACT", following, b.vmath("SCALE", along, scale=b.math("MINIMUM", far, span)))
    collar = b.vmath("ADD", pos, b.vmath("SCALE", along, scale=b.math("MINIMUM", far, b.math("MULTIPLY", span, 0.5))))
    is_lead = b.compare("GREATER_THAN", slide, 0.0)
    placed = b.switch("VECTOR", is_lead, collar, lead)
    moved = b.out("GeometryNodeSetPosition", [("Geometry", skeleton), ("Selection", b.compare("GREATER_THAN", far, 0.0)),
                                              ("Position", placed)])
    # a lead now lies next to its fork: the bark there follows the fork's node (skinning), not
    # the node it copies (its position in the skeleton mesh, so the skeleton reads back)
    fork_node = b.node("GeometryNodeSampleIndex", [("Geometry", skeleton), ("Value", b.attribute("tg_node", "INT")),
                                                   ("Index", b.imath("ADD", b.out("GeometryNodeInputIndex"), 1))],
                       data_type="INT", domain="POINT", clamp=True).outputs[0]
    return b.out("GeometryNodeStoreNamedAttribute", [("Geometry", moved), ("Selection", is_lead), ("Name", "tg_node"),
                                                     ("Value", fork_node)], data_type="INT", domain="POINT")


def _shift_even_forks(b, skeleton, thickness):
    """An even fork's vertices (``tg_shift`` > 0, core/chains.py ``_slide_kernel``): moved
    that far (x Thickness) across the span into them toward the span out of them, all of
    it from a bend of ``chains.SHIFT_FULL_SINE``, so each child's side is flush with the
    parent's; an even lateral's collar end (< 0) along with its fork copy, by the share of
    the way on to the limb it has left. From the current pose, so a dragged limb keeps
    its crotch."""
    def at(value, step, data_type="FLOAT_VECTOR"):
        index = b.imath("ADD", b.out("GeometryNodeInputIndex"), step)
        return b.node("GeometryNodeSampleIndex", [("Geometry", skeleton), ("Value", value), ("Index", index)],
                      data_type=data_type, domain="POINT", clamp=True).outputs[0]

    pos = b.out("GeometryNodeInputPosition")
    before, after = at(pos, -1), at(pos, 1)
    into = b.vmath("NORMALIZE", b.vmath("SUBTRACT", pos, before))
    out = b.vmath("SUBTRACT", after, pos)
    across = b.vmath("SUBTRACT", out, b.vmath("SCALE", into, scale=b.vmath("DOT_PRODUCT", out, into)))
    bend = b.math("DIVIDE", b.vmath("LENGTH", across), b.math("MAXIMUM", b.vmath("LENGTH", out), 1e-12))
    way = b.vmath("SCALE", b.vmath("NORMALIZE", across), scale=b.math("MINIMUM", b.math("DIVIDE", bend,
                                                                                        chains.SHIFT_FULL_SINE), 1.0))
    shift = b.attribute("tg_shift")
    left = b.math("SUBTRACT", 1.0, b.math("DIVIDE", b.vmath("DISTANCE", pos, before),
                                          b.math("MAXIMUM", b.vmath("DISTANCE", after, before), 1e-12)))
    end_way = b.vmath("SCALE", at(way, -1), scale=b.math("MULTIPLY", left, -1.0))
    direction = b.switch("VECTOR", b.compare("LESS_THAN", shift, 0.0), way, end_way)
    offset = b.vmath("SCALE", direction, scale=b.math("MULTIPLY", shift, thickness))
    moved = b.compare("GREATER_THAN", b.math("ABSOLUTE", shift), 0.0)
    return b.out("GeometryNodeSetPosition", [("Geometry", skeleton), ("Selection", moved), ("Offset", offset)])


def _weld_collars(b, original, skeleton, thickness):
    """A collared side limb's lead, fork copy and collar end (``tg_weld`` > 0, core/chains.py
    ``_weld_collars``): moved that far (x Thickness) across the parent toward the limb, the
    way worked out from the unmoved skeleton (``original``) at the fork copy: across the
    parent's span into the fork, toward the limb's first own vertex. From the current pose,
    so a dragged limb keeps its weld."""
    slide = b.attribute("tg_slide")
    # the fork copy works from itself, its lead (the vertex before it) from the vertex after, its
    # collar's end (after it) from the vertex before
    step = b.imath("SUBTRACT", b.switch("INT", b.compare("GREATER_THAN", slide, 0.0), 0, 1),
                   b.switch("INT", b.compare("LESS_THAN", slide, 0.0), 0, 1))
    fork_copy = b.imath("ADD", b.out("GeometryNodeInputIndex"), step)

    def at(step):
        return b.node("GeometryNodeSampleIndex", [("Geometry", original), ("Value", b.out("GeometryNodeInputPosition")),
                                                  ("Index", b.imath("ADD", fork_copy, step))],
                      data_type="FLOAT_VECTOR", domain="POINT", clamp=True).outputs[0]

    fork = at(0)
    into = b.vmath("NORMALIZE", b.vmath("SUBTRACT", fork, at(-1)))
    out = b.vmath("SUBTRACT", at(2), fork)
    across = b.vmath("NORMALIZE", b.vmath("SUBTRACT", out, b.vmath("SCALE", into, scale=b.vmath("DOT_PRODUCT", out,
                                                                                                 into))))
    weld = b.attribute("tg_weld")
    offset = b.vmath("SCALE", across, scale=b.math("MULTIPLY", weld, thickness))
    return b.out("GeometryNodeSetPosition", [("Geometry", skeleton), ("Selection", b.compare("GREATER_THAN", weld, 0.0)),
                                             ("Offset", offset)])


def _tube_is(b, kind):
    """Per spline: is its chain's tube (``tg_tube``, core/chains.py ``tube_classes``) ``kind``?"""
    return b.compare("EQUAL", b.on_domain(b.attribute("tg_tube", "INT"), "CURVE", "INT"), kind, "INT")


def _sweep(b, curve, sides):
    """The tubes of ``curve``'s splines: a circle of ``sides`` swept along each, scaled by
    ``tg_radius``, caps closed, with its UV map."""
    mesh = b.out("GeometryNodeCurveToMesh", [("Curve", curve), ("Profile Curve", _profile(b, sides)),
                                             ("Scale", b.attribute("tg_radius")), ("Fill Caps", True)])
    mesh = b.store(mesh, UV_NAME, _bark_uv(b, sides), "FLOAT2", "CORNER")
    # the material before the two sweeps are joined: set after, the join leaves an empty slot
    return b.out("GeometryNodeSetMaterial", [("Geometry", mesh), ("Material", materials.bark_material())])


def _collars(b, skeleton, thickness):
    """Step 0 of the bark: the collars' copies slid, the even forks shifted, the side limbs welded."""
    moved = _shift_even_forks(b, _place_collars(b, skeleton, thickness), thickness)
    return _weld_collars(b, skeleton, moved, thickness)


def _bark(b, skeleton, inp):
    detail = inp.outputs["Detail"]
    collars = nested_group(".TreeGrowth Collars",
                           [("Skeleton", "NodeSocketGeometry"), ("Thickness", "NodeSocketFloat")],
                           [("Skeleton", "NodeSocketGeometry")], _collars)
    skeleton = b.group(collars, [skeleton, inp.outputs["Thickness"]]).outputs[0]
    curve = b.out("GeometryNodeMeshToCurve", [("Mesh", skeleton)])
    tolerance = b.math("DIVIDE", KEEP_TOLERANCE, b.math("POWER", b.math("MAXIMUM", detail, 0.02), 1.5))
    drop = b.compare("LESS_THAN", b.attribute("tg_keep"), tolerance)
    curve = b.out("GeometryNodeDeleteGeometry", [("Geometry", curve), ("Selection", drop)], domain="POINT")
    # node ids do not interpolate: carry each control point's index (which does, linearly)
    # and look the nearest control point's node up once the curve is resampled
    control = b.store(curve, "tg_param", b.out("GeometryNodeInputIndex"))
    # Bézier with automatic handles: smooth through the kept nodes, and unlike Catmull-Rom
    # it does not overshoot where a short span meets a long one (left by the simplification)
    curve = b.out("GeometryNodeCurveSplineType", [("Curve", control)], spline_type="BEZIER")
    curve = b.out("GeometryNodeCurveSetHandles", [("Curve", curve)], handle_type="AUTO", mode={"LEFT", "RIGHT"})
    detail_root = b.math("SQRT", detail)
    smooth = b.math("MAXIMUM", b.math("ROUND", b.math("MULTIPLY", inp.outputs["Smoothness"], detail_root)), 1.0)
    curve = b.out("GeometryNodeSetSplineResolution", [("Curve", curve), ("Resolution", smooth)])
    # a twig's chain (``tg_tube``): TWIG_RINGS times fewer sides and as many times the rings (as
    # far as the sides go down: the same triangles), so its bends read as curves, not kinks
    sides = b.math("MAXIMUM", b.math("ROUND", b.math("MULTIPLY", inp.outputs["Sides"], detail_root)), 3.0)
    twig_sides = b.math("MAXIMUM", b.math("ROUND", b.math("DIVIDE", sides, TWIG_RINGS)), 3.0)
    twig_rings = b.math("ROUND", b.math("MULTIPLY", smooth, b.math("DIVIDE", sides, twig_sides)))
    curve = b.out("GeometryNodeSetSplineResolution", [("Curve", curve), ("Selection", _tube_is(b, chains.TWIG)),
                                                      ("Resolution", twig_rings)])
    trunk_res = b.on_domain(b.attribute("tg_res", "INT"), "CURVE", "INT")
    curve = b.out("GeometryNodeSetSplineResolution",
                  [("Curve", curve), ("Selection", b.compare("GREATER_THAN", trunk_res, 0, "INT")),
                   ("Resolution", b.out("FunctionNodeIntegerMath", [(0, trunk_res), (1, smooth)],
                                        operation="MAXIMUM"))])
    curve = b.out("GeometryNodeResampleCurve", [("Curve", curve), ("Mode", "Evaluated")])
    nearest = b.out("FunctionNodeFloatToInt", [(0, b.attribute("tg_param"))], rounding_mode="ROUND")
    node_id = b.node("GeometryNodeSampleIndex", [("Geometry", control), ("Value", b.attribute("tg_node", "INT")),
                                                 ("Index", nearest)], data_type="INT", domain="POINT", clamp=True)
    curve = b.store(curve, "tg_node", node_id.outputs[0], "INT")
    flare = b.math("ADD", 1.0, b.math("MULTIPLY", inp.outputs["Flare"],
                                      b.math("EXPONENT", b.math("DIVIDE", b.attribute("tg_base"), -1.2))))
    radius = b.math("MULTIPLY", b.math("MULTIPLY", b.attribute("tg_radius"), inp.outputs["Thickness"]), flare)
    curve = b.store(curve, "tg_radius", radius)
    curve = b.remove(curve, INTERNAL)
    bough_sides = b.math("ROUND", b.math("MULTIPLY", sides, BOUGH_SIDES))
    twigs = b.node("GeometryNodeSeparateGeometry", [("Geometry", curve), ("Selection", _tube_is(b, chains.TWIG))],
                   domain="CURVE")
    boughs = b.node("GeometryNodeSeparateGeometry", [("Geometry", twigs.outputs["Inverted"]),
                                                     ("Selection", _tube_is(b, chains.BOUGH))], domain="CURVE")
    mesh = b.node("GeometryNodeJoinGeometry")
    tube = nested_group(".TreeGrowth Tube", [("Curve", "NodeSocketGeometry"), ("Sides", "NodeSocketFloat")],
                        [("Mesh", "NodeSocketGeometry")], _sweep)
    for part, part_sides in ((boughs.outputs["Inverted"], sides), (twigs.outputs["Selection"], twig_sides),
                             (boughs.outputs["Selection"], bough_sides)):
        b.links.new(b.group(tube, [part, part_sides]).outputs[0], mesh.inputs[0])
    mesh = b.remove(mesh.outputs[0], ("tg_tube",))
    angle = b.math("MULTIPLY", b.attribute("tg_u"), 2.0 * math.pi)
    r = b.attribute("tg_radius")
    bark = b.out("ShaderNodeCombineXYZ", [(0, b.math("MULTIPLY", b.math("COSINE", angle), r)),
                                          (1, b.math("MULTIPLY", b.math("SINE", angle), r)),
                                          (2, b.attribute("tg_length"))])
    mesh = b.store(mesh, "tg_bark", bark, "FLOAT_VECTOR")
    mesh = b.remove(mesh, ("tg_u", "tg_v", "tg_length"))
    return b.out("GeometryNodeSetShadeSmooth", [("Mesh", mesh)])


# -- leaves ----------------------------------------------------------------------------
def _builtin_leaf(b):
    """A small folded blade, 8 triangles: stalk at the origin, tip at +X (length 1), face up.

    Swept from two lines (Curve to Mesh) rather than a Grid primitive, whose empty
    material slot would end up in every tree's material list."""
    def line(start, end, count):
        straight = b.out("GeometryNodeCurvePrimitiveLine", [("Start", start), ("End", end)])
        return b.out("GeometryNodeResampleCurve", [("Curve", straight), ("Count", count)])

    mesh = b.out("GeometryNodeCurveToMesh", [("Curve", line((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 4)),
                                             ("Profile Curve", line((0.0, -0.21, 0.0), (0.0, 0.21, 0.0), 3))])
    pos = b.node("ShaderNodeSeparateXYZ", [(0, b.out("GeometryNodeInputPosition"))])
    x = pos.outputs["X"]
    across = b.math("MULTIPLY", pos.outputs["Z"], -1.0)  # the sweep lays the profile's y along -z
    uv = b.out("ShaderNodeCombineXYZ", [(0, x), (1, b.math("ADD", b.math("DIVIDE", across, 0.42), 0.5))])
    mesh = b.store(mesh, UV_NAME, uv, "FLOAT2", "CORNER")
    width = b.math("POWER", b.math("MULTIPLY", 4.0, b.math("MULTIPLY", x, b.math("SUBTRACT", 1.0, x))), 0.8)
    y = b.math("MULTIPLY", across, width)
    z = b.math("SUBTRACT", b.math("MULTIPLY", b.math("ABSOLUTE", y), 0.45),
               b.math("MULTIPLY", b.math("MULTIPLY", x, x), 0.12))
    mesh = b.out("GeometryNodeSetPosition", [("Geometry", mesh),
                                             ("Position", b.out("ShaderNodeCombineXYZ", [(0, x), (1, y), (2, z)]))])
    mesh = b.out("GeometryNodeMergeByDistance", [("Geometry", mesh), ("Distance", 1e-5)])
    mesh = b.out("GeometryNodeSetShadeSmooth", [("Mesh", mesh), ("Shade Smooth", False)])
    return b.out("GeometryNodeSetMaterial", [("Geometry", mesh), ("Material", materials.leaf_material())])


def _leaf_instance(b, leaf_object, leaf_collection):
    """The leaf to instance, and whether to pick among a collection's children."""
    collection = b.out("GeometryNodeCollectionInfo", [("Collection", leaf_collection),
                                                      ("Separate Children", True), ("Reset Children", True)])
    has_collection = b.compare("GREATER_THAN", b.node("GeometryNodeAttributeDomainSize", [("Geometry", collection)],
                                                      component="INSTANCES").outputs["Instance Count"], 0, "INT")
    own = b.node("GeometryNodeObjectInfo", [("Object", leaf_object), ("As Instance", True)],
                 transform_space="ORIGINAL").outputs["Geometry"]
    has_own = b.compare("GREATER_THAN", b.node("GeometryNodeAttributeDomainSize", [("Geometry", own)],
                                               component="INSTANCES").outputs["Instance Count"], 0, "INT")
    leaf = b.switch("GEOMETRY", has_own, _builtin_leaf(b), own)
    return b.switch("GEOMETRY", has_collection, leaf, collection), has_collection


def _leaf_rotation(b, orientation, direction, position, seed, index):
    """One rotation per orientation mode (Leaf Orientation picks): the leaf's +X is its
    blade, +Z its face."""
    up = (0.0, 0.0, 1.0)
    scatter = b.vmath("NORMALIZE", b.random("FLOAT_VECTOR", (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), seed, index))
    side = b.vmath("NORMALIZE", b.vmath("CROSS_PRODUCT", direction, scatter))

    def facing_up(blade):
        """+X along ``blade``, then turned about it until +Z is as close to up as it gets."""
        along_blade = b.out("FunctionNodeAlignRotationToVector", [("Vector", blade)], axis="X", pivot_axis="AUTO")
        return b.out("FunctionNodeAlignRotationToVector", [("Rotation", along_blade), ("Vector", up)],
                     axis="Z", pivot_axis="X")

    # blades roughly level, drooping a little, spread around the twig (a stalk bends them so)
    along = b.vmath("NORMALIZE", b.vmath("ADD", b.vmath("NORMALIZE", b.vmath(
        "MULTIPLY", b.vmath("ADD", direction, b.vmath("SCALE", side, scale=1.2)), (1.0, 1.0, 0.0))),
        (0.0, 0.0, -0.35)))
    flat = b.vmath("MULTIPLY", side, (1.0, 1.0, 0.0))
    up_blade = b.vmath("NORMALIZE", b.vmath("ADD", flat, (0.0, 0.0, 0.05)))
    radial = b.vmath("NORMALIZE", b.vmath("MULTIPLY", position, (1.0, 1.0, 0.0)))
    outward = b.vmath("NORMALIZE", b.vmath("ADD", b.vmath("ADD", radial, b.vmath("SCALE", side, scale=0.5)),
                                           (0.0, 0.0, 0.15)))
    euler = b.random("FLOAT_VECTOR", (0.0, 0.0, 0.0), (2 * math.pi,) * 3, seed,
                     b.imath("ADD", index, 7919))
    rotations = (facing_up(along),
                 b.out("FunctionNodeAlignRotationToVector", [
                     ("Rotation", b.out("FunctionNodeAlignRotationToVector", [("Vector", up_blade)], axis="X",
                                        pivot_axis="Z")), ("Vector", up)], axis="Z", pivot_axis="X"),
                 facing_up(outward),
                 b.out("FunctionNodeEulerToRotation", [("Euler", euler)]))
    switch = b.node("GeometryNodeIndexSwitch", data_type="ROTATION")
    while len(switch.index_switch_items) < len(rotations):
        switch.index_switch_items.new()
    b.links.new(b.imath("MINIMUM", b.imath("MAXIMUM", orientation, 0),
                        len(rotations) - 1), switch.inputs["Index"])
    for i, rotation in enumerate(rotations):
        b.links.new(rotation, switch.inputs[i + 1])
    return switch.outputs[0]


def _leaves(b, skeleton, inp):
    seed = inp.outputs["Leaf Seed"]
    detail_root = b.math("SQRT", b.math("MAXIMUM", inp.outputs["Detail"], 0.02))
    edges = b.node("GeometryNodeInputMeshEdgeVertices")

    def at_vertex(value, index, data_type):
        return b.out("GeometryNodeSampleIndex", [("Geometry", skeleton), ("Value", value), ("Index", index)],
                     data_type=data_type, domain="POINT")

    rest = b.attribute("tg_rest", "FLOAT_VECTOR")
    rest_length = b.vmath("DISTANCE", at_vertex(rest, edges.outputs["Vertex Index 1"], "FLOAT_VECTOR"),
                          at_vertex(rest, edges.outputs["Vertex Index 2"], "FLOAT_VECTOR"))
    edge_index = b.out("GeometryNodeInputIndex")
    expected = b.math("MULTIPLY", b.math("MULTIPLY", inp.outputs["Leaf Density"], detail_root), rest_length)
    count = b.math("FLOOR", b.math("ADD", expected, b.random("FLOAT", 0.0, 1.0, seed, edge_index)))
    twiggy = b.compare("LESS_EQUAL", b.on_domain(b.attribute("tg_twig"), "EDGE"), inp.outputs["Leaf Reach"])
    wanted = b.out("FunctionNodeBooleanMath", [(0, twiggy), (1, inp.outputs["Leaves"])], operation="AND")
    mesh = b.store(skeleton, "tg_a", edges.outputs["Position 1"], "FLOAT_VECTOR", "EDGE")
    mesh = b.store(mesh, "tg_b", edges.outputs["Position 2"], "FLOAT_VECTOR", "EDGE")
    mesh = b.store(mesh, "tg_leaf_node", at_vertex(b.attribute("tg_node", "INT"), edges.outputs["Vertex Index 2"],
                                                   "INT"), "INT", "EDGE")
    mesh = b.store(mesh, "tg_count", count, "INT", "EDGE")
    points = b.out("GeometryNodeMeshToPoints", [("Mesh", mesh), ("Selection", wanted)], mode="EDGES")
    points = b.node("GeometryNodeDuplicateElements", [("Geometry", points), ("Amount", b.attribute("tg_count", "INT"))],
                    domain="POINT").outputs["Geometry"]
    index = b.out("GeometryNodeInputIndex")
    a, tip = b.attribute("tg_a", "FLOAT_VECTOR"), b.attribute("tg_b", "FLOAT_VECTOR")
    t = b.random("FLOAT", 0.0, 1.0, seed, b.imath("ADD", index, 104729))
    span = b.vmath("SUBTRACT", tip, a)
    position = b.vmath("ADD", a, b.vmath("SCALE", span, scale=t))
    points = b.out("GeometryNodeSetPosition", [("Geometry", points), ("Position", position)])
    direction = b.vmath("NORMALIZE", span)
    turn = nested_group(".TreeGrowth Leaf Rotation",
                        [("Orientation", "NodeSocketInt"), ("Direction", "NodeSocketVector"),
                         ("Position", "NodeSocketVector"), ("Seed", "NodeSocketInt"), ("Index", "NodeSocketInt")],
                        [("Rotation", "NodeSocketRotation")], _leaf_rotation)
    rotation = b.group(turn, [inp.outputs["Leaf Orientation"], direction, b.out("GeometryNodeInputPosition"),
                              seed, index]).outputs[0]
    variation = inp.outputs["Size Variation"]
    size = b.math("MULTIPLY", b.math("DIVIDE", inp.outputs["Leaf Size"], detail_root),
                  b.math("ADD", 1.0, b.math("MULTIPLY", variation,
                                            b.random("FLOAT", -1.0, 1.0, seed, b.imath("ADD", index, 15485863)))))
    points = b.store(points, "tg_node", b.attribute("tg_leaf_node", "INT"), "INT")
    points = b.store(points, "tg_leaf_tint", b.random("FLOAT", 0.0, 1.0, seed, b.imath("ADD", index, 32452843)))
    which = nested_group(".TreeGrowth Leaf", [("Leaf Object", "NodeSocketObject"),
                                              ("Leaf Collection", "NodeSocketCollection")],
                         [("Leaf", "NodeSocketGeometry"), ("Pick", "NodeSocketBool")], _leaf_instance)
    leaf, pick = b.group(which, [inp.outputs["Leaf Object"], inp.outputs["Leaf Collection"]]).outputs[:2]
    instances = b.out("GeometryNodeInstanceOnPoints", [
        ("Points", points), ("Instance", leaf), ("Pick Instance", pick),
        ("Instance Index", b.random("INT", 0, 1 << 20, seed, b.imath("ADD", index, 49979687))),
        ("Rotation", rotation), ("Scale", b.out("ShaderNodeCombineXYZ", [(0, size), (1, size), (2, size)]))])
    leaves = b.out("GeometryNodeRealizeInstances", [("Geometry", instances)])
    # only now: the rotation and scale fields above read tg_a / tg_b on the points
    return b.remove(leaves, ("tg_a", "tg_b", "tg_leaf_node", "tg_count", "tg_tube") + INTERNAL
                    + ("tg_radius", "tg_length", "tg_v", "tg_depth"))


class _Named:
    """Stands for the tree group's input node inside a nested group: ``outputs[name]``."""

    def __init__(self, names, sockets):
        self.outputs = dict(zip(names, sockets))


def _part(b, name, build, inputs, inp, skeleton):
    """``build(b, skeleton, inp)`` (the bark, the leaves) as a nested group reading the tree
    group's ``inputs`` by name; returns its geometry."""
    types = {spec[0]: spec[1] for spec in INPUTS}
    group = nested_group(name, [("Skeleton", "NodeSocketGeometry")] + [(k, types[k]) for k in inputs],
                         [("Geometry", "NodeSocketGeometry")],
                         lambda nb, skeleton, *values: build(nb, skeleton, _Named(inputs, values)))
    return b.group(group, [skeleton] + [inp.outputs[k] for k in inputs]).outputs[0]


BARK_INPUTS = ("Detail", "Thickness", "Smoothness", "Sides", "Flare")
LEAF_INPUTS = ("Leaf Seed", "Detail", "Leaf Density", "Leaf Reach", "Leaves", "Leaf Size", "Size Variation",
               "Leaf Orientation", "Leaf Object", "Leaf Collection")


def _build(group):
    b = _Builder(group)
    inp = b.node("NodeGroupInput")
    out = b.node("NodeGroupOutput")
    skeleton = inp.outputs["Geometry"]
    joined = b.node("GeometryNodeJoinGeometry")
    b.links.new(_part(b, ".TreeGrowth Leaves", _leaves, LEAF_INPUTS, inp, skeleton), joined.inputs[0])
    b.links.new(_part(b, ".TreeGrowth Bark", _bark, BARK_INPUTS, inp, skeleton), joined.inputs[0])
    b.links.new(joined.outputs[0], out.inputs["Geometry"])


def tree_group() -> bpy.types.NodeTree:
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


tube_group = tree_group  # the old name


def _socket_id(group, name):
    for item in group.interface.items_tree:
        if getattr(item, "in_out", None) == "INPUT" and item.name == name:
            return item.identifier
    raise TreeGrowthError(f"the tree's modifier has no input {name!r} (was its node group edited?)")


def tree_modifier(obj):
    mod = obj.modifiers.get(MODIFIER_NAME)
    if mod is None or mod.type != "NODES" or mod.node_group is None:
        raise TreeGrowthError(f"{obj.name!r} has lost its '{MODIFIER_NAME}' modifier: regrow the tree")
    return mod


def add_tree_modifier(obj, look=None, **values):
    """The bark-and-leaves modifier on ``obj`` (first in the stack), set to ``look``."""
    mod = obj.modifiers.get(MODIFIER_NAME)
    if mod is None:
        mod = obj.modifiers.new(MODIFIER_NAME, "NODES")
        if len(obj.modifiers) > 1:  # bark first: the user's own modifiers work on it
            obj.modifiers.move(len(obj.modifiers) - 1, 0)
    mod.node_group = tree_group()
    look = look if look is not None else Look()
    if isinstance(look, dict):
        look = make_look(**look)
    set_look(obj, **{**{f: getattr(look, f) for f in SOCKETS}, **values})
    return mod


def check_look(values: dict):
    """Validated look values as (socket values by field, pointers by field); raises
    TreeGrowthError naming the setting. ``detail`` may be a level name or a share."""
    values = {LEGACY.get(k, k): v for k, v in values.items() if v is not None}
    pointers = {k: values.pop(k) for k in list(values) if k in POINTERS}
    unknown = sorted(set(values) - set(SOCKETS))
    if unknown:
        raise TreeGrowthError(f"unknown look setting(s): {', '.join(unknown)}; known: "
                              f"{', '.join(list(SOCKETS) + list(POINTERS))}")
    share = values.pop("detail") if not isinstance(values.get("detail", "high"), str) else None
    make_look(**values)  # names, types and ranges
    if share is not None:
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.02 <= float(share) <= 1.0:
            raise TreeGrowthError(f"detail must be high, medium, low or a share between 0.02 and 1, not {share!r}")
        values["detail"] = float(share)
    for field, value in pointers.items():
        kind = bpy.types.Object if field == "leaf_object" else bpy.types.Collection
        if not isinstance(value, kind):
            raise TreeGrowthError(f"{field} must be a Blender {kind.__name__.lower()}, not {value!r}")
    return {k: _socket_value(k, v) for k, v in values.items()}, pointers


def set_look(obj, **values):
    """Set look settings (``core.look.Look`` field names, plus ``leaf_object`` /
    ``leaf_collection``) on the tree's modifier, in place; all validated before any is set."""
    mod = tree_modifier(obj)
    sockets, pointers = check_look(values)
    for field, value in sockets.items():
        compat.set_modifier_input(mod, _socket_id(mod.node_group, SOCKETS[field]), value)
    for field, value in pointers.items():
        compat.set_modifier_input(mod, _socket_id(mod.node_group, POINTERS[field][0]), value)
    obj.update_tag()


def get_look(obj, field):
    """The modifier's value for a look field (``detail`` as a share, orientation as its name)."""
    field = LEGACY.get(field.lower(), field.lower())
    mod = tree_modifier(obj)
    name = POINTERS[field][0] if field in POINTERS else SOCKETS[field]
    value = compat.get_modifier_input(mod, _socket_id(mod.node_group, name))
    if field == "leaf_orientation":
        return LEAF_ORIENTATIONS[max(0, min(int(value), len(LEAF_ORIENTATIONS) - 1))]
    return value


# the old tube modifier's API, still used by the sidebar and the drag tool
def set_tube_inputs(obj, **values):
    set_look(obj, **{k.lower(): v for k, v in values.items() if k.lower() != "caps"})


def get_tube_input(obj, name):
    return get_look(obj, name)


add_tube_modifier = add_tree_modifier
