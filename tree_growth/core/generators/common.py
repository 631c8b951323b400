"""Helpers every generator shares: where the ground and the root are."""
from __future__ import annotations

import time

import numpy as np


def ground_and_root(volume, trunk_length: float) -> tuple[float, np.ndarray]:
    """The ground height and the root position for a crown volume.

    The crown stays where the volume is, in world coordinates. The ground is z = 0 when
    the crown lies above it; otherwise it is ``trunk_length`` below the crown's bottom.
    A crown whose bottom is within a voxel of z = 0 rests on the ground (its bottom cell
    straddles z = 0 or not by rounding alone, which must not move the tree a trunk down).
    The root stands under the crown's centre of mass.
    """
    lo, hi = volume.occupied_bounds()
    ground = 0.0 if lo[2] > -volume.voxel_size else float(lo[2] - trunk_length)
    center = volume.center_of_mass()
    return ground, np.array([center[0], center[1], ground])


def branch_length_by_depth(depth, min_length, max_length):
    """The thesis' formula 2: min + (max - min) / (1 + e^(depth - 10))."""
    return min_length + (max_length - min_length) / (1.0 + np.exp(np.asarray(depth, dtype=np.float64) - 10.0))


class Progress:
    """Calls ``progress(fraction)`` at most every ``interval`` seconds (and at the end).

    Kernels run in chunks and report after each; the callback may raise GrowCancelled,
    which then propagates out of the generator with nothing changed.
    """

    def __init__(self, progress=None, interval=0.05):
        self.progress = progress
        self.interval = interval
        self.last = time.perf_counter()

    def __call__(self, fraction: float) -> None:
        if self.progress is None:
            return
        now = time.perf_counter()
        if now - self.last >= self.interval:
            self.last = now
            self.progress(min(max(float(fraction), 0.0), 1.0))

    def done(self) -> None:
        if self.progress is not None:
            self.progress(1.0)


class ChunkTimer:
    """Sizes kernel chunks so that each takes about ``target`` seconds."""

    def __init__(self, first=4, target=0.05, most=1 << 20):
        self.size = first
        self.target = target
        self.most = most
        self.start = time.perf_counter()

    def next(self) -> int:
        now = time.perf_counter()
        spent = now - self.start
        self.start = now
        if spent < 0.5 * self.target:
            self.size = min(self.size * 2, self.most)
        elif spent > 2.0 * self.target:
            self.size = max(self.size // 2, 1)
        return self.size
