"""Structure guards on crowns no generator was tuned on (tests/novel_crowns.py: the shapes of
`benchmarks/gallery.py --crowns novel`), each generator at its defaults, seeds 0 and 1, at the
gallery's voxel detail.

Each test asserts what holds today, so a change that breaks a tree on a new kind of crown fails
here even when the tuned crowns still pass. Known defects (scout5's report, /work/coord/msg_scout5.md
during session 5) are left out of the strict asserts and kept under a floor instead, with the
measured value in a comment, so that a fix can tighten them.
"""
import functools

import pytest

from novel_crowns import NAMES, novel_crown
from tree_growth.core import structure
from tree_growth.core.pipeline import grow_tree

GENERATORS = ("space_colonization", "fractal", "particle_flow")
SEEDS = (0, 1)
RESOLUTION = 96  # the gallery's: the measures below were read at this detail


@functools.lru_cache(maxsize=None)
def _crown(name):
    return novel_crown(name, RESOLUTION)


@functools.lru_cache(maxsize=None)
def _measures(name, generator, seed):
    volume = _crown(name)
    skeleton, _ = grow_tree(volume, generator, seed)
    return structure.measure(volume, skeleton)


def _cases(generators, crowns):
    return [(c, g, s) for g in generators for c in crowns for s in SEEDS]


def test_the_crowns_are_what_they_say():
    """Disconnected where it should be, hollow where it should be, on the ground where it should be."""
    blobs, shell, ground = _crown("blobs"), _crown("shell"), _crown("ground")
    assert blobs.contains([[0.9, 0, 1.5 + 0.9], [-0.9, 0, 1.5 + 0.6]]).all()
    assert not blobs.contains([[0.0, 0, 1.5 + 0.75]]).any()  # the gap between the blobs
    assert not shell.contains([[0.0, 0, 1.5 + 1.5]]).any()  # the hollow middle
    assert shell.contains([[0.0, 0, 1.5 + 2.85]]).all()
    assert ground.occupied_bounds()[0][2] <= 0.0 < ground.occupied_bounds()[0][2] + 2 * ground.voxel_size
    for name in NAMES:
        lo, hi = _crown(name).occupied_bounds()
        assert 2.0 < float((hi - lo).max()) < 3.2, name


# -- no die-out: the crown is filled -----------------------------------------------------------
@pytest.mark.parametrize("crown,generator,seed", _cases(("space_colonization", "particle_flow"), NAMES))
def test_no_die_out(crown, generator, seed):
    assert _measures(crown, generator, seed)["crown_fill"] >= 0.85


@pytest.mark.parametrize("crown,generator,seed",
                         _cases(("fractal",), NAMES))
def test_fractal_no_die_out(crown, generator, seed):
    # the dumbbell was 0.64 at seed 0 (one lobe bare) before frac5's ring forks. The star's lower
    # points and the leaning capsule's foot are too thin for low limbs (0.74 / 0.80); since sc6's
    # pockets each empty pocket grows a small crown from a limb off the trunk (0.88 / 0.90)
    floor = {"star": 0.86, "leaning": 0.87}.get(crown, 0.88)
    assert _measures(crown, generator, seed)["crown_fill"] >= floor


# -- the branches stay in the crown ------------------------------------------------------------
# (particle flow's shell and arch were left out until pf9's nudge_inside: limbs grazing the shell's
# walls and a limb through the arch's middle, 0.92-0.93 / 0.95-0.99 at seeds 0-3; 0.98 / 0.99-1.0 since)
@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES))
def test_inside_the_crown(crown, generator, seed):
    assert _measures(crown, generator, seed)["inside_fraction"] >= 0.96


# -- no thick limb through another -------------------------------------------------------------
THROUGH_CLEAN = ("mushroom", "heart", "dome", "leaning", "ground")


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, THROUGH_CLEAN)
                         + _cases(("space_colonization", "fractal"), ("wall", "arch", "star", "blobs"))
                         + _cases(("space_colonization", "fractal"), ("dumbbell", "shell"))
                         + _cases(("particle_flow",), ("blobs", "dumbbell", "wall", "arch", "star", "shell")))
def test_no_limb_through_limb(crown, generator, seed):
    # the two blobs had 0.04-0.16 in both space colonization and the fractal (a pair of limbs per blob)
    # before frac5's ring forks; particle flow's star (0.034 at seed 1), arch (0.006 at seed 0), wall
    # (0.009 at seed 0) and shell (0.019 / 0.005) before pf6's joining of crossing limbs; space
    # colonization's dumbbell (0.017-0.073) and shell (0.078 at seed 0) before sc6's thin-bridge fork
    assert _measures(crown, generator, seed)["limb_through_limb"] == 0.0


# -- the trunk tapers ------------------------------------------------------------------------
@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, [n for n in NAMES if n != "ground"]))
def test_trunk_tapers(crown, generator, seed):
    assert _measures(crown, generator, seed)["trunk_taper"] >= 1.02  # particle flow's shell: 1.029


# -- a crown resting on the ground -------------------------------------------------------------
@pytest.mark.parametrize("generator", GENERATORS)
def test_a_crown_on_the_ground_grows_from_the_ground_at_any_detail(generator):
    # its bottom cell's lower corner lands on z = 0 or a rounding below it depending on the detail;
    # below it once put the ground (and the tree's foot) a whole trunk length under the floor
    for resolution in (64, 96, 128):
        skeleton, _ = grow_tree(novel_crown("ground", resolution), generator, 0)
        assert abs(skeleton.positions[:, 2].min()) < 0.05, resolution


# -- the second set (session 6, tests/novel_crowns.py NAMES2: `gallery.py --crowns novel2`) ----------
# Floors from scout6's measures (seeds 0-3, res 96, /work/coord/msg_scout6.md); known defects keep a
# floor under what they measure, so a fix can tighten them and a regression fails.
from novel_crowns import NAMES2  # noqa: E402

FILL_FLOOR2 = {
    # (the floating puffs: 0.61-0.64 in space colonization and the fractal before sc6's reach_parts,
    # 0.90 / 0.97 since; the generic floor holds them)
    ("space_colonization", "cube"): 0.83,    # 0.86-0.87: the cube's corners
    ("fractal", "hoop"): 0.65,               # 0.68-0.75: a thin ring
    ("fractal", "hand"): 0.67,               # 0.70-0.78: one finger grows, the others stay bare
    ("particle_flow", "cube"): 0.64,         # 0.67-0.69: the lower third is empty
    # a plain 2.4 m ball (0.4 m for tiny and sunk): 0.77-0.81, the 3 m ellipsoid 0.90
    ("particle_flow", "offset"): 0.74, ("particle_flow", "tiny"): 0.74, ("particle_flow", "sunk"): 0.74,
}


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES2))
def test_second_set_no_die_out(crown, generator, seed):
    assert _measures(crown, generator, seed)["crown_fill"] >= FILL_FLOOR2.get((generator, crown), 0.85)


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES2))
def test_second_set_inside_the_crown(crown, generator, seed):
    # particle flow's hoop and floating puffs read 0.95-0.97 (arms between the parts) under a 0.93 floor
    # until pf9's nudge_inside moved the wood grazing their surface in (0.964-0.983 at seeds 0-3)
    assert _measures(crown, generator, seed)["inside_fraction"] >= 0.96


#: known crossings, with a ceiling above what they measure. (Particle flow's lollipop, twin stems up the
#: stick: 0.072 at seed 2, 0 after pf6's join_crossing_limbs, 0.0068 at seed 1 after its exits change, 0
#: since pf9's join_crossing_limbs samples as finely as the measure)
THROUGH_KNOWN2 = {}


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES2))
def test_second_set_no_limb_through_limb(crown, generator, seed):
    # also 0 on seeds 0-1 but not on 2-3: space colonization's banana (0.006 at 3), particle flow's
    # tipcone (0.009 at 2); particle flow's sunk bonsai (0.018 at seed 1) is 0 since join_crossing_limbs
    assert _measures(crown, generator, seed)["limb_through_limb"] <= THROUGH_KNOWN2.get((generator, crown), 0.0)


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES2))
def test_second_set_trunk_tapers(crown, generator, seed):
    assert _measures(crown, generator, seed)["trunk_taper"] >= 1.02  # particle flow's cube: 1.04


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_small_or_moved_crown_gets_a_trunk_of_its_own_size_under_it(generator):
    # the bonsai crown 0.15 m up stands on the ground; the same modelled at the origin (half below
    # z = 0) gets the automatic trunk, a third of its size, not a 1 m pole; the moved one stands under itself
    tiny, sunk, moved = _crown("tiny"), _crown("sunk"), _crown("offset")
    assert abs(grow_tree(tiny, generator, 0)[0].positions[:, 2].min()) < 1e-9
    lo, hi = sunk.occupied_bounds()
    foot = grow_tree(sunk, generator, 0)[0].positions[0]
    assert foot[2] == pytest.approx(lo[2] - float((hi - lo).max()) / 3.0, abs=1e-6)
    root = grow_tree(moved, generator, 0)[0].positions[0]
    assert root[:2] == pytest.approx(moved.center_of_mass()[:2], abs=0.1)  # (a 2.4 m ball 0.7, 2.5 m over)


# -- the third set (session 7, tests/novel_crowns.py NAMES3: `gallery.py --crowns novel3`) ----------
# Only what holds today on seeds 0-3 (scout7, res 96, /work/coord/msg_scout7.md); the known defects are
# left out by name (not kept under a floor), with what they measure, so that they do not pass as good.
import numpy as np  # noqa: E402

from novel_crowns import FARAWAY, NAMES3  # noqa: E402
from tree_growth.core.pipeline import check_not_near_empty, GrowRequest  # noqa: E402
from tree_growth.core.volume import VoxelGrid  # noqa: E402

FILL_FLOOR3 = {"space_colonization": 0.95, "fractal": 0.88, "particle_flow": 0.85}  # measured 0.99 / 0.90 / 0.88
#: known defects (reported to their owner): the fractal's parasol cap (0.64-0.96, a limb lying in
#: the thin cap) and vase (0.78-0.87, limbs on two or three sides of the wall). (Particle flow's
#: 0.2 m and 30 m balls read 0.78-0.85 until crown_fill's blocks followed the crown, not the grid:
#: 0.90-0.94 since, and they are held here.)
FILL_KNOWN3 = {("fractal", "parasol"), ("fractal", "vase")}
#: the helix's eleven balls are separate (0.84-0.90 inside for all three: the limbs between them run
#: in the air). (Particle flow's vase read 0.90-0.91, its limbs grazing the thin wall, until pf9's
#: nudge_inside: 0.98 since)
INSIDE_KNOWN3 = {(g, "helix") for g in GENERATORS}
#: the fractal's helix: one limb zig-zags ball to ball (0.010 / 0.009 at seeds 0 / 3)
# (frac7b: the fractal's parasol read 0.034 / 0.074 at seeds 1-2 once the pockets filled its cap: their
# wood thickened two limbs that ran side by side into each other; guarded again since that rule)
THROUGH_KNOWN3 = {("fractal", "helix")}


@functools.lru_cache(maxsize=None)
def _grown(name, generator, seed):
    volume = _crown(name)
    return volume, grow_tree(volume, generator, seed)[0]


def _cases3(skip=()):
    return [c for c in _cases(GENERATORS, NAMES3) if (c[1], c[0]) not in skip]


@pytest.mark.parametrize("crown,generator,seed", _cases3(FILL_KNOWN3))
def test_third_set_no_die_out(crown, generator, seed):
    assert _measures(crown, generator, seed)["crown_fill"] >= FILL_FLOOR3[generator]


@pytest.mark.parametrize("crown,generator,seed", _cases3(INSIDE_KNOWN3))
def test_third_set_inside_the_crown(crown, generator, seed):
    assert _measures(crown, generator, seed)["inside_fraction"] >= 0.96  # measured 0.97 (PF's tilted torus)


@pytest.mark.parametrize("crown,generator,seed", _cases3(THROUGH_KNOWN3))
def test_third_set_no_limb_through_limb(crown, generator, seed):
    assert _measures(crown, generator, seed)["limb_through_limb"] == 0.0


@pytest.mark.parametrize("crown,generator,seed", _cases3())
def test_third_set_trunk_tapers_and_nothing_is_refused(crown, generator, seed):
    assert _measures(crown, generator, seed)["trunk_taper"] >= 1.02  # measured 1.03 (PF's huge crown)
    volume, skeleton = _grown(crown, generator, seed)
    check_not_near_empty(GrowRequest.build(generator=generator, seed=seed), volume, skeleton)


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_crown_far_from_the_origin_grows_the_same_tree_moved(generator):
    # 2.4 km out: the same grid moved back to the origin grows node for node the same tree
    far = _crown("faraway")
    near = VoxelGrid(far.occupancy, far.origin - np.array([FARAWAY[0], FARAWAY[1], 0.0]), far.voxel_size)
    a, b = grow_tree(far, generator, 0)[0], grow_tree(near, generator, 0)[0]
    assert len(a) == len(b) and np.array_equal(a.parents, b.parents)
    assert np.abs(a.positions - [FARAWAY[0], FARAWAY[1], 0.0] - b.positions).max() < 1e-6


@pytest.mark.parametrize("generator", GENERATORS)
def test_the_same_crown_at_a_fifteenth_or_ten_times_the_size_grows_the_same_tree_scaled(generator):
    # a 0.2 m and a 30 m ball (lifted in proportion) grow the 3 m ball's tree, scaled: nothing in
    # the defaults is in absolute metres that the automatic sizes do not follow
    far = _crown("faraway")
    ball = VoxelGrid(far.occupancy, far.origin - np.array([FARAWAY[0], FARAWAY[1], 0.0]), far.voxel_size)
    base = grow_tree(ball, generator, 1)[0]
    for k in (1 / 15, 10.0):
        scaled = grow_tree(VoxelGrid(ball.occupancy, ball.origin * k, ball.voxel_size * k), generator, 1)[0]
        assert len(scaled) == len(base) and np.array_equal(scaled.parents, base.parents), k
        assert np.abs(scaled.positions / k - base.positions).max() < 1e-6, k
        assert scaled.radii / k == pytest.approx(base.radii, rel=1e-6), k


@pytest.mark.parametrize("generator", GENERATORS)
def test_the_smallest_and_largest_crowns_stand_on_the_ground_under_themselves(generator):
    for name in ("mini", "huge"):
        volume, skeleton = _grown(name, generator, 0)
        lo, hi = volume.occupied_bounds()
        assert skeleton.positions[0][2] == 0.0 and skeleton.positions[:, 2].min() >= -1e-9, name
        assert np.hypot(*skeleton.positions[0][:2]) < 0.05 * float((hi - lo).max()), name
        assert skeleton.positions[:, 2].max() > lo[2] + 0.8 * (hi[2] - lo[2]), name  # it grows up the crown


def test_the_third_set_crowns_are_what_they_say():
    mini, huge, far = _crown("mini"), _crown("huge"), _crown("faraway")
    for volume, size in ((mini, 0.2), (huge, 30.0), (far, 3.0)):
        lo, hi = volume.occupied_bounds()
        assert float((hi - lo).max()) == pytest.approx(size, rel=0.05)
    assert np.hypot(*far.center_of_mass()[:2]) > 2900.0
    helix = _crown("helix")
    assert not helix.contains([[0.0, 0.0, 1.5 + 1.3]]).any()  # its axis is empty
    vase = _crown("vase")
    assert not vase.contains([[0.0, 0.0, 1.5 + 1.5]]).any() and vase.contains([[0.0, 0.0, 1.5 + 0.1]]).all()
    parasol = _crown("parasol")
    assert parasol.contains([[0.0, 0.0, 1.5 + 1.0]]).all() and not parasol.contains([[0.15, 0.0, 1.5 + 1.0]]).any()


# -- the fourth set (session 8, tests/novel_crowns.py NAMES4: `gallery.py --crowns novel4`) ---------
# What holds on seeds 0-3 (scout8, res 96, /work/coord/audit8.md); known defects are left out by name,
# with what they measure, and reported to their owners (msg_*8_from_scout.md).
from novel_crowns import NAMES4  # noqa: E402


@functools.lru_cache(maxsize=None)
def _grown4(name, generator, seed):
    """(volume, skeleton, measures) of one fourth-set tree, grown once for every test below."""
    volume = _crown(name)
    skeleton = grow_tree(volume, generator, seed)[0]
    measures = structure.measure(volume, skeleton)
    measures["fine_fill"] = structure.crown_fill(volume, skeleton, resolution=48)
    measures["trunk_lean"] = structure.trunk_lean(skeleton)
    return volume, skeleton, measures


def _cases4(skip=()):
    return [c for c in _cases(GENERATORS, NAMES4) if (c[1], c[0]) not in skip]


#: crown_fill (blocks of 1/24) floors; measured min over seeds 0-3: 0.99 / 0.63 / 0.92. The fractal's
#: four mushrooms leave one or two caps bare at seeds 2-3 (0.63 / 0.75; 0.91 at seeds 0-1, held here)
FILL_FLOOR4 = {"space_colonization": 0.95, "fractal": 0.88, "particle_flow": 0.88}
FILL_KNOWN4 = set()
#: a finer fill (blocks of 1/48, a node within ~0.12 m): catches a part left empty that the coarse
#: measure rounds away. Floors about 0.1 under the least measured on seeds 0-1 (space colonization's
#: tunnel 0.76, the fractal's bowl 0.59, particle flow's tunnel 0.54: sparse, not empty). Without
#: its pockets the fractal's bowl reads 0.72 / 0.42; without reach_parts space colonization's stacked
#: pads 0.50 (coarse): both fail here
FINE_FLOOR4 = {"space_colonization": 0.66, "fractal": 0.50, "particle_flow": 0.45}
#: particle flow's limbs run round the spiral ramp's empty core (0.95-0.966 at seeds 0-3). (The
#: upside-down bowl 0.908-0.917, the tilted disc 0.94-0.95 and the mushrooms 0.945-0.963, limbs grazing
#: their surfaces, read 0.965-0.986 since pf9's nudge_inside; the cascade 0.972 at seed 3)
INSIDE_KNOWN4 = {("particle_flow", "ramp")}
#: thick limbs through each other at seeds 0-1: the fractal's stacked pads (0.057 at seed 0; 0.062 at 2)
#: and L (0.008 at seed 1), space colonization's L (0.018 at seed 1). Held at 0 here but not at seeds
#: 2-3: the fractal's mushrooms (0.014 / 0.083), space colonization's tilted disc (0.014 at 2), bowl (0.003 at 2)
THROUGH_KNOWN4 = {("fractal", "tiers"), ("fractal", "ell"), ("space_colonization", "ell")}
#: (the cascade's trunk, laid along the ground to its hanging foot by space colonization and the
#: fractal (lean 66 deg), now rises into the crown: none known)
LEAN_KNOWN4 = set()
#: particle flow's cascade: 1.01-1.02
TAPER_KNOWN4 = {("particle_flow", "cascade")}
#: particle flow's tilted disc: a trunk that hardly tapers, 1.0194 / 1.0201 at seeds 3 / 1 on main 738dcc1 and
#: 1.0200 at seed 1 once pf9's nudge moved a few twigs (the age taper follows every path's length)
TAPER_FLOOR4 = {("particle_flow", "disc"): 1.015}


@pytest.mark.parametrize("crown,generator,seed", _cases4(FILL_KNOWN4))
def test_fourth_set_no_die_out(crown, generator, seed):
    measures = _grown4(crown, generator, seed)[2]
    assert measures["crown_fill"] >= FILL_FLOOR4[generator]
    assert measures["fine_fill"] >= FINE_FLOOR4[generator]


@pytest.mark.parametrize("crown,generator,seed", _cases4(INSIDE_KNOWN4))
def test_fourth_set_inside_the_crown(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["inside_fraction"] >= 0.96  # measured 0.966 (PF's cascade s1)


@pytest.mark.parametrize("crown,generator,seed", _cases4(THROUGH_KNOWN4))
def test_fourth_set_no_limb_through_limb(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["limb_through_limb"] == 0.0


@pytest.mark.parametrize("crown,generator,seed", _cases4(LEAN_KNOWN4 | TAPER_KNOWN4))
def test_fourth_set_trunk_stands_and_tapers(crown, generator, seed):
    measures = _grown4(crown, generator, seed)[2]
    assert measures["trunk_taper"] >= TAPER_FLOOR4.get((generator, crown), 1.02)  # measured 1.04 (the bowl)
    assert measures["trunk_lean"] <= 10.0   # measured 0 except the cascade's


@pytest.mark.parametrize("crown,generator,seed", _cases4())
def test_fourth_set_nothing_is_refused_and_the_tree_reaches_the_top(crown, generator, seed):
    volume, skeleton, _ = _grown4(crown, generator, seed)
    check_not_near_empty(GrowRequest.build(generator=generator, seed=seed), volume, skeleton)
    lo, hi = volume.occupied_bounds()
    assert skeleton.positions[:, 2].max() > lo[2] + 0.85 * (hi[2] - lo[2])


def test_the_fourth_set_crowns_are_what_they_say():
    bowl, tunnel, tiers, cascade = _crown("bowl"), _crown("tunnel"), _crown("tiers"), _crown("cascade")
    assert not bowl.contains([[0.0, 0.0, 1.5 + 0.6]]).any() and bowl.contains([[0.0, 0.0, 1.5 + 1.35]]).all()
    assert not tunnel.contains([[0.0, y, 1.5 + 1.6] for y in (-1.2, 0.0, 1.2)]).any()  # open end to end
    assert tiers.contains([[0.0, 0.0, 1.5 + z] for z in (0.2, 1.0, 1.85)]).all()
    assert not tiers.contains([[0.0, 0.0, 1.5 + z] for z in (0.6, 1.45)]).any()  # air between the pads
    lo, hi = cascade.occupied_bounds()
    assert lo[2] < 0.3 and cascade.contains([[1.2, 0.0, 0.5]]).all() and not cascade.contains([[0.0, 0.0, 0.5]]).any()
    for name in NAMES4:
        lo, hi = _crown(name).occupied_bounds()
        assert 2.4 < float((hi - lo).max()) < 3.3, name


# -- bare parts (session 9, structure.largest_bare_part): a part of the crown no branch comes near ----
# What holds on seeds 0-1 at res 96 (parts9, /work/coord/msg_parts9.md). A bare handle or ear reads
# 0.003-0.01 (share of the crown's cells), a filled crown 0-0.001; particle flow leaves small pockets
# near the crown's skin (up to 0.0048: the bolt's, the crescent's, the hourglass's). Known defects are
# left out by name with what they measure (reported to their owners, msg_*_from_parts.md).
from novel_crowns import NAMES5  # noqa: E402

BARE_CEILING = {"space_colonization": 0.002, "fractal": 0.005, "particle_flow": 0.005}
#: since the narrow-part pass (sessions 10-11) every fractal and particle-flow crown of these sets is
#: reached but the fractal's vase wall (0.024 / 0.009 at seeds 0-1) and a mushroom's cap (0.0034 / 0.0049:
#: under the ceiling, at its edge). Session 9 also listed the hand's fingertip, the dumbbell's neck, the
#: bolt's lowest stroke, the ramp, the tilted disc's rim, the spire's top, the bowl, particle flow's vase
#: wall and space colonization's bolt tip: all under their ceilings now (pertree, session 11)
BARE_KNOWN = {("fractal", "vase"), ("fractal", "mushrooms")}


@pytest.mark.parametrize("crown,generator,seed",
                         [c for c in _cases(GENERATORS, NAMES + NAMES2 + NAMES3) if (c[1], c[0]) not in BARE_KNOWN])
def test_no_part_of_the_crown_is_left_bare(crown, generator, seed):
    assert _measures(crown, generator, seed)["largest_bare_part"] <= BARE_CEILING[generator]


@pytest.mark.parametrize("crown,generator,seed", _cases4(BARE_KNOWN))
def test_fourth_set_no_part_is_left_bare(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["largest_bare_part"] <= BARE_CEILING[generator]


#: the fifth set's narrow parts (a kettle's handle, spout and knob, a mouse's ears, a table's legs) must
#: get branches: a bare handle reads 0.005-0.011 (so does the teapot's), a bare table leg 0.023. The
#: fractal's kettle handle and table leg and space colonization's table leg, known bare until session 10,
#: are reached by the narrow-part pass (at most 0.0011 at seeds 0-1)
NARROW_KNOWN5 = set()


@pytest.mark.parametrize("crown,generator,seed", [c for c in _cases(GENERATORS, NAMES5)
                                                   if (c[1], c[0]) not in NARROW_KNOWN5])
def test_fifth_set_narrow_parts_get_branches(crown, generator, seed):
    volume, skeleton, measures = _grown4(crown, generator, seed)
    assert measures["largest_bare_part"] <= BARE_CEILING[generator]
    assert measures["crown_fill"] >= 0.88
    check_not_near_empty(GrowRequest.build(generator=generator, seed=seed), volume, skeleton)


@pytest.mark.parametrize("crown,generator,seed", _cases(GENERATORS, NAMES5))
def test_fifth_set_inside_the_crown(crown, generator, seed):
    # read on seeds 0-3 (audit10): 0.98-1.00 everywhere; the least is particle flow's table (0.983-0.986:
    # the limbs that run from the trunk out to the legs cross a little air under the top) and kettle (0.99)
    assert _grown4(crown, generator, seed)[2]["inside_fraction"] >= 0.96


def test_the_fifth_set_crowns_are_what_they_say():
    kettle, mouse, table = _crown("kettle"), _crown("mouse"), _crown("table")
    lo, hi = mouse.occupied_bounds()
    assert 2.8 < float((hi - lo).max()) < 3.1
    assert mouse.contains([[1.3, 0.0, 1.5 + 1.6], [-1.3, 0.0, 1.5 + 1.6]]).all()  # the ears
    assert not mouse.contains([[1.3, 0.2, 1.5 + 1.6]]).any()  # 0.16 m thin
    assert table.contains([[1.3, 0.6, 1.5 + 0.1], [-1.3, -0.6, 1.5 + 0.6], [0.0, 0.0, 1.5 + 1.4]]).all()
    assert not table.contains([[0.0, 0.0, 1.5 + 0.6], [1.0, 0.6, 1.5 + 0.6]]).any()  # air between the legs
    lo, hi = kettle.occupied_bounds()
    assert 2.8 < float((hi - lo).max()) < 3.1
    # the handle's ring stands clear of the body, with air inside it; the spout's tip and the knob
    assert kettle.contains([[-1.35, 0.0, 1.5 + 0.65], [1.4, 0.0, 1.5 + 1.1], [0.0, 0.0, 1.5 + 1.3]]).all()
    assert not kettle.contains([[-1.2, 0.0, 1.5 + 0.65], [1.3, 0.0, 1.5 + 0.5]]).any()


# -- the sixth set (session 10, tests/novel_crowns.py NAMES6: `gallery.py --crowns novel6`) ---------
from scipy import ndimage  # noqa: E402

from novel_crowns import NAMES6  # noqa: E402


def test_the_sixth_set_crowns_are_what_they_say():
    for name in NAMES6:
        assert ndimage.label(_crown(name).occupancy)[1] == 1, name  # one connected part: each crown is one piece an artist models
        lo, hi = _crown(name).occupied_bounds()
        assert 2.8 < float((hi - lo).max()) < 3.2, name
        assert abs(lo[2] - 1.5) < 0.06, name  # every crown's bottom 1.5 m up, none floating higher
    dog, bird, chair = _crown("dog"), _crown("bird"), _crown("chair")
    assert dog.contains([[0.7, 0.22, 1.5 + 0.3], [-1.35, 0.0, 1.5 + 1.9], [1.3, 0.0, 1.5 + 2.05]]).all()
    assert not dog.contains([[0.0, 0.0, 1.5 + 0.5], [0.7, 0.0, 1.5 + 0.5]]).any()  # air under the belly
    assert bird.contains([[1.3, 0.0, 1.5 + 0.81], [-1.3, 0.0, 1.5 + 0.81]]).all()  # the wing tips
    assert not bird.contains([[1.3, 0.0, 1.5 + 0.95], [1.0, 0.0, 1.5 + 0.4]]).any()  # 0.12 m thin
    assert chair.contains([[0.62, 0.62, 1.5 + 0.3], [0.0, 0.64, 1.5 + 2.5], [0.0, 0.0, 1.5 + 1.27]]).all()
    assert not chair.contains([[0.0, 0.0, 1.5 + 0.6], [0.0, 0.0, 1.5 + 2.0]]).any()  # under the seat, before the back
    amphora, ess, ring = _crown("amphora"), _crown("ess"), _crown("ringpost")
    assert amphora.contains([[0.95, 0.0, 1.5 + 2.4], [-0.95, 0.0, 1.5 + 2.4]]).all()  # the handles
    assert not amphora.contains([[0.75, 0.0, 1.5 + 2.4], [0.95, 0.2, 1.5 + 2.4]]).any()  # their loops' air
    assert ess.contains([[0.0, 0.0, 1.5 + 1.5], [0.7, 0.0, 1.5 + 0.6], [-0.7, 0.0, 1.5 + 2.4]]).all()
    assert not ess.contains([[0.5, 0.0, 1.5 + 2.25], [-0.5, 0.0, 1.5 + 0.75]]).any()  # the S's two bays
    assert ring.contains([[0.0, 0.0, 1.5 + 0.4], [0.0, 0.0, 1.5 + 2.8], [0.95, 0.0, 1.5 + 1.85]]).all()
    assert not ring.contains([[0.0, 0.0, 1.5 + 1.85], [0.3, 0.0, 1.5 + 0.4]]).any()  # the ring's hole, beside the post
    rocket, snake, goblet, tophat = _crown("rocket"), _crown("snake"), _crown("goblet"), _crown("tophat")
    assert rocket.contains([[0.0, 0.9, 1.5 + 0.1], [0.0, 0.0, 1.5 + 2.8]]).all()  # a fin's tip, the nose
    assert not rocket.contains([[0.0, -0.9, 1.5 + 0.1]]).any()  # three fins, none straight back
    assert snake.contains([[0.0, 1.5, 1.5 + 0.2], [0.0, 0.0, 1.5 + 0.2]]).all()
    assert not snake.contains([[0.5, 0.75, 1.5 + 0.2], [-0.5, -0.75, 1.5 + 0.2]]).any()
    assert goblet.contains([[0.0, 0.0, 1.5 + 0.5], [0.45, 0.0, 1.5 + 0.05], [1.2, 0.0, 1.5 + 2.9]]).all()
    assert not goblet.contains([[0.2, 0.0, 1.5 + 0.5], [0.8, 0.0, 1.5 + 1.5]]).any()  # a thin stem, a cone
    assert tophat.contains([[1.4, 0.0, 1.5 + 0.06], [0.0, 0.0, 1.5 + 1.5]]).all()
    assert not tophat.contains([[1.4, 0.0, 1.5 + 0.3]]).any()  # nothing over the brim
    rabbit, cloud = _crown("rabbit"), _crown("cloud")
    assert rabbit.contains([[0.33, 0.3, 1.5 + 2.8], [0.33, -0.3, 1.5 + 2.8]]).all()  # the ears' tips
    assert not rabbit.contains([[0.33, 0.0, 1.5 + 2.8]]).any()  # apart
    assert cloud.contains([[0.0, 0.0, 1.5 + 0.05], [0.05, 0.0, 1.5 + 1.8]]).all()
    assert not cloud.contains([[-1.2, 0.0, 1.5 + 1.5]]).any()  # tiers narrowing upward


# What holds on seeds 0-1 (audit10, res 96, every measure read on seeds 0-3: /work/coord/audit10.md);
# known defects are left out by name with what they measure, and reported to their owners.
def _cases6(skip=()):
    return [c for c in _cases(GENERATORS, NAMES6) if (c[1], c[0]) not in skip]


#: (space colonization's chair at detail 96 was a 24-node pole on every seed 0-3, fill 0.06, inside
#: 0.01: the trunk stopped under the seat; since 690bd8f its top tries a shorter step, 1218-1270 nodes)
STUNTED6 = set()
#: measured min over seeds 0-3: 0.95 (SC bird s3) / 0.90 (the chair s1-2) / 0.98
FILL_FLOOR6 = {"space_colonization": 0.95, "fractal": 0.88, "particle_flow": 0.95}


#: particle flow's chair: since pf11's leg exits its stem rises as one through the air between the legs to
#: the seat (1 m under it; the U of two limbs up two legs is gone): inside 0.974 / 0.939 at seeds 0-1 here,
#: 0.964 / 0.966 since pf12's spread start (f0db8e1); the floor rose from 0.93
INSIDE_FLOOR6 = {("particle_flow", "chair"): 0.95}


@pytest.mark.parametrize("crown,generator,seed", _cases6(STUNTED6))
def test_sixth_set_no_die_out_and_the_branches_stay_in(crown, generator, seed):
    measures = _grown4(crown, generator, seed)[2]
    assert measures["crown_fill"] >= FILL_FLOOR6[generator]
    # measured 0.96-0.97 (the fractal's dog and chair)
    assert measures["inside_fraction"] >= INSIDE_FLOOR6.get((generator, crown), 0.96)


#: at seeds 2-3 (not held here): the fractal's dog (0.017 / 0.027), space colonization's bird (0.028 at
#: seed 2) and flat S (0.021 at seed 3)
@pytest.mark.parametrize("crown,generator,seed", _cases6(STUNTED6))
def test_sixth_set_no_limb_through_limb(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["limb_through_limb"] == 0.0


@pytest.mark.parametrize("crown,generator,seed", _cases6(STUNTED6))
def test_sixth_set_trunk_stands_tapers_and_the_tree_reaches_the_top(crown, generator, seed):
    volume, skeleton, measures = _grown4(crown, generator, seed)
    assert measures["trunk_taper"] >= 1.02  # measured 1.05 (particle flow's letter S)
    assert measures["trunk_lean"] <= 10.0
    check_not_near_empty(GrowRequest.build(generator=generator, seed=seed), volume, skeleton)
    lo, hi = volume.occupied_bounds()
    assert skeleton.positions[:, 2].max() > lo[2] + 0.85 * (hi[2] - lo[2])


#: bare parts (largest_bare_part over BARE_CEILING, or at its edge) at seeds 0-1, x 1000, session 11:
#: space colonization's top hat (the brim, 1.1 / 1.9: under the 2.0 ceiling but at its edge); the
#: fractal's chair (10.6 / 20.4), top hat's brim (5.1 / 5.2), bird's wings (4.2 / 3.1) and S (1.4 / 4.2);
#: particle flow's amphora (a handle, 5.4 / 2.6). Audit10 (session 10, before the narrow-part pass) also
#: had space colonization's dog, chair, amphora and goblet, every fractal crown but the ring on a post and
#: the cloud, and particle flow's rocket, goblet and top hat: all reached now
BARE_KNOWN6 = ({("space_colonization", "tophat")}
               | {("fractal", n) for n in ("chair", "tophat", "bird", "ess")}
               | {("particle_flow", "amphora")})


@pytest.mark.parametrize("crown,generator,seed", _cases6(STUNTED6 | BARE_KNOWN6))
def test_sixth_set_no_part_is_left_bare(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["largest_bare_part"] <= BARE_CEILING[generator]


# -- the seventh set (session 12, tests/novel_crowns.py NAMES7: `gallery.py --crowns novel7`) -------
# Made to judge the trees on shapes no generator was tuned on. What holds on e6ecd18 at seeds 0-1 is
# held; what does not is named with what it measured (x 1000 for bare parts), so a fix can tighten it.
from novel_crowns import NAMES7  # noqa: E402


def test_the_seventh_set_crowns_are_what_they_say():
    for name in NAMES7:
        assert ndimage.label(_crown(name).occupancy)[1] == 1, name
        lo, hi = _crown(name).occupied_bounds()
        assert 2.4 < float((hi - lo).max()) < 3.3, name  # about 3 m (the anvil 2.45)
    candelabra, palm, giraffe = _crown("candelabra"), _crown("palm"), _crown("giraffe")
    tips = [[x, 0.0, 1.5 + top - 0.05] for x, top in ((-1.2, 2.5), (-0.6, 2.7), (0.0, 3.0), (0.6, 2.7), (1.2, 2.5))]
    assert candelabra.contains(tips).all()  # five candles' tops
    assert not candelabra.contains([[-0.9, 0.0, 1.5 + 2.0], [0.3, 0.0, 1.5 + 2.0]]).any()  # air between them
    lo, hi = palm.occupied_bounds()
    assert palm.contains([[0.0, 0.0, lo[2] + 0.5 * (hi[2] - lo[2]) + 0.3]]).all()  # the head, high in the crown
    assert not palm.contains([[0.0, 0.0, lo[2] + 0.1]]).any()  # nothing under the head but the fronds' ends
    assert not giraffe.contains([[-0.3, 0.0, 1.5 + 0.6]]).any()  # air under the body, between the legs


def _cases7(skip=()):
    return [c for c in _cases(GENERATORS, NAMES7) if (c[1], c[0]) not in skip]


FILL_FLOOR7 = {"space_colonization": 0.95, "fractal": 0.9, "particle_flow": 0.95}  # least: 1.0 / 0.94 / 0.98
#: measured at seeds 0-1: space colonization's candelabra (its candles bare) 0.735 / 0.864; the fractal's
#: candelabra 0.917 / 0.753, giraffe 0.777 / 0.948 and palm (the fronds) 0.637 / 0.541
FILL_KNOWN7 = {("space_colonization", "candelabra"): 0.7, ("fractal", "candelabra"): 0.72,
               ("fractal", "giraffe"): 0.75, ("fractal", "palm"): 0.5}
#: inside < 0.96 at seeds 0-1: a stem crossing the air between legs (space colonization's giraffe 0.799 /
#: 0.781 and figure 0.852 / 0.874; the fractal's giraffe 0.933 / 0.942 and figure 0.916 / 0.912), wood
#: between the palm's fronds (0.947 / 0.960; fractal 0.932 / 0.930; particle flow 0.952 / 0.973) and
#: particle flow's candelabra (0.938 / 0.945)
INSIDE_KNOWN7 = {("space_colonization", "giraffe"): 0.76, ("space_colonization", "person"): 0.83,
                 ("space_colonization", "palm"): 0.93, ("fractal", "giraffe"): 0.91, ("fractal", "person"): 0.89,
                 ("fractal", "palm"): 0.91, ("particle_flow", "palm"): 0.93, ("particle_flow", "candelabra"): 0.92}
#: bare parts over BARE_CEILING at seeds 0-1: space colonization's candelabra (222 / 100); the fractal's
#: candelabra (66 / 91), giraffe (70 / 51), palm (82 / 86) and figure (54 / 16)
BARE_KNOWN7 = ({("space_colonization", "candelabra")}
               | {("fractal", n) for n in ("candelabra", "giraffe", "palm", "person")})


@pytest.mark.parametrize("crown,generator,seed", _cases7())
def test_seventh_set_fills_and_stays_in(crown, generator, seed):
    measures = _grown4(crown, generator, seed)[2]
    assert measures["crown_fill"] >= FILL_KNOWN7.get((generator, crown), FILL_FLOOR7[generator])
    assert measures["inside_fraction"] >= INSIDE_KNOWN7.get((generator, crown), 0.96)


@pytest.mark.parametrize("crown,generator,seed", _cases7(BARE_KNOWN7))
def test_seventh_set_no_part_is_left_bare(crown, generator, seed):
    assert _grown4(crown, generator, seed)[2]["largest_bare_part"] <= BARE_CEILING[generator]


#: space colonization's pretzel at seed 0: 0.0077 (two limbs up the loop's crossing)
@pytest.mark.parametrize("crown,generator,seed", _cases7())
def test_seventh_set_no_limb_through_limb_and_the_trunk_tapers(crown, generator, seed):
    volume, skeleton, measures = _grown4(crown, generator, seed)
    ceiling = 0.01 if (generator, crown) == ("space_colonization", "pretzel") else 0.0
    assert measures["limb_through_limb"] <= ceiling
    assert measures["trunk_taper"] >= 1.02  # least 1.03 (particle flow's palm)
    if (generator, crown) not in BARE_KNOWN7:  # (the fractal's giraffe s0 stops 0.06 m short: its head is bare)
        lo, hi = volume.occupied_bounds()
        assert skeleton.positions[:, 2].max() > lo[2] + 0.85 * (hi[2] - lo[2])
