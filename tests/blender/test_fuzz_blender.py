"""Fuzzing the Blender side (issue 17): hostile mesh files, the budget against real meshes,
operators given broken trees. Crash-prone cases run in a child process so an abort inside
Blender's importers fails a test instead of killing pytest.
"""
from __future__ import annotations

import json
import os
import pathlib
import struct
import subprocess
import sys

import bpy
import numpy as np
import pytest

from support import ROOT, random_tree
from tree_growth.core import Skeleton, assign_radii
from tree_growth.core import budget
from tree_growth.core.errors import TreeGrowthError
from tree_growth.core.meshfile import check_mesh_file

SCALE = max(int(os.environ.get("TG_FUZZ_SCALE", "1")), 1)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tree_growth", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def _ply_header(count, fmt="ascii"):
    return (f"ply\nformat {fmt} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n").encode()


@pytest.mark.parametrize("name, data", [
    ("huge.ply", _ply_header(4_000_000_000) + b"0 0 0\n3 0 0 0\n"),  # Blender's importer aborts on this
    ("lying.ply", _ply_header(2_000_000_000, "binary_little_endian")),
    ("empty.obj", b""),
    ("garbage.stl", bytes(range(256)) * 12),
    ("lying.stl", bytes(80) + struct.pack("<I", 4_000_000_000) + bytes(100)),
    ("text.glb", b"hello"),
])
def test_cli_refuses_hostile_mesh_files_in_one_line(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    out = run_cli("grow", "--mesh", str(path), "--skeleton", str(tmp_path / "t.npz"), "--quiet")
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], out.stderr
    assert not (tmp_path / "t.npz").exists()


def _export_suzanne(folder: pathlib.Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    files = {"bin.ply": lambda p: bpy.ops.wm.ply_export(filepath=p),
             "ascii.ply": lambda p: bpy.ops.wm.ply_export(filepath=p, ascii_format=True),
             "bin.stl": lambda p: bpy.ops.wm.stl_export(filepath=p),
             "ascii.stl": lambda p: bpy.ops.wm.stl_export(filepath=p, ascii_format=True),
             "m.obj": lambda p: bpy.ops.wm.obj_export(filepath=p, export_materials=False)}
    for name, export in files.items():
        export(str(folder / name))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return {name: (folder / name).read_bytes() for name in files}


def test_blender_exports_pass_the_mesh_file_check(tmp_path):
    for name in _export_suzanne(tmp_path):
        check_mesh_file(tmp_path / name)  # no false alarm on real files


_CHILD = """
import sys, json
sys.path.insert(0, {root!r})
import bpy
from tree_growth.blender import scene_io
from tree_growth.core.errors import TreeGrowthError
for path in json.loads(sys.argv[1]):
    print("CASE", path, flush=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        scene_io.import_mesh(path)
        print("ok", flush=True)
    except TreeGrowthError:
        print("refused", flush=True)
    except RuntimeError:  # a Blender importer's own report: the CLI shows it as one line too
        print("reported", flush=True)
print("DONE", flush=True)
"""


def test_mutated_mesh_files_never_abort_blenders_importers(tmp_path):
    """Whatever passes the check is imported in a child: it must come back, never abort."""
    rng = np.random.default_rng(5)
    originals = _export_suzanne(tmp_path)
    paths = []
    for k in range(12 * SCALE):
        name = list(originals)[int(rng.integers(len(originals)))]
        data = bytearray(originals[name])
        what = int(rng.integers(3))
        if what == 0:
            data = data[: int(rng.integers(1, len(data)))]
        elif what == 1:
            head = min(len(data), 400)  # headers are where the counts live
            for _ in range(int(rng.integers(1, 6))):
                data[int(rng.integers(head))] = int(rng.integers(256))
        else:
            for _ in range(int(rng.integers(1, 20))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        path = tmp_path / f"fuzz{k}_{name}"
        path.write_bytes(bytes(data))
        paths.append(str(path))
    run = subprocess.run([sys.executable, "-c", _CHILD.format(root=str(ROOT)), json.dumps(paths)],
                         capture_output=True, text=True, errors="replace", timeout=600)
    lines = run.stdout.strip().splitlines()
    last = next((line for line in reversed(lines) if line.startswith("CASE ")), "none")
    assert run.returncode == 0 and lines[-1] == "DONE", f"died (exit {run.returncode}) on {last}: {run.stderr[-1500:]}"


# -- the budget against real meshes ----------------------------------------------------------------
_MEASURE = """
import sys, json
sys.path.insert(0, {root!r})
sys.path.insert(0, {root!r} + "/tests")
from support import random_tree
import numpy as np
import bpy
from tree_growth.core import Skeleton, assign_radii
from tree_growth.blender import tree_object
from tree_growth.core.budget import estimate_mesh
from tree_growth.core.look import make_look

def status(key):
    for line in open('/proc/self/status'):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

branches, sides, rings = (int(x) for x in sys.argv[1:4])
tree = random_tree(branches + 1, np.random.default_rng(0), spread=0.1, rise=0.1)
pos, parents = tree.positions, tree.parents
tree = assign_radii(tree, tip_radius=0.01)
look = make_look(sides=sides, rings=rings, leaves=True)
warm = tree_object.build_tree_object(assign_radii(Skeleton(pos[:3], parents[:3]), tip_radius=0.01), look=look)
with tree_object.tube_mesh(warm):
    pass
bpy.data.objects.remove(warm)
open('/proc/self/clear_refs', 'w').write('5')  # restart the peak-memory mark
base = status('VmRSS')
obj = tree_object.build_tree_object(tree, look=look)
with tree_object.tube_mesh(obj) as mesh:
    mesh.calc_loop_triangles()
    counts = dict(vertices=len(mesh.vertices), triangles=len(mesh.loop_triangles))
peak = status('VmHWM') - base
e = estimate_mesh(tree, look, viewport=False)
print(json.dumps(dict(counts, peak=peak, est_vertices=e.vertices, est_triangles=e.triangles, est_bytes=e.bytes)))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/clear_refs"), reason="needs Linux /proc to measure peak memory")
@pytest.mark.parametrize("branches, sides, rings", [(3000, 8, 8), (1500, 24, 16), (6000, 4, 1)])
def test_mesh_estimate_is_an_upper_bound_of_a_real_tube_mesh(branches, sides, rings):
    run = subprocess.run([sys.executable, "-c", _MEASURE.format(root=str(ROOT)), str(branches), str(sides),
                          str(rings)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert 0 < got["vertices"] <= got["est_vertices"], got
    assert 0 < got["triangles"] <= got["est_triangles"], got
    assert got["peak"] <= got["est_bytes"], got
    assert got["est_bytes"] < 4 * max(got["peak"], budget.FIXED_BYTES), got  # and not absurdly loose


def _random_tree(branches, seed=0):
    return assign_radii(random_tree(branches + 1, np.random.default_rng(seed), spread=0.1, rise=0.1), tip_radius=0.01)


def test_mesh_budget_refuses_the_issues_200k_branch_tree_at_64_by_64():
    from tree_growth.core.look import Look
    tree = _random_tree(200_000)
    counts = budget.tree_counts(tree)
    e = budget.estimate_mesh(counts, sides=64, rings=64)
    assert e.vertices >= 64 * (200_000 * 64 + counts.chains)  # every limb's rings, before the leaves
    with pytest.raises(TreeGrowthError, match="vertices") as info:
        budget.check_mesh(tree, sides=64, rings=64)
    assert f"{e.vertices:,} vertices" in str(info.value)
    budget.check_mesh(tree, Look(), limit_bytes=16 * 2**30)  # the default look fits a 16 GiB budget


# -- operators on broken trees ------------------------------------------------------------------


def _tree():
    from tree_growth.blender import tree_object
    rng = np.random.default_rng(2)
    n = 30
    parents = np.empty(n, np.int64)
    parents[0] = -1
    parents[1:] = (rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    pos = np.zeros((n, 3))
    for i in range(1, n):
        pos[i] = pos[parents[i]] + [0, 0, 0.2] + rng.normal(size=3) * 0.05
    obj = tree_object.build_tree_object(assign_radii(Skeleton(pos, parents), 0.01), name="Tree")
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def _scene_state():
    return sorted((o.name, o.type, tuple(round(x, 6) for x in o.location), len(o.modifiers)) for o in bpy.data.objects)


def _info_key():
    from tree_growth.blender import tree_object
    return getattr(tree_object, "INFO_KEY", "tg_info")


@pytest.mark.parametrize("stored", ["not json", "[1, 2]", '{"seed": "x"}', '{"generator": "nope"}', "null",
                                    '{"request": {"params": {"max_nodes": 1e300}}}'])
def test_regrow_with_broken_stored_settings_reports_and_leaves_the_scene(registered, stored):
    obj = _tree()
    obj[_info_key()] = stored
    before = _scene_state()
    try:
        bpy.ops.tree.regrow()
    except RuntimeError as exc:  # the operator's one-line report
        assert "Traceback" not in str(exc)
        assert _scene_state() == before
    # a regrow that made sense of it must have left a valid tree behind
    from tree_growth.blender import tree_object
    tree = next(o for o in bpy.data.objects if tree_object.is_tree(o))
    assert len(tree_object.read_skeleton(tree)) >= 2


@pytest.mark.parametrize("operator", ["thicken", "apply_mesh"])
def test_tree_operators_after_the_tube_modifier_is_deleted(registered, operator):
    obj = _tree()
    for mod in list(obj.modifiers):
        obj.modifiers.remove(mod)
    before = _scene_state()
    try:
        getattr(bpy.ops.tree, operator)()
    except RuntimeError as exc:
        assert "Traceback" not in str(exc) and "Error" in str(exc)
        assert _scene_state() == before


# -- session 8 (scout8): hostile selections for Grow Tree -----------------------------------------
def _make_active(obj):
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def _mesh_object(vertices, edges=(), faces=()):
    mesh = bpy.data.meshes.new("crown")
    mesh.from_pydata(vertices, list(edges), list(faces))
    return _make_active(bpy.data.objects.new("crown", mesh))


def _cube_with(change):
    bpy.ops.mesh.primitive_cube_add(location=(0, 0, 3))
    obj = bpy.context.active_object
    change(obj)
    return obj


def _nan_corner(obj):
    co = np.zeros(len(obj.data.vertices) * 3)
    obj.data.vertices.foreach_get("co", co)
    co[0] = np.nan
    obj.data.vertices.foreach_set("co", co)
    obj.data.update()


def _nan_shape_key(obj):
    obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name="bent")
    key.value = 1.0
    key.data[0].co = (float("nan"), 0.0, 0.0)


def _modifier(kind, **values):
    def add(obj):
        modifier = obj.modifiers.new("m", kind)
        for name, value in values.items():
            setattr(modifier, name, value)
    return add


def _under_a_vanishing_parent(obj):
    bpy.ops.object.empty_add(location=(0, 0, 0))
    parent = bpy.context.active_object
    parent.scale = (1e-9, 1e-9, 1e-9)
    obj.parent = parent
    bpy.context.view_layer.objects.active = obj


HOSTILE_SELECTIONS = {
    # what the artist may have selected, and the words the one-line report must hold
    "text": (lambda: bpy.ops.object.text_add(location=(0, 0, 3)), "is a font, not a mesh"),
    "curve": (lambda: bpy.ops.curve.primitive_bezier_circle_add(location=(0, 0, 3)), "is a curve, not a mesh"),
    "metaball": (lambda: bpy.ops.object.metaball_add(location=(0, 0, 3)), "not a mesh"),
    "NaN corner": (lambda: _cube_with(_nan_corner), "NaN or infinite vertex"),
    "NaN shape key": (lambda: _cube_with(_nan_shape_key), "NaN or infinite vertex"),
    "NaN scale": (lambda: _cube_with(lambda o: setattr(o, "scale", (float("nan"), 1, 1))), "NaN or infinite vertex"),
    "masked to nothing": (lambda: _cube_with(_modifier("MASK", vertex_group="")), "has no faces"),
    "welded to a point": (lambda: _cube_with(_modifier("WELD", merge_threshold=100.0)), "has no faces"),
    "loose edges": (lambda: _mesh_object([(0, 0, 3), (1, 0, 3), (0, 1, 4)], edges=[(0, 1), (1, 2)]), "has no faces"),
    "points only": (lambda: _mesh_object([(0, 0, 3), (1, 0, 3)]), "has no faces"),
    "degenerate faces": (lambda: _mesh_object([(0, 0, 3)] * 3 + [(1, 1, 3)], faces=[(0, 1, 2), (0, 1, 3)]), "flat"),
    "vanishing parent": (lambda: _cube_with(_under_a_vanishing_parent), "m across"),
    "10,000 km": (lambda: _cube_with(lambda o: setattr(o, "scale", (5e6, 5e6, 5e6))), "m across"),
    "1e30 m away": (lambda: _cube_with(lambda o: setattr(o, "location", (1e30, 0, 0))), "from the origin"),
}


def _full_state():
    """Everything a refused grow could leave behind: objects (with transforms, visibility, modifiers),
    and every kind of data block the pipeline makes."""
    objects = sorted((o.name, o.type, repr(tuple(o.location)), repr(tuple(o.scale)), o.hide_get(), len(o.modifiers))
                     for o in bpy.data.objects)  # repr: a NaN scale compares equal to itself
    return objects, len(bpy.data.meshes), len(bpy.data.materials), len(bpy.data.node_groups), len(bpy.data.images)


@pytest.mark.parametrize("name", list(HOSTILE_SELECTIONS))
def test_grow_into_a_hostile_selection_is_one_line_and_changes_nothing(registered, name):
    make, words = HOSTILE_SELECTIONS[name]
    settings = bpy.context.scene.tree_growth
    settings.voxels.resolution = 64
    make()
    bpy.context.view_layer.update()
    before = _full_state()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.tree.grow()
    report = str(info.value).strip()
    assert words in report and "Traceback" not in report and "nternal error" not in report, report
    assert len(report.splitlines()) == 1, report
    assert _full_state() == before


# -- a grow waiting for "Grow Anyway" (session 9: the memory question is asked after the job voxelized) --
def _waiting_grow(replace=None):
    """A grow held for the memory question, as the Grow operator leaves it: its voxelized crown kept,
    the crown object (and the tree to replace) named."""
    import types
    from tree_growth.blender.grow import read_crown
    from tree_growth.core.pipeline import Timings, crown_volume
    from tree_growth.ui import growing
    from tree_growth.ui.settings_io import read_request
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3.0))
    crown = bpy.context.active_object
    settings = bpy.context.scene.tree_growth
    settings.voxels.resolution = 32
    request = read_request(settings)
    estimate = types.SimpleNamespace(describe=lambda: "the tree needs about 931.3 GiB")
    job = types.SimpleNamespace(request=request, volume=crown_volume(request, read_crown(request, crown)),
                                timings=Timings(), question=(estimate, 2**30))
    growing.hold_pending(growing.PendingGrow(job, crown, replace))
    return crown


@pytest.mark.parametrize("change", ["crown deleted", "tree to replace deleted", "answered twice"])
def test_grow_anyway_after_the_scene_changed_reports_and_changes_nothing(registered, change):
    replace = _tree() if change == "tree to replace deleted" else None
    crown = _waiting_grow(replace)
    if change == "crown deleted":
        bpy.data.objects.remove(crown)
    elif change == "tree to replace deleted":
        bpy.data.objects.remove(replace)
    else:
        bpy.ops.tree.grow_anyway(grow=False)  # Cancel: the waiting grow is dropped
    before = _scene_state()
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.tree.grow_anyway()
    message = str(raised.value)
    assert "Traceback" not in message and len(message.strip().splitlines()) == 1, message
    assert ("grow again" in message) or ("grow the tree again" in message), message
    assert _scene_state() == before
    with pytest.raises(RuntimeError, match="no grow is waiting"):
        bpy.ops.tree.grow_anyway()  # the question is gone either way


def test_a_question_left_unanswered_frees_its_voxels_and_cannot_be_answered_late(registered):
    # the popup closes when the pointer leaves it and Blender does not say so: the waiting grow kept
    # its voxels (hundreds of MB at detail 512) until the next grow; a timer now drops it when stale
    from tree_growth.ui import growing
    _waiting_grow()
    assert bpy.app.timers.is_registered(growing.drop_stale_question)
    assert growing.drop_stale_question() > 1.0 and growing._pending is not None  # fresh: it waits on
    growing._pending.asked_at -= growing.QUESTION_SECONDS + 1.0
    assert growing.drop_stale_question() is None and growing._pending is None  # dropped, timer done
    before = _scene_state()
    with pytest.raises(RuntimeError, match="no grow is waiting"):
        bpy.ops.tree.grow_anyway()
    assert _scene_state() == before
    # answered late, before the timer came round: refused the same way, the scene as it was
    _waiting_grow()
    growing._pending.asked_at -= growing.QUESTION_SECONDS + 1.0
    before = _scene_state()
    with pytest.raises(RuntimeError, match="unanswered for a minute"):
        bpy.ops.tree.grow_anyway()
    assert _scene_state() == before and growing._pending is None
    growing.forget_pending()  # (unregister's): no timer left to call into unloaded code
    assert not bpy.app.timers.is_registered(growing.drop_stale_question)


def test_an_empty_preset_name_on_the_command_line_is_refused_not_ignored():
    # `--preset ""` (an unset shell variable: --preset "$PRESET") grew with the defaults, exit 0
    out = run_cli("grow", "--primitive", "ellipsoid", "--preset", "", "--quiet")
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert "no preset ''" in out.stderr.strip().splitlines()[-1]
