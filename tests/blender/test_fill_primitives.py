"""Space colonization fills Blender's own Suzanne and torus, read through the bpy layer."""
import math

import bpy
import pytest

from support import covered_fraction, crown_inside_fraction
from tree_growth.blender.mesh_io import read_world_mesh
from tree_growth.core import grow, voxelize

PRIMITIVES = {
    "suzanne": lambda: bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3)),
    "torus": lambda: bpy.ops.mesh.primitive_torus_add(major_radius=1.0, minor_radius=0.35, location=(0, 0, 3),
                                                      rotation=(math.pi / 2, 0, 0)),
}


@pytest.mark.parametrize("name", PRIMITIVES)
def test_space_colonization_fills_blender_primitives(name):
    PRIMITIVES[name]()
    volume = voxelize(*read_world_mesh(bpy.context.active_object), 96)
    tree = grow(volume, "space_colonization", seed=0, attraction_points=3000)
    assert crown_inside_fraction(volume, tree) >= 0.9
    assert covered_fraction(volume, tree) >= 0.9
