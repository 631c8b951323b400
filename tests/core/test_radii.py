"""da Vinci radii: tips get the base radius, r_parent^x = sum of r_child^x, thickness scales."""
import numpy as np
import pytest

from tree_growth.core.radii import assign_radii, davinci_radii
from tree_growth.core.skeleton import Skeleton


def random_tree(n, rng):
    """Parents drawn among earlier nodes (stored before children), positions irrelevant."""
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    return Skeleton(rng.normal(size=(n, 3)), parents)


@pytest.mark.parametrize("exponent", [1.8, 2.0, 2.3])
def test_tips_and_parents_follow_da_vinci(rng, exponent):
    skel = random_tree(500, rng)
    radii = davinci_radii(skel, tip_radius=0.02, exponent=exponent)
    counts = skel.child_counts()
    np.testing.assert_allclose(radii[counts == 0], 0.02)
    child_sum = np.zeros(len(skel))
    np.add.at(child_sum, skel.parents[1:], radii[1:] ** exponent)
    inner = counts > 0
    np.testing.assert_allclose(radii[inner] ** exponent, child_sum[inner], rtol=1e-12)


def test_a_chain_keeps_the_tip_radius_and_a_fork_thickens():
    chain = Skeleton(np.zeros((4, 3)), [-1, 0, 1, 2])
    np.testing.assert_allclose(davinci_radii(chain, tip_radius=0.1), 0.1)
    fork = Skeleton(np.zeros((3, 3)), [-1, 0, 0])
    np.testing.assert_allclose(davinci_radii(fork, tip_radius=0.1, exponent=2.0)[0], 0.1 * np.sqrt(2.0))


def test_thickness_scales_every_radius(rng):
    skel = random_tree(200, rng)
    base = davinci_radii(skel, tip_radius=0.01)
    np.testing.assert_allclose(davinci_radii(skel, tip_radius=0.01, thickness=2.5), 2.5 * base)
    assert assign_radii(skel, tip_radius=0.01, thickness=0.5, taper=0.0) is skel
    np.testing.assert_allclose(skel.radii, 0.5 * base)


def test_bigger_exponent_gives_a_thinner_trunk(rng):
    skel = random_tree(300, rng)
    assert davinci_radii(skel, exponent=2.3)[0] < davinci_radii(skel, exponent=1.8)[0]


@pytest.mark.parametrize("kwargs", [dict(exponent=0.5), dict(exponent=5.0), dict(tip_radius=0.0),
                                    dict(tip_radius=-1.0), dict(thickness=0.0), dict(tip_radius=np.inf),
                                    dict(tip_radius=1e-200)])
def test_bad_settings_raise(rng, kwargs):
    with pytest.raises(ValueError):
        davinci_radii(random_tree(10, rng), **kwargs)


def test_taper_thickens_toward_the_root_and_keeps_da_vinci_an_inequality(rng):
    from tree_growth.core.radii import tapered_radii
    skel = random_tree(400, rng)
    plain = davinci_radii(skel, tip_radius=0.01)
    tapered = tapered_radii(skel, tip_radius=0.01, taper=1.0)
    counts = skel.child_counts()
    np.testing.assert_allclose(tapered[counts == 0] >= 0.01, True)
    assert tapered[0] == pytest.approx(2.0 * plain[0])  # the root's reach is the whole tree's
    child_sum = np.zeros(len(skel))
    np.add.at(child_sum, skel.parents[1:], tapered[1:] ** 2)
    inner = counts > 0
    assert np.all(tapered[inner] ** 2 >= child_sum[inner] * (1 - 1e-12))


def test_a_tapered_trunk_is_thicker_at_the_ground_than_at_its_fork():
    # a 10-node vertical trunk, then a fork into two 5-node limbs
    trunk = [[0, 0, z] for z in range(10)]
    left = [[-k, 0, 9 + k] for k in range(1, 6)]
    right = [[k, 0, 9 + k] for k in range(1, 6)]
    parents = list(range(-1, 9)) + [9, 10, 11, 12, 13] + [9, 15, 16, 17, 18]
    skel = Skeleton(np.array(trunk + left + right, float), parents)
    plain = assign_radii(skel.copy(), tip_radius=0.01, taper=0.0).radii
    tapered = assign_radii(skel.copy(), tip_radius=0.01).radii
    assert plain[0] == pytest.approx(plain[9])  # da Vinci alone: a pole up to the fork
    assert tapered[0] > 1.15 * tapered[9]
    assert np.all(np.diff(tapered[:10]) < 0)  # thinner all the way up


def test_bad_taper_raises():
    from tree_growth.core.errors import TreeGrowthError
    with pytest.raises(TreeGrowthError, match="taper"):
        assign_radii(Skeleton(np.zeros((2, 3)), [-1, 0]), taper=-1)
