"""Operators: Grow (sidebar, Add ▸ Mesh ▸ Tree), Regrow, Voxelize preview, Thicken, Apply to Mesh, presets.

Errors: a ``TreeGrowthError`` (bad input) is one report line and the operator is cancelled with
the scene as it was; anything else is a bug and is reported as one, traceback in the console.
"""
from __future__ import annotations

import traceback

import bpy
from bl_operators.presets import AddPresetBase

from ..blender import tree_object, warmup
from ..blender.grow import read_crown
from ..core.errors import GrowCancelled, TreeGrowthError
from ..core.settings import PRESET_SUBDIR, PRESET_TARGET, SHIPPED_PRESETS, in_presets, schema, setting
from . import growing
from .properties import TREE_PG_request
from .settings_io import get, group_values, quiet, read_request


def run_safely(op, fn, *args):
    """Call ``fn``; turn bad input into one report line and a bug into a report that says so."""
    try:
        return fn(*args)
    except TreeGrowthError as exc:
        op.report({"ERROR"}, str(exc))
    except Exception as exc:  # noqa: BLE001  (a bug, not the user's input: show it as one)
        traceback.print_exc()
        op.report({"ERROR"}, f"Internal error in tree_growth (a bug; the traceback is in the console): {exc!r}")
    return {"CANCELLED"}


def _status(context, text):
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(text)


class _GrowModal:
    """The modal half of a grow: the job runs on a worker thread, the status bar shows its
    progress, Esc cancels, and the tree is built on Blender's thread when the job is done."""
    _job = None
    _timer = None
    _parts = None  # (request, crown, replace)

    def _run_modal(self, context):
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        _status(context, "Growing tree… (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _stop(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        _status(context, None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()  # the generator stops at its next progress report; its result is dropped
            self._stop(context)
            self.report({"WARNING"}, "Grow cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.done():
            context.window_manager.progress_update(job.fraction)
            _status(context, warmup.grow_status(job.fraction, job.request.generator))
            return {"RUNNING_MODAL"}
        self._stop(context)
        return run_safely(self, self._finish, context)

    def _finish(self, context):
        job = self._job
        if isinstance(job.error, GrowCancelled):
            self.report({"WARNING"}, "Grow cancelled; nothing was changed")
            return {"CANCELLED"}
        if job.error is not None:
            if isinstance(job.error, TreeGrowthError):
                raise job.error
            print(job.error_text)
            raise RuntimeError(f"the grow failed: {job.error!r}")
        request, crown, replace = self._parts
        if job.question is not None:
            _ask_grow_anyway(context, growing.PendingGrow(job, crown, replace))
            return {"CANCELLED"}  # nothing changed yet: a yes is its own undo step
        skeleton, info, _volume = job.result
        with growing.live_paused():
            growing.complete(context, skeleton, info, request, crown, replace, job.timings)
        self.report({"INFO"}, growing.summary(info, request))
        return {"FINISHED"}


def _ask_grow_anyway(context, pending):
    """Ask on Blender's thread, after the job voxelized the crown and found the grow may not fit
    in memory. A popup menu (not invoke_confirm: a modal operator's popup would own the operator
    Blender frees when the modal ends); its Grow Anyway runs TREE_OT_grow_anyway on the kept voxels,
    and closing it leaves the scene as it was."""
    growing.hold_pending(pending)
    lines = pending.message().split("; ")

    def draw(menu, _context):
        layout = menu.layout
        for line in lines:
            layout.label(text=line[:1].upper() + line[1:])
        layout.separator()
        layout.operator_context = "INVOKE_DEFAULT"
        layout.operator(TREE_OT_grow_anyway.bl_idname, text="Grow Anyway", icon="CHECKMARK")
        layout.operator(TREE_OT_grow_anyway.bl_idname, text="Cancel", icon="CANCEL").grow = False
    context.window_manager.popup_menu(draw, title="Grow a very large tree?", icon="WARNING")


class _GrowBase(_GrowModal):
    """A grow whose every setting is in the redo panel (F9)."""
    bl_options = {"REGISTER", "UNDO"}

    request: bpy.props.PointerProperty(type=TREE_PG_request, name="Settings")
    # script conveniences: bpy.ops.tree.grow(seed=9, generator="fractal"); folded into the request
    generator: bpy.props.StringProperty(options={"HIDDEN", "SKIP_SAVE"})
    seed: bpy.props.IntProperty(min=0, options={"HIDDEN", "SKIP_SAVE"})
    over_budget_ok: bpy.props.BoolProperty(
        options={"HIDDEN", "SKIP_SAVE"}, description="The user agreed to grow past the memory budget")

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    # what subclasses decide: the settings to start from, and the tree (if any) to replace
    def source(self, context):
        raise NotImplementedError

    def defaults(self, context, settings, tree) -> dict:
        """{setting path: value} the grow starts from (the sidebar's, or the tree's own)."""
        return group_values(settings)

    def replaces(self, tree):
        return None

    def _setup(self, context):
        """The request: every setting the caller (a script, the redo panel) set, the rest from
        ``defaults``. On redo every setting is set, so the redo panel's values are kept."""
        settings, tree = self.source(context)
        values = self.defaults(context, settings, tree)
        with quiet():
            for path, value in values.items():
                head, _, name = path.rpartition(".")
                holder = get(self.request, head) if head else self.request
                if not holder.is_property_set(name):
                    setattr(holder, name, value)
            for name in ("generator", "seed"):
                if self.properties.is_property_set(name):
                    setattr(self.request, name, getattr(self, name))
                    self.properties.property_unset(name)
        request = read_request(self.request)
        crown = growing.crown_for(context, settings, request, tree)
        return request, crown, self.replaces(tree)

    def execute(self, context):
        def run():
            request, crown, replace = self._setup(context)
            with growing.live_paused():
                _obj, message = growing.grow_in_scene(context, request, crown, replace,
                                                      budget=not self.over_budget_ok)
            self.report({"INFO"}, message)
            return {"FINISHED"}
        return run_safely(self, run)

    # -- interactive: the grow runs on a worker thread; progress in the status bar, Esc cancels
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        return run_safely(self, lambda: self._begin(context, self._setup(context)))

    def _begin(self, context, parts):
        """Start the job: it voxelizes on its own thread too (a crown at detail 512 took seconds,
        20,000 coincident cubes 57 s), and stops there when the memory question must be asked."""
        growing.hold_pending(None)  # a question left unanswered is dropped by a new grow
        request, crown, _replace = self._parts = parts
        mesh = read_crown(request, crown)
        self._job = growing.GrowJob(request, mesh=mesh, ask=not self.over_budget_ok).start()
        return self._run_modal(context)

    def draw(self, context):
        from .panels import draw_settings
        draw_settings(self.layout, self.request, context, redo=True)


class TREE_OT_grow(_GrowBase, bpy.types.Operator):
    """Grow a tree into the active mesh (or a mesh-free crown); with a tree active, grow it again with its settings"""
    bl_idname = "tree.grow"
    bl_label = "Grow Tree"

    replace_selected: bpy.props.BoolProperty(
        name="Replace Selected Tree", default=True,
        description="When a tree is active, grow it again in place instead of adding another")

    def source(self, context):
        return growing.source_settings(context)

    def defaults(self, context, settings, tree):
        if tree is not None:
            return growing.stored_request(tree).flat()
        values = group_values(settings)
        if values["crown.shape"] != "mesh":
            values["crown.location"] = tuple(context.scene.cursor.location)
        return values

    def replaces(self, tree):
        return tree if self.replace_selected else None

    def draw(self, context):
        self.layout.prop(self, "replace_selected")
        super().draw(context)


class TREE_OT_add_tree(_GrowBase, bpy.types.Operator):
    """Add a tree grown into a mesh-free crown at the 3D cursor, with the sidebar's settings"""
    bl_idname = "tree.add_tree"
    bl_label = "Tree"

    def source(self, context):
        return context.scene.tree_growth, None

    def defaults(self, context, settings, tree):
        values = group_values(settings)
        if values["crown.shape"] == "mesh":
            values["crown.shape"] = "ellipsoid"
        values["crown.location"] = tuple(context.scene.cursor.location)
        return values


class TREE_OT_regrow(_GrowBase, bpy.types.Operator):
    """Grow the active tree again in place with its own settings and the next seed"""
    bl_idname = "tree.regrow"
    bl_label = "Regrow"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and tree_object.is_tree(context.active_object)

    def source(self, context):
        settings, tree = growing.source_settings(context)
        if tree is None:
            raise TreeGrowthError("Select a tree made by Grow Tree to regrow it")
        return settings, tree

    def defaults(self, context, settings, tree):
        request = growing.stored_request(tree)
        return request.replace(seed=(request.seed + 1) % 2 ** 31).flat()

    def replaces(self, tree):
        return tree


class TREE_OT_grow_anyway(_GrowModal, bpy.types.Operator):
    """Grow the tree that may not fit in memory, on the crown's voxels kept from the question"""
    bl_idname = "tree.grow_anyway"
    bl_label = "Grow Large Tree"
    bl_options = {"UNDO", "INTERNAL"}

    grow: bpy.props.BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"},
                                 description="Grow (or, when off, drop the waiting grow)")

    def _answer(self):
        """The waiting grow when the answer is yes; None (and the scene as it was) for no."""
        pending = growing.take_pending()
        if not self.grow:
            self.report({"INFO"}, "Grow cancelled; nothing was changed")
            return None
        return pending

    def execute(self, context):  # a script, or Blender without a window: grow now
        def run():
            pending = self._answer()
            if pending is None:
                return {"CANCELLED"}
            with growing.live_paused():
                _obj, message = growing.grow_pending(context, pending)
            self.report({"INFO"}, message)
            return {"FINISHED"}
        return run_safely(self, run)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)

        def start():
            pending = self._answer()
            if pending is None:
                return {"CANCELLED"}
            self._parts = (pending.request, pending.crown, pending.replace)
            self._job = growing.GrowJob(pending.request, volume=pending.volume, budget=False,
                                        timings=pending.timings).start()
            return self._run_modal(context)
        return run_safely(self, start)


class TREE_OT_voxelize(bpy.types.Operator):
    """Show the crown's volume as voxel points (run again to refresh; Hide to toggle)"""
    bl_idname = "tree.voxelize"
    bl_label = "Voxelize"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return run_safely(self, self._run, context)

    def _run(self, context):
        from ..blender.voxel_preview import show_voxels
        from ..core.pipeline import crown_volume
        settings, tree = growing.source_settings(context)
        request = read_request(settings)
        crown = growing.crown_for(context, settings, request, tree)
        volume = crown_volume(request, read_crown(request, crown))
        name = f"{crown.name if crown is not None else request.crown.shape} voxels"
        collection = crown.users_collection[0] if crown is not None else context.scene.collection
        preview = show_voxels(volume, name=name, collection=collection)
        self.report({"INFO"}, f"{volume.cell_count:,} voxels inside of {volume.shape[0]}×{volume.shape[1]}"
                              f"×{volume.shape[2]}; shown as '{preview.name}'")
        return {"FINISHED"}


class _OnActiveTree:
    """An undoable operator on the active tree object: ``_run`` does the work, and bad input
    ends in one report (run_safely)."""
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return tree_object.is_tree(context.active_object)

    def execute(self, context):
        return run_safely(self, self._run, context)


class TREE_OT_thicken(_OnActiveTree, bpy.types.Operator):
    """Thicken (factor > 1) or thin (factor < 1) every branch of the active tree, in place"""
    bl_idname = "tree.thicken"
    bl_label = "Thicken Tree"

    factor: bpy.props.FloatProperty(name="Factor", default=1.25, min=0.01, max=100.0)

    def _run(self, context):
        obj = context.active_object
        growing.check_bark_modifier(obj)
        limits = setting("look.thickness").meta
        look = obj.tree_growth.look
        wanted = look.thickness * self.factor
        value = min(max(wanted, limits["min"]), limits["max"])
        look.thickness = value  # its update sets the bark modifier
        if value != wanted:
            self.report({"WARNING"}, f"Thickness stops at its {'maximum' if value < wanted else 'minimum'} "
                                     f"{value:g}")
        else:
            self.report({"INFO"}, f"Thickness {value:.3g}")
        return {"FINISHED"}


class TREE_OT_apply_mesh(_OnActiveTree, bpy.types.Operator):
    """Make a plain mesh object from the active tree's bark mesh (the tree is kept)"""
    bl_idname = "tree.apply_mesh"
    bl_label = "Apply to Mesh"

    def _run(self, context):
        from ..blender.export import apply_to_mesh
        tree = context.active_object
        growing.check_bark_modifier(tree)
        collection = tree.users_collection[0] if tree.users_collection else context.scene.collection
        mesh_obj = apply_to_mesh(tree, collection=collection)
        self.report({"INFO"}, f"Made '{mesh_obj.name}' with {len(mesh_obj.data.vertices):,} vertices")
        return {"FINISHED"}


# -- presets: Blender's preset system, with the shipped ones beside the user's ----------------
class TREE_MT_presets(bpy.types.Menu):
    bl_label = "Presets"
    preset_subdir = PRESET_SUBDIR
    preset_operator = "script.execute_preset"

    def draw(self, context):
        paths = [SHIPPED_PRESETS, *bpy.utils.preset_paths(PRESET_SUBDIR)]
        self.path_menu(paths, self.preset_operator, filter_ext=lambda ext: ext.lower() == ".py",
                       display_name=lambda name: bpy.path.display_name(name, title_case=False))

    # a preset sets many settings: one live regrow after it, not one per line
    @classmethod
    def reset_cb(cls, context, filepath):
        cls._pause = growing.live_paused()
        cls._pause.__enter__()

    @classmethod
    def post_cb(cls, context, filepath):
        pause = getattr(cls, "_pause", None)
        if pause is not None:
            pause.__exit__(None, None, None)
            cls._pause = None
        settings, tree = growing.source_settings(context)
        if tree is not None:
            growing.apply_look(tree)
            growing.live_regrow(context, tree)


class TREE_OT_preset_add(AddPresetBase, bpy.types.Operator):
    """Save the shown tree settings as a preset, or remove one"""
    bl_idname = "tree.preset_add"
    bl_label = "Add Tree Preset"
    preset_menu = "TREE_MT_presets"
    preset_subdir = PRESET_SUBDIR
    preset_defines = [PRESET_TARGET]
    preset_values = [f"settings.{s.path}" for s in schema() if in_presets(s.path)]


def menu_add_tree(self, _context):
    self.layout.operator(TREE_OT_add_tree.bl_idname, text="Tree", icon="OUTLINER_OB_CURVES")


classes = (TREE_OT_grow, TREE_OT_add_tree, TREE_OT_regrow, TREE_OT_grow_anyway, TREE_OT_voxelize,
           TREE_OT_thicken, TREE_OT_apply_mesh, TREE_MT_presets, TREE_OT_preset_add)


def register():
    bpy.types.VIEW3D_MT_mesh_add.append(menu_add_tree)


def unregister():
    bpy.types.VIEW3D_MT_mesh_add.remove(menu_add_tree)
    growing.forget_pending()
