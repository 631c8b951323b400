"""The one settings schema: strict values, the request round trip, presets read as data."""
import dataclasses

import numpy as np
import pytest

from tree_growth.core import GENERATORS, ellipsoid, grow
from tree_growth.core.errors import TreeGrowthError
from tree_growth.core.pipeline import grow_request
from tree_growth.core.radii import davinci_radii
from tree_growth.core.settings import (EXPONENT_RANGE, SECTIONS, SHIPPED_PRESETS, GrowRequest, from_flat,
                                       preset_paths, read_preset, request_from_preset, schema, write_preset)


def test_every_setting_has_a_kind_a_label_a_tooltip_and_a_default_inside_its_range():
    for s in schema():
        assert s.kind in {"bool", "int", "float", "vector", "choice", "text"}, s.path
        assert s.label and s.meta.get("doc"), s.path
        assert s.check(s.default) == s.default, s.path


@pytest.mark.parametrize("bad, words", [
    (dict(generator="fractal", params={"constrained": "no"}), "yes/no"),
    (dict(generator="fractal", params={"constrained": 1}), "yes/no"),
    (dict(seed=-1), "seed = -1 is below"),
    (dict(seed=True), "seed must be a whole number"),
    (dict(seed="x"), "seed must be a whole number"),
    (dict(look={"sides": 2}), "sides = 2 is below its minimum 3"),
    (dict(voxels={"resolution": 64.5}), "whole number"),
    (dict(voxels={"mode": "magic"}), "mode must be one of"),
    (dict(crown={"size": (1, 2)}), "size must be 3 numbers"),
    (dict(crown={"size": (1, 2, float("nan"))}), "finite"),
    (dict(radii={"tip_radius": 1e300}), "tip_radius"),
    (dict(radii={"exponent": 5.0}), "exponent"),
    (dict(generator="oak"), "generator must be one of"),
    (dict(params={"no_such": 1}), "no_such"),
    (dict(leaves={"on": True}), "unknown settings section"),
])
def test_bad_values_are_one_clear_error_naming_the_setting(bad, words):
    with pytest.raises(TreeGrowthError, match=words):
        GrowRequest.build(**bad)


def test_core_grow_takes_yes_no_strictly_too():
    vol = ellipsoid(center=(0, 0, 3), size=(2, 2, 2), resolution=24)
    with pytest.raises(TreeGrowthError, match="constrained"):
        grow(vol, "fractal", 0, constrained="no")


def test_a_request_survives_its_dict_and_its_flat_form():
    request = GrowRequest.build(generator="particle_flow", seed=7, params={"particle_count": 120},
                                crown={"shape": "cone", "size": (2.0, 2.0, 3.0)}, look={"sides": 6})
    assert GrowRequest.from_dict(request.to_dict()) == request
    assert from_flat(request.flat()) == request
    assert request.replace(**{"look.sides": 12}).look.sides == 12
    with pytest.raises(TreeGrowthError, match="unknown setting"):
        request.replace(**{"look.no_such": 1})


@pytest.mark.parametrize("stored", ["not json", [], {"seed": "x"}, {"generator": 3}, {"params": [1]}])
def test_damaged_stored_settings_are_refused_clearly(stored):
    with pytest.raises(TreeGrowthError):
        GrowRequest.from_dict(stored)


def test_the_exponent_range_is_the_one_the_radii_accept():
    from tree_growth.core import Skeleton
    skel = Skeleton(np.array([[0, 0, 0], [0, 0, 1.0]]), [-1, 0])
    lo, hi = EXPONENT_RANGE
    davinci_radii(skel, 0.01, lo)
    davinci_radii(skel, 0.01, hi)
    for outside in (lo - 0.01, hi + 0.01):
        with pytest.raises(ValueError):
            davinci_radii(skel, 0.01, outside)
        with pytest.raises(TreeGrowthError):
            GrowRequest.build(radii={"exponent": outside})


def test_every_generator_parameter_is_in_the_schema_and_the_sections_are_dataclasses():
    paths = {s.path for s in schema()}
    for gen, cls in GENERATORS.items():
        assert {f"{gen}.{f.name}" for f in dataclasses.fields(cls)} <= paths
    for name, cls in SECTIONS.items():
        assert {f"{name}.{f.name}" for f in dataclasses.fields(cls)} <= paths


def test_a_mesh_free_request_grows_the_same_tree_twice():
    request = GrowRequest.build(seed=2, params={"attraction_points": 300},
                                crown={"shape": "ellipsoid", "size": (3, 3, 2.5)}, voxels={"resolution": 64})
    a, info, volume = grow_request(request)
    b, _, _ = grow_request(request)
    assert a.equals(b) and info["request"] == request.to_dict()
    lo, hi = volume.occupied_bounds()
    assert lo[2] == pytest.approx(2.0, abs=0.2) and hi[2] == pytest.approx(4.5, abs=0.2)


def test_a_mesh_crown_request_needs_the_mesh():
    with pytest.raises(TreeGrowthError, match="mesh"):
        grow_request(GrowRequest.build())


def test_shipped_presets_read_as_data_and_name_only_real_settings():
    presets = preset_paths()
    assert {"broadleaf", "columnar", "weeping", "bonsai"} <= set(presets)
    thesis = {name for name in presets if "thesis" in name}
    assert len(thesis) == len(GENERATORS)
    for name, path in presets.items():
        request = request_from_preset(path)
        assert request.generator in GENERATORS, name


def test_thesis_presets_hold_the_thesis_values():
    presets = preset_paths()
    fractal = request_from_preset(presets["thesis_fractal"])
    assert fractal.generator == "fractal" and fractal.params.children_lambda == 3.5
    assert (fractal.params.max_restarts, fractal.params.min_new_branches) == (100, 30)
    flow = request_from_preset(presets["thesis_particle_flow"]).params
    # the thesis' table 2
    assert (flow.particle_count, flow.max_iterations, flow.combine_distance, flow.attraction, flow.time_step,
            flow.gravity, flow.min_branch_length) == (500, 500, 0.1, 0.25, 0.01, 10.0, 0.1)
    colonization = request_from_preset(presets["thesis_space_colonization"])
    assert colonization.params.attraction_points == 1000 and colonization.voxels.resolution == 256
    for name in ("thesis_fractal", "thesis_particle_flow", "thesis_space_colonization"):
        radii = request_from_preset(presets[name]).radii
        assert radii.exponent == 2.0 and getattr(radii, "taper", 0.0) == 0.0  # the thesis' plain da Vinci


@pytest.mark.parametrize("generator", list(GENERATORS))
def test_each_thesis_preset_is_exactly_the_thesis_request(generator):
    """The shipped file and ``thesis_request`` (from the generator's own thesis rule) agree on
    every preset setting; regenerate the file with ``write_preset`` when a generator changes."""
    from tree_growth.core.settings import in_presets, thesis_request
    shipped = request_from_preset(preset_paths()[f"thesis_{generator}"]).flat()
    wanted = thesis_request(generator).flat()
    assert {k: v for k, v in shipped.items() if in_presets(k)} == {k: v for k, v in wanted.items() if in_presets(k)}


def test_a_preset_file_is_never_run(tmp_path):
    evil = tmp_path / "evil.py"
    evil.write_text("import os\nsettings = None\nos.system('touch hacked')\n")
    with pytest.raises(TreeGrowthError, match="line 3"):
        read_preset(evil)
    assert not (tmp_path / "hacked").exists()


def test_write_preset_round_trips(tmp_path):
    request = GrowRequest.build(generator="fractal", seed=9, params={"spread": 0.5}, look={"rings": 4})
    write_preset(tmp_path / "mine.py", request)
    back = request_from_preset(tmp_path / "mine.py")
    assert back.params == request.params and back.look == request.look
    assert back.seed == 0  # presets hold how a tree grows, not its seed


def test_our_numba_cache_folder_is_set_for_our_kernels_only():
    """Every cached kernel of every core module lands in our folder; numba's own setting is
    the process's again once tree_growth is imported."""
    import subprocess
    import sys
    from support import ROOT
    code = """
import importlib, pkgutil, numba
from numba.core.registry import CPUDispatcher
before = numba.config.CACHE_DIR
import tree_growth, tree_growth.core as core
same = before == numba.config.CACHE_DIR
paths = []
for info in pkgutil.walk_packages(core.__path__, 'tree_growth.core.'):
    mod = importlib.import_module(info.name)
    for value in vars(mod).values():
        if isinstance(value, CPUDispatcher) and value._cache is not None and hasattr(value._cache, '_cache_path'):
            paths.append((info.name + '.' + value.__name__, value._cache._cache_path))
print(same, len(paths))
for name, path in paths:
    print(name, path)
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin", "HOME": str(ROOT), "TREE_GROWTH_CACHE_DIR": "/tmp/tg_cache_t"})
    lines = out.stdout.splitlines()
    same, count = lines[0].split()
    assert same == "True" and int(count) > 10
    wrong = [line for line in lines[1:] if not line.split()[1].startswith("/tmp/tg_cache_t")]
    assert wrong == []
