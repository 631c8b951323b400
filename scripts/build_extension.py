"""Build the extension zips, one per platform and per Python line of Blender, and validate them.

    python scripts/build_extension.py [--output-dir dist] [--only cp311|cp313] [--builder-python PY ...]

Blender 4.2-5.0 embed Python 3.11 and Blender 5.1+ embed Python 3.13; numba and llvmlite are
compiled per Python, so each line gets its own zips with its own wheels. Blender's extension
platform keeps one package per Python apart by ``blender_version_min/max``, so the two sets
share id and version and differ only in those bounds and their wheels.

The repository's blender_manifest.toml is the template (it names the numba/llvmlite wheels
of the 3.11 line); for each line this script fetches that line's wheels from PyPI into
build/wheels/<tag> (ignored by git), stages the package with a manifest rewritten for the
line in build/stage/<tag> (the builder wants __init__.py beside the manifest), builds with
``--split-platforms`` and validates each zip with the builder of a Blender on that Python
(the builder ships inside the bpy wheel; pass the other venv's python with --builder-python).
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib
import re
import shutil
import subprocess
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
BUILD = ROOT / "build"


@dataclasses.dataclass(frozen=True)
class Line:
    """One Python line of Blender: which wheels, which Blender versions, how the zips are named."""
    tag: str  # CPython wheel tag
    python: str
    blender_min: str
    blender_max: str  # exclusive, as Blender reads it
    label: str  # goes into the zip's name so an artist picks the right one


LINES = {
    "cp311": Line("cp311", "3.11", "4.2.0", "5.1.0", "blender4.2-5.0"),
    "cp313": Line("cp313", "3.13", "5.1.0", "6.0.0", "blender5.1-5.x"),
}

# pip matches --platform tags literally, so each manifest platform lists the tags its wheels carry.
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_12_0_arm64", "macosx_11_0_arm64"],
}


def read_manifest() -> dict:
    return tomllib.loads(MANIFEST.read_text())


def pinned_packages(manifest: dict) -> list[str]:
    """'numba==0.68.1' etc. from the template's wheel file names (name-version-...)."""
    specs = set()
    for path in manifest.get("wheels", []):
        name, version = pathlib.PurePosixPath(path).name.split("-")[:2]
        specs.add(f"{name}=={version}")
    if not specs:
        sys.exit("build: blender_manifest.toml lists no wheels")
    return sorted(specs)


def fetch_wheels(line: Line, platforms: list[str], specs: list[str]) -> list[pathlib.Path]:
    """This line's wheels for every platform, downloaded once into build/wheels/<tag>/<platform>."""
    found = []
    for platform in platforms:
        folder = BUILD / "wheels" / line.tag / platform
        have = sorted(folder.glob("*.whl")) if folder.is_dir() else []
        if len(have) != len(specs) or not all(any(w.name.startswith(s.replace("==", "-") + "-") for w in have)
                                               for s in specs):
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
                   "--python-version", line.python, "--implementation", "cp", "-d", str(folder), *specs]
            for tag in PLATFORM_TAGS[platform]:
                cmd += ["--platform", tag]
            print(f"fetching {', '.join(specs)} for {line.tag} {platform}", flush=True)
            subprocess.run(cmd, check=True)
            have = sorted(folder.glob("*.whl"))
        wrong = [w.name for w in have if f"-{line.tag}-" not in w.name]
        if len(have) != len(specs) or wrong:
            sys.exit(f"build: expected {len(specs)} {line.tag} wheels for {platform}, got "
                     f"{[w.name for w in have]}")
        found += have
    return found


def line_manifest(template: str, line: Line, wheels: list[pathlib.Path]) -> str:
    """The template with this line's Blender bounds and wheels; checked by parsing it back."""
    text = re.sub(r'(?m)^blender_version_min\s*=.*$', f'blender_version_min = "{line.blender_min}"', template)
    text = re.sub(r'(?m)^blender_version_max\s*=.*$', f'blender_version_max = "{line.blender_max}"', text)
    listed = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
    text, n = re.subn(r'(?ms)^wheels\s*=\s*\[.*?^\]', f"wheels = [\n{listed}]", text)
    parsed = tomllib.loads(text)
    if n != 1 or parsed["wheels"] != [f"./wheels/{w.name}" for w in wheels] or \
            (parsed["blender_version_min"], parsed["blender_version_max"]) != (line.blender_min, line.blender_max):
        sys.exit("build: could not rewrite blender_manifest.toml for " + line.tag)
    return text


def stage(line: Line, manifest_text: str, wheels: list[pathlib.Path]) -> pathlib.Path:
    folder = BUILD / "stage" / line.tag
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(ROOT / "tree_growth", folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (folder / "blender_manifest.toml").write_text(manifest_text)
    shutil.copy2(ROOT / "LICENSE", folder / "LICENSE")
    (folder / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, folder / "wheels" / w.name)
    return folder


def python_version(python: str) -> str:
    out = subprocess.run([python, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


BUILDER_LOOKUP = r"""
import pathlib, sys
from importlib import metadata  # the builder ships inside the bpy wheel
v = ".".join(metadata.version("bpy").split(".")[:2])
p = pathlib.Path(metadata.distribution("bpy").locate_file(f"bpy/{v}/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
print(metadata.version("bpy"), p if p.is_file() else "")
"""


def builder_for(line: Line, pythons: list[str]) -> tuple[str, str, str]:
    """(python, bpy version, builder path) of a Blender on this line's Python."""
    for python in pythons:
        if python_version(python) != line.python:
            continue
        out = subprocess.run([python, "-c", BUILDER_LOOKUP], capture_output=True, text=True)
        if out.returncode == 0 and out.stdout.split()[1:]:
            version, path = out.stdout.split()
            return python, version, path
    sys.exit(f"build: no bpy on Python {line.python} among {pythons}: pass its python with --builder-python "
             f"(make build uses both venvs)")


def build_line(line: Line, out: pathlib.Path, pythons: list[str]) -> list[pathlib.Path]:
    template = MANIFEST.read_text()
    manifest = tomllib.loads(template)
    platforms = manifest["platforms"]
    wheels = fetch_wheels(line, platforms, pinned_packages(manifest))
    folder = stage(line, line_manifest(template, line, wheels), wheels)
    python, bpy_version, tool = builder_for(line, pythons)
    scratch = BUILD / "zips" / line.tag
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    subprocess.run([python, tool, "build", "--source-dir", str(folder), "--output-dir", str(scratch),
                    "--split-platforms"], check=True)
    built = []
    for z in sorted(scratch.glob(f"{manifest['id']}-*.zip")):
        # tree_growth-0.2.0-linux_x64.zip -> tree_growth-0.2.0-blender4.2-5.0-linux_x64.zip
        prefix = f"{manifest['id']}-{manifest['version']}-"
        named = out / (prefix + line.label + "-" + z.name[len(prefix):])
        shutil.move(z, named)
        subprocess.run([python, tool, "validate", str(named)], check=True)
        print(f"built {named.name} ({named.stat().st_size / 2**20:.1f} MiB), validated by bpy {bpy_version}",
              flush=True)
        built.append(named)
    if len(built) != len(platforms):
        sys.exit(f"build: {line.tag}: expected {len(platforms)} zips, the builder wrote {len(built)}")
    return built


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dir", default=str(ROOT / "dist"))
    ap.add_argument("--only", choices=sorted(LINES), help="build just one Python line")
    ap.add_argument("--builder-python", action="append", default=[],
                    help="another venv's python whose bpy validates its line's zips (repeatable)")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = [LINES[args.only]] if args.only else list(LINES.values())
    for line in lines:
        for old in out.glob(f"*-{line.label}-*.zip"):
            old.unlink()
    for line in lines:
        build_line(line, out, [sys.executable, *args.builder_python])
    return 0


if __name__ == "__main__":
    sys.exit(main())
