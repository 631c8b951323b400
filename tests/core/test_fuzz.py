"""Fuzzing the core API as a hostile user would (issue 17).

Every case must end in a sane result or one TreeGrowthError: never another exception, never
a crash. Cases that could crash the interpreter (numba kernels reading out of bounds) run in
a child process, so a segfault fails the test, naming the case, instead of killing pytest.
The issue's reproducers are kept verbatim; seeded generators add more of the same kinds.
``TG_FUZZ_SCALE`` (an integer, default 1) multiplies the generated cases for a longer pass.
"""
from __future__ import annotations

import io
import json
import math
import os
import pathlib
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from tree_growth.core import ForceSolver, Skeleton, assign_radii, ellipsoid, grow, voxelize
from tree_growth.core import budget
from tree_growth.core.errors import TreeGrowthError
from tree_growth.core.generators import GENERATORS, make_params
from tree_growth.core.generators.params import describe
from tree_growth.core.meshfile import check_mesh_file
from tree_growth.core.volume import SHAPES

from support import ROOT

SCALE = max(int(os.environ.get("TG_FUZZ_SCALE", "1")), 1)
HERE = pathlib.Path(__file__).resolve().parent
NASTY_INTS = [-2**63, -2**32, -2**31 - 1, -2**31, -2, -1, 0, 1, 2, 2**31 - 1, 2**31, 2**32, 2**40, 2**63 - 1]
NASTY_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 1e155, 1e-300, 5e-324, -0.0, 0.5]
NASTY_OTHER = ["x", "", None, True, False, [1, 2], {}, b"\x00", object()]


# -- the child-process harness -----------------------------------------------------------------
def _in_child(batch: str, seed: int, count: int, tmp_path=None):
    """Run ``_batch_<batch>(seed, count)`` in a fresh interpreter; fail naming the case it died on."""
    code = ("import sys; sys.path[:0] = [%r, %r, %r]; import test_fuzz; test_fuzz._child(%r, %d, %d, %r)"
            % (str(ROOT), str(ROOT / "tests"), str(HERE), batch, seed, count, str(tmp_path or "")))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    lines = run.stdout.strip().splitlines()
    last_case = next((line for line in reversed(lines) if line.startswith("CASE ")), "no case started")
    assert run.returncode == 0, (f"the child died (exit {run.returncode}) on {last_case}\n"
                                 f"{run.stderr[-3000:]}")
    bad = [line for line in lines if line.startswith("BAD ")]
    assert not bad, "\n".join(bad[:20])
    assert lines and lines[-1].startswith("DONE "), run.stdout[-2000:]
    return json.loads(lines[-1][5:])


def _child(batch, seed, count, tmp):
    outcomes = {}
    for description, case in globals()[f"_batch_{batch}"](np.random.default_rng(seed), count, tmp):
        print("CASE", description, flush=True)
        outcome = _outcome(case)
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
        if outcome.startswith("BAD"):
            print(outcome, "in", description, flush=True)
    print("DONE", json.dumps(outcomes), flush=True)


def _outcome(case) -> str:
    """'ok', 'refused' (TreeGrowthError) or 'BAD ...' for any other exception or an insane result."""
    try:
        problem = case()
    except TreeGrowthError:
        return "refused"
    except Exception as exc:  # noqa: BLE001 - exactly what the fuzzing looks for
        return f"BAD {type(exc).__name__}: {str(exc)[:200]}"
    return f"BAD insane result: {problem}" if problem else "ok"


def _expect_sane(case):
    """In-process use of a case: raise AssertionError unless ok or refused."""
    outcome = _outcome(case)
    assert not outcome.startswith("BAD"), outcome
    return outcome


# -- skeletons ----------------------------------------------------------------------------------
def _skeleton_problem(s: Skeleton):
    n = len(s)
    if s.parents.dtype != np.int32 or s.depth.dtype != np.int32 or s.positions.shape != (n, 3):
        return "wrong dtypes or shapes"
    if s.parents[0] != -1 or np.any(s.parents[1:] < 0) or np.any(s.parents[1:] >= np.arange(1, n)):
        return f"parents out of order: {s.parents[:10]}"
    if np.any(s.depth[1:] != s.depth[s.parents[1:]] + 1) or s.depth[0] != 0:
        return "inconsistent depth"
    if not (np.isfinite(s.positions).all() and np.isfinite(s.radii).all() and (s.radii >= 0).all()):
        return "non-finite data"
    s.children(), s.tips(), s.total_length()  # every derived pass runs
    return None


def _make_skeleton(*args, **kwargs):
    return lambda: _skeleton_problem(Skeleton(*args, **kwargs))


REPRODUCER_PARENTS = [[-1, 0, -2**31], [-1, 0, 2**31 - 1], [-1, 0, math.nan], np.array([-1, 0, 2**32], np.int64),
                      [-1, 0, 2**63 - 1], [-1, 0, 1.5], [-1, 0, math.inf], np.array([2**64 - 1, 0, 1], np.uint64), np.array([-1, 0, 1], np.int8)]


def _random_tree_parents(rng, n):
    parents = np.empty(n, np.int64)
    parents[0] = -1
    parents[1:] = (rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    return parents


def _corrupt(rng, a):
    """A copy of ``a`` with a few entries replaced by hostile values, maybe in another dtype."""
    a = np.array(a, dtype=object if rng.random() < 0.05 else a.dtype)
    pool = NASTY_INTS + (NASTY_FLOATS if a.dtype.kind in "fO" else [])
    for _ in range(int(rng.integers(1, 4))):
        value = pool[int(rng.integers(len(pool)))]
        try:
            a.flat[int(rng.integers(a.size))] = value
        except (OverflowError, ValueError):
            a = a.astype(np.float64)
            a.flat[int(rng.integers(a.size))] = value
    dtypes = [None, np.int8, np.int16, np.int32, np.int64, np.uint32, np.uint64, np.float32, np.float64]
    dtype = dtypes[int(rng.integers(len(dtypes)))]
    if dtype is not None and a.dtype != object:
        with np.errstate(all="ignore"):
            try:
                a = a.astype(dtype)  # numpy itself wraps here: the Skeleton must still be sane
            except (OverflowError, ValueError):
                pass
    return a


def _batch_skeleton(rng, count, tmp):
    for i, parents in enumerate(REPRODUCER_PARENTS):
        yield f"reproducer parents {i}: {parents!r}", _make_skeleton(np.zeros((3, 3)), parents)
    yield "reproducer depth 2**40", _make_skeleton(np.zeros((3, 3)), [-1, 0, 1], depth=[0, 1, 2**40])
    yield "reproducer inconsistent depth", _make_skeleton(np.zeros((3, 3)), [-1, 0, 1], depth=[0, 1, 1])
    yield "reproducer NaN radius", _make_skeleton(np.zeros((3, 3)), [-1, 0, 1], radii=[1, math.nan, 1])
    yield "reproducer negative radius", _make_skeleton(np.zeros((3, 3)), [-1, 0, 1], radii=[1, -1, 1])
    yield "reproducer inf position", _make_skeleton([[0, 0, 0], [math.inf, 0, 0]], [-1, 0])
    yield "strings", _make_skeleton([["a", "b", "c"]], ["x"])
    yield "ragged", _make_skeleton([[0, 0, 0], [1, 2]], [-1, 0])
    yield "empty", _make_skeleton(np.zeros((0, 3)), [])
    yield "2-D parents", _make_skeleton(np.zeros((4, 3)), [[-1, 0], [1, 2]])
    yield "validate=False, bad parents", lambda: Skeleton(np.zeros((3, 3)), [-1, 5, -7], validate=False).children() and None
    for k in range(40 * count):
        n = int(rng.integers(1, 60))
        parents = _random_tree_parents(rng, n)
        positions = rng.normal(size=(n, 3))
        radii, depth = None, None
        what = rng.integers(6)
        if what == 0 or n < 2:
            parents = _corrupt(rng, parents)
        elif what == 1:
            positions = _corrupt(rng, positions)
        elif what == 2:
            radii = _corrupt(rng, rng.random(n))
        elif what == 3:
            depth = _corrupt(rng, Skeleton(positions, parents).depth.astype(np.int64))
        elif what == 4:  # lengths that do not match
            parents = parents[: int(rng.integers(0, n + 1))]
            radii = rng.random(int(rng.integers(0, n + 2)))
        else:
            positions = positions.reshape(-1)[: int(rng.integers(0, 3 * n + 1))]
        yield (f"random skeleton {k}: parents={np.asarray(parents).tolist()!r} positions={np.asarray(positions).shape} "
               f"radii={None if radii is None else np.asarray(radii).tolist()!r} "
               f"depth={None if depth is None else np.asarray(depth).tolist()!r}",
               _make_skeleton(positions, parents, radii=radii, depth=depth))


def test_skeleton_reproducers_and_random_arrays_never_crash():
    outcomes = _in_child("skeleton", seed=17, count=SCALE)
    assert outcomes.get("refused", 0) > 20 and outcomes.get("ok", 0) > 5, outcomes  # both paths are exercised


def test_skeleton_refuses_the_issues_reproducers_by_name():
    with pytest.raises(TreeGrowthError, match="parent"):
        Skeleton(np.zeros((3, 3)), [-1, 0, -2**31])
    with pytest.raises(TreeGrowthError, match="32 bits"):
        Skeleton(np.zeros((3, 3)), np.array([-1, 0, 2**32]))  # wrapped to 0 before: silently another tree
    with pytest.raises(TreeGrowthError, match="whole numbers"):
        Skeleton(np.zeros((3, 3)), [-1, 0, math.nan])
    with pytest.raises(TreeGrowthError, match="depth"):
        Skeleton(np.zeros((3, 3)), [-1, 0, 1], depth=[0, 1, 2**40])
    with pytest.raises(TreeGrowthError, match="radii"):
        Skeleton(np.zeros((3, 3)), [-1, 0, 1], radii=[1, math.inf, 1])
    ok = Skeleton(np.zeros((3, 3)), np.array([-1, 0, 1], np.int8))  # in range: any integer dtype will do
    assert ok.parents.tolist() == [-1, 0, 1] and ok.depth.tolist() == [0, 1, 2]


# -- skeleton files -----------------------------------------------------------------------------
def _npz_bytes(arrays: dict, compress=True) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as archive:
        for name, array in arrays.items():
            member = io.BytesIO()
            if isinstance(array, bytes):
                member.write(array)
            else:
                np.lib.format.write_array(member, np.asarray(array), allow_pickle=True)
            archive.writestr(f"{name}.npy", member.getvalue())
    return buffer.getvalue()


def _header_only(shape, descr="<f8") -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": descr, "fortran_order": False, "shape": shape})
    return member.getvalue()


def _valid_arrays(rng, n=6):
    s = Skeleton(rng.normal(size=(n, 3)), _random_tree_parents(rng, n), radii=rng.random(n))
    return {"positions": s.positions, "parents": s.parents, "radii": s.radii, "depth": s.depth}


def _load_case(path, data: bytes, max_bytes=None):
    def case():
        path.write_bytes(data)
        try:
            skeleton = Skeleton.load(path, max_bytes=max_bytes)
        except TreeGrowthError as exc:
            if str(path) not in str(exc):
                return f"the message does not name the file: {exc}"
            raise
        return _skeleton_problem(skeleton)
    return case


def _batch_files(rng, count, tmp):
    tmp = pathlib.Path(tmp)
    path = tmp / "tree.npz"
    good = _valid_arrays(rng)
    raw = _npz_bytes(good)
    yield "reproducer empty file", _load_case(path, b"")
    yield "reproducer truncated zip", _load_case(path, raw[: len(raw) // 2])
    yield "reproducer header claiming 10**12 rows", _load_case(
        path, _npz_bytes({**good, "positions": _header_only((10**12, 3))}))
    yield "header claiming 10**8 rows everywhere", _load_case(path, _npz_bytes(
        {"positions": _header_only((10**8, 3)), "parents": _header_only((10**8,), "<i4"),
         "radii": _header_only((10**8,)), "depth": _header_only((10**8,), "<i4")}), max_bytes=2**30)
    yield "reproducer depth 2**40", _load_case(path, _npz_bytes({**good, "depth": np.full(6, 2**40)}))
    yield "reproducer int64 parent 2**32", _load_case(
        path, _npz_bytes({**good, "parents": np.array([-1, 0, 1, 2**32, 1, 2], np.int64)}))
    yield "reproducer NaN radius", _load_case(path, _npz_bytes({**good, "radii": np.full(6, math.nan)}))
    yield "pickled objects", _load_case(path, _npz_bytes({**good, "positions": np.array([None] * 18).reshape(6, 3)}))
    yield "float parents", _load_case(path, _npz_bytes({**good, "parents": good["parents"].astype(float)}))
    yield "complex positions", _load_case(path, _npz_bytes({**good, "positions": good["positions"] + 1j}))
    yield "not a zip", _load_case(path, b"PK\x03\x04" + bytes(rng.integers(0, 256, 200, dtype=np.uint8)))
    yield "a plain .npy", _load_case(path, _header_only((6, 3)) + bytes(144))
    yield "the valid file", _load_case(path, raw)
    for k in range(25 * count):
        what = int(rng.integers(5))
        data = bytearray(raw)
        if what == 0:  # truncated anywhere
            data = data[: int(rng.integers(0, len(data)))]
        elif what == 1:  # random bytes flipped
            for _ in range(int(rng.integers(1, 8))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif what == 2:  # one array replaced by random data of a random dtype and shape
            name = list(good)[int(rng.integers(4))]
            dtype = [np.int8, np.int64, np.uint64, np.float16, np.float64, np.bool_, np.complex64][int(rng.integers(7))]
            shape = tuple(int(x) for x in rng.integers(0, 8, size=int(rng.integers(0, 3))))
            junk = (rng.normal(size=shape) * 10 ** rng.integers(0, 20)).astype(dtype) if shape else dtype(1)
            data = bytearray(_npz_bytes({**good, name: junk}))
        elif what == 3:  # a stored (uncompressed) archive with a lying header
            name = list(good)[int(rng.integers(4))]
            rows = int(rng.choice([0, 1, 5, 7, 2**31 - 1, 2**31, 10**12]))
            shape = (rows, 3) if name == "positions" else (rows,)
            descr = "<f8" if name in ("positions", "radii") else "<i4"
            data = bytearray(_npz_bytes({**good, name: _header_only(shape, descr) + bytes(64)}, compress=False))
        else:  # a member missing
            arrays = dict(good)
            arrays.pop(list(good)[int(rng.integers(4))])
            data = bytearray(_npz_bytes(arrays))
        yield f"random npz corruption {k} (kind {what})", _load_case(path, bytes(data))


def test_skeleton_files_reproducers_and_random_corruption(tmp_path):
    outcomes = _in_child("files", seed=4, count=SCALE, tmp_path=tmp_path)
    assert outcomes.get("refused", 0) > 15 and outcomes.get("ok", 0) >= 1, outcomes


def test_zip_bomb_is_refused_from_its_headers_before_unpacking(tmp_path):
    """8 GiB of zeros in positions compress to a few MiB; the size limit is read first."""
    path = tmp_path / "bomb.npz"
    rows = 8 * 2**30 // 24
    good = _valid_arrays(np.random.default_rng(0), n=1)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in ("parents", "radii", "depth"):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.zeros(rows, good[name].dtype)[:1].repeat(1))
        with archive.open("positions.npy", "w", force_zip64=True) as fh:
            fh.write(_header_only((rows, 3)))
            chunk = bytes(1 << 22)
            for _ in range(64):  # 256 MiB written is enough to show the claim; the header says 8 GiB
                fh.write(chunk)
        for name, dtype in (("parents", "<i4"), ("radii", "<f8"), ("depth", "<i4")):
            archive.writestr(f"{name}.npy", _header_only((rows,), dtype))
    assert path.stat().st_size < 2**21
    with pytest.raises(TreeGrowthError, match="MiB allowed|truncated") as info:
        Skeleton.load(path, max_bytes=2**30)
    assert str(path) in str(info.value)


# -- radii ------------------------------------------------------------------------------------
@pytest.mark.parametrize("tip, exponent, thickness", [
    (1e155, 2, 1), (1e300, 2, 1), (1e-300, 4, 1), (math.nan, 2, 1), (0.01, math.nan, 1), (0.01, 2, math.inf),
    ("x", 2, 1), (0.01, "2", 1), (None, 2, 1), (0.01, 300, 1), (-1, 2, 1), (0.01, 2, 1e300), (True, 2, 1),
])
def test_radii_reproducers_refuse_with_a_message(tip, exponent, thickness):
    skeleton = Skeleton(np.zeros((3, 3)), [-1, 0, 1])
    _expect_sane(lambda: assign_radii(skeleton, tip, exponent, thickness) and None)
    with pytest.raises(TreeGrowthError):
        assign_radii(Skeleton(np.zeros((3, 3)), [-1, 0, 1]), 1e155, 2)


def test_radii_random_settings_give_finite_radii_or_a_message():
    rng = np.random.default_rng(3)
    skeleton = Skeleton(rng.normal(size=(200, 3)), _random_tree_parents(rng, 200))
    for _ in range(200 * SCALE):
        tip = float(np.power(10.0, rng.uniform(-320, 308))) * float(rng.choice([1, -1, 1]))
        exponent = float(rng.uniform(0, 6))
        thickness = float(np.power(10.0, rng.uniform(-10, 10)))

        def case():
            radii = assign_radii(skeleton, tip, exponent, thickness).radii
            if not (np.isfinite(radii).all() and (radii > 0).all()):
                return f"radii {radii.min()}..{radii.max()} for tip {tip}, x {exponent}, thickness {thickness}"
        _expect_sane(case)


# -- force solver -----------------------------------------------------------------------------
def _solver_tree(rng, n=40, nan_radius=False):
    s = assign_radii(Skeleton(np.cumsum(rng.normal(size=(n, 3)), 0) * 0.1, _random_tree_parents(rng, n)), 0.01)
    if nan_radius:
        s.radii[5] = math.nan
    return s


def _pose_problem(solver):
    p = solver.positions
    if not np.isfinite(p).all():
        return "non-finite positions"
    seg = np.linalg.norm(p[1:] - p[solver.parents[1:]], axis=1)
    rest = np.linalg.norm(solver.rest_segments[1:], axis=1)
    if not np.allclose(seg, rest, rtol=1e-6, atol=1e-9):
        return "a branch changed length"
    return None


def test_force_solver_reproducers():
    rng = np.random.default_rng(0)
    tree = _solver_tree(rng)
    with pytest.raises(TreeGrowthError, match="stiffness_exponent"):
        ForceSolver(tree, stiffness_exponent=300)
    with pytest.raises(TreeGrowthError, match="frequency"):
        ForceSolver(tree, frequency=1e300)
    with pytest.raises(TreeGrowthError, match="radii"):
        ForceSolver(_solver_tree(rng, nan_radius=True))
    solver = ForceSolver(tree)
    with pytest.raises(TreeGrowthError, match="state"):
        solver.load_state({})
    solver.apply_force(5, [1e308, -1e308, 1e308])  # clamped, not NaN
    for _ in range(20):
        solver.step(0.05)
    assert _pose_problem(solver) is None
    assert solver.deflection_angles().max() > 0.1  # the pull still bends the tree


def _random_value(rng, typical):
    pick = rng.random()
    if pick < 0.5:
        return typical * float(10.0 ** rng.uniform(-3, 3))
    if pick < 0.8:
        return NASTY_FLOATS[int(rng.integers(len(NASTY_FLOATS)))]
    if pick < 0.9:
        return NASTY_INTS[int(rng.integers(len(NASTY_INTS)))]
    return NASTY_OTHER[int(rng.integers(len(NASTY_OTHER)))]


def test_force_solver_random_settings_forces_and_states_stay_finite():
    rng = np.random.default_rng(11)
    settings = dict(stiffness=1.0, damping=1.0, frequency=2.0, stiffness_exponent=3.0, max_angle=2.5,
                    max_step=0.25, max_dt=0.05, rest_epsilon=1e-5)
    made = 0
    for trial in range(30 * SCALE):
        tree = _solver_tree(rng, n=int(rng.integers(2, 60)))
        chosen = {k: (_random_value(rng, v) if rng.random() < 0.3 else v) for k, v in settings.items()}
        if rng.random() < 0.2:
            chosen["mode"] = ["physical", "modelling", "x", None][int(rng.integers(4))]
        try:
            solver = ForceSolver(tree, **chosen)
        except TreeGrowthError:
            continue
        made += 1
        snapshot = solver.save_state()
        for _ in range(15):
            op = rng.integers(7)
            if op <= 1:
                node = int(rng.integers(-2, len(tree) + 2))
                vector = [_random_value(rng, 1.0) for _ in range(3)] if rng.random() < 0.5 else \
                    rng.normal(size=int(rng.integers(1, 5))) * 10.0 ** rng.uniform(-5, 308)
                _expect_sane(lambda: solver.apply_force(node, vector))
            elif op == 2:
                dt = _random_value(rng, 0.02)
                _expect_sane(lambda: solver.step(dt) is None and None)
            elif op == 3:
                state = dict(snapshot)
                if rng.random() < 0.7:
                    key = list(state)[int(rng.integers(len(state)))]
                    state[key] = [None, {}, np.full(3, math.nan), "x", state[key]][int(rng.integers(5))]
                _expect_sane(lambda: solver.load_state(state))
            elif op == 4:
                _expect_sane(lambda: solver.set_mode(["physical", "modelling", 3][int(rng.integers(3))]))
            elif op == 5:
                rest = _corrupt(rng, solver.rest) if rng.random() < 0.7 else solver.rest * 10.0 ** rng.uniform(-6, 6)
                _expect_sane(lambda: solver.set_rest(rest))
            else:
                solver.release()
            problem = _pose_problem(solver)
            assert problem is None, f"trial {trial}: {problem} with {chosen}"
    assert made >= 5


# -- voxelizer and crown shapes (in a child: the kernels index with the triangles) ------------------
def _voxel_case(vertices, triangles, resolution=64, mode="robust"):
    def case():
        grid = voxelize(vertices, triangles, resolution, mode)
        if grid.is_empty() or not np.isfinite(grid.origin).all() or not grid.voxel_size > 0:
            return "an empty or broken grid"
    return case


def _cube():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    t = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return v, t


def _batch_voxelize(rng, count, tmp):
    v, t = _cube()
    yield "NaN vertex", _voxel_case(np.where(np.arange(24).reshape(8, 3) == 5, math.nan, v), t)
    yield "index = vertex count", _voxel_case(v, np.where(t == 7, 8, t))
    yield "negative index", _voxel_case(v, np.where(t == 7, -1, t).astype(np.int32))
    yield "index 2**31 in int64", _voxel_case(v, np.where(t == 7, 2**31, t))
    yield "uint64 index 2**63", _voxel_case(v, np.where(t == 7, np.uint64(2**63), t.astype(np.uint64)))
    yield "float indices", _voxel_case(v, t.astype(float))
    yield "strings", _voxel_case([["a", "b", "c"]], [[0, 0, 0]])
    yield "resolution 10**9", _voxel_case(v, t, 10**9)
    yield "resolution 64.0", _voxel_case(v, t, 64.0)
    yield "resolution nan", _voxel_case(v, t, math.nan)
    yield "resolution True", _voxel_case(v, t, True)
    yield "mode None", _voxel_case(v, t, 64, None)
    yield "coordinates 1e308", _voxel_case(v * 1e308, t)
    yield "flat", _voxel_case(v * [1, 1, 0], t)
    yield "the cube", _voxel_case(v, t)
    for k in range(30 * count):
        vv, tt = v.copy(), t.copy()
        what = int(rng.integers(5))
        if what == 0:
            vv = _corrupt(rng, vv)
        elif what == 1:
            tt = _corrupt(rng, tt)
        elif what == 2:
            vv = vv * float(10.0 ** rng.uniform(-300, 300)) + rng.normal(size=3) * 10.0 ** rng.uniform(-5, 300)
        elif what == 3:
            tt = rng.integers(-3, 12, size=(int(rng.integers(0, 20)), int(rng.choice([2, 3, 4]))))
        yield f"random mesh {k} (kind {what})", _voxel_case(
            vv, tt, [64, 63.5, 1023, 1025, 0, -64, "64"][int(rng.integers(7))] if what == 4 else 64)
    for k in range(20 * count):
        name = list(SHAPES)[int(rng.integers(len(SHAPES)))]
        center = [_random_value(rng, 1.0) if rng.random() < 0.2 else float(rng.normal()) for _ in range(3)]
        size = [_random_value(rng, 1.0) if rng.random() < 0.2 else float(rng.random() + 0.1) for _ in range(3)]
        res = [8, 24, 7, 1025, 16.0, 16.5, "x", None][int(rng.integers(8))] if rng.random() < 0.4 else 24

        def case(name=name, center=center, size=size, res=res):
            grid = SHAPES[name](center=center, size=size, resolution=res)
            if not (np.isfinite(grid.origin).all() and grid.voxel_size > 0):
                return "broken grid"
        yield f"{name}(center={center}, size={size}, resolution={res!r})", case


def test_voxelizer_and_shapes_refuse_bad_meshes_and_resolutions():
    outcomes = _in_child("voxelize", seed=8, count=SCALE)
    assert outcomes.get("refused", 0) > 15 and outcomes.get("ok", 0) > 5, outcomes


# -- generator parameters ----------------------------------------------------------------------
#: counts that set how much work a grow does, kept small so the fuzz pass stays fast (the
#: budget tests cover large values); everything else is fuzzed over its whole range and beyond
_WORK = {"attraction_points": 400, "max_nodes": 3000, "iterations": 2000, "max_branches": 3000,
         "particle_count": 150, "max_iterations": 150, "max_restarts": 5, "min_new_branches": 10,
         "stall_iterations": 20}


def _fuzzed_value(rng, default, meta, in_range=False):
    lo, hi = meta.get("min"), meta.get("max")
    r = rng.random() * (0.6 if in_range else 1.0)
    if meta.get("choices"):
        return meta["choices"][int(rng.integers(len(meta["choices"])))] if r < 0.7 else \
            ["", "NONE", 3, None][int(rng.integers(4))]
    if isinstance(default, tuple):
        return tuple(float(rng.uniform(-1.5, 1.5)) for _ in range(3)) if r < 0.7 else \
            [(), (1.0,), (math.nan, 0, 0), "xyz", 1.0][int(rng.integers(5))]
    if isinstance(default, bool):
        return bool(rng.integers(2)) if r < 0.7 else ["no", "maybe", 0, 1, 2, None, 0.5][int(rng.integers(7))]
    if r < 0.3 and lo is not None and hi is not None:
        return type(default)(lo if rng.random() < 0.5 else hi)
    if r < 0.6 and lo is not None and hi is not None:
        x = rng.uniform(lo, hi)
        return int(round(x)) if isinstance(default, int) else float(x)
    if r < 0.8:
        return NASTY_FLOATS[int(rng.integers(len(NASTY_FLOATS)))]
    if r < 0.9:
        return NASTY_INTS[int(rng.integers(len(NASTY_INTS)))]
    return NASTY_OTHER[int(rng.integers(len(NASTY_OTHER)))]


def _random_params(rng, generator, in_range=False):
    values = {}
    for name, default, meta in describe(GENERATORS[generator]):
        if rng.random() < 0.35:
            values[name] = _fuzzed_value(rng, default, meta, in_range)
    if not in_range and rng.random() < 0.05:
        values["no_such_setting"] = 1
    return values


def _capped(values, generator):
    """The same values with the work counts held at most at ``_WORK`` (defaults included)."""
    out = dict(values)
    for name, default, _ in describe(GENERATORS[generator]):
        if name in _WORK:
            v = out.get(name, default)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                out[name] = min(v, _WORK[name]) if v > 0 or name != "iterations" else _WORK[name]
    return out


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_generator_parameters_random_values_and_types(generator):
    """Every field over its range, at its ends, beyond them, NaN/inf and wrong types: a Params or a message."""
    rng = np.random.default_rng(sum(map(ord, generator)))
    outcomes = {}
    for trial in range(150 * SCALE):
        values = _random_params(rng, generator, in_range=trial % 2 == 1)
        outcome = _expect_sane(lambda: make_params(generator, **values) and None)
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("ok", 0) > 10 and outcomes.get("refused", 0) > 10, outcomes


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_generators_grow_sane_trees_within_the_budget_from_random_settings(generator):
    """Random valid (and some invalid) settings, the work counts held small: a sane tree no larger than
    the budget's bound, or one message (relations between settings are checked when growing)."""
    rng = np.random.default_rng(sum(map(ord, generator)) + 1)
    volume = ellipsoid(center=(0, 0, 2), size=(2, 2, 1.5), resolution=24)
    outcomes = {}
    for trial in range(10 * SCALE):
        values = _capped(_random_params(rng, generator, in_range=trial % 3 != 0), generator)
        seed = int(rng.integers(2**31))

        def case():
            skeleton = grow(volume, generator, seed, **values)
            problem = _skeleton_problem(skeleton)
            if problem:
                return problem
            bound = budget.estimate_grow(volume, generator, values)
            if len(skeleton) > bound.nodes:
                return f"{len(skeleton)} nodes, more than the budget's bound {bound.nodes}"
            radii = assign_radii(skeleton, 0.01).radii
            if not (np.isfinite(radii).all() and (radii > 0).all()):
                return "bad radii"
        outcome = _expect_sane(case)
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("ok", 0) >= 3, outcomes


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_bool_and_choice_settings_refuse_strings(generator):
    """``constrained="no"`` used to mean True: yes/no settings take True/False (or 0/1) only."""
    for name, default, meta in describe(GENERATORS[generator]):
        if isinstance(default, bool):
            for bad in ("no", "maybe", None, 2, 0.5):
                with pytest.raises(TreeGrowthError, match=name):
                    make_params(generator, **{name: bad})
            assert getattr(make_params(generator, **{name: not default}), name) is (not default)


# -- mesh files ---------------------------------------------------------------------------------
def _ply(count=8, faces=1, fmt="ascii", body=b"0 0 0\n" * 8 + b"3 0 1 2\n"):
    return (f"ply\nformat {fmt} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
            ).encode() + body


def _mesh_case(path, data):
    def case():
        path.write_bytes(data)
        try:
            check_mesh_file(path)
        except TreeGrowthError as exc:
            if str(path) not in str(exc):
                return f"the message does not name the file: {exc}"
            raise
    return case


def test_mesh_file_headers_are_checked_against_the_file_size(tmp_path):
    ply = tmp_path / "crown.ply"
    with pytest.raises(TreeGrowthError, match="4,000,000,000"):
        _mesh_case(ply, _ply(count=4_000_000_000))()  # Blender's importer aborts on this one
    with pytest.raises(TreeGrowthError, match="truncated"):
        _mesh_case(ply, _ply(count=2_000_000_000, fmt="binary_little_endian", body=b""))()
    assert _mesh_case(ply, _ply())() is None
    for ext in (".obj", ".ply", ".stl", ".glb", ".gltf"):
        with pytest.raises(TreeGrowthError, match="empty"):
            _mesh_case(tmp_path / f"empty{ext}", b"")()
    stl = tmp_path / "crown.stl"
    with pytest.raises(TreeGrowthError, match="claims"):
        _mesh_case(stl, bytes(80) + (4_000_000_000).to_bytes(4, "little") + bytes(100))()
    assert _mesh_case(stl, bytes(80) + (2).to_bytes(4, "little") + bytes(100))() is None
    with pytest.raises(TreeGrowthError, match="no such file"):
        check_mesh_file(tmp_path / "missing.obj")
    (tmp_path / "folder.obj").mkdir()
    with pytest.raises(TreeGrowthError, match="not a regular file"):
        check_mesh_file(tmp_path / "folder.obj")
    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    with pytest.raises(TreeGrowthError, match="not a regular file"):
        check_mesh_file(fifo)
    with pytest.raises(TreeGrowthError, match="cannot read"):
        check_mesh_file(tmp_path / "crown.fbx")


@pytest.mark.parametrize("bad", [b"nan", b"NaN", b"-inf", b"Infinity", b"1e999", b"2.5E+300", b"1e39", b"4e+99",
                                 b"1" + b"0" * 40])
def test_obj_vertices_that_blender_would_read_as_zero_are_refused(tmp_path, bad):
    # Blender's OBJ importer reads a non-finite coordinate as 0 without a word: a ball with one "nan"
    # vertex grew a tree into a spike down to the origin
    good = b"# a crown\nvn 0 0 1\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    path = tmp_path / "crown.obj"
    assert _mesh_case(path, good)() is None
    with pytest.raises(TreeGrowthError, match="line 4: a vertex coordinate is NaN, infinite or out of range"):
        _mesh_case(path, good.replace(b"v 1 0 0", b"v 1 " + bad + b" 0"))()
    # past the first read chunk, the bad word split between two chunks
    from tree_growth.core import meshfile
    pad = b"#" * (meshfile._CHUNK - 1 - len(good) - len(b"\nv 0.3 ")) + b"\n"
    assert len(good + pad + b"v 0.3 ") == meshfile._CHUNK - 1
    line = good.count(b"\n") + 2
    with pytest.raises(TreeGrowthError, match=f"line {line}: a vertex"):
        _mesh_case(path, good + pad + b"v 0.3 " + bad + b" 0\n" + pad)()
    # past the 32-bit float range (1e39) Blender reads 0 as well; 1e+38 it reads (and the grow refuses
    # a crown that far out with its own message)
    assert _mesh_case(path, good + pad + b"v 1e-300 1e+38 0\n# info, nan in a comment\n")() is None


def _binary_ply(faces, vertices=4):
    import struct
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {vertices}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(faces)}\n"
            "property list uchar uint vertex_indices\nend_header\n").encode()
    body = struct.pack(f"<{3 * vertices}f", *range(3 * vertices))
    for face in faces:
        body += struct.pack(f"<B{len(face)}I", len(face), *face)
    return head + body


def test_binary_ply_bodies_are_walked_to_the_end(tmp_path):
    """Blender 5.0's binary PLY reader segfaults on a short body or a face naming a missing vertex."""
    path = tmp_path / "crown.ply"
    for faces in ([[0, 1, 2]], [[0, 1, 2, 3], [0, 1, 2]], [[0, 1, 2], [1, 2, 3], [0, 2, 3]]):  # uniform and mixed
        assert _mesh_case(path, _binary_ply(faces))() is None
        with pytest.raises(TreeGrowthError, match="shorter"):
            _mesh_case(path, _binary_ply(faces)[:-3])()
        with pytest.raises(TreeGrowthError, match="vertex 16,777,426"):
            _mesh_case(path, _binary_ply(faces[:-1] + [[0, 16_777_426, 2]]))()


def test_mesh_files_random_garbage_and_truncation(tmp_path):
    rng = np.random.default_rng(21)
    valid = {".ply": _ply(), ".obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
             ".stl": bytes(80) + (1).to_bytes(4, "little") + bytes(50),
             ".glb": b"glTF" + (2).to_bytes(4, "little") + (12).to_bytes(4, "little"),
             ".gltf": b'{"asset": {"version": "2.0"}}'}
    outcomes = {}
    for k in range(150 * SCALE):
        ext = list(valid)[int(rng.integers(len(valid)))]
        data = bytearray(valid[ext])
        what = int(rng.integers(4))
        if what == 0:
            data = data[: int(rng.integers(0, len(data) + 1))]
        elif what == 1:
            for _ in range(int(rng.integers(1, 6))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif what == 2:
            data = bytearray(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes())
        else:
            data = bytearray(_ply(count=int(rng.choice([0, 1, 8, 9, 2**31 - 1, 2**31, 10**12])),
                                  faces=int(rng.choice([0, 1, 10**9])),
                                  fmt=str(rng.choice(["ascii", "binary_little_endian", "binary_big_endian", "x"]))))
            ext = ".ply"
        outcome = _expect_sane(_mesh_case(tmp_path / f"fuzz{ext}", bytes(data)))
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("refused", 0) > 50 and outcomes.get("ok", 0) > 5, outcomes


# -- session 6: non-finite STL and PLY corners, absurd crown sizes ----------------------------------
_OCTAHEDRON = (np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) + [0, 0, 3],
               np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]))


def _stl_mesh(vertices, faces):
    import struct
    out = b"\0" * 80 + struct.pack("<I", len(faces))
    for face in faces:
        out += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *vertices[i]) for i in face) + b"\0\0"
    return out


def _ply_mesh(vertices, faces, fmt="binary_little_endian", extra=""):
    import struct
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {len(vertices)}\nproperty float x\nproperty float y\n"
            f"property {extra or 'float'} z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode()
    if fmt == "ascii":
        return head + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in vertices.tolist()).encode() + \
            "".join("3 %d %d %d\n" % tuple(f) for f in faces).encode()
    code = "d" if extra == "double" else "f"
    body = b"".join(struct.pack("<2f" + code, *v) for v in vertices)
    return head + body + b"".join(struct.pack("<B3i", 3, *f) for f in faces)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("kind", ["stl", "ply", "ply-double", "ply-ascii", "stl-ascii"])
def test_stl_and_ply_corners_that_blender_would_read_as_zero_are_refused(tmp_path, kind, bad):
    # Blender's STL and PLY importers, like its OBJ one, read a NaN or infinite coordinate as 0: the
    # octahedron with one NaN corner grew (CLI, exit 0) a tree into a crown with a spike to z = 0
    vertices, faces = _OCTAHEDRON
    broken = vertices.copy()
    broken[4, 2] = bad
    if kind == "stl-ascii":
        def make(v):
            lines = ["solid crown"] + [f"facet normal 0 0 0\nouter loop\n" + "".join(
                f"vertex {v[i][0]!r} {v[i][1]!r} {v[i][2]!r}\n" for i in f) + "endloop\nendfacet" for f in faces]
            return ("\n".join(lines) + "\nendsolid crown\n").encode()
        path = tmp_path / "crown.stl"
    elif kind == "stl":
        make, path = (lambda v: _stl_mesh(v, faces)), tmp_path / "crown.stl"
    else:
        fmt = "ascii" if kind == "ply-ascii" else "binary_little_endian"
        extra = "double" if kind == "ply-double" else ""
        make, path = (lambda v: _ply_mesh(v, faces, fmt, extra)), tmp_path / "crown.ply"
    assert _mesh_case(path, make(vertices))() is None
    with pytest.raises(TreeGrowthError, match=r"NaN or infinite|NaN, infinite or out of range"):
        _mesh_case(path, make(broken))()


@pytest.mark.parametrize("scale, offset, message", [
    (1e30, 0.0, "across"),          # a unit mistake: Blender reads it, the voxels would be absurd
    (1e-30, 0.0, "across"),         # (grew a tree into a 2e-30 m crown)
    (1e6, 0.0, "across"),
    (1.0, 1e7, "from the origin"),  # a crown 10,000 km out: 32-bit positions are a metre apart there
    ((1.0, 1.0, 1e-9), 0.0, "flat"),  # (Suzanne scaled to 1e-9 on z grew a tree into one voxel layer)
    ((2.5, 2.5, 5e-6), 0.0, "flat"),  # (a 5 m plane 10 um thick grew 1,757 nodes in one voxel layer)
    ((5e-4, 5e-4, 5.0), 0.0, "thin line"),  # (a 1 mm x 1 mm x 10 m needle grew a 28-node pole)
    ((1.0, 1.0, 9e-4), 0.0, "flat"),
])
def test_a_crown_mesh_of_an_absurd_size_or_far_out_is_refused_before_voxelizing(scale, offset, message):
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    vertices, faces = _OCTAHEDRON
    mesh = ((vertices - [0, 0, 3]) * scale + [offset, 0, 3], faces)
    with pytest.raises(TreeGrowthError, match=message):
        grow_request(GrowRequest.build(voxels={"resolution": 64}), mesh=mesh)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3, (1.0, 1.0, 1 / 15)])  # 2 mm, 2 m, 2 km and a 13 cm thin slab
def test_crown_meshes_of_real_sizes_grow(scale):
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    vertices, faces = _OCTAHEDRON
    skeleton, _, _ = grow_request(GrowRequest.build(voxels={"resolution": 64}), mesh=(vertices * scale, faces))
    assert len(skeleton) > 50 and np.isfinite(skeleton.positions).all()


@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_a_grow_cancelled_at_any_stage_leaves_nothing_and_the_next_grow_is_the_same(generator):
    """Esc before the generator starts, at its first report, half way and at the very end: GrowCancelled
    and nothing else comes out, and the tree grown afterwards is the tree an uncancelled grow gives (no
    state left over from the cancelled one). (Reports are paced by time, so stages are fractions.)"""
    from tree_growth.core.errors import GrowCancelled
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    volume = ellipsoid(center=(0, 0, 2.5), size=(2.4, 2.4, 2.4), resolution=48)
    request = GrowRequest.build(generator=generator, seed=5)
    reference, _, _ = grow_request(request, volume=volume)
    for stage in (0.1, 0.11, 0.5, 1.0):  # 0.1: the voxels are done; 1.0: the radii are done
        def progress(fraction, stage=stage):
            if fraction >= stage:
                raise GrowCancelled()
        with pytest.raises(GrowCancelled):
            grow_request(request, volume=volume, progress=progress)
        again, _, _ = grow_request(request, volume=volume)
        assert np.array_equal(again.parents, reference.parents)
        assert np.array_equal(again.positions, reference.positions)


# -- session 7: glTF counts and lengths against the bytes the file holds --------------------------------
def _gltf_doc(count=3, byte_length=36, view_length=36, uri_bytes=36):
    import base64
    return {"asset": {"version": "2.0"},
            "buffers": [{"uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(uri_bytes)).decode(),
                         "byteLength": byte_length}],
            "bufferViews": [{"buffer": 0, "byteLength": view_length}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}],
            "scenes": [{"nodes": [0]}]}


def _glb(doc, binary=b""):
    import json
    import struct
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text
    if binary:
        body += struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


@pytest.mark.parametrize("change, message", [
    (dict(count=10**10), "accessor 0 claims 10,000,000,000 items"),  # Blender: traceback, "allocate 37.3 GiB"
    (dict(byte_length=10**12, view_length=36), "buffer 0 claims 1,000,000,000,000 bytes but holds 36"),
    (dict(view_length=48), "bufferView 0 reaches past its buffer"),
    (dict(count=4), "accessor 0 claims 4 items, 48 bytes"),
])
def test_gltf_counts_beyond_the_bytes_the_file_holds_are_refused(tmp_path, change, message):
    import json
    path = tmp_path / "crown.gltf"
    assert _mesh_case(path, json.dumps(_gltf_doc()).encode())() is None
    with pytest.raises(TreeGrowthError, match=message):
        _mesh_case(path, json.dumps(_gltf_doc(**change)).encode())()


def test_glb_chunks_and_their_json_are_checked_too(tmp_path):
    path = tmp_path / "crown.glb"
    doc = _gltf_doc()
    del doc["buffers"][0]["uri"]  # the GLB's own BIN chunk
    assert _mesh_case(path, _glb(doc, bytes(36)))() is None
    with pytest.raises(TreeGrowthError, match="buffer 0 claims 36 bytes but holds 12"):
        _mesh_case(path, _glb(doc, bytes(12)))()
    doc["accessors"][0]["count"] = 2**40
    with pytest.raises(TreeGrowthError, match="accessor 0 claims"):
        _mesh_case(path, _glb(doc, bytes(36)))()
    data = bytearray(_glb(_gltf_doc(), b""))
    data[12:16] = (10**6).to_bytes(4, "little")  # the JSON chunk's length past the end
    with pytest.raises(TreeGrowthError, match="chunk claims 1,000,000 bytes past the end"):
        _mesh_case(path, bytes(data))()
    with pytest.raises(TreeGrowthError, match="malformed"):
        _mesh_case(tmp_path / "x.gltf", b'{"asset": {}, "accessors": [3]}')()
    with pytest.raises(TreeGrowthError, match="whole number"):
        _mesh_case(tmp_path / "x.gltf", b'{"asset": {}, "accessors": [{"count": -1}]}')()


def test_an_importers_report_is_told_by_its_telling_line():
    # the last line of Blender's RuntimeError is often "Location: <our file>:<line>": the CLI said
    # "cannot import crown.gltf: Location: .../scene_io.py:28"
    from tree_growth.cli import importer_report
    report = RuntimeError("Error: Python: Traceback (most recent call last):\n  File \"mesh.py\", line 292, in do\n"
                          "    indices = np.arange(0, n)\n              ~~~~~~^^^\nMemoryError: Unable to allocate "
                          "37.3 GiB\n\nLocation: /x/tree_growth/blender/scene_io.py:28\n")
    assert importer_report(report) == "MemoryError: Unable to allocate 37.3 GiB"
    assert importer_report(RuntimeError("Error: Cannot read the file\n")) == "Cannot read the file"


@pytest.mark.parametrize("tip, refused", [(1.0, True), (0.05, True), (0.004, False), (0.0, False)])
def test_a_tip_radius_that_makes_the_trunk_wider_than_its_crown_is_refused(tip, refused):
    # session 7: --tip-radius 1 (its maximum, meant for a 1 km crown) on the 3.5 m default crown grew a
    # trunk 92 m across, a blob hiding the tree
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    request = GrowRequest.build(crown={"shape": "ellipsoid"}, voxels={"resolution": 64}, radii={"tip_radius": tip})
    if refused:
        with pytest.raises(TreeGrowthError, match=f"a tip radius of {tip:g} m makes the trunk .* m across under a"):
            grow_request(request)
    else:
        skeleton, _, volume = grow_request(request)
        assert 2 * skeleton.radii[0] < float(np.ptp(np.array(volume.occupied_bounds()), axis=0).max())


def test_the_largest_taper_and_the_thinnest_exponent_still_grow():
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    for radii in ({"taper": 10.0}, {"exponent": 1.0}, {"exponent": 4.0, "taper": 10.0}):
        skeleton, _, _ = grow_request(GrowRequest.build(crown={"shape": "ellipsoid"}, voxels={"resolution": 64},
                                                        radii=radii))
        assert len(skeleton) > 1000, radii


# -- session 8 (scout8): what the earlier passes did not reach ---------------------------------
_LOAD_IN_CHILD = """
import sys
from tree_growth.core import Skeleton
from tree_growth.core.errors import TreeGrowthError
try:
    Skeleton.load(sys.argv[1])
except TreeGrowthError as exc:
    print("refused:", exc)
"""


@pytest.mark.parametrize("kind", ["device", "pipe", "folder"])
def test_loading_a_skeleton_from_a_device_a_pipe_or_a_folder_is_refused_at_once(tmp_path, kind):
    # Skeleton.load("/dev/zero") read zeros for ever (zipfile searched the endless device for its
    # directory) and a named pipe blocked on open; a folder gave "IsADirectoryError". The child
    # process is killed when it hangs, so the old code fails here instead of stopping the run.
    if kind == "device":
        path = "/dev/zero"  # (the project's tests run on Linux: /dev/zero and named pipes are there)
    elif kind == "pipe":
        path = str(tmp_path / "pipe.npz")
        os.mkfifo(path)
    else:
        path = str(tmp_path)
    try:
        out = subprocess.run([sys.executable, "-c", _LOAD_IN_CHILD, path], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail(f"Skeleton.load({path!r}) did not return")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("refused:") and "not a file" in out.stdout and path in out.stdout, out.stdout


def test_saving_a_skeleton_where_nothing_can_be_written_is_one_message(tmp_path):
    # np.savez's FileNotFoundError / PermissionError reached the user as a bare OSError
    skeleton = assign_radii(Skeleton(np.array([[0.0, 0, 0], [0, 0, 1]]), [-1, 0]), tip_radius=0.01)
    for path in (tmp_path / "no" / "such" / "folder" / "tree.npz", "/proc/tree.npz"):
        with pytest.raises(TreeGrowthError, match="cannot write"):
            skeleton.save(path)
    skeleton.save(tmp_path / "tree.npz")  # a good path still writes
    assert Skeleton.load(tmp_path / "tree.npz").equals(skeleton)


@pytest.mark.parametrize("build", [
    lambda b, f: b(params={None: 1}),
    lambda b, f: b(params={"attraction_points": 300, 5: 1}),
    lambda b, f: b(crown={None: "box"}),
    lambda b, f: b(radii={3: 1.0}),
    lambda b, f: f({"params": {7: 1}}),
    lambda b, f: f({7: 1, "seed": 2}),
])
def test_setting_names_that_are_not_text_are_one_message(build):
    # a dict built by hand or read from JSON with a number or None as a key ended in Python's
    # "keywords must be strings" (a TypeError) or a sort of mixed keys
    from tree_growth.core.settings import GrowRequest
    with pytest.raises(TreeGrowthError, match="setting names must be text"):
        build(GrowRequest.build, GrowRequest.from_dict)


@pytest.mark.parametrize("params, words", [
    ({"attraction_points": 10**5000}, "an integer of about 5000 digits is above its maximum"),
    ({"kill_distance": 10**400}, "too large for a number"),
    ({"tropism": (0, 0, 10**400)}, "too large for a number"),
    ({"attraction_points": "x" * 10**6}, "must be a whole number, not 'xxx"),
    ({"tropism": [0.0] * 10**5}, "must be 3 numbers, not [0.0, 0.0"),
])
def test_huge_values_are_one_short_message(params, words):
    # a 5000-digit integer (a JSON file's literal, a script) overflowed float() (OverflowError) and
    # its repr is refused by Python itself; a megabyte string made a megabyte message
    from tree_growth.core.settings import GrowRequest
    with pytest.raises(TreeGrowthError) as info:
        GrowRequest.build(params=params)
    assert words in str(info.value) and len(str(info.value)) < 200, str(info.value)[:300]


def test_a_huge_seed_is_one_short_message():
    from tree_growth.core.settings import GrowRequest
    for call in (lambda: GrowRequest.build(seed=10**5000), lambda: grow(ellipsoid(size=(2, 2, 2)), seed=10**5000)):
        with pytest.raises(TreeGrowthError, match="seed") as info:
            call()
        assert len(str(info.value)) < 200


def test_a_preset_saved_with_a_byte_order_mark_reads(tmp_path):
    # Windows Notepad writes UTF-8 with a BOM; the preset reader took it for a stray character
    from tree_growth.core.settings import request_from_preset
    path = tmp_path / "mine.py"
    path.write_bytes("\ufeffimport bpy\nsettings.seed = 7\nsettings.radii.exponent = 2.5\n".encode("utf-8"))
    request = request_from_preset(path)
    assert request.seed == 7 and request.radii.exponent == 2.5


def test_unknown_setting_names_are_listed_short():
    # a script's or a JSON file's junk keys (a megabyte name, thousands of keys) were all echoed back
    from tree_growth.core.settings import GrowRequest
    junk = {"x" * 10**6: 1} | {f"k{i}": 1 for i in range(5000)}
    for call, more in ((lambda: GrowRequest.build(params=junk), True), (lambda: GrowRequest.from_dict(junk), True),
                       (lambda: GrowRequest.build(**{"y" * 10**6: {}}), False)):
        with pytest.raises(TreeGrowthError, match="unknown") as info:
            call()
        message = str(info.value)
        assert len(message) < 1000 and ("and 4996 more" in message) == more, message[:300]


@pytest.mark.parametrize("values, words", [
    ({5: 1, None: 2}, "setting names must be text"),          # sorting the unknown names: int < None
    ({("a",): 1, "seed": 2}, "setting names must be text"),
    ({"generator": np.array([1.0, 2.0])}, "generator must be one of"),  # compared before it was checked
    ({"generator": np.array(["fractal", "fractal"]), "fractal.order": "stack"}, "generator must be one of"),
    ([("seed", 1)], "must be a mapping"),
])
def test_flat_settings_with_hostile_paths_or_generator_are_one_message(values, words):
    # from_flat (presets, request.replace, the sidebar) sorted non-text paths into its message (a
    # TypeError) and compared an array generator with != before checking it (numpy's ValueError)
    from tree_growth.core.settings import from_flat
    with pytest.raises(TreeGrowthError, match=words):
        from_flat(values)
    assert from_flat({"generator": "fractal", "fractal.order": "stack"}).params.order == "stack"
