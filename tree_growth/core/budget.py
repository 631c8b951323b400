"""A budget before the work: how many nodes, vertices and bytes a grow or a mesh will take.

``estimate_grow`` and ``estimate_mesh`` give upper bounds (tests hold them against real runs),
``check`` refuses one that would pass a limit sized to the machine (half the memory that is
free now), with the estimate in the message, so an absurd setting ends in one clear line
instead of swapping the machine or crashing Blender.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

from .errors import TreeGrowthError

#: the share of the free memory one grow or one mesh may plan to use
FREE_MEMORY_SHARE = 0.5
#: used when the free memory cannot be read at all (an unknown OS)
FALLBACK_LIMIT_BYTES = 2 * 1024**3
#: lowest limit ever used: a nearly full machine still grows small trees
MIN_LIMIT_BYTES = 256 * 1024**2


# -- the machine ---------------------------------------------------------------------------
def _linux_available_bytes():
    try:
        with open("/proc/meminfo") as fh:
            fields = dict(line.split(":", 1) for line in fh if ":" in line)
    except OSError:
        return None
    for key in ("MemAvailable", "MemFree"):  # MemAvailable counts reclaimable page cache too
        if key in fields:
            try:
                return int(fields[key].split()[0]) * 1024
            except (ValueError, IndexError):
                continue
    return None


def _windows_available_bytes():
    import ctypes

    class MemoryStatus(ctypes.Structure):
        _fields_ = [("length", ctypes.c_ulong), ("load", ctypes.c_ulong),
                    ("total_phys", ctypes.c_ulonglong), ("avail_phys", ctypes.c_ulonglong),
                    ("total_page", ctypes.c_ulonglong), ("avail_page", ctypes.c_ulonglong),
                    ("total_virtual", ctypes.c_ulonglong), ("avail_virtual", ctypes.c_ulonglong),
                    ("avail_extended", ctypes.c_ulonglong)]

    status = MemoryStatus()
    status.length = ctypes.sizeof(MemoryStatus)
    if not ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
        return None
    return int(status.avail_phys)


def _posix_total_bytes():
    """Physical memory (macOS and other POSIX systems): the free share is not exposed cheaply."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def available_bytes() -> int | None:
    """Memory free for new work now, or None when the OS does not say."""
    try:
        if sys.platform.startswith("linux"):
            found = _linux_available_bytes()
            if found is not None:
                return found
        if sys.platform == "win32":
            return _windows_available_bytes()
        total = _posix_total_bytes()
        # macOS keeps most memory as reclaimable cache: a quarter of the total is a fair "free"
        return None if total is None else total // 4
    except Exception:  # noqa: BLE001 - a probe of the machine must never stop a grow
        return None


def memory_limit() -> int:
    """Bytes one grow or one mesh may plan to use: half the free memory (at least 256 MiB)."""
    free = available_bytes()
    if free is None:
        return FALLBACK_LIMIT_BYTES
    return max(int(free * FREE_MEMORY_SHARE), MIN_LIMIT_BYTES)


# -- estimates -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """Upper bounds of the work: what it makes and the peak memory it needs."""
    what: str
    nodes: int = 0
    vertices: int = 0
    triangles: int = 0
    bytes: int = 0

    def describe(self) -> str:
        parts = [f"{self.nodes:,} nodes"] if self.nodes else []
        if self.vertices:
            parts.append(f"{self.vertices:,} vertices, {self.triangles:,} triangles")
        return f"{self.what}: up to {', '.join(parts)}, about {_human(self.bytes)}"


def _human(n) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{int(n)} bytes"


def check(estimate: Estimate, limit_bytes=None) -> Estimate:
    """Return ``estimate`` if it fits, else raise TreeGrowthError quoting it and the limit."""
    limit = memory_limit() if limit_bytes is None else int(limit_bytes)
    if estimate.bytes > limit:
        raise TreeGrowthError(
            f"{estimate.describe()}, more than the {_human(limit)} this machine can spare "
            "(half its free memory): lower the settings that add nodes or mesh detail")
    return estimate


def _saturating(x) -> int:
    """int of a count that may be astronomically large (so the message stays readable)."""
    if not math.isfinite(x) or x > 2**62:
        return 2**62
    return max(int(math.ceil(x)), 0)
