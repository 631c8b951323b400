"""Close-ups of the bark at a tree's joints, to judge seams, welds and elbows by eye.

Grows a crown (any of gallery.py's crowns) with each generator, builds the tree object with
no leaves, and frames a perspective camera on three kinds of joint:

* ``whorl``: the thick node with the most children (where 4-5 chains meet at a limb's top);
* ``steep``: the thick side limb leaving its parent at the steepest angle (its elbow);
* ``weld``: the thickest side limb that is no even fork's child (its branch collar).

A side limb here is one with a collar (core/chains.py: at least ``COLLAR_TWIGS`` twigs thick):
a twig's tube has half the sides, and on the fractal, whose forks are thin, the steepest child
of a thick fork was a twig; seen from a few of its own radii its five facets read as a dark
flat face and a sharp point where the prism meets its parent, not as the limb's joint.

Each joint is rendered from two sides (Workbench, ~600 px), every chain's tube in its own
colour (``--colour chains``) or in one bark colour (``--colour bark``, shading only), and the
pictures go into one sheet: a row per (crown, generator), a column per (joint, side).

    .venv/bin/python benchmarks/closeup.py --crowns teapot,ellipsoid --out out/closeup.png
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from scipy.sparse import coo_matrix  # noqa: E402
from scipy.sparse.csgraph import connected_components  # noqa: E402

import gallery  # noqa: E402
from tree_growth.core import chains  # noqa: E402
from tree_growth.core.pipeline import grow_tree  # noqa: E402
from tree_growth.blender import tree_object  # noqa: E402

JOINTS = ("whorl", "steep", "weld")


def _children(parents):
    counts = np.bincount(parents[1:], minlength=len(parents))
    return counts


def _unit(v):
    return v / max(float(np.linalg.norm(v)), 1e-12)


def pick_joints(skeleton):
    """{joint kind: (node, parent axis, child direction)} for this tree (kinds it lacks are left out)."""
    pos, par, rad = skeleton.positions, skeleton.parents, skeleton.radii
    thick = rad >= np.quantile(rad, 0.9)
    counts = _children(par)
    out = {}
    nodes = np.flatnonzero(thick & (counts >= 2) & (np.arange(len(par)) > 0))
    if len(nodes):
        k = int(nodes[np.lexsort((-rad[nodes], -counts[nodes]))[0]])
        kids = np.flatnonzero(par == k)
        axis = _unit(pos[k] - pos[par[k]])
        spread = _unit(pos[kids[np.argmin(rad[kids])]] - pos[k])
        out["whorl"] = (k, axis, spread)
    # side limbs: a child that is not its fork's thickest, at least 0.3 of the fork's radius,
    # thick enough for a collar (no twig)
    kids = np.arange(1, len(par))
    fork = par[kids]
    widest = np.zeros(len(par))
    np.maximum.at(widest, fork, rad[kids])
    side = (rad[kids] < widest[fork]) & (rad[kids] >= 0.3 * rad[fork]) & (fork > 0) & thick[fork]
    side &= rad[kids] < 0.7 * widest[fork]  # no even fork's child
    side &= rad[kids] >= chains.COLLAR_TWIGS * float(rad.min())
    if side.any():
        c = kids[side]
        f = par[c]
        axis = np.array([_unit(pos[x] - pos[par[x]]) for x in f])
        out_dir = np.array([_unit(pos[x] - pos[y]) for x, y in zip(c, f)])
        cos = np.einsum("ij,ij->i", axis, out_dir)
        s = int(np.argmin(cos))
        out["steep"] = (int(f[s]), axis[s], out_dir[s])
        w = int(np.argmax(rad[c]))
        out["weld"] = (int(f[w]), axis[w], out_dir[w])
    return out


def colour_chains(obj, by_chain=True):
    """A mesh object of ``obj``'s evaluated bark, each connected piece (one chain's tube) in
    its own colour; ``obj`` hidden."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = bpy.data.meshes.new_from_object(evaluated)
    copy = bpy.data.objects.new(obj.name + "_bark", mesh)
    copy.matrix_world = obj.matrix_world
    bpy.context.scene.collection.objects.link(copy)
    obj.hide_render = True
    n = len(mesh.vertices)
    edges = np.empty(len(mesh.edges) * 2, np.int64)
    mesh.edges.foreach_get("vertices", edges)
    edges = edges.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, piece = connected_components(graph, directed=False)
    rng = np.random.default_rng(7)
    palette = rng.uniform(0.25, 0.95, (piece.max() + 1, 4))
    palette[:, 3] = 1.0
    if not by_chain:
        palette[:] = (0.55, 0.42, 0.3, 1.0)
    colours = mesh.color_attributes.new("piece", "FLOAT_COLOR", "POINT")
    colours.data.foreach_set("color", palette[piece].astype(np.float32).ravel())
    mesh.color_attributes.active_color = colours
    return copy


def _look_at(camera, target, direction, distance):
    camera.location = tuple(target - direction * distance)
    forward = _unit(direction)
    camera.rotation_euler = _unit_to_euler(forward)


def _unit_to_euler(forward):
    from mathutils import Vector
    return Vector(forward).to_track_quat("-Z", "Y").to_euler()


def views(axis, spread):
    """Two directions to look at a joint from: across the plane of parent and child (the
    elbow's silhouette) and along it (the collar's face)."""
    normal = np.cross(axis, spread)
    if np.linalg.norm(normal) < 1e-6:
        normal = np.cross(axis, (1.0, 0.0, 0.0))
    normal = _unit(normal)
    side = _unit(np.cross(normal, axis))
    # a little from above and to the side, so the crotch shows
    return [_unit(normal * 0.9 - axis * 0.25 + side * 0.2), _unit(-side * 0.9 - axis * 0.25 + normal * 0.3)]


def render_view(path, size):
    scene = bpy.context.scene
    scene.render.filepath = str(path)
    scene.render.resolution_x = scene.render.resolution_y = size
    bpy.ops.render.render(write_still=True)


def setup_scene():
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "VERTEX"
    scene.display.shading.show_cavity = False
    scene.display.shading.show_specular_highlight = True
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (1.0, 1.0, 1.0)
    data = bpy.data.cameras.new("closeup")
    data.lens = 50
    data.clip_start = 0.001
    camera = bpy.data.objects.new("closeup", data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    return camera


def _read_png(path):
    image = bpy.data.images.load(str(path))
    w, h = image.size
    pixels = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(h, w, 4)


def write_sheet(path, tiles, columns):
    """Tiles (h, w, 4 arrays, rows of ``columns``) into one PNG."""
    h, w = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    sheet = np.ones((rows * h, columns * w, 4), np.float32)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[(rows - 1 - r) * h:(rows - r) * h, c * w:(c + 1) * w] = tile  # Blender's rows run bottom up
    image = bpy.data.images.new("sheet", columns * w, rows * h)
    image.pixels.foreach_set(sheet.ravel())
    image.filepath_raw = str(path)
    image.file_format = "PNG"
    image.save()


def _look_values(items):
    """["sides=20", "rings=4"] -> {"sides": 20, "rings": 4} (numbers as numbers)."""
    out = {}
    for item in items:
        key, value = item.split("=", 1)
        out[key] = float(value) if "." in value else int(value)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "closeup.png"))
    parser.add_argument("--crowns", default="teapot,ellipsoid")
    parser.add_argument("--generators", default=",".join(gallery.GENERATORS))
    parser.add_argument("--joints", default=",".join(JOINTS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=300, help="pixels per picture")
    parser.add_argument("--colour", choices=("chains", "bark"), default="chains")
    parser.add_argument("--zoom", type=float, default=7.0, help="camera distance in parent radii")
    parser.add_argument("--look", action="append", metavar="FIELD=VALUE", default=[],
                        help="a bark setting (core/look.py), e.g. sides=20")
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    camera = setup_scene()
    volumes = gallery.crowns(gallery.SETS.get(args.crowns, args.crowns).split(","))
    joints = args.joints.split(",")
    out = pathlib.Path(args.out)
    scratch = out.parent / (out.stem + "_tiles")
    scratch.mkdir(parents=True, exist_ok=True)
    tiles = []
    for crown, volume in volumes.items():
        for generator in args.generators.split(","):
            skeleton, info = grow_tree(volume, generator, args.seed)
            obj = tree_object.build_tree_object(skeleton, name=f"{crown}_{generator}", info=info,
                                                look={"leaves": False, **_look_values(args.look)})
            bark = colour_chains(obj, args.colour == "chains")
            picked = pick_joints(skeleton)
            for joint in joints:
                if joint not in picked:
                    tiles.extend([np.ones((args.size, args.size, 4), np.float32)] * 2)
                    continue
                node, axis, spread = picked[joint]
                target = np.asarray(obj.matrix_world.translation) + skeleton.positions[node] - skeleton.positions[0]
                distance = args.zoom * max(float(skeleton.radii[node]), 0.01)
                for k, direction in enumerate(views(axis, spread)):
                    _look_at(camera, target, direction, distance)
                    path = scratch / f"{crown}_{generator}_{joint}_{k}.png"
                    render_view(path, args.size)
                    tiles.append(_read_png(path))
                print(f"{crown} {generator} {joint}: node {node} radius {skeleton.radii[node]:.3f}")
            bpy.data.objects.remove(bark)
            bpy.data.objects.remove(obj)
    write_sheet(out, tiles, 2 * len(joints))
    print(f"wrote {out}: rows {list(volumes)} x {args.generators}, columns {joints} x 2 views")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None)
