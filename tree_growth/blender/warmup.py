"""First use without a frozen Blender: compile the kernels in background processes.

numba compiles each kernel the first time it runs (about a minute of CPU for all of ours),
which used to happen inside the first grow with Blender frozen. When the add-on is enabled,
``start()`` launches two workers of ``<package>.core.warmup`` (see BOOTSTRAP) with Blender's
own Python (``sys.executable``), the add-on's sys.path and the same numba cache folder. They
share one work folder and split the kernels between them, the scene's generator first (see
core/warmup.py), so numba writes every kernel to the cache while the artist works. A timer
shows their progress in the status bar. A grow started before its generator is ready asks the
workers to do that generator next (``core.warmup.request``) and waits for it on its worker
thread (``wait_for``; Blender stays responsive, the status bar says "Compiling tree kernels,
first run only… 12/80 - the tree grows when they are ready"), loading each from the cache as
soon as a worker has it.

It runs once per install: a fingerprint of the kernel sources, numba and Python is stored
beside the cache when the warm-up succeeds, and ``start()`` does nothing while it matches.
In background mode (command line, tests) nothing starts unless TREE_GROWTH_WARMUP=1:
there is no UI to keep responsive, and the grow compiles what it needs itself.
"""
from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
from typing import NamedTuple

import bpy

PACKAGE_DIR = pathlib.Path(__file__).resolve().parent.parent
DONE_FILE = "warmup_done.json"
POLL_SECONDS = 0.25

#: the add-on's package as Blender imports it, e.g. "bl_ext.user_default.tree_growth"
PACKAGE = __package__.rsplit(".", 1)[0]

# numba's cache stores some kernels with the name of the module that defined them and imports
# it by that name on load, so the child must import the add-on under Blender's name for it:
# empty parent packages ("bl_ext", "bl_ext.user_default") whose path is the add-on's folder.
BOOTSTRAP = r"""
import runpy, sys, types
name, parent_dir = sys.argv[1], sys.argv[2]
parts = name.split(".")
for i in range(1, len(parts)):
    module = types.ModuleType(".".join(parts[:i]))
    module.__path__ = [parent_dir] if i == len(parts) - 1 else []
    sys.modules[module.__name__] = module
sys.argv = [sys.argv[0]] + sys.argv[3:]
runpy.run_module(name + ".core.warmup", run_name="__main__", alter_sys=True)
"""


class Worker(NamedTuple):
    process: subprocess.Popen
    status_path: pathlib.Path
    log: object  # its stdout + stderr file, or None


_job = {"workers": [], "last": {}}
#: core.warmup.CAN_FORK, known without importing numba (the workers start before it loads)
FORK = sys.platform.startswith("linux") and hasattr(os, "fork")


def cache_dir() -> str:
    if f"{PACKAGE}.core._numba_setup" not in sys.modules and os.environ.get("TREE_GROWTH_CACHE_DIR") \
            and not os.environ.get("NUMBA_CACHE_DIR"):
        # the folder core's _numba_setup picks, known without importing numba: the add-on starts
        # its warm-up before that import (register), so the workers begin 0.3 s sooner
        return os.environ["TREE_GROWTH_CACHE_DIR"]
    from ..core import _numba_setup
    return _numba_setup.CACHE_DIR


def _numba_version() -> str:
    """numba's version without importing numba (the same answer before and after it loads)."""
    from importlib import metadata
    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:  # not installed as a distribution: ask the module
        import numba
        return numba.__version__


def fingerprint() -> str:
    """Changes whenever numba would recompile: other kernel sources, numba, Python or CPU."""
    import platform
    h = hashlib.sha1(f"{_numba_version()} {sys.version} {platform.machine()}".encode())
    for path in sorted((PACKAGE_DIR / "core").rglob("*.py")):
        st = path.stat()
        h.update(f"{path.relative_to(PACKAGE_DIR)} {st.st_size} {st.st_mtime_ns}".encode())
    return h.hexdigest()


def _done_path() -> pathlib.Path:
    return pathlib.Path(cache_dir()) / DONE_FILE


def cache_is_warm() -> bool:
    try:
        return json.loads(_done_path().read_text()).get("fingerprint") == fingerprint()
    except (OSError, ValueError):
        return False


def _python() -> str | None:
    """Blender's own Python binary (inside Blender 4.2+ ``sys.executable`` is it)."""
    exe = sys.executable
    if exe and os.path.isfile(exe) and os.path.basename(exe).lower().startswith("python"):
        return exe
    return None


def _wanted() -> bool:
    if os.environ.get("TREE_GROWTH_WARMUP") == "0":
        return False
    return not bpy.app.background or os.environ.get("TREE_GROWTH_WARMUP") == "1"


def work_dir() -> pathlib.Path:
    """The folder the workers share (claims, done and ready marks, a grow's request)."""
    return pathlib.Path(cache_dir()) / "warmup_work"


def _scene_generator() -> str | None:
    try:
        return bpy.context.scene.tree_growth.generator
    except AttributeError:  # no scene yet (restricted context while add-ons register)
        return None


def start(workers: int | None = None, first: str | None = None) -> bool:
    """Start the background warm-up unless it is not needed or already running. True if started.

    One process per core up to two, sharing the work (core/warmup.py), ``first`` (default: the
    scene's generator) first; they run at a lower priority than Blender."""
    if busy() or not _wanted() or cache_is_warm():
        return False
    _job["last"] = {}
    python = _python()
    if python is None:
        return False  # the first grow compiles in the foreground, as before
    folder = pathlib.Path(cache_dir())
    folder.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(work_dir(), ignore_errors=True)  # an earlier, stopped run's marks
    work_dir().mkdir()
    # Blender's sys.path, so the child finds the numba wheels Blender installed for extensions
    paths = [str(PACKAGE_DIR.parent)] + [p for p in sys.path if p and os.path.isdir(p)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(paths), TREE_GROWTH_CACHE_DIR=str(folder),
               PYTHONNOUSERSITE="1", OPENBLAS_NUM_THREADS="1")  # (no BLAS threads: the fork is single-threaded)
    env.pop("NUMBA_CACHE_DIR", None)
    kwargs = {"creationflags": subprocess.CREATE_NO_WINDOW} if os.name == "nt" else {"start_new_session": True}
    workers = workers or max(1, min(2, os.cpu_count() or 1))
    first = first or _scene_generator() or ""
    status_paths = [folder / f"warmup_status_{i}.json" for i in range(workers)]
    for path in status_paths:
        path.unlink(missing_ok=True)
    # on Linux one process forks the other workers (core.warmup.CAN_FORK: one import, one numba set-up)
    groups = [status_paths] if FORK else [[path] for path in status_paths]
    for i, group in enumerate(groups):
        log = open(folder / f"warmup_{i}.log", "w")
        proc = subprocess.Popen(
            [python, "-c", BOOTSTRAP, PACKAGE, str(PACKAGE_DIR.parent), "--work", str(work_dir()),
             *[arg for path in group for arg in ("--status", str(path))], "--first", first, "--nice", "5"],
            env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, cwd=str(folder), **kwargs)
        _job["workers"] += [Worker(proc, path, log if k == 0 else None) for k, path in enumerate(group)]
    if not bpy.app.timers.is_registered(_poll):
        bpy.app.timers.register(_poll, first_interval=POLL_SECONDS, persistent=True)
    return True


def _read(path) -> dict:
    try:
        return json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError):
        return {}  # not written yet


def status() -> dict:
    """All workers' last status together: done/total (items: kernels and the steps' tiny
    grows), the items running, per ready step the seconds it took, ``finished`` when every
    worker is, ``error`` if one failed; {} before any started."""
    parts = [_read(w.status_path) for w in _job["workers"]]
    if not parts:
        return dict(_job["last"])  # the finished run's, or {}
    merged = {"done": 0, "total": 0, "running": [], "seconds": {}, "cpu_seconds": 0.0, "finished": True}
    for part in parts:
        merged["done"] = max(merged["done"], part.get("done", 0))  # each counts the shared marks
        merged["total"] = max(merged["total"], part.get("total", 0))
        for step, seconds in part.get("seconds", {}).items():
            merged["seconds"][step] = min(seconds, merged["seconds"].get(step, seconds))
        merged["cpu_seconds"] += part.get("cpu_total", 0.0)
        merged["finished"] &= bool(part.get("finished"))
        if part.get("item") and not part.get("finished"):
            merged["running"].append(part["item"])
        if part.get("error"):
            merged["error"] = part["error"]
    return merged


def busy() -> bool:
    return any(w.process.poll() is None for w in _job["workers"])


def ready_for(step: str | None) -> bool:
    """The kernels of ``step`` (a generator's name, "drag"; None: all) are in the cache."""
    from ..core.warmup import is_ready
    return not busy() or (step is not None and is_ready(work_dir(), step))


def message() -> str:
    s = status()
    return f"Compiling tree kernels, first run only… {s.get('done', 0)}/{s.get('total') or '?'}"


def _finish() -> None:
    """Every worker has exited: remember success, report a failure, clear the status bar."""
    s = _job["last"] = status()
    if all(w.process.returncode == 0 for w in _job["workers"]) and s.get("finished") and not s.get("error"):
        _done_path().write_text(json.dumps({"fingerprint": fingerprint(), "seconds": s.get("seconds", {})}))
    else:
        codes = [w.process.returncode for w in _job["workers"]]
        print(f"tree_growth: kernel warm-up failed ({s.get('error') or f'exit codes {codes}'}); "
              f"the first grow compiles instead. Logs: {pathlib.Path(cache_dir())}/warmup_*.log")
    _close()
    _set_status_bar(None)


def _close() -> None:
    for w in _job["workers"]:
        if w.log:
            w.log.close()
    _job["workers"] = []


def _poll():
    if busy():
        _set_status_bar(message())
        return POLL_SECONDS
    if _job["workers"]:
        _finish()
    return None  # stop the timer


def _set_status_bar(text) -> None:
    wm = getattr(bpy.context, "window_manager", None)
    for window in (wm.windows if wm else ()):
        workspace = window.workspace
        if workspace is not None:
            workspace.status_text_set(text)


def wait_until_ready(timeout: float | None = None, tick=None) -> float:
    """Block until the warm-up is done (for scripts and redo); ``tick()`` every poll. Seconds waited."""
    start_t = time.monotonic()
    while busy() and (timeout is None or time.monotonic() - start_t < timeout):
        if tick:
            tick()
        time.sleep(0.05)
    if _job["workers"] and not busy():
        _finish()
    return time.monotonic() - start_t


def _terminate(process) -> None:
    """End a worker and the workers it forked (its own session: start())."""
    if os.name == "posix":
        try:
            os.killpg(process.pid, signal.SIGTERM)
            return
        except (ProcessLookupError, PermissionError):
            pass
    process.terminate()


def stop() -> None:
    """On unregister: end the workers (they only fill a cache; the next start compiles the rest)."""
    for w in _job["workers"]:
        if w.process.poll() is None:
            _terminate(w.process)
            try:
                w.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                w.process.kill()
    _close()
    if bpy.app.timers.is_registered(_poll):
        bpy.app.timers.unregister(_poll)
    _set_status_bar(None)


def waiter(step: str | None, cancelled=lambda: False):
    """On a grow's worker thread: ask the workers to do ``step`` next and return its
    ``wait(stage)`` for ``core.warmup.grow_when_ready``: it returns once the kernels of that
    grow stage are cached, so the grow loads them instead of compiling them a second time
    beside the warm-up, and meanwhile loads the ones already done (``Preload``). Esc
    (``cancelled()``) ends the wait with GrowCancelled; nothing compiles after it."""
    from ..core.errors import GrowCancelled
    from ..core.warmup import BUILD, Preload, request
    preload = None
    if step is not None and not ready_for(step):
        request(work_dir(), step)
        preload = Preload(work_dir(), step)

    def wait(stage=BUILD):
        while not ready_for(step) and not (stage < BUILD and preload is not None and preload.stage_ready(stage)):
            if cancelled():
                raise GrowCancelled("the grow was cancelled")
            if preload is None or not preload.step():
                time.sleep(0.02)  # (a file's existence: cheap; the grow goes on within 20 ms)
        if cancelled():
            raise GrowCancelled("the grow was cancelled")
        if stage >= BUILD and preload is not None:
            while preload.step():  # the last few, so Blender's thread (the tree object) loads none
                pass
    return wait


def wait_for(step: str | None, cancelled=lambda: False) -> None:
    """Wait (on a worker thread) until ``step``'s kernels are all cached, or ``cancelled()``."""
    from ..core.errors import GrowCancelled
    try:
        waiter(step, cancelled)()
    except GrowCancelled:
        pass


def voxels_first() -> bool:
    """True when a grow should voxelize on its worker thread: the warm-up still runs, and the
    voxelize kernels may not be cached yet (Blender's own thread must not compile them)."""
    return busy()


def not_ready(step: str, what: str = "these kernels") -> str | None:
    """None when ``step``'s kernels are in the cache (or no warm-up runs). Otherwise ask the
    workers to do them next and return the status line to show instead of compiling them in
    Blender's process (the drag tool, a modal operator, cannot wait on a thread)."""
    if ready_for(step):
        return None
    from ..core.warmup import request
    request(work_dir(), step)
    return f"{message()} - {what} come next; try again in a moment"


def grow_status(fraction: float, step: str | None) -> str:
    """The status bar line of a running grow: why it waits, or how far it is."""
    if not ready_for(step):
        return message() + " - the tree grows when they are ready (Esc to cancel)"
    return f"Growing tree… {100 * fraction:.0f} % (Esc to cancel)"
