"""The sidebar panels draw without errors and only show properties that exist.

Panels need a window to draw for real, so a recording layout stands in for Blender's:
it checks every ``prop`` against the data it names and every ``operator`` against the
registered operators.
"""
import types

import bpy
import pytest

import tree_growth
from tree_growth.ui import panels


class RecordingLayout:
    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False
        self.scale_y = 1.0

    def row(self, **kw):
        return RecordingLayout(self.log)

    column = box = row

    def label(self, **kw):
        self.log.append(("label", kw.get("text")))

    def prop(self, data, name, **kw):
        if name.startswith('["'):
            assert name[2:-2] in data.keys(), name
        else:
            assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name!r}"
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        category, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, category), name) and getattr(getattr(bpy.ops, category), name).poll is not None
        self.log.append(("operator", idname))
        return types.SimpleNamespace()


@pytest.fixture(autouse=True)
def registered(fresh_file):
    tree_growth.register()
    yield
    tree_growth.unregister()


def draw_all(context):
    log = []
    for panel_cls in panels.classes:
        if hasattr(panel_cls, "poll") and not panel_cls.poll(context):
            continue
        panel = types.SimpleNamespace(layout=RecordingLayout(log))
        panel_cls.draw(panel, context)
    return log


@pytest.mark.parametrize("generator", ["space_colonization", "fractal", "particle_flow"])
def test_panels_draw_for_every_generator_and_the_active_tree(generator):
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3))
    scene = bpy.context.scene
    scene.tree_growth.generator = generator
    scene.tree_growth.resolution = 64
    log = draw_all(bpy.context)
    assert ("operator", "tree.grow") in log and ("operator", "tree.active_tree") not in log
    shown = {name for kind, name in log if kind == "prop"}
    params = set(type(getattr(scene.tree_growth, generator)).__annotations__)
    assert params <= shown  # every parameter of the chosen generator is in the sidebar
    bpy.ops.tree.grow(generator="space_colonization")
    bpy.ops.tree.voxelize()
    bpy.context.view_layer.objects.active = bpy.data.objects["Suzanne"]
    assert ("prop", "hide_viewport") in draw_all(bpy.context)  # the voxel preview toggle
    bpy.context.view_layer.objects.active = bpy.data.objects["Suzanne tree"]
    log = draw_all(bpy.context)
    assert ("operator", "tree.thicken") in log and ("operator", "tree.drag_branches") in log
