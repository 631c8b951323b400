"""Helpers shared by the tests and benchmarks (import as ``from support import ...``)."""
import pathlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED_MESHES = ROOT.parent / "shared" / "meshes"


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
