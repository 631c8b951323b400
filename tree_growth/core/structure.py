"""Measures of a tree's structure: what a tree artist looks at, as numbers tests can assert.

- ``limb_through_limb``: the share of thick branch length whose tube passes through another
  thick limb's tube (tangles; a natural tree has none away from its forks).
- ``inside_fraction``: the length-weighted share of the crown's branches that lies inside it.
- ``crown_fill``: the share of the crown (coarse cells) that has branches near it (die-out).
- ``trunk_taper``: the trunk's radius at the ground over its radius at the first fork;
  ``trunk_lean``: how far the trunk's chord to its first fork leans from the vertical.
- ``fork_angles``: the angle each lateral leaves its parent at, per fork (or its chord's angle
  over its first few segments).
- ``stem_kink`` / ``stem_waviness``: the sharpest turn of the stem (the trunk and the leader it
  goes on in) and how far it strays from its chord.
- ``coil_fraction``: the share of branch length that has turned back on its own limb.
- ``limb_swing``: the largest turn, seen from above, of a thick limb's heading as it rises (limbs
  that hook round, swing back across the crown or twine round each other).

Both are lengths, not node counts: cutting a segment into collinear pieces (as the pipeline
does with long spans) changes neither.
- ``chain_zigzag``: the share of the bark's chains' nodes turning more than 45 degrees (limbs
  that zig-zag by the branching angle).
- ``trunk_fork``: the first fork's node and child count; ``limb_origins``: where the first-order
  limbs leave the trunk.

``measure(volume, skeleton)`` gathers them into one dict. Numpy and numba only.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .volume import VoxelGrid, block_any


# -- limb through limb -----------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def lowest_common(a, b, parents, depth):
    """The lowest common ancestor of nodes a and b (one of them when it is the other's ancestor)."""
    x, y = a, b
    while depth[x] > depth[y]:
        x = parents[x]
    while depth[y] > depth[x]:
        y = parents[y]
    while x != y:
        x = parents[x]
        y = parents[y]
    return x


@numba.njit(cache=True, nogil=True)
def closest_on_segment(px, py, pz, ax, ay, az, bx, by, bz, t0, t1):
    """Parameter t in t0..t1 of the point of segment a-b (a + t (b - a)) closest to p."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    uu = ux * ux + uy * uy + uz * uz
    t = t0
    if uu > 1e-300:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / uu
        t = min(max(t, t0), t1)
    return t


@numba.njit(cache=True, nogil=True)
def _point_segment_gap(px, py, pz, ax, ay, az, bx, by, bz, t0, t1):
    """Closest distance from point p to the part t0..t1 of the segment a-b (a + t (b - a))."""
    t = closest_on_segment(px, py, pz, ax, ay, az, bx, by, bz, t0, t1)
    dx, dy, dz = ax + t * (bx - ax) - px, ay + t * (by - ay) - py, az + t * (bz - az) - pz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, nogil=True)
def far_along(a, b, top, arc, far, from_root, pb, lb):
    """(t0, t1): the part of segment b (parent pb, length lb) whose path along the tree to the point
    of a at arc length ``arc`` is longer than ``far``; ``top`` is their lowest common ancestor.
    The path is linear in t. Empty when t0 > t1."""
    if top == a:  # a lies on the way from the root to b
        t0, t1 = (arc + far - from_root[pb]) / lb, 1.0
    elif top == b:  # b lies on the way from the root to a
        t0, t1 = 0.0, (arc - far - from_root[pb]) / lb
    else:
        t0, t1 = (2.0 * from_root[top] + far - arc - from_root[pb]) / lb, 1.0
    return max(t0, 0.0), min(t1, 1.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _sample_base(start_arc, spacing):
    """Index of the first sample (arc (j + 0.5) x spacing) past ``start_arc``."""
    return math.floor(start_arc / spacing - 0.5) + 1


@numba.njit(cache=True, nogil=True)
def _samples_through(thick, first, positions, parents, depth, radii, from_root, spacing, overlap, fork_margin,
                     hit):
    """Marks the samples of the thick segments that lie inside another thick segment's tube.

    Thick segment thick[k] (parent -> node) carries samples first[k] .. first[k + 1] - 1, at
    the arc lengths (j + 0.5) x ``spacing`` from the root that fall on it. Sample p of segment
    a is hit when some point q of another thick segment b lies closer than ``overlap`` x
    (r_a + r_b) while the path along the tree from p to q is longer than ``fork_margin`` x
    (r_a + r_b): the two tubes run into each other away from the fork joining them. Samples
    sit at fixed arc lengths and the test is exact on b's line, so cutting a segment into
    collinear pieces changes nothing."""
    m = thick.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for k in range(m):
        i = thick[k]
        for c in range(3):
            lo[k, c] = min(positions[i, c], positions[parents[i], c]) - radii[i]
            hi[k, c] = max(positions[i, c], positions[parents[i], c]) + radii[i]
    for u in range(m):
        for v in range(m):
            if u == v or first[u + 1] == first[u]:
                continue
            apart = False
            for c in range(3):
                if lo[u, c] > hi[v, c] or lo[v, c] > hi[u, c]:
                    apart = True
                    break
            if apart:
                continue
            a, b = thick[u], thick[v]
            pa, pb = parents[a], parents[b]
            la = from_root[a] - from_root[pa]
            lb = from_root[b] - from_root[pb]
            if lb <= 0.0:
                continue
            reach = radii[a] + radii[b]
            near, far = overlap * reach, fork_margin * reach
            top = lowest_common(a, b, parents, depth)
            base = _sample_base(from_root[pa], spacing)
            for j in range(first[u], first[u + 1]):
                if hit[j]:
                    continue
                arc = (j - first[u] + base + 0.5) * spacing
                s = (arc - from_root[pa]) / la
                px = positions[pa, 0] + s * (positions[a, 0] - positions[pa, 0])
                py = positions[pa, 1] + s * (positions[a, 1] - positions[pa, 1])
                pz = positions[pa, 2] + s * (positions[a, 2] - positions[pa, 2])
                t0, t1 = far_along(a, b, top, arc, far, from_root, pb, lb)  # b's part farther than `far`
                if t0 > t1:
                    continue
                if _point_segment_gap(px, py, pz, positions[pb, 0], positions[pb, 1], positions[pb, 2],
                                      positions[b, 0], positions[b, 1], positions[b, 2], t0, t1) < near:
                    hit[j] = True


def distance_from_root(skeleton) -> np.ndarray:
    """Length along the tree from the root to every node."""
    lengths = np.concatenate([[0.0], skeleton.segment_lengths()])
    out = np.zeros(len(skeleton))
    _accumulate(skeleton.parents, lengths, out)
    return out


@numba.njit(cache=True, nogil=True)
def _accumulate(parents, lengths, out):
    for i in range(1, parents.shape[0]):
        out[i] = out[parents[i]] + lengths[i]


def thick_segments(skeleton, thick=0.2) -> np.ndarray:
    """Nodes whose segment (parent -> node) is at least ``thick`` x the trunk's base radius."""
    nodes = np.arange(1, len(skeleton))
    return nodes[skeleton.radii[1:] >= thick * skeleton.radii[0]].astype(np.int64)


def limb_through_limb(skeleton, thick=0.2, overlap=0.8, fork_margin=3.0) -> float:
    """Share of the thick branch length (segments of radius >= ``thick`` x the trunk's base)
    whose tube passes through another thick segment's tube away from the fork joining them
    (closer than ``overlap`` x the two radii, more than ``fork_margin`` x them apart along the
    tree). Measured on samples at fixed arc lengths from the root, a quarter of the base radius
    apart, so it is a share of length: collinear nodes added along a branch change nothing.
    0 for a clean tree."""
    nodes = thick_segments(skeleton, thick)
    if len(nodes) < 2:
        return 0.0
    from_root = distance_from_root(skeleton)
    parents = skeleton.parents.astype(np.int64)
    start, end = from_root[parents[nodes]], from_root[nodes]
    spacing = max(0.25 * float(skeleton.radii[0]), float((end - start).sum()) / 20_000.0)
    if not spacing > 0.0:
        return 0.0
    counts = np.floor(end / spacing - 0.5) - np.floor(start / spacing - 0.5)
    first = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if first[-1] == 0:
        return 0.0
    hit = np.zeros(int(first[-1]), np.bool_)
    _samples_through(nodes, first, skeleton.positions, parents, skeleton.depth.astype(np.int64), skeleton.radii,
                     from_root, spacing, float(overlap), float(fork_margin), hit)
    return float(hit.mean())


# -- crown ---------------------------------------------------------------------------------
def _segment_samples(skeleton, samples):
    a, b = skeleton.positions[skeleton.parents[1:]], skeleton.positions[1:]
    t = (np.arange(samples) + 0.5) / samples
    q = (a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]).reshape(-1, 3)
    w = np.repeat(np.linalg.norm(b - a, axis=1), samples)
    return q, w


def inside_fraction(volume, skeleton, samples=8) -> float:
    """Length-weighted share of the branches above the crown's bottom that lies inside the crown."""
    bottom = volume.occupied_bounds()[0][2]
    q, w = _segment_samples(skeleton, samples)
    crown = q[:, 2] >= bottom
    if not crown.any() or w[crown].sum() == 0:
        return 0.0
    return float((w[crown] * volume.contains(q[crown])).sum() / w[crown].sum())


def crown_fill(volume, skeleton, resolution=24) -> float:
    """Share of the coarse inside cells whose centre has a node within two coarse cells, a coarse
    cell being about 1/resolution of the crown's largest side."""
    coarse = _crown_blocks(volume, resolution)
    h = coarse.voxel_size
    own = np.floor((skeleton.positions - coarse.origin) / h).astype(np.int64)
    offsets = np.stack(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cells = (own[:, None, :] + offsets[None]).reshape(-1, 3)
    centers = coarse.origin + (cells + 0.5) * h
    close = ((centers - np.repeat(skeleton.positions, len(offsets), axis=0)) ** 2).sum(1) <= (2 * h) ** 2
    cells = cells[close]
    cells = cells[np.all((cells >= 0) & (cells < coarse.shape), axis=1)]
    near = np.zeros(coarse.shape, bool)
    near[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return float(near[coarse.occupancy].mean())


def _crown_blocks(volume, resolution):
    """The crown's inside cells grouped into blocks about 1/resolution of the crown's largest
    side, counted from the crown's own corner: the same crown gets the same blocks however much
    empty grid lies round it. (Blocks from the grid's side, ceil(side / 32), gave a 96-cell grid
    3-cell blocks and a 97-cell one 4-cell blocks: ~0.1 of fill apart for one tree. 24 across
    the crown gives the blocks most of our figures were measured with: 4 cells at detail 96,
    5 at 128.)"""
    occupied = np.nonzero(volume.occupancy.any(axis=(1, 2)))[0], np.nonzero(
        volume.occupancy.any(axis=(0, 2)))[0], np.nonzero(volume.occupancy.any(axis=(0, 1)))[0]
    if any(len(o) == 0 for o in occupied):
        return volume.downsample(resolution)
    low = np.array([o[0] for o in occupied])
    high = np.array([o[-1] + 1 for o in occupied])
    f = max(1, int(round((high - low).max() / resolution)))
    crop = volume.occupancy[low[0]:high[0], low[1]:high[1], low[2]:high[2]]
    origin = np.asarray(volume.origin, dtype=np.float64) + low * volume.voxel_size
    return VoxelGrid(block_any(crop, f), origin, volume.voxel_size * f)


# -- bare parts: a handle, an ear, a spout no branch reaches ---------------------------------------
#: how far from wood a crown cell may lie, as shares of the crown's largest side: a narrow part (a
#: handle 15 cm thick on a 3 m crown) needs wood within its own thickness, never less than NEAREST;
#: the body's deep inside may have gaps up to FARTHEST (40 cm on a 3 m crown) between its limbs
BARE_NEAREST, BARE_FARTHEST = 1.0 / 20.0, 1.0 / 7.5


@numba.njit(cache=True, nogil=True)
def _squared_distance_along_last_axis(grid):
    """In place: every line of ``grid`` along its last axis becomes the lower envelope of the
    parabolas (q - p)^2 + grid[p] (Felzenszwalb and Huttenlocher's 1-D pass; inf marks no feature).
    Three passes, one per axis, give the exact squared Euclidean distance in cells."""
    a, b, n = grid.shape
    f = np.empty(n)
    v = np.empty(n, np.int64)
    z = np.empty(n + 1)
    for i in range(a):
        for j in range(b):
            k = -1
            for q in range(n):
                f[q] = grid[i, j, q]
                if f[q] == math.inf:
                    continue
                s = -math.inf
                while k >= 0:
                    p = v[k]
                    s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
                    if s > z[k]:
                        break
                    k -= 1
                if k < 0:
                    s = -math.inf
                k += 1
                v[k] = q
                z[k] = s
                z[k + 1] = math.inf
            if k < 0:
                continue  # no feature on this line: it stays inf
            k = 0
            for q in range(n):
                while z[k + 1] < q:
                    k += 1
                d = q - v[k]
                grid[i, j, q] = d * d + f[v[k]]


def squared_distance_to(features) -> np.ndarray:
    """Squared Euclidean distance, in cells, from every cell to the nearest True cell of the 3-D
    boolean ``features`` (inf when there is none)."""
    grid = np.where(features, 0.0, math.inf)
    for axis in range(3):
        line = np.ascontiguousarray(np.moveaxis(grid, axis, -1))
        _squared_distance_along_last_axis(line)
        grid = np.moveaxis(line, -1, axis)
    return np.ascontiguousarray(grid)


@numba.njit(cache=True, nogil=True)
def _label_parts(mask):
    """Face-connected parts of the True cells of the 3-D boolean ``mask``: (labels, sizes), labels
    -1 outside the mask."""
    a, b, c = mask.shape
    flat = mask.ravel()
    labels = np.empty(flat.shape[0], np.int64)
    for i in range(flat.shape[0]):
        labels[i] = -1
    stack = np.empty(flat.shape[0], np.int64)
    sizes = np.empty(flat.shape[0], np.int64)
    parts = 0
    for seed in range(flat.shape[0]):
        if not flat[seed] or labels[seed] >= 0:
            continue
        labels[seed] = parts
        top, size = 1, 0
        stack[0] = seed
        while top > 0:
            top -= 1
            cell = stack[top]
            size += 1
            x, rest = cell // (b * c), cell % (b * c)
            y, zz = rest // c, rest % c
            for axis in range(3):
                for step in (-1, 1):
                    nx, ny, nz = x + step * (axis == 0), y + step * (axis == 1), zz + step * (axis == 2)
                    if nx < 0 or ny < 0 or nz < 0 or nx >= a or ny >= b or nz >= c:
                        continue
                    other = (nx * b + ny) * c + nz
                    if flat[other] and labels[other] < 0:
                        labels[other] = parts
                        stack[top] = other
                        top += 1
        sizes[parts] = size
        parts += 1
    return labels.reshape(mask.shape), sizes[:parts]


def _crown_crop(volume, pad):
    """The crown's inside cells cut to their bounds with ``pad`` empty cells round them, and the
    crop's origin."""
    occ = volume.occupancy
    low = np.array([np.nonzero(occ.any(axis=tuple(k for k in range(3) if k != a)))[0][0] for a in range(3)])
    high = np.array([np.nonzero(occ.any(axis=tuple(k for k in range(3) if k != a)))[0][-1] + 1 for a in range(3)])
    crop = np.pad(occ[low[0]:high[0], low[1]:high[1], low[2]:high[2]], pad)
    return crop, volume.origin + (low - pad) * volume.voxel_size


def wood_cells(skeleton, shape, origin, h):
    """The cells of a grid (``shape``, ``origin``, cell ``h``) that a branch's centre line crosses,
    sampled every half cell along every segment."""
    if len(skeleton) < 2:
        return segment_cells(skeleton.positions, skeleton.positions, shape, origin, h)
    return segment_cells(skeleton.positions[skeleton.parents[1:]], skeleton.positions[1:], shape, origin, h)


def segment_cells(a, b, shape, origin, h):
    """The cells of a grid (``shape``, ``origin``, cell ``h``) that the segments a[k]-b[k] cross,
    sampled every half cell along each."""
    wood = np.zeros(shape, bool)
    if len(a) == 0:
        return wood
    steps = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / (0.5 * h))).astype(np.int64)
    first, last = _samples_in_box(a, b, steps, origin - h, origin + (np.asarray(shape) + 1) * h)
    count = np.maximum(last - first + 1, 0)
    segment = np.repeat(np.arange(len(a)), count)
    k = np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    t = k / np.repeat(steps, count)
    points = a[segment] + (b - a)[segment] * t[:, None]
    cells = np.floor((points - origin) / h).astype(np.int64)
    cells = cells[np.all((cells >= 0) & (cells < shape), axis=1)]
    wood[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return wood


def _samples_in_box(a, b, steps, low, high):
    """Per segment a-b sampled at t = k / steps (k = 0..steps): the first and last k whose samples can
    lie in the box ``low``..``high`` (a trunk 1 km long under a crown far above the ground is not
    sampled every half cell of its length; the samples kept are the ones sampled before)."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t_low, t_high = (low - a) / d, (high - a) / d
    enter = np.where(d != 0, np.minimum(t_low, t_high), np.where((a >= low) & (a <= high), -np.inf, np.inf))
    leave = np.where(d != 0, np.maximum(t_low, t_high), np.where((a >= low) & (a <= high), np.inf, -np.inf))
    t0, t1 = np.clip(enter.max(axis=1), 0.0, 1.0), np.clip(leave.min(axis=1), 0.0, 1.0)
    first = np.floor(t0 * steps).astype(np.int64)
    last = np.minimum(np.ceil(t1 * steps).astype(np.int64), steps)
    return first, np.where(enter.max(axis=1) <= leave.min(axis=1), last, first - 1)


def _allowed_gap(inside, size_cells, levels=5, to_outside=None):
    """Per cell, how far from wood it may lie (cells): twice the radius of the largest ball inside
    the crown that holds the cell (its part's thickness), between BARE_NEAREST and BARE_FARTHEST
    of the crown's size. The ball radii are ``levels`` steps from the one to the other; a cell in
    a ball of a step is in the opening of the crown by that ball (erode, then dilate).
    ``to_outside``: the squared distances to the outside when they are known."""
    if to_outside is None:
        to_outside = squared_distance_to(~inside)
    allowed = np.full(inside.shape, BARE_NEAREST * size_cells)
    for radius in np.geomspace(BARE_NEAREST, BARE_FARTHEST, levels) * size_cells / 2.0:
        core = to_outside >= radius * radius
        if not core.any():
            break
        allowed[squared_distance_to(core) <= radius * radius] = 2.0 * radius
    return allowed


#: the finest detail the bare-part measure works at (cells across the crown): a crown of detail 512
#: would need some 2 GB of distances; at 128 a narrow part 1/20 of the crown is still 6 cells thick
BARE_DETAIL = 128


def _at_most(volume, detail):
    """The crown in blocks (a block is inside when any of its cells is) so that it is at most
    ``detail`` cells across; the crown itself when it already is."""
    lo, hi = volume.occupied_bounds()
    f = int(math.ceil(round(float((hi - lo).max()) / volume.voxel_size) / detail))
    if f <= 1:
        return volume
    return VoxelGrid(block_any(volume.occupancy, f), volume.origin, volume.voxel_size * f)


def bare_parts(volume, skeleton):
    """(labels, sizes, inside, origin) of the crown's bare parts: connected inside cells farther from
    every branch than their part's thickness allows (see ``_allowed_gap``), on the crown's own cells
    (in blocks when it is more than BARE_DETAIL across) cropped with a margin (``labels`` -1
    elsewhere) whose lower corner is ``origin``."""
    if volume.is_empty():
        return np.full((1, 1, 1), -1), np.zeros(0, np.int64), np.zeros((1, 1, 1), bool), volume.origin
    frame = bare_frame(volume)
    labels, sizes = bare_labels(frame, skeleton)
    return labels, sizes, frame.inside, frame.origin


class BareFrame(NamedTuple):
    """What the bare-part measure needs of a crown alone (core/reach.py keeps it for its rounds)."""
    inside: np.ndarray  # the crown's cells, cropped with a margin
    origin: np.ndarray  # the crop's lower corner
    h: float  # its cells' side
    to_outside: np.ndarray  # squared distance (cells) from each cell to the crown's outside
    allowed: np.ndarray  # squared distance (cells) each cell may lie from wood


def bare_frame(volume, detail=BARE_DETAIL) -> BareFrame:
    """The crown (in blocks when it is more than ``detail`` across) as ``bare_labels`` reads it."""
    volume = _at_most(volume, detail)
    lo, hi = volume.occupied_bounds()
    size_cells = float((hi - lo).max()) / volume.voxel_size
    inside, origin = _crown_crop(volume, int(math.ceil(BARE_FARTHEST * size_cells)) + 1)
    to_outside = squared_distance_to(~inside)
    allowed = _allowed_gap(inside, size_cells, to_outside=to_outside)
    return BareFrame(inside, origin, float(volume.voxel_size), to_outside, allowed * allowed)


def bare_labels(frame: BareFrame, skeleton):
    """(labels, sizes) of the bare parts of ``frame``'s crown for this tree."""
    wood = wood_cells(skeleton, frame.inside.shape, frame.origin, frame.h)
    gap = squared_distance_to(wood)
    return _label_parts(frame.inside & (gap > frame.allowed))


def largest_bare_part(volume, skeleton) -> float:
    """Share of the crown's cells in its largest bare part: a connected part no branch comes near,
    near meaning within the part's own thickness (a handle 15 cm thick needs wood within 15 cm;
    never less than 1/20 of the crown's largest side) and within 1/7.5 of the crown's side deep in
    its body. 0 when every part of the crown has wood; a filled crown reads under 0.001, a bare
    teapot handle or Suzanne's bare ear 0.003-0.012 (parts9's figures, /work/coord/msg_parts9.md)."""
    _, sizes, inside, _ = bare_parts(volume, skeleton)
    return float(sizes.max() / inside.sum()) if len(sizes) else 0.0


# -- trunk and forks --------------------------------------------------------------------------
def trunk_fork(skeleton) -> tuple[int, int]:
    """(node, child count) of the first fork up the trunk from the root (the last node, 1 when
    the tree never forks)."""
    counts = skeleton.child_counts()
    start, index = skeleton.children()
    node = 0
    while counts[node] == 1:
        node = int(index[start[node]])
    return node, int(counts[node])


def trunk_taper(skeleton) -> float:
    """The trunk's radius at the ground over its radius just below the first fork."""
    fork, _ = trunk_fork(skeleton)
    return float(skeleton.radii[0] / skeleton.radii[fork]) if skeleton.radii[fork] > 0 else float("inf")


def trunk_lean(skeleton) -> float:
    """Degrees from the vertical of the trunk's chord, root to first fork (0: it stands straight)."""
    fork, _ = trunk_fork(skeleton)
    d = skeleton.positions[fork] - skeleton.positions[0]
    norm = float(np.linalg.norm(d))
    return float(np.degrees(np.arccos(min(max(d[2] / norm, -1.0), 1.0)))) if norm > 0 else 0.0


def _unit(v):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def _down_limb(skeleton, nodes, steps):
    """The node ``steps`` segments down each of ``nodes``' limbs (following each node's oldest
    child), or the limb's tip when it is shorter."""
    start, index = skeleton.children()
    first = np.where(start[1:] > start[:-1], index[np.minimum(start[:-1], len(index) - 1)], -1)
    out = np.asarray(nodes).copy()
    for _ in range(steps - 1):
        nxt = first[out]
        out = np.where(nxt >= 0, nxt, out)
    return out


def fork_angles(skeleton, min_radius_fraction=0.0, along=1) -> np.ndarray:
    """Degrees between each lateral child's segment and its parent's segment, at every fork
    (the child closest to the parent's direction is the leader and is left out). Only forks
    whose parent segment is at least ``min_radius_fraction`` x the base radius count. With
    ``along`` > 1 a lateral's direction is its chord over its first ``along`` segments (how far
    it has turned by then), not its first segment alone."""
    counts = skeleton.child_counts()
    nodes = np.arange(1, len(skeleton))
    children = nodes[counts[skeleton.parents[nodes]] >= 2]
    parents = skeleton.parents[children]
    keep = (parents > 0) & (skeleton.radii[parents] >= min_radius_fraction * skeleton.radii[0])
    children, parents = children[keep], parents[keep]
    if len(children) == 0:
        return np.empty(0)
    incoming = _unit(skeleton.positions[parents] - skeleton.positions[skeleton.parents[parents]])
    outgoing = _unit(skeleton.positions[children] - skeleton.positions[parents])
    angle = np.degrees(np.arccos(np.clip((incoming * outgoing).sum(1), -1.0, 1.0)))
    # drop the leader of each fork: the child with the smallest angle
    order = np.lexsort((angle, parents))
    first = np.ones(len(order), bool)
    first[1:] = parents[order][1:] != parents[order][:-1]
    if along > 1:
        ends = _down_limb(skeleton, children, along)
        chord = _unit(skeleton.positions[ends] - skeleton.positions[parents])
        angle = np.degrees(np.arccos(np.clip((incoming * chord).sum(1), -1.0, 1.0)))
    return angle[order][~first]


@numba.njit(cache=True, nogil=True)
def _coiled_length(positions, parents, from_root, back, cos_limit):
    """Length of branch that points back (cosine below ``cos_limit``) against its own lineage
    ``back`` further up the tree: every point of segment parent -> i is compared with the
    segment holding the point ``back`` closer to the root along the same lineage (points
    nearer the root than ``back`` are not compared). Exact in the arc lengths, so cutting a
    segment into collinear pieces changes nothing."""
    coiled = 0.0
    for i in range(1, parents.shape[0]):
        p = parents[i]
        length = from_root[i] - from_root[p]
        if length <= 0.0:
            continue
        lo, hi = from_root[p] - back, from_root[i] - back
        if hi <= 0.0:
            continue
        dx = (positions[i, 0] - positions[p, 0]) / length
        dy = (positions[i, 1] - positions[p, 1]) / length
        dz = (positions[i, 2] - positions[p, 2]) / length
        x = i
        while x > 0 and from_root[x] > lo:
            up = parents[x]
            start, end = max(from_root[up], lo), min(from_root[x], hi)
            own = from_root[x] - from_root[up]
            if end > start and own > 0.0:
                cos = ((positions[x, 0] - positions[up, 0]) * dx + (positions[x, 1] - positions[up, 1]) * dy
                       + (positions[x, 2] - positions[up, 2]) * dz) / own
                if cos < cos_limit:
                    coiled += end - start
            x = up
    return coiled


def coil_fraction(skeleton, back=0.15, cos_limit=-0.3) -> float:
    """Share of branch length pointing back (cosine below ``cos_limit``) against its own
    lineage ``back`` x the tree's largest extent further up the tree (limbs that coil or
    loop). A path length, not a node count: collinear nodes added along a branch change
    nothing."""
    if len(skeleton) < 3:
        return 0.0
    from_root = distance_from_root(skeleton)
    total = float(skeleton.segment_lengths().sum())
    extent = float(np.ptp(skeleton.positions, axis=0).max())
    if not total > 0.0:
        return 0.0
    coiled = _coiled_length(skeleton.positions, skeleton.parents.astype(np.int64), from_root, back * extent,
                            float(cos_limit))
    return float(coiled / total)


# -- limb swing: thick limbs that hook round or twine, seen from above ----------------------------
@numba.njit(cache=True, nogil=True)
def _limb_swings(positions, parents, radii, thick, dominance, span, steep):
    """For every thick limb, the largest turn (radians) of its heading seen from above. A limb starts
    where a thick node leaves its fork (or at the root) and goes on up the thickest child while that
    child is thick and leads (carries ``dominance`` of the fork's wood, r^2). Its path seen from above
    is sampled every ``span`` x its first radius of that path's length (shorter wiggles do not count),
    and the turn is how far the headings from sample to sample spread (the largest minus the smallest,
    unwrapped), counting only the steps that rise at most ``steep`` x their length seen from above (a
    leader rising steeply wobbles in every direction seen from above, which does not show). Returns
    (limb heads, turns)."""
    m = parents.shape[0]
    lead = np.empty(m, np.int64)
    wood = np.empty(m)
    for i in range(m):
        lead[i] = -1
        wood[i] = 0.0
    for i in range(1, m):
        p = parents[i]
        wood[p] += radii[i] * radii[i]
        if lead[p] < 0 or radii[i] > radii[lead[p]]:
            lead[p] = i
    heads = np.empty(m, np.int64)
    turns = np.empty(m)
    count = 0
    for h in range(m):
        if radii[h] < thick:
            continue
        if h > 0 and lead[parents[h]] == h and radii[h] * radii[h] >= dominance * wood[parents[h]]:
            continue  # carries its parent's limb on
        step = span * radii[h]
        if step <= 0.0:
            continue
        node = parents[h] if h > 0 else h
        px, py, pz = positions[node, 0], positions[node, 1], positions[node, 2]  # the last sample
        ax, ay, az = px, py, pz
        need = step
        lo, hi, last, have = 0.0, 0.0, 0.0, False
        node = h
        while True:
            bx, by, bz = positions[node, 0], positions[node, 1], positions[node, 2]
            length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            done = 0.0
            while length - done >= need:  # samples every ``step`` of the path seen from above
                done += need
                need = step
                f = done / length
                x, y, z = ax + (bx - ax) * f, ay + (by - ay) * f, az + (bz - az) * f
                rise, angle = z - pz, math.atan2(y - py, x - px)
                px, py, pz = x, y, z
                if rise > steep * step:
                    continue  # a limb rising steeply: its heading seen from above does not show
                if have:
                    while angle - last > math.pi:
                        angle -= 2.0 * math.pi
                    while angle - last < -math.pi:
                        angle += 2.0 * math.pi
                    lo, hi = min(lo, angle), max(hi, angle)
                else:
                    lo, hi, have = angle, angle, True
                last = angle
            need -= length - done
            ax, ay, az = bx, by, bz
            nxt = lead[node]
            if nxt < 0 or radii[nxt] < thick or radii[nxt] * radii[nxt] < dominance * wood[node]:
                break
            node = nxt
        heads[count] = h
        turns[count] = hi - lo
        count += 1
    return heads[:count], turns[:count]


def limb_swing(skeleton, thick=0.2, dominance=0.6, span=3.0, steep=2.0) -> float:
    """Degrees of the largest turn, seen from above, of a thick limb's heading as it rises (limbs of
    radius >= ``thick`` x the trunk's base, each followed up its leading child; sampled every ``span``
    x its radius along its path seen from above; where it rises more than ``steep`` x that from one
    sample to the next its heading does not show and is not counted). A limb that leaves the trunk and grows outward keeps its heading within some 60
    degrees; one that hooks round, swings back across the crown or twines round another turns by more
    than 90. Measured along the path, so collinear nodes change nothing."""
    if len(skeleton) < 3:
        return 0.0
    _, turns = _limb_swings(skeleton.positions, skeleton.parents.astype(np.int64), skeleton.radii,
                            float(thick * skeleton.radii[0]), float(dominance), float(span), float(steep))
    return float(np.degrees(turns.max())) if len(turns) else 0.0


# -- the stem: the trunk and the leader that carries it on ----------------------------------------
def stem(skeleton, thick=0.4, dominance=0.6) -> np.ndarray:
    """Nodes of the stem: from the root up the thickest child at every fork, while that child
    leads (carries at least ``dominance`` of the fork's wood, sum of radii squared) and is at
    least ``thick`` x the trunk's base radius: the trunk and the leader it goes on in, up to
    where it splits into even limbs."""
    start, index = skeleton.children()
    radii = skeleton.radii
    nodes = [0]
    node = 0
    while start[node + 1] > start[node]:
        kids = index[start[node]:start[node + 1]]
        lead = int(kids[np.argmax(radii[kids])])
        if radii[lead] < thick * radii[0] or radii[lead] ** 2 < dominance * (radii[kids] ** 2).sum():
            break
        nodes.append(lead)
        node = lead
    return np.asarray(nodes)


def stem_kink(skeleton, thick=0.4, dominance=0.6) -> float:
    """Degrees of the sharpest turn between two successive segments of the stem (0: straight)."""
    nodes = stem(skeleton, thick, dominance)
    if len(nodes) < 3:
        return 0.0
    seg = _unit(np.diff(skeleton.positions[nodes], axis=0))
    cos = np.clip((seg[1:] * seg[:-1]).sum(1), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).max())


def stem_waviness(skeleton, thick=0.4, dominance=0.6) -> float:
    """How far the stem strays from its chord, root to where it ends, over the chord's length
    (0: straight; a gentle bow of a twentieth is 0.05)."""
    nodes = stem(skeleton, thick, dominance)
    if len(nodes) < 3:
        return 0.0
    p = skeleton.positions[nodes]
    chord = p[-1] - p[0]
    length = float(np.linalg.norm(chord))
    if length == 0.0:
        return 0.0
    off = p - p[0]
    along = off @ (chord / length)
    return float(np.sqrt(np.maximum((off * off).sum(1) - along**2, 0.0)).max() / length)


def limb_origins(skeleton) -> np.ndarray:
    """Heights at which the first-order limbs leave the trunk (the trunk: the root's chain,
    the leader being each node's child that continues straightest)."""
    start, index = skeleton.children()
    trunk = [0]
    origins = []
    node = 0
    while start[node + 1] > start[node]:
        kids = index[start[node]:start[node + 1]]
        d = _unit(skeleton.positions[kids] - skeleton.positions[node])
        up = _unit(skeleton.positions[node] - skeleton.positions[skeleton.parents[node]]) if node else np.array(
            [0.0, 0.0, 1.0])
        lead = kids[int(np.argmax(d @ up))]
        origins.extend(skeleton.positions[node, 2] for k in kids if k != lead)
        node = int(lead)
        trunk.append(node)
    return np.asarray(origins)


def chain_zigzag(skeleton, turn=45.0, thick=0.0) -> float:
    """The share of the chains' inner nodes where the chain turns more than ``turn`` degrees
    (a chain goes on in the child the bark follows, chains' leader: the straightest of the thick
    children), over the nodes at least ``thick`` x the root's radius: a limb that changes side at
    every fork by the branching angle reads as a lightning bolt, not a limb."""
    from .chains import _dominant_children  # (the bark's own rule, so the measure sees its chains)
    parents, positions, radii = skeleton.parents, skeleton.positions, skeleton.radii
    lead = _dominant_children(parents, radii, positions)
    inner = np.flatnonzero((lead >= 0) & (parents >= 0) & (radii >= thick * radii[0]))
    if len(inner) == 0:
        return 0.0
    into = positions[inner] - positions[parents[inner]]
    out = positions[lead[inner]] - positions[inner]
    cos = np.einsum("ij,ij->i", into, out) / np.maximum(
        np.linalg.norm(into, axis=1) * np.linalg.norm(out, axis=1), 1e-300)
    return float(np.mean(cos < math.cos(math.radians(turn))))


def measure(volume, skeleton) -> dict:
    """Every measure above for one tree (radii must be set)."""
    angles = fork_angles(skeleton, min_radius_fraction=0.2)
    fork, fork_children = trunk_fork(skeleton)
    return {
        "nodes": len(skeleton),
        "crown_fill": crown_fill(volume, skeleton),
        "largest_bare_part": largest_bare_part(volume, skeleton),
        "inside_fraction": inside_fraction(volume, skeleton),
        "limb_through_limb": limb_through_limb(skeleton),
        "coil_fraction": coil_fraction(skeleton),
        "limb_swing": limb_swing(skeleton),
        "trunk_taper": trunk_taper(skeleton),
        "trunk_fork_children": fork_children,
        "stem_kink": stem_kink(skeleton),
        "stem_waviness": stem_waviness(skeleton),
        "fork_angle_median": float(np.median(angles)) if len(angles) else float("nan"),
    }
