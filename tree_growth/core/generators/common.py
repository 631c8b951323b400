"""Helpers every generator shares: where the ground and the root are."""
from __future__ import annotations

import numpy as np


def ground_and_root(volume, trunk_length: float) -> tuple[float, np.ndarray]:
    """The ground height and the root position for a crown volume.

    The crown stays where the volume is, in world coordinates. The ground is z = 0 when
    the crown lies above it; otherwise it is ``trunk_length`` below the crown's bottom.
    The root stands under the crown's centre of mass.
    """
    lo, hi = volume.occupied_bounds()
    ground = 0.0 if lo[2] > 0.0 else float(lo[2] - trunk_length)
    center = volume.center_of_mass()
    return ground, np.array([center[0], center[1], ground])


def branch_length_by_depth(depth, min_length, max_length):
    """The thesis' formula 2: min + (max - min) / (1 + e^(depth - 10))."""
    return min_length + (max_length - min_length) / (1.0 + np.exp(np.asarray(depth, dtype=np.float64) - 10.0))
