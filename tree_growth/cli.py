"""Command line: the same under ``python -m tree_growth`` (bpy module) and
``blender -b -P tree_growth/cli.py -- grow ...``.

    grow (--mesh FILE | --primitive monkey|torus|sphere|cube) [--generator NAME] [--seed N]
         [generator flags, e.g. --attraction-points 5000] [--resolution 128]
         [--out x.blend] [--glb x.glb] [--png x.png] [--skeleton x.npz] [--json stats.json]

Bad flags or files print one line and exit with status 2; nothing is a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


class CliError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line instead of usage + error
        raise CliError(message)


def _flag(name):
    return "--" + name.replace("_", "-")


def _generator_flags(parser, generator):
    from .core.generators import GENERATORS
    from .core.generators.params import describe
    group = parser.add_argument_group(f"{generator} parameters")
    for name, default, meta in describe(GENERATORS[generator]):
        kw = {"dest": f"param_{name}", "default": None, "help": f"{meta.get('doc', '')} (default {default})"}
        if isinstance(default, bool):
            kw["type"] = lambda s: s.lower() in ("1", "true", "yes", "on")
        elif isinstance(default, tuple):
            kw.update(type=float, nargs=len(default))
        elif meta.get("choices"):
            kw["choices"] = meta["choices"]
        else:
            kw["type"] = type(default)
        group.add_argument(_flag(name), **kw)


def build_parser(generator="space_colonization"):
    from .core.generators import GENERATORS
    parser = _Parser(prog="tree_growth", description="Grow a tree into the shape of a mesh.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    g = sub.add_parser("grow", help="grow a tree and write it out")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--mesh", help="crown mesh file (.obj, .ply, .stl, .glb, .gltf)")
    src.add_argument("--primitive", choices=["monkey", "torus", "sphere", "cube"], help="a Blender primitive crown")
    g.add_argument("--generator", choices=list(GENERATORS), default="space_colonization")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--resolution", type=int, default=128, help="voxels along the crown's longest side (64-1024)")
    g.add_argument("--voxel-mode", choices=["robust", "parity"], default="robust")
    g.add_argument("--tip-radius", type=float, default=None,
                   help="radius of the branch tips, metres (default: 0.2%% of the crown's largest side)")
    g.add_argument("--exponent", type=float, default=2.0, help="da Vinci exponent (1.8-2.3)")
    g.add_argument("--sides", type=int, default=8)
    g.add_argument("--rings", type=int, default=8)
    g.add_argument("--out", help="write a .blend")
    g.add_argument("--glb", help="write a binary glTF")
    g.add_argument("--png", help="render a preview picture")
    g.add_argument("--skeleton", help="write the skeleton arrays (.npz)")
    g.add_argument("--json", help="write stats: generator, seed, parameters, nodes, seconds per stage")
    g.add_argument("--quiet", action="store_true")
    _generator_flags(g, generator)
    return parser


def parse(argv):
    """Parse twice: the generator decides which parameter flags exist."""
    probe = argparse.ArgumentParser(add_help=False)
    probe.add_argument("--generator", default="space_colonization")
    known, _ = probe.parse_known_args(argv)
    from .core.generators import GENERATORS
    generator = known.generator if known.generator in GENERATORS else "space_colonization"
    args = build_parser(generator).parse_args(argv)
    args.params = {k[len("param_"):]: (tuple(v) if isinstance(v, list) else v)
                   for k, v in vars(args).items() if k.startswith("param_") and v is not None}
    return args


def _check_outputs(args):
    wanted = {"out": ".blend", "glb": ".glb", "png": ".png", "skeleton": ".npz", "json": ".json"}
    for key, ext in wanted.items():
        path = getattr(args, key)
        if path and not path.lower().endswith(ext):
            raise CliError(f"--{key} wants a {ext} file, not {path}")


def run_grow(args, log):
    import bpy
    from .blender import scene_io
    from .blender.export import export_tree
    from .blender.grow import grow_tree_object
    from .blender.tree_object import read_skeleton

    seconds = {}
    t = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    crown = scene_io.import_mesh(args.mesh) if args.mesh else scene_io.add_primitive(args.primitive)
    seconds["load crown"] = time.perf_counter() - t
    log(f"crown: {crown.name} ({len(crown.data.polygons):,} faces)")

    tree, info = grow_tree_object(crown, generator=args.generator, seed=args.seed, params=args.params,
                                  resolution=args.resolution, voxel_mode=args.voxel_mode,
                                  tip_radius=args.tip_radius, exponent=args.exponent,
                                  sides=args.sides, rings=args.rings, name="Tree")
    seconds.update(info["seconds"])
    log(f"tree: {info['nodes']:,} nodes by {args.generator}, seed {args.seed}, "
        f"voxels {'x'.join(map(str, info['voxel_shape']))}")

    def stage(name, fn, *a):
        start = time.perf_counter()
        fn(*a)
        seconds[name] = time.perf_counter() - start

    if args.skeleton:
        stage("write skeleton", lambda: read_skeleton(tree).save(args.skeleton))
    if args.glb:
        stage("write glb", export_tree, tree, args.glb)
    if args.out:  # before the preview set-up: the file holds just the crown and the tree
        stage("write blend", lambda: bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out)))
    if args.png:
        stage("set up preview", scene_io.setup_preview, tree, crown)
        stage("render png", scene_io.render, args.png)
    info["seconds"] = seconds
    for name, value in seconds.items():
        log(f"  {name:<16} {value:8.3f} s")
    for key in ("out", "glb", "png", "skeleton"):
        if getattr(args, key):
            log(f"wrote {getattr(args, key)}")
    if args.json:
        stats = {k: info[k] for k in ("generator", "seed", "params", "nodes", "voxel_resolution", "voxel_mode",
                                      "voxel_shape", "tip_radius", "exponent")}
        stats["seconds"] = seconds
        with open(args.json, "w") as fh:
            json.dump(stats, fh, indent=2)
        log(f"wrote {args.json}")
    return info


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:  # blender -b -P cli.py -- grow ...
        argv = argv[argv.index("--") + 1:]
    try:
        args = parse(argv)
        _check_outputs(args)
        for key in ("out", "glb", "png", "skeleton", "json"):
            path = getattr(args, key)
            if path:
                os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, flush=True))
        run_grow(args, log)
    except (CliError, ValueError, OSError) as exc:
        print(f"tree_growth: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a Blender operator's report, e.g. an importer failing on a file
        print(f"tree_growth: error: {str(exc).strip().splitlines()[-1]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    # Run as a script by ``blender -b -P tree_growth/cli.py``: make the package importable.
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from tree_growth.cli import main as _main
    sys.exit(_main())
