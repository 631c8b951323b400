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
import re
import struct

import numpy as np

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
    if not os.path.exists(path):
        raise TreeGrowthError(f"{path}: no such file")
    if not os.path.isfile(path):  # a folder named x.obj, a pipe or a device
        raise TreeGrowthError(f"{path}: not a regular file (a folder, pipe or device)")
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
    elements = []  # [name, count, min bytes per row, properties]
    types = {}  # element name -> [(property name, PLY type)] of its plain (non-list) properties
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
            elements.append([words[1], count, 0, []])
        elif words[0] == "property":
            if not elements:
                raise TreeGrowthError("a PLY property comes before any element")
            elements[-1][2] += _ply_property_bytes(words, fmt, line)
            if words[1] != "list":
                types.setdefault(elements[-1][0], []).append((words[-1], words[1]))
            # (value size, list item size or None, property name)
            elements[-1][3].append((_PLY_SIZES[words[2]], _PLY_SIZES[words[3]], words[-1]) if words[1] == "list"
                                   else (_PLY_SIZES[words[1]], None, words[-1]))
    if fmt is None:
        raise TreeGrowthError("the PLY header has no format line")
    if not any(name == "vertex" and count for name, count, _, _ in elements):
        raise TreeGrowthError("the PLY file holds no vertices")
    body = size - body_start
    need = sum(count * row for _, count, row, _ in elements)
    if need > body:
        claims = ", ".join(f"{count:,} {name!r}" for name, count, _, _ in elements)
        raise TreeGrowthError(f"the PLY header claims {claims}, which need at least {need:,} bytes, "
                              f"but the file holds {body:,} after its header (truncated or corrupt)")
    fh.seek(body_start)
    if fmt != "ascii":  # Blender's binary reader runs off the end of a short body (a segfault in 5.0)
        _walk_binary_ply(fh.read(), elements, "<" if fmt == "binary_little_endian" else ">", types.get("vertex", []))
    else:
        _check_text_numbers(fh)


#: numpy codes of the PLY value types
_PLY_CODES = {"char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1", "short": "i2", "ushort": "u2", "int16": "i2",
              "uint16": "u2", "int": "i4", "uint": "u4", "int32": "i4", "uint32": "u4", "float": "f4",
              "float32": "f4", "double": "f8", "float64": "f8"}


def _check_vertex_rows(data, offset, count, vertex_types, order):
    """NaN or infinite x, y, z in ``count`` fixed-size binary vertex rows: Blender's PLY importer
    reads each as 0 without a word (a ball with one NaN vertex grew a spike down to the origin)."""
    dtype = np.dtype([(name, order + _PLY_CODES[kind]) for name, kind in vertex_types])
    rows = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    for axis in ("x", "y", "z"):
        if axis in dtype.names and dtype[axis].kind == "f":
            bad = np.flatnonzero(~np.isfinite(rows[axis]))
            if len(bad):
                raise TreeGrowthError(f"vertex {int(bad[0]):,} has a NaN or infinite {axis} ({len(bad):,} such "
                                      "vertices): Blender would read each as 0")


def _walk_binary_ply(data: bytes, elements, order, vertex_types=()):
    """Step over every row of a binary PLY body: TreeGrowthError when it ends early or a face
    names a vertex that does not exist (Blender 5.0's binary reader segfaults on either), or a
    vertex coordinate is not a finite number."""
    offset = 0
    vertices = next((count for name, count, _, _ in elements if name == "vertex"), 0)
    for name, count, row, props in elements:
        if all(item is None for _, item, _ in props):  # fixed-size rows
            if name == "vertex" and vertex_types and offset + count * row <= len(data):
                _check_vertex_rows(data, offset, count, vertex_types, order)
            offset += count * row
        else:
            offset, indices = _list_rows(data, offset, count, props, order)
            if name == "face" and indices is not None and len(indices) and int(indices.max()) >= vertices:
                raise TreeGrowthError(f"a face uses vertex {int(indices.max()):,} but the file has {vertices:,} "
                                      "vertices (corrupt)")
        if offset > len(data):
            raise TreeGrowthError(f"the PLY body is {len(data):,} bytes, shorter than its header's elements need "
                                  "(truncated or corrupt)")


def _list_rows(data, offset, count, props, order):
    """(offset after ``count`` rows with list properties, the vertex indices of a face list or None).

    List counts are read as unsigned, so a negative one runs past the end and is refused.
    """
    byteorder = "little" if order == "<" else "big"
    index_prop = next((k for k, (_, item, name) in enumerate(props)
                       if item is not None and name in ("vertex_indices", "vertex_index")), None)
    if len(props) == 1:
        found = _uniform_list_rows(data, offset, count, props[0][0], props[0][1], order)
        if found is not None:
            return found[0], (found[1] if index_prop == 0 else None)
    if len(props) == 1 and props[0][0] == 1:  # the usual face list (uchar counts): a tight loop
        return _single_byte_count_rows(data, offset, count, props[0][1], index_prop == 0, order)
    starts, lengths = [], []
    for _ in range(count):  # mixed list lengths: row by row (counts only; the indices are gathered after)
        for k, (size, item, _) in enumerate(props):
            if item is None:
                offset += size
                continue
            n = int.from_bytes(data[offset:offset + size], byteorder)
            if k == index_prop:
                starts.append(offset + size)
                lengths.append(n)
            offset += size + n * item
        if offset > len(data):
            return offset, None
    if index_prop is None:
        return offset, None
    return offset, _gather(data, starts, lengths, props[index_prop][1], order)


def _single_byte_count_rows(data, offset, count, item, want_indices, order):
    starts = np.empty(count, np.int64)
    lengths = np.empty(count, np.int64)
    end = len(data)
    for row in range(count):  # about 1 s per million faces
        if offset >= end:
            return end + 1, None
        n = data[offset]
        starts[row] = offset + 1
        lengths[row] = n
        offset += 1 + n * item
    if offset > end or not want_indices:
        return offset, None
    return offset, _gather(data, starts, lengths, item, order)


def _gather(data, starts, lengths, item, order):
    """All list items (unsigned ints of ``item`` bytes) at byte ``starts`` with ``lengths`` items each."""
    lengths = np.asarray(lengths, np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.uint64)
    first = np.repeat(np.asarray(starts, np.int64), lengths)
    rank = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    at = first + rank * item
    raw = np.frombuffer(data, np.uint8)[at[:, None] + np.arange(item)]
    return raw.copy().view(np.dtype(f"{order}u{item}")).reshape(-1)


def _uniform_list_rows(data, offset, count, size, item, order):
    """(end, items) of ``count`` one-list rows when every list is as long as the first; else None."""
    if count == 0:
        return offset, np.zeros(0, np.uint64)
    if offset + size > len(data):
        return len(data) + 1, None
    first = int.from_bytes(data[offset:offset + size], "little" if order == "<" else "big")
    stride = size + first * item
    end = offset + count * stride
    if end > len(data):
        return None  # later lists may be shorter: the exact walk decides
    counts = np.ndarray((count,), dtype=np.dtype(f"{order}u{size}"), buffer=data, offset=offset, strides=(stride,))
    if not np.all(counts == first):
        return None
    items = np.ndarray((count, first), dtype=np.dtype(f"{order}u{item}"), buffer=data, offset=offset + size,
                       strides=(stride, item))
    return end, items.reshape(-1) if first else np.zeros(0, np.uint64)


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
#: one binary STL triangle: its normal, three corners, an attribute word (50 bytes)
_STL_TRIANGLE = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (9,)), ("attribute", "<u2")])


def _check_stl_corners(triangles):
    """NaN or infinite corners: Blender's STL importer reads each as 0 without a word."""
    bad = np.flatnonzero(~np.isfinite(triangles["corners"]).all(axis=1))
    if len(bad):
        raise TreeGrowthError(f"triangle {int(bad[0]):,} has a NaN or infinite corner ({len(bad):,} such "
                              "triangles): Blender would read each as 0")


def _check_stl(fh, size):
    head = fh.read(84)
    if len(head) == 84:
        (count,) = struct.unpack("<I", head[80:84])
        if size == 84 + 50 * count:
            if count == 0:
                raise TreeGrowthError("the STL file holds no triangles")
            _check_stl_corners(np.frombuffer(fh.read(50 * count), dtype=_STL_TRIANGLE, count=count))
            return  # a consistent binary STL
    if head.lstrip().lower().startswith(b"solid"):
        _check_text(fh, size, (b"facet",), "STL")
        fh.seek(0)
        _check_text_numbers(fh, _BAD_STL_VERTEX)
        return
    if len(head) < 84:
        raise TreeGrowthError(f"too short for an STL file ({size} bytes)")
    raise TreeGrowthError(f"the binary STL header claims {count:,} triangles ({84 + 50 * count:,} bytes) "
                          f"but the file has {size:,} bytes (truncated or corrupt)")


# -- OBJ -----------------------------------------------------------------------------------
#: a number Blender's text importers read as 0 without a word: NaN, an infinity, or one past the
#: 32-bit float range (1e39 and more, or 40 digits before the point): a ball with one "nan" vertex
#: grew a spike down to the origin
_UNREADABLE = rb"(?:nan|inf|e\+?(?:\d{3}|[4-9]\d|39)|\d{40})"
_BAD_OBJ_VERTEX = re.compile(rb"^v[ \t][^\n]*?" + _UNREADABLE, re.IGNORECASE | re.MULTILINE)
_BIG_EXPONENT = re.compile(rb"e\+?(?:\d{3}|[4-9]\d|39)|\d{40}")


def _suspect(text) -> bool:
    """A quick look (10x faster than the line pattern) for anything _BAD_OBJ_VERTEX could match."""
    low = text.lower()
    return b"nan" in low or b"inf" in low or _BIG_EXPONENT.search(low) is not None


#: the same in an ASCII STL corner line or anywhere in an ASCII PLY body (numbers only)
_BAD_STL_VERTEX = re.compile(rb"^[ \t]*vertex[ \t][^\n]*?" + _UNREADABLE, re.IGNORECASE | re.MULTILINE)
_BAD_NUMBER = re.compile(rb"[^\n]*?" + _UNREADABLE, re.IGNORECASE)


def _check_obj(fh, size):
    _check_text(fh, size, (b"v ", b"f "), "OBJ")
    fh.seek(0)
    _check_text_numbers(fh, _BAD_OBJ_VERTEX)


def _check_text_numbers(fh, pattern=_BAD_NUMBER):
    """Scan a text mesh from the file's position on for a vertex value ``pattern`` matches (NaN,
    an infinity, past the float range: Blender's importers read each as 0 without a word)."""
    start = fh.tell()
    fh.seek(0)
    line = fh.read(start).count(b"\n") + 1
    carry = b""
    while True:
        chunk = fh.read(_CHUNK)
        if not chunk and not carry:
            return
        text = carry + chunk
        cut = text.rfind(b"\n") + 1 if chunk else len(text)  # whole lines only; the rest waits
        bad = pattern.search(text, 0, cut) if _suspect(text[:cut]) else None
        if bad:
            number = line + text.count(b"\n", 0, bad.start())
            raise TreeGrowthError(f"line {number:,}: a vertex coordinate is NaN, infinite or out of range "
                                  f"({text[bad.start():bad.end()].decode('ascii', 'replace').strip()}...)")
        line += text.count(b"\n", 0, cut)
        carry = text[cut:]
        if not chunk:
            return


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
# Blender's glTF importer (Python) allocates what an accessor's count claims before it looks at the
# buffer: a 3-vertex file claiming 10^10 printed a traceback and "Unable to allocate 37.3 GiB"
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _check_glb(fh, size):
    head = fh.read(12)
    if len(head) < 12 or head[:4] != b"glTF":
        raise TreeGrowthError("not a binary glTF file (no 'glTF' magic)")
    version, length = struct.unpack("<II", head[4:12])
    if version != 2:
        raise TreeGrowthError(f"glTF version {version} is not supported (only 2)")
    if length != size:
        raise TreeGrowthError(f"the glTF header says {length:,} bytes but the file has {size:,} (truncated or corrupt)")
    chunks = {}
    while fh.tell() + 8 <= size:
        chunk_length, kind = struct.unpack("<I4s", fh.read(8))
        if fh.tell() + chunk_length > size:
            raise TreeGrowthError(f"a glTF chunk claims {chunk_length:,} bytes past the end of the file")
        if kind == b"JSON" and kind not in chunks:
            chunks[kind] = fh.read(chunk_length)
        else:
            chunks.setdefault(kind, chunk_length)
            fh.seek(chunk_length, os.SEEK_CUR)
    if b"JSON" in chunks:
        doc = _gltf_json(chunks[b"JSON"])
        _check_gltf_sizes(doc, os.path.dirname(fh.name), chunks.get(b"BIN\0", 0))


def _check_gltf(fh, size):
    doc = _gltf_json(fh.read())
    _check_gltf_sizes(doc, os.path.dirname(fh.name), 0)


def _gltf_json(data: bytes) -> dict:
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise TreeGrowthError("not a glTF file (not JSON text)") from None
    if not isinstance(doc, dict) or "asset" not in doc:
        raise TreeGrowthError("not a glTF file (no 'asset' entry)")
    return doc


def _entries(doc, key):
    items = doc.get(key, [])
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise TreeGrowthError(f"the glTF file's {key} are malformed")
    return items


def _whole(entry, key, default=None):
    value = entry.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise TreeGrowthError(f"a glTF {key} must be a whole number of at least 0, not {value!r}")
    return value


def _buffer_bytes(buffer, folder, glb_bytes) -> int:
    """The bytes a buffer really holds: its data URI's, its file's next to the glTF, or the GLB's BIN chunk."""
    uri = buffer.get("uri")
    if uri is None:
        return glb_bytes
    if not isinstance(uri, str):
        raise TreeGrowthError("a glTF buffer's uri must be text")
    if uri.startswith("data:"):
        payload = uri.partition(",")[2]
        return len(payload) * 3 // 4 if ";base64" in uri.partition(",")[0] else len(payload)
    from urllib.parse import unquote
    path = os.path.join(folder, unquote(uri))
    return os.path.getsize(path) if os.path.isfile(path) else 0


def _check_gltf_sizes(doc, folder, glb_bytes):
    """Every buffer holds the bytes it claims, every view lies in its buffer, every accessor in its view."""
    buffers = _entries(doc, "buffers")
    lengths = []
    for k, buffer in enumerate(buffers):
        claimed, held = _whole(buffer, "byteLength"), _buffer_bytes(buffer, folder, glb_bytes)
        if claimed > held:
            raise TreeGrowthError(f"glTF buffer {k} claims {claimed:,} bytes but holds {held:,} (missing or truncated)")
        lengths.append(claimed)
    views = _entries(doc, "bufferViews")
    for k, view in enumerate(views):
        index = _whole(view, "buffer")
        if index >= len(lengths) or _whole(view, "byteOffset", 0) + _whole(view, "byteLength") > lengths[index]:
            raise TreeGrowthError(f"glTF bufferView {k} reaches past its buffer")
    for k, accessor in enumerate(_entries(doc, "accessors")):
        count = _whole(accessor, "count")
        element = _COMPONENT_BYTES.get(accessor.get("componentType"), 4) * _TYPE_COMPONENTS.get(accessor.get("type"), 1)
        if "bufferView" not in accessor:  # all zeros (or sparse): still no more than the file could describe
            if count * element > sum(lengths) + (1 << 20):
                raise TreeGrowthError(f"glTF accessor {k} claims {count:,} items with no data behind them")
            continue
        index = _whole(accessor, "bufferView")
        if index >= len(views):
            raise TreeGrowthError(f"glTF accessor {k} names bufferView {index}, which the file does not have")
        view = views[index]
        stride = _whole(view, "byteStride", 0) or element
        need = _whole(accessor, "byteOffset", 0) + (count - 1) * stride + element if count else 0
        if need > view["byteLength"]:
            raise TreeGrowthError(f"glTF accessor {k} claims {count:,} items, {need:,} bytes, but its bufferView "
                                  f"holds {view['byteLength']:,} (truncated or corrupt)")


_CHECKS = {".ply": _check_ply, ".stl": _check_stl, ".obj": _check_obj, ".glb": _check_glb, ".gltf": _check_gltf}
