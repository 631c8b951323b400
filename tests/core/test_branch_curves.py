"""Bézier branches: no gap, no kink, no radius jump and a running bark v across joints."""
import numpy as np
import pytest

from tree_growth.core.branch_curves import bezier_eval, branch_bark_v, branch_beziers, branch_point_radii
from tree_growth.core.radii import assign_radii
from tree_growth.core.skeleton import Skeleton


def growing_tree(n, rng):
    """A random tree whose branches rise and lean out from their parent's tip."""
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    step = rng.normal(0.0, 0.4, (n, 3)) + [0.0, 0.0, 1.0]
    positions = np.zeros((n, 3))
    for i in range(1, n):  # test setup only; parents come first
        positions[i] = positions[parents[i]] + step[i]
    return assign_radii(Skeleton(positions, parents), tip_radius=0.01)


def fork(angle_deg, length=1.0):
    """Trunk up to (0,0,1), a continuing child straight on and a side child at ``angle_deg``."""
    a = np.radians(angle_deg)
    positions = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 1 + length], [np.sin(a) * length, 0, 1 + np.cos(a) * length]])
    skel = Skeleton(positions, [-1, 0, 1, 1])
    skel.radii = np.array([0.1, 0.1, 0.08, 0.05])
    return skel


def curve_ends(skel):
    points, left, right = branch_beziers(skel.positions, skel.parents)
    start, end = points[0::2], points[1::2]
    start_tangent = right[0::2] - start   # B'(0) = 3 (P1 - P0)
    end_tangent = end - left[1::2]        # B'(1) = 3 (P3 - P2)
    return points, left, right, start, end, start_tangent, end_tangent


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_children_start_where_their_parent_ends(rng):
    skel = growing_tree(300, rng)
    *_, start, end, _, _ = curve_ends(skel)
    parent_branch = skel.parents[1:] - 1
    inner = parent_branch >= 0
    np.testing.assert_array_equal(start[inner], end[parent_branch[inner]])
    np.testing.assert_array_equal(end, skel.positions[1:])


def test_no_kink_along_a_limb(rng):
    """Every child leaves with exactly its parent's end tangent (direction), so a continuing
    child carries the limb on smoothly; the curve really has those tangents."""
    skel = growing_tree(300, rng)
    points, left, right, start, end, t0, t1 = curve_ends(skel)
    parent_branch = skel.parents[1:] - 1
    inner = parent_branch >= 0
    np.testing.assert_allclose(unit(t0[inner]), unit(t1[parent_branch[inner]]), atol=1e-12)
    _, tangent = bezier_eval(points[0::2], right[0::2], left[1::2], points[1::2], np.zeros(len(t0)))
    np.testing.assert_allclose(unit(tangent), unit(t0), atol=1e-12)
    # arrival along the branch's own direction; branches from the root start straight
    np.testing.assert_allclose(unit(t1), unit(skel.segment_vectors()), atol=1e-12)
    root = ~inner
    np.testing.assert_allclose(unit(t0[root]), unit(skel.segment_vectors()[root]), atol=1e-12)


def test_curve_passes_through_its_nodes_and_stays_near_its_chord():
    skel = fork(45.0)
    points, left, right = branch_beziers(skel.positions, skel.parents)
    t = np.linspace(0, 1, 9)[:, None]
    curve, _ = bezier_eval(points[4], right[4], left[5], points[5], t[:, 0])
    np.testing.assert_allclose(curve[0], skel.positions[1])
    np.testing.assert_allclose(curve[-1], skel.positions[3])
    assert np.linalg.norm(curve - skel.positions[1], axis=1).max() <= 1.0 + 1e-9


def test_radius_is_continuous_along_the_limb_and_never_grows(rng):
    skel = growing_tree(300, rng)
    radii = branch_point_radii(skel, tip_taper=0.5)
    r0, r1 = radii[0::2], radii[1::2]
    assert np.all(r1 <= r0 + 1e-15)
    parent_branch = skel.parents[1:] - 1
    inner = parent_branch >= 0
    # a child never starts wider than its parent ends ...
    assert np.all(r0[inner] <= r1[parent_branch[inner]] + 1e-15)
    # ... and the thickest child starts exactly as wide (no step in a limb)
    thickest = np.zeros(len(skel))
    np.maximum.at(thickest, skel.parents[1:], skel.radii[1:])
    has_children = skel.child_counts()[1:] > 0
    np.testing.assert_allclose(r1[has_children], thickest[1:][has_children])
    np.testing.assert_allclose(r1[~has_children], 0.5 * skel.radii[1:][~has_children])


@pytest.mark.parametrize("angle", [15.0, 30.0, 45.0, 60.0, 80.0])
def test_a_side_child_starts_inside_its_parent(angle):
    """At the fork the side child's first ring is centred on the parent's tip, in the
    parent's end plane (same tangent) and no wider: it cannot poke through the wall."""
    skel = fork(angle)
    radii = branch_point_radii(skel)
    *_, start, end, t0, t1 = curve_ends(skel)
    np.testing.assert_array_equal(start[2], end[0])
    np.testing.assert_allclose(unit(t0[2]), unit(t1[0]))
    assert radii[4] <= radii[1]
    # sampled near the start, the side child's surface stays inside the trunk + continuation
    points, left, right = branch_beziers(skel.positions, skel.parents)
    t = np.linspace(0.0, 0.15, 16)
    centre, tangent = bezier_eval(points[4], right[4], left[5], points[5], t)
    radius = radii[4] + (radii[5] - radii[4]) * t
    offset_from_axis = np.hypot(centre[:, 0], centre[:, 1])
    continuation_radius = radii[2]
    assert np.all(offset_from_axis + radius <= continuation_radius * 1.6)


def test_bark_v_runs_on_across_joints(rng):
    skel = growing_tree(300, rng)
    points, left, right = branch_beziers(skel.positions, skel.parents)
    radii = branch_point_radii(skel)
    v = branch_bark_v(points, left, right, radii, skel.parents)
    v0, v1 = v[0::2], v[1::2]
    parent_branch = skel.parents[1:] - 1
    inner = parent_branch >= 0
    np.testing.assert_array_equal(v0[inner], v1[parent_branch[inner]])
    np.testing.assert_array_equal(v0[~inner], 0.0)
    assert np.all(v1 > v0)


def test_bark_v_is_length_over_circumference_on_a_straight_branch():
    skel = Skeleton(np.array([[0, 0, 0], [0, 0, 3.0]]), [-1, 0])
    points, left, right = branch_beziers(skel.positions, skel.parents)
    v = branch_bark_v(points, left, right, np.array([0.2, 0.1]), skel.parents)
    np.testing.assert_allclose(v, [0.0, 3.0 / (2 * np.pi * 0.15)])


def test_bad_input_raises():
    with pytest.raises(ValueError, match="at least one branch"):
        branch_beziers(np.zeros((1, 3)), [-1])
    with pytest.raises(ValueError, match="handle_fraction"):
        branch_beziers(np.zeros((2, 3)), [-1, 0], handle_fraction=0.0)
    with pytest.raises(ValueError):
        branch_beziers(np.zeros((3, 2)), [-1, 0, 0])
    with pytest.raises(ValueError):
        branch_bark_v(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(3), [-1, 0])
