"""The sidebar's operators, run headless: they grow real trees and refuse bad input cleanly."""
import bpy
import pytest

import tree_growth
from tree_growth.blender import tree_object


@pytest.fixture(autouse=True)
def registered(fresh_file):
    tree_growth.register()
    yield
    tree_growth.unregister()


def scene_state():
    return sorted((o.name, o.type, tuple(round(v, 6) for v in o.location)) for o in bpy.data.objects), \
        len(bpy.data.meshes), len(bpy.data.hair_curves)


def add_monkey():
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3.0))
    return bpy.context.active_object


def fast_settings():
    settings = bpy.context.scene.tree_growth
    settings.resolution = 64
    settings.space_colonization.attraction_points = 600
    return settings


def test_grow_tree_on_the_active_mesh_builds_a_tree_and_keeps_the_crown():
    crown = add_monkey()
    fast_settings()
    before = crown.matrix_world.copy(), len(crown.data.vertices)
    assert bpy.ops.tree.grow() == {"FINISHED"}
    tree = bpy.context.active_object
    assert tree_object.is_tree(tree) and tree is not crown
    info = tree_object.tree_info(tree)
    assert info["source"] == crown.name and info["generator"] == "space_colonization"
    assert len(tree.data.curves) + 1 == info["nodes"] > 50
    assert (crown.matrix_world.copy(), len(crown.data.vertices)) == before  # the user's mesh is untouched
    assert tree_object.evaluated_mesh_stats(tree)["vertices"] > 0


def test_regrow_replaces_the_tree_in_place_with_the_next_seed():
    add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    first = bpy.context.active_object
    name, seed = first.name, tree_object.tree_info(first)["seed"]
    first_positions = tree_object.read_skeleton(first).positions.copy()
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    tree = bpy.context.active_object
    assert tree.name == name and tree_object.tree_info(tree)["seed"] == seed + 1
    assert sum(tree_object.is_tree(o) for o in bpy.data.objects) == 1
    new_positions = tree_object.read_skeleton(tree).positions
    assert new_positions.shape != first_positions.shape or not (new_positions == first_positions).all()


@pytest.mark.parametrize("make_selection, message", [
    (lambda: None, "Select a mesh"),
    (lambda: bpy.ops.object.empty_add(), "not a mesh"),
    (lambda: bpy.ops.object.camera_add(), "not a mesh"),
])
def test_grow_refuses_non_mesh_selections_and_leaves_the_scene_untouched(make_selection, message):
    make_selection()
    before = scene_state()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.tree.grow()
    assert scene_state() == before


def test_grow_refuses_an_empty_and_a_flat_mesh():
    mesh = bpy.data.meshes.new("empty")
    obj = bpy.data.objects.new("empty", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    before = scene_state()
    with pytest.raises(RuntimeError):
        bpy.ops.tree.grow()
    assert scene_state() == before
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, 3))
    before = scene_state()
    with pytest.raises(RuntimeError):
        bpy.ops.tree.grow()
    assert scene_state() == before


def test_thicken_changes_the_tube_in_place_and_voxelize_shows_points():
    add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    from tree_growth.blender import geometry_nodes
    assert bpy.ops.tree.thicken(factor=2.0) == {"FINISHED"}
    assert geometry_nodes.get_tube_input(tree, "Thickness") == pytest.approx(2.0)
    assert bpy.ops.tree.voxelize() == {"FINISHED"}
    preview = bpy.context.scene.objects.get("Crown voxels") or next(
        o for o in bpy.data.objects if o.name.endswith("voxels"))
    assert preview is not None


def test_apply_to_mesh_makes_a_mesh_copy():
    add_monkey()
    fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    verts = tree_object.evaluated_mesh_stats(tree)["vertices"]
    assert bpy.ops.tree.apply_mesh() == {"FINISHED"}
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and o.name.startswith(tree.name)]
    assert len(meshes) == 1 and len(meshes[0].data.vertices) == verts
    assert tree_object.is_tree(tree)  # the tree is kept


def test_grow_follows_the_sidebar_unless_told_otherwise():
    add_monkey()
    settings = fast_settings()
    settings.seed = 5
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    assert tree_object.tree_info(tree)["seed"] == 5
    bpy.context.view_layer.objects.active = bpy.data.objects["Suzanne"]
    bpy.ops.tree.grow(seed=9, generator="fractal", replace_selected=False)
    info = tree_object.tree_info(bpy.context.active_object)
    assert (info["seed"], info["generator"]) == (9, "fractal")
    assert sum(tree_object.is_tree(o) for o in bpy.data.objects) == 2


def test_live_mode_regrows_the_active_tree_when_a_setting_changes():
    add_monkey()
    settings = fast_settings()
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    nodes = len(tree.data.curves)
    settings.space_colonization.attraction_points = 1500  # live off: nothing happens
    assert len(bpy.context.active_object.data.curves) == nodes
    settings.live = True
    settings.space_colonization.attraction_points = 300
    tree = bpy.context.active_object
    assert tree_object.is_tree(tree) and sum(tree_object.is_tree(o) for o in bpy.data.objects) == 1
    assert tree_object.tree_info(tree)["params"]["attraction_points"] == 300
    assert len(tree.data.curves) < nodes
    settings.seed = 11
    assert tree_object.tree_info(bpy.context.active_object)["seed"] == 11


def test_regrow_with_live_on_grows_once(monkeypatch):
    from tree_growth.ui import operators
    add_monkey()
    settings = fast_settings()
    bpy.ops.tree.grow()
    settings.live = True
    calls = []
    real = operators.grow_in_scene
    monkeypatch.setattr(operators, "grow_in_scene", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert bpy.ops.tree.regrow() == {"FINISHED"}
    assert len(calls) == 1  # setting the sidebar's seed must not start a second, live grow
    assert sum(tree_object.is_tree(o) for o in bpy.data.objects) == 1
    assert tree_object.tree_info(bpy.context.active_object)["seed"] == settings.seed == 1
