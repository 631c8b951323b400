"""Grab and drag branches in the 3D viewport (thesis section 8).

The logic lives without bpy in ``blender.drag_logic`` (``DragController``, the modal key map
``handle_event``). ``TreeDragTool`` ties it to one tree object: while branches move it shows
the tree from a GPU batch skinned per branch (``blender.drag_draw``) with the object hidden,
and writes the pose into the object only when the tree comes to rest, a pose is applied or
the tool ends. ``TREE_OT_drag_branches`` is a thin modal adapter: it passes Blender's events
to ``handle_event`` and lends the tool a ``host`` (view, status bar, cursor, timer, undo);
tests lend a windowless one and drive the same tool with synthetic events.

Releasing lets the tree spring back; A makes the current pose the rest pose (one undo
step per drag that applied one). Esc / right-click during a drag undoes that drag exactly;
when idle they end the tool and put the tree back as it was (unless poses were applied).
"""
from __future__ import annotations

import time

import numpy as np

from ..blender.drag_logic import (CANCELLED, FINISHED, DragController, DragSettings, FrameClock,
                                  handle_event)
from ..core.errors import TreeGrowthError

try:
    import bpy
except ImportError:  # keep the module importable for bpy-free tools
    bpy = None

__all__ = ["DragController", "DragSettings", "TreeDragTool", "handle_event", "classes"]

THICKER = 1.25
HINTS = (("MOUSE_LMB", "Grab"), ("EVENT_A", "Apply Pose"), ("EVENT_M", "Mode"), ("EVENT_PLUS", "Stronger"),
         ("EVENT_MINUS", "Weaker"), ("EVENT_X", "Thinner"), ("EVENT_C", "Thicker"), ("EVENT_R", "Regrow"),
         ("EVENT_RETURN", "Done"), ("EVENT_ESC", "Cancel"))


#: the panel's settings a running tool re-reads (the others it owns while it runs)
LIVE = ("propagation", "stiffness_rule", "stiffness", "stiffness_exponent", "frequency", "damping", "max_angle")

if bpy is not None:
    from ..blender import drag_draw, geometry_nodes, tree_object
    from ..blender.picking import IdPicker
    from ..core.forces import CHOICES, STIFFNESS_CHOICES
    from ..core.settings import drag_settings
    from . import properties

    def refuse_degenerate_transform(obj):
        """A tree scaled to nothing on an axis (or moved to NaN) has no screen picture to pick from or
        drag in: say so up front (the view maths cannot invert it)."""
        matrix = np.array(obj.matrix_world)
        if not np.all(np.isfinite(matrix)) or abs(np.linalg.det(matrix[:3, :3])) < 1e-12:
            raise TreeGrowthError(f"'{obj.name}' is scaled to nothing on an axis or placed at an infinite or "
                                  "NaN location: reset or apply its transform (Alt S / Alt G, or Ctrl A) to drag it")

    class TreeDragTool:
        """One tree being dragged: solver, controller, GPU batch, picking, visibility.

        ``host`` gives the view (``view()`` -> a world ``ViewProjection``) and takes the
        side effects: ``redraw()``, ``status(hints, text)``, ``cursor(name | None)``,
        ``timer(on)``, ``undo_push(message)``, ``regrow() -> tree object | None``.
        """

        def __init__(self, obj, host, settings: DragSettings | None = None, clock=time.perf_counter):
            self.host = host
            self.now = clock  # seconds; tests pass a clock that advances one frame a call
            self.settings = settings or DragSettings()
            self.clock = FrameClock()
            self.picker = IdPicker()
            self.skinned = None
            self._hidden = False
            self._timer_on = False
            refuse_degenerate_transform(obj)  # before _load poses anything
            self._load(obj)

        # -- the tree
        def _load(self, obj):
            skeleton = tree_object.read_skeleton(obj)
            rest = tree_object.read_rest_positions(obj)
            solver = self.settings.solver(skeleton)
            solver.set_rest(rest)
            self.obj_name = obj.name
            self.original = (skeleton.positions.copy(), rest.copy())
            self.commits = 0
            self.controller = DragController(solver, self._pick, self._show_pose, rest_sink=self._write_rest,
                                             on_commit=self._commit, strength=self.settings.strength)
            if not np.array_equal(skeleton.positions, rest):  # the tree springs from its rest pose
                tree_object.set_pose(obj, rest, skeleton.parents)
            self._object_pose = rest.copy()  # the pose the object holds (and its mesh shows)
            self._free_skinned()
            self._stale = True  # the GPU copy of the mesh must be (re)captured
            self._capture()

        def obj(self):
            obj = bpy.data.objects.get(self.obj_name)
            return obj if tree_object.is_tree(obj) else None

        @property
        def solver(self):
            return self.controller.solver

        @property
        def dragging(self) -> bool:
            return self.controller.dragging

        @property
        def showing_batch(self) -> bool:
            """True while the tree is drawn from the GPU batch (the object is hidden)."""
            return self._hidden and self.skinned is not None

        def _capture(self):
            """Read the evaluated mesh once into a GPU batch (the object must be visible)."""
            obj = self.obj()
            if not self._stale or self._hidden or obj is None:
                return
            self._free_skinned()
            self._stale = False
            self.host.cursor("WAIT")  # a big tree takes a moment: its whole mesh is read once
            try:
                with drag_draw.evaluated_mesh(obj) as mesh:
                    arrays = drag_draw.read_mesh(mesh)
                radii = self.solver.radii * geometry_nodes.get_tube_input(obj, "Thickness")
                self.skinned = drag_draw.SkinnedTree(arrays, self._object_pose, self.solver.parents, radii)
            except (TreeGrowthError, ValueError, SystemError) as error:
                # no GPU (background mode) or no per-vertex nodes: the object is posed every frame
                print(f"tree_growth drag: drawing through the object ({error})")
                self.skinned = None
            finally:
                self.host.cursor("CROSSHAIR")

        def _free_skinned(self):
            if self.skinned is not None:
                self.skinned.free()
            self.skinned = None

        def _set_hidden(self, hidden):
            obj = self.obj()
            if obj is None or hidden == self._hidden:
                return
            obj.hide_set(hidden)
            self._hidden = hidden

        # -- controller callbacks
        def _pick(self, x, y):
            view = self.controller.view
            if self.skinned is not None:
                key = (view.key(), self.solver.version)
                if key != self.picker.key or self.picker.image is None:
                    self.skinned.render_ids(self.picker, view, self.solver.positions, self.solver.radii)
                    self.picker.key = key
            else:
                self.picker.render_skeleton(self.solver.positions, self.solver.parents, self.solver.radii, view,
                                            key=self.solver.version)
            return self.picker.pick(x, y, tolerance=3)

        def _show_pose(self, positions):
            if self.skinned is not None:
                self.skinned.update(positions)
                self._set_hidden(True)
            else:
                self._write_pose(positions)
            self.host.redraw()

        def _write_pose(self, positions):
            obj = self.obj()
            if obj is not None and not np.array_equal(positions, self._object_pose):
                tree_object.set_pose(obj, positions, self.solver.parents)
                self._object_pose = positions.copy()

        def _write_rest(self, positions):
            obj = self.obj()
            if obj is not None:
                tree_object.set_rest_pose(obj, positions)
                self._object_pose = np.array(positions, dtype=np.float64, copy=True)

        def _commit(self):
            self.commits += 1
            self.host.undo_push("Drag Branches")

        def _update_view(self):
            obj = self.obj()
            if obj is not None:
                self.controller.view = self.host.view().in_object(np.array(obj.matrix_world))

        def _settle(self):
            """At rest: the object shows the tree again, no more frames are needed."""
            self._write_pose(self.solver.positions)
            self._set_hidden(False)
            self._set_timer(False)
            self.clock.reset()
            self.host.redraw()

        def _set_timer(self, on):
            if on != self._timer_on:
                self.host.timer(on)
                self._timer_on = on

        def _status(self):
            text = self.controller.status()
            if self.controller.moving and self.clock.fps:
                text = f"{self.clock.text()} | {text}"
            self.host.status(HINTS, text)

        # -- actions (names from drag_logic.KEYS and handle_event)
        def tick(self):
            if not self._timer_on:
                return
            now, started = self.now(), time.perf_counter()
            dt, self._last_tick = now - self._last_tick, now
            self.settings.apply_to(self.solver, springs=False)
            self.controller.step(dt)
            self.clock.tick(time.perf_counter() - started)
            if not self.controller.moving:
                self._settle()
            self._status()

        def move(self, x, y):
            self._update_view()
            before = self.controller.hovered
            self.controller.move(x, y)
            if not self.dragging and self.controller.hovered != before:
                self.host.cursor("HAND" if self.controller.hovered is not None else "CROSSHAIR")
                self.host.redraw()

        def press(self, x, y):
            self._update_view()
            if not self.controller.moving:
                self.settings.apply_to(self.solver)
                self._capture()
            if self.controller.press(x, y):
                self._last_tick = self.now()
                self._set_timer(True)
                self.host.cursor("SCROLL_XY")
                self._status()

        def release(self):
            self.controller.release()
            self.host.cursor("HAND")
            self._status()

        def stronger(self):
            self.controller.stronger()
            self.settings.strength = self.controller.strength
            self._status()

        def weaker(self):
            self.controller.weaker()
            self.settings.strength = self.controller.strength
            self._status()

        def apply_pose(self):
            self.controller.apply_pose()
            self._status()

        def toggle_mode(self):
            self.settings.mode = self.controller.toggle_mode()
            self._status()

        def _thicken(self, factor):
            obj = self.obj()
            if obj is None or self.controller.moving:
                return
            value = geometry_nodes.get_tube_input(obj, "Thickness") * factor
            geometry_nodes.set_tube_inputs(obj, thickness=value)
            # the GPU copy is captured again at the next grab, not at every X / C: pressing a
            # few in a row costs Blender's re-evaluations only (picking uses the skeleton meanwhile)
            self._free_skinned()
            self._stale = True
            self.host.undo_push("Thicken Tree" if factor > 1 else "Thin Tree")
            self.host.redraw()

        def thinner(self):
            self._thicken(1.0 / THICKER)

        def thicker(self):
            self._thicken(THICKER)

        def regrow(self):
            """Grow the tree again in place (the thesis' R) and keep dragging the new one."""
            if self.controller.moving:
                return
            obj = self.host.regrow()
            if tree_object.is_tree(obj):
                self._load(obj)
                self._status()

        def escape(self):
            if self.controller.cancel():
                if not self.controller.moving:
                    self._settle()
                self._status()
                return None
            self.end(restore=True)
            return CANCELLED

        def finish(self):
            self.end(restore=False)
            return FINISHED

        def end(self, restore=False):
            """Leave the tree at rest in its object (or exactly as it was) and free the GPU."""
            if self.dragging:
                self.controller.cancel()
            obj = self.obj()
            self._set_hidden(False)
            if obj is not None:
                if restore and not self.commits:  # nothing kept: exactly as it was at the start
                    pose, rest = self.original
                    tree_object.set_rest_pose(obj, rest)
                    tree_object.set_pose(obj, pose)
                else:  # at rest, not mid-swing
                    self.solver.reset()
                    self._write_pose(self.solver.positions)
            self._set_timer(False)
            self.host.status(None, None)
            self.host.cursor(None)
            self.host.redraw()
            self._free_skinned()
            self.picker.free()

    # -- Blender side: settings, the operator as a host ---------------------------------------------
    def _physics_property(setting):
        """A Drag panel property from its DragPhysics declaration (choices with their own tooltips)."""
        if setting.meta.get("choices"):
            labels = STIFFNESS_CHOICES if setting.name == "stiffness_rule" else CHOICES
            items = _ENUM_ITEMS.setdefault(setting.name, [(c, *labels[c]) for c in setting.meta["choices"]])
            return bpy.props.EnumProperty(name=setting.label, description=setting.meta["doc"], items=items,
                                          default=setting.default)
        return properties.bpy_property(setting)

    _ENUM_ITEMS = {}  # Blender keeps only borrowed references to enum item strings

    class TreeDragSettings(bpy.types.PropertyGroup):
        """Drag physics (Scene.tree_growth_drag), one property per ``core.forces.DragPhysics``
        field: read when a drag starts; the ``LIVE`` ones also while the tool runs."""
        __annotations__ = {s.name: _physics_property(s) for s in drag_settings()}

        def as_settings(self) -> DragSettings:
            return DragSettings(**{s.name: getattr(self, s.name) for s in drag_settings()})

        def store(self, settings: DragSettings):
            """What the tool changed while it ran (M: the mode, +/-: the strength)."""
            self.mode, self.strength = settings.mode, settings.strength

    class _LiveSettings(DragSettings):
        """DragSettings that re-read the scene's properties whenever the tool asks."""

        def __init__(self, props):
            self._props = props
            super().__init__(**vars(props.as_settings()))

        def apply_to(self, solver, springs=True):
            fresh = self._props.as_settings()
            for name in LIVE:  # the tool's own changes (mode by M, strength by +/-) stay
                setattr(self, name, getattr(fresh, name))
            return super().apply_to(solver, springs)

    def _status_drawer(hints, text):
        def draw(header, context):
            row = header.layout.row(align=True)
            for icon, label in hints:
                row.label(text=label, icon=icon)
                row.separator()
            if text:
                row.label(text=text)
        return draw

    def _draw_tree(operator, context):
        tool = operator.tool
        obj = tool.obj()
        if obj is None:
            return
        model = np.array(obj.matrix_world)
        world = np.array(context.region_data.perspective_matrix)
        if tool.showing_batch:
            tool.skinned.draw(world @ model, drag_draw.view_light(tool.host.view().in_object(model)))
        _draw_highlight(tool, obj, context)

    def _draw_highlight(tool, obj, context):
        controller = tool.controller
        node = controller.grabbed if controller.dragging else controller.hovered
        if node is None:
            return
        import gpu
        from gpu_extras.batch import batch_for_shader
        positions = controller.solver.positions
        coords = np.array([positions[controller.solver.parents[node]], positions[node]], np.float32)
        shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
        batch = batch_for_shader(shader, "LINES", {"pos": coords})
        shader.uniform_float("viewportSize", (context.region.width, context.region.height))
        shader.uniform_float("lineWidth", 4.0)
        shader.uniform_float("color", (1.0, 0.6, 0.1, 1.0) if controller.dragging else (1.0, 1.0, 0.3, 0.8))
        gpu.state.blend_set("ALPHA")
        gpu.state.depth_test_set("NONE")
        with gpu.matrix.push_pop():
            gpu.matrix.multiply_matrix(obj.matrix_world)
            batch.draw(shader)
        gpu.state.blend_set("NONE")

    def _draw_fps(operator, context):
        tool = operator.tool
        text = tool.clock.text() if tool.controller.moving else ""
        if not text:
            return
        import blf
        blf.size(0, 14)
        blf.color(0, 1.0, 1.0, 1.0, 0.9)
        blf.position(0, 16, context.region.height - 64, 0)
        blf.draw(0, text)

    class TREE_OT_drag_branches(bpy.types.Operator):
        """Grab a branch and pull it: the bend runs down to the trunk; the tree springs back on release"""
        bl_idname = "tree.drag_branches"
        bl_label = "Drag Branches"
        bl_options = {"REGISTER", "BLOCKING"}  # undo steps are pushed per completed drag

        @classmethod
        def poll(cls, context):
            return (context.area is not None and context.area.type == "VIEW_3D"
                    and tree_object.is_tree(context.active_object))

        def invoke(self, context, event):
            self._window, self._workspace = context.window, context.workspace
            self._area, self._region, self._rv3d = context.area, context.region, context.region_data
            props = context.scene.tree_growth_drag
            from ..blender import warmup
            waiting = warmup.not_ready("drag", "the drag tool's kernels")  # first use: never freeze for them
            if waiting:
                self.report({"WARNING"}, waiting)
                return {"CANCELLED"}
            try:
                self.tool = TreeDragTool(context.active_object, self, _LiveSettings(props))
            except TreeGrowthError as error:
                self.report({"ERROR"}, str(error))
                return {"CANCELLED"}
            self._timer = None
            self._handles = (
                bpy.types.SpaceView3D.draw_handler_add(_draw_tree, (self, context), "WINDOW", "POST_VIEW"),
                bpy.types.SpaceView3D.draw_handler_add(_draw_fps, (self, context), "WINDOW", "POST_PIXEL"))
            context.window_manager.modal_handler_add(self)
            context.window.cursor_modal_set("CROSSHAIR")
            self.tool._status()
            return {"RUNNING_MODAL"}

        def modal(self, context, event):
            if self.tool.obj() is None:  # deleted under us
                self.tool.end()
                return self._finish(context, CANCELLED)
            if context.mode != "OBJECT":  # e.g. Tab into edit mode passed through: let go of the tree
                self.tool.end()
                return self._finish(context, FINISHED)
            try:
                result = handle_event(self.tool, event)
            except ValueError as error:  # the view went degenerate mid-drag (a driver scaled the tree to 0)
                self.tool.end(restore=True)
                self.report({"ERROR"}, f"Drag Branches stopped: {error}")
                return self._finish(context, CANCELLED)
            if result in (FINISHED, CANCELLED):
                return self._finish(context, result)
            return {result}

        def _finish(self, context, result):
            for handle, kind in zip(self._handles, ("POST_VIEW", "POST_PIXEL")):
                bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")
            context.scene.tree_growth_drag.store(self.tool.settings)
            return {result}

        # -- the host the tool talks to
        def view(self):
            from ..blender.picking import ViewProjection
            return ViewProjection.from_region(self._region, self._rv3d)

        def redraw(self):
            self._area.tag_redraw()

        def status(self, hints, text):
            self._workspace.status_text_set(None if hints is None else _status_drawer(hints, text))

        def cursor(self, name):
            if name is None:
                self._window.cursor_modal_restore()
            else:
                self._window.cursor_modal_set(name)

        def timer(self, on):
            wm = bpy.context.window_manager
            if on and self._timer is None:
                self._timer = wm.event_timer_add(1.0 / 60.0, window=self._window)
            elif not on and self._timer is not None:
                wm.event_timer_remove(self._timer)
                self._timer = None

        def undo_push(self, message):
            bpy.ops.ed.undo_push(message=message)

        def regrow(self):
            if bpy.ops.tree.regrow.poll():
                bpy.ops.tree.regrow()
            return bpy.context.view_layer.objects.active

    class TREE_PT_drag(bpy.types.Panel):
        bl_label = "Drag"
        bl_space_type = "VIEW_3D"
        bl_region_type = "UI"
        bl_category = "Tree"
        bl_options = {"DEFAULT_CLOSED"}

        def draw(self, context):
            layout = self.layout
            layout.use_property_split = True
            props = context.scene.tree_growth_drag
            layout.operator("tree.drag_branches", icon="VIEW_PAN")
            for setting in drag_settings():
                row = layout.row()
                row.active = setting.name != "stiffness_exponent" or props.stiffness_rule == "beam"
                row.prop(props, setting.name)

    classes = (TreeDragSettings, TREE_OT_drag_branches, TREE_PT_drag)

    def register():
        bpy.types.Scene.tree_growth_drag = bpy.props.PointerProperty(type=TreeDragSettings)

    def unregister():
        del bpy.types.Scene.tree_growth_drag
else:
    classes = ()
