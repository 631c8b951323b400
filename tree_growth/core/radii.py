"""Branch radii: da Vinci's rule r_parent^x = sum of r_child^x, plus a growth-age taper.

Da Vinci's rule (the pipe model: every tip's "pipe" runs down to the root) alone gives a trunk
that is equally thick from the ground to its first fork, and limbs that are as thin as their
twigs allow. Real wood keeps thickening with age: a segment's rings grow for as long as the
wood above it grows, so the older (lower) parts are thicker than the pipes alone make them.
``taper`` adds that: each radius is scaled by 1 + taper * reach / reach_root, where reach is
the longest path from the node to a tip (the wood it has grown). The scale grows toward the
root, so r_parent^x >= sum r_child^x still holds everywhere; taper 0 is plain da Vinci.
"""
import math
import sys

import numba
import numpy as np

from .errors import TreeGrowthError
from .skeleton import MAX_COORDINATE


#: da Vinci's exponent x may lie in this range (1.8 to 2.3 in nature)
EXPONENT_RANGE = (1.0, 4.0)
_LOG_MAX = math.log(sys.float_info.max)
_LOG_TINY = math.log(sys.float_info.min)  # smallest normal: the kernel tells tips by an empty sum
_LOG_MAX_TAPER = math.log(11.0)  # age_factor's largest scale (taper 10)


def _number(name, value) -> float:
    if isinstance(value, bool):
        raise TreeGrowthError(f"{name} must be a number, not {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TreeGrowthError(f"{name} must be a number, not {value!r}") from None


def _checked_radii_settings(n, tip_radius, exponent, thickness):
    """(tip_radius, exponent, thickness) as floats, or a TreeGrowthError naming the setting.

    The root's r^x is at most n tips' r^x: everything is checked in logarithms so that an
    absurd tip radius gives a message, not an OverflowError (1e155 ** 2 overflows).
    """
    tip_radius, exponent, thickness = (_number(*a) for a in (("tip radius", tip_radius),
                                                             ("exponent", exponent), ("thickness", thickness)))
    lo, hi = EXPONENT_RANGE
    if not lo <= exponent <= hi:
        raise TreeGrowthError(f"the da Vinci exponent must lie between {lo:g} and {hi:g} (1.8 to 2.3 in nature), "
                              f"not {exponent!r}")
    for name, value in (("tip radius", tip_radius), ("thickness", thickness)):
        if not (value > 0.0 and math.isfinite(value)):
            raise TreeGrowthError(f"{name} must be a positive finite number, not {value!r}")
    log_tip_pow = exponent * math.log(tip_radius)
    if log_tip_pow < _LOG_TINY:
        raise TreeGrowthError(f"tip radius {tip_radius:g} is too small for exponent {exponent:g}")
    log_root = (log_tip_pow + math.log(max(n, 1))) / exponent + math.log(thickness) + _LOG_MAX_TAPER
    if log_tip_pow + math.log(max(n, 1)) > _LOG_MAX or log_root > math.log(MAX_COORDINATE):
        raise TreeGrowthError(f"tip radius {tip_radius:g} (x thickness {thickness:g}) is too large: the trunk's "
                              f"radius would pass {MAX_COORDINATE:g}")
    return tip_radius, exponent, thickness


@numba.njit(cache=True, nogil=True)
def _davinci(parents, tip_radius, exponent, acc, radii):
    """radii from acc = zeros (sum of r_child^x, filled tip to root); arrays come from the
    caller, as allocations inside the kernel add to its compile time."""
    n = parents.shape[0]
    tip_pow = tip_radius ** exponent
    inv = 1.0 / exponent
    for i in range(n - 1, -1, -1):
        if acc[i] == 0.0:
            acc[i] = tip_pow  # no children: a tip
        radii[i] = acc[i] ** inv
        p = parents[i]
        if p >= 0:
            acc[p] += acc[i]


def davinci_radii(skeleton, tip_radius=0.01, exponent=2.0, thickness=1.0) -> np.ndarray:
    """Radii for every node: tips get ``tip_radius``, parents follow r^x = sum r_child^x.

    ``exponent`` is da Vinci's x (1.8 to 2.3 in nature, 2 by default); ``thickness`` scales
    the whole tree (the thesis' X / C keys).
    """
    tip_radius, exponent, thickness = _checked_radii_settings(len(skeleton.parents), tip_radius, exponent,
                                                              thickness)
    n = len(skeleton.parents)
    radii = np.empty(n)
    _davinci(skeleton.parents, float(tip_radius), float(exponent), np.zeros(n), radii)
    return radii * float(thickness)


@numba.njit(cache=True, nogil=True)
def _reach(parents, positions, reach):
    """reach[i] = longest path from node i down to a tip (tip to root, one pass)."""
    for i in range(parents.shape[0] - 1, 0, -1):
        p = parents[i]
        d = 0.0
        for k in range(3):
            d += (positions[i, k] - positions[p, k]) ** 2
        reach[p] = max(reach[p], reach[i] + d ** 0.5)


#: the default growth-age taper: the trunk's base is 1.5 times what da Vinci alone gives
DEFAULT_TAPER = 0.5


def age_factor(skeleton, taper=DEFAULT_TAPER) -> np.ndarray:
    """1 + taper * reach / reach_root for every node (1 everywhere when taper is 0)."""
    taper = _number("taper", taper)
    if not (np.isfinite(taper) and 0.0 <= taper <= 10.0):
        raise TreeGrowthError(f"taper must lie between 0 and 10, not {taper}")
    n = len(skeleton.parents)
    if taper == 0.0 or n < 2:
        return np.ones(n)
    reach = np.zeros(n)
    _reach(skeleton.parents, skeleton.positions, reach)
    return 1.0 + taper * reach / reach[0] if reach[0] > 0 else np.ones(n)


def tapered_radii(skeleton, tip_radius=0.01, exponent=2.0, thickness=1.0, taper=DEFAULT_TAPER) -> np.ndarray:
    """da Vinci radii scaled by the growth-age factor (``taper`` 0: plain da Vinci)."""
    return davinci_radii(skeleton, tip_radius, exponent, thickness) * age_factor(skeleton, taper)


def assign_radii(skeleton, tip_radius=0.01, exponent=2.0, thickness=1.0, taper=DEFAULT_TAPER):
    """Store radii on the skeleton: da Vinci plus the growth-age taper (0 for plain da Vinci)."""
    skeleton.radii = tapered_radii(skeleton, tip_radius, exponent, thickness, taper)
    return skeleton
