"""The tree object's skeleton in "chain layout": one polyline per limb.

A chain starts at the root or at a fork and follows the thickest child at every fork
until it reaches a tip, so a limb is one polyline and becomes one smooth tube. Every
other child of a fork starts a chain of its own whose first vertex is a copy of the
fork node: the copy sits on the parent's centreline, so the child's tube starts inside
the parent's surface and no cap or seam shows.

A thick lateral (``COLLAR_RATIO`` of its fork's radius, ``COLLAR_TWIGS`` twigs thick)
grows out of its parent with a collar instead of meeting it as a plain tube: its chain
starts with three copies, a *lead* (a copy of the node before the fork), the fork, and
the collar's *end* (the fork again). The geometry nodes slide the lead along the parent
to ``LEAD_DEPTH`` parent radii before the fork and the end out along the limb to just
past the parent's surface (``slide``, from the current pose, so a dragged limb keeps its
collar). The three are ``COLLAR_SWELL`` times as wide as the limb (never wider than the
parent's tube at the fork, nor than the parent just past it, so an even fork's two
children leave alike), and the limb eases to its own radius along its first span. The
tube so starts inside the parent, leaves through the fork with the parent's direction
half kept (the curve's automatic handle there), and is wider where it meets the parent,
as a branch collar is. The parent keeps its vertex at such a fork at every level of
detail, so its curve runs through the fork rather than bowing past the limb's start.
A node's own vertex always comes before its copies (the fork lies on an earlier chain).

Everything here is bpy-free: flat arrays in, flat arrays out, numba kernels for the
per-node passes. The Blender side (blender/tree_object.py) moves these arrays in and
out of a mesh with ``foreach_set`` / ``foreach_get``.

Per-vertex arrays the geometry nodes read (besides the position):

* ``radius``: the tube radius, smooth along a chain (a limb never widens toward its tip,
  a fork's step is spread over the neighbouring spans), a lateral chain's copy vertex as
  wide as the child (a collar's copies wider), a tip a point;
* ``slide``: how far the geometry nodes slide a collar's lead (> 0) and end (< 0), 0 elsewhere;
* ``placed``: the points where the geometry nodes put them (the rest pose);
* ``length``: arc length from the root in metres (the bark shader's "along");
* ``bark_v``: length over circumference, accumulated from the root (the UV map's v);
* ``base``: arc length from the root over the root radius on the trunk chain, large
  elsewhere (the trunk flare reads it);
* ``keep``: how much the tube's shape changes if this vertex is left out, in radii
  (a Douglas-Peucker significance; chain ends, copies and a collared fork's parent vertex
  are infinite), so a level of detail is a threshold and straight spans get few rings;
* ``twig``: the square root of the number of tips a node carries, i.e. how many times as
  thick as a twig da Vinci's rule (exponent 2, no taper) makes it; leaves grow where it is
  small (a lead: infinite, it doubles its parent's span).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

#: how thin a twig ends, as a fraction of its last node's radius (a point, not a cap)
TIP_FRACTION = 0.08
#: a lateral chain starts at most this fraction of its parent's local radius wide
START_FRACTION = 0.92
#: a lateral at least this thick (its radius over its fork node's) and this many times as
#: thick as the thinnest twig gets a collar (see the module docstring)
COLLAR_RATIO = 0.3
COLLAR_TWIGS = 2.0
#: the collar: the lateral's radius at the fork over its own, and where its end sits (the
#: parent's radius plus this many of its own radii out from the fork, at most half the span)
COLLAR_SWELL = 1.35
COLLAR_LENGTH = 0.5
#: a collared lateral starts this many parent radii back along its parent (a lead inside it)
COLLAR_LEAD = True
LEAD_DEPTH = 1.0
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

    @functools.cached_property
    def own_start(self) -> np.ndarray:
        """Per chain, its first vertex that is not a copy of a node on another chain."""
        return _own_starts(self.node, self.offsets, int(self.node.max()) + 1)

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


@numba.njit(cache=True, nogil=True, inline="always")
def _collar_copies(h, parents, radii, ratio, min_radius, lead):
    """How many copies of parent nodes lateral chain ``h`` starts with: 1 (the fork) for a
    thin one; a thick one 2 (the fork, then its collar's end), 3 with a lead before them."""
    p = parents[h]
    if radii[h] < ratio * radii[p] or radii[h] < min_radius:
        return 1
    return 3 if lead and p > 0 else 2


@numba.njit(cache=True, nogil=True)
def _layout_kernel(parents, dominant, radii, ratio, min_radius, lead):
    n = parents.shape[0]
    heads = np.empty(n, np.int32)
    chains = 0
    copies = 0
    for i in range(n):
        if i == 0 or dominant[parents[i]] != i:
            heads[chains] = i
            chains += 1
            if i != 0:
                copies += _collar_copies(i, parents, radii, ratio, min_radius, lead)
    offsets = np.empty(chains + 1, np.int32)
    node = np.empty(n + copies, np.int32)
    v = 0
    for c in range(chains):
        h = heads[c]
        offsets[c] = v
        if h != 0:  # a lateral chain starts at copies of its fork node (and of the node before it)
            p = parents[h]
            k = _collar_copies(h, parents, radii, ratio, min_radius, lead)
            if k == 3:
                node[v] = parents[p]
                v += 1
            for _ in range(min(k, 2)):
                node[v] = p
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


@numba.njit(cache=True, nogil=True)
def _own_starts(node, offsets, count):
    """Per chain, its first vertex that is not a copy: a node's own vertex comes before
    its copies (a chain's fork lies on an earlier chain)."""
    chains = offsets.shape[0] - 1
    seen = np.empty(count, np.bool_)
    for i in range(count):
        seen[i] = False
    out = np.empty(chains, np.int64)
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1]
        s = a
        while s < b - 1 and seen[node[s]]:
            s += 1
        out[c] = s
        for v in range(s, b):
            seen[node[v]] = True
    return out


def chain_layout(parents, radii, collars=True) -> ChainLayout:
    """Chains of a tree given by ``parents`` (parents first, root 0) and ``radii``
    (the thickest child continues its parent's chain; the first one on a tie)."""
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    if len(parents) < 2 or len(radii) != len(parents):
        raise ValueError("a chain layout needs at least two nodes and one radius per node")
    ratio = COLLAR_RATIO if collars else np.inf
    node, offsets, edges = _layout_kernel(parents, _dominant_children(parents, radii), radii, ratio,
                                          COLLAR_TWIGS * float(radii.min()), bool(COLLAR_LEAD))
    return ChainLayout(node, offsets, edges)


@numba.njit(cache=True, nogil=True)
def _radius_kernel(node, offsets, own_start, radii, out):
    """Tube radii: own radius, never wider than the vertex before, a 1-2-1 smoothing,
    then lateral starts clamped inside the parent and tips pulled to a point."""
    chains = offsets.shape[0] - 1
    first_vertex = np.empty(radii.shape[0], np.int64)  # each node's own vertex (not a copy)
    for c in range(chains):
        for v in range(own_start[c], offsets[c + 1]):
            first_vertex[node[v]] = v
    for c in range(chains):
        a, b, s = offsets[c], offsets[c + 1], own_start[c]
        for v in range(a, s):  # the copies: as wide as the child's first node, a collar's wider
            out[v] = radii[node[s]] * (COLLAR_SWELL if s - a > 1 else 1.0)
        out[s] = radii[node[s]] if s == a else min(radii[node[s]], out[s - 1])
        for v in range(s + 1, b):
            out[v] = min(radii[node[v]], out[v - 1])
        for _ in range(2):  # spread a fork's step over the spans around it
            first = s if s > a else a + 1
            prev = min(out[first - 1], radii[node[s]])  # a collar's swelling stays its own
            for v in range(first, b - 1):
                here = out[v]
                out[v] = 0.25 * prev + 0.5 * here + 0.25 * out[v + 1]
                prev = here
        out[b - 1] = out[b - 1] * TIP_FRACTION
    last = np.empty(out.shape[0], np.bool_)  # a chain's last vertex
    for v in range(out.shape[0]):
        last[v] = False
    for c in range(chains):
        last[offsets[c + 1] - 1] = True
    for c in range(1, chains):  # inside the parent's tube at the fork
        fork = first_vertex[node[own_start[c] - 1]]
        widest = START_FRACTION * out[fork]
        if own_start[c] - offsets[c] > 1 and not last[fork]:
            # a collar no wider than the parent just past the fork: at an even fork the two
            # children leave alike (a Y), not a fat lateral beside a thin continuation
            widest = min(widest, out[fork + 1])
        for v in range(offsets[c], own_start[c]):
            out[v] = min(out[v], widest)
    return first_vertex


@numba.njit(cache=True, nogil=True)
def _slide_kernel(points, node, offsets, own_start, first_vertex, radius, slide, placed):
    """Where the geometry nodes put a collared lateral's copies (blender/geometry_nodes.py):
    ``slide`` > 0 (its lead) slides from the next vertex toward its own node, that far,
    at most the whole span; < 0 (its collar's end) from its node toward the next vertex,
    -slide far, at most half the span; 0 stays. ``placed``: the points so placed."""
    for v in range(points.shape[0]):
        slide[v] = 0.0
        for k in range(3):
            placed[v, k] = points[v, k]
    for c in range(1, offsets.shape[0] - 1):
        a, s = offsets[c], own_start[c]
        if s - a < 2:
            continue
        parent_radius = radius[first_vertex[node[s - 1]]]
        slide[s - 1] = -(parent_radius + COLLAR_LENGTH * radius[s])
        if s - a == 3:
            slide[a] = LEAD_DEPTH * parent_radius
        for v in range(a, s):
            if slide[v] == 0.0:
                continue
            dx, dy, dz = points[v + 1, 0] - points[v, 0], points[v + 1, 1] - points[v, 1], points[v + 1, 2] - points[v, 2]
            span = np.sqrt(dx * dx + dy * dy + dz * dz)
            if span <= 0.0:
                continue
            if slide[v] > 0.0:  # from the next vertex back toward this one
                t = 1.0 - min(slide[v], span) / span
            else:
                t = min(-slide[v], 0.5 * span) / span
            placed[v, 0] = points[v, 0] + t * dx
            placed[v, 1] = points[v, 1] + t * dy
            placed[v, 2] = points[v, 2] + t * dz


@numba.njit(cache=True, nogil=True)
def _along_kernel(points, node, offsets, first_vertex, tube_radius, root_radius, length, bark_v, base):
    chains = offsets.shape[0] - 1
    two_pi = 2.0 * np.pi
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1]
        if c == 0:
            length[a] = 0.0
            bark_v[a] = 0.0
        else:  # the first copy: where its node is on the parent (a lead: a little along it)
            fork = first_vertex[node[a]]
            d = np.sqrt((points[a, 0] - points[fork, 0]) ** 2 + (points[a, 1] - points[fork, 1]) ** 2
                        + (points[a, 2] - points[fork, 2]) ** 2)
            length[a] = length[fork] + d
            bark_v[a] = bark_v[fork] + d / (two_pi * max(tube_radius[fork], 1e-6))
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
    _radius_kernel(layout.node, layout.offsets, layout.own_start, np.ascontiguousarray(radii, dtype=np.float64), out)
    return out


def significance(points, tube_radius, layout: ChainLayout) -> np.ndarray:
    """Per-vertex Douglas-Peucker significance (see the module docstring); a lateral's
    copies of nodes on its parent are always kept (it bends out of its parent there)."""
    keep = np.empty(layout.vertex_count)
    stack = np.empty((layout.vertex_count + 2, 2), np.int64)
    caps = np.empty(layout.vertex_count + 2)
    _significance_kernel(np.ascontiguousarray(points, dtype=np.float64),
                         np.ascontiguousarray(tube_radius, dtype=np.float64), layout.offsets, keep, stack, caps)
    _keep_copies(layout.node, layout.offsets, layout.own_start, keep)
    return keep


@numba.njit(cache=True, nogil=True)
def _keep_copies(node, offsets, own_start, keep):
    """Copies are always kept, and so is the parent's own vertex of a collared lateral's
    fork: the parent's curve then runs through the fork instead of bowing past it (a
    Bezier span's automatic handles bend it off the straight line the simplification saw)."""
    own = np.empty(node.shape[0], np.int64)
    for c in range(offsets.shape[0] - 1):
        for v in range(own_start[c], offsets[c + 1]):
            own[node[v]] = v
    for c in range(offsets.shape[0] - 1):
        for v in range(offsets[c], own_start[c]):
            keep[v] = ALWAYS
        if own_start[c] - offsets[c] >= 2:
            keep[own[node[own_start[c] - 1]]] = ALWAYS


def chain_attributes(skeleton, layout: ChainLayout) -> dict:
    """Every per-vertex array the tree object stores, for ``skeleton``'s current pose."""
    radii = np.ascontiguousarray(skeleton.radii, dtype=np.float64)
    points = skeleton.positions[layout.node]
    radius = np.empty(layout.vertex_count)
    first_vertex = _radius_kernel(layout.node, layout.offsets, layout.own_start, radii, radius)
    slide = np.empty(layout.vertex_count)
    placed = np.empty((layout.vertex_count, 3))
    _slide_kernel(points, layout.node, layout.offsets, layout.own_start, first_vertex, radius, slide, placed)
    length, bark_v, base = (np.empty(layout.vertex_count) for _ in range(3))
    _along_kernel(placed, layout.node, layout.offsets, first_vertex, radius, max(float(radii[0]), 1e-9),
                  length, bark_v, base)
    twig = twig_measure(skeleton.parents)[layout.node]
    twig[slide > 0.0] = ALWAYS  # a lead doubles its parent's span: no leaves on it
    return {
        "points": points,
        "radius": radius,
        "length": length,
        "bark_v": bark_v,
        "base": base,
        "keep": significance(placed, radius, layout),
        "twig": twig,
        "slide": slide,
        "placed": placed,
    }


def node_positions(vertex_points, vertex_node, count) -> np.ndarray:
    """(count, 3) node positions from per-vertex points (a fork's copies agree with it)."""
    out = np.zeros((count, 3))
    out[vertex_node] = vertex_points
    return out
