"""A procedural bark material: no image file, driven by the tube mesh's ``UVMap``.

The UV map has u around a branch (0..1) and v along it in circumferences. The shader
puts the point on a unit-circumference cylinder, (cos 2πu, sin 2πu)/2π and v, so every
noise is seamless around the branch and keeps its aspect; the furrows are |sin| bands
with a whole number of ridges around, bent by that noise.
"""
import math

import bpy

MATERIAL_NAME = "TreeGrowth Bark"
VERSION_KEY = "tree_growth_version"
MATERIAL_VERSION = 1
UV_NAME = "UVMap"
RIDGES = 7                       # furrows around a branch (a whole number: seamless at u = 0/1)
FURROW = (0.055, 0.036, 0.024, 1.0)
RIDGE = (0.30, 0.24, 0.18, 1.0)


class _Shader:
    def __init__(self, tree):
        self.nodes, self.links = tree.nodes, tree.links
        self.count = 0

    def node(self, kind, inputs=(), **props):
        node = self.nodes.new(kind)
        for key, value in props.items():
            setattr(node, key, value)
        for socket, value in inputs:
            if isinstance(value, bpy.types.NodeSocket):
                self.links.new(value, node.inputs[socket])
            else:
                node.inputs[socket].default_value = value
        node.location = (-200 * (self.count // 6) - 300, -180 * (self.count % 6))
        self.count += 1
        return node

    def math(self, op, a, b=0.0):
        return self.node("ShaderNodeMath", [(0, a), (1, b)], operation=op).outputs[0]


def _cylinder_coordinates(s):
    uv = s.node("ShaderNodeUVMap", uv_map=UV_NAME).outputs["UV"]
    sep = s.node("ShaderNodeSeparateXYZ", [(0, uv)])
    angle = s.math("MULTIPLY", sep.outputs["X"], 2.0 * math.pi)
    x = s.math("MULTIPLY", s.math("COSINE", angle), 0.5 / math.pi)
    y = s.math("MULTIPLY", s.math("SINE", angle), 0.5 / math.pi)
    return s.node("ShaderNodeCombineXYZ", [(0, x), (1, y), (2, sep.outputs["Y"])]).outputs[0], sep.outputs["X"]


def _build(material):
    tree = material.node_tree
    tree.nodes.clear()
    s = _Shader(tree)
    coords, u = _cylinder_coordinates(s)
    warp = s.node("ShaderNodeTexNoise", [("Vector", coords), ("Scale", 2.5), ("Detail", 3.0)]).outputs["Fac"]
    grain = s.node("ShaderNodeTexNoise", [("Vector", coords), ("Scale", 18.0), ("Detail", 6.0)]).outputs["Fac"]
    # furrows: |sin(π·RIDGES·u + warp)|, a whole number of them around the branch
    phase = s.math("ADD", s.math("MULTIPLY", u, math.pi * RIDGES), s.math("MULTIPLY", warp, 4.0))
    ridges = s.math("POWER", s.math("ABSOLUTE", s.math("SINE", phase)), 0.6)
    height = s.node("ShaderNodeMix", [("Factor", 0.3), ("A", ridges), ("B", grain)], data_type="FLOAT",
                    clamp_factor=True).outputs["Result"]
    ramp = s.node("ShaderNodeValToRGB", [("Fac", height)])
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[0].color = 0.25, FURROW
    ramp.color_ramp.elements[1].position, ramp.color_ramp.elements[1].color = 0.8, RIDGE
    bump = s.node("ShaderNodeBump", [("Height", height), ("Strength", 0.6), ("Distance", 0.02)])
    bsdf = tree.nodes.get("Principled BSDF") or s.node("ShaderNodeBsdfPrincipled")
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    bsdf.inputs["Roughness"].default_value = 0.85
    out = s.node("ShaderNodeOutputMaterial")
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    bsdf.location, out.location = (200, 0), (500, 0)
    material.diffuse_color = RIDGE      # the viewport's solid-mode colour


def bark_material() -> bpy.types.Material:
    """Get or create the shared bark material (rebuilt only if an older version made it)."""
    material = bpy.data.materials.get(MATERIAL_NAME)
    if material is not None and material.get(VERSION_KEY) == MATERIAL_VERSION:
        return material
    material = material or bpy.data.materials.new(MATERIAL_NAME)
    if material.node_tree is None:  # Blender < 5.0 (5.0 always gives a material nodes)
        material.use_nodes = True
    _build(material)
    material[VERSION_KEY] = MATERIAL_VERSION
    return material
