"""Helpers every generator shares: where the ground and the root are."""
from __future__ import annotations

import threading
import time

import numpy as np


#: the automatic trunk under a crown that reaches below z = 0 (``trunk_length`` 0), as a share of
#: the crown's largest side: a 3 m crown gets 1 m, a 0.4 m bonsai crown 13 cm, a 30 m crown 10 m
AUTO_TRUNK_SHARE = 1.0 / 3.0


def trunk_below(trunk_length: float, crown_extent: float) -> float:
    """The trunk's length under a crown that reaches below z = 0: ``trunk_length`` metres, or
    at 0 (automatic) a third of the crown's largest side ``crown_extent``."""
    return float(trunk_length) if trunk_length > 0 else AUTO_TRUNK_SHARE * float(crown_extent)


def ground_height(lo, hi, trunk_length: float, voxel_size: float = 0.0, ground=None) -> float:
    """The ground under a crown whose occupied box is ``lo``..``hi``: the crown's own ``ground``
    when it gives one (a mesh-free crown's Base) at or below its bottom; else z = 0 when the
    crown lies above it; otherwise ``trunk_below`` under the crown's bottom. A crown whose bottom
    is within a voxel of z = 0 rests on the ground (its bottom cell straddles z = 0 or not by
    rounding alone, which must not move the tree a trunk down). The one rule the generators and
    core/budget.py share."""
    if ground is not None and ground <= lo[2] + voxel_size:
        return float(min(ground, lo[2]))
    if lo[2] > -voxel_size:
        return 0.0
    return float(lo[2] - trunk_below(trunk_length, float(max(hi[k] - lo[k] for k in range(3)))))


def ground_and_root(volume, trunk_length: float) -> tuple[float, np.ndarray]:
    """The ground height (``ground_height``) and the root position for a crown volume.

    The crown stays where the volume is, in world coordinates; the root stands on the ground
    under the crown's centre of mass.
    """
    lo, hi = volume.occupied_bounds()
    ground = ground_height(lo, hi, trunk_length, volume.voxel_size, getattr(volume, "ground", None))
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
        self.fraction = 0.0

    def __call__(self, fraction: float) -> None:
        if self.progress is None:
            return
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        now = time.perf_counter()
        if now - self.last >= self.interval:
            self.last = now
            self.progress(self.fraction)

    def again(self) -> None:
        """Report the last fraction again: between steps that have no fraction of their own, so a
        cancel is heard and the bar shows the work is alive."""
        self(self.fraction)

    def done(self) -> None:
        if self.progress is not None:
            self.progress(1.0)


def while_reporting(progress, fn, *args, fraction=0.0, interval=0.25):
    """``fn(*args)`` on a helper thread while this thread calls ``progress(fraction)`` every
    ``interval`` s: one long call that cannot report itself (a nogil kernel over a detail-512
    grid, big numpy passes: 26 s silent in particle flow) stays heard, Esc included. When
    ``progress`` raises (GrowCancelled) that goes out at once; the call finishes on its daemon
    thread and its result is dropped. Without ``progress`` it is a plain call."""
    if progress is None:
        return fn(*args)
    outcome = {}

    def run():
        try:
            outcome["result"] = fn(*args)
        except BaseException as exc:  # noqa: BLE001  (raised again on the caller's thread)
            outcome["error"] = exc

    worker = threading.Thread(target=run, name="tree_growth step", daemon=True)
    worker.start()
    while True:
        worker.join(interval)
        if not worker.is_alive():
            break
        progress(fraction)
    if "error" in outcome:
        raise outcome["error"]
    return outcome["result"]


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
