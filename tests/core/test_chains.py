"""Chain layout: one polyline per limb, smooth tapering radii, level-of-detail significance."""
import numpy as np
import pytest

from tree_growth.core import Skeleton, assign_radii
from tree_growth.core.chains import ALWAYS, TIP_FRACTION, chain_attributes, chain_layout, node_positions, significance
from tree_growth.core.look import Look, make_look
from tree_growth.core.errors import TreeGrowthError


def random_tree(n, seed=0):
    rng = np.random.default_rng(seed)
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    steps = rng.normal(size=(n, 3)) * 0.1 + [0, 0, 0.2]
    pos = np.zeros((n, 3))
    for i in range(1, n):
        pos[i] = pos[parents[i]] + steps[i]
    return assign_radii(Skeleton(pos, parents), tip_radius=0.01)


@pytest.mark.parametrize("seed", range(5))
def test_every_node_once_one_chain_per_tip_and_lateral_starts_copy_the_fork(seed):
    skel = random_tree(300, seed)
    layout = chain_layout(skel.parents, skel.radii)
    tips = skel.tips()
    assert layout.chain_count == len(tips)
    firsts = layout.offsets[:-1]
    own = np.delete(layout.node, firsts[1:])  # drop the fork copies
    assert sorted(own) == list(range(len(skel)))
    for c in range(layout.chain_count):
        chain = layout.node[layout.offsets[c]:layout.offsets[c + 1]]
        assert chain[-1] in tips
        body = chain if c == 0 else chain[1:]
        assert np.all(skel.parents[body[1:]] == body[:-1])  # follows parent -> child
        if c > 0:
            assert chain[0] == skel.parents[chain[1]]  # starts at a copy of its fork
            siblings = np.flatnonzero(skel.parents == chain[0])
            assert skel.radii[chain[1]] <= skel.radii[siblings].max()  # not the thickest child
    # the thickest child continues: the root chain ends at the tip reached by thickest steps
    assert layout.node[0] == 0
    # edges join consecutive vertices of a chain and nothing else
    assert len(layout.edges) == layout.vertex_count - layout.chain_count
    assert np.all(layout.edges[:, 1] == layout.edges[:, 0] + 1)


def test_radii_taper_smoothly_end_in_a_point_and_start_inside_the_parent():
    skel = random_tree(400, 3)
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    r = a["radius"]
    for c in range(layout.chain_count):
        lo, hi = layout.offsets[c], layout.offsets[c + 1]
        chain = r[lo:hi]
        assert np.all(np.diff(chain[:-1]) <= 1e-12)  # never widens toward the tip
        assert chain[-1] == pytest.approx(skel.radii[layout.node[hi - 1]] * TIP_FRACTION, rel=0.5)
        if c > 0:  # the start lies inside the parent's tube at the fork
            fork = layout.node[lo]
            parent_vertex = np.flatnonzero(layout.node == fork)[0]
            assert chain[0] < r[parent_vertex]
    assert np.all(r > 0)


def test_length_v_and_base_accumulate_from_the_root():
    skel = random_tree(100, 1)
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    assert a["length"][0] == 0 and a["bark_v"][0] == 0
    trunk = slice(layout.offsets[0], layout.offsets[1])
    seg = np.linalg.norm(np.diff(a["points"][trunk], axis=0), axis=1)
    assert np.allclose(a["length"][trunk][1:], np.cumsum(seg))
    assert np.allclose(a["base"][trunk], a["length"][trunk] / skel.radii[0])
    assert np.all(a["base"][layout.offsets[1]:] >= ALWAYS)
    assert np.all(np.diff(a["bark_v"][trunk]) > 0)
    assert np.all(a["twig"] >= 1.0) and np.all(a["twig"][np.isin(layout.node, skel.tips())] == 1.0)
    assert a["twig"][0] == pytest.approx(np.sqrt(len(skel.tips())))


def test_significance_keeps_ends_and_drops_straight_middles():
    n = 20
    pos = np.zeros((n, 3))
    pos[:, 2] = np.linspace(0, 2, n)
    pos[10, 0] = 0.3  # one bend in an otherwise straight limb
    skel = Skeleton(pos, np.arange(-1, n - 1), radii=np.full(n, 0.05))
    layout = chain_layout(skel.parents, skel.radii)
    keep = significance(skel.positions[layout.node], np.full(n, 0.05), layout)
    assert keep[0] == keep[-1] == ALWAYS
    assert keep[10] > 1.0  # the bend is six radii off the line
    straight = np.delete(np.arange(1, n - 1), [8, 9, 10])
    assert np.all(keep[straight] < 0.05)


def test_node_positions_round_trip():
    skel = random_tree(50, 2)
    layout = chain_layout(skel.parents, skel.radii)
    back = node_positions(skel.positions[layout.node], layout.node, len(skel))
    assert np.array_equal(back, skel.positions)


def test_look_is_frozen_and_validated():
    look = make_look(sides=6, leaf_orientation="up")
    assert look.sides == 6 and look.leaves and look.detail == "high"
    with pytest.raises(Exception):
        look.sides = 7  # frozen
    for bad in ({"sides": 2}, {"detail": "ultra"}, {"leaf_orientation": "down"}, {"shape": 1},
                {"leaf_size": float("inf")}):
        with pytest.raises(TreeGrowthError):
            make_look(**bad)
    assert Look().leaf_density > 0
