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
  whose rays pass through it, is outvoted. A ray whose sum is not back to zero past the
  mesh passed through a hole; a cell needs one closed ray among its two, so an open sheet
  at a slant (a tilted plane) encloses nothing instead of the wedge to the grid's corner. The sums come from signed deltas in a dense
  buffer, prefix-summed along the ray; one kernel serves all three axes.

Work is split into slabs of a few grid layers, one slab per parallel task: each slab
collects the triangles over it, fills a cache-sized buffer and writes its part of the
grid once. Coordinates are grid units: cell (i, j, k) has its centre at (i+.5, j+.5, k+.5).

First-run compile time is part of the design (a Blender user waits for it on the first
Grow Tree): the parallel tasks run on a Python thread pool over GIL-free serial kernels
instead of numba ``parallel=True`` loops, each mode compiles only the kernels it uses,
and kernels avoid numpy calls that pull in large compile-time machinery (slice copies,
np.argsort, array expressions).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor, wait

import numba
import numpy as np

from .budget import memory_limit
from .errors import TreeGrowthError
from .volume import VoxelGrid

# 512 at most: a finer grid gains nothing a tree shows (a 3 m crown's cells are 6 mm at 512, finer than
# any twig's spacing) and the grow's working memory passes what a workstation has (measured on a 4 m
# crown at 512: particle flow peaks at 1.2 GB, the fractal 0.5 GB; 1024 has 8x the cells)
MIN_RESOLUTION, MAX_RESOLUTION = 64, 512
MARGIN_CELLS = 1                      # empty cells around the mesh on every side
MEMORY_LIMIT_BYTES = 2 * 1024**3      # refuse grids whose working memory would exceed this
_SLAB_BUFFER_CELLS = 1 << 19          # per-slab buffer size: fits a core's L2 cache
_SLIVER_SIN2 = 1e-20                  # sin^2 of a triangle's angle below which it has no area
MODES = ("robust", "parity")

# Ray axis a, slab axis s and the other in-plane axis t, per pass. z goes first because
# its columns are contiguous in memory; x goes last because it writes the final vote.
_Z_PASS = (0, 1, 2)  # (s, t, a)
_FIRST_VOTE, _ADD_VOTE, _FINAL_VOTE = 0, 1, 2  # what a robust pass does with its axis' vote
_Y_PASS = (0, 2, 1)
_X_PASS = (1, 2, 0)


# -- triangle geometry --------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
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
def _edge(pu, pv, qu, qv, o):
    """Coefficients (au, av, du, dv, sign, tie) of the edge p -> q of a triangle of orientation o.

    The edge function is always evaluated from the lexicographically smaller endpoint, so
    two triangles sharing an edge compute bit-identical values of opposite sign: a ray can
    neither slip between them nor hit both. ``sign`` makes it positive inside.
    """
    if pu < qu or (pu == qu and pv < qv):
        au, av, du, dv, c = pu, pv, qu - pu, qv - pv, 1.0
    else:
        au, av, du, dv, c = qu, qv, pu - qu, pv - qv, -1.0
    sg = c * o
    # Tie rule for a column exactly on this edge: it counts when the triangle's inside
    # lies towards +s (then +t) of the edge, i.e. as if the ray were shifted by an
    # infinitesimal (eps, eps^2). That is a consistent symbolic perturbation, so a ray
    # through a shared edge or a shared vertex is counted exactly once (a top-left rule).
    nu, nv = sg * du, sg * dv
    tie = nv < 0.0 or (nv == 0.0 and nu > 0.0)
    return au, av, du, dv, sg, tie


@numba.njit(cache=True, nogil=True)
def _orientation(pu, pv, qu, qv, wu, wv):
    """Sign of the projected area, from edge p -> q's canonical function at w (+1, -1, 0)."""
    if pu < qu or (pu == qu and pv < qv):
        e = (qu - pu) * (wv - pv) - (qv - pv) * (wu - pu)
    else:
        e = -((pu - qu) * (wv - qv) - (pv - qv) * (wu - qu))
    return 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)


@numba.njit(cache=True, nogil=True)
def _weight(edge, pu, pv):
    """Normalised edge function: >= 0 on the triangle's side (ties resolved), else -1."""
    au, av, du, dv, sg, tie = edge
    w = sg * (du * (pv - av) - dv * (pu - au))
    if w > 0.0 or (w == 0.0 and tie):
        return w
    return -1.0


@numba.njit(cache=True, nogil=True)
def _first_cell_above(e0, e1, e2, d0, d1, d2, pu, pv):
    """Index of the first cell whose centre lies beyond the crossing, -1 for no crossing.

    Edge e is the one opposite vertex e, so its weight is vertex e's barycentric weight.
    """
    w0 = _weight(e0, pu, pv)
    if w0 < 0.0:
        return -1
    w1 = _weight(e1, pu, pv)
    if w1 < 0.0:
        return -1
    w2 = _weight(e2, pu, pv)
    if w2 < 0.0:
        return -1
    total = w0 + w1 + w2
    if total <= 0.0:
        return -1
    depth = (w0 * d0 + w1 * d1 + w2 * d2) / total
    # a centre exactly at the crossing depth counts as below it, consistently
    return max(int(np.floor(depth - 0.5)) + 1, 0)


@numba.njit(cache=True, nogil=True)
def _column_range(lo, hi, n):
    """Columns whose centre (c + .5) lies within [lo, hi], clipped to [0, n)."""
    c0 = max(int(np.ceil(lo - 0.5)), 0)
    c1 = min(int(np.floor(hi - 0.5)), n - 1)
    return c0, c1


# -- binning triangles to slabs ------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _triangle_slabs(g, tris, keep, s, t, width, n_s, n_t, slab_lo, slab_hi, i0, i1):
    """First and last slab over which triangles [i0, i1) cross a column (hi < lo: none)."""
    for i in range(i0, i1):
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
    start = np.empty(n_slabs + 1, np.int64)  # (np.empty + loops: np.zeros and a slice copy
    for b in range(n_slabs + 1):              # each compile in a fresh process, every first run)
        start[b] = 0
    for i in range(slab_lo.shape[0]):
        for b in range(slab_lo[i], slab_hi[i] + 1):
            start[b + 1] += 1
    for b in range(n_slabs):
        start[b + 1] += start[b]
    fill = np.empty(n_slabs, np.int64)
    for b in range(n_slabs):
        fill[b] = start[b]
    items = np.empty(start[n_slabs], np.int32)
    for i in range(slab_lo.shape[0]):
        for b in range(slab_lo[i], slab_hi[i] + 1):
            items[fill[b]] = i
            fill[b] += 1
    return start, items


# -- byte loops: tiny kernels with unsigned indices, so LLVM drops the negative-index
# wraparound checks and vectorizes them -----------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _fill(out, start, stop, value):
    for i in range(start, stop):
        out[numba.uint64(i)] = value


@numba.njit(cache=True, nogil=True)
def _prefix_sum_rows(buf, first, n_rows, row):
    """buf[r] += buf[r - 1] for the n_rows rows of ``row`` bytes starting at ``first``."""
    if row == 1:  # one contiguous column (z rays): run the sum in a register, not through memory
        run = 0
        for r in range(n_rows):
            i = numba.uint64(first + r)
            run += buf[i]
            buf[i] = run
        return
    for r in range(1, n_rows):
        cur = first + r * row
        for q in range(row):
            buf[numba.uint64(cur + q)] += buf[numba.uint64(cur - row + q)]


# A robust pass's vote per cell, summed over the three axes in one byte: inside by a closed ray
# counts 1, inside by an open ray 4. A ray whose winding number is not back to zero past the mesh
# went through a hole or along an open sheet. A cell is inside when at least two axes say so
# (the three-axis vote) and one of them is a closed ray: on a closed mesh that is the plain two
# of three; a flat sheet at a slant, whose every ray is open, encloses nothing (its rays once made
# the wedge between the sheet and the grid's far corner "inside").
_CLOSED_IN, _OPEN_IN = 1, 4
_OPEN_IN_MARK, _OPEN_OUT_MARK = -128, -127  # an open ray's cells in the winding buffer


@numba.njit(cache=True, nogil=True, inline="always")
def _vote(winding):
    if winding == _OPEN_IN_MARK:
        return np.uint8(_OPEN_IN)
    if winding == _OPEN_OUT_MARK:
        return np.uint8(0)
    return np.uint8(_CLOSED_IN) if winding != 0 else np.uint8(0)


@numba.njit(cache=True, nogil=True)
def _mark_open_rays(buf, first, n_rows, row):
    """Marks the cells of the rays (columns of ``n_rows`` cells, ``row`` apart, from ``first``)
    whose winding number does not come back to zero past the mesh."""
    last = first + (n_rows - 1) * row
    for q in range(row):
        if buf[numba.uint64(last + q)] != 0:
            for r in range(n_rows):
                i = numba.uint64(first + r * row + q)
                buf[i] = _OPEN_IN_MARK if buf[i] != 0 else _OPEN_OUT_MARK


@numba.njit(cache=True, nogil=True)
def _first_votes(out, o0, buf, b0, n):
    for q in range(n):
        i, j = numba.uint64(o0 + q), numba.uint64(b0 + q)
        out[i] = _vote(buf[j])


@numba.njit(cache=True, nogil=True)
def _add_votes(out, o0, buf, b0, n):
    for q in range(n):
        i, j = numba.uint64(o0 + q), numba.uint64(b0 + q)
        out[i] = out[i] + _vote(buf[j])


@numba.njit(cache=True, nogil=True)
def _final_votes(out, o0, buf, b0, n):
    """out = inside by two axes or more, one of them a closed ray; returns the cells inside."""
    inside = 0
    for q in range(n):
        i, j = numba.uint64(o0 + q), numba.uint64(b0 + q)
        total = out[i] + _vote(buf[j])
        closed = total & 3
        v = np.uint8(closed >= 1 and closed + (total >> 2) >= 2)
        out[i] = v
        inside += v
    return inside


# -- parity z pass: crossing lists per column, filled by runs -------------------------------
@numba.njit(cache=True, nogil=True)
def _grown_crossings(col, dep, capacity):
    """The crossing lists with room for ``capacity``. Copied in a loop: numba compiles a
    slice-to-slice assignment through seconds of broadcasting machinery."""
    col2, dep2 = np.empty(capacity, np.int32), np.empty(capacity, np.int32)
    for i in range(col.shape[0]):
        col2[i], dep2[i] = col[i], dep[i]
    return col2, dep2


@numba.njit(cache=True, nogil=True, inline="always")
def _z_slab(g, tris, items, q0, q1, x0, x1, ny, nz, out):
    """Fill out[x0:x1] by crossing parity from the slab's triangles; returns inside cells."""
    ncol = (x1 - x0) * ny
    cap = max(64, 4 * (q1 - q0))
    col = np.empty(cap, np.int32)
    dep = np.empty(cap, np.int32)
    n = 0
    for q in range(q0, q1):
        j = items[q]
        i0, i1, i2 = tris[j, 0], tris[j, 1], tris[j, 2]
        u0, v0, u1, v1, u2, v2 = g[i0, 0], g[i0, 1], g[i1, 0], g[i1, 1], g[i2, 0], g[i2, 1]
        o = _orientation(u0, v0, u1, v1, u2, v2)
        if o == 0.0:
            continue
        e0, e1, e2 = _edge(u1, v1, u2, v2, o), _edge(u2, v2, u0, v0, o), _edge(u0, v0, u1, v1, o)
        d0, d1, d2 = g[i0, 2], g[i1, 2], g[i2, 2]
        xa, xb = _column_range(min(u0, u1, u2), max(u0, u1, u2), x1)
        ya, yb = _column_range(min(v0, v1, v2), max(v0, v1, v2), ny)
        for cx in range(max(xa, x0), xb + 1):
            for cy in range(ya, yb + 1):
                k = _first_cell_above(e0, e1, e2, d0, d1, d2, cx + 0.5, cy + 0.5)
                if k < 0 or k >= nz:
                    continue
                if n == cap:
                    cap *= 2
                    col, dep = _grown_crossings(col, dep, cap)
                col[n] = (cx - x0) * ny + cy
                dep[n] = k
                n += 1
    # group crossings by column (counting sort), then sort each column's few by depth
    start = np.zeros(ncol + 1, np.int64)
    for i in range(n):
        start[col[i] + 1] += 1
    for c in range(ncol):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    kk = np.empty(n, np.int32)
    for i in range(n):
        kk[fill[col[i]]] = dep[i]
        fill[col[i]] += 1
    inside = 0
    for c in range(ncol):
        base = (x0 * ny + c) * nz
        lo, hi = start[c], start[c + 1]
        for i in range(lo + 1, hi):  # insertion sort: a column has a handful of crossings
            kv = kk[i]
            j = i - 1
            while j >= lo and kk[j] > kv:
                kk[j + 1] = kk[j]
                j -= 1
            kk[j + 1] = kv
        value, pos = 0, 0  # inside after an odd number of crossings
        for i in range(lo, hi + 1):
            end = kk[i] if i < hi else nz
            if end > pos:
                _fill(out, base + pos, base + end, value)
                inside += value * (end - pos)
                pos = end
            value ^= 1
    return inside


@numba.njit(cache=True, nogil=True)
def _z_slabs(g, tris, start, items, width, nx, ny, nz, out, inside, b0, b1):
    """Slabs [b0, b1) of the parity pass; inside[b] = cells inside slab b."""
    for b in range(b0, b1):
        x0 = b * width
        inside[b] = _z_slab(g, tris, items, start[b], start[b + 1], x0, min(x0 + width, nx), ny, nz, out)


# -- robust passes: signed deltas in a dense slab buffer, prefix-summed along the ray -------
@numba.njit(cache=True, nogil=True, inline="always")
def _dense_slab(g, tris, items, q0, q1, s, t, a, s0, s1, dims, stage, out):
    """Vote of one slab of a robust pass put into ``out``: set by the first pass
    (_FIRST_VOTE), added by the second, turned into the result by the last (_FINAL_VOTE,
    which returns the cells inside).

    The buffer has the grid's axis order with the slab axis cut to [s0, s1); a triangle
    adds its sign at the first cell beyond its crossing, and a prefix sum along the ray
    axis turns those deltas into winding numbers (int8: sums wrap modulo 256, so only a
    multiple of 256 nested layers could read as outside).
    """
    w = s1 - s0
    n_t, n_a = dims[t], dims[a]
    # the buffer's shape (the slab axis cut to w) and strides, as scalars: a list here compiled
    # numba's list code, np.zeros its own allocation (loops instead, in a fresh process every first run)
    shape0, shape1, shape2 = (w if s == 0 else dims[0]), (w if s == 1 else dims[1]), (w if s == 2 else dims[2])
    str_s = shape1 * shape2 if s == 0 else (shape2 if s == 1 else 1)
    str_t = shape1 * shape2 if t == 0 else (shape2 if t == 1 else 1)
    str_a = shape1 * shape2 if a == 0 else (shape2 if a == 1 else 1)
    size = shape0 * shape1 * shape2
    buf = np.empty(size, np.int8)
    for c in range(size):
        buf[c] = 0
    for q in range(q0, q1):
        j = items[q]
        i0, i1, i2 = tris[j, 0], tris[j, 1], tris[j, 2]
        u0, v0, u1, v1, u2, v2 = g[i0, s], g[i0, t], g[i1, s], g[i1, t], g[i2, s], g[i2, t]
        o = _orientation(u0, v0, u1, v1, u2, v2)
        if o == 0.0:
            continue
        e0, e1, e2 = _edge(u1, v1, u2, v2, o), _edge(u2, v2, u0, v0, o), _edge(u0, v0, u1, v1, o)
        d0, d1, d2 = g[i0, a], g[i1, a], g[i2, a]
        delta = np.int8(1) if o > 0.0 else np.int8(-1)
        sa, sb = _column_range(min(u0, u1, u2), max(u0, u1, u2), s1)
        ta, tb = _column_range(min(v0, v1, v2), max(v0, v1, v2), n_t)
        for cs in range(max(sa, s0), sb + 1):
            for ct in range(ta, tb + 1):
                k = _first_cell_above(e0, e1, e2, d0, d1, d2, cs + 0.5, ct + 0.5)
                if 0 <= k < n_a:
                    buf[(cs - s0) * str_s + k * str_a + ct * str_t] += delta
    # prefix sum along a, seen as (outer, n_a, inner) with contiguous inner rows
    inner = str_a
    outer = buf.shape[0] // (n_a * inner)
    for ob in range(outer):
        _prefix_sum_rows(buf, ob * n_a * inner, n_a, inner)
        _mark_open_rays(buf, ob * n_a * inner, n_a, inner)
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
        if stage == _FINAL_VOTE:
            inside += _final_votes(out, ob, buf, bb, block)
        elif stage == _FIRST_VOTE:
            _first_votes(out, ob, buf, bb, block)
        else:
            _add_votes(out, ob, buf, bb, block)
    return inside


@numba.njit(cache=True, nogil=True)
def _dense_slabs(g, tris, start, items, width, s, t, a, dims, stage, out, inside, b0, b1):
    """Slabs [b0, b1) of a robust pass; inside[b] = cells inside slab b after the last."""
    for b in range(b0, b1):
        s0 = b * width
        inside[b] = _dense_slab(g, tris, items, start[b], start[b + 1], s, t, a, s0, min(s0 + width, dims[s]), dims, stage, out)


# -- per-vertex preparation ------------------------------------------------------------------
# Serial: a few ms even at a million triangles, far less than the second a parallel
# kernel adds to the first run's compile. (Index range and grid coordinates are plain
# numpy: vectorized already, and nothing to compile.)
@numba.njit(cache=True, nogil=True)
def _bounds_and_finite(v):
    """(lo, hi, number of non-finite coordinates) in one pass."""
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k], hi[k] = np.inf, -np.inf
    bad = 0
    for i in range(v.shape[0]):
        for k in range(3):
            x = v[i, k]
            if not np.isfinite(x):
                bad += 1
            else:
                lo[k] = min(lo[k], x)
                hi[k] = max(hi[k], x)
    return lo, hi, bad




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
def _stable_sort_by_key(key, item, lo, hi):
    """Sort key[lo:hi] (and item alongside) keeping equal keys in order: a bottom-up
    merge sort, which compiles in a fraction of the time np.argsort takes."""
    n = hi - lo
    src_k, src_i = np.empty(n, np.int64), np.empty(n, np.int64)
    dst_k, dst_i = np.empty(n, np.int64), np.empty(n, np.int64)
    for r in range(n):
        src_k[r], src_i[r] = key[lo + r], item[lo + r]
    width = 1
    while width < n:
        for left in range(0, n, 2 * width):
            mid, right = min(left + width, n), min(left + 2 * width, n)
            a, b = left, mid
            for r in range(left, right):
                if a < mid and (b >= right or src_k[a] <= src_k[b]):
                    dst_k[r], dst_i[r] = src_k[a], src_i[a]
                    a += 1
                else:
                    dst_k[r], dst_i[r] = src_k[b], src_i[b]
                    b += 1
        src_k, dst_k = dst_k, src_k
        src_i, dst_i = dst_i, src_i
        width *= 2
    for r in range(n):
        key[lo + r], item[lo + r] = src_k[r], src_i[r]


@numba.njit(cache=True, nogil=True)
def _first_occurrences(tris, n_vertices):
    """False for every triangle whose vertex set (either winding) appeared earlier.

    Triangles are bucketed by their smallest vertex index (a counting sort, linear time);
    duplicates can only share a bucket, and buckets are small.
    """
    m = tris.shape[0]
    keep = np.empty(m, np.bool_)  # (np.empty + loops: see _slab_lists)
    for i in range(m):
        keep[i] = True
    start = np.empty(n_vertices + 1, np.int64)
    for v in range(n_vertices + 1):
        start[v] = 0
    for i in range(m):
        lo, _, _ = _sorted3(tris[i, 0], tris[i, 1], tris[i, 2])
        start[lo + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    fill = np.empty(n_vertices, np.int64)
    for v in range(n_vertices):
        fill[v] = start[v]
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
            _stable_sort_by_key(key, order, b0, b1)
            for r in range(b0 + 1, b1):
                if key[r] == key[r - 1]:
                    keep[order[r]] = False
    return keep


# -- driver ---------------------------------------------------------------------------------
_POOL = None
_POOL_THREADS = 0
_TASKS_PER_THREAD = 8  # slabs differ in work: many small tasks balance the threads


def _thread_count() -> int:
    return max(1, int(numba.config.NUMBA_NUM_THREADS))


def _in_parallel(kernel, args, n, tasks_per_thread=1, report=None):
    """Run ``kernel(*args, i0, i1)`` over ranges covering [0, n) on a thread pool.

    Python threads rather than numba ``parallel=True`` loops: the kernels release the
    GIL, so they run side by side all the same, and each parallel kernel would add about
    a second of compile to the first run. Ranges are handed out one task at a time (as
    numba's dynamic scheduling would), ``tasks_per_thread`` of them per thread.
    ``report(fraction done)`` is called on this thread as tasks finish; when it raises (a
    cancel), no new task starts, the running ones finish, and its exception goes on up.
    """
    global _POOL, _POOL_THREADS
    threads = min(_thread_count(), n)
    if threads <= 1 and report is None:
        kernel(*args, 0, n)
        return
    step = -(-n // (tasks_per_thread * max(threads, 1)))
    if threads <= 1:
        for i0 in range(0, n, step):
            kernel(*args, i0, min(i0 + step, n))
            report(min(i0 + step, n) / n)
        return
    if _POOL_THREADS < threads:
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="tree_growth_voxelize")
        _POOL_THREADS = threads
    tasks = iter(range(0, n, step))  # next() on it is atomic under the GIL
    finished = []  # ranges done (list.append is atomic under the GIL)
    stop = []

    def work():
        for i0 in tasks:
            if stop:
                return
            kernel(*args, i0, min(i0 + step, n))
            finished.append(min(i0 + step, n) - i0)

    futures = [_POOL.submit(work) for _ in range(threads)]
    if report is not None:
        _report_until_done(futures, finished, n, report, stop)
    for future in futures:
        future.result()


#: how often a voxelize with a progress callback looks at its tasks (seconds)
_REPORT_EVERY = 0.1


def _report_until_done(futures, finished, n, report, stop):
    """Call ``report`` with the share of ranges done until every future is done; if it raises,
    tell the workers to stop, wait for their running tasks and raise it."""
    while True:
        done, pending = wait(futures, timeout=_REPORT_EVERY)
        try:
            report(sum(finished) / n)
        except BaseException:
            stop.append(True)
            wait(futures)
            raise
        if not pending:
            return


def _each_slab(kernel, n_slabs, args, report=None) -> int:
    """``kernel(*args, inside, b0, b1)`` over all slabs in parallel; the cells inside."""
    inside = np.zeros(n_slabs, np.int64)
    _in_parallel(kernel, args + (inside,), n_slabs, _TASKS_PER_THREAD, report)
    return int(inside.sum())


def _validated_mesh(vertices, triangles):
    if np.iscomplexobj(vertices):  # (numpy would drop the imaginary part with a warning)
        raise TreeGrowthError("vertices must be real numbers, not complex")
    try:
        v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
        t = np.asarray(triangles)
    except (TypeError, ValueError, OverflowError) as exc:
        raise TreeGrowthError(f"vertices and triangles must be numeric arrays ({exc})") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise TreeGrowthError(f"vertices must be an (n, 3) array, got shape {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3:
        raise TreeGrowthError(f"triangles must be an (m, 3) array of vertex indices, got shape {t.shape}")
    if len(v) == 0 or len(t) == 0:
        raise TreeGrowthError(f"the mesh is empty ({len(v)} vertices, {len(t)} triangles): nothing to voxelize")
    if not np.issubdtype(t.dtype, np.integer):
        raise TreeGrowthError(f"triangle indices must be integers, got {t.dtype}")
    if t.dtype != np.int32:  # the kernels take int32 only: one compiled version
        if t.min() < 0 or t.max() >= len(v):
            raise TreeGrowthError(f"triangle indices must lie in [0, {len(v) - 1}], found {t.min()} to {t.max()}")
        t = t.astype(np.int32)
    t = np.ascontiguousarray(t)
    lo, hi, bad = _bounds_and_finite(v)
    if bad:
        raise TreeGrowthError(f"the mesh has {bad} NaN or infinite vertex coordinates")
    first, last = int(t.min()), int(t.max())
    if first < 0 or last >= len(v):
        raise TreeGrowthError(f"triangle indices must lie in [0, {len(v) - 1}], found {first} to {last}")
    return v, t, lo, hi


#: the sizes of mesh voxelize takes, in metres (the pipeline's own range is far narrower: a unit
#: mistake is told there): beyond them the grid's corner or its cells are not numbers (a mesh at
#: 1e300 was told "origin must be finite", one of denormal size divided by zero)
MESH_SIDES = (1e-9, 1e9)


def _grid_frame(lo, hi, resolution):
    """(origin, voxel_size, dims): ``resolution`` cubic cells along the longest bbox side."""
    with np.errstate(over="ignore", invalid="ignore"):
        extent = hi - lo  # (may overflow to inf: refused below)
    side = float(extent.max())
    if not (MESH_SIDES[0] <= side <= MESH_SIDES[1]) and side > 0.0:
        raise TreeGrowthError(f"the mesh is {side:.3g} m across: voxelize takes meshes between "
                              f"{MESH_SIDES[0]:g} m and {MESH_SIDES[1]:g} m")
    if not np.all(extent > 0.0):
        raise TreeGrowthError(f"the mesh is flat (bounding box {extent.tolist()}): it has no volume to voxelize")
    voxel = float(extent.max()) / resolution
    inner = np.maximum(np.ceil(extent / voxel - 1e-6).astype(np.int64), 1)
    dims = inner + 2 * MARGIN_CELLS
    origin = (lo + hi) / 2.0 - dims * voxel / 2.0
    return origin, voxel, tuple(int(d) for d in dims)


def working_bytes(dims, n_vertices, n_triangles) -> int:
    """Estimated peak memory of a voxelization: the grid, per-mesh arrays and slab buffers."""
    cells = int(np.prod(np.asarray(dims, dtype=np.int64)))
    per_thread = 4 * _SLAB_BUFFER_CELLS + 16 * max(dims) ** 2
    return cells + 32 * n_vertices + 48 * n_triangles + _thread_count() * per_thread


def _slab_width(dims, s):
    """Layers a slab: a cache-sized buffer, and at least the tasks the threads share (at detail 128
    the buffer alone gave 5 slabs a pass: 20,000 coincident cubes spent 4-10 s on one, with no
    progress between; a slab's cells do not depend on the width)."""
    plane = dims[0] * dims[1] * dims[2] // dims[s]
    by_tasks = max(dims[s] // (_TASKS_PER_THREAD * _thread_count()), 1)
    return int(min(dims[s], max(1, _SLAB_BUFFER_CELLS // plane), by_tasks))


def _binned(g, tris, keep, axes, dims):
    s, t, _ = axes
    width = _slab_width(dims, s)
    n_slabs = -(-dims[s] // width)
    slab_lo = np.empty(len(tris), np.int32)
    slab_hi = np.empty(len(tris), np.int32)
    _in_parallel(_triangle_slabs, (g, tris, keep, s, t, width, dims[s], dims[t], slab_lo, slab_hi), len(tris))
    start, items = _slab_lists(slab_lo, slab_hi, n_slabs)
    return width, start, items


def _pass_report(progress, k, passes):
    """The slab report of pass ``k`` of ``passes``, as a share of the whole voxelize (None: none)."""
    if progress is None:
        return None
    return lambda done: progress((k + done) / passes)


def voxelize(vertices, triangles, resolution=256, mode="robust", progress=None) -> VoxelGrid:
    """Solid occupancy grid of a triangle mesh.

    ``vertices`` (n, 3) float, ``triangles`` (m, 3) integer indices. ``resolution`` cubic
    cells span the longest side of the vertices' bounding box, plus one empty cell of
    margin on every side; shorter sides get fewer cells. ``mode`` is "robust" (default,
    for real, possibly open or self-intersecting meshes) or "parity" (the thesis'
    one-axis method; exact on closed meshes, streaks through holes).

    Zero-area triangles are skipped. A triangle with the same three vertex indices as an
    earlier one, in either winding, is dropped in both modes: one surface listed twice
    is still one surface (parity would cancel the pair into a hole, signed counting would
    count it twice and leave a streak). The first occurrence's winding is kept, so a
    two-sided sheet becomes one-sided; the three-axis vote absorbs that.

    ``progress(fraction)`` is called as slabs finish (at least every 0.1 s while they run); it may
    raise (GrowCancelled) to stop: the running slabs finish, nothing is returned.
    """
    if mode not in MODES:
        raise TreeGrowthError(f"mode must be one of {MODES}, got {mode!r}")
    if progress is not None and not callable(progress):
        raise TreeGrowthError(f"progress must be a function of the fraction done (or None), not {progress!r}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise TreeGrowthError(f"resolution must be an integer, got {resolution!r}")
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise TreeGrowthError(f"resolution must lie between {MIN_RESOLUTION} and {MAX_RESOLUTION}, got {resolution}")
    v, tris, lo, hi = _validated_mesh(vertices, triangles)
    origin, voxel, dims = _grid_frame(lo, hi, int(resolution))
    need = working_bytes(dims, len(v), len(tris))
    limit = min(MEMORY_LIMIT_BYTES, memory_limit())  # and never more than the machine can spare
    if need > limit:
        raise TreeGrowthError(
            f"a {dims[0]}x{dims[1]}x{dims[2]} grid needs about {need / 2**30:.2f} GiB of working memory, "
            f"more than the {limit / 2**30:.2f} GiB limit: lower the resolution"
        )
    g = (v - origin) * (1.0 / voxel)
    keep = _first_occurrences(tris, len(v))
    out = np.empty(dims, np.uint8)
    flat = out.reshape(-1)
    robust = mode == "robust"
    if robust:
        # All three axes through one kernel (the z pass too): one kernel to compile on the
        # first run instead of two; its winding numbers equal the crossing lists' ones.
        dims_arr = np.array(dims, np.int64)
        for k, (axes, stage) in enumerate(((_Z_PASS, _FIRST_VOTE), (_Y_PASS, _ADD_VOTE), (_X_PASS, _FINAL_VOTE))):
            width, start, items = _binned(g, tris, keep, axes, dims)
            args = (g, tris, start, items, width, *axes, dims_arr, stage, flat)
            inside = _each_slab(_dense_slabs, len(start) - 1, args, _pass_report(progress, k, 3))
    else:
        width, start, items = _binned(g, tris, keep, _Z_PASS, dims)
        args = (g, tris, start, items, width, dims[0], dims[1], dims[2], flat)
        inside = _each_slab(_z_slabs, len(start) - 1, args, _pass_report(progress, 0, 1))
    if inside == 0:
        raise TreeGrowthError(
            f"the voxelized mesh is empty at resolution {resolution}: it encloses no cell centre "
            "(an open sheet, or parts thinner than a voxel)"
        )
    return VoxelGrid(out.view(np.bool_), origin, voxel)
