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
