"""Helpers shared by the tests and benchmarks (import as ``from support import ...``)."""
import pathlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
# ../shared/meshes beside the repo (or beside the folder of worktrees that holds it)
SHARED_MESHES = next((p for p in (ROOT.parent / "shared" / "meshes", ROOT.parent.parent / "shared" / "meshes")
                      if p.is_dir()), ROOT.parent / "shared" / "meshes")


def shared_mesh(name: str) -> pathlib.Path | None:
    """Path of a real scanned mesh from ../shared/meshes, or None when it is absent."""
    path = SHARED_MESHES / name
    return path if path.is_file() else None


def load_obj(path):
    """Minimal OBJ reader (v and f lines; polygons fanned) for tests and benchmarks."""
    verts, faces = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                for k in range(1, len(idx) - 1):
                    faces.append([idx[0], idx[k], idx[k + 1]])
    return np.array(verts, dtype=np.float64), np.array(faces, dtype=np.int64)


def shared_mesh_params(*names):
    """pytest parameters for real meshes, each skipped (with the reason) when ../shared/meshes lacks it."""
    import pytest
    return [pytest.param(name, marks=pytest.mark.skipif(shared_mesh(name) is None,
                                                        reason=f"{name} is not in ../shared/meshes"))
            for name in names]


# -- how well a tree fills its crown (issue 4's acceptance measures): the core's own measures --
def crown_inside_fraction(volume, skeleton, samples=8):
    """Length-weighted share of the segments above the crown's bottom that lies inside."""
    from tree_growth.core.structure import inside_fraction
    return inside_fraction(volume, skeleton, samples)


def covered_fraction(volume, skeleton):
    """structure.crown_fill: share of the crown (in blocks ~1/24 of its largest side) a node is near."""
    from tree_growth.core.structure import crown_fill
    return crown_fill(volume, skeleton)


def random_tree(n, rng, spread=0.3, rise=1.0):
    """A random recursive tree of ``n`` nodes pointing roughly up (each step ``rise`` up plus
    normal noise of ``spread``); radii all zero, so a solver or ``assign_radii`` derives them."""
    from tree_growth.core import Skeleton
    from tree_growth.core.skeleton import _depth_from_parents
    parents = np.empty(n, np.int32)
    parents[0] = -1
    parents[1:] = (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)
    depth = _depth_from_parents(parents)
    steps = rng.normal(size=(n, 3)) * spread + [0.0, 0.0, rise]
    positions = np.zeros((n, 3))
    for level in range(1, int(depth.max()) + 1):  # one numpy step per level, parents first
        idx = np.flatnonzero(depth == level)
        positions[idx] = positions[parents[idx]] + steps[idx]
    return Skeleton(positions, parents)


def grown_tree(seed=2, size=(3.0, 3.0, 2.5), height=1.5):
    """A small space-colonization tree grown into a mesh-free ellipsoid crown (about 4,000
    nodes 3 cm apart, da Vinci radii): a grown tree, many short segments per limb."""
    from tree_growth.core.pipeline import grow_request
    from tree_growth.core.settings import GrowRequest
    request = GrowRequest.build(seed=seed, crown={"shape": "ellipsoid", "size": size, "height": height},
                                voxels={"resolution": 64})
    skeleton, _info, _volume = grow_request(request, progress=lambda fraction: None)
    return skeleton


#: pixels across the picking tests' square view
PICK_SIZE = 96


def front_view(size=PICK_SIZE):
    """The picking tests' camera: looking along +Y from y = -10 at the point (0, 0, 1.5)."""
    from tree_growth.blender.picking import ViewProjection
    return ViewProjection.look_at(eye=(0, -10, 1.5), target=(0, 0, 1.5), fov=0.6, width=size, height=size)


def known_tree():
    """The picking tests' five-node tree: trunk 0->1 straight up, 2 to the right and down, 3 to
    the left and up; 4 (from 2) crosses in front of the trunk, nearer the eye, halfway along at
    (0, -1.5, 1.15)."""
    from tree_growth.core import Skeleton
    pos = [[0, 0, 0], [0, 0, 2], [1.5, 0, 1.0], [-1.0, 0, 2.9], [-1.5, -3.0, 1.3]]
    return Skeleton(pos, [-1, 0, 1, 1, 2], radii=[0.05] * 5)


def forked_tree():
    """A straight trunk; at node 3 a thick side limb at 80 degrees (8 tips), at node 5 a thin
    twig (1 tip) and at the top an even fork (8 tips a side): (skeleton, side, twig, top)."""
    pos, par = [(0.0, 0.0, 0.0)], [-1]

    def add(p, parent):
        pos.append(tuple(p))
        par.append(parent)
        return len(pos) - 1

    def limb(start, direction, depth, step=0.25):
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        at = start
        for _ in range(3):
            at = add(np.asarray(pos[at]) + d * step, at)
        if depth:
            side = np.cross(d, (0.3, 1.0, 0.2))
            side /= np.linalg.norm(side)
            limb(at, d + 0.8 * side, depth - 1, step * 0.8)
            limb(at, d - 0.8 * side, depth - 1, step * 0.8)
        return start

    trunk = [0]
    for k in range(7):
        trunk.append(add((0.0, 0.0, 0.3 * (k + 1)), trunk[-1]))
    a = np.radians(80)
    limb(trunk[3], (np.sin(a), 0.0, np.cos(a)), 3)
    add((0.0, 0.15, 0.3 * 5 + 0.1), trunk[5])
    top = trunk[-1]
    limb(top, (0.5, 0.0, 0.87), 3)
    limb(top, (-0.5, 0.0, 0.87), 3)
    from tree_growth.core import Skeleton, assign_radii
    skel = assign_radii(Skeleton(np.array(pos), np.array(par, np.int32)), tip_radius=0.01)
    return skel, trunk[3], trunk[5], top


def pompom(up=2.5, resolution=96):
    """A topiary crown in two pieces: a 1.6 m ball with a 0.8 m ball 1.2 m to the side, its bottom
    ``up`` above the first one's (a 0.9 m gap at 2.5), 1.5 m above the ground (scout5's item 7)."""
    from novel_crowns import _grid

    def inside(x, y, z):
        return ((x * x + y * y + (z - 0.8) ** 2 <= 0.8 ** 2)
                | ((x - 1.2) ** 2 + y * y + (z - up - 0.4) ** 2 <= 0.4 ** 2))
    return _grid(inside, (-0.8, -0.8, 0.0), (1.6, 0.8, up + 0.8), resolution, 1.5)
