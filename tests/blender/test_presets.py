"""Presets through Blender's preset system: the shipped ones load into the sidebar (or the
active tree) and grow exactly the tree their settings describe; Add Preset writes one back."""
import os

import bpy
import numpy as np
import pytest

from tree_growth.blender import tree_object
from tree_growth.blender.mesh_io import read_world_mesh
from tree_growth.core.pipeline import grow_request
from tree_growth.core.settings import SHIPPED_PRESETS, preset_paths, request_from_preset
from tree_growth.ui.settings_io import read_request

SHIPPED = sorted(preset_paths())


pytestmark = pytest.mark.usefixtures("registered")  # the fixture is in conftest.py


def load_preset(name):
    path = os.path.join(SHIPPED_PRESETS, name + ".py")
    assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TREE_MT_presets") == {"FINISHED"}
    return path


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_preset_loads_into_the_sidebar_and_grows_its_tree(name):
    bpy.ops.mesh.primitive_ico_sphere_add(radius=1.2, location=(0, 0, 2.5))
    crown = bpy.context.active_object
    settings = bpy.context.scene.tree_growth
    settings.seed = 2  # (at seed 3 the thesis' space colonization dies out here: the next test)
    path = load_preset(name)
    expected = request_from_preset(path).replace(seed=2)
    shown = read_request(settings)
    assert shown.replace(**{"crown.location": expected.crown.location}) == expected
    if expected.voxels.resolution > 128:  # keep the test quick: the same lower detail on both sides
        settings.voxels.resolution = 96
        expected = expected.replace(**{"voxels.resolution": 96})
    assert bpy.ops.tree.grow() == {"FINISHED"}
    tree = bpy.context.active_object
    reference, _info, _volume = grow_request(expected, mesh=read_world_mesh(crown))
    grown = tree_object.read_skeleton(tree)
    matrix = np.array(tree.matrix_world)  # the skeleton is in the tree's space (its origin may be the root)
    world = grown.positions @ matrix[:3, :3].T + matrix[:3, 3]
    assert len(grown) == len(reference) and (grown.parents == reference.parents).all()
    assert world == pytest.approx(reference.positions, abs=1e-4)


def test_a_preset_whose_tree_dies_out_is_refused_and_the_scene_stays_as_it_was():
    # the thesis' space colonization grows 47 nodes (1 % of the crown) into this sphere at seed 3
    # (and at 6; seed 4 at detail 256): one message naming its settings, not a stick
    bpy.ops.mesh.primitive_ico_sphere_add(radius=1.2, location=(0, 0, 2.5))
    settings = bpy.context.scene.tree_growth
    load_preset("thesis_space_colonization")
    settings.seed = 3
    settings.voxels.resolution = 96
    before = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match=r"stopped after \d+ nodes, reaching \d+% of the crown: the thesis' own rules die "
                                           r"out on this crown at seed 3: try another seed, more attraction points"):
        bpy.ops.tree.grow()
    assert set(bpy.data.objects.keys()) == before


def test_a_preset_applies_to_the_active_tree_when_one_is_selected():
    bpy.ops.mesh.primitive_ico_sphere_add(radius=1.2, location=(0, 0, 2.5))
    settings = bpy.context.scene.tree_growth
    settings.voxels.resolution = 64
    settings.space_colonization.attraction_points = 300
    bpy.ops.tree.grow()
    tree = bpy.context.active_object
    load_preset("bonsai")
    assert tree.tree_growth.generator == "fractal" and tree.tree_growth.look.sides == 12
    assert settings.generator == "space_colonization"  # the sidebar's own settings are untouched


def test_add_preset_writes_a_file_the_cli_and_the_sidebar_both_read(tmp_path, monkeypatch):
    settings = bpy.context.scene.tree_growth
    settings.generator = "particle_flow"
    settings.particle_flow.particle_count = 321
    settings.look.rings = 5
    assert bpy.ops.tree.preset_add(name="My Flow") == {"FINISHED"}
    user = bpy.utils.preset_paths("tree_growth")
    path = next(os.path.join(d, f) for d in user for f in os.listdir(d) if f.startswith("My_Flow"))
    request = request_from_preset(path)
    assert request.generator == "particle_flow" and request.params.particle_count == 321
    assert request.look.rings == 5
    settings.generator = "fractal"
    assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TREE_MT_presets") == {"FINISHED"}
    assert settings.generator == "particle_flow"
    assert bpy.ops.tree.preset_add(name="My Flow", remove_active=False, remove_name=True) == {"FINISHED"}
    assert not os.path.exists(path)


def test_the_preset_menu_lists_the_shipped_presets():
    listed = []

    class Layout:
        def operator(self, idname, text="", **kw):
            listed.append(text)
            import types
            return types.SimpleNamespace()

        def __getattr__(self, name):
            return lambda *a, **k: Layout()

    menu = bpy.types.TREE_MT_presets
    fake = type("M", (), {"layout": Layout(), "preset_operator": menu.preset_operator, "bl_idname": menu.__name__,
                          "path_menu": bpy.types.Menu.path_menu})()
    menu.draw(fake, bpy.context)
    for name in ("bonsai", "thesis_fractal", "thesis_particle_flow", "thesis_space_colonization"):
        assert name.replace("_", " ") in listed or name in listed, listed
