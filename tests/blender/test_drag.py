"""The drag tool on real tree objects: the modal loop driven by synthetic events through a
windowless host, the GPU frame path (object untouched while branches move), transforms."""
from types import SimpleNamespace

import numpy as np
import pytest

import bpy
from mathutils import Matrix
from tree_growth.blender import tree_object
from tree_growth.blender.drag_logic import CANCELLED, FINISHED, PASS, RUNNING, DragSettings, handle_event
from tree_growth.blender.picking import IdPicker, ViewProjection
from tree_growth.core import ForceSolver, Skeleton, TreeGrowthError
from tree_growth.ui.drag import TREE_OT_drag_branches, TREE_PT_drag, TreeDragSettings, TreeDragTool, classes

DT = 1.0 / 60.0
SIZE = 128


def world_view():
    return ViewProjection.look_at(eye=(0, -12, 2), target=(0, 0, 2), fov=0.6, width=SIZE, height=SIZE)


def tree():
    """Trunk 0->1, branches 1->2 (right) and 1->3 (left), twig 2->4 up."""
    pos = [[0, 0, 0], [0, 0, 1.5], [1.0, 0, 2.3], [-1.0, 0, 2.3], [1.2, 0, 3.4]]
    return Skeleton(pos, [-1, 0, 1, 1, 2], radii=[0.2, 0.2, 0.08, 0.08, 0.06])


class Host:
    """What the operator lends the tool, without a window: a fixed view, recorded side effects."""

    def __init__(self, view=None):
        self._view = view or world_view()
        self.statuses, self.cursors, self.undo, self.timers, self.redraws = [], [], [], [], 0
        self.next_tree = None

    def view(self):
        return self._view

    def redraw(self):
        self.redraws += 1

    def status(self, hints, text):
        self.statuses.append(text)

    def cursor(self, name):
        self.cursors.append(name)

    def timer(self, on):
        self.timers.append(on)

    def undo_push(self, message):
        self.undo.append(message)

    def regrow(self):
        return self.next_tree


class FrameClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += DT
        return self.t


def event(kind, value="PRESS", x=0, y=0, **mods):
    base = dict(ctrl=False, alt=False, shift=False, oskey=False)
    base.update(mods)
    return SimpleNamespace(type=kind, value=value, mouse_region_x=x, mouse_region_y=y, **base)


def pixel(obj, point):
    """Where an object-space point shows in the world view."""
    world = np.array(obj.matrix_world) @ np.append(point, 1.0)
    return world_view().to_pixels(world[None, :3])[0]


def twig_pixel(obj, positions):
    return pixel(obj, 0.5 * (positions[4] + positions[2]))


def make_tree(matrix=None):
    obj = tree_object.build_tree_object(tree(), name="Tree")
    if matrix is not None:
        obj.matrix_world = Matrix(matrix)
    bpy.context.view_layer.objects.active = obj
    bpy.context.view_layer.update()
    return obj


def moved_matrix():
    m = Matrix.Translation((0.6, 0.0, -0.4)) @ Matrix.Rotation(0.4, 4, "Y") @ Matrix.Scale(0.8, 4)
    return [list(row) for row in m]


def run(tool, events):
    return [handle_event(tool, e) for e in events]


def frames(n):
    return [event("TIMER", "NOTHING")] * n


def drag_the_twig(obj, n_frames):
    """A tool on ``obj`` that has grabbed the twig and pulled it right for ``n_frames`` frames:
    (tool, the positions before, the twig's pixel)."""
    original = tree_object.read_skeleton(obj).positions.copy()
    tool = TreeDragTool(obj, Host(), clock=FrameClock())
    tool.controller.pick = lambda x, y: 4
    x, y = twig_pixel(obj, original)
    run(tool, [event("LEFTMOUSE", "PRESS", x, y), event("MOUSEMOVE", "NOTHING", x + 25, y)] + frames(n_frames))
    return tool, original, (x, y)


@pytest.mark.usefixtures("gpu_context")
@pytest.mark.parametrize("matrix", [None, moved_matrix()], ids=["at-origin", "moved-turned-scaled"])
def test_modal_drag_moves_the_batch_not_the_object_and_springs_back(matrix):
    obj = make_tree(matrix)
    original = tree_object.read_skeleton(obj).positions.copy()
    host = Host()
    tool = TreeDragTool(obj, host, DragSettings(), clock=FrameClock())
    x, y = twig_pixel(obj, original)
    assert run(tool, [event("MOUSEMOVE", "NOTHING", x, y)]) == [PASS]
    assert tool.controller.hovered == 4 and host.cursors[-1] == "HAND"
    assert run(tool, [event("LEFTMOUSE", "PRESS", x, y), event("MOUSEMOVE", "NOTHING", x + 25, y)]) == [RUNNING] * 2
    assert tool.dragging and host.timers == [True]
    run(tool, frames(30))
    moved = tool.solver.positions.copy()
    tip_world = np.array(obj.matrix_world) @ np.append(moved[4], 1.0)
    assert world_view().to_pixels(tip_world[None, :3])[0][0] > pixel(obj, original[4])[0] + 3  # follows the cursor
    # the frame path: the object keeps its pose (no mesh rebuild); the GPU batch shows the tree
    assert tool.showing_batch and obj.hide_get()
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, original)
    assert "fps" in host.statuses[-1]
    # what you see is what you pick: the ID pass of the moved batch finds the twig where it is now
    tool.controller.view = host.view().in_object(np.array(obj.matrix_world))
    assert tool._pick(*twig_pixel(obj, moved)) == 4
    assert run(tool, [event("LEFTMOUSE", "RELEASE", x + 25, y)]) == [RUNNING]
    run(tool, frames(400))
    assert tool.solver.at_rest and not obj.hide_get() and host.timers == [True, False]
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, original)
    assert host.undo == []
    assert run(tool, [event("RET")]) == [FINISHED]
    assert host.statuses[-1] is None and host.cursors[-1] is None


@pytest.mark.usefixtures("gpu_context")
def test_modal_esc_restores_exactly_and_a_applies():
    obj = make_tree(moved_matrix())
    skel = tree_object.read_skeleton(obj)
    posed = skel.positions.copy()
    posed[4] += [0.05, 0.0, -0.02]  # the object starts posed away from its rest pose
    tree_object.set_pose(obj, posed)
    rest = tree_object.read_rest_positions(obj)
    host = Host()
    tool = TreeDragTool(obj, host, clock=FrameClock())
    x, y = twig_pixel(obj, rest)
    # Esc during a drag undoes that drag
    run(tool, [event("LEFTMOUSE", "PRESS", x, y), event("MOUSEMOVE", "NOTHING", x - 20, y + 5)] + frames(10))
    assert tool.dragging
    assert run(tool, [event("ESC")]) == [RUNNING] and not tool.dragging
    np.testing.assert_array_equal(tool.solver.positions, rest)
    assert not obj.hide_get()
    # M switches mode
    run(tool, [event("M")])
    assert tool.solver.mode == "physical" and "Physical" in host.statuses[-1]
    # A applies: the bent pose becomes the rest pose in the object, one undo step
    run(tool, [event("LEFTMOUSE", "PRESS", x, y), event("MOUSEMOVE", "NOTHING", x + 25, y)] + frames(20))
    run(tool, [event("A")])
    applied = tool.solver.rest.copy()
    assert not np.allclose(applied, rest)
    np.testing.assert_allclose(tree_object.read_rest_positions(obj), applied, atol=1e-6)
    run(tool, [event("LEFTMOUSE", "RELEASE", x + 25, y)] + frames(400))
    assert host.undo == ["Drag Branches"] and tool.solver.at_rest
    np.testing.assert_allclose(tree_object.read_skeleton(obj).positions, applied, atol=1e-6)


@pytest.mark.usefixtures("gpu_context")
def test_modal_esc_when_idle_puts_the_tree_back_exactly():
    obj = make_tree()
    posed = tree_object.read_skeleton(obj).positions.copy()
    posed[4] += [0.1, 0.0, 0.0]
    tree_object.set_pose(obj, posed)
    rest = tree_object.read_rest_positions(obj)
    pose_before = tree_object.read_skeleton(obj).positions.copy()
    host = Host()
    tool = TreeDragTool(obj, host, clock=FrameClock())
    x, y = twig_pixel(obj, rest)
    run(tool, [event("LEFTMOUSE", "PRESS", x, y), event("MOUSEMOVE", "NOTHING", x + 30, y)] + frames(15)
        + [event("LEFTMOUSE", "RELEASE", x + 30, y)] + frames(3))
    assert run(tool, [event("ESC")]) == [CANCELLED]
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, pose_before)
    np.testing.assert_array_equal(tree_object.read_rest_positions(obj), rest)
    assert not obj.hide_get() and host.timers[-1] is False


@pytest.mark.usefixtures("gpu_context")
def test_regrow_key_loads_the_new_tree_and_thickness_keys_recapture():
    obj = make_tree()
    host = Host()
    tool = TreeDragTool(obj, host, clock=FrameClock())
    bigger = Skeleton(tree().positions * 1.5, tree().parents, tree().radii)
    other = tree_object.build_tree_object(bigger, name="Regrown")
    host.next_tree = other
    run(tool, [event("R")])
    assert tool.obj_name == "Regrown" and np.allclose(tool.solver.rest, bigger.positions)
    from tree_growth.blender import geometry_nodes
    before, batch = geometry_nodes.get_tube_input(other, "Thickness"), tool.skinned
    assert batch is not None
    run(tool, [event("C"), event("C")])
    assert geometry_nodes.get_tube_input(other, "Thickness") == pytest.approx(before * 1.25 ** 2)
    assert host.undo == ["Thicken Tree"] * 2 and tool.skinned is None  # captured again at the next grab
    x, y = twig_pixel(other, bigger.positions)
    run(tool, [event("LEFTMOUSE", "PRESS", x, y)])
    assert tool.skinned is not None and tool.skinned is not batch  # the GPU copy follows the mesh
    with tree_object.tube_mesh(other) as mesh:
        assert tool.skinned.vertex_count == len(mesh.vertices)


def test_without_gpu_batch_the_object_is_posed_each_frame(monkeypatch):
    """The fallback (no GPU in background mode, or no per-vertex nodes): the old path still works."""
    from tree_growth.blender import drag_draw

    def no_gpu(*args, **kwargs):
        raise SystemError("GPU functions for drawing are not available in background mode")
    monkeypatch.setattr(drag_draw, "SkinnedTree", no_gpu)
    obj = make_tree()
    tool, original, _ = drag_the_twig(obj, 20)
    assert tool.skinned is None and not obj.hide_get()
    assert tree_object.read_skeleton(obj).positions[4, 0] > original[4, 0] + 0.05


@pytest.mark.usefixtures("gpu_context")
def test_real_gpu_pick_grabs_the_branch_under_the_cursor():
    skel = tree()
    picker = IdPicker()
    try:
        solver = ForceSolver(skel)
        from tree_growth.blender.drag_logic import DragController
        poses = []
        ctl = DragController(solver, None, poses.append, view=world_view())

        def pick(x, y):
            picker.render_skeleton(ctl.solver.positions, skel.parents, ctl.solver.radii, ctl.view,
                                   key=ctl.solver.version)
            return picker.pick(x, y, tolerance=2)
        ctl.pick = pick
        mid = 0.5 * (skel.positions[4] + skel.positions[2])
        assert ctl.hover(*world_view().to_pixels(mid[None])[0]) == 4
        mid3 = 0.5 * (skel.positions[3] + skel.positions[1])
        x3, y3 = world_view().to_pixels(mid3[None])[0]
        assert ctl.hover(x3, y3) == 3
        assert ctl.hover(3, SIZE - 3) is None
        assert ctl.press(x3, y3)
        ctl.move(x3 - 25, y3)
        for _ in range(40):
            ctl.step(DT)
        assert ctl.grabbed == 3 and poses[-1][3, 0] < skel.positions[3, 0] - 0.02
    finally:
        picker.free()


def test_operator_and_settings_are_exported():
    assert classes == (TreeDragSettings, TREE_OT_drag_branches, TREE_PT_drag)
    assert TREE_OT_drag_branches.bl_idname == "tree.drag_branches"
    assert TREE_OT_drag_branches.bl_label == "Drag Branches"


def test_operator_registers_and_refuses_without_a_tree_in_a_viewport():
    registered = hasattr(bpy.types, "TREE_OT_drag_branches")
    if not registered:
        bpy.utils.register_class(TREE_OT_drag_branches)
    try:
        assert bpy.ops.tree.drag_branches.poll() is False  # no 3D viewport, no tree selected
        with pytest.raises(RuntimeError):
            bpy.ops.tree.drag_branches("INVOKE_DEFAULT")
    finally:
        if not registered:
            bpy.utils.unregister_class(TREE_OT_drag_branches)


def test_drag_a_real_tree_object_read_back_from_a_saved_blend(tmp_path):
    obj = tree_object.build_tree_object(tree(), name="Tree")
    path = str(tmp_path / "tree.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Tree"]
    bpy.context.view_layer.objects.active = obj
    tool, original, (x, y) = drag_the_twig(obj, 20)
    run(tool, [event("A"), event("LEFTMOUSE", "RELEASE", x + 25, y)] + frames(5))
    posed = tree_object.read_skeleton(obj).positions
    assert posed[4, 0] > original[4, 0] + 0.05
    np.testing.assert_allclose(np.linalg.norm(posed[1:] - posed[tree().parents[1:]], axis=1),
                               tree().segment_lengths(), atol=1e-5)  # float32 in the object
    assert run(tool, [event("RET")]) == [FINISHED]


def test_status_bar_hints_use_icons_blender_has():
    from tree_growth.ui.drag import HINTS, _status_drawer
    icons = bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys()
    assert all(icon in icons for icon, _ in HINTS)
    labels = []
    row = SimpleNamespace(label=lambda text, icon="NONE": labels.append((icon, text)), separator=lambda: None)
    header = SimpleNamespace(layout=SimpleNamespace(row=lambda align=False: row))
    _status_drawer(HINTS, "58 fps")(header, None)
    assert labels[0] == ("MOUSE_LMB", "Grab") and labels[-1] == ("NONE", "58 fps")


def test_drag_settings_property_group_round_trips():
    import tree_growth
    tree_growth.register()
    try:
        props = bpy.context.scene.tree_growth_drag
        props.stiffness_exponent, props.frequency, props.mode = 2.0, 3.0, "physical"
        props.propagation, props.stiffness_rule = "thesis", "thesis"
        settings = props.as_settings()
        assert (settings.stiffness_exponent, settings.frequency, settings.mode) == (2.0, 3.0, "physical")
        solver = settings.solver(tree())
        assert solver.stiffness_exponent == 2.0 and solver.mode == "physical"
        assert solver.propagation == "thesis" and solver.stiffness_rule == "thesis" and solver.exponent == 1.0
    finally:
        tree_growth.unregister()


def test_every_drag_physics_setting_is_in_the_panel_with_its_range_and_tooltip():
    import tree_growth
    from tree_growth.core.settings import drag_settings
    from tree_growth.ui.drag import TREE_PT_drag
    tree_growth.register()
    try:
        props = bpy.context.scene.tree_growth_drag
        rna = props.bl_rna.properties
        names = [s.name for s in drag_settings()]
        assert {"mode", "propagation", "stiffness_rule", "stiffness", "stiffness_exponent", "frequency",
                "damping", "strength", "max_angle"} <= set(names)
        for s in drag_settings():
            prop = rna[s.name]
            assert prop.description and prop.name == s.label
            if s.meta.get("choices"):
                assert [item.identifier for item in prop.enum_items] == list(s.meta["choices"])
                assert all(item.description for item in prop.enum_items)
                assert prop.default == s.default
            else:
                assert (prop.hard_min, prop.hard_max) == pytest.approx((s.meta["min"], s.meta["max"]))
                assert prop.default == pytest.approx(s.default)
        assert "Thesis" in rna["propagation"].enum_items["thesis"].name
        assert "linear" in rna["stiffness_rule"].enum_items["thesis"].name.lower()
        drawn = []
        layout = SimpleNamespace(use_property_split=False, operator=lambda *a, **k: None,
                                 row=lambda: SimpleNamespace(prop=lambda data, name: drawn.append(name),
                                                             active=True))
        TREE_PT_drag.draw(SimpleNamespace(layout=layout), SimpleNamespace(scene=bpy.context.scene))
        assert drawn == names
    finally:
        tree_growth.unregister()


@pytest.mark.parametrize("matrix", [Matrix.Scale(0.0, 4), Matrix.Diagonal((1.0, 1.0, 0.0, 1.0)),
                                    Matrix.Translation((float("nan"), 0.0, 0.0))],
                         ids=["zero-scale", "flat-on-z", "nan-location"])
def test_a_tree_with_a_degenerate_transform_is_refused_before_anything_changes(matrix):
    obj = make_tree([list(row) for row in matrix])
    before = tree_object.read_skeleton(obj).positions.copy()
    with pytest.raises(TreeGrowthError, match="scaled to nothing"):
        TreeDragTool(obj, Host(), clock=FrameClock())
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, before)


def test_the_modal_ends_cleanly_when_the_view_goes_degenerate_mid_drag():
    """A driver or script scales the tree to 0 during a drag: one report, the tree as it was."""
    obj = make_tree()
    tool, original, (x, y) = drag_the_twig(obj, 5)
    obj.matrix_world = Matrix.Scale(0.0, 4)
    reports, finished = [], []
    operator = SimpleNamespace(tool=tool, report=lambda kind, text: reports.append((kind, text)),
                               _finish=lambda context, result: finished.append(result) or {result})
    context = SimpleNamespace(mode="OBJECT")
    result = TREE_OT_drag_branches.modal(operator, context, event("MOUSEMOVE", "NOTHING", x + 40, y))
    assert result == {CANCELLED} and finished == [CANCELLED]
    assert len(reports) == 1 and reports[0][0] == {"ERROR"} and "degenerate" in reports[0][1]
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, original)
