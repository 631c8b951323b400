"""Space colonization (Runions et al. 2007; thesis section 5.1), shaped by a VoxelGrid.

Attraction points fill the crown, a line of trunk points leads from the root on the
ground up to it, and each iteration every node that is the nearest node (within the
influence radius) of some attraction point grows one new node along the normalized sum
of unit vectors towards those points (formula 1), with the length of formula 2 for the
new node's depth. Points that come within the kill distance of a node are removed.

Lengths (influence radius, kill distance, branch lengths) are fractions of the crown's
largest extent, so the same settings give the same tree for a 2 m Suzanne and a 20 m
crown; only ``trunk_length`` is in world units, as in the other generators.

Speed: the attraction points are binned once into a uniform grid (cells of half the
influence radius, so the cells a node's influence ball touches hold about 3x fewer
points than the 27 radius-sized cells around it). A point keeps its nearest node, that
distance and its pull; each node keeps the running sum of the pulls on it. Only the
nodes created in the previous iteration are new, so each new node scans the cells
within the influence radius (skipping cells whose points all lie nearer to their own
node than the cell is to the new one) and moves the points it wins or kills between
the sums. An iteration therefore costs the points near its new nodes, not all points.
Nodes also sit in the grid (linked lists, grown incrementally) for the "no two nodes in
one spot" guard. ``grow_reference`` is the plain O(nodes x points) version.

Determinism: the growth direction is summed in 40-bit fixed point (exact integer sums,
so the order in which points are visited cannot change a bit of the result), ties in
the nearest node go to the lower node index, and nodes grow in index order. The tree is
therefore a function of the attraction point set alone, the same in both versions and
on every machine.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from ..errors import TreeGrowthError
from ..reach import narrow_parts_param
from ..skeleton import Skeleton
from ..volume import block_any
from ..radii import tapered_radii
from .common import ChunkTimer, Progress, ground_and_root
from .params import param, validate

# Unit-vector components are summed as integers of 2**-40; 1e6 points of weight 1 stay
# far below 2**63.
_FIXED_SCALE = float(2 ** 40)
# Keeps the grid's cell count bounded when the influence radius is tiny relative to a
# long trunk; cells only grow larger then, which every query below tolerates.
_MAX_GRID_CELLS = 4_000_000
_CELLS_PER_RADIUS = 2.0
_REACH_SPACINGS = 2.0  # the influence radius spans at least this many mean point spacings
GROWTH_MODES = ("resource", "every_node")
#: the most segments one bud grows in one iteration (resource growth)
MAX_SHOOT = 4
#: ring crowns: the limbs from the trunk's fork and the angle they rise at from the vertical
RING_LIMBS = 4
RING_LIMB_ANGLE = math.radians(50.0)
#: a growing tip in the crown (straightness > 0) turns at most this far from its own axis in one segment
TIP_TURN = math.radians(60.0)
#: ... when at most this many points pull on it (a tip in fresh crown, with points all round, turns)
TIP_LONE_POINTS = 8
#: ... unless the points lie farther apart than this many kill distances: then a tip that used one up
#: must turn to reach the next (sparse points, the thesis' figure 5)
SPARSE_SPACING = 2.5
#: ... and only in the crown's thick parts: the crown reaches this many cells on from the tip along at
#: least five of the six axis directions (3 cells: 7 cm on a 3 m crown at detail 128)
THICK_CELLS = 3


@dataclass(frozen=True)
class Params:
    attraction_points: int = param(
        2000, 100, 1_000_000, "Attraction points scattered inside the crown; more points give a denser, "
        "finer crown (the thesis uses about 1000 and calls 200 to 50,000 reasonable; its figure 5 grows with 100)",
        soft=(100, 50_000))
    influence_radius: float = param(
        0.12, 0.005, 2.0, "How far an attraction point pulls on the nearest branch, as a fraction of the "
        "crown's largest extent; larger reaches sparse points, smaller is faster with many points",
        soft=(0.02, 0.5), label="Influence Radius (x crown)")
    kill_distance: float = param(
        0.03, 0.001, 1.0, "An attraction point is used up once a branch comes this close, as a fraction "
        "of the crown's largest extent; larger gives a sparser crown", soft=(0.005, 0.2),
        label="Kill Distance (x crown)")
    min_branch_length: float = param(
        0.01, 0.0005, 0.5, "Length of the deep crown segments (formula 2's minimum), as a fraction of the "
        "crown's largest extent", soft=(0.002, 0.1), label="Min Branch Length (x crown)")
    max_branch_length: float = param(
        0.04, 0.0005, 0.5, "Length of the segments near the root (formula 2's maximum), as a fraction of "
        "the crown's largest extent", soft=(0.002, 0.2), label="Max Branch Length (x crown)")
    trunk_length: float = param(
        0.0, 0.0, 1000.0, "Trunk below the crown when the crown reaches below z = 0 (the ground is then "
        "this far under the crown; 0: automatic, a third of the crown's largest side: 1 m on a 3 m crown); "
        "otherwise the trunk stands on z = 0", unit="LENGTH", soft=(0.0, 10.0))
    tropism: tuple = param(
        (0.0, 0.0, 0.0), -1.0, 1.0, "A constant pull added to every unit growth direction (its length is "
        "the weight): negative Z droops branches like gravity, positive Z makes them reach up")
    min_spacing: float = param(
        0.3, 0.05, 0.95, "A new segment is not grown when its tip would land closer than this fraction of "
        "its length to an existing node; stops siblings piling into one spot without end")
    stall_iterations: int = param(
        10, 1, 1000, "Stop after this many iterations in a row in which no attraction point was used up "
        "(the thesis' guard against an endless loop)", soft=(1, 100))
    max_nodes: int = param(
        200_000, 2, 5_000_000, "Upper bound on the node count, root and trunk included",
        soft=(100, 500_000))
    leader_height: float = param(
        0.35, 0.0, 1.0, "The trunk goes on straight up into the crown to this share of its height (while "
        "inside it), so limbs leave it spread along its upper part instead of from one point; 0 ends the "
        "trunk where the crown begins (the thesis)", soft=(0.0, 0.8))
    levels_from_crown: bool = param(
        True, doc="Formula 2 counts a segment's level from where the crown begins, so limbs are long and "
        "twigs short; off counts from the root as the thesis does (then a crown far above the ground "
        "gets only the shortest segments)")
    min_fork_angle: float = param(
        0.6, 0.0, 1.5, "A node grows another child only at least this angle away from the children it "
        "has and from the side branches just below and above it on its axis, so dense points fork limbs "
        "instead of growing parallel strands (a whisk) and no two limbs leave side by side; below about "
        "32 degrees two thick limbs from one fork run inside each other's bark (a narrow crotch); 0 is the "
        "thesis' rule", unit="ROTATION", soft=(0.0, 1.0))
    branch_angle: float = param(
        0.8, 0.05, 1.6, "The angle a side branch leaves its parent's axis at when its points lie square "
        "to that axis (about 45 degrees in most trees; points higher or lower give proportionally less or "
        "more); it then bends toward its points. 90 degrees or more starts it straight at its points (the thesis); "
        "a strong tropism weakens this rule (a tropism of length 1 turns it off)",
        unit="ROTATION", soft=(0.2, 1.6))
    straightness: float = param(
        0.5, 0.0, 4.0, "How much a growing tip keeps its own direction against the pull of its points "
        "(the bud's own axis, added with this weight to a pull ahead of it, less as the pull turns "
        "sideways): limbs arc smoothly instead of zigzagging, and a tip with its last few points more than 60 "
        "degrees off its axis stops instead of curling round them (a pig-tail); 0 grows straight at the "
        "points (the thesis)",
        soft=(0.0, 2.0))
    stay_inside: bool = param(
        True, doc="A branch inside the crown never grows a segment out of it (branches below the crown "
        "still grow up into it); off lets tips overshoot the crown's surface (the thesis)")
    growth: str = param(
        "resource", doc="How buds grow each iteration: 'resource' shares the tree's vigour from the root "
        "up among the buds that have free space (Borchert-Honda, as in Palubicki et al. 2009), so main "
        "axes grow more and limbs become unequal; 'every_node' grows one segment at every node with "
        "points near it (Runions 2007, the thesis)", choices=GROWTH_MODES)
    apical_control: float = param(
        0.55, 0.0, 1.0, "Resource growth: the share of a fork's resource that goes on along the main axis "
        "(weighted by the free space each side has found); above 0.5 the leader and the main limbs "
        "dominate, below 0.5 side branches take over (a bushy, spreading crown)", soft=(0.3, 0.8))
    vigor: float = param(
        4.0, 1.0, 10.0, "Resource growth: resource per bud with free space; a bud grows as many "
        f"segments (at most {MAX_SHOOT}) per iteration as the whole units of resource it gets, so shaded and "
        "side buds wait while the main axes reach out", soft=(1.0, 4.0))
    ring_fork: bool = param(
        True, doc="Under a crown with a hole over the root (a ring) the trunk rises straight and forks "
        "below the crown into limbs that reach it; off, the trunk slants up to the crown's nearest part "
        "(the thesis)")
    reach_parts: bool = param(
        True, doc="A separate part of the crown farther away than the points reach (a pom-pom above the "
        "main crown, a cloud beside it) gets a straight limb from the trunk's nearest point, and the "
        "limb's branches fill it; off leaves such a part bare (the thesis)")
    reach_narrow_parts: bool = narrow_parts_param()


#: The thesis' own rules (section 5.1): trunk to the crown's bottom, formula 2 by depth from
#: the root, any number of children in any direction, every node with points grows each iteration.
THESIS_RULE = dict(leader_height=0.0, levels_from_crown=False, min_fork_angle=0.0, branch_angle=1.6,
                   straightness=0.0, stay_inside=False, growth="every_node",
                   ring_fork=False, reach_parts=False, reach_narrow_parts=False)
#: the most segments the trunk below the crown is cut into, whatever the crown's size
MAX_TRUNK_SEGMENTS = 48
#: the crown starting less than this share of a segment above the root gets no trunk piece up to it
TRUNK_STUB = 0.5


def thesis_params(**values) -> Params:
    """Params that grow the thesis' space colonization (plus any overrides)."""
    from .params import make
    return make(Params, **{**THESIS_RULE, "trunk_length": 1.0, **values})  # (its fixed 1 m trunk under a sunken crown)


def check(params: Params) -> None:
    """Ranges (params.validate) plus the relations between fields."""
    validate(params)
    if len(params.tropism) != 3:
        raise TreeGrowthError("tropism must be a 3-vector (x, y, z)")
    if params.kill_distance >= params.influence_radius:
        raise TreeGrowthError(f"kill_distance ({params.kill_distance}) must be smaller than influence_radius "
                         f"({params.influence_radius}): a point is used up before it can pull")
    if params.min_branch_length > params.max_branch_length:
        raise TreeGrowthError(f"min_branch_length ({params.min_branch_length}) must not exceed "
                         f"max_branch_length ({params.max_branch_length})")


# -- preparation (vectorized numpy, once per tree) -------------------------------------------
@dataclass(frozen=True)
class Setup:
    """World-unit inputs of one run: all attraction points, the trunk and the lengths."""
    points: np.ndarray
    root: np.ndarray
    trunk: np.ndarray  # (k, 3) nodes from the root (row 0) up the trunk (and a ring's limbs)
    trunk_parents: np.ndarray  # (k,) each trunk node's parent (earlier row), -1 for the root
    levels: np.ndarray  # (k,) formula-2 level of each trunk node
    crown_size: float
    crown_bottom: float
    influence_radius: float
    kill_distance: float
    min_length: float
    max_length: float
    spacing: float
    tropism: np.ndarray
    max_nodes: int
    stall_iterations: int
    cos_fork: float  # a new child's direction must have a cosine below this to every sibling's
    branch_scale: float  # a lateral's first segment turns this share of its pull's angle off the axis
    straightness: float
    crown: tuple  # (occupancy uint8, origin, voxel size) for stay_inside; an empty grid when off
    shoot: int  # the most segments a bud grows per iteration (1: every node grows one)
    apical_control: float
    vigor: float
    tip_turn_cos: float  # a crown tip pulled by few points stops rather than turn past this (-2: never)


def _line(a, b, step, most):
    """Points after ``a`` up to and including ``b``, at most ``step`` apart (at most ``most``)."""
    length = float(np.linalg.norm(b - a))
    count = min(max(int(np.ceil(length / step - 1e-9)), 1), most) if length > 0 else 0
    t = np.arange(1, count + 1, dtype=np.float64) / max(count, 1)
    return a + np.outer(t, b - a)


def _leader(volume, start, top, step):
    """The trunk's way up from ``start`` inside the crown, straight, to ``top`` at most: the points
    at ``step`` spacing while every one stays inside."""
    climb = top - start[2]
    count = int(climb // step)
    if count <= 0:
        return np.empty((0, 3))
    ups = start + np.outer(np.arange(1, count + 1) * step, [0.0, 0.0, 1.0])
    inside = volume.contains(ups)
    keep = count if inside.all() else int(np.argmin(inside))
    return ups[:keep]


#: two ring limbs leave their fork at least this far apart (cosine of 40 degrees), or the smaller
#: sector's is dropped
RING_APART_COS = 0.766


def _column_empty(volume, root_xy) -> bool:
    """True when no inside cell lies straight above the root (a ring's hole, a crescent)."""
    ix, iy = np.floor((np.asarray(root_xy, np.float64) - volume.origin[:2]) / volume.voxel_size).astype(int)
    nx, ny, _ = volume.shape
    return not (0 <= ix < nx and 0 <= iy < ny and volume.occupancy[ix, iy].any())


def ring_limbs(volume, root, phase, limbs=RING_LIMBS, angle=RING_LIMB_ANGLE, clear=0.0):
    """(fork point, limb targets) for a crown with a hole over the root: the crown is cut into
    ``limbs`` sectors around the root's vertical (turned by ``phase``), each limb aims at its
    sector's inside cell nearest to the foot of the crown (height counting double) and to the
    sector's middle, and the
    trunk forks straight under the crown low enough that the limbs rise at about ``angle``
    from the vertical. Empty sectors get no limb; no limb aims within ``clear`` of the root's
    vertical (a thin bridge of crown over the root)."""
    cells, _ = volume.inside_sample()  # (every cell up to 2M: listing them all took 96 bytes a cell)
    offset = cells[:, :2] - root[:2]
    rho = np.hypot(offset[:, 0], offset[:, 1])
    if clear > 0.0 and (rho >= clear).any():
        cells, offset, rho = cells[rho >= clear], offset[rho >= clear], rho[rho >= clear]
    turn = ((np.arctan2(offset[:, 1], offset[:, 0]) - phase) % (2 * np.pi)) / (2 * np.pi) * limbs
    sector = np.floor(turn)
    off_centre = (turn - sector - 0.5) * (2 * np.pi / limbs) * rho  # across the sector, in metres
    bottom = cells[:, 2].min()
    cost = rho ** 2 + (2.0 * (cells[:, 2] - bottom)) ** 2 + off_centre ** 2
    targets, sizes = [], []
    for k in range(limbs):
        mine = np.flatnonzero(sector == k)
        if len(mine):
            targets.append(cells[mine[np.argmin(cost[mine])]])
            sizes.append(len(mine))
    targets, sizes = np.asarray(targets), np.asarray(sizes)
    # a sector that meets the crown only high up (an arch's top, seen past its legs) would get a
    # limb straight up through the empty middle, a pole beside the limbs that climb the crown
    low = targets[:, 2] <= targets[:, 2].min() + 0.5 * (cells[:, 2].max() - bottom)
    targets, sizes = targets[low], sizes[low]
    fork = _ring_fork(root, targets, angle)
    # two limbs that would leave the fork side by side (two sectors meeting in one part of the crown,
    # e.g. one of two separate blobs) would run inside each other's bark: the larger sector's stays
    way = targets - fork
    way /= np.linalg.norm(way, axis=1, keepdims=True)
    kept = []
    for i in np.argsort(-sizes, kind="stable"):
        if all(way[i] @ way[j] < RING_APART_COS for j in kept):
            kept.append(int(i))
    if len(kept) < len(targets):
        targets = targets[np.sort(kept)]
        fork = _ring_fork(root, targets, angle)
    return fork, targets


def one_sided_legs(volume, root, targets) -> bool:
    """True when a crown over the root gets a single ring limb (``targets``) although crown lies
    straight above the root: one arm hanging down beside the trunk (a cascade), not an arch's legs
    round it. Its lone limb would run out low along the ground to the arm's foot, and the whole
    crown would hang from that; a trunk straight up into the crown reaches the arm from above."""
    return len(targets) < 2 and not _column_empty(volume, root[:2])


def under_upper_crown(volume, root):
    """(root, crown start): the root moved under the centre of the crown's upper half, and where
    the crown begins above it. A crown with one arm hanging down beside the trunk (a cascade) has
    its centre of mass where the arm leaves the upper crown: a trunk there ends in the thin arm's
    top with crown above it on one side and below on the other, and its limbs tangle."""
    from .fractal import crown_start
    cells, _ = volume.inside_sample()
    lo, hi = volume.occupied_bounds()
    upper = cells[cells[:, 2] >= 0.5 * (lo[2] + hi[2])]
    if not len(upper):
        return root, crown_start(volume, root[:2])
    moved = np.array([*upper[:, :2].mean(axis=0), root[2]])
    if _column_empty(volume, moved[:2]):
        return root, crown_start(volume, root[:2])
    return moved, crown_start(volume, moved[:2])


def _ring_fork(root, targets, angle):
    """The ring's fork, straight over the root, low enough that the limbs to ``targets`` rise at
    about ``angle`` from the vertical."""
    reach = np.hypot(*(targets[:, :2] - root[:2]).T).mean()
    low = float(targets[:, 2].min())
    fork_z = max(low - reach / math.tan(angle), root[2] + 0.3 * (low - root[2]))
    return np.array([root[0], root[1], fork_z])


#: crown over the root less deep than this (x the crown's size) in its first run is a thin bridge
BRIDGE_DEPTH = 0.15


def _first_run_thin(volume, root_xy, size) -> bool:
    """True when the first run of crown straight above the root (past a sliver) is less than
    BRIDGE_DEPTH x ``size`` deep while the crown reaches more than four times that far across:
    a dumbbell's neck, a hollow shell's floor. Limbs from a trunk ending there would have to
    leave flat along the bridge, side by side through each other's bark."""
    from .fractal import _first_roomy_run
    ix, iy = np.floor((np.asarray(root_xy, np.float64) - volume.origin[:2]) / volume.voxel_size).astype(int)
    nx, ny, _ = volume.shape
    if not (0 <= ix < nx and 0 <= iy < ny) or not volume.occupancy[ix, iy].any():
        return False
    column = volume.occupancy[ix, iy]
    first = _first_roomy_run(column)
    run = int(np.argmin(column[first:])) if not column[first:].all() else len(column) - first
    lo, hi = volume.occupied_bounds()
    depth = BRIDGE_DEPTH * size
    return run * volume.voxel_size < depth and float((hi - lo)[:2].max()) > 4.0 * depth


def _over_legs(volume, target, size) -> bool:
    """True when the crown over the root begins in its upper half while the crown below that
    height stands away from the trunk (an arch's legs): a trunk up to the top would fill them
    only with limbs hanging down."""
    lo, hi = volume.occupied_bounds()
    if target[2] - lo[2] <= 0.5 * (hi[2] - lo[2]):
        return False
    cells, _ = volume.inside_sample()  # (every cell up to 2M, else every s-th)
    low = cells[cells[:, 2] < target[2] - BRIDGE_DEPTH * size]
    if len(low) < 0.1 * len(cells):
        return False
    return bool(np.hypot(*(low[:, :2] - target[:2]).T).min() > BRIDGE_DEPTH * size)


#: the trunk's leader goes on up until at least this many attraction points pull on it
LEADER_POINTS = 3


def _leader_to_points(volume, start, leader, top, step, points, reach):
    """The leader, longer while fewer than LEADER_POINTS points lie within ``reach`` of it and the
    way on up stays inside the crown: with sparse points over a thin stem (a lollipop's stick at
    100 points) the trunk's top is otherwise out of every point's reach and nothing grows."""
    # the leader is vertical: a point comes into reach once the leader's top passes this height
    across = np.hypot(points[:, 0] - start[0], points[:, 1] - start[1])
    rise = np.sqrt(np.maximum(reach * reach - across * across, 0.0))
    height = np.where(across < reach, np.maximum(points[:, 2] - rise, start[2]), np.inf)
    tops = np.append(start[2], leader[:, 2])
    if (height <= tops[-1]).sum() >= LEADER_POINTS:
        return leader
    longer = _leader(volume, start, top, step)
    counts = np.searchsorted(np.sort(height), longer[:, 2], side="right")
    enough = np.flatnonzero(counts >= LEADER_POINTS)
    keep = int(enough[0]) + 1 if len(enough) else len(longer)
    return longer[:max(keep, len(leader))]


def build_trunk(volume, root, target, params: Params, size, lo, hi, max_length, phase=0.0, reach=0.0,
                points=None):
    """(trunk nodes, their parents, their formula-2 levels), root first: straight up from the
    root to the crown entry ``target`` in at most MAX_TRUNK_SEGMENTS pieces, then on up as a
    leader; under a ring, a thin bridge or an arch's top (``ring_fork``) straight up to a fork
    and from there one straight limb to each part of the crown."""
    bridge = _first_run_thin(volume, root[:2], size) or _over_legs(volume, target, size)
    ring = params.ring_fork and (_column_empty(volume, root[:2]) or bridge)
    if ring:
        fork, targets = ring_limbs(volume, root, phase, clear=BRIDGE_DEPTH * size if bridge else 0.0)
        if one_sided_legs(volume, root, targets):
            ring = False
            root, target = under_upper_crown(volume, root)
    if ring:
        pieces = [root[None], _line(root, fork, max_length, MAX_TRUNK_SEGMENTS)]
        parents = list(range(-1, len(pieces[1])))
        fork_index = len(pieces[1])
        for t in targets:
            limb = _line(fork, t, max_length, MAX_TRUNK_SEGMENTS)
            first = sum(len(x) for x in pieces)
            parents += [fork_index] + list(range(first, first + len(limb) - 1))
            pieces.append(limb)
        trunk = np.vstack(pieces)
        parents = np.asarray(parents, np.int32)
    else:
        # (a crown starting at the ground under the root, a ball lying on it, has its first cell a hair
        # beside the root: a trunk piece to it was a stub of 0.2 mm lying flat, a 90 degree kink in the stem)
        rises = target[2] - root[2] >= TRUNK_STUB * max_length
        below = _line(root, target, max_length, MAX_TRUNK_SEGMENTS) if rises else np.empty((0, 3))
        leader = _leader(volume, target, lo[2] + params.leader_height * (hi[2] - lo[2]), max_length)
        if params.leader_height > 0.0 and points is not None:
            leader = _leader_to_points(volume, target, leader, hi[2], max_length, points, reach)
        trunk = np.vstack([root[None], below, leader])
        parents = np.arange(-1, len(trunk) - 1, dtype=np.int32)
    if params.reach_parts:
        # a branch never grows out of the crown (stay_inside), so any gap parts it; else the
        # points pull across gaps narrower than half their reach
        block = volume.voxel_size if params.stay_inside else 0.5 * reach
        trunk, parents = _with_part_limbs(volume, trunk, parents, block, max_length)
    depth = np.zeros(len(trunk), np.int32)
    for i in range(1, len(trunk)):
        depth[i] = depth[parents[i]] + 1
    levels = depth if not params.levels_from_crown else np.zeros(len(trunk), np.int32)
    return trunk, parents, levels


#: a separate part of the crown holding less than this share of it gets no limb of its own (a stray
#: island of voxels)
PART_SHARE = 0.005
#: the part labelling works on blocks of cells, at most this many across the crown's grid
_MAX_BLOCKS = 64


def crown_parts(volume, block):
    """(labels, f): the crown's cells grouped f x f x f into blocks about ``block`` wide (at most
    _MAX_BLOCKS across), each inside block labelled with its part (label_blocks). Parts closer
    than a block are one part."""
    shape = np.asarray(volume.shape)
    f = max(int(block / volume.voxel_size), -(-int(shape.max()) // _MAX_BLOCKS), 1)
    return label_blocks(block_any(volume.occupancy, f)), f


def label_blocks(inside, diagonal=False):
    """Each True cell of a 3-d grid labelled with its part (a positive id, 0 outside): cells sharing
    a face are one part, and with ``diagonal`` also cells touching at an edge or a corner. Every pass
    gives each straight run of cells along one axis its largest label, axis after axis (and, with
    ``diagonal``, then each cell its 26 neighbours' largest), until nothing changes: a few passes of
    O(cells) numpy, however long the runs. Every cell ends with its part's largest label, whatever
    the order of the passes."""
    labels = np.where(inside, np.arange(1, inside.size + 1, dtype=np.int64).reshape(inside.shape), 0)
    while True:
        labels, changed = _spread_runs(labels, inside.shape)
        if diagonal:
            spread = _spread_neighbours(labels, inside)
            changed = changed or not np.array_equal(spread, labels)
            labels = spread
        if not changed:
            return np.ascontiguousarray(labels)


def _spread_runs(labels, shape):
    """(labels, changed): each straight run of labelled cells along each axis in turn given its
    largest label."""
    changed = False
    for axis in range(3):
        rows = np.moveaxis(labels, axis, -1).reshape(-1, shape[axis])
        mask = rows > 0
        start = mask & ~np.pad(mask, ((0, 0), (1, 0)))[:, :-1]  # a run begins
        flat, begins = rows[mask], np.flatnonzero(start[mask])
        if not len(begins):
            continue
        run_max = np.maximum.reduceat(flat, begins)
        spread = np.repeat(run_max, np.diff(np.append(begins, len(flat))))
        if np.any(spread != flat):
            changed = True
            rows = rows.copy()
            rows[mask] = spread
            labels = np.moveaxis(rows.reshape(np.moveaxis(labels, axis, -1).shape), -1, axis)
    return labels, changed


def _spread_neighbours(labels, inside):
    """Each inside cell given the largest label among itself and its 26 neighbours (the runs' pass
    spreads along straight lines only: this crosses at edges and corners). Alone it took one pass a
    cell of a part's length: 0.1 s on a thin shell of blocks round a whole crown."""
    shape = inside.shape
    pad = np.pad(labels, 1)
    spread = labels.copy()
    for dx in range(3):
        for dy in range(3):
            for dz in range(3):
                np.maximum(spread, pad[dx:dx + shape[0], dy:dy + shape[1], dz:dz + shape[2]], out=spread)
    spread[~inside] = 0
    return spread


def far_part_limbs(volume, nodes, block, reached_by=None, with_parts=False):
    """[(node, target)]: one straight limb from the nearest of ``nodes`` (the trunk and its limbs,
    the main axes) to each separate part of the crown (crown_parts) that none of ``reached_by``
    (default: ``nodes``) lies in (a pom-pom above the main crown, a cloud beside it), largest part
    first; node ``len(nodes) + i`` is limb i's end, which can carry the next. Growth alone never
    crosses a gap wider than the points' reach, so such a part stays bare. ``with_parts`` adds each
    part's blocks and their width in cells (``_part_cells`` makes its cells: a grid the crown's size
    each, 134 MB at detail 512, so one at a time) to its tuple."""
    labels, f = crown_parts(volume, block)
    parts, sizes = np.unique(labels[labels > 0], return_counts=True)
    if len(parts) < 2:
        return []
    width = f * volume.voxel_size
    index = np.floor((np.asarray(nodes if reached_by is None else reached_by) - volume.origin) / width).astype(int)
    ok = np.all((index >= 0) & (index < labels.shape), axis=1)
    reached = set(labels[tuple(index[ok].T)].tolist()) - {0}
    cells = np.argwhere(labels > 0)
    centres = volume.origin + (cells + 0.5) * width
    owner = labels[tuple(cells.T)]
    candidates = [np.asarray(p, np.float64) for p in nodes]
    limbs = []
    for part in parts[np.argsort(-sizes, kind="stable")]:
        if part in reached or sizes[parts == part][0] < PART_SHARE * sizes.sum():
            continue
        mine = centres[owner == part]
        here = np.asarray(candidates)
        d2 = ((here[:, None, :] - mine[None, :, :]) ** 2).sum(axis=2)
        node, nearest = np.unravel_index(int(np.argmin(d2)), d2.shape)
        target = _nearest_inside(volume, cells[owner == part][nearest], f, here[node])
        limbs.append((int(node), target) + ((labels == part, f) if with_parts else ()))
        candidates.append(target)
        reached.add(part)
    return limbs


def _part_cells(volume, blocks, f):
    """The crown's cells inside the ``blocks`` (a block grid, f cells a side)."""
    fine = blocks.repeat(f, axis=0).repeat(f, axis=1).repeat(f, axis=2)
    nx, ny, nz = volume.shape
    return np.ascontiguousarray(fine[:nx, :ny, :nz] & volume.occupancy)


def _nearest_inside(volume, block, f, point):
    """Centre of the inside cell of block ``block`` (f cells a side) nearest to ``point``."""
    lo = np.asarray(block) * f
    sub = volume.occupancy[lo[0]:lo[0] + f, lo[1]:lo[1] + f, lo[2]:lo[2] + f]
    cells = volume.origin + (np.argwhere(sub) + lo + 0.5) * volume.voxel_size
    return cells[np.argmin(((cells - point) ** 2).sum(axis=1))]


def _with_part_limbs(volume, trunk, parents, block, max_length):
    """The trunk and its parents with a straight limb to each separate part of the crown, parts
    closer than ``block`` counting as one (far_part_limbs)."""
    pieces, parents = [trunk], list(parents)
    rows = list(range(len(trunk)))  # far_part_limbs' node -> trunk row (a limb's end carries the next)
    count = len(trunk)
    for node, target in far_part_limbs(volume, trunk, block):
        start = trunk[node] if node < len(trunk) else pieces[node - len(trunk) + 1][-1]
        limb = _line(start, target, max_length, 4 * MAX_TRUNK_SEGMENTS)
        parents += [rows[node]] + list(range(count, count + len(limb) - 1))
        pieces.append(limb)
        count += len(limb)
        rows.append(count - 1)
    return np.vstack(pieces), np.asarray(parents, np.int32)


def _crown_mask(volume, on):
    """(occupancy as uint8, origin, voxel size) for the kernels' inside test; a 0-sized grid
    (nothing is refused) when ``on`` is False."""
    if not on:
        return np.zeros((0, 0, 0), np.uint8), np.zeros(3), 1.0
    return (np.ascontiguousarray(volume.occupancy, dtype=np.uint8), np.asarray(volume.origin, np.float64),
            float(volume.voxel_size))


def _tip_turn_cos(params: Params, volume, kill) -> float:
    """The cosine of TIP_TURN, or -2 (no limit) for the thesis' rule (straightness 0) and for
    sparse points."""
    spacing = (volume.volume / params.attraction_points) ** (1.0 / 3.0)
    if params.straightness <= 0.0 or spacing > SPARSE_SPACING * kill:
        return -2.0
    return math.cos(TIP_TURN)


def _branch_scale(params: Params) -> float:
    """The share of a side branch's pull angle it leaves at: branch_angle / 90 degrees, yielding
    to the tropism as that grows (a tropism of length 1 or more turns the rule off), since a
    strong tropism bends the limbs itself and both together wind the main limbs into coils."""
    scale = min(params.branch_angle / (0.5 * math.pi), 1.0)
    pull = min(float(np.linalg.norm(params.tropism)), 1.0)
    return scale + (1.0 - scale) * pull


def prepare(volume, params: Params, rng) -> Setup:
    check(params)
    lo, hi = volume.occupied_bounds()
    size = float((hi - lo).max())
    ground, root = ground_and_root(volume, params.trunk_length)
    crown = volume.sample(params.attraction_points, rng)
    # The trunk rises straight up to where the crown begins above the root (the fractal's
    # rule), or, for a crown with a hole over the root (a flat torus), to its nearest cell.
    from .fractal import crown_start
    target = crown_start(volume, root[:2])
    kill = params.kill_distance * size
    min_length = params.min_branch_length * size
    max_length = params.max_branch_length * size
    phase = float(rng.uniform(0.0, 2.0 * np.pi))  # drawn after the points: they stay the same
    # Sparse points still reach each other (the thesis' figure 5 grows with 100): the radius
    # is at least twice the mean spacing of the points.
    reach = max(params.influence_radius * size,
                _REACH_SPACINGS * (volume.volume / params.attraction_points) ** (1.0 / 3.0))
    trunk, trunk_parents, levels = build_trunk(volume, root, target, params, size, lo, hi, max_length, phase,
                                               reach, crown)
    resource = params.growth == "resource"
    return Setup(
        points=np.ascontiguousarray(crown),
        root=root.astype(np.float64),
        trunk=trunk,
        trunk_parents=trunk_parents,
        levels=levels,
        crown_size=size,
        crown_bottom=float(lo[2]),
        influence_radius=reach,
        kill_distance=kill,
        min_length=min_length,
        max_length=max_length,
        spacing=params.min_spacing,
        tropism=np.asarray(params.tropism, dtype=np.float64),
        max_nodes=params.max_nodes,
        stall_iterations=params.stall_iterations,
        cos_fork=float(np.cos(params.min_fork_angle)) if params.min_fork_angle > 0 else 2.0,
        branch_scale=_branch_scale(params),
        straightness=float(params.straightness),
        crown=_crown_mask(volume, params.stay_inside),
        shoot=MAX_SHOOT if resource else 1,
        apical_control=float(params.apical_control),
        vigor=float(params.vigor),
        tip_turn_cos=_tip_turn_cos(params, volume, kill),
    )


def _skeleton(setup: Setup, positions, parents, depth) -> Skeleton:
    skeleton = Skeleton(positions, parents, depth=depth, validate=False)
    # Radii: da Vinci (exponent 2) and the growth-age taper, with tips a tenth of the shortest segment, so the tree
    # is drawable as it comes; the radii module may overwrite them.
    skeleton.radii = tapered_radii(skeleton, tip_radius=0.1 * setup.min_length)
    if setup.straightness > 0.0:  # (the thesis' rule keeps its own tree)
        skeleton.positions = eased_corners(skeleton, setup.crown)
    return skeleton


#: a thick limb (at least this share of the trunk's base radius) ...
EASE_THICK = 0.2
#: ... turning more than this at one node into the child that carries it on gets its corner rounded
EASE_ANGLE = math.radians(45.0)
#: ... when that child carries on the limb: at least this share of the node's children's wood (r^2)
EASE_LEADS = 0.6
#: the most rounding passes (each moves a corner node half way to its neighbours' middle)
EASE_PASSES = 8


def eased_corners(skeleton, crown) -> np.ndarray:
    """The positions with each sharp corner of thick wood rounded: where a limb at least EASE_THICK
    of the trunk's base turns more than EASE_ANGLE at a node into the thickest child that carries it
    on (EASE_LEADS of the wood; not a fork), the node moves
    half way to the middle of its parent and that child, a few passes over, when the node and every
    segment it ends stays inside the crown (``crown``: occupancy, origin, voxel size; a 0-sized grid
    refuses nothing). A shoot that met the crown's wall and went on at right angles (a cascade's
    arch, a ring on a post, a chair's seat to its back) read as an elbow, not a bend."""
    pos = skeleton.positions.copy()
    parents, radii = skeleton.parents.astype(np.int64), skeleton.radii
    n = len(pos)
    if n < 3:
        return pos
    lead = np.full(n, -1, np.int64)
    by_radius = 1 + np.argsort(radii[1:], kind="stable")
    lead[parents[by_radius]] = by_radius  # (the thickest child written last)
    wood = np.zeros(n)
    np.add.at(wood, parents[1:], radii[1:] ** 2)
    thick = radii >= EASE_THICK * radii[0]
    corner = np.flatnonzero(thick & (lead >= 0) & (np.arange(n) > 0))
    # (a fork, where the thickest child carries less than EASE_LEADS of the wood, keeps its place)
    corner = corner[thick[lead[corner]] & (radii[lead[corner]] ** 2 >= EASE_LEADS * wood[corner])]
    for _ in range(EASE_PASSES):
        p, c = parents[corner], lead[corner]
        a, b = pos[corner] - pos[p], pos[c] - pos[corner]
        na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        sharp = (a * b).sum(1) < math.cos(EASE_ANGLE) * na * nb
        moving = np.zeros(n, np.bool_)
        moving[corner[sharp]] = True
        moving[corner[sharp]] &= ~moving[p[sharp]]  # (one of two neighbours a pass: each sees the other still)
        v = np.flatnonzero(moving)
        if len(v) == 0:
            break
        moved = pos.copy()
        moved[v] = 0.5 * pos[v] + 0.25 * (pos[parents[v]] + pos[lead[v]])
        kids = np.flatnonzero(moving[parents[1:]]) + 1  # every segment from a moved node, and to it
        ok = np.ones(n, np.bool_)
        ok[v] = _segments_inside(crown, moved[parents[v]], moved[v])
        np.logical_and.at(ok, parents[kids], _segments_inside(crown, moved[parents[kids]], moved[kids]))
        pos[v[ok[v]]] = moved[v[ok[v]]]
    return pos


def _segments_inside(crown, a, b, samples=8):
    """Per segment a -> b, True when its points a ``samples``-th apart (and b) lie in the crown."""
    occ, origin, h = crown
    if occ.shape[0] == 0:
        return np.ones(len(a), np.bool_)
    t = np.arange(1, samples + 1) / samples
    q = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    cell = np.floor((q - origin) / h).astype(np.int64)
    shape = np.asarray(occ.shape)
    within = np.all((cell >= 0) & (cell < shape), axis=2)
    cell = np.clip(cell, 0, shape - 1)
    return (within & (occ[cell[..., 0], cell[..., 1], cell[..., 2]] > 0)).all(1)


def grow(volume, params: Params, rng, progress=None) -> Skeleton:
    """Grow a space-colonization tree into ``volume`` (grid-accelerated)."""
    skeleton, _ = grow_with_stats(volume, params, rng, progress=progress)
    return skeleton


def grow_with_stats(volume, params: Params, rng, use_reference: bool = False, progress=None):
    """(Skeleton, iterations); ``use_reference`` runs the O(nodes x points) version."""
    s = prepare(volume, params, rng)
    keep = min(len(s.trunk), s.max_nodes)
    trunk = np.ascontiguousarray(s.trunk[:keep])
    trunk_parents = np.ascontiguousarray(s.trunk_parents[:keep])
    levels = np.ascontiguousarray(s.levels[:keep])
    rules = (s.influence_radius, s.kill_distance, s.min_length, s.max_length, s.tropism, s.spacing, s.max_nodes,
             s.stall_iterations, s.cos_fork, s.branch_scale, s.straightness, *s.crown, s.shoot, s.apical_control,
             s.vigor, s.tip_turn_cos)
    if use_reference:
        positions, parents, depth, iterations = _colonize_reference(s.points, trunk, trunk_parents, levels, *rules)
    else:
        positions, parents, depth, iterations = _colonize_grid(s.points, trunk, trunk_parents, levels, *rules,
                                                               Progress(progress))
    return _skeleton(s, positions, parents, depth), int(iterations)


def grow_reference(volume, params: Params, rng) -> Skeleton:
    """The same tree as ``grow``, by brute force: every point against every node."""
    return grow_with_stats(volume, params, rng, use_reference=True)[0]


# -- kernels shared by both versions (identical arithmetic keeps them bit-identical) ------------
@numba.njit(cache=True, nogil=True, inline="always")
def _dist2(ax, ay, az, bx, by, bz):
    dx = ax - bx
    dy = ay - by
    dz = az - bz
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True, nogil=True, inline="always")
def _pull(px, py, pz, vx, vy, vz):
    """Unit vector node -> point in fixed point: integer sums do not depend on order."""
    dx = px - vx
    dy = py - vy
    dz = pz - vz
    inv = _FIXED_SCALE / math.sqrt(dx * dx + dy * dy + dz * dz)
    return np.int64(round(dx * inv)), np.int64(round(dy * inv)), np.int64(round(dz * inv))


@numba.njit(cache=True, nogil=True)
def _add_pull(acc, node, pos, point):
    px, py, pz = _pull(point[0], point[1], point[2], pos[node, 0], pos[node, 1], pos[node, 2])
    acc[node, 0] += px
    acc[node, 1] += py
    acc[node, 2] += pz


@numba.njit(cache=True, nogil=True, inline="always")
def _branch_length(depth, min_length, max_length):
    """Formula 2: min + (max - min) / (1 + e^(depth - 10))."""
    return min_length + (max_length - min_length) / (1.0 + math.exp(depth - 10.0))


@numba.njit(cache=True, nogil=True)
def _fork_ok(v, x, y, z, pos, parent, child, sibling, cos_fork):
    """True when the segment v -> (x, y, z) leaves v at least the fork angle away from
    every child v already has, and from the side branches of the nodes just below and above
    v on its axis (its parent, its oldest child), so two limbs never leave together side by
    side (cos_fork > 1 turns the rule off)."""
    if cos_fork > 1.0:
        return True
    ax, ay, az = x - pos[v, 0], y - pos[v, 1], z - pos[v, 2]
    na = math.sqrt(ax * ax + ay * ay + az * az)
    lead = -1
    c = child[v]
    while c >= 0:
        if lead < 0 or c < lead:
            lead = c
        c = sibling[c]
    for k in range(3):  # v itself, the node below, the node above
        u = v if k == 0 else (parent[v] if k == 1 else lead)
        if u < 0:
            continue
        c = child[u]
        while c >= 0:
            if not (k == 1 and c == v):
                bx, by, bz = pos[c, 0] - pos[u, 0], pos[c, 1] - pos[u, 1], pos[c, 2] - pos[u, 2]
                nb = math.sqrt(bx * bx + by * by + bz * bz)
                if ax * bx + ay * by + az * bz > cos_fork * na * nb:
                    return False
            c = sibling[c]
    return True


@numba.njit(cache=True, nogil=True)
def _new_tip(node, acc, pos, depth, tropism, min_length, max_length, parent, child, branch_scale, straight,
             turn_cos):
    """(ok, x, y, z, length) of the node that ``node`` grows from its summed pulls. A side
    branch (``node`` has a child already) leaves the node's own axis at ``branch_scale`` times
    the angle its pull makes with that axis (1: straight at the pull); a tip adds ``straight``
    times its own axis to the pull (0: straight at the pull), and a crown tip (level > 0) does not
    grow when that direction turns further from its axis than ``turn_cos`` (a cosine) allows."""
    nx = acc[node, 0] / _FIXED_SCALE
    ny = acc[node, 1] / _FIXED_SCALE
    nz = acc[node, 2] / _FIXED_SCALE
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-9:  # pulls cancel out: no direction to grow in
        return False, 0.0, 0.0, 0.0, 0.0
    nx = nx / norm + tropism[0]
    ny = ny / norm + tropism[1]
    nz = nz / norm + tropism[2]
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-9:  # tropism cancels the pull
        return False, 0.0, 0.0, 0.0, 0.0
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    if straight > 0.0 and child[node] < 0 and parent[node] >= 0:
        # a tip goes on partly along its own axis (the bud's direction), so limbs arc, not zigzag
        p = parent[node]
        ux, uy, uz = pos[node, 0] - pos[p, 0], pos[node, 1] - pos[p, 1], pos[node, 2] - pos[p, 2]
        un = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
        ux, uy, uz = ux * un, uy * un, uz * un
        # full weight for a pull ahead, none for one square to the axis or behind it: a tip that
        # passed its points turns to them at once instead of looping round
        ahead = max(nx * ux + ny * uy + nz * uz, 0.0)
        w = straight * ahead * ahead
        nx, ny, nz = nx + ux * w, ny + uy * w, nz + uz * w
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-9:
            return False, 0.0, 0.0, 0.0, 0.0
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        if depth[node] > 0 and nx * ux + ny * uy + nz * uz < turn_cos:
            # the points left beside or behind a tip that passed between them would wind it round
            # them one sharp turn a segment (a pig-tail); a shoot does not turn so: the tip stops
            # (the trunk's top, level 0, still turns into the crown)
            return False, 0.0, 0.0, 0.0, 0.0
    if branch_scale < 1.0 and child[node] >= 0:
        p = parent[node]
        ux, uy, uz = 0.0, 0.0, 1.0
        if p >= 0:
            ux, uy, uz = pos[node, 0] - pos[p, 0], pos[node, 1] - pos[p, 1], pos[node, 2] - pos[p, 2]
            un = math.sqrt(ux * ux + uy * uy + uz * uz)
            ux, uy, uz = ux / un, uy / un, uz / un
        c = nx * ux + ny * uy + nz * uz
        wx, wy, wz = nx - c * ux, ny - c * uy, nz - c * uz
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn < 1e-9:  # pulled straight along the axis: no side to branch to
            return False, 0.0, 0.0, 0.0, 0.0
        turn = math.acos(min(max(c, -1.0), 1.0)) * branch_scale
        cs, sn = math.cos(turn), math.sin(turn) / wn
        nx, ny, nz = ux * cs + wx * sn, uy * cs + wy * sn, uz * cs + wz * sn
    length = _branch_length(depth[node] + 1, min_length, max_length)  # depth: the formula-2 level
    return True, pos[node, 0] + nx * length, pos[node, 1] + ny * length, pos[node, 2] + nz * length, length


@numba.njit(cache=True, nogil=True)
def _in_thick_crown(v, pos, occ, origin, h):
    """True when the crown reaches THICK_CELLS cells from node v along at least five of the six
    axis directions: v is not in a thin part (a handle, an ear), where a tip must turn to follow
    it. Always true without a crown grid (stay_inside off)."""
    if occ.shape[0] == 0:
        return True
    i0 = int(math.floor((pos[v, 0] - origin[0]) / h))
    j0 = int(math.floor((pos[v, 1] - origin[1]) / h))
    k0 = int(math.floor((pos[v, 2] - origin[2]) / h))
    outside = 0
    for axis in range(3):
        for sign in (-1, 1):
            i, j, k = i0, j0, k0
            if axis == 0:
                i += sign * THICK_CELLS
            elif axis == 1:
                j += sign * THICK_CELLS
            else:
                k += sign * THICK_CELLS
            if not (0 <= i < occ.shape[0] and 0 <= j < occ.shape[1] and 0 <= k < occ.shape[2]) or occ[i, j, k] == 0:
                outside += 1
    return outside <= 1


@numba.njit(cache=True, nogil=True)
def _allocate(n, parent, child, sibling, lit, apical, vigor, qsub, flow, bud):
    """Borchert-Honda resource allocation (as extended by Palubicki et al. 2009): bud[v] is the
    resource of node v's own bud. A node's bud is lit (``lit[v]`` > 0) when it has free space
    (attraction points pull on it). Light is summed from the buds down to the root, the root
    gets ``vigor`` x all of it, and at each node the resource coming up splits between the main
    axis (the oldest child, on a tip the node's own bud) and the side (the other children and
    an inner node's own bud) as apical x Q_main : (1 - apical) x Q_side, each side's part
    shared by light."""
    for v in range(n):
        qsub[v] = 1.0 if lit[v] > 0 else 0.0
    for v in range(n - 1, 0, -1):
        qsub[parent[v]] += qsub[v]
    flow[0] = vigor * qsub[0]
    for v in range(n):
        bud[v] = 0.0
        c = child[v]
        if qsub[v] == 0.0:
            while c >= 0:
                flow[c] = 0.0
                c = sibling[c]
            continue
        own = 1.0 if lit[v] > 0 else 0.0
        lead = -1
        while c >= 0:
            if lead < 0 or c < lead:
                lead = c
            c = sibling[c]
        if lead < 0:  # a tip: its bud is the main axis
            bud[v] = flow[v]
            continue
        q_main = qsub[lead]
        q_side = qsub[v] - q_main
        weight = apical * q_main + (1.0 - apical) * q_side
        if weight <= 0.0:  # apical 0 or 1 with light on one side only: it all goes there
            share = 1.0 if q_side == 0.0 else 0.0
        else:
            share = apical * q_main / weight
        main = flow[v] * share
        side = flow[v] - main
        flow[lead] = main
        c = child[v]
        while c >= 0:
            if c != lead:
                flow[c] = side * qsub[c] / q_side if q_side > 0.0 else 0.0
            c = sibling[c]
        bud[v] = side * own / q_side if q_side > 0.0 else 0.0


# Array growth and copies as plain loops: numpy's generic helpers (concatenate, diff,
# tuple shapes) multiply numba's first-use compile time.
@numba.njit(cache=True, nogil=True)
def _enlarge1(a, capacity):
    out = np.zeros(capacity, a.dtype)
    for i in range(a.shape[0]):
        out[i] = a[i]
    return out


@numba.njit(cache=True, nogil=True)
def _enlarge3(a, capacity):
    out = np.zeros((capacity, 3), a.dtype)
    for i in range(a.shape[0]):
        for k in range(3):
            out[i, k] = a[i, k]
    return out


# Grid set-up is plain numpy (O(points), vectorized, nothing for numba to compile); the
# arithmetic is the kernels' own, so cells come out bit for bit as _cell_index finds them.
def _grid_frame(points, trunk, cell):
    """(lower corner, cell size, dims) of a grid over the points and the trunk nodes."""
    lo = np.minimum(points.min(axis=0), trunk.min(axis=0)) if len(points) else trunk.min(axis=0)
    hi = np.maximum(points.max(axis=0), trunk.max(axis=0)) if len(points) else trunk.max(axis=0)
    extent = [float(hi[k] - lo[k]) for k in range(3)]
    while ((extent[0] // cell + 1) * (extent[1] // cell + 1) * (extent[2] // cell + 1)) > _MAX_GRID_CELLS:
        cell *= 1.25
    dims = np.array([int(e // cell) + 1 for e in extent], np.int64)
    return lo, cell, dims


def _cell_keys(points, lo, cell, dims):
    """_cell_index of every row of ``points``."""
    axis = [np.clip(np.floor((points[:, k] - lo[k]) / cell).astype(np.int64), 0, dims[k] - 1) for k in range(3)]
    return (axis[0] * dims[1] + axis[1]) * dims[2] + axis[2]


def _bin_points(points, lo, cell, dims):
    """Stable sort of the points by cell: (sorted points, cell_start)."""
    key = _cell_keys(points, lo, cell, dims)
    ncell = int(dims[0] * dims[1] * dims[2])
    start = np.zeros(ncell + 1, np.int64)
    np.cumsum(np.bincount(key, minlength=ncell), out=start[1:])
    return points[np.argsort(key, kind="stable")], start


@numba.njit(cache=True, nogil=True, inline="always")
def _axis_cell(x, lo, cell, n):
    c = int(math.floor((x - lo) / cell))
    return min(max(c, 0), n - 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _cell_index(x, y, z, lo, cell, dims):
    return ((_axis_cell(x, lo[0], cell, dims[0]) * dims[1] + _axis_cell(y, lo[1], cell, dims[1])) * dims[2]
            + _axis_cell(z, lo[2], cell, dims[2]))


@numba.njit(cache=True, nogil=True, inline="always")
def _gap(x, lo, cell, c):
    """Distance along one axis from x to cell c's slab (0 inside it)."""
    low = lo + c * cell
    return max(low - x, 0.0, x - (low + cell))


@numba.njit(cache=True, nogil=True)
def _claim(v, pos, slots, start, alive_count, cell_max_d2, nearest, pull, acc, pulls, lo, cell, dims, r2, k2):
    """New node ``v`` kills the live points within the kill distance and becomes the
    nearest node of those it beats within the influence radius, moving their pulls
    between the nodes' running sums. Returns the number of points killed.

    ``slots`` rows are (x, y, z, squared distance to the nearest node, point id), packed
    per cell with the live points first; ``cell_max_d2`` bounds each cell's distances
    from above, so a cell farther from ``v`` than that bound cannot change."""
    vx, vy, vz = pos[v, 0], pos[v, 1], pos[v, 2]
    r = math.sqrt(r2)
    killed = 0
    x0, x1 = _axis_cell(vx - r, lo[0], cell, dims[0]), _axis_cell(vx + r, lo[0], cell, dims[0])
    y0, y1 = _axis_cell(vy - r, lo[1], cell, dims[1]), _axis_cell(vy + r, lo[1], cell, dims[1])
    z0, z1 = _axis_cell(vz - r, lo[2], cell, dims[2]), _axis_cell(vz + r, lo[2], cell, dims[2])
    for cx in range(x0, x1 + 1):
        gx = _gap(vx, lo[0], cell, cx)
        for cy in range(y0, y1 + 1):
            gy = _gap(vy, lo[1], cell, cy)
            for cz in range(z0, z1 + 1):
                gz = _gap(vz, lo[2], cell, cz)
                c = (cx * dims[1] + cy) * dims[2] + cz
                gap2 = gx * gx + gy * gy + gz * gz
                if gap2 >= r2 or gap2 >= cell_max_d2[c]:
                    continue
                base = start[c]
                count = alive_count[c]
                worst = 0.0
                j = base
                while j < base + count:
                    d2 = _dist2(slots[j, 0], slots[j, 1], slots[j, 2], vx, vy, vz)
                    if d2 < r2 and d2 < slots[j, 3]:
                        i = np.int64(slots[j, 4])
                        old = nearest[i]
                        if old >= 0:
                            for k in range(3):
                                acc[old, k] -= pull[i, k]
                            pulls[old] -= 1
                        if d2 < k2:
                            # Swap-remove: the cell's live points stay packed at its front.
                            killed += 1
                            count -= 1
                            last = base + count
                            for k in range(5):
                                slots[j, k], slots[last, k] = slots[last, k], slots[j, k]
                            continue
                        # Strict <: on a tie the older (lower-index) node keeps the point.
                        nearest[i] = v
                        slots[j, 3] = d2
                        px, py, pz = _pull(slots[j, 0], slots[j, 1], slots[j, 2], vx, vy, vz)
                        pull[i, 0], pull[i, 1], pull[i, 2] = px, py, pz
                        acc[v, 0] += px
                        acc[v, 1] += py
                        acc[v, 2] += pz
                        pulls[v] += 1
                    worst = max(worst, slots[j, 3])
                    j += 1
                alive_count[c] = count
                cell_max_d2[c] = worst
    return killed


@numba.njit(cache=True, nogil=True)
def _crowded(x, y, z, s2, pos, head, link, lo, cell, dims):
    """True when a node lies closer than sqrt(s2) to (x, y, z)."""
    s = math.sqrt(s2)
    x0, x1 = _axis_cell(x - s, lo[0], cell, dims[0]), _axis_cell(x + s, lo[0], cell, dims[0])
    y0, y1 = _axis_cell(y - s, lo[1], cell, dims[1]), _axis_cell(y + s, lo[1], cell, dims[1])
    z0, z1 = _axis_cell(z - s, lo[2], cell, dims[2]), _axis_cell(z + s, lo[2], cell, dims[2])
    for cx in range(x0, x1 + 1):
        for cy in range(y0, y1 + 1):
            for cz in range(z0, z1 + 1):
                j = head[(cx * dims[1] + cy) * dims[2] + cz]
                while j >= 0:
                    if _dist2(pos[j, 0], pos[j, 1], pos[j, 2], x, y, z) < s2:
                        return True
                    j = link[j]
    return False


def _trunk_links(parents):
    """(depth, first child, next sibling) of the trunk nodes, children linked newest first as
    the kernels link them."""
    k = len(parents)
    depth = np.zeros(k, np.int32)
    child = np.full(k, -1, np.int32)
    sibling = np.full(k, -1, np.int32)
    for i in range(1, k):
        depth[i] = depth[parents[i]] + 1
        sibling[i], child[parents[i]] = child[parents[i]], i
    return depth, child, sibling


def _colonize_grid(points, trunk, trunk_parents, levels, radius, kill, min_length, max_length, tropism, spacing,
                   max_nodes, stall_limit, cos_fork, branch_scale, straight, occ, occ_origin, occ_h, shoot, apical, vigor,
                   tip_turn_cos, progress):
    """(positions, parents, depth, iterations) of the grid version, grown from the ``trunk``
    nodes (root first, with their ``trunk_parents``) with formula-2 ``levels``.

    All arrays are made here in numpy, so the kernel holds the growth loop alone: every
    allocation numba compiles adds to the first run's wait. The kernel runs in chunks of
    iterations sized to about 0.05 s, reporting ``progress`` (used-up points) after each.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    k = len(trunk)
    # Half-radius cells: the cells a node's influence ball touches hold ~3x fewer points
    # than the 27 radius-sized cells around it.
    lo, cell, dims = _grid_frame(points, trunk, radius / _CELLS_PER_RADIUS)
    pts, start = _bin_points(points, lo, cell, dims)
    p = len(pts)
    slots = np.empty((p, 5))
    slots[:, :3] = pts
    slots[:, 3] = np.inf
    slots[:, 4] = np.arange(p)  # ids are exact in float64
    ncell = len(start) - 1
    cells = (start, np.diff(start), np.full(ncell, np.inf))  # start, alive_count, cell_max_d2
    points_state = (slots, np.full(p, -1, np.int32), np.empty((p, 3), np.int64))  # + nearest, pull
    head = np.full(ncell, -1, np.int32)  # first node in each grid cell, then linked by ``link``
    link = np.full(k, -1, np.int32)
    for i, key in enumerate(_cell_keys(trunk, lo, cell, dims)):
        link[i], head[key] = head[key], i
    depth, child, sibling = _trunk_links(trunk_parents)
    nodes = _with_room(_NodeArrays(trunk.copy(), np.zeros((k, 3), np.int64), np.asarray(trunk_parents, np.int32).copy(),
                                   depth, link, np.zeros(k, np.int64), np.asarray(levels, np.int32).copy(), child,
                                   sibling, np.zeros(k), np.zeros(k), np.zeros(k)),
                       min(int(max_nodes), max(4096, k)))
    frame = (lo, float(cell), dims)
    r2, k2 = float(radius) * float(radius), float(kill) * float(kill)
    # The trunk's first claims are not an iteration.
    killed = 0
    for v in range(k):
        killed += _claim(v, nodes.pos, slots, start, cells[1], cells[2], points_state[1], points_state[2],
                         nodes.acc, nodes.pulls, *frame, r2, k2)
    state = np.array([k, p - killed, 0, 0, 0], np.int64)  # nodes, live points, stall, iterations, until
    chunk = ChunkTimer(first=4)
    shoot = int(shoot)

    def room(n, alive):
        return min(int(max_nodes), n + shoot * min(n, alive))

    if state[1] > 0 and max_nodes > k:
        while True:
            state[4] = state[3] + chunk.next()
            if _grow_grid(*cells, *points_state, *nodes, head, *frame, np.asarray(tropism, dtype=np.float64),
                          r2, k2, float(min_length), float(max_length), float(spacing), int(max_nodes),
                          int(stall_limit), float(cos_fork), float(branch_scale), float(straight), occ, occ_origin,
                          float(occ_h), shoot, float(apical), float(vigor), float(tip_turn_cos), state):
                break
            progress(1.0 - state[1] / max(p, 1))
            n, alive = int(state[0]), int(state[1])
            if len(nodes.pos) < room(n, alive):
                nodes = _with_room(nodes, min(int(max_nodes), max(2 * len(nodes.pos), room(n, alive))))
    progress.done()
    n = int(state[0])
    return nodes.pos[:n].copy(), nodes.parent[:n].copy(), nodes.depth[:n].copy(), int(state[3])


class _NodeArrays(NamedTuple):
    pos: np.ndarray  # (cap, 3) float64
    acc: np.ndarray  # (cap, 3) int64: running sum of the pulls on each node
    parent: np.ndarray  # (cap,) int32
    depth: np.ndarray  # (cap,) int32
    link: np.ndarray  # (cap,) int32: next node in the same grid cell
    pulls: np.ndarray  # (cap,) int64: how many live points pull on each node
    level: np.ndarray  # (cap,) int32: formula 2's level (depth in the crown, or from the root)
    child: np.ndarray  # (cap,) int32: first child, -1 for none
    sibling: np.ndarray  # (cap,) int32: next child of the same parent, -1 for none
    qsub: np.ndarray  # (cap,) float64 scratch of the resource allocation: light above each node
    flow: np.ndarray  # (cap,) float64 scratch: resource reaching each node
    bud: np.ndarray  # (cap,) float64 scratch: resource of each node's own bud


def _with_room(nodes: _NodeArrays, capacity: int) -> _NodeArrays:
    """The node arrays enlarged to ``capacity`` rows (new rows zero), in numpy."""
    grown = []
    for name, a in zip(nodes._fields, nodes):
        b = np.full((capacity,) + a.shape[1:], -1 if name in ("child", "sibling") else 0, a.dtype)
        b[:len(a)] = a
        grown.append(b)
    return _NodeArrays(*grown)


@numba.njit(cache=True, nogil=True)
def _leaves_crown(u, x, y, z, pos, occ, origin, h):
    """True when a segment from node u inside the crown to (x, y, z) would end outside it
    (never for a 0-sized grid: stay_inside off; a node below the crown may grow anywhere)."""
    if occ.shape[0] == 0:
        return False
    inside_u, inside_p = True, True
    for end in range(2):
        px, py, pz = (pos[u, 0], pos[u, 1], pos[u, 2]) if end == 0 else (x, y, z)
        i = int(math.floor((px - origin[0]) / h))
        j = int(math.floor((py - origin[1]) / h))
        k = int(math.floor((pz - origin[2]) / h))
        inside = 0 <= i < occ.shape[0] and 0 <= j < occ.shape[1] and 0 <= k < occ.shape[2] and occ[i, j, k] != 0
        if end == 0:
            inside_u = inside
        else:
            inside_p = inside
    return inside_u and not inside_p


@numba.njit(cache=True, nogil=True)
def _add_node(n, u, x, y, z, pos, parent, depth, level, child, sibling):
    """Node n at (x, y, z), the newest child of node u."""
    pos[n, 0], pos[n, 1], pos[n, 2] = x, y, z
    parent[n] = u
    depth[n] = depth[u] + 1
    level[n] = level[u] + 1
    sibling[n] = child[u]
    child[u] = n


@numba.njit(cache=True, nogil=True)
def _grow_round(n, pulls, acc, pos, parent, depth, level, child, sibling, qsub, flow, bud, brute, head, link, lo,
                cell, dims, tropism, min_length, max_length, spacing, max_nodes, cos_fork, branch_scale, straight, occ,
                occ_origin, occ_h, shoot, apical, vigor, tip_turn_cos):
    """One iteration's growth at the first ``n`` nodes (those with ``pulls``); returns the new
    node count. The node arrays must have room for ``shoot`` new nodes per pulled node.
    ``brute`` tests crowding against every node (the reference) instead of the grid's cells
    (``head``/``link``, kept up to date here); everything else is the same code for both."""
    old_n = n
    if shoot > 1:
        _allocate(old_n, parent, child, sibling, pulls, apical, vigor, qsub, flow, bud)
    for attempt in range(2):  # the second only when the first grew nothing
        for v in range(old_n):  # node order: the same tree every run
            if pulls[v] == 0:
                continue
            # every-node rule and a round's second try: one segment; else the whole units of resource
            segments = 1 if shoot <= 1 or attempt > 0 else min(int(bud[v]), shoot)
            if segments < 1 or n >= max_nodes:
                continue
            turn_cos = tip_turn_cos if pulls[v] <= TIP_LONE_POINTS and _in_thick_crown(v, pos, occ, occ_origin,
                                                                                         occ_h) else -2.0
            ok, x, y, z, length = _new_tip(v, acc, pos, level, tropism, min_length, max_length, parent, child,
                                           branch_scale, straight, turn_cos)
            if not ok:
                continue
            dx, dy, dz = (x - pos[v, 0]) / length, (y - pos[v, 1]) / length, (z - pos[v, 2]) / length
            u = v
            for j in range(segments):  # a shoot goes on straight, one formula-2 segment at a time
                if j > 0:
                    length = _branch_length(level[u] + 1, min_length, max_length)
                    x, y, z = pos[u, 0] + dx * length, pos[u, 1] + dy * length, pos[u, 2] + dz * length
                if n >= max_nodes:
                    break
                s2 = (spacing * length) ** 2
                if _crowded_brute(x, y, z, s2, pos, n) if brute else _crowded(x, y, z, s2, pos, head, link, lo,
                                                                            cell, dims):
                    break
                if _leaves_crown(u, x, y, z, pos, occ, occ_origin, occ_h):
                    if j > 0 or attempt == 0 or level[v] > 0:
                        break
                    # a round where nothing grew, and the trunk's top in a crown part thinner than a
                    # segment (a chair's seat): its own axis, or the full length, pokes out, so it tries
                    # half a segment straight at its points before the tree ends as a bare pole. Only
                    # then: crown tips that did so every round crept along the surface and coiled, and
                    # a limb to a mushroom's cap missed it
                    ax, ay, az = acc[v, 0] / _FIXED_SCALE, acc[v, 1] / _FIXED_SCALE, acc[v, 2] / _FIXED_SCALE
                    pn = math.sqrt(ax * ax + ay * ay + az * az)
                    if pn < 1e-9:
                        break
                    dx, dy, dz = ax / pn, ay / pn, az / pn
                    length = max(0.5 * length, min_length)
                    x, y, z = pos[v, 0] + dx * length, pos[v, 1] + dy * length, pos[v, 2] + dz * length
                    if _leaves_crown(u, x, y, z, pos, occ, occ_origin, occ_h):
                        break
                    s2 = (spacing * length) ** 2
                    if _crowded_brute(x, y, z, s2, pos, n) if brute else _crowded(x, y, z, s2, pos, head, link,
                                                                                  lo, cell, dims):
                        break
                if j == 0 and not _fork_ok(v, x, y, z, pos, parent, child, sibling, cos_fork):
                    break
                _add_node(n, u, x, y, z, pos, parent, depth, level, child, sibling)
                if not brute:
                    c = _cell_index(x, y, z, lo, cell, dims)
                    link[n] = head[c]
                    head[c] = n
                u = n
                n += 1
        if n > old_n or shoot <= 1:
            break
    return n


@numba.njit(cache=True, nogil=True)
def _grow_grid(start, alive_count, cell_max_d2, slots, nearest, pull, pos, acc, parent, depth, link, pulls, level,
               child, sibling, qsub, flow, bud, head, lo, cell, dims, tropism, r2, k2, min_length, max_length, spacing,
               max_nodes, stall_limit, cos_fork, branch_scale, straight, occ, occ_origin, occ_h, shoot, apical, vigor,
               tip_turn_cos, state):
    """The growth loop, after the trunk's claims; ``state`` holds (nodes, live points, stall,
    iterations, last iteration of this chunk) in and out. Returns True when the tree is
    finished, False when the chunk is done or the node arrays need more room first: a
    round grows at most ``shoot`` nodes per node with a live point pulling on it, so at most
    shoot x min(nodes, live points).
    The caller enlarges them and calls again: numba-compiled array growth would add to
    the first run's compile.

    Per point: ``slots`` rows (x, y, z, squared distance to the nearest node, point id),
    ``nearest`` node, ``pull`` on it; per cell: ``start``, ``alive_count``, ``cell_max_d2``,
    ``head`` node. Node arrays as in _NodeArrays (``bud`` is read only where the allocation
    just wrote it: in resource growth).
    """
    n, alive_total, stall, iterations = state[0], state[1], state[2], state[3]
    cap = pos.shape[0]
    while True:
        if cap < min(max_nodes, n + shoot * min(n, alive_total)) or iterations >= state[4]:
            state[0], state[1], state[2], state[3] = n, alive_total, stall, iterations
            return False
        old_n = n
        n = _grow_round(n, pulls, acc, pos, parent, depth, level, child, sibling, qsub, flow, bud, False, head, link,
                        lo, cell, dims, tropism, min_length, max_length, spacing, max_nodes, cos_fork, branch_scale,
                        straight, occ, occ_origin, occ_h, shoot, apical, vigor, tip_turn_cos)
        if n == old_n:  # nothing grew, so nothing can change any more
            break
        iterations += 1
        # Only the new nodes can be nearer to a point (or kill it) than before.
        killed = 0
        for v in range(old_n, n):
            killed += _claim(v, pos, slots, start, alive_count, cell_max_d2, nearest, pull, acc, pulls,
                             lo, cell, dims, r2, k2)
        alive_total -= killed
        stall = 0 if killed > 0 else stall + 1
        if alive_total == 0 or n >= max_nodes or stall >= stall_limit:
            break
    state[0], state[1], state[2], state[3] = n, alive_total, stall, iterations
    return True


# -- the reference: every point against every node, every iteration ----------------------------
@numba.njit(cache=True, nogil=True)
def _colonize_reference(points, trunk, trunk_parents, levels, radius, kill, min_length, max_length, tropism, spacing,
                        max_nodes, stall_limit, cos_fork, branch_scale, straight, occ, occ_origin, occ_h, shoot, apical,
                        vigor, tip_turn_cos):
    p = points.shape[0]
    k = trunk.shape[0]
    alive = np.ones(p, np.bool_)
    nearest = np.full(p, -1, np.int64)
    cap = max(min(max_nodes, 1 << 20), k)
    pos = np.empty((cap, 3))
    parent = np.empty(cap, np.int32)
    depth = np.empty(cap, np.int32)
    level = np.empty(cap, np.int32)
    child = np.full(cap, -1, np.int32)
    sibling = np.full(cap, -1, np.int32)
    for i in range(k):
        for a in range(3):
            pos[i, a] = trunk[i, a]
        parent[i] = trunk_parents[i]
        depth[i] = 0 if i == 0 else depth[trunk_parents[i]] + 1
        level[i] = levels[i]
        if i > 0:
            sibling[i] = child[trunk_parents[i]]
            child[trunk_parents[i]] = i
    n = k
    no_cells, no_lo, no_dims = np.full(1, -1, np.int32), np.zeros(3), np.ones(3, np.int64)  # brute force: no grid
    r2, k2 = radius * radius, kill * kill
    alive_total = p - _assign_nearest(points, pos, n, alive, nearest, r2, k2)
    stall, iterations = 0, 0
    while alive_total > 0 and n < max_nodes:
        acc = np.zeros((n, 3), np.int64)
        pulled = np.zeros(n, np.int64)
        for i in range(p):
            if alive[i] and nearest[i] >= 0:
                _add_pull(acc, nearest[i], pos, points[i])
                pulled[nearest[i]] += 1
        if not (pulled > 0).any():
            break
        growing = 0
        for v in range(n):
            growing += pulled[v] > 0
        if pos.shape[0] < n + max(shoot, 1) * growing:  # room for this round's shoots
            cap = 2 * pos.shape[0] + max(shoot, 1) * growing
            pos, parent, depth = _enlarge3(pos, cap), _enlarge1(parent, cap), _enlarge1(depth, cap)
            level, child, sibling = _enlarge1(level, cap), _enlarge1(child, cap), _enlarge1(sibling, cap)
            child[n:] = -1
            sibling[n:] = -1
        old_n = n
        n = _grow_round(n, pulled, acc, pos, parent, depth, level, child, sibling, np.empty(n), np.empty(n),
                        np.zeros(n), True, no_cells, no_cells, no_lo, 1.0, no_dims, tropism, min_length, max_length, spacing,
                        max_nodes, cos_fork, branch_scale, straight, occ, occ_origin, occ_h, shoot, apical, vigor,
                        tip_turn_cos)
        if n == old_n:
            break
        iterations += 1
        killed = _assign_nearest(points, pos, n, alive, nearest, r2, k2)
        alive_total -= killed
        stall = 0 if killed > 0 else stall + 1
        if stall >= stall_limit:
            break
    return _enlarge3(pos[:n], n), _enlarge1(parent[:n], n), _enlarge1(depth[:n], n), iterations


@numba.njit(cache=True, nogil=True)
def _crowded_brute(x, y, z, s2, pos, n):
    """True when one of the first n nodes lies closer than sqrt(s2) to (x, y, z)."""
    for j in range(n):
        if _dist2(pos[j, 0], pos[j, 1], pos[j, 2], x, y, z) < s2:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def _assign_nearest(points, pos, n, alive, nearest, r2, k2):
    """Brute force: each live point's nearest node (lowest index on ties) within the
    influence radius, or -1; kills the points within the kill distance. Returns kills."""
    killed = 0
    for i in range(points.shape[0]):
        if not alive[i]:
            continue
        best, best_d2 = -1, np.inf
        for v in range(n):
            d2 = _dist2(points[i, 0], points[i, 1], points[i, 2], pos[v, 0], pos[v, 1], pos[v, 2])
            if d2 < best_d2:
                best, best_d2 = v, d2
        if best_d2 < k2:
            alive[i] = False
            killed += 1
        elif best_d2 < r2:
            nearest[i] = best
        else:
            nearest[i] = -1
    return killed
