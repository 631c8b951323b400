"""A budget before the work: how many nodes, vertices and bytes a grow or a mesh will take.

``estimate_grow`` and ``estimate_mesh`` give upper bounds (tests hold them against real runs),
``check`` refuses one that would pass a limit sized to the machine (half the memory that is
free now), with the estimate in the message, so an absurd setting ends in one clear line
instead of swapping the machine or crashing Blender.
"""
from __future__ import annotations

import dataclasses

import math
import os
import sys
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .errors import TreeGrowthError
from .volume import INSIDE_SAMPLE_MOST

#: the share of the free memory one grow or one mesh may plan to use
FREE_MEMORY_SHARE = 0.5
#: used when the free memory cannot be read at all (an unknown OS)
FALLBACK_LIMIT_BYTES = 2 * 1024**3
#: lowest limit ever used: a nearly full machine still grows small trees
MIN_LIMIT_BYTES = 256 * 1024**2


# -- the machine ---------------------------------------------------------------------------
def _linux_available_bytes():
    try:
        with open("/proc/meminfo") as fh:
            fields = dict(line.split(":", 1) for line in fh if ":" in line)
    except OSError:
        return None
    for key in ("MemAvailable", "MemFree"):  # MemAvailable counts reclaimable page cache too
        if key in fields:
            try:
                return int(fields[key].split()[0]) * 1024
            except (ValueError, IndexError):
                continue
    return None


def _windows_available_bytes():
    import ctypes

    class MemoryStatus(ctypes.Structure):
        _fields_ = [("length", ctypes.c_ulong), ("load", ctypes.c_ulong),
                    ("total_phys", ctypes.c_ulonglong), ("avail_phys", ctypes.c_ulonglong),
                    ("total_page", ctypes.c_ulonglong), ("avail_page", ctypes.c_ulonglong),
                    ("total_virtual", ctypes.c_ulonglong), ("avail_virtual", ctypes.c_ulonglong),
                    ("avail_extended", ctypes.c_ulonglong)]

    status = MemoryStatus()
    status.length = ctypes.sizeof(MemoryStatus)
    if not ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
        return None
    return int(status.avail_phys)


def _posix_total_bytes():
    """Physical memory (macOS and other POSIX systems): the free share is not exposed cheaply."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def available_bytes() -> int | None:
    """Memory free for new work now, or None when the OS does not say."""
    try:
        if sys.platform.startswith("linux"):
            found = _linux_available_bytes()
            if found is not None:
                return found
        if sys.platform == "win32":
            return _windows_available_bytes()
        total = _posix_total_bytes()
        # macOS keeps most memory as reclaimable cache: a quarter of the total is a fair "free"
        return None if total is None else total // 4
    except Exception:  # noqa: BLE001 - a probe of the machine must never stop a grow
        return None


def memory_limit() -> int:
    """Bytes one grow or one mesh may plan to use: half the free memory (at least 256 MiB)."""
    free = available_bytes()
    if free is None:
        return FALLBACK_LIMIT_BYTES
    return max(int(free * FREE_MEMORY_SHARE), MIN_LIMIT_BYTES)


# -- estimates -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """Upper bounds of the work: what it makes and the peak memory it needs."""
    what: str
    nodes: int = 0
    vertices: int = 0
    triangles: int = 0
    bytes: int = 0

    def describe(self) -> str:
        parts = [f"{self.nodes:,} nodes"] if self.nodes else []
        if self.vertices:
            parts.append(f"{self.vertices:,} vertices, {self.triangles:,} triangles")
        return f"{self.what}: up to {', '.join(parts)}, about {_human(self.bytes)}"


def _human(n) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{int(n)} bytes"


def check(estimate: Estimate, limit_bytes=None) -> Estimate:
    """Return ``estimate`` if it fits, else raise TreeGrowthError quoting it and the limit."""
    if limit_bytes is not None and not (isinstance(limit_bytes, (int, float, np.integer, np.floating))
                                        and not isinstance(limit_bytes, bool) and limit_bytes >= 0
                                        and math.isfinite(limit_bytes)):
        raise TreeGrowthError(f"a memory limit is a number of bytes, not {limit_bytes!r}")
    limit = memory_limit() if limit_bytes is None else int(limit_bytes)
    if estimate.bytes > limit:
        raise TreeGrowthError(
            f"{estimate.describe()}, more than the {_human(limit)} this machine can spare "
            "(half its free memory): lower the settings that add nodes or mesh detail")
    return estimate


def _saturating(x) -> int:
    """int of a count that may be astronomically large (so the message stays readable)."""
    if not math.isfinite(x) or x > 2**62:
        return 2**62
    return max(int(math.ceil(x)), 0)


# -- growing -------------------------------------------------------------------------------
# Peak bytes per item, measured (peak RSS over a grow, see tests/core/test_budget.py) and
# rounded up: a node of any generator with its working copies, an attraction point or
# particle. FIXED covers numpy's temporaries and the allocator's slack on small trees.
BYTES_PER_NODE = 400
BYTES_PER_POINT = 400
FIXED_BYTES = 32 * 2**20
#: bytes per voxel of the crown's grid (inside or not) for the grids a generator derives from it.
#: Measured at detail 512 (134M cells, a 4 m ellipsoid unless said): space colonization 1.3 (the
#: crown's parts, its mask), the fractal 3.4-4.4 (a pocket's cells and its crowding grid, the
#: ellipsoid and the cluster of 7), particle flow 9.2 (its exit guide and the coarse copies)
BYTES_PER_CELL = {"space_colonization": 2, "fractal": 5, "particle_flow": 12}
#: bytes per inside cell the fractal and space colonization list (float64 centres and the rules'
#: per-cell temporaries: 72-96 bytes measured), for at most volume.INSIDE_SAMPLE_MOST cells: above
#: that they take every s-th (VoxelGrid.inside_sample). Listing them all took 3.5 GB at detail 512
BYTES_PER_LISTED_CELL = {"space_colonization": 100, "fractal": 100, "particle_flow": 0}


def _crown(volume):
    """(lower, upper corner, inside volume in m^3, voxel cells, voxel size) of a VoxelGrid or a
    (lo, hi) box (voxel size 0)."""
    if hasattr(volume, "occupied_bounds"):
        lo, hi = volume.occupied_bounds()
        return lo, hi, volume.volume, int(np.prod(volume.shape, dtype=np.int64)), float(volume.voxel_size)
    try:
        lo, hi = (np.asarray(c, dtype=np.float64).reshape(3) for c in volume)
    except (TypeError, ValueError):
        lo = hi = np.full(3, np.nan)  # (refused just below)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise TreeGrowthError("a crown box is (lower corner, upper corner) with upper above lower")
    return lo, hi, float(np.prod(hi - lo)), 0, 0.0


def _ground(lo, hi, voxel_size, trunk_length, ground=None):
    """The generators' own ground (generators/common.py), so the bound counts the same trunk."""
    from .generators.common import ground_height
    return ground_height(lo, hi, trunk_length, voxel_size, ground)


def estimate_grow(volume, generator="space_colonization", params=None) -> Estimate:
    """Upper bounds of the nodes and peak bytes of ``grow(volume, generator, **params)``.

    ``volume`` is the VoxelGrid to grow into, or a crown box (lower corner, upper corner).
    ``params`` a dict of overrides (validated like ``grow`` does) or a Params instance.
    """
    from .generators import GENERATORS, make_params
    if generator not in GENERATORS:
        make_params(generator)  # raises the registry's message
    if not (params is None or isinstance(params, (dict, GENERATORS[generator]))):
        raise TreeGrowthError(f"params are a dict of settings or the generator's Params, not {type(params).__name__}")
    p = params if isinstance(params, GENERATORS[generator]) else make_params(generator, **dict(params or {}))
    lo, hi, inside, cells, voxel_size = _crown(volume)
    ground = _ground(lo, hi, voxel_size, p.trunk_length, getattr(volume, "ground", None))
    nodes, points, extra = _GROW_BOUNDS[generator](p, lo, hi, inside, ground)
    if getattr(p, "reach_narrow_parts", False):  # core/reach.py's limbs into bare narrow parts
        from .reach import MOST_ADDED
        nodes += MOST_ADDED
    nodes = min(nodes, _node_cap(p))
    listed = min(inside / voxel_size**3, INSIDE_SAMPLE_MOST) if voxel_size > 0 else 0.0
    total = (BYTES_PER_NODE * nodes + BYTES_PER_POINT * points + BYTES_PER_CELL[generator] * cells
             + BYTES_PER_LISTED_CELL[generator] * listed + extra + FIXED_BYTES)
    return Estimate(f"growing with {generator.replace('_', ' ')}", nodes=_saturating(nodes),
                    bytes=_saturating(total))


def _node_cap(p):
    """The generator's own node cap, when its parameters have one."""
    for name in ("max_nodes", "max_branches"):
        cap = getattr(p, name, None)
        if cap is not None:
            return cap + 1
    return math.inf


def _space_colonization_bounds(p, lo, hi, inside, ground):
    size = float((hi - lo).max())
    spacing = min(p.kill_distance, p.min_branch_length) * size
    # the trunk's guide points run from the ground to the crown, one a spacing
    trunk_points = ((hi[2] - ground) + size) / spacing + 1
    # its search grid: half-radius cells over the points and the root, at most 4M of 28 bytes
    cell = p.influence_radius * size / 2.0
    extent = np.maximum(hi - lo, 0.0)
    extent[2] = hi[2] - min(lo[2], ground)
    grid = min(float(np.prod(extent / cell + 1.0)), 4_000_000)
    return p.max_nodes + 1, p.attraction_points + trunk_points, 28 * grid


def _fractal_bounds(p, lo, hi, inside, ground):
    from .generators import fractal
    p = fractal.resolve(p)
    size = float((hi - lo).max())
    shortest = p.min_length * size
    # the generator's own rule for its automatic iteration count (it reads only the volume)
    iterations = fractal.auto_iterations(SimpleNamespace(volume=inside), p, size)
    nodes = min(p.max_branches + 1, 2 + iterations * max(p.max_children, p.trunk_limbs))
    randoms = 12 * min(iterations, nodes) + 64 * (p.max_restarts + 1)  # 8 bytes each, doubled on a retry
    crowding = float(((hi - lo) / max(2.0 * shortest, 1e-300) + 2).prod())  # int32 + float32 cells
    return nodes, 0, 3 * 8 * randoms + 8 * crowding


def _particle_flow_bounds(p, lo, hi, inside, ground):
    size = float((hi - lo).max())
    step = p.min_branch_length * (size / 3.0 if p.scale_to_crown else 1.0)
    # every particle lays at most one node a step; merges add one per particle lost; the
    # trunk runs from where the last particle ends (inside the crown unless it may rise)
    # down to the ground, one node a step
    top = hi[2] + (size if p.rising else 0.0)
    trunk = (top - ground) / step + 1
    nodes = p.particle_count * (p.max_iterations + 2) + trunk
    return nodes, p.particle_count * 2, 0.0


_GROW_BOUNDS = {"space_colonization": _space_colonization_bounds, "fractal": _fractal_bounds,
                "particle_flow": _particle_flow_bounds}


def check_grow(volume, generator="space_colonization", params=None, limit_bytes=None) -> Estimate:
    """``check(estimate_grow(...))``: call before growing."""
    return check(estimate_grow(volume, generator, params), limit_bytes)


# -- the tree's mesh ------------------------------------------------------------------------
# Measured (peak RSS while evaluating the tree object, tests/blender/test_fuzz_blender.py) on
# chain-layout trees of 1,500 to 6,000 branches at 4 to 24 sides and 1 to 16 rings with the
# built-in leaves: 190 to 290 bytes a vertex after 20 a corner, rounded up with room; the
# viewport's draw buffers add about a float position, normal and UV per face corner.
BYTES_PER_VERTEX = 320
BYTES_PER_CORNER = 32
VIEWPORT_BYTES_PER_CORNER = 32
BYTES_PER_BRANCH = 1000
#: the built-in leaf (blender/geometry_nodes.py ``_builtin_leaf``): a 4 x 3 grid whose stalk
#: and tip rows merge to one vertex each: 8 vertices, 2 quads + 4 triangles (8 triangles, 20 corners)
LEAF_VERTICES = 8
LEAF_TRIANGLES = 8
LEAF_CORNERS = 20


@dataclass(frozen=True)
class TreeCounts:
    """What the tree's mesh size depends on, read off a Skeleton (``tree_counts``).

    ``chains``: limbs of the chain layout (core/chains.py), one tube each; ``trunk_edges``:
    spans of the trunk's chain (it gets up to ``chains.TRUNK_MAX_RESOLUTION`` rings a span
    for the flare); ``leaf_edges`` / ``leaf_length``: the edges thin enough for leaves at
    ``leaf_reach`` and their total length in metres; ``spans``: the chains' edges (a branch
    each, plus the spans a thick lateral runs inside its parent; None: one per branch).
    """
    nodes: int
    chains: int
    trunk_edges: int
    leaf_edges: int = 0
    leaf_length: float = 0.0
    spans: int | None = None
    extent: float = 0.0  # the tree's largest side: what automatic leaves scale with, unless told the crown's
    bough_chains: int = 0  # limbs but the trunk whose tube is a bough's (chains.tube_classes: more sides)
    bough_spans: int = 0  # their edges


def tree_counts(skeleton, leaf_reach=4.0) -> TreeCounts:
    """The counts of ``skeleton``'s mesh at ``leaf_reach`` (``Look.leaf_reach``): O(nodes), no mesh."""
    from . import chains
    parents = np.ascontiguousarray(skeleton.parents, dtype=np.int32)
    n = len(parents)
    if n < 2:
        return TreeCounts(nodes=n, chains=0, trunk_edges=0)
    layout = chains.chain_layout(parents, skeleton.radii, positions=skeleton.positions)
    # the geometry nodes read an edge's twig measure as the mean of its two vertices' (float32)
    twig = chains.twig_measure(parents)
    child = np.arange(1, n)
    edge_twig = 0.5 * (twig[child] + twig[parents[child]])
    thin = child[edge_twig <= float(leaf_reach) * (1.0 + 1e-5) + 1e-5]
    pos = np.asarray(skeleton.positions, dtype=np.float64)
    length = float(np.linalg.norm(pos[thin] - pos[parents[thin]], axis=1).sum()) if len(thin) else 0.0
    tube = chains.tube_classes(layout, skeleton.radii)[layout.offsets[1:-1]]  # each chain but the trunk's
    bough = np.flatnonzero(tube == chains.BOUGH) + 1
    return TreeCounts(nodes=n, chains=layout.chain_count, trunk_edges=int(layout.offsets[1] - layout.offsets[0] - 1),
                      leaf_edges=len(thin), leaf_length=length, spans=len(layout.edges),
                      extent=float(np.ptp(pos, axis=0).max()), bough_chains=len(bough),
                      bough_spans=int((layout.offsets[bough + 1] - layout.offsets[bough] - 1).sum()))


def _detail_share(detail):
    from .look import DETAIL_LEVELS
    if isinstance(detail, str):
        if detail not in DETAIL_LEVELS:
            raise TreeGrowthError(f"detail must be one of {', '.join(DETAIL_LEVELS)}, not {detail!r}")
        return DETAIL_LEVELS[detail]
    return min(max(float(detail), 0.02), 1.0)


def estimate_mesh(tree, look=None, sides=None, rings=None, leaf_vertices=LEAF_VERTICES,
                  leaf_triangles=LEAF_TRIANGLES, leaf_corners=LEAF_CORNERS, viewport=True) -> Estimate:
    """Upper bounds of the tree object's evaluated mesh (bark and leaves).

    ``tree`` is a Skeleton (with its radii) or its ``TreeCounts``; ``look`` a ``core.look.Look``
    (the defaults when None; a Skeleton's leaf edges are read at its ``leaf_reach``);
    ``sides`` / ``rings`` override the look's (any count, so absurd ones can be estimated).
    The leaves are the built-in leaf's unless ``leaf_*`` say otherwise (a Leaf Object's counts).

    Chain layout (blender/geometry_nodes.py): every limb is one Bézier tube with at most
    ``rings`` evaluated points a span (the trunk up to the flare's
    ``TRUNK_MAX_RESOLUTION``) plus its last point, a ring of ``sides`` vertices each,
    two capped ends; each edge thin enough gets at most density x length + 1 leaves.
    Dropping nodes at a lower level of detail only makes fewer.
    """
    from .chains import BOUGH_SIDES, TRUNK_MAX_RESOLUTION
    from .look import Look, make_look, with_auto_leaves
    look = Look() if look is None else look
    counts = tree if isinstance(tree, TreeCounts) else tree_counts(tree, look.leaf_reach)
    if look.leaf_density == 0 or look.leaf_size == 0:  # automatic, as the tree object works it out
        look = make_look(**with_auto_leaves(dataclasses.asdict(look), counts.extent))
    root = math.sqrt(_detail_share(look.detail))
    sides = look.sides if sides is None else sides
    rings = look.rings if rings is None else rings
    if not all(isinstance(n, (int, float, np.integer, np.floating)) and not isinstance(n, bool)
               and math.isfinite(n) for n in (sides, rings)) or int(sides) < 3 or int(rings) < 1:
        raise TreeGrowthError(f"a tube needs at least 3 sides and 1 ring (got {sides} and {rings})")
    # the geometry nodes round sides x sqrt(detail) (at least 3) and rings x sqrt(detail) (at least 1)
    sides = max(int(math.floor(int(sides) * root + 0.5 + 1e-9)), 3)
    rings = max(int(math.floor(int(rings) * root + 0.5 + 1e-9)), 1)
    branches = max(counts.nodes - 1, 0)
    spans = branches if counts.spans is None else max(int(counts.spans), branches)
    chain_count = counts.chains
    trunk = min(counts.trunk_edges, branches)
    ring_count = (spans - trunk) * rings + trunk * max(rings, TRUNK_MAX_RESOLUTION) + chain_count
    if look.leaves and look.leaf_density > 0:
        density = float(look.leaf_density) * root
        leaves = _saturating(density * counts.leaf_length * (1.0 + 1e-6) + counts.leaf_edges)
    else:
        leaves = 0
    quads = (ring_count - chain_count) * sides
    cap_faces = 2 * chain_count
    vertices = ring_count * sides + leaves * int(leaf_vertices)
    triangles = 2 * quads + cap_faces * (sides - 2) + leaves * int(leaf_triangles)
    corners = 4 * quads + cap_faces * sides + leaves * int(leaf_corners)
    # a bough's tube (but the trunk's) has more sides: its rings' extra vertices, quads and cap corners
    extra = max(int(math.floor(sides * BOUGH_SIDES + 0.5 + 1e-9)), sides) - sides
    bough_rings = int(counts.bough_spans) * rings + int(counts.bough_chains)
    vertices += bough_rings * extra
    triangles += 2 * (bough_rings - int(counts.bough_chains)) * extra + 2 * int(counts.bough_chains) * extra
    corners += 4 * (bough_rings - int(counts.bough_chains)) * extra + 2 * int(counts.bough_chains) * extra
    per_corner = BYTES_PER_CORNER + (VIEWPORT_BYTES_PER_CORNER if viewport else 0)
    total = BYTES_PER_VERTEX * vertices + per_corner * corners + BYTES_PER_BRANCH * branches + FIXED_BYTES
    return Estimate("the tree's mesh", nodes=counts.nodes, vertices=vertices, triangles=triangles,
                    bytes=_saturating(total))


def check_mesh(tree, look=None, limit_bytes=None, **overrides) -> Estimate:
    """``check(estimate_mesh(tree, look, ...))``: call before building or rebuilding the tree's mesh."""
    return check(estimate_mesh(tree, look, **overrides), limit_bytes)
