"""Registering the add-on is cheap: nothing compiles until the first tree is grown."""
import json
import os
import subprocess
import sys

from support import ROOT

CHILD = """
import json, os, sys
import bpy
import tree_growth
tree_growth.register()
registered = hasattr(bpy.types, "TREE_OT_grow") and hasattr(bpy.types.Scene, "tree_growth") and hasattr(bpy.types.Object, "tree_growth")
cache = os.environ["TREE_GROWTH_CACHE_DIR"]
# numba makes its cache folders when a kernel is declared; compiled code lands as .nbi/.nbc files
compiled_after_register = sorted(f for _, _, files in os.walk(cache) for f in files if f.endswith((".nbi", ".nbc")))
tree_growth.unregister()
gone = not hasattr(bpy.types, "TREE_OT_grow") and not hasattr(bpy.types.Scene, "tree_growth") and not hasattr(bpy.types.Object, "tree_growth")
print("REPORT " + json.dumps({"registered": registered, "compiled": compiled_after_register, "gone": gone}))
"""


def test_register_compiles_nothing_and_unregister_removes_everything(tmp_path):
    env = dict(os.environ, TREE_GROWTH_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300)
    line = [l for l in out.stdout.splitlines() if l.startswith("REPORT ")]
    assert out.returncode == 0 and line, out.stderr[-2000:]
    report = json.loads(line[-1][len("REPORT "):])
    assert report["registered"] and report["gone"]
    assert report["compiled"] == []  # no numba cache files: no kernel compiled during register()
