"""Compile every numba kernel a first tree uses, in background processes that share the work.

numba compiles a kernel the first time it runs and, with ``cache=True``, keeps the machine code
in the cache folder (``_numba_setup``). Compiling all of ours takes about a minute of CPU, far
too long to wait for in the foreground. So when the add-on is enabled, Blender starts two
workers of this module (``tree_growth.blender.warmup``; on Linux one process that forks the
second once numba is imported and set up, ``CAN_FORK``); they share one work folder and
compile the kernels one at a time, each taking the next one nobody has taken yet:

- ``kernel_plan.json`` (beside this file) lists every kernel with the argument types a grow
  calls it with, the kernels it calls (compiled first, so the caller loads them from the cache
  instead of compiling them again) and which steps (generators, the drag solver, the thesis'
  rules) need it. A kernel compiles from its types alone (``dispatcher.compile``), so the two
  workers can split one generator's kernels between them instead of each compiling a whole
  generator.
- The step asked for first (``--first``, or later the ``request.json`` a waiting grow writes:
  read before every pick) has its kernels compiled first, by both workers, longest chain of
  callers first; the other steps follow.
- Once a step's kernels are compiled, a worker grows a tiny tree with it (``_grow_step``): that
  loads them all from the cache the way a real grow does, and compiles whatever the plan
  missed (a kernel changed since the plan was made). ``ready_<step>`` in the work folder says
  a grow with that generator can start and compiles nothing: written as soon as every kernel
  of the step's plan is compiled (the tiny grow then runs beside the real one), or by the tiny
  grow when a kernel of the plan failed to compile.

    python -m tree_growth.core.warmup [--work DIR] [--first fractal] [--status FILE [--status FILE2]] [--nice 5]
    python -m tree_growth.core.warmup --record     # rewrite kernel_plan.json (about a minute)

With ``--status`` a worker rewrites FILE as JSON after each item, e.g. ``{"done": 12, "total":
80, "item": "core.generators.fractal._run_chunk", "ready": ["space_colonization"], ...}``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import _numba_setup  # noqa: F401  (the cache folder, before any kernel module)

PLAN_FILE = Path(__file__).with_name("kernel_plan.json")
REQUEST_FILE = "request.json"
#: the package the kernels live in, as this process imports it ("tree_growth", or Blender's
#: "bl_ext.user_default.tree_growth"); the plan names modules relative to it ("core.radii")
ROOT = __package__.rsplit(".", 1)[0]
POLL = 0.02  # seconds between looks at the work folder while waiting for the other worker


def _tiny_crown():
    """An octahedron 2 m across, 1 m above the ground: closed, small, quick to voxelize."""
    vertices = np.array([[1, 0, 2], [-1, 0, 2], [0, 1, 2], [0, -1, 2], [0, 0, 3], [0, 0, 1]], np.float64)
    triangles = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                          [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int64)
    return vertices, triangles


def _grow_step(generator, thesis=False):
    def run():
        from .chains import chain_attributes, chain_layout
        from .pipeline import grow_request
        from .settings import GrowRequest
        # the path (and argument types) of a first tree in Blender: the grow request with
        # progress reports (voxelize, grow, radii), then the chain layout the tree object is
        # built from (blender/tree_object.py)
        params = _generator_module(generator).thesis_params() if thesis else None
        request = GrowRequest.build(generator=generator, params=params, voxels={"resolution": 64})
        skeleton, _info, _volume = grow_request(request, mesh=_tiny_crown(), progress=lambda fraction: None)
        chain_attributes(skeleton, chain_layout(skeleton.parents, skeleton.radii, positions=skeleton.positions))
        if not thesis:  # the narrow-part pass's kernels: the tiny crown has no bare part to run them
            from .reach import warm_kernels
            warm_kernels()
        return skeleton
    return run


def _generator_module(generator):
    return importlib.import_module(f"{__package__}.generators.{generator}")


def _thesis_step():
    """Every generator's tree by the thesis' own rules (its preset), for the few kernels only
    those call (particle flow's all-pairs force ``_far``): after the drag, off a first tree's path."""
    from .generators import GENERATORS
    for generator in GENERATORS:
        if hasattr(_generator_module(generator), "thesis_params"):
            _grow_step(generator, thesis=True)()


def _drag_step():
    """The drag tool's kernels as a first drag calls them (blender/drag_draw.py, ui/drag.py): the
    captured mesh read in one pass, each vertex's segment (one vertex far off its label's tube,
    so the rescue grid is built too), the per-segment transforms, and the solver's steps with
    torque propagation (the default), the thesis' rule and a mode switch."""
    from .chains import chain_layout
    from .forces import ForceSolver
    from .skinning import mesh_arrays, node_transforms, segment_of_vertex
    skeleton = _grow_step("space_colonization")()
    n = len(skeleton)
    # a tube mesh's arrays as drag_draw.read_mesh gets them from Blender: float32 positions,
    # int32 corners, faces and labels, a uint8 palette, the bark's material slot
    nodes = np.ascontiguousarray(chain_layout(skeleton.parents, skeleton.radii).node, dtype=np.int32)
    vertices = np.ascontiguousarray(skeleton.positions[nodes], dtype=np.float32)
    vertices[-1] += 1.0  # off its tube: found again through the segment grid
    m = len(vertices)
    corner_vert = np.arange(m - m % 4, dtype=np.int32)
    face_start = np.arange(0, len(corner_vert), 4, dtype=np.int32)
    material = np.zeros(len(face_start), np.int32)
    palette = np.full((1, 4), 255, np.uint8)
    _tris, _normals, _colours, exact = mesh_arrays(vertices, face_start, corner_vert, material, palette, int(0))
    parents = np.ascontiguousarray(skeleton.parents, dtype=np.int32)
    kids = np.arange(1, n, dtype=np.int32)
    order = np.argsort(parents[1:], kind="stable")
    start = np.zeros(n + 1, np.int64)
    np.add.at(start, parents[1:] + 1, 1)
    segment_of_vertex(vertices, nodes, skeleton.positions, parents, skeleton.radii, np.cumsum(start), kids[order],
                      exact=exact, own_radius=np.full(m, 0.01, np.float32))
    out = np.zeros((n, 8), np.float32)
    solver = ForceSolver(skeleton)
    solver.apply_force(n - 1, np.array([0.1, 0.0, 0.0]))
    solver.step(1.0 / 30.0)
    node_transforms(parents, np.ascontiguousarray(skeleton.positions), np.ascontiguousarray(solver.positions), out)
    solver.propagation = "thesis"
    solver.step(1.0 / 30.0)
    solver.set_mode("physical" if solver.mode != "physical" else "modelling")
    solver.step(1.0 / 30.0)


#: the default generator first; after the generators the drag solver, then the thesis' rules
ORDER = ("space_colonization", "fractal", "particle_flow")
LATER = {"drag": _drag_step, "thesis": _thesis_step}


def step_names() -> list[str]:
    """Every step in the order they run: the generators (``ORDER`` first), then ``LATER``'s."""
    from .generators import GENERATORS
    order = [g for g in ORDER if g in GENERATORS] + [g for g in GENERATORS if g not in ORDER]
    return order + list(LATER)


def steps(names=None):
    """(name, function) of the named steps (default: all), in ``step_names`` order."""
    wanted = step_names() if names is None else names
    unknown = sorted(set(wanted) - set(step_names()))
    if unknown:
        raise ValueError(f"unknown warm-up step(s) {', '.join(unknown)}; choose from {', '.join(step_names())}")
    return [(n, LATER[n] if n in LATER else _grow_step(n)) for n in step_names() if n in wanted]


# -- argument types as text ------------------------------------------------------------------
def parse_type(text: str):
    """The numba type ``str(type)`` printed, for the kinds our kernels take: scalars, arrays
    (``readonly array(float64, 2d, C)``), tuples, integer and boolean literals, none."""
    from numba.core import types
    text = text.strip()
    m = re.fullmatch(r"(readonly )?array\((\w+), (\d+)d, ([CFA])\)", text)
    if m:
        return types.Array(_scalar(m[2]), int(m[3]), m[4], readonly=bool(m[1]))
    m = re.fullmatch(r"UniTuple\((.+) x (\d+)\)", text)
    if m:
        return types.UniTuple(parse_type(m[1]), int(m[2]))
    m = re.fullmatch(r"Tuple\((.*)\)", text)
    if m:
        return types.Tuple([parse_type(part) for part in _split(m[1])])
    m = re.fullmatch(r"Literal\[(int|bool)\]\((.+)\)", text)
    if m:
        return types.literal(int(m[2]) if m[1] == "int" else m[2] == "True")
    if text == "none":
        return types.none
    return _scalar(text)


def _scalar(name):
    from numba.core import types
    found = types.boolean if name == "bool" else getattr(types, name, None)
    if not isinstance(found, (types.Number, types.Boolean)):
        raise ValueError(f"not a numba type this plan knows: {name!r}")
    return found


def _split(text):
    """``a, f(b, c), d`` -> [a, f(b, c), d]: commas outside parentheses."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch == "("
        depth -= ch == ")"
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    if text[start:].strip():
        parts.append(text[start:])
    return parts


# -- the kernels ----------------------------------------------------------------------------
def dispatchers() -> dict:
    """{"core.voxelize._sorted3": dispatcher} for every kernel declared in the loaded core modules
    (the kernels ``inline="always"`` puts into their callers are left out: they never compile alone)."""
    from numba.core.registry import CPUDispatcher
    from . import generators  # noqa: F401  (every kernel module is imported by now)
    found = {}
    for modname, module in list(sys.modules.items()):
        if module is None or not modname.startswith(ROOT + ".core"):
            continue
        for attr, value in vars(module).items():
            if (isinstance(value, CPUDispatcher) and value.py_func.__module__ == modname
                    and value.targetoptions.get("inline", "never") == "never"):
                found.setdefault(f"{modname[len(ROOT) + 1:]}.{attr}", value)
    return found


def _callees(dispatcher, seen=None) -> set:
    """The kernels ``dispatcher`` calls, by the names its code uses (through inlined helpers too)."""
    import types as pytypes
    from numba.core.registry import CPUDispatcher
    seen = set() if seen is None else seen
    names, codes = set(), [dispatcher.py_func.__code__]
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes += [c for c in code.co_consts if isinstance(c, pytypes.CodeType)]
    space = dispatcher.py_func.__globals__
    found = set()
    for name in names:
        value = space.get(name)
        candidates = [getattr(value, n, None) for n in names] if isinstance(value, pytypes.ModuleType) else [value]
        for c in candidates:
            if isinstance(c, CPUDispatcher) and c is not dispatcher and id(c) not in seen:
                seen.add(id(c))
                if c.targetoptions.get("inline", "never") == "never":
                    found.add(c)
                else:
                    found |= _callees(c, seen)
    return found


#: the stages of a grow, in the order it needs their kernels: the crown's voxels, the generator
#: (and the radii), then the chain layout the tree object is built from. The workers compile a
#: step's kernels stage by stage, so a waiting grow voxelizes while the generator's kernels
#: still compile, and grows while the chain layout's do (``stage_ready``).
VOXELIZE, GROW, BUILD = 0, 1, 2
_STAGE_OF_MODULE = {"core.voxelize": VOXELIZE, "core.volume": VOXELIZE, "core.chains": BUILD}


#: the narrow-part pass's kernels (core/reach.py and the bare-part measure it calls): in the grow
#: stage, since the pass runs at the end of every grow, but after the generator's own kernels, so a
#: warm-up cut short still leaves the generator itself compiled (the pass's are some 8 CPU s)
_PASS_KERNELS = ("core.reach.", "core.structure._label_parts", "core.structure._squared_distance_along_last_axis")


def is_pass_kernel(kernel: str) -> bool:
    """``kernel`` ("core.reach._colonize") belongs to the narrow-part pass after the generator."""
    return kernel.startswith(_PASS_KERNELS)


def stage_of(kernel: str) -> int:
    """The grow stage that calls ``kernel`` ("core.voxelize._sorted3" -> VOXELIZE)."""
    return _STAGE_OF_MODULE.get(kernel.rsplit(".", 1)[0], GROW)


class Item:
    """One piece of work: a kernel for one signature, or a step's tiny grow."""

    def __init__(self, name, steps, after=(), cost=0.3, kernel=None, args=None, step=None):
        self.name, self.steps, self.after, self.cost = name, frozenset(steps), tuple(after), cost
        self.kernel, self.args, self.step = kernel, args, step
        self.level = cost  # cost of the longest chain from here to the end (set by ``build_items``)
        self.stage = stage_of(kernel) if kernel else BUILD + 1  # a tiny grow comes after every kernel
        self.late = bool(kernel) and is_pass_kernel(kernel)  # (after the stage's other kernels)

    def __repr__(self):
        return f"Item({self.name!r})"


def load_plan(path=PLAN_FILE) -> list[dict]:
    """The kernels of the plan file, [] if there is none or it cannot be read."""
    try:
        return json.loads(Path(path).read_text())["kernels"]
    except (OSError, ValueError, KeyError):
        return []


def build_items(kernels=None) -> list[Item]:
    """The plan's kernels, then one tiny-grow item per step that needs all of that step's kernels."""
    kernels = load_plan() if kernels is None else kernels
    names = step_names()
    items = [Item(k["kernel"] + "(" + ", ".join(k["args"]) + ")", [s for s in k["steps"] if s in names],
                  [a for a in k.get("after", ()) if a < i], float(k.get("cost", 0.3)), k["kernel"], k["args"])
             for i, k in enumerate(kernels)]
    for step in names:
        items.append(Item(f"grow:{step}", [step], [i for i, it in enumerate(items[:len(kernels)]) if step in it.steps],
                          0.5, step=step))
    for i in reversed(range(len(items))):  # callers come after their callees: one pass from the end
        for j in items[i].after:
            items[j].level = max(items[j].level, items[j].cost + items[i].level)
    return items


def compile_kernel(name: str, args) -> None:
    """Compile (or load from the cache) kernel ``name`` ("core.radii._davinci") for ``args``."""
    module, attr = name.rsplit(".", 1)
    dispatcher = getattr(importlib.import_module(f"{ROOT}.{module}"), attr)
    dispatcher.compile(tuple(parse_type(a) for a in args))


# -- the shared work folder -----------------------------------------------------------------
def request(folder, step: str) -> None:
    """Ask the workers using ``folder`` to do ``step``'s kernels next (a grow is waiting for them)."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    _write_json(Path(folder) / REQUEST_FILE, {"first": step})


def is_ready(folder, step: str) -> bool:
    """``step``'s kernels are in the cache: every kernel of its plan compiled, or its tiny grow
    ran (and compiled what the plan missed)."""
    return (Path(folder) / f"ready_{step}").exists()


def stage_ready(folder, step: str, stage: int, kernels=None) -> bool:
    """Every kernel ``step`` calls up to grow stage ``stage`` (``VOXELIZE``, ...) is in the cache,
    so that much of a grow can run while the workers compile the rest. False while one of them
    failed to compile (then only ``is_ready``, after the step's tiny grow, says go)."""
    kernels = load_plan() if kernels is None else kernels
    try:
        names = set(os.listdir(folder))
    except OSError:
        return False
    wanted = [i for i, k in enumerate(kernels) if step in k["steps"] and stage_of(k["kernel"]) <= stage]
    return bool(wanted) and all(f"{i}.done" in names and f"{i}.failed" not in names for i in wanted)


class Preload:
    """A waiting grow's thread loads, while it waits, the kernels of its step that the workers
    have finished: from the cache, the ones a grow calls itself (their callees are inside them).
    Then the grow starts with nothing left to load but the last few; the first load in a process
    also pays numba's own set-up (0.3-0.7 s), which now falls into the wait too."""

    def __init__(self, folder, step, kernels=None):
        self.folder = Path(folder)
        kernels = load_plan() if kernels is None else kernels
        callees = {j for k in kernels for j in k.get("after", ())}
        # the earlier stages' first: a waiting grow runs them while the later ones compile
        self.todo = sorted((i for i, k in enumerate(kernels) if step in k["steps"] and i not in callees),
                           key=lambda i: stage_of(kernels[i]["kernel"]))
        self.kernels, self.step_name = kernels, step

    def stage_ready(self, stage) -> bool:
        """``stage_ready`` for this grow's step."""
        return stage_ready(self.folder, self.step_name, stage, self.kernels)

    def step(self) -> bool:
        """Load the next finished kernel, if any; False when none is waiting (or none is left)."""
        for i in self.todo:
            if (self.folder / f"{i}.done").exists() and not (self.folder / f"{i}.failed").exists():
                self.todo.remove(i)
                compile_kernel(self.kernels[i]["kernel"], self.kernels[i]["args"])  # a cache hit
                return True
        return False


def grow_when_ready(request, mesh, wait, timings=None, progress=None, volume=None, budget=True):
    """``pipeline.grow_request`` for a grow that waits for the warm-up, stage by stage:
    ``wait(stage)`` returns once that stage's kernels are in the cache (``stage_ready``), so the
    crown is voxelized while the generator's kernels still compile and the tree grows while
    the chain layout's do; the last wait (``BUILD``) leaves every kernel the tree object needs
    loaded. ``volume`` (this request's crown, voxelized already) skips the first wait."""
    from .pipeline import Timings, crown_volume, grow_request, stage_progress
    timings = timings if timings is not None else Timings()
    if volume is None:
        wait(VOXELIZE)
        # its progress and cancel as grow_request's own voxelize (the first tenth of the bar)
        volume = crown_volume(request, mesh, timings, stage_progress(progress, 0.0, 0.1))
    wait(GROW)
    result = grow_request(request, mesh=mesh, timings=timings, progress=progress, volume=volume, budget=budget)
    wait(BUILD)
    return result


def _write_json(path, data):
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh)
    os.replace(tmp, path)  # a reader never sees half a file


def _alive(pid: int) -> bool:
    if os.name == "nt":
        return True  # no cheap check: a waiting worker gives up after WAIT_LIMIT instead
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


WAIT_LIMIT = 120.0  # seconds a worker waits for a callee another worker is compiling


class Work:
    """One worker's view of the shared folder: which item to take next, and doing it."""

    def __init__(self, folder, first=None, items=None):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.items = build_items() if items is None else items
        self.first = first if first in step_names() else ORDER[0]
        self._done = set()
        self._orders = {}

    def scan(self) -> tuple[set, set]:
        """(claimed, done) item indices from one listing of the folder (a stat per item per pick
        cost a worker some 5 ms between items)."""
        claimed, done = set(), set()
        for name in os.listdir(self.folder):
            stem, _, ext = name.partition(".")
            if stem.isdigit() and ext in ("claim", "done"):
                (claimed if ext == "claim" else done).add(int(stem))
        self._done |= done
        return claimed, self._done

    def _path(self, i, what):
        return self.folder / f"{i}.{what}"

    def done(self, i) -> bool:
        if i not in self._done and self._path(i, "done").exists():
            self._done.add(i)
        return i in self._done

    def claimed(self, i) -> bool:
        return self._path(i, "claim").exists()

    def _claim(self, i) -> bool:
        try:
            fd = os.open(self._path(i, "claim"), os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return True

    def _stuck(self, i) -> bool:
        """Item i was taken by a worker that is gone without finishing it."""
        try:
            pid = int(self._path(i, "claim").read_text() or 0)
        except (OSError, ValueError):
            return False
        return pid > 0 and pid != os.getpid() and not _alive(pid)

    def asked_first(self) -> str:
        try:
            asked = json.loads((self.folder / REQUEST_FILE).read_text()).get("first")
        except (OSError, ValueError, AttributeError):
            asked = None
        return asked if asked in step_names() else self.first

    def order(self, first) -> list[int]:
        """Item indices best first: ``first``'s, then the other steps' in ``step_names`` order;
        within a step stage by stage (a waiting grow runs each stage as soon as its kernels are
        in), within a stage the generator's before the narrow-part pass's, then the longest chain
        of callers first."""
        if first not in self._orders:
            rank = {s: k for k, s in enumerate([first] + [s for s in step_names() if s != first])}
            self._orders[first] = sorted(range(len(self.items)), key=lambda i: (
                min((rank[s] for s in self.items[i].steps), default=len(rank)), self.items[i].stage,
                self.items[i].late, -self.items[i].level, i))
        return self._orders[first]

    def next_item(self):
        """Claim and return the next item (waiting while the only ones left need callees another
        worker is compiling), or None when every item is taken."""
        waited_since = time.monotonic()
        while True:
            first = self.asked_first()
            urgent = not is_ready(self.folder, first)
            claimed, done = self.scan()
            free = [i for i in self.order(first) if i not in claimed]
            if not free:
                return None
            # while a grow waits for the asked-for step, wait for its callees rather than start on
            # another step's kernel, unless only one of its items is left (the worker compiling
            # that callee takes it as soon as it is done)
            hold = urgent and sum(first in self.items[i].steps for i in free) >= 2
            for i in free:
                item = self.items[i]
                if hold and first not in item.steps:
                    break  # (the asked-for step's items come first in the order)
                blocked = [j for j in item.after if j not in done]
                if blocked and (time.monotonic() - waited_since > WAIT_LIMIT
                                or all(self.claimed(j) and self._stuck(j) for j in blocked)):
                    blocked = []  # its callees' worker is gone: compile them along with it
                if not blocked and self._claim(i):
                    return i
            time.sleep(POLL)

    def run(self, i) -> tuple[float, float, str | None]:
        """Do item i; (wall s, CPU s, error or None). A kernel that no longer matches the plan
        is left to the step's tiny grow, which compiles it the way a real grow calls it."""
        item = self.items[i]
        start, cpu = time.perf_counter(), time.process_time()
        error = None
        try:
            if item.step is None:
                compile_kernel(item.kernel, item.args)
            else:
                dict(steps([item.step]))[item.step]()
        except Exception as exc:  # noqa: BLE001  (reported; see above)
            error = f"{item.name}: {type(exc).__name__}: {exc}"
        seconds = (time.perf_counter() - start, time.process_time() - cpu)
        if item.step is None and error is not None:
            self._path(i, "failed").write_text(error)
        if item.step is None or error is None:
            self._path(i, "done").write_text(f"{seconds[0]:.3f} {seconds[1]:.3f}")
            self._done.add(i)
        if item.step is not None and error is None:
            (self.folder / f"ready_{item.step}").write_text(f"{seconds[0]:.3f}")
        elif error is None:
            self._mark_ready(item.steps)
        return seconds[0], seconds[1], error

    def _mark_ready(self, steps):
        """A step whose kernels are all in the cache is ready: a waiting grow loads them now,
        while the step's tiny grow still runs (it only matters when the plan missed a kernel,
        and then a kernel of the plan failed to compile: such a step waits for the tiny grow)."""
        done = self.scan()[1]
        for step in steps:
            kernels = [j for j, it in enumerate(self.items) if it.step is None and step in it.steps]
            if (not is_ready(self.folder, step) and all(j in done for j in kernels)
                    and not any(self._path(j, "failed").exists() for j in kernels)):
                (self.folder / f"ready_{step}").write_text("kernels")


def warm_up(folder=None, first=None, status_path=None, progress=None) -> dict:
    """Work through the shared folder's items (all of them when this is the only worker);
    returns the final status (seconds per step, or the error)."""
    own_folder = None
    if folder is None:
        own_folder = tempfile.TemporaryDirectory(prefix="tree_growth_warmup_")
        folder = own_folder.name
    started_cpu = time.process_time()  # this process's start: the interpreter and its imports
    work = Work(folder, first)
    t0, cpu0 = time.perf_counter(), time.process_time()
    status = {"done": 0, "total": len(work.items), "item": None, "ready": [], "seconds": {}, "cpu_seconds": {},
              "t0_epoch": time.time(), "start_cpu": round(started_cpu, 3), "plan_cpu": round(cpu0 - started_cpu, 3),
              "items": 0, "log": [], "kernel_errors": [], "finished": False, "pid": os.getpid(),
              "cache_dir": _numba_setup.CACHE_DIR, "plan_kernels": len(work.items) - len(step_names())}

    def write():
        status["done"] = len(work.scan()[1])
        status["cpu_total"] = round(time.process_time() - cpu0, 3)
        status["wall_total"] = round(time.perf_counter() - t0, 3)
        if status_path:
            _write_json(status_path, status)

    write()
    try:
        while (i := work.next_item()) is not None:
            item = work.items[i]
            status["item"] = item.name
            write()
            began = time.perf_counter() - t0
            wall, cpu, error = work.run(i)
            status["items"] += 1
            status["log"].append([item.name.split("(")[0], round(began, 3), round(wall, 3), round(cpu, 3)])
            if item.step is not None:
                if error:
                    status.update(finished=True, error=error)  # a grow then compiles in the foreground
                    write()
                    return status
                status["ready"].append(item.step)
                status["seconds"][item.step] = round(time.perf_counter() - t0, 3)  # since this worker began
                status["cpu_seconds"][item.step] = round(cpu, 3)
                if progress:
                    progress(len(status["ready"]), len(step_names()), item.step)
            elif error:
                status["kernel_errors"].append(error)
            write()
        status.update(finished=True, item=None)
        write()
        return status
    finally:
        if own_folder is not None:
            own_folder.cleanup()


# -- making the plan ------------------------------------------------------------------------
def _record_compile(out):
    """(child of ``record``, empty cache) Run every step, noting each kernel's compile: its
    argument types, what it costs (CPU seconds: its own plus numba's library code compiled for it)."""
    from numba.core import event
    stack, cost, order = [], {}, []

    class Listener(event.Listener):
        def on_start(self, ev):
            d = ev.data["dispatcher"]
            own = d.py_func.__module__.startswith(ROOT + ".core")
            stack.append([time.process_time(), 0.0, (id(d), tuple(str(a) for a in ev.data["args"])), own])

        def on_end(self, ev):
            t0, inner, key, own = stack.pop()
            spent = time.process_time() - t0
            owner = key if own else next((s[2] for s in reversed(stack) if s[3]), None)
            if owner is not None:
                cost[owner] = cost.get(owner, 0.0) + spent - inner
            if own:
                order.append(key)
            if stack:
                stack[-1][1] += spent

    event.register("numba:compile", Listener())
    for _name, run in steps():
        run()
    by_id = {id(d): (name, d) for name, d in dispatchers().items()}
    kernels = []
    for key in order:
        if key[0] not in by_id:
            continue  # an inlined helper's own compile, or not a module-level kernel
        name, d = by_id[key[0]]
        callees = sorted(by_id[id(c)][0] for c in _callees(d) if id(c) in by_id)
        kernels.append({"kernel": name, "args": list(key[1]), "cost": round(cost.get(key, 0.0), 3),
                        "calls": callees})
    Path(out).write_text(json.dumps(kernels))


def _record_uses(step, out):
    """(child of ``record``, filled cache) The kernels and signatures one step (or "all") uses."""
    for _name, run in steps(None if step == "all" else [step]):
        run()
    Path(out).write_text(json.dumps({name: [[str(a) for a in sig] for sig in d.signatures]
                                     for name, d in dispatchers().items() if d.signatures}))


def record(path=PLAN_FILE) -> dict:
    """Rewrite the plan from a real run on an empty cache (run from the source tree)."""
    import numba
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, TREE_GROWTH_CACHE_DIR=os.path.join(tmp, "cache"),
                   PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[2])]
                                              + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        env.pop("NUMBA_CACHE_DIR", None)

        def child(*args):
            subprocess.run([sys.executable, "-m", f"{ROOT}.core.warmup", *args], env=env, check=True)

        child("--record-compile", os.path.join(tmp, "compile.json"))
        kernels = json.loads(Path(tmp, "compile.json").read_text())
        uses = {}
        for step in step_names():
            child("--record-uses", step, os.path.join(tmp, f"{step}.json"))
            uses[step] = json.loads(Path(tmp, f"{step}.json").read_text())
    index = {(k["kernel"], tuple(k["args"])): i for i, k in enumerate(kernels)}
    for n, k in enumerate(kernels):  # (a callee compiled later is another signature of it)
        k["steps"] = [s for s in step_names() if k["args"] in uses[s].get(k["kernel"], [])]
        calls = set(k.pop("calls"))
        k["after"] = sorted(i for (name, _args), i in index.items() if name in calls and i < n)
    for k in reversed(kernels):  # a callee is compiled along with its callers' steps (once
        for j in k["after"]:       # they are cached it is inside their code and never loads alone)
            kernels[j]["steps"] = [s for s in step_names() if s in kernels[j]["steps"] or s in k["steps"]]
    for k in kernels:
        parse = [str(parse_type(a)) for a in k["args"]]
        if parse != k["args"]:
            raise ValueError(f"{k['kernel']}: argument types {k['args']} do not read back ({parse})")
    plan = {"about": "written by `python -m tree_growth.core.warmup --record`: every kernel a grow "
                     "compiles, with its argument types, compile seconds on the machine that recorded it, "
                     "the kernels it calls (indices into this list) and the warm-up steps that use it",
            "numba": numba.__version__, "python": "%d.%d" % sys.version_info[:2],
            "total_cost": round(sum(k["cost"] for k in kernels), 2)}
    lines = ",\n".join("  " + json.dumps(k) for k in kernels)
    head = json.dumps(plan, indent=1)[:-2]
    Path(path).write_text(head + ',\n "kernels": [\n' + lines + "\n ]\n}\n")
    return plan


#: where one worker forks its partners instead of each starting an interpreter of its own: they
#: share one import of numba and the kernel modules and numba's own set-up, 0.6-0.7 CPU s less
#: per worker on a first run that is all compile. Linux only: macOS's system libraries are not
#: safe to fork, Windows has no fork (there each worker is a process of its own, as before).
CAN_FORK = sys.platform.startswith("linux") and hasattr(os, "fork")


def _numba_setup_once() -> None:
    """numba's one-time set-up in this process (its typing and lowering registries, ~0.3 CPU s,
    else paid by the first kernel): a trivial function, never cached."""
    import numba
    numba.njit(lambda x: x + 1)(1)


def _run_worker(folder, first, status_path) -> int:
    status = warm_up(folder, first, status_path)
    print(json.dumps(status), flush=True)
    return 1 if status.get("error") else 0


def _forked_workers(folder, first, status_paths) -> int:
    """One worker per status file: this process and forks of it, made after the shared set-up."""
    _numba_setup_once()
    children = []
    for path in status_paths[1:]:
        try:
            pid = os.fork()
        except OSError:
            break  # no fork now: the workers started do all the work
        if pid == 0:
            code = 1
            try:
                code = _run_worker(folder, first, path)
            finally:
                os._exit(code)  # (never back into the parent's code)
        children.append(pid)
    code = _run_worker(folder, first, status_paths[0])
    for pid in children:
        code = code or int(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) != 0)
    return code


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", help="the work folder the workers share (default: a temporary one)")
    ap.add_argument("--first", help="the step to do first: " + ", ".join(step_names()))
    ap.add_argument("--status", action="append", default=[],
                    help="JSON file rewritten after every item; given N times (Linux: CAN_FORK), N workers: "
                         "this process and N - 1 forks of it")
    ap.add_argument("--nice", type=int, default=0, help="lower this process's priority by N (POSIX)")
    ap.add_argument("--record", action="store_true", help="rewrite kernel_plan.json from a run on an empty cache")
    ap.add_argument("--record-compile", help=argparse.SUPPRESS)
    ap.add_argument("--record-uses", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.record_compile:
        _record_compile(args.record_compile)
        return 0
    if args.record_uses:
        _record_uses(*args.record_uses)
        return 0
    if args.record:
        print(json.dumps(record()))
        return 0
    if args.nice and hasattr(os, "nice"):
        os.nice(args.nice)  # the artist's Blender comes first
    if len(args.status) > 1 and CAN_FORK and args.work:
        return _forked_workers(args.work, args.first, args.status)
    return _run_worker(args.work, args.first, args.status[0] if args.status else None)


if __name__ == "__main__":
    sys.exit(main())
