"""The tree object's skeleton in "chain layout": one polyline per limb.

A chain starts at the root or at a fork and follows the thickest child at every fork
until it reaches a tip, so a limb is one polyline and becomes one smooth tube. Every
other child of a fork starts a chain of its own whose first vertex is a copy of the
fork node: the copy sits on the parent's centreline, so the child's tube starts inside
the parent's surface and no cap or seam shows.

Everything here is bpy-free: flat arrays in, flat arrays out, numba kernels for the
per-node passes. The Blender side (blender/tree_object.py) moves these arrays in and
out of a mesh with ``foreach_set`` / ``foreach_get``.

Per-vertex arrays the geometry nodes read (besides the position):

* ``radius``: the tube radius, smooth along a chain (a limb never widens toward its tip,
  a fork's step is spread over the neighbouring spans), a lateral chain's copy vertex as
  wide as the child, a tip a point;
* ``length``: arc length from the root in metres (the bark shader's "along");
* ``bark_v``: length over circumference, accumulated from the root (the UV map's v);
* ``base``: arc length from the root over the root radius on the trunk chain, large
  elsewhere (the trunk flare reads it);
* ``keep``: how much the tube's shape changes if this vertex is left out, in radii
  (a Douglas-Peucker significance; chain ends are infinite), so a level of detail is a
  threshold and straight spans get few rings;
* ``twig``: the square root of the number of tips a node carries, i.e. how many times as
  thick as a twig da Vinci's rule (exponent 2, no taper) makes it; leaves grow where it is small.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: how thin a twig ends, as a fraction of its last node's radius (a point, not a cap)
TIP_FRACTION = 0.08
#: a lateral chain starts at most this fraction of its parent's local radius wide
START_FRACTION = 0.92
#: most curve segments a trunk span gets for the flare's shape (blender/tree_object.py)
TRUNK_MAX_RESOLUTION = 24
#: "infinitely" significant (chain ends) and "far from the base" markers
ALWAYS = 1.0e9


@dataclass(frozen=True)
class ChainLayout:
    """``node[v]``: the Skeleton node vertex ``v`` stands for; chain ``c`` is vertices
    ``offsets[c]:offsets[c+1]``; ``edges`` join consecutive vertices of a chain."""
    node: np.ndarray
    offsets: np.ndarray
    edges: np.ndarray

    @property
    def vertex_count(self) -> int:
        return len(self.node)

    @property
    def chain_count(self) -> int:
        return len(self.offsets) - 1


@numba.njit(cache=True, nogil=True)
def _dominant_children(parents, radii):
    n = parents.shape[0]
    dominant = np.full(n, -1, np.int32)
    for i in range(1, n):
        p = parents[i]
        d = dominant[p]
        if d < 0 or radii[i] > radii[d]:
            dominant[p] = i
    return dominant


@numba.njit(cache=True, nogil=True)
def _layout_kernel(parents, dominant):
    n = parents.shape[0]
    heads = np.empty(n, np.int32)
    chains = 0
    for i in range(n):
        if i == 0 or dominant[parents[i]] != i:
            heads[chains] = i
            chains += 1
    offsets = np.empty(chains + 1, np.int32)
    node = np.empty(n + chains - 1, np.int32)
    v = 0
    for c in range(chains):
        h = heads[c]
        offsets[c] = v
        if h != 0:  # a lateral chain starts at a copy of its fork node
            node[v] = parents[h]
            v += 1
        while h >= 0:
            node[v] = h
            v += 1
            h = dominant[h]
    offsets[chains] = v
    edges = np.empty((v - chains, 2), np.int32)
    e = 0
    for c in range(chains):
        for k in range(offsets[c], offsets[c + 1] - 1):
            edges[e, 0] = k
            edges[e, 1] = k + 1
            e += 1
    return node, offsets, edges


def chain_layout(parents, radii) -> ChainLayout:
    """Chains of a tree given by ``parents`` (parents first, root 0) and ``radii``
    (the thickest child continues its parent's chain; the first one on a tie)."""
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    if len(parents) < 2 or len(radii) != len(parents):
        raise ValueError("a chain layout needs at least two nodes and one radius per node")
    node, offsets, edges = _layout_kernel(parents, _dominant_children(parents, radii))
    return ChainLayout(node, offsets, edges)


@numba.njit(cache=True, nogil=True)
def _radius_kernel(node, offsets, radii, out):
    """Tube radii: own radius, never wider than the vertex before, a 1-2-1 smoothing,
    then lateral starts clamped inside the parent and tips pulled to a point."""
    chains = offsets.shape[0] - 1
    first_vertex = np.full(radii.shape[0], -1, np.int64)  # each node's own vertex (not a copy)
    for c in range(chains):
        start = offsets[c] + (1 if c > 0 else 0)
        for v in range(start, offsets[c + 1]):
            first_vertex[node[v]] = v
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1]
        if c > 0:  # the copy of the fork node: as wide as the child's first node
            out[a] = radii[node[a + 1]]
        else:
            out[a] = radii[node[a]]
        for v in range(a + 1, b):
            out[v] = min(radii[node[v]], out[v - 1])
        for _ in range(2):  # spread a fork's step over the spans around it
            prev = out[a]
            for v in range(a + 1, b - 1):
                here = out[v]
                out[v] = 0.25 * prev + 0.5 * here + 0.25 * out[v + 1]
                prev = here
        out[b - 1] = out[b - 1] * TIP_FRACTION
    for c in range(1, chains):
        a = offsets[c]
        parent_vertex = first_vertex[node[a]]
        out[a] = min(out[a], START_FRACTION * out[parent_vertex])
    return first_vertex


@numba.njit(cache=True, nogil=True)
def _along_kernel(points, node, offsets, first_vertex, tube_radius, root_radius, length, bark_v, base):
    chains = offsets.shape[0] - 1
    two_pi = 2.0 * np.pi
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1]
        if c == 0:
            length[a] = 0.0
            bark_v[a] = 0.0
        else:
            fork = first_vertex[node[a]]
            length[a] = length[fork]
            bark_v[a] = bark_v[fork]
        base[a] = 0.0 if c == 0 else ALWAYS
        for v in range(a + 1, b):
            d = np.sqrt((points[v, 0] - points[v - 1, 0]) ** 2 + (points[v, 1] - points[v - 1, 1]) ** 2
                        + (points[v, 2] - points[v - 1, 2]) ** 2)
            length[v] = length[v - 1] + d
            mean_r = 0.5 * (tube_radius[v] + tube_radius[v - 1])
            circumference = two_pi * max(mean_r, 1e-6)
            bark_v[v] = bark_v[v - 1] + d / circumference
            base[v] = (length[v] / root_radius) if c == 0 else ALWAYS


@numba.njit(cache=True, nogil=True)
def _significance_kernel(points, radius, offsets, keep, stack, caps):
    """Douglas-Peucker per chain: a vertex's value is the deviation (in local radii, plus
    the radius' own deviation) at which the recursion picked it; ends are ALWAYS."""
    chains = offsets.shape[0] - 1
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1] - 1
        keep[a] = ALWAYS
        keep[b] = ALWAYS
        top = 0
        stack[top, 0], stack[top, 1], caps[top] = a, b, ALWAYS
        top += 1
        while top > 0:
            top -= 1
            i, j, cap = stack[top, 0], stack[top, 1], caps[top]
            if j - i < 2:
                continue
            ax, ay, az = points[i, 0], points[i, 1], points[i, 2]
            dx, dy, dz = points[j, 0] - ax, points[j, 1] - ay, points[j, 2] - az
            dd = dx * dx + dy * dy + dz * dz
            best, best_k = -1.0, i + 1
            for k in range(i + 1, j):
                px, py, pz = points[k, 0] - ax, points[k, 1] - ay, points[k, 2] - az
                t = (px * dx + py * dy + pz * dz) / dd if dd > 0.0 else 0.0
                t = min(max(t, 0.0), 1.0)
                ex, ey, ez = px - t * dx, py - t * dy, pz - t * dz
                r = max(radius[k], 1e-9)
                r_line = radius[i] + t * (radius[j] - radius[i])
                dev = np.sqrt(ex * ex + ey * ey + ez * ez) / r + 2.0 * abs(radius[k] - r_line) / r
                if dev > best:
                    best, best_k = dev, k
            value = min(best, cap)  # never above the vertex that split the span: levels nest
            keep[best_k] = value
            stack[top, 0], stack[top, 1], caps[top] = i, best_k, value
            top += 1
            stack[top, 0], stack[top, 1], caps[top] = best_k, j, value
            top += 1


@numba.njit(cache=True, nogil=True)
def _tips_carried(parents, out):
    n = parents.shape[0]
    out[:] = 0.0
    for i in range(n - 1, 0, -1):  # children come after their parents
        if out[i] == 0.0:
            out[i] = 1.0  # nothing below: a tip
        out[parents[i]] += out[i]
    if out[0] == 0.0:
        out[0] = 1.0


def twig_measure(parents) -> np.ndarray:
    """sqrt(tips carried) per node (1 at a tip)."""
    out = np.empty(len(parents))
    _tips_carried(np.ascontiguousarray(parents, dtype=np.int32), out)
    return np.sqrt(out)


def tube_radii(layout: ChainLayout, radii) -> np.ndarray:
    out = np.empty(layout.vertex_count)
    _radius_kernel(layout.node, layout.offsets, np.ascontiguousarray(radii, dtype=np.float64), out)
    return out


def significance(points, tube_radius, layout: ChainLayout) -> np.ndarray:
    """Per-vertex Douglas-Peucker significance (see the module docstring)."""
    keep = np.empty(layout.vertex_count)
    stack = np.empty((layout.vertex_count + 2, 2), np.int64)
    caps = np.empty(layout.vertex_count + 2)
    _significance_kernel(np.ascontiguousarray(points, dtype=np.float64),
                         np.ascontiguousarray(tube_radius, dtype=np.float64), layout.offsets, keep, stack, caps)
    return keep


def chain_attributes(skeleton, layout: ChainLayout) -> dict:
    """Every per-vertex array the tree object stores, for ``skeleton``'s current pose."""
    radii = np.ascontiguousarray(skeleton.radii, dtype=np.float64)
    points = skeleton.positions[layout.node]
    radius = np.empty(layout.vertex_count)
    first_vertex = _radius_kernel(layout.node, layout.offsets, radii, radius)
    length, bark_v, base = (np.empty(layout.vertex_count) for _ in range(3))
    _along_kernel(points, layout.node, layout.offsets, first_vertex, radius, max(float(radii[0]), 1e-9),
                  length, bark_v, base)
    return {
        "points": points,
        "radius": radius,
        "length": length,
        "bark_v": bark_v,
        "base": base,
        "keep": significance(points, radius, layout),
        "twig": twig_measure(skeleton.parents)[layout.node],
    }


def node_positions(vertex_points, vertex_node, count) -> np.ndarray:
    """(count, 3) node positions from per-vertex points (a fork's copies agree with it)."""
    out = np.zeros((count, 3))
    out[vertex_node] = vertex_points
    return out
