"""Sidebar settings, derived from the generators' parameter dataclasses.

One PropertyGroup per generator is built from ``Params`` metadata (range, tooltip, unit,
choices), so the sidebar can never disagree with the core's defaults and limits.
"""
from __future__ import annotations

import bpy

from ..core.generators import GENERATORS
from ..core.generators.params import describe


_BLENDER_UNITS = {"NONE", "LENGTH", "AREA", "VOLUME", "ROTATION", "TIME", "TIME_ABSOLUTE", "VELOCITY",
                  "ACCELERATION", "MASS"}


def _live_update(self, context):
    from .operators import live_regrow
    live_regrow(context)


def _label(name, meta):
    return meta.get("label") or name.replace("_", " ").title()


def _property_for(name, default, meta):
    """A bpy property matching one dataclass field."""
    common = {"name": _label(name, meta), "description": meta.get("doc") or "", "default": default,
              "update": _live_update}
    lo, hi, soft = meta.get("min"), meta.get("max"), meta.get("soft")
    limits = {}
    if lo is not None:
        limits["min"] = lo
    if hi is not None:
        limits["max"] = hi
    if soft:
        limits["soft_min"], limits["soft_max"] = soft
    unit = meta.get("unit") or "NONE"
    if meta.get("choices"):
        items = [(c, c.replace("_", " ").title(), "") for c in meta["choices"]]
        return bpy.props.EnumProperty(items=items, **common)
    if isinstance(default, bool):
        return bpy.props.BoolProperty(**common)
    if isinstance(default, int):
        return bpy.props.IntProperty(**common, **limits)
    if isinstance(default, tuple):
        return bpy.props.FloatVectorProperty(size=len(default), subtype="XYZ", **common, **limits)
    if unit not in _BLENDER_UNITS:
        unit = "NONE"
    return bpy.props.FloatProperty(**common, **limits, unit=unit)


def _generator_group(gen_name, params_cls):
    annotations = {name: _property_for(name, default, meta) for name, default, meta in describe(params_cls)}
    return type(f"TREE_PG_{gen_name}", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


GENERATOR_GROUPS = {name: _generator_group(name, cls) for name, cls in GENERATORS.items()}


def generator_values(settings, generator) -> dict:
    """The sidebar's values for one generator, as keyword arguments for core.grow()."""
    group = getattr(settings, generator)
    out = {}
    for name, default, _meta in describe(GENERATORS[generator]):
        value = getattr(group, name)
        out[name] = tuple(value) if isinstance(default, tuple) else value
    return out


_LABELS = {"space_colonization": ("Space Colonization", "Attraction points fill the crown; branches grow toward them"),
           "fractal": ("Fractal", "Branches split recursively, every one kept inside the crown"),
           "particle_flow": ("Particle Flow", "Particles in the crown attract, merge and flow down to the trunk")}
# A static list: Blender keeps only borrowed references to enum item strings.
GENERATOR_ITEMS = [(name, *_LABELS.get(name, (name.title(), ""))) for name in GENERATORS]


def _live_seed(self, context):
    from .operators import live_regrow
    live_regrow(context, seed=self.seed)


def _update_thickness(self, context):
    from ..blender import geometry_nodes, tree_object
    obj = context.active_object
    if tree_object.is_tree(obj):
        geometry_nodes.set_tube_inputs(obj, thickness=self.thickness)


def _settings_annotations():
    ann = {name: bpy.props.PointerProperty(type=group) for name, group in GENERATOR_GROUPS.items()}
    ann.update(
        generator=bpy.props.EnumProperty(name="Generator", description="How the tree grows into the crown",
                                         items=GENERATOR_ITEMS),
        seed=bpy.props.IntProperty(name="Seed", description="Same seed, same tree", default=0, min=0,
                                  update=_live_seed),
        live=bpy.props.BoolProperty(
            name="Live", default=False,
            description="Regrow the active tree in place whenever a generator setting changes "
                        "(immediate up to about 10,000 attraction points)"),
        resolution=bpy.props.IntProperty(name="Voxel Resolution", default=128, min=64, max=1024, soft_max=512,
                                         description="Voxels along the crown mesh's longest side "
                                                     "(the thesis used 256; 128 is quicker and plenty for most crowns)"),
        voxel_mode=bpy.props.EnumProperty(
            name="Inside Test", default="robust",
            items=[("robust", "Robust", "Signed crossings, majority over three axes: right for open or "
                                        "self-intersecting meshes"),
                   ("parity", "Parity", "The thesis' one-axis ray parity: exact and fastest on closed meshes")]),
        tip_radius=bpy.props.FloatProperty(name="Tip Radius", default=0.0, min=0.0, max=1.0, unit="LENGTH",
                                           description="Radius of every branch tip; parents follow da Vinci's rule. "
                                                       "0 picks one from the crown's size (0.2 % of its largest side)"),
        exponent=bpy.props.FloatProperty(name="da Vinci Exponent", default=2.0, min=1.5, max=3.0,
                                         soft_min=1.8, soft_max=2.3,
                                         description="r_parent^x = sum of r_child^x; 1.8 to 2.3 in real trees"),
        thickness=bpy.props.FloatProperty(name="Thickness", default=1.0, min=0.01, max=100.0, soft_max=5.0,
                                          update=_update_thickness,
                                          description="Scales every radius of the active tree, in place"),
        sides=bpy.props.IntProperty(name="Sides", default=8, min=3, max=64, soft_max=32,
                                    description="Vertices around each branch"),
        rings=bpy.props.IntProperty(name="Rings", default=8, min=1, max=64, soft_max=32,
                                    description="Segments along each branch"),
        hide_crown=bpy.props.BoolProperty(name="Hide Crown Mesh", default=True,
                                          description="Hide the crown mesh in the viewport after growing "
                                                      "(it is only hidden, never changed)"),
    )
    return ann


TREE_PG_settings = type("TREE_PG_settings", (bpy.types.PropertyGroup,), {"__annotations__": _settings_annotations()})

classes = (*GENERATOR_GROUPS.values(), TREE_PG_settings)


def register():
    bpy.types.Scene.tree_growth = bpy.props.PointerProperty(type=TREE_PG_settings)


def unregister():
    del bpy.types.Scene.tree_growth
