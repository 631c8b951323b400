import numpy as np
import pytest

import bpy
from tree_growth.blender.picking import IdPicker, ViewProjection
from tree_growth.core import ForceSolver, Skeleton
from tree_growth.ui.drag import DragController, TREE_OT_drag_branches, classes

DT = 1.0 / 60.0
SIZE = 128


def view():
    return ViewProjection.look_at(eye=(0, -12, 2), target=(0, 0, 2), fov=0.6, width=SIZE, height=SIZE)


def tree():
    """Trunk 0->1, branches 1->2 (right) and 1->3 (left), twig 2->4 up."""
    pos = [[0, 0, 0], [0, 0, 1.5], [1.0, 0, 2.3], [-1.0, 0, 2.3], [1.2, 0, 3.4]]
    return Skeleton(pos, [-1, 0, 1, 1, 2], radii=[0.2, 0.2, 0.08, 0.08, 0.04])


class Recorder:
    def __init__(self):
        self.poses, self.rests, self.commits = [], [], 0

    def pose(self, positions):
        self.poses.append(positions.copy())

    def rest(self, positions):
        self.rests.append(positions.copy())

    def commit(self):
        self.commits += 1


def controller_for(skeleton, picker):
    rec = Recorder()
    solver = ForceSolver(skeleton)
    ctl = DragController(solver, picker, rec.pose, view=view(), rest_sink=rec.rest, on_commit=rec.commit)
    return ctl, rec


def twig_pixel(positions, node=4, parent=2):
    return view().to_pixels((0.5 * (np.asarray(positions[node]) + positions[parent]))[None])[0]


def fake_picker(answer):
    return lambda x, y: answer


def drag_right(ctl, x, y, pixels=25, frames=40):
    assert ctl.press(x, y)
    ctl.move(x + pixels, y)
    for _ in range(frames):
        ctl.step(DT)


def test_drag_bends_towards_the_cursor_and_release_springs_back():
    skel = tree()
    ctl, rec = controller_for(skel, fake_picker(4))
    x, y = twig_pixel(skel.positions)
    drag_right(ctl, x, y)
    moved = rec.poses[-1]
    assert moved[4, 0] > skel.positions[4, 0] + 0.05  # the twig follows the cursor to the right
    assert abs(moved[4, 1] - skel.positions[4, 1]) < 1e-6 + 0.2 * abs(moved[4, 0] - skel.positions[4, 0])
    lengths = np.linalg.norm(moved[1:] - moved[skel.parents[1:]], axis=1)
    np.testing.assert_allclose(lengths, skel.segment_lengths(), atol=1e-6)
    assert not ctl.release()  # nothing applied: no undo step
    for _ in range(600):
        ctl.step(DT)
    assert ctl.solver.at_rest
    np.testing.assert_array_equal(rec.poses[-1], skel.positions)
    assert rec.commits == 0 and rec.rests == []


def test_cancel_restores_the_tree_exactly_even_after_apply_pose():
    skel = tree()
    ctl, rec = controller_for(skel, fake_picker(4))
    x, y = twig_pixel(skel.positions)
    drag_right(ctl, x, y, frames=10)
    ctl.apply_pose()
    ctl.move(x - 30, y + 10)
    for _ in range(10):
        ctl.step(DT)
    assert ctl.cancel()
    np.testing.assert_array_equal(rec.poses[-1], skel.positions)
    np.testing.assert_array_equal(rec.rests[-1], skel.positions)  # the applied rest pose is undone too
    np.testing.assert_array_equal(ctl.solver.rest, skel.positions)
    assert not ctl.dragging and rec.commits == 0
    ctl.step(DT)
    np.testing.assert_array_equal(ctl.solver.positions, skel.positions)


def test_apply_pose_sticks_and_is_one_undo_step():
    skel = tree()
    ctl, rec = controller_for(skel, fake_picker(4))
    x, y = twig_pixel(skel.positions)
    drag_right(ctl, x, y)
    ctl.apply_pose()
    bent = ctl.solver.positions.copy()
    assert ctl.release() and rec.commits == 1
    for _ in range(200):
        ctl.step(DT)
    np.testing.assert_array_equal(ctl.solver.positions, bent)
    np.testing.assert_array_equal(rec.rests[-1], bent)
    assert not np.allclose(bent, skel.positions)


def test_press_on_nothing_changes_nothing_and_keys_work():
    skel = tree()
    ctl, rec = controller_for(skel, fake_picker(None))
    assert not ctl.press(5, 5) and not ctl.dragging
    ctl.step(DT)
    assert rec.poses == []  # no pose pushed while nothing moves
    assert ctl.toggle_mode() == "physical" and ctl.toggle_mode() == "modelling"
    ctl.pick = fake_picker(4)
    x, y = twig_pixel(skel.positions)
    assert ctl.press(x, y)
    weak = np.linalg.norm(ctl.move(x + 10, y))
    ctl.stronger()
    strong = np.linalg.norm(ctl.solver.force[4])
    assert strong == pytest.approx(weak * 1.25)
    assert "Modelling" in ctl.status() and "1.25" in ctl.status()


@pytest.mark.usefixtures("gpu_context")
def test_real_gpu_pick_grabs_the_branch_under_the_cursor():
    skel = tree()
    picker = IdPicker()
    try:
        def pick(x, y):
            picker.render_skeleton(ctl.solver.positions, skel.parents, ctl.solver.radii, ctl.view,
                                   key=ctl.solver.version)
            return picker.pick(x, y, tolerance=2)
        ctl, rec = controller_for(skel, pick)
        x, y = twig_pixel(skel.positions)
        assert ctl.hover(x, y) == 4
        x3, y3 = twig_pixel(skel.positions, 3, 1)
        assert ctl.hover(x3, y3) == 3
        assert ctl.hover(3, SIZE - 3) is None
        drag_right(ctl, x3, y3, pixels=-25)
        assert ctl.grabbed == 3 and rec.poses[-1][3, 0] < skel.positions[3, 0] - 0.02
    finally:
        picker.free()


def test_operator_is_exported():
    assert classes == (TREE_OT_drag_branches,)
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


from tree_growth.blender import tree_object  # noqa: E402


def test_drag_a_real_tree_object_read_back_from_a_saved_blend(tmp_path):
    skel = tree()
    obj = tree_object.build_tree_object(skel, name="Tree")
    path = str(tmp_path / "tree.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Tree"]
    assert tree_object.is_tree(obj)
    read = tree_object.read_skeleton(obj)
    solver = ForceSolver(read)
    solver.set_rest(tree_object.read_rest_positions(obj))
    original = read.positions.copy()
    rec = Recorder()
    ctl = DragController(solver, fake_picker(4), lambda p: tree_object.set_pose(obj, p), view=view(),
                         rest_sink=rec.rest)
    x, y = twig_pixel(original)
    drag_right(ctl, x, y, frames=20)
    posed = tree_object.read_skeleton(obj).positions
    assert posed[4, 0] > original[4, 0] + 0.05
    np.testing.assert_allclose(np.linalg.norm(posed[1:] - posed[read.parents[1:]], axis=1),
                               read.segment_lengths(), atol=1e-5)  # float32 in the object
    np.testing.assert_array_equal(tree_object.read_rest_positions(obj), original)
    assert ctl.cancel()
    np.testing.assert_array_equal(tree_object.read_skeleton(obj).positions, original)

