"""The background warm-up's plan and how its workers share it (core/warmup.py).

The scheduling tests claim items in a shared folder without compiling anything; the plan
tests check kernel_plan.json against the kernels a grow really calls. The real two-worker
warm-up into an installed add-on is tested in tests/blender/test_extension_install.py."""
import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest
from numba import typeof, types

from support import ROOT
from tree_growth.core import warmup

ALL = ["space_colonization", "fractal", "particle_flow", "drag", "thesis"]


def test_argument_types_read_back_from_their_text():
    readonly = np.zeros(3)
    readonly.setflags(write=False)
    for value in [readonly, np.zeros((2, 2))[:, :1], np.zeros((2, 2)).T, np.zeros((2, 2, 2), np.float32),
                  np.zeros(2, np.bool_), (1.0, 2.0, 3.0), (1, 2.0, True), np.int32(3), 4, 1.5, True]:
        assert warmup.parse_type(str(typeof(value))) == typeof(value)
    assert warmup.parse_type("Literal[int](-1)") == types.literal(-1)
    assert warmup.parse_type("Tuple(array(int64, 1d, C), UniTuple(float64 x 2))") == \
        types.Tuple([types.int64[::1], types.UniTuple(types.float64, 2)])
    with pytest.raises(ValueError):
        warmup.parse_type("unicode_type")  # a type no kernel of ours takes: refused, not guessed


def test_the_plan_lists_real_kernels_callees_first_with_types_that_read_back():
    kernels = warmup.load_plan()
    assert len(kernels) > 30
    found = warmup.dispatchers()
    for i, k in enumerate(kernels):
        assert k["kernel"] in found, f"{k['kernel']} is gone: run `python -m tree_growth.core.warmup --record`"
        assert [str(warmup.parse_type(a)) for a in k["args"]] == k["args"]
        assert all(j < i for j in k["after"])  # a callee is compiled before its callers
        assert set(k["steps"]) <= set(ALL) and k["steps"]
        for j in k["after"]:  # whatever needs the caller needs its callees
            assert set(k["steps"]) <= set(kernels[j]["steps"])
    for step in ALL:
        assert any(step in k["steps"] for k in kernels)


def test_the_plan_holds_every_kernel_and_signature_a_grow_uses(tmp_path):
    # a fresh interpreter on the suite's cache runs every step and lists what it loaded or compiled
    out = tmp_path / "uses.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "tree_growth.core.warmup", "--record-uses", "all", str(out)],
                   env=env, check=True, timeout=900, cwd=ROOT)
    planned = {(k["kernel"], tuple(k["args"])) for k in warmup.load_plan()}
    used = {(name, tuple(sig)) for name, sigs in json.loads(out.read_text()).items() for sig in sigs}
    missing = used - planned
    assert used and not missing, f"kernels the warm-up plan misses (a first tree would wait for their " \
        f"compile): {sorted(missing)}; run `python -m tree_growth.core.warmup --record`"


_DEFAULT_TREES = r"""
import json, sys
import numpy as np
from tree_growth.core import warmup
from tree_growth.core.chains import chain_attributes, chain_layout
from tree_growth.core.pipeline import grow_request
from tree_growth.core.settings import GrowRequest
# a UV sphere 4 m across, 3 m up, at the default detail: the crown bench_startup.py times (larger
# than the warm-up's octahedron, so rules such as the fractal's pockets run on it)
u, v = np.meshgrid(np.linspace(0, np.pi, 17)[1:-1], np.linspace(0, 2 * np.pi, 33)[:-1], indexing="ij")
ring = np.column_stack([np.sin(u).ravel() * np.cos(v).ravel(), np.sin(u).ravel() * np.sin(v).ravel(), np.cos(u).ravel()])
verts = np.vstack([ring, [[0, 0, 1], [0, 0, -1]]]) * 2 + [0, 0, 5]
R, C = u.shape
at = lambda i, j: i * C + j % C
tris = [[at(i, j), at(i + 1, j), at(i + 1, j + 1)] for i in range(R - 1) for j in range(C)]
tris += [[at(i, j), at(i + 1, j + 1), at(i, j + 1)] for i in range(R - 1) for j in range(C)]
tris += [[len(ring), at(0, j + 1), at(0, j)] for j in range(C)] + [[len(ring) + 1, at(R - 1, j), at(R - 1, j + 1)] for j in range(C)]
generator = sys.argv[2]
tree, _, _ = grow_request(GrowRequest.build(generator=generator), (verts, np.array(tris)), progress=lambda f: None)
chain_attributes(tree, chain_layout(tree.parents, tree.radii))
json.dump({name: [[str(a) for a in sig] for sig in d.signatures] for name, d in warmup.dispatchers().items()
           if d.signatures}, open(sys.argv[1], "w"))
"""


@pytest.mark.parametrize("generator", ["space_colonization", "fractal", "particle_flow"])
def test_the_plan_holds_what_a_default_tree_in_a_larger_crown_uses(tmp_path, generator):
    # the warm-up's own tiny grows miss rules that need room (a pocket's limb passed a sliced row to
    # a kernel and compiled it anew in the grow, 1.2 s of frozen UI): grow the benchmark's tree. Each
    # kernel must be planned under this generator's step, or its warm-up leaves it for the grow to
    # compile (particle flow's raised fork called VoxelGrid.contains, planned for space colonization)
    out = tmp_path / "uses.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", _DEFAULT_TREES, str(out), generator], env=env, check=True, timeout=900,
                   cwd=ROOT)
    planned = {(k["kernel"], tuple(k["args"])) for k in warmup.load_plan() if generator in k["steps"]}
    used = {(name, tuple(sig)) for name, sigs in json.loads(out.read_text()).items() for sig in sigs}
    assert used and not used - planned, sorted(used - planned)


def plan(*kernels):
    """Items from made-up kernels: (name, steps, after, cost)."""
    return warmup.build_items([{"kernel": f"core.made_up.{n}", "args": [], "steps": s, "after": a, "cost": c}
                               for n, s, a, c in kernels])


# a: fractal's long callee, b and c its callers; d shared by all; e particle flow's; f space colonization's
KERNELS = [("a", ["fractal"], [], 1.0), ("b", ["fractal"], [0], 1.0), ("c", ["fractal"], [0], 1.0),
           ("d", ALL, [], 0.5), ("e", ["particle_flow"], [], 3.0), ("f", ["space_colonization", "drag"], [], 9.0)]


def names(work, indices):
    return [work.items[i].name.split(".")[-1].rstrip("()") for i in indices]


def test_both_workers_start_on_the_asked_for_step_longest_chain_first(tmp_path):
    one, two = warmup.Work(tmp_path, "fractal", plan(*KERNELS)), warmup.Work(tmp_path, "fractal", plan(*KERNELS))
    assert names(one, [one.next_item()]) == ["a"]  # a heads the longest chain (a, b, fractal's tiny grow)
    assert names(two, [two.next_item()]) == ["d"]  # b and c wait for a: the other worker takes d, fractal's too
    # b and c still wait for a; the second worker waits with them rather than start on f (9 s)
    got = []
    waiter = threading.Thread(target=lambda: got.append(two.next_item()))
    waiter.start()
    waiter.join(0.3)
    assert waiter.is_alive() and not got
    (tmp_path / "0.done").write_text("1 1")  # the first worker finished a
    waiter.join(60)  # (generous: a loaded CI machine)
    assert names(two, got) == ["b"]
    assert names(one, [one.next_item()]) == ["c"]
    # fractal's tiny grow waits for b and c; with a single fractal item left nobody holds back for it
    assert names(one, [one.next_item()]) == ["f"]


def test_a_request_moves_its_step_to_the_front_and_a_ready_step_holds_nobody(tmp_path):
    work = warmup.Work(tmp_path, "space_colonization", plan(*KERNELS))
    warmup.request(tmp_path, "particle_flow")  # a grow with particle flow is waiting
    assert names(work, [work.next_item()]) == ["e"]
    assert names(work, [work.next_item()]) == ["d"]
    for i in (3, 4):  # e and d compiled
        (tmp_path / f"{i}.done").write_text("1 1")
    grow = work.next_item()
    assert work.items[grow].step == "particle_flow"  # its kernels are done: the tiny grow that loads them
    assert not warmup.is_ready(tmp_path, "particle_flow")
    warmup.request(tmp_path, "nonsense")  # an unknown step: back to the first one asked
    assert names(work, [work.next_item()]) == ["f"]


def test_a_worker_that_died_holding_a_callee_does_not_stall_the_other(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / "0.claim").write_text(dead.stdout.strip())  # a's worker is gone, a not done
    work = warmup.Work(tmp_path, "fractal", plan(*KERNELS))
    assert names(work, [work.next_item(), work.next_item(), work.next_item()]) == ["b", "c", "d"]


def test_a_stale_plan_entry_is_reported_and_left_to_the_steps_tiny_grow(tmp_path):
    work = warmup.Work(tmp_path, "fractal", plan(("gone", ["fractal"], [], 1.0)))
    i = work.next_item()
    _wall, _cpu, error = work.run(i)
    assert "core.made_up" in error and work.done(i)  # done: nobody waits for it
    assert work.items[work.next_item()].step == "fractal"


def test_order_puts_each_step_after_the_asked_for_one(tmp_path):
    work = warmup.Work(tmp_path, "particle_flow", plan(*KERNELS))
    order = names(work, work.order("particle_flow"))
    assert order.index("e") < order.index("d") < order.index("f") < order.index("a")  # then space colonization
    assert order[:3] == ["e", "d", "grow:particle_flow"]


def test_the_drag_step_warms_the_drag_tools_kernels():
    # the first drag after an install must not compile these in Blender's process: the capture
    # (mesh pass, each vertex's segment with the rescue grid), the per-segment transforms, and
    # the solver's torque and thesis paths and its mode switch
    drag = {k["kernel"] for k in warmup.load_plan() if "drag" in k["steps"]}
    wanted = {f"core.skinning.{k}" for k in ("mesh_arrays", "_walk_segments", "_node_radius", "_segment_grid",
                                             "_rescue_segments", "node_transforms")}
    wanted |= {f"core.forces.{k}" for k in ("_moments", "_integrate_torque", "_integrate", "_pose",
                                            "_convert_deflections", "_branch_stiffness", "_tip_compliance")}
    assert wanted <= drag, f"not warmed for the drag tool: {sorted(wanted - drag)}"
    assert warmup.step_names()[-2:] == ["drag", "thesis"]  # after every generator


def test_the_thesis_step_warms_what_only_the_thesis_rules_call_off_the_first_trees_path():
    # particle flow's all-pairs force (attraction_range 0, the thesis) is a kernel of its own: the
    # thesis step compiles it, the first default tree does not wait for it
    steps = {k["kernel"]: k["steps"] for k in warmup.load_plan()}
    assert steps["core.generators.particle_flow._far"] == ["thesis"]
    assert "particle_flow" in steps["core.generators.particle_flow._local"]


def test_our_kernels_compile_without_the_cfunc_wrapper_they_never_use():
    # numba builds a C-callable wrapper per kernel unless told not to (about 5 % of a first compile)
    import numba
    from tree_growth.core.generators import fractal
    kernels = warmup.dispatchers()
    assert kernels and all(d.targetoptions.get("no_cfunc_wrapper") for d in kernels.values())
    # (compiled afresh with our kernel's options: the suite's kernels may come from the cache)
    libraries = []
    ours = {k: v for k, v in fractal._child_count.targetoptions.items() if k != "nopython"}
    for options in (ours, {}):
        kernel = numba.njit(**options)(fractal._child_count.py_func)
        kernel(0.5, 1.2, 1, 3)
        libraries.append(kernel.overloads[kernel.signatures[0]].library)
    cfuncs = [sum(f.name.startswith("cfunc.") for f in lib._final_module.functions) for lib in libraries]
    assert cfuncs[0] == 0 and cfuncs[1] > 0


def test_a_step_is_ready_once_its_kernels_are_compiled_unless_one_failed(tmp_path, monkeypatch):
    monkeypatch.setattr(warmup, "compile_kernel", lambda name, args: None)  # nothing really compiles
    work = warmup.Work(tmp_path, "fractal", plan(*KERNELS))
    for i in (0, 1, 3):  # a, b, d: c is still to do
        work.run(i)
    assert not warmup.is_ready(tmp_path, "fractal")
    work.run(2)  # c: every fractal kernel is in the cache, the tiny grow need not be waited for
    assert warmup.is_ready(tmp_path, "fractal")
    assert not warmup.is_ready(tmp_path, "particle_flow")  # e is not compiled

    def broken(name, args):
        raise ValueError("gone")
    monkeypatch.setattr(warmup, "compile_kernel", broken)
    fresh = warmup.Work(tmp_path / "second", "particle_flow", plan(*KERNELS))
    for i in range(5):  # e fails: its tiny grow compiles it the way a grow calls it; until then not ready
        fresh.run(i)
    assert fresh.done(4) and not warmup.is_ready(tmp_path / "second", "particle_flow")


def test_a_waiting_grow_preloads_its_steps_finished_kernels_but_not_their_callees(tmp_path, monkeypatch):
    loaded = []
    monkeypatch.setattr(warmup, "compile_kernel", lambda name, args: loaded.append(name.split(".")[-1]))
    kernels = [{"kernel": f"core.made_up.{n}", "args": [], "steps": s, "after": a, "cost": 1.0}
               for n, s, a in (("a", ["fractal"], []), ("b", ["fractal"], [0]), ("d", ALL, []),
                               ("e", ["particle_flow"], []), ("g", ["fractal"], []))]
    preload = warmup.Preload(tmp_path, "fractal", kernels)
    assert not preload.step()  # nothing finished yet
    for i in (0, 1, 3, 4):  # a (only b's callee: inside b), b, e (another step's) and g done; g failed
        (tmp_path / f"{i}.done").write_text("1 1")
    (tmp_path / "4.failed").write_text("gone")
    while preload.step():
        pass
    assert loaded == ["b"]
    (tmp_path / "2.done").write_text("1 1")
    assert preload.step() and loaded == ["b", "d"] and not preload.step()


def test_a_steps_kernels_come_stage_by_stage_voxels_first_the_chain_layout_last(tmp_path):
    # a waiting grow voxelizes as soon as the voxelize kernels are in, so the workers do those
    # first, then the generator's (and the radii), then the chain layout's: the real plan
    assert warmup.stage_of("core.voxelize._dense_slabs") == warmup.VOXELIZE
    assert warmup.stage_of("core.volume._moments_kernel") == warmup.VOXELIZE
    assert warmup.stage_of("core.generators.particle_flow._move") == warmup.GROW
    assert warmup.stage_of("core.radii._davinci") == warmup.GROW
    assert warmup.stage_of("core.chains._radius_kernel") == warmup.BUILD
    for step in ("space_colonization", "fractal", "particle_flow"):
        work = warmup.Work(tmp_path, step)
        ours = [i for i in work.order(step) if step in work.items[i].steps]
        stages = [work.items[i].stage for i in ours]
        assert stages == sorted(stages) and set(stages) == {warmup.VOXELIZE, warmup.GROW, warmup.BUILD, 3}
        assert work.items[ours[-1]].step == step  # its tiny grow last


def test_a_stage_is_ready_once_its_and_the_earlier_stages_kernels_are_done(tmp_path):
    kernels = [{"kernel": n, "args": [], "steps": s, "after": [], "cost": 1.0} for n, s in (
        ("core.voxelize.v", ALL), ("core.generators.fractal.g", ["fractal"]), ("core.chains.c", ALL),
        ("core.generators.particle_flow.p", ["particle_flow"]))]
    ready = lambda stage: warmup.stage_ready(tmp_path, "fractal", stage, kernels)  # noqa: E731
    assert not ready(warmup.VOXELIZE)
    (tmp_path / "3.done").write_text("1 1")  # another step's kernel
    (tmp_path / "1.done").write_text("1 1")  # the generator's before the voxels': not ready either
    assert not ready(warmup.VOXELIZE) and not ready(warmup.GROW)
    (tmp_path / "0.done").write_text("1 1")
    assert ready(warmup.VOXELIZE) and ready(warmup.GROW) and not ready(warmup.BUILD)
    (tmp_path / "2.done").write_text("1 1")
    assert ready(warmup.BUILD)
    (tmp_path / "1.failed").write_text("gone")  # a failed kernel: only the step's tiny grow says go
    assert ready(warmup.VOXELIZE) and not ready(warmup.GROW)
    assert not warmup.stage_ready(tmp_path / "missing", "fractal", warmup.VOXELIZE, kernels)


def test_the_preload_loads_the_earlier_stages_finished_kernels_first(tmp_path, monkeypatch):
    loaded = []
    monkeypatch.setattr(warmup, "compile_kernel", lambda name, args: loaded.append(name.split(".")[-1]))
    kernels = [{"kernel": n, "args": [], "steps": ALL, "after": [], "cost": 1.0}
               for n in ("core.chains.c", "core.radii.r", "core.voxelize.v")]
    preload = warmup.Preload(tmp_path, "fractal", kernels)
    for i in range(3):
        (tmp_path / f"{i}.done").write_text("1 1")
    while preload.step():
        pass
    assert loaded == ["v", "r", "c"]
    assert preload.stage_ready(warmup.BUILD)


def test_a_waiting_grow_goes_on_stage_by_stage_and_grows_the_same_tree(monkeypatch):
    from tree_growth.core.pipeline import Timings, grow_request
    from tree_growth.core.settings import GrowRequest
    request = GrowRequest.build(generator="particle_flow", voxels={"resolution": 64})
    mesh = warmup._tiny_crown()
    seen = []
    timings = Timings()
    skeleton, _info, volume = warmup.grow_when_ready(
        request, mesh, lambda stage: seen.append((stage, sorted(timings.seconds))), timings=timings)
    # each wait before the stage that needs its kernels: nothing voxelized before the first,
    # nothing grown before the second, everything but the chain layout before the last
    assert [s for s, _ in seen] == [warmup.VOXELIZE, warmup.GROW, warmup.BUILD]
    assert seen[0][1] == [] and seen[1][1] == ["voxelize"] and "grow" in seen[2][1]
    same, _info, _volume = grow_request(request, mesh=mesh)
    assert np.array_equal(skeleton.positions, same.positions) and np.array_equal(skeleton.radii, same.radii)
    seen.clear()  # a crown voxelized already: no wait for the voxelize kernels
    warmup.grow_when_ready(request, mesh, lambda stage: seen.append(stage), volume=volume)
    assert seen == [warmup.GROW, warmup.BUILD]


def test_the_narrow_part_pass_compiles_after_the_generators_own_kernels(tmp_path):
    # a warm-up cut short while it compiles the pass (some 8 CPU s) has left the generator's own
    # kernels in the cache: only the pass would compile in Blender's process
    assert warmup.is_pass_kernel("core.reach._colonize") and warmup.is_pass_kernel("core.structure._label_parts")
    assert not warmup.is_pass_kernel("core.structure.far_along")  # (particle flow's own)
    for step in ("space_colonization", "fractal", "particle_flow"):
        work = warmup.Work(tmp_path, step)
        grow_stage = [work.items[i] for i in work.order(step)
                      if step in work.items[i].steps and work.items[i].stage == warmup.GROW]
        late = [item.late for item in grow_stage]
        assert any(late) and late == sorted(late)  # the generator's first, then the pass's
        own = [item for item in grow_stage if not item.late]
        assert not any(work.items[j].late for item in own for j in item.after)  # none waits on the pass


def test_importing_the_package_leaves_numba_for_later(tmp_path):
    # enabling the add-on starts the warm-up before numba and the kernels load (register), so
    # the package's own import must not load them; its public API still comes from core
    # (the one list of names lives in tree_growth/_api_names.py, which imports nothing: every name
    # star-imported from the package is core's own object, and core exports nothing public beyond it)
    code = ("import sys, types, tree_growth; light = 'numba' not in sys.modules; "
            "from tree_growth import *; import tree_growth.core as core; "
            "assert tree_growth.__all__ == core.__all__ and len(core.__all__) == len(set(core.__all__)); "
            "assert all(globals()[n] is getattr(core, n) for n in core.__all__); "
            "extra = [n for n, v in vars(core).items() if not n.startswith('_') and not isinstance(v, types.ModuleType)]; "
            "assert sorted(extra) == sorted(core.__all__), extra; print(light)")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == "True"


@pytest.mark.skipif(not warmup.CAN_FORK, reason="workers fork their partners on Linux only")
def test_one_worker_forks_its_partners_after_the_shared_set_up_and_reports_their_failure(tmp_path, monkeypatch):
    # each forked worker runs its own warm_up (here a stand-in writing its status) and the first
    # process waits for them: its exit code says whether all of them succeeded
    def fake_warm_up(folder, first, status_path):
        failed = status_path.endswith("bad.json")
        warmup._write_json(status_path, {"pid": os.getpid(), "first": first, "error": "x" if failed else None})
        return {"error": "x"} if failed else {}
    monkeypatch.setattr(warmup, "warm_up", fake_warm_up)
    paths = [str(tmp_path / f"s{i}.json") for i in range(3)]
    assert warmup._forked_workers(str(tmp_path), "fractal", paths) == 0
    pids = {json.loads(open(p).read())["pid"] for p in paths}
    assert len(pids) == 3 and os.getpid() in pids  # this process and two forks
    assert warmup._forked_workers(str(tmp_path), "fractal", [paths[0], str(tmp_path / "bad.json")]) == 1
