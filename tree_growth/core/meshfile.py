"""Checks of a crown mesh file before Blender's importer reads it (bpy-free).

Blender's C++ importers trust the counts in a file's header: a PLY header claiming
4,000,000,000 vertices aborts the whole process (``std::out_of_range`` from ``stoi``), and
counts far beyond what the file holds make it allocate for them. So the counts each
header claims are compared with the bytes the file really has, and an empty or garbage
file is refused, all with one TreeGrowthError naming the file.
"""
from __future__ import annotations

import json
import os
import struct

from .errors import TreeGrowthError

FORMATS = (".obj", ".ply", ".stl", ".glb", ".gltf")
#: Blender parses PLY counts as a C int
MAX_COUNT = 2**31 - 1
_HEADER_LIMIT = 1 << 16  # a PLY header longer than 64 KiB is not a mesh
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
_CHUNK = 1 << 20


def check_mesh_file(path) -> None:
    """Raise TreeGrowthError naming ``path`` unless it plausibly holds a mesh Blender can import."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise TreeGrowthError(f"{path}: cannot read {ext or 'files without an extension'}; use {', '.join(FORMATS)}")
    if not os.path.isfile(path):
        raise TreeGrowthError(f"{path}: no such file")
    size = os.path.getsize(path)
    if size == 0:
        raise TreeGrowthError(f"{path}: the file is empty")
    try:
        with open(path, "rb") as fh:
            _CHECKS[ext](fh, size)
    except TreeGrowthError as exc:
        raise TreeGrowthError(f"{path}: {exc}") from None
    except OSError as exc:
        raise TreeGrowthError(f"{path}: cannot be read ({exc.strerror or exc})") from None


# -- PLY -----------------------------------------------------------------------------------
def _ply_header(fh) -> tuple[list[str], int]:
    """The header's lines and its length in bytes (up to and including ``end_header``)."""
    head = fh.read(_HEADER_LIMIT)
    if not head.startswith(b"ply"):
        raise TreeGrowthError("not a PLY file (it does not start with 'ply')")
    end = head.find(b"end_header")
    if end < 0:
        raise TreeGrowthError("the PLY header has no end_header (truncated, or not a PLY file)")
    stop = head.find(b"\n", end)
    body_start = len(head) if stop < 0 else stop + 1
    try:
        text = head[:end].decode("ascii")
    except UnicodeDecodeError:
        raise TreeGrowthError("the PLY header is not text") from None
    return text.replace("\r", "").split("\n"), body_start


def _check_ply(fh, size):
    lines, body_start = _ply_header(fh)
    fmt = None
    elements = []  # [name, count, min bytes per row]
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise TreeGrowthError(f"unknown PLY format line {line!r}")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise TreeGrowthError(f"bad PLY element line {line!r}")
            count = int(words[2])
            if count > MAX_COUNT:
                raise TreeGrowthError(f"the PLY header claims {count:,} {words[1]!r} elements, more than any file can hold")
            elements.append([words[1], count, 0])
        elif words[0] == "property":
            if not elements:
                raise TreeGrowthError("a PLY property comes before any element")
            elements[-1][2] += _ply_property_bytes(words, fmt, line)
    if fmt is None:
        raise TreeGrowthError("the PLY header has no format line")
    if not any(name == "vertex" and count for name, count, _ in elements):
        raise TreeGrowthError("the PLY file holds no vertices")
    body = size - body_start
    need = sum(count * row for _, count, row in elements)
    if need > body:
        claims = ", ".join(f"{count:,} {name!r}" for name, count, _ in elements)
        raise TreeGrowthError(f"the PLY header claims {claims}, which need at least {need:,} bytes, "
                              f"but the file holds {body:,} after its header (truncated or corrupt)")


def _ply_property_bytes(words, fmt, line) -> int:
    """The fewest bytes one value of this property takes (a list: at least its count)."""
    if len(words) >= 5 and words[1] == "list":
        count_type, item_type = words[2], words[3]
        if count_type not in _PLY_SIZES or item_type not in _PLY_SIZES:
            raise TreeGrowthError(f"unknown PLY property type in {line!r}")
        return 2 if fmt == "ascii" else _PLY_SIZES[count_type]  # an empty list is just its count
    if len(words) != 3 or words[1] not in _PLY_SIZES:
        raise TreeGrowthError(f"bad PLY property line {line!r}")
    return 2 if fmt == "ascii" else _PLY_SIZES[words[1]]  # ascii: a digit and a separator


# -- STL -----------------------------------------------------------------------------------
def _check_stl(fh, size):
    head = fh.read(84)
    if len(head) == 84:
        (count,) = struct.unpack("<I", head[80:84])
        if size == 84 + 50 * count:
            if count == 0:
                raise TreeGrowthError("the STL file holds no triangles")
            return  # a consistent binary STL
    if head.lstrip().lower().startswith(b"solid"):
        _check_text(fh, size, (b"facet",), "STL")
        return
    if len(head) < 84:
        raise TreeGrowthError(f"too short for an STL file ({size} bytes)")
    raise TreeGrowthError(f"the binary STL header claims {count:,} triangles ({84 + 50 * count:,} bytes) "
                          f"but the file has {size:,} bytes (truncated or corrupt)")


# -- OBJ -----------------------------------------------------------------------------------
def _check_obj(fh, size):
    _check_text(fh, size, (b"v ", b"f "), "OBJ")


def _check_text(fh, size, needed, kind):
    """A text mesh: no NUL bytes, and every keyword in ``needed`` begins some line."""
    fh.seek(0)
    missing = set(needed)
    tail = b"\n"
    while True:
        chunk = fh.read(_CHUNK)
        if not chunk:
            break
        if b"\0" in chunk:
            raise TreeGrowthError(f"not a text {kind} file (it holds binary data)")
        text = tail + chunk
        for word in list(missing):
            if (b"\n" + word) in text or (b"\n" + word.replace(b" ", b"\t")) in text or \
                    (kind == "STL" and word in text):
                missing.discard(word)
        tail = text[-16:]
        if not missing:
            return
    what = {b"v ": "vertices (v lines)", b"f ": "faces (f lines)", b"facet": "facets"}
    raise TreeGrowthError(f"the {kind} file holds no {' and no '.join(what[w] for w in needed if w in missing)}")


# -- glTF ----------------------------------------------------------------------------------
def _check_glb(fh, size):
    head = fh.read(12)
    if len(head) < 12 or head[:4] != b"glTF":
        raise TreeGrowthError("not a binary glTF file (no 'glTF' magic)")
    version, length = struct.unpack("<II", head[4:12])
    if version != 2:
        raise TreeGrowthError(f"glTF version {version} is not supported (only 2)")
    if length != size:
        raise TreeGrowthError(f"the glTF header says {length:,} bytes but the file has {size:,} (truncated or corrupt)")


def _check_gltf(fh, size):
    try:
        doc = json.loads(fh.read().decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise TreeGrowthError("not a glTF file (not JSON text)") from None
    if not isinstance(doc, dict) or "asset" not in doc:
        raise TreeGrowthError("not a glTF file (no 'asset' entry)")


_CHECKS = {".ply": _check_ply, ".stl": _check_stl, ".obj": _check_obj, ".glb": _check_glb, ".gltf": _check_gltf}
