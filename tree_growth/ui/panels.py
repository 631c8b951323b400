"""The "Tree" tab in the 3D viewport's sidebar."""
import bpy

from ..blender import geometry_nodes, tree_object
from ..core.generators import GENERATORS
from ..core.generators.params import describe


class TREE_PT_grow(bpy.types.Panel):
    bl_label = "Grow Tree"
    bl_idname = "TREE_PT_grow"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Tree"

    def draw(self, context):
        settings = context.scene.tree_growth
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(settings, "generator")
        row = layout.row(align=True)
        row.prop(settings, "seed")
        row.prop(settings, "live", toggle=True, icon="PLAY")
        params = getattr(settings, settings.generator)
        col = layout.column(align=True)
        for name, _default, _meta in describe(GENERATORS[settings.generator]):
            col.prop(params, name)
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("tree.grow", icon="OUTLINER_OB_CURVES")
        row.operator("tree.regrow", icon="FILE_REFRESH")


class TREE_PT_crown(bpy.types.Panel):
    bl_label = "Crown Volume"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Tree"
    bl_parent_id = "TREE_PT_grow"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        settings = context.scene.tree_growth
        layout = self.layout
        layout.use_property_split = True
        layout.prop(settings, "resolution")
        layout.prop(settings, "voxel_mode")
        row = layout.row(align=True)
        row.operator("tree.voxelize", icon="MESH_GRID")
        obj = context.active_object
        preview = bpy.data.objects.get(f"{obj.name} voxels") if obj is not None else None
        if preview is not None and preview.name in context.view_layer.objects:
            row.prop(preview, "hide_viewport", text="")  # toggle the voxel preview


class TREE_PT_shape(bpy.types.Panel):
    bl_label = "Branches"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Tree"
    bl_parent_id = "TREE_PT_grow"

    def draw(self, context):
        settings = context.scene.tree_growth
        layout = self.layout
        layout.use_property_split = True
        layout.prop(settings, "tip_radius")
        layout.prop(settings, "exponent")
        layout.prop(settings, "sides")
        layout.prop(settings, "rings")


class TREE_PT_active_tree(bpy.types.Panel):
    bl_label = "Active Tree"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Tree"

    @classmethod
    def poll(cls, context):
        return tree_object.is_tree(context.active_object)

    def draw(self, context):
        obj = context.active_object
        info = tree_object.tree_info(obj)
        layout = self.layout
        layout.label(text=f"{info.get('nodes', len(obj.data.curves) + 1):,} nodes · "
                          f"{info.get('generator', '?').replace('_', ' ')} · seed {info.get('seed', '?')}")
        mod = obj.modifiers.get(geometry_nodes.MODIFIER_NAME)
        if mod is not None and mod.node_group is not None:
            col = layout.column(align=True)
            col.use_property_split = True
            for item in mod.node_group.interface.items_tree:
                if getattr(item, "in_out", None) == "INPUT" and item.socket_type != "NodeSocketGeometry":
                    col.prop(mod, f'["{item.identifier}"]', text=item.name)
        row = layout.row(align=True)
        row.operator("tree.thicken", text="Thinner", icon="REMOVE").factor = 0.8
        row.operator("tree.thicken", text="Thicker", icon="ADD").factor = 1.25
        if hasattr(bpy.types, "TREE_OT_drag_branches"):
            layout.operator("tree.drag_branches", icon="VIEW_PAN")
        layout.operator("tree.apply_mesh", icon="MESH_DATA")


classes = (TREE_PT_grow, TREE_PT_crown, TREE_PT_shape, TREE_PT_active_tree)
