"""Build the per-platform extension zips with Blender's own builder, then validate them.

    python scripts/build_extension.py [--output-dir dist]

Wheels listed in blender_manifest.toml are fetched from PyPI into build/wheels (ignored by
git); the builder wants __init__.py beside the manifest, so the package's contents and the
manifest are staged together in build/stage.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import re
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
WHEELS = ROOT / "build" / "wheels"
STAGE = ROOT / "build" / "stage"

# pip matches --platform tags literally, so each platform lists the tags its wheels carry.
PLATFORM_TAGS = {
    "manylinux": ["manylinux_2_28_x86_64", "manylinux2014_x86_64"],
    "win_amd64": ["win_amd64"],
    "macosx": ["macosx_12_0_arm64", "macosx_11_0_arm64"],
}


def manifest_wheels() -> list[str]:
    text = (ROOT / "blender_manifest.toml").read_text()
    return re.findall(r'"\./wheels/([^"]+\.whl)"', text)


def fetch_wheels() -> None:
    WHEELS.mkdir(parents=True, exist_ok=True)
    missing = [w for w in manifest_wheels() if not (WHEELS / w).is_file()]
    for key, tags in PLATFORM_TAGS.items():
        todo = [w for w in missing if key in w]
        if not todo:
            continue
        specs = sorted({"==".join(w.split("-")[:2]) for w in todo})
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", "3.11", "-d", str(WHEELS), *specs]
        for tag in tags:
            cmd += ["--platform", tag]
        print("fetching", ", ".join(specs), "for", key, flush=True)
        subprocess.run(cmd, check=True)
    still = [w for w in manifest_wheels() if not (WHEELS / w).is_file()]
    if still:
        sys.exit(f"build: wheels named in the manifest were not downloaded: {', '.join(still)}")


def stage() -> pathlib.Path:
    if STAGE.exists():
        shutil.rmtree(STAGE)
    shutil.copytree(ROOT / "tree_growth", STAGE, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(ROOT / "blender_manifest.toml", STAGE / "blender_manifest.toml")
    shutil.copy2(ROOT / "LICENSE", STAGE / "LICENSE")
    (STAGE / "wheels").mkdir()
    for w in manifest_wheels():
        os.link(WHEELS / w, STAGE / "wheels" / w) if _same_fs() else shutil.copy2(WHEELS / w, STAGE / "wheels" / w)
    return STAGE


def _same_fs() -> bool:
    return os.stat(WHEELS).st_dev == os.stat(STAGE).st_dev


def builder() -> pathlib.Path:
    from importlib import metadata  # the builder ships inside the bpy wheel
    version = ".".join(metadata.version("bpy").split(".")[:2])
    path = pathlib.Path(metadata.distribution("bpy").locate_file(
        f"bpy/{version}/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not path.is_file():
        sys.exit(f"build: Blender's extension builder is not at {path}")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dir", default=str(ROOT / "dist"))
    args = ap.parse_args(argv)
    fetch_wheels()
    src = stage()
    out = pathlib.Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("tree_growth-*.zip"):
        old.unlink()
    tool = builder()
    subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(src), "--output-dir", str(out),
                    "--split-platforms"], check=True)
    zips = sorted(out.glob("tree_growth-*.zip"))
    if not zips:
        sys.exit("build: the builder wrote no zip")
    for z in zips:
        subprocess.run([sys.executable, str(tool), "validate", str(z)], check=True)
        print(f"built and validated {z.relative_to(ROOT) if z.is_relative_to(ROOT) else z} "
              f"({z.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
