"""Skeleton: a tree as a structure of arrays, one row a node.

A branch is the segment from a node's parent to the node. Parents are stored before
their children, so a forward loop is a root-to-tip pass and a backward loop a
tip-to-root pass; no per-node Python objects anywhere.
"""
from __future__ import annotations

import numba
import numpy as np

ARRAYS = ("positions", "parents", "radii", "depth")


@numba.njit(cache=True, nogil=True)
def _children_csr(parents):
    n = parents.shape[0]
    counts = np.zeros(n + 1, np.int32)
    for i in range(n):
        p = parents[i]
        if p >= 0:
            counts[p + 1] += 1
    for i in range(n):
        counts[i + 1] += counts[i]
    start = counts.copy()
    fill = counts[:-1].copy()
    index = np.empty(max(n - 1, 0), np.int32)
    for i in range(n):
        p = parents[i]
        if p >= 0:
            index[fill[p]] = i
            fill[p] += 1
    return start, index


@numba.njit(cache=True, nogil=True)
def _depth_from_parents(parents):
    n = parents.shape[0]
    depth = np.zeros(n, np.int32)
    for i in range(1, n):
        depth[i] = depth[parents[i]] + 1
    return depth


class Skeleton:
    """``positions (n,3) float64``, ``parents (n,) int32`` (-1 for the root, node 0),
    ``radii (n,) float64`` and ``depth (n,) int32`` (root 0)."""

    __slots__ = ("positions", "parents", "radii", "depth", "_csr")

    def __init__(self, positions, parents, radii=None, depth=None, validate=True):
        self.positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
        self.parents = np.ascontiguousarray(parents, dtype=np.int32).reshape(-1)
        n = len(self.positions)
        self.radii = (np.zeros(n) if radii is None else np.ascontiguousarray(radii, dtype=np.float64).reshape(-1))
        self.depth = (_depth_from_parents(self.parents) if depth is None and n
                      else np.ascontiguousarray(depth if depth is not None else [], dtype=np.int32).reshape(-1))
        self._csr = None
        if validate:
            self.validate()

    def validate(self) -> None:
        n = len(self.positions)
        if n == 0:
            raise ValueError("a skeleton needs at least the root node")
        if len(self.parents) != n or len(self.radii) != n or len(self.depth) != n:
            raise ValueError("positions, parents, radii and depth must have one row per node")
        if self.parents[0] != -1:
            raise ValueError("node 0 must be the root (parent -1)")
        rest = self.parents[1:]
        if np.any(rest < 0) or np.any(rest >= np.arange(1, n)):
            raise ValueError("every parent must be stored before its child, and only the root has none")
        if not np.all(np.isfinite(self.positions)):
            raise ValueError("positions must be finite")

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
        np.savez_compressed(path, **{name: getattr(self, name) for name in ARRAYS})

    @classmethod
    def load(cls, path) -> "Skeleton":
        with np.load(path) as data:
            missing = [name for name in ARRAYS if name not in data]
            if missing:
                raise ValueError(f"{path}: not a tree_growth skeleton (missing {', '.join(missing)})")
            return cls(*(data[name] for name in ARRAYS))

    def __repr__(self) -> str:
        return f"Skeleton({len(self)} nodes, {len(self.tips())} tips, max depth {int(self.depth.max())})"
