"""Mesh -> VoxelGrid: solid voxelization by counting ray crossings along grid columns.

Every cell centre casts a ray along one axis. All cells of a column share that ray, so a
triangle is binned to the columns under its 2-D bounding box and tested once per column
with edge functions; the test also gives the depth where the triangle crosses the column.

- ``mode="parity"``: the thesis' method, z columns only; a cell is inside when an odd
  number of crossings lies below its centre (the same as "above" on a closed mesh).
  Sorting a column's crossing depths and filling alternate runs replaces the thesis'
  per-cell count.
- ``mode="robust"`` (default): signed crossings, +1 or -1 by the triangle's orientation,
  summed along x, y and z columns. Per axis a cell is inside where that sum (the winding
  number) is non-zero, so intersecting closed parts become their union; a cell is inside
  when at least two of the three axes agree, so a hole, which streaks along the one axis
  whose rays pass through it, is outvoted.

Work is split into slabs of a few grid layers, one slab per parallel task: each slab
collects the triangles over it, fills a cache-sized buffer and writes its part of the
grid once. Coordinates are grid units: cell (i, j, k) has its centre at (i+.5, j+.5, k+.5).
"""
from __future__ import annotations

import numba
import numpy as np
from numba import prange

from .volume import VoxelGrid

MIN_RESOLUTION, MAX_RESOLUTION = 64, 1024
MARGIN_CELLS = 1                      # empty cells around the mesh on every side
MEMORY_LIMIT_BYTES = 2 * 1024**3      # refuse grids whose working memory would exceed this
_SLAB_BUFFER_CELLS = 1 << 19          # per-slab buffer size: fits a core's L2 cache
_SLIVER_SIN2 = 1e-20                  # sin^2 of a triangle's angle below which it has no area
MODES = ("robust", "parity")

# Ray axis a, slab axis s and the other in-plane axis t, per pass. z goes first because
# its columns are contiguous in memory; x goes last because it writes the final vote.
_Z_PASS = (0, 1, 2)  # (s, t, a)
_Y_PASS = (0, 2, 1)
_X_PASS = (1, 2, 0)


# -- triangle geometry --------------------------------------------------------------------
@numba.njit(cache=True, nogil=True, inline="always")
def _is_sliver(g, i0, i1, i2):
    """Zero-area in 3-D (repeated vertex or collinear): such a triangle crosses nothing."""
    if i0 == i1 or i1 == i2 or i0 == i2:
        return True
    e1x, e1y, e1z = g[i1, 0] - g[i0, 0], g[i1, 1] - g[i0, 1], g[i1, 2] - g[i0, 2]
    e2x, e2y, e2z = g[i2, 0] - g[i0, 0], g[i2, 1] - g[i0, 1], g[i2, 2] - g[i0, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    n2 = nx * nx + ny * ny + nz * nz
    return n2 <= _SLIVER_SIN2 * (e1x * e1x + e1y * e1y + e1z * e1z) * (e2x * e2x + e2y * e2y + e2z * e2z)


@numba.njit(cache=True, nogil=True)
def _setup_triangle(g, tri, s, t, a, p):
    """Edge-function coefficients of a triangle projected on the (s, t) plane, into ``p``.

    Returns the triangle's orientation (+1 / -1) on that plane, 0 when it is edge-on.
    Per edge e (opposite vertex e) p holds [au, av, du, dv, sign, tie], then p[18:21]
    the vertices' depths along a. Each edge is evaluated from its lexicographically
    smaller endpoint, so two triangles sharing an edge compute bit-identical values of
    opposite sign: a ray can never slip between them or hit both.
    """
    i0, i1, i2 = tri[0], tri[1], tri[2]
    ids = (i0, i1, i2)
    # orientation from edge 2 (v0 -> v1) evaluated at v2, with the same canonical formula
    orient = 0.0
    for e in range(3):
        ip = ids[(e + 1) % 3]
        iq = ids[(e + 2) % 3]
        pu, pv = g[ip, s], g[ip, t]
        qu, qv = g[iq, s], g[iq, t]
        if pu < qu or (pu == qu and pv < qv):
            au, av, du, dv, c = pu, pv, qu - pu, qv - pv, 1.0
        else:
            au, av, du, dv, c = qu, qv, pu - qu, pv - qv, -1.0
        p[6 * e + 0] = au
        p[6 * e + 1] = av
        p[6 * e + 2] = du
        p[6 * e + 3] = dv
        p[6 * e + 4] = c
        if e == 2:  # edge v0 -> v1 at v2: twice the signed area
            iw = ids[2]
            orient = c * (du * (g[iw, t] - av) - dv * (g[iw, s] - au))
    if orient == 0.0:
        return 0
    o = 1.0 if orient > 0.0 else -1.0
    for e in range(3):
        sg = p[6 * e + 4] * o
        p[6 * e + 4] = sg
        # Tie rule for a column exactly on this edge: it counts when the triangle's inside
        # lies towards +s (then +t) of the edge, i.e. as if the ray were shifted by an
        # infinitesimal (eps, eps^2). That is a consistent symbolic perturbation, so a ray
        # through a shared edge or a shared vertex is counted exactly once (a top-left rule).
        nu, nv = sg * p[6 * e + 2], sg * p[6 * e + 3]
        p[6 * e + 5] = 1.0 if (nv < 0.0 or (nv == 0.0 and nu > 0.0)) else 0.0
    p[18] = g[i0, a]
    p[19] = g[i1, a]
    p[20] = g[i2, a]
    return 1 if o > 0.0 else -1


@numba.njit(cache=True, nogil=True, inline="always")
def _edge_weight(p, e, pu, pv):
    """Normalised edge function: > 0 inside, -1 when the point is outside this edge."""
    b = 6 * e
    w = p[b + 4] * (p[b + 2] * (pv - p[b + 1]) - p[b + 3] * (pu - p[b + 0]))
    if w > 0.0 or (w == 0.0 and p[b + 5] != 0.0):
        return w
    return -1.0


@numba.njit(cache=True, nogil=True, inline="always")
def _first_cell_above(p, pu, pv):
    """Index of the first cell whose centre lies beyond the crossing, -1 for no crossing."""
    w0 = _edge_weight(p, 0, pu, pv)
    if w0 < 0.0:
        return -1
    w1 = _edge_weight(p, 1, pu, pv)
    if w1 < 0.0:
        return -1
    w2 = _edge_weight(p, 2, pu, pv)
    if w2 < 0.0:
        return -1
    total = w0 + w1 + w2
    if total <= 0.0:
        return -1
    depth = (w0 * p[18] + w1 * p[19] + w2 * p[20]) / total
    # a centre exactly at the crossing depth counts as below it, consistently
    k = int(np.floor(depth - 0.5)) + 1
    return max(k, 0)


@numba.njit(cache=True, nogil=True, inline="always")
def _column_range(lo, hi, n):
    """Columns whose centre (c + .5) lies within [lo, hi], clipped to [0, n)."""
    c0 = max(int(np.ceil(lo - 0.5)), 0)
    c1 = min(int(np.floor(hi - 0.5)), n - 1)
    return c0, c1


# -- binning triangles to slabs ------------------------------------------------------------
@numba.njit(cache=True, nogil=True, parallel=True)
def _triangle_slabs(g, tris, keep, s, t, width, n_s, n_t, slab_lo, slab_hi):
    """First and last slab over which each triangle crosses a column (hi < lo: none)."""
    for i in prange(tris.shape[0]):
        slab_lo[i], slab_hi[i] = 0, -1
        if not keep[i]:
            continue
        i0, i1, i2 = tris[i, 0], tris[i, 1], tris[i, 2]
        t0, t1 = _column_range(min(g[i0, t], g[i1, t], g[i2, t]), max(g[i0, t], g[i1, t], g[i2, t]), n_t)
        if t1 < t0:
            continue
        s0, s1 = _column_range(min(g[i0, s], g[i1, s], g[i2, s]), max(g[i0, s], g[i1, s], g[i2, s]), n_s)
        if s1 < s0 or _is_sliver(g, i0, i1, i2):
            continue
        slab_lo[i], slab_hi[i] = s0 // width, s1 // width


@numba.njit(cache=True, nogil=True)
def _slab_lists(slab_lo, slab_hi, n_slabs):
    """CSR (start, triangle ids) of the triangles over each slab."""
    start = np.zeros(n_slabs + 1, np.int64)
    for i in range(slab_lo.shape[0]):
        for b in range(slab_lo[i], slab_hi[i] + 1):
            start[b + 1] += 1
    for b in range(n_slabs):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    items = np.empty(start[n_slabs], np.int32)
    for i in range(slab_lo.shape[0]):
        for b in range(slab_lo[i], slab_hi[i] + 1):
            items[fill[b]] = i
            fill[b] += 1
    return start, items


# -- z pass: crossing lists per column, filled by runs -------------------------------------
@numba.njit(cache=True, nogil=True)
def _z_slab(g, tris, items, q0, q1, x0, x1, ny, nz, signed, out):
    """Fill out[x0:x1] from the crossings of the slab's triangles; returns inside cells."""
    ncol = (x1 - x0) * ny
    cap = max(64, 4 * (q1 - q0))
    col = np.empty(cap, np.int32)
    dep = np.empty(cap, np.int32)
    sgn = np.empty(cap, np.int8)
    n = 0
    p = np.empty(21)
    for q in range(q0, q1):
        tri = tris[items[q]]
        o = _setup_triangle(g, tri, 0, 1, 2, p)
        if o == 0:
            continue
        xa, xb = _column_range(min(g[tri[0], 0], g[tri[1], 0], g[tri[2], 0]), max(g[tri[0], 0], g[tri[1], 0], g[tri[2], 0]), x1)
        ya, yb = _column_range(min(g[tri[0], 1], g[tri[1], 1], g[tri[2], 1]), max(g[tri[0], 1], g[tri[1], 1], g[tri[2], 1]), ny)
        for cx in range(max(xa, x0), xb + 1):
            for cy in range(ya, yb + 1):
                k = _first_cell_above(p, cx + 0.5, cy + 0.5)
                if k < 0 or k >= nz:
                    continue
                if n == cap:
                    cap *= 2
                    col2, dep2, sgn2 = np.empty(cap, np.int32), np.empty(cap, np.int32), np.empty(cap, np.int8)
                    col2[:n], dep2[:n], sgn2[:n] = col[:n], dep[:n], sgn[:n]
                    col, dep, sgn = col2, dep2, sgn2
                col[n] = (cx - x0) * ny + cy
                dep[n] = k
                sgn[n] = o
                n += 1
    # group crossings by column (counting sort), then sort each column's few by depth
    start = np.zeros(ncol + 1, np.int64)
    for i in range(n):
        start[col[i] + 1] += 1
    for c in range(ncol):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    kk = np.empty(n, np.int32)
    ss = np.empty(n, np.int8)
    for i in range(n):
        j = fill[col[i]]
        kk[j], ss[j] = dep[i], sgn[i]
        fill[col[i]] += 1
    inside = 0
    for c in range(ncol):
        base = (x0 * ny + c) * nz
        lo, hi = start[c], start[c + 1]
        for i in range(lo + 1, hi):  # insertion sort: a column has a handful of crossings
            kv, sv = kk[i], ss[i]
            j = i - 1
            while j >= lo and kk[j] > kv:
                kk[j + 1], ss[j + 1] = kk[j], ss[j]
                j -= 1
            kk[j + 1], ss[j + 1] = kv, sv
        state, pos = 0, 0
        for i in range(lo, hi + 1):
            end = kk[i] if i < hi else nz
            value = (1 if state != 0 else 0) if signed else (state & 1)
            if end > pos:
                out[base + pos:base + end] = value
                inside += value * (end - pos)
                pos = end
            if i < hi:
                state = state + ss[i] if signed else state ^ 1
    return inside


@numba.njit(cache=True, nogil=True, parallel=True)
def _z_pass(g, tris, start, items, width, nx, ny, nz, signed, out):
    n_slabs = start.shape[0] - 1
    inside = np.zeros(n_slabs, np.int64)
    for b in prange(n_slabs):
        x0 = b * width
        inside[b] = _z_slab(g, tris, items, start[b], start[b + 1], x0, min(x0 + width, nx), ny, nz, signed, out)
    return inside.sum()


# -- x and y passes: signed deltas in a dense slab buffer, prefix-summed along the ray ------
@numba.njit(cache=True, nogil=True)
def _dense_slab(g, tris, items, q0, q1, s, t, a, s0, s1, dims, final, out):
    """Vote of one slab of the x or y pass added into ``out``; returns inside cells if final.

    The buffer has the grid's axis order with the slab axis cut to [s0, s1); a triangle
    adds its sign at the first cell beyond its crossing, and a prefix sum along the ray
    axis turns those deltas into winding numbers (int8: sums wrap modulo 256, so only a
    multiple of 256 nested layers could read as outside).
    """
    w = s1 - s0
    n_t, n_a = dims[t], dims[a]
    shape = [dims[0], dims[1], dims[2]]
    shape[s] = w
    str_ = [shape[1] * shape[2], shape[2], 1]
    str_s, str_t, str_a = str_[s], str_[t], str_[a]
    buf = np.zeros(shape[0] * shape[1] * shape[2], np.int8)
    p = np.empty(21)
    for q in range(q0, q1):
        tri = tris[items[q]]
        o = _setup_triangle(g, tri, s, t, a, p)
        if o == 0:
            continue
        sa, sb = _column_range(min(g[tri[0], s], g[tri[1], s], g[tri[2], s]), max(g[tri[0], s], g[tri[1], s], g[tri[2], s]), s1)
        ta, tb = _column_range(min(g[tri[0], t], g[tri[1], t], g[tri[2], t]), max(g[tri[0], t], g[tri[1], t], g[tri[2], t]), n_t)
        for cs in range(max(sa, s0), sb + 1):
            for ct in range(ta, tb + 1):
                k = _first_cell_above(p, cs + 0.5, ct + 0.5)
                if 0 <= k < n_a:
                    buf[(cs - s0) * str_s + k * str_a + ct * str_t] += o
    # prefix sum along a, seen as (outer, n_a, inner) with contiguous inner rows
    inner = str_a
    outer = buf.shape[0] // (n_a * inner)
    for ob in range(outer):
        for k in range(1, n_a):
            cur = (ob * n_a + k) * inner
            for qq in range(cur, cur + inner):
                buf[qq] += buf[qq - inner]
    # the slab's cells in out: blocks of `block` contiguous bytes
    plane = dims[1] * dims[2]
    if s == 0:
        n_blocks, block, out0, out_step = 1, buf.shape[0], s0 * plane, 0
    else:
        n_blocks, block, out0, out_step = dims[0], w * dims[2], s0 * dims[2], plane
    inside = 0
    for bl in range(n_blocks):
        ob = out0 + bl * out_step
        bb = bl * block
        if final:
            for qq in range(block):
                v = 1 if out[ob + qq] + (buf[bb + qq] != 0) >= 2 else 0
                out[ob + qq] = v
                inside += v
        else:
            for qq in range(block):
                out[ob + qq] += buf[bb + qq] != 0
    return inside


@numba.njit(cache=True, nogil=True, parallel=True)
def _dense_pass(g, tris, start, items, width, s, t, a, dims, final, out):
    n_slabs = start.shape[0] - 1
    inside = np.zeros(n_slabs, np.int64)
    for b in prange(n_slabs):
        s0 = b * width
        inside[b] = _dense_slab(g, tris, items, start[b], start[b + 1], s, t, a, s0, min(s0 + width, dims[s]), dims, final, out)
    return inside.sum()


# -- duplicates -----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _sorted3(a, b, c):
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    return a, b, c


@numba.njit(cache=True, nogil=True)
def _first_occurrences(tris, n_vertices):
    """False for every triangle whose vertex set (either winding) appeared earlier.

    Triangles are bucketed by their smallest vertex index (a counting sort, linear time);
    duplicates can only share a bucket, and buckets are small.
    """
    m = tris.shape[0]
    keep = np.ones(m, np.bool_)
    start = np.zeros(n_vertices + 1, np.int64)
    for i in range(m):
        lo, _, _ = _sorted3(tris[i, 0], tris[i, 1], tris[i, 2])
        start[lo + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    order = np.empty(m, np.int64)
    key = np.empty(m, np.int64)
    for i in range(m):
        lo, mid, hi = _sorted3(tris[i, 0], tris[i, 1], tris[i, 2])
        j = fill[lo]
        order[j] = i
        key[j] = np.int64(mid) * n_vertices + hi
        fill[lo] += 1
    for v in range(n_vertices):
        b0, b1 = start[v], start[v + 1]
        if b1 - b0 < 2:
            continue
        if b1 - b0 <= 32:
            for i in range(b0 + 1, b1):
                for j in range(b0, i):
                    if key[j] == key[i]:
                        keep[order[i]] = False
                        break
        else:  # a big fan: sort its keys (stable, so the first occurrence stays first)
            rank = np.argsort(key[b0:b1], kind="mergesort")
            for r in range(1, b1 - b0):
                if key[b0 + rank[r]] == key[b0 + rank[r - 1]]:
                    keep[order[b0 + rank[r]]] = False
    return keep


# -- driver ---------------------------------------------------------------------------------
def _validated_mesh(vertices, triangles):
    v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an (n, 3) array, got shape {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must be an (m, 3) array of vertex indices, got shape {t.shape}")
    if len(v) == 0 or len(t) == 0:
        raise ValueError(f"the mesh is empty ({len(v)} vertices, {len(t)} triangles): nothing to voxelize")
    if not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangle indices must be integers, got {t.dtype}")
    if t.dtype not in (np.int32, np.int64):
        t = t.astype(np.int64)
    t = np.ascontiguousarray(t)
    bad = int(np.count_nonzero(~np.isfinite(v)))
    if bad:
        raise ValueError(f"the mesh has {bad} NaN or infinite vertex coordinates")
    lo, hi = int(t.min()), int(t.max())
    if lo < 0 or hi >= len(v):
        raise ValueError(f"triangle indices must lie in [0, {len(v) - 1}], found {lo} to {hi}")
    return v, t


def _grid_frame(vertices, resolution):
    """(origin, voxel_size, dims): ``resolution`` cubic cells along the longest bbox side."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    extent = hi - lo
    if not np.all(extent > 0.0):
        raise ValueError(f"the mesh is flat (bounding box {extent.tolist()}): it has no volume to voxelize")
    voxel = float(extent.max()) / resolution
    inner = np.maximum(np.ceil(extent / voxel - 1e-6).astype(np.int64), 1)
    dims = inner + 2 * MARGIN_CELLS
    origin = (lo + hi) / 2.0 - dims * voxel / 2.0
    return origin, voxel, tuple(int(d) for d in dims)


def working_bytes(dims, n_vertices, n_triangles) -> int:
    """Estimated peak memory of a voxelization: the grid, per-mesh arrays and slab buffers."""
    cells = int(np.prod(np.asarray(dims, dtype=np.int64)))
    per_thread = 4 * _SLAB_BUFFER_CELLS + 16 * max(dims) ** 2
    return cells + 32 * n_vertices + 48 * n_triangles + numba.get_num_threads() * per_thread


def _slab_width(dims, s):
    plane = dims[0] * dims[1] * dims[2] // dims[s]
    return int(min(dims[s], max(1, _SLAB_BUFFER_CELLS // plane)))


def _binned(g, tris, keep, axes, dims):
    s, t, _ = axes
    width = _slab_width(dims, s)
    n_slabs = -(-dims[s] // width)
    slab_lo = np.empty(len(tris), np.int32)
    slab_hi = np.empty(len(tris), np.int32)
    _triangle_slabs(g, tris, keep, s, t, width, dims[s], dims[t], slab_lo, slab_hi)
    start, items = _slab_lists(slab_lo, slab_hi, n_slabs)
    return width, start, items


def voxelize(vertices, triangles, resolution=256, mode="robust") -> VoxelGrid:
    """Solid occupancy grid of a triangle mesh.

    ``vertices`` (n, 3) float, ``triangles`` (m, 3) integer indices. ``resolution`` cubic
    cells span the longest side of the vertices' bounding box, plus one empty cell of
    margin on every side; shorter sides get fewer cells. ``mode`` is "robust" (default,
    for real, possibly open or self-intersecting meshes) or "parity" (the thesis'
    one-axis method; exact on closed meshes, streaks through holes).

    Zero-area triangles are skipped. A triangle whose vertex indices repeat an earlier
    one, in either winding, is dropped in both modes: one surface listed twice is still
    one surface (parity would otherwise cancel the pair into a hole, signed counting
    would count it twice). A two-sided sheet is thus one-sided; the vote absorbs it.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an integer, got {resolution!r}")
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise ValueError(f"resolution must lie between {MIN_RESOLUTION} and {MAX_RESOLUTION}, got {resolution}")
    v, tris = _validated_mesh(vertices, triangles)
    origin, voxel, dims = _grid_frame(v, int(resolution))
    need = working_bytes(dims, len(v), len(tris))
    if need > MEMORY_LIMIT_BYTES:
        raise ValueError(
            f"a {dims[0]}x{dims[1]}x{dims[2]} grid needs about {need / 2**30:.2f} GiB of working memory, "
            f"more than the {MEMORY_LIMIT_BYTES / 2**30:.2f} GiB limit: lower the resolution"
        )
    g = (v - origin) * (1.0 / voxel)
    keep = _first_occurrences(tris, len(v))
    out = np.empty(dims, np.uint8)
    flat = out.reshape(-1)
    robust = mode == "robust"
    with numba.parallel_chunksize(1):  # slabs differ in work: hand them out one at a time
        width, start, items = _binned(g, tris, keep, _Z_PASS, dims)
        inside = _z_pass(g, tris, start, items, width, dims[0], dims[1], dims[2], robust, flat)
        if robust:
            dims_arr = np.array(dims, np.int64)
            for axes, final in ((_Y_PASS, False), (_X_PASS, True)):
                width, start, items = _binned(g, tris, keep, axes, dims)
                inside = _dense_pass(g, tris, start, items, width, *axes, dims_arr, final, flat)
    if inside == 0:
        raise ValueError(
            f"the voxelized mesh is empty at resolution {resolution}: it encloses no cell centre "
            "(an open sheet, or parts thinner than a voxel)"
        )
    return VoxelGrid(out.view(np.bool_), origin, voxel)
