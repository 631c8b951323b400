"""Each branch as a cubic Bézier, so joints do not show (thesis section 6).

Branch k runs from node parents[k+1] to node k+1. Its control points are the parent's
tip, that tip pushed along the *parent's* direction, the branch tip pulled back along the
branch's own direction, and the branch tip: the curve leaves the fork tangent to the
parent and arrives tangent to itself, so a chain of branches reads as one smooth limb.

Everything a joint needs to be seamless is made equal on both sides of it here:

* position: a child starts exactly at its parent's tip (on the parent's centreline);
* tangent: the child's start tangent is the parent's end tangent (its chord direction);
* radius: the child starts with its own radius, which by da Vinci's rule is at most the
  parent's end radius (the thickest child's), so its first ring lies inside the parent's
  last one and never pokes out through the parent's wall;
* ring orientation: equal tangents at a joint let the tube builder derive equal normals
  from them (blender/geometry_nodes.py does), so the profile circles line up vertex for
  vertex (no notch, no twist of the bark);
* bark coordinate: ``v`` (length over circumference) accumulates from the root, so the
  texture runs on across a fork.
"""
import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _unit(x, y, z):
    length = np.sqrt(x * x + y * y + z * z)
    if length > 0.0:
        return x / length, y / length, z / length, length
    return 0.0, 0.0, 0.0, 0.0


@numba.njit(cache=True, nogil=True)
def _bezier_kernel(positions, parents, handle_fraction, points, left, right):
    n = positions.shape[0]
    for i in range(1, n):
        p = parents[i]
        k = i - 1
        dx, dy, dz, length = _unit(positions[i, 0] - positions[p, 0], positions[i, 1] - positions[p, 1],
                                   positions[i, 2] - positions[p, 2])
        g = parents[p]
        if g >= 0:
            ex, ey, ez, _ = _unit(positions[p, 0] - positions[g, 0], positions[p, 1] - positions[g, 1],
                                  positions[p, 2] - positions[g, 2])
        else:  # a branch from the root has no parent direction: it starts straight
            ex, ey, ez = dx, dy, dz
        h = handle_fraction * length
        out_dir = (ex, ey, ez)
        in_dir = (dx, dy, dz)
        for c in range(3):
            a = positions[p, c]
            b = positions[i, c]
            points[2 * k, c] = a
            points[2 * k + 1, c] = b
            right[2 * k, c] = a + out_dir[c] * h
            left[2 * k, c] = a - out_dir[c] * h
            left[2 * k + 1, c] = b - in_dir[c] * h
            right[2 * k + 1, c] = b + in_dir[c] * h


def _check_tree(positions, parents):
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) != len(parents):
        raise ValueError("positions must be (n, 3) with one parent index per node")
    if len(positions) < 2:
        raise ValueError("a tree needs at least one branch (two nodes)")
    return positions, parents


def branch_beziers(positions, parents, handle_fraction=1.0 / 3.0):
    """Control points of every branch: (points, handle_left, handle_right), each (2(n-1), 3).

    Point 2k is branch k's start (its parent's tip), point 2k+1 its end. ``handle_fraction``
    is the handle length as a fraction of the branch's own length (1/3: an evenly
    parametrised curve when the branch is straight).
    """
    if not 0.0 < handle_fraction <= 1.0:
        raise ValueError("handle_fraction must lie in (0, 1]")
    positions, parents = _check_tree(positions, parents)
    points = np.empty((2 * (len(positions) - 1), 3))
    left = np.empty_like(points)
    right = np.empty_like(points)
    _bezier_kernel(positions, parents, float(handle_fraction), points, left, right)
    return points, left, right


@numba.njit(cache=True, nogil=True)
def _point_radii_kernel(radii, parents, child_start, child_index, tip_taper, out):
    n = radii.shape[0]
    for i in range(1, n):
        k = i - 1
        out[2 * k] = radii[i]
        if child_start[i + 1] == child_start[i]:  # a tip: taper it
            end = radii[i] * tip_taper
        else:  # end exactly as wide as the thickest child starts: no step in the limb
            end = 0.0
            for j in range(child_start[i], child_start[i + 1]):
                end = max(end, radii[child_index[j]])
        # a branch never widens toward its tip
        out[2 * k + 1] = min(end, radii[i])


def branch_point_radii(skeleton, tip_taper=0.5):
    """Radius at the two ends of every branch: its own radius at the start, the thickest
    child's at the end (so a limb tapers continuously), ``tip_taper`` times it at tips."""
    if not 0.0 <= tip_taper <= 1.0:
        raise ValueError("tip_taper must lie in [0, 1]")
    start, index = skeleton.children()
    out = np.empty(2 * (len(skeleton) - 1))
    _point_radii_kernel(skeleton.radii, skeleton.parents, start, index, float(tip_taper), out)
    return out


@numba.njit(cache=True, nogil=True)
def _bark_v_kernel(points, left, right, point_radii, parents, out):
    nb = points.shape[0] // 2
    two_pi = 2.0 * np.pi
    for k in range(nb):
        s, e = 2 * k, 2 * k + 1
        p = parents[k + 1]
        v0 = out[2 * (p - 1) + 1] if p > 0 else 0.0
        # Bézier arc length ~ mean of chord and control polygon (exact for a straight branch)
        poly = 0.0
        for a, b in ((points[s], right[s]), (right[s], left[e]), (left[e], points[e])):
            poly += np.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2)
        chord = np.sqrt((points[e, 0] - points[s, 0]) ** 2 + (points[e, 1] - points[s, 1]) ** 2
                        + (points[e, 2] - points[s, 2]) ** 2)
        mean_radius = 0.5 * (point_radii[s] + point_radii[e])
        circumference = two_pi * mean_radius if mean_radius > 0.0 else 1.0
        out[s] = v0
        out[e] = v0 + 0.5 * (chord + poly) / circumference


def branch_bark_v(points, left, right, point_radii, parents) -> np.ndarray:
    """The bark texture's ``v`` at every curve point: length from the root over the local
    circumference, so a square tiling texture stays square and runs on across joints."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    point_radii = np.ascontiguousarray(point_radii, dtype=np.float64)
    if points.shape != (2 * (len(parents) - 1), 3) or point_radii.shape != (len(points),):
        raise ValueError("points (2 (n-1), 3) and point radii (2 (n-1),) are needed for n nodes")
    out = np.empty(len(points))
    _bark_v_kernel(points, np.ascontiguousarray(left, dtype=np.float64),
                   np.ascontiguousarray(right, dtype=np.float64), point_radii, parents, out)
    return out


def bezier_eval(p0, p1, p2, p3, t):
    """Points and tangents of cubic Béziers at parameters ``t`` (vectorised, for tests and tools)."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    s = 1.0 - t
    point = s ** 3 * p0 + 3 * s * s * t * p1 + 3 * s * t * t * p2 + t ** 3 * p3
    tangent = 3 * s * s * (p1 - p0) + 6 * s * t * (p2 - p1) + 3 * t * t * (p3 - p2)
    return point, tangent
