"""Apply to mesh and export through Blender's own exporters; the .glb passes the Khronos validator."""
import json
import pathlib
import shutil
import struct
import subprocess

import numpy as np
import pytest

import bpy

from tree_growth.core.radii import assign_radii
from tree_growth.core.skeleton import Skeleton
from tree_growth.blender import export, geometry_nodes, tree_object

ROOT = pathlib.Path(__file__).resolve().parents[2]
VALIDATOR_SCRIPT = pathlib.Path(__file__).with_name("validate_gltf.mjs")
NODE_MODULES = ROOT / "build" / "node" / "node_modules"   # npm install --prefix build/node gltf-validator
HAVE_VALIDATOR = shutil.which("node") is not None and (NODE_MODULES / "gltf-validator").is_dir()


def small_tree():
    positions = np.array([[0, 0, 0], [0, 0, 1.0], [0.2, 0, 2], [-0.6, 0.2, 1.7], [0.5, 0.3, 2.5], [0, -0.4, 2.4]])
    return assign_radii(Skeleton(positions, [-1, 0, 1, 1, 2, 2]), tip_radius=0.03)


@pytest.fixture
def tree():
    return tree_object.build_tree_object(small_tree(), sides=6, rings=4)


def read_glb(path):
    """(JSON document, BIN chunk bytes) of a .glb."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_length, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON"
    bin_length, bin_type = struct.unpack_from("<I4s", data, 20 + json_length)
    assert bin_type == b"BIN\0"
    start = 28 + json_length
    return json.loads(data[20:20 + json_length]), data[start:start + bin_length]


def float_accessor(gltf, binary, index):
    accessor = gltf["accessors"][index]
    assert (accessor["componentType"], accessor["type"]) == (5126, "SCALAR")  # float32
    view = gltf["bufferViews"][accessor["bufferView"]]
    offset = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    return np.frombuffer(binary, np.float32, accessor["count"], offset)


def expected_gltf_vertices(mesh):
    """glTF has one UV and one normal per vertex: the exporter splits a vertex once per
    distinct (UV, normal) among its corners (the caps' rims are sharp edges)."""
    corner_vert = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.attributes[geometry_nodes.UV_NAME].data.foreach_get("vector", uv)
    normals = np.empty(len(mesh.loops) * 3, np.float32)
    mesh.corner_normals.foreach_get("vector", normals)
    rounded = np.round(normals.reshape(-1, 3) * 1e4).astype(np.int32)
    keys = np.column_stack([corner_vert, uv.reshape(-1, 2).view(np.int32), rounded])
    return len(np.unique(keys, axis=0))


def test_apply_to_mesh_keeps_the_tree_and_copies_uvs_and_attributes(tree):
    mesh_obj = export.apply_to_mesh(tree)
    evaluated = tree_object.evaluated_tube_mesh(tree)
    mesh = mesh_obj.data
    assert mesh_obj.type == "MESH" and tree.name in bpy.data.objects
    assert len(mesh.vertices) == len(evaluated.vertices) == 5 * 6 * 5
    assert geometry_nodes.UV_NAME in mesh.uv_layers
    assert {"tg_depth", "tg_radius", "tg_branch"} <= set(mesh.attributes.keys())
    assert mesh.materials[0].name == "TreeGrowth Bark"


def test_glb_holds_the_evaluated_mesh_with_uvs_and_attributes(tree, tmp_path):
    path = pathlib.Path(export.export_tree(tree, tmp_path / "tree.glb"))
    gltf, binary = read_glb(path)
    assert len(gltf["meshes"]) == 1
    (primitive,) = gltf["meshes"][0]["primitives"]
    attributes = primitive["attributes"]
    assert {"POSITION", "NORMAL", "TEXCOORD_0", "_TG_DEPTH", "_TG_RADIUS", "_TG_BRANCH"} <= set(attributes)
    evaluated = tree_object.evaluated_tube_mesh(tree)
    count = gltf["accessors"][attributes["POSITION"]]["count"]
    assert count == expected_gltf_vertices(evaluated)
    assert all(gltf["accessors"][attributes[name]]["count"] == count for name in attributes)
    triangles = sum(len(p.vertices) - 2 for p in evaluated.polygons)
    assert gltf["accessors"][primitive["indices"]]["count"] == 3 * triangles
    depth = float_accessor(gltf, binary, attributes["_TG_DEPTH"])
    np.testing.assert_array_equal(np.unique(depth), [1.0, 2.0, 3.0])
    radius = float_accessor(gltf, binary, attributes["_TG_RADIUS"])
    mesh_radius = np.empty(len(evaluated.vertices), np.float32)
    evaluated.attributes["tg_radius"].data.foreach_get("value", mesh_radius)
    np.testing.assert_allclose([radius.min(), radius.max()], [mesh_radius.min(), mesh_radius.max()])
    # nothing else of ours is left selected or in the file
    assert [o.name for o in bpy.context.scene.objects] == [tree.name]


def test_obj_fbx_usd_are_written(tree, tmp_path):
    verts = len(tree_object.evaluated_tube_mesh(tree).vertices)
    obj_path = pathlib.Path(export.export_tree(tree, tmp_path / "tree.obj"))
    lines = obj_path.read_text().splitlines()
    assert sum(line.startswith("v ") for line in lines) == verts
    assert any(line.startswith("vt ") for line in lines)
    fbx = pathlib.Path(export.export_tree(tree, tmp_path / "tree.fbx")).read_bytes()
    assert fbx.startswith(b"Kaydara FBX Binary")
    usd = pathlib.Path(export.export_tree(tree, tmp_path / "sub" / "tree.usd"))
    assert usd.stat().st_size > 1000 and usd.read_bytes()[:8] == b"PXR-USDC"
    usda = pathlib.Path(export.export_tree(tree, tmp_path / "tree.usda")).read_text()
    assert "primvars:UVMap" in usda or "primvars:st" in usda


def test_unknown_format_raises(tree, tmp_path):
    with pytest.raises(ValueError, match="cannot export"):
        export.export_tree(tree, tmp_path / "tree.stl")
    assert not (tmp_path / "tree.stl").exists()


@pytest.mark.skipif(not HAVE_VALIDATOR, reason="needs node and `npm install --prefix build/node gltf-validator`")
def test_glb_passes_the_khronos_validator(tree, tmp_path):
    geometry_nodes.set_tube_inputs(tree, sides=5, rings=3, caps=True)
    path = export.export_tree(tree, tmp_path / "tree.glb")
    run = subprocess.run(["node", str(VALIDATOR_SCRIPT), path, str(NODE_MODULES)], capture_output=True,
                         text=True, timeout=60, check=True)
    report = json.loads(run.stdout)
    issues = report["issues"]
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    assert issues["numErrors"] == 0, errors
    assert issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["totalVertexCount"] > 0
