"""The background kernel warm-up: when it starts, what a waiting grow sees, what it leaves behind.

The real compile of every generator in a real install (and that the installed add-on's grow
then compiles nothing) is tested in test_extension_install.py; these drive the Blender side
with a stand-in child so they run in seconds."""
import json
import os
import subprocess
import sys
import threading
import time

import bpy
import pytest

import tree_growth.core  # noqa: F401  (loaded, as in Blender once the sidebar is: the stand-in children are quick)
from support import ROOT
from tree_growth.blender import warmup


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setattr(warmup, "cache_dir", lambda: str(tmp_path))
    yield tmp_path
    warmup.stop()
    warmup._job["last"] = {}


def fake_child(cache, monkeypatch, script):
    """Run ``script`` in place of the warm-up child, with the job wired as start() wires it:
    its arguments are its status file and the shared work folder."""
    status = cache / f"warmup_status_{len(warmup._job['workers'])}.json"
    warmup.work_dir().mkdir(exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", script, str(status), str(warmup.work_dir())])
    warmup._job["workers"].append(warmup.Worker(proc, status, None))
    return proc


def test_nothing_starts_in_background_mode_unless_asked(cache, monkeypatch):
    monkeypatch.delenv("TREE_GROWTH_WARMUP", raising=False)
    assert bpy.app.background and not warmup.start() and not warmup.busy()
    monkeypatch.setenv("TREE_GROWTH_WARMUP", "0")
    assert not warmup.start()


def test_a_warm_cache_is_not_warmed_again_until_the_sources_change(cache, monkeypatch):
    monkeypatch.setenv("TREE_GROWTH_WARMUP", "1")
    (cache / warmup.DONE_FILE).write_text(json.dumps({"fingerprint": warmup.fingerprint()}))
    assert warmup.cache_is_warm() and not warmup.start()
    (cache / warmup.DONE_FILE).write_text(json.dumps({"fingerprint": "an older install"}))
    assert not warmup.cache_is_warm()


STEPS = r"""
import json, os, sys, time
path, work = sys.argv[1], sys.argv[2]
def write(seconds, finished=False):
    json.dump({"done": len(seconds), "total": 2, "item": None, "finished": finished, "seconds": seconds},
              open(path + ".tmp", "w"))
    os.replace(path + ".tmp", path)
    for step in seconds:
        open(os.path.join(work, "ready_" + step), "w").close()
write({})
time.sleep(0.5)
write({"space_colonization": 0.5})
time.sleep(0.5)
write({"space_colonization": 0.5, "fractal": 0.5}, finished=True)
"""


def test_a_grow_waits_only_for_its_own_generator_and_the_finish_is_recorded(cache, monkeypatch):
    proc = fake_child(cache, monkeypatch, STEPS)
    assert warmup.busy() and not warmup.ready_for("space_colonization") and not warmup.ready_for(None)
    while not warmup.ready_for("space_colonization"):
        assert proc.poll() is None or warmup.status().get("finished")
    assert "space_colonization" in warmup.status()["seconds"]
    assert warmup.busy() or warmup.status()["finished"]
    ticks = []
    warmup.wait_until_ready(timeout=30, tick=lambda: ticks.append(warmup.message()))
    assert not warmup.busy() and warmup.ready_for("fractal") and warmup.ready_for(None)
    assert any("Compiling tree kernels, first run only" in t for t in ticks)
    assert warmup.cache_is_warm()  # success is remembered for the next start


def test_a_failed_warm_up_is_not_remembered(cache, monkeypatch):
    fake_child(cache, monkeypatch, "import sys; sys.exit(3)")
    warmup.wait_until_ready(timeout=30)
    assert not warmup.busy() and not warmup.cache_is_warm()


def test_a_waiting_grow_thread_wakes_for_its_generator_or_when_cancelled(cache, monkeypatch):
    import threading
    fake_child(cache, monkeypatch, STEPS)
    assert "Compiling tree kernels" in warmup.grow_status(0.0, "fractal")
    cancel = threading.Event()
    waiter = threading.Thread(target=warmup.wait_for, args=("particle_flow", cancel.is_set))
    waiter.start()
    while not warmup.ready_for("space_colonization"):  # (not wait_for: it would ask for space colonization)
        time.sleep(0.05)
    assert warmup.ready_for("space_colonization")
    cancel.set()  # particle flow is never in this child's steps: only Esc ends that wait early
    waiter.join(5)
    assert not waiter.is_alive()
    # the waiting grow asked the workers for its generator first
    assert json.loads((warmup.work_dir() / "request.json").read_text()) == {"first": "particle_flow"}
    warmup.wait_until_ready(timeout=30)
    assert warmup.grow_status(0.5, "particle_flow") == "Growing tree… 50 % (Esc to cancel)"


@pytest.mark.usefixtures("gpu_context")
def test_the_warm_up_plan_holds_every_kernel_a_first_drag_calls(monkeypatch):
    # a real drag on a real grown tree object (capture, transforms, the solver's torque and
    # thesis paths, a mode switch), every kernel call from Python recorded with its argument
    # types: all of them must be in the plan's "drag" step, so the warm-up compiles them before
    # the first drag instead of Blender freezing for it
    from numba import typeof
    from numba.core.registry import CPUDispatcher
    from support import grown_tree
    from tree_growth.blender import drag_draw, tree_object
    from tree_growth.blender.drag_logic import DragSettings
    from tree_growth.core import forces, skinning
    from tree_growth.core import warmup as plan
    from tree_growth.ui.drag import TreeDragTool

    calls = set()

    def recording(name, kernel):
        def call(*args):
            calls.add((name, tuple(str(typeof(a)) for a in args)))
            return kernel(*args)
        return call

    for module, prefix in ((skinning, "core.skinning"), (forces, "core.forces"), (drag_draw, None)):
        for attr, value in list(vars(module).items()):
            # (the kernels Python calls; an inline helper stays: kernels compiled meanwhile use it)
            if isinstance(value, CPUDispatcher) and value.targetoptions.get("inline", "never") == "never":
                home = prefix or value.py_func.__module__.split(".", 1)[1]
                monkeypatch.setattr(module, attr, recording(f"{home}.{value.__name__}", value))

    class Host:
        def view(self):
            from tree_growth.blender.picking import ViewProjection
            return ViewProjection.look_at(eye=(0, -12, 2), target=(0, 0, 2), fov=0.6, width=64, height=64)

        def __getattr__(self, name):
            return lambda *args: None

    obj = tree_object.build_tree_object(grown_tree(), name="Tree")
    bpy.context.view_layer.objects.active = obj
    bpy.context.view_layer.update()
    tool = TreeDragTool(obj, Host(), DragSettings())
    tool._capture()
    assert tool.skinned is not None  # the GPU path, as in Blender
    solver = tool.solver
    solver.apply_force(len(solver.parents) - 1, [0.2, 0.0, 0.0])
    for propagation in ("torque", "thesis"):
        solver.propagation = propagation
        tool.skinned.update(solver.step(1.0 / 60.0))
    solver.set_mode("physical")
    tool.skinned.update(solver.step(1.0 / 60.0))
    names = {name for name, _ in calls}
    assert {"core.skinning.mesh_arrays", "core.skinning._walk_segments", "core.skinning.node_transforms",
            "core.forces._moments", "core.forces._integrate", "core.forces._convert_deflections"} <= names
    planned = {(k["kernel"], tuple(k["args"])) for k in plan.load_plan() if "drag" in k["steps"]}
    missing = sorted(calls - planned)
    assert not missing, f"a first drag would compile these in Blender's process: {missing}; " \
        f"add them to core/warmup.py's drag step and run `python -m tree_growth.core.warmup --record`"


def test_the_drag_tool_asks_for_its_kernels_instead_of_compiling_them_during_the_warm_up(cache, monkeypatch):
    proc = fake_child(cache, monkeypatch, "import time; time.sleep(60)")  # busy, drag not ready
    try:
        text = warmup.not_ready("drag", "the drag tool's kernels")
        assert text and "drag tool" in text and "Compiling tree kernels" in text
        assert json.loads((warmup.work_dir() / "request.json").read_text()) == {"first": "drag"}
        (warmup.work_dir() / "ready_drag").write_text("1")  # the workers did it
        assert warmup.not_ready("drag") is None
    finally:
        proc.kill()
    proc.wait()
    assert warmup.not_ready("fractal") is None  # no warm-up running: nothing to wait for


def test_a_waiting_grow_voxelizes_once_those_kernels_are_in_and_esc_ends_any_wait(cache, monkeypatch):
    from tree_growth.core import warmup as plan
    from tree_growth.core.errors import GrowCancelled
    loaded = []
    monkeypatch.setattr(plan, "compile_kernel", lambda name, args: loaded.append(name))  # nothing compiles
    proc = fake_child(cache, monkeypatch, "import time; time.sleep(60)")  # busy, nothing ready
    try:
        assert warmup.voxels_first()  # Blender's own thread must not voxelize (compile) now
        kernels = plan.load_plan()
        for i, k in enumerate(kernels):  # the workers finished particle flow's voxelize kernels
            if "particle_flow" in k["steps"] and plan.stage_of(k["kernel"]) == plan.VOXELIZE:
                (warmup.work_dir() / f"{i}.done").write_text("1 1")
        cancel = threading.Event()
        wait = warmup.waiter("particle_flow", cancel.is_set)
        wait(plan.VOXELIZE)  # returns: the crown can be voxelized on the grow's thread now
        assert all(plan.stage_of(name) == plan.VOXELIZE for name in loaded)
        waiter = threading.Thread(target=lambda: errors.append(_raises(wait, plan.GROW)))
        errors = []
        waiter.start()
        waiter.join(0.3)
        assert waiter.is_alive()  # the generator's kernels are not in: it waits
        cancel.set()
        waiter.join(5)
        assert errors == [GrowCancelled]  # Esc: the grow stops here, compiling nothing
    finally:
        proc.kill()
    proc.wait()
    assert not warmup.voxels_first()


def _raises(fn, *args):
    try:
        fn(*args)
    except Exception as exc:  # noqa: BLE001
        return type(exc)
    return None


def test_the_warm_up_starts_before_numba_loads_and_finds_the_same_cache_folder(tmp_path):
    # register() starts the workers first: where the cache is and the fingerprint must be known
    # without importing numba and the kernels, and agree with what core says once they are loaded
    code = ("import sys, bpy; from tree_growth.blender import warmup; folder = warmup.cache_dir(); "
            "first = warmup.fingerprint(); light = 'numba' not in sys.modules; "
            "from tree_growth.core import _numba_setup; "
            "assert folder == _numba_setup.CACHE_DIR == warmup.cache_dir(), (folder, _numba_setup.CACHE_DIR); "
            "assert warmup.fingerprint() == first; print(light)")
    env = dict(os.environ, TREE_GROWTH_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "True"


def test_on_linux_one_worker_process_forks_the_other(cache, monkeypatch):
    started, real_popen = [], subprocess.Popen

    def popen(args, **kwargs):  # a stand-in worker that only sleeps, in its own session as start() asks
        started.append(args)
        assert kwargs["env"]["OPENBLAS_NUM_THREADS"] == "1"  # no BLAS threads in a process that forks
        return real_popen([sys.executable, "-c", "import time; time.sleep(30)"],
                                start_new_session=kwargs.get("start_new_session", False))
    monkeypatch.setattr(warmup.subprocess, "Popen", popen)
    monkeypatch.setenv("TREE_GROWTH_WARMUP", "1")
    from tree_growth.core import warmup as plan
    assert warmup.FORK == plan.CAN_FORK
    assert warmup.start(workers=2)
    statuses = [[a for a, b in zip(args, args[1:]) if b.endswith(".json")] for args in started]
    assert len(warmup._job["workers"]) == 2 and warmup.busy()
    if warmup.FORK:  # one process with both status files; it forks the second worker itself
        assert len(started) == 1 and statuses[0] == ["--status", "--status"]
        assert warmup._job["workers"][0].process is warmup._job["workers"][1].process
    else:
        assert len(started) == 2 and all(s == ["--status"] for s in statuses)
    process = warmup._job["workers"][0].process
    warmup.stop()  # ends the worker (and what it forked: its whole session)
    assert process.wait(5) is not None and not warmup.busy()


def test_a_grow_job_given_the_mesh_voxelizes_on_its_thread_and_esc_while_it_waits_cancels(cache, monkeypatch):
    # the grow operator's first-run path: the warm-up is busy, so the job gets the mesh, not a volume
    import numpy as np
    from tree_growth.core.errors import GrowCancelled
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    from tree_growth.core.warmup import _tiny_crown
    from tree_growth.ui.growing import GrowJob
    request = GrowRequest.build(generator="space_colonization", voxels={"resolution": 64})
    mesh = _tiny_crown()
    job = GrowJob(request, mesh=mesh).start()  # no warm-up running: nothing to wait for
    assert job.wait(120) and job.error is None, job.error_text
    skeleton, _info, _volume = job.result
    assert "voxelize" in job.timings.seconds  # voxelized on the job's thread
    assert np.array_equal(skeleton.positions, grow_request(request, mesh=mesh)[0].positions)
    proc = fake_child(cache, monkeypatch, "import time; time.sleep(60)")  # busy: nothing is ready
    try:
        job = GrowJob(request, mesh=mesh).start()
        assert not job.wait(0.3)  # waiting for the voxelize kernels
        job.cancel()
        assert job.wait(5) and isinstance(job.error, GrowCancelled) and "voxelize" not in job.timings.seconds
    finally:
        proc.kill()
    proc.wait()
