"""Crowns no generator was tuned on, of the kinds artists model: a mushroom, a heart, a flat star,
an arch, two lobes on a thin neck, a leaning capsule, a thin hedge wall, two separate blobs, a
hollow shell, a wide low dome, a crown that sits on the ground.

Each is an implicit shape voxelized with numpy only (no bpy), so the core tests can grow into the
same crowns the gallery renders (`benchmarks/gallery.py --crowns novel`). Like the gallery's
crowns they are about ``SIZE`` (3 m) across with their bottom ``LIFT`` (1.5 m) above the ground;
"ground" sits on it. Shapes are written in metres around x = y = 0 with z measured from the
crown's bottom, so they read like the sketches an artist would make.
"""
from __future__ import annotations

import numpy as np

from tree_growth.core.volume import VoxelGrid

SIZE = 3.0
LIFT = 1.5
NAMES = ("mushroom", "heart", "star", "arch", "dumbbell", "leaning", "wall", "blobs", "shell", "dome", "ground")


def _grid(inside, lo, hi, resolution, lift):
    """Voxelize ``inside(x, y, z)`` (metres, z from the crown's bottom) over the box lo..hi with
    ``resolution`` cells across its largest side and one empty cell around it; the box's bottom
    goes to ``lift`` above the ground."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    voxel = float((hi - lo).max()) / (resolution - 2)
    dims = np.ceil((hi - lo) / voxel).astype(int) + 2
    origin = (lo + hi) / 2 - dims * voxel / 2
    axes = [origin[k] + (np.arange(dims[k]) + 0.5) * voxel for k in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    occupancy = np.ascontiguousarray(np.broadcast_to(inside(x, y, z - lo[2]), tuple(dims)))
    return VoxelGrid(occupancy, origin + np.array([0.0, 0.0, lift - lo[2]]), voxel)


def _star_polygon(points=5, outer=1.5, inner=0.6):
    """(2k, 2) corners of a star in the x-z plane, one point straight up, centred at 0."""
    angles = np.pi / 2 + np.arange(2 * points) * np.pi / points
    radius = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])


def _in_polygon(u, v, polygon):
    """Even-odd rule for the points (u, v) (broadcast arrays) in a closed 2-D polygon."""
    inside = np.zeros(np.broadcast(u, v).shape, bool)
    for (u0, v0), (u1, v1) in zip(polygon, np.roll(polygon, -1, axis=0)):
        crosses = (v0 > v) != (v1 > v)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = u0 + (v - v0) * (u1 - u0) / (v1 - v0)
        inside ^= crosses & (u < at)
    return inside


def _capsule(x, y, z, a, b, radius):
    """Points within ``radius`` of the segment a-b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1] + (z - a[2]) * d[2]) / float(d @ d), 0.0, 1.0)
    return (x - a[0] - t * d[0]) ** 2 + (y - a[1] - t * d[1]) ** 2 + (z - a[2] - t * d[2]) ** 2 <= radius**2


def mushroom(res):
    """A wide cap (3 m across, 0.8 m thick) on a thin stalk (0.44 m wide, 1.6 m tall)."""
    cap_z = 1.6

    def inside(x, y, z):
        cap = ((x * x + y * y) / 1.5**2 + (z - cap_z) ** 2 / 0.8**2 <= 1.0) & (z >= cap_z - 0.15)
        stalk = (x * x + y * y <= 0.22**2) & (z <= cap_z)
        return cap | stalk
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, cap_z + 0.8), res, LIFT)


def heart(res):
    """Taubin's heart surface, 3 m across, the point down, its lobes facing the viewer (-y)."""
    s = SIZE / 2.3  # the surface spans about x -1.14..1.14, z -1..1.24

    def inside(x, y, z):
        u, w, v = x / s, y / s, (z - 1.0 * s) / s
        a = u * u + 2.25 * w * w + v * v - 1.0
        return a**3 - u * u * v**3 - 0.1125 * w * w * v**3 <= 0.0
    return _grid(inside, (-1.15 * s, -0.7 * s, 0.0), (1.15 * s, 0.7 * s, 2.25 * s), res, LIFT)


def star(res):
    """A flat five-point star standing upright: a prism 0.5 m thick, 3 m across."""
    polygon = _star_polygon()
    bottom = polygon[:, 1].min()

    def inside(x, y, z):
        return (np.abs(y) <= 0.25) & _in_polygon(x, z + bottom, polygon)
    return _grid(inside, (-1.5, -0.25, 0.0), (1.5, 0.25, polygon[:, 1].max() - bottom), res, LIFT)


def arch(res):
    """A horseshoe arch: two legs 0.6 m wide and 1 m tall under a half ring, 0.7 m deep; the tree's
    trunk stands under the empty middle."""
    legs = 1.0

    def inside(x, y, z):
        r2 = x * x + (z - legs) ** 2
        ring = (r2 <= 1.5**2) & (r2 >= 0.9**2) & (z >= legs)
        post = (np.abs(x) >= 0.9) & (np.abs(x) <= 1.5) & (z < legs)
        return (np.abs(y) <= 0.35) & (ring | post)
    return _grid(inside, (-1.5, -0.35, 0.0), (1.5, 0.35, legs + 1.5), res, LIFT)


def dumbbell(res):
    """Two round lobes (1.2 m) side by side joined by a thin neck 0.3 m thick."""
    def inside(x, y, z):
        lobes = ((x - 0.9) ** 2 + y * y + (z - 0.6) ** 2 <= 0.6**2) | ((x + 0.9) ** 2 + y * y + (z - 0.6) ** 2
                                                                     <= 0.6**2)
        return lobes | _capsule(x, y, z, (-0.9, 0, 0.6), (0.9, 0, 0.6), 0.15)
    return _grid(inside, (-1.5, -0.6, 0.0), (1.5, 0.6, 1.2), res, LIFT)


def leaning(res):
    """A capsule 1 m thick leaning 30 degrees from the vertical (toward +x)."""
    tilt = np.radians(30.0)
    length, radius = 2.2, 0.5
    a = np.array([-0.5 * length * np.sin(tilt), 0.0, 0.0])
    b = a + length * np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    a[2] += radius + 0.0
    b[2] += radius
    lo = np.minimum(a, b) - radius
    hi = np.maximum(a, b) + radius
    return _grid(lambda x, y, z: _capsule(x, y, z, a, b, radius), (lo[0], -radius, 0.0), (hi[0], radius, hi[2]),
                 res, LIFT)


def wall(res):
    """A thin upright hedge wall for an espalier: 3 m long, 0.3 m thick, 2.2 m tall, rounded top."""
    def inside(x, y, z):
        return (np.abs(y) <= 0.15) & ((np.abs(x) / 1.5) ** 4 + (np.abs(z - 1.1) / 1.1) ** 4 <= 1.0)
    return _grid(inside, (-1.5, -0.15, 0.0), (1.5, 0.15, 2.2), res, LIFT)


def blobs(res):
    """Two separate round blobs (a disconnected crown) 0.5 m apart, one a little higher."""
    def inside(x, y, z):
        left = (x + 0.9) ** 2 + y * y + (z - 0.6) ** 2 <= 0.6**2
        right = (x - 0.9) ** 2 + y * y + (z - 0.9) ** 2 <= 0.6**2
        return left | right
    return _grid(inside, (-1.5, -0.6, 0.0), (1.5, 0.6, 1.5), res, LIFT)


def shell(res):
    """A hollow ball: a shell 0.3 m thick, 3 m across, empty inside (a closed mesh with an inner
    surface, as a solidify modifier makes)."""
    def inside(x, y, z):
        r2 = x * x + y * y + (z - 1.5) ** 2
        return (r2 <= 1.5**2) & (r2 >= 1.2**2)
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 3.0), res, LIFT)


def dome(res):
    """A wide low dome: half an ellipsoid 3 m across and 0.7 m tall on a flat base."""
    return _grid(lambda x, y, z: (x * x + y * y) / 1.5**2 + z * z / 0.7**2 <= 1.0, (-1.5, -1.5, 0.0),
                 (1.5, 1.5, 0.7), res, LIFT)


def ground(res):
    """A round 3 m crown that sits on the ground (its bottom at z = 0)."""
    return _grid(lambda x, y, z: x * x + y * y + (z - 1.5) ** 2 <= 1.5**2, (-1.5, -1.5, 0.0), (1.5, 1.5, 3.0),
                 res, 0.0)


MAKERS = {name: globals()[name] for name in NAMES}


def novel_crown(name, resolution=96):
    """The VoxelGrid of one novel crown (``resolution`` cells across its largest side)."""
    return MAKERS[name](resolution)


# -- the second set (session 6, `--crowns novel2`): what artists select that the first set lacks --
NAMES2 = ("tipcone", "umbrella", "cypress", "hoop", "banana", "cube", "pear", "lollipop", "hand", "offset",
          "tiny", "sunk", "floating")
#: where the off-centre crown sits (x, y): beside the origin, as an artist leaves a crown they moved
OFFSET = (0.7, 2.5)


def _ball(x, y, z, centre, radius):
    return (x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2 <= radius**2


def _balls(parts):
    """The inside test of the union of balls ``parts`` ((centre, radius), ...)."""
    def inside(x, y, z):
        out = np.zeros(np.broadcast(x, y, z).shape, bool)
        for centre, radius in parts:
            out = out | _ball(x, y, z, centre, radius)
        return out
    return inside


def tipcone(res):
    """A cone standing on its tip: 3 m tall, 3 m across at the top (an inverted cone, a vase)."""
    return _grid(lambda x, y, z: np.sqrt(x * x + y * y) <= 0.5 * z, (-1.5, -1.5, 0.0), (1.5, 1.5, 3.0), res, LIFT)


def umbrella(res):
    """A flat wide disc with a domed top: 3 m across, 0.25 m thick at the rim, 0.6 m in the middle."""
    def inside(x, y, z):
        r2 = x * x + y * y
        return (r2 <= 1.5**2) & (z <= 0.25 + 0.35 * (1.0 - r2 / 1.5**2))
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 0.6), res, LIFT)


def cypress(res):
    """A cypress: a narrow flame 0.64 m wide and 3 m tall, widest a third of the way up, pointed top."""
    def inside(x, y, z):
        t = np.where(z < 1.0, (z - 1.0) / 1.0, (z - 1.0) / 2.0)
        return x * x + y * y <= 0.32**2 * np.clip(1.0 - t * t, 0.0, None)
    return _grid(inside, (-0.32, -0.32, 0.0), (0.32, 0.32, 3.0), res, LIFT)


def hoop(res):
    """A thin ring lying flat: 3 m across, its tube 0.5 m thick (a thinner torus than the gallery's)."""
    def inside(x, y, z):
        return (np.sqrt(x * x + y * y) - 1.25) ** 2 + (z - 0.25) ** 2 <= 0.25**2
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 0.5), res, LIFT)


def banana(res):
    """A crescent: a 0.6 m tube bent along a lower half circle, both ends up (a banana lying down)."""
    bend, radius = 1.3, 0.3
    centre_z = bend + radius  # the arc's lowest point rests on the box's bottom

    def inside(x, y, z):
        angle = np.arctan2(z - centre_z, x)
        on_arc = (angle <= np.radians(-20.0)) & (angle >= np.radians(-160.0))
        r = np.sqrt(x * x + (z - centre_z) ** 2)
        tube = on_arc & ((r - bend) ** 2 + y * y <= radius**2)
        ends = [(bend * np.cos(np.radians(a)), 0.0, centre_z + bend * np.sin(np.radians(a))) for a in (-20, -160)]
        return tube | _ball(x, y, z, ends[0], radius) | _ball(x, y, z, ends[1], radius)
    return _grid(inside, (-1.6, -0.3, 0.0), (1.6, 0.3, 1.5), res, LIFT)


def cube(res):
    """The default cube scaled to 2.5 m: flat faces and sharp corners."""
    return _grid(lambda x, y, z: (np.abs(x) <= 1.25) & (np.abs(y) <= 1.25) & (z <= 2.5),
                 (-1.25, -1.25, 0.0), (1.25, 1.25, 2.5), res, LIFT)


def pear(res):
    """A pear: a 1.9 m ball below, a 1.1 m ball above, blended smoothly (3 m tall)."""
    def inside(x, y, z):
        low = np.sqrt(x * x + y * y + (z - 0.95) ** 2) - 0.95
        high = np.sqrt(x * x + y * y + (z - 2.45) ** 2) - 0.55
        k = 0.4  # polynomial smooth minimum of the two distances: a waist, not a crease
        h = np.clip(0.5 + 0.5 * (high - low) / k, 0.0, 1.0)
        return high * (1 - h) + low * h - k * h * (1 - h) <= 0.0
    return _grid(inside, (-0.95, -0.95, 0.0), (0.95, 0.95, 3.0), res, LIFT)


def lollipop(res):
    """A 1.6 m ball on a long thin stick (0.24 m across, 1.4 m tall): the artist selected both."""
    def inside(x, y, z):
        return _ball(x, y, z, (0.0, 0.0, 2.2), 0.8) | ((x * x + y * y <= 0.12**2) & (z <= 1.6))
    return _grid(inside, (-0.8, -0.8, 0.0), (0.8, 0.8, 3.0), res, LIFT)


def hand(res):
    """A hand held up: a palm 1.1 m wide with four fingers (0.24 m thick, about 1.2 m long) fanned up
    and a thumb out to the side, 0.4 m deep."""
    def inside(x, y, z):
        palm = (x / 0.55) ** 2 + (y / 0.2) ** 2 + ((z - 0.6) / 0.6) ** 2 <= 1.0
        fingers = palm
        for base_x, tip_x, tip_z in ((-0.4, -0.75, 2.4), (-0.13, -0.2, 2.75), (0.13, 0.25, 2.8), (0.4, 0.7, 2.45)):
            fingers = fingers | _capsule(x, y, z, (base_x, 0.0, 1.0), (tip_x, 0.0, tip_z), 0.12)
        return fingers | _capsule(x, y, z, (0.45, 0.0, 0.5), (1.3, 0.0, 1.2), 0.13)
    return _grid(inside, (-0.9, -0.2, 0.0), (1.45, 0.2, 2.95), res, LIFT)


def offset(res):
    """A 2.4 m ball beside the origin (x 0.7 m, y 2.5 m), as a crown the artist moved over."""
    grid = _grid(lambda x, y, z: _ball(x, y, z, (0.0, 0.0, 1.2), 1.2), (-1.2, -1.2, 0.0), (1.2, 1.2, 2.4), res, LIFT)
    return VoxelGrid(grid.occupancy, grid.origin + np.array([OFFSET[0], OFFSET[1], 0.0]), grid.voxel_size)


def tiny(res):
    """A bonsai crown: a ball 0.4 m across, 0.15 m above the ground."""
    return _grid(lambda x, y, z: _ball(x, y, z, (0.0, 0.0, 0.2), 0.2), (-0.2, -0.2, 0.0), (0.2, 0.2, 0.4), res, 0.15)


def sunk(res):
    """A 0.4 m crown modelled at the origin, so its lower half is below z = 0 (Suzanne added at
    the 3D cursor and scaled down): the trunk stands ``trunk_length`` below it."""
    return _grid(lambda x, y, z: _ball(x, y, z, (0.0, 0.0, 0.2), 0.2), (-0.2, -0.2, 0.0), (0.2, 0.2, 0.4), res, -0.2)


def floating(res):
    """Four separate balls at different heights (floating cloud puffs, a topiary of pom-poms):
    the largest low in the middle, one a metre above it, two at the sides."""
    parts = (((0.0, 0.0, 0.7), 0.7), ((0.3, 0.0, 2.45), 0.45), ((-1.15, 0.2, 1.2), 0.35), ((1.2, -0.2, 0.9), 0.3))

    return _grid(_balls(parts), (-1.5, -0.7, 0.0), (1.5, 0.7, 2.9), res, LIFT)


MAKERS.update({name: globals()[name] for name in NAMES2})


# -- the third set (session 7, `--crowns novel3`): shapes that stress the growth differently ---------
NAMES3 = ("kidney", "hourglass", "tilted", "helix", "vase", "tee", "wye", "parasol", "windswept", "cluster",
          "mini", "huge", "faraway")
#: the huge crown's size (an old oak, 30 m across) and where the far-off crown sits (x, y, z of its
#: bottom's centre): a tree placed in a big scene, kilometres from the world origin
HUGE = 30.0
FARAWAY = (2400.0, -1700.0, 1.5)


def _rotate_x(y, z, degrees):
    """(y, z) turned by ``degrees`` about the x axis (for shapes written upright, then tipped)."""
    a = np.radians(degrees)
    return y * np.cos(a) + z * np.sin(a), -y * np.sin(a) + z * np.cos(a)


def kidney(res):
    """A kidney / crescent seen from above: a 3 m round crown 1.8 m tall with a 1.4 m bite taken out of
    its -y side, so the root (under the centre of mass) stands beside a notch."""
    def inside(x, y, z):
        body = (x * x + y * y) / 1.5**2 + (z - 0.9) ** 2 / 0.9**2 <= 1.0
        bite = x * x + (y + 1.45) ** 2 <= 0.95**2
        return body & ~bite
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 1.8), res, LIFT)


def hourglass(res):
    """Two cones tip to tip: 2.4 m across at the bottom and the top, a waist 0.3 m wide halfway up."""
    def inside(x, y, z):
        return np.sqrt(x * x + y * y) <= 0.15 + 1.05 * np.abs(z - 1.5) / 1.5
    return _grid(inside, (-1.2, -1.2, 0.0), (1.2, 1.2, 3.0), res, LIFT)


def tilted(res):
    """A torus (ring 2.3 m across, tube 0.7 m thick) tipped 50 degrees about x: neither lying nor standing."""
    centre = 1.3

    def inside(x, y, z):
        v, w = _rotate_x(y, z - centre, 50.0)
        return (np.sqrt(x * x + v * v) - 0.8) ** 2 + w * w <= 0.35**2
    return _grid(inside, (-1.2, -1.2, 0.0), (1.2, 1.2, 2.6), res, LIFT)


def helix(res):
    """Eleven separate balls (0.5 m) on a rising helix, 1.25 turns, 2.4 m across and 2.6 m tall:
    a spiral topiary, every ball its own crown part."""
    t = np.linspace(0.0, 1.25 * 2 * np.pi, 11)
    centres = np.column_stack([0.95 * np.cos(t), 0.95 * np.sin(t), 0.25 + 2.1 * t / t[-1]])

    def inside(x, y, z):
        out = np.zeros(np.broadcast(x, y, z).shape, bool)
        for c in centres:
            out = out | _ball(x, y, z, c, 0.25)
        return out
    return _grid(inside, (-1.2, -1.2, 0.0), (1.2, 1.2, 2.6), res, LIFT)


def vase(res):
    """A thin-walled vase, open at the top: a surface of revolution 3 m tall (0.8 m wide at the foot,
    2.6 m at the belly, 1.6 m at the mouth), its wall 0.16 m thick, a 0.2 m solid floor."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        outer = 0.4 + 0.9 * np.sin(np.pi * np.clip(z, 0.0, 3.0) / 3.6)
        wall = (r <= outer) & (r >= outer - 0.16)
        floor = (r <= outer) & (z <= 0.2)
        return (wall | floor) & (z <= 3.0)
    return _grid(inside, (-1.3, -1.3, 0.0), (1.3, 1.3, 3.0), res, LIFT)


def tee(res):
    """A block letter T, extruded 0.5 m: a bar 3 m wide and 0.6 m tall on a stem 0.6 m wide, 3 m tall
    in all (a sign or logo the artist wants to grow a tree into)."""
    def inside(x, y, z):
        bar = (np.abs(x) <= 1.5) & (z >= 2.4)
        stem = np.abs(x) <= 0.3
        return (np.abs(y) <= 0.25) & (bar | stem) & (z <= 3.0)
    return _grid(inside, (-1.5, -0.25, 0.0), (1.5, 0.25, 3.0), res, LIFT)


def wye(res):
    """A block letter Y, extruded 0.5 m: a stem 0.5 m wide and 1.3 m tall, two arms 0.5 m thick rising
    out to the top corners (3 m across, 3 m tall)."""
    def inside(x, y, z):
        stem = _capsule(x, 0.0 * y, z, (0.0, 0.0, 0.0), (0.0, 0.0, 1.3), 0.25)
        left = _capsule(x, 0.0 * y, z, (0.0, 0.0, 1.3), (-1.25, 0.0, 2.75), 0.25)
        right = _capsule(x, 0.0 * y, z, (0.0, 0.0, 1.3), (1.25, 0.0, 2.75), 0.25)
        return (np.abs(y) <= 0.25) & (stem | left | right) & (z >= 0.0)
    return _grid(inside, (-1.5, -0.25, 0.0), (1.5, 0.25, 3.0), res, LIFT)


def parasol(res):
    """A broad low mushroom: a cap 3 m across and 0.45 m thick on a thin tall stalk (0.16 m wide,
    2.2 m tall): the stalk is five voxels across at the gallery's detail."""
    def inside(x, y, z):
        r2 = x * x + y * y
        cap = (r2 <= 1.5**2) & (z >= 2.2) & (z <= 2.2 + 0.45 * np.sqrt(np.clip(1.0 - r2 / 1.5**2, 0.0, 1.0)) + 0.05)
        stalk = (r2 <= 0.08**2) & (z <= 2.25)
        return cap | stalk
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 2.7), res, LIFT)


def windswept(res):
    """A wind-swept crown: an ellipsoid (2 m wide, 2.2 m tall) sheared 0.9 m toward +x per metre of
    height and flattened on its windward (-x) side, as a tree on a coast grows."""
    def inside(x, y, z):
        u = x + 0.6 - 0.9 * z  # undo the shear: u is the crown's own across
        body = (u / 1.0) ** 2 + (y / 1.0) ** 2 + ((z - 1.1) / 1.1) ** 2 <= 1.0
        return body & (u >= -0.6)
    return _grid(inside, (-1.6, -1.0, 0.0), (1.6, 1.0, 2.2), res, LIFT)


def cluster(res):
    """Seven overlapping balls (a cumulus crown): one 1.4 m in the middle, six 0.9-1.1 m around it at
    different heights, each running into its neighbours."""
    angles = np.radians([0, 60, 120, 180, 240, 300])
    parts = [((0.0, 0.0, 1.3), 0.7)] + [((0.95 * np.cos(a), 0.95 * np.sin(a), 0.6 + 0.25 * k), 0.45 + 0.02 * k)
                                        for k, a in enumerate(angles)]

    return _grid(_balls(parts), (-1.5, -1.5, 0.0), (1.5, 1.5, 2.1), res, LIFT)


def mini(res):
    """A 0.2 m crown (a bonsai in a scene modelled in metres): a ball 0.2 m across, 0.1 m above the ground."""
    return _grid(lambda x, y, z: _ball(x, y, z, (0.0, 0.0, 0.1), 0.1), (-0.1, -0.1, 0.0), (0.1, 0.1, 0.2), res, 0.1)


def huge(res):
    """An old oak's crown, 30 m across and 22 m tall, its bottom 6 m above the ground."""
    half = HUGE / 2
    return _grid(lambda x, y, z: (x * x + y * y) / half**2 + (z - 11.0) ** 2 / 11.0**2 <= 1.0,
                 (-half, -half, 0.0), (half, half, 22.0), res, 6.0)


def faraway(res):
    """A 3 m ball crown kilometres from the world origin (``FARAWAY``): float precision and the
    root's placement, far from where everything was tuned."""
    grid = _grid(lambda x, y, z: _ball(x, y, z, (0.0, 0.0, 1.5), 1.5), (-1.5, -1.5, 0.0), (1.5, 1.5, 3.0), res,
                 FARAWAY[2])
    return VoxelGrid(grid.occupancy, grid.origin + np.array([FARAWAY[0], FARAWAY[1], 0.0]), grid.voxel_size)


MAKERS.update({name: globals()[name] for name in NAMES3})


# -- the fourth set (session 8, `--crowns novel4`): silhouettes, overhangs and holes none of the rules met --
NAMES4 = ("bolt", "ell", "ramp", "mushrooms", "bowl", "crescent", "disc", "cascade", "spire", "twins",
          "tunnel", "tiers")


def _in_prism(x, y, z, polygon, depth):
    """A polygon in the x-z plane (z from the crown's bottom), extruded ``depth`` metres along y."""
    return (np.abs(y) <= depth / 2) & _in_polygon(x, z, np.asarray(polygon, float))


def bolt(res):
    """A lightning bolt, extruded 0.5 m: three slanted strokes about 0.55 m thick zig-zagging down
    3 m, the lowest point off to one side (a logo; every stroke overhangs the one below)."""
    polygon = [(-0.2, 3.0), (0.9, 3.0), (0.25, 1.85), (0.95, 1.85), (-0.35, 0.0), (0.05, 1.25),
               (-0.75, 1.25)]
    return _grid(lambda x, y, z: _in_prism(x, y, z, polygon, 0.5), (-0.8, -0.25, 0.0), (1.0, 0.25, 3.0),
                 res, LIFT)


def ell(res):
    """An L lying on its side: a bar 3 m long and 0.6 m square along x at the crown's bottom, and an
    upright 0.6 m square and 2.4 m tall at its +x end (an armchair's side, a step)."""
    def inside(x, y, z):
        bar = (z <= 0.6)
        upright = (x >= 0.9)
        return (np.abs(y) <= 0.3) & (np.abs(x) <= 1.5) & (bar | upright) & (z <= 3.0)
    return _grid(inside, (-1.5, -0.3, 0.0), (1.5, 0.3, 3.0), res, LIFT)


def ramp(res):
    """A spiral ramp: a band 0.5 m wide and 0.3 m thick winding 1.5 turns up round an empty core
    (radius 1.0 m to its middle), rising 2.7 m (a continuous helix, not separate balls)."""
    turns, rise, radius = 1.5, 2.7, 1.0

    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        angle = np.mod(np.arctan2(y, x), 2 * np.pi)
        pitch = rise / turns
        out = np.zeros(np.broadcast(x, y, z).shape, bool)
        for k in range(int(np.ceil(turns)) + 1):  # each winding's height at this angle
            centre_z = 0.15 + (angle / (2 * np.pi) + k) * pitch
            within = (angle / (2 * np.pi) + k) <= turns
            out = out | (within & (np.abs(z - centre_z) <= 0.15) & (np.abs(r - radius) <= 0.25))
        return out
    return _grid(inside, (-1.25, -1.25, 0.0), (1.25, 1.25, 3.0), res, LIFT)


def mushrooms(res):
    """A cluster of four mushrooms from one low foot: stalks 0.2 m thick leaning out to caps 0.8-1.2 m
    across at 1.2-2.6 m (a fairy-ring topiary: each cap a separate part joined only near the foot)."""
    caps = (((0.0, 0.0, 2.6), 0.6), ((0.95, 0.2, 1.8), 0.5), ((-0.9, 0.35, 1.5), 0.45), ((0.1, -0.95, 1.2), 0.4))

    def inside(x, y, z):
        out = _ball(x, y, z, (0.0, 0.0, 0.2), 0.3) & (z >= 0.0)
        for (cx, cy, cz), r in caps:
            cap = ((x - cx) ** 2 + (y - cy) ** 2) / r**2 + (z - cz) ** 2 / (0.45 * r) ** 2 <= 1.0
            out = out | (cap & (z >= cz - 0.1 * r)) | _capsule(x, y, z, (0.0, 0.0, 0.2), (cx, cy, cz), 0.1)
        return out
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 2.9), res, LIFT)


def bowl(res):
    """A bowl upside down: a half shell 3 m across and 0.3 m thick, open underneath, so the trunk
    rises into a hollow and every limb must turn out and over its rim or up through its roof."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y + z * z)
        return (r <= 1.5) & (r >= 1.2) & (z >= 0.0)
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 1.5), res, LIFT)


def crescent(res):
    """A crescent moon standing upright in the x-z plane, 0.6 m thick: a 3 m disc less a 2.4 m disc
    pushed toward +x, so both horns reach right, one up and one down over the trunk's side."""
    def inside(x, y, z):
        outer = x * x + (z - 1.5) ** 2 <= 1.5**2
        bite = (x - 0.75) ** 2 + (z - 1.5) ** 2 <= 1.2**2
        return (np.abs(y) <= 0.3) & outer & ~bite
    return _grid(inside, (-1.5, -0.3, 0.0), (1.5, 0.3, 3.0), res, LIFT)


def disc(res):
    """A thin disc 3 m across and 0.25 m thick, tilted 35 degrees about x (a canopy on a slope, a
    plate on edge): neither flat nor upright."""
    centre = 0.9

    def inside(x, y, z):
        v, w = _rotate_x(y, z - centre, 35.0)
        return (x * x + v * v <= 1.5**2) & (np.abs(w) <= 0.125)
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 1.8), res, LIFT)


def cascade(res):
    """A cascade bonsai's crown: a small pad over the trunk and a long arm that arches out and hangs
    down past it to 0.2 m off the ground (its lowest part 1.3 m below the pad's bottom), ending in a pad."""
    def inside(x, y, z):
        # z here is from the box's bottom, which sits 0.2 m above the ground (lift below)
        top = ((x + 0.6) ** 2 + y * y) / 0.7**2 + (z - 2.1) ** 2 / 0.4**2 <= 1.0
        arm = (_capsule(x, y, z, (-0.3, 0.0, 2.1), (0.6, 0.0, 1.9), 0.2)
               | _capsule(x, y, z, (0.6, 0.0, 1.9), (1.1, 0.0, 1.0), 0.2)
               | _capsule(x, y, z, (1.1, 0.0, 1.0), (1.2, 0.0, 0.3), 0.2))
        foot = (((x - 1.2) ** 2 + y * y) / 0.45**2 + (z - 0.3) ** 2 / 0.3**2 <= 1.0)
        return top | arm | foot
    return _grid(inside, (-1.3, -0.7, 0.0), (1.65, 0.7, 2.5), res, 0.2)


def spire(res):
    """A very thin tall cypress: 0.36 m wide and 3.2 m tall (1 : 9), so its whole width is a dozen
    voxels at the gallery's detail."""
    def inside(x, y, z):
        t = (z - 1.1) / np.where(z < 1.1, 1.1, 2.1)
        return x * x + y * y <= 0.18**2 * np.clip(1.0 - t * t, 0.0, None)
    return _grid(inside, (-0.18, -0.18, 0.0), (0.18, 0.18, 3.2), res, LIFT)


def twins(res):
    """Two round crowns 1.5 m across side by side, just touching (a 0.1 m wide contact), as two
    trees' crowns merge: the root stands under the contact."""
    return _grid(_balls((((-0.74, 0.0, 0.75), 0.75), ((0.74, 0.0, 0.75), 0.75))), (-1.5, -0.75, 0.0),
                 (1.5, 0.75, 1.5), res, LIFT)


def tunnel(res):
    """A round crown 3 m across with a tunnel 1 m wide straight through it along y, a little above
    its middle (a walk-through topiary): the trunk's way up is blocked over the middle."""
    def inside(x, y, z):
        body = x * x + y * y + (z - 1.5) ** 2 <= 1.5**2
        hole = x * x + (z - 1.6) ** 2 <= 0.5**2
        return body & ~hole
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 3.0), res, LIFT)


def tiers(res):
    """Three separate flat pads, one above the other (cloud pruning): 3 m, 2.2 m and 1.3 m across,
    0.35 m thick, with 0.5 m of air between them."""
    pads = ((0.0, 1.5), (0.85, 1.1), (1.7, 0.65))

    def inside(x, y, z):
        out = np.zeros(np.broadcast(x, y, z).shape, bool)
        for bottom, radius in pads:
            out = out | ((x * x + y * y <= radius**2) & (z >= bottom) & (z <= bottom + 0.35))
        return out
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 2.05), res, LIFT)


MAKERS.update({name: globals()[name] for name in NAMES4})


# -- the fifth set (session 9, `--crowns novel5`): narrow parts a tree must reach, without the real meshes --
NAMES5 = ("kettle", "mouse", "table")


def _torus_y(x, y, z, centre, major, minor):
    """A ring standing in the x-z plane round ``centre``."""
    cx, _, cz = centre
    ring = np.sqrt((x - cx) ** 2 + (z - cz) ** 2) - major
    return ring * ring + y * y <= minor * minor


def kettle(res):
    """A kettle 3 m across, like the teapot but made here: a squat body 2 m wide and 1.2 m tall, a
    ring handle 0.16 m thick standing out 0.45 m on one side, a spout 0.3 m thick at the body
    narrowing to 0.12 m, tilted 45 degrees up on the other, and a knob 0.24 m wide on the lid: three
    narrow parts joined to the body only where they meet it."""
    def inside(x, y, z):
        body = (x * x + y * y) / 1.0**2 + (z - 0.6) ** 2 / 0.6**2 <= 1.0
        handle = _torus_y(x, y, z, (-0.95, 0.0, 0.65), 0.4, 0.08) & (x <= -0.85)
        spout = _cone_between(x, y, z, (0.75, 0.0, 0.45), (1.45, 0.0, 1.15), 0.15, 0.06)
        knob = _capsule(x, y, z, (0.0, 0.0, 1.15), (0.0, 0.0, 1.32), 0.12)
        return body | handle | spout | knob
    return _grid(inside, (-1.5, -1.0, 0.0), (1.5, 1.0, 1.45), res, LIFT)


def mouse(res):
    """A mouse's head: a ball 1.8 m across with two round ears 0.84 m across and 0.16 m thin standing
    out from its upper sides, facing forward (Suzanne's and the bunny's ears, made here)."""
    def inside(x, y, z):
        head = _ball(x, y, z, (0.0, 0.0, 0.9), 0.9)
        ears = [((x - side * 1.05) ** 2 + (z - 1.6) ** 2 <= 0.42**2) & (np.abs(y) <= 0.08) for side in (-1, 1)]
        return head | ears[0] | ears[1]
    return _grid(inside, (-1.5, -0.9, 0.0), (1.5, 0.9, 2.05), res, LIFT)


def table(res):
    """A table: a top 3 m by 1.6 m and 0.2 m thick on four legs 0.16 m square hanging 1.3 m below it
    (a cow's legs, made here: narrow parts under the crown's body, beside the trunk's way up)."""
    def inside(x, y, z):
        top = (np.abs(x) <= 1.5) & (np.abs(y) <= 0.8) & (z >= 1.3)
        legs = ((np.abs(np.abs(x) - 1.3) <= 0.08) & (np.abs(np.abs(y) - 0.6) <= 0.08))
        return top | legs
    return _grid(inside, (-1.5, -0.8, 0.0), (1.5, 0.8, 1.5), res, LIFT)


def _cone_between(x, y, z, a, b, radius_a, radius_b):
    """A truncated cone from point a (radius ``radius_a``) to b (``radius_b``)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    t = ((x - a[0]) * axis[0] + (y - a[1]) * axis[1] + (z - a[2]) * axis[2]) / length**2
    px, py, pz = x - a[0] - t * axis[0], y - a[1] - t * axis[1], z - a[2] - t * axis[2]
    radius = radius_a + (radius_b - radius_a) * np.clip(t, 0.0, 1.0)
    return (t >= 0.0) & (t <= 1.0) & (px * px + py * py + pz * pz <= radius * radius)


MAKERS.update({name: globals()[name] for name in NAMES5})


# -- the sixth set (session 10, `--crowns novel6`): things artists model that no earlier set has --------
NAMES6 = ("dog", "bird", "chair", "amphora", "ess", "ringpost", "rocket", "cloud", "rabbit", "snake", "goblet",
          "tophat")


def _ellipsoid(x, y, z, centre, semi):
    return sum(((c - o) / s) ** 2 for c, o, s in zip((x, y, z), centre, semi)) <= 1.0


def _near_polyline(u, v, points, radius):
    """Points (u, v) (broadcast arrays in one plane) within ``radius`` of the open polyline ``points``:
    a round stroke, as a letter's or a path's outline is drawn."""
    points = np.asarray(points, float)
    best = np.full(np.broadcast(u, v).shape, np.inf)
    for (u0, v0), (u1, v1) in zip(points[:-1], points[1:]):
        du, dv = u1 - u0, v1 - v0
        t = np.clip(((u - u0) * du + (v - v0) * dv) / (du * du + dv * dv), 0.0, 1.0)
        best = np.minimum(best, (u - u0 - t * du) ** 2 + (v - v0 - t * dv) ** 2)
    return best <= radius * radius


def _s_curve(centre_low, centre_high, radius, samples=48):
    """The centre line of an S: an arc round ``centre_high`` from its right side over the top to its
    bottom, then round ``centre_low`` from its top over the right side to its lower left (u, v)."""
    top = np.radians(np.linspace(20.0, 270.0, samples))
    low = np.radians(np.linspace(90.0, -160.0, samples))
    upper = np.column_stack([centre_high[0] + radius * np.cos(top), centre_high[1] + radius * np.sin(top)])
    lower = np.column_stack([centre_low[0] + radius * np.cos(low), centre_low[1] + radius * np.sin(low)])
    return np.vstack([upper, lower[1:]])


def dog(res):
    """A four-legged animal from primitives: a body 2 m long and 0.8 m thick on four legs 0.2 m thick
    and 1.1 m long, a neck rising to a head in front and a thin tail (0.12 m) raised behind."""
    def inside(x, y, z):
        body = _ellipsoid(x, y, z, (0.0, 0.0, 1.3), (1.0, 0.4, 0.4))
        legs = np.zeros(np.broadcast(x, y, z).shape, bool)
        for sx in (-1, 1):
            for sy in (-1, 1):
                legs = legs | _capsule(x, y, z, (0.7 * sx, 0.22 * sy, 1.2), (0.7 * sx, 0.22 * sy, 0.1), 0.1)
        neck = _capsule(x, y, z, (0.85, 0.0, 1.45), (1.15, 0.0, 1.95), 0.17)
        head = _ellipsoid(x, y, z, (1.3, 0.0, 2.05), (0.32, 0.18, 0.2))
        tail = _capsule(x, y, z, (-0.95, 0.0, 1.45), (-1.4, 0.0, 1.95), 0.06)
        return body | legs | neck | head | tail
    return _grid(inside, (-1.5, -0.4, 0.0), (1.62, 0.4, 2.25), res, LIFT)


def bird(res):
    """A bird with its wings spread: a body 1.6 m long (facing +y) and a head, two thin wings 0.12 m
    thick reaching 1.5 m out to each side in a shallow V, and a flat tail fan behind."""
    def inside(x, y, z):
        body = _ellipsoid(x, y, z, (0.0, 0.0, 0.35), (0.3, 0.8, 0.33))
        head = _ball(x, y, z, (0.0, 0.8, 0.55), 0.22)
        span = np.abs(x)
        chord = 0.45 * np.clip(1.0 - (span / 1.5) ** 2, 0.0, None)
        wings = (span >= 0.1) & (span <= 1.5) & (np.abs(y) <= chord) & (np.abs(z - 0.45 - 0.3 * (span - 0.1)) <= 0.06)
        fan = (y <= -0.6) & (y >= -1.2) & (np.abs(x) <= 0.12 + 0.45 * (-0.6 - y)) & (np.abs(z - 0.4) <= 0.05)
        return body | head | wings | fan
    return _grid(inside, (-1.5, -1.2, 0.0), (1.5, 1.05, 0.95), res, LIFT)


def chair(res):
    """A chair: a seat 1.4 m square and 0.14 m thick on four legs 0.12 m square and 1.2 m tall, and a
    back 0.12 m thick rising 1.65 m above the seat along one edge (+y)."""
    def inside(x, y, z):
        seat = (np.abs(x) <= 0.7) & (np.abs(y) <= 0.7) & (z >= 1.2) & (z <= 1.34)
        legs = (np.abs(np.abs(x) - 0.62) <= 0.06) & (np.abs(np.abs(y) - 0.62) <= 0.06) & (z >= 0.0) & (z <= 1.2)
        back = (np.abs(x) <= 0.7) & (np.abs(y - 0.64) <= 0.06) & (z >= 1.34) & (z <= 3.0)
        return seat | legs | back
    return _grid(inside, (-0.7, -0.7, 0.0), (0.7, 0.7, 3.0), res, LIFT)


def amphora(res):
    """A two-handled amphora 3 m tall: a solid belly 1.7 m wide narrowing to a neck 0.5 m wide and a
    lip, with a loop handle 0.14 m thick on each side from the shoulder up to the neck."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        belly = 0.25 + 0.6 * np.sin(np.pi * np.clip(z / 2.25, 0.0, 1.0))
        lip = np.where((z >= 2.75) & (z <= 2.9), 0.36, 0.25)
        body = (z >= 0.0) & (z <= 2.9) & (r <= np.maximum(belly, lip))
        handles = np.zeros(np.broadcast(x, y, z).shape, bool)
        for side in (-1, 1):
            path = [(0.55 * side, 2.0), (0.95 * side, 2.25), (0.95 * side, 2.55), (0.25 * side, 2.7)]
            handles = handles | (_near_polyline(x, z, path, 0.07) & (np.abs(y) <= 0.07))
        return body | handles
    return _grid(inside, (-1.05, -0.85, 0.0), (1.05, 0.85, 2.9), res, LIFT)


def ess(res):
    """A block letter S, a round stroke 0.5 m thick extruded 0.5 m: two arcs 1.5 m across, 3 m tall in
    all, whose ends overhang the strokes below them."""
    line = _s_curve((0.0, 0.75), (0.0, 2.25), 0.75)
    return _grid(lambda x, y, z: (np.abs(y) <= 0.25) & (z >= 0.0) & _near_polyline(x, z, line, 0.25),
                 (-1.0, -0.25, 0.0), (1.0, 0.25, 3.0), res, LIFT)


def ringpost(res):
    """A ring standing upright on a thin post: a ring 2.3 m across, its tube 0.4 m thick, on a post
    0.2 m square and 0.9 m tall that runs into its bottom (a sign, a hoop on a stand)."""
    def inside(x, y, z):
        ring = _torus_y(x, y, z, (0.0, 0.0, 1.85), 0.95, 0.2)
        post = (np.abs(x) <= 0.1) & (np.abs(y) <= 0.1) & (z >= 0.0) & (z <= 0.95)
        return ring | post
    return _grid(inside, (-1.15, -0.2, 0.0), (1.15, 0.2, 3.05), res, LIFT)


def rocket(res):
    """A rocket: a body 0.7 m wide and 2.1 m long with a nose cone to 3 m, on three fins 0.1 m thin
    at 120 degrees reaching 1 m out from the axis at the bottom."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        body = (z >= 0.2) & (z <= 2.3) & (r <= 0.35)
        nose = (z > 2.3) & (z <= 3.0) & (r <= 0.35 * (3.0 - z) / 0.7)
        fins = np.zeros(np.broadcast(x, y, z).shape, bool)
        for angle in np.radians([90.0, 210.0, 330.0]):
            out = x * np.cos(angle) + y * np.sin(angle)
            across = -x * np.sin(angle) + y * np.cos(angle)
            fins = fins | ((np.abs(across) <= 0.05) & (out >= 0.2) & (out <= 1.0) & (z >= 0.0)
                           & (z <= 1.2 - (out - 0.3) * 1.0 / 0.7))
        return body | nose | fins
    return _grid(inside, (-1.0, -1.0, 0.0), (1.0, 1.0, 3.0), res, LIFT)


def cloud(res):
    """A cartoon cloud in three tiers, flat underneath: five puffs in a row below, three above them and
    one on top, 3 m long and 1.2 m deep."""
    parts = ([((x, 0.05 * (-1) ** k, 0.3), 0.5) for k, x in enumerate((-1.0, -0.5, 0.0, 0.5, 1.0))]
             + [((x, 0.0, 0.9), 0.5) for x in (-0.55, 0.0, 0.55)] + [((0.05, 0.0, 1.45), 0.45)])
    puffs = _balls(parts)
    return _grid(lambda x, y, z: puffs(x, y, z) & (z >= 0.0), (-1.5, -0.6, 0.0), (1.5, 0.6, 1.9), res, LIFT)


def rabbit(res):
    """A sitting rabbit: a round body 1.4 m across, a head 0.84 m on its front top and two long ears
    0.2 m thick rising 1.1 m above the head, a little apart."""
    def inside(x, y, z):
        body = _ball(x, y, z, (0.0, 0.0, 0.7), 0.7)
        head = _ball(x, y, z, (0.45, 0.0, 1.55), 0.42)
        ears = _capsule(x, y, z, (0.45, 0.15, 1.85), (0.3, 0.32, 2.9), 0.1) | _capsule(
            x, y, z, (0.45, -0.15, 1.85), (0.3, -0.32, 2.9), 0.1)
        tail = _ball(x, y, z, (-0.72, 0.0, 0.5), 0.18)
        return body | head | ears | tail
    return _grid(inside, (-0.9, -0.7, 0.0), (0.9, 0.7, 3.0), res, LIFT)


def snake(res):
    """A bonsai's flat S seen from above: a band 0.6 m wide and 0.35 m thick winding in an S 3 m long
    across the ground plan (a pad an artist draws as one curve): no part of it over another."""
    line = _s_curve((0.0, -0.75), (0.0, 0.75), 0.75)
    return _grid(lambda x, y, z: (z >= 0.0) & (z <= 0.35) & _near_polyline(x, y, line, 0.3), (-1.05, -1.5, 0.0),
                 (1.05, 1.55, 0.35), res, LIFT)


def goblet(res):
    """A goblet: a foot 1 m across and 0.1 m thick, a stem 0.2 m thick and 1 m tall, and an inverted
    solid cone from the stem's top to 2.6 m across at 3 m (a crown on a thin trunk, widest at the top)."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        foot = (r <= 0.5) & (z >= 0.0) & (z <= 0.1)
        stem = (r <= 0.1) & (z >= 0.0) & (z <= 1.1)
        bowl = (z >= 1.0) & (z <= 3.0) & (r <= 0.1 + 1.2 * (z - 1.0) / 2.0)
        return foot | stem | bowl
    return _grid(inside, (-1.3, -1.3, 0.0), (1.3, 1.3, 3.0), res, LIFT)


def tophat(res):
    """A top hat: a brim 3 m across and 0.12 m thin at the bottom, under a crown 1.5 m across and 1.5 m
    tall (the trunk meets the thin brim first; the wide flat part lies below the body)."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        return (z >= 0.0) & (((r <= 1.5) & (z <= 0.12)) | ((r <= 0.75) & (z <= 1.62)))
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 1.62), res, LIFT)


MAKERS.update({name: globals()[name] for name in NAMES6})


# -- the seventh set (session 12, `--crowns novel7`): shapes no generator was tuned on, for judging --------
NAMES7 = ("giraffe", "cactus", "lamp", "car", "duck", "person", "candelabra", "fish", "palm", "anvil", "pretzel",
          "bell")


def giraffe(res):
    """A giraffe: a body 1.3 m long on four legs 0.14 m thick and 1.3 m long, and a neck 0.22 m thick
    leaning forward 1.4 m up to a small head at 3 m (a crown whose highest part is a thin reach)."""
    def inside(x, y, z):
        body = _ellipsoid(x, y, z, (-0.3, 0.0, 1.45), (0.65, 0.3, 0.3))
        legs = np.zeros(np.broadcast(x, y, z).shape, bool)
        for sx in (-0.75, 0.15):
            for sy in (-1, 1):
                legs = legs | _capsule(x, y, z, (sx, 0.16 * sy, 1.35), (sx, 0.16 * sy, 0.07), 0.07)
        neck = _capsule(x, y, z, (0.2, 0.0, 1.55), (0.85, 0.0, 2.8), 0.11)
        head = _ellipsoid(x, y, z, (1.0, 0.0, 2.85), (0.28, 0.12, 0.13))
        return body | legs | neck | head
    return _grid(inside, (-1.0, -0.3, 0.0), (1.3, 0.3, 3.0), res, LIFT)


def cactus(res):
    """A saguaro: a column 0.5 m thick to 3 m, and two arms 0.3 m thick that leave it sideways and turn
    straight up (an L on each side, at different heights): upright parts beside the main one."""
    def inside(x, y, z):
        column = _capsule(x, y, z, (0.0, 0.0, 0.0), (0.0, 0.0, 2.75), 0.25)
        left = _capsule(x, y, z, (0.0, 0.0, 1.0), (-0.8, 0.0, 1.0), 0.15) | _capsule(
            x, y, z, (-0.8, 0.0, 1.0), (-0.8, 0.0, 2.1), 0.15)
        right = _capsule(x, y, z, (0.0, 0.0, 1.5), (0.75, 0.0, 1.5), 0.15) | _capsule(
            x, y, z, (0.75, 0.0, 1.5), (0.75, 0.0, 2.4), 0.15)
        return (column | left | right) & (z >= 0.0)
    return _grid(inside, (-0.95, -0.25, 0.0), (0.9, 0.25, 3.0), res, LIFT)


def lamp(res):
    """A floor lamp: a base 0.8 m across, a pole 0.1 m thick, and a solid shade 1.6 m across at its
    bottom narrowing to 0.8 m at the top, from 2.1 m to 3 m (the crown's bulk high on a thin stick)."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        base = (r <= 0.4) & (z >= 0.0) & (z <= 0.08)
        pole = (r <= 0.05) & (z >= 0.0) & (z <= 2.2)
        shade = (z >= 2.1) & (z <= 3.0) & (r <= 0.8 - 0.4 * (z - 2.1) / 0.9)
        return base | pole | shade
    return _grid(inside, (-0.8, -0.8, 0.0), (0.8, 0.8, 3.0), res, LIFT)


def car(res):
    """A car: a body 3 m long, 1.3 m wide and 0.5 m tall from 0.3 m, a cabin 1.5 m long on top, and four
    wheels 0.6 m across and 0.25 m wide under it (a long low crown with four stubs below)."""
    def inside(x, y, z):
        body = (np.abs(x) <= 1.5) & (np.abs(y) <= 0.65) & (z >= 0.3) & (z <= 0.8)
        cabin = (np.abs(x + 0.1) <= 0.75 - 0.4 * np.clip(z - 0.8, 0.0, None)) & (np.abs(y) <= 0.58) & (z <= 1.3)
        wheels = np.zeros(np.broadcast(x, y, z).shape, bool)
        for wx in (-1.0, 1.0):
            for wy in (-1, 1):
                wheels = wheels | (((x - wx) ** 2 + (z - 0.3) ** 2 <= 0.3**2) & (np.abs(y - 0.52 * wy) <= 0.125))
        return (body | cabin | wheels) & (z >= 0.0)
    return _grid(inside, (-1.5, -0.65, 0.0), (1.5, 0.65, 1.3), res, LIFT)


def duck(res):
    """A duck afloat: a body 2 m long, a neck rising at its front to a round head with a flat bill, and a
    short tail turned up behind."""
    def inside(x, y, z):
        body = _ellipsoid(x, y, z, (0.0, 0.0, 0.45), (1.0, 0.55, 0.45))
        neck = _capsule(x, y, z, (0.6, 0.0, 0.7), (0.75, 0.0, 1.45), 0.16)
        head = _ball(x, y, z, (0.8, 0.0, 1.55), 0.3)
        bill = _ellipsoid(x, y, z, (1.2, 0.0, 1.48), (0.25, 0.1, 0.05))
        tail = _cone_between(x, y, z, (-0.8, 0.0, 0.55), (-1.3, 0.0, 0.95), 0.2, 0.04)
        return (body | neck | head | bill | tail) & (z >= 0.0)
    return _grid(inside, (-1.3, -0.55, 0.0), (1.45, 0.55, 1.85), res, LIFT)


def person(res):
    """A figure with its arms out (a T pose), 3 m tall: a torso, a head on a neck, two arms 0.16 m thick reaching
    1.3 m out level with the shoulders, and two legs 0.2 m thick down to the bottom."""
    def inside(x, y, z):
        torso = _ellipsoid(x, y, z, (0.0, 0.0, 1.8), (0.35, 0.2, 0.55))
        head = _ball(x, y, z, (0.0, 0.0, 2.72), 0.23) | _capsule(x, y, z, (0.0, 0.0, 2.3), (0.0, 0.0, 2.55), 0.08)
        arms = _capsule(x, y, z, (-1.35, 0.0, 2.2), (1.35, 0.0, 2.2), 0.08)
        legs = _capsule(x, y, z, (-0.18, 0.0, 1.4), (-0.28, 0.0, 0.1), 0.1) | _capsule(
            x, y, z, (0.18, 0.0, 1.4), (0.28, 0.0, 0.1), 0.1)
        return torso | head | arms | legs
    return _grid(inside, (-1.45, -0.25, 0.0), (1.45, 0.25, 2.95), res, LIFT)


def candelabra(res):
    """A candelabra: a column on a foot, a bar 2.4 m wide across it at 1.4 m, and five candles 0.14 m
    thick standing up from the bar and the column's top to 2.5-3 m (a comb of thin upright parts)."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        foot = (r <= 0.45) & (z >= 0.0) & (z <= 0.12)
        column = (r <= 0.09) & (z >= 0.0) & (z <= 2.0)
        bar = _capsule(x, y, z, (-1.2, 0.0, 1.4), (1.2, 0.0, 1.4), 0.08)
        candles = np.zeros(np.broadcast(x, y, z).shape, bool)
        for cx, top in ((-1.2, 2.5), (-0.6, 2.7), (0.0, 3.0), (0.6, 2.7), (1.2, 2.5)):
            candles = candles | (((x - cx) ** 2 + y * y <= 0.07**2) & (z >= 1.4) & (z <= top))
        return foot | column | bar | candles
    return _grid(inside, (-1.3, -0.45, 0.0), (1.3, 0.45, 3.0), res, LIFT)


def fish(res):
    """A fish seen from the side: a lens-shaped body 2.2 m long and 0.5 m thick, a tail fan 0.08 m thin
    behind it and a dorsal fin on its back (a crown that is mostly flat fins)."""
    def inside(x, y, z):
        body = _ellipsoid(x, y, z, (0.3, 0.0, 0.75), (1.1, 0.25, 0.5))
        fan = (x <= -0.7) & (x >= -1.5) & (np.abs(z - 0.75) <= 0.1 + 0.9 * (-0.7 - x)) & (np.abs(y) <= 0.04)
        fin = (np.abs(y) <= 0.04) & (z >= 1.1) & (z <= 1.1 + 0.6 * np.clip(1.0 - np.abs(x - 0.2) / 0.5, 0.0, 1.0))
        return body | fan | fin
    return _grid(inside, (-1.5, -0.25, 0.0), (1.4, 0.25, 1.75), res, LIFT)


def palm(res):
    """A palm's head: a small ball 0.6 m across and six fronds 0.12 m thick arching out from it 1.4 m and
    down 1.2 m (thin curved parts, most of the crown below where they start)."""
    def inside(x, y, z):
        head = _ball(x, y, z, (0.0, 0.0, 1.3), 0.3)
        fronds = np.zeros(np.broadcast(x, y, z).shape, bool)
        t = np.linspace(0.0, 1.0, 9)
        for angle in np.radians(np.arange(6) * 60.0 + 15.0):
            out, rise = 1.4 * t, 1.3 + 0.5 * np.sin(np.pi * 0.7 * t) - 1.4 * t * t
            path = np.column_stack([out * np.cos(angle), out * np.sin(angle), rise])
            for a, b in zip(path[:-1], path[1:]):
                fronds = fronds | _capsule(x, y, z, a, b, 0.06)
        return (head | fronds) & (z >= 0.0)
    return _grid(inside, (-1.5, -1.5, 0.3), (1.5, 1.5, 1.9), res, LIFT)


def anvil(res):
    """An anvil: a foot 1.4 m wide, a waist 0.6 m wide, a face 2 m long on top, and a horn tapering from
    the face's end to a point 0.9 m out (a flat top with a cone to one side)."""
    def inside(x, y, z):
        foot = (np.abs(x) <= 0.7) & (np.abs(y) <= 0.5) & (z >= 0.0) & (z <= 0.3)
        waist = (np.abs(x) <= 0.3 + 0.2 * np.clip(z - 0.9, 0.0, None) / 0.3) & (np.abs(y) <= 0.3) & (z <= 1.2)
        face = (np.abs(x + 0.2) <= 0.8) & (np.abs(y) <= 0.4) & (z >= 1.2) & (z <= 1.7)
        horn = _cone_between(x, y, z, (0.55, 0.0, 1.5), (1.45, 0.0, 1.6), 0.22, 0.02)
        return (foot | waist | face | horn) & (z >= 0.0)
    return _grid(inside, (-1.0, -0.5, 0.0), (1.45, 0.5, 1.7), res, LIFT)


def pretzel(res):
    """A pretzel standing upright: a tube 0.3 m thick along a loop that crosses itself, 2.6 m across and
    2.6 m tall (a crown that is all thin tube, with holes through it)."""
    t = np.linspace(0.0, 2.0 * np.pi, 64)
    u = 1.1 * np.sin(t) * (0.6 + 0.4 * np.cos(t))
    v = 1.3 + 1.0 * np.cos(t) - 0.35 * np.cos(2.0 * t)
    line = np.column_stack([u * 1.6, v])
    return _grid(lambda x, y, z: (np.abs(y) <= 0.15) & _near_polyline(x, z, line, 0.15),
                 (-1.45, -0.15, 0.0), (1.45, 0.15, 2.8), res, LIFT)


def bell(res):
    """A solid bell 3 m across at its rim and 2.6 m tall: a round top 1.2 m across flaring out in a curve to
    the rim at the bottom (wider below than above, like a hanging bell)."""
    def inside(x, y, z):
        r = np.sqrt(x * x + y * y)
        h = np.clip(z / 2.6, 0.0, 1.0)
        flare = 1.5 - 0.9 * np.sqrt(h)
        return (z >= 0.0) & (z <= 2.6) & (r <= flare) | _ball(x, y, z, (0.0, 0.0, 2.6), 0.6)
    return _grid(inside, (-1.5, -1.5, 0.0), (1.5, 1.5, 3.2), res, LIFT)


MAKERS.update({name: globals()[name] for name in NAMES7})
