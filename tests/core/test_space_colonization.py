"""Space colonization: the tree fills its crown, follows formula 2, and is reproducible."""

import numpy as np
import pytest

from support import covered_fraction, crown_inside_fraction, load_obj, pompom, shared_mesh, shared_mesh_params
from tree_growth.core import VoxelGrid, ellipsoid, grow as core_grow, GENERATORS, structure, voxelize
from tree_growth.core.pipeline import grow_tree
from tree_growth.core.generators import common
from tree_growth.core.generators import space_colonization as sc
from tree_growth.core.generators.params import make



def torus(major=1.0, minor=0.4, center=(0.0, 0.0, 3.0), resolution=80, upright=False):
    """A torus VoxelGrid from its implicit function (lying flat, or standing in the X-Z plane)."""
    h = 2.0 * (major + minor) / (resolution - 2)
    origin = np.asarray(center) - resolution * h / 2.0
    axes = [origin[k] + (np.arange(resolution) + 0.5) * h - center[k] for k in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    if upright:
        y, z = z, y
    occupancy = (np.sqrt(x * x + y * y) - major) ** 2 + z * z <= minor * minor
    return VoxelGrid(np.broadcast_to(occupancy, (resolution,) * 3), origin, h)


def grow(volume, seed=0, **values):
    return sc.grow(volume, make(sc.Params, **values), np.random.default_rng(seed))


CROWNS = {
    "ellipsoid": lambda: ellipsoid(center=(0, 0, 3), size=(2.7, 2.0, 2.0), resolution=96),
    "big_ellipsoid": lambda: ellipsoid(center=(0, 0, 15), size=(20, 20, 16), resolution=96),
    "torus": lambda: torus(),
    "upright_torus": lambda: torus(upright=True),
}


@pytest.fixture(scope="module")
def trees():
    return {name: (make_volume(), grow(make_volume())) for name, make_volume in CROWNS.items()}


@pytest.mark.parametrize("name", CROWNS)
def test_tree_fills_the_crown(trees, name):
    volume, skeleton = trees[name]
    assert len(skeleton) > 500
    assert crown_inside_fraction(volume, skeleton) >= 0.9
    assert covered_fraction(volume, skeleton) >= 0.9


MESHES = ["suzanne.obj", "stanford-bunny.obj", "spot.obj", "teapot.obj"]


@pytest.mark.parametrize("mesh", shared_mesh_params(*MESHES))
def test_tree_fills_real_meshes(mesh):
    vertices, faces = load_obj(shared_mesh(mesh))
    vertices = (vertices - vertices.min(0)) * (2.0 / np.ptp(vertices, axis=0).max())  # ~2 m, above ground
    vertices[:, 2] += 1.0
    volume = voxelize(vertices, faces, 96)
    skeleton = grow(volume)
    assert crown_inside_fraction(volume, skeleton) >= 0.9
    assert covered_fraction(volume, skeleton) >= 0.9


@pytest.mark.parametrize("name", CROWNS)
def test_parents_before_children_and_depth(trees, name):
    _, skeleton = trees[name]
    skeleton.validate()
    assert skeleton.parents[0] == -1
    assert np.all(skeleton.parents[1:] < np.arange(1, len(skeleton)))
    assert np.array_equal(skeleton.depth[1:], skeleton.depth[skeleton.parents[1:]] + 1)


def _crown_levels(volume, skeleton, params, seed=0):
    """(mask of the nodes grown by colonization, their formula-2 level) for a default tree."""
    trunk = len(sc.prepare(volume, params, np.random.default_rng(seed)).trunk)
    grown = np.arange(len(skeleton)) >= trunk
    if not params.levels_from_crown:
        return grown, skeleton.depth
    level = np.zeros(len(skeleton), np.int64)
    for i in range(trunk, len(skeleton)):  # parents come first
        level[i] = level[skeleton.parents[i]] + 1
    return grown, level


@pytest.fixture(scope="module")
def unrounded():
    """The trees of ``trees`` as the colonization grew them, before their corners were rounded."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sc, "eased_corners", lambda skeleton, crown: skeleton.positions)
        return {name: grow(make_volume()) for name, make_volume in CROWNS.items()}


@pytest.mark.parametrize("name", CROWNS)
def test_rounding_moves_few_nodes_a_little(trees, unrounded, name):
    _, skeleton = trees[name]
    raw = unrounded[name]
    assert np.array_equal(skeleton.parents, raw.parents)
    moved = np.linalg.norm(skeleton.positions - raw.positions, axis=1)
    assert (moved > 0).mean() < 0.01
    assert moved.max() <= 0.5 * raw.segment_lengths().max()


@pytest.mark.parametrize("name", CROWNS)
def test_segment_lengths_follow_formula_2_counted_from_the_crown(unrounded, name):
    volume = CROWNS[name]()
    skeleton = unrounded[name]
    lo, hi = volume.occupied_bounds()
    size = (hi - lo).max()
    p = sc.Params()
    grown, level = _crown_levels(volume, skeleton, p)
    expected = common.branch_length_by_depth(level[grown], p.min_branch_length * size,
                                             p.max_branch_length * size)
    np.testing.assert_allclose(skeleton.segment_lengths()[grown[1:]], expected, rtol=1e-9)
    assert level.max() > 12  # the short crown lengths are really reached
    # limbs are long: the first crown levels have (nearly) the longest segments
    assert expected[level[grown] <= 3].min() > 0.9 * p.max_branch_length * size


def test_thesis_rule_counts_formula_2_levels_from_the_root():
    volume = ellipsoid(center=(0, 0, 3), size=(2.7, 2.0, 2.0), resolution=64)
    p = sc.thesis_params(attraction_points=800)
    skeleton = sc.grow(volume, p, np.random.default_rng(0))
    lo, hi = volume.occupied_bounds()
    size = (hi - lo).max()
    grown, level = _crown_levels(volume, skeleton, p)
    expected = common.branch_length_by_depth(level[grown], p.min_branch_length * size,
                                             p.max_branch_length * size)
    np.testing.assert_allclose(skeleton.segment_lengths()[grown[1:]], expected, rtol=1e-9)
    # the thesis' trunk ends where the crown begins: nothing of it goes on up inside
    trunk = ~grown
    assert skeleton.positions[trunk, 2].max() <= lo[2] + 0.1 * size


def test_limbs_leave_the_trunk_spread_along_its_upper_part(trees):
    volume, skeleton = trees["ellipsoid"]
    grown, _ = _crown_levels(volume, skeleton, sc.Params())
    trunk = np.flatnonzero(~grown)
    starts = np.flatnonzero(grown & np.isin(skeleton.parents, trunk))
    fork_heights = skeleton.positions[skeleton.parents[starts], 2]
    lo, hi = volume.occupied_bounds()
    # limbs leave from several trunk nodes over a good part of the crown's height, not one point
    assert len(np.unique(skeleton.parents[starts])) >= 4
    assert np.ptp(fork_heights) > 0.2 * (hi[2] - lo[2])


def test_one_hundred_points_grow_a_sparse_but_complete_tree():
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64)
    skeleton = grow(volume, attraction_points=100)
    lo, hi = volume.occupied_bounds()
    assert len(skeleton) > 200
    # it reaches up to the crown's top and out to its sides
    assert skeleton.positions[:, 2].max() > hi[2] - 0.25 * (hi[2] - lo[2])
    assert np.ptp(skeleton.positions[:, 0]) > 0.6 * (hi[0] - lo[0])


@pytest.mark.parametrize("name", CROWNS)
def test_no_node_grows_into_an_occupied_spot(trees, name):
    volume, skeleton = trees[name]
    lengths = np.concatenate([[np.inf], skeleton.segment_lengths()])
    pos = skeleton.positions
    for i in range(1, len(pos), 7):
        nearest_earlier = np.sqrt(((pos[:i] - pos[i]) ** 2).sum(1).min())
        assert nearest_earlier >= sc.Params().min_spacing * lengths[i] * (1 - 1e-9)


def test_root_on_the_ground_and_trunk_grows_up(trees):
    volume, skeleton = trees["ellipsoid"]
    ground, root = common.ground_and_root(volume, sc.Params().trunk_length)
    np.testing.assert_allclose(skeleton.positions[0], root)
    assert ground == 0.0
    first = skeleton.positions[skeleton.parents == 0][0] - root
    assert first[2] / np.linalg.norm(first) > 0.99
    # The trunk reaches the crown: nodes exist above the crown's bottom.
    assert skeleton.positions[:, 2].max() > volume.occupied_bounds()[0][2] + 1.0


def test_trunk_length_sets_the_ground_under_a_low_crown():
    volume = ellipsoid(center=(0, 0, 0), size=(2, 2, 2), resolution=48)
    skeleton = grow(volume, trunk_length=1.5, attraction_points=500)
    bottom = volume.occupied_bounds()[0][2]
    assert skeleton.positions[0, 2] == pytest.approx(bottom - 1.5)
    assert skeleton.positions[:, 2].min() == pytest.approx(bottom - 1.5)


def test_same_seed_same_tree_other_seed_other_tree():
    volume = CROWNS["torus"]()
    a, b, c = grow(volume, seed=7), grow(volume, seed=7), grow(volume, seed=8)
    for name in ("positions", "parents", "depth", "radii"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert len(a) != len(c) or not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize("values", [
    dict(attraction_points=400),
    dict(attraction_points=300, tropism=(0.0, 0.3, -0.4), min_spacing=0.6),
    dict(attraction_points=500, influence_radius=0.3, kill_distance=0.05, max_nodes=700),
    dict(attraction_points=600, growth="every_node"),
    dict(attraction_points=600, apical_control=0.9, vigor=6.0, straightness=0.0, stay_inside=False),
])
def test_grid_version_equals_reference(values):
    volume = CROWNS["upright_torus"]() if "tropism" in values else CROWNS["ellipsoid"]()
    params = make(sc.Params, **values)
    fast, fast_iterations = sc.grow_with_stats(volume, params, np.random.default_rng(3))
    slow, slow_iterations = sc.grow_with_stats(volume, params, np.random.default_rng(3), use_reference=True)
    assert len(fast) > 100
    assert fast_iterations == slow_iterations
    assert fast.equals(slow)  # bit for bit


def test_max_nodes_is_respected():
    skeleton = grow(CROWNS["ellipsoid"](), max_nodes=150)
    assert len(skeleton) == 150
    assert len(grow(CROWNS["ellipsoid"](), max_nodes=2)) == 2


def test_tropism_bends_the_crown():
    volume = CROWNS["big_ellipsoid"]()
    def mean_dz(skeleton):
        v = skeleton.segment_vectors()
        return float((v[:, 2] / np.linalg.norm(v, axis=1)).mean())
    assert mean_dz(grow(volume, tropism=(0, 0, -0.6))) < mean_dz(grow(volume)) < mean_dz(grow(volume, tropism=(0, 0, 0.6)))


def test_stall_stops_a_branch_that_never_reaches_its_point():
    # One point straight above the root; a sideways tropism keeps the tip from reaching it,
    # so no point is ever used up and the run must end after stall_iterations.
    points = np.array([[0.0, 0.0, 5.0]])
    for stall in (4, 9):
        pos, parents, depth, iterations = sc._colonize_grid(
            points, np.zeros((1, 3)), np.array([-1], np.int32), np.zeros(1, np.int32), 10.0, 0.01, 0.1, 0.1,
            np.array([1.0, 0.0, 0.0]), 0.3, 1000, stall, 2.0, 1.0, 0.0,
            np.zeros((0, 0, 0), np.uint8), np.zeros(3), 1.0, 1, 0.5, 1.0, -2.0, common.Progress())
        assert iterations == stall
        assert len(pos) == stall + 1


def test_registry_and_core_grow():
    assert GENERATORS["space_colonization"] is sc.Params
    volume = CROWNS["ellipsoid"]()
    a = core_grow(volume, generator="space_colonization", seed=5, attraction_points=300)
    b = sc.grow(volume, make(sc.Params, attraction_points=300), np.random.default_rng(5))
    assert a.equals(b)
    assert np.all(a.radii > 0) and a.radii[0] > a.radii[a.tips()].max()


@pytest.mark.parametrize("values, message", [
    (dict(attraction_points=10), "attraction_points"),
    (dict(attraction_points=99), "attraction_points"),
    (dict(attraction_points=2_000_000), "attraction_points"),
    (dict(influence_radius=float("nan")), "influence_radius"),
    (dict(kill_distance=0.2, influence_radius=0.1), "kill_distance"),
    (dict(min_branch_length=0.05, max_branch_length=0.02), "min_branch_length"),
    (dict(tropism=(0.0, 0.0, 5.0)), "tropism"),
    (dict(max_nodes=0), "max_nodes"),
    (dict(no_such_parameter=1), "no_such_parameter"),
])
def test_bad_parameters_raise(values, message):
    with pytest.raises(ValueError, match=message):
        core_grow(CROWNS["ellipsoid"](), generator="space_colonization", **values)


def test_every_parameter_has_a_tooltip_and_range():
    from tree_growth.core.generators.params import describe
    for name, default, meta in describe(sc.Params):
        assert len(meta["doc"]) > 20, name
        if isinstance(default, bool):
            continue
        if meta["choices"]:
            assert default in meta["choices"], name
            continue
        assert meta["min"] is not None and meta["max"] is not None, name
    assert dict((n, m["unit"]) for n, _, m in describe(sc.Params))["trunk_length"] == "LENGTH"


# -- natural forks, a straight trunk, resource growth (Palubicki et al. 2009) ------------------
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def seeded():
    """(crown, seed) -> (volume, skeleton with the pipeline's radii) at the defaults."""
    out = {}
    for name, make_volume in CROWNS.items():
        volume = make_volume()
        for seed in SEEDS:
            out[name, seed] = (volume, grow_tree(volume, "space_colonization", seed)[0])
    return out


def test_side_branches_leave_at_natural_angles(seeded):
    for key, (volume, skeleton) in seeded.items():
        first = structure.fork_angles(skeleton, 0.2)
        chord = structure.fork_angles(skeleton, 0.2, along=4)
        assert len(first) >= 5, key
        # the thesis' rule leaves at 80-90 degrees (straight at the points beside the trunk)
        assert 35.0 < np.median(first) < 65.0, (key, np.median(first))
        assert 35.0 < np.median(chord) < 65.0, (key, np.median(chord))


def test_no_thick_limb_through_another_and_no_die_out(seeded):
    for key, (volume, skeleton) in seeded.items():
        m = structure.measure(volume, skeleton)
        assert m["limb_through_limb"] == 0.0, (key, m)
        assert m["crown_fill"] >= 0.95, (key, m)
        assert m["inside_fraction"] >= 0.98, (key, m)


def test_no_narrow_crotch_at_a_crowded_trunk_top():
    """Under a lying ellipsoid's low roof many limbs leave the trunk's top close together. Two thick
    limbs whose fork is narrower than about 32 degrees run inside each other's bark for a while (with
    the old min_fork_angle of 0.5 rad, 29 degrees: 0.028 and 0.014 of the thick length on seeds 0
    and 4; on the gallery's 15 crowns 17 of 240 trees); at the default none does, and the crown
    stays filled."""
    volume = ellipsoid(center=(0, 0, 2.0), size=(3.0, 1.1, 1.0), resolution=96)
    assert sc.Params().min_fork_angle > 0.56  # 32 degrees
    narrow, default = [], []
    for seed in range(6):
        narrow.append(structure.limb_through_limb(grow_tree(volume, "space_colonization", seed,
                                                            params={"min_fork_angle": 0.5})[0]))
        tree = grow_tree(volume, "space_colonization", seed)[0]
        m = structure.measure(volume, tree)
        default.append(m["limb_through_limb"])
        assert m["crown_fill"] >= 0.95 and m["inside_fraction"] >= 0.98, (seed, m)
    assert max(narrow) > 0.01, narrow
    assert max(default) == 0.0, default


def test_a_ring_crown_gets_a_straight_trunk_that_forks_under_it(seeded):
    for seed in SEEDS:
        volume, skeleton = seeded["torus", seed]
        fork, children = structure.trunk_fork(skeleton)
        assert structure.trunk_lean(skeleton) < 1.0, seed
        assert children >= 3, seed  # limbs to every side of the ring, not one slanted pole
        assert skeleton.positions[fork, 2] < volume.occupied_bounds()[0][2]
    # the thesis' trunk slants to the ring's nearest part instead
    thesis = sc.grow(CROWNS["torus"](), make(sc.Params, ring_fork=False), np.random.default_rng(0))
    thesis.radii = np.ones(len(thesis))
    assert structure.trunk_lean(thesis) > 10.0


def test_ring_limbs_spread_around_the_root():
    volume = CROWNS["torus"]()
    root = np.array([0.0, 0.0, 0.0])
    fork, targets = sc.ring_limbs(volume, root, phase=0.3)
    assert len(targets) == sc.RING_LIMBS
    azimuth = np.sort(np.arctan2(targets[:, 1], targets[:, 0]))
    gaps = np.diff(np.concatenate([azimuth, azimuth[:1] + 2 * np.pi]))
    assert gaps.min() > 0.6 * 2 * np.pi / sc.RING_LIMBS  # one limb to each quarter of the ring
    assert np.all(volume.contains(targets))
    assert fork[:2] == pytest.approx(root[:2]) and 0.0 < fork[2] < targets[:, 2].min()


def _y_tree():
    """Root 0 - 1, node 1 forks into a leader 2 (-> 3) and a side branch 4 (-> 5, 6)."""
    parent = np.array([-1, 0, 1, 2, 1, 4, 4], np.int32)
    child = np.full(7, -1, np.int32)
    sibling = np.full(7, -1, np.int32)
    for i in range(1, 7):
        sibling[i], child[parent[i]] = child[parent[i]], i
    return parent, child, sibling


@pytest.mark.parametrize("apical", [0.3, 0.5, 0.8])
def test_borchert_honda_allocation_shares_by_apical_control_and_light(apical):
    parent, child, sibling = _y_tree()
    lit = np.array([0, 0, 0, 1, 0, 1, 1], np.int64)  # the three tips have free space
    bud = np.zeros(7)
    sc._allocate(7, parent, child, sibling, lit, apical, 2.0, np.empty(7), np.empty(7), bud)
    total = 2.0 * 3  # vigour x the light at the root
    main = total * apical * 1 / (apical * 1 + (1 - apical) * 2)  # the leader has 1 lit bud, the side 2
    assert bud.sum() == pytest.approx(total)
    assert bud[3] == pytest.approx(main)
    # node 4's fork splits again: its oldest child 5 is that limb's main axis
    assert bud[5] == pytest.approx((total - main) * apical)
    assert bud[6] == pytest.approx((total - main) * (1 - apical))
    assert np.all(bud[[0, 1, 2, 4]] == 0.0)


def test_apical_control_makes_main_axes_dominate():
    volume = CROWNS["ellipsoid"]()

    # strong apical control: the tree's main axis (the oldest child at every fork) takes most of
    # the wood; weak control spreads it over the side branches
    shares = []
    for apical in (0.35, 0.75):
        skeleton = grow(volume, attraction_points=1500, apical_control=apical)
        lengths = np.concatenate([[0.0], skeleton.segment_lengths()])
        wood = lengths.copy()
        for i in range(len(skeleton) - 1, 0, -1):
            wood[skeleton.parents[i]] += wood[i]
        start, index = skeleton.children()
        node, axis = 0, 0.0
        while start[node + 1] > start[node]:
            node = int(index[start[node]])  # the oldest child: the main axis
            axis += lengths[node]
        shares.append(axis / wood[0])
    assert shares[1] > 1.2 * shares[0], shares


def test_every_node_growth_is_the_thesis_rule_bit_for_bit():
    """The thesis' rules grow the trees the code grew before this work (hashes taken then)."""
    import hashlib
    volume = ellipsoid(center=(0, 0, 3), size=(2.7, 2.0, 2.0), resolution=64)
    expected = {0: (39, "67a27c2f581d4263"), 1: (3045, "7755087049c30c33")}
    for seed, (nodes, digest) in expected.items():
        skeleton = sc.grow(volume, sc.thesis_params(attraction_points=800), np.random.default_rng(seed))
        h = hashlib.sha256()
        h.update(skeleton.parents.astype("<i4").tobytes())
        h.update(np.round(skeleton.positions / 1e-6).astype("<i8").tobytes())
        assert (len(skeleton), h.hexdigest()[:16]) == (nodes, digest), seed


def test_many_points_make_a_denser_crown_not_a_broom():
    volume = CROWNS["ellipsoid"]()
    sparse = grow_tree(volume, "space_colonization", 0, params={"attraction_points": 2000})[0]
    dense = grow_tree(volume, "space_colonization", 0, params={"attraction_points": 20000})[0]
    assert len(dense.tips()) > 1.5 * len(sparse.tips())
    for skeleton in (sparse, dense):
        angles = structure.fork_angles(skeleton, 0.05)
        assert 35.0 < np.median(angles) < 65.0
        assert structure.limb_through_limb(skeleton) == 0.0
    # forks everywhere, not long parallel strands: a fork at least every few nodes
    assert np.count_nonzero(dense.child_counts() >= 2) > 0.15 * len(dense.tips())


def _thick_coil(skeleton, thick=0.15, back=8):
    """Length share of the thick segments (radius >= thick x the base) turned more than ~107
    degrees from the segment ``back`` steps up their own limb: main limbs winding into coils."""
    n = len(skeleton)
    anc = np.arange(n)
    for _ in range(back):
        anc = np.maximum(skeleton.parents[np.maximum(anc, 0)], 0)
    nodes = np.arange(1, n)
    a = anc[nodes]
    own = skeleton.positions[nodes] - skeleton.positions[skeleton.parents[nodes]]
    old = skeleton.positions[a] - skeleton.positions[skeleton.parents[np.maximum(a, 1)]]
    cos = (own * old).sum(1) / np.maximum(np.linalg.norm(own, axis=1) * np.linalg.norm(old, axis=1), 1e-300)
    length = np.linalg.norm(own, axis=1)
    mine = skeleton.radii[nodes] >= thick * skeleton.radii[0]
    return float(length[mine & (a > 0) & (cos < -0.3)].sum() / max(length[mine].sum(), 1e-300))


def test_a_strong_upward_tropism_keeps_the_main_limbs_straight():
    # the shipped columnar look (tropism 0.8 up): with the full side-branch angle rule on top of
    # the tropism its main limbs wound into coils (thick coil share ~0.09 median)
    columnar = {"attraction_points": 3000, "influence_radius": 0.1, "kill_distance": 0.025,
                "tropism": (0.0, 0.0, 0.8)}
    shares = []
    for volume in (CROWNS["ellipsoid"](), ellipsoid(center=(0, 0, 3), size=(1.4, 1.4, 3), resolution=64)):
        for seed in (0, 1):
            skeleton = grow_tree(volume, "space_colonization", seed, params=columnar)[0]
            shares.append(_thick_coil(skeleton))
    assert np.median(shares) < 0.03 and max(shares) < 0.12, shares


def test_a_separate_part_above_the_crown_gets_a_limb_and_is_filled():
    # before reach_parts the upper ball stayed bare: growth stopped at the lower ball's top
    # (crown fill 0.86-0.87, the part's share of the crown)
    for up in (2.5, 4.0):
        volume = pompom(up)
        upper = volume.origin[2] + volume.shape[2] * volume.voxel_size - 0.8
        for seed in (0, 1):
            tree = grow_tree(volume, "space_colonization", seed)[0]
            m = structure.measure(volume, tree)
            assert m["crown_fill"] >= 0.97 and m["inside_fraction"] >= 0.95, (up, seed, m)
            assert m["limb_through_limb"] == 0.0, (up, seed)
            assert (tree.positions[:, 2] > upper).sum() > 30, (up, seed)  # the pom-pom has branches
            bare = grow_tree(volume, "space_colonization", seed, params={"reach_parts": False})[0]
            assert bare.positions[:, 2].max() < upper and structure.crown_fill(volume, bare) < 0.9


def test_crown_parts_joins_what_growth_reaches_across():
    from novel_crowns import novel_crown
    volume = pompom()
    labels, f = sc.crown_parts(volume, 0.2)
    assert len(np.unique(labels[labels > 0])) == 2
    lo, hi = volume.occupied_bounds()
    # the two blobs 0.5 m apart are two parts for a short reach and one for a long one
    blobs = novel_crown("blobs", 96)
    assert len(np.unique(sc.crown_parts(blobs, 0.2)[0])) - 1 == 2
    assert len(np.unique(sc.crown_parts(blobs, 0.6)[0])) - 1 == 1
    limbs = sc.far_part_limbs(volume, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, lo[2] + 0.8]]), 0.2)
    assert len(limbs) == 1 and limbs[0][0] == 1  # from the trunk's top, not its foot
    assert volume.contains(limbs[0][1][None]).all() and limbs[0][1][2] > lo[2] + 2.4


@pytest.mark.parametrize("crown", ["dumbbell", "shell"])
def test_a_thin_bridge_over_the_root_forks_the_trunk_below_it(crown):
    """A dumbbell's neck, a hollow shell's floor: the trunk used to end in the thin crown over the
    root, and its limbs left flat along it, side by side through each other's bark (limb through
    limb 0.017-0.073 dumbbell seeds 0, 2, 3; 0.078 shell seed 0)."""
    from novel_crowns import novel_crown
    volume = novel_crown(crown, 96)
    bottom = volume.occupied_bounds()[0][2]
    through = []
    for seed in range(4):
        tree = grow_tree(volume, "space_colonization", seed)[0]
        m = structure.measure(volume, tree)
        assert m["limb_through_limb"] == 0.0 and m["crown_fill"] >= 0.97, (seed, m)
        fork, count = structure.trunk_fork(tree)
        assert count >= 2 and tree.positions[fork, 2] < bottom, seed
        through.append(structure.limb_through_limb(grow_tree(volume, "space_colonization", seed,
                                                             params={"ring_fork": False})[0]))
    assert max(through) > 0.01, through


def test_an_arch_gets_a_limb_up_each_leg_not_a_pole_through_its_middle():
    from novel_crowns import novel_crown
    volume = novel_crown("arch", 96)
    lo, hi = volume.occupied_bounds()
    for seed in range(4):
        tree = grow_tree(volume, "space_colonization", seed)[0]
        m = structure.measure(volume, tree)
        assert m["crown_fill"] >= 0.97 and m["limb_through_limb"] == 0.0, (seed, m)
        fork, count = structure.trunk_fork(tree)
        assert count == 2 and tree.positions[fork, 2] < lo[2], (seed, count)
        # nothing of the tree stands in the empty middle (above the fork, inside the arch's hole)
        middle = (np.abs(tree.positions[:, 0]) < 0.5) & (tree.positions[:, 2] > lo[2] + 0.3) \
            & (tree.positions[:, 2] < lo[2] + 1.6)
        assert not middle.any(), seed
        pole = grow_tree(volume, "space_colonization", seed, params={"ring_fork": False})[0]
        assert pole.positions[structure.trunk_fork(pole)[0], 2] > lo[2] + 0.5 * (hi[2] - lo[2]), seed


def test_a_puff_beside_the_crown_across_a_narrow_gap_gets_a_limb():
    """A branch never grows out of the crown (stay_inside), so even a 0.1 m gap parts a puff from
    the crown it hangs beside (scout6's floating puffs: bare, fill 0.64): it gets its own limb."""
    from novel_crowns import _grid

    def inside(x, y, z):
        return (x * x + y * y + (z - 0.7) ** 2 <= 0.7 ** 2) | ((x + 1.15) ** 2 + y * y + (z - 0.9) ** 2 <= 0.35 ** 2)
    volume = _grid(inside, (-1.5, -0.7, 0.0), (0.7, 0.7, 1.4), 96, 1.5)
    labels, _ = sc.crown_parts(volume, volume.voxel_size)
    assert len(np.unique(labels[labels > 0])) == 2
    for seed in (0, 1):
        tree = grow_tree(volume, "space_colonization", seed)[0]
        assert structure.crown_fill(volume, tree) >= 0.97, seed
        assert (tree.positions[:, 0] < -0.9).sum() > 20, seed  # the puff has branches
        bare = grow_tree(volume, "space_colonization", seed, params={"reach_parts": False})[0]
        assert (bare.positions[:, 0] < -0.9).sum() == 0, seed


def test_label_blocks_finds_parts_joined_only_through_winding_runs():
    grid = np.zeros((7, 7, 1), bool)
    grid[0, :, 0] = grid[:, 6, 0] = grid[6, :, 0] = grid[2:, 2, 0] = True  # one spiral-ish path
    grid[3:5, 4, 0] = True  # a separate bar
    labels = sc.label_blocks(grid)
    assert len(np.unique(labels[labels > 0])) == 2
    assert labels[0, 0, 0] == labels[2, 2, 0] != labels[3, 4, 0]


def test_sparse_points_over_a_thin_stem_still_grow_a_tree():
    """A 1.6 m ball on a stick 0.24 m thick and 1.4 m tall (scout6's lollipop) at 100 points: the
    trunk's leader ended in the stick, out of every point's reach, and the tree stopped at 21-22
    nodes on seeds 0-1. The leader now goes on up the stick until a few points pull on it."""
    from novel_crowns import _grid

    def inside(x, y, z):
        return (x * x + y * y + (z - 2.2) ** 2 <= 0.8 ** 2) | ((x * x + y * y <= 0.12 ** 2) & (z <= 1.6))
    volume = _grid(inside, (-0.8, -0.8, 0.0), (0.8, 0.8, 3.0), 96, 1.5)
    for seed in range(4):
        tree = grow_tree(volume, "space_colonization", seed, params={"attraction_points": 100})[0]
        assert len(tree) > 300 and structure.crown_fill(volume, tree) >= 0.8, (seed, len(tree))


@pytest.mark.parametrize("diagonal", [False, True])
def test_label_blocks_labels_each_part_with_its_largest_cell_id(diagonal):
    """The passes may run in any order: every cell ends with its part's largest label, as a plain
    neighbour-by-neighbour spread to the end gives (6 neighbours, or 26 with ``diagonal``)."""
    rng = np.random.default_rng(5)
    steps = [(1, 1, 1)] + ([(dx, dy, dz) for dx in range(3) for dy in range(3) for dz in range(3)] if diagonal
                           else [(0, 1, 1), (2, 1, 1), (1, 0, 1), (1, 2, 1), (1, 1, 0), (1, 1, 2)])
    for _ in range(12):
        inside = rng.random(tuple(rng.integers(3, 20, size=3))) < rng.uniform(0.2, 0.6)
        plain = np.where(inside, np.arange(1, inside.size + 1).reshape(inside.shape), 0)
        while True:
            pad, grown = np.pad(plain, 1), plain.copy()
            for dx, dy, dz in steps:
                np.maximum(grown, pad[dx:dx + inside.shape[0], dy:dy + inside.shape[1], dz:dz + inside.shape[2]],
                           out=grown)
            grown[~inside] = 0
            if np.array_equal(grown, plain):
                break
            plain = grown
        assert np.array_equal(sc.label_blocks(inside, diagonal=diagonal), plain)


def test_a_cascade_trunk_rises_into_its_crown_and_its_arm_is_reached():
    """A cascade's crown (novel4): a pad over the root and an arm hanging down beside it to 0.2 m
    off the ground. The arch rule saw 'legs' (crown low beside the root) and sent the trunk's one
    ring limb along the ground to the arm's foot (trunk lean 66 deg, a limb hanging the whole crown
    from its foot). The trunk now stands under the upper crown and the arm is grown from above."""
    from novel_crowns import cascade
    volume = cascade(96)
    for seed in (0, 1):
        tree = grow_tree(volume, "space_colonization", seed)[0]
        m = structure.measure(volume, tree)
        assert structure.trunk_lean(tree) <= 10.0, (seed, structure.trunk_lean(tree))
        assert m["crown_fill"] >= 0.97 and m["limb_through_limb"] == 0.0, (seed, m)
        foot = volume.contains(tree.positions) & (tree.positions[:, 0] > 0.9) & (tree.positions[:, 2] < 0.8)
        assert foot.sum() > 20, seed  # the hanging foot has branches


def _sharp_continuations(tree, degrees=60.0):
    """Share of the segments that carry on a branch (their parent has one child) turning more than
    ``degrees`` from the segment before."""
    parents, points = tree.parents.astype(np.int64), tree.positions
    children = np.bincount(parents[1:], minlength=len(points))
    node = np.arange(1, len(points))
    node = node[(parents[node] > 0) & (children[parents[node]] == 1)]
    before = points[parents[node]] - points[parents[parents[node]]]
    after = points[node] - points[parents[node]]
    cos = (before * after).sum(axis=1) / np.linalg.norm(before, axis=1) / np.linalg.norm(after, axis=1)
    return float((cos < np.cos(np.radians(degrees))).mean())


def test_tips_do_not_curl_round_their_last_points(monkeypatch):
    """A tip that passed between its last few points chased them one sharp turn a segment (pig-tails:
    of the segments that carry a branch on, 4-5 % turned more than 60 deg on the ellipsoid, 7-9 % on
    the hand, 10-11 % on the torus). In the crown's thick parts such a tip now stops; the crown stays
    filled (in thin parts, a handle, a finger, it still turns to follow them)."""
    from novel_crowns import hand
    ceilings = ((CROWNS["ellipsoid"](), 0.025), (CROWNS["torus"](), 0.08), (hand(128), 0.06))
    for volume, ceiling in ceilings:
        for seed in (0, 1):
            tree = grow_tree(volume, "space_colonization", seed)[0]
            assert _sharp_continuations(tree) < ceiling, seed
            assert structure.crown_fill(volume, tree) >= 0.97, seed
    monkeypatch.setattr(sc, "TIP_TURN", np.pi)  # the rule off: the pig-tails are back
    assert _sharp_continuations(grow_tree(CROWNS["ellipsoid"](), "space_colonization", 0)[0]) > 0.035
    assert sc._tip_turn_cos(make(sc.Params, **sc.THESIS_RULE), hand(128), 0.09) == -2.0  # the thesis' tips


def test_a_tip_in_a_crown_part_thinner_than_a_segment_still_grows():
    # novel6's chair: the trunk stops inside the 0.12 m seat, pulled up by the chair's back; a full
    # 0.12 m segment up pokes out of the seat, so the tree was a 24-node pole on every seed
    # (fill 0.06). A tip now tries half a segment straight at its points before it gives up.
    from novel_crowns import novel_crown
    volume = novel_crown("chair", 96)
    for seed in (0, 1):
        skeleton = grow(volume, seed)
        assert len(skeleton) > 500
        assert structure.crown_fill(volume, skeleton) > 0.9
        inside = volume.contains(skeleton.positions[skeleton.positions[:, 2] > volume.occupied_bounds()[0][2]])
        assert inside.mean() > 0.9  # the twigs stay in the seat and the back, not in the air


def test_a_crown_lying_on_the_ground_gets_no_flat_stub_of_trunk():
    """The ground ball's first cell lay a hair beside the root: the trunk's first piece was 0.2 mm
    long and flat, and the stem turned 90 degrees at it."""
    from novel_crowns import novel_crown
    volume = novel_crown("ground", 64)
    s = sc.prepare(volume, sc.Params(), np.random.default_rng(0))
    pieces = s.trunk[1:6] - s.trunk[s.trunk_parents[1:6]]
    assert np.linalg.norm(pieces, axis=1).min() > 0.5 * s.max_length
    assert _turns(s.trunk, np.arange(6)).max() < 20.0  # no right angle at the root


def _bent_limb(corner_at=1.0):
    """A thick chain up from the root to ``corner_at`` m, then level along x (a right angle), with
    da Vinci radii, and a thin twig level from the corner."""
    up = [(0.0, 0.0, z) for z in np.arange(0.0, corner_at + 1e-9, 0.1)]
    along = [(x, 0.0, corner_at) for x in np.arange(0.1, 0.55, 0.1)]
    positions = np.array(up + along)
    parents = np.arange(-1, len(positions) - 1)
    skeleton = sc.Skeleton(positions, parents)
    skeleton.radii = np.linspace(0.05, 0.02, len(positions))
    return skeleton, len(up) - 1


def _turns(positions, nodes):
    seg = np.diff(positions[nodes], axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip((seg[1:] * seg[:-1]).sum(1), -1.0, 1.0)))


def test_a_thick_limbs_right_angle_is_rounded_inside_the_crown():
    skeleton, corner = _bent_limb()
    roomy = ellipsoid(center=(0.2, 0.0, 1.0), size=(3.0, 3.0, 3.0), resolution=48)
    crown = sc._crown_mask(roomy, True)
    eased = sc.eased_corners(skeleton, crown)
    nodes = np.arange(len(eased))
    assert _turns(skeleton.positions, nodes).max() == pytest.approx(90.0)
    assert _turns(eased, nodes).max() <= 45.0 + 1e-6  # the elbow is a bend now
    assert np.linalg.norm(eased - skeleton.positions, axis=1).max() < 0.1  # near where it was
    assert roomy.contains(eased).all()
    thin = sc.Skeleton(skeleton.positions, skeleton.parents)
    thin.radii = np.where(np.arange(len(eased)) < corner, 0.05, 0.005)  # a twig turns as it will
    assert np.array_equal(sc.eased_corners(thin, crown), skeleton.positions)


def test_a_corner_that_would_leave_the_crown_stays():
    skeleton, corner = _bent_limb()
    occupancy = np.zeros((30, 3, 60), bool)  # an L of cells 2 cm wide round the chain
    h = 0.02
    origin = np.array([-0.01, -0.01, -0.01])
    occupancy[0, 0, :51] = True
    occupancy[:26, 0, 50] = True
    crown = sc._crown_mask(VoxelGrid(occupancy, origin, h), True)
    assert np.array_equal(sc.eased_corners(skeleton, crown), skeleton.positions)
