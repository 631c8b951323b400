"""One schema of every setting that makes a tree, and the one request a grow passes down.

A tree is made from: a crown (a mesh, or a mesh-free shape with a size), its voxels, a
generator and that generator's parameters (``generators.GENERATORS``), the radii (tip
radius, da Vinci exponent) and the look of the bark mesh. Each group is a frozen dataclass
whose fields carry their range, unit and tooltip (``generators.params.param``). From these
declarations alone come the sidebar's properties and the redo panel (``ui.properties``),
the CLI's flags with metavars and ranges (``cli``), presets, and the settings stored on
each tree, so none of them can disagree with the core.

A grow is one ``GrowRequest``: ``GrowRequest.build(generator="fractal", seed=3,
params={"children_lambda": 3.5}, radii={"exponent": 2.2})`` validates everything up front
and raises ``TreeGrowthError`` naming the setting at fault.

No bpy here: presets are Blender preset files (``settings.x.y = value`` lines), read with
``ast`` as plain data, never executed.
"""
from __future__ import annotations

import ast
import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from .errors import TreeGrowthError
from .generators import GENERATORS
from . import radii as _radii
from .generators.params import as_dict, coerce, describe, make, names_shown, param
from .volume import SHAPES
from .voxelize import MAX_RESOLUTION, MIN_RESOLUTION

try:  # the look of the bark mesh, once the geometry work declares it in core
    from .look import Look  # type: ignore
except ImportError:
    Look = None

#: crowns that need no mesh: analytic shapes voxelized directly
PRIMITIVE_SHAPES = tuple(SHAPES)


@dataclass(frozen=True)
class Crown:
    shape: str = param("mesh", choices=("mesh",) + PRIMITIVE_SHAPES, label="Crown Shape",
                       doc="The shape the tree fills: a mesh object, or a mesh-free ellipsoid, box, "
                           "cylinder or cone of the size below")
    size: tuple = param((4.0, 4.0, 3.5), 0.01, 1000.0, unit="LENGTH", label="Crown Size",
                        doc="Width, depth and height of a mesh-free crown, in metres", soft=(0.1, 50.0))
    height: float = param(2.0, 0.0, 1000.0, unit="LENGTH", label="Trunk Height", soft=(0.0, 20.0),
                          doc="How far the bottom of a mesh-free crown stands above the tree's base, in metres")
    location: tuple = param((0.0, 0.0, 0.0), -1e6, 1e6, unit="LENGTH", label="Base",
                            doc="Where a mesh-free crown's tree stands (the 3D cursor when added from the menu)")

    def center(self):
        """The centre of a mesh-free crown."""
        x, y, z = self.location
        return (x, y, z + self.height + self.size[2] / 2.0)


@dataclass(frozen=True)
class Voxels:
    resolution: int = param(128, MIN_RESOLUTION, MAX_RESOLUTION, soft=(MIN_RESOLUTION, 512), label="Detail",
                            doc="Voxels along the crown's longest side: more follows the crown's shape "
                                "more closely and takes longer (the thesis used 256)")
    mode: str = param("robust", choices=("robust", "parity"), label="Inside Test",
                      doc="robust: right for open or self-intersecting meshes; parity: the thesis' "
                          "one-axis test, exact and fastest on closed meshes")


#: da Vinci's exponent: the core's radii check and every UI take this one range
EXPONENT_RANGE = getattr(_radii, "EXPONENT_RANGE", (1.0, 4.0))
#: the growth-age taper of the radii, when the core has it (None: plain da Vinci only)
DEFAULT_TAPER = getattr(_radii, "DEFAULT_TAPER", None)


@dataclass(frozen=True)
class Radii:
    tip_radius: float = param(0.0, 0.0, 1.0, unit="LENGTH", label="Twig Radius", soft=(0.0, 0.05),
                              doc="Radius of every branch tip, in metres; thicker branches follow da "
                                  "Vinci's rule. 0 picks one from the crown's size and tip count (at most 0.2 % of "
                                  "its largest side, thin enough that the trunk stays about 1/15 of it across)")
    exponent: float = param(2.0, *EXPONENT_RANGE, soft=(1.8, 2.3), label="da Vinci Exponent",
                            doc="x in r_parent^x = sum of r_child^x: smaller gives thicker limbs and "
                                "trunk; 1.8 to 2.3 in real trees")
    if DEFAULT_TAPER is not None:
        taper: float = param(DEFAULT_TAPER, 0.0, 10.0, soft=(0.0, 3.0), label="Trunk Taper",
                             doc="Older wood keeps thickening: how much thicker the trunk's base gets "
                                 "than da Vinci's rule alone makes it (0: the thesis' plain rule)")


if Look is None:
    @dataclass(frozen=True)
    class Look:  # noqa: F811  (the tube modifier's inputs until core/look.py declares the full look)
        sides: int = param(8, 3, 64, soft=(3, 32), label="Roundness",
                           doc="Vertices around each branch (the thesis used 8)")
        rings: int = param(8, 1, 64, soft=(1, 32), label="Smoothness",
                           doc="Segments along each branch (the thesis used 8)")
        thickness: float = param(1.0, 0.01, 100.0, soft=(0.1, 5.0), label="Thickness",
                                 doc="Multiplies every branch radius; Thicker / Thinner change it in place")


@dataclass(frozen=True)
class Options:
    hide_crown: bool = param(True, label="Hide Crown",
                             doc="Hide the crown mesh in the viewport after growing (it is only hidden, "
                                 "never changed)")


#: section name -> its dataclass, in the order the sidebar and the CLI show them
SECTIONS = {"crown": Crown, "voxels": Voxels, "radii": Radii, "look": Look, "options": Options}

#: the two settings outside any section
TOP = {
    "generator": ("space_colonization", {"choices": tuple(GENERATORS), "label": "Generator",
                                         "doc": "How the tree grows into the crown", "unit": "NONE"}),
    "seed": (0, {"min": 0, "max": 2 ** 31 - 1, "label": "Seed", "unit": "NONE",
                 "doc": "Same seed, same tree; another seed, another tree of the same kind"}),
}


@dataclass(frozen=True)
class Setting:
    """One setting: where it lives in a request (``section`` '' for generator/seed, or a section
    or generator name) and its declaration."""
    section: str
    name: str
    default: Any
    meta: dict

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}" if self.section else self.name

    @property
    def label(self) -> str:
        return self.meta.get("label") or self.name.replace("_", " ").title()

    @property
    def kind(self) -> str:
        if self.meta.get("choices"):
            return "choice"
        for kind, cls in (("bool", bool), ("int", int), ("float", float), ("vector", tuple), ("text", str)):
            if isinstance(self.default, cls):
                return kind
        raise TypeError(f"{self.path}: no kind for {self.default!r}")

    def check(self, value):
        """The value, strictly checked (TreeGrowthError naming the setting)."""
        return coerce(self.name, self.default, self.meta, value)


def section_settings(section: str) -> list[Setting]:
    cls = GENERATORS[section] if section in GENERATORS else SECTIONS[section]
    return [Setting(section, name, default, meta) for name, default, meta in describe(cls)]


def schema(generators=None) -> list[Setting]:
    """Every setting: generator and seed, the sections, then each generator's parameters
    (all generators, or those named)."""
    out = [Setting("", name, default, dict(meta)) for name, (default, meta) in TOP.items()]
    for section in SECTIONS:
        out += section_settings(section)
    for gen in (GENERATORS if generators is None else generators):
        out += section_settings(gen)
    return out


def drag_settings() -> list[Setting]:
    """The drag tool's physics (``forces.DragPhysics``): not part of a grow, so in no request
    or preset; the sidebar's Drag panel is built from these."""
    from .forces import DragPhysics
    return [Setting("drag", name, default, meta) for name, default, meta in describe(DragPhysics)]


def setting(path: str) -> Setting:
    for s in schema():
        if s.path == path:
            return s
    raise TreeGrowthError(f"there is no setting {path!r}")


def _check_names(mapping, what):
    """Setting names are text: a key such as None or 5 (a hand-written dict, a JSON file's
    numbers) would otherwise end as Python's own "keywords must be strings"."""
    odd = [key for key in mapping if not isinstance(key, str)]
    if odd:
        raise TreeGrowthError(f"{what} setting names must be text, not {odd[0]!r}")


def _section(cls, value, name):
    """A section from an instance, a dict of its values, or None (its defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return make(cls, **dataclasses.asdict(value))  # a hand-made instance is checked too
    if not isinstance(value, dict):
        raise TreeGrowthError(f"{name} settings must be a mapping of names to values, not {value!r}")
    _check_names(value, name)
    return make(cls, **value)


@dataclass(frozen=True)
class GrowRequest:
    """Everything a grow needs, checked: build with ``GrowRequest.build(...)``."""
    generator: str = "space_colonization"
    seed: int = 0
    params: Any = None
    crown: Crown = field(default_factory=Crown)
    voxels: Voxels = field(default_factory=Voxels)
    radii: Radii = field(default_factory=Radii)
    look: Any = field(default_factory=Look)
    options: Options = field(default_factory=Options)

    @classmethod
    def build(cls, generator="space_colonization", seed=0, params=None, **sections) -> "GrowRequest":
        unknown = sorted(set(sections) - set(SECTIONS))
        if unknown:
            raise TreeGrowthError(f"unknown settings section(s) {names_shown(unknown)}; "
                                  f"known: {', '.join(SECTIONS)}")
        generator = Setting("", "generator", *TOP["generator"]).check(generator)
        seed = Setting("", "seed", *TOP["seed"]).check(seed)
        params_cls = GENERATORS[generator]
        if isinstance(params, params_cls):
            params = dataclasses.asdict(params)
        if params is not None and not isinstance(params, dict):
            raise TreeGrowthError(f"{generator} parameters must be a mapping of names to values, not {params!r}")
        _check_names(params or {}, generator)
        built = {name: _section(sec_cls, sections.get(name), name) for name, sec_cls in SECTIONS.items()}
        return cls(generator=generator, seed=seed, params=make(params_cls, **(params or {})), **built)

    # -- plain data: stored on trees, written to JSON, read back strictly ------------------
    def to_dict(self) -> dict:
        out = {"generator": self.generator, "seed": self.seed, "params": as_dict(self.params)}
        out.update({name: as_dict(getattr(self, name)) for name in SECTIONS})
        return out

    @classmethod
    def from_dict(cls, data) -> "GrowRequest":
        if not isinstance(data, dict):
            raise TreeGrowthError(f"settings must be a mapping of names to values, not {type(data).__name__}")
        _check_names(data, "the request's")
        unknown = sorted(set(data) - {"generator", "seed", "params", *SECTIONS})
        if unknown:
            raise TreeGrowthError(f"unknown setting(s) {names_shown(unknown)}")
        return cls.build(**data)

    def flat(self) -> dict:
        """{path: value} for every setting of this request (its own generator's parameters only)."""
        out = {"generator": self.generator, "seed": self.seed}
        for section in SECTIONS:
            out.update({f"{section}.{k}": v for k, v in dataclasses.asdict(getattr(self, section)).items()})
        out.update({f"{self.generator}.{k}": v for k, v in dataclasses.asdict(self.params).items()})
        return out

    def replace(self, **flat_changes) -> "GrowRequest":
        """A copy with some settings changed, by path: ``replace(seed=4, **{"look.sides": 12})``."""
        return from_flat(flat_changes, base=self)


def from_flat(values: dict, base: GrowRequest | None = None) -> GrowRequest:
    """A request from {path: value}; paths of other generators than the chosen one are ignored
    (a preset may set all three), unknown paths are an error."""
    base = base or GrowRequest.build()
    if not isinstance(values, dict):
        raise TreeGrowthError(f"settings must be a mapping of paths to values, not {type(values).__name__}")
    _check_names(values, "the request's")  # (a path such as 5 or None could not be sorted into the message)
    known = {s.path for s in schema()}
    unknown = sorted(set(values) - known)
    if unknown:
        raise TreeGrowthError(f"unknown setting(s) {names_shown(unknown)}")
    data = base.to_dict()
    data.update({k: values[k] for k in ("generator", "seed") if k in values})
    # checked before it is compared: an array's != has no single truth value
    data["generator"] = Setting("", "generator", *TOP["generator"]).check(data["generator"])
    if data["generator"] != base.generator:
        data["params"] = {}
    for path, value in values.items():
        if "." not in path:
            continue
        section, name = path.split(".", 1)
        if section in SECTIONS:
            data[section][name] = value
        elif section == data["generator"]:
            data["params"][name] = value
    return GrowRequest.from_dict(data)


# -- the thesis' own settings ----------------------------------------------------------------
#: what the thesis' text fixes for each generator (section 5; table 2 for particle flow)
THESIS_VALUES = {
    "space_colonization": {"attraction_points": 1000},
    "fractal": {"children_lambda": 3.5, "min_children": 1, "max_children": 3, "order": "random",
                "constrained": True, "max_restarts": 100, "min_new_branches": 30},
    "particle_flow": {"particle_count": 500, "max_iterations": 500, "combine_distance": 0.1, "attraction": 0.25,
                      "time_step": 0.01, "gravity": 10.0, "min_branch_length": 0.1},
}
#: the thesis' rules where a generator module does not declare them itself (``thesis_params``)
_THESIS_RULES = {
    "space_colonization": {},
    "fractal": {"lateral_angle": 0.0, "straighten": 0.0, "free_space_pull": 0.0, "max_crowding": 0,
                "trunk_limbs": 0, "fork_height": 0.0, "symmetric": False, "planar": False, "preset": "none"},
    "particle_flow": {"attraction_range": 0.0, "damping": 0.0, "trunk_pull": 0.0, "trunk_top": 0.0, "rising": True,
                      "scale_to_crown": False, "branch_attraction": 0.0, "density": "uniform"},
}


def thesis_request(generator: str) -> GrowRequest:
    """The thesis' settings for one generator: its rule (the generator module's ``thesis_params``),
    the values the text gives, voxels at 256 with the one-axis parity test, 8 x 8 tubes, plain
    da Vinci radii."""
    import importlib
    module = importlib.import_module(f"{__package__}.generators.{generator}")
    values = THESIS_VALUES[generator]
    if hasattr(module, "thesis_params"):
        params = module.thesis_params(**values)
    else:
        params = make(GENERATORS[generator], **{**_THESIS_RULES[generator], **values})
    radii = {"exponent": 2.0, **({"taper": 0.0} if DEFAULT_TAPER is not None else {})}
    thesis_look = {"sides": 8, "rings": 8, "flare": 0.0, "leaves": False}  # plain 8 x 8 tubes, no leaves
    look = {k: v for k, v in thesis_look.items() if k in {f.name for f in dataclasses.fields(Look)}}
    return GrowRequest.build(generator=generator, params=params, voxels={"resolution": 256, "mode": "parity"},
                             radii=radii, look=look)


_THESIS_HEADERS = {
    "space_colonization": "The thesis' space colonization: about 1000 attraction points, voxels 256, the "
                          "one-axis parity test, plain 8 x 8 tubes, plain da Vinci radii",
    "fractal": "The thesis' shape-constrained fractal: children from an exponential distribution with lambda "
               "3.5 between one and three, random order, the thesis' rule (free random walk), 100 reruns "
               "until 30 new branches",
    "particle_flow": "The thesis' particle flow, table 2: 500 particles, 500 iterations, combine at 0.1 m, "
                     "attraction 0.25, 10 ms steps, gravity 10 m/s2, a node every 0.1 m; none of the later "
                     "additions",
}


def write_thesis_presets(folder=None) -> list:
    """(Re)write the shipped thesis presets from ``thesis_request``; returns the files."""
    out = []
    for generator in GENERATORS:
        path = os.path.join(folder or SHIPPED_PRESETS, f"thesis_{generator}.py")
        write_preset(path, thesis_request(generator), header=_THESIS_HEADERS[generator])
        out.append(path)
    return out


# -- presets: Blender preset files, read as data -----------------------------------------
#: the folder of the presets shipped with the add-on (the Blender preset subdir inside it)
PRESET_SUBDIR = "tree_growth"
SHIPPED_PRESETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "presets",
                               PRESET_SUBDIR)


def read_preset(path) -> dict:
    """{setting path: value} from a preset file: lines ``settings.<path> = <literal>``
    (what Blender's Add Preset writes); anything else but imports and the ``settings = ...``
    line is refused, and nothing in the file is run."""
    try:
        # utf-8-sig: a preset saved by an editor that writes a byte-order mark (Windows Notepad) reads too
        with open(path, encoding="utf-8-sig") as fh:
            tree = ast.parse(fh.read(), filename=str(path))
    except (OSError, UnicodeDecodeError, SyntaxError) as exc:
        raise TreeGrowthError(f"cannot read the preset {path}: {exc}") from None
    values = {}
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
            if isinstance(target, ast.Name) and target.id == "settings":
                continue  # the line that picks what the preset applies to
            parts = []
            while isinstance(target, ast.Attribute):
                parts.insert(0, target.attr)
                target = target.value
            if isinstance(target, ast.Name) and target.id == "settings" and parts:
                try:
                    values[".".join(parts)] = ast.literal_eval(node.value)
                    continue
                except ValueError:
                    pass
        raise TreeGrowthError(f"the preset {path} has a line that is not 'settings.<name> = <value>' "
                              f"(line {node.lineno})")
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()}


def preset_paths(user_dirs=()) -> dict:
    """{preset name: file} for the shipped presets and those in ``user_dirs`` (later wins)."""
    found = {}
    for folder in (SHIPPED_PRESETS, *user_dirs):
        if folder and os.path.isdir(folder):
            for name in sorted(os.listdir(folder)):
                if name.endswith(".py"):
                    found[name[:-3]] = os.path.join(folder, name)
    return found


def preset_name(filename: str) -> str:
    return os.path.splitext(os.path.basename(filename))[0]


def request_from_preset(path, base: GrowRequest | None = None) -> GrowRequest:
    """The request a preset describes: every setting it names, the others from ``base``
    (default: the defaults)."""
    values = read_preset(path)
    try:
        return from_flat(values, base=base)
    except TreeGrowthError as exc:
        raise TreeGrowthError(f"preset {preset_name(path)}: {exc}") from None


def in_presets(path: str) -> bool:
    """Presets hold how a tree grows and looks, not which crown or seed it has, nor UI options."""
    return path != "seed" and not path.startswith(("crown.", "options."))


#: the line a preset file starts with: what it applies to (the active tree's settings or the sidebar's)
PRESET_TARGET = "settings = bpy.context.scene.tree_growth.edit_target(bpy.context)"


def write_preset(path, request: GrowRequest, header="") -> None:
    """A preset file with the preset settings of ``request``."""
    lines = ["import bpy", PRESET_TARGET]
    if header:
        lines.insert(0, "# " + header)
    for key, value in request.flat().items():
        if in_presets(key):
            lines.append(f"settings.{key} = {value!r}")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
