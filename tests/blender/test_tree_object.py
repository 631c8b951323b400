"""Skeleton -> tree object (a mesh in chain layout + the bark-and-leaves modifier) -> .blend
-> Skeleton; origin at the trunk base; set_look; regrow in place."""
import bpy
import numpy as np

from tree_growth.core.chains import chain_layout
import pytest

from tree_growth.blender import geometry_nodes, tree_object
from tree_growth.core import Skeleton, assign_radii
from tree_growth.core.errors import TreeGrowthError


def random_tree(n, seed=0, offset=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    pos = np.zeros((n, 3))
    steps = rng.normal(size=(n, 3)) * 0.1 + [0, 0, 0.2]
    for i in range(1, n):  # small n only: test data, not library code
        pos[i] = pos[parents[i]] + steps[i]
    return assign_radii(Skeleton(pos + offset, parents), tip_radius=0.01)


def local(skel):
    return Skeleton(skel.positions - skel.positions[0], skel.parents, skel.radii, skel.depth)


def test_build_and_read_back_identical_skeleton():
    skel = random_tree(200)
    obj = tree_object.build_tree_object(skel, info={"generator": "test", "seed": 7})
    assert obj.type == "MESH" and tree_object.is_tree(obj)
    tips = len(skel.tips())
    # one polyline per chain: every node once, plus a copy of the fork for each lateral chain
    # (two more for a thick lateral's collar and lead, core/chains.py)
    layout = chain_layout(skel.parents, skel.radii)
    collared = int(np.sum(layout.own_start[1:] - layout.offsets[1:-1] > 1))
    assert len(obj.data.vertices) == layout.vertex_count > len(skel) + tips - 1 and collared > 0
    assert len(obj.data.vertices) <= len(skel) + tips - 1 + 2 * collared
    assert len(obj.data.edges) == layout.vertex_count - tips
    assert len(obj.data.polygons) == 0
    back = tree_object.read_skeleton(obj)
    assert back.equals(skel, atol=1e-5)  # positions go through float32 in Blender's attributes
    assert tree_object.tree_info(obj)["seed"] == 7
    assert "tree_growth" not in obj.keys()  # the settings helper's registered property owns that name


def test_origin_is_the_trunk_base():
    skel = random_tree(50, offset=(3.0, -2.0, 0.5))
    obj = tree_object.build_tree_object(skel)
    assert np.allclose(obj.location, skel.positions[0])
    back = tree_object.read_skeleton(obj)
    assert np.allclose(back.positions[0], 0.0) and back.equals(local(skel), atol=1e-5)
    mesh = tree_object.evaluated_tube_mesh(obj)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    node = np.empty(len(mesh.vertices), np.int32)
    mesh.attributes["tg_node"].data.foreach_get("value", node)
    root_ring = co.reshape(-1, 3)[node == 0]
    assert len(root_ring) and np.abs(root_ring[:, 2]).min() < 1e-6  # the bottom ring sits on the origin
    assert np.linalg.norm(root_ring[:, :2], axis=1).max() < 2 * skel.radii[0]


def test_saved_blend_reopens_into_the_same_tree(tmp_path):
    skel = random_tree(120, seed=3)
    obj = tree_object.build_tree_object(skel, name="Saved tree", info={"seed": 3})
    moved = skel.positions.copy()
    moved[5:] += 0.05
    tree_object.set_pose(obj, moved)
    geometry_nodes.set_look(obj, leaf_density=12.0, detail="medium")
    path = str(tmp_path / "tree.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Saved tree"]
    back = tree_object.read_skeleton(obj)
    assert np.allclose(back.positions, moved, atol=1e-5)
    assert np.allclose(tree_object.read_rest_positions(obj), skel.positions, atol=1e-5)
    assert np.allclose(back.radii, skel.radii, atol=1e-6) and np.array_equal(back.depth, skel.depth)
    assert geometry_nodes.get_look(obj, "leaf_density") == pytest.approx(12.0)
    assert geometry_nodes.get_look(obj, "detail") == pytest.approx(0.35)
    assert tree_object.evaluated_mesh_stats(obj)["vertices"] > 0


def test_set_pose_rejects_wrong_shapes_and_nan():
    skel = random_tree(10)
    obj = tree_object.build_tree_object(skel)
    with pytest.raises(TreeGrowthError):
        tree_object.set_pose(obj, skel.positions[:-1])
    bad = skel.positions.copy()
    bad[3, 1] = np.nan
    with pytest.raises(TreeGrowthError):
        tree_object.set_pose(obj, bad)
    assert tree_object.read_skeleton(obj).equals(skel, atol=1e-5)


def test_set_rest_pose_and_radii():
    skel = random_tree(40)
    obj = tree_object.build_tree_object(skel)
    bent = skel.positions + np.linspace(0, 0.3, len(skel))[:, None] * [1, 0, 0]
    tree_object.set_rest_pose(obj, bent)
    assert np.allclose(tree_object.read_rest_positions(obj), bent, atol=1e-5)
    tree_object.set_radii(obj, skel.radii * 2)
    assert np.allclose(tree_object.read_skeleton(obj).radii, skel.radii * 2, rtol=1e-6)
    with pytest.raises(TreeGrowthError):
        tree_object.set_radii(obj, -skel.radii)


def test_building_needs_radii_and_branches():
    with pytest.raises(TreeGrowthError, match="radii"):
        tree_object.build_tree_object(Skeleton([[0, 0, 0], [0, 0, 1]], [-1, 0]))
    with pytest.raises(TreeGrowthError, match="no branches"):
        tree_object.build_tree_object(Skeleton([[0, 0, 0]], [-1], radii=[0.1]))
    with pytest.raises(TreeGrowthError, match="sides"):
        tree_object.build_tree_object(random_tree(5), look={"sides": 2})
    assert len(bpy.data.objects) == 0 and len(bpy.data.meshes) == 0


def test_set_look_validates_everything_before_setting_anything():
    obj = tree_object.build_tree_object(random_tree(20))
    geometry_nodes.set_look(obj, sides=6, leaf_orientation="random", detail="low")
    assert geometry_nodes.get_look(obj, "sides") == 6
    assert geometry_nodes.get_look(obj, "leaf_orientation") == "random"
    assert geometry_nodes.get_look(obj, "detail") == pytest.approx(0.1)
    for bad in ({"sides": 1, "thickness": 2.0}, {"leaf_orientation": "sideways"}, {"detail": "ultra"}, {"colour": 3},
                {"leaf_object": "Leaf"}, {"leaf_size": float("nan")}):
        with pytest.raises(TreeGrowthError):
            geometry_nodes.set_look(obj, **{"sides": 9, **bad})
        assert geometry_nodes.get_look(obj, "sides") == 6


def test_replace_skeleton_keeps_everything_the_user_set():
    tree = tree_object.build_tree_object(random_tree(60), name="Oak", info={"seed": 1})
    # what a user does to a tree
    parent = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(parent)
    tree.parent = parent
    tree.location = (1.0, 2.0, 0.0)
    tree["note"] = "keep me"
    second = bpy.data.collections.new("Orchard")
    bpy.context.scene.collection.children.link(second)
    second.objects.link(tree)
    extra = tree.modifiers.new("Bend", "SIMPLE_DEFORM")
    material = bpy.data.materials.new("My bark")
    tree.data.materials.append(material)
    tree.hide_render = True
    child = bpy.data.objects.new("Bird", None)
    bpy.context.scene.collection.objects.link(child)
    child.parent = tree
    child.location = (0.0, 0.0, 3.0)
    bpy.context.view_layer.update()
    child_world = child.matrix_world.copy()
    tree_world = tree.matrix_world.copy()
    data_name = tree.data.name

    new = random_tree(90, seed=5, offset=(4.0, 4.0, 0.0))
    tree_object.replace_skeleton(tree, new, info={"seed": 2})
    bpy.context.view_layer.update()
    assert bpy.data.objects["Oak"] == tree and sum(tree_object.is_tree(o) for o in bpy.data.objects) == 1
    assert tree_object.read_skeleton(tree).equals(local(new), atol=1e-5)
    assert tree_object.tree_info(tree)["seed"] == 2
    assert tree.parent == parent and tree["note"] == "keep me"
    assert {c.name for c in tree.users_collection} == {"Scene Collection", "Orchard"}
    assert [m.name for m in tree.modifiers] == [geometry_nodes.MODIFIER_NAME, extra.name]
    assert tree.data.name == data_name and list(tree.data.materials)[-1] == material
    assert tree.hide_render and child.parent == tree
    assert np.allclose(np.array(child.matrix_world), np.array(child_world))
    assert np.allclose(np.array(tree.matrix_world), np.array(tree_world))
    assert tree_object.evaluated_mesh_stats(tree)["vertices"] > 0


def test_broken_trees_give_one_clear_message():
    tree = tree_object.build_tree_object(random_tree(20))
    tree["tg_info"] = "{not json"
    with pytest.raises(TreeGrowthError, match="JSON"):
        tree_object.tree_info(tree)
    tree.modifiers.remove(tree.modifiers[geometry_nodes.MODIFIER_NAME])
    with pytest.raises(TreeGrowthError, match="modifier"):
        geometry_nodes.set_look(tree, thickness=2.0)
    with pytest.raises(TreeGrowthError, match="not a tree"):
        tree_object.read_skeleton(bpy.data.objects.new("Empty", None))


def test_automatic_leaves_scale_with_the_crown_and_a_set_size_does_not():
    """A 0.2 m crown and a 50 m one get leaves of the same share of the crown (the branches already
    scale); the crown's extent comes from the grow's info, else from the tree itself."""
    skel = random_tree(60, seed=1)
    small = tree_object.build_tree_object(skel, name="Small", info={"crown_extent": 0.2})
    large = tree_object.build_tree_object(skel, name="Large", info={"crown_extent": 50.0})
    assert geometry_nodes.get_look(small, "leaf_size") == pytest.approx(0.008, rel=1e-5)
    assert geometry_nodes.get_look(large, "leaf_size") == pytest.approx(2.0, rel=1e-5)
    assert geometry_nodes.get_look(small, "leaf_density") * 0.2 == pytest.approx(120.0, rel=1e-5)
    fixed = tree_object.build_tree_object(skel, name="Fixed", info={"crown_extent": 50.0},
                                          look={"leaf_size": 0.12, "leaf_density": 40.0})
    assert geometry_nodes.get_look(fixed, "leaf_size") == pytest.approx(0.12, rel=1e-5)
    unknown = tree_object.build_tree_object(skel, name="No info")
    extent = float(np.ptp(skel.positions, axis=0).max())
    assert geometry_nodes.get_look(unknown, "leaf_size") == pytest.approx(0.04 * extent, rel=1e-5)
