"""The built Linux zip installs into Blender as an extension, works, and uninstalls cleanly."""
import json
import os
import pathlib
import subprocess
import sys

import pytest

from support import ROOT

HERE = pathlib.Path(__file__).parent


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"), "--output-dir", str(out)],
                   check=True, cwd=ROOT, timeout=1200)
    zips = sorted(out.glob("tree_growth-*-linux_x64.zip"))
    assert len(zips) == 1, sorted(p.name for p in out.iterdir())
    return zips[0]


def test_built_zips_hold_the_package_the_manifest_and_only_their_wheels(linux_zip):
    import zipfile
    names = zipfile.ZipFile(linux_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "core/skeleton.py" in names
    wheels = [n for n in names if n.endswith(".whl")]
    assert len(wheels) == 2 and all("manylinux" in w for w in wheels)
    assert not any(n.startswith("tests/") or "__pycache__" in n for n in names)


def test_zip_installs_grows_a_tree_and_uninstalls(linux_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"))
    env.pop("TREE_GROWTH_CACHE_DIR", None)
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, str(HERE / "install_check.py"), str(linux_zip)], env=env,
                         capture_output=True, text=True, timeout=900, cwd=tmp_path)
    lines = [l for l in out.stdout.splitlines() if l.startswith("REPORT ")]
    assert out.returncode == 0 and lines, out.stdout[-2000:] + out.stderr[-2000:]
    report = json.loads(lines[-1][len("REPORT "):])
    assert report["enabled"]
    assert str(tmp_path / "blender_user") in report["module_file"]  # the installed copy, not the source tree
    # numba's cache lives in the extension's user folder (the install itself may be read-only)
    assert report["numba_cache_dir"].startswith(str(tmp_path / "blender_user"))
    assert "tree_growth" in report["numba_cache_dir"]
    assert report["grow"] == ["FINISHED"] and report["tree_type"] == "CURVES" and report["tree_curves"] > 50
    assert not report["operator_after_uninstall"] and not report["module_after_uninstall"]
    assert not (tmp_path / "blender_user" / "extensions" / "user_default" / "tree_growth").exists()
