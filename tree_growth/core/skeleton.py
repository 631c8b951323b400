"""Skeleton: a tree as a structure of arrays, one row a node.

A branch is the segment from a node's parent to the node. Parents are stored before
their children, so a forward loop is a root-to-tip pass and a backward loop a
tip-to-root pass; no per-node Python objects anywhere.
"""
from __future__ import annotations

import os
import zipfile
import zlib

import numba
import numpy as np

from .errors import TreeGrowthError

ARRAYS = ("positions", "parents", "radii", "depth")

#: parents are int32 indices, so no tree can have more nodes
MAX_NODES = 2**31 - 1
#: coordinates and radii beyond a million kilometres are a broken file, not a tree; the bound
#: also keeps every derived quantity (squared lengths, extent^3 in the force solver) finite
MAX_COORDINATE = 1e9
_INT32 = np.iinfo(np.int32)


def _children_csr(parents):
    """CSR children (start, index), each node's children in index order; parents outside
    [0, n) are left out. numpy: once per tree, and its kernel cost every first tree 0.4-0.6 CPU s
    of compile for about the same run time."""
    parents = np.asarray(parents)
    n = parents.shape[0]
    kids = np.flatnonzero((parents >= 0) & (parents < n))
    owner = parents[kids]
    start = np.zeros(n + 1, np.int32)
    np.cumsum(np.bincount(owner, minlength=n), out=start[1:])
    index = kids[np.argsort(owner, kind="stable")].astype(np.int32)  # (stable: children in index order)
    return start, index


@numba.njit(cache=True, nogil=True)
def _fill_depth(parents, depth):
    """Fill depth root to tip; returns the first node whose parent does not come before it, or -1."""
    n = parents.shape[0]
    for i in range(1, n):
        p = parents[i]
        if p < 0 or p >= i:
            return i
        depth[i] = depth[p] + 1
    return -1


def _depth_from_parents(parents) -> np.ndarray:
    """Depth of every node (root 0); TreeGrowthError when a parent does not come before its child."""
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    depth = np.zeros(len(parents), np.int32)
    bad = _fill_depth(parents, depth)
    if bad >= 0:
        raise TreeGrowthError(_parent_message(parents, bad))
    return depth


# -- conversions that refuse instead of wrapping around ---------------------------------------
def _as_array(name, values):
    try:
        a = np.asarray(values)
    except (TypeError, ValueError, OverflowError) as exc:
        raise TreeGrowthError(f"{name} must be an array of numbers ({exc})") from None
    if a.dtype.kind not in "iuf":  # bool, complex, strings, objects: not node data
        raise TreeGrowthError(f"{name} must hold real numbers, not {a.dtype}")
    return a


def _index_array(name, values) -> np.ndarray:
    """int32 indices from ints or integral floats; values outside int32 are refused, never wrapped."""
    a = _as_array(name, values).reshape(-1)
    if a.size == 0:
        return a.astype(np.int32)
    if a.dtype.kind == "f" and not (np.all(np.isfinite(a)) and np.all(a == np.floor(a))):
        raise TreeGrowthError(f"{name} must be whole numbers (found NaN, infinity or a fraction)")
    lo, hi = a.min(), a.max()
    if lo < _INT32.min or hi > _INT32.max:
        raise TreeGrowthError(f"{name} must fit in 32 bits, found values {lo} to {hi}")
    return np.ascontiguousarray(a, dtype=np.int32)


def _float_array(name, values, columns=None) -> np.ndarray:
    a = np.ascontiguousarray(_as_array(name, values), dtype=np.float64)
    if columns is not None:
        if a.ndim == 1 and a.size % columns == 0:
            a = a.reshape(-1, columns)
        if a.ndim != 2 or a.shape[1] != columns:
            raise TreeGrowthError(f"{name} must be an (n, {columns}) array, got shape {a.shape}")
    else:
        a = a.reshape(-1)
    return a


def _parent_message(parents, i) -> str:
    p = int(parents[i])
    why = "only the root has no parent" if p < 0 else "every parent must be stored before its child"
    return f"node {i} has parent {p}: {why}"


class Skeleton:
    """``positions (n,3) float64``, ``parents (n,) int32`` (-1 for the root, node 0),
    ``radii (n,) float64`` and ``depth (n,) int32`` (root 0).

    Construction checks everything (``validate=True``, the default) before any pass over the
    parents, so hostile arrays give a TreeGrowthError, never a crash; ``validate=False`` is
    for arrays the caller made itself (a copy, a generator's output) and still never reads
    out of bounds.
    """

    __slots__ = ("positions", "parents", "radii", "depth", "_csr")

    def __init__(self, positions, parents, radii=None, depth=None, validate=True):
        self.positions = _float_array("positions", positions, columns=3)
        self.parents = _index_array("parents", parents)
        n = len(self.positions)
        self.radii = np.zeros(n) if radii is None else _float_array("radii", radii)
        self._csr = None
        if depth is None:
            self.depth = _depth_from_parents(self.parents)
        else:
            self.depth = _index_array("depth", depth)
        if validate:
            self.validate()

    def validate(self) -> None:
        """Raise TreeGrowthError unless the arrays describe one tree, root first, parents first."""
        n = len(self.positions)
        if n == 0:
            raise TreeGrowthError("a skeleton needs at least the root node")
        if n > MAX_NODES:
            raise TreeGrowthError(f"a skeleton holds at most {MAX_NODES:,} nodes, not {n:,}")
        if len(self.parents) != n or len(self.radii) != n or len(self.depth) != n:
            raise TreeGrowthError(
                f"positions, parents, radii and depth must have one row per node (got {n}, {len(self.parents)}, "
                f"{len(self.radii)} and {len(self.depth)})")
        if self.parents[0] != -1:
            raise TreeGrowthError("node 0 must be the root (parent -1)")
        rest = self.parents[1:]
        bad = np.flatnonzero((rest < 0) | (rest >= np.arange(1, n)))
        if len(bad):
            raise TreeGrowthError(_parent_message(self.parents, int(bad[0]) + 1))
        if not np.all(np.isfinite(self.positions)):
            raise TreeGrowthError("positions must be finite (found NaN or infinity)")
        if np.abs(self.positions).max() > MAX_COORDINATE:
            raise TreeGrowthError(f"positions must lie within {MAX_COORDINATE:g} of the origin")
        if not (np.all(np.isfinite(self.radii)) and np.all(self.radii >= 0.0)):
            raise TreeGrowthError("radii must be finite and zero or positive")
        if self.radii.max() > MAX_COORDINATE:
            raise TreeGrowthError(f"radii must not exceed {MAX_COORDINATE:g}")
        if self.depth[0] != 0 or np.any(self.depth[1:] != self.depth[rest].astype(np.int64) + 1):
            raise TreeGrowthError("depth must be 0 at the root and one more than the parent's at every node")

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def node_count(self) -> int:
        return len(self.positions)

    @property
    def branch_count(self) -> int:
        return len(self.positions) - 1

    # -- derived topology (computed once) ----------------------------------------------
    def children(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR children: the children of node i are ``index[start[i]:start[i+1]]``."""
        if self._csr is None:
            self._csr = _children_csr(self.parents)
        return self._csr

    def child_counts(self) -> np.ndarray:
        start, _ = self.children()
        return np.diff(start)

    def tips(self) -> np.ndarray:
        return np.flatnonzero(self.child_counts() == 0)

    def segment_vectors(self) -> np.ndarray:
        """(n-1, 3) vectors parent -> node for nodes 1..n-1."""
        return self.positions[1:] - self.positions[self.parents[1:]]

    def segment_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.segment_vectors(), axis=1)

    def total_length(self) -> float:
        return float(self.segment_lengths().sum())

    def copy(self) -> "Skeleton":
        return Skeleton(self.positions.copy(), self.parents.copy(), self.radii.copy(), self.depth.copy(),
                        validate=False)

    # -- comparison and files -------------------------------------------------------
    def equals(self, other: "Skeleton", atol: float = 0.0) -> bool:
        return (len(self) == len(other)
                and np.array_equal(self.parents, other.parents)
                and np.array_equal(self.depth, other.depth)
                and np.allclose(self.positions, other.positions, rtol=0, atol=atol)
                and np.allclose(self.radii, other.radii, rtol=0, atol=atol))

    def save(self, path) -> None:
        """Write an ``.npz`` holding ``positions``, ``parents``, ``radii`` and ``depth``."""
        try:
            np.savez_compressed(path, **{name: getattr(self, name) for name in ARRAYS})
        except OSError as exc:  # no such folder, no permission, a full disk: the user's path, not a bug
            raise TreeGrowthError(f"cannot write {path}: {exc.strerror or exc}") from None

    @classmethod
    def load(cls, path, max_bytes=None) -> "Skeleton":
        """Read a file written by ``save``; anything else gives a TreeGrowthError naming the file.

        Every array's shape and dtype come from its .npy header and are checked, with the
        total size (at most ``max_bytes``, default: the memory budget), before a byte of data
        is read, so a zip bomb or a header claiming 10^12 rows costs nothing.
        """
        if max_bytes is None:
            from .budget import memory_limit
            max_bytes = memory_limit()
        try:
            arrays = _read_npz(path, max_bytes)
        except TreeGrowthError as exc:
            raise TreeGrowthError(f"{path}: {exc}") from None
        except FileNotFoundError:
            raise TreeGrowthError(f"{path}: no such file") from None
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError, KeyError,
                NotImplementedError, RuntimeError) as exc:  # zipfile: unsupported version / compression, encrypted
            raise TreeGrowthError(f"{path}: not a readable tree_growth skeleton ({type(exc).__name__}: {exc})") from None
        try:
            return cls(*(arrays[name] for name in ARRAYS))
        except TreeGrowthError as exc:
            raise TreeGrowthError(f"{path}: {exc}") from None

    def __repr__(self) -> str:
        return f"Skeleton({len(self)} nodes, {len(self.tips())} tips, max depth {int(self.depth.max())})"


# -- a careful .npz reader -------------------------------------------------------------------
#: the dtypes a skeleton file may hold per array: (allowed kinds, human name)
_FILE_KINDS = {"positions": "iuf", "radii": "iuf", "parents": "iu", "depth": "iu"}


def split_long_segments(skeleton: "Skeleton", factor: float = 3.0, max_pieces: int = 4096) -> "Skeleton":
    """The same tree with every segment longer than ``factor`` x the median segment cut into
    equal collinear pieces, at most ``max_pieces`` each (no radii: assign them after).
    The cap keeps a crown far above the ground for its size (a 2 m crown 1e8 m up) from asking
    for billions of pieces (a MemoryError); a real trunk needs far fewer than the cap.

    A generator may leave one long span, e.g. the fractal's trunk from the ground to the
    crown. The bark's Bézier curves bow such a span toward the next, short, segment's
    direction; cut into pieces, it stays straight and only its last piece bends. Parents
    stay before children: a node's new pieces sit just before it."""
    n = len(skeleton)
    if n < 3:
        return skeleton
    lengths = skeleton.segment_lengths()  # segment k ends at node k + 1
    limit = factor * float(np.median(lengths))
    if not (limit > 0.0) or lengths.max() <= limit:
        return skeleton
    pieces = np.ones(n, np.int64)
    pieces[1:] = np.clip(np.ceil(lengths / limit), 1, max_pieces).astype(np.int64)
    new_index = np.cumsum(pieces) - 1  # where each old node goes
    total = int(new_index[-1]) + 1
    positions = np.empty((total, 3))
    parents = np.empty(total, np.int64)
    positions[new_index] = skeleton.positions
    parents[new_index] = np.arange(total)[new_index] - 1  # the piece just before, or ...
    whole = pieces == 1
    parents[new_index[whole]] = np.where(skeleton.parents[whole] >= 0,
                                         new_index[np.maximum(skeleton.parents[whole], 0)], -1)
    cut = np.flatnonzero(~whole)
    if len(cut):
        owner = np.repeat(cut, pieces[cut] - 1)  # the old node each new piece ends toward
        step = np.arange(len(owner)) - np.repeat(np.cumsum(pieces[cut] - 1) - (pieces[cut] - 1), pieces[cut] - 1) + 1
        slots = new_index[owner] - pieces[owner] + step  # the new pieces' indices, in order
        start = skeleton.positions[skeleton.parents[owner]]
        fraction = (step / pieces[owner])[:, None]
        positions[slots] = start + fraction * (skeleton.positions[owner] - start)
        first = step == 1
        parents[slots[first]] = new_index[skeleton.parents[owner[first]]]
        parents[slots[~first]] = slots[~first] - 1
    return Skeleton(positions, parents)


def _read_member_header(fh, name):
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise TreeGrowthError(f"{name} has an unknown .npy version {version}")
    if dtype.hasobject or dtype.kind not in _FILE_KINDS[name] or dtype.itemsize > 8:
        raise TreeGrowthError(f"{name} must hold {'integers' if name in ('parents', 'depth') else 'numbers'}, "
                              f"not {dtype}")
    want_ndim = 2 if name == "positions" else 1
    if len(shape) != want_ndim or (name == "positions" and shape[1] != 3):
        raise TreeGrowthError(f"{name} has shape {shape}, expected {'(n, 3)' if want_ndim == 2 else '(n,)'}")
    return shape, dtype


def _read_npz(path, max_bytes) -> dict:
    if os.path.exists(path) and not os.path.isfile(path):
        # a folder, a device such as /dev/zero or a pipe: zipfile would read a device forever
        raise TreeGrowthError("not a file (a folder, a device or a pipe)")
    if os.path.isfile(path) and os.path.getsize(path) == 0:
        raise TreeGrowthError("the file is empty")
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: info for info in archive.infolist()}
        missing = [name for name in ARRAYS if f"{name}.npy" not in members]
        if missing:
            raise TreeGrowthError(f"not a tree_growth skeleton (missing {', '.join(missing)})")
        headers = {}
        total = 0
        for name in ARRAYS:
            with archive.open(members[f"{name}.npy"]) as fh:
                shape, dtype = _read_member_header(fh, name)
            rows = shape[0]
            if rows > MAX_NODES:
                raise TreeGrowthError(f"{name} claims {rows:,} rows; a skeleton holds at most {MAX_NODES:,} nodes")
            headers[name] = (shape, dtype)
            # both what the header claims and what the archive says it unpacks to count
            total += max(int(np.prod(shape, dtype=np.int64)) * dtype.itemsize, members[f"{name}.npy"].file_size)
        rows = {headers[name][0][0] for name in ARRAYS}
        if len(rows) != 1:
            raise TreeGrowthError("positions, parents, radii and depth must have one row per node "
                                  f"(got {', '.join(str(headers[n][0][0]) for n in ARRAYS)})")
        if total > max_bytes:
            raise TreeGrowthError(f"it would unpack to {total / 2**20:,.1f} MiB, more than the "
                                  f"{max_bytes / 2**20:,.1f} MiB allowed")
        arrays = {}
        for name in ARRAYS:
            with archive.open(members[f"{name}.npy"]) as fh:
                array = np.lib.format.read_array(fh, allow_pickle=False)
            if array.shape != headers[name][0]:
                raise TreeGrowthError(f"{name} is truncated")
            arrays[name] = array
    return arrays
