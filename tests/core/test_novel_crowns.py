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
INSIDE_EXCEPT = {("particle_flow", "shell"), ("particle_flow", "arch")}


@pytest.mark.parametrize("crown,generator,seed",
                         [c for c in _cases(GENERATORS, NAMES) if (c[1], c[0]) not in INSIDE_EXCEPT])
def test_inside_the_crown(crown, generator, seed):
    assert _measures(crown, generator, seed)["inside_fraction"] >= 0.96


@pytest.mark.parametrize("crown,generator,seed", _cases(("particle_flow",), ("shell", "arch")))
def test_particle_flow_hollow_crowns_floor(crown, generator, seed):
    # known defect: particle flow still runs a limb or two through the arch's empty middle (0.95-0.99
    # inside at seeds 0-3; 0.88-0.92 before pf6's exits stopped wires dropping from the arch's top) and
    # the shell's hollow (0.88-0.92; 0.75-0.82 when wires dropped from the hollow's ceiling)
    assert _measures(crown, generator, seed)["inside_fraction"] >= (0.86 if crown == "shell" else 0.93)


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
    # particle flow's hoop and floating puffs: 0.95-0.97 (arms between the parts)
    floor = 0.93 if generator == "particle_flow" and crown in ("hoop", "floating") else 0.96
    assert _measures(crown, generator, seed)["inside_fraction"] >= floor


#: known crossings, with a ceiling above what they measure: particle flow's lollipop (twin stems up the
#: stick: 0.072 at seed 2, 0 after pf6's join_crossing_limbs, 0.0068 at seed 1 after its exits change)
THROUGH_KNOWN2 = {("particle_flow", "lollipop"): 0.03}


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
