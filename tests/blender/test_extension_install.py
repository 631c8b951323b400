"""The built Linux zip for this Blender's Python installs as an extension, works, and uninstalls cleanly.

Run under each venv (Python 3.13 + bpy 5.2.3, Python 3.11 + bpy 5.0.1), it builds and installs
the zip of that Python's line, so both lines are installed into a real Blender of their own."""
import json
import os
import pathlib
import subprocess
import sys
import tomllib
import zipfile

import pytest

from support import ROOT

HERE = pathlib.Path(__file__).parent
TAG = f"cp{sys.version_info[0]}{sys.version_info[1]}"
# which zip an artist on this Blender picks, and the Blender versions it must accept
LINE = {"cp311": ("blender4.2-5.0", "4.2.0", "5.1.0"), "cp313": ("blender5.1-5.x", "5.1.0", "6.0.0")}[TAG]


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"), "--output-dir", str(out),
                    "--only", TAG], check=True, cwd=ROOT, timeout=1200)
    zips = sorted(out.glob("tree_growth-*-linux_x64.zip"))
    assert [z.name.split("-")[2:4] for z in zips] == [LINE[0].split("-")[:2]], sorted(p.name for p in out.iterdir())
    assert len(list(out.glob("*.zip"))) == 3  # linux, windows, macOS
    return zips[0]


def test_built_zip_holds_the_package_the_manifest_and_only_its_pythons_wheels(linux_zip):
    names = zipfile.ZipFile(linux_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "core/skeleton.py" in names
    wheels = [n for n in names if n.endswith(".whl")]
    assert len(wheels) == 2 and all("manylinux" in w and f"-{TAG}-" in w for w in wheels)
    assert not any(n.startswith("tests/") or "__pycache__" in n for n in names)
    manifest = tomllib.loads(zipfile.ZipFile(linux_zip).read("blender_manifest.toml").decode())
    assert (manifest["blender_version_min"], manifest["blender_version_max"]) == LINE[1:]
    generated = manifest["build"]["generated"]  # what the builder wrote for this platform's zip
    assert generated["platforms"] == ["linux-x64"]
    assert sorted(generated["wheels"]) == sorted("./" + w for w in wheels)


def test_zip_installs_grows_a_tree_and_uninstalls(linux_zip, tmp_path):
    # TREE_GROWTH_WARMUP=1: start the background compile as an interactive Blender does
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"), TREE_GROWTH_WARMUP="1")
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
    # enabling started the background compile; it finished every generator and the drag solver
    assert report["warmup_started"] and report["cache_is_warm"] and not report["warmup_starts_again"]
    status = report["warmup_status"]
    assert status["finished"] and "error" not in status and status["done"] == status["total"]
    assert {"space_colonization", "fractal", "particle_flow", "drag"} <= set(status["seconds"])
    # ...into the cache the installed add-on reads: its grow compiled nothing
    assert report["kernels_from_cache"] > 0 and report["kernels_compiled"] == []
    assert report["grow"] == ["FINISHED"] and report["is_tree"] and report["tree_nodes"] > 50
    assert not report["operator_after_uninstall"] and not report["module_after_uninstall"]
    assert not (tmp_path / "blender_user" / "extensions" / "user_default" / "tree_growth").exists()
