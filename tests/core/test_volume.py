"""VoxelGrid queries and the mesh-free crown shapes box / ellipsoid / cylinder / cone."""
import numpy as np
import pytest

from tree_growth.core import SHAPES, VoxelGrid, box, cone, cylinder, ellipsoid
from tree_growth.core.errors import TreeGrowthError


def centres_of(grid):
    axes = [grid.origin[k] + (np.arange(grid.shape[k]) + 0.5) * grid.voxel_size for k in range(3)]
    return np.meshgrid(*axes, indexing="ij")


def random_grid(rng, shape=(7, 5, 6), fill=0.3):
    return VoxelGrid(rng.random(shape) < fill, origin=(-1.0, 2.0, 0.5), voxel_size=0.25)


# -- VoxelGrid ----------------------------------------------------------------------------------
def test_contains_matches_occupancy_at_every_cell_centre_and_corner_offsets(rng):
    grid = random_grid(rng)
    ijk = np.argwhere(np.ones(grid.shape, bool))
    for offset in (0.5, 0.01, 0.99):
        pts = grid.origin + (ijk + offset) * grid.voxel_size
        assert np.array_equal(grid.contains(pts), grid.occupancy[tuple(ijk.T)])


def test_contains_is_false_outside_and_for_nan(rng):
    grid = VoxelGrid(np.ones((3, 3, 3), bool), origin=(0, 0, 0), voxel_size=1.0)
    lo, hi = grid.bounds
    pts = np.array([lo - 1e-9, hi + 1e-9, [np.nan, 1, 1], [1, np.inf, 1], [1.5, 1.5, 3.0], [1.5, 1.5, 2.999]])
    assert grid.contains(pts).tolist() == [False, False, False, False, False, True]


def test_sample_lies_inside_and_follows_density(rng):
    grid = random_grid(rng, shape=(20, 20, 20), fill=0.5)
    pts = grid.sample(5000, rng)
    assert pts.shape == (5000, 3) and grid.contains(pts).all()
    lo, hi = grid.occupied_bounds()
    mid_x = (lo[0] + hi[0]) / 2
    weighted = grid.sample(5000, rng, density=lambda c: (c[:, 0] > mid_x).astype(float))
    assert grid.contains(weighted).all()
    assert np.mean(weighted[:, 0] > mid_x) > 0.97  # cells on the low side have zero weight
    with pytest.raises(ValueError, match="density"):
        grid.sample(10, rng, density=lambda c: np.zeros(len(c)))


def test_sample_is_reproducible_by_seed(rng):
    grid = random_grid(rng)
    assert np.array_equal(grid.sample(50, 7), grid.sample(50, 7))


def test_empty_grid_refuses_to_sample_or_bound():
    grid = VoxelGrid(np.zeros((4, 4, 4), bool), (0, 0, 0), 1.0)
    assert grid.is_empty() and grid.cell_count == 0 and grid.volume == 0.0
    with pytest.raises(ValueError, match="empty"):
        grid.sample(3)
    with pytest.raises(ValueError, match="empty"):
        grid.occupied_bounds()


def test_occupied_bounds_and_cell_centres(rng):
    occ = np.zeros((10, 8, 6), bool)
    occ[2:5, 3, 1:6] = True
    occ[7, 6, 2] = True
    grid = VoxelGrid(occ, origin=(1.0, 0.0, -2.0), voxel_size=0.5)
    lo, hi = grid.occupied_bounds()
    np.testing.assert_allclose(lo, (1.0 + 2 * 0.5, 3 * 0.5, -2.0 + 0.5))
    np.testing.assert_allclose(hi, (1.0 + 8 * 0.5, 7 * 0.5, -2.0 + 6 * 0.5))
    c = grid.cell_centers()
    assert len(c) == grid.cell_count == occ.sum()
    assert grid.contains(c).all()
    assert grid.volume == pytest.approx(occ.sum() * 0.125)


def test_downsample_keeps_every_inside_point_and_scales_cells(rng):
    grid = random_grid(rng, shape=(30, 22, 17), fill=0.02)
    coarse = grid.downsample(8)
    assert coarse.voxel_size == pytest.approx(grid.voxel_size * 4)
    assert coarse.resolution <= 8
    np.testing.assert_allclose(coarse.origin, grid.origin)
    pts = grid.sample(3000, rng)
    assert coarse.contains(pts).all()  # a coarse cell is inside when any fine cell is
    assert coarse.cell_count < grid.cell_count


@pytest.mark.parametrize("occ, origin, size, message", [
    (np.zeros((4, 4), bool), (0, 0, 0), 1.0, "3-D"),
    (np.zeros((2, 2, 2), bool), (0, 0, 0), 0.0, "positive"),
    (np.zeros((2, 2, 2), bool), (0, np.nan, 0), 1.0, "finite"),
])
def test_bad_grid_raises(occ, origin, size, message):
    with pytest.raises(ValueError, match=message):
        VoxelGrid(occ, origin, size)


# -- shapes ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("resolution", [16, 33, 64, 127])
@pytest.mark.parametrize("size", [(3, 3, 3), (1.0, 2.5, 4.0), (5.0, 0.7, 0.7), (0.3, 0.3, 0.3)])
def test_shape_grid_frame(name, resolution, size):
    grid = SHAPES[name](center=(1.0, -2.0, 3.0), size=size, resolution=resolution)
    assert grid.resolution == resolution  # the longest side, margin included
    assert grid.voxel_size == pytest.approx(max(size) / (resolution - 2))
    occ = grid.occupancy
    assert not (occ[[0, -1]].any() or occ[:, [0, -1]].any() or occ[:, :, [0, -1]].any())  # margin
    lo, hi = grid.occupied_bounds()
    # centred; the cells whose centres lie inside span the size to within one cell
    # (a cone's pointed top may hold no cell centre, so only x and y centre for it)
    axes = 2 if name == "cone" else 3
    np.testing.assert_allclose(((lo + hi) / 2)[:axes], (1.0, -2.0, 3.0)[:axes], atol=grid.voxel_size * 0.51)
    assert np.all(hi - lo <= np.asarray(size) + grid.voxel_size * (1 + 1e-9))
    if name == "box":
        np.testing.assert_allclose(hi - lo, size, atol=grid.voxel_size * (1 + 1e-9))


@pytest.mark.parametrize("name, fraction", [
    ("box", 1.0), ("ellipsoid", np.pi / 6), ("cylinder", np.pi / 4), ("cone", np.pi / 12),
])
def test_shape_volumes(name, fraction):
    size = np.array([2.0, 3.0, 4.0])
    grid = SHAPES[name](center=(0, 0, 5), size=size, resolution=96)
    assert grid.volume == pytest.approx(fraction * size.prod(), rel=0.03)


def test_shapes_are_the_cells_whose_centres_are_inside():
    c, r, h = np.array([0.0, 1.0, 4.0]), 1.5, 3.0
    x, y, z = centres_of(cylinder(center=c, size=(2 * r, 2 * r, h), resolution=40))
    grid = cylinder(center=c, size=(2 * r, 2 * r, h), resolution=40)
    expected = ((x - c[0]) ** 2 + (y - c[1]) ** 2 <= r * r) & (np.abs(z - c[2]) <= h / 2)
    assert np.array_equal(grid.occupancy, expected)
    grid = ellipsoid(center=c, size=(2.0, 3.0, 1.0), resolution=40)
    x, y, z = centres_of(grid)
    expected = ((x - c[0]) / 1.0) ** 2 + ((y - c[1]) / 1.5) ** 2 + ((z - c[2]) / 0.5) ** 2 <= 1.0
    assert np.array_equal(grid.occupancy, expected)


def test_cone_is_wide_at_the_bottom_and_pointed_at_the_top():
    grid = cone(center=(0, 0, 3), size=(2, 2, 4), resolution=64)
    layers = grid.occupancy.sum(axis=(0, 1))
    filled = np.flatnonzero(layers)
    counts = layers[filled]
    assert np.all(np.diff(counts) <= 0)  # never widens going up
    assert counts[0] > 20 * counts[-1]
    lo, hi = grid.occupied_bounds()
    assert lo[2] == pytest.approx(1.0, abs=grid.voxel_size) and hi[2] == pytest.approx(5.0, abs=grid.voxel_size)


def test_box_contains_exactly_its_inside():
    grid = box(center=(0, 0, 3), size=(3, 2, 1), resolution=50)
    inside = np.array([[1.4, 0.9, 3.4], [-1.4, -0.9, 2.6], [0, 0, 3]])
    outside = np.array([[1.6, 0, 3], [0, 1.1, 3], [0, 0, 3.6], [0, 0, 2.4]])
    assert grid.contains(inside).all() and not grid.contains(outside).any()


@pytest.mark.parametrize("kwargs, message", [
    (dict(size=(1, -1, 1)), "size"),
    (dict(size=(1, 0, 1)), "size"),
    (dict(center=(0, np.nan, 0)), "finite"),
    (dict(size=(1, np.inf, 1)), "size"),
    (dict(resolution=7), "resolution"),
    (dict(resolution=1025), "resolution"),
    (dict(resolution=513), "between 8 and 512"),  # the Detail cap: 1024 built a 1 GB grid unasked
])
@pytest.mark.parametrize("name", sorted(SHAPES))
def test_bad_shape_arguments_raise(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        SHAPES[name](**kwargs)


def test_mesh_free_shapes_share_the_detail_settings_cap():
    from tree_growth.core import volume as vol
    from tree_growth.core.voxelize import MAX_RESOLUTION
    assert vol.MAX_SHAPE_RESOLUTION == MAX_RESOLUTION
    assert ellipsoid(size=(3, 3, 3), resolution=vol.MAX_SHAPE_RESOLUTION).resolution == vol.MAX_SHAPE_RESOLUTION


def test_mesh_free_shapes_are_evaluated_a_slab_at_a_time(monkeypatch):
    # at resolution 1024 the shape's float64 temporaries over the whole grid peaked at 8.6 GB; a slab
    # at a time they stay small, and the grid is the same cell for cell
    from tree_growth.core import volume as vol
    whole = vol.ellipsoid(center=(0.3, -0.2, 3), size=(3, 2.2, 2.6), resolution=60)
    seen = []

    def ball(x, y, z):
        seen.append(np.broadcast(x, y, z).size)
        return x * x + y * y + z * z <= 1.0
    monkeypatch.setattr(vol, "_SHAPE_SLAB_CELLS", 1000)
    sliced = vol._shape_grid((0.3, -0.2, 3), (3, 2.2, 2.6), 60, ball)
    assert np.array_equal(sliced.occupancy, whole.occupancy)
    assert np.array_equal(sliced.origin, whole.origin)
    assert max(seen) <= whole.shape[0] * whole.shape[1] < whole.occupancy.size // 10


def test_inside_sample_is_every_sth_cell_centre_and_stays_small(monkeypatch):
    import tracemalloc
    from tree_growth.core import volume as vol
    grid = ellipsoid(center=(0.2, -0.1, 3), size=(3, 2.4, 2.2), resolution=60)
    every = grid.cell_centers()
    same, step = grid.inside_sample(len(every))
    assert step == 1 and np.array_equal(same, every)
    monkeypatch.setattr(vol, "_SAMPLE_SLAB_CELLS", 500)  # many slabs, so the ordinals cross slab edges
    for most in (1, 7, 1000, len(every) - 1):
        some, step = grid.inside_sample(most)
        assert step == -(-len(every) // most) and len(some) <= most
        assert np.array_equal(some, every[::step])
    monkeypatch.undo()
    big = ellipsoid(size=(3, 3, 3), resolution=256)  # 8.8M inside cells: cell_centers peaks at ~0.6 GB
    tracemalloc.start()
    try:
        some, step = big.inside_sample(10_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(some) <= 10_000 and big.contains(some).all()
    assert peak < 0.1 * 72 * big.cell_count  # under a tenth of cell_centers' peak


def test_a_shape_thinner_than_one_voxel_is_refused():
    # a 1 cm x 1 km ellipsoid at detail 128 filled one row of 7.8 m cells (a 26-node tree)
    with pytest.raises(TreeGrowthError, match="thinner than one voxel"):
        ellipsoid(size=(1000, 0.01, 0.01), resolution=128)
    assert ellipsoid(size=(3, 3, 3 / 125), resolution=128).cell_count > 0  # one voxel thick: still a crown


@pytest.mark.parametrize("values", [np.full((4, 4, 4), np.nan), np.full((4, 4, 4), 0.3), np.full((4, 4, 4), 2)])
def test_occupancy_numbers_other_than_0_and_1_are_refused(values):
    # a float field of NaN was read as all inside and grew a tree filling the grid
    with pytest.raises(TreeGrowthError, match="True / False"):
        VoxelGrid(values, (0, 0, 0), 0.1)
    zeros_and_ones = (np.arange(64).reshape(4, 4, 4) % 2).astype(float)
    assert VoxelGrid(zeros_and_ones, (0, 0, 0), 0.1).cell_count == 32


def test_cell_count_comes_from_the_one_cached_moments_pass(monkeypatch):
    from tree_growth.core import volume as vol
    grid = ellipsoid(size=(3, 2, 2), resolution=40)
    calls = []
    kernel = vol._moments_kernel
    monkeypatch.setattr(vol, "_moments_kernel", lambda *a: calls.append(1) or kernel(*a))
    assert grid.cell_count == int(grid.occupancy.sum())
    grid.occupied_bounds(), grid.center_of_mass(), grid.cell_count
    assert len(calls) == 1  # (cell_count summed the whole grid again: 0.15 s at detail 512)
    assert VoxelGrid(np.zeros((3, 3, 3), bool), (0, 0, 0), 1.0).cell_count == 0


def test_a_grids_ground_is_checked_and_kept_by_downsample():
    grid = VoxelGrid(np.ones((4, 4, 4), bool), (0, 0, 1), 0.25, ground=0.5)
    assert grid.downsample(2).ground == 0.5 and VoxelGrid(grid.occupancy, (0, 0, 1), 0.25).ground is None
    for bad in (float("nan"), float("inf"), "0", True):
        with pytest.raises(TreeGrowthError, match="ground"):
            VoxelGrid(np.ones((2, 2, 2), bool), (0, 0, 0), 1.0, ground=bad)


def test_uniform_samples_are_the_same_points_without_listing_every_inside_cell(monkeypatch):
    # sample() listed every inside cell first (np.flatnonzero: 4.6 s and 0.5 GB at detail 512 to pick 2000
    # points); it now finds the picked ranks a layer at a time, giving the same points
    grid = ellipsoid(center=(0.2, 0, 3), size=(3, 2.5, 2), resolution=48)
    cells = np.flatnonzero(grid.occupancy.ravel())
    rng = np.random.default_rng(11)
    ranks = rng.integers(0, len(cells), size=777)
    expected = grid.origin + (np.column_stack(np.unravel_index(cells[ranks], grid.shape)) + rng.random((777, 3))) \
        * grid.voxel_size
    monkeypatch.setattr(np, "flatnonzero", _only_small(np.flatnonzero, grid.occupancy.size // 4))
    assert np.array_equal(grid.sample(777, np.random.default_rng(11)), expected)


def _only_small(flatnonzero, most):
    def guarded(a):
        assert np.size(a) <= most, "the whole grid was listed"
        return flatnonzero(a)
    return guarded


@pytest.mark.parametrize("most", [float("nan"), float("inf"), "x", 2.5, True])
def test_inside_samples_size_must_be_a_whole_number(most):
    grid = ellipsoid(resolution=32)
    with pytest.raises(TreeGrowthError, match="whole number"):
        grid.inside_sample(most)
    with pytest.raises(TreeGrowthError, match="whole number"):
        grid.centres_every(most)
    assert len(grid.inside_sample(4.0)[0]) <= 4  # (a whole float is fine)
