"""Many trees at once: ``python -m tree_growth batch SPEC.jsonl --out DIR`` on Dask.

Each line of SPEC is one tree (a JSON object: name, mesh or primitive, generator, seed, params).
The lines become ``grow`` command lines, and every tree is grown on a Dask worker by the very
functions ``python -m tree_growth grow`` runs (``cli.parse`` + ``cli.run_grow``), so a tree from
a batch is the tree the serial command makes. By default the command starts a local cluster of
worker processes (each with its own bpy) and stops it at the end; ``--scheduler`` sends the work
to an existing cluster instead. Dask does all the scheduling, and re-runs the tree of a worker
that died on another one.

The workers send the files back as bytes and only this process writes into DIR (so a cluster
needs no shared disk): each file is written under a temporary name and renamed into place, then
its record is appended to ``DIR/manifest.jsonl``. A record that says ok therefore always has its
files, and running the same command again skips those trees: an interrupted batch resumes.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

from .cli import CliError, _Parser
from .core.errors import TreeGrowthError

#: output kind -> the ``grow`` flag that writes it
OUTPUT_FLAGS = {"glb": "--glb", "npz": "--skeleton", "blend": "--out", "json": "--json", "png": "--png"}
DEFAULT_OUTPUTS = ("glb", "npz")
SPEC_KEYS = ("name", "mesh", "primitive", "generator", "seed", "params", "preset")
MANIFEST = "manifest.jsonl"
#: ``grow`` flags a spec line may not set through "params": the batch decides where files go
RESERVED_PARAMS = {"out", "glb", "png", "skeleton", "json", "quiet", "mesh", "primitive", "generator", "seed",
                   "preset", "list_presets", "help"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_PARAM = re.compile(r"^[a-z][a-z0-9_-]*$")
_PART = ".part-"
_UMASK = os.umask(0)
os.umask(_UMASK)


class UsageError(Exception):
    """Bad use of the command itself (exit status 2), as opposed to one bad line of the spec."""


# ---------------------------------------------------------------------------------------------
# The spec: one line -> one job (a grow command line), or the line's one error message


@dataclass
class Job:
    line: int
    name: str | None = None
    argv: list = field(default_factory=list)  # ``grow`` flags without the output flags
    mesh: str | None = None  # absolute path of the crown file on this machine
    key: str = ""  # what decides the tree: its flags and the crown file's content
    error: str | None = None
    duplicate: bool = False  # its name belongs to an earlier line (which owns the files)


def _flag_values(name, value) -> list[str]:
    flag = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return [f"{flag}={'true' if value else 'false'}"]
    if isinstance(value, (int, float, str)):
        return [f"{flag}={value!r}" if isinstance(value, float) else f"{flag}={value}"]
    if isinstance(value, list) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                for v in value):
        return [flag, *(repr(float(v)) for v in value)]
    raise CliError(f"params: {name} must be a number, a string, true/false or a list of numbers, "
                   f"not {json.dumps(value)}")


def grow_argv(spec: dict, base_dir: str) -> tuple[list[str], str | None]:
    """The ``grow`` flags for one spec line (no output flags), and the crown file's absolute path.
    Raises CliError naming what is wrong."""
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise CliError(f"unknown key(s) {', '.join(unknown)}; a line may have {', '.join(SPEC_KEYS)}")
    if ("mesh" in spec) == ("primitive" in spec):
        raise CliError('give exactly one of "mesh" (a crown file) and "primitive"')
    argv, mesh = [], None
    if "mesh" in spec:
        if not isinstance(spec["mesh"], str) or not spec["mesh"]:
            raise CliError('"mesh" must be the path of a crown file')
        mesh = os.path.normpath(os.path.join(base_dir, os.path.expanduser(spec["mesh"])))
        if not os.path.isfile(mesh):
            raise CliError(f"no such file: {mesh}")
        argv += ["--mesh", mesh]
    else:
        argv += [f"--primitive={spec['primitive']}"]
    if "generator" in spec:
        argv += [f"--generator={spec['generator']}"]
    if "seed" in spec:
        if not isinstance(spec["seed"], int) or isinstance(spec["seed"], bool):
            raise CliError(f'"seed" must be a whole number, not {json.dumps(spec["seed"])}')
        argv += [f"--seed={spec['seed']}"]
    if "preset" in spec:  # a preset's name, or a preset file (found like the crown file)
        preset = spec["preset"]
        if not isinstance(preset, str) or not preset:
            raise CliError('"preset" must be a preset name or a preset .py file')
        if preset.endswith(".py"):
            preset = os.path.normpath(os.path.join(base_dir, os.path.expanduser(preset)))
        argv += [f"--preset={preset}"]
    params = spec.get("params", {})
    if not isinstance(params, dict):
        raise CliError('"params" must be an object of parameter names and values')
    for name, value in params.items():
        if not _PARAM.match(name) or name.replace("-", "_") in RESERVED_PARAMS:
            raise CliError(f"params: {name!r} is not a parameter a batch may set")
        if value is not None:  # null: the default
            argv += _flag_values(name, value)
    return argv, mesh


def _file_digest(path, cache={}) -> str:  # noqa: B006 - the cache: many lines share one crown
    stat = os.stat(path)
    token = (path, stat.st_size, stat.st_mtime_ns)
    if token not in cache:
        with open(path, "rb") as fh:
            cache[token] = hashlib.sha256(fh.read()).hexdigest()
    return cache[token]


def _job_key(argv, mesh) -> str:
    """The crown file counts by its content (not its path); a preset file by its path and content."""
    presets = [a.split("=", 1)[1] for a in argv if a.startswith("--preset=") and a.endswith(".py")]
    recipe = {"argv": [a for a in argv if a != mesh], "mesh": _file_digest(mesh) if mesh else None,
              "preset": [_file_digest(p) for p in presets if os.path.isfile(p)]}
    return hashlib.sha256(json.dumps(recipe, sort_keys=True).encode()).hexdigest()[:16]


def parse_line(number: int, text: str, base_dir: str) -> Job:
    job = Job(line=number)
    try:
        try:
            spec = json.loads(text)
        except ValueError as exc:
            raise CliError(f"not a JSON object: {exc}") from None
        if not isinstance(spec, dict):
            raise CliError("not a JSON object")
        job.name = spec.get("name") if isinstance(spec.get("name"), str) else None
        if job.name is None or not _NAME.match(job.name) or job.name == "manifest":
            raise CliError(f'"name" must be a file name of letters, digits, ".", "_" or "-" '
                           f'(at most 128), not {json.dumps(spec.get("name"))}')
        # The flags and their values are checked by the grow command itself, on the worker: that
        # costs a parser per line, which 10,000 lines should not wait for here.
        job.argv, job.mesh = grow_argv(spec, base_dir)
        job.key = _job_key(job.argv, job.mesh)
    except Exception as exc:  # noqa: BLE001 - a bad line fails alone, whatever is wrong with it
        job.error = _describe_error(exc)
    return job


def read_spec(path: str) -> list[Job]:
    """One job per non-blank line of the spec; a name used twice is an error on the later lines."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read the spec {path}: {exc}") from None
    base_dir = os.path.dirname(os.path.abspath(path))
    jobs, first_line = [], {}
    for number, text in enumerate(lines, 1):
        if not text.strip():
            continue
        job = parse_line(number, text, base_dir)
        if job.name is not None and job.name in first_line:
            job.error = f"name {job.name!r} is already used on line {first_line[job.name]}"
            job.duplicate = True
        elif job.name is not None:
            first_line[job.name] = number
        jobs.append(job)
    if not jobs:
        raise UsageError(f"the spec {path} has no lines")
    return jobs


# ---------------------------------------------------------------------------------------------
# On a worker: one tree through the grow command's own code


def _parse_grow(flags):
    from .cli import parse
    return parse(["grow", *flags])


def _one_line(exc) -> str:
    return " ".join(s.strip() for s in str(exc).strip().splitlines() if s.strip()) or type(exc).__name__


def _describe_error(exc) -> str:
    """The message a user sees: the grow command's one line for bad input (what it exits 2 for),
    anything else marked as the bug it is."""
    if isinstance(exc, (TreeGrowthError, CliError)):
        return _one_line(exc)
    if isinstance(exc, OSError):  # a file that cannot be read or written
        return f"{exc.strerror or exc}: {exc.filename or ''}".rstrip(": ")
    return f"internal error: {type(exc).__name__}: {_one_line(exc)}"


def grow_one(argv, outputs, mesh_name=None, mesh_bytes=None) -> dict:
    """Grow one tree on this worker with the grow command's ``parse`` and ``run_grow``, and return
    its files as bytes.

    ``run_grow`` starts from a fresh factory scene, so a tree does not depend on the trees this
    worker grew before it. ``mesh_bytes`` is the crown file's content when the worker may not
    see the client's disk. Errors come back as a record, never raised: one bad tree must not cost
    Dask's retries (those are for workers that die).
    """
    from .cli import Outputs, run_grow
    start, cpu_start = time.perf_counter(), time.process_time()
    record = {"worker": f"{os.uname().nodename}:{os.getpid()}"}
    with tempfile.TemporaryDirectory(prefix="tree_growth_batch_") as tmp:
        files = None
        try:
            if mesh_bytes is not None:
                local_mesh = os.path.join(tmp, mesh_name)
                with open(local_mesh, "wb") as fh:
                    fh.write(mesh_bytes)
                argv = ["--mesh", local_mesh] + argv[2:] if argv[:1] == ["--mesh"] else argv
            paths = {kind: os.path.join(tmp, f"tree.{kind}") for kind in outputs}
            flags = [a for kind in outputs for a in (OUTPUT_FLAGS[kind], paths[kind])]
            args = _parse_grow(argv + flags + ["--quiet"])
            files = Outputs(args)
            info = run_grow(args, lambda message: None, files)
            data = {}
            for kind, path in paths.items():
                with open(path, "rb") as fh:
                    data[kind] = fh.read()
            record.update(status="ok", error=None, nodes=int(info["nodes"]),
                          stages={k: round(v, 4) for k, v in info.get("seconds", {}).items()}, files=data)
        except Exception as exc:  # noqa: BLE001 - every failure becomes this tree's record
            if files is not None:
                files.discard()
            record.update(status="error", error=_describe_error(exc), nodes=None)
    record["seconds"] = round(time.perf_counter() - start, 3)
    record["cpu_seconds"] = round(time.process_time() - cpu_start, 3)  # all of the worker's threads
    record["finished"] = round(time.time(), 3)  # wall clock (Unix time), to line up with other logs
    return record


#: the worker's one thread for bpy: Blender takes the thread that imports it as its main thread
#: and crashes when called from another, so bpy is imported and every tree grown on this one
BLENDER_EXECUTOR = "tree_growth-blender"


#: a script folder inside the bpy package, e.g. .../site-packages/bpy/5.2/scripts/modules
_BPY_SCRIPTS = re.compile(r"[/\\]bpy[/\\][0-9.]+[/\\]scripts([/\\]|$)")


def _import_blender():
    if "bpy" not in sys.modules:
        # A worker spawned by a process that has bpy already (a test run, a pipeline) inherits its
        # sys.path, where bpy's own script folders come first and hold a bpy/ that is only the
        # Python half of the module: importing that fails. Blender puts them back on import.
        sys.path[:] = [p for p in sys.path if not _BPY_SCRIPTS.search(p)]
    import bpy  # noqa: F401
    from . import cli  # noqa: F401


def _load_blender_plugin():
    from concurrent.futures import ThreadPoolExecutor

    from distributed import WorkerPlugin

    class BlenderWorker(WorkerPlugin):
        """Give each worker process one thread for Blender and import bpy on it, once, before the
        first tree. On a local cluster the worker's own output (Blender and its exporters print a
        lot) goes to a log file instead of over the progress bar."""

        name = "tree_growth-blender"

        def __init__(self, log_path=None):
            self.log_path = log_path

        async def setup(self, worker):
            import asyncio
            if self.log_path:
                fd = os.open(self.log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                os.close(fd)
            if BLENDER_EXECUTOR not in worker.executors:
                worker.executors[BLENDER_EXECUTOR] = ThreadPoolExecutor(1, thread_name_prefix=BLENDER_EXECUTOR)
            await asyncio.get_running_loop().run_in_executor(worker.executors[BLENDER_EXECUTOR], _import_blender)

    return BlenderWorker


# ---------------------------------------------------------------------------------------------
# Files and the manifest: atomic, so an interrupted run is never taken as done


def output_path(out_dir, name, kind) -> str:
    return os.path.join(out_dir, f"{name}.{kind}")


def write_atomic(path: str, data: bytes) -> None:
    """Write under a temporary name in the same folder, then rename: a reader sees all or nothing."""
    folder, base = os.path.split(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{base}{_PART}", dir=folder)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes private files; these are ordinary outputs
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def remove_partial_files(out_dir) -> None:
    """Left-overs of a run that was killed while writing."""
    for entry in os.listdir(out_dir):
        if entry.startswith(".") and _PART in entry:
            os.remove(os.path.join(out_dir, entry))


def read_manifest(out_dir) -> list[dict]:
    """The records of earlier runs; a line cut short by a kill is ignored."""
    path = os.path.join(out_dir, MANIFEST)
    records = []
    if os.path.exists(path):
        with open(path, encoding="utf-8") as fh:
            for text in fh:
                try:
                    record = json.loads(text)
                except ValueError:
                    continue
                if isinstance(record, dict):
                    records.append(record)
    return records


class Manifest:
    """Appends one record per finished tree (flushed to disk at once), and at the end rewrites the
    file with one record per line of the spec, in the spec's order."""

    def __init__(self, out_dir):
        self.path = os.path.join(out_dir, MANIFEST)
        self.fh = open(self.path, "a+b")
        if self.fh.tell() > 0:
            self.fh.seek(-1, os.SEEK_END)
            if self.fh.read(1) != b"\n":  # a line cut short by a kill: start on a fresh one
                self.fh.write(b"\n")

    def append(self, record) -> None:
        self.fh.write((json.dumps(record) + "\n").encode())
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def finish(self, records) -> None:
        self.fh.close()
        write_atomic(self.path, "".join(json.dumps(r) + "\n" for r in records).encode())


# ---------------------------------------------------------------------------------------------
# The terminal: a progress bar (or one line per tree when the output is not a terminal)


class Progress:
    """On a terminal: one bar, redrawn every second (so the clock runs while a long tree grows) and
    after every tree, with each failure printed above it. Elsewhere: one line per finished tree."""

    def __init__(self, total, stream=None, width=30):
        self.total, self.done, self.failed, self.width = total, 0, 0, width
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker = None

    @staticmethod
    def _clock(seconds) -> str:
        seconds = int(seconds)
        return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"

    def _bar(self) -> str:
        filled = int(self.width * self.done / max(self.total, 1))
        elapsed = time.perf_counter() - self.start
        left = self._clock(elapsed / self.done * (self.total - self.done)) if self.done else "?"
        return (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} trees, "
                f"{self.failed} failed, {self._clock(elapsed)} elapsed, ~{left} left")

    def _write(self, text):
        with self._lock:
            self.stream.write(text)
            self.stream.flush()

    def show(self):
        """Draw the bar and keep it ticking until ``close``."""
        if not self.tty:
            return
        self._write("\r\x1b[K" + self._bar())
        if self._ticker is None:
            def tick():
                while not self._stop.wait(1.0):
                    self._write("\r\x1b[K" + self._bar())
            self._ticker = threading.Thread(target=tick, name="tree_growth-progress", daemon=True)
            self._ticker.start()

    def advance(self, record):
        self.done += 1
        self.failed += record["status"] != "ok"
        label = record["name"] or f"line {record['line']}"
        if self.tty:
            failure = f"\r\x1b[K{label}: {record['error']}\n" if record["status"] != "ok" else ""
            self._write(failure + "\r\x1b[K" + self._bar())
        else:
            what = "ok" if record["status"] == "ok" else f"error: {record['error']}"
            self._write(f"[{self.done}/{self.total}] {label}: {what}\n")

    def close(self):
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
        if self.tty:
            self._write("\r\x1b[K" + self._bar() + "\n")


# ---------------------------------------------------------------------------------------------
# The run


def start_local_cluster(workers: int):
    """A cluster of ``workers`` processes with one thread each (bpy is one scene per process);
    numba's voxelizer threads share out the cores between them."""
    import logging

    from distributed import LocalCluster
    threads = max(1, (os.cpu_count() or 1) // workers)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0",  # any free port: batches side by side do not clash
                        silence_logs=logging.ERROR, env={"NUMBA_NUM_THREADS": str(threads)})


def _connect(scheduler, workers, log_path):
    from distributed import Client
    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="20s")
        else:
            cluster = start_local_cluster(workers)
            client = Client(cluster)
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler}: {exc}" if scheduler
                         else f"cannot start a local Dask cluster: {exc}") from None
    try:
        client.register_plugin(_load_blender_plugin()(None if scheduler else log_path))
    except Exception as exc:  # noqa: BLE001 - a worker without bpy or tree_growth
        client.close()
        if cluster is not None:
            cluster.close()
        raise UsageError(f"the Dask workers cannot run tree_growth: {_one_line(exc)}") from None
    return client, cluster


def _record(job, **fields) -> dict:
    record = {"line": job.line, "name": job.name, "status": "error", "error": job.error, "nodes": None,
              "seconds": 0.0, "key": job.key or None}
    record.update(fields)
    return record


def _done_before(job, previous, out_dir, outputs) -> dict | None:
    """The earlier ok record of this very tree, if all the wanted files are there."""
    record = previous.get((job.name, job.key))
    if record and all(os.path.isfile(output_path(out_dir, job.name, kind)) for kind in outputs):
        return dict(record, line=job.line, resumed=True)
    return None


def _store(job, result, out_dir, outputs) -> dict:
    """Files into place first, then the record: an ok record always has its files."""
    files = result.pop("files", None) or {}
    if result.get("status") == "ok":
        for kind in outputs:
            write_atomic(output_path(out_dir, job.name, kind), files[kind])
        result["outputs"] = [f"{job.name}.{kind}" for kind in outputs]
    else:  # no stale files of an earlier version of this tree next to an error record
        for kind in OUTPUT_FLAGS:
            if os.path.exists(output_path(out_dir, job.name, kind)):
                os.remove(output_path(out_dir, job.name, kind))
    return _record(job, **result)


def run_batch(spec_path, out_dir, workers=None, scheduler=None, outputs=DEFAULT_OUTPUTS, stream=None) -> int:
    """Grow every tree of the spec; returns the exit status (0 all ok, 1 some failed).
    Raises UsageError for a bad command (no spec, a folder that cannot be written, no scheduler)."""
    jobs = read_spec(spec_path)
    try:
        os.makedirs(out_dir, exist_ok=True)
        remove_partial_files(out_dir)
        manifest = Manifest(out_dir)
    except OSError as exc:
        raise UsageError(f"cannot write into {out_dir}: {exc}") from None
    previous = {(r.get("name"), r.get("key")): r for r in read_manifest(out_dir) if r.get("status") == "ok"}
    progress = Progress(len(jobs), stream)
    records, todo = {}, []
    for job in jobs:
        if job.error:  # a bad line fails alone, before any work
            record = _record(job) if job.duplicate or not job.name else _store(job, {}, out_dir, outputs)
            records[job.line] = record
            manifest.append(record)
            progress.advance(record)
        elif (record := _done_before(job, previous, out_dir, outputs)) is not None:
            records[job.line] = record
            progress.done += 1
        else:
            todo.append(job)
    try:
        if todo:
            _grow_on_dask(todo, out_dir, outputs, workers, scheduler, manifest, records, progress)
    finally:
        progress.close()
        manifest.finish([records[job.line] for job in jobs if job.line in records])
    failed = sum(r["status"] != "ok" for r in records.values())
    resumed = sum(bool(r.get("resumed")) for r in records.values())
    (stream or sys.stderr).write(
        f"{len(jobs)} trees: {len(jobs) - failed} ok ({resumed} from an earlier run), {failed} failed; "
        f"manifest {os.path.join(out_dir, MANIFEST)}\n")
    return 1 if failed else 0


def _grow_on_dask(todo, out_dir, outputs, workers, scheduler, manifest, records, progress):
    import dask
    from distributed import as_completed
    workers = min(workers or os.cpu_count() or 1, len(todo))  # never more workers than trees
    progress.show()
    client, cluster = _connect(scheduler, workers, os.path.join(out_dir, "workers.log"))
    try:
        crowns = {}  # on another machine the workers get the crown files from here, each sent once
        if scheduler:
            for path in {job.mesh for job in todo if job.mesh}:
                with open(path, "rb") as fh:
                    crowns[path] = client.scatter(fh.read(), broadcast=False)
        futures = {}
        with dask.annotate(executor=BLENDER_EXECUTOR):
            for job in todo:
                extra = (os.path.basename(job.mesh), crowns[job.mesh]) if job.mesh in crowns else ()
                future = client.submit(grow_one, job.argv, tuple(outputs), *extra,
                                       key=f"tree-{job.name}-{job.key}", pure=False)
                futures[future] = job
        for future in as_completed(futures):
            job = futures.pop(future)
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the tree killed worker after worker
                result = {"status": "error", "nodes": None,
                          "error": f"internal error: {type(exc).__name__}: {_one_line(exc)}"}
            record = _store(job, result, out_dir, outputs)
            records[job.line] = record
            manifest.append(record)
            progress.advance(record)
            future.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ---------------------------------------------------------------------------------------------
# The command


#: a local cluster's workers beyond this many a core only queue for the cores and fill the memory
MAX_WORKERS_PER_CORE = 4


def build_parser():
    parser = _Parser(prog="tree_growth batch",
                     description="Grow many trees from a JSON-lines spec, one tree a line, on a Dask cluster.")
    parser.add_argument("spec", metavar="SPEC.jsonl", help='one tree a line: {"name": "a", "primitive": "monkey", '
                        '"generator": "fractal", "seed": 3, "params": {"iterations": 6}}')
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for DIR/<name>.<ext> and manifest.jsonl")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    parser.add_argument("--outputs", default=",".join(DEFAULT_OUTPUTS), metavar="LIST",
                        help=f"comma-separated, of {', '.join(OUTPUT_FLAGS)} (default {','.join(DEFAULT_OUTPUTS)})")
    return parser


def parse_outputs(text) -> tuple:
    kinds = tuple(dict.fromkeys(k.strip().lower() for k in text.split(",") if k.strip()))
    bad = [k for k in kinds if k not in OUTPUT_FLAGS]
    if bad or not kinds:
        raise UsageError(f"--outputs: {', '.join(bad) or 'nothing'} is not an output; choose from "
                         f"{', '.join(OUTPUT_FLAGS)}")
    return kinds


def main(argv) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.workers is not None and args.workers < 1:
            raise UsageError("--workers must be 1 or more")
        if args.workers is not None and args.scheduler:
            raise UsageError("--workers is for the local cluster; an existing cluster (--scheduler) has its own")
        if args.workers is not None and args.workers > MAX_WORKERS_PER_CORE * (os.cpu_count() or 1):
            # each worker is a process with its own bpy (~300 MB): thousands would swamp the machine
            raise UsageError(f"--workers {args.workers} is more than {MAX_WORKERS_PER_CORE} a core "
                             f"(this machine has {os.cpu_count() or 1} cores)")
        outputs = parse_outputs(args.outputs)
        if not os.path.exists(args.spec):
            raise UsageError(f"no such spec file: {args.spec}")
        if not os.path.isfile(args.spec):  # a folder, a pipe or a device would be read for ever or fail oddly
            raise UsageError(f"the spec {args.spec} is not a regular file")
        return run_batch(args.spec, args.out, args.workers, args.scheduler, outputs)
    except (CliError, UsageError) as exc:
        print(f"tree_growth batch: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ntree_growth batch: interrupted; run the same command again to go on where it stopped",
              file=sys.stderr)
        return 130
