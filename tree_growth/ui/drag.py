"""Grab and drag branches in the 3D viewport (thesis section 8).

``DragController`` holds all the logic and no bpy event objects, so tests drive it with
synthetic presses and moves; ``TREE_OT_drag_branches`` is a thin modal adapter over it
(Blender's operator_modal_draw pattern).

The force is the cursor's motion on the drag plane (through the grabbed tip, facing the
viewer) since the press, times ``strength``. Releasing lets the tree spring back; "Apply
Pose" (A) makes the current pose the rest pose, and a drag that applied a pose is one undo
step. Esc / right-click during a drag undoes that drag exactly; when idle they end the tool.
"""
from __future__ import annotations

import time

import numpy as np

from ..blender.picking import cursor_on_plane, drag_plane
from ..core.forces import MODES, ForceSolver

STRENGTH_FACTOR = 1.25


class DragController:
    """Drag logic over a ForceSolver.

    ``pick(x, y) -> node | None`` says which branch is under the cursor; ``pose_sink(positions)``
    receives every new pose, ``rest_sink(positions)`` every applied rest pose, ``on_commit()``
    is called once per completed drag that changed the rest pose (an undo step). ``view`` is a
    ``picking.ViewProjection`` for the drag plane; the owner keeps it current.
    """

    def __init__(self, solver: ForceSolver, pick, pose_sink, view=None, rest_sink=None, on_commit=None,
                 strength=1.0):
        self.solver = solver
        self.pick = pick
        self.pose_sink = pose_sink
        self.rest_sink = rest_sink
        self.on_commit = on_commit
        self.view = view
        self.strength = float(strength)
        self.hovered = None
        self.grabbed = None
        self._plane = None
        self._start = None
        self._cursor = None
        self._snapshot = None
        self._applied = False
        self._pushed_version = solver.version

    @property
    def dragging(self) -> bool:
        return self.grabbed is not None

    @property
    def mode(self) -> str:
        return self.solver.mode

    # -- cursor events ----------------------------------------------------------------------
    def hover(self, x, y):
        self.hovered = None if self.dragging else self.pick(x, y)
        return self.hovered

    def press(self, x, y) -> bool:
        """Grab the branch under the cursor; False when there is none (nothing changes)."""
        if self.dragging:
            return True
        if self.view is None:
            raise ValueError("the controller needs a view before it can grab")
        node = self.pick(x, y)
        if node is None or node < 1:
            return False
        plane = drag_plane(self.view, self.solver.positions[node])
        start = cursor_on_plane(self.view, x, y, plane)
        if start is None:
            return False
        self._snapshot = self.solver.save_state()
        self.grabbed, self._plane, self._start, self._cursor = node, plane, start, start
        self._applied = False
        self.hovered = node
        return True

    def move(self, x, y):
        """Drag: the force follows the cursor on the drag plane. Returns the force or None."""
        if not self.dragging:
            self.hover(x, y)
            return None
        point = cursor_on_plane(self.view, x, y, self._plane)
        if point is not None:  # a ray parallel to the plane keeps the last force
            self._cursor = point
        return self._pull()

    def _pull(self):
        force = self.strength * (self._cursor - self._start)
        self.solver.apply_force(self.grabbed, force)
        return force

    def release(self) -> bool:
        """Let go; the tree springs back. True when the drag changed the rest pose."""
        if not self.dragging:
            return False
        self.solver.release()
        applied = self._applied
        self._end_drag()
        if applied and self.on_commit is not None:
            self.on_commit()
        return applied

    def cancel(self) -> bool:
        """Undo the current drag exactly (pose and rest pose). False when not dragging."""
        if not self.dragging:
            return False
        self.solver.load_state(self._snapshot)
        if self._applied and self.rest_sink is not None:
            self.rest_sink(self.solver.rest)
        self._push(force=True)
        self._end_drag()
        return True

    def _end_drag(self):
        self.grabbed = self._plane = self._start = self._cursor = self._snapshot = None
        self._applied = False

    # -- keys -----------------------------------------------------------------------------
    def apply_pose(self):
        """The current pose becomes the rest pose (the drag keeps pulling from there)."""
        self.solver.apply_pose()
        if self.rest_sink is not None:
            self.rest_sink(self.solver.rest)
        if self.dragging:
            self._start = self._cursor  # the pull restarts from the applied pose
            self._applied = True
            self._pull()
        elif self.on_commit is not None:
            self.on_commit()
        self._push(force=True)

    def toggle_mode(self) -> str:
        self.solver.set_mode(MODES[(MODES.index(self.solver.mode) + 1) % len(MODES)])
        return self.solver.mode

    def stronger(self):
        self._scale_strength(STRENGTH_FACTOR)

    def weaker(self):
        self._scale_strength(1.0 / STRENGTH_FACTOR)

    def _scale_strength(self, factor):
        self.strength = float(np.clip(self.strength * factor, 1e-3, 1e3))
        if self.dragging:
            self._pull()

    # -- time -----------------------------------------------------------------------------
    def step(self, dt) -> bool:
        """One frame; pushes the pose when it changed. True when it pushed."""
        self.solver.step(dt)
        return self._push()

    def _push(self, force=False) -> bool:
        if not force and self.solver.version == self._pushed_version:
            return False
        self.pose_sink(self.solver.positions)
        self._pushed_version = self.solver.version
        return True

    def status(self) -> str:
        grabbed = f"dragging branch {self.grabbed}" if self.dragging else "LMB: grab a branch"
        return (f"Drag Branches | {self.mode.capitalize()} (M) | strength {self.strength:.2f} "
                f"(+/-, Ctrl+Wheel) | {grabbed} | A: apply pose | Esc/RMB: cancel drag, exit when idle | Enter: done")


# -- the modal operator: a thin adapter ---------------------------------------------------------
try:
    import bpy
except ImportError:  # core tests import nothing from here, but keep the module importable
    bpy = None


def _draw_highlight(operator, context):
    controller = operator.controller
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
    batch.draw(shader)
    gpu.state.blend_set("NONE")


if bpy is not None:
    from ..blender import geometry_nodes, tree_object

    # While a tree moves, its tube mesh is rebuilt every frame: a lighter mesh keeps big trees
    # interactive (10k branches: about 100 ms a frame at 8 x 8, 16 ms at 4 x 2). Full detail
    # comes back once the tree is at rest.
    PREVIEW_SIDES, PREVIEW_RINGS = 4, 2
    PREVIEW_FROM_BRANCHES = 2000
    from ..blender.picking import IdPicker, ViewProjection

    class TREE_OT_drag_branches(bpy.types.Operator):
        """Grab a branch and pull it: the bend runs down to the trunk; the tree springs back on release"""
        bl_idname = "tree.drag_branches"
        bl_label = "Drag Branches"
        bl_options = {"REGISTER", "BLOCKING"}  # undo steps are pushed per completed drag

        mode: bpy.props.EnumProperty(
            name="Mode", default="modelling",
            items=(("modelling", "Modelling", "Only branches between the grabbed one and the root turn; the others keep their direction"),
                   ("physical", "Physical", "Every branch turns with its parent")))
        strength: bpy.props.FloatProperty(name="Strength", default=1.0, min=0.001, max=1000.0,
                                          description="Force per unit of cursor motion on the drag plane")

        @classmethod
        def poll(cls, context):
            return (context.area is not None and context.area.type == "VIEW_3D"
                    and tree_object.is_tree(context.active_object))

        def invoke(self, context, event):
            obj = context.active_object
            try:
                skeleton = tree_object.read_skeleton(obj)
                rest = tree_object.read_rest_positions(obj)
                solver = ForceSolver(skeleton, mode=self.mode)
                solver.set_rest(rest)
            except ValueError as error:
                self.report({"ERROR"}, str(error))
                return {"CANCELLED"}
            # the current pose may differ from the rest pose: start from what is on screen
            self._obj_name = obj.name
            self._original = (skeleton.positions.copy(), rest.copy())
            self._picker = IdPicker()
            self.controller = DragController(
                solver, self._pick, self._push_pose, rest_sink=self._push_rest,
                on_commit=self._commit, strength=self.strength)
            self._commits = 0
            if not np.array_equal(skeleton.positions, rest):
                self.controller._push(force=True)  # show the rest pose; the tree springs from there
            self._full_detail = (geometry_nodes.get_tube_input(obj, "Sides"),
                                 geometry_nodes.get_tube_input(obj, "Rings"))
            self._previewing = False
            self._update_view(context)
            self._last_time = time.perf_counter()
            wm = context.window_manager
            self._timer = wm.event_timer_add(1.0 / 60.0, window=context.window)
            self._handle = bpy.types.SpaceView3D.draw_handler_add(_draw_highlight, (self, context), "WINDOW", "POST_VIEW")
            wm.modal_handler_add(self)
            self._header(context)
            return {"RUNNING_MODAL"}

        # -- callbacks the controller uses
        def _obj(self):
            return bpy.data.objects.get(self._obj_name)

        def _pick(self, x, y):
            solver = self.controller.solver
            self._picker.render_skeleton(solver.positions, solver.parents, solver.radii, self.controller.view,
                                         key=solver.version)
            return self._picker.pick(x, y, tolerance=3)

        def _commit(self):
            self._commits += 1
            bpy.ops.ed.undo_push(message="Drag Branches")

        def _push_pose(self, positions):
            tree_object.set_pose(self._obj(), positions, self.controller.solver.parents)

        def _push_rest(self, positions):
            tree_object.set_rest_pose(self._obj(), positions)

        def _update_view(self, context):
            self.controller.view = ViewProjection.from_region(context.region, context.region_data)

        def _header(self, context):
            context.area.header_text_set(self.controller.status() + "   X / C: thinner / thicker")

        def _set_detail(self, preview):
            obj = self._obj()
            if preview == self._previewing or obj is None or len(self.controller.solver.parents) < PREVIEW_FROM_BRANCHES:
                return
            sides, rings = self._full_detail
            if preview:
                sides, rings = min(sides, PREVIEW_SIDES), min(rings, PREVIEW_RINGS)
            geometry_nodes.set_tube_inputs(obj, sides=sides, rings=rings)
            self._previewing = preview

        def _thicken(self, factor):
            obj = self._obj()
            value = geometry_nodes.get_tube_input(obj, "Thickness") * factor
            geometry_nodes.set_tube_inputs(obj, thickness=value)
            bpy.ops.ed.undo_push(message="Thicken Tree" if factor > 1 else "Thin Tree")

        # -- the loop
        def modal(self, context, event):
            if self._obj() is None:
                return self._finish(context, {"CANCELLED"})
            controller = self.controller
            context.area.tag_redraw()
            if event.type == "TIMER":
                now = time.perf_counter()
                controller.step(now - self._last_time)
                self._last_time = now
                self._set_detail(controller.dragging or not controller.solver.at_rest)
                return {"RUNNING_MODAL"}
            if event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE"} and not event.ctrl:
                return {"PASS_THROUGH"}  # navigate; the view is re-read on the next event
            self._update_view(context)
            x, y = event.mouse_region_x, event.mouse_region_y
            if event.type == "MOUSEMOVE":
                controller.move(x, y)
            elif event.type == "LEFTMOUSE":
                if event.value == "PRESS":
                    controller.press(x, y)
                elif event.value == "RELEASE":
                    controller.release()
            elif event.value == "PRESS":
                if event.type == "M":
                    controller.toggle_mode()
                elif event.type == "A":
                    controller.apply_pose()
                elif event.type in {"X", "C"}:  # the thesis' keys: thinner / thicker
                    self._thicken(0.8 if event.type == "X" else 1.25)
                elif event.type in {"NUMPAD_PLUS", "EQUAL"} or (event.type == "WHEELUPMOUSE" and event.ctrl):
                    controller.stronger()
                elif event.type in {"NUMPAD_MINUS", "MINUS"} or (event.type == "WHEELDOWNMOUSE" and event.ctrl):
                    controller.weaker()
                elif event.type in {"ESC", "RIGHTMOUSE"}:
                    if not controller.cancel():
                        return self._finish(context, {"CANCELLED"}, restore=True)
                elif event.type in {"RET", "NUMPAD_ENTER"}:
                    return self._finish(context, {"FINISHED"})
            self._header(context)
            return {"RUNNING_MODAL"}

        def _finish(self, context, result, restore=False):
            controller = self.controller
            if controller.dragging:
                controller.cancel()
            self._set_detail(False)
            obj = self._obj()
            if obj is not None:
                if restore and not self._commits:  # nothing kept: exactly as it was at invoke
                    pose, rest = self._original
                    tree_object.set_rest_pose(obj, rest)
                    tree_object.set_pose(obj, pose)
                else:  # leave the tree in its rest pose, not mid-swing
                    controller.solver.reset()
                    tree_object.set_pose(obj, controller.solver.positions)
            context.window_manager.event_timer_remove(self._timer)
            bpy.types.SpaceView3D.draw_handler_remove(self._handle, "WINDOW")
            context.area.header_text_set(None)
            context.area.tag_redraw()
            self._picker.free()
            self.mode, self.strength = controller.mode, controller.strength
            return result

    classes = (TREE_OT_drag_branches,)
else:
    classes = ()
