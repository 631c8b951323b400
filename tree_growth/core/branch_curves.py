"""Each branch as a cubic Bézier, so joints do not show (thesis section 6).

Branch k runs from node parents[k+1] to node k+1. Its control points are the parent's
tip, that tip pushed along the *parent's* direction, the branch tip pulled back along the
branch's own direction, and the branch tip: the curve leaves the fork tangent to the
parent and arrives tangent to itself, so a chain of branches reads as one smooth limb.
"""
import numba
import numpy as np

UP = np.array([0.0, 0.0, 1.0])


@numba.njit(cache=True, nogil=True, fastmath=False)
def _bezier_kernel(positions, parents, handle_fraction, points, left, right):
    n = positions.shape[0]
    for i in range(1, n):
        p = parents[i]
        k = i - 1
        d = positions[i] - positions[p]
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        inv = 1.0 / length if length > 0.0 else 0.0
        g = parents[p]
        if g >= 0:
            e = positions[p] - positions[g]
            el = np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            einv = 1.0 / el if el > 0.0 else 0.0
        else:  # the trunk's first branch: the root points up
            e = np.zeros(3)
            e[2] = 1.0
            einv = 1.0
        h = handle_fraction * length
        for c in range(3):
            a = positions[p, c]
            b = positions[i, c]
            out_dir = e[c] * einv
            in_dir = d[c] * inv
            points[2 * k, c] = a
            points[2 * k + 1, c] = b
            right[2 * k, c] = a + out_dir * h
            left[2 * k, c] = a - out_dir * h
            left[2 * k + 1, c] = b - in_dir * h
            right[2 * k + 1, c] = b + in_dir * h


def branch_beziers(positions, parents, handle_fraction=1.0 / 3.0):
    """Control points of every branch: (points, handle_left, handle_right), each (2(n-1), 3).

    Point 2k is branch k's start (its parent's tip), point 2k+1 its end.
    """
    n = len(positions)
    points = np.empty((2 * (n - 1), 3))
    left = np.empty_like(points)
    right = np.empty_like(points)
    _bezier_kernel(np.ascontiguousarray(positions, dtype=np.float64), np.ascontiguousarray(parents, np.int32),
                   float(handle_fraction), points, left, right)
    return points, left, right


@numba.njit(cache=True, nogil=True)
def _point_radii_kernel(radii, parents, child_start, child_index, tip_taper, out):
    n = radii.shape[0]
    for i in range(1, n):
        k = i - 1
        out[2 * k] = radii[i]
        end = radii[i] * tip_taper
        for j in range(child_start[i], child_start[i + 1]):
            r = radii[child_index[j]]
            if r > end:
                end = r
        # a branch never widens toward its tip
        out[2 * k + 1] = min(end, radii[i])


def branch_point_radii(skeleton, tip_taper=0.5):
    """Radius at the two ends of every branch: its own radius at the start, the thickest
    child's at the end (so a limb tapers continuously), ``tip_taper`` times it at tips."""
    start, index = skeleton.children()
    out = np.empty(2 * (len(skeleton) - 1))
    _point_radii_kernel(skeleton.radii, skeleton.parents, start, index, float(tip_taper), out)
    return out
