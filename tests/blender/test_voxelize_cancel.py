"""Esc while Blender's grow voxelizes a crown mesh: the job stops inside the voxelize (a file of
20,000 coincident cubes voxelized for ~50 s and Esc did nothing until it ended), says it was
cancelled, and the scene is as it was."""
import importlib

import bpy
import pytest

from tree_growth.blender.grow import read_crown
from tree_growth.core.errors import GrowCancelled
from tree_growth.core.settings import GrowRequest
from tree_growth.ui import growing

pytestmark = pytest.mark.usefixtures("registered")  # the fixture is in conftest.py

voxelize_module = importlib.import_module("tree_growth.core.voxelize")


def scene_state():
    return (sorted((o.name, o.type, tuple(round(v, 6) for v in o.location), o.hide_get())
                   for o in bpy.data.objects), len(bpy.data.meshes), len(bpy.data.curves))


def test_esc_during_the_voxelize_of_a_crown_mesh_stops_it_and_changes_nothing(monkeypatch):
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3.0))
    crown = bpy.context.active_object
    request = GrowRequest.build(voxels={"resolution": 128})
    mesh = read_crown(request, crown)
    before = scene_state()
    slabs, jobs = [], []
    kernel = voxelize_module._dense_slabs

    def esc_at_the_first_slab(*args):
        slabs.append(args[5])  # the pass' slab axis
        jobs[0].cancel()  # what Esc does in the modal operator
        return kernel(*args)

    monkeypatch.setattr(voxelize_module, "_dense_slabs", esc_at_the_first_slab)
    job = growing.GrowJob(request, mesh=mesh)
    jobs.append(job)
    job.start()
    assert job.wait(120)
    assert isinstance(job.error, GrowCancelled) and job.result is None
    assert set(slabs) == {0}  # stopped in the first of the voxelize's three passes
    assert scene_state() == before


@pytest.mark.parametrize("spoil, message", [
    ("nan", "NaN or infinite"),  # a vertex dragged to NaN by a script or a broken import
    ("huge", "m across"),  # a crown scaled to 20,000 km
])
def test_a_crown_mesh_with_bad_vertices_is_one_message_and_changes_nothing(spoil, message):
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3.0))
    crown = bpy.context.active_object
    if spoil == "nan":
        co = [0.0] * (3 * len(crown.data.vertices))
        crown.data.vertices.foreach_get("co", co)
        co[4] = float("nan")
        crown.data.vertices.foreach_set("co", co)
        crown.data.update()
    else:
        crown.scale = (1e7, 1e7, 1e7)
    bpy.context.scene.tree_growth.voxels.resolution = 64
    before = scene_state()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.tree.grow()
    assert scene_state() == before
