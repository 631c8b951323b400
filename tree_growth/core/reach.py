"""Narrow parts no generator reached: one pass after any generator's grow.

A handle, an ear, a spout or a leg is often left without a branch: a generator's limbs fill the
crown's body and never find the narrow way in. This pass finds those bare parts with the same
machinery ``structure.largest_bare_part`` measures them with, and for each one above a size
threshold:

1. routes a path from the part's core to the nearest wood through the crown's inside, keeping
   away from the surface where the crown lets it (Dijkstra over the crown's cells, each step
   dearer the closer it lies to the outside), so the bridge runs down the handle's middle;
2. turns the path into a limb: the cells' centres smoothed (where the smoothed point stays
   inside) and cut into segments of the tree's own median length, hung on the node nearest
   to where the path met the wood;
3. grows twigs into the part from the bridge by a small space colonization whose attraction
   points are the part's own cells.

Then it looks again, a few rounds at most. Numba kernels over flat arrays; no bpy.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from . import structure
from .generators.params import param
from .skeleton import Skeleton

#: the pass works on the crown in blocks at most this many across (a 3 m crown: 4.7 cm blocks, a
#: handle 16 cm thick is 3 blocks): the bare-part measure's own detail costs some 8 times as much
REACH_DETAIL = 64
#: a bare part smaller than this share of the crown's cells is left alone (a filled crown's
#: gaps read under 0.001; a bare handle or ear 0.003-0.013)
MIN_PART_SHARE = 0.0015
#: a bare part larger than this share is no narrow part but a crown the tree died out in (its
#: settings' doing, which the pipeline's near-empty check names): left as the generator grew it
MAX_PART_SHARE = 0.04
#: the most parts bridged in one round, and the rounds (each round looks at the crown again)
MOST_PARTS, ROUNDS = 8, 2
#: the twigs' space colonization, as shares of the crown's largest side: a point pulls on the
#: nearest node this close, and is used up this close (below BARE_NEAREST, so a filled part no
#: longer reads bare)
PULL_SHARE, KILL_SHARE = 0.10, 0.03
#: the most attraction points a part gets, and the rounds its twigs grow
MOST_POINTS, TWIG_ROUNDS = 400, 120
#: how much a cell next to the surface costs to cross, over one deep inside
SURFACE_COST = 4.0
#: a bridge hangs on wood at most this share of the trunk's base radius thick
THICK_SHARE = 0.3
#: the most nodes the pass adds to one tree (core/budget.py adds them to a grow's bound)
MOST_ADDED = 4000
#: the most the bridge's points are smoothed (passes of a three-point average)
SMOOTH_PASSES = 6
#: the least share of a bridge that must lie inside the crown (the rest grazes its surface)
BRIDGE_INSIDE = 0.97


def narrow_parts_param():
    """The one declaration of the pass's setting, shared by every generator's Params: on, off in
    the thesis' rules (the fractal's figure-8 presets and free fractal never run it)."""
    return param(
        True, doc="After growing, a narrow part of the crown no branch reached (a handle, an ear, a "
        "spout, a leg) gets a limb routed to it through the crown's inside from the nearest branch, "
        "and twigs that fill it; off leaves such parts bare (the thesis)")


def reach_narrow_parts(volume, skeleton, most_nodes=None) -> Skeleton:
    """``skeleton`` with a bridge limb and twigs in every bare part of ``volume`` above
    MIN_PART_SHARE of the crown (the same skeleton when there is none), at most ``most_nodes``
    (and MOST_ADDED) nodes more: a user's node cap holds."""
    room = MOST_ADDED if most_nodes is None else min(MOST_ADDED, int(most_nodes))
    if volume.is_empty() or len(skeleton) < 2 or room <= 0:
        return skeleton
    frame = structure.bare_frame(volume, REACH_DETAIL)
    grown = skeleton
    for _ in range(ROUNDS):
        added = _one_round(volume, frame, grown, len(skeleton) + room - len(grown))
        if added is None:
            break
        grown = added
    if grown is skeleton:
        return skeleton
    return _with_radii(grown, skeleton)


def _one_round(volume, frame, skeleton, room):
    labels, sizes = structure.bare_labels(frame, skeleton)
    inside, origin, h = frame.inside, frame.origin, frame.h
    cells = inside.sum()
    big = np.flatnonzero((sizes > MIN_PART_SHARE * cells) & (sizes <= MAX_PART_SHARE * cells))
    if len(big) == 0:
        return None
    big = big[np.argsort(-sizes[big], kind="stable")][:MOST_PARTS]
    to_outside = np.sqrt(frame.to_outside)
    size = _crown_size(volume)
    segment = _segment_length(skeleton, h)
    positions, parents = skeleton.positions, skeleton.parents
    sized = skeleton.radii if skeleton.radii[0] > 0 else _tapered(skeleton, 0.01)  # (a generator may leave radii 0)
    new_pos, new_par = [], []
    count = len(skeleton)
    for part in big:
        tree = Skeleton(np.concatenate([positions, *new_pos]) if new_pos else positions,
                        np.concatenate([parents, *new_par]) if new_par else parents, validate=False)
        tree.radii = np.concatenate([sized, np.zeros(len(tree) - len(skeleton))])  # new wood: thin
        branch = _branch_into(volume, tree, labels == part, inside, to_outside, origin, h, size, segment)
        if branch is None:
            continue
        pos, par = branch[0][:room], branch[1][:room]  # (parents come first: any head is a tree)
        room -= len(pos)
        if len(pos) == 0:
            break
        new_pos.append(pos)
        new_par.append(np.where(par >= 0, par + count, _attach(par)).astype(np.int32))
        count += len(pos)
    if not new_pos:
        return None
    return Skeleton(np.concatenate([positions, *new_pos]), np.concatenate([parents, *new_par]), validate=False)


def _attach(par):
    """Local parents below 0 name a node of the tree as -1 - node."""
    return -1 - par


def _crown_size(volume) -> float:
    lo, hi = volume.occupied_bounds()
    return float((hi - lo).max())


def _segment_length(skeleton, h) -> float:
    """The tree's median segment, never shorter than a cell of the bare-part grid."""
    return max(float(np.median(skeleton.segment_lengths())), h)


def _branch_into(volume, tree, part, inside, to_outside, origin, h, size, segment):
    """(positions, local parents) of a bridge from the tree into ``part`` and its twigs, or None.
    A local parent >= 0 is a row of the new nodes; -1 - node hangs the row on the tree's node."""
    start = _deepest(part, to_outside)
    path = _route(inside, to_outside, _limb_cells(tree, inside.shape, origin, h), start)
    if len(path) == 0:  # no limb reachable: any wood, the trunk too
        path = _route(inside, to_outside, structure.wood_cells(tree, inside.shape, origin, h), start)
    if len(path) < 2:
        return None
    cells = np.column_stack(np.unravel_index(path, inside.shape))
    points = origin + (cells + 0.5) * h
    node = _hanging_node(volume, tree, points[0])
    line = _smoothed(volume, np.concatenate([tree.positions[node:node + 1], points]))
    bridge = _inside_chain(volume, _resampled(line, segment), line)
    if bridge is None:
        return None
    targets = origin + (np.argwhere(part) + 0.5) * h
    targets = targets[:: max(1, len(targets) // MOST_POINTS)]
    twig_pos, twig_par = _twigs(bridge, targets, volume.occupancy, np.asarray(volume.origin, np.float64),
                                float(volume.voxel_size), PULL_SHARE * size, KILL_SHARE * size, segment)
    parents = twig_par.astype(np.int64)
    parents[0] = -1 - node
    return twig_pos, parents


def _hanging_node(volume, tree, start, candidates=16):
    """The node the bridge hangs on: of the tree's nodes nearest the path's wood end, the nearest
    whose straight line to it stays inside the crown (the nearest by distance alone may lie across
    a handle's gap, and the bridge's first segment would cross the air)."""
    d2 = ((tree.positions - start) ** 2).sum(1)
    near = np.argsort(d2, kind="stable")[:candidates]
    t = np.linspace(0.0, 1.0, 17)
    for node in near:
        line = tree.positions[node] + t[:, None] * (start - tree.positions[node])
        if volume.contains(line).all():
            return int(node)
    return int(near[0])


def _inside_chain(volume, resampled, line):
    """The bridge's nodes after its first (the tree's node): the resampled line when all of it lies
    inside the crown, else the smoothed line's own points when they do, else the one of the two
    with more inside if that is at least BRIDGE_INSIDE of it (the coarse path's cells may graze
    the surface by a voxel, which does not show), else None: a chord that cuts across a handle's
    bend through the air reads as a wire."""
    best, best_share = None, -1.0
    for chain in (resampled, line):
        if len(chain) < 2:
            continue
        longest = float(np.linalg.norm(np.diff(chain, axis=0), axis=1).max())
        samples = max(4, int(4.0 * longest / volume.voxel_size) + 1)  # (a quarter voxel apart)
        t = (np.arange(samples) + 1.0) / samples
        along = chain[:-1, None, :] + t[None, :, None] * (chain[1:] - chain[:-1])[:, None, :]
        share = float(volume.contains(along.reshape(-1, 3)).mean())
        if share == 1.0:
            return chain[1:]
        if share > best_share:
            best, best_share = chain, share
    return best[1:] if best is not None and best_share >= BRIDGE_INSIDE else None


def _limb_cells(tree, shape, origin, h):
    """The cells of the tree's segments at most THICK_SHARE of the trunk's base radius thick: a
    bridge hangs on a limb, not on the trunk low down (a twig there thickens the trunk above its
    base)."""
    thin = np.flatnonzero(tree.radii[1:] <= THICK_SHARE * tree.radii[0]) + 1
    return structure.segment_cells(tree.positions[tree.parents[thin]], tree.positions[thin], shape, origin, h)


def _deepest(part, to_outside) -> int:
    """The flat index of the part's cell farthest from the crown's surface."""
    flat = np.flatnonzero(part.ravel())
    return int(flat[np.argmax(to_outside.ravel()[flat])])


def _route(inside, to_outside, wood, start):
    """Flat cell indices of the cheapest path through the crown's inside from ``start`` to the
    nearest wood cell, from the wood end to ``start`` (empty when no wood can be reached)."""
    cost = 1.0 + SURFACE_COST / np.maximum(to_outside, 1.0)
    came = np.full(inside.size, -1, np.int64)
    end = _cheapest_path(inside.ravel(), cost.ravel(), wood.ravel(), np.array(inside.shape, np.int64), start, came)
    if end < 0:
        return np.zeros(0, np.int64)
    return _walk_back(came, end, start)


@numba.njit(cache=True, nogil=True)
def _cheapest_path(inside, cost, wood, shape, start, came):
    """Dijkstra over the inside cells (26 neighbours, a step's price its length times the mean of
    its two cells' costs) from ``start`` until a wood cell is settled; ``came`` gets each reached
    cell's predecessor. Returns that wood cell, or -1."""
    n = inside.shape[0]
    best = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    heap_cost = np.empty(n + 1)
    heap_cell = np.empty(n + 1, np.int64)
    size = 0
    best[start] = 0.0
    heap_cost[0], heap_cell[0], size = 0.0, start, 1
    b, c = shape[1], shape[2]
    while size > 0:
        here, cell = heap_cost[0], heap_cell[0]
        size -= 1
        _sift_down(heap_cost, heap_cell, size)
        if done[cell]:
            continue
        done[cell] = True
        if wood[cell]:
            return cell
        x, rest = cell // (b * c), cell % (b * c)
        y, z = rest // c, rest % c
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    nx, ny, nz = x + dx, y + dy, z + dz
                    if (dx == 0 and dy == 0 and dz == 0) or nx < 0 or ny < 0 or nz < 0 \
                            or nx >= shape[0] or ny >= b or nz >= c:
                        continue
                    other = (nx * b + ny) * c + nz
                    if not inside[other] or done[other]:
                        continue
                    price = here + math.sqrt(dx * dx + dy * dy + dz * dz) * 0.5 * (cost[cell] + cost[other])
                    if price < best[other]:
                        best[other] = price
                        came[other] = cell
                        size = _push(heap_cost, heap_cell, size, price, other)
    return -1


@numba.njit(cache=True, nogil=True, inline="always")
def _push(heap_cost, heap_cell, size, price, cell):
    i = size
    heap_cost[i], heap_cell[i] = price, cell
    while i > 0:
        up = (i - 1) // 2
        if heap_cost[up] <= heap_cost[i]:
            break
        heap_cost[up], heap_cost[i] = heap_cost[i], heap_cost[up]
        heap_cell[up], heap_cell[i] = heap_cell[i], heap_cell[up]
        i = up
    return size + 1


@numba.njit(cache=True, nogil=True)
def _sift_down(heap_cost, heap_cell, size):
    """After the top was taken: the last entry moved to the top and sifted down."""
    heap_cost[0], heap_cell[0] = heap_cost[size], heap_cell[size]
    i = 0
    while True:
        left, small = 2 * i + 1, i
        if left < size and heap_cost[left] < heap_cost[small]:
            small = left
        if left + 1 < size and heap_cost[left + 1] < heap_cost[small]:
            small = left + 1
        if small == i:
            return
        heap_cost[small], heap_cost[i] = heap_cost[i], heap_cost[small]
        heap_cell[small], heap_cell[i] = heap_cell[i], heap_cell[small]
        i = small


def _walk_back(came, end, start):
    path = [end]
    while path[-1] != start:
        path.append(int(came[path[-1]]))
    return np.asarray(path, np.int64)


def _smoothed(volume, line):
    """The path's points averaged with their neighbours (ends fixed), a point kept where its
    average would leave the crown: a staircase of cells becomes a limb."""
    out = line.copy()
    for _ in range(SMOOTH_PASSES):
        average = out.copy()
        average[1:-1] = 0.25 * out[:-2] + 0.5 * out[1:-1] + 0.25 * out[2:]
        keep = volume.contains(average)
        keep[[0, -1]] = True
        out = np.where(keep[:, None], average, out)
    return out


def _resampled(line, step):
    """Points every ``step`` along the polyline (its first point first, its last point last)."""
    lengths = np.linalg.norm(np.diff(line, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(lengths)])
    total = along[-1]
    if total <= 0.0:
        return line[:1]
    count = max(1, int(round(total / step)))
    at = np.linspace(0.0, total, count + 1)
    return np.column_stack([np.interp(at, along, line[:, k]) for k in range(3)])


def _twigs(bridge, targets, occ, occ_origin, occ_h, pull, kill, step):
    """(positions, parents): the bridge (a chain, first row's parent -1) and the twigs a small
    space colonization grows from it toward ``targets``."""
    cap = len(bridge) + 4 * len(targets) + 16
    pos = np.empty((cap, 3))
    par = np.full(cap, -1, np.int64)
    pos[:len(bridge)] = bridge
    par[1:len(bridge)] = np.arange(len(bridge) - 1)
    n = _colonize(pos, par, len(bridge), np.ascontiguousarray(targets, np.float64), occ, occ_origin, occ_h,
                  pull * pull, kill * kill, step, TWIG_ROUNDS)
    return pos[:n].copy(), par[:n].copy()


@numba.njit(cache=True, nogil=True)
def _inside(occ, origin, h, x, y, z):
    i, j, k = int(math.floor((x - origin[0]) / h)), int(math.floor((y - origin[1]) / h)), \
        int(math.floor((z - origin[2]) / h))
    if i < 0 or j < 0 or k < 0 or i >= occ.shape[0] or j >= occ.shape[1] or k >= occ.shape[2]:
        return False
    return occ[i, j, k]


@numba.njit(cache=True, nogil=True)
def _colonize(pos, par, n, points, occ, origin, h, pull2, kill2, step, rounds):
    """Runions' space colonization from the first ``n`` nodes: each live point pulls its nearest
    node within sqrt(pull2); a pulled node grows one ``step`` toward its points' mean direction
    when the new tip stays inside the crown and off the other nodes; points within sqrt(kill2)
    of a node are used up. Returns the node count."""
    p = points.shape[0]
    alive = np.ones(p, np.bool_)
    pulls = np.zeros((pos.shape[0], 3))
    count = np.zeros(pos.shape[0], np.int64)
    for _ in range(rounds):
        for v in range(n):
            pulls[v, 0] = pulls[v, 1] = pulls[v, 2] = 0.0
            count[v] = 0
        live = 0
        for i in range(p):
            if not alive[i]:
                continue
            best, best_d2 = -1, np.inf
            for v in range(n):
                d2 = (points[i, 0] - pos[v, 0]) ** 2 + (points[i, 1] - pos[v, 1]) ** 2 + (points[i, 2] - pos[v, 2]) ** 2
                if d2 < best_d2:
                    best, best_d2 = v, d2
            if best_d2 < kill2:
                alive[i] = False
                continue
            live += 1
            if best_d2 < pull2:
                d = math.sqrt(best_d2)
                for a in range(3):
                    pulls[best, a] += (points[i, a] - pos[best, a]) / d
                count[best] += 1
        if live == 0:
            break
        old = n
        for v in range(old):
            if count[v] == 0 or n >= pos.shape[0]:
                continue
            norm = math.sqrt(pulls[v, 0] ** 2 + pulls[v, 1] ** 2 + pulls[v, 2] ** 2)
            if norm <= 1e-12:
                continue
            x = pos[v, 0] + step * pulls[v, 0] / norm
            y = pos[v, 1] + step * pulls[v, 1] / norm
            z = pos[v, 2] + step * pulls[v, 2] / norm
            # the tip and three points along the segment inside: a twig across a handle's bend
            # would otherwise cut through the air
            out = False
            steps = max(4, int(4.0 * step / h) + 1)  # (a quarter voxel apart: no corner is cut)
            for q in range(1, steps + 1):
                t = q / steps
                if not _inside(occ, origin, h, pos[v, 0] + t * (x - pos[v, 0]), pos[v, 1] + t * (y - pos[v, 1]),
                               pos[v, 2] + t * (z - pos[v, 2])):
                    out = True
                    break
            if out:
                continue
            crowded = False
            for u in range(n):
                if (pos[u, 0] - x) ** 2 + (pos[u, 1] - y) ** 2 + (pos[u, 2] - z) ** 2 < 0.09 * step * step:
                    crowded = True
                    break
            if crowded:
                continue
            pos[n, 0], pos[n, 1], pos[n, 2] = x, y, z
            par[n] = v
            n += 1
        if n == old:
            break
    return n


def _tapered(skeleton, tip):
    from .radii import tapered_radii
    return tapered_radii(skeleton, tip_radius=tip)


def _with_radii(grown, before):
    """Radii for the grown tree the way the generators give them (da Vinci with the taper), from
    the tips' radius the tree had; none when the generator gave none (the pipeline sets them)."""
    if not before.radii[0] > 0:
        grown.radii = np.zeros(len(grown))
        return grown
    tips = before.tips()
    tip = float(before.radii[tips].min()) if len(tips) and before.radii[tips].min() > 0 else 0.01
    grown.radii = _tapered(grown, tip)
    return grown


def warm_kernels() -> None:
    """Run every kernel of the pass once on a tiny crown (the warm-up's grows rarely have a bare
    part, and a first tree must not compile them)."""
    inside = np.zeros((4, 4, 4), np.bool_)
    inside[1:3, 1:3, 1:3] = True
    wood = np.zeros_like(inside)
    wood[1, 1, 1] = True
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    _route(inside, to_outside, wood, int(np.ravel_multi_index((2, 2, 2), inside.shape)))
    _twigs(np.zeros((2, 3)), np.ones((3, 3)), inside, np.zeros(3), 1.0, 1.0, 0.1, 0.5)
    structure._label_parts(inside)
