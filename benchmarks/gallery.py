"""A contact sheet of trees: several crowns x the three generators, crown hidden.

Every crown is scaled to 3 m across and lifted so its bottom is 1.5 m above the ground, grown
with each generator at its defaults (one seed), built as the Blender tree object and rendered
in one Workbench frame (orthographic, slightly from above): columns are crowns, rows are
generators. Run with the bpy venv:

    .venv/bin/python benchmarks/gallery.py                    # -> out/gallery.png
    .venv/bin/python benchmarks/gallery.py --seed 3 --out out/gallery_seed3.png
    .venv/bin/python benchmarks/gallery.py --docs docs/gallery_after.jpg   # + a small JPEG copy for the README
    .venv/bin/python benchmarks/gallery.py --generators space_colonization --leaves off  # bare skeletons

Real meshes (Spot the cow, the bunny, the teapot) come from ../shared/meshes when present;
Suzanne and the torus are Blender primitives; the rest are the core's mesh-free shapes.
`--crowns unseen` grows crowns no generator was tuned on (narrow arms, a bracket, a gallows, a
funnel, a column, a lying ellipsoid), to check that the defaults hold on new shapes;
`--crowns novel` grows the kinds artists model that neither set has (tests/novel_crowns.py: a
mushroom, a heart, a flat star, an arch, two lobes on a thin neck, a leaning capsule, a hedge wall,
two separate blobs, a hollow shell, a low dome, a crown on the ground); `--crowns novel2` a second
set made later (a cone on its tip, a flat umbrella, a cypress, a thin flat hoop, a banana, a cube, a
pear, a lollipop on its stick, a hand, a crown beside the origin, a 0.4 m bonsai crown just above
the ground, the same modelled at the origin half below z = 0, four floating puffs); `--crowns novel3`
a third (session 7: a kidney, an hourglass, a tipped torus, a helix of balls, a thin-walled vase,
block letters T and Y, a parasol on a thin stalk, a wind-swept crown, seven overlapping balls, a
0.2 m crown, a 30 m crown, a crown kilometres from the origin); `--crowns novel4` a fourth (session 8:
a lightning bolt, an L on its side, a spiral ramp, four mushrooms from one foot, a bowl upside down,
an upright crescent, a tilted thin disc, a cascade bonsai hanging below its pad, a 1:9 spire, two
balls just touching, a ball with a tunnel, three stacked pads); `--crowns novel5` narrow parts
(session 9: a kettle with a ring handle, a tilted spout and a lid knob, a mouse's head with two
thin ears, a table on four thin legs); `--crowns novel6` things artists model that none of those
has (session 10: a dog on four legs, a bird with spread wings, a chair, a two-handled amphora, a
letter S, a ring on a post, a rocket on three fins, a cloud in three tiers, a sitting rabbit with long
ears, a bonsai's flat S pad, a goblet on its stem, a top hat with a thin brim); `--crowns novel7` shapes for judging (session 12:
a giraffe, a saguaro, a floor lamp, a car, a duck, a figure in a T pose, a candelabra, a fish, a palm's
head of drooping fronds, an anvil, an upright pretzel, a bell). A tree whose crown
is far from 3 m across or far from the origin is shown scaled and moved into its column, its label
saying by how much.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from novel_crowns import (NAMES as NOVEL_NAMES, NAMES2 as NOVEL2_NAMES, NAMES3 as NOVEL3_NAMES,  # noqa: E402
                          NAMES4 as NOVEL4_NAMES, NAMES5 as NOVEL5_NAMES, NAMES6 as NOVEL6_NAMES,
                          NAMES7 as NOVEL7_NAMES, novel_crown)
from support import load_obj, shared_mesh  # noqa: E402
from tree_growth.core import volume as shapes  # noqa: E402
from tree_growth.core.pipeline import grow_tree  # noqa: E402
from tree_growth.core.voxelize import voxelize  # noqa: E402
from tree_growth.blender import tree_object  # noqa: E402

GENERATORS = ("space_colonization", "fractal", "particle_flow")
UNSEEN = "cross,bracket,gallows,funnel,column,lying"
NOVEL = ",".join(NOVEL_NAMES)
NOVEL2 = ",".join(NOVEL2_NAMES)
NOVEL3 = ",".join(NOVEL3_NAMES)
NOVEL4 = ",".join(NOVEL4_NAMES)
NOVEL5 = ",".join(NOVEL5_NAMES)
NOVEL6 = ",".join(NOVEL6_NAMES)
NOVEL7 = ",".join(NOVEL7_NAMES)
SETS = {"unseen": UNSEEN, "novel": NOVEL, "novel2": NOVEL2, "novel3": NOVEL3, "novel4": NOVEL4, "novel5": NOVEL5,
        "novel6": NOVEL6, "novel7": NOVEL7}
SIZE = 3.0          # every crown's largest extent, metres
LIFT = 1.5          # crown bottom above the ground
SPACING = 4.2       # grid pitch between trees
RESOLUTION = 96     # voxels across a crown


def _primitive(op, **kwargs):
    """(vertices, triangles) of a Blender primitive, then the object is removed."""
    op(**kwargs)
    obj = bpy.context.active_object
    from tree_growth.blender.mesh_io import read_world_mesh
    mesh = read_world_mesh(obj)
    bpy.data.objects.remove(obj)
    return mesh


def _fit(vertices):
    """Scale to SIZE across and stand the bottom LIFT above the ground, centred on x = y = 0."""
    lo, hi = vertices.min(0), vertices.max(0)
    v = (vertices - (lo + hi) / 2) * (SIZE / float((hi - lo).max()))
    v[:, 2] += LIFT - v[:, 2].min()
    return v


def _extruded_cube(*moves):
    """(vertices, triangles) of a unit cube whose faces are pulled out in turn: each move is
    (face normal, distance), applied to the outermost face with that normal, so a few moves make
    a closed cross, bracket or gallows (one watertight mesh, not overlapping boxes)."""
    import bmesh
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    for normal, distance in moves:
        normal = np.asarray(normal, float)
        face = max((f for f in bm.faces if np.dot(np.asarray(f.normal), normal) > 0.99),
                   key=lambda f: float(np.dot(np.asarray(f.calc_center_median()), normal)))
        new = bmesh.ops.extrude_face_region(bm, geom=[face])["geom"]
        verts = [e for e in new if isinstance(e, bmesh.types.BMVert)]
        bmesh.ops.translate(bm, verts=verts, vec=tuple(normal * distance))
        bmesh.ops.delete(bm, geom=[face], context="FACES")
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces)
    triangles = bmesh.ops.triangulate(bm, faces=bm.faces)["faces"]
    vertices = np.array([v.co[:] for v in bm.verts], float)
    bm.verts.index_update()
    tris = np.array([[v.index for v in f.verts] for f in triangles], np.int32)
    bm.free()
    return vertices, tris


def _z_up(vertices, triangles):
    """OBJ files are Y-up; Blender (and the crown) is Z-up."""
    return vertices[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0]), triangles


def _mesh_crown(vertices, triangles):
    return voxelize(_fit(np.asarray(vertices, float)), np.asarray(triangles), RESOLUTION, "robust")


def _shape(fn, size):
    size = np.asarray(size, float) * SIZE / max(size)
    return fn(center=(0, 0, LIFT + size[2] / 2), size=size, resolution=RESOLUTION)


#: the gallery's real meshes (../shared/meshes), used when present
REAL_MESHES = {"cow": "spot.obj", "bunny": "stanford-bunny.obj", "teapot": "teapot.obj"}


def crowns(names):
    """name -> VoxelGrid for the crowns that are available here."""
    makers = {
        "ellipsoid": lambda: _shape(shapes.ellipsoid, (3, 3, 3)),
        "tall": lambda: _shape(shapes.ellipsoid, (1.4, 1.4, 3)),
        "flat": lambda: _shape(shapes.ellipsoid, (3, 3, 1.1)),
        "cone": lambda: _shape(shapes.cone, (3, 3, 3)),
        "box": lambda: _shape(shapes.box, (2.4, 2.4, 2.4)),
        "torus": lambda: _mesh_crown(*_primitive(bpy.ops.mesh.primitive_torus_add, major_radius=1.0,
                                                 minor_radius=0.35)),
        "suzanne": lambda: _mesh_crown(*_primitive(bpy.ops.mesh.primitive_monkey_add)),
        # crowns no generator was tuned on (UNSEEN): narrow arms, a CAD-like bracket, a funnel
        "cross": lambda: _mesh_crown(*_extruded_cube(((1, 0, 0), 1.2), ((-1, 0, 0), 1.2), ((0, 1, 0), 1.2),
                                                     ((0, -1, 0), 1.2))),
        "bracket": lambda: _mesh_crown(*_extruded_cube(((0, 0, 1), 2.0), ((1, 0, 0), 1.5))),
        "gallows": lambda: _mesh_crown(*_extruded_cube(((1, 0, 0), 2.0), ((0, 0, -1), 1.5))),
        "funnel": lambda: _mesh_crown(*_primitive(bpy.ops.mesh.primitive_cone_add, radius1=0.3, radius2=1.5,
                                                  depth=3.0)),
        "column": lambda: _mesh_crown(*_primitive(bpy.ops.mesh.primitive_cylinder_add, radius=0.45, depth=3.0)),
        "lying": lambda: _shape(shapes.ellipsoid, (3, 1.1, 1.0)),
    }
    for name in NOVEL_NAMES + NOVEL2_NAMES + NOVEL3_NAMES + NOVEL4_NAMES + NOVEL5_NAMES + NOVEL6_NAMES + NOVEL7_NAMES:
        makers[name] = (lambda n=name: novel_crown(n, RESOLUTION))
    for name, file in REAL_MESHES.items():
        path = shared_mesh(file)
        if path is not None:
            makers[name] = (lambda p=path: _mesh_crown(*_z_up(*load_obj(p))))
    unknown = [n for n in names if n not in makers and n not in REAL_MESHES]
    if unknown:  # (a real mesh absent beside this clone is left out; a misspelt crown is an error)
        raise SystemExit(f"gallery: unknown crown(s) {', '.join(unknown)}; sets: {', '.join(SETS)}")
    return {name: makers[name]() for name in names if name in makers}


def _label(text, location, size=0.5):
    curve = bpy.data.curves.new(text, "FONT")
    curve.body = text
    curve.size = size
    curve.align_x = "CENTER"
    obj = bpy.data.objects.new(text, curve)
    obj.location = location
    obj.rotation_euler = (math.radians(90), 0, 0)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def parse_overrides(items):
    """["fractal.order=stack", ...] -> {generator: {name: value}} (numbers as numbers, "a,b,c" as a
    vector)."""
    out = {}
    for item in items or ():
        key, value = item.split("=", 1)
        generator, name = key.split(".", 1)
        if "," in value:  # a vector: tropism=0,0,-0.4
            out.setdefault(generator, {})[name] = tuple(float(v) for v in value.split(","))
            continue
        try:
            value = float(value) if "." in value or "e" in value else int(value)
        except ValueError:
            value = {"true": True, "false": False}.get(value.lower(), value)
        out.setdefault(generator, {})[name] = value
    return out


def display_fit(volume):
    """(scale, shift) that shows a tree in its column at the sheet's size: 1 and 0 for a crown
    0.3-2x the sheet's 3 m and near the origin (its true size beside the others), else the
    scale that makes it 3 m across and the shift that brings it over x = y = 0 (the ground stays
    at z = 0 when it is there)."""
    lo, hi = volume.occupied_bounds()
    extent = float((hi - lo).max())
    scale = 1.0 if 0.3 * SIZE <= extent <= 2.0 * SIZE else SIZE / extent
    centre = (lo + hi) / 2
    far = float(np.hypot(centre[0], centre[1])) > 2.0 * SIZE
    shift = -np.array([centre[0], centre[1], 0.0]) * scale if (far or scale != 1.0) else np.zeros(3)
    return scale, shift


def build_sheet(volumes, generators, seed, overrides=None, leaves=True):
    """Grow and place every tree (``leaves`` False: bare branches, to judge the skeleton);
    returns (columns, rows, report lines)."""
    report = []
    for col, (crown, volume) in enumerate(volumes.items()):
        x = col * SPACING
        scale, shift = display_fit(volume)
        note = (f" x{scale:.3g}" if scale != 1.0 else "") + (" moved" if np.any(shift != 0) and scale == 1.0 else "")
        _label(crown + note, (x, 0, LIFT + SIZE + 0.9), 0.5 if not note else 0.36)
        for row, generator in enumerate(generators):
            z = -row * (SIZE + LIFT + 1.2)
            start = time.perf_counter()
            try:
                skeleton, info = grow_tree(volume, generator, seed, params=(overrides or {}).get(generator))
            except Exception as exc:  # a failing generator shows as a gap and a line in the report
                report.append(f"{crown:10s} {generator:18s} FAILED: {exc}")
                continue
            seconds = time.perf_counter() - start
            obj = tree_object.build_tree_object(skeleton, name=f"{crown}_{generator}", info=info,
                                                look=None if leaves else {"leaves": False})
            obj.scale = (scale, scale, scale)
            obj.location = tuple(np.asarray(obj.location) * scale + shift + np.array([x, 0.0, z]))
            report.append(f"{crown:10s} {generator:18s} {len(skeleton):7d} nodes {seconds:6.2f} s")
    for row, generator in enumerate(generators):
        _label(generator.replace("_", " "), (-SPACING * 0.75, 0, -row * (SIZE + LIFT + 1.2) + 2.5), 0.4)
    return len(volumes), len(generators), report


def render(path, columns, rows, tile, small=False):
    """One Workbench frame of the whole sheet in the materials' own colours (bark brown, leaves
    green); ``small`` writes a JPEG for the README (a colour PNG of the sheet passes 300 KB)."""
    scene = bpy.context.scene
    scene.render.image_settings.file_format = "JPEG" if small else "PNG"
    scene.render.image_settings.color_mode = "RGB"
    if small:
        scene.render.image_settings.quality = 85
    else:
        scene.render.image_settings.compression = 15
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.shading.show_cavity = False
    scene.render.film_transparent = False
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (1.0, 1.0, 1.0)
    scene.render.resolution_x = int(tile * (columns + 0.6))
    scene.render.resolution_y = int(tile * rows * (SIZE + LIFT + 1.2) / SPACING + tile * 0.35)
    scene.render.resolution_percentage = 100
    if scene.camera is not None:  # a second render (the docs copy) reuses the camera
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        return
    camera_data = bpy.data.cameras.new("sheet")
    camera_data.type = "ORTHO"
    width = SPACING * (columns + 0.6)
    height = rows * (SIZE + LIFT + 1.2) + 1.5
    camera_data.sensor_fit = "HORIZONTAL"  # ortho_scale spans the width even when the sheet is tall (few crowns)
    camera_data.ortho_scale = max(width, height * scene.render.resolution_x / scene.render.resolution_y)
    camera = bpy.data.objects.new("sheet", camera_data)
    tilt = math.radians(10)  # a little from above, so the crown's depth shows
    cx = SPACING * (columns - 1) / 2 - SPACING * 0.3
    cz = (LIFT + SIZE + 1.2) / 2 - (rows - 1) * (SIZE + LIFT + 1.2) / 2
    camera.location = (cx, -40 * math.cos(tilt), cz + 40 * math.sin(tilt))
    camera.rotation_euler = (math.radians(90) - tilt, 0, 0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "gallery.png"))
    parser.add_argument("--docs", default=None, help="also write a small copy here (for the README)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tile", type=int, default=170, help="pixels per tree")
    parser.add_argument("--crowns", default="ellipsoid,tall,flat,cone,torus,suzanne,cow,bunny,teapot")
    parser.add_argument("--generators", default=",".join(GENERATORS))
    parser.add_argument("--leaves", choices=("on", "off"), default="on",
                        help="off: bare branches, so the branch structure shows")
    parser.add_argument("--set", action="append", metavar="GENERATOR.NAME=VALUE",
                        help="a generator parameter, e.g. space_colonization.attraction_points=100")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    volumes = crowns(SETS.get(args.crowns, args.crowns).split(","))
    columns, rows, report = build_sheet(volumes, args.generators.split(","), args.seed,
                                         parse_overrides(args.set), leaves=args.leaves == "on")
    print("\n".join(report))
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    render(out, columns, rows, args.tile)
    print(f"wrote {out}")
    if args.docs:
        docs = pathlib.Path(args.docs)
        docs.parent.mkdir(parents=True, exist_ok=True)
        render(docs, columns, rows, max(args.tile * 3 // 5, 60), small=True)
        print(f"wrote {docs} ({docs.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None)
