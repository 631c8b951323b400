"""Shape-constrained fractal generator (thesis section 5.2, figures 6-8, formula 3).

A trunk rises from the ground to the lowest point of the crown. From there the tree
grows in iterations: each iteration takes one active (childless) branch, gives it a
number of children drawn from an exponential distribution, and points every child
along its parent's direction plus a random sideways offset, so there are no sharp
turns. A child whose segment would leave the crown is dropped, which is what makes
every branch lie inside the shape. The order in which active branches are taken is
the thesis' three variants: the newest (stack), the oldest (queue) or a random one.

The thesis' rule alone makes a random walk: a lineage wanders, slides along the crown's
surface on retries and curls into a ring that carries most of the tree (see THESIS_RULE,
which the figure-8 presets use). The default rules keep "parent's direction plus a random
offset" as the core and add what makes crowns look like trees: the trunk climbs to
``fork_height`` and splits into ``trunk_limbs``; at a fork the first child leads on and
the others branch off at ``lateral_angle`` (apical dominance); every child is pulled back
toward its limb's first direction (``straighten``); a child that would leave the crown
first tries shorter lengths, and a branch whose leader cannot go on ends at the surface
(``stop_at_surface``); a coarse crowding grid drops children that would pile up
(``max_crowding``), so lineages spread into the whole crown instead. Under a ring (no crown
straight above the root) the trunk stands under the hole's middle, forks below the crown and
sends one straight limb up to each part of the ring (``ring_fork``). When growth stops, dormant
buds sprout into the room left (``dormant_rounds``), never more than two beyond ``max_children``
on one node, and two thick branches from one node leave 40 degrees apart or more; with
``terminal_buds`` a bud at a tip leads its branch on instead of sprouting a lateral there (no
zig-zag limbs; not the default yet: it leaves some narrow parts barer).
Side limbs fork less than the limbs they leave (``lateral_vigor``, apical dominance; the trunk's
limbs lead alike), so the main limbs carry the wood out to the crown's surface instead of one side
limb taking over after another. The stem (the trunk's own leader) takes a small share of the random
offset (``stem_spread``), so it stands straight through its forks, and where the crown's surface
comes near ahead of it, it bends toward the most room (``room_ahead``; the way a shoot grows toward
light, Palubicki et al. 2009) instead of ending there and leaving a side limb to carry the wood on
at a sharp angle.

The whole growth, restarts included, runs in one numba kernel over flat arrays; the
random numbers are a pre-drawn array of uniforms, so a seed gives the same tree on
every machine and in every process.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import TreeGrowthError
from ..reach import narrow_parts_param
from ..skeleton import Skeleton
from . import params as _params
from .common import ChunkTimer, Progress, ground_and_root
from .params import param
from .space_colonization import (RING_LIMB_ANGLE, _column_empty, _part_cells, far_part_limbs, label_blocks,
                                 one_sided_legs, ring_limbs)

ORDERS = ("stack", "queue", "random")

#: The thesis' own rule: every child is its parent's direction plus a random offset, no
#: leader, no pull, no crowding. The figure-8 presets below use it.
THESIS_RULE = dict(fork_height=0.0, trunk_limbs=0, lateral_angle=0.0, straighten=0.0, free_space_pull=0.0,
                   max_crowding=0, max_turn=3.2, dormant_rounds=0, clearance=0.0, ring_fork=False,
                   lateral_vigor=1.0, room_ahead=0.0, stem_spread=0.5,
                   low_limbs=False, reach_parts=False, fill_pockets=False, terminal_buds=False, reach_narrow_parts=False,
                   unhook_limbs=False)

#: The thesis' figure 8: fractals grown without a crown. Each preset names the fields it
#: sets; the others keep the values they were given.
PRESETS = {
    # every level has three times as many branches as the one before
    "ternary": dict(THESIS_RULE, constrained=False, order="queue", min_children=3, max_children=3,
                    symmetric=True, planar=False, iterations=(3**6 - 1) // 2, branch_length=0.3,
                    length_decay=0.6, min_length=0.001, spread=0.9, spread_decay=1.0, min_new_branches=0),
    # two times as many, branching in one plane (X-Z)
    "binary_planar": dict(THESIS_RULE, constrained=False, order="queue", min_children=2, max_children=2,
                          symmetric=True, planar=True, iterations=2**9 - 1, branch_length=0.3,
                          length_decay=0.75, min_length=0.001, spread=0.6, spread_decay=1.0,
                          min_new_branches=0),
    # four times as many
    "quaternary": dict(THESIS_RULE, constrained=False, order="queue", min_children=4, max_children=4,
                       symmetric=True, planar=False, iterations=(4**5 - 1) // 3, branch_length=0.3,
                       length_decay=0.55, min_length=0.001, spread=1.0, spread_decay=1.0, min_new_branches=0),
    # random order, one to three children from the exponential distribution
    "random_1_3": dict(THESIS_RULE, constrained=False, order="random", min_children=1, max_children=3,
                       symmetric=False, planar=False, iterations=1500, children_lambda=3.5,
                       branch_length=0.12, length_decay=0.9, min_length=0.03, spread=0.5, spread_decay=0.98),
}
PRESET_NAMES = ("none",) + tuple(PRESETS)
#: a dormant-bud round that adds fewer than this share of the tree's nodes is the last
_MIN_ROUND_GAIN = 0.005
#: a branch may head at most this far (cosine) back toward the trunk's fork
_INWARD_COS = 0.1
_BUD_ATTEMPTS = 4  # a dormant bud looks around for room this many times
#: a terminal bud (a dormant bud at a tip) turns at most this share of the lateral angle
_TIP_BUD_TURN = 0.5


@dataclass(frozen=True)
class Params:
    preset: str = param("none", doc="A figure-8 fractal from the thesis, grown without the crown; "
                                    "'none' uses the parameters below as they are", choices=PRESET_NAMES)
    constrained: bool = param(True, doc="Drop every branch that would leave the crown; off grows a free "
                                        "fractal that only takes its position and size from the crown")
    order: str = param("queue", doc="Which active branch grows next: the newest (stack, depth first), the "
                                     "oldest (queue, level by level) or a random one", choices=ORDERS)
    iterations: int = param(0, 0, 10_000_000, "Branches that get children, one per iteration; 0 sizes it to "
                                              "the crown's volume", soft=(0, 100_000))
    max_branches: int = param(20_000, 1, 5_000_000, "Upper bound on the branch count, trunk included",
                              soft=(100, 200_000))
    trunk_length: float = param(0.0, 0.0, 1000.0, "Trunk height below the crown when the crown reaches "
                                                  "below z = 0 (0: automatic, a third of the crown's "
                                                  "largest side: 1 m on a 3 m crown); otherwise the trunk "
                                                  "stands on z = 0",
                                unit="LENGTH", soft=(0.0, 10.0))
    branch_length: float = param(0.15, 0.001, 1.0, "Length of the first crown branches, as a fraction of the "
                                                   "crown's largest extent", soft=(0.01, 0.5))
    length_decay: float = param(0.85, 0.05, 1.0, "Each level's branches are this many times as long as their "
                                                 "parents'", soft=(0.3, 1.0))
    min_length: float = param(0.025, 0.001, 1.0, "Branches never get shorter than this fraction of the "
                                                "crown's largest extent", soft=(0.005, 0.2))
    spread: float = param(0.25, 0.0, 5.0, "Random sideways offset added to the parent's direction for the "
                                          "first crown branches (0.25 is about 14 degrees, 1 is 45)", soft=(0.0, 2.0))
    spread_decay: float = param(0.97, 0.05, 1.0, "Each level's sideways offset is this many times its "
                                                 "parent level's, so deep twigs turn less", soft=(0.5, 1.0))
    children_lambda: float = param(1.2, 0.01, 100.0, "Lambda of the exponential distribution of the child "
                                                     "count (thesis formula 3; the thesis uses 3.5): larger "
                                                     "makes extra children rarer", soft=(0.5, 10.0),
                                  label="Children Lambda")
    min_children: int = param(1, 0, 16, "Fewest children an active branch gets (0 lets branches end)")
    max_children: int = param(3, 1, 16, "Most children an active branch gets")
    child_attempts: int = param(2, 1, 100, "Directions a child tries (each at halving lengths down to the "
                                           "shortest) before it is dropped for leaving the crown; more keeps "
                                           "narrow crowns from dying out (1 drops at once)", soft=(1, 10))
    fork_height: float = param(0.05, 0.0, 1.0, "The trunk goes on straight up into the crown to this share "
                                              "of the crown's height before it forks (sooner where the crown's "
                                              "inside ends above it); 0 forks where the crown begins",
                               soft=(0.0, 0.6))
    trunk_limbs: int = param(4, 0, 16, "Limbs the trunk splits into where the crown begins (one of them "
                                       "continues as the leader); 0 draws the count like any other branch's")
    lateral_angle: float = param(0.9, 0.0, 1.5, "Apical dominance: at a fork the first child continues "
                                                "its parent (with the sideways offset above) and the others "
                                                "branch off at this angle, evenly around it; 0 gives every "
                                                "child the same random offset (the thesis' rule)",
                                 unit="ROTATION", soft=(0.0, 1.2))
    leader_spread: float = param(0.5, 0.0, 1.0, "With a leader (lateral angle above 0): the share of the "
                                                "sideways offset the leader gets, so the trunk and every limb "
                                                "go on straighter than their laterals; 1 offsets it like any child",
                                 soft=(0.0, 1.0))
    stem_spread: float = param(0.2, 0.0, 1.0, "With a leader (lateral angle above 0): the share of the sideways "
                                              "offset the stem gets (the trunk's own leader, as far as it goes "
                                              "on), so the trunk stands straight through its forks instead of "
                                              "wandering", soft=(0.0, 1.0))
    lateral_vigor: float = param(0.5, 0.05, 1.0, "Apical dominance: a branch k lateral steps away from the "
                                                 "trunk's line (the stem and the trunk's limbs, which lead alike) "
                                                 "draws its child count with lambda / vigor^k, so side limbs fork "
                                                 "less than the limbs they leave and the main limbs carry the wood "
                                                 "on (no zigzag of side limbs taking over); 1 forks every branch "
                                                 "alike (the thesis' rule)", soft=(0.2, 1.0))
    room_ahead: float = param(6.0, 0.0, 20.0, "With a leader (lateral angle above 0): when the crown's surface "
                                              "lies closer than this many branch lengths ahead of the stem's "
                                              "leader, it bends toward the most room, so the stem carries on "
                                              "instead of a side limb taking over with a sharp bend where it "
                                              "ends; 0 goes straight on (the thesis' rule; crown growth only)",
                              soft=(0.0, 12.0))
    low_limbs: bool = param(True, doc="With a leader (lateral angle above 0): where part of the crown lies "
                                      "beside the trunk below where the trunk enters the crown (a post, a "
                                      "foot), the trunk sends limbs into it from below, rising, instead of "
                                      "leaving it to twigs hanging down from above (crown growth only)")
    stop_at_surface: bool = param(True, doc="With a leader (lateral angle above 0): a branch whose leader "
                                            "cannot go on inside the crown ends there, laterals included, so "
                                            "limbs end in twigs at the surface instead of turning along it")
    straighten: float = param(1.0, 0.0, 10.0, "Pull of every child back toward the direction its limb "
                                              "started in, so limbs wave around a line instead of wandering "
                                              "and curling; 0 is the thesis' free random walk", soft=(0.0, 3.0))
    free_space_pull: float = param(0.0, 0.0, 10.0, "Sideways pull of every child away from the branches "
                                                   "already grown around it, toward empty parts of the crown "
                                                   "(crown growth only)", soft=(0.0, 3.0))
    max_crowding: int = param(4, 0, 1000, "A child ending in a crowding cell (twice the shortest branch "
                                          "across) that already holds this many branch ends is dropped like "
                                          "one leaving the crown, so limbs fill the crown instead of piling "
                                          "up; 0 turns it off (crown growth only)", soft=(0, 20))
    symmetric: bool = param(False, doc="Spread the children evenly around the parent at the full offset "
                                       "instead of at random (regular fractals; no leader)")
    planar: bool = param(False, doc="Branch only within the X-Z plane (a flat fractal)")
    max_turn: float = param(1.0, 0.0, 3.2, "A limb's leader never turns further than this from the direction "
                                          "the limb started in, and no branch heads back toward the "
                                          "trunk's fork, so limbs cannot coil back through themselves; "
                                          "3.2 (any angle) is the thesis' rule (crown growth only)",
                            unit="ROTATION", soft=(0.3, 3.2))
    dormant_rounds: int = param(12, 0, 100, "When every branch has stopped, buds along the limbs sprout "
                                           "laterals into whatever room is left, up to this many rounds "
                                           "(legs, ears and handles fill instead of staying empty); 0 is "
                                           "the thesis' rule", soft=(0, 20))
    terminal_buds: bool = param(False, doc="With a leader (lateral angle above 0): a dormant bud at a branch's "
                                          "tip carries the branch on as its leader, turning a little toward "
                                          "room, and forks like any branch; off sprouts a lateral there at "
                                          "the full lateral angle, so limbs the buds grow zig-zag")
    clearance: float = param(0.2, 0.0, 2.0, "A new branch keeps this share of its own and the other branch's "
                                            "length away from every branch grown before (those meeting at its "
                                            "fork aside), so no limb passes through another; 0 turns it off "
                                            "(crown growth only)", soft=(0.0, 0.5))
    reach_parts: bool = param(True, doc="A separate part of the crown the tree cannot grow into (a pom-pom "
                                        "above the main crown, a cloud beside it) gets a straight limb from "
                                        "the nearest limb, and a crown of its own grows from it; off leaves "
                                        "such a part bare (crown growth only)")
    fill_pockets: bool = param(True, doc="When growth stops, each empty pocket of the crown the limbs never "
                                         "reached (a star's point, a foot) grows a small crown of its own from "
                                         "the nearest branch (crown growth only)")
    unhook_limbs: bool = param(True, doc="When growth stops, a thick limb that swings round, seen from above, "
                                         "by more than 120 degrees (a hook: often a pocket's crown carrying "
                                         "a limb on round a ring) is cut where it has turned 90 degrees, and "
                                         "the rest hangs on a nearby limb heading its way; every branch "
                                         "keeps its place (crown growth only)")
    ring_fork: bool = param(True, doc="Under a crown with a hole over the root (a ring), only a thin bridge "
                                      "of it (a dumbbell's neck) or only its top (an arch) the trunk rises "
                                      "straight under the middle, forks below the crown and sends one "
                                      "straight limb up to each part of it; off stands the trunk under the "
                                      "crown's nearest part, the thesis' rule (crown growth only)")
    max_restarts: int = param(100, 0, 10_000, "Reruns when the tree dies out early with too few branches "
                                              "(the thesis uses 100)")
    min_new_branches: int = param(30, 0, 1_000_000, "A run that dies out with fewer new branches than "
                                                    "this is rerun (the thesis uses 30)", soft=(0, 1000))
    reach_narrow_parts: bool = narrow_parts_param()


_ORDER_CODE = {name: i for i, name in enumerate(ORDERS)}
_STACK, _QUEUE, _RANDOM = 0, 1, 2
_OUT_OF_RANDOMS = -1
#: the clearance rule keeps the limbs of this many levels above the trunk's fork clear of each
#: other: the wood thick enough to pass through another limb (deeper twigs are thin, and checking
#: them too made a 100k-branch tree seven times slower)
_CLEAR_LEVELS = 12
_FORK_ATTEMPTS = 12  # the trunk's limbs try this many directions: a lost limb costs a whole crown part
#: two thick branches from one node leave at least this far apart (cosine of 40 degrees)
_SIBLING_COS = 0.766
#: dormant buds give a node at most this many children beyond max_children (no brooms)
_BUD_KIDS = 2
#: the stem's leader looking for room walks rays at this angle and twice it around its way, this
#: many rays to a cone, and turns toward the longest (if it runs _ROOM_GAIN x as far as straight
#: ahead; the wider cone's rays count 1 / _ROOM_GAIN as far, so a small turn wins a tie) by at most
#: _ROOM_BEND a step; it does so for this many levels above the trunk's fork (the thick stem)
_ROOM_ANGLE = 0.4
_ROOM_RAYS = 8
_ROOM_GAIN = 1.25
_ROOM_BEND = 0.35
_ROOM_LEVELS = 6


# -- kernels -----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _cell_inside(occupancy, ix, iy, iz):
    nx, ny, nz = occupancy.shape
    return 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz and occupancy[ix, iy, iz]


@numba.njit(cache=True, nogil=True)
def _axis_walk(f0, d):
    """Step, first crossing parameter and crossing spacing of one axis (Amanatides-Woo)."""
    cell = math.floor(f0)
    if d > 0.0:
        return 1, (cell + 1.0 - f0) / d, 1.0 / d
    if d < 0.0:
        return -1, (cell - f0) / d, -1.0 / d
    return 0, np.inf, np.inf


@numba.njit(cache=True, nogil=True)
def _segment_inside(occupancy, ax, ay, az, bx, by, bz):
    """True when every cell the segment a-b (grid units) passes through is inside.

    An exact voxel walk rather than samples, so no segment can cut a corner outside.
    """
    ix, iy, iz = math.floor(ax), math.floor(ay), math.floor(az)
    ex, ey, ez = math.floor(bx), math.floor(by), math.floor(bz)
    if not (_cell_inside(occupancy, ix, iy, iz) and _cell_inside(occupancy, ex, ey, ez)):
        return False
    sx, tx, dtx = _axis_walk(ax, bx - ax)
    sy, ty, dty = _axis_walk(ay, by - ay)
    sz, tz, dtz = _axis_walk(az, bz - az)
    # The walk crosses exactly this many cell faces; counting them keeps rounding from
    # stepping past the end cell.
    for _ in range(abs(ex - ix) + abs(ey - iy) + abs(ez - iz)):
        # cross the nearest face among the axes that still have cells to go
        nearest_x = tx if ix != ex else np.inf
        nearest_y = ty if iy != ey else np.inf
        nearest_z = tz if iz != ez else np.inf
        if nearest_x <= nearest_y and nearest_x <= nearest_z:
            ix += sx
            tx += dtx
        elif nearest_y <= nearest_z:
            iy += sy
            ty += dty
        else:
            iz += sz
            tz += dtz
        if not _cell_inside(occupancy, ix, iy, iz):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _sideways_frame(dx, dy, dz, planar):
    """Two unit vectors perpendicular to the unit direction d (the second is zero when planar)."""
    if planar:
        # d x Y lies in the X-Z plane, so children stay in it.
        ux, uy, uz = -dz, 0.0, dx
        norm = math.sqrt(ux * ux + uz * uz)
        if norm > 1e-9:
            return ux / norm, uy, uz / norm, 0.0, 0.0, 0.0
    if abs(dx) < 0.9:
        ux, uy, uz = 0.0, dz, -dy  # d x X
    else:
        ux, uy, uz = -dz, 0.0, dx  # d x Y
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / norm, uy / norm, uz / norm
    return ux, uy, uz, dy * uz - dz * uy, dz * ux - dx * uz, dx * uy - dy * ux


@numba.njit(cache=True, nogil=True)
def _child_count(u, lam, min_children, max_children):
    """Thesis formula 3: x ~ Exp(lambda) mapped onto [min, max] (x >= 1 clamps to max)."""
    x = -math.log(1.0 - u) / lam
    return min(min_children + int(x * (max_children - min_children + 1)), max_children)


@numba.njit(cache=True, nogil=True)
def _offset_weights(symmetric, planar, child, count, phase, u1, u2):
    """Sideways offset along the two frame vectors, in units of the level's spread.

    Random offsets are Gaussian (Box-Muller): most children keep close to the parent's
    direction and wide turns are rare, the density of the thesis' figure 6.
    """
    if symmetric:
        if planar:
            half = 0.5 * (count - 1)
            return ((child - half) / half if half > 0.0 else 0.0), 0.0
        angle = 2.0 * math.pi * (phase + child / count)
        return math.cos(angle), math.sin(angle)
    radius = math.sqrt(-2.0 * math.log(1.0 - u1))
    angle = 2.0 * math.pi * u2
    return radius * math.cos(angle), radius * math.sin(angle)


@numba.njit(cache=True, nogil=True)
def _pick_active(order, active, head, tail, u):
    """Take one active branch; returns (branch, head, tail)."""
    if order == _STACK:
        return active[tail - 1], head, tail - 1
    if order == _QUEUE:
        return active[head], head + 1, tail
    j = head + min(int(u * (tail - head)), tail - head - 1)
    branch = active[j]
    active[j] = active[tail - 1]  # swap-remove keeps the active set dense
    return branch, head, tail - 1


@numba.njit(cache=True, nogil=True)
def _crowd_cell(crowd, gx, gy, gz, cells_per_voxel):
    """Crowding cell of the grid-unit point g (clamped, so any inside point has one)."""
    nx, ny, nz = crowd.shape
    return (min(max(int(gx * cells_per_voxel), 0), nx - 1), min(max(int(gy * cells_per_voxel), 0), ny - 1),
            min(max(int(gz * cells_per_voxel), 0), nz - 1))


@numba.njit(cache=True, nogil=True)
def _away_from_crowd(crowd, walls, cx, cy, cz):
    """Unit vector from the fuller of the 26 neighbour cells toward the emptier ones (zero
    when they are even): where free space lies. ``walls`` counts the crown's outside as
    full, so free space never lies beyond the surface."""
    nx, ny, nz = crowd.shape
    fx, fy, fz = 0.0, 0.0, 0.0
    for i in range(-1, 2):
        for j in range(-1, 2):
            for k in range(-1, 2):
                x, y, z = cx + i, cy + j, cz + k
                if (i or j or k) and 0 <= x < nx and 0 <= y < ny and 0 <= z < nz:
                    w = (crowd[x, y, z] + walls[x, y, z]) / math.sqrt(i * i + j * j + k * k)
                    fx -= w * i
                    fy -= w * j
                    fz -= w * k
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if norm < 1e-9:
        return 0.0, 0.0, 0.0
    return fx / norm, fy / norm, fz / norm


@numba.njit(cache=True, nogil=True)
def _base_direction(dirs, headings, branch, straighten):
    """The parent's direction pulled back toward the direction its limb started in."""
    bx = dirs[branch, 0] + straighten * headings[branch, 0]
    by = dirs[branch, 1] + straighten * headings[branch, 1]
    bz = dirs[branch, 2] + straighten * headings[branch, 2]
    norm = math.sqrt(bx * bx + by * by + bz * bz)
    if norm < 1e-9:  # a limb turned fully around: keep the parent's direction
        return dirs[branch, 0], dirs[branch, 1], dirs[branch, 2]
    return bx / norm, by / norm, bz / norm


@numba.njit(cache=True, nogil=True)
def _free_space(crowd, walls, cells_per_voxel, gx, gy, gz, bx, by, bz):
    """Direction toward free space around grid point g, without its part along b (the pull
    turns children sideways, never back)."""
    cx, cy, cz = _crowd_cell(crowd, gx, gy, gz, cells_per_voxel)
    fx, fy, fz = _away_from_crowd(crowd, walls, cx, cy, cz)
    along = fx * bx + fy * by + fz * bz
    return fx - along * bx, fy - along * by, fz - along * bz


@numba.njit(cache=True, nogil=True)
def _lateral_weights(planar, child, count, phase, retry_turn, attempt):
    """Unit sideways direction of a lateral child, in frame coordinates: the laterals of a
    fork share the circle evenly from a random phase; a retry takes any angle."""
    turn = phase + (child - 1) / (count - 1) if attempt == 0 else retry_turn
    angle = 2.0 * math.pi * turn
    if planar:
        return (1.0 if math.cos(angle) >= 0.0 else -1.0), 0.0
    return math.cos(angle), math.sin(angle)


@numba.njit(cache=True, nogil=True)
def _fitting_length(occupancy, gx, gy, gz, cx, cy, cz, length, shortest):
    """The longest of length, length / 2, length / 4, ... (never below ``shortest``) whose
    segment from g along the unit c stays inside, in grid units; 0 when none does. Limbs
    that meet the surface end there in shorter twigs instead of turning along it."""
    while True:
        if _segment_inside(occupancy, gx, gy, gz, gx + length * cx, gy + length * cy, gz + length * cz):
            return length
        if length <= shortest:
            return 0.0
        length = max(0.5 * length, shortest)


@numba.njit(cache=True, nogil=True)
def _unit(x, y, z):
    norm = math.sqrt(x * x + y * y + z * z)
    return x / norm, y / norm, z / norm


@numba.njit(cache=True, nogil=True)
def _free_run(occupancy, ax, ay, az, dx, dy, dz, reach):
    """How far the ray from grid point a along the unit d stays inside the crown, in grid units,
    up to ``reach`` (an exact voxel walk, like _segment_inside)."""
    ix, iy, iz = math.floor(ax), math.floor(ay), math.floor(az)
    if not _cell_inside(occupancy, ix, iy, iz):
        return 0.0
    sx, tx, dtx = _axis_walk(ax, dx)
    sy, ty, dty = _axis_walk(ay, dy)
    sz, tz, dtz = _axis_walk(az, dz)
    while True:
        if tx <= ty and tx <= tz:
            t = tx
            ix += sx
            tx += dtx
        elif ty <= tz:
            t = ty
            iy += sy
            ty += dty
        else:
            t = tz
            iz += sz
            tz += dtz
        if t >= reach:
            return reach
        if not _cell_inside(occupancy, ix, iy, iz):
            return t


@numba.njit(cache=True, nogil=True)
def _toward_room(occupancy, gx, gy, gz, bx, by, bz, reach, planar):
    """The unit direction b bent toward the most room ahead: when the crown ends within
    ``reach`` (grid units) along b, the rays of two cones around b (_ROOM_ANGLE and twice it)
    are walked and b turns toward the one that runs longest inside, by up to _ROOM_BEND, the
    more the closer the surface ahead. A leader so curves away from a wall it is heading for
    (the way a shoot grows toward light, Palubicki et al. 2009's optimal growth direction)
    instead of stopping there and leaving a side limb to take over at a sharp angle."""
    ahead = _free_run(occupancy, gx, gy, gz, bx, by, bz, reach)
    if ahead >= reach:
        return bx, by, bz
    ux, uy, uz, wx, wy, wz = _sideways_frame(bx, by, bz, planar)
    best = ahead * _ROOM_GAIN  # a ray must run clearly longer than straight ahead
    ox, oy, oz = bx, by, bz
    for ring in range(1, 3):
        ca, sa = math.cos(ring * _ROOM_ANGLE), math.sin(ring * _ROOM_ANGLE)
        for k in range(_ROOM_RAYS):
            if planar and 2 * k != 0 and 2 * k != _ROOM_RAYS:
                continue  # in a plane only the two in-plane rays
            angle = 2.0 * math.pi * k / _ROOM_RAYS
            ca2, sa2 = math.cos(angle), math.sin(angle)
            dx = ca * bx + sa * (ca2 * ux + sa2 * wx)
            dy = ca * by + sa * (ca2 * uy + sa2 * wy)
            dz = ca * bz + sa * (ca2 * uz + sa2 * wz)
            run = _free_run(occupancy, gx, gy, gz, dx, dy, dz, reach) / (_ROOM_GAIN if ring == 2 else 1.0)
            if run > best:
                best, ox, oy, oz = run, dx, dy, dz
    along = ox * bx + oy * by + oz * bz
    px, py, pz = ox - along * bx, oy - along * by, oz - along * bz
    norm = math.sqrt(px * px + py * py + pz * pz)
    if norm < 1e-9:
        return bx, by, bz
    bend = min(math.acos(min(along, 1.0)), _ROOM_BEND) * (1.0 - ahead / reach)
    cb, sb = math.cos(bend), math.sin(bend) / norm
    return cb * bx + sb * px, cb * by + sb * py, cb * bz + sb * pz


@numba.njit(cache=True, nogil=True)
def _append(positions, dirs, headings, parents, depth, active, n, tail, parent, qx, qy, qz, cx, cy, cz,
            hx, hy, hz):
    """Store node n (end q, direction c, limb heading h) as a new active branch; returns
    (n, tail) after it."""
    positions[n, 0], positions[n, 1], positions[n, 2] = qx, qy, qz
    dirs[n, 0], dirs[n, 1], dirs[n, 2] = cx, cy, cz
    headings[n, 0], headings[n, 1], headings[n, 2] = hx, hy, hz
    parents[n] = parent
    depth[n] = depth[parent] + 1
    active[tail] = n
    return n + 1, tail + 1


@numba.njit(cache=True, nogil=True)
def _segment_gap(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """Closest distance between segments a-b and c-d."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = dx - cx, dy - cy, dz - cz
    wx, wy, wz = ax - cx, ay - cy, az - cz
    a = ux * ux + uy * uy + uz * uz
    b = ux * vx + uy * vy + uz * vz
    c = vx * vx + vy * vy + vz * vz
    d = ux * wx + uy * wy + uz * wz
    e = vx * wx + vy * wy + vz * wz
    denom = a * c - b * b
    s = min(max((b * e - c * d) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
    t = (b * s + e) / c if c > 1e-18 else 0.0
    if t < 0.0:
        t = 0.0
        s = min(max(-d / a, 0.0), 1.0) if a > 1e-18 else 0.0
    elif t > 1.0:
        t = 1.0
        s = min(max((b - d) / a, 0.0), 1.0) if a > 1e-18 else 0.0
    px, py, pz = ax + s * ux - cx - t * vx, ay + s * uy - cy - t * vy, az + s * uz - cz - t * vz
    return math.sqrt(px * px + py * py + pz * pz)


@numba.njit(cache=True, nogil=True)
def _register_segment(seg_head, seg_next, crowd, positions, parents, node, origin, inv_voxel, cells_per_voxel):
    """File segment parent -> node under the crowding cell of its midpoint."""
    q = parents[node]
    mx = (0.5 * (positions[node, 0] + positions[q, 0]) - origin[0]) * inv_voxel
    my = (0.5 * (positions[node, 1] + positions[q, 1]) - origin[1]) * inv_voxel
    mz = (0.5 * (positions[node, 2] + positions[q, 2]) - origin[2]) * inv_voxel
    cell = _crowd_cell(crowd, mx, my, mz, cells_per_voxel)
    seg_next[node] = seg_head[cell]
    seg_head[cell] = node


@numba.njit(cache=True, nogil=True)
def _clear_of_limbs(seg_head, seg_next, crowd, positions, parents, branch, px, py, pz, qx, qy, qz, origin,
                    inv_voxel, cells_per_voxel, clearance, longest):
    """True when the new segment p -> q keeps ``clearance`` x (its length + theirs) from every
    segment grown so far, except the ones meeting at p (its parent and siblings); it is
    tested from a third of its length on, so the fork at p itself does not count. A sibling
    must leave at least acos(_SIBLING_COS) away from it."""
    length = math.sqrt((qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2)
    sx, sy, sz = px + (qx - px) / 3.0, py + (qy - py) / 3.0, pz + (qz - pz) / 3.0
    mx, my, mz = 0.5 * (sx + qx), 0.5 * (sy + qy), 0.5 * (sz + qz)
    # a segment that comes too close (or a sibling) has its midpoint, under which it is filed,
    # within this distance of m: only the cells of the box m +- reach are looked at
    reach = max(0.5 * length + 0.5 * longest + clearance * (length + longest), length / 1.5 + 0.5 * longest)
    ax, ay, az = _crowd_cell(crowd, (mx - reach - origin[0]) * inv_voxel, (my - reach - origin[1]) * inv_voxel,
                             (mz - reach - origin[2]) * inv_voxel, cells_per_voxel)
    bx, by, bz = _crowd_cell(crowd, (mx + reach - origin[0]) * inv_voxel, (my + reach - origin[1]) * inv_voxel,
                             (mz + reach - origin[2]) * inv_voxel, cells_per_voxel)
    grand = parents[branch]
    for i in range(ax, bx + 1):
        for j in range(ay, by + 1):
            for k in range(az, bz + 1):
                other = seg_head[i, j, k]
                while other >= 0:
                    up = parents[other]
                    if up == branch and other != branch:
                        # a sibling: it meets this one at p, but must not leave alongside it
                        ox, oy, oz = positions[other, 0] - px, positions[other, 1] - py, positions[other, 2] - pz
                        theirs = math.sqrt(ox * ox + oy * oy + oz * oz)
                        if ((qx - px) * ox + (qy - py) * oy + (qz - pz) * oz) > _SIBLING_COS * length * theirs:
                            return False
                    elif other != branch and other != grand:
                        ox, oy, oz = positions[up, 0], positions[up, 1], positions[up, 2]
                        ex, ey, ez = positions[other, 0], positions[other, 1], positions[other, 2]
                        theirs = math.sqrt((ex - ox) ** 2 + (ey - oy) ** 2 + (ez - oz) ** 2)
                        near = clearance * (length + theirs)
                        # (the two midpoints further apart than the half lengths and the gap: clear)
                        dx, dy, dz = 0.5 * (ox + ex) - mx, 0.5 * (oy + ey) - my, 0.5 * (oz + ez) - mz
                        bound = near + length / 3.0 + 0.5 * theirs
                        if (dx * dx + dy * dy + dz * dz < bound * bound
                                and _segment_gap(sx, sy, sz, qx, qy, qz, ox, oy, oz, ex, ey, ez) < near):
                            return False
                    other = seg_next[other]
    return True


# run state, one int64 array in and out of the chunked kernel
_N, _HEAD, _TAIL, _TRUNK_TIP, _FORK_NODE, _DONE, _CURSOR, _UNTIL, _ROUNDS, _ROUND_START = range(10)
_STATE_SIZE = 10


@numba.njit(cache=True, nogil=True)
def _start_run(origin, inv_voxel, constrained, crowd, cells_per_voxel, root, start, cursor, positions, parents,
               dirs, headings, depth, active, sprout, seg_head, seg_next, state):
    """Root and trunk tip of a fresh run; fills ``state``.

    Written as element loops, no slice or array expressions: each of those kinds pulls numba
    library code into the first compile (this kernel took about 3 CPU s; now a fraction)."""
    nx, ny, nz = crowd.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                crowd[i, j, k] = 0
    nx, ny, nz = seg_head.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                seg_head[i, j, k] = -1
    for a in range(3):
        positions[0, a] = root[a]
        positions[1, a] = start[a]
    parents[0] = -1
    depth[0] = 0
    parents[1] = 0
    depth[1] = 1
    tx, ty, tz = start[0] - root[0], start[1] - root[1], start[2] - root[2]
    norm = math.sqrt(tx ** 2 + ty ** 2 + tz ** 2)
    if norm > 0.0:
        dirs[1, 0], dirs[1, 1], dirs[1, 2] = tx / norm, ty / norm, tz / norm
    else:
        dirs[1, 0], dirs[1, 1], dirs[1, 2] = 0.0, 0.0, 1.0
    for a in range(3):
        headings[1, a] = dirs[1, a]
    sprout[0] = False
    sprout[1] = False
    for i in range(state.shape[0]):
        state[i] = 0
    state[_N], state[_HEAD], state[_TAIL] = 2, 0, 1
    state[_TRUNK_TIP] = 1  # the unforked trunk's top, -1 once it has forked
    state[_FORK_NODE] = 1  # the trunk's fork: all its limbs try, each harder than other children
    state[_CURSOR] = cursor
    state[_ROUND_START] = 2
    if constrained:
        cx, cy, cz = _crowd_cell(crowd, (start[0] - origin[0]) * inv_voxel, (start[1] - origin[1]) * inv_voxel,
                                 (start[2] - origin[2]) * inv_voxel, cells_per_voxel)
        crowd[cx, cy, cz] += 1
        # the node as a run-time int64 (state's), not the literal 1: one signature of the callee
        _register_segment(seg_head, seg_next, crowd, positions, parents, state[_TRUNK_TIP], origin, inv_voxel,
                          cells_per_voxel)
    active[0] = 1


@numba.njit(cache=True, nogil=True)
def _wake_dormant_buds(state, depth, active, sprout, min_gain, positions, origin, inv_voxel, crowd, cells_per_voxel,
                       max_crowding, kids, max_kids, rank):
    """When every branch has stopped, the buds along the limbs sprout (Palubicki et al. 2009:
    a bud grows where it has room): every branch node with fewer than ``max_kids`` children
    gets one lateral try, and the crowding grid decides which find free space. The trunk's fork
    never sprouts (its limbs are all it gets: no whorl of five or six there); the trunk below it
    sprouts in the first round only (as it did in a run that stopped inside its first chunk,
    whose state still held node 1 as the fork). False when the last round gained too little."""
    n = state[_N]
    if n - state[_ROUND_START] < min_gain * n and state[_ROUNDS] > 0:
        return False
    first_round = state[_ROUNDS] == 0
    state[_ROUNDS] += 1
    state[_ROUND_START] = n
    fork = state[_FORK_NODE]
    tail = 0
    for i in range(2, n):
        if i == fork or (i < fork and rank[i] == 0 and not first_round):
            continue
        if max_crowding > 0:  # a bud in a full cell has no room to sprout into: skip the search
            cell = _crowd_cell(crowd, (positions[i, 0] - origin[0]) * inv_voxel, (positions[i, 1] - origin[1]) * inv_voxel,
                               (positions[i, 2] - origin[2]) * inv_voxel, cells_per_voxel)
            if crowd[cell] >= max_crowding:
                continue
        if depth[i] >= 2 and kids[i] < max_kids:
            active[tail] = i
            sprout[i] = True
            tail += 1
    state[_HEAD], state[_TAIL] = 0, tail
    return tail > 0


@numba.njit(cache=True, nogil=True)
def _run_chunk(occupancy, origin, inv_voxel, constrained, crowd, walls, cells_per_voxel, order, iterations,
               max_nodes, lengths, spreads, rules, uniforms, positions, parents, dirs, headings, depth,
               active, sprout, seg_head, seg_next, kids, rank, base, state):
    """Grow until ``state[_DONE]`` reaches ``state[_UNTIL]`` or the run ends. Returns 0 while it
    goes on, 1 when it is finished, 2 when it died out early, _OUT_OF_RANDOMS when the
    uniforms ran out."""
    (lam, min_children, max_children, attempts, symmetric, planar, trunk_limbs, lateral_tan, straighten,
     pull, max_crowding, fork_z, shortest, stop_at_surface, cos_turn, dormant_rounds, min_gain,
     clearance, leader_spread, bud_kids, vigor, room_ahead, stem_spread, lean_x, lean_y, lean_z,
     terminal_buds) = rules
    longest = lengths[0]
    for i in range(1, lengths.shape[0]):  # (a loop: a reduction like lengths.max() costs compile time)
        longest = max(longest, lengths[i])
    n, head, tail = state[_N], state[_HEAD], state[_TAIL]
    trunk_tip, fork_node, done, cursor = state[_TRUNK_TIP], state[_FORK_NODE], state[_DONE], state[_CURSOR]
    per_iteration = 3 + 3 * max(max_children, trunk_limbs) * max(attempts, _FORK_ATTEMPTS, _BUD_ATTEMPTS)
    deepest = lengths.shape[0] - 1
    status = 0
    while True:
        if done >= iterations or n >= max_nodes:
            status = 1
            break
        if head >= tail:
            # (the buds read the fork from state: stored here, not only at the chunk's end, else a
            # run that stopped in its first chunk still held node 1 there, and the trunk's fork
            # itself sprouted laterals, a whorl of five or six)
            state[_N], state[_HEAD], state[_TAIL] = n, head, tail
            state[_FORK_NODE] = fork_node
            if state[_ROUNDS] >= dormant_rounds or not _wake_dormant_buds(
                    state, depth, active, sprout, min_gain, positions, origin, inv_voxel, crowd, cells_per_voxel,
                    max_crowding, kids, max_children + bud_kids, rank):
                status = 2
                break
            head, tail = state[_HEAD], state[_TAIL]
        if done >= state[_UNTIL]:
            break
        if cursor + per_iteration > uniforms.shape[0]:
            status = _OUT_OF_RANDOMS
            break
        branch, head, tail = _pick_active(order, active, head, tail, uniforms[cursor])
        # apical dominance: each lateral step away from the trunk's line makes extra children rarer
        count = _child_count(uniforms[cursor + 1], lam / vigor ** max(rank[branch] - 1, 0), min_children,
                             max_children)
        phase = uniforms[cursor + 2]  # fans and laterals turn by a random angle
        cursor += 3
        woken = sprout[branch]
        tip_bud = False
        if woken:
            sprout[branch] = False
            # a bud at a tip is its branch's terminal bud: it carries the branch on as a leader
            # (turned a little toward room), not as a lateral at the full angle, which made every
            # limb that the buds grew zig-zag by the lateral angle
            tip_bud = terminal_buds and kids[branch] == 0 and lateral_tan > 0.0 and not symmetric
            count = count if tip_bud else 2  # else child 0 (the leader) exists; child 1 is the bud's lateral
        level = min(depth[branch], deepest)  # a child's crown level = its parent's depth
        length, spread = lengths[level], spreads[level]
        px, py, pz = positions[branch, 0], positions[branch, 1], positions[branch, 2]
        gx, gy, gz = (px - origin[0]) * inv_voxel, (py - origin[1]) * inv_voxel, (pz - origin[2]) * inv_voxel
        if branch == trunk_tip:
            climb = fork_z - pz
            # the trunk climbs straight on while the fork is more than a quarter step away
            if climb > 0.25 * length:
                step = min(length, climb)
                ez = gz + step * inv_voxel
                if not constrained or _segment_inside(occupancy, gx, gy, gz, gx, gy, ez):
                    n, tail = _append(positions, dirs, headings, parents, depth, active, n, tail, branch,
                                      px, py, pz + step, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
                    sprout[n - 1] = False
                    kids[n - 1] = 0
                    kids[branch] += 1
                    rank[n - 1] = rank[branch]
                    base[n - 1] = -1
                    if constrained:
                        crowd[_crowd_cell(crowd, gx, gy, ez, cells_per_voxel)] += 1
                        _register_segment(seg_head, seg_next, crowd, positions, parents, n - 1, origin, inv_voxel,
                                          cells_per_voxel)
                    trunk_tip = n - 1
                    done += 1
                    continue
            trunk_tip = -1
            fork_node = branch
            if trunk_limbs > 0:
                count = trunk_limbs
        bx, by, bz = _base_direction(dirs, headings, branch, straighten)
        hx0, hy0, hz0 = headings[branch, 0], headings[branch, 1], headings[branch, 2]
        if branch == fork_node and lean_z > 0.0 and not woken:
            # the stem leaves its fork leaning toward the crown's bulk (the leader carries the wood
            # there instead of a lateral taking over at the full lateral angle)
            bx, by, bz = lean_x, lean_y, lean_z
            hx0, hy0, hz0 = lean_x, lean_y, lean_z
        if (room_ahead > 0.0 and lateral_tan > 0.0 and not woken and rank[branch] == 0
                and depth[branch] < depth[fork_node] + _ROOM_LEVELS):
            # the stem's leader turns toward room before it meets the crown's surface, and its
            # heading turns with it (the straightening pull does not undo the turn)
            rx, ry, rz = _toward_room(occupancy, gx, gy, gz, bx, by, bz, room_ahead * length * inv_voxel, planar)
            hx0, hy0, hz0 = _unit(hx0 + rx - bx, hy0 + ry - by, hz0 + rz - bz)
            bx, by, bz = rx, ry, rz
        fx, fy, fz = 0.0, 0.0, 0.0
        if constrained and pull > 0.0:
            fx, fy, fz = _free_space(crowd, walls, cells_per_voxel, gx, gy, gz, bx, by, bz)
        ux, uy, uz, wx, wy, wz = _sideways_frame(bx, by, bz, planar)
        first_child = n
        for child in range(1 if woken and not tip_bud else 0, count):
            if n >= max_nodes:
                break
            lateral = (lateral_tan > 0.0 or woken) and child > 0 and not symmetric
            tan = lateral_tan if lateral_tan > 0.0 else 0.7
            tries = attempts if branch != fork_node else max(attempts, _FORK_ATTEMPTS)
            for attempt in range(max(tries, _BUD_ATTEMPTS) if woken else tries):
                # a retry after a drop takes a random direction, even in a symmetric fan
                a, b = _offset_weights(symmetric and attempt == 0, planar, child, count, phase,
                                       uniforms[cursor], uniforms[cursor + 1])
                a, b = spread * a, spread * b
                if child == 0 and lateral_tan > 0.0 and not symmetric and (tip_bud or not woken):
                    # apical dominance: the leader goes on straighter, the stem (the trunk's line) most
                    share = stem_spread if rank[branch] == 0 else leader_spread
                    a, b = share * a, share * b
                if tip_bud:
                    # the way straight on was blocked when the branch stopped: each try turns a
                    # little further, up to _TIP_BUD_TURN of the lateral angle
                    la, lb = _lateral_weights(planar, 1, 2, phase, uniforms[cursor + 2], 1)
                    turn = _TIP_BUD_TURN * lateral_tan * (attempt + 1) / _BUD_ATTEMPTS
                    a, b = a + turn * la, b + turn * lb
                if lateral:
                    la, lb = _lateral_weights(planar, child, count, phase, uniforms[cursor + 2],
                                              attempt if not woken else 1)
                    a, b = a + tan * la, b + tan * lb
                cursor += 3
                cx = bx + a * ux + b * wx + pull * fx
                cy = by + a * uy + b * wy + pull * fy
                cz = bz + a * uz + b * wz + pull * fz
                scale = 1.0 / math.sqrt(cx * cx + cy * cy + cz * cz)
                cx, cy, cz = cx * scale, cy * scale, cz * scale
                # a limb never turns further than the turn limit from where it started, so it
                # cannot coil back through itself
                if not lateral and cx * hx0 + cy * hy0 + cz * hz0 < cos_turn:
                    continue
                # ... and no branch heads back toward the fork it came from (no pretzels)
                # (a low limb's wood measures from where it leaves the trunk: base)
                anchor = fork_node if base[branch] < 0 else base[branch]
                if cos_turn > -1.5 and (trunk_tip < 0 or anchor != fork_node) and branch != fork_node:
                    ox = px - positions[anchor, 0]
                    oy = py - positions[anchor, 1]
                    oz = pz - positions[anchor, 2]
                    if cx * ox + cy * oy + cz * oz < _INWARD_COS * math.sqrt(ox * ox + oy * oy + oz * oz):
                        continue
                step = length
                if constrained:
                    step = _fitting_length(occupancy, gx, gy, gz, cx, cy, cz, length * inv_voxel,
                                           shortest * inv_voxel) / inv_voxel
                    if step == 0.0:
                        continue
                    g_end = inv_voxel * step
                    cell = _crowd_cell(crowd, gx + g_end * cx, gy + g_end * cy, gz + g_end * cz, cells_per_voxel)
                    if max_crowding > 0 and crowd[cell] >= max_crowding:
                        continue
                    # nor may it cut through a crowd on its way (a limb grown there before)
                    mid = _crowd_cell(crowd, gx + 0.5 * g_end * cx, gy + 0.5 * g_end * cy, gz + 0.5 * g_end * cz,
                                      cells_per_voxel)
                    if max_crowding > 0 and mid != cell and crowd[mid] >= max_crowding:
                        continue
                    # and no limb passes through another (or right past it)
                    if clearance > 0.0 and depth[branch] < depth[fork_node] + _CLEAR_LEVELS and not _clear_of_limbs(
                            seg_head, seg_next, crowd, positions, parents, branch, px, py, pz, px + step * cx,
                            py + step * cy, pz + step * cz, origin, inv_voxel, cells_per_voxel, clearance, longest):
                        continue
                    crowd[cell] += 1
                qx, qy, qz = px + step * cx, py + step * cy, pz + step * cz
                # a lateral starts a limb of its own; the leader keeps its parent's
                if lateral:
                    hx, hy, hz = cx, cy, cz
                else:
                    hx, hy, hz = hx0, hy0, hz0
                n, tail = _append(positions, dirs, headings, parents, depth, active, n, tail, branch,
                                  qx, qy, qz, cx, cy, cz, hx, hy, hz)
                sprout[n - 1] = False
                kids[n - 1] = 0
                kids[branch] += 1
                base[n - 1] = base[branch]
                if lateral:  # the trunk's limbs lead alike (1); a side limb off the stem or a limb is weaker
                    rank[n - 1] = 1 if branch == fork_node else rank[branch] + (2 if rank[branch] == 0 else 1)
                else:
                    rank[n - 1] = rank[branch]
                if constrained and clearance > 0.0 and depth[n - 1] <= depth[fork_node] + _CLEAR_LEVELS:
                    _register_segment(seg_head, seg_next, crowd, positions, parents, n - 1, origin, inv_voxel,
                                      cells_per_voxel)
                break
            if child == 0 and stop_at_surface and n == first_child and branch != fork_node:
                break  # the leader met the surface: the branch ends here, laterals included
        done += 1
    state[_N], state[_HEAD], state[_TAIL] = n, head, tail
    state[_TRUNK_TIP], state[_FORK_NODE], state[_DONE], state[_CURSOR] = trunk_tip, fork_node, done, cursor
    return status


def _crowd_cell_py(crowd, g, cells_per_voxel):
    """_crowd_cell for Python callers (calling the kernel from Python would compile it once more)."""
    return tuple(min(max(int(g[k] * cells_per_voxel), 0), crowd.shape[k] - 1) for k in range(3))


def _attach_ring_limbs(targets, start_args, state, kids):
    """After a fresh run's start (root and trunk up to the fork under a ring): one straight limb
    from the fork to each target, each an active branch heading the way its limb rises, and the
    fork done (its limbs are all it gets)."""
    origin, inv_voxel, constrained, crowd, cells_per_voxel = start_args[:5]
    positions, parents, dirs, headings, depth, active, sprout, seg_head, seg_next = start_args[-1]
    fork = int(state[_N]) - 1
    n, tail = int(state[_N]), int(state[_HEAD])  # the fork itself is not grown on
    for target in targets:
        if n >= len(positions):
            break
        way = target - positions[fork]
        way = way / np.linalg.norm(way)
        positions[n], dirs[n], headings[n] = target, way, way
        parents[n], depth[n], sprout[n], kids[n] = fork, depth[fork] + 1, False, 0
        kids[fork] += 1
        active[tail] = n
        if constrained:
            crowd[_crowd_cell_py(crowd, (target - origin) * inv_voxel, cells_per_voxel)] += 1
            cell = _crowd_cell_py(crowd, (0.5 * (target + positions[fork]) - origin) * inv_voxel, cells_per_voxel)
            seg_next[n] = seg_head[cell]
            seg_head[cell] = n
        n, tail = n + 1, tail + 1
    state[_N], state[_TAIL], state[_ROUND_START] = n, tail, n
    state[_TRUNK_TIP], state[_FORK_NODE] = -1, fork


def _attach_low_limbs(low, start_args, state, kids, rank, base):
    """After a fresh run's start (root, then the crown's start as the trunk tip): the trunk gets a
    node at each low limb's height, and each of those one straight limb to its target, a part of
    the crown beside the trunk below where the trunk enters the crown (a gallows' post). The limbs
    are active branches heading the way they leave the trunk; their wood measures its turns from
    where it leaves it (``base``), not from the trunk's fork above."""
    origin, inv_voxel, constrained, crowd, cells_per_voxel = start_args[:5]
    positions, parents, dirs, headings, depth, active, sprout, seg_head, seg_next = start_args[-1]
    k = len(low)
    if 2 + 2 * k > len(positions):
        return
    start = positions[1].copy()
    seg_head[_crowd_cell_py(crowd, (0.5 * (positions[0] + start) - origin) * inv_voxel, cells_per_voxel)] = -1
    up = dirs[1].copy()
    tip = k + 1
    for i, (z, _) in enumerate(low, start=1):  # the trunk, root to the crown's start
        positions[i] = (start[0], start[1], z)
    positions[tip] = start
    for i in range(1, tip + 1):
        parents[i], dirs[i], headings[i], sprout[i], kids[i], rank[i], base[i] = i - 1, up, up, False, 1, 0, -1
        depth[i] = 0 if i < tip else 1  # the crown's levels count from the crown's start
    kids[tip] = 0
    for j, (_, target) in enumerate(low):
        node, trunk = tip + 1 + j, 1 + j
        way = (target - positions[trunk]) / np.linalg.norm(target - positions[trunk])
        positions[node], dirs[node], headings[node] = target, way, way
        parents[node], depth[node], sprout[node], kids[node], rank[node], base[node] = trunk, 1, False, 0, 2, trunk
        kids[trunk] += 1
        active[1 + j] = node
        crowd[_crowd_cell_py(crowd, (target - origin) * inv_voxel, cells_per_voxel)] += 1
    n = tip + 1 + k
    if constrained:
        for node in range(1, n):
            cell = _crowd_cell_py(crowd, (0.5 * (positions[node] + positions[parents[node]]) - origin) * inv_voxel,
                                  cells_per_voxel)
            seg_next[node] = seg_head[cell]
            seg_head[cell] = node
    active[0] = tip
    state[_N], state[_HEAD], state[_TAIL], state[_ROUND_START] = n, 0, 1 + k, n
    state[_TRUNK_TIP], state[_FORK_NODE] = tip, tip


def _grow_runs(kernel_args, start_args, iterations, max_restarts, min_new_branches, progress, state,
               ring_targets=None, low=None):
    """Growth with the thesis' guard: a run that dies out with fewer than
    ``min_new_branches`` new branches is rerun (up to ``max_restarts`` times) with fresh
    random numbers; if none gets there, the best run is replayed from its cursor.
    Each run goes in chunks of about 0.05 s, reporting progress between them. Under a ring,
    every run starts with the limbs from the fork to ``ring_targets``; beside a low crown part, with
    the ``low`` limbs (``low_limbs``).
    Returns (nodes, uniforms used), nodes _OUT_OF_RANDOMS when the uniforms ran out."""

    kids, rank, base = kernel_args[-3:]

    def run(cursor):
        _start_run(*start_args[:-1], cursor, *start_args[-1], state)
        kids[0], kids[1] = 1, 0
        rank[0], rank[1] = 0, 0
        base[0], base[1] = -1, -1
        if low:
            _attach_low_limbs(low, start_args, state, kids, rank, base)
        if ring_targets is not None:
            _attach_ring_limbs(ring_targets, start_args, state, kids)
            rank[:int(state[_N])] = 1  # the ring's limbs lead alike, like the trunk's limbs
            rank[:int(state[_FORK_NODE]) + 1] = 0
        chunk = ChunkTimer(first=256, most=1 << 24)
        while True:
            state[_UNTIL] = state[_DONE] + chunk.next()
            status = _run_chunk(*kernel_args, state)
            if status != 0:
                return status
            progress(state[_DONE] / max(iterations, 1))

    cursor, best_nodes, best_cursor = 0, -1, 0
    for _ in range(max_restarts + 1):
        run_cursor = cursor
        status = run(cursor)
        cursor, n = int(state[_CURSOR]), int(state[_N])
        if status == _OUT_OF_RANDOMS:
            return _OUT_OF_RANDOMS, cursor
        if status != 2 or n - 2 >= min_new_branches:
            return n, cursor
        if n > best_nodes:
            best_nodes, best_cursor = n, run_cursor
    run(best_cursor)
    return int(state[_N]), int(state[_CURSOR])


# -- Python side ---------------------------------------------------------------------------
def resolve(params: Params) -> Params:
    """The parameters a preset stands for (unchanged when the preset is 'none'), checked."""
    if params.preset != "none":
        params = dataclasses.replace(params, **PRESETS[params.preset])
    _params.validate(params)
    if params.min_children > params.max_children:
        raise TreeGrowthError(f"min_children ({params.min_children}) must not exceed max_children "
                         f"({params.max_children})")
    if params.min_length > params.branch_length:
        raise TreeGrowthError(f"min_length ({params.min_length}) must not exceed branch_length "
                         f"({params.branch_length})")
    return params


def _first_roomy_run(column) -> int:
    """Lowest cell of the first inside run of a voxel column that is at least a tenth as long
    as its longest: a thin sliver at the crown's bottom (a foot, a lip) leaves the trunk's
    fork no room, so the trunk passes it by."""
    padded = np.concatenate([[False], column, [False]]).astype(np.int8)
    edges = np.diff(padded)
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs = ends - starts
    return int(starts[np.argmax(runs >= max(3, 0.1 * runs.max()) if runs.max() >= 3 else runs == runs.max())])


def _column_thin(volume, root_xy, length) -> bool:
    """True when the crown straight above the root is less than ``length`` deep in all (but not
    empty) while the crown reaches more than twice that far around: a thin bridge, like a
    dumbbell's neck, where the trunk's limbs would have to fork flat along it."""
    ix, iy = np.floor((np.asarray(root_xy, np.float64) - volume.origin[:2]) / volume.voxel_size).astype(int)
    nx, ny, _ = volume.shape
    if not (0 <= ix < nx and 0 <= iy < ny):
        return False
    depth = int(volume.occupancy[ix, iy].sum()) * volume.voxel_size
    lo, hi = volume.occupied_bounds()
    return 0.0 < depth < length and float((hi - lo)[:2].max()) > 4.0 * length


def _column_over_legs(volume, params: Params, root, length) -> bool:
    """True when the crown over the root begins in its upper half while the crown's lower parts
    stand away from the trunk, out of the low limbs' reach (an arch's legs): a trunk rising to the
    top would fill them only with limbs hanging down."""
    if _column_empty(volume, root[:2]):
        return False
    lo, hi = volume.occupied_bounds()
    start = crown_start(volume, root[:2])
    return bool(start[2] - lo[2] > 0.5 * (hi[2] - lo[2])
                and not low_limbs(volume, params, start, length, float(root[2])))


def crown_start(volume, root_xy) -> np.ndarray:
    """Where the crown begins: the centre of the lowest inside cell above the root, or,
    when no inside cell lies straight above it (a ring), the inside cell nearest to the
    point under the root at the crown's bottom height, height counting double so that the
    trunk meets the crown low."""
    column = (np.asarray(root_xy, dtype=np.float64) - volume.origin[:2]) / volume.voxel_size
    ix, iy = np.floor(column).astype(int)
    nx, ny, _ = volume.shape
    if 0 <= ix < nx and 0 <= iy < ny and volume.occupancy[ix, iy].any():
        cell = np.array([ix, iy, _first_roomy_run(volume.occupancy[ix, iy])])
    else:
        cells, _ = volume.inside_index_sample()  # (every cell up to 2M: argwhere took 3 GB at detail 512)
        foot = np.array([*column, cells[:, 2].min() + 0.5])
        off = (cells + 0.5 - foot) * np.array([1.0, 1.0, 2.0])
        cell = cells[np.argmin(np.einsum("ij,ij->i", off, off))]
    return volume.origin + (cell + 0.5) * volume.voxel_size


def auto_iterations(volume, params: Params, crown_size: float) -> int:
    """Enough iterations for the shortest branches to fill the crown about once."""
    if params.iterations > 0:
        return params.iterations
    shortest = params.min_length * crown_size
    return int(min(max(volume.volume / shortest**3 * 0.4, 100), 10_000_000))


def level_tables(params: Params, crown_size: float, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Branch length and sideways spread of the children of a parent at each depth."""
    k = np.arange(levels, dtype=np.float64)
    # the trunk tip has depth 1; its children are the first crown level
    exponent = np.maximum(k - 1.0, 0.0)
    lengths = np.maximum(params.branch_length * params.length_decay**exponent, params.min_length) * crown_size
    spreads = params.spread * params.spread_decay**exponent
    return lengths, spreads


def crowding_grid(volume, params: Params, crown_size: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Crowding cells (twice the shortest branch across, at least one voxel): empty counts
    of branch ends, the walls (each cell's outside share, weighted like a full cell) and
    the cells per voxel. A single cell when nothing uses them."""
    if not params.constrained or (params.max_crowding == 0 and params.free_space_pull == 0.0
                                  and params.clearance == 0.0):
        return np.zeros((1, 1, 1), np.int32), np.zeros((1, 1, 1), np.float32), 0.0
    f = max(int(round(2.0 * params.min_length * crown_size / volume.voxel_size)), 1)
    shape = -(-np.asarray(volume.shape) // f)  # ceil
    padded = np.zeros(tuple(shape * f), bool)
    nx, ny, nz = volume.shape
    padded[:nx, :ny, :nz] = volume.occupancy
    inside = padded.reshape(shape[0], f, shape[1], f, shape[2], f).mean(axis=(1, 3, 5))
    full = float(max(params.max_crowding, 1))
    return np.zeros(tuple(shape), np.int32), ((1.0 - inside) * full).astype(np.float32), 1.0 / f


#: the least crown beside the trunk, in branch lengths cubed, worth low limbs (a gallows' post: 2.3)
LOW_PART = 0.5


def low_limbs(volume, params: Params, start, length, ground) -> list:
    """[(trunk height, target)] of the trunk's low limbs: where part of the crown lies beside the
    trunk below the crown's start (a gallows' post, a bracket's foot), within a branch ``length``
    of the trunk, the trunk sends one straight limb into it per ``length`` of its height, rising
    at the lateral angle, as a real tree's lower limbs grow into the light beside it; the
    limbs then grow on inside the part. Empty when there is none or the rule is off."""
    if not (params.low_limbs and params.constrained and params.lateral_angle > 0.0 and not params.symmetric
            and not params.planar):
        return []
    # every inside cell up to 2M, else every s-th (listing them all took 3.5 GB and 57 s at detail 512)
    cells, step = volume.inside_sample()
    off = cells[:, :2] - np.asarray(start[:2])
    rho = np.hypot(off[:, 0], off[:, 1])
    top = start[2] - 0.5 * length
    near = (cells[:, 2] < top) & (rho <= length)
    if near.sum() * step * volume.voxel_size ** 3 < LOW_PART * length ** 3:
        return []  # a sliver beside the trunk (a chin, a flank) would get a limb glued along the trunk
    rise = 1.0 / math.tan(params.lateral_angle)  # height gained per horizontal metre
    lowest = float(cells[near, 2].min())
    limbs = []
    for bottom in np.arange(lowest, top, length):
        band = np.flatnonzero(near & (cells[:, 2] >= bottom) & (cells[:, 2] < bottom + length))
        if not len(band):
            continue
        closest = band[np.argmin(rho[band])]
        azimuth = np.arctan2(off[closest, 1], off[closest, 0])
        across = np.angle(np.exp(1j * (np.arctan2(off[band, 1], off[band, 0]) - azimuth))) * rho[band]
        # half a branch into the part, near the band's bottom, on the side nearest the trunk
        cost = ((rho[band] - rho[closest] - 0.5 * length) ** 2 + (cells[band, 2] - bottom) ** 2 + across ** 2)
        target = cells[band[np.argmin(cost)]]
        z = float(target[2] - rise * np.hypot(*(target[:2] - start[:2])))
        if z > start[2] - volume.voxel_size or (limbs and z < limbs[-1][0] + 0.25 * length):
            continue
        if z > ground + 0.25 * length:  # (a limb from the root's height would be a second trunk)
            limbs.append((z, target))
    return limbs


#: the stem leans from its fork toward the crown's bulk above it by at most this share of the lateral
#: angle, where that bulk lies at least STEM_LEAN_LEAST (radians) off the vertical (below it the crown
#: stands over the trunk and the stem goes straight up, as it always did)
STEM_LEAN = 0.5
STEM_LEAN_LEAST = 0.15


def stem_lean(volume, params: Params, start, fork_z, upright=True) -> tuple[float, float, float]:
    """The unit direction the stem leaves the trunk's fork in: toward the centre of the crown above
    the fork (a gallows' beam reaching out to one side), by at most STEM_LEAN x the lateral angle;
    (0, 0, 0) when the rule does not apply (the stem's room rule off, a ring's fork). Without it the
    lateral toward the crown's long side carried most of the wood and the trunk kinked into it at the
    full lateral angle. The moments are sums over the grid's axes (no list of inside cells)."""
    if not (upright and params.constrained and params.room_ahead > 0.0 and params.lateral_angle > 0.0
            and not params.symmetric and not params.planar):
        return 0.0, 0.0, 0.0
    fz = max(float(start[2]), float(fork_z))
    k0 = int(max(math.floor((fz - volume.origin[2]) / volume.voxel_size), 0))
    above = volume.occupancy[:, :, k0:]
    total = float(np.count_nonzero(above))
    if total == 0.0:
        return 0.0, 0.0, 0.0
    centre = np.array([(above.sum(axis=(1, 2)) * np.arange(above.shape[0])).sum(),
                       (above.sum(axis=(0, 2)) * np.arange(above.shape[1])).sum(),
                       (above.sum(axis=(0, 1)) * np.arange(above.shape[2])).sum()]) / total
    centre = volume.origin + (centre + [0.5, 0.5, 0.5 + k0]) * volume.voxel_size
    way = centre - np.array([start[0], start[1], fz])
    side = float(np.hypot(way[0], way[1]))
    tilt = math.atan2(side, max(float(way[2]), 1e-9))
    if tilt < STEM_LEAN_LEAST:
        return 0.0, 0.0, 0.0
    tilt = min(tilt, STEM_LEAN * params.lateral_angle)
    return (math.sin(tilt) * way[0] / side, math.sin(tilt) * way[1] / side, math.cos(tilt))


def thesis_params(**values) -> Params:
    """Params that grow the thesis' fractal (its rule, with any overrides)."""
    # (the fixed 1 m trunk under a sunken crown, as before the automatic one)
    return _params.make(Params, **{**THESIS_RULE, "children_lambda": 3.5, "min_length": 0.03, "trunk_length": 1.0,
                                   **values})


def grow(volume, params: Params, rng, progress=None) -> Skeleton:
    """Grow a fractal tree into ``volume``; the same ``rng`` state gives the same tree."""
    params = resolve(params)
    if volume.is_empty():
        raise TreeGrowthError("the crown volume is empty: nothing to grow into")
    lo, hi = volume.occupied_bounds()
    crown_size = float((hi - lo).max())
    _, root = ground_and_root(volume, params.trunk_length)
    ring_targets = None
    first_length = params.branch_length * crown_size
    bridge = _column_thin(volume, root[:2], first_length) or _column_over_legs(volume, params, root, first_length)
    if (params.constrained and params.ring_fork and not params.symmetric
            and (_column_empty(volume, root[:2]) or bridge)):
        # a ring (or a thin bridge of crown over the root, a dumbbell's neck, which leaves the trunk's
        # limbs no room to fork in, or an arch's top over its legs): the trunk stands under the middle,
        # forks below the crown and sends a limb to each part
        phase = float(np.random.default_rng([int(params.trunk_limbs), 7]).random()) * 2.0 * math.pi
        angle = params.lateral_angle if params.lateral_angle > 0.0 else RING_LIMB_ANGLE
        start, ring_targets = ring_limbs(volume, root, phase, limbs=max(params.trunk_limbs, 2), angle=angle,
                                         clear=first_length if bridge else 0.0)
        if one_sided_legs(volume, root, ring_targets):
            ring_targets = None  # (a cascade's lone hanging arm: the trunk rises into the crown instead)
    if ring_targets is None:
        start = crown_start(volume, root[:2])
        root = np.array([start[0], start[1], min(root[2], start[2])])  # a straight, upright trunk
    report = Progress(progress)
    seed = int(rng.integers(0, 2**63 - 1))
    positions, parents, depth, rank, low = _grow_from(volume, params, crown_size, root, start, ring_targets, seed,
                                                      report)
    parts = params.reach_parts and params.constrained and not params.symmetric
    if parts:
        positions, parents, parts = _grow_far_parts(volume, params, crown_size, positions, parents, rank, seed,
                                                    report)
    if params.fill_pockets and params.constrained and not params.symmetric and params.iterations == 0:
        # (only when growth stopped by itself: a set iteration count is the tree's budget)
        memo = {}
        for round_ in range(POCKET_ROUNDS):
            report.again()
            positions, parents, pockets = _grow_pockets(volume, params, crown_size, positions, parents, seed,
                                                        report, round_, memo)
            parts = parts or pockets
            if not pockets:
                break
    if params.unhook_limbs and params.constrained and not params.symmetric:
        unhooked = _unhook_limbs(volume, positions, parents)
        parts = parts or bool((unhooked[1] != parents).any())
        positions, parents = unhooked
    report.done()
    # (with low limbs the kernel's depths count crown levels, not segments: the Skeleton counts its own)
    return Skeleton(positions, parents, depth=None if low or parts else depth)


def _grow_from(volume, params: Params, crown_size, root, start, ring_targets, seed, report, low_ok=True):
    """(positions, parents, depth, rank, low limbs) of a tree grown into ``volume`` from ``root`` with its
    trunk to ``start`` (and the ring's limbs, or the low limbs when ``low_ok``), ``seed`` drawing its
    random numbers."""
    # contiguous float64 points, as the kernels were compiled for (a pocket's start is a row of a
    # sliced array: a 1-D 'A' array there compiled _start_run anew in the grow, 1.2 s)
    root, start = (np.ascontiguousarray(p, dtype=np.float64) for p in (root, start))
    iterations = auto_iterations(volume, params, crown_size)
    widest_fork = max(params.max_children, params.trunk_limbs)
    max_nodes = int(min(params.max_branches + 1, 2 + iterations * widest_fork))
    lengths, spreads = level_tables(params, crown_size, levels=64)  # deeper levels keep level 63's
    lo, hi = volume.occupied_bounds()
    fork_z = float(lo[2] + params.fork_height * (hi[2] - lo[2]))
    low = (low_limbs(volume, params, start, float(lengths[1]), float(root[2]))
           if ring_targets is None and low_ok else [])

    crowd, walls, cells_per_voxel = crowding_grid(volume, params, crown_size)
    rules = (float(params.children_lambda), int(params.min_children), int(params.max_children),
             int(params.child_attempts), bool(params.symmetric), bool(params.planar), int(params.trunk_limbs),
             math.tan(params.lateral_angle), float(params.straighten), float(params.free_space_pull),
             int(params.max_crowding), fork_z,
             float(params.min_length * crown_size),
             bool(params.stop_at_surface and params.lateral_angle > 0.0 and not params.symmetric),
             float(math.cos(params.max_turn)) if params.max_turn < math.pi and params.constrained else -2.0,
             int(params.dormant_rounds if params.constrained and not params.symmetric else 0), _MIN_ROUND_GAIN,
             float(params.clearance if params.constrained else 0.0), float(params.leader_spread),
             _BUD_KIDS, float(params.lateral_vigor),
             float(params.room_ahead if params.constrained and not params.symmetric else 0.0),
             float(params.stem_spread), *stem_lean(volume, params, start, fork_z, ring_targets is None and low_ok),
             bool(params.terminal_buds))

    positions = np.empty((max_nodes, 3))
    dirs = np.empty((max_nodes, 3))
    headings = np.empty((max_nodes, 3))
    parents = np.empty(max_nodes, np.int32)
    depth = np.empty(max_nodes, np.int32)
    active = np.empty(max_nodes, np.int64)
    sprout = np.zeros(max_nodes, np.bool_)
    kids = np.zeros(max_nodes, np.int32)  # children per node
    # 0: the stem (the trunk and its leader); 1: the trunk's (or ring's) limbs; a side limb off the
    # stem 2; each lateral step further one more (_run_chunk)
    rank = np.zeros(max_nodes, np.int32)
    base = np.full(max_nodes, -1, np.int32)  # the node a low limb leaves the trunk at (-1: the trunk's fork)
    seg_head = np.full(crowd.shape, -1, np.int32)
    seg_next = np.full(max_nodes, -1, np.int32)
    state = np.zeros(_STATE_SIZE, np.int64)
    # A larger draw from the same seed starts with the same numbers, so running out and
    # retrying with more keeps the tree identical.
    # about 6 numbers a branch grow it, more where children get dropped; the rest is slack
    size = 12 * min(iterations, max_nodes) + 64 * (params.max_restarts + 1)
    while True:
        uniforms = np.random.default_rng(seed).random(size)
        inv_voxel = 1.0 / volume.voxel_size
        kernel_args = (volume.occupancy, volume.origin, inv_voxel, params.constrained, crowd, walls,
                       cells_per_voxel, _ORDER_CODE[params.order], iterations, max_nodes, lengths, spreads, rules,
                       uniforms, positions, parents, dirs, headings, depth, active, sprout, seg_head, seg_next, kids,
                       rank, base)
        start_args = (volume.origin, inv_voxel, params.constrained, crowd, cells_per_voxel, root, start,
                      (positions, parents, dirs, headings, depth, active, sprout, seg_head, seg_next))
        n, used = _grow_runs(kernel_args, start_args, iterations, params.max_restarts, params.min_new_branches,
                             report, state, ring_targets, low)
        if n != _OUT_OF_RANDOMS:
            break
        size *= 2
    return positions[:n].copy(), parents[:n].copy(), depth[:n].copy(), rank[:n].copy(), low


def _grow_far_parts(volume, params: Params, crown_size, positions, parents, rank, seed, report):
    """(positions, parents, grown) with a crown grown into each separate part of the crown that the
    tree did not reach (far_part_limbs): from the nearest node of the stem or the trunk's limbs, a
    straight limb to the part and a tree of its own from there, as from a trunk. The fractal's
    branches never leave the crown, so nothing else ever crosses to such a part, however narrow
    the gap."""
    thick = np.flatnonzero(rank <= 1)
    limbs = far_part_limbs(volume, positions[thick], volume.voxel_size, reached_by=positions,
                           with_parts=True)
    pieces_pos, pieces_par, starts = [positions], [parents], []
    count = len(positions)
    for k, (node, target, blocks, f) in enumerate(limbs):
        attach = int(thick[node]) if node < len(thick) else starts[node - len(thick)]
        root = (positions[attach] if attach < len(positions)
                else np.vstack(pieces_pos)[attach])
        room = params.max_branches + 1 - count  # the sub-tree's nodes but its root, within max_branches
        if room < 8:
            break
        sub = type(volume)(_part_cells(volume, blocks, f), volume.origin, volume.voxel_size)
        p, q, _, _, _ = _grow_from(sub, dataclasses.replace(params, max_branches=room), crown_size, root, target,
                                   None, seed + 1 + k, report, low_ok=False)
        pieces_pos.append(p[1:])
        pieces_par.append(np.where(q[1:] == 0, attach, q[1:] - 1 + count).astype(np.int32))
        starts.append(count)  # the part's trunk top (its node 1) carries the next limb
        count += len(p) - 1
    if len(pieces_pos) == 1:
        return positions, parents, False
    return np.vstack(pieces_pos), np.concatenate(pieces_par), True


#: an empty pocket of the crown (farther than POCKET_REACH first branches from every branch: about
#: where a twig's leaves stop closing the crown, 0.18 m of a 3 m crown) of at least POCKET_SIZE first
#: branches cubed grows a crown of its own; the pockets are found in blocks POCKET_BLOCK first
#: branches wide
POCKET_REACH = 0.4
POCKET_SIZE = 0.3
POCKET_BLOCK = 0.2
#: a pocket's limb aims at the best of about this many of its cells (the score of every node against
#: every one of 512 took 0.25 s on an 8600-node tree)
POCKET_SAMPLES = 128
#: pockets are looked for again after growing into them, at most this many times
POCKET_ROUNDS = 3
#: a pocket whose wood would press a limb into another, or whose crown died at its start, tries at
#: most this many other nodes
POCKET_RETRIES = 6
#: a pocket's limb tries the best 64 (node, cell) pairs, then the best 1024 (a pocket round a bend:
#: a hand's two fingers, the nearest nodes see it only across the gap between them)
POCKET_PAIRS = (64, 1024)
#: a pocket's crown with fewer nodes than its cells / this died at its start (grown ones: 20-250;
#: stunted ones 600-5600 at detail 128)
POCKET_CELLS_PER_NODE = 400
POCKET_STUNTED = 16  # (and fewer nodes than this: a big pocket's crown of 190 nodes has grown)
#: limb_through_limb's thresholds (core/structure.py): segments of this share of the trunk's radius are
#: thick, two thick tubes closer than PRESS_OVERLAP x their radii press into each other unless they are
#: within PRESS_FORK x their radii of each other along the tree (at their fork)
PRESS_THICK, PRESS_OVERLAP, PRESS_FORK = 0.2, 0.8, 3.0


def _empty_pockets(volume, positions, reach, least, block, memo=None):
    """(pocket cells, pocket's largest extent), one pocket after another: the crown's parts farther
    than ``reach`` from every node (to the nearest whole block), in blocks about ``block`` wide that are mostly inside, each at
    least ``least`` m^3, largest first: a star's point, a leg the limbs never turned into, a ring's
    stretch between two limbs. (The reach once rounded up to whole blocks: half a first branch
    became 0.28 m, and a torus' gaps between its limbs went unseen.) ``memo`` keeps the blocks
    between rounds."""
    f = max(int(block / volume.voxel_size), 1)
    shape = np.asarray(volume.shape)
    blocks = -(-shape // f)
    memo = {} if memo is None else memo
    if "inside" not in memo:  # (a bool copy and an integer count: a float32 copy took 4 bytes a cell)
        padded = np.zeros(tuple(blocks * f), np.bool_)
        padded[:shape[0], :shape[1], :shape[2]] = volume.occupancy
        count = padded.reshape(blocks[0], f, blocks[1], f, blocks[2], f).sum(axis=(1, 3, 5), dtype=np.int32)
        memo["inside"] = 2 * count >= f ** 3  # (at least half of the block's cells inside)
    inside = memo["inside"]
    width = f * volume.voxel_size
    near = np.zeros(tuple(blocks), bool)
    index = np.floor((positions - volume.origin) / width).astype(int)
    ok = np.all((index >= 0) & (index < blocks), axis=1)
    near[tuple(index[ok].T)] = True
    k = max(int(round(reach / width)), 1)
    for axis in range(3):  # a box k blocks around every node's block, one axis at a time
        grown = near.copy()
        for step in range(1, k + 1):
            grown[tuple(slice(step, None) if a == axis else slice(None) for a in range(3))] |= \
                near[tuple(slice(None, -step) if a == axis else slice(None) for a in range(3))]
            grown[tuple(slice(None, -step) if a == axis else slice(None) for a in range(3))] |= \
                near[tuple(slice(step, None) if a == axis else slice(None) for a in range(3))]
        near = grown
    labels = label_blocks(inside & ~near, diagonal=True)  # (small grids: blocks half a reach wide)
    ids, counts = np.unique(labels[labels > 0], return_counts=True)
    # one pocket's cells at a time (a generator): each is a grid the crown's size, 134 MB at detail 512
    for part in ids[np.argsort(-counts, kind="stable")]:
        if counts[ids == part][0] * width ** 3 < least:
            break
        cells = _part_cells(volume, labels == part, f)
        if cells.any():
            yield cells, float(_extent_in_cells(cells) * volume.voxel_size)


def _extent_in_cells(cells) -> int:
    """The largest side, in cells, of the box around the True cells (from each axis' projection: an
    argwhere listed 24 bytes a cell)."""
    spans = [np.flatnonzero(cells.any(axis=tuple(a for a in range(3) if a != k))) for k in range(3)]
    return max(int(s[-1] - s[0] + 1) for s in spans)


def _enters_and_stays(volume, a, b):
    """True when the straight segment a-b, once inside the crown, stays inside to b: a limb may rise
    from the trunk below the crown into it, but never leaves it and comes back in across a gap. Every
    cell the segment passes through is looked at, in order (the midpoints between its crossings of
    the voxel planes): samples every half voxel let a long limb cut a corner outside."""
    g0, g1 = (a - volume.origin) / volume.voxel_size, (b - volume.origin) / volume.voxel_size
    way = g1 - g0
    crossings = [np.array([0.0, 1.0])]
    for axis in range(3):
        if abs(way[axis]) > 1e-12:
            lo, hi = sorted((g0[axis], g1[axis]))
            planes = np.arange(np.floor(lo) + 1.0, np.ceil(hi))
            crossings.append((planes - g0[axis]) / way[axis])
    t = np.unique(np.clip(np.concatenate(crossings), 0.0, 1.0))
    middles = np.append(0.5 * (t[1:] + t[:-1]), 1.0)
    cell = np.floor(g0 + np.outer(middles, way)).astype(int)
    ok = np.all((cell >= 0) & (cell < volume.shape), axis=1)
    inside = np.zeros(len(cell), bool)
    inside[ok] = volume.occupancy[tuple(cell[ok].T)]
    if not inside[-1]:
        return False
    first = int(np.argmax(inside))
    return bool(inside[first:].all())


def _grow_pockets(volume, params: Params, crown_size, positions, parents, seed, report, round_=0, memo=None):
    """(positions, parents, grown) with a small crown grown into each empty pocket of the crown
    (_empty_pockets), its branches sized to the pocket. The main growth leaves such a pocket when
    its limbs end before a narrow part (a star's point, a capsule's foot); dormant buds are too far
    to reach it. The pocket's limb rises from the trunk, as a low limb, where the pocket lies beside
    it below the crown (in the first ``round_`` only: the trunk's new nodes are numbered then); else it
    leaves the nearest node it reaches in a straight line inside. A pocket of two lobes joined by a
    narrow stretch (a star's two lower points) may fill only one: the next round finds the other."""
    first = params.branch_length * crown_size
    pockets = _empty_pockets(volume, positions, POCKET_REACH * first, POCKET_SIZE * first ** 3, POCKET_BLOCK * first,
                             memo)
    pieces_pos, pieces_par = [positions], [parents]
    joins = []  # heights of the new trunk nodes, in the order their limbs were grown
    count = len(positions)
    blocked = np.zeros(len(positions), bool)  # nodes on a limb that pocket wood would press into another
    for k, (cells, extent) in enumerate(pockets):  # (_empty_pockets yields them one at a time)
        report.again()
        sub = type(volume)(cells, volume.origin, volume.voxel_size)
        sample = sub.centres_every(sub.cell_count // POCKET_SAMPLES)  # (without listing every cell)
        node, start, cell = _pocket_limb(volume, params, positions, parents, sample, first, round_ == 0)
        if cell is None:
            continue
        room = params.max_branches + 1 - count  # the sub-tree's nodes but its root, within max_branches
        if room < 8:
            break
        small = dataclasses.replace(params, branch_length=max(params.branch_length * extent / crown_size,
                                                              params.min_length),
                                    max_restarts=min(params.max_restarts, 3),
                                    min_new_branches=min(params.min_new_branches, 5), max_branches=room)
        p, q, _, _, _ = _grow_from(sub, small, crown_size, start, cell, None, seed + 1000 * (round_ + 1) + k,
                                   report, low_ok=False)
        stunted = np.zeros(len(positions), bool)  # nodes this pocket's crown died at the start from
        for _retry in range(POCKET_RETRIES):
            if node < 0:
                break
            if len(p) - 1 < min(sub.cell_count / POCKET_CELLS_PER_NODE, POCKET_STUNTED):
                # its crown died at its start (its limb ran into a thin corner of the pocket, a
                # parasol's rim): the pocket grows from another node
                stunted[node] = True
            else:
                pressed = _pressed_limb(volume, pieces_pos, pieces_par, node, p, q, count)
                if pressed < 0:
                    break
                # its wood would thicken a limb into a neighbouring limb: the pocket grows from a node
                # elsewhere, off that limb
                blocked |= _below(parents, pressed)
            node, start, cell = _pocket_limb(volume, params, positions, parents, sample, first, False,
                                             ~(blocked | stunted))
            if cell is None:
                break
            p, q, _, _, _ = _grow_from(sub, small, crown_size, start, cell, None,
                                       seed + 1000 * (round_ + 1) + k, report, low_ok=False)
        else:  # the last try: kept unless it presses a limb into another (a stunted crown may stay)
            if node >= 0 and _pressed_limb(volume, pieces_pos, pieces_par, node, p, q, count) >= 0:
                cell = None
        if cell is None:
            continue
        if node < 0:  # a new trunk node: numbered below, -1 - j until then
            node = -1 - len(joins)
            joins.append(float(start[2]))
        pieces_pos.append(p[1:])
        pieces_par.append(np.where(q[1:] == 0, node, q[1:] - 1 + count).astype(np.int32))
        count += len(p) - 1
    if len(pieces_pos) == 1:
        return positions, parents, False
    positions, parents = np.vstack(pieces_pos), np.concatenate(pieces_par)
    return (*_insert_trunk_nodes(positions, parents, joins), True)


def _pocket_limb(volume, params, positions, parents, sample, first, from_trunk=True, allowed=None):
    """(node, limb start, pocket cell) of a pocket's limb, node -1 for a new node on the trunk
    (root 0 -> crown start 1, straight up), cell None when nothing reaches the pocket; only from the
    ``allowed`` nodes when given."""
    if (allowed is None and from_trunk and parents[1] == 0 and params.lateral_angle > 0.0
            and np.allclose(positions[0, :2], positions[1, :2])):
        # beside the trunk below the crown: rising at the lateral angle from the trunk, as a low limb
        rho = np.hypot(*(sample[:, :2] - positions[0, :2]).T)
        below = sample[:, 2] < positions[1, 2]
        if below.any():
            cell = sample[below][np.argmin(rho[below])]
            z = cell[2] - np.min(rho[below]) / math.tan(params.lateral_angle)
            start = np.array([positions[0, 0], positions[0, 1], z])
            if positions[0, 2] + 0.25 * first < z < positions[1, 2] and _enters_and_stays(volume, start, cell):
                return -1, start, cell
    allowed = (np.ones(len(positions), bool) if allowed is None else allowed) & \
        (_inside(volume, positions) if not from_trunk else True)
    allowed[_trunk_fork(positions)] = False  # (the fork keeps its limbs: no whorl of five or six)
    # (later rounds: from inside the crown, not sideways off the trunk below it)
    tried = 0
    for count in POCKET_PAIRS:  # (the nearest first; a pocket behind a bend only farther nodes reach)
        for node, cell in _best_pairs(positions, sample, allowed, count)[tried:]:
            if _enters_and_stays(volume, positions[node], sample[cell]):
                return int(node), positions[node], sample[cell]
        tried = count
    return 0, None, None


def _trunk_fork(positions) -> int:
    """The trunk's fork: its highest node straight over the root (the trunk climbs, and pocket limbs
    join it, at the root's x and y exactly; every limb leaves the fork at an angle). Each pocket
    round added a limb there: the teapot's four-limb fork became a whorl of five or six."""
    on_trunk = np.flatnonzero((positions[:, 0] == positions[0, 0]) & (positions[:, 1] == positions[0, 1]))
    return int(on_trunk[np.argmax(positions[on_trunk, 2])])


def _inside(volume, points):
    """True for the points inside the crown (numpy: VoxelGrid.contains' kernel is not compiled on the
    fractal's first tree)."""
    cell = np.floor((points - volume.origin) / volume.voxel_size).astype(np.int64)
    ok = np.all((cell >= 0) & (cell < volume.shape), axis=1)
    inside = np.zeros(len(points), bool)
    inside[ok] = volume.occupancy[tuple(cell[ok].T)]
    return inside


def _best_pairs(positions, sample, allowed, count, chunk=8192):
    """The ``count`` (node, cell) pairs of the lowest _pocket_reach_score, best first, over the
    ``allowed`` nodes: a few thousand nodes at a time, keeping each chunk's best (all at once, 200,000
    branches x 128 cells took 15 s and 1 GB)."""
    nodes, cells, scores = [], [], []
    for a in range(0, len(positions), chunk):
        score = _pocket_reach_score(positions[a:a + chunk], sample)
        score[~allowed[a:a + chunk]] = np.inf
        flat = score.ravel()
        best = np.argpartition(flat, count - 1)[:count] if flat.size > count else np.arange(flat.size)
        best = best[np.isfinite(flat[best])]
        nodes.append(a + best // len(sample))
        cells.append(best % len(sample))
        scores.append(flat[best])
    nodes, cells, scores = np.concatenate(nodes), np.concatenate(cells), np.concatenate(scores)
    order = np.argsort(scores, kind="stable")[:count]
    return list(zip(nodes[order].tolist(), cells[order].tolist()))


def _pocket_reach_score(positions, sample):
    """How far every node is from every sampled pocket cell, a limb that would grow down into the
    pocket counted as the distance plus three times the drop (limbs rise): the order of the squared
    distance x (1 + 3 x the drop's share)^2 it was, worked out with a matrix product (a tenth of the
    time and memory at 8600 nodes x 128 cells)."""
    d2 = (positions ** 2).sum(1)[:, None] + (sample ** 2).sum(1)[None, :] - 2.0 * (positions @ sample.T)
    drop = np.maximum(positions[:, 2:3] - sample[None, :, 2], 0.0)
    return np.sqrt(np.maximum(d2, 0.0)) + 3.0 * drop


def _insert_trunk_nodes(positions, parents, joins):
    """The tree with a trunk node at each height of ``joins`` (nodes -1 - j in ``parents``) between
    the root 0 and the crown's start 1, numbered 1..m from the ground up, the rest after them."""
    if not joins:
        return positions, parents
    m = len(joins)
    rank = np.argsort(np.argsort(joins))  # join j -> its place up the trunk
    trunk = np.repeat(positions[:1], m, axis=0)
    trunk[rank, 2] = joins
    shifted = np.where(parents >= 1, parents + m, np.where(parents <= -1, 1 + rank[np.maximum(-1 - parents, 0)],
                                                           parents))
    shifted[0] = -1
    shifted[1] = m  # the crown's start now stands on the top new node
    new_parents = np.concatenate([[-1], np.arange(0, m), shifted[1:]]).astype(np.int32)
    return np.vstack([positions[:1], trunk, positions[1:]]), new_parents


def _pressed_limb(volume, pieces_pos, pieces_par, node, p, q, count):
    """The node ending a thick segment on the way from ``node`` down to the root that the pocket crown
    (p, q; its root at ``node``) would thicken into another thick limb, or -1. The pocket's tips
    thicken every segment below it (da Vinci): two limbs that ran side by side from a fork, thin,
    would cross each other's bark. The radii are estimated as the pipeline's automatic ones (the
    tree so far, earlier pockets' trunk nodes standing at the root)."""
    from ..pipeline import auto_tip_radius  # (the pipeline imports the generators)
    from ..radii import tapered_radii
    positions = np.vstack(pieces_pos + [p[1:]])
    parents = np.concatenate(pieces_par + [np.where(q[1:] == 0, node, q[1:] - 1 + count)]).astype(np.int32)
    parents = np.where(parents < -1, 0, parents)
    parents[1:] = np.maximum(parents[1:], 0)
    tree = Skeleton(positions, parents, validate=False)
    radii = tapered_radii(tree, auto_tip_radius(volume, len(tree.tips())), 2.0, 1.0)
    return _pressed_on_path(positions, parents, radii, node)


def _from_root(positions, parents):
    """Length along the tree from the root to every node (numpy: pointer doubling, log(depth) passes)."""
    length = np.zeros(len(parents))
    length[1:] = np.linalg.norm(positions[1:] - positions[parents[1:]], axis=1)
    up = parents.astype(np.int64).copy()
    while (up >= 0).any():
        has = up >= 0
        length[has] += length[up[has]]
        up[has] = up[up[has]]
    return length


def _pressed_on_path(positions, parents, radii, node):
    """The deepest thick segment (its end node) on the way from ``node`` to the root whose tube runs
    into another thick segment's away from their fork (limb_through_limb's test, on the path's
    segments only), or -1."""
    thick = np.flatnonzero(radii >= PRESS_THICK * radii[0])
    thick = thick[thick > 0]
    path = [node]
    while parents[path[-1]] > 0:
        path.append(int(parents[path[-1]]))
    path = np.array(path)
    path = path[radii[path] >= PRESS_THICK * radii[0]]
    if len(path) == 0 or len(thick) < 2:
        return -1
    on_path = np.zeros(len(parents), bool)
    on_path[path] = True
    on_path[0] = True
    meet = thick.copy()  # where each thick segment's way to the root joins the path
    while not on_path[meet].all():
        off = ~on_path[meet]
        meet[off] = parents[meet[off]]
    fr = _from_root(positions, parents)
    others = thick[~np.isin(thick, path)]
    meet = meet[~np.isin(thick, path)]
    if len(others) == 0:
        return -1
    pb, b = parents[others], others
    lb = np.maximum(fr[b] - fr[pb], 1e-12)
    for a in path:  # from the pocket down: the deepest pressed segment first
        pa = parents[a]
        s = np.array([0.25, 0.5, 0.75])
        pts = positions[pa] + s[:, None] * (positions[a] - positions[pa])  # (3, 3)
        arc = fr[pa] + s * (fr[a] - fr[pa])
        reach = radii[a] + radii[b]  # (m,)
        # along the tree from the sample to a point of b at arc length x: x + arc - 2 min(arc, fr[meet])
        c = arc[:, None] - 2.0 * np.minimum(arc[:, None], fr[meet][None, :])
        t0 = np.clip((PRESS_FORK * reach[None, :] - c - fr[pb][None, :]) / lb[None, :], 0.0, 1.0)
        u = positions[b] - positions[pb]
        w = pts[:, None, :] - positions[pb][None, :, :]
        t = np.clip((w * u[None]).sum(-1) / np.maximum((u * u).sum(-1), 1e-300)[None, :], t0, 1.0)
        far = t0 < 1.0
        gap = np.linalg.norm(w - t[..., None] * u[None], axis=-1)
        if (far & (gap < PRESS_OVERLAP * reach[None, :])).any():
            return int(a)
    return -1


def _below(parents, node):
    """True for ``node`` and every node above it (its sub-tree)."""
    up = np.arange(len(parents))
    below = up == node
    while True:
        up = np.where(up > 0, parents[np.maximum(up, 0)], -1)
        more = (up == node) & ~below
        if not (up >= 0).any():
            break
        below |= more
    return below


#: a thick limb (limb_swing's: radius at least UNHOOK_THICK of the trunk's, followed up its leading child)
#: whose heading, seen from above, turns by more than UNHOOK_TURN is cut where its turn passes UNHOOK_CUT,
#: and the rest hung on a nearby node of another limb that heads its way
UNHOOK_THICK, UNHOOK_TURN, UNHOOK_CUT = 0.2, math.radians(120.0), math.radians(90.0)
UNHOOK_LEAD = 0.6  # a child leads its limb on with this share of its parent's wood (r^2)
UNHOOK_ROUNDS = 8
UNHOOK_NEAR = 24  # the nearest this many nodes are looked at to hang the rest on
#: ... and a move may add at most this share of the tree's length to what coils back (a rest hung on a
#: limb that heads elsewhere can point back against its new limb's line)
UNHOOK_COIL = 0.002
UNHOOK_TRIES = 6  # ... and the rest is hung on the nearest of them that fit, one after another, at most this many


def _tree_radii(volume, positions, parents):
    """The pipeline's automatic radii, estimated (as _pressed_limb)."""
    from ..pipeline import auto_tip_radius  # (the pipeline imports the generators)
    from ..radii import tapered_radii
    tree = Skeleton(positions, parents, validate=False)
    return tapered_radii(tree, auto_tip_radius(volume, len(tree.tips())), 2.0, 1.0)


def _through(volume, positions, parents) -> float:
    """structure.limb_through_limb of the tree with the estimated radii (a move must not press a limb into
    another: the pocket's path check alone let the gallery bunny's s1 tree get 0.019)."""
    from ..structure import limb_through_limb
    tree = Skeleton(positions, parents, validate=False)
    tree.radii = _tree_radii(volume, positions, parents)
    return limb_through_limb(tree)


def _lead_children(parents, radii):
    """Every node's thickest child (-1 at a tip) and the wood (sum of r^2) of its children."""
    m = len(parents)
    wood = np.zeros(m)
    np.add.at(wood, parents[1:], radii[1:] ** 2)
    order = np.lexsort((radii[1:], parents[1:])) + 1  # by parent, thickest last
    lead = np.full(m, -1, np.int64)
    lead[parents[order]] = order  # (the last write per parent wins: its thickest child)
    return lead, wood


def _hook_cut(positions, parents, radii, head, lead, wood, thick):
    """The node on the limb from ``head`` where its heading, seen from above, has turned by more than
    UNHOOK_CUT since the limb's start (-1 if it never does): that node and all above it are to hang elsewhere."""
    at = int(head)
    lo = hi = None
    base = positions[parents[at]] if at > 0 else positions[at]
    while True:
        way = positions[at] - base
        flat = math.hypot(way[0], way[1])
        if flat > 0.0 and abs(way[2]) <= LEVEL_RISE * flat:
            angle = math.atan2(way[1], way[0])
            if lo is None:
                lo = hi = last = angle
            else:
                angle = last + (angle - last + math.pi) % (2.0 * math.pi) - math.pi
                lo, hi, last = min(lo, angle), max(hi, angle), angle
                if hi - lo > UNHOOK_CUT:
                    return at
        nxt = lead[at]
        if nxt < 0 or radii[nxt] < thick or radii[nxt] ** 2 < UNHOOK_LEAD * wood[at]:
            return -1
        base = positions[at]
        at = int(nxt)


def _hang_on(volume, positions, parents, cut):
    """Nodes off the subtree at ``cut`` to hang it on, nearest first: among the nearest UNHOOK_NEAR, those
    whose segment to ``cut`` stays inside the crown and whose own heading, seen from above, that segment and
    the cut limb's way on do not turn back from (at most UNHOOK_TRIES)."""
    moving = _below(parents, cut)
    d = np.linalg.norm(positions - positions[cut], axis=1)
    d[moving] = np.inf
    d[0] = np.inf
    on = positions[cut] - positions[parents[cut]]
    found = []
    for m in np.argsort(d)[:UNHOOK_NEAR]:
        if not np.isfinite(d[m]) or m == parents[cut]:
            continue
        came = _level_heading(positions[m] - positions[parents[m]]) if m > 0 else None
        goes = _level_heading(positions[cut] - positions[m])
        then = _level_heading(on)
        if came is not None and goes is not None and float(came @ goes) < 0.0:
            continue
        if goes is not None and then is not None and float(goes @ then) < 0.0:
            continue
        if _enters_and_stays(volume, positions[m], positions[cut]):
            found.append(int(m))
            if len(found) == UNHOOK_TRIES:
                break
    return found


def _unhook_limbs(volume, positions, parents):
    """The tree with its hooked thick limbs cut and their rest hung on a nearby limb heading that way
    (the nodes stay where they are, so the crown stays as filled; only joints move): a limb that swings
    round, seen from above, by more than UNHOOK_TURN (a pocket's crown carrying a limb on round a ring) reads
    as a hook. A move is kept only when the tree's largest swing drops, its stem keeps its nodes, the new
    path to the root presses into no other thick limb and no more than UNHOOK_COIL of the tree coils back."""
    from ..structure import _limb_swings, coil_fraction, stem
    parents = parents.astype(np.int64).copy()
    # (measured on every tree, hooked or not: the warm-up's tiny tree then compiles their kernels too)
    coiled = coil_fraction(Skeleton(positions, parents, validate=False))
    through = _through(volume, positions, parents)
    for _ in range(UNHOOK_ROUNDS):
        radii = _tree_radii(volume, positions, parents)
        thick = UNHOOK_THICK * radii[0]
        heads, turns = _limb_swings(positions, parents, radii, thick, UNHOOK_LEAD, 3.0, LEVEL_RISE)
        if len(turns) == 0 or turns.max() <= UNHOOK_TURN:
            break
        lead, wood = _lead_children(parents, radii)
        moved = False
        for j in np.argsort(-turns):
            if turns[j] <= UNHOOK_TURN:
                break
            cut = _hook_cut(positions, parents, radii, heads[j], lead, wood, thick)
            if cut <= 0:
                continue
            for m in _hang_on(volume, positions, parents, cut):
                moved_pos, trial = _rehang(positions, parents, cut, m)
                r2 = _tree_radii(volume, moved_pos, trial)
                _, t2 = _limb_swings(moved_pos, trial, r2, UNHOOK_THICK * r2[0], UNHOOK_LEAD, 3.0, LEVEL_RISE)
                if len(t2) and t2.max() < turns.max() and np.array_equal(
                        moved_pos[stem(Skeleton(moved_pos, trial, r2, validate=False))],
                        positions[stem(Skeleton(positions, parents, radii, validate=False))]) and \
                        _pressed_on_path(moved_pos, trial, r2, len(trial) - int(_below(parents, cut).sum())) < 0 and \
                        coil_fraction(Skeleton(moved_pos, trial, validate=False)) <= coiled + UNHOOK_COIL and \
                        _through(volume, moved_pos, trial) <= through:
                    positions, parents = moved_pos, trial
                    moved = True
                    break
            if moved:
                break
        if not moved:
            break
    return positions, parents.astype(np.int32)


def _rehang(positions, parents, cut, new_parent):
    """(positions, parents) with the subtree at ``cut`` hung on ``new_parent``, its nodes moved to the end
    (in their order) so that every parent is still stored before its child."""
    moving = _below(parents, cut)
    order = np.concatenate([np.flatnonzero(~moving), np.flatnonzero(moving)])
    new_index = np.empty(len(order), np.int64)
    new_index[order] = np.arange(len(order))
    trial = parents.copy()
    trial[cut] = new_parent
    moved = np.where(trial[order] >= 0, new_index[np.maximum(trial[order], 0)], -1)
    return positions[order], moved


#: a segment rising more than this x its length seen from above has no heading seen from above that
#: shows (limb_swing's ``steep``)
LEVEL_RISE = 2.0


def _level_heading(way):
    """The unit heading seen from above of the vector ``way``, or None when it rises too steeply for
    its heading to show."""
    flat = math.hypot(way[0], way[1])
    if flat == 0.0 or abs(way[2]) > LEVEL_RISE * flat:
        return None
    return np.array([way[0] / flat, way[1] / flat])
