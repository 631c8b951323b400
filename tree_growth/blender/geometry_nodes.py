"""The geometry-nodes group that turns the branch curves into a tube mesh.

Get-or-create by name, so every tree in a file shares one group, and a group a user has
edited keeps their edits (we only build it when it is missing).
"""
import bpy

GROUP_NAME = "TreeGrowth Tubes"
MODIFIER_NAME = "TreeGrowth Tubes"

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


def _build(group):
    nodes, links = group.nodes, group.links
    inp = nodes.new("NodeGroupInput")
    out = nodes.new("NodeGroupOutput")
    resolution = nodes.new("GeometryNodeSetSplineResolution")
    radius_attr = nodes.new("GeometryNodeInputNamedAttribute")
    radius_attr.data_type = "FLOAT"
    radius_attr.inputs["Name"].default_value = "tg_radius"
    scale = nodes.new("ShaderNodeMath")
    scale.operation = "MULTIPLY"
    circle = nodes.new("GeometryNodeCurvePrimitiveCircle")
    circle.mode = "RADIUS"
    circle.inputs["Radius"].default_value = 1.0
    to_mesh = nodes.new("GeometryNodeCurveToMesh")
    smooth = nodes.new("GeometryNodeSetShadeSmooth")

    links.new(inp.outputs["Geometry"], resolution.inputs["Curve"])
    links.new(inp.outputs["Rings"], resolution.inputs["Resolution"])
    links.new(radius_attr.outputs["Attribute"], scale.inputs[0])
    links.new(inp.outputs["Thickness"], scale.inputs[1])
    links.new(inp.outputs["Sides"], circle.inputs["Resolution"])
    links.new(resolution.outputs["Curve"], to_mesh.inputs["Curve"])
    # Scale is evaluated on the curve's points: each branch end gets its own radius.
    links.new(scale.outputs["Value"], to_mesh.inputs["Scale"])
    links.new(circle.outputs["Curve"], to_mesh.inputs["Profile Curve"])
    links.new(inp.outputs["Caps"], to_mesh.inputs["Fill Caps"])
    links.new(to_mesh.outputs["Mesh"], smooth.inputs["Mesh"])
    links.new(smooth.outputs["Mesh"], out.inputs["Geometry"])
    for x, node in enumerate((inp, resolution, to_mesh, smooth, out)):
        node.location = (220 * x, 0)
    radius_attr.location, scale.location, circle.location = (220, -220), (440, -220), (660, -220)


def tube_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is None or group.bl_idname != "GeometryNodeTree":
        group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
        _interface(group)
        _build(group)
    return group


def _socket_id(group, name):
    return next(item.identifier for item in group.interface.items_tree
                if getattr(item, "in_out", None) == "INPUT" and item.name == name)


def add_tube_modifier(obj, sides=8, rings=8, thickness=1.0, caps=True):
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
