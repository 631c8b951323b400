"""Branch radii by da Vinci's rule: r_parent^x = sum of r_child^x, in one backward pass."""
import numba
import numpy as np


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
    if not 1.0 <= exponent <= 4.0:
        raise ValueError("the da Vinci exponent must lie between 1 and 4 (1.8 to 2.3 in nature)")
    if not (tip_radius > 0 and thickness > 0 and np.isfinite(tip_radius * thickness)):
        raise ValueError("tip radius and thickness must be positive")
    if not float(tip_radius) ** exponent > 0.0:  # the kernel tells tips by an empty sum
        raise ValueError(f"tip radius {tip_radius} is too small for exponent {exponent}")
    n = len(skeleton.parents)
    radii = np.empty(n)
    _davinci(skeleton.parents, float(tip_radius), float(exponent), np.zeros(n), radii)
    return radii * float(thickness)


def assign_radii(skeleton, tip_radius=0.01, exponent=2.0, thickness=1.0):
    skeleton.radii = davinci_radii(skeleton, tip_radius, exponent, thickness)
    return skeleton
