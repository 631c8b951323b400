"""Reading a Blender mesh in world space for the voxelizer, and the voxel preview object."""
import math

import bpy
import numpy as np
import pytest
from mathutils import Vector

from tree_growth.blender.mesh_io import read_world_mesh
from tree_growth.blender.voxel_preview import PREVIEW_KEY, show_voxels
from tree_growth.core import ellipsoid, voxelize


def _suzanne(subdivide=1):
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(1.0, -2.0, 3.0))
    obj = bpy.context.active_object
    obj.rotation_euler = (math.radians(30), math.radians(-20), math.radians(75))
    obj.scale = (1.5, 0.5, 2.0)
    if subdivide:
        mod = obj.modifiers.new("Subdivision", "SUBSURF")
        mod.levels = subdivide
    bpy.context.view_layer.update()
    return obj


def _reference_world_mesh(obj):
    """The evaluated mesh through mathutils, one vertex at a time (fine for a test)."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    world = np.array([tuple(evaluated.matrix_world @ Vector(v.co)) for v in mesh.vertices])
    n_tris = sum(len(p.vertices) - 2 for p in mesh.polygons)
    evaluated.to_mesh_clear()
    return world, n_tris


def test_suzanne_reads_back_evaluated_in_world_space():
    obj = _suzanne(subdivide=1)
    meshes_before = len(bpy.data.meshes)
    verts, tris = read_world_mesh(obj)
    assert len(bpy.data.meshes) == meshes_before  # the temporary mesh was freed
    assert verts.dtype == np.float64 and verts.shape[1] == 3
    assert tris.dtype == np.int32 and tris.shape[1] == 3
    world, n_tris = _reference_world_mesh(obj)
    assert len(tris) == n_tris > 968  # Suzanne has 968 triangles before subdivision
    assert len(verts) == len(world)
    np.testing.assert_allclose(verts.min(0), world.min(0), atol=1e-5)
    np.testing.assert_allclose(verts.max(0), world.max(0), atol=1e-5)
    np.testing.assert_allclose(verts, world, atol=1e-5)
    assert tris.min() >= 0 and tris.max() < len(verts)
    # the transform is really applied: the centre moved and the extents are not the local ones
    assert np.linalg.norm(verts.mean(0) - (1.0, -2.0, 3.0)) < 1.0
    local = np.array([tuple(v.co) for v in obj.data.vertices])
    assert not np.allclose(np.ptp(verts, 0), np.ptp(local, 0), rtol=0.05)


def test_read_mesh_voxelizes_inside_its_world_bounds():
    obj = _suzanne(subdivide=0)
    verts, tris = read_world_mesh(obj)
    grid = voxelize(verts, tris, 64)
    lo, hi = grid.occupied_bounds()
    assert np.all(lo >= verts.min(0) - grid.voxel_size) and np.all(hi <= verts.max(0) + grid.voxel_size)


def test_modifiers_follow_the_given_depsgraph():
    obj = _suzanne(subdivide=2)
    verts_2, tris_2 = read_world_mesh(obj, bpy.context.evaluated_depsgraph_get())
    obj.modifiers["Subdivision"].show_viewport = False
    bpy.context.view_layer.update()
    verts_0, tris_0 = read_world_mesh(obj)
    assert len(tris_0) == 968 and len(tris_2) > 4 * 968


@pytest.mark.parametrize("kind", ["empty", "camera"])
def test_non_mesh_objects_raise(kind):
    data = bpy.data.cameras.new("cam") if kind == "camera" else None
    obj = bpy.data.objects.new(kind, data)
    bpy.context.scene.collection.objects.link(obj)
    with pytest.raises(ValueError, match="mesh"):
        read_world_mesh(obj)
    with pytest.raises(ValueError, match="mesh"):
        read_world_mesh(None)


def test_mesh_without_faces_raises():
    mesh = bpy.data.meshes.new("dots")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 1)], [(0, 1)], [])
    obj = bpy.data.objects.new("dots", mesh)
    bpy.context.scene.collection.objects.link(obj)
    with pytest.raises(ValueError, match="no faces"):
        read_world_mesh(obj)


def test_preview_has_a_point_per_inside_cell_and_is_replaced_in_place():
    volume = ellipsoid(center=(0, 0, 3), size=(2, 2, 3), resolution=24)
    obj = show_voxels(volume)
    assert obj[PREVIEW_KEY]
    assert len(obj.data.vertices) == volume.cell_count
    co = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", co)
    assert volume.contains(co.reshape(-1, 3)).all()
    assert obj.modifiers["Voxel points"].node_group.nodes["Mesh to Points"].inputs["Radius"].default_value \
        == pytest.approx(volume.voxel_size / 2)
    objects, meshes = len(bpy.data.objects), len(bpy.data.meshes)
    again = show_voxels(volume, max_points=100)
    assert again == obj and len(again.data.vertices) == 100
    assert len(bpy.data.objects) == objects and len(bpy.data.meshes) == meshes
    # the evaluated preview is a point cloud of the same size
    evaluated = again.evaluated_get(bpy.context.evaluated_depsgraph_get())
    geometry = evaluated.evaluated_geometry()  # keep it alive while reading its point cloud
    assert geometry.pointcloud is not None and len(geometry.pointcloud.points) == 100


def test_preview_in_a_collection_and_beside_an_unrelated_object_of_the_same_name():
    volume = ellipsoid(resolution=16)
    other = bpy.data.objects.new("Crown voxels", None)
    bpy.context.scene.collection.objects.link(other)
    coll = bpy.data.collections.new("Previews")
    bpy.context.scene.collection.children.link(coll)
    obj = show_voxels(volume, collection=coll, max_points=50)
    assert obj != other and obj.type == "MESH" and coll in obj.users_collection
    assert len(obj.data.vertices) == 50
    with pytest.raises(ValueError, match="max_points"):
        show_voxels(volume, max_points=0)


def test_preview_of_a_big_crown_never_lists_every_inside_cell(monkeypatch):
    # cell_centers of a 4 m crown at detail 512 peaks at 2.9 GB: the preview samples instead
    volume = ellipsoid(center=(0, 0, 3), size=(2, 2, 3), resolution=64)
    monkeypatch.setattr(type(volume), "cell_centers", lambda self: pytest.fail("listed every inside cell"))
    obj = show_voxels(volume, max_points=500)
    co = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    assert len(co) == 500 and volume.contains(co).all()
    lo, hi = volume.occupied_bounds()
    assert np.all(co.max(0) - co.min(0) > 0.8 * (hi - lo))  # spread over the whole crown, not one slab
