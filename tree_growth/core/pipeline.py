"""The whole core pipeline in one call, timed per stage: volume -> skeleton -> radii."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from .generators import grow, make_params
from .generators.params import as_dict
from .radii import assign_radii
from .voxelize import voxelize


@dataclass
class Timings:
    """Seconds per stage, in the order they ran."""
    seconds: dict = field(default_factory=dict)

    def run(self, stage, fn, *args, **kwargs):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - start
        return result


#: the automatic tip radius, as a fraction of the crown's largest extent
AUTO_TIP_RADIUS = 0.002


def auto_tip_radius(volume) -> float:
    """A tip radius that suits the crown's size: a 5 m crown gets 1 cm tips, a 15 cm bunny 0.3 mm."""
    lo, hi = volume.occupied_bounds()
    return AUTO_TIP_RADIUS * float((hi - lo).max())


def grow_tree(volume, generator="space_colonization", seed=0, params=None, tip_radius=None,
              exponent=2.0, timings=None):
    """Grow into ``volume`` and assign da Vinci radii. Returns (skeleton, info dict).

    ``tip_radius`` None (or 0) picks one from the crown's size (``auto_tip_radius``).
    """
    timings = timings or Timings()
    if not tip_radius:
        tip_radius = auto_tip_radius(volume)
    params = dict(params or {})
    resolved = make_params(generator, **params)  # validates before any work
    skeleton = timings.run("grow", grow, volume, generator, seed, **params)
    timings.run("radii", assign_radii, skeleton, tip_radius, exponent)
    info = {
        "generator": generator,
        "seed": int(seed),
        "params": as_dict(resolved),
        "tip_radius": float(tip_radius),
        "exponent": float(exponent),
        "nodes": len(skeleton),
        "voxel_shape": list(volume.shape),
        "voxel_size": volume.voxel_size,
    }
    return skeleton, info


def grow_tree_from_mesh(vertices, triangles, resolution=128, mode="robust", **kwargs):
    timings = kwargs.pop("timings", None) or Timings()
    volume = timings.run("voxelize", voxelize, vertices, triangles, resolution, mode)
    skeleton, info = grow_tree(volume, timings=timings, **kwargs)
    info.update(voxel_resolution=resolution, voxel_mode=mode)
    return skeleton, info, volume
