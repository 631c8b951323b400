"""Particle-flow generator: physics kernels, the tree it builds, and its parameters."""
import numpy as np
import pytest

from tree_growth.core import GENERATORS, Skeleton, ellipsoid, grow
from tree_growth.core.generators import particle_flow as pf
from tree_growth.core.generators.params import make

CROWN = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=48)


def run(params=None, volume=CROWN, seed=0, **values):
    params = params or make(pf.Params, **values)
    return pf.simulate(volume, params, np.random.default_rng(seed))


def first_fork(skeleton: Skeleton) -> np.ndarray:
    """Position of the first node above the root with more than one child (the trunk's top)."""
    counts = skeleton.child_counts()
    start, index = skeleton.children()
    node = 0
    while counts[node] == 1:
        node = index[start[node]]
    return skeleton.positions[node]


def test_registered_with_thesis_table_2_defaults():
    assert GENERATORS["particle_flow"] is pf.Params
    p = pf.Params()
    assert (p.particle_count, p.max_iterations) == (500, 500)
    assert (p.combine_distance, p.attraction, p.time_step, p.gravity, p.min_branch_length) == \
        (0.1, 0.25, 0.01, 10.0, 0.1)


def test_merge_keeps_mass_momentum_and_centre_of_mass(rng):
    n = 400
    pos = rng.random((n, 3)) * 2.0
    vel = rng.normal(size=(n, 3))
    mass = rng.random(n) + 0.5
    before = (mass.sum(), (mass[:, None] * pos).sum(0), (mass[:, None] * vel).sum(0))
    start = pos.copy()
    leader = pf.merge_groups(pos, n, 0.15)
    m, slot = pf.combine(pos, vel, mass, n, leader)
    assert m < n  # at this density some particles must merge
    assert mass[:m].sum() == pytest.approx(before[0])
    np.testing.assert_allclose((mass[:m, None] * pos[:m]).sum(0), before[1])
    np.testing.assert_allclose((mass[:m, None] * vel[:m]).sum(0), before[2], atol=1e-9)
    # every member lay within the distance of its leader; leaders lay apart
    assert np.all(np.linalg.norm(start - start[leader], axis=1) < 0.15)
    leaders = start[np.unique(leader)]
    gaps = np.linalg.norm(leaders[:, None] - leaders[None], axis=2) + np.eye(len(leaders)) * 9
    assert gaps.min() >= 0.15
    assert np.array_equal(np.unique(slot), np.arange(m))


def test_mass_is_conserved_through_the_whole_flow():
    skeleton, stats = run(particle_count=300)
    assert stats["merges"] > 0
    assert stats["final_mass"] == pytest.approx(stats["initial_mass"], rel=1e-12)


@pytest.mark.parametrize("params", [pf.Params(), pf.thesis_params(), pf.Params(branch_attraction=0.3)],
                         ids=["improved", "thesis", "branch_attraction"])
def test_one_tree_rooted_at_the_ground(params):
    skeleton, stats = run(params)
    parents = skeleton.parents
    assert np.count_nonzero(parents < 0) == 1 and parents[0] == -1
    assert np.all(parents[1:] < np.arange(1, len(parents)))  # parents first, hence all connected
    assert skeleton.positions[0, 2] == pytest.approx(0.0)     # the crown floats above z = 0
    assert len(skeleton.tips()) == params.particle_count     # every particle started a tip
    assert np.all(skeleton.segment_lengths() > 0.0)
    # the trunk runs straight down from the trunk top to the root
    top = first_fork(skeleton)
    np.testing.assert_allclose(top[:2], skeleton.positions[0, :2], atol=1e-9)


def test_ground_below_a_crown_that_reaches_under_zero():
    low = ellipsoid(center=(0, 0, 0), size=(2, 2, 2), resolution=32)
    skeleton, stats = run(volume=low, particle_count=150, trunk_length=1.5)
    lo, _ = low.occupied_bounds()
    assert stats["ground"] == pytest.approx(lo[2] - 1.5)
    assert skeleton.positions[0, 2] == pytest.approx(lo[2] - 1.5)
    assert skeleton.positions[:, 2].min() >= stats["ground"] - 1e-9


def test_same_seed_same_tree_other_seed_other_tree():
    a = grow(CROWN, "particle_flow", seed=3, particle_count=200)
    b = grow(CROWN, "particle_flow", seed=3, particle_count=200)
    c = grow(CROWN, "particle_flow", seed=4, particle_count=200)
    assert a.equals(b)
    assert not (len(a) == len(c) and np.allclose(a.positions, c.positions))


def _spacing(points, probes):
    """(the least distance between two of ``points``, the most any of ``probes`` lies from its nearest)"""
    apart = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(apart, np.inf)
    return apart.min(), np.linalg.norm(probes[:, None] - points[None], axis=2).min(axis=1).max()


def test_an_even_start_spreads_the_particles_out_to_the_crowns_skin():
    """With ``even_start`` the particles start spread out, all inside: none within 0.2 m of another (a random
    start put two 1.5-4 cm apart) and no point of the crown farther than 0.35 m from one (random: 0.41-0.48
    m, measured at seeds 0-3). The tree's tips then reach the crown's skin: its fill rises (measured 0.92-0.93
    -> 0.98 on this round crown)."""
    from tree_growth.core import structure
    probes = CROWN.sample(3000, np.random.default_rng(99))
    for seed in (0, 1):
        spread = pf.start_points(CROWN, 500, np.random.default_rng(seed), "uniform", True)
        scattered = pf.start_points(CROWN, 500, np.random.default_rng(seed), "uniform", False)
        assert len(spread) == 500 and CROWN.contains(spread).all()
        closest, farthest = _spacing(spread, probes)
        assert closest > 0.2 and farthest < 0.35, (closest, farthest)
        assert _spacing(scattered, probes)[1] > 0.4
        fill = [structure.crown_fill(CROWN, run(even_start=even, seed=seed)[0]) for even in (False, True)]
        assert fill[1] > fill[0] + 0.02 and fill[1] > 0.95, (seed, fill)


def test_many_particles_start_one_to_a_block(monkeypatch):
    """Above ``_SPREAD_MOST`` particles (where spreading them one by one would take seconds) an even start
    puts one in each block of the crown's volume shared among them."""
    monkeypatch.setattr(pf, "_SPREAD_MOST", 100)
    points = pf.start_points(CROWN, 300, np.random.default_rng(0), "uniform", True)
    side = (CROWN.volume / 300) ** (1.0 / 3.0)
    assert len(points) == 300 and CROWN.contains(points).all()
    assert len(np.unique(np.floor((points - CROWN.origin) / side).astype(np.int64), axis=0)) == 300


def test_without_gravity_the_trunk_does_not_head_for_the_ground():
    """The thesis' figure 12: gravity is what draws the trunk down."""
    with_gravity, _ = run(pf.thesis_params())
    without, _ = run(pf.thesis_params(gravity=0.0))
    lo, hi = CROWN.occupied_bounds()
    drop = first_fork(without)[2] - first_fork(with_gravity)[2]
    assert drop > 0.15 * (hi[2] - lo[2])
    # the gravity-free flow gathers inside or just under the crown, far above the ground
    assert first_fork(without)[2] > 0.5 * lo[2]


def test_gravity_brings_every_particle_to_the_trunk_top():
    """The improved flow: with gravity every particle reaches the trunk's top well before time runs
    out and the trunk forks there, under the crown; without it they never get there (what is left
    when time runs out is joined, wherever it is)."""
    lo, _ = CROWN.occupied_bounds()
    with_gravity, stats = run()
    assert stats["iterations"] < 0.6 * pf.Params().max_iterations
    assert 0.6 * lo[2] < first_fork(with_gravity)[2] < lo[2]
    _, stats = run(gravity=0.0)
    assert stats["iterations"] >= pf.Params().max_iterations


def test_improved_branches_do_not_turn_down_from_the_trunk():
    skeleton, _ = run()
    rise = skeleton.positions[1:, 2] - skeleton.positions[skeleton.parents[1:], 2]
    # only merging may shift a node up by less than the combine distance
    assert rise.min() > -pf.Params().combine_distance
    thesis, _ = run(pf.thesis_params())
    rise = thesis.positions[1:, 2] - thesis.positions[thesis.parents[1:], 2]
    assert rise.min() < -pf.Params().combine_distance  # the thesis' flow loops


def test_scaled_constants_give_the_same_tree_at_any_crown_size():
    small = ellipsoid(center=(0, 0, 2.0), size=(2, 2, 2), resolution=40)
    large = ellipsoid(center=(0, 0, 20.0), size=(20, 20, 20), resolution=40)
    a, _ = run(volume=small, particle_count=300)
    b, _ = run(volume=large, particle_count=300)
    assert len(b) == pytest.approx(len(a), rel=0.15)
    np.testing.assert_allclose(first_fork(b)[2] / 10.0, first_fork(a)[2], rtol=0.1)
    # without scaling, the big crown's 0.1 m steps make many times more nodes
    c, _ = run(volume=large, particle_count=300, scale_to_crown=False)
    assert len(c) > 3 * len(b)


def test_density_choices_move_the_tips():
    tips_z = {}
    for density in pf.DENSITIES:
        skeleton, _ = run(particle_count=300, density=density, max_iterations=5)
        tips_z[density] = skeleton.positions[skeleton.tips(), 2]
    assert tips_z["top"].mean() > tips_z["uniform"].mean() > tips_z["bottom"].mean()
    spread = {d: np.abs(z - CROWN.cell_centers()[:, 2].mean()).mean() for d, z in tips_z.items()}
    assert spread["surface"] > spread["uniform"]


def test_root_first_orders_a_tip_to_trunk_graph():
    # 0,1 -> 2; 3 -> 4; 2,4 -> 5 (root)
    toward = np.array([2, 2, 5, 4, 5, -1])
    order, parents = pf.root_first(toward, 5)
    assert order[0] == 5 and sorted(order) == list(range(6))
    assert np.all(parents[1:] < np.arange(1, 6))
    np.testing.assert_array_equal(order[parents[1:]], toward[order[1:]])


@pytest.mark.parametrize("bad", [dict(particle_count=0), dict(combine_distance=-0.1), dict(time_step=0.0),
                                 dict(density="everywhere"), dict(gravity=float("nan")),
                                 dict(trunk_top=1.5), dict(wind=1.0)])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        grow(CROWN, "particle_flow", **bad)


def test_trails_join_instead_of_running_along_one_line():
    from tree_growth.core import structure
    from tree_growth.core.radii import assign_radii
    joined = assign_radii(run()[0], tip_radius=0.006)
    apart = assign_radii(run(make(pf.Params, join_trails=False, thick_merge=False))[0], tip_radius=0.006)
    assert structure.limb_through_limb(joined) < structure.limb_through_limb(apart)
    assert structure.limb_through_limb(joined) <= 0.05


def test_clean_fork_splits_the_trunk_once():
    """The trunk's top is one fork of two or three limbs (a trail may join the last joint), each rising
    from it; the thesis' rule joins everything left at the end in one point."""
    from tree_growth.core import structure
    for seed in (0, 1, 2):
        skeleton = run(seed=seed)[0]
        fork, children = structure.trunk_fork(skeleton)
        assert children in (2, 3), (seed, children)
        start, index = skeleton.children()
        arms = skeleton.positions[index[start[fork]:start[fork + 1]]] - skeleton.positions[fork]
        rise = np.degrees(np.arctan2(np.hypot(arms[:, 0], arms[:, 1]), arms[:, 2]))
        assert rise.max() < 75.0, (seed, rise)  # measured 30-70; a level joint (a T) is 90
    assert structure.trunk_fork(run(clean_fork=False, max_iterations=40)[0])[1] > 3


def _ring(resolution=80):
    """A ring crown (major radius 1, minor 0.4) whose bottom is 1.6 m up: its limbs must reach it
    from a trunk standing in the hole."""
    from tree_growth.core import VoxelGrid
    h = 2.8 / (resolution - 2)
    origin = np.array([0.0, 0.0, 2.0]) - resolution * h / 2.0
    axes = [origin[k] + (np.arange(resolution) + 0.5) * h - (0.0, 0.0, 2.0)[k] for k in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    occupancy = (np.sqrt(x * x + y * y) - 1.0) ** 2 + z * z <= 0.16
    return VoxelGrid(np.ascontiguousarray(np.broadcast_to(occupancy, (resolution,) * 3)), origin, h)


def test_exit_guide_counts_steps_to_the_exits():
    occupancy = np.zeros((3, 3, 6), bool)
    occupancy[1, 1, 1:5] = True           # a column ...
    occupancy[1, 2, 4] = True             # ... with a side pocket at the top
    seeds = np.zeros_like(occupancy)
    seeds[1, 1, 1] = True                 # the exit at its bottom
    guide = pf.exit_guide(occupancy, seeds)
    assert list(guide[1, 1, 1:5]) == [0, 1, 2, 3] and guide[1, 2, 4] == 4
    assert (guide[~occupancy] == -1).all()


def test_no_exit_from_the_ceiling_of_a_hollow():
    """Near the trunk's axis a particle may leave through the crown's underside, but not from the
    ceiling of a hollow: from there it dropped straight through the empty inside to the trunk top, a
    wire (the shell kept 0.75-0.82 of its length inside, now 0.88-0.92)."""
    from tree_growth.core.volume import VoxelGrid
    occupancy = np.zeros((9, 9, 22), bool)
    occupancy[1:8, 1:8, 2:20] = True
    occupancy[3:6, 3:6, 3:6] = False       # a hollow low in the middle: its ceiling is at z index 6
    volume = VoxelGrid(occupancy, np.array([-4.5, -4.5, 0.0]), 1.0)
    seeds = pf.exit_seeds(volume, np.zeros(2), 1.6, 0.5)
    assert seeds[4, 4, 2]                   # the crown's bottom under the axis
    assert not seeds[4, 4, 6]               # the hollow's ceiling, over the axis
    assert not seeds[:, :, 3:].any()        # nothing else above the bottom
    occupancy[3:6, 3:6, 2] = False          # the hollow opened to the ground: its ceiling is an exit
    assert pf.exit_seeds(VoxelGrid(occupancy, volume.origin, 1.0), np.zeros(2), 1.6, 0.5)[4, 4, 6]


def test_no_exit_from_an_underside_high_above_the_crowns_bottom():
    """An arch: near the axis its top's underside is open to the ground, but it lies high above the
    crown's bottom, so it is no exit (particles fell from it straight down through the empty middle
    in a wire, or a limb ran through it); the legs' feet are."""
    from tree_growth.core.volume import VoxelGrid
    occupancy = np.zeros((12, 5, 12), bool)
    occupancy[1:3, 1:4, 1:11] = occupancy[9:11, 1:4, 1:11] = True   # the legs
    occupancy[1:11, 1:4, 8:11] = True                                # the top
    volume = VoxelGrid(occupancy, np.array([-6.0, -2.5, 0.0]), 1.0)
    seeds = pf.exit_seeds(volume, np.zeros(2), 4.0, 1.0)
    assert seeds[1:3, 1:4, 1].all() and seeds[9:11, 1:4, 1].all()   # the feet
    assert not seeds[:, :, 2:].any()                                  # not the top's underside
    occupancy[1:11, 1:4, 3:11] = True                                # legs cut short: a low top
    assert pf.exit_seeds(VoxelGrid(occupancy, volume.origin, 1.0), np.zeros(2), 4.0, 1.0)[5, 2, 3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_limbs_reach_a_ring_through_its_bottom_not_through_its_hole(seed):
    """The exit guide keeps particles inside until the crown's lowest layer or the trunk's axis:
    without it (exit_radius 0) 6-7 % of the branch length above the ring's bottom lay outside, with it
    3-4 % (2-3 % before the funnel and the Y joints, whose arms cut under the ring's curved bottom).
    Since no joining arm may cut out of the crown, the free flow keeps 4 % outside and the guided
    one 3 % or less (most of it where limbs rise into the ring off its lowest line)."""
    from tree_growth.core import structure
    ring = _ring()
    guided = structure.inside_fraction(ring, run(volume=ring, seed=seed)[0])
    free = structure.inside_fraction(ring, run(volume=ring, seed=seed, exit_radius=0.0)[0])
    assert guided >= 0.97 and guided > free, (guided, free)


def test_tidied_joints_fork_once_instead_of_jogging():
    """Merging particles leave chains of joints a few centimetres apart; tidied, no joint sits
    closer than half a branch length to the joint below it, and none forks into more than three."""
    from tree_growth.core.generators.params import make
    # at the thesis' joints (the group's centre) and random starts, whose clumps merge in chains of short
    # joints (the Y joints and the even start leave fewer to tidy: 8 at this seed)
    tidy = run(particle_count=400, joint_angle=90.0, relax_limbs=False, even_start=False)[0]
    raw = run(make(pf.Params, particle_count=400, tidy_joints=False, joint_angle=90.0, relax_limbs=False,
                   even_start=False))[0]

    def short_joints(skeleton):
        kids = skeleton.child_counts()
        joints = np.flatnonzero(kids[1:] >= 2) + 1
        up = skeleton.parents[joints]
        short = np.linalg.norm(skeleton.positions[joints] - skeleton.positions[up], axis=1) < 0.05
        return int(np.count_nonzero(short & (kids[up] >= 2)))

    assert short_joints(raw) > 10 and short_joints(tidy) < short_joints(raw) / 3, (short_joints(raw), short_joints(tidy))
    assert len(tidy.tips()) == len(raw.tips()) == 400  # every particle still ends a twig
    forks = tidy.child_counts()
    assert forks[forks >= 2].max() <= 3 or forks.max() == raw.child_counts().max()


def _laterals(skeleton):
    from tree_growth.core import structure
    from tree_growth.core.radii import assign_radii
    return float(np.median(structure.fork_angles(assign_radii(skeleton, tip_radius=0.006), 0.2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_laterals_leave_at_natural_angles(seed):
    """Y joints and the funnel under the crown: limbs leave their parents at 35-60 degrees (the
    median over the forks of the thick wood) on a round crown and a cone; merging at the group's
    centre over a level floor (the thesis' joints) gave 65-95. (Not yet on a ring: its limbs run
    round its bottom and their laterals leave at 80-90.)"""
    from tree_growth.core import cone
    crowns = [CROWN, cone(center=(0, 0, 3.5), size=(3, 3, 3), resolution=48)]
    angles = [_laterals(run(volume=volume, seed=seed)[0]) for volume in crowns]
    assert all(35.0 <= a <= 60.0 for a in angles), angles
    old = _laterals(run(seed=seed, joint_angle=90.0, limb_angle=90.0, relax_limbs=False)[0])
    assert old > angles[0] + 15.0, (old, angles)


def test_the_trunk_top_is_one_clean_fork_on_a_straight_trunk():
    """No chain of level joints at the trunk's top: the trunk stands straight up to one fork, and the
    stem (the trunk and the limb it goes on in) turns by less than the joint angle there."""
    from tree_growth.core import structure
    from tree_growth.core.radii import assign_radii
    for seed in (0, 1, 2):
        skeleton = assign_radii(run(seed=seed)[0], tip_radius=0.006)
        fork, children = structure.trunk_fork(skeleton)
        assert children <= 3, (seed, children)
        stem = structure.stem(skeleton)
        trunk = skeleton.positions[stem[:list(stem).index(fork) + 1]]
        assert np.abs(trunk[:, :2] - trunk[0, :2]).max() < 1e-9, (seed, trunk)


def _shapes():
    from tree_growth.core import cone
    return {"round": CROWN, "cone": cone(center=(0, 0, 3.5), size=(3, 3, 3), resolution=48),
            "flat": ellipsoid(center=(0, 0, 2.6), size=(4, 4, 1.2), resolution=48),
            "column": ellipsoid(center=(0, 0, 3.5), size=(1.0, 1.0, 4), resolution=48), "ring": _ring()}


def _hairpins(skeleton):
    """Thick segments (radius >= 0.2 x the trunk's base) that turn back on the segment they continue."""
    p, parents = skeleton.positions, skeleton.parents
    child = np.arange(1, len(p))
    child = child[parents[child] > 0]
    up = parents[child]
    u = p[up] - p[parents[up]]
    w = p[child] - p[up]
    back = (u * w).sum(1) < 0.0
    return int(np.count_nonzero(back & (skeleton.radii[child] >= 0.2 * skeleton.radii[0])))


@pytest.fixture(scope="module")
def relaxed_and_raw():
    """(shape, seed) -> (relaxed tree, the same flow without relaxing), pipeline radii."""
    from tree_growth.core.pipeline import grow_tree
    trees = {}
    for name, volume in _shapes().items():
        for seed in (0, 1, 2, 3):
            trees[name, seed] = (grow_tree(volume, "particle_flow", seed)[0],
                                 grow_tree(volume, "particle_flow", seed, params={"relax_limbs": False})[0])
    return trees


def test_relaxed_thick_limbs_never_run_through_each_other(relaxed_and_raw):
    """Relaxing the thick wood parts limbs that ran side by side (a narrow column, two limbs rising from
    the trunk top): no thick length passes through another limb on any of these crowns and seeds; the
    trails as laid had up to 15 % (measured on the column and the round crown)."""
    from tree_growth.core import structure
    relaxed = {k: structure.limb_through_limb(t[0]) for k, t in relaxed_and_raw.items()}
    raw = {k: structure.limb_through_limb(t[1]) for k, t in relaxed_and_raw.items()}
    assert max(relaxed.values()) == 0.0, relaxed
    assert max(raw.values()) > 0.05, raw


def test_no_thick_limb_turns_back_in_a_hairpin(relaxed_and_raw):
    """A thick limb never runs out and comes back (a hairpin or loop at the trunk top); the trails as
    laid had such turns on most crowns."""
    relaxed = {k: _hairpins(t[0]) for k, t in relaxed_and_raw.items()}
    raw = {k: _hairpins(t[1]) for k, t in relaxed_and_raw.items()}
    assert max(relaxed.values()) == 0, relaxed
    assert sum(raw.values()) >= 10, raw


def test_laterals_leave_at_40_to_60_degrees_on_every_crown(relaxed_and_raw):
    """The median lateral angle at the thick forks lies in the botanists' range on every crown and seed,
    the flat crown and the ring included, and the relaxing narrows the widest (with random starts the
    trails as laid reached 60-67 degrees, relaxed 38-52; with the even start laid 41-59, relaxed 36-52)."""
    relaxed = {k: _laterals(t[0]) for k, t in relaxed_and_raw.items()}
    raw = {k: _laterals(t[1]) for k, t in relaxed_and_raw.items()}
    assert all(35.0 <= a <= 60.0 for a in relaxed.values()), relaxed
    assert max(raw.values()) > max(relaxed.values()) + 5.0, (raw, relaxed)


def _crossed_limbs():
    """A trunk forking at 1 m into two limbs; the second crosses over and runs up inside the first for
    0.4 m (two trails laid through one place), then each goes on to its tip."""
    positions = np.array([[0, 0, 0], [0, 0, 1.0],
                          [0.3, 0, 1.3], [0.3, 0, 1.8], [0.2, 0, 2.2],  # limb A, on the right
                          [-0.3, 0, 1.3], [0.3, 0, 1.35], [0.3, 0, 1.75], [0.5, 0, 2.1]])  # B, into A
    parents = np.array([-1, 0, 1, 2, 3, 1, 5, 6, 7], np.int32)
    return positions, parents


def test_thick_limbs_that_cross_are_joined_where_they_meet():
    from tree_growth.core import structure
    from tree_growth.core.radii import assign_radii
    volume = ellipsoid(center=(0, 0, 1.6), size=(1.2, 1.2, 1.4), resolution=32)
    positions, parents = _crossed_limbs()
    before = assign_radii(Skeleton(positions, parents), 0.02)
    assert structure.limb_through_limb(before) > 0.2
    new_positions, new_parents = pf.join_crossing_limbs(volume, positions, parents)
    after = assign_radii(Skeleton(new_positions, new_parents), 0.02)
    assert structure.limb_through_limb(after) == 0.0
    # one limb now carries both up to the meeting and forks there; the other's way below it is gone,
    # the tips are all kept and nothing moved
    assert len(after) < len(before) and len(after.tips()) == 2
    assert {tuple(p) for p in new_positions} <= {tuple(p) for p in positions}
    assert np.all(new_parents[1:] < np.arange(1, len(after)))  # still root first


def test_limbs_that_do_not_cross_are_left_alone():
    volume = ellipsoid(center=(0, 0, 1.6), size=(1.2, 1.2, 1.4), resolution=32)
    positions, parents = _crossed_limbs()
    positions[5:, 1] += 0.3  # limb B a hand's breadth behind limb A all the way
    new_positions, new_parents = pf.join_crossing_limbs(volume, positions, parents)
    np.testing.assert_array_equal(new_positions, positions)
    np.testing.assert_array_equal(new_parents, parents)


def _caught_in_an_arch():
    """The arch of ``test_no_exit_from_an_underside_high_above_the_crowns_bottom`` (1 m voxels), its guide,
    and one particle resting in the middle of its top, far from the feet."""
    from tree_growth.core.volume import VoxelGrid
    occupancy = np.zeros((12, 5, 12), bool)
    occupancy[1:3, 1:4, 1:11] = occupancy[9:11, 1:4, 1:11] = True
    occupancy[1:11, 1:4, 8:11] = True
    volume = VoxelGrid(occupancy, np.array([-6.0, -2.5, 0.0]), 1.0)
    guide = pf.exit_guide(occupancy, pf.exit_seeds(volume, np.zeros(2), 4.0, 1.0))
    return volume, guide


def test_particles_caught_inside_when_time_runs_out_walk_down_the_guide_to_an_exit():
    """A particle still in the arch's top when the flow's time runs out walks the guide's way down a
    leg to its foot, laying nodes inside the crown (joined where it was, it ran straight through the
    empty middle to the trunk's top); a flow cut short, many particles inside, is left as it is."""
    volume, guide = _caught_in_an_arch()
    crown = (volume.occupancy, volume.origin, 1.0, 1.0, guide)
    pos, vel = np.array([[0.3, 0.0, 8.5]]), np.ones((1, 3))
    node_pos = np.zeros((4, 3))
    node_pos[0] = pos[0]
    toward, node_mass, node_pid = np.full(4, -1, np.int64), np.zeros(4), np.zeros(4, np.int64)
    last, pid = np.zeros(1, np.int64), np.zeros(1, np.int64)
    state = np.array([1, 1, 0, 500, 0, 0], np.int64)
    walked = pf._walk_out_caught(pos, vel, np.zeros(1), last, pid, state, (node_pos, toward, node_mass, node_pid),
                                 crown, np.zeros(2), 2.0, 16)
    assert walked is not None
    node_pos, toward, _, node_pid = walked
    chain = [0]
    while toward[chain[-1]] >= 0:
        chain.append(int(toward[chain[-1]]))
    assert chain[-1] == last[0] == state[1] - 1 and len(chain) == state[1]   # one trail, in order
    path = node_pos[chain]
    assert volume.contains(path[1:]).all()                                     # inside all the way
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() <= 2.0 + 1.8    # a node every step
    foot = np.floor(pos[0] - volume.origin).astype(int)
    assert guide[tuple(foot)] == 0 and pos[0, 2] < 2.0 and np.all(vel == 0.0)  # at a leg's foot, at rest
    many = np.repeat([[0.3, 0.0, 8.5]], 3, axis=0)
    state = np.array([3, 1, 0, 500, 0, 0], np.int64)
    assert pf._walk_out_caught(many, np.zeros((3, 3)), np.zeros(3), np.zeros(3, np.int64), np.arange(3), state,
                               (node_pos, toward, node_mass, node_pid), crown, np.zeros(2), 2.0, 2) is None


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_no_limb_through_the_empty_middle_of_an_arch(seed):
    """At the end of the flow a few particles were caught in the arch's top (the trunk pull held them
    against its underside while the guide led them back a voxel a step): joined where they were, one
    or two thick limbs ran straight up the empty middle (length inside the crown 0.947-0.957 at seeds 0,
    2, 3). Walking down the legs first, they leave 1 % outside (0.989-0.990)."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    arch = novel_crown("arch", 96)
    skeleton = grow(arch, "particle_flow", seed=seed)
    assert structure.inside_fraction(arch, skeleton) >= 0.98


def test_the_flow_reports_its_end_only_after_the_relaxing_and_the_joins(monkeypatch):
    """The generator's progress reaches 1 only when the tree is done: the relaxing and the crossing
    joins after the flow took seconds at extreme settings (attraction 1000: 3 s and 4.8 s) after the
    flow had reported 1, with no call in which Esc could be heard."""
    seen = []
    relax, join = pf.relax_wood, pf.join_crossing_limbs
    when = {}

    def relax_wood(*args, **kwargs):
        when["relax"] = seen[-1]
        return relax(*args, **kwargs)

    def join_crossing_limbs(*args, **kwargs):
        when["join"] = seen[-1]
        assert kwargs.get("report") is not None  # (the joins report each try)
        return join(*args, **kwargs)

    monkeypatch.setattr(pf, "relax_wood", relax_wood)
    monkeypatch.setattr(pf, "join_crossing_limbs", join_crossing_limbs)
    grow(CROWN, "particle_flow", seed=0, progress=seen.append)
    assert when["relax"] < 1.0 and when["join"] < 1.0 and seen[-1] == 1.0
    assert all(b >= a for a, b in zip(seen, seen[1:]))


def _kneed_stem():
    """A trunk up to a fork at 1 m, a lateral and the stem from it: the stem runs out level 0.5 m and
    turns back up into the crown (a 102 degree knee), then rises with twigs (so it carries the fork's
    wood)."""
    stem = [[0, 0, 0], [0, 0, 0.5], [0, 0, 1.0], [0.2, 0, 1.05], [0.4, 0, 1.1], [0.5, 0, 1.15], [0.3, 0, 1.4],
            [0.15, 0, 1.7], [0.1, 0, 2.0], [0.1, 0, 2.3], [0.1, 0, 2.6]]
    positions = [*stem, [-0.3, 0, 1.3], [-0.6, 0, 1.6]]
    parents = [-1, *range(len(stem) - 1), 2, len(stem)]
    for node in (8, 9, 10):  # two twigs on each of the stem's top nodes
        for side in (-1, 1):
            positions.append([0.1 + 0.2 * side, 0.1 * side, positions[node][2] + 0.15])
            parents.append(node)
    return np.array(positions, float), np.array(parents, np.int64)


def test_a_knee_in_the_stem_above_the_trunk_top_is_straightened():
    """The stem's nodes between the fork and the knee's far side move onto one straight line (the stem
    then turns at most 45 degrees anywhere); the lateral and the twigs stay, the trunk stays, nothing is
    re-linked."""
    from tree_growth.core import box, structure
    volume = box(center=(0, 0, 2.0), size=(3, 3, 4), resolution=40)
    positions, parents = _kneed_stem()
    skeleton = Skeleton(positions, parents.astype(np.int32), pf._radii(volume, positions, parents))
    assert list(structure.stem(skeleton)[:8]) == list(range(8)) and structure.stem_kink(skeleton) > 90
    moved = pf.straighten_stem(volume, positions, parents)
    after = Skeleton(moved, parents.astype(np.int32), skeleton.radii)
    assert structure.stem_kink(after) < 45.0, structure.stem_kink(after)
    np.testing.assert_array_equal(moved[:3], positions[:3])          # the trunk up to its fork
    np.testing.assert_array_equal(moved[11:13], positions[11:13])    # the lateral from the fork
    assert np.linalg.norm(moved[13:] - positions[13:], axis=1).max() < 0.1  # twigs follow their nodes' small moves
    assert np.abs(moved[3:6, 0]).max() < 0.3                         # the level run is gone


def test_a_stem_knee_is_not_straightened_through_a_hole_in_the_crown():
    """The same knee in a crown with a hole where the straightest line would run: the stem keeps out of
    the hole (its old path went round it) and no more of the tree lies outside the crown."""
    from tree_growth.core import box
    from tree_growth.core.volume import VoxelGrid
    volume = box(center=(0, 0, 2.0), size=(3, 3, 4), resolution=40)
    cells = np.argwhere(np.ones(volume.occupancy.shape, bool))
    centres = volume.origin + (cells + 0.5) * volume.voxel_size
    occupancy = volume.occupancy.copy()
    occupancy[tuple(cells[np.linalg.norm(centres - [0.04, 0.0, 1.25], axis=1) < 0.16].T)] = False
    holed = VoxelGrid(occupancy, volume.origin, volume.voxel_size)
    positions, parents = _kneed_stem()
    assert pf._inside_or_below(holed, positions).all()  # (the old tree runs round the hole)
    straight = pf.straighten_stem(volume, positions, parents)
    assert not pf._inside_or_below(holed, straight[3:7]).all()  # (without the hole the line runs through it)
    moved = pf.straighten_stem(holed, positions, parents)
    assert pf._outside_length(holed, moved, parents) <= pf._outside_length(holed, positions, parents) + \
        holed.voxel_size
    assert pf._inside_or_below(holed, moved[3:8]).all()


@pytest.mark.parametrize("crown, seed", [("ellipsoid", 0), ("leaning", 2)])
def test_the_stem_runs_on_from_the_trunk_top_without_a_knee(crown, seed):
    """Heavy particles sliding along a crown's curved bottom under the funnel ran level and met in a T,
    so the stem ran out level under the crown and turned back up into it: stem kink 130 degrees on the
    gallery's ellipsoid at seed 0, 73 on the leaning capsule at seed 2. The stem is now straightened
    there (27, 28), and no more of the tree lies outside the crown."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = ellipsoid(center=(0, 0, 3.0), size=(3, 3, 3), resolution=96) if crown == "ellipsoid" \
        else novel_crown(crown, 96)
    skeleton = grow_tree(volume, "particle_flow", seed)[0]  # (the pipeline's radii: the stem follows the wood)
    assert structure.stem_kink(skeleton) < 45.0, structure.stem_kink(skeleton)
    assert structure.inside_fraction(volume, skeleton) >= 0.99


def _whorl(limbs=5):
    """A trunk up to a fork at z = 2 with ``limbs`` two-segment limbs leaving it at once."""
    positions = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]
    parents = [-1, 0, 1]
    for k in range(limbs):
        a = 2 * np.pi * k / limbs
        direction = np.array([0.6 * np.cos(a), 0.6 * np.sin(a), 0.8])
        positions += [positions[2] + 0.3 * direction, positions[2] + 0.6 * direction]
        parents += [2, len(positions) - 2]
    return np.array(positions, float), np.array(parents, np.int64)


def test_a_whorl_at_the_trunk_top_splits_into_at_most_three_limbs():
    """Five limbs leaving the trunk's fork at one point: the two most alike join first in a new joint on
    their way, and so on, until the fork has three; every limb keeps its nodes where they were, and each
    new joint lies between the fork and the limbs it carries."""
    from tree_growth.core import box, structure
    volume = box(center=(0, 0, 2.0), size=(3, 3, 4), resolution=40)
    positions, parents = _whorl(5)
    split, new_parents = pf.split_trunk_whorl(volume, positions, parents)
    skeleton = Skeleton(split, new_parents)
    fork, children = structure.trunk_fork(skeleton)
    assert children == 3 and np.allclose(split[fork], positions[2])
    assert len(split) == len(positions) + 2  # (two joints: 5 -> 4 -> 3 limbs)
    tips = lambda p, s: sorted(map(tuple, np.round(p[s.tips()], 9)))  # noqa: E731
    assert tips(split, skeleton) == tips(positions, Skeleton(positions, parents.astype(np.int32)))
    joints = [k for k in np.flatnonzero(new_parents == fork) if skeleton.child_counts()[k] == 2]
    assert len(joints) == 2
    for joint in joints:
        kids = np.flatnonzero(new_parents == joint)
        assert np.linalg.norm(split[joint] - split[fork]) < np.linalg.norm(split[kids] - split[fork], axis=1).min()


def test_a_fork_of_three_limbs_is_not_split():
    from tree_growth.core import box
    volume = box(center=(0, 0, 2.0), size=(3, 3, 4), resolution=40)
    positions, parents = _whorl(3)
    split, new_parents = pf.split_trunk_whorl(volume, positions, parents)
    np.testing.assert_array_equal(split, positions)
    np.testing.assert_array_equal(new_parents, parents)


@pytest.mark.parametrize("crown, seed, before", [("ground", 2, 7), ("hourglass", 2, 5)])
def test_the_trunk_top_is_no_whorl(crown, seed, before):
    """The relaxing's unhooking grafted hairpinned limbs onto the trunk's fork: 7 limbs left it on the crown
    on the ground at seed 2, 5 on the hourglass (``before``); at most three now."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    skeleton = grow_tree(novel_crown(crown, 96), "particle_flow", seed)[0]
    assert structure.trunk_fork(skeleton)[1] <= 3, (before, structure.trunk_fork(skeleton))


def _limb_out_of_a_box(out_by):
    """A trunk into a 2 m box (voxels 0.05 m) and a limb to the box's +x side whose tip lies
    ``out_by`` voxels beyond it."""
    from tree_growth.core import box
    volume = box(center=(0, 0, 2.0), size=(2, 2, 2), resolution=40)
    h = volume.voxel_size
    side = volume.occupied_bounds()[1][0]
    positions = np.array([[0, 0, 0], [0, 0, 0.5], [0, 0, 1.2], [0.3, 0, 1.5], [0.0, 0.3, 1.6],
                          [0.6, 0, 1.8], [side + out_by * h, 0, 2.0]], float)
    parents = np.array([-1, 0, 1, 2, 2, 3, 5], np.int64)
    return volume, positions, parents


@pytest.mark.parametrize("out_by, moves", [(2.0, True), (8.0, False)])
def test_a_twig_just_outside_the_crown_moves_in(out_by, moves):
    """A node two voxels out of the crown moves onto the nearest inside voxel's centre; one eight voxels
    out stays (it is not grazing the surface, it is out); no other node moves."""
    volume, positions, parents = _limb_out_of_a_box(out_by)
    assert not volume.contains(positions[6:7])[0]
    moved, new_parents = pf.nudge_inside(volume, positions, parents)
    np.testing.assert_array_equal(new_parents, parents)
    np.testing.assert_array_equal(moved[:6], positions[:6])
    assert volume.contains(moved[6:7])[0] == moves
    if moves:
        assert np.linalg.norm(moved[6] - positions[6]) < 3.0 * volume.voxel_size


def test_a_chord_across_a_notch_in_the_crown_gets_a_node_inside():
    """A twig whose two ends lie inside but whose straight segment cuts across a notch in the crown's
    side gets a node where it cuts out, moved into the crown: less of it lies outside."""
    from tree_growth.core import box
    from tree_growth.core.volume import VoxelGrid
    volume = box(center=(0, 0, 2.0), size=(2, 2, 2), resolution=40)
    cells = np.argwhere(np.ones(volume.occupancy.shape, bool))
    centres = volume.origin + (cells + 0.5) * volume.voxel_size
    occupancy = volume.occupancy.copy()
    notch = (np.abs(centres[:, 1]) < 0.08) & (centres[:, 0] > 0.88) & (np.abs(centres[:, 2] - 2.0) < 0.5)
    occupancy[tuple(cells[notch].T)] = False
    notched = VoxelGrid(occupancy, volume.origin, volume.voxel_size)
    positions = np.array([[0, 0, 0], [0, 0, 0.5], [0, 0, 1.2], [0.3, 0, 1.5], [0.0, 0.3, 1.6],
                          [0.93, -0.15, 2.0], [0.93, 0.15, 2.05]], float)
    parents = np.array([-1, 0, 1, 2, 2, 3, 5], np.int64)
    assert pf._inside_or_below(notched, positions).all()
    moved, new_parents = pf.nudge_inside(notched, positions, parents)
    assert len(moved) == len(positions) + 1
    assert pf._inside_or_below(notched, moved).all()
    assert pf._outside_length(notched, moved, new_parents) < 0.5 * pf._outside_length(notched, positions, parents)


def _body_on_legs(belly=2.0, legs_at=0.85, half=0.1):
    """A 2 m body from z = ``belly`` to 3 on four legs (``2 half`` thick, their axes ``legs_at`` off the
    centre in x and y) down to z = 1 (voxels 0.05 m)."""
    from tree_growth.core import box
    from tree_growth.core.volume import VoxelGrid
    grid = box(center=(0, 0, 2.0), size=(2, 2, 2), resolution=40)
    cells = np.argwhere(np.ones(grid.occupancy.shape, bool))
    c = grid.origin + (cells + 0.5) * grid.voxel_size
    legs = (np.abs(np.abs(c[:, 0]) - legs_at) < half) & (np.abs(np.abs(c[:, 1]) - legs_at) < half)
    occupancy = grid.occupancy.copy()
    occupancy[tuple(cells[(c[:, 2] < belly) & ~legs].T)] = False
    return VoxelGrid(occupancy, grid.origin, grid.voxel_size)


def _dog_on_legs():
    """A body from z = 1.8 to 3 on four 0.3 m legs down to z = 1: its belly lies at 0.4 of the crown's
    height (the novel dog's and the chair's seat do too)."""
    return _body_on_legs(belly=1.8, legs_at=0.8, half=0.15)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_stem_of_a_body_on_legs_rises_into_its_belly_not_up_a_leg(seed):
    """Where the belly over the trunk lies at 0.4 of the crown's height, particles near the axis leave
    through it: the trunk's thickest limb enters the crown there, so the stem rises as one to the body;
    (with exits only up to 0.35 of the height the thickest limbs climbed two legs in a U, as on the
    novel dog and chair)."""
    from tree_growth.core import structure
    volume = _dog_on_legs()
    skeleton = run(volume=volume, seed=seed)[0]
    positions, parents = skeleton.positions, skeleton.parents.astype(np.int64)
    radii = pf._radii(volume, positions, parents)
    fork = structure.trunk_fork(skeleton)[0]
    start, index = skeleton.children()
    kids = index[start[fork]:start[fork + 1]]
    way = pf._way_in(volume, positions, start, index, radii, kids[np.argmax(radii[kids])])
    entry = positions[way[-1]]
    assert entry[2] > 1.7 and np.hypot(entry[0], entry[1]) < 0.5, entry


def _fork_under_the_body(fork_z):
    """A trunk to a fork at ``fork_z`` and two thick limbs rising side by side (0.2 m apart) through the air
    between the legs into the body, each forking into two twigs there."""
    positions = [[0, 0, 0], [0, 0, fork_z / 2], [0, 0, fork_z]]
    parents = [-1, 0, 1]
    for side in (-1, 1):
        below = 2
        for z in np.arange(fork_z + 0.2, 2.31, 0.2):
            positions.append([0.1 * side, 0.0, z])
            parents.append(below)
            below = len(positions) - 1
        for twig in (-1, 1):
            positions.append([0.1 * side + 0.3 * twig, 0.3 * side, 2.6])
            parents.append(below)
    return np.array(positions, float), np.array(parents, np.int64)


def test_a_fork_under_a_body_on_legs_rises_to_meet_it():
    """Two thick limbs from a fork under the crown's bottom rose side by side through the air between its
    legs into its body: the trunk now rises on to a fork just under the body, the limbs run from there into
    it at most the limb angle off the vertical, and less of the tree lies out of the crown."""
    from tree_growth.core import structure
    volume = _body_on_legs()
    positions, parents = _fork_under_the_body(0.8)
    raised, new_parents = pf.raise_trunk_fork(volume, positions, parents, 50.0, 0.2)
    fork, children = structure.trunk_fork(Skeleton(raised, new_parents))
    assert children == 2 and raised[fork, 2] > 1.5, raised[fork]
    np.testing.assert_allclose(raised[fork, :2], 0.0)
    assert pf._outside_length(volume, raised, new_parents) < pf._outside_length(volume, positions, parents) - 0.5
    arms = raised[new_parents == fork] - raised[fork]
    assert np.degrees(np.arctan2(np.hypot(arms[:, 0], arms[:, 1]), arms[:, 2])).max() <= 50.0 + 1e-6


def _leaves_alone(step, *arguments):
    """``step`` on the limbs from a fork just under the body on legs gives back the same tree."""
    volume = _body_on_legs()
    positions, parents = _fork_under_the_body(1.9)
    after, new_parents = step(volume, positions, parents, *arguments)
    np.testing.assert_array_equal(after, positions)
    np.testing.assert_array_equal(new_parents, parents)


def test_a_fork_whose_limbs_enter_the_crown_at_once_stays():
    """The same limbs from a fork just under the body: nothing to gain, nothing moves."""
    _leaves_alone(pf.raise_trunk_fork, 50.0, 0.2)


def _wire_then_twin_limbs():
    """A trunk to a fork at z = 0.8 that sends only a wire to a leg (to (0.85, 0.85, 1.3)); 10 cm higher the
    stem forks into two thick limbs rising side by side (0.2 m apart) through the air into the body at z = 2,
    each forking into three twigs there (the chair's twin stems)."""
    positions = [[0, 0, 0], [0, 0, 0.4], [0, 0, 0.8], [0.4, 0.4, 0.9], [0.85, 0.85, 1.3], [0, 0, 0.9]]
    parents = [-1, 0, 1, 2, 3, 2]
    for side in (-1, 1):
        below = 5
        for z in np.arange(1.1, 2.31, 0.2):
            positions.append([0.1 * side, 0.0, z])
            parents.append(below)
            below = len(positions) - 1
        for twig in (-1, 0, 1):
            positions.append([0.1 * side + 0.3 * twig, 0.3 * side, 2.6])
            parents.append(below)
    return np.array(positions, float), np.array(parents, np.int64)


def test_twin_limbs_over_a_fork_that_sends_only_a_wire_aside_rise_on_one_trunk():
    """The trunk's first fork sends only a thin wire to a leg and the stem forks into two thick limbs just
    above it: that second fork is the one raised, to under the body; the wire keeps its place, hanging from
    the trunk, and less of the tree lies out of the crown."""
    from tree_growth.core import structure
    volume = _body_on_legs()
    positions, parents = _wire_then_twin_limbs()
    raised, new_parents = pf.raise_trunk_fork(volume, positions, parents, 50.0, 0.2)
    skeleton = Skeleton(raised, new_parents)
    counts = skeleton.child_counts()
    forks = np.flatnonzero((counts > 1) & (raised[:, 2] < 2.2))  # (not the twigs' forks in the body)
    assert raised[forks, 2].max() > 1.5 and counts[forks[np.argmax(raised[forks, 2])]] == 2, raised[forks]
    for wire_node in positions[3:5]:
        assert np.any(np.all(np.isclose(raised, wire_node), axis=1)), wire_node
    assert pf._outside_length(volume, raised, new_parents) < pf._outside_length(volume, positions, parents) - 0.5


def test_the_wind_swept_trunk_forks_at_the_crown_not_half_way_up():
    """The wind-swept crown: the trunk forked 0.73-0.80 m under the crown's bottom on three of seeds 0-5 and
    two thick limbs rose apart through the air into it; now at most one of them forks more than 0.35 m
    under it (measured 0.19-0.34 m, and 0.87 at seed 2)."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown("windswept", 96)
    under = []
    for seed in range(6):
        skeleton = grow_tree(volume, "particle_flow", seed)[0]
        under.append(volume.occupied_bounds()[0][2] - skeleton.positions[structure.trunk_fork(skeleton)[0], 2])
    assert sum(depth > 0.35 for depth in under) <= 1, under


def _wires_under_the_body():
    """A trunk to a fork at z = 0.8 (under the crown's bottom at 1), a limb from it into a leg, and three
    trails from it falling side by side (0.3 m off the axis) through the air between the legs from the
    body's underside at z = 2, each forking into two twigs in the body."""
    positions = [[0, 0, 0], [0, 0, 0.4], [0, 0, 0.8], [0.4, 0.4, 0.9], [0.85, 0.85, 1.2], [0.85, 0.85, 1.6]]
    parents = [-1, 0, 1, 2, 3, 4]
    for x, y in ((0.3, 0.0), (-0.3, 0.0), (0.0, 0.3)):
        below = 2
        for z in np.arange(0.9, 2.11, 0.1):
            positions.append([x, y, z])
            parents.append(below)
            below = len(positions) - 1
        for twig in (-1, 1):
            positions.append([x + 0.2 * twig, y + 0.1, 2.5])
            parents.append(below)
    return np.array(positions, float), np.array(parents, np.int64)


def _air_crossings(volume, positions, parents, z):
    """Segments that cross the height z out of the crown."""
    a, b = positions[parents[1:]], positions[1:]
    cross = (np.minimum(a[:, 2], b[:, 2]) < z) & (np.maximum(a[:, 2], b[:, 2]) >= z)
    t = (z - a[cross, 2]) / (b[cross, 2] - a[cross, 2])
    at = a[cross] + t[:, None] * (b[cross] - a[cross])
    return int(np.count_nonzero(~volume.contains(at)))


def test_trails_falling_side_by_side_from_an_underside_gather_into_one_limb():
    """Three trails fell side by side through the air from a body's underside to the fork below its legs
    (three wires): they now reach the body from one limb rising from the fork, in Y joints whose arms
    rise at most the limb angle off the vertical; the wood in the body and the limb into the leg stay
    where they were, and far less of the tree lies out of the crown."""
    volume = _body_on_legs()
    positions, parents = _wires_under_the_body()
    assert _air_crossings(volume, positions, parents, 1.5) == 3
    gathered, new_parents = pf.gather_drops(volume, positions, parents, 50.0, 0.1)
    assert _air_crossings(volume, gathered, new_parents, 1.5) == 1
    assert pf._outside_length(volume, gathered, new_parents) < pf._outside_length(volume, positions, parents) - 1.0
    kept = positions[(positions[:, 2] >= 2.1) | (np.arange(len(positions)) < 6)]
    assert all(np.any(np.all(np.isclose(gathered, p), axis=1)) for p in kept)
    skeleton = Skeleton(gathered, new_parents)
    assert len(skeleton.tips()) == len(Skeleton(positions, parents.astype(np.int32)).tips())
    arms = gathered[1:] - gathered[new_parents[1:]]
    joints = np.flatnonzero(skeleton.child_counts() > 1)
    at_joint = np.isin(new_parents[1:], joints[gathered[joints, 2] > 1.0])
    off_vertical = np.degrees(np.arctan2(np.hypot(arms[:, 0], arms[:, 1]), arms[:, 2]))
    assert at_joint.any() and off_vertical[at_joint & (gathered[1:, 2] <= 2.1 + 1e-9)].max() <= 50.0 + 1e-6


def test_a_single_limb_into_the_crown_is_not_gathered():
    """A limb that enters the crown at once from the fork (no wires in the air): nothing changes."""
    _leaves_alone(pf.gather_drops, 50.0, 0.1)


def test_thin_wood_under_a_parent_added_after_it_stays_where_it_is(monkeypatch):
    """raise_trunk_fork hangs thin limbs on its new stem, whose nodes come last: _thin_follows read
    such a parent's move from memory it had not written (np.empty), and a tree now and then came out
    NaN or changed with the process's history. Run as Python with np.empty poisoned, so that a read
    of unwritten memory shows."""
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.0, 1.5], [0.0, 0.0, 1.5]])
    parents = np.array([-1, 0, 3, 1])  # node 2 hangs from node 3, added after it
    before = pos.copy()
    pos[1, 0] = 0.2  # the trunk moved; its thin child (node 3) follows, node 2 only through node 3
    monkeypatch.setattr(np, "empty", lambda shape, dtype=float: np.full(shape, np.nan, dtype))
    pf._thin_follows.py_func(pos, parents, np.zeros(4), np.zeros(4, np.bool_), before, np.zeros(4, np.bool_),
                             np.ones((1, 1, 1), np.bool_), np.zeros(3), 1.0, 0.0, 0.5)
    assert np.isfinite(pos).all()
    assert pos[3, 0] == pytest.approx(0.1)  # half the trunk's move
    assert np.array_equal(pos[2], before[2])  # its parent's move was not yet known: it stays
