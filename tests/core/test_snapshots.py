"""Hash snapshots: one per generator and seed at the defaults, so any change to the trees shows.

A failing snapshot is not necessarily a bug: when a change to a generator is meant, look at the
trees (benchmarks/gallery.py), then regenerate the hashes:

    .venv/bin/python tests/core/test_snapshots.py --update

Positions are rounded to 1e-6 of the crown's size before hashing, so the last bits of floating
point (another CPU, another LLVM) do not count; the topology counts exactly.
"""
import hashlib
import json
import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tree_growth.core import ellipsoid  # noqa: E402
from tree_growth.core.pipeline import grow_tree  # noqa: E402

SNAPSHOTS = pathlib.Path(__file__).with_name("snapshots.json")
GENERATORS = ("space_colonization", "fractal", "particle_flow")
SEEDS = (0, 1, 2)


def crown():
    return ellipsoid(center=(0.0, 0.0, 3.0), size=(3.0, 2.6, 2.4), resolution=48)


def tree_hash(skeleton, size=3.0) -> str:
    digest = hashlib.sha256()
    digest.update(skeleton.parents.astype("<i4").tobytes())
    digest.update(np.round(skeleton.positions / (1e-6 * size)).astype("<i8").tobytes())
    digest.update(np.round(skeleton.radii / (1e-6 * size)).astype("<i8").tobytes())
    return digest.hexdigest()[:16]


def current() -> dict:
    volume = crown()
    return {f"{g}/{seed}": tree_hash(grow_tree(volume, g, seed)[0]) for g in GENERATORS for seed in SEEDS}


@pytest.fixture(scope="module")
def hashes():
    return current()


@pytest.mark.parametrize("key", [f"{g}/{seed}" for g in GENERATORS for seed in SEEDS])
def test_tree_matches_its_snapshot(hashes, key):
    stored = json.loads(SNAPSHOTS.read_text())
    assert key in stored, f"no snapshot for {key}: run tests/core/test_snapshots.py --update"
    assert hashes[key] == stored[key], (f"{key} changed: if that is meant, look at the trees and run "
                                        "tests/core/test_snapshots.py --update")


def test_the_hash_sees_a_one_node_change():
    skeleton = grow_tree(crown(), "fractal", 0)[0]
    before = tree_hash(skeleton)
    skeleton.positions[-1, 0] += 1e-3
    assert tree_hash(skeleton) != before


if __name__ == "__main__":
    if "--update" not in sys.argv:
        sys.exit("usage: tests/core/test_snapshots.py --update  (rewrites tests/core/snapshots.json)")
    SNAPSHOTS.write_text(json.dumps(current(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {SNAPSHOTS}")
