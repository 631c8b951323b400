"""Command line: the same under ``python -m tree_growth`` (bpy module) and
``blender -b -P tree_growth/cli.py -- grow ...``.

    grow (--mesh FILE | --primitive {ellipsoid,box,cylinder,cone,monkey,torus,sphere,cube})
         [--preset NAME] [--generator NAME] [--seed N] [every setting of core.settings as a flag,
         e.g. --attraction-points N, --sides N, --tip-radius METRES, --constrained {yes,no}]
         [--out x.blend] [--glb x.glb] [--png x.png] [--skeleton x.npz] [--json stats.json]

Every flag, its metavar, range and help come from the settings schema (``core.settings``).
Bad flags, settings or files print one line and exit with status 2; Ctrl-C exits with 130
and writes nothing (the grow stops at its next progress report, also while numba compiles; a
second Ctrl-C quits at once); anything else is a bug: "internal error", the traceback, status 1.
Outputs are written to temporary files first and moved into place only when all succeeded.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import traceback


class CliError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line instead of usage + error
        raise CliError(message)


#: Blender mesh primitives the CLI can add as a mesh crown (the mesh-free shapes come from core)
MESH_PRIMITIVES = ("monkey", "torus", "sphere", "cube")

#: flags that read better than the generic --<name> (and keep crown settings apart from the generators')
_FLAG_NAMES = {"voxels.mode": "--voxel-mode", "voxels.resolution": "--resolution", "crown.size": "--crown-size",
               "crown.height": "--crown-height", "crown.location": "--crown-base", "options.hide_crown": "--hide-crown"}
_VECTOR_METAVARS = {"crown.size": ("W", "D", "H")}
_UNIT_METAVARS = {"LENGTH": "METRES", "ROTATION": "RADIANS", "TIME": "SECONDS", "TIME_ABSOLUTE": "SECONDS",
                  "ACCELERATION": "M/S2", "VELOCITY": "M/S"}
_YES, _NO = ("yes", "true", "on", "1"), ("no", "false", "off", "0")


#: flags of the CLI itself; a setting whose flag would clash gets its section's name in front
_OWN_FLAGS = {"--mesh", "--primitive", "--preset", "--list-presets", "--out", "--glb", "--png", "--skeleton",
              "--json", "--quiet", "--help"}


def _plain_flag(s):
    return _FLAG_NAMES.get(s.path, "--" + s.name.replace("_", "-"))


def flag_for(s) -> str | None:
    """The CLI flag of a schema setting (None: set another way, e.g. the crown shape by --primitive).

    Generator parameters keep their plain names (``--attraction-points``) unless that clashes with
    a flag of the CLI or of a section: then ``--<generator>-<name>`` (``--fractal-preset``).
    """
    from .core.settings import SECTIONS, section_settings
    if s.path == "crown.shape":
        return None
    flag = _plain_flag(s)
    if s.section in SECTIONS or not s.section:
        return flag
    taken = _OWN_FLAGS | {_plain_flag(o) for sec in SECTIONS for o in section_settings(sec)} | \
        {"--generator", "--seed"}
    return f"--{s.section.replace('_', '-')}-{s.name.replace('_', '-')}" if flag in taken else flag


def metavar_for(s):
    kind = s.kind
    if kind == "choice":
        return "{" + ",".join(s.meta["choices"]) + "}"
    if kind == "bool":
        return "{yes,no}"
    if kind == "int":
        return "N"
    unit = _UNIT_METAVARS.get(s.meta.get("unit"), "X")
    if kind == "vector":
        return _VECTOR_METAVARS.get(s.path, ("X", "Y", "Z"))
    return unit


def _range_text(s):
    lo, hi = s.meta.get("min"), s.meta.get("max")
    if lo is None and hi is None:
        return ""
    return f"; {lo if lo is not None else '-inf'} to {hi if hi is not None else 'inf'}"


def _default_text(value):
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, tuple):
        return " ".join(f"{v:g}" for v in value)
    return str(value)


def _value_parser(s):
    """argparse ``type=``: text -> a checked value, with the range from the schema."""
    def parse_bool(text):
        word = text.strip().lower()
        if word in _YES:
            return True
        if word in _NO:
            return False
        raise argparse.ArgumentTypeError(f"give yes or no, not {text!r}")

    def parse_number(text):
        try:
            value = int(text) if s.kind == "int" else float(text)
        except ValueError:
            kind = "a whole number" if s.kind == "int" else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        from .core.errors import TreeGrowthError
        from .core.generators.params import coerce
        try:  # vectors are checked one number at a time, against the same range
            return coerce(s.name, 0.0 if s.kind == "vector" else s.default, s.meta, value)
        except TreeGrowthError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse_bool if s.kind == "bool" else parse_number


def _add_setting(group, s):
    flag = flag_for(s)
    if flag is None:
        return
    doc = (s.meta.get("doc") or s.label).replace("%", "%%")
    kw = {"dest": s.path, "default": None, "metavar": metavar_for(s),
          "help": f"{doc} (default {_default_text(s.default)}{_range_text(s)})"}
    if s.kind == "choice":
        kw["choices"] = s.meta["choices"]
    elif s.kind == "text":
        kw["type"] = str
    else:
        kw["type"] = _value_parser(s)
        if s.kind == "vector":
            kw["nargs"] = len(s.default)
    group.add_argument(flag, **kw)


def build_parser(generator="space_colonization"):
    from .core.settings import PRIMITIVE_SHAPES, SECTIONS, TOP, Setting, section_settings
    parser = _Parser(prog="tree_growth", description="Grow a tree into the shape of a mesh.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    g = sub.add_parser("grow", help="grow a tree and write it out")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--mesh", metavar="FILE", help="crown mesh file (.obj, .ply, .stl, .glb, .gltf)")
    src.add_argument("--primitive", choices=PRIMITIVE_SHAPES + MESH_PRIMITIVES,
                     help="a mesh-free crown (ellipsoid, box, cylinder, cone: sized by --crown-size) "
                          "or a Blender mesh primitive (monkey, torus, sphere, cube)")
    g.add_argument("--preset", metavar="NAME",
                   help="start from a preset (a name from --list-presets, or a preset .py file); "
                        "flags given as well override it")
    g.add_argument("--list-presets", action="store_true", help="print the preset names and exit")
    top = g.add_argument_group("tree")
    for name, (default, meta) in TOP.items():
        _add_setting(top, Setting("", name, default, meta))
    for section in SECTIONS:
        group = g.add_argument_group(f"{section} settings")
        for s in section_settings(section):
            _add_setting(group, s)
    group = g.add_argument_group(f"{generator} parameters")
    for s in section_settings(generator):
        _add_setting(group, s)
    out = g.add_argument_group("output (written only when everything succeeded)")
    out.add_argument("--out", metavar="FILE.blend", help="write a .blend")
    out.add_argument("--glb", metavar="FILE.glb", help="write a binary glTF")
    out.add_argument("--png", metavar="FILE.png", help="render a preview picture")
    out.add_argument("--skeleton", metavar="FILE.npz", help="write the skeleton arrays (.npz)")
    out.add_argument("--json", metavar="FILE.json",
                     help="write stats: the settings, nodes, seconds per stage")
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    sub.add_parser("batch", help="grow many trees from a JSON-lines spec on Dask (batch --help)", add_help=False)
    return parser


def _user_preset_dirs():
    try:
        import bpy
        path = bpy.utils.user_resource("SCRIPTS", path=os.path.join("presets", "tree_growth"))
    except (ImportError, AttributeError):
        return ()
    return (path,) if path else ()


def find_preset(name: str) -> str:
    from .core.errors import TreeGrowthError
    from .core.settings import preset_paths
    if name.endswith(".py"):
        if not os.path.isfile(name):
            raise TreeGrowthError(f"no such preset file: {name}")
        return name
    paths = preset_paths(_user_preset_dirs())
    if name not in paths:
        raise TreeGrowthError(f"no preset {name!r}; presets: {', '.join(paths) or 'none'}")
    return paths[name]


def parse(argv):
    """Parse twice: the generator (given, or the preset's) decides which parameter flags exist."""
    from .core.generators import GENERATORS
    from .core.settings import GrowRequest, request_from_preset
    probe = argparse.ArgumentParser(add_help=False)
    probe.add_argument("--generator")
    probe.add_argument("--preset")
    known, _ = probe.parse_known_args(argv)
    base = request_from_preset(find_preset(known.preset)) if known.preset is not None else GrowRequest.build()
    generator = known.generator if known.generator in GENERATORS else base.generator
    args = build_parser(generator).parse_args(argv)
    args.base = base
    return args


def request_from_args(args):
    """The GrowRequest the flags describe: the preset's (or default) settings, with every flag given."""
    from .core.settings import PRIMITIVE_SHAPES, from_flat, schema
    values = {s.path: getattr(args, s.path) for s in schema([args.generator or args.base.generator])
              if flag_for(s) and getattr(args, s.path, None) is not None}
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()}
    values["crown.shape"] = args.primitive if args.primitive in PRIMITIVE_SHAPES else "mesh"
    return from_flat(values, base=args.base)


_OUTPUTS = {"out": ".blend", "glb": ".glb", "png": ".png", "skeleton": ".npz", "json": ".json"}


class Interrupts:
    """Ctrl-C as a request to cancel, not an exception raised wherever Python happens to be.

    Python's own handler raises KeyboardInterrupt at the next bytecode, and during a cold numba
    compile that is often inside llvmlite's ctypes callback, which swallows it ("Exception ignored
    on calling ctypes callback function"): the Ctrl-C was lost and the grow ran on. This handler
    only counts; ``check`` (the grow's progress callback, and every stage between) turns the
    count into GrowCancelled, which the CLI reports as a clean cancel (130, nothing written). A
    second Ctrl-C quits at once: partial outputs removed, status 130.
    """

    def __init__(self):
        self.count = 0
        self.outputs = None  # removed on a hard quit
        self._previous = None

    def handler(self, signum=None, frame=None):
        self.count += 1
        if self.count == 1:
            return
        if self.outputs is not None:
            self.outputs.discard()
        os.write(2, b"tree_growth: cancelled; nothing was written\n")
        os._exit(130)

    def check(self, fraction=None):
        """Raise GrowCancelled once Ctrl-C was pressed (a progress callback: takes the fraction)."""
        if self.count:
            from .core.errors import GrowCancelled
            raise GrowCancelled("cancelled by Ctrl-C")

    def install(self):
        try:
            self._previous = signal.signal(signal.SIGINT, self.handler)
        except ValueError:  # not the main thread (an embedding caller): Python's handler stays
            self._previous = None

    def restore(self):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def _check_outputs(args):
    for key, ext in _OUTPUTS.items():
        path = getattr(args, key)
        # (a bare ".glb" has no name: the export was told "cannot export '.partial-123'")
        if path and os.path.splitext(os.path.basename(path))[1].lower() != ext:
            raise CliError(f"--{key} wants a {ext} file, not {path}")


class Outputs:
    """Each output goes to a temporary file next to it; ``commit`` moves them all into place,
    ``discard`` removes them, so a failure or Ctrl-C leaves no output, old or new, half-written."""

    def __init__(self, args):
        self.final = {key: os.path.abspath(getattr(args, key)) for key in _OUTPUTS if getattr(args, key)}
        self.temp = {}
        for key, path in self.final.items():
            folder, base = os.path.split(path)
            stem, ext = os.path.splitext(base)
            os.makedirs(folder, exist_ok=True)
            self.temp[key] = os.path.join(folder, f".{stem}.partial-{os.getpid()}{ext}")

    def path(self, key):
        return self.temp[key]

    def commit(self):
        for key, temp in self.temp.items():
            os.replace(temp, self.final[key])
        self.temp = {}

    def discard(self):
        for temp in self.temp.values():
            for path in (temp, temp + "1"):  # Blender's save may leave a .blend1 backup next to it
                if os.path.exists(path):
                    os.remove(path)
        self.temp = {}


def importer_report(exc) -> str:
    """The telling line of a Blender importer's RuntimeError: its last line is often only
    "Location: <the calling file>:<line>", and a Python importer's report holds a whole traceback."""
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    told = [line for line in lines if not line.startswith(("Location:", "File ", "~", "^"))]
    return (told or lines or ["the importer failed"])[-1].removeprefix("Error: ")


def _load_crown(args):
    from .blender import scene_io
    from .core.errors import TreeGrowthError
    if args.mesh:
        try:
            return scene_io.import_mesh(args.mesh)
        except RuntimeError as exc:  # a Blender importer's report on a bad file
            raise TreeGrowthError(f"cannot import {args.mesh}: {importer_report(exc)}") from None
    if args.primitive in MESH_PRIMITIVES:
        return scene_io.add_primitive(args.primitive)
    return None  # a mesh-free crown


def run_grow(args, log, outputs, check=None):
    """Grow and write the outputs; ``check()`` (e.g. ``Interrupts.check``) is called as the
    grow's progress callback and between stages, and may raise GrowCancelled."""
    import bpy
    from .blender import scene_io
    from .blender.export import export_tree
    from .blender.grow import grow_tree_object
    from .blender.tree_object import read_skeleton

    request = request_from_args(args)
    seconds = {}
    t = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    crown = _load_crown(args)
    seconds["load crown"] = time.perf_counter() - t
    log(f"crown: {crown.name} ({len(crown.data.polygons):,} faces)" if crown is not None
        else f"crown: {request.crown.shape} {' x '.join(f'{v:g}' for v in request.crown.size)} m")

    check = check or (lambda fraction=None: None)
    check()
    tree, info = grow_tree_object(request, crown=crown, name="Tree", progress=check)
    if crown is not None and request.options.hide_crown:
        crown.hide_set(True)
    seconds.update(info["seconds"])
    log(f"tree: {info['nodes']:,} nodes by {request.generator}, seed {request.seed}, "
        f"voxels {'x'.join(map(str, info['voxel_shape']))}")

    def stage(name, fn, *a):
        check()
        start = time.perf_counter()
        fn(*a)
        seconds[name] = time.perf_counter() - start

    if args.skeleton:
        stage("write skeleton", lambda: read_skeleton(tree).save(outputs.path("skeleton")))
    if args.glb:
        stage("write glb", export_tree, tree, outputs.path("glb"))
    if args.out:  # before the preview set-up: the file holds just the crown and the tree
        stage("write blend", _writing, args.out, lambda: bpy.ops.wm.save_as_mainfile(filepath=outputs.path("out"),
                                                                                      copy=True))
    if args.png:
        stage("set up preview", scene_io.setup_preview, tree, crown)
        stage("render png", _writing, args.png, lambda: scene_io.render(outputs.path("png")))
    for name, value in seconds.items():
        log(f"  {name:<16} {value:8.3f} s")
    if args.json:
        stats = {k: info[k] for k in ("generator", "seed", "params", "nodes", "voxel_resolution", "voxel_mode",
                                      "voxel_shape", "tip_radius", "exponent", "request")}
        stats["seconds"] = seconds
        with open(outputs.path("json"), "w") as fh:
            json.dump(stats, fh, indent=2)
    check()  # the last moment a Ctrl-C still cancels: after this every output is in place
    outputs.commit()
    for key in _OUTPUTS:
        if getattr(args, key):
            log(f"wrote {getattr(args, key)}")
    return info


def _writing(path, write):
    """Run ``write``; Blender reports a file it cannot write as a RuntimeError ("Cannot open file
    /proc/x.blend@ for writing"), which is the user's path, not a bug."""
    try:
        write()
    except RuntimeError as exc:
        raise CliError(f"cannot write {path}: {importer_report(exc)}") from None


def _list_presets(log):
    from .core.settings import preset_paths
    for name in preset_paths(_user_preset_dirs()):
        print(name)


def main(argv=None) -> int:
    from .core.errors import GrowCancelled, TreeGrowthError
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:  # blender -b -P cli.py -- grow ...
        argv = argv[argv.index("--") + 1:]
    if argv[:1] == ["batch"]:  # its own flags and exit statuses: tree_growth/batch.py
        from .batch import main as batch_main
        return batch_main(argv[1:])
    if "--list-presets" in argv:
        _list_presets(print)
        return 0
    outputs = None
    interrupts = Interrupts()
    interrupts.install()
    try:
        args = parse(argv)
        _check_outputs(args)
        log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, flush=True))
        outputs = interrupts.outputs = Outputs(args)
        run_grow(args, log, outputs, interrupts.check)
    except (CliError, TreeGrowthError) as exc:
        return _fail(outputs, f"tree_growth: error: {exc}", 2)
    except OSError as exc:  # a path the user gave cannot be written or read
        return _fail(outputs, f"tree_growth: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), 2)
    except (KeyboardInterrupt, GrowCancelled):
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not break the clean-up
        _fail(outputs, "tree_growth: cancelled; nothing was written", 130)
        sys.stdout.flush()
        sys.stderr.flush()
        # Leave now, with 130: Blender's and LLVM's exit handlers may re-raise the pending SIGINT
        # (seen as status -2 under load), and nothing is left to save.
        os._exit(130)
    except Exception:  # noqa: BLE001  (a bug, not bad input: say so, with the traceback)
        if outputs is not None:
            outputs.discard()
        print("tree_growth: internal error (a bug; please report it with this traceback):", file=sys.stderr)
        traceback.print_exc()
        return 1
    finally:
        interrupts.restore()
    return 0


def _fail(outputs, message, status):
    if outputs is not None:
        outputs.discard()
    print(message, file=sys.stderr)
    return status


if __name__ == "__main__":
    # Run as a script by ``blender -b -P tree_growth/cli.py``: make the package importable.
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from tree_growth.cli import main as _main
    sys.exit(_main())
