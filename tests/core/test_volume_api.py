"""VoxelGrid basics the generators rely on: contains, sample, bounds."""
import numpy as np

from tree_growth.core import VoxelGrid


def test_contains_and_sample_agree_on_a_hand_made_grid():
    occ = np.zeros((4, 4, 4), bool)
    occ[1, 2, 3] = True
    vol = VoxelGrid(occ, origin=(10.0, 0.0, -1.0), voxel_size=0.5)
    inside = np.array([[10.75, 1.25, 0.75]])
    assert vol.contains(inside).tolist() == [True]
    assert vol.contains([[10.2, 1.25, 0.75], [np.nan, 0, 0], [99, 99, 99]]).tolist() == [False] * 3
    pts = vol.sample(500, np.random.default_rng(0))
    assert vol.contains(pts).all()
    lo, hi = vol.occupied_bounds()
    assert np.allclose(lo, [10.5, 1.0, 0.5]) and np.allclose(hi, [11.0, 1.5, 1.0])


def test_sample_is_seeded_and_follows_density():
    occ = np.zeros((2, 1, 1), bool)
    occ[:, 0, 0] = True
    vol = VoxelGrid(occ, (0, 0, 0), 1.0)
    a = vol.sample(50, np.random.default_rng(5))
    assert np.array_equal(a, vol.sample(50, np.random.default_rng(5)))
    right = vol.sample(200, np.random.default_rng(1), density=lambda c: (c[:, 0] > 1.0).astype(float))
    assert (right[:, 0] >= 1.0).all()
