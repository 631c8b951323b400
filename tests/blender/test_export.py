"""Apply to mesh and export through Blender's own exporters, the stock File > Export of the
tree object included; the .glb (bark and leaves) passes the Khronos validator."""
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
from tree_growth.blender import export, geometry_nodes, materials, tree_object

ROOT = pathlib.Path(__file__).resolve().parents[2]
VALIDATOR_SCRIPT = pathlib.Path(__file__).with_name("validate_gltf.mjs")
NODE_MODULES = ROOT / "build" / "node" / "node_modules"   # npm install --prefix build/node gltf-validator
HAVE_VALIDATOR = shutil.which("node") is not None and (NODE_MODULES / "gltf-validator").is_dir()


def small_tree():
    positions = np.array([[0, 0, 0], [0, 0, 1.0], [0.2, 0, 2], [-0.6, 0.2, 1.7], [0.5, 0.3, 2.5], [0, -0.4, 2.4]])
    return assign_radii(Skeleton(positions + [2.0, 1.0, 0.0], [-1, 0, 1, 1, 2, 2]), tip_radius=0.03)


@pytest.fixture
def tree():
    obj = tree_object.build_tree_object(small_tree(), look={"sides": 6, "leaf_density": 10.0, "leaf_reach": 100.0})
    for other in bpy.context.scene.objects:
        other.select_set(other == obj)
    bpy.context.view_layer.objects.active = obj
    return obj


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


def evaluated_triangles(tree):
    mesh = tree_object.evaluated_tube_mesh(tree)
    mesh.calc_loop_triangles()
    return len(mesh.loop_triangles)


def gltf_triangles(gltf):
    return sum(gltf["accessors"][p["indices"]]["count"] // 3 for m in gltf["meshes"] for p in m["primitives"])


def assert_coloured(gltf):
    """Every material has a base colour that is neither missing (white) nor grey."""
    assert {m["name"] for m in gltf["materials"]} == {materials.BARK_NAME, materials.LEAF_NAME}
    for material in gltf["materials"]:
        colour = material["pbrMetallicRoughness"]["baseColorFactor"][:3]
        assert max(colour) < 0.9 and max(colour) - min(colour) > 0.03, (material["name"], colour)


def test_stock_gltf_export_of_the_tree_object_writes_bark_and_leaves(tree, tmp_path):
    """File > Export > glTF starts from the scene's remembered settings: a tree turns on
    "Apply Modifiers" there, so the menu writes the evaluated tree, no Apply step."""
    remembered = dict(bpy.context.scene[export.GLTF_SETTINGS_KEY])
    assert remembered == {"export_apply": True}
    path = tmp_path / "stock.glb"
    bpy.ops.export_scene.gltf(filepath=str(path), use_selection=True, **remembered)
    gltf, _ = read_glb(path)
    assert gltf_triangles(gltf) == evaluated_triangles(tree)
    assert_coloured(gltf)
    node = next(n for n in gltf["nodes"] if n.get("name") == tree.name)
    # origin at the trunk base (glTF is Y up: Blender's (x, y, z) is (x, z, -y))
    assert np.allclose(node["translation"], [2.0, 0.0, -1.0], atol=1e-6)


def test_a_users_remembered_gltf_settings_are_kept():
    bpy.context.scene[export.GLTF_SETTINGS_KEY] = {"export_format": "GLTF_SEPARATE", "export_apply": False}
    tree_object.build_tree_object(small_tree())
    assert dict(bpy.context.scene[export.GLTF_SETTINGS_KEY]) == {"export_format": "GLTF_SEPARATE",
                                                                 "export_apply": True}


def test_stock_obj_fbx_usd_exports_of_the_tree_object_are_not_empty(tree, tmp_path):
    triangles = evaluated_triangles(tree)
    bpy.ops.wm.obj_export(filepath=str(tmp_path / "tree.obj"), export_selected_objects=True)
    lines = (tmp_path / "tree.obj").read_text().splitlines()
    faces = [line for line in lines if line.startswith("f ")]
    assert sum(len(f.split()) - 3 for f in faces) == triangles
    assert any(line.startswith("usemtl TreeGrowth_Leaf") or line.startswith("usemtl TreeGrowth Leaf")
               for line in lines)
    bpy.ops.export_scene.fbx(filepath=str(tmp_path / "tree.fbx"), use_selection=True)
    fbx = (tmp_path / "tree.fbx").read_bytes()
    assert fbx.startswith(b"Kaydara FBX Binary") and len(fbx) > 20_000
    assert b"TreeGrowth Bark" in fbx and b"TreeGrowth Leaf" in fbx
    bpy.ops.wm.usd_export(filepath=str(tmp_path / "tree.usda"), selected_objects_only=True)
    usda = (tmp_path / "tree.usda").read_text()
    assert "faceVertexIndices" in usda and "TreeGrowth_Leaf" in usda


def test_export_tree_writes_every_format(tree, tmp_path):
    for name in ("tree.obj", "tree.fbx", "sub/tree.usd", "tree.gltf"):
        path = pathlib.Path(export.export_tree(tree, tmp_path / name))
        assert path.stat().st_size > 1000
    assert [o.name for o in bpy.context.scene.objects] == [tree.name]


def test_unknown_format_raises(tree, tmp_path):
    with pytest.raises(ValueError, match="cannot export"):
        export.export_tree(tree, tmp_path / "tree.stl")
    assert not (tmp_path / "tree.stl").exists()


def test_apply_to_mesh_keeps_the_tree_and_copies_uvs_attributes_and_leaves(tree):
    mesh_obj = export.apply_to_mesh(tree)
    evaluated = tree_object.evaluated_tube_mesh(tree)
    mesh = mesh_obj.data
    assert mesh_obj.type == "MESH" and tree.name in bpy.data.objects
    assert len(mesh.vertices) == len(evaluated.vertices) > 0
    assert geometry_nodes.UV_NAME in mesh.uv_layers
    assert {"tg_depth", "tg_radius", "tg_node"} <= set(mesh.attributes.keys())
    assert [m.name for m in mesh.materials] == [materials.BARK_NAME, materials.LEAF_NAME]
    assert not mesh_obj.modifiers and np.allclose(mesh_obj.location, tree.location)


def test_glb_holds_bark_and_leaves_with_uvs_and_attributes(tree, tmp_path):
    path = pathlib.Path(export.export_tree(tree, tmp_path / "tree.glb"))
    gltf, binary = read_glb(path)
    assert len(gltf["meshes"]) == 1
    primitives = gltf["meshes"][0]["primitives"]
    assert len(primitives) == 2  # bark and leaves
    for primitive in primitives:
        assert {"POSITION", "NORMAL", "TEXCOORD_0", "_TG_DEPTH", "_TG_RADIUS", "_TG_NODE"} <= set(primitive["attributes"])
    assert gltf_triangles(gltf) == evaluated_triangles(tree)
    assert_coloured(gltf)
    bark = next(p for p in primitives if gltf["materials"][p["material"]]["name"] == materials.BARK_NAME)
    node = float_accessor(gltf, binary, bark["attributes"]["_TG_NODE"])
    assert set(np.unique(node)) <= set(range(len(small_tree()))) and node.max() > 0


@pytest.mark.skipif(not HAVE_VALIDATOR, reason="needs node and `npm install --prefix build/node gltf-validator`")
@pytest.mark.parametrize("detail", ["high", "low"])
def test_glb_passes_the_khronos_validator(tree, tmp_path, detail):
    geometry_nodes.set_look(tree, detail=detail)
    path = export.export_tree(tree, tmp_path / "tree.glb")
    run = subprocess.run(["node", str(VALIDATOR_SCRIPT), path, str(NODE_MODULES)], capture_output=True,
                         text=True, timeout=60, check=True)
    report = json.loads(run.stdout)
    issues = report["issues"]
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    assert issues["numErrors"] == 0, errors
    assert report["info"]["totalVertexCount"] > 0
    assert report["info"]["materialCount"] == 2
