"""Blender properties derived from the one settings schema (``core.settings``).

Two families of PropertyGroups are built from the same declarations:

- ``TREE_PG_settings`` on every Scene (the settings the next tree grows with) and every
  Object (a tree's own settings, written when it grows; its ``crown`` is a real object
  pointer, so renaming or moving the crown keeps the link). Changes update the tree they
  belong to: look settings in place, the others by a live regrow when Live is on.
- ``TREE_PG_request``: the same settings without callbacks, the Grow operator's redo panel.

``settings_io`` converts between a group and a ``GrowRequest``.
"""
from __future__ import annotations

import bpy

from ..core.generators import GENERATORS
from ..core.settings import SECTIONS, TOP, GrowRequest, Setting, section_settings
from . import growing
from .settings_io import is_quiet, read_request, write_request

_BLENDER_UNITS = {"NONE", "LENGTH", "AREA", "VOLUME", "ROTATION", "TIME", "TIME_ABSOLUTE", "VELOCITY",
                  "ACCELERATION", "MASS", "CAMERA", "POWER", "TEMPERATURE"}

_GENERATOR_LABELS = {
    "space_colonization": ("Space Colonization", "Attraction points fill the crown; branches grow toward them"),
    "fractal": ("Fractal", "Branches split recursively, every one kept inside the crown"),
    "particle_flow": ("Particle Flow", "Particles in the crown attract, merge and flow down to the trunk"),
}
# Static lists: Blender keeps only borrowed references to enum item strings.
GENERATOR_ITEMS = [(name, *_GENERATOR_LABELS.get(name, (name.replace("_", " ").title(), ""))) for name in GENERATORS]
_ENUM_ITEMS = {}
_CHOICE_LABELS = {"mesh": ("Mesh Object", "The mesh object below (or the active mesh)")}


def _enum_items(s: Setting):
    if s.path == "generator":
        return GENERATOR_ITEMS
    key = tuple(s.meta["choices"])
    if key not in _ENUM_ITEMS:
        _ENUM_ITEMS[key] = [(c, *_CHOICE_LABELS.get(c, (c.replace("_", " ").title(), ""))) for c in key]
    return _ENUM_ITEMS[key]


def bpy_property(s: Setting, update=None):
    """The bpy property for one schema setting: its type, default, range, unit and tooltip."""
    common = {"name": s.label, "description": s.meta.get("doc") or ""}
    if update is not None:
        common["update"] = update
    lo, hi, soft = s.meta.get("min"), s.meta.get("max"), s.meta.get("soft")
    limits = {}
    if lo is not None:
        limits["min"] = lo
    if hi is not None:
        limits["max"] = hi
    if soft:
        limits["soft_min"], limits["soft_max"] = soft
    unit = s.meta.get("unit") or "NONE"
    unit = unit if unit in _BLENDER_UNITS else "NONE"
    kind = s.kind
    if kind == "choice":
        return bpy.props.EnumProperty(items=_enum_items(s), default=s.default, **common)
    if kind == "bool":
        return bpy.props.BoolProperty(default=s.default, **common)
    if kind == "int":
        return bpy.props.IntProperty(default=s.default, **common, **limits)
    if kind == "vector":
        return bpy.props.FloatVectorProperty(default=s.default, size=len(s.default),
                                             subtype="XYZ_LENGTH" if unit == "LENGTH" else "XYZ",
                                             unit=unit, **common, **limits)
    if kind == "text":
        return bpy.props.StringProperty(default=s.default, **common)
    return bpy.props.FloatProperty(default=s.default, unit=unit, **common, **limits)


# -- changes on a tree's own settings ----------------------------------------------------
def _changed(section):
    def update(self, context):
        if is_quiet():
            return
        if section == "look":
            growing.apply_look(self.id_data)
        elif section != "options":
            growing.live_regrow(context, self.id_data)
    return update


def _mesh_only(_self, obj):
    return obj.type == "MESH"


# -- the groups ----------------------------------------------------------------------------
def _section_group(prefix, section, with_updates):
    update = _changed(section) if with_updates else None
    annotations = {s.name: bpy_property(s, update) for s in section_settings(section)}
    return type(f"TREE_PG_{prefix}_{section}", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


class _SettingsMethods:
    """Methods every settings group has (presets call ``edit_target``)."""

    def edit_target(self, context):
        """The settings the sidebar edits: the active tree's own, else this scene's."""
        from ..blender import tree_object
        obj = context.active_object
        return obj.tree_growth if tree_object.is_tree(obj) else context.scene.tree_growth

    def request(self) -> GrowRequest:
        return read_request(self)

    def set_request(self, request: GrowRequest) -> None:
        write_request(self, request)


def _settings_group(prefix, with_updates, extra=None):
    sections = [_section_group(prefix, name, with_updates) for name in (*SECTIONS, *GENERATORS)]
    annotations = {name: bpy_property(Setting("", name, default, meta),
                                      _changed("top") if with_updates else None)
                   for name, (default, meta) in TOP.items()}
    for name, cls in zip((*SECTIONS, *GENERATORS), sections):
        annotations[name] = bpy.props.PointerProperty(type=cls)
    annotations.update(extra or {})
    main = type(f"TREE_PG_{prefix}", (_SettingsMethods, bpy.types.PropertyGroup), {"__annotations__": annotations})
    return sections, main


_SETTINGS_SECTIONS, TREE_PG_settings = _settings_group("settings", True, {
    "grown": bpy.props.BoolProperty(options={"HIDDEN"}, description="Written by a grow: these are a tree's own"),
    "crown_object": bpy.props.PointerProperty(
        type=bpy.types.Object, name="Crown Mesh", poll=_mesh_only,
        description="The mesh this tree fills (empty: the active mesh when growing)"),
})
_REQUEST_SECTIONS, TREE_PG_request = _settings_group("request", False)


class TREE_PG_ui(bpy.types.PropertyGroup):
    """Sidebar state that is not a tree setting."""
    live: bpy.props.BoolProperty(
        name="Live", default=False,
        description="Regrow the active tree whenever one of its settings changes "
                    "(immediate up to about 10,000 attraction points)")
    live_error: bpy.props.StringProperty(name="Live Regrow Problem", options={"SKIP_SAVE"})


classes = (*_SETTINGS_SECTIONS, TREE_PG_settings, *_REQUEST_SECTIONS, TREE_PG_request, TREE_PG_ui)


def register():
    bpy.types.Scene.tree_growth = bpy.props.PointerProperty(type=TREE_PG_settings)
    bpy.types.Object.tree_growth = bpy.props.PointerProperty(type=TREE_PG_settings)
    bpy.types.Scene.tree_growth_ui = bpy.props.PointerProperty(type=TREE_PG_ui)


def unregister():
    del bpy.types.Scene.tree_growth_ui
    del bpy.types.Object.tree_growth
    del bpy.types.Scene.tree_growth
