"""`python -m tree_growth batch`: many trees on a Dask cluster of 2 worker processes.

One local cluster serves the tests that take ``--scheduler`` (its start, with bpy imported in each
worker, is the slow part); the identity test runs the whole command, which starts its own.
"""
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from support import ROOT
from tree_growth import batch
from tree_growth.core import Skeleton

distributed = pytest.importorskip("distributed", reason="dask.distributed is in requirements.txt")

SMALL = {"resolution": 64, "attraction_points": 300}


def write_box_obj(path, lo=(-1.5, -1.0, 3.0), hi=(1.5, 1.0, 6.0)):
    """A closed box crown standing above the ground."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    faces = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    lines = [f"v {x} {y} {z}" for x, y, z in corners] + ["f " + " ".join(map(str, f)) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_spec(path, lines):
    path.write_text("".join((line if isinstance(line, str) else json.dumps(line)) + "\n" for line in lines))
    return path


def manifest(out):
    return [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tree_growth", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.fixture(scope="module")
def cluster():
    local = batch.start_local_cluster(2)
    yield local
    local.close()


def test_a_spec_line_becomes_the_grow_flags(tmp_path):
    crown = write_box_obj(tmp_path / "box.obj")
    line = {"name": "t1", "mesh": "box.obj", "seed": 7, "params": {
        "attraction_points": 900, "kill_distance": 0.25, "tropism": [0, 0, 1], "voxel_mode": "parity",
        "tip_radius": None}}
    job = batch.parse_line(3, json.dumps(line), str(tmp_path))
    assert job.error is None and job.mesh == str(crown)
    assert job.argv == ["--mesh", str(crown), "--seed=7", "--attraction-points=900", "--kill-distance=0.25",
                        "--tropism", "0.0", "0.0", "1.0", "--voxel-mode=parity"]
    same = batch.parse_line(9, json.dumps(dict(line, mesh=str(crown))), "/elsewhere")
    assert same.key == job.key  # the same tree, however its crown's path was written
    assert batch.parse_line(1, json.dumps(dict(line, seed=8)), str(tmp_path)).key != job.key
    fractal = batch.parse_line(1, json.dumps({"name": "f", "primitive": "cube", "generator": "fractal",
                                              "preset": "thesis_fractal",
                                              "params": {"fractal_preset": "none", "constrained": False}}),
                               str(tmp_path))
    assert fractal.error is None
    assert fractal.argv == ["--primitive=cube", "--generator=fractal", "--preset=thesis_fractal",
                            "--fractal-preset=none", "--constrained=false"]


@pytest.mark.parametrize("line, words", [
    ('{"name": "x"}', 'exactly one of "mesh"'),
    ('{"name": "x", "primitive": "cube", "mesh": "a.obj"}', 'exactly one of "mesh"'),
    ('{"name": "x", "primitive": "cube", "colour": 3}', "unknown key(s) colour"),
    ('{"name": "x", "primitive": "cube", "params": {"glb": "/tmp/x.glb"}}', "not a parameter a batch may set"),
    ('{"name": "x", "primitive": "cube", "params": {"preset": "weeping"}}', "not a parameter a batch may set"),
    ('{"name": "x", "primitive": "cube", "seed": 1.5}', '"seed" must be a whole number'),
    ('{"name": "x", "primitive": "cube", "params": {"tropism": [0, "up", 1]}}', "a list of numbers"),
    ('{"name": "x", "mesh": "crowns/missing.obj"}', "no such file"),
    ('{"name": "../up", "primitive": "cube"}', '"name" must be a file name'),
    ('["a list"]', "not a JSON object"),
])
def test_bad_lines_get_one_clear_message(line, words, tmp_path):
    job = batch.parse_line(1, line, str(tmp_path))
    assert job.error is not None and words in job.error and "\n" not in job.error


def test_a_bad_line_fails_alone(cluster, tmp_path):
    write_box_obj(tmp_path / "box.obj")
    (tmp_path / "broken.obj").write_text("this is no mesh\n")
    spec = write_spec(tmp_path / "spec.jsonl", [
        {"name": "good-a", "primitive": "cube", "seed": 1, "params": SMALL},
        {"name": "no-generator", "primitive": "cube", "generator": "baobab"},
        {"name": "no-mesh", "mesh": "crowns/missing.obj"},
        {"name": "absurd", "primitive": "cube", "params": {"attraction_points": -5}},
        {"name": "broken", "mesh": "broken.obj"},  # found out by Blender's importer
        {"name": "typo", "primitive": "cube", "params": {"atraction_pionts": 900}},
        {"name": "no-preset", "primitive": "cube", "preset": "no_such_preset"},
        "{not json",
        "",
        {"name": "good-b", "mesh": "box.obj", "generator": "fractal", "seed": 2, "params": {"resolution": 64}},
        {"name": "good-a", "primitive": "sphere"},
    ])
    out = tmp_path / "out"
    terminal = io.StringIO()
    status = batch.run_batch(str(spec), str(out), scheduler=cluster.scheduler_address, outputs=("glb", "npz"),
                             stream=terminal)
    assert status == 1
    records = manifest(out)
    assert [r["line"] for r in records] == [1, 2, 3, 4, 5, 6, 7, 8, 10, 11]  # one per line, blank ones aside
    by_line = {r["line"]: r for r in records}
    assert by_line[1]["status"] == by_line[10]["status"] == "ok"
    assert "invalid choice: 'baobab'" in by_line[2]["error"]
    assert "no such file" in by_line[3]["error"] and "missing.obj" in by_line[3]["error"]
    assert "attraction" in by_line[4]["error"] and "-5" in by_line[4]["error"]
    assert "broken.obj" in by_line[5]["error"]
    assert "unrecognized arguments: --atraction-pionts" in by_line[6]["error"]
    assert "no preset 'no_such_preset'" in by_line[7]["error"]
    assert "not a JSON object" in by_line[8]["error"] and by_line[8]["name"] is None
    assert "already used on line 1" in by_line[11]["error"]
    for line in (2, 4, 5, 6, 7):  # the grow command's own checks, on a worker
        assert by_line[line]["worker"] and "internal error" not in by_line[line]["error"]
    for name, line in (("good-a", 1), ("good-b", 10)):
        skeleton = Skeleton.load(out / f"{name}.npz")
        assert len(skeleton) == by_line[line]["nodes"] > 10
        assert (out / f"{name}.glb").read_bytes()[:4] == b"glTF"
        assert by_line[line]["outputs"] == [f"{name}.glb", f"{name}.npz"]
    assert sorted(p.name for p in out.iterdir()) == ["good-a.glb", "good-a.npz", "good-b.glb", "good-b.npz",
                                                     "manifest.jsonl"]
    assert "2 ok" in terminal.getvalue() and "8 failed" in terminal.getvalue()


def test_the_same_command_again_resumes(cluster, tmp_path):
    trees = [{"name": n, "primitive": p, "seed": s, "params": SMALL}
             for n, p, s in (("a", "cube", 1), ("b", "sphere", 2), ("c", "monkey", 3))]
    spec = write_spec(tmp_path / "spec.jsonl", trees)
    out = tmp_path / "out"
    run = lambda: batch.run_batch(str(spec), str(out), scheduler=cluster.scheduler_address,  # noqa: E731
                                  outputs=("npz", "json"), stream=io.StringIO())
    assert run() == 0
    first = {r["name"]: r for r in manifest(out)}
    stamp = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.glob("*.npz")}

    # As a run killed part-way leaves it: a file missing, a half-written file, a record cut short;
    # and one tree of the spec changed since.
    (out / "c.npz").unlink()
    (out / ".c.json.part-x1y2").write_bytes(b"{\"half")
    with open(out / "manifest.jsonl", "a") as fh:
        fh.write('{"line": 3, "name": "c", "sta')
    trees[1]["seed"] = 20
    write_spec(spec, trees)

    assert run() == 0
    again = {r["name"]: r for r in manifest(out)}
    assert len(manifest(out)) == 3 and [r["name"] for r in manifest(out)] == ["a", "b", "c"]
    assert again["a"].get("resumed") is True and again["a"]["key"] == first["a"]["key"]
    assert ((out / "a.npz").stat().st_ino, (out / "a.npz").stat().st_mtime_ns) == stamp["a.npz"]  # not rewritten
    assert not again["b"].get("resumed") and again["b"]["key"] != first["b"]["key"]
    assert (out / "b.npz").stat().st_mtime_ns != stamp["b.npz"][1]
    assert not again["c"].get("resumed") and (out / "c.npz").is_file()
    assert json.loads((out / "b.json").read_text())["seed"] == 20
    assert not [p for p in out.iterdir() if ".part-" in p.name]


def _processing_pid(client, pids):
    """A worker (address, pid, keys) that is growing a tree right now, or None."""
    executing = client.run(lambda dask_worker: [ts.key for ts in dask_worker.state.executing])
    for address, keys in executing.items():
        if any(str(k).startswith("tree-") for k in keys):
            return address, pids[address], keys
    return None


def test_a_killed_worker_is_retried_and_the_run_completes(cluster, tmp_path):
    names = [f"k{i}" for i in range(4)]
    spec = write_spec(tmp_path / "spec.jsonl", [
        {"name": n, "primitive": "monkey", "seed": i, "params": {"resolution": 64, "attraction_points": 2000}}
        for i, n in enumerate(names)])
    out = tmp_path / "out"
    result = {}
    runner = threading.Thread(target=lambda: result.update(status=batch.run_batch(
        str(spec), str(out), scheduler=cluster.scheduler_address, outputs=("npz",), stream=io.StringIO())))
    with distributed.Client(cluster.scheduler_address) as client:
        pids = client.run(os.getpid)
        runner.start()
        deadline = time.monotonic() + 300
        victim = None
        while victim is None and time.monotonic() < deadline and runner.is_alive():
            victim = _processing_pid(client, pids)
            time.sleep(0.05)
        assert victim is not None, "no tree was ever seen growing on a worker"
        address, pid, keys = victim
        killed_at = time.time()
        os.kill(pid, signal.SIGKILL)
        runner.join(600)
        assert not runner.is_alive()
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
        client.wait_for_workers(2, timeout=120)  # the nanny brought a fresh worker up for the next tests
    assert result["status"] == 0
    records = {r["name"]: r for r in manifest(out)}
    assert all(records[n]["status"] == "ok" for n in names)
    for key in keys:  # the trees the dead worker was growing when it died were grown again by another one
        name = next(n for n in names if str(key).startswith(f"tree-{n}-"))
        # (a tree seen executing may have finished in the moment before the kill: a tree is ~0.4 s
        # of work, and a worker's state lags its thread; such a tree keeps its own record)
        by_victim = records[name]["worker"].split(":")[-1] == str(pid)
        assert not by_victim or records[name]["finished"] < killed_at, records[name]
        assert len(Skeleton.load(out / f"{name}.npz")) == records[name]["nodes"]


def test_batch_trees_are_the_serial_grow_trees(tmp_path):
    """The whole command (its own 2-worker local cluster) against `python -m tree_growth grow`, tree for
    tree, byte for byte; three trees on two workers, so a worker grows one tree after another."""
    write_box_obj(tmp_path / "box.obj")
    trees = [
        {"name": "monkey", "primitive": "monkey", "seed": 1, "params": {"resolution": 64, "attraction_points": 400,
                                                                       "tropism": [0.1, 0.0, 0.3]}},
        {"name": "box", "mesh": "box.obj", "generator": "fractal", "seed": 2, "params": {"resolution": 64}},
        {"name": "flow", "primitive": "sphere", "generator": "particle_flow", "seed": 3, "params": {"resolution": 64}},
    ]
    spec = write_spec(tmp_path / "spec.jsonl", trees)
    done = run_cli("batch", str(spec), "--out", str(tmp_path / "out"), "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert "3 trees: 3 ok" in done.stderr and "Traceback" not in done.stderr
    records = manifest(tmp_path / "out")
    assert len({r["worker"] for r in records}) <= 2 < len(records)
    for tree in trees:
        name = tree["name"]
        flags = ["--mesh", str(tmp_path / tree["mesh"])] if "mesh" in tree else ["--primitive", tree["primitive"]]
        flags += ["--generator", tree.get("generator", "space_colonization"), "--seed", str(tree["seed"])]
        for key, value in tree["params"].items():
            flags += ["--" + key.replace("_", "-"), *map(str, value if isinstance(value, list) else [value])]
        serial = run_cli("grow", *flags, "--skeleton", str(tmp_path / f"{name}.npz"),
                         "--glb", str(tmp_path / f"{name}.glb"), "--quiet")
        assert serial.returncode == 0, serial.stderr
        a, b = np.load(tmp_path / f"{name}.npz"), np.load(tmp_path / "out" / f"{name}.npz")
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files), name
        assert (tmp_path / f"{name}.glb").read_bytes() == (tmp_path / "out" / f"{name}.glb").read_bytes(), name


@pytest.mark.parametrize("args, words", [
    (["batch"], "the following arguments are required"),
    (["batch", "nowhere.jsonl", "--out", "o"], "no such spec file"),
    (["batch", "{spec}", "--out", "o", "--outputs", "glb,fbx"], "fbx is not an output"),
    (["batch", "{spec}", "--out", "o", "--workers", "0"], "--workers must be 1 or more"),
    (["batch", "{spec}", "--out", "o", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "has its own"),
    (["batch", "{spec}", "--out", "o", "--workers", "100000"], "more than 4 a core"),
    (["batch", ".", "--out", "o"], "is not a regular file"),
    (["batch", "/dev/zero", "--out", "o"], "is not a regular file"),
])
def test_bad_usage_is_one_line_and_exit_2(args, words, tmp_path):
    spec = write_spec(tmp_path / "spec.jsonl", [{"name": "a", "primitive": "cube"}])
    out = run_cli(*[a.replace("{spec}", str(spec)) for a in args], cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in out.stderr
    assert not (tmp_path / "o").exists()


def test_a_local_cluster_never_has_more_workers_than_trees(monkeypatch, tmp_path):
    """--workers 8 for a spec of one tree starts one worker process (each holds its own bpy)."""
    asked = []

    def connect(scheduler, workers, log_path):
        asked.append(workers)
        raise batch.UsageError("stop here: the test only wants the count")

    monkeypatch.setattr(batch, "_connect", connect)
    spec = write_spec(tmp_path / "spec.jsonl", [{"name": "a", "primitive": "cube"}])
    with pytest.raises(batch.UsageError, match="stop here"):
        batch.run_batch(str(spec), str(tmp_path / "out"), workers=8, stream=io.StringIO())
    assert asked == [1]
