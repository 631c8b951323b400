"""Particle flow (thesis section 5.3, after Neubert et al. 2007): the tree grows backwards.

Particles fill the crown, attract each other (formula 4) and fall under gravity
(formulas 5); particles that come within the combine distance merge into one
(formulas 6 and 7). Every particle leaves a trail of nodes, one each time it has moved
the minimum branch length, so the trails run from the leaves down to the trunk; where
particles merge, their trails become children of the merged particle's new node. The
trail graph is built tip -> trunk and then reordered root-first into a Skeleton.

Beyond the thesis (each can be switched back to its behaviour, see ``THESIS``):
velocity damping turns the ballistic fall into a flow, a pull toward the trunk axis and a
floor at the trunk's top gather the branches into one trunk instead of collapsing them
into the crown's centre of mass, upward motion is clamped so no branch droops from the
trunk side, and lengths and forces are read relative to a 3 m crown of 500 particles so
one set of defaults works for a 2 m bush and a 20 m tree.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba
import numpy as np

from .. import structure
from ..errors import TreeGrowthError
from ..reach import narrow_parts_param
from ..skeleton import Skeleton, _children_csr
from ..volume import cube_offsets
from . import common
from .common import ChunkTimer, Progress
from .params import make, param

DENSITIES = ("uniform", "surface", "top", "bottom")

#: the crown size and particle count the physical constants refer to when scaling
REFERENCE_CROWN = 3.0
REFERENCE_PARTICLES = 500
#: total particle mass when scaling, whatever the particle count
REFERENCE_MASS = 500.0


@dataclass(frozen=True)
class Params:
    particle_count: int = param(
        500, 1, 200_000, "Particles that fill the crown at the start; each becomes a branch tip",
        soft=(50, 20_000))
    max_iterations: int = param(
        500, 1, 100_000, "Simulation steps at most; the flow stops earlier once one particle is left (a "
        "few particles still caught inside the crown then walk out to its exits and flow as many steps again)",
        soft=(10, 2000))
    combine_distance: float = param(
        0.1, 1e-4, 100.0, "Particles closer than this merge into one heavier particle",
        unit="LENGTH", soft=(0.01, 1.0))
    attraction: float = param(
        0.25, 0.0, 1000.0, "Coefficient k of the mutual attraction k*m_i*m_j/distance between particles",
        soft=(0.0, 2.0))
    attraction_range: float = param(
        0.4, 0.0, 1000.0, "Only particles closer than this attract each other, so twigs gather locally "
        "before the trunk pull joins them; 0 lets every particle pull every other, as in the thesis",
        unit="LENGTH", soft=(0.0, 2.0))
    time_step: float = param(
        0.01, 1e-5, 1.0, "Simulated time between two steps (seconds)", unit="TIME_ABSOLUTE",
        soft=(0.001, 0.05))
    gravity: float = param(
        10.0, 0.0, 1000.0, "Downward acceleration on every particle (m/s^2); pulls the trunk to the ground",
        unit="ACCELERATION", soft=(0.0, 30.0))
    min_branch_length: float = param(
        0.1, 1e-4, 100.0, "A particle lays a new node once it has moved this far from its last one",
        unit="LENGTH", soft=(0.01, 1.0))
    density: str = param(
        "uniform", doc="Where the particles start: evenly, near the crown's surface, high or low in it",
        choices=DENSITIES)
    even_start: bool = param(
        True, doc="With uniform density: the particles start spread out evenly, each as far from the others "
        "as the crown allows, so no part of its skin is left without a tip (fuller crowns); off scatters them "
        "at random as in the thesis, leaving clumps and gaps")
    branch_attraction: float = param(
        0.0, 0.0, 10.0, "Mass of the nodes laid so far, relative to their particle's; they attract the "
        "particles too (the thesis' variant), so the flow spreads instead of collapsing; 0 is off",
        soft=(0.0, 1.0))
    damping: float = param(
        7.0, 0.0, 100.0, "Velocity damping (1/s): particles flow instead of overshooting and looping; "
        "0 as in the thesis", soft=(0.0, 20.0))
    trunk_pull: float = param(
        10.0, 0.0, 1000.0, "Horizontal pull toward the trunk's axis (1/s^2), gathers the branches into "
        "one trunk; 0 as in the thesis", soft=(0.0, 40.0))
    trunk_top: float = param(
        0.8, 0.0, 1.0, "Height where particles stop falling, from the ground (0, as in the thesis) to "
        "the crown's bottom (1); the trunk rises to there", soft=(0.0, 1.0))
    tidy_joints: bool = param(
        True, doc="Merge the chains of tiny joints that merging particles leave into one fork, so limbs "
        "fork cleanly instead of jogging every few centimetres; off keeps every merge (the thesis)")
    rising: bool = param(
        False, doc="Let particles move upwards (the thesis); off, no branch turns down on its way "
        "from the trunk to a tip")
    scale_to_crown: bool = param(
        True, doc="Read lengths and forces relative to a 3 m crown of 500 particles, so the same "
        "settings give the same shape at any crown size and particle count; off as in the thesis")
    trunk_length: float = param(
        0.0, 0.0, 1000.0, "Trunk below the crown when the crown reaches below z = 0 (the ground is "
        "then this far under the crown; 0: automatic, a third of the crown's largest side: 1 m on a 3 m crown)", unit="LENGTH",
        soft=(0.0, 10.0))
    stay_inside: bool = param(
        True, doc="A particle whose step would leave the crown above its bottom moves sideways instead, "
        "so limbs run inside the crown; off lets them fall through its sides as in the thesis")
    thick_merge: bool = param(
        True, doc="Heavy particles merge once their branches would touch (the pipe model's radii), so "
        "thick limbs join instead of running side by side through each other; off merges at the "
        "combine distance alone (the thesis)")
    exit_radius: float = param(
        0.08, 0.0, 1.0, "With 'stay inside': particles leave the crown only this close to the trunk's "
        "axis (a share of the crown's size) or through its lowest layer, so limbs gather inside the "
        "crown and the trunk rises into it; 0 lets them leave anywhere below", soft=(0.0, 0.3))
    join_trails: bool = param(
        True, doc="A particle that meets another one's trail joins it there, so two branches never run "
        "along one line (particles lined up over the trunk would otherwise lay one trail each); off as in "
        "the thesis")
    clean_fork: bool = param(
        True, doc="The particles left at the end join pairwise, the closest two first, so the trunk "
        "splits in one clean fork; off joins them all in one point (the thesis)")
    limb_angle: float = param(
        50.0, 5.0, 90.0, "Degrees from the vertical at which the limbs rise from the trunk's top: particles "
        "fall no lower than a funnel of this slope over the trunk's top, so they gather into it along rising "
        "limbs instead of sliding in level; 90 is a flat floor (the thesis)", soft=(20.0, 90.0))
    joint_angle: float = param(
        45.0, 5.0, 90.0, "Degrees at most between a merging branch and the branch it joins: the joint "
        "moves ahead along the merged particle's path until every arm meets it at most this far off it, "
        "so forks open like a Y instead of a T across the flow; 90 joins at the group's centre (the thesis)",
        soft=(20.0, 90.0))
    relax_limbs: bool = param(
        True, doc="After the flow, relax the thick limbs like wood under tension: S-bends and lumps of short "
        "joints straighten, thick limbs that run through each other move apart (the thinner further), a "
        "knee in the stem above the trunk's top straightens, more than three limbs leaving the trunk's top "
        "split in two steps, a trunk forking far under the crown rises on to meet it, trails falling side by side "
        "through the air from an underside gather into one limb, and wood grazing just outside the crown moves "
        "in, all inside the crown; off keeps the particles' trails as they are (the thesis)")
    reach_narrow_parts: bool = narrow_parts_param()


#: the thesis' algorithm as it describes it (table 2 values, none of the improvements)
THESIS = dict(attraction_range=0.0, damping=0.0, trunk_pull=0.0, trunk_top=0.0, rising=True, scale_to_crown=False,
              stay_inside=False, exit_radius=0.0, tidy_joints=False,
              clean_fork=False, thick_merge=False, join_trails=False, limb_angle=90.0, joint_angle=90.0,
              relax_limbs=False, reach_narrow_parts=False, even_start=False)
#: a one-particle branch's radius as a share of the crown's size, for ``thick_merge`` (the automatic
#: tip radius with the growth-age taper)
_TUBE = 0.004
#: a tidied joint forks into at most this many limbs
_MOST_FORK_CHILDREN = 3
#: a whorl at the trunk's top (``split_trunk_whorl``) splits at this share of its closer limb's first segment
_WHORL_SPLIT = 0.5
#: raising the trunk's fork (``raise_trunk_fork``): the limbs it moves (from this share of the thickest's
#: radius), the least rise worth it (branch lengths), the most nodes a limb may run before it enters the crown
_RAISE_THICK, _RAISE_LEAST, _RAISE_MOST_NODES = 0.5, 2.0, 24
#: nodes out of the crown by at most this many voxels move into it (``nudge_inside``)
_NUDGE_REACH = 3
#: gathering the wires that fall from an underside (``gather_drops``): the least saving of length out of the
#: crown worth it (branch lengths), the most tries
_DROP_LEAST, _DROP_TRIES = 2.0, 8
#: ... and the most degrees a thick limb may swing round seen from above (``structure.limb_swing``) after it
_DROP_SWING = 60.0
#: random points drawn per particle, of which the most spread out are kept (``start_points``) ...
_START_CANDIDATES = 8
#: ... for up to this many particles (one pass over all candidates per particle: 0.01 s at 500, 0.09 s at 2000)
_SPREAD_MOST = 2000
#: particles may leave the crown anywhere within this share of its size above its bottom
_EXIT_BAND = 0.02
YMOST = 1.0
#: ... and no higher than this share of its height above its bottom: from an underside high up (the
#: arch's top, a mushroom's cap, the gallows' beam, the upper lobe of a dumbbell) a particle fell straight
#: through empty space to the trunk top, in a wire or a second stalk; so it flows on inside, down the
#: legs, stalk or post. (The lowest undersides that must stay exits: Suzanne's chin at 0.27-0.32, the
#: cow's belly at 0.14-0.17, the star's 0.18-0.23.)
_LOW_EXITS = 0.35
#: ... or up to this share when the crown under the underside stands on legs: their cross-section just under
#: it (the upper half of the gap down to the crown's bottom) is at most the second share of the body's just
#: above it, and not nil (the novel dog's belly and the chair's seat at 0.40-0.41 over legs of 0.14 / 0.07
#: of the body's section: their particles flowed down the legs and the two thickest limbs climbed two legs
#: in a U; the dumbbell, the disc, the twins and the letter S, 0.56-0.87, keep theirs closed)
_LEG_EXITS, _LEGS_SECTION = 0.45, 0.3
#: the funnel's top lies at least this share of the way from the ground to the crown's bottom
_LOWEST_TOP = 0.4
#: voxels across the coarse crown the funnel's top is read from
_FUNNEL_RESOLUTION = 48
#: the most segments the trunk below the flow is cut into, whatever the crown's size
MAX_TRUNK_SEGMENTS = 48
#: relaxing the thick wood (``relax_limbs``): segments from this share of the trunk's base radius up are
#: relaxed, fully from the second share up
_THIN_WOOD, _THICK_WOOD = 0.1, 0.2
#: rounds, the share of the way to its neighbours' mean a thick node moves each round, the clearance and
#: fork margin (x the two radii) two thick segments keep, the share of its parent's move a thin node follows
RELAX_ROUNDS = 50
#: then rounds that only part thick limbs, so no smoothing pulls them back together
_PART_ROUNDS = 0
_SMOOTH, _CLEARANCE, _FORK_MARGIN, _FOLLOW = 0.3, 1.0, 2.5, 0.7
#: how strongly a thick leader keeps to its parent's line, against the smoothing's pull
_STIFF = 0.5
#: degrees between a thick lateral's first segment and its parent's, narrowest and widest
_BRANCH_ANGLES = (40.0, 58.0)
#: after relaxing, joints closer than this share of the branch length to the joint below are merged
_RETIDY = 0.15
#: a thick segment turning back by more than this many degrees on the one it continues is a hairpin
_HAIRPIN = 90.0
#: two thick limbs (from this share of the trunk's base radius) whose tubes still run into each other
#: after relaxing (closer than the first share of their radii, further than the second apart along the
#: tree: ``structure.limb_through_limb``'s test) are joined where they meet, at most this many times
_CROSS_THICK, _CROSS_OVERLAP, _CROSS_MARGIN, _CROSS_JOINS = 0.2, 0.8, 3.0, 24
#: the stem turning by more than this many degrees above the trunk's first fork is a knee
#: (``straighten_stem``), which a straight line of the stem replaces, turning at most the second at its
#: ends, no longer than the third share of the crown's size
_KNEE, _KNEE_GOAL, _KNEE_REACH = 45.0, 30.0, 0.35
#: lines tried per knee, best first, until one leaves no more of the tree out of the crown
_KNEE_TRIES = 12
#: the share of the generator's progress the flow reports; the relaxing and the joins after it the rest
_FLOW_SHARE = 0.9
#: when the flow's time runs out with at most this many particles (or this share of them) still inside the
#: crown, they are caught there (``_walk_out_caught``) and walk down the guide to an exit
_CAUGHT_MOST, _CAUGHT_SHARE = 16, 0.05


def thesis_params(**values) -> Params:
    """Params that reproduce the thesis' particle flow (plus any overrides)."""
    return make(Params, **{**THESIS, "trunk_length": 1.0, **values})  # (its fixed 1 m trunk under a sunken crown)


# -- forces --------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _cell_grid(points, count, lo, cell, dims):
    """Counting sort of points into a uniform grid: (cell id of each, start CSR, order)."""
    ncell = dims[0] * dims[1] * dims[2]
    ids = np.empty(count, np.int64)
    start = np.empty(ncell + 1, np.int64)
    for c in range(ncell + 1):  # (loops, not np.zeros / np.full: each of those compiles per process)
        start[c] = 0
    for i in range(count):
        c = 0
        for a in range(2, -1, -1):
            k = int((points[i, a] - lo[a]) / cell)
            k = min(max(k, 0), dims[a] - 1)
            c = c * dims[a] + k
        ids[i] = c
        start[c + 1] += 1
    fill = np.empty(ncell, np.int64)  # (not start[:-1].copy(): a slice copy compiles in seconds)
    for c in range(ncell):
        start[c + 1] += start[c]
        fill[c] = start[c]
    order = np.empty(count, np.int64)
    for i in range(count):
        order[fill[ids[i]]] = i
        fill[ids[i]] += 1
    return ids, start, order


@numba.njit(cache=True, nogil=True)
def _bounds(sources, ns, targets, n, lo, hi):
    """lo, hi = the corners of the box around sources[:ns] and targets[:n] (both not empty):
    loops, as slice reductions (``a[:n, 0].min()``) cost seconds of compile."""
    for a in range(3):
        lo[a] = hi[a] = sources[0, a]
    for i in range(ns):
        for a in range(3):
            lo[a] = min(lo[a], sources[i, a])
            hi[a] = max(hi[a], sources[i, a])
    for i in range(n):
        for a in range(3):
            lo[a] = min(lo[a], targets[i, a])
            hi[a] = max(hi[a], targets[i, a])


def _attraction(targets, n, sources, src_mass, ns, exclude_a, exclude_b, soft2, resolution, out):
    """out[i] = sum_j m_j (x_j - x_i) / (|x_j - x_i|^2 + soft2) over sources j.

    Sources in the 27 grid cells around a target are summed exactly, farther cells as
    one mass at their centre of mass; with resolution <= 3 everything is exact. Source
    ``exclude_a[i]`` and ``exclude_b[i]`` (the target itself, its own last node) are skipped.
    """
    lo = np.empty(3)
    hi = np.empty(3)
    _bounds(sources, ns, targets, n, lo, hi)
    extent = max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-12)
    cell = extent / resolution * (1.0 + 1e-9)
    dims = np.empty(3, np.int64)
    for a in range(3):
        dims[a] = min(max(int((hi[a] - lo[a]) / cell) + 1, 1), resolution)
    ids, start, order = _cell_grid(sources, ns, lo, cell, dims)
    ncell = dims[0] * dims[1] * dims[2]
    # monopole of every occupied cell
    occupied = np.empty(ncell, np.int64)
    nocc = 0
    cmass = np.empty(ncell)
    ccom = np.empty((ncell, 3))
    for c in range(ncell):
        cmass[c] = 0.0
        for a in range(3):
            ccom[c, a] = 0.0
    cijk = np.empty((ncell, 3), np.int64)
    for c in range(ncell):
        if start[c + 1] > start[c]:
            m = 0.0
            for s in range(start[c], start[c + 1]):
                j = order[s]
                m += src_mass[j]
                for a in range(3):
                    ccom[nocc, a] += src_mass[j] * sources[j, a]
            occupied[nocc] = c
            cmass[nocc] = m
            for a in range(3):
                ccom[nocc, a] = ccom[nocc, a] / m if m > 0.0 else sources[order[start[c]], a]
            cijk[nocc, 0] = c % dims[0]
            cijk[nocc, 1] = (c // dims[0]) % dims[1]
            cijk[nocc, 2] = c // (dims[0] * dims[1])
            nocc += 1
    for i in range(n):
        x, y, z = targets[i, 0], targets[i, 1], targets[i, 2]
        tx = min(max(int((x - lo[0]) / cell), 0), dims[0] - 1)
        ty = min(max(int((y - lo[1]) / cell), 0), dims[1] - 1)
        tz = min(max(int((z - lo[2]) / cell), 0), dims[2] - 1)
        ax = 0.0
        ay = 0.0
        az = 0.0
        for q in range(nocc):
            near = abs(cijk[q, 0] - tx) <= 1 and abs(cijk[q, 1] - ty) <= 1 and abs(cijk[q, 2] - tz) <= 1
            if near:
                c = occupied[q]
                for s in range(start[c], start[c + 1]):
                    j = order[s]
                    if j == exclude_a[i] or j == exclude_b[i]:
                        continue
                    dx = sources[j, 0] - x
                    dy = sources[j, 1] - y
                    dz = sources[j, 2] - z
                    w = src_mass[j] / (dx * dx + dy * dy + dz * dz + soft2)
                    ax += w * dx
                    ay += w * dy
                    az += w * dz
            else:
                dx = ccom[q, 0] - x
                dy = ccom[q, 1] - y
                dz = ccom[q, 2] - z
                w = cmass[q] / (dx * dx + dy * dy + dz * dz + soft2)
                ax += w * dx
                ay += w * dy
                az += w * dz
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az


@numba.njit(cache=True, nogil=True)
def _grid_resolution(source_count):
    """Cells a side for the force grid: about balances exact near sums and far monopoles."""
    return int(min(32.0, 0.5 * source_count ** (1.0 / 3.0) + 1.0))


def _attraction_local(targets, n, sources, src_mass, ns, exclude_a, exclude_b, soft2, reach, out):
    """Like ``_attraction`` but only sources closer than ``reach`` pull, summed exactly over
    the 27 grid cells (of side ``reach``) around each target."""
    lo = np.empty(3)
    top = np.empty(3)
    dims = np.empty(3, np.int64)
    _bounds(sources, ns, targets, n, lo, top)
    extent = 0.0
    for a in range(3):
        extent = max(extent, top[a] - lo[a])
    cell = max(reach, extent / 128.0) * (1.0 + 1e-9)  # at most 128 cells a side
    for a in range(3):
        dims[a] = int((top[a] - lo[a]) / cell) + 1
    ids, start, order = _cell_grid(sources, ns, lo, cell, dims)
    r2 = reach * reach
    for i in range(n):
        x, y, z = targets[i, 0], targets[i, 1], targets[i, 2]
        tx = min(max(int((x - lo[0]) / cell), 0), dims[0] - 1)
        ty = min(max(int((y - lo[1]) / cell), 0), dims[1] - 1)
        tz = min(max(int((z - lo[2]) / cell), 0), dims[2] - 1)
        ax = 0.0
        ay = 0.0
        az = 0.0
        for kz in range(max(tz - 1, 0), min(tz + 2, dims[2])):
            for ky in range(max(ty - 1, 0), min(ty + 2, dims[1])):
                for kx in range(max(tx - 1, 0), min(tx + 2, dims[0])):
                    c = (kz * dims[1] + ky) * dims[0] + kx
                    for s in range(start[c], start[c + 1]):
                        j = order[s]
                        if j == exclude_a[i] or j == exclude_b[i]:
                            continue
                        dx = sources[j, 0] - x
                        dy = sources[j, 1] - y
                        dz = sources[j, 2] - z
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 >= r2:
                            continue
                        w = src_mass[j] / (d2 + soft2)
                        ax += w * dx
                        ay += w * dy
                        az += w * dz
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az


# Serial on purpose: merging shrinks the particle count within a few steps, so each step
# is too small to pay for a threaded launch, and on shared cores the threads' spinning
# made whole runs several times slower (measured: 10,000 particles 1.1 s serial).
_far = numba.njit(cache=True, nogil=True)(_attraction)
_local = numba.njit(cache=True, nogil=True)(_attraction_local)


# -- merging ---------------------------------------------------------------------------------
def merge_groups(pos, n, distance):
    """``merge_groups_thick`` at the combine distance alone (the thesis)."""
    return merge_groups_thick(pos, n, distance, np.ones(n), 1.0, 0.0, False)


def merge_groups_thick(pos, n, distance, mass, unit_mass, tube, pairs):
    """Group leader of every particle: in index order, each particle not yet taken takes
    every later, untaken particle within ``distance`` of it (the thesis' 'first grouping
    that fits', made deterministic). Leaders map to themselves.

    With ``tube`` > 0 two particles also merge once their branches' tubes would touch: the
    distance grows by tube * (sqrt(m_i / unit_mass) + sqrt(m_j / unit_mass)), the pipe
    model's radii, so thick limbs join instead of running side by side through each other.

    With ``pairs`` each leader takes only the nearest of them, so every joint forks in two (a group
    of four merging at once would fork in four from one point).

    The grid the neighbours are found in is built here in numpy (a stable sort of the cell
    ids, as the kernel's merge sort did); only the grouping is a kernel: the whole as one kernel
    cost every first tree 1.3-1.7 CPU s of compile."""
    if n == 0:
        return np.empty(0, np.int64)
    p = pos[:n]
    widest = float(np.sqrt(mass[:n] / unit_mass).max()) if tube > 0.0 else 0.0
    reach_most = distance + 2.0 * tube * widest
    lo, hi = p.min(axis=0), p.max(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):  # (non-finite input: as the kernel did, no warning)
        # cap the grid: far apart particles may share a coarse cell, which is only slower
        dims = np.minimum(((hi - lo) / reach_most).astype(np.int64) + 1, 1024)
        cell = max(reach_most, *((hi - lo) / dims).tolist()) * (1.0 + 1e-9)
        dims = ((hi - lo) / cell).astype(np.int64) + 1
        ijk = np.ascontiguousarray(((p - lo) / cell).astype(np.int64))
    ids = (ijk[:, 2] * dims[1] + ijk[:, 1]) * dims[0] + ijk[:, 0]
    order = np.argsort(ids, kind="stable")
    return _group_leaders(pos, n, distance, mass, unit_mass, tube, pairs, ijk, dims, ids[order], order)


@numba.njit(cache=True, nogil=True)
def _group_leaders(pos, n, distance, mass, unit_mass, tube, pairs, ijk, dims, sorted_ids, order):
    """``merge_groups_thick``'s grouping over its grid: ``ijk`` each particle's cell, ``dims`` the
    grid's, ``sorted_ids``/``order`` the particles by cell id (stable)."""
    leader = np.empty(n, np.int64)
    for i in range(n):
        leader[i] = -1
    d2 = distance * distance
    for i in range(n):
        if leader[i] >= 0:
            continue
        leader[i] = i
        nearest, nearest_d2 = -1, np.inf
        own = tube * math.sqrt(mass[i] / unit_mass) if tube > 0.0 else 0.0
        for oz in range(-1, 2):
            kz = ijk[i, 2] + oz
            if kz < 0 or kz >= dims[2]:
                continue
            for oy in range(-1, 2):
                ky = ijk[i, 1] + oy
                if ky < 0 or ky >= dims[1]:
                    continue
                for ox in range(-1, 2):
                    kx = ijk[i, 0] + ox
                    if kx < 0 or kx >= dims[0]:
                        continue
                    key = (kz * dims[1] + ky) * dims[0] + kx
                    s, above = 0, n  # = np.searchsorted(sorted_ids, key), which compiles in 1 s
                    while s < above:
                        middle = (s + above) >> 1
                        if sorted_ids[middle] < key:
                            s = middle + 1
                        else:
                            above = middle
                    while s < n and sorted_ids[s] == key:
                        j = order[s]
                        s += 1
                        if j <= i or leader[j] >= 0:
                            continue
                        dx = pos[j, 0] - pos[i, 0]
                        dy = pos[j, 1] - pos[i, 1]
                        dz = pos[j, 2] - pos[i, 2]
                        limit = d2
                        if tube > 0.0:
                            limit = (distance + own + tube * math.sqrt(mass[j] / unit_mass)) ** 2
                        if dx * dx + dy * dy + dz * dz < limit:
                            if not pairs:
                                leader[j] = i
                            elif dx * dx + dy * dy + dz * dz < nearest_d2:
                                nearest, nearest_d2 = j, dx * dx + dy * dy + dz * dz
        if nearest >= 0:
            leader[nearest] = i
    return leader


def combine(pos, vel, mass, n, leader):
    """Merge every group into its leader in place (formulas 6 and 7: summed mass,
    mass-weighted position and velocity); returns (new count, slot of each particle).
    (numpy: bincount adds in particle order, as the kernel it replaces did, so the sums are
    the same to the bit; that kernel cost every first tree 0.3 CPU s of compile.)"""
    leader = leader[:n]
    is_leader = leader == np.arange(n)
    slot = (np.cumsum(is_leader) - 1)[leader]
    m = int(np.count_nonzero(is_leader))
    weight = mass[:n]
    new_mass = np.bincount(slot, weights=weight, minlength=m)
    for a in range(3):
        pos[:m, a] = np.bincount(slot, weights=weight * pos[:n, a], minlength=m) / new_mass
        vel[:m, a] = np.bincount(slot, weights=weight * vel[:n, a], minlength=m) / new_mass
    mass[:m] = new_mass
    return m, slot


# -- the simulation ------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _grown(node_pos, toward, node_mass, need):
    cap = node_pos.shape[0]
    if need <= cap:
        return node_pos, toward, node_mass
    cap = max(need, 2 * cap)
    p = np.empty((cap, 3))
    t = np.empty(cap, np.int64)
    w = np.empty(cap)
    for i in range(node_pos.shape[0], cap):
        t[i] = -1
        w[i] = 0.0
    for i in range(node_pos.shape[0]):  # loops, not slice copies: those compile in seconds
        p[i, 0], p[i, 1], p[i, 2] = node_pos[i, 0], node_pos[i, 1], node_pos[i, 2]
        t[i] = toward[i]
        w[i] = node_mass[i]
    return p, t, w


@numba.njit(cache=True, nogil=True)
def _grown_int(a, need, fill):
    if need <= a.shape[0]:
        return a
    b = np.empty(max(need, 2 * a.shape[0]), np.int64)
    for i in range(a.shape[0]):
        b[i] = a[i]
    for i in range(a.shape[0], b.shape[0]):
        b[i] = fill
    return b


_HASH_BITS = 18


@numba.njit(cache=True, nogil=True, inline="always")
def _hash(ix, iy, iz):
    return ((ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)) & ((1 << _HASH_BITS) - 1)


@numba.njit(cache=True, nogil=True)
def _join_trails(pos, vel, mass, last, pid, slot_of_pid, n, node_pos, toward, count, node_pid, node_next,
                 cell_head, indexed, cell, parked_mass, joint_cos, occupancy, origin, inv_voxel, crown_bottom,
                 stay_inside):
    """A particle that comes within ``cell`` of another particle's trail joins it (Neubert et
    al.'s paths merge where they meet): its trail becomes a child of that trail node and its
    mass moves to the trail's particle (or to the parked particle, ``slot_of_pid`` -2 - its index,
    whose trail it is), so two branches never run along one line. With ``joint_cos`` > -1 it joins
    further down the trail where it would meet the trail more than acos(joint_cos) off its line. With
    ``stay_inside`` no joining arm cuts out of the crown above its bottom.
    Returns (particles left, nodes indexed in the hash grid, node_pid, node_next)."""
    node_pid = _grown_int(node_pid, count, -1)
    node_next = _grown_int(node_next, count, -1)
    inv = 1.0 / cell
    for t in range(indexed, count):
        h = _hash(int(math.floor(node_pos[t, 0] * inv)), int(math.floor(node_pos[t, 1] * inv)),
                  int(math.floor(node_pos[t, 2] * inv)))
        node_next[t] = cell_head[h]
        cell_head[h] = t
    c2 = cell * cell
    gone = np.empty(n, np.bool_)
    joined_to = np.empty(n, np.int64)
    took = np.empty(n, np.bool_)  # a particle that took another this step is not taken itself
    for i in range(n):
        gone[i] = False
        joined_to[i] = -1
        took[i] = False
    for i in range(n):
        if took[i]:
            continue
        ix = int(math.floor(pos[i, 0] * inv))
        iy = int(math.floor(pos[i, 1] * inv))
        iz = int(math.floor(pos[i, 2] * inv))
        best, best_d2, owner = -1, c2, -1
        for a in range(-1, 2):
            for b in range(-1, 2):
                for c in range(-1, 2):
                    t = cell_head[_hash(ix + a, iy + b, iz + c)]
                    while t >= 0:
                        o = slot_of_pid[node_pid[t]]
                        # a particle's first node stays its tip: trails join below it (o < -1: parked)
                        if o != i and (o < -1 or (o >= 0 and not gone[o])) and t >= slot_of_pid.shape[0]:
                            d2 = (node_pos[t, 0] - pos[i, 0]) ** 2 + (node_pos[t, 1] - pos[i, 1]) ** 2 \
                                + (node_pos[t, 2] - pos[i, 2]) ** 2
                            if d2 < best_d2 and node_pos[t, 2] <= node_pos[last[i], 2]:
                                best, best_d2, owner = t, d2, o
                        t = node_next[t]
        if best < 0 or (stay_inside and not _arm_ok(
                occupancy, origin, inv_voxel, crown_bottom, node_pos[last[i], 0], node_pos[last[i], 1],
                node_pos[last[i], 2], node_pos[best, 0], node_pos[best, 1], node_pos[best, 2])):
            continue
        # down the trail while the join would meet it wider than the joint angle (a Y, not a T), a few
        # nodes at most: a longer arm would cut across the limbs around it
        for _ in range(2):
            u = toward[best]
            if u < 0 or joint_cos <= -1.0:
                break
            if (node_pos[u, 0] - node_pos[last[i], 0]) ** 2 + (node_pos[u, 1] - node_pos[last[i], 1]) ** 2 \
                    + (node_pos[u, 2] - node_pos[last[i], 2]) ** 2 > 9.0 * c2:
                break
            ux = node_pos[best, 0] - node_pos[u, 0]
            uy = node_pos[best, 1] - node_pos[u, 1]
            uz = node_pos[best, 2] - node_pos[u, 2]
            wx = node_pos[last[i], 0] - node_pos[best, 0]
            wy = node_pos[last[i], 1] - node_pos[best, 1]
            wz = node_pos[last[i], 2] - node_pos[best, 2]
            norm = math.sqrt((ux * ux + uy * uy + uz * uz) * (wx * wx + wy * wy + wz * wz))
            if norm <= 0.0 or ux * wx + uy * wy + uz * wz >= joint_cos * norm:
                break
            if stay_inside and not _arm_ok(occupancy, origin, inv_voxel, crown_bottom, node_pos[last[i], 0],
                                           node_pos[last[i], 1], node_pos[last[i], 2], node_pos[u, 0], node_pos[u, 1],
                                           node_pos[u, 2]):
                break
            best = u
        toward[last[i]] = best
        gone[i] = True
        joined_to[i] = owner
        if owner < -1:
            parked_mass[-2 - owner] += mass[i]
            continue
        m = mass[owner] + mass[i]
        for k in range(3):
            vel[owner, k] = (mass[owner] * vel[owner, k] + mass[i] * vel[i, k]) / m
        mass[owner] = m
        took[owner] = True
    # compact the particles that are left; pids of the gone ones now belong to their owners
    new_slot = np.empty(n, np.int64)
    k = np.int64(0)  # (not the literal 0: that would compile _keep_particle a second time)
    for i in range(n):
        if not gone[i]:
            k = _keep_particle(i, k, pos, vel, mass, last, pid, new_slot)
    if k < n:
        for p in range(slot_of_pid.shape[0]):
            s = slot_of_pid[p]
            if s < 0:
                continue
            if gone[s]:
                s = joined_to[s]  # owners are never gone
            slot_of_pid[p] = new_slot[s] if s >= 0 else s
    return k, count, node_pid, node_next



@numba.njit(cache=True, nogil=True)
def _keep_particle(i, k, pos, vel, mass, last, pid, new_slot):
    """Compact the particle arrays in place: particle i moves down to slot k (k <= i), and
    ``new_slot`` remembers where it went. Returns the next free slot."""
    new_slot[i] = k
    for a in range(3):
        pos[k, a] = pos[i, a]
        vel[k, a] = vel[i, a]
    mass[k] = mass[i]
    last[k] = last[i]
    pid[k] = pid[i]
    return k + 1


@numba.njit(cache=True, nogil=True)
def _add_node(node_pos, toward, node_mass, count, x, weight):
    node_pos, toward, node_mass = _grown(node_pos, toward, node_mass, count + 1)
    for a in range(3):
        node_pos[count, a] = x[a]
    node_mass[count] = weight
    return node_pos, toward, node_mass, count + 1


# flow state: particles, nodes, merges, iterations, nodes hashed, particles parked at the trunk's top
_N, _COUNT, _MERGES, _IT, _INDEXED, _PARKED = range(6)


@numba.njit(cache=True, nogil=True)
def _inside(occupancy, origin, inv_voxel, x, y, z):
    fx = (x - origin[0]) * inv_voxel
    fy = (y - origin[1]) * inv_voxel
    fz = (z - origin[2]) * inv_voxel
    nx, ny, nz = occupancy.shape
    return 0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz and occupancy[int(fx), int(fy), int(fz)]


@numba.njit(cache=True, nogil=True)
def _guide_at(guide, origin, inv_voxel, x, y, z):
    """The guide's value at a point: steps to the nearest exit, -1 outside or unreachable."""
    fx, fy, fz = (x - origin[0]) * inv_voxel, (y - origin[1]) * inv_voxel, (z - origin[2]) * inv_voxel
    nx, ny, nz = guide.shape
    if 0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz:
        return guide[int(fx), int(fy), int(fz)]
    return -1


@numba.njit(cache=True, nogil=True)
def _guided(guide, occupancy, origin, inv_voxel, x, y, z, here):
    """True when a step to (x, y, z) stays inside and does not climb the guide from ``here``."""
    g = _guide_at(guide, origin, inv_voxel, x, y, z)
    return 0 <= g <= here and _inside(occupancy, origin, inv_voxel, x, y, z)


@numba.njit(cache=True, nogil=True)
def _down_the_guide(guide, origin, inv_voxel, px, py, pz, step):
    """One step (at least half a voxel) from p toward the neighbouring voxel nearest an exit."""
    ix, iy, iz = int((px - origin[0]) * inv_voxel), int((py - origin[1]) * inv_voxel), int((pz - origin[2]) * inv_voxel)
    nx, ny, nz = guide.shape
    best, bx, by, bz = guide[ix, iy, iz], ix, iy, iz
    for a in range(-1, 2):
        for b in range(-1, 2):
            for c in range(-1, 2):
                x, y, z = ix + a, iy + b, iz + c
                if 0 <= x < nx and 0 <= y < ny and 0 <= z < nz and 0 <= guide[x, y, z] < best:
                    best, bx, by, bz = guide[x, y, z], x, y, z
    voxel = 1.0 / inv_voxel
    tx = origin[0] + (bx + 0.5) * voxel
    ty = origin[1] + (by + 0.5) * voxel
    tz = origin[2] + (bz + 0.5) * voxel
    dist = math.sqrt((tx - px) ** 2 + (ty - py) ** 2 + (tz - pz) ** 2)
    step = max(step, 0.5 * voxel)
    if dist <= step or dist < 1e-12:
        return tx, ty, tz
    x, y, z = px + (tx - px) * step / dist, py + (ty - py) * step / dist, pz + (tz - pz) * step / dist
    g = _guide_at(guide, origin, inv_voxel, x, y, z)
    if g < 0 or g > guide[ix, iy, iz]:
        return tx, ty, tz
    return x, y, z


@numba.njit(cache=True, nogil=True)
def exit_guide(occupancy, seeds):
    """Steps (6-neighbour) from every inside voxel to the nearest seed voxel through the
    inside; -1 outside and where no seed is reachable."""
    nx, ny, nz = occupancy.shape
    guide = np.empty((nx, ny, nz), np.int32)
    queue = np.empty(nx * ny * nz, np.int64)  # (x, y, z) packed in 21 bits each: shifts, not divisions
    tail = 0
    for x in range(nx):
        for y in range(ny):
            for z in range(nz):
                guide[x, y, z] = -1
                if seeds[x, y, z] and occupancy[x, y, z]:
                    guide[x, y, z] = 0
                    queue[tail] = (x << 42) | (y << 21) | z
                    tail += 1
    head = 0
    while head < tail:
        q = queue[head]
        head += 1
        x, y, z = q >> 42, (q >> 21) & 0x1FFFFF, q & 0x1FFFFF
        for k in range(6):
            a, b, c = x, y, z
            if k == 0:
                a -= 1
            elif k == 1:
                a += 1
            elif k == 2:
                b -= 1
            elif k == 3:
                b += 1
            elif k == 4:
                c -= 1
            else:
                c += 1
            if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz and occupancy[a, b, c] and guide[a, b, c] < 0:
                guide[a, b, c] = guide[x, y, z] + 1
                queue[tail] = (a << 42) | (b << 21) | c
                tail += 1
    return guide


def exit_catchment(guide, seeds):
    """How many inside voxels lie nearest (by the guide's steps) to each seed voxel: every voxel hands
    what it gathered to its first lower neighbour (6-connected), the farthest first, so each seed ends
    with its catchment. Returns a count per voxel, meaningful at seeds (guide 0).

    numpy, a guide step at a time (all voxels of one step hand on together: they only receive from
    the step above): it runs once per tree on a coarse grid, and a kernel of it cost a first tree
    0.6 CPU s of compile."""
    nx, ny, nz = guide.shape
    flat = guide.reshape(-1)
    q = np.arange(flat.size)
    x, y, z = q // (ny * nz), (q // nz) % ny, q % nz
    # the first neighbour one step lower, in the order -x, +x, -y, +y, -z, else +z
    to = q + 1
    for fits, offset in ((z > 0, -1), (y + 1 < ny, nz), (y > 0, -nz), (x + 1 < nx, ny * nz), (x > 0, -ny * nz)):
        there = np.clip(q + offset, 0, flat.size - 1)
        to = np.where(fits & (flat[there] == flat - 1), q + offset, to)
    gathered = (flat >= 0).astype(np.int64)
    order = np.argsort(flat, kind="stable")
    bounds = np.searchsorted(flat[order], np.arange(flat.max() + 2))
    for step in range(int(flat.max()), 0, -1):
        here = order[bounds[step]:bounds[step + 1]]
        np.add.at(gathered, to[here], gathered[here])
    return gathered.reshape((nx, ny, nz))


def exit_seeds(volume, axis, radius, band):
    """Voxels a particle may leave the crown from: the crown's lowest layer (``band`` high),
    and its underside within ``radius`` of the trunk's axis in the crown's lower part (``_LOW_EXITS``),
    but not the ceiling of a hollow (empty space the crown closes in on every side, ``_enclosed_at``):
    from there a particle dropped straight through the empty inside to the trunk top, a wire."""
    occ = volume.occupancy
    nx, ny, nz = occ.shape
    h = volume.voxel_size
    lo = volume.occupied_bounds()[0]
    z = volume.origin[2] + (np.arange(nz) + 0.5) * h
    x = volume.origin[0] + (np.arange(nx) + 0.5) * h - axis[0]
    y = volume.origin[1] + (np.arange(ny) + 0.5) * h - axis[1]
    near = (x[:, None] ** 2 + y[None, :] ** 2) < radius * radius
    hi = volume.occupied_bounds()[1]
    low = z < lo[2] + _exits_top(occ, z, near, lo[2], hi[2]) * (hi[2] - lo[2])
    underside = occ.copy()
    underside[:, :, 1:] &= ~occ[:, :, :-1]
    underside &= near[:, :, None] & low[None, None, :]
    i, j, k = np.nonzero(underside[:, :, 1:])
    k += 1
    ceiling = _enclosed_at(occ, i, j, k - 1)
    underside[i[ceiling], j[ceiling], k[ceiling]] = False
    seeds = np.broadcast_to((z < lo[2] + band)[None, None, :], occ.shape) | underside
    return np.ascontiguousarray(seeds & occ)


def _exits_top(occ, z, near, bottom, top):
    """How high above the crown's bottom (a share of its height) an underside near the axis may be an exit:
    ``_LOW_EXITS``, or ``_LEG_EXITS`` when the lowest underside near the axis above the first lies on legs."""
    under = np.zeros(occ.shape, bool)
    under[:, :, 1:] = occ[:, :, 1:] & ~occ[:, :, :-1] & near[:, :, None]
    share = (z - bottom) / max(top - bottom, 1e-12)
    mid = np.flatnonzero(under.any(axis=(0, 1)) & (share >= _LOW_EXITS) & (share < _LEG_EXITS))
    if len(mid) == 0:
        return _LOW_EXITS
    section = occ.sum(axis=(0, 1))
    k = mid[0]
    gap = np.flatnonzero((z < z[k]) & (z > 0.5 * (bottom + z[k])))
    body = np.arange(k, min(k + max(len(gap), 1), len(z)))
    legs = section[gap].mean() / max(section[body].mean(), 1) if len(gap) else 0.0
    return _LEG_EXITS if 0.0 < legs <= _LEGS_SECTION else _LOW_EXITS


def _enclosed_at(occ, i, j, k):
    """Whether each empty cell (i, j, k) has crown on all six sides along the axes: a hollow's inside.
    Only the few cells under an exit candidate are asked, so each axis needs the first and last crown
    cell of just the lines through them (numpy; a flood fill from the border would cost a step per
    cell of reach, running maxima over the whole grid 20 ms a grow)."""
    closed = np.ones(len(i), bool)
    for axis, at, lines in ((0, i, (j, k)), (1, j, (i, k)), (2, k, (i, j))):
        line_cells = np.moveaxis(occ, axis, -1)[lines]  # one row per asked cell, along this axis
        n = line_cells.shape[1]
        first = np.where(line_cells.any(axis=1), np.argmax(line_cells, axis=1), n)
        last = n - 1 - np.argmax(line_cells[:, ::-1], axis=1)
        closed &= (first < at) & (at < last)
    return closed


@numba.njit(cache=True, nogil=True)
def _keep_joints_inside(pos, n, old_pos, old_n, slot, occupancy, origin, inv_voxel, crown_bottom, lowest, most_rise):
    """A merged particle whose joint would lie outside the crown (the mean of members on both
    sides of a concave part) moves to an inside member, so joints and the limbs below them stay
    inside: with ``lowest`` the lowest one (so no member's branch turns down from the joint), else
    the one nearest to that mean (the rule before the Y joints). A joint stays where it is when that
    member lies more than ``most_rise`` above it: the other members' branches would turn down from it
    in a loop."""
    best = np.empty(n)
    pick = np.empty(n, np.int64)
    for s in range(n):
        best[s] = np.inf
        pick[s] = -1
    for i in range(old_n):
        s = slot[i]
        if pos[s, 2] < crown_bottom or _inside(occupancy, origin, inv_voxel, pos[s, 0], pos[s, 1], pos[s, 2]):
            continue
        if not _inside(occupancy, origin, inv_voxel, old_pos[i, 0], old_pos[i, 1], old_pos[i, 2]):
            continue
        d = (old_pos[i, 0] - pos[s, 0]) ** 2 + (old_pos[i, 1] - pos[s, 1]) ** 2 + (old_pos[i, 2] - pos[s, 2]) ** 2
        if lowest:
            d = old_pos[i, 2] + 1e-6 * d
        if d < best[s]:
            best[s] = d
            pick[s] = i
    for s in range(n):
        if pick[s] >= 0 and old_pos[pick[s], 2] <= pos[s, 2] + most_rise:
            for a in range(3):
                pos[s, a] = old_pos[pick[s], a]


@numba.njit(cache=True, nogil=True)
def _park(pos, vel, mass, last, pid, slot_of_pid, n, axis, radius, cup, parked_pos, parked_mass, parked_last, state,
          node_pos, toward, node_mass, node_pid, count, combine_distance, unit_mass, tube, joint_tan, lowest):
    """Particles that reached the trunk's top (within ``radius`` of its axis, no higher than ``cup``)
    leave the flow: there they would only wait and join the first one in a chain of level joints.
    One that comes within merging reach (the combine distance and, with ``tube``, the pipe model's
    radii) of a parked one joins it in a Y below both (by ``joint_tan`` as ``_y_joints``, never below
    ``lowest``); the others join pairwise at the end, in one clean fork. Returns (particles left,
    node arrays, node count)."""
    parked = state[_PARKED]
    new_slot = np.empty(n, np.int64)
    k = np.int64(0)
    r2 = radius * radius
    for i in range(n):
        dx = pos[i, 0] - axis[0]
        dy = pos[i, 1] - axis[1]
        if dx * dx + dy * dy > r2 or pos[i, 2] > cup:
            k = _keep_particle(i, k, pos, vel, mass, last, pid, new_slot)
            continue
        near, best = -1, np.inf
        for q in range(parked):
            reach = combine_distance
            if tube > 0.0:
                reach += tube * (math.sqrt(mass[i] / unit_mass) + math.sqrt(parked_mass[q] / unit_mass))
            d2 = (parked_pos[q, 0] - pos[i, 0]) ** 2 + (parked_pos[q, 1] - pos[i, 1]) ** 2
            if d2 < reach * reach and d2 < best:
                near, best = q, d2
        if near < 0:
            new_slot[i] = -2 - parked  # its trail's nodes now lead to the parked particle
            for a in range(3):
                parked_pos[parked, a] = pos[i, a]
            parked_mass[parked] = mass[i]
            parked_last[parked] = last[i]
            parked += 1
            continue
        new_slot[i] = -2 - near
        m = mass[i] + parked_mass[near]
        jx = (mass[i] * pos[i, 0] + parked_mass[near] * parked_pos[near, 0]) / m
        jy = (mass[i] * pos[i, 1] + parked_mass[near] * parked_pos[near, 1]) / m
        jz = min(pos[i, 2], parked_pos[near, 2])
        if joint_tan > 0.0:
            for b in range(2):
                t = last[i] if b == 0 else parked_last[near]
                side = math.sqrt((node_pos[t, 0] - jx) ** 2 + (node_pos[t, 1] - jy) ** 2)
                jz = min(jz, node_pos[t, 2] - side / joint_tan)
            jz = max(jz, min(lowest, pos[i, 2], parked_pos[near, 2]))
        node_pos, toward, node_mass = _grown(node_pos, toward, node_mass, count + 1)
        node_pid = _grown_int(node_pid, count + 1, -1)
        node_pos[count, 0], node_pos[count, 1], node_pos[count, 2] = jx, jy, jz
        node_mass[count] = 0.0
        node_pid[count] = pid[i]
        toward[last[i]] = count
        toward[parked_last[near]] = count
        parked_pos[near, 0], parked_pos[near, 1], parked_pos[near, 2] = jx, jy, jz
        parked_mass[near] = m
        parked_last[near] = count
        count += 1
        state[_MERGES] += 1
    if k < n:
        for p in range(slot_of_pid.shape[0]):
            if slot_of_pid[p] >= 0:
                slot_of_pid[p] = new_slot[slot_of_pid[p]]
    state[_PARKED] = parked
    return k, node_pos, toward, node_mass, node_pid, count


@numba.njit(cache=True, nogil=True)
def _y_joints(pos, vel, n, old_last, slot, old_n, node_pos, joint_tan, floor, most, occupancy, origin, inv_voxel,
              crown_bottom, stay_inside):
    """Move every merged particle ahead along its path (its velocity; straight down for the last one,
    the trunk's top) until the trail of each member it took meets it at most atan(joint_tan) off that
    path, by ``most`` at most: the joint opens like a Y, where members side by side would have met it
    across the flow in a T. A joint that would leave the crown above its bottom moves less."""
    ahead = np.empty(n)  # (element loops, not np.zeros: each of those compiles per process)
    size = np.empty(n, np.int64)
    for s in range(n):
        ahead[s] = 0.0
        size[s] = 0
    for i in range(old_n):
        size[slot[i]] += 1
    dirs = np.empty((n, 3))
    for s in range(n):
        speed = math.sqrt(vel[s, 0] ** 2 + vel[s, 1] ** 2 + vel[s, 2] ** 2)
        if n == 1:
            dirs[s, 0], dirs[s, 1], dirs[s, 2] = 0.0, 0.0, -1.0
        elif speed < 1e-9:  # at rest: no path to move ahead along
            dirs[s, 0], dirs[s, 1], dirs[s, 2] = 0.0, 0.0, 0.0
        else:
            dirs[s, 0], dirs[s, 1], dirs[s, 2] = vel[s, 0] / speed, vel[s, 1] / speed, vel[s, 2] / speed
    for i in range(old_n):
        s = slot[i]
        if size[s] < 2:
            continue
        wx = node_pos[old_last[i], 0] - pos[s, 0]
        wy = node_pos[old_last[i], 1] - pos[s, 1]
        wz = node_pos[old_last[i], 2] - pos[s, 2]
        back = -(wx * dirs[s, 0] + wy * dirs[s, 1] + wz * dirs[s, 2])  # how far behind the joint it lies
        side = math.sqrt(max(wx * wx + wy * wy + wz * wz - back * back, 0.0))
        ahead[s] = max(ahead[s], min(side / joint_tan - back, most))
    # a joint (or an arm to it) that would leave the crown above its bottom moves half as far, and so on
    cand = np.empty((n, 3))
    ok = np.empty(n, np.bool_)
    for _ in range(4):
        pending = False
        for s in range(n):
            ok[s] = True
            if ahead[s] > 0.0:
                pending = True
                cand[s, 0] = pos[s, 0] + ahead[s] * dirs[s, 0]
                cand[s, 1] = pos[s, 1] + ahead[s] * dirs[s, 1]
                cand[s, 2] = max(pos[s, 2] + ahead[s] * dirs[s, 2], floor)
                if stay_inside and not _crown_ok(occupancy, origin, inv_voxel, crown_bottom, cand[s, 0], cand[s, 1],
                                                 cand[s, 2]):
                    ok[s] = False
        if not pending:
            break
        if stay_inside:
            for i in range(old_n):
                s = slot[i]
                if ahead[s] <= 0.0 or not ok[s]:
                    continue
                t = old_last[i]
                if not _arm_ok(occupancy, origin, inv_voxel, crown_bottom, node_pos[t, 0], node_pos[t, 1],
                               node_pos[t, 2], cand[s, 0], cand[s, 1], cand[s, 2]):
                    ok[s] = False
        for s in range(n):
            if ahead[s] <= 0.0:
                continue
            if ok[s]:
                pos[s, 0], pos[s, 1], pos[s, 2] = cand[s, 0], cand[s, 1], cand[s, 2]
                ahead[s] = 0.0
            else:
                ahead[s] *= 0.5


@numba.njit(cache=True, nogil=True)
def _crown_ok(occupancy, origin, inv_voxel, crown_bottom, x, y, z):
    """A point below the crown's bottom, or inside the crown."""
    return z < crown_bottom or _inside(occupancy, origin, inv_voxel, x, y, z)


@numba.njit(cache=True, nogil=True)
def _leaves(crown_bottom, p, last):
    """A particle at p whose last node is ``last`` has just fallen below the crown's bottom."""
    return p[2] < crown_bottom <= last[2]


@numba.njit(cache=True, nogil=True)
def _arm_ok(occupancy, origin, inv_voxel, crown_bottom, ax, ay, az, bx, by, bz):
    """Every point of the segment a-b (sampled at half a voxel at most) is below the crown's bottom or
    inside the crown: an arm that cuts under a curved underside is not."""
    length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    steps = max(int(2.0 * length * inv_voxel), 1)
    for k in range(1, steps + 1):
        t = k / (steps + 1.0)
        if not _crown_ok(occupancy, origin, inv_voxel, crown_bottom, ax + t * (bx - ax), ay + t * (by - ay),
                         az + t * (bz - az)):
            return False
    return True


# -- the flow's steps ------------------------------------------------------------------------
# A step is a handful of kernels called from Python, not one kernel looping over the steps:
# numba links every kernel a kernel calls into the caller's module and optimises and emits it
# again there, so the loop as one kernel compiled all of the step's rules twice (3-4 of the 20 CPU
# s a first tree compiled). Called from here each kernel compiles once, the warm-up's two workers
# compile them side by side, and a step costs about 10 kernel calls, 20-30 us (500 particles take
# about 165 steps). ``_far`` (attraction_range 0, the thesis) now compiles only when it is used.
def _flow_steps(pos, vel, mass, acc, last, node_pos, toward, node_mass, state, until, combine_distance, k, dt,
                gravity, min_branch_length, branch_weight, damping, trunk_pull, axis, floor, rising, reach,
                occupancy, origin, inv_voxel, crown_bottom, stay_inside, guide, unit_mass, tube,
                join, pid, slot_of_pid, node_pid, node_next, cell_head, cone_slope, joint_tan, park_radius,
                parked_pos, parked_mass, parked_last, lowest):
    """Flow steps until iteration ``until`` or one particle is left; ``state`` holds
    (particles, nodes, merges, iterations, nodes hashed, particles parked). Returns the node
    arrays (enlarged when needed): positions, toward, masses, the particle id that laid each,
    hash links."""
    n, count, it = int(state[_N]), int(state[_COUNT]), int(state[_IT])
    half = 0.5 * combine_distance
    soft2 = half * half  # (= numba's (0.5 * combine_distance) ** 2 to the bit: a product)
    min2 = min_branch_length * min_branch_length
    damp = 1.0 / (1.0 + damping * dt)     # implicit, so any damping is stable
    alone = 0 if park_radius > 0.0 else 1  # parking, the last particle flows on until it reaches the top
    joint_cos = math.cos(math.atan(joint_tan)) if joint_tan > 0.0 else -1.0
    while it < until and n > alone:
        it += 1
        # 1. forces (formula 4), from the particles and, in the variant, the nodes so far
        self_index = np.arange(n)
        if branch_weight > 0.0:
            sources = np.concatenate((pos[:n], node_pos[:count]))
            src_mass = np.concatenate((mass[:n], node_mass[:count]))
            own_node = last[:n] + n
        else:
            sources, src_mass, own_node = pos, mass, self_index
        ns = n + count if branch_weight > 0.0 else n
        if reach > 0.0:
            _local(pos, n, sources, src_mass, ns, self_index, own_node, soft2, reach, acc)
        else:
            _far(pos, n, sources, src_mass, ns, self_index, own_node, soft2, _grid_resolution(ns), acc)
        # 2. move (formulas 5) and 3. lay nodes
        node_pos, toward, node_mass, node_pid, count = _move(
            pos, vel, mass, acc, last, n, node_pos, toward, node_mass, node_pid, count, pid, k, dt, gravity, damp,
            trunk_pull, axis, floor, rising, min2, branch_weight, occupancy, origin, inv_voxel, crown_bottom,
            stay_inside, guide, cone_slope)
        if park_radius > 0.0:
            n, node_pos, toward, node_mass, node_pid, count = _park(
                pos, vel, mass, last, pid, slot_of_pid, n, axis, park_radius, floor + cone_slope * park_radius,
                parked_pos, parked_mass, parked_last, state, node_pos, toward, node_mass, node_pid, count,
                combine_distance, unit_mass, tube, joint_tan, lowest)
        if join:
            n, state[_INDEXED], node_pid, node_next = _join_trails(
                pos, vel, mass, last, pid, slot_of_pid, n, node_pos, toward, count, node_pid, node_next,
                cell_head, state[_INDEXED], combine_distance, parked_mass, joint_cos, occupancy, origin, inv_voxel,
                crown_bottom, stay_inside)
        # 4. merge (formulas 6, 7): the trails of a group become children of one new node
        leader = merge_groups_thick(pos, n, combine_distance, mass, unit_mass, tube, joint_tan > 0.0)
        old_n = n
        old_last = last[:n].copy()
        old_pos = pos[:n].copy()
        n, slot = combine(pos, vel, mass, n, leader)
        if n == old_n:
            continue
        if not rising:
            # the merged particle goes on from its group's lowest member, so no branch of the
            # group turns down from the joint (mass and x, y as formulas 6 and 7)
            np.minimum.at(pos[:, 2], slot, old_pos[:, 2])
        if joint_tan > 0.0:
            _y_joints(pos, vel, n, old_last, slot, old_n, node_pos, joint_tan, floor, YMOST * min_branch_length,
                      occupancy, origin, inv_voxel, crown_bottom, stay_inside)
        if stay_inside:
            _keep_joints_inside(pos, n, old_pos, old_n, slot, occupancy, origin, inv_voxel, crown_bottom,
                                joint_tan > 0.0, 0.5 * min_branch_length if joint_tan > 0.0 else np.inf)
        node_pos, toward, node_mass, node_pid, count = _join_merged_trails(
            pos, mass, last, pid, pid[:old_n].copy(), slot_of_pid, n, old_last, old_n, slot, leader, node_pos,
            toward, node_mass, node_pid, count, branch_weight, state)
    state[_N], state[_COUNT], state[_IT] = n, count, it
    return node_pos, toward, node_mass, node_pid, node_next


@numba.njit(cache=True, nogil=True)
def _move(pos, vel, mass, acc, last, n, node_pos, toward, node_mass, node_pid, count, pid, k, dt, gravity, damp,
          trunk_pull, axis, floor, rising, min2, branch_weight, occupancy, origin, inv_voxel, crown_bottom,
          stay_inside, guide, cone_slope):
    """One step of every particle under the forces ``acc`` (formulas 5, with damping and the trunk
    pull), kept inside the crown and above the funnel; a particle that moved the minimum branch
    length from its last node, or fell below the crown's bottom, lays a new one. Returns the node arrays (enlarged when needed) and
    the node count."""
    for i in range(n):
        # the trunk pull: a horizontal spring toward the trunk's axis
        ax = k * acc[i, 0] + trunk_pull * (axis[0] - pos[i, 0])
        ay = k * acc[i, 1] + trunk_pull * (axis[1] - pos[i, 1])
        az = k * acc[i, 2] - gravity
        vel[i, 0] = (vel[i, 0] + dt * ax) * damp
        vel[i, 1] = (vel[i, 1] + dt * ay) * damp
        vel[i, 2] = (vel[i, 2] + dt * az) * damp
        if not rising and vel[i, 2] > 0.0:
            vel[i, 2] = 0.0
        x, y, z = pos[i, 0] + dt * vel[i, 0], pos[i, 1] + dt * vel[i, 1], pos[i, 2] + dt * vel[i, 2]
        # Out of the crown above its bottom (just through an exit), a particle falls straight down:
        # the shortest way to below the crown, so no limb runs along under it.
        if stay_inside and cone_slope > 0.0 and pos[i, 2] >= crown_bottom and not _inside(
                occupancy, origin, inv_voxel, pos[i, 0], pos[i, 1], pos[i, 2]):
            x, y = pos[i, 0], pos[i, 1]
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
        # The funnel over the trunk's top (limb_angle): no particle falls below it, so they reach
        # the trunk's top along its slope, not along a level floor; but the funnel holds none
        # outside the crown above its bottom (against a ring's inner wall, or just under it).
        if cone_slope > 0.0 and z < pos[i, 2]:
            funnel = floor + cone_slope * math.sqrt((x - axis[0]) ** 2 + (y - axis[1]) ** 2)
            held = min(pos[i, 2], funnel)
            if z < held and (not stay_inside or _crown_ok(occupancy, origin, inv_voxel, crown_bottom, x, y, held)):
                z = held
                vel[i, 2] = 0.0
        # Inside the crown, a step that would leave it above the crown's bottom goes sideways
        # (toward the trunk) instead, so limbs run inside and hang out of no concave side.
        # With a guide (exit_radius > 0), a particle leaves only near the trunk's axis or through
        # the crown's lowest layer: a step that would leave elsewhere goes sideways or straight
        # down where that keeps to the guide, or else follows the guide toward those exits
        # (along a belly's underside, out of an ear or round a ring), so no limb hangs outside.
        if stay_inside and z >= crown_bottom and _inside(occupancy, origin, inv_voxel, pos[i, 0], pos[i, 1],
                                                         pos[i, 2]):
            here = _guide_at(guide, origin, inv_voxel, pos[i, 0], pos[i, 1], pos[i, 2])
            if here < 0:
                if not _inside(occupancy, origin, inv_voxel, x, y, z) and _inside(occupancy, origin, inv_voxel,
                                                                                    x, y, pos[i, 2]):
                    z = pos[i, 2]
                    vel[i, 2] = 0.0
            elif here > 0 and not _inside(occupancy, origin, inv_voxel, x, y, z):
                if _guided(guide, occupancy, origin, inv_voxel, x, y, pos[i, 2], here):
                    z = pos[i, 2]
                    vel[i, 2] = 0.0
                elif _guided(guide, occupancy, origin, inv_voxel, pos[i, 0], pos[i, 1], z, here):
                    x, y = pos[i, 0], pos[i, 1]
                    vel[i, 0] = 0.0
                    vel[i, 1] = 0.0
                else:
                    x, y, z = _down_the_guide(guide, origin, inv_voxel, pos[i, 0], pos[i, 1], pos[i, 2],
                                              math.sqrt((x - pos[i, 0]) ** 2 + (y - pos[i, 1]) ** 2
                                                        + (z - pos[i, 2]) ** 2))
                    for a in range(3):
                        vel[i, a] = 0.0
        pos[i, 0], pos[i, 1], pos[i, 2] = x, y, z
        if pos[i, 2] < floor:
            pos[i, 2] = floor
            vel[i, 2] = max(vel[i, 2], 0.0)
        moved = 0.0
        for a in range(3):
            moved += (pos[i, a] - node_pos[last[i], a]) ** 2
        # (and one where it falls out through the crown's bottom: the trail then leaves it there, not
        # along a chord cutting under the crown's curved underside)
        if moved >= min2 or (stay_inside and _leaves(crown_bottom, pos[i], node_pos[last[i]])):
            node_pos, toward, node_mass, count = _add_node(
                node_pos, toward, node_mass, count, pos[i], branch_weight * mass[i])
            node_pid = _grown_int(node_pid, count, -1)
            node_pid[count - 1] = pid[i]
            toward[last[i]] = count - 1
            last[i] = count - 1
    return node_pos, toward, node_mass, node_pid, count


@numba.njit(cache=True, nogil=True)
def _join_merged_trails(pos, mass, last, pid, old_pid, slot_of_pid, n, old_last, old_n, slot, leader, node_pos,
                        toward, node_mass, node_pid, count, branch_weight, state):
    """After ``combine``: each merged particle keeps its leader's id and lays a new node that the
    trails of its members lead to (a particle that merged with none keeps its trail). Returns the
    node arrays (enlarged when needed) and the node count; counts the merges in ``state``."""
    for i in range(old_n):
        if leader[i] == i:
            pid[slot[i]] = old_pid[i]
    for p in range(slot_of_pid.shape[0]):
        if slot_of_pid[p] >= 0:  # (< 0: parked)
            slot_of_pid[p] = slot[slot_of_pid[p]]
    size = np.empty(n, np.int64)
    new_last = np.empty(n, np.int64)
    for s in range(n):
        size[s] = 0
        new_last[s] = -1
    for i in range(old_n):
        size[slot[i]] += 1
    for i in range(old_n):
        s = slot[i]
        if size[s] == 1:
            new_last[s] = old_last[i]
            continue
        if new_last[s] < 0:
            node_pos, toward, node_mass, count = _add_node(
                node_pos, toward, node_mass, count, pos[s], branch_weight * mass[s])
            node_pid = _grown_int(node_pid, count, -1)
            node_pid[count - 1] = pid[s]
            new_last[s] = count - 1
            state[_MERGES] += 1
        toward[old_last[i]] = new_last[s]
    for i in range(n):
        last[i] = new_last[i]
    return node_pos, toward, node_mass, node_pid, count


def _join_the_rest(pos, mass, last, node_pos, toward, node_mass, state, pairwise, joint_tan, lowest):
    """Whatever is left when time runs out joins into one trunk top: pairwise, the closest
    two first (a clean fork of two limbs at the top, each forking below it), or all at their
    centre of mass (the thesis). Returns (node arrays, trunk top node).

    Python, not a kernel: it runs once per tree on the few particles left (usually one), and
    a kernel of it cost a first tree about 1 CPU s of compile."""
    n, count, merges = int(state[_N]), int(state[_COUNT]), int(state[_MERGES])
    top = int(last[0])
    if n > 1 and pairwise:
        node_pos, toward, node_mass, count = _join_pairwise(pos, mass, last, n, node_pos, toward, node_mass, count,
                                                            joint_tan, lowest)
        merges += n - 1
        top = int(last[0])
    elif n > 1:
        total = 0.0
        for m in mass[:n].tolist():  # (in order, as the thesis' sum: np.sum adds pairwise)
            total += m
        centre = np.zeros(3)
        for i in range(n):
            centre += mass[i] * pos[i] / total
        node_pos, toward, node_mass, count = _add_node(node_pos, toward, node_mass, count, centre, 0.0)
        top = count - 1
        toward[last[:n]] = top
        merges += 1
    elif _squared_gaps(pos[:1], node_pos[top:top + 1])[0, 0] > 1e-18:
        node_pos, toward, node_mass, count = _add_node(node_pos, toward, node_mass, count, pos[0], 0.0)
        toward[top] = count - 1
        top = count - 1
    state[_N], state[_COUNT], state[_MERGES] = 1, count, merges
    return node_pos, toward, node_mass, top


def _join_pairwise(pos, mass, last, n, node_pos, toward, node_mass, count, joint_tan, lowest):
    """The closest two of the n particles join, until one is left (in particle 0); each joint lies
    no higher than either (no limb turns down from it) and, with ``joint_tan``, low enough that
    both limbs rise from it at most atan(joint_tan) off the vertical, but not below ``lowest``.
    Returns the node arrays and count."""
    gap = _squared_gaps(pos[:n], pos[:n])
    np.fill_diagonal(gap, np.inf)
    while n > 1:
        # the closest pair, the first (i < j) in row order, as a loop over i < j finds it
        bi, bj = divmod(int(np.argmin(gap[:n, :n])), n)
        if bi == bj:
            bi, bj = 0, 1
        m = mass[bi] + mass[bj]
        joint = (mass[bi] * pos[bi] + mass[bj] * pos[bj]) / m
        joint[2] = min(pos[bi, 2], pos[bj, 2])
        if joint_tan > 0.0:
            for b in (bi, bj):
                arm = node_pos[last[b]]
                dx, dy = arm[0] - joint[0], arm[1] - joint[1]
                joint[2] = min(joint[2], arm[2] - math.sqrt(dx * dx + dy * dy) / joint_tan)
            joint[2] = max(joint[2], min(lowest, pos[bi, 2], pos[bj, 2]))
        node_pos, toward, node_mass, count = _add_node(node_pos, toward, node_mass, count, joint, 0.0)
        toward[last[bi]] = count - 1
        toward[last[bj]] = count - 1
        pos[bi], mass[bi], last[bi] = joint, m, count - 1
        n -= 1
        pos[bj], mass[bj], last[bj] = pos[n], mass[n], last[n]  # the last particle takes bj's place
        gap[bj, :n] = gap[n, :n]
        gap[:n, bj] = gap[:n, n]
        gap[bi, :n] = gap[:n, bi] = _squared_gaps(pos[bi:bi + 1], pos[:n])[0]
        gap[bj, bj] = gap[bi, bi] = np.inf
    return node_pos, toward, node_mass, count


def _squared_gaps(a, b):
    """(len(a), len(b)) squared distances, summed x, y, z as the kernels do."""
    d = [a[:, None, k] - b[None, :, k] for k in range(3)]
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


def simulate_flow(start, particle_mass, max_iterations, combine_distance, k, dt, gravity,
                  min_branch_length, branch_weight, damping, trunk_pull, axis, floor, rising, reach,
                  crown=None, pairwise_top=False, progress=None, tube=0.0, join_trails=False, cone_slope=0.0,
                  joint_tan=0.0, park_radius=0.0, lowest=-np.inf):
    """Run the flow. Returns (node positions, toward (each node's node nearer the trunk,
    -1 for the last ones), trunk top node, iterations, merges, final total mass).

    ``crown`` = (occupancy, origin, inv_voxel, crown bottom, guide) keeps steps inside the crown
    (the guide, from ``exit_guide``, leads them to where they may leave; all -1 for anywhere);
    the flow runs in chunks of iterations (about 0.05 s each), reporting ``progress``."""
    progress = progress or Progress()
    n = start.shape[0]
    pos = np.ascontiguousarray(start, dtype=np.float64).copy()
    vel = np.zeros((n, 3))
    mass = np.full(n, float(particle_mass))
    acc = np.zeros((n, 3))
    last = np.arange(n)                   # each particle's newest node
    cap = 4 * n + 16
    node_pos = np.empty((cap, 3))
    toward = np.full(cap, -1, np.int64)
    node_mass = np.zeros(cap)
    node_pos[:n] = pos
    node_mass[:n] = branch_weight * particle_mass
    state = np.array([n, n, 0, 0, 0, 0], np.int64)
    parked_pos = np.empty((n, 3))
    parked_mass = np.empty(n)
    parked_last = np.empty(n, np.int64)
    pid = np.arange(n, dtype=np.int64)          # each particle's id; merged ones keep the leader's
    slot_of_pid = np.arange(n, dtype=np.int64)  # where every id's mass is now
    node_pid = np.arange(cap, dtype=np.int64)   # which particle laid each node
    node_next = np.full(cap, -1, np.int64)
    cell_head = np.full(1 << _HASH_BITS, -1, np.int64) if join_trails else np.full(1, -1, np.int64)
    if crown is None:
        crown = (np.zeros((1, 1, 1), np.bool_), np.zeros(3), 1.0, 0.0, np.full((1, 1, 1), -1, np.int32))
        stay_inside = False
    else:
        stay_inside = True
    occupancy, origin, inv_voxel, bottom, guide = crown
    chunk = ChunkTimer(first=4, most=max(int(max_iterations), 1))
    alone = 0 if park_radius > 0.0 else 1
    limit = int(max_iterations)
    while True:
        while state[_IT] < limit and state[_N] > alone:
            until = min(int(state[_IT]) + chunk.next(), limit)
            node_pos, toward, node_mass, node_pid, node_next = _flow_steps(
                pos, vel, mass, acc, last, node_pos, toward, node_mass, state, until, float(combine_distance),
                float(k), float(dt), float(gravity), float(min_branch_length), float(branch_weight),
                float(damping), float(trunk_pull), np.asarray(axis, np.float64), float(floor), bool(rising),
                float(reach), occupancy, np.asarray(origin, np.float64), float(inv_voxel), float(bottom),
                stay_inside, guide, float(particle_mass), float(tube), bool(join_trails), pid,
                slot_of_pid, node_pid, node_next, cell_head, float(cone_slope), float(joint_tan),
                float(park_radius), parked_pos, parked_mass, parked_last, float(lowest))
            progress(min(state[_IT] / max_iterations, 1.0))
        if limit > max_iterations or not stay_inside or state[_N] <= alone:
            break
        # time ran out: particles caught inside the crown walk out down the guide, then flow on
        walked = _walk_out_caught(pos, vel, branch_weight * mass, last, pid, state,
                                  (node_pos, toward, node_mass, node_pid), crown, np.asarray(axis, np.float64),
                                  float(min_branch_length),
                                  max(_CAUGHT_MOST, int(_CAUGHT_SHARE * n)))
        if walked is None:
            break
        node_pos, toward, node_mass, node_pid = walked
        limit = 2 * int(max_iterations)
    progress.done()
    iterations = int(state[_IT])
    # the parked particles join the ones left at the end
    left, parked = int(state[_N]), int(state[_PARKED])
    pos[left:left + parked] = parked_pos[:parked]
    mass[left:left + parked] = parked_mass[:parked]
    last[left:left + parked] = parked_last[:parked]
    state[_N] = left + parked
    final_mass = float(mass[:state[_N]].sum())
    node_pos, toward, node_mass, top = _join_the_rest(pos, mass, last, node_pos, toward, node_mass, state,
                                                      bool(pairwise_top), float(joint_tan), float(lowest))
    count = int(state[_COUNT])
    return node_pos[:count].copy(), toward[:count].copy(), int(top), iterations, int(state[_MERGES]), final_mass


def _walk_out_caught(pos, vel, weight, last, pid, state, nodes, crown, axis, step, most):
    """Particles still in the crown's upper part (above ``_LOW_EXITS`` of its height) when the flow's time
    runs out are caught: the trunk pull holds them against a wall far from an exit (the arch's top, the
    shell's ceiling, the gallows' beam) while the guide leads them back a voxel, a step each, over and
    over. Joined where they are, each ran in a straight limb through the empty space under it to the
    trunk's top. Instead each walks the guide's shortest way (from voxel to the neighbouring voxel nearest
    an exit) to an exit, laying a node every ``step``, and stops there at rest: from there it can flow on.
    (Ones caught low, just over the crown's bottom, are joined as before: that straight way runs under
    the crown, and the walk out to an exit off the trunk's axis only hooked the limb.)
    Only when at most ``most`` are caught (a flow cut short leaves its whole crown); the nodes weigh
    ``weight`` (the branch attraction's, per particle). Returns the node
    arrays (enlarged when needed), or None when none was caught.
    (numpy, a voxel step at a time for all caught particles together: it runs once per tree on a handful
    of particles, no kernel to compile.)"""
    occupancy, origin, inv_voxel, bottom, guide = crown
    n = int(state[_N])
    voxel = 1.0 / inv_voxel
    top = origin[2] + (np.flatnonzero(occupancy.any(axis=(0, 1))).max() + 1) * voxel
    caught = np.flatnonzero(pos[:n, 2] >= bottom + _LOW_EXITS * (top - bottom))
    if len(caught) == 0 or len(caught) > most or guide.max() < 0:
        return None
    shape = np.array(guide.shape)
    offsets = cube_offsets(1)

    def best_neighbour(cells):
        """Each cell's neighbour (26, itself too) with the least guide >= 0, and that guide (-1 none); of
        neighbours as near an exit, the lowest (the way gravity would take), then the one nearest the
        trunk's axis (the trunk pull's), not always the first, which led every path into one corner."""
        near = cells[:, None, :] + offsets[None]
        ok = np.all((near >= 0) & (near < shape), axis=2)
        g = np.where(ok, guide[tuple(np.clip(near, 0, shape - 1).transpose(2, 0, 1))], -1)
        centre = origin[:2] + (near[:, :, :2] + 0.5) * voxel
        off_axis = np.hypot(centre[:, :, 0] - axis[0], centre[:, :, 1] - axis[1])
        score = g + 0.3 * (offsets[None, :, 2] + 1) / 2 + 0.2 * off_axis / (off_axis.max() + voxel)
        score = np.where(g >= 0, score, np.inf)
        pick = np.argmin(score, axis=1)
        rows = np.arange(len(cells))
        return near[rows, pick], np.where(np.isfinite(score[rows, pick]), g[rows, pick], -1)

    cells, level = best_neighbour(np.floor((pos[caught] - origin) * inv_voxel).astype(np.int64))
    keep = level >= 0  # (a particle with no inside voxel around it has no way to walk)
    caught, cells, level = caught[keep], cells[keep], level[keep]
    if len(caught) == 0:
        return None
    paths = [[origin + (cells[w] + 0.5) * voxel] for w in range(len(caught))]
    walking = level > 0
    while walking.any():
        w = np.flatnonzero(walking)
        cells[w], level[w] = best_neighbour(cells[w])
        for a in w.tolist():
            paths[a].append(origin + (cells[a] + 0.5) * voxel)
        walking = level > 0
    node_pos, toward, node_mass, node_pid = nodes
    count = int(state[_COUNT])
    for w, i in enumerate(caught.tolist()):
        path = np.array(paths[w])
        # a node every ``step`` along the path, and one at its end
        along = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))
        marks = np.unique(np.searchsorted(along, np.arange(step, along[-1], step)))
        laid = np.concatenate((path[marks], path[-1:])) if along[-1] > 0 else path[-1:]
        if count + len(laid) > len(node_pos):
            grow = max(len(laid), len(node_pos))
            node_pos = np.concatenate((node_pos, np.empty((grow, 3))))
            toward = np.concatenate((toward, np.full(grow, -1, np.int64)))
            node_mass = np.concatenate((node_mass, np.zeros(grow)))
            node_pid = np.concatenate((node_pid, np.full(grow, -1, np.int64)))
        new = np.arange(count, count + len(laid))
        node_pos[new] = laid
        node_mass[new] = weight[i]
        node_pid[new] = pid[i]
        toward[last[i]] = new[0]
        toward[new[:-1]] = new[1:]
        last[i] = new[-1]
        pos[i] = laid[-1]
        vel[i] = 0.0
        count += len(laid)
    state[_COUNT] = count
    return node_pos, toward, node_mass, node_pid


# -- trails -> Skeleton ----------------------------------------------------------------------
def root_first(toward, root):
    """Reorder a tip -> trunk pointer graph breadth-first from ``root``: returns (order, parents)
    with order[k] the old index of new node k and parents in new indices (-1 for node 0);
    nodes that do not lead to the root are dropped. (numpy, a level at a time, over the children
    index the Skeleton builds: a kernel of the whole of it cost a first tree 0.4 CPU s of compile,
    and a tree is some 50 levels deep.)"""
    toward = np.asarray(toward, np.int64)
    parent = toward.astype(np.int32)  # (int32: the signature every Skeleton's children() compiles)
    parent[root] = -1  # (the root has no parent here, even if it pointed somewhere)
    start, kids = _children_csr(parent)  # each node's children together, in index order
    levels = [np.array([root], np.int64)]
    while True:
        first, size = start[levels[-1]], start[levels[-1] + 1] - start[levels[-1]]
        if size.sum() == 0:
            break
        # every parent's children in turn: parent k's run starts at first[k]
        offsets = np.arange(size.sum()) - np.repeat(np.cumsum(size) - size, size)
        levels.append(kids[np.repeat(first, size) + offsets].astype(np.int64))
    order = np.concatenate(levels)
    new_index = np.full(len(toward), -1, np.int64)
    new_index[order] = np.arange(len(order))
    parents = np.empty(len(order), np.int32)
    parents[0] = -1
    parents[1:] = new_index[toward[order[1:]]]
    return order, parents


def _add_trunk(node_pos, toward, top, ground, step):
    """Nodes from the trunk top straight down to the ground; returns (positions, toward, root)."""
    top_pos = node_pos[top]
    drop = top_pos[2] - ground
    if drop <= 1e-9:
        return node_pos, toward, top
    pieces = max(1, int(np.ceil(drop / step)))
    z = top_pos[2] - drop * np.arange(1, pieces + 1) / pieces
    trunk = np.column_stack([np.full(pieces, top_pos[0]), np.full(pieces, top_pos[1]), z])
    first = len(node_pos)
    links = np.arange(first, first + pieces)
    trunk_toward = np.append(links[1:], -1)
    toward = np.concatenate([toward, trunk_toward])
    toward[top] = first
    return np.vstack([node_pos, trunk]), toward, first + pieces - 1


def _straighten_trunk(node_pos, toward, top, ground):
    """The last particle's trail from its last merge down to the trunk top becomes part of a
    straight trunk: those nodes move onto the vertical line under the first fork."""
    children = np.bincount(toward[toward >= 0], minlength=len(toward))
    kids = np.flatnonzero(toward == top)
    chain = [top]
    while len(kids) == 1 and children[chain[-1]] == 1:
        chain.append(int(kids[0]))
        kids = np.flatnonzero(toward == chain[-1])
    fork = chain[-1]
    height = node_pos[fork, 2] - ground
    if len(chain) < 2 or height <= 0.0:
        return
    # spread evenly from the ground up to the fork (the trunk is then added below the lowest)
    for k, node in enumerate(chain[:-1]):
        node_pos[node, :2] = node_pos[fork, :2]
        node_pos[node, 2] = ground + height * (k + 1) / len(chain)


@numba.njit(cache=True, nogil=True)
def _joint_owner(positions, parents, shortest, most, occupancy, origin, inv_voxel, crown_bottom, stay_inside):
    """For every node (root first), the node it is kept as: itself, or, for a joint (a node
    with children) closer than ``shortest`` to its kept parent, that parent, as long as that
    leaves it at most ``most`` children and, with ``stay_inside``, no child's new arm to it cuts out
    of the crown above its bottom where its old one did not."""
    m = parents.shape[0]
    kids = np.empty(m, np.int64)  # (element loops: np.zeros, np.arange and copies cost compile time)
    owner = np.empty(m, np.int64)
    start = np.empty(m + 1, np.int64)
    for i in range(m):
        kids[i] = 0
        owner[i] = i
    for i in range(1, m):
        kids[parents[i]] += 1
    start[0] = 0
    for i in range(m):
        start[i + 1] = start[i] + kids[i]
    fill = np.empty(m, np.int64)
    for i in range(m):
        fill[i] = start[i]
    child = np.empty(max(start[m], 1), np.int64)
    for i in range(1, m):
        child[fill[parents[i]]] = i
        fill[parents[i]] += 1
    now = np.empty(m, np.int64)  # children of every kept node once the merged joints' are added
    for i in range(m):
        now[i] = kids[i]
    s2 = shortest * shortest
    for i in range(1, m):
        up = owner[parents[i]]
        if kids[i] > 0 and now[up] + kids[i] - 1 <= most:
            d = 0.0
            for a in range(3):
                d += (positions[i, a] - positions[up, a]) ** 2
            if d >= s2:
                continue
            if stay_inside:
                ok = True
                for k in range(start[i], start[i + 1]):
                    c = child[k]
                    if not _arm_ok(occupancy, origin, inv_voxel, crown_bottom, positions[c, 0], positions[c, 1],
                                   positions[c, 2], positions[up, 0], positions[up, 1], positions[up, 2]) and _arm_ok(
                            occupancy, origin, inv_voxel, crown_bottom, positions[c, 0], positions[c, 1],
                            positions[c, 2], positions[i, 0], positions[i, 1], positions[i, 2]):
                        ok = False  # (an arm that cut out already may stay)
                        break
                if not ok:
                    continue
            owner[i] = up
            now[up] += kids[i] - 1
    return owner


def tidy_joints(positions, parents, shortest, volume=None):
    """Merge the chains of tiny joints that merges leave (a fork every few centimetres, each a
    jog) into their first joint, so limbs fork once, cleanly; tips and longer segments stay. With a
    ``volume`` no merge makes an arm cut out of the crown above its bottom.
    Returns (positions, parents), still root first."""
    if volume is None:
        crown = (np.zeros((1, 1, 1), np.bool_), np.zeros(3), 1.0, 0.0, False)
    else:
        crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(volume.occupied_bounds()[0][2]), True)
    owner = _joint_owner(positions, np.asarray(parents, np.int64), float(shortest), _MOST_FORK_CHILDREN, *crown)
    keep = owner == np.arange(len(owner))
    new_index = np.cumsum(keep) - 1
    new_parents = np.where(np.arange(len(owner)) == 0, -1, new_index[owner[np.maximum(parents, 0)]])
    return positions[keep].copy(), new_parents[keep].astype(np.int32)

# -- relaxing the thick wood -------------------------------------------------------------------
# One round is a handful of short kernels driven from Python (``_relax_rounds``): all the rules as
# one kernel compiled in 2.6-3.7 CPU s, the largest compile of a first particle-flow tree; the parts
# compile in 2.0-2.2 CPU s together, side by side on the warm-up's two workers, and a round costs a
# few kernel calls (microseconds). What does not change between rounds (the children, each fork's leader, the
# thick nodes, which nodes were inside the crown) is found once, in numpy.
def _relax_rounds(pos, parents, radii, weight, fixed, from_root, depth, crown, band, rounds, part_rounds, smooth,
                  stiff, cos_narrow, cos_wide, clearance, margin, decay, report=None):
    """Relax the thick wood in place (``weight`` 0..1 per node: how thick its segment is): every round
    each thick node moves toward the mean of its parent and children (weighted by their wood, r^2), so
    S-bends and lumps of short joints straighten, laterals turn into the branch angles, and two thick
    segments closer than ``clearance`` x their radii (away from the fork joining them: the path between
    the points longer than ``margin`` x the radii) are pushed apart, the thinner further. Nodes in
    ``fixed`` stay; a move that would take a node inside the crown (``crown``: occupancy, origin,
    inverse voxel size, bottom) out of it (above its bottom) is not made. Thin nodes then follow their
    thick parent, ``decay`` less at each step toward their tips. The last ``part_rounds`` rounds only
    part limbs. ``report(share of the rounds)`` after each round (it may cancel: at attraction 1000
    the rounds took 5.9 s)."""
    start, kids = _children(parents)
    lead = _leaders(start, kids, radii)
    thick = np.flatnonzero(weight[1:] > 0.0) + 1
    was_in = _inside_flags(pos, *crown)
    before = pos.copy()
    for r in range(rounds + part_rounds):
        delta = np.zeros(pos.shape)
        pushed = np.zeros(len(pos), np.bool_)
        if r < rounds:
            _smooth_thick(pos, parents, radii, weight, fixed, start, kids, lead, thick, smooth, stiff, delta)
            _turn_laterals(pos, parents, weight, fixed, start, kids, lead, smooth, cos_narrow, cos_wide, delta)
        ends = pos[parents[thick]]
        reach = clearance * radii[thick][:, None]
        lo, hi = np.minimum(pos[thick], ends) - reach, np.maximum(pos[thick], ends) + reach
        _part_thick(pos, parents, radii, thick, lo, hi, from_root, depth, clearance, margin, delta, pushed)
        _move_kept_inside(pos, fixed, delta, pushed, was_in, *crown, band)
        if report is not None:
            report((r + 1) / (rounds + part_rounds))
    _thin_follows(pos, parents, weight, fixed, before, was_in, *crown, decay)


def _children(parents):
    """CSR children, in node order: node i's are ``kids[start[i]:start[i + 1]]``."""
    kids = np.argsort(parents[1:], kind="stable") + 1
    start = np.zeros(len(parents) + 1, np.int64)
    np.cumsum(np.bincount(parents[1:], minlength=len(parents)), out=start[1:])
    return start, kids.astype(np.int64)


def _leaders(start, kids, radii):
    """Each node's leader: its thickest child (the first of equals); -1 for a tip."""
    counts = np.diff(start)
    order = np.lexsort((-radii[kids], np.repeat(np.arange(len(counts)), counts)))  # (a stable sort)
    lead = np.full(len(counts), -1, np.int64)
    forks = counts > 0
    lead[forks] = kids[order[start[:-1][forks]]]
    return lead


@numba.njit(cache=True, nogil=True)
def _inside_flags(pos, occupancy, origin, inv_voxel, crown_bottom):
    """Per node: below the crown's bottom or inside the crown."""
    flags = np.empty(pos.shape[0], np.bool_)
    for i in range(pos.shape[0]):
        flags[i] = _crown_ok(occupancy, origin, inv_voxel, crown_bottom, pos[i, 0], pos[i, 1], pos[i, 2])
    return flags


@numba.njit(cache=True, nogil=True)
def _smooth_thick(pos, parents, radii, weight, fixed, start, kids, lead, thick, smooth, stiff, delta):
    """Each thick node toward the wood-weighted (r^2) mean of its parent and children; and a leader
    carries on its parent's line (wood is stiff, so a stem bends in one arc, never in an S)."""
    for k in range(thick.shape[0]):
        i = thick[k]
        if fixed[i] or start[i + 1] == start[i]:
            continue
        p = parents[i]
        w = radii[i] * radii[i]
        tx, ty, tz = w * pos[p, 0], w * pos[p, 1], w * pos[p, 2]
        total = w
        for s in range(start[i], start[i + 1]):
            c = kids[s]
            wc = radii[c] * radii[c]
            tx += wc * pos[c, 0]
            ty += wc * pos[c, 1]
            tz += wc * pos[c, 2]
            total += wc
        f = smooth * weight[i]
        delta[i, 0] += f * (tx / total - pos[i, 0])
        delta[i, 1] += f * (ty / total - pos[i, 1])
        delta[i, 2] += f * (tz / total - pos[i, 2])
        if p == 0 or stiff <= 0.0 or lead[p] != i:
            continue
        g = parents[p]
        ux, uy, uz = pos[p, 0] - pos[g, 0], pos[p, 1] - pos[g, 1], pos[p, 2] - pos[g, 2]
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        if norm <= 0.0:
            continue
        length = math.sqrt((pos[i, 0] - pos[p, 0]) ** 2 + (pos[i, 1] - pos[p, 1]) ** 2 + (pos[i, 2] - pos[p, 2]) ** 2)
        f *= stiff
        delta[i, 0] += f * (pos[p, 0] + length * ux / norm - pos[i, 0])
        delta[i, 1] += f * (pos[p, 1] + length * uy / norm - pos[i, 1])
        delta[i, 2] += f * (pos[p, 2] + length * uz / norm - pos[i, 2])


@numba.njit(cache=True, nogil=True)
def _turn_laterals(pos, parents, weight, fixed, start, kids, lead, smooth, cos_narrow, cos_wide, delta):
    """Laterals (every child of a thick fork but its leader) leave their parent between the branch
    angles (cosines ``cos_wide`` .. ``cos_narrow``): each turns about its fork toward the nearer bound."""
    for f in range(1, parents.shape[0]):
        if start[f + 1] - start[f] < 2 or (weight[f] <= 0.0 and not fixed[f]):
            continue
        g = parents[f]
        ux, uy, uz = pos[f, 0] - pos[g, 0], pos[f, 1] - pos[g, 1], pos[f, 2] - pos[g, 2]
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        if norm <= 0.0:
            continue
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        for s in range(start[f], start[f + 1]):
            c = kids[s]
            if c == lead[f] or fixed[c]:
                continue
            vx, vy, vz = pos[c, 0] - pos[f, 0], pos[c, 1] - pos[f, 1], pos[c, 2] - pos[f, 2]
            length = math.sqrt(vx * vx + vy * vy + vz * vz)
            if length <= 0.0:
                continue
            cos = (ux * vx + uy * vy + uz * vz) / length
            if cos_wide <= cos <= cos_narrow:
                continue
            want = min(max(cos, cos_wide), cos_narrow)
            wx, wy, wz = vx / length - cos * ux, vy / length - cos * uy, vz / length - cos * uz
            side = math.sqrt(wx * wx + wy * wy + wz * wz)
            if side < 1e-9:
                continue
            sine = math.sqrt(1.0 - want * want)
            delta[c, 0] += smooth * (pos[f, 0] + length * (want * ux + sine * wx / side) - pos[c, 0])
            delta[c, 1] += smooth * (pos[f, 1] + length * (want * uy + sine * wy / side) - pos[c, 1])
            delta[c, 2] += smooth * (pos[f, 2] + length * (want * uz + sine * wz / side) - pos[c, 2])


@numba.njit(cache=True, nogil=True)
def _part_thick(pos, parents, radii, thick, lo, hi, from_root, depth, clearance, margin, delta, pushed):
    """Push apart every two thick segments closer than ``clearance`` x their radii away from the fork
    joining them (``lo``/``hi``: each segment's box, grown by its clearance), the thinner further."""
    nt = thick.shape[0]
    for u in range(nt):
        a = thick[u]
        pa = parents[a]
        la = from_root[a] - from_root[pa]
        if la <= 0.0:
            continue
        for v in range(u + 1, nt):
            b = thick[v]
            apart = False
            for c in range(3):
                if lo[u, c] > hi[v, c] + clearance * radii[a] or lo[v, c] > hi[u, c] + clearance * radii[b]:
                    apart = True
                    break
            if apart:
                continue
            pb = parents[b]
            lb = from_root[b] - from_root[pb]
            if lb <= 0.0:
                continue
            reach = radii[a] + radii[b]
            need = clearance * reach
            top = structure.lowest_common(a, b, parents, depth)
            worst, ws, wt, nx, ny, nz = _closest_approach(pos, a, pa, la, b, pb, lb, radii[a], need, margin * reach,
                                                          top, from_root)
            if ws < 0.0:
                continue
            push = need - worst
            share_a = radii[b] / reach  # the thinner moves further
            share_b = radii[a] / reach
            pushed[a] = pushed[pa] = pushed[b] = pushed[pb] = True
            for e in range(2):  # (both nodes, then both parents: the order the deltas add up in)
                node = a if e == 0 else pa
                f = ws if e == 0 else 1.0 - ws
                delta[node, 0] += push * share_a * f * nx
                delta[node, 1] += push * share_a * f * ny
                delta[node, 2] += push * share_a * f * nz
                node = b if e == 0 else pb
                f = wt if e == 0 else 1.0 - wt
                delta[node, 0] -= push * share_b * f * nx
                delta[node, 1] -= push * share_b * f * ny
                delta[node, 2] -= push * share_b * f * nz


@numba.njit(cache=True, nogil=True)
def _closest_approach(pos, a, pa, la, b, pb, lb, radius_a, need, far, top, from_root):
    """Where segment a (parent pa, length la) comes closest to segment b, closer than ``need``, at
    points whose path along the tree is longer than ``far``: (distance, s along a, t along b, unit
    normal from b to a); s is -1 when nowhere."""
    samples = min(max(int(la / (0.5 * radius_a)), 1), 8)
    worst, ws, wt = need, -1.0, -1.0
    nx, ny, nz = 0.0, 0.0, 0.0
    for j in range(samples + 1):
        s = j / samples
        arc = from_root[pa] + s * la
        px = pos[pa, 0] + s * (pos[a, 0] - pos[pa, 0])
        py = pos[pa, 1] + s * (pos[a, 1] - pos[pa, 1])
        pz = pos[pa, 2] + s * (pos[a, 2] - pos[pa, 2])
        t0, t1 = structure.far_along(a, b, top, arc, far, from_root, pb, lb)
        if t0 > t1:
            continue
        t = structure.closest_on_segment(px, py, pz, pos[pb, 0], pos[pb, 1], pos[pb, 2], pos[b, 0], pos[b, 1],
                                         pos[b, 2], t0, t1)
        dx = px - (pos[pb, 0] + t * (pos[b, 0] - pos[pb, 0]))
        dy = py - (pos[pb, 1] + t * (pos[b, 1] - pos[pb, 1]))
        dz = pz - (pos[pb, 2] + t * (pos[b, 2] - pos[pb, 2]))
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d < worst:
            worst, ws, wt = d, s, t
            if d > 1e-12:
                nx, ny, nz = dx / d, dy / d, dz / d
            else:  # crossing exactly: apart across both
                nx, ny, nz = _across(pos, a, pa, b, pb)
    return worst, ws, wt, nx, ny, nz


@numba.njit(cache=True, nogil=True)
def _across(pos, a, pa, b, pb):
    """A unit vector across both segments (their cross product; x when they are parallel)."""
    ux, uy, uz = pos[a, 0] - pos[pa, 0], pos[a, 1] - pos[pa, 1], pos[a, 2] - pos[pa, 2]
    vx, vy, vz = pos[b, 0] - pos[pb, 0], pos[b, 1] - pos[pb, 1], pos[b, 2] - pos[pb, 2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-12:
        nx, ny, nz, norm = 1.0, 0.0, 0.0, 1.0
    return nx / norm, ny / norm, nz / norm


@numba.njit(cache=True, nogil=True)
def _move_kept_inside(pos, fixed, delta, pushed, was_in, occupancy, origin, inv_voxel, crown_bottom, band):
    """Move every node that is not fixed by its delta, unless that takes it out of the crown it was in
    (limbs pushed apart may part out of the crown's lowest layer, ``band`` high, where they enter it)."""
    for i in range(1, pos.shape[0]):
        if fixed[i] or (delta[i, 0] == 0.0 and delta[i, 1] == 0.0 and delta[i, 2] == 0.0):
            continue
        x, y, z = pos[i, 0] + delta[i, 0], pos[i, 1] + delta[i, 1], pos[i, 2] + delta[i, 2]
        bottom = crown_bottom + band if pushed[i] else crown_bottom
        if was_in[i] and not _crown_ok(occupancy, origin, inv_voxel, bottom, x, y, z):
            continue
        pos[i, 0], pos[i, 1], pos[i, 2] = x, y, z


@numba.njit(cache=True, nogil=True)
def _thin_follows(pos, parents, weight, fixed, before, was_in, occupancy, origin, inv_voxel, crown_bottom, decay):
    """Thin wood follows its thick parent's move (since ``before``), ``decay`` less at each node toward
    the tips, and stays in the crown it was in. A parent after its child in ``parents`` (a node added at
    the end, like the raised trunk's stem) reads as not moved: with np.empty it read whatever the memory
    held (session 11: a NaN tree now and then, and trees that changed with the process's history)."""
    moved = np.zeros(pos.shape)
    for i in range(1, pos.shape[0]):
        p = parents[i]
        for a in range(3):
            moved[i, a] = pos[i, a] - before[i, a]
        if weight[i] > 0.0 or fixed[i]:
            continue
        x, y, z = pos[i, 0] + decay * moved[p, 0], pos[i, 1] + decay * moved[p, 1], pos[i, 2] + decay * moved[p, 2]
        if was_in[i] and not _crown_ok(occupancy, origin, inv_voxel, crown_bottom, x, y, z):
            continue
        for a in range(3):
            moved[i, a] += decay * moved[p, a]
        pos[i, 0], pos[i, 1], pos[i, 2] = x, y, z


@numba.njit(cache=True, nogil=True)
def _unhook(pos, parents, weight, fixed, cos_most, occupancy, origin, inv_voxel, crown_bottom):
    """A thick segment that turns back on the one it continues (more than acos(``cos_most``): a hairpin,
    a limb that runs out and comes back) grows from that segment's start instead, and so on down while
    the turn stays that sharp: the excursion is left as a side branch where it has other children, and
    the limb runs on straight; a bend with no other children moves onto the line between its neighbours
    instead (no stub is left). No new arm cuts out of the crown above its bottom. In place."""
    m = pos.shape[0]
    kids = np.empty(m, np.int64)
    for i in range(m):
        kids[i] = 0
    for i in range(1, m):
        kids[parents[i]] += 1
    for c in range(1, m):
        if weight[c] <= 0.0:
            continue
        for _ in range(8):
            p = parents[c]
            if p == 0 or fixed[p]:
                break
            g = parents[p]
            ux, uy, uz = pos[p, 0] - pos[g, 0], pos[p, 1] - pos[g, 1], pos[p, 2] - pos[g, 2]
            vx, vy, vz = pos[c, 0] - pos[p, 0], pos[c, 1] - pos[p, 1], pos[c, 2] - pos[p, 2]
            norm = math.sqrt((ux * ux + uy * uy + uz * uz) * (vx * vx + vy * vy + vz * vz))
            if norm <= 0.0 or ux * vx + uy * vy + uz * vz >= cos_most * norm:
                break
            if not _arm_ok(occupancy, origin, inv_voxel, crown_bottom, pos[g, 0], pos[g, 1], pos[g, 2], pos[c, 0],
                           pos[c, 1], pos[c, 2]):
                break
            if kids[p] == 1:
                for a in range(3):
                    pos[p, a] = 0.5 * (pos[g, a] + pos[c, a])
                break
            parents[c] = g
            kids[p] -= 1
            kids[g] += 1


def relax_wood(volume, positions, parents, rounds=RELAX_ROUNDS, report=None):
    """Relax the thick wood of a tree (``_relax_rounds``) with the radii the pipeline will give it (da
    Vinci with the growth-age taper and the automatic tip radius): returns new positions; the trunk,
    from the ground to its first fork, stays. ``report`` as ``_relax_rounds``'."""
    from ..pipeline import auto_tip_radius
    from ..radii import tapered_radii
    positions = np.ascontiguousarray(positions, np.float64).copy()
    parents = np.asarray(parents, np.int64).copy()
    skeleton = Skeleton(positions, parents.astype(np.int32))
    tips = len(skeleton.tips())
    radii = tapered_radii(skeleton, auto_tip_radius(volume, tips))
    share = radii / radii[0]
    weight = np.clip((share - _THIN_WOOD) / (_THICK_WOOD - _THIN_WOOD), 0.0, 1.0)
    fixed = np.zeros(len(positions), np.bool_)
    counts = skeleton.child_counts()
    start, index = skeleton.children()
    node = 0
    while True:  # the trunk, up to and with its first fork
        fixed[node] = True
        if counts[node] != 1:
            break
        node = int(index[start[node]])
    lo, hi = volume.occupied_bounds()
    # (limbs may part out of the crown's lowest layer, where they enter it)
    band = max(_EXIT_BAND * float((hi - lo).max()), 1.5 * volume.voxel_size)
    _unhook(positions, parents, weight, fixed, math.cos(math.radians(_HAIRPIN)), volume.occupancy, volume.origin,
            1.0 / volume.voxel_size, float(lo[2]))
    skeleton = Skeleton(positions, parents.astype(np.int32))
    from_root = structure.distance_from_root(skeleton)
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(lo[2]))
    _relax_rounds(positions, parents, radii, weight, fixed, from_root, skeleton.depth.astype(np.int64), crown,
                  float(band), int(rounds), _PART_ROUNDS, _SMOOTH, _STIFF, math.cos(math.radians(_BRANCH_ANGLES[0])),
                  math.cos(math.radians(_BRANCH_ANGLES[1])), _CLEARANCE, _FORK_MARGIN, _FOLLOW, report=report)
    _unhook(positions, parents, weight, fixed, math.cos(math.radians(_HAIRPIN)), volume.occupancy, volume.origin,
            1.0 / volume.voxel_size, float(lo[2]))
    return positions, parents.astype(np.int32)


# -- the stem's knees ------------------------------------------------------------------------------
def straighten_stem(volume, positions, parents):
    """Where the stem (the trunk and the leader it goes on in, ``structure.stem``) turns sharply above
    the trunk's first fork (more than ``_KNEE``), its nodes between two stem nodes W and U move onto the
    straight line W-U, chosen so the stem turns at most ``_KNEE_GOAL`` at W and at U (else as little as
    it can, below ``_KNEE``), the fewest nodes moved first; the wood hanging from a moved node follows it
    (``_FOLLOW`` less at each node toward the tips, as the relaxing's thin wood does). A line whose move
    leaves more of the tree out of the crown above its bottom (by more than a voxel's length), or runs a
    thick limb through another (``join_crossing_limbs``' test) or turns one back in a hairpin, is not
    taken (the next best is tried). Why: heavy particles that slide along a crown's curved bottom,
    under the funnel, run level and meet in a T; their trail is the leader, so the trunk ran out level
    under the crown and turned back up into it (the ellipsoid's 130 degree knee, the bunny's 87).
    Returns new positions (same parents).
    (numpy and a short Python loop over the stem's few knees; ``_thin_follows`` and ``_inside_flags``
    are the relaxing's kernels with its argument types, so nothing new compiles.)"""
    positions = np.ascontiguousarray(positions, np.float64).copy()
    parents = np.asarray(parents, np.int64)
    radii = _radii(volume, positions, parents)
    skeleton = Skeleton(positions, parents.astype(np.int32), radii)
    nodes = structure.stem(skeleton)
    forks = np.flatnonzero(skeleton.child_counts()[nodes] > 1)
    if len(forks) == 0:
        return positions
    fork = max(int(forks[0]), 1)
    outside = _outside_length(volume, positions, parents)
    hits = None  # (the thick limbs' crossings, counted only when a line is tried)
    k = fork
    while k < len(nodes) - 1:
        turns = _turns(positions[nodes])  # turns[j]: at nodes[j + 1]
        knees = np.flatnonzero(turns[k - 1:] > math.radians(_KNEE)) + k
        if len(knees) == 0:
            break
        k = int(knees[0]) + 1
        for w, u in _knee_lines(volume, positions[nodes], fork, int(knees[0])):
            trial = _stem_on_line(volume, positions, parents, nodes[w:u + 1])
            trial_outside = _outside_length(volume, trial, parents)
            if trial_outside > outside + volume.voxel_size or _hairpins(trial, parents, radii) > _hairpins(
                    positions, parents, radii):
                continue
            hits = _crossings(volume, positions, parents)[0] if hits is None else hits
            trial_hits = _crossings(volume, trial, parents)[0]
            if trial_hits <= hits:
                positions, outside, hits, k = trial, trial_outside, trial_hits, u + 1
                break
    return positions


def _hairpins(positions, parents, radii):
    """Thick segments (from ``_CROSS_THICK`` of the trunk's base radius) that turn back (more than 90
    degrees) on the segment they continue."""
    child = np.flatnonzero(parents > 0)
    up = parents[child]
    back = ((positions[up] - positions[parents[up]]) * (positions[child] - positions[up])).sum(1) < 0.0
    return int(np.count_nonzero(back & (radii[child] >= _CROSS_THICK * radii[0])))


def _turns(points):
    """Radians the path through ``points`` turns at each inner point."""
    seg = np.diff(points, axis=0)
    seg /= np.maximum(np.linalg.norm(seg, axis=1), 1e-12)[:, None]
    return np.arccos(np.clip((seg[1:] * seg[:-1]).sum(1), -1.0, 1.0))


def _angle(a, b):
    """Radians between vectors a and b."""
    return math.acos(min(max(float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-300), -1.0), 1.0))


def _knee_lines(volume, stem_points, fork, knee):
    """(w, u) pairs, best first (at most ``_KNEE_TRIES``): the stem's points w (from the trunk's first
    fork up to the knee) and u (above it) whose straight line, no longer than ``_KNEE_REACH`` of the
    crown's size, makes the stem turn below ``_KNEE`` at both its ends: first those within
    ``_KNEE_GOAL``, the fewest points between first, then the others, the least turn first."""
    lo, hi = volume.occupied_bounds()
    reach = _KNEE_REACH * float((hi - lo).max())
    p = stem_points
    ranked = []
    for w in range(fork, knee + 1):
        for u in range(knee + 1, len(p)):
            line = p[u] - p[w]
            if float(np.linalg.norm(line)) > reach:
                break
            if u - w < 2:
                continue
            turn = max(_angle(p[w] - p[w - 1], line), _angle(line, p[u + 1] - p[u]) if u + 1 < len(p) else 0.0)
            if turn < math.radians(_KNEE):
                good = turn <= math.radians(_KNEE_GOAL)
                ranked.append(((not good, u - w if good else turn, turn), (w, u)))
    ranked.sort()
    return [pair for _, pair in ranked[:_KNEE_TRIES]]


def _stem_on_line(volume, positions, parents, line_nodes):
    """A copy of ``positions`` with the inner ``line_nodes`` on the straight line between the first and
    the last (spaced as along their old path) and the wood hanging from them following."""
    path = positions[line_nodes]
    along = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))
    trial = positions.copy()
    trial[line_nodes[1:-1]] = path[0] + (along[1:-1] / along[-1])[:, None] * (path[-1] - path[0])
    moved = np.zeros(len(positions))
    moved[line_nodes[1:-1]] = 1.0
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(volume.occupied_bounds()[0][2]))
    _thin_follows(trial, parents, moved, np.zeros(len(positions), np.bool_), positions,
                  _inside_flags(positions, *crown), *crown, _FOLLOW)
    return trial


def _outside_length(volume, positions, parents, samples=8):
    """Length of the tree's segments out of the crown above its bottom (``samples`` points a segment)."""
    start, end = positions[parents[1:]], positions[1:]
    t = (np.arange(samples) + 0.5) / samples
    points = start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]
    out = ~_inside_or_below(volume, points.reshape(-1, 3)).reshape(-1, samples)
    return float((np.linalg.norm(end - start, axis=1) * out.mean(1)).sum())


def _inside_or_below(volume, points):
    """Per point: below the crown's bottom or inside the crown (``_crown_ok`` in numpy)."""
    ijk = np.floor((points - volume.origin) / volume.voxel_size).astype(np.int64)
    shape = np.array(volume.occupancy.shape)
    ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
    ijk = np.clip(ijk, 0, shape - 1)
    inside = ok & volume.occupancy[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    return inside | (points[:, 2] < volume.occupied_bounds()[0][2])


# -- wood just outside the crown's surface -----------------------------------------------------------
def nudge_inside(volume, positions, parents):
    """Every node above the trunk's first fork and off the stem that lies out of the crown above its
    bottom, but within ``_NUDGE_REACH`` voxels of it, moves to the centre of the nearest inside voxel; the
    wood hanging from it follows (``_FOLLOW`` less at each node toward the tips, as in ``straighten_stem``).
    First a segment whose two ends lie inside but whose middle cuts out of the crown (a chord across a
    hollow of its surface) gets a node where it cuts out, which then moves in. Why: the flow lays a node
    wherever a particle is when it has moved the branch length, and a particle sliding along a wall (held
    there by the trunk pull while the guide leads it sideways) lays its nodes a voxel or two beyond it, so
    limbs graze just outside the crown's surface; on the real meshes a third to two thirds of the 2-3 % of
    the branch length out of the crown lay within two voxels of it (the bunny's open bottom: chords).
    Thick nodes (``_CROSS_THICK`` of the trunk's base radius) move only when that runs no thick limb
    through another and turns none back in a hairpin; the stem keeps its line (``straighten_stem``'s).
    Returns (positions, parents), root first.
    (numpy: the few outside nodes look up a small box of voxels round them; the relaxing's two kernels
    with its argument types, so nothing new compiles.)"""
    positions, parents = _split_outside_chords(volume, np.ascontiguousarray(positions, np.float64),
                                               np.asarray(parents, np.int64))
    radii = _radii(volume, positions, parents)
    outside = ~_inside_or_below(volume, positions)
    outside[_trunk_nodes(parents)] = False
    outside[structure.stem(Skeleton(positions, parents.astype(np.int32), radii))] = False
    nodes, targets = _nearest_inside(volume, positions, np.flatnonzero(outside))
    thick = radii >= _CROSS_THICK * radii[0]
    for movers in (np.ones(len(nodes), bool), ~thick[nodes]):
        moved = _moved_to(volume, positions, parents, nodes[movers], targets[movers])
        if not thick[nodes[movers]].any() or (
                _hairpins(moved, parents, radii) <= _hairpins(positions, parents, radii)
                and _crossings(volume, moved, parents)[0] <= _crossings(volume, positions, parents)[0]):
            return moved, parents.astype(np.int32)
    return positions, parents.astype(np.int32)


def _split_outside_chords(volume, positions, parents, samples=8):
    """A node in the middle of every segment (off the trunk) whose ends lie inside the crown (or below
    its bottom) but whose middle cuts out of it, where its outside samples lie. Returns (positions,
    parents), root first."""
    ok = _inside_or_below(volume, positions)
    start, end = positions[parents[1:]], positions[1:]
    t = (np.arange(samples) + 0.5) / samples
    points = start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]
    out = ~_inside_or_below(volume, points.reshape(-1, 3)).reshape(-1, samples)
    child = np.arange(1, len(positions))
    cut = out.any(1) & ok[child] & ok[parents[child]]
    cut[_trunk_nodes(parents)[1:] - 1] = False
    if not cut.any():
        return positions, parents
    share = (out[cut] * t).sum(1) / out[cut].sum(1)  # (the middle of its outside samples)
    middles = start[cut] + share[:, None] * (end[cut] - start[cut])
    toward = np.concatenate((parents, parents[child[cut]]))
    toward[child[cut]] = len(positions) + np.arange(int(cut.sum()))
    order, new_parents = root_first(toward, 0)
    return np.concatenate((positions, middles))[order], new_parents.astype(np.int64)


def _nearest_inside(volume, positions, nodes):
    """(nodes, centres): those of ``nodes`` within ``_NUDGE_REACH`` voxels of an inside voxel, and the
    centre of the inside voxel nearest each."""
    if len(nodes) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    h = volume.voxel_size
    offsets = cube_offsets(_NUDGE_REACH)
    cells = np.floor((positions[nodes] - volume.origin) / h).astype(np.int64)[:, None, :] + offsets[None]
    shape = np.array(volume.occupancy.shape)
    clipped = np.clip(cells, 0, shape - 1)
    inside = np.all((cells >= 0) & (cells < shape), axis=2) & volume.occupancy[
        clipped[..., 0], clipped[..., 1], clipped[..., 2]]
    centres = volume.origin + (cells + 0.5) * h
    gap = np.where(inside, np.linalg.norm(centres - positions[nodes][:, None, :], axis=2), np.inf)
    best = np.argmin(gap, axis=1)
    near = np.isfinite(gap[np.arange(len(nodes)), best])
    return np.asarray(nodes, np.int64)[near], centres[np.arange(len(nodes)), best][near]


def _moved_to(volume, positions, parents, nodes, targets):
    """A copy of ``positions`` with ``nodes`` moved to ``targets`` and the wood hanging from them
    following."""
    moved = positions.copy()
    weight = np.zeros(len(positions))
    moved[nodes] = targets
    weight[nodes] = 1.0
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(volume.occupied_bounds()[0][2]))
    _thin_follows(moved, parents, weight, np.zeros(len(positions), np.bool_), positions,
                  _inside_flags(positions, *crown), *crown, _FOLLOW)
    return moved


def _trunk_nodes(parents):
    """The trunk's nodes, from the root up to and with its first fork."""
    counts = np.bincount(parents[1:], minlength=len(parents))
    nodes = [0]
    while counts[nodes[-1]] == 1:
        nodes.append(int(np.flatnonzero(parents == nodes[-1])[0]))
    return np.array(nodes)


# -- a trunk that forks under a crown it enters high up --------------------------------------------------
def raise_trunk_fork(volume, positions, parents, limb_angle, least):
    """Where the thick limbs leaving the trunk's first fork (from half the thickest one's radius) all run
    through the air above the crown's bottom before they enter the crown (a cow's belly high over its
    hooves), the trunk rises on to a new fork as high as lets each of them reach its way into the crown
    rising at most ``limb_angle`` off the vertical; their nodes below their entry move onto the straight
    line from the new fork to it (the wood hanging from them following), and the thinner limbs stay on the
    old fork, now a side fork of the trunk; when that is refused, thin limbs that left the raised ones below
    the new fork hang from the raised trunk at their height instead (the chair's wires to its legs, which
    rising with the limbs ran through the air). The fork raised is the
    first into two thick limbs (``_thick_fork``). Why: particles that leave the belly near the trunk's axis fall
    straight down and gather at the trunk's top below the hooves; their two or three thick trails rose side
    by side through the air between the legs and twined round each other. Kept only when it leaves less
    of the tree out of the crown above its bottom, runs no thick limb through another and turns none back
    in a hairpin, and only when the fork rises by ``least`` at least and that much less of the tree lies out
    of the crown (a raise that saves less turned the stem at the new fork for nothing: the column, the
    mushroom). Returns (positions, parents), root
    first. (numpy; once per tree, a few limbs.)"""
    parents = np.asarray(parents, np.int64)
    radii = _radii(volume, positions, parents)
    skeleton = Skeleton(positions, parents.astype(np.int32), radii)
    start, index = skeleton.children()
    fork, kids, limbs = _thick_fork(volume, positions, start, index, radii, structure.trunk_fork(skeleton)[0])
    if len(kids) < 2:
        return positions, parents.astype(np.int32)
    ways = [_way_in(volume, positions, start, index, radii, k) for k in limbs]
    if any(way is None for way in ways):
        return positions, parents.astype(np.int32)
    entries = positions[[way[-1] for way in ways]]
    off_axis = np.hypot(*(entries[:, :2] - positions[fork, :2]).T)
    height = float((entries[:, 2] - off_axis / math.tan(math.radians(limb_angle))).min())
    if height < positions[fork, 2] + least:
        return positions, parents.astype(np.int32)
    for hang in (False, True):  # (first as before: the side limbs ride up with the raised ones)
        trial = _raised(volume, positions, parents, radii, (start, index), fork, limbs, ways, height, least, hang)
        if trial is not None:
            return trial
    return positions, parents.astype(np.int32)


def _raised(volume, positions, parents, radii, children, fork, limbs, ways, height, least, hang):
    """``raise_trunk_fork``'s raised tree, or None when its checks refuse it. ``hang``: the raised trunk is a
    line of nodes and the thin limbs leaving the ways below the new fork hang from it; else it is one
    segment and they ride up with the limbs, their wood following."""
    top = np.array([[positions[fork, 0], positions[fork, 1], height]])
    stem = _stem_up(positions[fork], height, least / _RAISE_LEAST) if hang else top
    raised = np.concatenate((positions, stem))
    toward = np.append(parents, np.arange(len(positions) - 1, len(raised) - 1))
    toward[len(positions)] = fork
    toward[limbs] = len(raised) - 1
    if hang:
        _hang_sides_on_stem(positions, toward, *children, ways, fork, len(positions), stem)
    moved = np.zeros(len(raised))
    for way in ways:  # (the way's nodes before its entry onto the line from the new fork to the entry)
        along = np.cumsum(np.linalg.norm(np.diff(np.concatenate((top, raised[way])), axis=0), axis=1))
        raised[way[:-1]] = top + (along[:-1] / along[-1])[:, None] * (raised[way[-1]] - top)
        moved[way[:-1]] = 1.0
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(volume.occupied_bounds()[0][2]))
    before = np.concatenate((positions, stem))
    _thin_follows(raised, toward, moved, np.zeros(len(raised), np.bool_), before, _inside_flags(before, *crown),
                  *crown, _FOLLOW)
    order, new_parents = root_first(toward, 0)
    raised, new_parents = raised[order], new_parents.astype(np.int64)
    if _outside_length(volume, raised, new_parents) > _outside_length(volume, positions, parents) - least or \
            _hairpins(raised, new_parents, _radii(volume, raised, new_parents)) > _hairpins(positions, parents, radii) \
            or _crossings(volume, raised, new_parents)[0] > _crossings(volume, positions, parents)[0]:
        return None
    return raised, new_parents.astype(np.int32)


def _stem_up(base, height, step):
    """The raised trunk's new nodes straight up from ``base`` to ``height``, about ``step`` apart (the last
    is the new fork)."""
    count = max(1, int(round((height - base[2]) / step)))
    stem = np.repeat(base[None, :], count, axis=0)
    stem[:, 2] = base[2] + (height - base[2]) * np.arange(1, count + 1) / count
    return stem


def _hang_sides_on_stem(positions, toward, start, index, ways, fork, first, stem):
    """The side limbs leaving the raised limbs' ways below the new fork (thin wires to a chair's legs) hang
    from the raised trunk instead (``toward`` changed in place: from the stem's node, or the old fork,
    nearest in height to where they left), so they keep their place and do not rise with the limbs."""
    heights = np.concatenate(([positions[fork, 2]], stem[:, 2]))
    nodes = np.concatenate(([fork], first + np.arange(len(stem))))
    low = np.concatenate([np.asarray(way[:-1], np.int64) for way in ways])
    low = low[positions[low, 2] < stem[-1, 2]]
    counts = start[low + 1] - start[low]
    # (every child of those nodes: its place in ``index`` is its parent's start plus its rank among them)
    rank = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    kids = index[np.repeat(start[low], counts) + rank]
    sides = ~np.isin(kids, np.concatenate([np.asarray(way, np.int64) for way in ways]))
    left_at = positions[np.repeat(low, counts)[sides], 2]
    toward[kids[sides]] = nodes[np.argmin(np.abs(heights[None, :] - left_at[:, None]), axis=1)]


def _thick_fork(volume, positions, start, index, radii, fork):
    """The trunk's first fork into two thick limbs (from ``_RAISE_THICK`` of the thickest one's radius), up
    the thickest child from ``fork`` through the forks that only send thin limbs aside, as long as it runs
    out of the crown: (the fork, its children, its thick children). Why: on the chair the trunk's first
    fork sent one wire to a leg, and 8 cm higher the stem forked into two thick limbs that rose side by
    side through the air to the seat (twin stems); that second fork is the one to raise."""
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(volume.occupied_bounds()[0][2]))
    while True:
        kids = index[start[fork]:start[fork + 1]].astype(np.int64)
        if len(kids) == 0:
            return fork, kids, kids
        limbs = kids[radii[kids] >= _RAISE_THICK * radii[kids].max()]
        lead = np.ascontiguousarray(positions[limbs[:1]])
        if len(limbs) > 1 or (lead[0, 2] >= crown[3] and _inside_flags(lead, *crown)[0]):
            return fork, kids, limbs
        fork = int(limbs[0])


def _way_in(volume, positions, start, index, radii, node):
    """The nodes from ``node`` up its thickest children to the first inside the crown above its bottom
    (the last), or None when it runs out first or enters it below the crown's bottom or right away."""
    way = [int(node)]
    bottom = float(volume.occupied_bounds()[0][2])
    crown = (volume.occupancy, volume.origin, 1.0 / volume.voxel_size, bottom)

    def inside(k):  # the relaxing's own inside test (VoxelGrid.contains is not in this step's warm-up)
        return positions[k, 2] >= bottom and _inside_flags(np.ascontiguousarray(positions[k:k + 1]), *crown)[0]

    while not inside(way[-1]):
        kids = index[start[way[-1]]:start[way[-1] + 1]]
        if len(kids) == 0 or len(way) > _RAISE_MOST_NODES:
            return None
        way.append(int(kids[np.argmax(radii[kids])]))
    return way if len(way) > 1 else None


# -- wires that fall from an underside through the air ---------------------------------------------
def gather_drops(volume, positions, parents, limb_angle, step, most=_DROP_TRIES):
    """Where trails leave the crown through an underside above its bottom (Suzanne's head over its chin,
    a cow's belly over its legs) and fall through the air in wires side by side (2-7 of them, each
    with a broom of trails at its top), they gather: the trails reach a few joints under the exits in
    a small tree of Y joints, the closest two first, each joint under its two arms so they rise at most
    ``limb_angle`` off the vertical and no lower than a branch length (``step``) above the wood the
    wires hung from, and one straight limb rises from that wood to each last joint. The wires' nodes
    go (those in the air and those below the crown's bottom that carried nothing else); the wood above
    them keeps its place. First all the wires at once, then each group of wires hanging from one node,
    the longest first; a change is kept only when it leaves at least ``_DROP_LEAST`` branch lengths less
    of the tree out of the crown above its bottom, runs no thick limb through another and turns none back
    in a hairpin; at most ``most`` tries. Why: on the real meshes these wires were most of the 1-2.4 % of
    the branch length out of the crown. Returns (positions, parents), root first.
    (numpy and a short Python loop over the few wires and their ends; no kernel.)"""
    positions = np.ascontiguousarray(positions, np.float64)
    parents = np.asarray(parents, np.int64)
    refused = set()
    for _ in range(most):
        drops = _air_drops(volume, positions, parents)
        tries = ([("all",) + tuple(np.concatenate(part) for part in zip(*[d[1:] for d in drops]))]
                 if len(drops) > 1 else []) + [d for d in drops if len(d[3]) > 1]
        tries = [d for d in tries if d[0] not in refused]
        if not tries:
            break
        key, bases, gone, ends = tries[0]
        trial = _gathered(volume, positions, parents, bases, gone, ends, _slope(limb_angle), step)
        if trial is not None and _drop_kept(volume, positions, parents, *trial, _DROP_LEAST * step):
            positions, parents = trial
            refused.discard("all")
        else:
            refused.add(key)
    return positions, parents.astype(np.int32)


def _air_drops(volume, positions, parents):
    """The groups of wood that fall through the air from an underside, longest first: (key, per end the
    node its group hangs from, the group's nodes, the nodes inside the crown it leads up to: its ends).
    A group's nodes are those out of the crown above its bottom (off the trunk) and those below the
    crown's bottom that carry nothing else (the wires' way on down, to where they join other wood); only
    groups that hold no tip (a twig ending in the air)."""
    air = ~_inside_or_below(volume, positions)
    trunk = np.zeros(len(positions), bool)
    trunk[_trunk_nodes(parents)] = True
    air &= ~trunk
    below = (positions[:, 2] < volume.occupied_bounds()[0][2]) & ~trunk
    child = np.arange(1, len(positions))
    counts = np.bincount(parents[1:], minlength=len(positions))
    gone = air.copy()  # the wires' nodes: the air, then the wood below that carries only them
    while True:
        kept_kids = np.bincount(parents[child][~gone[child]], minlength=len(positions))
        more = below & ~gone & (counts > 0) & (kept_kids == 0)
        if not more.any():
            break
        gone |= more
    lowest = np.arange(len(positions))  # each node's lowest ancestor among the wires (pointer doubling)
    up = np.where(gone & gone[np.maximum(parents, 0)], np.maximum(parents, 0), lowest)
    for _ in range(int(np.ceil(np.log2(max(len(positions), 2)))) + 1):
        up = up[up]
    hang = np.where(gone, parents[up], -1)  # the node each wire's group hangs from
    drops = []
    for base in np.unique(hang[hang >= 0]):
        group = np.flatnonzero(hang == base)
        ends = child[(hang[parents[child]] == base) & ~gone[child]]
        if (counts[group] == 0).any() or not air[group].any():
            continue
        length = float(np.linalg.norm(positions[group] - positions[parents[group]], axis=1).sum())
        key = tuple(np.round(positions[base], 9).tolist())
        drops.append((length, key, np.full(len(ends), base), group, ends))
    drops.sort(key=lambda d: -d[0])
    return [d[1:] for d in drops]


def _gathered(volume, positions, parents, bases, gone, ends, slope, step):
    """(positions, parents) with the ``gone`` nodes removed and the ``ends`` joined pairwise, the
    closest two first, each joint under its arms at ``slope`` and a ``step`` at least above the
    ``bases`` (per end: the node it hung from) of both; a joint that would stand lower is not made.
    Each last joint (or end left alone) hangs on a straight line (nodes ``step`` apart at most) from
    the base of its heaviest end. None when nothing joined or a line would run flatter than ``slope``."""
    radii = _radii(volume, positions, parents)
    points = [p for p in positions[ends]]
    weights = [float(w) for w in radii[ends] ** 2]
    ids = [int(e) for e in ends]
    hung = [int(b) for b in bases]  # each cluster's base: its heaviest end's
    heaviest = list(weights)
    toward = np.append(parents.copy(), np.empty(0, np.int64))
    made = []  # new nodes' positions, their ids from len(positions) on
    blocked = set()  # pairs whose joint would stand too low
    while True:
        alive = [k for k in range(len(ids)) if ids[k] >= 0]
        near = np.array([points[k] for k in alive])
        gaps = np.linalg.norm(near[:, None] - near[None], axis=2)
        for a in range(len(alive)):
            gaps[a, a] = np.inf
            for b in range(len(alive)):
                if (ids[alive[a]], ids[alive[b]]) in blocked:
                    gaps[a, b] = np.inf
        if not np.isfinite(gaps).any():
            break
        a, b = divmod(int(np.argmin(gaps)), len(alive))
        i, j = alive[a], alive[b]
        xy = (weights[i] * points[i][:2] + weights[j] * points[j][:2]) / (weights[i] + weights[j])
        z = min(points[k][2] - slope * float(np.hypot(*(points[k][:2] - xy))) for k in (i, j))
        if z < max(positions[hung[i], 2], positions[hung[j], 2]) + step:
            blocked |= {(ids[i], ids[j]), (ids[j], ids[i])}
            continue
        index = len(positions) + len(made)
        made.append(np.array([xy[0], xy[1], z]))
        toward = np.append(toward, -1)
        toward[[ids[i], ids[j]]] = index
        if heaviest[j] > heaviest[i]:
            hung[i], heaviest[i] = hung[j], heaviest[j]
        points[i], weights[i], ids[i] = made[-1], weights[i] + weights[j], index
        ids[j] = -1
    if not made:
        return None
    for k in range(len(ids)):
        if ids[k] < 0:
            continue
        base = hung[k]
        if points[k][2] - positions[base, 2] < slope * float(np.hypot(*(points[k][:2] - positions[base, :2]))):
            return None  # (a limb flatter than the limb angle: the table's trunk forked in a T to its legs)
        rise = float(np.linalg.norm(points[k] - positions[base]))
        pieces = max(1, int(np.ceil(rise / step)))
        first = len(positions) + len(made)
        made.extend(positions[base] + (t / pieces) * (points[k] - positions[base]) for t in range(1, pieces))
        toward = np.append(toward, np.append(base, np.arange(first, first + pieces - 2))[:pieces - 1])
        toward[ids[k]] = first + pieces - 2 if pieces > 1 else base
    toward[gone] = -1
    order, new_parents = root_first(toward, 0)
    return np.concatenate([positions, np.array(made).reshape(-1, 3)])[order], new_parents.astype(np.int64)


def _drop_kept(volume, positions, parents, trial, trial_parents, least):
    """Whether a gathered drop leaves at least ``least`` less of the tree out of the crown above its
    bottom, the stem turning no more sharply than before (or ``_KNEE``) once straightened and no thick
    limb swinging round further than before (or ``_DROP_SWING``: the cow at seed 7 twined, 19 -> 160
    degrees), no node forking into more limbs
    than any did before (or ``_MOST_FORK_CHILDREN``: ends left
    alone each hang on a line of their own, which made the cow's fork a 7-limb whorl), and no more thick
    limbs through each other nor turned back in a hairpin."""
    if _outside_length(volume, trial, trial_parents) > _outside_length(volume, positions, parents) - least:
        return False
    most_kids = max(int(np.bincount(parents[1:]).max()), _MOST_FORK_CHILDREN)
    if int(np.bincount(trial_parents[1:]).max()) > most_kids:
        return False
    if _hairpins(trial, trial_parents, _radii(volume, trial, trial_parents)) > _hairpins(
            positions, parents, _radii(volume, positions, parents)):
        return False
    if _crossings(volume, trial, trial_parents)[0] > _crossings(volume, positions, parents)[0]:
        return False
    # (the stem as ``straighten_stem``, next, will leave it)
    after = Skeleton(straighten_stem(volume, trial, trial_parents), trial_parents.astype(np.int32),
                     _radii(volume, trial, trial_parents))
    before = Skeleton(straighten_stem(volume, positions, parents), parents.astype(np.int32),
                      _radii(volume, positions, parents))
    return structure.stem_kink(after) <= max(structure.stem_kink(before), _KNEE) and structure.limb_swing(
        after) <= max(structure.limb_swing(before), _DROP_SWING)


# -- a whorl at the trunk's top ----------------------------------------------------------------------
def split_trunk_whorl(volume, positions, parents):
    """Where more than ``_MOST_FORK_CHILDREN`` limbs leave the trunk's first fork (a whorl), the two whose
    first segments point most alike join first in a new joint on their way (``_WHORL_SPLIT`` of the
    shorter one's length out along their mean direction), and so on until the fork has
    ``_MOST_FORK_CHILDREN``: the trunk splits in a few limbs that fork again, as a tree's do. Why: the
    relaxing's unhooking grafts a hairpinned limb onto the joint below it; when that joint is the trunk's
    fork, a stub a centimetre above it that the tidying could not merge (it would have made the fork a
    whorl) left 4-5 limbs leaving from one point (the cow at seeds 0, 1, 5, 7). A joint that would leave
    more of the tree out of the crown above its bottom is not made.
    Returns (positions, parents), root first. (numpy; once per tree, a few limbs.)"""
    parents = np.asarray(parents, np.int64)
    fork, count = structure.trunk_fork(Skeleton(positions, parents.astype(np.int32)))
    if count <= _MOST_FORK_CHILDREN:
        return positions, parents.astype(np.int32)
    toward = parents.copy()
    points = [positions]
    kids = [int(k) for k in np.flatnonzero(parents == fork)]
    new = len(positions)
    while len(kids) > _MOST_FORK_CHILDREN:
        ends = np.concatenate(points)[kids] - positions[fork]
        lengths = np.linalg.norm(ends, axis=1)
        dirs = ends / np.maximum(lengths, 1e-12)[:, None]
        alike = dirs @ dirs.T
        np.fill_diagonal(alike, -np.inf)
        i, j = divmod(int(np.argmax(alike)), len(kids))
        mean = dirs[i] + dirs[j]
        mean /= max(float(np.linalg.norm(mean)), 1e-12)
        joint = positions[fork] + _WHORL_SPLIT * min(lengths[i], lengths[j]) * mean
        points.append(joint[None])
        toward = np.append(toward, fork)
        toward[[kids[i], kids[j]]] = new
        kids = [k for n, k in enumerate(kids) if n not in (i, j)] + [new]
        new += 1
    order, new_parents = root_first(toward, 0)
    split = np.concatenate(points)[order]
    if _outside_length(volume, split, new_parents) > _outside_length(volume, positions, parents) + volume.voxel_size:
        return positions, parents.astype(np.int32)
    return split, new_parents


# -- thick limbs that still run through each other -------------------------------------------------
def join_crossing_limbs(volume, positions, parents, most=_CROSS_JOINS, report=None):
    """Where two thick limbs still run through each other after relaxing (the flow laid two heavy
    trails through one place without merging them, or two siblings leaving one joint touch further
    out), the thinner one joins the thicker there: its part above the meeting grows from the thicker
    limb's nearest node, and its part below, left without tips, goes. So the two limbs become one up
    to the meeting and fork there, as two particles would have merged. One join at a time (each
    changes the radii below it), lowest first, kept only when fewer samples run through another limb
    after it; at most ``most`` tries, each reported to ``report(share of the tries)`` (which may cancel).
    Returns (positions, parents), root first.
    (numpy and a short Python loop: it runs once per tree, on a handful of meetings; no kernel.)"""
    positions = np.ascontiguousarray(positions, np.float64)
    parents = np.asarray(parents, np.int64).copy()
    hits, pairs = _crossings(volume, positions, parents)
    refused = set()
    for tries in range(most):
        if report is not None:
            report(tries / most)
        pair = next((p for p in pairs if _key(positions, p) not in refused), None)
        if pair is None:
            break
        for joined in _joins(positions, parents, _radii(volume, positions, parents), *pair):
            new_hits, new_pairs = _crossings(volume, *joined)
            if new_hits < hits:
                (positions, parents), hits, pairs = joined, new_hits, new_pairs
                break
        else:
            refused.add(_key(positions, pair))
    return positions, parents.astype(np.int32)


def _key(positions, pair):
    """A meeting by where its two nodes are (indices change with every join)."""
    return tuple(np.round(positions[list(pair)], 9).ravel().tolist())


def _radii(volume, positions, parents):
    """The radii the pipeline will give the tree (da Vinci with the growth-age taper, automatic tips)."""
    from ..pipeline import auto_tip_radius
    from ..radii import tapered_radii
    skeleton = Skeleton(positions, parents.astype(np.int32))
    return tapered_radii(skeleton, auto_tip_radius(volume, len(skeleton.tips())))


def _crossings(volume, positions, parents):
    """(samples of thick segments that run through another's tube, [(a, b) meetings lowest first])."""
    radii = _radii(volume, positions, parents)
    depth = Skeleton(positions, parents.astype(np.int32)).depth.astype(np.int64)
    return _thick_meetings(positions, parents, radii, depth)


def _thick_meetings(positions, parents, radii, depth):
    """(hits, meetings): the samples (8-32 a segment, about an eighth of the trunk's radius apart) of thick
    segments that lie in another thick
    segment's tube away from the fork joining them (as ``structure.limb_through_limb`` measures), and
    the (a, b) segment pairs (child nodes) they are on, lowest first."""
    thick = np.flatnonzero(radii >= _CROSS_THICK * radii[0])
    thick = thick[thick > 0]
    if len(thick) < 2:
        return 0, []
    lengths = np.linalg.norm(positions[1:] - positions[parents[1:]], axis=1)
    from_root = np.zeros(len(parents))
    for level in _levels(parents, depth):  # (root first, a level at a time)
        from_root[level] = from_root[parents[level]] + lengths[level - 1]
    start, end, r = positions[parents[thick]], positions[thick], radii[thick]
    lo = np.minimum(start, end) - r[:, None]
    hi = np.maximum(start, end) + r[:, None]
    u, v = np.nonzero(np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2))
    keep = u != v
    u, v = u[keep], v[keep]
    if len(u) == 0:
        return 0, []
    a, b = thick[u], thick[v]
    top = _common_ancestors(a, b, parents, depth)
    reach = radii[a] + radii[b]
    pb = parents[b]
    lb = np.maximum(from_root[b] - from_root[pb], 1e-12)
    seg = positions[b] - positions[pb]
    far = _CROSS_MARGIN * reach
    longest = float(np.linalg.norm(end - start, axis=1).max())
    # (an eighth of the trunk's radius apart: at a quarter, a short graze between two segments that
    # ``structure.limb_through_limb`` counts fell between the samples: teapot seed 1, lollipop seed 1)
    samples = int(np.clip(np.ceil(longest / (0.125 * radii[0])), 8, 32))
    lowest = np.full(len(a), np.inf)
    sampled = np.zeros((len(thick), samples), np.bool_)  # (a sample counts once, however many tubes)
    for k in range(samples):
        s = (k + 0.5) / samples
        point = positions[parents[a]] + s * (positions[a] - positions[parents[a]])
        arc = from_root[parents[a]] + s * (from_root[a] - from_root[parents[a]])
        t0 = np.where(top == a, (arc + far - from_root[pb]) / lb,
                      np.where(top == b, 0.0, (2.0 * from_root[top] + far - arc - from_root[pb]) / lb))
        t1 = np.where(top == b, (arc - far - from_root[pb]) / lb, 1.0)
        t0, t1 = np.maximum(t0, 0.0), np.minimum(t1, 1.0)
        t = ((point - positions[pb]) * seg).sum(1) / np.maximum((seg * seg).sum(1), 1e-300)
        t = np.clip(t, t0, np.maximum(t0, t1))
        gap = np.linalg.norm(positions[pb] + t[:, None] * seg - point, axis=1)
        hit = (t0 <= t1) & (gap < _CROSS_OVERLAP * reach)
        lowest = np.where(hit, np.minimum(lowest, arc), lowest)
        sampled[u[hit], k] = True
    met = np.flatnonzero(np.isfinite(lowest))
    met = met[np.argsort(lowest[met], kind="stable")]
    return int(sampled.sum()), [(int(a[h]), int(b[h])) for h in met]


def _levels(parents, depth):
    """Node indices grouped by depth, root first (the root itself left out)."""
    order = np.argsort(depth, kind="stable")
    bounds = np.searchsorted(depth[order], np.arange(1, depth.max() + 2))
    return [order[bounds[d]:bounds[d + 1]] for d in range(len(bounds) - 1)]


def _common_ancestors(a, b, parents, depth):
    """The lowest common ancestor of every pair a[k], b[k] (numpy, a level at a time)."""
    x, y = a.copy(), b.copy()
    while True:
        deeper = depth[x] > depth[y]
        if not deeper.any():
            break
        x[deeper] = parents[x[deeper]]
    while True:
        deeper = depth[y] > depth[x]
        if not deeper.any():
            break
        y[deeper] = parents[y[deeper]]
    while True:
        differ = x != y
        if not differ.any():
            return x
        x[differ] = parents[x[differ]]
        y[differ] = parents[y[differ]]


def _joins(positions, parents, radii, a, b):
    """The ways segments a and b (child nodes) can join, the thinner onto the thicker first: the mover
    grows from the other's nearer end and its old way down, left without tips, goes. Yields
    (positions, parents), root first; none that would make a loop."""
    for mover, other in ((a, b), (b, a)) if radii[a] <= radii[b] else ((b, a), (a, b)):
        ends = [e for e in (parents[other], other) if e != mover and not _below(mover, e, parents)]
        if not ends:
            continue
        onto = min(ends, key=lambda e: float(((positions[e] - positions[mover]) ** 2).sum()))
        toward = parents.copy()
        old = toward[mover]
        toward[mover] = onto
        counts = np.bincount(toward[1:], minlength=len(toward))
        while old > 0 and counts[old] == 0:  # (the old way down, now without tips)
            up = toward[old]
            toward[old] = -1
            counts[up] -= 1
            old = up
        order, new_parents = root_first(toward, 0)
        yield positions[order].copy(), new_parents.astype(np.int64)


def _below(node, other, parents):
    """``other`` lies in ``node``'s subtree (``other`` itself included)."""
    while other >= 0:
        if other == node:
            return True
        other = parents[other]
    return False


# -- initial positions ---------------------------------------------------------------------
def _depth_below_surface(volume) -> np.ndarray:
    """Erosion steps (up to a few) until each inside cell falls off: 0 at the surface."""
    occ = volume.occupancy.copy()
    depth = np.zeros(occ.shape, np.int32)
    for _ in range(max(2, volume.resolution // 16)):
        inner = occ.copy()
        for axis in range(3):
            for shift in (1, -1):
                inner &= np.roll(occ, shift, axis=axis)
        depth += inner
        occ = inner
        if not occ.any():
            break
    return depth


def density_function(volume, name):
    """The weight function for ``volume.sample(..., density=...)`` (None for uniform)."""
    if name == "uniform":
        return None
    if name == "surface":
        depth = _depth_below_surface(volume)

        def weights(points):
            ijk = np.floor((points - volume.origin) / volume.voxel_size).astype(np.int64)
            ijk = np.clip(ijk, 0, np.array(volume.shape) - 1)
            return 1.0 / (1.0 + depth[ijk[:, 0], ijk[:, 1], ijk[:, 2]]) ** 3
        return weights
    lo, hi = volume.occupied_bounds()
    span = max(hi[2] - lo[2], 1e-12)
    if name == "top":
        return lambda points: 0.02 + ((points[:, 2] - lo[2]) / span) ** 2
    if name == "bottom":
        return lambda points: 0.02 + ((hi[2] - points[:, 2]) / span) ** 2
    raise TreeGrowthError(f"density must be one of {', '.join(DENSITIES)}, not {name!r}")


def start_points(volume, count, rng, density, even=True):
    """``count`` particles' starting points. Uniform density and ``even``: spread out over the crown, each
    the candidate farthest from those kept so far (``_spread_out``, from ``_START_CANDIDATES`` random points a
    particle), in random order. Why: purely random points left clumps and gaps, and a gap in the crown's
    skin no tip ever reached (the ellipsoid's and the cube's outer cells were 28-33 % empty: fill
    0.88-0.92). (One point in each of as many equal blocks also filled the skin, but a block the skin cut
    small got a particle as surely as a whole one: the crown's bottom beside the trunk's top got more of
    them, and their short trails joined the trunk's fork as thin level arms.) A crown of more particles
    than ``_SPREAD_MOST`` gets the blocks, which cost no pass over every candidate per particle.
    Otherwise at random, weighted by the density."""
    if density != "uniform" or not even or count < 2:
        return volume.sample(count, rng, density=density_function(volume, density))
    candidates = volume.sample(count * _START_CANDIDATES, rng)
    if count > _SPREAD_MOST:
        return _one_per_block(volume, candidates, count, rng)
    return candidates[rng.permutation(_spread_out(candidates, count))]


@numba.njit(cache=True, nogil=True)
def _spread_out(points, count):
    """Indices of ``count`` of ``points``: the first, then each time the one farthest from all taken
    (farthest-point sampling; the points are random, so the first is any)."""
    m = points.shape[0]
    gap = np.empty(m)
    for i in range(m):
        gap[i] = np.inf
    taken = np.empty(count, np.int64)
    pick = 0
    for c in range(count):
        taken[c] = pick
        x, y, z = points[pick, 0], points[pick, 1], points[pick, 2]
        widest, farthest = -1.0, 0
        for i in range(m):
            d = (points[i, 0] - x) ** 2 + (points[i, 1] - y) ** 2 + (points[i, 2] - z) ** 2
            if d < gap[i]:
                gap[i] = d
            if gap[i] > widest:
                widest, farthest = gap[i], i
        pick = farthest
    return taken


def _one_per_block(volume, candidates, count, rng):
    """One of ``candidates`` in each of ``count`` blocks of the crown about as big as its volume shared
    among them (the blocks kept at random when the crown's skin makes more; topped up at random when it
    makes fewer)."""
    side = (volume.volume / count) ** (1.0 / 3.0)
    blocks = np.floor((candidates - volume.origin) / side).astype(np.int64)
    across = blocks.max(axis=0) + 1
    _, first = np.unique(np.ravel_multi_index(blocks.T, across), return_index=True)
    if len(first) >= count:
        return candidates[rng.choice(first, size=count, replace=False)]
    rest = np.setdiff1d(np.arange(len(candidates)), first)
    return candidates[rng.permutation(np.concatenate((first, rng.choice(rest, size=count - len(first),
                                                                          replace=False))))]


# -- entry points ----------------------------------------------------------------------------
def _physical(volume, p: Params):
    """The constants as the simulation uses them: scaled to the crown when asked."""
    lo, hi = volume.occupied_bounds()
    if not p.scale_to_crown:
        return p, 1.0
    s = float(max(hi - lo)) / REFERENCE_CROWN
    # x -> s*x with time unchanged: accelerations scale by s, the 1/distance attraction by 1/s
    return replace(p, combine_distance=p.combine_distance * s, min_branch_length=p.min_branch_length * s,
                   gravity=p.gravity * s, attraction=p.attraction * s * s,
                   attraction_range=p.attraction_range * s,
                   trunk_length=p.trunk_length), REFERENCE_MASS / p.particle_count


def _slope(degrees):
    """1 / tan(degrees): the rise per run of a line that far off the vertical (0 at 90 degrees)."""
    return 1.0 / math.tan(math.radians(degrees)) if degrees < 90.0 else 0.0


def _funnel_floor(volume, guide, seeds, axis, floor, ground, slope):
    """The trunk's top, lowered where the crown's particles leave it far out (a ring's underside) so
    the funnel passes under those exits: the exit the median crown voxel leaves by (each voxel leaves
    by the exit the guide leads it to) then lies on or above the funnel, and the limbs rise to it at
    the limb angle instead of running out level under the crown. Exits few voxels lead to (a cow's
    hooves) do not move it. At most down to ``_LOWEST_TOP`` of the way from the ground to the crown's
    bottom."""
    count = exit_catchment(guide, seeds)
    ijk = np.argwhere((count > 0) & (guide == 0))
    if len(ijk) == 0:
        return floor
    weight = count[ijk[:, 0], ijk[:, 1], ijk[:, 2]].astype(float)
    centres = volume.origin + (ijk + 0.5) * volume.voxel_size
    reach = centres[:, 2] - slope * np.hypot(centres[:, 0] - axis[0], centres[:, 1] - axis[1])
    order = np.argsort(reach)
    median = reach[order][np.searchsorted(np.cumsum(weight[order]), 0.5 * weight.sum())]
    lowest = ground + _LOWEST_TOP * (volume.occupied_bounds()[0][2] - ground)
    return float(min(floor, max(median, lowest)))


def simulate(volume, params: Params, rng, progress=None) -> tuple[Skeleton, dict]:
    """Grow the tree and report how the flow went (iterations, merges, masses, trunk top)."""
    if volume.is_empty():
        raise TreeGrowthError("the crown volume is empty: nothing to grow into")
    q, particle_mass = _physical(volume, params)
    ground, root = common.ground_and_root(volume, params.trunk_length)
    lo, hi = volume.occupied_bounds()
    size = float((hi - lo).max())
    # The trunk top sits below the crown by a share of the lift, but never further below it than
    # the crown is tall: a tiny crown high up still gathers just under itself.
    gap = min(max(lo[2] - ground, 0.0), float((hi - lo).max()))
    floor = lo[2] - (1.0 - params.trunk_top) * gap
    start = start_points(volume, params.particle_count, rng, params.density, params.even_start)
    if params.exit_radius > 0.0:
        band = max(_EXIT_BAND * size, 1.5 * volume.voxel_size)
        # (reported meanwhile: at detail 512 the two ran 26 s without a word, Esc unheard)
        seeds = common.while_reporting(progress, exit_seeds, volume, root[:2], params.exit_radius * size, band)
        guide = common.while_reporting(progress, exit_guide, volume.occupancy, seeds)
        if params.stay_inside and params.limb_angle < 90.0:
            # (on a coarse copy of the crown: the median exit is a coarse measure, and the full grid's
            # catchment took longer than the flow itself)
            coarse = volume.downsample(_FUNNEL_RESOLUTION) if volume.resolution > _FUNNEL_RESOLUTION else volume
            coarse_seeds = exit_seeds(coarse, root[:2], params.exit_radius * size,
                                      max(_EXIT_BAND * size, 1.5 * coarse.voxel_size))
            floor = _funnel_floor(coarse, exit_guide(coarse.occupancy, coarse_seeds), coarse_seeds, root[:2], floor,
                                  ground, _slope(params.limb_angle))
    else:
        guide = np.full((1, 1, 1), -1, np.int32)
    node_pos, toward, top, iterations, merges, final_mass = simulate_flow(
        start, float(particle_mass), int(q.max_iterations), float(q.combine_distance), float(q.attraction),
        float(q.time_step), float(q.gravity), float(q.min_branch_length), float(q.branch_attraction),
        float(q.damping), float(q.trunk_pull), root[:2].astype(np.float64), float(floor), bool(q.rising),
        float(q.attraction_range),
        crown=(volume.occupancy, volume.origin, 1.0 / volume.voxel_size, float(lo[2]), guide)
        if params.stay_inside else None,
        pairwise_top=params.clean_fork,
        progress=Progress(None if progress is None else (lambda share: progress(_FLOW_SHARE * share))),
        tube=_TUBE * float(max(hi - lo)) if params.thick_merge else 0.0, join_trails=params.join_trails,
        cone_slope=_slope(params.limb_angle),
        joint_tan=math.tan(math.radians(params.joint_angle)) if params.joint_angle < 90.0 else 0.0,
        park_radius=q.combine_distance if params.clean_fork else 0.0, lowest=ground + 0.5 * (floor - ground))
    if params.clean_fork:
        _straighten_trunk(node_pos, toward, top, ground)
    trunk_top = node_pos[top].copy()
    step = max(q.min_branch_length, (trunk_top[2] - ground) / MAX_TRUNK_SEGMENTS)
    node_pos, toward, root_index = _add_trunk(node_pos, toward, top, ground, step)
    order, parents = root_first(toward, root_index)
    if len(order) != len(node_pos):
        raise RuntimeError("particle trails did not join into one tree")  # a bug, not bad input
    positions = node_pos[order]
    if params.tidy_joints:
        positions, parents = tidy_joints(positions, parents, 0.5 * q.min_branch_length,
                                         volume if params.stay_inside else None)
    if params.relax_limbs:
        # (reported, so Esc is heard: at extreme settings the relaxing and the joins took seconds after
        # the flow had reported its end)
        after = Progress(progress)
        after(_FLOW_SHARE)
        relaxing = 0.5 * (1.0 - _FLOW_SHARE)  # the relaxing's share of the bar, then the joins'
        positions, parents = relax_wood(volume, positions, parents,
                                        report=lambda share: after(_FLOW_SHARE + relaxing * share))
        after(0.5 * (1.0 + _FLOW_SHARE))
        if params.clean_fork:
            positions, parents = split_trunk_whorl(volume, positions, parents)
        if params.tidy_joints:  # (joints the relaxing brought together)
            positions, parents = tidy_joints(positions, parents, _RETIDY * q.min_branch_length,
                                             volume if params.stay_inside else None)
        positions, parents = join_crossing_limbs(
            volume, positions, parents,
            report=lambda share: after(0.5 * (1.0 + _FLOW_SHARE) + 0.5 * (1.0 - _FLOW_SHARE) * share))
        if params.stay_inside and params.clean_fork:
            positions, parents = raise_trunk_fork(volume, positions, parents, min(params.limb_angle, 89.0),
                                                  _RAISE_LEAST * q.min_branch_length)
            positions, parents = gather_drops(volume, positions, parents, min(params.limb_angle, 89.0),
                                              q.min_branch_length)
        # (after the joins, which may re-link the stem's wood, and so it makes no crossing of its own)
        positions = straighten_stem(volume, positions, parents)
        if params.stay_inside:
            positions, parents = nudge_inside(volume, positions, parents)
    Progress(progress).done()
    skeleton = Skeleton(positions, parents)
    stats = dict(iterations=int(iterations), merges=int(merges), particles=params.particle_count,
                 initial_mass=float(particle_mass * params.particle_count), final_mass=float(final_mass),
                 trunk_top=trunk_top, ground=ground)
    return skeleton, stats


def grow(volume, params: Params, rng, progress=None) -> Skeleton:
    return simulate(volume, params, rng, progress=progress)[0]
