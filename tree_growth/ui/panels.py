"""The "Tree" tab in the 3D viewport's sidebar.

The Grow button is at the top; below it the settings the sidebar edits: the active tree's
own (so selecting a tree shows how it was made), or, with no tree active, the settings the
next tree grows with. The same drawing serves the redo panel (F9) of Grow.
"""
import bpy

from ..blender import geometry_nodes, tree_object
from ..core.settings import section_settings
from . import growing


def _target(context):
    return growing.source_settings(context)


def _props(layout, group, section, skip=()):
    col = layout.column(align=True)
    for s in section_settings(section):
        if s.name not in skip:
            col.prop(getattr(group, section), s.name)
    return col


def _draw_crown(layout, settings, tree):
    crown = settings.crown
    layout.prop(crown, "shape")
    if crown.shape == "mesh":
        if hasattr(settings, "crown_object"):
            layout.prop(settings, "crown_object", text="Mesh")
    else:
        _props(layout, settings, "crown", skip=("shape", "location"))


def draw_settings(layout, settings, context, redo=False):
    """Every setting of a group (sidebar or redo panel), grouped as the sidebar groups them."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(settings, "generator")
    layout.prop(settings, "seed")
    for title, draw in (("Crown", lambda box: _draw_crown(box, settings, None)),
                        ("Growth", lambda box: _props(box, settings, settings.generator)),
                        ("Crown Detail", lambda box: _props(box, settings, "voxels")),
                        ("Branch Thickness", lambda box: _props(box, settings, "radii")),
                        ("Bark & Leaves", lambda box: _props(box, settings, "look")),
                        ("Options", lambda box: _props(box, settings, "options"))):
        box = layout.box()
        box.label(text=title)
        draw(box)


class _TreePanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Tree"


class TREE_PT_grow(_TreePanel, bpy.types.Panel):
    bl_label = "Tree"
    bl_idname = "TREE_PT_grow"

    def draw_header_preset(self, _context):
        row = self.layout.row(align=True)
        row.menu("TREE_MT_presets", text=bpy.types.TREE_MT_presets.bl_label)
        row.operator("tree.preset_add", text="", icon="ADD")
        row.operator("tree.preset_add", text="", icon="REMOVE").remove_active = True

    def draw(self, context):
        settings, tree = _target(context)
        ui = context.scene.tree_growth_ui
        layout = self.layout
        row = layout.row(align=True)
        row.scale_y = 1.5
        row.operator("tree.grow", icon="OUTLINER_OB_CURVES", text="Grow Again" if tree else "Grow Tree")
        if tree is not None:
            row.operator("tree.regrow", icon="FILE_REFRESH")
        layout.label(text=f"Settings of '{tree.name}'" if tree else "Settings for the next tree",
                     icon="OBJECT_DATA" if tree else "SCENE_DATA")
        if ui.live_error:
            box = layout.box()
            box.alert = True
            box.label(text=ui.live_error, icon="ERROR")
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(settings, "generator")
        row = layout.row(align=True)
        row.prop(settings, "seed")
        row.prop(ui, "live", toggle=True, icon="PLAY")


class _SectionPanel(_TreePanel):
    bl_parent_id = "TREE_PT_grow"
    section = ""

    def draw(self, context):
        settings, tree = _target(context)
        self.layout.use_property_split = True
        self.layout.use_property_decorate = False
        self.draw_section(context, settings, tree)

    def draw_section(self, context, settings, tree):
        _props(self.layout, settings, self.section)


class TREE_PT_crown(_SectionPanel, bpy.types.Panel):
    bl_label = "Crown"

    def draw_section(self, context, settings, tree):
        layout = self.layout
        _draw_crown(layout, settings, tree)
        _props(layout, settings, "voxels")
        row = layout.row(align=True)
        row.operator("tree.voxelize", icon="MESH_GRID")
        crown = settings.crown_object if settings.crown.shape == "mesh" else None
        crown = crown or (context.active_object if tree is None else None)
        preview = bpy.data.objects.get(f"{crown.name} voxels") if crown is not None else None
        if preview is not None and preview.name in context.view_layer.objects:
            row.prop(preview, "hide_viewport", text="")  # toggle the voxel preview
        layout.prop(settings.options, "hide_crown")


class TREE_PT_growth(_SectionPanel, bpy.types.Panel):
    bl_label = "Growth"

    def draw_section(self, context, settings, tree):
        _props(self.layout, settings, settings.generator)


class TREE_PT_thickness(_SectionPanel, bpy.types.Panel):
    bl_label = "Branch Thickness"
    section = "radii"


class TREE_PT_look(_SectionPanel, bpy.types.Panel):
    bl_label = "Bark & Leaves"
    section = "look"

    def draw_section(self, context, settings, tree):
        _props(self.layout, settings, "look")
        if tree is not None:
            row = self.layout.row(align=True)
            row.operator("tree.thicken", text="Thinner", icon="REMOVE").factor = 0.8
            row.operator("tree.thicken", text="Thicker", icon="ADD").factor = 1.25


class TREE_PT_active_tree(_TreePanel, bpy.types.Panel):
    bl_label = "Active Tree"
    bl_parent_id = "TREE_PT_grow"

    @classmethod
    def poll(cls, context):
        return tree_object.is_tree(context.active_object)

    def draw(self, context):
        obj = context.active_object
        layout = self.layout
        layout.label(text=growing.info_line(obj))
        if obj.modifiers.get(geometry_nodes.MODIFIER_NAME) is None:
            layout.label(text="The bark modifier was removed: Regrow to rebuild it", icon="ERROR")
        if hasattr(bpy.types, "TREE_OT_drag_branches"):
            layout.operator("tree.drag_branches", icon="VIEW_PAN")
        layout.operator("tree.apply_mesh", icon="MESH_DATA")


classes = (TREE_PT_grow, TREE_PT_crown, TREE_PT_growth, TREE_PT_thickness, TREE_PT_look, TREE_PT_active_tree)
