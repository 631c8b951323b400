"""Operators: Grow, Regrow, Voxelize preview, Thicken, Apply to Mesh. Thin over blender/ and core/."""
from __future__ import annotations

import bpy

from ..blender import geometry_nodes, tree_object
from ..blender.grow import check_crown_object, grow_tree_object
from .properties import GENERATOR_ITEMS, generator_values


def _settings(context):
    return context.scene.tree_growth


def _crown_for(context):
    """The mesh to grow into: the active mesh, or the crown a selected tree was grown from."""
    obj = context.active_object
    if tree_object.is_tree(obj):
        source = bpy.data.objects.get(tree_object.tree_info(obj).get("source", ""))
        if source is None:
            raise ValueError(f"the crown mesh '{tree_object.tree_info(obj).get('source')}' of this tree is gone")
        return source, obj
    check_crown_object(obj)
    return obj, None


def grow_in_scene(context, generator, seed, replace_selected=True, replace=None):
    """Grow from the sidebar's settings; returns (tree object, a one-line summary)."""
    settings = _settings(context)
    crown, tree = _crown_for(context)
    wm = context.window_manager
    wm.progress_begin(0.0, 1.0)
    try:
        obj, info = grow_tree_object(
            crown, generator=generator, seed=seed, params=generator_values(settings, generator),
            resolution=settings.resolution, voxel_mode=settings.voxel_mode, tip_radius=settings.tip_radius,
            exponent=settings.exponent, sides=settings.sides, rings=settings.rings,
            progress=wm.progress_update)
    finally:
        wm.progress_end()
    replace = replace or (tree if replace_selected else None)
    if replace is not None:  # the new tree takes the old one's place, name and transform
        name, matrix = replace.name, replace.matrix_world.copy()
        data = replace.data
        bpy.data.objects.remove(replace)
        if data.users == 0:
            bpy.data.hair_curves.remove(data)
        obj.name, obj.matrix_world = name, matrix
    for other in context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    geometry_nodes.set_tube_inputs(obj, thickness=settings.thickness)
    seconds = sum(info["seconds"].values())
    return obj, (f"Grew {info['nodes']:,} nodes with {generator.replace('_', ' ')} "
                 f"(seed {seed}) in {seconds:.2f} s")


_live_busy = False


def live_regrow(context, seed=None) -> None:
    """With "Live" on, a changed setting regrows the active tree in place (its own seed
    unless ``seed`` is given: the seed slider itself)."""
    global _live_busy
    settings = _settings(context)
    tree = context.active_object
    if _live_busy or not settings.live or not tree_object.is_tree(tree) or context.mode != "OBJECT":
        return
    _live_busy = True
    try:
        if seed is None:
            seed = int(tree_object.tree_info(tree).get("seed", settings.seed))
        grow_in_scene(context, settings.generator, seed, replace=tree)
    except ValueError as exc:  # e.g. min length above max while a slider moves: keep the tree
        print(f"tree_growth: live regrow skipped: {exc}")
    finally:
        _live_busy = False


def _use_sidebar_generator(op, settings):
    """From the sidebar the generator follows its setting; from Python or the redo panel it
    is whatever was set there."""
    if not op.properties.is_property_set("generator"):
        op.generator = settings.generator


def _grow(op, context, seed, replace=None, sync_seed=False):
    """Run a grow for an operator: report the result, return the operator's status."""
    global _live_busy
    _live_busy = True  # the settings touched here must not trigger a live regrow of their own
    try:
        if sync_seed:
            _settings(context).seed = seed
        _obj, message = grow_in_scene(context, op.generator, seed, op.replace_selected, replace)
    except ValueError as exc:
        op.report({"ERROR"}, str(exc))
        return {"CANCELLED"}
    finally:
        _live_busy = False
    op.report({"INFO"}, message)
    return {"FINISHED"}


class TREE_OT_grow(bpy.types.Operator):
    """Grow a tree whose crown fills the active mesh"""
    bl_idname = "tree.grow"
    bl_label = "Grow Tree"
    bl_options = {"REGISTER", "UNDO"}

    generator: bpy.props.EnumProperty(name="Generator", items=GENERATOR_ITEMS)
    seed: bpy.props.IntProperty(name="Seed", min=0, description="Same seed, same tree")
    replace_selected: bpy.props.BoolProperty(
        name="Replace Selected Tree", default=True,
        description="When a tree is active, replace it instead of adding another")

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        settings = _settings(context)
        _use_sidebar_generator(self, settings)
        if not self.properties.is_property_set("seed"):
            self.seed = settings.seed
        return _grow(self, context, self.seed)


class TREE_OT_regrow(bpy.types.Operator):
    """Grow the active tree again with the next seed, in place"""
    bl_idname = "tree.regrow"
    bl_label = "Regrow"
    bl_options = {"REGISTER", "UNDO"}

    generator: bpy.props.EnumProperty(name="Generator", items=GENERATOR_ITEMS)
    seed: bpy.props.IntProperty(name="Seed", min=0)
    replace_selected: bpy.props.BoolProperty(default=True, options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT" and tree_object.is_tree(context.active_object)

    def execute(self, context):
        tree = context.active_object
        if not tree_object.is_tree(tree):
            self.report({"ERROR"}, "Select a tree made by Grow Tree to regrow it")
            return {"CANCELLED"}
        settings = _settings(context)
        _use_sidebar_generator(self, settings)
        if not self.properties.is_property_set("seed"):  # the next seed after the tree's own
            self.seed = int(tree_object.tree_info(tree).get("seed", settings.seed)) + 1
        return _grow(self, context, self.seed, replace=tree, sync_seed=True)


class TREE_OT_voxelize(bpy.types.Operator):
    """Show the active mesh's crown volume as voxel points (run again to refresh; Hide to toggle)"""
    bl_idname = "tree.voxelize"
    bl_label = "Voxelize"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        from ..blender.mesh_io import read_world_mesh
        from ..blender.voxel_preview import show_voxels
        from ..core import voxelize
        settings = _settings(context)
        try:
            crown, _tree = _crown_for(context)
            volume = voxelize(*read_world_mesh(crown), settings.resolution, settings.voxel_mode)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        preview = show_voxels(volume, name=f"{crown.name} voxels", collection=crown.users_collection[0])
        self.report({"INFO"}, f"{volume.cell_count:,} voxels inside of {volume.shape[0]}×{volume.shape[1]}"
                              f"×{volume.shape[2]}; shown as '{preview.name}'")
        return {"FINISHED"}


class TREE_OT_thicken(bpy.types.Operator):
    """Thicken (factor > 1) or thin (factor < 1) every branch of the active tree"""
    bl_idname = "tree.thicken"
    bl_label = "Thicken Tree"
    bl_options = {"REGISTER", "UNDO"}

    factor: bpy.props.FloatProperty(name="Factor", default=1.25, min=0.01, max=100.0)

    @classmethod
    def poll(cls, context):
        return tree_object.is_tree(context.active_object)

    def execute(self, context):
        obj = context.active_object
        value = geometry_nodes.get_tube_input(obj, "Thickness") * self.factor
        geometry_nodes.set_tube_inputs(obj, thickness=value)
        _settings(context)["thickness"] = value  # keep the slider in step without re-running its update
        return {"FINISHED"}


class TREE_OT_apply_mesh(bpy.types.Operator):
    """Make a mesh object from the active tree's tube mesh (the tree is kept)"""
    bl_idname = "tree.apply_mesh"
    bl_label = "Apply to Mesh"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return tree_object.is_tree(context.active_object)

    def execute(self, context):
        from ..blender.export import apply_to_mesh
        mesh_obj = apply_to_mesh(context.active_object, collection=context.active_object.users_collection[0])
        self.report({"INFO"}, f"Made '{mesh_obj.name}' with {len(mesh_obj.data.vertices):,} vertices")
        return {"FINISHED"}


classes = (TREE_OT_grow, TREE_OT_regrow, TREE_OT_voxelize, TREE_OT_thicken, TREE_OT_apply_mesh)
