"""The three generators behind one call: ``grow(volume, generator, seed, **params)``.

Each generator module defines ``Params`` (a frozen dataclass) and
``grow(volume, params, rng) -> Skeleton``.
"""
from __future__ import annotations

import importlib

import numpy as np

from . import params as _params
from ..errors import TreeGrowthError

_MODULES = {
    "space_colonization": "space_colonization",
    "fractal": "fractal",
    "particle_flow": "particle_flow",
}


def _load():
    found = {}
    for name, module in _MODULES.items():
        try:
            mod = importlib.import_module(f"{__name__}.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{module}":
                raise
            continue  # a generator not written yet is simply not offered
        found[name] = mod
    return found


_GENERATOR_MODULES = _load()

#: generator name -> its parameter dataclass
GENERATORS = {name: mod.Params for name, mod in _GENERATOR_MODULES.items()}


def make_params(generator: str, **values):
    if generator not in GENERATORS:
        raise TreeGrowthError(f"unknown generator {generator!r}; choose one of {', '.join(GENERATORS)}")
    return _params.make(GENERATORS[generator], **values)


def grow(volume, generator: str = "space_colonization", seed: int = 0, progress=None, **params):
    """Grow a Skeleton into ``volume`` with the named generator. Same seed, same tree.

    ``progress(fraction)``, when given, is called at least every ~0.2 s of work with a
    fraction in [0, 1]; it may raise ``GrowCancelled`` to stop the growth.
    """
    p = make_params(generator, **params)
    if not hasattr(volume, "is_empty") or not hasattr(volume, "occupied_bounds"):
        raise TreeGrowthError(f"grow wants the crown as a VoxelGrid (core.voxelize or a shape such as "
                              f"core.ellipsoid), not {type(volume).__name__}")
    if volume.is_empty():
        raise TreeGrowthError("the crown volume is empty: nothing to grow into")
    rng = np.random.default_rng(_whole_seed(seed))
    skeleton = _GENERATOR_MODULES[generator].grow(volume, p, rng, progress=progress)
    if _reaches_parts(p):  # after any generator: radii, bark and export see one tree
        from ..reach import reach_narrow_parts
        skeleton = reach_narrow_parts(volume, skeleton, _node_cap(p) - len(skeleton))
    return skeleton


def _reaches_parts(p) -> bool:
    """The narrow-part pass runs when it is on and the tree grows in its crown (not the fractal's
    figure-8 presets or its free fractal, which only take their size from the crown)."""
    return (bool(getattr(p, "reach_narrow_parts", False)) and getattr(p, "preset", "none") == "none"
            and bool(getattr(p, "constrained", True)))


def _node_cap(p) -> int:
    """The most nodes the generator's own cap allows (max_nodes, or max_branches + the root)."""
    if hasattr(p, "max_nodes"):
        return int(p.max_nodes)
    if hasattr(p, "max_branches"):
        return int(p.max_branches) + 1
    return 2**31 - 1


def _whole_seed(seed) -> int:
    """The seed as the request's range has it (a whole number, 0 to 2^31 - 1), or one clear message."""
    whole = isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
    if not whole or not 0 <= int(seed) <= 2**31 - 1:
        raise TreeGrowthError(f"seed must be a whole number from 0 to 2147483647, not {_params.shown(seed)}")
    return int(seed)
