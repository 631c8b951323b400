"""The mesh budget before a regrow counts the tree's own leaf object, not only the built-in leaf."""
import bpy
import numpy as np
import pytest

from tree_growth.blender import geometry_nodes, grow, tree_object
from tree_growth.core import budget
from tree_growth.core.errors import TreeGrowthError
from tree_growth.core.radii import assign_radii
from tree_growth.core.settings import GrowRequest
from tree_growth.core.skeleton import Skeleton


def _tree():
    positions = np.array([[0, 0, 0], [0, 0, 1], [0.3, 0, 1.5], [-0.3, 0, 1.5], [0.5, 0, 1.8]], float)
    skeleton = assign_radii(Skeleton(positions, [-1, 0, 1, 1, 2]), 0.01)
    return skeleton, tree_object.build_tree_object(skeleton, name="Tree")


def _heavy_leaf():
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32)
    return bpy.context.active_object


def test_the_built_in_leaf_needs_no_counts():
    _skeleton, tree = _tree()
    assert grow._custom_leaf_counts(tree) == {}
    assert grow._custom_leaf_counts(None) == {}


def test_a_leaf_object_and_a_collection_give_their_largest_mesh():
    _skeleton, tree = _tree()
    leaf = _heavy_leaf()
    geometry_nodes.set_look(tree, leaf_object=leaf)
    counts = grow._custom_leaf_counts(tree)
    mesh = leaf.data
    assert counts == {"leaf_vertices": len(mesh.vertices),
                      "leaf_triangles": len(mesh.loops) - 2 * len(mesh.polygons),
                      "leaf_corners": len(mesh.loops)}
    collection = bpy.data.collections.new("Leaves")
    bpy.ops.mesh.primitive_plane_add()
    collection.objects.link(bpy.context.active_object)
    collection.objects.link(leaf)
    geometry_nodes.set_look(tree, leaf_collection=collection)
    assert grow._custom_leaf_counts(tree)["leaf_vertices"] == len(mesh.vertices)  # the sphere, not the plane


def test_a_heavy_leaf_object_can_push_a_regrow_over_the_budget():
    skeleton, tree = _tree()
    request = GrowRequest.build()
    built_in = budget.estimate_mesh(skeleton, request.look)
    geometry_nodes.set_look(tree, leaf_object=_heavy_leaf())
    heavy = budget.estimate_mesh(skeleton, request.look, **grow._custom_leaf_counts(tree))
    assert heavy.vertices > built_in.vertices
    limit = (built_in.bytes + heavy.bytes) // 2  # the built-in leaves fit, the heavy ones do not
    budget.check_mesh(skeleton, request.look, limit)
    with pytest.raises(TreeGrowthError, match="vertices"):
        grow.check_mesh_budget(request, skeleton, limit, **grow._custom_leaf_counts(tree))
