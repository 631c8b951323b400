"""The budget before the work: honest upper bounds, held against real runs, and a clear refusal."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tree_growth.core import budget, ellipsoid
from tree_growth.core.errors import TreeGrowthError

from support import ROOT

_MEASURE = """
import sys, json, gc
sys.path.insert(0, {root!r})
sys.path.insert(0, {root!r} + '/tests')
from tree_growth.core import ellipsoid, grow
from tree_growth.core.budget import estimate_grow
from novel_crowns import novel_crown

def status(key):
    for line in open('/proc/self/status'):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

generator, params, center, size = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
resolution = params.pop("resolution", 48)
grow(ellipsoid(resolution=24), generator, 0)  # compile first: the budget is for the work, not the JIT
volume = novel_crown(center, resolution) if isinstance(center, str) else ellipsoid(center=center, size=size,
                                                                                   resolution=resolution)
gc.collect()
open('/proc/self/clear_refs', 'w').write('5')  # restart the peak-memory mark
base = status('VmRSS')
skeleton = grow(volume, generator, 0, **params)
peak = status('VmHWM') - base
e = estimate_grow(volume, generator, params)
print(json.dumps(dict(nodes=len(skeleton), peak=peak, est_nodes=e.nodes, est_bytes=e.bytes)))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/clear_refs"), reason="needs Linux /proc to measure peak memory")
@pytest.mark.parametrize("generator, params, center, size", [
    ("space_colonization", {}, [0, 0, 3], [3, 3, 3]),
    ("space_colonization", {"attraction_points": 20000, "max_nodes": 400000}, [0, 0, 3], [3, 3, 3]),
    ("space_colonization", {"max_nodes": 20000}, [0, 0, 3], [0.001, 0.001, 0.001]),  # a tiny crown high up
    ("fractal", {"max_branches": 300000, "iterations": 300000}, [0, 0, 3], [3, 3, 3]),
    ("fractal", {"constrained": False}, [0, 0, -3], [3, 3, 3]),
    ("particle_flow", {"particle_count": 3000}, [0, 0, 3], [3, 3, 3]),
    ("particle_flow", {}, [0, 0, 3], [0.001, 0.001, 0.001]),
    # at a high detail the cells dominate: the fractal lists every inside cell, and so does space
    # colonization under a ring (the flat hoop); both passed their old estimate
    ("fractal", {"resolution": 224}, [0, 0, 3], [3, 3, 3]),
    ("space_colonization", {"resolution": 320}, "hoop", None),
    ("fractal", {"resolution": 320}, "hoop", None),
    ("particle_flow", {"resolution": 256}, [0, 0, 3], [4, 4, 4]),
])
def test_grow_estimate_is_an_upper_bound_of_a_real_grow(generator, params, center, size):
    got = _measured_grow(generator, params, center, size)
    assert got["nodes"] <= got["est_nodes"], got
    assert got["peak"] <= got["est_bytes"], got
    if params.get("resolution", 0) >= 256:
        # where the grid dominates, the estimate is near the peak, not a wild multiple of it
        assert got["est_bytes"] <= 3 * got["peak"], got


def _measured_grow(generator, params, center, size):
    run = subprocess.run([sys.executable, "-c", _MEASURE.format(root=str(ROOT)), generator, json.dumps(params),
                          json.dumps(center), json.dumps(size)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_at_detail_512_the_estimates_follow_the_measured_peaks():
    """A 4 m ellipsoid at detail 512 (too slow to grow in a test) measured 0.17 GB (space colonization),
    0.46 GB (fractal) and 1.23 GB (particle flow) peak RSS; the estimates were 8.9 and 6.6 GB for the
    first two while they listed every inside cell. By reasoning: space colonization keeps ~1 byte a
    cell of derived grids, the fractal a pocket's cells and its crowding grid beside the crown's
    (~3 bytes), particle flow its exit guide (int32) and coarse copies (~9 bytes); the two that list
    inside cells list at most INSIDE_SAMPLE_MOST of them."""
    from tree_growth.core.volume import INSIDE_SAMPLE_MOST, VoxelGrid
    occupancy = np.zeros((512, 512, 512), bool)
    occupancy[1:-1, 1:-1, 1:-1] = True  # the worst crown for the listing: the whole grid inside
    volume = VoxelGrid(occupancy, (-2.0, -2.0, 1.0), 4.0 / 512)
    est = {g: budget.estimate_grow(volume, g).bytes for g in ("space_colonization", "fractal", "particle_flow")}
    assert est["space_colonization"] < est["fractal"] < est["particle_flow"], est
    cells = occupancy.size
    assert est["space_colonization"] < 2.5 * cells + 120 * INSIDE_SAMPLE_MOST + 2**27, est  # ~0.5 GB
    assert est["fractal"] < 6 * cells + 120 * INSIDE_SAMPLE_MOST + 2**27, est  # ~0.9 GB
    assert est["particle_flow"] < 14 * cells + 2**28, est  # ~1.9 GB
    measured = {"space_colonization": 0.17e9, "fractal": 0.46e9, "particle_flow": 1.23e9}
    assert all(measured[g] <= est[g] <= 4 * measured[g] for g in est), est


def test_a_listing_of_inside_cells_is_capped_and_gives_every_cell_below_the_cap():
    """The fractal's low limbs and crown start, space colonization's ring limbs and arch test read
    the inside cells from VoxelGrid.inside_sample: every cell up to INSIDE_SAMPLE_MOST (so the trees
    at detail 128 are the ones every cell gives), every s-th above (the listing took 3.5 GB at 512)."""
    from tree_growth.core.volume import INSIDE_SAMPLE_MOST
    small = ellipsoid(resolution=64)
    cells, step = small.inside_sample()
    assert step == 1 and np.array_equal(cells, small.cell_centers())
    index, step = small.inside_index_sample()
    assert step == 1 and np.array_equal(index, np.argwhere(small.occupancy))
    big = ellipsoid(size=(4, 4, 4), resolution=192)  # 3.5M inside cells
    cells, step = big.inside_sample()
    assert step == 2 and len(cells) <= INSIDE_SAMPLE_MOST
    assert np.array_equal(cells, big.cell_centers()[::2])
    assert np.array_equal(big.centres_every(7), big.cell_centers()[::7])


def test_check_refuses_with_the_estimate_and_the_limit():
    volume = ellipsoid(resolution=32)
    huge = budget.estimate_grow(volume, "particle_flow", {"particle_count": 200_000, "max_iterations": 100_000})
    with pytest.raises(TreeGrowthError, match=r"nodes.*GiB.*more than the .* this machine can spare"):
        budget.check(huge)
    small = budget.estimate_grow(volume, "space_colonization", {})
    assert budget.check(small) is small
    with pytest.raises(TreeGrowthError):
        budget.check(small, limit_bytes=1024)


def test_a_tiny_crown_high_above_the_ground_is_priced_by_its_trunk():
    """Issue 17: an ellipsoid of 1e-6 at z = 3 tried to allocate 2.2 GiB of trunk guide points."""
    volume = ellipsoid(center=(0, 0, 3), size=(1e-6, 1e-6, 1e-6), resolution=16)
    estimate = budget.estimate_grow(volume, "space_colonization", {})
    normal = budget.estimate_grow(ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=16), "space_colonization")
    assert estimate.bytes > 100 * normal.bytes


def test_crown_box_works_without_a_volume_and_bad_boxes_are_refused():
    e = budget.estimate_grow(((-1, -1, 2), (1, 1, 4)), "fractal", {})
    assert e.nodes > 0 and e.bytes > budget.FIXED_BYTES
    with pytest.raises(TreeGrowthError):
        budget.estimate_grow(((0, 0, 0), (0, 1, 1)), "fractal")
    with pytest.raises(TreeGrowthError):
        budget.estimate_grow(((0, 0, 0), (np.nan, 1, 1)), "fractal")


def test_mesh_estimate_counts_match_the_chain_layout():
    from tree_growth.core.look import make_look
    bare = make_look(sides=8, rings=8, leaves=False)
    counts = budget.TreeCounts(nodes=2001, chains=500, trunk_edges=10, leaf_edges=1000, leaf_length=25.0)
    e = budget.estimate_mesh(counts, bare)
    rings = 1990 * 8 + 10 * 24 + 500  # rings a span (the trunk 24 for its flare) plus each limb's last
    assert e.vertices == rings * 8 and e.triangles == 2 * (rings - 500) * 8 + 2 * 500 * 6
    leafy = budget.estimate_mesh(counts, make_look(sides=8, rings=8, leaf_density=40.0))
    leaves = 40 * 25 + 1000  # density x length, plus one an edge for the random rounding
    assert 8 * leaves <= leafy.vertices - e.vertices <= 8 * (leaves + 1) and leafy.bytes > e.bytes
    low = budget.estimate_mesh(counts, make_look(sides=8, rings=8, leaves=False, detail="low"))
    assert low.vertices < e.vertices
    for sides, rings in ((2, 8), (8, 0), (0, 0)):
        with pytest.raises(TreeGrowthError):
            budget.estimate_mesh(counts, sides=sides, rings=rings)


def test_tree_counts_read_the_chain_layout_off_a_skeleton():
    from tree_growth.core import Skeleton, assign_radii, chains
    rng = np.random.default_rng(3)
    n = 400
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int64)])
    pos = np.zeros((n, 3))
    for i in range(1, n):
        pos[i] = pos[parents[i]] + [0.0, 0.0, 0.1]
    tree = assign_radii(Skeleton(pos, parents), tip_radius=0.01)
    layout = chains.chain_layout(tree.parents, tree.radii)
    counts = budget.tree_counts(tree, leaf_reach=100.0)  # every edge is thin enough
    assert counts.nodes == n and counts.chains == layout.chain_count
    assert counts.trunk_edges == layout.offsets[1] - 1
    assert counts.leaf_edges == n - 1 and abs(counts.leaf_length - 0.1 * (n - 1)) < 1e-9
    assert budget.tree_counts(tree, leaf_reach=1.0).leaf_edges < n - 1


def test_memory_limit_is_half_the_free_memory_with_a_floor(monkeypatch):
    monkeypatch.setattr(budget, "available_bytes", lambda: 8 * 2**30)
    assert budget.memory_limit() == 4 * 2**30
    monkeypatch.setattr(budget, "available_bytes", lambda: 2**20)
    assert budget.memory_limit() == budget.MIN_LIMIT_BYTES
    monkeypatch.setattr(budget, "available_bytes", lambda: None)
    assert budget.memory_limit() == budget.FALLBACK_LIMIT_BYTES


def test_available_bytes_reads_this_machine():
    free = budget.available_bytes()
    if sys.platform.startswith("linux"):
        with open("/proc/meminfo") as fh:
            fields = dict(line.split(":", 1) for line in fh)
        expected = int(fields["MemAvailable"].split()[0]) * 1024
        assert abs(free - expected) < 0.25 * expected  # read moments apart, so nearly the same
    assert free is None or free > 0


# -- bad input: one clear TreeGrowthError (each was a ValueError, TypeError or numba's TypingError)
@pytest.mark.parametrize("call, message", [
    (lambda v: budget.check(budget.estimate_grow(v), float("nan")), "memory limit"),
    (lambda v: budget.check(budget.estimate_grow(v), "10"), "memory limit"),
    (lambda v: budget.estimate_grow(v, "fractal", [1, 2]), "params are a dict"),
    (lambda v: budget.estimate_grow(("ab", "cd")), "crown box"),
    (lambda v: budget.estimate_mesh(budget.TreeCounts(10, 2, 3), sides=float("nan")), "3 sides"),
    (lambda v: budget.estimate_mesh(budget.TreeCounts(10, 2, 3), rings="x"), "3 sides"),
])
def test_bad_budget_input_is_one_clear_message(call, message):
    with pytest.raises(TreeGrowthError, match=message):
        call(ellipsoid(resolution=32))


@pytest.mark.parametrize("mesh", [(np.zeros((3, 3)),), "mesh", (1, 2, 3)])
def test_a_crown_mesh_that_is_not_a_pair_is_refused(mesh):
    from tree_growth.core import pipeline
    from tree_growth.core.settings import GrowRequest
    request = GrowRequest.build(voxels={"resolution": 64})
    with pytest.raises(TreeGrowthError, match="pair"):
        pipeline.crown_volume(request, mesh)
