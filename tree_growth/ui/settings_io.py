"""Settings groups <-> GrowRequest, by the schema's paths (``look.sides``, ``fractal.spread``).

Kept apart from ``properties`` (which declares the groups) and ``growing`` (which acts on
the scene) so neither has to import the other.
"""
from __future__ import annotations

import numpy as np

from ..core.settings import GrowRequest, from_flat, schema

_quiet = 0  # > 0 while code writes settings (a grow, a preset): no look updates or live regrows then


class quiet:
    """``with quiet():`` write settings without their callbacks acting on the tree."""

    def __enter__(self):
        global _quiet
        _quiet += 1

    def __exit__(self, *exc):
        global _quiet
        _quiet -= 1


def is_quiet() -> bool:
    return _quiet > 0


def get(group, path):
    for part in path.split("."):
        group = getattr(group, part)
    return group


def put(group, path, value):
    head, _, name = path.rpartition(".")
    setattr(get(group, head) if head else group, name, value)


def _decimal(value: float) -> float:
    """Blender keeps float settings in single precision: 0.22 reads back as 0.2199999988. The
    shortest decimal that gives the same single-precision number is what the user typed, and
    what a preset or the CLI says, so requests from the sidebar and from elsewhere agree."""
    return float(str(np.float32(value)))


def _plain(s, value):
    if s.kind == "vector":
        return tuple(_decimal(v) for v in value)
    if s.kind == "float":
        return _decimal(value)
    return value


def read_request(group) -> GrowRequest:
    """The GrowRequest a settings group describes (TreeGrowthError naming the setting when a
    value is out of range, e.g. one a script wrote past the slider's limits)."""
    return from_flat({s.path: _plain(s, get(group, s.path)) for s in schema([group.generator])})


def write_request(group, request: GrowRequest) -> None:
    """Set every setting of ``request`` on ``group``."""
    with quiet():
        for path, value in request.flat().items():
            put(group, path, value)


def copy_settings(source, target) -> None:
    """Every setting of every generator, from one group to another."""
    with quiet():
        for s in schema():
            put(target, s.path, get(source, s.path))


def group_values(group) -> dict:
    """{path: value} of every setting in a group, all generators' parameters included."""
    return {s.path: _plain(s, get(group, s.path)) for s in schema()}
