"""The sidebar's operators, run headless: real trees, each keeping its own settings; bad input
refused in one line with the scene as it was."""
import types

import bpy
import pytest
from mathutils import Vector

from tree_growth.blender import geometry_nodes, tree_object
from tree_growth.core.errors import GrowCancelled
from tree_growth.core.pipeline import grow_request
from tree_growth.core.settings import GrowRequest
from tree_growth.ui import growing
from tree_growth.ui.settings_io import read_request


pytestmark = pytest.mark.usefixtures("registered")  # the fixture is in conftest.py


def scene_state():
    objects = sorted((o.name, o.type, tuple(round(v, 6) for v in o.location), o.hide_get(),
                      o.parent.name if o.parent else "") for o in bpy.data.objects)
    return objects, len(bpy.data.meshes), len(bpy.data.hair_curves)


def add_monkey():
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3.0))
    return bpy.context.active_object


def fast_settings():
    settings = bpy.context.scene.tree_growth
    settings.voxels.resolution = 64
    settings.space_colonization.attraction_points = 500
    return settings


def grown_monkey_tree():
    """A tree grown at fast settings into a Suzanne crown; the tree is the active object."""
    add_monkey()
    fast_settings()
    assert bpy.ops.tree.grow() == {"FINISHED"}
    return bpy.context.active_object


def trees():
    return [o for o in bpy.data.objects if tree_object.is_tree(o)]


def test_grow_builds_a_tree_that_keeps_its_own_settings_and_hides_the_crown():
    crown = add_monkey()
    settings = fast_settings()
    settings.look.sides = 5
    before = crown.matrix_world.copy(), len(crown.data.vertices)
    assert bpy.ops.tree.grow() == {"FINISHED"}
    tree = bpy.context.active_object
    assert tree_object.is_tree(tree) and tree is not crown
    own = tree.tree_growth
    assert own.grown and own.crown_object == crown and own.look.sides == 5 and own.voxels.resolution == 64
    assert read_request(own) == read_request(settings)
    info = tree_object.tree_info(tree)
    assert info["request"] == read_request(settings).to_dict()
    assert crown.hide_get()  # "Hide Crown" is on by default
    assert (crown.matrix_world.copy(), len(crown.data.vertices)) == before  # the user's mesh is untouched
    assert tree_object.evaluated_mesh_stats(tree)["vertices"] > 0


def test_hide_crown_off_keeps_the_crown_visible():
    crown = add_monkey()
    fast_settings().options.hide_crown = False
    bpy.ops.tree.grow()
    assert not crown.hide_get()


def test_selecting_a_tree_edits_its_own_settings_not_the_sidebars():
    add_monkey()
    settings = fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    assert growing.source_settings(bpy.context) == (tree.tree_growth, tree)
    settings.space_colonization.attraction_points = 900  # the scene's settings: the tree keeps its own
    assert tree.tree_growth.space_colonization.attraction_points == 500


def test_regrow_uses_the_trees_own_settings_and_the_next_seed_after_a_crown_rename():
    crown = add_monkey()
    settings = fast_settings()
    settings.generator = "fractal"
    settings.look.rings = 3
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    name, first = tree.name, tree_object.read_skeleton(tree).positions.copy()
    settings.generator, settings.look.rings = "space_colonization", 8  # the sidebar moves on
    crown.name = "A new name"
    crown.location.x += 1.0
    bpy.context.view_layer.objects.active = tree
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    tree = bpy.context.active_object
    info = tree_object.tree_info(tree)
    assert tree.name == name and len(trees()) == 1
    assert (info["generator"], info["seed"], tree.tree_growth.seed) == ("fractal", 1, 1)
    assert tree.tree_growth.look.rings == 3 and tree.tree_growth.crown_object.name == "A new name"
    assert info["source"] == "A new name"
    positions = tree_object.read_skeleton(tree).positions
    assert positions.shape != first.shape or not (positions == first).all()


def test_a_reopened_file_keeps_each_trees_settings_and_regrows_with_them(tmp_path):
    crown = add_monkey()
    settings = fast_settings()
    settings.space_colonization.attraction_points = 400
    settings.radii.exponent = 2.3
    bpy.ops.tree.grow()
    settings.space_colonization.attraction_points = 700
    path = str(tmp_path / "trees.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.objects["Suzanne tree"]
    assert tree.tree_growth.space_colonization.attraction_points == 400
    assert tree.tree_growth.radii.exponent == pytest.approx(2.3)
    assert bpy.context.scene.tree_growth.space_colonization.attraction_points == 700
    bpy.data.objects["Suzanne"].name = "Renamed after reopening"
    bpy.context.view_layer.objects.active = tree
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    info = tree_object.tree_info(bpy.context.active_object)
    assert info["params"]["attraction_points"] == 400 and info["exponent"] == pytest.approx(2.3)
    assert info["source"] == "Renamed after reopening"


def test_a_script_may_set_the_generator_and_seed_and_gets_the_rest_from_the_sidebar():
    add_monkey()
    fast_settings()
    assert bpy.ops.tree.grow(generator="fractal", seed=9, replace_selected=False) == {"FINISHED"}
    own = bpy.context.active_object.tree_growth
    assert (own.generator, own.seed, own.voxels.resolution) == ("fractal", 9, 64)


@pytest.mark.skipif(bpy.app.version < (5, 1, 0), reason="bpy.ops takes a dict for a group property from 5.1 on")
def test_a_script_may_set_any_setting_of_the_redo_panel():
    add_monkey()
    fast_settings()
    assert bpy.ops.tree.grow(request={"generator": "fractal", "look": {"sides": 6},
                                      "fractal": {"max_branches": 300}}) == {"FINISHED"}
    own = bpy.context.active_object.tree_growth
    assert (own.generator, own.look.sides, own.fractal.max_branches) == ("fractal", 6, 300)
    assert own.voxels.resolution == 64  # not given: from the sidebar


def test_add_mesh_tree_grows_a_mesh_free_crown_at_the_cursor():
    bpy.context.scene.cursor.location = (3.0, -2.0, 0.0)
    fast_settings()
    assert bpy.ops.tree.add_tree() == {"FINISHED"}
    tree = bpy.context.active_object
    own = tree.tree_growth
    assert tree_object.is_tree(tree) and own.crown.shape == "ellipsoid" and own.crown_object is None
    root = tree.matrix_world @ Vector(tree_object.read_skeleton(tree).positions[0])
    assert tuple(own.crown.location) == pytest.approx((3.0, -2.0, 0.0))
    assert root[:2] == pytest.approx((3.0, -2.0), abs=0.3)
    assert bpy.ops.tree.regrow() == {"FINISHED"}  # a mesh-free tree regrows without any mesh
    assert len(trees()) == 1


def test_add_menu_has_the_tree_entry():
    from tree_growth.ui import operators
    assert operators.menu_add_tree in bpy.types.VIEW3D_MT_mesh_add._dyn_ui_initialize()
    assert bpy.ops.tree.add_tree.get_rna_type().name == "Tree"


@pytest.mark.parametrize("make_selection, message", [
    (lambda: None, "Select a mesh"),
    (lambda: bpy.ops.object.empty_add(), "'Empty' is an empty, not a mesh"),
    (lambda: bpy.ops.object.camera_add(), "is a camera, not a mesh"),
])
def test_grow_refuses_non_mesh_selections_and_leaves_the_scene_untouched(make_selection, message):
    make_selection()
    before = scene_state()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.tree.grow()
    assert scene_state() == before


def test_a_failed_grow_changes_nothing():
    mesh = bpy.data.meshes.new("empty")
    obj = bpy.data.objects.new("empty", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    before = scene_state()
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.tree.grow()
    assert scene_state() == before
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, 3))
    before = scene_state()
    with pytest.raises(RuntimeError, match="flat") as err:
        bpy.ops.tree.grow()
    assert "Internal error" not in str(err.value)  # bad input, reported as such
    assert scene_state() == before


def test_regrow_of_a_tree_whose_crown_is_gone_says_so_and_keeps_the_tree():
    crown = add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    bpy.data.objects.remove(crown)
    bpy.context.view_layer.objects.active = tree
    before = scene_state()
    with pytest.raises(RuntimeError, match="crown mesh of 'Suzanne tree' is gone"):
        bpy.ops.tree.regrow()
    assert scene_state() == before


@pytest.mark.parametrize("stored", ["not json", "[1, 2]", '{"seed": "x"}', '{"generator": "oak"}'])
def test_regrow_with_damaged_stored_settings_is_a_message_not_a_traceback(stored):
    tree = grown_monkey_tree()
    tree.tree_growth.grown = False  # a tree from a script or an older version: its info is all there is
    tree[tree_object.INFO_KEY] = stored
    before = scene_state()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.tree.regrow()
    assert "damaged" in str(err.value) and "Internal error" not in str(err.value)
    assert scene_state() == before


def test_thicken_is_in_place_clamped_at_the_maximum_and_refused_without_the_bark_modifier():
    tree = grown_monkey_tree()
    assert bpy.ops.tree.thicken(factor=2.0) == {"FINISHED"}
    assert geometry_nodes.get_tube_input(tree, "Thickness") == pytest.approx(2.0)
    assert tree.tree_growth.look.thickness == pytest.approx(2.0)
    for _ in range(12):
        bpy.ops.tree.thicken(factor=100.0)
    assert tree.tree_growth.look.thickness == 100.0  # the schema's maximum, not 1e24
    assert geometry_nodes.get_tube_input(tree, "Thickness") == pytest.approx(100.0)
    tree.modifiers.remove(tree.modifiers[geometry_nodes.MODIFIER_NAME])
    for op in (bpy.ops.tree.thicken, bpy.ops.tree.apply_mesh):
        with pytest.raises(RuntimeError, match="lost its bark modifier"):
            op()


def test_look_settings_of_a_tree_change_its_mesh_in_place():
    tree = grown_monkey_tree()
    name = tree.name
    tree.tree_growth.look.sides = 4
    assert bpy.data.objects[name] == tree and geometry_nodes.get_tube_input(tree, "Sides") == 4


def test_voxelize_shows_the_crowns_voxels():
    add_monkey()
    fast_settings()
    assert bpy.ops.tree.voxelize() == {"FINISHED"}
    preview = bpy.data.objects.get("Suzanne voxels")
    assert preview is not None and len(preview.data.vertices) > 100


def test_apply_to_mesh_makes_a_mesh_copy():
    tree = grown_monkey_tree()
    verts = tree_object.evaluated_mesh_stats(tree)["vertices"]
    assert bpy.ops.tree.apply_mesh() == {"FINISHED"}
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and o.name.startswith(tree.name) and o != tree]
    assert len(meshes) == 1 and len(meshes[0].data.vertices) == verts
    assert tree_object.is_tree(tree)  # the tree is kept


def test_live_mode_regrows_the_tree_whose_settings_change():
    tree = grown_monkey_tree()
    nodes = tree_object.tree_info(tree)["nodes"]
    tree.tree_growth.space_colonization.attraction_points = 1500  # live off: nothing happens
    assert tree_object.tree_info(bpy.context.active_object)["nodes"] == nodes
    bpy.context.scene.tree_growth_ui.live = True
    bpy.context.active_object.tree_growth.space_colonization.attraction_points = 200
    tree = bpy.context.active_object
    assert len(trees()) == 1 and tree_object.tree_info(tree)["params"]["attraction_points"] == 200
    assert tree_object.tree_info(tree)["nodes"] < nodes
    tree.tree_growth.seed = 11
    assert tree_object.tree_info(bpy.context.active_object)["seed"] == 11


def test_a_live_regrow_problem_is_shown_in_the_sidebar_and_the_tree_is_kept():
    crown = add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    ui = bpy.context.scene.tree_growth_ui
    ui.live = True
    bpy.data.objects.remove(crown)
    tree.tree_growth.space_colonization.attraction_points = 300
    assert "gone" in ui.live_error
    assert trees() == [tree]


def test_regrow_with_live_on_grows_once(monkeypatch):
    add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    bpy.context.scene.tree_growth_ui.live = True
    calls = []
    real = growing.grow_in_scene
    monkeypatch.setattr(growing, "grow_in_scene", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    assert len(calls) == 1  # writing the tree's new seed must not start a second, live grow
    assert len(trees()) == 1 and bpy.context.active_object.tree_growth.seed == 1


def test_the_grow_job_runs_the_request_off_the_main_thread_and_stops_when_cancelled():
    request = GrowRequest.build(seed=4, params={"attraction_points": 300},
                                crown={"shape": "ellipsoid"}, voxels={"resolution": 64})
    job = growing.GrowJob(request, None).start()
    assert job.wait(300) and job.error is None
    expected, _info, _volume = grow_request(request)
    assert job.result[0].equals(expected) and job.fraction == 1.0
    cancelled = growing.GrowJob(request, None)
    cancelled.cancel()
    cancelled.start()
    assert cancelled.wait(300) and isinstance(cancelled.error, GrowCancelled) and cancelled.result is None


class _TinyBudget:
    """A stand-in for core/budget.py with a 1-byte limit: every grow is over it."""

    class Estimate:
        bytes = 10 ** 12

        def describe(self):
            return "growing: up to 5,000,000 nodes, about 931.3 GiB"

    def estimate_grow(self, volume, generator, params):
        return self.Estimate()

    def memory_limit(self):
        return 1

    def check_mesh(self, tree, look=None, limit_bytes=None, **counts):
        return None  # the grow is over the budget; the small tree's mesh is not

    def check(self, estimate, limit=None):
        from tree_growth.core.errors import TreeGrowthError
        raise TreeGrowthError(f"{estimate.describe()}, more than this machine can spare")


def test_a_grow_past_the_memory_budget_is_refused_with_the_estimate_and_changes_nothing(monkeypatch):
    from tree_growth.core import pipeline
    add_monkey()
    fast_settings()
    monkeypatch.setattr(pipeline, "_budget", _TinyBudget())
    assert pipeline.over_budget(read_request(bpy.context.scene.tree_growth), None)[1] == 1
    before = scene_state()
    with pytest.raises(RuntimeError, match="931.3 GiB"):
        bpy.ops.tree.grow()
    assert scene_state() == before
    assert bpy.ops.tree.grow(over_budget_ok=True) == {"FINISHED"}  # what "Grow Anyway" runs


class _FakeWindowManager:
    def __init__(self):
        self.progress = []
        self.popups = []

    def event_timer_add(self, step, window=None):
        return "timer"

    def progress_begin(self, low, high):
        self.progress.append("begin")

    def modal_handler_add(self, op):
        return True

    def popup_menu(self, draw, title="", icon="NONE"):
        self.popups.append((title, draw))

    def progress_update(self, value):
        self.progress.append(value)

    def progress_end(self):
        self.progress.append("end")

    def event_timer_remove(self, timer):
        pass


def _modal_op(job, parts):
    """The modal half of Grow, driven by hand: Blender runs modal operators only with a window."""
    from tree_growth.ui import operators
    reports = []
    op = types.SimpleNamespace(_job=job, _timer=None, _parts=parts,
                               report=lambda kind, text: reports.append((set(kind), text)))
    op.over_budget_ok = False
    for name in ("_stop", "_finish", "modal", "_run_modal", "_begin"):
        setattr(op, name, types.MethodType(getattr(operators._GrowBase, name), op))
    return op, reports


def _fake_context():
    status = []
    context = types.SimpleNamespace(
        window_manager=_FakeWindowManager(), window=None, workspace=types.SimpleNamespace(status_text_set=status.append),
        selected_objects=bpy.context.selected_objects, view_layer=bpy.context.view_layer,
        active_object=bpy.context.active_object, scene=bpy.context.scene)
    return context, status


def test_the_modal_grow_shows_progress_builds_the_tree_when_done_and_esc_changes_nothing():
    request = GrowRequest.build(seed=2, params={"attraction_points": 300},
                                crown={"shape": "ellipsoid"}, voxels={"resolution": 64})
    before = scene_state()
    job = growing.GrowJob(request).start()
    op, reports = _modal_op(job, (request, None, None))
    context, status = _fake_context()
    escape = types.SimpleNamespace(type="ESC", value="PRESS")
    assert op.modal(context, escape) == {"CANCELLED"}
    job.wait(300)
    assert scene_state() == before and reports[-1][0] == {"WARNING"} and status[-1] is None
    job = growing.GrowJob(request).start()
    op, reports = _modal_op(job, (request, None, None))
    context, status = _fake_context()
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING")
    while op.modal(context, timer) == {"RUNNING_MODAL"}:
        job.wait(0.05)
    assert reports[-1][0] == {"INFO"} and "Grew" in reports[-1][1]
    assert len(trees()) == 1 and trees()[0].tree_growth.seed == 2
    assert "end" in context.window_manager.progress and status[-1] is None


def test_regrow_edits_the_tree_in_place_and_keeps_what_the_user_set_on_it():
    tree = grown_monkey_tree()
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    child = bpy.data.objects.new("Child", None)
    bpy.context.scene.collection.objects.link(child)
    child.parent = tree
    tree.parent = parent
    tree["my_note"] = "keep me"
    extra = bpy.data.collections.new("Extra")
    bpy.context.scene.collection.children.link(extra)
    extra.objects.link(tree)
    tree.modifiers.new("My Bevel", "BEVEL")
    tree.hide_render = True
    data, name = tree.data, tree.name
    bpy.context.view_layer.objects.active = tree
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    assert bpy.context.active_object == tree and bpy.data.objects[name] == tree and tree.data == data
    assert tree.parent == parent and child.parent == tree and tree["my_note"] == "keep me"
    assert extra in tree.users_collection and "My Bevel" in tree.modifiers and tree.hide_render
    assert tree.tree_growth.seed == 1 and tree_object.tree_info(tree)["seed"] == 1


def _run_to_the_end(op, context):
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING")
    while (result := op.modal(context, timer)) == {"RUNNING_MODAL"}:
        op._job.wait(0.05)
    return result


class _Popup:
    """What a popup menu's draw function lays out: its labels and its buttons' properties."""

    def __init__(self, draw):
        self.labels, self.buttons = [], []
        draw(types.SimpleNamespace(layout=self), None)

    def label(self, text=""):
        self.labels.append(text)

    def separator(self):
        pass

    def operator(self, idname, text="", icon="NONE"):
        props = types.SimpleNamespace(idname=idname, text=text, grow=True)
        self.buttons.append(props)
        return props


def test_a_grow_past_the_budget_voxelizes_on_the_jobs_thread_then_asks_on_blenders(monkeypatch):
    """The crown is voxelized once, off Blender's thread (the UI froze for seconds at detail 512);
    the question comes after it, on Blender's thread; Cancel leaves the scene as it was and Grow
    Anyway grows on the kept voxels."""
    import threading
    from tree_growth.core import pipeline
    crown = add_monkey()
    fast_settings()
    request = read_request(bpy.context.scene.tree_growth)
    monkeypatch.setattr(pipeline, "_budget", _TinyBudget())
    voxelized_on = []
    real_voxelize = pipeline.voxelize

    def voxelize(*args):
        voxelized_on.append(threading.current_thread())
        return real_voxelize(*args)
    monkeypatch.setattr(pipeline, "voxelize", voxelize)
    before = scene_state()
    for answer in ("Cancel", "Grow Anyway"):
        op, reports = _modal_op(None, None)
        context, status = _fake_context()
        assert op._begin(context, (request, crown, None)) == {"RUNNING_MODAL"}
        assert _run_to_the_end(op, context) == {"CANCELLED"}  # nothing grew: the question is open
        assert voxelized_on[-1] is not threading.main_thread() and len(voxelized_on) == 1
        assert scene_state() == before and op._job.result is None and status[-1] is None
        (title, draw), = context.window_manager.popups
        popup = _Popup(draw)
        assert "large" in title and any("931.3 GiB" in line for line in popup.labels)
        button = next(b for b in popup.buttons if b.text == answer)
        assert button.idname == "tree.grow_anyway"
        assert bpy.ops.tree.grow_anyway(grow=button.grow) == ({"FINISHED"} if button.grow else {"CANCELLED"})
        if not button.grow:
            assert scene_state() == before
            voxelized_on.clear()
    assert len(voxelized_on) == 1  # the yes grew on the question's voxels
    assert len(trees()) == 1 and tree_object.tree_info(trees()[0])["nodes"] > 10
    with pytest.raises(RuntimeError, match="no grow is waiting"):
        bpy.ops.tree.grow_anyway()  # the answer is used once


def test_a_grow_that_fits_voxelizes_and_grows_in_one_job_without_a_question():
    crown = add_monkey()
    fast_settings()
    request = read_request(bpy.context.scene.tree_growth)
    op, reports = _modal_op(None, None)
    context, _status = _fake_context()
    op._begin(context, (request, crown, None))
    assert _run_to_the_end(op, context) == {"FINISHED"} and not context.window_manager.popups
    assert len(trees()) == 1 and "Grew" in reports[-1][1]
