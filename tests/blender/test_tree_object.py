"""Skeleton -> tree object -> .blend -> Skeleton, and the tube modifier."""
import bpy
import numpy as np
import pytest

from tree_growth.blender import geometry_nodes, tree_object
from tree_growth.core import Skeleton, assign_radii


def random_tree(n, seed=0):
    rng = np.random.default_rng(seed)
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    pos = np.zeros((n, 3))
    steps = rng.normal(size=(n, 3)) * 0.1 + [0, 0, 0.2]
    for_order = np.arange(1, n)
    # positions by accumulating a random step on the parent's (parents come first)
    for i in for_order:  # small n only: test data, not library code
        pos[i] = pos[parents[i]] + steps[i]
    return assign_radii(Skeleton(pos, parents), tip_radius=0.01)


def test_build_and_read_back_identical_skeleton():
    skel = random_tree(200)
    obj = tree_object.build_tree_object(skel, info={"generator": "test", "seed": 7})
    assert obj.type == "CURVES" and tree_object.is_tree(obj)
    assert len(obj.data.curves) == len(skel) - 1
    back = tree_object.read_skeleton(obj)
    # positions go through float32 in Blender's attributes
    assert back.equals(skel, atol=1e-5)
    assert np.array_equal(back.parents, skel.parents)
    assert tree_object.tree_info(obj)["seed"] == 7


def test_tube_mesh_follows_sides_rings_and_thickness():
    skel = random_tree(30)
    obj = tree_object.build_tree_object(skel, sides=6, rings=4)
    stats = tree_object.evaluated_mesh_stats(obj)
    assert stats["vertices"] == (len(skel) - 1) * 6 * (4 + 1)
    geometry_nodes.set_tube_inputs(obj, sides=12, rings=2)
    assert tree_object.evaluated_mesh_stats(obj)["vertices"] == (len(skel) - 1) * 12 * 3

    def radius_of_trunk_ring():
        mesh = tree_object.evaluated_tube_mesh(obj)
        co = np.empty(len(mesh.vertices) * 3)
        mesh.vertices.foreach_get("co", co)
        ring = co.reshape(-1, 3)[:12]  # the first curve's first ring sits at the root
        return np.linalg.norm(ring[:, :2] - skel.positions[0, :2], axis=1).mean()

    r1 = radius_of_trunk_ring()
    assert r1 == pytest.approx(skel.radii[1], rel=0.05)
    geometry_nodes.set_tube_inputs(obj, thickness=2.0)
    assert radius_of_trunk_ring() == pytest.approx(2 * r1, rel=1e-4)


def test_saved_blend_reopens_into_the_same_tree(tmp_path):
    skel = random_tree(120, seed=3)
    obj = tree_object.build_tree_object(skel, name="Saved tree", info={"seed": 3})
    moved = skel.positions + np.array([0.0, 0.0, 0.0])
    moved[5:] += 0.05
    tree_object.set_pose(obj, moved)
    path = str(tmp_path / "tree.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Saved tree"]
    back = tree_object.read_skeleton(obj)
    assert np.allclose(back.positions, moved, atol=1e-5)
    assert np.allclose(tree_object.read_rest_positions(obj), skel.positions, atol=1e-5)
    assert np.allclose(back.radii, skel.radii, atol=1e-6) and np.array_equal(back.depth, skel.depth)
    assert tree_object.evaluated_mesh_stats(obj)["vertices"] > 0


def test_set_pose_rejects_wrong_shapes_and_nan():
    skel = random_tree(10)
    obj = tree_object.build_tree_object(skel)
    with pytest.raises(ValueError):
        tree_object.set_pose(obj, skel.positions[:-1])
    bad = skel.positions.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        tree_object.set_pose(obj, bad)
    assert tree_object.read_skeleton(obj).equals(skel, atol=1e-5)


def test_building_needs_radii_and_branches():
    with pytest.raises(ValueError, match="radii"):
        tree_object.build_tree_object(Skeleton([[0, 0, 0], [0, 0, 1]], [-1, 0]))
    with pytest.raises(ValueError, match="no branches"):
        tree_object.build_tree_object(Skeleton([[0, 0, 0]], [-1], radii=[0.1]))
    assert len(bpy.data.objects) == 0
