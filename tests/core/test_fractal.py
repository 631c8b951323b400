"""The shape-constrained fractal generator (thesis 5.2): containment, orders, presets, guard."""
import dataclasses
import math

import numpy as np
import pytest

from support import covered_fraction, load_obj, shared_mesh
from tree_growth.core import VoxelGrid, box, cone, cylinder, ellipsoid, grow, voxelize
from tree_growth.core.generators import fractal
from tree_growth.core.generators.fractal import PRESETS, Params

SHAPES = {"ellipsoid": ellipsoid, "box": box, "cone": cone, "cylinder": cylinder}


@pytest.fixture(scope="module")
def crown():
    return ellipsoid(center=(0, 0, 3), size=(3, 2.5, 3), resolution=48)


def segment_samples(skeleton, first_node=2, steps=65):
    """Dense points along every branch from ``first_node`` on (node 1 ends the trunk), or along
    the segments to the nodes ``first_node`` when it is an index array."""
    nodes = np.arange(first_node, len(skeleton)) if np.ndim(first_node) == 0 else np.asarray(first_node)
    a = skeleton.positions[skeleton.parents[nodes]]
    b = skeleton.positions[nodes]
    t = np.linspace(0.0, 1.0, steps)
    return (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)


def crown_levels(skeleton):
    """Crown level of every node: the trunk tip is level 0, its children level 1."""
    return skeleton.depth - 1


def crown_size(volume):
    lo, hi = volume.occupied_bounds()
    return float((hi - lo).max())


# -- every branch inside the crown --------------------------------------------------------
@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("order", fractal.ORDERS)
def test_every_crown_segment_lies_inside_the_volume(shape, order):
    volume = SHAPES[shape](resolution=40)
    # the restart guard, asked for 300 branches, keeps tiny trees from passing trivially
    tree = grow(volume, "fractal", seed=3, order=order, max_branches=3000, min_new_branches=300)
    assert tree.branch_count > 300
    outside = ~volume.contains(tree.positions)
    # only the trunk stands outside the crown: the root, and the nodes limbs into pockets leave it at
    assert np.allclose(tree.positions[outside, :2], tree.positions[0, :2])
    assert volume.contains(tree.positions[outside.sum():outside.sum() + 1]).all()  # then the crown starts
    # every segment from a node in the crown stays in it
    inner = np.flatnonzero(~outside[tree.parents[1:]]) + 1
    assert volume.contains(segment_samples(tree, inner)).all()


def test_unconstrained_growth_does_leave_the_volume(crown):
    # The same tree without the constraint pokes out: the containment test above has teeth.
    tree = grow(crown, "fractal", seed=3, constrained=False, iterations=3000)
    assert not crown.contains(segment_samples(tree)).all()


def test_segment_walk_agrees_with_dense_sampling():
    rng = np.random.default_rng(7)
    occupancy = rng.random((6, 6, 6)) < 0.7
    a = rng.random((3000, 3)) * 6
    b = a + rng.normal(0.0, 1.5, (3000, 3))
    t = np.linspace(0.0, 1.0, 4001)
    walk = np.array([fractal._segment_inside(occupancy, *p, *q) for p, q in zip(a, b)])
    grid = VoxelGrid(occupancy, np.zeros(3), 1.0)
    sampled = grid.contains(a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(len(a), -1).all(axis=1)
    assert walk.any() and not walk.all()
    assert not np.any(walk & ~sampled)  # the walk never accepts a segment that has a point outside
    assert np.mean(walk == sampled) > 0.995  # and rejects only what reaches outside (sampling misses corners)


def test_segment_clipping_an_outside_corner_is_rejected():
    occupancy = np.ones((2, 2, 1), bool)
    occupancy[1, 0, 0] = False
    # Both ends inside; the line crosses x = 1 at y = 0.95, inside the empty cell.
    assert not fractal._segment_inside(occupancy, 0.2, 0.8, 0.5, 1.8, 1.1, 0.5)
    assert fractal._segment_inside(occupancy, 0.2, 0.8, 0.5, 0.8, 1.5, 0.5)


# -- orders, determinism, topology --------------------------------------------------------
def test_the_three_orders_give_different_trees_from_one_seed(crown):
    # (the narrow-part pass appends its limbs after the fractal's own order: off here)
    trees = {order: grow(crown, "fractal", seed=5, order=order, iterations=400, reach_narrow_parts=False)
             for order in fractal.ORDERS}
    for x, y in [("stack", "queue"), ("stack", "random"), ("queue", "random")]:
        assert not trees[x].equals(trees[y]), (x, y)
    # queue grows level by level (depth never falls along the storage order); stack dives
    assert np.all(np.diff(trees["queue"].depth) >= 0)
    assert np.any(np.diff(trees["stack"].depth) < 0)
    assert trees["stack"].depth.max() > trees["queue"].depth.max()


@pytest.mark.parametrize("order", fractal.ORDERS)
def test_same_seed_same_tree_other_seed_other_tree(crown, order):
    a = grow(crown, "fractal", seed=11, order=order, iterations=500)
    b = grow(crown, "fractal", seed=11, order=order, iterations=500)
    c = grow(crown, "fractal", seed=12, order=order, iterations=500)
    assert a.equals(b)
    assert not a.equals(c)


def test_parents_come_before_children_and_depth_matches(crown):
    tree = grow(crown, "fractal", seed=2, order="random", iterations=800)
    n = len(tree)
    assert tree.parents[0] == -1 and np.all((tree.parents[1:] >= 0) & (tree.parents[1:] < np.arange(1, n)))
    assert np.array_equal(tree.depth[1:], tree.depth[tree.parents[1:]] + 1)


def test_trunk_rises_straight_from_the_ground_to_the_crown_bottom(crown):
    tree = grow(crown, "fractal", seed=0, iterations=50)
    root, start = tree.positions[0], tree.positions[1]
    assert root[2] == 0.0  # the crown floats above z = 0, so the ground is z = 0
    assert np.allclose(root[:2], start[:2])
    lo, _ = crown.occupied_bounds()
    assert lo[2] < start[2] < lo[2] + crown.voxel_size  # the lowest inside cell
    assert np.all(tree.child_counts()[:1] == 1)  # the root has only the trunk


def test_trunk_length_sets_the_ground_under_a_sunken_crown():
    volume = ellipsoid(center=(0, 0, -1), size=(2, 2, 2), resolution=32)
    tree = grow(volume, "fractal", seed=0, trunk_length=2.5, iterations=50)
    lo, _ = volume.occupied_bounds()
    assert tree.positions[0, 2] == pytest.approx(lo[2] - 2.5)


def test_max_branches_caps_the_tree(crown):
    tree = grow(crown, "fractal", seed=1, order="random", max_branches=777, iterations=100_000)
    assert tree.branch_count == 777


def test_iterations_count_branches_that_got_children(crown):
    # Unconstrained and without zero-child draws nothing dies, so every iteration branches once.
    tree = grow(crown, "fractal", seed=4, constrained=False, order="random", iterations=321)
    assert np.count_nonzero(tree.child_counts()[1:]) == 321


def test_default_iterations_grow_with_the_crown_volume():
    p = dict(seed=0, constrained=False, min_length=0.06, branch_length=0.1)
    ball = ellipsoid(size=(1.5, 1.5, 1.5), resolution=40)
    cube = box(size=(1.5, 1.5, 1.5), resolution=40)
    # same largest extent, so the same branch lengths: the cube has 6/pi times the volume to fill
    ratio = grow(cube, "fractal", **p).branch_count / grow(ball, "fractal", **p).branch_count
    assert ratio == pytest.approx(cube.volume / ball.volume, rel=0.1)
    assert cube.volume / ball.volume == pytest.approx(6 / np.pi, rel=0.05)


# -- lengths and angles shrink with depth -----------------------------------------------
def test_branch_length_follows_the_level_table(crown):
    # the thesis' rule: the trunk's climb into the crown would clip its last step to the fork height
    p = dict(constrained=False, order="queue", iterations=600, branch_length=0.2, length_decay=0.8,
             min_length=0.05, **fractal.THESIS_RULE, children_lambda=3.5)
    tree = grow(crown, "fractal", seed=0, **p)
    level = crown_levels(tree)[1:]
    size = crown_size(crown)
    expected = np.where(level == 0, tree.segment_lengths()[0],  # the trunk keeps its own length
                        size * np.maximum(0.2 * 0.8 ** np.maximum(level - 1, 0), 0.05))
    assert np.allclose(tree.segment_lengths(), expected)
    assert level.max() > 8  # deep enough for the min_length floor to matter


def test_turning_angle_shrinks_with_depth(crown):
    spread, decay = 0.8, 0.8
    # the thesis' rule: every child gets the random offset, no leader and no straightening
    tree = grow(crown, "fractal", seed=0, constrained=False, order="random", iterations=4000,
                spread=spread, spread_decay=decay, **fractal.THESIS_RULE)
    vec = tree.segment_vectors()
    node = np.arange(2, len(tree))
    child, parent = vec[node - 1], vec[tree.parents[node] - 1]
    parent = parent / np.linalg.norm(parent, axis=1)[:, None]
    along = np.einsum("ij,ij->i", child, parent)
    sideways = np.linalg.norm(child - along[:, None] * parent, axis=1)
    level = crown_levels(tree)[node]
    # tan(turn) = spread_level * r with r Rayleigh-distributed (mean sqrt(pi / 2))
    checked = 0
    for k in range(1, level.max() + 1):
        if np.count_nonzero(level == k) >= 100:
            mean_tan = np.mean(sideways[level == k] / along[level == k])
            assert mean_tan == pytest.approx(spread * decay ** (k - 1) * np.sqrt(np.pi / 2), rel=0.15), k
            checked += 1
    assert checked >= 4


# -- the default trees look like trees ---------------------------------------------------
def torus(center=(0.0, 0.0, 3.5), major=1.4, minor=0.6, resolution=64):
    voxel = 2 * (major + minor) / (resolution - 2)
    shape = np.array([resolution, resolution, int(np.ceil(2 * minor / voxel)) + 2])
    origin = np.asarray(center) - shape * voxel / 2
    x, y, z = np.meshgrid(*[origin[k] + (np.arange(shape[k]) + 0.5) * voxel for k in range(3)], indexing="ij")
    ring = np.hypot(x - center[0], y - center[1]) - major
    return VoxelGrid(ring**2 + (z - center[2]) ** 2 <= minor**2, origin, voxel)


@pytest.fixture(scope="module")
def round_crown():
    return ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=64)


def subtree_lengths(tree):
    """Total branch length at and below every node (node i's own segment included)."""
    total = np.r_[0.0, tree.segment_lengths()]
    for node in range(len(tree) - 1, 0, -1):  # children are stored after their parents
        total[tree.parents[node]] += total[node]
    return total


def first_fork(tree):
    """The trunk's first fork: up from the root along the child carrying the most, the first node
    where no child carries 90 % of the length above it (a pocket's limb off the trunk below the
    crown, 1-5 % of the tree, is not the fork)."""
    total = subtree_lengths(tree)
    start, index = tree.children()
    node = 0
    while start[node + 1] > start[node]:
        kids = index[start[node]:start[node + 1]]
        heavy = kids[np.argmax(total[kids])]
        if len(kids) > 1 and total[heavy] < 0.9 * total[kids].sum():
            return int(node)
        node = int(heavy)
    return int(node)


def limb_shares(tree):
    """Each limb of the first fork's share of the length above that fork."""
    fork = first_fork(tree)
    limbs = subtree_lengths(tree)[tree.parents == fork]
    return limbs[limbs > 0.02 * limbs.sum()] / limbs.sum()  # (not a pocket's twig from the fork)


THESIS_DEFAULTS = dict(fractal.THESIS_RULE, spread=0.4, children_lambda=3.5, child_attempts=3, min_length=0.03)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_trees_cover_a_round_crown(round_crown, seed):
    tree = grow(round_crown, "fractal", seed=seed)
    # 0.85 before the no-coil rules (max_turn, no heading back to the fork); they cost a little fill
    assert covered_fraction(round_crown, tree) >= 0.8
    # the old defaults (the thesis' rule, lambda 3.5) left much of it empty
    assert covered_fraction(round_crown, grow(round_crown, "fractal", seed=seed, **THESIS_DEFAULTS)) < 0.75


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_limb_of_the_first_fork_carries_nearly_everything(round_crown, seed):
    share = limb_shares(grow(round_crown, "fractal", seed=seed))
    assert len(share) == fractal.Params().trunk_limbs
    assert share.max() < 0.85
    assert np.sort(share)[-2] > 0.05  # a second limb of weight


@pytest.mark.parametrize("shape", ["ellipsoid", "cone"])
def test_the_first_fork_lies_in_the_crowns_lower_third(shape):
    volume = {"ellipsoid": ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=48),
              "cone": cone(center=(0, 0, 3.0), size=(2.2, 2.2, 4.0), resolution=48)}[shape]
    tree = grow(volume, "fractal", seed=0)
    lo, hi = volume.occupied_bounds()
    assert lo[2] <= tree.positions[first_fork(tree), 2] <= lo[2] + (hi[2] - lo[2]) / 3
    # every branch from inside the crown stays inside (the trunk and a pocket's limb rising from it
    # below the crown start outside)
    from_inside = np.flatnonzero(volume.contains(tree.positions[tree.parents[1:]])) + 1
    assert volume.contains(segment_samples(tree, from_inside)).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_under_a_ring_the_trunk_stands_under_the_hole_and_forks_below_it(seed):
    """The trunk rises straight under the ring's middle, forks below the ring and sends one
    straight limb to each part of it, from where the crown grows inside the ring as anywhere."""
    from tree_growth.core import structure
    volume = torus()
    tree = grow(volume, "fractal", seed=seed)
    lo, hi = volume.occupied_bounds()
    fork = first_fork(tree)
    middle = volume.center_of_mass()
    assert np.allclose(tree.positions[:fork + 1, :2], middle[:2], atol=volume.voxel_size)  # upright, centred
    assert lo[2] - 0.25 > tree.positions[fork, 2] > tree.positions[0, 2] + 1.0  # below the ring, not at the ground
    limbs = np.flatnonzero(tree.parents == fork)
    assert len(limbs) == fractal.Params().trunk_limbs
    assert volume.contains(tree.positions[limbs]).all()  # each limb ends on the ring
    # every limb rises outwards at about the lateral angle
    way = tree.positions[limbs] - tree.positions[fork]
    rise = np.degrees(np.arccos(way[:, 2] / np.linalg.norm(way, axis=1)))
    assert np.all((30.0 < rise) & (rise < 70.0)), rise
    # the limbs go round the ring: every quarter of it gets branches
    ends = tree.positions[tree.child_counts() == 0] - middle
    quarter = ((np.arctan2(ends[:, 1], ends[:, 0]) + np.pi) // (np.pi / 2)).astype(int) % 4
    assert np.bincount(quarter, minlength=4).min() >= 0.1 * len(ends)
    # and above the ring's bottom everything lies inside it
    above = segment_samples(tree, first_node=fork + 1)
    assert volume.contains(above[above[:, 2] >= lo[2] + volume.voxel_size]).mean() > 0.995
    assert structure.trunk_lean(tree) == 0.0


def test_the_thesis_rule_stands_the_trunk_under_the_rings_nearest_part():
    tree = grow(torus(), "fractal", seed=0, ring_fork=False)
    fork = first_fork(tree)
    assert np.hypot(*(tree.positions[fork, :2] - torus().center_of_mass()[:2])) > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_tips_reach_every_octant_of_the_crown(round_crown, seed):
    tree = grow(round_crown, "fractal", seed=seed)
    tips = tree.positions[tree.child_counts() == 0] - round_crown.center_of_mass()
    octant = (tips[:, 0] > 0) * 4 + (tips[:, 1] > 0) * 2 + (tips[:, 2] > 0)
    per_octant = np.bincount(octant, minlength=8)
    assert per_octant.min() >= 0.03 * len(tips), per_octant


@pytest.mark.parametrize("seed", [0, 1])
def test_terminal_buds_carry_limbs_on_instead_of_zig_zagging(seed):
    """A dormant bud at a branch's tip leads the branch on (terminal_buds): sprouting a lateral
    there at the full lateral angle turned most of the chains the buds grow by that angle (a flat
    crown, where the buds grow most of the tree), at the same fill."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    flat = ellipsoid(center=(0, 0, 3), size=(3, 3, 1.1), resolution=48)
    on, _ = grow_tree(flat, "fractal", seed, params={"terminal_buds": True})
    off, _ = grow_tree(flat, "fractal", seed, params={"terminal_buds": False})
    assert structure.chain_zigzag(on) < 0.15 < 0.3 < structure.chain_zigzag(off)
    assert structure.crown_fill(flat, on) >= structure.crown_fill(flat, off) - 0.02


@pytest.mark.skipif(shared_mesh("suzanne.obj") is None, reason="suzanne.obj is not in ../shared/meshes")
def test_default_tree_covers_suzanne():
    vertices, faces = load_obj(shared_mesh("suzanne.obj"))
    vertices = (vertices - vertices.min(0)) * (4.0 / np.ptp(vertices, axis=0).max())  # 4 m, above ground
    vertices[:, 2] += 3.0
    volume = voxelize(vertices, faces, 96)
    trees = {"new": grow(volume, "fractal", seed=0), "old": grow(volume, "fractal", seed=0, **THESIS_DEFAULTS)}
    # the fractal's own branches never leave the crown; the narrow-part pass's bridge into an ear may
    # graze its surface (one segment of 1,026 here, a fraction of a voxel)
    assert volume.contains(segment_samples(grow(volume, "fractal", seed=0, reach_narrow_parts=False))).all()
    assert volume.contains(segment_samples(trees["new"])).mean() > 0.999
    # (the no-coil rules cost a little fill: 0.77 here, against 0.8 with the coiling limbs of before)
    assert covered_fraction(volume, trees["new"]) >= 0.75
    # the old defaults' one thick limb: a single lineage of the first fork carried nearly all
    assert limb_shares(trees["new"]).max() < 0.8 < limb_shares(trees["old"]).max()


# -- the restart guard ---------------------------------------------------------------------
def dying_tree(seed, restarts):
    # Many zero-child draws make early runs die out, the case the thesis' guard is for.
    return grow(ellipsoid(resolution=32), "fractal", seed=seed, constrained=False, min_children=0,
                max_children=2, children_lambda=1.0, iterations=200, max_restarts=restarts,
                min_new_branches=30)


def test_restarts_rerun_trees_that_die_out_early():
    without = [dying_tree(seed, 0).branch_count - 1 for seed in range(12)]
    guarded = [dying_tree(seed, 100).branch_count - 1 for seed in range(12)]
    assert min(without) < 30
    assert min(guarded) >= 30


def test_hopeless_restarts_return_the_best_run():
    params = dict(constrained=False, min_children=0, max_children=2, children_lambda=1.0, iterations=200,
                  min_new_branches=10**6)
    volume = ellipsoid(resolution=32)
    best = grow(volume, "fractal", seed=9, max_restarts=20, **params)
    fewer = grow(volume, "fractal", seed=9, max_restarts=2, **params)
    assert best.branch_count >= fewer.branch_count >= 1


# -- the figure-8 presets ---------------------------------------------------------------------
@pytest.mark.parametrize("preset, factor", [("ternary", 3), ("binary_planar", 2), ("quaternary", 4)])
def test_regular_presets_multiply_the_branches_of_every_level(crown, preset, factor):
    tree = grow(crown, "fractal", seed=1, preset=preset)
    per_level = np.bincount(crown_levels(tree)[1:])
    assert len(per_level) > 4
    assert np.array_equal(per_level, factor ** np.arange(len(per_level)))
    counts = tree.child_counts()[1:]
    assert set(counts[counts > 0]) == {factor}


def test_planar_preset_stays_in_the_xz_plane(crown):
    tree = grow(crown, "fractal", seed=1, preset="binary_planar")
    assert np.ptp(tree.positions[:, 1]) < 1e-9
    assert np.ptp(tree.positions[:, 0]) > 0.5


def test_symmetric_children_fan_out_evenly(crown):
    tree = grow(crown, "fractal", seed=1, preset="ternary")
    start, index = tree.children()
    vec = tree.segment_vectors()
    vec /= np.linalg.norm(vec, axis=1)[:, None]
    node = 5  # a level-2 branch with three children
    kids = index[start[node]:start[node + 1]]
    parent_dir = vec[node - 1]
    tilt = np.arccos(vec[kids - 1] @ parent_dir)
    assert np.allclose(tilt, np.arctan(PRESETS["ternary"]["spread"]))
    pair = np.arccos([vec[kids[i] - 1] @ vec[kids[(i + 1) % 3] - 1] for i in range(3)])
    assert np.allclose(pair, pair[0])


def test_random_preset_gives_one_to_three_children_mostly_one(crown):
    tree = grow(crown, "fractal", seed=2, preset="random_1_3")
    counts = tree.child_counts()[1:]
    branched = counts[counts > 0]
    assert branched.min() >= 1 and branched.max() <= 3
    hist = np.bincount(branched, minlength=4)[1:]
    assert hist[0] > hist[1] > hist[2] > 0  # the exponential distribution favours few children
    assert len(branched) == PRESETS["random_1_3"]["iterations"]


def test_presets_ignore_the_crown_and_override_only_their_fields(crown):
    tree = grow(crown, "fractal", seed=0, preset="ternary", trunk_length=9.0)
    assert not crown.contains(segment_samples(tree)).all()
    resolved = fractal.resolve(Params(preset="ternary", max_children=7, trunk_length=9.0))
    assert resolved.max_children == 3 and resolved.trunk_length == 9.0


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad, message", [
    (dict(min_children=4, max_children=2), "min_children"),
    (dict(min_length=0.5, branch_length=0.1), "min_length"),
    (dict(order="heap"), "order"),
    (dict(preset="fern"), "preset"),
    (dict(iterations=-1), "iterations"),
    (dict(children_lambda=0.0), "children_lambda"),
    (dict(spread=float("nan")), "spread"),
    (dict(max_branches=0), "max_branches"),
    (dict(branches=10), "unknown parameter"),
])
def test_bad_parameters_raise_clear_errors(crown, bad, message):
    with pytest.raises(ValueError, match=message):
        grow(crown, "fractal", seed=0, **bad)


def test_empty_volume_raises():
    empty = VoxelGrid(np.zeros((4, 4, 4), bool), np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="empty"):
        fractal.grow(empty, Params(), np.random.default_rng(0))


def test_params_declare_tooltips_ranges_and_units():
    for field in dataclasses.fields(Params):
        meta = field.metadata
        assert meta["doc"], field.name
        if isinstance(field.default, (int, float)) and not isinstance(field.default, bool):
            assert meta["min"] is not None and meta["max"] is not None, field.name
    units = {field.name: field.metadata["unit"] for field in dataclasses.fields(Params)}
    assert units["trunk_length"] == "LENGTH"


# -- no limb through another --------------------------------------------------------------------
@pytest.mark.parametrize("size", [(1.4, 1.4, 4.0), (3.0, 3.0, 3.0)], ids=["tall", "round"])
def test_clearance_keeps_every_thick_limb_clear_of_the_others(size):
    """Without the clearance rule the tall and the round crown grow limbs through limbs on some
    seeds (measured 0-0.028 and 0-0.009 of their thick length on seeds 0-5); with it, none."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = ellipsoid(center=(0, 0, 1.0 + size[2] / 2), size=size, resolution=56)
    free, clear = [], []
    for seed in range(6):
        free.append(structure.limb_through_limb(grow_tree(volume, "fractal", seed, params={"clearance": 0.0})[0]))
        clear.append(structure.limb_through_limb(grow_tree(volume, "fractal", seed)[0]))
    assert max(free) > 0.005, free
    assert max(clear) == 0.0, clear


def test_clearance_segment_gap_is_the_closest_distance():
    # crossing skew lines 1 apart, parallel ones, and a segment ending short of another
    assert fractal._segment_gap(-1, 0, 0, 1, 0, 0, 0, -1, 1, 0, 1, 1) == pytest.approx(1.0)
    assert fractal._segment_gap(0, 0, 0, 1, 0, 0, 0, 0.5, 0, 1, 0.5, 0) == pytest.approx(0.5)
    assert fractal._segment_gap(0, 0, 0, 1, 0, 0, 3, 0, 0, 4, 0, 0) == pytest.approx(2.0)


def funnel_crown(bottom=0.3, top=1.5, z0=1.5, height=3.0, voxel=0.05):
    """A funnel: a cone standing on its tip, narrow where the trunk meets it."""
    n, nz = int(2 * top / voxel) + 2, int(height / voxel) + 2
    lo = np.array([-top - voxel, -top - voxel, z0 - voxel])
    x, y, z = np.meshgrid(*[lo[k] + (np.arange(m) + 0.5) * voxel for k, m in enumerate((n, n, nz))], indexing="ij")
    r = bottom + (top - bottom) * (z - z0) / height
    return VoxelGrid((x * x + y * y <= r * r) & (z >= z0) & (z <= z0 + height), lo, voxel)


def test_the_stem_stands_straight_through_its_forks():
    """Apical dominance: the stem (the trunk and the leader it goes on in) takes stem_spread of the
    sideways offset, so in a funnel and a column, where it goes on high above the trunk's fork, it
    no longer wanders. Measured on seeds 0-5: its sharpest turn 5-9 degrees (12-23 with the limbs'
    leader_spread of 0.5) and it strays 0.012 of its chord on average (0.025)."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    kinks, wavy = {}, {}
    straight, loose = fractal.Params().stem_spread, 0.5
    volumes = (funnel_crown(), cylinder(center=(0, 0, 3.0), size=(0.9, 0.9, 3.0), resolution=64))
    for share in (straight, loose):
        # (the pockets' crowns and the narrow-part pass, grown after, do not touch the stem)
        trees = [(volume, grow_tree(volume, "fractal", seed, params={"stem_spread": share, "fill_pockets": False,
                                                                     "reach_narrow_parts": False})[0])
                 for volume in volumes for seed in range(6)]
        kinks[share] = [structure.stem_kink(tree) for _, tree in trees]
        wavy[share] = np.mean([structure.stem_waviness(tree) for _, tree in trees])
        if share == straight:  # and the trees are whole and clean (fill 0.87-0.98 measured)
            for volume, tree in trees:
                m = structure.measure(volume, tree)
                assert m["crown_fill"] >= 0.8 and m["limb_through_limb"] == 0.0 and m["coil_fraction"] < 0.03, m
    assert max(kinks[straight]) < 11.0 < max(kinks[loose]), kinks
    assert wavy[straight] < 0.7 * wavy[loose], wavy


def _fitted_mesh_crown(name, size=3.0, lift=1.5, resolution=96):
    """A real mesh (Y-up OBJ) as the gallery grows it: Z up, ``size`` across, ``lift`` above the ground."""
    vertices, faces = load_obj(shared_mesh(name))
    vertices = vertices[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])
    lo, hi = vertices.min(0), vertices.max(0)
    vertices = (vertices - (lo + hi) / 2) * (size / float((hi - lo).max()))
    vertices[:, 2] += lift - vertices[:, 2].min()
    return voxelize(vertices, faces, resolution)


@pytest.mark.skipif(shared_mesh("spot.obj") is None, reason="spot.obj is not in ../shared/meshes")
def test_no_side_limb_takes_over_the_stem_with_a_sharp_bend():
    """Under the cow's low back the stem's leader used to run into the surface while a side limb
    carried the wood on toward the head at 40-56 degrees (5 of seeds 0-7). The leader now bends
    toward the room ahead (room_ahead) and the trunk's limbs lead alike: no stem turns by more than
    30 degrees (the thesis-near rule, room_ahead 0, still does on some seeds)."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = _fitted_mesh_crown("spot.obj")
    kinks = [structure.stem_kink(grow_tree(volume, "fractal", seed)[0]) for seed in range(8)]
    straight_on = [structure.stem_kink(grow_tree(volume, "fractal", seed, params={"room_ahead": 0.0})[0])
                   for seed in range(8)]
    assert max(kinks) <= 30.0, kinks
    assert sum(k > 30.0 for k in straight_on) >= 2, straight_on


def _side_limbs_taking_over(tree):
    """(forks on the limbs' thick paths whose thickest child is a side branch, forks on them): the
    thick path of each of the trunk's limbs, followed up its thickest child while that is at least
    0.3 x the trunk's base."""
    from tree_growth.core import structure
    start, index = tree.children()
    fork, _ = structure.trunk_fork(tree)
    forks = taken = 0
    stack = [(fork, int(k)) for k in index[start[fork]:start[fork + 1]]]
    while stack:
        prev, node = stack.pop()
        kids = index[start[node]:start[node + 1]]
        if len(kids) == 0 or tree.radii[node] < 0.3 * tree.radii[0]:
            continue
        thick = int(kids[np.argmax(tree.radii[kids])])
        if len(kids) > 1:
            way = tree.positions[node] - tree.positions[prev]
            out = tree.positions[kids] - tree.positions[node]
            straight = int(kids[np.argmax(out @ way / np.linalg.norm(out, axis=1))])
            forks += 1
            taken += thick != straight
        stack.append((node, thick))
    return taken, forks


def test_side_limbs_fork_less_so_the_main_limbs_carry_the_wood():
    """Apical dominance (lateral_vigor): along every main limb the thickest wood goes on in the
    leader, not in one side branch after another (a zigzag). Measured on these crowns, seeds 0-2:
    1 of 69 forks with it, 20 of 79 when every branch forks alike."""
    from tree_growth.core.pipeline import grow_tree
    share = {}
    for vigor in (0.5, 1.0):
        counts = np.array([_side_limbs_taking_over(grow_tree(volume, "fractal", seed,
                                                            params={"lateral_vigor": vigor, "fill_pockets": False})[0])
                           for volume in (ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=56),
                                          cone(center=(0, 0, 3), size=(2.5, 2.5, 3), resolution=48),
                                          cylinder(center=(0, 0, 3), size=(2, 2, 3), resolution=48))
                           for seed in range(3)])
        share[vigor] = counts[:, 0].sum() / counts[:, 1].sum()
    assert fractal.Params().lateral_vigor == 0.5
    assert share[0.5] <= 0.08 < 0.18 <= share[1.0], share


def boxes_crown(parts, voxel=0.05):
    """A crown made of axis-aligned boxes ((x0, x1), (y0, y1), (z0, z1)) in metres."""
    lo = np.min([[p[k][0] for k in range(3)] for p in parts], axis=0) - voxel
    hi = np.max([[p[k][1] for k in range(3)] for p in parts], axis=0) + voxel
    shape = np.ceil((hi - lo) / voxel).astype(int)
    x, y, z = np.meshgrid(*[lo[k] + (np.arange(shape[k]) + 0.5) * voxel for k in range(3)], indexing="ij")
    occupancy = np.zeros(shape, bool)
    for (x0, x1), (y0, y1), (z0, z1) in parts:
        occupancy |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z >= z0) & (z <= z1)
    return VoxelGrid(occupancy, lo, voxel)


#: crowns of narrow parts no rule was tuned on, and the least fill each reaches (measured on
#: seeds 0-2: the cross 0.76-0.87, the bracket 0.84-0.90, the gallows, whose trunk rises to its
#: 40 cm arm and must grow down its post and its hanging part, 0.54-0.59)
NARROW = {
    "cross": ([((-1.5, 1.5), (-0.2, 0.2), (2.0, 2.5)), ((-0.2, 0.2), (-1.5, 1.5), (2.0, 2.5)),
               ((-0.4, 0.4), (-0.4, 0.4), (1.6, 3.0))], 0.7),
    "bracket": ([((-1.0, -0.4), (-0.4, 0.4), (1.5, 4.5)), ((-1.0, 1.5), (-0.4, 0.4), (1.5, 2.2))], 0.75),
    "gallows": ([((-1.3, -0.9), (-0.2, 0.2), (1.5, 4.0)), ((-1.3, 1.2), (-0.2, 0.2), (3.6, 4.0)),
                 ((0.8, 1.2), (-0.15, 0.15), (2.6, 4.0))], 0.5),
}


@pytest.mark.parametrize("shape", sorted(NARROW))
def test_crowns_of_narrow_parts_grow_whole_clean_trees(shape):
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    parts, least_fill = NARROW[shape]
    volume = boxes_crown(parts)
    for seed in range(3):
        tree, _ = grow_tree(volume, "fractal", seed)
        m = structure.measure(volume, tree)
        assert m["nodes"] > 400 and m["crown_fill"] >= least_fill, (seed, m)  # no die-out
        assert m["limb_through_limb"] == 0.0 and m["coil_fraction"] < 0.05, (seed, m)
        assert m["inside_fraction"] >= 0.95 and 2 <= m["trunk_fork_children"] <= 6, (seed, m)


#: the gallery's gallows: a 3 m beam on a 1 m post under its left end; the root stands under the
#: crown's centre of mass, beside the post, so the trunk rises outside it to the beam
GALLOWS_POST = ((-1.5, -0.5), (-0.5, 0.5), (1.5, 3.0))
GALLOWS = [GALLOWS_POST, ((-1.5, 1.5), (-0.5, 0.5), (3.0, 4.0))]


def test_a_crown_part_beside_the_trunk_gets_low_limbs_rising_into_it():
    """The post of a gallows lies beside the trunk, below where the trunk enters the crown (the
    beam). It used to get only twigs hanging down from the beam (post fill 0.22-0.53, seeds 0-3);
    now the trunk sends limbs into it from below, rising, and they fill it (0.64-0.82 measured).
    Every low limb leaves the trunk below the beam and rises; the tree stays whole and clean."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume, post = boxes_crown(GALLOWS), boxes_crown([GALLOWS_POST])
    fills = {}
    for rule in (True, False):
        fills[rule] = []
        for seed in range(4):
            # (off, the post's legs-like reach would fork the trunk below the crown instead: as before)
            # (and without the pockets' crowns, which fill the post from the trunk too)
            tree, _ = grow_tree(volume, "fractal", seed, params={"low_limbs": rule, "ring_fork": rule,
                                                                 "fill_pockets": rule})
            fills[rule].append(structure.crown_fill(post, tree, resolution=16))
            if not rule:
                continue
            m = structure.measure(volume, tree)
            assert m["limb_through_limb"] == 0.0 and m["inside_fraction"] >= 0.95, (seed, m)
            assert m["crown_fill"] >= 0.8 and m["coil_fraction"] < 0.05, (seed, m)
            trunk = structure.stem(tree)
            start, index = tree.children()
            low = [(int(node), int(kid)) for node in trunk if tree.positions[node, 2] < 3.0
                   for kid in index[start[node]:start[node + 1]] if kid not in set(trunk.tolist())]
            assert low, seed
            for node, kid in low:  # each rises from the trunk (toward the post: the fill above)
                way = tree.positions[kid] - tree.positions[node]
                assert way[2] > 0.3 * np.linalg.norm(way), seed
    assert min(fills[True]) >= 0.6 and np.mean(fills[True]) > np.mean(fills[False]) + 0.25, fills


def test_low_limbs_leave_a_crown_with_nothing_beside_the_trunk_as_it_was(crown):
    """The rule only acts where part of the crown lies beside the trunk below its start: on a
    round crown the tree is the same with it off."""
    on = grow(crown, "fractal", seed=1)
    off = grow(crown, "fractal", seed=1, low_limbs=False)
    assert np.array_equal(on.positions, off.positions) and np.array_equal(on.parents, off.parents)


@pytest.mark.parametrize("name", ["leaning", "star"])
def test_a_sliver_of_crown_beside_the_trunk_gets_no_low_limb(name):
    """The leaning capsule's foot and the star's lower points lie beside the trunk below the crown's
    start, but are slivers (under half a branch length cubed): a low limb into such a sliver ran
    glued up along the trunk (Suzanne's chin, the cow's flank), so the rule leaves them alone."""
    from novel_crowns import novel_crown
    volume = novel_crown(name, 96)
    on = grow(volume, "fractal", seed=1)
    off = grow(volume, "fractal", seed=1, low_limbs=False)
    assert np.array_equal(on.positions, off.positions) and np.array_equal(on.parents, off.parents)


def test_a_thin_bridge_over_the_root_forks_the_trunk_below_it_like_a_ring():
    """A dumbbell's 0.3 m neck lies over the root: the trunk's four limbs used to fork flat inside
    it, one lobe took the tree and the other got a twig (fill 0.64 at seed 0, the stem bent 54
    degrees on three of seeds 0-3). Now the trunk forks below the crown and sends a limb to each
    lobe, as under a ring: fill 0.91-0.93 on seeds 0-3."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown("dumbbell", 96)
    fills = [structure.crown_fill(volume, grow_tree(volume, "fractal", seed)[0]) for seed in range(4)]
    as_before = [structure.crown_fill(volume, grow_tree(volume, "fractal", seed,
                                                        params={"ring_fork": False, "fill_pockets": False})[0])
                 for seed in range(4)]
    assert min(fills) >= 0.85 and min(as_before) < 0.7, (fills, as_before)


@pytest.mark.parametrize("generator", ["fractal", "space_colonization"])
def test_two_separate_blobs_get_one_limb_each_not_a_pair_through_each_other(generator):
    """Over the gap between two blobs the ring fork's four sectors gave each blob two limbs that
    rose side by side inside each other's bark (thick length through another limb up to 0.16 on
    seeds 0-3). Limbs leaving the fork less than 40 degrees apart now keep the larger sector's."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown("blobs", 96)
    for seed in range(4):
        tree, _ = grow_tree(volume, generator, seed)
        m = structure.measure(volume, tree)
        assert m["limb_through_limb"] == 0.0 and m["trunk_fork_children"] == 2, (seed, m)
        assert m["crown_fill"] >= 0.9, (seed, m)


def test_an_arch_forks_below_into_its_legs_instead_of_hanging_limbs_down_them():
    """Over the root an arch has only its top: the trunk used to rise through the empty middle to
    it and fill the legs with limbs hanging down from there (2-7 thick hooks a tree, turning more
    than 120 degrees within a metre, seeds 0-3). Now it forks below the crown and a limb rises up
    each leg, as under a ring: the trunk's first fork has two limbs, each entering a leg low."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown("arch", 96)
    lo, hi = volume.occupied_bounds()
    for seed in range(4):
        tree, _ = grow_tree(volume, "fractal", seed)
        m = structure.measure(volume, tree)
        assert m["crown_fill"] >= 0.85 and m["limb_through_limb"] == 0.0, (seed, m)
        fork, count = structure.trunk_fork(tree)
        assert count == 2 and tree.positions[fork, 2] < lo[2], (seed, count)
        hung = grow_tree(volume, "fractal", seed, params={"ring_fork": False, "fill_pockets": False})[0]  # as it was
        assert hung.positions[structure.trunk_fork(hung)[0], 2] > lo[2] + 0.5 * (hi[2] - lo[2]), seed


def test_a_separate_part_above_the_crown_grows_a_crown_of_its_own():
    """A pom-pom 0.9 m (or 2.4 m) above the main ball: the fractal's branches never leave the crown,
    so it stayed bare (fill 0.72-0.83). Now a straight limb from the stem reaches it and a crown
    grows from there."""
    from support import pompom
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    for up, floor in ((2.5, 0.93), (4.0, 0.84)):
        volume = pompom(up)
        upper = volume.origin[2] + volume.shape[2] * volume.voxel_size - 0.8
        for seed in (0, 1):
            tree, _ = grow_tree(volume, "fractal", seed)
            m = structure.measure(volume, tree)
            assert m["crown_fill"] >= floor and m["limb_through_limb"] == 0.0, (up, seed, m)
            assert (tree.positions[:, 2] > upper).sum() > 10, (up, seed)
            assert (tree.parents[1:] < np.arange(1, len(tree))).all()  # parents before children
            bare = grow_tree(volume, "fractal", seed, params={"reach_parts": False, "fill_pockets": False})[0]
            assert bare.positions[:, 2].max() < upper and structure.crown_fill(volume, bare) < 0.85


@pytest.mark.parametrize("crown", ["star", "leaning"])
def test_empty_pockets_grow_crowns_of_their_own(crown):
    """A star's lower points and a leaning capsule's foot lie beside the trunk below the crown,
    too thin for low limbs: their limbs never reached them (fill 0.74-0.88 star, 0.80-0.87 leaning,
    seeds 0-3). When growth stops, each empty pocket now grows a small crown from a limb rising
    off the trunk (or the nearest branch it reaches inside the crown)."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown(crown, 96)
    start = fractal.crown_start(volume, volume.center_of_mass()[:2])
    fills, before = [], []
    for seed in range(4):
        tree, _ = grow_tree(volume, "fractal", seed)
        m = structure.measure(volume, tree)
        assert m["limb_through_limb"] == 0.0 and m["inside_fraction"] >= 0.97, (seed, m)
        fills.append(m["crown_fill"])
        # limbs into the pockets leave the trunk below the crown, rising
        upright = (np.isclose(tree.positions[:, 0], tree.positions[0, 0])
                   & np.isclose(tree.positions[:, 1], tree.positions[0, 1]))
        trunk = np.flatnonzero(upright & (tree.positions[:, 2] < start[2] - 1e-9))
        kids = np.flatnonzero(np.isin(tree.parents, trunk) & ~upright)
        assert len(kids), seed
        way = tree.positions[kids] - tree.positions[tree.parents[kids]]
        assert np.all(way[:, 2] > 0.3 * np.linalg.norm(way, axis=1)), seed
        before.append(structure.crown_fill(volume, grow_tree(volume, "fractal", seed,
                                                             params={"fill_pockets": False,
                                                                     "reach_narrow_parts": False})[0]))
    assert min(fills) >= 0.86 and np.mean(fills) > np.mean(before) + 0.05, (fills, before)


@pytest.mark.parametrize("crown, floor", [("hoop", 0.92), ("hand", 0.85)])
def test_a_rings_stretches_and_a_hands_fingers_fill_as_pockets(crown, floor):
    """Between the ring's four limbs a hoop's tube stayed bare, and a hand's fingers got a twig or
    none (fill hoop 0.74-0.85, hand 0.75-0.78, seeds 0-3): the pockets were looked for a whole block
    farther out than their reach (0.28 m, not 0.18), so those stretches never counted as empty.
    Now they grow crowns of their own, and a pocket filled only in part is looked for again."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown(crown, 96)
    for seed in range(4):
        tree, _ = grow_tree(volume, "fractal", seed)
        m = structure.measure(volume, tree)
        assert m["crown_fill"] >= floor and m["limb_through_limb"] == 0.0, (seed, m)
        assert m["inside_fraction"] >= 0.97 and m["coil_fraction"] < 0.08, (seed, m)


def test_a_torus_fills_between_its_limbs():
    """A torus 4 m across: fill 0.83-0.85 on seeds 0-3 with the pockets' reach rounded up to whole
    blocks, 0.93-0.96 now (the gallery's torus 0.86-0.89 -> 0.97-0.99)."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = torus()
    fills = [structure.crown_fill(volume, grow_tree(volume, "fractal", seed)[0]) for seed in range(2)]
    assert min(fills) >= 0.9, fills


def test_a_pockets_limb_never_cuts_a_corner_outside():
    """The limb into a pocket is checked cell by cell along its way: samples every half voxel missed
    a corner it cut (a cone's pocket limb ran 3 % outside)."""
    occupancy = np.zeros((2, 2, 1), bool)
    occupancy[0, 0, 0] = occupancy[1, 1, 0] = True  # two cells meeting at a corner only
    volume = VoxelGrid(occupancy, np.zeros(3), 1.0)
    a, b = np.array([0.5, 0.35, 0.5]), np.array([1.5, 1.45, 0.5])  # through cell (1, 0) for 9 % of its way
    assert not fractal._enters_and_stays(volume, a, b)
    assert fractal._enters_and_stays(volume, a, np.array([0.6, 0.9, 0.5]))  # within the first cell
    below = np.array([0.5, 0.5, -2.0])  # from outside (a trunk below the crown) into it: allowed
    assert fractal._enters_and_stays(volume, below, a)


def test_the_stem_leans_from_its_fork_toward_a_crown_lying_to_one_side(monkeypatch):
    """The gallows' beam reaches out 1.8 m on one side of the trunk and 1.2 m on the other, 1 m
    deep: the stem went straight up into its ceiling and the lateral toward the long side took
    most of the wood, so the trunk kinked into it at the full lateral angle (55 degrees on two of
    seeds 0-3). The stem now leaves its fork leaning toward the crown's bulk (at most half the
    lateral angle) and carries the wood there in an arc. A crown standing over its trunk is
    unchanged (test_low_limbs_leave_...: the round crown's tree is the same)."""
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = boxes_crown(GALLOWS, voxel=0.03125)
    kinks = {}
    for rule in (True, False):
        if not rule:
            monkeypatch.setattr(fractal, "STEM_LEAN_LEAST", 10.0)  # never applies
        kinks[rule] = []
        for seed in range(4):
            tree, _ = grow_tree(volume, "fractal", seed)
            kinks[rule].append(structure.stem_kink(tree))
            if rule:
                m = structure.measure(volume, tree)
                assert m["limb_through_limb"] == 0.0 and m["crown_fill"] >= 0.9, (seed, m)
    assert max(kinks[True]) <= 45.0 < max(kinks[False]), kinks



def test_the_stem_lean_leaves_crowns_over_the_trunk_alone(crown):
    """A crown whose bulk stands over the trunk (less than STEM_LEAN_LEAST off the vertical) gets
    no lean: (0, 0, 0), the kernel's old path."""
    params = fractal.Params()
    lo, hi = crown.occupied_bounds()
    start = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])
    assert fractal.stem_lean(crown, params, start, float(lo[2])) == (0.0, 0.0, 0.0)
    lean = fractal.stem_lean(crown, params, start + [0.3 * (hi[0] - lo[0]), 0.0, 0.0], float(lo[2]))
    assert lean[0] < 0.0 and abs(math.acos(lean[2]) - fractal.STEM_LEAN * params.lateral_angle) < 1e-9, lean


@pytest.mark.parametrize("name", ["kettle", "mouse"])
def test_pocket_limbs_leave_the_trunks_fork_its_four_limbs(name):
    """A pocket's limb never leaves the trunk's fork: each pocket round added one there, and the
    four-limb fork became a whorl of five (kettle seeds 0 and 2, mouse 0, 1 and 3; the teapot's
    fork had five or six on every seed)."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown(name, 96)
    limbs = [structure.trunk_fork(grow_tree(volume, "fractal", seed)[0])[1] for seed in range(4)]
    assert limbs == [Params().trunk_limbs] * 4, limbs


def test_the_trunks_fork_is_its_highest_node_over_the_root():
    """The fork a pocket may not grow from: the trunk's top, straight over the root, not a limb's
    node that happens to stand higher."""
    positions = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.3], [0.2, 0.0, 1.5], [0.0, 0.1, 2.0]])
    assert fractal._trunk_fork(positions) == 2


@pytest.mark.parametrize("name", ["cypress", "spire"])
def test_the_trunks_fork_sprouts_no_dormant_bud(name):
    """The dormant buds read the trunk's fork from the run's state, stored before they wake: a run
    that stopped in its first chunk still held node 1 there, and the fork sprouted a fifth limb
    (cypress and spire had five at seeds 0 and 1)."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown(name, 96)
    limbs = [structure.trunk_fork(grow_tree(volume, "fractal", seed)[0])[1] for seed in range(2)]
    assert limbs == [Params().trunk_limbs] * 2, limbs


@pytest.mark.parametrize("name", ["dome", "hoop"])
def test_a_hooked_limb_is_cut_and_its_rest_hung_on_a_limb_heading_its_way(name):
    """A thick limb that swings round, seen from above, by more than 120 degrees is cut where it has
    turned 90 and the rest hangs on a nearby limb (a pocket's crown carrying a limb on round, or a limb
    wandering: at seed 1 dome 164, hoop 157 degrees without the pass). Only joints move: every
    branch point stays, so the crown is as full, and the stem is not bent."""
    from novel_crowns import novel_crown
    from tree_growth.core import structure
    from tree_growth.core.pipeline import grow_tree
    volume = novel_crown(name, 96)
    plain = {"reach_narrow_parts": False}  # (the fractal's own tree: the narrow-part pass adds twigs)
    hooked = grow_tree(volume, "fractal", 1, params=dict(plain, unhook_limbs=False))[0]
    mended = grow_tree(volume, "fractal", 1, params=plain)[0]
    assert structure.limb_swing(hooked) > 150.0
    assert structure.limb_swing(mended) < 120.0
    # the generator's own trees (before the pipeline's in-between points on long segments)
    before, after = (grow(volume, "fractal", 1, **plain, unhook_limbs=rule).positions for rule in (False, True))
    assert np.array_equal(np.unique(before, axis=0), np.unique(after, axis=0))
    assert structure.stem_kink(mended) <= structure.stem_kink(hooked) + 1.0


def test_a_subtree_hung_on_a_later_node_moves_after_it():
    """Every parent stays stored before its child: the moved subtree goes to the end, in its order."""
    positions = np.arange(18, dtype=float).reshape(6, 3)
    parents = np.array([-1, 0, 1, 2, 1, 4])  # 0-1, then 2-3 and 4-5 off node 1
    moved, new_parents = fractal._rehang(positions, parents, 2, 5)  # 2-3 onto node 5
    assert np.array_equal(moved, positions[[0, 1, 4, 5, 2, 3]])
    assert new_parents.tolist() == [-1, 0, 1, 2, 3, 4]
