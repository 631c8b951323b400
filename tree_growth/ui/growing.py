"""What the sidebar does to the scene: grow, regrow in place, live updates, the look of a tree.

Everything a user can get wrong ends in ``TreeGrowthError`` before the scene is touched;
the operators turn it into a one-line report. ``GrowJob`` runs the heavy, bpy-free middle
of a grow on a worker thread so a modal operator can show progress and take Esc.
"""
from __future__ import annotations

import threading
import time
import traceback

import bpy

from ..blender import geometry_nodes, tree_object, warmup
from ..blender.grow import build_tree, check_crown_object, read_crown
from ..core.errors import GrowCancelled, TreeGrowthError
from ..core.look import with_auto_leaves
from ..core.pipeline import Timings, crown_volume, grow_request, over_budget, stage_progress
from ..core.warmup import VOXELIZE, grow_when_ready
from ..core.settings import GrowRequest, section_settings
from .settings_io import quiet, read_request, write_request


# -- which settings, which crown -------------------------------------------------------------
def source_settings(context):
    """(settings group, tree or None): the active tree's own settings, else the scene's."""
    obj = context.active_object
    if tree_object.is_tree(obj):
        return obj.tree_growth, obj
    return context.scene.tree_growth, None


def _info(tree) -> dict:
    try:
        info = tree_object.tree_info(tree)
    except (ValueError, TypeError, KeyError) as exc:  # json.JSONDecodeError is a ValueError
        raise TreeGrowthError(f"the settings stored on '{tree.name}' are damaged ({exc}): grow a new tree") from None
    if not isinstance(info, dict):
        raise TreeGrowthError(f"the settings stored on '{tree.name}' are damaged (not a mapping): grow a new tree")
    return info


def stored_request(tree) -> GrowRequest:
    """The settings ``tree`` was grown with: its own settings group, or (a tree built by a
    script, or by an older version) what its info records."""
    if tree.tree_growth.grown:
        try:
            return read_request(tree.tree_growth)
        except TreeGrowthError as exc:
            raise TreeGrowthError(f"'{tree.name}': {exc}") from None
    info = _info(tree)
    data = info.get("request")
    if data is None:  # an older tree: generator, seed and parameters only
        data = {key: info[key] for key in ("generator", "seed", "params") if key in info}
    try:
        return GrowRequest.from_dict(data)
    except TreeGrowthError as exc:
        raise TreeGrowthError(f"the settings stored on '{tree.name}' are damaged: {exc}") from None


def crown_for(context, settings, request: GrowRequest, tree=None):
    """The crown mesh object for a mesh crown (None for a mesh-free one)."""
    if request.crown.shape != "mesh":
        return None
    crown = settings.crown_object
    if crown is None and tree is not None:
        name = _info(tree).get("source") or ""
        crown = bpy.data.objects.get(name) if isinstance(name, str) else None
        if crown is None:
            raise TreeGrowthError(f"the crown mesh of '{tree.name}' is gone: pick one under Crown, "
                                  f"or a mesh-free crown shape")
    if crown is None:
        crown = context.active_object
    check_crown_object(crown)
    return crown


# -- growing into the scene ------------------------------------------------------------------
def _remove_object(obj):
    data = obj.data
    bpy.data.objects.remove(obj)
    if data is not None and data.users == 0:
        for store in (bpy.data.meshes, bpy.data.hair_curves, bpy.data.curves):
            if store.get(data.name) == data:
                store.remove(data)
                return


def finish_tree(context, obj, request: GrowRequest, crown, replaced=None):
    """After a grow: the new tree takes the replaced one's place, keeps its settings and is selected."""
    if replaced is not None and replaced != obj:  # no in-place replace: the new object takes its place
        name, matrix = replaced.name, replaced.matrix_world.copy()
        _remove_object(replaced)
        obj.name, obj.matrix_world = name, matrix
    settings = obj.tree_growth
    write_request(settings, request)
    with quiet():
        settings.crown_object = crown
        settings.grown = True
    if crown is not None and request.options.hide_crown:
        crown.hide_set(True)
    for other in context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj


def summary(info, request: GrowRequest) -> str:
    seconds = sum(info["seconds"].values())
    return (f"Grew {info['nodes']:,} nodes with {request.generator.replace('_', ' ')} "
            f"(seed {request.seed}) in {seconds:.2f} s")


def grow_in_scene(context, request: GrowRequest, crown=None, replace=None, progress=None, budget=True):
    """Grow ``request`` into ``crown`` (None: mesh-free) now; returns (tree object, one-line summary).
    ``budget=False``: the user agreed to grow past the memory budget."""
    timings = Timings()
    mesh = timings.run("read mesh", read_crown, request, crown)
    skeleton, info, _volume = grow_request(request, mesh=mesh, timings=timings, progress=progress,
                                           budget=budget)
    obj = complete(context, skeleton, info, request, crown, replace, timings)
    return obj, summary(info, request)


def grow_pending(context, pending):
    """Grow the waiting grow now, past the memory budget (the user said yes), on its kept voxels."""
    skeleton, info, _volume = grow_request(pending.request, timings=pending.timings, volume=pending.volume,
                                           budget=False)
    obj = complete(context, skeleton, info, pending.request, pending.crown, pending.replace, pending.timings)
    return obj, summary(info, pending.request)


def complete(context, skeleton, info, request, crown, replace, timings):
    """The bpy half of a grow, once the skeleton is there."""
    info["source"] = crown.name if crown is not None else ""
    obj = timings.run("build object", build_tree, skeleton, info, request, crown, None, None, replace)
    info["seconds"] = timings.seconds
    tree_object.store_info(obj, info)
    return finish_tree(context, obj, request, crown, replaced=replace)


class GrowJob:
    """The bpy-free middle of a grow on a worker thread: ``fraction`` for a progress bar,
    ``cancel()`` stops it at the generator's next progress report. With ``ask`` a crown whose
    grow would pass the memory budget ends the job after voxelizing, with ``question`` =
    (estimate, limit) and ``volume`` kept, so Blender's thread can ask before the growth."""

    def __init__(self, request: GrowRequest, mesh=None, volume=None, budget=True, ask=False, timings=None):
        self.request, self.mesh, self.volume, self.budget = request, mesh, volume, budget
        self.ask = ask  # stop after voxelizing when the grow would pass the memory budget
        self.fraction = 0.0
        self.timings = timings if timings is not None else Timings()
        self.result = self.error = self.question = None
        self.error_text = ""
        self._cancelled = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tree_growth grow", daemon=True)

    def _progress(self, fraction):
        self.fraction = float(fraction)
        if self._cancelled.is_set():
            raise GrowCancelled("the grow was cancelled")

    def _run(self):
        try:
            # first run: the kernels are compiling; each stage goes on as soon as its own are in
            wait = warmup.waiter(self.request.generator, self._cancelled.is_set)
            if self.ask and self.volume is None:
                self.volume = self._voxelize(wait)
                self.question = over_budget(self.request, self.volume)
                if self.question is not None:
                    return  # (estimate, limit): Blender's thread asks before anything grows
            self.result = grow_when_ready(self.request, self.mesh, wait, timings=self.timings,
                                          progress=self._progress, volume=self.volume, budget=self.budget)
        except BaseException as exc:  # noqa: BLE001  (handed to the main thread, which tells the user)
            self.error = exc
            self.error_text = traceback.format_exc()

    def _voxelize(self, wait):
        # as grow_when_ready's own first stage (the first tenth of the bar, Esc heard per slab)
        wait(VOXELIZE)
        return crown_volume(self.request, self.mesh, self.timings, stage_progress(self._progress, 0.0, 0.1))

    def start(self):
        self._thread.start()
        return self

    def cancel(self):
        self._cancelled.set()

    @property
    def cancelled(self):
        return self._cancelled.is_set()

    def done(self) -> bool:
        return not self._thread.is_alive()

    def wait(self, timeout=None):
        self._thread.join(timeout)
        return self.done()


# -- a grow waiting for the user's "Grow Anyway" ----------------------------------------------
class PendingGrow:
    """A grow stopped before its growth because it may not fit in memory: the voxelized crown
    is kept so a yes grows at once (a crown at detail 512 takes seconds to voxelize)."""

    def __init__(self, job: GrowJob, crown, replace):
        self.request, self.volume, self.timings = job.request, job.volume, job.timings
        self.crown, self.replace = crown, replace
        self.estimate, self.limit = job.question
        self.asked_at = time.monotonic()

    def stale(self) -> bool:
        return time.monotonic() - self.asked_at > QUESTION_SECONDS

    def message(self) -> str:
        return f"{self.estimate.describe()}; this machine can spare about {self.limit / 2**30:.1f} GiB"

    def check_still_there(self):
        """The crown and the tree to replace may have been deleted while the question waited."""
        for obj in (self.crown, self.replace):
            try:
                _ = obj is None or obj.name
            except ReferenceError:
                raise TreeGrowthError("the crown or the tree changed while the question waited: grow again") \
                    from None


_pending: PendingGrow | None = None
#: how long the memory question's answer is waited for. Its popup closes as soon as the pointer
#: leaves it, and Blender says nothing when it does, so a question closed unanswered would keep its
#: voxels (hundreds of MB at detail 512) until the next grow; after this it can no longer be
#: answered and they are freed. A popup is read and answered in seconds.
QUESTION_SECONDS = 60.0


def hold_pending(pending: PendingGrow | None) -> None:
    """Keep (or with None, drop) the one grow waiting for an answer; a newer one replaces it. A
    timer drops it once it is stale (``QUESTION_SECONDS``)."""
    global _pending
    _pending = pending
    if pending is not None and not bpy.app.timers.is_registered(drop_stale_question):
        bpy.app.timers.register(drop_stale_question, first_interval=QUESTION_SECONDS, persistent=True)


def drop_stale_question():
    """bpy.app.timers: forget a question nobody answered in time, freeing its voxels; returns
    the seconds until the waiting one goes stale, or None (the timer ends) when none waits."""
    global _pending
    if _pending is None:
        return None
    if not _pending.stale():
        return max(_pending.asked_at + QUESTION_SECONDS - time.monotonic(), 0.1)
    _pending = None
    return None


def take_pending() -> PendingGrow:
    """The waiting grow, no longer waiting (its voxels are freed once it is done)."""
    global _pending
    pending, _pending = _pending, None
    if pending is None or pending.stale():
        raise TreeGrowthError("no grow is waiting for an answer (a question left unanswered for a "
                              "minute is dropped): grow the tree again")
    pending.check_still_there()
    return pending


def forget_pending() -> None:
    """On unregister: no question outlives the add-on, and no timer calls into its unloaded code."""
    hold_pending(None)
    if bpy.app.timers.is_registered(drop_stale_question):
        bpy.app.timers.unregister(drop_stale_question)


# -- a tree's look and live regrow ---------------------------------------------------------
def _look_values(obj) -> dict:
    """The tree's sidebar look, with automatic leaves worked out for the crown it was grown in."""
    look = obj.tree_growth.look
    values = {s.name: getattr(look, s.name) for s in section_settings("look")}
    return with_auto_leaves(values, tree_object.tree_info(obj).get("crown_extent"))


def check_bark_modifier(obj):
    if obj.modifiers.get(geometry_nodes.MODIFIER_NAME) is None:
        raise TreeGrowthError(f"'{obj.name}' has lost its bark modifier ('{geometry_nodes.MODIFIER_NAME}'): "
                              f"Regrow the tree to rebuild it")


def set_look(obj, values: dict):
    check_bark_modifier(obj)
    if hasattr(geometry_nodes, "set_look"):
        geometry_nodes.set_look(obj, **values)
    else:
        geometry_nodes.set_tube_inputs(obj, **values)


def apply_look(owner) -> None:
    """A tree's look setting changed: update its bark modifier in place (no regrow)."""
    if not isinstance(owner, bpy.types.Object) or not tree_object.is_tree(owner):
        return
    try:
        set_look(owner, _look_values(owner))
        _live_problem(None)
    except TreeGrowthError as exc:
        _live_problem(str(exc))


def _live_problem(message):
    """Live changes cannot report like an operator: the sidebar shows the last problem instead."""
    ui = getattr(bpy.context.scene, "tree_growth_ui", None)
    if ui is not None:
        ui.live_error = message or ""
    if message:
        print(f"tree_growth: {message}")


_live_busy = False


def live_regrow(context, owner) -> None:
    """With Live on, a changed setting of a tree regrows that tree in place with its own settings."""
    global _live_busy
    ui = context.scene.tree_growth_ui
    if _live_busy or not ui.live or not isinstance(owner, bpy.types.Object) or not tree_object.is_tree(owner) \
            or context.mode != "OBJECT":
        return
    _live_busy = True
    try:
        request = read_request(owner.tree_growth)
        crown = crown_for(context, owner.tree_growth, request, owner)
        grow_in_scene(context, request, crown, replace=owner)
        _live_problem(None)
    except TreeGrowthError as exc:  # e.g. a crown too small for the voxels while a slider moves: keep the tree
        _live_problem(f"Live regrow skipped: {exc}")
    except Exception as exc:  # noqa: BLE001  (a bug: say so, and leave the traceback in the console)
        traceback.print_exc()
        _live_problem(f"Live regrow failed with an internal error (a bug, see the console): {exc!r}")
    finally:
        _live_busy = False


def live_paused():
    """``with live_paused():`` settings touched by an operator do not start a live regrow of their own."""
    class _Pause:
        def __enter__(self):
            global _live_busy
            self.before, _live_busy = _live_busy, True

        def __exit__(self, *exc):
            global _live_busy
            _live_busy = self.before
    return _Pause()


def info_line(obj) -> str:
    try:
        info = tree_object.tree_info(obj)
    except (ValueError, TypeError, KeyError):
        return "settings damaged"
    if not isinstance(info, dict):
        return "settings damaged"
    return f"{info.get('nodes', 0):,} nodes · {str(info.get('generator', '?')).replace('_', ' ')} · " \
           f"seed {info.get('seed', '?')}"
