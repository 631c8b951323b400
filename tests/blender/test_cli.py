"""The command line, as a user runs it: `python -m tree_growth grow ...`."""
import json
import subprocess
import sys

import numpy as np
import pytest

from support import ROOT
from tree_growth.core import Skeleton


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tree_growth", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def test_grow_writes_blend_glb_skeleton_and_stats(tmp_path):
    out = run_cli("grow", "--primitive", "sphere", "--seed", "4", "--resolution", "64",
                  "--attraction-points", "500", "--out", str(tmp_path / "t.blend"),
                  "--glb", str(tmp_path / "t.glb"), "--skeleton", str(tmp_path / "t.npz"),
                  "--json", str(tmp_path / "t.json"))
    assert out.returncode == 0, out.stderr
    stats = json.loads((tmp_path / "t.json").read_text())
    assert stats["generator"] == "space_colonization" and stats["seed"] == 4
    assert stats["params"]["attraction_points"] == 500 and stats["voxel_resolution"] == 64
    assert {"voxelize", "grow", "radii", "build object", "write glb"} <= set(stats["seconds"])
    skel = Skeleton.load(tmp_path / "t.npz")
    assert len(skel) == stats["nodes"]
    assert (tmp_path / "t.glb").read_bytes()[:4] == b"glTF"
    assert (tmp_path / "t.blend").stat().st_size > 10_000
    assert "seconds" not in out.stderr and "grow" in out.stdout


def test_same_seed_gives_the_same_skeleton(tmp_path):
    for name in ("a", "b"):
        out = run_cli("grow", "--primitive", "cube", "--resolution", "64", "--attraction-points", "400",
                      "--skeleton", str(tmp_path / f"{name}.npz"), "--quiet")
        assert out.returncode == 0, out.stderr
    a, b = (Skeleton.load(tmp_path / f"{n}.npz") for n in "ab")
    assert a.equals(b, atol=1e-6)


@pytest.mark.parametrize("args, words", [
    (["grow"], "one of the arguments --mesh --primitive is required"),
    (["grow", "--primitive", "teapot"], "invalid choice"),
    (["grow", "--primitive", "cube", "--no-such-flag", "1"], "unrecognized arguments"),
    (["grow", "--mesh", "/nonexistent/file.obj"], "no such file"),
    (["grow", "--mesh", "notes.txt"], "cannot read .txt"),
    (["grow", "--primitive", "cube", "--attraction-points", "-5"], "attraction_points"),
    (["grow", "--primitive", "cube", "--glb", "x.fbx"], "wants a .glb"),
    (["grow", "--primitive", "cube", "--glb", "out/.glb"], "wants a .glb file, not out/.glb"),  # (a nameless file)
    (["grow", "--primitive", "cube", "--sides", "2"], "--sides: sides = 2 is below its minimum 3"),
    (["grow", "--primitive", "cube", "--rings", "100000"], "--rings: rings = 100000 is above its maximum"),
    (["grow", "--primitive", "cube", "--tip-radius", "1e300"], "--tip-radius"),
    (["grow", "--primitive", "cube", "--generator", "fractal", "--constrained", "maybe"],
     "--constrained: give yes or no, not 'maybe'"),
    (["grow", "--primitive", "cube", "--seed", "1.5"], "--seed: '1.5' is not a whole number"),
    (["grow", "--primitive", "cube", "--preset", "no_such_preset"], "no preset 'no_such_preset'"),
])
def test_bad_flags_and_files_give_one_line_and_exit_2(args, words):
    out = run_cli(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in out.stderr


def test_script_entry_takes_the_arguments_after_a_double_dash(tmp_path):
    """`blender -b -P tree_growth/cli.py -- grow ...` runs the file as a script with Blender's own
    arguments before `--`; the bpy module runs it the same way here."""
    out = subprocess.run([sys.executable, str(ROOT / "tree_growth" / "cli.py"), "--background", "--",
                          "grow", "--primitive", "cube", "--resolution", "64", "--attraction-points", "300",
                          "--json", str(tmp_path / "s.json"), "--quiet"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "s.json").read_text())["params"]["attraction_points"] == 300


def test_help_metavars_and_ranges_come_from_the_schema():
    from tree_growth.cli import build_parser, flag_for, metavar_for
    from tree_growth.core.settings import schema
    for generator in ("space_colonization", "fractal", "particle_flow"):
        parser = build_parser(generator)
        grow = parser._subparsers._group_actions[0].choices["grow"]
        actions = {a.dest: a for a in grow._actions}
        for s in schema([generator]):
            flag = flag_for(s)
            if flag is None:
                continue
            action = actions[s.path]
            assert flag in action.option_strings and action.metavar == metavar_for(s)
            assert not str(action.metavar).upper().startswith("PARAM")
    out = run_cli("grow", "--generator", "fractal", "--help")
    assert "--sides N" in out.stdout and "--tip-radius METRES" in out.stdout
    assert "--constrained {yes,no}" in out.stdout and "3 to 32" in out.stdout  # --sides: core/look.py


def test_mesh_free_crown_and_a_preset_from_the_command_line(tmp_path):
    out = run_cli("grow", "--primitive", "cone", "--crown-size", "2", "2", "3", "--preset", "thesis_fractal",
                  "--resolution", "64", "--seed", "3", "--json", str(tmp_path / "c.json"), "--quiet")
    assert out.returncode == 0, out.stderr
    stats = json.loads((tmp_path / "c.json").read_text())
    request = stats["request"]
    assert request["generator"] == "fractal" and request["params"]["children_lambda"] == 3.5
    assert request["crown"]["shape"] == "cone" and request["crown"]["size"] == [2.0, 2.0, 3.0]
    assert request["voxels"]["resolution"] == 64  # a flag overrides the preset


def test_a_failure_after_the_grow_leaves_no_output_behind_and_keeps_old_files(tmp_path):
    old = tmp_path / "t.json"
    old.write_text("old")
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where a folder should be")
    out = run_cli("grow", "--primitive", "cube", "--resolution", "64", "--attraction-points", "200",
                  "--json", str(old), "--skeleton", str(blocked / "t.npz"), "--quiet")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert old.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocked", "t.json"]


def test_ctrl_c_exits_promptly_with_no_traceback_and_no_output(tmp_path):
    import signal
    import tempfile
    import time
    # warm the cache first (same kernels, tiny sizes): this one is about a Ctrl-C inside a running
    # kernel; a Ctrl-C during the compile is the next test's
    with tempfile.TemporaryDirectory() as warm:
        warmed = subprocess.run([sys.executable, "-m", "tree_growth", "grow", "--primitive", "ellipsoid",
                                 "--resolution", "64", "--attraction-points", "1000", "--json", f"{warm}/w.json"],
                                cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert warmed.returncode == 0, warmed.stderr
    proc = subprocess.Popen([sys.executable, "-m", "tree_growth", "grow", "--primitive", "ellipsoid",
                             "--resolution", "256", "--attraction-points", "1000000", "--max-nodes", "5000000",
                             "--json", str(tmp_path / "t.json")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:  # Blender is up and the grow has begun
        if line.startswith("crown:"):
            break
    time.sleep(0.2)  # inside the grow: warm, 1M points at 256 voxels take about 2 s here
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == "tree_growth: cancelled; nothing was written", stderr
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_during_a_cold_numba_compile_cancels(tmp_path):
    # an empty numba cache: the grow starts by compiling (seconds); a SIGINT in there used to
    # be swallowed by llvmlite's ctypes callback and the grow ran on to the end
    import os
    import signal
    import time
    cache, out = tmp_path / "cache", tmp_path / "out"
    env = dict(os.environ, TREE_GROWTH_CACHE_DIR=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    proc = subprocess.Popen([sys.executable, "-m", "tree_growth", "grow", "--primitive", "ellipsoid",
                             "--resolution", "64", "--attraction-points", "1000", "--json", str(out / "t.json")],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:  # Blender is up; the grow's first kernel is compiling
        if line.startswith("crown:"):
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "tree:" not in stdout  # stopped before the tree was built
    assert stderr.strip().splitlines()[-1] == "tree_growth: cancelled; nothing was written", stderr
    assert not out.exists() or list(out.iterdir()) == []


INSIDE_A_CALLBACK = r"""
import ctypes, os, signal, sys, time
from tree_growth.cli import Interrupts
from tree_growth.core.errors import GrowCancelled
# what llvmlite does while numba compiles: C code calling back into Python
interrupts = Interrupts()
if sys.argv[1] == "python's":  # its own handler, even when started with SIGINT ignored (a background job)
    signal.signal(signal.SIGINT, signal.default_int_handler)
@ctypes.CFUNCTYPE(None)
def callback():
    os.kill(os.getpid(), signal.SIGINT)
    # Python code runs inside the callback until the handler has run: the signal may reach
    # another thread (bpy starts some), so a plain sleep could end before the main thread sees it
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and not interrupts.count:
        pass
if sys.argv[1] == "ours":
    interrupts.install()
try:
    callback()
    time.sleep(0.05)
    if sys.argv[1] == "ours":
        interrupts.check()
    print("ran on")
except KeyboardInterrupt:
    print("interrupted")
except GrowCancelled:
    print("cancelled")
"""


@pytest.mark.parametrize("handler, outcome", [("python's", "ran on"), ("ours", "cancelled")])
def test_a_ctrl_c_inside_a_ctypes_callback_is_lost_to_pythons_handler_but_not_to_ours(handler, outcome):
    out = subprocess.run([sys.executable, "-c", INSIDE_A_CALLBACK, handler], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.stdout.strip() == outcome, out.stderr
    if handler == "python's":  # the flaw itself, as CPython reports it
        assert "Exception ignored" in out.stderr and "KeyboardInterrupt" in out.stderr


SECOND_CTRL_C = r"""
import os, signal, sys, time, types
from tree_growth.cli import Interrupts, Outputs
interrupts = Interrupts()
interrupts.install()
interrupts.outputs = Outputs(types.SimpleNamespace(out=None, glb=None, png=None, skeleton=None, json=sys.argv[1]))
open(interrupts.outputs.path("json"), "w").write("half")
os.kill(os.getpid(), signal.SIGINT)  # the first: only asks
time.sleep(0.1)
print("still running", interrupts.count, flush=True)
os.kill(os.getpid(), signal.SIGINT)  # the second: quits at once
time.sleep(5)
print("not reached", flush=True)
"""


def test_a_second_ctrl_c_quits_at_once_and_leaves_no_partial_output(tmp_path):
    out = subprocess.run([sys.executable, "-c", SECOND_CTRL_C, str(tmp_path / "t.json")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 130, out.stderr
    assert out.stdout.split() == ["still", "running", "1"]
    assert out.stderr.strip() == "tree_growth: cancelled; nothing was written"
    assert list(tmp_path.iterdir()) == []


def test_unwritable_outputs_hostile_gltf_and_too_thin_crowns_exit_2_without_a_traceback(tmp_path):
    # session 7: Blender's "Cannot open file ... for writing" was an internal error with a traceback;
    # a glTF claiming 10^10 vertices printed the importer's traceback ("Unable to allocate 37.3 GiB");
    # a 1 cm x 1 km mesh-free crown grew 26 nodes in 7.8 m voxels
    import base64
    hostile = tmp_path / "crown.gltf"
    hostile.write_text(json.dumps({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(36)).decode(),
                     "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 10**10, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}]}))
    for args, words in (
            (["--primitive", "cube", "--resolution", "64", "--out", "/proc/tree.blend"], "cannot write /proc/tree.blend"),
            (["--mesh", str(hostile)], "accessor 0 claims 10,000,000,000 items"),
            (["--primitive", "ellipsoid", "--crown-size", "1000", "0.01", "0.01"], "thinner than one voxel")):
        out = run_cli("grow", *args, "--quiet")
        assert out.returncode == 2, (args, out.stderr)
        assert words in out.stderr.strip().splitlines()[-1] and "Traceback" not in out.stderr, out.stderr
