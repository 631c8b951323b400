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
from .volume import cube_offsets

#: the pass works on the crown in blocks at most this many across (a 3 m crown: 4.7 cm blocks, a
#: handle 16 cm thick is 3 blocks): the bare-part measure's own detail costs some 8 times as much
REACH_DETAIL = 64
#: a bare part smaller than this share of the crown's cells is left alone (a filled crown's
#: gaps read under 0.001; a bare handle or ear 0.003-0.013)
MIN_PART_SHARE = 0.0015
#: a bare part larger than this share is no narrow part but a crown the tree died out in (its
#: settings' doing, which the pipeline's near-empty check names): left as the generator grew it.
#: A finger of the hand crown is 0.04-0.05 (at 0.04 the fractal's bare finger was left); a
#: mushroom's whole cap 0.16
MAX_PART_SHARE = 0.06
#: the most parts bridged in one round, and the rounds (each round looks at the crown again)
MOST_PARTS, ROUNDS = 8, 2
#: the twigs' space colonization, as shares of the crown's largest side: a point pulls on the
#: nearest node this close, and is used up this close (below BARE_NEAREST, so a filled part no
#: longer reads bare)
PULL_SHARE, KILL_SHARE = 0.10, 0.03
#: the most attraction points a part gets, and the rounds its twigs grow
MOST_POINTS, TWIG_ROUNDS = 400, 120
#: a twig's step may turn from the way its last few nodes ran by at most this much (cosine): a twig
#: that turns back toward the points behind it coils
TWIG_TURN_COS = 0.0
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
#: wood at least this share of the trunk's base radius thick is a limb a bridge may fork off; a
#: bridge hung on thinner wood makes the thin branch below it carry the part's twigs, and a thin
#: branch that wanders becomes a thick limb that hooks (the fractal's mushrooms: swing 77 -> 400 deg)
HOST_SHARE = 0.12
#: what riding a cell's length of thin wood down to such a limb costs the route, over crossing a
#: deep cell of the crown: a bridge of its own rather than an old twig thickened
HOST_COST = 1.5
#: a straight cut across the route's bends is taken where it keeps at least this share of the
#: clearance from the surface the route had there (the route keeps to the middle; the cut may not
#: graze a handle's inner wall)
CUT_CLEARANCE = 0.5
#: the most cells of the route one straight cut spans
CUT_SPAN = 48
#: a route at the crown's own detail (when the coarse one's lines all cross the air) searches the
#: part's box widened by this share of the crown's largest side
FINE_PAD = 0.15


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
    host = _host_lengths(tree)
    hung = _bridge(volume, tree, inside, to_outside, origin, h, segment, start, host,
                   _landing(tree, host, inside.shape, origin, h))
    if hung is None:  # (a route to a limb's cheaper wood may graze the crown: the nearest wood then)
        hung = _bridge(volume, tree, inside, to_outside, origin, h, segment, start, np.zeros(len(tree)))
    if hung is None:
        hung = _fine_bridge(volume, tree, part, start, origin, h, size, segment, host)
    if hung is None:
        return None
    node, bridge = hung
    targets = origin + (np.argwhere(part) + 0.5) * h
    targets = targets[:: max(1, len(targets) // MOST_POINTS)]
    twig_pos, twig_par = _twigs(bridge, targets, volume.occupancy, np.asarray(volume.origin, np.float64),
                                float(volume.voxel_size), PULL_SHARE * size, KILL_SHARE * size, segment)
    parents = twig_par.astype(np.int64)
    parents[0] = -1 - node
    return twig_pos, parents


def _bridge(volume, tree, inside, to_outside, origin, h, segment, start, host, land=None):
    """(the node it hangs on, the bridge's points after it) from cell ``start`` to the tree, or None
    when no wood can be reached or the bridge would leave the crown. ``host``: per node, the thin
    wood below it (see ``_host_lengths``); ``land``: per cell, what ending there costs."""
    path = _route(inside, to_outside, _limb_cells(tree, inside.shape, origin, h), start, land)
    if len(path) == 0:  # no limb reachable: any wood, the trunk too
        path = _route(inside, to_outside, structure.wood_cells(tree, inside.shape, origin, h), start)
    if len(path) < 2:
        return None
    node = _hanging_node(volume, tree, origin + (np.array(np.unravel_index(path[0], inside.shape)) + 0.5) * h, host, h)
    cut = path[_cut_corners(inside, to_outside, path, to_outside.ravel()[path])]
    for way in (cut, path):  # (the whole route where a cut grazes the crown's finer surface)
        points = _pulled_inside(volume, origin + (np.column_stack(np.unravel_index(way, inside.shape)) + 0.5) * h, h)
        line = _smoothed(volume, np.concatenate([tree.positions[node:node + 1], points]))
        bridge = _inside_chain(volume, _mended(volume, _resampled(line, segment), h), _mended(volume, line, h))
        if bridge is not None:
            return node, bridge
    return None


def _fine_bridge(volume, tree, part, start, origin, h, size, segment, host):
    """``_bridge`` routed at the crown's own detail, round the part: where the route's coarse cells
    join the part to the body across a gap the crown itself has (the teapot's handle at detail 128,
    a voxel apart from the body on one side), every line along it crosses the air, while the crown's
    own cells lead round to where the handle does meet the body. None when that fails too."""
    frame = _fine_frame(volume, part, start, origin, h, FINE_PAD * size)
    if frame is None:
        return None
    inside, to_outside, fine_origin, v, start = frame
    hung = _bridge(volume, tree, inside, to_outside, fine_origin, v, segment, start, host,
                   _landing(tree, host, inside.shape, fine_origin, v))
    if hung is None:
        hung = _bridge(volume, tree, inside, to_outside, fine_origin, v, segment, start, np.zeros(len(tree)))
    return hung


def _fine_frame(volume, part, start, origin, h, pad):
    """(inside, distance to the outside in cells, origin, cell size, start cell) of the crown's own
    voxels in the part's box widened by ``pad`` (with a border of outside cells), the start the
    voxel at the centre of the part's coarse cell ``start`` (or the nearest inside); None when
    there is none near it."""
    cells = np.argwhere(part)
    v = float(volume.voxel_size)
    shape = np.asarray(volume.occupancy.shape)
    lo = np.maximum(np.floor((origin + cells.min(0) * h - pad - volume.origin) / v).astype(np.int64), 0)
    hi = np.minimum(np.ceil((origin + (cells.max(0) + 1) * h + pad - volume.origin) / v).astype(np.int64), shape)
    inside = np.pad(np.asarray(volume.occupancy[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]], np.bool_), 1)
    fine_origin = volume.origin + (lo - 1) * v
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    centre = origin + (np.array(np.unravel_index(start, part.shape)) + 0.5) * h
    cell = np.floor((_pulled_inside(volume, centre[None], h)[0] - fine_origin) / v).astype(np.int64)
    if np.any(cell < 0) or np.any(cell >= inside.shape) or not inside[tuple(cell)]:
        return None
    return inside, to_outside, fine_origin, v, int(np.ravel_multi_index(tuple(cell), inside.shape))


def _pulled_inside(volume, points, h):
    """``points`` with each one outside the crown moved to the nearest of its voxels' centres within
    a cell ``h`` of the route's grid (one with its six neighbours inside, if any): the route's cells are the crown's at a coarser detail, and a
    cell of a handle two or three across may have its centre just outside (the bridge then grazed
    the surface and was refused: the teapot's handle under space colonization, seeds 8 and 9)."""
    out = np.flatnonzero(~volume.contains(points))
    if len(out) == 0:
        return points
    v = float(volume.voxel_size)
    reach_cells = max(1, int(math.ceil(h / v)))
    offsets = cube_offsets(reach_cells)
    home = np.floor((points[out] - volume.origin) / v).astype(np.int64)
    cells = home[:, None, :] + offsets[None, :, :]
    shape = np.asarray(volume.occupancy.shape)
    ok = np.all((cells >= 0) & (cells < shape), axis=2)
    occ = volume.occupancy
    clipped = np.clip(cells, 0, shape - 1)
    ok &= occ[clipped[..., 0], clipped[..., 1], clipped[..., 2]]
    core = ok.copy()  # (its six neighbours inside too: a point on the wall's last voxel still grazes)
    for axis in range(3):
        for step in (-1, 1):
            near = clipped.copy()
            near[..., axis] = np.clip(near[..., axis] + step, 0, shape[axis] - 1)
            core &= occ[near[..., 0], near[..., 1], near[..., 2]]
    centres = volume.origin + (cells + 0.5) * v
    d2 = np.where(ok, ((centres - points[out][:, None, :]) ** 2).sum(2), np.inf)
    d2 = np.where(core, d2, d2 + (2.0 * reach_cells * v) ** 2 * 3)  # a voxel of the core first
    best = np.argmin(d2, axis=1)
    found = np.isfinite(d2[np.arange(len(out)), best])
    moved = points.copy()
    moved[out[found]] = centres[np.flatnonzero(found), best[found]]
    return moved


def _segment_inside(volume, chain):
    """Per segment of ``chain``, the share of it inside the crown (sampled a quarter voxel apart)."""
    longest = float(np.linalg.norm(np.diff(chain, axis=0), axis=1).max())
    samples = max(4, int(4.0 * longest / volume.voxel_size) + 1)
    t = (np.arange(samples) + 1.0) / samples
    along = chain[:-1, None, :] + t[None, :, None] * (chain[1:] - chain[:-1])[:, None, :]
    return volume.contains(along.reshape(-1, 3)).reshape(len(chain) - 1, samples).mean(1)


def _mended(volume, chain, h, passes=3):
    """``chain`` (its first point the tree's node) with a point put in the middle of each segment
    that grazes the crown's surface, pulled to the nearest voxel inside (``_pulled_inside``), a few
    times over: a bend round a handle's inner wall is followed instead of cut across the air."""
    for _ in range(passes):
        if len(chain) < 2:
            return chain
        bad = np.flatnonzero(_segment_inside(volume, chain) < 1.0)
        if len(bad) == 0:
            return chain
        middles = _pulled_inside(volume, 0.5 * (chain[bad] + chain[bad + 1]), h)
        chain = np.insert(chain, bad + 1, middles, axis=0)
    return chain


def _hanging_node(volume, tree, start, host, h, candidates=16):
    """The node the bridge hangs on: of the tree's nodes nearest the path's wood end, the cheapest
    (its distance plus HOST_COST x its thin wood down to a limb, in cells ``h``) whose straight line
    to it stays inside the crown (the nearest by distance alone may lie across a handle's gap, and
    the bridge's first segment would cross the air)."""
    d2 = ((tree.positions - start) ** 2).sum(1)
    near = np.argsort(d2, kind="stable")[:candidates]
    near = near[np.argsort(np.sqrt(d2[near]) / h + HOST_COST * host[near] / h, kind="stable")]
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


def _host_lengths(tree):
    """Per node, the length of thin wood (under HOST_SHARE of the trunk's base radius) from it
    down to the first node at least that thick: what a bridge hung on it would thicken. Pointer
    doubling over the parents, no loop per node."""
    parents = tree.parents.astype(np.int64)
    thick = tree.radii >= HOST_SHARE * tree.radii[0]
    thick[0] = True
    up = np.where(thick, np.arange(len(tree)), np.maximum(parents, 0))
    length = np.where(thick, 0.0, np.linalg.norm(tree.positions - tree.positions[np.maximum(parents, 0)], axis=1))
    while True:
        further = up[up]
        if np.array_equal(further, up):
            return length
        length = length + length[up] * (up != up[up])
        up = further


def _landing(tree, host, shape, origin, h):
    """Per cell of the grid, what ending the route there costs (HOST_COST x the thin wood below the
    cheapest limb segment through it, in cells; inf where no limb runs)."""
    thin = np.flatnonzero(tree.radii[1:] <= THICK_SHARE * tree.radii[0]) + 1
    land = np.full(int(np.prod(shape)), np.inf)
    if len(thin) == 0:
        return land
    a, b = tree.positions[tree.parents[thin]], tree.positions[thin]
    steps = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / (0.5 * h))).astype(np.int64)
    first, last = structure._samples_in_box(a, b, steps, origin - h, origin + (np.asarray(shape) + 1) * h)
    count = np.maximum(last - first + 1, 0)
    segment = np.repeat(np.arange(len(a)), count)
    k = np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    points = a[segment] + (b - a)[segment] * (k / np.repeat(steps, count))[:, None]
    cells = np.floor((points - origin) / h).astype(np.int64)
    keep = np.all((cells >= 0) & (cells < shape), axis=1)
    flat = np.ravel_multi_index(tuple(cells[keep].T), shape)
    cost = HOST_COST * host[thin][segment[keep]] / h
    np.minimum.at(land, flat, cost)
    return land


def _cut_corners(inside, to_outside, path, clear):
    """Indices into ``path`` (flat cells, wood end first) of the route with its bends cut short:
    from each kept cell the farthest later cell whose straight line runs through inside cells at
    least CUT_CLEARANCE x as far from the surface as the route between them keeps, at most CUT_SPAN
    cells on. All pairs are tested at once (a route is some tens of cells)."""
    n = len(path)
    if n < 3:
        return np.arange(n)
    cells = np.column_stack(np.unravel_index(path, inside.shape)).astype(np.float64)
    i, j = np.triu_indices(n, 2)
    near = j - i <= CUT_SPAN  # (bounds the samples: a long route is cut piece by piece)
    i, j = i[near], j[near]
    span = np.abs(cells[j] - cells[i]).max(1)
    samples = int(2 * span.max()) + 1
    t = np.linspace(0.0, 1.0, samples + 1)
    along = np.rint(cells[i, None, :] + t[None, :, None] * (cells[j] - cells[i])[:, None, :]).astype(np.int64)
    flat = np.ravel_multi_index(tuple(along.reshape(-1, 3).T), inside.shape).reshape(len(i), -1)
    low = np.minimum.accumulate  # the route's least clearance from i to j, for every pair
    least = np.full((n, n), np.inf)
    for k in range(n):  # (n steps of a vector: the route's own length, not the crown's)
        least[k, k:] = low(clear[k:])
    ok = inside.ravel()[flat].all(1) & (to_outside.ravel()[flat].min(1) >= CUT_CLEARANCE * least[i, j])
    reach_to = np.arange(n) + 1
    np.maximum.at(reach_to, i[ok], j[ok])
    kept = [0]
    while kept[-1] < n - 1:
        kept.append(int(reach_to[kept[-1]]))
    return np.asarray(kept)


def _deepest(part, to_outside) -> int:
    """The flat index of the part's cell farthest from the crown's surface."""
    flat = np.flatnonzero(part.ravel())
    return int(flat[np.argmax(to_outside.ravel()[flat])])


def _route(inside, to_outside, wood, start, land=None):
    """Flat cell indices of the cheapest path through the crown's inside from ``start`` to a wood
    cell, from the wood end to ``start`` (empty when no wood can be reached). ``land`` (per flat
    cell) adds what ending at that wood cell costs; without it every wood cell ends for free."""
    cost = 1.0 + SURFACE_COST / np.maximum(to_outside, 1.0)
    came = np.full(inside.size, -1, np.int64)
    ends = np.where(wood.ravel(), 0.0 if land is None else land, np.inf)
    end = _cheapest_path(inside.ravel(), cost.ravel(), ends, np.array(inside.shape, np.int64), start, came)
    if end < 0:
        return np.zeros(0, np.int64)
    return _walk_back(came, end, start)


@numba.njit(cache=True, nogil=True)
def _cheapest_path(inside, cost, ends, shape, start, came):
    """Dijkstra over the inside cells (26 neighbours, a step's price its length times the mean of
    its two cells' costs) from ``start``; a cell with a finite ``ends`` may end the path at that
    price more. Runs until no cheaper end can come; ``came`` gets each reached cell's predecessor.
    Returns the cheapest end cell, or -1."""
    n = inside.shape[0]
    best = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    room = 2 * n + 27  # (a cell is pushed again each time its price drops; a full heap takes no more)
    heap_cost = np.empty(room)
    heap_cell = np.empty(room, np.int64)
    size = 0
    best[start] = 0.0
    heap_cost[0], heap_cell[0], size = 0.0, start, 1
    b, c = shape[1], shape[2]
    found, found_cost = -1, np.inf
    while size > 0:
        here, cell = heap_cost[0], heap_cell[0]
        if here >= found_cost:
            return found  # every path still open already costs more than the best end
        size -= 1
        _sift_down(heap_cost, heap_cell, size)
        if done[cell]:
            continue
        done[cell] = True
        if here + ends[cell] < found_cost:
            found, found_cost = cell, here + ends[cell]
            if ends[cell] == 0.0:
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
                    if price < best[other] and size < room:
                        best[other] = price
                        came[other] = cell
                        size = _push(heap_cost, heap_cell, size, price, other)
    return found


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
            if out or _turns_back(pos, par, v, x, y, z):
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


@numba.njit(cache=True, nogil=True)
def _turns_back(pos, par, v, x, y, z):
    """A step from node ``v`` to (x, y, z) turns more than TWIG_TURN_COS allows from the way the
    last three segments up to ``v`` ran (none: the bridge's first node may go any way)."""
    up = v
    for _ in range(3):
        if par[up] < 0:
            break
        up = par[up]
    if up == v:
        return False
    ax, ay, az = pos[v, 0] - pos[up, 0], pos[v, 1] - pos[up, 1], pos[v, 2] - pos[up, 2]
    bx, by, bz = x - pos[v, 0], y - pos[v, 1], z - pos[v, 2]
    dot = ax * bx + ay * by + az * bz
    return dot < TWIG_TURN_COS * math.sqrt((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz))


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
    _route(inside, to_outside, wood, int(np.ravel_multi_index((2, 2, 2), inside.shape)), np.ones(inside.size))
    _twigs(np.zeros((2, 3)), np.ones((3, 3)), inside, np.zeros(3), 1.0, 1.0, 0.1, 0.5)
    structure._label_parts(inside)
