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


# -- how well a tree fills its crown (issue 4's acceptance measures) -----------------------
def crown_inside_fraction(volume, skeleton, samples=8):
    """Length-weighted share of the segments above the crown's bottom that lies inside."""
    bottom = volume.occupied_bounds()[0][2]
    a, b = skeleton.positions[skeleton.parents[1:]], skeleton.positions[1:]
    t = (np.arange(samples) + 0.5) / samples
    q = (a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]).reshape(-1, 3)
    w = np.repeat(np.linalg.norm(b - a, axis=1), samples)
    crown = q[:, 2] >= bottom
    return float((w[crown] * volume.contains(q[crown])).sum() / w[crown].sum())


def covered_fraction(volume, skeleton):
    """Share of the coarse (32^3) inside cells whose centre has a node within two coarse cells."""
    coarse = volume.downsample(32)
    h = coarse.voxel_size
    own = np.floor((skeleton.positions - coarse.origin) / h).astype(np.int64)
    # A centre within 2h of a node lies at most two cells away from the node's cell.
    offsets = np.stack(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cells = (own[:, None, :] + offsets[None]).reshape(-1, 3)
    centers = coarse.origin + (cells + 0.5) * h
    close = ((centers - np.repeat(skeleton.positions, len(offsets), axis=0)) ** 2).sum(1) <= (2 * h) ** 2
    cells = cells[close]
    cells = cells[np.all((cells >= 0) & (cells < coarse.shape), axis=1)]
    near = np.zeros(coarse.shape, bool)
    near[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return float(near[coarse.occupancy].mean())
