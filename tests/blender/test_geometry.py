"""The tube mesh made by geometry nodes: LOD switching, seamless joints, UVs, attributes, bark."""
import numpy as np
import pytest

import bpy

from tree_growth.core.radii import assign_radii
from tree_growth.core.skeleton import Skeleton
from tree_growth.blender import geometry_nodes, materials, tree_object


def fork_tree(angle_deg=40.0):
    """Trunk 0 -> 1, a continuing, bent child 1 -> 2, a side child 1 -> 3, and a twig 2 -> 4."""
    a = np.radians(angle_deg)
    positions = np.array([[0, 0, 0], [0, 0, 1.0], [0.15, 0.05, 2.0], [np.sin(a), 0.1, 1 + np.cos(a)],
                          [0.2, 0.3, 2.6]])
    return assign_radii(Skeleton(positions, [-1, 0, 1, 1, 2]), tip_radius=0.04)


def mesh_arrays(obj):
    mesh = tree_object.evaluated_tube_mesh(obj)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    start = np.empty(len(mesh.polygons), np.int32)
    total = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", start)
    mesh.polygons.foreach_get("loop_total", total)
    corner_vert = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    return mesh, co.reshape(-1, 3).astype(np.float64), start, total, corner_vert


def point_attr(mesh, name, dtype=np.float32):
    out = np.empty(len(mesh.vertices), dtype)
    mesh.attributes[name].data.foreach_get("value", out)
    return out


def uv_corners(mesh):
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.attributes[geometry_nodes.UV_NAME].data.foreach_get("vector", uv)
    return uv.reshape(-1, 2)


def rings(co, sides, rings_, branch):
    """Branch ``branch`` (0-based curve) as (rings+1, sides, 3): its block of the mesh."""
    per = sides * (rings_ + 1)
    return co[branch * per:(branch + 1) * per].reshape(rings_ + 1, sides, 3)


@pytest.mark.parametrize("caps", [True, False])
def test_sides_and_rings_switch_in_place(caps):
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=8, rings=8)
    curves = obj.data
    nb = skel.branch_count
    for sides, rings_ in ((3, 3), (8, 8), (32, 32), (5, 2), (3, 1)):
        geometry_nodes.set_tube_inputs(obj, sides=sides, rings=rings_, caps=caps)
        stats = tree_object.evaluated_mesh_stats(obj)
        assert stats["vertices"] == nb * sides * (rings_ + 1)
        assert stats["faces"] == nb * (sides * rings_ + (2 if caps else 0))
        assert geometry_nodes.get_tube_input(obj, "sides") == sides
    assert obj.data is curves and len(curves.curves) == nb  # nothing regrown


def test_blocks_follow_the_branches():
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=6, rings=4)
    mesh, co, *_ = mesh_arrays(obj)
    branch = point_attr(mesh, "tg_branch", np.int32)
    np.testing.assert_array_equal(branch, np.repeat(np.arange(1, len(skel)), 6 * 5))
    depth = point_attr(mesh, "tg_depth", np.int32)
    np.testing.assert_array_equal(depth, skel.depth[branch])
    # each block starts on its parent's tip and ends on its own node
    for k in range(skel.branch_count):
        block = rings(co, 6, 4, k)
        np.testing.assert_allclose(block[0].mean(axis=0), skel.positions[skel.parents[k + 1]], atol=1e-5)
        np.testing.assert_allclose(block[-1].mean(axis=0), skel.positions[k + 1], atol=1e-5)


@pytest.mark.parametrize("pose", ["rest", "bent"])
def test_joint_rings_coincide_vertex_for_vertex(pose):
    """No gap, no notch, no twist: the continuing child's first ring *is* the parent's last
    ring, the side child's first ring is the same circle shrunk about the same centre."""
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=8, rings=6)
    if pose == "bent":
        bent = skel.positions.copy()
        bent[2:] += [0.4, -0.3, 0.0]
        bent[4] += [-0.5, 0.2, 0.1]
        tree_object.set_pose(obj, bent)
    mesh, co, *_ = mesh_arrays(obj)
    radius = point_attr(mesh, "tg_radius")
    trunk_end = rings(co, 8, 6, 0)[-1]
    centre = trunk_end.mean(axis=0)
    continuing = rings(co, 8, 6, 1)[0]
    np.testing.assert_allclose(continuing, trunk_end, atol=1e-5)
    side = rings(co, 8, 6, 2)[0]
    per = 8 * 7
    scale = radius[2 * per] / radius[per - 1]
    assert scale <= 1.0
    np.testing.assert_allclose(side - centre, (trunk_end - centre) * scale, atol=1e-5)
    # and along the limb 1 -> 2 -> 4 as well
    np.testing.assert_allclose(rings(co, 8, 6, 3)[0], rings(co, 8, 6, 1)[-1], atol=1e-5)


def test_no_kink_on_the_mesh_at_a_joint():
    """The ring spacing direction (the tube's axis) is the same on both sides of the joint."""
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=8, rings=16)
    _, co, *_ = mesh_arrays(obj)
    before = rings(co, 8, 16, 0)
    after = rings(co, 8, 16, 1)
    axis_in = before[-1].mean(0) - before[-2].mean(0)
    axis_out = after[1].mean(0) - after[0].mean(0)
    cos = axis_in @ axis_out / np.linalg.norm(axis_in) / np.linalg.norm(axis_out)
    assert cos > np.cos(np.radians(3.0))


def test_caps_close_the_root_and_the_tips_only_where_branches_end():
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=7, rings=3)
    mesh, co, start, total, corner_vert = mesh_arrays(obj)
    caps = [set(corner_vert[s:s + t]) for s, t in zip(start, total) if t == 7]
    per = 7 * 4
    root_bottom = set(range(0, 7))
    tip_ends = [set(range(k * per + 3 * 7, (k + 1) * per)) for k in (2, 3)]  # branches to nodes 3, 4
    assert root_bottom in caps
    for tip in tip_ends:
        assert tip in caps


@pytest.mark.parametrize("sides, rings_, caps", [(8, 5, True), (8, 5, False), (3, 1, True), (7, 3, False),
                                                 (32, 32, True)])
def test_uv_map_runs_around_and_along(sides, rings_, caps):
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, sides=sides, rings=rings_)
    geometry_nodes.set_tube_inputs(obj, caps=caps)
    mesh, co, start, total, corner_vert = mesh_arrays(obj)
    assert geometry_nodes.UV_NAME in mesh.uv_layers
    attr = mesh.attributes[geometry_nodes.UV_NAME]
    assert (attr.domain, attr.data_type) == ("CORNER", "FLOAT2")
    uv = uv_corners(mesh)
    quads = total == 4
    quad_uv = uv[start[quads][:, None] + np.arange(4)]
    # every tube quad spans exactly one side in u (the wrap-round quad too) and goes forward in v
    np.testing.assert_allclose(np.ptp(quad_uv[:, :, 0], axis=1), 1.0 / sides, atol=1e-6)
    assert quad_uv[:, :, 0].min() >= 0.0 and quad_uv[:, :, 0].max() <= 1.0 + 1e-6
    assert np.all(np.ptp(quad_uv[:, :, 1], axis=1) > 0.0)
    # u follows the vertex around the ring (0 at side 0), up to the seam's u = 1
    side_of_corner = corner_vert % sides
    u = uv[:, 0]
    np.testing.assert_allclose(np.where(np.isclose(u, 1.0), 0.0, u)[np.repeat(quads, total)],
                               (side_of_corner / sides)[np.repeat(quads, total)], atol=1e-6)


def test_bark_v_is_continuous_and_keeps_the_aspect():
    skel = fork_tree()
    sides, rings_ = 8, 4
    obj = tree_object.build_tree_object(skel, sides=sides, rings=rings_)
    mesh, co, start, total, corner_vert = mesh_arrays(obj)
    uv = uv_corners(mesh)
    v_of_vertex = np.zeros(len(co))
    v_of_vertex[corner_vert] = uv[:, 1]
    per = sides * (rings_ + 1)
    v = v_of_vertex.reshape(-1, rings_ + 1, sides)
    np.testing.assert_allclose(v[:, :, 0], v[:, :, -1])       # one v per ring
    np.testing.assert_allclose(v[1, 0], v[0, -1], rtol=1e-6)  # across the joint
    np.testing.assert_allclose(v[2, 0], v[0, -1], rtol=1e-6)
    np.testing.assert_allclose(v[3, 0], v[1, -1], rtol=1e-6)
    np.testing.assert_allclose(v[0, 0], 0.0)
    # the straight trunk: v at its end = length / (2 pi mean radius)
    radius = point_attr(mesh, "tg_radius")
    mean_r = 0.5 * (radius[0] + radius[per - 1])
    np.testing.assert_allclose(v[0, -1, 0], 1.0 / (2 * np.pi * mean_r), rtol=1e-4)
    # Thickness doubles the radius the mesh reports and halves v: the aspect stays
    geometry_nodes.set_tube_inputs(obj, thickness=2.0)
    mesh2, *_ = mesh_arrays(obj)
    np.testing.assert_allclose(point_attr(mesh2, "tg_radius"), 2 * radius, rtol=1e-6)
    np.testing.assert_allclose(uv_corners(mesh2)[:, 1], uv[:, 1] / 2, rtol=1e-5, atol=1e-7)


def test_mesh_keeps_only_useful_attributes_and_the_bark_material():
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel)
    mesh = tree_object.evaluated_tube_mesh(obj)
    names = {a.name: (a.domain, a.data_type) for a in mesh.attributes}
    assert names["tg_depth"] == ("POINT", "INT") and names["tg_radius"] == ("POINT", "FLOAT")
    for internal in ("tg_rest", "tg_node_radius", geometry_nodes.BARK_V):
        assert internal not in names
    assert [m.name for m in mesh.materials] == [materials.MATERIAL_NAME]
    assert all(p.use_smooth for p in mesh.polygons[:50])


def test_bark_material_is_procedural_and_reads_the_uv_map():
    material = materials.bark_material()
    kinds = {n.bl_idname for n in material.node_tree.nodes}
    assert "ShaderNodeTexImage" not in kinds
    assert {"ShaderNodeTexNoise", "ShaderNodeValToRGB", "ShaderNodeBump", "ShaderNodeBsdfPrincipled"} <= kinds
    uv_nodes = [n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeUVMap"]
    assert uv_nodes and uv_nodes[0].uv_map == geometry_nodes.UV_NAME
    output = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert output.inputs["Surface"].is_linked
    assert materials.bark_material() is material  # get-or-create


def test_group_is_shared_and_rebuilt_only_when_outdated():
    a = tree_object.build_tree_object(fork_tree(), name="A")
    b = tree_object.build_tree_object(fork_tree(), name="B")
    group = a.modifiers[geometry_nodes.MODIFIER_NAME].node_group
    assert b.modifiers[geometry_nodes.MODIFIER_NAME].node_group is group
    extra = group.nodes.new("NodeFrame").name  # a user's edit survives
    assert geometry_nodes.tube_group() is group and extra in group.nodes
    group[geometry_nodes.VERSION_KEY] = 0  # made by an older version: rebuilt in place
    assert geometry_nodes.tube_group() is group and extra not in group.nodes
    assert tree_object.evaluated_mesh_stats(a)["vertices"] == 4 * 8 * 9


def test_render_smoke(gpu_context, tmp_path):
    """The material compiles and the tree renders (Workbench: no GPU shader compile for EEVEE)."""
    obj = tree_object.build_tree_object(fork_tree())
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0, -6, 1.5)
    cam.rotation_euler = (np.radians(85), 0, 0)
    scene.camera = cam
    scene.render.filepath = str(tmp_path / "tree.png")
    bpy.ops.render.render(write_still=True)
    assert (tmp_path / "tree.png").stat().st_size > 0
    assert obj.name in scene.objects
