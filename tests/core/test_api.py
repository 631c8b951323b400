"""The public core API: bpy-free, Skeleton files, the generator registry, parameters."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

import tree_growth
from tree_growth.core import GENERATORS, Skeleton, VoxelGrid, ellipsoid, grow, make_params
from tree_growth.core.generators.params import describe

from support import ROOT


def test_core_never_imports_blender_modules():
    code = ("import sys, tree_growth.core, tree_growth;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('bpy', 'gpu', 'mathutils', 'bmesh'));"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_package_reexports_the_core_api():
    for name in ("VoxelGrid", "voxelize", "Skeleton", "grow", "GENERATORS"):
        assert getattr(tree_growth, name) is getattr(tree_growth.core, name)


def _small_tree():
    pos = np.array([[0, 0, 0], [0, 0, 1], [0.5, 0, 1.6], [-0.4, 0.1, 1.7], [0.7, 0, 2.0]], float)
    return Skeleton(pos, [-1, 0, 1, 1, 2], radii=[0.2, 0.2, 0.1, 0.1, 0.05])


def test_skeleton_save_load_roundtrip_with_named_arrays(tmp_path):
    skel = _small_tree()
    path = tmp_path / "tree.npz"
    skel.save(path)
    with np.load(path) as data:
        assert set(data.files) == {"positions", "parents", "radii", "depth"}
        assert data["parents"].tolist() == [-1, 0, 1, 1, 2]
    back = Skeleton.load(path)
    assert back.equals(skel)
    assert back.depth.tolist() == [0, 1, 2, 2, 3]


def test_skeleton_rejects_children_before_parents_and_bad_files(tmp_path):
    with pytest.raises(ValueError, match="parent"):
        Skeleton(np.zeros((3, 3)), [-1, 2, 0])
    with pytest.raises(ValueError, match="root"):
        Skeleton(np.zeros((2, 3)), [0, 0])
    with pytest.raises(ValueError, match="finite"):
        Skeleton([[0, 0, 0], [np.nan, 0, 0]], [-1, 0])
    np.savez(tmp_path / "other.npz", positions=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="missing"):
        Skeleton.load(tmp_path / "other.npz")


def test_children_csr_matches_parents():
    skel = _small_tree()
    start, index = skel.children()
    kids = {i: sorted(index[start[i]:start[i + 1]].tolist()) for i in range(len(skel))}
    assert kids == {0: [1], 1: [2, 3], 2: [4], 3: [], 4: []}
    assert skel.tips().tolist() == [3, 4]


def test_registry_offers_every_generator_with_documented_parameters():
    assert "space_colonization" in GENERATORS
    for name, cls in GENERATORS.items():
        assert dataclasses.is_dataclass(cls)
        assert cls.__dataclass_params__.frozen
        for field, default, meta in describe(cls):
            assert meta["doc"], f"{name}.{field} has no tooltip"
            make_params(name, **{field: default})  # every default passes its own range


def test_grow_rejects_unknown_generators_parameters_and_ranges():
    vol = ellipsoid(resolution=32)
    with pytest.raises(ValueError, match="unknown generator"):
        grow(vol, generator="l_system")
    with pytest.raises(ValueError, match="unknown parameter"):
        grow(vol, no_such_parameter=3)
    cls = GENERATORS["space_colonization"]
    field, default, meta = next((f, d, m) for f, d, m in describe(cls)
                                if isinstance(d, (int, float)) and not isinstance(d, bool) and m["max"] is not None)
    with pytest.raises(ValueError, match=field):
        grow(vol, **{field: meta["max"] * 10 + 1})
    with pytest.raises(ValueError, match="empty"):
        grow(VoxelGrid(np.zeros((4, 4, 4), bool), (0, 0, 0), 1.0))


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_every_generator_grows_a_valid_tree_the_same_way(generator):
    vol = ellipsoid(center=(0, 0, 4), size=(3, 3, 2.5), resolution=48)
    a = grow(vol, generator=generator, seed=3)
    b = grow(vol, generator=generator, seed=3)
    assert isinstance(a, Skeleton) and len(a) > 10
    assert a.equals(b)
    a.validate()
    assert abs(a.positions[0, 2]) < 1e-9  # crown above z=0: the root stands on the ground


def test_pipeline_picks_a_tip_radius_that_scales_with_the_crown():
    from tree_growth.core.pipeline import grow_tree
    small = ellipsoid(center=(0, 0, 0.5), size=(0.15, 0.15, 0.12), resolution=48)
    big = ellipsoid(center=(0, 0, 15), size=(15, 15, 12), resolution=48)
    s, info_s = grow_tree(small, seed=1)
    b, info_b = grow_tree(big, seed=1)
    assert info_b["tip_radius"] == pytest.approx(100 * info_s["tip_radius"], rel=0.05)
    assert s.radii[s.tips()].max() == pytest.approx(info_s["tip_radius"])
    assert s.radii[0] < 0.15 / 4  # the trunk of a 15 cm crown stays thinner than the crown
    fixed, info = grow_tree(small, seed=1, tip_radius=0.001)
    assert info["tip_radius"] == 0.001 and fixed.radii[fixed.tips()].max() == pytest.approx(0.001)


def test_split_long_segments_keeps_the_tree_and_cuts_only_long_spans():
    from tree_growth.core.skeleton import Skeleton, split_long_segments
    pos = [[0, 0, 0], [0, 0, 2.0], [0.1, 0, 2.1], [-0.1, 0, 2.1], [0.2, 0, 2.2], [0, 0, 2.3]]
    tree = Skeleton(np.array(pos, float), [-1, 0, 1, 1, 2, 1])
    cut = split_long_segments(tree)
    assert len(cut) == len(tree) + 4  # the 2 m trunk in 5 pieces, nothing else
    assert len(cut.tips()) == len(tree.tips())
    np.testing.assert_allclose(cut.total_length(), tree.total_length())
    np.testing.assert_allclose(cut.positions[:6, :2], 0.0)  # the trunk's pieces stay on its line
    np.testing.assert_allclose(cut.segment_lengths()[:5], 0.4)
    for node in range(len(tree)):  # every old node is still there, with the same kind of parent
        assert np.any(np.all(cut.positions == tree.positions[node], axis=1))
    assert split_long_segments(cut).equals(cut)


def test_a_crown_far_above_the_ground_for_its_size_grows_without_running_out_of_memory():
    # a 2 m crown 1e8 m up: the fractal's one trunk span asked split_long_segments for ~7e8 pieces
    # (MemoryError: "Unable to allocate 14.9 GiB"); each span is cut into at most max_pieces
    from tree_growth.core import VoxelGrid
    from tree_growth.core.pipeline import grow_tree
    from tree_growth.core.skeleton import Skeleton, split_long_segments
    pos = [[0, 0, 0], [0, 0, 1e8], [0.1, 0, 1e8 + 0.1], [-0.1, 0, 1e8 + 0.1]]
    cut = split_long_segments(Skeleton(np.array(pos, float), [-1, 0, 1, 1]), max_pieces=100)
    assert len(cut) == 4 + 99
    np.testing.assert_allclose(cut.total_length(), 1e8 + 2 * np.sqrt(0.02), rtol=1e-12)
    crown = VoxelGrid(np.ones((20, 20, 20), bool), (0.0, 0.0, 1e8), 0.1)
    skeleton, _ = grow_tree(crown, "fractal", 0)
    assert len(skeleton) < 100_000 and np.isfinite(skeleton.positions).all()


def test_grown_trees_have_no_span_much_longer_than_the_rest():
    from tree_growth.core import ellipsoid
    from tree_growth.core.pipeline import grow_tree
    crown = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 2.4), resolution=40)
    for generator in ("space_colonization", "fractal", "particle_flow"):
        skeleton, _ = grow_tree(crown, generator, 0)
        lengths = skeleton.segment_lengths()
        assert lengths.max() <= 3.0 * np.median(lengths) * (1 + 1e-9), generator


def test_a_grow_records_the_crown_extent_the_automatic_leaves_scale_with():
    from tree_growth.core import ellipsoid
    from tree_growth.core.pipeline import grow_tree
    volume = ellipsoid(center=(0.0, 0.0, 2.0), size=(2.0, 1.2, 1.0), resolution=48)
    _, info = grow_tree(volume, "fractal", 0)
    lo, hi = volume.occupied_bounds()
    assert info["crown_extent"] == pytest.approx(float((hi - lo).max())) and 1.8 < info["crown_extent"] < 2.1


# -- session 6: settings at their range ends, the automatic trunk, the shared ground -------------------
@pytest.mark.parametrize("generator, params", [
    ("space_colonization", {"max_branch_length": 0.5}),   # 4 nodes
    ("space_colonization", {"min_fork_angle": 1.5}),      # 212 nodes, one tip, 5 % of the crown
    ("fractal", {"clearance": 2.0}),                      # 9 nodes (14 with fill_pockets)
    ("fractal", {"symmetric": True}),                     # 112 nodes, 5 % of the crown
    # (length_decay=0.05 gave 14 nodes and fork_height=1.0 23 before the fractal's fill_pockets: 9214 / 6388 now)
    ("particle_flow", {"particle_count": 1}),             # one strand
])
def test_a_near_empty_tree_is_refused_naming_the_settings_that_stopped_it(generator, params):
    from tree_growth.core.errors import TreeGrowthError
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64)
    name, value = next(iter(params.items()))
    with pytest.raises(TreeGrowthError, match=rf"stopped after \d+ nodes, reaching \d+% of the crown: .*{name}="):
        grow_request(GrowRequest.build(generator=generator, params=params), volume=volume)


@pytest.mark.parametrize("generator, params", [
    ("space_colonization", {"max_nodes": 2}),          # the user's own cap: small on purpose
    ("fractal", {"max_branches": 5}),
    ("fractal", {"preset": "binary_planar"}),          # the thesis' planar tree fills 0.12 of a round crown
    ("space_colonization", {"attraction_points": 100}),
    ("particle_flow", {"particle_count": 50}),
])
def test_sparse_trees_asked_for_are_not_refused(generator, params):
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64)
    skeleton, _, _ = grow_request(GrowRequest.build(generator=generator, params=params), volume=volume)
    assert len(skeleton) >= 2


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_the_automatic_trunk_under_a_sunken_crown_scales_with_the_crown(generator):
    # a 0.4 m crown modelled at the origin (half below z = 0) got a 1 m bare pole under it
    from novel_crowns import novel_crown
    crown = novel_crown("sunk", 64)
    lo, hi = crown.occupied_bounds()
    extent = float((hi - lo).max())
    automatic = grow(crown, generator, seed=0)
    assert automatic.positions[:, 2].min() == pytest.approx(lo[2] - extent / 3.0, abs=1e-6)
    assert automatic.positions[:, 2].min() > lo[2] - 0.2  # not the old 1 m
    metres = grow(crown, generator, seed=0, trunk_length=1.0)  # a set length stays metres
    assert metres.positions[:, 2].min() == pytest.approx(lo[2] - 1.0, abs=1e-6)


def test_a_3m_crown_keeps_its_1m_trunk_and_a_crown_above_the_ground_stands_on_it():
    from tree_growth.core.generators.common import ground_and_root
    sunk = ellipsoid(center=(0, 0, 0), size=(3, 3, 3), resolution=64)
    ground, root = ground_and_root(sunk, 0.0)
    assert ground == pytest.approx(sunk.occupied_bounds()[0][2] - 1.0, abs=0.02)
    assert ground_and_root(ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64), 0.0)[0] == 0.0


def test_the_budget_prices_the_trunk_on_the_generators_own_ground():
    # budget._ground tested lo > 0 while the generators test lo > -voxel: a crown resting on the ground
    # within a voxel was priced a whole trunk deeper than it grows
    from novel_crowns import novel_crown
    from tree_growth.core import budget
    from tree_growth.core.generators.common import ground_and_root
    for crown in (novel_crown("ground", 96), novel_crown("ground", 64), novel_crown("sunk", 64),
                  ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64)):
        lo, hi, _, _, voxel = budget._crown(crown)
        for trunk in (0.0, 1.0, 2.5):
            assert budget._ground(lo, hi, voxel, trunk) == ground_and_root(crown, trunk)[0]


def test_detail_above_512_is_refused_before_any_work():
    from tree_growth.core.errors import TreeGrowthError
    from tree_growth.core.settings import GrowRequest
    with pytest.raises(TreeGrowthError, match="512"):
        GrowRequest.build(voxels={"resolution": 1024})
    assert GrowRequest.build(voxels={"resolution": 512}).voxels.resolution == 512


@pytest.mark.parametrize("seed", [float("nan"), 1.5, True, -1, 2**31, "3", None])
def test_grow_refuses_a_seed_outside_the_requests_range(seed):
    from tree_growth.core.errors import TreeGrowthError
    with pytest.raises(TreeGrowthError, match="seed must be a whole number"):  # NaN was a ValueError from numpy
        grow(ellipsoid(resolution=24), "fractal", seed)


@pytest.mark.parametrize("volume", [None, "crown.obj", np.ones((8, 8, 8), bool)])
def test_grow_refuses_a_crown_that_is_not_a_voxel_grid(volume):
    from tree_growth.core.errors import TreeGrowthError
    with pytest.raises(TreeGrowthError, match="VoxelGrid"):  # was AttributeError: 'NoneType' ... 'is_empty'
        grow(volume, "fractal", 0)


def test_a_mesh_free_crown_reports_progress_while_it_is_voxelized_and_can_be_cancelled():
    # an ellipsoid at detail 512 took 1-5 s with no progress call: Ctrl-C in the CLI waited for it
    from tree_growth.core.errors import GrowCancelled
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    request = GrowRequest.build(crown={"shape": "ellipsoid"}, voxels={"resolution": 256})
    seen = []
    grow_request(request, progress=seen.append)
    early = [f for f in seen if f < 0.1]
    assert len(early) >= 3 and early == sorted(early)  # a report per slab (4 here), before the grow's 0.1

    def cancel_in_the_voxels(fraction):
        if 0.0 < fraction < 0.1:
            raise GrowCancelled("Esc")
    with pytest.raises(GrowCancelled):
        grow_request(request, progress=cancel_in_the_voxels)


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_a_mesh_free_crowns_tree_stands_on_its_base_wherever_it_is(generator):
    # the Base (the 3D cursor) was ignored: a crown based at z = 5 got its trunk from z = 0, one at
    # z = 1e5 a 100 km trunk split into 204,764 nodes (then refused by the mesh budget), one at -3 a
    # trunk from -2.3
    from tree_growth.core import budget
    from tree_growth.core.pipeline import crown_volume, grow_request
    from tree_growth.core.settings import GrowRequest
    at = {}
    for base in ((0.0, 0.0, 0.0), (0.0, 0.0, 5.0), (3.0, -2.0, 1e5), (0.0, 0.0, -3.0)):
        request = GrowRequest.build(generator=generator, crown={"shape": "ellipsoid", "location": base},
                                    voxels={"resolution": 64})
        skeleton, _, volume = grow_request(request)
        assert skeleton.positions[0][2] == base[2] and skeleton.positions[:, 2].min() >= base[2]
        at[base] = (len(skeleton), budget.estimate_grow(crown_volume(request), generator, request.params).nodes)
    assert len(set(at.values())) == 1, at  # the same tree and the same price, moved


@pytest.mark.parametrize("generator", ["space_colonization", "fractal"])
def test_a_thesis_preset_that_dies_out_is_told_so_not_to_leave_its_own_rules(generator):
    # the thesis SC preset dies out on an ico sphere at seeds 3 and 6; the message listed its own rules
    # as "settings changed from the defaults ... bring them nearer the defaults" (frac7)
    import importlib
    from tree_growth.core.errors import TreeGrowthError
    from tree_growth.core.pipeline import check_not_near_empty
    from tree_growth.core.settings import GrowRequest
    module = importlib.import_module(f"tree_growth.core.generators.{generator}")
    volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=64)
    stick = Skeleton(np.array([[0.0, 0, 0], [0, 0, 1.5], [0, 0, 1.6]]), np.array([-1, 0, 1]))
    thesis = dataclasses.asdict(module.thesis_params())
    with pytest.raises(TreeGrowthError, match=r"the thesis' own rules die out on this crown at seed 5: try another "
                                              r"seed, .*or the default rules") as told:
        check_not_near_empty(GrowRequest.build(generator=generator, seed=5, params=thesis), volume, stick)
    assert not any(f"{name}=" in str(told.value) for name in module.THESIS_RULE)
    with pytest.raises(TreeGrowthError, match="bring them nearer the defaults"):  # one rule of it alone: as before
        name, value = next(iter(module.THESIS_RULE.items()))
        check_not_near_empty(GrowRequest.build(generator=generator, params={name: value}), volume, stick)
