"""The pass after every generator that grows a limb into each bare narrow part (core/reach.py)."""
import dataclasses

import numpy as np
import pytest

from novel_crowns import novel_crown
from tree_growth.core import reach, structure
from tree_growth.core.generators import GENERATORS, grow
from tree_growth.core.generators import fractal
from tree_growth.core.volume import VoxelGrid, cube_offsets


def _handle_crown():
    """A ball 2 m across with a ring handle 0.2 m thick standing out on one side (a mug lying on its
    side), 64 cells across: the handle joins the body only where it meets it."""
    n = 64
    h = 3.0 / n
    c = (np.indices((n, n, n)).transpose(1, 2, 3, 0) + 0.5) * h + np.array([-1.5, -1.5, 1.5])
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    body = (x + 0.4) ** 2 + y ** 2 + (z - 3.0) ** 2 <= 1.0
    ring = (np.hypot(x - 0.75, z - 3.0) - 0.45) ** 2 + y ** 2 <= 0.1 ** 2
    return VoxelGrid(body | (ring & (x > 0.5)), np.array([-1.5, -1.5, 1.5]), h)


def _added_segments_inside(volume, before, after, samples=8):
    a, b = after.positions[after.parents[len(before):]], after.positions[len(before):]
    t = (np.arange(samples) + 0.5) / samples
    q = (a[:, None] + (b - a)[:, None] * t[None, :, None]).reshape(-1, 3)
    return volume.contains(q).mean()


def test_a_bare_handle_gets_a_limb_inside_the_crown_and_is_bare_no_longer():
    volume = _handle_crown()
    before = grow(volume, "fractal", 0, reach_narrow_parts=False)
    bare = structure.largest_bare_part(volume, before)
    assert bare > reach.MIN_PART_SHARE  # the fractal leaves the handle bare
    after = reach.reach_narrow_parts(volume, before)
    assert len(after) > len(before)
    assert np.array_equal(after.positions[:len(before)], before.positions)  # the tree is kept; wood is added
    assert np.array_equal(after.parents[:len(before)], before.parents)
    assert structure.largest_bare_part(volume, after) < reach.MIN_PART_SHARE
    assert _added_segments_inside(volume, before, after) > 0.97  # the bridge runs inside, not through the air
    assert len(after.radii) == len(after) and ((after.radii > 0).all() or not before.radii.any())  # (the fractal leaves radii to the pipeline)


def test_the_kettle_handle_the_fractal_left_bare_is_reached_through_grow():
    volume = novel_crown("kettle", 96)
    off = grow(volume, "fractal", 0, reach_narrow_parts=False)
    on = grow(volume, "fractal", 0, reach_narrow_parts=True)
    assert structure.largest_bare_part(volume, off) > 0.005  # a whole handle bare without the pass
    assert structure.largest_bare_part(volume, on) < reach.MIN_PART_SHARE
    assert structure.inside_fraction(volume, on) >= structure.inside_fraction(volume, off) - 0.005


def test_a_whole_finger_the_fractal_left_bare_is_reached():
    """Since the fractal's fork sprouts no dormant bud (session 11) it leaves one of the hand's fingers
    bare: 0.04 of the crown, over the pass's old limit for a narrow part."""
    volume = novel_crown("hand", 96)
    off = grow(volume, "fractal", 0, reach_narrow_parts=False)
    on = grow(volume, "fractal", 0)
    assert structure.largest_bare_part(volume, off) > 0.03
    assert structure.largest_bare_part(volume, on) < 0.005
    assert structure.crown_fill(volume, on) > 0.99


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_the_setting_off_gives_the_generators_own_tree_bit_for_bit(generator):
    volume = novel_crown("kettle", 64)
    module = __import__(f"tree_growth.core.generators.{generator}", fromlist=["grow"])
    params = GENERATORS[generator](reach_narrow_parts=False)
    own = module.grow(volume, params, np.random.default_rng(2))
    off = grow(volume, generator, 2, reach_narrow_parts=False)
    assert np.array_equal(own.positions, off.positions) and np.array_equal(own.parents, off.parents)
    assert np.array_equal(own.radii, off.radii)


def test_the_thesis_rules_leave_the_pass_off_and_every_generator_offers_it():
    assert fractal.thesis_params().reach_narrow_parts is False
    for generator in GENERATORS:
        assert GENERATORS[generator](reach_narrow_parts=True).reach_narrow_parts is True
        field = next(f for f in dataclasses.fields(GENERATORS[generator]) if f.name == "reach_narrow_parts")
        assert field.metadata["doc"]  # a tooltip


def test_the_pass_keeps_a_users_node_cap():
    volume = novel_crown("kettle", 64)
    tree = grow(volume, "fractal", 0)
    assert len(reach.reach_narrow_parts(volume, tree, most_nodes=5)) <= len(tree) + 5
    capped = grow(volume, "fractal", 0, reach_narrow_parts=True, max_branches=len(tree) + 3)
    assert len(capped) <= len(tree) + 4


def test_a_filled_crown_is_left_as_it_is():
    volume = novel_crown("kettle", 64)
    tree = grow(volume, "space_colonization", 0, reach_narrow_parts=False)
    tree = reach.reach_narrow_parts(volume, tree)  # what a first pass leaves, a second leaves alone
    assert reach.reach_narrow_parts(volume, tree) is tree


def test_the_route_keeps_to_the_middle_of_a_thick_corridor():
    # an L of two 9-cell-thick bars; the route from one bar's end to wood at the other's end turns the
    # corner through the bar's middle rows, not hugging its inner wall
    inside = np.zeros((40, 40, 11), bool)
    inside[1:10, 1:39, 1:10] = True
    inside[1:39, 30:39, 1:10] = True
    wood = np.zeros_like(inside)
    wood[37, 34, 5] = True
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    start = int(np.ravel_multi_index((5, 2, 5), inside.shape))
    path = reach._route(inside, to_outside, wood, start)
    cells = np.column_stack(np.unravel_index(path, inside.shape))
    assert path[-1] == start and wood.ravel()[path[0]]
    assert inside.ravel()[path].all()
    assert np.abs(cells[:, 2] - 5).max() <= 1  # along the bars' middle height
    assert to_outside.ravel()[path].min() >= 2.0  # never along a wall


def test_no_route_where_no_wood_can_be_reached():
    inside = np.zeros((6, 6, 6), bool)
    inside[1:3, 1:3, 1:3] = True
    wood = np.zeros_like(inside)
    wood[4, 4, 4] = True  # outside the crown's inside: no path
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    assert len(reach._route(inside, to_outside, wood, int(np.ravel_multi_index((1, 1, 1), inside.shape)))) == 0


def test_wood_cells_sample_only_the_part_of_a_segment_in_the_grid():
    # a trunk a thousand kilometres long under a crown far above the ground: sampled every half cell
    # over its whole length it would need 10^9 samples (the API's far-up crown ran out of memory)
    a = np.array([[0.55, 0.55, -1e6], [0.1, 0.1, 0.1]])
    b = np.array([[0.55, 0.55, 0.95], [0.1, 0.1, 0.1]])
    wood = structure.segment_cells(a, b, (10, 10, 10), np.zeros(3), 0.1)
    assert wood[5, 5].all() and wood[1, 1, 1] and wood.sum() == 11


def _chain(points, radii):
    from tree_growth.core.skeleton import Skeleton
    tree = Skeleton(np.asarray(points, float), np.arange(-1, len(points) - 1, dtype=np.int32), validate=False)
    tree.radii = np.asarray(radii, float)
    return tree


def test_host_length_is_the_thin_wood_down_to_a_limb():
    # a trunk (thick) then a twig of three 1 m segments: a bridge on the twig's tip would thicken all 3 m
    tree = _chain([[0, 0, 0], [0, 0, 1], [0, 0, 2], [1, 0, 2], [2, 0, 2], [3, 0, 2]], [1.0, 0.9, 0.8, 0.05, 0.05, 0.05])
    assert np.allclose(reach._host_lengths(tree), [0, 0, 0, 1, 2, 3])


def test_the_route_ends_on_cheap_wood_rather_than_the_nearest():
    # a straight bar: wood 3 cells from the start that would make a long thin twig carry the bridge,
    # and wood 10 cells away the bridge may fork off at no cost: the route goes on to the second
    inside = np.zeros((30, 7, 7), bool)
    inside[1:29, 1:6, 1:6] = True
    wood = np.zeros_like(inside)
    wood[8, 3, 3] = wood[15, 3, 3] = True
    land = np.full(inside.size, np.inf)
    land[np.ravel_multi_index((8, 3, 3), inside.shape)] = 40.0
    land[np.ravel_multi_index((15, 3, 3), inside.shape)] = 0.0
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    start = int(np.ravel_multi_index((5, 3, 3), inside.shape))
    assert np.unravel_index(reach._route(inside, to_outside, wood, start)[0], inside.shape) == (8, 3, 3)
    assert np.unravel_index(reach._route(inside, to_outside, wood, start, land)[0], inside.shape) == (15, 3, 3)


def test_a_routes_bends_are_cut_short_where_the_straight_line_keeps_clear():
    # a zigzag route along a thick bar becomes one straight line; round an L's corner it keeps a
    # corner cell (the straight line from end to end would leave the L)
    inside = np.zeros((40, 40, 11), bool)
    inside[1:10, 1:39, 1:10] = True
    inside[1:39, 30:39, 1:10] = True
    to_outside = np.sqrt(structure.squared_distance_to(~inside))
    zigzag = [(5 + (k % 2), 2 + k, 5) for k in range(20)]
    path = np.ravel_multi_index(tuple(np.array(zigzag).T), inside.shape)
    kept = reach._cut_corners(inside, to_outside, path, to_outside.ravel()[path])
    assert kept.tolist() == [0, len(path) - 1]
    wood = np.zeros_like(inside)
    wood[37, 34, 5] = True
    path = reach._route(inside, to_outside, wood, int(np.ravel_multi_index((5, 2, 5), inside.shape)))
    kept = reach._cut_corners(inside, to_outside, path, to_outside.ravel()[path])
    assert 3 <= len(kept) < len(path) // 3 and kept[0] == 0 and kept[-1] == len(path) - 1


def test_a_twig_never_turns_back_on_its_own_way():
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    par = np.array([-1, 0, 1], np.int64)
    assert reach._turns_back(pos, par, 2, 1.5, -0.5, 0.0)  # back toward where it came from
    assert not reach._turns_back(pos, par, 2, 2.7, 0.7, 0.0)  # on and to the side
    assert not reach._turns_back(pos, par, 0, -1.0, 0.0, 0.0)  # the bridge's first node: any way


def _ring(n=30, h=0.1):
    """A flat ring 1 m across its middle, 3 voxels wide and 3 high (a handle seen end on)."""
    c = (np.indices((n, n, 5)).transpose(1, 2, 3, 0) + 0.5) * h + np.array([-1.5, -1.5, 0.0])
    ring = (np.abs(np.hypot(c[..., 0], c[..., 1]) - 1.0) <= 0.15) & (c[..., 2] > 0.1) & (c[..., 2] < 0.4)
    return VoxelGrid(ring, np.array([-1.5, -1.5, 0.0]), h)


def test_a_point_just_outside_is_pulled_into_the_crown_and_one_inside_stays():
    volume = _ring()
    points = np.array([[0.8, 0.0, 0.25], [1.0, 0.0, 0.25], [0.0, 0.0, 0.25]])  # outside near, inside, far off
    pulled = reach._pulled_inside(volume, points, 0.2)
    assert volume.contains(pulled[:2]).all() and np.linalg.norm(pulled[0] - points[0]) <= 0.2 * np.sqrt(3) + 1e-9
    assert np.array_equal(pulled[1:], points[1:])  # (nothing inside within reach of the centre: left)


def test_a_chord_across_a_handles_bend_is_mended_to_follow_it():
    volume = _ring()
    a = np.radians([0.0, 80.0])
    chord = np.column_stack([np.cos(a), np.sin(a), [0.25, 0.25]])  # cuts the ring's inner wall
    assert reach._segment_inside(volume, chord)[0] < 0.5
    mended = reach._mended(volume, chord, 0.2)
    shares = reach._segment_inside(volume, mended)
    lengths = np.linalg.norm(np.diff(mended, axis=0), axis=1)
    assert np.array_equal(mended[[0, -1]], chord) and volume.contains(mended).all()
    assert (shares * lengths).sum() / lengths.sum() > 0.9


def test_the_cube_offsets_are_every_cell_within_reach_once():
    for reach_cells in (1, 2):
        offsets = cube_offsets(reach_cells)
        side = 2 * reach_cells + 1
        assert offsets.shape == (side ** 3, 3) and offsets.dtype == np.int64
        assert len(np.unique(offsets, axis=0)) == side ** 3  # no cell twice, so none missing
        assert np.abs(offsets).max() == reach_cells
    neighbours = cube_offsets(1)
    assert (np.abs(neighbours).sum(1) > 0).sum() == 26  # the 26 neighbours and the cell itself


def _handle_apart_below(n=128):
    """The mug of ``_handle_crown`` at twice the detail, its handle's lower end a voxel and a half
    apart from the body: at the pass's coarser detail the blocks join it to the body there too."""
    h = 3.0 / n
    c = (np.indices((n, n, n)).transpose(1, 2, 3, 0) + 0.5) * h + np.array([-1.5, -1.5, 1.5])
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    from_body = np.sqrt((x + 0.4) ** 2 + y ** 2 + (z - 3.0) ** 2)
    body = from_body <= 1.0
    ring = ((np.hypot(x - 0.75, z - 3.0) - 0.45) ** 2 + y ** 2 <= 0.1 ** 2) & (x > 0.5) & ~body
    apart = ring & (from_body <= 1.0 + 1.5 * h) & (z < 3.0)
    return VoxelGrid(body | (ring & ~apart), np.array([-1.5, -1.5, 1.5]), h)


def test_a_handle_the_coarse_route_joins_across_a_gap_is_reached_at_the_crowns_own_detail(monkeypatch):
    volume = _handle_apart_below()
    before = grow(volume, "fractal", 0, reach_narrow_parts=False)
    assert structure.largest_bare_part(volume, before) > reach.MIN_PART_SHARE  # the handle is bare
    after = reach.reach_narrow_parts(volume, before)
    assert structure.largest_bare_part(volume, after) < reach.MIN_PART_SHARE
    assert _added_segments_inside(volume, before, after) > 0.99
    monkeypatch.setattr(reach, "_fine_bridge", lambda *args: None)  # only the coarse route's lines
    coarse = reach.reach_narrow_parts(volume, before)
    assert structure.largest_bare_part(volume, coarse) > reach.MIN_PART_SHARE  # they all cross the gap
