"""Scene set-up for the CLI: crown meshes from files or primitives, and a preview render."""
from __future__ import annotations

import math
import os

import bpy
import numpy as np
from mathutils import Vector

from ..core.errors import TreeGrowthError
from ..core.meshfile import check_mesh_file

# Primitives stand above the ground (z = 0) so the tree gets a real trunk.
PRIMITIVES = {
    "monkey": lambda: bpy.ops.mesh.primitive_monkey_add(size=4.0, location=(0, 0, 5.0)),
    "torus": lambda: bpy.ops.mesh.primitive_torus_add(major_radius=2.0, minor_radius=0.8, location=(0, 0, 4.5),
                                                      rotation=(math.pi / 2, 0, 0)),
    "sphere": lambda: bpy.ops.mesh.primitive_uv_sphere_add(radius=2.0, location=(0, 0, 5.0)),
    "cube": lambda: bpy.ops.mesh.primitive_cube_add(size=3.5, location=(0, 0, 4.75)),
}

IMPORTERS = {
    ".obj": lambda p: bpy.ops.wm.obj_import(filepath=p),
    ".ply": lambda p: bpy.ops.wm.ply_import(filepath=p),
    ".stl": lambda p: bpy.ops.wm.stl_import(filepath=p),
    ".glb": lambda p: bpy.ops.import_scene.gltf(filepath=p),
    ".gltf": lambda p: bpy.ops.import_scene.gltf(filepath=p),
}


def add_primitive(name: str):
    if name not in PRIMITIVES:
        raise TreeGrowthError(f"unknown primitive {name!r}; choose one of {', '.join(PRIMITIVES)}")
    PRIMITIVES[name]()
    obj = bpy.context.active_object
    obj.name = f"Crown {name}"
    return obj


def import_mesh(path: str):
    """Import a mesh file; several mesh objects are joined into one crown."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in IMPORTERS:
        raise TreeGrowthError(f"cannot read {ext or 'files without an extension'}: use {', '.join(IMPORTERS)}")
    if not os.path.isfile(path):
        raise TreeGrowthError(f"no such file: {path}")
    check_mesh_file(path)  # before the importer: Blender aborts on some hostile headers
    before = set(bpy.data.objects)
    IMPORTERS[ext](path)
    meshes = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
    if not meshes:
        raise TreeGrowthError(f"{path} holds no mesh")
    if len(meshes) > 1:
        for o in bpy.context.selected_objects:
            o.select_set(False)
        for o in meshes:
            o.select_set(True)
        bpy.context.view_layer.objects.active = meshes[0]
        bpy.ops.object.join()
    return meshes[0]


# the preview shows the crown as a wire cage of about this many faces
CAGE_FACES = 1500


def _look_at(cam, target):
    direction = Vector(target) - cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def setup_preview(tree, crown=None, resolution=(720, 720)):
    """Camera framing the tree, a sun, a ground and a sky, ready for ``render``.

    The crown mesh, if given, is shown as a wireframe so the picture shows the shape filled.
    """
    scene = bpy.context.scene
    evaluated = tree.evaluated_get(bpy.context.evaluated_depsgraph_get())
    corners = np.array([tuple(c) for c in evaluated.bound_box], dtype=np.float64)
    matrix = np.array(tree.matrix_world)
    pts = corners @ matrix[:3, :3].T + matrix[:3, 3]  # the bark and leaves' box in the world
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    extent = float(np.max(hi - lo))

    cam = bpy.data.objects.new("Preview camera", bpy.data.cameras.new("Preview camera"))
    cam.data.lens = 50
    cam.location = Vector(center) + Vector((0.0, -1.0, 0.18)).normalized() * extent * 1.9
    scene.collection.objects.link(cam)
    _look_at(cam, center)
    scene.camera = cam

    sun = bpy.data.objects.new("Preview sun", bpy.data.lights.new("Preview sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(15), math.radians(30))
    scene.collection.objects.link(sun)

    bpy.ops.mesh.primitive_plane_add(size=extent * 8, location=(center[0], center[1], float(lo[2])))
    ground = bpy.context.active_object
    ground.name = "Preview ground"
    mat = bpy.data.materials.new("Preview ground")
    mat.diffuse_color = (0.42, 0.50, 0.32, 1.0)
    ground.data.materials.append(mat)

    if crown is not None:  # a thin wire copy shares the crown's mesh; the crown itself is untouched
        wire = bpy.data.objects.new("Preview crown wire", crown.data)
        wire.matrix_world = crown.matrix_world.copy()
        scene.collection.objects.link(wire)
        faces = len(crown.data.polygons)
        if faces > CAGE_FACES:  # a scanned mesh's wire would hide the tree: thin it out first
            decimate = wire.modifiers.new("Fewer faces", "DECIMATE")
            decimate.ratio = CAGE_FACES / faces
        mod = wire.modifiers.new("Wire", "WIREFRAME")
        mod.thickness = extent * 0.002
        crown.hide_render = True
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.engine = "BLENDER_WORKBENCH"
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "MATERIAL"
    shading.show_object_outline = False
    # A quick picture: on a CPU-only machine (Mesa llvmpipe) Workbench's shadow volumes over a
    # dense tube mesh cost ~10x the rest of the render, and 8 anti-aliasing samples 1.6x of 5.
    shading.show_shadows = False
    shading.show_cavity = True
    scene.display.render_aa = "5"
    scene.render.film_transparent = False
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (0.62, 0.75, 0.9)
    return cam


def render(path: str):
    scene = bpy.context.scene
    scene.render.filepath = os.path.abspath(path)
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)
    return scene.render.filepath
